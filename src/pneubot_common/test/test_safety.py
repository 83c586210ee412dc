"""Unit tests of the safety supervisor, trigger by trigger (docs/design.md, "Safety").

Every trigger test runs the supervisor at dt = 0.01 s with a command that
differs from the float value, fires the trigger, and checks the state, the
reason, and the ramp: linear from the last applied voltage to the float
value, no step larger than |u_last - u_float| * dt / stop_time, and the
float value reached by stop_time after the latch.
"""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from pneubot_common.errors import SafetyConfigError
from pneubot_common.safety import (
    STAMP_SLACK_S,
    SafetyConfig,
    SafetyInputs,
    SafetyState,
    SafetySupervisor,
    TaskWorkspace,
    make_float_voltage,
    samples_fresh,
)

NAMES = ['joint1', 'joint2', 'joint3']
DT = 0.01
STOP = 0.1
TOL = 1e-9
Q0 = np.array([0.0, 0.3, -0.6])
XY0 = np.array([0.0, 0.5])
U_CMD = np.array([4.0, -6.0, 7.0])
DAMPING = np.array([0.03, 0.03, 0.03])


def gravity_v(q):
    """A stand-in gravity-balance voltage (V) that depends on the pose."""
    return np.array([0.0, 1.5 * math.cos(q[1]), 0.8 * math.cos(q[1] + q[2])])


FLOAT = make_float_voltage(gravity_v, DAMPING)
U_FLOAT0 = FLOAT(Q0, np.zeros(3))


class Rig:
    """Supervisor plus a 100 Hz clock and healthy default measurements."""

    def __init__(self, config=None, float_voltage=FLOAT, on_transition=None):
        self.sup = SafetySupervisor(config or SafetyConfig(), NAMES,
                                    float_voltage, on_transition)
        self.k = 0
        self.outputs = []
        self.times = []

    @property
    def t(self):
        return self.k * DT

    def inputs(self, **kw):
        values = dict(now_s=self.t, q=Q0.copy(), qd_est=np.zeros(3),
                      endpoint_xy=XY0.copy(), force_n=np.zeros(3),
                      sensors_fresh=True, late=False)
        values.update(kw)
        return SafetyInputs(**values)

    def send(self, u=U_CMD, age=0.0, stamp=None, names=NAMES):
        stamp = self.t if stamp is None else stamp
        return self.sup.on_command(self.t, stamp, list(u), age, names)

    def cycle(self, send=True, u=U_CMD, age=0.0, **kw):
        if send:
            self.send(u, age)
        out = self.sup.step(self.inputs(**kw))
        self.outputs.append(out)
        self.times.append(self.t)
        self.k += 1
        return out

    def start(self):
        """Three cycles NOT_STARTED, reset, two cycles OK at U_CMD."""
        for _ in range(3):
            assert self.cycle().state == SafetyState.NOT_STARTED
        self.send()
        ok, msg = self.sup.reset(self.inputs())
        assert ok, msg
        self.sup.step(self.inputs())
        self.k += 1
        for _ in range(2):
            out = self.cycle()
            assert out.state == SafetyState.OK
            np.testing.assert_array_equal(out.u, U_CMD)
        return self

    def run(self, n, **kw):
        return [self.cycle(**kw) for _ in range(n)]


def first_latched(outputs):
    return next(i for i, o in enumerate(outputs)
                if o.state == SafetyState.PROTECTIVE_STOP)


def assert_ramp(outputs, times, u_last, u_float, t_latch):
    """Linear from u_last at t_latch to u_float at t_latch + STOP, then hold."""
    bound = np.abs(u_last - u_float) * DT / STOP + TOL
    previous = u_last
    for out, t in zip(outputs, times):
        assert out.state == SafetyState.PROTECTIVE_STOP
        step = np.abs(out.u - previous)
        assert np.all(step <= bound), (t, step, bound)
        alpha = min(1.0, (t - t_latch) / STOP)
        np.testing.assert_allclose(
            out.u, (1 - alpha) * u_last + alpha * u_float, atol=1e-6)
        if t >= t_latch + STOP - 1e-12:
            np.testing.assert_allclose(out.u, u_float, atol=TOL)
        previous = out.u
    # The ramp really ran: the run covers the stop time, and midway it was
    # halfway (a step to the float value would fail here).
    assert times[-1] >= t_latch + STOP
    mid = [o.u for o, t in zip(outputs, times)
           if abs(t - (t_latch + STOP / 2)) < 1e-9]
    if mid:
        np.testing.assert_allclose(mid[0], 0.5 * (u_last + u_float),
                                   atol=1e-6)


