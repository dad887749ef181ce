"""Reference-model design: A_m = A - B K, B_m = B K_z, from step specifications and limits.

A reference model that the MRAC can follow must satisfy Erzberger's conditions (paper eqs. 9-10),
(I - B B°)(A_m - A) = 0 and (I - B B°) B_m = 0; A_m = A - B K, B_m = B K_z does so by
construction, and K_z (the depth entry of K) gives unit DC gain from the command u_m (m) to depth.
K places a complex pair (zeta, omega) and two real poles at -rho1 omega and -rho2 omega, the shape
(rho1, rho2) taken from POLE_SHAPES as the one that settles fastest within the limits. Zeta is set
for the overshoot target, omega for the rise or settling target; if that needs more fin or pitch
than the limits allow, the fastest omega within the limits is returned and the result says so.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from auv_sim.common.step_response import StepMetrics, step_metrics
from auv_sim.vehicle.linear import LinearModel, zoh

from .base import SettingsError, check_choice, parse_settings

# Candidate (rho1, rho2): real poles at -rho omega. Slow real poles keep the initial fin jump K_z u_m
# small, which is what binds at realistic fin limits (docs/controllers.md shows the trade).
POLE_SHAPES = ((0.8, 1.2), (1.0, 1.5), (1.5, 2.0), (2.0, 3.0))
DEFAULT_SHAPE = POLE_SHAPES[0]


# The step response every design is measured on lasts this long (s): rise and settling targets
# must fit in it, or they could not be measured.
STEP_WINDOW_S = 40.0
# Overshoot targets accepted (%): a depth overshoot of the whole step or more is not a specification.
MAX_OVERSHOOT_PCT = 100.0


class InfeasibleSpecification(SettingsError):
    """The step targets cannot be met within the fin and pitch limits (bad input: an InputError)."""


@dataclass(frozen=True)
class ReferenceModel:
    """A reference model with its design record."""

    Am: np.ndarray
    Bm: np.ndarray  # (4, 1)
    K: np.ndarray   # (1, 4): A_m = A - B K
    kz: float       # B_m = B kz
    name: str
    step_m: float
    metrics: StepMetrics
    peak_fin_rad: float
    peak_pitch_rad: float
    erzberger_residuals: tuple[float, float]
    meets_targets: bool = True
    message: str = ""
    poles: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def discretised(self, period_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold (Phi, Gamma) of the reference model at ``period_s``."""
        return zoh(self.Am, self.Bm, period_s)


def erzberger_residuals(model: LinearModel, am: np.ndarray, bm: np.ndarray) -> tuple[float, float]:
    """||(I - B B°)(A_m - A)|| and ||(I - B B°) B_m||, B° = (B^T B)^-1 B^T (both 0 if followable)."""
    b = model.B
    proj = np.eye(4) - b @ np.linalg.pinv(b)
    return float(np.linalg.norm(proj @ (am - model.A))), float(np.linalg.norm(proj @ bm))


def step_states(am: np.ndarray, bm: np.ndarray, step_m: float, t: np.ndarray) -> np.ndarray:
    """States of x_dot = am x + bm u_m for a step u_m = step_m from rest, at times t (rows).

    Uses the eigen-decomposition, x(t) = V diag((e^{lambda t} - 1) / lambda) V^-1 b u_m
    (lambda -> 0 gives t); falls back to step-wise ZOH for a defective (non-diagonalisable) am."""
    lam, vec = np.linalg.eig(am)
    if np.linalg.cond(vec) > 1e8:
        phi, gam = zoh(am, bm, t[1] - t[0])
        x = np.zeros((len(t), am.shape[0]))
        for i in range(1, len(t)):
            x[i] = phi @ x[i - 1] + gam[:, 0] * step_m
        return x
    c = np.linalg.solve(vec, bm[:, 0] * step_m)
    lt = np.outer(t, lam)
    small = np.abs(lam) < 1e-12
    safe = np.where(small, 1.0, lam)
    f = np.where(small[None, :], t[:, None], np.expm1(lt) / safe[None, :])
    return np.real((f * c[None, :]) @ vec.T)


