"""Runs that never lie: MuJoCo resets are divergence, shared plants are guarded, a run that leaves its
envelope fails, outputs are atomic and say what happened, recordings open on a useful layout."""

import json
import math
import threading

import mujoco
import numpy as np
import pytest

from auv_sim.cli import main
from auv_sim.common.atomic import atomic_path
from auv_sim.experiments import scenario as S
from auv_sim.experiments.experiment import run_scenario
from auv_sim.vehicle.openloop import run_openloop
from auv_sim.vehicle.plant import PlantDiverged, PlantMisuse, RemusPlant


@pytest.mark.parametrize("field, what", [("qvel", "QVEL"), ("qpos", "QPOS")])
def test_every_mujoco_reset_is_divergence(field, what):
    """MuJoCo resets the data (time back to 0) on a bad position or velocity, not only acceleration."""
    with RemusPlant() as p:
        p.reset()
        p.step(0.0, 10)
        getattr(p.data, field)[0] = 1e11  # beyond mjMAXVAL
        with pytest.raises(PlantDiverged, match=f"bad {what.lower()}"):
            p.step(0.0)


def test_a_divergence_quotes_mujoco_and_leaves_no_log_file(tmp_path, monkeypatch):
    """While plants exist, MuJoCo's warning is kept for the error, not printed or written to
    MUJOCO_LOG.TXT in the user's folder; the handler goes when the last plant does."""
    monkeypatch.chdir(tmp_path)
    theirs = mujoco.get_mju_user_warning()  # dm_control, once imported by another test, installs its own
    mujoco.set_mju_user_warning(None)
    try:
        with RemusPlant() as p:
            p.reset()
            p.data.qvel[0] = 1e11
            with pytest.raises(PlantDiverged, match=r"bad qvel; Nan, Inf or huge value in QVEL at DOF 0"):
                p.step(0.0)
        assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
        assert mujoco.get_mju_user_warning() is None
    finally:
        mujoco.set_mju_user_warning(theirs)


def test_openloop_that_diverges_keeps_its_rows_and_never_runs_backwards():
    with RemusPlant() as p:
        def command(t):
            if t > 0.5:
                p.data.qvel[1] = 1e11
            return 0.0
        with pytest.raises(PlantDiverged) as e:
            run_openloop(p, command, 2.0)
    t = e.value.partial.t
    assert 40 < len(t) < 60 and np.all(np.diff(t) > 0)


def test_plant_stepped_from_two_threads_raises():
    with RemusPlant() as p:
        p.reset()
        started, errors = threading.Event(), []

        def long_run():
            started.set()
            p.step(0.0, 3000)

        th = threading.Thread(target=long_run)
        th.start()
        started.wait()
        while not p._stepping.locked() and th.is_alive():
            pass
        try:
            p.step(0.0)
        except PlantMisuse as e:
            errors.append(e)
        th.join()
    assert errors and "two threads" in str(errors[0])


def test_a_foreign_passive_callback_is_detected():
    with RemusPlant() as p:
        p.reset()
        p.step(0.0)
        ours = mujoco.get_mjcb_passive()
        mujoco.set_mjcb_passive(lambda m, d: None)
        try:
            with pytest.raises(PlantMisuse, match="callback was replaced"):
                p.step(0.0)
        finally:
            mujoco.set_mjcb_passive(ours)
        p.step(0.0)  # back to normal


