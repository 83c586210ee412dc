"""PID: terms, derivative on measurement, anti-windup, bumpless reset and retune."""

import math

import numpy as np
import pytest

from pneubot_control.errors import ControlConfigError
from pneubot_control.pid import Pid, PidGains
from pneubot_control.step_metrics import overshoot_pct

DT_S = 0.01


def test_terms_match_closed_form_for_a_ramp():
    """Demand 1 rad, measurement a ramp v t: p, i, d against their closed forms."""
    kp, ki, kd, tf_s, v = 2.0, 3.0, 0.5, 0.02, 0.5
    pid = Pid(PidGains(kp, ki, kd, derivative_filter_s=tf_s), DT_S)
    beta = tf_s / (tf_s + DT_S)
    integral = 0.0
    for k in range(60):
        y = v * k * DT_S
        out = pid.update(1.0, y)
        e = 1.0 - y
        integral += ki * DT_S * e
        assert out.p == pytest.approx(kp * e, abs=1e-12)
        assert out.i == pytest.approx(integral, abs=1e-12)
        # backward-Euler filtered derivative of a ramp: v (1 - beta^k)
        assert out.d == pytest.approx(-kd * v * (1.0 - beta ** k), abs=1e-12)
        assert out.u == out.u_unsat == pytest.approx(out.p + out.i + out.d, abs=1e-15)
    # the filtered derivative has converged to the ramp rate
    assert out.d == pytest.approx(-kd * v, rel=1e-9)


def test_unfiltered_derivative_is_backward_difference():
    pid = Pid(PidGains(0.0, 0.0, 0.2, derivative_filter_s=0.0), DT_S)
    ys = [0.0, 0.01, 0.03, 0.02]
    outs = [pid.update(0.0, y) for y in ys]
    for k in range(1, len(ys)):
        assert outs[k].d == pytest.approx(-0.2 * (ys[k] - ys[k - 1]) / DT_S, abs=1e-12)


def test_output_clamp():
    pid = Pid(PidGains(10.0, 0.0, 0.0, u_min=-0.5, u_max=0.8), DT_S)
    assert pid.update(1.0, 0.0).u == 0.8
    assert pid.update(-1.0, 0.0).u == -0.5
    out = pid.update(0.01, 0.0)
    assert out.u == out.u_unsat == pytest.approx(0.1)


def test_demand_step_gives_no_derivative_kick():
    gains = PidGains(kp=0.5, ki=2.0, kd=0.05, derivative_filter_s=0.02)
    pid = Pid(gains, DT_S)
    for _ in range(20):
        before = pid.update(0.0, 0.0)
    out = pid.update(0.3, 0.0)           # demand steps 0 -> 0.3 rad, y unchanged
    assert out.d == 0.0
    assert out.u - before.u == pytest.approx((0.5 + 2.0 * DT_S) * 0.3, abs=1e-15)
    # derivative on the error would have kicked by kd * 0.3 / (Tf + dt) = 0.5 V
    assert out.u < 0.5 * 0.3 + 0.1


def _saturated_step_overshoot(mode, loop, step_rad=0.5, u_lim=0.1):
    gains = PidGains(kp=0.5, ki=2.0, kd=0.01, u_min=-u_lim, u_max=u_lim,
                     antiwindup=mode)
    pid = Pid(gains, DT_S)
    y, _, u = loop(lambda k, r, ym: pid.update(r, ym).u, np.full(500, step_rad))
    assert np.max(np.abs(u)) == pytest.approx(u_lim)          # it did saturate
    assert abs(y[-1] - step_rad) < 0.01 * step_rad            # and settled
    return overshoot_pct(y, 0.0, step_rad)


def test_antiwindup_reduces_overshoot_of_saturating_step(loop):
    """0.5 rad step, +/-0.1 V clamp on the paper's joint3 model.

    Measured: none 40.0 %, conditional 6.4 %, back calculation 1.6 %.
    """
    none = _saturated_step_overshoot('none', loop)
    conditional = _saturated_step_overshoot('conditional', loop)
    back = _saturated_step_overshoot('back_calculation', loop)
    assert none > 30.0
    assert conditional < 10.0
    assert back < 5.0
    assert none - max(conditional, back) > 25.0