def trigger_and_check(rig, n, reason, source, u_float=U_FLOAT0,
                      latch_at_step=True, **kw):
    """Run n cycles with the trigger applied, check latch, reason, ramp."""
    u_last = rig.outputs[-1].u.copy()
    start = len(rig.outputs)
    rig.run(n, **kw)
    outs, times = rig.outputs[start:], rig.times[start:]
    i = first_latched(outs)
    latched, ltimes = outs[i:], times[i:]
    assert latched[0].reason == reason
    assert latched[0].source == source
    assert rig.sup.state == SafetyState.PROTECTIVE_STOP
    if latch_at_step:
        # Detected in this cycle: its output is the last applied value.
        np.testing.assert_array_equal(latched[0].u, u_last)
    assert_ramp(latched, ltimes, u_last, u_float, ltimes[0])
    return i


# --- start-up ------------------------------------------------------------

def test_not_started_at_construction_outputs_float_value_without_ramp():
    rig = Rig()
    assert rig.sup.state == SafetyState.NOT_STARTED
    assert rig.sup.reason == 'not started'
    out = rig.cycle()
    assert out.state == SafetyState.NOT_STARTED
    assert out.reason == 'not started'
    # The command is accepted but not applied: the float value is, at once.
    np.testing.assert_allclose(out.u, U_FLOAT0, atol=TOL)
    np.testing.assert_allclose(U_FLOAT0, [0.0, 1.4330, 0.7643], atol=1e-4)
    assert out.counts['accepted'] == 1


def test_not_started_with_failed_angle_gives_zero_volts():
    rig = Rig()
    out = rig.cycle(q=None, endpoint_xy=None)
    np.testing.assert_array_equal(out.u, np.zeros(3))
    assert rig.cycle(q=np.array([0.0, np.nan, 0.0])).u.tolist() == [0, 0, 0]


def test_non_finite_or_huge_float_value_is_made_safe():
    rig = Rig(float_voltage=lambda q, qd: np.array([np.nan, np.inf, 25.0]))
    out = rig.cycle()
    # Not finite: equal pressures (0 V); finite but out of range: clamped.
    np.testing.assert_array_equal(out.u, [0.0, 0.0, 10.0])
    assert out.clamped.tolist() == [False, False, True]


def test_reset_from_not_started_refused_without_command():
    rig = Rig()
    rig.cycle(send=False)
    ok, msg = rig.sup.reset(rig.t)
    assert not ok
    assert msg == 'reset refused: no valve command received'
    assert rig.sup.state == SafetyState.NOT_STARTED


def test_first_command_after_reset_taken_as_is():
    rig = Rig().start()
    np.testing.assert_array_equal(rig.outputs[-1].u, U_CMD)
    assert np.all(np.abs(U_CMD - U_FLOAT0) > 2.0)  # a step, by design


# --- triggers ------------------------------------------------------------

def test_missing_command_latches_after_timeout():
    rig = Rig().start()
    t_last_cmd = rig.times[-1]
    outs = rig.run(5, send=False)
    # 50 ms without a command is still within the timeout ...
    assert all(o.state == SafetyState.OK for o in outs)
    np.testing.assert_array_equal(outs[-1].u, U_CMD)  # command held
    # ... the sixth missing sample (60 ms) latches.
    i = trigger_and_check(rig, 15, 'no valve command for 60 ms', 'watchdog',
                          send=False)
    assert i == 0
    assert rig.times[-15] == pytest.approx(t_last_cmd + 0.06)