def step_response(am: np.ndarray, bm: np.ndarray, k: np.ndarray, kz: float, step_m: float,
                  t_end_s: float = 40.0, n: int = 2001):
    """Time, state and the ideal fin command -K x_m + K_z u_m of the reference model's step."""
    t = np.linspace(0.0, t_end_s, n)
    x = step_states(am, bm, step_m, t)
    fin = -(x @ k.ravel()) + kz * step_m
    return t, x, fin


def _from_gain(model: LinearModel, k: np.ndarray, step_m: float, name: str) -> ReferenceModel:
    a, b = model.A, model.B
    kz = float(k[0, 2])
    am, bm = a - b @ k, b * kz
    t, x, fin = step_response(am, bm, k, kz, step_m)
    return ReferenceModel(am, bm, k, kz, name, step_m, step_metrics(t, x[:, 2], step_m),
                          float(np.abs(fin).max()), float(np.abs(x[:, 3]).max()),
                          erzberger_residuals(model, am, bm), poles=np.linalg.eigvals(am))


def ackermann(a: np.ndarray, b: np.ndarray, poles) -> np.ndarray:
    """State-feedback gain K (1 x n) placing eig(a - b K) at ``poles`` (Ackermann's formula)."""
    n = a.shape[0]
    ctrb = np.hstack([np.linalg.matrix_power(a, i) @ b for i in range(n)])
    if np.linalg.matrix_rank(ctrb) < n:
        raise ValueError("the linear model is not controllable from the stern plane")
    coeffs = np.real(np.poly(poles))
    phi = sum(c * np.linalg.matrix_power(a, n - i) for i, c in enumerate(coeffs))
    return np.linalg.solve(ctrb.T, np.eye(n)[:, -1]).reshape(1, n) @ phi


def placed(model: LinearModel, zeta: float, omega: float, step_m: float = 2.0,
           shape: tuple[float, float] = DEFAULT_SHAPE) -> ReferenceModel:
    """The reference model with poles omega(-zeta +- j sqrt(1 - zeta^2)), -rho1 omega, -rho2 omega."""
    if not (0 < zeta < 1 and omega > 0):
        raise ValueError(f"need 0 < zeta < 1 and omega > 0, got zeta={zeta}, omega={omega}")
    wd = omega * math.sqrt(1 - zeta**2)
    poles = [complex(-zeta * omega, wd), complex(-zeta * omega, -wd), -shape[0] * omega, -shape[1] * omega]
    k = ackermann(model.A, model.B, poles)
    return _from_gain(model, k, step_m,
                      f"placed(zeta={zeta:.4f}, omega={omega:.4f} rad/s, rho={shape[0]:g},{shape[1]:g})")


def _zeta_for_overshoot(model: LinearModel, omega: float, target_pct: float, step_m: float,
                        shape: tuple[float, float]) -> float:
    from scipy.optimize import brentq  # here, not at import: scipy.optimize costs 0.4 s to import

    lo, hi = 0.2, 0.999

    def excess(z: float) -> float:
        return placed(model, z, omega, step_m, shape).metrics.overshoot_pct - target_pct

    if excess(hi) > 0:
        return hi
    if excess(lo) < 0:
        return lo
    return brentq(excess, lo, hi, xtol=1e-5)


