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

    [requirements]               # optional: bounds every grid point must meet (experiments/requirements.py)
    failure_rate = { max = 0.0 }
    "settling_time_s.p95" = { max = 15.0 }

Episode i's draws come from ``SeedSequence(seed, spawn_key=(i,))`` alone, so a row does not depend on
the number of workers or on which batch ran it; the scenario's own seed (sensor noise) comes from
the same sequence. A ``normal`` with ``bounds`` is sampled exactly as the truncated normal (inverse
CDF of one uniform draw; ``DRAWS_VERSION`` 2: the rejection sampler of 0.3.0 drew otherwise), and
its bounds must hold at least ``MIN_BOUNDS_MASS`` of the normal's mass.

``parse`` validates the space of draws, not one draw: every base scenario at every distinct grid
value, both ends of every uniform and of every normal's bounds (mean +- 10 sd where unbounded), every
choice; an error names the ``[vary]`` or ``[grid]`` key and the value.
"""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .. import campaigns
from ..common.errors import InputError
from ..common.tomldata import is_plain_name, named_path, read_named
from ..common.version import VERSION
from . import campaign_faults
from .scenario import load, merged
from .schema import FrozenTable

CAMPAIGN_DIR = Path(campaigns.__file__).parent  # campaigns/ installs as auv_sim.campaigns (editable or not)
MAX_RUNS = 1_000_000        # runs (episodes x grid points) in one store
MAX_GRID_POINTS = 10_000
DRAWS_VERSION = 2               # bump when the same spec draws other values (in the store's digest)
UNBOUNDED_SD = 10.0             # an unbounded normal is validated at mean +- this many sd
MIN_BOUNDS_MASS = 1e-3          # a normal's bounds must hold at least this share of its mass
DISTRIBUTIONS = ("uniform", "normal", "choice")
STATUSES = ("ok", "not-settled", "diverged", "left-envelope", "interrupted", "controller-failed")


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
    # aggregate -> bound (read-only, experiments/requirements.py); the rows do not depend on it
    requirements: Mapping[str, Mapping[str, float]] = field(default_factory=FrozenTable)
    # the working folder the spec was read in: a relative plug-in file in [grid] or [vary]
    # controller.name is found from it, in every worker and on resume, report and replay (a relative
    # base scenario path is read from the current folder at each use)
    workdir: Path = field(default_factory=Path.cwd, repr=False, compare=False)

    @property
    def spec_digest(self) -> str:
        """The spec as parsed (what ``spec.toml`` says), without what it refers to."""
        return _digest({"campaign": [self.name, self.scenario, self.episodes, self.seed, self.duration_s],
                        "vary": self.vary, "grid": self.grid})

    @functools.cached_property
    def inputs(self) -> dict[str, str]:
        """A digest of each thing a row depends on, by label: the spec, every base scenario as
        parsed, every coefficient set and NN-MRAC weights file they use, the draws and the version."""
        return input_digests(self)

    @property
    def digest(self) -> str:
        """What a store's rows depend on, in one: the digests of :attr:`inputs`."""
        return _digest(self.inputs)

    @property
    def bases(self) -> list[str]:
        """The base scenarios: the [grid] scenarios, or the spec's one."""
        return list(dict.fromkeys(self.grid.get("scenario", [self.scenario])))

    @property
    def total(self) -> int:
        """Rows of a complete store: episodes x grid points."""
        return self.episodes * math.prod(len(v) for v in self.grid.values())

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
            elif "normal" in dist and "bounds" in dist:
                out[key] = _truncated_normal(dist["normal"], dist["bounds"], float(rng.uniform()))
            elif "normal" in dist:
                mean, sd = dist["normal"]
                out[key] = float(rng.normal(mean, sd))
            else:
                choices = dist["choice"]
                out[key] = copy.deepcopy(choices[int(rng.integers(len(choices)))])
        scenario_seed = int(ss.generate_state(1, np.uint32)[0])
        return out, scenario_seed

    def episode_scenario(self, episode: int, point: dict[str, Any]):
        """The Scenario of one episode at one grid point."""
        values, scenario_seed = self.draws(episode)
        sc, unused = self._scenario(point.get("scenario", self.scenario),
                                    {**{k: v for k, v in point.items() if k != "scenario"}, **values},
                                    scenario_seed, f"{self.name}-{episode}", unused=True)
        return sc, campaign_faults.recorded(values, unused)

    def _scenario(self, base: str, values: dict[str, Any], seed: int, name: str, unused: bool = False):
        """The scenario of ``values`` on ``base`` (and, with ``unused``, the fault draws that applied
        nowhere: experiments/campaign_faults.py)."""
        changes: dict = {"scenario": {"seed": seed, "name": name}}
        if self.duration_s is not None:
            changes["scenario"]["duration_s"] = self.duration_s
        for key, v in values.items():
            if key == "controller.name" and isinstance(v, str):
                from auv_sim.controllers.plugins import absolute

                v = absolute(v, self.workdir)
            if not campaign_faults.is_fault_key(key):
                changes = merged(changes, _nested(key, v))
        b = _base(base)
        changes, not_applied = campaign_faults.apply(changes, values, b.raw)
        sc = b.with_changes(**changes)
        return (sc, not_applied) if unused else sc


