"""Concurrent-learning adaptive control (Chowdhary & Johnson, CDC 2010, "Concurrent learning for
convergence in adaptive control without persistency of excitation"; the singular-value-maximising
history stack of Chowdhary & Johnson, ACC 2011) on a physically parameterised depth-plane model.

Unknowns, as factors on the design model's values (so all are about 1): fin effectiveness lambda
(on Z_ds and M_ds together), heave damping Z_w and the Munk moment M_w (the w column of eq. 4's
F; auv_sim/vehicle/linear.py ``depth_plane_derivatives``: Z_uw U and M_uw U on a nonlinear set).
With E the design model's response of [w_dot, q_dot] to a heave force and a pitch moment
(``LinearModel.E``), b = E [Z_ds, M_ds] and the w column of A holding E [Z_w, M_w]:
    [w_dot, q_dot] = A0 x + Y(x, delta) p,   Y = [b delta, E_Z Z_w0 w, E_M M_w0 w],   p = [lambda, z_w, m_w]
(A0: the design's rows without those terms, plus the design set's quadratic damping E [Z_ww w|w| +
Z_qq q|q|, M_ww w|w| + M_qq q|q|] where the set is nonlinear: known, and at the step's 0.1-0.3 m/s
and rad/s as large as the linear terms (M_qq |q| = 19 N m s at 0.1 rad/s against M_q = -3.1), so
leaving them out corrupts the estimates on the nonlinear plant; delta the fin angle, modelled from
the command by the fin's first-order lag). Rows z and theta are kinematics, known.
    predictor   xh_dot = -a_e (xh - x) + A0 x + Y p^                         (xh: [w^, q^])
    adaptation  p^_dot = -Gamma (Y^T P x~ + Gamma_c / Gamma sum_j Y_j^T (Y_j p^ - d_j)),  P = I / (2 a_e)
with x~ = xh - x and the history stack (Y_j, d_j): d_j = [w_dot, q_dot]_j - A0 x_j, taken in
integral form over two periods (:func:`_law_step`). V = x~^T P x~ + p~^T Gamma^-1 p~ has
V_dot = -|x~|^2 - 2 (Gamma_c / Gamma) p~^T Omega p~, Omega = sum_j Y_j^T Y_j: once the stack has rank 3 the parameter
error decays exponentially with no persistent excitation, and at a hold (Y = 0) the stack keeps
p^ where it converged. Discretised per control period T: the predictor's term by Euler, the stack's
by backward Euler, p+ = (I + T Gamma_c Omega)^-1 (p^ - T Gamma Y^T P x~ + T Gamma_c sum_j Y_j^T d_j),
which contracts p~ for any T Gamma_c Omega; forward Euler diverges once T Gamma_c lambda_max(Omega)
> 2, and the Table 9.3 set's stack reaches 2.48 on a 2 m step (the estimates then flipped between
their bounds every period: 0.6.0's chatter, docs/controllers.md). Projection: each factor kept in
[bounds] (a clip after each step).
A point is recorded when it is new enough, |Y - Y_last|^2 / |Y| >= ``novelty`` (Chowdhary &
Johnson 2011), and |Y| >= ``min_regressor``; a full stack takes it in place of the point whose
replacement most increases the least eigenvalue of Omega, if any does.

Control, certainty equivalence on the matched part (the reference model is the nominal loop A_m =
A - b k^T, k Bryson's LQR on the design model as controllers/lqr.py without its integral):
    u = (-k^T (x - x_c) - (z_w^ - 1) g_Z w - (m_w^ - 1) g_M w) / lambda^,   g = b^+ [E_Z Z_w0, E_M M_w0]
so on the design model's matched directions the plant follows A_m whatever p (the unmatched part
of Z_w and M_w, (I - b b^+) E, is left to the baseline's robustness). x_c = [0, 0, z_c, 0]:
no datum.

The law is written once, in :func:`_law_step`, for :class:`CLMRAC` (``One``) and :class:`CLMRACBatch`
(``Many``); the stack's bookkeeping runs on arrays with a batch axis for both (:func:`_record`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_are

from auv_sim.vehicle.linear import depth_plane_derivatives

from .base import Controller, ControllerBatch, DEFAULT_RATE_HZ, Many, One, SettingsError, check_positive

PARAMETERS = ("fin_effectiveness", "heave_damping_Z_w", "munk_moment_M_w")


@dataclass
class CLMRACSettings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None
    initial: list = (1.0, 1.0, 1.0)     # initial guess of [lambda, Z_w / Z_w0, M_w / M_w0]
    bounds: list = (0.25, 4.0)          # projection: each factor within [lo, hi]
    gamma: float = 10.0                 # Gamma of the predictor-error term
    gamma_cl: float = 20.0              # Gamma_c of the stack's term
    predictor_pole_rad_s: float = 2.0   # a_e
    stack_size: int = 12
    novelty: float = 0.02               # record a point when |Y - Y_last|^2 / |Y| >= novelty
    min_regressor: float = 0.01         # and |Y| >= this (Frobenius norm)
    actuator_tau_s: float = 0.1         # the fin lag of the fin model (the plant's default, FinConfig)
    max_depth_error_m: float = 0.6      # baseline k: Bryson's rule, as controllers/lqr.py
    max_pitch_deg: float = 11.0


def _b(ops, a):
    """``a`` with a batch axis (One's arrays get one of length 1)."""
    return np.asarray(a)[None] if ops is One else a


def _ub(ops, a):
    return a[0] if ops is One else a


def _regressor(k, ops, w, delta):
    """Y (..., 2, 3) at heave velocity w and fin angle delta (per-row values)."""
    w, delta = _b(ops, w), _b(ops, delta)
    return (delta[:, None, None] * k.y_fin[..., :, None] * np.array([1.0, 0.0, 0.0])
            + w[:, None, None] * (k.y_z[..., :, None] * np.array([0.0, 1.0, 0.0])
                                  + k.y_m[..., :, None] * np.array([0.0, 0.0, 1.0])))


def _record(k, ops, y_c, d_c, ready):
    """The history stack's update with candidate (y_c (n, 2, 3), d_c (n, 2)) where ``ready`` (module docstring)."""
    ys, ds, count = _b(ops, k.ys), _b(ops, k.ds), _b(ops, k.count)
    last = _b(ops, k.y_last)
    norm = np.sqrt(np.sum(y_c**2, axis=(1, 2)))
    new = np.sum((y_c - last) ** 2, axis=(1, 2)) / np.maximum(norm, 1e-300)
    take = _b(ops, ready) & (norm >= k.min_regressor) & (new >= k.novelty)
    if not take.any():
        return
    p = ys.shape[1]
    full = count >= p
    gram = np.einsum("npij,npik->npjk", ys, ys)
    omega = gram.sum(axis=1)
    cand = np.einsum("nij,nik->njk", y_c, y_c)
    trial = omega[:, None] - gram + cand[:, None]
    low = np.linalg.eigvalsh(trial)[..., 0]
    best = np.argmax(low, axis=1)
    better = low[np.arange(len(best)), best] > np.linalg.eigvalsh(omega)[:, 0]
    slot = np.where(full, best, np.minimum(count, p - 1)).astype(int)
    put = take & (~full | better)
    rows = np.flatnonzero(put)
    ys, ds = ys.copy(), ds.copy()
    ys[rows, slot[rows]] = y_c[rows]
    ds[rows, slot[rows]] = d_c[rows]
    count = np.where(put & ~full, count + 1, count)
    last = np.where(put[:, None, None], y_c, last)
    k.ys, k.ds, k.count, k.y_last = _ub(ops, ys), _ub(ops, ds), _ub(ops, count), _ub(ops, last)


def _known(k, ops, x):
    """[w_dot, q_dot] without the unknowns' terms: A0 x and the design set's quadratic damping."""
    w, q = ops.entry(x, 0), ops.entry(x, 1)
    return ops.mv(k.a0, x) + ops.sv(w * abs(w), k.quad_w) + ops.sv(q * abs(q), k.quad_q)


def _law_step(k, ops, x, depth_cmd_m):
    """One control period of CL-MRAC for ``k``: record the point one sample back, adapt, command,
    predict. Returns u (unsaturated)."""
    T = k.period_s
    w = ops.entry(x, 0)
    wq = x[..., :2]
    # the data point over the last two periods, in integral form: (x_k - x_{k-2}) / 2T = the mean of
    # known(x) + Y(w, delta) p, the means of w and known(x) by Simpson's rule on the samples, the
    # fin's exactly (its model); Y is linear in w and delta, so Y(mean w, mean delta) is the mean Y
    ready = k.history >= 2
    if not ops.idle(ready):
        rate = (wq - k.x_prev2[..., :2]) / (2 * T)
        w_mean = (ops.entry(k.x_prev2, 0) + 4.0 * ops.entry(k.x_prev, 0) + w) / 6.0
        known = (_known(k, ops, k.x_prev2) + 4.0 * _known(k, ops, k.x_prev) + _known(k, ops, x)) / 6.0
        y_c = _regressor(k, ops, w_mean, 0.5 * (k.fin_mean_prev + k.fin_mean_last))
        _record(k, ops, y_c, _b(ops, rate - known), ready)
    # adaptation: the predictor-error term explicit, the stack's term implicit (module docstring)
    y_now = _ub(ops, _regressor(k, ops, w, k.fin))
    err = (k.xh - wq) * k.p_scale
    grad = k.gamma * np.einsum("...ij,...i->...j", y_now, err)
    omega = np.einsum("...pij,...pik->...jk", k.ys, k.ys)
    rho = np.einsum("...pij,...pi->...j", k.ys, k.ds)
    gc = T * np.asarray(k.gamma_cl)[..., None]
    p_new = np.linalg.solve(np.eye(3) + gc * omega, (k.p - T * grad + gc[..., 0] * rho)[..., None])[..., 0]
    k.p = np.minimum(np.maximum(p_new, k.p_lo), k.p_hi)
    lam, zw, mw = ops.columns(k.p) if ops is Many else (float(k.p[0]), float(k.p[1]), float(k.p[2]))
    phi = ops.minus_z(x, depth_cmd_m)
    u = (-ops.dot(k.k, phi) - ((zw - 1.0) * k.g_z + (mw - 1.0) * k.g_m) * w) / lam
    v = ops.saturate(k, u)
    # predictor over the period, with the fin's mean over it (the lag, exactly)
    fin_mean = v + (k.fin - v) * k.lag_mean
    f = _known(k, ops, x) + np.einsum("...ij,...j->...i", _ub(ops, _regressor(k, ops, w, fin_mean)), k.p)
    k.xh = wq + k.e_decay * (k.xh - wq) + k.e_gain * f
    k.x_prev2, k.x_prev = k.x_prev, x.copy()
    k.fin_mean_prev, k.fin_mean_last = k.fin_mean_last, fin_mean
    k.fin = v + (k.fin - v) * k.lag_decay
    k.history = k.history + 1
    k.v = v
    return u


class CLMRAC(Controller):
    name = "cl-mrac"
    Settings = CLMRACSettings

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_positive(self.name, gamma=st.gamma, predictor_pole_rad_s=st.predictor_pole_rad_s,
                       stack_size=st.stack_size, novelty=st.novelty, min_regressor=st.min_regressor,
                       max_depth_error_m=st.max_depth_error_m, max_pitch_deg=st.max_pitch_deg)
        if st.gamma_cl < 0 or st.actuator_tau_s < 0:
            raise SettingsError(f"{self.name}: settings 'gamma_cl' and 'actuator_tau_s' must be >= 0")
        bounds, init = list(st.bounds), list(st.initial)
        if len(bounds) != 2 or not 0 < bounds[0] < 1 < bounds[1]:
            raise SettingsError(f"{self.name}: setting 'bounds' must be [lo, hi] with 0 < lo < 1 < hi, got {st.bounds!r}")
        if len(init) != 3 or not all(bounds[0] <= v <= bounds[1] for v in init):
            raise SettingsError(f"{self.name}: setting 'initial' must be 3 factors within bounds {bounds}, got {st.initial!r}")
        if model.E is None or model.coefficients is None:
            raise SettingsError(f"{self.name}: the design model needs its coefficient set and E (auv_sim.vehicle.linear)")
        d = depth_plane_derivatives(model.coefficients)
        a, b = model.A, model.B
        e = model.E[:2]
        self.nominal = {"Z_w": d["Z_w"], "M_w": d["M_w"], "Z_ds": d["Z_ds"], "M_ds": d["M_ds"]}
        self.y_fin = b[:2, 0].copy()
        self.y_z, self.y_m = e[:, 0] * d["Z_w"], e[:, 1] * d["M_w"]
        self.a0 = a[:2].copy()
        self.a0[:, 0] -= self.y_z + self.y_m
        cs = model.coefficients
        quad = {n: (cs[n] if cs.kind == "nonlinear" else 0.0) for n in ("Z_ww", "M_ww", "Z_qq", "M_qq")}
        self.quad_w = e @ [quad["Z_ww"], quad["M_ww"]]   # times w |w|
        self.quad_q = e @ [quad["Z_qq"], quad["M_qq"]]   # times q |q|
        qb = np.diag([0.0, 0.0, 1.0 / st.max_depth_error_m**2, 1.0 / math.radians(st.max_pitch_deg) ** 2])
        r = 1.0 / self.fin_limit_rad**2
        try:
            pr = solve_continuous_are(a, b, qb, np.array([[r]]))
        except (np.linalg.LinAlgError, ValueError) as err:
            raise SettingsError(f"{self.name}: Riccati equation has no stabilising solution: {err}") from None
        self.k = (b.T @ pr / r).ravel()
        bp = self.y_fin / (self.y_fin @ self.y_fin)
        self.g_z, self.g_m = float(bp @ self.y_z), float(bp @ self.y_m)
        ae = float(st.predictor_pole_rad_s)
        self.p_scale = 1.0 / (2.0 * ae)                  # P = I / (2 a_e), Q = I
        self.e_decay = math.exp(-ae * self.period_s)
        self.e_gain = (1.0 - self.e_decay) / ae
        tau = st.actuator_tau_s
        self.lag_decay = math.exp(-self.period_s / tau) if tau > 0 else 0.0
        self.lag_mean = tau / self.period_s * (1.0 - self.lag_decay) if tau > 0 else 0.0
        self.gamma, self.gamma_cl = float(st.gamma), float(st.gamma_cl)
        self.p_lo, self.p_hi = float(bounds[0]), float(bounds[1])
        self.p0 = np.array(init, dtype=float)
        self.min_regressor, self.novelty = float(st.min_regressor), float(st.novelty)
        self.reset()

    def reset(self) -> None:
        n = int(self.settings.stack_size)
        self.ys, self.ds = np.zeros((n, 2, 3)), np.zeros((n, 2))
        self.count, self.y_last = 0, np.zeros((2, 3))
        self.p = self.p0.copy()
        self.xh = np.zeros(2)
        self.x_prev, self.x_prev2 = np.zeros(4), np.zeros(4)
        self.fin, self.fin_mean_prev, self.fin_mean_last, self.v = 0.0, 0.0, 0.0, 0.0
        self.history = 0

    def _step(self, t_s, x, depth_cmd_m):
        if self.history == 0:
            self.xh = x[:2].copy()
        return _law_step(self, One, x, depth_cmd_m)

    def estimates(self) -> dict[str, float]:
        """The estimated coefficients in their units: Z_ds, M_ds (N/rad), Z_w (N s/m), M_w (N s)."""
        lam, zw, mw = self.p
        n = self.nominal
        return {"Z_ds": lam * n["Z_ds"], "M_ds": lam * n["M_ds"], "Z_w": zw * n["Z_w"], "M_w": mw * n["M_w"]}

    def lyapunov(self, x_tilde, p_tilde) -> float:
        """V = x~^T P x~ + p~^T Gamma^-1 p~ (x~ = [w^ - w, q^ - q], p~ = p^ - p)."""
        return float(self.p_scale * (x_tilde @ x_tilde) + (p_tilde @ p_tilde) / self.gamma)

    def stack_min_eigenvalue(self) -> float:
        """The least eigenvalue of Omega = sum_j Y_j^T Y_j (0 until the stack has rank 3)."""
        return float(np.linalg.eigvalsh(np.einsum("pij,pik->jk", self.ys, self.ys))[0])

    def frozen_feedback(self):
        """u = K_x x + terms in the command at the present estimates (no integral)."""
        lam, zw, mw = (float(v) for v in self.p)
        kx = -self.k / lam
        kx[0] -= ((zw - 1.0) * self.g_z + (mw - 1.0) * self.g_m) / lam
        return kx, 0.0

    def telemetry(self):
        return {"fin_effectiveness": float(self.p[0]), "heave_damping_factor": float(self.p[1]),
                "munk_moment_factor": float(self.p[2]), "stack_points": float(self.count)}

    def state_vector(self) -> np.ndarray:
        """[p^ (3), [w^, q^], fin model, its means over the last two periods (2), x one and two samples back (4, 4),
        samples seen (capped at 2), stack count, Y_last (6), stack Y (p x 6), stack d (p x 2)]."""
        return np.concatenate((self.p, self.xh, [self.fin, self.fin_mean_prev, self.fin_mean_last], self.x_prev, self.x_prev2,
                               [min(self.history, 2), self.count], self.y_last.ravel(), self.ys.ravel(), self.ds.ravel()))

    def load_state_vector(self, v) -> None:
        v = np.asarray(v, dtype=float)
        n = int(self.settings.stack_size)
        self.p, self.xh = v[:3].copy(), v[3:5].copy()
        self.fin, self.fin_mean_prev, self.fin_mean_last = (float(s) for s in v[5:8])
        self.x_prev, self.x_prev2 = v[8:12].copy(), v[12:16].copy()
        self.history, self.count = round(v[16]), round(v[17])
        self.y_last = v[18:24].reshape(2, 3).copy()
        self.ys = v[24:24 + 6 * n].reshape(n, 2, 3).copy()
        self.ds = v[24 + 6 * n:24 + 8 * n].reshape(n, 2).copy()

    @classmethod
    def batch(cls, controllers):
        return CLMRACBatch(controllers)


class CLMRACBatch(ControllerBatch):
    """:func:`_law_step` over a batch (each controller its own design)."""

    def __init__(self, controllers):
        super().__init__(controllers)
        self.settings, self.fin_limit_rad = controllers[0].settings, self.lim
        for name in ("y_fin", "y_z", "y_m", "a0", "quad_w", "quad_q", "k", "g_z", "g_m", "p_scale", "e_decay", "e_gain", "lag_decay",
                     "lag_mean", "gamma", "gamma_cl", "p_lo", "p_hi", "p0", "min_regressor", "novelty"):
            setattr(self, name, self.stack(name))
        for name in ("p_scale", "gamma", "gamma_cl", "e_decay", "e_gain", "p_lo", "p_hi"):
            setattr(self, name, getattr(self, name)[:, None])
        self.reset()

    def reset(self):
        n, p = self.n, int(self.settings.stack_size)
        self.ys, self.ds = np.zeros((n, p, 2, 3)), np.zeros((n, p, 2))
        self.count, self.y_last = np.zeros(n, dtype=int), np.zeros((n, 2, 3))
        self.p = self.p0.copy()
        self.xh = np.zeros((n, 2))
        self.x_prev, self.x_prev2 = np.zeros((n, 4)), np.zeros((n, 4))
        self.fin, self.fin_mean_prev, self.fin_mean_last, self.v = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
        self.history = np.zeros(n, dtype=int)

    def control(self, t_s, x, depth_cmd_m):
        first = self.history == 0
        if first.any():
            self.xh = np.where(first[:, None], x[:, :2], self.xh)
        return self.clip(_law_step(self, Many, x, np.asarray(depth_cmd_m, dtype=float)))

    def telemetry(self):
        return {"fin_effectiveness": self.p[:, 0], "heave_damping_factor": self.p[:, 1],
                "munk_moment_factor": self.p[:, 2], "stack_points": self.count.astype(float)}
