"""Offline training of the NN-MRAC network by Levenberg-Marquardt (the paper's method), in torch.

The data are closed-loop runs the project generates itself: the linear design model scaled across
the uncertainty range (hydrodynamic derivatives x0.8, x1.0, x1.3), each with no disturbance or
the paper's 3.5 deg / 0.4 rad/s stern-plane sinusoid, holding depth for 2 s and then each command
of ``commands`` (the robust variant: steps of +-2 m, ramps of +-0.1 m/s, +-5 m moves at 0.2 m/s;
the paper variant: a +2 m step alone). "bias", a constant -9 N heave force like REMUS's net
buoyancy, is available but off by default: a static network of [z, z_m - z, u_m] can only answer it
with an offset that then spoils the other runs. The runs are simulated differentiably (the
controller's sample rate, zero-order-hold plant, first-order fin lag, saturation, the same hedged
reference model as the controller) and LM minimises
E = 1/2 sum (z_m - z)^2 + 1/2 lambda sum u_nn^2 + 1/2 rho sum_holds (u_nn^2 + |du_nn/d(z, z_m - z, u_m)|^2)
over the network's weights, the last term (the rest penalty, robust variant) keeping the network
flat where the real loop rests, so that it leaves the rest point's linearisation to the
reference-model gains. Jacobian from forward-mode autodiff (torch.func.jacfwd). Seeded and
reproducible; each weights file records its settings (``meta["training"]``, :func:`recheck`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:
    import torch
    from torch import nn
except ImportError:  # training alone needs torch; running NN-MRAC reads the .npz weights with NumPy
    raise ImportError("training NN-MRAC needs torch (the nn extra), the CPU build: "
                      "pip install torch --index-url https://download.pytorch.org/whl/cpu") from None

from auv_sim.common.atomic import atomic_path
from auv_sim.vehicle.linear import LinearModel, from_coefficients, zoh

from .hedging import hedge_lag_response
from .nn_mrac import FEATURE_SCALES, INPUTS, NNMRAC, save_weights, weights_path


class DepthMLP(nn.Module):
    """One tanh hidden layer, linear output without bias, centred: u_nn(0) = 0 (rad)."""

    def __init__(self, n_in: int, hidden: int):
        super().__init__()
        self.hidden = nn.Linear(n_in, hidden)
        self.out = nn.Linear(hidden, 1, bias=False)

    def forward(self, xi: torch.Tensor) -> torch.Tensor:
        return self.out(torch.tanh(self.hidden(xi)) - torch.tanh(self.hidden.bias))


# The commands of the training runs after their hold (:func:`command_series`): both directions, steps
# of 2 m, ramps of 0.1 m/s and 5 m moves at 0.2 m/s (a 5 m step saturates the fin and departs on the
# linear design models, open-loop unstable, with the reference-model gains alone).
RICH_COMMANDS = ("step:+2", "step:-2", "ramp:+0.1", "ramp:-0.1", "move:+5:0.2", "move:-5:0.2")
# Holds (m from the start) where the rest penalty asks for u_nn = 0 and du_nn/dxi = 0 (xi = [h, 0, h] scaled).
REST_HOLDS_M = (-10.0, -6.0, -4.0, -3.0, -2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 10.0)


@dataclass
class TrainingConfig:
    """Defaults: the robust variant's training (docs/controllers.md, NN-MRAC). :data:`PAPER_TRAINING`
    is the one the paper variant's weights came from (+2 m steps only, no rest penalty)."""

    design: str = "prestero-table-9.3"  # coefficient set of the design model
    inputs: str = "paper"
    hidden: int = 10
    scales: tuple = (0.8, 1.0, 1.3)
    disturbances: tuple = ("none", "sine")
    commands: tuple = RICH_COMMANDS
    horizon_s: float = 30.0
    hold_s: float = 2.0      # command 0 first (as in the scenarios, which step at t = 10 s)
    regularisation: float = 0.01
    rest_penalty: float = 1e4     # weight on u_nn (rad) and du_nn/d(z, z_m - z, u_m) (rad/m) at the rest holds (0: off)
    rest_holds_m: tuple = REST_HOLDS_M
    saturation_hedge: bool = True  # hedge the saturation in the simulated reference model, as the scenarios do
    iterations: int = 12
    seed: int = 0
    controller_settings: dict = field(default_factory=dict)

    def record(self) -> dict:
        """The settings that reproduce the weights (stored in the weights file's meta)."""
        return {"design": self.design, "inputs": self.inputs, "hidden": self.hidden, "scales": list(self.scales),
                "disturbances": list(self.disturbances), "commands": list(self.commands),
                "horizon_s": self.horizon_s, "hold_s": self.hold_s, "regularisation": self.regularisation,
                "rest_penalty": self.rest_penalty, "rest_holds_m": list(self.rest_holds_m),
                "saturation_hedge": self.saturation_hedge, "iterations": self.iterations, "seed": self.seed,
                "controller_settings": dict(self.controller_settings)}


