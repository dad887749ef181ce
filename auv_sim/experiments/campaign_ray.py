"""The Ray backend of a campaign: chunks as Ray tasks on a cluster, or on a local Ray started here.

What it adds to Ray: an address is checked in seconds (Ray itself waits minutes on a port where no
cluster answers) and refused in one line; Ray's own SIGTERM handler (``sys.exit``) is replaced by the
caller's again, so an interrupt stores what finished and exits 128 + signal; a local Ray dies with
its parent (:class:`~.campaign_workers.Watchdog`); a chunk whose node or worker died runs again.
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import tempfile
import threading
from contextlib import contextmanager

from ..common.errors import InputError
from ..common.interrupts import Interrupted, raise_if_interrupted
from .campaign_workers import GROUP_SIGNALS, Watchdog, signals_blocked

PROBE_S = 5.0  # how long an address may take to accept a TCP connection
CONNECT_S = 5  # then how long Ray may try to reach its GCS there (RAY_gcs_server_port_wait_time_s overrides)
CHUNK_RETRIES = 3  # Ray retries a task whose worker or node died; then the runner resubmits it this often
BLAS_ENV = {"env_vars": {v: "1" for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}


def check_ray() -> None:
    """Refuse ``--backend ray`` without Ray installed."""
    # Ray's C++ failure handler (read at import) takes a SIGTERM during ray.init: a stack dump, SIGABRT
    os.environ.setdefault("RAY_DISABLE_FAILURE_SIGNAL_HANDLER", "1")
    try:
        import ray  # noqa: F401
    except ImportError:
        raise InputError("--backend ray needs Ray: pip install -e \".[ray]\"") from None


def check_address(address: str) -> None:
    """Refuse an address that is not ``auto``, ``HOST:PORT`` or ``ray://HOST:PORT``, or where nothing
    accepts a connection within :data:`PROBE_S`."""
    if address == "auto":
        return
    client = address.startswith("ray://")
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise InputError(f"--address {address!r}: expected auto, HOST:PORT or ray://HOST:PORT")
    if client:
        try:
            import grpc  # noqa: F401  (what ray[client] adds)
        except ImportError:
            raise InputError(f"--address {address}: the Ray client needs pip install \"ray[client]\" "
                             "(or this package's ray extra)") from None
    try:
        socket.create_connection((host, int(port)), timeout=PROBE_S).close()
    except OSError as e:
        reason = f"no answer in {PROBE_S:g} s" if isinstance(e, TimeoutError) else (e.strerror or str(e))
        raise InputError(f"--address {address}: no Ray cluster there ({reason})") from None


def _init(address: str | None, workers: int) -> None:
    import ray

    kwargs = {"address": address} if address else {"num_cpus": workers, "include_dashboard": False}
    main = threading.current_thread() is threading.main_thread()
    handlers = {s: signal.getsignal(s) for s in GROUP_SIGNALS} if main else {}
    if address:  # a port that answers but is no Ray GCS: Ray retries once a second, 20 times by default
        os.environ.setdefault("RAY_gcs_server_port_wait_time_s", str(CONNECT_S))
    try:
        # Held signals: a local Ray's processes inherit the mask (Ray itself holds SIGINT there), so the
        # group's SIGTERM or SIGHUP does not kill the raylet under the driver, whose C++ core then exits 1
        # before Python sees the signal; one that arrives during ray.init reaches our handler after it.
        with signals_blocked(), _stderr_kept_on_success(bool(address)):
            ray.init(runtime_env=BLAS_ENV, log_to_driver=False, logging_level="ERROR", **kwargs)
            _restore(handlers)
    except (ConnectionError, ValueError, RuntimeError, TimeoutError) as e:
        lines = [x.strip() for x in str(e).strip().splitlines() if x.strip()] or [type(e).__name__]
        first = lines[0] if not lines[0].endswith(":") or len(lines) == 1 else f"{lines[0]} {lines[1]}"
        raise InputError(f"--address {address}: {first}" if address else f"--backend ray: {first}") from None
    except SystemExit as e:  # SIGTERM while ray.init ran its own handler
        if e.code == signal.SIGTERM:
            raise Interrupted(signal.SIGTERM) from None
        raise
    finally:
        _restore(handlers)


def _restore(handlers: dict) -> None:
    for s, h in handlers.items():  # ray.init sets SIGTERM to sys.exit(15)
        signal.signal(s, h)


@contextmanager
def _stderr_kept_on_success(divert: bool):
    """Divert file descriptor 2 into a temporary file; give it back to stderr only if the block succeeds."""
    if not divert:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as f:
        os.dup2(f.fileno(), 2)
        ok = False
        try:
            yield
            ok = True
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            if ok:
                f.seek(0)
                sys.stderr.write(f.read().decode(errors="replace"))


def _lost_errors() -> tuple:
    import ray.exceptions as rx

    names = ("NodeDiedError", "WorkerCrashedError", "ObjectLostError", "OwnerDiedError", "LocalRayletDiedError")
    return tuple(getattr(rx, n) for n in names if hasattr(rx, n))


def run_ray(campaign, chunks: list, store_rows, workers: int, address: str | None, batch: bool = True) -> None:
    """Chunks as Ray tasks (one CPU each) on the cluster at ``address``, or on a local Ray started
    here with ``workers`` CPUs; ``store_rows(chunk, rows)`` is called as each returns. The caller
    ran :func:`check_ray` and :func:`check_address`."""
    import ray

    from .campaign_run import WorkersLost, _run_chunk

    started = not ray.is_initialized()
    watchdog = None
    if started and not address:
        watchdog = Watchdog()  # before ray.init: a kill during the start is covered too
    try:
        if started:
            _init(address, workers)
        task = ray.remote(num_cpus=1, max_retries=CHUNK_RETRIES)(_run_chunk)
        campaign_ref = ray.put(campaign)
        lost = _lost_errors()
        pending = {task.remote(campaign_ref, c, batch): (c, 0) for c in chunks}
        try:
            while pending:
                try:
                    ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=0.2)
                    for ref in ready:  # stored before an interrupt is raised: finished work is kept
                        c, tries = pending.pop(ref)
                        try:
                            rows = ray.get(ref)
                        except lost as e:
                            if tries >= CHUNK_RETRIES:
                                raise WorkersLost(f"a chunk of {len(c)} episodes failed {tries + 1} times on "
                                                  f"Ray: {type(e).__name__}") from None
                            pending[task.remote(campaign_ref, c, batch)] = (c, tries + 1)
                            continue
                        store_rows(c, rows)
                except Exception:
                    raise_if_interrupted()  # a local Ray going down with the group's signal: the signal's
                    raise
                raise_if_interrupted()
        except BaseException:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # noqa: BLE001 (a cluster going down: nothing left to cancel)
                    pass
            raise
    finally:
        if started and ray.is_initialized():
            ray.shutdown()
        if watchdog is not None:
            watchdog.close()
