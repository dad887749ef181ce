"""Interrupts with real signals at random moments: SIGINT and SIGTERM stop a run between two steps,
exit 128 + signal, keep what was computed (bit-identical to an uninterrupted run's prefix) and
never leave a truncated or temporary file."""

import csv
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

CLI = [sys.executable, "-m", "auv_sim.cli"]
ENV = {**os.environ, "MUJOCO_GL": "disable"}


def run_cli(args, cwd, signum=None, delay_s=None, timeout=120):
    p = subprocess.Popen(CLI + [str(a) for a in args], cwd=cwd, env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    if signum is not None:
        time.sleep(delay_s)
        p.send_signal(signum)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def read_csv(path: Path) -> np.ndarray:
    with path.open() as f:
        rows = list(csv.reader(f))
    return np.array(rows[1:], dtype=float).reshape(-1, len(rows[0]))


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    out = tmp_path_factory.mktemp("ref")
    rc, _, err = run_cli(["run", "mrac-step", "--duration", "25", "--csv", "--out", out], out)
    assert rc == 0, err
    return json.loads((out / "mrac-step.json").read_text()), read_csv(out / "mrac-step.csv")


@pytest.mark.parametrize("trial", range(6))
def test_signal_at_a_random_moment(tmp_path, reference, trial):
    ref_json, ref_csv = reference
    signum = (signal.SIGINT, signal.SIGTERM)[trial % 2]
    delay = random.Random(trial).uniform(0.3, 4.0)
    rc, out, err = run_cli(["run", "mrac-step", "--duration", "25", "--csv", "--out", tmp_path], tmp_path,
                           signum, delay)
    assert "Exception ignored" not in err and "Traceback" not in err, err
    assert not list(tmp_path.glob("*.part")), "a temporary file was left behind"
    files = sorted(p.name for p in tmp_path.iterdir())
    if rc == -signum and not files:  # the signal came before the command started its work
        return
    # rc == -signum with files: it came after the command finished, while Python shut down
    assert rc in (128 + signum, 0, -signum), (rc, err)
    assert files == ["mrac-step.csv", "mrac-step.json", "mrac-step.rrd"], files
    record = json.loads((tmp_path / "mrac-step.json").read_text())
    rows = read_csv(tmp_path / "mrac-step.csv")
    # what was computed is exactly what an uninterrupted run computes, never altered
    np.testing.assert_array_equal(rows, ref_csv[:len(rows)])
    if record["status"] == "interrupted":
        assert rc == 128 + signum and record["metrics"] is None and len(rows) < len(ref_csv)
        assert record["simulated_s"] == pytest.approx(rows[-1, 0])
        assert "interrupted" in err
    else:  # finished before the signal landed
        assert record["status"] == "ok" and record["metrics"] == ref_json["metrics"]
        assert len(rows) == len(ref_csv)


def test_a_second_run_replaces_the_first_as_a_set(tmp_path):
    rc, _, err = run_cli(["run", "pid-step", "--duration", "12", "--csv", "--out", tmp_path], tmp_path)
    assert rc == 0, err
    rc, _, err = run_cli(["run", "pid-step", "--duration", "12", "--no-record", "--out", tmp_path], tmp_path)
    assert rc == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pid-step.json"]  # no stale CSV or .rrd beside it


def test_interrupted_study_keeps_finished_runs_and_resumes(tmp_path):
    args = ["study", "paper", "--plants", "linear", "--controllers", "pid,lqr,mrac"]
    full = tmp_path / "full"
    rc, _, err = run_cli(args + ["--out", full], tmp_path)
    assert rc == 0, err
    n_runs = len(json.loads((full / "results.json").read_text())["runs"])
    for delay in (2.5, 3.0, 3.5, 4.0, 2.0):  # until one lands while runs remain
        cut = tmp_path / f"cut-{delay}"
        rc, _, err = run_cli(args + ["--out", cut], tmp_path, signal.SIGINT, delay)
        assert "Traceback" not in err and rc in (130, -signal.SIGINT), (rc, err)
        done = sorted(p.stem for p in (cut / "runs").glob("*.json")) if (cut / "runs").exists() else []
        if rc == 130 and 0 < len(done) < n_runs:
            break
    else:
        pytest.fail("no signal landed between the study's runs")
    assert not (cut / "results.md").exists()
    assert not list(cut.rglob("*.part"))
    rc, out, err = run_cli(args + ["--out", cut], tmp_path)
    assert rc == 0, err
    assert f"({len(done)} reused" in out
    a = json.loads((full / "results.json").read_text())["runs"]
    b = json.loads((cut / "results.json").read_text())["runs"]
    strip = lambda runs: [{k: v for k, v in r.items() if k != "wall_s"} for r in runs]  # noqa: E731
    assert strip(a) == strip(b)
    rc, out, _ = run_cli(args + ["--out", cut, "--force"], tmp_path)
    assert rc == 0 and "(0 reused" in out
