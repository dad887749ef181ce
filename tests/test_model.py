import mujoco
import numpy as np
import pytest

from auv_sim.vehicle import coefficients as C
from auv_sim.vehicle.plant import MODEL_PATH, STERN_PLANES, RemusPlant


def test_mjcf_loads_in_mujoco_and_dm_control():
    from dm_control import mjcf

    m = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    assert m.nv == 6 and m.njnt == 1
    root = mjcf.from_path(str(MODEL_PATH))
    assert root.find("body", "remus") is not None
    assert root.find("joint", "root") is not None


def test_mjcf_inertial_matches_default_set_and_fluid_is_off():
    m = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    cs = C.load()
    b = m.body("remus").id
    zg = cs["z_g"]
    assert m.body_mass[b] == pytest.approx(cs["m"])
    np.testing.assert_allclose(m.body_ipos[b], [cs["x_g"], cs["y_g"], zg])
    np.testing.assert_allclose(m.body_inertia[b], [cs["I_xx"] - cs["m"] * zg**2,
                                                   cs["I_yy"] - cs["m"] * zg**2, cs["I_zz"]], rtol=1e-6)
    assert m.opt.gravity[2] == pytest.approx(cs["W"] / cs["m"], rel=1e-6)
    assert m.opt.density == 0 and m.opt.viscosity == 0


def test_rigid_body_mass_matrix_is_prestero_about_the_cb():
    """MuJoCo's M at level attitude equals Prestero's rigid-body matrix about the CB (m z_g couplings)."""
    with RemusPlant() as p:
        M = np.zeros((6, 6))
        mujoco.mj_fullM(p.model, p.data, M)
    cs = C.load()
    m, zg = cs["m"], cs["z_g"]
    expected = np.diag([m, m, m, cs["I_xx"], cs["I_yy"], cs["I_zz"]])
    expected[0, 4] = expected[4, 0] = m * zg
    expected[1, 3] = expected[3, 1] = -m * zg
    np.testing.assert_allclose(M, expected, atol=1e-9)


def test_physics_model_costs_what_it_must():
    """The plant's compiled model drops the fin and rudder bodies (visual only: recordings draw the
    fins from the fin signal, reading their geometry from the MJCF) and the contact and constraint
    stages; it carries the coefficients in a custom numeric and the inputs in userdata."""
    from auv_sim.vehicle import native

    raw = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    assert all(raw.body(n).id > 0 for n in STERN_PLANES)
    with RemusPlant() as p:
        m = p.model
        assert m.nbody == 2 and m.nv == 6
        assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
        assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
        assert m.numeric(native.NUMERIC).size[0] == native.parameter_size(p.hydro)
        assert m.nuserdata == native.U_COUNT


def test_fin_follows_its_command_through_the_lag():
    with RemusPlant() as p:
        p.reset()
        for _ in range(100):
            p.step(np.radians(10))
        assert p.fin.angle_rad == pytest.approx(np.radians(10), rel=1e-3)
        assert p.data.userdata[0] == p.fin.angle_rad
