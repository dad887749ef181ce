"""Cascade PID (Prestero 2001, Sec. 9.4 structure): depth -> pitch command -> stern plane.

Outer loop: theta_c = -(kp e + ki integral e), e = z_c - z, limited to +-theta_max (diving needs
bow-down, theta < 0). Inner loop: delta_s = k_theta (theta - theta_c) + k_q q. Gains are designed
from the linear model: with w quasi-steady (w_dot = 0), q_dot = a_q q + a_theta theta + b delta_s,
and the inner loop is placed at (zeta_pitch, omega_pitch); the outer loop crosses at
omega_depth, kp = omega_depth / U, ki = kp omega_depth / 4. Anti-windup: the integrator stops while
the pitch command or the fin saturates and the error would drive it further, and outside a
zone of |e| < integral_zone_m (so a large step does not wind it up).

The law is written once, in :func:`_law_step`: :class:`CascadePID` and the vectorised
:class:`PIDBatch` both call it, with the primitives of controllers.base (``One``, ``Many``: clips
and per-row choice, no law in them). The two paths do the same operations in the same order, so
they agree bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .base import Controller, ControllerBatch, DEFAULT_RATE_HZ, Many, One, check_positive


@dataclass
class PIDSettings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None
    omega_pitch: float = 2.0        # rad/s, inner loop natural frequency
    zeta_pitch: float = 0.9
    omega_depth: float = 0.4        # rad/s, outer loop
    theta_max_deg: float = 25.0
    integral: bool = True
    integral_zone_m: float = 0.5    # integrate only while |depth error| < this (limits step overshoot)


def _law_constants(k):
    """What the law needs beyond the gains: -theta_max, and whether it integrates (k_i = 0 exactly
    where ``integral = false``, a setting a batch shares)."""
    k._theta_lo = -k.theta_max
    k._integrating = bool(np.all(k.ki != 0))
    k._zone = k.settings.integral_zone_m


def _law_step(k, ops, x, depth_cmd_m):
    """One control period of the cascade for ``k`` (a CascadePID with ``ops`` = One, or a PIDBatch
    with Many): the pitch command, the fin command (unsaturated, returned) and the conditional
    integration of the depth error."""
    _, q, z, theta = ops.columns(x)
    e = depth_cmd_m - z
    raw = -(k.kp * e + k.ki * k.integral)
    theta_c = ops.clip(raw, k._theta_lo, k.theta_max)
    u = k.k_theta * (theta - theta_c) + k.k_q * q
    if k._integrating:
        # hold the integrator outside |e| < zone, and while the pitch command or the fin saturates
        # if the error would grow it
        saturated = (theta_c != raw) | (abs(u) >= k.fin_limit_rad)
        hold = (abs(e) >= k._zone) | (saturated & (e * k.integral > 0))
        k.integral = ops.pick(hold, k.integral, k.integral + e * k.period_s)
    k.theta_cmd = theta_c
    return u


class CascadePID(Controller):
    name = "pid"
    Settings = PIDSettings

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_positive(self.name, omega_pitch=st.omega_pitch, zeta_pitch=st.zeta_pitch,
                       omega_depth=st.omega_depth, theta_max_deg=st.theta_max_deg)
        a, b = model.A, model.B[:, 0]
        # eliminate w with w_dot = 0: w = -(a01 q + a03 theta + b0 delta) / a00
        c = -1.0 / a[0, 0]
        a_q = a[1, 1] + a[1, 0] * c * a[0, 1]
        a_th = a[1, 3] + a[1, 0] * c * a[0, 3]
        b_q = b[1] + a[1, 0] * c * b[0]
        self.k_theta = float(-(st.omega_pitch**2 + a_th) / b_q)  # (floats: the law runs in floats)
        self.k_q = float(-(2 * st.zeta_pitch * st.omega_pitch + a_q) / b_q)
        self.kp = st.omega_depth / model.U
        self.ki = self.kp * st.omega_depth / 4 if st.integral else 0.0
        self.theta_max = math.radians(st.theta_max_deg)
        _law_constants(self)
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.theta_cmd = 0.0

    def _step(self, t_s, x, depth_cmd_m):
        return _law_step(self, One, x, depth_cmd_m)

    def telemetry(self):
        return {"theta_cmd_rad": self.theta_cmd, "integral_m_s": self.integral}

    def state_vector(self) -> np.ndarray:
        """[integral of depth error (m s)], or [] without the integral (theta_cmd is an output)."""
        return np.array([self.integral] if self._integrating else [], dtype=float)

    def load_state_vector(self, v) -> None:
        if self._integrating:
            self.integral = float(v[0])

    def frozen_feedback(self):
        # theta_c = -(kp (u_m - z) + ki int(u_m - z)), unsaturated: u = k_theta theta + k_q q - k_theta theta_c
        return np.array([0.0, self.k_q, -self.k_theta * self.kp, self.k_theta]), -self.k_theta * self.ki

    @classmethod
    def batch(cls, controllers):
        return PIDBatch(controllers)


class PIDBatch(ControllerBatch):
    """:func:`_law_step` over a batch (each controller its own gains)."""

    def __init__(self, controllers):
        super().__init__(controllers)
        self.settings, self.fin_limit_rad = controllers[0].settings, self.lim
        self.kp, self.ki = self.stack("kp"), self.stack("ki")
        self.k_theta, self.k_q, self.theta_max = self.stack("k_theta"), self.stack("k_q"), self.stack("theta_max")
        _law_constants(self)
        self.reset()

    def reset(self):
        self.integral = np.zeros(self.n)
        self.theta_cmd = np.zeros(self.n)

    def control(self, t_s, x, depth_cmd_m):
        return self.clip(_law_step(self, Many, x, depth_cmd_m))

    def telemetry(self):
        return {"theta_cmd_rad": self.theta_cmd, "integral_m_s": self.integral}