def test_no_clamp_all_modes_identical(loop):
    """Without saturation the anti-windup mode changes nothing."""
    runs = []
    for mode in ('none', 'conditional', 'back_calculation'):
        pid = Pid(PidGains(0.5, 2.0, 0.01, antiwindup=mode), DT_S)
        runs.append(loop(lambda k, r, ym: pid.update(r, ym).u, np.full(200, 0.2))[2])
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


def _steady_state_with_load(loop, gains, load_v=-0.05, n=1500):
    """Run the loop to steady state holding 0.1 rad against a constant load."""
    pid = Pid(gains, DT_S)
    y, y_meas, u = loop(lambda k, r, ym: pid.update(r, ym).u, np.full(n, 0.1),
                        load_v=load_v)
    return pid, y_meas[-1], u[-1]


def test_reset_is_bumpless(loop):
    gains = PidGains(0.5, 2.0, 0.01)
    old, y_ss, u_ss = _steady_state_with_load(loop, gains)
    assert u_ss == pytest.approx(0.05, abs=1e-9)      # integrator holds the load
    new = Pid(PidGains(1.0, 5.0, 0.02), DT_S)
    new.reset(y_ss, u_out=u_ss)
    out = new.update(y_ss, y_ss)                       # demand set to the measured angle
    assert abs(out.u - u_ss) < 1e-9
    assert out.d == 0.0 and out.p == 0.0


def test_reset_at_a_tracking_error_continues_from_u_out():
    """A PID taking over at 20 mrad of error starts at u_out, not u_out + kp e."""
    pid = Pid(PidGains(2.0, 1.0, 0.0), DT_S)
    pid.reset(0.38, u_out=0.02, demand=0.40)
    out = pid.update(0.40, 0.38)
    assert out.u == pytest.approx(0.02 + 1.0 * DT_S * 0.02, abs=1e-12)   # only the integral's own step
    assert out.p == pytest.approx(0.04, abs=1e-12)


def test_set_gains_is_bumpless_at_steady_state(loop):
    pid, y_ss, u_ss = _steady_state_with_load(loop, PidGains(0.5, 2.0, 0.01))
    pid.set_gains(PidGains(1.2, 0.5, 0.03, derivative_filter_s=0.05))
    assert abs(pid.update(0.1, y_ss).u - u_ss) < 1e-9


def test_set_gains_mid_transient_keeps_output():
    """Retuning while the error is large keeps the applied output on the next sample."""
    pid = Pid(PidGains(0.5, 2.0, 0.01), DT_S)
    for k in range(10):
        last = pid.update(0.3, 0.01 * k)
    pid.set_gains(PidGains(2.0, 0.0, 0.0))
    # same error and measurement as the last sample: only the integrator step differs
    again = pid.update(0.3, 0.09)
    assert again.u == pytest.approx(last.u, abs=1e-12)


@pytest.mark.parametrize('field, value, pattern', [
    ('kp', -1.0, r'kp = -1.0 V/rad: allowed range \[0, inf\) V/rad'),
    ('ki', math.nan, r'ki = nan V/\(rad s\)'),
    ('kd', -0.1, r'kd = -0.1 V s/rad'),
    ('derivative_filter_s', -0.01, r'derivative_filter_s = -0.01 s'),
    ('antiwindup', 'clamp', r"antiwindup = 'clamp': allowed values"),
    ('tracking_s', 0.0, r'tracking_s = 0.0 s: allowed range \(0, inf\) s'),
    ('u_max', -2.0, r'u_max = -2.0 V: allowed range \(u_min, inf\] V'),
])
def test_gain_validation_names_field_value_unit_range(field, value, pattern):
    kwargs = dict(kp=1.0, ki=0.0, kd=0.0, u_min=-1.0, u_max=1.0)
    kwargs[field] = value
    with pytest.raises(ControlConfigError, match=pattern):
        PidGains(**kwargs).validate()


def test_sample_time_validation():
    with pytest.raises(ControlConfigError, match=r'dt_s = 0.0 s: allowed range'):
        Pid(PidGains(1.0, 0.0, 0.0), 0.0)
