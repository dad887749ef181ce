"""Adversarial cases on every surface beyond scenario values (issue 15): run each, classify how it ended.

Run: python scripts/adversarial.py [--root DIR] [--python PATH] [--json OUT] [--surface S ...] [--case TEXT]
Drives the checkout ``--root`` with the interpreter ``--python`` (both default to this checkout and its
.venv), one case at a time, each in its own process with a timeout. The outcome of a case is one of
ok (the contract: a one-line error with exit 2 and no traceback, a clean interrupt 130/143/129 with
nothing lost, or correct output), traceback, hang, wrong-status, leak (a process of the case still
alive after it ended), wrong-result (silently wrong output) or other (late refusals, several lines,
absurd values taken without a word). Prints a table per surface and writes every case to the JSON.
Needs root for the file-system cases (tmpfs, read-only mounts, a device node); they count as
"other" without it. Cases that name new features (``--quiet``) count as not ok where they are missing.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import textwrap
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

OUTCOMES = ("ok", "traceback", "hang", "wrong-status", "leak", "wrong-result", "other")
MARK = "AUV_ADVERSARIAL_CASE"
TIMEOUT_S = 60.0
NOT_SIMULATED = ("parts",)  # folders a refused campaign must not have filled


# -- running one process -------------------------------------------------------------------------

@dataclass
class Proc:
    rc: int | None
    out: str
    err: str
    seconds: float
    timed_out: bool = False
    leaked: list[str] = field(default_factory=list)

    @property
    def traceback(self) -> bool:
        return "Traceback (most recent call last)" in self.err or "Traceback (most recent call last)" in self.out

    def tail(self, n: int = 400) -> str:
        return (self.err.strip() or self.out.strip())[-n:]


def _marked_pids(marker: str) -> list[tuple[int, str]]:
    """Live (not zombie) processes whose environment carries ``marker``: the case's descendants."""
    found = []
    needle = f"{MARK}={marker}".encode()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            if needle not in (d / "environ").read_bytes():
                continue
            st = (d / "stat").read_text()
            if st[st.rindex(")") + 2] == "Z":
                continue
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
            found.append((int(d.name), cmd[:120]))
        except (OSError, ValueError):
            continue
    return found


def _reap(marker: str, grace_s: float) -> list[str]:
    """Wait up to ``grace_s`` for the case's processes to go; kill and name those that stay."""
    end = time.monotonic() + grace_s
    left = _marked_pids(marker)
    while left and time.monotonic() < end:
        time.sleep(0.25)
        left = _marked_pids(marker)
    for pid, _ in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    return [f"{pid}: {cmd}" for pid, cmd in left]


class Runner:
    """Starts the case's processes with the target interpreter, a marker in their environment, and
    the output in files (no pipe can fill and block them)."""

    def __init__(self, root: Path, python: str, work: Path):
        self.root, self.python, self.work = root, python, work
        self.env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHON"))}
        self.env.update(MUJOCO_GL="disable", PYTHONUNBUFFERED="1", COLUMNS="100")
        self.env.pop("TQDM_DISABLE", None)
        self.env["AUV_SIM_CACHE"] = str(work / "cache")  # shared by the cases, not the user's
        self.env["RAY_TMPDIR"] = str(work / "ray")  # our Ray sessions apart from anyone else's on the machine

    def cli(self, *args: str) -> list[str]:
        return [self.python, "-m", "auv_sim.cli", *map(str, args)]

    def start(self, argv, *, cwd=None, env=None, stdin=None, stdout=None, umask=None):
        marker = uuid.uuid4().hex
        e = dict(self.env, **(env or {}), **{MARK: marker})
        for k, v in list(e.items()):
            if v is None:
                del e[k]
        out = tempfile.TemporaryFile(dir=self.work) if stdout is None else stdout  # noqa: SIM115 - closed in finish
        err = tempfile.TemporaryFile(dir=self.work)  # noqa: SIM115
        pre = (lambda: os.umask(umask)) if umask is not None else None
        p = subprocess.Popen(argv, cwd=cwd or self.work, env=e, stdin=stdin if stdin is not None else subprocess.DEVNULL,
                             stdout=out, stderr=err, start_new_session=True, preexec_fn=pre)  # noqa: PLW1509 - no threads
        p._adv = (marker, out if stdout is None else None, err, time.monotonic())  # type: ignore[attr-defined]
        return p

    def finish(self, p, timeout_s: float = TIMEOUT_S, grace_s: float = 3.0) -> Proc:
        marker, out, err, t0 = p._adv
        timed_out = False
        try:
            p.wait(timeout=max(0.1, timeout_s - (time.monotonic() - t0)))
        except subprocess.TimeoutExpired:
            timed_out = True
            for s in (signal.SIGKILL,):
                try:
                    os.killpg(p.pid, s)
                except OSError:
                    pass
            p.wait()
        seconds = time.monotonic() - t0
        leaked = _reap(marker, 0.0 if timed_out else grace_s)

        def text(f):
            if f is None:
                return ""
            f.seek(0)
            s = f.read().decode(errors="replace")
            f.close()
            return s
        return Proc(p.returncode, text(out), text(err), seconds, timed_out, leaked)

    def run(self, argv, timeout_s: float = TIMEOUT_S, **kw) -> Proc:
        return self.finish(self.start(argv, **kw), timeout_s)

    def py(self, code: str, timeout_s: float = TIMEOUT_S, **kw) -> Proc:
        return self.run([self.python, "-c", code], timeout_s, **kw)


# -- verdicts ------------------------------------------------------------------------------------

Verdict = tuple[str, str]  # (outcome, note)


def _common(p: Proc) -> Verdict | None:
    if p.timed_out:
        return "hang", f"no end in {p.seconds:.0f} s"
    if p.traceback:
        return "traceback", " | ".join(_lines(p.err or p.out)[-1:])[:300]
    if p.leaked:
        return "leak", f"{len(p.leaked)} process(es) left: {p.leaked[:3]}"
    if p.rc is not None and p.rc < 0:
        return "wrong-status", f"killed by {signal.Signals(-p.rc).name}: {p.tail(200)}"
    return None


def _lines(text: str) -> list[str]:
    return [line for line in re.split(r"[\r\n]", text) if line.strip()]


def bad_input(p: Proc, mention: tuple[str, ...] = (), status: tuple[int, ...] = (2,)) -> Verdict:
    """The bad-input contract: one line on stderr naming the problem, the documented status."""
    v = _common(p)
    if v:
        return v
    if p.rc not in status:
        return "wrong-status", f"exit {p.rc}, expected {status}: {p.tail(200)}"
    lines = _lines(p.err)
    if len(lines) != 1:
        return "other", f"{len(lines)} lines on stderr, expected one: {p.tail(300)}"
    missing = [m for m in mention if not any(alt.lower() in p.err.lower() for alt in m.split("|"))]
    if missing:
        return "other", f"the message does not name {missing}: {p.tail(200)}"
    return "ok", lines[0][:200]


def succeeds(p: Proc, check: Callable[[Proc], str | None] | None = None, status: tuple[int, ...] = (0,)) -> Verdict:
    """Correct output: the status, and ``check`` (a string says what is wrong)."""
    v = _common(p)
    if v:
        return v
    if p.rc not in status:
        return "wrong-status", f"exit {p.rc}, expected {status}: {p.tail(300)}"
    if check is not None:
        why = check(p)
        if why:
            return "wrong-result", why
    return "ok", ""


def ok_or_bad_input(p: Proc, check=None, mention: tuple[str, ...] = ()) -> Verdict:
    """Either correct output (exit 0, or 1 for a run that honestly failed) or the bad-input contract."""
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p, mention)
    return succeeds(p, check, status=(0, 1))


def refused_or_warned(p: Proc, words: tuple[str, ...]) -> Verdict:
    """Absurd values: refused (bad input), or run with a warning on stderr that uses one of ``words``."""
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p)
    if p.rc in (0, 1) and any(w in p.err.lower() for w in words):
        return "ok", "warned"
    return "other", f"accepted without a word (exit {p.rc}): {p.tail(200)}"


def io_error(p: Proc, path: Path) -> Verdict:
    """A file-system fault: one line naming the file, an I/O status (not 0, 1 or 2 'bad input')."""
    v = _common(p)
    if v:
        return v
    if p.rc in (0, 1, 2) or p.rc is None or p.rc >= 128:
        return "wrong-status", f"exit {p.rc}, expected an I/O-error status (not 0, 1, 2): {p.tail(200)}"
    lines = [line for line in _lines(p.err) if "error" in line.lower()]
    if len(lines) != 1:
        return "other", f"{len(lines)} error lines: {p.tail(300)}"
    if str(path) not in p.err:
        return "other", f"the message does not name a file under {path}: {p.tail(200)}"
    return "ok", lines[0][:200]


def api(p: Proc, expect: str) -> Verdict:
    """A Python snippet's verdict line: ``expect`` is 'error' (a clear InputError/TypeError/ValueError
    from the API's own checks), 'raise' (any exception but a crash type) or 'ok' (no exception)."""
    v = _common(p) if p.timed_out or (p.rc is not None and p.rc < 0) else None
    if v:
        return v
    m = re.search(r"^ADV (.*)$", p.out, re.MULTILINE)
    if not m:
        return "other", f"no verdict (exit {p.rc}): {p.tail(300)}"
    r = json.loads(m.group(1))
    if "exc" not in r:
        if expect == "ok":
            return ("ok", r.get("note", "")) if not r.get("wrong") else ("wrong-result", r["wrong"])
        return "wrong-result", f"no error raised: {r.get('note', '')}"[:300]
    if expect == "ok":
        return "traceback", f"{r['exc']}: {r['msg']}"[:300]
    crash = {"AttributeError", "ZeroDivisionError", "IndexError", "KeyError", "LinAlgError", "OverflowError",
             "UnboundLocalError", "NameError", "AssertionError", "RecursionError", "FloatingPointError"}
    if r["exc"] in crash or not r["msg"].strip():
        return "traceback", f"{r['exc']}: {r['msg']}"[:300]
    if expect == "error" and not {"InputError", "TypeError", "ValueError"} & set(r["mro"]):
        return "traceback", f"{r['exc']}: {r['msg']}"[:300]
    return "ok", f"{r['exc']}: {r['msg']}"[:200]


SNIPPET = """
import json, sys, traceback, warnings
import numpy as np
def _v(**kw):
    print("ADV " + json.dumps(kw, default=str)); sys.stdout.flush()
try:
{body}
    _v(note=str(locals().get("note", ""))[:300], wrong=locals().get("wrong"))
except BaseException as e:
    _v(exc=type(e).__name__, mro=[c.__name__ for c in type(e).__mro__], msg=str(e)[:300])
"""


def snippet(body: str) -> str:
    return SNIPPET.format(body=textwrap.indent(textwrap.dedent(body).strip("\n"), "    "))


# -- fixtures ------------------------------------------------------------------------------------

