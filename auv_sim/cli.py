"""The ``auv-sim`` command line: run scenarios and the paper's study, open-loop runs, listings."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

EPILOG = """examples:
  auv-sim run mrac-step                 closed-loop MRAC, 2 m step, nonlinear plant (recording on)
  auv-sim run scenarios/my.toml --no-record
  auv-sim study paper                   the paper's 3 cases x 4 controllers x 2 plants
  auv-sim list                          scenarios, coefficient sets, controllers
  auv-sim design --rise 1.68            the paper's specification: infeasible, and what is feasible
  auv-sim openloop --schedule 0:0 2:-4 4:0 --duration 10 --out runs/openloop.csv

Sign convention: SNAME (z down = depth, theta bow-up, stern plane > 0 dives). SI units, radians,
except where an option says degrees."""


def _cmd_openloop(args: argparse.Namespace) -> int:
    import math

    from .vehicle.actuator import FinConfig
    from .vehicle.coefficients import resolve
    from .vehicle.openloop import parse_schedule, run_openloop
    from .vehicle.plant import RemusPlant

    scale = {args.scale_group: args.scale} if args.scale is not None else None
    cs = resolve(args.set, scale)
    fin = FinConfig(limit_rad=cs.fin_limit_rad, time_constant_s=args.fin_tau)
    with RemusPlant(cs, timestep_s=args.timestep, fin=fin) as plant:
        hist = run_openloop(plant, parse_schedule(args.schedule), args.duration,
                            depth_m=args.depth, u_mps=args.speed)
    path = hist.to_csv(args.out)
    print(f"wrote {path} ({len(hist.t)} rows; columns t,x,z,theta,u,w,q,fin_cmd,fin; SI, rad)")
    print(f"final: depth {hist.z[-1]:.3f} m, pitch {math.degrees(hist.theta[-1]):.2f} deg, "
          f"u {hist.u[-1]:.3f} m/s")
    return 0


def _cmd_list(args: argparse.Namespace) -> int:
    from .vehicle import coefficients
    from .experiments.scenario import available_scenarios
    from controllers import available_controllers

    print("scenarios:        " + ", ".join(available_scenarios()))
    print("coefficient sets: " + ", ".join(
        f"{n} ({coefficients.load(n).kind})" for n in coefficients.available()))
    print("controllers:      " + ", ".join(available_controllers()))
    print("scaling groups:   nonlinear: " + ", ".join(coefficients.GROUPS["nonlinear"])
          + "; linear: " + ", ".join(coefficients.GROUPS["linear"]))
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    import math
    import warnings

    import numpy as np

    from controllers import reference_model as ref

    from .vehicle import linear

    model = linear.from_coefficients(args.set)
    fin = math.radians(args.fin_limit) if args.fin_limit else model.fin_limit_rad
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows.append(("designed", ref.design(model, step_m=args.step, overshoot_pct=args.overshoot,
                                            rise_time_s=args.rise, settling_time_s=args.settling,
                                            fin_limit_rad=fin, pitch_limit_rad=math.radians(args.pitch_limit))))
    rows.append(("paper-printed", ref.paper_printed(model, args.step)))
    print(f"design model: {model.source}; eigenvalues {np.round(np.sort_complex(model.eigenvalues()), 3)}")
    for label, rm in rows:
        m = rm.metrics
        print(f"\n{label}: {rm.name}")
        print(f"  {args.step:g} m step: rise {m.rise_time_s:.2f} s, overshoot {m.overshoot_pct:.2f} %, "
              f"settling {m.settling_time_s:.2f} s; peak fin {math.degrees(rm.peak_fin_rad):.1f} deg, "
              f"peak pitch {math.degrees(rm.peak_pitch_rad):.1f} deg")
        print(f"  Erzberger residuals {rm.erzberger_residuals[0]:.3g}, {rm.erzberger_residuals[1]:.3g}; "
              f"poles {np.round(np.sort_complex(rm.poles), 3)}")
        if rm.message:
            print(f"  note: {rm.message}")
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    from .experiments.experiment import run_scenario_cli

    return run_scenario_cli(args)


def _cmd_study(args: argparse.Namespace) -> int:
    from .experiments.study import run_study_cli

    return run_study_cli(args)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="auv-sim", description="REMUS depth-control testbed on MuJoCo.",
                                 epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run one closed-loop scenario, print its metrics, write a recording")
    r.add_argument("scenario", nargs="?", default="mrac-step",
                   help="scenario name (see 'auv-sim list') or path to a TOML file (default: mrac-step)")
    r.add_argument("--out", type=Path, default=Path("runs"), help="output folder (default: runs/)")
    r.add_argument("--no-record", action="store_true", help="do not write a Rerun .rrd recording")
    r.add_argument("--csv", action="store_true", help="also write the time history as CSV")
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("study", help="run a study (the paper's: 3 cases x 4 controllers x 2 plants)")
    s.add_argument("name", choices=["paper"], help="which study")
    s.add_argument("--out", type=Path, default=Path("runs/study-paper"), help="output folder")
    s.add_argument("--record", action="store_true", help="write one .rrd recording per run")
    s.add_argument("--plants", default="linear,nonlinear,nonlinear-buoyant",
                   help="comma list of linear, nonlinear (neutral ballast), nonlinear-buoyant (B = 308 N)")
    s.add_argument("--controllers", default="mrac,nn-mrac,nn-mrac-offline,pid,lqr",
                   help="comma list; each X runs with the settings of scenario X-step")
    s.set_defaults(func=_cmd_study)

    d = sub.add_parser("design", help="design a reference model from specifications and show its figures")
    d.add_argument("--set", default="prestero-table-9.3", help="coefficient set of the design model")
    d.add_argument("--step", type=float, default=2.0, help="design step in m (default 2)")
    d.add_argument("--overshoot", type=float, default=2.46, help="overshoot target in %% (default 2.46)")
    d.add_argument("--rise", type=float, default=None, help="10-90 %% rise-time target in s")
    d.add_argument("--settling", type=float, default=None, help="2 %% settling-time target in s")
    d.add_argument("--fin-limit", type=float, default=None, help="fin limit in deg (default: the set's)")
    d.add_argument("--pitch-limit", type=float, default=30.0, help="pitch limit in deg (default 30)")
    d.set_defaults(func=_cmd_design)

    ls = sub.add_parser("list", help="list scenarios, coefficient sets and controllers")
    ls.set_defaults(func=_cmd_list)

    o = sub.add_parser("openloop", help="run the plant under a stern-plane schedule and write a CSV")
    o.add_argument("--schedule", nargs="+", default=["0:0"], metavar="TIME:DEG",
                   help="piecewise-constant stern plane, TIME_S:DEGREES pairs, e.g. 0:0 2:-4 4:0")
    o.add_argument("--duration", type=float, default=10.0, help="seconds (default 10)")
    o.add_argument("--set", default="prestero-appb", help="coefficient set name or TOML path")
    o.add_argument("--scale", type=float, default=None, help="scale factor for --scale-group (e.g. 1.3)")
    o.add_argument("--scale-group", default="hydrodynamic", help="coefficient group to scale")
    o.add_argument("--timestep", type=float, default=0.01, help="physics timestep in s (default 0.01)")
    o.add_argument("--fin-tau", type=float, default=0.1, help="fin lag time constant in s (default 0.1)")
    o.add_argument("--depth", type=float, default=0.0, help="initial depth in m")
    o.add_argument("--speed", type=float, default=None, help="initial surge speed in m/s (default U)")
    o.add_argument("--out", type=Path, default=Path("runs/openloop.csv"), help="CSV path")
    o.set_defaults(func=_cmd_openloop)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, RuntimeError, FileNotFoundError) as e:
        print(f"auv-sim: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
