"""The ./pneubot subcommands that live in pneubot_session: demo, and honest stubs for the rest.

``demo`` runs the main job on the simulator: the whole graph (sim, servo,
admittance, trajectory, and the recorder when it is built) with one of the
paper's impedance tests, the simulated patient pushing in a circle; it resets
the safety latch once commands flow, tares the force sensor, starts the
therapy trajectory, shows progress, stops everything, and writes a figure and
the tracking numbers of the session.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time

import numpy as np

__all__ = ['main']

PRESETS = {  # the paper's Section 6 table: K (N/m), C (N.s/m), force amplitude (N)
    'test1': (50.0, 50.0, 8.0), 'test2': (170.0, 50.0, 8.0), 'test3': (50.0, 170.0, 8.0),
    'test4': (250.0, 250.0, 15.0), 'test5': (130.0, 130.0, 12.0),
}
MISSING = {
    'record': 'the recorder command (issue 6)',
    'report': 'the session report (issue 6)',
    'replay': 'replay (issue 6)',
    'recover': 'recover (issue 6)',
    'impedance': 'the impedance helper (issue 6)',
    'status': 'the status helper (issue 6)',
    'bench': 'the benchmark (issue 8)',
}


def _scripts():
    from pneubot_session.launcher import ROOT
    return os.path.join(ROOT, 'scripts')


def demo(argv):
    p = argparse.ArgumentParser(prog='pneubot demo', description='a scripted therapy session on the simulator')
    p.add_argument('--preset', choices=sorted(PRESETS), default='test1')
    p.add_argument('--duration', type=float, default=30.0, help='s of therapy after the start (default 30)')
    p.add_argument('--lockstep', action='store_true', help='simulator in lockstep (deterministic)')
    p.add_argument('--out', default=None, help='output folder (default sessions/demo-<UTC time>)')
    args = p.parse_args(argv)
    k, c, amp = PRESETS[args.preset]
    need = ['run_sim.py', 'run_servo.py', 'run_admittance.py', 'run_trajectory.py']
    missing = [s for s in need if not os.path.isfile(os.path.join(_scripts(), s))]
    if missing:
        print(f'pneubot demo: not available yet: {", ".join(missing)} missing (see the open issues)',
              file=sys.stderr)
        return 2
    import rclpy
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState

    from pneubot_msgs.msg import AdmittanceState, SafetyStatus, ValveCommand, ValveState
    from pneubot_session.graph import LATCHED, GraphWatcher
    from pneubot_session.launcher import Launcher, ROOT, runner_command

    stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
    out = os.path.abspath(args.out or os.path.join(ROOT, 'sessions', f'demo-{stamp}'))
    os.makedirs(out, exist_ok=True)
    sim_time = ['-p', 'use_sim_time:=true'] if args.lockstep else []
    nodes = {
        'pneubot_sim': runner_command('run_sim.py', '--ros-args', '-p', 'patient.kind:=circle',
                                      '-p', f'patient.amplitude_n:={amp}', '-p', 'patient.start_s:=4.0',
                                      *(['-p', 'clock_mode:=lockstep'] if args.lockstep else [])),
        'pneubot_servo': runner_command('run_servo.py', '--ros-args', *sim_time),
        'pneubot_admittance': runner_command('run_admittance.py', '--ros-args', '-p', f'stiffness.x:={k}',
                                             '-p', f'stiffness.y:={k}', '-p', f'damping.x:={c}',
                                             '-p', f'damping.y:={c}', *sim_time),
        'pneubot_trajectory': runner_command('run_trajectory.py', '--ros-args', *sim_time),
    }
    has_recorder = os.path.isfile(os.path.join(_scripts(), 'run_recorder.py'))
    if has_recorder:
        nodes['pneubot_recorder'] = runner_command('run_recorder.py', '--ros-args', '-p',
                                                   f'out_dir:={os.path.join(out, "bag")}',
                                                   '-p', f'preset:={args.preset}', *sim_time)
    print(f'pneubot demo: preset {args.preset} (K = {k:g} N/m, C = {c:g} N·s/m, push ±{amp:g} N), '
          f'{"lockstep" if args.lockstep else "realtime"}, {args.duration:g} s; output {out}', flush=True)
    log = open(os.path.join(out, 'nodes.log'), 'w', encoding='utf-8')
    rows = {'state': [], 'truth': [], 'safety': []}
    with Launcher(prefix_output=True, out=log) as launch:
        for name, argv_ in nodes.items():
            launch.start(name, argv_)
        rclpy.init(args=['--ros-args', '--disable-rosout-logs'])
        watcher = GraphWatcher('pneubot_demo')
        try:
            missing_nodes = watcher.wait_for_nodes(set(nodes), 30.0)
            if missing_nodes:
                print(f'pneubot demo: {", ".join(sorted(missing_nodes))} did not start; see {log.name}',
                      file=sys.stderr)
                return 1
            if watcher.wait_for_message(ValveCommand, 'valve_command', 15.0) is None:
                print('pneubot demo: no valve command within 15 s', file=sys.stderr)
                return 1
            ok, msg = watcher.trigger('safety/reset')
            print(f'pneubot demo: safety reset: {msg}', flush=True)
            if not ok:
                return 1
            watcher.spin_for(1.0)
            ok, msg = watcher.trigger('admittance/tare')
            print(f'pneubot demo: tare: {msg}', flush=True)
            node = watcher.node
            node.create_subscription(AdmittanceState, 'admittance/state', lambda m: rows['state'].append(m), 50)
            node.create_subscription(JointState, 'sim/ground_truth', lambda m: rows['truth'].append(m), 50)
            node.create_subscription(SafetyStatus, 'safety/status', lambda m: rows['safety'].append(m), LATCHED)
            ok, msg = watcher.trigger('therapy/start')
            print(f'pneubot demo: therapy start: {msg}', flush=True)
            t0 = time.monotonic()
            last = -1
            while True:
                watcher.spin_for(0.2)
                t_sess = _session_time(rows['state'])
                if t_sess >= args.duration or time.monotonic() - t0 > args.duration * 4 + 30:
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
            launch.stop_all(grace_s=3.0)
            log.close()
    summary = _summarise(rows, out, args)
    print(json.dumps(summary, indent=2))
    print(f'pneubot demo: figure {os.path.join(out, "demo.png")}, numbers {os.path.join(out, "summary.json")}'
          + (f', bag {os.path.join(out, "bag")}' if has_recorder else ' (no recorder built yet: no bag)'))
    return 0


def _session_time(states):
    if len(states) < 2:
        return 0.0
    s0, s1 = states[0].header.stamp, states[-1].header.stamp
    return (s1.sec - s0.sec) + (s1.nanosec - s0.nanosec) * 1e-9


def _summarise(rows, out, args):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    st = rows['state']
    if not st:
        return {'error': 'no admittance state received'}
    t = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in st])
    t -= t[0]
    ref = np.array([[m.reference.x, m.reference.y] for m in st])
    off = np.array([[m.offset.x, m.offset.y] for m in st])
    meas = np.array([[m.measured.x, m.measured.y] for m in st])
    force = np.array([[m.force_task.x, m.force_task.y] for m in st])
    want = ref + off
    err = meas - want
    rms = np.sqrt(np.mean(err ** 2, axis=0))
    fidelity = rms / np.maximum(np.sqrt(np.mean((off - off.mean(axis=0)) ** 2, axis=0)), 1e-9)
    summary = {
        'preset': args.preset, 'samples': len(st), 'duration_s': float(t[-1]),
        'rms_error_mm': {'x': float(rms[0] * 1e3), 'y': float(rms[1] * 1e3)},
        'worst_error_mm': {'x': float(np.max(np.abs(err[:, 0])) * 1e3), 'y': float(np.max(np.abs(err[:, 1])) * 1e3)},
        'impedance_fidelity': {'x': float(fidelity[0]), 'y': float(fidelity[1])},
        'force_range_n': [float(force.min()), float(force.max())],
        'safety_events': [{'state': int(m.state), 'reason': m.reason} for m in rows['safety']],
        'note': 'measured = the end-point from the measured joint angles (admittance/state)',
    }
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for i, axis in enumerate(('x (vertical)', 'y (reach)')):
        ax = axes[i]
        ax.plot(t, ref[:, i] * 1e3, label='trajectory')
        ax.plot(t, want[:, i] * 1e3, label='trajectory + impedance offset')
        ax.plot(t, meas[:, i] * 1e3, label='actual', lw=0.8)
        ax.set_ylabel(f'task {axis} (mm)')
        ax.legend(loc='upper right', fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[2].plot(t, force[:, 0], label='Fx')
    axes[2].plot(t, force[:, 1], label='Fy')
    axes[2].set_ylabel('force (N)')
    axes[2].set_xlabel('time (s)')
    axes[2].legend(loc='upper right', fontsize=8)
    axes[2].grid(True, alpha=0.3)
    k, c, amp = PRESETS[args.preset]
    fig.suptitle(f'pneubot demo session, {args.preset}: K = {k:g} N/m, C = {c:g} N·s/m, push ±{amp:g} N')
    fig.tight_layout()
    fig.savefig(os.path.join(out, 'demo.png'), dpi=110)
    with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as f:
        json.dump(summary, f, indent=2)
    return summary


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print('usage: python -m pneubot_session.cli demo|record|report|replay|recover|impedance|status|bench',
              file=sys.stderr)
        return 2
    cmd, rest = argv[0], argv[1:]
    if cmd == 'demo':
        return demo(rest)
    if cmd in MISSING:
        print(f'pneubot {cmd}: not built yet: {MISSING[cmd]} is still open', file=sys.stderr)
        return 2
    print(f'pneubot: unknown command {cmd!r}', file=sys.stderr)
    return 2


if __name__ == '__main__':
    sys.exit(main())
