"""The project's controllers as dm_env policies: TimeStep -> stern-plane action."""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from ..common.errors import InputError
from ..experiments.experiment import build_controller, design_model
from ..experiments.scenario import Replace, load


def controller_policy(env, name: str, settings: Mapping[str, Any] | None = None) -> Callable:
    """A callable from TimeStep to action that runs controller ``name`` designed on the task's design
    model, at the environment's control step. ``settings`` are a scenario's [controller] settings;
    by default those of the shipped scenario ``<name>-step`` (so "mrac" is the controller that
    ``auv-sim run mrac-step`` runs), or the controller's defaults where there is none. It resets
    the controller on every FIRST step; the controller's rate must be the environment's. ``name`` may
    be a plug-in (controllers/plugins.py; a file path relative to the working folder)."""
    from pathlib import Path

    from auv_sim.controllers.plugins import absolute, is_plugin

    name = absolute(name, Path.cwd())  # a plug-in file named from here, not from the task's scenario
    if settings is None and is_plugin(name):
        settings = {}  # a plug-in's defaults
    if settings is None:
        try:
            settings = load(f"{name}-step").controller.settings
        except InputError:
            settings = {}
    sc = env.task.scenario.with_changes(controller=Replace({"name": name, "settings": dict(settings)}))
    ctrl, _ = build_controller(sc, design_model(sc))
    dt = env.control_timestep()
    if abs(ctrl.period_s - dt) > 1e-9:
        raise InputError(f"controller {name!r} runs at {ctrl.rate_hz:g} Hz; this environment's control step is "
                         f"{dt:g} s ({1 / dt:g} Hz): set rate_hz = {1 / dt:g}")
    state = {"t": 0.0}

    def policy(time_step) -> np.ndarray:
        if time_step.first():
            ctrl.reset()
            state["t"] = 0.0
        o = time_step.observation
        x = np.array((float(o["w_mps"]), float(o["q_rad_s"]), float(o["depth_change_m"]), float(o["pitch_rad"])))
        u = ctrl.control(state["t"], x, float(o["depth_change_command_m"]))  # the design's datum: the start
        state["t"] += dt
        return np.array([u])

    policy.controller = ctrl
    return policy
