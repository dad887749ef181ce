"""Concurrent-learning MRAC (controllers/cl_mrac.py): the physical parameterisation, convergence
without persistent excitation and through a hold, the Lyapunov function on the design model, the
law against a plain-float implementation (Chowdhary & Johnson 2010, 2011, as in the module
docstring), alone and as a batch, and the estimates on the nonlinear plant.

Checked by hand when written: in the reference, the stack term's sign flipped gives differences of
3.8, and a stack that never replaces a point (no least-eigenvalue selection) 1.9 (the reference
test fails)."""

import numpy as np
import pytest
from scipy.linalg import expm

from auv_sim.controllers import make_controller
from auv_sim.experiments.closed_loop import run_closed_loop
from auv_sim.experiments.scenario import DepthCommand
from auv_sim.vehicle import linear
from auv_sim.vehicle.coefficients import resolve
from auv_sim.vehicle.linear_plant import LinearPlant

from lawcheck import against_reference

TABLE = "prestero-table-9.3"
DESIGN = linear.from_coefficients(TABLE)
TRUE = np.array([0.7, 1.3, 0.8])  # fin effectiveness, Z_w, M_w as factors on the design's


def plant(factors=TRUE, name=TABLE):
    cs = resolve(name)
    lam, zw, mw = factors
    if cs.kind == "linear":
        cs = cs.replaced(Z_ds=cs["Z_ds"] * lam, M_ds=cs["M_ds"] * lam, Z_w=cs["Z_w"] * zw, M_w=cs["M_w"] * mw)
    else:
        cs = cs.replaced(Z_uuds=cs["Z_uuds"] * lam, M_uuds=cs["M_uuds"] * lam, Z_uw=cs["Z_uw"] * zw, M_uw=cs["M_uw"] * mw)
    return linear.from_coefficients(cs)


@pytest.mark.parametrize("name", [TABLE, "prestero-appb"])
def test_the_parameterisation_reproduces_the_plant(name):
    """[w_dot, q_dot] of eq. 4 for a plant with the three coefficients scaled equals A0 x + Y(x, delta)
    p with p the scale factors (the linear parts: quadratic damping is zero at these small states'
    slope and is left out here by using the linearisation itself)."""
    design = linear.from_coefficients(name)
    c = make_controller("cl-mrac", design)
    truth = plant(TRUE, name)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x, delta = rng.normal(0, 0.2, 4), rng.normal(0, 0.1)
        want = (truth.A @ x + truth.B[:, 0] * delta)[:2]
        y = np.column_stack((c.y_fin * delta, c.y_z * x[0], c.y_m * x[0]))
        assert np.allclose(c.a0 @ x + y @ TRUE, want, rtol=1e-12, atol=1e-14)


def converge(settings, dt_s=0.01, duration_s=80.0):
    c = make_controller("cl-mrac", DESIGN, {"initial": [2.0, 0.5, 1.6], **settings})
    r = run_closed_loop(LinearPlant(plant(), timestep_s=dt_s), c, DepthCommand(), duration_s)
    t = r["t"]
    p = np.column_stack([r.telemetry[k] for k in ("fin_effectiveness", "heave_damping_factor", "munk_moment_factor")])
    return t, p, r, c


def test_estimates_converge_without_persistent_excitation_and_stay_through_the_hold():
    """One 2 m step on the linear plant (fin effectiveness x0.7, Z_w x1.3, M_w x0.8), the guess
    [2, 0.5, 1.6]: from 20 s the estimates are within 5 % of the truth (measured: 1.2, 1.3, 3.2 %;
    the rest is the plant's 10 ms fin staircase against the controller's continuous lag model: at a
    2 ms physics step, 0.3, 0.3, 0.7 %, asserted within 1 %) and move less than 1e-4 over the 60 s
    hold that follows (the step is over by 20 s: nothing excites the plant). Without the stack
    (gamma_cl = 0) the predictor's gradient alone leaves an estimate more than 10 % off."""
    t, p, r, c = converge({})
    late = t >= 20.0
    err = np.abs(p[late] / TRUE - 1).max(axis=0)
    print(f"relative errors after 20 s: {err}; hold drift {np.ptp(p[late], axis=0)}; "
          f"stack {c.count} points, least eigenvalue {c.stack_min_eigenvalue():.3g}")
    assert (err < 0.05).all() and (np.ptp(p[late], axis=0) < 1e-4).all()
    assert np.abs(r["z"][late] - 2.0).max() < 0.02
    assert c.stack_min_eigenvalue() > 0
    _, fine, _, _ = converge({}, dt_s=0.002, duration_s=20.0)
    assert (np.abs(fine[-1] / TRUE - 1) < 0.01).all()
    _, plain, _, _ = converge({"gamma_cl": 0.0}, duration_s=20.0)
    assert np.abs(plain[-1] / TRUE - 1).max() > 0.1


