"""The runtime of the live graph (docs/design.md, "Runtime"), on the real processes.

- The control processes (sim, servo, admittance) run every thread at SCHED_FIFO, the
  trajectory and the recorder at normal priority; each says so in one line.
- A node stops cleanly on SIGTERM and on SIGINT within a second on the events executor
  (its spin loop looks at the stop flag at least every 0.1 s), exit code 0.
- Start-up: `./pneubot up` resets only after the chain was on time for 1 s, and a dead
  admittance stops the robot within timeouts.demand of the reset even when it never sent a
  demand (the servo's demand age grows from the reset).
"""
import os
import signal
import sys
import time

import pytest

from pneubot_common.realtime import CONTROL_PRIORITY, thread_policies
from pneubot_msgs.msg import SafetyStatus, ValveState
from pneubot_session.graph import LATCHED, GraphWatcher
from pneubot_session.launcher import runner_command

HERE = os.path.dirname(os.path.abspath(__file__))


def _wait(predicate, timeout_s, step_s=0.1):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


def _priority_line(launcher, name):
    """The node's one line about its scheduling, or None yet."""
    return next((ln for ln in launcher.output(name) if 'SCHED_FIFO' in ln or 'normal priority' in ln), None)


def test_control_processes_run_every_thread_at_sched_fifo_and_the_others_do_not(launcher, ros_context):
    if os.sched_get_priority_max(os.SCHED_FIFO) < CONTROL_PRIORITY:
        pytest.skip('no SCHED_FIFO on this kernel')
    for name in ('sim', 'servo', 'admittance', 'trajectory'):
        launcher.start(name, runner_command(f'run_{name}.py'))
    w = GraphWatcher('test_runtime_fifo', context=ros_context)
    try:
        missing = w.wait_for_nodes({'pneubot_sim', 'pneubot_servo', 'pneubot_admittance', 'pneubot_trajectory'},
                                   90.0)
        assert not missing, missing
        assert _wait(lambda: all(_priority_line(launcher, n) for n in ('sim', 'servo', 'admittance')), 30.0), \
            {n: launcher.output(n)[-5:] for n in ('sim', 'servo', 'admittance')}
        policies = {n: thread_policies(launcher.children[n].pid) for n in ('sim', 'servo', 'admittance',
                                                                          'trajectory')}
    finally:
        w.close()
    for name in ('sim', 'servo', 'admittance'):
        line = _priority_line(launcher, name)
        print(f'{name}: {len(policies[name])} threads; {line.split("]: ")[-1]}')
        if 'normal priority' in line:
            pytest.skip(f'SCHED_FIFO not allowed here: {line}')
        assert all(p == 'SCHED_FIFO' and prio == CONTROL_PRIORITY for _, p, prio in policies[name]), policies[name]
        assert len(policies[name]) >= 5        # the main thread and the DDS threads
    assert all(p == 'SCHED_OTHER' for _, p, _ in policies['trajectory']), policies['trajectory']
    assert not [ln for ln in launcher.output('trajectory') if 'SCHED_FIFO' in ln]


@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_a_node_stops_within_a_second_on_sigterm_and_sigint(launcher, ros_context, sig):
    ping = launcher.start('ping', [sys.executable, os.path.join(HERE, 'nodes', 'run_ping.py'), 'ping',
                                   '--ros-args', '-p', 'period_s:=0.01'])
    w = GraphWatcher('test_runtime_stop', context=ros_context)
    try:
        assert not w.wait_for_nodes({'test_ping'}, 60.0)
        from std_msgs.msg import Int64
        assert w.wait_for_message(Int64, 'ping', 20.0) is not None
    finally:
        w.close()
    t0 = time.monotonic()
    launcher.kill('ping', sig)
    ping.proc.wait(timeout=5.0)
    took = time.monotonic() - t0
    print(f'{signal.Signals(sig).name}: exited {ping.returncode} after {took:.2f} s')
    assert ping.returncode == 0
    assert took < 1.0
    assert not [ln for ln in launcher.output('ping') if 'Traceback' in ln or 'Exception in' in ln]


def test_an_admittance_that_never_answers_keeps_the_robot_from_starting(launcher, ros_context):
    """No demand ever comes (the admittance died before its first, or was never heard): the servo's
    demand age grows from its first sample, the chain is never on time, and /safety/reset is refused
    as "joint demand stale" however often it is asked; the robot never leaves the safe state."""
    for name in ('sim', 'servo'):
        launcher.start(name, runner_command(f'run_{name}.py'))
    w = GraphWatcher('test_runtime_dead', context=ros_context)
    status = []
    w.node.create_subscription(SafetyStatus, 'safety/status', status.append, LATCHED)
    try:
        assert not w.wait_for_nodes({'pneubot_sim', 'pneubot_servo'}, 90.0)
        assert w.wait_for_message(ValveState, 'valve_state', 30.0) is not None
        ok, why = w.wait_chain_on_time(1.0, 3.0)
        assert not ok and 'demand age' in why, why
        answers = []
        for _ in range(5):
            answers.append(w.trigger('safety/reset'))
            w.spin_for(0.2)
        ages = []
        w.node.create_subscription(ValveState, 'valve_state', lambda m: ages.append(m.demand_age), 10)
        w.spin_for(0.5)
    finally:
        w.close()
    print(f'no demand ever: chain "{why}"; resets: {answers}; demand age {1e3 * max(ages):.0f} ms')
    assert all(not ok and 'joint demand stale' in msg for ok, msg in answers), answers
    assert not any(s.state == SafetyStatus.OK for s in status), [(s.state, s.reason) for s in status]
    assert ages and min(ages) > 0.05, ages
