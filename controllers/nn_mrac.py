"""NN-MRAC: the reference-model baseline plus an MLP term, trained offline and adapted online.

u = K_x0 x + K_u0 u_m + u_nn,   u_nn = w^T h(xi),   h = [tanh(W1 xi + b1) - tanh(W1 xi_rest + b1); 1]
centred on the rest line (centre = "rest", the robust default): xi_rest = xi at x = [0, 0, u_m, 0],
z_m = u_m, so the hidden units vanish at every hold, whatever the weights (with ``inputs = "paper+state"``
only where the hold has w = q = theta = 0, as on the design model; a trimmed pitch is not on that
line); centre = "origin" (the paper variant) takes xi_rest = 0: u_nn = 0 only at rest at the datum.
K_x0 = B°(A_m - A), K_u0 = B° B_m are the ideal MRAC gains of the reference model (the MRAC's K(0)).
xi is the paper's input vector [y, y_e, u_m] = [z, z_m - z, u_m] (scaled), optionally followed by
the state [w, q, theta] (``inputs = "paper+state"``). The paper's network outputs the stern-plane
command alone; that cannot stabilise this open-loop-unstable plant from [z, z_m - z, u_m], so here the
network is the adaptive part on top of the reference-model gains (docs/controllers.md).

Offline: Levenberg-Marquardt on E = 1/2 sum (z_m - z)^2 over closed-loop runs of the linear plant
across the uncertainty range (controllers/nn_training.py); weights in controllers/weights/.
Online (eq. 26): with plant x_dot = A x + B (u + Delta(x)), u_nn = +w^T h and e = x - x_m, the law
dw/dt = -Gamma h y_e, y_e = B^T P e, makes V = 1/2 e^T P e + 1/2 w~^T Gamma^-1 w~ (eq. 27)
non-increasing up to the approximation error (tests/test_controllers.py pins the sign).
mode: "offline" (trained weights, no online law), "online" (output layer from zero, seeded random
hidden layer, online law), "both" (trained weights, then the online law; default).
variant: "robust" (default: weights trained on richer commands with a penalty on the network's value
and slope at rest; h centred on the rest line and the output bias not adapted, so that at a hold the
online law adds no fin and integrates nothing and the real loop keeps the trained network's delay
margin; Gamma = 0.5, projection 0.02) or "paper" (the +2 m-step weights, origin centring, the bias
adapted, Gamma = 1: unstable at a 0 m hold); VARIANTS.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np

from .base import Controller, ControllerBatch, DEFAULT_RATE_HZ, Many, One, SettingsError, check_choice, check_nonnegative, check_positive
from .reference_loop import ReferenceLoop, ReferenceLoopBatch, command, output_error
from .reference_model import reference_settings

WEIGHTS_DIR = Path(__file__).with_name("weights")
# feature scales: xi = [z / 2 m, (z_m - z) / 0.5 m, u_m / 2 m, w / 0.3 m/s, q / 0.2 rad/s, theta / 0.3 rad]
FEATURE_SCALES = np.array([2.0, 0.5, 2.0, 0.3, 0.2, 0.3])
INPUTS = {"paper": 3, "paper+state": 6}


def weights_path(model, variant: str = "robust") -> Path:
    """Default weights file for a design model and variant: one per coefficient set,
    nn_mrac-<set>.npz (robust) or nn_mrac-paper-<set>.npz (paper)."""
    name = model.coefficients.name if model.coefficients is not None else "custom"
    return WEIGHTS_DIR / f"nn_mrac-{'paper-' if variant == 'paper' else ''}{name}.npz"


_SCALES = {n: FEATURE_SCALES[:n].copy() for n in (3, 6)}


def _features(ops, x, z_m, u_m, n_in):
    """xi = [z, z_m - z, u_m] (inputs "paper"), then [w, q, theta] ("paper+state"), over the scales."""
    c = ops.columns(x)
    z = c[2]
    return ops.stack((z, z_m - z, u_m) if n_in == 3 else (z, z_m - z, u_m, c[0], c[1], c[3])) / _SCALES[n_in]


def features(x: np.ndarray, z_m: float, u_m: float, n_in: int) -> np.ndarray:
    return _features(One, x, z_m, u_m, n_in)


def _rest_features(ops, u_m, n_in):
    """xi on the rest line of command u_m: the vehicle holding it, x = [0, 0, u_m, 0], z_m = u_m."""
    zero = 0.0 * u_m
    return ops.stack((u_m, zero, u_m) if n_in == 3 else (u_m, zero, u_m, zero, zero, zero)) / _SCALES[n_in]


def _hidden(k, ops, xi, u_m):
    """h = [tanh(W1 xi + b1) - tanh(W1 xi_rest + b1); 1], centred on the rest line of u_m
    (centre = "rest"), or [tanh(W1 xi + b1) - tanh(b1); 1] (centre = "origin": xi_rest = 0)."""
    h = np.ones(xi.shape[:-1] + (k.b1.shape[-1] + 1,))
    if k._rest_centre:
        h[..., :-1] = np.tanh(ops.mv(k.W1, xi) + k.b1) - np.tanh(ops.mv(k.W1, _rest_features(ops, u_m, k.n_in)) + k.b1)
    else:
        h[..., :-1] = np.tanh(ops.mv(k.W1, xi) + k.b1) - k.tanh_b1
    return h


def _weight_rate(k, ops, h, y_e):
    """Eq. (26) for u_nn = +w^T h and e = x - x_m: dw/dt = -Gamma h y_e; the output bias's entry 0
    where it is not adapted (adapt_bias = false)."""
    return ops.sv(y_e, -k.settings.gamma * (h if k._rate_mask is None else h * k._rate_mask))


def _law_constants(k):
    st = k.settings
    k._freeze, k._hedge_saturation = st.saturation == "freeze", st.saturation == "hedge"
    k._rest_centre = st.centre == "rest"
    k._rate_mask = None if st.adapt_bias else np.append(np.ones(k.b1.shape[-1]), 0.0)


def _law_step(k, ops, x, u_m):
    """One control period of NN-MRAC for ``k`` (an NNMRAC with ``ops`` = One, or an NNMRACBatch
    with Many): the output error, the network's output, the online law (eq. 26, normalised,
    projected, frozen while the fin saturates under saturation = "freeze"), the command, the
    reference loop's update. Returns (u, u_sat)."""
    st, T = k.settings, k.period_s
    y_e = k.y_e = output_error(k.loop, ops, x)
    h = _hidden(k, ops, _features(ops, x, ops.z(k.loop.x_m), u_m, k.n_in), u_m)
    if k.online and not (k._freeze and ops.every(k.saturated)):
        rate = _weight_rate(k, ops, h, y_e)
        if st.normalise:  # dw/dt / (1 + normalise |h|^2)
            rate = ops.div(rate, 1.0 + st.normalise * ops.dot(h, h))
        w = k.w + T * rate
        if st.projection is not None:  # |w - w(0)| <= projection
            dw = w - k.w0
            norm = ops.sqrt(ops.dot(dw, dw))
            over = norm > st.projection
            if not ops.idle(over):
                w = ops.pick_rows(over, k.w0 + ops.sv(st.projection / ops.pick(over, norm, 1.0), dw), w)
        if k._freeze:
            w = ops.pick_rows(k.saturated, k.w, w)
        k.w = w
    k.u_nn = ops.dot(k.w, h)
    u = (ops.dot(k.Kx0, x) + k.Ku0 * u_m) + k.u_nn
    return u, command(k, ops, u_m, u)


