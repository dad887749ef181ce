"""The paper's study on both plants: 3 cases x 4 controllers x 2 plants, plus the published-buoyancy
nonlinear plant, with one table (Markdown, CSV, JSON) and figures like the paper's Figs. 6-13."""

from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from .experiment import format_metrics_table, run_scenario
from .metrics import LABELS
from .scenario import Replace, load

CASES = {
    "nominal": {},
    "sine": {"disturbance": {"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"}},
    "plus30": {"plant": {"scale": {"hydrodynamic": 1.3}}},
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
                sc = load(f"{ctrl}-step")  # the controller's settings are those of its step scenario
                plant_changes = {**PLANTS[plant], **changes.get("plant", {})}
                sc = sc.with_changes(scenario={"name": f"{plant}-{case}-{ctrl}"}, plant=plant_changes,
                                     disturbance=changes.get("disturbance", {}))
                yield plant, case, ctrl, sc


def run_study(out: Path, controllers=("mrac", "nn-mrac", "nn-mrac-offline", "pid", "lqr"),
              plants=("linear", "nonlinear", "nonlinear-buoyant"), record: bool = False):
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    runs = list(study_runs(controllers, plants))
    results = []
    t0 = time.perf_counter()
    for plant, case, ctrl, sc in tqdm(runs, desc="study", unit="run", file=sys.stderr):
        rec = out / "recordings" / f"{sc.name}.rrd" if record else None
        exp = run_scenario(sc, record_path=rec)
        results.append((plant, case, ctrl, exp))
    seconds = time.perf_counter() - t0
    _write_tables(out, results, seconds)
    _write_figures(out, results)
    return results, seconds


def _write_tables(out: Path, results, seconds: float) -> None:
    rows, records = [], []
    for plant, case, ctrl, exp in results:
        rows.append((f"{plant} / {case} / {ctrl}", exp.metrics, exp.error))
        rec = {"plant": plant, "case": case, "controller": ctrl, "error": exp.error,
               "wall_s": round(exp.seconds, 2)}
        values = exp.metrics.as_dict() if exp.metrics is not None else dict.fromkeys(LABELS)
        rec.update({k: _json(v) for k, v in values.items()})
        records.append(rec)
    md = ["# Study: the paper's cases on both plants", "",
          f"{len(results)} runs in {seconds:.0f} s. Metrics from the step (t = 10 s) to the end (t = 40 s); "
          "'RMS vs ref' is against the default reference model of each plant's design model.", "",
          format_metrics_table(rows), ""]
    (out / "results.md").write_text("\n".join(md))
    with (out / "results.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(records[0]))
        w.writeheader()
        w.writerows(records)
    (out / "results.json").write_text(json.dumps({"seconds": seconds, "runs": records}, indent=2))


def _json(v):
    return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v


def _write_figures(out: Path, results) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[tuple[str, str], list] = {}
    for plant, case, ctrl, exp in results:
        groups.setdefault((plant, case), []).append((ctrl, exp))
    for (plant, case), items in groups.items():
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
        first = items[0][1].result
        t = first["t"]
        ax1.plot(t, first["depth_cmd"], "k--", lw=1, label="command")
        ax1.plot(t, first["depth_ref"], color="0.5", lw=2, alpha=0.6, label="reference model")
        for ctrl, exp in items:
            r = exp.result
            label = ctrl + (" (diverged)" if exp.error else "")
            ax1.plot(r["t"], r["z"], lw=1.3, label=label)
            ax2.plot(r["t"], np.degrees(r["fin"]), lw=1.1, label=ctrl)
        lim = math.degrees(first.fin_limit_rad)
        for s in (1, -1):
            ax2.axhline(s * lim, color="r", lw=0.8, ls=":")
        ax1.invert_yaxis()
        ax1.set_ylabel("depth change (m, down)")
        ax1.set_title(f"{plant} plant: {CASE_TITLES[case]}")
        ax1.legend(fontsize=8, loc="lower right")
        ax1.grid(alpha=0.3)
        ax2.set_ylabel("stern plane (deg, > 0 dives)")
        ax2.set_xlabel("time (s)")
        ax2.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(out / f"fig-{plant}-{case}.png", dpi=110)
        plt.close(fig)


def run_study_cli(args) -> int:
    controllers = [c for c in args.controllers.split(",") if c]
    plants = [p for p in args.plants.split(",") if p]
    bad = [p for p in plants if p not in PLANTS]
    if bad:
        raise ValueError(f"unknown plant(s) {', '.join(bad)}; known: {', '.join(PLANTS)}")
    results, seconds = run_study(Path(args.out), controllers, plants, record=args.record)
    print((Path(args.out) / "results.md").read_text())
    print(f"tables and figures in {args.out} ({len(results)} runs, {seconds:.0f} s)")
    return 0
