"""Sensor dropout with the hardware driver (docs/faults.md, driver variant of test_faults_sensor.py).

The rig of test/test_driver_graph.py: scripts/run_driver.py (the lifecycle node, autostart)
against pymodbus's Modbus/TCP server standing in for the analog I/O module (potentiometers
at the home pose, the module's output watchdog emulated, 100 ms) and an RDT responder
standing in for the ATI Net F/T (500 records/s, force.source = rdt); the test publishes a
constant /valve_command at 100 Hz.  timeouts.sensor = 30 ms, the specified default, and
modbus.timeout = 30 ms (the driver allows at most timeouts.sensor).  Two dropouts, each
of 20 ms, 200 ms and 2 s:

- joint readings: the module stops answering (its CPU or the network path stalls): from
  the first input read after the test asks for it (the first request of a driver cycle),
  every request waits until the gap has passed since that read, then is answered (TCP
  delivers it late).  The driver reads the
  potentiometers by a request bounded by modbus.timeout, so the joint readings cannot be
  older than that when they arrive: a 20 ms stall is a late answer (one late cycle), ridden
  through; a longer one is a request that times out, i.e. a protective stop
  "I/O error: modbus 127.0.0.1:<port>: reading input registers 0..5: ..." (the registers
  of the potentiometers and force inputs), source io, 30 ms after the read went unanswered.
  The driver can then write nothing to the module: its outputs stay where the last command
  put them until the module's own watchdog sets the safe outputs (u = 0) 100 ms after the
  last request; when the module answers again the driver reconnects, writes the safe
  outputs first and then the float value of the (static) measured pose, never a command:
  the latch holds until /safety/reset.  No /joint_states is published for the gap.
- wrench: the Net F/T stops sending (cable unplugged) while the module answers: the
  driver's newest force sample ages; at the first cycle where it is older than 30 ms the
  driver latches "sensors silent (...within 30 ms)", source sensors, and ramps the valve
  outputs linearly from the command to the float value within limits.stop_time (the
  module's register writes are the record), then holds the float value however long the
  silence lasts; after rdt.timeout (100 ms) the RDT link counts as lost and is re-opened
  when records come back.  No /ft_sensor/wrench repeats a sample the driver already
  published (the old one is not re-sent as if it were new: before the fix in
  driver_node._publish_data the driver re-published its last record, with its old stamp,
  every cycle of the silence, 14 messages in a 200 ms one).  A 20 ms silence is ridden
  through: OK throughout, the command written every cycle, one sample missing.

The specified 30 ms is used as it is, not the rig's 50 ms request and 60 ms sensor timeouts
(test_driver_graph.py): the 20 ms stall then leaves the emulator 10 ms to answer.

The emulator and the RDT responder each run in a process of their own at a real-time
priority above the driver's (pneubot_driver.testing.StandInProcess), as hardware answers
whatever the computer does; the valve commands come from this process, which also spins the
ROS executor, so on this shared 2-core machine a command can still be late by itself.
An attempt spoilt that way (the emulator answered a request later than the gap plus 5 ms,
the responder's 20 ms silence lasted more than 5 ms longer, a stop for a reason the
dropout does not cause, such as "no valve command" when this process's command timer ran
late, or a stop before the dropout) is repeated, at most five times, and says so.  Times
are the machine's monotonic clock (one for every process), on which the emulator stamps every register write as
it applies it (no write is held by a stall: asserted); the driver's ROS stamps are mapped
onto it through the wall clock.
"""
import re
import threading
import time

import numpy as np
import pytest

from pneubot_driver.testing import RdtResponder, StandInProcess
from pneubot_msgs.msg import SafetyStatus

from faults_helpers import stamp_s
from test_driver_graph import PERIOD, SAFE, STOP_TIME, U_CMD, Rig, _ramp, pair_counts

GAPS = [0.02, 0.2, 2.0]
SENSOR_TIMEOUT_S = 0.03      # timeouts.sensor, the specified default
MODBUS_TIMEOUT_S = 0.03      # modbus.timeout: at most timeouts.sensor (driver_config.py)
WATCHDOG_S = 0.1             # the module's output watchdog (Rig(watchdog=True))
SLACK = 0.05                 # DDS delivery and this machine's scheduling
ATTEMPTS = 5
LOAD_REASONS = ('no valve command', 'late cycles')


