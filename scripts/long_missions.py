"""Every shipped controller on 300 s step sequences (0 -> 2 -> 0 -> 2 -> 4 -> 2 m, 60 s apart) on the
linear plant (Table 9.3) and the nonlinear plant, hydrodynamics x0.7, x1, x1.3, plus the nominal
nonlinear step and the paper's sinusoid over 300 s: the table of docs/results.md ("Long missions").

Run: python scripts/long_missions.py [--controllers pid lqr mrac nn-mrac] [--sensing]
(``--sensing``: every run on the Kalman filter's estimate of the remus100 sensors, docs/sensors.md)
"""

from __future__ import annotations

import argparse

from auv_sim.experiments.experiment import run_scenario
from auv_sim.experiments.missions import hold_error
from auv_sim.experiments.scenario import Replace, load

STEPS = [[10.0, 2.0], [70.0, 0.0], [130.0, 2.0], [190.0, 4.0], [250.0, 2.0]]
HOLD_WINDOW_S = 5.0  # the hold error: the largest |depth - command| over the last 5 s of each hold
LINEAR = {"kind": "linear", "coefficients": "prestero-table-9.3", "design": "auto", "overrides": Replace()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["pid", "lqr", "mrac", "nn-mrac"])
    ap.add_argument("--sensing", action="store_true", help="remus100 sensors and the Kalman filter in every run")
    args = ap.parse_args()
    extra = {"sensors": {"preset": "remus100"}, "estimator": {"kind": "kalman"}} if args.sensing else {}
    print("| controller | plant | status | worst hold error (m) | RMS vs command (m) | fin reversals (1/s) | "
          "gain drift | worst GM | worst PM (deg) | worst DM (s) |")
    print("|---|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for name in args.controllers:
        for plant in ("linear", "nonlinear"):
            for scale in (0.7, 1.0, 1.3):
                pl = {**(LINEAR if plant == "linear" else {}), "scale": {"hydrodynamic": scale}}
                sc = load(f"{name}-step").with_changes(scenario={"duration_s": 300.0}, plant=pl,
                                                       command={"kind": "sequence", "steps": STEPS}, **extra)
                e = run_scenario(sc)
                m, r = e.metrics, e.result
                if m is None:
                    print(f"| {name} | {plant} x{scale} | {e.status} at {r['t'][-1]:.0f} s | | | | | | | |", flush=True)
                    continue
                held = hold_error(r["t"], r["z"], r["depth_cmd"], window_s=HOLD_WINDOW_S)
                print(f"| {name} | {plant} x{scale} | {e.status} | {held:.3f} | {m.rms_cmd_error_m:.3f} | "
                      f"{m.fin_reversals_per_s:.2f} | {m.max_gain_drift:.3f} | {m.worst_gain_margin:.3f} | "
                      f"{m.worst_phase_margin_deg:.1f} | {m.worst_delay_margin_s:.3f} |", flush=True)
    print("\n| controller | nominal nonlinear step: settle (s) | overshoot (%) | RMS vs command (m) | "
          "sine 300 s (nonlinear): steady-state error (m) | fin reversals (1/s) |")
    print("|---|---:|---:|---:|---:|---:|")
    for name in args.controllers:
        step = run_scenario(load(f"{name}-step").with_changes(**extra)).metrics
        sine = run_scenario(load(f"{name}-step").with_changes(
            scenario={"duration_s": 300.0},
            disturbance={"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"}, **extra))
        sm = sine.metrics
        tail = f"{sm.steady_state_error_m:.3f} | {sm.fin_reversals_per_s:.2f}" if sm else f"{sine.status} |"
        print(f"| {name} | {step.settling_time_s:.1f} | {step.overshoot_pct:.1f} | {step.rms_cmd_error_m:.3f} | {tail} |",
              flush=True)


if __name__ == "__main__":
    main()
