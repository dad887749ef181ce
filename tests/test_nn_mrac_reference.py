"""NN-MRAC and the reference loop it shares with MRAC, against an independent reference: a plain
Python loop over the published equations (the module docstring of controllers/nn_mrac.py, the
NN-MRAC section of docs/controllers.md, the module docstring of controllers/reference_loop.py), on
the linear plant at +30 % hydrodynamics, 20 s, one settings case at a time.

    u = K_x0 x + K_u0 u_m + u_nn,   u_nn = w^T h,   h = [tanh(W1 xi + b1) - tanh(W1 xi_rest + b1); 1]
    xi = [z, z_m - z, u_m] / [2, 0.5, 2]  (then [w, q, theta] / [0.3, 0.2, 0.3] with "paper+state")
    xi_rest = [u_m, 0, u_m] / [2, 0.5, 2] (then [0, 0, 0]) with centre = "rest", 0 with "origin"
    dw/dt = -Gamma h y_e / (1 + normalise |h|^2),  y_e = B^T P (x - x_m)  (eq. 26, Euler over a sample;
    the output bias's entry 0 with adapt_bias = false)
    |w - w(0)| <= projection (radially), no adaptation while the fin saturates (saturation = "freeze")
    x_m+ = e^(A_m T) x_m + g_m u_m [+ g_B (u_sat - u)] [+ g_lag (delta - u_sat)],
    delta+ = u_sat + (delta - u_sat) e^(-T/tau)

The reference takes only the design from the controller (P, K(0), A_m, B_m, the network's trained
or seeded layers, the fin limit); it samples the reference model and the hedge itself (scipy's expm)
and steps the law in floats and lists (math.tanh), never through controllers/nn_mrac.py's or
controllers/reference_loop.py's kernels. Both see the same measured states (those of the plant the
controller under test drives), so a difference is the law's, not the plant's.
Checked by hand when this test was written: with the online law's sign flipped in the reference
(dw/dt = +Gamma h y_e) every case with the online law fails, alone, by 0.96 to 8e5 (the offline
case and the reference-loop tests still pass); with the saturation hedge's sign flipped, the two
cases whose fin saturates under that hedge and the two reference-loop tests with it fail; with the
lag hedge's sign flipped, every case with the lag hedge (by 1.3 to 21) and the two reference-loop
tests with it fail. The paper variant's trained weights hold an output weight of -2464 against a hidden unit that
is nearly constant, so where the vehicle pitches far (trained weights, freeze at 4 deg: 54 deg)
u_nn is a difference of large terms and the absolute 1e-12 no longer holds (1.5e-9 measured, 1e-15
of those terms); that case runs at 6 deg, and freeze at 4 deg runs with the online mode's weights."""

import math

import numpy as np
import pytest

from auv_sim.controllers import make_controller
from auv_sim.controllers.base import Many, One
from auv_sim.controllers.reference_loop import ReferenceLoopBatch, advance, output_error
from auv_sim.vehicle import linear
from auv_sim.vehicle.linear_plant import LinearPlant
from lawcheck import ReferenceModel, clip, design_terms, mv, outputs

PLANT = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": 1.3})
TOL = 1e-12
SCALES = [2.0, 0.5, 2.0, 0.3, 0.2, 0.3]  # z, z_m - z, u_m, w, q, theta (nn_mrac.FEATURE_SCALES)

P = {"variant": "paper"}  # the paper variant: its trained weights, Gamma = 1, projection 0.5
CASES = {
    "robust (default)": {},
    "robust, hedge (shipped)": {"saturation": "hedge"},
    "robust 0.6.0 law, hedge at 5 deg": {"saturation": "hedge", "fin_limit_deg": 5.0, "gamma": 0.02, "projection": 0.05,
                                         "centre": "origin", "adapt_bias": True},  # (the new law does not saturate it)
    "robust, 0.6.0 law": {"gamma": 0.02, "projection": 0.05, "centre": "origin", "adapt_bias": True},
    "robust, origin centring, bias adapted": {"centre": "origin", "adapt_bias": True},
    "both, paper": {**P},
    "both, hedge": {**P, "saturation": "hedge"},
    "both, hedge at 5 deg": {**P, "saturation": "hedge", "fin_limit_deg": 5.0},
    "both, freeze at 6 deg": {**P, "saturation": "freeze", "fin_limit_deg": 6.0},
    "online, freeze at 4 deg": {"mode": "online", "gamma": 5.0, "saturation": "freeze", "fin_limit_deg": 4.0,
                                "projection": 0.05, "centre": "origin", "adapt_bias": True},  # 0.6.0's robust law's
    "online, freeze at 3 deg": {"mode": "online", "gamma": 5.0, "saturation": "freeze", "fin_limit_deg": 3.0},
    "online": {"mode": "online", "gamma": 5.0},
    "online, paper+state, projection 0.05": {"mode": "online", "inputs": "paper+state", "gamma": 5.0,
                                             "projection": 0.05, "hidden": 6, "seed": 3},
    "eq. 26 as printed": {"mode": "online", "normalise": 0.0, "projection": None, "gamma": 0.5},
    "offline": {**P, "mode": "offline"},
    "offline, robust weights": {"mode": "offline"},
    "no lag hedge, hedge at 5 deg": {**P, "actuator_hedge": False, "saturation": "hedge", "fin_limit_deg": 5.0},
}


