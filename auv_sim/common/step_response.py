"""Step-response figures (rise, overshoot, settling) of a sampled response: used both by the
reference-model designer (controllers) and by the closed-loop metrics (experiments)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures of depth: 10-90 % rise (s), overshoot (%), 2 % settling (s), final value (m)."""

    rise_time_s: float
    overshoot_pct: float
    settling_time_s: float
    final_value_m: float


def step_metrics(t: np.ndarray, y: np.ndarray, target: float, band: float = 0.02,
                 final: float = 1.0) -> StepMetrics:
    """Rise (10-90 % of ``target``), overshoot beyond and settling within ``band`` of ``final * target``
    (``final`` = 1 unless the response should end elsewhere) of a step response y(t) from y(0) = 0."""
    if target == 0:
        raise ValueError("step metrics need a non-zero target")
    s = y / target
    i10 = np.argmax(s >= 0.1) if np.any(s >= 0.1) else None
    i90 = np.argmax(s >= 0.9) if np.any(s >= 0.9) else None
    rise = float(t[i90] - t[i10]) if i10 is not None and i90 is not None else math.inf
    overshoot = max(0.0, float(s.max() - final) * 100.0)
    outside = np.nonzero(np.abs(s - final) > band)[0]
    if len(outside) == 0:
        settle = 0.0
    elif outside[-1] == len(t) - 1:
        settle = math.inf
    else:
        settle = float(t[outside[-1] + 1])
    return StepMetrics(rise, overshoot, settle, float(y[-1]))
