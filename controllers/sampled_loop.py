"""Margins of the real sampled loop: every controller state included, linearised about a point.

One control period T is the map F(p, c, r) -> (p+, c+): the controller (its full state c, as
``state_vector()``, adaptive gains, bias, hedge, reference model, network weights, integrators,
prefilter) reads the plant state x at the sample and commands u, held over the period; the design
model steps through the fin's transport delay (whole physics steps, a shift register), its
first-order lag and the exact zero-order hold of each physics step dt, as LinearPlant steps it.
p = [x (4), fin angle (rad), delayed commands, oldest first]. The plant part is linear (exact
matrices); the controller's law, the only nonlinear part, is differentiated by central differences.

The loop is broken at the fin command: the plant receives v instead of u, so
    A_ol = [[P, 0], [dc+/dx S, dc+/dc]],  B_ol = [Q; 0],  C_ol = [du/dx S, du/dc],
u = C_ol s (u reads the sample: no direct term), and L(z) = -C_ol (zI - A_ol)^-1 B_ol is the loop
gain in the negative-feedback sense; the closed loop's Jacobian is A_ol + B_ol C_ol.

Margins of L on the unit circle, z = e^{j omega T}, 0 < omega <= pi / T (the sample-and-hold is in
L): gain margins both sides (the factors on L, i.e. on the plant's fin effectiveness, nearest 1
above and below where the loop goes unstable: 1 / |L| at the phase crossovers), phase margin (deg,
the smallest of either sign at the gain crossovers), delay margin (s, the smallest (angle L + 180
deg) mod 360 deg over the crossover frequency: a continuous delay tau multiplies L by
e^{-j omega tau}, exact for whole periods, and within (omega_c T)^2 for the rest), and the spectral
radius of the closed loop's Jacobian. Eigenvalues within NEUTRAL_TOL of exactly 1 are left out of
that radius and counted as neutral: they are families of equilibria (a state nothing drives, such
as an unused bias, or the network weights orthogonal to their regressor), not instability.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from auv_sim.vehicle.linear import zoh

from .margins import crossings, nearest_phase_margin

NEUTRAL_TOL = 1e-7        # |lambda - 1| below this: a neutral mode (central differences err ~1e-10)
REL_STEP = 1e-6           # central-difference step, times max(1, |s_i|) (see :func:`law_jacobian`)
OMEGA_LO = 1e-3           # rad/s: the low end of the frequency grid
GRID = 800


@dataclass(frozen=True)
class LoopMargins:
    """Margins of the real loop at one point (see the module docstring); inf where L has no such
    crossover. Where the point's loop is unstable (spectral radius >= 1) there is no margin: gain
    margins 1, phase and delay margins 0."""

    gain_upper: float         # factor > 1: the fin effectiveness may grow that far
    gain_lower: float         # factor < 1 (0 where no lower bound): it may fall that far
    phase_deg: float
    delay_s: float
    crossover_rad_s: float
    spectral_radius: float    # of the closed loop's Jacobian, neutral modes left out
    neutral_modes: int

    @property
    def gain(self) -> float:
        """The gain margin nearest 1 (either side), as controllers/margins.py reports one."""
        lo = self.gain_lower if self.gain_lower > 0 else math.inf
        up = self.gain_upper
        return up if abs(math.log(up)) <= abs(math.log(lo)) else lo


NO_LOOP_MARGINS = LoopMargins(math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, 0)


@dataclass(frozen=True)
class PlantPeriod:
    """The design model over one control period: p+ = P p + Q u (fin not saturated)."""

    P: np.ndarray
    Q: np.ndarray
    delay_steps: int
    substeps: int

    @property
    def size(self) -> int:
        return self.P.shape[0]


def plant_period(model, period_s: float, dt_s: float = 0.01, tau_s: float = 0.1, delay_steps: int = 0) -> PlantPeriod:
    """P, Q of LinearPlant's physics steps over one control period: per step the delay line shifts,
    the fin moves (target - fin) (1 - e^{-dt/tau}) towards the command it delivers, and
    x+ = Phi x + Gamma fin+ (FinActuator.update, LinearPlant.advance)."""
    n_sub = round(period_s / dt_s)
    if n_sub < 1 or abs(n_sub * dt_s - period_s) > 1e-9:
        raise ValueError(f"the control period {period_s:g} s is not a whole number of physics steps of {dt_s:g} s")
    phi, gam = zoh(model.A, model.B, dt_s)
    a = 1.0 - math.exp(-dt_s / tau_s) if tau_s > 0 else 1.0
    d = int(delay_steps)
    m = 5 + d
    s_mat, s_in = np.zeros((m, m)), np.zeros(m)
    fin_row = np.zeros(m)   # fin+ = (1 - a) fin + a (delivered command)
    fin_row[4] = 1.0 - a
    if d:
        fin_row[5] += a
        s_mat[5:m - 1, 6:m] = np.eye(d - 1)
        s_in[m - 1] = 1.0
        fin_in = 0.0
    else:
        fin_in = a
    s_mat[4] = fin_row
    s_in[4] = fin_in
    s_mat[:4, :4] = phi
    s_mat[:4] += np.outer(gam[:, 0], fin_row)
    s_in[:4] = gam[:, 0] * fin_in
    p_mat, q_vec = np.eye(m), np.zeros(m)
    for _ in range(n_sub):
        p_mat, q_vec = s_mat @ p_mat, s_mat @ q_vec + s_in
    return PlantPeriod(p_mat, q_vec, d, n_sub)


def clone(ctrl):
    """A copy of a controller that steps independently (its design model shared, not copied)."""
    return copy.deepcopy(ctrl, {id(ctrl.model): ctrl.model})


def _law(ctrl, x: np.ndarray, c: np.ndarray, r: float) -> tuple[float, np.ndarray]:
    ctrl.load_state_vector(c)
    u = ctrl.control(0.0, x, r)
    return u, ctrl.state_vector()


def law_jacobian(ctrl, x: np.ndarray, c: np.ndarray, r: float):
    """(du/dx (4), du/dc, dc+/dx, dc+/dc) of one control step at (x, c, r), by central differences
    with step REL_STEP max(1, |s_i|): the laws are at most bilinear in the states apart from tanh,
    the normaliser and the projection's norm, so the truncation error (h^2 |F'''| / 6, about 1e-13)
    is far below the rounding error (eps |F| / h, about 1e-10). A kink (a clip, a conditional
    integration) within h of the point would break this; at holds none is there. ``ctrl`` is left
    in the state c it was given."""
    s0 = np.concatenate((x, c))
    n, nx = len(s0), len(x)
    du, dc = np.zeros(n), np.zeros((len(c), n))
    for i in range(n):
        h = REL_STEP * max(1.0, abs(s0[i]))
        out = []
        for sign in (1.0, -1.0):
            s = s0.copy()
            s[i] += sign * h
            out.append(_law(ctrl, s[:nx], s[nx:], r))
        du[i] = (out[0][0] - out[1][0]) / (2 * h)
        dc[:, i] = (out[0][1] - out[1][1]) / (2 * h)
    ctrl.load_state_vector(c)
    return du[:nx], du[nx:], dc[:, :nx], dc[:, nx:]


def open_loop(ctrl, plant: PlantPeriod, p: np.ndarray, c: np.ndarray, r: float):
    """(A_ol, B_ol, C_ol) of the loop broken at the fin command, linearised at plant state p,
    controller state c and command r (module docstring)."""
    ux, uc, cx, cc = law_jacobian(ctrl, p[:4], c, r)
    m, k = plant.size, len(c)
    a = np.zeros((m + k, m + k))
    a[:m, :m] = plant.P
    a[m:, :4] = cx
    a[m:, m:] = cc
    b = np.zeros(m + k)
    b[:m] = plant.Q
    cvec = np.zeros(m + k)
    cvec[:4], cvec[m:] = ux, uc
    return a, b, cvec


def frequency_response(a, b, c, period_s: float, omega: np.ndarray) -> np.ndarray:
    """L(e^{j omega T}) = -c (zI - a)^-1 b, one batched solve."""
    m = a.shape[0]
    z = np.exp(1j * omega * period_s)
    sys = z[:, None, None] * np.eye(m)[None] - a[None]
    x = np.linalg.solve(sys, np.broadcast_to(b.astype(complex), (len(omega), m))[..., None])[..., 0]
    return -(x @ c)


def _response_function(a, b, c, period_s: float):
    """omega -> L(e^{j omega T}) for arrays of omega: through the eigen-decomposition of a (residues
    (c V)_i (V^-1 b)_i over the poles, O(n) a frequency) where V is well conditioned, else by
    :func:`frequency_response` (a delay line makes a defective)."""
    lam, vec = np.linalg.eig(a)
    if np.linalg.cond(vec) < 1e8:
        res = (c @ vec) * np.linalg.solve(vec, b.astype(complex))
        return lambda omega: -(res[None, :] / (np.exp(1j * np.asarray(omega) * period_s)[:, None] - lam[None, :])).sum(axis=1)
    return lambda omega: frequency_response(a, b, c, period_s, np.asarray(omega))


def spectrum(a_cl: np.ndarray) -> tuple[float, int]:
    """(spectral radius without the neutral modes, number of neutral modes)."""
    ev = np.linalg.eigvals(a_cl)
    neutral = np.abs(ev - 1.0) < NEUTRAL_TOL
    rest = np.abs(ev[~neutral])
    return (float(rest.max()) if rest.size else 0.0), int(neutral.sum())


def margins(a, b, c, period_s: float, grid: int = GRID) -> LoopMargins:
    """The margins of L(z) (module docstring): crossovers bracketed on a logarithmic grid of
    ``grid`` frequencies up to pi / T, then located by bisection on L itself."""
    a, b, c = (np.asarray(v, dtype=float) for v in (a, b, c))
    rho, neutral = spectrum(a + np.outer(b, c))
    nyq = math.pi / period_s
    w = np.append(np.logspace(math.log10(OMEGA_LO), math.log10(nyq), grid)[:-1], nyq)
    response = _response_function(a, b, c, period_s)
    gains, crossovers = crossings(w, response)
    end = response(w[-1:])[0]  # L is real at pi / T: a crossing there if it is negative
    if end.real < 0 and abs(end.imag) <= 1e-9 * abs(end):
        gains.append(1.0 / abs(end))
    gains = np.array(gains)
    up = float(gains[gains > 1].min()) if (gains > 1).any() else math.inf
    lo = float(gains[gains < 1].max()) if (gains < 1).any() else 0.0
    pm, dm, wc = nearest_phase_margin(crossovers)
    if rho >= 1.0:  # an unstable point has no margin at all; its spectral radius says how unstable
        return LoopMargins(1.0, 1.0, 0.0, 0.0, math.nan, rho, neutral)
    return LoopMargins(up, lo, pm, dm, wc, rho, neutral)


def margins_at(ctrl, plant: PlantPeriod, p, c, r: float, grid: int = GRID) -> LoopMargins:
    """The real loop's margins linearised at (p, c, r); ``ctrl`` is left in state c."""
    a, b, cvec = open_loop(ctrl, plant, np.asarray(p, float), np.asarray(c, float), float(r))
    return margins(a, b, cvec, ctrl.period_s, grid)


