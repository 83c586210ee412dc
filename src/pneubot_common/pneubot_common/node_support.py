"""Glue shared by the pneubot nodes: parameter descriptors, stamps, QoS, input refusals and ``main``.

The one ROS-side module of pneubot_common, which every node package depends on; it
holds what the nodes of pneubot_sim, pneubot_driver, pneubot_control and
pneubot_admittance would otherwise each repeat.  rclpy and the message packages are
imported inside the functions that need them, so importing this module never needs them.

Example
-------
>>> stamp_to_ns(stamp_from_seconds(1.25))                 # doctest: +SKIP
1250000000
"""
import gc
import math
import os
import sys

from pneubot_common.joint_input import ANGLE_MARGIN_RAD, JointAngleCheck, JointInputError, JointNamesError

__all__ = ['HiddenReader', 'parameter_descriptor', 'plain_value', 'parameter_value', 'declare_checked',
           'stamp_from_seconds', 'stamp_from_ns', 'stamp_to_seconds',
           'stamp_to_ns', 'latched_qos', 'sample_depth', 'CONTROL_DEPTH', 'runtime_settings',
           'make_executor', 'run_node', 'StopFlag', 'spin_until_stopped', 'steady_clock', 'STEADY_TIMERS',
           'graph_environment', 'use_graph_environment', 'DDS_PROFILE', 'create_draining_subscription', 'drain',
           'Refusals', 'JointStateInput']


def parameter_descriptor(text, lo=None, hi=None, read_only=False, integer=False):
    """A ParameterDescriptor with a description and, when ``lo`` is given, a range [lo, hi].

    ``integer`` makes it an IntegerRange (step 1), else a FloatingPointRange (any step);
    ``read_only`` for structure (loop rate, files, joint names: STYLE.md, "Parameters").
    """
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
    d = ParameterDescriptor(description=text, read_only=read_only)
    if lo is not None:
        if integer:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    return d


def plain_value(value):
    """A ROS parameter value as plain Python: arrays (array.array, numpy) as lists, the rest as is."""
    if isinstance(value, (list, tuple)):
        return list(value)
    if hasattr(value, 'tolist'):
        return value.tolist()
    return value


def parameter_value(node, name):
    """The value of ``node``'s parameter ``name`` as plain Python; None when undeclared or unset."""
    from rclpy.parameter import Parameter
    p = node.get_parameter_or(name, None)
    return None if p is None or p.type_ == Parameter.Type.NOT_SET else plain_value(p.value)


