"""The one engine (auv_sim/experiments/engine.py): a single run and a batch go through the same loop
function, every plant kind (the native batch, the NumPy backend, the linear plant) runs through it
and gives what a plain loop over the plant gives, a scalar-only controller runs inside a batch, and
the native batch's decoding and its refusal of a foreign passive callback."""

import math

import mujoco
import numpy as np
import pytest

from auv_sim.controllers.base import Controller, ControllerBatch
from auv_sim.controllers.pid import CascadePID
from auv_sim.experiments import engine
from auv_sim.experiments.closed_loop import Envelope, run_closed_loop, run_closed_loop_batch
from auv_sim.experiments.experiment import _prepare, design_model, run_scenario, run_scenarios
from auv_sim.experiments.scenario import load
from auv_sim.experiments.signals import DepthCommand
from auv_sim.vehicle import coefficients, linear
from auv_sim.vehicle.batch import PlantBatch
from auv_sim.vehicle.linear_plant import LinearPlant
from auv_sim.vehicle.plant import PlantMisuse, RemusPlant


@pytest.fixture
def spy(monkeypatch):
    """Every call of engine.run_episodes: (plant batch class, scalar controller?, episodes)."""
    calls, real = [], engine.run_episodes

    def run_episodes(plants, controller, *a, **k):
        calls.append((type(plants), not isinstance(controller, ControllerBatch), plants.n))
        return real(plants, controller, *a, **k)

    monkeypatch.setattr(engine, "run_episodes", run_episodes)
    return calls


def test_a_single_run_and_a_batch_go_through_the_one_engine(spy):
    """run_scenario (auv-sim run, the study) is a batch of one stepped by the scalar controller;
    run_scenarios (campaigns, replay) a batch stepped by the ControllerBatch; both are one call of
    engine.run_episodes. Fails if either path kept a loop of its own."""
    sc = load("pid-step").with_changes(scenario={"duration_s": 12.0})
    one = run_scenario(sc, with_margins=False)
    assert spy == [(PlantBatch, True, 1)]
    two = run_scenarios([sc, sc.with_changes(plant={"scale": {"hydrodynamic": 1.2}})], with_margins=False)
    assert spy[1:] == [(PlantBatch, False, 2)]
    assert one.status == two[0].status == "ok"
    np.testing.assert_array_equal(one.result["z"], two[0].result["z"])  # PID: the same bits either way


def plain_loop(plant, ctrl, command: DepthCommand, duration_s: float, start_m: float):
    """The closed loop written out over the plant's own API: sample, control, hold over the period
    (the last one partial), one advance per period. Returns the log and the commands."""
    dt = plant.timestep_s
    n_sub, n = round(ctrl.period_s / dt), round(duration_s / dt)
    plant.reset(depth_m=start_m)
    ctrl.reset()
    log = np.empty((n + 1, plant.LOG_WIDTH))
    plant.log_state(log[0])
    k, us = 0, []
    while True:
        w, q, z, theta = plant.depth_plane(log[k])
        t = float(log[k, 0])
        us.append(ctrl.control(t, np.array([w, q, z - start_m, theta]), float(command(t))))
        if k == n:
            return log, us
        m = min(n_sub, n - k)
        plant.advance(us[-1], m, log[k + 1:k + 1 + m])
        k += m


