"""Running campaigns under signals and failures, with real processes: an interrupt to the process group
exits 130 / 143 keeping the finished parts (the rerun equals an uninterrupted run); workers, and a
local Ray, die with a SIGKILLed parent; a dead worker or Ray node costs only a retry; the worker count
is capped at what is useful; Ray addresses fail in one line."""

import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_sim.cli import main
from auv_sim.experiments import campaign as C
from auv_sim.experiments import campaign_run as R
from auv_sim.experiments import campaign_store as S
from auv_sim.experiments import campaign_workers as W

# a worker pool needs two usable CPUs: on one, --workers 2 is capped to 1 and runs in-process
NEEDS_TWO_CPUS = pytest.mark.skipif(W.usable_cpus() < 2, reason="the pool's signal paths need 2 usable CPUs")

linux_only = pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads the process tree from /proc")

SPEC = """[campaign]
name = "sig"
scenario = "pid-step"
episodes = {episodes}
seed = 5
duration_s = 12.0
[vary]
"plant.scale.hydrodynamic" = {{ uniform = [0.7, 1.3] }}
[grid]
scenario = ["pid-step", "lqr-step"]
"""
CHUNK = 4  # small chunks, so that a signal finds some stored and some running
ENV = {**os.environ, "MUJOCO_GL": "disable"}


def spec(folder: Path, episodes: int) -> Path:
    p = folder / "spec.toml"
    p.write_text(SPEC.format(episodes=episodes))
    return p


def rows(folder: Path) -> list[dict]:
    table = S.Store(folder).table()
    return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items() if k != "wall_s"}
            for r in table.to_pylist()]


_started: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_strays():
    """A failed test leaves no campaign running behind it."""
    yield
    while _started:
        proc = _started.pop()
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()


def cli(args: list, cwd: Path) -> subprocess.Popen:
    """``auv-sim ARGS`` (chunks of CHUNK episodes) in a process group of its own, as a shell starts it."""
    code = ("import functools, sys; from auv_sim.experiments import campaign_run as R; "
            f"R.run_campaign = functools.partial(R.run_campaign, chunk={CHUNK}); "
            f"from auv_sim.cli import main; sys.exit(main({[str(a) for a in args]!r}))")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=cwd, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    _started.append(proc)
    return proc


