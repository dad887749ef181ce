"""The linear depth-plane model (the paper's eq. 4), state x = [w q z theta], input delta_s.

Three sources, never retyped: a linear coefficient set (Prestero Table 9.3, the paper's Table 1),
the analytic linearisation of a nonlinear set about level flight at U, and the numerical
(central-difference) linearisation of the MuJoCo plant about the same point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .coefficients import CoefficientError, CoefficientSet, resolve

STATE_NAMES = ("w", "q", "z", "theta")
STATE_UNITS = ("m/s", "rad/s", "m", "rad")


@dataclass(frozen=True)
class LinearModel:
    """x_dot = A x + B delta_s with x = [w (m/s), q (rad/s), z (m), theta (rad)]; depth y = C x = z."""

    A: np.ndarray
    B: np.ndarray  # shape (4, 1)
    U: float
    source: str
    coefficients: CoefficientSet | None = None
    E: np.ndarray | None = None  # (4, 2): response of x_dot to a heave force Z (N) and pitch moment M (N*m)

    @property
    def C(self) -> np.ndarray:
        return np.array([[0.0, 0.0, 1.0, 0.0]])

    @property
    def fin_limit_rad(self) -> float:
        return self.coefficients.fin_limit_rad if self.coefficients is not None else np.radians(13.6)

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


def zoh(a: np.ndarray, b: np.ndarray, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold (Phi, Gamma) of x_dot = a x + b u: the same block-matrix exponential as
    scipy.signal.cont2discrete(method="zoh") (tested equal), without scipy.signal's 0.5 s import."""
    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = a, b
    e = expm(big * period_s)
    return e[:n, :n], e[:n, n:]


def zoh_response(phi: np.ndarray, gam: np.ndarray, u: np.ndarray, block: int = 64) -> np.ndarray:
    """States x_0 .. x_{n-1} (rows) of x_{k+1} = phi x_k + gam u_k from x_0 = 0, for a scalar input
    sequence u: the same sums as stepping the recursion, taken a block of steps at a time."""
    u = np.asarray(u, dtype=float)
    nx = phi.shape[0]
    g = np.asarray(gam, dtype=float).reshape(nx)
    powers = np.empty((block + 1, nx, nx))
    powers[0] = np.eye(nx)
    for i in range(1, block + 1):
        powers[i] = phi @ powers[i - 1]
    h = powers[:block] @ g  # h[i] = phi^i g
    # toeplitz[j, i] = phi^(j-1-i) g for i < j: the input u_i's share of x_j within a block
    j, i = np.indices((block, block))
    toeplitz = np.where((i < j)[..., None], h[np.clip(j - 1 - i, 0, block - 1)], 0.0)
    toeplitz = np.ascontiguousarray(toeplitz.transpose(1, 0, 2).reshape(block, block * nx))  # [i, (j, k)]
    flat = powers[:block].reshape(block * nx, nx)
    tail = np.ascontiguousarray(h[::-1].T)  # tail[:, i] = phi^(block-1-i) g: u_i's share of the next block's x_0
    out = np.empty((len(u), nx))
    x = np.zeros(nx)
    for start in range(0, len(u), block):
        ub = u[start:start + block]
        m = len(ub)
        if m < block:
            ub = np.concatenate((ub, np.zeros(block - m)))
        out[start:start + m] = ((flat @ x) + ub @ toeplitz).reshape(block, nx)[:m]
        x = powers[block] @ x + tail @ ub
    return out


def depth_plane_derivatives(cs: CoefficientSet) -> dict[str, float]:
    """Eq. (4)'s linear derivatives from a set: a linear set directly, a nonlinear set at u = U.

    For a nonlinear set: Z_w = Z_uw U, Z_q = Z_uq U, Z_ds = Z_uuds U^2, M_w = M_uw U, M_q = M_uq U,
    M_ds = M_uuds U^2, M_theta = -(z_g W - z_b B); quadratic drag has zero slope at w = q = 0.
    """
    if cs.kind == "linear":
        return {k: cs[k] for k in ("m", "x_g", "I_yy", "U", "Z_w", "Z_q", "Z_wdot", "Z_qdot", "Z_ds",
                                   "M_w", "M_q", "M_wdot", "M_qdot", "M_theta", "M_ds")}
    u = cs["U"]
    return {"m": cs["m"], "x_g": cs["x_g"], "I_yy": cs["I_yy"], "U": u,
            "Z_w": cs["Z_uw"] * u, "Z_q": cs["Z_uq"] * u, "Z_wdot": cs["Z_wdot"], "Z_qdot": cs["Z_qdot"],
            "Z_ds": cs["Z_uuds"] * u**2, "M_w": cs["M_uw"] * u, "M_q": cs["M_uq"] * u,
            "M_wdot": cs["M_wdot"], "M_qdot": cs["M_qdot"],
            "M_theta": -(cs["z_g"] * cs["W"] - cs["z_b"] * cs["B"]), "M_ds": cs["M_uuds"] * u**2}


def _eq4_mass(d: dict[str, float]) -> np.ndarray:
    """The left-hand matrix M of eq. (4)."""
    m, xg = d["m"], d["x_g"]
    return np.array([[m - d["Z_wdot"], -(m * xg + d["Z_qdot"]), 0, 0],
                     [-(m * xg + d["M_wdot"]), d["I_yy"] - d["M_qdot"], 0, 0],
                     [0, 0, 1, 0], [0, 0, 0, 1]])


