"""Plug-in controllers (issue 18): a controller file written outside the repository (into tmp_path)
runs through `auv-sim run`, `auv-sim check`, a campaign (batched, in worker processes), replay, the
study and the suite with the same results; an installed package's entry point registers a name;
a broken plug-in ends in one line naming it."""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

from auv_sim.cli import main
from auv_sim.controllers import available_controllers, make_controller
from auv_sim.controllers.plugins import PluginError
from auv_sim.experiments.experiment import run_scenario, run_scenarios
from auv_sim.experiments.scenario import load

# A plain class, no import of auv-sim: the sliding-mode law of the example package, cut down.
CONTROLLER = '''
from dataclasses import dataclass, field
import numpy as np
from scipy.signal import place_poles


class Sliding:
    """u = -K e - eta sat(p.e / phi): K places [0, poles], p the left eigenvector of the zero pole."""

    @dataclass
    class Settings:
        poles: list = field(default_factory=lambda: [-0.8, -1.0, -1.2])
        eta: float = 1.0
        boundary: float = 0.2

    def __init__(self, model, settings):
        if settings.eta <= 0:
            raise ValueError(f"eta must be positive, got {settings.eta}")
        self.K = place_poles(model.A, model.B, [0.0, *settings.poles]).gain_matrix.ravel()
        w, v = np.linalg.eig((model.A - model.B @ self.K[None, :]).T)
        p = np.real(v[:, np.argmin(abs(w))])
        self.p = p / float(p @ model.B[:, 0])
        self.eta, self.phi = settings.eta, settings.boundary
        self.fin_limit_rad = model.fin_limit_rad

    def reset(self):
        self.s = 0.0

    def step(self, t_s, x, depth_cmd_m):
        e = x.copy()
        e[2] -= depth_cmd_m
        self.s = float(self.p @ e)
        return float(-self.K @ e - self.eta * min(max(self.s / self.phi, -1.0), 1.0))

    def telemetry(self):
        return {"sliding_surface": self.s}

    def frozen_feedback(self):
        return -(self.K + self.eta / self.phi * self.p), 0.0
'''

SCENARIO = '''
[scenario]
name = "{name}"
duration_s = {duration}

[plant]
kind = "nonlinear"
coefficients = "prestero-appb"
design = "prestero-appb"
overrides = {{ B = 299.0 }}

[controller]
name = "{controller}"
{settings}

[command]
kind = "step"
size_m = 2.0
time_s = 5.0
{requirements}
'''


def write_plugin(folder: Path, source: str = CONTROLLER, name: str = "sliding.py") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(textwrap.dedent(source))
    return path


def write_scenario(folder: Path, controller: str, name: str = "plug", duration: float = 25.0,
                   settings: str = "", requirements: str = "") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(SCENARIO.format(name=name, duration=duration, controller=controller, settings=settings,
                                    requirements=requirements))
    return path


@pytest.fixture
def plugin_scenario(tmp_path):
    """A scenario in tmp_path/case/ naming the controller file beside it, relatively."""
    write_plugin(tmp_path / "case")
    return write_scenario(tmp_path / "case", "sliding.py:Sliding")


def test_a_file_plugin_runs_relative_to_its_scenario_and_writes_its_files(plugin_scenario, tmp_path, monkeypatch,
                                                                           capsys):
    """From another working folder: the path is the scenario file's, not the shell's."""
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "runs"
    assert main(["run", str(plugin_scenario), "--no-record", "--csv", "--out", str(out)]) == 0
    rec = json.loads((out / "plug.json").read_text())
    assert rec["status"] == "ok" and rec["controller"] == "sliding.py:Sliding"
    assert rec["metrics"]["settled"] and rec["metrics"]["frozen_delay_margin_s"] > 0  # its frozen_feedback
    assert (out / "plug.csv").exists()
    assert "sliding.py:Sliding on the nonlinear plant" in capsys.readouterr().out


def test_module_and_entry_point_plugins_and_list(tmp_path, monkeypatch, capsys):
    """'package.module:Class' from sys.path, and a name registered by an installed distribution's
    entry point (a dist-info folder on sys.path), shown by `auv-sim list` with where it comes from."""
    pkg = tmp_path / "site" / "mypkg"
    write_plugin(pkg, name="law.py")
    (pkg / "__init__.py").write_text("")
    dist = tmp_path / "site" / "mypkg-1.2.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: mypkg\nVersion: 1.2\n")
    (dist / "entry_points.txt").write_text("[auv_sim.controllers]\nsliding-mode = mypkg.law:Sliding\n")
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    assert "sliding-mode" in available_controllers()
    assert main(["list"]) == 0
    assert "sliding-mode: entry point of mypkg 1.2, mypkg.law:Sliding" in capsys.readouterr().out
    sc = load(write_scenario(tmp_path, "sliding-mode", name="ep"))
    by_name = run_scenario(sc)
    by_module = run_scenario(sc.with_changes(controller={"name": "mypkg.law:Sliding"}))
    assert by_name.status == "ok" and by_name.metrics == by_module.metrics
    np.testing.assert_array_equal(by_name.result["fin"], by_module.result["fin"])


