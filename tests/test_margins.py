"""Margins: the loop with the gains frozen (controllers/margins.py) and the real sampled loop with
every controller state (controllers/sampled_loop.py), each against python-control's
stability_margins on the same matrices, the real loop against its hand-written form (LQR), its
stability interval and simulation (bisection); the state vectors; the margins telemetry of a run."""

import math

import numpy as np
import pytest

control = pytest.importorskip("control")

from auv_sim.experiments.experiment import run_scenario  # noqa: E402
from auv_sim.experiments.scenario import load  # noqa: E402
from auv_sim.vehicle import linear  # noqa: E402
from auv_sim.controllers import make_controller  # noqa: E402
from auv_sim.controllers.margins import loop, margins  # noqa: E402
from auv_sim.controllers.sampled_loop import (clone, hold_margins, hold_point, margins as loop_margins,  # noqa: E402
                                              open_loop, plant_period, reached_margins, spectrum)
from auv_sim.vehicle.actuator import FinConfig  # noqa: E402


@pytest.mark.parametrize("design", ["prestero-table-9.3", "prestero-appb"])
@pytest.mark.parametrize("name", ["mrac", "lqr", "pid"])
def test_frozen_margins_match_python_control(design, name):
    """K(0) (and the baselines' fixed gains, integrators included) through the 0.1 s fin lag: gain,
    phase and delay margins equal python-control's to 1e-6 relative. For MRAC on Table 9.3 that is
    34.6 deg and 0.382 s (the evaluation issue's first look: 33.7 deg, 0.37 s)."""
    model = linear.from_coefficients(design)
    c = make_controller(name, model)
    k_x, k_int = c.frozen_feedback()
    m = margins(model.A, model.B[:, 0], k_x, k_int, 0.1)
    aa, bb, cc = loop(model.A, model.B[:, 0], k_x, k_int, 0.1)
    gm, pm, _, _, wgc, _ = control.stability_margins(control.ss(aa, bb[:, None], cc[None, :], 0.0))
    assert m.gain == pytest.approx(gm, rel=1e-6)
    assert m.phase_deg == pytest.approx(pm, rel=1e-6)
    assert m.delay_s == pytest.approx(math.radians(pm) / wgc, rel=1e-6)
    if (design, name) == ("prestero-table-9.3", "mrac"):
        assert m.phase_deg == pytest.approx(34.57, abs=0.01) and m.delay_s == pytest.approx(0.3817, abs=1e-3)


def test_margins_are_telemetry_and_metrics():
    """The real loop's margins and the frozen-gain ones are telemetry and metrics, the worst over
    the run reported. LQR (a linear law) has two real loops, integrating and not (|e| > 0.5 m),
    their phase margins within 0.01 deg of each other. MRAC's real delay margin is
    the 0.012-0.013 s of its real loop, where the frozen-gain figure (the one the project used to
    report) claims 0.3 s; the real one replays the run's controller from its own samples."""
    lqr = run_scenario(load("lqr-step"))
    pm = lqr.result.telemetry["phase_margin_deg"]
    assert np.nanmax(pm) - np.nanmin(pm) < 0.01 and np.nanmin(pm) == lqr.metrics.worst_phase_margin_deg
    fpm = lqr.result.telemetry["frozen_phase_margin_deg"]
    assert np.nanmax(fpm) == np.nanmin(fpm) == pytest.approx(lqr.metrics.frozen_phase_margin_deg)
    mrac = run_scenario(load("mrac-bounded-step"))  # 0.4.0's mrac-step
    dm = mrac.result.telemetry["delay_margin_s"]
    assert np.nanmax(dm) > np.nanmin(dm) == pytest.approx(mrac.metrics.worst_delay_margin_s)
    assert mrac.metrics.worst_delay_margin_s < 0.02 and mrac.metrics.frozen_delay_margin_s > 0.25
    assert 0.999 < mrac.metrics.end_spectral_radius < 1.0


# -- the real sampled loop (controllers/sampled_loop.py) ------------------------------------------

