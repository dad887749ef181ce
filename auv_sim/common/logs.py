"""How much the command line says on stderr: progress bars only when stderr is a terminal, and never
with ``--quiet`` or ``TQDM_DISABLE`` set; informational lines unless ``--quiet``; details with
``--verbose``. Errors and warnings are not governed here: they are always printed."""

from __future__ import annotations

import os
import sys

QUIET, NORMAL, VERBOSE = 0, 1, 2
_level = NORMAL


def set_level(level: int) -> None:
    """Set the verbosity for this process (the command line's ``--quiet`` / ``--verbose``)."""
    global _level
    _level = level


def level() -> int:
    return _level


def show_progress(stream=None) -> bool:
    """Whether to draw progress bars on ``stream`` (stderr): not with ``--quiet``, not when
    ``TQDM_DISABLE`` is set to anything (as tqdm reads it), and only on a terminal."""
    if _level <= QUIET or os.environ.get("TQDM_DISABLE"):
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # no stream, or a closed one
        return False


def progress_bar(iterable=None, **kwargs):
    """A tqdm bar on stderr, disabled where :func:`show_progress` says so (it then only iterates)."""
    from tqdm import tqdm

    return tqdm(iterable, file=sys.stderr, disable=not show_progress(), **kwargs)


def info(message: str) -> None:
    """An informational line on stderr (silenced by ``--quiet``)."""
    if _level >= NORMAL:
        print(message, file=sys.stderr)


def detail(message: str) -> None:
    """A detail on stderr, only with ``--verbose``."""
    if _level >= VERBOSE:
        print(message, file=sys.stderr)
