"""The hardware driver as a process, against pymodbus's server and an RDT responder on loopback.

Each test starts scripts/run_driver.py (the lifecycle node) against an IoModuleEmulator
(pymodbus's own Modbus/TCP server with a datastore standing in for the analog I/O
module) in this process, and talks to it over ROS: readings scaled, a /valve_command
producing the two expected register writes, the controlled stop on a stale command, a
NaN and deactivation, the module going away and coming back, kill -9 against the
module's output watchdog, and bad input refused at configure.

Times are taken on this process's monotonic clock, on which the emulator stamps every
register write as it arrives.
"""
import signal
import time

import numpy as np
import pytest
import yaml

PERIOD = 0.01          # s, the driver's 100 Hz
STOP_TIME = 0.1        # s, config/safety.yaml limits.stop_time
COMMAND_TIMEOUT = 0.05 # s, timeouts.command
V_EQ, GAIN = 2.49, 24.5
COUNTS_PER_V = 32767 / 10.0
SAFE = (int(round(V_EQ * COUNTS_PER_V)),) * 6          # u = 0 on every pair: 8159 counts
NAMES = ['joint1', 'joint2', 'joint3']
U_CMD = [0.0, 0.06, -0.04]
# Slack for two processes on a shared 2-core machine (DDS delivery, scheduling).
SLACK = 0.05


def counts(volts):
    return [int(round(v * COUNTS_PER_V)) for v in volts]


def pair_counts(u):
    """Register values of (ext1, ret1, ext2, ret2, ext3, ret3) for control voltages u."""
    out = []
    for x in u:
        out += [min(10.0, max(0.0, V_EQ + GAIN * x)), min(10.0, max(0.0, V_EQ - GAIN * x))]
    return tuple(counts(out))


@pytest.fixture(scope='module')
def model():
    from pneubot_description.model import RobotModel
    return RobotModel.load()


