"""Margins of the loop with the gains frozen (controllers/margins.py) against python-control's
stability_margins on the same loop, for every fixed-gain design, and the margins telemetry of a run."""

import math

import numpy as np
import pytest

control = pytest.importorskip("control")

from auv_sim.experiments.experiment import run_scenario  # noqa: E402
from auv_sim.experiments.scenario import load  # noqa: E402
from auv_sim.vehicle import linear  # noqa: E402
from auv_sim.controllers import make_controller  # noqa: E402
from auv_sim.controllers.margins import loop, margins  # noqa: E402


@pytest.mark.parametrize("design", ["prestero-table-9.3", "prestero-appb"])
@pytest.mark.parametrize("name", ["mrac", "lqr", "pid"])
def test_frozen_margins_match_python_control(design, name):
    """K(0) (and the baselines' fixed gains, integrators included) through the 0.1 s fin lag: gain,
    phase and delay margins equal python-control's to 1e-6 relative. For MRAC on Table 9.3 that is
    34.6 deg and 0.382 s (the evaluation issue's first look: 33.7 deg, 0.37 s)."""
    model = linear.from_coefficients(design)
    c = make_controller(name, model)
    k_x, k_int = c.frozen_feedback()
    m = margins(model.A, model.B[:, 0], k_x, k_int, 0.1)
    aa, bb, cc = loop(model.A, model.B[:, 0], k_x, k_int, 0.1)
    gm, pm, _, _, wgc, _ = control.stability_margins(control.ss(aa, bb[:, None], cc[None, :], 0.0))
    assert m.gain == pytest.approx(gm, rel=1e-6)
    assert m.phase_deg == pytest.approx(pm, rel=1e-6)
    assert m.delay_s == pytest.approx(math.radians(pm) / wgc, rel=1e-6)
    if (design, name) == ("prestero-table-9.3", "mrac"):
        assert m.phase_deg == pytest.approx(34.57, abs=0.01) and m.delay_s == pytest.approx(0.3817, abs=1e-3)


def test_margins_are_telemetry_and_metrics():
    """LQR's margins are constant over its run; MRAC's follow its gains and the worst is reported."""
    lqr = run_scenario(load("lqr-step"))
    pm = lqr.result.telemetry["phase_margin_deg"]
    assert np.nanmax(pm) == np.nanmin(pm) == pytest.approx(lqr.metrics.worst_phase_margin_deg)
    mrac = run_scenario(load("mrac-step"))
    dm = mrac.result.telemetry["delay_margin_s"]
    assert np.nanmax(dm) > np.nanmin(dm) == pytest.approx(mrac.metrics.worst_delay_margin_s)
    assert mrac.metrics.worst_delay_margin_s > 0.1
