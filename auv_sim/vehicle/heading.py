"""Heading hold: a rudder autopilot designed from the vehicle's horizontal-plane model, so depth
runs stay in the vertical plane. Prestero's propeller torque K_prop rolls the vehicle (about -5 deg)
and the roll couples into yaw: without a rudder loop the heading wanders (measured: -117 deg by
60 s, full circles in 300 s) and the depth-plane results with it.

Model (linear about straight flight at U; Prestero 2001, eq. 4.1 form for sway and yaw), states
[v (m/s), r (rad/s), psi (rad)], input the rudder delta_r (rad):
    (m - Y_vdot) v_dot + (m x_g - Y_rdot) r_dot = Y_uv U v + (Y_ur U - m U) r + Y_uudr U^2 delta_r
    (m x_g - N_vdot) v_dot + (I_zz - N_rdot) r_dot = N_uv U v + (N_ur U - m x_g U) r + N_uudr U^2 delta_r
    psi_dot = r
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


def yaw_plane(cs: CoefficientSet) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the horizontal-plane model above, states [v, r, psi], input delta_r."""
    u, m, xg = cs["U"], cs["m"], cs["x_g"]
    mass = np.array([[m - cs["Y_vdot"], m * xg - cs["Y_rdot"], 0.0],
                     [m * xg - cs["N_vdot"], cs["I_zz"] - cs["N_rdot"], 0.0],
                     [0.0, 0.0, 1.0]])
    f = np.array([[cs["Y_uv"] * u, cs["Y_ur"] * u - m * u, 0.0],
                  [cs["N_uv"] * u, cs["N_ur"] * u - m * xg * u, 0.0],
                  [0.0, 1.0, 0.0]])
    g = np.array([[cs["Y_uudr"] * u**2], [cs["N_uudr"] * u**2], [0.0]])
    return np.linalg.solve(mass, f), np.linalg.solve(mass, g)


def design(cs: CoefficientSet, *, max_error_deg: float = 1.0, integral_time_s: float = 10.0,
           rudder_limit_rad: float | None = None, heading_ref_rad: float = 0.0) -> HeadingGains:
    """The heading hold for a (nonlinear) coefficient set, by the rule in the module docstring."""
    from scipy.linalg import solve_continuous_are

    if cs.kind == "linear":
        raise ValueError(f"heading hold needs a nonlinear coefficient set, got linear set {cs.name!r}")
    a3, b3 = yaw_plane(cs)
    a = np.zeros((4, 4))
    a[:3, :3] = a3
    a[3, 2] = 1.0
    b = np.vstack((b3, [[0.0]]))
    lim = cs.fin_limit_rad if rudder_limit_rad is None else rudder_limit_rad
    e_max = math.radians(max_error_deg)
    q = np.diag([0.0, 0.0, 1.0 / e_max**2, 1.0 / (e_max * integral_time_s) ** 2])
    r = np.array([[1.0 / lim**2]])
    p = solve_continuous_are(a, b, q, r)
    k = (np.linalg.solve(r, b.T @ p)).ravel()
    return HeadingGains(*(float(v) for v in k), rudder_limit_rad=float(lim), heading_ref_rad=heading_ref_rad)


def closed_loop_poles(cs: CoefficientSet, gains: HeadingGains) -> np.ndarray:
    """Eigenvalues of the designed loop on the linear yaw-plane model (stable by construction)."""
    a3, b3 = yaw_plane(cs)
    a = np.zeros((4, 4))
    a[:3, :3] = a3
    a[3, 2] = 1.0
    b = np.vstack((b3, [[0.0]]))
    k = np.array([[gains.k_v, gains.k_r, gains.k_psi, gains.k_i]])
    return np.linalg.eigvals(a - b @ k)


def wrap_pi(angle_rad: float) -> float:
    """An angle in (-pi, pi], by the loops remus_native.c uses (the same bits)."""
    while angle_rad > math.pi:
        angle_rad -= 2.0 * math.pi
    while angle_rad <= -math.pi:
        angle_rad += 2.0 * math.pi
    return angle_rad