class Rig:
    """Emulated module at the home pose, a driver process, and a ROS watcher."""

    def __init__(self, launcher, context, model, tmp_path, rdt=None, watchdog=False,
                 **params):
        from pneubot_driver.testing import IoModuleEmulator, StandInProcess
        from pneubot_session.graph import GraphWatcher
        self.model = model
        # The module is served from a process of its own at a real-time priority above the
        # driver's, as hardware answers whatever this busy test process does (served from a
        # thread of it, it answered late under load and the driver rightly called the link lost).
        wd = (40, 0.001, list(range(50, 56)), list(range(6))) if watchdog else None
        self.emu = StandInProcess(IoModuleEmulator, watchdog=wd)
        q = model.ik(model.home_xy)
        pot_v = 5.0 + q / 0.593                 # driver.yaml: theta = 0.593 (v - 5)
        self.emu.set_input_counts(0, counts(list(pot_v) + [0.1, -0.05, 0.025]))
        self.pot_v = np.array(counts(pot_v)) / COUNTS_PER_V
        self.q = 0.593 * (self.pot_v - 5.0)
        # The tests allow a response 50 ms (and the sensor timeout, which bounds it, 60 ms):
        # what they measure does not depend on it.
        tree = {'autostart': True,
                'modbus': {'host': '127.0.0.1', 'port': self.emu.port, 'timeout': 0.05},
                'timeouts': {'sensor': 0.06},
                'io': {'backoff_initial': 0.1, 'backoff_max': 0.4}}
        if rdt is not None:
            tree['force'] = {'source': 'rdt'}
            tree['rdt'] = {'host': '127.0.0.1', 'port': rdt.port,
                           'counts_per_force': 1000000.0, 'counts_per_torque': 1000.0}
        if watchdog:
            tree['modbus']['watchdog'] = {'time_register': 40, 'time': 0.1,
                                          'safe_registers': list(range(50, 56))}
        _merge(tree, params)
        path = tmp_path / 'driver_test.yaml'
        path.write_text(yaml.safe_dump({'pneubot_driver': {'ros__parameters': tree}}))
        self.launcher = launcher
        from pneubot_session.launcher import runner_command
        launcher.start('driver', runner_command('run_driver.py', '--ros-args',
                                                '--params-file', str(path)))
        self.watcher = GraphWatcher(context=context)
        self.node = self.watcher.node
        self._clients = {}
        self.u = list(U_CMD)
        self.t_request = None
        self.sending = False
        self.last_sent_s = None
        from pneubot_msgs.msg import SafetyStatus, ValveCommand
        from pneubot_session.graph import LATCHED
        self._cmd_pub = self.node.create_publisher(ValveCommand, 'valve_command', 10)
        self.status = []
        self.status_times = []        # monotonic arrival of each status message
        self.sent = []                # monotonic time of each command published
        self.node.create_subscription(SafetyStatus, 'safety/status', self._on_status,
                                      LATCHED)
        self.node.create_timer(PERIOD, self._send)
        # clients made early: a new client's first request can wait for discovery
        from lifecycle_msgs.srv import ChangeState, GetState
        from std_srvs.srv import Trigger
        for srv, name in ((ChangeState, 'pneubot_driver/change_state'),
                          (GetState, 'pneubot_driver/get_state'),
                          (Trigger, 'safety/reset')):
            self._clients[name] = self.node.create_client(srv, name)

    def _on_status(self, msg):
        self.status.append(msg)
        self.status_times.append(time.monotonic())

    def latched_at(self, since_s):
        """Arrival of the first PROTECTIVE_STOP status after ``since_s``."""
        return next(t for t, m in zip(self.status_times, self.status)
                    if t >= since_s and m.state == 2)

    def _send(self):
        from pneubot_msgs.msg import ValveCommand
        if not self.sending:
            return
        msg = ValveCommand(name=NAMES, voltage=[float(x) for x in self.u],
                           demand_age=[0.01] * 3)
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._cmd_pub.publish(msg)
        self.last_sent_s = time.monotonic()
        self.sent.append(self.last_sent_s)

    def close(self):
        self.watcher.close()
        self.launcher.stop_all(grace_s=2.0)
        self.emu.close()

    def join(self):
        """The driver is in the graph and its autostart configure has run."""
        assert self.watcher.wait_for_nodes({'pneubot_driver'}, 20.0,
                                           alive=lambda: self.launcher.dead()) == set(), \
            '\n'.join(self.launcher.output('driver')[-20:])
        self.wait(lambda: self.status and self.status[-1].reason != 'driver unconfigured',
                  10.0, 'configure at start-up')

    def spin(self, seconds):
        self.watcher.spin_for(seconds)

    def wait(self, predicate, timeout_s, what):
        ok = self.watcher.spin_until(predicate, timeout_s)
        assert ok, f'{what} within {timeout_s} s; driver said:\n' + \
            '\n'.join(self.launcher.output('driver')[-15:])

    def state(self):
        return self.status[-1].state if self.status else None

    def reset_ok(self, timeout_s=5.0):
        """Send commands and reset until the driver is OK (as ./pneubot up does)."""
        self.sending = True
        end = time.monotonic() + timeout_s
        msg = ''
        while time.monotonic() < end:
            self.spin(0.05)
            ok, msg = self.trigger('safety/reset')
            if ok:
                self.wait(lambda: self.state() == 1, 2.0, 'safety OK after reset')
                return
        raise AssertionError(f'reset refused: {msg}; driver said:\n'
                             + '\n'.join(self.launcher.output('driver')[-15:]))

    def trigger(self, name):
        """A std_srvs/Trigger call through a kept client: the commands keep flowing
        (a new client's wait_for_service would block this process's executor)."""
        from std_srvs.srv import Trigger
        res = self.call(Trigger, name, Trigger.Request())
        return res.success, res.message

    def float_counts(self):
        """The float state at the (static) measured pose: gravity balance, clamped."""
        u = np.clip(self.model.balance_voltage(self.q), -0.12, 0.12)
        return pair_counts(u)

    def writes(self, since_s):
        return [w for w in self.emu.writes if w.t_s >= since_s and w.address == 0]

    def call(self, srv_type, name, request, timeout_s=5.0):
        """Call a service; ``self.t_request`` is when the request left (monotonic)."""
        if name not in self._clients:
            self._clients[name] = self.node.create_client(srv_type, name)
        client = self._clients[name]
        assert client.wait_for_service(timeout_sec=timeout_s), name
        self.t_request = time.monotonic()
        future = client.call_async(request)
        self.watcher.executor.spin_until_future_complete(future, timeout_sec=timeout_s)
        assert future.done(), f'{name} did not answer'
        return future.result()

    def transition(self, transition_id):
        from lifecycle_msgs.srv import ChangeState
        req = ChangeState.Request()
        req.transition.id = transition_id
        return self.call(ChangeState, 'pneubot_driver/change_state', req).success

    def lifecycle_state(self):
        from lifecycle_msgs.srv import GetState
        return self.call(GetState, 'pneubot_driver/get_state', GetState.Request()) \
            .current_state.label