def step(ctrl, plant: PlantPeriod, p: np.ndarray, c: np.ndarray, r: float):
    """F: one control period from (p, c) under command r (the fin unsaturated)."""
    u, c_next = _law(ctrl, p[:4], c, r)
    return plant.P @ p + plant.Q * u, c_next, u


@dataclass(frozen=True)
class HoldPoint:
    """A fixed point of F at a held command: plant state p, controller state c, command r (m), fin
    command u (rad), and the residual |F(s) - s| the Newton polish left."""

    p: np.ndarray
    c: np.ndarray
    r: float
    u: float
    residual: float


def hold_point(ctrl, model, depth_m: float, *, fin=None, dt_s: float = 0.01, max_settle_s: float = 600.0,
               delay_steps: int = 0) -> HoldPoint:
    """The loop at rest holding ``depth_m`` (relative to the start, the controller's datum). The
    design model rests at x* = [0, 0, depth_m, 0] with the fin at 0 (A x* = 0: z is a pure
    integrator). The controller, reset, is fed x* and the command until its state moves less than
    1e-9 in a second (or ``max_settle_s``): its reference model, prefilter and adaptation come to
    rest there (the linear design plant itself is open-loop unstable and a large step saturates
    the fin and departs, so the hold is not reached through a step). Newton's method (least
    squares: neutral modes make F - I singular) then polishes (x*, fin, c) to a fixed point of the
    whole loop, the delay line full of the held command. ``residual`` says how well (above about
    1e-9 there is no rest near: treat its margins as meaningless). ``ctrl`` is copied, not changed."""
    ctrl = clone(ctrl)
    fin_tau = 0.1 if fin is None else fin.time_constant_s
    plant = plant_period(model, ctrl.period_s, dt_s, fin_tau, delay_steps)
    ctrl.reset()
    x_star = np.array([0.0, 0.0, float(depth_m), 0.0])
    per_s = round(1.0 / ctrl.period_s)
    u, last = 0.0, None
    for _ in range(int(max_settle_s)):
        for _ in range(per_s):
            u = ctrl.control(0.0, x_star, depth_m)
        now = ctrl.state_vector()
        if last is not None and np.max(np.abs(now - last)) < 1e-9:
            break
        last = now
    p = np.concatenate((x_star, [0.0], np.zeros(delay_steps)))
    return _polish(ctrl, plant, p, ctrl.state_vector(), depth_m)


