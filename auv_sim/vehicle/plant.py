"""The nonlinear REMUS plant: MuJoCo free body + Prestero hydrodynamics through mjcb_passive.

MuJoCo supplies the rigid-body inertia, rigid-body Coriolis terms and the weight (gravity on m at
the CG). The passive callback supplies buoyancy at the CB, Prestero's hydrodynamic, fin and
propulsion terms, and the added-mass inertia, applied exactly at every RK4 stage: with
tau = tau_h + qfrc_applied - qfrc_bias it injects f = tau_h - M_A (M_RB + M_A)^-1 tau, so that
MuJoCo's acceleration solves (M_RB + M_A) qacc = tau (docs/physics.md). World NED, body FRD.
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from .. import models
from ..common.interrupts import deferred_signals
from . import passive
from .actuator import FinActuator, FinConfig
from .coefficients import CoefficientSet, resolve
from .hydrodynamics import Effects, Hydrodynamics, cross

MODEL_PATH = Path(models.__file__).with_name("remus100.xml")  # models/ installs as auv_sim.models
STERN_PLANES = ("stern_plane_starboard", "stern_plane_port")
RUDDERS = ("rudder_top", "rudder_bottom")


class PlantDiverged(RuntimeError):
    """The simulation produced a non-finite state, or MuJoCo reset the data because a position,
    velocity or acceleration went bad; the message gives the time and the last good state."""


class PlantMisuse(RuntimeError):
    """The plant was stepped from two threads at once, or someone replaced its passive callback."""


# MuJoCo's checks that reset the data (mj_checkPos, mj_checkVel, mj_checkAcc) and warn.
_RESET_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                   mujoco.mjtWarning.mjWARN_BADQACC)


def euler_to_quat(phi: float, theta: float, psi: float) -> np.ndarray:
    """Unit quaternion [w x y z] (body to world) of ZYX Euler angles (SNAME roll, pitch, yaw)."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def rotation_to_euler(rot: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles (phi, theta, psi) of a body-to-world rotation matrix."""
    theta = -math.asin(max(-1.0, min(1.0, rot[2, 0])))
    return math.atan2(rot[2, 1], rot[2, 2]), theta, math.atan2(rot[1, 0], rot[0, 0])


@dataclass(frozen=True)
class VehicleState:
    """Vehicle state in SNAME units: NED position (m), Euler angles (rad), body velocities (m/s, rad/s)
    relative to the ground, fin angles (rad)."""

    t: float
    x: float
    y: float
    z: float
    phi: float
    theta: float
    psi: float
    u: float
    v: float
    w: float
    p: float
    q: float
    r: float
    fin_cmd: float
    fin: float

    @property
    def depth_plane(self) -> np.ndarray:
        """The linear model's state [w (m/s), q (rad/s), z (m), theta (rad)]."""
        return np.array([self.w, self.q, self.z, self.theta])


