"""`auv-sim check` (issue 18): files and folders of scenarios and campaigns, JUnit XML a standard
parser reads (one test case per run or grid point and requirement, the measured value in the failure
message), a Markdown summary, exit 0/1/2, and an interrupt that keeps what finished."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from auv_sim.cli import main
from auv_sim.experiments.scenario import SCENARIO_DIR

LQR = (SCENARIO_DIR / "lqr-step.toml").read_text().split("[requirements]")[0]


def scenario(folder: Path, name: str, requirements: str, controller: str = "lqr") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    text = LQR.replace('name = "lqr-step"', f'name = "{name}"').replace('name = "lqr"', f'name = "{controller}"')
    path = folder / f"{name}.toml"
    path.write_text(text.replace("duration_s = 40.0", "duration_s = 25.0") + "\n[requirements]\n" + requirements)
    return path


CAMPAIGN = """[campaign]
name = "tiny"
scenario = "lqr-step"
episodes = 2
duration_s = 25.0

[vary]
"plant.scale.hydrodynamic" = { uniform = [0.95, 1.05] }

[requirements]
failure_rate = { max = 0.0 }
# LQR settles in 7.8-10.4 s over +-5 % (a peak crossing the 2 % band moves it by 2 s): the bound is not the test
"settling_time_s.p95" = { max = 12.0 }
"""


@pytest.fixture
def suite_folder(tmp_path) -> Path:
    """A folder of two scenarios (one missing its overshoot bound), a campaign, and a TOML that is neither."""
    folder = tmp_path / "checks"
    scenario(folder, "good", "settling_time_s = { max = 9.0 }\n")
    scenario(folder / "sub", "bad", "settling_time_s = { max = 9.0 }\novershoot_pct = { max = 1.0 }\n")
    (folder / "campaign.toml").write_text(CAMPAIGN)
    (folder / "pyproject.toml").write_text('[project]\nname = "x"\n')
    return folder


def test_a_folder_is_checked_into_junit_and_a_summary(suite_folder, tmp_path, capsys):
    junit, summary = tmp_path / "out" / "junit.xml", tmp_path / "out" / "summary.md"
    rc = main(["check", str(suite_folder), "--junit", str(junit), "--summary", str(summary),
               "--out", str(tmp_path / "runs")])
    assert rc == 1
    out = capsys.readouterr().out
    assert "check: 3 checked, 2 passed, 1 failed" in out
    assert f"FAILED {suite_folder / 'sub' / 'bad.toml'}: bad: overshoot_pct = 1.761, above its max of 1" in out
    root = ET.parse(junit).getroot()
    cases = root.findall("./testsuite/testcase")
    # campaign grid point: status + 2 bounds; good: status + 1; bad: status + 2
    assert len(cases) == 8 and root.get("tests") == "8" and root.get("failures") == "1"
    failed = [c for c in cases if c.find("failure") is not None]
    assert [c.get("name") for c in failed] == ["bad: overshoot_pct <= 1"]
    assert failed[0].find("failure").get("message") == "overshoot_pct = 1.761, above its max of 1"
    assert "measured 1.761" in failed[0].find("failure").text
    names = {c.get("name") for c in cases}
    assert "tiny grid 0: settling_time_s.p95 <= 12" in names and "good: status ok" in names
    table = summary.read_text()
    assert "| " + str(suite_folder / "sub" / "bad.toml") + " | bad | overshoot_pct | <= 1 | 1.761 | **FAIL** |" in table
    assert "3 runs or grid points, 8 requirements: 7 passed, 1 failed." in table


def test_junit_reads_with_junitparser(suite_folder, tmp_path):
    """A second, standard reader (the dev extra): the same test cases and the same failure."""
    import junitparser

    junit = tmp_path / "j.xml"
    main(["check", str(suite_folder / "sub"), "--junit", str(junit)])
    xml = junitparser.JUnitXml.fromfile(str(junit))
    cases = [c for s in xml for c in s]
    assert len(cases) == 3 and sum(not c.is_passed for c in cases) == 1


def test_everything_passing_is_exit_0(tmp_path, capsys):
    path = scenario(tmp_path, "good", "settling_time_s = { max = 9.0 }\n")
    assert main(["check", str(path)]) == 0
    assert "check: 1 checked, 1 passed, 0 failed" in capsys.readouterr().out


@pytest.mark.parametrize("make, match", [
    (lambda f: scenario(f, "typo", "settle = { max = 1.0 }\n"),
     r"typo.toml: \[requirements\] unknown key\(s\) settle;"),
    (lambda f: scenario(f, "plug", "", controller="nofile.py:X"), r"plug.toml: \[controller\] plug-in 'nofile.py:X': "
                                                                   r"no such file"),
    (lambda f: (f / "broken.toml").write_text("[scenario\n"), r"broken.toml: cannot read it as TOML"),
])
def test_bad_input_anywhere_is_exit_2_before_anything_runs(tmp_path, capsys, make, match):
    folder = tmp_path / "f"
    scenario(folder, "a-first", "settling_time_s = { max = 9.0 }\n")  # sorts first: would run first
    make(folder)
    junit = tmp_path / "j.xml"
    assert main(["check", str(folder), "--junit", str(junit)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and __import__("re").search(match, err[0]), err
    assert not junit.exists()


def test_shipped_names_are_checked(capsys):
    assert main(["check", "lqr-step"]) == 0
    assert "check: 1 checked, 1 passed, 0 failed" in capsys.readouterr().out


def test_a_file_that_is_neither_scenario_nor_campaign_is_refused_when_named(tmp_path, capsys):
    path = tmp_path / "pyproject.toml"
    path.write_text('[project]\nname = "x"\n')
    assert main(["check", str(path)]) == 2
    assert "neither a scenario" in capsys.readouterr().err
    assert main(["check", str(tmp_path / "missing")]) == 2


def test_an_interrupt_keeps_what_finished(tmp_path, capsys):
    """The second scenario's plug-in sends SIGINT to its own process mid-run: the first scenario's
    verdicts are in the JUnit file and the summary, and the exit status is 130."""
    folder = tmp_path / "f"
    scenario(folder, "a", "settling_time_s = { max = 9.0 }\n")
    (folder / "stop.py").write_text(
        "import os, signal\n"
        "class Stop:\n"
        "    def __init__(self, model, settings): pass\n"
        "    def reset(self): self.sent = False\n"
        "    def step(self, t, x, d):\n"
        "        if t > 2 and not self.sent:\n"
        "            self.sent = True\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "        return 0.0\n")
    scenario(folder, "b", "", controller="stop.py:Stop")
    junit, summary = tmp_path / "j.xml", tmp_path / "s.md"
    assert main(["check", str(folder), "--junit", str(junit), "--summary", str(summary)]) == 130
    cases = ET.parse(junit).getroot().findall("./testsuite/testcase")
    assert [c.get("name") for c in cases] == ["a: status ok", "a: settling_time_s <= 9"]
    assert "interrupted (interrupted by SIGINT) after 1 results" in summary.read_text()
    assert "interrupted" in capsys.readouterr().out