def test_results_are_identical_across_run_check_campaign_replay_study_and_suite(plugin_scenario, tmp_path,
                                                                              monkeypatch):
    """One plug-in, one episode, six paths: the same fin history (bit for bit) and metrics."""
    from auv_sim import suite
    from auv_sim.experiments import campaign as C
    from auv_sim.experiments.campaign_replay import replay
    from auv_sim.experiments.campaign_run import run_campaign
    from auv_sim.experiments.campaign_store import Store
    from auv_sim.experiments.check import run_check
    from auv_sim.experiments.scenario import Replace
    from auv_sim.experiments.study import run_study

    alone = run_scenario(load(plugin_scenario))
    assert alone.status == "ok"
    batched = run_scenarios([load(plugin_scenario)] * 3)  # a LoopedBatch of three plug-ins
    for exp in batched:
        np.testing.assert_array_equal(exp.result["fin"], alone.result["fin"])
    # a campaign in two spawned workers (each imports the file), then a replay of a stored episode
    spec = tmp_path / "camp.toml"
    spec.write_text(f'[campaign]\nname = "plug-camp"\nscenario = "{plugin_scenario}"\nepisodes = 4\n\n'
                    '[vary]\n"plant.scale.hydrodynamic" = { uniform = [0.9, 1.1] }\n')
    camp = C.load_campaign(spec)
    run_campaign(camp, tmp_path / "store", workers=2, chunk=2, progress=False)
    rows = {r["episode"]: r for r in Store(tmp_path / "store").table().to_pylist()}
    assert len(rows) == 4 and {r["status"] for r in rows.values()} == {"ok"}
    again = run_scenario(camp.episode_scenario(2, {})[0], with_margins=False)
    assert rows[2]["settling_time_s"] == again.metrics.settling_time_s
    assert rows[2]["rms_cmd_error_m"] == again.metrics.rms_cmd_error_m
    assert replay(tmp_path / "store", 2, 0) == 0  # matches its stored row
    # auv-sim check: the measured settling time in the JUnit file is the run's
    sc_req = write_scenario(plugin_scenario.parent, "sliding.py:Sliding", name="req",
                            requirements="[requirements]\nsettling_time_s = { max = 0.5 }\n")
    assert run_check([str(sc_req)], tmp_path / "check", junit=tmp_path / "j.xml") == 1
    assert f"settling_time_s = {alone.metrics.settling_time_s:.4g}, above" in (tmp_path / "j.xml").read_text()
    # the suite: the dm_env task of mrac-step with the plug-in as its policy, against the same run
    monkeypatch.chdir(plugin_scenario.parent)  # the suite's relative path is the working folder's
    env = suite.load("remus", "depth_step")
    policy = suite.controller_policy(env, "sliding.py:Sliding")
    ts = env.reset()
    while not ts.last():
        ts = env.step(policy(ts))
    sc = load("mrac-step").with_changes(controller=Replace({"name": str(plugin_scenario.parent / "sliding.py")
                                                                      + ":Sliding"}))
    np.testing.assert_array_equal(env.physics.history()["fin"], run_scenario(sc).result["fin"])
    # the study: --controllers takes the plug-in (from the working folder); the linear plant's runs
    results, _ = run_study(tmp_path / "study", ["sliding.py:Sliding"], ["linear"])
    (plant, case, label, exp), *_ = results
    assert label == "Sliding" and exp.status == "ok"
    from auv_sim.experiments.study import PLANTS

    direct = run_scenario(load("lqr-step").with_changes(
        scenario={"name": "x"}, plant=PLANTS["linear"],
        controller=Replace({"name": str(plugin_scenario.parent / "sliding.py") + ":Sliding"})))
    assert exp.metrics == direct.metrics


