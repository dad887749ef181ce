"""Controllers on the linear plant (fast): tracking, adaptation, Lyapunov laws, limits, bad settings."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from auv_sim.vehicle import linear
from auv_sim.experiments.closed_loop import run_closed_loop
from auv_sim.vehicle.linear_plant import LinearPlant
from auv_sim.experiments.signals import DepthCommand, Disturbances
from auv_sim.controllers import SettingsError, available_controllers, make_controller
from auv_sim.controllers.nn_mrac import NNMRAC

NOMINAL = linear.from_coefficients("prestero-table-9.3")
PLUS30 = linear.from_coefficients("prestero-table-9.3", scale={"hydrodynamic": 1.3})


def run(name, settings=None, plant=NOMINAL, duration=30.0, dist=Disturbances()):
    c = make_controller(name, NOMINAL, settings)
    return c, run_closed_loop(LinearPlant(plant), c, DepthCommand(), duration, disturbances=dist)


def test_mrac_follows_its_reference_model_on_the_nominal_plant():
    _, r = run("mrac")
    err = np.abs(r["z"] - r["ctrl_ref"])
    print(f"max |z - z_m| = {err.max() * 100:.2f} cm")
    assert err.max() < 0.01


def test_adaptation_beats_fixed_gains_on_plus_30_percent():
    _, fixed = run("mrac", {"alpha": 1e-9, "beta": 1e-9}, PLUS30)
    _, adaptive = run("mrac", {}, PLUS30)
    e_fixed = np.abs(fixed["z"] - fixed["ctrl_ref"]).max()
    e_adapt = np.abs(adaptive["z"] - adaptive["ctrl_ref"]).max()
    print(f"worst tracking error +30 %: fixed {e_fixed:.3f} m, adaptive {e_adapt:.3f} m")
    assert e_adapt < 0.5 * e_fixed


def test_mrac_integral_law_decreases_lyapunov_function_on_matched_plant():
    """Continuous time, matched uncertainty (A_p = A + B dK, B_p = B): V = e'Pe + ~K a^-1 ~K' + ~k_u^2/b
    must be non-increasing with dV/dt = -e'Qe. A flipped sign in the law makes V grow. (The Landau law
    as it stands, variant "landau": the bounded default's normalisation trades this V for others.)"""
    c = make_controller("mrac", NOMINAL, {"alpha": 2.0, "beta": 2.0, "variant": "landau"})
    dk = np.array([0.3, -0.2, 0.05, 0.4])
    a_p = NOMINAL.A + NOMINAL.B @ dk[None, :]
    b = NOMINAL.B[:, 0]
    kx_star, ku_star = c.Kx0 - dk, c.Ku0  # gains that make the matched plant follow A_m
    u_m = 2.0

    def rhs(t, s, sign=1.0):
        x, xm, kx, ku = s[:4], s[4:8], s[8:12], s[12]
        u = kx @ x + ku * u_m
        y_e = c.output_error(x, xm)
        dkx, dku, _ = c.adaptation_rates(x, u_m, y_e)
        return np.concatenate((a_p @ x + b * u, c.ref.Am @ xm + c.ref.Bm[:, 0] * u_m, sign * dkx, [sign * dku]))

    s0 = np.concatenate((np.zeros(8), c.Kx0, [c.Ku0]))
    for sign, should_decrease in ((1.0, True), (-1.0, False)):
        sol = solve_ivp(rhs, (0, 10), s0, args=(sign,), rtol=1e-9, atol=1e-12, t_eval=np.linspace(0, 10, 201))
        v = [c.lyapunov(y[:4], y[4:8], y[8:12], y[12], kx_star, ku_star) for y in sol.y.T]
        increases = np.diff(v).max()
        if should_decrease:
            assert increases < 1e-9 * v[0]
        else:
            assert increases > 1e-3 * v[0]