def _merge(tree, extra):
    for key, value in extra.items():
        node = tree
        parts = key.split('.')
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return tree


@pytest.fixture
def rig_factory(launcher, ros_context, model, tmp_path):
    made = []

    def make(**kw):
        rig = Rig(launcher, ros_context, model, tmp_path, **kw)
        made.append(rig)
        return rig

    yield make
    for rig in made:
        rig.close()


def test_readings_are_scaled_and_a_command_writes_its_two_valve_registers(rig_factory):
    from geometry_msgs.msg import WrenchStamped
    from pneubot_driver.testing import RdtResponder, StandInProcess
    from pneubot_msgs.msg import ValveState
    from pneubot_session.graph import LATCHED
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    with StandInProcess(RdtResponder, rate_hz=500.0) as rdt:
        rdt.set_counts([4_250_000, -1_500_000, 600_000, 1200, -300, 50])
        rig = rig_factory(rdt=rdt, **{'loop.stats_period': 0.5})
        rig.join()
        desc = rig.watcher.wait_for_message(String, 'robot_description', 10.0, qos=LATCHED)
        assert desc is not None and '<robot' in desc.data and 'joint3' in desc.data
        js = rig.watcher.wait_for_message(JointState, 'joint_states', 10.0)
        assert js is not None and list(js.name) == NAMES
        np.testing.assert_allclose(js.position, rig.q, atol=1e-9)
        age = rig.node.get_clock().now().nanoseconds * 1e-9 - \
            (js.header.stamp.sec + js.header.stamp.nanosec * 1e-9)
        assert 0.0 <= age < 0.2, age        # stamped at the read, not in the future
        w = rig.watcher.wait_for_message(WrenchStamped, 'ft_sensor/wrench', 5.0)
        assert w.header.frame_id == 'ft_sensor'
        np.testing.assert_allclose(
            [w.wrench.force.x, w.wrench.force.y, w.wrench.force.z,
             w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z],
            [4.25, -1.5, 0.6, 1.2, -0.3, 0.05], atol=1e-9)
        assert rig.state() == 0                      # not started: float state only
        assert rig.emu.holding(0, 6) == list(rig.float_counts())

        rig.reset_ok()
        expected = pair_counts(U_CMD)
        rig.wait(lambda: tuple(rig.emu.holding(0, 6)) == expected, 2.0,
                 'the command in the valve registers')
        # joint2: 2.49 + 24.5 * 0.06 = 3.96 V and 2.49 - 1.47 = 1.02 V
        assert rig.emu.holding(2, 2) == counts([3.96, 1.02])
        vs = rig.watcher.wait_for_message(ValveState, 'valve_state', 2.0)
        np.testing.assert_allclose(vs.commanded, U_CMD)
        np.testing.assert_allclose(vs.applied, U_CMD, atol=1e-12)
        assert vs.pressure_1[1] == pytest.approx(1.013e5 + 1e5 * 3.96)
        assert not any(vs.saturated)
        # saturation is clamped and reported, not latched
        rig.u = [0.0, 0.12, 0.0]                    # retract valve: 2.49 - 2.94 V -> 0 V
        rig.wait(lambda: rig.emu.holding(3, 1) == [0], 2.0, 'the clamped valve')
        vs = rig.watcher.wait_for_message(ValveState, 'valve_state', 2.0,
                                          predicate=lambda m: m.saturated[1])
        assert vs.applied[1] == pytest.approx((2.49 + 2.94) / (2 * 24.5))
        assert rig.state() == 1
        # the loop reports its own period statistics
        from diagnostic_msgs.msg import DiagnosticArray
        diag = rig.watcher.wait_for_message(DiagnosticArray, 'diagnostics', 3.0)
        loop = {kv.key: float(kv.value) for kv in diag.status[0].values}
        print(f"the driver's loop report: {loop}")
        # one report per loop.stats_period = 0.5 s: the periods it counts fill it
        assert loop['cycles'] * loop['period_mean_ms'] * 1e-3 == pytest.approx(0.5, abs=0.06)
        assert loop['period_min_ms'] <= 10.0 + 1.0 and loop['period_max_ms'] >= 9.0
        assert loop['io_mean_ms'] < loop['period_mean_ms']     # the I/O fits in a period
        assert [s.message for s in diag.status[1:]] == ['connected', 'connected']
        # Ctrl-C: a controlled stop, then a ramp to the fallback outputs (u = 0)
        t_int = time.monotonic()
        code = rig.launcher.stop('driver', grace_s=3.0)
        took = time.monotonic() - t_int
        assert code == 0, rig.launcher.output('driver')[-10:]
        assert took < 1.5, took
        ext2 = [v for _, v in rig.emu.writes_to(2, t_int)]
        assert ext2[-1] == SAFE[2] and tuple(rig.emu.holding(0, 6)) == SAFE
        # two ramps of 10 cycles each; no single step (a stalled cycle makes one larger)
        assert len(ext2) >= 15
        assert max(abs(a - b) for a, b in zip(ext2, ext2[1:])) < 0.5 * abs(ext2[0] - SAFE[2])
        print(f'Ctrl-C: stopped in {took:.2f} s through {len(ext2)} writes')


