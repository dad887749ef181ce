"""One process-wide mjcb_passive callback that dispatches to the plant owning each model.

MuJoCo's passive callback is global; plants register a handler for their own model and the
dispatcher ignores every other model, so two plants (or a plant and a bare model) in one process
do not interfere. The callback is removed when the last handler is unregistered.
"""

from __future__ import annotations

import weakref
from typing import Callable

import mujoco

_handlers: dict[int, weakref.WeakMethod] = {}


def _dispatch(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    ref = _handlers.get(model._address)
    handler = ref() if ref is not None else None
    if handler is not None:
        handler(model, data)


def register(model: mujoco.MjModel, handler: Callable[[mujoco.MjModel, mujoco.MjData], None]) -> None:
    """Route ``model``'s passive callback to the bound method ``handler`` (held weakly)."""
    current = mujoco.get_mjcb_passive()
    if current is None:
        mujoco.set_mjcb_passive(_dispatch)
    elif current is not _dispatch:
        raise RuntimeError("another mjcb_passive callback is installed; auv_sim will not replace it")
    if model._address in _handlers:
        raise RuntimeError("this MjModel already has a passive handler registered")
    _handlers[model._address] = weakref.WeakMethod(handler)


def unregister(address: int) -> None:
    """Remove the handler of the model at ``address``; uninstall the callback if none is left."""
    _handlers.pop(address, None)
    if not _handlers and mujoco.get_mjcb_passive() is _dispatch:
        mujoco.set_mjcb_passive(None)


def registered() -> int:
    """Number of models with a live handler (for tests)."""
    return len(_handlers)