def _polish(ctrl, plant: PlantPeriod, p: np.ndarray, c: np.ndarray, depth_m: float) -> HoldPoint:
    """Newton's method (least squares: neutral modes make F - I singular) from (p, c) to a fixed
    point of the whole loop at the held command ``depth_m``."""
    m = plant.size
    for _ in range(30):
        p1, c1, u = step(ctrl, plant, p, c, depth_m)
        g = np.concatenate((p1 - p, c1 - c))
        if np.max(np.abs(g)) < 1e-14:
            break
        a, b, cvec = open_loop(ctrl, plant, p, c, depth_m)
        j = a + np.outer(b, cvec) - np.eye(len(g))
        ds = np.linalg.lstsq(j, -g, rcond=1e-12)[0]
        p, c = p + ds[:m], c + ds[m:]
    p1, c1, u = step(ctrl, plant, p, c, depth_m)
    res = float(np.max(np.abs(np.concatenate((p1 - p, c1 - c)))))
    return HoldPoint(p, c, float(depth_m), float(u), res)


def reached_margins(ctrl, model, x: np.ndarray, fin_rad: float, depth_m: float, *, fin=None,
                    dt_s: float = 0.01, delay_steps: int = 0, grid: int = GRID) -> tuple[LoopMargins, HoldPoint]:
    """The real loop's margins at the rest a run reached: the controller as it stands (its state
    after the run, adapted weights and all), the design model's state ``x`` = [w, q, z, theta]
    (z from the controller's datum) and fin angle (``delay_steps`` of fin-command delay, full of the
    held command after the polish), polished to the nearby fixed point at the held ``depth_m``.
    :func:`hold_margins` instead reaches its rest by feeding the reset controller the rest state
    while its reference model runs to the depth, a transient no run flies."""
    from auv_sim.vehicle.actuator import FinConfig

    fin = fin or FinConfig(limit_rad=model.fin_limit_rad)
    ctrl = clone(ctrl)
    plant = plant_period(model, ctrl.period_s, dt_s, fin.time_constant_s, delay_steps)
    p = np.concatenate((np.asarray(x, dtype=float), [float(fin_rad)], np.full(delay_steps, float(fin_rad))))
    hp = _polish(ctrl, plant, p, ctrl.state_vector(), depth_m)
    return margins_at(clone(ctrl), plant, hp.p, hp.c, hp.r, grid), hp


def hold_margins(ctrl, model, depth_m: float, *, fin=None, dt_s: float = 0.01, delay_steps: int = 0,
                 grid: int = GRID) -> tuple[LoopMargins, HoldPoint]:
    """The real loop's margins at rest holding ``depth_m`` on the design model (:func:`hold_point`)."""
    from auv_sim.vehicle.actuator import FinConfig

    fin = fin or FinConfig(limit_rad=model.fin_limit_rad)
    hp = hold_point(ctrl, model, depth_m, fin=fin, dt_s=dt_s, delay_steps=delay_steps)
    plant = plant_period(model, ctrl.period_s, dt_s, fin.time_constant_s, delay_steps)
    work = clone(ctrl)
    return margins_at(work, plant, hp.p, hp.c, hp.r, grid), hp
