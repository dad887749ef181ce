"""Replaying one stored episode of a campaign with a recording, checked against its stored row.

Reruns are deterministic (an episode's row is the same whatever batch ran it), so the replay must
give the stored status and key metrics to ``RTOL`` (relative, with ``RTOL`` as the absolute floor);
where it does not, one line says which differ and the exit status is 1.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from .campaign import CampaignError
from .campaign_store import Store

RTOL = 1e-9
COMPARED = ("seed", "status", "settling_time_s", "overshoot_pct", "rms_cmd_error_m", "peak_fin_deg",
            "fin_reversals_per_s", "simulated_s")


def differences(stored: dict, replayed: dict) -> list[str]:
    """'key stored A, replayed B' for each compared field (and drawn value) that differs."""
    out = []
    keys = [*COMPARED, *sorted(k for k in stored if k.startswith(("vary.", "grid.")))]
    for k in keys:
        if k not in stored or k not in replayed:
            continue
        a, b = stored[k], replayed[k]
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            a, b = float(a), float(b)
            same = a == b or (math.isnan(a) and math.isnan(b)) or (
                math.isfinite(a) and math.isfinite(b) and abs(a - b) <= RTOL * max(1.0, abs(a), abs(b)))
        else:
            same = a == b
        if not same:
            out.append(f"{k} stored {a!r}, replayed {b!r}")
    return out


def replay(folder: Path, episode: int | None, grid: int) -> int:
    """Rerun ``episode`` at grid point ``grid`` with a recording; 0 when it reproduces the stored
    row (or none is stored), 1 when it differs; a store whose inputs changed is refused (exit 2)."""
    from .campaign_run import _row
    from .experiment import run_scenarios

    store = Store(folder)
    campaign = store.campaign()
    if episode is None or not 0 <= episode < campaign.episodes:
        raise CampaignError(f"campaign replay: EPISODE must be in 0..{campaign.episodes - 1}, got {episode}")
    if not 0 <= grid < len(campaign.grid_points()):
        raise CampaignError(f"campaign replay: --grid must be in 0..{len(campaign.grid_points()) - 1}, got {grid}")
    if store.changed:
        raise CampaignError(f"campaign replay {folder}: {', '.join(store.changed)} changed since the campaign ran; "
                            "the replay would be another episode (rerun the campaign into another folder)")
    table = store.table()
    stored = None
    if table is not None:
        match = [r for r in table.filter(_key_mask(table, grid, episode)).to_pylist()]
        stored = match[0] if match else None
    sc, values = campaign.episode_scenario(episode, campaign.grid_points()[grid])
    rec = folder / "replays" / f"{sc.name}-grid{grid}.rrd"
    exp = run_scenarios([sc], record_paths=[rec])[0]  # as the campaign ran it (a batch of one), margins added
    print(f"episode {episode} (grid {grid}), drawn {values}: status {exp.status}"
          + (f", settling {exp.metrics.settling_time_s:.3g} s" if exp.metrics else f", {exp.error}"))
    print(f"recording: {rec}  (replay: rerun {rec})")
    if stored is None:
        print(f"episode {episode} (grid {grid}) is not in the store yet: nothing to check the replay against")
        return 0
    diff = differences(stored, _row(campaign, grid, episode, sc, values, exp))
    if diff:
        print(f"auv-sim: replay of episode {episode} (grid {grid}) differs from its stored row: {'; '.join(diff)}",
              file=sys.stderr)
        return 1
    print(f"matches the stored row (status and metrics to {RTOL:g})")
    return 0


def _key_mask(table, grid: int, episode: int):
    import pyarrow.compute as pc

    return pc.and_(pc.equal(table.column("grid"), grid), pc.equal(table.column("episode"), episode))
