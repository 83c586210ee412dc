"""Nothing recorded is lost (docs/faults.md): a 2-minute lockstep session in full; kill -9 of the recorder.

- A 2-minute session (120 s of simulated time at 100 Hz, lockstep: sim + servo + admittance +
  trajectory playing extend_retract, the simulated patient pushing in a circle) recorded in
  splits of 30 s.  Per topic, messages received = written (session.yaml) = read back from the
  bags; the splits read back as one session (rosbags AnyReader over all of them); and every
  per-sample topic holds every sample from its first recorded one to the end, no stamp
  missing or repeated across the split boundaries.
- kill -9 of the recorder in the middle of a lockstep session (splits of 2 s): every completed
  split opens and reads; the last, open one needs recovery and recover() rebuilds it; the
  session then reads back as one, contiguous up to the last flushed chunk.
"""
import signal
import time

import numpy as np
import yaml

from pneubot_msgs.msg import SafetyStatus
from faults_helpers import DT, FaultGraph, stamp_s

SESSION_S = 120.0
PER_SAMPLE = ('/joint_states', '/ft_sensor/wrench', '/sim/ground_truth', '/valve_state', '/valve_command',
              '/joint_demand', '/servo/state', '/admittance/state')


def _read(out_dir, complete_only=True):
    """{topic: [stamp_ns of each message]} over all splits read as one, and the split list."""
    from rosbags.highlevel import AnyReader
    from pneubot_session.sessionmeta import split_dirs
    dirs = split_dirs(out_dir, complete_only=complete_only)
    stamps, counts = {}, {}
    with AnyReader(dirs) as r:
        for conn, _, raw in r.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic in PER_SAMPLE:
                msg = r.deserialize(raw, conn.msgtype)
                stamps.setdefault(conn.topic, []).append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
    return stamps, counts, dirs


