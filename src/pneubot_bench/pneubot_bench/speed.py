"""Experiment 7: simulation speed, the batch API's and the lockstep graph's real-time factors."""
from __future__ import annotations

import math
import os
import time

import numpy as np

from pneubot_bench.live_graph import LiveGraph, graph_nodes, stamp_ns
from pneubot_bench.loops import TrackingLoop, extend_retract
from pneubot_bench.results import Check, Experiment, Row, fmt

__all__ = ['exp_speed']


def _batch_rtf(bench, repeats=3, duration_s=10.0):
    """Real-time factor of the batch API: plant + servo (PID) + IK of the moving reference."""
    from pneubot_sim.batch import run_scenario
    _, ref_fn = extend_retract(bench, 1, 0.0)
    rtf, cpu_rtf = [], []
    for _ in range(repeats):
        loop = TrackingLoop(bench.model, bench.servo_config(controller='pid'), ref_fn)
        plant = bench.plant()
        c0 = time.process_time()
        out = run_scenario(plant, loop, duration_s)
        cpu = time.process_time() - c0
        rtf.append(duration_s / out['wall_s'])
        cpu_rtf.append(duration_s / max(cpu, 1e-9))
    return rtf, cpu_rtf


def _lockstep_rtf(bench, rate_hz, window_s):
    from sensor_msgs.msg import JointState
    with LiveGraph(bench, f'lockstep-{rate_hz:g}hz', graph_nodes(bench, rate_hz, lockstep=True)) as g:
        g.bring_up()
        stamps = []
        g.node.create_subscription(JointState, 'joint_states',
                                   lambda m: stamps.append((stamp_ns(m.header.stamp) * 1e-9, time.monotonic())), 200)
        g.watcher.spin_for(1.0)
        n0 = len(stamps)
        g.watcher.spin_for(window_s)
        sel = stamps[n0:]
    if len(sel) < 2:
        return math.nan
    return (sel[-1][0] - sel[0][0]) / (sel[-1][1] - sel[0][1])


def exp_speed(bench):
    """Experiment 7: batch real-time factor (best of three) and the lockstep graph's."""
    exp = Experiment(7, 'Simulation speed')
    rtf, cpu_rtf = _batch_rtf(bench, repeats=3, duration_s=5.0 if bench.quick else 10.0)
    window = 8.0 if bench.quick else 15.0
    bench.say(f'  lockstep graph at 100 Hz for {window:g} s')
    lock = _lockstep_rtf(bench, 100.0, window)
    exp.data = {'batch_rtf_wall': rtf, 'batch_rtf_cpu': cpu_rtf, 'lockstep_rtf_100hz': lock,
                'load_average': os.getloadavg()}
    best = max(rtf)
    exp.rows = [
        Row('batch real-time factor, best / median of 3 (wall)', f'{fmt(best)} / {fmt(float(np.median(rtf)))}',
            'README: 26-33 (calibration runs)',
            Check('batch real-time factor (best of 3)', best, '>=', 20.0, timing=True)),
        Row('batch real-time factor, CPU time (median)', fmt(float(np.median(cpu_rtf)))),
        Row('lockstep graph real-time factor, 100 Hz (4 node processes)', fmt(lock)),
    ]
    exp.notes.append('Batch scenario: plant (1 kHz physics, 100 Hz control) + servo (PID) + inverse kinematics of the '
                     'moving reference each sample, one core; best of three runs (the others measure the '
                     'machine\'s other load as much as the code). Lockstep: sim, servo, admittance, trajectory, '
                     'each its own process, simulated seconds per wall second.')
    if 'impedance_rtf' in bench.shared:
        exp.rows.append(Row('batch real-time factor, impedance loop of experiment 5 (mean)',
                            fmt(bench.shared['impedance_rtf'])))
    return exp