class Fixtures:
    """Short scenarios and campaigns written once into the work folder."""

    def __init__(self, r: Runner):
        self.r, w = r, r.work
        base = (r.root / "auv_sim/experiments/scenarios/pid-step.toml").read_text()
        self.scenario = w / "adv.toml"
        self.scenario.write_text(base.replace('name = "pid-step"', 'name = "adv"')
                                 .replace("time_s = 10.0", "time_s = 0.5").replace("duration_s = 40.0", "duration_s = 3.0"))
        mrac = (r.root / "auv_sim/experiments/scenarios/mrac-step.toml").read_text()
        self.scenario_mrac = w / "adv-mrac.toml"
        self.scenario_mrac.write_text(re.sub(r'name = "mrac-step"', 'name = "adv-mrac"',
                                             re.sub(r"time_s = [0-9.]+", "time_s = 0.5", mrac)))
        self.campaign = self.spec("camp", episodes=4, duration=2.0)
        self.store = w / "store"  # a finished 4-episode store: each store case copies it
        self.store_run = r.run(r.cli("campaign", "run", self.campaign, "--out", self.store), 120)

    def spec(self, name: str, *, episodes=4, duration=2.0, scenario=None, vary=None, grid=None,
             head_extra: str = "", seed: int = 0, text: str | None = None) -> Path:
        scenario = scenario or self.scenario.name
        vary = '"plant.scale.hydrodynamic" = { uniform = [0.9, 1.1] }' if vary is None else vary
        body = text if text is not None else (
            f'[campaign]\nname = "{name}"\nscenario = "{scenario}"\nepisodes = {episodes}\nseed = {seed}\n'
            + (f"duration_s = {duration}\n" if duration is not None else "") + head_extra
            + f"\n[vary]\n{vary}\n" + (f"\n[grid]\n{grid}\n" if grid else ""))
        p = self.r.work / f"{name}.toml"
        p.write_text(body) if isinstance(body, str) else p.write_bytes(body)
        return p

    def copy_store(self, name: str) -> Path:
        dst = self.r.work / name
        shutil.rmtree(dst, ignore_errors=True)
        shutil.copytree(self.store, dst)
        return dst

    def rows(self, results: Path) -> list[dict] | str:
        """The rows of a Parquet file without timings (read by the target interpreter), or why not."""
        code = ("import json,sys,pyarrow.parquet as pq\nt=pq.read_table(sys.argv[1]).to_pylist()\n"
                "print(json.dumps(sorted(([{k:v for k,v in r.items() if k not in ('wall_s',)} for r in t]),"
                " key=lambda r:(r['grid'],r['episode'])), default=str))")
        p = self.r.run([self.r.python, "-c", code, str(results)], 60)
        if p.rc != 0:
            return f"cannot read {results}: {p.tail(200)}"
        return json.loads(p.out)


def parts_written(folder: Path) -> list[str]:
    return sorted(str(f.relative_to(folder)) for f in folder.rglob("*.parquet")) if folder.exists() else []


def leftovers(folder: Path) -> list[str]:
    return sorted(str(f) for f in folder.rglob("*.part")) if folder.exists() else []


# -- mounts --------------------------------------------------------------------------------------

class Mount:
    """A small tmpfs (``size``) or a read-only one at ``path``, unmounted on exit."""

    def __init__(self, path: Path, size: str = "64k", read_only: bool = False):
        self.path, self.opts = path, f"size={size}" + (",ro" if read_only else "")

    def __enter__(self) -> Path:
        self.path.mkdir(parents=True, exist_ok=True)
        subprocess.run(["mount", "-t", "tmpfs", "-o", self.opts, "tmpfs", str(self.path)], check=True,
                       capture_output=True)
        return self.path

    def __exit__(self, *exc) -> None:
        subprocess.run(["umount", "-l", str(self.path)], check=False, capture_output=True)


# -- the cases -----------------------------------------------------------------------------------

@dataclass
class Case:
    surface: str
    name: str
    fn: Callable[[Ctx], Verdict]


@dataclass
class Ctx:
    r: Runner
    f: Fixtures
    tmp: Path  # a fresh folder per case


CASES: list[Case] = []


def case(surface: str, name: str):
    def deco(fn):
        CASES.append(Case(surface, name, fn))
        return fn
    return deco


def json_status(path: Path) -> str | None:
    try:
        return json.loads(path.read_text()).get("status")
    except (OSError, ValueError):
        return None


# ---- cli run ----

def _run(c: Ctx, *args, scenario=None, **kw) -> Proc:
    return c.r.run(c.r.cli("run", scenario or c.f.scenario, "--out", c.tmp / "out", *args), **kw)


def _json_ok(c: Ctx, name="adv"):
    def check(p: Proc):
        st = json_status(c.tmp / "out" / f"{name}.json")
        return None if st == "ok" else f"{name}.json status {st!r}"
    return check


for _d in ("2.01", "2.005", "2.999", "0.73"):
    case("cli run", f"--duration {_d} (off the control grid) runs")(
        lambda c, d=_d: succeeds(_run(c, "--duration", d, "--no-record"), _json_ok(c)))
case("cli run", "pid-step --duration 40.01 runs")(
    lambda c: succeeds(_run(c, "--duration", "40.01", "--no-record", scenario="pid-step"), _json_ok(c, "pid-step")))
case("cli run", "--duration 0.001 (under one control period)")(
    lambda c: ok_or_bad_input(_run(c, "--duration", "0.001", "--no-record"), mention=("duration",)))
for _d in ("0", "-1", "nan", "inf", "1e300", "abc", ""):
    case("cli run", f"--duration {_d!r} refused")(
        lambda c, d=_d: bad_input(_run(c, "--duration", d, "--no-record"), ("duration",)))
for _s in ("-1", "1.5", "x"):
    case("cli run", f"--seed {_s} refused")(lambda c, s=_s: bad_input(_run(c, "--seed", s, "--no-record"), ("seed",)))
case("cli run", "--seed 2**70")(lambda c: ok_or_bad_input(_run(c, "--seed", str(2 ** 70), "--no-record"), mention=("seed",)))
case("cli run", "unknown scenario name")(lambda c: bad_input(_run(c, scenario="nosuch-scenario"), ("nosuch",)))
case("cli run", "scenario path is a folder")(lambda c: bad_input(_run(c, scenario=str(c.tmp))))
for _set in ("nosuch", "plant.nosuch=1", "controller.settings.nosuch=1", "controller.name=nosuch",
             "plant.kind=quantum", "scenario.duration_s=true", "command.size_m=[1,2]", "plant=3"):
    case("cli run", f"--set {_set} refused")(lambda c, s=_set: bad_input(_run(c, "--set", s, "--no-record")))


@case("cli run", "the --set example of run --help works")
def _help_set(c: Ctx) -> Verdict:
    h = c.r.run(c.r.cli("run", "--help"))
    ex = c.r.run(c.r.cli("--help"))
    sets = [x for x in re.findall(r"auv-sim run .*?--set\s+(\S+=\S+)", h.out + ex.out)
            if "TABLE.KEY" not in x]  # the usage line's placeholder is not an example
    if not sets:
        return "other", "no --set example in --help"
    for s in sets:
        p = _run(c, "--set", s, "--duration", "12", "--no-record", scenario="pid-step")
        if p.rc != 0:
            return succeeds(p) if p.rc != 2 else ("wrong-status", f"--set {s}: {p.tail(200)}")
    return "ok", ", ".join(sets)


@case("cli run", "the README's run --set line works")
def _readme_set(c: Ctx) -> Verdict:
    readme = (c.r.root / "README.md").read_text()
    lines = [ln for ln in readme.splitlines() if re.search(r"auv-sim run .*--set", ln)]
    if not lines:
        return "ok", "no --set line in the README"
    for ln in lines:
        args = ln.split("#")[0].split("auv-sim", 1)[1].split()
        args = [a for a in args if a]
        i = args.index("--duration") if "--duration" in args else None
        if i is not None:
            args[i + 1] = "12"
        p = c.r.run(c.r.cli(*args, "--no-record", "--out", c.tmp / "out"))
        if p.rc != 0:
            return succeeds(p)[0] if p.traceback else "wrong-status", f"{' '.join(args)}: {p.tail(200)}"
    return "ok", ""


# held-out scenario values named by the issue
for _set, _word in (("plant.scale.hydrodynamic=0", "hydrodynamic"), ("plant.fin_limit_deg=1e-6", "fin_limit"),
                    ("plant.overrides.y_g=0.05", "y_g"), ("plant.overrides.x_g=0.3", "x_g"),
                    ("controller.settings.rate_hz=3", "rate|hz"), ("controller.settings.rate_hz=1e9", "rate|hz"),
                    ("controller.settings.rate_hz=0.01", "rate|hz"), ("scenario.physics_timestep_s=0.003", "timestep"),
                    ("scenario.physics_timestep_s=1e-7", "timestep|step")):
    case("scenario values", f"--set {_set}")(
        lambda c, s=_set, w=_word: ok_or_bad_input(_run(c, "--set", s, "--no-record", "--duration", "2"), mention=(w,)))
for _set in ("command.size_m=1e6", "command.size_m=-1e6", "disturbance.noise_depth_m=1e6",
             "plant.start_depth_m=1e6", "command.size_m=150"):
    case("scenario values", f"absurd --set {_set} refused or warned")(
        lambda c, s=_set: refused_or_warned(_run(c, "--set", s, "--no-record", "--duration", "2"),
                                            ("warn", "rated", "envelope", "beyond", "exceeds")))


@case("scenario values", "duration_s = 11.01 in a scenario file runs")
def _dur_file(c: Ctx) -> Verdict:
    p = c.tmp / "d.toml"
    p.write_text(c.f.scenario.read_text().replace("duration_s = 3.0", "duration_s = 2.01"))
    return succeeds(c.r.run(c.r.cli("run", p, "--no-record", "--out", c.tmp / "out")), _json_ok(c))


# ---- logs, --quiet, pipes ----

@case("logs", "no progress bar (\\r) when stderr is not a terminal: run")
def _bar_run(c: Ctx) -> Verdict:
    return succeeds(_run(c, "--duration", "30", "--no-record"), lambda p: "\\r bar updates on stderr" if "\r" in p.err else None)


@case("logs", "no progress bar (\\r) when stderr is not a terminal: campaign")
def _bar_campaign(c: Ctx) -> Verdict:
    p = c.r.run(c.r.cli("campaign", "run", c.f.campaign, "--out", c.tmp / "o"))
    return succeeds(p, lambda p: "\\r bar updates on stderr" if "\r" in p.err else None)


@case("logs", "no progress bar (\\r) when stderr is not a terminal: study")
def _bar_study(c: Ctx) -> Verdict:
    p = c.r.run(c.r.cli("study", "paper", "--controllers", "pid", "--plants", "linear", "--out", c.tmp / "s"), 120)
    return succeeds(p, lambda p: "\\r bar updates on stderr" if "\r" in p.err else None)


