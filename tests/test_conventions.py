"""docs/metrics.md's conventions, one of each: ``depth_m`` is NED depth and ``depth_change_m`` depth -
start depth (closed- and open-loop CSV, recording, suite); every error is depth - target; the
recording's depth plot draws -depth, so a dive goes down; JSON figures carry 6 significant digits;
and every metric, column, key and series has a glossary entry."""

import csv
import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from auv_sim import suite
from auv_sim.common.step_response import StepMetrics
from auv_sim.experiments import metrics
from auv_sim.experiments.closed_loop import RunResult
from auv_sim.experiments.experiment import run_scenario
from auv_sim.experiments.outputs import CSV_COLUMNS, run_record, write_csv
from auv_sim.experiments.recording import ROOT, blueprint, scalar_series
from auv_sim.experiments.scenario import load
from auv_sim.vehicle import openloop
from auv_sim.vehicle.plant import RemusPlant

DOCS = Path(__file__).resolve().parents[1] / "docs"
GLOSSARY = (DOCS / "metrics.md").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def exp():
    """MRAC on the nonlinear plant from 15 m, through its 2 m step at 10 s (so a dive), to 20 s."""
    return run_scenario(load("mrac-step").with_changes(scenario={"duration_s": 20.0}))


def documented(name: str, text: str = GLOSSARY) -> bool:
    return f"`{name}`" in text


def test_every_metric_has_a_glossary_entry():
    """A new field of RunMetrics or StepMetrics without an entry in docs/metrics.md fails here."""
    names = [f.name for f in dataclasses.fields(metrics.RunMetrics)] + [f.name for f in dataclasses.fields(StepMetrics)]
    missing = [n for n in names if not documented(n)]
    assert not missing, f"docs/metrics.md has no entry for {missing}"


def test_every_column_key_and_series_has_a_glossary_entry(exp):
    record = run_record(exp)
    names = ([h for h, _, _ in CSV_COLUMNS] + list(openloop.CSV_HEADER) + list(record)
             + list(exp.metrics.as_json())
             + [k for k in scalar_series(exp.result) if not k.startswith("controller/")])
    missing = [n for n in names if not documented(n)]
    assert not missing, f"docs/metrics.md has no entry for {missing}"
    obs = suite.load("remus", "depth_step").reset().observation
    missing = [k for k in obs if not documented(k, (DOCS / "suite.md").read_text(encoding="utf-8"))]
    assert not missing, f"docs/suite.md has no entry for the observations {missing}"


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_the_closed_loop_csv_names_both_depths(exp, tmp_path):
    """depth_m (and every depth_* column) is NED depth, depth_change_m the run's depth change."""
    res = exp.result
    write_csv(tmp_path / "run.csv", res)
    c = read_csv(tmp_path / "run.csv")
    assert res.start_depth_m == 15.0
    np.testing.assert_allclose(c["depth_change_m"], res["z"], atol=1e-8)
    np.testing.assert_allclose(c["depth_m"], res["z"] + 15.0, rtol=1e-8)
    np.testing.assert_allclose(c["depth_command_m"], res["depth_cmd"] + 15.0, rtol=1e-8)
    np.testing.assert_allclose(c["depth_reference_m"], res["depth_ref"] + 15.0, rtol=1e-8)
    assert c["depth_m"][0] == pytest.approx(15.0) and c["depth_command_m"][-1] == pytest.approx(17.0)


def test_the_openloop_csv_names_the_same_two_depths(tmp_path):
    """From 10 m with the stern plane at +5 deg (dives): depth_m starts at 10 and grows; depth_change_m
    is the same less 10."""
    with RemusPlant() as p:
        h = openloop.run_openloop(p, [(0.0, math.radians(5.0))], 3.0, depth_m=10.0)
    c = read_csv(h.to_csv(tmp_path / "o.csv"))
    assert c["depth_m"][0] == 10.0 and c["depth_change_m"][0] == 0.0
    np.testing.assert_allclose(c["depth_change_m"], c["depth_m"] - 10.0, atol=1e-7)
    assert c["depth_m"][-1] > 10.0


def synthetic(z, cmd, ref) -> RunResult:
    """A RunResult of depth changes z, command and reference (m) at 100 Hz, everything else zero."""
    n = len(z)
    sig = {k: np.zeros(n) for k in ("x", "y", "phi", "theta", "psi", "u", "w", "q", "fin_cmd", "fin",
                                    "controller_cmd", "ctrl_ref", "rpm")}
    sig.update(t=np.arange(n) * 0.01, z=np.asarray(z, float), depth_cmd=np.asarray(cmd, float),
               depth_ref=np.asarray(ref, float))
    return RunResult(sig, {}, np.tile([1.0, 0, 0, 0], (n, 1)), 0.2, 15.0)


