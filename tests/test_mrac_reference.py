"""MRAC against an independent reference: a plain Python loop over the published law
(docs/controllers.md, "Hyperstability MRAC" and "Drift"; the module docstring of controllers/mrac.py),
on the linear plant at +30 % hydrodynamics, 20 s, one settings case at a time.

The reference takes only the design from the controller (P, K(0), A_m, B_m, the gain box, the fin
limit); it samples the reference model and the hedge itself (scipy's expm) and steps the law in
floats and lists, never through controllers/mrac.py's kernel. Both see the same measured states
(those of the plant the controller under test drives), so a difference is the law's, not the plant's.
Checked by hand when this test was written: with the integral law's sign flipped in the reference
(dK_x/dt = +y_e alpha phi) every case with an integral law fails (by 0.02 to 1.8); with the
proportional terms' sign flipped, the three cases that have them (law = "paper" twice, alpha_p)
fail (by 0.7 to 2.3). The scalar MRAC from before the law was merged fails "bounded, paper law"
by 0.19: its deviation form skipped the paper term unless alpha_p was nonzero. With the
Gamma-projection's correction added instead of subtracted in the reference, the four "projected"
cases fail (by 7e-4 to 0.10; the default case in its batch, whose x0.8 and x1.2 designs reach the
ellipsoid's boundary layer)."""

import numpy as np
import pytest

from auv_sim.controllers import make_controller
from auv_sim.vehicle import linear
from auv_sim.vehicle.linear_plant import LinearPlant
from lawcheck import ReferenceModel, clip, design_terms, mv, outputs

DESIGN = linear.from_coefficients("prestero-table-9.3")
PLANT = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": 1.3})
TOL = 1e-12

B = {"variant": "bounded"}
CASES = {
    "projected (default)": {},
    "projected, bias, hedge": {"bias_gain": 0.5, "saturation": "hedge", "bias_limit_deg": 2.0},
    "projected, epsilon 0.5, slow": {"projection_epsilon": 0.5, "alpha": 0.5, "bias_gain": 0.1},
    "bounded": B,
    "bounded, bias, hedge": {**B, "bias_gain": 0.5, "saturation": "hedge"},
    "bounded, projection, e-mod": {**B, "projection": 0.3, "e_mod": 0.5},
    "bounded, paper law": {**B, "law": "paper", "alpha": 0.5, "beta": 0.5},
    "bounded, freeze at 3 deg": {**B, "saturation": "freeze", "fin_limit_deg": 3.0},
    "paper": {"variant": "paper", "alpha": 0.5, "beta": 0.5, "actuator_hedge": False},
    "landau": {"variant": "landau", "bias_gain": 0.2, "saturation": "hedge"},
    # The proportional terms (law = "paper" is proportional only) with the lag hedge amplify rounding:
    # u moves x_m through the hedge within the sample, and a 1e-15 change of one measurement grows
    # to 7e-11 in 3 s in the reference itself. Those cases run without the lag hedge.
    "landau, paper law": {"variant": "landau", "law": "paper", "alpha": 0.5, "beta": 0.5, "actuator_hedge": False},
    "landau, proportional, projection": {"variant": "landau", "alpha_p": 1.0, "beta_p": 0.5, "projection": 0.5,
                                         "actuator_hedge": False},
    "landau, normalised, box, dead zone": {"variant": "landau", "normalise": 1.0, "bounds": "design",
                                           "sigma": 0.2, "dead_zone": 0.002},
    "no lag hedge": {**B, "actuator_hedge": False, "bias_gain": 0.2},
    "projected, no lag hedge": {"actuator_hedge": False, "bias_gain": 0.2, "alpha": 0.5},
}