@case("logs", "TQDM_DISABLE=1 silences the bars")
def _tqdm_disable(c: Ctx) -> Verdict:
    p = _run(c, "--duration", "30", "--no-record", env={"TQDM_DISABLE": "1"})
    return succeeds(p, lambda p: f"stderr not empty: {p.err[-100:]!r}" if p.err.strip() else None)


@case("logs", "run --quiet prints nothing but errors")
def _quiet(c: Ctx) -> Verdict:
    p = _run(c, "--quiet", "--duration", "2", "--no-record")
    return succeeds(p, lambda p: f"output with --quiet: {(p.out + p.err)[-120:]!r}" if p.err.strip() else None)


@case("logs", "campaign run --quiet")
def _quiet_c(c: Ctx) -> Verdict:
    p = c.r.run(c.r.cli("campaign", "run", c.f.campaign, "--out", c.tmp / "o", "--quiet"))
    return succeeds(p, lambda p: f"stderr with --quiet: {p.err[-120:]!r}" if p.err.strip() else None)


@case("logs", "run --verbose")
def _verbose(c: Ctx) -> Verdict:
    return succeeds(_run(c, "--verbose", "--duration", "2", "--no-record"))


@case("logs", "auv-sim --quiet run (global flag)")
def _quiet_g(c: Ctx) -> Verdict:
    p = c.r.run(c.r.cli("--quiet", "run", c.f.scenario, "--duration", "2", "--no-record", "--out", c.tmp / "o"))
    v = succeeds(p)
    if v[0] == "wrong-status" and p.rc == 2:  # a per-command flag is as good
        p = _run(c, "--quiet", "--duration", "2", "--no-record")
        return succeeds(p)
    return v


def _fill(c: Ctx, args) -> list[str]:
    """``args`` with {scenario}, {tmp} and {store} (a fresh copy of the fixture store) filled in."""
    store = c.f.copy_store(f"store-{c.tmp.name}") if any("{store}" in a for a in args) else None
    return [a.format(scenario=c.f.scenario, tmp=c.tmp, store=store) for a in args]


def _closed_pipe(c: Ctx, argv, timeout_s=60) -> Proc:
    """``argv`` with stdout a pipe whose reader is gone (``| head`` that already quit)."""
    rfd, wfd = os.pipe()
    os.close(rfd)
    with os.fdopen(wfd, "wb") as w:
        p = c.r.start(argv, stdout=w)
    return c.r.finish(p, timeout_s)


def _pipe_verdict(p: Proc) -> Verdict:
    v = _common(p)
    if v:
        return v
    if "broken pipe" in p.err.lower():
        return "wrong-status" if p.rc == 2 else "other", f"exit {p.rc}: {p.tail(200)}"
    if p.rc not in (0, 141, 1):
        return "wrong-status", f"exit {p.rc}: {p.tail(200)}"
    return "ok", f"exit {p.rc}"


for _name, _args in (("list", ("list",)), ("--help", ("--help",)), ("run", ("run", "{scenario}", "--duration", "2", "--no-record", "--out", "{tmp}/o")),
                     ("design", ("design",)), ("openloop", ("openloop", "--duration", "1", "--out", "{tmp}/o.csv")),
                     ("campaign report", ("campaign", "report", "{store}"))):
    case("logs", f"{_name} | head (closed pipe)")(lambda c, a=_args: _pipe_verdict(_closed_pipe(c, c.r.cli(*_fill(c, a)))))


@case("logs", "list | head -1 (real shell pipe)")
def _real_head(c: Ctx) -> Verdict:
    cmd = " ".join(map(str, c.r.cli("list"))) + " | head -c 20; exit ${PIPESTATUS[0]}"
    return _pipe_verdict(c.r.run(["bash", "-c", cmd]))


# ---- openloop ----

def _ol(c: Ctx, *args, timeout_s=TIMEOUT_S) -> Proc:
    out = [] if "--out" in args else ["--out", c.tmp / "ol.csv"]
    return c.r.run(c.r.cli("openloop", *args, *out), timeout_s)


def _csv_rows(c: Ctx, want: int | None = None):
    def check(p):
        f = c.tmp / "ol.csv"
        if not f.exists():
            return "no CSV"
        n = len(f.read_text().splitlines()) - 1
        return None if want is None or n == want else f"{n} rows, expected {want}"
    return check


case("cli openloop", "--duration 1.005 (off the timestep grid)")(
    lambda c: ok_or_bad_input(_ol(c, "--duration", "1.005"), _csv_rows(c)))
case("cli openloop", "--duration 1 gives 101 rows")(lambda c: succeeds(_ol(c, "--duration", "1"), _csv_rows(c, 101)))
for _a, _w in ((("--timestep", "0"), "timestep"), (("--timestep", "1e-9", "--duration", "1"), "timestep|step"),
               (("--timestep", "0.5"), "timestep"), (("--schedule", "0:nan"), "schedule"), (("--schedule", "abc"), "schedule"),
               (("--schedule", "1:"), "schedule"), (("--schedule", "-1:0"), "schedule"), (("--schedule", "20:0"), "schedule"),
               (("--scale-group", "nosuch", "--scale", "1.1"), "nosuch"), (("--set", "nosuch"), "nosuch"),
               (("--duration", "1e300"), "duration"), (("--fin-tau", "-1"), "fin-tau"), (("--depth", "nan"), "depth"),
               (("--set", "prestero-table-9.3"), "prestero-table-9.3")):
    case("cli openloop", f"{' '.join(_a)} refused")(lambda c, a=_a, w=_w: bad_input(_ol(c, *a, "--duration", "1") if "--duration" not in a else _ol(c, *a), (w,)))
for _a in (("--scale", "0"), ("--scale", "-1"), ("--scale", "1e6"), ("--speed", "0"), ("--speed", "-2"),
           ("--speed", "1e6"), ("--fin-tau", "1e9"), ("--trim", "--speed", "0"), ("--schedule", "0:1e9"),
           ("--schedule", "0:0", "0:5"), ("--schedule", "0.5:5", "0.2:0")):
    case("cli openloop", f"{' '.join(_a)} no crash")(lambda c, a=_a: ok_or_bad_input(_ol(c, *a, "--duration", "1")))
case("cli openloop", "--depth 1e6 refused or warned")(
    lambda c: refused_or_warned(_ol(c, "--depth", "1e6", "--duration", "1"), ("warn", "rated", "beyond", "exceeds")))


# ---- design ----

def _design(c: Ctx, *a) -> Proc:
    return c.r.run(c.r.cli("design", *a), 60)


for _a in (("--step", "1e6"), ("--rise", "1e-9"), ("--rise", "1e9"), ("--settling", "0.001"), ("--settling", "1e9"),
           ("--overshoot", "1e-9"), ("--fin-limit", "90"), ("--set", "prestero-appb"), ("--set", "paper-table-1"), ("--step", "1e-9")):
    case("cli design", f"{' '.join(_a)}")(lambda c, a=_a: ok_or_bad_input(_design(c, *a)))
for _a, _w in ((("--fin-limit", "1e-9"), "fin"), (("--pitch-limit", "1e-9"), "pitch"),                (("--pitch-limit", "91"), "pitch"), (("--rise", "1", "--settling", "2"), "rise"), (("--overshoot", "0"), "overshoot"),
               (("--set", "nosuch"), "nosuch"), (("--step", "nan"), "step"), (("--bogus",), "bogus")):
    case("cli design", f"{' '.join(_a)} refused")(lambda c, a=_a, w=_w: bad_input(_design(c, *a), (w,)))


@case("cli design", "--overshoot 1e6 refused or says it is capped")
def _overshoot(c: Ctx) -> Verdict:
    p = _design(c, "--overshoot", "1e6")
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p)
    return ("ok", "said") if re.search(r"cap|clip|limit|at most", p.out + p.err, re.IGNORECASE) and "1e+06" not in p.out else \
        ("other", "quietly capped: " + p.out[:150])


# ---- study and list ----

def _study(c: Ctx, *a, timeout_s=120) -> Proc:
    out = [] if "--out" in a else ["--out", c.tmp / "s"]
    return c.r.run(c.r.cli("study", *a, *out), timeout_s)


for _a, _w in ((("paper", "--controllers", ""), "controllers"), (("paper", "--controllers", "nosuch"), "nosuch"),
               (("paper", "--plants", "nosuch"), "nosuch"), (("paper", "--plants", ","), "plants"), (("nosuch",), "nosuch"),
               (("paper", "--out", ""), "--out")):
    case("cli study", f"study {' '.join(map(repr, _a))} refused")(lambda c, a=_a, w=_w: bad_input(_study(c, *a), (w,)))


@case("cli study", "study --out is a file: refused")
def _study_file(c: Ctx) -> Verdict:
    f = c.tmp / "file"
    f.write_text("x")
    return bad_input(_study(c, "paper", "--controllers", "pid", "--plants", "linear", "--out", f), ("--out",))


@case("cli study", "study pid on linear runs")
def _study_ok(c: Ctx) -> Verdict:
    return succeeds(_study(c, "paper", "--controllers", "pid", "--plants", "linear"),
                    lambda p: None if (c.tmp / "s" / "results.md").exists() else "no results.md")


case("cli list", "list")(lambda c: succeeds(c.r.run(c.r.cli("list")), lambda p: None if "pid-step" in p.out else "no pid-step"))
case("cli list", "list --bogus refused")(lambda c: bad_input(c.r.run(c.r.cli("list", "--bogus")), ("bogus",)))
case("cli list", "no command refused")(lambda c: bad_input(c.r.run(c.r.cli())))
case("cli list", "unknown command refused")(lambda c: bad_input(c.r.run(c.r.cli("nosuch")), ("nosuch",)))
case("cli list", "--version")(lambda c: succeeds(c.r.run(c.r.cli("--version"))))


@case("cli list", "list from an empty folder with a user controllers/ package")
def _user_pkg(c: Ctx) -> Verdict:
    (c.tmp / "controllers").mkdir()
    (c.tmp / "controllers" / "__init__.py").write_text("raise ImportError('the user package')\n")
    scen = c.tmp / "s.toml"
    shutil.copy(c.f.scenario, scen)
    code = (f"import sys; sys.path.insert(0, {str(c.tmp)!r})\nfrom auv_sim import load_scenario, run_scenario\n"
            f"e = run_scenario(load_scenario({str(scen)!r}).with_changes(scenario={{'duration_s': 2.0}}))\nprint(e.status)")
    return succeeds(c.r.py(code, cwd=c.tmp))


# ---- campaign options ----

def _camp(c: Ctx, *a, spec=None, timeout_s=TIMEOUT_S, **kw) -> Proc:
    out = [] if "--out" in a else ["--out", c.tmp / "o"]
    return c.r.run(c.r.cli("campaign", "run", spec or c.f.campaign, *a, *out), timeout_s, **kw)


