"""Timing overload (docs/faults.md): late samples are reported and, past timeouts.late_cycles in a row, stop safely.

The graph: sim (realtime, 100 Hz) + servo + admittance.  A cycle is late when it starts more
than 1.5 periods after the previous one (the sim's criterion); the sim logs it (throttled,
"late control cycle: .. ms since the previous") and its sample stamps show it.  Ten in a row
(timeouts.late_cycles, config/safety.yaml) latch "10 late cycles in a row" and the valves ramp
to the float value.

- CPU hog: one busy-loop child process per core (bounded to 4 s, killed by PID at the end),
  the graph at normal scheduling (at its real-time priority the sim is not late against them),
  the sim put at the lowest CPU priority (nice 19, for the process and its scheduling
  autogroup: the launcher starts each child in a session of its own, and with sched_autogroup
  the CPU is shared between sessions first) just before they start.  At normal priority the
  sim's cycles stay on time against two hogs (measured: one late sample in 4 s).  At nice 19
  it is late often (measured 13-22 late samples in 4 s), but not reliably ten in a row:
  asserted is the report (the sim's throttled "late control cycle" warning, with its count)
  and, when the overload does latch (on this loaded machine
  sometimes, through the command watchdog: a cycle more than 50 ms late finds the last command
  older than timeouts.command, and that check comes first), a controlled stop.
- Deterministic overrun: the sim's fault-injection parameter inject_cycle_delay_s (added for
  this test, default 0) makes every cycle 15 ms longer, so each starts 20 ms after the previous:
  every cycle late, the latch after ten.
"""
import os
import re
import sys
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter

from pneubot_description.model import RobotModel
from faults_helpers import DT, STOP_TIME, FaultGraph, pid_alive, ramp_report, set_parameters, stamp_s

LATE_CYCLES = 10
HOG_S = 4.0
HOG = ('import os, sys, time\n'
       'os.sched_setaffinity(0, {int(sys.argv[1])})\n'
       'end = time.monotonic() + float(sys.argv[2])\n'
       'while time.monotonic() < end:\n'
       '    pass\n')


@pytest.fixture(scope='module')
def model():
    return RobotModel.load()


def _late_samples(g, t_from, t_to):
    """(count of late samples, longest run of late samples in a row) from the /joint_states stamps."""
    st = np.array([stamp_s(m.header.stamp) for m in g.joints])
    st = st[(st >= t_from) & (st <= t_to)]
    late = np.diff(st) > 1.5 * DT
    run = best = 0
    for x in late:
        run = run + 1 if x else 0
        best = max(best, run)
    return int(late.sum()), best


def _lowest_priority(pid):
    """Nice 19 for the process and for its scheduling autogroup (the launcher starts each child
    in its own session; with sched_autogroup the CPU is shared between sessions first, so a
    process's own nice value alone does not make it lose to a hog in another session)."""
    os.setpriority(os.PRIO_PROCESS, pid, 19)
    try:
        with open(f'/proc/{pid}/autogroup', 'w', encoding='ascii') as f:
            f.write('19')
    except OSError:
        pass                                   # no autogroups: the process's nice value is enough


def _check_late_stop(g, t_start, label, reasons=(f'{LATE_CYCLES} late cycles in a row',)):
    """The latch, its reason, and the controlled stop measured from /valve_state."""
    stop = g.first_status_after(t_start)
    assert stop is not None, f'{label}: no stop'
    _, _, reason, source, t_latch = stop
    g.wait(lambda: stamp_s(g.valve[-1].header.stamp) > t_latch + STOP_TIME + 0.1, 10.0, 'the ramp')
    ramp = ramp_report(g.valve, t_latch, g.float_value)
    n_late, run = _late_samples(g, t_start - 0.05, t_latch + 1e-6)
    late_logged = [ln for ln in g.launcher.output('sim') if 'late control cycle' in ln]
    print(f'{label}: latched {(t_latch - t_start) * 1e3:.0f} ms after the overload began: {reason!r} from '
          f'{source}; {n_late} late samples before it ({run} in a row), cycles up to '
          f'{ramp["late"] * 1e3:.0f} ms apart; ramp over {ramp["n_ramp"]} samples, largest per-sample change '
          f'{np.round(ramp["max_step"] * 1e3, 2)} mV (bounds from the cycle spacing: tightest '
          f'{np.max(ramp["steps"] - ramp["bounds"]) * 1e3:+.2f} mV over); sim log: {late_logged[:1]}')
    assert any(r in reason for r in reasons), reason
    if 'late cycles' in reason:
        assert source == 'timing'
        assert run >= LATE_CYCLES - 1      # the samples show the run (the latching cycle has no sample after)
    assert n_late >= 1 and late_logged     # the late samples are reported
    assert np.all(ramp['steps'] <= ramp['bounds'] + 2e-4)
    assert ramp['t_safe'] is not None and ramp['t_safe'] - t_latch <= STOP_TIME + ramp['dt_max'] + 1e-6
    return t_latch - t_start


