"""A campaign's results folder: its spec and digest, and the rows as Parquet parts that a rerun resumes.

Contracts (docs/robustness.md): ``campaign.json`` holds the digest of everything a row depends on
(:attr:`Campaign.inputs`); a resume with other inputs is refused unless no part is stored yet. A
damaged part is moved to ``parts/damaged/`` with one line on stderr, and its episodes run again on
resume; rows that do not fit the spec are skipped, named, and never reported. A damaged
``campaign.json`` or ``spec.toml``, or a ``spec.toml`` edited after the run, is a
:class:`CampaignError` (exit 2) naming the file.
"""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

from ..common.atomic import atomic_path, output_folder, write_text
from ..common.tomldata import read_named
from ..common.version import VERSION
from .campaign import STATUSES, Campaign, CampaignError, parse

KEY_COLUMNS = ("grid", "episode", "seed", "controller", "status")
TEXT_COLUMNS = ("controller", "status", "message")
ROW_STATUSES = (*STATUSES, "broached")


def warn(message: str) -> None:
    print(f"auv-sim: warning: {message}", file=sys.stderr)


class Store:
    """A campaign's folder: the spec and its digest, and the results as Parquet parts written
    atomically as chunks finish (a rerun skips every episode already in a part)."""

    def __init__(self, folder: Path, campaign: Campaign | None = None, *, echo: bool = True):
        self.folder = Path(folder)
        self.echo = echo  # print each problem on stderr as found (False: the caller says them)
        self.parts = self.folder / "parts"
        self.problems: list[str] = []  # damaged parts and skipped rows, one line each, as found
        self.changed: list[str] = []   # inputs changed since the rows were run (set by campaign())
        self._campaign = campaign
        if campaign is not None:
            self._bind(campaign)

    def _part_files(self) -> list[Path]:
        return sorted(self.parts.glob("part-*.parquet")) if self.parts.is_dir() else []

    def _bind(self, campaign: Campaign) -> None:
        output_folder(self.folder, "--out")
        meta_path, spec_path = self.folder / "campaign.json", self.folder / "spec.toml"
        old = self._meta() if meta_path.exists() else None
        if old is not None and old["digest"] != campaign.digest and self._part_files():
            changed = _changed(old.get("inputs"), campaign.inputs)
            raise CampaignError(f"--out {self.folder}: holds campaign {old.get('name')!r} with another spec or "
                                f"inputs (changed: {', '.join(changed) or 'digest'}; digest {old['digest']}, this "
                                f"one {campaign.digest}); use another folder")
        # a folder with no rows yet (a refused or interrupted first run) is bound to this spec
        if old is None or old["digest"] != campaign.digest or _text(spec_path) != campaign.text:
            if old is not None and old["digest"] == campaign.digest:
                warn(f"{spec_path}: damaged or edited since the campaign ran; restored from {campaign.path}")
            write_text(spec_path, campaign.text)
            write_text(meta_path, json.dumps({"name": campaign.name, "digest": campaign.digest, "version": VERSION,
                                              "spec": str(campaign.path), "workdir": str(campaign.workdir),
                                              "inputs": campaign.inputs}, indent=2))
        self.parts.mkdir(exist_ok=True)

    def _meta(self) -> dict:
        path = self.folder / "campaign.json"
        try:
            meta = json.loads(path.read_bytes().decode("utf-8"))
        except FileNotFoundError:
            raise CampaignError(f"{self.folder}: no campaign here (campaign.json missing)") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise CampaignError(f"{path}: damaged ({e}); the rows here cannot be tied to a spec") from None
        if not isinstance(meta, dict) or not isinstance(meta.get("digest"), str):
            raise CampaignError(f"{path}: damaged (no digest); the rows here cannot be tied to a spec")
        return meta

    def campaign(self) -> Campaign:
        """The folder's campaign from its ``spec.toml``, checked against ``campaign.json``; sets
        :attr:`changed` to the inputs (base scenarios, coefficient sets, weights, version) that
        differ from those the rows were run with."""
        spec = self.folder / "spec.toml"
        if not spec.exists():
            raise CampaignError(f"{self.folder}: no campaign here (spec.toml missing)")
        meta = self._meta()
        doc, _ = read_named(spec, self.folder, "campaign spec", CampaignError)
        workdir = meta.get("workdir")  # where the run was started: its relative plug-in files (since 0.7.0)
        c = parse(doc, spec, spec.read_text(encoding="utf-8"), Path(workdir) if isinstance(workdir, str) else None)
        stored = meta.get("inputs")
        if not isinstance(stored, dict):  # a store of auv-sim 0.3.0: its rows cannot be tied to inputs
            self.changed = [f"the inputs, unrecorded by auv-sim {meta.get('version', '?')}"]
            self._campaign = c
            return c
        if stored.get("spec") != c.spec_digest:
            raise CampaignError(f"{spec}: edited after the campaign ran (digest {c.spec_digest}, campaign.json's "
                                f"{stored.get('spec')}); restore it, or run the edited spec into another folder")
        self.changed = _changed(stored, c.inputs)
        self._campaign = c
        return c

    def done(self) -> set[tuple[int, int]]:
        table = self.table()
        if table is None:
            return set()
        return set(zip(table.column("grid").to_pylist(), table.column("episode").to_pylist()))

    def write_part(self, rows: list[dict]) -> None:
        """Store a chunk's rows as one part. Its columns are every key of every row: a run that stopped
        early has no step metrics, and a schema taken from such a first row would drop them for all."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        columns = list(dict.fromkeys(k for r in rows for k in r))
        first = min((r["grid"], r["episode"]) for r in rows)
        with atomic_path(self.parts / f"part-{first[0]:03d}-{first[1]:07d}-{os.getpid()}-{len(rows)}.parquet") as tmp:
            pq.write_table(pa.Table.from_pylist([{k: r.get(k) for k in columns} for r in rows]), tmp)

    def table(self):
        """Every valid stored row, one per (grid, episode), sorted; None before the first part.
        Damaged parts are moved aside and rows that do not fit the spec skipped, each named on
        stderr and in :attr:`problems`."""
        import pyarrow as pa

        campaign = self._campaign if self._campaign is not None else self.campaign()
        tables, names = [], []
        for f in self._part_files():
            t = self._read_part(f, campaign)
            if t is not None and t.num_rows:
                tables.append(t.append_column(_PART, pa.array([len(names)] * t.num_rows, type=pa.int32())))
                names.append(f.name)
        if not tables:
            return None
        table = pa.concat_tables(tables, promote_options="permissive")
        table = table.sort_by([("grid", "ascending"), ("episode", "ascending"), (_PART, "ascending")])
        keys = list(zip(table.column("grid").to_pylist(), table.column("episode").to_pylist()))
        keep, drop = [], set()
        for k in range(len(keys)):
            if k and keys[k] == keys[k - 1]:  # a chunk stored twice (concurrent runs): the same row, unless damaged
                a, b = (_comparable(r) for r in table.slice(k - 1, 2).to_pylist())
                if a != b:
                    drop.add(keys[k])
                    self._problem(f"grid point {keys[k][0]} episode {keys[k][1]} is stored twice and the rows disagree "
                                  f"({names[table.column(_PART)[k - 1].as_py()]}, "
                                  f"{names[table.column(_PART)[k].as_py()]}); skipped, it runs again on resume")
            else:
                keep.append(k)
        keep = [k for k in keep if keys[k] not in drop]
        table = table.take(pa.array(keep, type=pa.int64()))
        return table.drop_columns([_PART])

    def _problem(self, message: str) -> None:
        self.problems.append(message)
        if self.echo:
            warn(message)

    def _read_part(self, f: Path, campaign: Campaign):
        """A part's valid rows, or None when the part is damaged (then moved to parts/damaged/)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            t = pq.read_table(f)
            reason = _schema_problem(t, campaign)
        except Exception as e:  # noqa: BLE001 - whatever pyarrow raises, the file is not a part of ours
            reason = f"not a readable Parquet file ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
        if reason:
            damaged = self.parts / "damaged"
            try:
                damaged.mkdir(exist_ok=True)
                os.replace(f, damaged / f.name)
                moved = f"moved to {damaged}/"
            except OSError as e:
                moved = f"could not be moved aside ({e.strerror or e})"
            self._problem(f"{f}: damaged part, {reason}; {moved}, its episodes run again on resume")
            return None
        bad = _bad_rows(t, campaign)
        if bad:
            for why, rows in bad.items():
                self._problem(f"{f}: skipped {len(rows)} row(s) with {why} (row {rows[0]}"
                              + (f" and {len(rows) - 1} more" if len(rows) > 1 else "") + ")")
            drop = {r for rows in bad.values() for r in rows}
            t = t.take(pa.array([k for k in range(t.num_rows) if k not in drop], type=pa.int64()))
        return t


