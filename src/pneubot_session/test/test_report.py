"""The session report on a synthetic session whose every number is known by hand.

The bag is written with SessionWriter from messages serialised by rosbags (the
pneubot_msgs types registered from src/pneubot_msgs/msg), 4 s at 100 Hz in two
splits. The actual end-point is p(t) = reference + offset + error with

    reference = (-0.100, 0.450) m, offset = (10, 4) mm sin(pi t), error = (2, 3) mm,
    force_task = (5, 2) N cos(pi t),

and the ground-truth joint angles are ik(p), so fk(ground truth) = p.
"""
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from pneubot_session import cli
from pneubot_session.bagwriter import SessionWriter, TopicQos, TypeRegistry
from pneubot_session.report import FIGURES, ReportError, load_session, make_report

REPO = Path(__file__).resolve().parents[3]
MSG_DIR = REPO / 'src' / 'pneubot_msgs' / 'msg'
S = 1_000_000_000
T0 = 1_700_000_000 * S

# The producer's clock for writers fed with explicit log times near T0: it stays at T0, so the
# writer's idle roll-over (which closes a quiet split once this clock passes its window) never
# closes a split between two writes; splits follow the messages' log times alone. (With the wall
# clock, years after T0, a split closed whenever the writer thread found its queue empty.)
STILL_CLOCK = lambda: T0  # noqa: E731
DT_NS = 10_000_000
N = 400
DELAY_NS = 1_000_000          # receive time = stamp + 1 ms
DROPPED = (200, 201, 202)     # /joint_states samples missing: one 40 ms gap, 3 missed
REF = np.array([-0.100, 0.450])
OFF_AMP = np.array([0.010, 0.004])
ERR = np.array([0.002, 0.003])
F_AMP = np.array([5.0, 2.0])
K_CHANGE_K = 200              # stiffness.y 50 -> 170 at t = 2.0 s
SAT = slice(100, 200)         # joint2 saturated on these valve_state samples
MEASURED_BIAS = np.array([0.0005, 0.0])   # /admittance/state measured = p + 0.5 mm in x (sensor offset)


@pytest.fixture(scope='module')
def types():
    return TypeRegistry(msg_dirs={'pneubot_msgs': MSG_DIR}, prefixes=[])


@pytest.fixture(scope='module')
def model():
    from pneubot_description.model import RobotModel
    return RobotModel.load()


def signals():
    t = np.arange(N) * DT_NS / S
    offset = OFF_AMP[None, :] * np.sin(np.pi * t)[:, None]
    actual = REF[None, :] + offset + ERR[None, :]
    force = F_AMP[None, :] * np.cos(np.pi * t)[:, None]
    return t, offset, actual, force


