"""Held-out 300 s missions (issue 17, item 6): steps of +3, -4, +5 and -3 m, ramps of 0.1 m/s both
ways, and the paper's sinusoid, on a controller's step scenario; judged on the envelope and chatter.

Used by scripts/nn_mrac_missions.py (the full 300 s) and tests/test_nn_mrac_robust.py (shorter
versions in CI, and the linear plant's ramps in full). Depths are relative to the start (15 m by
default), so every mission stays below the surface and above the rated depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .experiment import run_scenario
from .scenario import load

SINE = {"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"}
# name -> (command table, disturbance table); the steps are +3, -4, +5, -3 m, 60 s apart
MISSIONS = {
    "steps": ({"kind": "sequence", "steps": [[10.0, 3.0], [70.0, -1.0], [130.0, 4.0], [190.0, 1.0]]}, {}),
    "ramp-down": ({"kind": "ramp", "time_s": 10.0, "rate_m_s": 0.1, "size_m": 5.0}, {}),
    "ramp-up": ({"kind": "ramp", "time_s": 10.0, "rate_m_s": 0.1, "size_m": -5.0}, {}),
    "sine": ({"kind": "step", "time_s": 10.0, "size_m": 2.0}, SINE),
}
CHATTER_REVERSALS_PER_S = 2.0   # the project's chatter rule (docs/results.md)
MAX_SATURATED_FRACTION = 0.05   # of the samples after the first 60 s: a saturated limit cycle passes the rule above


@dataclass(frozen=True)
class MissionResult:
    controller: str
    mission: str
    status: str
    fin_reversals_per_s: float
    saturated_fraction: float     # of the controller's fin command at its limit, after the first 60 s
    hold_error_m: float           # largest |depth - command| over the last 10 s of each held command
    fin_peak_to_peak_deg: float   # after the first 60 s

    @property
    def ok(self) -> bool:
        return (self.status == "ok" and self.fin_reversals_per_s <= CHATTER_REVERSALS_PER_S
                and self.saturated_fraction <= MAX_SATURATED_FRACTION)


def hold_error(t: np.ndarray, z: np.ndarray, cmd: np.ndarray, window_s: float = 10.0) -> float:
    """Largest |z - cmd| (m) over the last ``window_s`` of each stretch where the command is constant
    for longer than ``window_s`` (a ramp's samples are not holds)."""
    worst, start = 0.0, 0
    change = np.flatnonzero(np.diff(cmd) != 0) + 1
    for end in [*change, len(t)]:
        if t[end - 1] - t[start] > window_s:
            w = (t >= t[end - 1] - window_s) & (t <= t[end - 1]) & (np.arange(len(t)) >= start)
            worst = max(worst, float(np.abs(z[w] - cmd[w]).max()))
        start = end
    return worst


def run_mission(scenario: str, mission: str, duration_s: float = 300.0, settings: dict | None = None,
                plant: dict | None = None, governor: str | None = None) -> MissionResult:
    """Run ``mission`` on ``scenario`` (a step scenario's plant and controller) for ``duration_s``;
    ``plant``: changes to its [plant] (``study.PLANTS["linear"]``: the linear Table 9.3 plant),
    ``governor``: its [controller] governor ("pitch": the 25 deg pitch-command governor)."""
    if mission not in MISSIONS:
        raise ValueError(f"mission {mission!r} unknown; known: {', '.join(MISSIONS)}")
    command, disturbance = MISSIONS[mission]
    if command["kind"] == "sequence":  # a shorter run keeps the steps that fall within it
        command = {**command, "steps": [s for s in command["steps"] if s[0] < duration_s]}
    sc = load(scenario)
    changes = {"scenario": {"duration_s": duration_s}, "command": command, "disturbance": disturbance}
    if settings or governor:
        changes["controller"] = {**({"settings": settings} if settings else {}),
                                 **({"governor": governor} if governor else {})}
    if plant:
        changes["plant"] = plant
    exp = run_scenario(sc.with_changes(**changes))
    r = exp.result
    late = r["t"] >= min(60.0, 0.5 * duration_s)
    fin = np.degrees(r["controller_cmd"][late])
    lim = np.degrees(r.fin_limit_rad)
    m = exp.metrics
    return MissionResult(sc.controller.name + (f" {settings}" if settings else ""), mission, exp.status,
                         m.fin_reversals_per_s if m is not None else float("nan"),
                         float(np.mean(np.abs(fin) >= lim - 1e-6)) if fin.size else float("nan"),
                         hold_error(r["t"], r["z"], r["depth_cmd"]),
                         float(np.ptp(fin)) if fin.size else float("nan"))
