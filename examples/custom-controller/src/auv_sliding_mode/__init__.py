"""Sliding-mode depth control for auv-sim, after Healey & Lienard (1993), "Multivariable sliding mode
control for autonomous diving and steering of unmanned underwater vehicles", IEEE J. Oceanic Eng.
18(3): 327-339: on the linear model x_dot = A x + B delta_s, a state feedback K places one closed-loop
pole at 0 and the others at ``poles``; the sliding surface s = p.e is the left eigenvector p of that
zero pole (p.B = 1), so s_dot = p.B u_switch, and u = -K e - eta sat(s / boundary) drives s to 0 at
the rate eta (rad/s of fin per unit s) with a boundary layer against chatter. e = x - [0, 0, z_c, 0].

Not shipped by auv-sim: it is the plug-in contract's example (docs/controllers.md, "Writing your
own controller"). The defaults were chosen on lqr-step's nominal nonlinear plant (settling 7.6 s,
overshoot 0.7 %); the scenario beside this package states what it requires of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.signal import place_poles


@dataclass
class Settings:
    poles: list = field(default_factory=lambda: [-0.8, -1.0, -1.2])  # rad/s, the sliding dynamics
    eta: float = 1.0        # reaching gain (rad of fin at |s| >= boundary)
    boundary: float = 0.2   # boundary layer of s


class SlidingMode:
    """The plug-in: __init__(model, settings), reset(), step(t_s, x, depth_cmd_m) -> fin (rad)."""

    Settings = Settings
    rate_hz = 50.0

    def __init__(self, model, settings: Settings):
        poles = settings.poles
        if len(poles) != 3 or not all(isinstance(p, (int, float)) and not isinstance(p, bool) and p < 0
                                      for p in poles):
            raise ValueError(f"poles must be 3 negative numbers (rad/s), got {poles!r}")
        if not (settings.eta > 0 and settings.boundary > 0):
            raise ValueError(f"eta and boundary must be positive, got {settings.eta!r}, {settings.boundary!r}")
        if len(set(poles)) != 3:
            raise ValueError(f"poles must be distinct (place_poles), got {poles!r}")
        a, b = model.A, model.B
        self.k = place_poles(a, b, [0.0, *poles]).gain_matrix.ravel()
        w, v = np.linalg.eig((a - b @ self.k[None, :]).T)
        p = np.real(v[:, np.argmin(np.abs(w))])
        self.p = p / float(p @ b[:, 0])
        self.eta, self.boundary = float(settings.eta), float(settings.boundary)
        self.reset()

    def reset(self) -> None:
        self.s = 0.0

    def step(self, t_s: float, x: np.ndarray, depth_cmd_m: float) -> float:
        e = x.copy()
        e[2] -= depth_cmd_m
        self.s = float(self.p @ e)
        return float(-self.k @ e - self.eta * min(max(self.s / self.boundary, -1.0), 1.0))

    def telemetry(self) -> dict[str, float]:
        return {"sliding_surface": self.s}

    def frozen_feedback(self):
        """Inside the boundary layer the law is linear: u = -(K + eta/boundary p) x (margins)."""
        return -(self.k + self.eta / self.boundary * self.p), 0.0
