import numpy as np
import pytest

from auv_sim.vehicle import linear
from auv_sim.vehicle.plant import RemusPlant


def test_table_9_3_eigenvalues():
    ev = np.sort_complex(linear.from_coefficients("prestero-table-9.3").eigenvalues())
    np.testing.assert_allclose(ev, [-2.436, 0.0, 0.174 - 0.509j, 0.174 + 0.509j], atol=2e-3)


def test_table_9_3_matrices_match_reference():
    lm = linear.from_coefficients("prestero-table-9.3")
    np.testing.assert_allclose(lm.A, [[-1.125, 0.593, 0, 0.020], [3.946, -0.962, 0, -0.697],
                                      [1, 0, 0, -1.54], [0, 1, 0, 0]], atol=2e-3)
    np.testing.assert_allclose(lm.B.ravel(), [-0.650, -4.003, 0, 0], atol=2e-3)


def test_paper_table_1_verbatim_eigenvalues():
    ev = np.sort_complex(linear.from_coefficients("paper-table-1").eigenvalues())
    np.testing.assert_allclose(ev, [-4.09, 0.0, 0.279 - 0.541j, 0.279 + 0.541j], atol=5e-3)


def test_plus_30_percent_table_9_3_still_unstable():
    ev = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": 1.3}).eigenvalues()
    assert ev.real.max() > 0


@pytest.mark.parametrize("name", ["prestero-appb", "prestero-ch4"])
def test_analytic_linearisation_matches_mujoco_numerical(name):
    analytic = linear.from_coefficients(name)
    with RemusPlant(name) as p:
        numeric = linear.numerical(p)
    for a, n in ((analytic.A, numeric.A), (analytic.B, numeric.B)):
        big = np.abs(a) > 1e-3 * np.abs(a).max()
        rel = np.abs(n - a)[big] / np.abs(a)[big]
        assert rel.max() < 0.01, rel.max()
        assert np.all(np.abs(n[~big]) < 1e-3 * np.abs(a).max())


def test_paper_eq4_form_drops_the_surge_coupling():
    full = linear.from_coefficients("prestero-appb")
    eq4 = linear.from_coefficients("prestero-appb", surge_coupling=False)
    rel = abs(eq4.A[1, 3] - full.A[1, 3]) / abs(full.A[1, 3])
    assert 0.02 < rel < 0.04  # documented in docs/physics.md
    np.testing.assert_allclose(eq4.B, full.B, rtol=3e-3)


def test_fin_authority_gap_against_table_9_3():
    nl = linear.depth_plane_derivatives(__import__("auv_sim.vehicle.coefficients", fromlist=["load"]).load())
    assert nl["Z_ds"] == pytest.approx(-22.86, abs=0.01)
    assert nl["M_ds"] == pytest.approx(-14.59, abs=0.01)
    assert 2.2 < -50.6 / nl["Z_ds"] < 2.4 and 2.2 < -34.6 / nl["M_ds"] < 2.4
