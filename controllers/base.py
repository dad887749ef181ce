"""The controller interface: designed from a linear model and settings, reset, stepped at a fixed rate.

A controller never touches MuJoCo. The closed loop calls :meth:`Controller.step` every 1/rate_hz
seconds with the measured depth-plane state x = [w (m/s), q (rad/s), z (m), theta (rad)] (depth
relative to the run's datum), the depth command (m, same datum) and time (s), and holds the returned
stern-plane command (rad, SNAME: > 0 dives) until the next sample (zero-order hold).

Default rate 50 Hz, chosen by measurement (docs/controllers.md): MRAC compares the sampled plant with a
continuous reference model, and on the nominal linear plant the sample-and-hold mismatch alone gives
4.8 cm of depth-tracking error at 20 Hz (where Gamma = 5 adaptation diverges), 1.5 cm at 50 Hz and
0.35 cm at 100 Hz; with adaptation 50 Hz tracks within 1 cm. The fin lag is 0.1 s.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Mapping

import numpy as np

from auv_sim.common.errors import InputError
from auv_sim.vehicle.linear import LinearModel

DEFAULT_RATE_HZ = 50.0


class SettingsError(InputError):
    """Controller settings are malformed; the message names the controller and the setting."""


_WORDS = {"float": "a finite number", "int": "an integer", "str": "a string", "bool": "true or false",
          "dict": "a table", "list": "a list", "None": "left out"}


def _matches(value, hint: str) -> bool:
    """Whether ``value`` fits a settings annotation such as ``float``, ``int``, ``str | None``."""
    options = [h.strip() for h in hint.split("|")]
    for h in options:
        if h == "None" and value is None:
            return True
        if h == "bool" and isinstance(value, bool):
            return True
        if isinstance(value, bool):
            continue  # True is an int to Python, never a number here
        if h == "float" and isinstance(value, (int, float)) and math.isfinite(value):
            return True
        if (h == "int" and isinstance(value, int)) or (h == "str" and isinstance(value, str)):
            return True
        if h == "dict" and isinstance(value, Mapping):
            return True
        if h == "list" and isinstance(value, (list, tuple)):
            return True
        if h in ("object", "Any"):
            return True
    return False


def parse_settings(cls: type, name: str, raw: Mapping[str, Any] | None):
    """Build the settings dataclass ``cls`` from a mapping; unknown keys and values of the wrong type
    (checked against the field annotations; booleans are never numbers) are errors."""
    raw = dict(raw or {})
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise SettingsError(f"{name}: unknown setting(s) {', '.join(unknown)}; known: {', '.join(known)}")
    for key, value in raw.items():
        hint = known[key].type if isinstance(known[key].type, str) else getattr(known[key].type, "__name__", "")
        if hint and not _matches(value, hint):
            want = " or ".join(_WORDS.get(h.strip(), h.strip()) for h in hint.split("|"))
            raise SettingsError(f"{name}: setting {key!r} must be {want}, got {value!r}")
    try:
        return cls(**raw)
    except TypeError as e:
        raise SettingsError(f"{name}: {e}") from None


def check_positive(name: str, **values: float) -> None:
    for key, v in values.items():
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise SettingsError(f"{name}: setting {key!r} must be positive and finite, got {v!r}")


def check_nonnegative(name: str, **values: float) -> None:
    for key, v in values.items():
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise SettingsError(f"{name}: setting {key!r} must be >= 0 and finite, got {v!r}")


def check_choice(name: str, key: str, value, choices) -> None:
    """``value`` must be one of ``choices``; the error names the controller, the setting and the options."""
    if value not in choices:
        raise SettingsError(f"{name}: {key} {value!r} unknown; use {', '.join(map(str, choices))}")


def as_matrix(name: str, key: str, value, n: int) -> np.ndarray:
    """A scalar, a length-n diagonal or an n x n matrix as an n x n array."""
    try:
        if isinstance(value, bool) or any(isinstance(v, bool) for v in np.ravel(np.asarray(value, dtype=object))):
            raise ValueError
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise SettingsError(f"{name}: setting {key!r} must be a number, {n} numbers or {n}x{n} numbers, "
                            f"got {value!r}") from None
    if a.ndim == 0:
        a = a * np.eye(n)
    elif a.shape == (n,):
        a = np.diag(a)
    if a.shape != (n, n) or not np.isfinite(a).all():
        raise SettingsError(f"{name}: setting {key!r} must be a scalar, {n} diagonal entries or {n}x{n}")
    return a


def require_positive_definite(name: str, key: str, m: np.ndarray, semi: bool = False) -> None:
    if not np.allclose(m, m.T):
        raise SettingsError(f"{name}: setting {key!r} must be symmetric")
    ev = np.linalg.eigvalsh(m)
    if ev.min() < 0 or (not semi and ev.min() <= 0):
        kind = "positive semi-definite" if semi else "positive definite"
        raise SettingsError(f"{name}: setting {key!r} must be {kind} (eigenvalues {ev.round(6)})")


class Controller(ABC):
    """Base class. Subclasses set ``name`` and ``Settings``, design in ``__init__`` (ending with
    ``self.reset()``), and implement ``reset`` and ``_step``."""

    name: ClassVar[str]
    Settings: ClassVar[type]

    def __init__(self, model: LinearModel, settings: Mapping[str, Any] | None = None):
        self.model = model
        self.settings = parse_settings(self.Settings, self.name, settings)
        rate = getattr(self.settings, "rate_hz", DEFAULT_RATE_HZ)
        check_positive(self.name, rate_hz=rate)
        self.rate_hz = float(rate)
        lim = getattr(self.settings, "fin_limit_deg", None)
        if lim is not None:
            check_positive(self.name, fin_limit_deg=lim)
        self.fin_limit_rad = math.radians(lim) if lim is not None else model.fin_limit_rad
        self.period_s = 1.0 / self.rate_hz

    @abstractmethod
    def reset(self) -> None:
        """Return to the initial (designed) condition."""

    @abstractmethod
    def _step(self, t_s: float, x: np.ndarray, depth_cmd_m: float) -> float:
        """Unsaturated stern-plane command (rad)."""

    def step(self, t_s: float, x: np.ndarray, depth_cmd_m: float) -> float:
        """Stern-plane command (rad) for measured state ``x`` and ``depth_cmd_m``, within the fin limit."""
        x = np.asarray(x, dtype=float)
        if x.shape != (4,) or not np.isfinite(x).all() or not math.isfinite(depth_cmd_m):
            raise ValueError(f"{self.name}: non-finite or malformed input at t = {t_s:.3f} s: "
                             f"x = {x}, depth command = {depth_cmd_m}")
        return self.control(t_s, x, float(depth_cmd_m))

    def control(self, t_s: float, x: np.ndarray, depth_cmd_m: float) -> float:
        """:meth:`step` for a caller that has checked its input (a finite float64 4-vector and a finite
        float command): the closed loop, once per control period."""
        u = float(self._step(t_s, x, depth_cmd_m))
        if not math.isfinite(u):
            raise FloatingPointError(f"{self.name}: non-finite fin command at t = {t_s:.3f} s")
        lim = self.fin_limit_rad
        return -lim if u < -lim else (lim if u > lim else u)

    def telemetry(self) -> dict[str, float]:
        """Internal signals for recordings (reference depth, gain norms, ...)."""
        return {}

    def reference_depth(self) -> float | None:
        """The reference model's depth (m) at the last step, if the controller has one."""
        return None

    def frozen_feedback(self) -> "tuple[np.ndarray, float] | None":
        """(K_x, k_int): the controller frozen as u = K_x x + k_int int(z - u_m) dt (+ terms in the
        command), for margins (controllers/margins.py); None where it is not such a loop."""
        return None

    @classmethod
    def batch(cls, controllers: "list[Controller]") -> "ControllerBatch":
        """One vectorised step over many designed controllers of this class with equal settings
        (each its own design); subclasses override it, the default loops over :meth:`control`."""
        return LoopedBatch(controllers)


