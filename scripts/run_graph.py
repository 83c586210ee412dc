#!/usr/bin/env python3
"""Run the pneubot graph: start the nodes, wait until all joined and commands flow, reset once.

    ./pneubot up                    simulator, servo, admittance, trajectory
    ./pneubot up --hardware         the driver in place of the simulator
    ./pneubot up --record           also the recorder
    ./pneubot up --assist           also pneubot_assist, enabled (assistance as needed)
    ./pneubot up --console          also the therapist's browser console (127.0.0.1:8080)
    ./pneubot up --foxglove         the console with --foxglove: every topic live in Foxglove (127.0.0.1:8765)
    ./pneubot up --nodes sim,servo  a chosen set
    ./pneubot up --lockstep         the simulator in lockstep, every node on /clock
    ./pneubot up --namespace left   the whole graph under /left (several robots, one network)
    ./pneubot up --force-calibration FILE   the admittance applies it, the recorder names it in session.yaml
    ./pneubot up --no-rt            the control processes at normal priority (no SCHED_FIFO)

Runs until Ctrl-C or SIGTERM, then stops every node within 2 s. Reports the name
and exit code of any node that dies; the others keep running (docs/design.md).

The control processes (sim or driver, servo, admittance) run at SCHED_FIFO priority
(pneubot_common.realtime) unless --no-rt; the safety latch is reset once every node
joined and the chain sample -> demand -> command has been on time for 1 s.
"""
import argparse
import os
import signal
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

# name -> (runner script, node name in the graph)
NODES = {
    'sim': ('run_sim.py', 'pneubot_sim'),
    'driver': ('run_driver.py', 'pneubot_driver'),
    'servo': ('run_servo.py', 'pneubot_servo'),
    'admittance': ('run_admittance.py', 'pneubot_admittance'),
    'trajectory': ('run_trajectory.py', 'pneubot_trajectory'),
    'recorder': ('run_recorder.py', 'pneubot_recorder'),
    'assist': ('run_assist.py', 'pneubot_assist'),
    'console': ('run_console.py', 'pneubot_console'),
}
DEFAULT = ['sim', 'servo', 'admittance', 'trajectory']
HERE = os.path.dirname(os.path.abspath(__file__))


def parse(argv):
    p = argparse.ArgumentParser(prog='pneubot up', description=__doc__.split('\n')[0])
    p.add_argument('--hardware', action='store_true', help='the driver in place of the simulator')
    p.add_argument('--record', action='store_true', help='also run the recorder')
    p.add_argument('--assist', action='store_true',
                   help='also run pneubot_assist with enabled:=true (K adapted once per movement)')
    p.add_argument('--console', action='store_true',
                   help="also run the therapist's browser console (options: --node-args 'console=--port 8090')")
    p.add_argument('--foxglove', action='store_true',
                   help='the console (implies --console) also serves Foxglove on 127.0.0.1:8765 (console --foxglove)')
    p.add_argument('--nodes', help='comma-separated subset of: ' + ', '.join(NODES))
    p.add_argument('--lockstep', action='store_true', help='simulator in lockstep (use_sim_time)')
    p.add_argument('--force-calibration', metavar='FILE',
                   help='force calibration in use (./pneubot calibrate force --loads): to the admittance '
                        'and the recorder (session.yaml names it)')
    p.add_argument('--no-reset', action='store_true', help='leave the safety latch as it starts')
    p.add_argument('--join-timeout', type=float, default=20.0, help='s to wait for every node')
    p.add_argument('--duration', type=float, default=0.0, help='stop after this many s (0: run on)')
    p.add_argument('--node-args', action='append', default=[], metavar='NAME=ARGS',
                   help='extra arguments for one node, e.g. "servo=--ros-args -p controller:=pid"')
    p.add_argument('--namespace', default='', help='put the whole graph under this namespace')
    p.add_argument('--no-rt', action='store_true',
                   help='control processes at normal priority (default: SCHED_FIFO where allowed)')
    p.add_argument('--executor', choices=('events', 'default'), default=None,
                   help='rclpy executor of every node (default: events)')
    p.add_argument('--on-time-timeout', type=float, default=30.0,
                   help='s to wait for the chain to be on time for 1 s before the reset')
    return p.parse_args(argv)