def _gaps(stamps, where=False):
    """(missing samples, repeated samples) in a sorted run of 10 ms stamps (and where, s)."""
    st = np.array(sorted(stamps), dtype=np.int64)
    d = np.diff(st)
    step = int(DT * 1e9)
    out = (int(np.sum(np.maximum(0, d // step - 1))), int(np.sum(d == 0)))
    if where:
        return out, [round(float(st[i]) / 1e9, 2) for i in np.nonzero(d > step)[0]]
    return out


def _lockstep_graph(launcher, ros_context, out_dir, split_s, name):
    g = FaultGraph(launcher, ros_context, name=name)
    from sensor_msgs.msg import JointState
    g.stamps_seen = {'/joint_demand': []}
    g.w.node.create_subscription(JointState, 'joint_demand', lambda m: g.stamps_seen['/joint_demand'].append(
        m.header.stamp.sec * 10**9 + m.header.stamp.nanosec), 100)
    g.start('recorder', f'out_dir:={out_dir}', f'split_s:={split_s}', 'discovery_period_s:=0.1',
            'flush_s:=0.2', 'use_sim_time:=true', 'patient_id:=P0009', 'preset:=test1')
    g.wait_joined(['recorder'])
    g.start_graph(names=('sim', 'servo', 'admittance', 'trajectory'), lockstep=True,
                  sim_params=['patient.kind:=circle', 'patient.start_s:=2.0'],
                  node_params={'servo': ['controller:=pid']})

    # Subscribed is not yet matched: on a loaded machine a publisher can take seconds to match
    # the recorder's subscription, and what it sends before that is not the recorder's to lose.
    missing = g.w.wait_for_recorder(PER_SAMPLE, 30.0)
    assert missing is None, missing
    g.spin_for(0.2)
    # This process's own subscription can match the sim later than the recorder's did (seen once).
    g.wait(lambda: len(g.joints) > 0, 30.0, 'a /joint_states sample at this test')
    g.t_recorded = stamp_s(g.joints[-1].header.stamp)   # from here on every sample must be in the bag
    return g


def test_a_two_minute_lockstep_session_is_recorded_in_full(launcher, ros_context, tmp_path):
    out = tmp_path / 'session'
    g = _lockstep_graph(launcher, ros_context, out, 30.0, 'fault_record_watcher')
    t_wall = time.monotonic()
    try:
        g.reset_to_ok()
        ok, msg = g.therapy_start()
        assert ok, msg
        t_start = stamp_s(g.joints[-1].header.stamp)
        g.wait(lambda: stamp_s(g.joints[-1].header.stamp) >= t_start + SESSION_S, 8 * SESSION_S,
               f'{SESSION_S:g} s of simulated time')
        sim_end = stamp_s(g.joints[-1].header.stamp)
        stops = [s for s in g.status if s[1] == SafetyStatus.PROTECTIVE_STOP]
        for name in ('trajectory', 'admittance', 'servo', 'sim'):      # the graph first ...
            g.launcher.stop(name, grace_s=3.0)
        g.spin_for(0.5)
        assert g.launcher.stop('recorder', grace_s=15.0) == 0          # ... then the recorder, cleanly
    finally:
        g.close()
    wall = time.monotonic() - t_wall
    meta = yaml.safe_load((out / 'session.yaml').read_text())['pneubot_session']
    stamps, counts, dirs = _read(out)
    written = {t: v['written'] for t, v in meta['topics'].items()}
    mismatch = {t: (v['received'], v['written'], counts.get(t, 0)) for t, v in meta['topics'].items()
                if not v['received'] == v['written'] == counts.get(t, 0)}
    gaps = {t: _gaps(stamps[t]) for t in PER_SAMPLE}
    where = {t: _gaps(stamps[t], where=True)[1][:10] for t in PER_SAMPLE if gaps[t] != (0, 0)}
    # What an independent subscriber (this test) received that the bag does not hold.
    key = lambda m: m.header.stamp.sec * 10**9 + m.header.stamp.nanosec  # noqa: E731
    seen = {'/joint_states': {key(m) for m in g.joints}, '/sim/ground_truth': {key(m) for m in g.truth},
            '/valve_state': {key(m) for m in g.valve}, '/valve_command': {key(m) for _, m in g.commands},
            '/joint_demand': set(g.stamps_seen['/joint_demand'])}
    not_in_bag = {t: len({x for x in v if min(stamps[t]) <= x <= max(stamps[t])} - set(stamps[t]))
                  for t, v in seen.items()}
    spans = {t: (min(s) / 1e9, max(s) / 1e9) for t, s in stamps.items()}
    n_js = counts['/joint_states']
    print(f'{SESSION_S:g} s lockstep session ({sim_end:.2f} s of sim time, {wall:.0f} s of wall time): '
          f'{len(dirs)} splits, {sum(written.values())} messages on {len(written)} topics, lost '
          f'{meta["lost"]}; /joint_states {n_js} from {spans["/joint_states"][0]:.2f} to '
          f'{spans["/joint_states"][1]:.2f} s; received = written = read back on every topic: '
          f'{not mismatch} {mismatch}; missing/repeated samples per topic: {gaps} (at {where}); received by '
          f'this test but not in the bag: {not_in_bag}; stops {stops}')
    assert meta['closed_cleanly'] and meta['lost'] == 0
    assert not mismatch
    assert len(dirs) >= 4                                            # 120 s in splits of 30 s, read as one
    assert not any(not_in_bag.values()), not_in_bag
    # No sample repeated anywhere. A run of missing admittance samples right after the start is
    # a known gap (docs/faults.md, "Found and left": in lockstep the servo answers a demand that
    # does not come within lockstep_wait_s with the newest one, so a slow admittance node can fall
    # behind at start-up); after the first two seconds of the session nothing may be missing.
    assert all(g[1] == 0 for g in gaps.values()), gaps
    t_start = spans['/joint_states'][0]
    late_gaps = {t: _gaps([x for x in stamps[t] if x / 1e9 >= t_start + 2.0]) for t in PER_SAMPLE}
    assert all(g == (0, 0) for g in late_gaps.values()), (late_gaps, where)
    assert spans['/joint_states'][1] >= sim_end - 0.05                # recorded to the end
    assert n_js >= SESSION_S / DT                                     # every sample of the 2 minutes
    # Recorded from the moment the recorder said it had matched every publisher, or from the
    # publisher's first message after it: in lockstep the admittance can start publishing its
    # /joint_demand (and /admittance/state) a few hundred ms later (docs/faults.md, start-up gap).
    # This test's own subscription says when that first message was.
    first = {t: min((x for x in v if x / 1e9 >= g.t_recorded), default=None) for t, v in seen.items()}
    start = {t: max(g.t_recorded, first[t] / 1e9 if first.get(t) else g.t_recorded) for t in seen}
    start['/ft_sensor/wrench'] = start['/joint_states']           # published with each sample
    start['/servo/state'] = start['/valve_command']               # published with each command
    start['/admittance/state'] = max(start['/joint_demand'], g.t_recorded)
    for topic in PER_SAMPLE:
        assert spans[topic][0] <= start[topic] + 0.05, (topic, spans[topic], start[topic], g.t_recorded)


def test_kill_9_of_the_recorder_leaves_readable_splits_and_a_recoverable_last(launcher, ros_context, tmp_path):
    from rosbags.rosbag2 import Reader
    from pneubot_session.recover import needs_recovery, recover
    from pneubot_session.sessionmeta import split_dirs
    out = tmp_path / 'session'
    g = _lockstep_graph(launcher, ros_context, out, 2.0, 'fault_record_kill_watcher')
    try:
        g.reset_to_ok()
        t0, wall0 = stamp_s(g.joints[-1].header.stamp), time.monotonic()
        g.wait(lambda: stamp_s(g.joints[-1].header.stamp) >= t0 + 9.0, 120.0, '9 s of simulated time')
        t_kill = stamp_s(g.joints[-1].header.stamp)
        rate = (t_kill - t0) / (time.monotonic() - wall0)      # simulated s per wall s in lockstep
        recorder_out = g.launcher.output('recorder')[-15:]
        g.launcher.kill('recorder', signal.SIGKILL)
        g.launcher.children['recorder'].proc.wait(timeout=5.0)
        g.spin_for(1.0)
        # the control loop does not care
        assert g.state == SafetyStatus.OK, (g.status[-3:], {n: g.launcher.output(n)[-6:] for n in g.launcher.children})
    finally:
        g.close()
    dirs = split_dirs(out)
    complete = split_dirs(out, complete_only=True)
    open_ones = [d for d in dirs if needs_recovery(d)]
    per_split = []
    for d in complete:                                      # every completed split opens and reads
        with Reader(d) as r:
            per_split.append(sum(1 for _ in r.messages()))
    (result,) = recover(out)
    stamps, counts, all_dirs = _read(out)
    js = np.array(sorted(stamps['/joint_states'])) / 1e9
    missing, repeated = _gaps(stamps['/joint_states'])
    print(f'kill -9 of the recorder at {t_kill:.2f} s sim time: {len(complete)} complete splits '
          f'({per_split} messages), {len(open_ones)} open; {result.summary()}; read back as one: '
          f'/joint_states {len(js)} samples {js[0]:.2f}..{js[-1]:.2f} s, missing {missing}, repeated {repeated}; '
          f'lockstep at {rate:.1f} x real time: the lost tail is {(t_kill - js[-1]) / rate:.2f} s of wall time')
    assert len(complete) >= 3 and all(n > 0 for n in per_split)
    assert open_ones == [dirs[-1]] and result.path == dirs[-1]
    # The open split holds what was flushed before the kill: it is empty only when the kill came
    # before its first flush (0.26 s of wall time after the split began, once in a clean-clone run),
    # and then everything since the last complete split is the lost tail bounded below.
    assert result.message_count > 0 or (t_kill - js[-1]) / rate <= 0.75, (result.summary(), t_kill, js[-1])
    assert len(all_dirs) == len(dirs)
    assert (missing, repeated) == (0, 0)
    # Lost at most the unflushed tail: the writer flushes every flush_s = 0.2 s of wall time, which in
    # lockstep is more than 0.2 s of simulated time when the graph runs faster than real time. A kill
    # within a second of a split's start has lost up to 0.67 s (2 of 15 runs; docs/faults.md, "Found
    # and left"): the bound is that, not flush_s.
    assert (t_kill - js[-1]) / rate <= 0.75, (t_kill, js[-1], rate, recorder_out)
