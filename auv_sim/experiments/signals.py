"""Depth commands and disturbances as small callables of time (SI units, radians)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .schema import choice, key, number, numbers, pairs


@dataclass(frozen=True)
class DepthCommand:
    """Depth command relative to the starting depth (m): a step, a ramp, or a sequence of steps.

    kind "step": ``size_m`` at ``time_s``; "ramp": from ``time_s`` at ``rate_m_s`` up to ``size_m``;
    "sequence": ``steps`` = [[t_s, depth_m], ...], each depth held from its time on. Also a
    scenario's [command] table: its fields are the keys (:func:`schema.key`).
    """

    kind: str = key("step", choice("step", "ramp", "sequence"))
    size_m: float = key(2.0, number())
    time_s: float = key(0.0, number(0))
    rate_m_s: float = key(0.2, number())
    steps: tuple = key((), pairs("[t_s, depth_m]"))

    def __post_init__(self) -> None:
        if self.kind not in ("step", "ramp", "sequence"):
            raise ValueError(f"depth command kind {self.kind!r} unknown; use step, ramp or sequence")
        vals = [self.size_m, self.time_s, self.rate_m_s] + [v for s in self.steps for v in s]
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            raise ValueError(f"depth command has a non-finite or non-numeric value: {self}")
        if self.kind == "sequence" and not self.steps:
            raise ValueError("a 'sequence' depth command needs steps = [[t_s, depth_m], ...]")
        if self.kind == "ramp" and self.rate_m_s <= 0:
            raise ValueError(f"ramp rate_m_s must be positive, got {self.rate_m_s}")

    def __call__(self, t: float) -> float:
        if self.kind == "step":
            return self.size_m if t >= self.time_s - 1e-12 else 0.0
        if self.kind == "ramp":
            return math.copysign(min(abs(self.size_m), max(0.0, t - self.time_s) * self.rate_m_s), self.size_m)
        out = 0.0
        for ts, d in sorted(self.steps):
            if t >= ts - 1e-12:
                out = d
        return out

    def at(self, t: np.ndarray) -> np.ndarray:
        """The command at every time of ``t`` (s), vectorised; equal to calling it at each."""
        t = np.asarray(t, dtype=float)
        if self.kind == "step":
            return np.where(t >= self.time_s - 1e-12, float(self.size_m), 0.0)
        if self.kind == "ramp":
            return np.copysign(np.minimum(abs(self.size_m), np.maximum(0.0, t - self.time_s) * self.rate_m_s),
                               self.size_m)
        out = np.zeros_like(t)
        for ts, d in sorted(self.steps):
            out = np.where(t >= ts - 1e-12, float(d), out)
        return out

    @property
    def step_time_s(self) -> float:
        """When the (first) change of command happens, where step metrics start."""
        return min(s[0] for s in self.steps) if self.kind == "sequence" else self.time_s

    @property
    def final_m(self) -> float:
        return sorted(self.steps)[-1][1] if self.kind == "sequence" else self.size_m


WHERE = ("fin", "pitch-moment", "measurement")


@dataclass(frozen=True)
class Disturbances:
    """The paper's sinusoid (amplitude in degrees of stern plane, frequency rad/s) and where it enters:
    "fin" adds to the stern-plane command, "pitch-moment" applies the moment that much fin would give
    (M_ds at U), "measurement" adds to the measured pitch. Plus Gaussian measurement noise (1 sigma)
    on depth and pitch, and a constant water current (NED, m/s; nonlinear plant only). Also a
    scenario's [disturbance] table (``seed`` is not a key: it is the scenario's)."""

    sine_amplitude_deg: float = key(0.0, number())
    sine_frequency_rad_s: float = key(0.4, number())
    sine_where: str = key("fin", choice(*WHERE))
    noise_depth_m: float = key(0.0, number(0))
    noise_pitch_deg: float = key(0.0, number(0))
    current_ned_mps: tuple = key((0.0, 0.0, 0.0), numbers(3))
    seed: int = 0
    _rng: np.random.Generator = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.sine_where not in WHERE:
            raise ValueError(f"disturbance sine_where {self.sine_where!r} unknown; use one of {', '.join(WHERE)}")
        for k in ("sine_amplitude_deg", "sine_frequency_rad_s", "noise_depth_m", "noise_pitch_deg"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v)) or (k.startswith("noise") and v < 0):
                raise ValueError(f"disturbance {k} must be a finite number (noise >= 0), got {v!r}")
        if len(self.current_ned_mps) != 3 or not all(math.isfinite(c) for c in self.current_ned_mps):
            raise ValueError(f"current_ned_mps must be 3 finite numbers, got {self.current_ned_mps!r}")
        self.reset()

    def reset(self) -> None:
        """Restart the noise sequence from ``seed`` (every run starts here, so runs repeat exactly)."""
        object.__setattr__(self, "_rng", np.random.default_rng(self.seed))

    def is_quiet(self) -> bool:
        """True when :meth:`measure` returns the state unchanged (no noise, no sinusoid on pitch)."""
        return not (self.noise_depth_m or self.noise_pitch_deg or
                    (self.sine_where == "measurement" and self.sine_amplitude_deg))

    def sine_rad(self, t: float) -> float:
        return math.radians(self.sine_amplitude_deg) * math.sin(self.sine_frequency_rad_s * t)

    def measure(self, x: np.ndarray, t: float) -> np.ndarray:
        """The measured state: truth plus noise and, if chosen, the sinusoid on pitch."""
        y = np.array(x, dtype=float)
        if self.noise_depth_m:
            y[2] += self._rng.normal(0.0, self.noise_depth_m)
        if self.noise_pitch_deg:
            y[3] += self._rng.normal(0.0, math.radians(self.noise_pitch_deg))
        if self.sine_where == "measurement":
            y[3] += self.sine_rad(t)
        return y
