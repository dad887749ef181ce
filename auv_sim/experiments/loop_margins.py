"""Margins of the adapted loop over a run: the controller's gains frozen, every second, on the design
model (controllers/margins.py), as telemetry held at the physics rate, and the worst of them."""

from __future__ import annotations

import math

import numpy as np

from auv_sim.controllers.margins import margins

GAIN_KEYS = ("K_w", "K_q", "K_z", "K_theta")  # an adaptive controller's current K_x in its telemetry
EVERY_S = 1.0


def margin_history(controller, model, telemetry: dict, t: np.ndarray, fin_tau_s: float) -> dict[str, np.ndarray]:
    """{"gain_margin", "phase_margin_deg", "delay_margin_s"} at every physics step (held from the last
    second), or {} for a controller that is not a frozen linear loop. Recomputed only where the
    gains changed (fixed-gain controllers: once)."""
    fb = controller.frozen_feedback()
    if fb is None or len(t) == 0:
        return {}
    k_x, k_int = fb
    adaptive = all(k in telemetry for k in GAIN_KEYS)
    ticks = np.searchsorted(t, np.arange(0.0, t[-1] + 1e-9, EVERY_S) - 1e-9)
    out = {k: np.full(len(t), math.nan) for k in ("gain_margin", "phase_margin_deg", "delay_margin_s")}
    last_k, last = None, None
    for n, i in enumerate(ticks):
        if adaptive:
            k_x = np.array([telemetry[k][i] for k in GAIN_KEYS])
            if not np.isfinite(k_x).all():
                continue
        if last_k is None or np.max(np.abs(k_x - last_k)) > 1e-9:
            last_k, last = k_x.copy(), margins(model.A, model.B[:, 0], k_x, k_int, fin_tau_s)
        end = ticks[n + 1] if n + 1 < len(ticks) else len(t)
        out["gain_margin"][i:end] = last.gain
        out["phase_margin_deg"][i:end] = last.phase_deg
        out["delay_margin_s"][i:end] = last.delay_s
    return out


def worst(history: dict[str, np.ndarray]) -> tuple[float, float, float]:
    """(gain margin nearest 1, smallest phase margin (deg), smallest delay margin (s)) over a run."""
    if not history:
        return math.nan, math.nan, math.nan
    g = history["gain_margin"][np.isfinite(history["gain_margin"]) & (history["gain_margin"] > 0)]
    gm = float(g[np.argmin(np.abs(np.log(g)))]) if g.size else math.nan
    pm, dm = history["phase_margin_deg"], history["delay_margin_s"]
    return (gm, float(np.nanmin(pm)) if np.isfinite(pm).any() else math.nan,
            float(np.nanmin(dm)) if np.isfinite(dm).any() else math.nan)
