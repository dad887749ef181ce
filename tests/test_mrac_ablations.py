"""MRAC's ingredients, each removed by its ABLATIONS setting (controllers/mrac.py): every benefit
docs/controllers.md ("Ablations", "The projected default") claims for one disappears without it.
Cheap runs: the linear plant, or a 40 s nonlinear step. The projected law's independence of the depth
datum is checked here too."""

import numpy as np
import pytest
from auv_sim.controllers import make_controller
from auv_sim.controllers.mrac import ABLATIONS, MRAC

from auv_sim.experiments.closed_loop import ClosedLoopDiverged, run_closed_loop
from auv_sim.experiments.signals import DepthCommand
from auv_sim.vehicle import linear
from auv_sim.vehicle.linear_plant import LinearPlant

NOMINAL = linear.from_coefficients("prestero-table-9.3")
PLUS30 = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": 1.3})


def test_every_ingredient_has_one_removing_setting():
    assert MRAC.ABLATIONS is ABLATIONS
    assert set(ABLATIONS) == {"gain-law", "bias", "feed-forward", "hedge", "projection", "normalisation", "leak"}
    for off in ABLATIONS.values():  # each is a valid setting of the bounded variant
        make_controller("mrac", NOMINAL, {"variant": "bounded", "bias_gain": 0.2, **off})


def _fin_history(settings, offset_m, duration_s=30.0):
    """The fin commands of MRAC on the linear plant at +30 % for a 2 m step at 2 s, with every depth
    (measured, commanded, the reference model's) moved by ``offset_m``: a datum the law must not see."""
    c = make_controller("mrac", NOMINAL, settings)
    v = c.state_vector()
    v[6 + 2] = offset_m  # the reference model at rest at the offset datum
    c.load_state_vector(v)
    plant = LinearPlant(PLUS30)
    n_sub = round(c.period_s / plant.timestep_s)
    out = []
    for k in range(round(duration_s / c.period_s)):
        t = k * c.period_s
        x = plant.x.copy()
        x[2] += offset_m
        u = c.control(t, x, offset_m + (2.0 if t >= 2.0 else 0.0))
        out.append(u)
        plant.step(u, n_sub)
    return np.array(out)


@pytest.mark.parametrize("settings", [{}, {"bias_gain": 0.2, "saturation": "hedge"}])
def test_projected_law_does_not_depend_on_the_depth_datum(settings):
    """The same step from 0 m and from a 4 m datum: the same fin history (rounding only). The bounded
    variant's feed-forward K_u,i u_m and its normaliser's u_m^2 make it differ: the test can fail."""
    same = np.abs(_fin_history(settings, 0.0) - _fin_history(settings, 4.0)).max()
    bounded = {"variant": "bounded", **settings}
    other = np.abs(_fin_history(bounded, 0.0) - _fin_history(bounded, 4.0)).max()
    print(f"projected: {same:.1e} rad, bounded: {other:.1e} rad")
    assert same < 1e-9
    assert other > 1e-3


def _linear(settings, plant=PLUS30, duration_s=20.0):
    c = make_controller("mrac", NOMINAL, settings)
    return c, run_closed_loop(LinearPlant(plant), c, DepthCommand(), duration_s)


def test_gamma_projection_keeps_the_gains_in_the_ellipsoid_and_removing_it_does_not():
    """Gains that would leave it (no lag hedge, a fast law): with the projection they stay within
    sum (K_x,i / h)^2 <= 1 inside the design box h at every step; without it they leave it."""
    fast = {"actuator_hedge": False, "alpha": 5.0, "bias_gain": 0.2}
    for off, inside in (({}, True), (ABLATIONS["projection"], False)):
        c = make_controller("mrac", NOMINAL, {**fast, **off})
        w = 1.0 / make_controller("mrac", NOMINAL, fast).gain_box ** 2
        plant = LinearPlant(PLUS30)
        worst = 0.0
        try:
            for k in range(1000):
                u = c.control(k * c.period_s, plant.x.copy(), 2.0)
                worst = max(worst, float(c.Kx_i @ (w * c.Kx_i)))
                plant.step(u, 2)
        except FloatingPointError:
            worst = np.inf
        print(off, f"max theta' W theta = {worst:.3f}")
        assert (worst <= 1.0 + 1e-12) == inside


