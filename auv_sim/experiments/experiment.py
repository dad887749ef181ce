"""One scenario end to end: plant, design model, controller, closed loop, metrics, recording."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..vehicle import linear
from . import metrics
from .closed_loop import (
    ClosedLoopDiverged,
    Envelope,
    RunInterrupted,
    RunResult,
    run_closed_loop,
)
from .scenario import Scenario

# Exit status of a run that diverged or left its envelope (bad input is 2, an interrupt 128 + signal).
EXIT_RUN_FAILED = 1
# The most log rows (physics steps x vehicles) one batch holds: 2e6 rows of 16 doubles are 256 MB.
MAX_BATCH_ROWS = 2_000_000


@dataclass
class Experiment:
    """A finished (or stopped) run. ``status``: "ok", "diverged", "left-envelope", "controller-failed"
    (a plug-in's step raised or returned what is not a finite number) or "interrupted"; ``metrics`` is
    None unless the run completed. ``requirements``: the verdicts (experiments/requirements.py);
    ``notes``: what the controller reports beyond its metrics (steps clipped to the fin limit)."""

    scenario: Scenario
    result: RunResult
    metrics: metrics.RunMetrics | None
    recording: Path | None
    seconds: float
    error: str = ""
    status: str = "ok"
    requirements: list = field(default_factory=list)
    notes: list = field(default_factory=list)


def design_model(sc: Scenario) -> linear.LinearModel:
    """The linear model the controller is designed on (resolved once: :class:`~.resolved.Resolved`)."""
    return sc.resolved.design_model


def build_plant(sc: Scenario):
    """(a fresh plant of the scenario, its initial state)."""
    r = sc.resolved
    initial = r.initial
    return r.plant(), initial


def build_controller(sc: Scenario, model: linear.LinearModel | None = None):
    """(a fresh controller of the scenario, its reference model), designed once on the scenario's
    design model; ``model``, where given, must be that one (``design_model(sc)``)."""
    r = sc.resolved
    if model is not None and model is not r.design_model:
        raise ValueError("build_controller: model must be the scenario's design model, design_model(sc); "
                         "design on another with sc.with_changes(plant={'design': ...})")
    return r.controller(), r.reference


def run_scenario(sc: Scenario, *, record_path: Path | None = None, progress: bool = False,
                 with_margins: bool = True) -> Experiment:
    """Run a scenario. A divergence or a departure from the envelope is reported in the result's
    ``status`` and ``error``; an interrupt (SIGINT/SIGTERM, taken between two steps) raises
    :class:`RunInterrupted` with the partial ``Experiment`` attached as ``.experiment``. The
    recording, if asked for, is written in every case."""
    from ..common.arguments import of_type

    of_type("run_scenario", "sc", sc, Scenario, "a Scenario (auv_sim.load_scenario(name))")
    p = _prepare(sc)
    model, ctrl, reference, plant, initial, env = p.model, p.controller, p.reference, p.plant, p.initial, p.envelope
    bar = None
    if progress:
        from ..common.logs import progress_bar

        bar = progress_bar(total=int(round(sc.duration_s / sc.physics_timestep_s)), desc=sc.name, unit="step",
                           leave=False)
    t0 = time.perf_counter()
    outcome = None
    try:
        outcome = run_closed_loop(plant, ctrl, sc.command, sc.duration_s, disturbances=sc.disturbance,
                                  reference=reference, initial=initial, envelope=env, start_depth_m=p.start_depth_m,
                                  progress=bar.update if bar else None, sensing=p.sensing)
    except (ClosedLoopDiverged, RunInterrupted) as e:
        outcome = e
    finally:
        if bar is not None:
            bar.close()
        plant.close()
    return _finish(sc, model, ctrl, plant, outcome, time.perf_counter() - t0, record_path, with_margins)


def run_scenarios(scenarios: list[Scenario], *, batch: bool = True,
                  record_paths: list[Path | None] | None = None, with_margins: bool = True) -> list[Experiment]:
    """Run many scenarios, in order (recordings where ``record_paths`` names them). With ``batch``,
    those that can share a batched loop (the native nonlinear plant, one controller class with
    equal settings, one timestep and duration) run together through
    :func:`closed_loop.run_closed_loop_batch`: an episode's result is then the same whatever batch it
    is in (tested bit for bit), and agrees with :func:`run_scenario` to rounding; the rest run one
    at a time through :func:`run_scenario`. ``with_margins=False`` skips the adapted-loop margins
    (a few ms per change of gains; campaigns skip them)."""
    from ..common.arguments import of_type, shown

    of_type("run_scenarios", "scenarios", scenarios, (list, tuple), "a list of Scenarios")
    for i, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise TypeError(f"run_scenarios: scenarios[{i}] must be a Scenario, got {shown(sc)}")
    paths = record_paths or [None] * len(scenarios)
    out: list[Experiment | None] = [None] * len(scenarios)
    groups: dict[tuple, list[int]] = {}
    for i, sc in enumerate(scenarios):
        key = _batch_key(sc) if batch else None
        if key is None:
            out[i] = run_scenario(sc, record_path=paths[i], with_margins=with_margins)
        else:
            groups.setdefault(key, []).append(i)
    for key, idx in groups.items():
        per_batch = max(1, MAX_BATCH_ROWS // (key[-1] + 1))  # a batch's log: rows x vehicles x 128 bytes
        for k in range(0, len(idx), per_batch):
            part = idx[k:k + per_batch]
            for i, exp in zip(part, _run_batch([scenarios[i] for i in part], [paths[i] for i in part], with_margins)):
                out[i] = exp
    return out  # type: ignore[return-value]


def _batch_key(sc: Scenario):
    """What episodes of one batch must share, or None where a scenario runs alone."""
    if sc.plant.kind != "nonlinear" or sc.plant.backend == "numpy":
        return None
    from ..vehicle import native

    if not native.available()[0]:
        return None
    from auv_sim.controllers.plugins import absolute

    name = absolute(sc.controller.name, sc.path.parent if sc.path else None)  # one file, one class
    return (name, sc.controller.prefilter, sc.controller.governor, sc.controller.governor_max_pitch_deg, repr(sorted(sc.controller.settings.items())),
            sc.plant.fin_limit_deg, sc.sensors.is_ideal() and sc.estimator.kind == "none",
            sc.physics_timestep_s, int(round(sc.duration_s / sc.physics_timestep_s)))


def _run_batch(scenarios: list[Scenario], record_paths: list, with_margins: bool = True) -> list[Experiment]:
    from .closed_loop import run_closed_loop_batch

    parts = [_prepare(sc) for sc in scenarios]
    plants = [p.plant for p in parts]
    t0 = time.perf_counter()
    try:
        outcomes = run_closed_loop_batch(
            plants, [p.controller for p in parts], [sc.command for sc in scenarios], scenarios[0].duration_s,
            disturbances=[sc.disturbance for sc in scenarios], references=[p.reference for p in parts],
            start_depths_m=[p.start_depth_m for p in parts], initials=[p.initial for p in parts],
            envelopes=[p.envelope for p in parts], sensings=[p.sensing for p in parts])
    finally:
        for p in plants:
            p.close()
    seconds = (time.perf_counter() - t0) / len(scenarios)
    return [_finish(sc, p.model, p.controller, p.plant, o, seconds, rec, with_margins)
            for sc, p, o, rec in zip(scenarios, parts, outcomes, record_paths)]


@dataclass
class Prepared:
    """Everything a scenario's closed loop needs, built from the scenario."""

    model: linear.LinearModel
    controller: object
    reference: object
    plant: object
    initial: dict
    envelope: Envelope
    start_depth_m: float
    sensing: object = None  # auv_sim.sensing.pipeline.EpisodeSensing, or None: the state itself


def _prepare(sc: Scenario) -> Prepared:
    """A run's objects from the scenario's resolution: a fresh controller and plant, the rest shared."""
    r = sc.resolved
    ctrl = r.controller()  # refused before a plant is built
    initial = r.initial
    from ..sensing.pipeline import episode_sensing

    return Prepared(r.design_model, ctrl, r.reference, r.plant(), initial, r.envelope, r.start_depth_m,
                    episode_sensing(sc, r))


def _finish(sc: Scenario, model, ctrl, plant, outcome, seconds: float, record_path: Path | None,
            with_margins: bool = True) -> Experiment:
    """The Experiment of a run's outcome (a RunResult, or the error that stopped it with its partial
    result); writes the recording if asked; re-raises an interrupt with the Experiment attached."""
    error, status, interrupted = "", "ok", None
    if isinstance(outcome, RunInterrupted):
        res, error, status, interrupted = outcome.partial, str(outcome), "interrupted", outcome
    elif isinstance(outcome, ClosedLoopDiverged):
        res, error, status = outcome.partial, f"{outcome.status}: {outcome}", outcome.status
    else:
        res = outcome
    res.meta.update(scenario=sc.name, controller=ctrl.name, plant=sc.plant.kind,
                    coefficients=plant.coefficients.name, design=model.source, status=status, error=error)
    if getattr(plant, "environment", None) is not None:  # [environment]: the water at the vehicle
        from ..environment.telemetry import run_telemetry

        res.telemetry.update(run_telemetry(plant.environment, res.signals, res.start_depth_m,
                                           sc.disturbance.current_ned_mps))
    history, margins = {}, (math.nan,) * 9
    if with_margins:
        from .loop_margins import margin_history, worst, worst_real

        seen = None
        if "z_est_m" in res.telemetry:
            from ..sensing.pipeline import ESTIMATED

            seen = np.column_stack([res.telemetry[k] for k in ESTIMATED])
        history = margin_history(ctrl, model, res.telemetry, res["t"], sc.plant.fin_time_constant_s,
                                 signals=res.signals, fin=plant.fin.config, dt_s=sc.physics_timestep_s,
                                 disturbances=sc.disturbance, seen=seen)
        res.telemetry.update(history)
        gm, up, lo, pm, dm, rho = worst_real(history)
        margins = (gm, pm, dm, up, lo, rho, *worst(history, frozen=True))
    from auv_sim.controllers.plugins import failure_of, note_of

    failure = failure_of(ctrl)  # a plug-in's own failure: its message, not the loop's
    if failure is not None and status != "interrupted":
        status, error = "controller-failed", failure
        res.meta.update(status=status, error=error)
    rec = None
    if record_path is not None:
        from .recording import write_recording

        rec = write_recording(record_path, res, sc)
    m = None
    if status == "ok":
        m = metrics.compute(res["t"], res["z"], res["depth_cmd"], res["depth_ref"], res["fin"],
                            res.fin_limit_rad, res["theta"], step_time_s=sc.command.step_time_s,
                            step_m=sc.command.final_m, fin_cmd=res["fin_cmd"], controller_cmd=res["controller_cmd"],
                            roll=res["phi"], yaw=res["psi"],
                            drift=drift_history(res.telemetry), margins=margins)
        if "z_est_m" in res.telemetry:
            from ..sensing.pipeline import estimation_metrics

            m = dataclasses.replace(m, **estimation_metrics(res, round(ctrl.period_s / sc.physics_timestep_s)))
    from .requirements import evaluate_run

    exp = Experiment(sc, res, m, rec, seconds, error, status, notes=[n for n in [note_of(ctrl)] if n])
    exp.requirements = evaluate_run(sc.requirements.bounds(), exp)
    if interrupted is not None:
        interrupted.experiment = exp
        raise interrupted
    return exp


def drift_history(telemetry: dict):
    """An adaptive controller's |K - K(0)| (MRAC) or |w - w(0)| (NN-MRAC) over the run, else None."""
    for key in ("gain_change_norm", "weight_change_norm"):
        if key in telemetry:
            return telemetry[key]
    return None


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