def _ramp(rig, since_s, reg, from_value, to_value):
    """The ramp of register ``reg`` as the module saw it, after ``since_s``.

    A straight line fitted through the writes strictly between ``from_value`` and
    ``to_value`` (the linear ramp of the controlled stop), extended to both ends:
    (t_start, t_end, largest deviation from the line in counts, t of the first write
    at ``to_value``).
    """
    writes = rig.emu.writes_to(reg, since_s)
    lo, hi = sorted((from_value, to_value))
    inner = [(t, v) for t, v in writes if lo < v < hi]
    assert len(inner) >= 3, writes[:20]
    t, v = np.array(inner).T
    slope, intercept = np.polyfit(t, v, 1)
    t_start = (from_value - intercept) / slope
    t_end = (to_value - intercept) / slope
    deviation = float(np.max(np.abs(v - (intercept + slope * t))))
    t_reach = next(tw for tw, vw in writes if vw == to_value)
    return t_start, t_end, deviation, t_reach


def _trigger_nan(rig):
    t_set = time.monotonic()
    rig.u = [0.0, float('nan'), 0.0]
    rig.spin(0.05)
    rig.u = list(U_CMD)
    rig.sending = False
    rig.spin(0.25)
    assert rig.status[-1].reason == 'NaN in valve command (joint2)'
    t0 = min(t for t in rig.sent if t >= t_set)   # the NaN command left
    return t0, t0


def _trigger_stale(rig):
    rig.sending = False
    t_last = rig.last_sent_s
    rig.spin(0.3)
    assert rig.status[-1].reason.startswith('no valve command for')
    return t_last + COMMAND_TIMEOUT, t_last


def _trigger_deactivate(rig):
    assert rig.transition(4)                      # TRANSITION_DEACTIVATE
    t0 = rig.t_request
    rig.spin(0.25)
    assert rig.status[-1].reason == 'driver deactivated'
    return t0, t0


