"""Stern-plane actuator: symmetric saturation, first-order lag and an optional rate limit."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class FinConfig:
    """Fin actuator settings. Defaults: +-13.6 deg (Prestero 2001 Table 2.2), 0.1 s lag
    (Fossen's remus100 model; Prestero's fins are instantaneous), no rate limit (none published)."""

    limit_rad: float = math.radians(13.6)
    time_constant_s: float = 0.1
    rate_limit_rad_s: float | None = None

    def __post_init__(self) -> None:
        if not (self.limit_rad > 0 and math.isfinite(self.limit_rad)):
            raise ValueError(f"fin limit_rad must be positive and finite, got {self.limit_rad!r}")
        if not (self.time_constant_s >= 0 and math.isfinite(self.time_constant_s)):
            raise ValueError(f"fin time_constant_s must be >= 0, got {self.time_constant_s!r}")
        if self.rate_limit_rad_s is not None and not self.rate_limit_rad_s > 0:
            raise ValueError(f"fin rate_limit_rad_s must be positive, got {self.rate_limit_rad_s!r}")


class FinActuator:
    """Discrete fin model; the actual angle is held constant over each physics step (zero-order hold)."""

    def __init__(self, config: FinConfig = FinConfig()):
        self.config = config
        self.reset()

    def reset(self, angle_rad: float = 0.0) -> None:
        lim = self.config.limit_rad
        self.command_rad = 0.0
        self.angle_rad = min(max(angle_rad, -lim), lim)

    def update(self, command_rad: float, dt_s: float) -> float:
        """Advance by ``dt_s`` towards ``command_rad`` (clipped to the limit); return the actual angle."""
        if not math.isfinite(command_rad):
            raise ValueError(f"fin command is not finite: {command_rad!r}")
        c = self.config
        self.command_rad = command_rad
        target = min(max(command_rad, -c.limit_rad), c.limit_rad)
        if c.time_constant_s > 0:
            step = (target - self.angle_rad) * (1.0 - math.exp(-dt_s / c.time_constant_s))
        else:
            step = target - self.angle_rad
        if c.rate_limit_rad_s is not None:
            dmax = c.rate_limit_rad_s * dt_s
            step = min(max(step, -dmax), dmax)
        self.angle_rad = min(max(self.angle_rad + step, -c.limit_rad), c.limit_rad)
        return self.angle_rad
