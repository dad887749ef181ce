"""Heading hold and the water surface: the yaw-plane model against the plant's numerical
linearisation, the autopilot holding heading over 300 s (and the vehicle turning without it), the
Python stepping loop's twin of the native loop, and a run that reaches the surface."""

import math

import numpy as np
import pytest

from auv_sim.experiments.experiment import run_scenario
from auv_sim.experiments.scenario import load
from auv_sim.vehicle import heading
from auv_sim.vehicle.coefficients import resolve
from auv_sim.vehicle.plant import RemusPlant


def test_lateral_model_matches_the_plants_numerical_linearisation():
    """d[v_dot, p_dot, r_dot]/d[v, p, r, phi, delta_r] by central differences of the MuJoCo plant's
    body accelerations at straight flight (U, level, propeller off), against heading.lateral's
    analytic A and B: within 1e-3 relative on every entry above 1e-6. (The sway-yaw model alone,
    roll left out, is 3.5 % off: roll's small inertia couples through m z_g.)"""
    cs = resolve("prestero-appb")
    a, b = heading.lateral(cs)
    from auv_sim.vehicle.hydrodynamics import Effects

    plant = RemusPlant(cs, effects=Effects(propulsion=False), backend="native")
    u = cs["U"]

    def acc(v=0.0, p=0.0, r=0.0, phi=0.0, rudder=0.0):
        plant.rudder_rad = rudder
        quat = np.array([math.cos(phi / 2), math.sin(phi / 2), 0.0, 0.0])
        plant.set_state(np.zeros(3), quat, np.array([u, v, 0.0]), np.array([p, 0.0, r]))
        out = plant.body_acceleration()
        return np.array([out[1], out[3], out[5]])  # [v_dot, p_dot, r_dot]

    eps = 1e-5
    num = np.column_stack([(acc(**{k: eps}) - acc(**{k: -eps})) / (2 * eps) for k in ("v", "p", "r", "phi")])
    num_b = (acc(rudder=eps) - acc(rudder=-eps)) / (2 * eps)
    big = np.abs(a[:3, :4]) > 1e-6
    np.testing.assert_allclose(num[big], a[:3, :4][big], rtol=1e-3)
    assert np.abs(num[~big]).max(initial=0.0) < 1e-4
    np.testing.assert_allclose(num_b[[0, 2]], b[[0, 2], 0], rtol=1e-3)
    plant.close()


def test_the_designed_loop_is_stable_and_uses_the_rudder_it_has():
    cs = resolve("prestero-appb")
    g = heading.design(cs)
    poles = heading.closed_loop_poles(cs, g)
    assert poles.real.max() < 0  # the slowest is the open-loop roll mode, lightly damped, which the rudder leaves alone
    assert g.rudder_limit_rad == pytest.approx(cs.fin_limit_rad)


@pytest.mark.parametrize("hold, bound_deg", [(True, 1.0), (False, None)])
def test_heading_hold_keeps_a_300s_depth_run_in_its_plane(hold, bound_deg):
    """LQR depth sequence 0 -> 2 -> 0 -> 4 m over 300 s on the nonlinear plant. With the hold the
    heading stays within 1 deg and the speed at U; without it (the propeller's roll couples into
    yaw) the vehicle turns through more than 90 deg and slows: the test of the hold can fail."""
    sc = load("lqr-step").with_changes(
        scenario={"duration_s": 300.0}, plant={"heading_hold": hold},
        command={"kind": "sequence", "steps": [[10.0, 2.0], [90.0, 0.0], [170.0, 4.0]]})
    exp = run_scenario(sc)
    psi = np.degrees(np.abs(np.unwrap(exp.result["psi"])))
    if hold:
        assert exp.status == "ok" and psi.max() < bound_deg
        assert abs(exp.result["u"][-1] - 1.54) < 0.01
    else:
        assert psi.max() > 90.0


def test_the_python_loop_steps_the_heading_hold_as_the_native_one():
    """The NumPy backend (Python stepping loop, HeadingHold's twin of heading_update) against the
    native loop over 3 s from a 5 deg heading error: the same rudder and heading to 1e-9."""
    cs = resolve("prestero-appb")
    g = heading.design(cs, heading_ref_rad=math.radians(5.0))
    out = {}
    for backend in ("native", "numpy"):
        p = RemusPlant(cs, backend=backend)
        p.set_heading_hold(g)
        p.reset()
        log = np.empty((300, p.LOG_WIDTH))
        p.advance(0.0, 300, log)
        out[backend] = (p.signals(log)["psi"], p.rudder_rad)
        p.close()
    np.testing.assert_allclose(out["numpy"][0], out["native"][0], atol=1e-9)
    assert out["numpy"][1] == pytest.approx(out["native"][1], abs=1e-9)
    assert np.degrees(out["native"][0][-1]) > 2.0  # it really turned towards the reference


def test_a_climb_to_the_surface_ends_the_run_broached():
    """A 20 m rise commanded from 15 m: the run stops where the vehicle reaches the surface, with status
    'broached', the time and the state; with the surface off (a start 40 m down) it completes."""
    sc = load("pid-step").with_changes(scenario={"duration_s": 80.0}, command={"size_m": -20.0},
                                       envelope={"max_depth_error_m": 50.0})
    exp = run_scenario(sc)
    assert exp.status == "broached"
    assert "broached the surface (15.00 m above the start depth of 15 m) at t = " in exp.error
    assert exp.result["z"][-1] <= -15.0 < exp.result["z"][-2]
    deep = run_scenario(sc.with_changes(plant={"start_depth_m": 40.0}))
    assert deep.status == "ok"
