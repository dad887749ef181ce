"""One scenario end to end: plant, design model, controller, closed loop, metrics, recording."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..common.errors import InputError
from ..vehicle import linear
from ..vehicle.actuator import FinConfig
from . import metrics
from .closed_loop import ClosedLoopDiverged, Envelope, RunInterrupted, RunResult, control_substeps, run_closed_loop
from .scenario import Scenario, ScenarioError, design_coefficients, plant_coefficients

# Exit status of a run that diverged or left its envelope (bad input is 2, an interrupt 128 + signal).
EXIT_RUN_FAILED = 1


@dataclass
class Experiment:
    """A finished (or stopped) run. ``status``: "ok", "diverged", "left-envelope" or "interrupted";
    ``metrics`` is None unless the run completed."""

    scenario: Scenario
    result: RunResult
    metrics: metrics.RunMetrics | None
    recording: Path | None
    seconds: float
    error: str = ""
    status: str = "ok"


def design_model(sc: Scenario) -> linear.LinearModel:
    """The linear model the controller is designed on (see :func:`scenario.design_coefficients`)."""
    return linear.from_coefficients(design_coefficients(sc.plant))


def build_plant(sc: Scenario):
    cs = plant_coefficients(sc.plant)
    lim = math.radians(sc.plant["fin_limit_deg"]) if sc.plant["fin_limit_deg"] else cs.fin_limit_rad
    rate = sc.plant["fin_rate_limit_deg_s"]
    fin = FinConfig(limit_rad=lim, time_constant_s=sc.plant["fin_time_constant_s"],
                    rate_limit_rad_s=math.radians(rate) if rate else None)
    if sc.plant["kind"] == "linear":
        from ..vehicle.linear_plant import LinearPlant

        return LinearPlant(linear.from_coefficients(cs), timestep_s=sc.physics_timestep_s, fin=fin), {}
    from ..vehicle.plant import RemusPlant
    from ..vehicle.trim import level_trim

    backend = None if sc.plant["backend"] == "auto" else sc.plant["backend"]
    plant = RemusPlant(cs, timestep_s=sc.physics_timestep_s, fin=fin,
                       current_ned_mps=sc.disturbance.current_ned_mps, backend=backend)
    initial = {}
    if sc.plant["start"] == "trim":
        t = level_trim(cs)
        initial = {"u_mps": t.u_mps, "w_mps": t.w_mps, "theta_rad": t.theta_rad, "phi_rad": t.phi_rad,
                   "fin_rad": max(-lim, min(lim, t.fin_rad))}
    return plant, initial


def build_controller(sc: Scenario, model: linear.LinearModel):
    """The scenario's controller designed on ``model`` and its reference model; setting errors name
    the scenario file."""
    from controllers import make_controller
    from controllers.reference_model import reference_settings

    settings = dict(sc.controller["settings"])
    if sc.plant["fin_limit_deg"] and "fin_limit_deg" not in settings:
        settings["fin_limit_deg"] = sc.plant["fin_limit_deg"]
    try:
        ctrl = make_controller(sc.controller["name"], model, settings)
        reference = reference_settings(ctrl.name, settings.get("reference")).build(model, ctrl.fin_limit_rad,
                                                                                   ctrl.name)
    except InputError as e:
        raise ScenarioError(f"{sc.where}: [controller] {e}") from None
    try:
        control_substeps(ctrl.period_s, sc.physics_timestep_s)
    except ValueError:
        raise ScenarioError(f"{sc.where}: [scenario] physics_timestep_s = {sc.physics_timestep_s:g} s does not "
                            f"divide the controller's period of {ctrl.period_s:g} s ({ctrl.rate_hz:g} Hz)") from None
    return ctrl, reference


def run_scenario(sc: Scenario, *, record_path: Path | None = None, progress: bool = False) -> Experiment:
    """Run a scenario. A divergence or a departure from the envelope is reported in the result's
    ``status`` and ``error``; an interrupt (SIGINT/SIGTERM, taken between two steps) raises
    :class:`RunInterrupted` with the partial ``Experiment`` attached as ``.experiment``. The
    recording, if asked for, is written in every case."""
    model = design_model(sc)
    ctrl, reference = build_controller(sc, model)
    plant, initial = build_plant(sc)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=int(round(sc.duration_s / sc.physics_timestep_s)), desc=sc.name, unit="step",
                   file=sys.stderr, leave=False)
    env = Envelope(sc.envelope["max_depth_error_m"], math.radians(sc.envelope["max_pitch_deg"]))
    t0 = time.perf_counter()
    error, status, interrupted = "", "ok", None
    try:
        res = run_closed_loop(plant, ctrl, sc.command, sc.duration_s, disturbances=sc.disturbance,
                              reference=reference, initial=initial, envelope=env,
                              progress=bar.update if bar else None)
    except ClosedLoopDiverged as e:
        res, error, status = e.partial, f"{e.status}: {e}", e.status  # "diverged: ...", "left-envelope: ..."
    except RunInterrupted as e:
        res, error, status, interrupted = e.partial, str(e), "interrupted", e
    finally:
        if bar is not None:
            bar.close()
        plant.close()
    seconds = time.perf_counter() - t0
    res.meta.update(scenario=sc.name, controller=ctrl.name, plant=sc.plant["kind"],
                    coefficients=plant.coefficients.name, design=model.source, status=status, error=error)
    rec = None
    if record_path is not None:
        from .recording import write_recording

        rec = write_recording(record_path, res, sc)
    m = None
    if status == "ok":
        m = metrics.compute(res["t"], res["z"], res["depth_cmd"], res["depth_ref"], res["fin"],
                            res.fin_limit_rad, res["theta"], step_time_s=sc.command.step_time_s,
                            step_m=sc.command.final_m, fin_cmd=res["fin_cmd"])
    exp = Experiment(sc, res, m, rec, seconds, error, status)
    if interrupted is not None:
        interrupted.experiment = exp
        raise interrupted
    return exp


def format_metrics_table(rows: list[tuple[str, metrics.RunMetrics | None, str]]) -> str:
    """A Markdown table, one row per (label, metrics, error)."""
    keys = list(metrics.LABELS)
    head = "| run | " + " | ".join(metrics.LABELS[k] for k in keys) + " |"
    lines = [head, "|---|" + "---:|" * len(keys)]
    for label, m, err in rows:
        if m is None:
            lines.append(f"| {label} | " + " | ".join(["—"] * (len(keys) - 1)) + f" | {err} |")
            continue
        d = m.as_dict()
        lines.append(f"| {label} | " + " | ".join(_fmt(d[k], k) for k in keys) + " |")
    return "\n".join(lines)


def _fmt(v: float, key: str = "") -> str:
    if math.isinf(v):
        return {"settling_time_s": "not settled", "rise_time_s": "never"}.get(key, "inf")
    if math.isnan(v):
        return "no step" if key in ("rise_time_s", "overshoot_pct", "settling_time_s") else "—"
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
