"""Plug-in controllers: finding a controller by name, module or file, and the one adapter that puts a
plain class on the engine's :class:`~controllers.base.Controller` interface.

A scenario's ``[controller] name`` is one of: a registered name (shipped, or an installed package's
entry point in the group ``auv_sim.controllers``); ``"package.module:Class"``; ``"path/to/file.py:Class"``
(relative to the scenario file). The contract (docs/controllers.md, "Writing your own controller"):
``Class(model, settings)``, ``reset()``, ``step(t_s, x, depth_cmd_m) -> float``; optional ``rate_hz``,
``telemetry()``, ``reference_depth()``, ``frozen_feedback()``, a ``Settings`` dataclass and a batched
``step_batch`` (a shipped controller may also have ``observe_speed(u_mps)``, the measured surge speed
before each step: controllers/lqr_scheduled.py). Whatever breaks is one line naming the plug-in: :class:`PluginError` (bad input, exit 2)
where it shows while the controller is built, :class:`PluginFailed` (the run stops, exit 1) mid-run.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib
import importlib.util
import math
import numbers
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from auv_sim.vehicle.linear import LinearModel

from .base import DEFAULT_RATE_HZ, Controller, ControllerBatch, LoopedBatch, SettingsError, parse_settings

ENTRY_POINT_GROUP = "auv_sim.controllers"
# Settings the engine reads itself and a plug-in never sees: the fin limit the adapter clips to (the
# plant's, where a scenario sets [plant] fin_limit_deg) and the reference model of the metrics.
ENGINE_SETTINGS = ("fin_limit_deg", "reference")


class PluginError(SettingsError):
    """A plug-in cannot be loaded or built (import error, missing method, rejected settings): bad input."""


class PluginFailed(FloatingPointError):
    """A plug-in failed while running (its step raised, or returned what is not a finite number). A
    FloatingPointError, so that the closed loops stop the run (or the episode) with its partial result."""


@dataclass(frozen=True)
class DesignModel:
    """What a plug-in is designed on: x_dot = A x + B delta_s, x = [w (m/s), q (rad/s), z (m), theta (rad)],
    at surge speed U (m/s), with the stern plane within +-fin_limit_rad. ``linear`` is the engine's
    LinearModel (its coefficient set, its disturbance input E)."""

    A: np.ndarray
    B: np.ndarray
    U: float
    fin_limit_rad: float
    source: str
    linear: LinearModel


def _shipped() -> dict[str, type[Controller]]:
    from .cl_mrac import CLMRAC
    from .l1 import L1
    from .lqr import LQR, LQRBryson
    from .lqr_scheduled import ScheduledLQR
    from .mrac import MRAC
    from .nn_mrac import NNMRAC
    from .pid import CascadePID
    from .rl_ppo import RLPPO

    return {c.name: c for c in (MRAC, NNMRAC, CascadePID, LQR, LQRBryson, L1, CLMRAC, ScheduledLQR, RLPPO)}


def _entry_points() -> list:
    from importlib.metadata import entry_points

    return sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name)


def catalogue() -> list[tuple[str, str]]:
    """(name, where it comes from) of every registered controller: shipped ones, then entry points."""
    out = [(n, f"shipped, {c.__module__}.{c.__qualname__}") for n, c in sorted(_shipped().items())]
    shipped = set(_shipped())
    for ep in _entry_points():
        dist = getattr(ep, "dist", None)
        pkg = f"{dist.name} {dist.version}" if dist is not None else "an installed package"
        note = "; hidden by the shipped controller of that name" if ep.name in shipped else ""
        out.append((ep.name, f"entry point of {pkg}, {ep.value}{note}"))
    return out


def is_plugin(name: str) -> bool:
    """Whether ``name`` is not a shipped controller (a plug-in, or unknown)."""
    return name not in _shipped()


def absolute(name: str, base_dir: "str | Path | None") -> str:
    """``name`` with a file plug-in's path made absolute against ``base_dir`` (registered names and
    modules unchanged): a spec that means the same wherever it is read from."""
    path, sep, cls = name.rpartition(":")
    if not sep or not _is_path(path) or base_dir is None:
        return name
    return f"{(Path(base_dir) / Path(path).expanduser()).resolve()}:{cls}"


def plugin_file(name: str, base_dir: "str | Path | None") -> Path | None:
    """The file a file plug-in ``name`` ("path/to/file.py:Class") loads, relative paths from
    ``base_dir`` (the working folder where None); None for a registered name or a module."""
    path, sep, _ = name.rpartition(":") if isinstance(name, str) else ("", "", "")
    if not sep or not _is_path(path):
        return None
    return Path(absolute(name, base_dir or Path.cwd()).rpartition(":")[0])


def _is_path(text: str) -> bool:
    return text.endswith(".py") or "/" in text or "\\" in text


def load_class(name: str, base_dir: "str | Path | None" = None) -> tuple[type, str]:
    """The class ``name`` refers to and the label errors use; PluginError naming the problem."""
    if not isinstance(name, str) or not name.strip():
        raise PluginError(f"controller name must be a non-empty string, got {name!r}")
    shipped = _shipped()
    if name in shipped:
        return shipped[name], name
    label = f"plug-in {name!r}"
    for ep in _entry_points():
        if ep.name == name:
            try:
                return _checked(ep.load(), label), name
            except PluginError:
                raise
            except Exception as e:  # noqa: BLE001 - anything a plug-in's import raises is its error
                raise PluginError(f"{label}: cannot load entry point {ep.value}: {_why(e)}") from None
    target, sep, attr = name.rpartition(":")
    if not sep or not target or not attr:
        known = ", ".join(n for n, _ in catalogue())
        raise PluginError(f"unknown controller {name!r}; known: {known}; or give 'package.module:Class' or "
                          "'path/to/file.py:Class'")
    if _is_path(target):
        path = Path(target).expanduser()
        if not path.is_absolute():
            path = Path(base_dir or ".") / path
        module = _import_file(path.resolve(), label)
    else:
        try:
            module = importlib.import_module(target)
        except Exception as e:  # noqa: BLE001
            raise PluginError(f"{label}: cannot import {target}: {_why(e)}") from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise PluginError(f"{label}: {getattr(module, '__file__', target)} has no {attr!r}")
    return _checked(cls, label), name


def _import_file(path: Path, label: str):
    """The module of a plug-in file, imported once per process under a name of its own."""
    if not path.is_file():
        raise PluginError(f"{label}: no such file {path}")
    mod_name = "auv_sim_plugin_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    if mod_name in sys.modules:
        return sys.modules[mod_name]
    spec = importlib.util.spec_from_file_location(mod_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module  # dataclasses and pickling look the module up while it runs
    try:
        spec.loader.exec_module(module)
    except Exception as e:  # noqa: BLE001
        del sys.modules[mod_name]
        raise PluginError(f"{label}: cannot import {path}: {_why(e)}") from None
    return module


def _checked(cls, label: str) -> type:
    if not isinstance(cls, type):
        raise PluginError(f"{label}: is not a class but {type(cls).__name__}")
    missing = [m for m in ("reset", "step") if not callable(getattr(cls, m, None))]
    if missing:
        raise PluginError(f"{label}: {cls.__name__} has no {' and no '.join(f'{m}()' for m in missing)} method "
                          "(the contract: __init__(model, settings), reset(), step(t_s, x, depth_cmd_m) -> float)")
    settings = getattr(cls, "Settings", None)
    if settings is not None and not issubclass(cls, Controller) and not dataclasses.is_dataclass(settings):
        raise PluginError(f"{label}: {cls.__name__}.Settings must be a dataclass")
    return cls


def _why(e: BaseException) -> str:
    """An exception as one line: type, message and the innermost frame (file and line)."""
    text = " ".join(str(e).split()) or "(no message)"
    frames = [f for f in traceback.extract_tb(e.__traceback__)  # the plug-in's frames, not the importer's
              if not f.filename.startswith("<") and Path(f.filename).parent.name != "importlib"
              and f.filename != __file__]
    where = f" ({Path(frames[-1].filename).name}, line {frames[-1].lineno})" if frames else ""
    if isinstance(e, SyntaxError) and e.filename:
        where = f" ({Path(e.filename).name}, line {e.lineno})"
    return f"{type(e).__name__}: {text}{where}"


def make(name: str, model: LinearModel, settings: Mapping[str, Any] | None, base_dir=None) -> Controller:
    """Controller ``name`` designed on ``model``: a shipped class as it is, a plug-in in its adapter."""
    cls, label = load_class(name, base_dir)
    if not is_plugin(name):
        return cls(model, settings)
    return Plugin(cls, label, model, settings)


def _number(value, what: str, label: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise PluginError(f"plug-in {label!r}: {what} must be a number, got {value!r}")
    return float(value)


class Plugin(Controller):
    """A plug-in class behind the Controller interface: it designs the plug-in, checks what it returns
    (a finite real number), clips it to the fin limit and counts the clipped steps, and turns anything
    the plug-in raises into one line naming it (:class:`PluginError` while building, :class:`PluginFailed`
    while running; ``failure`` keeps the first)."""

    name = "plugin"
    Settings = dict

    def __init__(self, cls: type, label: str, model: LinearModel, settings: Mapping[str, Any] | None = None):
        self.cls, self.name, self.model = cls, label, model
        self.label = f"plug-in {label!r}"
        self._given = dict(settings or {})  # what a copy is designed from again
        raw = dict(self._given)
        lim, _ = (raw.pop(k, None) for k in ENGINE_SETTINGS)  # the reference is the metrics', built elsewhere
        if lim is not None and (isinstance(lim, bool) or not isinstance(lim, (int, float))
                                or not math.isfinite(lim) or lim <= 0):
            raise PluginError(f"{self.label}: setting 'fin_limit_deg' must be positive and finite, got {lim!r}")
        self.fin_limit_rad = math.radians(lim) if lim is not None else model.fin_limit_rad
        if issubclass(cls, Controller):
            given: Any = raw  # a Controller subclass parses its own settings
        elif getattr(cls, "Settings", None) is not None:
            given = parse_settings(cls.Settings, self.label, raw)
        else:
            given = raw
        self.settings = given
        design = DesignModel(model.A.copy(), model.B.copy(), float(model.U), self.fin_limit_rad, model.source, model)
        try:
            self.inner = cls(design if not issubclass(cls, Controller) else model, given)
        except (SettingsError, PluginError) as e:
            raise PluginError(f"{self.label}: rejected its settings: {e}") from None
        except Exception as e:  # noqa: BLE001
            raise PluginError(f"{self.label}: rejected its settings or model: {_why(e)}") from None
        rate = getattr(self.inner, "rate_hz", DEFAULT_RATE_HZ)
        self.rate_hz = _number(rate, "rate_hz", label)
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise PluginError(f"{self.label}: rate_hz must be positive and finite, got {rate!r}")
        self.period_s = 1.0 / self.rate_hz
        self.reset()
        if self.failure is not None:
            raise PluginError(self.failure)

    def __deepcopy__(self, memo) -> "Plugin":
        """A new design of the plug-in (its class, the same model and settings), not a copy of its
        objects: the engine copies the controller designed once for every run, and a user class need
        not be deep-copyable (a lock, a file, a handle); its ``__init__`` runs for each run, as the
        contract says."""
        return type(self)(self.cls, self.name, self.model, copy.deepcopy(self._given, memo))

    def reset(self) -> None:
        """The plug-in's reset(); one that raises is kept as the failure the next step reports."""
        self.failure, self.clipped_steps, self.steps, self.peak_raw_rad = None, 0, 0, 0.0
        try:
            self.inner.reset()
        except Exception as e:  # noqa: BLE001
            self.failure = f"{self.label}: reset() raised {_why(e)}"

    def _fail(self, what: str):
        if self.failure is None:
            self.failure = f"{self.label}: {what}"
        raise PluginFailed(self.failure)

    def _step(self, t_s, x, depth_cmd_m):  # the interface's abstract step: control() is overridden
        return self.control(t_s, x, depth_cmd_m)

    def control(self, t_s: float, x: np.ndarray, depth_cmd_m: float) -> float:
        if self.failure is not None:
            raise PluginFailed(self.failure)
        try:
            u = self.inner.step(t_s, x.copy(), depth_cmd_m)
        except Exception as e:  # noqa: BLE001
            self._fail(f"step() raised {_why(e)} at t = {t_s:.3f} s")
        return self._clip(u, t_s)

    def _clip(self, u, t_s: float) -> float:
        if isinstance(u, bool) or not isinstance(u, numbers.Real):
            self._fail(f"step() returned {_shown(u)}, not a number, at t = {t_s:.3f} s")
        u = float(u)
        if not math.isfinite(u):
            self._fail(f"step() returned {u}, not a finite number, at t = {t_s:.3f} s")
        self.steps += 1
        lim = self.fin_limit_rad
        if abs(u) > lim:
            self.clipped_steps += 1
            self.peak_raw_rad = max(self.peak_raw_rad, abs(u))
            return -lim if u < 0 else lim
        return u

    def _optional(self, method: str, default):
        f = getattr(self.inner, method, None)
        if f is None or self.failure is not None:
            return default
        try:
            return f()
        except Exception as e:  # noqa: BLE001
            self.failure = self.failure or f"{self.label}: {method}() raised {_why(e)}"
            return default

    def telemetry(self) -> dict[str, float]:
        rows = self._optional("telemetry", {})
        try:
            return {str(k): float(v) for k, v in dict(rows).items()}
        except (TypeError, ValueError):
            self.failure = self.failure or f"{self.label}: telemetry() must return names and numbers, got {_shown(rows)}"
            return {}

    def reference_depth(self) -> float | None:
        v = self._optional("reference_depth", None)
        if v is None:
            return None
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            self.failure = self.failure or f"{self.label}: reference_depth() returned {_shown(v)}, not a number"
            return None
        return float(v)

    def frozen_feedback(self):
        fb = self._optional("frozen_feedback", None)
        if fb is None:
            return None
        try:
            k_x, k_int = fb
            k_x, k_int = np.asarray(k_x, dtype=float).reshape(4), float(k_int)
        except (TypeError, ValueError):
            self.failure = self.failure or (f"{self.label}: frozen_feedback() must return (K_x (4 numbers), k_int) "
                                            f"or None, got {_shown(fb)}")
            return None
        return k_x, k_int

    @property
    def state_vector(self):
        """The plug-in's ``state_vector()`` as a flat float array, where it has one: what the real
        loop's margins (controllers/sampled_loop.py) linearise over. An AttributeError where it has
        none, so that ``hasattr`` tells, as for a shipped controller without state."""
        f = self._state_methods()[0]
        return lambda: np.asarray(f(), dtype=float).ravel()

    @property
    def load_state_vector(self):
        """The plug-in's ``load_state_vector(v)``, where it has both methods (see :attr:`state_vector`)."""
        return self._state_methods()[1]

    def _state_methods(self):
        get, put = (getattr(self.inner, m, None) for m in ("state_vector", "load_state_vector"))
        if not (callable(get) and callable(put)):
            raise AttributeError(f"{self.label} has no state_vector() and load_state_vector(v)")
        return get, put

    def note(self) -> str | None:
        """What the run should say of the plug-in beyond its metrics: steps clipped to the fin limit."""
        if not self.clipped_steps:
            return None
        return (f"{self.label} asked for more than the fin limit of {math.degrees(self.fin_limit_rad):.3g} deg in "
                f"{self.clipped_steps} of {self.steps} steps (at most {math.degrees(self.peak_raw_rad):.3g} deg); "
                "clipped")

    @classmethod
    def batch(cls, controllers: "list[Plugin]") -> ControllerBatch:
        if len({c.cls for c in controllers}) != 1:
            raise ValueError("plug-ins in a batch need one class")
        if callable(getattr(controllers[0].cls, "step_batch", None)):
            return PluginBatch(controllers)
        return LoopedBatch(controllers)


