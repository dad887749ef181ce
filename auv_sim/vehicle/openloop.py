"""Open-loop runs: the plant under a stern-plane command history, returned as arrays or CSV."""

from __future__ import annotations

import bisect
import csv
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

COLUMNS = ("t", "x", "z", "theta", "u", "w", "q", "fin_cmd", "fin")


@dataclass(frozen=True)
class TimeHistory:
    """Vertical-plane time history in SI units and radians: time t (s), position x, depth z (m),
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
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("w", newline="") as f:
            w = csv.writer(f)
            w.writerow(COLUMNS)
            for row in zip(*(getattr(self, c) for c in COLUMNS)):
                w.writerow([f"{v:.9g}" for v in row])
        return path

    @classmethod
    def from_rows(cls, rows: Sequence) -> "TimeHistory":
        arr = np.array([[getattr(r, f.name) for f in fields(cls)] for r in rows]).reshape(-1, len(COLUMNS))
        return cls(*arr.T)


def piecewise_constant(schedule: Sequence[tuple[float, float]]) -> Callable[[float], float]:
    """A command from ``[(t_s, angle_rad), ...]``: each angle holds from its time to the next; 0 before."""
    pts = sorted((float(t), float(a)) for t, a in schedule)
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
            out.append((float(t), math.radians(float(deg))))
        except ValueError:
            raise ValueError(f"bad schedule entry {p!r}: expected TIME_S:DEGREES, e.g. 2:-4") from None
    return out


def run_openloop(plant, command: "Callable[[float], float] | Sequence[tuple[float, float]]",
                 duration_s: float, **initial: float) -> TimeHistory:
    """Run ``plant`` for ``duration_s`` under ``command`` (callable of time in s, or a piecewise-constant
    schedule of (t_s, angle_rad)), from ``plant.reset(**initial)``; one row per physics step."""
    if not callable(command):
        command = piecewise_constant(command)
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(f"duration_s must be positive, got {duration_s!r}")
    s = plant.reset(**initial)
    rows = [_row(s)]
    n = int(round(duration_s / plant.timestep_s))
    for _ in range(n):
        s = plant.step(float(command(plant.t)))
        rows.append(_row(s))
    return TimeHistory.from_rows(rows)


@dataclass(frozen=True)
class _Row:
    t: float
    x: float
    z: float
    theta: float
    u: float
    w: float
    q: float
    fin_cmd: float
    fin: float


def _row(s) -> _Row:
    return _Row(s.t, s.x, s.z, s.theta, s.u, s.w, s.q, s.fin_cmd, s.fin)
