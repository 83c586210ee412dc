"""The ./pneubot subcommands that live in pneubot_session.

``demo`` runs the main job on the simulator: the whole graph (sim, servo,
admittance, trajectory, recorder) with one of the paper's impedance tests, the
simulated patient pushing in a circle; it resets the safety latch once
commands flow, tares the force sensor, starts the therapy trajectory, shows
progress, stops everything, and writes the session report of the recorded bag.

``record``, ``report``, ``replay``, ``recover``, ``impedance`` and ``status``
are the session tools; ``progress`` is one patient's movement quality across
sessions (progress.py). ``bench`` is the pneubot_bench package's (bench/README.md).
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
import time

__all__ = ['main']

PRESETS = {  # the paper's Section 6 table: K (N/m), C (N.s/m), force amplitude (N)
    'test1': (50.0, 50.0, 8.0), 'test2': (170.0, 50.0, 8.0), 'test3': (50.0, 170.0, 8.0),
    'test4': (250.0, 250.0, 15.0), 'test5': (130.0, 130.0, 12.0),
}
MISSING = {}


def _scripts():
    from pneubot_session.launcher import ROOT
    return os.path.join(ROOT, 'scripts')


def demo(argv):
    p = argparse.ArgumentParser(prog='pneubot demo', description='a scripted therapy session on the simulator')
    p.add_argument('--preset', choices=sorted(PRESETS), default='test1')
    p.add_argument('--duration', type=float, default=30.0, help='s of therapy after the start (default 30)')
    p.add_argument('--lockstep', action='store_true', help='simulator in lockstep (deterministic)')
    p.add_argument('--out', default=None, help='output folder (default sessions/demo-<UTC time>)')
    p.add_argument('--patient', default=None, help='pseudonymous patient id for the session, e.g. P0042')
    p.add_argument('--namespace', default='', help='run the graph under this namespace')
    p.add_argument('--no-rt', action='store_true', help='control processes at normal priority')
    p.add_argument('--assist', action='store_true',
                   help='assistance as needed on (pneubot_assist enabled) and the improving simulated patient, '
                        'whose practice counts the earlier sessions of --patient in the folder the session goes '
                        'into (the parent of --out; default sessions/)')
    args = p.parse_args(argv)
    k, c, amp = PRESETS[args.preset]
    if args.patient is not None:
        from pneubot_session.sessionmeta import SessionMetaError, validate_patient_id
        try:
            validate_patient_id(args.patient)
        except SessionMetaError as err:
            print(f'pneubot demo: --patient: {err}', file=sys.stderr)
            return 2
    need = ['run_sim.py', 'run_servo.py', 'run_admittance.py', 'run_trajectory.py']
    missing = [s for s in need if not os.path.isfile(os.path.join(_scripts(), s))]
    if missing:
        print(f'pneubot demo: not available yet: {", ".join(missing)} missing (see the open issues)',
              file=sys.stderr)
        return 2
    import rclpy

    from pneubot_msgs.msg import AdmittanceState, SafetyStatus, ValveCommand
    from pneubot_session.bags import stamp_to_seconds
    from pneubot_session.graph import LATCHED, GraphWatcher
    from pneubot_session.launcher import Launcher, ROOT, namespace_args, normalise_namespace, runner_command
    try:
        namespace = normalise_namespace(args.namespace)
    except ValueError as err:
        print(f'pneubot demo: --namespace: {err}', file=sys.stderr)
        return 2
    ns = namespace_args(namespace)

    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    out = os.path.abspath(args.out or os.path.join(ROOT, 'sessions', f'demo-{stamp}'))
    os.makedirs(out, exist_ok=True)
    sim_time = ['-p', 'use_sim_time:=true'] if args.lockstep else []
    tracking, who = _assist_patient(args, out) if args.assist else ([], f'scripted circular push ±{amp:g} N')
    nodes = {
        # The patient's push comes from this script on sim/patient_wrench, from the therapy start
        # on (so the tare before it sees a still handle); with --assist the sim's tracking patient pushes.
        'pneubot_sim': runner_command('run_sim.py', *ns, '--ros-args', *tracking,
                                      *(['-p', 'clock_mode:=lockstep'] if args.lockstep else [])),
        'pneubot_servo': runner_command('run_servo.py', *ns, '--ros-args', *sim_time),
        'pneubot_admittance': runner_command('run_admittance.py', *ns, '--ros-args', '-p', f'stiffness.x:={k}',
                                             '-p', f'stiffness.y:={k}', '-p', f'damping.x:={c}',
                                             '-p', f'damping.y:={c}', *sim_time),
        'pneubot_trajectory': runner_command('run_trajectory.py', *ns, '--ros-args', *sim_time),
    }
    if args.assist:
        nodes['pneubot_assist'] = runner_command('run_assist.py', *ns, '--ros-args', '-p', 'enabled:=true', *sim_time)
    has_recorder = os.path.isfile(os.path.join(_scripts(), 'run_recorder.py'))
    if has_recorder:
        patient = ['-p', f'patient_id:={args.patient}'] if args.patient else []
        nodes['pneubot_recorder'] = runner_command('run_recorder.py', *ns, '--ros-args', '-p',
                                                   f'out_dir:={os.path.join(out, "bag")}',
                                                   '-p', f'preset:={args.preset}', *patient, *sim_time)
    print(f'pneubot demo: preset {args.preset} (K = {k:g} N/m, C = {c:g} N·s/m), patient: {who}, '
          f'{"lockstep" if args.lockstep else "realtime"}, {args.duration:g} s; output {out}', flush=True)
    log = open(os.path.join(out, 'nodes.log'), 'w', encoding='utf-8')
    span = {'first': None, 'last': None}     # admittance/state stamps: the session clock for the progress

    def on_state(msg):
        span['first'] = span['first'] or msg.header.stamp
        span['last'] = msg.header.stamp

    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from pneubot_sim.patient import Patient, PatientConfig
    patient = Patient(PatientConfig(kind='none' if args.assist else 'circle', amplitude_n=amp, frequency_hz=0.5,
                                    ramp_s=1.0))     # --assist: the sim's tracking patient instead
    push = {'t0': None, 'on': False, 'samples': 0}

    def on_sample(msg):
        # One push value per sensor sample, on the sample's clock: the paper's circular push.
        push['samples'] += 1
        if not push['on']:
            return
        t = stamp_to_seconds(msg.header.stamp)
        push['t0'] = t if push['t0'] is None else push['t0']
        f = patient.scripted(t - push['t0'])
        w = WrenchStamped()
        w.header.stamp = msg.header.stamp
        w.header.frame_id = 'task'
        w.wrench.force.x, w.wrench.force.y = float(f[0]), float(f[1])
        push_pub.publish(w)

    safety = []      # (state, reason) of every /safety/status

    def on_safety(msg):
        safety.append((msg.state, msg.reason))

    interrupted = None
    with Launcher(prefix_output=True, out=log, realtime=not args.no_rt) as launch:
        for name, argv_ in nodes.items():
            launch.start(name, argv_)
        rclpy.init(args=['--ros-args', '--disable-rosout-logs'])
        watcher = GraphWatcher('pneubot_demo', namespace=namespace)
        watcher.node.create_subscription(SafetyStatus, 'safety/status', on_safety, LATCHED)
        try:
            missing_nodes = watcher.wait_for_nodes(set(nodes), 30.0)
            if missing_nodes:
                print(f'pneubot demo: {", ".join(sorted(missing_nodes))} did not start; see {log.name}',
                      file=sys.stderr)
                return 1
            if watcher.wait_for_message(ValveCommand, 'valve_command', 15.0) is None:
                print('pneubot demo: no valve command within 15 s', file=sys.stderr)
                return 1
            push_pub = watcher.node.create_publisher(WrenchStamped, 'sim/patient_wrench', 10)
            watcher.node.create_subscription(JointState, 'joint_states', on_sample, 50)
            if has_recorder:
                # Everything the session shows must be in the bag: wait until the recorder listens.
                missing = watcher.wait_for_recorder(('joint_states', 'ft_sensor/wrench', 'valve_command',
                                                     'joint_demand', 'admittance/state',
                                                     'therapy/reference'), 15.0)
                if missing:
                    print(f'pneubot demo: warning: the recording may miss the first samples: {missing}',
                          file=sys.stderr, flush=True)
            on_time, why = watcher.wait_chain_on_time(1.0, 30.0)
            if not on_time:
                print(f'pneubot demo: the control chain is not keeping its period: {why}; no therapy',
                      file=sys.stderr)
                return 1
            ok, msg = watcher.trigger('safety/reset')
            print(f'pneubot demo: safety reset: {msg}', flush=True)
            if not ok:
                return 1
            n0 = push['samples']
            watcher.spin_until(lambda: push['samples'] - n0 >= 80, 30.0)   # 0.8 s of samples to tare on
            ok, msg = watcher.trigger('admittance/tare')
            print(f'pneubot demo: tare: {msg}', flush=True)
            watcher.node.create_subscription(AdmittanceState, 'admittance/state', on_state, 50)
            n_safety = len(safety)
            ok, msg = watcher.trigger('therapy/start')
            print(f'pneubot demo: therapy start: {msg}', flush=True)
            if not ok:
                interrupted = f'the therapy did not start: {msg}'
            push['on'] = True
            t0 = time.monotonic()
            last = -1
            while interrupted is None:
                watcher.spin_for(0.2)
                stops = [r for st, r in safety[n_safety:] if st == SafetyStatus.PROTECTIVE_STOP]
                if stops:
                    interrupted = f'protective stop {_session_time(span["first"], span["last"]):.1f} s into ' \
                                  f'the therapy: {stops[0]}'
                    print(f'pneubot demo: {interrupted}; stopping the session', file=sys.stderr, flush=True)
                    break
                t_sess = _session_time(span['first'], span['last'])
                if t_sess >= args.duration:
                    break
                if time.monotonic() - t0 > args.duration * 4 + 30:
                    interrupted = (f'the therapy ran {t_sess:.1f} of {args.duration:g} s in '
                                   f'{time.monotonic() - t0:.0f} s of wall time')
                    break
                pct = int(100 * t_sess / args.duration)
                if pct // 10 != last:
                    last = pct // 10
                    print(f'pneubot demo: {pct:3d} %  ({t_sess:5.1f} of {args.duration:g} s)', flush=True)
                gone = launch.dead()
                if gone:
                    print(f'pneubot demo: {gone[0][0]} exited with code {gone[0][1]}', file=sys.stderr)
                    return 1
            watcher.trigger('therapy/stop')
        finally:
            watcher.close()
            rclpy.try_shutdown()
            # The session ends with the therapy: the recorder closes (up to 5 s) before the graph
            # stops, so the stop a servo that exits before the sim latches is not in the bag.
            launch.stop_all(grace_s=3.0, first=('pneubot_recorder',), first_grace_s=5.0)
            log.close()
    if not has_recorder:
        print('pneubot demo: no recorder (scripts/run_recorder.py is missing): no bag, no report', file=sys.stderr)
        return 1
    rc = _demo_report(os.path.join(out, 'bag'), out)
    if interrupted is not None:
        print(f'pneubot demo: FAILED: {interrupted} (the report says so: {os.path.join(out, "report.md")})',
              file=sys.stderr)
        return 1
    return rc


def _assist_patient(args, out):
    """``(sim parameters, who)`` for ``--assist``: the improving patient, one session of practice per earlier one.

    The earlier sessions are those of ``--patient`` in the folder ``out`` goes into (its parent:
    ``sessions/`` by default), ``out`` itself not counted; ``who`` says which patient this was.
    """
    earlier = 0
    if args.patient is not None:
        from pneubot_session.progress import find_sessions
        here = os.path.realpath(out)
        earlier = sum(1 for folder, _ in find_sessions(os.path.dirname(here), args.patient)[0]
                      if not os.path.realpath(folder).startswith(here + os.sep) and os.path.realpath(folder) != here)
    who = (f'the improving simulated patient, session {earlier + 1}'
           + (f' of {args.patient} ({earlier} earlier in {os.path.dirname(os.path.abspath(out))})'
              if args.patient else ' (no --patient: no earlier sessions)')
           + ', assistance as needed on (no scripted push)')
    return ['-p', 'patient.kind:=improving', '-p', f'patient.session:={earlier}'], who


def _session_time(first, last):
    """Seconds from stamp ``first`` to stamp ``last`` (0 before both are known)."""
    if first is None or last is None:
        return 0.0
    from pneubot_session.bags import seconds_since, stamp_to_ns
    return float(seconds_since(stamp_to_ns(last), stamp_to_ns(first)))


def _demo_report(bag, out):
    """Recover a split the recorder could not close in time, then write the report into ``out``."""
    from pneubot_session import recover as recover_mod
    from pneubot_session.report import ReportError, make_report
    try:
        for r in recover_mod.recover(bag):
            print(f'pneubot demo: the recorder did not close its last split; recovered: {r.summary()}')
        rep = make_report(bag, out_dir=out)
    except (recover_mod.RecoverError, ReportError) as err:
        print(f'pneubot demo: no report: {err}', file=sys.stderr)
        return 1
    n = rep.numbers
    tr = n.get('tracking', {})
    if tr:
        print(f'pneubot demo: RMS tracking error x {tr["rms_error_mm"]["x"]} mm, y {tr["rms_error_mm"]["y"]} mm; '
              f'impedance fidelity x {tr["impedance_fidelity"]["x"]}, y {tr["impedance_fidelity"]["y"]}')
    if rep.missing:
        print(f'pneubot demo: missing from the bag: {", ".join(rep.missing)}')
    print(f'pneubot demo: bag {bag}')
    print(f'pneubot demo: report {rep.markdown} (numbers {rep.json})')
    print('pneubot demo: figures ' + ', '.join(str(f) for f in rep.figures))
    return 0


# ---------------------------------------------------------------------------- session tools
_PARAM_SET = 'ros2 param set /pneubot_admittance stiffness.y 170.0'
_TOPIC_HZ = 'ros2 topic hz /joint_states'


def record(argv):
    """``pneubot record``: run the recorder (scripts/run_recorder.py) until Ctrl-C."""
    p = argparse.ArgumentParser(
        prog='pneubot record',
        description='Record the running graph (every topic, /parameter_events, /rosout) as a session folder '
                    'of rosbag2 splits, until Ctrl-C. A full ROS 2 install would use: '
                    'ros2 bag record -a -s mcap -d 60 -o DIR (without the session.yaml and patient id).')
    p.add_argument('--out', default=None, help='session folder (default sessions/<UTC date-time>)')
    p.add_argument('--patient', default=None, help='pseudonymous patient id, e.g. P0042 (no names)')
    p.add_argument('--preset', default=None, help='impedance preset of the session, e.g. test1')
    p.add_argument('--split-s', type=float, default=None, help='length of one split, s (default 60)')
    p.add_argument('--storage', choices=('mcap', 'sqlite3'), default=None)
    p.add_argument('--sim-time', action='store_true', help='stamp with /clock (a lockstep graph)')
    _add_namespace(p)
    args, extra = p.parse_known_args(argv)
    from pneubot_session.launcher import ROOT, namespace_args, runner_command
    from pneubot_session.sessionmeta import SessionMetaError, utc_stamp, validate_patient_id
    try:
        validate_patient_id(args.patient)
    except SessionMetaError as err:
        print(f'pneubot record: {err}', file=sys.stderr)
        return 2
    out = os.path.abspath(args.out or os.path.join(ROOT, 'sessions', utc_stamp()))
    ros = ['-p', f'out_dir:={out}']
    for name, value in (('patient_id', args.patient), ('preset', args.preset), ('split_s', args.split_s),
                        ('storage', args.storage)):
        if value is not None:
            ros += ['-p', f'{name}:={value}']
    if args.sim_time:
        ros += ['-p', 'use_sim_time:=true']
    try:
        ns = namespace_args(args.namespace)
    except ValueError as err:
        print(f'pneubot record: --namespace: {err}', file=sys.stderr)
        return 2
    argv_ = runner_command('run_recorder.py', *ns, '--ros-args', *ros, *extra)
    print(f'pneubot record: recording to {out} until Ctrl-C', flush=True)
    import signal
    import subprocess
    # Its own session: the one SIGINT it gets is ours, so a second one cannot cut its close short.
    proc = subprocess.Popen(argv_, start_new_session=True)
    signal.signal(signal.SIGTERM, lambda *_: proc.send_signal(signal.SIGTERM))
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.send_signal(signal.SIGINT)      # the recorder closes its split on SIGINT
        try:
            return proc.wait(timeout=15.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            print(f'pneubot record: the recorder did not stop; ./pneubot recover {out} rebuilds its last split',
                  file=sys.stderr)
            return 1


def _ros_session(name, namespace=''):
    import rclpy

    from pneubot_session.graph import GraphWatcher
    from pneubot_session.launcher import normalise_namespace
    ns = normalise_namespace(namespace)       # ValueError: the caller says which flag
    rclpy.init(args=['--ros-args', '--disable-rosout-logs'])
    return GraphWatcher(name, namespace=ns)


def _add_namespace(parser):
    parser.add_argument('--namespace', default='', help='the graph\'s namespace (./pneubot up --namespace)')


def _close(watcher):
    import rclpy
    watcher.close()
    rclpy.try_shutdown()


def impedance(argv):
    """``pneubot impedance``: set K/C on the running admittance node."""
    p = argparse.ArgumentParser(
        prog='pneubot impedance',
        description='Set the stiffness K and/or damping C of the running admittance node through its standard '
                    'SetParameters service, and print what it accepted or its reason for refusing. Exit 0: '
                    'accepted; 1: refused; 2: the node is not there. A full ROS 2 install would use: '
                    f'{_PARAM_SET} (and ros2 param get /pneubot_admittance stiffness.y).')
    p.add_argument('--stiffness', type=float, default=None, help='K, N/m (range [0, 500])')
    p.add_argument('--damping', type=float, default=None, help='C, N·s/m (range [10, 500])')
    p.add_argument('--axis', choices=('x', 'y', 'both'), default='both', help='task axis (default both)')
    p.add_argument('--node', default='pneubot_admittance', help='admittance node name')
    p.add_argument('--timeout', type=float, default=5.0, help='s to wait for the node (default 5)')
    _add_namespace(p)
    args = p.parse_args(argv)
    from pneubot_session.tools import ToolError, set_impedance
    try:
        watcher = _ros_session('pneubot_impedance_cli', args.namespace)
    except ValueError as err:
        print(f'pneubot impedance: --namespace: {err}', file=sys.stderr)
        return 2
    try:
        result = set_impedance(watcher, args.stiffness, args.damping, args.axis, args.node, args.timeout)
    except ToolError as err:
        print(f'pneubot impedance: {err}', file=sys.stderr)
        return 2
    finally:
        _close(watcher)
    for line in result.lines():
        print(f'pneubot impedance: {line}', file=sys.stdout if result.ok else sys.stderr)
    return result.exit_code


def status(argv):
    """``pneubot status``: nodes, safety state, K/C and topic rates."""
    p = argparse.ArgumentParser(
        prog='pneubot status',
        description='Print which of the graph\'s nodes (docs/design.md) are up, the safety state and reason (latched '
                    '/safety/status), K/C in force (get_parameters on /pneubot_admittance) and topic rates '
                    'measured by subscribing. A full ROS 2 install would use: ros2 node list; '
                    'ros2 topic echo --once /safety/status; ros2 param get /pneubot_admittance stiffness.y; '
                    f'{_TOPIC_HZ}.')
    p.add_argument('--sample', type=float, default=2.0, help='s over which rates are measured (default 2)')
    p.add_argument('--timeout', type=float, default=2.0, help='s to wait for answers (default 2)')
    _add_namespace(p)
    args = p.parse_args(argv)
    from pneubot_session.tools import format_status, graph_status
    try:
        watcher = _ros_session('pneubot_status_cli', args.namespace)
    except ValueError as err:
        print(f'pneubot status: --namespace: {err}', file=sys.stderr)
        return 2
    try:
        watcher.spin_for(0.5)   # let discovery fill the graph
        report = graph_status(watcher, args.sample, args.timeout)
    finally:
        _close(watcher)
    print(format_status(report))
    return 0


def report(argv):
    from pneubot_session.report import main as report_main
    return report_main(argv)


def replay(argv):
    from pneubot_session.replay import main as replay_main
    return replay_main(argv)


def recover(argv):
    from pneubot_session.recover import main as recover_main
    return recover_main(argv)


def progress(argv):
    from pneubot_session.progress import main as progress_main
    return progress_main(argv)


COMMANDS = {'demo': demo, 'record': record, 'report': report, 'replay': replay, 'recover': recover,
            'impedance': impedance, 'status': status, 'progress': progress}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print('usage: python -m pneubot_session.cli demo|record|report|replay|recover|impedance|status|progress',
              file=sys.stderr)
        return 2
    cmd, rest = argv[0], argv[1:]
    if cmd in COMMANDS:
        return COMMANDS[cmd](rest)
    if cmd in MISSING:
        print(f'pneubot {cmd}: not built yet: {MISSING[cmd]} is still open', file=sys.stderr)
        return 2
    print(f'pneubot: unknown command {cmd!r}', file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main())