def _telemetry(k, ops):
    dw = k.w - k.w0
    return {"y_e": k.y_e, "u_nn_rad": k.u_nn, "weight_norm": ops.sqrt(ops.dot(k.w, k.w)),
            "weight_change_norm": ops.sqrt(ops.dot(dw, dw))}


@dataclass
class NNMRACSettings:
    rate_hz: float = DEFAULT_RATE_HZ
    fin_limit_deg: float | None = None
    mode: str = "both"            # "offline", "online" or "both"
    inputs: str = "paper"         # "paper" ([z, z_m - z, u_m]) or "paper+state"
    hidden: int = 10              # hidden units (used when no weights file is loaded: mode "online")
    weights: str | None = None    # path to a .npz file, or "robust" / "paper" (that variant's shipped file);
                                  # default the variant's: controllers/weights/nn_mrac[-paper]-<set>.npz
    variant: str = "robust"       # "robust" (default) or "paper" (the law and weights before issue 17); see VARIANTS
    gamma: float | None = None    # online adaptation gain Gamma (scalar x identity); None: the variant's
    q: object = 1.0               # Q of P A_m + A_m^T P = -Q
    projection: float | None = -1.0  # bound on |w - w(0)| (2-norm) of the output layer (None: off; -1: the variant's)
    normalise: float = 1.0        # normalised online law: dw/dt / (1 + normalise |h|^2) (0: eq. 26 as printed)
    saturation: str = "none"      # "none", "freeze" (no online adaptation while the fin saturates;
                                  # measured to lock up with trained weights on the nonlinear plant)
                                  # or "hedge" (the reference model is hedged by the saturation, as in MRAC)
    actuator_hedge: bool = True   # hedge the modelled fin lag in the reference model, as in MRAC
    actuator_tau_s: float = 0.1
    seed: int = 0                 # hidden layer for mode "online"
    centre: str | None = None     # "rest" (h = 0 on the rest line z = z_m = u_m, every hold) or "origin"
                                  # (h = 0 at xi = 0 only); None: the variant's
    adapt_bias: bool | None = None  # adapt the output bias (the constant unit of h) online; None: the variant's
    reference: dict = field(default_factory=dict)


