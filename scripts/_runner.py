"""The runner-script pattern: one small script per node (stand-ins for launch files).

Each `scripts/run_<role>.py` calls :func:`run` with the node's module and its
default parameter files from config/. The defaults come first, so a user's
`--ros-args --params-file mine.yaml -p name:=value -r from:=to` (passed through
unchanged) overrides them, as with `ros2 run`.

Before `--ros-args` a runner takes the runtime switches of docs/design.md, "Runtime":

    --rt                 SCHED_FIFO at the control priority (pneubot_common.realtime)
    --rt-priority N      SCHED_FIFO at priority N (1-99); 0 = normal scheduling
    --no-rt              normal scheduling
    --executor KIND      events (rclpy's C++ EventsExecutor, the default) or default

Without a switch, the control processes (sim, driver, servo, admittance) run at the control
priority when PNEUBOT_RT=1 is set (what `./pneubot up`, the demo, the benchmark and the graph
tests do through pneubot_session.launcher), the recorder at the lower RECORDER_PRIORITY (a
starved recorder lost samples), and every other node at normal priority.
"""
import importlib
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def config_file(name):
    """Installed config file of pneubot_description, or the source tree's."""
    try:
        from pneubot_description.paths import resource_path
        return resource_path('config', name)
    except (ImportError, FileNotFoundError):
        return os.path.join(ROOT, 'config', name)


def runtime_switches(args, control=False):
    """Strip the runtime switches from ``args`` (before --ros-args) into the environment run_node reads."""
    from pneubot_common.node_support import ENV_EXECUTOR, ENV_RT, ENV_RT_PRIORITY, EXECUTORS
    from pneubot_common.realtime import CONTROL_PRIORITY
    wanted = bool(control) and os.environ.get(ENV_RT, '0') == '1'
    level = CONTROL_PRIORITY if control is True else int(control or 0)
    os.environ[ENV_RT_PRIORITY] = str(level) if wanted else '0'
    rest, i = [], 0
    while i < len(args):
        a = args[i]
        if a == '--ros-args':
            rest += args[i:]
            break
        if a == '--rt':
            os.environ[ENV_RT_PRIORITY] = str(CONTROL_PRIORITY)
        elif a == '--no-rt':
            os.environ[ENV_RT_PRIORITY] = '0'
        elif a in ('--rt-priority', '--executor'):
            if i + 1 >= len(args):
                raise SystemExit(f'{os.path.basename(sys.argv[0])}: {a} needs a value')
            value = args[i + 1]
            if a == '--executor':
                if value not in EXECUTORS:
                    raise SystemExit(f'{os.path.basename(sys.argv[0])}: --executor {value!r}: one of '
                                     f'{", ".join(EXECUTORS)}')
                os.environ[ENV_EXECUTOR] = value
            else:
                if not value.isdigit() or int(value) > 99:
                    raise SystemExit(f'{os.path.basename(sys.argv[0])}: --rt-priority {value!r}: 0 (normal) '
                                     'or 1-99 (SCHED_FIFO)')
                os.environ[ENV_RT_PRIORITY] = value
            i += 1
        else:
            rest.append(a)
        i += 1
    return rest


def run(module, params=(), control=False):
    """Run ``module``'s main with the default parameter files.

    ``control``: True for a control process (the control priority under PNEUBOT_RT=1), a number
    for another SCHED_FIFO priority under PNEUBOT_RT=1 (the recorder's), False for none.
    """
    from pneubot_common.node_support import use_graph_environment
    use_graph_environment(config_file('fastdds_loopback.xml'))     # before rclpy starts (docs/design.md)
    user_args = runtime_switches(sys.argv[1:], control)
    argv = [sys.argv[0]]
    files = [config_file(p) for p in params]
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        print(f'{os.path.basename(sys.argv[0])}: parameter file {missing[0]} is missing; '
              'run ./pneubot setup', file=sys.stderr)
        return 2
    if files:
        argv += ['--ros-args'] + [a for f in files for a in ('--params-file', f)]
    argv += user_args
    main = importlib.import_module(module).main
    try:
        return main(argv)
    except Exception as exc:  # noqa: BLE001 - only ROS's own argument and parameter errors, below
        if not _user_error(exc):
            raise
        # A user's parameter file or -p value that rcl cannot parse or the node cannot take: say
        # which files were read and what is wrong, not a traceback.
        given = [a for i, a in enumerate(argv) if i and argv[i - 1] == '--params-file']
        print(f'{os.path.basename(sys.argv[0])}: cannot start: {exc}\n  parameter files read: '
              f'{", ".join(given) or "none"}', file=sys.stderr)
        import rclpy
        rclpy.try_shutdown()
        return 2


def _user_error(exc):
    """rcl's failure to parse the arguments or a parameter file, or a parameter of the wrong type."""
    from rclpy.exceptions import ParameterException
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    return isinstance(exc, ParameterException) or (
        isinstance(exc, _rclpy.RCLError) and ('params file' in str(exc) or 'arguments' in str(exc)))