# The paper variant's weights (controllers/weights/nn_mrac-paper-<set>.npz): +2 m steps, 24 s, 20 iterations.
PAPER_TRAINING = {"commands": ("step:+2",), "horizon_s": 24.0, "rest_penalty": 0.0, "saturation_hedge": False,
                  "iterations": 20}


def command_series(spec: str, t: np.ndarray, hold_s: float) -> np.ndarray:
    """The depth command (m) of one training run: 0 for ``hold_s``, then ``spec``: "step:+2" (a
    step, m), "ramp:-0.1" (a ramp, m/s, to the end of the run) or "move:+5:0.2" (a ramp at 0.2 m/s
    to +5 m, then held)."""
    kind, *sizes = spec.split(":")
    try:
        values = [float(v) for v in sizes]
    except ValueError:
        values = []
    after = np.maximum(t - hold_s, 0.0) * (t >= hold_s - 1e-9)
    if kind == "step" and len(values) == 1:
        return np.where(t >= hold_s - 1e-9, values[0], 0.0)
    if kind == "ramp" and len(values) == 1:
        return values[0] * after
    if kind == "move" and len(values) == 2 and values[1] > 0:
        return np.sign(values[0]) * np.minimum(values[1] * after, abs(values[0]))
    raise ValueError(f"training command {spec!r}: expected 'step:<m>', 'ramp:<m/s>' or 'move:<m>:<m/s>'")


@dataclass
class Rollouts:
    """Stacked discrete closed-loop data for the differentiable simulation (float64 tensors)."""

    phi: torch.Tensor       # (S, 5, 5): plant [w q z theta fin] over one sample
    gam: torch.Tensor       # (S, 5): response to the saturated command
    force: torch.Tensor     # (S, N, 5): effect of a heave-force disturbance per sample
    fin_dist: torch.Tensor  # (S, N): disturbance added to the stern-plane command (rad)
    u_m: torch.Tensor       # (S, N): depth command per run and sample (m)


