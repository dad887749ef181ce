"""PID and LQR against independent references: the design equations and a plain Python loop over the
published laws (the module docstrings of controllers/pid.py and controllers/lqr.py; docs/controllers.md,
"Baselines"), on the linear plant at +30 % hydrodynamics, 20 s, one settings case at a time.

The design is checked on its own: the PID's pitch loop, with w eliminated by w_dot = 0, has its poles
where (zeta_pitch, omega_pitch) puts them, and k_p = omega_depth / U, k_i = k_p omega_depth / 4; the
LQR's K is Bryson's rule solved through the Hamiltonian's stable subspace (not scipy's Riccati solver).
The loop then takes the gains from the controller and steps the law in floats, never through the
controllers' kernels; both see the same measured states (those of the plant the controller under test
drives), so a difference is the law's, not the plant's.
Checked by hand when this test was written (the worst difference is the largest over the fin
command, rad, and the telemetry, the integral in m s): with the depth error's sign flipped in the
reference, every case of that controller fails (PID 0.9 to 4.6, LQR 0.5 to 4.8); with the integral's
sign flipped in theta_c (PID) or u (LQR), every integrating case fails (0.04 to 1.5; 0.004 to 3.6);
with the anti-windup's saturation hold removed, or its direction test reversed, the wide-zone case
fails (PID 6.9 and 8.5, LQR 3.8 and 4.2); with the zone removed, the integrating cases with the
default zone fail (PID 0.7 and 4.5, LQR 8.4 and 10)."""

import math

import numpy as np
import pytest

from auv_sim.controllers import make_controller
from auv_sim.vehicle import linear
from auv_sim.vehicle.linear_plant import LinearPlant

PLANT = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": 1.3})
TOL = 1e-12

CASES = {
    "pid": {
        "default": {},
        "no integral": {"integral": False},
        "3 deg fin, 10 deg pitch": {"fin_limit_deg": 3.0, "theta_max_deg": 10.0},
        "wide zone, 5 deg fin": {"integral_zone_m": 5.0, "fin_limit_deg": 5.0},
    },
    "lqr": {
        "default": {},
        "no integral": {"integral": False},
        "3 deg fin": {"fin_limit_deg": 3.0},
        "wide zone, 5 deg fin": {"integral_zone_m": 5.0, "fin_limit_deg": 5.0, "max_integral_m_s": 5.0},
    },
}


def clip(v, lo, hi):
    return min(max(v, lo), hi)


def sign(v):
    return (v > 0) - (v < 0)


class ReferencePID:
    """Prestero's cascade: theta_c = -(k_p e + k_i int e), e = z_c - z, |theta_c| <= theta_max;
    delta_s = k_theta (theta - theta_c) + k_q q; the integrator held outside |e| < zone and while the
    pitch command or the fin saturates if the error would grow it."""

    def __init__(self, c):
        self.st, self.T, self.lim = c.settings, c.period_s, c.fin_limit_rad
        self.kp, self.ki, self.k_theta, self.k_q = (float(v) for v in (c.kp, c.ki, c.k_theta, c.k_q))
        self.theta_max = math.radians(self.st.theta_max_deg)
        self.integral, self.held = 0.0, 0

    def step(self, x, zc):
        _, q, z, theta = (float(v) for v in x)
        e = zc - z
        raw = -(self.kp * e + self.ki * self.integral)
        theta_c = clip(raw, -self.theta_max, self.theta_max)
        u = self.k_theta * (theta - theta_c) + self.k_q * q
        saturated = theta_c != raw or abs(u) >= self.lim
        if self.st.integral and abs(e) < self.st.integral_zone_m:
            if saturated and e * self.integral > 0:
                self.held += 1
            else:
                self.integral += e * self.T
        return clip(u, -self.lim, self.lim), [theta_c, self.integral]


