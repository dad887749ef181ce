"""The lives of a campaign's helper processes: how many local workers are useful, workers that leave
the signals to their parent and die with it, and a watchdog that ends a local Ray when its parent dies.

A worker holds the caller's pipes and its share of memory; one that outlives a SIGKILLed parent keeps
both (it was seen running 90 s later). Signals sent to the process group (Ctrl-C, ``kill -TERM -PGID``)
are the parent's to handle: it stores what finished and then stops the workers itself.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager

MAX_WORKERS = 1024  # more is refused as a typo, not capped
GROUP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))
_PR_SET_PDEATHSIG = 1


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity mask, which containers and taskset narrow)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def check_workers(requested: int | None) -> None:
    """Refuse a worker count that is not an integer in 1..MAX_WORKERS (None: the default)."""
    if requested is not None and (isinstance(requested, bool) or not isinstance(requested, int)
                                  or not 1 <= requested <= MAX_WORKERS):
        from ..common.errors import InputError

        raise InputError(f"--workers {requested!r}: expected an integer in 1..{MAX_WORKERS}")


def useful_workers(requested: int | None, n_chunks: int) -> tuple[int, str]:
    """(workers, a note when fewer than requested): no more than the usable CPUs (more only
    time-slice one core and multiply the memory) nor the chunks to run. ``None``: the usable CPUs.
    ``requested`` has passed :func:`check_workers`."""
    cpus = usable_cpus()
    want = cpus if requested is None else requested
    n = max(1, min(want, cpus, n_chunks))
    note = ""
    if requested is not None and n < requested:
        why = [f"{cpus} usable CPU{'s' * (cpus != 1)}"] if cpus < requested else []
        if n_chunks < requested:
            why.append(f"{n_chunks} chunk{'s' * (n_chunks != 1)} to run")
        note = f"--workers {requested}: using {n} ({' and '.join(why)})"
    return n, note


def leave_signals_to_parent(parent_pid: int) -> None:
    """A worker's initializer: ignore the group's SIGINT, SIGTERM and SIGHUP (the parent decides),
    and die with the parent (Linux: a parent-death SIGKILL; elsewhere a thread watching its pid)."""
    for s in GROUP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)  # discards one held since the start (see signals_blocked)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, GROUP_SIGNALS)
    if not _parent_death_signal(signal.SIGKILL):
        threading.Thread(target=_exit_when_orphaned, args=(parent_pid,), daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the death signal was armed
        os._exit(1)


@contextmanager
def signals_blocked():
    """Hold the group's signals in this thread while it starts workers: a started process inherits
    the mask, so a Ctrl-C during a worker's start-up waits, in that worker, for its initializer to
    ignore it (not a KeyboardInterrupt traceback from its imports); here it is delivered on exit."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, GROUP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _parent_death_signal(signum: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _exit_when_orphaned(parent_pid: int, period_s: float = 1.0) -> None:
    import time

    while os.getppid() == parent_pid:
        time.sleep(period_s)
    os._exit(1)


# The watchdog runs as its own small interpreter (-I: no site, no auv_sim import), in its own session
# so that the group's signals miss it, holding none of the caller's pipes. It notes the parent's
# descendants started after it, twice a second; when its stdin pipe from the parent says "kill" or
# reaches EOF (the parent died, by SIGKILL too), it SIGKILLs those still alive (checked by pid and
# start time, so a reused pid is left alone); "done" ends it without killing.
_WATCHDOG = r"""
import os, select, signal, sys
parent = int(sys.argv[1])
def start(pid):
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            return f.read().rsplit(b")", 1)[1].split()[19]
    except OSError:
        return None
def descendants():
    kids = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", "rb") as f:
                    kids.setdefault(int(f.read().rsplit(b")", 1)[1].split()[1]), []).append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    out, todo = {}, [parent]
    while todo:
        for k in kids.get(todo.pop(), []):
            if k != os.getpid():
                out[k] = start(k)
                todo.append(k)
    return out
before = set(descendants())  # the caller's own children are not the watchdog's business
os.write(1, b"ready\n")
os.close(1)
known = {}
while True:
    ready, _, _ = select.select([0], [], [], 0.5)
    if ready:
        line = os.read(0, 64)
        if line.startswith(b"done"):
            sys.exit(0)
        if not line or line.startswith(b"kill"):
            break
    known.update((k, t) for k, t in descendants().items() if k not in before)
known.update((k, t) for k, t in descendants().items() if k not in before)
for pid, t in known.items():
    if t is not None and start(pid) == t:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
"""


class Watchdog:
    """Kills this process's descendants (a local Ray's raylet, GCS, agents and workers) if this
    process dies without calling :meth:`close`; Linux only (it reads /proc), a no-op elsewhere."""

    def __init__(self):
        self._proc = None
        if sys.platform.startswith("linux") and os.path.isdir("/proc"):
            self._proc = subprocess.Popen([sys.executable, "-I", "-c", _WATCHDOG, str(os.getpid())],
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          stderr=subprocess.DEVNULL, start_new_session=True, close_fds=True)
            self._proc.stdout.readline()  # "ready": it knows which children were there before it
            self._proc.stdout.close()

    @property
    def pid(self) -> int | None:
        return self._proc.pid if self._proc else None

    def close(self, kill_leftovers: bool = True) -> None:
        """Stop watching; first kill what is left of the processes started since (a Ray whose start
        was interrupted, agents that outlived their raylet), unless ``kill_leftovers`` is false."""
        if self._proc is None:
            return
        try:
            self._proc.stdin.write(b"kill\n" if kill_leftovers else b"done\n")
            self._proc.stdin.close()
        except OSError:
            pass
        try:
            self._proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._proc = None