def test_lag_hedge_is_what_lets_the_law_track_its_reference():
    """Nominal linear plant, the projected law at alpha = 5: within 1 cm of its reference model with
    the hedge; without it (the projection keeps the gains bounded, so it no longer departs as the
    unprojected law did) at least 3x that (measured 2.7 against 0.70 cm)."""
    _, r = _linear({}, NOMINAL, 30.0)
    with_hedge = np.abs(r["z"] - r["ctrl_ref"]).max()
    try:
        _, r = _linear(ABLATIONS["hedge"], NOMINAL, 30.0)
        without = np.abs(r["z"] - r["ctrl_ref"]).max()
    except ClosedLoopDiverged:
        without = np.inf
    print(f"max |z - z_m|: hedge {with_hedge:.4f} m, none {without:.4f} m")
    assert with_hedge < 0.01 and without > 3 * with_hedge


def test_gain_law_is_what_tracks_the_plus_30_percent_linear_plant():
    """The gain law's one measured benefit (docs/controllers.md, "Ablations": on the nonlinear plant
    it adds nothing measurable): on the linear plant at +30 % it halves the tracking error."""
    _, r = _linear({})
    adaptive = np.abs(r["z"] - r["ctrl_ref"]).max()
    _, r = _linear(ABLATIONS["gain-law"])
    fixed = np.abs(r["z"] - r["ctrl_ref"]).max()
    print(f"max |z - z_m| +30 %: adaptive {adaptive:.4f} m, gain law removed {fixed:.4f} m")
    assert adaptive < 0.5 * fixed


# -- the bounded variant (0.4.0's default, scenario mrac-bounded-step): what each of its ingredients does

def _bounded_scenario(off=None, **changes):
    from auv_sim.experiments.scenario import load

    sc = load("mrac-bounded-step")
    return sc.with_changes(controller={"settings": off}, **changes) if off else sc.with_changes(**changes)


def _hold(off, depth_m):
    from auv_sim.controllers.sampled_loop import hold_margins

    from auv_sim.experiments.experiment import build_controller, design_model
    from auv_sim.vehicle.actuator import FinConfig

    sc = _bounded_scenario(off)
    model = design_model(sc)
    ctrl, _ = build_controller(sc, model)
    return hold_margins(ctrl, model, depth_m, fin=FinConfig(limit_rad=model.fin_limit_rad), dt_s=0.01)[0]


def _sine_hold(off):
    from auv_sim.experiments.experiment import run_scenario
    from auv_sim.experiments.scenario import Replace

    sc = _bounded_scenario(off, scenario={"duration_s": 60.0}, command=Replace({"kind": "step", "size_m": 0.0,
                                                                               "time_s": 0.0}),
                           disturbance={"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"})
    return run_scenario(sc, with_margins=False).metrics


def test_bounded_bias_is_all_the_sinusoid_rejection_at_a_hold_and_its_gain_law_adds_nothing():
    """Nonlinear plant, the paper's sinusoid at a 0 m hold, 60 s: the bias takes the RMS error from
    0.39 to 0.029 m; removing the gain law changes it by less than 1 %."""
    default = _sine_hold(None).rms_cmd_error_m
    no_bias = _sine_hold(ABLATIONS["bias"]).rms_cmd_error_m
    no_law = _sine_hold(ABLATIONS["gain-law"]).rms_cmd_error_m
    print(f"RMS error: default {default:.4f}, no bias {no_bias:.4f}, no gain law {no_law:.4f} m")
    assert default < 0.2 * no_bias
    assert abs(no_law - default) < 0.01 * default


def test_bounded_feed_forward_is_what_makes_the_first_nonlinear_step():
    """Nonlinear 2 m step, 40 s: the peak error against the reference model is 0.20 m with the
    feed-forward and 0.73 m without."""
    from auv_sim.experiments.experiment import run_scenario

    with_ff = run_scenario(_bounded_scenario(None), with_margins=False).metrics.max_ref_error_m
    without = run_scenario(_bounded_scenario(ABLATIONS["feed-forward"]), with_margins=False).metrics.max_ref_error_m
    print(f"peak |z - z_m|: feed-forward {with_ff:.3f} m, none {without:.3f} m")
    assert with_ff < 0.5 * without


