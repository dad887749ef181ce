"""Write models/assets/remus100_hull.obj: a surface of revolution of the Myring hull profile.

The hull is visual only (the hydrodynamics come from the coefficient set). Profile: Myring (1976)
nose and tail equations with REMUS parameters as tabulated by Prestero (2001, Table 2.1):
a = 0.191 m, a_offset = 0.0165 m, b = 0.654 m, c = 0.541 m, c_offset = 0.0368 m, n = 2,
tail half-angle 0.436 rad, d = 0.191 m, overall length 1.33 m. Body frame FRD with the origin at
the CB, 0.611 m aft of the nose (Prestero 2001, App. A). Run: python scripts/make_hull_mesh.py
"""

from pathlib import Path

import numpy as np

A, A_OFF, B, C, C_OFF, N, THETA, D = 0.191, 0.0165, 0.654, 0.541, 0.0368, 2.0, 0.436, 0.191
CB_FROM_NOSE = 0.611
L = 1.33


def radius(s: np.ndarray) -> np.ndarray:
    """Myring radius at distance s from the (truncated) nose tip."""
    x = s + A_OFF                      # coordinate along the untruncated Myring body
    r = np.empty_like(x)
    nose, tail = x < A, x > A + B
    r[nose] = 0.5 * D * (1 - ((x[nose] - A) / A) ** 2) ** (1 / N)
    r[~nose & ~tail] = 0.5 * D
    xt = x[tail] - (A + B)
    r[tail] = (0.5 * D - (3 * D / (2 * C**2) - np.tan(THETA) / C) * xt**2
               + (D / C**3 - np.tan(THETA) / C**2) * xt**3)
    return np.maximum(r, 0.0)


def main(path: Path = Path(__file__).resolve().parents[1] / "models/assets/remus100_hull.obj") -> None:
    s = np.concatenate((np.linspace(0, A - A_OFF, 10, endpoint=False), np.linspace(A - A_OFF, L, 24)))
    r = radius(s)
    phi = np.linspace(0, 2 * np.pi, 20, endpoint=False)
    lines = ["# REMUS 100 hull, Myring profile (see scripts/make_hull_mesh.py)"]
    for si, ri in zip(s, r):
        for ph in phi:
            lines.append(f"v {CB_FROM_NOSE - si:.5f} {ri * np.cos(ph):.5f} {ri * np.sin(ph):.5f}")
    lines.append(f"v {CB_FROM_NOSE:.5f} 0 0")
    lines.append(f"v {CB_FROM_NOSE - L:.5f} 0 0")
    nphi, ns = len(phi), len(s)
    idx = lambda i, k: i * nphi + (k % nphi) + 1  # noqa: E731
    for i in range(ns - 1):
        for k in range(nphi):
            lines.append(f"f {idx(i, k)} {idx(i + 1, k)} {idx(i + 1, k + 1)}")
            lines.append(f"f {idx(i, k)} {idx(i + 1, k + 1)} {idx(i, k + 1)}")
    nose, tail = ns * nphi + 1, ns * nphi + 2
    for k in range(nphi):
        lines.append(f"f {nose} {idx(0, k + 1)} {idx(0, k)}")
        lines.append(f"f {tail} {idx(ns - 1, k)} {idx(ns - 1, k + 1)}")
    path.write_text("\n".join(lines) + "\n")
    print(f"wrote {path}: {ns * nphi + 2} vertices; radius at x_fin = {radius(np.array([CB_FROM_NOSE + 0.638]))[0]:.4f} m")


if __name__ == "__main__":
    main()
