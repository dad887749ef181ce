"""The common reference prefilter: every controller sees the same filtered command (the design's
default reference model, sampled at the control period), results are measured against the raw
command, and the prefiltered controllers batch like the others."""

import numpy as np
import pytest

from auv_sim.experiments.experiment import run_scenario, run_scenarios
from auv_sim.experiments.scenario import ScenarioError, load



def test_every_controller_sees_the_same_filtered_command():
    runs = {n: run_scenario(load(f"{n}-step").with_changes(controller={"prefilter": "reference"}))
            for n in ("pid", "lqr", "mrac", "nn-mrac")}
    seen = [r.result.telemetry["cmd_filtered_m"] for r in runs.values()]
    for s in seen[1:]:
        np.testing.assert_array_equal(s, seen[0])
    pid = runs["pid"]
    assert np.array_equal(pid.result["depth_cmd"], load("pid-step").command.at(pid.result["t"]))  # raw, for metrics
    # the filter is the reference model's exact ZOH: after 30 s it has reached the 2 m command
    assert seen[0][-1] == pytest.approx(2.0, abs=1e-3) and seen[0][1100] < 1.0


def test_prefiltered_controllers_batch_bit_for_bit():
    sc = load("lqr-step").with_changes(controller={"prefilter": "reference"})
    other = sc.with_changes(plant={"scale": {"hydrodynamic": 1.2}})
    together = run_scenarios([sc, other])
    alone = run_scenarios([sc])[0]
    np.testing.assert_array_equal(together[0].result["z"], alone.result["z"])
    np.testing.assert_array_equal(together[0].result["z"], run_scenario(sc).result["z"])


def test_an_unknown_prefilter_is_refused_by_name():
    with pytest.raises(ScenarioError, match=r"\[controller\] prefilter 'smooth' unknown; use 'none' or 'reference'"):
        load("pid-step").with_changes(controller={"prefilter": "smooth"})


