"""Pseudo-control hedging of the stern plane's first-order lag and saturation (Johnson & Calise).

The reference model is moved by what the fin does not deliver, so the adaptive laws do not try to
learn the actuator: without it, the 0.1 s lag makes the MRAC adaptation diverge (docs/controllers.md).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from auv_sim.vehicle.linear import zoh


def hedge_lag_response(am: np.ndarray, b: np.ndarray, tau_s: float, period_s: float):
    """(g, d): the reference state moved by int_0^T e^{A_m (T - s)} B e^{-s/tau} ds per unit initial fin
    error, and the fin error's decay e^{-T/tau} over one sample (g = 0, d = 0 for an instant fin)."""
    if tau_s <= 0:
        return np.zeros(4), 0.0
    big = np.zeros((5, 5))
    big[:4, :4], big[:4, 4], big[4, 4] = am, b[:, 0], -1.0 / tau_s
    e = expm(big * period_s)
    return e[:4, 4], float(e[4, 4])


class ActuatorHedge:
    """Pseudo-control hedging of the fin's first-order lag (and optionally its saturation).

    Over one sample the fin goes delta(t) = u_sat + (delta_0 - u_sat) e^(-t/tau) while the ideal
    plant would get u; :meth:`correction` is the resulting change of the reference state."""

    def __init__(self, am: np.ndarray, b: np.ndarray, tau_s: float, period_s: float):
        _, self._gam_b = zoh(am, b, period_s)
        self._gain, self._decay = hedge_lag_response(am, b, tau_s, period_s)
        self.fin_model = 0.0

    def reset(self) -> None:
        self.fin_model = 0.0

    def correction(self, u: float, u_sat: float, *, saturation: bool, lag: bool) -> np.ndarray | None:
        """The change of the reference state, or None where it is exactly zero (nothing to add)."""
        dx = self._gam_b[:, 0] * (u_sat - u) if saturation and u_sat != u else None
        if lag:
            d_lag = self._gain * (self.fin_model - u_sat)
            dx = d_lag if dx is None else dx + d_lag
            self.fin_model = u_sat + (self.fin_model - u_sat) * self._decay
        return dx
