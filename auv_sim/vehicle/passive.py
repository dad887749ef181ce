"""One process-wide mjcb_passive callback that dispatches to the plant owning each model.

MuJoCo's passive callback is global. It is installed as a ctypes function pointer that receives
raw mjModel/mjData addresses: models without a registered handler (a bare model, or a model being
compiled, which a Python-object callback cannot even be called for) are ignored, so two plants
and any other MuJoCo use in one process do not interfere. A handler must not raise into C:
errors are caught, kept, and re-raised by the plant after the step (see RemusPlant.step).
The callback is removed when the last handler is unregistered.
"""

from __future__ import annotations

import ctypes
import weakref
from typing import Callable

import mujoco

_handlers: dict[int, weakref.WeakMethod] = {}


def _dispatch(model_ptr: int, data_ptr: int) -> None:
    ref = _handlers.get(model_ptr)
    handler = ref() if ref is not None else None
    if handler is not None:
        handler(data_ptr)


_C_DISPATCH = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(_dispatch)


def register(model: mujoco.MjModel, handler: Callable[[int], None]) -> None:
    """Route ``model``'s passive callback to the bound method ``handler(data_address)`` (held weakly)."""
    current = mujoco.get_mjcb_passive()
    if current is None:
        mujoco.set_mjcb_passive(_C_DISPATCH)
    elif current is not _C_DISPATCH:
        raise RuntimeError("another mjcb_passive callback is installed; auv_sim will not replace it")
    if model._address in _handlers:
        raise RuntimeError("this MjModel already has a passive handler registered")
    _handlers[model._address] = weakref.WeakMethod(handler)


def unregister(address: int) -> None:
    """Remove the handler of the model at ``address``; uninstall the callback if none is left."""
    _handlers.pop(address, None)
    if not _handlers and mujoco.get_mjcb_passive() is _C_DISPATCH:
        mujoco.set_mjcb_passive(None)


def installed() -> bool:
    """True while this module's dispatcher is MuJoCo's passive callback."""
    return mujoco.get_mjcb_passive() is _C_DISPATCH


def registered() -> int:
    """Number of models with a live handler (for tests)."""
    return len(_handlers)
