"""The dm_control suite (auv_sim.suite), tested in dm_control's own style for every task: specs
conformed to, finite observations that share no memory, rewards in [0, 1], episodes that end at the
time limit (or with discount 0 on a broach or a divergence), determinism under a seed; dm_env's
conformance mixin; and MRAC through the environment against ``auv-sim run``."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import StepType, test_utils

from auv_sim import suite
from auv_sim.common.errors import InputError
from auv_sim.experiments import metrics
from auv_sim.experiments import scenario as scenario_module
from auv_sim.experiments.experiment import _prepare, run_scenario
from auv_sim.experiments.scenario import load
from auv_sim.suite import remus

TASKS = [task for _, task in suite.ALL_TASKS]
LIMITS_S = {"depth_step": 40.0, "depth_sequence": 120.0, "depth_step_uncertain": 40.0,
            "sine_disturbance": 60.0, "current": 60.0, "near_surface": 60.0}
DRAWING = ("depth_sequence", "depth_step_uncertain", "current")


def random_actions(env, seed: int):
    spec = env.action_spec()
    rng = np.random.default_rng(seed)
    while True:
        yield rng.uniform(spec.minimum, spec.maximum)


def test_all_tasks_are_listed():
    assert set(suite.ALL_TASKS) == {("remus", t) for t in LIMITS_S}


@pytest.mark.parametrize("task", TASKS)
def test_task_conforms_to_its_specs(task):
    """Observations, rewards and discounts against the specs for 300 random steps; rewards in [0, 1]."""
    env = suite.load("remus", task, task_kwargs={"random": 1})
    obs_spec, act_spec = env.observation_spec(), env.action_spec()
    assert act_spec.shape == (1,) and act_spec.maximum[0] == pytest.approx(math.radians(13.6), rel=1e-3)
    ts = env.reset()
    actions = random_actions(env, 1)
    for _ in range(300):
        for key, spec in obs_spec.items():
            spec.validate(ts.observation[key])
            assert np.isfinite(ts.observation[key]).all(), key
        if not ts.first():
            assert 0.0 <= ts.reward <= 1.0 and ts.discount in (0.0, 1.0)
        if ts.last():
            break
        ts = env.step(next(actions))


@pytest.mark.parametrize("task", TASKS)
def test_observation_arrays_do_not_share_memory(task):
    env = suite.load("remus", task, task_kwargs={"random": 0})
    first = env.reset().observation
    second = env.step(np.zeros(1)).observation
    for key in first:
        assert not np.shares_memory(first[key], second[key]), key


@pytest.mark.parametrize("task", TASKS)
def test_episode_ends_at_the_time_limit(task):
    """A held-level fin (MRAC would do better, but the point is the clock): the LAST step comes
    after time_limit / 0.02 s steps with discount 1, and the next step starts a new episode."""
    env = suite.load("remus", task, task_kwargs={"random": 0})
    policy = suite.controller_policy(env, "lqr")
    ts, steps = env.reset(), 0
    while not ts.last():
        ts = env.step(policy(ts))
        steps += 1
    assert steps == round(LIMITS_S[task] / 0.02) and ts.discount == 1.0
    assert env.physics.time() == pytest.approx(LIMITS_S[task])
    assert env.step(np.zeros(1)).step_type is StepType.FIRST


@pytest.mark.parametrize("task", TASKS)
def test_one_seed_one_trajectory(task):
    """Two environments with one seed under the same random actions give identical trajectories
    (over two episodes, so the draws of the second one are checked too); another seed gives another
    trajectory where the task draws anything."""
    def trajectory(seed):
        env = suite.load("remus", task, task_kwargs={"random": seed})
        actions, out = random_actions(env, 7), []
        for _ in range(2):
            ts = env.reset()
            for _ in range(600):  # 12 s: past the first command change at 10 s
                out.append(np.concatenate([np.ravel(v) for v in ts.observation.values()]))
                ts = env.step(next(actions))
        return np.array(out)

    a, b = trajectory(3), trajectory(3)
    np.testing.assert_array_equal(a, b)
    if task in DRAWING:
        assert not np.array_equal(a, trajectory(4))


def test_mrac_through_the_environment_is_auv_sim_run():
    """MRAC as a policy on depth_step, against run_scenario of mrac-step (what `auv-sim run` runs):
    the same trajectory at every physics step, so the same metrics. Fails if the environment's
    observations, command timing, fin or heading hold differ from the closed loop's."""
    env = suite.load("remus", "depth_step")
    policy = suite.controller_policy(env, "mrac")
    ts = env.reset()
    while not ts.last():
        ts = env.step(policy(ts))
    h = env.physics.history()
    exp = run_scenario(load("mrac-step"))
    r = exp.result
    np.testing.assert_array_equal(h["z"] - 15.0, r["z"])
    np.testing.assert_array_equal(h["fin"], r["fin"])
    np.testing.assert_array_equal(h["psi"], r["psi"])
    sc = env.task.scenario
    m = metrics.compute(h["t"], h["z"] - 15.0, sc.command.at(h["t"]), r["depth_ref"], h["fin"], r.fin_limit_rad,
                        h["theta"], step_time_s=sc.command.step_time_s, step_m=sc.command.final_m,
                        fin_cmd=h["fin_cmd"], roll=h["phi"], yaw=h["psi"],
                        drift=r.telemetry["gain_change_norm"])  # (the margins come from the run's telemetry)
    margins = [f.name for f in dataclasses.fields(metrics.RunMetrics)][-9:]  # the real and frozen-gain margins
    # chatter: the run's is its controller's command, which the plant's log holds one row later (its
    # first row is the command before the first control sample); the suite scores the logged command
    chatter = ["fin_reversals_per_s", "rms_fin_rate_deg_s"]
    np.testing.assert_array_equal(h["fin_cmd"][1:], r["controller_cmd"][:-1])
    ours = {k: v for k, v in m.as_dict().items() if k not in margins + chatter}
    assert ours == {k: v for k, v in exp.metrics.as_dict().items() if k not in margins + chatter}


