"""Open-loop runs: the plant under a stern-plane command history, returned as arrays or CSV."""

from __future__ import annotations

import bisect
import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..common.atomic import atomic_path
from ..common.errors import InputError
from ..common.interrupts import deferred_signals, raise_if_interrupted
from .coefficients import RATED_DEPTH_M
from .plant import PlantDiverged

COLUMNS = ("t", "x", "z", "theta", "u", "w", "q", "fin_cmd", "fin")
# CSV header with units, as in the closed-loop CSV: depth_m is NED depth (m, down), depth_change_m is
# depth - start depth (docs/metrics.md); then the other columns of COLUMNS.
CSV_HEADER = ("t_s", "x_m", "depth_m", "depth_change_m", "theta_rad", "u_mps", "w_mps", "q_rad_s", "fin_cmd_rad",
              "fin_rad")
# The longest open-loop run accepted, in physics steps (about 72 bytes a step).
MAX_STEPS = 1_000_000


@dataclass(frozen=True)
class TimeHistory:
    """Vertical-plane time history in SI units and radians: time t (s), position x, NED depth z (m),
    pitch theta (rad), body velocities u, w (m/s), q (rad/s), commanded and actual stern plane (rad)."""

    t: np.ndarray
    x: np.ndarray
    z: np.ndarray
    theta: np.ndarray
    u: np.ndarray
    w: np.ndarray
    q: np.ndarray
    fin_cmd: np.ndarray
    fin: np.ndarray

    def to_csv(self, path: str | Path) -> Path:
        """Write the history as CSV (header with units), atomically."""
        path = Path(path)
        with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
            w = csv.writer(f)
            w.writerow(CSV_HEADER)
            start = self.z[0] if len(self.z) else 0.0
            cols = (self.t, self.x, self.z, self.z - start, self.theta, self.u, self.w, self.q, self.fin_cmd, self.fin)
            for row in zip(*cols):
                w.writerow([f"{v:.9g}" for v in row])
        return path


def piecewise_constant(schedule: Sequence[tuple[float, float]]) -> Callable[[float], float]:
    """A command from ``[(t_s, angle_rad), ...]``: each angle holds from its time to the next; 0 before."""
    from ..common.arguments import number, shown

    if isinstance(schedule, (str, bytes)) or not hasattr(schedule, "__iter__"):
        raise TypeError(f"run_openloop: command must be a callable of time or a list of (t_s, angle_rad) pairs, got "
                        f"{shown(schedule)}")
    pts = []
    for i, entry in enumerate(schedule):
        if isinstance(entry, (str, bytes)) or not hasattr(entry, "__len__") or len(entry) != 2:
            raise TypeError(f"run_openloop: command[{i}] must be a (t_s, angle_rad) pair, got {shown(entry)}")
        pts.append((number("run_openloop", f"command[{i}] time", entry[0]),
                    number("run_openloop", f"command[{i}] angle", entry[1])))
    pts.sort()
    if any(not (math.isfinite(t) and math.isfinite(a)) for t, a in pts):
        raise ValueError(f"schedule has a non-finite entry: {schedule!r}")
    times = [t for t, _ in pts]

    def command(t: float) -> float:
        i = bisect.bisect_right(times, t + 1e-12) - 1
        return pts[i][1] if i >= 0 else 0.0

    return command


def parse_schedule(pairs: Sequence[str]) -> list[tuple[float, float]]:
    """Parse ``["0:0", "2:-4", "4:0"]`` (time in s : angle in degrees) into ``[(t_s, angle_rad)]``."""
    out = []
    for p in pairs:
        try:
            t, deg = p.split(":")
            t_s, a = float(t), float(deg)
        except ValueError:
            raise InputError(f"--schedule: bad entry {p!r}: expected TIME_S:DEGREES, e.g. 2:-4") from None
        if not (math.isfinite(t_s) and math.isfinite(a)) or t_s < 0:
            raise InputError(f"--schedule: bad entry {p!r}: time must be >= 0 and both numbers finite")
        out.append((t_s, math.radians(a)))
    return out


def step_count(duration_s: float, timestep_s: float, name: str = "duration_s") -> int:
    """The number of physics steps of a run: ``duration_s`` rounded to the nearest physics step,
    refused (naming ``name``) outside 1 .. MAX_STEPS."""
    if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (
            duration_s > 0 and math.isfinite(duration_s)):
        raise InputError(f"{name} must be positive and finite, got {duration_s!r}")
    n = int(round(duration_s / timestep_s))
    if n < 1 or n > MAX_STEPS:
        raise InputError(f"{name} = {duration_s:g} s is {n:,} physics steps of {timestep_s:g} s; "
                         f"allowed: 1 to {MAX_STEPS:,}")
    return n


def run_openloop(plant, command: "Callable[[float], float] | Sequence[tuple[float, float]]",
                 duration_s: float, **initial: float) -> TimeHistory:
    """Run ``plant`` for ``duration_s`` under ``command`` (callable of time in s, or a piecewise-constant
    schedule of (t_s, angle_rad)), from ``plant.reset(**initial)``; one row per physics step.

    On divergence or an interrupt the exception is re-raised with the rows computed so far attached
    as ``err.partial`` (a TimeHistory)."""
    if not all(hasattr(plant, a) for a in ("stepper", "timestep_s", "reset", "LOG_WIDTH")):
        from ..common.arguments import shown

        raise TypeError(f"run_openloop: plant must be a RemusPlant or LinearPlant, got {shown(plant)}")
    if not callable(command):
        command = piecewise_constant(command)
    depth = initial.get("depth_m", 0.0)
    if isinstance(depth, (int, float)) and not isinstance(depth, bool) and depth > RATED_DEPTH_M:
        raise InputError(f"run_openloop: depth_m = {depth:g} m starts beyond the REMUS 100's rated {RATED_DEPTH_M:g} m")
    n = step_count(duration_s, plant.timestep_s)
    raw = np.empty((n + 1, plant.LOG_WIDTH))
    done = 0
    try:
        with deferred_signals():
            plant.reset(**initial)
            plant.log_state(raw[0])
            done = 1
            advance = plant.stepper(raw)
            for i in range(1, n + 1):
                raise_if_interrupted()
                advance(float(command(plant.t)), i, 1)
                done = i + 1
    except (PlantDiverged, KeyboardInterrupt) as e:
        e.partial = _history(plant, raw[:done])
        raise
    return _history(plant, raw)


def _history(plant, raw: np.ndarray) -> TimeHistory:
    s = plant.signals(raw)
    return TimeHistory(*(np.array(s[c]) for c in COLUMNS))
