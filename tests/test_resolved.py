"""A scenario is typed, frozen and resolved once: the coefficient sets, the design model's
linearisation, the heading-hold design and the reference model are computed once per distinct
scenario on every path (load -> with_changes -> run_scenario, ``auv-sim run``, ``load_campaign``, a
campaign's episodes), counted here by a profiler hook on the functions that do the work (it sees
every call, however the function was imported)."""

import dataclasses
import sys
from collections import Counter
from contextlib import contextmanager

import pytest

from auv_sim.controllers import reference_model as R
from auv_sim.experiments import campaign as C
from auv_sim.experiments import campaign_run as CR
from auv_sim.experiments.experiment import run_scenario
from auv_sim.experiments.scenario import ScenarioError, load
from auv_sim.vehicle import coefficients, heading, linear, trim

WORK = {
    coefficients.resolve.__code__: "sets",         # a set resolved from its name or path
    linear.from_coefficients.__code__: "linearisations",
    heading.design.__code__: "heading designs",
    R.ReferenceSettings.build.__code__: "reference builds",
    trim.level_trim.__code__: "trims",
}


@contextmanager
def counted():
    """Count the calls of the functions in WORK while the block runs (a set passed to
    ``coefficients.resolve`` is already resolved: not counted)."""
    n = Counter()

    def hook(frame, event, arg):
        if event == "call" and frame.f_code in WORK:
            if frame.f_code is coefficients.resolve.__code__ and isinstance(frame.f_locals["spec"],
                                                                              coefficients.CoefficientSet):
                return
            n[WORK[frame.f_code]] += 1

    sys.setprofile(hook)
    try:
        yield n
    finally:
        sys.setprofile(None)


def test_load_change_run_resolves_each_part_once():
    """mrac-step names one set (prestero-appb: the plant's, with overrides B = 299, and the design's),
    so load resolves one set, linearises the design set once and designs the heading hold once;
    with_changes(duration) changes nothing they depend on, so it reuses them; the run then designs
    the controller once (MRAC's reference model, which the run also logs against: one build) and
    trims the plant once. Before the typed scenario (0.4.0): 6 set resolutions, 3 linearisations,
    3 heading designs, 2 reference builds."""
    with counted() as n:
        sc = load("mrac-step").with_changes(scenario={"duration_s": 11.0})
        exp = run_scenario(sc, with_margins=False)
    assert exp.status == "ok"
    assert n == {"sets": 1, "linearisations": 1, "heading designs": 1, "reference builds": 1, "trims": 1}, n


def test_a_plant_change_redoes_only_what_depends_on_the_plant():
    """Scaling the hydrodynamics changes the plant's set, so its heading hold and trim, not the design
    (made on the set without the scale), nor the controller designed on it."""
    base = load("pid-step").with_changes(scenario={"duration_s": 11.0})
    run_scenario(base, with_margins=False)
    with counted() as n:
        run_scenario(base.with_changes(plant={"scale": {"hydrodynamic": 1.3}}), with_margins=False)
    assert n == {"heading designs": 1, "trims": 1}, n
    with counted() as n:  # another controller on the same plant: the design is done, the controller is new
        run_scenario(base.with_changes(controller={"settings": {"omega_depth": 0.3}}), with_margins=False)
    assert n == {"reference builds": 1}, n


def test_the_cli_run_resolves_each_part_once(tmp_path, capsys):
    """auv-sim run with --set and --duration: load, with_changes, run; one of each, as above (PID: its
    reference model is built for the log). Before (0.4.0): 6, 3, 3 and 1."""
    from auv_sim.cli import main

    with counted() as n:
        rc = main(["-q", "run", "pid-step", "--set", "controller.settings.omega_depth=0.3", "--duration", "11",
                   "--no-record", "--out", str(tmp_path)])
    assert rc == 0, capsys.readouterr().err
    assert n == {"sets": 1, "linearisations": 1, "heading designs": 1, "reference builds": 1, "trims": 1}, n


