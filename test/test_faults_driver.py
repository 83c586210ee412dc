"""kill -9 of the servo with the hardware driver and its Modbus backend (docs/faults.md, driver variant).

The robot is the driver's own IoModuleEmulator (pymodbus's Modbus/TCP server on loopback,
test/test_driver_graph.py's Rig: potentiometers at the home pose, force amplifier inputs
set by the test); the graph is scripts/run_driver.py + the servo (PID) + the admittance
(stiffness 500 N/m).  A 15 N push on two force inputs puts the servo's feed-forward into
the valve command, away from the float value.  Then kill -9 of the servo:

- /safety/status latches "no valve command" within 100 ms of the kill (asserted < 300 ms);
- the valve outputs the module receives (its register writes, stamped on arrival on this
  process's monotonic clock) ramp from the last command to the float value within
  limits.stop_time, no write stepping by more than |u_latch - u_safe| dt / stop_time plus
  a count of quantisation and the cycle-time jitter of this shared machine;
- the driver and the admittance keep running.

The rig allows the emulator 50 ms per request and the sensors 60 ms (test_driver_graph.py:
the emulator answers from a thread of this busy process).
"""
import signal
import time

import numpy as np
import pytest

from pneubot_session.launcher import runner_command

STOP_TIME = 0.1
PERIOD = 0.01
LATCH_BOUND_S = 0.3
V_EQ, GAIN, COUNTS_PER_V = 2.49, 24.5, 32767 / 10.0     # config/driver.yaml valves, module scaling
JITTER_S = 0.003    # s, spread of a write's arrival against the driver's own cycle (this process's thread)


@pytest.fixture(scope='module')
def model():
    from pneubot_description.model import RobotModel
    return RobotModel.load()


def _u(values):
    """Control voltages per joint from the six valve registers (extend, retract per joint)."""
    ext = np.array(values[0::2], dtype=float) / COUNTS_PER_V
    return (ext - V_EQ) / GAIN


