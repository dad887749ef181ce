"""The paper's study on both plants: 3 cases x 4 controllers x 2 plants, plus the published-buoyancy
nonlinear plant, with one table (Markdown, CSV, JSON) and figures like the paper's Figs. 6-13."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import re
import time
from pathlib import Path

import numpy as np

from ..common.atomic import atomic_path, output_folder, write_text
from ..common.errors import InputError
from ..common.version import VERSION as __version__
from .closed_loop import RunResult
from .experiment import Experiment, format_metrics_table, run_scenario
from .metrics import LABELS, metrics_from_json
from .outputs import run_record, write_json
from .scenario import Replace, available_scenarios, load

CASES = {
    "nominal": {},
    "sine": {"disturbance": {"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"}},
    # at constant thrust, as the table in docs/results.md was measured: the nonlinear +30 % plant runs at
    # 1.354 m/s, not 1.544 (docs/robustness.md, "Speed held"); the linear model's speed is fixed anyway
    "plus30": {"plant": {"scale": {"hydrodynamic": 1.3}, "thrust": "constant"}},
}
PLANTS = {
    "linear": {"kind": "linear", "coefficients": "prestero-table-9.3", "design": "auto", "overrides": Replace(),
               "start": "level"},
    "nonlinear": {},  # the *-step scenarios: prestero-appb, neutral ballast
    "nonlinear-buoyant": {"overrides": Replace()},  # Prestero's B = 308 N
}
CASE_TITLES = {"nominal": "2 m step", "sine": "2 m step + 3.5 deg, 0.4 rad/s stern-plane sinusoid",
               "plus30": "2 m step, hydrodynamic derivatives +30 %"}


def study_runs(controllers, plants):
    """(plant, case, controller, scenario) for every run of the study."""
    for plant in plants:
        for case, changes in CASES.items():
            if plant == "nonlinear-buoyant" and case != "nominal":
                continue
            for ctrl in controllers:
                sc, label = _step_scenario(ctrl)  # the controller's settings are those of its step scenario
                plant_changes = {**PLANTS[plant], **changes.get("plant", {})}
                sc = sc.with_changes(scenario={"name": f"{plant}-{case}-{label}"}, plant=plant_changes,
                                     disturbance=changes.get("disturbance", {}),
                                     requirements=Replace())  # the step scenario's bounds are its own run's
                yield plant, case, label, sc


PLUGIN_BASE = "lqr-step"  # a plug-in runs on this scenario's plant and command, with its default settings


def _step_scenario(ctrl: str):
    """(scenario, label) of controller ``ctrl``: its step scenario, or for a plug-in (an entry point,
    ``module:Class``, ``file.py:Class`` from the working folder) :data:`PLUGIN_BASE` with it swapped in."""
    if f"{ctrl}-step" in available_scenarios():
        return load(f"{ctrl}-step"), ctrl
    from auv_sim.controllers.plugins import absolute

    label = re.sub(r"[^A-Za-z0-9._+-]", "_", ctrl.rpartition(":")[2])
    return load(PLUGIN_BASE).with_changes(controller=Replace({"name": absolute(ctrl, Path.cwd())})), label


def check_options(controllers, plants) -> None:
    """Refuse an empty or unknown --controllers or --plants list before anything is run or written."""
    known_ctrl = sorted(n[:-5] for n in available_scenarios() if n.endswith("-step"))
    for option, given, known in (("--controllers", controllers, known_ctrl), ("--plants", plants, list(PLANTS))):
        if not given:
            raise InputError(f"study: {option} is empty; known: {', '.join(known)}")
        bad = [g for g in given if g not in known and not (option == "--controllers" and _plugin(g))]
        if bad:
            what = "controller" if option == "--controllers" else "plant"
            raise InputError(f"study: {option}: unknown {what}(s) {', '.join(map(repr, bad))}; "
                             f"known: {', '.join(known)}")


def _plugin(name: str) -> bool:
    """Whether ``name`` can only be a plug-in: a registered entry point, or ``module:Class``."""
    from auv_sim.controllers.plugins import catalogue

    return ":" in name or name in {n for n, _ in catalogue()}


def run_key(sc) -> str:
    """What a stored run depends on: the scenario as parsed and the package version."""
    raw = {k: v for k, v in sc.raw.items() if k != "requirements"}  # a run does not depend on them
    blob = json.dumps({"scenario": raw, "version": __version__}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def run_study(out: Path, controllers=("mrac", "nn-mrac", "nn-mrac-offline", "pid", "lqr"),
              plants=("linear", "nonlinear", "nonlinear-buoyant"), record: bool = False, force: bool = False):
    """Run (or, unless ``force``, reuse) every run of the study, then write its tables and figures.

    Each finished run is stored at once in ``out/runs/`` (its JSON record and its time history), so
    an interrupted study keeps what it finished and a rerun does only what is missing."""
    from ..common.logs import progress_bar

    check_options(controllers, plants)
    out = output_folder(out, "--out")
    store = output_folder(out / "runs", "--out")
    runs = list(study_runs(controllers, plants))
    results, reused = [], 0
    t0 = time.perf_counter()
    for plant, case, ctrl, sc in progress_bar(runs, desc="study", unit="run"):
        rec = out / "recordings" / f"{sc.name}.rrd" if record else None
        key = run_key(sc)
        stored = None if force else _load_run(store, sc, key)
        if stored is not None and (rec is None or rec.exists()):
            results.append((plant, case, ctrl, stored))
            reused += 1
            continue
        exp = run_scenario(sc, record_path=rec)  # an interrupt propagates; finished runs stay stored
        _store_run(store, exp, key)
        results.append((plant, case, ctrl, exp))
    seconds = time.perf_counter() - t0
    _write_tables(out, results, seconds, reused)
    _write_figures(out, results)
    return results, seconds


def _store_run(store: Path, exp, key: str) -> None:
    """The run's time history, then its JSON record (written last: it marks the run as done)."""
    res = exp.result
    with atomic_path(store / f"{exp.scenario.name}.npz") as tmp:
        with tmp.open("wb") as f:
            np.savez(f, fin_limit_rad=res.fin_limit_rad, start_depth_m=res.start_depth_m,
                     **{f"s_{k}": v for k, v in res.signals.items()})
    record = {"key": key, **run_record(exp)}
    with atomic_path(store / f"{exp.scenario.name}.json") as tmp:
        write_json(tmp, record)


