"""The live graph for experiments 6-9: the real nodes as child processes, watched from the bench.

:class:`LiveGraph` starts the nodes through :class:`pneubot_session.launcher.Launcher`;
:func:`graph_nodes` gives their command lines (and, off 100 Hz, a params file with the models
at that rate); :class:`StampLog` and :class:`SimTiming` collect what the timing figures of
:mod:`pneubot_bench.signals` are computed from; :func:`timing_run` runs one realtime graph.
"""
from __future__ import annotations

import math
import os
import tempfile
import time

import numpy as np

from pneubot_bench.results import fmt
from pneubot_bench.signals import loop_stats, sim_loop_stats, split_loop_stats

__all__ = ['STOP_SPEC_MS', 'stamp_ns', 'LiveGraph', 'RelayPair', 'relay_domain', 'process_cpu_seconds',
           'identify_at', 'graph_params_file',
           'graph_nodes', 'StampLog', 'SimTiming', 'kill_trials', 'timing_run']


STOP_SPEC_MS = 100.0        # docs/design.md, "Safety": stop within limits.stop_time = 100 ms


def stamp_ns(stamp):
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class LiveGraph:
    """The real nodes as child processes, and a watcher node in the bench process.

    ``nodes`` maps node name -> argv. Every child and the watcher run in the bench's
    ROS domain (``ROS_DOMAIN_ID`` of the bench process, set by :func:`pneubot_bench.cli.main`).
    """

    def __init__(self, bench, label, nodes, realtime=True, executor=None, env=None):
        self.bench = bench
        self.env = dict(env or {})   # added to every node's environment
        self.label = label
        self.nodes = dict(nodes)
        self.realtime = realtime    # the control processes at SCHED_FIFO (docs/design.md, "Runtime")
        self.executor = executor    # None: the nodes' default (events); 'default': rclpy's SingleThreadedExecutor
        self.safety = []            # (arrival wall s, state, reason, stamp s)
        self.notes = []

    def __enter__(self):
        import rclpy
        from rclpy.context import Context

        from pneubot_msgs.msg import SafetyStatus
        from pneubot_session.graph import LATCHED, GraphWatcher
        from pneubot_session.launcher import Launcher
        self.log = open(os.path.join(self.bench.logs_dir, f'{self.label}.log'), 'w', encoding='utf-8')
        self.launch = Launcher(prefix_output=True, out=self.log, realtime=self.realtime, executor=self.executor)
        for name, argv in self.nodes.items():
            self.launch.start(name, argv, env=self.env)
        self.context = Context()
        rclpy.init(context=self.context, args=['--ros-args', '--disable-rosout-logs'])
        self.watcher = GraphWatcher('bench_watcher', context=self.context)
        self.node = self.watcher.node
        self.node.create_subscription(SafetyStatus, 'safety/status', self._on_safety, LATCHED)
        return self

    def __exit__(self, *exc):
        import rclpy
        try:
            self.watcher.close()
        finally:
            rclpy.try_shutdown(context=self.context)
            self.launch.stop_all(grace_s=3.0)
            self.log.close()
        return False

    def _on_safety(self, msg):
        self.safety.append((time.time(), int(msg.state), msg.reason, stamp_ns(msg.header.stamp) * 1e-9))

    @property
    def safety_state(self):
        return self.safety[-1][1] if self.safety else None

    def fail(self, text):
        raise RuntimeError(f'{self.label}: {text} (node output: {self.log.name})')

    def bring_up(self, therapy=True, join_timeout_s=90.0):
        """Wait until every node joined and commands flow, reset the latch, start the therapy."""
        from pneubot_msgs.msg import ValveCommand
        dead = []
        missing = self.watcher.wait_for_nodes(set(self.nodes), join_timeout_s,
                                              alive=lambda: dead.extend(self.launch.dead()) or dead)
        if missing:
            self.fail(f'{", ".join(sorted(missing))} did not join within {join_timeout_s:g} s'
                      + (f'; exited: {dead}' if dead else ''))
        if self.watcher.wait_for_message(ValveCommand, 'valve_command', 30.0) is None:
            self.fail('no valve command within 30 s')
        on_time, why = self.watcher.wait_chain_on_time(1.0, 60.0)
        if not on_time:
            self.notes.append(f'reset without the chain on time for 1 s: {why}')
        self.reset()
        if therapy:
            msg = ''
            for _ in range(10):        # the trajectory node needs a joint state first, and an OK latch
                if not self.stay_ok(hold_s=0.5):
                    continue
                ok, msg = self.watcher.trigger('therapy/start')
                if ok:
                    break
                self.watcher.spin_for(0.5)
            else:
                self.notes.append(f'therapy/start refused: {msg}; the reference held still')
        return self

    def reset(self, attempts=8):
        """Call /safety/reset until the latch reads OK (a refused reset is retried)."""
        from pneubot_msgs.msg import SafetyStatus
        msg = ''
        for _ in range(attempts):
            ok, msg = self.watcher.trigger('safety/reset', timeout_s=10.0)
            if ok and self.watcher.spin_until(lambda: self.safety_state == SafetyStatus.OK, 3.0):
                return
            self.watcher.spin_for(0.5)
        self.fail(f'/safety/reset did not reach OK: {msg}')

    def stay_ok(self, hold_s=1.5, attempts=5):
        """Reset as needed until the latch stays OK for ``hold_s``; False (and a note) if it never does."""
        from pneubot_msgs.msg import SafetyStatus
        for _ in range(attempts):
            if self.safety_state != SafetyStatus.OK:
                try:
                    self.reset(attempts=2)
                except RuntimeError:
                    continue
            n = len(self.safety)
            self.watcher.spin_for(hold_s)
            if self.safety_state == SafetyStatus.OK and len(self.safety) == n:
                return True
        reason = self.safety[-1][2] if self.safety else 'no /safety/status'
        self.notes.append(f'the safety latch did not stay OK for {hold_s:g} s: {reason}')
        return False

    def thread_cpu_seconds(self):
        """CPU seconds so far of each child's main thread (the one that spins) and of its other
        threads together (the middleware's), by node name: ``{'main': s, 'others': s}``; a child
        that is gone is left out."""
        out = {}
        for name, child in self.launch.children.items():
            split = process_cpu_seconds(child.pid, threads=True)
            if split is not None:
                out[name] = {'main': split[0], 'others': split[1]}
        return out

    def cpu_seconds(self):
        """CPU seconds so far of each child process (NaN for one that is gone) and of this one, by name."""
        out = {}
        for name, child in self.launch.children.items():
            total = process_cpu_seconds(child.pid)
            out[name] = math.nan if total is None else total
        out['bench (this process)'] = process_cpu_seconds(os.getpid())
        return out