def design(model: LinearModel, *, step_m: float = 2.0, overshoot_pct: float = 2.46,
           rise_time_s: float | None = None, settling_time_s: float | None = None,
           fin_limit_rad: float | None = None, pitch_limit_rad: float = math.radians(30),
           strict: bool = False) -> ReferenceModel:
    """Design a followable reference model for a depth step of ``step_m`` (m).

    Targets: ``overshoot_pct`` and one of ``rise_time_s`` (10-90 %) or ``settling_time_s`` (2 %);
    with neither, the fastest model within the limits. Limits: the peak ideal fin command
    |-K x_m + K_z u_m| over the step (default: the model's fin limit) and the peak pitch. When the
    targets need more than the limits, ``strict`` raises :class:`InfeasibleSpecification`;
    otherwise the fastest design within the limits is returned with ``meets_targets=False`` and a
    message (and a warning).
    """
    if rise_time_s is not None and settling_time_s is not None:
        raise ValueError("give rise_time_s or settling_time_s, not both")
    for label, v in (("step_m", step_m), ("overshoot_pct", overshoot_pct), ("fin_limit_rad", fin_limit_rad),
                     ("pitch_limit_rad", pitch_limit_rad), ("rise_time_s", rise_time_s),
                     ("settling_time_s", settling_time_s)):
        if v is None and label in ("fin_limit_rad", "rise_time_s", "settling_time_s"):
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
            raise SettingsError(f"reference model: {label} must be a positive finite number, got {v!r}")
    if overshoot_pct >= MAX_OVERSHOOT_PCT:
        raise SettingsError(f"reference model: overshoot_pct must be below {MAX_OVERSHOOT_PCT:g} %, "
                            f"got {overshoot_pct:g}")
    for label, v in (("rise_time_s", rise_time_s), ("settling_time_s", settling_time_s)):
        if v is not None and v >= STEP_WINDOW_S:
            raise SettingsError(f"reference model: {label} must be below {STEP_WINDOW_S:g} s (the step response "
                                f"a design is measured on), got {v:g}")
    fin_lim = model.fin_limit_rad if fin_limit_rad is None else fin_limit_rad
    key = (model.A.tobytes(), model.B.tobytes(), step_m, overshoot_pct, rise_time_s, settling_time_s,
           fin_lim, pitch_limit_rad)
    if key not in _CACHE:
        _CACHE[key] = _cached_on_disk(key, lambda: _design(model, step_m, overshoot_pct, rise_time_s,
                                                           settling_time_s, fin_lim, pitch_limit_rad))
    rm = _CACHE[key]
    if not rm.meets_targets:
        if strict:
            raise InfeasibleSpecification(rm.message)
        warnings.warn(rm.message, stacklevel=2)
    return rm


_CACHE: dict = {}


def _cached_on_disk(key: tuple, compute) -> ReferenceModel:
    """A design from the user cache (``memo_json``), keyed by its inputs and this module's source, or
    computed and stored there (a design takes about 0.7 s; loading it, milliseconds). JSON floats
    round-trip exactly."""
    from dataclasses import asdict

    from auv_sim.common.cache import memo_json

    def encoded() -> dict:
        rm = compute()
        return {"Am": rm.Am.tolist(), "Bm": rm.Bm.tolist(), "K": rm.K.tolist(), "kz": rm.kz, "name": rm.name,
                "step_m": rm.step_m, "metrics": list(asdict(rm.metrics).values()), "peak_fin_rad": rm.peak_fin_rad,
                "peak_pitch_rad": rm.peak_pitch_rad, "erzberger": list(rm.erzberger_residuals),
                "meets_targets": rm.meets_targets, "message": rm.message,
                "poles": [[p.real, p.imag] for p in np.asarray(rm.poles, dtype=complex)]}

    d = memo_json("designs", repr(key), encoded, version=Path(__file__).read_bytes())
    poles = np.array([complex(re, im) for re, im in d["poles"]])
    return ReferenceModel(np.array(d["Am"]), np.array(d["Bm"]), np.array(d["K"]), d["kz"], d["name"], d["step_m"],
                          StepMetrics(*d["metrics"]), d["peak_fin_rad"], d["peak_pitch_rad"], tuple(d["erzberger"]),
                          d["meets_targets"], d["message"], poles)


