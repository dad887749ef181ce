"""Batched episodes: a vehicle in a batch follows exactly the trajectory it follows alone in a batch
of one (whatever the batch around it), agrees with the one-at-a-time closed loop, and a batch
member that diverges or leaves its envelope ends as it would alone, without disturbing the rest."""

import numpy as np
import pytest

from auv_sim.experiments.experiment import run_scenario, run_scenarios
from auv_sim.experiments.loop_margins import REAL_KEYS
from auv_sim.experiments.scenario import load
from auv_sim.controllers.base import LoopedBatch

SCALES = (0.7, 1.3, 1.0, 0.85, 1.17)


def episodes(name: str, duration_s: float, scales=SCALES, **changes):
    base = load(name)
    return [base.with_changes(scenario={"duration_s": duration_s, "name": f"{name}-{s}"},
                              plant={"scale": {"hydrodynamic": s}}, **changes) for s in scales]


def same(a, b, tol: float = 0.0) -> float:
    """Largest difference between two experiments' signals and telemetry (angles wrapped); asserts
    equal statuses, lengths and NaN patterns."""
    assert a.status == b.status and a.error == b.error
    worst = 0.0
    for part in ("signals", "telemetry"):
        sa, sb = getattr(a.result, part), getattr(b.result, part)
        assert sa.keys() == sb.keys()
        for k in sa:
            x, y = sa[k], sb[k]
            assert x.shape == y.shape, k
            assert (np.isnan(x) == np.isnan(y)).all(), k
            d = np.abs(x - y)
            if tol and k in REAL_KEYS:  # the real loop's margins: central differences of the law show the
                # trajectories' rounding at about 1e-8 relative (docs/controllers.md, "Margins of the real loop")
                assert np.nanmax(d / np.maximum(1.0, np.abs(y)), initial=0.0) <= 1e-6, k
                continue
            if k in ("phi", "psi"):
                d = np.abs(np.angle(np.exp(1j * (x - y))))
            worst = max(worst, float(np.nanmax(d, initial=0.0)))
    assert worst <= tol, worst
    return worst


@pytest.mark.parametrize("name", ["pid-step", "lqr-step", "mrac-step", "nn-mrac-step"])
def test_an_episode_is_the_same_in_any_batch(name):
    """60 s, five hydrodynamic scales in one batch, against each alone (a batch of one) and the batch
    reversed: bit for bit. Fails if a vectorised step mixes up vehicles (a parameter, a state or a
    mask of the wrong row) or does arithmetic that depends on the batch around a row."""
    scs = episodes(name, 60.0)
    together = run_scenarios(scs)
    reverse = run_scenarios(scs[::-1])[::-1]
    for sc, t, r in zip(scs, together, reverse):
        (alone,) = run_scenarios([sc])
        same(t, alone)
        same(t, r)
    peaks = [float(np.max(e.result["z"])) for e in together]
    assert len(set(peaks)) == len(peaks)  # the members really differ: each its own plant


@pytest.mark.parametrize("name, duration_s, tol", [
    ("pid-step", 60.0, 0.0),      # the same operations in the same order: identical
    ("lqr-step", 60.0, 0.0),
    ("mrac-step", 60.0, 1e-9),    # NumPy's dot against ordered sums: rounding only (7e-13 measured)
    ("nn-mrac-step", 60.0, 1e-9),
])
def test_a_batch_agrees_with_the_one_at_a_time_loop(name, duration_s, tol):
    """Batched against run_scenario, 60 s. MRAC and NN-MRAC sum their small products in another order
    (BLAS dot against controllers.base.rowdot). In 0.2.0 the yaw departure and the old law's fin
    chatter amplified that rounding to 1e-2 m by 60 s; with the heading hold and the bounded law it
    stays below 1e-12."""
    scs = episodes(name, duration_s, scales=SCALES[:3])
    for sc, b in zip(scs, run_scenarios(scs)):
        same(run_scenario(sc), b, tol)


