"""Robustness campaigns: many episodes of a scenario over drawn uncertainty, run by local worker
processes, stored as Parquet parts that a rerun resumes, summarised in a report.

Spec (TOML, validated like scenarios)::

    [campaign]
    name = "pid-robustness"
    scenario = "pid-step"        # base scenario, name or path
    episodes = 1000
    seed = 0
    duration_s = 60.0            # optional override of the scenario's

    [vary]                       # each episode draws each entry independently
    "plant.scale.hydrodynamic" = { uniform = [0.7, 1.3] }
    "plant.fin_time_constant_s" = { normal = [0.1, 0.02], bounds = [0.05, 0.2] }
    "disturbance.sine_where" = { choice = ["fin", "pitch-moment"] }

    [grid]                       # optional: every episode runs once per combination, on the same draws
    scenario = ["pid-step", "lqr-step"]

Episode i's draws come from ``SeedSequence(seed, spawn_key=(i,))`` alone, so a row does not depend on
the number of workers or on which batch ran it; the scenario's own seed (sensor noise) comes from
the same sequence.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..common.atomic import atomic_path, output_folder, write_text
from ..common.errors import InputError
from ..common.interrupts import raise_if_interrupted
from ..common.tomldata import is_plain_name, read_named
from ..common.version import VERSION
from .scenario import load, merged

CAMPAIGN_DIR = Path(__file__).resolve().parents[2] / "campaigns"
MAX_EPISODES = 1_000_000
DISTRIBUTIONS = ("uniform", "normal", "choice")
STATUSES = ("ok", "not-settled", "diverged", "left-envelope", "interrupted")


class CampaignError(InputError):
    """A campaign spec or store is malformed; the message names the file, the table and the key."""


@dataclass(frozen=True)
class Campaign:
    name: str
    scenario: str
    episodes: int
    seed: int
    duration_s: float | None
    vary: dict[str, dict]
    grid: dict[str, list]
    path: Path | None = None
    text: str = field(default="", repr=False)

    @property
    def digest(self) -> str:
        """What a store's rows depend on: the spec as parsed and the package version."""
        blob = json.dumps({"campaign": [self.name, self.scenario, self.episodes, self.seed, self.duration_s],
                           "vary": self.vary, "grid": self.grid, "version": VERSION}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def grid_points(self) -> list[dict[str, Any]]:
        keys = list(self.grid)
        return [dict(zip(keys, combo)) for combo in itertools.product(*(self.grid[k] for k in keys))] or [{}]

    def draws(self, episode: int) -> tuple[dict[str, Any], int]:
        """(drawn values by key, scenario seed) of an episode, from its own SeedSequence."""
        ss = np.random.SeedSequence(self.seed, spawn_key=(episode,))
        rng = np.random.default_rng(ss)
        out = {}
        for key, dist in self.vary.items():
            if "uniform" in dist:
                lo, hi = dist["uniform"]
                out[key] = float(rng.uniform(lo, hi))
            elif "normal" in dist:
                mean, sd = dist["normal"]
                lo, hi = dist.get("bounds", (-math.inf, math.inf))
                v = float(rng.normal(mean, sd))
                for _ in range(1000):  # redraw outside the bounds (a truncated normal)
                    if lo <= v <= hi:
                        break
                    v = float(rng.normal(mean, sd))
                else:
                    v = float(min(max(v, lo), hi))
                out[key] = v
            else:
                choices = dist["choice"]
                out[key] = copy.deepcopy(choices[int(rng.integers(len(choices)))])
        scenario_seed = int(ss.generate_state(1, np.uint32)[0])
        return out, scenario_seed

    def episode_scenario(self, episode: int, point: dict[str, Any]):
        """The Scenario of one episode at one grid point."""
        values, scenario_seed = self.draws(episode)
        base = load(point.get("scenario", self.scenario))
        changes: dict = {"scenario": {"seed": scenario_seed, "name": f"{self.name}-{episode}"}}
        if self.duration_s is not None:
            changes["scenario"]["duration_s"] = self.duration_s
        for key, v in {**{k: v for k, v in point.items() if k != "scenario"}, **values}.items():
            changes = merged(changes, _nested(key, v))
        return base.with_changes(**changes), values


def _nested(key: str, value) -> dict:
    out: Any = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def load_campaign(name_or_path: "str | Path") -> Campaign:
    doc, p = read_named(name_or_path, CAMPAIGN_DIR, "campaign", CampaignError)
    return parse(doc, p, p.read_text(encoding="utf-8"))


def parse(doc: dict, path: Path | None = None, text: str = "") -> Campaign:
    where = str(path) if path else "<campaign>"
    unknown = sorted(set(doc) - {"campaign", "vary", "grid"})
    if unknown:
        raise CampaignError(f"{where}: unknown table(s) {', '.join(unknown)}; known: campaign, vary, grid")
    head = doc.get("campaign")
    if not isinstance(head, dict):
        raise CampaignError(f"{where}: [campaign] missing or not a table")
    known = {"name", "scenario", "episodes", "seed", "duration_s"}
    bad = sorted(set(head) - known)
    if bad:
        raise CampaignError(f"{where}: [campaign] unknown key(s) {', '.join(bad)}; known: {', '.join(sorted(known))}")
    name = head.get("name")
    if not is_plain_name(name):
        raise CampaignError(f"{where}: [campaign] name must be a plain name (it names files), got {name!r}")
    scenario = head.get("scenario")
    if not isinstance(scenario, str):
        raise CampaignError(f"{where}: [campaign] scenario must be a scenario name or path, got {scenario!r}")
    episodes, seed = head.get("episodes"), head.get("seed", 0)
    for key, v, lo in (("episodes", episodes, 1), ("seed", seed, 0)):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise CampaignError(f"{where}: [campaign] {key} must be an integer >= {lo}, got {v!r}")
    if episodes > MAX_EPISODES:
        raise CampaignError(f"{where}: [campaign] episodes = {episodes} is more than {MAX_EPISODES:,}")
    duration = head.get("duration_s")
    if duration is not None and (isinstance(duration, bool) or not isinstance(duration, (int, float))
                                 or not math.isfinite(duration) or duration <= 0):
        raise CampaignError(f"{where}: [campaign] duration_s must be a positive number, got {duration!r}")
    vary = doc.get("vary", {})
    if not isinstance(vary, dict):
        raise CampaignError(f"{where}: [vary] must be a table, got {vary!r}")
    for key, dist in vary.items():
        _check_distribution(where, key, dist)
    grid = doc.get("grid", {})
    if not isinstance(grid, dict):
        raise CampaignError(f"{where}: [grid] must be a table, got {grid!r}")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{where}: [grid] {key} must be a non-empty list, got {values!r}")
        if key in vary:
            raise CampaignError(f"{where}: [grid] {key} is also in [vary]")
    c = Campaign(name, scenario, episodes, seed, float(duration) if duration is not None else None,
                 copy.deepcopy(vary), copy.deepcopy(grid), path, text)
    for point in c.grid_points():  # every key and value must make a valid scenario: check before running
        try:
            c.episode_scenario(0, point)
        except InputError as e:
            raise CampaignError(f"{where}: episode 0 at {point or 'the base'}: {e}") from None
    return c


def _check_distribution(where: str, key: str, dist) -> None:
    def number(v):
        return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)

    if not isinstance(dist, dict) or len(set(dist) & set(DISTRIBUTIONS)) != 1:
        raise CampaignError(f"{where}: [vary] {key} must be a table with one of {', '.join(DISTRIBUTIONS)}, "
                            f"got {dist!r}")
    extra = sorted(set(dist) - set(DISTRIBUTIONS) - {"bounds"})
    if extra or ("bounds" in dist and "normal" not in dist):
        raise CampaignError(f"{where}: [vary] {key}: unknown key(s) {', '.join(extra) or 'bounds'} "
                            "(bounds go with normal)")
    if "uniform" in dist:
        v = dist["uniform"]
        if not (isinstance(v, list) and len(v) == 2 and all(map(number, v)) and v[0] < v[1]):
            raise CampaignError(f"{where}: [vary] {key}: uniform must be [low, high] with low < high, got {v!r}")
    elif "normal" in dist:
        v = dist["normal"]
        if not (isinstance(v, list) and len(v) == 2 and all(map(number, v)) and v[1] > 0):
            raise CampaignError(f"{where}: [vary] {key}: normal must be [mean, sd] with sd > 0, got {v!r}")
        b = dist.get("bounds", [-math.inf, math.inf])
        if not (isinstance(b, list) and len(b) == 2 and b[0] < b[1]
                and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in b)):
            raise CampaignError(f"{where}: [vary] {key}: bounds must be [low, high] with low < high, got {b!r}")
    else:
        v = dist["choice"]
        if not isinstance(v, list) or not v:
            raise CampaignError(f"{where}: [vary] {key}: choice must be a non-empty list, got {v!r}")


