"""Campaigns: specs validated like scenarios, seeding per episode, rows independent of the workers,
resume after SIGKILL, a spec bound to its folder, the report and the replay."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_sim.cli import main
from auv_sim.experiments import campaign as C, campaign_run as R, campaign_store as S

SPEC = """[campaign]
name = "small"
scenario = "pid-step"
episodes = {episodes}
seed = 3
duration_s = 14.0
[vary]
"plant.scale.hydrodynamic" = {{ uniform = [0.7, 1.3] }}
"plant.fin_time_constant_s" = {{ normal = [0.1, 0.02], bounds = [0.05, 0.2] }}
"disturbance.sine_where" = {{ choice = ["fin", "pitch-moment"] }}
[grid]
scenario = ["pid-step", "lqr-step"]
"""


def spec(tmp_path: Path, episodes: int = 4, text: str | None = None) -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(text if text is not None else SPEC.format(episodes=episodes))
    return p


def rows(folder: Path) -> list[dict]:
    """The stored rows without wall time, NaN as a string (NaN != NaN would fail equal rows)."""
    table = S.Store(folder).table()
    return [{k: ("nan" if isinstance(v, float) and v != v else v) for k, v in r.items() if k != "wall_s"}
            for r in table.to_pylist()]


@pytest.mark.parametrize("edit, match", [
    (("episodes = 4", "episodes = 0"), r"\[campaign\] episodes must be an integer >= 1, got 0"),
    (("seed = 3", "seed = true"), r"\[campaign\] seed must be an integer >= 0, got True"),
    (('name = "small"', 'name = "../x"'), r"\[campaign\] name must be a plain name"),
    (("uniform = [0.7, 1.3]", "uniform = [1.3, 0.7]"), r"uniform must be \[low, high\] with low < high"),
    (("normal = [0.1, 0.02]", "normal = [0.1, -0.02]"), r"normal must be \[mean, sd\] with sd > 0"),
    (("{ uniform = [0.7, 1.3] }", "{ gaussian = [1, 2] }"), r"must be a table with one of uniform, normal, choice"),
    (('"plant.scale.hydrodynamic"', '"plant.scale.hydro"'), r"\[vary\] plant.scale.hydro = 0.7 \(low end\), base scenario pid-step: .* unknown coefficient group 'hydro'"),
    (('"plant.fin_time_constant_s"', '"plant.fin_lag"'), r"\[plant\] unknown key\(s\) fin_lag"),
    (('scenario = ["pid-step", "lqr-step"]', 'scenario = ["pid-step", "nope"]'), r"unknown scenario 'nope'"),
    (("[grid]", "[grids]"), r"unknown table\(s\) grids"),
])
def test_bad_specs_are_refused_by_name(tmp_path, capsys, edit, match):
    import re

    p = spec(tmp_path, text=SPEC.format(episodes=4).replace(*edit))
    assert main(["campaign", "run", str(p), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and re.search(match, err) and str(p) in err, err
    assert not (tmp_path / "out").exists()


def test_draws_come_from_each_episodes_seed_sequence(tmp_path):
    c = C.load_campaign(spec(tmp_path, 50))
    a, b = c.draws(7), c.draws(7)
    assert a == b and c.draws(8) != a
    h = [c.draws(i)[0]["plant.scale.hydrodynamic"] for i in range(50)]
    assert 0.7 <= min(h) and max(h) <= 1.3 and len(set(h)) == 50
    lag = [c.draws(i)[0]["plant.fin_time_constant_s"] for i in range(50)]
    assert 0.05 <= min(lag) and max(lag) <= 0.2
    sc, _ = c.episode_scenario(7, {"scenario": "lqr-step"})
    assert sc.controller.name == "lqr" and sc.duration_s == 14.0 and sc.seed == c.draws(7)[1]


def test_rows_do_not_depend_on_workers_or_chunks(tmp_path):
    c = C.load_campaign(spec(tmp_path, 4))
    R.run_campaign(c, tmp_path / "one", workers=1, chunk=3, progress=False)
    R.run_campaign(c, tmp_path / "two", workers=2, chunk=1, progress=False)
    a, b = rows(tmp_path / "one"), rows(tmp_path / "two")
    assert len(a) == 8 and a == b
    assert {r["status"] for r in a} <= set(C.STATUSES) and {r["controller"] for r in a} == {"pid", "lqr"}
    assert all(r["vary.plant.scale.hydrodynamic"] is not None for r in a)


def test_a_different_spec_is_refused_in_the_same_folder(tmp_path, capsys):
    p = spec(tmp_path, 2)
    assert main(["campaign", "run", str(p), "--out", str(tmp_path / "out")]) == 0
    p.write_text(SPEC.format(episodes=3))
    assert main(["campaign", "run", str(p), "--out", str(tmp_path / "out")]) == 2
    assert "with another spec" in capsys.readouterr().err


def test_resume_after_sigkill_ends_with_the_rows_of_an_uninterrupted_run(tmp_path):
    p = spec(tmp_path, 12)
    full = tmp_path / "full"
    R.run_campaign(C.load_campaign(p), full, workers=1, chunk=2, progress=False)
    cut = tmp_path / "cut"
    env = {**os.environ, "MUJOCO_GL": "disable"}
    code = (f"from auv_sim.experiments import campaign as C, campaign_run as R; "
            f"R.run_campaign(C.load_campaign({str(p)!r}), {str(cut)!r}, workers=1, chunk=2, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", code], env=env, cwd=tmp_path)
    deadline = time.monotonic() + 120
    while len(list((cut / "parts").glob("*.parquet")) if (cut / "parts").exists() else []) < 2:
        assert time.monotonic() < deadline and proc.poll() is None
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    stored = len(S.Store(cut).done())
    assert 0 < stored < 24 and not list(cut.rglob("*.part"))
    R.run_campaign(C.load_campaign(p), cut, workers=2, chunk=3, progress=False)
    assert rows(cut) == rows(full)


def test_report_and_replay(tmp_path, capsys):
    p = spec(tmp_path, 3)
    out = tmp_path / "out"
    assert main(["campaign", "run", str(p), "--out", str(out)]) == 0
    assert main(["campaign", "report", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert "## Per controller" in text and "| pid [pid-step] | 3 |" in text and "## By plant.scale.hydrodynamic" in text
    assert f"auv-sim campaign replay {out} " in text and (out / "ecdf-settling.png").stat().st_size > 1000
    assert (out / "scatter-settling-plant_scale_hydrodynamic.png").stat().st_size > 1000
    assert "scatter-settling-plant_fin_time_constant_s.png" in text
    capsys.readouterr()
    assert main(["campaign", "replay", str(out), "2", "--grid", "1"]) == 0
    assert (out / "replays" / "small-2-grid1.rrd").stat().st_size > 10_000
    assert main(["campaign", "replay", str(out), "9"]) == 2


def test_ray_backend_gives_the_rows_of_the_local_one(tmp_path):
    """On a real local Ray instance (CI installs the ray extra), not a mock."""
    pytest.importorskip("ray", reason="the ray extra is not installed (CI installs it)")
    c = C.load_campaign(spec(tmp_path, 3))
    R.run_campaign(c, tmp_path / "local", workers=1, progress=False)
    R.run_campaign(c, tmp_path / "ray", workers=2, chunk=2, progress=False, backend="ray")
    assert rows(tmp_path / "ray") == rows(tmp_path / "local")
