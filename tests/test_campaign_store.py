"""Campaign specs, stores, report and replay against hostile input (issue 15, hard cases 4, 5, 7, 9,
14, 15): the space of draws validated before any file is written, a digest over everything a row
depends on, damaged parts moved aside and redone, bad rows skipped and named, replay checked."""

import json
import re
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from auv_sim.cli import main
from auv_sim.experiments import campaign as C
from auv_sim.experiments import campaign_store as S
from auv_sim.experiments.scenario import SCENARIO_DIR

SPEC = """[campaign]
name = "store"
scenario = "pid-step"
episodes = 4
seed = 1
duration_s = 14.0
[vary]
"plant.scale.hydrodynamic" = { uniform = [0.8, 1.2] }
[grid]
scenario = ["pid-step", "lqr-step"]
"""


def write_spec(tmp_path: Path, text: str = SPEC) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text)
    return p


def fake_rows(c: C.Campaign, cells) -> list[dict]:
    """Rows shaped as the runner writes them (without running): for store and report tests."""
    points = c.grid_points()
    out = []
    for g, e in cells:
        values, seed = c.draws(e)
        out.append({"grid": g, "episode": e, "seed": seed, **{f"grid.{k}": v for k, v in points[g].items()},
                    **{f"vary.{k}": v for k, v in values.items()}, "controller": ["pid", "lqr"][g],
                    "status": "ok", "message": "", "settling_time_s": 10.0 + e, "overshoot_pct": 1.0,
                    "rms_cmd_error_m": 0.5, "peak_fin_deg": 3.0, "fin_reversals_per_s": 0.1, "simulated_s": 14.0})
    return out


def fake_store(tmp_path: Path, text: str = SPEC) -> tuple[C.Campaign, Path]:
    c = C.load_campaign(write_spec(tmp_path, text))
    out = tmp_path / "out"
    store = S.Store(out, c)
    for g in range(2):
        store.write_part(fake_rows(c, [(g, e) for e in range(4)]))
    return c, out


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


# --- hard case 7 and 15: the space of draws, refused before any file is written -----------------

@pytest.mark.parametrize("vary, match", [
    ('"plant.fin_time_constant_s" = { uniform = [0.05, 0.2] }\n"envelope.max_pitch_deg" = { uniform = [30, 95] }',
     r"\[vary\] envelope.max_pitch_deg = 95.0 \(high end\), base scenario pid-step: .*max_pitch_deg must be <= 90"),
    ('"plant.fin_time_constant_s" = { normal = [0.1, 0.05], bounds = [-0.1, 0.2] }',
     r"\[vary\] plant.fin_time_constant_s = -0.1 \(low bound\).*must be >= 0"),
    ('"plant.fin_time_constant_s" = { normal = [0.1, 0.02] }',
     r"\[vary\] plant.fin_time_constant_s = -0.1.* \(mean - 10 sd \(no bounds\)\).*must be >= 0"),
    ('"disturbance.sine_where" = { choice = ["fin", "nowhere"] }',
     r"\[vary\] disturbance.sine_where = 'nowhere' \(choice 1\).*sine_where 'nowhere' unknown"),
    ('"plant.fin_time_constant_s" = { uniform = [-1e308, 1e308] }', r"uniform \[-1e\+308, 1e\+308\] is wider than"),
    ('"plant.fin_time_constant_s" = { normal = [0.1, 0.01], bounds = [0.2, 0.3] }',
     r"bounds \[0.2, 0.3\] hold .* of normal \[0.1, 0.01\]'s mass, less than 0.001"),
    ('"controller.settings.rate_hz" = { uniform = [10.0, 1e4] }', r"\[vary\] controller.settings.rate_hz = 10000"),
    ('"scenario.seed" = { uniform = [0, 10] }', r"\[vary\] scenario.seed = 0.0 \(low end\).*must be a non-negative integer"),
])
def test_every_draw_is_validated_and_the_vary_key_named(tmp_path, capsys, vary, match):
    p = write_spec(tmp_path, SPEC.replace('"plant.scale.hydrodynamic" = { uniform = [0.8, 1.2] }', vary))
    assert main(["campaign", "run", str(p), "--out", str(tmp_path / "out")]) == 2
    line = one_line(capsys.readouterr().err)
    assert re.search(match, line) and str(p) in line, line
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("grid, match", [
    ("scenario = [5]", r"\[grid\] scenario values must be scenario names or paths, got 5"),
    ('"command.size_m" = [1.0, 2.0, 1.0]', r"\[grid\] command.size_m lists 1.0 more than once"),
    ('"envelope.max_pitch_deg" = [30, 120]', r"\[grid\] envelope.max_pitch_deg = 120 \(value 1\), base scenario"),
])
def test_every_grid_value_is_validated(tmp_path, capsys, grid, match):
    p = write_spec(tmp_path, SPEC.replace('scenario = ["pid-step", "lqr-step"]', grid))
    assert main(["campaign", "run", str(p), "--out", str(tmp_path / "out")]) == 2
    assert re.search(match, one_line(capsys.readouterr().err))