def test_a_broach_ends_the_episode_with_discount_zero():
    """Full rise (delta_s < 0 pitches the bow up) from 15 m: the vehicle reaches the surface or pitches
    past 60 deg well before the limit; the episode ends there with discount 0 and finite observations."""
    env = suite.load("remus", "depth_step")
    lim = env.action_spec().minimum
    ts, steps = env.reset(), 0
    while not ts.last():
        ts = env.step(lim)
        steps += 1
    assert steps < 2000 and ts.discount == 0.0
    assert env.physics.failure.startswith(("broached", "left-envelope"))
    assert all(np.isfinite(v).all() for v in ts.observation.values())


def test_a_divergence_ends_the_episode_cleanly():
    """A 1e5 m/s current makes MuJoCo reset the data on the first step: the episode ends with
    discount 0 and the last finite state as its observation, the message naming the divergence."""
    sc = remus._base(40.0, disturbance={"current_ned_mps": [0.0, 1e5, 0.0]})
    env = remus.make(remus.DepthTask, sc, 40.0)
    env.reset()
    ts = env.step(np.zeros(1))
    assert ts.last() and ts.discount == 0.0
    assert env.physics.failure.startswith("diverged: non-finite state")
    assert all(np.isfinite(v).all() for v in ts.observation.values())


def test_bad_names_and_actions_are_refused_by_name():
    with pytest.raises(InputError, match="unknown domain 'cheetah'; known: remus"):
        suite.load("cheetah", "run")
    with pytest.raises(InputError, match="domain 'remus' has no task 'swim'; known: depth_step"):
        suite.load("remus", "swim")
    env = suite.load("remus", "depth_step")
    with pytest.raises(InputError, match="runs at 20 Hz; this environment's control step is 0.02 s"):
        suite.controller_policy(env, "pid", {"rate_hz": 20.0})
    env.reset()
    with pytest.raises(ValueError, match="one finite stern-plane angle"):
        env.step(np.array([math.nan]))


@pytest.mark.parametrize("action, match", [
    (0.05, r"shape \(\); expected \(1,\)"), (np.zeros((1, 1)), r"shape \(1, 1\); expected \(1,\)"),
    (np.zeros(2), r"shape \(2,\); expected \(1,\)"), (np.array([True]), "must be a number.*bool"),
    (np.array(["0.1"]), "must be a number"), (np.array([None]), "must be a number"),
    (np.array([math.inf]), "one finite stern-plane angle.*inf"), (np.array([-math.nan]), "finite.*nan"),
])
def test_the_action_contract_refuses_what_it_would_have_to_guess(action, match):
    """A wrong shape is never reshaped, a non-number or a non-finite angle never reaches the plant:
    each is a ValueError naming it, and the episode is left as it was."""
    env = suite.load("remus", "depth_step")
    env.reset()
    before = env.physics.raw_row()
    with pytest.raises(ValueError, match=match):
        env.step(action)
    np.testing.assert_array_equal(env.physics.raw_row(), before)


