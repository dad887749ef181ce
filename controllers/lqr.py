"""LQR with integrated depth error, from scipy's continuous Riccati solver.

Augmented state [w, q, z - z_c, theta, integral(z - z_c)], u = -K_aug x_aug. Default weights
Q = diag(0, 0, 0.3, 3, 0.003), R = 30 (from Q = diag(0, 0, 0.3, 1), R = 30, which settles in about 5.5 s
with 11.5 deg of fin on Prestero Table 9.3, plus a pitch weight of 3 against the integrator's overshoot). Anti-windup: conditional integration, and only within |e| < integral_zone_m.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_continuous_are

from .base import (Controller, ControllerBatch, DEFAULT_RATE_HZ, SettingsError, as_matrix, check_positive,
                   require_positive_definite, rowdot)


@dataclass
class LQRSettings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None
    q: list = field(default_factory=lambda: [0.0, 0.0, 0.3, 3.0, 0.003])  # [w, q, z, theta, integral]
    r: float = 30.0
    integral: bool = True
    integral_zone_m: float = 0.5    # integrate only while |depth error| < this (limits step overshoot)


class LQR(Controller):
    name = "lqr"
    Settings = LQRSettings

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_positive(self.name, r=st.r)
        n = 5 if st.integral else 4
        qm = as_matrix(self.name, "q", st.q if st.integral else list(st.q)[:4], n)
        require_positive_definite(self.name, "q", qm, semi=True)
        a = np.zeros((n, n))
        a[:4, :4] = model.A
        b = np.zeros((n, 1))
        b[:4] = model.B
        if st.integral:
            a[4, 2] = 1.0
        try:
            p = solve_continuous_are(a, b, qm, np.array([[st.r]]))
        except (np.linalg.LinAlgError, ValueError) as e:
            raise SettingsError(f"{self.name}: Riccati equation has no stabilising solution: {e}") from None
        self.K = (b.T @ p / st.r).ravel()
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
