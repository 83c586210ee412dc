"""Sensor dropout (docs/faults.md): the sim's injected gap of 20 ms, 200 ms and 2 s, timeouts.sensor = 30 ms.

The graph: sim (realtime, 100 Hz) + servo (PID: the pole-placement default chatters at rest,
see test_faults_kill.py) + admittance. inject_sensor_gap_s is set through
the sim's parameter service; for that long the sim publishes no /joint_states,
/ft_sensor/wrench or /sim/ground_truth (it keeps publishing /valve_state).

- 20 ms: two samples missing, the newest sample is at most 20 ms old at any cycle: ridden
  through, the state stays OK.
- 200 ms and 2 s: latched "sensors silent" at the first cycle whose newest sample is older
  than 30 ms (40 ms after the last sample on time); nothing moves on stale data: no valve
  command is accepted during the gap (none comes: the servo runs on /joint_states), the
  applied voltages ramp to the float value of the last measured pose (gravity balance; no
  damping term, the velocity being unknown) and stay there, and the arm stays where it was.
  The state stays latched after the sensors return, until
  /safety/reset.

A late cycle on a loaded machine makes the newest sample look older than it is: a 20 ms
attempt whose sample stamps show a spacing above the one the gap itself makes, or a long-gap
attempt that a late cycle latched first, is repeated (at most five times), and says so.
"""
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from pneubot_description.model import RobotModel
from pneubot_msgs.msg import SafetyStatus
from faults_helpers import DT, STOP_TIME, FaultGraph, set_parameters, stamp_s

SENSOR_TIMEOUT_S = 0.03
ATTEMPTS = 5


@pytest.fixture(scope='module')
def model():
    return RobotModel.load()


def _inject(g, gap_s):
    """Set inject_sensor_gap_s; returns the wall time just before the call."""
    t = time.time()
    res = set_parameters(g.w, 'pneubot_sim', [Parameter('inject_sensor_gap_s', Parameter.Type.DOUBLE, gap_s)])
    assert res is not None and res[0].successful, res
    return t


def _sample_gap(g, t_from, t_to):
    """Largest spacing of consecutive /joint_states stamps in [t_from, t_to], and where it starts."""
    st = np.array([stamp_s(m.header.stamp) for m in g.joints])
    sel = np.nonzero((st >= t_from) & (st <= t_to))[0]
    if sel.size < 2:
        return None, None
    d = np.diff(st[sel])
    i = int(np.argmax(d))
    return float(d[i]), float(st[sel][i])


