"""Depth controllers for auv-sim. Each is one module against :class:`controllers.base.Controller`."""

from __future__ import annotations

from typing import Any, Mapping

from auv_sim.vehicle.linear import LinearModel

from .base import Controller, SettingsError


def _registry() -> dict[str, type[Controller]]:
    from .cl_mrac import CLMRAC
    from .l1 import L1
    from .lqr import LQR
    from .mrac import MRAC
    from .nn_mrac import NNMRAC
    from .pid import CascadePID

    return {c.name: c for c in (MRAC, NNMRAC, CascadePID, LQR, L1, CLMRAC)}


def available_controllers() -> list[str]:
    return sorted(_registry())


def make_controller(name: str, model: LinearModel, settings: Mapping[str, Any] | None = None) -> Controller:
    """Design controller ``name`` on ``model`` with ``settings`` (see each module's Settings)."""
    from auv_sim.common import arguments as arg

    arg.of_type("make_controller", "name", name, str, f"a controller name ({', '.join(available_controllers())})")
    arg.of_type("make_controller", "model", model, LinearModel, "a LinearModel (auv_sim.linear_model(name))")
    if settings is not None:
        arg.of_type("make_controller", "settings", settings, Mapping, "a mapping of settings or None")
    reg = _registry()
    if name not in reg:
        raise SettingsError(f"unknown controller {name!r}; known: {', '.join(sorted(reg))}")
    return reg[name](model, settings)


__all__ = ["Controller", "SettingsError", "available_controllers", "make_controller"]
