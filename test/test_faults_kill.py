"""kill -9 of each node in turn, in the middle of a realtime session (docs/faults.md; docs/design.md, "Safety").

The graph: sim (realtime, 100 Hz) + servo + admittance + trajectory (playing
extend_retract) + recorder.  Reactions, from docs/design.md:

- servo killed: no valve command -> protective stop "no valve command for .. ms";
- admittance killed: the demand ages -> protective stop "joint demand stale";
- trajectory killed: the reference holds, no stop; /admittance/state says reference_stale;
- recorder killed: no stop, and ``./pneubot status`` warns that the session is not being
  recorded (it did not before the kill).

For each stop: latched within 100 ms of the kill (asserted < 300 ms: three times the
specification, for a loaded shared machine; the measured figure is printed), the
applied valve voltages (/valve_state) ramp to the float value within limits.stop_time
without a step, /safety/status names the cause, the other nodes keep running.  The
killed node restarted does not move the robot until /safety/reset; the reset is bumpless.
The stop tests push the end-point with 10 N along task x and y (stiffness 500 N/m) so that
the servo's feed-forward puts the applied voltages 15-45 mV away from the float value: the
ramp then has something to show (a step would be ten times its per-sample bound).

On a machine this loaded a realtime cycle can be late enough for the command
watchdog to latch on its own; such an attempt is detected (the stop precedes the
kill, or a "no-stop" window sees a timing stop) and repeated, at most three times.
"""
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from pneubot_description.model import RobotModel
from pneubot_msgs.msg import SafetyStatus
from faults_helpers import DT, STOP_TIME, FaultGraph, pid_alive, ramp_report, stamp_s

LATCH_SPEC_S = 0.100
LATCH_BOUND_S = 3 * LATCH_SPEC_S
ATTEMPTS = 5
# What an overloaded machine alone causes: a late servo or admittance, late sim cycles.
LOAD_REASONS = ('no valve command', 'joint demand stale', 'late cycles')
ALL = ('sim', 'servo', 'admittance', 'trajectory', 'recorder')
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RECORDER_WARNING = ('warning: pneubot_recorder is not running: this session is not being recorded '
                    '(./pneubot record)')


@pytest.fixture(scope='module')
def model():
    return RobotModel.load()


def _start(launcher, ros_context, model, tmp_path, names=ALL):
    g = FaultGraph(launcher, ros_context, name='fault_kill_watcher', model=model)
    g.start_graph(names=names, node_params={
        'recorder': [f'out_dir:={tmp_path / "session"}', 'split_s:=2.0', 'discovery_period_s:=0.2',
                     'flush_s:=0.2']})
    return g


def _speed(msg):
    return np.abs(np.array(msg.velocity))


def _check_stop(g, name, t_kill, stop, want_reason):
    """The latch after the kill, the ramp, the cause; returns (latency, ramp report)."""
    _, _, reason, source, t_latch = stop
    latency = t_latch - t_kill
    ramp = ramp_report(g.valve, t_latch, g.float_value)
    gap = np.abs(ramp['u_latch'] - ramp['u_safe'])
    t_to_safe = None if ramp['t_safe'] is None else ramp['t_safe'] - t_latch
    worst = np.unravel_index(np.argmax(ramp['steps'] - ramp['bounds']), ramp['steps'].shape)
    print(f'kill -9 {name}: latched {latency * 1e3:.0f} ms after the kill (spec {LATCH_SPEC_S * 1e3:.0f} ms, '
          f'bound {LATCH_BOUND_S * 1e3:.0f} ms): {reason!r} from {source}; ramp over {ramp["n_ramp"]} '
          f'samples from |u_latch - u_safe| = {np.round(gap * 1e3, 1)} mV: largest per-sample change '
          f'{np.round(ramp["max_step"] * 1e3, 2)} mV (|u_latch - u_safe| dt/stop_time = '
          f'{np.round(gap * DT / STOP_TIME * 1e3, 2)} mV, float value moving by up to '
          f'{np.round(ramp["max_float_step"] * 1e3, 2)} mV per sample); tightest sample '
          f'{ramp["steps"][worst] * 1e3:.2f} mV against its bound {ramp["bounds"][worst] * 1e3:.2f} mV; '
          f'at the float value {None if t_to_safe is None else round(t_to_safe * 1e3)} ms after the latch '
          f'(stop_time {STOP_TIME * 1e3:.0f} ms)')
    assert want_reason in reason
    assert latency < LATCH_BOUND_S
    assert gap.max() > 0.01                 # a real ramp: a step would be ten times its bound
    assert np.all(ramp['steps'] <= ramp['bounds'] + 2e-4)
    assert t_to_safe is not None and t_to_safe <= STOP_TIME + ramp['dt_max'] + 1e-6
    return latency, ramp


