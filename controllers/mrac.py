"""Hyperstability MRAC (Landau; the paper's eqs. 16-21) in a dimensionally consistent form.

Error e = x - x_m (the paper uses x_e = x_m - x = -e). P solves P A_m + A_m^T P = -Q and the
hyperstable block's output is the scalar y_e = B^T P e. Control u = K_x x + K_u u_m (+ k_b), with
K(t) = K(0) + integral adaptation + proportional adaptation:
    dK_x/dt = -y_e x^T alpha,   dK_u/dt = -beta y_e u_m,   (K_x)_P = -y_e x^T alpha_p, (K_u)_P = -beta_p y_e u_m
and K(0) = B°(A_m - A) = -K, B° B_m = K_z (the ideal gains). With V = e^T P e + K~ alpha^-1 K~^T +
K~_u^2 / beta, the integral law gives dV/dt = -e^T Q e on a matched plant.

law = "paper" keeps the paper's printed form: proportional only (eqs. 20-21 with N = 0), gains alpha,
beta, no integral term (variant = "paper": that law on the state regressor, nothing added).

variant = "projected" (the default, issue 17): the deviation regressor x - [0, 0, u_m, 0], no term in
u_m (no feed-forward, no normaliser), so nothing depends on the depth datum; no normaliser and no
leak, so the proof above holds as it stands; the Gamma-projection operator (Lavretsky & Wise, Robust
and Adaptive Control, 2013, ch. 11) keeps K_x - K(0) in the ellipsoid inscribed in the design box
(controllers/gain_bounds.py) and |k_b| within bias_limit_deg without breaking that proof.
variant = "bounded" is 0.4.0's default (normalised, leaky, clipped to the box, adapted feed-forward).
ABLATIONS names the setting that removes each ingredient (scripts/ablations.py).

Actuator hedging (on by default, ``actuator_hedge``): the fin's first-order lag adds relative degree,
so e no longer obeys the SPR error model and the adaptation drifts (measured: Gamma = 5 diverges
on the nominal linear plant with a 0.1 s lag). The controller models the lag and moves the reference
model by the lag's effect (pseudo-control hedging, Johnson & Calise), which restores tracking.
Robust options (all off unless set): projection bounds, sigma- and
e-modification, a dead-zone on |y_e|, saturation-aware adaptation ("freeze" stops adaptation
while the fin saturates; "hedge" is pseudo-control hedging: the reference model is moved by
B (u_sat - u), so it does not ask for what the fin could not give), and an adaptive bias k_b.

The law is written once, in :func:`_law_step` (and :func:`_rates`): the scalar :class:`MRAC` and the
vectorised :class:`MRACBatch` both call it, each with its primitives (:class:`One`, :class:`Many`:
products, dot products, clips and per-row selection, no law in them). The scalar's dot products are
BLAS's, the batch's are summed in a fixed order (controllers.base.rowdot); that is the only
difference between the two (rounding, below 1e-12 over 60 s).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .reference_loop import ReferenceLoop, ReferenceLoopBatch, command, output_error
from .reference_model import reference_settings
from .base import (Controller, ControllerBatch, DEFAULT_RATE_HZ, Many, One, SettingsError, as_matrix, check_choice, check_nonnegative,
                   check_positive, require_positive_definite, rowdot)


@dataclass
class MRACSettings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None   # default: the design model's coefficient set
    law: str | None = None               # "integral" (Landau, consistent) or "paper" (proportional only); by variant
    alpha: object = 5.0                  # K_x integral gain (scalar, 4 diagonal entries or 4x4)
    beta: float = 5.0                    # K_u integral gain
    alpha_p: object = 0.0                # K_x proportional gain
    beta_p: float = 0.0                  # K_u proportional gain
    q: object = 1.0                      # Q of the Lyapunov equation
    projection: float | None = None      # |K - K(0)| <= projection * max(|K(0)|, 0.01), per entry
    sigma: float | None = None           # sigma-modification (leaks K - K(0)); bounded 0.5, landau 0
    e_mod: float = 0.0                   # e-modification
    variant: str = "projected"           # "projected" (default), "bounded" (0.4.0's), "landau", "paper": VARIANTS
    normalise: float | None = None       # normalised law: rates / (1 + normalise |phi|^2); bounded 1, landau 0
    regressor: str | None = None         # "deviation": K_x (x - [0 0 u_m 0]) (bounded); "state": K_x x + K_u u_m (landau)
    bounds: str | None = None            # "gamma-projection" (projected: Lavretsky-Wise, onto the ellipsoid in
                                         # the box of controllers/gain_bounds.py), "design" (bounded: clipped
                                         # to that box), "none"
    projection_epsilon: float = 0.1      # gamma-projection acts from |theta| = 1/sqrt(1 + eps) of its bound
    bounds_decay_per_s: float = 0.05     # the decay rate that box keeps for the frozen loop on the design model
    feedforward: float | None = None     # deviation form: an adapted feed-forward K_u,i u_m within
                                         # +-feedforward |K_u(0)| (bounded 3; projected 0: it adapts on y_e,
                                         # so it is feedback, and u_m carries the depth datum)
    dead_zone: float = 0.0               # no adaptation while |y_e| <= dead_zone
    saturation: str = "none"             # "none", "freeze" or "hedge"
    actuator_hedge: bool = True          # hedge the modelled fin lag (see module docstring)
    actuator_tau_s: float = 0.1          # that lag (the plant's default, FinConfig)
    bias_gain: float = 0.0               # adaptive bias k_b (0: off)
    bias_limit_deg: float | None = None  # gamma-projection's bound on |k_b| (default: the fin limit)
    reference: dict = field(default_factory=dict)


# What each variant sets where the settings leave it out (docs/controllers.md, "Drift" and "The projected
# default"): "projected" keeps a Lyapunov proof (no normaliser, no leak, the Gamma-projection) and no
# term in u_m, so nothing depends on the depth datum; "bounded" is 0.4.0's default; "landau" the law
# before it; "paper" the paper's printed proportional-only law (eqs. 20-21, N = 0) on "landau".
VARIANTS = {
    "projected": {"law": "integral", "regressor": "deviation", "normalise": 0.0, "sigma": 0.0,
                  "bounds": "gamma-projection", "feedforward": 0.0},
    "bounded": {"law": "integral", "regressor": "deviation", "normalise": 1.0, "sigma": 0.5, "bounds": "design",
                "feedforward": 3.0},
    "landau": {"law": "integral", "regressor": "state", "normalise": 0.0, "sigma": 0.0, "bounds": "none",
               "feedforward": 0.0},
    "paper": {"law": "paper", "regressor": "state", "normalise": 0.0, "sigma": 0.0, "bounds": "none",
              "feedforward": 0.0},
}

# One setting per adaptive ingredient that removes it (scripts/ablations.py; docs/controllers.md,
# "Ablations"): each entry's settings go over the controller's own.
ABLATIONS = {
    "gain-law": {"alpha": 0.0},
    "bias": {"bias_gain": 0.0},
    "feed-forward": {"feedforward": 0.0},
    "hedge": {"actuator_hedge": False, "saturation": "none"},
    "projection": {"bounds": "none", "projection": None},
    "normalisation": {"normalise": 0.0},
    "leak": {"sigma": 0.0, "e_mod": 0.0},
}


def _law_constants(k, ops, box):
    """The bounds the law clips to, from the design (k.Kx0, k.Ku0 and the gain box, if any)."""
    st = k.settings
    k._proportional = bool(np.any(k.alpha_p))  # (a zero alpha_p changes nothing: skip its products)
    k._deviation = st.regressor == "deviation"
    k._integral, k._paper, k._freeze = st.law == "integral", st.law == "paper", st.saturation == "freeze"
    k._hedge_saturation = st.saturation == "hedge"
    k._ff = st.feedforward if k._deviation else 0.0  # the state form's K_u is bounded by the box instead
    k._ff_bound = ops.value(k._ff * np.abs(k.Ku0))
    k._lim = ops.value(k.fin_limit_rad)
    k._blim = k._lim if st.bias_limit_deg is None else ops.value(k._lim * 0.0 + math.radians(st.bias_limit_deg))
    k._bx = None
    if st.projection is not None:
        k._bx = st.projection * np.maximum(np.abs(k.Kx0), 0.01)
        k._bx_lo, k._bu = -k._bx, ops.value(st.projection * np.maximum(np.abs(k.Ku0), 0.01))
    k._gproj = st.bounds == "gamma-projection"
    k._box = None if k._gproj else box
    if k._box is not None:  # K_u gets K_x[z]'s width: the ideal K_u is -K_x[z]
        k._box_lo, k._box_u = -box, ops.value(ops.z(box))
    if k._gproj:  # the ellipsoid sum (K_x,i / h)^2 <= 1 inside the box h; |k_b| <= fin limit
        k._w = 1.0 / (box * box)
        k._eps = st.projection_epsilon


def _rates(k, ops, phi, um, y_e):
    """(dK_x/dt, dK_u/dt, dk_b/dt) of the integral law on regressor phi (x, or x - [0, 0, u_m, 0])
    and um (u_m; in the deviation form 0 without a feed-forward), with the robust terms switched on:
    normalisation by 1 + normalise (|phi|^2 + um^2), leakage (sigma + e_mod |y_e|) (K - K(0)), the
    bias not leaked in the deviation form (a constant disturbance needs it to stay)."""
    st = k.settings
    dkx = ops.sv(-y_e, ops.mv(k.alpha, phi))
    dku = -st.beta * y_e * um
    dkb = -st.bias_gain * y_e
    if st.normalise:
        n = 1.0 + st.normalise * (ops.dot(phi, phi) + um * um)
        dkx, dku, dkb = ops.div(dkx, n), dku / n, dkb / n
    if st.sigma or st.e_mod:
        leak = st.sigma + st.e_mod * abs(y_e)
        dkx = dkx - ops.sv(leak, k.Kx_i)
        dku = dku - leak * k.Ku_i
        if not k._deviation:
            dkb = dkb - leak * k.kb
    return dkx, dku, dkb


def _gamma_projection(k, ops, theta, rate, weight, gamma_grad):
    """Lavretsky & Wise (Robust and Adaptive Control, 2013, ch. 11, the Gamma-projection operator) for
    the convex f(theta) = ((1 + eps) theta^T W theta - 1) / eps, W = diag(weight): the unprojected
    rate Gamma y (``rate``) less Gamma grad f grad f^T Gamma y f / (grad f^T Gamma grad f) where
    f > 0 and the rate points outward. f <= 1 (theta^T W theta <= 1) is kept, and for any ideal
    theta* with f(theta*) <= 0, (theta - theta*)^T (Gamma^-1 Proj - y) <= 0: the Lyapunov proof
    of the unprojected law still gives dV/dt <= -e^T Q e. ``gamma_grad``: v -> Gamma v."""
    eps = k._eps
    f = ((1.0 + eps) * ops.dot(theta, weight * theta) - 1.0) / eps
    grad = (2.0 * (1.0 + eps) / eps) * (weight * theta)
    g_rate = ops.dot(grad, rate)
    g_grad = gamma_grad(grad)
    active = (f > 0.0) & (g_rate > 0.0)
    coef = ops.pick(active, g_rate * f / (ops.dot(grad, g_grad) + 1e-300), 0.0 * f)
    return rate - ops.sv(coef, g_grad)


def _law_step(k, ops, x, u_m):
    """One control period of MRAC for ``k`` (an MRAC, or an MRACBatch with ``ops`` = Many):
    the output error, the adaptation (integral law, projection, clips), the gains, the command,
    the reference model's update. Returns (u, u_sat)."""
    st, T = k.settings, k.period_s
    y_e = k.y_e = output_error(k.loop, ops, x)
    adapt = abs(y_e) > st.dead_zone
    if k._freeze:
        adapt = ops.pick(k.saturated, False, adapt)
    if k._deviation:  # u = K_x (x - x_c) + K_u,i u_m + k_b, x_c = [0, 0, u_m, 0] (MRAC._step)
        phi = ops.minus_z(x, u_m)
        um = u_m if k._ff else 0.0
    else:             # u = K_x x + K_u u_m + k_b
        phi, um = x, u_m
    if k._integral and not ops.idle(adapt):
        dkx, dku, dkb = _rates(k, ops, phi, um, y_e)
        if k._gproj:  # each block (K_x,i; k_b) projected on its own: Gamma is block-diagonal
            dkx = _gamma_projection(k, ops, k.Kx_i, dkx, k._w, lambda v: ops.mv(k.alpha, v))
            fb = ((1.0 + k._eps) * k.kb * k.kb / (k._blim * k._blim) - 1.0) / k._eps
            dkb = ops.pick((fb > 0.0) & (k.kb * dkb > 0.0), dkb * (1.0 - fb), dkb)  # the same operator, 1-D
        kx_i, ku_i, kb = k.Kx_i + T * dkx, k.Ku_i + T * dku, k.kb + T * dkb
        if k._gproj:  # discrete-time safeguard: an Euler step past the ellipsoid is pulled back onto it
            r2 = ops.dot(kx_i, k._w * kx_i)
            kx_i = ops.pick_rows(r2 > 1.0, ops.div(kx_i, ops.sqrt(r2 + 0.0 * r2)), kx_i) if not ops.idle(r2 > 1.0) \
                else kx_i
            kb = ops.clip(kb, -k._blim, k._blim)
        if k._ff:
            ku_i = ops.clip(ku_i, -k._ff_bound, k._ff_bound)
        if k._bx is not None:   # projection: |K - K(0)| <= projection max(|K(0)|, 0.01), per entry
            kx_i = np.minimum(np.maximum(kx_i, k._bx_lo), k._bx)
            if not k._deviation:
                ku_i = ops.clip(ku_i, -k._bu, k._bu)
        if k._box is not None:  # bounds = "design": the box of controllers/gain_bounds.py
            kx_i = np.minimum(np.maximum(kx_i, k._box_lo), k._box)
            if not k._deviation:
                ku_i = ops.clip(ku_i, -k._box_u, k._box_u)
        if k._bx is not None or k._box is not None:
            kb = ops.clip(kb, -k._lim, k._lim)
        k.Kx_i, k.Ku_i, k.kb = ops.keep(adapt, (kx_i, ku_i, kb), (k.Kx_i, k.Ku_i, k.kb))
    kx = k.Kx0 + k.Kx_i
    ku = k.Ku_i if k._deviation else k.Ku0 + k.Ku_i  # what multiplies u_m
    if not ops.idle(adapt):  # the proportional terms; law = "paper": the integral gains' too
        if k._proportional:
            kx = ops.pick_rows(adapt, kx - ops.sv(y_e, ops.mv(k.alpha_p, phi)), kx)
        if k._paper:
            kx = ops.pick_rows(adapt, kx - ops.sv(y_e, ops.mv(k.alpha, phi)), kx)
        if not k._deviation:
            ku = ops.pick(adapt, ku - st.beta_p * y_e * u_m, ku)
            if k._paper:
                ku = ops.pick(adapt, ku - st.beta * y_e * u_m, ku)
    k.kx, k.ku = kx, (-ops.z(kx) + k.Ku_i if k._deviation else ku)  # (K_u = -K_x[z] + K_u,i: telemetry)
    u = ops.dot(kx, phi) + ku * u_m + k.kb
    return u, command(k, ops, u_m, u)