def _scenarios(cfg: TrainingConfig, design: LinearModel, ctrl: NNMRAC):
    T = ctrl.period_s
    n = int(round(cfg.horizon_s / T))
    tau = ctrl.settings.actuator_tau_s
    t = np.arange(n) * T
    phis, gams, forces, fins, cmds, names = [], [], [], [], [], []
    for scale in cfg.scales:
        pm = from_coefficients(design.coefficients, scale={"hydrodynamic": scale}) if scale != 1.0 else design
        # plant [w q z theta fin], input [fin command, heave force Z (N)]
        a5 = np.zeros((5, 5))
        a5[:4, :4], a5[:4, 4] = pm.A, pm.B[:, 0]
        b5 = np.zeros((5, 2))
        b5[:4, 1] = pm.E[:, 0] if pm.E is not None else 0.0
        if tau > 0:
            a5[4, 4], b5[4, 0] = -1 / tau, 1 / tau
            phi, gam = zoh(a5, b5, T)
        else:  # instant fin: the fin state is the held command
            phi4, gam4 = zoh(pm.A, np.hstack((pm.B, b5[:4, 1:])), T)
            phi, gam = np.zeros((5, 5)), np.zeros((5, 2))
            phi[:4, :4], gam[:4] = phi4, gam4
            gam[4, 0] = 1.0
        for kind in cfg.disturbances:
            force, fin = np.zeros((n, 5)), np.zeros(n)
            if kind == "sine":  # the paper's 3.5 deg at 0.4 rad/s on the stern plane
                fin = math.radians(3.5) * np.sin(0.4 * t)
            elif kind == "bias":  # -9 N heave force: REMUS's net buoyancy (Prestero Table A.1, B - W)
                force[:] = -9.0 * gam[:, 1]
            elif kind != "none":
                raise ValueError(f"unknown training disturbance {kind!r}")
            for spec in cfg.commands:
                phis.append(phi)
                gams.append(gam[:, 0])
                forces.append(force)
                fins.append(fin)
                cmds.append(command_series(spec, t, cfg.hold_s))
                names.append(f"x{scale:g}/{kind}" if tuple(cfg.commands) == ("step:+2",) else f"x{scale:g}/{kind}/{spec}")
    f64 = torch.float64
    data = Rollouts(*(torch.tensor(np.array(a), dtype=f64) for a in (phis, gams, forces, fins, cmds)))
    return data, names, n


def make_residual_fn(cfg: TrainingConfig, ctrl: NNMRAC, data: Rollouts, n_steps: int, shapes):
    """Residuals r(theta) of all runs: (z_m - z) per sample, then sqrt(lambda) u_nn per sample."""
    f64 = torch.float64
    kx0 = torch.tensor(ctrl.Kx0, dtype=f64)
    ku0 = float(ctrl.Ku0)
    phi_m = torch.tensor(ctrl.loop.phi, dtype=f64)
    gam_m = torch.tensor(ctrl.loop.gam[:, 0], dtype=f64)
    lag_g, lag_d = hedge_lag_response(ctrl.ref.Am, ctrl.model.B, ctrl.settings.actuator_tau_s, ctrl.period_s)
    lag_g = torch.tensor(lag_g, dtype=f64)
    gam_b = torch.tensor(ctrl.loop.gam_b, dtype=f64)
    scales = torch.tensor(FEATURE_SCALES[: ctrl.n_in], dtype=f64)
    hedge_sat = cfg.saturation_hedge
    sqrt_rest = math.sqrt(cfg.rest_penalty)
    holds = torch.tensor(cfg.rest_holds_m, dtype=f64)
    xi_rest = torch.stack([holds, torch.zeros_like(holds), holds, *(torch.zeros_like(holds),) * 3], dim=1)[:, : ctrl.n_in] / scales
    lim = ctrl.fin_limit_rad
    n_runs = data.phi.shape[0]
    sqrt_reg = math.sqrt(cfg.regularisation)

    def unflatten(theta):
        out, i = [], 0
        for shp in shapes:
            k = int(np.prod(shp))
            out.append(theta[i:i + k].reshape(shp))
            i += k
        return out

    def residuals(theta: torch.Tensor) -> torch.Tensor:
        w1, b1, w2 = unflatten(theta)
        s = torch.zeros(n_runs, 5, dtype=f64)
        xm = torch.zeros(n_runs, 4, dtype=f64)
        fin_model = torch.zeros(n_runs, dtype=f64)
        errs, regs = [], []
        for k in range(n_steps):
            u_m = data.u_m[:, k]
            x = s[:, :4]
            z = x[:, 2]
            feats = torch.stack([z, xm[:, 2] - z, u_m, x[:, 0], x[:, 1], x[:, 3]], dim=1)
            xi = feats[:, : ctrl.n_in] / scales
            u_nn = ((torch.tanh(xi @ w1.T + b1) - torch.tanh(b1)) @ w2.T).squeeze(-1)
            u = x @ kx0 + ku0 * u_m + u_nn
            u_ctrl = torch.clamp(u, -lim, lim)  # the controller's output (and its hedge's fin model)
            u_fin = torch.clamp(u_ctrl + data.fin_dist[:, k], -lim, lim)
            errs.append(xm[:, 2] - z)
            regs.append(sqrt_reg * u_nn)
            s = torch.einsum("rij,rj->ri", data.phi, s) + data.gam * u_fin[:, None] + data.force[:, k]
            xm = xm @ phi_m.T + gam_m * u_m[:, None]
            if hedge_sat:  # the controller's order: the saturation hedge, then the lag hedge
                xm = xm + gam_b[None, :] * (u_ctrl - u)[:, None]
            xm = xm + lag_g[None, :] * (fin_model - u_ctrl)[:, None]
            fin_model = u_ctrl + (fin_model - u_ctrl) * lag_d
        out = [torch.stack(errs).reshape(-1), torch.stack(regs).reshape(-1)]
        if cfg.rest_penalty:  # u_nn and its slope (rad/m) on the rest holds, where the real loop is linearised
            pre = xi_rest @ w1.T + b1
            out.append(sqrt_rest * ((torch.tanh(pre) - torch.tanh(b1)) @ w2.T).reshape(-1))
            slope = ((1 - torch.tanh(pre) ** 2) * w2) @ w1 / scales  # (holds, inputs): du_nn/d(input) in rad/m
            out.append(sqrt_rest * slope.reshape(-1))
        return torch.cat(out)

    return residuals


