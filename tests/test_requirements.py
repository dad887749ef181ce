"""Requirements (issue 18): a scenario's [requirements] bound its metrics, a campaign's bound each
grid point's aggregates; a missed one is exit 1 with one line giving the bound and the measured value;
a malformed one is exit 2 naming the file, the table and the key."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from auv_sim.cli import main
from auv_sim.experiments import campaign as C
from auv_sim.experiments.requirements import aggregates, evaluate, evaluate_campaign, percentile
from auv_sim.experiments.scenario import SCENARIO_DIR, ScenarioError, available_scenarios, load

BASE = SCENARIO_DIR / "lqr-step.toml"  # settles in 7.83 s with 1.76 % overshoot (its own requirements' comments)


def scenario_with(tmp_path, requirements: str, name: str = "req") -> str:
    text = BASE.read_text().split("[requirements]")[0].replace('name = "lqr-step"', f'name = "{name}"')
    path = tmp_path / f"{name}.toml"
    path.write_text(text + "\n[requirements]\n" + requirements)
    return str(path)


def test_a_missed_requirement_is_exit_1_with_one_line_each_and_the_json_lists_them(tmp_path, capsys):
    sc = scenario_with(tmp_path, "settling_time_s = { max = 5.0 }\novershoot_pct = { max = 1.0 }\n"
                                 "rms_cmd_error_m = { max = 0.7 }\n")
    assert main(["run", sc, "--no-record", "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["auv-sim: requirement missed: overshoot_pct = 1.761, above its max of 1",  # metrics' order
                   "auv-sim: requirement missed: settling_time_s = 7.83, above its max of 5"]
    rec = json.loads((tmp_path / "o" / "req.json").read_text())
    assert [(r["name"], r["bound"], r["passed"]) for r in rec["requirements"]] == [
        ("status", {"equals": "ok"}, True), ("overshoot_pct", {"max": 1.0}, False),
        ("settling_time_s", {"max": 5.0}, False), ("rms_cmd_error_m", {"max": 0.7}, True)]
    assert rec["requirements"][2]["measured"] == rec["metrics"]["settling_time_s"]


def test_requirements_met_are_exit_0_and_min_bounds_work(tmp_path):
    sc = scenario_with(tmp_path, "settling_time_s = { max = 9.0, min = 1.0 }\nworst_delay_margin_s = { min = 0.2 }\n")
    assert main(["run", sc, "--no-record", "--out", str(tmp_path / "o")]) == 0
    sc = scenario_with(tmp_path, "worst_delay_margin_s = { min = 0.3 }\n", name="dm")  # 0.245 s (real loop)
    assert main(["run", sc, "--no-record", "--out", str(tmp_path / "o")]) == 1


def test_a_run_that_does_not_settle_fails_a_settling_bound_and_any_failed_status_fails():
    from auv_sim.experiments.experiment import run_scenario
    from auv_sim.experiments.scenario import Replace

    sc = load(BASE).with_changes(requirements=Replace({"settling_time_s": {"max": 30.0}}),
                                 plant={"overrides": {"B": 308.0}})

    exp = run_scenario(sc)
    status, settle = exp.requirements
    assert status.passed and not settle.passed and math.isinf(settle.measured)
    assert settle.describe() == "settling_time_s = not settled (inf), above its max of 30"
    left = run_scenario(sc.with_changes(envelope={"max_depth_error_m": 0.5}))
    assert left.status == "left-envelope" and [v.passed for v in left.requirements] == [False, False]
    assert left.requirements[1].describe() == "settling_time_s not measured, required max 30"


@pytest.mark.parametrize("text, match", [
    ("settle_time = { max = 1.0 }\n", r"\[requirements\] unknown key\(s\) settle_time; known: rise_time_s, "),
    ("settling_time_s = { maximum = 1.0 }\n", r"\[requirements\] settling_time_s must be a table \{ max = X \}"),
    ("settling_time_s = 12.0\n", r"\[requirements\] settling_time_s must be a table"),
    ("settling_time_s = { max = 'a' }\n", r"\[requirements\] settling_time_s.max must be a finite number, got 'a'"),
    ("settling_time_s = { max = true }\n", r"settling_time_s.max must be a finite number, got True"),
    ("settling_time_s = { max = nan }\n", r"settling_time_s.max must be a finite number, got nan"),
    ("settling_time_s = { min = 2.0, max = 1.0 }\n", r"settling_time_s: min 2 is above max 1"),
])
def test_malformed_requirements_are_exit_2_naming_file_table_and_key(tmp_path, capsys, text, match):
    sc = scenario_with(tmp_path, text)
    with pytest.raises(ScenarioError, match=match):
        load(sc)
    assert main(["run", sc, "--no-record", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"auv-sim: error: {sc}: [requirements] ")


def test_duration_from_the_command_line_leaves_the_requirements_unchecked(tmp_path, capsys):
    """Bounds set on the run as written say nothing of a shorter one: said, not failed."""
    assert main(["run", "lqr-step", "--duration", "20", "--no-record", "--out", str(tmp_path)]) == 0
    assert "lqr-step's [requirements] were not checked" in capsys.readouterr().out
    assert main(["run", "lqr-step", "--set", "requirements.settling_time_s.max=1", "--no-record",
                 "--out", str(tmp_path)]) == 1


def test_every_shipped_scenario_meets_its_requirements():
    """The shipped bounds hold today (each file's comments give the measured figure); the one
    scenario without any, nn-mrac-paper-offline-step, is the paper's failure and leaves its envelope."""
    from auv_sim.experiments.experiment import run_scenario

    for name in available_scenarios():
        sc = load(name)
        exp = run_scenario(sc)
        if name == "nn-mrac-paper-offline-step":
            assert not sc.requirements.bounds() and exp.status == "left-envelope"
            continue
        assert len(exp.requirements) > 2, name
        missed = [v.describe() for v in exp.requirements if not v.passed]
        assert not missed, f"{name}: {missed}"


def test_percentiles_keep_infinities_and_drop_nan():
    assert percentile(np.array([1.0, 2.0, 3.0, math.nan]), 50) == 2.0
    assert percentile(np.array([1.0, 2.0, 3.0, 4.0]), 95) == pytest.approx(np.percentile([1, 2, 3, 4], 95))
    assert percentile(np.array([1.0, math.inf, math.inf]), 95) == math.inf  # NumPy gives nan here
    assert percentile(np.array([1.0, 2.0, math.inf]), 0) == 1.0
    assert math.isnan(percentile(np.array([math.nan]), 50))
    rows = {"status": np.array(["ok", "diverged", "not-settled", "controller-failed"], dtype=object),
            "settling_time_s": np.array([5.0, None, math.inf, None], dtype=object)}
    got = aggregates(rows, ["failure_rate", "not_settled_rate", "settling_time_s.p50"])
    assert got == {"failure_rate": 0.5, "not_settled_rate": 0.25, "settling_time_s.p50": math.inf}


def test_status_is_always_a_requirement():
    assert [v.passed for v in evaluate({}, "ok", None)] == [True]
    assert [v.passed for v in evaluate({}, "diverged", None)] == [False]


SPEC = """[campaign]
name = "short"
scenario = "lqr-step"
episodes = 3
duration_s = 25.0

[vary]
"plant.scale.hydrodynamic" = {{ uniform = [0.9, 1.1] }}

[grid]
scenario = ["lqr-step", "pid-step"]

[requirements]
{req}
"""


def test_campaign_requirements_per_grid_point(tmp_path):
    """Each grid point's aggregates against the spec's bounds: PID overshoots 11 % (lqr-step about 2 %)
    and does not settle within the 15 s after the step."""
    from auv_sim.experiments.campaign_run import run_campaign
    from auv_sim.experiments.campaign_store import Store

    spec = tmp_path / "c.toml"
    spec.write_text(SPEC.format(req='failure_rate = { max = 0.0 }\n"overshoot_pct.p50" = { max = 5.0 }\n'
                                    '"settling_time_s.p95" = { max = 20.0 }\n'))
    camp = C.load_campaign(spec)
    assert camp.requirements == {"failure_rate": {"max": 0.0}, "overshoot_pct.p50": {"max": 5.0},
                                 "settling_time_s.p95": {"max": 20.0}}
    before = evaluate_campaign(camp, None)
    assert [v.measured for v in before[0][1]][:1] == ["incomplete (0 of 3 episodes)"]
    run_campaign(camp, tmp_path / "store", workers=1, progress=False)
    (lqr_label, lqr), (pid_label, pid) = evaluate_campaign(camp, Store(tmp_path / "store").table())
    assert lqr_label == "grid 0 (scenario = lqr-step)" and pid_label == "grid 1 (scenario = pid-step)"
    assert all(v.passed for v in lqr)
    assert [v.name for v in pid if not v.passed] == ["overshoot_pct.p50", "settling_time_s.p95"]
    assert pid[3].measured == math.inf  # PID settles after 17.6 s: not within these 15 s after the step
    from auv_sim.experiments.campaign_report import write_report

    report = write_report(tmp_path / "store").read_text()
    assert "| grid 1 (scenario = pid-step) | overshoot_pct.p50 <= 5 | 1" in report and "**FAIL**" in report
    rows = [r for r in Store(tmp_path / "store").table().to_pylist() if r["grid"] == 1]
    assert pid[2].measured == pytest.approx(np.percentile([r["overshoot_pct"] for r in rows], 50))


def test_the_campaign_command_exits_1_on_a_missed_aggregate(tmp_path, capsys):
    spec = tmp_path / "c.toml"
    spec.write_text(SPEC.format(req='"overshoot_pct.p50" = { max = 5.0 }').replace("episodes = 3", "episodes = 1"))
    assert main(["campaign", "run", str(spec), "--out", str(tmp_path / "s"), "--workers", "1"]) == 1
    err = capsys.readouterr().err
    assert "requirement missed: grid 1 (scenario = pid-step): overshoot_pct.p50 = 1" in err
    assert "grid 0" not in err


@pytest.mark.parametrize("req, match", [
    ('settling_time_s = { max = 1.0 }', r"\[requirements\] settling_time_s: unknown metric; known: failure_rate, "
                                        r"not_settled_rate or METRIC.pNN"),
    ('"settling_time_s.p101" = { max = 1.0 }', r"settling_time_s.p101: unknown metric"),
    ('"settle.p95" = { max = 1.0 }', r"settle.p95: unknown metric"),
    ('failure_rate = { below = 1.0 }', r"failure_rate must be a table \{ max = X \}"),
])
def test_malformed_campaign_requirements_are_input_errors(tmp_path, req, match):
    spec = tmp_path / "c.toml"
    spec.write_text(SPEC.format(req=req))
    with pytest.raises(C.CampaignError, match=match):
        C.load_campaign(spec)


def test_requirements_do_not_change_what_a_stored_row_depends_on(tmp_path):
    """Editing a bound keeps a campaign's digest (its rows do not depend on it)."""
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(SPEC.format(req='failure_rate = { max = 0.0 }'))
    b.write_text(SPEC.format(req='failure_rate = { max = 0.5 }'))
    assert C.load_campaign(a).digest == C.load_campaign(b).digest


def test_the_shipped_campaign_states_requirements():
    camp = C.load_campaign("paper-robustness")
    assert set(camp.requirements) >= {"failure_rate", "overshoot_pct.p50", "rms_cmd_error_m.p95"}