# -- running -------------------------------------------------------------------------------------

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


class Store:
    """A campaign's folder: the spec and its digest, and the results as Parquet parts written
    atomically as chunks finish (a rerun skips every episode already in a part)."""

    def __init__(self, folder: Path, campaign: Campaign | None = None):
        self.folder = Path(folder)
        self.parts = self.folder / "parts"
        if campaign is not None:
            self._bind(campaign)

    def _bind(self, campaign: Campaign) -> None:
        output_folder(self.folder, "--out")
        meta = self.folder / "campaign.json"
        if meta.exists():
            old = json.loads(meta.read_text(encoding="utf-8"))
            if old.get("digest") != campaign.digest:
                raise CampaignError(f"--out {self.folder}: holds campaign {old.get('name')!r} with another spec "
                                    f"(digest {old.get('digest')}, this one {campaign.digest}); use another folder")
        else:
            write_text(self.folder / "spec.toml", campaign.text)
            write_text(meta, json.dumps({"name": campaign.name, "digest": campaign.digest, "version": VERSION,
                                         "spec": str(campaign.path)}, indent=2))
        self.parts.mkdir(exist_ok=True)

    def campaign(self) -> Campaign:
        spec = self.folder / "spec.toml"
        if not spec.exists():
            raise CampaignError(f"{self.folder}: no campaign here (spec.toml missing)")
        import tomllib

        return parse(tomllib.loads(spec.read_text(encoding="utf-8")), spec, spec.read_text(encoding="utf-8"))

    def done(self) -> set[tuple[int, int]]:
        table = self.table()
        if table is None:
            return set()
        return set(zip(table.column("grid").to_pylist(), table.column("episode").to_pylist()))

    def write_part(self, rows: list[dict]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        first = min((r["grid"], r["episode"]) for r in rows)
        with atomic_path(self.parts / f"part-{first[0]:03d}-{first[1]:07d}-{os.getpid()}-{len(rows)}.parquet") as tmp:
            pq.write_table(pa.Table.from_pylist(rows), tmp)

    def table(self):
        """Every stored row, one per (grid, episode), sorted; None before the first part."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        files = sorted(self.parts.glob("part-*.parquet")) if self.parts.exists() else []
        if not files:
            return None
        table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="permissive")
        table = table.sort_by([("grid", "ascending"), ("episode", "ascending")])
        keys = list(zip(table.column("grid").to_pylist(), table.column("episode").to_pylist()))
        keep = [k for k in range(len(keys)) if k == 0 or keys[k] != keys[k - 1]]  # a chunk stored twice
        return table.take(keep)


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
