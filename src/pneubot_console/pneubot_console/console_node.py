"""pneubot_console: the bridge between the graph and the therapist's page (docs/design.md, "pneubot_console").

Nothing on the control path: it reads at the push rate (``rate_hz``, 20 Hz) and acts only
through the graph's own interfaces. The newest ``admittance/state`` is taken each push from a
best-effort, one-deep subscription of a hidden node that no executor spins (no Python per
sample); ``safety/status`` and ``recorder/status`` are latched. Commands come from the web
server's thread (``execute``), wake this node through a guard condition and go out as service
calls (parameter services of pneubot_admittance and pneubot_trajectory, ``safety/*``,
``therapy/*``, ``admittance/tare``); each is logged (``/rosout``, so it is in the bag).
Normal priority, never SCHED_FIFO. The process (web server and this node) is in ``process.py``.
"""
import collections
import sys
import threading
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from pneubot_common.node_support import (HiddenReader, latched_qos, parameter_descriptor, steady_clock,
                                         stamp_to_seconds)
from pneubot_console.library import ADMITTANCE_NODE
from pneubot_console.live import AdmittanceSample, LiveState
from pneubot_console.protocol import IMPEDANCE_PARAMS, answer
from pneubot_msgs.msg import AdmittanceState, RecorderStatus, SafetyStatus, ServoState

TRAJECTORY_NODE = 'pneubot_trajectory'
CALL_TIMEOUT_S = 3.0          # s: a service that has not answered by then is reported as silent
NODES_PERIOD_S = 0.5          # s between looks at the graph's node names
TRIGGERS = {'stop': 'safety/stop', 'reset': 'safety/reset', 'tare': 'admittance/tare',
            'start': 'therapy/start', 'stop_therapy': 'therapy/stop'}


