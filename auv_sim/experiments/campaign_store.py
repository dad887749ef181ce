"""A campaign's results folder: its spec and digest, and the rows as Parquet parts that a rerun resumes."""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..common.atomic import atomic_path, output_folder, write_text
from ..common.version import VERSION
from .campaign import Campaign, CampaignError, parse


class Store:
    """A campaign's folder: the spec and its digest, and the results as Parquet parts written
    atomically as chunks finish (a rerun skips every episode already in a part)."""

    def __init__(self, folder: Path, campaign: Campaign | None = None):
        self.folder = Path(folder)
        self.parts = self.folder / "parts"
        if campaign is not None:
            self._bind(campaign)

    def _bind(self, campaign: Campaign) -> None:
        output_folder(self.folder, "--out")
        meta = self.folder / "campaign.json"
        if meta.exists():
            old = json.loads(meta.read_text(encoding="utf-8"))
            if old.get("digest") != campaign.digest:
                raise CampaignError(f"--out {self.folder}: holds campaign {old.get('name')!r} with another spec "
                                    f"(digest {old.get('digest')}, this one {campaign.digest}); use another folder")
        else:
            write_text(self.folder / "spec.toml", campaign.text)
            write_text(meta, json.dumps({"name": campaign.name, "digest": campaign.digest, "version": VERSION,
                                         "spec": str(campaign.path)}, indent=2))
        self.parts.mkdir(exist_ok=True)

    def campaign(self) -> Campaign:
        spec = self.folder / "spec.toml"
        if not spec.exists():
            raise CampaignError(f"{self.folder}: no campaign here (spec.toml missing)")
        import tomllib

        return parse(tomllib.loads(spec.read_text(encoding="utf-8")), spec, spec.read_text(encoding="utf-8"))

    def done(self) -> set[tuple[int, int]]:
        table = self.table()
        if table is None:
            return set()
        return set(zip(table.column("grid").to_pylist(), table.column("episode").to_pylist()))

    def write_part(self, rows: list[dict]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        first = min((r["grid"], r["episode"]) for r in rows)
        with atomic_path(self.parts / f"part-{first[0]:03d}-{first[1]:07d}-{os.getpid()}-{len(rows)}.parquet") as tmp:
            pq.write_table(pa.Table.from_pylist(rows), tmp)

    def table(self):
        """Every stored row, one per (grid, episode), sorted; None before the first part."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        files = sorted(self.parts.glob("part-*.parquet")) if self.parts.exists() else []
        if not files:
            return None
        table = pa.concat_tables([pq.read_table(f) for f in files], promote_options="permissive")
        table = table.sort_by([("grid", "ascending"), ("episode", "ascending")])
        keys = list(zip(table.column("grid").to_pylist(), table.column("episode").to_pylist()))
        keep = [k for k in range(len(keys)) if k == 0 or keys[k] != keys[k - 1]]  # a chunk stored twice
        return table.take(keep)
