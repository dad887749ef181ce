"""Depth controllers for auv-sim. Each is one module against :class:`controllers.base.Controller`;
plug-ins (an entry point, a module or a file) are found and adapted by :mod:`controllers.plugins`."""

from __future__ import annotations

from typing import Any, Mapping

from auv_sim.vehicle.linear import LinearModel

from .base import Controller, SettingsError


def available_controllers() -> list[str]:
    """Every registered name: the shipped controllers and the installed entry points."""
    from .plugins import catalogue

    return sorted({name for name, _ in catalogue()})


def make_controller(name: str, model: LinearModel, settings: Mapping[str, Any] | None = None,
                    base_dir=None) -> Controller:
    """Design controller ``name`` on ``model`` with ``settings`` (see each module's Settings). ``name``
    is a registered name, ``"package.module:Class"`` or ``"path/file.py:Class"`` (relative to
    ``base_dir``, default the working folder): see :mod:`controllers.plugins`."""
    from auv_sim.common import arguments as arg

    arg.of_type("make_controller", "name", name, str, f"a controller name ({', '.join(available_controllers())})")
    arg.of_type("make_controller", "model", model, LinearModel, "a LinearModel (auv_sim.linear_model(name))")
    if settings is not None:
        arg.of_type("make_controller", "settings", settings, Mapping, "a mapping of settings or None")
    from .plugins import make

    return make(name, model, settings, base_dir)


__all__ = ["Controller", "SettingsError", "available_controllers", "make_controller"]
