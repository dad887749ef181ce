"""Scenarios as data: one TOML file each (auv_sim/scenarios/), validated like the coefficient sets."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..common.arguments import of_type
from ..common.errors import InputError
from ..common.tomldata import is_plain_name, read_named
from ..vehicle.coefficients import FIN_LIMIT_RANGE_DEG, RATED_DEPTH_M, CoefficientError, resolve
from ..vehicle.linear import from_coefficients
from .closed_loop import DEFAULT_START_DEPTH_M
from .signals import WHERE, DepthCommand, Disturbances

SCENARIO_DIR = Path(__file__).with_name("scenarios")


class ScenarioError(InputError):
    """A scenario file is malformed; the message names the file, the table and the key."""


# table -> {key: default}; anything else in a file is an error
SCHEMA: dict[str, dict[str, Any]] = {
    "scenario": {"name": None, "description": "", "duration_s": 40.0, "physics_timestep_s": 0.01, "seed": 0},
    "plant": {"kind": "nonlinear", "coefficients": "prestero-appb", "scale": {}, "overrides": {}, "start": "trim",
              "design": "auto", "fin_time_constant_s": 0.1, "fin_rate_limit_deg_s": None,
              "fin_limit_deg": None, "backend": "auto", "heading_hold": True, "start_depth_m": DEFAULT_START_DEPTH_M},
    "controller": {"name": "mrac", "settings": {}, "prefilter": "none"},
    "command": {"kind": "step", "size_m": 2.0, "time_s": 0.0, "rate_m_s": 0.2, "steps": []},
    "disturbance": {"sine_amplitude_deg": 0.0, "sine_frequency_rad_s": 0.4, "sine_where": "fin",
                    "noise_depth_m": 0.0, "noise_pitch_deg": 0.0, "current_ned_mps": [0.0, 0.0, 0.0]},
    # The run fails (exit status 1) when the vehicle leaves this envelope: further from the depth
    # command than max_depth_error_m, or pitched beyond max_pitch_deg.
    "envelope": {"max_depth_error_m": 10.0, "max_pitch_deg": 60.0},
    # METRIC = { max = X } and/or { min = X }: any metric name (experiments/requirements.py checks them)
    "requirements": {},
}
# The longest run accepted, in physics steps: a run's time histories take about 200 bytes a step,
# so this bounds one run's memory to about 200 MB (2.8 h at the default 10 ms).
MAX_STEPS = 1_000_000
MAX_TIMESTEP_S = 0.1


class Replace(dict):
    """A table for :meth:`Scenario.with_changes` that replaces the scenario's table instead of merging."""


@dataclass
class Scenario:
    name: str
    description: str
    duration_s: float
    physics_timestep_s: float
    seed: int
    plant: dict
    controller: dict
    command: DepthCommand
    disturbance: Disturbances
    envelope: dict
    path: Path | None = None
    raw: dict = field(default_factory=dict, repr=False)

    @property
    def where(self) -> str:
        """The scenario's file for error messages (or ``<scenario NAME>`` for one built in code)."""
        return str(self.path) if self.path else f"<scenario {self.name}>"

    def with_changes(self, **tables: Mapping[str, Any]) -> "Scenario":
        """A copy with some keys changed, nested tables merged key by key:
        ``with_changes(controller={"settings": {"alpha": 1.0}})`` keeps the other settings. A
        :class:`Replace` table replaces instead of merging."""
        return parse(merged(self.raw, tables), self.path)