def test_size_bounds_count_runs_and_grid_points_and_checks_are_per_distinct_value(tmp_path, monkeypatch):
    base = SPEC.replace('scenario = ["pid-step", "lqr-step"]', "")
    big = base.replace("episodes = 4", "episodes = 600000") + 'scenario = ["pid-step", "lqr-step"]\n'
    with pytest.raises(C.CampaignError, match=r"600000 x 2 grid points = 1,200,000 runs, more than the 1,000,000"):
        C.load_campaign(write_spec(tmp_path, big))
    wide = base + '"command.size_m" = [{}]\n"plant.fin_time_constant_s" = [{}]\n'.format(
        ", ".join(str(1 + i / 100) for i in range(400)), ", ".join(str(0.05 + i / 1000) for i in range(100)))
    with pytest.raises(C.CampaignError, match=r"\[grid\] has 40,000 grid points, more than the 10,000"):
        C.load_campaign(write_spec(tmp_path, wide))
    builds = []
    real = C.load
    monkeypatch.setattr(C, "load", lambda name: builds.append(name) or real(name))
    ok = base + '"command.size_m" = [{}]\n"plant.fin_time_constant_s" = [{}]\n'.format(
        ", ".join(str(1 + i / 100) for i in range(100)), ", ".join(str(0.05 + i / 1000) for i in range(50)))
    c = C.load_campaign(write_spec(tmp_path, ok))
    assert len(c.grid_points()) == 5000 and len(builds) < 200  # distinct values, not the 5000 points


def test_a_bounded_normal_is_sampled_as_the_truncated_normal(tmp_path):
    spec = SPEC.replace('{ uniform = [0.8, 1.2] }', '{ normal = [1.0, 0.1], bounds = [1.0, 2.0] }')
    c = C.load_campaign(write_spec(tmp_path, spec.replace("episodes = 4", "episodes = 4000")))
    v = [c.draws(i)[0]["plant.scale.hydrodynamic"] for i in range(4000)]
    assert min(v) >= 1.0 and max(v) <= 2.0
    mean = sum(v) / len(v)  # half-normal: 1 + 0.1 sqrt(2 / pi) = 1.0798; 4000 draws: sd of the mean 0.001
    assert abs(mean - 1.0798) < 0.005 and sum(x == 1.0 for x in v) == 0


def test_a_folder_left_empty_by_a_refused_run_takes_the_fixed_spec(tmp_path):
    p = write_spec(tmp_path)
    out = tmp_path / "out"
    S.Store(out, C.load_campaign(p))  # bound, nothing stored (a run refused or stopped before its first part)
    p.write_text(SPEC.replace("[0.8, 1.2]", "[0.9, 1.1]"))
    fixed = C.load_campaign(p)
    S.Store(out, fixed)
    assert json.loads((out / "campaign.json").read_text())["digest"] == fixed.digest
    assert "[0.9, 1.1]" in (out / "spec.toml").read_text()


# --- hard case 4: the digest covers what a row depends on; spec.toml checked ---------------------

def test_an_edited_base_scenario_is_noticed_by_resume_and_replay(tmp_path, capsys):
    base = tmp_path / "mybase.toml"
    shutil.copy(SCENARIO_DIR / "pid-step.toml", base)
    c, out = fake_store(tmp_path, SPEC.replace('scenario = "pid-step"', f'scenario = "{base}"')
                        .replace('scenario = ["pid-step", "lqr-step"]', f'scenario = ["{base}", "nn-mrac-step"]'))
    assert f"base scenario {base}" in c.inputs and "coefficient set prestero-appb" in c.inputs
    assert any(k.startswith("weights nn_mrac-") and v != "missing" for k, v in c.inputs.items()), c.inputs
    base.write_text(base.read_text().replace("size_m = 2.0", "size_m = 3.0", 1))
    with pytest.raises(C.CampaignError, match=rf"with another spec or inputs \(changed: base scenario {base};"):
        S.Store(out, C.load_campaign(tmp_path / "spec.toml"))
    capsys.readouterr()
    assert main(["campaign", "replay", str(out), "1"]) == 2
    assert f"base scenario {base} changed since the campaign ran" in one_line(capsys.readouterr().err)
    assert main(["campaign", "report", str(out)]) == 0
    assert f"Note: base scenario {base} changed" in (out / "report.md").read_text()


