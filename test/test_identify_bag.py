"""./pneubot identify --bag: the model fitted from a recorded /servo/state equals the one from the arrays."""
import numpy as np
import pytest
from rclpy.serialization import serialize_message

from pneubot_control.bagdata import BagDataError, servo_samples
from pneubot_bench.joint_experiments import identify_joint
from pneubot_bench.identify_cli import main as identify_main
from pneubot_control.sysid import fit_arx
from pneubot_msgs.msg import ServoState
from pneubot_session.bagwriter import SessionWriter, TopicQos


def _record(tmp_path, res):
    t_ns = [1_700_000_000_000_000_000 + int(round(t * 1e9)) for t in res.t]
    clock = {'ns': t_ns[0]}
    writer = SessionWriter(tmp_path / 'session', split_s=5.0, clock=lambda: clock['ns'], flush_s=0)
    writer.add_topic('/servo/state', 'pneubot_msgs/msg/ServoState', [TopicQos()])
    for k, ns in enumerate(t_ns):
        msg = ServoState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
        msg.name = ['joint1', 'joint2', 'joint3']
        msg.feedback = [0.0, 0.0, float(res.u_des[k])]
        msg.feedforward = [0.0, 0.0, 0.0]
        msg.measured = [0.0, 0.0, float(res.theta[k])]
        for field in ('demand', 'error', 'velocity_estimate', 'output_unsaturated', 'output', 'demand_age'):
            setattr(msg, field, [0.0, 0.0, 0.0])
        msg.demand_clamped = [False] * 3
        msg.linearise_clamped = [False] * 3
        clock['ns'] = ns
        assert writer.write('/servo/state', serialize_message(msg), ns)
    report = writer.close()
    assert report.total_lost == 0
    return tmp_path / 'session'


def test_identify_from_a_split_session_matches_the_arrays(tmp_path, capsys):
    res = identify_joint('joint3', amplitude_v=0.04, duration_s=12.0, seed=3)
    bag = _record(tmp_path, res)
    t, u, y = servo_samples(bag, 'joint3')
    assert len(t) == len(res.t)  # three splits of 5 s read back as one session
    from_bag = fit_arx(u, y, 2, 1, 2)
    np.testing.assert_allclose(from_bag.a, res.model.a, atol=1e-9)
    np.testing.assert_allclose(from_bag.b, res.model.b, atol=1e-9)
    assert identify_main(['--bag', str(bag), '--joint', 'joint3', '--plot', str(tmp_path / 'fit.png')]) == 0
    out = capsys.readouterr().out
    assert f'{res.model.a[0]:+.4f}' in out and (tmp_path / 'fit.png').stat().st_size > 10_000


def test_identify_refuses_what_is_not_a_bag(tmp_path):
    with pytest.raises(BagDataError, match='no metadata.yaml'):
        servo_samples(tmp_path, 'joint3')
    assert identify_main(['--bag', str(tmp_path / 'missing'), '--plot', '']) == 2