def _near(counts, ref, tol=1):
    """Register values equal to ``ref`` within ``tol`` counts: the driver's float value is the
    gravity balance at the angles it read, one quantisation step from the rig's exact pose."""
    return all(abs(int(a) - int(b)) <= tol for a, b in zip(counts, ref))


@pytest.fixture(scope='module')
def model():
    from pneubot_description.model import RobotModel
    return RobotModel.load()


class Dropout:
    """The rig, the data topics as received (arrival, stamp on this clock) and the dropouts."""

    def __init__(self, launcher, context, model, tmp_path, rdt):
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import JointState
        self.rig = Rig(launcher, context, model, tmp_path, rdt=rdt, watchdog=True,
                       **{'timeouts.sensor': SENSOR_TIMEOUT_S, 'modbus.timeout': MODBUS_TIMEOUT_S})
        self.emu, self.rdt = self.rig.emu, rdt
        self.wrench, self.joints = [], []
        # ROS (wall) time -> this process's monotonic clock
        self.offset = time.time() - time.monotonic()
        self.rig.node.create_subscription(WrenchStamped, 'ft_sensor/wrench',
                                          lambda msg: self.wrench.append(self._entry(msg)), 100)
        self.rig.node.create_subscription(JointState, 'joint_states',
                                          lambda msg: self.joints.append(self._entry(msg)), 100)

    def _entry(self, msg):
        return time.monotonic(), stamp_s(msg.header.stamp) - self.offset

    def stable_ok(self, attempts=6):
        """Reset until OK has held for 0.5 s (a late cycle of this machine can latch by itself)."""
        rig = self.rig
        for _ in range(attempts):
            rig.reset_ok(timeout_s=10.0)
            n = len(rig.status)
            rig.spin(0.5)
            if rig.state() == SafetyStatus.OK and len(rig.status) == n:
                return
        raise AssertionError(f'no 0.5 s of OK in {attempts} attempts: {rig.status[-1].reason!r}')

    def stops(self, since_s):
        return [(t, m) for t, m in zip(self.rig.status_times, self.rig.status)
                if t >= since_s and m.state == SafetyStatus.PROTECTIVE_STOP]

    def out_writes(self, since_s):
        """The module's valve-output writes (registers 0..5) after ``since_s``: (t, values)."""
        return [(w.t_s, w.values) for w in self.emu.writes
                if w.address == 0 and len(w.values) == 6 and w.t_s >= since_s]

    def log(self):
        return self.rig.launcher.output('driver')


def _silence_rdt(rdt, gap_s):
    """The Net F/T stops sending for ``gap_s``; returns (t0, box) with box[0] = t1 once it resumes."""
    box = []

    # Each time is taken before the request: the responder (its own process) applies it a pipe
    # round trip later, so no record is sent in (t0, t1) and none after t1 counts as in it
    # (t1 taken after the request once let the first new record, 1 ms old, count as silent).
    def resume():
        box.append(time.monotonic())
        rdt.silent = False
    timer = threading.Timer(gap_s, resume)
    t0 = time.monotonic()
    rdt.silent = True
    timer.start()
    return t0, box


def _repeats(entries):
    """Wrench messages carrying the sample of the one before (stamps within 1 ms)."""
    st = np.array([s for _, s in entries])
    return int(np.count_nonzero(np.abs(np.diff(st)) < 1e-3)) if st.size > 1 else 0


def _ms(t, t_ref):
    return 'never' if t is None else f'{(t - t_ref) * 1e3:.0f}'


def _reconnect_text(lines):
    m = re.search(r'reconnected after \d+ attempt\(s\) in [0-9.]+ s', lines[-1]) if lines else None
    return m.group(0) if m else 'not reconnected'


def _largest_spacing(stamps, t_from, t_to):
    st = np.array(sorted(s for s in stamps if t_from <= s <= t_to))
    return float(np.diff(st).max()) if st.size > 1 else None


@pytest.fixture
def dropout(launcher, ros_context, model, tmp_path):
    made = []

    def make(rdt):
        d = Dropout(launcher, ros_context, model, tmp_path, rdt)
        made.append(d)
        d.rig.join()
        return d

    yield make
    for d in made:
        d.rig.close()


