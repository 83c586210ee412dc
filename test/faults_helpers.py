"""Shared helpers of the fault, bad-input and intruder tests (docs/faults.md).

``FaultGraph`` starts the simulated graph (sim, servo, admittance, trajectory,
optionally the recorder) as child processes of the ``launcher`` fixture and
watches it from a node in the test's own context: every /safety/status,
/valve_state, /sim/ground_truth and /admittance/state message is kept with
its arrival time.  Times of faults are taken on the wall clock
(``time.time()``), the clock the realtime sim stamps its messages with, so a
reaction time is a difference of stamps, not of arrival times.
"""
from __future__ import annotations

import collections
import contextlib
import os
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped

from pneubot_msgs.msg import AdmittanceState, SafetyStatus, ValveCommand, ValveState
from pneubot_session.graph import LATCHED, GraphWatcher
from pneubot_session.launcher import runner_command

__all__ = ['DT', 'STOP_TIME', 'NODES', 'FaultGraph', 'stamp_s', 'stamp_key', 'pid_alive',
           'ramp_report', 'set_parameters', 'InProcessGraph', 'LogTap', 'FakePublisher', 'params_file',
           'inprocess_rclpy', 'SIM_TIME', 'start_lockstep', 'reset_when_on_time', 'set_double']

DT = 0.01            # s, control period (config/sim.yaml)
STOP_TIME = 0.1      # s, limits.stop_time (config/safety.yaml)
DAMPING = 0.03       # V/(rad/s), float.damping (config/safety.yaml)

# child name -> (runner script, ROS node name)
NODES = {
    'sim': ('run_sim.py', 'pneubot_sim'),
    'servo': ('run_servo.py', 'pneubot_servo'),
    'admittance': ('run_admittance.py', 'pneubot_admittance'),
    'trajectory': ('run_trajectory.py', 'pneubot_trajectory'),
    'recorder': ('run_recorder.py', 'pneubot_recorder'),
    'assist': ('run_assist.py', 'pneubot_assist'),
}
SIM_TIME = ('-p', 'use_sim_time:=true')


def stamp_s(stamp):
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_key(stamp):
    return (stamp.sec, stamp.nanosec)


def pid_alive(pid):
    """True while process ``pid`` exists and is not a zombie."""
    try:
        with open(f'/proc/{pid}/stat', encoding='ascii') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


def set_parameters(watcher, node, params, timeout_s=10.0):
    """Set rclpy Parameters on ``node`` through its set_parameters service; returns the results."""
    from rcl_interfaces.srv import SetParameters
    client = watcher.node.create_client(SetParameters, f'/{node}/set_parameters')
    try:
        if not client.wait_for_service(timeout_sec=timeout_s):
            return None
        req = SetParameters.Request()
        req.parameters = [p.to_parameter_msg() for p in params]
        fut = client.call_async(req)
        watcher.executor.spin_until_future_complete(fut, timeout_sec=timeout_s)
        return None if fut.result() is None else list(fut.result().results)
    finally:
        watcher.node.destroy_client(client)


def set_double(watcher, node, name, value, timeout_s=10.0):
    """Set the double parameter ``name`` of ``node`` through its set_parameters service; its SetParametersResult."""
    from rclpy.parameter import Parameter
    results = set_parameters(watcher, node, [Parameter(name, Parameter.Type.DOUBLE, float(value))], timeout_s)
    assert results, f'/{node}/set_parameters did not answer within {timeout_s} s'
    return results[0]


def start_lockstep(launcher, children):
    """Start the lockstep graph: ``children`` maps a NODES key to its ``name:=value`` parameters, in
    start order; the sim gets clock_mode:=lockstep first, every other node use_sim_time. Returns the
    ROS names of the nodes started (for GraphWatcher.wait_for_nodes)."""
    for name, params in children.items():
        args = ['-p', 'clock_mode:=lockstep'] if name == 'sim' else list(SIM_TIME)
        for p in params:
            args += ['-p', p]
        launcher.start(name, runner_command(NODES[name][0], '--ros-args', *args))
    return {NODES[name][1] for name in children}


