"""L1 adaptive control (controllers/l1.py): the filter's design for its stated delay margin, that
prediction against the real sampled loop, the Lyapunov function on the design model, and the law
against a plain-float implementation of the published equations (Hovakimyan & Cao 2010, Sec. 2.2,
2.4, in the module docstring's deviation form), alone and as a batch.

Checked by hand when written: with the adaptation's sign flipped the Lyapunov test's V grows by
1e17 (asserted); in the reference, the filter's sign flipped gives differences of 0.16-0.24 and the
adaptation's sign flipped 3.4-7.8 (the reference test fails)."""

import math

import numpy as np
import pytest
from scipy.linalg import expm, solve_continuous_are

from auv_sim.controllers import make_controller
from auv_sim.controllers.l1 import delay_margin
from auv_sim.controllers.sampled_loop import hold_margins
from auv_sim.vehicle import linear
from auv_sim.vehicle.linear_plant import LinearPlant

from lawcheck import against_reference

DESIGN = linear.from_coefficients("prestero-appb")
TABLE = "prestero-table-9.3"
PLANT = linear.from_coefficients(TABLE, scale={"hydrodynamic": 1.3})
TOL = 1e-12


def test_filter_bandwidth_gives_the_stated_delay_margin():
    """The designed k is where the fast-adaptation loop's predicted delay margin (half a period
    added) reaches the target: 0.1 s there, less 10 % above it; evaluated here on an independent
    grid (the loop L(s) of the module docstring, in plain complex arithmetic)."""
    c = make_controller("l1", DESIGN)
    a, b, km, tau, T = DESIGN.A, DESIGN.B[:, 0], c.k_m, 0.1, c.period_s

    def dm(k):
        w = np.logspace(-2, 2.5, 40001)
        lv = []
        for om in w:
            s = 1j * om
            kg = km @ np.linalg.solve(s * np.eye(4) - a, b)
            lv.append((kg / (tau * s + 1) + k / s / (tau * s + 1) * (1 + kg)) * np.exp(-s * T / 2))
        lv = np.array(lv)
        i = np.flatnonzero(np.diff(np.sign(np.abs(lv) - 1)))
        return min(((np.angle(lv[j]) + math.pi) % (2 * math.pi)) / w[j] for j in i)

    print(f"k = {c.bandwidth:.4f} rad/s, predicted DM {c.predicted_delay_margin_s:.4f} s")
    assert c.predicted_delay_margin_s == pytest.approx(0.1, abs=1e-6)
    assert dm(c.bandwidth) == pytest.approx(0.1, abs=2e-3)
    assert dm(1.1 * c.bandwidth) < 0.098
    assert delay_margin(DESIGN, km, 3 * c.bandwidth, tau, T / 2) < 0.06


@pytest.mark.parametrize("hold_m", [0.0, 3.0])
def test_real_loop_delay_margin_matches_the_prediction(hold_m):
    """controllers/sampled_loop.py on the whole sampled loop (adaptation, predictor, filter at
    Gamma = 1000) at a hold: within 10 % of the fast-adaptation prediction and at least the stated
    0.1 s (measured 0.105 s at every hold); the same at any datum. With the filter three times
    faster the real loop keeps less than 0.06 s: the filter is what sets it."""
    c = make_controller("l1", DESIGN)
    m, hp = hold_margins(c, DESIGN, hold_m)
    print(f"hold {hold_m} m: {m}")
    assert hp.residual < 1e-9 and m.spectral_radius < 1
    assert m.delay_s >= 0.1 and abs(m.delay_s - c.predicted_delay_margin_s) < 0.1 * c.predicted_delay_margin_s
    fast, _ = hold_margins(make_controller("l1", DESIGN, {"bandwidth_rad_s": 3 * c.bandwidth}), DESIGN, hold_m)
    assert fast.delay_s < 0.06


def sampled_lyapunov(sign, steps=1500):
    """V = x~' P x~ + (|theta~|^2 + omega~^2 + sigma~^2) / Gamma at each sample of L1 on the design
    model with constant matched uncertainty (omega 0.8, theta [0.3, -0.2, 0.4], sigma 0.01 rad), no fin
    lag, the plant stepped exactly over each held period; the adaptation's sign times ``sign``."""
    c = make_controller("l1", DESIGN, {"actuator_tau_s": 0.0})
    gamma, T = c.gamma, c.period_s
    omega, theta, sigma = 0.8, np.array([0.3, -0.2, 0.4]), 0.01
    b = DESIGN.B[:, 0]
    sel = np.zeros((3, 4))
    sel[0, 0] = sel[1, 1] = sel[2, 3] = 1.0
    big = np.zeros((6, 6))
    big[:4, :4] = DESIGN.A + np.outer(b, theta @ sel)
    big[:4, 4], big[:4, 5] = omega * b, sigma * b
    e = expm(big * T)
    c.gamma = sign * gamma
    x, v = np.array([0.02, -0.01, 0.0, 0.01]), []
    for i in range(steps):
        if c.started:
            xt = c.xhat - x
            v.append(xt @ c.P @ xt + (np.sum((c.theta - theta) ** 2) + (c.omega - omega) ** 2
                                      + (c.sigma - sigma) ** 2) / gamma)
        u = c.control(i * T, x, 1.0 if i * T >= 1.0 else 0.0)
        x = e[:4, :4] @ x + e[:4, 4] * u + e[:4, 5]
    return np.array(v)