class RemusPlant:
    """A REMUS in MuJoCo. Use as a context manager, or call :meth:`close`, to remove its callback."""

    def __init__(self, coefficients: "str | Path | CoefficientSet" = "prestero-appb", *,
                 timestep_s: float = 0.01, fin: FinConfig | None = None,
                 current_ned_mps: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 effects: Effects = Effects(), integrator: str = "RK4",
                 model_path: Path = MODEL_PATH):
        if not (timestep_s > 0 and math.isfinite(timestep_s)):
            raise ValueError(f"timestep_s must be positive, got {timestep_s!r}")
        self.coefficients = cs = resolve(coefficients)
        self.hydro = Hydrodynamics(cs, effects)
        self.effects = effects
        self.model = m = mujoco.MjModel.from_xml_path(str(model_path))
        m.opt.timestep = timestep_s
        m.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}")
        self._body = m.body("remus").id
        jnt = m.joint("root")
        self._qpos0, self._dof0 = int(jnt.qposadr[0]), int(jnt.dofadr[0])
        self._apply_inertial(cs, effects)
        self.data = mujoco.MjData(m)
        self.fin = FinActuator(fin if fin is not None else FinConfig(limit_rad=cs.fin_limit_rad))
        self.rudder_rad = 0.0
        self.current_ned_mps = np.asarray(current_ned_mps, dtype=float)
        self.disturbance_body = np.zeros(6)  # extra body-frame [X Y Z K M N], e.g. a pitch moment (N*m)
        self._r_cb = np.array([cs["x_b"], cs["y_b"], cs["z_b"]])
        self._buoyancy = cs["B"] if effects.restoring else 0.0
        self._fin_bodies = [m.body(n).id for n in STERN_PLANES]
        self._rudder_bodies = [m.body(n).id for n in RUDDERS]
        self._ma_full = np.zeros((m.nv, m.nv))
        self._mfull = np.zeros((m.nv, m.nv))
        self._bias = np.zeros(m.nv)
        # With only the free joint, M_gen = T^T M_b T for the constant body-frame matrix M_b (T =
        # diag(R^T, I) maps qvel to body velocity), so (M_RB + M_A)^-1 needs no solve per call:
        # M_A (M_RB + M_A)^-1 in generalised coordinates is T^T [M_A (M_b + M_A)^-1] T.
        self._free_only = m.nv == 6
        if self._free_only:
            mujoco.mj_forward(m, self.data)  # identity attitude: M_gen = M_b (no callback yet)
            mujoco.mj_fullM(m, self.data, self._mfull)
            self._ma_gain = self.hydro.M_A @ np.linalg.inv(self._mfull + self.hydro.M_A)
        self._callback_error: BaseException | None = None
        self._stepping = threading.Lock()
        passive.register(m, self._on_passive)
        self._finalizer = weakref.finalize(self, passive.unregister, m._address)
        self.reset()

    # -- set-up ---------------------------------------------------------------------------
    def _apply_inertial(self, cs: CoefficientSet, effects: Effects) -> None:
        """Mass, CG and CG inertia from the coefficient set (inertia given about the CB)."""
        m, b = self.model, self._body
        mass = cs["m"]
        rg = np.array([cs["x_g"], cs["y_g"], cs["z_g"]])
        i_cb = np.diag([cs["I_xx"], cs["I_yy"], cs["I_zz"]])
        i_cg = i_cb - mass * (rg @ rg * np.eye(3) - np.outer(rg, rg))
        if np.count_nonzero(i_cg - np.diag(np.diag(i_cg))):
            raise ValueError("CG offset off the body axes gives a non-diagonal inertia; not supported")
        m.body_mass[b] = mass
        m.body_ipos[b] = rg
        m.body_inertia[b] = np.diag(i_cg)
        m.opt.gravity[:] = (0.0, 0.0, cs["W"] / mass if effects.restoring else 0.0)

    def close(self) -> None:
        """Remove this plant's passive handler (idempotent)."""
        self._finalizer()

    def __enter__(self) -> "RemusPlant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def t(self) -> float:
        return float(self.data.time)

    def reset(self, *, u_mps: float | None = None, w_mps: float = 0.0, q_rad_s: float = 0.0,
              x_m: float = 0.0, depth_m: float = 0.0, theta_rad: float = 0.0,
              fin_rad: float = 0.0, phi_rad: float = 0.0) -> VehicleState:
        """Start heading north at the given state (u defaults to the set's nominal speed)."""
        u = self.coefficients["U"] if u_mps is None else u_mps
        mujoco.mj_resetData(self.model, self.data)
        self.set_state(np.array([x_m, 0.0, depth_m]), euler_to_quat(phi_rad, theta_rad, 0.0),
                       np.array([u, 0.0, w_mps]), np.array([0.0, q_rad_s, 0.0]))
        self.fin.reset(fin_rad)
        self._update_fin_visual()
        return self.state()

    def set_state(self, pos_ned: np.ndarray, quat: np.ndarray, v_body: np.ndarray,
                  omega_body: np.ndarray) -> None:
        """Set position, attitude and body-frame (ground) velocities, then run forward kinematics."""
        d, a, v = self.data, self._qpos0, self._dof0
        d.qpos[a:a + 3] = pos_ned
        d.qpos[a + 3:a + 7] = quat / np.linalg.norm(quat)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, d.qpos[a + 3:a + 7])
        d.qvel[v:v + 3] = rot.reshape(3, 3) @ v_body
        d.qvel[v + 3:v + 6] = omega_body
        self.forward()

    # -- physics --------------------------------------------------------------------------
    def _on_passive(self, data_address: int) -> None:
        """Entry from the C callback: never raise into MuJoCo; keep the first error for step()."""
        if self._callback_error is not None:
            return
        try:
            if data_address != self.data._address:
                raise RuntimeError("RemusPlant's model was stepped with an MjData that is not plant.data")
            self._passive(self.model, self.data)
        except BaseException as e:  # noqa: BLE001 - re-raised in _raise_callback_error
            self._callback_error = e

    def _raise_callback_error(self) -> None:
        err, self._callback_error = self._callback_error, None
        if err is not None:
            raise err

    def _passive(self, m: mujoco.MjModel, d: mujoco.MjData) -> None:
        v0 = self._dof0
        rot = d.xmat[self._body].reshape(3, 3)
        omega = d.qvel[v0 + 3:v0 + 6]
        v_rel = rot.T @ (d.qvel[v0:v0 + 3] - self.current_ned_mps)
        nu_r = np.concatenate((v_rel, omega))
        tau_b = self.hydro.force(nu_r, self.fin.angle_rad, self.rudder_rad) + self.disturbance_body
        ma = self.hydro.M_A
        if self.effects.added_mass:
            # d/dt of body-frame velocity = R^T a_world - omega x v: the second part is velocity-dependent
            tau_b -= ma[:, :3] @ (-cross(omega, v_rel))
        if self._buoyancy:
            f_b = rot.T @ np.array((0.0, 0.0, -self._buoyancy))
            tau_b[:3] += f_b
            tau_b[3:] += cross(self._r_cb, f_b)
        tau = np.empty(6)
        tau[:3] = rot @ tau_b[:3]
        tau[3:] = tau_b[3:]
        if self.effects.added_mass and self._free_only:
            mujoco.mj_rne(m, d, 0, self._bias)
            total = tau + d.qfrc_applied - self._bias
            body = np.concatenate((rot.T @ total[:3], total[3:]))
            corr = self._ma_gain @ body
            tau[:3] -= rot @ corr[:3]
            tau[3:] -= corr[3:]
            d.qfrc_passive[:] += tau
            return
        f = np.zeros(m.nv)
        f[v0:v0 + 6] = tau
        if self.effects.added_mass:
            t_mat = np.zeros((6, 6))  # generalised velocity -> body velocity
            t_mat[:3, :3] = rot.T
            t_mat[3:, 3:] = np.eye(3)
            self._ma_full[v0:v0 + 6, v0:v0 + 6] = t_mat.T @ ma @ t_mat
            mujoco.mj_fullM(m, d, self._mfull)
            mujoco.mj_rne(m, d, 0, self._bias)
            qacc = np.linalg.solve(self._mfull + self._ma_full, f + d.qfrc_applied - self._bias)
            f -= self._ma_full @ qacc
        d.qfrc_passive[:] += f

    def _update_fin_visual(self) -> None:
        s, r = self.fin.angle_rad, self.rudder_rad
        for b in self._fin_bodies:
            self.model.body_quat[b] = (math.cos(s / 2), 0.0, math.sin(s / 2), 0.0)
        for b in self._rudder_bodies:
            self.model.body_quat[b] = (math.cos(r / 2), 0.0, 0.0, math.sin(r / 2))

    def step(self, fin_cmd_rad: float, n_steps: int = 1) -> VehicleState:
        """Advance ``n_steps`` physics steps with the stern plane commanded to ``fin_cmd_rad``.

        Raises :class:`PlantDiverged` on a non-finite state or a MuJoCo reset, :class:`PlantMisuse`
        if another thread is stepping this plant or the passive callback was replaced, and
        :class:`~auv_sim.common.interrupts.Interrupted` after a complete step if SIGINT/SIGTERM came."""
        if not self._stepping.acquire(blocking=False):
            raise PlantMisuse("RemusPlant.step called from two threads at once; give each thread its own plant")
        try:
            with deferred_signals():
                self._step(fin_cmd_rad, n_steps)
        finally:
            self._stepping.release()
        return self.state()

    def _step(self, fin_cmd_rad: float, n_steps: int) -> None:
        m, d, dt = self.model, self.data, self.model.opt.timestep
        if not passive.installed():
            raise PlantMisuse("the mjcb_passive callback was replaced by someone else; the plant's "
                              "hydrodynamics would not run (mujoco.set_mjcb_passive elsewhere?)")
        warnings = [d.warning[w] for w in _RESET_WARNINGS]
        for _ in range(n_steps):
            t0, qpos0, qvel0 = d.time, d.qpos.copy(), d.qvel.copy()
            before = [w.number for w in warnings]
            self.fin.update(fin_cmd_rad, dt)
            mujoco.mj_step(m, d)
            self._raise_callback_error()
            after = [w.number for w in warnings]
            if after != before or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
                what = [w.name[10:].lower() for w, a, b in zip(_RESET_WARNINGS, after, before) if a != b]
                reset = f" (MuJoCo reset the data: bad {', '.join(what)})" if what else ""
                raise PlantDiverged(f"non-finite state at t = {t0 + dt:.3f} s; last finite state at "
                                    f"t = {t0:.3f} s: qpos = {qpos0.round(4)}, qvel = {qvel0.round(4)}{reset}")
        self._update_fin_visual()

    def state(self) -> VehicleState:
        d, a, v = self.data, self._qpos0, self._dof0
        rot = d.xmat[self._body].reshape(3, 3)
        phi, theta, psi = rotation_to_euler(rot)
        vb = rot.T @ d.qvel[v:v + 3]
        p, q, r = d.qvel[v + 3:v + 6]
        x, y, z = d.qpos[a:a + 3]
        return VehicleState(float(d.time), float(x), float(y), float(z), phi, theta, psi,
                            float(vb[0]), float(vb[1]), float(vb[2]), float(p), float(q), float(r),
                            self.fin.command_rad, self.fin.angle_rad)

    def forward(self) -> None:
        """mj_forward with this plant's hydrodynamics; re-raises an error from the callback."""
        mujoco.mj_forward(self.model, self.data)
        self._raise_callback_error()

    def body_acceleration(self) -> np.ndarray:
        """Body-frame time derivative of [u v w p q r] at the current state (runs mj_forward)."""
        self.forward()
        d, v = self.data, self._dof0
        rot = d.xmat[self._body].reshape(3, 3)
        omega = d.qvel[v + 3:v + 6]
        v_b = rot.T @ d.qvel[v:v + 3]
        lin = rot.T @ d.qacc[v:v + 3] - cross(omega, v_b)
        return np.concatenate((lin, d.qacc[v + 3:v + 6]))