def test_a_command_answering_an_old_sample_or_stamped_ahead_is_refused_and_not_written(rig_factory):
    """The safety module's stamp check, in the driver: a valve command stamped 200 ms ago
    (older than timeouts.command, 50 ms) or 200 ms ahead is refused and counted, and never
    reaches the module; the commands stamped now keep flowing (no stop)."""
    from rclpy.time import Time
    from pneubot_msgs.msg import ValveCommand, ValveState
    rig = rig_factory()
    rig.join()
    rig.reset_ok()
    rig.spin(0.2)
    bad_u = [0.0, -0.09, 0.09]
    t0 = time.monotonic()
    before = rig.watcher.wait_for_message(ValveState, 'valve_state', 2.0).refused_count
    n_bad = 0
    for k in range(40):
        msg = ValveCommand(name=NAMES, voltage=bad_u, demand_age=[0.01] * 3)
        offset_ns = (-1 if k % 2 == 0 else 1) * 200_000_000
        msg.header.stamp = Time(nanoseconds=rig.node.get_clock().now().nanoseconds + offset_ns).to_msg()
        rig._cmd_pub.publish(msg)
        n_bad += 1
        rig.spin(0.01)
    rig.spin(0.2)
    after = rig.watcher.wait_for_message(ValveState, 'valve_state', 2.0).refused_count
    written = [w.values for w in rig.writes(t0)]
    bad = pair_counts(bad_u)
    print(f'{n_bad} commands stamped 200 ms old or ahead: refused_count +{after - before}; '
          f'{len(written)} writes since, any with their voltages: {any(tuple(v) == tuple(bad) for v in written)}; '
          f'state {rig.state()}')
    assert after - before == n_bad
    assert written and not any(tuple(v) == tuple(bad) for v in written)
    assert rig.state() == 1                               # the good commands kept it OK


def test_stale_nan_and_deactivate_start_the_controlled_stop(rig_factory):
    """Each trigger starts a linear ramp within one period, reaching the float state in
    the stop time: a line through the module's register writes, extended to the command
    value, starts at most one period after the event and lasts the stop time.

    The times include DDS delivery and this shared machine's scheduling; a trigger
    whose measurement misses the bounds is measured once more (a regression misses
    both times), and every attempt is printed.
    """
    rig = rig_factory()
    rig.join()
    u_reg = pair_counts(U_CMD)[2]           # joint2's extend valve under the command
    f_reg = rig.float_counts()[2]
    step = abs(u_reg - f_reg) * PERIOD / STOP_TIME     # counts per cycle on the ramp

    def measure(what, trigger):
        if what == 'deactivate' and rig.lifecycle_state() == 'inactive':
            assert rig.transition(3)                  # TRANSITION_ACTIVATE
        rig.reset_ok()
        rig.spin(0.1)
        t_event, since = trigger(rig)
        t_start, t_end, dev, t_reach = _ramp(rig, since, 2, u_reg, f_reg)
        latch = rig.latched_at(since) - t_event
        start, reach = t_start - t_event, t_reach - t_event
        print(f'{what}: status {latch * 1e3:.1f} ms, ramp from {start * 1e3:.1f} ms to '
              f'{(t_end - t_event) * 1e3:.1f} ms (largest deviation from a line '
              f'{dev:.0f} counts of {abs(u_reg - f_reg)}), float written at '
              f'{reach * 1e3:.1f} ms after the event')
        return [(-SLACK <= start <= PERIOD + SLACK, f'ramp start {start:.4f} s'),
                (abs(t_end - t_start - STOP_TIME) <= 0.2 * STOP_TIME,
                 f'ramp length {t_end - t_start:.4f} s'),
                (dev <= step, f'deviation from a line {dev:.0f} counts'),
                (reach <= STOP_TIME + 2 * PERIOD + SLACK, f'float reached {reach:.4f} s')]

    for what, trigger in (('nan', _trigger_nan), ('stale', _trigger_stale),
                          ('deactivate', _trigger_deactivate)):
        checks = measure(what, trigger)
        if not all(ok for ok, _ in checks):
            checks = measure(what, trigger)
        failed = [text for ok, text in checks if not ok]
        assert not failed, (what, failed)

    # inactive: only the float state is written, commands are ignored, data topics silent
    from pneubot_msgs.msg import ValveState
    rig.sending = True
    assert rig.watcher.wait_for_message(ValveState, 'valve_state', 0.3) is None
    assert tuple(rig.emu.holding(0, 6)) == rig.float_counts()
    assert rig.lifecycle_state() == 'inactive'


