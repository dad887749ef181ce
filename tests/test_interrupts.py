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


# (backend, duration): each run lasts a few seconds, so that most signals land inside the loop; with
# the NumPy backend they land inside MuJoCo's passive callback, where Python once swallowed them.
RUNS = {"numpy": ["--duration", "90", "--set", "plant.backend=numpy"], "native": ["--duration", "1200"]}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    refs = {}
    for backend, extra in RUNS.items():
        out = tmp_path_factory.mktemp(f"ref-{backend}")
        rc, _, err = run_cli(["run", "mrac-step", *extra, "--csv", "--out", out], out)
        assert rc == 0, err
        refs[backend] = json.loads((out / "mrac-step.json").read_text()), read_csv(out / "mrac-step.csv")
    return refs


@pytest.mark.parametrize("trial", range(8))
def test_signal_at_a_random_moment(tmp_path, reference, trial):
    backend = ("numpy", "native")[trial // 4]
    ref_json, ref_csv = reference[backend]
    signum = (signal.SIGINT, signal.SIGTERM)[trial % 2]
    delay = random.Random(trial).uniform(0.3, 3.0)
    rc, out, err = run_cli(["run", "mrac-step", *RUNS[backend], "--csv", "--out", tmp_path], tmp_path,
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
    args = ["study", "paper", "--plants", "linear,nonlinear", "--controllers", "pid,lqr,mrac"]
    full = tmp_path / "full"
    rc, _, err = run_cli(args + ["--out", full], tmp_path)
    assert rc == 0, err
    n_runs = len(json.loads((full / "results.json").read_text())["runs"])
    cut = tmp_path / "cut"
    p = subprocess.Popen(CLI + args + ["--out", str(cut)], cwd=tmp_path, env=ENV, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list((cut / "runs").glob("*.json")) and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.005)  # the signal lands as soon as the first run is stored
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130 and "Traceback" not in err, (p.returncode, err)
    done = sorted(q.stem for q in (cut / "runs").glob("*.json"))
    assert 0 < len(done) < n_runs
    assert not (cut / "results.md").exists() and not list(cut.rglob("*.part"))
    rc, out, err = run_cli(args + ["--out", cut], tmp_path)
    assert rc == 0, err
    assert f"({len(done)} reused" in out
    a = json.loads((full / "results.json").read_text())["runs"]
    b = json.loads((cut / "results.json").read_text())["runs"]
    strip = lambda runs: [{k: v for k, v in r.items() if k != "wall_s"} for r in runs]  # noqa: E731
    assert strip(a) == strip(b)
    rc, out, _ = run_cli(args + ["--out", cut, "--force"], tmp_path)
    assert rc == 0 and "(0 reused" in out
