"""Running a campaign: episodes in chunks, by local worker processes or Ray tasks, stored as they finish."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..common import logs
from ..common.atomic import atomic_path
from ..common.errors import InputError
from ..common.interrupts import deferred_signals, raise_if_interrupted
from .campaign import Campaign
from .campaign_store import Store
from .campaign_workers import check_workers, leave_signals_to_parent, signals_blocked, useful_workers


def _row(campaign: Campaign, grid_index: int, episode: int, sc, values: dict, exp) -> dict:
    point = campaign.grid_points()[grid_index]
    row = {"grid": grid_index, "episode": episode, "seed": sc.seed, **{f"grid.{k}": _cell(v) for k, v in point.items()},
           **{f"vary.{k}": _cell(v) for k, v in values.items()}, "controller": sc.controller.name}
    status = exp.status
    m = exp.metrics
    if status == "ok" and m is not None and not math.isfinite(m.settling_time_s):
        status = "not-settled"
    row["status"], row["message"] = status, exp.error or ""
    for k, v in (m.as_dict() if m is not None else {}).items():
        row[k] = float(v)
    res = exp.result
    if m is None:  # a run that stopped early: what can still be said of it
        from .experiment import drift_history
        from .metrics import fin_chatter

        row["fin_reversals_per_s"], row["rms_fin_rate_deg_s"] = fin_chatter(res["t"], res["controller_cmd"])
        drift = drift_history(res.telemetry)
        row["max_gain_drift"] = float(np.nanmax(drift)) if drift is not None and np.isfinite(drift).any() else math.nan
    u = np.asarray(res["u"], dtype=float)  # the surge speed the episode really ran at (issue 17 item 6)
    row["mean_speed_mps"] = float(np.mean(u)) if u.size and np.isfinite(u).all() else math.nan
    row["simulated_s"] = float(res["t"][-1]) if len(res["t"]) else 0.0
    if sc.faults:  # how the loop recovers from the first fault (experiments/fault_metrics.py)
        from .fault_metrics import recovery

        rec = recovery(res["t"], res["z"], res["depth_cmd"], min(f.time_s for f in sc.faults),
                       complete=exp.status == "ok")
        row.update(rec.as_dict())
    row["wall_s"] = exp.seconds
    return row


def _cell(v):
    return v if isinstance(v, (int, float, str, bool)) else json.dumps(v)


def _run_chunk(campaign: Campaign, tasks: list[tuple[int, int]], batch: bool = True) -> list[dict]:
    """Rows of a chunk of (grid point, episode): episodes that can share a batched loop run together
    (``batch=False``: one at a time, for benchmarks)."""
    from .experiment import run_scenarios

    points = campaign.grid_points()
    drawn = [campaign.episode_scenario(i, points[g]) for g, i in tasks]
    exps = run_scenarios([sc for sc, _ in drawn], batch=batch, with_margins=False)
    return [_row(campaign, g, i, sc, values, exp) for (g, i), (sc, values), exp in zip(tasks, drawn, exps)]


class WorkersLost(RuntimeError):
    """Workers kept dying (killed from outside, out of memory) after the chunks were retried; what
    finished is stored and the same command resumes."""


POOL_RESTARTS = 2  # a pool whose worker died is replaced this many times before the campaign gives up


def _run_local(campaign: Campaign, chunks: list, store: Store, bar, workers: int, batch: bool) -> None:
    """Chunks in ``workers`` spawned processes, each stored as it finishes. A worker that dies breaks
    its pool (Python cannot tell which chunk killed it): the unfinished chunks run again in a new one."""
    env = {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    for v in env:
        os.environ[v] = "1"  # one BLAS thread per worker: OpenBLAS threads spin
    try:
        for restart in range(POOL_RESTARTS + 1):
            chunks = _run_pool(campaign, chunks, store, bar, workers, batch)
            if not chunks:
                return
        raise WorkersLost(f"worker processes died {POOL_RESTARTS + 1} times (killed from outside, or out of "
                          f"memory?); {sum(map(len, chunks))} episodes were not run")
    finally:
        for v, old in env.items():
            if old is None:
                os.environ.pop(v, None)
            else:
                os.environ[v] = old


def _run_pool(campaign: Campaign, chunks: list, store: Store, bar, workers: int, batch: bool) -> list:
    """One process pool over ``chunks``; returns the chunks lost to a worker's death. On an interrupt
    (or any error) the finished chunks are stored first, then the workers are killed: they ignore
    the group's signals and would otherwise finish their chunks."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(min(workers, len(chunks)), mp_context=mp.get_context("spawn"),
                               initializer=leave_signals_to_parent, initargs=(os.getpid(),))
    pending, lost = {}, []
    try:
        with signals_blocked():  # workers start with the group's signals held until they ignore them
            pending = {pool.submit(_run_chunk, campaign, c, batch): c for c in chunks}
        while pending:
            finished, _ = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            raise_if_interrupted()
            for f in finished:
                c = pending.pop(f)
                try:
                    rows = f.result()
                except BrokenProcessPool:
                    lost.append(c)
                    continue
                _store(store, bar, c, rows)
        if lost:  # the pool is broken: its other workers would finish chunks nobody collects
            _kill_workers(pool)
        return lost
    except BaseException:
        try:
            for f, c in pending.items():
                if f.done() and not f.cancelled() and f.exception() is None:
                    _store(store, bar, c, f.result())
        finally:  # a store that fails too (a full disk) must not leave the workers running
            _kill_workers(pool)
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _store(store: Store, bar, chunk: list, rows: list[dict]) -> None:
    store.write_part(rows)
    if bar is not None:
        bar.update(len(chunk))


