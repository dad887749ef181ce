"""Scenarios as data: one TOML file each (auv_sim/scenarios/), validated like the coefficient sets."""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..vehicle.coefficients import CoefficientError, resolve
from .signals import DepthCommand, Disturbances
from ..common.errors import InputError
from ..common.tomldata import read_named

SCENARIO_DIR = Path(__file__).with_name("scenarios")


class ScenarioError(InputError):
    """A scenario file is malformed; the message names the file, the table and the key."""


# table -> {key: default}; anything else in a file is an error
SCHEMA: dict[str, dict[str, Any]] = {
    "scenario": {"name": None, "description": "", "duration_s": 40.0, "physics_timestep_s": 0.01, "seed": 0},
    "plant": {"kind": "nonlinear", "coefficients": "prestero-appb", "scale": {}, "overrides": {}, "start": "trim",
              "design": "auto", "fin_time_constant_s": 0.1, "fin_rate_limit_deg_s": None,
              "fin_limit_deg": None},
    "controller": {"name": "mrac", "settings": {}},
    "command": {"kind": "step", "size_m": 2.0, "time_s": 0.0, "rate_m_s": 0.2, "steps": []},
    "disturbance": {"sine_amplitude_deg": 0.0, "sine_frequency_rad_s": 0.4, "sine_where": "fin",
                    "noise_depth_m": 0.0, "noise_pitch_deg": 0.0, "current_ned_mps": [0.0, 0.0, 0.0]},
}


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
    path: Path | None = None
    raw: dict = field(default_factory=dict, repr=False)

    def with_changes(self, **tables: Mapping[str, Any]) -> "Scenario":
        """A copy with some tables' keys replaced, e.g. ``with_changes(plant={"kind": "linear"})``."""
        raw = copy.deepcopy(self.raw)
        for table, values in tables.items():
            raw.setdefault(table, {}).update(values)
        return parse(raw, self.path)


def available_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by name (see :func:`available_scenarios`) or by path."""
    doc, p = read_named(name_or_path, SCENARIO_DIR, "scenario", ScenarioError)
    return parse(doc, p)


def parse(doc: Mapping[str, Any], path: Path | None = None) -> Scenario:
    where = str(path) if path else "<scenario>"
    unknown = sorted(set(doc) - set(SCHEMA))
    if unknown:
        raise ScenarioError(f"{where}: unknown table(s) {', '.join(unknown)}; known: {', '.join(SCHEMA)}")
    t: dict[str, dict[str, Any]] = {}
    for table, defaults in SCHEMA.items():
        given = doc.get(table, {})
        if not isinstance(given, Mapping):
            raise ScenarioError(f"{where}: [{table}] must be a table")
        bad = sorted(set(given) - set(defaults))
        if bad:
            raise ScenarioError(f"{where}: [{table}] unknown key(s) {', '.join(bad)}; known: {', '.join(defaults)}")
        t[table] = {**copy.deepcopy(defaults), **copy.deepcopy(dict(given))}
    sc, pl = t["scenario"], t["plant"]
    if not isinstance(sc["name"], str) or not sc["name"]:
        raise ScenarioError(f"{where}: [scenario] name must be a non-empty string")
    for key in ("duration_s", "physics_timestep_s"):
        _positive(where, "scenario", key, sc[key])
    if not isinstance(sc["seed"], int) or isinstance(sc["seed"], bool):
        raise ScenarioError(f"{where}: [scenario] seed must be an integer, got {sc['seed']!r}")
    if pl["kind"] not in ("linear", "nonlinear"):
        raise ScenarioError(f"{where}: [plant] kind {pl['kind']!r} unknown; use 'linear' or 'nonlinear'")
    if pl["start"] not in ("trim", "level"):
        raise ScenarioError(f"{where}: [plant] start {pl['start']!r} unknown; use 'trim' or 'level'")
    if not isinstance(pl["scale"], Mapping):
        raise ScenarioError(f"{where}: [plant] scale must be a table {{group = factor}}")
    if not isinstance(pl["overrides"], Mapping):
        raise ScenarioError(f"{where}: [plant] overrides must be a table {{coefficient = SI value}}")
    try:
        plant_coefficients(pl)
        if pl["design"] != "auto":
            resolve(pl["design"])
    except CoefficientError as e:
        raise ScenarioError(f"{where}: [plant] {e}") from None
    _nonneg(where, "plant", "fin_time_constant_s", pl["fin_time_constant_s"])
    for key in ("fin_rate_limit_deg_s", "fin_limit_deg"):
        if pl[key] is not None:
            _positive(where, "plant", key, pl[key])
    ctrl = t["controller"]
    if not isinstance(ctrl["name"], str) or not isinstance(ctrl["settings"], Mapping):
        raise ScenarioError(f"{where}: [controller] needs a name string and a settings table")
    try:
        cmd = DepthCommand(**{**t["command"], "steps": tuple(tuple(s) for s in t["command"]["steps"])})
        dist = Disturbances(**{**t["disturbance"], "current_ned_mps": tuple(t["disturbance"]["current_ned_mps"]),
                               "seed": sc["seed"]})
    except (TypeError, ValueError) as e:
        raise ScenarioError(f"{where}: {e}") from None
    if pl["kind"] == "linear" and any(t["disturbance"]["current_ned_mps"]):
        raise ScenarioError(f"{where}: a water current needs the nonlinear plant")
    return Scenario(sc["name"], sc["description"], float(sc["duration_s"]), float(sc["physics_timestep_s"]),
                    sc["seed"], pl, dict(ctrl), cmd, dist, path, {k: dict(v) for k, v in t.items()})


def plant_coefficients(plant: Mapping[str, Any]):
    """The plant's coefficient set: named set, then ``overrides`` (SI values), then ``scale``."""
    cs = resolve(plant["coefficients"])
    if plant.get("overrides"):
        cs = cs.replaced(**plant["overrides"])
    return resolve(cs, plant.get("scale"))


def _positive(where, table, key, v) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise ScenarioError(f"{where}: [{table}] {key} must be a positive number, got {v!r}")


def _nonneg(where, table, key, v) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
        raise ScenarioError(f"{where}: [{table}] {key} must be a number >= 0, got {v!r}")