class PluginBatch(LoopedBatch):
    """A plug-in's own ``step_batch(controllers, t_s, x (n, 4), depth_cmd_m (n,)) -> (n,)`` over its
    instances, checked and clipped row by row as :meth:`Plugin.control`; a failure stops every row."""

    def control(self, t_s, x, depth_cmd_m):
        ps = self.controllers
        if any(p.failure for p in ps):
            return np.full(self.n, math.nan)
        try:
            u = ps[0].cls.step_batch([p.inner for p in ps], t_s, x.copy(), np.array(depth_cmd_m, dtype=float))
            u = np.asarray(u)
            if u.shape != (self.n,) or u.dtype.kind not in "iuf":
                raise TypeError(f"returned {_shown(u)}, not {self.n} numbers")
        except Exception as e:  # noqa: BLE001
            why = str(e) if isinstance(e, TypeError) and str(e).startswith("returned") else f"raised {_why(e)}"
            for p in ps:
                p.failure = p.failure or f"{p.label}: step_batch() {why} at t = {t_s:.3f} s"
            return np.full(self.n, math.nan)
        out = np.empty(self.n)
        for b, p in enumerate(ps):
            try:
                out[b] = p._clip(u[b].item(), t_s)
            except PluginFailed:
                out[b] = math.nan
        return out


def _shown(v) -> str:
    text = repr(v)
    return (text if len(text) <= 60 else text[:57] + "...") + f" ({type(v).__name__})"


def _unwrapped(ctrl):
    """The Plugin behind ``ctrl`` (through any wrappers' ``inner``: prefilter, governor), or None."""
    c = ctrl
    while c is not None and not isinstance(c, Plugin):
        c = getattr(c, "inner", None)
    return c


def failure_of(ctrl) -> str | None:
    """The plug-in's own failure behind ``ctrl``, or None."""
    p = _unwrapped(ctrl)
    return p.failure if p is not None else None


def note_of(ctrl) -> str | None:
    """The plug-in's note on the run (steps clipped to the fin limit), or None."""
    p = _unwrapped(ctrl)
    return p.note() if p is not None else None