def test_an_action_beyond_the_fin_limit_is_clipped_and_counted():
    """5 rad (and -5 rad) step exactly as the limit does, each counted once; an action at the limit
    is not clipped; the count starts again at the next episode."""
    lim = suite.load("remus", "depth_step").action_spec().maximum
    runs = {}
    for name, scale in (("beyond", 5.0 / lim[0]), ("at", 1.0)):
        env = suite.load("remus", "depth_step")
        env.reset()
        for sign in (1.0, -1.0, 1.0):
            env.step(sign * scale * lim)
        runs[name] = (env.physics.history(), env.physics.actions_clipped)
        env.reset()
        assert env.physics.actions_clipped == 0
    np.testing.assert_array_equal(runs["beyond"][0]["z"], runs["at"][0]["z"])
    np.testing.assert_array_equal(runs["beyond"][0]["fin_cmd"], runs["at"][0]["fin_cmd"])
    assert runs["beyond"][1] == 3 and runs["at"][1] == 0


@pytest.mark.parametrize("task", TASKS)
def test_physics_copy_steps_as_the_original_and_apart_from_it(task):
    """dm_control's Physics.copy wrapped a bare MjData (AttributeError: no plant). Now: a copy made
    12 s into an episode (past the first command change, the task's draws applied) steps exactly as
    the original under the same fin commands, and stepping the copy leaves the original alone."""
    env = suite.load("remus", task, task_kwargs={"random": 2})
    env.reset()
    actions = random_actions(env, 5)
    for _ in range(600):
        env.step(next(actions))
    original = env.physics
    copy = original.copy()
    assert copy.plant is not original.plant and not np.shares_memory(copy.data.qpos, original.data.qpos)
    np.testing.assert_array_equal(copy.raw_row(), original.raw_row())
    frozen = original.raw_row()
    for physics in (copy, original):
        for a in (0.1, -0.2, 0.05):
            physics.set_control(a)
            physics.step(50)
        if physics is copy:
            np.testing.assert_array_equal(original.raw_row(), frozen)  # the copy's steps left it alone
    np.testing.assert_array_equal(copy.raw_row(), original.raw_row())
    np.testing.assert_array_equal(copy.history()["z"], original.history()["z"])
    assert original.copy(share_model=True).time() == original.time()


def _conformance_case(task):
    class Conformance(test_utils.EnvironmentTestMixin, absltest.TestCase):
        """dm_env's own conformance tests; the long sequence runs into a broach (full rise)."""

        def make_object_under_test(self):
            return suite.load("remus", task, task_kwargs={"random": 0})

        def make_action_sequence(self):
            for _ in range(2500):
                yield self.environment.action_spec().minimum

    Conformance.__name__ = Conformance.__qualname__ = f"TestDmEnvConformance_{task}"
    return Conformance


for _task in TASKS:
    globals()[f"TestDmEnvConformance_{_task}"] = _conformance_case(_task)


# 0.4.0's mrac-step (its trajectories set the envelope cases below: it pitches to 24.9 deg; the
# projected default's 19.5 deg stays inside 20 deg)
MRAC_STEP = (Path(scenario_module.__file__).parent / "scenarios" / "mrac-bounded-step.toml").read_text()