def _design(model, step_m, overshoot_pct, rise_time_s, settling_time_s, fin_lim, pitch_limit_rad):
    from scipy.optimize import brentq  # here, not at import: scipy.optimize costs 0.4 s to import

    shape = DEFAULT_SHAPE

    def at(omega: float) -> ReferenceModel:
        z = _zeta_for_overshoot(model, omega, overshoot_pct, step_m, shape)
        return placed(model, z, omega, step_m, shape)

    def usage(rm: ReferenceModel) -> float:
        """Largest of peak fin and peak pitch as a fraction of its limit (<= 1 is within limits)."""
        return max(rm.peak_fin_rad / fin_lim, rm.peak_pitch_rad / pitch_limit_rad)

    def within(rm: ReferenceModel) -> bool:
        return usage(rm) <= 1.0 + 1e-9

    def solve(fn, lo: float, hi: float) -> float:
        """omega in [lo, hi] where fn changes sign from <= 0 to > 0 (lo if fn(lo) > 0, hi if fn(hi) <= 0)."""
        if fn(lo) > 0:
            return lo
        if fn(hi) <= 0:
            return hi
        return brentq(fn, lo, hi, xtol=1e-4)

    w_lo, w_hi = 0.02, 20.0
    fastest = {}
    for shape in POLE_SHAPES:
        if not within(at(w_lo)):
            continue
        w = solve(lambda w: usage(at(w)) - 1.0, w_lo, w_hi)
        fastest[shape] = (at(w).metrics.settling_time_s, w)
    if not fastest:
        slow = at(w_lo)
        raise InfeasibleSpecification(
            f"no reference model within the limits: even the slowest one considered (omega = {w_lo:g} rad/s) "
            f"needs a peak fin of {math.degrees(slow.peak_fin_rad):.3g} deg and pitch of "
            f"{math.degrees(slow.peak_pitch_rad):.3g} deg for a {step_m:g} m step, beyond the limits "
            f"({math.degrees(fin_lim):.3g} deg fin, {math.degrees(pitch_limit_rad):.3g} deg pitch)")
    shape = min(fastest, key=lambda k: fastest[k][0])
    w_max = fastest[shape][1]
    if rise_time_s is None and settling_time_s is None:
        rm = at(w_max)
        return _named(rm, "fastest within limits", True, "")
    if rise_time_s is not None:
        w_target = solve(lambda w: rise_time_s - at(w).metrics.rise_time_s, w_lo, w_hi)
        label, want = "rise", rise_time_s
    else:
        w_target = solve(lambda w: settling_time_s - at(w).metrics.settling_time_s, w_lo, w_hi)
        label, want = "settling", settling_time_s
    target = at(w_target)
    if within(target):
        return _named(target, f"{overshoot_pct:g} % overshoot, {label} {want:g} s", True, "")
    best = at(w_max)
    msg = (f"infeasible reference model: the target ({overshoot_pct:g} % overshoot, {label} time {want:g} s for a {step_m:g} m step) "
           f"needs a peak fin of {math.degrees(target.peak_fin_rad):.1f} deg and pitch of "
           f"{math.degrees(target.peak_pitch_rad):.1f} deg, beyond the limits "
           f"({math.degrees(fin_lim):.1f} deg fin, {math.degrees(pitch_limit_rad):.1f} deg pitch); "
           f"the fastest design within them has rise {best.metrics.rise_time_s:.2f} s, "
           f"settling {best.metrics.settling_time_s:.2f} s, overshoot {best.metrics.overshoot_pct:.2f} %")
    return _named(best, "fastest within limits (targets infeasible)", False, msg)


def _named(rm: ReferenceModel, label: str, ok: bool, msg: str) -> ReferenceModel:
    from dataclasses import replace

    return replace(rm, name=f"{label}: {rm.name}", meets_targets=ok, message=msg)