def _base(name: str):
    """The base scenario, parsed once while its file is unchanged (each episode builds on it)."""
    from .scenario import SCENARIO_DIR

    try:
        st = named_path(name, SCENARIO_DIR).stat()
        return _base_cached(name, st.st_mtime_ns, st.st_size)
    except OSError:
        return load(name)  # names the problem


@functools.lru_cache(maxsize=64)
def _base_cached(name: str, mtime_ns: int, size: int):
    return load(name)


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _truncated_normal(normal: list, bounds: list, u: float) -> float:
    """The normal(mean, sd) truncated to ``bounds`` at quantile ``u`` (inverse CDF: exact in the tails)."""
    from scipy.stats import truncnorm

    (mean, sd), (lo, hi) = normal, bounds
    v = float(truncnorm.ppf(u, (lo - mean) / sd, (hi - mean) / sd, loc=mean, scale=sd))
    return min(max(v, lo), hi)  # the ppf's last rounding


def _bounds_mass(normal: list, bounds: list) -> float:
    from scipy.stats import norm

    (mean, sd), (lo, hi) = normal, bounds
    a, b = (lo - mean) / sd, (hi - mean) / sd
    if a > 0:  # the upper tail: by symmetry, where the lower tail's CDF keeps its precision
        a, b = -b, -a
    return float(norm.cdf(b) - norm.cdf(a))


def _file_digest(path: Path) -> str:
    """A file's bytes, digested for a store's inputs ("missing" where it cannot be read)."""
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    except OSError:
        return "missing"