def process_cpu_seconds(pid, threads=False):
    """CPU seconds (user + system) process ``pid`` has used so far; None once it is gone.

    ``threads``: ``(main thread's, the other threads' together)`` instead of the total.
    """
    import psutil
    try:
        proc = psutil.Process(pid)
        if not threads:
            times = proc.cpu_times()
            return times.user + times.system
        per_thread = proc.threads()
    except psutil.Error:
        return None
    main = sum(t.user_time + t.system_time for t in per_thread if t.id == pid)
    return main, sum(t.user_time + t.system_time for t in per_thread) - main


def relay_domain(bench):
    """The relay pair's ROS domain: the bench's + 1 (- 1 from the last valid id, 232)."""
    return bench.domain_id + 1 if bench.domain_id < 232 else bench.domain_id - 1


class RelayPair:
    """The yardstick of experiment 6: a bare rclpy JointState relay pair at 100 Hz (pneubot_session.relay).

    Two child processes (publisher, subscriber) at normal priority on the default executor, on
    ROS domain ``domain_id`` (not the graph's: the two never see each other).
    :meth:`cpu_seconds` is their CPU so far, so a window can be timed against the graph's own.
    """

    def __init__(self, bench, domain_id, label='relay'):
        self.bench = bench
        self.domain_id = int(domain_id)
        self.label = label

    def __enter__(self):
        import sys

        from pneubot_session.launcher import Launcher
        self.log = open(os.path.join(self.bench.logs_dir, f'{self.label}.log'), 'w', encoding='utf-8')
        self.launch = Launcher(prefix_output=True, out=self.log, realtime=False)
        env = {'ROS_DOMAIN_ID': str(self.domain_id)}
        try:
            self.procs = [self.launch.start(f'relay_{r}', [sys.executable, '-m', 'pneubot_session.relay', r],
                                            env=env) for r in ('sub', 'pub')]
        except BaseException:
            self.__exit__()          # the one already started goes too
            raise
        self.started = time.monotonic()
        return self

    def settle(self, seconds=4.0):
        """Wait until the pair has run ``seconds`` (start-up and discovery are not part of the figure)."""
        time.sleep(max(0.0, self.started + seconds - time.monotonic()))

    def cpu_seconds(self):
        """CPU seconds (user + system) of the two processes so far (NaN if one is gone)."""
        totals = [process_cpu_seconds(c.pid) for c in self.procs]
        return math.nan if None in totals else sum(totals)

    def __exit__(self, *exc):
        try:
            self.launch.stop_all(grace_s=3.0)
        finally:
            self.log.close()
        return False


