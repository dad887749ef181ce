"""Argument checks for the public Python API: a wrong type is a TypeError and a bad value an
InputError, each naming the function, the argument and what it got, so that a mistake is reported
where it is made rather than as an AttributeError deep inside."""

from __future__ import annotations

import math
import numbers

from .errors import InputError


def shown(value: object) -> str:
    """``value`` with its type, short enough for one line."""
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


def of_type(func: str, name: str, value, types, what: str):
    """``value`` if it is an instance of ``types`` (bools are not numbers), else a TypeError."""
    if not isinstance(value, types) or (isinstance(value, bool) and bool not in _as_tuple(types)):
        raise TypeError(f"{func}: {name} must be {what}, got {shown(value)}")
    return value


def number(func: str, name: str, value, *, positive: bool = False, lo: float | None = None,
           hi: float | None = None) -> float:
    """``value`` as a finite float within the bounds: a TypeError if it is not a real number, an
    InputError if it is out of range."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{func}: {name} must be a number, got {shown(value)}")
    v = float(value)
    bad = not math.isfinite(v) or (positive and v <= 0) or (lo is not None and v < lo) or (hi is not None and v > hi)
    if bad:
        want = "a positive finite number" if positive else "a finite number"
        if lo is not None:
            want += f" >= {lo:g}"
        if hi is not None:
            want += f" <= {hi:g}"
        raise InputError(f"{func}: {name} must be {want}, got {value!r}")
    return v


def count(func: str, name: str, value, lo: int = 1) -> int:
    """``value`` as an int >= ``lo``: a TypeError if it is not an integer, an InputError if too small."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{func}: {name} must be an integer, got {shown(value)}")
    if value < lo:
        raise InputError(f"{func}: {name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def _as_tuple(types) -> tuple:
    return types if isinstance(types, tuple) else (types,)
