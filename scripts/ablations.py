"""Ablations: a controller's adaptive ingredients removed one at a time, each variant judged on the
paper's three cases and three 300 s missions on the nonlinear plant, with its real loop's margins
(docs/controllers.md, "Ablations").

    python scripts/ablations.py [--controller mrac] [--scenario mrac-bounded-step] [--settings '{"alpha": 1}']
                                [--only bias ...]
                                [--no-missions] [--jobs 1]

The ingredients are the controller class's ``ABLATIONS``: {name: settings that remove it}, laid over
the settings of the controller's shipped ``<name>-step`` scenario (or ``--scenario``, and ``--settings``). An entry that
changes nothing in the resolved settings (the ingredient is not in this variant) is reported as absent.

Cases (the study's, auv_sim/experiments/study.py, on the shipped nonlinear plant): "step", the 2 m
step; "sine-hold", the paper's 3.5 deg, 0.4 rad/s stern-plane sinusoid at a 0 m hold, 60 s; "plus30",
the step at hydrodynamics x1.3. Missions, 300 s: "steps" (+3, -4, +5, -3 m at 10, 80, 150, 220 s),
"ramp" (+5 m at 0.1 m/s from 10 s, then held), "sine" (the 2 m step with the sinusoid throughout).
Per run: RMS |depth - command|, peak |depth - reference model| (the model follower's own error; for
the hold, the command), fin reversals/s and RMS fin rate of the commanded fin (metrics.fin_chatter),
and the worst real-loop delay margin along the run (experiments/loop_margins.py). Per variant: the
real loop's margins at rest at 0, 1, 3, 10 m holds (controllers/sampled_loop.py, design model, 10 ms).
"""

from __future__ import annotations

import argparse
import json
import math
from concurrent.futures import ProcessPoolExecutor

SINE = {"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"}
CASES = {
    "step": {},
    "sine-hold": {"scenario": {"duration_s": 60.0}, "command": {"kind": "step", "size_m": 0.0, "time_s": 0.0},
                  "disturbance": SINE},
    "plus30": {"plant": {"scale": {"hydrodynamic": 1.3}}},
}
MISSIONS = {
    "steps": {"scenario": {"duration_s": 300.0},
              "command": {"kind": "sequence", "steps": [[10.0, 3.0], [80.0, -1.0], [150.0, 4.0], [220.0, 1.0]]}},
    "ramp": {"scenario": {"duration_s": 300.0},
             "command": {"kind": "ramp", "size_m": 5.0, "time_s": 10.0, "rate_m_s": 0.1}},
    "sine": {"scenario": {"duration_s": 300.0}, "disturbance": SINE},
}
HOLDS_M = (0.0, 1.0, 3.0, 10.0)


def base_scenario(controller: str, settings: dict):
    """The controller's base scenario (``controller`` may be "name:scenario", from --scenario)."""
    from auv_sim.experiments.scenario import load

    name, _, scenario = controller.partition(":")
    sc = load(scenario or f"{name}-step")
    return sc.with_changes(controller={"settings": settings}) if settings else sc


def ingredients(controller: str, settings: dict) -> dict[str, dict | None]:
    """{"default": {}, ingredient: its removing settings, or None where it changes nothing here}."""
    from auv_sim.experiments.experiment import build_controller, design_model

    sc = base_scenario(controller, settings)
    model = design_model(sc)
    ctrl, _ = build_controller(sc, model)
    out = {"default": {}}
    for name, off in getattr(type(ctrl), "ABLATIONS", {}).items():
        other, _ = build_controller(sc.with_changes(controller={"settings": off}), model)
        out[name] = off if repr(other.settings) != repr(ctrl.settings) else None
    return out


def _scenario(controller, settings, off, changes):
    from auv_sim.experiments.scenario import Replace

    sc = base_scenario(controller, {**settings, **off})
    ch = dict(changes)
    if "command" in ch:
        ch["command"] = Replace(ch["command"])
    return sc.with_changes(**ch)


