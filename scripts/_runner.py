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
    return main(argv)