def reset_when_on_time(watcher, names, join_timeout_s=30.0):
    """As ./pneubot up does: once ``names`` joined and valve commands flow, wait until the chain is on
    time (until the admittance's first demand the servo's demand age grows, and a reset is refused
    as stale), then /safety/reset."""
    from pneubot_msgs.msg import ValveCommand
    assert watcher.wait_for_nodes(names, join_timeout_s) == set()
    assert watcher.wait_for_message(ValveCommand, 'valve_command', 15.0) is not None
    on_time, why = watcher.wait_chain_on_time(1.0, 60.0)
    assert on_time, why
    ok, msg = watcher.trigger('safety/reset')
    assert ok, msg


def ramp_report(valve, t_status, u_float_fn, stop_time=STOP_TIME):
    """The controlled stop, measured from /valve_state after the latch announced at ``t_status``.

    ``valve`` is a list of ValveState messages in stamp order; ``u_float_fn(msg)`` the float
    (safe) value f_k at that sample.  The supervisor's ramp is u_k = (1 - a_k) u0 + a_k f_k with
    a_k = min(1, (t_k - t0) / stop_time), so per sample

        |u_k - u_k-1| <= (a_k - a_k-1) |f_k - u0| + |f_k - f_k-1|
                      <= (t_k - t_k-1) / stop_time |f_k - u0| + |f_k - f_k-1|,

    the first term being |u_latch - u_safe| dt / stop_time for a constant float value; after the
    ramp (t_k-1 >= t0 + stop_time) only the second term remains.  t0, the time of the latch, lies
    between the last cycle before ``t_status`` and ``t_status`` itself (the status is stamped
    when published, just after the latch).  Returns a dict: ``u_latch`` (applied at the last
    sample before the latch), ``u_safe`` (float value at t_status + stop_time), ``steps`` and
    ``bounds`` (per sample and joint, from the latch to three samples after the ramp),
    ``late`` (largest cycle spacing from the latch to the end of the ramp, s),
    ``t_safe`` (stamp of the first sample from which the applied voltages equal the float value
    within 0.5 mV), ``err_end``, ``n_ramp``, ``dt_max``.
    """
    stamps = np.array([stamp_s(v.header.stamp) for v in valve])
    applied = np.array([list(v.applied) for v in valve])
    # u0 is what was applied at that cycle (a latch in the cycle itself applies the previous
    # cycle's value there, with a = 0; one between cycles, on a command, latches after it).
    i0 = int(np.nonzero(stamps <= t_status + 1e-9)[0][-1])
    t0_lo = float(stamps[i0])
    u_latch = applied[i0]
    i_end = int(np.nonzero(stamps <= t_status + stop_time + 1e-6)[0][-1])
    if i_end + 4 >= len(valve):
        raise AssertionError('too few /valve_state samples after the ramp')
    sl = slice(i0, i_end + 4)
    seg, t_seg = applied[sl], stamps[sl]
    floats = np.array([u_float_fn(v) for v in valve[sl]])
    in_ramp = (t_seg[:-1] < t_status + stop_time + 1e-6)[:, None]
    steps = np.abs(np.diff(seg, axis=0))
    bounds = (in_ramp * np.diff(t_seg)[:, None] / stop_time * np.abs(floats[1:] - u_latch)
              + np.abs(np.diff(floats, axis=0)))
    err = np.abs(seg - floats)
    at = [k for k in range(1, len(seg)) if np.all(err[k:] <= 5e-4)]
    return {'t0': t0_lo, 'u_latch': u_latch, 'u_safe': floats[i_end - i0], 'steps': steps,
            'bounds': bounds, 'max_step': steps.max(axis=0),
            'max_float_step': np.abs(np.diff(floats, axis=0)).max(axis=0),
            't_safe': float(t_seg[at[0]]) if at else None, 'err_end': err[i_end - i0],
            'n_ramp': int(i_end - i0), 'dt_max': float(np.diff(t_seg).max()),
            'late': float(np.diff(stamps[max(0, i0 - 1):i_end + 2]).max())}


