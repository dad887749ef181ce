"""What the reference-law tests read off a controller at each control step, one at a time or batched."""

import numpy as np


def outputs(ctrls, batch, t_s: float, xs: np.ndarray, depth_cmd_m: float, names) -> list[list[float]]:
    """Per controller: [fin command, telemetry ``names``..., reference depth] after one control step,
    through ``batch`` (one call for all) or each controller alone when ``batch`` is None."""
    if batch is not None:
        us = batch.control(t_s, xs, np.full(len(ctrls), depth_cmd_m))
        tele, z_m = batch.telemetry(), batch.reference_depth()
        return [[us[i]] + [tele[n][i] for n in names] + [z_m[i]] for i in range(len(ctrls))]
    got = []
    for c, x in zip(ctrls, xs):
        u = c.control(t_s, x, depth_cmd_m)
        tele = c.telemetry()
        got.append([u] + [tele[n] for n in names] + [c.reference_depth()])
    return got
