import math

import mujoco
import numpy as np
import pytest

from auv_sim.vehicle import passive
from auv_sim.vehicle.openloop import CSV_HEADER, parse_schedule, run_openloop
from auv_sim.vehicle.plant import MODEL_PATH, PlantDiverged, RemusPlant


def test_callback_installed_and_removed():
    assert mujoco.get_mjcb_passive() is None
    with RemusPlant():
        assert mujoco.get_mjcb_passive() is not None
        with RemusPlant():
            assert passive.registered() == 2
        assert passive.registered() == 1
    assert mujoco.get_mjcb_passive() is None


def test_two_plants_and_a_bare_model_do_not_interfere():
    bare_m = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    bare_d = mujoco.MjData(bare_m)

    def fall():
        mujoco.mj_resetData(bare_m, bare_d)
        for _ in range(100):
            mujoco.mj_step(bare_m, bare_d)
        return bare_d.qpos[2]

    alone = fall()
    with RemusPlant() as a, RemusPlant("prestero-ch4") as b:
        a.reset(), b.reset()
        solo = RemusPlant()
        solo.reset()
        for _ in range(300):
            a.step(0.1), b.step(0.1), solo.step(0.1)
        assert fall() == alone  # bare model: free fall, no hydrodynamics
        sa = a.state()
        assert sa.z == pytest.approx(solo.state().z, abs=1e-12)
        assert b.state().z != pytest.approx(sa.z, abs=1e-6)  # ch4 differs (M_qq)
        solo.close()


def test_exception_in_callback_reaches_caller():
    with RemusPlant(backend="numpy") as p:
        p.reset()

        def boom(*a, **k):
            raise ArithmeticError("hydrodynamics failed")

        p.hydro.force = boom
        with pytest.raises(ArithmeticError, match="hydrodynamics failed"):
            p.step(0.0)


def test_nan_disturbance_is_a_clear_divergence_error():
    with RemusPlant() as p:
        p.reset()
        p.step(0.0, 10)
        p.disturbance_body[4] = float("nan")
        with pytest.raises(PlantDiverged, match=r"non-finite state at t = 0.110 s; last finite state"):
            p.step(0.0)


def test_openloop_history_and_csv(tmp_path):
    with RemusPlant() as p:
        h = run_openloop(p, parse_schedule(["0:0", "1:5", "2:0"]), 3.0, depth_m=10.0)
    assert len(h.t) == 301 and h.z[0] == 10.0
    assert h.fin_cmd[150] == pytest.approx(math.radians(5))
    assert 0 < h.fin[150] < math.radians(5)  # lagging
    path = h.to_csv(tmp_path / "run.csv")
    header, *rows = path.read_text().splitlines()
    assert header.split(",") == list(CSV_HEADER) and len(rows) == 301
    with RemusPlant() as p:
        h2 = run_openloop(p, lambda t: math.radians(5) if 1 <= t < 2 else 0.0, 3.0, depth_m=10.0)
    np.testing.assert_allclose(h2.z, h.z)


def test_bad_schedule_entry():
    with pytest.raises(ValueError, match="bad entry .2-4."):
        parse_schedule(["2-4"])


def test_general_added_mass_path_matches_the_free_joint_shortcut():
    """The dense solve (models with more than the free joint) and the constant body-frame gain agree."""
    runs = []
    for shortcut in (True, False):
        with RemusPlant(backend="numpy") as p:
            p._free_only = shortcut
            p.reset(theta_rad=0.1, q_rad_s=0.05)
            for k in range(300):
                s = p.step(0.1 if k < 100 else -0.1)
            runs.append(np.array([s.z, s.theta, s.w, s.q, s.phi, s.psi]))
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("overrides", [{}, {"B": 299.0}])
def test_level_trim_is_an_equilibrium_of_the_plant(overrides):
    from auv_sim.vehicle import coefficients as C
    from auv_sim.vehicle.trim import level_trim

    cs = C.load().replaced(**overrides) if overrides else C.load()
    t = level_trim(cs)
    with RemusPlant(cs) as p:
        p.reset(u_mps=t.u_mps, w_mps=t.w_mps, theta_rad=t.theta_rad, fin_rad=t.fin_rad)
        acc = p.body_acceleration()
    np.testing.assert_allclose(acc[[0, 2, 4]], 0.0, atol=1e-9)  # u_dot, w_dot, q_dot