class Reference:
    """NN-MRAC as published, one controller, in floats."""

    def __init__(self, c):
        st = c.settings
        self.st, self.T, self.lim = st, c.period_s, c.fin_limit_rad
        self.bp, self.kx0, self.ku0 = design_terms(c)  # y_e = B^T P e
        self.W1, self.b1 = c.W1.tolist(), [float(v) for v in c.b1]
        self.w0 = [float(v) for v in c.w0]
        self.w = list(self.w0)
        self.n_in = {"paper": 3, "paper+state": 6}[st.inputs]
        self.model = ReferenceModel(c.ref.Am, c.ref.Bm[:, 0], c.model.B[:, 0], self.T, st.actuator_tau_s)
        self.saturated = False

    def step(self, x, um):
        st, T, lim = self.st, self.T, self.lim
        w_, q, z, th = [float(v) for v in x]
        xm = self.model.xm
        y = sum(self.bp[i] * (float(x[i]) - xm[i]) for i in range(4))
        xi = [z, xm[2] - z, um, w_, q, th][:self.n_in]
        xi = [xi[i] / SCALES[i] for i in range(self.n_in)]
        a = mv(self.W1, xi)
        rest = [um, 0.0, um, 0.0, 0.0, 0.0][:self.n_in] if st.centre == "rest" else [0.0] * self.n_in
        a0 = mv(self.W1, [rest[i] / SCALES[i] for i in range(self.n_in)])
        h = [math.tanh(a[i] + self.b1[i]) - math.tanh(a0[i] + self.b1[i]) for i in range(len(a))] + [1.0]
        online = st.mode in ("online", "both")
        if online and not (st.saturation == "freeze" and self.saturated):
            n = 1.0 + st.normalise * sum(v * v for v in h)            # 1 without normalisation
            adapted = [1.0] * (len(h) - 1) + [1.0 if st.adapt_bias else 0.0]
            w = [self.w[i] - T * st.gamma * adapted[i] * h[i] * y / n for i in range(len(h))]   # eq. (26)
            if st.projection is not None:
                dw = [w[i] - self.w0[i] for i in range(len(w))]
                norm = math.sqrt(sum(v * v for v in dw))
                if norm > st.projection:                             # back onto the ball's surface
                    w = [self.w0[i] + dw[i] * st.projection / norm for i in range(len(w))]
            self.w = w
        u_nn = sum(self.w[i] * h[i] for i in range(len(h)))
        u = sum(self.kx0[i] * float(x[i]) for i in range(4)) + self.ku0 * um + u_nn
        u_sat = clip(u, -lim, lim)
        self.saturated = u_sat != u
        z_m = xm[2]
        self.model.step(um, u, u_sat, st.saturation == "hedge", st.actuator_hedge)
        dw = [self.w[i] - self.w0[i] for i in range(len(self.w))]
        return u_sat, [y, u_nn, math.sqrt(sum(v * v for v in self.w)), math.sqrt(sum(v * v for v in dw)), z_m]


def command(t):
    return 2.0 if t < 10.0 else 4.0


NAMES = ("y_e", "u_nn_rad", "weight_norm", "weight_change_norm")


