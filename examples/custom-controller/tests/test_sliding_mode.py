"""The plug-in contract, checked by auv-sim's kit (auv_sim.testing), and the scenario's requirements."""

from pathlib import Path

from auv_sim.testing import ControllerContract


class TestSlidingMode(ControllerContract):
    controller = "sliding-mode"  # the entry point; "auv_sliding_mode:SlidingMode" works too
    settings = {"eta": 0.8}
    bad_settings = [{"eta": -1.0}, {"poles": [-1.0, 0.5, -2.0]}, {"boundary": "wide"}]


def test_the_scenario_meets_its_requirements():
    from auv_sim.experiments.experiment import run_scenario
    from auv_sim.experiments.scenario import load

    exp = run_scenario(load(Path(__file__).parents[1] / "scenarios" / "sliding-mode-step.toml"))
    assert exp.status == "ok"
    assert [v.describe() for v in exp.requirements if not v.passed] == []