def _results_n(c: Ctx, n: int, folder: str = "o"):
    def check(p):
        rows = c.f.rows(c.tmp / folder / "results.parquet")
        return rows if isinstance(rows, str) else (None if len(rows) == n else f"{len(rows)} rows, expected {n}")
    return check


@case("cli campaign", "--workers 1000: capped, and says so")
def _workers_many(c: Ctx) -> Verdict:
    p = _camp(c, "--workers", "1000", timeout_s=90)
    v = succeeds(p, _results_n(c, 4))
    if v[0] != "ok":
        return v
    return ("ok", "said") if re.search(r"worker", p.err + p.out.split("results in")[0], re.IGNORECASE) else ("other", "not said")


for _w in ("99999999999999999999", "-1", "x"):
    case("cli campaign", f"--workers {_w}")(lambda c, w=_w: ok_or_bad_input(_camp(c, "--workers", w), mention=("workers",)))
case("cli campaign", "--workers 0")(lambda c: ok_or_bad_input(_camp(c, "--workers", "0"), _results_n(c, 4), ("workers",)))
case("cli campaign", "--backend nosuch refused")(lambda c: bad_input(_camp(c, "--backend", "nosuch"), ("backend",)))
case("cli campaign", "unknown spec refused")(lambda c: bad_input(_camp(c, spec="nosuch-spec"), ("nosuch",)))
case("cli campaign", "campaign nosuch-action refused")(lambda c: bad_input(c.r.run(c.r.cli("campaign", "nosuch", "x"))))
case("cli campaign", "--out '' refused")(lambda c: bad_input(_camp(c, "--out", ""), ("--out",)))
for _addr in ("127.0.0.1:1", "ray://127.0.0.1:1", "not an address"):
    case("cli campaign", f"--backend ray --address {_addr!r}: one line, promptly")(
        lambda c, a=_addr: bad_input(_camp(c, "--backend", "ray", "--address", a, timeout_s=30), ("address",), status=(2, 3, 4, 74)))
for _a, _w in ((("replay", "{store}"), "episode"), (("replay", "{store}", "99"), "99"), (("replay", "{store}", "0", "--grid", "5"), "grid"),
               (("replay", "{tmp}/nosuch", "0"), "nosuch"), (("report", "{tmp}/nosuch"), "nosuch"), (("report", "{tmp}"), "spec"),
               (("replay", "{store}", "-1"), "-1")):
    case("report and replay", f"campaign {' '.join(_a)} refused")(
        lambda c, a=_a, w=_w: bad_input(c.r.run(c.r.cli("campaign", *_fill(c, a))), (w,)))


@case("report and replay", "replay of an untouched store runs and agrees")
def _replay_ok(c: Ctx) -> Verdict:
    s = c.f.copy_store("rp")
    p = c.r.run(c.r.cli("campaign", "replay", s, "1"))
    return succeeds(p, lambda p: "says it differs" if re.search(r"differ|mismatch|not match", p.out + p.err, re.IGNORECASE) else None)


@case("report and replay", "report of a grid campaign names its grid in the header")
def _report_grid(c: Ctx) -> Verdict:
    spec = c.f.spec("grid2", episodes=2, grid=f'scenario = ["{c.f.scenario.name}", "{c.f.scenario_mrac.name}"]')
    p = _camp(c, spec=spec)
    if p.rc != 0:
        return succeeds(p)
    r = c.r.run(c.r.cli("campaign", "report", c.tmp / "o"))

    def check(p):
        head = next((ln for ln in p.out.splitlines() if "episode" in ln), "")
        return None if ("grid" in head or ("adv-mrac" in head and "adv " in head + " ")) else f"header: {head[:150]}"
    return succeeds(r, check)


# ---- campaign specs ----

def _spec_bad(c: Ctx, words=(), **kw) -> Verdict:
    """A spec refused before anything runs: one line naming ``words``, and no part written."""
    p = _camp(c, spec=c.f.spec("bad", **kw))
    v = bad_input(p, words)
    if v[0] == "ok" and parts_written(c.tmp / "o"):
        return "other", f"refused late: parts written {parts_written(c.tmp / 'o')[:3]}"
    return v


def _spec_runs(c: Ctx, n: int, **kw) -> Verdict:
    return succeeds(_camp(c, spec=c.f.spec("good", **kw)), _results_n(c, n))


case("campaign specs", "duration_s = 2.01 runs")(lambda c: _spec_runs(c, 4, duration=2.01))
case("campaign specs", "[vary] of the duration runs")(
    lambda c: _spec_runs(c, 4, duration=None, vary='"scenario.duration_s" = { uniform = [2.0, 2.5] }'))
case("campaign specs", "[grid] of durations off the grid runs")(
    lambda c: _spec_runs(c, 4, duration=None, grid='"scenario.duration_s" = [2.0, 2.013]', episodes=2))
case("campaign specs", "uniform = [-1e308, 1e308] refused")(
    lambda c: _spec_bad(c, ("hydrodynamic",), vary='"plant.scale.hydrodynamic" = { uniform = [-1e308, 1e308] }'))
case("campaign specs", "[grid] scenario = [5] refused")(lambda c: _spec_bad(c, ("grid",), grid="scenario = [5]"))
case("campaign specs", "[grid] scenario = [] refused")(lambda c: _spec_bad(c, ("grid",), grid="scenario = []"))
case("campaign specs", "[grid] scenario = ['nosuch'] refused")(lambda c: _spec_bad(c, ("nosuch",), grid='scenario = ["nosuch"]'))
case("campaign specs", "bad later draw refused up front, naming the [vary] key")(
    lambda c: _spec_bad(c, ("fin_time_constant_s",), episodes=6, seed=3,
                        vary='"plant.fin_time_constant_s" = { uniform = [-0.5, 0.3] }'))
case("campaign specs", "choice with a bad later value refused up front")(
    lambda c: _spec_bad(c, ("fin_time_constant_s",), episodes=6,
                        vary='"plant.fin_time_constant_s" = { choice = [0.1, 0.1, 0.1, -1.0] }'))
case("campaign specs", "normal whose bounds reach outside the key's range refused")(
    lambda c: _spec_bad(c, ("fin_time_constant_s",), episodes=4,
                        vary='"plant.fin_time_constant_s" = { normal = [0.1, 0.01], bounds = [-1.0, 1.0] }'))
case("campaign specs", "grid point that is invalid refused")(
    lambda c: _spec_bad(c, ("fin_time_constant_s",), episodes=2, grid='"plant.fin_time_constant_s" = [0.1, -1.0]'))


@case("campaign specs", "fixed spec resumes the folder of a refused one")
def _fixed_spec(c: Ctx) -> Verdict:
    bad = c.f.spec("fix", episodes=6, vary='"plant.fin_time_constant_s" = { choice = [0.1, 0.1, 0.1, -1.0] }')
    _camp(c, spec=bad)
    good = c.f.spec("fix", episodes=6, vary='"plant.fin_time_constant_s" = { choice = [0.1, 0.1, 0.1, 0.2] }')
    return succeeds(_camp(c, spec=good), _results_n(c, 6))


@case("campaign specs", "normal with bounds far from the mean: refused or warned")
def _pinned(c: Ctx) -> Verdict:
    spec = c.f.spec("pin", vary='"plant.scale.hydrodynamic" = { normal = [1.0, 0.001], bounds = [1.2, 1.3] }')
    return refused_or_warned(_camp(c, spec=spec), ("bound", "warn", "pinned", "truncat"))


@case("campaign specs", "episodes x grid beyond the bound refused promptly")
def _too_many(c: Ctx) -> Verdict:
    spec = c.f.spec("many", episodes=1_000_000, grid=f'scenario = ["{c.f.scenario.name}", "{c.f.scenario.name}"]')
    return bad_input(_camp(c, spec=spec, timeout_s=20), ("episodes",))


@case("campaign specs", "400 x 100 grid says something within 15 s")
def _big_grid(c: Ctx) -> Verdict:
    vals = ", ".join(f"{0.9 + 0.002 * k:.3f}" for k in range(100))
    spec = c.f.spec("big", episodes=400, vary="", grid=f'"plant.scale.hydrodynamic" = [{vals}]')
    p = c.r.start(c.r.cli("campaign", "run", spec, "--out", c.tmp / "o"))
    t0 = time.monotonic()
    said = False
    errf = p._adv[2]
    while time.monotonic() - t0 < 15 and p.poll() is None:
        time.sleep(0.5)
        if os.fstat(errf.fileno()).st_size or os.fstat(p._adv[1].fileno()).st_size:
            said = True
            break
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGINT)
    r = c.r.finish(p, 60)
    v = _common(r)
    if v:
        return v
    if r.rc == 2:
        return bad_input(r)
    if not said:
        return "other", "nothing printed in 15 s"
    return ("ok", "") if r.rc in (0, 130) else ("wrong-status", f"exit {r.rc} after SIGINT: {r.tail(200)}")


for _head, _w in (("episodes = 0", "episodes"), ("episodes = -1", "episodes"), ("episodes = 1.5", "episodes"),
                  ("episodes = true", "episodes"), ('episodes = "3"', "episodes"), ("episodes = 10000000", "episodes"),
                  ("seed = -1", "seed"), ("duration_s = 0", "duration"), ("duration_s = nan", "duration"),
                  ("duration_s = 1e300", "duration"), ('name = "../x"', "name"), ('scenario = "nosuch"', "nosuch"),
                  ("scenario = 5", "scenario"), ("bogus = 1", "bogus")):
    def _mk(c, head=_head, w=_w):
        key = head.split("=")[0].strip()
        lines = c.f.campaign.read_text().splitlines()
        at = [i for i, ln in enumerate(lines) if ln.startswith(f"{key} =")]
        if at:
            lines[at[0]] = head
        else:
            lines.insert(lines.index("[campaign]") + 1, head)
        return _spec_bad(c, (w,), text="\n".join(lines) + "\n")
    case("campaign specs", f"[campaign] {_head} refused")(_mk)
case("campaign specs", "seed = 2**63-1")(
    lambda c: ok_or_bad_input(_camp(c, spec=c.f.spec("s63", text=c.f.campaign.read_text().replace("seed = 0", f"seed = {2**63 - 1}"))),
                              _results_n(c, 4), ("seed",)))
for _vary, _w in (('"plant.nosuch" = { uniform = [0, 1] }', "nosuch"), ('"scenario.seed" = { uniform = [0, 10] }', "seed"),
                  ('"plant.scale.hydrodynamic" = { choice = [] }', "choice"), ('"plant.scale.hydrodynamic" = { choice = [1.0, "a"] }', "hydrodynamic"),
                  ('"plant.scale.hydrodynamic" = { normal = [1.0, 0] }', "normal"), ('"plant.scale.hydrodynamic" = { normal = [1.0, 0.1], bounds = [nan, 2] }', "bounds"),
                  ('"plant.scale.hydrodynamic" = { normal = [1.0, 0.1], bounds = [2, 1] }', "bounds"),
                  ('"plant.scale.hydrodynamic" = { uniform = [1.1, 0.9] }', "uniform"), ('"plant.scale.hydrodynamic" = { beta = [1, 2] }', "beta"),
                  ('"plant.scale.hydrodynamic" = 1.0', "hydrodynamic"), ('"plant.scale.hydrodynamic" = { uniform = [0.9, inf] }', "uniform"),
                  ('"plant.scale.hydrodynamic" = { uniform = [-0.5, 1.5] }', "hydrodynamic")):
    case("campaign specs", f"[vary] {_vary} refused")(lambda c, v=_vary, w=_w: _spec_bad(c, (w,), vary=v))