@contextlib.contextmanager
def isolated_sim_graph(name, sim_params=('crosstalk_enabled:=false',)):
    """(graph, launcher): a simulated realtime graph on a domain of its own, for fixtures wider than
    one test (the per-test ``ros_env`` cannot serve them); every child ended, and checked, after."""
    import rclpy
    from rclpy.context import Context

    from pneubot_common.node_support import graph_environment
    from pneubot_common.test_fixtures import domain_id
    from pneubot_session.launcher import ROOT, Launcher
    with pytest.MonkeyPatch.context() as mp:
        env = {'ROS_DOMAIN_ID': str(domain_id()), 'PYTHONUNBUFFERED': '1', 'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
               **graph_environment({}, os.path.join(ROOT, 'config', 'fastdds_loopback.xml'))}
        for k, v in env.items():
            mp.setenv(k, v)
        launcher = Launcher(env=dict(os.environ), prefix_output=False)
        ctx = Context()
        rclpy.init(context=ctx, args=['--ros-args', '--disable-rosout-logs'])
        graph = FaultGraph(launcher, ctx, name=name)
        try:
            graph.start_graph(sim_params=list(sim_params))
            yield graph, launcher
        finally:
            graph.close()
            rclpy.try_shutdown(context=ctx)
            launcher.stop_all(grace_s=2.0)
            for child in launcher.children.values():
                assert child.returncode is not None, f'{child.name} (pid {child.pid}) outlived its test'


def start_therapy(watcher, timeout_s=10.0, spin_for=None):
    """/therapy/start, again while the trajectory does not know the end-point yet (no fresh
    admittance/state and no joint state: its answer says "the current end-point is unknown");
    (started or already running, the last answer)."""
    spin_for = spin_for or watcher.spin_for
    end = time.monotonic() + timeout_s
    while True:
        ok, msg = watcher.trigger('therapy/start', timeout_s=5.0)
        if ok or 'already' in msg or time.monotonic() > end or 'end-point is unknown' not in msg:
            return ok or 'already' in msg, msg
        spin_for(0.2)


