"""The session tools against live ROS: impedance and status on a real admittance node, replay of a bag.

The impedance and status helpers are called as functions (not subprocesses)
on a GraphWatcher in the test's own context; pneubot_admittance runs as a
child process through scripts/run_admittance.py.
"""
from pathlib import Path

import numpy as np
import pytest

N_REPLAY = 50
S = 1_000_000_000
T0 = 1_000 * S


@pytest.fixture
def watcher(ros_context):
    from pneubot_session.graph import GraphWatcher
    w = GraphWatcher('session_tools_test', context=ros_context)
    yield w
    w.close()


def test_impedance_is_set_refused_with_the_nodes_reason_and_shown_by_status(launcher, watcher):
    from pneubot_session.launcher import runner_command
    from pneubot_session.tools import format_status, get_impedance, graph_status, set_impedance

    launcher.start('pneubot_admittance', runner_command('run_admittance.py'))
    assert watcher.wait_for_nodes({'pneubot_admittance'}, 30.0, alive=lambda: launcher.dead()) == set(), \
        '\n'.join(launcher.output('pneubot_admittance'))
    before = get_impedance(watcher, timeout_s=10.0)
    assert before['stiffness.y'] == 50.0 and before['damping.y'] == 50.0     # config/admittance.yaml

    ok = set_impedance(watcher, stiffness=170.0, axis='y', timeout_s=10.0)
    assert ok.found and ok.accepted == {'stiffness.y': 170.0} and ok.refused == {}
    assert ok.exit_code == 0
    assert ok.in_force['stiffness.y'] == 170.0 and ok.in_force['stiffness.x'] == 50.0
    assert 'stiffness.y = 170 accepted' in ok.lines()[0]

    bad = set_impedance(watcher, stiffness=600.0, axis='y', timeout_s=10.0)
    assert bad.found and bad.accepted == {} and bad.exit_code == 1
    reason = bad.refused['stiffness.y']
    assert 'stiffness.y' in reason and '500' in reason and '600' in reason, reason   # the node's range check
    assert bad.in_force['stiffness.y'] == 170.0                                      # the old value stays

    both = set_impedance(watcher, stiffness=120.0, damping=60.0, axis='both', timeout_s=10.0)
    assert both.accepted == {'stiffness.x': 120.0, 'stiffness.y': 120.0, 'damping.x': 60.0, 'damping.y': 60.0}

    st = graph_status(watcher, sample_s=0.3, timeout_s=5.0)
    assert st.nodes['pneubot_admittance'] and not st.nodes['pneubot_servo'] and not st.nodes['pneubot_recorder']
    assert st.impedance['stiffness.y'] == 120.0 and st.impedance['damping.x'] == 60.0
    assert any('pneubot_recorder is not running' in w for w in st.warnings)
    text = format_status(st)
    assert 'up    pneubot_admittance' in text and 'down  pneubot_servo' in text
    assert 'y: K = 120 N/m, C = 60 N·s/m' in text


def test_impedance_on_a_node_that_is_not_there(watcher):
    from pneubot_session.tools import ToolError, set_impedance
    res = set_impedance(watcher, stiffness=100.0, node='pneubot_nobody', timeout_s=0.3)
    assert not res.found and res.exit_code == 2
    assert 'not running' in res.lines()[0]
    with pytest.raises(ToolError, match='axis'):
        set_impedance(watcher, stiffness=100.0, axis='z')
    with pytest.raises(ToolError, match='--stiffness'):
        set_impedance(watcher)


def _replay_bag(out):
    """50 samples at 100 Hz of /joint_states, /ft_sensor/wrench and /therapy/reference (every 2nd)."""
    from pneubot_session.bagwriter import SessionWriter, TopicQos, TypeRegistry
    types = TypeRegistry(prefixes=[])
    store = types.typestore
    T = store.types

    def header(t):
        return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=t // S, nanosec=t % S),
                                        frame_id='')
    w = SessionWriter(out, split_s=60.0, types=types, clock=lambda: T0, flush_s=0)
    for topic, msgtype in (('/joint_states', 'sensor_msgs/msg/JointState'),
                           ('/ft_sensor/wrench', 'geometry_msgs/msg/WrenchStamped'),
                           ('/therapy/reference', 'geometry_msgs/msg/PointStamped')):
        w.add_topic(topic, msgtype, [TopicQos()])
    for k in range(N_REPLAY):
        t = T0 + k * 10_000_000
        js = T['sensor_msgs/msg/JointState'](header=header(t), name=['joint1', 'joint2', 'joint3'],
                                             position=np.array([0.0, 0.7, -1.9 + 1e-3 * k]),
                                             velocity=np.array([], dtype=np.float64),
                                             effort=np.array([], dtype=np.float64))
        vec = T['geometry_msgs/msg/Vector3']
        wr = T['geometry_msgs/msg/WrenchStamped'](header=header(t), wrench=T['geometry_msgs/msg/Wrench'](
            force=vec(x=float(k), y=0.0, z=0.0), torque=vec(x=0.0, y=0.0, z=0.0)))
        w.write('/ft_sensor/wrench', bytes(store.serialize_cdr(wr, wr.__msgtype__)), t + 500_000)
        w.write('/joint_states', bytes(store.serialize_cdr(js, js.__msgtype__)), t + 600_000)
        if k % 2 == 0:
            ref = T['geometry_msgs/msg/PointStamped'](header=header(t), point=T['geometry_msgs/msg/Point'](
                x=-0.1, y=0.45, z=0.0))
            w.write('/therapy/reference', bytes(store.serialize_cdr(ref, ref.__msgtype__)), t + 2_000_000)
    assert w.close().total_lost == 0
    return Path(out)