for _name, _bytes in (("empty file", b""), ("not UTF-8", b"[campaign]\nname = \"\xff\xfe\"\n"), ("truncated", b"[campaign]\nname = \"x"),
                      ("unknown table", None)):
    def _mk2(c, b=_bytes):
        text = b if b is not None else (c.f.campaign.read_text() + "\n[bogus]\nx = 1\n").encode()
        return _spec_bad(c, ("bad.toml",), text=text)
    case("campaign specs", f"spec {_name} refused")(_mk2)
case("campaign specs", "[vary] a 100-1000 km depth command: refused or warned")(
    lambda c: refused_or_warned(_camp(c, spec=c.f.spec("deep", vary='"command.size_m" = { uniform = [1e5, 1e6] }')),
                                ("warn", "rated", "envelope", "beyond", "exceeds")))
case("campaign specs", "[grid] key also in [vary] refused")(
    lambda c: _spec_bad(c, ("hydrodynamic",), grid='"plant.scale.hydrodynamic" = [1.0]'))


# ---- campaign stores ----

def _damage_part(store: Path, how: str) -> Path:
    part = min((store / "parts").glob("*.parquet"))
    data = part.read_bytes()
    part.write_bytes({"truncated": data[: len(data) // 2], "empty": b"", "text": b"not parquet at all\n" * 10}[how])
    (store / "results.parquet").unlink(missing_ok=True)
    return part


for _how in ("truncated", "empty", "text"):
    @case("campaign stores", f"resume with a {_how} part: redone, and says which")
    def _resume_damaged(c: Ctx, how=_how) -> Verdict:
        s = c.f.copy_store("damaged")
        part = _damage_part(s, how)
        p = c.r.run(c.r.cli("campaign", "run", c.f.campaign, "--out", s))

        def check(p):
            rows = c.f.rows(s / "results.parquet")
            if isinstance(rows, str):
                return rows
            if len(rows) != 4:
                return f"{len(rows)} rows, expected 4"
            return None if part.name in p.err + p.out else f"does not name {part.name}"
        return succeeds(p, check)

    @case("report and replay", f"report with a {_how} part: names what it skipped")
    def _report_damaged(c: Ctx, how=_how) -> Verdict:
        s = c.f.copy_store("damaged")
        part = _damage_part(s, how)
        p = c.r.run(c.r.cli("campaign", "report", s))
        v = _common(p)
        if v:
            return v
        if p.rc == 2:
            return bad_input(p, (part.name,))
        return succeeds(p, lambda p: None if part.name in p.err + p.out else f"does not name {part.name}")


for _file, _text in (("campaign.json", "{not json"), ("campaign.json", ""), ("campaign.json", "[]"),
                     ("spec.toml", "[campaign\n"), ("spec.toml", ""), ("spec.toml", b"\xff\xfe")):
    for _action in ("run", "report", "replay"):
        @case("campaign stores", f"{_action} with {_file} = {_text!r}")
        def _corrupt(c: Ctx, file=_file, text=_text, action=_action) -> Verdict:
            s = c.f.copy_store("corrupt")
            (s / file).write_bytes(text if isinstance(text, bytes) else text.encode())
            argv = {"run": ("run", c.f.campaign, "--out", s), "report": ("report", s), "replay": ("replay", s, "0")}[action]
            p = c.r.run(c.r.cli("campaign", *argv))
            v = _common(p)
            if v:
                return v
            if p.rc == 2:
                return bad_input(p, (file,))
            return succeeds(p)  # a command that does not need the file may go on


def _run_then_edit_base(c: Ctx, name: str):
    """A campaign on a copy of the base scenario, run to the end into c.tmp / "o", then that copy
    edited: (the spec, None), or (None, the first run's verdict) if the first run failed."""
    scen = c.tmp / "base.toml"
    shutil.copy(c.f.scenario, scen)
    spec = c.f.spec(name, scenario=str(scen))
    first = _camp(c, spec=spec)
    if first.rc != 0:
        return None, succeeds(first)
    scen.write_text(scen.read_text().replace("size_m = 2.0", "size_m = 3.0"))
    return spec, None


@case("campaign stores", "resume after the base scenario was edited: refused or redone")
def _edited_base(c: Ctx) -> Verdict:
    spec, failed = _run_then_edit_base(c, "edb")
    if failed:
        return failed
    (c.tmp / "o" / "results.parquet").unlink(missing_ok=True)
    p = _camp(c, spec=spec)
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p, ("scenario",))
    fresh = _camp(c, "--out", c.tmp / "fresh", spec=spec)
    a, b = c.f.rows(c.tmp / "o" / "results.parquet"), c.f.rows(c.tmp / "fresh" / "results.parquet")
    if fresh.rc != 0 or isinstance(a, str) or isinstance(b, str):
        return "other", f"cannot compare: {fresh.tail(100)} {a if isinstance(a, str) else ''}"
    return ("ok", "redone") if a == b else ("wrong-result", "resume kept rows of the old base scenario without a word")


@case("campaign stores", "resume after an edited spec.toml in the folder")
def _edited_spec_run(c: Ctx) -> Verdict:
    s = c.f.copy_store("eds")
    (s / "spec.toml").write_text((s / "spec.toml").read_text().replace("episodes = 4", "episodes = 6"))
    p = c.r.run(c.r.cli("campaign", "run", c.f.campaign, "--out", s))
    return ok_or_bad_input(p, lambda p: None if "spec.toml" in p.out + p.err else "edited spec.toml not noticed")


@case("report and replay", "replay after the base scenario was edited says it differs")
def _replay_edited(c: Ctx) -> Verdict:
    spec, failed = _run_then_edit_base(c, "edr")
    if failed:
        return failed
    p = c.r.run(c.r.cli("campaign", "replay", c.tmp / "o", "1"))
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p)
    said = re.search(r"differ|mismatch|not match|changed|edited", p.out + p.err, re.IGNORECASE)
    return ("ok", "said") if said else ("wrong-result", "replayed another episode without a word")


@case("report and replay", "report and replay after spec.toml was edited in the folder")
def _replay_edited_spec(c: Ctx) -> Verdict:
    s = c.f.copy_store("eds2")
    (s / "spec.toml").write_text((s / "spec.toml").read_text().replace("[0.9, 1.1]", "[1.5, 1.6]"))
    p = c.r.run(c.r.cli("campaign", "replay", s, "1"))
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p)
    said = re.search(r"differ|mismatch|not match|changed|edited|digest", p.out + p.err, re.IGNORECASE)
    return ("ok", "said") if said else ("wrong-result", "used the edited spec.toml unchecked")


def _edit_rows(c: Ctx, s: Path, edit: str) -> Proc:
    """Add a part holding the first part's rows changed by ``edit`` (Python on a list of dicts ``rows``)."""
    code = (f"import pyarrow as pa, pyarrow.parquet as pq, glob\nf = sorted(glob.glob({str(s / 'parts' / '*.parquet')!r}))[0]\n"
            f"rows = pq.read_table(f).to_pylist()\n{edit}\n"
            f"pq.write_table(pa.Table.from_pylist(rows), {str(s / 'parts' / 'part-000-0009999-1-1.parquet')!r})")
    return c.r.py(code)


for _name, _edit, _word in (
        ("an out-of-range episode", "rows = [dict(rows[0], episode=99)]", "99"),
        ("a row of a grid point that does not exist", "rows = [dict(rows[0], grid=7)]", "7"),
        ("a duplicate row that disagrees", "rows = [dict(rows[0], settling_time_s=123.0)]", "disagree"),
        ("a null drawn value", "rows = [dict(r, **{'vary.plant.scale.hydrodynamic': None}) for r in rows]; import os; os.remove(f)", None),
        ("a string metric", "rows = [dict(r, settling_time_s='abc') for r in rows]; import os; os.remove(f)", None),
        ("a missing column", "rows = [{k: v for k, v in r.items() if k != 'status'} for r in rows]; import os; os.remove(f)", None)):
    @case("report and replay", f"report with {_name}")
    def _report_rows(c: Ctx, edit=_edit, word=_word, name=_name) -> Verdict:
        s = c.f.copy_store("rows")
        w = _edit_rows(c, s, edit)
        if w.rc != 0:
            return "other", f"could not write the part: {w.tail(200)}"
        p = c.r.run(c.r.cli("campaign", "report", s))
        v = _common(p)
        if v:
            return v
        if p.rc == 2:
            return bad_input(p)
        if word is None:  # the issue asks for no traceback here; the report may use or skip the row
            return succeeds(p)
        said = re.search(r"skip|ignor|out of range|invalid|disagree|conflict|damaged|differ", p.out + p.err, re.IGNORECASE)
        return succeeds(p, lambda p: None if said else f"{name} taken without a word")


# ---- output files ----

@case("output files", "run honours umask 022 (0644)")
def _umask(c: Ctx) -> Verdict:
    p = _run(c, "--duration", "2", "--csv", umask=0o022)

    def check(p):
        modes = {f.name: oct(stat.S_IMODE(f.stat().st_mode)) for f in (c.tmp / "out").iterdir()}
        bad = {k: m for k, m in modes.items() if m != "0o644"}
        return f"modes {bad}" if bad else None
    return succeeds(p, check)


@case("output files", "openloop and campaign honour umask 002 (0664)")
def _umask2(c: Ctx) -> Verdict:
    for argv in (c.r.cli("openloop", "--duration", "1", "--out", c.tmp / "ol.csv"),
                 c.r.cli("campaign", "run", c.f.campaign, "--out", c.tmp / "o")):
        p = c.r.run(argv, umask=0o002)
        if p.rc != 0:
            return succeeds(p)
    files = [c.tmp / "ol.csv"] + [f for f in (c.tmp / "o").rglob("*") if f.is_file()]
    bad = {str(f.relative_to(c.tmp)): oct(stat.S_IMODE(f.stat().st_mode)) for f in files
           if stat.S_IMODE(f.stat().st_mode) != 0o664}
    return ("wrong-result", f"modes {dict(list(bad.items())[:4])}") if bad else ("ok", "")