def _load_run(store: Path, sc, key: str):
    """The stored Experiment of ``sc`` if its key matches, else None."""
    jp, npz = store / f"{sc.name}.json", store / f"{sc.name}.npz"
    try:
        record = json.loads(jp.read_text(encoding="utf-8"))
        if record.get("key") != key:
            return None
        with np.load(npz) as z:
            signals = {k[2:]: z[k] for k in z.files if k.startswith("s_")}
            res = RunResult(signals, {}, np.zeros((0, 4)), float(z["fin_limit_rad"]), float(z["start_depth_m"]),
                            record["status"] == "ok", record.get("message") or "")
    except (OSError, ValueError, KeyError):
        return None
    res.meta.update({k: record.get(k) for k in ("scenario", "controller", "plant", "coefficients", "design")})
    m = metrics_from_json(record["metrics"]) if record.get("metrics") else None
    return Experiment(sc, res, m, None, float(record.get("wall_s", 0.0)), record.get("message") or "",
                      record["status"])


def _write_tables(out: Path, results, seconds: float, reused: int) -> None:
    rows, records = [], []
    for plant, case, ctrl, exp in results:
        rows.append((f"{plant} / {case} / {ctrl}", exp.metrics, exp.error))
        rec = {"plant": plant, "case": case, "controller": ctrl, "status": exp.status, "error": exp.error,
               "wall_s": round(exp.seconds, 2)}
        values = exp.metrics.as_json() if exp.metrics is not None else dict.fromkeys(LABELS)
        rec.update({k: values.get(k) for k in LABELS})
        records.append(rec)
    md = ["# Study: the paper's cases on both plants", "",
          f"{len(results)} runs ({reused} reused from an earlier run of the study) in {seconds:.0f} s. "
          "Metrics from the step (t = 10 s) to the end (t = 40 s); 'RMS vs ref' is against the default "
          "reference model of each plant's design model.", "",
          format_metrics_table(rows), ""]
    write_text(out / "results.md", "\n".join(md))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(records[0]))
    w.writeheader()
    w.writerows(records)
    write_text(out / "results.csv", buf.getvalue())
    write_text(out / "results.json", json.dumps({"seconds": seconds, "runs": records}, indent=2, allow_nan=False))