def input_digests(c: Campaign) -> dict[str, str]:
    """Digests of what a campaign's rows depend on, labelled for messages ("base scenario pid-step")."""
    from ..vehicle.coefficients import resolve

    from auv_sim.controllers.plugins import plugin_file

    out = {"spec": c.spec_digest, "version": VERSION, "draws": str(DRAWS_VERSION)}
    sets: set[str] = set()
    weights: set[str] = set()
    # file plug-ins, by where they load from: a base scenario's from its folder, a [grid] / [vary] one
    # from the campaign's working folder (a resume elsewhere, or an edited file, changes the rows)
    plugins: set[Path] = set()
    held = any(k.startswith(_SPEED_KEYS) for k in [*c.vary, *c.grid])
    for base in c.bases:
        sc = _base(base)
        out[f"base scenario {base}"] = _digest(_raw_for_digest(sc.raw))
        held = held or bool(sc.plant.scale)
        sets.update(x for x in (sc.plant.coefficients, sc.plant.design) if x != "auto")
        if sc.controller.settings.get("weights") is not None:
            weights.add(str(sc.controller.settings["weights"]))
        plugin = plugin_file(sc.controller.name, sc.path.parent if sc.path else None)
        if plugin is not None:
            plugins.add(plugin)
    # every shipped weights file: a [grid] or [vary] of the controller, the plant or its design can
    # reach any of them, and they are small
    from auv_sim.controllers.nn_mrac import WEIGHTS_DIR

    weights.update(str(w) for w in WEIGHTS_DIR.glob("*.npz"))
    for key, values in [*c.grid.items(), *((k, d["choice"]) for k, d in c.vary.items() if "choice" in d)]:
        if key in ("plant.coefficients", "plant.design"):
            sets.update(v for v in values if isinstance(v, str) and v != "auto")
        elif key == "controller.settings.weights":
            weights.update(v for v in values if isinstance(v, str))
        elif key == "controller.name":
            plugins.update(f for f in (plugin_file(v, c.workdir) for v in values if isinstance(v, str)) if f)
    if held:  # a scaled plant now holds its speed: rows differ from those of constant thrust
        out["thrust"] = "speed held"
    for name in sorted(sets):
        cs = resolve(name)
        out[f"coefficient set {name}"] = _digest([cs.name, cs.kind, {k: e.value for k, e in cs.entries.items()}])
    for w in sorted(weights):
        out[f"weights {Path(w).name}"] = _file_digest(Path(w))
    for f in sorted(plugins):
        out[f"plug-in {f}"] = _file_digest(f)
    return out


# [plant] keys added with the speed-held plant, and the [vary]/[grid] keys through which a campaign's rows
# depend on them: where none is used, a base scenario digests as it did before them (its rows are the same)
_SPEED_DEFAULTS = {"thrust": "trim", "speed_mps": None, "design_speed": "nominal",
                   "fin_model": "linear", "fins": "none", "fin_deadband_deg": 0.0, "fin_resolution_deg": 0.0,
                   "fin_stall_deg": None, "fin_post_stall_slope": None}
_PROPULSION_DEFAULTS = {"rpm": 1500.0, "rpm_schedule": ()}  # [propulsion] (issue 20): left out at its defaults
_SPEED_KEYS = ("plant.scale.", "plant.thrust", "plant.speed_mps")
# [controller] keys added with the command governor (controllers/governor.py): at their defaults, not digested
_GOVERNOR_DEFAULTS = {"governor": "none", "governor_max_pitch_deg": 25.0}


def _without_defaults(table: dict, defaults: dict) -> dict:
    return {k: v for k, v in table.items() if not (k in defaults and v == defaults[k] and type(v) is type(defaults[k]))}


def _raw_for_digest(raw) -> dict:
    """A base scenario's parsed table without what its rows do not depend on: the speed-held keys
    and the governor's at their defaults, and the requirements."""
    plant = _without_defaults(raw.get("plant", {}), _SPEED_DEFAULTS)
    prop = raw.get("propulsion")
    drop = ("requirements",) + (("propulsion",) if prop is not None and dict(prop) == _PROPULSION_DEFAULTS else ())
    out = {**{k: v for k, v in raw.items() if k not in drop}, "plant": plant}
    if "controller" in raw:
        out["controller"] = _without_defaults(raw["controller"], _GOVERNOR_DEFAULTS)
    return out


def _nested(key: str, value) -> dict:
    out: Any = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def load_campaign(name_or_path: "str | Path") -> Campaign:
    doc, p = read_named(name_or_path, CAMPAIGN_DIR, "campaign", CampaignError)
    return parse(doc, p, p.read_text(encoding="utf-8"))