DESIGN = linear.from_coefficients("prestero-appb")
MRAC_SHIPPED = {"variant": "bounded", "saturation": "hedge", "bias_gain": 0.2}  # 0.4.0's: scenarios/mrac-bounded-step.toml


def _loop(name, settings=None, depth_m=0.0, delay_steps=0, dt_s=0.01):
    c = make_controller(name, DESIGN, settings)
    hp = hold_point(c, DESIGN, depth_m, delay_steps=delay_steps, dt_s=dt_s)
    assert hp.residual < 1e-12
    plant = plant_period(DESIGN, c.period_s, dt_s, 0.1, delay_steps)
    return c, hp, plant, open_loop(clone(c), plant, hp.p, hp.c, hp.r)


def test_lqr_linearisation_is_the_analytic_sampled_loop():
    """LQR's law is linear: the numerically differentiated loop equals the one written by hand,
    u = -K [w, q, z - z_c, theta, xi] and xi+ = xi + T (z - z_c), to 1e-8."""
    c, hp, plant, (a, b, cv) = _loop("lqr")
    k, T, m = c.K, c.period_s, plant.size
    a_hand = np.zeros_like(a)
    a_hand[:m, :m] = plant.P
    a_hand[m, 2], a_hand[m, m] = T, 1.0
    c_hand = np.zeros(len(cv))
    c_hand[:4], c_hand[m] = -k[:4], -k[4]
    assert np.allclose(a, a_hand, atol=1e-8) and np.allclose(cv, c_hand, atol=1e-8)
    assert np.allclose(b[:m], plant.Q) and not b[m:].any()


@pytest.mark.parametrize("name,settings,depth", [("lqr", None, 0.0), ("pid", None, 0.0),
                                                 ("mrac", MRAC_SHIPPED, 3.0),
                                                 ("nn-mrac", {"saturation": "hedge", "variant": "paper"}, 3.0)])
def test_real_loop_margins_match_python_control(name, settings, depth):
    """The discrete L(z) of the linearised loop, the same matrices given to python-control: its
    frequency response (its own, on 20 000 frequencies up to pi / T) gives the same gain crossover,
    phase margin, delay margin and phase-crossover gains, to its grid's interpolation. (Its "poly"
    method is ill-conditioned on these 6-22 states and returns garbage; "best" falls back to a
    coarse grid.)"""
    c, hp, plant, (a, b, cv) = _loop(name, settings, depth)
    m = loop_margins(a, b, cv, c.period_s)
    sys = control.ss(a, b[:, None], -cv[None, :], 0.0, c.period_s)
    omega = np.logspace(-3, math.log10(math.pi / c.period_s), 20000)[:-1]
    gm, pm, _, _, wgc, _ = control.stability_margins(control.frd(sys, omega), returnall=True)
    assert len(pm) == 1
    assert m.phase_deg == pytest.approx(pm[0], rel=1e-4)
    assert m.crossover_rad_s == pytest.approx(wgc[0], rel=1e-4)
    assert m.delay_s == pytest.approx(math.radians(pm[0]) / wgc[0], rel=1e-4)
    gm = np.asarray(gm)
    assert np.min(np.abs(gm / m.gain_lower - 1)) < 1e-4
    assert np.min(np.abs(gm / m.gain_upper - 1)) < 1e-4


def test_gain_margins_bound_the_stable_interval():
    """Scaling the loop (the fin effectiveness) by the gain margins puts the closed loop's
    spectral radius on 1: just inside both it is below 1, just outside above."""
    c, hp, plant, (a, b, cv) = _loop("mrac", MRAC_SHIPPED, 3.0)
    m = loop_margins(a, b, cv, c.period_s)
    rho = lambda g: spectrum(a + g * np.outer(b, cv))[0]  # noqa: E731
    assert 1.0 < m.gain_upper < 1.5 and 0.1 < m.gain_lower < 1.0
    assert rho(m.gain_upper * 0.999) < 1.0 < rho(m.gain_upper * 1.001)
    assert rho(m.gain_lower * 1.001) < 1.0 < rho(m.gain_lower * 0.999)


