"""A benchmark score per episode (0-100) from the figures users judge depth control by, and the
metrics it is built from (experiments/metrics.py over the episode's physics-rate history).

The score is ``100 / (1 + J)``: the cost ``J`` adds each figure of :data:`TERMS` over its scale
(a figure at its scale costs 1, as much as all the others at their scales), so a perfect episode
scores 100 and one with J = 1 scores 50. An episode that leaves its envelope (or diverges) scores
0; one that never settles counts the whole window after the first command change as its settling
time. The scales are round figures chosen to weigh the terms alike on ``depth_step`` (where the
shipped controllers' figures sit near a tenth to a half of them), not figures from a source.
"""

from __future__ import annotations

import math

import numpy as np

from ..experiments.metrics import RunMetrics, compute
from ..experiments.signals import DepthCommand

# (RunMetrics field, scale in the field's unit): J = sum of field / scale
TERMS = (
    ("settling_time_s", 20.0),          # last entry into the 2 % band after the first command change
    ("overshoot_pct", 20.0),            # beyond the final command, % of the step
    ("rms_cmd_error_m", 1.0),           # RMS (depth - command) from the first command change on
    ("steady_state_error_m", 0.1),      # mean |depth - command| over the last 10 % of the window
    ("rms_fin_deg", 10.0),              # fin effort
    ("fin_reversals_per_s", 1.0),       # chatter: direction reversals of the logged fin command
    ("rms_fin_rate_deg_s", 100.0),      # chatter: RMS rate of the logged fin command (a fin sinusoid included)
)


def cost(m: RunMetrics, window_s: float) -> float:
    """J of :func:`score`; ``window_s`` (s, from the first command change to the episode's end) stands
    for an infinite settling time; a NaN figure (a zero step's overshoot or settling) costs 0."""
    j = 0.0
    for name, scale in TERMS:
        v = getattr(m, name)
        if name == "settling_time_s" and math.isinf(v):
            v = window_s
        j += 0.0 if math.isnan(v) else max(v, 0.0) / scale
    return j


def score(m: RunMetrics, window_s: float, failed: bool = False) -> float:
    """The episode's score in [0, 100]: 0 where it ``failed`` (left the envelope, broached, diverged),
    else ``100 / (1 + cost(m, window_s))``."""
    return 0.0 if failed else 100.0 / (1.0 + cost(m, window_s))


def episode_metrics(raw: np.ndarray, command: DepthCommand, start_depth_m: float, fin_limit_rad: float
                    ) -> RunMetrics:
    """The metrics of one episode from its raw log rows (physics rate; RemusPlant's layout), against
    ``command`` (depth change from the start, m); the reference is the command itself (the suite
    has no reference model), so the reference-model figures equal the command's."""
    from ..vehicle.plant import RemusPlant

    s = RemusPlant.signals(raw)
    cmd = command.at(s["t"])
    dz = s["z"] - start_depth_m
    return compute(s["t"], dz, cmd, cmd, s["fin"], fin_limit_rad, s["theta"], step_time_s=command.step_time_s,
                   fin_cmd=s["fin_cmd"], roll=s["phi"], yaw=s["psi"])


def episode_info(raw: np.ndarray, command: DepthCommand, start_depth_m: float, fin_limit_rad: float,
                 failure: str, metrics: RunMetrics | None = None) -> dict:
    """What an episode's last step puts in ``info``: ``score``, ``metrics`` (RunMetrics.as_json) and
    ``failure`` ("" or why it ended early). An episode that ended before its first command change
    has no step figures: ``metrics`` None, score 0. ``metrics``: the episode's, where already computed."""
    if float(raw[-1, 0]) < command.step_time_s - 1e-9:
        return {"score": 0.0, "metrics": None, "failure": failure}
    m = metrics if metrics is not None else episode_metrics(raw, command, start_depth_m, fin_limit_rad)
    window_s = max(float(raw[-1, 0]) - command.step_time_s, 0.0)
    return {"score": score(m, window_s, bool(failure)), "metrics": m.as_json(), "failure": failure}


def play(env, policy) -> tuple[float, RunMetrics, dict]:
    """One episode of a suite environment (``suite.load``'s) under ``policy`` (a TimeStep to an action):
    (return, its metrics, its :func:`episode_info`)."""
    ts, ret = env.reset(), 0.0
    while not ts.last():
        ts = env.step(policy(ts))
        ret += ts.reward
    ph, task = env.physics, env.task
    raw = ph.plants.rows(0, ph.rows)
    m = episode_metrics(raw, task.command, ph.start_depth_m, task.fin_limit_rad)
    return ret, m, episode_info(raw, task.command, ph.start_depth_m, task.fin_limit_rad, ph.failure, m)
