"""Graph test of the force calibration: the procedure on the simulator, then its file in the running graph.

``./pneubot calibrate force --loads --sim`` identifies the simulator's sensor (cross-talk on) with a
0.4 kg handle; the lockstep graph then runs that plant (sim_config_file with the same handle) and
the admittance with the file (force_calibration_file). Tared in the home pose, nobody holding the
handle, the therapy (extend_retract.yaml, 0.2 m along y) turns the sensor: the handle's weight seen
by the uncompensated sensor changes by more than 1 N, which at K = 50 N/m would move the arm by
20 mm or more; with the calibration the conditioned force stays within the sensor's noise and the
impedance offset within a few millimetres (docs/design.md, "Force calibration"). The report of the
session is not part of this test; the recorder's session.yaml entry is tested in pneubot_session.
"""
import numpy as np
import yaml
from sensor_msgs.msg import JointState

from pneubot_bench import calibrate_sim
from pneubot_common.force_model import GRAVITY_WORLD
from pneubot_description.model import RobotModel
from pneubot_description.paths import resource_path
from pneubot_msgs.msg import AdmittanceState
from pneubot_session.bags import stamp_to_seconds
from pneubot_session.graph import GraphWatcher
from faults_helpers import reset_when_on_time, start_lockstep, start_therapy

HANDLE_KG = 0.4


def _stamp_s(msg):
    return float(stamp_to_seconds(msg.header.stamp))


def test_the_calibrated_handle_turned_by_a_therapy_reads_no_force(launcher, ros_context, tmp_path):
    cal = tmp_path / 'force_cal.yaml'
    lines = []
    assert calibrate_sim.main(['force', '--loads', '--sim', '--output', str(cal),
                               '--handle-mass-kg', str(HANDLE_KG)], say=lines.append) == 0, lines
    with open(resource_path('config', 'sim.yaml'), encoding='utf-8') as f:
        sim_cfg = yaml.safe_load(f)
    sim_cfg['plant']['handle_mass_kg'] = HANDLE_KG
    sim_file = tmp_path / 'sim_handle.yaml'
    sim_file.write_text(yaml.safe_dump(sim_cfg), encoding='utf-8')

    names = start_lockstep(launcher, {'sim': [f'sim_config_file:={sim_file}'], 'servo': [],
                                      'admittance': [f'force_calibration_file:={cal}'], 'trajectory': []})
    w = GraphWatcher('test_calibration_graph', context=ros_context)
    truth, states = [], []
    w.node.create_subscription(JointState, 'sim/ground_truth',
                               lambda m: truth.append((_stamp_s(m), np.array(m.position))), 100)
    w.node.create_subscription(AdmittanceState, 'admittance/state', states.append, 100)
    try:
        reset_when_on_time(w, names)
        assert w.spin_until(lambda: len(states) > 100, 60.0)
        ok, msg = w.trigger('admittance/tare')
        assert ok, msg
        assert w.spin_until(lambda: states[-1].tared, 10.0)
        ok, msg = start_therapy(w)
        assert ok, msg
        t0 = _stamp_s(states[-1])
        # extend_retract.yaml: out along y and back within its first 10 s
        assert w.spin_until(lambda: truth and truth[-1][0] > t0 + 10.0, 120.0)
    finally:
        w.close()

    model = RobotModel.load()
    run = [s for s in states if _stamp_s(s) >= t0]
    q_run = [q for t, q in truth if t >= t0]
    assert len(run) > 800 and len(q_run) > 800
    # The handle's weight in the sensor frame, through the run, against the tared (first) pose.
    weight = np.array([model.fk_frames(q)[1].rotation.T.dot(HANDLE_KG * GRAVITY_WORLD) for q in q_run[::10]])
    change = float(np.max(np.linalg.norm(weight - weight[0], axis=1)))
    reach = max(s.reference.y for s in run) - min(s.reference.y for s in run)
    force = np.array([[s.force_task.x, s.force_task.y] for s in run])
    offset = np.array([[s.offset.x, s.offset.y] for s in run])
    f_mean = np.abs(force.mean(axis=0))
    f_p99 = np.percentile(np.abs(force), 99, axis=0)
    off_max = np.max(np.abs(offset), axis=0)
    print(f'reference moved {reach * 1e3:.0f} mm; the handle weight in the sensor frame changed by up to '
          f'{change:.2f} N; calibrated task force mean |x, y| {f_mean[0]:.3f}, {f_mean[1]:.3f} N, p99 '
          f'{f_p99[0]:.3f}, {f_p99[1]:.3f} N; impedance offset max |x, y| {off_max[0] * 1e3:.2f}, '
          f'{off_max[1] * 1e3:.2f} mm (uncompensated: {change / 50.0 * 1e3:.0f} mm at K = 50 N/m)')
    assert reach > 0.15                     # the therapy ran
    assert change > 1.0                     # and turned the handle enough to matter
    assert np.all(f_mean < 0.1 * change), f_mean     # the weight is compensated: a tenth of it or less
    assert np.all(f_p99 < 0.6), f_p99       # within the sensor's noise (0.15 N per channel, 1 sigma)
    assert np.all(off_max < 0.2 * change / 50.0), off_max
    assert not any(s.workspace_limited for s in run)
