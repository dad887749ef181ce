"""What MRAC and NN-MRAC share: the reference model, its Lyapunov matrix, the ideal gains, its
sampled update and the actuator hedge."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from auv_sim.vehicle.linear import zoh

from . import reference_model as ref
from .base import SettingsError, as_matrix, check_nonnegative, matvec, require_positive_definite, rowdot
from .hedging import ActuatorHedge


class ReferenceLoop:
    """Reference model x_m (sampled exactly at ``period_s``), P from P A_m + A_m^T P = -Q, the ideal
    gains K_x0 = B°(A_m - A), K_u0 = B° B_m, and y_e = B^T P (x - x_m)."""

    def __init__(self, owner: str, model, settings: ref.ReferenceSettings, q, fin_limit_rad: float,
                 period_s: float, actuator_tau_s: float):
        q = as_matrix(owner, "q", q, 4)
        require_positive_definite(owner, "q", q)
        check_nonnegative(owner, actuator_tau_s=actuator_tau_s)
        self.model = model
        self.ref = settings.build(model, fin_limit_rad, owner)
        am = self.ref.Am
        if np.linalg.eigvals(am).real.max() >= 0:
            raise SettingsError(f"{owner}: the reference model is not stable")
        self.Q = q
        self.P = solve_continuous_lyapunov(am.T, -q)
        bpinv = np.linalg.pinv(model.B)
        self.Kx0 = (bpinv @ (am - model.A)).ravel()   # = -K for a designed model
        self.Ku0 = float((bpinv @ self.ref.Bm)[0, 0])  # = K_z
        self.phi, self.gam = zoh(am, self.ref.Bm, period_s)
        self._g = np.ascontiguousarray(self.gam[:, 0])
        self.hedge = ActuatorHedge(am, model.B, actuator_tau_s, period_s)
        self._pb = self.P @ model.B[:, 0]
        self.reset()

    def reset(self) -> None:
        self.x_m = np.zeros(4)
        self.z_m = 0.0  # reference depth at the current sample (before the update)
        self.hedge.reset()

    def output_error(self, x: np.ndarray, x_m: np.ndarray | None = None) -> float:
        """y_e = B^T P (x - x_m), the hyperstable block's scalar output."""
        return float(self._pb @ (x - (self.x_m if x_m is None else x_m)))

    def advance(self, u_m: float, u: float, u_sat: float, *, hedge_saturation: bool, hedge_lag: bool) -> None:
        """Move x_m one sample under command u_m, hedged by what the fin did not deliver of u."""
        self.z_m = float(self.x_m[2])
        self.x_m = self.phi @ self.x_m + self._g * u_m
        dx = self.hedge.correction(u, u_sat, saturation=hedge_saturation, lag=hedge_lag)
        if dx is not None:
            self.x_m += dx


class ReferenceLoopBatch:
    """:class:`ReferenceLoop`'s sampled update and output error over a batch of loops."""

    def __init__(self, loops: "list[ReferenceLoop]"):
        self.phi = np.array([lp.phi for lp in loops])
        self.g = np.array([lp._g for lp in loops])
        self.pb = np.array([lp._pb for lp in loops])
        self.gam_b = np.array([lp.hedge._gam_b[:, 0] for lp in loops])
        self.lag_gain = np.array([lp.hedge._gain for lp in loops])
        self.lag_decay = np.array([lp.hedge._decay for lp in loops])
        self.n = len(loops)
        self.reset()

    def reset(self) -> None:
        self.x_m = np.zeros((self.n, 4))
        self.z_m = np.zeros(self.n)
        self.fin_model = np.zeros(self.n)

    def output_error(self, x: np.ndarray) -> np.ndarray:
        return rowdot(self.pb, x - self.x_m)

    def advance(self, u_m, u, u_sat, *, hedge_saturation: bool, hedge_lag: bool) -> None:
        self.z_m = self.x_m[:, 2].copy()
        self.x_m = matvec(self.phi, self.x_m) + self.g * u_m[:, None]
        if hedge_saturation:
            self.x_m += np.where((u_sat != u)[:, None], self.gam_b * (u_sat - u)[:, None], 0.0)
        if hedge_lag:
            self.x_m += self.lag_gain * (self.fin_model - u_sat)[:, None]
            self.fin_model = u_sat + (self.fin_model - u_sat) * self.lag_decay
