"""Scenario files, the experiment runner, recordings and the command line."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv_sim.experiments import scenario as S
from auv_sim.cli import main
from auv_sim.experiments.experiment import run_scenario

RERUN = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))


def test_all_shipped_scenarios_parse():
    names = S.available_scenarios()
    assert {"mrac-step", "nn-mrac-step", "pid-step", "lqr-step"} <= set(names)
    for n in names:
        assert S.load(n).name == n


@pytest.mark.parametrize("doc, match", [
    ({"scenario": {"name": "x"}, "plant": {"kind": "quantum"}}, "kind 'quantum' unknown"),
    ({"scenario": {"name": "x"}, "plant": {"coefficients": "remus-9000"}}, "unknown coefficient set 'remus-9000'"),
    ({"scenario": {"name": "x"}, "plant": {"scale": {"hydro": 1.3}}}, "unknown coefficient group 'hydro'"),
    ({"scenario": {"name": "x", "duration_s": -1}}, "duration_s must be a positive number"),
    ({"scenario": {"name": "x"}, "command": {"kind": "ramp", "rate_m_s": 0}}, "rate_m_s must be positive"),
    ({"scenario": {"name": "x"}, "disturbance": {"sine_where": "everywhere"}}, "sine_where 'everywhere' unknown"),
    ({"scenario": {"name": "x"}, "disturbance": {"noise_depth_m": float("nan")}}, "noise_depth_m must be a finite"),
    ({"scenario": {"name": "x"}, "plant": {"colour": "yellow"}}, r"\[plant\] unknown key\(s\) colour"),
    ({"scenario": {"name": "x"}, "weather": {}}, r"unknown table\(s\) weather"),
])
def test_bad_scenarios_name_the_problem(doc, match, tmp_path):
    with pytest.raises(S.ScenarioError, match=match):
        S.parse(doc, tmp_path / "bad.toml")


def test_malformed_scenario_file(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[scenario\n")
    with pytest.raises(S.ScenarioError, match="broken.toml: malformed TOML"):
        S.load(p)


def _verify(path: Path) -> None:
    out = subprocess.run([RERUN, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_linear_run_writes_a_valid_recording(tmp_path):
    sc = S.load("mrac-sine-linear")
    exp = run_scenario(sc.with_changes(scenario={"duration_s": 10.0}), record_path=tmp_path / "run.rrd")
    assert exp.metrics is not None and not exp.error
    _verify(exp.recording)


def test_diverging_run_reports_when_and_keeps_its_recording(tmp_path):
    """An LQR designed on Table 9.3 with a huge fin limit, flown on the paper's verbatim Table 1
    (swapped fin derivatives): the loop goes unstable and leaves the envelope."""
    sc = S.parse({"scenario": {"name": "doomed", "duration_s": 60.0},
                  "plant": {"kind": "linear", "coefficients": "paper-table-1", "design": "prestero-table-9.3"},
                  "controller": {"name": "lqr", "settings": {"fin_limit_deg": 90.0, "q": [0, 0, 30, 1, 1], "r": 0.1}}})
    exp = run_scenario(sc, record_path=tmp_path / "doomed.rrd")
    assert exp.status == "left-envelope" and exp.error.startswith("left-envelope: pitch beyond")
    assert " at t = " in exp.error
    assert not exp.result.complete and exp.metrics is None
    assert 0 < len(exp.result["t"]) < 6001
    _verify(exp.recording)


def test_cli_run_prints_metrics_and_writes_outputs(tmp_path, capsys):
    rc = main(["run", "mrac-sine-linear", "--out", str(tmp_path), "--csv"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "| mrac-sine-linear |" in out and "settle 2% (s)" in out
    m = json.loads((tmp_path / "mrac-sine-linear.json").read_text())
    assert m["status"] == "ok" and m["metrics"]["settled"] and math.isfinite(m["metrics"]["settling_time_s"])
    assert (tmp_path / "mrac-sine-linear.rrd").exists() and (tmp_path / "mrac-sine-linear.csv").exists()


def test_cli_list_and_openloop(tmp_path, capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "prestero-appb (nonlinear)" in out and "nn-mrac" in out and "mrac-step" in out
    csv = tmp_path / "o.csv"
    assert main(["openloop", "--schedule", "0:0", "1:-4", "2:0", "--duration", "3", "--out", str(csv)]) == 0
    header = csv.read_text().splitlines()[0]
    assert header == "t_s,x_m,depth_m,depth_change_m,theta_rad,u_mps,w_mps,q_rad_s,fin_cmd_rad,fin_rad"


def test_cli_bad_input_is_a_clear_error(capsys):
    assert main(["run", "no-such-scenario"]) == 2
    assert "unknown scenario 'no-such-scenario'" in capsys.readouterr().err
    assert main(["openloop", "--schedule", "2-4"]) == 2
    assert "--schedule: bad entry" in capsys.readouterr().err


def test_command_signals():
    from auv_sim.experiments.signals import DepthCommand

    seq = DepthCommand(kind="sequence", steps=((5.0, 2.0), (10.0, -1.0)))
    assert [seq(t) for t in (0, 5, 9.9, 10)] == [0.0, 2.0, 2.0, -1.0]
    ramp = DepthCommand(kind="ramp", size_m=2.0, time_s=1.0, rate_m_s=0.5)
    assert ramp(0.5) == 0 and ramp(2.0) == pytest.approx(0.5) and ramp(100) == 2.0


def test_pitch_moment_disturbance_acts_like_the_stern_plane():
    """The 'pitch-moment' entry applies M_ds * d(t): the pitch response has the sign of the fin entry's."""
    base = S.load("mrac-sine-linear").with_changes(controller={"name": "pid", "settings": S.Replace()},
                                                   command={"size_m": 0.001})
    runs = {w: run_scenario(base.with_changes(disturbance={"sine_where": w})).result for w in ("fin", "pitch-moment")}
    a, b = runs["fin"]["theta"], runs["pitch-moment"]["theta"]
    assert np.corrcoef(a, b)[0, 1] > 0.8


def test_interrupted_run_still_leaves_a_valid_recording(tmp_path, monkeypatch):
    from auv_sim.experiments.closed_loop import RunInterrupted
    from auv_sim.vehicle.linear_plant import LinearPlant

    advance = LinearPlant.advance

    def impatient(self, *a, **k):
        if self.t > 2.0:
            raise KeyboardInterrupt
        return advance(self, *a, **k)

    monkeypatch.setattr(LinearPlant, "advance", impatient)
    with pytest.raises(RunInterrupted) as e:
        run_scenario(S.load("mrac-sine-linear"), record_path=tmp_path / "cut.rrd")
    assert 200 < len(e.value.partial["t"]) < 300
    _verify(tmp_path / "cut.rrd")


def test_cli_design_reports_infeasible_paper_spec(capsys):
    assert main(["design", "--rise", "1.68"]) == 0
    out = capsys.readouterr().out
    assert "infeasible reference model" in out and "Erzberger residuals 426" in out


def test_noisy_runs_are_seeded_and_repeat():
    sc = S.load("mrac-sine-linear").with_changes(scenario={"duration_s": 5.0, "seed": 7},
                                                 disturbance={"noise_depth_m": 0.05, "noise_pitch_deg": 0.5})
    a, b = run_scenario(sc).result, run_scenario(sc).result
    np.testing.assert_array_equal(a["fin"], b["fin"])
    c = run_scenario(sc.with_changes(scenario={"seed": 8})).result
    assert not np.array_equal(a["fin"], c["fin"])
