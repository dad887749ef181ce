"""The linear depth-plane plant (eq. 4) with the same stepping interface as the MuJoCo plant.

Exact zero-order-hold discretisation at the physics timestep; the same fin actuator as RemusPlant.
Depth z is relative to the run's datum; u = U is constant and x advances at U.
"""

from __future__ import annotations

import math

import numpy as np

from .actuator import FinActuator, FinConfig
from .linear import LinearModel, zoh
from .plant import PlantDiverged, VehicleState


class LinearPlant:
    """x_dot = A x + B delta_s + E [Z_d, M_d] for x = [w, q, z, theta]."""

    def __init__(self, model: LinearModel, *, timestep_s: float = 0.01, fin: FinConfig | None = None):
        if not (timestep_s > 0 and math.isfinite(timestep_s)):
            raise ValueError(f"timestep_s must be positive, got {timestep_s!r}")
        self.model = model
        self.coefficients = model.coefficients
        self._dt = timestep_s
        e = model.E if model.E is not None else np.zeros((4, 2))
        self._phi, gam = zoh(model.A, np.hstack((model.B, e)), timestep_s)
        self._gam_fin, self._gam_d = gam[:, 0], gam[:, 1:]
        self.fin = FinActuator(fin if fin is not None else FinConfig(limit_rad=model.fin_limit_rad))
        self.disturbance_body = np.zeros(6)  # [X Y Z K M N]: only Z and M act on the depth plane
        self.reset()

    @property
    def timestep_s(self) -> float:
        return self._dt

    @property
    def t(self) -> float:
        return self._t

    def reset(self, *, u_mps=None, w_mps=0.0, q_rad_s=0.0, x_m=0.0, depth_m=0.0, theta_rad=0.0,
              fin_rad=0.0, phi_rad=0.0) -> VehicleState:
        self._t, self._xpos = 0.0, x_m
        self.x = np.array([w_mps, q_rad_s, depth_m, theta_rad], dtype=float)
        self.fin.reset(fin_rad)
        return self.state()

    def step(self, fin_cmd_rad: float, n_steps: int = 1) -> VehicleState:
        for _ in range(n_steps):
            before = self.x.copy()
            fin = self.fin.update(fin_cmd_rad, self._dt)
            self.x = self._phi @ self.x + self._gam_fin * fin + self._gam_d @ self.disturbance_body[[2, 4]]
            self._t += self._dt
            self._xpos += self.model.U * self._dt
            if not np.isfinite(self.x).all():
                raise PlantDiverged(f"non-finite state at t = {self._t:.3f} s; last finite state "
                                    f"[w q z theta] = {before}")
        return self.state()

    def state(self) -> VehicleState:
        w, q, z, th = self.x
        return VehicleState(self._t, self._xpos, 0.0, float(z), 0.0, float(th), 0.0, self.model.U, 0.0,
                            float(w), 0.0, float(q), 0.0, self.fin.command_rad, self.fin.angle_rad)

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