def test_stale_demand_latches_on_arrival():
    rig = Rig().start()
    verdict = rig.send(age=0.05)  # at the limit: accepted
    assert verdict.accepted
    rig.sup.step(rig.inputs())
    rig.k += 1
    u_last = U_CMD
    verdict = rig.send(age=0.08)
    assert not verdict.accepted
    assert verdict.reason == 'joint demand stale: age 80 ms > 50 ms'
    assert rig.sup.state == SafetyState.PROTECTIVE_STOP
    outs = rig.run(12, send=False)
    # Latched at the arrival time, which is this cycle's time: alpha = 0.
    np.testing.assert_array_equal(outs[0].u, u_last)
    assert outs[0].reason.startswith('joint demand stale')
    assert outs[0].source == 'command'
    assert_ramp(outs, rig.times[-12:], u_last, U_FLOAT0, rig.times[-12])


def test_silent_sensors_latch():
    rig = Rig().start()
    trigger_and_check(
        rig, 12, 'sensors silent (no fresh joint or force reading within '
        '30 ms)', 'sensors', sensors_fresh=False)


def test_samples_fresh_helper():
    assert samples_fresh(1.0, [0.98, 0.97], 0.03)
    assert not samples_fresh(1.0, [0.98, 0.96], 0.03)
    assert not samples_fresh(1.0, [0.99, None], 0.03)


def test_nan_command_latches_and_is_refused():
    rig = Rig().start()
    verdict = rig.send(u=[np.nan, 0.0, 0.0])
    assert not verdict.accepted
    assert verdict.reason == 'NaN in valve command (joint1)'
    assert rig.sup.state == SafetyState.PROTECTIVE_STOP
    outs = rig.run(12, send=False)
    assert outs[0].reason == 'NaN in valve command (joint1)'
    assert outs[0].counts['refused'] == 1
    assert_ramp(outs, rig.times[-12:], U_CMD, U_FLOAT0, rig.times[-12])


def test_inf_command_latches_and_is_refused():
    rig = Rig().start()
    verdict = rig.send(u=[0.0, -np.inf, 0.0])
    assert not verdict.accepted
    assert verdict.reason == 'Inf in valve command (joint2)'
    outs = rig.run(12, send=False)
    assert outs[0].state == SafetyState.PROTECTIVE_STOP
    assert outs[0].source == 'command'
    assert_ramp(outs, rig.times[-12:], U_CMD, U_FLOAT0, rig.times[-12])


def test_nan_demand_age_latches():
    rig = Rig().start()
    verdict = rig.send(age=float('nan'))
    assert not verdict.accepted
    assert rig.sup.reason == 'NaN in valve command (demand age)'


def test_workspace_latches():
    rig = Rig().start()
    assert rig.cycle(endpoint_xy=np.array([0.40, 0.8])).state == \
        SafetyState.OK  # on the boundary: inside
    trigger_and_check(
        rig, 12, 'end-point (x=0.450, y=0.500) m outside workspace '
        'x [-0.5, 0.4] y [0.2, 0.8] m', 'workspace',
        endpoint_xy=np.array([0.45, 0.5]))


def test_force_ceiling_latches():
    rig = Rig().start()
    # |(50, 30, 0)| = 58.3 N: below 60 N.
    assert rig.cycle(force_n=np.array([50.0, 30.0, 0.0])).state == \
        SafetyState.OK
    # |(50, 40, 0)| = 64.0 N: above.
    trigger_and_check(rig, 12, 'force 64.0 N above limit 60 N', 'force',
                      force_n=np.array([50.0, 40.0, 0.0]))


def test_force_given_as_magnitude():
    rig = Rig().start()
    trigger_and_check(rig, 12, 'force 61.0 N above limit 60 N', 'force',
                      force_n=61.0)


def test_non_finite_force_reading_latches():
    rig = Rig().start()
    trigger_and_check(rig, 12, 'force reading not finite', 'sensors',
                      force_n=np.array([0.0, np.nan, 0.0]))


def test_failed_angle_latches_and_ramps_to_zero_volts():
    rig = Rig().start()
    trigger_and_check(rig, 12, 'joint angle reading failed', 'sensors',
                      u_float=np.zeros(3), q=None, endpoint_xy=None)


def test_late_cycles_in_a_row_latch():
    rig = Rig().start()
    outs = rig.run(9, late=True)
    assert all(o.state == SafetyState.OK for o in outs)
    assert outs[-1].counts['late_in_row'] == 9
    i = trigger_and_check(rig, 12, '10 late cycles in a row', 'timing',
                          late=True)
    assert i == 0


