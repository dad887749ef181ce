"""The closed loop over a batch of vehicles: :func:`closed_loop.run_closed_loop` for many episodes at
once, one native call stepping every vehicle over a control period and one vectorised controller
step for all of them, so the Python cost of a control period is shared by the whole batch.

Each episode gets what it would get alone: its own plant, controller, command, disturbances,
envelope and start; its outcome is a :class:`RunResult`, or the error it would raise alone
(``ClosedLoopDiverged``/``LeftEnvelope`` with ``partial``). An interrupt stops the whole batch.
"""

from __future__ import annotations

import math

import numpy as np

from ..common.interrupts import deferred_signals, raise_if_interrupted
from ..vehicle.batch import PlantBatch
from ..vehicle.openloop import step_count
from .closed_loop import (ClosedLoopDiverged, Envelope, _check_log, _result, apply_sine_input, control_steps,
                          control_substeps)
from .signals import DepthCommand, Disturbances


def depth_planes(rows: np.ndarray) -> np.ndarray:
    """:meth:`RemusPlant.depth_plane` of raw rows (n, LOG_WIDTH) as (n, 4) [w, q, z, theta], the
    same arithmetic (math.asin per row, as the scalar path)."""
    w0, x, y, z = rows[:, 4], rows[:, 5], rows[:, 6], rows[:, 7]
    vx, vy, vz = rows[:, 8], rows[:, 9], rows[:, 10]
    s = np.minimum(1.0, 2.0 * (w0 * y - x * z))
    s = np.maximum(-1.0, s)
    out = np.empty((len(rows), 4))
    out[:, 0] = 2.0 * (x * z + w0 * y) * vx + 2.0 * (y * z - w0 * x) * vy + (1.0 - 2.0 * (x * x + y * y)) * vz
    out[:, 1] = rows[:, 12]
    out[:, 2] = rows[:, 3]
    out[:, 3] = [math.asin(v) for v in s.tolist()]
    return out