def test_cpu_hog_on_both_cores_makes_late_samples_reported_and_any_stop_safe(launcher, ros_context, model):
    # At the control priority (SCHED_FIFO, what ./pneubot up uses) the sim is not late against two
    # hogs, whatever its nice value (0 late cycles in 4 s here): the overload needs normal scheduling.
    launcher.env['PNEUBOT_RT'] = '0'
    g = FaultGraph(launcher, ros_context, name='fault_hog_watcher', model=model)
    hogs = []
    try:
        g.start_graph(names=('sim', 'servo', 'admittance'), node_params={'servo': ['controller:=pid']})
        g.stable_ok(therapy=False)
        t_before = time.time()
        g.spin_for(1.0)
        before = _late_samples(g, t_before, time.time())
        len_before = len(g.launcher.output('sim'))
        old_totals = [int(m[1]) for m in (re.search(r'(\d+) late since start', ln)
                                          for ln in g.launcher.output('sim')) if m]
        late_before = max(old_totals) if old_totals else 0
        _lowest_priority(g.launcher.children['sim'].pid)
        t_hog = time.time()
        for cpu in range(min(2, os.cpu_count() or 1)):
            hogs.append(g.launcher.start(f'hog{cpu}', [sys.executable, '-c', HOG, str(cpu), str(HOG_S)]))
        g.w.spin_until(lambda: g.first_status_after(t_hog) is not None, HOG_S)
        t_end = time.time()
        for child in hogs:
            g.launcher.kill(child.name)
            child.proc.wait(timeout=5.0)
        assert all(not pid_alive(c.pid) for c in hogs)
        g.spin_for(0.5)
        # Seen by this process (starved too: a sample it lost looks like a late one, so this is
        # an upper bound), and counted by the sim itself (its throttled warning carries the total).
        during = _late_samples(g, t_hog - 0.05, t_end + 0.5)
        lines = g.launcher.output('sim')[len_before:]
        logged = [ln for ln in lines if 'late control cycle' in ln]
        totals = [int(m[1]) for m in (re.search(r'(\d+) late since start', ln) for ln in logged) if m]
        counted = (max(totals) - late_before) if totals else 0
        stop = g.first_status_after(t_hog)
        print(f'CPU hog x{len(hogs)} for up to {HOG_S:g} s, sim at nice 19: the sim counted at least '
              f'{counted} late cycles ({len(logged)} throttled warnings); the test saw {during[0]} late or '
              f'lost samples ({during[1]} in a row) in {t_end - t_hog:.1f} s, against {before[0]} in the '
              f'second before; stop: {stop[2] if stop else None!r}')
        assert logged and counted >= 1                   # the graph reports the late samples
        if stop is not None:                              # and a stop, if the overload caused one, is safe
            _check_late_stop(g, t_hog, f'CPU hog x{len(hogs)} (sim at nice 19)',
                             reasons=(f'{LATE_CYCLES} late cycles in a row', 'no valve command'))
        assert all(g.launcher.alive(n) for n in ('sim', 'servo', 'admittance'))
    finally:
        for child in hogs:
            if child.returncode is None:
                g.launcher.kill(child.name)
        g.close()


def test_overrunning_cycles_latch_after_late_cycles_in_a_row(launcher, ros_context, model):
    g = FaultGraph(launcher, ros_context, name='fault_overrun_watcher', model=model)
    try:
        g.start_graph(names=('sim', 'servo', 'admittance'), node_params={'servo': ['controller:=pid']})
        for attempt in range(5):
            g.stable_ok(therapy=False)
            t_set = time.time()
            res = set_parameters(g.w, 'pneubot_sim', [Parameter('inject_cycle_delay_s', Parameter.Type.DOUBLE, 0.015)])
            assert res and res[0].successful, res
            g.wait(lambda: g.first_status_after(t_set) is not None, 5.0, 'the late-cycle stop')
            if 'late cycles' in g.first_status_after(t_set)[2]:
                break
            print(f'attempt {attempt}: another stop first ({g.first_status_after(t_set)[2]!r}); again')
            assert set_parameters(g.w, 'pneubot_sim', [Parameter('inject_cycle_delay_s', Parameter.Type.DOUBLE, 0.0)])
        latency = _check_late_stop(g, t_set, 'cycles overrun by 15 ms')
        # Ten cycles of 20 ms: about 200 ms after the first late one.
        assert LATE_CYCLES * 1.5 * DT < latency < 3 * LATE_CYCLES * 2 * DT
        # The cause gone, the reset is accepted.
        res = set_parameters(g.w, 'pneubot_sim', [Parameter('inject_cycle_delay_s', Parameter.Type.DOUBLE, 0.0)])
        assert res and res[0].successful
        g.spin_for(0.3)
        g.reset_to_ok()
    finally:
        g.close()