def test_a_stalled_cycle_is_a_timing_stop_not_a_silent_controller():
    """The loop itself stalls 200 ms after a command came in time: the stop names the timing."""
    rig = Rig().start()
    rig.k += 20                                   # no cycle (and so no sample) for 200 ms
    out = rig.sup.step(rig.inputs(late=True))
    assert out.state == SafetyState.PROTECTIVE_STOP
    assert (out.reason, out.source) == ('control cycle 210 ms after the previous (more than '
                                        'timeouts.command 50 ms)', 'timing')
    # The control: cycles on time, the controller silent: the watchdog, as before.
    rig = Rig().start()
    outs = rig.run(8, send=False)
    stop = outs[first_latched(outs)]
    assert stop.source == 'watchdog' and stop.reason.startswith('no valve command for')


def test_nine_late_then_one_on_time_does_not_latch():
    rig = Rig().start()
    for _ in range(3):
        outs = rig.run(9, late=True) + [rig.cycle(late=False)]
        assert all(o.state == SafetyState.OK for o in outs)
    assert outs[-1].counts['late'] == 27
    assert outs[-1].counts['late_in_row'] == 0
    np.testing.assert_array_equal(outs[-1].u, U_CMD)


def test_stop_service_latches_from_last_step_time():
    rig = Rig().start()
    t_last = rig.times[-1]
    rig.sup.stop()
    assert rig.sup.state == SafetyState.PROTECTIVE_STOP
    assert rig.sup.reason == 'stop requested'
    assert rig.sup.source == 'service'
    outs = rig.run(12)
    # The ramp starts at the last step: the next cycle is already 1/10 on.
    np.testing.assert_allclose(outs[0].u, 0.9 * U_CMD + 0.1 * U_FLOAT0,
                               atol=1e-9)
    assert_ramp(outs, rig.times[-12:], U_CMD, U_FLOAT0, t_last)


def test_stop_from_not_started_is_reported():
    rig = Rig()
    rig.cycle()
    rig.sup.stop()
    out = rig.cycle()
    assert out.state == SafetyState.PROTECTIVE_STOP
    assert out.reason == 'stop requested'
    np.testing.assert_allclose(out.u, U_FLOAT0, atol=TOL)


def test_float_value_tracked_after_ramp():
    rig = Rig().start()
    rig.sup.stop()
    rig.run(12)
    q1 = np.array([0.0, 0.8, 0.2])
    qd = np.array([0.0, 1.0, -2.0])
    out = rig.cycle(q=q1, qd_est=qd)
    expected = gravity_v(q1) - DAMPING * qd
    np.testing.assert_allclose(out.u, expected, atol=TOL)
    # Damping opposes the velocity: 0.03 V per rad/s.
    np.testing.assert_allclose(out.u - gravity_v(q1), [0.0, -0.03, 0.06],
                               atol=TOL)


def test_first_cause_kept_while_latched():
    events = []
    rig = Rig(on_transition=events.append).start()
    rig.run(12, force_n=70.0)
    rig.run(3, force_n=70.0, endpoint_xy=np.array([2.0, 2.0]))
    assert rig.sup.reason == 'force 70.0 N above limit 60 N'
    assert [(e.old, e.new) for e in events] == [
        (SafetyState.NOT_STARTED, SafetyState.OK),
        (SafetyState.OK, SafetyState.PROTECTIVE_STOP)]


def test_each_transition_reported_once_in_events():
    rig = Rig()
    outs = rig.run(2)
    rig.send()
    assert rig.sup.reset(rig.inputs())[0]
    outs += rig.run(3)
    rig.sup.stop(now_s=rig.t)
    outs += rig.run(3)
    events = [e for o in outs for e in o.events]
    assert [(e.old, e.new, e.source) for e in events] == [
        (SafetyState.NOT_STARTED, SafetyState.OK, 'service'),
        (SafetyState.OK, SafetyState.PROTECTIVE_STOP, 'service')]
    assert events[0].reason == 'reset; cleared: not started'
    assert events[1].time_s == pytest.approx(0.05)
    assert sum(1 for o in outs if o.events) == 2


