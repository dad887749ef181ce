"""The real loop's margins checked by simulation: the smallest added fin-command delay and the
smallest and largest fin effectiveness that destabilise a hold, found by bisection on closed-loop
runs (nonlinear or linear plant), to set beside controllers/sampled_loop.py's predictions.

A hold run: from its shipped scenario (the controller's settings, plant, design), the vehicle
starts 0.05 deg bow-down of its start state (the kick a 0 m hold needs: nothing else excites it;
small, because the adaptive laws are not linear: MRAC's products of errors damp a 0.5 deg kick's
motion enough to move its 0 m delay margin from 0.008-0.010 s to 0.012 s on the linear plant),
the command ramps at 0.1 m/s to the hold depth, and the run lasts SETTLE_S beyond the ramp plus
two windows of WINDOW_S. "Destabilised": the run diverges or leaves its envelope; or the commanded
fin's oscillation (its RMS about a parabola fitted over the window: a slow tail such as LQR's
integrator's 80 s mode is a trend there, not an oscillation; the loops' crossovers are 1-11
rad/s, periods of 6 s or less, which survive the fit) in the last window is at least that
of the window before (it does not decay) and above FLOOR_DEG (rounding-level dither is not an
oscillation), or above LIMIT_CYCLE_DEG (a sustained oscillation of that size is a failure whatever
its trend: on the nonlinear plant saturation turns growth into a limit cycle); or the depth error's
peak more than doubles from one window to the next, beyond DRIFT_M (a divergence that does not
oscillate). Near the boundary the growth per window is slow, so the bisection's answer is where
the motion stops decaying over WINDOW_S: an instability slower than that is called stable.

Fin effectiveness is scaled in the plant by the coefficient group "fins" ([plant] scale.fins:
Z_uuds, M_uuds, and the rudder's Y_uudr, N_uudr, on the nonlinear set; Z_ds, M_ds on a linear
one), the design model untouched: on the linear plant that multiplies L(z) by the factor exactly.
The delay is FinConfig.delay_s, whole physics steps.
"""

from __future__ import annotations

import math

import numpy as np

from .closed_loop import ClosedLoopDiverged, run_closed_loop
from .scenario import Replace

RAMP_M_S = 0.1
SETTLE_S = 20.0
WINDOW_S = 20.0
KICK_RAD = math.radians(0.05)
FLOOR_DEG = 1e-4
LIMIT_CYCLE_DEG = 1.0
DRIFT_M = 0.01


def hold_scenario(sc, depth_m: float, *, kind: str | None = None, dt_s: float | None = None):
    """``sc`` turned into a hold run at ``depth_m`` (module docstring); ``kind`` "linear" makes the
    plant the design model itself (the design's coefficients, no overrides)."""
    dt_s = dt_s or sc.physics_timestep_s
    ramp_s = abs(depth_m) / RAMP_M_S
    duration = math.ceil((ramp_s + SETTLE_S + 2 * WINDOW_S) / 1.0)
    plant = {}
    if kind == "linear":
        design = sc.resolved.design_coefficients
        plant = {"kind": "linear", "coefficients": getattr(design, "name", sc.plant.coefficients),
                 "overrides": Replace(), "scale": Replace()}
    cmd = {"kind": "ramp", "size_m": float(depth_m), "time_s": 0.0, "rate_m_s": RAMP_M_S} if depth_m else \
        {"kind": "step", "size_m": 0.0, "time_s": 0.0}
    return sc.with_changes(scenario={"duration_s": float(duration), "physics_timestep_s": dt_s},
                           plant=plant, command=Replace(cmd))


def hold_run(sc, *, delay_s: float = 0.0, fin_gain: float = 1.0):
    """(destabilised, the commanded fin's oscillation in the last two windows (deg)) of a
    hold scenario from :func:`hold_scenario` with an added delay and fin effectiveness."""
    from .experiment import _prepare

    changes = {"input_delay_s": float(delay_s)}
    if fin_gain != 1.0:
        changes["scale"] = {"fins": float(fin_gain)}
    sc = sc.with_changes(plant=changes)
    p = _prepare(sc)
    initial = dict(p.initial)
    initial["theta_rad"] = initial.get("theta_rad", 0.0) - KICK_RAD
    try:
        res = run_closed_loop(p.plant, p.controller, sc.command, sc.duration_s, disturbances=sc.disturbance,
                              initial=initial, envelope=p.envelope, start_depth_m=p.start_depth_m)
    except ClosedLoopDiverged:
        return True, (math.inf, math.inf)
    finally:
        p.plant.close()
    t, u = res["t"], np.degrees(res["controller_cmd"])
    err = np.abs(res["z"] - res["depth_cmd"])
    end = t[-1]
    osc, drift = [], []
    for lo, hi in ((end - 2 * WINDOW_S, end - WINDOW_S), (end - WINDOW_S, end + 1e-9)):
        w = (t >= lo) & (t < hi)
        line = np.polyval(np.polyfit(t[w] - lo, u[w], 2), t[w] - lo)
        osc.append(float(np.sqrt(np.mean((u[w] - line) ** 2))))
        drift.append(float(np.max(err[w])))
    late = osc[1]
    diverging = drift[1] > 2 * drift[0] and drift[1] > DRIFT_M
    return bool((late >= osc[0] and late > FLOOR_DEG) or late > LIMIT_CYCLE_DEG or diverging), (osc[0], late)


def smallest_delay(sc, max_delay_s: float = 0.5) -> float:
    """The smallest added delay (s, whole physics steps) that destabilises the hold run ``sc``
    (:func:`hold_scenario`); inf if ``max_delay_s`` does not; 0 if the run is unstable without."""
    dt = sc.physics_timestep_s
    if hold_run(sc)[0]:
        return 0.0
    lo, hi = 0, 1
    cap = round(max_delay_s / dt)
    while not hold_run(sc, delay_s=hi * dt)[0]:
        lo, hi = hi, hi * 2
        if lo >= cap:
            return math.inf
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if hold_run(sc, delay_s=mid * dt)[0] else (mid, hi)
    return hi * dt


def fin_gain_limit(sc, side: str, rel_tol: float = 0.01, cap: float = 4.0) -> float:
    """The fin-effectiveness factor nearest 1 on ``side`` ("upper": > 1, "lower": < 1) that
    destabilises the hold run ``sc``, to ``rel_tol``; inf (upper) or 0 (lower) if ``cap`` (or
    1 / cap) does not; 1 if the run is unstable as it is."""
    if hold_run(sc)[0]:
        return 1.0
    far = cap if side == "upper" else 1.0 / cap
    if not hold_run(sc, fin_gain=far)[0]:
        return math.inf if side == "upper" else 0.0
    good, bad = 1.0, far
    while abs(math.log(bad / good)) > rel_tol:
        mid = math.sqrt(good * bad)
        good, bad = (good, mid) if hold_run(sc, fin_gain=mid)[0] else (mid, bad)
    return bad