def parse(doc: dict, path: Path | None = None, text: str = "", workdir: Path | None = None) -> Campaign:
    """The checked Campaign of a decoded spec; ``workdir`` (default: the working folder) is where
    its relative plug-in files are found (a store passes the folder its run was started in)."""
    where = str(path) if path else "<campaign>"
    unknown = sorted(set(doc) - {"campaign", "vary", "grid", "requirements"})
    if unknown:
        raise CampaignError(f"{where}: unknown table(s) {', '.join(unknown)}; known: campaign, vary, grid, "
                            "requirements")
    from .requirements import check_campaign

    requirements = check_campaign(where, doc.get("requirements", {}), CampaignError)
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
    if episodes > MAX_RUNS:
        raise CampaignError(f"{where}: [campaign] episodes = {episodes} is more than {MAX_RUNS:,}")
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
    points = math.prod(len(v) for v in grid.values())
    if points > MAX_GRID_POINTS:
        raise CampaignError(f"{where}: [grid] has {points:,} grid points, more than the {MAX_GRID_POINTS:,} allowed")
    if episodes * points > MAX_RUNS:
        raise CampaignError(f"{where}: [campaign] episodes = {episodes} x {points:,} grid points = "
                            f"{episodes * points:,} runs, more than the {MAX_RUNS:,} allowed")
    for key, values in grid.items():
        if key in vary:
            raise CampaignError(f"{where}: [grid] {key} is also in [vary]")
        if key == "scenario" and not all(isinstance(v, str) for v in values):
            bad_v = next(v for v in values if not isinstance(v, str))
            raise CampaignError(f"{where}: [grid] scenario values must be scenario names or paths, got {bad_v!r}")
        seen = [json.dumps(v, sort_keys=True) for v in values]
        if len(set(seen)) != len(seen):
            dup = next(v for v, s in zip(values, seen) if seen.count(s) > 1)
            raise CampaignError(f"{where}: [grid] {key} lists {dup!r} more than once")
        _check_one_kind(f"{where}: [grid] {key}", values)
    c = Campaign(name, scenario, episodes, seed, float(duration) if duration is not None else None,
                 copy.deepcopy(vary), copy.deepcopy(grid), path, text, requirements, Path(workdir or Path.cwd()))
    _check_space(c, where)
    campaign_faults.check(where, vary, grid, [_base(b).raw for b in c.bases], CampaignError)
    campaign_faults.check_draws(c, where, _extremes, CampaignError)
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
        if not math.isfinite(v[1] - v[0]):
            raise CampaignError(f"{where}: [vary] {key}: uniform {v!r} is wider than a float can hold")
    elif "normal" in dist:
        v = dist["normal"]
        if not (isinstance(v, list) and len(v) == 2 and all(map(number, v)) and v[1] > 0):
            raise CampaignError(f"{where}: [vary] {key}: normal must be [mean, sd] with sd > 0, got {v!r}")
        if not (math.isfinite(v[0] + UNBOUNDED_SD * v[1]) and math.isfinite(v[0] - UNBOUNDED_SD * v[1])):
            raise CampaignError(f"{where}: [vary] {key}: normal {v!r} reaches beyond what a float can hold")
        b = dist.get("bounds", [-math.inf, math.inf])
        if not (isinstance(b, list) and len(b) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                            and not math.isnan(x) for x in b) and b[0] < b[1]):
            raise CampaignError(f"{where}: [vary] {key}: bounds must be [low, high] with low < high, got {b!r}")
        if "bounds" in dist:
            mass = _bounds_mass(v, b)
            if not mass >= MIN_BOUNDS_MASS:
                raise CampaignError(f"{where}: [vary] {key}: bounds {b!r} hold {mass:.2g} of normal {v!r}'s mass, "
                                    f"less than {MIN_BOUNDS_MASS:g}; centre the normal in its bounds or use uniform")
    else:
        v = dist["choice"]
        if not isinstance(v, list) or not v:
            raise CampaignError(f"{where}: [vary] {key}: choice must be a non-empty list, got {v!r}")
        _check_one_kind(f"{where}: [vary] {key}: choice", v)


