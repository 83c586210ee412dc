"""Experiment 9: the recorded graph at 100 Hz beside two CPU hogs and ten tool invocations."""
from __future__ import annotations

import math
import os
import sys
import tempfile
import time

import numpy as np

from pneubot_bench.live_graph import LiveGraph, SimTiming, graph_nodes, stamp_ns
from pneubot_bench.results import Check, Experiment, Row, fmt

__all__ = ['LOAD_TOOLS', 'exp_load']


LOAD_TOOLS = 10              # tool invocations during the load test
LOAD_PERIOD_P99_MS = 12.0    # reported against this (a wall-clock figure)
_TOOL = """
import sys, rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
rclpy.init()
node = rclpy.create_node('pneubot_load_tool')
client = AsyncParameterClient(node, 'pneubot_admittance')
if not client.wait_for_services(timeout_sec=20.0):
    sys.exit('no parameter services within 20 s')
future = client.list_parameters([], 10)
rclpy.spin_until_future_complete(node, future, timeout_sec=20.0)
names = future.result().result.names if future.result() else []
future = client.set_parameters([Parameter('stiffness.y', Parameter.Type.DOUBLE, float(sys.argv[1]))])
rclpy.spin_until_future_complete(node, future, timeout_sec=20.0)
ok = future.result() is not None and future.result().results[0].successful
print(f'{len(names)} parameters listed; stiffness.y = {sys.argv[1]}: {"accepted" if ok else "refused"}')
sys.exit(0 if ok and names else 1)
"""


def exp_load(bench):
    """Experiment 9: the graph at 100 Hz with the recorder, beside two CPU hogs and ten tool invocations."""
    import shutil
    import subprocess

    from pneubot_session.bags import PER_SAMPLE_TOPICS, missing_samples, read_stamps
    exp = Experiment(9, 'Load: two CPU hogs and ten tools beside the recorded graph')
    secs = bench.load_s
    folder = tempfile.mkdtemp(prefix='pneubot-bench-load-')
    session = os.path.join(folder, 'session')
    tools, hogs = [], []
    try:
        with LiveGraph(bench, 'load-100hz', graph_nodes(bench, 100.0, lockstep=False,
                                                         recorder_dir=session)) as g:
            g.bring_up()
            missing = g.watcher.wait_for_recorder(PER_SAMPLE_TOPICS, 60.0)
            if missing:
                g.fail(f'the recorder is not recording every per-sample topic: {missing}')
            from sensor_msgs.msg import JointState
            first = []
            sub = g.node.create_subscription(JointState, 'joint_states',
                                             lambda m: first or first.append(stamp_ns(m.header.stamp)), 10)
            g.watcher.spin_until(lambda: bool(first), 5.0)
            g.node.destroy_subscription(sub)
            sim = SimTiming(g.node)
            sim.active = True
            n0 = len(g.safety)
            ok_at_start = g.safety_state == 1
            bench.say(f'  {secs:g} s: two busy loops (one per core), {LOAD_TOOLS} tool processes')
            hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
            t0 = time.monotonic()
            for i in range(LOAD_TOOLS):
                t_next = t0 + (i + 0.5) * secs / LOAD_TOOLS
                while time.monotonic() < t_next:
                    g.watcher.spin_for(0.1)
                k = 60.0 + 10.0 * i
                t_tool = time.monotonic()
                proc = subprocess.Popen([sys.executable, '-c', _TOOL, str(k)], stdout=subprocess.PIPE,
                                        stderr=subprocess.STDOUT, text=True)
                while proc.poll() is None:
                    g.watcher.spin_for(0.1)
                tools.append({'k': k, 'rc': proc.returncode, 'seconds': time.monotonic() - t_tool,
                              'output': (proc.stdout.read() or '').strip().splitlines()[-1:]})
            while time.monotonic() < t0 + secs:
                g.watcher.spin_for(0.1)
            for h in hogs:
                h.kill()
                h.wait()
            sim.active = False
            stops = [r for _, st, r, _ in g.safety[n0:] if st == 2]
            ok, text = g.watcher.trigger('recorder/stop', timeout_s=120.0)
        stamps = read_stamps(session, PER_SAMPLE_TOPICS)
        gone = missing_samples(stamps, first_ns=first[0] if first else None)
    finally:
        for h in hogs:
            if h.poll() is None:
                h.kill()
                h.wait()
        shutil.rmtree(folder, ignore_errors=True)
    timing = sim.stats(0.01)
    exp.data = {'seconds': secs, 'stops': stops, 'ok_at_start': ok_at_start, 'tools': tools,
                'missing_samples': {t: len(v) for t, v in gone.items()}, 'recorder_stop': text,
                'sim': {k: v for k, v in timing.items() if not k.endswith('_all_ms')},
                'samples_recorded': {t: len(v) for t, v in stamps.items()}}
    exp.rows.append(Row('protective stops during the load', str(len(stops)) + (
        f' ({"; ".join(sorted(set(stops)))})' if stops else '') + ('' if ok_at_start else '; not OK at its start'),
        '0', Check('protective stops under load', len(stops) + (0 if ok_at_start else 1), '<=', 0, '', kind='spec')))
    n_missing = sum(len(v) for v in gone.values())
    exp.rows.append(Row('samples missing from the bag, per-sample topics',
                        f'{n_missing}' + (f' ({", ".join(f"{t} {len(v)}" for t, v in gone.items())})' if gone else '')
                        + f'; {sum(len(v) for v in stamps.values())} messages on {len(stamps)} topics', '0',
                        Check('samples missing from the bag under load', n_missing, '<=', 0, '', kind='spec')))
    good = [t for t in tools if t['rc'] == 0]
    secs_t = [t['seconds'] for t in tools]
    exp.rows.append(Row('tool invocations (join, list parameters, set K) that succeeded; time p50 / max (s)',
                        f'{len(good)} of {len(tools)}; {fmt(float(np.median(secs_t)) if secs_t else math.nan)} / '
                        f'{fmt(max(secs_t) if secs_t else math.nan)}', f'{LOAD_TOOLS}',
                        Check('tool invocations that succeeded under load', len(good), '>=', LOAD_TOOLS, '',
                              kind='spec')))
    if timing.get('samples', 0) >= 10:
        per, rt = timing['period_ms'], timing['round_trip_ms']
        exp.rows.append(Row('sim loop period p50 / p99 / max (ms)',
                            f'{fmt(per["p50"])} / {fmt(per["p99"])} / {fmt(per["max"])}',
                            f'≤ {LOAD_PERIOD_P99_MS:g} (p99)',
                            Check('period p99 under load', per['p99'], '<=', LOAD_PERIOD_P99_MS, 'ms', timing=True)))
        exp.rows.append(Row('missed samples at the sim (skipped + command after the next sample) (%); round trip '
                            'p99 / max (ms)',
                            f'{fmt(timing["missed_pct"])} ({timing["skipped"]} + {timing["unanswered"]}); '
                            f'{fmt(rt["p99"])} / {fmt(rt["max"])}'))
    exp.notes.append(f'The graph of experiment 6 at 100 Hz plus the recorder (SCHED_FIFO 20, below the control '
                     f'processes), {secs:g} s with two '
                     'Python busy loops (normal priority, one per core) and, spread over the window, ten new rclpy '
                     'processes that each join the graph, list the admittance node\'s parameters and set '
                     'stiffness.y (60 to 150 N/m), one after the other. The bag is read back after recorder/stop: '
                     'every sample any per-sample topic holds must be on every other from its first recorded one '
                     '(from the first joint state after the recorder matched every publisher).')
    return exp
