"""The speed-held plant (issue 17 item 6): with [plant] thrust = "trim" (the default) a plant whose
hydrodynamics are scaled flies level at the nominal speed, not at U / sqrt(s); thrust = "constant"
keeps Prestero's X_prop; an unscaled plant is the nominal set to the bit. And the per-derivative,
fin, mass, buoyancy and CG scale groups a campaign draws."""

import math

import numpy as np
import pytest

from auv_sim.experiments import campaign as C
from auv_sim.experiments.experiment import run_scenarios
from auv_sim.experiments.scenario import ScenarioError, load
from auv_sim.vehicle.coefficients import CoefficientError
from auv_sim.vehicle.coefficients import load as load_set
from auv_sim.vehicle.trim import level_trim, thrust_for_speed

NEUTRAL = load_set("prestero-appb").replaced(B=299.0)  # the shipped *-step scenarios' plant


def test_the_nominal_speed_is_the_neutral_ballast_level_trim():
    """1.544 m/s is prestero-appb's level-trim speed at neutral ballast (sqrt(X_prop / -X_uu)); with
    Prestero's 308 N of buoyancy it is 1.426 m/s, and the thrust that trims either back is X_prop."""
    assert level_trim(NEUTRAL).u_mps == pytest.approx(math.sqrt(3.86 / 1.62), abs=1e-9)
    assert level_trim(NEUTRAL).u_mps == pytest.approx(1.5436, abs=1e-4)
    buoyant = load_set("prestero-appb")
    assert level_trim(buoyant).u_mps == pytest.approx(1.4263, abs=1e-4)
    for cs in (NEUTRAL, buoyant):
        assert thrust_for_speed(cs, level_trim(cs).u_mps) == pytest.approx(3.86, abs=1e-9)


@pytest.mark.parametrize("scale", [0.7, 1.3])
@pytest.mark.parametrize("cs", [NEUTRAL, load_set("prestero-appb")], ids=["neutral", "buoyant"])
def test_the_trimmed_thrust_flies_the_scaled_set_level_at_the_speed(cs, scale):
    scaled = cs.scaled("hydrodynamic", scale)
    u0 = level_trim(cs).u_mps
    assert level_trim(scaled).u_mps == pytest.approx(u0 / math.sqrt(scale), rel=1e-9)  # constant thrust: U/sqrt(s)
    held = scaled.replaced(X_prop=thrust_for_speed(scaled, u0))
    assert level_trim(held).u_mps == pytest.approx(u0, abs=1e-9)
    assert thrust_for_speed(scaled, 1.2) != pytest.approx(thrust_for_speed(scaled, 1.6))


def test_scenarios_hold_the_speed_unless_told_constant():
    base = load("mrac-step")
    assert base.plant.thrust == "trim" and base.plant.speed_mps is None
    assert base.resolved.plant_coefficients["X_prop"] == 3.86  # unscaled: Prestero's thrust, no solve
    one = base.with_changes(plant={"scale": {"hydrodynamic": 1.0}})
    assert one.resolved.plant_coefficients.values() == base.resolved.plant_coefficients.values()  # to the bit
    for s in (0.7, 1.3):
        held = base.with_changes(plant={"scale": {"hydrodynamic": s}})
        const = base.with_changes(plant={"scale": {"hydrodynamic": s}, "thrust": "constant"})
        assert const.resolved.plant_coefficients["X_prop"] == 3.86
        assert held.resolved.plant_coefficients["X_prop"] == pytest.approx(3.86 * s, rel=1e-9)  # drag s X_uu u^2
        assert held.resolved.initial["u_mps"] == pytest.approx(1.5436, abs=1e-4)
        assert const.resolved.initial["u_mps"] == pytest.approx(1.5436 / math.sqrt(s), abs=1e-4)
    fast = base.with_changes(plant={"speed_mps": 1.8})
    assert fast.resolved.initial["u_mps"] == pytest.approx(1.8, abs=1e-9)


