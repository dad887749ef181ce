"""Requirements: bounds on a run's metrics (a scenario's ``[requirements]``) or on a campaign grid
point's aggregates (a spec's ``[requirements]``), and the verdict of a finished run or grid point.

A bound is ``{ max = X }``, ``{ min = X }`` or both. A scenario bounds any metric of
:class:`~auv_sim.experiments.metrics.RunMetrics`; a campaign bounds ``failure_rate`` (share of episodes
that failed: diverged, left the envelope, broached, or the controller failed), ``not_settled_rate``
and percentiles ``"METRIC.pNN"`` (NN in 0..100) over the episodes where the metric exists (a run that
did not settle counts as an infinite settling time). A status other than ok always fails, and so
does a bounded figure that was not measured (NaN).
"""

from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from ..common.errors import InputError
from .metrics import RunMetrics, significant
from .schema import Checker, FrozenTable, key, number, optional

METRICS = tuple(f.name for f in dataclasses.fields(RunMetrics))
RATES = ("failure_rate", "not_settled_rate")
FAILED = ("diverged", "left-envelope", "broached", "controller-failed")
_PERCENTILE = re.compile(r"^(?P<metric>[a-z_]+)\.p(?P<q>\d{1,3}(\.\d+)?)$")


@dataclass(frozen=True)
class Verdict:
    """One requirement of one run or grid point: ``bound`` {"min": .., "max": ..} (or {"equals": "ok"}
    for the status), what was ``measured`` and whether it ``passed``."""

    name: str
    bound: dict
    measured: "float | str"
    passed: bool

    def describe(self) -> str:
        """'settling_time_s = 14.2, above its max of 12' (or 'within ...' where it passed)."""
        if self.name == "status":
            return f"status {self.measured}" + ("" if self.passed else ", not ok")
        v = float(self.measured)
        shown = ("not measured" if math.isnan(v) else "not settled (inf)" if self.name.startswith("settling_time_s")
                 and math.isinf(v) else f"{v:.4g}")
        lo, hi = self.bound.get("min"), self.bound.get("max")
        if self.passed:
            return f"{self.name} = {shown}, within {_bound_text(self.bound)}"
        if math.isnan(v):
            return f"{self.name} {shown}, required {_bound_text(self.bound)}"
        side = f"above its max of {hi:g}" if hi is not None and not v <= hi else f"below its min of {lo:g}"
        return f"{self.name} = {shown}, {side}"

    def as_json(self) -> dict:
        m = self.measured if isinstance(self.measured, str) else significant(self.measured)
        return {"name": self.name, "bound": dict(self.bound), "measured": m, "passed": self.passed}


def _bound_text(bound: dict) -> str:
    parts = [f"min {bound['min']:g}" if "min" in bound else "", f"max {bound['max']:g}" if "max" in bound else ""]
    return " and ".join(p for p in parts if p)


def bound(c: Checker, table: str, key_: str, v) -> FrozenTable:
    """A schema check: ``v`` is ``{ max = X }``, ``{ min = X }`` or both; kept as a read-only
    ``{"min"/"max": float}``."""
    if not isinstance(v, Mapping) or not v or set(v) - {"min", "max"}:
        c.fail(table, key_, "must be a table { max = X }, { min = X } or both", v)
    out = {side: number()(c, table, f"{key_}.{side}", v[side]) for side in ("min", "max") if side in v}
    if "min" in out and "max" in out and out["min"] > out["max"]:
        raise c.error(f"{c.where}: [{table}] {key_}: min {out['min']:g} is above max {out['max']:g}")
    return FrozenTable(out)


def _bounds(self) -> dict[str, Mapping[str, float]]:
    """{metric: bound} of the metrics this table bounds, in RunMetrics' order."""
    return {m: b for m in METRICS if (b := getattr(self, m)) is not None}


# [requirements] of a scenario: one optional key per metric of RunMetrics (a new metric can be bounded
# as soon as it exists), each a bound; like every table, a frozen dataclass of schema keys.
Requirements = dataclasses.make_dataclass(
    "Requirements", [(m, "Mapping[str, float] | None", key(None, optional(bound))) for m in METRICS],
    frozen=True, namespace={"bounds": _bounds})
Requirements.__module__ = __name__  # pickled by name, as the other tables
Requirements.__doc__ = ("[requirements]: METRIC = { max = X } and/or { min = X } for any metric of RunMetrics; "
                        ":meth:`bounds` gives the ones set.")


def aggregate_name_ok(name: str) -> bool:
    if name in RATES:
        return True
    m = _PERCENTILE.match(name)
    return bool(m) and m["metric"] in METRICS and 0 <= float(m["q"]) <= 100


