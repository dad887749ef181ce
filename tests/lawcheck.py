"""What the reference-law tests share: the published reference loop in floats (the references of
MRAC and NN-MRAC both follow it), and what they read off a controller at each control step."""

import numpy as np
from scipy.linalg import expm


def outputs(ctrls, batch, t_s: float, xs: np.ndarray, depth_cmd_m: float, names,
            reference: bool = True) -> list[list[float]]:
    """Per controller: [fin command, telemetry ``names``..., reference depth (with ``reference``)]
    after one control step, through ``batch`` (one call for all) or each controller alone when
    ``batch`` is None."""
    if batch is not None:
        us = batch.control(t_s, xs, np.full(len(ctrls), depth_cmd_m))
        tele = batch.telemetry()
        z_m = batch.reference_depth() if reference else None
        return [[us[i]] + [tele[n][i] for n in names] + ([z_m[i]] if reference else []) for i in range(len(ctrls))]
    got = []
    for c, x in zip(ctrls, xs):
        u = c.control(t_s, x, depth_cmd_m)
        tele = c.telemetry()
        got.append([u] + [tele[n] for n in names] + ([c.reference_depth()] if reference else []))
    return got


def against_reference(ctrls, batch, refs, plants, depth_cmd_at, steps: int, names) -> tuple[float, int]:
    """The controllers (alone, or as ``batch``) and their float references (``ref.step(x, z_cmd) ->
    (u, [values of names])``, ``ref.lim``) side by side, each on its own linear plant, for ``steps``
    control periods under ``depth_cmd_at(t_s)``: (the largest difference in the fin command and the
    telemetry ``names``, the steps at which the reference's fin was at its limit)."""
    n_sub = round(ctrls[0].period_s / plants[0].timestep_s)
    worst, at_limit = 0.0, 0
    for k in range(steps):
        t = k * ctrls[0].period_s
        zc = depth_cmd_at(t)
        xs = np.array([p.x for p in plants])
        for g, ref, x, plant in zip(outputs(ctrls, batch, t, xs, zc, names, reference=False), refs, xs, plants):
            u_r, values = ref.step(x, zc)
            worst = max(worst, max(abs(a - b) for a, b in zip(g, [u_r] + values)))
            at_limit += abs(u_r) >= ref.lim
            plant.step(g[0], n_sub)
    return worst, at_limit


def design_terms(c) -> tuple[list[float], list[float], float]:
    """What a model follower's reference reads off its design, in floats: (the row B^T P, so that
    y_e = B^T P e; K_x(0); K_u(0))."""
    b = [float(v) for v in c.model.B[:, 0]]
    P = c.P.tolist()
    bp = [sum(b[i] * P[i][j] for i in range(4)) for j in range(4)]
    return bp, [float(v) for v in c.Kx0], float(c.Ku0)


def clip(v, lo, hi):
    return min(max(v, lo), hi)


def mv(m, v):
    return [sum(m[i][j] * v[j] for j in range(len(v))) for i in range(len(m))]


class ReferenceModel:
    """The reference loop as published: x_m sampled exactly, hedged by the fin's saturation and lag."""

    def __init__(self, am, bm, b, period_s, tau_s):
        def sampled(col, corner=0.0):  # e^{[A_m col; 0 corner] T}: (A_d, its last column, corner)
            big = np.zeros((5, 5))
            big[:4, :4], big[:4, 4], big[4, 4] = am, col, corner
            e = expm(big * period_s)
            return e[:4, :4].tolist(), e[:4, 4].tolist(), float(e[4, 4])

        self.ad, self.gm, _ = sampled(bm)   # x_m+ = A_d x_m + g_m u_m
        _, self.gb, _ = sampled(b)          # saturation hedge: the fin not delivered over a sample
        # lag hedge: int_0^T e^{A_m (T - s)} B e^{-s/tau} ds per unit fin error, and its decay e^{-T/tau}
        _, self.glag, self.decay = sampled(b, -1.0 / tau_s) if tau_s > 0 else (None, [0.0] * 4, 0.0)
        self.xm, self.fin = [0.0] * 4, 0.0

    def step(self, um, u, u_sat, hedge_saturation, hedge_lag):
        xm = [sum(self.ad[i][j] * self.xm[j] for j in range(4)) + self.gm[i] * um for i in range(4)]
        if hedge_saturation and u_sat != u:   # moved by B (u_sat - u)
            xm = [xm[i] + self.gb[i] * (u_sat - u) for i in range(4)]
        if hedge_lag:                         # and by what the lagging fin did not deliver
            xm = [xm[i] + self.glag[i] * (self.fin - u_sat) for i in range(4)]
            self.fin = u_sat + (self.fin - u_sat) * self.decay
        self.xm = xm
