"""L1 adaptive control (Hovakimyan & Cao, L1 Adaptive Control Theory, SIAM 2010, Sec. 2.2 and 2.4:
state feedback, unknown input gain, projection-based adaptation), in deviation form.

Plant family, matched: x_dot = A x + b (omega v + theta^T phi_3 + sigma), v the fin command,
omega the fin effectiveness, phi_3 = [w, q, theta] (A's depth column is zero for every plant of
the family: z is a pure integrator, so nothing depends on the datum), sigma a disturbance. The
baseline u_base = -k_m^T phi, phi = x - x_c, x_c = [0, 0, z_c, 0], k_m Bryson's LQR on the design
model (as controllers/lqr.py without its integral), A_m = A - b k_m^T Hurwitz.
    predictor   x^_dot = A_m (x^ - x) + A x + b (omega^ v + theta^^T phi_3 + sigma^),  x^(0) = x(0)
    adaptation  theta^_dot = Gamma Proj(theta^, -y phi_3), omega^_dot = Gamma Proj(omega^, -y v),
                sigma^_dot = Gamma Proj(sigma^, -y),   y = (x^ - x)^T P b,   P A_m + A_m^T P = -Q
    control     u = u_base + u_ad,  u_ad(s) = -k D(s) (eta^ - u_base)(s),  D(s) = 1/s,
                eta^ = omega^ u + theta^^T phi_3 + sigma^
so at low frequency the estimated effective input equals the baseline's (the plant behaves as the
design model under u_base), through C(s) = omega k / (s + omega k) (the book's u_ad = -k D (eta^ -
k_g r), with k_g r replaced by the baseline). v is the saturated command. With x~ = x^ - x, V =
x~^T P x~ + (|theta~|^2 + omega~^2 + sigma~^2) / Gamma gives V_dot = -x~^T Q x~ (<= with projection)
for constant parameters in the bounds (the book's Lemma 2.2.2). Projection: each estimate kept in
its box (the discontinuous projection per entry, applied as a clip after each sample's Euler step).

The filter's bandwidth k is chosen for a stated delay margin (``delay_margin_s``, default 0.1 s):
in the fast-adaptation limit the estimator returns the actual effective input, eta^ = F v (v the
fin command, F = 1/(tau s + 1) the fin lag), so with G = (sI - A)^-1 b the loop broken at the
command is L(s) = k_m^T G F + (k / s) F (1 + k_m^T G); k is the largest for which L e^{-sT/2}
(the sample-and-hold's half period) keeps the margin (:func:`design_bandwidth`). Sampled at T:
predictor and filter exactly (zero-order hold of their inputs), adaptation by Euler.

The law is written once, in :func:`_law_step`, for :class:`L1` (``One``) and :class:`L1Batch` (``Many``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_continuous_are, solve_continuous_lyapunov

from .base import (Controller, ControllerBatch, DEFAULT_RATE_HZ, Many, One, SettingsError, as_matrix,
                   check_positive, require_positive_definite)


@dataclass
class L1Settings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None
    gamma: float = 1000.0                # adaptation gain Gamma: fast (real-loop delay margin within 5 % of the prediction)
    q: object = 1.0                      # Q of the predictor's Lyapunov equation
    delay_margin_s: float = 0.1          # the filter is designed for this delay margin (module docstring)
    bandwidth_rad_s: float | None = None # k given directly instead of designed
    actuator_tau_s: float = 0.1          # the fin lag the design accounts for (the plant's default, FinConfig)
    max_depth_error_m: float = 0.6       # baseline k_m: Bryson's rule, as controllers/lqr.py
    max_pitch_deg: float = 11.0
    omega_bounds: list = (0.25, 4.0)     # fin effectiveness factor omega^
    theta_bound: float = 3.0             # |theta^_i| <= theta_bound max(|k_m,i|, 0.1), i = w, q, theta
    sigma_bound_fraction: float = 1.0    # |sigma^| <= this times the fin limit (rad)


def loop_gain(model, k_m, k, tau_s, s):
    """L(s) of the fast-adaptation limit (module docstring) at complex frequencies ``s`` (array)."""
    s = np.atleast_1d(np.asarray(s, dtype=complex))
    g = np.linalg.solve(s[:, None, None] * np.eye(4)[None] - model.A[None], np.broadcast_to(model.B, (len(s), 4, 1)))[..., 0]
    kg = g @ k_m
    f = 1.0 / (tau_s * s + 1.0)
    return kg * f + (k / s) * f * (1.0 + kg)


def delay_margin(model, k_m, k, tau_s, extra_delay_s=0.0, w_hi=200.0):
    """Delay margin (s) of L(s) e^{-s extra} from its gain crossovers on a fine grid (inf: none)."""
    w = np.logspace(-3, math.log10(w_hi), 6000)
    lv = loop_gain(model, k_m, k, tau_s, 1j * w) * np.exp(-1j * w * extra_delay_s)
    lm = np.log(np.abs(lv))
    best = math.inf
    for i in np.flatnonzero(np.diff(np.sign(lm)) != 0):
        t = lm[i] / (lm[i] - lm[i + 1])  # interpolate the crossover in the grid interval
        wc = w[i] * (w[i + 1] / w[i]) ** t
        lag = (float(np.angle(loop_gain(model, k_m, k, tau_s, [1j * wc])[0] * np.exp(-1j * wc * extra_delay_s)))
               + math.pi) % (2 * math.pi)
        best = min(best, lag / wc)
    return best


def design_bandwidth(model, k_m, tau_s, period_s, target_s):
    """The largest k in [0.01, 100] rad/s whose predicted delay margin (half a period added) is at
    least ``target_s``: the first failure on a logarithmic scan up from 0.01 (the margin falls as k
    grows; past the loop's stability the crossover formula means nothing, so the scan never skips
    ahead), then bisection on log k between it and the last success."""
    def ok(k):
        return delay_margin(model, k_m, k, tau_s, period_s / 2) >= target_s

    grid = np.logspace(-2, 2, 41)
    if not ok(grid[0]):
        raise SettingsError(f"l1: no filter bandwidth gives a delay margin of {target_s:g} s on this design "
                            f"model (even k = {grid[0]:g} rad/s gives "
                            f"{delay_margin(model, k_m, grid[0], tau_s, period_s / 2):.3g} s)")
    bad = next((i for i, k in enumerate(grid) if not ok(k)), None)
    if bad is None:
        return float(grid[-1])
    lo, hi = float(grid[bad - 1]), float(grid[bad])
    for _ in range(30):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


PHI3 = (0, 1, 3)  # w, q, theta: the states the plant's uncertainty multiplies


def _law_step(k, ops, x, depth_cmd_m):
    """One control period of L1 for ``k`` (an L1 with ops = One, an L1Batch with Many): adaptation
    on the predictor error, the command, the filter and the predictor's update. Returns u (unsaturated)."""
    T = k.period_s
    if not ops.every(k.started):
        k.xhat = ops.pick_rows(k.started, k.xhat, x)
        k.started = ops.pick(k.started, k.started, True)
    phi = ops.minus_z(x, depth_cmd_m)
    phi3 = x[..., PHI3]
    y = ops.dot(k.xhat - x, k.pb)
    rate = k.gamma * T * y
    k.theta = np.minimum(np.maximum(k.theta - ops.sv(rate, phi3), k.theta_lo), k.theta_hi)
    k.omega = ops.clip(k.omega - rate * k.v, k.omega_lo, k.omega_hi)
    k.sigma = ops.clip(k.sigma - rate, k.sigma_lo, k.sigma_hi)
    k.u_base = u_base = -ops.dot(k.k_m, phi)
    u = u_base + k.u_ad
    k.v = v = ops.saturate(k, u)
    est = ops.dot(k.theta, phi3) + k.sigma
    rest = (k.omega - 1.0) * u_base + est          # eta^ - u_base = omega^ u_ad + rest
    decay = np.exp(-k.bandwidth * k.omega * T)
    k.u_ad = decay * k.u_ad - (1.0 - decay) * rest / k.omega
    s = ops.dot(k.k_m, phi) + k.omega * v + est
    xi = ops.minus_z(k.xhat, depth_cmd_m)
    k.xhat = ops.minus_z(ops.mv(k.phi_m, xi) + ops.sv(s, k.gam_m), -depth_cmd_m)
    return u