def test_lyapunov_function_does_not_increase_on_the_design_model():
    """Sampled at the control rate, V may rise by the predictor's discretisation (it holds x over a
    period while the plant moves): measured at most 0.4 % of V(0) in one step. Tolerance: 1 % of V(0)
    per step, and V at 30 s below V(0). With the adaptation's sign flipped V grows past 100 V(0)."""
    v = sampled_lyapunov(1.0)
    print(f"V(0) {v[0]:.3e}, V(end) {v[-1]:.3e}, largest rise {np.diff(v).max() / v[0]:.2e} V(0)")
    assert np.diff(v).max() <= 0.01 * v[0] and v[-1] < v[0]
    assert sampled_lyapunov(-1.0).max() > 100 * v[0]


class ReferenceL1:
    """The law of the module docstring in floats, from the controller's design constants (k_m from
    an LQR designed independently, Phi_m and gamma_m by expm here, P b from the controller)."""

    def __init__(self, c, model):
        lqr = make_controller("lqr", model, {"integral": False, "fin_limit_deg": c.settings.fin_limit_deg})
        self.km = [float(v) for v in lqr.K]
        a_m = model.A - model.B @ np.array([self.km])
        big = np.zeros((5, 5))
        big[:4, :4], big[:4, 4] = a_m, model.B[:, 0]
        e = expm(big * c.period_s)
        self.phi, self.gam = e[:4, :4].tolist(), e[:4, 4].tolist()
        self.pb, self.T, self.lim, self.G, self.k = list(c.pb), c.period_s, c.fin_limit_rad, c.gamma, c.bandwidth
        self.th_hi = list(c.theta_hi)
        self.om_lo, self.om_hi, self.sg = c.omega_lo, c.omega_hi, c.sigma_hi
        self.xhat, self.theta, self.omega, self.sigma, self.u_ad, self.v = None, [0.0] * 3, 1.0, 0.0, 0.0, 0.0

    def step(self, x, r):
        x = [float(v) for v in x]
        if self.xhat is None:
            self.xhat = list(x)
        phi = [x[0], x[1], x[2] - r, x[3]]
        phi3 = [x[0], x[1], x[3]]
        y = sum((self.xhat[i] - x[i]) * self.pb[i] for i in range(4))
        g = self.G * self.T * y
        self.theta = [min(max(self.theta[i] - g * phi3[i], -self.th_hi[i]), self.th_hi[i]) for i in range(3)]
        self.omega = min(max(self.omega - g * self.v, self.om_lo), self.om_hi)
        self.sigma = min(max(self.sigma - g, -self.sg), self.sg)
        u_base = -sum(k * p for k, p in zip(self.km, phi))
        u = u_base + self.u_ad
        self.v = min(max(u, -self.lim), self.lim)
        est = sum(t * p for t, p in zip(self.theta, phi3)) + self.sigma
        # u_ad_dot = -k (omega u + est - u_base), exactly over the period
        decay = math.exp(-self.k * self.omega * self.T)
        self.u_ad = decay * self.u_ad - (1 - decay) * ((self.omega - 1) * u_base + est) / self.omega
        s = -u_base + self.omega * self.v + est
        xi = [self.xhat[0], self.xhat[1], self.xhat[2] - r, self.xhat[3]]
        self.xhat = [sum(self.phi[i][j] * xi[j] for j in range(4)) + self.gam[i] * s for i in range(4)]
        self.xhat[2] += r
        return self.v, [self.omega, self.sigma, self.u_ad]


@pytest.mark.parametrize("settings", [{}, {"fin_limit_deg": 5.0, "gamma": 300.0}])
def test_the_law_is_the_published_one(settings):
    """On the linear plant at x1.3 hydrodynamics, 20 s of steps (2 m, then 4 m at 10 s), designs at
    x0.8, x1, x1.2: alone and as one batch, within 1e-12 of the reference (fin command, omega^,
    sigma^, u_ad); the fin reaches its limit."""
    names = ("omega_hat", "sigma_hat_rad", "u_ad_rad")
    for batched, scales in ((False, (1.0,)), (True, (0.8, 1.0, 1.2))):
        designs = [linear.from_coefficients(TABLE, scale={"hydrodynamic": s}) for s in scales]
        ctrls = [make_controller("l1", d, settings) for d in designs]
        batch = type(ctrls[0]).batch(ctrls) if batched else None
        refs = [ReferenceL1(c, d) for c, d in zip(ctrls, designs)]
        plants = [LinearPlant(PLANT) for _ in ctrls]
        worst, at_limit = against_reference(ctrls, batch, refs, plants, lambda t: 2.0 if t < 10 else 4.0, 1000, names)
        print(f"{settings}, {'batch' if batched else 'alone'}: worst {worst:.1e}, at the limit {at_limit} steps")
        assert worst <= TOL and at_limit > 0


def test_bad_settings_name_the_problem():
    from auv_sim.controllers import SettingsError

    with pytest.raises(SettingsError, match="omega_bounds"):
        make_controller("l1", DESIGN, {"omega_bounds": [1.5, 2.0]})
    with pytest.raises(SettingsError, match="no filter bandwidth gives a delay margin of 1 s"):
        make_controller("l1", DESIGN, {"delay_margin_s": 1.0})


def test_k_m_is_brysons_lqr():
    """k_m is the Riccati solution for Bryson's weights (0.6 m, 11 deg, the fin limit), no integral."""
    c = make_controller("l1", DESIGN)
    q = np.diag([0.0, 0.0, 1 / 0.6**2, 1 / math.radians(11) ** 2])
    r = 1 / DESIGN.fin_limit_rad**2
    p = solve_continuous_are(DESIGN.A, DESIGN.B, q, np.array([[r]]))
    assert np.allclose(c.k_m, (DESIGN.B.T @ p / r).ravel(), rtol=1e-12)
