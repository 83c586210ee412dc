"""Linearising element: U_act g(theta) = U_des, guard, and its effect on steps."""

import math

import numpy as np
import pytest

from pneubot_control.errors import ControlConfigError
from pneubot_control.linearise import Lineariser, feedforward_volts
from pneubot_control.pid import Pid, PidGains
from pneubot_control.step_metrics import overshoot_pct

# A linkage-like gain: torque arm ~ cos(theta + phi), normalised to 1 at
# theta = 0, rising for negative angles (as the paper's joints do) and
# reaching zero at theta = pi/2 - phi (the singular pose).
PHI_RAD = 0.9


def linkage_gain(theta_rad):
    return math.cos(theta_rad + PHI_RAD) / math.cos(PHI_RAD)


def test_output_times_gain_is_demand_away_from_guard():
    lin = Lineariser(linkage_gain, min_gain=0.2)
    for theta in np.linspace(-1.0, 0.4, 57):
        for u_des in (-2.5, -0.3, 0.0, 0.7, 4.0):
            u_act, clamped = lin.apply(u_des, theta)
            assert not clamped
            assert u_act * linkage_gain(theta) == pytest.approx(u_des, rel=1e-12, abs=1e-15)
    assert lin.apply(1.3, 0.0) == (pytest.approx(1.3, rel=1e-15), False)


def test_guard_clamps_gain_and_flags():
    lin = Lineariser(linkage_gain, min_gain=0.2)
    theta_guard = math.acos(0.2 * math.cos(PHI_RAD)) - PHI_RAD   # g = 0.2 exactly
    u_act, clamped = lin.apply(1.0, theta_guard - 0.01)
    assert not clamped and u_act < 5.0
    for theta in (theta_guard + 0.01, math.pi / 2 - PHI_RAD, 1.0):   # g < 0.2, 0, < 0
        u_act, clamped = lin.apply(1.0, theta)
        assert clamped
        assert u_act == pytest.approx(5.0, rel=1e-15)   # 1 V / 0.2, sign kept
        assert lin.apply(-1.0, theta) == (pytest.approx(-5.0, rel=1e-15), True)


def test_non_finite_gain_uses_guard():
    lin = Lineariser(lambda theta: math.nan, min_gain=0.5)
    assert lin.apply(1.0, 0.0) == (2.0, True)


def test_identity_passes_through():
    lin = Lineariser.identity()
    for theta in (-3.0, 0.0, 1.2):
        for u in (-7.0, 0.0, 0.25):
            assert lin.apply(u, theta) == (u, False)


@pytest.mark.parametrize('bad', [0.0, -0.1, 1.5, math.nan])
def test_min_gain_validation_names_field_and_range(bad):
    with pytest.raises(ControlConfigError, match=r'min_gain .*allowed range \(0, 1\]'):
        Lineariser(linkage_gain, min_gain=bad)


def _step_overshoots(lineariser, loop, steps_rad=(0.2, -0.2)):
    """Overshoot (%) of PID steps about theta = 0 on a plant with g(theta) on its input."""
    gains = PidGains(kp=0.4, ki=0.2, kd=0.0)
    result = []
    for step in steps_rad:
        pid = Pid(gains, 0.01)
        pid.reset(0.0, 0.0)

        def control(k, r, y_meas):
            return lineariser.apply(pid.update(r, y_meas).u, y_meas)[0]
        y, _, _ = loop(control, np.full(300, step), gain_fn=linkage_gain)
        result.append(overshoot_pct(y, 0.0, step))
    return result


def test_lineariser_equalises_positive_and_negative_steps(loop):
    """With the element the +/-0.2 rad overshoots agree within 2 pp; without, not."""
    up, down = _step_overshoots(Lineariser(linkage_gain), loop)
    assert abs(up - down) < 2.0
    assert 10.0 < up < 20.0            # the loop does overshoot (measured 14.0 %)
    up_raw, down_raw = _step_overshoots(Lineariser.identity(), loop)
    # the plant gain is 0.73 at +0.2 rad and 1.23 at -0.2 rad: measured 11.0 % vs 16.3 %
    assert down_raw - up_raw > 4.0


def test_feedforward_balances_external_torque():
    """u_ff through the lineariser makes the cylinder torque cancel tau_ex at any angle."""
    k_tau_nm_per_v = 3.5
    lin = Lineariser(linkage_gain)
    for tau_ex in (-4.0, 0.0, 2.5):
        for theta in (-0.6, 0.0, 0.3):
            u_act, _ = lin.apply(feedforward_volts(tau_ex, k_tau_nm_per_v), theta)
            cylinder_torque_nm = k_tau_nm_per_v * linkage_gain(theta) * u_act
            assert cylinder_torque_nm + tau_ex == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ControlConfigError, match=r'torque_per_volt_nm_per_v = 0.0 N m/V'):
        feedforward_volts(1.0, 0.0)
