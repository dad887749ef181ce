"""auv_sim.testing, the contract kit for a user's own pytest: it passes a plug-in that keeps the
contract, as a mixin and as functions, and each check fails a plug-in that breaks its part."""

from __future__ import annotations

import sys
import textwrap

import pytest

from auv_sim import testing as kit

GOOD = '''
from dataclasses import dataclass


class Good:
    """A PD law on depth and pitch; at 40 deg of command it needs the clip."""

    @dataclass
    class Settings:
        k_z: float = 0.3
        k_theta: float = 1.5

    def __init__(self, model, settings):
        if settings.k_z <= 0:
            raise ValueError("k_z must be positive")
        self.k = settings

    def reset(self):
        self.last = 0.0

    def step(self, t_s, x, depth_cmd_m):
        self.last = -self.k.k_z * (depth_cmd_m - x[2]) + self.k.k_theta * x[3]
        return self.last
'''


@pytest.fixture
def plugin_file(tmp_path):
    def write(extra: str = "", name: str = "good.py") -> str:
        path = tmp_path / name
        path.write_text(textwrap.dedent(GOOD) + textwrap.dedent(extra))
        return str(path)
    return write


def test_the_mixin_passes_a_good_plugin(plugin_file):
    """The mixin's tests, run as a user's pytest would run them (a class named Test...)."""
    spec = plugin_file() + ":Good"
    Mixin = type("TestGood", (kit.ControllerContract,), {"controller": spec, "settings": {"k_z": 0.4},
                                                         "bad_settings": [{"k_z": -1.0}, {"k_z": "x"}]})
    t = Mixin()
    names = [n for n in dir(t) if n.startswith("test_")]
    assert len(names) == 5
    with pytest.warns(UserWarning, match="asked for more than the fin limit of 5 deg"):
        for n in names:
            getattr(t, n)()


def test_a_class_can_be_given_instead_of_a_spec(plugin_file):
    import importlib.util

    spec = importlib.util.spec_from_file_location("kit_good_module", plugin_file())
    mod = importlib.util.module_from_spec(spec)
    sys.modules["kit_good_module"] = mod
    spec.loader.exec_module(mod)
    kit.check_repeats_after_reset(mod.Good)
    kit.check_batch_of_one(mod.Good)


def test_state_that_survives_reset_is_caught(plugin_file):
    spec = plugin_file("\nGood.reset = lambda self: None  # forgets to clear\n"
                       "_old = Good.step\n"
                       "def step(self, t, x, d):\n"
                       "    self.n = getattr(self, 'n', 0) + 1\n"
                       "    return _old(self, t, x, d) + 1e-3 * self.n\n"
                       "Good.step = step\n") + ":Good"
    with pytest.raises(AssertionError, match=r"after reset\(\) step 0 gives .* reset\(\) must restore every state"):
        kit.check_repeats_after_reset(spec)


def test_a_non_finite_step_is_caught(plugin_file):
    spec = plugin_file("\nGood.step = lambda self, t, x, d: float('inf') if t > 1 else 0.0\n") + ":Good"
    with pytest.raises(AssertionError, match=r"step\(\) returned inf, not a finite number, at t = 1.020 s"):
        kit.check_finite(spec)


def test_settings_accepted_that_should_be_refused_are_caught(plugin_file):
    with pytest.raises(AssertionError, match=r"settings \{'k_theta': -1.0\} were accepted"):
        kit.check_bad_settings(plugin_file() + ":Good", [{"k_theta": -1.0}])  # Good checks k_z only
    loose = plugin_file("\nclass Loose:\n    def __init__(self, model, settings): pass\n"
                        "    def reset(self): pass\n    def step(self, t, x, d): return 0.0\n", "loose.py")
    with pytest.raises(AssertionError, match=r"no_such_setting_xyz.*were accepted"):
        kit.check_bad_settings(loose + ":Loose", [])


def test_a_batched_step_that_differs_from_single_steps_is_caught(plugin_file):
    spec = plugin_file("\nimport numpy as np\n"
                       "def step_batch(controllers, t, x, d):\n"
                       "    return np.array([c.step(t, x[b], d[b]) for b, c in enumerate(controllers)]) * (1 + 1e-12)\n"
                       "Good.step_batch = staticmethod(step_batch)\n") + ":Good"
    with pytest.raises(AssertionError, match=r"in a batch of 1, row 0 step \d+ gives"):
        kit.check_batch_of_one(spec)


def test_the_fin_limit_check_reports_clipping_and_holds_the_limit(plugin_file):
    with pytest.warns(UserWarning):
        note = kit.check_fin_limit(plugin_file() + ":Good", fin_limit_deg=3.0)
    assert note.startswith("plug-in ") and "fin limit of 3 deg" in note and note.endswith("clipped")
    quiet = plugin_file("\nGood.step = lambda self, t, x, d: 0.0\n", "quiet.py") + ":Good"
    assert kit.check_fin_limit(quiet) is None  # within the limit: nothing to report