@case("output files", "run --out '' refused")
def _out_empty(c: Ctx) -> Verdict:
    return bad_input(c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--out", "")), ("--out",))


@case("output files", "openloop --out '' refused")
def _ol_empty(c: Ctx) -> Verdict:
    return bad_input(c.r.run(c.r.cli("openloop", "--duration", "1", "--out", "")), ("--out",))


@case("output files", "openloop --out FIFO refused and the FIFO kept")
def _fifo(c: Ctx) -> Verdict:
    f = c.tmp / "fifo"
    os.mkfifo(f)
    v = bad_input(_ol(c, "--duration", "1", "--out", f), ("fifo",))
    if not stat.S_ISFIFO(f.lstat().st_mode):
        return "wrong-result", "the FIFO was replaced by a file"
    return v


@case("output files", "openloop --out a character device refused and kept")
def _chardev(c: Ctx) -> Verdict:
    f = c.tmp / "nulldev"
    try:
        os.mknod(f, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    except OSError as e:
        return "other", f"cannot make a device node here: {e}"
    v = bad_input(_ol(c, "--duration", "1", "--out", f), ("nulldev",))
    if not stat.S_ISCHR(f.lstat().st_mode):
        return "wrong-result", "the device was replaced by a file"
    return v


@case("output files", "run --out a FIFO refused")
def _run_fifo(c: Ctx) -> Verdict:
    f = c.tmp / "fifo"
    os.mkfifo(f)
    return bad_input(c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--out", f)), ("fifo",))


@case("output files", "run --csv when NAME.csv is a FIFO: refused, FIFO kept")
def _run_fifo_member(c: Ctx) -> Verdict:
    (c.tmp / "out").mkdir()
    f = c.tmp / "out" / "adv.csv"
    os.mkfifo(f)
    p = _run(c, "--duration", "2", "--csv", "--no-record")
    if not stat.S_ISFIFO(f.lstat().st_mode):
        return "wrong-result", "the FIFO was replaced by a file"
    return bad_input(p, ("adv.csv",))


@case("output files", "--no-record keeps or names the earlier recording")
def _no_record(c: Ctx) -> Verdict:
    first = _run(c, "--duration", "2")
    if first.rc != 0 or not (c.tmp / "out" / "adv.rrd").exists():
        return succeeds(first, lambda p: "no recording")
    p = _run(c, "--duration", "2", "--no-record")
    gone = not (c.tmp / "out" / "adv.rrd").exists()
    return succeeds(p, lambda p: "earlier recording deleted without a word" if gone and not re.search(
        r"adv\.rrd|recording", p.out.split("wrote")[0] + p.err) else None)


@case("output files", "run --out a read-only mount: one line, nothing simulated")
def _ro(c: Ctx) -> Verdict:
    with Mount(c.tmp / "ro", read_only=True) as m:
        p = c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--out", m / "x"))
    return io_or_bad(p, m)


def io_or_bad(p: Proc, path: Path) -> Verdict:
    """Before the run (read-only folder): bad input or an I/O status, one line naming the path."""
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p, (str(path),))
    return io_error(p, path)


@case("output files", "openloop --out on a read-only mount")
def _ro_ol(c: Ctx) -> Verdict:
    with Mount(c.tmp / "ro", read_only=True) as m:
        p = _ol(c, "--duration", "1", "--out", m / "o.csv")
    return io_or_bad(p, m)


@case("output files", "campaign --out on a read-only mount")
def _ro_camp(c: Ctx) -> Verdict:
    with Mount(c.tmp / "ro", read_only=True) as m:
        p = _camp(c, "--out", m / "c")
    return io_or_bad(p, m)


@case("output files", "report of a store on a read-only mount")
def _ro_report(c: Ctx) -> Verdict:
    m = c.tmp / "rostore"
    shutil.copytree(c.f.store, m)
    subprocess.run(["mount", "--bind", str(m), str(m)], check=True, capture_output=True)
    subprocess.run(["mount", "-o", "remount,bind,ro", str(m)], check=True, capture_output=True)
    try:
        p = c.r.run(c.r.cli("campaign", "report", m))
    finally:
        subprocess.run(["umount", "-l", str(m)], check=False, capture_output=True)
    v = _common(p)
    if v:
        return v
    if p.rc == 0:
        return "ok", "report printed"
    return io_or_bad(p, m)


@case("output files", "run onto a full 64k tmpfs (recording): I/O error naming the file")
def _full_run(c: Ctx) -> Verdict:
    with Mount(c.tmp / "full", "64k") as m:
        p = c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--out", m))
        left = leftovers(m)
    v = io_error(p, m)
    return ("other", f"left {left}") if v[0] == "ok" and left else v


@case("output files", "openloop onto a full 64k tmpfs")
def _full_ol(c: Ctx) -> Verdict:
    with Mount(c.tmp / "full", "64k") as m:
        p = _ol(c, "--duration", "30", "--out", m / "o.csv")
        left = leftovers(m)
    v = io_error(p, m)
    return ("other", f"left {left}") if v[0] == "ok" and left else v


@case("output files", "campaign onto a full 16k tmpfs")
def _full_camp(c: Ctx) -> Verdict:
    with Mount(c.tmp / "full", "16k") as m:
        p = _camp(c, "--out", m / "c", spec=c.f.spec("fullc", episodes=6))
    return io_error(p, m)


@case("output files", "study onto a full 64k tmpfs")
def _full_study(c: Ctx) -> Verdict:
    with Mount(c.tmp / "full", "64k") as m:
        p = _study(c, "paper", "--controllers", "pid", "--plants", "linear", "--out", m / "s")
    return io_error(p, m)


@case("output files", "replay onto a full tmpfs store")
def _full_replay(c: Ctx) -> Verdict:
    with Mount(c.tmp / "full", "96k") as m:
        for f in c.f.store.rglob("*"):
            if f.is_file() and "replays" not in f.parts:
                (m / f.relative_to(c.f.store)).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy(f, m / f.relative_to(c.f.store))
        with open(m / "filler", "wb") as fh:  # leave about 8 kB
            try:
                fh.write(b"\0" * (96 * 1024))
            except OSError:
                pass
        p = c.r.run(c.r.cli("campaign", "replay", m, "0"))
    return io_error(p, m)


# ---- signals ----

def _signal_case(c: Ctx, argv, sig: int, *, wait_for: Callable[[], bool] | None = None, delay_s: float = 2.5,
                 group: bool = False, timeout_s: float = 60) -> tuple[Proc, bool]:
    """Start ``argv``, wait for ``wait_for`` (or ``delay_s``), send ``sig``; (result, signalled in time)."""
    p = c.r.start(argv)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 40 and p.poll() is None:
        if wait_for is not None and wait_for():
            break
        if wait_for is None and time.monotonic() - t0 >= delay_s:
            break
        time.sleep(0.05)
    alive = p.poll() is None
    if alive:
        try:
            (os.killpg if group else os.kill)(p.pid, sig)
        except OSError:
            alive = False
    return c.r.finish(p, timeout_s, grace_s=8.0), alive


def _interrupt_verdict(p: Proc, sig: int, alive: bool, folder: Path, extra=None) -> Verdict:
    if not alive:
        return "other", f"the command ended before the signal (exit {p.rc}): {p.tail(200)}"
    v = _common(p)
    if v:
        return v
    want = 128 + sig
    if p.rc != want:
        return "wrong-status", f"exit {p.rc}, expected {want}: {p.tail(200)}"
    left = leftovers(folder)
    if left:
        return "wrong-result", f"left {left[:3]}"
    if extra:
        why = extra()
        if why:
            return "wrong-result", why
    return "ok", ""


SIGS = {"SIGINT": signal.SIGINT, "SIGTERM": signal.SIGTERM, "SIGHUP": signal.SIGHUP}

for _sn, _sig in SIGS.items():
    @case("signals", f"{_sn} to run: status, no .part, partial JSON kept")
    def _sig_run(c: Ctx, sig=_sig) -> Verdict:
        p, alive = _signal_case(c, c.r.cli("run", c.f.scenario, "--duration", "4000", "--out", c.tmp / "o"), sig)
        return _interrupt_verdict(p, sig, alive, c.tmp / "o",
                                  lambda: None if json_status(c.tmp / "o" / "adv.json") == "interrupted" else "no interrupted JSON kept")

    @case("signals", f"{_sn} to openloop: status, no .part, CSV kept")
    def _sig_ol(c: Ctx, sig=_sig) -> Verdict:
        p, alive = _signal_case(c, c.r.cli("openloop", "--duration", "5000", "--out", c.tmp / "o" / "ol.csv"), sig, delay_s=3.0)
        return _interrupt_verdict(p, sig, alive, c.tmp / "o",
                                  lambda: None if (c.tmp / "o" / "ol.csv").exists() else "no CSV kept")

    @case("signals", f"{_sn} to study: status, then the rerun completes")
    def _sig_study(c: Ctx, sig=_sig) -> Verdict:
        argv = c.r.cli("study", "paper", "--controllers", "pid,mrac", "--plants", "linear,nonlinear", "--out", c.tmp / "s")
        p, alive = _signal_case(c, argv, sig, delay_s=3.0)

        def rerun():
            q = c.r.run(argv, 180)
            return None if q.rc == 0 else f"rerun exit {q.rc}: {q.tail(150)}"
        return _interrupt_verdict(p, sig, alive, c.tmp / "s", rerun)


@case("signals", "SIGKILL to run: no truncated file under a final name")
def _kill_run(c: Ctx) -> Verdict:
    p, _ = _signal_case(c, c.r.cli("run", c.f.scenario, "--duration", "4000", "--out", c.tmp / "o"), signal.SIGKILL)
    if p.leaked:
        return "leak", str(p.leaked[:2])
    js = c.tmp / "o" / "adv.json"
    if js.exists() and json_status(js) is None:
        return "wrong-result", "truncated adv.json"
    q = c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--out", c.tmp / "o"))
    return succeeds(q)


class CampaignSignals:
    """A 384-episode campaign (long enough to signal), and its uninterrupted rows, computed once."""
    _ref: ClassVar[dict] = {}

    @staticmethod
    def spec(c: Ctx) -> Path:
        return c.f.spec("sig", episodes=384, duration=20.0)

    @classmethod
    def reference(cls, c: Ctx):
        if "rows" not in cls._ref:
            out = c.r.work / "sig-reference"
            shutil.rmtree(out, ignore_errors=True)
            p = c.r.run(c.r.cli("campaign", "run", cls.spec(c), "--out", out, "--workers", "2"), 240)
            cls._ref["rows"] = c.f.rows(out / "results.parquet") if p.rc == 0 else f"reference run failed: {p.tail(200)}"
        return cls._ref["rows"]


def _campaign_signal(c: Ctx, sig: int, *, group: bool, workers: int = 2, backend: str = "local",
                     rerun: bool = True) -> Verdict:
    out = c.tmp / "o"
    argv = c.r.cli("campaign", "run", CampaignSignals.spec(c), "--out", out, "--workers", workers, "--backend", backend)
    p, alive = _signal_case(c, argv, sig, group=group, wait_for=lambda: bool(parts_written(out)),
                            timeout_s=90)
    if sig == signal.SIGKILL:
        if not alive:
            return "other", f"ended before the signal (exit {p.rc}): {p.tail(200)}"
        if p.leaked:
            return "leak", f"{len(p.leaked)} left after SIGKILL of the parent: {p.leaked[:3]}"
        return "ok", ""
    parts_kept = parts_written(out)

    def finish():
        if not [x for x in parts_kept if x.startswith("parts")]:
            return "no finished part kept"
        if not rerun:
            return None
        q = c.r.run(argv, 240)
        if q.rc != 0:
            return f"rerun exit {q.rc}: {q.tail(150)}"
        ref, got = CampaignSignals.reference(c), c.f.rows(out / "results.parquet")
        if isinstance(ref, str) or isinstance(got, str):
            return ref if isinstance(ref, str) else got
        return None if ref == got else f"rerun differs from an uninterrupted run ({len(got)} vs {len(ref)} rows)"
    return _interrupt_verdict(p, sig, alive, out, finish)


for _trial in (1, 2):
    case("signals", f"Ctrl-C (SIGINT to the group), campaign --workers 2, trial {_trial}")(
        lambda c, t=_trial: _campaign_signal(c, signal.SIGINT, group=True, rerun=t == 1))
    case("signals", f"SIGTERM to the group, campaign --workers 2, trial {_trial}")(
        lambda c, t=_trial: _campaign_signal(c, signal.SIGTERM, group=True, rerun=t == 1))
case("signals", "SIGINT to the parent only, campaign --workers 2")(lambda c: _campaign_signal(c, signal.SIGINT, group=False, rerun=False))
case("signals", "SIGTERM to the parent only, campaign --workers 2")(lambda c: _campaign_signal(c, signal.SIGTERM, group=False, rerun=False))
case("signals", "SIGHUP to the parent, campaign --workers 2")(lambda c: _campaign_signal(c, signal.SIGHUP, group=False, rerun=False))
for _trial in (1, 2):
    case("signals", f"SIGKILL to the parent, campaign --workers 2: workers die too, trial {_trial}")(
        lambda c: _campaign_signal(c, signal.SIGKILL, group=False))
case("signals", "SIGINT, campaign --workers 1")(lambda c: _campaign_signal(c, signal.SIGINT, group=False, workers=1, rerun=False))
case("signals", "SIGINT, campaign --backend ray")(
    lambda c: _campaign_signal(c, signal.SIGINT, group=False, backend="ray", rerun=False))
case("signals", "SIGTERM, campaign --backend ray")(
    lambda c: _campaign_signal(c, signal.SIGTERM, group=False, backend="ray", rerun=False))
for _trial in (1, 2):
    case("signals", f"SIGKILL, campaign --backend ray: raylet and gcs_server die too, trial {_trial}")(
        lambda c: _campaign_signal(c, signal.SIGKILL, group=False, backend="ray"))


# ---- the Python API ----

API_CASES = [
    ("RemusPlant(5)", "error", "from auv_sim import RemusPlant\nRemusPlant(5)"),
    ("RemusPlant(None)", "error", "from auv_sim import RemusPlant\nRemusPlant(None)"),
    ("RemusPlant('nosuch')", "error", "from auv_sim import RemusPlant\nRemusPlant('nosuch')"),
    ("RemusPlant(timestep_s='0.01')", "error", "from auv_sim import RemusPlant\nRemusPlant(timestep_s='0.01')"),
    ("RemusPlant(timestep_s=-1)", "error", "from auv_sim import RemusPlant\nRemusPlant(timestep_s=-1.0)"),
    ("RemusPlant(backend='gpu')", "error", "from auv_sim import RemusPlant\nRemusPlant(backend='gpu')"),
    ("plant.step('a')", "error", "from auv_sim import RemusPlant\np = RemusPlant()\np.step('a')"),
    ("plant.step(nan)", "error", "from auv_sim import RemusPlant\np = RemusPlant()\np.step(float('nan'))"),
    ("plant.step(0, n_steps=-1)", "error", "from auv_sim import RemusPlant\np = RemusPlant()\np.step(0.0, n_steps=-1)"),
    ("plant.step(0, n_steps=1.5)", "error", "from auv_sim import RemusPlant\np = RemusPlant()\np.step(0.0, n_steps=1.5)"),
    ("plant.step(0, n_steps='2')", "error", "from auv_sim import RemusPlant\np = RemusPlant()\np.step(0.0, n_steps='2')"),
    ("numpy plant stepped after close()", "raise",
     "from auv_sim import RemusPlant\np = RemusPlant(backend='numpy')\np.close()\ns = p.step(0.0, 500)\nnote = f'stepped on: depth {p.data.qpos[2]:.2f} m'"),
    ("native plant stepped after close()", "raise",
     "from auv_sim import RemusPlant\np = RemusPlant(backend='native')\np.close()\ns = p.step(0.0, 500)\nnote = f'stepped on: depth {p.data.qpos[2]:.2f} m'"),
    ("numpy plant stepped after close(), another plant alive", "raise",
     ("from auv_sim import RemusPlant\np = RemusPlant(backend='numpy')\nq = RemusPlant(backend='numpy')\np.close()\n"
     "s = p.step(0.0, 500)\nnote = f'stepped on: depth {p.data.qpos[2]:.2f} m'")),
    ("native plant stepped after close(), another plant alive", "raise",
     ("from auv_sim import RemusPlant\np = RemusPlant(backend='native')\nq = RemusPlant(backend='native')\np.close()\n"
     "s = p.step(0.0, 500)\nnote = f'stepped on: depth {p.data.qpos[2]:.2f} m'")),
    ("plant stepped again after PlantDiverged", "raise", """
        from auv_sim import RemusPlant, PlantDiverged
        p = RemusPlant()
        p.disturbance_body[:] = 1e30
        try:
            p.step(0.0, 50)
            raise SystemExit('did not diverge')
        except PlantDiverged:
            pass
        p.disturbance_body[:] = 0.0
        s = p.step(0.0, 10)
        note = f'stepped on at t = {p.t:.2f}'
    """),
    ("plant steps after PlantDiverged and reset()", "ok", """
        from auv_sim import RemusPlant, PlantDiverged
        p = RemusPlant()
        p.disturbance_body[:] = 1e30
        try:
            p.step(0.0, 50)
        except PlantDiverged:
            pass
        p.disturbance_body[:] = 0.0
        p.reset()
        s = p.step(0.0, 10)
    """),
    ("run_openloop(plant, 'abc', 1)", "error", "from auv_sim import RemusPlant, run_openloop\np = RemusPlant()\nrun_openloop(p, 'abc', 1.0)"),
    ("run_openloop(plant, sched, '1')", "error", "from auv_sim import RemusPlant, run_openloop\np = RemusPlant()\nrun_openloop(p, [(0, 0.0)], '1')"),
    ("run_openloop(plant, sched, 0.015)", "ok", "from auv_sim import RemusPlant, run_openloop\np = RemusPlant()\nh = run_openloop(p, [(0, 0.0)], 0.015)"),
    ("run_openloop(None, sched, 1)", "error", "from auv_sim import run_openloop\nrun_openloop(None, [(0, 0.0)], 1.0)"),
    ("run_scenario('pid-step') (a name)", "error", "from auv_sim import run_scenario\nrun_scenario('pid-step')"),
    ("run_scenario(None)", "error", "from auv_sim import run_scenario\nrun_scenario(None)"),
    ("load_scenario(5)", "error", "from auv_sim import load_scenario\nload_scenario(5)"),
    ("load_scenario(None)", "error", "from auv_sim import load_scenario\nload_scenario(None)"),
    ("with_changes(scenario={'duration_s': '2'})", "error",
     "from auv_sim import load_scenario\nload_scenario('pid-step').with_changes(scenario={'duration_s': '2'})"),
    ("with_changes(scenario=5)", "error", "from auv_sim import load_scenario\nload_scenario('pid-step').with_changes(scenario=5)"),
    ("with_changes(nosuch={})", "error", "from auv_sim import load_scenario\nload_scenario('pid-step').with_changes(nosuch={})"),
    ("run_scenario at duration 40.01", "ok", """
        from auv_sim import load_scenario, run_scenario
        e = run_scenario(load_scenario('pid-step').with_changes(scenario={'duration_s': 40.01}))
        wrong = None if e.status in ('ok', 'not-settled') else e.status
    """),
    ("run_scenario at duration 11.01", "ok", """
        from auv_sim import load_scenario, run_scenario
        e = run_scenario(load_scenario('pid-step').with_changes(scenario={'duration_s': 11.01}))
    """),
    ("run_scenario at rate_hz 7 (period off the step)", "error", """
        from auv_sim import load_scenario, run_scenario
        run_scenario(load_scenario('pid-step').with_changes(controller={'settings': {'rate_hz': 7.0}}, scenario={'duration_s': 11.0}))
    """),
    ("run_scenario at rate_hz 0.05 (period > duration)", "raise", """
        from auv_sim import load_scenario, run_scenario
        e = run_scenario(load_scenario('pid-step').with_changes(controller={'settings': {'rate_hz': 0.05}}, scenario={'duration_s': 11.0}))
        note = e.status
        raise ValueError('ran: ' + e.status)  # either a clear refusal or a run is fine; the crash types are not
    """),
    ("make_controller('pid', model, {'kp': 1}) (SettingsError)", "error", """
        from auv_sim import make_controller, linear_model
        make_controller('pid', linear_model('prestero-table-9.3'), {'kp': 1.0})
    """),
    ("make_controller('pid', 'not a model')", "error", "from auv_sim import make_controller\nmake_controller('pid', 'not a model')"),
    ("make_controller('nosuch', model)", "error",
     "from auv_sim import make_controller, linear_model\nmake_controller('nosuch', linear_model('prestero-table-9.3'))"),
    ("linear_model(5)", "error", "from auv_sim import linear_model\nlinear_model(5)"),
    ("level_trim('nosuch')", "error", "from auv_sim import level_trim\nlevel_trim('nosuch')"),
    ("FinConfig(limit_rad=-1)", "error", "from auv_sim import FinConfig, RemusPlant\nRemusPlant(fin=FinConfig(limit_rad=-1.0)).step(0.1, 10)"),
    ("auv_sim.controllers imports", "ok", "import auv_sim.controllers"),
]
for _name, _expect, _body in API_CASES:
    case("python API", _name)(lambda c, b=_body, e=_expect: api(c.r.py(snippet(b), cwd=c.tmp), e))


@case("python API", "docs/controllers.md's first snippet runs (it was 'from auv_sim import linear')")
def _controllers_doc_snippet(c: Ctx) -> Verdict:
    text = (c.r.root / "docs/controllers.md").read_text()
    m = re.search(r"```python\n(.*?)```", text, re.DOTALL)
    if not m:
        return "other", "no python block in docs/controllers.md"
    return api(c.r.py(snippet(m.group(1)), cwd=c.tmp), "ok")


# ---- the dm_control suite ----

SUITE_PRE = """
from auv_sim import suite
env = suite.load('remus', 'depth_step', task_kwargs={'random': 0})
ts = env.reset()
"""
SUITE_CASES = [
    ("action of shape (1, 1) refused", "error", "env.step(np.zeros((1, 1)))"),
    ("action of shape (2,) refused", "error", "env.step(np.zeros(2))"),
    ("empty action refused", "error", "env.step(np.zeros(0))"),
    ("NaN action refused", "error", "env.step(np.array([np.nan]))"),
    ("string action refused", "error", "env.step(np.array(['a']))"),
    ("out-of-bounds action refused or clipped with a count", "error", """
        lim = env.action_spec().maximum[0]
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter('always')
            env.step(np.array([100.0 * lim]))
        counted = [n for o in (env.task, env.physics) for n in dir(o) if 'clip' in n.lower()
                   and isinstance(getattr(o, n, None), (int, float, np.integer)) and getattr(o, n) > 0]
        if w or counted:
            raise ValueError(f'clipped and counted: {counted} {[str(x.message) for x in w]}')
        note = 'out-of-bounds action taken without a word'
    """),
    ("Physics.copy() works and steps", "ok", "p2 = env.physics.copy()\np2.step()\nnote = type(p2).__name__"),
    ("unknown task refused", "error", "suite.load('remus', 'nosuch')"),
    ("unknown domain refused", "error", "suite.load('cartpole', 'swingup')"),
    ("task_kwargs random='x' refused", "error", "suite.load('remus', 'depth_step', task_kwargs={'random': 'x'})"),
    ("task_kwargs unknown key refused", "error", "suite.load('remus', 'depth_step', task_kwargs={'nosuch': 1})"),
    ("controller_policy(env, 'nosuch') refused", "error", "suite.controller_policy(env, 'nosuch')"),
    ("episode runs to the end with a policy", "ok", """
        pol = suite.controller_policy(env, 'pid')
        n = 0
        while not ts.last() and n < 20000:
            ts = env.step(pol(ts)); n += 1
        wrong = None if ts.last() else 'episode did not end'
    """),
]
for _name, _expect, _body in SUITE_CASES:
    case("suite", _name)(lambda c, b=_body, e=_expect: api(c.r.py(snippet(SUITE_PRE + textwrap.dedent(b)), cwd=c.tmp), e))


# ---- install: optional packages, packaged data ----

def _without(c: Ctx, module: str, *args: str) -> Proc:
    """The CLI with ``module`` made unimportable (a user who did not install that extra); a finder
    refuses it, since a None in sys.modules trips libraries that probe sys.modules (scipy)."""
    code = ("import sys\nclass Block:\n    def find_spec(self, name, path=None, target=None):\n"
            f"        if name.split('.')[0] == {module!r}:\n"
            "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
            "sys.meta_path.insert(0, Block())\nfrom auv_sim.cli import main\n"
            f"sys.exit(main({list(map(str, args))!r}))")
    return c.r.py(code)


@case("install", "nn-mrac without torch: runs, or one line saying what to install")
def _no_torch(c: Ctx) -> Verdict:
    p = _without(c, "torch", "run", "nn-mrac-step", "--duration", "12", "--no-record", "--out", c.tmp / "o")
    v = _common(p)
    if v:
        return v
    if p.rc == 2:
        return bad_input(p, ("pip install|[nn]",))
    return succeeds(p, status=(0, 1))


@case("install", "--backend ray without ray: one line saying what to install")
def _no_ray(c: Ctx) -> Verdict:
    return bad_input(_without(c, "ray", "campaign", "run", c.f.campaign, "--backend", "ray", "--out", c.tmp / "o"), ("ray",))


@case("install", "unknown campaign lists the shipped ones")
def _known_campaigns(c: Ctx) -> Verdict:
    return bad_input(c.r.run(c.r.cli("campaign", "run", "nosuch-campaign"), cwd=c.tmp), ("paper-robustness",))


@case("output files", "run JSON numbers rounded (no 11.380000000000711)")
def _json_round(c: Ctx) -> Verdict:
    p = _run(c, "--duration", "2", "--no-record")

    def check(p):
        text = (c.tmp / "out" / "adv.json").read_text()
        long = [x for x in re.findall(r"-?\d+\.\d+(?:e-?\d+)?", text) if len(re.sub(r"e.*|[-.]", "", x).lstrip("0")) > 12]
        return f"{len(long)} numbers with more than 12 digits, e.g. {long[:3]}" if long else None
    return succeeds(p, check)


# ---- the native library's cache ----

def _cache_case(c: Ctx, damage: Callable[[Path], None]) -> Verdict:
    cache = c.tmp / "cache"
    env = {"AUV_SIM_CACHE": str(cache)}
    first = c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--no-record", "--out", c.tmp / "o"), env=env)
    libs = sorted(cache.rglob("*.so"))
    if first.rc != 0 or not libs:
        return "other", f"no library built: {first.tail(150)}"
    for lib in libs:
        damage(lib)
    p = c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--no-record", "--out", c.tmp / "o"), env=env)
    code = "from auv_sim import RemusPlant\nprint(RemusPlant().backend)"
    q = c.r.py(code, env=env)
    return succeeds(p, lambda _: None if q.out.strip() == "native" else f"backend after: {q.out.strip() or q.tail(100)}")


case("native cache", "a truncated cached library is rebuilt")(
    lambda c: _cache_case(c, lambda f: f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])))