# --- clamping --------------------------------------------------------------

def test_out_of_range_command_clamped_and_counted_not_latched():
    rig = Rig().start()
    base = rig.outputs[-1].counts['clamped']
    outs = rig.run(5, u=[15.0, -20.0, 3.0])
    for out in outs:
        assert out.state == SafetyState.OK
        np.testing.assert_array_equal(out.u, [10.0, -10.0, 3.0])
        assert out.clamped.tolist() == [True, True, False]
    assert outs[-1].counts['clamped'] - base == 10


def test_per_joint_valve_range():
    config = SafetyConfig(u_min=[-10.0, -7.0, -2.0], u_max=[10.0, 8.0, 7.5])
    rig = Rig(config).start()
    out = rig.cycle(u=[9.0, 9.0, -9.0])
    np.testing.assert_array_equal(out.u, [9.0, 8.0, -2.0])
    assert out.clamped.tolist() == [False, True, True]
    assert out.state == SafetyState.OK


# --- reset -------------------------------------------------------------------

def test_reset_refused_while_command_missing_then_accepted():
    rig = Rig().start()
    rig.run(15, send=False)
    ok, msg = rig.sup.reset(rig.inputs())
    assert not ok
    assert msg == 'reset refused: no valve command for 160 ms'
    assert rig.sup.state == SafetyState.PROTECTIVE_STOP
    new_cmd = np.array([1.0, 2.0, -3.0])
    rig.send(u=new_cmd)
    ok, msg = rig.sup.reset(rig.inputs())
    assert ok
    assert msg == 'reset; cleared: no valve command for 60 ms'
    out = rig.cycle(send=False)
    assert out.state == SafetyState.OK
    np.testing.assert_array_equal(out.u, new_cmd)  # taken as-is


def test_reset_refused_while_force_high_then_accepted():
    rig = Rig().start()
    rig.run(12, force_n=70.0)
    ok, msg = rig.sup.reset(rig.inputs(force_n=70.0))
    assert (ok, msg) == (False, 'reset refused: force 70.0 N above limit 60 N')
    rig.cycle(force_n=10.0)
    ok, msg = rig.sup.reset(rig.t - DT)  # judged on the last step's inputs
    assert ok, msg
    assert rig.cycle().state == SafetyState.OK


def test_reset_refused_while_outside_workspace():
    rig = Rig().start()
    far = np.array([0.0, 0.9])
    rig.run(12, endpoint_xy=far)
    ok, msg = rig.sup.reset(rig.inputs(endpoint_xy=far))
    assert not ok
    assert 'outside workspace' in msg
    assert rig.sup.reset(rig.inputs())[0]


def test_reset_refused_after_nan_until_a_good_command():
    rig = Rig().start()
    rig.send(u=[np.nan, 0.0, 0.0])
    rig.sup.step(rig.inputs())
    ok, msg = rig.sup.reset(rig.inputs())
    assert not ok
    assert msg == ('reset refused: last valve command refused: '
                   'NaN in valve command (joint1)')
    rig.k += 1
    assert rig.send().accepted
    assert rig.sup.reset(rig.inputs())[0]


def test_reset_refused_after_stale_demand_until_fresh():
    rig = Rig().start()
    rig.send(age=0.2)
    ok, msg = rig.sup.reset(rig.inputs())
    assert not ok
    assert msg.endswith('joint demand stale: age 200 ms > 50 ms')
    rig.k += 1
    rig.send(age=0.01)
    assert rig.sup.reset(rig.inputs())[0]


def test_reset_refused_while_sensors_silent_or_late():
    rig = Rig().start()
    rig.run(12, sensors_fresh=False)
    ok, msg = rig.sup.reset(rig.inputs(sensors_fresh=False))
    assert not ok and msg.startswith('reset refused: sensors silent')
    rig.run(12, late=True)
    ok, msg = rig.sup.reset(rig.t - DT)
    assert (ok, msg) == (False, 'reset refused: last control cycle was late')
    rig.cycle()
    assert rig.sup.reset(rig.t - DT)[0]