class FaultGraph:
    """The simulated graph as children of ``launcher``, watched from ``context``."""

    def __init__(self, launcher, context, name='fault_watcher', model=None):
        from sensor_msgs.msg import JointState

        self.launcher = launcher
        self.w = GraphWatcher(name, context=context)
        self.model = model
        node = self.w.node
        self.status = []      # (wall arrival, state, reason, source, stamp_s)
        self.valve = []       # ValveState
        self.truth = []       # JointState (ground truth)
        self.joints = []      # JointState (measured)
        self.adm = []         # (wall arrival, AdmittanceState)
        self.commands = []    # (wall arrival, ValveCommand)
        node.create_subscription(SafetyStatus, 'safety/status', self._on_status, LATCHED)
        node.create_subscription(ValveState, 'valve_state', self.valve.append, 100)
        node.create_subscription(JointState, 'sim/ground_truth', self.truth.append, 100)
        node.create_subscription(JointState, 'joint_states', self.joints.append, 100)
        node.create_subscription(AdmittanceState, 'admittance/state',
                                 lambda m: self.adm.append((time.time(), m)), 100)
        node.create_subscription(ValveCommand, 'valve_command',
                                 lambda m: self.commands.append((time.time(), m)), 100)
        self.demands = []     # wall arrival of each /joint_demand
        node.create_subscription(JointState, 'joint_demand', lambda m: self.demands.append(time.time()), 100)
        self.push = node.create_publisher(WrenchStamped, 'sim/patient_wrench', 10)
        self.args = {}
        self.lockstep = False

    def patient_push(self, fx=0.0, fy=0.0):
        """The simulated patient's extra end-point force (task frame, N), held until changed."""
        f = WrenchStamped()
        f.header.frame_id = 'task'
        f.wrench.force.x, f.wrench.force.y = float(fx), float(fy)
        self.push.publish(f)

    # ------------------------------------------------------------------ watching
    def _on_status(self, msg):
        self.status.append((time.time(), msg.state, msg.reason, msg.source, stamp_s(msg.header.stamp)))

    @property
    def state(self):
        return self.status[-1][1] if self.status else None

    def spin_for(self, seconds):
        self.w.spin_for(seconds)

    def wait(self, predicate, timeout_s, what):
        if not self.w.spin_until(predicate, timeout_s):
            tails = {n: self.launcher.output(n)[-8:] for n in self.launcher.children}
            raise AssertionError(f'timed out after {timeout_s} s waiting for {what}; status '
                                 f'{self.status[-3:]}; last output {tails}')

    # ------------------------------------------------------------------ starting
    def start(self, name, *params, extra_args=()):
        """Start child ``name`` (a key of NODES) with ``-p`` parameters ``params``."""
        script, _ = NODES[name]
        args = ['--ros-args']
        for p in params:
            args += ['-p', p]
        self.args[name] = (params, extra_args)
        return self.launcher.start(name, runner_command(script, *args, *extra_args))

    def restart(self, name):
        params, extra = self.args[name]
        return self.start(name, *params, extra_args=extra)

    def wait_output(self, name, count=20, timeout_s=20.0):
        """Wait until ``count`` new messages of child ``name``'s main output arrived (servo:
        /valve_command, admittance: /joint_demand). A node restarted after kill -9 joins the graph
        at once, but its endpoints match a few seconds later."""
        box = {'servo': self.commands, 'admittance': self.demands}[name]
        n0 = len(box)
        self.wait(lambda: len(box) >= n0 + count, timeout_s, f'{count} messages from the restarted {name}')

    def wait_joined(self, names, timeout_s=40.0):
        want = {NODES[n][1] for n in names}

        def dead():
            gone = [n for n in names if not self.launcher.alive(n)]
            return gone[0] if gone else None
        missing = self.w.wait_for_nodes(want, timeout_s, alive=dead)
        assert not missing, (f'{missing} did not join: ' + repr(
            {n: self.launcher.output(n)[-15:] for n in names}))

    def start_graph(self, names=('sim', 'servo', 'admittance', 'trajectory'), sim_params=(),
                    node_params=None, lockstep=False):
        node_params = node_params or {}
        self.lockstep = lockstep
        sim_time = ['use_sim_time:=true'] if lockstep else []
        for name in names:
            params = list(node_params.get(name, ()))
            if name == 'sim':
                params = [f'clock_mode:={"lockstep" if lockstep else "realtime"}', *sim_params, *params]
            else:
                params = [*sim_time, *params]
            self.start(name, *params)
        self.wait_joined(names)
        self.wait(lambda: self.state is not None, 10.0, 'the latched /safety/status')

    def reset_to_ok(self, attempts=8):
        """Once commands flow, /safety/reset until OK (a late cycle on a loaded machine refuses it).

        Returns True when an OK status followed the reset (it may have latched again since).
        """
        n0 = len(self.commands)
        self.wait(lambda: len(self.commands) >= n0 + 5, 20.0, 'valve commands to flow')
        if self.launcher.alive('admittance') and self.state != SafetyStatus.OK:
            # As ./pneubot up does: reset once the chain sample -> demand -> command is on time
            # (until the admittance's first demand the servo's demand age grows and refuses it;
            # after a restart, until the servo has discovered the new admittance: 4 s once, loaded).
            # In lockstep too: the servo heard no demand for 5.5 s of simulated time after the
            # start in two of about 20 runs of the recorder's kill test, and eight resets in 1.2 s
            # were all refused as stale.
            on_time, why = self.w.wait_chain_on_time(0.5, 30.0)
            assert on_time or self.state != SafetyStatus.NOT_STARTED, why
        message = ''
        for _ in range(attempts):
            n_status = len(self.status)
            ok, message = self.w.trigger('safety/reset', timeout_s=5.0)
            if ok:
                self.wait(lambda: any(s[1] == SafetyStatus.OK for s in self.status[n_status:]), 5.0,
                          'safety/status OK')
                return message
            self.spin_for(0.15)
        raise AssertionError(f'/safety/reset refused {attempts} times: {message}')

    def therapy_start(self, timeout_s=10.0):
        """/therapy/start (see :func:`start_therapy`)."""
        return start_therapy(self.w, timeout_s, spin_for=self.spin_for)

    def stable_ok(self, seconds=0.5, attempts=10, therapy=True):
        """Reset (and start the therapy) until the state has stayed OK for ``seconds``.

        On a loaded machine a late cycle can latch a stop by itself; this retries.
        """
        for _ in range(attempts):
            if self.state != SafetyStatus.OK:
                self.reset_to_ok()
                if therapy and not self.therapy_start()[0]:
                    continue
            n0 = len(self.status)
            self.spin_for(seconds)
            if self.state == SafetyStatus.OK and len(self.status) == n0:
                return
        raise AssertionError(f'no {seconds} s of OK in {attempts} attempts: {self.status[-4:]}')

    # ------------------------------------------------------------------ faults
    def kill(self, name):
        """kill -9 of child ``name`` (its PID only); returns the wall time of the kill."""
        child = self.launcher.children[name]
        t = time.time()
        os.kill(child.pid, signal.SIGKILL)
        child.proc.wait(timeout=5.0)
        return t

    def pids(self):
        return {n: c.pid for n, c in self.launcher.children.items() if c.returncode is None}

    def first_status_after(self, t_wall, states=(SafetyStatus.PROTECTIVE_STOP,)):
        for s in self.status:
            if s[4] >= t_wall - 0.5 and s[1] in states and s[0] >= t_wall:
                return s
        return None

    def float_value(self, msg):
        """Float (safe) value at the sample of ValveState ``msg``: gravity balance minus damping."""
        q, qd = self.measured_at(msg.header.stamp)
        return self.model.balance_voltage(q) - DAMPING * qd

    def measured_at(self, stamp):
        """Measured joint angles at ``stamp`` and the sim's velocity estimate, reproduced."""
        key = stamp_key(stamp)
        # A /valve_state can arrive before the /joint_states of its sample (two topics, two
        # readers): wait for it rather than take an older sample for a newer one.
        self.w.spin_until(lambda: self.joints and stamp_key(self.joints[-1].header.stamp) >= key, 2.0)
        # The sim's estimate: qd <- 0.7 qd + 0.3 (q_k - q_k-1) / dt over consecutive samples.
        cache = self.__dict__.setdefault('_qd_cache', {})
        done = self.__dict__.setdefault('_qd_done', [0, None, np.zeros(3)])
        for m in self.joints[done[0]:]:
            q = np.array(m.position)
            if done[1] is not None:
                done[2] = 0.7 * done[2] + 0.3 * (q - done[1]) / DT
            done[1] = q
            cache[stamp_key(m.header.stamp)] = (q, done[2].copy())
        done[0] = len(self.joints)
        if key not in cache:
            # This process missed that /joint_states (starved by the real-time graph beside it):
            # the newest sample it has before it stands in (the arm floats slowly; the bound
            # then carries that sample's velocity estimate, a sample old).
            earlier = [k for k in cache if k <= key]
            if not earlier:
                raise AssertionError(f'no /joint_states received at or before stamp {key}')
            key = max(earlier)
        return cache[key]

    def close(self):
        self.w.close()


