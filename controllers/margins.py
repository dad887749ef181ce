"""Stability margins of a controller's loop with its gains frozen, on the design model.

The loop is broken at the stern-plane command: the controller, frozen as u = K_x x + k_i xi with
xi_dot = z - u_m (its integral of depth error, if it has one), drives the design model through the
first-order fin lag 1 / (tau s + 1). L(s) = -[K_x k_i] (sI - A_aug)^-1 B_aug (lag included in
A_aug) is the loop gain in the negative-feedback sense. Continuous time: the 50 Hz sample and hold
adds about T/2 = 0.01 s of delay, which the delay margin does not count.

Margins (what python-control's stability_margins reports, and the test compares with it):
gain margin, the factor 1 / |L| at the phase crossover (-180 deg) nearest to instability, i.e. the
one closest to 1 (below 1 for this open-loop unstable plant: the gain may only fall that far;
inf without a crossover); at the gain crossovers (|L| = 1): the phase margin (deg), the smallest
phase change of either sign that puts L on -1 (the loop's gains at a box corner can leave a
crossover whose nearest way to -1 is a phase lead), and the delay margin (s), the smallest delay
that does (a delay only lags: (angle L + 180 deg) mod 360 deg over the crossover frequency).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

OMEGA = np.logspace(-3, 3, 600)  # rad/s


@dataclass(frozen=True)
class Margins:
    gain: float           # factor (> 1 is stable); inf without a phase crossover
    phase_deg: float      # inf without a gain crossover
    delay_s: float        # phase margin / crossover frequency
    crossover_rad_s: float


NO_MARGINS = Margins(math.nan, math.nan, math.nan, math.nan)


def loop(a: np.ndarray, b: np.ndarray, k_x: np.ndarray, k_int: float = 0.0, tau_s: float = 0.1):
    """(A_aug, B_aug, C_aug) of L(s) over [x, (xi), (fin)] for the frozen controller above."""
    n = a.shape[0]
    integral = k_int != 0.0
    m = n + int(integral) + int(tau_s > 0)
    aa, bb, cc = np.zeros((m, m)), np.zeros(m), np.zeros(m)
    aa[:n, :n] = a
    if integral:
        aa[n, 2] = 1.0  # xi_dot = z (the command is an input, not part of the loop)
    k = np.concatenate((k_x, [k_int] if integral else []))
    if tau_s > 0:
        f = m - 1
        aa[:n, f] = b
        aa[f, f] = -1.0 / tau_s
        bb[f] = 1.0 / tau_s
    else:
        bb[:n] = b
    cc[:len(k)] = -k
    return aa, bb, cc


def frozen_loop(a: np.ndarray, b: np.ndarray, k: np.ndarray, tau_s: float = 0.1) -> np.ndarray:
    """The closed loop's matrix over [x, fin] for u = k x through the fin lag: :func:`loop` closed."""
    a, b, k = np.asarray(a, float), np.ravel(b).astype(float), np.asarray(k, float)
    if tau_s <= 0:
        return a + np.outer(b, k)
    aa, _, _ = loop(a, b, k, 0.0, tau_s)
    aa[-1, :len(k)] = k / tau_s
    return aa


def frequency_response(aa, bb, cc, omega=OMEGA) -> np.ndarray:
    """L(j omega) = cc (j omega I - aa)^-1 bb (one batched solve; the integrators make aa defective,
    so no eigen-decomposition)."""
    m = aa.shape[0]
    sys = 1j * omega[:, None, None] * np.eye(m)[None] - aa[None]
    return np.linalg.solve(sys, np.broadcast_to(bb.astype(complex), (len(omega), m))[..., None])[..., 0] @ cc


def crossings(w: np.ndarray, response) -> tuple[list[float], list[tuple[float, float, float]]]:
    """Where the loop gain L = ``response(omega)`` (arrays of omega) crosses -180 deg and |L| = 1,
    bracketed on the grid ``w`` and located by bisection on L itself: (the gain factor 1 / |L| at
    each phase crossover, [(phase margin (deg), delay margin (s), omega (rad/s)) at each gain
    crossover]). Shared by the frozen-gain margins here and the sampled loop's
    (controllers/sampled_loop.py)."""
    resp = response(w)
    mag, ph = np.abs(resp), np.unwrap(np.angle(resp))

    def at(omega: float) -> complex:
        return complex(response(np.array([omega]))[0])

    def bisect(i: int, value) -> float:
        """The omega in [w[i], w[i+1]] where value(omega) changes sign (value(w[i]) < 0 side kept)."""
        lo, hi = math.log(w[i]), math.log(w[i + 1])
        v_lo = value(w[i])
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if (value(math.exp(mid)) < 0) == (v_lo < 0):
                lo = mid
            else:
                hi = mid
        return math.exp(0.5 * (lo + hi))

    gains = []
    turns = np.floor((ph + math.pi) / (2 * math.pi))  # the unwrapped phase passes -180 deg + k 360 deg
    for i in np.flatnonzero(np.diff(turns) != 0):
        level = max(turns[i], turns[i + 1]) * 2 * math.pi - math.pi
        ref = resp[i]
        wi = bisect(i, lambda om, i=i, ref=ref, level=level: ph[i] + np.angle(at(om) / ref) - level)
        gains.append(1.0 / abs(at(wi)))
    crossovers = []
    with np.errstate(divide="ignore"):
        lm = np.log(mag)
    for i in np.flatnonzero(np.diff(np.sign(lm)) != 0):
        wi = bisect(i, lambda om: math.log(abs(at(om))))
        lag = (np.angle(at(wi)) + math.pi) % (2 * math.pi)  # rad of pure lag that reaches -1
        crossovers.append((math.degrees(lag if lag <= math.pi else lag - 2 * math.pi), lag / wi, wi))
    return gains, crossovers


def nearest_phase_margin(crossovers) -> tuple[float, float, float]:
    """(the phase margin of least size (deg), the smallest delay margin (s), the crossover of that
    phase margin (rad/s)) over the gain crossovers of :func:`crossings`; inf, inf, NaN without any."""
    pm, dm, wc = math.inf, math.inf, math.nan
    for p, d, wi in crossovers:
        if abs(p) < abs(pm):
            pm, wc = p, wi
        dm = min(dm, d)
    return pm, dm, wc


def margins(a, b, k_x, k_int: float = 0.0, tau_s: float = 0.1) -> Margins:
    """The margins of the frozen loop (see the module docstring): crossovers bracketed on a 600-point
    logarithmic grid, then located by bisection on L itself."""
    aa, bb, cc = loop(np.asarray(a, float), np.ravel(b).astype(float), np.asarray(k_x, float), float(k_int), tau_s)
    gains, crossovers = crossings(OMEGA, lambda omega: frequency_response(aa, bb, cc, omega))
    gm = min(gains, key=lambda g: abs(math.log(g)), default=math.inf)
    pm, dm, wc = nearest_phase_margin(crossovers)
    return Margins(gm, pm, dm, wc)
