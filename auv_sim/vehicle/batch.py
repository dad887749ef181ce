"""Many native REMUS plants stepped together: one C call advances every vehicle of a batch over a
control period and logs them into one array laid out [step][vehicle][LOG_WIDTH], so the closed
loop reads the whole batch's state at a step as one contiguous (vehicles, LOG_WIDTH) block.

Each vehicle keeps its own model and data (so its own coefficients); its arithmetic is exactly
:meth:`RemusPlant.advance`'s (the same C function steps it), so a vehicle in a batch follows the
same trajectory as the plant stepped alone.
"""

from __future__ import annotations

import ctypes

import numpy as np

from . import native, passive
from .plant import LOG_WIDTH, PlantDiverged, PlantMisuse, RemusPlant


class PlantBatch:
    """Native-backend :class:`RemusPlant`\\ s with one timestep, stepped in lock-step. Holds each
    plant's stepping lock while open (a context manager): nothing else may step them meanwhile."""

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
        self._lib = native.library()
        self._models = (ctypes.c_void_p * nb)(*(p._addr[0] for p in plants))
        self._datas = (ctypes.c_void_p * nb)(*(p._addr[1] for p in plants))
        self._last_good = (ctypes.c_void_p * nb)(*(p._last_good.ctypes.data for p in plants))
        self._active = np.ones(nb, dtype=np.intc)
        self._done = np.zeros(nb, dtype=np.intc)
        self._cmd = np.zeros(nb)
        self._warn_size = self._lib.auv_warning_size()
        self._warnings = ctypes.create_string_buffer(nb * self._warn_size)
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

    def log_state(self, row: int) -> None:
        """Write every plant's current raw state into ``log[row]``."""
        for b, p in enumerate(self.plants):
            p.log_state(self.log[row, b])

    def advance(self, fin_cmd_rad: np.ndarray, active: np.ndarray, first_row: int, n_steps: int
                ) -> dict[int, PlantDiverged]:
        """``n_steps`` physics steps of every active vehicle, vehicle b commanded ``fin_cmd_rad[b]``,
        logged into rows ``first_row ..``; the vehicles that diverged, with their errors (their rows
        from the failing step on are not written)."""
        if not self._held:
            raise PlantMisuse("step a PlantBatch inside 'with batch:'")
        if not passive.installed():
            raise PlantMisuse("the mjcb_passive callback was replaced by someone else; the plant's "
                              "hydrodynamics would not run (mujoco.set_mjcb_passive elsewhere?)")
        if not 0 <= first_row <= self.log.shape[0] - n_steps:
            raise ValueError(f"rows {first_row}..{first_row + n_steps - 1} are outside the log of "
                             f"{self.log.shape[0]} rows")
        for b in np.flatnonzero(active):
            self.plants[b]._check_steppable()  # closed, or diverged and not reset: refused, as alone
        self._active[:] = active
        self._cmd[:] = fin_cmd_rad
        bad = ~np.isfinite(self._cmd) & active
        if bad.any():
            raise ValueError(f"fin command of vehicle {int(np.argmax(bad))} is not finite")
        short = self._lib.auv_step_batch(self.n, self._models, self._datas, self._active.ctypes.data, n_steps,
                                         self._cmd.ctypes.data, self.log[first_row].ctypes.data, LOG_WIDTH,
                                         self._last_good, self._done.ctypes.data, self._warnings)
        failed: dict[int, PlantDiverged] = {}
        if short:
            for b in np.flatnonzero(self._active & (self._done < n_steps)):
                raw = self._warnings.raw[b * self._warn_size:(b + 1) * self._warn_size]
                said = raw.split(b"\0", 1)[0].decode(errors="replace").strip()
                try:
                    self.plants[b]._diverged(said)
                except PlantDiverged as e:
                    failed[int(b)] = e
        return failed

    def rows_done(self, b: int) -> int:
        """Good steps of vehicle ``b`` in the last :meth:`advance`."""
        return int(self._done[b])