def levenberg_marquardt(residuals, theta: torch.Tensor, iterations: int, progress=None):
    """Minimise 1/2 |r(theta)|^2 by Levenberg-Marquardt with Marquardt's diagonal scaling."""
    from torch.func import jacfwd

    mu = 1e-2
    r = residuals(theta)
    loss = 0.5 * float(r @ r)
    history = [loss]
    for _ in range(iterations):
        jac = jacfwd(residuals)(theta)
        g = jac.T @ r
        h = jac.T @ jac
        damp = torch.diag(torch.diag(h)) + 1e-9 * torch.eye(len(theta), dtype=theta.dtype)
        improved = False
        for _ in range(12):
            step = torch.linalg.solve(h + mu * damp, -g)
            r_new = residuals(theta + step)
            new_loss = 0.5 * float(r_new @ r_new)
            if math.isfinite(new_loss) and new_loss < loss:
                theta, r, mu = theta + step, r_new, max(mu / 3, 1e-9)
                improved = True
                break
            mu *= 4
        rel = (loss - new_loss) / loss if improved else 0.0
        if improved:
            loss = new_loss
        history.append(loss)
        if progress is not None:
            progress.set_postfix(loss=f"{loss:.4g}", mu=f"{mu:.1e}")
            progress.update(1)
        if not improved or rel < 1e-7:
            break
    return theta, history