def test_reset_after_stop_accepted_at_once():
    rig = Rig().start()
    rig.sup.stop()
    rig.run(2)
    rig.send()
    assert rig.sup.reset(rig.inputs()) == (True,
                                           'reset; cleared: stop requested')


# --- malformed and out-of-order commands ------------------------------------

def test_duplicate_and_out_of_order_stamps_refused_not_latched():
    rig = Rig().start()
    t = rig.t
    assert rig.send(u=[1.0, 1.0, 1.0], stamp=t).accepted
    dup = rig.send(u=[2.0, 2.0, 2.0], stamp=t)
    assert not dup.accepted and dup.reason.startswith('duplicate stamp')
    old = rig.send(u=[3.0, 3.0, 3.0], stamp=t - 0.02)
    assert not old.accepted and old.reason.startswith('out-of-order stamp')
    out = rig.sup.step(rig.inputs())
    assert out.state == SafetyState.OK
    np.testing.assert_array_equal(out.u, [1.0, 1.0, 1.0])
    assert out.counts['duplicates'] == 2
    assert out.counts['refused'] == 0


def test_stale_and_future_stamps_refused_counted_never_applied():
    rig = Rig().start()
    t = rig.t
    sup = rig.sup
    assert sup.on_command(t, t, [1.0, 1.0, 1.0], 0.0, NAMES, stamp_now_s=t).accepted
    accepted0 = sup.counts['accepted']
    old = sup.on_command(t, t - 0.06, [2.0, 2.0, 2.0], 0.0, NAMES, stamp_now_s=t)
    assert (old.accepted, old.stale_stamp) == (False, True)
    assert old.reason == f'stamped {t - 0.06:.6f} s: 60 ms old (more than timeouts.command 50 ms)'
    future = sup.on_command(t, t + 0.002, [3.0, 3.0, 3.0], 0.0, NAMES, stamp_now_s=t)
    assert (future.accepted, future.stale_stamp) == (False, True)
    assert future.reason == f'stamped {t + 0.002:.6f} s: 2 ms in the future'
    # refused first, whatever else the command holds: a NaN in a stale command does not latch
    nan = sup.on_command(t, t - 0.3, [math.nan, 0.0, 0.0], 0.0, NAMES, stamp_now_s=t)
    assert nan.stale_stamp and sup.state == SafetyState.OK
    out = sup.step(rig.inputs())
    assert out.state == SafetyState.OK
    np.testing.assert_array_equal(out.u, [1.0, 1.0, 1.0])        # the last good command, still
    assert out.counts['refused'] == 3 and out.counts['duplicates'] == 0
    assert out.counts['accepted'] == accepted0
    # inside the window (and newer than the last accepted): 40 ms old, and ahead by less than
    # the slack, both accepted
    rig.k += 5
    t = rig.t
    inside_old = sup.on_command(t, t - 0.04, [4.0, 4.0, 4.0], 0.0, NAMES, stamp_now_s=t)
    inside_new = sup.on_command(t, t + 0.5 * STAMP_SLACK_S, [5.0, 5.0, 5.0], 0.0, NAMES, stamp_now_s=t)
    assert inside_old.accepted and inside_new.accepted and not inside_new.stale_stamp
    np.testing.assert_array_equal(sup.step(rig.inputs()).u, [5.0, 5.0, 5.0])


def test_stale_stamps_not_checked_without_the_stamps_clock_and_do_not_block_a_reset():
    rig = Rig().start()
    t = rig.t
    # no stamp_now_s (the driver: now_s monotonic, stamps ROS time): a stamp 1.7e9 s ahead is accepted
    assert rig.sup.on_command(t, 1.7e9 + t, [1.0, 1.0, 1.0], 0.0, NAMES).accepted
    rig.sup.step(rig.inputs())
    rig.k += 1
    rig.sup.stop()
    t = rig.t
    assert rig.sup.on_command(t, 1.7e9 + t, [2.0, 2.0, 2.0], 0.0, NAMES).accepted
    # a late command is refused, but is not "the last command refused" that keeps a latch:
    # its stamp says nothing of the next one (a servo only late is the watchdog's)
    assert rig.sup.on_command(t, t - 0.2, [3.0, 3.0, 3.0], 0.0, NAMES, stamp_now_s=t).stale_stamp
    assert rig.sup.reset(rig.inputs()) == (True, 'reset; cleared: stop requested')
    np.testing.assert_array_equal(rig.sup.step(rig.inputs()).u, [2.0, 2.0, 2.0])


