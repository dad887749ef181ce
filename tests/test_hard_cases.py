"""Issue 15's hard cases on the plant, the loops, scenarios and the Python API: durations off the
control grid, a diverged or closed plant that must not step, a damaged native-library cache, and
bad arguments that must be refused with a message naming them."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from auv_sim.experiments.experiment import run_scenario, run_scenarios
from auv_sim.experiments.scenario import load
from auv_sim.vehicle import native
from auv_sim.vehicle.plant import PlantClosed, PlantDiverged, RemusPlant

ROOT = Path(__file__).resolve().parents[1]


# -- hard case 1: a duration that is not a whole number of control periods -------------------------
def off_grid(duration_s: float, rate_hz: float, name: str = "pid-step", **changes):
    return load(name).with_changes(scenario={"duration_s": duration_s}, command={"time_s": 1.0},
                                   controller={"settings": {"rate_hz": rate_hz}}, **changes)


@pytest.mark.parametrize("duration_s, rate_hz, steps", [
    (3.01, 50.0, 301),   # 2 physics steps a period: the last period has 1
    (3.03, 20.0, 303),   # 5 a period: the last has 3
    (3.004, 20.0, 300),  # rounds to the physics step: a whole number of periods again
])
def test_a_run_lasts_its_duration_to_the_physics_step(duration_s, rate_hz, steps):
    """Before the fix an off-grid duration raised IndexError in both loops. Now the run has one row
    per physics step up to the duration rounded to the step, and the last (partial) period holds the
    command its controller step computed."""
    sc = off_grid(duration_s, rate_hz)
    exp = run_scenario(sc, with_margins=False)
    t = exp.result["t"]
    assert exp.status == "ok" and exp.metrics is not None
    assert len(t) == steps + 1 and t[-1] == pytest.approx(steps * 0.01, abs=1e-9)
    n_sub = round(1 / (rate_hz * 0.01))
    k0 = (steps - 1) // n_sub * n_sub  # where the last period starts
    cmd = exp.result["controller_cmd"]
    assert np.all(exp.result["fin_cmd"][k0 + 1:] == cmd[k0])  # held over the partial period
    assert not np.isnan(cmd).any()


@pytest.mark.parametrize("name, tol", [("pid-step", 0.0), ("mrac-step", 1e-9)])
def test_off_grid_batched_and_single_loops_agree(name, tol):
    """The batched loop sizes its logs as the single loop does; same rows, same values (PID bit for
    bit, MRAC to rounding as tests/test_batch.py pins for whole durations)."""
    from tests.test_batch import same

    scs = [off_grid(3.03, 20.0, name, plant={"scale": {"hydrodynamic": s}}, ) for s in (0.8, 1.2)]
    scs = [s.with_changes(scenario={"name": f"{name}-{i}"}) for i, s in enumerate(scs)]
    batch = run_scenarios(scs, with_margins=False)
    for sc, b in zip(scs, batch):
        assert len(b.result["t"]) == 304
        same(run_scenario(sc, with_margins=False), b, tol)


def test_the_cli_runs_an_off_grid_duration(tmp_path):
    from auv_sim.cli import main

    assert main(["run", "pid-step", "--duration", "10.01", "--no-record", "--out", str(tmp_path)]) == 0
    rec = json.loads((tmp_path / "pid-step.json").read_text())
    assert rec["status"] == "ok"


def test_a_duration_shorter_than_a_physics_step_is_refused():
    from auv_sim.common.errors import InputError
    from auv_sim.experiments.closed_loop import run_closed_loop
    from auv_sim.experiments.experiment import _prepare

    p = _prepare(load("pid-step"))
    with p.plant, pytest.raises(InputError, match="duration_s = 1e-09 s is 0 physics steps"):
        run_closed_loop(p.plant, p.controller, load("pid-step").command, 1e-9)


# -- hard cases 10 and 11: a diverged or closed plant must not step ----------------------------------
def diverge(plant: RemusPlant) -> None:
    plant.reset(depth_m=15.0)
    plant.data.qvel[0] = 1e300
    with pytest.raises(PlantDiverged):
        plant.step(0.0, 10)


@pytest.mark.parametrize("backend", ["native", "numpy"])
def test_a_diverged_plant_refuses_to_step_until_reset(backend):
    """Before: the next step continued silently from MuJoCo's reset state (the origin at rest)."""
    with RemusPlant(backend=backend) as p:
        diverge(p)
        with pytest.raises(PlantDiverged, match="diverged earlier .*call reset"):
            p.step(0.0)
        with pytest.raises(PlantDiverged, match="diverged earlier"):
            p.advance(0.0, 5)
        p.reset(depth_m=15.0)
        assert p.step(0.0, 10).z == pytest.approx(15.0, abs=0.01)


