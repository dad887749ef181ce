"""NN-MRAC's robust variant (issue 17): its real loop stable with 0.1 s of delay margin at every hold,
its weights as their record says, its held-out missions, and the ablations of each ingredient
(docs/controllers.md, NN-MRAC, "The rest point" and "Ablations")."""

import json

import numpy as np
import pytest
from auv_sim.controllers import make_controller
from auv_sim.controllers.nn_mrac import NNMRAC, weights_path
from auv_sim.controllers.sampled_loop import hold_margins

from auv_sim.experiments.missions import MISSIONS, run_mission
from auv_sim.vehicle.linear import from_coefficients

DESIGNS = ("prestero-appb", "prestero-table-9.3")
HOLDS = (0.0, 1.0, 3.0, 10.0)
SHIPPED = {"saturation": "hedge"}  # scenarios/nn-mrac-step.toml


def test_robust_rest_is_stable_with_a_tenth_of_a_second_of_delay_margin():
    """The real sampled loop (every controller state) at each hold, on the nonlinear plant's design
    (prestero-appb): stable, >= 0.1 s of delay margin (measured 0.304-0.317 s; 0.218-0.254 s in 0.6.0). The paper variant
    keeps less than 0.02 s at every hold (unstable at 0 m: tests/test_margins.py). On the linear
    plant's design (Table 9.3) the rests this procedure builds are unstable at 1, 3 and 10 m; the
    rests its missions reach are not (the next test)."""
    design = "prestero-appb"
    model = from_coefficients(design)
    for hold in HOLDS:
        m, hp = hold_margins(make_controller("nn-mrac", model, SHIPPED), model, hold)
        assert hp.residual < 1e-9, (design, hold, hp.residual)
        assert m.spectral_radius < 1.0 and m.delay_s >= 0.1, (design, hold, m)
        paper, _ = hold_margins(make_controller("nn-mrac", model, {**SHIPPED, "variant": "paper"}), model, hold)
        assert paper.delay_s < 0.02, (design, hold, paper)



def _reached_rest_margins(settings):
    """Table 9.3 design on its own linear plant: the real loop's delay margin (s) at the rest reached at
    the end of each 60 s hold of the 300 s step sequence, the controller's adapted state as it stands."""
    from auv_sim.controllers.sampled_loop import reached_margins
    from auv_sim.experiments.closed_loop import run_closed_loop
    from auv_sim.experiments.scenario import DepthCommand
    from auv_sim.vehicle.linear_plant import LinearPlant

    model = from_coefficients("prestero-table-9.3")
    out = []
    for end_s, hold_m in [(70.0, 2.0), (130.0, 0.0), (190.0, 2.0), (250.0, 4.0), (300.0, 2.0)]:
        c = make_controller("nn-mrac", model, {**SHIPPED, **settings})
        r = run_closed_loop(LinearPlant(model), c, DepthCommand(kind="sequence", steps=SEQUENCE), end_s)
        x = [r["w"][-1], r["q"][-1], r["z"][-1] - r["z"][0], r["theta"][-1]]
        m, hp = reached_margins(c, model, x, r["fin"][-1], hold_m)
        assert hp.residual < 1e-9 and abs(x[2] - hold_m) < 0.01, (end_s, hp.residual, x)
        out.append(float(m.delay_s))
    return out


def test_rests_reached_on_the_linear_missions_keep_margin_and_each_ingredient_buys_it():
    """Where the hold procedure's rests fail (Table 9.3, weights pushed by a reference-model transient
    no run flies), the rests the runs reach keep >= 0.1 s at every hold end (measured 0.376-0.381 s,
    |w - w0| 0.014-0.020). With the output bias adapted they keep 0.020-0.030 s, and with origin
    centring 0.000-0.185 s (the last hold's rest unstable): each of the two 0.7.0 ingredients buys it."""
    shipped = _reached_rest_margins({})
    print("reached-rest delay margins (s):", [round(d, 3) for d in shipped])
    assert min(shipped) >= 0.1
    assert max(_reached_rest_margins(NNMRAC.ABLATIONS["bias adapted"])) < 0.1
    assert min(_reached_rest_margins(NNMRAC.ABLATIONS["origin centring"])) < 0.1