@pytest.mark.parametrize('gap_s', GAPS)
def test_joint_readings_stop_when_the_module_does_not_answer(dropout, gap_s):
    with StandInProcess(RdtResponder, rate_hz=500.0) as rdt:
        d = dropout(rdt)
        rig, emu = d.rig, d.emu
        for attempt in range(ATTEMPTS):
            d.stable_ok()
            t_ok = rig.status_times[-1]
            emu.stop_answering(gap_s)
            rig.wait(lambda: emu.stall is not None, 2.0, 'the first unanswered read')
            t0, t1 = emu.stall
            rig.spin(gap_s + 1.0)
            stops = d.stops(t_ok)
            late = [h for h in emu.held if h[2] > t1 + 0.005]
            why = None
            if stops and stops[0][0] < t0:
                why = f'a stop before the dropout: {stops[0][1].reason!r}'
            elif late:
                why = f'the emulator answered {1e3 * (late[0][2] - t1):.0f} ms after the gap'
            elif stops and any(r in stops[0][1].reason for r in LOAD_REASONS):
                why = f'a timing stop: {stops[0][1].reason!r}'
            if why is None:
                break
            print(f'{gap_s * 1e3:.0f} ms module stall, attempt {attempt}: {why}; again')
            rig.spin(0.5)
        else:
            raise AssertionError(f'no clean attempt in {ATTEMPTS}')
        writes = d.out_writes(t0)
        held_writes = [h for h in emu.held if h[1] in (6, 16)]
        first = next(h for h in emu.held if h[0] == t0)
        assert first[1] == 4                            # the stall began with an input read
        assert not held_writes, f'a valve write was held by the stall and applied late: {held_writes}'
        js_in_gap = [s for _, s in d.joints if t0 < s < t1]

        if gap_s < SENSOR_TIMEOUT_S:
            answered = first[2] - t0
            t_w = np.array([t for t, _ in writes])
            first_after = t_w[t_w >= t0 + answered][0] - t0
            spacing = float(np.diff(np.concatenate([[t0], t_w])).max())
            print(f'{gap_s * 1e3:.0f} ms module stall: the read answered {answered * 1e3:.1f} ms after it '
                  f'arrived (modbus.timeout {MODBUS_TIMEOUT_S * 1e3:.0f} ms); the next valve write '
                  f'{first_after * 1e3:.1f} ms after the dropout began, largest write spacing '
                  f'{spacing * 1e3:.1f} ms; {len(writes)} writes, all the command: '
                  f'{all(v == pair_counts(U_CMD) for _, v in writes)}; state {rig.state()}, '
                  f'no stop in {gap_s + 1.0:.2f} s: {not stops}')
            assert answered >= gap_s
            assert not stops, [m.reason for _, m in stops]
            assert rig.state() == SafetyStatus.OK
            assert all(v == pair_counts(U_CMD) for _, v in writes)     # the command, every cycle
            assert first_after <= answered + PERIOD + SLACK
            assert spacing <= gap_s + 2 * PERIOD + SLACK
            assert len(writes) >= int((gap_s + 1.0) / PERIOD * 0.7)
            assert not emu.watchdog_trips or emu.watchdog_trips[-1][0] < t0
            return

        assert stops, f'no stop after a {gap_s} s module stall'
        t_latch, msg = stops[0]
        port = emu.port
        trips = [t for t, _ in emu.watchdog_trips if t >= t0]
        t_w = np.array([t for t, _ in writes])
        values = [v for _, v in writes]
        float_v = rig.float_counts()
        t_safe = t_w[0] if writes else None
        t_float = next((t for t, v in writes if _near(v, float_v)), None)
        reconnected = [line for line in d.log() if 'reconnected after' in line]
        first_write = 'none' if not values else ('the safe outputs' if values[0] == SAFE else str(values[0]))
        print(f'{gap_s * 1e3:.0f} ms module stall: latched {_ms(t_latch, t0)} ms after the first unanswered '
              f'read (modbus.timeout {MODBUS_TIMEOUT_S * 1e3:.0f} ms, timeouts.sensor '
              f'{SENSOR_TIMEOUT_S * 1e3:.0f} ms): {msg.reason!r} from {msg.source}; the module\'s watchdog '
              f'set the safe outputs {_ms(trips[0] if trips else None, t0)} ms after the dropout began; '
              f'{len(emu.held)} requests held by the stall, {len(held_writes)} of them writes; the driver\'s '
              f'first write after it: {first_write}, {_ms(t_safe, t0)} ms after the dropout began '
              f'({_ms(t_safe, t1)} ms after the module answered again), the float value '
              f'{_ms(t_float, t0)} ms after; {len(writes)} writes, the command among them: '
              f'{pair_counts(U_CMD) in values}; /joint_states stamped in the gap: {len(js_in_gap)}; '
              f'{_reconnect_text(reconnected)}; step from the safe outputs to the float value '
              f'{max(abs(a - b) for a, b in zip(SAFE, float_v))} counts; '
              f'latched at the end: {rig.state() == SafetyStatus.PROTECTIVE_STOP}')
        assert msg.reason.startswith(f'I/O error: modbus 127.0.0.1:{port}: reading input registers 0..5'), \
            msg.reason
        assert msg.source == 'io'
        assert MODBUS_TIMEOUT_S - 0.002 <= t_latch - t0 <= SENSOR_TIMEOUT_S + SLACK
        # The module alone could set the safe outputs: its watchdog, after the last request.
        assert trips and trips[0] - t0 <= WATCHDOG_S + 0.02
        # The driver's writes after the dropout: safe outputs first, then the float value, never
        # the command (nor anything else), only once the module answers again.
        assert writes and values[0] == SAFE and _near(values[-1], float_v)
        assert set(values) <= {SAFE, float_v}, sorted(set(values) - {SAFE, float_v})
        assert t_safe >= t1
        assert not js_in_gap, f'/joint_states stamped in the stall: {len(js_in_gap)}'
        assert any(s > t1 for _, s in d.joints), 'no /joint_states after the module answered again'
        assert reconnected
        assert rig.state() == SafetyStatus.PROTECTIVE_STOP and rig.status[-1].reason == msg.reason
        rig.reset_ok(timeout_s=5.0)                     # the cause is gone
        rig.wait(lambda: tuple(emu.holding(0, 6)) == pair_counts(U_CMD), 2.0, 'the command after the reset')