def test_a_departure_in_a_batch_ends_that_episode_alone():
    """nn-mrac-paper-offline-step leaves its envelope (pitch past 60 deg) at a time that depends on the
    plant: each batch member stops at its own time with the status, message and partial record it
    gets alone (one at a time: status, message and length; a batch of one: every value), and the
    members that stay in are not disturbed."""
    scs = episodes("nn-mrac-paper-offline-step", 40.0, scales=(0.7, 1.0, 1.3))
    batch = run_scenarios(scs)
    assert "left-envelope" in [e.status for e in batch]
    for sc, b in zip(scs, batch):
        alone = run_scenario(sc)
        assert alone.status == b.status and alone.error == b.error
        assert len(alone.result["t"]) == len(b.result["t"])
        same(run_scenarios([sc])[0], b)


def test_a_diverging_member_reports_as_alone():
    """A 1e5 m/s current makes MuJoCo reset the data on the first step: in a batch with sane
    plants that member is "diverged" with the message (MuJoCo's warning quoted) it gets alone, and
    the others finish with their own results."""
    good = load("pid-step").with_changes(scenario={"duration_s": 12.0})
    bad = good.with_changes(scenario={"name": "torrent"}, disturbance={"current_ned_mps": [0.0, 1e5, 0.0]},
                            envelope={"max_depth_error_m": 1e9, "max_pitch_deg": 90.0})
    other = good.with_changes(plant={"scale": {"hydrodynamic": 1.2}})
    batch = run_scenarios([good, bad, other])
    assert [e.status for e in batch] == ["ok", "diverged", "ok"]
    assert "MuJoCo reset the data: bad qacc" in batch[1].error
    for sc, b in zip((good, bad, other), batch):
        same(run_scenario(sc), b)  # PID: the same bits as one at a time


def test_the_looped_fallback_is_each_controllers_own_step():
    """A controller without a vectorised step (the base class's default) runs through LoopedBatch:
    for PID it gives the vectorised PIDBatch's commands exactly."""
    from auv_sim.experiments.experiment import _prepare

    parts = [_prepare(sc) for sc in episodes("pid-step", 15.0, scales=SCALES[:3])]
    ctrls = [p.controller for p in parts]
    vec, looped = type(ctrls[0]).batch(ctrls), LoopedBatch(ctrls)
    vec.reset()
    looped.reset()
    rng = np.random.default_rng(0)
    for k in range(200):
        x = rng.normal(0, [0.1, 0.05, 1.0, 0.1], (3, 4))
        cmd = np.full(3, 2.0)
        assert np.array_equal(vec.control(k * 0.02, x, cmd), looped.control(k * 0.02, x, cmd))
    for p in parts:
        p.plant.close()


def test_big_batches_are_split_by_memory(monkeypatch):
    """A group whose log would pass MAX_BATCH_ROWS runs as several batches, with the same results."""
    from auv_sim.experiments import experiment

    scs = episodes("pid-step", 20.0, scales=SCALES[:3])
    whole = run_scenarios(scs)
    monkeypatch.setattr(experiment, "MAX_BATCH_ROWS", 2 * 2001)  # two 20 s vehicles per batch
    calls = []
    real = experiment._run_batch
    monkeypatch.setattr(experiment, "_run_batch", lambda s, *a: calls.append(len(s)) or real(s, *a))
    split = run_scenarios(scs)
    assert calls == [2, 1]
    for a, b in zip(whole, split):
        same(a, b)


def test_noisy_members_measure_as_alone():
    """Sensor noise (seeded per scenario) in a batch with a quiet member: PID, the same bits as alone."""
    noisy = load("pid-step").with_changes(scenario={"duration_s": 20.0},
                                          disturbance={"noise_depth_m": 0.02, "noise_pitch_deg": 0.2})
    scs = [noisy, noisy.with_changes(scenario={"seed": 5}), load("pid-step").with_changes(scenario={"duration_s": 20.0})]
    for sc, b in zip(scs, run_scenarios(scs)):
        same(run_scenario(sc), b)