def _meta(path):
    with np.load(path, allow_pickle=False) as blob:
        return json.loads(str(blob["meta_json"]))


@pytest.mark.parametrize("design", DESIGNS)
def test_shipped_robust_weights_record_the_rich_commands(design):
    """The robust weights were trained on ramps, both directions and 5 m moves, with the rest penalty."""
    meta = _meta(weights_path(from_coefficients(design)))
    rec = meta["training"]
    assert {"ramp:+0.1", "ramp:-0.1", "move:+5:0.2", "move:-5:0.2", "step:+2", "step:-2"} <= set(rec["commands"])
    assert rec["rest_penalty"] > 0 and rec["seed"] == 0 and meta["iterations"] == rec["iterations"]
    assert meta["loss_final"] < meta["loss_initial"]
    pytest.importorskip("torch", reason="TrainingConfig lives with the training (the nn extra)")
    from auv_sim.controllers.nn_training import TrainingConfig

    assert TrainingConfig(design=design).record() == rec  # the script's defaults retrain these files


@pytest.mark.parametrize("variant", ["robust", "paper"])
@pytest.mark.parametrize("design", DESIGNS)
def test_shipped_weights_match_their_record(design, variant):
    """A cheap check (seconds, against minutes of training): the training data rebuilt from the
    recorded settings give the recorded loss at zero weights, and the shipped (float32) weights the
    recorded final loss and tracking error. Retraining with scripts/train_nn_mrac.py --variant
    VARIANT --out DIR reproduces the files (seeded)."""
    pytest.importorskip("torch", reason="the check rebuilds the training data in torch (the nn extra)")
    from auv_sim.controllers.nn_training import recheck

    got = recheck(weights_path(from_coefficients(design), variant))
    assert got["loss_initial"][1] == pytest.approx(got["loss_initial"][0], rel=1e-9)
    assert got["loss_final"][1] == pytest.approx(got["loss_final"][0], rel=1e-5)
    assert got["rms_tracking_error_m"][1] == pytest.approx(got["rms_tracking_error_m"][0], rel=1e-5)


# the CI's short versions of the 300 s missions (scripts/nn_mrac_missions.py runs them in full)
SHORT_S = {"steps": 100.0, "ramp-down": 80.0, "ramp-up": 80.0, "sine": 60.0}


@pytest.mark.parametrize("mission", sorted(MISSIONS))
def test_robust_nn_mrac_short_missions_on_the_nonlinear_plant(mission):
    """In the envelope, under the chatter rule, not saturated after the first 60 s (or half the run)."""
    r = run_mission("nn-mrac-step", mission, SHORT_S[mission])
    assert r.ok, r


def test_robust_nn_mrac_flies_the_linear_plants_ramps_where_the_paper_network_does_not():
    """Issue 17: trained on +2 m steps only, the paper's network failed both 0.1 m/s ramps on the linear
    plants. The robust weights (trained on ramps both ways and 5 m moves) fly both 300 s ramps on the
    linear Table 9.3 plant (0.02-0.05 reversals/s, holds to 0.000 m), and the step sequence behind the
    pitch governor; the paper variant leaves the envelope on the climbing ramp, governor or not."""
    from auv_sim.experiments.study import PLANTS

    linear = PLANTS["linear"]
    for mission in ("ramp-down", "ramp-up"):
        r = run_mission("nn-mrac-step", mission, 300.0, plant=linear)
        assert r.ok, r
    assert run_mission("nn-mrac-step", "steps", 300.0, plant=linear, governor="pitch").ok
    assert run_mission("nn-mrac-paper-step", "ramp-up", 300.0, plant=linear, governor="pitch").status == "left-envelope"


# --- ablations: each documented benefit vanishes with its ingredient (docs/controllers.md, NN-MRAC) ---

def _sine_hold_error(settings):
    """Depth error (m) over the last 10 s of 120 s of the paper's sinusoid, nonlinear plant."""
    r = run_mission("nn-mrac-step", "sine", 120.0, settings)
    assert r.status == "ok", r
    return r.hold_error_m


def _hold(settings, hold_m):
    model = from_coefficients("prestero-appb")
    return hold_margins(make_controller("nn-mrac", model, {**SHIPPED, **settings}), model, hold_m)[0]