@pytest.mark.parametrize("adapt_bias", [True, False])
def test_nn_online_law_step_decreases_lyapunov_27(adapt_bias):
    """One Euler step of eq. (26) on a matched case decreases V of eq. (27); the opposite sign does not.
    With the output bias not adapted (the robust default), the matched case is an ideal w* whose bias
    is the fixed one (0)."""
    c = NNMRAC(NOMINAL, {"mode": "online", "gamma": 1.0, "adapt_bias": adapt_bias})
    rng = np.random.default_rng(3)
    w_star = rng.normal(0, 0.3, len(c.w0))
    if not adapt_bias:
        w_star[-1] = 0.0
    x = np.array([0.05, -0.02, 0.8, 0.1])
    xm = np.array([0.0, 0.01, 1.0, 0.05])
    h = c.hidden_output(np.array([x[2], xm[2] - x[2], 2.0]) / np.array([2.0, 0.5, 2.0]))
    w = np.zeros(len(c.w0))
    dt = 1e-3

    def v_after(sign):
        e = x - xm
        # matched error dynamics: e_dot = A_m e + B (w - w*)^T h
        e_dot = c.ref.Am @ e + c.model.B[:, 0] * ((w - w_star) @ h)
        w_new = w + sign * dt * c.weight_rate(h, float(c.model.B[:, 0] @ c.P @ e))
        return c.lyapunov(e + dt * e_dot, w_new - w_star)

    v0 = c.lyapunov(x - xm, w - w_star)
    assert v_after(1.0) < v0
    assert v_after(-1.0) > v_after(1.0)


@pytest.mark.parametrize("name", ["pid", "lqr"])
def test_baselines_settle_a_2m_step(name):
    from auv_sim.experiments import metrics

    _, r = run(name, duration=40.0)
    m = metrics.compute(r["t"], r["z"], r["depth_cmd"], r["z"], r["fin"], r.fin_limit_rad, r["theta"])
    print(name, m)
    assert m.settling_time_s < 15.0 and m.overshoot_pct < 10.0 and m.steady_state_error_m < 0.02


def test_nn_mrac_offline_weights_load_and_track():
    c, r = run("nn-mrac")
    assert c.training is not None and c.training["loss_final"] < c.training["loss_initial"]
    assert np.abs(r["z"] - r["ctrl_ref"]).max() < 0.1


def test_nn_mrac_trains_on_a_small_seeded_dataset(tmp_path):
    pytest.importorskip("torch", reason="training needs the nn extra (torch); .ci/run installs it")
    from auv_sim.controllers.nn_training import TrainingConfig, train

    cfg = TrainingConfig(scales=(1.0, 1.3), disturbances=("none",), horizon_s=3.0, iterations=3, hidden=4)
    p1, m1 = train(cfg, tmp_path / "a.npz", show_progress=False)
    p2, m2 = train(cfg, tmp_path / "b.npz", show_progress=False)
    assert m1["loss_final"] < m1["loss_initial"]
    assert m1["loss_final"] == m2["loss_final"]  # seeded and reproducible
    c, r = run("nn-mrac", {"weights": str(p1), "hidden": 4}, PLUS30)
    assert np.abs(r["z"] - r["ctrl_ref"]).max() < 0.1


@pytest.mark.parametrize("name", sorted(["mrac", "nn-mrac", "pid", "lqr", "l1", "cl-mrac", "rl-ppo"]))
def test_every_controller_respects_its_fin_limit(name):
    c = make_controller(name, NOMINAL, {"fin_limit_deg": 5.0} if name != "nn-mrac" else
                        {"fin_limit_deg": 5.0, "mode": "online"})
    lim = math.radians(5.0)
    rng = np.random.default_rng(0)
    for k in range(500):
        u = c.step(k * c.period_s, rng.normal(0, [0.5, 0.5, 5.0, 0.5]), rng.normal(0, 5))
        assert abs(u) <= lim + 1e-12


def test_registry_lists_all_nine():
    """The nine shipped ones (lqr-bryson the LQR's disturbance-rejection design, lqr-scheduled its
    speed-scheduled one, rl-ppo the learned baseline), and beside them any installed entry point
    (.ci/run installs the example's)."""
    from auv_sim.controllers.plugins import catalogue

    assert [n for n, origin in catalogue() if origin.startswith("shipped")] == [
        "cl-mrac", "l1", "lqr", "lqr-bryson", "lqr-scheduled", "mrac", "nn-mrac", "pid", "rl-ppo"]
    assert set(available_controllers()) >= {"cl-mrac", "l1", "lqr", "lqr-bryson", "lqr-scheduled", "mrac", "nn-mrac",
                                             "pid", "rl-ppo"}