def sampled_lyapunov(sign, steps=1500):
    """V = x~' P x~ + |p^ - p|^2 / Gamma at each sample on the design model with the true factors,
    no fin lag (the controller's fin model exact), the plant stepped exactly over each held period;
    both adaptation gains' signs times ``sign``."""
    c = make_controller("cl-mrac", DESIGN, {"actuator_tau_s": 0.0})
    truth = plant()
    gamma, T = c.gamma, c.period_s
    big = np.zeros((5, 5))
    big[:4, :4], big[:4, 4] = truth.A, truth.B[:, 0]
    e = expm(big * T)
    c.gamma, c.gamma_cl = sign * c.gamma, sign * c.gamma_cl
    x, v = np.zeros(4), []
    for i in range(steps):
        if c.history:
            xt = c.xh - x[:2]
            v.append(c.p_scale * xt @ xt + np.sum((c.p - TRUE) ** 2) / gamma)
        u = c.control(i * T, x, 1.0 if i * T >= 1.0 else 0.0)
        x = e[:4, :4] @ x + e[:4, 4] * u
    return np.array(v), c


def test_lyapunov_function_does_not_increase_on_the_design_model():
    """Sampled at the control rate V may rise by the Euler step of the predictor's term and the
    predictor's held x: measured at most 3.4e-4 V(0) in one step. Tolerance 1e-3 V(0) per step; V at 30 s below
    1e-4 V(0) (the estimates reach the truth to 1e-3). Flipped signs: V grows past 10 V(0)."""
    v, c = sampled_lyapunov(1.0)
    print(f"V(0) {v[0]:.3e}, V(end) {v[-1]:.3e}, largest rise {np.diff(v).max() / v[0]:.2e} V(0), p {c.p}")
    assert np.diff(v).max() <= 1e-3 * v[0] and v[-1] < 1e-4 * v[0]
    assert np.allclose(c.p, TRUE, rtol=1e-3)
    assert sampled_lyapunov(-1.0)[0].max() > 10 * v[0]