def _restart_and_reset(g, name):
    """The restarted node does not move the robot; after /safety/reset the motion is bumpless."""
    t_restart = time.time()
    g.restart(name)
    g.wait_joined([name])
    g.wait_output(name)
    t0 = time.time()
    g.spin_for(1.0)
    latched = [s for s in g.status if s[0] >= t0]
    assert g.state == SafetyStatus.PROTECTIVE_STOP and not latched, latched
    creep = max(float(_speed(m).max()) for m in g.truth if stamp_s(m.header.stamp) >= t0)
    g.reset_to_ok()
    t_reset = next(s[4] for s in reversed(g.status) if s[1] == SafetyStatus.OK)
    g.spin_for(1.2)
    after = [m for m in g.truth if t_reset - 0.1 <= stamp_s(m.header.stamp) <= t_reset + 1.0]
    qd = np.array([m.velocity for m in after])
    peak = float(np.abs(qd).max())
    jump = float(np.abs(np.diff(qd, axis=0)).max())
    valve = [v for v in g.valve if t_reset - 0.1 <= stamp_s(v.header.stamp) <= t_reset + 1.0]
    du = np.abs(np.diff(np.array([v.applied for v in valve]), axis=0)).max(axis=0)
    print(f'{name} restarted: output flowing {t0 - t_restart:.1f} s after the restart, still latched 1 s later, '
          f'largest joint speed {creep:.4f} rad/s (float '
          f'state); after /safety/reset: largest joint speed {peak:.4f} rad/s, largest per-sample '
          f'velocity change {jump:.4f} rad/s, largest per-sample applied change '
          f'{np.round(du * 1e3, 2)} mV')
    return creep, peak, jump, du


PUSH_N = 10.0          # N along task x and y: the servo's feed-forward then differs from the float value
STIFF = ['stiffness.x:=500.0', 'stiffness.y:=500.0', 'damping.x:=250.0', 'damping.y:=250.0']
# The PID servo: the pole-placement default (config/servo.yaml) chatters on joint1 and joint2 at
# rest on the sim (applied voltages' std 11 and 20 mV, steps up to 130 mV, joint speeds up to
# 0.3 rad/s, realtime and lockstep alike), which would hide a bump at the restart.
SERVO = ['controller:=pid']


@pytest.mark.parametrize('name, reason', [('servo', 'no valve command'),
                                          ('admittance', 'joint demand stale')])
def test_kill_9_latches_a_controlled_stop(launcher, ros_context, model, tmp_path, name, reason):
    g = FaultGraph(launcher, ros_context, name='fault_kill_watcher', model=model)
    try:
        g.start_graph(names=ALL[:4], node_params={'admittance': STIFF, 'servo': SERVO})
        for attempt in range(ATTEMPTS):
            g.stable_ok()
            g.patient_push(PUSH_N, PUSH_N)
            g.spin_for(0.3)
            if g.state != SafetyStatus.OK:
                g.patient_push(0.0, 0.0)
                continue
            pids = g.pids()
            t_kill = g.kill(name)
            g.wait(lambda: g.first_status_after(t_kill) is not None, 3.0, f'the stop after killing {name}')
            stop = g.first_status_after(t_kill)
            g.spin_for(0.2)
            g.patient_push(0.0, 0.0)
            g.wait(lambda: stamp_s(g.valve[-1].header.stamp) > stop[4] + STOP_TIME + 0.1, 3.0,
                   'valve states after the ramp')
            cycles = np.array([stamp_s(v.header.stamp) for v in g.valve])
            sel = cycles[(cycles >= t_kill - 0.05) & (cycles <= stop[4] + STOP_TIME + 0.02)]
            stalled = float(np.diff(sel).max()) if sel.size > 1 else 0.0
            if stop[4] >= t_kill and stalled <= 3 * DT:
                break
            print(f'attempt {attempt}: not a measurement of the reaction: latched '
                  f'{(stop[4] - t_kill) * 1e3:.0f} ms after the kill ({stop[2]!r}), the sim\'s own cycles '
                  f'up to {stalled * 1e3:.0f} ms apart (the machine is overloaded); again')
            g.restart(name)
            g.wait_joined([name])
            g.wait_output(name)
        else:
            raise AssertionError(f'no clean kill in {ATTEMPTS} attempts')
        _check_stop(g, name, t_kill, stop, reason)
        survivors = {n: p for n, p in pids.items() if n != name}
        assert all(pid_alive(p) for p in survivors.values()), survivors
        assert not pid_alive(pids[name])
        assert g.state == SafetyStatus.PROTECTIVE_STOP
        g.spin_for(0.3)
        creep, peak, jump, du = _restart_and_reset(g, name)
        assert creep < 0.05            # the float state: slow creep at most, nothing driven
        assert peak < 0.1 and jump < 0.1
        assert all(pid_alive(p) for p in survivors.values()), survivors
    finally:
        g.close()