@pytest.mark.parametrize('gap_s', GAPS)
def test_the_wrench_stops_when_the_force_sensor_goes_silent(dropout, gap_s):
    with StandInProcess(RdtResponder, rate_hz=500.0) as rdt:
        rdt.set_counts([2_000_000, -1_000_000, 500_000, 100, -50, 20])    # (2, -1, 0.5) N
        d = dropout(rdt)
        rig = d.rig
        u_reg, f_reg = pair_counts(U_CMD)[2], rig.float_counts()[2]     # joint2's extend valve
        step = abs(u_reg - f_reg) * PERIOD / STOP_TIME
        for attempt in range(ATTEMPTS):
            d.stable_ok()
            t_ok = rig.status_times[-1]
            n_wrench = len(d.wrench)
            t0, box = _silence_rdt(rdt, gap_s)
            rig.spin(gap_s + 1.0)
            assert box, 'the sensor did not resume'
            t1 = box[0]
            stops = d.stops(t_ok)
            wrench = d.wrench[n_wrench:]
            spacing = _largest_spacing([s for _, s in wrench], t0 - 0.1, t1 + 0.1)
            why = None
            if stops and stops[0][0] < t0:
                why = f'a stop before the dropout: {stops[0][1].reason!r}'
            elif gap_s < SENSOR_TIMEOUT_S and t1 - t0 > gap_s + 0.005:
                why = f'the responder was silent {1e3 * (t1 - t0):.0f} ms'
            elif stops and not stops[0][1].reason.startswith('sensors silent'):
                why = f'a stop for another reason: {stops[0][1].reason!r}'
            if why is None:
                break
            print(f'{gap_s * 1e3:.0f} ms force-sensor silence, attempt {attempt}: {why}; again')
            rig.spin(0.5)
        else:
            raise AssertionError(f'no clean attempt in {ATTEMPTS}')
        repeats = _repeats(wrench)
        writes = d.out_writes(t0)

        if gap_s < SENSOR_TIMEOUT_S:
            t_w = np.array([t for t, _ in writes])
            w_spacing = float(np.diff(t_w).max())
            print(f'{gap_s * 1e3:.0f} ms force-sensor silence ({(t1 - t0) * 1e3:.1f} ms measured): wrench '
                  f'samples {spacing * 1e3:.1f} ms apart at most, {repeats} repeated; {len(writes)} valve '
                  f'writes, all the command: {all(v == pair_counts(U_CMD) for _, v in writes)}, largest '
                  f'spacing {w_spacing * 1e3:.1f} ms; state {rig.state()}, no stop in {gap_s + 1.0:.2f} s: '
                  f'{not stops}')
            assert not stops, [m.reason for _, m in stops]
            assert rig.state() == SafetyStatus.OK
            # Whether a 20 ms silence costs a published sample depends on where it falls between
            # the driver's 10 ms cycles (13.4-26.1 ms apart seen); it resumes within the gap's end.
            assert spacing <= gap_s + 2 * PERIOD + SLACK
            assert repeats == 0
            assert all(v == pair_counts(U_CMD) for _, v in writes)
            assert w_spacing <= 3 * PERIOD + SLACK
            assert len(writes) >= int((gap_s + 1.0) / PERIOD * 0.7)
            return

        assert stops, f'no stop after a {gap_s} s force-sensor silence'
        t_latch, msg = stops[0]
        t_start, t_end, dev, t_reach = _ramp(rig, t0, 2, u_reg, f_reg)
        float_v = rig.float_counts()
        after = [(t, v) for t, v in writes if t >= t_reach]
        # Published during the silence: stamped in it (the stamp is the driver's time of reading;
        # an arrival time would add this busy process's own delays).
        during = [(a, s) for a, s in wrench if t0 + PERIOD + SLACK < s < t1]
        lost = [line for line in d.log() if f'rdt 127.0.0.1:{rdt.port}: no record for' in line]
        reconnected = [line for line in d.log() if 'reconnected after' in line and 'rdt' in line]
        print(f'{gap_s * 1e3:.0f} ms force-sensor silence: latched {(t_latch - t0) * 1e3:.0f} ms after the '
              f'last record (timeouts.sensor {SENSOR_TIMEOUT_S * 1e3:.0f} ms): {msg.reason!r} from '
              f'{msg.source}; the valve outputs ramped from {(t_start - t0) * 1e3:.0f} ms to '
              f'{(t_end - t0) * 1e3:.0f} ms after it (line through the writes, largest deviation '
              f'{dev:.0f} counts of {abs(u_reg - f_reg)}), the float value written at '
              f'{(t_reach - t0) * 1e3:.0f} ms and held in {len(after)} writes over the rest of the '
              f'{(t1 - t0) * 1e3:.0f} ms silence and after; /ft_sensor/wrench during the silence: '
              f'{len(during)} messages, {repeats} repeated samples; RDT link lost: {bool(lost)}, '
              f'reconnected: {bool(reconnected)}; latched at the end: '
              f'{rig.state() == SafetyStatus.PROTECTIVE_STOP}')
        assert msg.reason == f'sensors silent (no fresh joint or force reading within ' \
                             f'{SENSOR_TIMEOUT_S * 1e3:.0f} ms)', msg.reason
        assert msg.source == 'sensors'
        assert SENSOR_TIMEOUT_S - PERIOD <= t_latch - t0 <= SENSOR_TIMEOUT_S + 2 * PERIOD + SLACK
        # Commands pass until the latch; then the linear ramp, then the float value, nothing else.
        assert -SLACK <= t_start - t0 <= SENSOR_TIMEOUT_S + 2 * PERIOD + SLACK
        assert abs(t_end - t_start - STOP_TIME) <= 0.2 * STOP_TIME, t_end - t_start
        assert dev <= step
        assert t_reach - t_start <= STOP_TIME + 2 * PERIOD + SLACK
        off = [(round(t - t0, 3), v) for t, v in after if not _near(v, float_v)]
        assert after and not off, (f'{len(off)} of {len(after)} writes after the float value was reached '
                                   f'differ from it, {float_v}: {off[:5]}')
        assert after[-1][0] >= t1 + 0.5                  # held past the silence (latched)
        assert not any(v == pair_counts(U_CMD) for t, v in writes if t > t_start + PERIOD)
        # No stale force published: nothing during the silence, no sample sent twice.
        assert not during, (f'{len(during)} /ft_sensor/wrench messages stamped in the silence '
                            f'(arrival, stamp - t0 in s): {[(a - t0, s - t0) for a, s in during]}')
        assert repeats == 0, f'{repeats} /ft_sensor/wrench messages repeated the sample before'
        assert lost                                      # rdt.timeout = 100 ms < the silence
        assert rig.state() == SafetyStatus.PROTECTIVE_STOP and rig.status[-1].reason == msg.reason
        rig.reset_ok(timeout_s=5.0)                     # the cause is gone