def declare_checked(node, name, default, descriptor, check=None, kind=''):
    """Declare a parameter whose bad override is kept as an error, not raised: ``(value, error)``.

    rclpy refuses, at declare time, an override (``--ros-args -p``, a parameter file) of the wrong
    type or outside the descriptor's range, and the node's constructor would end. Here the
    parameter is then declared at ``default``, ignoring the override, and ``error`` says why: the
    message ``check(value)`` raises (a ``ValueError``, e.g. a ConfigError naming the field, the
    value and what is allowed) for the override's value, else ``"<name> = <value>: <rclpy's
    reason>"``. ``error`` is None when the override (or the default) was taken.

    ``default`` None with ``kind`` set (``'integer_array'``, ``'double_array'``, ...: a
    ``Parameter.Type`` in lower case) declares a typed parameter without a value; its ``value``
    is then None until set. ``value`` is plain Python (:func:`plain_value`).
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter
    if default is None and kind:
        default = getattr(Parameter.Type, kind.upper())
    error = None
    try:
        p = node.declare_parameter(name, default, descriptor)
    except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
        # rclpy keeps the overrides of a node it was given, before any declaration, here.
        override = getattr(node, '_parameter_overrides', {}).get(name)
        value = None if override is None else override.value
        error = f'{name} = {value!r}: {exc}'
        if check is not None:
            try:
                check(plain_value(value))
            except ValueError as bad:
                error = str(bad)
        p = node.declare_parameter(name, default, descriptor, ignore_override=True)
    return (None if p.type_ == Parameter.Type.NOT_SET else plain_value(p.value)), error


def stamp_from_ns(t_ns):
    """builtin_interfaces/Time of an integer time in ns."""
    from builtin_interfaces.msg import Time
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def stamp_from_seconds(t_s):
    """builtin_interfaces/Time of a time in s, rounded to the nearest ns."""
    return stamp_from_ns(int(round(t_s * 1e9)))


def stamp_to_ns(stamp):
    """Integer ns of a builtin_interfaces/Time (exact: stamps are compared as equal or not)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def stamp_to_seconds(stamp):
    """Seconds (float) of a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9



# ---------------------------------------------------------------------------------- QoS

CONTROL_DEPTH = 10          # KEEP_LAST depth of the control path's subscriptions
SAMPLE_HISTORY_S = 1.0      # s of samples a per-sample topic's publisher keeps (docs/design.md, "QoS")


def latched_qos(depth=1):
    """RELIABLE, KEEP_LAST ``depth`` (1), TRANSIENT_LOCAL: /safety/status, /robot_description, /assist/state.

    The one latched profile of the graph (docs/design.md, "QoS"); a subscriber that wants
    every update rather than the last one passes a larger ``depth``.
    """
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def sample_depth(rate_hz):
    """KEEP_LAST depth that holds SAMPLE_HISTORY_S of a topic published at ``rate_hz``."""
    return max(CONTROL_DEPTH, int(math.ceil(SAMPLE_HISTORY_S * float(rate_hz))))


def drain(subscription, callback):
    """Take every message queued on ``subscription``, oldest first, into ``callback``; their count.

    A control cycle pulls its inputs this way before it computes (the servo its demands on each
    joint state, the admittance its joint states on each wrench, the sim its commands on each
    tick), so a cycle always computes from everything that has arrived, whatever order the
    executor hands the messages out in (rclpy's events executor was seen to deliver one message
    of two and the other only with the next one, a sample late each time).
    """
    from rclpy.exceptions import InvalidHandle
    n = 0
    while True:
        try:
            with subscription.handle:
                taken = subscription.handle.take_message(subscription.msg_type, subscription.raw)
        except InvalidHandle:
            return n      # a callback destroyed the subscription (the trajectory stops listening)
        if taken is None:
            return n
        callback(taken[0])
        n += 1


def create_draining_subscription(node, msg_type, topic, callback, qos, raw=False, event_callbacks=None):
    """A subscription whose callback also takes every message still queued (:func:`drain`)."""
    holder = []

    def on_message(msg):
        callback(msg)
        drain(holder[0], callback)

    holder.append(node.create_subscription(msg_type, topic, on_message, qos, raw=raw,
                                           event_callbacks=event_callbacks))
    return holder[0]


class HiddenReader:
    """Subscriptions on a hidden node of ``owner``'s process that no executor spins, drained on demand.

    For inputs a node reads when it needs them, not at their rate: nothing is handled in a
    callback, :meth:`take` (or :meth:`newest`) pulls what came (:func:`drain`). The node's name
    starts with ``_``, which hides it from node lists; it lives in ``owner``'s context and
    namespace, so relative topics resolve as the owner's do. The owner destroys it with itself
    (:meth:`destroy`).

    >>> reader = HiddenReader(node, '_pneubot_x_reader')          # doctest: +SKIP
    >>> sub = reader.subscribe(AdmittanceState, 'admittance/state', qos)
    >>> reader.take(sub, segmenter.add)                              # every message since the last take
    """

    def __init__(self, owner, name):
        import rclpy
        if not name.startswith('_'):
            raise ValueError(f'hidden reader name {name!r}: must start with _ (hidden from node lists)')
        self.node = rclpy.create_node(name, namespace=owner.get_namespace(), context=owner.context,
                                      start_parameter_services=False, enable_rosout=False)

    def subscribe(self, msg_type, topic, qos):
        """A subscription of the hidden node; its messages wait until taken."""
        return self.node.create_subscription(msg_type, topic, lambda _msg: None, qos)

    @staticmethod
    def take(subscription, callback):
        """Every message queued on ``subscription``, oldest first, into ``callback``; their count."""
        return drain(subscription, callback)

    @staticmethod
    def newest(subscription, default=None):
        """The newest message queued on ``subscription`` (the others dropped), or ``default`` if none."""
        box = [default]
        drain(subscription, lambda msg: box.__setitem__(0, msg))
        return box[0]

    def destroy(self):
        self.node.destroy_node()


# ---------------------------------------------------------------------------------- refused input

class Refusals:
    """The input messages a node refused: one count, a warning per kind at most every ``period_s``.

    Parameters
    ----------
    logger : rclpy logger
        Where the warnings go.
    now_ns : callable
        The clock the throttle reads, ns (a node's clock or a steady wall clock).
    period_s : float
        Shortest time between two warnings of one kind, s.

    Attributes
    ----------
    count : int
        Messages refused since start (the node's ``*State.refused_count``).
    """

    def __init__(self, logger, now_ns, period_s=2.0):
        self.logger = logger
        self.now_ns = now_ns
        self.period_ns = int(float(period_s) * 1e9)
        self.count = 0
        self.warned = {}

    def refuse(self, key, text):
        """Count one refused message and warn why, ``key`` naming the kind for the throttle."""
        self.count += 1
        self.warn(key, f'{text} ({self.count} refused since start)')

    def warn(self, key, text):
        """Log ``text`` unless a warning of kind ``key`` went out less than ``period_s`` ago."""
        now = self.now_ns()
        if now - self.warned.get(key, -(1 << 62)) > self.period_ns:
            self.warned[key] = now
            self.logger.warning(text)


class JointStateInput:
    """``joint_states`` to checked angles in the node's joint order, refusals counted in ``refusals``.

    A message whose names do not give every joint, or whose angles are not finite or lie
    further than ``margin_rad`` outside the joint limits (a sensor fault), is refused:
    :meth:`parse` counts and logs it and returns None.
    """

    def __init__(self, joint_names, lower, upper, refusals, margin_rad=None):
        self.check = JointAngleCheck(joint_names, lower, upper,
                                     ANGLE_MARGIN_RAD if margin_rad is None else margin_rad)
        self.refusals = refusals

    def parse(self, msg):
        """The angles of a JointState message (rad, numpy array), or None when refused."""
        try:
            return self.check.parse(msg.name, msg.position)
        except JointNamesError as err:
            self.refusals.refuse('joint_names', f'joint_states refused: {err}')
        except JointInputError as err:
            self.refusals.refuse('joint_angles', f'joint_states refused: {err}')
        return None


# ---------------------------------------------------------------------------------- DDS

DDS_PROFILE = 'fastdds_loopback.xml'   # config/: UDP on 127.0.0.1 only, no shared memory


def graph_environment(environ=None, profile_path=None):
    """The variables to set so that this process and its children use the project's DDS profile.

    Unless the user chose otherwise (their own FASTRTPS_DEFAULT_PROFILES_FILE, or a discovery
    range other than LOCALHOST: they want the network), the graph's processes run Fast DDS on
    UDP loopback without shared memory (config/fastdds_loopback.xml says why), which needs
    ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET: under LOCALHOST rmw_fastrtps adds shared memory back.
    The profile keeps discovery on this machine, as LOCALHOST does. Returns ``{name: value}``,
    empty when nothing is to change.
    """
    env = os.environ if environ is None else environ
    if env.get('FASTRTPS_DEFAULT_PROFILES_FILE') or \
            env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST') not in ('', 'LOCALHOST'):
        return {}
    if profile_path is None:
        from pneubot_description.paths import resource_path
        profile_path = resource_path('config', DDS_PROFILE)
    return {'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile_path), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}


def use_graph_environment(profile_path=None):
    """Apply :func:`graph_environment` to this process (before its first rclpy.init)."""
    os.environ.update(graph_environment(profile_path=profile_path))


# ---------------------------------------------------------------------------------- runtime

EXECUTORS = ('events', 'default')
ENV_EXECUTOR = 'PNEUBOT_EXECUTOR'          # events (the default) or default: set by the runners' --executor
ENV_RT_PRIORITY = 'PNEUBOT_RT_PRIORITY'    # SCHED_FIFO priority, 0 = normal: set by the runners' --rt
ENV_RT = 'PNEUBOT_RT'                      # 1: the control processes run at the control priority
ENV_PROFILE_DIR = 'PNEUBOT_PROFILE_DIR'    # a folder: each node writes <name>.prof (cProfile of its spin)


def runtime_settings(environ=None):
    """(executor, real-time priority) from the environment the runner scripts set.

    The events executor is rclpy's C++ ``EventsExecutor``, spun in a loop of
    ``spin_until_future_complete`` with a timeout (its ``spin()`` does not return here);
    ``default`` is rclpy's SingleThreadedExecutor, about
    twice the CPU (docs/design.md, "Runtime"). On simulated time (lockstep) :func:`run_node`
    uses the default executor whatever is asked.
    """
    env = os.environ if environ is None else environ
    executor = env.get(ENV_EXECUTOR, 'events') or 'events'
    if executor not in EXECUTORS:
        raise ValueError(f'{ENV_EXECUTOR} = {executor!r}: one of {", ".join(EXECUTORS)}')
    text = env.get(ENV_RT_PRIORITY, '0') or '0'
    try:
        priority = int(text)
    except ValueError:
        raise ValueError(f'{ENV_RT_PRIORITY} = {text!r}: an integer, 0 (normal) or 1-99 (SCHED_FIFO)') from None
    if not 0 <= priority <= 99:
        raise ValueError(f'{ENV_RT_PRIORITY} = {priority}: 0 (normal) or 1-99 (SCHED_FIFO)')
    return executor, priority


def make_executor(kind, context=None):
    """An executor of ``kind`` (see :func:`runtime_settings`) for ``context``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor(context=context)


class StopFlag:
    """SIGINT and SIGTERM set it; the spin loop ends at its next turn (at most ``SPIN_TIMEOUT_S``).

    rclpy's own signal handler is not installed: it would raise KeyboardInterrupt inside
    whichever callback runs at that moment, and shut the context down under the node.
    """

    def __init__(self):
        self.signal = None

    def install(self):
        import signal

        def handler(signum, _frame):
            self.signal = signum

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)
        return self

    def __bool__(self):
        return self.signal is not None


SPIN_TIMEOUT_S = 0.1    # s, the spin loop looks at the stop flag at least this often

STEADY_TIMERS = '''Periodic loops run on steady-clock timers (``clock=steady_clock()``), never on ROS time
outside lockstep: on the events executor a ROS-time timer's wakeup was lost for 330 ms when a new
process joined the graph (4 stalls in 6 runs of five tool invocations each), a steady-clock
timer's never (0 in 8). ROS time stays what the messages are stamped with.'''


def steady_clock():
    """An rclpy Clock of type STEADY_TIME, for periodic timers (see STEADY_TIMERS)."""
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


def spin_until_stopped(node, executor, stop, context):
    """Spin ``node`` on ``executor`` until ``stop`` is set or the context shuts down."""
    from rclpy.task import Future
    executor.add_node(node)
    try:
        while not stop and context.ok():
            # Every callback due in SPIN_TIMEOUT_S in one call, on a future that never completes (a new
            # one each turn: each call adds a done callback to it). On the events executor this costs
            # 13 % less CPU per message than a spin_once per callback (a 250 Hz relay: 280 against
            # 310-323 us per message, docs/design.md, "Executor, timers and memory").
            executor.spin_until_future_complete(Future(), timeout_sec=SPIN_TIMEOUT_S)
    finally:
        executor.remove_node(node)


def _uses_sim_time(node):
    try:
        return bool(node.get_parameter('use_sim_time').value)
    except Exception:  # noqa: BLE001 - a node without the parameter runs on wall time
        return False


def _start_profiler():
    """A running cProfile.Profile when PNEUBOT_PROFILE_DIR names a folder (where the time goes), else None.

    It counts the spinning thread's CPU time (``time.thread_time``), not the wall clock, so the
    executor's own share is its CPU and not its waiting, and a preempted callback is not
    charged for the time it did not run.
    """
    folder = os.environ.get(ENV_PROFILE_DIR)
    if not folder:
        return None
    import cProfile
    import time
    os.makedirs(folder, exist_ok=True)
    profiler = cProfile.Profile(time.thread_time)
    profiler.enable()
    return profiler


def run_node(node_class, args=None, *, name, config_errors, log_fatal=False, on_start=None, on_stop=None):
    """The nodes' ``main``: init, construct, spin until SIGINT/SIGTERM or shutdown, destroy; the exit code.

    The executor and the real-time priority come from :func:`runtime_settings` (the runner
    scripts' ``--executor`` and ``--rt``). A real-time process switches every thread to SCHED_FIFO
    once the node is built, before its first cycle, and says so in one line.

    Parameters
    ----------
    node_class : callable
        Builds the node (no arguments).
    args : list of str, optional
        Command line for ``rclpy.init``.
    name : str
        The node's name, for the start-up error.
    config_errors : tuple of exception classes
        What the constructor (or ``on_start``) raises for a bad configuration: reported in one
        line, exit code 2 (anything else is a bug and keeps its traceback).
    log_fatal : bool
        False: the error is printed as ``<name>: <error>`` on stderr; True: logged at FATAL on
        the ``<name>`` logger as ``cannot start: <error>``.
    on_start, on_stop : callable(node), optional
        Called after construction (e.g. a lifecycle node's autostart) and before destruction
        (e.g. closing a file, a controlled stop of the hardware), outside any callback.

    Returns
    -------
    int
        0 after a normal shutdown, 2 when the configuration was refused.
    """
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    try:
        executor_kind, priority = runtime_settings()
    except ValueError as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        return 2
    stop = StopFlag().install()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    context = rclpy.get_default_context()
    node = None
    try:
        node = node_class()
        if on_start is not None:
            on_start(node)
    except tuple(config_errors) as exc:
        if log_fatal:
            rclpy.logging.get_logger(name).fatal(f'cannot start: {exc}')
        else:
            print(f'{name}: {exc}', file=sys.stderr)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        return 2
    # Everything built so far lives as long as the node: move it out of the garbage collector's
    # reach. A full collection over it took 53 ms here, in whichever callback it fell.
    gc.collect()
    gc.freeze()
    lockstep = bool(getattr(node, 'lockstep', False)) or _uses_sim_time(node)
    if priority and lockstep:
        # Lockstep runs as fast as the CPU allows and has no deadline: at a real-time priority it
        # would starve every normal process (the recorder, the trajectory, the tools).
        node.get_logger().info(f'{name}: normal priority (lockstep: no deadline to keep)')
    elif priority:
        # After the construction (model loads, controller designs: a second of CPU that must not
        # run ahead of a running graph's cycles), before the first cycle: every thread, the DDS
        # ones included; threads started later inherit it.
        from pneubot_common.realtime import make_realtime
        realtime = make_realtime(priority)
        log = node.get_logger()
        (log.info if realtime.problem is None else log.warning)(realtime.line(name))
    if lockstep and executor_kind == 'events':
        # On simulated time the events executor dropped samples here: an admittance in a lockstep
        # demo left a fifth of the wrenches unanswered (their demands never came, a protective stop
        # within 2 s), where the default executor answered every one. Lockstep has CPU to spare.
        executor_kind = 'default'
    executor = make_executor(executor_kind, context)
    profiler = _start_profiler()
    try:
        spin_until_stopped(node, executor, stop, context)
    except KeyboardInterrupt:
        pass
    finally:
        if profiler is not None:
            profiler.disable()
            profiler.dump_stats(os.path.join(os.environ[ENV_PROFILE_DIR], f'{name}.prof'))
        try:
            if on_stop is not None:
                on_stop(node)
        finally:
            node.destroy_node()
            executor.shutdown(timeout_sec=0.5)
            rclpy.try_shutdown()
    return 0
