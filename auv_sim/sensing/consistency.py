"""The Kalman filter's consistency over a Monte-Carlo set of runs (Bar-Shalom, Li & Kirubarajan,
*Estimation with Applications to Tracking and Navigation*, 2001, §5.4): the average NEES of
[w, q, z, theta] at each control step against its two-sided 95 % chi-square bounds, and the
whiteness of each sensor's normalised innovations (autocorrelation at lags 1-10 within
+-1.96/sqrt(N))."""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import chi2


def monte_carlo(sc, seeds, *, skip_s: float = 1.0) -> dict:
    """Run ``sc`` once per seed and return {"nees_mean", "nees_bounds", "inside" (fraction of control
    steps after ``skip_s`` whose average NEES lies within the bounds), "whiteness": {sensor: (largest
    |autocorrelation| of its normalised innovations at lags 1-10, averaged over the runs, and the
    95 % bound of white noise)}, "nis_mean": {sensor: mean squared normalised innovation (1 if
    consistent)}, "failed": the runs that stopped early, left out}."""
    from ..experiments.experiment import run_scenario

    runs = [run_scenario(sc.with_changes(scenario={"seed": int(s)}), with_margins=False) for s in seeds]
    failed = [f"seed {r.scenario.seed}: {r.error}" for r in runs if r.status != "ok"]
    runs = [r for r in runs if r.status == "ok"]  # a run that stopped early has no full history to average
    if not runs:
        raise RuntimeError(f"every Monte-Carlo run failed: {failed[0]}")
    n_sub = round(runs[0].scenario.resolved.controller().period_s / sc.physics_timestep_s)
    t = runs[0].result["t"][::n_sub]
    nees = np.array([r.result.telemetry["nees"][::n_sub] for r in runs])
    keep = t >= skip_s
    n = len(runs)
    lo, hi = chi2.ppf(0.025, 4 * n) / n, chi2.ppf(0.975, 4 * n) / n
    avg = nees[:, keep].mean(axis=0)
    out = {"runs": n, "failed": failed, "nees_mean": float(avg.mean()), "nees_bounds": (float(lo), float(hi)),
           "inside": float(np.mean((avg >= lo) & (avg <= hi))), "whiteness": {}}
    for s in ("depth", "attitude", "gyro", "dvl"):
        key = f"nis_{s}"
        if key not in runs[0].result.telemetry:
            continue
        acs, total, squares = [], 0, []
        for r in runs:
            v = r.result.telemetry[key][::n_sub][keep]
            v = v[np.isfinite(v)]  # the steps with a new reading of this sensor
            if len(v) < 20:
                continue
            squares.append(float(np.mean(v ** 2)))
            v = v - v.mean()
            den = float(v @ v)
            acs.append([float(v[:-k] @ v[k:]) / den for k in range(1, 11)])
            total += len(v)
        if acs:
            ac = np.mean(acs, axis=0)  # over the runs: each lag's autocorrelation
            out["whiteness"][s] = (float(np.max(np.abs(ac))), 1.96 / math.sqrt(total))
            out.setdefault("nis_mean", {})[s] = float(np.mean(squares))
    return out