def test_replay_in_lockstep_waits_for_each_valve_command_and_keeps_the_stamps(tmp_path, watcher):
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from pneubot_msgs.msg import ValveCommand
    from pneubot_session.replay import Replayer, load_samples

    samples, kinds = load_samples(_replay_bag(tmp_path / 'bag'))
    assert sorted(kinds) == ['/ft_sensor/wrench', '/joint_states', '/therapy/reference']
    node = watcher.node
    got = {'joints': [], 'wrench': [], 'clock': [], 'reference': []}
    cmd = node.create_publisher(ValveCommand, 'valve_command', 10)

    def servo_stand_in(msg):   # answers each sample with the command stamped like it, as the servo does
        got['joints'].append(msg.header.stamp.sec * S + msg.header.stamp.nanosec)
        out = ValveCommand(name=list(msg.name), voltage=[0.0] * 3, demand_age=[0.0] * 3)
        out.header.stamp = msg.header.stamp
        cmd.publish(out)

    node.create_subscription(JointState, 'joint_states', servo_stand_in, 50)
    node.create_subscription(WrenchStamped, 'ft_sensor/wrench', lambda m: got['wrench'].append(m.wrench.force.x), 50)
    node.create_subscription(Clock, '/clock', lambda m: got['clock'].append(m.clock.sec * S + m.clock.nanosec), 50)
    player = Replayer(watcher, samples, kinds, timeout_s=2.0)
    assert player.wait_for_subscribers(0.5) == ['/therapy/reference']    # nobody listens to it yet
    node.create_subscription(PointStamped, 'therapy/reference', lambda m: got['reference'].append(m.point.y), 50)
    assert player.wait_for_subscribers(5.0) == []
    result = player.run_lockstep()
    assert (result.steps, result.answered, result.timed_out) == (N_REPLAY, N_REPLAY, 0)
    assert result.published == {'/joint_states': N_REPLAY, '/ft_sensor/wrench': N_REPLAY,
                                '/therapy/reference': N_REPLAY // 2}
    expected = [T0 + k * 10_000_000 for k in range(N_REPLAY)]
    assert got['joints'] == expected                  # the recorded stamps, in order, each once
    assert got['clock'][:N_REPLAY] == expected        # /clock = the sample's stamp
    watcher.spin_for(0.1)
    assert got['wrench'] == [float(k) for k in range(N_REPLAY)]
    assert got['reference'] == [0.45] * (N_REPLAY // 2)


def test_replay_original_timing_and_a_silent_controller(tmp_path, watcher):
    from pneubot_session.replay import Replayer, ReplayError, load_samples

    samples, kinds = load_samples(_replay_bag(tmp_path / 'bag'), topics=('/joint_states', '/ft_sensor/wrench'))
    player = Replayer(watcher, samples, kinds, rate=0.5, timeout_s=0.05)
    span_s = (samples[-1].log_ns - samples[0].log_ns) / 1e9         # 0.49 s recorded
    timed = player.run_timed()
    assert timed.published == {'/joint_states': N_REPLAY, '/ft_sensor/wrench': N_REPLAY}
    assert span_s / 0.5 - 0.01 <= timed.wall_s < span_s / 0.5 + 0.5    # at half speed: twice as long
    silent = player.run_lockstep()                                    # no servo: stop after 5 misses
    assert (silent.steps, silent.answered, silent.timed_out) == (5, 0, 5)
    assert 'in a row' in silent.stopped
    with pytest.raises(ReplayError, match='rate'):
        Replayer(watcher, samples, kinds, rate=0.0)
    with pytest.raises(ReplayError, match='not a rosbag2 bag'):
        load_samples(tmp_path)