# ---------------------------------------------------------------------------------------------
# In-process graph: the real node objects, their callbacks driven directly (no executor, no DDS
# delivery), for property-based tests that need thousands of examples.
# ---------------------------------------------------------------------------------------------

class LogTap:
    """Stands in for a node's logger: records each call (level, text, keyword arguments)."""

    def __init__(self, real):
        self.real = real
        self.calls = []

    def _log(self, level, msg, **kw):
        self.calls.append((level, str(msg), kw))
        return True

    def debug(self, msg, **kw):
        return self._log('debug', msg, **kw)

    def info(self, msg, **kw):
        return self._log('info', msg, **kw)

    def warning(self, msg, **kw):
        return self._log('warning', msg, **kw)

    warn = warning

    def error(self, msg, **kw):
        return self._log('error', msg, **kw)

    def fatal(self, msg, **kw):
        return self._log('fatal', msg, **kw)

    def __getattr__(self, name):
        return getattr(self.real, name)


def subscription_callback(node, topic):
    """The callback ``node``'s subscription to ``topic`` runs, found as the executor finds it.

    ``topic`` as the node names it (relative names resolve in its namespace). For a draining
    subscription (node_support.create_draining_subscription) this is the wrapper that also takes
    what is queued, as in a running node.
    """
    name = node.resolve_topic_name(topic)
    for sub in node.subscriptions:
        if sub.topic_name == name:
            return sub.callback
    raise LookupError(f'{node.get_name()} has no subscription to {name}')


def call_service(node, service, request=None):
    """Call ``node``'s service ``service`` (a std_srvs/Trigger unless ``request`` is given) as the
    executor would; returns the response."""
    name = node.resolve_service_name(service)
    for srv in node.services:
        if srv.service_name == name:
            req = request if request is not None else srv.srv_type.Request()
            return srv.callback(req, srv.srv_type.Response())
    raise LookupError(f'{node.get_name()} has no service {name}')