@pytest.mark.parametrize("name, settings, match", [
    ("mrac", {"q": [[1, 2, 0, 0], [2, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}, "'q' must be positive definite"),
    ("mrac", {"rate_hz": -5}, "'rate_hz' must be positive"),
    ("mrac", {"gamma": 1}, "unknown setting"),
    ("mrac", {"law": "magic"}, "law 'magic' unknown"),
    ("mrac", {"reference": {"overshoot": 3}}, "reference"),
    ("lqr", {"r": 0.0}, "'r' must be positive"),
    ("nn-mrac", {"mode": "sometimes"}, "mode 'sometimes' unknown"),
    ("pid", {"omega_pitch": float("nan")}, "'omega_pitch' must be a finite number"),
    ("bang-bang", {}, "unknown controller 'bang-bang'"),
])
def test_bad_settings_are_clear_errors(name, settings, match):
    with pytest.raises(SettingsError, match=match):
        make_controller(name, NOMINAL, settings)


def test_nan_input_is_a_clear_error():
    c = make_controller("mrac", NOMINAL)
    with pytest.raises(ValueError, match="non-finite or malformed input at t = 1.000 s"):
        c.step(1.0, np.array([0.0, np.nan, 0.0, 0.0]), 2.0)


def test_paper_law_variant_runs_and_differs():
    _, paper = run("mrac", {"law": "paper", "alpha": 0.5, "beta": 0.5}, PLUS30)
    _, integral = run("mrac", {}, PLUS30)
    assert not np.allclose(paper["fin"], integral["fin"])


def test_papers_printed_reference_model_is_available_but_not_followable():
    from auv_sim.experiments.closed_loop import ClosedLoopDiverged

    with pytest.raises(SettingsError, match=r"bounds = \"gamma-projection\": the loop with the ideal gains K\(0\) does not decay"):
        make_controller("mrac", NOMINAL, {"reference": {"source": "paper-printed"}})  # no box to bound it in
    c = make_controller("mrac", NOMINAL, {"reference": {"source": "paper-printed"}, "variant": "landau"})
    assert c.ref.erzberger_residuals[0] > 400
    with pytest.raises(ClosedLoopDiverged, match="pitch beyond"):
        run_closed_loop(LinearPlant(NOMINAL), c, DepthCommand(), 20.0)


def _linear_run(settings, plant=PLUS30, dist=Disturbances(), duration=20.0, **lin):
    c = make_controller("mrac", NOMINAL, settings)
    lp = LinearPlant(plant)
    for k, v in lin.items():
        setattr(lp, k, v)
    return c, run_closed_loop(lp, c, DepthCommand(), duration, disturbances=dist)


def test_projection_bounds_the_gains():
    free, _ = _linear_run({"variant": "landau"})
    c, _ = _linear_run({"projection": 0.01, "variant": "landau"})
    bound = 0.01 * np.maximum(np.abs(c.Kx0), 0.01)
    assert np.any(np.abs(free.Kx_i) > bound)  # without projection the gains go beyond the box
    assert np.all(np.abs(c.Kx_i) <= bound + 1e-15)


def test_dead_zone_stops_adaptation():
    c, _ = _linear_run({"dead_zone": 1e6})
    assert np.all(c.Kx_i == 0) and c.Ku_i == 0


def test_sigma_modification_leaks_the_integral_gains():
    free, _ = _linear_run({"variant": "landau"})
    leaky, _ = _linear_run({"sigma": 5.0, "variant": "landau"})
    assert np.linalg.norm(leaky.Kx_i) < 0.5 * np.linalg.norm(free.Kx_i)


def test_adaptive_bias_removes_a_constant_disturbance():
    """A constant heave force (like net buoyancy) on the linear plant: the bias term cancels it."""
    force = np.zeros(6)
    force[2] = -9.0
    errs = {}
    for gain in (0.0, 2.0):
        c, r = _linear_run({"bias_gain": gain, "alpha": 1e-9, "beta": 1e-9}, NOMINAL, duration=60.0,
                           disturbance_body=force)
        errs[gain] = abs(r["z"][-1] - r["ctrl_ref"][-1])
    assert errs[2.0] < 0.1 * errs[0.0]


def test_freeze_stops_adaptation_while_saturated():
    c = make_controller("mrac", NOMINAL, {"saturation": "freeze", "fin_limit_deg": 1.0})
    x = np.array([0.0, 0.0, 0.0, 0.0])
    c.step(0.0, x, 50.0)  # saturates
    before = c.Kx_i.copy(), c.Ku_i
    c.step(0.02, np.array([0.1, 0.1, 0.1, 0.1]), 50.0)
    assert np.array_equal(c.Kx_i, before[0]) and c.Ku_i == before[1]