class Reference:
    """The law as published, one controller, in floats."""

    def __init__(self, c):
        st = c.settings
        self.st, self.T, self.lim = st, c.period_s, c.fin_limit_rad
        self.bp, self.kx0, self.ku0 = design_terms(c)  # y_e = B^T P e
        self.alpha, self.alpha_p = c.alpha.tolist(), c.alpha_p.tolist()
        self.box = None if c.gain_box is None else [float(v) for v in c.gain_box]
        self.model = ReferenceModel(c.ref.Am, c.ref.Bm[:, 0], c.model.B[:, 0], self.T, st.actuator_tau_s)
        self.blim = self.lim if st.bias_limit_deg is None else st.bias_limit_deg * np.pi / 180.0
        self.saturated = False
        self.kxi, self.kui, self.kb = [0.0] * 4, 0.0, 0.0

    def project(self, theta, rate, w, gamma):
        """Proj(theta, rate) for f = ((1 + eps) sum w theta^2 - 1) / eps: rate - Gamma g g^T rate f /
        (g^T Gamma g), g = grad f, where f > 0 and g^T rate > 0; else rate."""
        eps = self.st.projection_epsilon
        f = ((1.0 + eps) * sum(w[i] * theta[i] ** 2 for i in range(len(theta))) - 1.0) / eps
        g = [2.0 * (1.0 + eps) / eps * w[i] * theta[i] for i in range(len(theta))]
        g_rate = sum(g[i] * rate[i] for i in range(len(g)))
        if not (f > 0.0 and g_rate > 0.0):
            return rate
        gg = mv(gamma, g)
        den = sum(g[i] * gg[i] for i in range(len(g)))
        return [rate[i] - gg[i] * g_rate * f / den for i in range(len(rate))]

    def step(self, x, um):
        st, T, lim = self.st, self.T, self.lim
        x = [float(v) for v in x]
        y = sum(self.bp[i] * (x[i] - self.model.xm[i]) for i in range(4))
        adapt = abs(y) > st.dead_zone and not (st.saturation == "freeze" and self.saturated)
        deviation = st.regressor == "deviation"
        ff = st.feedforward if deviation else 0.0
        # regressor: x, or the deviation from the commanded equilibrium [0, 0, u_m, 0]; K_u's: u_m
        # (in the deviation form only with a feed-forward)
        phi = [x[0], x[1], x[2] - um, x[3]] if deviation else x
        r = (um if ff else 0.0) if deviation else um
        if st.law == "integral" and adapt:
            a_phi = mv(self.alpha, phi)
            dkx = [-y * a_phi[i] for i in range(4)]   # dK_x/dt = -y_e phi^T alpha
            dku = -st.beta * y * r                    # dK_u/dt = -beta y_e u_m
            dkb = -st.bias_gain * y                   # dk_b/dt = -gamma_b y_e
            if st.normalise:                          # / (1 + normalise |(phi, r)|^2)
                n = 1.0 + st.normalise * (sum(p * p for p in phi) + r * r)
                dkx, dku, dkb = [d / n for d in dkx], dku / n, dkb / n
            leak = st.sigma + st.e_mod * abs(y)       # sigma- and e-modification towards K(0)
            dkx = [dkx[i] - leak * self.kxi[i] for i in range(4)]
            dku -= leak * self.kui
            if not deviation:                         # the bounded law keeps its bias
                dkb -= leak * self.kb
            if st.bounds == "gamma-projection":       # Lavretsky & Wise's operator, per block
                dkx = self.project(self.kxi, dkx, [1.0 / (h * h) for h in self.box], self.alpha)
                dkb = self.project([self.kb], [dkb], [1.0 / self.blim ** 2], [[st.bias_gain]])[0]
            self.kxi = [self.kxi[i] + T * dkx[i] for i in range(4)]
            self.kui += T * dku
            self.kb += T * dkb
            if ff:                                    # |K_u,i| <= feedforward |K_u(0)|
                self.kui = clip(self.kui, -ff * abs(self.ku0), ff * abs(self.ku0))
            if st.projection is not None:             # |K - K(0)| <= projection max(|K(0)|, 0.01)
                bx = [st.projection * max(abs(k), 0.01) for k in self.kx0]
                self.kxi = [clip(self.kxi[i], -bx[i], bx[i]) for i in range(4)]
                if not deviation:
                    bu = st.projection * max(abs(self.ku0), 0.01)
                    self.kui = clip(self.kui, -bu, bu)
                self.kb = clip(self.kb, -lim, lim)
            if st.bounds == "gamma-projection":       # an Euler step past the ellipsoid: back onto it
                r2 = sum(self.kxi[i] ** 2 / self.box[i] ** 2 for i in range(4))
                if r2 > 1.0:
                    self.kxi = [v / r2 ** 0.5 for v in self.kxi]
                self.kb = clip(self.kb, -self.blim, self.blim)
            elif self.box is not None:                # the design's box; K_u gets K_x[z]'s width
                self.kxi = [clip(self.kxi[i], -self.box[i], self.box[i]) for i in range(4)]
                if not deviation:
                    self.kui = clip(self.kui, -self.box[2], self.box[2])
                self.kb = clip(self.kb, -lim, lim)
        kx = [self.kx0[i] + self.kxi[i] for i in range(4)]
        ku = self.kui if deviation else self.ku0 + self.kui
        if adapt:                                     # proportional terms; "paper": alpha, beta are those
            for gain in [self.alpha_p] + ([self.alpha] if st.law == "paper" else []):
                g_phi = mv(gain, phi)
                kx = [kx[i] - y * g_phi[i] for i in range(4)]
            if not deviation:
                ku -= st.beta_p * y * um
                if st.law == "paper":
                    ku -= st.beta * y * um
        u = sum(kx[i] * phi[i] for i in range(4)) + ku * um + self.kb
        u_sat = clip(u, -lim, lim)
        self.saturated = u_sat != u
        z_m = self.model.xm[2]
        self.model.step(um, u, u_sat, st.saturation == "hedge", st.actuator_hedge)
        k_u = -kx[2] + self.kui if deviation else ku
        return u_sat, kx + [k_u, self.kb, z_m]