def test_a_run_that_leaves_its_envelope_fails(tmp_path, capsys):
    """nn-mrac-paper-offline-step climbs away (25 m above its start at 85 deg pitch, once reported as
    0 % overshoot with exit status 0): now it stops at the envelope and exits 1, saying so."""
    rc = main(["run", "nn-mrac-paper-offline-step", "--no-record", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 1 and "run failed: left-envelope: pitch beyond +-60 deg" in err
    rec = json.loads((tmp_path / "nn-mrac-paper-offline-step.json").read_text())
    assert rec["status"] == "left-envelope" and rec["metrics"] is None and rec["simulated_s"] < 40


def test_envelope_on_depth_beyond_the_commanded_range():
    sc = S.load("pid-step").with_changes(plant={"kind": "linear", "coefficients": "prestero-table-9.3",
                                                "overrides": S.Replace(), "start": "level"},
                                         envelope={"max_depth_error_m": 0.1})
    exp = run_scenario(sc)
    assert exp.status == "left-envelope" and "m beyond the commanded depths" in exp.error  # overshoot > 0.1 m
    assert run_scenario(sc.with_changes(envelope={"max_depth_error_m": 1.0})).status == "ok"


def test_run_json_holds_provenance_and_no_infinity(tmp_path, capsys):
    sc = tmp_path / "slow.toml"
    sc.write_text(S.load("mrac-sine-linear").path.read_text().replace('name = "mrac-sine-linear"',
                                                                      'name = "slow"'))
    rc = main(["run", str(sc), "--no-record", "--out", str(tmp_path), "--duration", "12", "--seed", "4",
               "--set", "command.time_s=10.0"])
    assert rc == 0, capsys.readouterr().err
    text = (tmp_path / "slow.json").read_text()
    assert "Infinity" not in text and "NaN" not in text
    rec = json.loads(text)
    assert rec["metrics"]["settling_time_s"] is None and rec["metrics"]["settled"] is False
    assert rec["seed"] == 4 and rec["scenario"] == "slow" and rec["scenario_file"] == str(sc)
    assert rec["changes"] == {"command": {"time_s": 10.0}, "scenario": {"seed": 4, "duration_s": 12.0}}
    from auv_sim import __version__
    assert rec["auv_sim_version"] == __version__ and (rec["commit"] is None or len(rec["commit"]) == 40)


def test_a_failed_write_leaves_the_previous_file(tmp_path):
    p = tmp_path / "out.txt"
    p.write_text("previous")
    with pytest.raises(RuntimeError):
        with atomic_path(p) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed mid-write")
    assert p.read_text() == "previous" and [q.name for q in tmp_path.iterdir()] == ["out.txt"]


def test_with_changes_merges_nested_tables():
    """with_changes(controller={"settings": {...}}) once dropped the scenario's other settings
    (overshoot 1.6 % -> 263 %); it now merges them, and Replace replaces."""
    sc = S.load("mrac-step")
    merged = sc.with_changes(controller={"settings": {"alpha": 1.0}})
    assert merged.controller.settings == {**sc.controller.settings, "alpha": 1.0}
    assert sc.controller.settings["saturation"] == "hedge"
    replaced = sc.with_changes(controller={"settings": S.Replace(alpha=1.0)})
    assert replaced.controller.settings == {"alpha": 1.0}


def test_saturation_time_counts_the_commanded_fin():
    """A fin commanded beyond its limit is saturated even though the lagged fin never gets within
    1e-6 of the limit (once reported as 0 s at a 13.6 deg peak)."""
    from auv_sim.experiments import metrics

    t = np.arange(0, 10, 0.01)
    lim = math.radians(13.6)
    cmd = np.where((t > 2) & (t < 3), 2 * lim, 0.0)
    fin = np.clip(cmd, -lim, lim) * (1 - 1e-3)  # the lag never quite reaches the limit
    z = np.minimum(t / 5, 1.0) * 2
    m = metrics.compute(t, z, np.full_like(t, 2.0), z, fin, lim, 0 * t, fin_cmd=cmd)
    assert m.saturation_time_s == pytest.approx(0.99, abs=0.02)
    assert metrics.compute(t, z, np.full_like(t, 2.0), z, fin, lim, 0 * t).saturation_time_s == 0


def rrd_contents(path):
    """(stores, entity paths of the recording) from ``rerun rrd print``: stores maps
    (kind, application id) -> store id; blueprint entities are left out."""
    import re
    import subprocess

    from test_scenarios_cli import RERUN

    text = subprocess.run([RERUN, "rrd", "print", str(path)], capture_output=True, text=True, timeout=120).stdout
    stores, entities, kind = {}, set(), None
    for m in re.finditer(r'StoreId\(\s*(\w+),\s*"([^"]*)",\s*"([^"]*)"|with \d+ rows .*? - (/\S*) - ', text, re.S):
        if m.group(1):
            kind = m.group(1)
            stores[(kind, m.group(2))] = m.group(3)
        elif kind == "Recording":
            entities.add(m.group(4))
    return stores, entities


def test_recordings_have_unique_ids_a_blueprint_and_one_root(tmp_path):
    sc = S.load("mrac-sine-linear").with_changes(scenario={"duration_s": 2.0})
    a = run_scenario(sc, record_path=tmp_path / "a.rrd").recording
    b = run_scenario(sc, record_path=tmp_path / "b.rrd").recording
    (sa, ea), (sb, eb) = rrd_contents(a), rrd_contents(b)
    assert set(sa) == set(sb) == {("Recording", "mrac-sine-linear"), ("Blueprint", "mrac-sine-linear")}
    assert sa[("Recording", "mrac-sine-linear")] != sb[("Recording", "mrac-sine-linear")]
    for entities in (ea, eb):
        roots = {e.strip("/").split("/")[0] for e in entities if not e.startswith("/__")}
        assert roots == {"remus"}, roots
    assert {"/remus/depth/actual_m", "/remus/fin/actual_deg", "/remus/pitch/theta_deg", "/remus/world/vehicle"} <= ea
