"""The contract kit for a plug-in controller, for the user's own pytest (as dm_env's
``EnvironmentTestMixin`` is for environments)::

    from auv_sim.testing import ControllerContract

    class TestMine(ControllerContract):
        controller = "my_package.control:Mine"      # or the class, or "path/file.py:Class"
        settings = {"gain": 2.0}                    # a valid [controller.settings] table
        bad_settings = [{"gain": -1.0}]             # tables it must refuse

Each check is also a function (``check_finite`` ...) that raises AssertionError naming the problem.
The inputs are a fixed pseudo-random sequence of finite states and commands (seeded: a failure repeats).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

STEPS = 400
SEED = 20240518


def design_model(coefficients: str = "prestero-appb"):
    """The linear model the kit designs on (the nonlinear set's linearisation, as the scenarios)."""
    from auv_sim.vehicle.linear import from_coefficients

    return from_coefficients(coefficients)


def build(controller, settings=None, coefficients: str = "prestero-appb"):
    """The controller in the engine's adapter: ``controller`` a spec string or a class."""
    from auv_sim.controllers import make_controller
    from auv_sim.controllers.plugins import Plugin, _checked

    model = design_model(coefficients)
    if isinstance(controller, str):
        return make_controller(controller, model, settings)
    label = f"{controller.__module__}:{controller.__qualname__}"
    return Plugin(_checked(controller, f"plug-in {label!r}"), label, model, settings)


def inputs(n: int = STEPS, seed: int = SEED, scale: float = 1.0):
    """(states (n, 4), depth commands (n,)): finite, within what a run sees (|w| < 0.5 m/s, |q| < 0.2
    rad/s, |z| < 5 m, |theta| < 0.4 rad), times ``scale``; the command a step held for 100 samples."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 1.0, (n, 4)) * np.array([0.5, 0.2, 5.0, 0.4]) * scale
    cmd = np.repeat(rng.uniform(-5.0, 5.0, -(-n // 100)), 100)[:n] * scale
    return x, cmd


def _run(ctrl, x, cmd) -> np.ndarray:
    from auv_sim.controllers.plugins import PluginFailed

    out = np.empty(len(cmd))
    for k in range(len(cmd)):
        try:
            out[k] = ctrl.control(k * ctrl.period_s, x[k].copy(), float(cmd[k]))
        except PluginFailed as e:
            raise AssertionError(str(e)) from None
    return out


def check_finite(controller, settings=None) -> None:
    """A finite number for every finite input."""
    ctrl = build(controller, settings)
    u = _run(ctrl, *inputs())
    assert np.isfinite(u).all(), f"{ctrl.name}: non-finite command for finite input"


def check_repeats_after_reset(controller, settings=None) -> None:
    """The same inputs after ``reset()`` give the same commands, bit for bit (no state survives reset)."""
    ctrl = build(controller, settings)
    x, cmd = inputs()
    first = _run(ctrl, x, cmd)
    ctrl.reset()
    second = _run(ctrl, x, cmd)
    bad = np.flatnonzero(first != second)
    assert not bad.size, (f"{ctrl.name}: after reset() step {bad[0]} gives {second[bad[0]]!r}, first run "
                          f"{first[bad[0]]!r} ({bad.size} of {len(cmd)} steps differ): reset() must restore "
                          "every state")


def check_fin_limit(controller, settings=None, fin_limit_deg: float = 5.0) -> str | None:
    """Commands stay within the fin limit (the plant's ``fin_limit_deg`` given to the plug-in as
    ``model.fin_limit_rad``) under large errors; what was clipped is reported (returned, and warned)."""
    ctrl = build(controller, {**(settings or {}), "fin_limit_deg": fin_limit_deg})
    lim = math.radians(fin_limit_deg)
    assert abs(ctrl.fin_limit_rad - lim) < 1e-15, f"{ctrl.name}: fin limit {ctrl.fin_limit_rad} rad, not {lim}"
    u = _run(ctrl, *inputs(scale=4.0))
    assert (np.abs(u) <= lim).all(), f"{ctrl.name}: |command| {np.abs(u).max()} rad beyond the fin limit {lim} rad"
    note = ctrl.note() if hasattr(ctrl, "note") else None
    if note:
        warnings.warn(note, stacklevel=2)
    return note


def check_bad_settings(controller, bad_settings, settings=None) -> None:
    """Every table of ``bad_settings``, and an unknown key, is refused with one line naming the plug-in."""
    from auv_sim.common.errors import InputError

    tables = [{**(settings or {}), "no_such_setting_xyz": 1.0}, *bad_settings]
    for table in tables:
        try:
            ctrl = build(controller, table)
        except InputError as e:
            text = str(e)
            assert "\n" not in text and "plug-in" in text, f"settings {table!r}: the error is not one line naming " \
                                                           f"the plug-in: {text!r}"
            continue
        raise AssertionError(f"{ctrl.name}: settings {table!r} were accepted; it must refuse them (a Settings "
                             "dataclass refuses unknown keys, and __init__ may raise ValueError)")


def check_batch_of_one(controller, settings=None, rows: int = 3) -> None:
    """A batch of one gives the single run's commands bit for bit, and so does each row of a batch
    of ``rows`` with inputs of its own (the plug-in's ``step_batch``, or the engine's loop)."""
    singles = [build(controller, settings) for _ in range(rows)]
    data = [inputs(seed=SEED + r) for r in range(rows)]
    expected = [_run(c, x, cmd) for c, (x, cmd) in zip(singles, data)]
    for n in (1, rows):
        ctrls = [build(controller, settings) for _ in range(n)]
        batch = type(ctrls[0]).batch(ctrls)
        batch.reset()
        xs = np.stack([d[0] for d in data[:n]], axis=1)  # (steps, n, 4)
        cmds = np.stack([d[1] for d in data[:n]], axis=1)
        got = np.array([batch.control(k * ctrls[0].period_s, xs[k].copy(), cmds[k].copy()) for k in range(len(xs))])
        for r in range(n):
            bad = np.flatnonzero(got[:, r] != expected[r])
            assert not bad.size, (f"{ctrls[0].name}: in a batch of {n}, row {r} step {bad[0]} gives "
                                  f"{got[bad[0], r]!r}, the single run {expected[r][bad[0]]!r}")


class ControllerContract:
    """The checks as pytest tests: subclass it (a class named Test...) and set ``controller``,
    ``settings`` and ``bad_settings``."""

    controller = None
    settings: dict = {}
    bad_settings: list = []

    def test_step_is_finite_for_finite_input(self):
        check_finite(self.controller, self.settings)

    def test_run_repeats_after_reset(self):
        check_repeats_after_reset(self.controller, self.settings)

    def test_fin_limit_is_respected_or_clipped_and_reported(self):
        check_fin_limit(self.controller, self.settings)

    def test_bad_settings_give_a_clear_error(self):
        check_bad_settings(self.controller, self.bad_settings, self.settings)

    def test_batch_of_one_equals_a_single_run(self):
        check_batch_of_one(self.controller, self.settings)