def test_every_ablation_is_a_valid_setting():
    model = from_coefficients("prestero-appb")
    assert set(NNMRAC.ABLATIONS) >= {"no network", "no online law", "no projection", "no normalisation",
                                     "no saturation hedge", "no lag hedge", "paper network", "origin centring",
                                     "bias adapted", "0.6.0 law"}
    for settings in NNMRAC.ABLATIONS.values():
        make_controller("nn-mrac", model, settings)


def test_network_and_online_law_each_reject_the_sinusoid():
    """Measured 0.364 m with both (0.274 with 0.6.0's law); 0.535 without the trained network, 0.793
    without the online law."""
    full = _sine_hold_error({})
    assert full < 0.4
    assert _sine_hold_error(NNMRAC.ABLATIONS["no network"]) > 1.3 * full
    assert _sine_hold_error(NNMRAC.ABLATIONS["no online law"]) > 1.8 * full


def test_rest_penalty_projection_centring_and_fixed_bias_keep_the_margin():
    """At the holds of the real loop (0.304-0.317 s of delay margin with every ingredient): the paper's
    weights (no rest penalty) are unstable at every hold; without the projection the law's weights
    leave the rest unstable at 1 m (spectral radius 1.0039); with the hidden units centred at the
    origin, not on the rest line, 0.007 s at 10 m; with the output bias adapted, 0.008 s at 0 m.
    (The normaliser and the lag hedge, which kept margin under 0.6.0's law, no longer change the rest:
    the online law does not enter it; docs/controllers.md, NN-MRAC, "Ablations".)"""
    assert _hold(NNMRAC.ABLATIONS["paper network"], 0.0).spectral_radius > 1.0
    assert _hold({}, 10.0).delay_s > 0.3 and _hold({}, 0.0).delay_s > 0.3
    assert _hold(NNMRAC.ABLATIONS["no projection"], 1.0).spectral_radius > 1.0
    assert _hold(NNMRAC.ABLATIONS["origin centring"], 10.0).delay_s < 0.02
    assert _hold(NNMRAC.ABLATIONS["bias adapted"], 0.0).delay_s < 0.02


# --- holding depth on the nonlinear plant (docs/controllers.md, NN-MRAC, "Holding depth on the nonlinear plant") ---

SEQUENCE = [[10.0, 2.0], [70.0, 0.0], [130.0, 2.0], [190.0, 4.0], [250.0, 2.0]]  # scripts/long_missions.py's


def _hold_errors(settings=None):
    """The 300 s step sequence of scripts/long_missions.py on the nonlinear plant at hydrodynamics
    x0.7, x1, x1.3 (one batch): per scale, the largest |depth - command| (m) over the last 5 s of each
    hold, and the fin reversals per second."""
    from auv_sim.experiments.experiment import run_scenarios
    from auv_sim.experiments.missions import hold_error
    from auv_sim.experiments.scenario import load

    base = load("nn-mrac-step")
    runs = run_scenarios([base.with_changes(scenario={"duration_s": 300.0}, plant={"scale": {"hydrodynamic": s}},
                                            command={"kind": "sequence", "steps": SEQUENCE},
                                            controller={"settings": {**base.controller.settings, **(settings or {})}})
                          for s in (0.7, 1.0, 1.3)], with_margins=False)
    out = []
    for e in runs:
        assert e.status == "ok", e.error
        r = e.result
        out.append((hold_error(r["t"], r["z"], r["depth_cmd"], window_s=5.0), e.metrics.fin_reversals_per_s))
    return out


def test_robust_nn_mrac_holds_depth_on_the_nonlinear_plant_over_300_s():
    """Holds 0, 2 and 4 m to within 2 cm at the end of every 60 s hold at x0.7, x1 and x1.3, without
    chatter (measured 0.000 / 0.001 / 0.008 m, 0.22-0.36 reversals/s). 0.6.0's law (Gamma = 0.02,
    projection 0.05, origin centring, the bias adapted) fell into a +-0.5 m cycle after the steps:
    0.182 / 0.633 / 0.981 m (the "0.6.0 law" ablation, and the code before this test)."""
    for scale, (worst, reversals) in zip((0.7, 1.0, 1.3), _hold_errors()):
        assert worst <= 0.02 and reversals <= 0.5, (scale, worst, reversals)
