"""The runner-script pattern: one small script per node (stand-ins for launch files).

Each `scripts/run_<role>.py` calls :func:`run` with the node's module and its
default parameter files from config/. The defaults come first, so a user's
`--ros-args --params-file mine.yaml -p name:=value -r from:=to` (passed through
unchanged) overrides them, as with `ros2 run`.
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


def run(module, params=()):
    argv = [sys.argv[0]]
    files = [config_file(p) for p in params]
    missing = [f for f in files if not os.path.isfile(f)]
    if missing:
        print(f'{os.path.basename(sys.argv[0])}: parameter file {missing[0]} is missing; '
              'run ./pneubot setup', file=sys.stderr)
        return 2
    if files:
        argv += ['--ros-args'] + [a for f in files for a in ('--params-file', f)]
    argv += sys.argv[1:]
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