PROJECTION_UNSET = -1.0  # the projection setting's "not given" (None already means off)
# What each variant sets where the settings leave it out (docs/controllers.md, NN-MRAC, "The rest point"):
# "paper" is the network trained on +2 m steps alone with Gamma = 1 (unstable at a 0 m hold, 1-8 ms of
# delay margin elsewhere); "robust" is the network trained on richer commands with a penalty on its
# value and slope at rest, and Gamma small enough to keep the real loop's delay margin above 0.1 s.
# "robust" since 0.7.0 (docs/controllers.md, NN-MRAC, "Holding depth on the nonlinear plant"): h centred
# on the rest line and the output bias not adapted, so that at every hold the online law neither adds
# fin nor integrates y_e; that frees Gamma from the rest's delay margin (0.02 in 0.6.0: a slow law that
# fell into a +-0.5 m cycle on the nonlinear plant after a 2 m step), and the projection bounds what
# the adapted weights can add to the network's slope at rest.
VARIANTS = {
    "robust": {"gamma": 0.5, "projection": 0.02, "centre": "rest", "adapt_bias": False},
    "paper": {"gamma": 1.0, "projection": 0.5, "centre": "origin", "adapt_bias": True},
}


class NNMRAC(Controller):
    name = "nn-mrac"
    Settings = NNMRACSettings
    # One setting per ingredient, each removing it (scripts/ablations.py; tests/test_nn_mrac_ablations.py).
    ABLATIONS: ClassVar[dict[str, dict]] = {
        "no network": {"mode": "online"},               # the offline-trained network replaced by a seeded, untrained one
        "no online law": {"mode": "offline"},           # the trained network alone, w fixed
        "no projection": {"projection": None},          # |w - w(0)| unbounded
        "no normalisation": {"normalise": 0.0},         # eq. 26 as printed
        "no saturation hedge": {"saturation": "none"},  # the reference model not hedged by the fin's saturation
        "no lag hedge": {"actuator_hedge": False},      # the reference model not hedged by the fin's lag
        "paper network": {"variant": "robust", "weights": "paper"},  # the paper's weights (no rest penalty) under the robust law
        "origin centring": {"centre": "origin"},        # h centred at xi = 0 only: the adapted weights add fin at a hold
        "bias adapted": {"adapt_bias": True},           # the output bias integrates y_e at every hold
        "0.6.0 law": {"gamma": 0.02, "projection": 0.05, "centre": "origin", "adapt_bias": True},  # the slow law before 0.7.0
    }

    def __init__(self, model, settings=None):
        super().__init__(model, settings)
        st = self.settings
        check_choice(self.name, "variant", st.variant, tuple(VARIANTS))
        unset = {k: (None if k != "projection" else PROJECTION_UNSET) for k in VARIANTS[st.variant]}
        chosen = {k: (v if getattr(st, k) == unset[k] else getattr(st, k)) for k, v in VARIANTS[st.variant].items()}
        self.settings = st = dataclasses.replace(st, **chosen)
        check_choice(self.name, "mode", st.mode, ("offline", "online", "both"))
        check_choice(self.name, "inputs", st.inputs, tuple(INPUTS))
        check_choice(self.name, "saturation", st.saturation, ("none", "freeze", "hedge"))
        check_choice(self.name, "centre", st.centre, ("rest", "origin"))
        check_positive(self.name, gamma=st.gamma, hidden=st.hidden)
        check_nonnegative(self.name, normalise=st.normalise)
        if st.projection is not None:
            check_positive(self.name, projection=st.projection)
        self.loop = ReferenceLoop(self.name, model, reference_settings(self.name, st.reference), st.q,
                                  self.fin_limit_rad, self.period_s, st.actuator_tau_s)
        self.ref, self.P, self.Kx0, self.Ku0 = self.loop.ref, self.loop.P, self.loop.Kx0, self.loop.Ku0
        self.n_in = INPUTS[st.inputs]
        if st.mode == "online":
            rng = np.random.default_rng(st.seed)
            self.W1 = rng.normal(0.0, 1.0 / math.sqrt(self.n_in), (st.hidden, self.n_in))
            self.b1 = rng.normal(0.0, 0.5, st.hidden)
            self.w0 = np.zeros(st.hidden + 1)
            self.training = None
        else:
            path = (weights_path(model, st.weights) if st.weights in ("paper", "robust") else Path(st.weights)) \
                if st.weights else weights_path(model, st.variant)
            self.W1, self.b1, self.w0, self.training = load_weights(path, model, st.inputs, self.name)
        self.online = st.mode in ("online", "both")
        self.tanh_b1 = np.tanh(self.b1)  # the centring term, constant
        _law_constants(self)
        self.reset()

    def reset(self) -> None:
        self.loop.reset()
        self.w = self.w0.copy()
        self.y_e = 0.0
        self.u_nn = 0.0
        self.saturated = False

    def hidden_output(self, xi: np.ndarray) -> np.ndarray:
        """h at the scaled features xi (its command u_m read from xi, for the rest-line centring)."""
        return _hidden(self, One, xi, float(xi[2]) * FEATURE_SCALES[2])

    def weight_rate(self, h: np.ndarray, y_e: float) -> np.ndarray:
        """Eq. (26) for u_nn = +w^T h and e = x - x_m: dw/dt = -Gamma h y_e (:func:`_weight_rate`)."""
        return _weight_rate(self, One, h, y_e)

    def lyapunov(self, e: np.ndarray, w_tilde: np.ndarray) -> float:
        """Eq. (27): V = 1/2 e^T P e + 1/2 w~^T Gamma^-1 w~."""
        return float(0.5 * e @ self.P @ e + 0.5 * w_tilde @ w_tilde / self.settings.gamma)

    def _step(self, t_s, x, depth_cmd_m):
        return _law_step(self, One, x, depth_cmd_m)[0]

    def reference_depth(self) -> float:
        return self.loop.z_m

    def frozen_feedback(self):
        """The reference-model gains K(0) only: the network's term is left out (it is not linear)."""
        return self.Kx0.copy(), 0.0

    def telemetry(self) -> dict[str, float]:
        return _telemetry(self, One)

    def state_vector(self) -> np.ndarray:
        """The state the next step reads, flat: [output weights w (hidden + 1), x_m (4), modelled fin
        (rad), saturated (0/1)] (the hidden layer is fixed; y_e and u_nn are recomputed)."""
        return np.concatenate((self.w, self.loop.state_vector(), [float(self.saturated)]))

    def load_state_vector(self, v) -> None:
        """The inverse of :meth:`state_vector`."""
        v = np.asarray(v, dtype=float)
        n = len(self.w0)
        self.w = v[:n].copy()
        self.loop.load_state_vector(v[n:n + 5])
        self.saturated = bool(v[n + 5] > 0.5)

    @classmethod
    def batch(cls, controllers):
        return NNMRACBatch(controllers)


