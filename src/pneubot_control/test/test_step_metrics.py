"""Step-response figures against responses whose rise, overshoot and settling are known in closed form."""
import math

import numpy as np
import pytest

from pneubot_control.step_metrics import crossing_time, overshoot_pct, rise_time, settling_time


def _second_order(t, zeta, wn):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), zeta < 1."""
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    return 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta ** 2) * np.sin(wd * t))


def test_rise_time_is_interpolated_between_samples():
    # First order, tau = 0.1 s, sampled at 100 Hz: 10-90 % rise = tau ln 9 = 219.7 ms.
    t = np.arange(0.0, 1.0, 0.01)
    y = 1.0 - np.exp(-t / 0.1)
    assert rise_time(t, y, 0.0, 1.0) == pytest.approx(0.1 * math.log(9.0), abs=1e-3)
    assert rise_time(t, 0.5 * y, 0.0, 1.0) == math.inf       # never reaches 90 %
    assert crossing_time(t, y, 0.0, 1.0, 0.5) == pytest.approx(0.1 * math.log(2.0), abs=1e-3)


def test_a_step_down_measures_as_the_same_step_up():
    t = np.arange(0.0, 2.0, 0.01)
    up = 0.3 + 0.2 * _second_order(t, 0.4, 12.0)
    down = 0.3 - 0.2 * _second_order(t, 0.4, 12.0)
    assert rise_time(t, down, 0.3, 0.1) == pytest.approx(rise_time(t, up, 0.3, 0.5), abs=1e-12)
    assert overshoot_pct(down, 0.3, 0.1) == pytest.approx(overshoot_pct(up, 0.3, 0.5), abs=1e-9)
    assert settling_time(t, down, 0.3, 0.1) == settling_time(t, up, 0.3, 0.5)


def test_overshoot_of_a_second_order_step_is_exp_of_minus_zeta_pi_over_sqrt_one_minus_zeta_squared():
    t = np.arange(0.0, 3.0, 1e-4)
    for zeta in (0.2, 0.5, 0.7):
        expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta ** 2))    # 52.7, 16.3, 4.6 %
        assert overshoot_pct(_second_order(t, zeta, 10.0), 0.0, 1.0) == pytest.approx(expected, rel=1e-4)
    assert overshoot_pct(1.0 - np.exp(-t / 0.1), 0.0, 1.0) == 0.0      # no overshoot: 0, not negative


def test_settling_time_is_the_first_sample_of_the_last_stay_in_the_band():
    # First order, tau = 0.1 s: inside 2 % from tau ln 50 = 391.2 ms on.
    t = np.arange(0.0, 1.0, 1e-3)
    y = 1.0 - np.exp(-t / 0.1)
    assert settling_time(t, y, 0.0, 1.0) == pytest.approx(0.1 * math.log(50.0), abs=1e-3)
    assert settling_time(t, y, 0.0, 1.0, band=0.05) == pytest.approx(0.1 * math.log(20.0), abs=1e-3)
    assert settling_time(t, 0.9 * y, 0.0, 1.0) == math.inf             # ends outside the band
    assert settling_time(t, np.ones_like(t), 0.0, 1.0) == 0.0          # inside from the start


def test_a_step_of_zero_or_a_band_out_of_range_is_refused():
    t = np.arange(0.0, 1.0, 0.01)
    with pytest.raises(ValueError, match='y1 must differ from y0'):
        rise_time(t, t, 0.2, 0.2)
    with pytest.raises(ValueError, match=r'band = 1.5: allowed \(0, 1\)'):
        settling_time(t, t, 0.0, 1.0, band=1.5)