class L1(Controller):
    name = "l1"
    Settings = L1Settings

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_positive(self.name, gamma=st.gamma, delay_margin_s=st.delay_margin_s, max_depth_error_m=st.max_depth_error_m,
                       max_pitch_deg=st.max_pitch_deg, theta_bound=st.theta_bound,
                       sigma_bound_fraction=st.sigma_bound_fraction)
        if st.actuator_tau_s < 0:
            raise SettingsError(f"{self.name}: setting 'actuator_tau_s' must be >= 0, got {st.actuator_tau_s!r}")
        ob = list(st.omega_bounds)
        if len(ob) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in ob) \
                or not 0 < ob[0] < 1 < ob[1]:
            raise SettingsError(f"{self.name}: setting 'omega_bounds' must be [lo, hi] with 0 < lo < 1 < hi, got {st.omega_bounds!r}")
        a, b = model.A, model.B
        qb = np.diag([0.0, 0.0, 1.0 / st.max_depth_error_m**2, 1.0 / math.radians(st.max_pitch_deg) ** 2])
        r = 1.0 / self.fin_limit_rad**2
        try:
            pr = solve_continuous_are(a, b, qb, np.array([[r]]))
        except (np.linalg.LinAlgError, ValueError) as e:
            raise SettingsError(f"{self.name}: Riccati equation has no stabilising solution: {e}") from None
        self.k_m = (b.T @ pr / r).ravel()
        self.A_m = a - b @ self.k_m[None, :]
        qm = as_matrix(self.name, "q", st.q, 4)
        require_positive_definite(self.name, "q", qm)
        self.P = solve_continuous_lyapunov(self.A_m.T, -qm)
        self.pb = self.P @ b[:, 0]
        if st.bandwidth_rad_s is not None:
            check_positive(self.name, bandwidth_rad_s=st.bandwidth_rad_s)
            self.bandwidth = float(st.bandwidth_rad_s)
        else:
            self.bandwidth = design_bandwidth(model, self.k_m, st.actuator_tau_s, self.period_s, st.delay_margin_s)
        self.predicted_delay_margin_s = delay_margin(model, self.k_m, self.bandwidth, st.actuator_tau_s, self.period_s / 2)
        big = np.zeros((5, 5))
        big[:4, :4], big[:4, 4] = self.A_m, b[:, 0]
        e = expm(big * self.period_s)
        self.phi_m, self.gam_m = e[:4, :4], e[:4, 4]
        self.gamma = float(st.gamma)
        self.theta_hi = st.theta_bound * np.maximum(np.abs(self.k_m[list(PHI3)]), 0.1)
        self.theta_lo = -self.theta_hi
        self.omega_lo, self.omega_hi = float(ob[0]), float(ob[1])
        self.sigma_hi = st.sigma_bound_fraction * self.fin_limit_rad
        self.sigma_lo = -self.sigma_hi
        self.reset()

    def reset(self) -> None:
        self.xhat = np.zeros(4)
        self.theta = np.zeros(3)
        self.omega, self.sigma, self.u_ad, self.v, self.u_base = 1.0, 0.0, 0.0, 0.0, 0.0
        self.started = False

    def _step(self, t_s, x, depth_cmd_m):
        return _law_step(self, One, x, depth_cmd_m)

    def lyapunov(self, x_tilde, theta_tilde, omega_tilde, sigma_tilde) -> float:
        """V = x~^T P x~ + (|theta~|^2 + omega~^2 + sigma~^2) / Gamma."""
        return float(x_tilde @ self.P @ x_tilde + (theta_tilde @ theta_tilde + omega_tilde**2 + sigma_tilde**2) / self.gamma)

    def telemetry(self):
        return {"omega_hat": self.omega, "sigma_hat_rad": self.sigma, "u_ad_rad": self.u_ad,
                "theta_hat_norm": float(math.sqrt(self.theta @ self.theta))}

    def state_vector(self) -> np.ndarray:
        """[x^ (4), theta^ (3), omega^, sigma^ (rad), u_ad (rad), last fin command v (rad), started (0/1)]."""
        return np.concatenate((self.xhat, self.theta, [self.omega, self.sigma, self.u_ad, self.v,
                                                       float(self.started)]))

    def load_state_vector(self, v) -> None:
        v = np.asarray(v, dtype=float)
        self.xhat, self.theta = v[:4].copy(), v[4:7].copy()
        self.omega, self.sigma, self.u_ad, self.v = (float(s) for s in v[7:11])
        self.started = bool(v[11] > 0.5)

    @classmethod
    def batch(cls, controllers):
        return L1Batch(controllers)