def timer_callback(node, period_s):
    """The callback of ``node``'s timer of period ``period_s`` (the one of that period)."""
    period_ns = int(round(float(period_s) * 1e9))
    found = [t.callback for t in node.timers if t.timer_period_ns == period_ns]
    if len(found) != 1:
        raise LookupError(f'{node.get_name()} has {len(found)} timers of period {period_s} s')
    return found[0]


class FakePublisher:
    """Queues what a node publishes, for InProcessGraph to deliver (and keeps the last 200)."""

    def __init__(self, graph, topic):
        self.graph, self.topic = graph, topic

    def publish(self, msg):
        self.graph.queue.append((self.topic, msg))
        box = self.graph.sent.setdefault(self.topic, collections.deque(maxlen=200))
        box.append(msg)
        self.graph.counts[self.topic] = self.graph.counts.get(self.topic, 0) + 1

    def get_subscription_count(self):
        return 1


@contextlib.contextmanager
def inprocess_rclpy(tmp_dir, sim_params=None):
    """rclpy on the default context, in a domain of its own, with the nodes' parameter files
    (config/servo.yaml, admittance.yaml, trajectory.yaml; the sim in lockstep), for
    InProcessGraph.  Restores the environment and shuts rclpy down afterwards."""
    import rclpy
    from pneubot_description.paths import resource_path
    saved = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
    os.environ['ROS_DOMAIN_ID'] = str(101 + (os.getpid() * 7 + 61) % 130)
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    args = ['--ros-args', '--disable-rosout-logs']
    for name in ('servo.yaml', 'admittance.yaml', 'trajectory.yaml'):
        args += ['--params-file', resource_path('config', name)]
    sim = {'clock_mode': 'lockstep', **(sim_params or {})}
    args += ['--params-file', params_file(tmp_dir, {'pneubot_sim': sim})]
    rclpy.init(args=args)
    try:
        yield
    finally:
        rclpy.try_shutdown()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def params_file(tmp_dir, node_params):
    """A ros2 params file with ``{node: {name: value}}``; returns its path."""
    import yaml
    path = os.path.join(str(tmp_dir), 'inproc_params.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump({n: {'ros__parameters': p} for n, p in node_params.items()}, f)
    return path


class InProcessGraph:
    """sim (lockstep) + servo + admittance + trajectory as objects in this process.

    Needs rclpy initialised on the default context (the node classes use it) with the nodes'
    parameter files.  Every publisher is replaced by a FakePublisher; ``pump()`` delivers the
    queue to the subscribers' callbacks in order, the servo's /joint_states last (so in each
    sample the admittance's demand is there before the servo answers, as in lockstep).
    An exception in any callback propagates: in a real process it would end the node.
    """

    def __init__(self, nodes=('sim', 'servo', 'admittance', 'trajectory')):
        self.queue = collections.deque()
        self.deferred = collections.deque()
        self.sent, self.counts = {}, {}
        self.nodes = {}
        self.warned = {}
        if 'sim' in nodes:
            from pneubot_sim.sim_node import SimNode
            self.sim = self.nodes['sim'] = SimNode()
            s = self.sim
            for attr, topic in (('pub_joints', 'joint_states'), ('pub_wrench', 'ft_sensor/wrench'),
                                ('pub_valve', 'valve_state'), ('pub_truth', 'sim/ground_truth'),
                                ('pub_status', 'safety/status'), ('pub_desc', 'robot_description'),
                                ('pub_clock', 'clock')):
                setattr(s, attr, FakePublisher(self, topic))
        if 'servo' in nodes:
            from pneubot_control.servo_node import ServoNode
            self.servo = self.nodes['servo'] = ServoNode()
            self.servo.pub_cmd = FakePublisher(self, 'valve_command')
            self.servo.pub_state = FakePublisher(self, 'servo/state')
        if 'admittance' in nodes:
            from pneubot_admittance.admittance_node import AdmittanceNode
            self.adm = self.nodes['admittance'] = AdmittanceNode()
            self.adm.pub_demand = FakePublisher(self, 'joint_demand')
            self.adm.pub_state = FakePublisher(self, 'admittance/state')
        if 'trajectory' in nodes:
            from pneubot_admittance.trajectory_node import TrajectoryNode
            self.traj = self.nodes['trajectory'] = TrajectoryNode()
            self.traj.pub = FakePublisher(self, 'therapy/reference')
        for name, node in self.nodes.items():
            node._logger = LogTap(node._logger)
            if hasattr(node, '_warn'):          # sim and servo throttle through _warn(key, text)
                self._tap_warn(name, node)
            joint_input = getattr(node, 'joint_input', None)
            if joint_input is not None:         # servo, admittance, trajectory: Refusals.warn(key, text)
                self._tap_warn(name, joint_input.refusals, attr='warn')
        # Each topic to the subscribers' callbacks, found in the nodes' subscriptions by topic name
        # (the ROS interface), but one: the trajectory here runs on its timer (no sim time), where
        # the node has no joint_states subscription, and is still handed the joint states through
        # its callback so that its end-point is known for a therapy/start.
        wanted = {'joint_states': ('admittance', 'trajectory'), 'ft_sensor/wrench': ('admittance',),
                  'joint_demand': ('servo',), 'valve_command': ('sim',), 'therapy/reference': ('admittance',),
                  'safety/status': ('servo', 'admittance', 'trajectory')}
        self.routes = {topic: [self.callback(name, topic) for name in names if name in self.nodes]
                       for topic, names in wanted.items()}
        self.deferred_routes = {'joint_states': [subscription_callback(self.servo, 'joint_states')]
                                if 'servo' in self.nodes else []}

    def callback(self, name, topic):
        """What node ``name`` runs on a message of ``topic``: its subscription's callback (see the routes)."""
        node = self.nodes[name]
        if name == 'trajectory' and topic == 'joint_states' and not node.event_driven:
            return node._on_joint_states
        return subscription_callback(node, topic)

    def _tap_warn(self, name, owner, attr='_warn'):
        """Record every call of ``owner.<attr>(key, text)`` (before its throttle) under ``name``."""
        real = getattr(owner, attr)
        calls = self.warned.setdefault(name, [])

        def warn(key, text):
            calls.append((key, text))
            return real(key, text)
        setattr(owner, attr, warn)

    def log_calls(self, name):
        """Number of refusals a node reported: _warn and Refusals.warn calls, or throttled warnings."""
        node = self.nodes[name]
        throttled = sum(1 for level, _, kw in node._logger.calls
                        if level in ('warning', 'error') and kw.get('throttle_duration_sec'))
        return len(self.warned.get(name, ())) + throttled

    def deliver(self, topic, msg):
        """Hand ``msg`` to every in-process subscriber of ``topic`` (the servo's joint states last)."""
        for cb in self.routes.get(topic, ()):
            cb(msg)
        for cb in self.deferred_routes.get(topic, ()):
            self.deferred.append((cb, msg))

    def pump(self, until=None, limit=10000):
        """Deliver in order until nothing is queued or ``until()`` is true; returns the count."""
        n = 0
        while (self.queue or self.deferred) and not (until and until()):
            if self.queue:
                topic, msg = self.queue.popleft()
                self.deliver(topic, msg)
            else:
                cb, msg = self.deferred.popleft()
                cb(msg)
            n += 1
            if n > limit:
                raise AssertionError(f'in-process graph did not settle after {limit} messages')
        return n

    def run(self, cycles):
        """Advance the lockstep sim ``cycles`` samples (answered by the servo when it answers)."""
        for _ in range(cycles):
            k = self.sim.core.k_sim
            self.pump(until=lambda: self.sim.core.k_sim > k)
            if self.sim.core.k_sim == k:          # nobody answered this sample: the lockstep watchdog's move
                self.sim.cycle(self.sim.core.t_sim)

    def reset_safety(self):
        """/safety/reset, as the service would; returns (ok, message)."""
        res = call_service(self.sim, 'safety/reset')
        return res.success, res.message

    def valve_ok(self):
        """The sim's output to the valves for the next period: finite and within the valve range."""
        u = np.asarray(self.sim.core.u_hold, dtype=float)
        cfg = self.sim.core.safety.config
        lo, hi = cfg.per_joint('u_min', 3), cfg.per_joint('u_max', 3)
        return bool(np.all(np.isfinite(u)) and np.all(u >= lo) and np.all(u <= hi)
                    and np.all(np.isfinite(self.sim.core.plant.q)) and np.all(np.isfinite(self.sim.core.plant.qd)))

    def destroy(self):
        for node in self.nodes.values():
            node.destroy_node()
