"""Fixtures for the graph tests: each test gets its own ROS domain and leaves no process behind."""
import itertools
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, 'scripts'))

_counter = itertools.count()


def _domain_id():
    # Domain ids 101..230, spread by pid so parallel suites on one machine do not meet.
    return 101 + (os.getpid() * 7 + next(_counter)) % 130


@pytest.fixture
def ros_env(monkeypatch):
    """An isolated ROS environment: own ROS_DOMAIN_ID, the project's loopback-only DDS profile."""
    from pneubot_common.node_support import graph_environment
    env = {'ROS_DOMAIN_ID': str(_domain_id()), 'PYTHONUNBUFFERED': '1', 'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
           **graph_environment({}, os.path.join(ROOT, 'config', 'fastdds_loopback.xml'))}
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    return dict(os.environ)


@pytest.fixture
def launcher(ros_env):
    """A Launcher whose children are all stopped (and checked gone) at teardown."""
    from pneubot_session.launcher import Launcher
    launch = Launcher(env=ros_env, prefix_output=False)
    yield launch
    launch.stop_all(grace_s=2.0)
    for child in launch.children.values():
        assert child.returncode is not None, f'{child.name} (pid {child.pid}) outlived its test'


@pytest.fixture
def ros_context(ros_env):
    """An initialised rclpy context in this process, in the test's own domain."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, args=['--ros-args', '--disable-rosout-logs'])
    yield ctx
    rclpy.try_shutdown(context=ctx)
