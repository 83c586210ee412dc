"""Real-time scheduling of a control process: SCHED_FIFO for every thread, memory locked.

ROS-free (os and ctypes only). The control processes (sim or driver, servo,
admittance) call :func:`make_realtime` before ``rclpy.init`` so that the DDS
threads created afterwards inherit the policy, and once more after the node is
built to catch any thread started in between; the trajectory, recorder, console
and tools stay at normal priority (docs/design.md, "Runtime").

Linux lets a process use SCHED_FIFO when it runs as root (CAP_SYS_NICE) or when
its user has an rtprio limit, as ros2_control's documentation sets up::

    # /etc/security/limits.d/pneubot-realtime.conf
    @realtime  -  rtprio   99
    @realtime  -  memlock  unlimited

    sudo groupadd -f realtime && sudo usermod -aG realtime $USER   # then log in again

The kernel's RT throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 0.95 s of
every second by default) keeps a runaway real-time thread from freezing the
machine.

Example
-------
>>> problem = make_realtime(CONTROL_PRIORITY)      # doctest: +SKIP
>>> problem is None                                 # doctest: +SKIP
True
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os
from dataclasses import dataclass

__all__ = ['CONTROL_PRIORITY', 'RECORDER_PRIORITY', 'RealtimeStatus', 'make_realtime', 'thread_policies',
           'HOW_TO_ALLOW']

# SCHED_FIFO priority of the control processes (1-99; ros2_control's controller manager uses 50).
# One priority for all three: a cycle is short, and FIFO threads of equal priority run until they
# block, so none of them starves another.
CONTROL_PRIORITY = 50
# The recorder: above every normal process (a starved recorder lost samples), below the control loop.
RECORDER_PRIORITY = 20

HOW_TO_ALLOW = ('run as root, or give your user an rtprio limit: a line "@realtime - rtprio 99" in '
                '/etc/security/limits.d/, the user in group realtime, then log in again')

_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass
class RealtimeStatus:
    """What :func:`make_realtime` achieved: the threads switched, and what it could not do."""

    priority: int
    threads: int = 0
    locked_memory: bool = False
    problem: str | None = None      # one line, None when SCHED_FIFO is in force on every thread

    def line(self, name):
        """The one-line notice a node prints."""
        if self.problem is None:
            return (f'{name}: SCHED_FIFO priority {self.priority} on {self.threads} thread(s)'
                    + (', memory locked' if self.locked_memory else ''))
        return f'{name}: normal priority ({self.problem})'


def _tids():
    try:
        return [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        return [0]


def make_realtime(priority: int = CONTROL_PRIORITY, lock_memory: bool = True) -> RealtimeStatus:
    """Put every thread of this process on SCHED_FIFO at ``priority``; lock its memory.

    Threads created later inherit the policy of the thread that creates them, so calling this
    before ``rclpy.init`` covers the DDS threads; call it again afterwards for any thread
    started in between. Never raises: what failed is in the returned status.

    Parameters
    ----------
    priority : int
        SCHED_FIFO priority, 1 to 99.
    lock_memory : bool
        Also ``mlockall(MCL_CURRENT | MCL_FUTURE)``, so no page of the process is swapped out
        or faulted in lazily during a cycle.
    """
    if not 1 <= int(priority) <= 99:
        raise ValueError(f'real-time priority = {priority}: allowed 1 to 99 (SCHED_FIFO)')
    status = RealtimeStatus(priority=int(priority))
    param = os.sched_param(int(priority))
    for tid in _tids():
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, param)
            status.threads += 1
        except PermissionError:
            status.problem = f'SCHED_FIFO not allowed for this user; to allow it, {HOW_TO_ALLOW}'
            break
        except OSError as exc:       # a thread that ended meanwhile, or no RT support at all
            if exc.errno != 3:       # ESRCH
                status.problem = f'SCHED_FIFO failed: {exc}'
                break
    if lock_memory and status.problem is None:
        libc = ctypes.CDLL(ctypes.util.find_library('c'), use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            status.locked_memory = True
    return status


def thread_policies(pid: int | str = 'self') -> list:
    """(tid, policy name, priority) of every thread of a process, from /proc (for tests and status)."""
    names = {os.SCHED_OTHER: 'SCHED_OTHER', os.SCHED_FIFO: 'SCHED_FIFO', os.SCHED_RR: 'SCHED_RR',
             getattr(os, 'SCHED_BATCH', 3): 'SCHED_BATCH', getattr(os, 'SCHED_IDLE', 5): 'SCHED_IDLE'}
    out = []
    for tid in sorted(int(t) for t in os.listdir(f'/proc/{pid}/task')):
        try:
            policy = os.sched_getscheduler(tid)
            prio = os.sched_getparam(tid).sched_priority
        except OSError:
            continue
        out.append((tid, names.get(policy, str(policy)), prio))
    return out
