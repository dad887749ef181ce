"""Benchmark: steps per second and real-time factor of the REMUS plant with hydrodynamics against the
same MJCF stepped bare (no callback), same integrator and timestep, side by side in one run.

Run: python scripts/bench_plant.py [--steps N] [--repeats R]. Results go in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import mujoco

from auv_sim.vehicle.plant import MODEL_PATH, RemusPlant


def _best(fn, steps: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(steps)
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    bare_m = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    bare_d = mujoco.MjData(bare_m)

    def bare(n):
        for _ in range(n):
            mujoco.mj_step(bare_m, bare_d)

    # the bare model first, before any plant installs the process-wide passive callback
    assert mujoco.get_mjcb_passive() is None
    rows = [("bare MJCF (no callback)", _best(bare, args.steps, args.repeats))]
    plant = RemusPlant()
    plant.reset()
    dt = plant.timestep_s
    assert bare_m.opt.timestep == dt and bare_m.opt.integrator == plant.model.opt.integrator

    def hydro(n):
        plant.reset()
        plant.step(0.05, n)

    rows.append(("REMUS plant (hydrodynamics)", _best(hydro, args.steps, args.repeats)))
    plant.close()
    rows = [(name, args.steps / sec, args.steps * dt / sec, sec / args.steps * 1e6) for name, sec in rows]
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}")
    print(f"integrator RK4, timestep {dt * 1e3:.1f} ms, {args.steps} steps, best of {args.repeats}\n")
    print("| model | steps/s | real-time factor | us/step |")
    print("|---|---:|---:|---:|")
    for name, sps, rtf, us in rows:
        print(f"| {name} | {sps:,.0f} | {rtf:,.1f} | {us:.1f} |")
    print(f"\nhydrodynamics cost ratio (plant / bare): {rows[0][1] / rows[1][1]:.1f}x")


if __name__ == "__main__":
    main()
