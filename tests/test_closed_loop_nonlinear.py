"""CI settling tests on the nonlinear MuJoCo plant (neutral ballast, see docs/results.md).

Bounds are derived from each controller's design, not tuned to pass: the same controller and
scenario on its linear design model gives the design figures (for MRAC and NN-MRAC these are the
reference model's), and the nonlinear plant, which adds surge dynamics, quadratic drag and
roll/yaw coupling, may take up to SETTLE_FACTOR x the design's 2 % settling time plus SETTLE_PAD_S,
and exceed the design's overshoot by OVERSHOOT_PAD_PCT points. For the sinusoid the band is
SINE_FACTOR x the linear design's late error plus SINE_PAD_M.
"""

import numpy as np
import pytest

from auv_sim.experiments import scenario as S
from auv_sim.experiments.experiment import run_scenario

SETTLE_FACTOR, SETTLE_PAD_S, OVERSHOOT_PAD_PCT = 2.0, 2.0, 10.0
SINE_FACTOR, SINE_PAD_M = 1.5, 0.05
# The design-bound tests run on the variants that meet them: MRAC on 0.4.0's law (mrac-bounded-step),
# NN-MRAC on the paper's (nn-mrac-paper-step). The defaults keep their real delay margin and give these
# up (docs/controllers.md: MRAC "The projected default", NN-MRAC "The rest point"); the projected MRAC
# is held to its measured figures below.
CONTROLLERS = ["mrac-bounded", "nn-mrac-paper", "pid", "lqr"]
SINE = {"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 0.4, "sine_where": "fin"}


def linear_design_twin(sc):
    """The scenario on the linear plant of the controller's own design model."""
    design = sc.plant.design if sc.plant.design != "auto" else sc.plant.coefficients
    return sc.with_changes(plant={"kind": "linear", "coefficients": design, "design": design,
                                  "overrides": {}, "scale": {}, "start": "level"})


def late_error(exp, after_s):
    r = exp.result
    late = r["t"] >= after_s
    return float(np.max(np.abs(r["depth_cmd"][late] - r["z"][late])))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_nominal_step_settles_within_design_bound(name):
    sc = S.load(f"{name}-step")
    design = run_scenario(linear_design_twin(sc)).metrics
    exp = run_scenario(sc)
    assert not exp.error, exp.error
    m = exp.metrics
    bound = SETTLE_FACTOR * design.settling_time_s + SETTLE_PAD_S
    print(f"{name}: settle {m.settling_time_s:.2f} s (design {design.settling_time_s:.2f} s, bound {bound:.2f} s), "
          f"overshoot {m.overshoot_pct:.2f} % (design {design.overshoot_pct:.2f} %)")
    assert m.settling_time_s <= bound
    assert m.overshoot_pct <= design.overshoot_pct + OVERSHOOT_PAD_PCT


@pytest.mark.parametrize("name", CONTROLLERS)
def test_plus_30_percent_still_settles(name):
    sc = S.load(f"{name}-step")
    design = run_scenario(linear_design_twin(sc)).metrics
    # at Prestero's constant thrust (1.35 m/s), the plant this bound was set on; with the speed held
    # (the default since issue 17 item 6) PID settles in 20.7 s, beyond it: docs/results.md
    exp = run_scenario(sc.with_changes(plant={"scale": {"hydrodynamic": 1.3}, "thrust": "constant"}))
    assert not exp.error, exp.error
    print(f"{name} +30 %: settle {exp.metrics.settling_time_s:.2f} s")
    assert exp.metrics.settling_time_s <= SETTLE_FACTOR * design.settling_time_s + SETTLE_PAD_S


@pytest.mark.parametrize("name", CONTROLLERS)
def test_sinusoid_stays_within_error_band(name):
    sc = S.load(f"{name}-step").with_changes(disturbance=SINE)
    after = sc.command.step_time_s + 15.0
    band = SINE_FACTOR * late_error(run_scenario(linear_design_twin(sc)), after) + SINE_PAD_M
    exp = run_scenario(sc)
    assert not exp.error, exp.error
    err = late_error(exp, after)
    print(f"{name} sinusoid: late max error {err:.3f} m, band {band:.3f} m")
    assert err <= band


def test_published_buoyancy_leaves_no_rise_authority():
    """With Prestero's B = 308 N the trim stern plane is within 10 % of its limit (docs/results.md)."""
    from auv_sim.vehicle import coefficients as C
    from auv_sim.vehicle.trim import level_trim

    cs = C.load()
    t = level_trim(cs)
    assert abs(t.fin_rad) > 0.9 * cs.fin_limit_rad


@pytest.mark.parametrize("name, frozen", [
    ("mrac-bounded", {"alpha": 1e-12, "beta": 1e-12, "bias_gain": 0.0, "feedforward": 0.0}),
    ("nn-mrac-paper", {"gamma": 1e-12}),
])
def test_adaptation_rejects_the_sinusoid_where_frozen_gains_do_not(name, frozen):
    """The paper's sinusoid on the nonlinear plant for 120 s: the adaptive controller's late error
    (after 30 s) is under half that of the same controller with its adaptation removed (MRAC
    measured 0.024 against 0.60 m; NN-MRAC's trained network alone leaves the envelope). Checked by
    hand to fail with the adaptation's sign flipped (MRAC: it leaves the envelope at 18.6 s).
    (The band test above cannot tell: its band comes from the same controller's linear twin.)"""
    sc = S.load(f"{name}-step").with_changes(disturbance=SINE, scenario={"duration_s": 120.0})
    adaptive = run_scenario(sc)
    assert adaptive.status == "ok", adaptive.error
    fixed = run_scenario(sc.with_changes(controller={"settings": frozen}))
    err = late_error(adaptive, 30.0)
    if fixed.status == "ok":
        assert err < 0.5 * late_error(fixed, 30.0)
    else:
        assert fixed.status in ("left-envelope", "diverged", "broached")


def test_projected_mrac_default_holds_its_measured_figures():
    """The shipped mrac-step (variant "projected") against its own measured figures, not a design
    bound (it misses the design bounds above: docs/controllers.md, "What is left"), each padded by
    about 20 % so that a further regression fails: nominal step 29.6 s / 31.5 % (bound 36 s / 38 %);
    the sinusoid over 120 s, late error 0.50 m against 0.60 m with the adaptation removed (bound
    0.9 x); +30 % (at constant thrust, as the study poses it) stays within its envelope with 32.5 % overshoot
    (bound 39 %)."""
    sc = S.load("mrac-step")
    m = run_scenario(sc).metrics
    print(f"projected: settle {m.settling_time_s:.2f} s, overshoot {m.overshoot_pct:.2f} %")
    assert m.settling_time_s <= 36.0 and m.overshoot_pct <= 38.0
    plus30 = run_scenario(sc.with_changes(plant={"scale": {"hydrodynamic": 1.3}, "thrust": "constant"}))
    assert plus30.status == "ok" and plus30.metrics.overshoot_pct <= 39.0
    sine = sc.with_changes(disturbance=SINE, scenario={"duration_s": 120.0})
    adaptive = run_scenario(sine)
    fixed = run_scenario(sine.with_changes(controller={"settings": {"alpha": 0.0, "bias_gain": 0.0}}))
    err, err_fixed = late_error(adaptive, 30.0), late_error(fixed, 30.0)
    print(f"projected sinusoid: late error {err:.3f} m, adaptation removed {err_fixed:.3f} m")
    assert adaptive.status == "ok" and err < 0.9 * err_fixed