class NNMRACBatch(ControllerBatch):
    """:func:`_law_step` over a batch (each controller its own weights and design)."""

    def __init__(self, controllers):
        super().__init__(controllers)
        self.settings = controllers[0].settings
        self.n_in = controllers[0].n_in
        self.loop = ReferenceLoopBatch([c.loop for c in controllers])
        self.Kx0, self.Ku0 = self.stack("Kx0"), self.stack("Ku0")
        self.W1, self.b1, self.w0 = self.stack("W1"), self.stack("b1"), self.stack("w0")
        self.tanh_b1 = self.stack("tanh_b1")
        self.online = controllers[0].online
        _law_constants(self)
        self.reset()

    def reset(self):
        self.loop.reset()
        self.w = self.w0.copy()
        self.y_e = np.zeros(self.n)
        self.u_nn = np.zeros(self.n)
        self.saturated = np.zeros(self.n, dtype=bool)

    def control(self, t_s, x, depth_cmd_m):
        return _law_step(self, Many, x, depth_cmd_m)[1]

    def reference_depth(self):
        return self.loop.z_m

    def telemetry(self):
        return _telemetry(self, Many)


def load_weights(path: Path, model, inputs: str, owner: str):
    """(W1, b1, w_out_with_bias, meta) from a weights file (.npz, read by NumPy: no torch needed),
    checked against the design model."""
    if not path.exists():
        raise SettingsError(f"{owner}: weights file {path} not found; train it with "
                            f"'python scripts/train_nn_mrac.py' (or use mode = \"online\")")
    try:
        with np.load(path, allow_pickle=False) as blob:
            meta = json.loads(str(blob["meta_json"]))
            sd = {k: np.asarray(blob[k.replace(".", "_")], dtype=np.float64)
                  for k in ("hidden.weight", "hidden.bias", "out.weight")}
        shapes = {k: v.shape for k, v in sd.items()}
        meta["inputs"], meta["design_A"], meta["design_source"]
    except Exception as e:  # noqa: BLE001 - any failure to read it means it is not a weights file of ours
        raise SettingsError(f"{owner}: {path} is not an auv-sim NN-MRAC weights file "
                            f"({type(e).__name__}: {str(e).splitlines()[0][:120] if str(e) else 'unreadable'})") from None
    n_hidden = shapes["hidden.bias"][0] if shapes["hidden.bias"] else 0
    if shapes["hidden.weight"] != (n_hidden, INPUTS.get(meta["inputs"], -1)) or shapes["out.weight"] != (1, n_hidden):
        raise SettingsError(f"{owner}: {path}: layer shapes {shapes} do not fit an NN-MRAC network")
    if meta["inputs"] != inputs:
        raise SettingsError(f"{owner}: {path} was trained with inputs {meta['inputs']!r}, not {inputs!r}")
    a = np.asarray(meta["design_A"])
    if a.shape != model.A.shape or not np.allclose(a, model.A, rtol=1e-9, atol=1e-12):
        raise SettingsError(f"{owner}: {path} was trained for design model {meta['design_source']!r}, not "
                            f"{model.source!r}; retrain with 'python scripts/train_nn_mrac.py'")
    w2 = np.append(sd["out.weight"].ravel(), 0.0)  # the output bias is adapted online only
    return sd["hidden.weight"], sd["hidden.bias"], w2, meta


def save_weights(path: Path, w1: np.ndarray, b1: np.ndarray, w_out: np.ndarray, meta: dict) -> None:
    """Write a weights file that :func:`load_weights` reads: float32 layers and the metadata as JSON."""
    np.savez(path, meta_json=np.array(json.dumps(meta)), hidden_weight=np.asarray(w1, np.float32),
             hidden_bias=np.asarray(b1, np.float32), out_weight=np.asarray(w_out, np.float32).reshape(1, -1))