def test_an_edited_spec_toml_in_the_folder_is_refused(tmp_path, capsys):
    _, out = fake_store(tmp_path)
    (out / "spec.toml").write_text(SPEC.replace("[0.8, 1.2]", "[0.5, 1.5]"))
    for action in (["report", str(out)], ["replay", str(out), "0"]):
        assert main(["campaign", *action]) == 2
        assert re.search(r"spec.toml: edited after the campaign ran", one_line(capsys.readouterr().err))


def test_replay_checks_the_stored_row(tmp_path, capsys):
    p = write_spec(tmp_path, SPEC.replace("episodes = 4", "episodes = 2"))
    out = tmp_path / "out"
    assert main(["campaign", "run", str(p), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["campaign", "replay", str(out), "1", "--grid", "1"]) == 0
    assert "matches the stored row" in capsys.readouterr().out
    part = next(f for f in sorted((out / "parts").glob("*.parquet")) if 1 in pq.read_table(f).column("grid").to_pylist())
    rows = pq.read_table(part).to_pylist()
    for r in rows:
        r["overshoot_pct"] = 99.0
    pq.write_table(pa.Table.from_pylist(rows), part)
    assert main(["campaign", "replay", str(out), "1", "--grid", "1"]) == 1
    assert "differs from its stored row: overshoot_pct stored 99.0, replayed" in one_line(capsys.readouterr().err)


# --- hard case 5: a damaged store ----------------------------------------------------------------

def test_damaged_parts_are_named_moved_aside_and_skipped(tmp_path, capsys):
    c, out = fake_store(tmp_path)
    parts = sorted((out / "parts").glob("*.parquet"))
    parts[0].write_bytes(parts[0].read_bytes()[:100])  # truncated
    (out / "parts" / "part-000-0000009-1-1.parquet").write_bytes(b"")  # empty
    (out / "parts" / "part-000-0000010-1-1.parquet").write_text("not parquet")
    bad = fake_rows(c, [(0, 0)])
    bad[0]["settling_time_s"] = "slow"
    pq.write_table(pa.Table.from_pylist(bad), out / "parts" / "part-000-0000011-1-1.parquet")  # a text metric
    gone = fake_rows(c, [(0, 1)])
    del gone[0]["status"]
    pq.write_table(pa.Table.from_pylist(gone), out / "parts" / "part-000-0000012-1-1.parquet")  # a column missing
    capsys.readouterr()
    store = S.Store(out)
    assert store.done() == {(1, e) for e in range(4)}
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 5 and all("damaged part" in line and "run again on resume" in line for line in err), err
    assert any("column settling_time_s holds string" in line for line in err)
    assert any("column(s) status missing" in line for line in err)
    assert len(list((out / "parts" / "damaged").iterdir())) == 5
    assert main(["campaign", "report", str(out)]) == 0  # what is left is reported


def test_resume_redoes_the_episodes_of_a_damaged_part(tmp_path, capsys):
    p = write_spec(tmp_path, SPEC.replace("episodes = 4", "episodes = 2"))
    out = tmp_path / "out"
    assert main(["campaign", "run", str(p), "--out", str(out)]) == 0
    part = min((out / "parts").glob("*.parquet"))
    part.write_bytes(part.read_bytes()[:50])
    capsys.readouterr()
    assert main(["campaign", "run", str(p), "--out", str(out)]) == 0
    assert "damaged part" in capsys.readouterr().err
    assert S.Store(out).done() == {(g, e) for g in range(2) for e in range(2)}


@pytest.mark.parametrize("name, content", [("campaign.json", "{ not json"), ("campaign.json", '["a"]'),
                                           ("spec.toml", "[campaign\nname="), ("spec.toml", b"\xff\xfe")])
def test_a_corrupt_campaign_json_or_spec_is_one_line_naming_it(tmp_path, capsys, name, content):
    _, out = fake_store(tmp_path)
    (out / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    capsys.readouterr()
    for action in (["report", str(out)], ["replay", str(out), "0"]):
        assert main(["campaign", *action]) == 2
        assert str(out / name) in one_line(capsys.readouterr().err)


# --- hard case 14: rows that do not fit the spec; the report's header and worst episodes ----------

def test_rows_outside_the_spec_are_skipped_and_named(tmp_path, capsys):
    c, out = fake_store(tmp_path)
    rows = fake_rows(c, [(0, 3), (0, 3), (1, 3)])
    rows[0]["episode"], rows[1]["grid"] = 9, 7       # outside the spec
    rows[2]["vary.plant.scale.hydrodynamic"] = None  # a drawn value missing
    extra = fake_rows(c, [(0, 2)])
    extra[0]["status"] = "great"
    pq.write_table(pa.Table.from_pylist(rows + extra), out / "parts" / "part-000-0000090-1-4.parquet")
    capsys.readouterr()
    assert main(["campaign", "report", str(out)]) == 0
    err = capsys.readouterr().err
    for why in ("episode outside 0..3", "grid point outside 0..1", "no value in vary.plant.scale.hydrodynamic",
                "status not one of"):
        assert why in err
    text = (out / "report.md").read_text()
    assert "## Skipped" in text and f"replay {out} 9 " not in text and "--grid 7" not in text


def test_report_header_names_the_grid_and_lists_the_worst_of_each_controller(tmp_path, capsys):
    _, out = fake_store(tmp_path)
    assert main(["campaign", "report", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "4 episodes x 2 grid points (scenario = pid-step, lqr-step) = 8 runs" in text and "8 stored (all)" in text
    worst = text.split("## Worst episodes")[1].split("![]")[0]
    assert "| pid [pid-step] | 3 |" in worst and "| lqr [lqr-step] | 3 |" in worst  # settle 13 s: each one's worst


@pytest.mark.parametrize("table, line, match", [
    ("vary", '"disturbance.sine_where" = { choice = ["fin", 1] }', r"choice mixes numbers and text"),
    ("grid", '"plant.heading_hold" = [true, 1]', r"\[grid\] plant.heading_hold mixes numbers and true/false"),
    ("vary", '"plant.fin_time_constant_s" = { normal = [0.1, 1e308] }', r"reaches beyond what a float can hold"),
])
def test_values_a_column_cannot_hold_are_refused(tmp_path, table, line, match):
    text = SPEC + line + "\n" if table == "grid" else SPEC.replace("[grid]", line + "\n[grid]")
    with pytest.raises(C.CampaignError, match=match):
        C.load_campaign(write_spec(tmp_path, text))


def test_a_store_without_recorded_inputs_reports_but_does_not_replay(tmp_path, capsys):
    _, out = fake_store(tmp_path)
    meta = json.loads((out / "campaign.json").read_text())
    del meta["inputs"]
    (out / "campaign.json").write_text(json.dumps(meta))
    assert main(["campaign", "replay", str(out), "0"]) == 2
    assert "the inputs, unrecorded by auv-sim" in one_line(capsys.readouterr().err)
    assert main(["campaign", "report", str(out)]) == 0


def test_a_duplicate_row_that_disagrees_is_skipped_and_named(tmp_path, capsys):
    c, out = fake_store(tmp_path)
    row = fake_rows(c, [(1, 2)])
    row[0]["settling_time_s"] = 123.0
    pq.write_table(pa.Table.from_pylist(row), out / "parts" / "part-001-0000002-1-1.parquet")
    same = fake_rows(c, [(1, 3)])  # a chunk stored twice by concurrent runs: the same row, kept
    pq.write_table(pa.Table.from_pylist(same), out / "parts" / "part-001-0000003-1-1.parquet")
    capsys.readouterr()
    store = S.Store(out)
    assert store.done() == {(0, e) for e in range(4)} | {(1, 0), (1, 1), (1, 3)}
    line = one_line(capsys.readouterr().err)
    assert "grid point 1 episode 2 is stored twice and the rows disagree" in line and "part-001-0000002-1-1" in line


def test_a_report_with_nothing_left_is_one_line_naming_the_damaged_part(tmp_path, capsys):
    c = C.load_campaign(write_spec(tmp_path))
    out = tmp_path / "out"
    S.Store(out, c).write_part(fake_rows(c, [(0, 0)]))
    part = next((out / "parts").glob("*.parquet"))
    part.write_bytes(b"")
    assert main(["campaign", "report", str(out)]) == 2
    line = one_line(capsys.readouterr().err)
    assert "no results left, skipped:" in line and part.name in line


def test_a_resume_restores_a_damaged_spec_toml_and_says_so(tmp_path, capsys):
    c, out = fake_store(tmp_path)
    (out / "spec.toml").write_text("[campaign\n")
    S.Store(out, c)
    assert f"{out / 'spec.toml'}: damaged or edited since the campaign ran; restored" in one_line(capsys.readouterr().err)
    assert (out / "spec.toml").read_text() == SPEC


def test_a_part_keeps_the_metrics_of_every_row_when_its_first_run_stopped_early(tmp_path):
    """A diverged run has no step metrics; first in its chunk, it must not drop them for the rest."""
    c = C.load_campaign(write_spec(tmp_path))
    rows = fake_rows(c, [(0, e) for e in range(4)])
    for k in ("settling_time_s", "overshoot_pct", "rms_cmd_error_m", "peak_fin_deg"):
        del rows[0][k]
    rows[0].update(status="diverged", message="diverged at 3 s")
    store = S.Store(tmp_path / "out", c)
    store.write_part(rows)
    table = store.table()
    assert table.column("settling_time_s").to_pylist() == [None, 11.0, 12.0, 13.0]
    assert table.column("status").to_pylist() == ["diverged", "ok", "ok", "ok"]
