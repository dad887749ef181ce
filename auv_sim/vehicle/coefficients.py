"""Coefficient sets: REMUS data with units and sources, loaded from TOML and validated.

A set is either ``nonlinear`` (Prestero's 6-DOF coefficients, drives the MuJoCo plant) or
``linear`` (depth-plane derivatives at one speed, drives only the linear model of eq. 4).
Sign convention everywhere: SNAME (x forward, y starboard, z down; theta bow-up;
delta_s > 0 gives a bow-down moment, so the vehicle dives).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

from ..common.errors import InputError
from ..common.tomldata import read_named

DATA_DIR = Path(__file__).with_name("coefficients")
DEFAULT_SET = "prestero-appb"


class CoefficientError(InputError):
    """A coefficient file or request is malformed; the message names the field and the file."""


_VEHICLE_NONLINEAR = {
    "m": "kg", "W": "N", "B": "N",
    "x_g": "m", "y_g": "m", "z_g": "m", "x_b": "m", "y_b": "m", "z_b": "m",
    "I_xx": "kg*m^2", "I_yy": "kg*m^2", "I_zz": "kg*m^2",
    "U": "m/s", "fin_limit": "deg",
}
# Added-mass derivatives (the M_A matrix).
_ADDED_MASS = {
    "X_udot": "kg", "Y_vdot": "kg", "Y_rdot": "kg*m/rad", "Z_wdot": "kg", "Z_qdot": "kg*m/rad",
    "K_pdot": "kg*m^2/rad", "M_wdot": "kg*m", "M_qdot": "kg*m^2/rad", "N_vdot": "kg*m", "N_rdot": "kg*m^2/rad",
}
# Quadratic cross-flow / axial drag.
_DRAG = {
    "X_uu": "kg/m", "Y_vv": "kg/m", "Y_rr": "kg*m/rad^2", "Z_ww": "kg/m", "Z_qq": "kg*m/rad^2",
    "K_pp": "kg*m^2/rad^2", "M_ww": "kg", "M_qq": "kg*m^2/rad^2", "N_vv": "kg", "N_rr": "kg*m^2/rad^2",
}
# Combined coefficients: added-mass Coriolis/Munk parts plus body and fin lift (Prestero App. C).
_COMBINED = {
    "X_wq": "kg/rad", "X_qq": "kg*m/rad", "X_vr": "kg/rad", "X_rr": "kg*m/rad",
    "Y_ur": "kg/rad", "Y_wp": "kg/rad", "Y_pq": "kg*m/rad", "Y_uv": "kg/m",
    "Z_uq": "kg/rad", "Z_vp": "kg/rad", "Z_rp": "kg*m/rad", "Z_uw": "kg/m",
    "M_uq": "kg*m/rad", "M_vp": "kg*m/rad", "M_rp": "kg*m^2/rad^2", "M_uw": "kg",
    "N_ur": "kg*m/rad", "N_wp": "kg*m/rad", "N_pq": "kg*m^2/rad^2", "N_uv": "kg",
}
_FINS = {"Y_uudr": "kg/(m*rad)", "Z_uuds": "kg/(m*rad)", "M_uuds": "kg/rad", "N_uudr": "kg/rad"}
_PROPULSION = {"X_prop": "N", "K_prop": "N*m"}

_VEHICLE_LINEAR = {"m": "kg", "x_g": "m", "I_yy": "kg*m^2", "U": "m/s", "fin_limit": "deg"}
_LINEAR_HYDRO = {
    "Z_w": "kg/s", "Z_q": "kg*m/s", "Z_wdot": "kg", "Z_qdot": "kg*m", "Z_ds": "N/rad",
    "M_w": "kg*m/s", "M_q": "kg*m^2/s", "M_wdot": "kg*m", "M_qdot": "kg*m^2", "M_ds": "N*m/rad",
}
_LINEAR_HYDROSTATIC = {"M_theta": "N*m/rad"}

SCHEMAS: Mapping[str, Mapping[str, str]] = MappingProxyType({
    "nonlinear": {**_VEHICLE_NONLINEAR, **_ADDED_MASS, **_DRAG, **_COMBINED, **_FINS, **_PROPULSION},
    "linear": {**_VEHICLE_LINEAR, **_LINEAR_HYDRO, **_LINEAR_HYDROSTATIC},
})

# Named groups for scaling. "hydrodynamic" is the paper's uncertainty case: every hydrodynamic
# derivative (added mass, drag, lift, fins), not mass, inertia, weight, buoyancy or propulsion.
GROUPS: Mapping[str, Mapping[str, tuple[str, ...]]] = MappingProxyType({
    "nonlinear": {
        "hydrodynamic": tuple({**_ADDED_MASS, **_DRAG, **_COMBINED, **_FINS}),
        "added-mass": tuple(_ADDED_MASS),
        "drag": tuple(_DRAG),
        "lift": tuple(_COMBINED),
        "fins": tuple(_FINS),
        "propulsion": tuple(_PROPULSION),
    },
    "linear": {
        # every derivative of the paper's Table 1, M_theta included (its +30 % case scales them all)
        "hydrodynamic": tuple({**_LINEAR_HYDRO, **_LINEAR_HYDROSTATIC}),
        "added-mass": ("Z_wdot", "Z_qdot", "M_wdot", "M_qdot"),
        "fins": ("Z_ds", "M_ds"),
    },
})


@dataclass(frozen=True)
class Coefficient:
    value: float
    units: str
    source: str


@dataclass(frozen=True)
class CoefficientSet:
    """An immutable, validated coefficient set. ``set[name]`` gives the SI value."""

    name: str
    kind: str
    description: str
    source: str
    entries: Mapping[str, Coefficient] = field(repr=False)
    path: Path | None = None

    def __getitem__(self, key: str) -> float:
        try:
            return self.entries[key].value
        except KeyError:
            raise CoefficientError(f"coefficient set {self.name!r} has no field {key!r}") from None

    @property
    def fin_limit_rad(self) -> float:
        return math.radians(self["fin_limit"])

    def values(self) -> dict[str, float]:
        return {k: c.value for k, c in self.entries.items()}

    def scaled(self, group: str, factor: float) -> "CoefficientSet":
        """A new set with every coefficient of ``group`` multiplied by ``factor``."""
        groups = GROUPS[self.kind]
        if group not in groups:
            raise CoefficientError(
                f"unknown coefficient group {group!r} for a {self.kind} set; known: {', '.join(groups)}")
        if not math.isfinite(factor):
            raise CoefficientError(f"scale factor for group {group!r} must be finite, got {factor!r}")
        entries = dict(self.entries)
        for key in groups[group]:
            c = entries[key]
            entries[key] = Coefficient(c.value * factor, c.units, f"{c.source}; x{factor:g} ({group})")
        return CoefficientSet(f"{self.name}*{group}x{factor:g}", self.kind, self.description,
                              self.source, MappingProxyType(entries), self.path)

    def replaced(self, **values: float) -> "CoefficientSet":
        """A new set with the given fields set to new SI values (for tests and what-if studies)."""
        entries = dict(self.entries)
        for key, v in values.items():
            if key not in entries:
                raise CoefficientError(f"coefficient set {self.name!r} has no field {key!r}")
            entries[key] = Coefficient(_number(v, key, self.path), entries[key].units, "overridden")
        tag = ",".join(f"{k}={v:g}" for k, v in values.items())
        return CoefficientSet(f"{self.name}[{tag}]", self.kind, self.description, self.source,
                              MappingProxyType(entries), self.path)


def _number(v: object, key: str, path: Path | None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CoefficientError(f"{path}: field {key!r}: value must be a number, got {v!r}")
    if not math.isfinite(float(v)):
        raise CoefficientError(f"{path}: field {key!r}: value must be finite, got {v!r}")
    return float(v)


def available() -> list[str]:
    """Names of the coefficient sets shipped in auv_sim/coefficients/."""
    return sorted(p.stem for p in DATA_DIR.glob("*.toml"))


def load(name_or_path: str | Path = DEFAULT_SET) -> CoefficientSet:
    """Load and validate a set by name (see :func:`available`) or by path to a TOML file."""
    doc, p = read_named(name_or_path, DATA_DIR, "coefficient set", CoefficientError)
    return parse(doc, p)


def parse(doc: Mapping, path: Path | None = None) -> CoefficientSet:
    """Validate a decoded coefficient document; every error names the field and the file."""
    head = doc.get("set")
    if not isinstance(head, Mapping):
        raise CoefficientError(f"{path}: missing [set] table")
    for key in ("name", "kind", "description", "source"):
        if not isinstance(head.get(key), str):
            raise CoefficientError(f"{path}: [set] field {key!r} missing or not a string")
    kind = head["kind"]
    if kind not in SCHEMAS:
        raise CoefficientError(f"{path}: [set] kind {kind!r} unknown; known: {', '.join(SCHEMAS)}")
    schema = SCHEMAS[kind]
    values = doc.get("values")
    if not isinstance(values, Mapping):
        raise CoefficientError(f"{path}: missing [values] table")
    unknown = sorted(set(values) - set(schema))
    if unknown:
        raise CoefficientError(f"{path}: unknown field(s) for a {kind} set: {', '.join(unknown)}")
    missing = [k for k in schema if k not in values]
    if missing:
        raise CoefficientError(f"{path}: missing field(s): {', '.join(missing)}")
    entries = {}
    for key, units in schema.items():
        entry = values[key]
        if not isinstance(entry, Mapping) or set(entry) != {"value", "units", "source"}:
            raise CoefficientError(
                f"{path}: field {key!r} must be a table with exactly value, units and source")
        if entry["units"] != units:
            raise CoefficientError(
                f"{path}: field {key!r}: units {entry['units']!r}, expected {units!r}")
        if not isinstance(entry["source"], str) or not entry["source"].strip():
            raise CoefficientError(f"{path}: field {key!r}: source must be a non-empty string")
        entries[key] = Coefficient(_number(entry["value"], key, path), units, entry["source"])
    return CoefficientSet(head["name"], kind, head["description"], head["source"],
                          MappingProxyType(entries), path)


def resolve(spec: "str | Path | CoefficientSet", scale: Mapping[str, float] | None = None) -> CoefficientSet:
    """A set from a name, a path or a set, with optional ``{group: factor}`` scaling applied."""
    cs = spec if isinstance(spec, CoefficientSet) else load(spec)
    for group, factor in (scale or {}).items():
        cs = cs.scaled(group, factor)
    return cs
