"""Margins over a run, as telemetry held at the physics rate, and the worst of them.

The real loop's (controllers/sampled_loop.py, the margins the project reports): the controller is
replayed from reset on the run's own samples (the same inputs, noise included: it is
deterministic), and at every whole second its full state, with the plant state, the fin and
the delay line, is linearised with the design model. A point is evaluated again only where the
state moved materially since the last evaluation (by more than MOVED, relative, in any entry: the
Jacobian is at most bilinear in the state, so the margins then move by about as little), so a
hold costs one evaluation (3-10 ms each, measured on a loaded machine: a 300 s step sequence
re-evaluates 109 of its 300 seconds for MRAC, whose bias and gains relax slowly, 144 for NN-MRAC;
0.6 and 1.5 s in all, against 0.5 s for the frozen-gain history); points where the fin command is at its limit are not evaluated (a
saturated fin has no incremental gain: there is no loop to linearise), and hold NaN.

The frozen-gain figures (controllers/margins.py): the controller's gains frozen, every second, on
the continuous design model, the bias, feed-forward and adaptation left out; kept under names
starting ``frozen_``.
"""

from __future__ import annotations

import math

import numpy as np

from auv_sim.controllers.margins import margins

GAIN_KEYS = ("K_w", "K_q", "K_z", "K_theta")  # an adaptive controller's current K_x in its telemetry
EVERY_S = 1.0
MOVED = 1e-3
REAL_KEYS = ("gain_margin", "gain_margin_upper", "gain_margin_lower", "phase_margin_deg", "delay_margin_s",
             "spectral_radius")
FROZEN_KEYS = ("frozen_gain_margin", "frozen_phase_margin_deg", "frozen_delay_margin_s")


def _ticks(t: np.ndarray) -> np.ndarray:
    return np.searchsorted(t, np.arange(0.0, t[-1] + 1e-9, EVERY_S) - 1e-9)


def frozen_margin_history(controller, model, telemetry: dict, t: np.ndarray, fin_tau_s: float) -> dict[str, np.ndarray]:
    """{"frozen_gain_margin", "frozen_phase_margin_deg", "frozen_delay_margin_s"} at every physics
    step (held from the last second), or {} for a controller that is not a frozen linear loop.
    Recomputed only where the gains changed (fixed-gain controllers: once)."""
    fb = controller.frozen_feedback()
    if fb is None or len(t) == 0:
        return {}
    k_x, k_int = fb
    adaptive = all(k in telemetry for k in GAIN_KEYS)
    ticks = _ticks(t)
    out = {k: np.full(len(t), math.nan) for k in FROZEN_KEYS}
    last_k, last = None, None
    for n, i in enumerate(ticks):
        if adaptive:
            k_x = np.array([telemetry[k][i] for k in GAIN_KEYS])
            if not np.isfinite(k_x).all():
                continue
        if last_k is None or np.max(np.abs(k_x - last_k)) > 1e-9:
            last_k, last = k_x.copy(), margins(model.A, model.B[:, 0], k_x, k_int, fin_tau_s)
        end = ticks[n + 1] if n + 1 < len(ticks) else len(t)
        out["frozen_gain_margin"][i:end] = last.gain
        out["frozen_phase_margin_deg"][i:end] = last.phase_deg
        out["frozen_delay_margin_s"][i:end] = last.delay_s
    return out


