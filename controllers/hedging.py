"""Pseudo-control hedging of the stern plane's first-order lag and saturation (Johnson & Calise).

The reference model is moved by what the fin does not deliver, so the adaptive laws do not try to
learn the actuator: without it, the 0.1 s lag makes the MRAC adaptation diverge (docs/controllers.md).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm



def hedge_lag_response(am: np.ndarray, b: np.ndarray, tau_s: float, period_s: float):
    """(g, d): the reference state moved by int_0^T e^{A_m (T - s)} B e^{-s/tau} ds per unit initial fin
    error, and the fin error's decay e^{-T/tau} over one sample (g = 0, d = 0 for an instant fin)."""
    if tau_s <= 0:
        return np.zeros(4), 0.0
    big = np.zeros((5, 5))
    big[:4, :4], big[:4, 4], big[4, 4] = am, b[:, 0], -1.0 / tau_s
    e = expm(big * period_s)
    return e[:4, 4], float(e[4, 4])