class ConsoleNode(Node):
    def __init__(self, library, window_s=10.0):
        super().__init__('pneubot_console')
        rate = self.declare_parameter(
            'rate_hz', 20.0, parameter_descriptor('Hz, rate of the page updates (and of the reads)', 1.0, 30.0,
                                                  read_only=True)).value
        self.library = library
        self.live = LiveState(window_s)
        self.lock = threading.Lock()          # live is written here, read by the server's hello()
        self.push = None                      # set by attach(): the server's push(dict)
        self.loop = None
        # Hidden, never spun: its one-deep best-effort queue keeps the newest admittance/state.
        self.reader = HiddenReader(self, '_pneubot_console_reader')
        self.state_sub = self.reader.subscribe(AdmittanceState, 'admittance/state',
                                               QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
        # The other heartbeat of live.HEARTBEATS: raw (never deserialised), only its arrival counts.
        self.heartbeats = {'servo/state': self.reader.node.create_subscription(
            ServoState, 'servo/state', lambda _msg: None,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)}
        self.create_subscription(SafetyStatus, 'safety/status', self._on_safety, latched_qos())
        self.create_subscription(RecorderStatus, 'recorder/status', self._on_recorder, latched_qos())
        self.triggers = {cmd: self.create_client(Trigger, srv) for cmd, srv in TRIGGERS.items()}
        self.admittance = AsyncParameterClient(self, ADMITTANCE_NODE)
        self.trajectory = AsyncParameterClient(self, TRAJECTORY_NODE)
        self.queue = collections.deque()      # (Command, resolve) from the server's thread
        self.pending = []                     # [deadline_s, future, done]
        self.wake = self.create_guard_condition(self._run_queue)
        self.describing = False
        self.next_nodes_s = 0.0
        self.create_timer(1.0 / rate, self._tick, clock=steady_clock())
        self.get_logger().info(f'pneubot_console: page updates at {rate:g} Hz; reads admittance/state at that rate')


    # ------------------------------------------------------------------ server side (other thread)
    def attach(self, push, loop):
        self.push, self.loop = push, loop

    def hello(self):
        with self.lock:
            return {'type': 'hello', 'library': self.library.describe(), 'trace': self.live.trace(),
                    'window_s': self.live.window_s, 'snapshot': self.live.snapshot(time.monotonic()),
                    'units': IMPEDANCE_PARAMS}

    async def execute(self, cmd):
        fut = self.loop.create_future()

        def resolve(reply):
            self.loop.call_soon_threadsafe(lambda: fut.done() or fut.set_result(reply))
        self.queue.append((cmd, resolve))
        self.wake.trigger()
        return await fut

    def refused(self, text):
        self.queue.append((None, text))
        self.wake.trigger()

    # ------------------------------------------------------------------ inputs
    def _on_safety(self, msg):
        with self.lock:
            self.live.update_safety(msg.state, msg.reason, msg.source)
        self._push_now()

    def _on_recorder(self, msg):
        with self.lock:
            self.live.update_recorder({'recording': msg.recording, 'patient_id': msg.patient_id,
                                       'session': msg.session, 'elapsed_s': msg.elapsed_s,
                                       'bytes_on_disk': msg.bytes_on_disk,
                                       'messages_written': msg.messages_written, 'note': msg.note})

    def _take(self, msg):
        f, s = msg.force_task, msg
        self.live.update_heard('admittance/state', time.monotonic())
        self.live.update_admittance(AdmittanceSample(
            t_s=stamp_to_seconds(s.header.stamp), reference=(s.reference.x, s.reference.y),
            measured=(s.measured.x, s.measured.y), commanded=(s.commanded.x, s.commanded.y), force=(f.x, f.y),
            stiffness=tuple(s.stiffness), damping=tuple(s.damping), note=s.note,
            flags={'workspace_limited': s.workspace_limited, 'reference_stale': s.reference_stale,
                   'wrench_stale': s.wrench_stale, 'tared': s.tared}), time.monotonic())

    def _tick(self):
        now = time.monotonic()
        with self.lock:
            self.reader.take(self.state_sub, self._take)
            for topic, sub in self.heartbeats.items():
                if self.reader.take(sub, lambda _data: None):
                    self.live.update_heard(topic, now)
            if now >= self.next_nodes_s:
                self.next_nodes_s = now + NODES_PERIOD_S
                ns = self.get_namespace()
                self.live.update_nodes(n for n, n_ns in self.get_node_names_and_namespaces() if n_ns == ns)
        if not self.live.limits and not self.describing and self.admittance.services_are_ready():
            self._describe()
        for entry in [p for p in self.pending if p[0] < now and not p[1].done()]:
            entry[1].cancel()
            entry[2](None)
        self.pending = [p for p in self.pending if not p[1].done()]
        self._push_now()

    def _push_now(self):
        if self.push is not None:
            with self.lock:
                snap = self.live.snapshot(time.monotonic())
            self.push(snap)

    def _describe(self):
        self.describing = True

        def done(res):
            self.describing = False
            limits = {}
            for name, d in zip(IMPEDANCE_PARAMS, res.descriptors if res is not None else ()):
                if d.floating_point_range:
                    limits[name] = (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value)
            with self.lock:
                self.live.update_limits(limits)
        self._watch(self.admittance.describe_parameters(list(IMPEDANCE_PARAMS)), done)

    # ------------------------------------------------------------------ commands
    def _watch(self, future, done):
        """Call ``done(result)`` once ``future`` completes, or ``done(None)`` after CALL_TIMEOUT_S."""
        once = []

        def finish(result):
            if not once:
                once.append(True)
                done(result)
        future.add_done_callback(lambda f: finish(None if f.cancelled() else f.result()))
        self.pending.append([time.monotonic() + CALL_TIMEOUT_S, future, finish])

    def _run_queue(self):
        while self.queue:
            cmd, resolve = self.queue.popleft()
            if cmd is None:
                self.get_logger().warning(f'page message refused: {resolve}')
                continue
            self._dispatch(cmd, lambda ok, text, c=cmd, r=resolve: self._answer(c, r, ok, text))

    def _answer(self, cmd, resolve, ok, text):
        line = f'page command {cmd.name}{" " + repr(cmd.args) if cmd.args else ""}: {text}'
        if ok:            # rclpy refuses a change of severity at one call site: two call sites
            self.get_logger().info(line)
        else:
            self.get_logger().warning(line)
        resolve(answer(cmd.msg_id, ok, text, cmd=cmd.name))

    def _dispatch(self, cmd, reply):
        a = cmd.args
        if cmd.name == 'set':
            unit = IMPEDANCE_PARAMS[a['name']]
            self._set(self.admittance, ADMITTANCE_NODE, [Parameter(a['name'], Parameter.Type.DOUBLE, a['value'])],
                      reply, f'{a["name"]} = {a["value"]:g} {unit} accepted')
        elif cmd.name == 'preset':
            values = self.library.presets[a['name']]
            params = [Parameter(n, Parameter.Type.DOUBLE, v) for n, v in values.items()]
            text = f'preset {a["name"]} applied: ' + ', '.join(f'{n} = {v:g}' for n, v in values.items())
            self._set(self.admittance, ADMITTANCE_NODE, params, reply, text, atomic=True)
        elif cmd.name == 'start':
            def then(ok, text):
                if ok:
                    self._trigger('start', reply)
                else:
                    reply(False, text)
            self._set(self.trajectory, TRAJECTORY_NODE,
                      [Parameter('trajectory_file', Parameter.Type.STRING, a['trajectory'])], then, '')
        elif cmd.name == 'reset':
            with self.lock:
                refusal = self.live.reset_refusal(a['confirm'])
            if refusal:
                reply(False, refusal)
            else:
                self._trigger('reset', reply)
        else:
            self._trigger(cmd.name, reply)

    def _trigger(self, cmd, reply):
        client = self.triggers[cmd]
        if not client.service_is_ready():
            reply(False, f'/{client.srv_name.lstrip("/")} is not available: is its node running?')
            return

        def done(res):
            if res is None:
                reply(False, f'{client.srv_name} did not answer within {CALL_TIMEOUT_S:g} s')
            else:
                reply(res.success, res.message)
        self._watch(client.call_async(Trigger.Request()), done)

    def _set(self, client, node, params, reply, ok_text, atomic=False):
        if not client.services_are_ready():
            reply(False, f'/{node} is not running: its parameter services are not available')
            return

        def done(res):
            if res is None:
                reply(False, f'/{node} did not answer the parameter request within {CALL_TIMEOUT_S:g} s')
                return
            results = [res.result] if atomic else list(res.results)
            bad = [r.reason for r in results if not r.successful]
            reply(not bad, f'refused by {node}: {bad[0]}' if bad else ok_text)
        call = client.set_parameters_atomically if atomic else client.set_parameters
        self._watch(call(params), done)

    def destroy_node(self):
        self.reader.destroy()
        super().destroy_node()


def main(args=None):
    from pneubot_console.process import run_console
    return run_console(args if args is not None else sys.argv)


if __name__ == '__main__':
    sys.exit(main(sys.argv))
