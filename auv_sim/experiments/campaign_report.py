"""A campaign's report: per controller, and per bin of each drawn value, the failure rate and the
p5/p50/p95 of settling time, overshoot, RMS error against the command, peak fin, chatter and the mean
surge speed (a scaled plant at constant thrust runs at another speed); ECDF
plots of settling time, scatter plots of settling time against each drawn value; the worst
episodes with the command that replays them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..common.atomic import atomic_path, write_text
from .campaign import CampaignError
from .campaign_store import Store, warn

FAILED = ("diverged", "left-envelope", "broached", "controller-failed")
FIGURES = (("settling_time_s", "settle (s)"), ("overshoot_pct", "overshoot (%)"),
           ("rms_cmd_error_m", "RMS vs command (m)"), ("peak_fin_deg", "peak fin (deg)"),
           ("fin_reversals_per_s", "fin reversals (1/s)"), ("mean_speed_mps", "mean speed (m/s)"))


def _q(values: np.ndarray) -> str:
    v = values[np.isfinite(values)]
    if not v.size:
        return "—"
    return " / ".join(f"{x:.3g}" for x in np.percentile(v, [5, 50, 95]))


def _summary_rows(cols: dict, mask: np.ndarray) -> list[str]:
    n = int(mask.sum())
    status = cols["status"][mask]
    failed = np.isin(status, FAILED)
    not_settled = status == "not-settled"
    cells = [str(n), f"{100 * failed.mean():.1f} %" if n else "—", f"{100 * not_settled.mean():.1f} %" if n else "—"]
    for key, _ in FIGURES:
        cells.append(_q(np.asarray(cols[key], dtype=float)[mask]) if key in cols else "—")
    return cells


def _numeric(values) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def _header(campaign, table, store) -> list[str]:
    points = len(campaign.grid_points())
    grid = "; ".join(f"{k} = {', '.join(map(str, v))}" for k, v in campaign.grid.items())
    what = (f"{campaign.episodes} episodes x {points} grid points ({grid}) = {campaign.total} runs" if campaign.grid
            else f"{campaign.episodes} episodes of {campaign.scenario}")
    stored = f"{table.num_rows} stored" + (" (all)" if table.num_rows == campaign.total else
                                           f" of {campaign.total} (run the campaign again to complete it)")
    lines = [f"# Campaign {campaign.name}", "",
             f"{what}" + (f" ({campaign.duration_s:g} s)" if campaign.duration_s else "")
             + f", seed {campaign.seed}; {stored}. Failed = diverged or left the envelope; percentiles over the "
             "episodes where the figure exists (settling: settled episodes)."]
    if store.changed:
        lines += ["", (f"Note: {', '.join(store.changed)} changed since these rows were run; "
                       "replay refuses them (it would run other episodes).")]
    if store.problems:
        lines += ["", "## Skipped", ""] + [f"- {p}" for p in store.problems]
    return lines


def _worst(cols: dict, label: np.ndarray, per_label: int = 3) -> list[int]:
    """The worst rows of each controller / grid point: failed first, then not settled, then the
    longest settling time; ties by episode."""
    settle = cols.get("settling_time_s", np.full(len(label), np.nan))
    rank = [(0 if s in FAILED else 1 if not math.isfinite(v) else 2, -v if math.isfinite(v) else 0.0, int(e))
            for v, s, e in zip(settle, cols["status"], cols["episode"])]
    out = []
    for name in sorted(set(label)):
        rows = sorted(np.flatnonzero(label == name), key=lambda k: rank[k])
        out += [int(k) for k in rows[:per_label]]
    return out


def _bound(bound: dict) -> str:
    return bound["equals"] if "equals" in bound else " and ".join(
        f"{'>=' if k == 'min' else '<='} {v:g}" for k, v in bound.items())


def _measured(v) -> str:
    return v if isinstance(v, str) else "not measured" if math.isnan(v) else f"{v:.4g}"


def write_report(folder: Path) -> Path:
    """Write ``report.md`` and ``ecdf-settling.png`` in the campaign folder; return the report's path.
    Rows that do not fit the spec and damaged parts are skipped and named (stderr and the report)."""
    store = Store(folder, echo=False)
    campaign = store.campaign()
    table = store.table()
    if table is None:
        raise CampaignError(f"{folder}: no results" + (f" left, skipped: {'; '.join(store.problems)}" if store.problems
                                                       else " yet (run the campaign first)"))
    for problem in store.problems:
        warn(problem)
    cols = {name: np.array(table.column(name).to_pylist(), dtype=object) for name in table.column_names}
    for key, _ in FIGURES:
        if key in cols:
            cols[key] = np.array([np.nan if v is None else v for v in cols[key]], dtype=float)
    grid_cols = [f"grid.{k}" for k in campaign.grid]  # a label per controller and grid point
    label = np.array([f"{c}" + (" [" + ", ".join(str(cols[g][k]) for g in grid_cols) + "]" if grid_cols else "")
                      for k, c in enumerate(cols["controller"])])
    head = "| | episodes | failed | not settled | " + " | ".join(f"{t} p5 / p50 / p95" for _, t in FIGURES) + " |"
    rule = "|---|---:|---:|---:|" + "---:|" * len(FIGURES)
    lines = _header(campaign, table, store) + ["", "## Per controller", "", head, rule]
    for name in sorted(set(label)):
        lines.append(f"| {name} | " + " | ".join(_summary_rows(cols, label == name)) + " |")
    for key in [k for k in cols if k.startswith("vary.")]:
        values = np.asarray(cols[key], dtype=float) if _numeric(cols[key]) else None
        lines += ["", f"## By {key[5:]}", "", "| controller | bin | " + head[4:], "|---|---|" + rule[5:]]
        if values is None:
            text = np.array([str(v) for v in cols[key]])
            bins = [(v, text == v) for v in sorted(set(text))]
        else:
            edges = np.linspace(values.min(), values.max(), 6)
            bins = [(f"{edges[b]:.3g} to {edges[b + 1]:.3g}",
                     (values >= edges[b]) & ((values < edges[b + 1]) if b < 4 else (values <= edges[b + 1])))
                    for b in range(5)]
        for name in sorted(set(label)):
            for text, mask in bins:
                lines.append(f"| {name} | {text} | " + " | ".join(_summary_rows(cols, mask & (label == name))) + " |")
    if campaign.requirements:  # the spec's bounds on every grid point (experiments/requirements.py)
        from .requirements import evaluate_campaign

        lines += ["", "## Requirements", "", "| grid point | requirement | measured | result |", "|---|---|---:|---|"]
        for point, verdicts in evaluate_campaign(campaign, table):
            lines += [f"| {point} | {v.name} {_bound(v.bound)} | {_measured(v.measured)} | "
                      f"{'pass' if v.passed else '**FAIL**'} |" for v in verdicts]
    lines += ["", "## Worst episodes (three per controller and grid point)", "",
              "| controller | episode | grid | status | settle (s) | replay |", "|---|---:|---:|---|---:|---|"]
    for k in _worst(cols, label):
        st = cols["settling_time_s"][k] if "settling_time_s" in cols else math.nan
        lines.append(f"| {label[k]} | {cols['episode'][k]} | {cols['grid'][k]} | {cols['status'][k]} | "
                     f"{st:.3g} | `auv-sim campaign replay {folder} {cols['episode'][k]} --grid {cols['grid'][k]}` |")
    figures = ["ecdf-settling.png"]
    _ecdf(Path(folder) / "ecdf-settling.png", cols, label)
    for key in [k for k in cols if k.startswith("vary.")]:
        if _numeric(cols[key]):
            name = f"scatter-settling-{key[5:].replace('.', '_')}.png"
            _scatter(Path(folder) / name, cols, label, key)
            figures.append(name)
    body = "\n".join(lines) + "\n\n" + "\n".join(f"![]({f})" for f in figures) + "\n"
    return write_text(Path(folder) / "report.md", body)


def _scatter(path: Path, cols: dict, label: np.ndarray, key: str) -> None:
    """Settling time against one drawn value, per controller; episodes that did not settle sit at the top."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = np.asarray(cols[key], dtype=float)
    settle = np.asarray(cols.get("settling_time_s", np.full(len(label), np.nan)), dtype=float)
    finite = settle[np.isfinite(settle)]
    top = (finite.max() * 1.08) if finite.size else 1.0
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in sorted(set(label)):
        m = label == name
        y = np.where(np.isfinite(settle[m]), settle[m], top)
        ax.scatter(x[m], y, s=6, alpha=0.6, label=name)
    ax.axhline(top, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel(key[5:])
    ax.set_ylabel("settling time, 2 % (s); dotted line: not settled or failed")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, markerscale=2)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def _ecdf(path: Path, cols: dict, label: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name in sorted(set(label)):
        mask = label == name
        v = np.sort(np.asarray(cols.get("settling_time_s", np.full(len(label), np.nan)), dtype=float)[mask])
        n = int(mask.sum())
        v = v[np.isfinite(v)]
        if n:
            ax.step(v, np.arange(1, len(v) + 1) / n, where="post", label=f"{name} ({len(v)}/{n} settled)")
    ax.set_xlabel("settling time, 2 % (s)")
    ax.set_ylabel("fraction of episodes settled by then")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