class Msgs:
    """rosbags message constructors and CDR serialisation."""

    def __init__(self, types):
        self.store = types.typestore
        self.T = self.store.types

    def cdr(self, msg):
        return bytes(self.store.serialize_cdr(msg, msg.__msgtype__))

    def header(self, t_ns, frame=''):
        return self.T['std_msgs/msg/Header'](
            stamp=self.T['builtin_interfaces/msg/Time'](sec=t_ns // S, nanosec=t_ns % S), frame_id=frame)

    def point(self, xy):
        return self.T['geometry_msgs/msg/Point'](x=float(xy[0]), y=float(xy[1]), z=0.0)

    def vec(self, v):
        v = list(v) + [0.0] * (3 - len(v))
        return self.T['geometry_msgs/msg/Vector3'](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def joint_state(self, t_ns, position, velocity=(), effort=()):
        f = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
        return self.T['sensor_msgs/msg/JointState'](header=self.header(t_ns), name=['joint1', 'joint2', 'joint3'],
                                                    position=f(position), velocity=f(velocity), effort=f(effort))

    def param_event(self, t_ns, node, name, value, new=False):
        pv = self.T['rcl_interfaces/msg/ParameterValue'](
            type=3, bool_value=False, integer_value=0, double_value=float(value), string_value='',
            byte_array_value=np.array([], dtype=np.uint8), bool_array_value=np.array([], dtype=bool),
            integer_array_value=np.array([], dtype=np.int64), double_array_value=np.array([], dtype=np.float64),
            string_array_value=[])
        prm = self.T['rcl_interfaces/msg/Parameter'](name=name, value=pv)
        return self.T['rcl_interfaces/msg/ParameterEvent'](
            stamp=self.T['builtin_interfaces/msg/Time'](sec=t_ns // S, nanosec=t_ns % S), node=node,
            new_parameters=[prm] if new else [], changed_parameters=[] if new else [prm], deleted_parameters=[])


TOPIC_TYPES = {
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/sim/ground_truth': 'sensor_msgs/msg/JointState',
    '/ft_sensor/wrench': 'geometry_msgs/msg/WrenchStamped',
    '/joint_demand': 'sensor_msgs/msg/JointState',
    '/valve_command': 'pneubot_msgs/msg/ValveCommand',
    '/valve_state': 'pneubot_msgs/msg/ValveState',
    '/servo/state': 'pneubot_msgs/msg/ServoState',
    '/admittance/state': 'pneubot_msgs/msg/AdmittanceState',
    '/therapy/reference': 'geometry_msgs/msg/PointStamped',
    '/safety/status': 'pneubot_msgs/msg/SafetyStatus',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
    '/rosout': 'rcl_interfaces/msg/Log',
}


def write_session(out, types, model, skip=(), split_s=2.5, silent=()):
    """A 4 s session folder (two splits) with every topic of the report but those in ``skip``; the
    topics of ``silent`` are recorded (in the bag's metadata) without a message."""
    m = Msgs(types)
    t, offset, actual, force = signals()
    q = np.array([model.ik(p) for p in actual])
    f64 = lambda v: np.asarray(v, dtype=np.float64)  # noqa: E731
    b = lambda v: np.asarray(v, dtype=bool)  # noqa: E731
    rows = []   # (log_ns, topic, msg)

    def add(topic, stamp_ns, msg, log_ns=None):
        if topic not in skip and topic not in silent:
            rows.append((stamp_ns + DELAY_NS if log_ns is None else log_ns, topic, msg))

    Safety = m.T['pneubot_msgs/msg/SafetyStatus']
    add('/safety/status', 0, Safety(header=m.header(0), state=0, reason='not started', source='pneubot_sim'),
        log_ns=T0)
    add('/parameter_events', 0, m.param_event(T0 - S, '/pneubot_admittance', 'stiffness.y', 50.0, new=True),
        log_ns=T0)
    for k in range(N):
        s = T0 + k * DT_NS
        stiff_y = 170.0 if k >= K_CHANGE_K else 50.0
        if k not in DROPPED:
            add('/joint_states', s, m.joint_state(s, q[k] + 1e-4))
        add('/sim/ground_truth', s, m.joint_state(s, q[k], np.zeros(3)))
        add('/ft_sensor/wrench', s, m.T['geometry_msgs/msg/WrenchStamped'](
            header=m.header(s, 'ft_sensor'), wrench=m.T['geometry_msgs/msg/Wrench'](
                force=m.vec((force[k, 0], force[k, 1], 0.0)), torque=m.vec((0.0, 0.0, 0.0)))))
        add('/joint_demand', s, m.joint_state(s, q[k], (), (0.0, 0.1, 0.1)))
        volts = [0.0, 1.0 if SAT.start <= k < SAT.stop else 0.2, -0.1]
        add('/valve_command', s, m.T['pneubot_msgs/msg/ValveCommand'](
            header=m.header(s), name=['joint1', 'joint2', 'joint3'], voltage=f64(volts), demand_age=f64([0.0] * 3)))
        add('/valve_state', s, m.T['pneubot_msgs/msg/ValveState'](
            header=m.header(s), name=['joint1', 'joint2', 'joint3'], commanded=f64(volts),
            applied=f64([min(v, 0.8) for v in volts]), pressure_1=f64([3.5e5] * 3), pressure_2=f64([3.5e5] * 3),
            saturated=b([False, SAT.start <= k < SAT.stop, False]),
            saturation_count=max(0, min(k + 1, SAT.stop) - SAT.start), refused_count=0,
            round_trip=0.004, demand_age=0.01, late_count=0))
        add('/servo/state', s, m.T['pneubot_msgs/msg/ServoState'](
            header=m.header(s), controller=0, name=['joint1', 'joint2', 'joint3'], demand=f64(q[k]),
            measured=f64(q[k]), error=f64([0.0] * 3), velocity_estimate=f64([0.0] * 3), feedback=f64(volts),
            feedforward=f64([0.0] * 3), output_unsaturated=f64(volts), output=f64([min(v, 0.8) for v in volts]),
            demand_age=f64([0.0] * 3), demand_clamped=b([False] * 3), linearise_clamped=b([False] * 3),
            refused_count=0))
        add('/admittance/state', s, m.T['pneubot_msgs/msg/AdmittanceState'](
            header=m.header(s, 'task'), reference=m.point(REF), offset=m.point(offset[k]),
            commanded=m.point(REF + offset[k]), measured=m.point(actual[k] + MEASURED_BIAS),
            force_task=m.vec(force[k]), force_base=m.vec(force[k]), stiffness=f64([50.0, stiff_y]),
            damping=f64([50.0, 50.0]), mass=f64([0.0, 0.0]), workspace_limited=False, reference_stale=False,
            wrench_stale=False, tared=True, note='', refused_count=0))
        add('/therapy/reference', s, m.T['geometry_msgs/msg/PointStamped'](header=m.header(s, 'task'),
                                                                          point=m.point(REF)))
        if k == 50:
            add('/safety/status', s, Safety(header=m.header(s), state=1, reason='reset; cleared: not started',
                                            source='service'))
        if k == K_CHANGE_K:   # the parameter change arrives with that sample's messages
            add('/parameter_events', 0, m.param_event(s, '/pneubot_admittance', 'stiffness.y', 170.0),
                log_ns=s + DELAY_NS)
            add('/parameter_events', 0, m.param_event(s, '/pneubot_sim', 'patient.amplitude_n', 3.0),
                log_ns=s + DELAY_NS)
        if k == 350:
            add('/safety/status', s, Safety(header=m.header(s), state=2, reason='joint demand stale',
                                            source='pneubot_sim'))
    rows.sort(key=lambda r: r[0])
    w = SessionWriter(out, split_s=split_s, types=types, clock=STILL_CLOCK, flush_s=0)
    for topic, msgtype in TOPIC_TYPES.items():
        if topic not in skip and topic != '/rosout':
            w.add_topic(topic, msgtype, [TopicQos(durability='transient_local' if topic == '/safety/status'
                                                  else 'volatile')])
    for log_ns, topic, msg in rows:
        w.write(topic, m.cdr(msg), log_ns)
    report = w.close()
    assert report.total_lost == 0
    return Path(out)


@pytest.fixture(scope='module')
def session(tmp_path_factory, types, model):
    return write_session(tmp_path_factory.mktemp('bags') / 'P0042-session', types, model)


@pytest.fixture(scope='module')
def report(session, tmp_path_factory):
    return make_report(session, progress=False)


def test_a_session_of_two_splits_is_read_as_one(session):
    data = load_session(session, progress=False)
    assert data.splits == ['split_0000', 'split_0001']
    assert data.present['/admittance/state']['messages'] == N
    assert data.present['/joint_states']['messages'] == N - len(DROPPED)
    assert data.t('/admittance/state')[[0, -1]] == pytest.approx([0.0, (N - 1) * 0.01])
    assert data.clock_offset_ns == DELAY_NS
    assert data.missing == []


def test_report_writes_every_figure_and_report_md(report, session):
    assert report.out_dir == session / 'report'
    for name in FIGURES:
        path = report.out_dir / name
        assert path.is_file() and path.stat().st_size > 20_000, name      # a drawn figure, not an empty canvas
        assert path.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'
    md = report.markdown.read_text()
    assert md.startswith('# Session report: P0042-session')
    for name in FIGURES:
        assert f']({name})' in md
    assert json.loads(report.json.read_text())['figures'] == sorted(FIGURES)


def test_control_numbers(report):
    n = report.numbers
    assert 'RobotModel.fk' in n['actual_source'] and 'ground_truth' in n['actual_source']
    tr = n['tracking']
    assert tr['samples'] == N
    assert tr['rms_error_mm']['x'] == pytest.approx(2.0, abs=2e-3)      # fk(ik(p)) = p to < 2 um
    assert tr['rms_error_mm']['y'] == pytest.approx(3.0, abs=2e-3)
    assert tr['worst_error_mm']['x'] == pytest.approx(2.0, abs=2e-3)
    rms_off = OFF_AMP * 1e3 / math.sqrt(2)   # sin over whole periods
    assert tr['rms_offset_mm']['x'] == pytest.approx(rms_off[0], rel=1e-3)
    assert tr['impedance_fidelity']['x'] == pytest.approx(2.0 / rms_off[0], rel=2e-3)
    assert tr['impedance_fidelity']['y'] == pytest.approx(3.0 / rms_off[1], rel=2e-3)
    fo = n['force']
    assert (fo['min_n']['x'], fo['max_n']['x']) == pytest.approx((-5.0, 5.0), abs=1e-3)
    assert (fo['min_n']['y'], fo['max_n']['y']) == pytest.approx((-2.0, 2.0), abs=1e-3)
    sat = n['saturation']
    assert sat['per_joint']['joint2'] == pytest.approx(100 / (N - 1), abs=1e-4)
    assert sat['any'] == pytest.approx(100 / (N - 1), abs=1e-4) and sat['count'] == 100
    lt = n['loop_timing']
    assert (lt['period_p50_ms'], lt['gaps'], lt['missed_samples']) == (10.0, 1, 3)
    assert lt['period_max_ms'] == pytest.approx(40.0)
    assert [(e['t_s'], e['state'], e['reason']) for e in n['safety_events']] == [
        (pytest.approx(0.0, abs=0.002), 'NOT_STARTED', 'not started'),   # stamp 0: placed by receive time
        (0.5, 'OK', 'reset; cleared: not started'), (3.5, 'PROTECTIVE_STOP', 'joint demand stale')]
    assert n['impedance_changes'] == [{'t_s': 2.0, 'parameter': 'stiffness.y', 'old': 50.0, 'new': 170.0}]


def test_patient_numbers(report):
    p = report.numbers['patient']
    assert p['range_of_motion_mm'] == {'x': pytest.approx(20.0, abs=0.01), 'y': pytest.approx(8.0, abs=0.01)}
    # A straight back-and-forth stroke along (10, 4) mm sin(pi t): |(10, 4)| times the travel of sin.
    t = signals()[0]
    assert p['path_length_mm'] == pytest.approx(np.hypot(10.0, 4.0) * np.abs(np.diff(np.sin(np.pi * t))).sum(),
                                                abs=0.006)   # reported to 0.01 mm
    assert p['force_peak_n'] == pytest.approx(math.hypot(5.0, 2.0), abs=1e-3)
    assert p['force_mean_n'] == pytest.approx(math.hypot(5.0, 2.0) * 2 / np.pi, rel=0.01)
    # P = F.v = pi cos^2(pi t) (5 * 0.010 + 2 * 0.004) >= 0: W = 0.058 pi * integral of cos^2, all assisting.
    T = (N - 1) * 0.01
    assert p['work_j']['assisting'] == pytest.approx(0.058 * np.pi * (T / 2 + np.sin(2 * np.pi * T) / (4 * np.pi)),
                                                     rel=0.005)
    assert p['work_j']['resisting'] == pytest.approx(0.0, abs=1e-4)
    assert p['force_cycles'] == 2.0 and p['force_cycles_axis'] == 'x'
    # The reference holds still, so the movements are the strokes of the end-point between reversals:
    # each a half-cosine, whose dimensionless squared jerk is pi^6 / 8 = 120.2.
    assert p['movements_from'] == 'the end-point'
    assert p['smoothness_dsj'] == pytest.approx(np.pi ** 6 / 8, rel=0.05)


def test_report_md_states_each_number_with_its_definition(report):
    md = report.markdown.read_text()
    assert '| RMS tracking error (mm) | 2 | 3 |' in md
    assert '| 3.500 | PROTECTIVE_STOP | joint demand stale | pneubot_sim |' in md
    assert '| 2.000 | stiffness.y | 50 | 170 |' in md
    assert 'Saturation time share: 25.06 %' in md
    assert '1 gaps, 3 missed samples' in md
    for phrase in ('range of motion:', 'path length:', 'peak and mean force:', 'work the patient did',
                   'dimensionless squared jerk', 'force cycles:', 'impedance fidelity:'):
        assert phrase in md, phrase
    assert 'Missing from the bag' not in md


def test_parameter_events_recorded_without_a_change_are_not_missing(tmp_path, types, model):
    bag = write_session(tmp_path / 'no-change', types, model, split_s=10.0, silent=('/parameter_events',))
    rep = make_report(bag / 'split_0000', progress=False)
    assert rep.missing == []
    # The K change is then read from the K/C of /admittance/state.
    assert rep.numbers['impedance_changes'] == [
        {'t_s': 2.0, 'parameter': 'stiffness.y', 'old': 50.0, 'new': 170.0}]
    assert 'Missing from the bag' not in rep.markdown.read_text()


def test_a_bag_without_ground_truth_reports_what_is_there(tmp_path, types, model):
    bag = write_session(tmp_path / 'no-truth', types, model, skip=('/sim/ground_truth', '/parameter_events'))
    rep = make_report(bag / 'split_0000', progress=False)
    assert rep.out_dir == bag / 'split_0000_report'
    assert rep.missing == ['/sim/ground_truth', '/parameter_events']
    assert 'measured end-point of /admittance/state' in rep.numbers['actual_source']
    assert rep.numbers['tracking']['rms_error_mm']['x'] == pytest.approx(2.5, abs=1e-6)   # measured = p + 0.5 mm
    # The K change is still found, in the K/C of /admittance/state (split 0 ends at 2.5 s).
    assert rep.numbers['impedance_changes'] == [
        {'t_s': 2.0, 'parameter': 'stiffness.y', 'old': 50.0, 'new': 170.0}]
    md = rep.markdown.read_text()
    assert 'Missing from the bag' in md and '`/sim/ground_truth`: noise-free joint angles' in md
    assert all((rep.out_dir / f).is_file() for f in FIGURES)


def test_a_truncated_bag_gives_one_clear_error(tmp_path, types, model, capsys):
    bag = write_session(tmp_path / 'cut', types, model, split_s=10.0)
    mcap = next((bag / 'split_0000').glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    with pytest.raises(ReportError, match='split_0000'):
        make_report(bag, progress=False)
    assert cli.main(['report', str(bag)]) == 2
    err = capsys.readouterr().err
    assert 'Traceback' not in err and len(err.strip().splitlines()) == 1 and 'split_0000' in err


def test_not_a_bag_and_a_killed_split_are_named(tmp_path, capsys):
    (tmp_path / 'notes').mkdir()
    (tmp_path / 'notes' / 'a.txt').write_text('hello')
    assert cli.main(['report', str(tmp_path / 'notes')]) == 2
    assert 'not a rosbag2 bag or session folder' in capsys.readouterr().err
    killed = tmp_path / 'killed' / 'split_0000'
    killed.mkdir(parents=True)
    (killed / 'split_0000.mcap').write_bytes(b'\x89MCAP0\r\n')
    with pytest.raises(ReportError, match='pneubot recover'):
        make_report(tmp_path / 'killed', progress=False)
    (tmp_path / 'file.yaml').write_text(yaml.safe_dump({'a': 1}))
    with pytest.raises(ReportError, match='not a rosbag2 bag'):
        make_report(tmp_path / 'file.yaml', progress=False)