def _kill_workers(pool) -> None:
    """SIGKILL the pool's workers (they ignore SIGTERM, which Python's own clean-up of a broken pool
    sends) and cancel what is queued."""
    kill = getattr(pool, "kill_workers", None)  # Python 3.14
    if kill is not None:
        kill()
    else:
        for p in list((getattr(pool, "_processes", None) or {}).values()):  # shutdown() sets it to None
            try:
                p.kill()
            except (OSError, ValueError):  # already gone, or closed
                pass
    pool.shutdown(wait=False, cancel_futures=True)


def run_campaign(campaign: Campaign, out: Path, *, workers: int | None = None, chunk: int = 32,
                 progress: bool = True, backend: str = "local", address: str | None = None,
                 batch: bool = True) -> Path:
    """Run every (grid point, episode) not yet stored in ``out``; write ``results.parquet``.
    ``backend``: "local" (worker processes here) or "ray" (an existing cluster at ``address``, or a
    local Ray started with ``workers`` CPUs); the rows are the same either way. ``workers``: at most
    the usable CPUs and the chunks (default: the usable CPUs; stderr says when it is capped).
    SIGINT, SIGTERM and SIGHUP stop it after storing what finished (:class:`Interrupted`)."""
    if backend not in ("local", "ray"):
        raise InputError(f"--backend {backend!r} unknown; use local or ray")
    check_workers(workers)  # before the folder is touched
    if backend == "ray":  # refused before the folder is touched
        from .campaign_ray import check_address, check_ray

        check_ray()
        if address:
            check_address(address)
    store = Store(out, campaign)
    done = store.done()
    todo = [(g, i) for g in range(len(campaign.grid_points())) for i in range(campaign.episodes) if (g, i) not in done]
    chunks = [todo[k:k + chunk] for k in range(0, len(todo), chunk)]
    n_workers, note = useful_workers(workers, len(chunks))
    if backend == "ray" and address:
        where = f"the Ray cluster at {address}"
    else:
        where = f"{n_workers} {'Ray ' if backend == 'ray' else ''}worker{'s' * (n_workers != 1)}"
        if note:
            logs.info(f"auv-sim: {note}")
    logs.info(f"{campaign.name}: {len(todo)} episodes to run on {where}"
              + (f" ({len(done)} already stored in {out})" if done else ""))
    bar = None
    if progress and todo:
        bar = logs.progress_bar(total=len(todo), desc=campaign.name, unit="episode")
    try:
        with deferred_signals():
            if not todo:
                pass
            elif backend == "ray":
                from .campaign_ray import run_ray

                run_ray(campaign, chunks, lambda c, rows: _store(store, bar, c, rows), n_workers, address,
                        batch)
            elif n_workers == 1:
                for c in chunks:
                    _store(store, bar, c, _run_chunk(campaign, c, batch))
                    raise_if_interrupted()
            else:
                _run_local(campaign, chunks, store, bar, n_workers, batch)
    finally:
        if bar is not None:
            bar.close()
    import pyarrow.parquet as pq

    table = store.table()
    path = Path(out) / "results.parquet"
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path
