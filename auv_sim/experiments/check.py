"""``auv-sim check PATH...``: run scenario and campaign files (or folders of them) and give a verdict a
CI system reads: each requirement passed or missed, as JUnit XML (``--junit``) and a Markdown table
(``--summary``, for ``$GITHUB_STEP_SUMMARY``). Exit 0 when everything passes, 1 when a requirement
is missed, 2 on bad input (every file is loaded before anything runs); an interrupt keeps what
finished in both reports.
"""

from __future__ import annotations

import math
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..common import logs
from ..common.errors import InputError
from .requirements import Verdict


@dataclass
class Checked:
    """One scenario, or one campaign grid point, and its verdicts."""

    path: Path
    kind: str  # "scenario" or "campaign"
    label: str
    verdicts: list[Verdict] = field(default_factory=list)
    error: str = ""
    seconds: float = 0.0

    @property
    def passed(self) -> bool:
        return all(v.passed for v in self.verdicts)


def _kind(path: Path, explicit: bool) -> str | None:
    """"scenario" or "campaign" by the file's tables; None for another TOML file in a folder."""
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as e:
        if explicit or path.suffix == ".toml":
            raise InputError(f"{path}: cannot read it as TOML: {e}") from None
        return None
    if "campaign" in doc:
        return "campaign"
    if "scenario" in doc or "controller" in doc or "requirements" in doc:
        return "scenario"
    if explicit:
        raise InputError(f"{path}: neither a scenario (no [scenario] table) nor a campaign (no [campaign] table)")
    return None


def collect(paths: list[str]) -> list[tuple[str, Path]]:
    """(kind, file) of every scenario and campaign named (a path, or a shipped one's name), folders
    searched for *.toml (sorted); a TOML file in a folder that is neither is skipped."""
    from .campaign import CAMPAIGN_DIR
    from .scenario import SCENARIO_DIR

    out = []
    for text in paths:
        p = Path(text)
        shipped = [d / f"{text}.toml" for d in (SCENARIO_DIR, CAMPAIGN_DIR) if "/" not in text]
        if not p.exists() and any(f.is_file() for f in shipped):  # a shipped scenario or campaign by name
            p = next(f for f in shipped if f.is_file())
        if p.is_dir():
            for f in sorted(p.rglob("*.toml")):
                kind = _kind(f, False)
                if kind is not None:
                    out.append((kind, f))
                else:
                    logs.detail(f"auv-sim: check: skipped {f} (not a scenario or campaign)")
        elif p.is_file():
            out.append((_kind(p, True), p))
        else:
            raise InputError(f"check: {p}: no such file or folder")
    if not out:
        raise InputError(f"check: no scenario or campaign files in {', '.join(paths)}")
    return out


def load_all(found: list[tuple[str, Path]]) -> list:
    """The loaded scenarios and campaigns, each with its controller built once: bad input, from any
    file, is refused before anything runs."""
    from .campaign import load_campaign
    from .experiment import build_controller, design_model
    from .scenario import load

    items = []
    for kind, path in found:
        if kind == "scenario":
            sc = load(path)
            build_controller(sc, design_model(sc))  # a broken plug-in or bad settings: exit 2 now
            items.append((kind, path, sc))
        else:
            items.append((kind, path, load_campaign(path)))  # its parse builds every base's controller
    return items


def run_one(kind: str, path: Path, obj, out: Path, workers: int | None) -> list[Checked]:
    """Run a scenario (one Checked) or a campaign (one per grid point)."""
    t0 = time.perf_counter()
    if kind == "scenario":
        from .experiment import run_scenario

        exp = run_scenario(obj, progress=True)
        return [Checked(path, kind, obj.name, exp.requirements, exp.error, time.perf_counter() - t0)]
    from .campaign_run import run_campaign
    from .campaign_store import Store
    from .requirements import evaluate_campaign

    folder = out / f"campaign-{obj.name}"
    run_campaign(obj, folder, workers=workers)
    points = evaluate_campaign(obj, Store(folder, echo=False).table())
    seconds = (time.perf_counter() - t0) / max(1, len(points))
    return [Checked(path, kind, f"{obj.name} {label}", vs, "", seconds) for label, vs in points]


