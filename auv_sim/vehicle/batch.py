"""Many native REMUS plants stepped together: one C call advances every vehicle of a batch over a
control period and logs them into one array laid out [step][vehicle][LOG_WIDTH], so the closed
loop reads the whole batch's state at a step as one contiguous (vehicles, LOG_WIDTH) block.

Every argument of that call is bound once (a ``auv_batch`` struct of remus_native.c over this
object's arrays), so a control period costs one ctypes call of three arguments; the call also
decodes each vehicle's last row into :attr:`PlantBatch.state` ([w, q, z - start, theta], the
controller's input) and flags, per vehicle, a divergence, a non-finite state or a possible
departure from its envelope (:attr:`PlantBatch.flag`).

Each vehicle keeps its own model and data (so its own coefficients); its arithmetic is exactly
:meth:`RemusPlant.advance`'s (the same C function steps it), so a vehicle in a batch follows the
same trajectory as the plant stepped alone.
"""

from __future__ import annotations

import ctypes

import numpy as np

from . import native, passive
from .plant import LOG_WIDTH, PlantDiverged, PlantMisuse, RemusPlant

# PlantBatch.flag bits (remus_native.c, AUV_*): stopped short (diverged), non-finite decoded state,
# maybe outside the envelope (the closed loop confirms it exactly).
SHORT, NONFINITE, OUTSIDE = 1, 2, 4


class _Bound(ctypes.Structure):
    """remus_native.c's ``auv_batch``: every argument of the batch's step, bound once."""

    _fields_ = [("nb", ctypes.c_int), ("width", ctypes.c_int), ("rows", ctypes.c_int)] + [
        (name, ctypes.c_void_p) for name in ("m", "d", "active", "fin_cmd", "log", "last_good", "done", "warnings",
                                             "start", "envelope", "state", "flag")]


