"""The sensors and Kalman filter of a group stepped in C (sense_native.c): the NumPy code's operations
in the same order, one call a control step, so that sensing costs little beside the closed loop (the
issue's 1.3x; scripts/bench_sensing.py). Built on first use with the C compiler into the cache folder
(common/cache.py), keyed by the source; without a compiler, or with ``AUV_SIM_SENSE_NATIVE=0``, the
NumPy code runs instead (:func:`available` says why)."""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import sys
from pathlib import Path

import numpy as np

from ..common.cache import cache_dir

SOURCE = Path(__file__).with_name("sense_native.c")
CFLAGS = ["-O2", "-fPIC", "-shared", "-std=c11", "-fno-fast-math", "-ffp-contract=off"]
_P = ctypes.c_void_p


class _Ctx(ctypes.Structure):
    """sense_native.c's ctx_t, field for field."""

    _fields_ = [(k, ctypes.c_int) for k in ("n", "nx", "m", "max_lat", "n_rec")] + [
        (k, _P) for k in ("gain", "offset", "bias", "bias_a", "lag_a", "resolution", "interval", "latency",
                          "state_index", "noise", "kick", "lost", "history", "lagged", "gm", "held", "next_t",
                          "fresh", "started", "phi", "gam", "qd", "r", "col_a", "col_b")] + [
        ("limit", ctypes.c_double)] + [
        (k, _P) for k in ("x", "p", "nis", "tmp", "truth", "u_prev", "est", "rec", "rec_episode", "rec_sensor")] + [
        ("n_all", ctypes.c_int)]


@functools.lru_cache(maxsize=1)
def _library():
    """The compiled library, or the reason there is none (a string)."""
    from ..vehicle.native import NativeUnavailable, cache_problem, compile_cached

    import mujoco

    # the MuJoCo version only because the shared record (native.cache_problem) holds it: two environments
    # with different MuJoCo sharing one cache keep a library each instead of rebuilding in turn
    key = hashlib.sha256(SOURCE.read_bytes() + " ".join(CFLAGS).encode() + sys.platform.encode()
                         + mujoco.__version__.encode()).hexdigest()[:16]
    out = cache_dir() / f"sense_native-{key}.so"
    if cache_problem(out) is not None:  # missing, or not what its record says (damaged): built again
        try:
            compile_cached(SOURCE, out, list(CFLAGS), ["-lm"])  # as the native plant's: synced, with its record
        except NativeUnavailable as e:
            return str(e)
    try:
        lib = ctypes.CDLL(str(out))
    except OSError as e:
        return f"cannot load {out}: {e}"
    if lib.auv_sense_ctx_size() != ctypes.sizeof(_Ctx):
        return "sense_native.c's context differs from native_sense.py's"
    lib.auv_sense_step.restype = ctypes.c_int
    lib.auv_sense_step.argtypes = [ctypes.POINTER(_Ctx), ctypes.c_int, ctypes.c_double]
    return lib


def available() -> str | None:
    """None where the C step can run, else why not (``AUV_SIM_SENSE_NATIVE=0`` asks for NumPy)."""
    if os.environ.get("AUV_SIM_SENSE_NATIVE", "1") == "0":
        return "AUV_SIM_SENSE_NATIVE=0"
    lib = _library()
    return lib if isinstance(lib, str) else None


class NativeGroup:
    """A group's bank (sensors.SensorBank, drawn) and filter (estimators.KalmanBatch, reset) stepped in C,
    writing the step's telemetry into ``record`` (n_ctrl, 17, all episodes) at the columns
    ``episodes``; ``sensors``: each channel's index in SENSORS. The bank's and filter's arrays are
    used in place (their state after a step is the NumPy code's)."""

    def __init__(self, bank, kf, record: np.ndarray, episodes: np.ndarray, sensors: list[int]):
        self.lib = _library()
        self.bank, self.kf = bank, kf
        n, m = bank.n, len(bank.names)
        self.truth = np.zeros((n, 4))
        self.u = np.zeros(n)
        self.est = np.zeros((n, 4))
        self.started = np.zeros(1, dtype=np.intc)
        self.keep = keep = {}  # every array the context points at, kept alive and contiguous

        def ptr(name, a, dtype=np.float64):
            a = np.ascontiguousarray(a, dtype=dtype)
            keep[name] = a
            return a.ctypes.data

        col_a = [r[0] for r in kf.rows]
        col_b = [r[1] if len(r) > 1 else -1 for r in kf.rows]
        nx = len(kf.names)
        c = self.ctx = _Ctx()
        c.n, c.nx, c.m, c.max_lat, c.n_rec, c.n_all = n, nx, m, bank.max_latency, record.shape[0], record.shape[2]
        for name in ("gain", "offset", "bias", "bias_a", "lag_a", "resolution", "interval"):
            setattr(c, name, ptr(name, getattr(bank, name)))
        c.latency = ptr("latency", bank.latency, np.int64)
        c.state_index = ptr("state_index", bank.index, np.int64)
        c.phi, c.gam, c.qd, c.r = ptr("phi", kf.phi), ptr("gam", kf.gam), ptr("qd", kf.qd), ptr("r", kf.r)
        c.col_a, c.col_b = ptr("col_a", col_a, np.int64), ptr("col_b", col_b, np.int64)
        c.limit = float(kf.limit)
        c.tmp = ptr("tmp", np.zeros((nx, nx)))
        c.truth, c.u_prev, c.est = self.truth.ctypes.data, self.u.ctypes.data, self.est.ctypes.data
        c.started = self.started.ctypes.data
        if not (record.flags.c_contiguous and record.dtype == np.float64):
            raise ValueError("the telemetry record must be a C-contiguous float64 array")
        c.rec = record.ctypes.data
        keep["record"] = record
        c.rec_episode = ptr("rec_episode", episodes, np.int64)
        c.rec_sensor = ptr("rec_sensor", sensors, np.int64)
        self.ref = ctypes.byref(c)

    def reset(self) -> None:
        """Point the context at the bank's fresh draws and state, and the filter's (after their reset)."""
        b, kf, c, keep = self.bank, self.kf, self.ctx, self.keep
        for name in ("noise", "kick", "history", "gm", "held", "next_t"):
            a = getattr(b, name)
            if not a.flags.c_contiguous or a.dtype != np.float64:
                a = np.ascontiguousarray(a, dtype=np.float64)
                setattr(b, name, a)
            keep[name] = a
            setattr(c, name, a.ctypes.data)
        b.lost = np.ascontiguousarray(b.lost, dtype=np.uint8)
        b.fresh = np.zeros(b.held.shape, dtype=np.uint8)
        b.lagged = np.zeros(b.held.shape)
        for name in ("lost", "fresh", "lagged"):
            keep[name] = getattr(b, name)
            setattr(c, name, keep[name].ctypes.data)
        self.started[0] = 0
        for name in ("x", "p", "nis"):
            a = np.ascontiguousarray(getattr(kf, name), dtype=np.float64)
            setattr(kf, name, a)
            keep[name] = a
            setattr(c, name, a.ctypes.data)

    def step(self, j: int, t: float, truth: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """The estimate [w q z theta] (n, 4) at control step ``j`` (time ``t``), the record's row j written."""
        self.truth[:] = truth
        self.u[:] = u_prev
        if self.lib.auv_sense_step(self.ref, j, t):
            raise IndexError(f"control step {j} is beyond the {self.ctx.n_rec} the sensors drew noise for")
        return self.est