def choose(args):
    if args.nodes:
        names = [n.strip() for n in args.nodes.split(',') if n.strip()]
        unknown = [n for n in names if n not in NODES]
        if unknown:
            raise SystemExit(f'pneubot up: unknown node {unknown[0]!r}; known: {", ".join(NODES)}')
    else:
        names = list(DEFAULT)
        if args.hardware:
            names[0] = 'driver'
        if args.record:
            names.append('recorder')
        if args.assist:
            names.append('assist')
        if args.console or args.foxglove:
            names.append('console')
    missing = [n for n in names if not os.path.isfile(os.path.join(HERE, NODES[n][0]))]
    if missing:
        raise SystemExit(f'pneubot up: the {", ".join(missing)} node(s) are not built yet '
                         f'(no scripts/{NODES[missing[0]][0]}); see the open issues')
    return names


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    names = choose(args)
    extra = {}
    for item in args.node_args:
        key, _, rest = item.partition('=')
        if key not in NODES:
            raise SystemExit(f'pneubot up: --node-args names unknown node {key!r}')
        extra[key] = rest.split()

    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from pneubot_msgs.msg import ValveCommand
    from pneubot_session.graph import GraphWatcher
    from pneubot_session.launcher import Launcher, namespace_args, normalise_namespace, runner_command
    try:
        namespace = normalise_namespace(args.namespace)
    except ValueError as exc:
        raise SystemExit(f'pneubot up: --namespace: {exc}') from None

    stop = {'flag': False}

    def on_signal(signum, _frame):
        stop['flag'] = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)

    rc = 0
    with Launcher(realtime=not args.no_rt, executor=args.executor) as launch:
        for n in names:
            node_args = namespace_args(namespace) + list(extra.get(n, []))
            if n == 'driver':
                # The lifecycle driver configures and activates itself once started (autostart);
                # until active it writes only the safe state to the valves.
                node_args = ['--ros-args', '-p', 'autostart:=true'] + node_args
            if n in ('admittance', 'recorder') and args.force_calibration:
                node_args = ['--ros-args', '-p',
                             f'force_calibration_file:={os.path.abspath(args.force_calibration)}'] + node_args
            if n == 'assist' and args.assist:
                node_args = ['--ros-args', '-p', 'enabled:=true'] + node_args
            if args.lockstep:
                node_args = ['--ros-args', '-p', 'use_sim_time:=true'] + node_args
                if n == 'sim':
                    node_args += ['-p', 'clock_mode:=lockstep']
            if n == 'console' and args.foxglove:
                node_args = ['--foxglove'] + node_args      # a console option, before any --ros-args
            launch.start(NODES[n][1], runner_command(NODES[n][0], *node_args))
        # Our own SIGINT/SIGTERM handler stops the children; rclpy must not shut down under us.
        rclpy.init(args=['--ros-args', '--disable-rosout-logs'],
                   signal_handler_options=SignalHandlerOptions.NO)
        watcher = GraphWatcher('pneubot_up', namespace=namespace)
        try:
            want = [NODES[n][1] for n in names]
            missing = watcher.wait_for_nodes(want, args.join_timeout,
                                             alive=lambda: [d for d in launch.dead()])
            if missing or stop['flag']:
                print(f'pneubot up: {", ".join(sorted(missing)) or "nothing"} did not join within '
                      f'{args.join_timeout:.0f} s', file=sys.stderr)
                rc = 1
            else:
                print(f'pneubot up: all {len(want)} nodes joined: {", ".join(want)}', flush=True)
                plant = 'sim' in names or 'driver' in names
                if plant and not args.no_reset and 'servo' in names:
                    cmd = watcher.wait_for_message(ValveCommand, 'valve_command', 10.0)
                    on_time, why = (False, 'no valve command within 10 s') if cmd is None else \
                        watcher.wait_chain_on_time(1.0, args.on_time_timeout)
                    if not on_time:
                        print(f'pneubot up: {why}; not resetting the safety latch', file=sys.stderr)
                        rc = 1
                    else:
                        print(f'pneubot up: chain {why}', flush=True)
                        if 'admittance' in names:
                            # Tare on the still, latched arm first: an untared sensor bias would
                            # make the impedance filter creep (1 N is 20 mm at K = 50 N/m).
                            watcher.spin_for(0.8)
                            ok, msg = watcher.trigger('admittance/tare')
                            print(f'pneubot up: /admittance/tare -> {"OK" if ok else "refused"}: {msg}',
                                  flush=True)
                        ok, msg = watcher.trigger('safety/reset')
                        print(f'pneubot up: /safety/reset -> {"OK" if ok else "refused"}: {msg}',
                              flush=True)
                t_end = time.monotonic() + args.duration if args.duration > 0 else None
                while not stop['flag'] and (t_end is None or time.monotonic() < t_end):
                    for name, code in launch.dead():
                        print(f'pneubot up: {name} exited with code {code}', file=sys.stderr,
                              flush=True)
                        rc = 1
                    watcher.spin_for(0.2)
        finally:
            watcher.close()
            rclpy.try_shutdown()
            t0 = time.monotonic()
            # The recorder and the console first: a recording ends with the session, not the shutdown.
            codes = launch.stop_all(grace_s=1.5, first=('pneubot_recorder', 'pneubot_console'),
                                   first_grace_s=5.0)
            print(f'pneubot up: stopped {len(codes)} node(s) in {time.monotonic() - t0:.2f} s',
                  flush=True)
    return rc


if __name__ == '__main__':
    sys.exit(main())
