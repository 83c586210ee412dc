"""The safety supervisor from start-up to a protective stop, trigger by trigger, each with its ramp (safety_rig.py)."""

import numpy as np
import pytest

from pneubot_common.safety import SafetyState, samples_fresh
from safety_rig import DAMPING, TOL, U_CMD, U_FLOAT0, Rig, assert_ramp, first_latched, gravity_v, trigger_and_check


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


def test_an_angle_reading_that_is_not_numbers_latches_and_a_reset_refuses_it():
    # Strings in place of angles (a broken driver): the supervisor latches with the reason and
    # refuses the reset; it never raises out of the control cycle.
    rig = Rig().start()
    trigger_and_check(rig, 12, 'joint angle reading failed', 'sensors',
                      u_float=np.zeros(3), q=['a', 'b', 'c'], endpoint_xy=None)
    ok, reason = rig.sup.reset(rig.inputs(q=['a', 'b', 'c']))
    assert not ok and 'joint angle reading failed' in reason