class ReferenceCL:
    """The law of the module docstring in floats (lists), from the controller's design constants."""

    def __init__(self, c):
        self.c = c
        self.a0 = c.a0.tolist()
        self.T, self.lim = c.period_s, c.fin_limit_rad
        self.p = list(c.p0)
        self.xh, self.fin, self.fm = None, 0.0, [0.0, 0.0]
        self.xs = []          # the last two samples, oldest first
        self.stack, self.y_last = [], [[0.0] * 3, [0.0] * 3]

    def known(self, x):
        c = self.c
        return [sum(self.a0[i][j] * x[j] for j in range(4)) + c.quad_w[i] * x[0] * abs(x[0])
                + c.quad_q[i] * x[1] * abs(x[1]) for i in range(2)]

    def regressor(self, w, delta):
        c = self.c
        return [[c.y_fin[i] * delta, c.y_z[i] * w, c.y_m[i] * w] for i in range(2)]

    def record(self, y, d):
        c = self.c
        norm = sum(v * v for row in y for v in row) ** 0.5
        new = sum((y[i][j] - self.y_last[i][j]) ** 2 for i in range(2) for j in range(3)) / max(norm, 1e-300)
        if norm < c.min_regressor or new < c.novelty:
            return
        if len(self.stack) < c.settings.stack_size:
            self.stack.append((y, d))
        else:
            def gram(m):
                return np.array(m).T @ np.array(m)
            omega = sum(gram(s[0]) for s in self.stack)
            trials = [np.linalg.eigvalsh(omega - gram(s[0]) + gram(y))[0] for s in self.stack]
            best = int(np.argmax(trials))
            if trials[best] <= np.linalg.eigvalsh(omega)[0]:
                return
            self.stack[best] = (y, d)
        self.y_last = y

    def step(self, x, r):
        c, T = self.c, self.T
        x = [float(v) for v in x]
        w = x[0]
        if self.xh is None:
            self.xh = x[:2]
        if len(self.xs) == 2:
            x2, x1 = self.xs
            kn = [(a + 4 * b + e) / 6 for a, b, e in zip(self.known(x2), self.known(x1), self.known(x))]
            y = self.regressor((x2[0] + 4 * x1[0] + w) / 6, (self.fm[0] + self.fm[1]) / 2)
            self.record(y, [(x[i] - x2[i]) / (2 * T) - kn[i] for i in range(2)])
        y = self.regressor(w, self.fin)
        err = [(self.xh[i] - x[i]) / (2 * c.settings.predictor_pole_rad_s) for i in range(2)]
        grad = [c.gamma * sum(y[i][j] * err[i] for i in range(2)) for j in range(3)]
        # the stack's term by backward Euler: (I + T Gamma_c Omega) p+ = p - T grad + T Gamma_c sum Y_j^T d_j
        m = [[float(i == j) for j in range(3)] for i in range(3)]
        rhs = [self.p[j] - T * grad[j] for j in range(3)]
        for ys, ds in self.stack:
            for j in range(3):
                rhs[j] += T * c.gamma_cl * sum(ys[i][j] * ds[i] for i in range(2))
                for m_ in range(3):
                    m[j][m_] += T * c.gamma_cl * sum(ys[i][j] * ys[i][m_] for i in range(2))
        p_new = np.linalg.solve(np.array(m), np.array(rhs)).tolist()
        self.p = [min(max(p_new[j], c.p_lo), c.p_hi) for j in range(3)]
        lam, zw, mw = self.p
        phi = [x[0], x[1], x[2] - r, x[3]]
        u = (-sum(k * v for k, v in zip(c.k, phi)) - ((zw - 1) * c.g_z + (mw - 1) * c.g_m) * w) / lam
        v = min(max(u, -self.lim), self.lim)
        tau = c.settings.actuator_tau_s
        fm = v + (self.fin - v) * tau / T * (1 - np.exp(-T / tau))
        yf = self.regressor(w, fm)
        kn = self.known(x)
        f = [kn[i] + sum(yf[i][j] * self.p[j] for j in range(3)) for i in range(2)]
        ae = c.settings.predictor_pole_rad_s
        dec = np.exp(-ae * T)
        self.xh = [x[i] + dec * (self.xh[i] - x[i]) + (1 - dec) / ae * f[i] for i in range(2)]
        self.xs = (self.xs + [x])[-2:]
        self.fm = [self.fm[1], fm]
        self.fin = v + (self.fin - v) * np.exp(-T / tau)
        return v, list(self.p)


@pytest.mark.parametrize("settings", [{}, {"fin_limit_deg": 5.0, "stack_size": 4, "initial": [1.5, 0.8, 1.2]}])
def test_the_law_is_the_published_one(settings):
    """On the linear plant with the true factors, 15 s of steps (2 m, then 4 m at 5 s, 1 m at 10
    s), designs at x0.8, x1, x1.2 hydrodynamics: alone and as one batch, within 1e-9 of the reference
    (fin command and the three estimates: the stack's Gram sums are taken in another order); the fin
    saturates and a full stack replaces points."""
    names = ("fin_effectiveness", "heave_damping_factor", "munk_moment_factor")
    for batched, scales in ((False, (1.0,)), (True, (0.8, 1.0, 1.2))):
        designs = [linear.from_coefficients(TABLE, scale={"hydrodynamic": s}) for s in scales]
        ctrls = [make_controller("cl-mrac", d, settings) for d in designs]
        batch = type(ctrls[0]).batch(ctrls) if batched else None
        refs = [ReferenceCL(c) for c in ctrls]
        plants = [LinearPlant(plant()) for _ in ctrls]
        worst, at_limit = against_reference(ctrls, batch, refs, plants,
                                            lambda t: 2.0 if t < 5 else (4.0 if t < 10 else 1.0), 750, names)
        full = all(len(r.stack) == r.c.settings.stack_size for r in refs)
        print(f"{settings}, {'batch' if batched else 'alone'}: worst {worst:.1e}, at the limit {at_limit}, full {full}")
        assert worst <= 1e-9 and at_limit > 0 and full


