"""Hyperstability MRAC (Landau; the paper's eqs. 16-21) in a dimensionally consistent form.

Error e = x - x_m (the paper uses x_e = x_m - x = -e). P solves P A_m + A_m^T P = -Q and the
hyperstable block's output is the scalar y_e = B^T P e. Control u = K_x x + K_u u_m (+ k_b), with
K(t) = K(0) + integral adaptation + proportional adaptation:
    dK_x/dt = -y_e x^T alpha,   dK_u/dt = -beta y_e u_m,   (K_x)_P = -y_e x^T alpha_p, (K_u)_P = -beta_p y_e u_m
and K(0) = B°(A_m - A) = -K, B° B_m = K_z (the ideal gains). With V = e^T P e + K~ alpha^-1 K~^T +
K~_u^2 / beta, the integral law gives dV/dt = -e^T Q e on a matched plant.

law = "paper" keeps the paper's printed form: proportional only (eqs. 20-21 with N = 0), gains alpha,
beta, no integral term.

Actuator hedging (on by default, ``actuator_hedge``): the fin's first-order lag adds relative degree,
so e no longer obeys the SPR error model and the adaptation drifts (measured: Gamma = 5 diverges
on the nominal linear plant with a 0.1 s lag). The controller models the lag and moves the reference
model by the lag's effect (pseudo-control hedging, Johnson & Calise), which restores tracking.
Robust options (all off unless set): projection bounds, sigma- and
e-modification, a dead-zone on |y_e|, saturation-aware adaptation ("freeze" stops adaptation
while the fin saturates; "hedge" is pseudo-control hedging: the reference model is moved by
B (u_sat - u), so it does not ask for what the fin could not give), and an adaptive bias k_b.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .reference_loop import ReferenceLoop, ReferenceLoopBatch
from .reference_model import reference_settings
from .base import (Controller, ControllerBatch, DEFAULT_RATE_HZ, SettingsError, as_matrix, check_choice, check_nonnegative,
                   check_positive, matvec, require_positive_definite, rowdot)


@dataclass
class MRACSettings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None   # default: the design model's coefficient set
    law: str = "integral"                # "integral" (Landau, consistent) or "paper" (proportional only)
    alpha: object = 5.0                  # K_x integral gain (scalar, 4 diagonal entries or 4x4)
    beta: float = 5.0                    # K_u integral gain
    alpha_p: object = 0.0                # K_x proportional gain
    beta_p: float = 0.0                  # K_u proportional gain
    q: object = 1.0                      # Q of the Lyapunov equation
    projection: float | None = None      # |K - K(0)| <= projection * max(|K(0)|, 0.01), per entry
    sigma: float | None = None           # sigma-modification (leaks K - K(0)); bounded 0.5, landau 0
    e_mod: float = 0.0                   # e-modification
    variant: str = "bounded"             # "bounded" (the default remedy) or "landau" (the law before it); see below
    normalise: float | None = None       # normalised law: rates / (1 + normalise |phi|^2); bounded 1, landau 0
    regressor: str | None = None         # "deviation": K_x (x - [0 0 u_m 0]) (bounded); "state": K_x x + K_u u_m (landau)
    bounds: str | None = None            # "design": K_x kept in the box of controllers/gain_bounds.py (bounded); "none"
    bounds_decay_per_s: float = 0.05     # the decay rate that box keeps for the frozen loop on the design model
    feedforward: float | None = None     # deviation form: an adapted feed-forward K_u,i u_m within +-feedforward |K_u(0)|
                                         # (bounded 3: it multiplies the command, so it cannot destabilise the loop)
    dead_zone: float = 0.0               # no adaptation while |y_e| <= dead_zone
    saturation: str = "none"             # "none", "freeze" or "hedge"
    actuator_hedge: bool = True          # hedge the modelled fin lag (see module docstring)
    actuator_tau_s: float = 0.1          # that lag (the plant's default, FinConfig)
    bias_gain: float = 0.0               # adaptive bias k_b (0: off)
    reference: dict = field(default_factory=dict)


# What each variant sets where the settings leave it out (docs/controllers.md, "Drift"):
VARIANTS = {
    "bounded": {"regressor": "deviation", "normalise": 1.0, "sigma": 0.5, "bounds": "design", "feedforward": 3.0},
    "landau": {"regressor": "state", "normalise": 0.0, "sigma": 0.0, "bounds": "none", "feedforward": 0.0},
}


class MRAC(Controller):
    name = "mrac"
    Settings = MRACSettings

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_choice(self.name, "variant", st.variant, tuple(VARIANTS))
        chosen = {k: (v if getattr(st, k) is None else getattr(st, k)) for k, v in VARIANTS[st.variant].items()}
        self.settings = st = dataclasses.replace(st, **chosen)
        check_choice(self.name, "law", st.law, ("integral", "paper"))
        check_choice(self.name, "saturation", st.saturation, ("none", "freeze", "hedge"))
        check_choice(self.name, "regressor", st.regressor, ("state", "deviation"))
        check_choice(self.name, "bounds", st.bounds, ("none", "design"))
        if st.law == "integral":
            check_positive(self.name, beta=st.beta)
        check_nonnegative(self.name, beta_p=st.beta_p, sigma=st.sigma, e_mod=st.e_mod, normalise=st.normalise,
                          feedforward=st.feedforward,
                          dead_zone=st.dead_zone, bias_gain=st.bias_gain)
        if st.projection is not None:
            check_positive(self.name, projection=st.projection)
        self.alpha = as_matrix(self.name, "alpha", st.alpha, 4)
        self.alpha_p = as_matrix(self.name, "alpha_p", st.alpha_p, 4)
        require_positive_definite(self.name, "alpha", self.alpha, semi=st.law == "paper")
        require_positive_definite(self.name, "alpha_p", self.alpha_p, semi=True)
        self.loop = ReferenceLoop(self.name, model, reference_settings(self.name, st.reference), st.q,
                                  self.fin_limit_rad, self.period_s, st.actuator_tau_s)
        self.ref, self.P, self.Kx0, self.Ku0 = self.loop.ref, self.loop.P, self.loop.Kx0, self.loop.Ku0
        self.gain_box = None
        self._proportional = bool(np.any(self.alpha_p))  # (a zero alpha_p changes nothing: skip its products)
        if st.bounds == "design":
            check_nonnegative(self.name, bounds_decay_per_s=st.bounds_decay_per_s)
            from .gain_bounds import design_box

            try:
                self.gain_box = design_box(model.A, model.B[:, 0], self.Kx0, st.actuator_tau_s, st.bounds_decay_per_s)
            except ValueError as e:
                raise SettingsError(f"{self.name}: bounds = \"design\": {e}") from None
            self._box_lo = -self.gain_box
        self.reset()

    def reset(self) -> None:
        self.loop.reset()
        self.Kx_i = np.zeros(4)
        self.Ku_i = 0.0
        self.kb = 0.0
        self.y_e = 0.0
        self.saturated = False
        self._last = (self.Kx0.copy(), self.Ku0)

    # -- the laws, also used by the Lyapunov test -------------------------------------------
    def output_error(self, x: np.ndarray, x_m: np.ndarray) -> float:
        """y_e = B^T P (x - x_m), the hyperstable block's scalar output."""
        return self.loop.output_error(x, x_m)

    def adaptation_rates(self, x: np.ndarray, u_m: float, y_e: float):
        """(dK_x/dt, dK_u/dt, dk_b/dt) of the integral law, with the robust terms that are switched on."""
        st = self.settings
        dkx = -y_e * (self.alpha @ x)
        dku = -st.beta * y_e * u_m
        dkb = -st.bias_gain * y_e
        if st.normalise:
            n = 1.0 + st.normalise * (float(x @ x) + u_m * u_m)
            dkx, dku, dkb = dkx / n, dku / n, dkb / n
        leak = st.sigma + st.e_mod * abs(y_e)
        if leak:
            dkx = dkx - leak * self.Kx_i
            dku = dku - leak * self.Ku_i
            dkb = dkb - leak * self.kb
        return dkx, dku, dkb

    def lyapunov(self, x, x_m, kx, ku, kx_star, ku_star) -> float:
        """V = e^T P e + (K_x - K_x*) alpha^-1 (K_x - K_x*)^T + (K_u - K_u*)^2 / beta."""
        e = x - x_m
        dk = kx - kx_star
        return float(e @ self.P @ e + dk @ np.linalg.solve(self.alpha, dk)
                     + (ku - ku_star) ** 2 / self.settings.beta)

    # -- stepping -----------------------------------------------------------------------------
    def _step(self, t_s, x, depth_cmd_m):
        st, T = self.settings, self.period_s
        u_m = depth_cmd_m
        y_e = self.y_e = self.loop.output_error(x)
        if st.regressor == "deviation":
            return self._step_deviation(x, u_m, y_e)
        adapt = abs(y_e) > st.dead_zone and not (st.saturation == "freeze" and self.saturated)
        if st.law == "integral" and adapt:
            dkx, dku, dkb = self.adaptation_rates(x, u_m, y_e)
            self.Kx_i = self.Kx_i + T * dkx
            self.Ku_i += T * dku
            self.kb += T * dkb
            if st.projection is not None:
                bx = st.projection * np.maximum(np.abs(self.Kx0), 0.01)
                bu = st.projection * max(abs(self.Ku0), 0.01)
                self.Kx_i = np.clip(self.Kx_i, -bx, bx)
                self.Ku_i = min(max(self.Ku_i, -bu), bu)
                self.kb = min(max(self.kb, -self.fin_limit_rad), self.fin_limit_rad)
            if self.gain_box is not None:  # K_u gets K_x[z]'s width: the ideal K_u is -K_x[z]
                self.Kx_i = np.clip(self.Kx_i, -self.gain_box, self.gain_box)
                self.Ku_i = min(max(self.Ku_i, -self.gain_box[2]), self.gain_box[2])
                self.kb = min(max(self.kb, -self.fin_limit_rad), self.fin_limit_rad)
        kx = self.Kx0 + self.Kx_i
        ku = self.Ku0 + self.Ku_i
        if adapt:
            kx = kx - y_e * (self.alpha_p @ x)
            ku = ku - st.beta_p * y_e * u_m
            if st.law == "paper":
                kx = kx - y_e * (self.alpha @ x)
                ku = ku - st.beta * y_e * u_m
        self._last = (kx, ku)
        u = float(kx @ x + ku * u_m + self.kb)
        u_sat = min(max(u, -self.fin_limit_rad), self.fin_limit_rad)
        self.saturated = u_sat != u
        self.loop.advance(u_m, u, u_sat, hedge_saturation=st.saturation == "hedge", hedge_lag=st.actuator_hedge)
        return u

    def _step_deviation(self, x, u_m, y_e):
        """u = K_x (x - x_c) + k_b with x_c = [0, 0, u_m, 0], the equilibrium the command asks for:
        the regressor vanishes there, so nothing adapts once the vehicle holds the command (the
        state form's K_x[2] and K_u are driven apart by z ~ u_m, a direction no plant of the family
        needs: z is a pure integrator, so K_x[2] + K_u = 0 for all of them)."""
        st, T = self.settings, self.period_s
        phi = x.copy()
        phi[2] -= u_m
        adapt = abs(y_e) > st.dead_zone and not (st.saturation == "freeze" and self.saturated)
        if st.law == "integral" and adapt:
            dkx = -y_e * (self.alpha @ phi)
            dkb = -st.bias_gain * y_e
            ff = st.feedforward
            dku = -st.beta * y_e * u_m if ff else 0.0
            if st.normalise:
                n = 1.0 + st.normalise * (float(phi @ phi) + (u_m * u_m if ff else 0.0))
                dkx, dkb, dku = dkx / n, dkb / n, dku / n
            leak = st.sigma + st.e_mod * abs(y_e)
            if leak:  # the bias is not leaked: a constant disturbance needs it to stay
                dkx = dkx - leak * self.Kx_i
                dku = dku - leak * self.Ku_i
            self.Kx_i = self.Kx_i + T * dkx
            self.kb += T * dkb
            self.Ku_i += T * dku
            if ff:
                self.Ku_i = min(max(self.Ku_i, -ff * abs(self.Ku0)), ff * abs(self.Ku0))
            if st.projection is not None:
                bx = st.projection * np.maximum(np.abs(self.Kx0), 0.01)
                self.Kx_i = np.clip(self.Kx_i, -bx, bx)
                self.kb = min(max(self.kb, -self.fin_limit_rad), self.fin_limit_rad)
            if self.gain_box is not None:
                self.Kx_i = np.minimum(np.maximum(self.Kx_i, self._box_lo), self.gain_box)
                self.kb = min(max(self.kb, -self.fin_limit_rad), self.fin_limit_rad)
        kx = self.Kx0 + self.Kx_i
        if adapt and self._proportional:
            kx = kx - y_e * (self.alpha_p @ phi)
            if st.law == "paper":
                kx = kx - y_e * (self.alpha @ phi)
        self._last = (kx, -float(kx[2]) + self.Ku_i)
        u = float(kx @ phi + self.Ku_i * u_m + self.kb)
        u_sat = min(max(u, -self.fin_limit_rad), self.fin_limit_rad)
        self.saturated = u_sat != u
        self.loop.advance(u_m, u, u_sat, hedge_saturation=st.saturation == "hedge", hedge_lag=st.actuator_hedge)
        return u

    def reference_depth(self) -> float:
        return self.loop.z_m

    def telemetry(self) -> dict[str, float]:
        kx, ku = self._last
        dk = kx - self.Kx0
        return {"y_e": self.y_e, "gain_change_norm": math.sqrt(dk @ dk),
                "K_u": float(ku), "bias_rad": self.kb, "K_w": float(kx[0]), "K_q": float(kx[1]),
                "K_z": float(kx[2]), "K_theta": float(kx[3])}

    def frozen_feedback(self):
        return np.array(self._last[0], dtype=float), 0.0

    @classmethod
    def batch(cls, controllers):
        return MRACBatch(controllers)


