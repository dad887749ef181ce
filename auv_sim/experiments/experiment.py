"""One scenario end to end: plant, design model, controller, closed loop, metrics, recording."""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from ..vehicle import linear
from . import metrics
from ..vehicle.actuator import FinConfig
from .closed_loop import ClosedLoopDiverged, RunInterrupted, RunResult, run_closed_loop
from .scenario import Scenario, load, plant_coefficients


@dataclass
class Experiment:
    scenario: Scenario
    result: RunResult
    metrics: metrics.RunMetrics | None
    recording: Path | None
    seconds: float
    error: str = ""


def design_model(sc: Scenario) -> linear.LinearModel:
    """The linear model the controller is designed on: the plant's nominal set (with its overrides,
    without the uncertainty scaling) unless ``design`` names another set."""
    if sc.plant["design"] != "auto":
        return linear.from_coefficients(sc.plant["design"])
    return linear.from_coefficients(plant_coefficients({**sc.plant, "scale": {}}))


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

    plant = RemusPlant(cs, timestep_s=sc.physics_timestep_s, fin=fin,
                       current_ned_mps=sc.disturbance.current_ned_mps)
    initial = {}
    if sc.plant["start"] == "trim":
        t = level_trim(cs)
        initial = {"u_mps": t.u_mps, "w_mps": t.w_mps, "theta_rad": t.theta_rad, "phi_rad": t.phi_rad,
                   "fin_rad": max(-lim, min(lim, t.fin_rad))}
    return plant, initial


def run_scenario(sc: Scenario, *, record_path: Path | None = None, progress: bool = False) -> Experiment:
    """Run a scenario; a divergence or interruption still writes the recording of what happened and
    is reported in ``Experiment.error`` (an interruption is re-raised after recording)."""
    from controllers import make_controller
    from controllers.reference_model import reference_settings

    model = design_model(sc)
    settings = dict(sc.controller["settings"])
    if sc.plant["fin_limit_deg"] and "fin_limit_deg" not in settings:
        settings["fin_limit_deg"] = sc.plant["fin_limit_deg"]
    ctrl = make_controller(sc.controller["name"], model, settings)
    reference = reference_settings(ctrl.name, settings.get("reference")).build(model, ctrl.fin_limit_rad, ctrl.name)
    plant, initial = build_plant(sc)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=int(round(sc.duration_s / sc.physics_timestep_s)), desc=sc.name, unit="step",
                   file=sys.stderr, leave=False)
    t0 = time.perf_counter()
    error, interrupted = "", None
    try:
        res = run_closed_loop(plant, ctrl, sc.command, sc.duration_s, disturbances=sc.disturbance,
                              reference=reference, initial=initial, progress=bar.update if bar else None)
    except ClosedLoopDiverged as e:
        res, error = e.partial, f"diverged: {e}"
    except RunInterrupted as e:
        res, error, interrupted = e.partial, "interrupted", e
    finally:
        if bar is not None:
            bar.close()
        plant.close()
    seconds = time.perf_counter() - t0
    res.meta.update(scenario=sc.name, controller=ctrl.name, plant=sc.plant["kind"],
                    coefficients=plant.coefficients.name, design=model.source, error=error)
    rec = None
    if record_path is not None:
        from .recording import write_recording

        rec = write_recording(record_path, res, sc)
    if interrupted is not None:
        raise interrupted
    m = None
    if not error:
        m = metrics.compute(res["t"], res["z"], res["depth_cmd"], res["depth_ref"], res["fin"],
                            res.fin_limit_rad, res["theta"], step_time_s=sc.command.step_time_s,
                            step_m=sc.command.final_m)
    return Experiment(sc, res, m, rec, seconds, error)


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
    return f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"


def run_scenario_cli(args) -> int:
    sc = load(args.scenario)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rec_path = None if args.no_record else out / f"{sc.name}.rrd"
    exp = run_scenario(sc, record_path=rec_path, progress=True)
    print(f"scenario {sc.name}: {sc.controller['name']} on the {sc.plant['kind']} plant "
          f"({exp.result.meta['coefficients']}), designed on {exp.result.meta['design']}; "
          f"{sc.duration_s:g} s simulated in {exp.seconds:.1f} s")
    print(format_metrics_table([(sc.name, exp.metrics, exp.error)]))
    if exp.metrics is not None:
        (out / f"{sc.name}.json").write_text(json.dumps(exp.metrics.as_dict(), indent=2))
    if args.csv:
        import csv

        p = out / f"{sc.name}.csv"
        with p.open("w", newline="") as f:
            w = csv.writer(f)
            keys = list(exp.result.signals)
            w.writerow(keys)
            w.writerows(zip(*(exp.result.signals[k] for k in keys)))
        print(f"time history: {p}")
    if rec_path is not None:
        print(f"recording: {rec_path}  (replay: rerun {rec_path})")
    if exp.error:
        print(f"auv-sim: error: {exp.error}", file=sys.stderr)
        return 1
    return 0