def test_delay_line_in_the_loop_spends_the_delay_margin():
    """The delay line of plant_period: with d physics steps of delay in the plant the loop's
    delay margin falls by d dt (to the step's rounding of the crossover's phase)."""
    _, _, _, (a0, b0, c0) = _loop("lqr")
    _, _, _, (a3, b3, c3) = _loop("lqr", delay_steps=3)
    m0, m3 = loop_margins(a0, b0, c0, 0.02), loop_margins(a3, b3, c3, 0.02)
    assert m3.delay_s == pytest.approx(m0.delay_s - 0.03, abs=2e-3)



@pytest.mark.parametrize("name", ["lqr", "pid"])
def test_reached_rest_of_a_fixed_gain_loop_is_the_hold_procedures(name):
    """A linear law's margins do not depend on its state: at the rest a 60 s run on the linear plant
    reaches (2 m step), reached_margins gives hold_margins' figures at 2 m, and its fixed point is
    the run's own state to 1 cm (LQR is 7 mm short at 60 s). Fails if the run's depth is given
    from the plant's datum (15 m start) rather than the controller's."""
    from auv_sim.experiments.closed_loop import run_closed_loop
    from auv_sim.experiments.scenario import DepthCommand
    from auv_sim.vehicle.linear_plant import LinearPlant

    model = linear.from_coefficients("prestero-table-9.3")
    c = make_controller(name, model)
    r = run_closed_loop(LinearPlant(model), c, DepthCommand(kind="step", size_m=2.0, time_s=5.0), 60.0)
    x = [r["w"][-1], r["q"][-1], r["z"][-1] - r["z"][0], r["theta"][-1]]
    got, hp = reached_margins(c, model, x, r["fin"][-1], 2.0)
    want, _ = hold_margins(make_controller(name, model), model, 2.0)
    assert hp.residual < 1e-9 and np.max(np.abs(hp.p[:4] - x)) < 0.01
    assert got.delay_s == pytest.approx(want.delay_s, rel=1e-6)
    assert got.gain_lower == pytest.approx(want.gain_lower, rel=1e-6)
    delayed, _ = reached_margins(c, model, x, r["fin"][-1], 2.0, delay_steps=3)  # 30 ms of fin-command delay
    assert delayed.delay_s == pytest.approx(hold_margins(make_controller(name, model), model, 2.0,
                                                         delay_steps=3)[0].delay_s, rel=1e-6)
    assert delayed.delay_s < got.delay_s - 0.02

def test_real_margins_differ_from_frozen_through_the_adaptive_terms():
    """MRAC. With its adaptive terms inert (alpha = beta = 1e-9, no bias) the real loop at a 3 m
    hold is the frozen-gain loop plus the sample-and-hold: delay margins within 0.01 s (0.318
    against 0.323 s). The adaptive bias alone (the shipped 0.2) takes the real delay margin at a
    0 m hold under 0.02 s (at 3 m the normaliser's u_m^2 slows it tenfold), and the adapted
    feed-forward alone (beta = 5, no bias) the upper gain margin at 3 m under 1.3, while the
    frozen-gain figures, which leave both out, do not move."""
    inert = {"variant": "bounded", "saturation": "hedge", "alpha": 1e-9, "beta": 1e-9, "bias_gain": 0.0}
    frozen = margins(DESIGN.A, DESIGN.B[:, 0], make_controller("mrac", DESIGN, inert).Kx0, 0.0, 0.1)

    def real(settings, depth_m=3.0):
        c, hp, plant, (a, b, cv) = _loop("mrac", settings, depth_m)
        return loop_margins(a, b, cv, c.period_s)

    base = real(inert)
    assert abs(base.delay_s - frozen.delay_s) < 0.01 and base.gain_upper > 100
    assert real({**inert, "bias_gain": 0.2}, 0.0).delay_s < 0.02 < 0.3 < frozen.delay_s
    assert real({**inert, "beta": 5.0}).gain_upper < 1.3