def test_duplicates_do_not_feed_the_watchdog():
    rig = Rig().start()
    stamp = rig.times[-1]
    outs = []
    for _ in range(8):
        rig.send(stamp=stamp)
        outs.append(rig.cycle(send=False))
    assert [o.state for o in outs].count(SafetyState.OK) == 5
    assert outs[5].reason == 'no valve command for 60 ms'


def test_wrong_names_or_length_refused_then_watchdog():
    rig = Rig().start()
    v = rig.send(names=['joint1', 'joint2', 'elbow'])
    assert not v.accepted and 'elbow' in v.reason
    v = rig.sup.on_command(rig.t, rig.t, [1.0, 2.0], 0.0, ['joint1', 'joint2'])
    assert not v.accepted
    v = rig.sup.on_command(rig.t, rig.t, [1.0, 2.0], 0.0, NAMES)
    assert (v.accepted, v.reason) == (False, '2 valve voltages for 3 joints')
    assert rig.sup.state == SafetyState.OK
    assert rig.sup.counts['refused'] == 3
    rig.run(8, send=False)
    assert rig.sup.reason == 'no valve command for 60 ms'


def test_command_in_any_joint_order():
    rig = Rig().start()
    rig.sup.on_command(rig.t, rig.t, [3.0, 1.0, 2.0], 0.0,
                       ['joint3', 'joint1', 'joint2'])
    out = rig.sup.step(rig.inputs())
    np.testing.assert_array_equal(out.u, [1.0, 2.0, 3.0])


# --- configuration -------------------------------------------------------------

@pytest.mark.parametrize('kwargs, expected', [
    ({'force_limit_n': -3.0},
     ['limits.force', 'force_limit_n', '-3.0', 'N', '(0, 500]']),
    ({'command_timeout_s': 0.0},
     ['timeouts.command', 'command_timeout_s', '0.0', 's', '(0, 1]']),
    ({'sensor_timeout_s': float('nan')}, ['timeouts.sensor', 'nan']),
    ({'stop_time_s': 5.0}, ['limits.stop_time', '5.0', '(0, 2]']),
    ({'late_cycles': 0}, ['timeouts.late_cycles', 'late_cycles', '0',
                          '[1, 1000]']),
    ({'late_cycles': 2.5}, ['late_cycles', '2.5', 'integer']),
    ({'u_min': 1.0}, ['valve.u_min', 'u_min', '1.0', 'V', '[-100, 0)']),
    ({'u_max': [10.0, 10.0]}, ['valve.u_max', 'u_max', 'list of 3']),
    ({'damping_v_per_rad_s': [0.03, -0.1, 0.03]},
     ['float.damping', 'damping_v_per_rad_s[1]', '-0.1', 'V/(rad/s)']),
    ({'workspace': TaskWorkspace(x_min=0.5, x_max=0.35)},
     ['workspace.x_max', '0.35', 'm', 'above workspace.x_min']),
])
def test_config_validation_names_field_value_and_range(kwargs, expected):
    with pytest.raises(SafetyConfigError) as err:
        SafetySupervisor(SafetyConfig(**kwargs), NAMES, FLOAT)
    for text in expected:
        assert text in str(err.value)
    assert isinstance(err.value, ValueError)


def test_config_from_yaml_file_matches_defaults():
    # config/safety.yaml keeps every default but the valve range, which is this
    # robot's control-voltage range (config/robot.yaml u_limit_v = 0.12 V).
    path = Path(__file__).resolve().parents[3] / 'config' / 'safety.yaml'
    config = SafetyConfig.from_dict(yaml.safe_load(path.read_text()))
    assert config == SafetyConfig(u_min=-0.12, u_max=0.12)