def check_campaign(where: str, table, error=InputError) -> FrozenTable:
    """A campaign spec's ``[requirements]`` as a read-only {aggregate name: bound}, in the file's order."""
    if not isinstance(table, Mapping):
        raise error(f"{where}: [requirements] must be a table, got {table!r}")
    known = f"{', '.join(RATES)} or METRIC.pNN (NN in 0..100) with METRIC one of {', '.join(METRICS)}"
    c = Checker(where, error)
    out = {}
    for name, b in table.items():
        if not aggregate_name_ok(name):
            raise error(f"{where}: [requirements] {name}: unknown metric; known: {known}")
        out[name] = bound(c, "requirements", name, b)
    return FrozenTable(out)


def _within(v: float, bound: dict) -> bool:
    return (not math.isnan(v)) and ("min" not in bound or v >= bound["min"]) and ("max" not in bound or v <= bound["max"])


def evaluate(bounds: dict[str, dict], status: str, figures: "dict[str, float] | None") -> list[Verdict]:
    """The status (ok or not), then each bound against ``figures`` (NaN where there are none)."""
    out = [Verdict("status", {"equals": "ok"}, status, status == "ok")]
    for name, bound in bounds.items():
        v = float(figures.get(name, math.nan)) if figures else math.nan
        out.append(Verdict(name, bound, v, _within(v, bound)))
    return out


def evaluate_run(bounds: dict[str, dict], exp) -> list[Verdict]:
    """The verdicts of a finished run (an Experiment)."""
    return evaluate(bounds, exp.status, exp.metrics.as_dict() if exp.metrics is not None else None)


def percentile(values: np.ndarray, q: float) -> float:
    """The linear-interpolation percentile of the non-NaN ``values``, where an infinite neighbour makes
    the result infinite (NumPy's interpolation would give NaN between two infinities); NaN if none."""
    v = np.sort(np.asarray(values, dtype=float)[~np.isnan(np.asarray(values, dtype=float))])
    if not v.size:
        return math.nan
    pos = (v.size - 1) * q / 100.0
    lo, hi = int(math.floor(pos)), int(math.ceil(pos))
    if math.isinf(v[lo]) or math.isinf(v[hi]):
        return float(v[hi]) if math.isinf(v[hi]) and pos > lo else float(v[lo])
    return float(v[lo] + (v[hi] - v[lo]) * (pos - lo))


def aggregates(rows: dict[str, np.ndarray], names) -> dict[str, float]:
    """The aggregate figures ``names`` of one grid point's episodes (columns as arrays)."""
    status = np.asarray(rows["status"], dtype=object)
    n = len(status)
    out = {}
    for name in names:
        if name == "failure_rate":
            out[name] = float(np.isin(status, FAILED).mean()) if n else math.nan
        elif name == "not_settled_rate":
            out[name] = float((status == "not-settled").mean()) if n else math.nan
        else:
            metric, q = name.rsplit(".p", 1)
            col = rows.get(metric)
            vals = np.array([math.nan if x is None else x for x in col], dtype=float) if col is not None else []
            out[name] = percentile(vals, float(q))
    return out


def evaluate_point(bounds: dict[str, dict], rows: dict[str, np.ndarray], expected: int) -> list[Verdict]:
    """The verdicts of one campaign grid point: ``expected`` episodes stored (status "complete" or
    "incomplete"), then each aggregate bound."""
    n = len(rows["status"])
    done = "complete" if n == expected else f"incomplete ({n} of {expected} episodes)"
    figures = aggregates(rows, bounds) if n else {}
    out = [Verdict("status", {"equals": "complete"}, done, n == expected)]
    for name, bound in bounds.items():
        v = figures.get(name, math.nan)
        out.append(Verdict(name, bound, v, _within(v, bound)))
    return out


def evaluate_campaign(campaign, table) -> list[tuple[str, list[Verdict]]]:
    """(grid point label, verdicts) of every grid point of ``campaign`` from its stored rows
    (a pyarrow table, or None where nothing is stored)."""
    cols = {}
    if table is not None:
        cols = {name: np.array(table.column(name).to_pylist(), dtype=object) for name in table.column_names}
    out = []
    for g, point in enumerate(campaign.grid_points()):
        mask = (cols["grid"] == g) if cols else np.zeros(0, dtype=bool)
        rows = {k: v[mask] for k, v in cols.items()} if cols else {"status": np.array([], dtype=object)}
        label = f"grid {g}" + (" (" + ", ".join(f"{k} = {v}" for k, v in point.items()) + ")" if point else "")
        out.append((label, evaluate_point(campaign.requirements, rows, campaign.episodes)))
    return out