@pytest.mark.parametrize('gap_s', [0.02, 0.2, 2.0])
def test_sensor_gap(launcher, ros_context, model, gap_s):
    g = FaultGraph(launcher, ros_context, name='fault_sensor_watcher', model=model)
    try:
        g.start_graph(names=('sim', 'servo', 'admittance'), sim_params=[f'timeouts.sensor:={SENSOR_TIMEOUT_S}'],
                      node_params={'servo': ['controller:=pid']})
        # On time, a gap of g s leaves consecutive samples ceil(g / dt) + 1 periods apart at most.
        on_time = (np.ceil(gap_s / DT - 1e-9) + 1) * DT + 0.0005
        for attempt in range(ATTEMPTS):
            g.stable_ok(therapy=False)
            n_status = len(g.status)
            t_set = _inject(g, gap_s)
            g.spin_for(gap_s + 1.0)
            spacing, t_last = _sample_gap(g, t_set - 0.05, t_set + gap_s + 0.5)
            stops = [s for s in g.status[n_status:] if s[1] == SafetyStatus.PROTECTIVE_STOP]
            if gap_s < SENSOR_TIMEOUT_S:      # valid if the cycles ran on time, and no other stop
                valid = spacing is not None and spacing <= on_time and all(
                    'sensors silent' in s[2] for s in stops)
            else:                             # valid if the gap, not a late cycle, latched first
                valid = spacing is not None and bool(stops) and 'sensors silent' in stops[0][2]
            if valid:
                break
            print(f'{gap_s} s gap, attempt {attempt}: sample spacing {spacing * 1e3:.1f} ms (on time '
                  f'<= {on_time * 1e3:.1f} ms), stops {[s[2] for s in stops]}: a late cycle; again')
            g.spin_for(0.2)
        else:
            raise AssertionError(f'no on-time attempt in {ATTEMPTS}')
        assert spacing >= gap_s, f'the gap was not injected: largest sample spacing {spacing} s'

        if gap_s < SENSOR_TIMEOUT_S:
            print(f'{gap_s * 1e3:.0f} ms sensor gap: samples {spacing * 1e3:.1f} ms apart, ridden through '
                  f'(state {g.state}, no stop in {gap_s + 1.0:.1f} s)')
            assert not stops and g.state == SafetyStatus.OK
            return

        assert stops, f'no stop after a {gap_s} s sensor gap'
        _, _, reason, source, t_latch = stops[0]
        latency = t_latch - t_last
        # The arm across the gap (ground truth is not published during it): the last sample
        # before and the first after.
        truth = {round(stamp_s(m.header.stamp), 4): m for m in g.truth}
        keys = sorted(truth)
        before = max(k for k in keys if k <= t_last + 1e-4)
        after = min(k for k in keys if k > t_last + 1e-4)
        moved = np.abs(np.array(truth[after].position) - np.array(truth[before].position))
        # Allowed: the motion the arm had when the sensors went silent, over the ramp (the valves
        # still drive it until the float value is reached), plus float creep.
        speed0 = np.abs(np.array(truth[before].velocity))
        allowed = speed0 * (STOP_TIME + 0.05) + 0.005 + 0.005 * spacing
        # The valves during the gap: the ramp to the float value, then that value, unchanged.
        during = [v for v in g.valve if t_latch + STOP_TIME + DT < stamp_s(v.header.stamp) < t_last + spacing - 1e-4]
        applied = np.array([v.applied for v in during])
        commanded = np.array([v.commanded for v in g.valve
                              if t_last + 0.02 < stamp_s(v.header.stamp) < t_last + spacing - 1e-4])
        # Float value of the last measured pose, without the damping term (the velocity is unknown).
        q_last = next(np.array(m.position) for m in g.joints if abs(stamp_s(m.header.stamp) - t_last) < 1e-6)
        u_float = model.balance_voltage(q_last)
        g.spin_for(0.5)
        still_latched = g.state == SafetyStatus.PROTECTIVE_STOP
        print(f'{gap_s * 1e3:.0f} ms sensor gap: latched {latency * 1e3:.0f} ms after the last sample '
              f'(timeouts.sensor {SENSOR_TIMEOUT_S * 1e3:.0f} ms): {reason!r} from {source}; across the '
              f'{spacing:.2f} s without samples the arm moved {np.round(moved * 1e3, 2)} mrad (allowed '
              f'{np.round(allowed * 1e3, 1)}: speed at the gap x (stop time + 50 ms) + 5 mrad + 5 mrad/s); applied '
              f'voltages during the gap spread {np.ptp(applied, axis=0).max() * 1e3:.4f} mV over '
              f'{len(applied)} samples, {np.abs(applied - u_float).max() * 1e3:.4f} mV from the float value '
              f'of the last pose; commanded unchanged: {bool(np.ptp(commanded, axis=0).max() == 0.0)}; '
              f'latched after the sensors returned: {still_latched}')
        assert 'sensors silent' in reason and source == 'sensors'
        assert SENSOR_TIMEOUT_S < latency < 3 * 0.1
        assert len(applied) >= int(gap_s / DT) - 15
        assert np.ptp(applied, axis=0).max() < 1e-9            # nothing follows stale data
        assert np.abs(applied - u_float).max() < 1e-9           # the float value of the last pose
        assert np.ptp(commanded, axis=0).max() == 0.0           # no command accepted meanwhile
        assert np.all(moved < allowed)                          # no drive on stale data
        assert still_latched
        g.reset_to_ok()                                         # the cause is gone
    finally:
        g.close()
