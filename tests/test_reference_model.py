import math
import warnings

import numpy as np
import pytest

from auv_sim.vehicle import linear
from auv_sim.controllers import reference_model as R

TABLE = linear.from_coefficients("prestero-table-9.3")


def test_ackermann_places_poles():
    poles = [-4.0, -3.0, -2.0, -1.0]
    k = R.ackermann(TABLE.A, TABLE.B, poles)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(TABLE.A - TABLE.B @ k).real), poles, rtol=1e-9)


def test_step_metrics_of_a_known_second_order_response():
    """Analytic case: y = 1 - e^{-t} (first order): rise 10-90 % = ln 9 s, settling 2 % = ln 50 s."""
    t = np.linspace(0, 20, 200001)
    m = R.step_metrics(t, 1 - np.exp(-t), 1.0)
    assert m.rise_time_s == pytest.approx(math.log(9), abs=1e-3)
    assert m.settling_time_s == pytest.approx(math.log(50), abs=1e-3)
    assert m.overshoot_pct == 0


def test_design_is_followable_with_unit_dc_gain():
    rm = R.design(TABLE)
    assert max(rm.erzberger_residuals) < 1e-10
    assert rm.metrics.final_value_m == pytest.approx(2.0, rel=1e-4)
    assert rm.metrics.overshoot_pct == pytest.approx(2.46, abs=0.01)
    assert rm.peak_fin_rad <= TABLE.fin_limit_rad * (1 + 1e-6)
    assert np.linalg.eigvals(rm.Am).real.max() < 0
    np.testing.assert_allclose(rm.Am[2:], TABLE.A[2:])  # kinematic rows are untouched
    np.testing.assert_allclose(rm.Bm[2:], 0.0)


def test_papers_specification_is_infeasible_and_says_so():
    with pytest.raises(R.InfeasibleSpecification, match=r"needs a peak fin of .* deg"):
        R.design(TABLE, rise_time_s=1.68, strict=True)
    with pytest.warns(UserWarning, match="infeasible reference model"):
        rm = R.design(TABLE, rise_time_s=1.68)
    assert not rm.meets_targets
    assert rm.peak_fin_rad <= TABLE.fin_limit_rad * (1 + 1e-6)
    assert rm.metrics.rise_time_s > 1.68


def test_feasible_target_is_met():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rm = R.design(TABLE, settling_time_s=8.0)
    assert rm.meets_targets and rm.metrics.settling_time_s == pytest.approx(8.0, abs=0.05)


def test_paper_printed_model_violates_erzberger():
    rm = R.paper_printed(TABLE)
    res_a, res_b = rm.erzberger_residuals
    assert res_a == pytest.approx(426, rel=0.01) and res_b == pytest.approx(0.98, rel=0.06)
    np.testing.assert_allclose(np.sort_complex(rm.poles)[0].real, -300.6, rtol=1e-3)
