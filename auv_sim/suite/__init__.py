"""auv-sim as a dm_control suite: ``load("remus", "depth_step")`` gives a ``dm_control.rl.control.Environment``.

    from auv_sim import suite
    env = suite.load("remus", "depth_step", task_kwargs={"random": 0})
    policy = suite.controller_policy(env, "mrac")
    ts = env.reset()
    while not ts.last():
        ts = env.step(policy(ts))

Domains and tasks: :data:`ALL_TASKS`; the tasks are described in :mod:`auv_sim.suite.remus`.
"""

from __future__ import annotations

import os

# Headless (no display, no MUJOCO_GL chosen): no OpenGL backend, so importing dm_control neither
# warns about X11 nor needs one; set MUJOCO_GL (egl, osmesa, glfw) before importing to render.
if not os.environ.get("DISPLAY") and "MUJOCO_GL" not in os.environ:
    os.environ["MUJOCO_GL"] = "disable"

from ..common.errors import InputError  # noqa: E402
from . import remus  # noqa: E402
from .policy import controller_policy  # noqa: E402

_DOMAINS = {"remus": remus}
ALL_TASKS = tuple((name, task) for name, domain in _DOMAINS.items() for task in domain.SUITE)
BENCHMARKING = tuple((name, task) for name, domain in _DOMAINS.items()
                     for task in domain.SUITE.tagged("benchmarking"))


def load(domain_name: str, task_name: str, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None):
    """The environment of a (domain, task); ``task_kwargs={"random": seed}`` seeds its draws."""
    if domain_name not in _DOMAINS:
        raise InputError(f"unknown domain {domain_name!r}; known: {', '.join(_DOMAINS)}")
    tasks = _DOMAINS[domain_name].SUITE
    if task_name not in tasks:
        raise InputError(f"domain {domain_name!r} has no task {task_name!r}; known: {', '.join(tasks)}")
    return tasks[task_name](**(task_kwargs or {}), environment_kwargs=environment_kwargs)


__all__ = ["ALL_TASKS", "BENCHMARKING", "controller_policy", "load"]