class ControllerBatch:
    """Many controllers stepped as one: :meth:`control` takes the states of all vehicles, (n, 4),
    and their depth commands, (n,), and returns the (clipped) fin commands, (n,); a non-finite
    command is returned as NaN for the caller to report. Rows of vehicles the caller has stopped
    may hold anything and are ignored. A subclass computes what each controller's own
    :meth:`Controller.control` would, to rounding (agreement tested against single runs)."""

    def __init__(self, controllers: "list[Controller]"):
        if not controllers:
            raise ValueError("a controller batch needs at least one controller")
        kinds = {(type(c), repr(c.settings)) for c in controllers}
        if len(kinds) != 1:
            raise ValueError("controllers in a batch need one class and equal settings")
        self.controllers = list(controllers)
        self.n = len(controllers)
        self.period_s = controllers[0].period_s
        self.lim = np.array([c.fin_limit_rad for c in controllers])

    def stack(self, attr: str) -> np.ndarray:
        """An attribute of every controller as one array with the batch as the first axis."""
        return np.array([np.asarray(_get(c, attr), dtype=float) for c in self.controllers])

    def reset(self) -> None:
        raise NotImplementedError

    def control(self, t_s: float, x: np.ndarray, depth_cmd_m: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def clip(self, u: np.ndarray) -> np.ndarray:
        """Within the fin limit, as :meth:`Controller.control`; NaN where ``u`` is not finite."""
        return np.where(np.isfinite(u), np.minimum(np.maximum(u, -self.lim), self.lim), math.nan)

    def telemetry(self) -> dict[str, np.ndarray]:
        return {}

    def reference_depth(self) -> np.ndarray | None:
        return None


def _get(obj, dotted: str):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


class LoopedBatch(ControllerBatch):
    """The fallback batch: each controller's own :meth:`Controller.control`, one after another."""

    def reset(self) -> None:
        for c in self.controllers:
            c.reset()

    def control(self, t_s, x, depth_cmd_m):
        out = np.empty(self.n)
        for b, c in enumerate(self.controllers):
            try:
                out[b] = c.control(t_s, x[b], float(depth_cmd_m[b]))
            except FloatingPointError:
                out[b] = math.nan
        return out

    def telemetry(self):
        rows = [c.telemetry() for c in self.controllers]
        return {k: np.array([r.get(k, math.nan) for r in rows]) for k in rows[0]} if rows else {}

    def reference_depth(self):
        refs = [c.reference_depth() for c in self.controllers]
        return None if refs[0] is None else np.array(refs, dtype=float)


def rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """sum_i a[..., i] * b[..., i], added left to right: a stated order of summation, the same for a
    row whatever the batch around it (BLAS promises no order)."""
    out = a[..., 0] * b[..., 0]
    for i in range(1, a.shape[-1]):
        out = out + a[..., i] * b[..., i]
    return out


def matvec(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    """m[..., r, c] @ v[..., c] per batch row, as :func:`rowdot` (fixed order)."""
    return rowdot(m, v[..., None, :])


# -- primitives for a law written once --------------------------------------------------------
# A law that serves one controller and a batch is one function ``law(k, ops, ...)``: ``k`` is the
# controller or its batch (the same attribute names, floats or (n,) arrays), ``ops`` one of these
# two. The arithmetic operators, abs() and the comparisons are the law's own and mean the same on
# floats and arrays; ``&`` and ``|`` join conditions in both. Nothing of any law is in them.

class One:
    """One controller: a state is a float64 4-vector, per-row values are Python floats, vectors (4,)
    arrays."""
    columns = staticmethod(np.ndarray.tolist)                      # a state's entries, as floats
    mv = staticmethod(np.ndarray.dot)                              # matrix times each row's vector (BLAS)
    sv = staticmethod(operator.mul)                                # each row's value times its vector
    div = staticmethod(operator.truediv)                           # each row's vector over its value
    idle = staticmethod(operator.not_)                             # no row selected: a term can be skipped
    every = staticmethod(bool)                                     # every row selected
    value = float                                                  # a design constant as a per-row value
    stack = staticmethod(np.array)                                 # per-row values side by side: a vector
    sqrt = staticmethod(math.sqrt)
    z = staticmethod(operator.itemgetter(2))                       # each row's z entry

    @staticmethod
    def dot(a, b):                                                 # each row's a . b (BLAS)
        return float(a.dot(b))

    @staticmethod
    def minus_z(v, s):                                             # v - [0, 0, s, 0], each row
        v = v.copy()
        v[2] -= s
        return v

    @staticmethod
    def clip(v, lo, hi):                                           # per-row values within [lo, hi]
        return min(max(v, lo), hi)

    @staticmethod
    def pick(mask, a, b):                                          # a where mask, else b (values or vectors)
        return a if mask else b

    pick_rows = pick

    @staticmethod
    def keep(mask, new, old):                                      # (K_x, K_u, k_b): new where mask, else old
        return new if mask else old

    @staticmethod
    def saturate(k, u):                                            # the fin command within the fin limit
        return min(max(u, -k.fin_limit_rad), k.fin_limit_rad)

    @staticmethod
    def same_sign(a, b):                                           # np.sign(a) == np.sign(b), but NaN counts as 0
        return (a > 0) - (a < 0) == (b > 0) - (b < 0)

    @staticmethod
    def entry(v, i):                                               # each row's i-th entry of a vector
        return float(v[i])


class Many(One):
    """A batch: states (n, 4), per-row values (n,) arrays, vectors (n, m); sums in a fixed order."""
    columns = staticmethod(operator.attrgetter("T"))               # each column, (n,)
    mv = staticmethod(matvec)
    dot = staticmethod(rowdot)
    stack = staticmethod(np.column_stack)
    sqrt = staticmethod(np.sqrt)
    every = staticmethod(np.all)
    pick = staticmethod(np.where)
    value = staticmethod(np.asarray)

    @staticmethod
    def sv(s, v):
        return s[:, None] * v

    @staticmethod
    def div(v, s):
        return v / s[:, None]

    @staticmethod
    def z(v):
        return v[:, 2]

    @staticmethod
    def minus_z(v, s):
        v = v.copy()
        v[:, 2] -= s
        return v

    @staticmethod
    def clip(v, lo, hi):
        return np.minimum(np.maximum(v, lo), hi)

    @staticmethod
    def pick_rows(mask, a, b):
        return np.where(mask[:, None], a, b)

    @staticmethod
    def keep(mask, new, old):
        return np.where(mask[:, None], new[0], old[0]), np.where(mask, new[1], old[1]), np.where(mask, new[2], old[2])

    @staticmethod
    def idle(mask):
        return not mask.any()

    @staticmethod
    def same_sign(a, b):
        return np.sign(a) == np.sign(b)

    @staticmethod
    def entry(v, i):
        return v[:, i].copy()

    @staticmethod
    def saturate(k, u):
        return k.clip(u)  # NaN where u is not finite, for the caller to report
