"""The closed loop: a controller at its own fixed rate, zero-order hold, on either plant.

Pure computation: returns a :class:`RunResult`; on divergence, on leaving the envelope or on an
interrupt (SIGINT/SIGTERM, taken between two physics steps) it raises with the partial result of
every fully logged step attached (``err.partial``), so callers can still record what happened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..common.interrupts import deferred_signals, raise_if_interrupted
from ..vehicle.linear import zoh
from ..vehicle.plant import PlantDiverged
from .signals import DepthCommand, Disturbances

SIGNALS = ("t", "x", "y", "z", "phi", "theta", "psi", "u", "w", "q", "fin_cmd", "fin", "controller_cmd",
           "depth_cmd", "depth_ref", "ctrl_ref")


class ClosedLoopDiverged(RuntimeError):
    """The closed loop diverged (a non-finite state, a MuJoCo reset); ``partial`` holds the run."""

    status = "diverged"

    def __init__(self, message: str, partial: "RunResult | None" = None):
        super().__init__(message)
        self.partial = partial


class LeftEnvelope(ClosedLoopDiverged):
    """The vehicle left the run's envelope (too far from the commanded depths, or pitched too far)."""

    status = "left-envelope"


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped the run between two steps; ``partial`` holds every logged step."""

    def __init__(self, partial: "RunResult", exit_status: int = 130, message: str = "interrupted"):
        super().__init__(message)
        self.partial = partial
        self.exit_status = exit_status


@dataclass(frozen=True)
class Envelope:
    """Where a run must stay: within ``max_depth_error_m`` beyond the range of depths commanded so far
    (the start included), and within +-``max_pitch_rad``. Defaults: 10 m and 60 deg."""

    max_depth_error_m: float = 10.0
    max_pitch_rad: float = math.radians(60.0)


@dataclass
class RunResult:
    """Time histories at the physics rate. Depth values are relative to the starting depth (m);
    angles in rad. ``telemetry`` holds the controller's internal signals at the physics rate (held)."""

    signals: dict[str, np.ndarray]
    telemetry: dict[str, np.ndarray]
    quat: np.ndarray  # (n, 4) attitude quaternion [w x y z], body to NED
    fin_limit_rad: float
    start_depth_m: float
    complete: bool = True
    note: str = ""
    meta: dict = field(default_factory=dict)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.signals[key]


def _quat(s) -> tuple[float, float, float, float]:
    from ..vehicle.plant import euler_to_quat

    return tuple(euler_to_quat(s.phi, s.theta, s.psi))