class MRACBatch(ControllerBatch):
    """:meth:`MRAC._step` over a batch (each controller its own design), every option included."""

    def __init__(self, controllers):
        super().__init__(controllers)
        self.st = st = controllers[0].settings
        self.loop = ReferenceLoopBatch([c.loop for c in controllers])
        self.alpha, self.alpha_p = self.stack("alpha"), self.stack("alpha_p")
        self.Kx0, self.Ku0 = self.stack("Kx0"), self.stack("Ku0")
        if st.projection is not None:
            self.bx = st.projection * np.maximum(np.abs(self.Kx0), 0.01)
            self.bu = st.projection * np.maximum(np.abs(self.Ku0), 0.01)
        self.box = self.stack("gain_box") if controllers[0].gain_box is not None else None
        self.reset()

    def reset(self):
        self.loop.reset()
        self.Kx_i = np.zeros((self.n, 4))
        self.Ku_i = np.zeros(self.n)
        self.kb = np.zeros(self.n)
        self.y_e = np.zeros(self.n)
        self.saturated = np.zeros(self.n, dtype=bool)
        self.kx, self.ku = self.Kx0.copy(), self.Ku0.copy()

    def control(self, t_s, x, depth_cmd_m):
        st, T, u_m = self.st, self.period_s, depth_cmd_m
        y_e = self.y_e = self.loop.output_error(x)
        adapt = np.abs(y_e) > st.dead_zone
        if st.saturation == "freeze":
            adapt &= ~self.saturated
        if st.regressor == "deviation":
            return self._control_deviation(x, u_m, y_e, adapt)
        if st.law == "integral":
            dkx = -y_e[:, None] * matvec(self.alpha, x)
            dku = -st.beta * y_e * u_m
            dkb = -st.bias_gain * y_e
            if st.normalise:
                n = 1.0 + st.normalise * (rowdot(x, x) + u_m * u_m)
                dkx, dku, dkb = dkx / n[:, None], dku / n, dkb / n
            leak = st.sigma + st.e_mod * np.abs(y_e)
            dkx = dkx - leak[:, None] * self.Kx_i
            dku = dku - leak * self.Ku_i
            dkb = dkb - leak * self.kb
            kx_i, ku_i, kb = self.Kx_i + T * dkx, self.Ku_i + T * dku, self.kb + T * dkb
            if st.projection is not None:
                kx_i = np.clip(kx_i, -self.bx, self.bx)
                ku_i = np.minimum(np.maximum(ku_i, -self.bu), self.bu)
                kb = np.minimum(np.maximum(kb, -self.lim), self.lim)
            if self.box is not None:
                kx_i = np.clip(kx_i, -self.box, self.box)
                ku_i = np.minimum(np.maximum(ku_i, -self.box[:, 2]), self.box[:, 2])
                kb = np.minimum(np.maximum(kb, -self.lim), self.lim)
            self.Kx_i = np.where(adapt[:, None], kx_i, self.Kx_i)
            self.Ku_i = np.where(adapt, ku_i, self.Ku_i)
            self.kb = np.where(adapt, kb, self.kb)
        kx = self.Kx0 + self.Kx_i
        ku = self.Ku0 + self.Ku_i
        a = adapt[:, None]
        kx = np.where(a, kx - y_e[:, None] * matvec(self.alpha_p, x), kx)
        ku = np.where(adapt, ku - st.beta_p * y_e * u_m, ku)
        if st.law == "paper":
            kx = np.where(a, kx - y_e[:, None] * matvec(self.alpha, x), kx)
            ku = np.where(adapt, ku - st.beta * y_e * u_m, ku)
        self.kx, self.ku = kx, ku
        u = rowdot(kx, x) + ku * u_m + self.kb
        u_sat = self.clip(u)
        self.saturated = u_sat != u
        self.loop.advance(u_m, u, u_sat, hedge_saturation=st.saturation == "hedge", hedge_lag=st.actuator_hedge)
        return u_sat

    def _control_deviation(self, x, u_m, y_e, adapt):
        """:meth:`MRAC._step_deviation` over the batch."""
        st, T = self.st, self.period_s
        phi = x.copy()
        phi[:, 2] -= u_m
        ff = st.feedforward
        if st.law == "integral":
            dkx = -y_e[:, None] * matvec(self.alpha, phi)
            dkb = -st.bias_gain * y_e
            dku = -st.beta * y_e * u_m if ff else np.zeros(self.n)
            if st.normalise:
                n = 1.0 + st.normalise * (rowdot(phi, phi) + (u_m * u_m if ff else 0.0))
                dkx, dkb, dku = dkx / n[:, None], dkb / n, dku / n
            leak = st.sigma + st.e_mod * np.abs(y_e)
            dkx = dkx - leak[:, None] * self.Kx_i
            dku = dku - leak * self.Ku_i
            kx_i, kb, ku_i = self.Kx_i + T * dkx, self.kb + T * dkb, self.Ku_i + T * dku
            if ff:
                ku_i = np.minimum(np.maximum(ku_i, -ff * np.abs(self.Ku0)), ff * np.abs(self.Ku0))
            if st.projection is not None:
                kx_i = np.clip(kx_i, -self.bx, self.bx)
                kb = np.minimum(np.maximum(kb, -self.lim), self.lim)
            if self.box is not None:
                kx_i = np.clip(kx_i, -self.box, self.box)
                kb = np.minimum(np.maximum(kb, -self.lim), self.lim)
            self.Kx_i = np.where(adapt[:, None], kx_i, self.Kx_i)
            self.kb = np.where(adapt, kb, self.kb)
            self.Ku_i = np.where(adapt, ku_i, self.Ku_i)
        kx = self.Kx0 + self.Kx_i
        a = adapt[:, None]
        kx = np.where(a, kx - y_e[:, None] * matvec(self.alpha_p, phi), kx)
        if st.law == "paper":
            kx = np.where(a, kx - y_e[:, None] * matvec(self.alpha, phi), kx)
        self.kx, self.ku = kx, -kx[:, 2] + self.Ku_i
        u = rowdot(kx, phi) + self.Ku_i * u_m + self.kb
        u_sat = self.clip(u)
        self.saturated = u_sat != u
        self.loop.advance(u_m, u, u_sat, hedge_saturation=st.saturation == "hedge", hedge_lag=st.actuator_hedge)
        return u_sat

    def reference_depth(self):
        return self.loop.z_m

    def telemetry(self):
        dk = self.kx - self.Kx0
        return {"y_e": self.y_e, "gain_change_norm": np.sqrt(rowdot(dk, dk)),
                "K_u": self.ku, "bias_rad": self.kb, "K_w": self.kx[:, 0], "K_q": self.kx[:, 1],
                "K_z": self.kx[:, 2], "K_theta": self.kx[:, 3]}