class ReferenceLQR:
    """u = -K [w, q, z - z_c, theta, int (z - z_c)]; the integrator held outside |e| < zone and while
    the fin saturates if integrating (which moves u by -K_i e T) would push it further."""

    def __init__(self, c):
        self.st, self.T, self.lim = c.settings, c.period_s, c.fin_limit_rad
        self.K = [float(v) for v in c.K]
        self.integral, self.held = 0.0, 0

    def step(self, x, zc):
        w, q, z, theta = (float(v) for v in x)
        e = z - zc
        xa = [w, q, e, theta] + ([self.integral] if self.st.integral else [])
        u = -sum(k * v for k, v in zip(self.K, xa))
        if self.st.integral and abs(e) < self.st.integral_zone_m:
            if abs(u) >= self.lim and sign(-self.K[4] * e * self.T) == sign(u):
                self.held += 1
            else:
                self.integral += e * self.T
        return clip(u, -self.lim, self.lim), [self.integral]


REFERENCE = {"pid": ReferencePID, "lqr": ReferenceLQR}
TELEMETRY = {"pid": ("theta_cmd_rad", "integral_m_s"), "lqr": ("integral_m_s",)}


def command(t):
    return 2.0 if t < 10.0 else 4.0


def worst_difference(name, settings, batched, scales=(1.0,), duration_s=20.0):
    """Largest difference over the run between the controllers (each designed on the model at a
    hydrodynamic scale; one at a time, or as one batch) and the reference: the fin command and the
    telemetry. Also returns how many control steps the reference held its integrator while saturated
    and how many the fin was at its limit."""
    designs = [linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": s}) for s in scales]
    ctrls = [make_controller(name, d, settings) for d in designs]
    batch = type(ctrls[0]).batch(ctrls) if batched else None
    for c in ctrls:
        c.reset()
    if batch is not None:
        batch.reset()
    refs = [REFERENCE[name](c) for c in ctrls]
    plants = [LinearPlant(PLANT) for _ in ctrls]
    n_sub = round(ctrls[0].period_s / plants[0].timestep_s)
    worst, at_limit = 0.0, 0
    for k in range(round(duration_s / ctrls[0].period_s)):
        t = k * ctrls[0].period_s
        zc = command(t)
        xs = np.array([p.x for p in plants])
        if batch is not None:
            us = batch.control(t, xs, np.full(len(ctrls), zc))
            tele = batch.telemetry()
            got = [[us[i]] + [tele[n][i] for n in TELEMETRY[name]] for i in range(len(ctrls))]
        else:
            got = []
            for c, x in zip(ctrls, xs):
                u = c.control(t, x, zc)
                tele = c.telemetry()
                got.append([u] + [tele[n] for n in TELEMETRY[name]])
        for g, ref, x, plant in zip(got, refs, xs, plants):
            u_r, signals = ref.step(x, zc)
            worst = max(worst, max(abs(a - b) for a, b in zip(g, [u_r] + signals)))
            at_limit += abs(u_r) >= ref.lim
            plant.step(g[0], n_sub)
    return worst, sum(r.held for r in refs), at_limit


@pytest.mark.parametrize("name, case", [(n, c) for n in CASES for c in CASES[n]])
def test_the_law_is_the_published_one(name, case):
    """One at a time (the design model) and as a batch of three designs (hydrodynamics x0.8, x1, x1.2),
    each on the plant at x1.3: within 1e-12 of the reference over 20 s (measured: 0 in every case).
    The fin reaches its limit in every case; the anti-windup's saturation hold acts in the wide-zone
    cases (with the default zone the fin no longer saturates once |e| < 0.5 m)."""
    settings = CASES[name][case]
    for batched, scales in ((False, (1.0,)), (True, (0.8, 1.0, 1.2))):
        worst, held, at_limit = worst_difference(name, settings, batched, scales)
        print(f"{name} {case}, {'batch' if batched else 'alone'}: worst difference {worst:.1e}, "
              f"held {held}, at the fin limit {at_limit} steps")
        assert worst <= TOL, (name, case, batched, worst)
        assert at_limit > 0, (name, case, batched)
        if "wide zone" in case:
            assert held > 0, (name, case, batched)  # the saturation hold was exercised


def reduced_pitch_loop(model):
    """(q_dot = a_q q + a_theta theta + b delta) with w quasi-steady: the Schur complement of w."""
    a, b = model.A, model.B[:, 0]
    keep = [1, 3]  # q, theta; z does not enter the pitch dynamics
    a_r = a[np.ix_(keep, keep)] - np.outer(a[keep, 0], a[0, keep]) / a[0, 0]
    b_r = b[keep] - a[keep, 0] * b[0] / a[0, 0]
    return a_r, b_r


@pytest.mark.parametrize("scale", [0.8, 1.0, 1.3])
def test_pid_design_places_the_pitch_loop_and_the_depth_loop(scale):
    """Successive loop closure: the inner loop (theta_c = 0, delta = k_theta theta + k_q q) on the
    reduced pitch dynamics has the poles of s^2 + 2 zeta omega s + omega^2; the outer loop's gains
    follow from omega_depth and U."""
    model = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": scale})
    st = {"omega_pitch": 2.5, "zeta_pitch": 0.7, "omega_depth": 0.3}
    c = make_controller("pid", model, st)
    a_r, b_r = reduced_pitch_loop(model)
    closed = a_r + np.outer(b_r, [c.k_q, c.k_theta])
    assert abs(a_r[1, 0] - 1.0) < 1e-15 and abs(a_r[1, 1]) < 1e-15  # theta_dot = q
    want = np.roots([1.0, 2 * st["zeta_pitch"] * st["omega_pitch"], st["omega_pitch"] ** 2])
    got = np.linalg.eigvals(closed)
    assert np.allclose(np.sort_complex(got), np.sort_complex(want), rtol=0, atol=1e-12)
    assert c.kp == pytest.approx(st["omega_depth"] / model.U, rel=1e-15)
    assert c.ki == pytest.approx(c.kp * st["omega_depth"] / 4, rel=1e-15)


def bryson_lqr(model, fin_limit_rad, depth_m=0.6, pitch_deg=11.0, integral_m_s=50.0):
    """K of Bryson's rule on [w, q, z - z_c, theta, int (z - z_c)] from the stable invariant subspace
    of the Hamiltonian [[A, -B R^-1 B^T], [-Q, -A^T]]: P = X_2 X_1^-1, K = R^-1 B^T P."""
    a = np.zeros((5, 5))
    a[:4, :4] = model.A
    a[4, 2] = 1.0
    b = np.zeros((5, 1))
    b[:4] = model.B
    q = np.diag([0.0, 0.0, 1 / depth_m**2, 1 / math.radians(pitch_deg) ** 2, 1 / integral_m_s**2])
    r = 1 / fin_limit_rad**2
    h = np.block([[a, -b @ b.T / r], [-q, -a.T]])
    ev, vec = np.linalg.eig(h)
    stable = vec[:, ev.real < 0]
    assert stable.shape[1] == 5
    p = np.real(stable[5:] @ np.linalg.inv(stable[:5]))
    return (b.T @ p / r).ravel(), a, b


@pytest.mark.parametrize("scale, fin_deg", [(0.8, None), (1.0, None), (1.3, None), (1.0, 5.0)])
def test_lqr_design_is_brysons_rule(scale, fin_deg):
    """K from the Hamiltonian with Q = diag(0, 0, 1/0.6^2, 1/(11 deg)^2, 1/(50 m s)^2), R = 1/fin limit^2,
    within 1e-8 (relative), and the closed loop stable."""
    model = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": scale})
    c = make_controller("lqr", model, {} if fin_deg is None else {"fin_limit_deg": fin_deg})
    k, a, b = bryson_lqr(model, c.fin_limit_rad)
    assert np.allclose(c.K, k, rtol=1e-8, atol=0), (c.K, k)
    assert np.all(np.linalg.eigvals(a - b @ k[None, :]).real < 0)