class MRAC(Controller):
    name = "mrac"
    Settings = MRACSettings
    ABLATIONS = ABLATIONS  # scripts/ablations.py

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_choice(self.name, "variant", st.variant, tuple(VARIANTS))
        chosen = {k: (v if getattr(st, k) is None else getattr(st, k)) for k, v in VARIANTS[st.variant].items()}
        self.settings = st = dataclasses.replace(st, **chosen)
        check_choice(self.name, "law", st.law, ("integral", "paper"))
        check_choice(self.name, "saturation", st.saturation, ("none", "freeze", "hedge"))
        check_choice(self.name, "regressor", st.regressor, ("state", "deviation"))
        check_choice(self.name, "bounds", st.bounds, ("none", "design", "gamma-projection"))
        check_positive(self.name, projection_epsilon=st.projection_epsilon)
        if st.law == "integral":
            check_positive(self.name, beta=st.beta)
        check_nonnegative(self.name, beta_p=st.beta_p, sigma=st.sigma, e_mod=st.e_mod, normalise=st.normalise,
                          feedforward=st.feedforward,
                          dead_zone=st.dead_zone, bias_gain=st.bias_gain)
        if st.projection is not None:
            check_positive(self.name, projection=st.projection)
        if st.bias_limit_deg is not None:
            check_positive(self.name, bias_limit_deg=st.bias_limit_deg)
        self.alpha = as_matrix(self.name, "alpha", st.alpha, 4)
        self.alpha_p = as_matrix(self.name, "alpha_p", st.alpha_p, 4)
        require_positive_definite(self.name, "alpha", self.alpha, semi=True)  # 0: gains frozen (ABLATIONS)
        require_positive_definite(self.name, "alpha_p", self.alpha_p, semi=True)
        self.loop = ReferenceLoop(self.name, model, reference_settings(self.name, st.reference), st.q,
                                  self.fin_limit_rad, self.period_s, st.actuator_tau_s)
        self.ref, self.P, self.Kx0, self.Ku0 = self.loop.ref, self.loop.P, self.loop.Kx0, self.loop.Ku0
        self.gain_box = None
        if st.bounds in ("design", "gamma-projection"):
            check_nonnegative(self.name, bounds_decay_per_s=st.bounds_decay_per_s)
            from .gain_bounds import design_box

            try:
                self.gain_box = design_box(model.A, model.B[:, 0], self.Kx0, st.actuator_tau_s, st.bounds_decay_per_s)
            except ValueError as e:
                raise SettingsError(f"{self.name}: bounds = \"{st.bounds}\": {e}") from None
        _law_constants(self, One, self.gain_box)
        self.reset()

    def reset(self) -> None:
        self.loop.reset()
        self.Kx_i = np.zeros(4)
        self.Ku_i = 0.0
        self.kb = 0.0
        self.y_e = 0.0
        self.saturated = False
        self.kx, self.ku = self.Kx0.copy(), self.Ku0

    # -- the laws, also used by the Lyapunov test -------------------------------------------
    def output_error(self, x: np.ndarray, x_m: np.ndarray) -> float:
        """y_e = B^T P (x - x_m), the hyperstable block's scalar output."""
        return output_error(self.loop, One, x, x_m)

    def adaptation_rates(self, x: np.ndarray, u_m: float, y_e: float):
        """(dK_x/dt, dK_u/dt, dk_b/dt) of the integral law at the present gains, with the robust terms
        that are switched on (:func:`_rates`, on this controller's regressor)."""
        if self._deviation:
            x = x.copy()
            x[2] -= u_m
            u_m = u_m if self._ff else 0.0
        return _rates(self, One, x, u_m, y_e)

    def lyapunov(self, x, x_m, kx, ku, kx_star, ku_star) -> float:
        """V = e^T P e + (K_x - K_x*) alpha^-1 (K_x - K_x*)^T + (K_u - K_u*)^2 / beta."""
        e = x - x_m
        dk = kx - kx_star
        return float(e @ self.P @ e + dk @ np.linalg.solve(self.alpha, dk)
                     + (ku - ku_star) ** 2 / self.settings.beta)

    # -- stepping -----------------------------------------------------------------------------
    def _step(self, t_s, x, depth_cmd_m):
        """:func:`_law_step`. The deviation form (the bounded default) is u = K_x (x - x_c) + k_b with
        x_c = [0, 0, u_m, 0], the equilibrium the command asks for: the regressor vanishes there, so
        nothing adapts once the vehicle holds the command (the state form's K_x[2] and K_u are driven
        apart by z ~ u_m, a direction no plant of the family needs: z is a pure integrator, so
        K_x[2] + K_u = 0 for all of them)."""
        return _law_step(self, One, x, depth_cmd_m)[0]

    def reference_depth(self) -> float:
        return self.loop.z_m

    def telemetry(self) -> dict[str, float]:
        kx = self.kx
        dk = kx - self.Kx0
        return {"y_e": self.y_e, "gain_change_norm": math.sqrt(dk @ dk),
                "K_u": float(self.ku), "bias_rad": self.kb, "K_w": float(kx[0]), "K_q": float(kx[1]),
                "K_z": float(kx[2]), "K_theta": float(kx[3])}

    def frozen_feedback(self):
        return np.array(self.kx, dtype=float), 0.0

    def state_vector(self) -> np.ndarray:
        """The state the next step reads, flat: [K_x,i (4), K_u,i, k_b (rad), x_m (4), modelled fin
        (rad), saturated (0/1)] (y_e and the gains in telemetry are recomputed by every step)."""
        return np.concatenate((self.Kx_i, [self.Ku_i, self.kb], self.loop.state_vector(), [float(self.saturated)]))

    def load_state_vector(self, v) -> None:
        """The inverse of :meth:`state_vector` (the next step continues from ``v``)."""
        v = np.asarray(v, dtype=float)
        self.Kx_i, self.Ku_i, self.kb = v[:4].copy(), float(v[4]), float(v[5])
        self.loop.load_state_vector(v[6:11])
        self.saturated = bool(v[11] > 0.5)

    @classmethod
    def batch(cls, controllers):
        return MRACBatch(controllers)


class MRACBatch(ControllerBatch):
    """:func:`_law_step` over a batch (each controller its own design), every option included."""

    def __init__(self, controllers):
        super().__init__(controllers)
        self.settings = controllers[0].settings
        self.fin_limit_rad = self.lim
        self.loop = ReferenceLoopBatch([c.loop for c in controllers])
        self.alpha, self.alpha_p = self.stack("alpha"), self.stack("alpha_p")
        self.Kx0, self.Ku0 = self.stack("Kx0"), self.stack("Ku0")
        _law_constants(self, Many, self.stack("gain_box") if controllers[0].gain_box is not None else None)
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
        return _law_step(self, Many, x, depth_cmd_m)[1]

    def reference_depth(self):
        return self.loop.z_m

    def telemetry(self):
        dk = self.kx - self.Kx0
        return {"y_e": self.y_e, "gain_change_norm": np.sqrt(rowdot(dk, dk)),
                "K_u": self.ku, "bias_rad": self.kb, "K_w": self.kx[:, 0], "K_q": self.kx[:, 1],
                "K_z": self.kx[:, 2], "K_theta": self.kx[:, 3]}