_PART = "__part"  # which part a row came from, while reading


def _comparable(row: dict) -> dict:
    """A row as compared between two copies: without its wall time and part, NaN equal to NaN."""
    return {k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items() if k not in ("wall_s", _PART)}


def _text(path: Path) -> str | None:
    try:
        return path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None


def _changed(old, new: dict) -> list[str]:
    """Labels of the inputs whose digests differ (all of them when the old ones are unknown)."""
    if not isinstance(old, dict):
        return sorted(new)
    return sorted(k for k in set(old) | set(new) if old.get(k) != new.get(k))


def _schema_problem(t, campaign: Campaign) -> str:
    """Why a part's columns cannot be the rows of this campaign ('' when they can)."""
    import pyarrow as pa

    need = [*KEY_COLUMNS, *(f"vary.{k}" for k in campaign.vary), *(f"grid.{k}" for k in campaign.grid)]
    missing = [c for c in need if c not in t.column_names]
    if missing:
        return f"column(s) {', '.join(missing)} missing"
    for name in t.column_names:
        typ = t.schema.field(name).type
        if name in ("grid", "episode", "seed"):
            ok = pa.types.is_integer(typ)
        elif name in TEXT_COLUMNS:
            ok = pa.types.is_string(typ) or pa.types.is_large_string(typ) or pa.types.is_null(typ)
        elif name.startswith(("vary.", "grid.")):
            ok = True  # a drawn or grid value: a number, or text for a choice
        else:  # a metric
            ok = pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_null(typ)
        if not ok:
            return f"column {name} holds {typ}, not what a row holds there"
    return ""


