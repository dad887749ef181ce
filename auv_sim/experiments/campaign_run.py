"""Running a campaign: episodes in chunks, by local worker processes or Ray tasks, stored as they finish."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import numpy as np

from ..common.atomic import atomic_path
from ..common.errors import InputError
from ..common.interrupts import raise_if_interrupted
from .campaign import Campaign
from .campaign_store import Store


def run_episode(campaign: Campaign, grid_index: int, episode: int) -> dict:
    """One episode as a result row (metrics, not time histories); an interrupt propagates."""
    return _run_chunk(campaign, [(grid_index, episode)])[0]


def _row(campaign: Campaign, grid_index: int, episode: int, sc, values: dict, exp) -> dict:
    point = campaign.grid_points()[grid_index]
    row = {"grid": grid_index, "episode": episode, "seed": sc.seed, **{f"grid.{k}": _cell(v) for k, v in point.items()},
           **{f"vary.{k}": _cell(v) for k, v in values.items()}, "controller": sc.controller["name"]}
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

        row["fin_reversals_per_s"], row["rms_fin_rate_deg_s"] = fin_chatter(res["t"], res["fin_cmd"])
        drift = drift_history(res.telemetry)
        row["max_gain_drift"] = float(np.nanmax(drift)) if drift is not None and np.isfinite(drift).any() else math.nan
    row["simulated_s"] = float(res["t"][-1]) if len(res["t"]) else 0.0
    row["wall_s"] = exp.seconds
    return row


def _cell(v):
    return v if isinstance(v, (int, float, str, bool)) else json.dumps(v)


def _worker_init() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent takes Ctrl-C and stops the pool


def _run_chunk(campaign: Campaign, tasks: list[tuple[int, int]], batch: bool = True) -> list[dict]:
    """Rows of a chunk of (grid point, episode): episodes that can share a batched loop run together
    (``batch=False``: one at a time, for benchmarks)."""
    from .experiment import run_scenarios

    points = campaign.grid_points()
    drawn = [campaign.episode_scenario(i, points[g]) for g, i in tasks]
    exps = run_scenarios([sc for sc, _ in drawn], batch=batch, with_margins=False)
    return [_row(campaign, g, i, sc, values, exp) for (g, i), (sc, values), exp in zip(tasks, drawn, exps)]


def _run_ray(campaign: Campaign, chunks, store: "Store", bar, workers: int, address: str | None,
             batch: bool = True) -> None:
    """Chunks as Ray tasks (one CPU each) on the cluster at ``address``, or on a local Ray started
    here with ``workers`` CPUs; tasks return rows, which are stored as they come."""
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray needs Ray: pip install -e \".[ray]\"") from None
    started = not ray.is_initialized()
    if started:
        env = {"env_vars": {v: "1" for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}
        kwargs = {"address": address} if address else {"num_cpus": workers, "include_dashboard": False}
        ray.init(runtime_env=env, log_to_driver=False, **kwargs)
    try:
        task = ray.remote(num_cpus=1)(_run_chunk)
        campaign_ref = ray.put(campaign)
        pending = {task.remote(campaign_ref, c, batch): c for c in chunks}
        try:
            while pending:
                finished, _ = ray.wait(list(pending), num_returns=1, timeout=0.2)
                for ref in finished:
                    c = pending.pop(ref)
                    store.write_part(ray.get(ref))
                    if bar is not None:
                        bar.update(len(c))
                raise_if_interrupted()
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


def run_campaign(campaign: Campaign, out: Path, *, workers: int = 1, chunk: int = 32, progress: bool = True,
                 backend: str = "local", address: str | None = None, batch: bool = True) -> Path:
    """Run every (grid point, episode) not yet stored in ``out``; write ``results.parquet``.
    ``backend``: "local" (worker processes here) or "ray" (an existing cluster at ``address``, or a
    local Ray started with ``workers`` CPUs); the rows are the same either way."""
    if backend not in ("local", "ray"):
        raise InputError(f"--backend {backend!r} unknown; use local or ray")
    from concurrent.futures import ProcessPoolExecutor, wait, FIRST_COMPLETED
    import multiprocessing as mp

    store = Store(out, campaign)
    done = store.done()
    todo = [(g, i) for g in range(len(campaign.grid_points())) for i in range(campaign.episodes) if (g, i) not in done]
    chunks = [todo[k:k + chunk] for k in range(0, len(todo), chunk)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=campaign.name, unit="episode", file=sys.stderr)
    try:
        if backend == "ray":
            _run_ray(campaign, chunks, store, bar, max(1, workers), address, batch)
        elif workers <= 1:
            for c in chunks:
                store.write_part(_run_chunk(campaign, c, batch))
                if bar is not None:
                    bar.update(len(c))
                raise_if_interrupted()
        else:
            env = {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
            for v in env:
                os.environ[v] = "1"  # one BLAS thread per worker: OpenBLAS threads spin
            try:
                with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_worker_init) as pool:
                    pending = {pool.submit(_run_chunk, campaign, c, batch): c for c in chunks}
                    try:
                        while pending:
                            finished, _ = wait(pending, return_when=FIRST_COMPLETED, timeout=0.2)
                            for f in finished:
                                c = pending.pop(f)
                                store.write_part(f.result())
                                if bar is not None:
                                    bar.update(len(c))
                            raise_if_interrupted()
                    except BaseException:
                        for f in pending:
                            f.cancel()
                        raise
            finally:
                for v, old in env.items():
                    if old is None:
                        os.environ.pop(v, None)
                    else:
                        os.environ[v] = old
    finally:
        if bar is not None:
            bar.close()
    import pyarrow.parquet as pq

    table = store.table()
    path = Path(out) / "results.parquet"
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)
    return path