case("native cache", "an empty cached library is rebuilt")(lambda c: _cache_case(c, lambda f: f.write_bytes(b"")))
case("native cache", "a garbage cached library is rebuilt")(lambda c: _cache_case(c, lambda f: f.write_bytes(os.urandom(4096))))


@case("native cache", "AUV_SIM_CACHE is a file: falls back with a word, or one line")
def _cache_file(c: Ctx) -> Verdict:
    f = c.tmp / "cachefile"
    f.write_text("x")
    p = c.r.run(c.r.cli("run", c.f.scenario, "--duration", "2", "--no-record", "--out", c.tmp / "o"), env={"AUV_SIM_CACHE": str(f)})
    return ok_or_bad_input(p)


# -- driver --------------------------------------------------------------------------------------

def main(argv=None) -> int:
    here = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=here, help="the checkout to drive (default: this one)")
    ap.add_argument("--python", default=None, help="its interpreter (default ROOT/.venv/bin/python)")
    ap.add_argument("--json", type=Path, default=Path("adversarial.json"), help="where to write every case")
    ap.add_argument("--surface", action="append", help="only these surfaces (repeatable)")
    ap.add_argument("--case", default=None, help="only cases whose name contains this text")
    ap.add_argument("--list", action="store_true", help="list the cases and stop")
    ap.add_argument("--diff", nargs=2, type=Path, metavar=("BEFORE", "AFTER"),
                    help="compare two JSON files of earlier runs (no run): counts per surface, cases that changed")
    args = ap.parse_args(argv)
    if args.diff:
        print(diff(*(json.loads(p.read_text())["cases"] for p in args.diff)))
        return 0
    root = args.root.resolve()
    python = args.python or str(root / ".venv/bin/python")
    cases = [k for k in CASES if (not args.surface or k.surface in args.surface) and (not args.case or args.case in k.name)]
    if args.list:
        for k in cases:
            print(f"{k.surface:18s} {k.name}")
        print(f"{len(cases)} cases")
        return 0
    results = []
    t_all = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="auv-adversarial-") as tmp:
        work = Path(tmp)
        runner = Runner(root, python, work)
        fx = Fixtures(runner)
        if fx.store_run.rc != 0:
            print(f"the fixture campaign failed: {fx.store_run.tail(500)}", file=sys.stderr)
            return 2
        for n, k in enumerate(cases):
            d = work / f"case{n:03d}"
            d.mkdir()
            t0 = time.monotonic()
            try:
                outcome, note = k.fn(Ctx(runner, fx, d))
            except Exception as e:  # noqa: BLE001 - a harness fault is reported, not fatal
                outcome, note = "other", f"harness: {type(e).__name__}: {e}"
            secs = time.monotonic() - t0
            results.append({"surface": k.surface, "case": k.name, "outcome": outcome, "note": note, "seconds": round(secs, 1)})
            print(f"[{n + 1:3d}/{len(cases)}] {outcome:12s} {k.surface}: {k.name} ({secs:.1f} s)"
                  + (f"\n      {note[:220]}" if outcome != "ok" and note else ""), flush=True)
            shutil.rmtree(d, ignore_errors=True)
    print()
    print(table(results))
    print(f"\n{len(results)} cases in {time.monotonic() - t_all:.0f} s; root {root}, python {python}")
    args.json.write_text(json.dumps({"root": str(root), "python": python, "cases": results}, indent=1) + "\n")
    print(f"every case: {args.json}")
    return 0 if all(r["outcome"] == "ok" for r in results) else 1