def _unused_fault_draw(column: str, v: float) -> bool:
    """A fault draw the episode's fault did not take is stored as NaN (experiments/campaign_faults.py)."""
    return column.startswith("vary.faults.") and math.isnan(v)


def _bad_rows(t, campaign: Campaign) -> dict[str, list[int]]:
    """Rows that do not fit the spec, by reason: grid point or episode outside it, an unknown
    status, or a missing (null) grid, episode, status, controller or drawn value."""
    n_grid = len(campaign.grid_points())
    bad: dict[str, list[int]] = {}
    cols = {c: t.column(c).to_pylist() for c in (*KEY_COLUMNS, *(f"vary.{k}" for k in campaign.vary))}
    for k in range(t.num_rows):
        g, e, status = cols["grid"][k], cols["episode"][k], cols["status"][k]
        nulls = [c for c in cols if cols[c][k] is None or (isinstance(cols[c][k], float) and not math.isfinite(cols[c][k])
                                                            and not _unused_fault_draw(c, cols[c][k]))]
        if nulls:
            why = f"no value in {', '.join(nulls)}"
        elif not 0 <= g < n_grid:
            why = f"grid point outside 0..{n_grid - 1}"
        elif not 0 <= e < campaign.episodes:
            why = f"episode outside 0..{campaign.episodes - 1}"
        elif status not in ROW_STATUSES:
            why = f"status not one of {', '.join(ROW_STATUSES)}"
        else:
            continue
        bad.setdefault(why, []).append(k)
    return bad
