import math

import pytest

from auv_sim.vehicle.actuator import FinActuator, FinConfig


def test_saturation_is_symmetric():
    a = FinActuator(FinConfig(time_constant_s=0.0))
    lim = math.radians(13.6)
    assert a.update(1.0, 0.01) == pytest.approx(lim)
    assert a.update(-1.0, 0.01) == pytest.approx(-lim)
    assert a.command_rad == -1.0  # the command is kept as given, for the record


def test_first_order_lag_reaches_63_percent_in_one_time_constant():
    a = FinActuator(FinConfig(time_constant_s=0.1))
    for _ in range(10):
        a.update(0.1, 0.01)
    assert a.angle_rad == pytest.approx(0.1 * (1 - math.exp(-1)), rel=1e-9)


def test_rate_limit():
    a = FinActuator(FinConfig(time_constant_s=0.0, rate_limit_rad_s=0.5))
    a.update(0.2, 0.1)
    assert a.angle_rad == pytest.approx(0.05)


@pytest.mark.parametrize("kw", [{"limit_rad": 0.0}, {"time_constant_s": -1.0}, {"rate_limit_rad_s": 0.0},
                                {"limit_rad": float("nan")}])
def test_bad_config(kw):
    with pytest.raises(ValueError):
        FinConfig(**kw)


def test_nan_command_is_an_error():
    with pytest.raises(ValueError, match="not finite"):
        FinActuator().update(float("nan"), 0.01)