def command(t):
    return 2.0 if t < 10.0 else 4.0


NAMES = ("K_w", "K_q", "K_z", "K_theta", "K_u", "bias_rad")


def worst_difference(settings, batched, scales=(1.0,), duration_s=20.0):
    """Largest difference over the run between MRAC (each designed on the model at a hydrodynamic
    scale; one at a time, or as one MRACBatch) and its reference: the fin command, the gains K_x,
    K_u, the bias and the reference depth. Also returns how far the gains moved from K(0)."""
    designs = [linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": s}) for s in scales]
    ctrls = [make_controller("mrac", d, settings) for d in designs]
    batch = type(ctrls[0]).batch(ctrls) if batched else None
    if batch is not None:
        batch.reset()
    refs = [Reference(c) for c in ctrls]
    plants = [LinearPlant(PLANT) for _ in ctrls]
    n_sub = round(ctrls[0].period_s / plants[0].timestep_s)
    worst = moved = 0.0
    for k in range(int(round(duration_s / ctrls[0].period_s))):
        t, um = k * ctrls[0].period_s, command(k * ctrls[0].period_s)
        xs = np.array([p.x for p in plants])
        got = outputs(ctrls, batch, t, xs, um, NAMES)
        for g, ref, x, plant, c in zip(got, refs, xs, plants, ctrls):
            u_r, signals = ref.step(x, um)
            want = [u_r] + signals
            worst = max(worst, max(abs(a - b) for a, b in zip(g, want)))
            moved = max(moved, max(abs(a - b) for a, b in zip(want[1:5], c.Kx0)), abs(want[5] - c.Ku0))
            plant.step(g[0], n_sub)
    return worst, moved


@pytest.mark.parametrize("case", sorted(CASES))
def test_mrac_follows_the_published_law(case):
    """One at a time (the design model) and as a batch of three designs (hydrodynamics x0.8, x1, x1.2),
    each on the plant at x1.3: within 1e-12 of the reference over 20 s, with gains that really moved."""
    settings = CASES[case]
    for batched, scales in ((False, (1.0,)), (True, (0.8, 1.0, 1.2))):
        worst, moved = worst_difference(settings, batched, scales)
        print(f"{case}, {'batch' if batched else 'alone'}: worst difference {worst:.1e}, gains moved {moved:.3f}")
        assert worst <= TOL, (case, batched, worst)
        assert moved > 1e-3, (case, batched, moved)  # the law was exercised
