"""What MRAC and NN-MRAC share: the reference model, its Lyapunov matrix, the ideal gains, its
sampled update and the actuator hedge.

The reference loop's law is written once, in :func:`output_error` and :func:`advance`; the scalar
controllers call them with their scalar primitives, the batches with their batched ones (``ops``:
controllers.base's ``One`` and ``Many``). :class:`ReferenceLoop` (one design) and
:class:`ReferenceLoopBatch` (many, stacked) hold only the constants and the state.

Over one sample T, with the fin lag tau and the modelled fin delta:
    y_e = B^T P (x - x_m)
    x_m+ = A_d x_m + g_m u_m + [saturation hedge] g_B (u_sat - u) + [lag hedge] g_lag (delta - u_sat)
    delta+ = u_sat + (delta - u_sat) e^(-T/tau)
with A_d = e^(A_m T), g_m = int_0^T e^(A_m s) ds B_m, g_B the same for B, and g_lag =
int_0^T e^(A_m (T - s)) B e^(-s/tau) ds (controllers/hedging.py); the terms are added left to right.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from auv_sim.vehicle.linear import zoh

from . import reference_model as ref
from .base import SettingsError, as_matrix, check_nonnegative, require_positive_definite
from .hedging import hedge_lag_response


def output_error(lp, ops, x, x_m=None):
    """y_e = B^T P (x - x_m), the hyperstable block's scalar output (each row's); x_m: the loop's own
    reference state unless given."""
    return ops.dot(lp.pb, x - (lp.x_m if x_m is None else x_m))


def advance(lp, ops, u_m, u, u_sat, *, hedge_saturation: bool, hedge_lag: bool) -> None:
    """Move x_m one sample under command u_m, hedged by what the fin did not deliver of u: its
    saturation (u_sat - u, where it saturated) and its lag (the modelled fin against u_sat). z_m
    keeps the reference depth at the sample before the update."""
    lp.z_m = ops.z(lp.x_m)
    x_m = ops.mv(lp.phi, lp.x_m) + ops.sv(u_m, lp.g)
    if hedge_saturation and not ops.idle(u_sat != u):
        x_m = x_m + ops.sv(u_sat - u, lp.gam_b)  # zero where the fin did not saturate
    if hedge_lag:
        x_m = x_m + ops.sv(lp.fin_model - u_sat, lp.lag_gain)
        lp.fin_model = u_sat + (lp.fin_model - u_sat) * lp.lag_decay
    lp.x_m = x_m


def command(k, ops, u_m, u):
    """The end of a control period for controller ``k`` on its reference loop (``k.loop``): the fin
    command within the fin limit, whether it saturated (``k.saturated``), and :func:`advance` with
    k's hedges. Returns the saturated command."""
    u_sat = ops.saturate(k, u)
    k.saturated = u_sat != u
    advance(k.loop, ops, u_m, u, u_sat, hedge_saturation=k._hedge_saturation, hedge_lag=k.settings.actuator_hedge)
    return u_sat


class ReferenceLoop:
    """Reference model x_m (sampled exactly at ``period_s``), P from P A_m + A_m^T P = -Q, the ideal
    gains K_x0 = B°(A_m - A), K_u0 = B° B_m, and the hedge's constants; stepped by :func:`advance`."""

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
        self.g = np.ascontiguousarray(self.gam[:, 0])
        self.gam_b = np.ascontiguousarray(zoh(am, model.B, period_s)[1][:, 0])
        self.lag_gain, self.lag_decay = hedge_lag_response(am, model.B, actuator_tau_s, period_s)
        self.pb = self.P @ model.B[:, 0]
        self.reset()

    def reset(self) -> None:
        self.x_m = np.zeros(4)
        self.z_m = 0.0  # reference depth at the current sample (before the update)
        self.fin_model = 0.0

    def state_vector(self) -> np.ndarray:
        """[x_m (4), modelled fin (rad)]: what the next sample reads (z_m is recomputed by it)."""
        return np.append(self.x_m, self.fin_model)

    def load_state_vector(self, v: np.ndarray) -> None:
        self.x_m, self.fin_model = np.array(v[:4], dtype=float), float(v[4])


class ReferenceLoopBatch:
    """:class:`ReferenceLoop`'s constants and state over a batch of loops (the batch first)."""

    def __init__(self, loops: "list[ReferenceLoop]"):
        for name in ("phi", "g", "pb", "gam_b", "lag_gain", "lag_decay"):
            setattr(self, name, np.array([getattr(lp, name) for lp in loops]))
        self.n = len(loops)
        self.reset()

    def reset(self) -> None:
        self.x_m = np.zeros((self.n, 4))
        self.z_m = np.zeros(self.n)
        self.fin_model = np.zeros(self.n)