BROKEN = {
    "import error": ("import no_such_module_for_auv_sim\n", "X", 2,
                     r"plug-in 'bad.py:X': cannot import .*bad.py: ModuleNotFoundError: No module named "
                     r"'no_such_module_for_auv_sim' \(bad.py, line 1\)$"),
    "syntax error": ("def (:\n", "X", 2, r"plug-in 'bad.py:X': cannot import .*SyntaxError.*\(bad.py, line 1\)$"),
    "missing class": ("x = 1\n", "X", 2, r"plug-in 'bad.py:X': .*bad.py has no 'X'$"),
    "missing method": ("class X:\n    def __init__(self, model, settings): pass\n    def reset(self): pass\n",
                       "X", 2, r"plug-in 'bad.py:X': X has no step\(\) method \(the contract"),
    "rejected settings": (CONTROLLER, "Sliding", 2,
                          r"plug-in 'bad.py:Sliding': rejected its settings or model: ValueError: eta must be "
                          r"positive, got -1.0 \(bad.py, line \d+\)$"),
    "unknown setting": (CONTROLLER, "Sliding", 2, r"plug-in 'bad.py:Sliding': unknown setting\(s\) gain; known: "),
    "step raises": ("class X:\n    def __init__(self, model, settings): self.n = 0\n    def reset(self): self.n = 0\n"
                    "    def step(self, t, x, d):\n        self.n += 1\n        return 0.0 if self.n < 100 else 1 / 0\n",
                    "X", 1, r"run failed: plug-in 'bad.py:X': step\(\) raised ZeroDivisionError: division by zero "
                    r"\(bad.py, line 6\) at t = 1.980 s$"),
    "non-finite return": ("class X:\n    def __init__(self, model, settings): pass\n    def reset(self): pass\n"
                          "    def step(self, t, x, d): return float('nan') if t > 3 else 0.0\n", "X", 1,
                          r"run failed: plug-in 'bad.py:X': step\(\) returned nan, not a finite number, at t = 3.020 s$"),
    "non-number return": ("class X:\n    def __init__(self, model, settings): pass\n    def reset(self): pass\n"
                          "    def step(self, t, x, d): return [0.1]\n", "X", 1,
                          r"run failed: plug-in 'bad.py:X': step\(\) returned \[0.1\] \(list\), not a number, at "
                          r"t = 0.000 s$"),
}


@pytest.mark.parametrize("case", list(BROKEN))
def test_a_broken_plugin_is_one_line_naming_it(case, tmp_path, capsys):
    """Exit 2 before anything runs where the plug-in cannot be built; exit 1 with the partial run
    kept (JSON and CSV, status controller-failed) where it fails mid-run. Never a traceback."""
    source, cls, rc, pattern = BROKEN[case]
    write_plugin(tmp_path, source, "bad.py")
    settings = {"rejected settings": "settings = { eta = -1.0 }", "unknown setting": "settings = { gain = 2.0 }"}
    sc = write_scenario(tmp_path, f"bad.py:{cls}", name="b", settings=settings.get(case, ""))
    out = tmp_path / "runs"
    assert main(["run", str(sc), "--no-record", "--csv", "--out", str(out)]) == rc
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert re.search(pattern, err[0]), err[0]
    if rc == 2:
        assert not out.exists() or not list(out.iterdir())  # refused before simulating
    else:
        rec = json.loads((out / "b.json").read_text())
        assert rec["status"] == "controller-failed" and rec["simulated_s"] < 25.0
        assert (out / "b.csv").read_text().count("\n") == round(rec["simulated_s"] / 0.01) + 2  # header + rows
        assert rec["requirements"][0] == {"name": "status", "bound": {"equals": "ok"},
                                          "measured": "controller-failed", "passed": False}


def test_a_failing_plugin_in_a_campaign_batch_stops_only_its_episodes(tmp_path):
    """In a batch (LoopedBatch), the failing episode's row says controller-failed with the plug-in's
    line; the status is one a store accepts."""
    from auv_sim.experiments import campaign as C
    from auv_sim.experiments.campaign_run import _run_chunk

    write_plugin(tmp_path, BROKEN["non-finite return"][0], "bad.py")
    spec = tmp_path / "camp.toml"
    spec.write_text(f'[campaign]\nname = "bad-camp"\nscenario = "{write_scenario(tmp_path, "bad.py:X")}"\n'
                    'episodes = 2\n')
    rows = _run_chunk(C.load_campaign(spec), [(0, 0), (0, 1)])
    assert [r["status"] for r in rows] == ["controller-failed"] * 2 and "controller-failed" in C.STATUSES
    assert "plug-in 'bad.py:X': step() returned nan" in rows[0]["message"]



