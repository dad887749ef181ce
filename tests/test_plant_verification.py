"""The MuJoCo plant against independent computations (issue 2, item 7)."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auv_sim.vehicle import coefficients as C
from auv_sim.vehicle.actuator import FinConfig
from auv_sim.vehicle.hydrodynamics import Effects
from auv_sim.vehicle.openloop import piecewise_constant, run_openloop
from auv_sim.vehicle.plant import RemusPlant

# Stern-plane pulses (s, rad): dive, climb, dive again; starts and ends on 10 ms step boundaries.
PULSES = [(0.0, 0.0), (1.0, math.radians(6)), (3.0, 0.0), (6.0, math.radians(-8)), (8.5, 0.0),
          (12.0, math.radians(5)), (14.0, 0.0)]
NO_ROLL = C.load().replaced(K_prop=0.0)  # Prestero's propeller torque rolls the vehicle out of the plane


def prestero_vertical_plane(cs, delta):
    """Prestero's vertical-plane equations written out from his combined coefficients, state
    [x, z, theta, u, w, q]; independent of auv_sim.hydrodynamics (no M_A / C_A split)."""
    m, W, B, xg, zg, xb, zb = (cs[k] for k in ("m", "W", "B", "x_g", "z_g", "x_b", "z_b"))
    mass = np.array([[m - cs["X_udot"], 0.0, m * zg],
                     [0.0, m - cs["Z_wdot"], -(m * xg + cs["Z_qdot"])],
                     [m * zg, -(m * xg + cs["M_wdot"]), cs["I_yy"] - cs["M_qdot"]]])

    def rhs(t, s):
        x, z, th, u, w, q = s
        d = delta(t)
        X = (-(W - B) * math.sin(th) + cs["X_uu"] * u * abs(u) + (cs["X_wq"] - m) * w * q
             + (cs["X_qq"] + m * xg) * q * q + cs["X_prop"])
        Z = ((W - B) * math.cos(th) + cs["Z_ww"] * w * abs(w) + cs["Z_qq"] * q * abs(q)
             + (cs["Z_uq"] + m) * u * q + cs["Z_uw"] * u * w + m * zg * q * q + cs["Z_uuds"] * u * u * d)
        M = (-(zg * W - zb * B) * math.sin(th) - (xg * W - xb * B) * math.cos(th)
             + cs["M_ww"] * w * abs(w) + cs["M_qq"] * q * abs(q) + (cs["M_uq"] - m * xg) * u * q
             - m * zg * w * q + cs["M_uw"] * u * w + cs["M_uuds"] * u * u * d)
        acc = np.linalg.solve(mass, [X, Z, M])
        return [u * math.cos(th) + w * math.sin(th), -u * math.sin(th) + w * math.cos(th), q, *acc]

    return rhs


def integrate_ode(cs, schedule, duration, t_eval, u0):
    cmd = piecewise_constant(schedule)
    edges = sorted({t for t, _ in schedule if 0 < t < duration} | {0.0, duration})
    state, out_t, out_y = [0.0, 0.0, 0.0, u0, 0.0, 0.0], [], []
    for a, b in zip(edges[:-1], edges[1:]):
        mid = 0.5 * (a + b)
        seg = solve_ivp(lambda t, s: prestero_vertical_plane(cs, lambda _t: cmd(mid))(t, s), (a, b), state,
                        method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
        mask = (t_eval >= a) & (t_eval <= b)
        out_t.append(t_eval[mask])
        out_y.append(seg.sol(t_eval[mask]))
        state = seg.y[:, -1]
    t = np.concatenate(out_t)
    y = np.concatenate(out_y, axis=1)
    _, idx = np.unique(t, return_index=True)
    return y[:, idx]


def rms_relative(a, b):
    return np.sqrt(np.mean((a - b) ** 2)) / (b.max() - b.min())


def test_mujoco_plant_matches_plain_ode_integration():
    with RemusPlant(NO_ROLL, fin=FinConfig(time_constant_s=0.0)) as p:
        h = run_openloop(p, PULSES, 20.0)
    ref = integrate_ode(NO_ROLL, PULSES, h.t[-1], h.t, NO_ROLL["U"])
    err_z, err_th = rms_relative(h.z, ref[1]), rms_relative(h.theta, ref[2])
    print(f"RMS depth error {err_z:.2e} of range, pitch {err_th:.2e} of range")
    assert err_z <= 0.01 and err_th <= 0.01
    assert np.ptp(h.z) > 0.5 and np.ptp(h.theta) > 0.2  # the manoeuvre is not trivial


def test_kinetic_energy_conserved_without_dissipation():
    effects = Effects(drag=False, lift=False, fins=False, propulsion=False, restoring=False)
    with RemusPlant(effects=effects) as p:
        p.set_state(np.zeros(3), np.array([1.0, 0, 0, 0]), np.array([1.5, 0.2, -0.3]), np.array([0.3, 0.2, -0.25]))
        ma = p.hydro.M_A
        cs = p.coefficients
        m, zg = cs["m"], cs["z_g"]
        mrb = np.diag([m, m, m, cs["I_xx"], cs["I_yy"], cs["I_zz"]])
        mrb[0, 4] = mrb[4, 0] = m * zg
        mrb[1, 3] = mrb[3, 1] = -m * zg

        def energy():
            s = p.state()
            nu = np.array([s.u, s.v, s.w, s.p, s.q, s.r])
            return 0.5 * nu @ (mrb + ma) @ nu

        e0 = energy()
        for _ in range(6000):
            p.step(0.0)
        drift = abs(energy() - e0) / e0
    print(f"relative kinetic energy drift over 60 s: {drift:.2e}")
    assert drift < 1e-6


def test_vertical_plane_manoeuvre_stays_in_plane():
    with RemusPlant(NO_ROLL) as p:
        p.reset()
        cmd = piecewise_constant(PULSES)
        for _ in range(2000):
            s = p.step(cmd(p.t))
    assert max(abs(s.v), abs(s.p), abs(s.r), abs(s.phi), abs(s.psi), abs(s.y)) < 1e-9


def test_steady_speed_with_neutral_buoyancy():
    """Thrust X_prop balances axial drag X_u|u| at 1.54 m/s (Prestero), along the analytic surge
    transient u(t) = U tanh(t / tau + atanh(u0 / U)), U = sqrt(-X_prop / X_u|u|),
    tau = (m - X_udot) / sqrt(-X_u|u| X_prop). W = B, and z_g = 0 and K_prop = 0 keep the open-loop-
    unstable vehicle level: with the CG below the CB, surge acceleration pitches it (m z_g coupling),
    and K_prop rolls it, either of which excites the Munk instability (docs/physics.md)."""
    cs = NO_ROLL.replaced(B=NO_ROLL["W"], z_g=0.0)
    u0 = 0.5
    speed = math.sqrt(-cs["X_prop"] / cs["X_uu"])
    tau = (cs["m"] - cs["X_udot"]) / math.sqrt(-cs["X_uu"] * cs["X_prop"])
    with RemusPlant(cs) as p:
        p.reset(u_mps=u0)
        for i in range(6000):
            s = p.step(0.0)
            if i == 499:  # t = 5 s
                assert s.u == pytest.approx(speed * math.tanh(5.0 / tau + math.atanh(u0 / speed)), rel=1e-6)
    print(f"steady speed {s.u:.4f} m/s")
    assert s.u == pytest.approx(1.54, rel=0.01)


def test_halving_the_timestep_changes_little():
    runs = []
    for dt in (0.01, 0.005):
        with RemusPlant(NO_ROLL, timestep_s=dt) as p:
            runs.append(run_openloop(p, PULSES, 20.0))
    coarse, fine = runs
    z_f, th_f = fine.z[::2], fine.theta[::2]
    dz = np.max(np.abs(coarse.z - z_f)) / np.ptp(z_f)
    dth = np.max(np.abs(coarse.theta - th_f)) / np.ptp(th_f)
    print(f"max change on halving dt: depth {dz:.2e}, pitch {dth:.2e} of range")
    assert dz < 0.005 and dth < 0.005
