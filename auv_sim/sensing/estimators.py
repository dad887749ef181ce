"""Estimators of the depth-plane state [w, q, z, theta] from the sensors' readings, over a batch.

:class:`KalmanBatch`: a discrete Kalman filter on the design model (the controller's linearisation,
not the plant: it is wrong as a real one is), the fin command as input through the fin's lag, the
attitude sensor's lag as a state, a Gauss-Markov bias state for every sensor that drifts, and a
scalar update per sensor whenever that sensor has a new sample (multi-rate). It does not model the
sensors' latency, constant biases or quantisation beyond its noise: those are errors it suffers.
:class:`ComplementaryBatch`: the gyro integrated and pulled to the attitude sensor, a gyro bias
learnt slowly, depth propagated kinematically (z_dot = w - U theta) and pulled to the depth sensor.
:class:`HeldBatch`: the raw readings, held.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from ..vehicle.linear import zoh
from .specs import Estimator, SensorSpec


def _discrete(a: np.ndarray, b: np.ndarray, qc: np.ndarray, dt: float):
    """(Phi, Gamma, Qd) of x_dot = a x + b u + white noise of spectral density ``qc`` over ``dt`` (Van Loan)."""
    n = a.shape[0]
    m = np.zeros((2 * n + 1, 2 * n + 1))
    m[:n, :n], m[:n, n:2 * n] = -a, qc
    m[n:2 * n, n:2 * n] = a.T
    e = expm(m * dt)
    phi = e[n:2 * n, n:2 * n].T
    qd = phi @ e[:n, n:2 * n]
    aa = np.zeros((n + 1, n + 1))
    aa[:n, :n], aa[:n, n] = a, b
    gam = expm(aa * dt)[:n, n]
    return phi, gam, 0.5 * (qd + qd.T)


class KalmanBatch:
    """The Kalman filter of n episodes with one structure (the same sensors, lags and bias states).
    ``channels``: the sensors' names in the bank's order, ``index``: the state each measures."""

    # the prior's sd of [w, q, z, theta] before the first readings (m/s, rad/s, m, rad): broad, so
    # the first update is the readings'
    PRIOR_SD = (0.3, 0.1, 1.0, 0.3)

    def __init__(self, models: list, specs: list[dict[str, SensorSpec]], channels: list[str], est: list[Estimator],
                 period_s: float, fin_tau_s: float, fin_limit_rad: float, initial_fin_rad: list[float],
                 sample_sd: np.ndarray, resolution: np.ndarray, physics_dt_s: float):
        self.n, self.channels = len(models), channels
        sp0 = specs[0]
        names = ["w", "q", "z", "theta"]
        self.fin = fin_tau_s > 0
        if self.fin:
            names.append("fin")
        lag = "attitude" in channels and sp0["attitude"].lag_s > 0
        if lag:
            names.append("theta_lagged")
        biased = [c for c in channels if sp0[c].bias_sd > 0]
        names += [f"bias_{c}" for c in biased]
        self.names, nx = names, len(names)
        self.limit = fin_limit_rad
        self.phi, self.gam, self.qd = (np.empty((self.n, nx, nx)), np.empty((self.n, nx)), np.empty((self.n, nx, nx)))
        n_sub = max(1, round(period_s / physics_dt_s))
        for b, (model, sp, e) in enumerate(zip(models, specs, est)):
            self.phi[b], self.gam[b], self.qd[b] = self._model(model, sp, e, names, biased, lag, fin_tau_s, period_s,
                                                               physics_dt_s, n_sub)
        # measurement rows: channel c reads state (lagged pitch for a lagged attitude sensor) + its bias
        m = len(channels)
        self.h = np.zeros((m, nx))
        from .specs import STATE_INDEX

        for k, c in enumerate(channels):
            self.h[k, names.index("theta_lagged") if (c == "attitude" and lag) else STATE_INDEX[c]] = 1.0
            if c in biased:
                self.h[k, names.index(f"bias_{c}")] = 1.0
        self.rows = [tuple(int(i) for i in np.flatnonzero(row)) for row in self.h]
        self.phi_t = self.phi.transpose(0, 2, 1).copy()
        self.r = sample_sd ** 2 + resolution ** 2 / 12.0  # (n, m)
        self.r = np.maximum(self.r, 1e-12)  # an exact sensor: a tiny variance, never a division by zero
        p0 = np.zeros((nx, nx))
        p0[:4, :4] = np.diag(np.square(self.PRIOR_SD))
        if lag:
            i = names.index("theta_lagged")
            p0[i, i] = p0[i, 3] = p0[3, i] = p0[3, 3]  # the lag starts at the pitch it lags
        if self.fin:
            p0[names.index("fin"), names.index("fin")] = 1e-10  # the fin's start is the plant's, known
        for c in biased:
            i = names.index(f"bias_{c}")
            p0[i, i] = sp0[c].bias_sd ** 2
        self.p0, self.initial_fin = p0, np.asarray(initial_fin_rad, dtype=float)
        self.lag = lag

    @staticmethod
    def _model(model, sp, e, names, biased, lag, fin_tau_s, period_s, dt, n_sub):
        """(Phi, Gamma, Qd) over a control period, discretised as the plants step: ``n_sub`` physics
        steps of ``dt``, each the fin's exact lag towards the held command then the exact ZOH of the
        depth plane with that fin (vehicle/linear_plant.py); the attitude sensor's lag once a
        control period on the new pitch (sensors.py); the Gauss-Markov biases exactly; the process
        noise (white heave and pitch accelerations) by Van Loan over the period."""
        nx = len(names)
        phi_p, gam_p = zoh(model.A, model.B, dt)
        gam_p = gam_p[:, 0]
        k = 5 if fin_tau_s > 0 else 4
        m1, g1 = np.zeros((k, k)), np.zeros(k)
        if fin_tau_s > 0:
            a = math.exp(-dt / fin_tau_s)
            m1[:4, :4], m1[:4, 4], m1[4, 4] = phi_p, gam_p * a, a
            g1[:4], g1[4] = gam_p * (1 - a), 1 - a
        else:
            m1[:], g1[:] = phi_p, gam_p
        m, g = np.eye(k), np.zeros(k)
        for _ in range(n_sub):
            m, g = m1 @ m, m1 @ g + g1
        phi, gam = np.eye(nx), np.zeros(nx)
        phi[:k, :k], gam[:k] = m, g
        ac, qc = np.zeros((nx, nx)), np.zeros((nx, nx))
        ac[:4, :4] = model.A
        if fin_tau_s > 0:
            ac[:4, 4], ac[4, 4] = model.B[:, 0], -1.0 / fin_tau_s
        qc[0, 0], qc[1, 1] = e.process_noise_w_mps2_rthz ** 2, e.process_noise_q_rad_s2_rthz ** 2
        for c in biased:
            i, s_ = names.index(f"bias_{c}"), sp[c]
            ac[i, i] = -1.0 / s_.bias_tau_s
            qc[i, i] = 2.0 * s_.bias_sd ** 2 / s_.bias_tau_s
            phi[i, i] = math.exp(-period_s / s_.bias_tau_s)
        if lag:
            i = names.index("theta_lagged")
            ac[i, i] = 0.0
        _, _, qd = _discrete(ac, np.zeros(nx), qc, period_s)
        for c in biased:  # exact where exact is known (Van Loan agrees to rounding)
            i, s_ = names.index(f"bias_{c}"), sp[c]
            qd[i, :], qd[:, i] = 0.0, 0.0
            qd[i, i] = s_.bias_sd ** 2 * (1.0 - phi[i, i] ** 2)
        if lag:  # the lagged pitch: a of itself and 1 - a of the new pitch
            i, a = names.index("theta_lagged"), math.exp(-period_s / sp["attitude"].lag_s)
            s_map = np.eye(nx)
            s_map[i, i], s_map[i, 3] = a, 1.0 - a
            phi, gam, qd = s_map @ phi, s_map @ gam, s_map @ qd @ s_map.T
        return phi, gam, 0.5 * (qd + qd.T)

    def reset(self) -> None:
        nx = len(self.names)
        self.x = np.zeros((self.n, nx))
        if self.fin:
            self.x[:, self.names.index("fin")] = self.initial_fin
        self.p = np.broadcast_to(self.p0, (self.n, nx, nx)).copy()
        self.nis = np.full((self.n, len(self.channels)), np.nan)

    def step(self, j: int, readings: np.ndarray, fresh: np.ndarray, u_prev: np.ndarray) -> None:
        """Predict over the last period with the command held then (clipped to the fin limit), then
        update with each sensor that has a new reading (a measurement row is one state, or a state
        plus its bias state: P h and h' P h are sums of P's columns and entries)."""
        if j:
            u = np.clip(u_prev, -self.limit, self.limit)
            self.x = np.einsum("bij,bj->bi", self.phi, self.x) + self.gam * u[:, None]
            self.p = self.phi @ self.p @ self.phi_t + self.qd
        nis = self.nis
        nis[:] = np.nan
        x, p = self.x, self.p
        for k, cols in enumerate(self.rows):
            use = fresh[:, k]
            if not use.any():
                continue
            if len(cols) == 1:
                i = cols[0]
                ph = p[:, :, i]
                s = p[:, i, i] + self.r[:, k]
                nu = readings[:, k] - x[:, i]
            else:
                i, b = cols
                ph = p[:, :, i] + p[:, :, b]
                s = ph[:, i] + ph[:, b] + self.r[:, k]
                nu = readings[:, k] - x[:, i] - x[:, b]
            rs = 1.0 / np.sqrt(s)
            if use.all():
                nis[:, k] = nu * rs
                g = ph * (rs * rs)[:, None]
            else:
                nis[:, k] = np.where(use, nu * rs, np.nan)
                g = ph * np.where(use, rs * rs, 0.0)[:, None]
            x += g * nu[:, None]
            p -= g[:, :, None] * ph[:, None, :]  # (I - K h) P, the optimal gain's form
        self.p = 0.5 * (p + p.transpose(0, 2, 1))

    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """([w, q, z, theta] estimated, their sd), (n, 4) each."""
        return self.x[:, :4], np.sqrt(np.maximum(np.diagonal(self.p, axis1=1, axis2=2)[:, :4], 0.0))

    def nees(self, truth: np.ndarray) -> np.ndarray:
        """The normalised estimation error squared of [w, q, z, theta] (chi-square, 4 dof, if consistent)."""
        e = truth - self.x[:, :4]
        return np.einsum("bi,bi->b", e, np.linalg.solve(self.p[:, :4, :4], e[:, :, None])[:, :, 0])


class ComplementaryBatch:
    """The REMUS-style complementary filter (module docstring); crossover ``crossover_hz``. No covariance
    (its sd is NaN)."""

    def __init__(self, channels: list[str], est: list[Estimator], period_s: float, speeds_mps: list[float]):
        self.channels, self.dt = channels, period_s
        self.w = 2 * math.pi * np.array([e.crossover_hz for e in est])
        self.u = np.asarray(speeds_mps, dtype=float)
        self.k = {c: i for i, c in enumerate(channels)}

    def reset(self) -> None:
        n = len(self.w)
        self.x = np.zeros((n, 4))
        self.bias = np.zeros(n)
        self.rate = np.zeros(n)  # the depth rate, where no DVL gives w
        self.nis = np.full((n, len(self.channels)), np.nan)

    def _get(self, readings, name):
        return readings[:, self.k[name]] if name in self.k else None

    def step(self, j: int, readings: np.ndarray, fresh: np.ndarray, u_prev: np.ndarray) -> None:
        dt, w = self.dt, self.w
        z_m, th_m, q_m, w_m = (self._get(readings, s) for s in ("depth", "attitude", "gyro", "dvl"))
        x = self.x
        if j == 0:
            for i, v in ((2, z_m), (3, th_m), (1, q_m), (0, w_m)):
                if v is not None:
                    x[:, i] = v
            return
        q = (q_m - self.bias) if q_m is not None else x[:, 1]
        if th_m is not None:
            err = th_m - x[:, 3]
            x[:, 3] += dt * (q + w * err)
            if q_m is not None:
                self.bias -= dt * (w * w / 4.0) * err
        else:
            x[:, 3] += dt * q
        x[:, 1] = q
        if w_m is not None:
            x[:, 0] = w_m
        if z_m is not None:
            e = z_m - x[:, 2]
            if w_m is not None:
                x[:, 2] += dt * (x[:, 0] - self.u * x[:, 3] + w * e)
            else:
                x[:, 2] += dt * (self.rate + 2.0 * w * e)
                self.rate += dt * w * w * e
                x[:, 0] = self.rate + self.u * x[:, 3]

    def estimate(self):
        return self.x.copy(), np.full(self.x.shape, np.nan)

    def nees(self, truth):
        return np.full(len(truth), np.nan)


class HeldBatch:
    """The raw readings, held (every state needs its sensor: the scenario's check)."""

    def __init__(self, channels: list[str]):
        from .specs import STATE_INDEX

        self.cols = [STATE_INDEX[c] for c in channels]
        self.channels = channels

    def reset(self) -> None:
        self.x = None

    def step(self, j, readings, fresh, u_prev) -> None:
        if self.x is None:
            self.x = np.zeros((len(readings), 4))
            self.nis = np.full((len(readings), len(self.channels)), np.nan)
        self.x[:, self.cols] = readings

    def estimate(self):
        return self.x.copy(), np.full(self.x.shape, np.nan)

    def nees(self, truth):
        return np.full(len(truth), np.nan)