def merged(base: Mapping[str, Any], changes: Mapping[str, Any]) -> dict:
    """``base`` with ``changes`` merged in recursively (a :class:`Replace` mapping replaces)."""
    out = copy.deepcopy(dict(base))
    for key, v in changes.items():
        if isinstance(v, Mapping) and not isinstance(v, Replace) and isinstance(out.get(key), Mapping):
            out[key] = merged(out[key], v)
        else:
            out[key] = copy.deepcopy(dict(v) if isinstance(v, Replace) else v)
    return out


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by name (see :func:`available_scenarios`) or by path."""
    of_type("load_scenario", "name_or_path", name_or_path, (str, Path), "a scenario name or a .toml path")
    doc, p = read_named(name_or_path, SCENARIO_DIR, "scenario", ScenarioError)
    return parse(doc, p)


class _Checker:
    """Type and range checks whose errors name the file, the table, the key and the value."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, table: str, key: str, what: str, v: Any) -> None:
        raise ScenarioError(f"{self.where}: [{table}] {key} {what}, got {v!r}")

    def number(self, table, key, v, *, lo=None, lo_open=False, hi=None):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(table, key, "must be a finite number", v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            self.fail(table, key, f"must be {'>' if lo_open else '>='} {lo:g}", v)
        if hi is not None and v > hi:
            self.fail(table, key, f"must be <= {hi:g}", v)
        return float(v)

    def positive(self, table, key, v, hi=None):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            self.fail(table, key, "must be a positive number", v)
        return self.number(table, key, v, hi=hi)

    def boolean(self, table, key, v):
        if not isinstance(v, bool):
            self.fail(table, key, "must be true or false", v)
        return v

    def string(self, table, key, v):
        if not isinstance(v, str):
            self.fail(table, key, "must be a string", v)
        return v

    def choice(self, table, key, v, choices):
        if v not in choices:
            raise ScenarioError(f"{self.where}: [{table}] {key} {v!r} unknown; use {' or '.join(map(repr, choices))}")
        return v

    def table(self, table, key, v, value_kind=None):
        if not isinstance(v, Mapping):
            self.fail(table, key, "must be a table", v)
        if value_kind == "number":
            for k, x in v.items():
                self.number(table, f"{key}.{k}", x)
        return v

    def numbers(self, table, key, v, n):
        if not isinstance(v, (list, tuple)) or len(v) != n:
            self.fail(table, key, f"must be a list of {n} numbers", v)
        return tuple(self.number(table, key, x) for x in v)


def parse(doc: Mapping[str, Any], path: Path | None = None) -> Scenario:
    where = str(path) if path else "<scenario>"
    unknown = sorted(set(doc) - set(SCHEMA))
    if unknown:
        raise ScenarioError(f"{where}: unknown table(s) {', '.join(unknown)}; known: {', '.join(SCHEMA)}")
    t: dict[str, dict[str, Any]] = {}
    for table, defaults in SCHEMA.items():
        given = doc.get(table, {})
        if not isinstance(given, Mapping):
            raise ScenarioError(f"{where}: [{table}] must be a table, got {given!r}")
        bad = sorted(set(given) - set(defaults)) if table != "requirements" else []
        if bad:
            raise ScenarioError(f"{where}: [{table}] unknown key(s) {', '.join(bad)}; known: {', '.join(defaults)}")
        t[table] = {**copy.deepcopy(defaults), **copy.deepcopy(dict(given))}
    c = _Checker(where)
    sc, pl, ctrl, cmd, dist, env = (t[k] for k in ("scenario", "plant", "controller", "command", "disturbance",
                                                   "envelope"))
    if not is_plain_name(sc["name"]):
        c.fail("scenario", "name", "must be a plain name (letters, digits, '.', '_', '+', '-'; it names the "
               "output files)", sc["name"])
    c.string("scenario", "description", sc["description"])
    dt = c.positive("scenario", "physics_timestep_s", sc["physics_timestep_s"], hi=MAX_TIMESTEP_S)
    duration = c.positive("scenario", "duration_s", sc["duration_s"])
    if duration < dt:
        c.fail("scenario", "duration_s", f"must be at least one physics step ({dt:g} s)", sc["duration_s"])
    if duration / dt > MAX_STEPS:
        c.fail("scenario", "duration_s", f"needs {duration / dt:.3g} physics steps of {dt:g} s, more than the "
               f"{MAX_STEPS:,} allowed", sc["duration_s"])
    if isinstance(sc["seed"], bool) or not isinstance(sc["seed"], int) or sc["seed"] < 0:
        c.fail("scenario", "seed", "must be a non-negative integer", sc["seed"])

    c.choice("plant", "kind", pl["kind"], ("linear", "nonlinear"))
    c.choice("plant", "start", pl["start"], ("trim", "level"))
    c.choice("plant", "backend", pl["backend"], ("auto", "native", "numpy"))
    c.string("plant", "coefficients", pl["coefficients"])
    c.string("plant", "design", pl["design"])
    c.table("plant", "scale", pl["scale"], "number")
    c.table("plant", "overrides", pl["overrides"], "number")
    c.number("plant", "fin_time_constant_s", pl["fin_time_constant_s"], lo=0)
    c.boolean("plant", "heading_hold", pl["heading_hold"])
    c.number("plant", "start_depth_m", pl["start_depth_m"], lo=0, hi=RATED_DEPTH_M)
    if pl["fin_rate_limit_deg_s"] is not None:
        c.positive("plant", "fin_rate_limit_deg_s", pl["fin_rate_limit_deg_s"])
    if pl["fin_limit_deg"] is not None:
        lo, hi = FIN_LIMIT_RANGE_DEG
        c.number("plant", "fin_limit_deg", pl["fin_limit_deg"], lo=lo, lo_open=True, hi=hi)
    try:
        cs = plant_coefficients(pl)
        from_coefficients(design_coefficients(pl))  # refuses a model the stern plane cannot control
    except CoefficientError as e:
        raise ScenarioError(f"{where}: [plant] {e}") from None
    if pl["kind"] == "nonlinear" and pl["heading_hold"]:
        _check_heading_hold(c, cs)

    c.string("controller", "name", ctrl["name"])
    c.table("controller", "settings", ctrl["settings"])
    c.choice("controller", "prefilter", ctrl["prefilter"], ("none", "reference"))

    c.choice("command", "kind", cmd["kind"], ("step", "ramp", "sequence"))
    size = c.number("command", "size_m", cmd["size_m"])
    t_step = c.number("command", "time_s", cmd["time_s"], lo=0)
    rate = c.number("command", "rate_m_s", cmd["rate_m_s"])
    if cmd["kind"] == "ramp" and rate <= 0:
        c.fail("command", "rate_m_s", "must be positive for a ramp", cmd["rate_m_s"])
    if not isinstance(cmd["steps"], (list, tuple)):
        c.fail("command", "steps", "must be a list of [t_s, depth_m] pairs", cmd["steps"])
    steps = tuple(c.numbers("command", f"steps[{i}]", s, 2) for i, s in enumerate(cmd["steps"]))
    if cmd["kind"] == "sequence" and not steps:
        c.fail("command", "steps", "must list [t_s, depth_m] pairs for a 'sequence'", cmd["steps"])
    times = [s[0] for s in steps] if cmd["kind"] == "sequence" else [t_step]
    for i, ts in enumerate(times):
        key = f"steps[{i}]" if cmd["kind"] == "sequence" else "time_s"
        if not 0 <= ts < duration:
            c.fail("command", key, f"must start within the run, 0 <= t < duration_s = {duration:g} s", ts)

    c.number("disturbance", "sine_amplitude_deg", dist["sine_amplitude_deg"])
    c.number("disturbance", "sine_frequency_rad_s", dist["sine_frequency_rad_s"])
    c.choice("disturbance", "sine_where", dist["sine_where"], WHERE)
    c.number("disturbance", "noise_depth_m", dist["noise_depth_m"], lo=0)
    c.number("disturbance", "noise_pitch_deg", dist["noise_pitch_deg"], lo=0)
    current = c.numbers("disturbance", "current_ned_mps", dist["current_ned_mps"], 3)
    if pl["kind"] == "linear" and any(current):
        raise ScenarioError(f"{where}: [disturbance] a water current needs the nonlinear plant, got {current}")

    c.positive("envelope", "max_depth_error_m", env["max_depth_error_m"])
    c.positive("envelope", "max_pitch_deg", env["max_pitch_deg"], hi=90.0)
    _check_command_depths(c, cmd["kind"], size, steps, pl["start_depth_m"], env["max_depth_error_m"])
    # Noise of one sigma beyond the envelope would measure the vehicle outside it most of the time.
    for key, limit_key in (("noise_depth_m", "max_depth_error_m"), ("noise_pitch_deg", "max_pitch_deg")):
        if dist[key] > env[limit_key]:
            c.fail("disturbance", key, f"(1 sigma) must not exceed the envelope's [envelope] {limit_key} = "
                   f"{env[limit_key]:g}", dist[key])

    from .requirements import check_scenario

    check_scenario(where, t["requirements"], ScenarioError)
    command = DepthCommand(cmd["kind"], size, t_step, rate, steps)
    dist_kw = {k: dist[k] for k in dist if k != "current_ned_mps"}
    disturbances = Disturbances(**dist_kw, current_ned_mps=current, seed=sc["seed"])
    return Scenario(sc["name"], sc["description"], duration, dt, sc["seed"], pl, dict(ctrl), command,
                    disturbances, dict(env), path, {k: dict(v) for k, v in t.items() if v or k != "requirements"})


def _check_command_depths(c: _Checker, kind: str, size_m: float, steps, start_depth_m: float,
                          max_error_m: float) -> None:
    """Commanded depths (relative to the start) must put the vehicle no deeper than the rated depth,
    and no further above the surface than the envelope's ``max_depth_error_m`` (such a run can only
    broach; a little above the surface is how a broach is tested)."""
    depths = [(f"steps[{i}]", s[1]) for i, s in enumerate(steps)] if kind == "sequence" else [("size_m", size_m)]
    for key, d in depths:
        depth = start_depth_m + d
        if depth > RATED_DEPTH_M:
            c.fail("command", key, f"commands {depth:g} m of depth ([plant] start_depth_m = {start_depth_m:g} m "
                   f"plus the relative command), beyond the REMUS 100's rated {RATED_DEPTH_M:g} m", d)
        if depth < -max_error_m:
            c.fail("command", key, f"commands {-depth:g} m above the surface ([plant] start_depth_m = "
                   f"{start_depth_m:g} m plus the relative command), more than the envelope's "
                   f"max_depth_error_m = {max_error_m:g} m", d)


def _check_heading_hold(c: _Checker, cs) -> None:
    """Refuse a plant whose heading hold cannot be designed (no yaw damping or rudder authority left,
    e.g. ``scale.hydrodynamic = 0``): the run would fail on it with a LinAlgError."""
    import numpy as np

    from ..vehicle.heading import design

    try:
        with np.errstate(all="ignore"):
            gains = design(cs)
        ok = all(math.isfinite(v) for v in (gains.k_v, gains.k_r, gains.k_psi, gains.k_i))
    except (np.linalg.LinAlgError, ValueError, ZeroDivisionError):
        ok = False
    if not ok:
        c.fail("plant", "heading_hold", f"cannot be designed for coefficient set {cs.name!r} (its sway-yaw model "
               "has no stabilisable rudder loop); set heading_hold = false or change [plant] scale/overrides", True)


def plant_coefficients(plant: Mapping[str, Any]):
    """The plant's coefficient set: named set, then ``overrides`` (SI values), then ``scale``."""
    cs = resolve(plant["coefficients"])
    if plant.get("overrides"):
        cs = cs.replaced(**plant["overrides"])
    return resolve(cs, plant.get("scale"))


def design_coefficients(plant: Mapping[str, Any]):
    """The set the controller is designed on: the plant's nominal set (with its overrides, without
    the uncertainty scaling) unless ``design`` names another set."""
    if plant["design"] != "auto":
        return resolve(plant["design"])
    return plant_coefficients({**plant, "scale": {}})
