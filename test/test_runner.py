"""The runner-script pattern and the launcher: two nodes start, talk, and stop within 2 s."""
import os
import sys
import time

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
RUN_PING = os.path.join(HERE, 'nodes', 'run_ping.py')


def test_two_nodes_join_talk_and_stop(launcher, ros_context):
    from std_msgs.msg import Int64

    from pneubot_session.graph import GraphWatcher

    launcher.start('ping', [sys.executable, RUN_PING, 'ping', '--ros-args', '-p', 'period_s:=0.02'])
    launcher.start('pong', [sys.executable, RUN_PING, 'pong'])
    watcher = GraphWatcher(context=ros_context)
    try:
        assert watcher.wait_for_nodes({'test_ping', 'test_pong'}, 20.0) == set()
        # The parameter given through --ros-args reached the node (the pass-through).
        msgs = []
        sub = watcher.node.create_subscription(Int64, 'pong', msgs.append, 10)
        assert watcher.spin_until(lambda: len(msgs) >= 10, 10.0)
        counts = [m.data for m in msgs]
        assert counts == sorted(counts) and counts[-1] > counts[0]
        watcher.node.destroy_subscription(sub)
    finally:
        watcher.close()
    t0 = time.monotonic()
    codes = launcher.stop_all(grace_s=1.5)
    elapsed = time.monotonic() - t0
    print(f'stopped 2 nodes in {elapsed:.2f} s; codes {codes}')
    assert elapsed < 2.0
    assert all(code is not None for code in codes.values())
    for child in launcher.children.values():
        with pytest.raises(ProcessLookupError):
            os.kill(child.pid, 0)


def test_a_dying_node_is_reported_with_its_code(launcher):
    import signal
    launcher.start('ping', [sys.executable, RUN_PING, 'ping'])
    time.sleep(1.0)
    launcher.kill('ping', signal.SIGKILL)
    gone = launcher.wait_any_exit(5.0)
    assert gone == [('ping', -signal.SIGKILL)]