def test_the_module_going_away_is_reported_and_the_safe_state_is_written_first(rig_factory):
    rig = rig_factory()
    rig.join()
    rig.reset_ok()
    rig.spin(0.1)
    port = rig.emu.port
    rig.emu.stop()
    rig.wait(lambda: rig.state() == 2, 2.0, 'protective stop on the lost link')
    reason = rig.status[-1].reason
    print(f'status: {reason}')
    assert reason.startswith(f'I/O error: modbus 127.0.0.1:{port}: '), reason
    assert rig.status[-1].source == 'io'
    rig.wait(lambda: any('reconnecting with backoff' in line
                         for line in rig.launcher.output('driver')), 2.0, 'the error logged')
    ok, msg = rig.trigger('safety/reset')
    assert not ok and 'I/O link down' in msg
    rig.spin(0.3)                              # a few failed attempts (backoff)
    t_back = time.monotonic()
    rig.emu.start()
    rig.wait(lambda: len(rig.writes(t_back)) >= 10, 3.0, 'writes after the reconnect')
    writes = rig.writes(t_back)
    # the first write on the new link: u = 0 on every pair, then the float state,
    # never the old command (the latch holds until a reset)
    assert writes[0].values == SAFE
    assert writes[-1].values == rig.float_counts()
    assert pair_counts(U_CMD) not in [w.values for w in writes]
    log = rig.launcher.output('driver')
    print('\n'.join(line for line in log if 'reconnect' in line or 'safe outputs' in line))
    assert any('reconnected after' in line for line in log)
    rig.reset_ok()                             # and it recovers
    rig.wait(lambda: tuple(rig.emu.holding(0, 6)) == pair_counts(U_CMD), 2.0,
             'commands after the reset')


def test_kill_9_leaves_the_module_at_its_watchdog_outputs(rig_factory):
    rig = rig_factory(watchdog=True)
    rig.join()
    assert rig.emu.holding(40, 1) == [100]             # 0.1 s in ms, written at configure
    assert tuple(rig.emu.holding(50, 6)) == SAFE
    rig.u = [0.0, 0.08, -0.06]
    rig.reset_ok()
    commanded = pair_counts(rig.u)
    rig.wait(lambda: tuple(rig.emu.holding(0, 6)) == commanded, 2.0, 'the command')
    rig.launcher.kill('driver', signal.SIGKILL)
    t_kill = time.monotonic()
    rig.sending = False
    assert rig.launcher.wait_any_exit(5.0) == [('driver', -signal.SIGKILL)]
    rig.spin(0.1)
    deadline = t_kill + 0.5
    while time.monotonic() < deadline and tuple(rig.emu.holding(0, 6)) != SAFE:
        time.sleep(0.01)
    assert tuple(rig.emu.holding(0, 6)) == SAFE
    t_trip, silent = rig.emu.watchdog_trips[-1]
    print(f'watchdog tripped {silent * 1e3:.0f} ms after the last request, '
          f'{(t_trip - t_kill) * 1e3:.0f} ms after kill -9')
    assert 0.1 <= silent <= 0.1 + SLACK
    assert t_trip - t_kill <= 0.1 + SLACK


def test_bad_input_is_refused_at_configure_and_the_node_stays_unconfigured(rig_factory):
    from pneubot_driver.testing import free_port
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    rig = rig_factory(**{'valves.joint2.v_max': 12.0})
    good_port = rig.emu.port
    rig.join()
    rig.wait(lambda: rig.status and 'configure failed' in rig.status[-1].reason, 5.0,
             'the refusal on /safety/status')
    assert rig.status[-1].reason == \
        'configure failed: valves.joint2.v_max = 12.0 V: allowed range [0, 10] V'
    assert rig.lifecycle_state() == 'unconfigured'
    assert rig.emu.writes == []                 # the valves were never driven

    def set_param(name, value):
        if isinstance(value, int):
            pv = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
        else:
            pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        req = SetParameters.Request(parameters=[Parameter(name=name, value=pv)])
        res = rig.call(SetParameters, 'pneubot_driver/set_parameters', req)
        assert res.results[0].successful, res.results[0].reason

    set_param('valves.joint2.v_max', 10.0)
    dead_port = free_port()
    set_param('modbus.port', dead_port)
    assert not rig.transition(1)                # TRANSITION_CONFIGURE
    rig.wait(lambda: f'127.0.0.1:{dead_port}' in rig.status[-1].reason, 2.0, 'the host')
    assert rig.status[-1].reason.startswith(
        f'configure failed: modbus 127.0.0.1:{dead_port}: did not answer')
    assert rig.lifecycle_state() == 'unconfigured'
    set_param('modbus.port', good_port)
    assert rig.transition(1)
    assert rig.lifecycle_state() == 'inactive'
    assert rig.emu.writes[0].values == SAFE     # the first write: the safe outputs