def identify_at(bench, joint, rate_hz):
    """``joint``'s ARX model identified on the sim at ``rate_hz``.

    With the settings behind config/servo.yaml's model of the joint (config/identify.yaml,
    ``shipped``), the bench's seed.
    """
    from pneubot_bench.joint_experiments import identify_joint
    s = bench.identify_config.shipped[joint]
    return identify_joint(joint, amplitude_v=s.amplitude_v, duration_s=s.duration_s, seed=bench.seed, na=s.na,
                          nb=s.nb, delay=s.delay, min_hold=s.hold,
                          plant_overrides={'control_rate_hz': float(rate_hz)}).model


def graph_params_file(bench, rate_hz):
    """A params file (and a sim config) for ``rate_hz`` != 100: every node's rate, the 250 Hz models."""
    if abs(rate_hz - 100.0) < 1e-9:
        return None
    import yaml

    from pneubot_control.sysid import ArxModel, resample_model
    from pneubot_description.paths import resource_path
    dt = 1.0 / rate_hz
    folder = tempfile.mkdtemp(prefix=f'pneubot-bench-{rate_hz:g}hz-')
    with open(resource_path('config', 'sim.yaml'), encoding='utf-8') as f:
        sim = yaml.safe_load(f)
    sim['plant']['control_rate_hz'] = float(rate_hz)
    sim_path = os.path.join(folder, 'sim.yaml')
    with open(sim_path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(sim, f)
    p = bench.servo_params()
    pp = p['pole_placement']
    models = {}
    for j in bench.model.joint_names:
        model = ArxModel(np.array(pp[j]['a'], float), np.array(pp[j]['b'], float), int(pp[j]['delay']),
                         dt_s=float(pp['sample_time']))
        try:
            m, how = resample_model(model, dt), 'converted'
        except ValueError as err:
            # A B polynomial with a root on the negative real axis (the hold's half sample on
            # joint1's model) has no continuous equivalent to convert: identify at this rate.
            m, how = identify_at(bench, j, rate_hz), f'identified at {rate_hz:g} Hz ({err})'
        models[j] = {'a': [float(v) for v in m.a], 'b': [float(v) for v in m.b], 'delay': int(m.delay),
                     'how': how}
    models_params = {j: {k: v for k, v in mdl.items() if k != 'how'} for j, mdl in models.items()}
    params = {
        'pneubot_sim': {'ros__parameters': {'sim_config_file': sim_path}},
        'pneubot_servo': {'ros__parameters': {'rate_hz': float(rate_hz),
                                              'pole_placement': {'sample_time': dt, **models_params}}},
        'pneubot_admittance': {'ros__parameters': {'rate_hz': float(rate_hz)}},
        'pneubot_trajectory': {'ros__parameters': {'rate_hz': float(rate_hz)}},
    }
    path = os.path.join(folder, 'params.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(params, f)
    bench.shared.setdefault('models', {})[rate_hz] = models
    return path


def graph_nodes(bench, rate_hz, lockstep, recorder_dir=None, amplitude_n=8.0):
    """argv per node: sim (patient circle), servo, admittance, trajectory (and the recorder)."""
    from pneubot_session.launcher import runner_command
    params = graph_params_file(bench, rate_hz)
    extra = ['--params-file', params] if params else []
    sim_time = ['-p', 'use_sim_time:=true'] if lockstep else []
    nodes = {
        'pneubot_sim': runner_command('run_sim.py', '--ros-args', *extra, '-p', 'patient.kind:=circle',
                                      '-p', f'patient.amplitude_n:={amplitude_n}', '-p', f'seed:={bench.seed}',
                                      *(['-p', 'clock_mode:=lockstep'] if lockstep else [])),
        'pneubot_servo': runner_command('run_servo.py', '--ros-args', *extra, *sim_time),
        'pneubot_admittance': runner_command('run_admittance.py', '--ros-args', *extra, *sim_time),
        'pneubot_trajectory': runner_command('run_trajectory.py', '--ros-args', *extra, *sim_time,
                                             '-p', 'repetitions:=10000'),
    }
    if recorder_dir is not None:
        nodes['pneubot_recorder'] = runner_command(
            'run_recorder.py', '--ros-args', *sim_time, '-p', f'out_dir:={recorder_dir}', '-p', 'preset:=test1',
            '-p', 'trajectory:=extend_retract')
    return nodes


class StampLog:
    """Arrival times (wall ns) of /joint_states and /valve_command, keyed by their stamps."""

    def __init__(self, node):
        from pneubot_msgs.msg import ValveCommand
        from sensor_msgs.msg import JointState
        self.active = False
        self.js = []            # (stamp ns, arrival ns)
        self.cmd = {}           # stamp ns -> first arrival ns
        self.node = node
        self.subs = [node.create_subscription(JointState, 'joint_states', self._on_js, 200),
                     node.create_subscription(ValveCommand, 'valve_command', self._on_cmd, 200)]

    def _on_js(self, msg):
        if self.active:
            self.js.append((stamp_ns(msg.header.stamp), time.time_ns()))

    def _on_cmd(self, msg):
        if self.active:
            self.cmd.setdefault(stamp_ns(msg.header.stamp), time.time_ns())

    def close(self):
        """Unsubscribe: the graph's publishers stop serving this process."""
        for sub in self.subs:
            self.node.destroy_subscription(sub)
        self.subs = []

    def stats(self, dt_s):
        """See :func:`loop_stats`."""
        return loop_stats(self.js, self.cmd, dt_s)


class SimTiming:
    """The loop as the sim measures it: each /valve_state's stamp, round trip and demand age."""

    def __init__(self, node):
        from rclpy.event_handler import SubscriptionEventCallbacks

        from pneubot_msgs.msg import ValveState
        self.active = False
        self.rows = []          # (stamp s, round trip s, demand age s)
        # Messages this process lost (a starved bench: the sim's 1 s of history ran past it). Their
        # stamps are missing here though the sim took those samples: not counted as skipped.
        self.lost = 0
        node.create_subscription(ValveState, 'valve_state', self._on_valve, 1000,
                                 event_callbacks=SubscriptionEventCallbacks(message_lost=self._on_lost))

    def _on_valve(self, msg):
        if self.active:
            self.rows.append((stamp_ns(msg.header.stamp) * 1e-9, msg.round_trip, msg.demand_age))

    def _on_lost(self, status):
        if self.active:
            self.lost += int(status.total_count_change)

    def stats(self, dt_s):
        """See :func:`sim_loop_stats`."""
        return sim_loop_stats(self.rows, dt_s, lost=self.lost)


BENCH_PROCESS_WINDOW_S = 5.0   # s of the round trip timed through the bench process


def kill_trials(bench, graph, trials):
    """kill -9 of the servo, ``trials`` times: wall time from the kill to PROTECTIVE_STOP arriving."""
    import signal

    from pneubot_msgs.msg import SafetyStatus, ValveCommand
    out = []
    argv = graph.nodes['pneubot_servo']
    for i in range(trials):
        if not graph.stay_ok(hold_s=1.5):
            out.append({'arrival_ms': math.nan, 'latched_ms': math.nan,
                        'reason': f'not run: {graph.notes[-1]}'})
            bench.say(f'  stop trial {i + 1}/{trials}: {out[-1]["reason"]}')
            continue
        t_kill = time.time()
        graph.launch.kill('pneubot_servo', signal.SIGKILL)
        got = graph.watcher.spin_until(
            lambda: any(a > t_kill and s == SafetyStatus.PROTECTIVE_STOP for a, s, _, _ in graph.safety), 5.0)
        graph.launch.children['pneubot_servo'].proc.wait(timeout=5.0)
        if got:
            arr, _, reason, stamp = next(e for e in graph.safety
                                         if e[0] > t_kill and e[1] == SafetyStatus.PROTECTIVE_STOP)
            out.append({'arrival_ms': 1e3 * (arr - t_kill), 'latched_ms': 1e3 * (stamp - t_kill), 'reason': reason})
        else:
            out.append({'arrival_ms': math.nan, 'latched_ms': math.nan, 'reason': 'no PROTECTIVE_STOP within 5 s'})
        bench.say(f'  stop trial {i + 1}/{trials}: {fmt(out[-1]["arrival_ms"])} ms ({out[-1]["reason"]})')
        if i + 1 < trials:
            graph.launch.dead()
            graph.launch.start('pneubot_servo', argv)
            if graph.watcher.wait_for_nodes({'pneubot_servo'}, 60.0):
                graph.fail('the restarted servo did not join')
            if graph.watcher.wait_for_message(ValveCommand, 'valve_command', 30.0) is None:
                graph.fail('no valve command from the restarted servo')
            graph.reset()
    return out


GRAPH_NODES = ('pneubot_sim', 'pneubot_servo', 'pneubot_admittance', 'pneubot_trajectory')
"""The four graph nodes whose CPU the timing experiment sums (the console, when there, apart)."""


def _free_port():
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


PAGE_SEGMENT_S = 2.5     # s: the page closed and open in turn, in segments of about this length
PAGE_SETTLE_S = 3.0      # s: the browser's start-up, before the first segment and the window


def page_segments(duration_s):
    """How many alternating segments (closed, open, ...) ``duration_s`` is cut into: even, >= 2."""
    return max(2, 2 * int(duration_s // (2 * PAGE_SEGMENT_S)))


def _page_thread(url, seconds, out):
    """A thread with one headless chromium: the console's page closed and open in turn for ``seconds``
    after :data:`PAGE_SETTLE_S` (``pneubot_console.headless.alternate_page``; ``out['segments']``)."""
    import threading

    def run():
        try:
            from pneubot_console.headless import alternate_page
            out['segments'] = alternate_page(url, seconds, page_segments(seconds), settle_s=PAGE_SETTLE_S)
        except Exception as exc:  # noqa: BLE001 - reported in the results, never silent
            out['error'] = f'{type(exc).__name__}: {exc}'
    return threading.Thread(target=run, name='console-page', daemon=True)


def timing_run(bench, rate_hz, duration_s, stop_trials=0, realtime=True, executor=None, tag='', page=False,
               relay=False, profile_dir=None):
    """The graph at ``rate_hz`` for ``duration_s``; ``page``: with the console and its page open;
    ``relay``: a :class:`RelayPair` runs beside it (domain ``bench.domain_id + 1``), timed over the
    same window (``stats['relay_cpu_pct']``); ``profile_dir``: every node writes its profile there
    (``PNEUBOT_PROFILE_DIR``) and the per-thread CPU of the window is kept (``stats['threads']``)."""
    import contextlib

    from pneubot_session.launcher import runner_command
    label = f'timing-{rate_hz:g}hz{tag}'
    nodes = graph_nodes(bench, rate_hz, lockstep=False)
    if page:
        port = _free_port()
        nodes['pneubot_console'] = runner_command('run_console.py', '--port', str(port),
                                                  '--sessions', bench.logs_dir)
    beside = RelayPair(bench, relay_domain(bench), f'{label}-relay') if relay else contextlib.nullcontext()
    env = {'PNEUBOT_PROFILE_DIR': profile_dir} if profile_dir else None
    with beside as pair, LiveGraph(bench, label, nodes, realtime=realtime, executor=executor, env=env) as g:
        t_up = time.monotonic()
        g.bring_up()
        up_s = time.monotonic() - t_up
        # The window the floors judge: the bench listens only to the sim's own timing (valve_state),
        # so the graph's CPU is not inflated by a monitor's subscriptions to the per-sample topics,
        # which the relay pair it is compared with does not have.
        sim = SimTiming(g.node)
        ok_at_start = g.stay_ok(hold_s=1.0)
        page_stats = {}
        if page:        # the browser started before the window; then the page closed and open in turn
            viewer = _page_thread(f'http://127.0.0.1:{port}/', duration_s, page_stats)
            viewer.start()
            g.watcher.spin_for(PAGE_SETTLE_S)
        if pair is not None:
            pair.settle()
        threads0 = g.thread_cpu_seconds() if profile_dir else None
        cpu0, w0 = g.cpu_seconds(), time.monotonic()
        relay0 = pair.cpu_seconds() if pair is not None else None
        sim.active = True
        states_before = len(g.safety)
        g.watcher.spin_for(duration_s)
        cpu1, w1 = g.cpu_seconds(), time.monotonic()
        relay1 = pair.cpu_seconds() if pair is not None else None
        if profile_dir:
            threads1 = g.thread_cpu_seconds()
            stats_threads = {n: {k: 100.0 * (threads1[n][k] - threads0[n][k]) / (w1 - w0) for k in threads1[n]}
                             for n in threads1 if n in threads0}
        if page:        # the sim's timing kept to the last segment's end (a slow browser start shifts them)
            g.watcher.spin_until(lambda: not viewer.is_alive(), 30.0)
        sim.active = False
        # Then, shorter, the round trip as this process sees it (its own executor delay included).
        log = StampLog(g.node)
        g.watcher.spin_for(0.5)
        log.active = True
        g.watcher.spin_for(min(duration_s, BENCH_PROCESS_WINDOW_S))
        log.active = False
        log.close()
        g.watcher.spin_for(0.2)
        stats = log.stats(1.0 / rate_hz)
        stats['sim'] = sim.stats(1.0 / rate_hz)
        stats['cpu_pct'] = {n: 100.0 * (cpu1[n] - cpu0[n]) / (w1 - w0) for n in cpu0}
        if pair is not None:
            stats['relay_cpu_pct'] = 100.0 * (relay1 - relay0) / (w1 - w0)
        if profile_dir:
            stats['threads'] = stats_threads     # % of one core: the spinning (main) thread, the others
        stats['safety_events'] = [{'state': s, 'reason': r} for _, s, r, _ in g.safety[states_before:]]
        stats['bring_up_s'] = up_s
        stats['ok_at_start'] = ok_at_start
        stats['graph_notes'] = list(g.notes)
        stats['window_s'] = w1 - w0
        if page:
            stats['page'] = page_stats
            if 'segments' in page_stats:
                stats['page_split'] = split_loop_stats(sim.rows, 1.0 / rate_hz, page_stats['segments'])
        if stop_trials:
            stats['stop_trials'] = kill_trials(bench, g, stop_trials)
    return stats