def test_config_from_dict_nested_and_flat():
    config = SafetyConfig.from_dict(
        {'limits': {'force': 40}, 'workspace': {'y_max': 0.7},
         'late_cycles': 4, 'valve': {'u_max': [10, 8, 6]}})
    assert config.force_limit_n == 40
    assert config.workspace == TaskWorkspace(y_max=0.7)
    assert config.late_cycles == 4
    assert config.per_joint('u_max', 3).tolist() == [10.0, 8.0, 6.0]
    with pytest.raises(SafetyConfigError, match=r'safety\.limits\.forse'):
        SafetyConfig.from_dict({'limits': {'forse': 40}})
    with pytest.raises(SafetyConfigError, match='given twice'):
        SafetyConfig.from_dict({'limits': {'force': 40}, 'force_limit_n': 30})
    with pytest.raises(SafetyConfigError, match=r'limits\.force'):
        SafetyConfig.from_dict({'safety': {'limits': {'force': 'high'}}})


def test_bad_joint_names_rejected():
    with pytest.raises(SafetyConfigError, match='joint_names'):
        SafetySupervisor(SafetyConfig(), ['joint1', 'joint1', 'joint3'], FLOAT)


# --- property: the output is always finite and in range -------------------------

WILD = st.floats(allow_nan=True, allow_infinity=True)
OPS = st.one_of(
    st.tuples(st.just('command'), st.lists(WILD, min_size=3, max_size=3),
              st.one_of(st.just(0.0), WILD), st.integers(-2, 2)),
    st.tuples(st.just('step'), st.booleans(), st.booleans(),
              st.floats(0, 100), st.booleans()),
    st.tuples(st.just('stop')),
    st.tuples(st.just('reset')),
)


@settings(max_examples=1000, deadline=None)
@given(ops=st.lists(OPS, min_size=1, max_size=40),
       float_out=st.lists(WILD, min_size=3, max_size=3),
       u_min=st.floats(-100, -0.01), u_max=st.floats(0.01, 100))
def test_output_always_finite_and_in_range(ops, float_out, u_min, u_max):
    config = SafetyConfig(u_min=u_min, u_max=u_max)
    sup = SafetySupervisor(config, NAMES,
                           lambda q, qd: np.array(float_out))
    k = 0
    last_accepted = None
    for op in ops:
        t = k * DT
        if op[0] == 'command':
            _, u, age, stamp_offset = op
            verdict = sup.on_command(t, t + stamp_offset * DT, u, age, NAMES)
            if verdict.accepted:
                last_accepted = np.array(u)
        elif op[0] == 'step':
            _, fresh, late, force, angle_ok = op
            out = sup.step(SafetyInputs(
                now_s=t, q=Q0 if angle_ok else None, qd_est=np.zeros(3),
                endpoint_xy=XY0, force_n=force, sensors_fresh=fresh,
                late=late))
            assert out.u.shape == (3,)
            assert np.all(np.isfinite(out.u))
            assert np.all(out.u >= u_min) and np.all(out.u <= u_max)
            if out.state == SafetyState.OK:
                np.testing.assert_array_equal(
                    out.u, np.clip(last_accepted, u_min, u_max))
            k += 1
        elif op[0] == 'stop':
            sup.stop()
        else:
            sup.reset(t)


def test_parameter_table_defaults_come_from_the_config_and_set_it_back():
    from pneubot_common.safety_config import parameter_specs, with_parameters
    base = SafetyConfig(force_limit_n=40.0, late_cycles=4)
    specs = {s.name: s for s in parameter_specs(base)}
    assert list(specs) == ['timeouts.command', 'timeouts.demand', 'timeouts.sensor',
                           'timeouts.late_cycles', 'limits.force', 'limits.stop_time']
    assert (specs['limits.force'].default, specs['limits.force'].unit) == (40.0, 'N')
    assert specs['timeouts.late_cycles'].integer and not specs['limits.force'].integer
    assert (specs['limits.stop_time'].lo, specs['limits.stop_time'].hi) == (0.001, 2.0)
    changed = with_parameters(base, {'timeouts.command': 0.2, 'limits.stop_time': 0.5})
    assert (changed.command_timeout_s, changed.stop_time_s, changed.force_limit_n) == (0.2, 0.5, 40.0)
    assert base.command_timeout_s == 0.05                      # a copy: the base is unchanged