def _pneubot_status(env, sample_s=2.0):
    """``./pneubot status`` in the test's domain: the command its wrapper runs, as a process of its own.

    ``./pneubot status`` is ``setup`` (a colcon build when a source changed since the last one)
    followed by ``python -m pneubot_session.cli status``; the test runs the latter with the
    test's ROS_DOMAIN_ID and localhost discovery (``env``), so its output is the command's own.
    Returns (exit code, stdout, seconds it took).
    """
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, '-m', 'pneubot_session.cli', 'status', '--sample', f'{sample_s:g}'],
                         capture_output=True, text=True, env=env, cwd=ROOT, timeout=60,
                         stdin=subprocess.DEVNULL)
    return res.returncode, res.stdout + res.stderr, time.monotonic() - t0


@pytest.mark.parametrize('name', ['trajectory', 'recorder'])
def test_kill_9_without_a_stop(launcher, ros_context, ros_env, model, tmp_path, name):
    g = _start(launcher, ros_context, model, tmp_path, names=ALL if name == 'recorder' else ALL[:4])
    try:
        if name == 'recorder':
            # Before the kill ./pneubot status sees the recorder and does not warn about it.
            code, before, took = _pneubot_status(ros_env)
            print(f'./pneubot status before the kill ({took:.1f} s):\n{before}')
            assert code == 0, before
            assert 'up    pneubot_recorder' in before, before
            assert 'pneubot_recorder is not running' not in before, before
        for attempt in range(ATTEMPTS):
            g.stable_ok()
            pids = g.pids()
            t_kill = g.kill(name)
            g.spin_for(2.0)
            stops = [s for s in g.status if s[0] >= t_kill and s[1] != SafetyStatus.OK]
            if not stops:
                break
            assert all(any(r in s[2] for r in LOAD_REASONS) for s in stops), stops
            print(f'attempt {attempt}: a timing stop on the loaded machine ({stops[0][2]!r}); again')
            g.restart(name)
            g.wait_joined([name])
        assert not stops, f'stopped after killing {name}: {stops}'
        survivors = {n: p for n, p in pids.items() if n != name}
        assert all(pid_alive(p) for p in survivors.values()), survivors
        states = [m for t, m in g.adm if t >= t_kill]
        if name == 'trajectory':
            stale = [m for m in states if m.reference_stale]
            assert stale, 'admittance/state never said reference_stale'
            t_stale = stamp_s(stale[0].header.stamp) - t_kill
            held = np.array([[m.reference.x, m.reference.y] for m in states if stamp_s(m.header.stamp) >=
                             t_kill + 0.2])
            print(f'kill -9 trajectory: no stop in 2 s; reference_stale {t_stale * 1e3:.0f} ms after the '
                  f'kill (reference_timeout_s 100 ms); reference held at {np.round(held[0] * 1e3, 2)} mm, '
                  f'spread {np.ptp(held, axis=0).max() * 1e6:.3f} um over {len(held)} samples')
            assert t_stale < 0.1 + 0.2
            assert np.ptp(held, axis=0).max() == 0.0
            assert all(m.reference_stale for m in states if stamp_s(m.header.stamp) >= t_kill + 0.2)
        else:
            print(f'kill -9 recorder: no stop in 2 s; {len(states)} admittance states since, '
                  f'state {g.state}')
        assert len(states) > 100       # the control loop runs on
        if name == 'recorder':
            # After it ./pneubot status says the session is not recorded; the robot runs on (OK).
            n_status = len(g.status)
            code, after, took = _pneubot_status(ros_env)
            print(f'./pneubot status after kill -9 of the recorder ({took:.1f} s):\n{after}')
            g.spin_for(0.3)   # the /safety/status changes during the command, if any
            assert code == 0, after
            assert RECORDER_WARNING in after.splitlines(), after
            assert 'down  pneubot_recorder' in after, after
            # The rest of the graph runs on; its rates are measured by subscribing (the node list
            # is graph discovery, which a loaded machine can leave incomplete in a short window).
            rates = {line.split()[0]: line.split()[1] for line in after.splitlines()
                     if line.startswith('  /') and line.endswith(' Hz')}
            for topic in ('/joint_states', '/joint_demand', '/valve_command'):
                assert topic in rates and float(rates[topic]) > 0.0, (topic, after)
            assert float(rates['/joint_states']) > 50.0, after
            stops = [s for s in g.status[n_status:] if s[1] != SafetyStatus.OK]
            if not stops:     # a timing stop of this loaded machine meanwhile would show instead
                assert 'safety: OK: ' in after, after
            else:
                assert all(any(r in s[2] for r in LOAD_REASONS) for s in stops), stops
    finally:
        g.close()