def test_a_relative_plugin_in_a_campaign_grid_is_found_from_the_working_folder(tmp_path, monkeypatch):
    """[grid] controller.name = ["sliding.py:Sliding"] beside the spec, run from there: the plug-in
    flies every episode in spawned workers and in a later folder (the spec's working folder travels with
    it); started from a folder with another sliding.py, the same spec is refused on resume, naming the
    plug-in files. 0.6.0 looked for it beside the shipped base scenario
    (auv_sim/experiments/scenarios/sliding.py) and refused the spec."""
    from auv_sim.experiments import campaign as C
    from auv_sim.experiments.campaign_replay import replay
    from auv_sim.experiments.campaign_run import run_campaign
    from auv_sim.experiments.campaign_store import Store

    write_plugin(tmp_path / "case")
    (tmp_path / "case" / "camp.toml").write_text(
        '[campaign]\nname = "grid-plug"\nscenario = "pid-step"\nepisodes = 2\nduration_s = 20.0\n\n'
        '[grid]\n"controller.name" = ["sliding.py:Sliding", "pid"]\n')
    monkeypatch.chdir(tmp_path / "case")
    camp = C.load_campaign("camp.toml")
    monkeypatch.chdir(tmp_path)  # the workers and the run start elsewhere
    run_campaign(camp, tmp_path / "store", workers=2, chunk=1, progress=False)
    rows = Store(tmp_path / "store").table().to_pylist()
    plug = [r for r in rows if r["grid.controller.name"] == "sliding.py:Sliding"]  # the grid's value as written
    assert len(plug) == 2 and all(r["controller"] == f"{tmp_path / 'case' / 'sliding.py'}:Sliding" for r in plug)
    assert {r["status"] for r in rows} <= {"ok", "not-settled"}
    assert replay(tmp_path / "store", 1, 0) == 0  # from elsewhere too: the store keeps the working folder
    with pytest.raises(C.CampaignError, match="no such file"):
        C.load_campaign(tmp_path / "case" / "camp.toml")  # read from tmp_path: no sliding.py there
    # the same spec started from a folder with another sliding.py: its rows would differ, so the
    # store refuses it by name (the plug-in file is one of the inputs a store's rows depend on)
    write_plugin(tmp_path / "other")
    monkeypatch.chdir(tmp_path / "other")
    elsewhere = C.load_campaign(tmp_path / "case" / "camp.toml")
    with pytest.raises(C.CampaignError, match=f"changed: plug-in {tmp_path / 'case' / 'sliding.py'}, "
                                              f"plug-in {tmp_path / 'other' / 'sliding.py'}"):
        run_campaign(elsewhere, tmp_path / "store", workers=1, chunk=1, progress=False)

def test_a_batched_step_is_used_and_checked(tmp_path):
    """A plug-in's step_batch runs the batch (counted), and gives what single steps give."""
    source = CONTROLLER + textwrap.dedent('''
        CALLS = []

        def step_batch(controllers, t_s, x, depth_cmd_m):
            CALLS.append(len(controllers))
            return np.array([c.step(t_s, x[b], depth_cmd_m[b]) for b, c in enumerate(controllers)])

        Sliding.step_batch = staticmethod(step_batch)
    ''')
    path = write_plugin(tmp_path, source, "batched.py")
    sc = load(write_scenario(tmp_path, "batched.py:Sliding"))
    exps = run_scenarios([sc, sc])
    module = __import__("sys").modules[type(make_controller(f"{path}:Sliding", _model()).inner).__module__]
    assert module.CALLS and set(module.CALLS) == {2}
    np.testing.assert_array_equal(exps[0].result["fin"], run_scenario(sc).result["fin"])


def _model():
    from auv_sim.vehicle.linear import from_coefficients

    return from_coefficients("prestero-appb")


def test_clipping_is_counted_and_reported(tmp_path, capsys):
    """A plug-in that asks beyond the fin limit is clipped, and the run says how often."""
    write_plugin(tmp_path, "class X:\n    def __init__(self, m, s): self.lim = m.fin_limit_rad\n"
                 "    def reset(self): pass\n    def step(self, t, x, d): return 3 * self.lim\n", "big.py")
    sc = write_scenario(tmp_path, "big.py:X", duration=6.0)
    assert main(["run", str(sc), "--no-record", "--out", str(tmp_path / "o")]) == 0
    note = "plug-in 'big.py:X' asked for more than the fin limit of 13.6 deg in 301 of 301 steps (at most 40.8 deg); clipped"
    assert f"note: {note}" in capsys.readouterr().out
    rec = json.loads((tmp_path / "o" / "plug.json").read_text())
    assert rec["notes"] == [note] and rec["metrics"]["peak_fin_deg"] <= 13.6


