"""Heading hold: a rudder autopilot designed from the vehicle's horizontal-plane model, so depth
runs stay in the vertical plane. Prestero's propeller torque K_prop rolls the vehicle (about -5 deg)
and the roll couples into yaw: without a rudder loop the heading wanders (measured: -117 deg by
60 s, full circles in 300 s) and the depth-plane results with it.

Model (linear about straight flight at U; Prestero 2001 eqs. 3.x in Fossen's form, the
propeller off): the lateral states [v (m/s), p (rad/s), r (rad/s), phi (rad), psi (rad)], input the
rudder delta_r (rad), from the rigid-body equations with the CG offset (x_g, z_g) and the combined
hydrodynamic coefficients at u = U (quadratic drag has no slope at zero):
    (m - Y_vdot) v_dot - m z_g p_dot + (m x_g - Y_rdot) r_dot = Y_uv U v + (Y_ur - m) U r + (W - B) phi
                                                               + Y_uudr U^2 delta_r
    -m z_g v_dot + (I_xx - K_pdot) p_dot = m z_g U r - (z_g W - z_b B) phi
    (m x_g - N_vdot) v_dot + (I_zz - N_rdot) r_dot = N_uv U v + (N_ur - m x_g) U r - (x_g W - x_b B) phi
                                                     + N_uudr U^2 delta_r
    phi_dot = p, psi_dot = r
The autopilot is designed on its sway-yaw part ([v, r, psi], roll left out: :func:`yaw_plane`)
and checked on the whole lateral model (:func:`closed_loop_poles`).
Design: LQR on [v, r, psi, integral psi] by Bryson's rule (each weight 1 / its largest acceptable
value squared): heading error ``max_error_deg``, its integral ``max_error_deg`` x ``integral_time_s``,
rudder the fin limit. The integral removes the steady heading error the roll moment leaves.
The loop runs at the physics rate in the stepping loop (remus_native.c, heading_update, and
:meth:`HeadingHold.update` here with the same arithmetic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .coefficients import CoefficientSet


@dataclass(frozen=True)
class HeadingGains:
    """delta_r = -(k_v v + k_r r + k_psi e + k_i int e), within +-rudder_limit_rad (SI, rad)."""

    k_v: float
    k_r: float
    k_psi: float
    k_i: float
    rudder_limit_rad: float
    heading_ref_rad: float = 0.0


def lateral(cs: CoefficientSet, *, restoring: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the lateral model above, states [v, p, r, phi, psi], input delta_r."""
    u, m, xg, zg = cs["U"], cs["m"], cs["x_g"], cs["z_g"]
    mass = np.eye(5)
    mass[:3, :3] = [[m - cs["Y_vdot"], -m * zg, m * xg - cs["Y_rdot"]],
                    [-m * zg, cs["I_xx"] - cs["K_pdot"], 0.0],
                    [m * xg - cs["N_vdot"], 0.0, cs["I_zz"] - cs["N_rdot"]]]
    f = np.zeros((5, 5))
    f[0, [0, 2]] = cs["Y_uv"] * u, (cs["Y_ur"] - m) * u
    f[1, 2] = m * zg * u
    f[2, [0, 2]] = cs["N_uv"] * u, (cs["N_ur"] - m * xg) * u
    if restoring:  # weight and buoyancy, rolled by phi (Fossen 2011, eq. 4.6)
        f[0, 3] = cs["W"] - cs["B"]
        f[1, 3] = -(zg * cs["W"] - cs["z_b"] * cs["B"])
        f[2, 3] = -(xg * cs["W"] - cs["x_b"] * cs["B"])
    f[3, 1] = f[4, 2] = 1.0
    g = np.array([[cs["Y_uudr"] * u**2], [0.0], [cs["N_uudr"] * u**2], [0.0], [0.0]])
    return np.linalg.solve(mass, f), np.linalg.solve(mass, g)


def yaw_plane(cs: CoefficientSet) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the sway-yaw part, states [v, r, psi]: the lateral model without roll."""
    u, m, xg = cs["U"], cs["m"], cs["x_g"]
    mass = np.array([[m - cs["Y_vdot"], m * xg - cs["Y_rdot"], 0.0],
                     [m * xg - cs["N_vdot"], cs["I_zz"] - cs["N_rdot"], 0.0],
                     [0.0, 0.0, 1.0]])
    f = np.array([[cs["Y_uv"] * u, (cs["Y_ur"] - m) * u, 0.0],
                  [cs["N_uv"] * u, (cs["N_ur"] - m * xg) * u, 0.0],
                  [0.0, 1.0, 0.0]])
    g = np.array([[cs["Y_uudr"] * u**2], [cs["N_uudr"] * u**2], [0.0]])
    return np.linalg.solve(mass, f), np.linalg.solve(mass, g)


def design(cs: CoefficientSet, *, max_error_deg: float = 1.0, integral_time_s: float = 10.0,
           rudder_limit_rad: float | None = None, heading_ref_rad: float = 0.0) -> HeadingGains:
    """The heading hold for a (nonlinear) coefficient set, by the rule in the module docstring."""
    from scipy.linalg import solve_continuous_are

    if cs.kind == "linear":
        raise ValueError(f"heading hold needs a nonlinear coefficient set, got linear set {cs.name!r}")
    a, b = _with_heading_integral(*yaw_plane(cs), psi=2)
    lim = cs.fin_limit_rad if rudder_limit_rad is None else rudder_limit_rad
    e_max = math.radians(max_error_deg)
    q = np.diag([0.0, 0.0, 1.0 / e_max**2, 1.0 / (e_max * integral_time_s) ** 2])
    r = np.array([[1.0 / lim**2]])
    p = solve_continuous_are(a, b, q, r)
    k = (np.linalg.solve(r, b.T @ p)).ravel()
    return HeadingGains(*(float(v) for v in k), rudder_limit_rad=float(lim), heading_ref_rad=heading_ref_rad)


def _with_heading_integral(a: np.ndarray, b: np.ndarray, psi: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) with the integral of heading (state ``psi``) appended as the last state."""
    n = a.shape[0]
    aa = np.zeros((n + 1, n + 1))
    aa[:n, :n] = a
    aa[n, psi] = 1.0
    return aa, np.vstack((b, [[0.0]]))


def closed_loop_poles(cs: CoefficientSet, gains: HeadingGains) -> np.ndarray:
    """Eigenvalues of the autopilot (feeding back v, r, psi and its integral) on the whole lateral
    model, roll included: the check that leaving roll out of the design was safe."""
    a, b = _with_heading_integral(*lateral(cs), psi=4)
    k = np.array([[gains.k_v, 0.0, gains.k_r, 0.0, gains.k_psi, gains.k_i]])
    return np.linalg.eigvals(a - b @ k)


def wrap_pi(angle_rad: float) -> float:
    """An angle in (-pi, pi], by the loops remus_native.c uses (the same bits)."""
    while angle_rad > math.pi:
        angle_rad -= 2.0 * math.pi
    while angle_rad <= -math.pi:
        angle_rad += 2.0 * math.pi
    return angle_rad