def run_closed_loop(plant, controller, command: DepthCommand, duration_s: float, *,
                    disturbances: Disturbances = Disturbances(), reference=None,
                    start_depth_m: float = 0.0, initial: dict | None = None,
                    envelope: Envelope = Envelope(), progress=None) -> RunResult:
    """Run ``controller`` on ``plant`` for ``duration_s`` (s) from ``plant.reset(depth_m=start_depth_m,
    **initial)``. ``reference`` (a ReferenceModel) gives the depth_ref signal used by the metrics."""
    dt = plant.timestep_s
    ratio = controller.period_s / dt
    n_sub = int(round(ratio))
    if n_sub < 1 or abs(ratio - n_sub) > 1e-6:
        raise ValueError(f"control period {controller.period_s} s is not a whole number of physics steps "
                         f"of {dt} s")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(f"duration_s must be positive, got {duration_s!r}")
    n = int(round(duration_s / dt))
    rows = {k: np.full(n + 1, np.nan) for k in SIGNALS}
    quat = np.full((n + 1, 4), np.nan)
    tele: dict[str, np.ndarray] = {}
    if reference is not None:
        phi_r, gam_r = zoh(reference.Am, reference.Bm, dt)
    x_ref = np.zeros(4)
    fin_m = _fin_moment(plant) if disturbances.sine_where == "pitch-moment" else 0.0  # N*m per rad
    u_ctrl = 0.0
    logged = 0  # rows fully written
    cmd_range = [0.0, 0.0]  # lowest and highest depth commanded so far (relative to the start)

    def partial(note: str) -> RunResult:
        return RunResult({key: v[:logged] for key, v in rows.items()},
                         {key: v[:logged] for key, v in tele.items()}, quat[:logged],
                         controller.fin_limit_rad, start_depth_m, False, note)

    def log(i: int, s, cmd: float) -> None:
        r = rows
        r["t"][i], r["x"][i], r["y"][i], r["z"][i] = s.t, s.x, s.y, s.z - start_depth_m
        r["phi"][i], r["theta"][i], r["psi"][i] = s.phi, s.theta, s.psi
        r["u"][i], r["w"][i], r["q"][i] = s.u, s.w, s.q
        r["fin_cmd"][i], r["fin"][i], r["controller_cmd"][i] = s.fin_cmd, s.fin, u_ctrl
        r["depth_cmd"][i], r["depth_ref"][i] = cmd, x_ref[2]
        ref = controller.reference_depth()
        r["ctrl_ref"][i] = np.nan if ref is None else ref
        quat[i] = _quat(s)
        for key, v in controller.telemetry().items():
            tele.setdefault(key, np.full(n + 1, np.nan))[i] = v

    try:
        with deferred_signals():
            s = plant.reset(depth_m=start_depth_m, **(initial or {}))
            controller.reset()
            disturbances.reset()
            for k in range(n + 1):
                t = s.t
                cmd = command(t)
                if k % n_sub == 0:
                    x_true = np.array([s.w, s.q, s.z - start_depth_m, s.theta])
                    u_ctrl = controller.step(t, disturbances.measure(x_true, t), cmd)
                log(k, s, cmd)
                logged = k + 1
                cmd_range[0], cmd_range[1] = min(cmd_range[0], cmd), max(cmd_range[1], cmd)
                _check_envelope(s, start_depth_m, cmd_range, envelope)
                if k == n:
                    break
                raise_if_interrupted()
                d = disturbances.sine_rad(t)
                fin_cmd = u_ctrl + (d if disturbances.sine_where == "fin" else 0.0)
                if disturbances.sine_where == "pitch-moment":
                    plant.disturbance_body[4] = fin_m * d
                if reference is not None:
                    x_ref = phi_r @ x_ref + gam_r[:, 0] * cmd
                s = plant.step(fin_cmd)
                if progress is not None:
                    progress(1)
    except LeftEnvelope as e:
        raise LeftEnvelope(str(e), partial(str(e))) from None
    except (PlantDiverged, ClosedLoopDiverged, FloatingPointError) as e:
        raise ClosedLoopDiverged(str(e), partial(str(e))) from e
    except KeyboardInterrupt as e:
        status = getattr(e, "exit_status", 130)
        raise RunInterrupted(partial(str(e) or "interrupted"), status, str(e) or "interrupted") from None
    return RunResult(rows, tele, quat, controller.fin_limit_rad, start_depth_m)


def _fin_moment(plant) -> float:
    from ..vehicle.linear import depth_plane_derivatives

    return depth_plane_derivatives(plant.coefficients)["M_ds"]


def _check_envelope(s, start_depth_m: float, cmd_range, env: Envelope) -> None:
    vals = (s.z, s.theta, s.w, s.q, s.u)
    where = (f"t = {s.t:.2f} s: depth {s.z:.2f} m, pitch {math.degrees(s.theta):.1f} deg, "
             f"u {s.u:.2f} m/s, fin {math.degrees(s.fin):.1f} deg")
    if not all(math.isfinite(v) for v in vals):
        raise ClosedLoopDiverged(f"non-finite state at {where}")
    if abs(s.theta) > env.max_pitch_rad:
        raise LeftEnvelope(f"pitch beyond +-{math.degrees(env.max_pitch_rad):g} deg at {where}")
    dz = s.z - start_depth_m
    beyond = max(cmd_range[0] - dz, dz - cmd_range[1])
    if beyond > env.max_depth_error_m:
        raise LeftEnvelope(f"{beyond:.1f} m beyond the commanded depths "
                           f"({cmd_range[0]:g} to {cmd_range[1]:g} m from the start; limit "
                           f"{env.max_depth_error_m:g} m) at {where}")