def table(results: list[dict]) -> str:
    """Markdown table per surface: cases and each outcome's count, and the total."""
    surfaces = list(dict.fromkeys(r["surface"] for r in results))
    head = "| surface | cases | " + " | ".join(OUTCOMES) + " |"
    lines = [head, "|---|---:|" + "---:|" * len(OUTCOMES)]
    for s in surfaces + ["total"]:
        rs = [r for r in results if s == "total" or r["surface"] == s]
        lines.append(f"| {s} | {len(rs)} | " + " | ".join(str(sum(r['outcome'] == o for r in rs)) for o in OUTCOMES) + " |")
    return "\n".join(lines)


def diff(before: list[dict], after: list[dict]) -> str:
    """Per surface: cases and ok before -> after, then every case whose outcome changed or is new."""
    old = {(r["surface"], r["case"]): r for r in before}
    new = {(r["surface"], r["case"]): r for r in after}
    surfaces = list(dict.fromkeys([k[0] for k in old] + [k[0] for k in new]))
    lines = ["| surface | cases before | not ok before | cases after | not ok after |", "|---|---:|---:|---:|---:|"]
    for s in surfaces + ["total"]:
        a = [r for k, r in old.items() if s in ("total", k[0])]
        b = [r for k, r in new.items() if s in ("total", k[0])]
        lines.append(f"| {s} | {len(a)} | {sum(r['outcome'] != 'ok' for r in a)} | {len(b)} | "
                     f"{sum(r['outcome'] != 'ok' for r in b)} |")
    changed = [(k, old.get(k, {}).get("outcome", "(new)"), r["outcome"], r["note"]) for k, r in new.items()
               if old.get(k, {}).get("outcome") != r["outcome"]]
    lines += ["", f"{len(changed)} cases changed:"]
    lines += [f"  {o:12s} -> {n:12s} {k[0]}: {k[1]}" + (f"  [{note[:120]}]" if n != "ok" else "")
              for k, o, n, note in sorted(changed, key=lambda x: (x[2] == "ok", x[0]))]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