def test_every_error_is_depth_minus_target():
    """0.5 m too deep against the command and 0.25 m against the reference: both recorded errors are
    positive, and the unsigned metrics are the same for the mirror image (0.5 m too shallow)."""
    n = 200
    res = synthetic(np.full(n, 2.5), np.full(n, 2.0), np.full(n, 2.25))
    s = scalar_series(res)
    np.testing.assert_allclose(s["error/command_m"], 0.5)
    np.testing.assert_allclose(s["error/reference_m"], 0.25)
    args = (np.zeros(n), 0.2, np.zeros(n))
    t = res["t"]
    deep = metrics.compute(t, np.full(n, 2.5), np.full(n, 2.0), np.full(n, 2.25), *args, step_m=0.0)
    shallow = metrics.compute(t, np.full(n, 1.5), np.full(n, 2.0), np.full(n, 1.75), *args, step_m=0.0)
    for name in ("steady_state_error_m", "iae_m_s", "ise_m2_s", "rms_ref_error_m", "max_ref_error_m",
                 "rms_cmd_error_m"):
        assert getattr(deep, name) == getattr(shallow, name) > 0, name
    assert deep.rms_cmd_error_m == pytest.approx(0.5) and deep.max_ref_error_m == 0.25


def test_the_suite_names_both_depths_and_the_same_error_sign():
    """Two seconds of full dive before the command changes at 10 s: the vehicle is deeper than its
    command (still 0 m below the start), so depth_error_m > 0; depth_m is 15 m more than depth_change_m."""
    env = suite.load("remus", "depth_step")
    ts = env.reset()
    for _ in range(100):
        ts = env.step(env.action_spec().maximum)
    o = {k: float(v) for k, v in ts.observation.items()}
    assert o["depth_change_m"] > 0.05 and o["depth_change_command_m"] == 0.0
    assert o["depth_error_m"] == o["depth_change_m"] - o["depth_change_command_m"] > 0
    assert o["depth_m"] == pytest.approx(o["depth_change_m"] + 15.0, abs=1e-12)
    assert o["depth_command_m"] == 15.0


def test_the_depth_plot_draws_a_dive_going_down(exp):
    """Rerun cannot invert a plot axis, so the depth view plots elevation = -NED depth: over the 2 m
    dive the plotted line falls by 2 m, while depth/actual_m (the data) keeps NED depth."""
    view = blueprint().root_container.contents[0].contents[0]
    assert str(view.origin) == f"{ROOT}/elevation" and "up is shallower" in str(view.name)
    s = scalar_series(exp.result)
    plotted = [k for k in s if k.startswith("elevation/")]
    assert plotted == ["elevation/actual_m", "elevation/reference_m", "elevation/command_m",
                       "elevation/controller_reference_m"]
    for k in plotted:
        np.testing.assert_array_equal(s[k], -s["depth/" + k.split("/", 1)[1]])
    line = s["elevation/actual_m"]
    assert line[0] == pytest.approx(-15.0) and line[-1] < -16.5  # down the screen as it dives
    assert s["depth/actual_m"][-1] > 16.5 and s["depth_change_m"][-1] > 1.5


def test_json_figures_carry_six_significant_digits(exp):
    """11.380000000000711 is written 11.38; every metric of a run's JSON is its exact value to 6
    significant digits (the exact one stays in memory); rounding twice changes nothing, so a study
    run reused from its JSON reports what it reported when fresh."""
    assert metrics.significant(11.380000000000711) == 11.38 and metrics.significant(math.inf) is None
    noisy = metrics.RunMetrics(*([11.380000000000711] * len(dataclasses.fields(metrics.RunMetrics))))
    text = json.dumps(noisy.as_json())
    assert "11.38," in text and "11.3800000" not in text
    rec = json.loads(json.dumps(run_record(exp), allow_nan=False))
    exact = exp.metrics.as_dict()
    for k, v in rec["metrics"].items():
        if k in exact and v is not None:
            assert v == float(f"{exact[k]:.6g}"), k
    assert any(float(f"{v:.6g}") != v for v in exact.values() if math.isfinite(v))  # something was rounded
    again = metrics.metrics_from_json(rec["metrics"]).as_json()
    assert again == rec["metrics"]


def test_chatter_is_the_controllers_own_command_not_a_disturbance_at_the_fin():
    """LQR on the linear plant with 3.5 deg at 1.5 rad/s added at the fin: the fin command after the
    disturbance (the controller's held command plus the sinusoid at each physics step, a sawtooth)
    reverses at nearly every control period, past the chatter rule's 2/s (measured 18.9/s), the
    controller's own command hardly (0.52/s). fin_reversals_per_s is the controller's figure (0.6.0
    counted the fin command's, and so fails the last assert)."""
    from auv_sim.experiments.scenario import Replace

    sc = load("lqr-step").with_changes(
        plant={"kind": "linear", "coefficients": "prestero-table-9.3", "design": "auto", "overrides": Replace(),
               "start": "level"},
        disturbance={"sine_amplitude_deg": 3.5, "sine_frequency_rad_s": 1.5, "sine_where": "fin"})
    ex = run_scenario(sc, with_margins=False)
    after_disturbance, _ = metrics.fin_chatter(ex.result["t"], ex.result["fin_cmd"])
    own, _ = metrics.fin_chatter(ex.result["t"], ex.result["controller_cmd"])
    print(f"reversals: fin command {after_disturbance:.2f}/s, controller's {own:.2f}/s, metric {ex.metrics.fin_reversals_per_s:.2f}/s")
    assert after_disturbance > 2.0 and own < 0.1 * after_disturbance
    assert ex.metrics.fin_reversals_per_s == own
