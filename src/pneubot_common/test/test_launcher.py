"""The launcher's stop (pneubot_common.launcher.Launcher.stop_all), on real child processes.

The observers named in ``first`` (a recorder closing its bag) are stopped one by one and waited
for, with a grace of their own, before the graph gets its SIGINT; a child that ignores SIGINT is
killed once the grace is over.
"""

import os
import signal
import sys
import time

from pneubot_common.launcher import Launcher

# A child that prints "ready" once its SIGINT handler is in place; on SIGINT it writes
# "<name> sigint <t>" to the log, takes CLOSE_S to close, writes "<name> closed <t>" and exits 0.
# CLOSE_S < 0: it ignores SIGINT.
_CHILD = r'''
import signal, sys, time
name, log, close_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
def on_int(*_):
    with open(log, 'a') as f:
        f.write(f'{name} sigint {time.monotonic()}\n')
    time.sleep(close_s)
    with open(log, 'a') as f:
        f.write(f'{name} closed {time.monotonic()}\n')
    sys.exit(0)
signal.signal(signal.SIGINT, signal.SIG_IGN if close_s < 0 else on_int)
print('ready', flush=True)
while True:
    time.sleep(0.05)
'''


def _start(launch, name, log, close_s):
    launch.start(name, [sys.executable, '-c', _CHILD, name, str(log), str(close_s)])


def _wait_ready(launch, names, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if all('ready' in launch.output(n) for n in names):
            return
        time.sleep(0.02)
    raise AssertionError(f'children not ready in {timeout_s} s: '
                         f'{[n for n in names if "ready" not in launch.output(n)]}')


def _events(log):
    out = {}
    for line in log.read_text().splitlines():
        name, what, t = line.split()
        out[(name, what)] = float(t)
    return out


def test_first_children_close_with_their_own_grace_before_the_others_get_sigint(tmp_path):
    log = tmp_path / 'events.log'
    launch = Launcher(prefix_output=False)
    try:
        _start(launch, 'graph_a', log, 0.0)
        _start(launch, 'recorder', log, 0.6)       # longer than grace_s, shorter than first_grace_s
        _start(launch, 'graph_b', log, 0.0)
        _wait_ready(launch, ['graph_a', 'recorder', 'graph_b'])
        codes = launch.stop_all(grace_s=0.3, first=('recorder', 'not_started'), first_grace_s=3.0)
    finally:
        launch.stop_all(grace_s=0.5)
    assert codes == {'graph_a': 0, 'recorder': 0, 'graph_b': 0}
    ev = _events(log)
    assert ev[('recorder', 'closed')] - ev[('recorder', 'sigint')] >= 0.55
    # The graph gets its SIGINT only once the recorder has closed.
    assert ev[('graph_a', 'sigint')] > ev[('recorder', 'closed')]
    assert ev[('graph_b', 'sigint')] > ev[('recorder', 'closed')]


def test_without_first_grace_a_first_child_gets_grace_s_and_then_sigkill(tmp_path):
    log = tmp_path / 'events.log'
    launch = Launcher(prefix_output=False)
    try:
        _start(launch, 'recorder', log, 5.0)       # would take 5 s: killed after grace_s
        _start(launch, 'stubborn', log, -1.0)      # ignores SIGINT: killed after grace_s
        _wait_ready(launch, ['recorder', 'stubborn'])
        t0 = time.monotonic()
        codes = launch.stop_all(grace_s=0.3, first=('recorder',))
        took_s = time.monotonic() - t0
    finally:
        launch.stop_all(grace_s=0.5)
    assert codes == {'recorder': -signal.SIGKILL, 'stubborn': -signal.SIGKILL}
    assert ('recorder', 'closed') not in _events(log)
    assert took_s < 4.0                               # two graces and the waits, not the 5 s close
    for child in launch.children.values():
        assert child.returncode is not None
        try:
            os.kill(child.pid, 0)
            raise AssertionError(f'{child.name} (pid {child.pid}) still exists')
        except ProcessLookupError:
            pass