def test_a_diverged_plant_is_refused_by_a_batch():
    from auv_sim.vehicle.batch import PlantBatch

    with RemusPlant(backend="native") as a, RemusPlant(backend="native") as b:
        a.reset(depth_m=15.0)
        diverge(b)
        batch = PlantBatch([a, b], 10)
        with batch, pytest.raises(PlantDiverged, match="diverged earlier"):
            batch.advance(np.zeros(2), np.ones(2, dtype=bool), 0, 5)


@pytest.mark.parametrize("backend", ["native", "numpy"])
def test_a_closed_plant_refuses_every_use(backend):
    """Before: a closed NumPy-backend plant kept stepping without hydrodynamics (44 m of sinking in
    place of 0.18 m)."""
    p = RemusPlant(backend=backend)
    stepper = p.stepper(np.empty((5, p.LOG_WIDTH)))
    p.close()
    p.close()  # idempotent
    assert p.closed
    for use in (lambda: p.step(0.0), lambda: p.advance(0.0, 2), lambda: stepper(0.0, 0, 2), p.reset, p.state,
                p.forward, lambda: p.stepper(np.empty((5, p.LOG_WIDTH))),
                lambda: p.set_coefficients("prestero-appb")):
        with pytest.raises(PlantClosed, match="the plant is closed"):
            use()


# -- hard case 12: a damaged cached native library is rebuilt ----------------------------------------
PROBE = ("import warnings; warnings.simplefilter('error');"
         "from auv_sim.vehicle.plant import RemusPlant; p = RemusPlant();"
         "print(p.backend, round(p.step(0.0, 50).z, 9))")


def probe(cache: Path, code: str = PROBE) -> subprocess.CompletedProcess:
    env = {**os.environ, "AUV_SIM_CACHE": str(cache), "MUJOCO_GL": "disable"}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
                          cwd=ROOT)