def train(cfg: TrainingConfig = TrainingConfig(), out: Path | None = None, show_progress: bool = True):
    """Train, save the weights to ``out`` (default: the shipped file for the design model) and
    return (path, meta)."""
    from auv_sim.common.logs import show_progress as on_a_terminal
    from tqdm import tqdm

    torch.manual_seed(cfg.seed)
    design = from_coefficients(cfg.design)
    settings = {**cfg.controller_settings, "mode": "online", "inputs": cfg.inputs, "hidden": cfg.hidden}
    ctrl = NNMRAC(design, settings)
    data, names, n = _scenarios(cfg, design, ctrl)
    net = DepthMLP(INPUTS[cfg.inputs], cfg.hidden).double()
    with torch.no_grad():
        net.out.weight.zero_()
    params = [net.hidden.weight, net.hidden.bias, net.out.weight]
    shapes = [tuple(p.shape) for p in params]
    theta0 = torch.cat([p.detach().reshape(-1) for p in params])
    residuals = make_residual_fn(cfg, ctrl, data, n, shapes)
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.iterations, desc="NN-MRAC LM training", disable=not (show_progress and on_a_terminal()))
    theta, history = levenberg_marquardt(residuals, theta0, cfg.iterations, bar)
    bar.close()
    seconds = time.perf_counter() - t0
    i = 0
    with torch.no_grad():
        for p in params:
            k = p.numel()
            p.copy_(theta[i:i + k].reshape(p.shape))
            i += k
    n_samples = n * len(names)
    with torch.no_grad():
        track0 = residuals(theta0)[:n_samples]
        track = residuals(theta)[:n_samples]
    rms = lambda r: float(torch.sqrt(torch.mean(r**2)))  # noqa: E731
    meta = {"inputs": cfg.inputs, "hidden": cfg.hidden, "design_source": design.source,
            "design_A": design.A.tolist(), "seed": cfg.seed, "runs": names, "samples": n_samples,
            "loss_initial": history[0], "loss_final": history[-1], "iterations": len(history) - 1,
            "train_seconds": seconds, "rms_tracking_error_m": rms(track),
            "rms_tracking_error_untrained_m": rms(track0),
            "rate_hz": ctrl.rate_hz, "regularisation": cfg.regularisation, "horizon_s": cfg.horizon_s,
            "training": cfg.record(), "torch": torch.__version__}
    path = out if out is not None else weights_path(design)
    sd = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a bare temporary name
            save_weights(f, sd["hidden.weight"], sd["hidden.bias"], sd["out.weight"], meta)
    return path, meta


def config_from_record(meta: dict) -> TrainingConfig:
    """The TrainingConfig a weights file records (``meta["training"]``); files from before the
    record (the paper variant's) were trained with :data:`PAPER_TRAINING` on their design."""
    rec = meta.get("training")
    if rec is None:
        design = {"eq4(prestero-table-9.3)": "prestero-table-9.3",
                  "linearised(prestero-appb)": "prestero-appb"}.get(meta["design_source"])
        if design is None:
            raise ValueError(f"weights trained for {meta['design_source']!r} record no training settings")
        return TrainingConfig(design=design, inputs=meta["inputs"], hidden=meta["hidden"], seed=meta["seed"],
                              **PAPER_TRAINING)
    return TrainingConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in rec.items()})


def recheck(path: Path) -> dict:
    """A cheap check of a weights file against its record: the training data rebuilt from the
    recorded settings, the loss at the start (network at zero: the data alone) and at the file's
    weights (float32), recorded and recomputed. Seconds, against minutes to retrain."""
    from .nn_mrac import load_weights

    with np.load(path, allow_pickle=False) as blob:
        import json

        meta = json.loads(str(blob["meta_json"]))
    cfg = config_from_record(meta)
    design = from_coefficients(cfg.design)
    w1, b1, w2, _ = load_weights(Path(path), design, cfg.inputs, "recheck")
    ctrl = NNMRAC(design, {**cfg.controller_settings, "mode": "online", "inputs": cfg.inputs, "hidden": cfg.hidden})
    data, names, n = _scenarios(cfg, design, ctrl)
    shapes = [w1.shape, b1.shape, (1, len(b1))]
    residuals = make_residual_fn(cfg, ctrl, data, n, shapes)
    theta = torch.tensor(np.concatenate((w1.ravel(), b1, w2[:-1])), dtype=torch.float64)
    with torch.no_grad():
        r0, r1 = residuals(torch.zeros_like(theta)), residuals(theta)
    return {"runs": names, "loss_initial": (meta["loss_initial"], 0.5 * float(r0 @ r0)),
            "loss_final": (meta["loss_final"], 0.5 * float(r1 @ r1)),
            "rms_tracking_error_m": (meta["rms_tracking_error_m"],
                                     float(torch.sqrt(torch.mean(r1[:n * len(names)] ** 2))))}
