"""Robustness campaigns: the spec (what a campaign draws and over which grid) and each episode's
scenario. Running is in campaign_run, the results folder in campaign_store, the summary in
campaign_report.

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import campaigns
from ..common.errors import InputError
from ..common.tomldata import is_plain_name, read_named
from ..common.version import VERSION
from .scenario import load, merged

CAMPAIGN_DIR = Path(campaigns.__file__).parent  # campaigns/ installs as auv_sim.campaigns (editable or not)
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
