"""The Kalman filter's consistency figures of docs/sensors.md: a Monte-Carlo set on the linear plant
with the design model the plant's own (the filter's model exact), on the linear plant with the
shipped design mismatch (buoyancy), and on the nonlinear plant; remus100 sensors.

Run: python scripts/sensing_consistency.py [--runs 20]
"""

from __future__ import annotations

import argparse

from auv_sim.experiments.scenario import Replace, load
from auv_sim.sensing.consistency import monte_carlo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--controller", default="lqr")
    args = ap.parse_args()
    exact = {"process_noise_w_mps2_rthz": 1e-6, "process_noise_q_rad_s2_rthz": 1e-6}
    cases = {
        "linear, filter model = plant (Q ~ 0)": ({"plant": Replace(kind="linear")}, exact),
        "linear, design B = W, plant B = 299 N (Q ~ 0)": ({"plant": {"kind": "linear"}}, exact),
        "linear, design mismatch, default Q": ({"plant": {"kind": "linear"}}, {}),
        "nonlinear (default Q)": ({}, {}),
    }
    print("| case | runs | mean NEES (4 if consistent) | 95 % band of the run-average | steps inside | "
          "NIS depth / attitude / gyro / dvl | worst innovation autocorrelation (lags 1-10) / bound |")
    print("|---|---:|---:|---|---:|---|---|")
    for label, (plant, est) in cases.items():
        sc = load(f"{args.controller}-step").with_changes(**plant, sensors={"preset": "remus100"},
                                                         estimator={"kind": "kalman", **est})
        try:
            out = monte_carlo(sc, range(args.runs))
        except RuntimeError as e:
            print(f"| {label} | {args.runs} | {e} | | | | |")
            continue
        lo, hi = out["nees_bounds"]
        nis = " / ".join(f"{out['nis_mean'][s]:.2f}" for s in ("depth", "attitude", "gyro", "dvl"))
        white = " / ".join(f"{w:.3f}<{b:.3f}" if w < b else f"{w:.3f}>{b:.3f}"
                           for w, b in (out["whiteness"][s] for s in ("depth", "attitude", "gyro", "dvl")))
        runs = f"{out['runs']}" + (f" ({len(out['failed'])} failed: {out['failed'][0][:60]})" if out["failed"] else "")
        print(f"| {label} | {runs} | {out['nees_mean']:.2f} | {lo:.2f}-{hi:.2f} | {out['inside']:.0%} | {nis} | "
              f"{white} |", flush=True)


if __name__ == "__main__":
    main()
