"""Start a set of nodes as child processes, prefix their output, stop them all.

This stands in for `ros2 launch` (not on PyPI): `scripts/run_graph.py`, the demo, the
benchmark, the graph tests in test/ and the node packages' own node tests all start nodes
through it (it lives here, not in pneubot_session, because those packages' tests cannot depend
on pneubot_session, which depends on them). No rclpy here; waiting for nodes to join the graph
is done by the caller's ROS node (pneubot_common.graph_probe).

Each child runs in its own session (process group), so a Ctrl-C at the
terminal reaches only the launcher, which then stops the children in order:
SIGINT, then SIGKILL for any still alive after ``grace_s``.

Example
-------
>>> with Launcher() as launch:                       # doctest: +SKIP
...     launch.start('pneubot_sim', [sys.executable, 'scripts/run_sim.py'])
...     launch.wait_any_exit(timeout_s=5.0)
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field

__all__ = ['Launcher', 'Child', 'ROOT', 'runner_command']

ROOT = os.environ.get('PNEUBOT_ROOT') or os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.dirname(os.path.realpath(__file__)))))

_COLOURS = ('36', '33', '35', '32', '34', '31', '96', '93')


def runner_command(script, *args, python=None):
    """The argv that runs ``scripts/<script>`` with this interpreter."""
    return [python or sys.executable, os.path.join(ROOT, 'scripts', script), *args]


@dataclass
class Child:
    """One started node: its name, process and what became of it."""

    name: str
    argv: list
    proc: subprocess.Popen
    started_s: float
    lines: list = field(default_factory=list)
    reported: bool = False

    @property
    def pid(self):
        return self.proc.pid

    @property
    def returncode(self):
        return self.proc.poll()


class Launcher:
    """Own a set of child processes and guarantee none outlives it."""

    def __init__(self, env=None, prefix_output=True, out=None, grace_s=1.5, keep_lines=2000,
                 realtime=True, executor=None):
        """``realtime``: the control processes at the control priority (PNEUBOT_RT, scripts/_runner.py);
        ``executor``: events or default for every node (None: the nodes' default, events)."""
        self.env = dict(os.environ if env is None else env)
        self.env['PNEUBOT_RT'] = '1' if realtime else '0'
        if executor is not None:
            self.env['PNEUBOT_EXECUTOR'] = executor
        self.prefix_output = prefix_output
        self.out = out or sys.stdout
        self.grace_s = grace_s
        self.keep_lines = keep_lines
        self.children: dict[str, Child] = {}
        self._lock = threading.Lock()
        self._colour = sys.stdout.isatty() if out is None else False

    # ------------------------------------------------------------------ start
    def start(self, name, argv, env=None):
        """Start ``argv`` as child ``name``; its output lines are prefixed with ``[name]``.

        ``env`` adds to (a value of None: removes from) the launcher's environment for this child.
        """
        if name in self.children and self.children[name].returncode is None:
            raise ValueError(f'a child named {name!r} is already running (pid {self.children[name].pid})')
        full_env = dict(self.env)
        for key, value in (env or {}).items():      # None: the variable is unset for this child
            if value is None:
                full_env.pop(key, None)
            else:
                full_env[key] = value
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, env=full_env, cwd=ROOT,
                                start_new_session=True, text=True, bufsize=1)
        child = Child(name, list(argv), proc, time.monotonic())
        self.children[name] = child
        threading.Thread(target=self._pump, args=(child,), daemon=True).start()
        return child

    def _pump(self, child):
        colour = _COLOURS[hash(child.name) % len(_COLOURS)]
        tag = f'\033[{colour}m[{child.name}]\033[0m' if self._colour else f'[{child.name}]'
        for line in child.proc.stdout:
            line = line.rstrip('\n')
            child.lines.append(line)
            if len(child.lines) > self.keep_lines:
                del child.lines[: len(child.lines) - self.keep_lines]
            if self.prefix_output:
                with self._lock:
                    print(f'{tag} {line}', file=self.out, flush=True)

    # ------------------------------------------------------------------ watch
    def dead(self):
        """Children that have exited and were not yet reported: [(name, returncode)]."""
        out = []
        for child in self.children.values():
            rc = child.returncode
            if rc is not None and not child.reported:
                child.reported = True
                out.append((child.name, rc))
        return out

    def alive(self, name):
        child = self.children.get(name)
        return child is not None and child.returncode is None

    def wait_any_exit(self, timeout_s):
        """Block until some child exits or ``timeout_s`` passes; return [(name, rc)]."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            gone = self.dead()
            if gone:
                return gone
            time.sleep(0.05)
        return []

    def output(self, name):
        """The retained output lines of child ``name``."""
        return list(self.children[name].lines)

    # ------------------------------------------------------------------ stop
    def kill(self, name, sig=signal.SIGKILL):
        """Send ``sig`` to child ``name`` (its own process only, by its PID)."""
        child = self.children[name]
        if child.returncode is None:
            os.kill(child.pid, sig)
        return child

    def stop(self, name, grace_s=None):
        """SIGINT, wait, then SIGKILL: the child's process group, started by us."""
        child = self.children[name]
        if child.returncode is not None:
            return child.returncode
        grace = self.grace_s if grace_s is None else grace_s
        try:
            os.killpg(child.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            child.proc.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            try:
                os.killpg(child.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            child.proc.wait(timeout=5.0)
        return child.returncode

    def stop_all(self, grace_s=None, first=(), first_grace_s=None):
        """Stop every child, in reverse start order: the others together within about ``grace_s``.

        ``first``: names of children stopped one by one, each waited for (``first_grace_s`` each,
        default ``grace_s``, then SIGKILL), before the others: the observers (a recorder, a
        console), so a recording closes while the graph still runs and does not end with the
        graph's own shutdown (a servo gone before the sim latches "no valve command" in the sim's
        last samples). The whole takes up to len(first) x ``first_grace_s`` + ``grace_s``.
        """
        grace = self.grace_s if grace_s is None else grace_s
        grace_first = grace if first_grace_s is None else first_grace_s
        for name in first:
            if name in self.children:
                self.stop(name, grace_s=grace_first)
        running = [c for c in reversed(list(self.children.values())) if c.returncode is None]
        for child in running:
            try:
                os.killpg(child.pid, signal.SIGINT)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace
        for child in running:
            try:
                child.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        for child in running:
            if child.returncode is None:
                try:
                    os.killpg(child.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                child.proc.wait(timeout=5.0)
        return {c.name: c.returncode for c in self.children.values()}

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop_all()
        return False
