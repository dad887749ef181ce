"""The keys of a scenario's tables, declared on the dataclass fields that hold them: a field made by
:func:`key` is a TOML key with its default and its check; the check's error names the file, the
table, the key and the value. Nested tables and lists are kept read-only (:class:`FrozenTable`,
tuples) so that a parsed scenario cannot change under a run."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Mapping


class FrozenTable(dict):
    """A read-only table (a dict that refuses changes); picklable and copyable, equal to a dict."""

    def _refuse(self, *args, **kwargs):
        raise TypeError("a scenario's tables are read-only; use Scenario.with_changes")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = __ior__ = _refuse

    def __reduce__(self):
        return FrozenTable, (dict(self),)

    def __hash__(self) -> int:
        return hash(strict_key(self))


def frozen(v: Any) -> Any:
    """``v`` with every table made a :class:`FrozenTable` and every list a tuple, recursively."""
    if isinstance(v, Mapping):
        return FrozenTable({k: frozen(x) for k, x in v.items()})
    if isinstance(v, (list, tuple)):
        return tuple(frozen(x) for x in v)
    return v


def thawed(v: Any) -> Any:
    """A plain copy of ``v`` (dicts and lists, as TOML decodes them), for code that edits its input."""
    if isinstance(v, Mapping):
        return {k: thawed(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [thawed(x) for x in v]
    return v


def strict_key(v: Any) -> tuple:
    """A hashable key of ``v`` that tells 1, 1.0 and True apart (``==`` does not), for reuse decisions."""
    if isinstance(v, Mapping):
        return ("table", tuple(sorted((str(k), strict_key(x)) for k, x in v.items())))
    if isinstance(v, (list, tuple)):
        return ("list", tuple(strict_key(x) for x in v))
    return (type(v).__name__, repr(v))


class Checker:
    """Type and range checks whose errors name the file, the table, the key and the value."""

    def __init__(self, where: str, error: type[Exception]):
        self.where, self.error = where, error

    def fail(self, table: str, key: str, what: str, v: Any) -> None:
        raise self.error(f"{self.where}: [{table}] {key} {what}, got {v!r}")


Check = Callable[[Checker, str, str, Any], Any]  # (checker, table, key, value) -> the value to keep


def key(default: Any, check: Check) -> Any:
    """A dataclass field that is a TOML key: its default (a table default is copied) and its check."""
    if isinstance(default, Mapping):
        return dataclasses.field(default_factory=lambda: FrozenTable(default), metadata={"check": check})
    return dataclasses.field(default=default, metadata={"check": check})


def keys(cls: type) -> dict[str, dataclasses.Field]:
    """The fields of ``cls`` that are TOML keys, in order."""
    return {f.name: f for f in dataclasses.fields(cls) if "check" in f.metadata}


def defaults(cls: type) -> dict[str, Any]:
    """``{key: default}`` of a table type (None for a key without a default)."""
    out = {}
    for name, f in keys(cls).items():
        if f.default is not dataclasses.MISSING:
            out[name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[name] = f.default_factory()
        else:
            out[name] = None
    return out


def checked(c: Checker, table: str, cls: type, values: Mapping[str, Any]) -> dict[str, Any]:
    """Each key of ``values`` (a complete table) through its field's check, in field order."""
    return {name: f.metadata["check"](c, table, name, values[name]) for name, f in keys(cls).items()}


# -- checks --------------------------------------------------------------------------------------

def _is_number(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)


def number(lo: float | None = None, *, lo_open: bool = False, hi: float | None = None) -> Check:
    def check(c, table, key, v):
        if not _is_number(v):
            c.fail(table, key, "must be a finite number", v)
        if lo is not None and (v < lo or (lo_open and v == lo)):
            c.fail(table, key, f"must be {'>' if lo_open else '>='} {lo:g}", v)
        if hi is not None and v > hi:
            c.fail(table, key, f"must be <= {hi:g}", v)
        return float(v)
    return check


def positive(hi: float | None = None) -> Check:
    def check(c, table, key, v):
        if not _is_number(v) or v <= 0:
            c.fail(table, key, "must be a positive number", v)
        return number(hi=hi)(c, table, key, v)
    return check


def optional(inner: Check) -> Check:
    """None (the key left at its default), else ``inner``'s check."""
    def check(c, table, key, v):
        return None if v is None else inner(c, table, key, v)
    return check


def boolean(c, table, key, v):
    if not isinstance(v, bool):
        c.fail(table, key, "must be true or false", v)
    return v


def string(c, table, key, v):
    if not isinstance(v, str):
        c.fail(table, key, "must be a string", v)
    return v


def integer(lo: int) -> Check:
    def check(c, table, key, v):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            c.fail(table, key, "must be a non-negative integer" if lo == 0 else f"must be an integer >= {lo}", v)
        return v
    return check


def choice(*options: str) -> Check:
    def check(c, table, key, v):
        if v not in options:
            raise c.error(f"{c.where}: [{table}] {key} {v!r} unknown; use {' or '.join(map(repr, options))}")
        return v
    return check


def table(c, table, key, v):
    """Any table (a controller's settings: the controller checks them)."""
    if not isinstance(v, Mapping):
        c.fail(table, key, "must be a table", v)
    return frozen(v)


def number_table(c, table_, key, v):
    """A table of finite numbers (``scale``, ``overrides``)."""
    table(c, table_, key, v)
    for k, x in v.items():
        number()(c, table_, f"{key}.{k}", x)
    return frozen(v)


def numbers(n: int) -> Check:
    """A list of ``n`` finite numbers, kept as a tuple of floats."""
    def check(c, table, key, v):
        if not isinstance(v, (list, tuple)) or len(v) != n:
            c.fail(table, key, f"must be a list of {n} numbers", v)
        return tuple(number()(c, table, key, x) for x in v)
    return check


def pairs(what: str) -> Check:
    """A list of [a, b] number pairs (``what`` names them in the error), kept as a tuple of tuples."""
    def check(c, table, key, v):
        if not isinstance(v, (list, tuple)):
            c.fail(table, key, f"must be a list of {what} pairs", v)
        return tuple(numbers(2)(c, table, f"{key}[{i}]", s) for i, s in enumerate(v))
    return check
