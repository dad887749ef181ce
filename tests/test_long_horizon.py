"""Long missions: 300 s step sequences (0 -> 2 -> 0 -> 2 -> 4 -> 2 m) on the linear plant at -30 %,
nominal and +30 %, and on the nonlinear plant. The adaptive defaults must stay bounded, not chatter,
and (MRAC) follow their reference model better than the same design with the gains frozen. Each
test was checked to fail for its reason: with the adaptation removed (fixed gains), with its sign
flipped, or with the law before the remedy (variant "landau", which leaves the envelope at +30 %)."""

import dataclasses

import numpy as np
import pytest

from auv_sim.experiments import metrics
from auv_sim.experiments.closed_loop import ClosedLoopDiverged, run_closed_loop
from auv_sim.experiments.experiment import run_scenario
from auv_sim.experiments.loop_margins import margin_history, worst
from auv_sim.experiments.scenario import load
from auv_sim.experiments.signals import DepthCommand
from auv_sim.vehicle import linear
from auv_sim.vehicle.coefficients import resolve
from auv_sim.vehicle.linear_plant import LinearPlant
from auv_sim.controllers import make_controller

STEPS = ((10.0, 2.0), (70.0, 0.0), (130.0, 2.0), (190.0, 4.0), (250.0, 2.0))
SEQUENCE = DepthCommand(kind="sequence", steps=STEPS)
DESIGN = linear.from_coefficients("prestero-table-9.3")
MAX_REVERSALS_PER_S = 2.0  # chatter: the fin reversing more than twice a second (a >= 1 Hz oscillation; the old law 2.7-4, its 7 Hz cycle 14)


def linear_run(scale: float, settings=None, flip: bool = False):
    """MRAC designed on Table 9.3, on that plant with the hydrodynamic coefficients scaled, 300 s."""
    c = make_controller("mrac", DESIGN, settings or {})
    if flip:  # the adaptation's sign flipped: the test's negative control
        c.alpha = -c.alpha
        c.settings = dataclasses.replace(c.settings, bias_gain=-c.settings.bias_gain)
    plant = LinearPlant(linear.from_coefficients(resolve("prestero-table-9.3").scaled("hydrodynamic", scale)))
    return c, run_closed_loop(plant, c, SEQUENCE, 300.0, reference=c.ref)


def model_following(r) -> float:
    return float(np.nanmax(np.abs(r["z"] - r["ctrl_ref"])))


@pytest.mark.parametrize("scale", [0.7, 1.0, 1.3])
def test_bounded_mrac_stays_bounded_and_quiet_for_300s(scale):
    c, r = linear_run(scale)
    reversals, _ = metrics.fin_chatter(r["t"], r["fin_cmd"])
    assert reversals < MAX_REVERSALS_PER_S
    drift = np.nanmax(r.telemetry["gain_change_norm"])
    assert drift <= np.linalg.norm(c.gain_box) + 1e-12  # inside the design's box by construction
    history = margin_history(c, DESIGN, r.telemetry, r["t"], 0.1)
    assert worst(history, frozen=True)[2] > 0.2  # the loop frozen at any second keeps 0.2 s of delay margin
    assert model_following(r) < 0.05
    for t_hold, depth in STEPS:  # every commanded depth held within 2 cm before the next command
        end = min([t for t, _ in STEPS if t > t_hold], default=300.0)
        window = (r["t"] > end - 5.0) & (r["t"] <= end)
        assert np.abs(r["z"][window] - depth).max() < 0.02, (t_hold, depth)


@pytest.mark.parametrize("scale", [0.7, 1.3])
def test_adaptation_beats_frozen_gains_over_300s(scale):
    """At +-30 % the adapted loop follows its reference model at least twice as closely as the same
    design with the adaptation removed; with the sign flipped it strays by more than half a metre, or
    leaves the envelope."""
    _, adaptive = linear_run(scale)
    _, fixed = linear_run(scale, {"alpha": 1e-12, "bias_gain": 0.0})
    assert model_following(adaptive) < 0.5 * model_following(fixed)
    try:
        _, flipped = linear_run(scale, flip=True)
        assert model_following(flipped) > 0.5
    except ClosedLoopDiverged:  # or it leaves the envelope altogether
        pass


def test_the_law_before_the_remedy_leaves_the_envelope_at_plus_30_percent():
    """Variant "landau" (state regressor, no normalisation, no bounds): the documented failure."""
    with pytest.raises(ClosedLoopDiverged) as err:
        linear_run(1.3, {"variant": "landau"})
    assert err.value.partial["t"][-1] < 100.0
    assert np.nanmax(err.value.partial.telemetry["gain_change_norm"]) > 10.0


@pytest.mark.parametrize("name", ["mrac-step", "nn-mrac-paper-step"])
def test_adaptive_defaults_on_the_nonlinear_plant_for_300s(name):
    """The shipped adaptive scenarios on the nonlinear MuJoCo plant (heading hold on), the 300 s
    sequence: no departure, no chatter (below 2 reversals a second), heading within 1 deg, every
    commanded depth held within 5 cm before the next. Checked to fail for MRAC with the law before
    the remedy (variant "landau": 4.0 reversals a second). NN-MRAC's old, unnormalised law passes
    this one on the nonlinear plant (0.26 a second); it fails on the linear plant at +30 % (3.8).
    NN-MRAC by its paper variant: the robust default does not hold 5 cm (0.50 m after the first
    2 m step, Gamma = 0.02: docs/controllers.md, NN-MRAC, "The rest point")."""
    sc = load(name).with_changes(scenario={"duration_s": 300.0}, command={"kind": "sequence",
                                                                          "steps": [list(s) for s in STEPS]})
    exp = run_scenario(sc)
    assert exp.status == "ok", exp.error
    m, r = exp.metrics, exp.result
    assert m.fin_reversals_per_s < MAX_REVERSALS_PER_S
    assert m.max_yaw_deg < 1.0
    if name == "mrac-step":  # frozen every second on the design model: the box keeps 0.17 s; the law
        assert m.frozen_delay_margin_s > 0.1  # before the remedy reaches 0.007 s, sigma alone 0.005 s
    for t_hold, depth in STEPS:
        end = min([t for t, _ in STEPS if t > t_hold], default=300.0)
        window = (r["t"] > end - 5.0) & (r["t"] <= end)
        assert np.abs(r["z"][window] - depth).max() < 0.05, (t_hold, depth)
