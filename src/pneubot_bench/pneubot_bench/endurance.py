"""Experiment 8: recorded lockstep sessions (full run only) and the protective stop after kill -9."""
from __future__ import annotations

import math
import os
import tempfile
import time

from pneubot_bench.live_graph import STOP_SPEC_MS, LiveGraph, graph_nodes, stamp_ns, timing_run
from pneubot_bench.results import Check, Experiment, Row, fmt

__all__ = ['exp_endurance']


def _read_back(session_dir):
    """Messages per topic in the session's complete splits, read message by message (rosbags)."""
    from rosbags.rosbag2 import Reader

    from pneubot_session.sessionmeta import split_dirs
    counts = {}
    for d in split_dirs(session_dir, complete_only=True):
        with Reader(d) as r:
            for conn, _, _ in r.messages():
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
    return counts


def _endurance_run(bench, rate_hz, sim_s):
    import shutil

    import yaml
    from sensor_msgs.msg import JointState
    folder = tempfile.mkdtemp(prefix=f'pneubot-bench-session-{rate_hz:g}hz-')
    session = os.path.join(folder, 'session')
    res = {'rate_hz': rate_hz, 'sim_s_target': sim_s}
    try:
        with LiveGraph(bench, f'endurance-{rate_hz:g}hz',
                       graph_nodes(bench, rate_hz, lockstep=True, recorder_dir=session)) as g:
            g.bring_up()
            stamps = []
            g.node.create_subscription(JointState, 'joint_states',
                                       lambda m: stamps.append(stamp_ns(m.header.stamp) * 1e-9), 200)
            g.watcher.spin_until(lambda: bool(stamps), 10.0)
            s0, w0 = (stamps[0] if stamps else 0.0), time.monotonic()
            wall_limit = max(60.0, 20.0 * sim_s)
            next_say = w0 + 30.0
            while stamps and stamps[-1] - s0 < sim_s and time.monotonic() - w0 < wall_limit:
                g.watcher.spin_for(0.5)
                if time.monotonic() >= next_say:
                    next_say += 30.0
                    bench.say(f'    {rate_hz:g} Hz session: {stamps[-1] - s0:.0f} of {sim_s:g} s simulated')
                gone = g.launch.dead()
                if gone:
                    g.fail(f'{gone[0][0]} exited with code {gone[0][1]} during the session')
            res['sim_s'] = (stamps[-1] - s0) if stamps else 0.0
            res['wall_s'] = time.monotonic() - w0
            res['rtf'] = res['sim_s'] / res['wall_s']
            ok, text = g.watcher.trigger('recorder/stop', timeout_s=120.0)
            res['recorder_stop'] = text
            res['safety_events'] = [{'state': s, 'reason': r} for _, s, r, _ in g.safety]
        meta = yaml.safe_load(open(os.path.join(session, 'session.yaml'), encoding='utf-8'))['pneubot_session']
        read = _read_back(session)
        topics = {}
        for t, v in sorted(meta.get('topics', {}).items()):
            topics[t] = {'received': int(v['received']), 'written': int(v['written']), 'read': int(read.get(t, 0))}
        for t, n in read.items():
            topics.setdefault(t, {'received': 0, 'written': 0, 'read': n})
        res['topics'] = topics
        res['mismatched'] = [t for t, v in topics.items() if not v['received'] == v['written'] == v['read']]
        res['messages'] = sum(v['read'] for v in topics.values())
        res['lost'] = int(meta.get('lost', 0))
        res['closed_cleanly'] = bool(meta.get('closed_cleanly', False))
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return res


def exp_endurance(bench):
    """Experiment 8: recorded lockstep sessions at 100 and 250 Hz (full run only), and the stop latency."""
    exp = Experiment(8, 'Endurance: recorded lockstep sessions, protective stop')
    sessions = {}
    trials = bench.shared.get('stop_trials')
    if bench.quick and trials is None:
        exp.skipped = 'full run only (the quick run reports the stop latency when experiment 6 ran)'
        return exp
    for rate in (() if bench.quick else (100.0, 250.0)):
        bench.say(f'  recorded lockstep session at {rate:g} Hz, {bench.endurance_s:g} s simulated')
        sessions[rate] = _endurance_run(bench, rate, bench.endurance_s)
    if trials is None:
        bench.say('  protective-stop trials on a realtime graph at 100 Hz')
        s = timing_run(bench, 100.0, 2.0, stop_trials=bench.stop_trials)
        trials = s.get('stop_trials', [])
    exp.data = {'sessions': {f'{r:g}hz': s for r, s in sessions.items()}, 'stop_trials': trials,
                'session_sim_s': bench.endurance_s}
    for rate, s in sessions.items():
        tag = f'{rate:g} Hz'
        exp.rows.append(Row(f'{tag} session: simulated / wall (s), real-time factor',
                            f'{fmt(s.get("sim_s"))} / {fmt(s.get("wall_s"))}, {fmt(s.get("rtf"))}',
                            '600 s (endurance spec)'))
        exp.rows.append(Row(f'{tag} session: messages read back, topics with received ≠ written ≠ read',
                            f'{s.get("messages", 0)}, {len(s.get("mismatched", []))} of {len(s.get("topics", {}))}',
                            'must be equal',
                            Check(f'topics whose counts differ, {tag} session', len(s.get('mismatched', [1])), '<=', 0,
                                  '', kind='spec')))
        lines = ['| topic | received | written | read back |', '|---|---|---|---|']
        lines += [f'| {t} | {v["received"]} | {v["written"]} | {v["read"]} |' for t, v in s.get('topics', {}).items()]
        exp.details.append(f'{tag} session ({fmt(s.get("sim_s"))} s simulated, closed cleanly '
                           f'{s.get("closed_cleanly")}, lost {s.get("lost")}):\n\n' + '\n'.join(lines))
    worst = max((t['arrival_ms'] for t in trials), default=math.nan)
    if any(not math.isfinite(t['arrival_ms']) for t in trials):
        worst = math.nan
    exp.rows.append(Row(f'protective stop after kill -9 of the servo, {len(trials)} trial(s), worst (ms)',
                        f'{fmt(worst)} (latched {", ".join(fmt(t["latched_ms"]) for t in trials)})',
                        f'≤ {STOP_SPEC_MS:g}',
                        Check('protective-stop latency after kill -9 of the servo (worst)', worst, '<=',
                              STOP_SPEC_MS, 'ms', kind='spec', timing=True)))
    if bench.quick:
        exp.notes.append('Quick run: the recorded sessions are left out; the stop latency comes from experiment 6\'s '
                         'realtime graph.')
    else:
        exp.notes.append(f'The endurance spec asks for 10-minute sessions at 100 and 250 Hz inside a 10-minute '
                         f'benchmark: the two cannot both hold. The full run records {bench.endurance_s:g} s of '
                         f'simulated time per rate (--endurance-s 600 runs the 10-minute sessions, far over the '
                         f'budget).')
    exp.notes.append('Sessions: sim (lockstep), servo, admittance, trajectory, recorder (use_sim_time), the recorder '
                     'stopped through /recorder/stop; counts: received and written from its session.yaml, read back '
                     'message by message from the complete splits with rosbags.')
    exp.notes.append('Stop latency: realtime graph at 100 Hz; wall time from os.kill(servo, SIGKILL) to the '
                     'PROTECTIVE_STOP arriving on /safety/status in the bench process ("latched" = its stamp, the '
                     'sim\'s clock when it latched). It is the command timeout (timeouts.command = 50 ms) plus '
                     'detection and delivery; the valves then ramp to the safe state within limits.stop_time.')
    return exp
