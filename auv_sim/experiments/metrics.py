"""Closed-loop metrics of a depth step, computed from a run's time history (SI units)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..common.step_response import StepMetrics, step_metrics


@dataclass(frozen=True)
class RunMetrics:
    """The figures of one run, exact in memory; :meth:`as_json` rounds them (docs/metrics.md, where
    every field is defined). Errors are depth - target (> 0: too deep), so the unsigned figures
    below (|e|, e^2, RMS) do not depend on the sign."""

    rise_time_s: float          # 10-90 % of the step
    overshoot_pct: float        # beyond the final command, % of the step
    settling_time_s: float      # last entry into the 2 % band (inf if never settled), from the step
    steady_state_error_m: float  # mean |depth - command| over the last 10 % of the window
    iae_m_s: float              # integral |depth - command| dt
    ise_m2_s: float             # integral (depth - command)^2 dt
    rms_ref_error_m: float      # RMS (depth - reference-model depth)
    max_ref_error_m: float      # max |depth - reference-model depth|
    peak_fin_deg: float
    rms_fin_deg: float
    saturation_time_s: float    # time with the fin, commanded or actual, at its limit
    peak_pitch_deg: float
    rms_cmd_error_m: float = math.nan       # RMS (depth - command): the headline tracking figure
    fin_reversals_per_s: float = math.nan   # direction reversals of the controller's command (moves > 0.05 deg)
    rms_fin_rate_deg_s: float = math.nan    # RMS rate of the controller's command (both: fin_cmd's where only it is given)
    max_roll_deg: float = math.nan          # largest |roll|
    max_yaw_deg: float = math.nan           # largest |heading - initial heading|
    max_gain_drift: float = math.nan        # adaptive controllers: largest |K - K(0)| (2-norm), or |w - w(0)|
    # with sensors ([sensors], [estimator]): the estimate's RMS error per state at the control steps
    # and its mean NEES (of [w, q, z, theta]: 4 if consistent; NaN without a covariance). Not in LABELS:
    # the study's tables stay as they are.
    rms_est_error_w_mps: float = math.nan
    rms_est_error_q_rad_s: float = math.nan
    rms_est_error_z_m: float = math.nan
    rms_est_error_theta_rad: float = math.nan
    mean_nees: float = math.nan
    worst_gain_margin: float = math.nan     # of the real sampled loop, every controller state included,
    worst_phase_margin_deg: float = math.nan  # linearised on the design model where the run's state moved
    worst_delay_margin_s: float = math.nan  # (experiments/loop_margins.py): the gain margin nearest 1, the
    worst_gain_margin_upper: float = math.nan  # smallest phase and delay margins, the smallest upper and the
    worst_gain_margin_lower: float = math.nan  # largest lower gain margin (factors on the fin effectiveness),
    end_spectral_radius: float = math.nan   # and the closed loop's spectral radius at the run's last point
    frozen_gain_margin: float = math.nan    # the same three of the loop with the gains frozen (bias,
    frozen_phase_margin_deg: float = math.nan  # feed-forward and adaptation left out, continuous time:
    frozen_delay_margin_s: float = math.nan  # controllers/margins.py), worst over the run

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def as_json(self) -> dict:
        """The figures for JSON, each to :data:`JSON_DIGITS` significant digits; no Infinity or NaN
        (null instead), and explicit flags for what a null means: ``settled`` (within 2 % by the
        end), ``rose`` (reached 90 % of the step)."""
        d = {k: significant(v) for k, v in asdict(self).items()}
        d["settled"] = math.isfinite(self.settling_time_s)
        d["rose"] = math.isfinite(self.rise_time_s)
        return d


# Significant digits of a figure in JSON: 6 keep every digit a 0.01 s step or a float64 sum of them
# means (11.38 s, not 11.380000000000711) and no more; the in-memory figures stay exact.
JSON_DIGITS = 6


def significant(v: float, digits: int = JSON_DIGITS) -> float | None:
    """``v`` rounded to ``digits`` significant digits (a float), or None where it is not finite."""
    v = float(v)
    return float(f"{v:.{digits}g}") if math.isfinite(v) else None


def metrics_from_json(d: dict) -> RunMetrics:
    """The inverse of :meth:`RunMetrics.as_json` (null rise or settling time back to infinity)."""
    values = {}
    for f in fields(RunMetrics):
        v = d.get(f.name)
        values[f.name] = (math.inf if f.name in ("rise_time_s", "settling_time_s") else math.nan) if v is None else v
    return RunMetrics(**values)


LABELS = {
    "rise_time_s": "rise (s)", "overshoot_pct": "overshoot (%)", "settling_time_s": "settle 2% (s)",
    "steady_state_error_m": "ss error (m)", "iae_m_s": "IAE (m s)", "ise_m2_s": "ISE (m2 s)",
    "rms_ref_error_m": "RMS vs ref (m)", "max_ref_error_m": "max vs ref (m)", "peak_fin_deg": "peak fin (deg)",
    "rms_fin_deg": "RMS fin (deg)", "saturation_time_s": "saturated (s)", "peak_pitch_deg": "peak pitch (deg)",
    "rms_cmd_error_m": "RMS vs cmd (m)", "fin_reversals_per_s": "fin reversals (1/s)",
    "rms_fin_rate_deg_s": "RMS fin rate (deg/s)", "max_roll_deg": "max roll (deg)", "max_yaw_deg": "max yaw (deg)",
    "max_gain_drift": "gain drift", "worst_gain_margin": "worst GM", "worst_phase_margin_deg": "worst PM (deg)",
    "worst_delay_margin_s": "worst DM (s)", "worst_gain_margin_upper": "worst GM up",
    "worst_gain_margin_lower": "worst GM down", "end_spectral_radius": "end spectral radius",
    "frozen_gain_margin": "frozen-gain GM", "frozen_phase_margin_deg": "frozen-gain PM (deg)",
    "frozen_delay_margin_s": "frozen-gain DM (s)",
}
CHATTER_HYSTERESIS_RAD = math.radians(0.05)
MARGIN_FIELDS = tuple(f.name for f in fields(RunMetrics))[-9:]  # the real loop's six, the frozen-gain three


def fin_chatter(t, fin_cmd, hysteresis_rad: float = CHATTER_HYSTERESIS_RAD) -> tuple[float, float]:
    """(direction reversals per second, RMS rate in deg/s) of a commanded fin. A reversal counts once
    the fin has moved more than ``hysteresis_rad`` back from its last extreme, so rounding-level
    dither is not chatter; a 0.5 Hz oscillation of 1 deg counts 1 reversal a second."""
    t, u = np.asarray(t, dtype=float), np.asarray(fin_cmd, dtype=float)
    if len(t) < 3 or t[-1] <= t[0]:
        return math.nan, math.nan
    rate = np.diff(u) / np.diff(t)
    reversals, direction, extreme = 0, 0, float(u[0])
    for v in u[np.r_[True, np.diff(u) != 0]].tolist():  # held samples say nothing new
        if direction == 0:
            if abs(v - extreme) > hysteresis_rad:
                direction, extreme = (1 if v > extreme else -1), v
        elif direction * (v - extreme) > 0:
            extreme = v  # still going the same way
        elif abs(v - extreme) > hysteresis_rad:
            reversals, direction, extreme = reversals + 1, -direction, v
    return reversals / float(t[-1] - t[0]), math.degrees(float(np.sqrt(np.mean(rate**2))))


def compute(t, depth, command, reference, fin, fin_limit_rad, pitch, *, step_time_s=0.0, step_m=None,
            band=0.02, fin_cmd=None, controller_cmd=None, roll=None, yaw=None, drift=None,
            margins=(math.nan,) * 9) -> RunMetrics:
    """Metrics over t >= step_time_s of depth against a step of ``step_m`` (depth, command and
    reference on one datum: the run's are depth changes from the start).
    A zero step (a depth hold) has no rise, overshoot or settling figures (NaN). The fin counts as
    saturated while the actual fin or the command ``fin_cmd`` (rad) is at the limit. Chatter is that of
    ``controller_cmd``, the controller's own command (rad; default ``fin_cmd``): a disturbance added
    at the fin moves ``fin_cmd`` and is not the controller's chatter. Chatter, roll,
    yaw (rad) and ``drift`` (an adaptive controller's |K - K(0)| history) are over the whole run.
    ``margins``: the last nine fields in order (fewer: the rest NaN)."""
    fin_cmd = fin if fin_cmd is None else fin_cmd
    reversals, fin_rate = fin_chatter(t, fin_cmd if controller_cmd is None else controller_cmd)
    roll_max = math.degrees(float(np.max(np.abs(roll)))) if roll is not None and len(roll) else math.nan
    yaw_max = (math.degrees(float(np.max(np.abs(np.unwrap(np.asarray(yaw)) - yaw[0]))))
               if yaw is not None and len(yaw) else math.nan)
    drift = np.asarray(drift, dtype=float) if drift is not None else np.array([])
    drift_max = float(np.nanmax(drift)) if np.isfinite(drift).any() else math.nan
    arrays = map(np.asarray, (t, depth, command, reference, fin, pitch, fin_cmd))
    t, depth, command, reference, fin, pitch, fin_cmd = arrays
    w = t >= step_time_s - 1e-9
    t, depth, command, reference, fin, pitch, fin_cmd = (a[w] for a in (t, depth, command, reference, fin,
                                                                        pitch, fin_cmd))
    tt = t - t[0]
    y0 = depth[0]
    step = float(command[-1] - y0) if step_m is None else step_m
    if step == 0:
        sm = StepMetrics(math.nan, math.nan, math.nan, float(depth[-1] - y0))
    else:
        sm = step_metrics(tt, depth - y0, step, band, final=(command[-1] - y0) / step)
    err = depth - command  # the project's sign (docs/metrics.md); every figure of it is unsigned
    dt = np.diff(t, prepend=t[0])
    tail = tt >= 0.9 * tt[-1]
    sat = (np.abs(fin) >= fin_limit_rad * (1 - 1e-6)) | (np.abs(fin_cmd) >= fin_limit_rad)
    return RunMetrics(
        sm.rise_time_s, sm.overshoot_pct, sm.settling_time_s, float(np.mean(np.abs(err[tail]))), float(np.sum(np.abs(err) * dt)),
        float(np.sum(err**2 * dt)), float(np.sqrt(np.mean((depth - reference) ** 2))),
        float(np.max(np.abs(depth - reference))), math.degrees(float(np.max(np.abs(fin)))),
        math.degrees(float(np.sqrt(np.mean(fin**2)))), float(np.sum(dt[sat])),
        math.degrees(float(np.max(np.abs(pitch)))), float(np.sqrt(np.mean(err**2))), reversals, fin_rate,
        roll_max, yaw_max, drift_max,
        **dict(zip(MARGIN_FIELDS, tuple(margins) + (math.nan,) * (9 - len(margins)))))