def _check_one_kind(what: str, values: list) -> None:
    """A stored column holds one kind: all booleans, all numbers, or all text (tables and lists are
    stored as JSON text)."""
    def kind(v):
        return "true/false" if isinstance(v, bool) else "numbers" if isinstance(v, (int, float)) else "text"

    kinds = {kind(v) for v in values}
    if len(kinds) > 1:
        raise CampaignError(f"{what} mixes {' and '.join(sorted(kinds))} in {values!r}; use one kind")


def _extremes(dist: dict) -> list[tuple[str, Any]]:
    """(what, value) pairs that bound a distribution's draws: every value a draw can take lies
    between two of them (or is one of them, for a choice)."""
    if "uniform" in dist:
        lo, hi = map(float, dist["uniform"])  # draws are floats, whatever the ends are written as
        return [("low end", lo), ("high end", hi)]
    if "normal" in dist:
        (mean, sd), (lo, hi) = map(float, dist["normal"]), map(float, dist.get("bounds", (-math.inf, math.inf)))
        reach = f"mean - {UNBOUNDED_SD:g} sd (no bounds)", f"mean + {UNBOUNDED_SD:g} sd (no bounds)"
        return [("low bound", lo) if math.isfinite(lo) else (reach[0], mean - UNBOUNDED_SD * sd),
                ("high bound", hi) if math.isfinite(hi) else (reach[1], mean + UNBOUNDED_SD * sd)]
    return [(f"choice {i}", v) for i, v in enumerate(dist["choice"])]


def _centre(dist: dict):
    if "uniform" in dist:
        return sum(dist["uniform"]) / 2
    if "normal" in dist:
        lo, hi = dist.get("bounds", (-math.inf, math.inf))
        return float(min(max(dist["normal"][0], lo), hi))
    return dist["choice"][0]


# keys that cannot change the controller's design: the check builds the controller for the others
_PLANT_ONLY = ("plant.scale.", "disturbance.", "command.", "envelope.", "scenario.duration_s", "scenario.seed",
               "plant.fin_time_constant_s", "plant.fin_rate_limit_deg_s", "plant.start", "plant.backend",
               "plant.heading_hold", "plant.kind")


def _check_space(c: Campaign, where: str) -> None:
    """Every base scenario alone, with each [grid] value and each extreme of each [vary] draw alone,
    then with every key at its centre (grid: first value) and at the corners of the drawn numbers,
    must make a valid scenario and controller; an error names the key and the value. Distinct
    values one at a time, not the product: a 400 x 100 grid is 500 checks per base scenario."""
    keys = {k: [(f"value {i}", v) for i, v in enumerate(vals)] for k, vals in c.grid.items() if k != "scenario"}
    keys.update({k: _extremes(d) for k, d in c.vary.items()})
    centre: dict[str, Any] = {k: vals[0] for k, vals in c.grid.items() if k != "scenario"}
    centre.update({k: _centre(d) for k, d in c.vary.items()})
    numeric = {k: vals for k, vals in keys.items() if k in c.vary and "choice" not in c.vary[k]}
    checks: list[tuple[str, dict]] = [("", {})]  # the base alone, then each key alone, then together
    for key, vals in keys.items():
        table = "[vary]" if key in c.vary else "[grid]"
        checks += [(f"{table} {key} = {v!r} ({what})", {key: v}) for what, v in vals]
    if len(keys) > 1:
        checks.append(("every [vary] and [grid] key together at its centre", dict(centre)))
    if len(numeric) > 1:  # the corners where every drawn number sits at its low, or its high, end
        for end, label in ((0, "low"), (1, "high")):
            checks.append((f"[vary] {', '.join(numeric)} together at their {label} ends",
                           {**centre, **{k: v[end][1] for k, v in numeric.items()}}))
    for base in c.bases:
        for what, values in checks:
            try:
                sc = c._scenario(base, values, 0, f"{c.name}-check")
                if not what or any(not k.startswith(_PLANT_ONLY) for k in values):
                    sc.resolved.controller()  # designed once per base: the checks share its design
            except InputError as e:
                raise CampaignError(f"{where}: {what + ', ' if what else ''}base scenario {base}: {e}") from None