def run_check(paths: list[str], out: Path, junit: Path | None = None, summary: Path | None = None,
              workers: int | None = None) -> int:
    """Check every file; write the reports (also on an interrupt, with what finished); the exit status."""
    from ..common.interrupts import deferred_signals
    from .campaign_workers import check_workers

    check_workers(workers)  # before anything runs
    items = load_all(collect(paths))
    done: list[Checked] = []
    stopped = None
    try:
        with deferred_signals():
            for i, (kind, path, obj) in enumerate(items, 1):
                name = obj.name
                logs.info(f"check [{i}/{len(items)}] {kind} {name} ({path})")
                results = run_one(kind, path, obj, out, workers)
                done += results
                for r in results:
                    logs.info(f"check [{i}/{len(items)}] {r.label}: {'passed' if r.passed else 'FAILED'}"
                              + "".join(f"; {v.describe()}" for v in r.verdicts if not v.passed))
    except KeyboardInterrupt as e:  # RunInterrupted, Interrupted: keep what finished
        stopped = e
    note = (f"interrupted ({stopped}) after {len(done)} results; the rest did not run" if stopped is not None
            else "")
    if junit is not None:
        write_junit(junit, done, note)
    if summary is not None:
        write_summary(summary, done, note)
    failed = [r for r in done if not r.passed]
    print(f"check: {len(done)} checked, {len(done) - len(failed)} passed, {len(failed)} failed"
          + (f"; {note}" if note else ""))
    for r in failed:
        for v in r.verdicts:
            if not v.passed:
                print(f"FAILED {r.path}: {r.label}: {v.describe()}" + (f" ({r.error})" if v.name == "status" and r.error
                                                                        else ""))
    if stopped is not None:
        return getattr(stopped, "exit_status", 130)
    return 1 if failed else 0


def _bound(v: Verdict) -> str:
    if "equals" in v.bound:
        return str(v.bound["equals"])
    return " and ".join(f"{'>=' if k == 'min' else '<='} {x:g}" for k, x in v.bound.items())


def _measured(v: Verdict) -> str:
    if isinstance(v.measured, str):
        return v.measured
    x = float(v.measured)
    return "not measured" if math.isnan(x) else ("inf" if math.isinf(x) else f"{x:.4g}")


def write_junit(path: Path, results: list[Checked], note: str = "") -> Path:
    """JUnit XML: one test case per run (or grid point) and requirement, the measured value in the
    failure message."""
    import xml.etree.ElementTree as ET

    from ..common.atomic import write_text

    cases = [(r, v) for r in results for v in r.verdicts]
    failures = sum(not v.passed for _, v in cases)
    total = sum(r.seconds for r in results)
    suites = ET.Element("testsuites", name="auv-sim check", tests=str(len(cases)), failures=str(failures),
                        errors="0", time=f"{total:.3f}")
    suite = ET.SubElement(suites, "testsuite", name="auv-sim check", tests=str(len(cases)), failures=str(failures),
                          errors="0", skipped="0", time=f"{total:.3f}",
                          timestamp=time.strftime("%Y-%m-%dT%H:%M:%S"))
    if note:
        ET.SubElement(ET.SubElement(suite, "properties"), "property", name="note", value=note)
    for r, v in cases:
        case = ET.SubElement(suite, "testcase", classname=str(r.path), name=f"{r.label}: {v.name} {_bound(v)}",
                             time=f"{r.seconds / max(1, len(r.verdicts)):.3f}")
        if not v.passed:
            msg = v.describe() + (f" ({r.error})" if v.name == "status" and r.error else "")
            fail = ET.SubElement(case, "failure", message=msg, type="RequirementMissed")
            fail.text = f"{r.kind} {r.label} ({r.path}): {v.name}: required {_bound(v)}, measured {_measured(v)}"
    ET.indent(suites)
    return write_text(path, ET.tostring(suites, encoding="unicode", xml_declaration=True) + "\n")


def write_summary(path: Path, results: list[Checked], note: str = "") -> Path:
    """A Markdown table of every requirement (for ``$GITHUB_STEP_SUMMARY``), failures first counted."""
    from ..common.atomic import write_text

    cases = [(r, v) for r in results for v in r.verdicts]
    failed = sum(not v.passed for _, v in cases)
    lines = ["# auv-sim check", "",
             f"{len(results)} runs or grid points, {len(cases)} requirements: {len(cases) - failed} passed, "
             f"{failed} failed." + (f" {note}." if note else ""), "",
             "| file | run | requirement | bound | measured | result |", "|---|---|---|---|---:|---|"]
    for r, v in cases:
        lines.append(f"| {r.path} | {r.label} | {v.name} | {_bound(v)} | {_measured(v)} | "
                     f"{'pass' if v.passed else '**FAIL**'} |")
    return write_text(path, "\n".join(lines) + "\n")