def run_closed_loop_batch(plants, controllers, commands: list[DepthCommand], duration_s: float, *,
                          disturbances: list[Disturbances], references: list, start_depths_m: list[float],
                          initials: list[dict], envelopes: list[Envelope]) -> list:
    """Run episode b (plant ``plants[b]``, controller ``controllers[b]``, ...) for ``duration_s``; the
    plants are native RemusPlants with one timestep and the controllers one class with equal
    settings. Returns, per episode, its RunResult or its ClosedLoopDiverged (``partial`` attached)."""
    nb = len(plants)
    dt = plants[0].timestep_s
    n_sub = control_substeps(controllers[0].period_s, dt)
    n = step_count(duration_s, dt)
    n_ctrl = control_steps(n, n_sub)  # the last period may be partial, as alone
    cbatch = type(controllers[0]).batch(controllers)
    batch = PlantBatch(plants, n + 1)
    raw = batch.log
    u_log = np.full((n_ctrl, nb), np.nan)
    ref_log = np.full((n_ctrl, nb), np.nan)
    tele: dict[str, np.ndarray] = {}
    start = np.asarray(start_depths_m, dtype=float)
    max_err = np.array([e.max_depth_error_m for e in envelopes])
    max_pitch = np.array([e.max_pitch_rad for e in envelopes])
    surface = np.array([e.surface for e in envelopes])
    noisy = [b for b, d in enumerate(disturbances) if not d.is_quiet()]  # measured through Disturbances.measure
    for p, d in zip(plants, disturbances):
        apply_sine_input(p, d)
    active = np.ones(nb, dtype=bool)
    logged = np.zeros(nb, dtype=int)  # rows fully written, per vehicle
    steps = np.zeros(nb, dtype=int)  # control steps taken, per vehicle
    errors: dict[int, ClosedLoopDiverged] = {}
    lo, hi = np.zeros(nb), np.zeros(nb)
    groups: dict[DepthCommand, list[int]] = {}
    for b, c in enumerate(commands):
        groups.setdefault(c, []).append(b)
    command_groups = [(c, np.array(idx)) for c, idx in groups.items()]

    def stop(b: int, err: ClosedLoopDiverged, rows: int) -> None:
        active[b] = False
        logged[b] = rows
        errors[b] = err

    with batch, deferred_signals(), np.errstate(over="ignore", invalid="ignore"):
        for p, d, init, z0 in zip(plants, disturbances, initials, start):
            p.reset(depth_m=float(z0), **(init or {}))
            d.reset()
        cbatch.reset()
        batch.log_state(0)
        logged[:] = 1
        k, j = 0, 0
        while True:
            rows = raw[k]
            t = float(rows[0, 0])
            truth = depth_planes(rows)
            truth[:, 2] -= start
            x = truth.copy() if noisy else truth
            cmd = np.empty(nb)
            for c, idx in command_groups:  # every vehicle's clock is the same: one dt, reset to 0
                cmd[idx] = float(c(t))
            bad = active & ~np.isfinite(truth.sum(axis=1) + cmd)
            for b in (np.flatnonzero(bad) if bad.any() else ()):
                stop(b, ClosedLoopDiverged(f"non-finite state or command at t = {t:.3f} s: [w q z theta] = "
                                           f"{truth[b].tolist()}, command {cmd[b]}"), k + 1)
            for b in noisy:
                if active[b]:
                    x[b] = disturbances[b].measure(x[b], float(rows[b, 0]))
            u = cbatch.control(t, x, cmd)
            bad = active & ~np.isfinite(u)
            for b in (np.flatnonzero(bad) if bad.any() else ()):
                stop(b, ClosedLoopDiverged(f"{controllers[b].name}: non-finite fin command at t = {t:.3f} s"), k + 1)
            u_log[j] = u
            ref = cbatch.reference_depth()
            if ref is not None:
                ref_log[j] = ref
            for key, v in cbatch.telemetry().items():
                if key not in tele:
                    tele[key] = np.full((n_ctrl, nb), np.nan)
                tele[key][j] = v
            steps[active] = j + 1
            j += 1
            lo, hi = np.minimum(lo, cmd), np.maximum(hi, cmd)
            if k == n or not active.any():
                break
            dz, theta = truth[:, 2], truth[:, 3]
            left = active & ((np.abs(theta) > max_pitch) | (lo - dz > max_err) | (dz - hi > max_err)
                             | (surface & (dz + start < 0.0)))
            for b in (np.flatnonzero(left) if left.any() else ()):
                found = _check_log(plants[b], raw[:logged[b], b], commands[b], start[b], envelopes[b])
                if found is not None:
                    i, message, kind = found
                    stop(b, kind(message), i + 1)
            if not active.any():
                break
            raise_if_interrupted()
            m = n_sub if k + n_sub <= n else n - k
            for b, err in batch.advance(u, active, k + 1, m).items():
                stop(b, ClosedLoopDiverged(str(err)), k + 1)  # as alone: the failing period's rows are dropped
            k += m
            logged[active] = k + 1
        for b in np.flatnonzero(active):
            found = _check_log(plants[b], raw[:, b], commands[b], start[b], envelopes[b])
            if found is not None:
                i, message, kind = found
                stop(b, kind(message), i + 1)
    out = []
    for b in range(nb):
        rows = logged[b] if b in errors else n + 1
        err = errors.get(b)
        series = {key: v[:, b].copy() for key, v in tele.items()}
        u_b, ref_b = u_log[:, b].copy(), ref_log[:, b].copy()
        for v in (*series.values(), u_b, ref_b):
            v[steps[b]:] = np.nan  # nothing after the episode's last control step, as alone
        res = _result(plants[b], np.ascontiguousarray(raw[:rows, b]), u_b, ref_b, series, n_sub, n, commands[b], references[b], dt, float(start[b]), controllers[b].fin_limit_rad,
                      err is None, str(err) if err is not None else "")
        if err is not None:
            err.partial = res
            out.append(err)
        else:
            out.append(res)
    return out
