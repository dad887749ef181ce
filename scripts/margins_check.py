"""The real loop's margins against the frozen-gain figures and against simulation (bisection), per
shipped controller and hold: the table in docs/controllers.md ("Margins of the real loop").

    python scripts/margins_check.py [--dt 0.002] [--holds 0 1 3 10] [--jobs 1] [--controllers mrac ...]
                                    [--no-bisection]

About 15 minutes with --jobs 2 on a loaded 2-core machine for the default set.

Real loop: controllers/sampled_loop.py at the hold, on the design model, at the physics step
``--dt`` the runs use. Frozen-gain: controllers/margins.py (continuous time, no sample-and-hold)
at the controller's gains at that hold. Bisection: auv_sim/experiments/margin_check.py on the
linear plant (the design model itself) and the nonlinear plant of the shipped scenario.
"""

from __future__ import annotations

import argparse
import math
from concurrent.futures import ProcessPoolExecutor

SCENARIOS = {"mrac": "mrac-step", "mrac-bounded": "mrac-bounded-step", "nn-mrac": "nn-mrac-step",
             "nn-mrac-offline": "nn-mrac-offline-step", "nn-mrac-paper": "nn-mrac-paper-step",
             "pid": "pid-step", "lqr": "lqr-step",
             "l1": "l1-step", "cl-mrac": "cl-mrac-step"}
DEFAULT = ["mrac", "nn-mrac", "pid", "lqr"]


def one(job):
    name, hold, dt, bisect = job
    from auv_sim.controllers.margins import margins as frozen
    from auv_sim.controllers.sampled_loop import clone, hold_margins
    from auv_sim.experiments.experiment import build_controller, design_model
    from auv_sim.experiments.margin_check import fin_gain_limit, hold_scenario, smallest_delay
    from auv_sim.experiments.scenario import load
    from auv_sim.vehicle.actuator import FinConfig

    base = load(SCENARIOS[name])
    lin = hold_scenario(base, hold, kind="linear", dt_s=dt)
    model = design_model(lin)
    ctrl, _ = build_controller(lin, model)
    real, hp = hold_margins(ctrl, model, hold, fin=FinConfig(limit_rad=model.fin_limit_rad), dt_s=dt)
    at = clone(ctrl)
    at.load_state_vector(hp.c)
    if hasattr(at, "loop"):  # the gains MRAC holds there, K(0) + K_x,i (frozen_feedback reads them)
        at.control(0.0, hp.p[:4], hold)
    fb = at.frozen_feedback()
    fz = frozen(model.A, model.B[:, 0], fb[0], fb[1], 0.1) if fb is not None else None  # None: no frozen loop
    row = {"controller": name, "hold": hold, "real": real, "residual": hp.residual, "frozen": fz}
    for kind, sc in (("linear", lin), ("nonlinear", hold_scenario(base, hold, dt_s=dt))):
        row[kind] = ((smallest_delay(sc), fin_gain_limit(sc, "upper"), fin_gain_limit(sc, "lower")) if bisect
                     else (math.nan,) * 3)
    return row


def fmt(v, digits=3, lower=False):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    if lower and v == 0.0:
        return "< 0.25"
    if math.isinf(v):
        return "> 4" if v > 0 else "< 0.25"
    return f"{v:.{digits}g}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dt", type=float, default=0.002, help="physics step (s) of the runs and the linearisation")
    ap.add_argument("--holds", type=float, nargs="+", default=[0.0, 1.0, 3.0, 10.0])
    ap.add_argument("--controllers", nargs="+", default=DEFAULT, choices=list(SCENARIOS))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--no-bisection", action="store_true", help="the linearisations only (seconds, not minutes)")
    a = ap.parse_args(argv)
    jobs = [(c, h, a.dt, not a.no_bisection) for c in a.controllers for h in a.holds]
    with ProcessPoolExecutor(a.jobs) as pool:
        rows = list(pool.map(one, jobs)) if a.jobs > 1 else list(map(one, jobs))
    print(f"physics step {a.dt:g} s; delays in s; gain margins are factors on the fin effectiveness (up / down)\n")
    print("| controller | hold (m) | real: DM | real: GM up / down | real: PM (deg) | real: spectral radius | "
          "frozen-gain: DM | frozen-gain: GM | frozen-gain: PM (deg) | bisection linear: delay | linear: GM up / down | "
          "bisection nonlinear: delay | nonlinear: GM up / down |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        m, li, nl = r["real"], r["linear"], r["nonlinear"]
        f = r["frozen"] or argparse.Namespace(delay_s=None, gain=None, phase_deg=None)
        print(f"| {r['controller']} | {r['hold']:g} | {fmt(m.delay_s)} | {fmt(m.gain_upper)} / {fmt(m.gain_lower)} | "
              f"{fmt(m.phase_deg)} | {m.spectral_radius:.5f} | {fmt(f.delay_s)} | {fmt(f.gain)} | {fmt(f.phase_deg)} | "
              f"{fmt(li[0])} | {fmt(li[1])} / {fmt(li[2], lower=True)} | {fmt(nl[0])} | {fmt(nl[1])} / {fmt(nl[2], lower=True)} |", flush=True)
        if r["residual"] > 1e-9:
            print(f"  (no rest found at {r['hold']:g} m: residual {r['residual']:.1e})")


if __name__ == "__main__":
    main()