def test_issue_figures_at_rest():
    """The issue's rest points, reproduced on the design model: MRAC (shipped settings) 0.012 s of
    delay margin at a 0 m hold; NN-MRAC unstable at rest, spectral radius 1.0011 (1.0086 for the
    offline network alone), whose margins are therefore none (0 s): the paper variant."""
    mrac, _ = hold_margins(make_controller("mrac", DESIGN, MRAC_SHIPPED), DESIGN, 0.0)
    assert mrac.delay_s == pytest.approx(0.0122, abs=5e-4)
    nn, _ = hold_margins(make_controller("nn-mrac", DESIGN, {"saturation": "hedge", "variant": "paper"}), DESIGN, 0.0)
    assert nn.spectral_radius == pytest.approx(1.0011, abs=1e-4) and nn.delay_s == 0.0
    off, _ = hold_margins(make_controller("nn-mrac", DESIGN, {"mode": "offline", "variant": "paper"}), DESIGN, 0.0)
    assert off.spectral_radius == pytest.approx(1.0086, abs=1e-4)


@pytest.mark.parametrize("name,settings", [("mrac", MRAC_SHIPPED), ("mrac", {"variant": "landau"}),
                                           ("nn-mrac", {"saturation": "hedge"}), ("pid", None), ("lqr", None)])
def test_state_vector_round_trip(name, settings):
    """After load_state_vector(state_vector()) a controller steps exactly as it would have: the
    vector holds every state the law reads (drop one, e.g. the reference model, and this fails)."""
    c = make_controller(name, DESIGN, settings)
    rng = np.random.default_rng(1)
    xs = [np.array([0.05, 0.02, 0.5, -0.05]) * rng.normal(size=4) for _ in range(80)]
    for x in xs[:40]:
        c.control(0.0, x, 1.0)
    saved = c.state_vector()
    ahead = [c.control(0.0, x, 1.0) for x in xs[40:]]
    other = make_controller(name, DESIGN, settings)
    other.load_state_vector(saved)
    assert [other.control(0.0, x, 1.0) for x in xs[40:]] == ahead
    assert np.array_equal(other.state_vector(), c.state_vector())


def test_prefilter_state_vector_round_trip():
    from auv_sim.controllers.prefilter import Prefiltered
    from auv_sim.controllers.reference_model import reference_settings

    ref = reference_settings("prefilter", None).build(DESIGN, DESIGN.fin_limit_rad, "prefilter")
    c = Prefiltered(make_controller("lqr", DESIGN), ref.Am, ref.Bm)
    for _ in range(30):
        c.control(0.0, np.zeros(4), 2.0)
    saved = c.state_vector()
    ahead = [c.control(0.0, np.zeros(4), 2.0) for _ in range(30)]
    other = Prefiltered(make_controller("lqr", DESIGN), ref.Am, ref.Bm)
    other.load_state_vector(saved)
    assert [other.control(0.0, np.zeros(4), 2.0) for _ in range(30)] == ahead and len(saved) == 5


def test_bisection_finds_the_linearised_margins_on_the_linear_plant():
    """LQR at a 0 m hold on the linear plant (the design model) at a 2 ms physics step: the
    smallest destabilising delay is the linearised delay margin rounded up to the step, and the
    smallest fin effectiveness that destabilises is the lower gain margin within 2 %."""
    from auv_sim.experiments.margin_check import fin_gain_limit, hold_scenario, smallest_delay

    dt = 0.002
    sc = hold_scenario(load("lqr-step"), 0.0, kind="linear", dt_s=dt)
    m, _ = hold_margins(make_controller("lqr", DESIGN), DESIGN, 0.0, fin=FinConfig(limit_rad=DESIGN.fin_limit_rad),
                        dt_s=dt)
    assert m.delay_s <= smallest_delay(sc) <= m.delay_s + dt + 1e-9
    assert fin_gain_limit(sc, "lower") == pytest.approx(m.gain_lower, rel=0.02)