@pytest.mark.parametrize("envelope, command, status", [
    ("max_pitch_deg = 20.0", "", "left-envelope"),   # first row outside: between two control steps
    ("max_pitch_deg = 4.0", "", "left-envelope"),
    ("max_pitch_deg = 5.0", "", "left-envelope"),    # at a control step
    ("max_depth_error_m = 0.05", "", "left-envelope"),  # MRAC's 5.6 cm overshoot
    ("", "size_m = -16.0", "left-envelope"),         # up towards the surface: the default 60 deg first
    ("max_pitch_deg = 89.0", "size_m = -16.0", "broached"),  # up through the surface
])
def test_a_scenarios_envelope_ends_the_episode_where_auv_sim_run_ends_it(tmp_path, envelope, command, status):
    """mrac-step with an [envelope] of its own (a TOML file, as a user writes one), MRAC through the
    environment against run_scenario of the same file (what `auv-sim run <file>` runs): the episode
    ends at the env step holding the run's last row (its first row outside the envelope, found at
    the physics rate), with discount 0, reward 0, the run's status and message, and the same
    trajectory up to there."""
    text = MRAC_STEP + (f"\n[envelope]\n{envelope}\n" if envelope else "")
    if command:
        text = text.replace("size_m = 2.0", command)
    path = tmp_path / "mine.toml"
    path.write_text(text)
    sc = load(path)
    exp = run_scenario(sc)
    assert exp.status == status
    env = remus.make(remus.DepthTask, sc, sc.duration_s)
    policy = suite.controller_policy(env, "mrac", sc.controller.settings)
    ts, steps = env.reset(), 0
    while not ts.last():
        ts = env.step(policy(ts))
        steps += 1
    rows = len(exp.result["t"])  # the run's rows: up to its first row outside
    assert steps == -(-(rows - 1) // 2)  # the env step (two physics steps) that logged that row
    assert ts.discount == 0.0 and ts.reward == 0.0
    assert env.physics.failure == exp.error and env.physics.failure.startswith(exp.status + ":")
    h = env.physics.history()
    np.testing.assert_array_equal(h["z"][:rows] - 15.0, exp.result["z"])
    np.testing.assert_array_equal(h["theta"][:rows], exp.result["theta"])


def test_the_task_takes_the_engines_envelope_and_fin_limit(tmp_path):
    """The fin limit is the plant's as build_plant resolved it ([plant] fin_limit_deg here), and the
    envelope the one run_scenario gives the closed loop."""
    sc = load("mrac-step").with_changes(plant={"fin_limit_deg": 10.0}, envelope={"max_pitch_deg": 30.0})
    env = remus.make(remus.DepthTask, sc, 40.0)
    assert env.action_spec().maximum[0] == math.radians(10.0) == env.physics.plant.fin.config.limit_rad
    assert env.task.envelope == _prepare(sc).envelope
    assert env.task.envelope.max_pitch_rad == math.radians(30.0)


def test_the_uncertain_step_holds_the_nominal_speed_whatever_the_scale():
    """depth_step_uncertain re-trims the thrust to the nominal set's level-trim speed, as the scenarios'
    ``thrust = "trim"`` does: over a 40 s LQR episode at a scale far from 1 the mean surge speed is the
    nominal 1.54 m/s, not U / sqrt(scale) (1.35 m/s at x1.3, 1.84 at x0.7) as at constant thrust."""
    from auv_sim.vehicle.trim import level_trim

    for seed in range(40):
        env = suite.load("remus", "depth_step_uncertain", task_kwargs={"random": seed})
        ts = env.reset()
        if abs(env.task.scale - 1.0) > 0.2:
            break
    else:
        pytest.fail("no scale beyond 1 +- 0.2 in 40 seeds")
    policy = suite.controller_policy(env, "lqr")
    while not ts.last():
        ts = env.step(policy(ts))
    u = env.physics.history()["u"]
    nominal = level_trim(env.task.nominal).u_mps
    assert abs(np.mean(u[len(u) // 2:]) - nominal) < 0.01 * nominal, (env.task.scale, np.mean(u))


def test_the_fin_observation_and_the_effort_reward_read_the_fin_column():
    """The observation fin_rad is the plant's fin angle and the reward's effort term sees it: a full
    fin for 2 s leaves fin_rad at the limit (as the physics history says) and the reward below the
    tracking term alone. (The log row grew an rpm column at its end in 0.6.0; a read from the row's
    end took rpm, 0, for the fin.)"""
    env = suite.load("remus", "depth_step", task_kwargs={"random": 0})
    ts = env.reset()
    lim = env.action_spec().maximum
    for _ in range(100):
        ts = env.step(lim)
    fin = env.physics.history()["fin"][-1]
    assert fin == pytest.approx(float(lim[0]), rel=1e-3)
    assert float(ts.observation["fin_rad"]) == fin
    assert ts.reward < 0.85  # (4 + effort) / 5 of the tracking term, effort = 0 at the full fin
