"""Coefficient sets: REMUS data with units and sources, loaded from TOML and validated.

A set is either ``nonlinear`` (Prestero's 6-DOF coefficients, drives the MuJoCo plant) or
``linear`` (depth-plane derivatives at one speed, drives only the linear model of eq. 4).
Sign convention everywhere: SNAME (x forward, y starboard, z down; theta bow-up;
delta_s > 0 gives a bow-down moment, so the vehicle dives).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Mapping

import numpy as np

from ..common import arguments as arg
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
        # one depth-plane derivative each (issue 17 item 6): the nonlinear term that makes it at u = U
        "Z_w": ("Z_uw",), "M_w": ("M_uw",), "M_q": ("M_uq",), "Z_ds": ("Z_uuds",), "M_ds": ("M_uuds",),
        "stern-plane": ("Z_uuds", "M_uuds"),  # the stern plane's effectiveness (the rudder's left alone)
        "mass": ("m", "W"),  # mass and weight together (W = m g); the inertia is kept
        "buoyancy": ("B",),
        "cg-z": ("z_g",),  # the CG's height below the CB (x_g = 0: a CG off the body axes is refused)
    },
    "linear": {
        # every derivative of the paper's Table 1, M_theta included (its +30 % case scales them all)
        "hydrodynamic": tuple({**_LINEAR_HYDRO, **_LINEAR_HYDROSTATIC}),
        "added-mass": ("Z_wdot", "Z_qdot", "M_wdot", "M_qdot"),
        "fins": ("Z_ds", "M_ds"),
        "Z_w": ("Z_w",), "M_w": ("M_w",), "M_q": ("M_q",), "Z_ds": ("Z_ds",), "M_ds": ("M_ds",),
        "stern-plane": ("Z_ds", "M_ds"),
        "mass": ("m",),
    },
})


# The stern-plane limit this project accepts, in degrees. Prestero's fin lift is linear in the fin
# angle, which holds only well below stall; 30 deg is about twice REMUS's 13.6 deg travel (Prestero
# 2001 Table 2.2). The paper's 1.68 s rise needs 83-207 deg (docs/controllers.md): refused.
FIN_LIMIT_RANGE_DEG = (0.0, 30.0)
# Damping coefficients: each opposes its own motion, so it must be <= 0 (c * nu |nu| or c * nu).
DAMPING = {"nonlinear": ("X_uu", "Y_vv", "Z_ww", "K_pp", "M_qq", "N_rr"), "linear": ("Z_w", "M_q")}
POSITIVE = {"nonlinear": ("m", "W", "I_xx", "I_yy", "I_zz", "U"), "linear": ("m", "I_yy", "U")}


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

    def __post_init__(self) -> None:
        check_physical(self)

    @property
    def where(self) -> str:
        """The file (or, for a set built in code, the set's name) for error messages."""
        if self.path is None:
            return f"coefficient set {self.name!r}"
        return str(self.path) if self.path.stem == self.name else f"{self.path} as {self.name}"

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
        if isinstance(factor, bool) or not isinstance(factor, (int, float)):
            raise CoefficientError(f"scale factor for group {group!r} must be a number, got {factor!r}")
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
                raise CoefficientError(f"coefficient set {self.name!r} has no field {key!r}; known: "
                                       f"{', '.join(entries)}")
            entries[key] = Coefficient(_number(v, key, self.path), entries[key].units, "overridden")
        tag = ",".join(f"{k}={v:g}" for k, v in values.items())
        return CoefficientSet(f"{self.name}[{tag}]", self.kind, self.description, self.source,
                              MappingProxyType(entries), self.path)


# The REMUS 100 is rated to 100 m (the "100" of its name; e.g. CMOP's description of the vehicle,
# "designed for operation in coastal environments up to 100 meters in depth",
# http://www.stccmop.org/news/2008/auv-acquisition). Scenarios and open-loop runs refuse to start or
# command a depth beyond it.
RATED_DEPTH_M = 100.0


def rigid_body_mass_matrix(cs: CoefficientSet) -> np.ndarray:
    """M_RB about the body origin (the CB): [[m I, -m S(r_g)], [m S(r_g), I_o]] (Fossen 2011, eq. 3.44),
    with the inertia I_o = diag(I_xx, I_yy, I_zz) given about the CB (Prestero 2001 Table 2.6)."""
    m = cs["m"]
    x, y, z = cs["x_g"], cs["y_g"], cs["z_g"]
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    out = np.zeros((6, 6))
    out[:3, :3] = m * np.eye(3)
    out[:3, 3:], out[3:, :3] = -m * skew, m * skew
    out[3:, 3:] = np.diag([cs["I_xx"], cs["I_yy"], cs["I_zz"]])
    return out


def inertia_about_cg(cs: CoefficientSet) -> np.ndarray:
    """The principal inertia about the CG (kg m^2, body axes), from I_xx, I_yy, I_zz about the CB by the
    parallel-axis theorem. A CG off the body axes (two or more of x_g, y_g, z_g non-zero) gives
    products of inertia, which the MuJoCo plant does not model: refused, naming the fields."""
    m = cs["m"]
    rg = np.array([cs["x_g"], cs["y_g"], cs["z_g"]])
    off = [k for k, v in zip(("x_g", "y_g", "z_g"), rg) if v != 0.0]
    if len(off) > 1:
        raise CoefficientError(f"{cs.where}: fields {', '.join(repr(k) for k in off)} = "
                               f"{', '.join(f'{cs[k]:g}' for k in off)} m put the CG off the body axes, which "
                               "gives products of inertia the plant does not model; at most one of x_g, y_g, "
                               "z_g may be non-zero")
    i_cg = np.diag([cs["I_xx"], cs["I_yy"], cs["I_zz"]]) - m * (rg @ rg * np.eye(3) - np.outer(rg, rg))
    return np.diag(i_cg).copy()


# M_A entries (row, col) -> coefficient name, body axes [u v w p q r]; M_A = -derivative.
ADDED_MASS_ENTRIES = {
    (0, 0): "X_udot", (1, 1): "Y_vdot", (1, 5): "Y_rdot", (2, 2): "Z_wdot", (2, 4): "Z_qdot",
    (3, 3): "K_pdot", (4, 2): "M_wdot", (4, 4): "M_qdot", (5, 1): "N_vdot", (5, 5): "N_rdot",
}


def added_mass_matrix(cs: CoefficientSet) -> np.ndarray:
    """The 6x6 added-mass matrix M_A (body frame, about the CB), checked symmetric and positive
    semi-definite; the error names the fields and the file."""
    ma = np.zeros((6, 6))
    for (i, j), name in ADDED_MASS_ENTRIES.items():
        ma[i, j] = -cs[name]
    for a, b in (("Z_qdot", "M_wdot"), ("Y_rdot", "N_vdot")):
        if not math.isclose(cs[a], cs[b], rel_tol=1e-9, abs_tol=1e-12):
            raise CoefficientError(f"{cs.where}: added-mass matrix is not symmetric: {a} = {cs[a]:g} "
                                   f"but {b} = {cs[b]:g} (they must be equal)")
    ev = np.linalg.eigvalsh(ma)
    if ev.min() < -1e-12 * max(1.0, abs(ev).max()):
        raise CoefficientError(f"{cs.where}: added-mass matrix from X_udot ... N_rdot is not positive "
                               f"semi-definite (smallest eigenvalue {ev.min():.4g}): an added-mass "
                               "derivative has the wrong sign")
    return ma


def check_physical(cs: CoefficientSet) -> None:
    """Refuse physically impossible sets: non-positive mass, weight, inertia or speed, negative
    buoyancy, damping of the wrong sign, a fin limit outside FIN_LIMIT_RANGE_DEG, and a mass matrix
    that is singular or not positive definite. The error names the file and the field."""
    if cs.kind not in POSITIVE:
        return
    where = cs.where
    for key in POSITIVE[cs.kind]:
        if not cs[key] > 0:
            raise CoefficientError(f"{where}: field {key!r} = {cs[key]:g} must be > 0")
    if cs.kind == "nonlinear" and cs["B"] < 0:
        raise CoefficientError(f"{where}: field 'B' = {cs['B']:g} must be >= 0 (buoyancy in N)")
    lo, hi = FIN_LIMIT_RANGE_DEG
    if not lo < cs["fin_limit"] <= hi:
        raise CoefficientError(f"{where}: field 'fin_limit' = {cs['fin_limit']:g} deg is outside the "
                               f"accepted range ({lo:g}, {hi:g}] deg")
    for key in DAMPING[cs.kind]:
        if cs[key] > 0:
            raise CoefficientError(f"{where}: field {key!r} = {cs[key]:g} must be <= 0: damping opposes "
                                   "motion, a positive value feeds energy in")
    if cs.kind == "nonlinear":
        i_cg = inertia_about_cg(cs)
        if not (i_cg > 0).all():
            raise CoefficientError(f"{where}: the inertia about the CG {i_cg.round(6).tolist()} kg m^2 (I_xx, "
                                   "I_yy, I_zz about the CB, moved by m and the CG offset) must be positive")
        total = rigid_body_mass_matrix(cs) + added_mass_matrix(cs)
        label = "M_RB + M_A (m, CG, I_xx ... I_zz and the added-mass fields)"
    else:
        m, xg = cs["m"], cs["x_g"]
        total = np.array([[m - cs["Z_wdot"], -(m * xg + cs["Z_qdot"])],
                          [-(m * xg + cs["M_wdot"]), cs["I_yy"] - cs["M_qdot"]]])
        label = "eq. (4)'s [[m - Z_wdot, -(m x_g + Z_qdot)], [-(m x_g + M_wdot), I_yy - M_qdot]]"
    ev = np.linalg.eigvalsh(0.5 * (total + total.T))
    if ev.min() <= 1e-9 * abs(ev).max() or abs(np.linalg.det(total)) < 1e-12:
        raise CoefficientError(f"{where}: the mass matrix {label} is singular or not positive definite "
                               f"(smallest eigenvalue {ev.min():.4g})")


def _number(v: object, key: str, path: Path | None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise CoefficientError(f"{path}: [values] field {key!r}: value must be a number, got {v!r}")
    if not math.isfinite(float(v)):
        raise CoefficientError(f"{path}: [values] field {key!r}: value must be finite, got {v!r}")
    return float(v)


def available() -> list[str]:
    """Names of the coefficient sets shipped in auv_sim/coefficients/."""
    return sorted(p.stem for p in DATA_DIR.glob("*.toml"))


def load(name_or_path: str | Path = DEFAULT_SET) -> CoefficientSet:
    """Load and validate a set by name (see :func:`available`) or by path to a TOML file. Sets are
    immutable, so one read of a file serves until the file changes (campaigns load thousands)."""
    arg.of_type("load_coefficients", "name_or_path", name_or_path, (str, Path), "a set name or a .toml path")
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = DATA_DIR / f"{name_or_path}.toml"
    try:
        st = p.stat()
    except (OSError, ValueError):
        st = None
    if st is None or not p.is_file():
        doc, path = read_named(name_or_path, DATA_DIR, "coefficient set", CoefficientError)  # raises, naming why
        return parse(doc, path)
    return _load_file(str(name_or_path), st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=128)
def _load_file(name_or_path: str, mtime_ns: int, size: int) -> CoefficientSet:
    doc, path = read_named(name_or_path, DATA_DIR, "coefficient set", CoefficientError)
    return parse(doc, path)


def parse(doc: Mapping, path: Path | None = None) -> CoefficientSet:
    """Validate a decoded coefficient document; every error names the field and the file."""
    unknown = sorted(set(doc) - {"set", "values"})
    if unknown:
        raise CoefficientError(f"{path}: unknown table(s) {', '.join(unknown)}; known: set, values")
    head = doc.get("set")
    if not isinstance(head, Mapping):
        raise CoefficientError(f"{path}: [set] missing or not a table, got {head!r}")
    bad = sorted(set(head) - {"name", "kind", "description", "source"})
    if bad:
        raise CoefficientError(f"{path}: [set] unknown key(s) {', '.join(bad)}; known: name, kind, "
                               "description, source")
    for key in ("name", "kind", "description", "source"):
        if not isinstance(head.get(key), str):
            raise CoefficientError(f"{path}: [set] field {key!r} missing or not a string")
    kind = head["kind"]
    if kind not in SCHEMAS:
        raise CoefficientError(f"{path}: [set] kind {kind!r} unknown; known: {', '.join(SCHEMAS)}")
    schema = SCHEMAS[kind]
    values = doc.get("values")
    if not isinstance(values, Mapping):
        raise CoefficientError(f"{path}: [values] missing or not a table, got {values!r}")
    unknown = sorted(set(values) - set(schema))
    if unknown:
        raise CoefficientError(f"{path}: [values] unknown field(s) for a {kind} set: {', '.join(unknown)}")
    missing = [k for k in schema if k not in values]
    if missing:
        raise CoefficientError(f"{path}: [values] missing field(s): {', '.join(missing)}")
    entries = {}
    for key, units in schema.items():
        entry = values[key]
        if not isinstance(entry, Mapping) or set(entry) != {"value", "units", "source"}:
            raise CoefficientError(
                f"{path}: [values] field {key!r} must be a table with exactly value, units and source, got {entry!r}")
        if entry["units"] != units:
            raise CoefficientError(
                f"{path}: [values] field {key!r}: units {entry['units']!r}, expected {units!r}")
        if not isinstance(entry["source"], str) or not entry["source"].strip():
            raise CoefficientError(f"{path}: [values] field {key!r}: source must be a non-empty string, "
                                   f"got {entry['source']!r}")
        entries[key] = Coefficient(_number(entry["value"], key, path), units, entry["source"])
    return CoefficientSet(head["name"], kind, head["description"], head["source"],
                          MappingProxyType(entries), path)


def resolve(spec: "str | Path | CoefficientSet", scale: Mapping[str, float] | None = None) -> CoefficientSet:
    """A set from a name, a path or a set, with optional ``{group: factor}`` scaling applied."""
    arg.of_type("coefficients", "spec", spec, (str, Path, CoefficientSet),
                "a coefficient set name, a .toml path or a CoefficientSet")
    if scale is not None:
        arg.of_type("coefficients", "scale", scale, Mapping, "a {group: factor} mapping or None")
    cs = spec if isinstance(spec, CoefficientSet) else load(spec)
    for group, factor in (scale or {}).items():
        cs = cs.scaled(group, factor)
    return cs