def _write_figures(out: Path, results) -> None:
    """One figure per (plant, case): depth, tracking error against the command, pitch and fin. A run
    that failed (diverged or left its envelope) is marked where it ended and clipped, so that the
    others stay readable."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[tuple[str, str], list] = {}
    for plant, case, ctrl, exp in results:
        groups.setdefault((plant, case), []).append((ctrl, exp))
    for (plant, case), items in groups.items():
        fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
        ax_z, ax_e, ax_p, ax_f = axes
        first = items[0][1].result
        t = first["t"]
        ax_z.plot(t, first["depth_cmd"], "k--", lw=1, label="command")
        ax_z.plot(t, first["depth_ref"], color="0.5", lw=2, alpha=0.6, label="reference model")
        good = [exp.result for _, exp in items if exp.status == "ok"] or [first]
        for ctrl, exp in items:
            r = exp.result
            failed = exp.status != "ok"
            label = ctrl + (f" ({exp.status} at t = {r['t'][-1]:.1f} s)" if failed else "")
            (line,) = ax_z.plot(r["t"], r["z"], lw=1.3, label=label, ls=":" if failed else "-")
            ax_e.plot(r["t"], r["z"] - r["depth_cmd"], lw=1.1, color=line.get_color(), ls=line.get_linestyle())
            ax_p.plot(r["t"], np.degrees(r["theta"]), lw=1.1, color=line.get_color(), ls=line.get_linestyle())
            ax_f.plot(r["t"], np.degrees(r["fin"]), lw=1.1, color=line.get_color(), ls=line.get_linestyle())
            if failed:
                ax_z.plot(r["t"][-1], np.clip(r["z"][-1], *_limits(good, "z")), "x", color=line.get_color(), ms=9)
        for ax, key, scale in ((ax_z, "z", 1.0), (ax_e, "error", 1.0), (ax_p, "theta", 180 / math.pi)):
            lo, hi = _limits(good, key)
            ax.set_ylim(lo * scale, hi * scale)
        lim = math.degrees(first.fin_limit_rad)
        for s in (1, -1):
            ax_f.axhline(s * lim, color="r", lw=0.8, ls=":")
        ax_z.invert_yaxis()
        ax_z.set_ylabel("depth change (m, down)")
        ax_z.set_title(f"{plant} plant: {CASE_TITLES[case]}")
        ax_z.legend(fontsize=8, loc="lower right")
        ax_e.set_ylabel("depth - command (m)")
        ax_p.set_ylabel("pitch (deg, bow up)")
        ax_f.set_ylabel("stern plane (deg, > 0 dives)")
        ax_f.set_xlabel("time (s)")
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        with atomic_path(out / f"fig-{plant}-{case}.png") as tmp:
            fig.savefig(tmp, dpi=110, format="png")
        plt.close(fig)


def _limits(results, key: str) -> tuple[float, float]:
    """y-limits (with a margin) that hold every run in ``results`` (the ones that did not fail)."""
    vals = []
    for r in results:
        v = r["z"] - r["depth_cmd"] if key == "error" else r[key]
        v = np.asarray(v)[np.isfinite(v)]
        if key == "z":
            v = np.concatenate((v, r["depth_cmd"]))
        vals.append(v)
    v = np.concatenate(vals)
    lo, hi = float(v.min()), float(v.max())
    pad = 0.08 * (hi - lo) + 1e-6
    return lo - pad, hi + pad


def run_study_cli(args) -> int:
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    plants = [p.strip() for p in args.plants.split(",") if p.strip()]
    results, seconds = run_study(Path(args.out), controllers, plants, record=args.record, force=args.force)
    print((Path(args.out) / "results.md").read_text())
    print(f"tables and figures in {args.out} ({len(results)} runs, {seconds:.0f} s)")
    return 0