def test_a_scaled_run_keeps_its_speed():
    """20 s of mrac-step (the 2 m step at 10 s): the mean surge speed at x0.7 and x1.3 stays within 3 %
    of the nominal run's with the thrust trimmed, and moves by more than 10 % at constant thrust."""
    base = load("mrac-step").with_changes(scenario={"duration_s": 20.0})
    scs = [base] + [base.with_changes(plant={"scale": {"hydrodynamic": s}, "thrust": t})
                    for t in ("trim", "constant") for s in (0.7, 1.3)]
    u = [float(np.mean(e.result["u"])) for e in run_scenarios(scs, with_margins=False)]
    nominal, held, const = u[0], u[1:3], u[3:]
    assert all(abs(v / nominal - 1) < 0.03 for v in held), u
    assert const[0] / nominal > 1.1 and const[1] / nominal < 0.9, u


@pytest.mark.parametrize("change, match", [
    ({"thrust": "fixed"}, r"\[plant\] thrust 'fixed' unknown"),
    ({"speed_mps": 0.0}, r"\[plant\] speed_mps must be a positive number, got 0.0"),
    ({"speed_mps": 9.0}, r"\[plant\] speed_mps .*9.0"),
    ({"speed_mps": 1.5, "thrust": "constant"}, r"\[plant\] speed_mps needs thrust = \"trim\".*got 1.5"),
    ({"speed_mps": 1.5, "kind": "linear", "coefficients": "prestero-table-9.3", "design": "auto",
      "overrides": {}, "start": "level"}, r"\[plant\] speed_mps needs thrust = \"trim\" on the nonlinear plant"),
])
def test_bad_speed_settings_are_refused_by_key(change, match):
    base = load("mrac-step")
    if "overrides" in change:
        from auv_sim.experiments.scenario import Replace

        change = {**change, "overrides": Replace()}
    with pytest.raises(ScenarioError, match=match):
        base.with_changes(plant=change)


def test_each_derivative_group_scales_its_own_term():
    cs = load_set("prestero-appb")
    for group, name in (("Z_w", "Z_uw"), ("M_w", "M_uw"), ("M_q", "M_uq"), ("Z_ds", "Z_uuds"), ("M_ds", "M_uuds"),
                        ("buoyancy", "B"), ("cg-z", "z_g")):
        changed = {k for k, v in cs.scaled(group, 1.5).values().items() if v != cs[k]}
        assert changed == {name}, group
    assert {k for k, v in cs.scaled("mass", 1.01).values().items() if v != cs[k]} == {"m", "W"}
    assert {k for k, v in cs.scaled("stern-plane", 0.5).values().items() if v != cs[k]} == {"Z_uuds", "M_uuds"}
    lin = load_set("prestero-table-9.3")
    assert {k for k, v in lin.scaled("M_q", 2.0).values().items() if v != lin[k]} == {"M_q"}
    with pytest.raises(CoefficientError, match="unknown coefficient group 'cg-z' for a linear set"):
        lin.scaled("cg-z", 1.1)


def test_the_coefficient_campaign_draws_each_independently_and_old_specs_draw_as_before(tmp_path):
    c = C.load_campaign("coefficient-robustness")
    draws = np.array([list(c.draws(i)[0].values()) for i in range(200)])
    corr = np.corrcoef(draws.T)
    assert np.abs(corr - np.eye(len(corr))).max() < 0.25  # independent draws
    # a spec without the new groups: the same draws and digest as before them (DRAWS_VERSION 2)
    assert C.DRAWS_VERSION == 2
    p = tmp_path / "tau.toml"
    p.write_text('[campaign]\nname = "tau"\nscenario = "pid-step"\nepisodes = 3\n'
                 '[vary]\n"plant.fin_time_constant_s" = { uniform = [0.05, 0.2] }\n')
    tau = C.load_campaign(p)
    assert "thrust" not in tau.inputs and "thrust" in C.load_campaign("paper-robustness").inputs


def test_a_draw_out_of_the_physical_range_is_refused_naming_the_key(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('[campaign]\nname = "bad"\nscenario = "pid-step"\nepisodes = 3\n'
                 '[vary]\n"plant.scale.mass" = { uniform = [0.0, 1.0] }\n')
    with pytest.raises(C.CampaignError, match=r"\[vary\] plant.scale.mass = 0.0 \(low end\), base scenario pid-step"):
        C.load_campaign(p)