def designs(settings, batched):
    """One controller on the design model; a batch: three (other designs where the network is not
    trained, else the same design three times, each on its own plant)."""
    if not batched:
        return [linear.from_coefficients("prestero-table-9.3")]
    if settings.get("mode") == "online":
        return [linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": s}) for s in (0.8, 1.0, 1.2)]
    return [linear.from_coefficients("prestero-table-9.3")] * 3


def worst_difference(settings, batched, duration_s=20.0):
    """Largest difference over the run between NN-MRAC (alone, or as one NNMRACBatch) and its
    reference: the fin command, y_e, u_nn, the weight norms and the reference depth. Also returns
    how far the weights moved from w(0) and how many samples saturated the fin."""
    ctrls = [make_controller("nn-mrac", d, settings) for d in designs(settings, batched)]
    batch = type(ctrls[0]).batch(ctrls) if batched else None
    if batch is not None:
        batch.reset()
    refs = [Reference(c) for c in ctrls]
    plants = [LinearPlant(linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": s}))
              for s in (1.3, 1.15, 1.0)[:len(ctrls)]] if batched and settings.get("mode") != "online" else \
        [LinearPlant(PLANT) for _ in ctrls]
    n_sub = round(ctrls[0].period_s / plants[0].timestep_s)
    worst = moved = 0.0
    saturated = 0
    for k in range(int(round(duration_s / ctrls[0].period_s))):
        t, um = k * ctrls[0].period_s, command(k * ctrls[0].period_s)
        xs = np.array([p.x for p in plants])
        got = outputs(ctrls, batch, t, xs, um, NAMES)
        for g, ref, plant in zip(got, refs, plants):
            u_r, signals = ref.step(plant.x, um)
            want = [u_r] + signals
            worst = max(worst, max(abs(a - b) for a, b in zip(g, want)))
            moved = max(moved, want[4])
            saturated += ref.saturated
            plant.step(g[0], n_sub)
    return worst, moved, saturated


@pytest.mark.parametrize("case", sorted(CASES))
def test_nn_mrac_follows_the_published_law(case):
    """Alone and as a batch of three: within 1e-12 of the reference over 20 s, with weights that
    really moved where the online law is on, and a fin that saturated where the case is about it."""
    settings = CASES[case]
    for batched in (False, True):
        worst, moved, saturated = worst_difference(settings, batched)
        print(f"{case}, {'batch' if batched else 'alone'}: worst difference {worst:.1e}, "
              f"weights moved {moved:.3f}, saturated samples {saturated}")
        assert worst <= TOL, (case, batched, worst)
        if settings.get("mode") != "offline":
            assert moved > 1e-3, (case, batched, moved)  # the online law was exercised
        else:
            assert moved == 0.0
        if "fin_limit_deg" in settings:
            assert saturated > 10, (case, batched, saturated)


@pytest.mark.parametrize("hedge_saturation, hedge_lag", [(False, True), (True, True), (True, False)])
def test_the_reference_loop_follows_its_published_update(hedge_saturation, hedge_lag):
    """The reference loop alone (as MRAC and NN-MRAC both call it), one loop and a batch of three
    designs, driven by random commands and fin commands that saturate about a third of the time:
    x_m, z_m and y_e within 1e-12 of the plain recursion over 1,000 samples (20 s)."""
    scales = (0.8, 1.0, 1.2)
    ctrls = [make_controller("mrac", linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": s}))
             for s in scales]
    loops = [c.loop for c in ctrls]
    batch = ReferenceLoopBatch(loops)
    for lp in loops:
        lp.reset()
    refs = [ReferenceModel(c.ref.Am, c.ref.Bm[:, 0], c.model.B[:, 0], c.period_s, c.settings.actuator_tau_s)
            for c in ctrls]
    bps = [(c.model.B[:, 0] @ c.P).tolist() for c in ctrls]
    lim = ctrls[0].fin_limit_rad
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(1000):
        um = rng.uniform(-4.0, 4.0, 3)
        x = rng.normal(0.0, [0.2, 0.1, 2.0, 0.2], (3, 4))
        u = rng.normal(0.0, 0.8 * lim, 3)
        u_sat = np.clip(u, -lim, lim)
        ye_batch = output_error(batch, Many, x)
        z_before = [r.xm[2] for r in refs]
        for i, (lp, r) in enumerate(zip(loops, refs)):
            ye = output_error(lp, One, x[i])
            ye_ref = sum(bps[i][j] * (x[i, j] - r.xm[j]) for j in range(4))
            worst = max(worst, abs(ye - ye_ref), abs(ye_batch[i] - ye_ref))
            advance(lp, One, float(um[i]), float(u[i]), float(u_sat[i]),
                    hedge_saturation=hedge_saturation, hedge_lag=hedge_lag)
            r.step(float(um[i]), float(u[i]), float(u_sat[i]), hedge_saturation, hedge_lag)
        advance(batch, Many, um, u, u_sat, hedge_saturation=hedge_saturation, hedge_lag=hedge_lag)
        for i, (lp, r) in enumerate(zip(loops, refs)):
            worst = max(worst, abs(lp.z_m - z_before[i]), abs(batch.z_m[i] - z_before[i]),
                        max(abs(a - b) for a, b in zip(lp.x_m, r.xm)),
                        max(abs(a - b) for a, b in zip(batch.x_m[i], r.xm)))
    print(f"reference loop (saturation hedge {hedge_saturation}, lag hedge {hedge_lag}): worst {worst:.1e}")
    assert worst <= TOL