def test_estimates_on_the_nonlinear_plant_stay_near_its_linearisation():
    """cl-mrac-step (nonlinear REMUS, designed on its own linearisation, so the truth is about 1):
    after the step the estimates are within 3 % of 1 (measured 1.3, 0.2, 0.01 %) and the stack has rank 3.
    (Measured when written: without the design set's quadratic damping in the known model, fin
    effectiveness and M_w were driven to their 0.25 bound.)"""
    from auv_sim.experiments.experiment import _prepare
    from auv_sim.experiments.scenario import load

    sc = load("cl-mrac-step")
    p = _prepare(sc)
    try:  # the closed loop alone (run_scenario would add the margin telemetry: minutes here)
        r = run_closed_loop(p.plant, p.controller, sc.command, sc.duration_s, initial=p.initial,
                            envelope=p.envelope, start_depth_m=p.start_depth_m)
    finally:
        p.plant.close()
    tel = r.telemetry
    p = np.array([tel[k][-1] for k in ("fin_effectiveness", "heave_damping_factor", "munk_moment_factor")])
    print(f"estimates at 40 s: {p}")
    assert np.abs(p - 1).max() < 0.03


def test_one_stack_step_is_backward_euler_and_contracts_however_stiff():
    """With the predictor's term off (Gamma = 0 in the step: x~ = 0) and a stack of exact data for p*,
    one period moves p^ to p* + (I + T Gamma_c Omega)^-1 (p^ - p*) (backward Euler on p^_dot =
    -Gamma_c (Omega p^ - sum Y_j^T d_j)): the error contracts for any T Gamma_c Omega. At T Gamma_c
    lambda_max(Omega) = 50, forward Euler would multiply the error along the stiff direction by -49."""
    c = make_controller("cl-mrac", DESIGN, {"bounds": [0.01, 100.0], "stack_size": 4})
    p_star = np.array([0.9, 1.1, 1.05])
    rng = np.random.default_rng(3)
    c.ys = rng.normal(0.0, 1.0, (4, 2, 3))
    c.ds = np.einsum("pij,j->pi", c.ys, p_star)
    c.count = 4
    omega = np.einsum("pij,pik->jk", c.ys, c.ys)
    c.gamma_cl = 50.0 / (c.period_s * np.linalg.eigvalsh(omega)[-1])
    x = np.zeros(4)
    c.xh, c.history = x[:2].copy(), 1  # x~ = 0; one sample seen, so no point is recorded this period
    p0 = c.p.copy()
    c.control(0.0, x, 0.0)
    want = p_star + np.linalg.solve(np.eye(3) + c.period_s * c.gamma_cl * omega, p0 - p_star)
    assert np.allclose(c.p, want, rtol=0, atol=1e-12)
    assert np.linalg.norm(c.p - p_star) < np.linalg.norm(p0 - p_star)


def test_no_chatter_and_true_estimates_where_the_stack_is_stiff():
    """The shipped default on the linear Table 9.3 plant it is designed on (the truth is p = 1), a
    300 s step sequence (0 -> 2 -> 0 -> 2 -> 4 -> 2 m, as scripts/long_missions.py). Its stack reaches
    T Gamma_c lambda_max(Omega) > 2, where 0.6.0's forward-Euler step diverged: the estimates then
    flipped between their bounds every period and the fin chattered (measured on 0.6.0: 9.1 reversals/s,
    lambda^ 1.92, M_w's factor at its 0.25 bound). Now: at most 0.5 reversals/s (measured 0.05), the
    estimates within 5 % of 1 (measured 1.0, 2.5, 3.7 %), every hold within 1 cm."""
    import auv_sim.controllers.cl_mrac as cl

    seen = []
    law = cl._law_step

    def watched(k, ops, x, depth_cmd_m):
        u = law(k, ops, x, depth_cmd_m)
        seen.append(k.period_s * k.gamma_cl * np.linalg.eigvalsh(np.einsum("pij,pik->jk", k.ys, k.ys))[-1])
        return u

    steps = [[10.0, 2.0], [70.0, 0.0], [130.0, 2.0], [190.0, 4.0], [250.0, 2.0]]
    c = make_controller("cl-mrac", DESIGN)
    cl._law_step = watched
    try:
        r = run_closed_loop(LinearPlant(DESIGN), c, DepthCommand(kind="sequence", steps=steps), 300.0)
    finally:
        cl._law_step = law
    from auv_sim.experiments.metrics import fin_chatter
    from auv_sim.experiments.missions import hold_error

    reversals, _ = fin_chatter(r["t"], r["controller_cmd"])
    hold = hold_error(r["t"], r["z"], r["depth_cmd"], window_s=5.0)
    err = np.abs(c.p - 1.0)
    print(f"largest T Gamma_c lambda_max {max(seen):.2f}; reversals {reversals:.3f}/s; estimates {c.p}; hold {hold:.4f} m")
    assert max(seen) > 2.0
    assert reversals <= 0.5 and (err < 0.05).all() and hold < 0.01