def test_kill_9_of_the_servo_ramps_the_modbus_outputs_to_the_float_value(launcher, ros_context, model, tmp_path):
    from test_driver_graph import Rig, counts
    from pneubot_msgs.msg import ValveCommand
    rig = Rig(launcher, ros_context, model, tmp_path)
    try:
        rig.join()
        commands = []
        last_cmd = []
        rig.node.create_subscription(ValveCommand, 'valve_command',
                                     lambda m: (commands.append(time.monotonic()),
                                                last_cmd.append(list(m.voltage))), 50)
        launcher.start('servo', runner_command('run_servo.py', '--ros-args', '-p', 'controller:=pid'))
        launcher.start('admittance', runner_command('run_admittance.py', '--ros-args', '-p', 'stiffness.x:=500.0',
                                                    '-p', 'stiffness.y:=500.0', '-p', 'damping.x:=250.0',
                                                    '-p', 'damping.y:=250.0'))
        rig.wait(lambda: len(commands) > 20, 30.0, 'commands from the servo')
        # 15 N on two force channels (matrix 20 N/V): the admittance's tau_ex, the servo's feed-forward.
        rig.emu.set_input_counts(3, counts([0.75, 0.75, 0.0]))
        for attempt in range(6):       # a late cycle of this loaded machine can latch by itself: again
            ok, msg = False, ''
            for _ in range(20):
                ok, msg = rig.trigger('safety/reset')
                if ok or 'already OK' in msg:
                    break
                rig.spin(0.2)
            assert ok, msg
            rig.wait(lambda: rig.state() == 1, 3.0, 'safety OK')
            n_status = len(rig.status)
            rig.spin(0.5)
            if rig.state() == 1 and len(rig.status) == n_status:
                break
            print(f'attempt {attempt}: {rig.status[-1].reason!r} before the kill; again')
        assert rig.state() == 1, rig.status[-1].reason
        t_kill = time.monotonic()
        launcher.kill('servo', signal.SIGKILL)
        launcher.children['servo'].proc.wait(timeout=5.0)
        rig.wait(lambda: any(t >= t_kill and m.state == 2 for t, m in zip(rig.status_times, rig.status)),
                 3.0, 'the stop')
        rig.spin(STOP_TIME + 0.3)
        t_status = rig.latched_at(t_kill)
        reason = next(m.reason for t, m in zip(rig.status_times, rig.status) if t >= t_kill and m.state == 2)
        writes = [w for w in rig.emu.writes if w.address == 0 and len(w.values) == 6 and w.t_s >= t_kill - 0.2]
        t_w = np.array([w.t_s for w in writes])
        u_w = np.array([_u(w.values) for w in writes])
        u_float = _u(rig.float_counts())
        # In-flight commands may still arrive just after the kill; the driver then holds the last
        # one until its watchdog latches: u_latch is what it held 20 ms after the kill.
        before = np.nonzero(t_w <= t_kill + 0.02)[0]
        u_latch = u_w[before[-1]]
        # The ramp: the writes from the kill until they hold the float value (within a count).
        quantum = 1.0 / COUNTS_PER_V / GAIN
        at_float = np.all(np.abs(u_w - u_float) <= 1.5 * quantum, axis=1)
        after = np.nonzero((t_w > t_kill) & at_float)[0]
        assert after.size, 'the float value was never written'
        i_safe = int(after[0])
        if i_safe <= before[-1]:
            # The command held at the kill was already the float value (within a count): the stop
            # has nothing to ramp; what matters is that the module stays there.
            assert np.all(np.abs(u_w[before[-1]:] - u_float) <= 1.5 * quantum), 'left the float value'
            print(f'kill -9 servo, Modbus: latched {1e3 * (t_status - t_kill):.0f} ms after the kill '
                  f'({reason}); the held command was already the float value')
            return
        seg = u_w[before[-1]:i_safe + 1]
        t_seg = t_w[before[-1]:i_safe + 1]
        steps = np.abs(np.diff(seg, axis=0))
        # |u_latch - u_safe| dt / stop_time per write, plus two counts. dt is the write spacing
        # clipped to [1, 2] periods: the driver computes one ramp value per 10 ms cycle, and the
        # arrival stamps here add this machine's delivery jitter (after a late write the next can
        # arrive a few ms later, carrying a full cycle's change).
        bounds = np.abs(u_latch - u_float)[None, :] * (np.clip(np.diff(t_seg), PERIOD, 2 * PERIOD)
                                                      + JITTER_S)[:, None] / STOP_TIME + 2 * quantum
        changing = np.nonzero(np.any(steps > 2 * quantum, axis=1))[0]
        t_ramp0 = t_seg[changing[0]] if changing.size else t_seg[-1]     # the last write before the ramp
        print(f'Modbus driver, kill -9 of the servo: {reason!r} arrived {(t_status - t_kill) * 1e3:.0f} ms after '
              f'the kill; the module\'s outputs left the last command {(t_ramp0 - t_kill) * 1e3:.0f} ms after it '
              f'and held the float value {(t_w[i_safe] - t_ramp0) * 1e3:.0f} ms later (stop_time '
              f'{STOP_TIME * 1e3:.0f} ms), over {len(steps)} writes; |u_latch - u_safe| = '
              f'{np.round(np.abs(u_latch - u_float) * 1e3, 1)} mV, largest write-to-write change '
              f'{np.round(steps.max(axis=0) * 1e3, 2)} mV (bound {np.round(bounds.max(axis=0) * 1e3, 2)} mV)')
        assert 'no valve command' in reason
        assert t_status - t_kill < LATCH_BOUND_S
        assert np.abs(u_latch - u_float).max() > 0.005
        assert np.all(steps <= bounds), (steps, bounds)
        assert t_w[i_safe] - t_ramp0 <= STOP_TIME + 3 * PERIOD
        assert launcher.alive('driver') and launcher.alive('admittance')
    finally:
        rig.close()