def real_margin_history(controller, model, signals: dict, fin, dt_s: float, disturbances=None, seen=None
                        ) -> dict[str, np.ndarray]:
    """The real loop's margins (REAL_KEYS) at every physics step, held from the last evaluated
    second (module docstring), or {} for a controller without ``state_vector``. ``signals``: the
    run's (t, w, q, z, theta, fin, controller_cmd, depth_cmd), depth relative to the start; ``fin``:
    the plant's FinConfig; ``disturbances``: the run's, for the noise the controller saw; ``seen``:
    (rows, 4), where the run had sensors, the estimate the controller was given (replayed instead).
    The linearised loop is still full-state feedback: an estimator's own dynamics are not in it."""
    from auv_sim.controllers.sampled_loop import NO_LOOP_MARGINS, clone, margins_at, plant_period

    t = signals["t"]
    if not hasattr(controller, "state_vector") or len(t) == 0:
        return {}
    ctrl = clone(controller)
    ctrl.reset()
    n_sub = round(ctrl.period_s / dt_s)
    d = fin.delay_steps(dt_s)
    plant = plant_period(model, ctrl.period_s, dt_s, fin.time_constant_s, d)
    x_all = np.column_stack([signals[k] for k in ("w", "q", "z", "theta")])
    cmd, fin_angle, u_rec = signals["depth_cmd"], signals["fin"], signals["controller_cmd"]
    quiet = disturbances is None or disturbances.is_quiet()
    if not quiet:
        disturbances.reset()
    want = set(_ticks(t).tolist())
    out = {k: np.full(len(t), math.nan) for k in REAL_KEYS}
    last_s, last, last_i = None, None, None
    rows = range(0, len(t), n_sub)
    lim = ctrl.fin_limit_rad

    def hold(upto: int) -> None:
        if last_i is not None:
            vals = (last.gain, last.gain_upper, last.gain_lower, last.phase_deg, last.delay_s, last.spectral_radius)
            for k, v in zip(REAL_KEYS, vals):
                out[k][last_i:upto] = v

    for k in rows:
        x = x_all[k]
        if not np.isfinite(x).all():
            break
        if k in want:
            c = ctrl.state_vector()
            ring = u_rec[max(0, k - d):k]
            ring = np.concatenate((np.full(d - len(ring), fin_angle[0]), ring)) if d else ring
            s = np.concatenate((x, [fin_angle[k]], ring, c))
            if last_s is None or np.max(np.abs(s - last_s) / (1.0 + np.abs(last_s))) > MOVED:
                hold(k)
                u_here = u_rec[k]
                m = NO_LOOP_MARGINS if abs(u_here) >= lim else margins_at(ctrl, plant, s[:plant.size], c, cmd[k])
                last_s, last, last_i = s, m, k
        given = seen[k] if seen is not None else x if quiet else disturbances.measure(x, float(t[k]))
        ctrl.control(float(t[k]), given, float(cmd[k]))
    hold(len(t))
    return out


def margin_history(controller, model, telemetry: dict, t: np.ndarray, fin_tau_s: float, *, signals=None, fin=None,
                   dt_s: float | None = None, disturbances=None, seen=None) -> dict[str, np.ndarray]:
    """The frozen-gain history and, given the run's ``signals``, its FinConfig ``fin`` and physics
    step ``dt_s``, the real loop's (:func:`real_margin_history`)."""
    out = frozen_margin_history(controller, model, telemetry, t, fin_tau_s)
    if signals is not None:
        out.update(real_margin_history(controller, model, signals, fin, dt_s, disturbances, seen))
    return out


def _nearest_one(g: np.ndarray) -> float:
    g = g[np.isfinite(g) & (g > 0)]
    return float(g[np.argmin(np.abs(np.log(g)))]) if g.size else math.nan


def _low(v: np.ndarray) -> float:
    return float(np.nanmin(v)) if np.isfinite(v).any() else math.nan


def worst(history: dict[str, np.ndarray], frozen: bool = False) -> tuple[float, float, float]:
    """(gain margin nearest 1, smallest phase margin (deg), smallest delay margin (s)) over a run:
    the real loop's, or with ``frozen`` the frozen-gain loop's."""
    keys = FROZEN_KEYS if frozen else ("gain_margin", "phase_margin_deg", "delay_margin_s")
    if not history or keys[0] not in history:
        return math.nan, math.nan, math.nan
    return _nearest_one(history[keys[0]]), _low(history[keys[1]]), _low(history[keys[2]])


def worst_real(history: dict[str, np.ndarray]) -> tuple[float, float, float, float, float, float]:
    """The real loop over a run: (gain margin nearest 1, smallest upper gain margin, largest lower
    gain margin, smallest phase margin (deg), smallest delay margin (s), spectral radius at the last
    evaluated point: the rest a run that settles ends in)."""
    if not history or "gain_margin" not in history:
        return (math.nan,) * 6
    gm, pm, dm = worst(history)
    lo = history["gain_margin_lower"]
    rho = history["spectral_radius"][np.isfinite(history["spectral_radius"])]
    return (gm, _low(history["gain_margin_upper"]), float(np.nanmax(lo)) if np.isfinite(lo).any() else math.nan,
            pm, dm, float(rho[-1]) if rho.size else math.nan)
