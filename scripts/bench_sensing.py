"""What sensors plus the Kalman filter cost, per simulated second: a single run and a batch of 16
episodes (the campaigns' path), each with the state itself and with the remus100 sensors and the
Kalman filter; the best of ``--repeat`` timings, in CPU time of this process (steadier than wall
time on a shared machine). The issue's target is <= 1.3x.

Run: python scripts/bench_sensing.py [--controller mrac] [--repeat 3] [--batch 16]
"""

from __future__ import annotations

import argparse
import time

from auv_sim.experiments.experiment import run_scenario, run_scenarios
from auv_sim.experiments.scenario import load

SENSING = {"sensors": {"preset": "remus100"}, "estimator": {"kind": "kalman"}}


def best(fn, repeat: int) -> float:
    fn()  # warm: the native library, the designs, the filter's discretisation
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return min(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="mrac")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--batch", type=int, default=16)
    args = ap.parse_args()
    base = load(f"{args.controller}-step")
    sim_s = base.duration_s
    print("| path | state (ms per simulated s) | remus100 + kalman (ms per simulated s) | ratio |")
    print("|---|---:|---:|---:|")
    for label, runner in (("single run", lambda sc: run_scenario(sc, with_margins=False)),
                          (f"batch of {args.batch}", lambda sc: run_scenarios(
                              [sc.with_changes(scenario={"seed": s}) for s in range(args.batch)], batch=True,
                              with_margins=False))):
        n = 1 if label == "single run" else args.batch
        plain = best(lambda r=runner: r(base), args.repeat) / (sim_s * n) * 1e3
        sensed_sc = base.with_changes(**SENSING)
        sensed = best(lambda r=runner, s=sensed_sc: r(s), args.repeat) / (sim_s * n) * 1e3
        print(f"| {label} | {plain:.3f} | {sensed:.3f} | {sensed / plain:.2f} |", flush=True)


if __name__ == "__main__":
    main()