# The paper's Section 4 reference model as printed (stable, but not followable: see docs/controllers.md).
PAPER_AM = np.array([[-0.097, -0.0059, 0.16, -0.98], [-0.93, -2.15, -1.13, 0.13],
                     [0.0, 1.0, 0.0, 0.0], [20.21, -300.36, -1.24, -300.75]])
PAPER_BM = np.array([[0.001], [2.06], [0.0], [0.9714]])


def paper_printed(model: LinearModel, step_m: float = 2.0) -> ReferenceModel:
    """The paper's printed A_m, B_m (Kadri et al. 2025, Section 4), with Erzberger residuals for ``model``.

    Its K is the least-squares B°(A - A_m); the metrics are those of its depth state (index 2),
    and of its third state as printed (the paper's 2.37 % / 1.70 s belong to that state).
    """
    bpinv = np.linalg.pinv(model.B)
    k = bpinv @ (model.A - PAPER_AM)
    kz = float((bpinv @ PAPER_BM)[0, 0])
    t = np.linspace(0, 40, 4001)
    x = step_states(PAPER_AM, PAPER_BM, step_m, t)
    dc = -np.linalg.solve(PAPER_AM, PAPER_BM)[:, 0] * step_m
    y = x[:, 2]
    metrics = step_metrics(t, y, dc[2]) if abs(dc[2]) > 1e-9 else StepMetrics(math.inf, math.inf, math.inf, y[-1])
    fin = -(x @ k.ravel()) + kz * step_m
    return ReferenceModel(PAPER_AM.copy(), PAPER_BM.copy(), k, kz, "paper-printed", step_m, metrics,
                          float(np.abs(fin).max()), float(np.abs(x[:, 3]).max()),
                          erzberger_residuals(model, PAPER_AM, PAPER_BM), meets_targets=False,
                          message="the paper's printed A_m, B_m violate Erzberger's conditions for this plant",
                          poles=np.linalg.eigvals(PAPER_AM))


@dataclass
class ReferenceSettings:
    """How the reference model is chosen: designed from targets and limits, or the paper's printed one."""

    source: str = "design"          # "design" or "paper-printed"
    overshoot_pct: float = 2.46     # the paper's specification (Section 4)
    rise_time_s: float | None = None
    settling_time_s: float | None = None
    step_m: float = 2.0
    fin_fraction: float = 0.8       # design peak fin as a fraction of the fin limit (margin for adaptation)
    pitch_limit_deg: float = 30.0

    def build(self, model, fin_limit_rad: float, owner: str) -> ReferenceModel:
        if self.source == "paper-printed":
            return paper_printed(model, self.step_m)
        check_choice(owner, "reference source", self.source, ("design", "paper-printed"))
        if not 0 < self.fin_fraction <= 1:
            raise SettingsError(f"{owner}: reference fin_fraction must be in (0, 1], got {self.fin_fraction}")
        return design(model, step_m=self.step_m, overshoot_pct=self.overshoot_pct,
                      rise_time_s=self.rise_time_s, settling_time_s=self.settling_time_s,
                      fin_limit_rad=self.fin_fraction * fin_limit_rad,
                      pitch_limit_rad=math.radians(self.pitch_limit_deg))


def reference_settings(owner: str, raw) -> ReferenceSettings:
    """Parse the ``reference`` table of a controller's settings."""

    if raw is None:
        return ReferenceSettings()
    if not isinstance(raw, dict):
        raise SettingsError(f"{owner}: setting 'reference' must be a table, got {raw!r}")
    st = parse_settings(ReferenceSettings, f"{owner}: reference", raw)
    for key in ("overshoot_pct", "rise_time_s", "settling_time_s", "step_m", "pitch_limit_deg"):
        v = getattr(st, key)
        if v is not None and not v > 0:
            raise SettingsError(f"{owner}: reference {key} must be positive, got {v!r}")
    return st