@pytest.mark.parametrize("kind", ["native", "numpy", "linear"])
def test_every_plant_kind_runs_through_the_engine_as_a_plain_loop(spy, kind):
    """PID for 3.01 s (the last control period partial) on each plant kind: the engine's batch of one
    (PlantBatch for the native plant, SteppedPlants around the others' own stepper) logs exactly
    the rows and holds exactly the commands of the plain loop above. Fails if the engine samples,
    holds or decodes differently from the plant's own depth_plane and advance."""
    model = linear.from_coefficients("prestero-appb")
    ctrl = CascadePID(model)
    command = DepthCommand(size_m=2.0, time_s=0.5)
    plant = LinearPlant(model) if kind == "linear" else RemusPlant(backend=kind)
    with plant:
        res = run_closed_loop(plant, ctrl, command, 3.01, start_depth_m=15.0)
        log, us = plain_loop(plant, ctrl, command, 3.01, 15.0)
    assert spy == [(PlantBatch if kind == "native" else engine.SteppedPlants, True, 1)]
    s = plant.signals(log)
    np.testing.assert_array_equal(res["z"], s["z"] - 15.0)
    np.testing.assert_array_equal(res["theta"], s["theta"])
    np.testing.assert_array_equal(res["fin"], s["fin"])
    held = np.minimum(np.arange(len(log)) // 2, len(us) - 1)
    held[-1] = len(us) - 1
    np.testing.assert_array_equal(res["controller_cmd"], np.array(us)[held])


class ScalarPID(CascadePID):
    """PID without a vectorised step: the base class's batch, LoopedBatch."""

    batch = classmethod(Controller.batch.__func__)


def test_a_scalar_only_controller_runs_inside_a_batch(spy):
    """A controller with no batch of its own runs in a batch through LoopedBatch, each episode as
    it runs alone (the same bits), on the native batch and on linear plants (SteppedPlants)."""
    model = design_model(load("pid-step"))
    command = DepthCommand(size_m=2.0, time_s=0.5)
    for make in (lambda s: RemusPlant(coefficients.load("prestero-appb").scaled("hydrodynamic", s)),
                 lambda s: LinearPlant(linear.from_coefficients(coefficients.load("prestero-appb").scaled(
                     "hydrodynamic", s)))):
        plants = [make(s) for s in (0.8, 1.2)]
        ctrls = [ScalarPID(model), ScalarPID(model)]
        out = run_closed_loop_batch(plants, ctrls, [command] * 2, 4.0, disturbances=[load("pid-step").disturbance] * 2,
                                    references=[None] * 2, start_depths_m=[15.0] * 2, initials=[{}] * 2,
                                    envelopes=[Envelope()] * 2)
        for p, c, r in zip(plants, ctrls, out):
            alone = run_closed_loop(p, c, command, 4.0, start_depth_m=15.0)
            np.testing.assert_array_equal(alone["z"], r["z"])
            np.testing.assert_array_equal(alone["controller_cmd"], r["controller_cmd"])
            p.close()
    assert [c[1:] for c in spy if c[2] == 2] == [(False, 2), (False, 2)]


def test_the_native_batch_decodes_as_depth_plane_and_flags_the_envelope():
    """PlantBatch.state after a step is RemusPlant.depth_plane of each vehicle's last row (bit for
    bit, depth from the start), and the quick test flags a vehicle pitched past its envelope."""
    plants = [RemusPlant() for _ in range(3)]
    for i, p in enumerate(plants):
        p.reset(depth_m=15.0 + i, theta_rad=0.2 * i, w_mps=0.1 * i)
    batch = PlantBatch(plants, 21)
    batch.start[:] = 15.0
    batch.envelope[:] = engine.envelope_row(Envelope(max_pitch_rad=math.radians(8.0)))
    with batch:
        batch.log_state(0)
        batch.fin_cmd[:] = (0.1, -0.1, 0.05)
        flagged = batch.step(1, 20)
    for b, p in enumerate(plants):
        w, q, z, theta = p.depth_plane(batch.log[20, b])
        assert batch.state[b].tolist() == [w, q, z - 15.0, theta]
    assert flagged == 2 and batch.flag.tolist() == [0, 4, 4]  # 11.5 and 23 deg past 8 deg
    for p in plants:
        p.close()


def test_the_native_batch_refuses_a_foreign_passive_callback():
    """The bound C call checks MuJoCo's passive callback itself: replaced, nothing is stepped."""
    with RemusPlant() as p:
        p.reset(depth_m=15.0)
        batch = PlantBatch([p], 5)
        with batch:
            batch.log_state(0)
            ours = mujoco.get_mjcb_passive()
            mujoco.set_mjcb_passive(lambda m, d: None)
            try:
                with pytest.raises(PlantMisuse, match="callback was replaced"):
                    batch.step(1, 2)
            finally:
                mujoco.set_mjcb_passive(ours)
            assert p.t == 0.0
            assert batch.step(1, 2) == 0 and p.t == pytest.approx(0.02)


def test_a_scalar_controller_is_refused_for_many_episodes():
    parts = [_prepare(load("pid-step")) for _ in range(2)]
    plants = engine.plant_batch([p.plant for p in parts], 10)
    with pytest.raises(ValueError, match="scalar controller runs a batch of one"):
        engine.run_episodes(plants, parts[0].controller, [DepthCommand()] * 2, 9, 2, disturbances=[None] * 2,
                            starts_m=[15.0] * 2, initials=[{}] * 2, envelopes=[Envelope()] * 2)
    for p in parts:
        p.plant.close()


def test_the_one_row_decoder_is_the_signals_formulas():
    """RemusPlant.surge_roll_heading (the suite's u, roll and heading) against RemusPlant.signals on
    tumbled, drifting states: equal to rounding. Fails on a wrong sign or a swapped rotation entry."""
    rng = np.random.default_rng(3)
    with RemusPlant() as p:
        for _ in range(20):
            quat = rng.normal(size=4)
            p.set_state(rng.normal(size=3), quat, rng.normal(size=3), rng.normal(size=3))
            row = np.empty((1, p.LOG_WIDTH))
            p.log_state(row[0])
            s = p.signals(row)
            np.testing.assert_allclose(p.surge_roll_heading(row[0]), (s["u"][0], s["phi"][0], s["psi"][0]),
                                       rtol=1e-12, atol=1e-14)


def test_a_scalar_only_controller_alone_in_a_batch_takes_the_one_path(spy):
    """A batch of one whose controller has no batch of its own is stepped by the controller's own
    control (floats), with the bits of its single run."""
    model = design_model(load("pid-step"))
    command = DepthCommand(size_m=2.0, time_s=0.5)
    with RemusPlant() as p:
        (r,) = run_closed_loop_batch([p], [ScalarPID(model)], [command], 4.0, disturbances=[load("pid-step").disturbance],
                                     references=[None], start_depths_m=[15.0], initials=[{}], envelopes=[Envelope()])
        alone = run_closed_loop(p, ScalarPID(model), command, 4.0, start_depth_m=15.0)
    assert spy == [(PlantBatch, True, 1)] * 2
    np.testing.assert_array_equal(alone["z"], r["z"])
    assert alone.telemetry.keys() == r.telemetry.keys()
