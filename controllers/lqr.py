"""LQR with integrated depth error, from scipy's continuous Riccati solver.

Augmented state [w, q, z - z_c, theta, integral(z - z_c)], u = -K_aug x_aug. Weights by Bryson's
rule, each 1 / (its largest acceptable value)^2: depth error ``max_depth_error_m`` (0.6 m), pitch
``max_pitch_deg`` (11 deg), the integral ``max_integral_m_s`` (50 m s), and R from the fin limit of
the design model. So the design scales with the fin's authority (through B) and its limit, on any
design model; no grid tuned on another plant. The depth and pitch limits follow the evaluation
issue's retuned LQR (Q = diag(0, 0, 0.3, 3), R = 2 is Bryson with 0.6 m, 11 deg and a 0.7 rad fin);
the integral's limit was chosen on the nominal nonlinear step (6 and 20 m s overshoot 6.6 and 2.8 %,
50 m s 1.8 %), the one figure picked on a plant. (The earlier weights, Q = diag(0, 0, 0.3, 3, 0.003) and
R = 30, were tuned on Prestero's Table 9.3 and kept on a design model with 2.3x less fin authority:
``q`` and ``r`` still set weights explicitly.) Anti-windup: conditional integration, and only
within |e| < integral_zone_m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_continuous_are

from .base import (Controller, ControllerBatch, DEFAULT_RATE_HZ, SettingsError, as_matrix, check_positive,
                   require_positive_definite, rowdot)


@dataclass
class LQRSettings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None
    q: list | None = None          # [w, q, z, theta, integral] weights; None: Bryson's rule below
    r: float | None = None         # None: 1 / fin_limit^2
    max_depth_error_m: float = 0.6
    max_pitch_deg: float = 11.0
    max_integral_m_s: float = 50.0
    integral: bool = True
    integral_zone_m: float = 0.5    # integrate only while |depth error| < this (limits step overshoot)


class LQR(Controller):
    name = "lqr"
    Settings = LQRSettings

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_positive(self.name, max_depth_error_m=st.max_depth_error_m, max_pitch_deg=st.max_pitch_deg,
                       max_integral_m_s=st.max_integral_m_s)
        q = st.q if st.q is not None else [0.0, 0.0, 1.0 / st.max_depth_error_m**2,
                                           1.0 / math.radians(st.max_pitch_deg) ** 2, 1.0 / st.max_integral_m_s**2]
        r = st.r if st.r is not None else 1.0 / self.fin_limit_rad**2
        check_positive(self.name, r=r)
        self.r = r
        n = 5 if st.integral else 4
        qm = as_matrix(self.name, "q", q if st.integral else list(q)[:4], n)
        require_positive_definite(self.name, "q", qm, semi=True)
        a = np.zeros((n, n))
        a[:4, :4] = model.A
        b = np.zeros((n, 1))
        b[:4] = model.B
        if st.integral:
            a[4, 2] = 1.0
        try:
            p = solve_continuous_are(a, b, qm, np.array([[r]]))
        except (np.linalg.LinAlgError, ValueError) as e:
            raise SettingsError(f"{self.name}: Riccati equation has no stabilising solution: {e}") from None
        self.K = (b.T @ p / r).ravel()
        self.closed_loop_poles = np.linalg.eigvals(a - b @ self.K[None, :])
        self._k = [float(v) for v in self.K]  # u = -K x_aug summed left to right (as LQRBatch)
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0

    def _step(self, t_s, x, depth_cmd_m):
        e = x[2] - depth_cmd_m
        k = self._k
        u = -(k[0] * x[0] + k[1] * x[1] + k[2] * e + k[3] * x[3] + (k[4] * self.integral if len(k) == 5 else 0.0))
        if len(k) == 5:
            saturated = abs(u) >= self.fin_limit_rad
            # integrate unless the fin is saturated and integrating would push it further
            if abs(e) < self.settings.integral_zone_m and not (saturated and np.sign(-self.K[4] * e) == np.sign(u)):
                self.integral += e * self.period_s
        return u

    def telemetry(self):
        return {"integral_m_s": self.integral}

    def frozen_feedback(self):
        return -self.K[:4], (-float(self.K[4]) if len(self.K) == 5 else 0.0)

    @classmethod
    def batch(cls, controllers):
        return LQRBatch(controllers)


class LQRBatch(ControllerBatch):
    """:meth:`LQR._step` over a batch (each controller its own K)."""

    def __init__(self, controllers):
        super().__init__(controllers)
        self.K = self.stack("K")
        self.zone = controllers[0].settings.integral_zone_m
        self.reset()

    def reset(self):
        self.integral = np.zeros(self.n)

    def control(self, t_s, x, depth_cmd_m):
        e = x[:, 2] - depth_cmd_m
        xa = np.column_stack((x[:, 0], x[:, 1], e, x[:, 3], self.integral))[:, :self.K.shape[1]]
        u = -rowdot(self.K, xa)
        if self.K.shape[1] == 5:
            saturated = np.abs(u) >= self.lim
            grow = (np.abs(e) < self.zone) & ~(saturated & (np.sign(-self.K[:, 4] * e) == np.sign(u)))
            self.integral = np.where(grow, self.integral + e * self.period_s, self.integral)
        return self.clip(u)

    def telemetry(self):
        return {"integral_m_s": self.integral}