def damage_library(lib: Path, damage: str) -> bytes:
    """Damage a cached library (or its record) one way; returns its sound bytes."""
    record = lib.with_name(lib.name + ".json")
    good = lib.read_bytes()
    if damage == "truncated":
        lib.write_bytes(good[:len(good) // 3])
    elif damage == "empty":
        lib.write_bytes(b"")
    elif damage == "garbage":
        lib.write_bytes(bytes(range(256)) * (len(good) // 256))
    elif damage == "no record":
        record.unlink()
    else:  # "other mujoco"
        record.write_text(json.dumps({**json.loads(record.read_text()), "mujoco": "0.0.1"}))
    return good


@pytest.fixture(scope="module")
def built_cache(tmp_path_factory):
    cache = tmp_path_factory.mktemp("native-cache")
    res = probe(cache)
    assert res.returncode == 0, res.stderr
    (lib,) = cache.glob("*.so")
    assert native.cache_problem(lib) is None
    return cache, res.stdout


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage", "no record", "other mujoco"])
def test_a_damaged_cached_library_is_rebuilt(built_cache, tmp_path, damage):
    """Before: a truncated library killed every later run with SIGBUS (exit 135), an empty one meant
    a permanent fallback to NumPy. Now the next run sees the mismatch with the record, rebuilds, and
    runs native (a fallback warning would fail the probe: warnings are errors in it)."""
    good_cache, good_out = built_cache
    cache = tmp_path / "cache"
    shutil.copytree(good_cache, cache)
    (lib,) = cache.glob("*.so")
    good = damage_library(lib, damage)
    assert native.cache_problem(lib) is not None
    res = probe(cache)
    assert res.returncode == 0, res.stderr
    assert res.stdout == good_out and res.stdout.startswith("native ")
    assert native.cache_problem(lib) is None and lib.read_bytes() == good
    assert not list(cache.glob(".*part*"))  # the build left no temporary behind


SENSE_PROBE = "from auv_sim.sensing import native_sense; print(native_sense.available())"


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage", "no record"])
def test_a_damaged_cached_sensing_library_is_rebuilt(tmp_path, damage):
    """The sensing C step's cached library (sensing/native_sense.py) is held to the native plant's
    record: before 0.7.0 a damaged file was trusted, so a truncated one could kill a run (SIGBUS) and
    an empty one meant NumPy for good. Now it is rebuilt and the C step is available again."""
    first = probe(tmp_path, SENSE_PROBE)
    assert first.returncode == 0 and first.stdout.strip() == "None", first.stdout + first.stderr
    (lib,) = tmp_path.glob("sense_native-*.so")
    good = damage_library(lib, damage)
    assert native.cache_problem(lib) is not None
    again = probe(tmp_path, SENSE_PROBE)
    assert again.returncode == 0 and again.stdout.strip() == "None", again.stdout + again.stderr
    assert native.cache_problem(lib) is None and lib.read_bytes() == good
    assert not list(tmp_path.glob(".*part*"))


# -- design: tracebacks and quiet caps ------------------------------------------------------------
@pytest.mark.parametrize("argv, message", [
    (["--step", "1e6"], "design: --step 1e.06.*no reference model within the limits.*1e.06 m step"),
    (["--fin-limit", "1e-9"], "no reference model within the limits.*1e-09 deg fin"),
    (["--pitch-limit", "1e-9"], "no reference model within the limits.*1e-09 deg pitch"),
    (["--overshoot", "1e6"], r"design: --overshoot 1e\+06: must be below 100 %"),
    (["--settling", "1e9"], r"design: --settling 1e\+09: must be below 40 s"),
])
def test_design_refuses_what_it_cannot_design_in_one_line(capsys, argv, message):
    from auv_sim.cli import main

    assert main(["design", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert __import__("re").search(message, err), err


def test_design_states_a_target_it_cannot_reach(capsys):
    """Damping is placed in [0.2, 0.999]: a 99 % overshoot target gets the most that gives, and says so
    (before, the 20 % design was printed as if it met the target)."""
    from auv_sim.cli import main

    assert main(["design", "--overshoot", "99"]) == 0
    assert "note: --overshoot 99 is out of the design's reach: got 20" in capsys.readouterr().out


# -- scenario values that crashed a run, or were absurd and accepted --------------------------------
@pytest.mark.parametrize("changes, message", [
    ({"plant": {"scale": {"hydrodynamic": 0}}}, r"\[plant\] heading_hold cannot be designed"),  # was LinAlgError
    ({"plant": {"overrides": {"y_g": 0.01}}}, r"\[plant\] .*fields 'y_g', 'z_g' = 0.01, 0.0196 m put the CG off"),
    ({"command": {"size_m": 1e6}}, r"\[command\] size_m commands 1.00002e\+06 m .*rated 100 m"),
    ({"command": {"size_m": 85.5}}, r"\[command\] size_m commands 100.5 m"),  # 15 m start + 85.5 m
    ({"command": {"kind": "sequence", "steps": [[1.0, 2.0], [2.0, 90.0]]}}, r"\[command\] steps\[1\] commands 105 m"),
    ({"plant": {"start_depth_m": 1e6}}, r"\[plant\] start_depth_m must be <= 100"),
    ({"disturbance": {"noise_depth_m": 1e6}}, r"\[disturbance\] noise_depth_m .*max_depth_error_m = 10"),
    ({"disturbance": {"noise_pitch_deg": 61.0}}, r"\[disturbance\] noise_pitch_deg .*max_pitch_deg = 60"),
])
def test_scenario_values_are_refused_naming_table_and_key(changes, message):
    from auv_sim.experiments.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=message) as e:
        load("pid-step").with_changes(**changes)
    assert "pid-step.toml" in str(e.value) and "\n" not in str(e.value)


def test_the_rated_depth_rule_leaves_room_to_the_rating():
    sc = load("pid-step").with_changes(command={"size_m": 85.0})  # exactly 100 m: allowed
    assert sc.command.size_m == 85.0


def test_a_fin_limit_no_design_can_meet_names_the_plant_key():
    """Was InfeasibleSpecification out of run_scenario; now a ScenarioError naming [plant] fin_limit_deg."""
    from auv_sim.experiments.scenario import ScenarioError

    sc = load("pid-step").with_changes(plant={"fin_limit_deg": 1e-6})
    with pytest.raises(ScenarioError, match=r"pid-step.toml: \[plant\] fin_limit_deg = 1e-06: no reference model"):
        run_scenario(sc)


# -- the Python API: wrong types and values named where they are made -------------------------------
def api_cases():
    import auv_sim as A

    model = A.linear_model("prestero-appb")
    command = load("pid-step").command
    pid = A.make_controller("pid", model)
    return [
        (lambda: A.run_scenario("pid-step"), TypeError, "run_scenario: sc must be a Scenario"),
        (lambda: A.RemusPlant(3), TypeError, "RemusPlant: coefficients must be"),
        (lambda: A.RemusPlant(timestep_s="a"), TypeError, "RemusPlant: timestep_s must be a number"),
        (lambda: A.RemusPlant(timestep_s=0), A.InputError, "RemusPlant: timestep_s must be a positive"),
        (lambda: A.RemusPlant(fin=3), TypeError, "RemusPlant: fin must be a FinConfig"),
        (lambda: A.RemusPlant(current_ned_mps=3), TypeError, "RemusPlant: current_ned_mps must be 3 numbers"),
        (lambda: A.load_scenario(None), TypeError, "load_scenario: name_or_path must be"),
        (lambda: A.load_coefficients(None), TypeError, "load_coefficients: name_or_path must be"),
        (lambda: A.linear_model(None), TypeError, "spec must be a coefficient set name"),
        (lambda: A.level_trim("prestero-appb"), TypeError, "level_trim: cs must be a CoefficientSet"),
        (lambda: A.LinearPlant(None), TypeError, "LinearPlant: model must be a LinearModel"),
        (lambda: A.make_controller("pid", None), TypeError, "make_controller: model must be a LinearModel"),
        (lambda: A.make_controller("pid", model, {"rate_hz": 0}), A.InputError, "rate_hz"),
        (lambda: A.run_closed_loop(A.RemusPlant(), "pid", command, 10), TypeError,
         "run_closed_loop: controller must be"),
        (lambda: A.run_closed_loop(A.RemusPlant(), pid, "step", 10), TypeError, "run_closed_loop: command must be"),
        (lambda: A.run_closed_loop(A.RemusPlant(), pid, command, 0), A.InputError, "duration_s must be positive"),
        (lambda: A.run_closed_loop(A.RemusPlant(), A.make_controller("pid", model, {"rate_hz": 1e9}), command, 1),
         A.InputError, "period of 1e-09 s .* is not a whole number of physics steps"),
        (lambda: A.run_closed_loop(A.RemusPlant(timestep_s=0.003), pid, command, 1), A.InputError,
         "period of 0.02 s .*0.003 s"),
        (lambda: A.run_openloop(A.RemusPlant(), "x", 10), TypeError, "run_openloop: command must be"),
        (lambda: A.run_openloop(A.RemusPlant(), [(0, "a")], 10), TypeError, r"command\[0\] angle must be a number"),
        (lambda: A.run_openloop("plant", [(0, 0.0)], 10), TypeError, "run_openloop: plant must be"),
        (lambda: A.RemusPlant().step("a"), TypeError, "RemusPlant.step: fin_cmd_rad must be a number"),
        (lambda: A.RemusPlant().step(0.0, 0), A.InputError, "n_steps must be an integer >= 1"),
        (lambda: A.RemusPlant().step(0.0, 1.5), TypeError, "n_steps must be an integer"),
        (lambda: A.RemusPlant().reset(depth_m=float("nan")), A.InputError, "RemusPlant.reset: depth_m must be"),
    ]


def test_public_api_functions_name_the_bad_argument():
    """Before: AttributeError, ZeroDivisionError or IndexError deep inside (or nothing, for NaN)."""
    import re

    for call, kind, message in api_cases():
        with pytest.raises(kind) as e:
            call()
        assert re.search(message, str(e.value)), (message, str(e.value))


def test_a_command_far_above_the_surface_is_refused_a_little_above_is_a_broach_test():
    from auv_sim.experiments.scenario import ScenarioError

    with pytest.raises(ScenarioError, match=r"\[command\] size_m commands 1e\+06 m above the surface"):
        load("pid-step").with_changes(command={"size_m": -1e6 - 15})
    load("pid-step").with_changes(command={"size_m": -20.0}, envelope={"max_depth_error_m": 50.0})  # tests/test_heading


def test_an_open_loop_run_beyond_the_rated_depth_is_refused(tmp_path, capsys):
    from auv_sim.cli import main

    assert main(["openloop", "--depth", "1e6", "--out", str(tmp_path / "o.csv")]) == 2
    assert "depth_m = 1e+06 m starts beyond the REMUS 100's rated 100 m" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()


def test_a_diverged_linear_plant_refuses_to_step_until_reset():
    """As the MuJoCo plant: the linear plant does not carry NaN on after PlantDiverged."""
    from auv_sim.vehicle.linear import from_coefficients
    from auv_sim.vehicle.linear_plant import LinearPlant

    p = LinearPlant(from_coefficients("prestero-table-9.3"))
    p.reset()
    p.x[0] = np.nan
    with pytest.raises(PlantDiverged, match="non-finite"):
        p.step(0.0)
    with pytest.raises(PlantDiverged, match="diverged earlier .*call reset"):
        p.step(0.0)
    p.reset(depth_m=1.0)
    assert p.step(0.0, 10).z == pytest.approx(1.0, abs=0.01)