def wait_for_parts(proc: subprocess.Popen, out: Path, n: int = 1) -> None:
    deadline = time.monotonic() + 120
    while len(list(out.glob("parts/*.parquet"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no part stored in 120 s"
        time.sleep(0.01)


def descendants(pid: int) -> dict[int, str]:
    """The live processes below ``pid`` (pid: start time, so that a reused pid is not mistaken)."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                kids.setdefault(int(_stat(int(d))[1]), []).append(int(d))
            except (OSError, IndexError):
                pass
    out, todo = {}, [pid]
    while todo:
        for k in kids.get(todo.pop(), []):
            out[k] = _stat(k)[19]
            todo.append(k)
    return out


def _stat(pid: int) -> list[str]:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()


def alive(procs: dict[int, str], within_s: float = 10.0) -> list[int]:
    """Those of ``procs`` (from :func:`descendants`) still running after up to ``within_s``."""
    deadline = time.monotonic() + within_s
    while True:
        left = []
        for pid, start in procs.items():
            try:
                st = _stat(pid)
            except OSError:
                continue
            if st[19] == start and st[0] != "Z":
                left.append(pid)
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.1)


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """An uninterrupted run of the 40-episode spec, one process."""
    folder = tmp_path_factory.mktemp("full")
    p = spec(folder, 40)
    R.run_campaign(C.load_campaign(p), folder / "out", workers=1, progress=False)
    return p, rows(folder / "out")


@NEEDS_TWO_CPUS
@linux_only
@pytest.mark.parametrize("trial", range(4))
def test_an_interrupt_to_the_group_exits_cleanly_and_the_rerun_completes(tmp_path, full, trial):
    """Ctrl-C (SIGINT) and ``kill -TERM -PGID`` reach the workers too; they leave it to the parent,
    which stores what finished, stops them and exits 128 + signal. Once: BrokenProcessPool, exit 1."""
    p, reference = full
    signum = (signal.SIGINT, signal.SIGTERM)[trial % 2]
    out = tmp_path / "out"
    proc = cli(["campaign", "run", p, "--out", out, "--workers", 2], tmp_path)
    wait_for_parts(proc, out)
    time.sleep(random.Random(trial).uniform(0, 0.5))
    workers = descendants(proc.pid)
    os.killpg(proc.pid, signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "BrokenProcessPool" not in err, err
    assert err.strip().splitlines()[-1].startswith(f"auv-sim: interrupted by {signal.Signals(signum).name}; "), err
    assert not alive(workers), "a worker outlived the interrupted campaign"
    stored = len(S.Store(out).done())
    assert 0 < stored < 80 and not list(out.rglob("*.part")) and not (out / "results.parquet").exists()
    assert f"{stored} of 80 episodes are stored" in err
    rerun = cli(["campaign", "run", p, "--out", out, "--workers", 2], tmp_path)
    _, err = rerun.communicate(timeout=300)
    assert rerun.returncode == 0, err
    assert f"{80 - stored} episodes to run on 2 workers ({stored} already stored" in err
    assert rows(out) == reference


@NEEDS_TWO_CPUS
@linux_only
@pytest.mark.parametrize("backend", ["local", "ray"])
def test_workers_die_with_a_sigkilled_parent(tmp_path, backend):
    """SIGKILL leaves no handler to run: the workers (a parent-death signal) and a local Ray's
    raylet, GCS, agents and workers (the watchdog) must go by themselves."""
    if backend == "ray":
        pytest.importorskip("ray", reason="the ray extra is not installed (CI installs it)")
    out = tmp_path / "out"
    proc = cli(["campaign", "run", spec(tmp_path, 40), "--out", out, "--workers", 2, "--backend", backend], tmp_path)
    wait_for_parts(proc, out)
    helpers = descendants(proc.pid)
    assert len(helpers) >= 2, helpers
    proc.kill()
    proc.communicate(timeout=30)
    assert not alive(helpers), f"still running after the parent's SIGKILL: {alive(helpers, 0)}"


@NEEDS_TWO_CPUS
@linux_only
def test_sighup_of_the_parent_stops_the_workers(tmp_path):
    """A closed terminal (SIGHUP to the parent alone): the parent stops as on SIGTERM (129)."""
    out = tmp_path / "out"
    proc = cli(["campaign", "run", spec(tmp_path, 40), "--out", out, "--workers", 2], tmp_path)
    wait_for_parts(proc, out)
    helpers = descendants(proc.pid)
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode in (129, -signal.SIGHUP) and "Traceback" not in err, (proc.returncode, err)
    assert not alive(helpers)


@NEEDS_TWO_CPUS
@linux_only
def test_a_worker_killed_from_outside_costs_a_retry_not_the_campaign(tmp_path, full):
    p, reference = full
    out = tmp_path / "out"
    proc = cli(["campaign", "run", p, "--out", out, "--workers", 2], tmp_path)
    wait_for_parts(proc, out)
    workers = [pid for pid in descendants(proc.pid) if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text()]
    assert workers
    os.kill(workers[0], signal.SIGKILL)  # the OOM killer's way: BrokenProcessPool in the parent
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0 and "Traceback" not in err, err
    assert rows(out) == reference


def test_the_worker_count_is_capped_at_what_is_useful_and_said():
    cpus = W.usable_cpus()
    assert W.useful_workers(None, 100) == (min(cpus, 100), "")
    n, note = W.useful_workers(1000, 3)
    assert n == min(cpus, 3) and note.startswith(f"--workers 1000: using {n} (") and "3 chunks to run" in note
    assert W.useful_workers(1, 100) == (1, "")
    for bad in (0, -1, W.MAX_WORKERS + 1, 10**30, True, 2.0):
        with pytest.raises(C.InputError, match="--workers"):
            W.check_workers(bad)
    W.check_workers(None)
    W.check_workers(W.MAX_WORKERS)


@pytest.mark.parametrize("value", ["0", "-3", "1e30", "99999999999999999999999999", "two"])
def test_absurd_workers_are_refused_in_one_line(tmp_path, capsys, value):
    assert main(["campaign", "run", str(spec(tmp_path, 2)), "--out", str(tmp_path / "out"), "--workers", value]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--workers" in err and value in err, err
    assert not (tmp_path / "out").exists()


def test_the_run_says_what_it_will_do_before_it_starts(tmp_path, capsys):
    assert main(["campaign", "run", str(spec(tmp_path, 2)), "--out", str(tmp_path / "out"), "--workers", "999"]) == 0
    err = capsys.readouterr().err
    assert "--workers 999: using 1 (" in err and "sig: 4 episodes to run on 1 worker" in err, err


@pytest.mark.parametrize("address, match", [
    ("127.0.0.1:1", r"--address 127.0.0.1:1: no Ray cluster there \(Connection refused\)"),
    ("ray://127.0.0.1:1", r"--address ray://127.0.0.1:1: no Ray cluster there"),
    ("nonsense", r"--address 'nonsense': expected auto, HOST:PORT or ray://HOST:PORT"),
    ("127.0.0.1:99999", r"--address '127.0.0.1:99999': expected auto, HOST:PORT"),
])
def test_bad_ray_addresses_fail_at_once_in_one_line(tmp_path, capsys, address, match):
    import re

    pytest.importorskip("ray", reason="the ray extra is not installed (CI installs it)")
    assert main(["campaign", "run", str(spec(tmp_path, 2)), "--out", str(tmp_path / "out"), "--backend", "ray",
                 "--address", address]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("auv-sim: error: ") and re.search(match, err[0]), err
    assert not (tmp_path / "out").exists()


@NEEDS_TWO_CPUS
@linux_only
def test_sigterm_to_a_ray_campaign_exits_143_cleanly(tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed (CI installs it)")
    out = tmp_path / "out"
    proc = cli(["campaign", "run", spec(tmp_path, 40), "--out", out, "--workers", 2, "--backend", "ray"], tmp_path)
    wait_for_parts(proc, out)
    helpers = descendants(proc.pid)
    os.killpg(proc.pid, signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143 and "Traceback" not in err, err
    assert not alive(helpers, 20), "Ray processes outlived the campaign"


def test_a_ray_worker_node_dying_mid_campaign_costs_only_retries(tmp_path, full):
    """Two Ray nodes on this machine (one CPU each); the second is removed once a part is stored.
    Its chunks run again on the head (Ray's task retries, then the runner's): the rows equal a local run."""
    pytest.importorskip("ray", reason="the ray extra is not installed (CI installs it)")
    import threading

    import ray
    from ray.cluster_utils import Cluster

    p, reference = full
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    try:
        node = cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        ray.init(address=cluster.address, log_to_driver=False)
        out = tmp_path / "out"
        stored_at_removal = []

        def remove_when_a_part_is_stored():  # and both CPUs are busy: the node dies with a chunk on it
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not (list(out.glob("parts/*.parquet"))
                                                       and ray.available_resources().get("CPU", 0) == 0):
                time.sleep(0.01)
            cluster.remove_node(node)
            stored_at_removal.append(len(list(out.glob("parts/*.parquet"))))

        remover = threading.Thread(target=remove_when_a_part_is_stored, daemon=True)
        remover.start()
        R.run_campaign(C.load_campaign(p), out, chunk=CHUNK, progress=False, backend="ray", address=cluster.address)
        remover.join(timeout=30)
        assert stored_at_removal and stored_at_removal[0] < 80 // CHUNK, "the node went after the campaign"
        assert sum(n["Alive"] for n in ray.nodes()) == 1
        assert rows(out) == reference
    finally:
        ray.shutdown()
        cluster.shutdown()


def test_the_ray_client_address_gives_the_local_rows(tmp_path, full):
    """The documented ``ray://HOST:PORT`` form (the ray extra brings ray[client])."""
    pytest.importorskip("ray", reason="the ray extra is not installed (CI installs it)")
    import socket

    from ray.cluster_utils import Cluster

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    p, reference = full
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 2, "include_dashboard": False,
                                                            "ray_client_server_port": port})
    try:
        deadline = time.monotonic() + 60  # the client server starts after the head
        while not _accepts(port):
            assert time.monotonic() < deadline, "the Ray client server did not start"
            time.sleep(0.1)
        for attempt in (1, 2):
            try:
                R.run_campaign(C.load_campaign(p), tmp_path / "out", chunk=CHUNK, progress=False, backend="ray",
                               address=f"ray://127.0.0.1:{port}")
                break
            except C.InputError as e:
                # Ray's client server sometimes fails to start its per-client process on a loaded 2-core
                # machine ("Initialization failure from server", 2 of 3 full runs on 2026-12-15, never
                # alone): that is Ray's, not the address handling this test is about, so once more
                import ray

                ray.shutdown()
                if attempt == 2 or "Initialization failure from server" not in str(e):
                    raise
    finally:
        cluster.shutdown()
    assert rows(tmp_path / "out") == reference


@NEEDS_TWO_CPUS
@linux_only
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupt_while_the_workers_start_is_clean_too(tmp_path, signum):
    """The signal reaches workers still importing, before their initializer ran."""
    out = tmp_path / "out"
    proc = cli(["campaign", "run", spec(tmp_path, 40), "--out", out, "--workers", 2], tmp_path)
    deadline = time.monotonic() + 120
    while not [k for k in descendants(proc.pid) if "spawn_main" in Path(f"/proc/{k}/cmdline").read_text()]:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.002)
    workers = descendants(proc.pid)
    os.killpg(proc.pid, signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert not alive(workers)


def _accepts(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0