def eq4(d: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """The paper's eq. (4): A = M^-1 F, B = M^-1 G from the depth-plane derivatives ``d``."""
    m, xg, u = d["m"], d["x_g"], d["U"]
    mass = _eq4_mass(d)
    f = np.array([[d["Z_w"], m * u + d["Z_q"], 0, 0],
                  [d["M_w"], -(m * xg * u - d["M_q"]), 0, d["M_theta"]],
                  [1, 0, 0, -u], [0, 1, 0, 0]])
    g = np.array([[d["Z_ds"]], [d["M_ds"]], [0.0], [0.0]])
    return np.linalg.solve(mass, f), np.linalg.solve(mass, g)


def _eq4_forcing(d: dict[str, float]) -> np.ndarray:
    """E = M^-1 [e_Z e_M]: the response of x_dot to a heave force and a pitch moment."""
    return np.linalg.inv(_eq4_mass(d))[:, :2]


def from_coefficients(spec: "str | CoefficientSet" = "prestero-appb", *, surge_coupling: bool = True,
                      scale: dict[str, float] | None = None) -> LinearModel:
    """Eq. (4) from a coefficient set (name or set, optional ``{group: factor}`` scaling).

    For a nonlinear set with ``surge_coupling`` (default) the w, q rows also keep the surge
    equation's coupling through m z_g (the m z_g u_dot term of the paper's eq. 2, with
    X_theta = -(W - B)); the paper's eq. (4) drops it (``surge_coupling=False``). The difference
    is about 3 % on A[q, theta] (docs/physics.md); keeping it makes the analytic model match the
    plant's numerical linearisation.
    """
    cs = resolve(spec, scale)
    d = depth_plane_derivatives(cs)
    if cs.kind == "linear" or not surge_coupling:
        a, b = eq4(d)
        model = LinearModel(a, b, d["U"], f"eq4({cs.name})", cs, _eq4_forcing(d))
    else:
        model = _with_surge(cs, d)
    check_controllable(model)
    return model


def check_controllable(model: LinearModel) -> None:
    """Refuse a depth-plane model that the stern plane cannot steer (controllability rank < 4)."""
    a, b = model.A, model.B
    ctrb = np.hstack([np.linalg.matrix_power(a, i) @ b for i in range(4)])
    sv = np.linalg.svd(ctrb, compute_uv=False)
    rank = int(np.sum(sv > 1e-9 * max(sv.max(), 1e-300)))
    if rank < 4:
        where = model.coefficients.where if model.coefficients is not None else model.source
        raise CoefficientError(f"{where}: the stern plane cannot control the linear model {model.source} "
                               f"(controllability rank {rank} of 4; are the fin derivatives zero?)")


def _with_surge(cs: CoefficientSet, d: dict[str, float]) -> LinearModel:
    """Linearise [u w q z theta] with the full 3x3 mass matrix, then drop the u row and column."""
    m, u, zg, xg = cs["m"], d["U"], cs["z_g"], cs["x_g"]
    mass = np.eye(5)
    mass[:3, :3] = [[m - cs["X_udot"], 0.0, m * zg],
                    [0.0, m - d["Z_wdot"], -(m * xg + d["Z_qdot"])],
                    [m * zg, -(m * xg + d["M_wdot"]), d["I_yy"] - d["M_qdot"]]]
    f = np.zeros((5, 5))  # columns u, w, q, z, theta
    f[0, 0] = 2 * cs["X_uu"] * abs(u)
    f[0, 4] = -(cs["W"] - cs["B"])
    f[1, 1], f[1, 2] = d["Z_w"], m * u + d["Z_q"]
    f[2, 1], f[2, 2], f[2, 4] = d["M_w"], -(m * xg * u - d["M_q"]), d["M_theta"]
    f[3, 1], f[3, 4] = 1.0, -u
    f[4, 2] = 1.0
    g = np.array([0.0, d["Z_ds"], d["M_ds"], 0.0, 0.0])
    a5, b5 = np.linalg.solve(mass, f), np.linalg.solve(mass, g)
    e = np.linalg.inv(mass)[1:, 1:3]
    return LinearModel(a5[1:, 1:], b5[1:, None], u, f"linearised({cs.name})", cs, e)


def numerical(plant, *, u_mps: float | None = None, eps: float = 1e-6) -> LinearModel:
    """Central-difference linearisation of a :class:`~auv_sim.plant.RemusPlant` about level flight.

    Perturbs w, q, z, theta and the actual fin angle about u = U (others zero), evaluates MuJoCo's
    forward dynamics with the hydrodynamic callback, and differentiates the body-frame w_dot, q_dot
    and the kinematics z_dot = -u sin(theta) + w cos(theta), theta_dot = q.
    """
    from .plant import euler_to_quat

    u = plant.coefficients["U"] if u_mps is None else u_mps
    saved = plant.fin.angle_rad

    def deriv(x: np.ndarray, fin: float) -> np.ndarray:
        w, q, z, th = x
        plant.fin.angle_rad = fin
        plant.set_state(np.array([0.0, 0.0, z]), euler_to_quat(0.0, th, 0.0),
                        np.array([u, 0.0, w]), np.array([0.0, q, 0.0]))
        acc = plant.body_acceleration()
        return np.array([acc[2], acc[4], -u * np.sin(th) + w * np.cos(th), q])

    x0 = np.zeros(4)
    a = np.zeros((4, 4))
    for i in range(4):
        e = np.zeros(4)
        e[i] = eps
        a[:, i] = (deriv(x0 + e, 0.0) - deriv(x0 - e, 0.0)) / (2 * eps)
    b = ((deriv(x0, eps) - deriv(x0, -eps)) / (2 * eps))[:, None]
    plant.fin.angle_rad = saved
    return LinearModel(a, b, u, f"numerical({plant.coefficients.name})", plant.coefficients)


def fin_moment_per_rad(model: LinearModel) -> float:
    """Pitch moment (N*m) per radian of stern plane: M_ds of the model's coefficient set at U."""
    return depth_plane_derivatives(model.coefficients)["M_ds"]