def run_case(job):
    """One (variant, case) run: its figures, or its failure."""
    controller, settings, variant, off, case, changes = job
    from auv_sim.experiments.experiment import run_scenario

    e = run_scenario(_scenario(controller, settings, off, changes))
    m = e.metrics
    row = {"variant": variant, "case": case, "status": e.status}
    if m is None:
        row["message"] = e.error
        return row
    peak = m.max_ref_error_m if math.isfinite(m.max_ref_error_m) else math.nan
    row.update(rms_m=m.rms_cmd_error_m, peak_m=peak, reversals=m.fin_reversals_per_s,
               fin_rate=m.rms_fin_rate_deg_s, dm_run=m.worst_delay_margin_s)
    return row


def hold_table(job):
    """The real loop's margins at rest at each hold, for one variant."""
    controller, settings, variant, off = job
    from auv_sim.controllers.sampled_loop import hold_margins

    from auv_sim.experiments.experiment import build_controller, design_model
    from auv_sim.vehicle.actuator import FinConfig

    sc = base_scenario(controller, {**settings, **off})
    model = design_model(sc)
    ctrl, _ = build_controller(sc, model)
    out = []
    for h in HOLDS_M:
        m, hp = hold_margins(ctrl, model, h, fin=FinConfig(limit_rad=model.fin_limit_rad), dt_s=0.01)
        out.append((h, m, hp.residual))
    return variant, out


def fmt(v, digits=3):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return f"{v:.{digits}g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mrac")
    ap.add_argument("--scenario", help="the base scenario (default: <controller>-step)")
    ap.add_argument("--settings", default="{}", help="JSON settings over the shipped scenario's")
    ap.add_argument("--only", nargs="+", help="ingredients to ablate (default: all); 'default' is always run")
    ap.add_argument("--no-missions", action="store_true")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args()
    settings = json.loads(args.settings)
    if args.scenario:
        args.controller = f"{args.controller}:{args.scenario}"
    found = ingredients(args.controller, settings)
    unknown = sorted(set(args.only or ()) - set(found))
    if unknown:
        raise SystemExit(f"ablations: unknown ingredient(s) {', '.join(unknown)} of {args.controller}; "
                         f"known: {', '.join(n for n in found if n != 'default')}")
    variants = {n: off for n, off in found.items() if off is not None and (n == "default" or not args.only
                                                                            or n in args.only)}
    absent = [n for n, off in found.items() if off is None]
    cases = {**CASES, **({} if args.no_missions else MISSIONS)}
    runs = [(args.controller, settings, v, off, c, ch) for v, off in variants.items() for c, ch in cases.items()]
    holds = [(args.controller, settings, v, off) for v, off in variants.items()]
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        rows = list(pool.map(run_case, runs))
        margins = dict(pool.map(hold_table, holds))
    print(f"{args.controller}, settings {json.dumps(settings)}; ingredients absent here: {', '.join(absent) or 'none'}\n")
    print("| without | case | RMS error (m) | peak error (m) | fin reversals (1/s) | RMS fin rate (deg/s) | "
          "worst real DM on the run (s) |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for r in rows:
        name = "(nothing: default)" if r["variant"] == "default" else r["variant"]
        if r["status"] != "ok" and "rms_m" not in r:
            print(f"| {name} | {r['case']} | {r['status']}: {r.get('message', '')} | | | | |")
            continue
        print(f"| {name} | {r['case']} | {fmt(r['rms_m'])} | {fmt(r['peak_m'])} | {r['reversals']:.2f} | "
              f"{fmt(r['fin_rate'])} | {fmt(r['dm_run'])} |")
    print("\n| without | " + " | ".join(f"{h:g} m hold: DM (s), GM up / down" for h in HOLDS_M) + " |")
    print("|---|" + "---|" * len(HOLDS_M))
    for v, table in margins.items():
        name = "(nothing: default)" if v == "default" else v
        cells = [f"{fmt(m.delay_s)}, {fmt(m.gain_upper)} / {fmt(m.gain_lower)}" for _, m, _ in table]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
