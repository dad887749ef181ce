"""Interrupts that stop a run at a clean point instead of inside MuJoCo's passive callback.

Python raises KeyboardInterrupt wherever the main thread happens to be; inside a ctypes callback
that exception is printed and swallowed ("Exception ignored on calling ctypes callback function"),
so one RK4 stage silently runs without hydrodynamics. Inside :func:`deferred_signals` SIGINT,
SIGTERM and SIGHUP (a closed terminal or ssh session: treated as SIGTERM) only record the signal;
the loops call :func:`raise_if_interrupted` between steps, and the block raises :class:`Interrupted`
on exit if nobody did. A second signal while one is pending raises at once (the user insists).
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
_pending: list[int] = []  # signals received and not yet raised
_active = False


class Interrupted(KeyboardInterrupt):
    """SIGINT, SIGTERM or SIGHUP, raised at a clean point; ``exit_status`` is 128 + the signal number."""

    def __init__(self, signum: int):
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum
        self.exit_status = 128 + signum

    def __reduce__(self):  # picklable, so that it crosses a process pool unchanged
        return type(self), (self.signum,)


def _record(signum, frame) -> None:
    if _pending:
        raise Interrupted(signum)
    _pending.append(signum)


def raise_if_interrupted() -> None:
    """Raise :class:`Interrupted` if a signal arrived since the last check."""
    if _pending:
        raise Interrupted(_pending.pop())


@contextmanager
def deferred_signals():
    """Defer SIGINT, SIGTERM and SIGHUP to the next :func:`raise_if_interrupted` (main thread; re-entrant)."""
    global _active
    if _active or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in SIGNALS}
    for s in SIGNALS:
        if old[s] is not signal.SIG_IGN:  # an ignored signal stays ignored (campaign workers: the parent decides)
            signal.signal(s, _record)
    _active = True
    ok = False
    try:
        yield
        ok = True
    finally:
        _active = False
        for s, h in old.items():
            signal.signal(s, h)
        if ok:
            raise_if_interrupted()
        else:
            _pending.clear()