def test_make_controller_names_an_unknown_controller_and_its_forms():
    with pytest.raises(PluginError, match=r"unknown controller 'bang-bang'; known: cl-mrac, l1, lqr, lqr-bryson, "
                                          r"lqr-scheduled, mrac, nn-mrac, pid, rl-ppo.*"
                                          r"'package.module:Class' or 'path/to/file.py:Class'"):
        make_controller("bang-bang", _model())


def test_a_controller_subclass_is_a_plugin_too(tmp_path):
    """Subclassing the engine's Controller is optional, and works: its own Settings and clip."""
    write_plugin(tmp_path, textwrap.dedent('''
        from dataclasses import dataclass
        from auv_sim.controllers.base import Controller


        class Hold(Controller):
            name = "hold"

            @dataclass
            class Settings:
                fin_deg: float = 1.0
                rate_hz: float = 25.0

            def __init__(self, model, settings=None):
                super().__init__(model, settings)
                self.reset()

            def reset(self):
                pass

            def _step(self, t_s, x, depth_cmd_m):
                return self.settings.fin_deg * 3.14159 / 180
    '''), "hold.py")
    sc = load(write_scenario(tmp_path, "hold.py:Hold", settings="settings = { fin_deg = 0.5 }", duration=6.0))
    exp = run_scenario(sc)
    assert exp.status == "ok" and exp.result["controller_cmd"][0] == pytest.approx(0.5 * 3.14159 / 180)
    ctrl = make_controller(f"{tmp_path / 'hold.py'}:Hold", _model(), {"fin_deg": 0.5})
    assert ctrl.rate_hz == 25.0
    with pytest.raises(PluginError, match=r"plug-in '.*hold.py:Hold': rejected its settings: hold: unknown "
                                          r"setting\(s\) gain"):
        make_controller(f"{tmp_path / 'hold.py'}:Hold", _model(), {"gain": 1.0})


LOCKED = CONTROLLER.replace("import numpy as np\n", "import threading\nimport numpy as np\n\nDESIGNS = []\n",
                            1).replace(
    "        self.fin_limit_rad = model.fin_limit_rad\n",
    "        self.fin_limit_rad = model.fin_limit_rad\n        self.lock = threading.Lock()  # not deep-copyable\n"
    "        DESIGNS.append(self)\n")


def test_a_plugin_is_designed_anew_for_each_run_so_its_class_need_not_be_deep_copyable(tmp_path):
    """The engine designs a controller once and copies it per run; a plug-in's copy is a new design
    (a lock cannot be deep-copied), and two runs give the same result."""
    import copy
    import sys

    write_plugin(tmp_path, LOCKED, "locked.py")
    sc = load(write_scenario(tmp_path, "locked.py:Sliding", duration=10.0))
    first, second = run_scenario(sc, with_margins=False), run_scenario(sc, with_margins=False)
    assert first.status == second.status == "ok"
    np.testing.assert_array_equal(first.result["fin_cmd"], second.result["fin_cmd"])
    module = next(m for n, m in sys.modules.items() if n.startswith("auv_sim_plugin_") and hasattr(m, "DESIGNS")
                  and m.__file__ == str((tmp_path / "locked.py").resolve()))
    assert len(module.DESIGNS) == 3  # the design kept on the scenario, then one per run
    with pytest.raises(TypeError, match="lock"):
        copy.deepcopy(module.DESIGNS[0])  # what copying the user's object would have met


def test_a_plugin_with_state_gets_the_real_loops_margins_and_one_without_gets_none(plugin_scenario, tmp_path):
    """The adapter forwards ``state_vector()`` / ``load_state_vector(v)``: a plug-in that is the shipped
    LQR under another name has LQR's real-loop margins, to the digit; the stateless sliding-mode
    plug-in reports none (NaN), not a frozen figure passed off as the loop's."""
    write_plugin(tmp_path, "from auv_sim.controllers.lqr import LQR\n\n\nclass Mine(LQR):\n    name = 'mine'\n",
                 "mine.py")
    runs = [run_scenario(load(write_scenario(tmp_path, c, name=n, duration=20.0)))
            for c, n in (("lqr", "shipped"), ("mine.py:Mine", "plug"))]
    assert all(r.status == "ok" for r in runs)
    shipped, plug = (r.metrics for r in runs)
    assert np.isfinite(shipped.worst_delay_margin_s) and shipped.worst_delay_margin_s > 0.1
    for key in ("worst_delay_margin_s", "worst_gain_margin_upper", "worst_phase_margin_deg"):
        assert getattr(plug, key) == getattr(shipped, key), key
    sliding = run_scenario(load(plugin_scenario)).metrics
    assert np.isnan(sliding.worst_delay_margin_s) and np.isfinite(sliding.frozen_delay_margin_s)
