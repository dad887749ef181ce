"""Gain bounds derived from the design: a box around the ideal gains K(0) inside which the loop
with the gains frozen, on the design model with the modelled fin lag, stays stable with a stated
decay rate. MRAC's "design" bounds project its adapted gains onto it, so the adaptation may move
the gains, but never to where the frozen loop on the design model would be unstable."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from auv_sim.common.cache import memo_json

from .margins import frozen_loop


def _stable(a, b, k, tau_s, decay):
    return np.linalg.eigvals(frozen_loop(a, b, k, tau_s)).real.max() < -decay


def _box(a, b, k0, tau_s, decay):
    n = len(k0)
    if not _stable(a, b, k0, tau_s, decay):
        raise ValueError(f"the loop with the ideal gains K(0) does not decay at {decay} 1/s on the design model")
    half = np.zeros(n)
    for i in range(n):  # along each axis: the largest step either way that keeps the decay rate
        reach = []
        for sign in (1.0, -1.0):
            lo, hi = 0.0, 100.0 * max(abs(k0[i]), 1.0)
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                k = k0.copy()
                k[i] += sign * mid
                lo, hi = (mid, hi) if _stable(a, b, k, tau_s, decay) else (lo, mid)
            reach.append(lo)
        half[i] = min(reach)
    # then shrink the box of those half-widths until its corners and a seeded sample inside keep it too
    rng = np.random.default_rng(0)
    probes = np.vstack([np.array(list(itertools.product((-1.0, 1.0), repeat=n))), rng.uniform(-1, 1, (400, n))])
    lo, hi = 0.0, 1.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        ok = all(_stable(a, b, k0 + mid * half * d, tau_s, decay) for d in probes)
        lo, hi = (mid, hi) if ok else (lo, mid)
    return lo * half


def design_box(a: np.ndarray, b: np.ndarray, k0: np.ndarray, tau_s: float, decay_per_s: float) -> np.ndarray:
    """Half-widths h: every K with |K - K(0)| <= h (per entry) keeps the frozen loop's slowest
    eigenvalue below -decay_per_s (checked at the box's corners and 400 seeded points inside).
    Cached per design in the user cache (it takes about 0.2 s); a ValueError where K(0) itself
    does not decay that fast."""
    a, b, k0 = (np.ascontiguousarray(v, dtype=float) for v in (a, np.ravel(b), k0))
    key = repr((a.tolist(), b.tolist(), k0.tolist(), float(tau_s), float(decay_per_s)))
    value = memo_json("gain-boxes", key, lambda: _box(a, b, k0, float(tau_s), float(decay_per_s)).tolist(),
                      version=Path(__file__).read_bytes())
    return np.array(value)
