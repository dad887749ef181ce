"""The one process-wide mjcb_passive callback, and the registry of the plants that need it.

MuJoCo's passive callback is global. Where the native library builds (auv_sim/vehicle/native.py),
the callback is its C function ``auv_passive``: it recognises a REMUS plant's model by the custom
numeric the plant writes into it, computes the native plants' forces itself and hands the
NumPy-backend plants to this module's Python dispatcher; every other model (a bare model, a model
being compiled) is ignored. Without the library, the Python dispatcher is the callback itself. A
Python handler must not raise into C: errors are caught, kept, and re-raised by the plant after the
step. The callback is removed when the last plant is closed.
"""

from __future__ import annotations

import ctypes
import weakref
from typing import Callable

import mujoco

_handlers: dict[int, weakref.WeakMethod | None] = {}  # model address -> NumPy handler (None: native)
_installed = None  # the callback object handed to MuJoCo while plants exist
_warning = None    # our mju_user_warning while plants exist (only where the user had none)


def _dispatch(model_ptr: int, data_ptr: int) -> None:
    ref = _handlers.get(model_ptr)
    handler = ref() if ref is not None else None
    if handler is not None:
        handler(data_ptr)


_C_DISPATCH = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(_dispatch)


def _callback():
    """The callback to install: the native one (with the Python dispatcher as its hook) if it loads."""
    from . import native

    ok, _ = native.available()
    if not ok:
        return _C_DISPATCH
    lib = native.library()
    lib.auv_set_python_hook(ctypes.cast(_C_DISPATCH, ctypes.c_void_p))
    return native.passive_callback()


def register(model: mujoco.MjModel, handler: Callable[[int], None] | None) -> None:
    """Add a plant's model: ``handler(data_address)`` (a bound method, held weakly) for the NumPy
    backend, None for a native plant, whose forces the C callback computes from the model alone."""
    global _installed, _warning
    current = mujoco.get_mjcb_passive()
    if current is None:
        _installed = _callback()
        mujoco.set_mjcb_passive(_installed)
    elif current is not _installed:
        raise RuntimeError("another mjcb_passive callback is installed; auv_sim will not replace it")
    if _warning is None and _installed is not _C_DISPATCH and mujoco.get_mju_user_warning() is None:
        from . import native

        _warning = native.warning_callback()
        mujoco.set_mju_user_warning(_warning)
    if model._address in _handlers:
        raise RuntimeError("this MjModel already has a passive handler registered")
    _handlers[model._address] = weakref.WeakMethod(handler) if handler is not None else None


def unregister(address: int) -> None:
    """Remove the model at ``address``; uninstall the callback if no plant is left."""
    global _warning
    _handlers.pop(address, None)
    if not _handlers and _installed is not None and mujoco.get_mjcb_passive() is _installed:
        mujoco.set_mjcb_passive(None)
        if _warning is not None and mujoco.get_mju_user_warning() is _warning:
            mujoco.set_mju_user_warning(None)
        _warning = None


def installed() -> bool:
    """True while this module's callback is MuJoCo's passive callback."""
    return _installed is not None and mujoco.get_mjcb_passive() is _installed


def native_callback_installed() -> bool:
    """True while the installed callback is the native one (not the Python dispatcher)."""
    return installed() and _installed is not _C_DISPATCH


def registered() -> int:
    """Number of registered plant models (for tests)."""
    return len(_handlers)
