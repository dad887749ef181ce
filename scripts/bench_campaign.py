"""Benchmark: 1,000 episodes x 60 s of one controller (the *-step scenario, hydrodynamic
coefficients drawn in +-30 %), with 1 and 2 local workers, in one run. Figures go in
docs/benchmarks.md.

Run: python scripts/bench_campaign.py [--controllers pid lqr mrac nn-mrac] [--episodes 1000] [--workers 1 2]
     [--backend local|ray]   (ray: a local Ray started with that many CPUs; its start-up is included)
     [--modes batch single]  (batched episodes, and one at a time, interleaved in one run)
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

SPEC = """[campaign]
name = "bench-{ctrl}"
scenario = "{ctrl}-step"
episodes = {episodes}
seed = 0
duration_s = 60.0
[vary]
"plant.scale.hydrodynamic" = {{ uniform = [0.7, 1.3] }}
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["pid", "lqr", "mrac", "nn-mrac"])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--backend", choices=["local", "ray"], default="local")
    ap.add_argument("--modes", nargs="+", choices=["batch", "single"], default=["batch"])
    args = ap.parse_args()
    from auv_sim.experiments import campaign as C, campaign_run as R, campaign_store as S

    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, Python "
          f"{platform.python_version()}; {args.episodes} episodes x 60 s each, one BLAS thread\n")
    print("| controller | backend | mode | workers | wall (s) | episodes/s | statuses |")
    print("|---|---|---|---:|---:|---:|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for ctrl in args.controllers:
            spec = Path(tmp) / f"{ctrl}.toml"
            spec.write_text(SPEC.format(ctrl=ctrl, episodes=args.episodes))
            campaign = C.load_campaign(spec)
            R.run_campaign(campaign.__class__(**{**campaign.__dict__, "episodes": 4}), Path(tmp) / f"warm-{ctrl}",
                           progress=False)  # builds the library and the design cache first
            for w in args.workers:
                for mode in args.modes:
                    out = Path(tmp) / f"{ctrl}-{w}-{mode}"
                    t0 = time.perf_counter()
                    R.run_campaign(campaign, out, workers=w, progress=False, backend=args.backend,
                                   batch=mode == "batch")
                    wall = time.perf_counter() - t0
                    status = S.Store(out).table().column("status").to_pylist()
                    counts = ", ".join(f"{s} {status.count(s)}" for s in sorted(set(status)))
                    print(f"| {ctrl} | {args.backend} | {mode} | {w} | {wall:.1f} | {args.episodes / wall:.1f} | "
                          f"{counts} |", flush=True)


if __name__ == "__main__":
    main()