class L1Batch(ControllerBatch):
    """:func:`_law_step` over a batch (each controller its own design)."""

    def __init__(self, controllers):
        super().__init__(controllers)
        self.settings, self.fin_limit_rad = controllers[0].settings, self.lim
        for name in ("k_m", "pb", "phi_m", "gam_m", "theta_lo", "theta_hi"):
            setattr(self, name, self.stack(name))
        for name in ("gamma", "bandwidth", "omega_lo", "omega_hi", "sigma_lo", "sigma_hi"):
            setattr(self, name, self.stack(name))
        self.reset()

    def reset(self):
        n = self.n
        self.xhat, self.theta = np.zeros((n, 4)), np.zeros((n, 3))
        self.omega, self.sigma, self.u_ad, self.v, self.u_base = (np.ones(n), np.zeros(n), np.zeros(n),
                                                                   np.zeros(n), np.zeros(n))
        self.started = np.zeros(n, dtype=bool)

    def control(self, t_s, x, depth_cmd_m):
        return self.clip(_law_step(self, Many, x, np.asarray(depth_cmd_m, dtype=float)))

    def telemetry(self):
        return {"omega_hat": self.omega, "sigma_hat_rad": self.sigma, "u_ad_rad": self.u_ad,
                "theta_hat_norm": np.sqrt(np.sum(self.theta**2, axis=1))}