def test_bounded_hold_margins_owe_to_hedge_leak_and_normaliser():
    """The real loop at rest (design model): without the lag hedge the 0 m hold is unstable; without
    the leak the 3 m hold keeps under half its delay margin; without the normaliser the 10 m hold is
    unstable (the normaliser's u_m^2 is what slows the law at depth: the datum dependence)."""
    assert _hold(None, 0.0).spectral_radius < 1.0
    assert _hold(ABLATIONS["hedge"], 0.0).spectral_radius >= 1.0
    dm3 = _hold(None, 3.0).delay_s
    assert _hold(ABLATIONS["leak"], 3.0).delay_s < 0.5 * dm3
    assert _hold(None, 10.0).spectral_radius < 1.0
    assert _hold(ABLATIONS["normalisation"], 10.0).spectral_radius >= 1.0


def test_shipped_default_keeps_a_tenth_of_a_second_of_real_delay_margin_at_every_hold():
    """Issue 17's target for the shipped mrac-step (variant "projected"): the real sampled loop at
    rest on the design model keeps >= 0.1 s of delay margin at 0, 1, 3 and 10 m holds, the same at
    each (no datum); 0.4.0's settings (mrac-bounded-step) keep 0.012-0.015 s."""
    from auv_sim.experiments.scenario import load

    settings = dict(load("mrac-step").controller.settings)
    new = [_hold_of(settings, h).delay_s for h in (0.0, 1.0, 3.0, 10.0)]
    old = [_hold(None, h).delay_s for h in (0.0, 1.0, 3.0, 10.0)]
    print("projected", [round(v, 4) for v in new], "bounded", [round(v, 4) for v in old])
    assert min(new) >= 0.1 and max(new) - min(new) < 1e-6
    assert max(old) < 0.02


def _hold_of(settings, depth_m):
    from auv_sim.controllers.sampled_loop import hold_margins

    from auv_sim.experiments.experiment import design_model
    from auv_sim.experiments.scenario import load
    from auv_sim.vehicle.actuator import FinConfig

    model = design_model(load("mrac-step"))
    ctrl = make_controller("mrac", model, settings)
    return hold_margins(ctrl, model, depth_m, fin=FinConfig(limit_rad=model.fin_limit_rad), dt_s=0.01)[0]


def _projected_sine_hold(off):
    from auv_sim.experiments.experiment import run_scenario
    from auv_sim.experiments.scenario import Replace, load

    sc = load("mrac-step")
    if off:
        sc = sc.with_changes(controller={"settings": off})
    sc = sc.with_changes(scenario={"duration_s": 60.0}, command=Replace({"kind": "step", "size_m": 0.0, "time_s": 0.0}),
                         disturbance={"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"})
    return run_scenario(sc, with_margins=False).metrics.rms_cmd_error_m


def test_projected_default_sinusoid_owes_to_bias_and_gain_law_and_its_margin_to_the_hedge():
    """mrac-step, the paper's sinusoid at a 0 m hold on the nonlinear plant, 60 s: RMS error 0.21 m;
    0.38 m without the bias, 0.25 m without the gain law. At rest the lag hedge keeps 0.121 s of
    real delay margin; without it 0.060 s."""
    from auv_sim.experiments.scenario import load

    default, no_bias = _projected_sine_hold(None), _projected_sine_hold(ABLATIONS["bias"])
    no_law = _projected_sine_hold(ABLATIONS["gain-law"])
    print(f"RMS error: default {default:.4f}, no bias {no_bias:.4f}, no gain law {no_law:.4f} m")
    assert default < 0.7 * no_bias and default < 0.95 * no_law
    settings = dict(load("mrac-step").controller.settings)
    assert _hold_of(settings, 0.0).delay_s >= 0.1 > _hold_of({**settings, **ABLATIONS["hedge"]}, 0.0).delay_s