def test_load_campaign_resolves_each_base_once():
    """paper-robustness: 4 base scenarios (its grid), each checked alone and at both ends of its
    +-30 % hydrodynamic draw. Each base: one named set and one design linearisation (the draw scales
    the plant only), three heading holds (the nominal plant and the two ends) and one controller
    design (the draw cannot change it). Before the typed scenario (0.4.0): 36 set resolutions, 20
    linearisations, 16 heading designs, 6 reference builds."""
    C._base_cached.cache_clear()  # the bases as a fresh process sees them
    with counted() as n:
        c = C.load_campaign("paper-robustness")
    assert len(c.bases) == 4
    assert n == {"sets": 4, "linearisations": 4, "heading designs": 12, "reference builds": 4}, n


def test_campaign_episodes_reuse_their_base_design(tmp_path):
    """An episode of a drawn plant scale builds on its (cached) base scenario: it designs its heading
    hold and trims its plant, and reuses the base's sets, design model and controller design."""
    p = tmp_path / "c.toml"
    p.write_text('[campaign]\nname = "reuse"\nscenario = "pid-step"\nepisodes = 3\nduration_s = 11.0\n'
                 '[vary]\n"plant.scale.hydrodynamic" = { uniform = [0.8, 1.2] }\n')
    c = C.load_campaign(p)
    with counted() as n:
        rows = CR._run_chunk(c, [(0, i) for i in range(3)])
    assert [r["status"] for r in rows] == ["not-settled"] * 3  # 1 s after the step: ran to the end
    assert n == {"heading designs": 3, "trims": 3}, n


def test_reuse_tells_values_of_other_types_apart():
    """A change to a setting of equal value but another type (1 for True) is a new controller, which
    refuses it, not the old design reused (``==`` would call them equal)."""
    base = load("pid-step").with_changes(controller={"settings": {"integral": True}})
    base.resolved.controller()
    with pytest.raises(ScenarioError, match=r"\[controller\] pid: setting 'integral' must be true or false, got 1"):
        base.with_changes(controller={"settings": {"integral": 1}}).resolved.controller()


def test_a_scenario_is_typed_and_read_only():
    sc = load("mrac-step")
    assert (sc.plant.kind, sc.plant.coefficients, sc.controller.name, sc.envelope.max_pitch_deg) == \
           ("nonlinear", "prestero-appb", "mrac", 60.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.plant.kind = "linear"
    for table in (sc.controller.settings, sc.plant.overrides, sc.raw["plant"]):
        with pytest.raises(TypeError, match="read-only"):
            table["B"] = 1.0
    assert sc.resolved.envelope == sc.envelope.engine()
    again = sc.with_changes(scenario={"seed": 3})
    assert again.resolved.design_model is sc.resolved.design_model and again.seed == 3


def test_runs_get_their_own_controller_and_plant():
    """The controller is designed once and copied for each run: two runs share no state."""
    sc = load("mrac-step").with_changes(scenario={"duration_s": 11.0})
    a, b = sc.resolved.controller(), sc.resolved.controller()
    assert a is not b and a.loop is not b.loop and a.model is b.model
    first, second = run_scenario(sc, with_margins=False), run_scenario(sc, with_margins=False)
    assert (first.result["fin"] == second.result["fin"]).all()


@pytest.mark.parametrize("name", ["pid", "lqr", "mrac", "nn-mrac", "nn-mrac-offline"])
def test_a_copied_controller_runs_as_one_built_afresh(name):
    """Each run's controller is a deep copy of the one designed (Resolved.controller): it must run bit
    for bit as one built afresh on the same model does (a copy would not, were a controller to alias
    its arrays or hold native handles into them)."""
    from auv_sim.experiments.closed_loop import run_closed_loop
    from auv_sim.experiments.resolved import design_controller

    sc = load(f"{name}-step").with_changes(scenario={"duration_s": 12.0}, disturbance={"noise_depth_m": 0.02})
    r = sc.resolved
    runs = []
    for ctrl in (r.controller(), design_controller(sc, r.design_model, sc.where)[0]):
        with r.plant() as plant:
            runs.append(run_closed_loop(plant, ctrl, sc.command, sc.duration_s, disturbances=sc.disturbance,
                                        reference=r.reference, initial=r.initial, envelope=r.envelope,
                                        start_depth_m=r.start_depth_m))
    copied, fresh = runs
    for key in ("z", "theta", "fin_cmd", "depth_ref"):
        assert (copied[key] == fresh[key]).all(), key
    assert copied.telemetry.keys() == fresh.telemetry.keys()
    for key in copied.telemetry:
        assert (copied.telemetry[key] == fresh.telemetry[key]).all(), key