class PlantBatch:
    """Native-backend :class:`RemusPlant`\\ s with one timestep, stepped in lock-step. Holds each
    plant's stepping lock while open (a context manager): nothing else may step them meanwhile.

    The closed loop writes :attr:`fin_cmd` (rad) and :attr:`active`, then calls :meth:`step`;
    :attr:`start` (m, NED) is each vehicle's start depth, :attr:`envelope` each vehicle's
    [max pitch (rad), max depth error (m), surface (0/1), lo, hi] (lo, hi: the depths commanded
    so far, m from the start) for the quick envelope test. Without an envelope nothing is
    flagged outside."""

    def __init__(self, plants: list[RemusPlant], rows: int):
        if not plants:
            raise ValueError("a plant batch needs at least one plant")
        dt = plants[0].timestep_s
        for p in plants:
            if p.closed:
                p._refuse_closed("batch")
            if p.backend != "native" or p._lib is None:
                raise ValueError("a plant batch needs native-backend plants")
            if p.timestep_s != dt:
                raise ValueError(f"plants in a batch need one timestep: {p.timestep_s} s against {dt} s")
        self.plants = list(plants)
        self.n = nb = len(plants)
        self.timestep_s = dt
        self.log = np.empty((rows, nb, LOG_WIDTH))
        self.active = np.ones(nb, dtype=np.intc)
        self.fin_cmd = np.zeros(nb)
        self.start = np.zeros(nb)
        self.envelope = np.zeros((nb, 5))
        self.envelope[:, :2] = np.inf
        self.state = np.zeros((nb, 4))
        self.flag = np.zeros(nb, dtype=np.intc)
        self._done = np.zeros(nb, dtype=np.intc)
        lib = self._lib = native.library()
        self._warn_size = lib.auv_warning_size()
        self._warnings = ctypes.create_string_buffer(nb * self._warn_size)
        self._models = (ctypes.c_void_p * nb)(*(p._addr[0] for p in plants))
        self._datas = (ctypes.c_void_p * nb)(*(p._addr[1] for p in plants))
        self._last_good = (ctypes.c_void_p * nb)(*(p._last_good.ctypes.data for p in plants))
        bound = self._bound = _Bound(nb, LOG_WIDTH, rows, *(ctypes.addressof(a) if isinstance(a, ctypes.Array) else a.ctypes.data
                                                           for a in (self._models, self._datas, self.active, self.fin_cmd,
                                                                     self.log, self._last_good, self._done,
                                                                     self._warnings, self.start, self.envelope,
                                                                     self.state, self.flag)))
        if ctypes.sizeof(bound) != lib.auv_batch_size():
            raise RuntimeError("auv_batch in remus_native.c and batch._Bound disagree")
        self._ref = ctypes.byref(bound)
        self._advance, self._decode = lib.auv_batch_advance, lib.auv_batch_decode
        self._held: list = []

    def __enter__(self) -> "PlantBatch":
        for p in self.plants:
            if not p._stepping.acquire(blocking=False):
                self.__exit__()
                raise PlantMisuse("a plant of the batch is being stepped elsewhere")
            self._held.append(p._stepping)
        return self

    def __exit__(self, *exc) -> None:
        for lock in self._held:
            lock.release()
        self._held = []

    def log_state(self, row: int) -> int:
        """Write every plant's current raw state into ``log[row]`` and decode the active ones
        (:attr:`state`, :attr:`flag`); returns the number flagged."""
        for b, p in enumerate(self.plants):
            p.log_state(self.log[row, b])
        return self._decode(self._ref, row)

    def step(self, first_row: int, n_steps: int) -> int:
        """``n_steps`` physics steps of every active vehicle, vehicle b commanded ``fin_cmd[b]``, logged
        into rows ``first_row ..``, then decoded; returns the number of vehicles flagged
        (:meth:`failures` gives the diverged ones). The caller holds the batch open and has checked
        the commands (finite) and the rows once; the C call refuses a replaced passive callback."""
        flagged = self._advance(self._ref, first_row, n_steps)
        if flagged < 0:
            self._refused(flagged, first_row, n_steps)
        return flagged

    def _refused(self, code: int, first_row: int, n_steps: int) -> None:
        if code == -1:
            raise PlantMisuse("the mjcb_passive callback was replaced by someone else; the plant's "
                              "hydrodynamics would not run (mujoco.set_mjcb_passive elsewhere?)")
        raise ValueError(f"rows {first_row}..{first_row + n_steps - 1} are outside the log of "
                         f"{self.log.shape[0]} rows")

    def failures(self) -> dict[int, PlantDiverged]:
        """The vehicles that stopped short in the last :meth:`step`, with their errors (their rows
        from the failing step on are not written)."""
        failed: dict[int, PlantDiverged] = {}
        for b in np.flatnonzero(self.flag & SHORT):
            raw = self._warnings.raw[b * self._warn_size:(b + 1) * self._warn_size]
            said = raw.split(b"\0", 1)[0].decode(errors="replace").strip()
            try:
                self.plants[b]._diverged(said)
            except PlantDiverged as e:
                failed[int(b)] = e
        return failed

    def advance(self, fin_cmd_rad: np.ndarray, active: np.ndarray, first_row: int, n_steps: int
                ) -> dict[int, PlantDiverged]:
        """:meth:`step` with every check: ``n_steps`` physics steps of every active vehicle, vehicle b
        commanded ``fin_cmd_rad[b]``, logged into rows ``first_row ..``; the vehicles that diverged,
        with their errors."""
        if not self._held:
            raise PlantMisuse("step a PlantBatch inside 'with batch:'")
        if not passive.installed():
            raise PlantMisuse("the mjcb_passive callback was replaced by someone else; the plant's "
                              "hydrodynamics would not run (mujoco.set_mjcb_passive elsewhere?)")
        for b in np.flatnonzero(active):
            self.plants[b]._check_steppable()  # closed, or diverged and not reset: refused, as alone
        self.active[:] = active
        self.fin_cmd[:] = fin_cmd_rad
        bad = ~np.isfinite(self.fin_cmd) & (self.active != 0)
        if bad.any():
            raise ValueError(f"fin command of vehicle {int(np.argmax(bad))} is not finite")
        self.step(first_row, n_steps)
        return self.failures()

    def rows(self, b: int, upto: int) -> np.ndarray:
        """Vehicle ``b``'s first ``upto`` log rows, (upto, LOG_WIDTH) (a view)."""
        return self.log[:upto, b]

    def rows_done(self, b: int) -> int:
        """Good steps of vehicle ``b`` in the last :meth:`advance`."""
        return int(self._done[b])
