"""The benchmark's floor logic, its signal figures, and one fast experiment on the simulator."""
import math

import numpy as np
import pytest

from pneubot_bench.context import Bench
from pneubot_bench.loops import ImpedanceLoop
from pneubot_bench.paper_experiments import exp_identification
from pneubot_bench.results import BenchError, Check, Experiment, Row, exit_code, render_table
from pneubot_bench.signals import hf_rms


@pytest.mark.parametrize('value, op, limit, passed', [
    (1.99, '<=', 2.0, True), (2.0, '<=', 2.0, True), (2.01, '<=', 2.0, False),
    (0.1, '<', 0.1, False), (0.0999, '<', 0.1, True),
    (3.0, '>=', 3.0, True), (2.99, '>=', 3.0, False), (20.0, '>', 20.0, False),
    (math.nan, '<=', 5.0, False), (math.inf, '>=', 20.0, False), (None, '<=', 5.0, False),   # not measured: not met
])
def test_a_check_passes_exactly_when_the_value_meets_its_floor(value, op, limit, passed):
    c = Check('figure', value, op, limit, 'mm')
    assert c.passed is passed
    assert c.verdict == ('PASS' if passed else 'FAIL')


def test_a_check_refuses_an_unknown_comparison():
    with pytest.raises(BenchError, match="op = '=='"):
        Check('figure', 1.0, '==', 1.0)


def test_one_failed_floor_makes_the_exit_code_non_zero_and_shows_fail_with_the_numbers():
    ok = Experiment(1, 'one', rows=[Row('a', '1.0', '', Check('a', 1.0, '<=', 2.0, 'points'))])
    bad = Experiment(2, 'two', rows=[Row('b', '7.3', '5', Check('worst error', 7.3, '<=', 5.0, 'mm')),
                                     Row('c', 'info only')])
    skipped = Experiment(8, 'eight', skipped='full run only')
    assert exit_code([ok, skipped]) == 0
    assert exit_code([ok, bad, skipped]) == 1
    table = render_table([ok, bad, skipped])
    line = [ln for ln in table.splitlines() if ln.startswith('| 2 | b ')][0]
    assert '7.3' in line and '<= 5.00 mm' in line and line.rstrip().endswith('FAIL |')
    assert 'skipped: full run only' in table
    assert render_table([ok], markdown=False).splitlines()[2].rstrip().endswith('PASS')


def test_high_frequency_rms_keeps_chatter_and_drops_the_slow_signal():
    t = np.arange(0.0, 4.0, 0.01)
    assert hf_rms(np.sin(2 * np.pi * 25.0 * t), 0.01) == pytest.approx(1 / math.sqrt(2), rel=0.02)
    assert hf_rms(np.sin(2 * np.pi * 1.0 * t), 0.01) < 0.01


@pytest.fixture(scope='module')
def bench(tmp_path_factory):
    return Bench(quick=True, out=str(tmp_path_factory.mktemp('bench')), seed=0)


def test_identification_experiment_recovers_the_papers_joint3_model(bench):
    exp = exp_identification(bench)
    print({k: exp.data[k] for k in ('a1', 'a2', 'b2')})
    assert exp.data['a1'] == pytest.approx(-1.76, abs=0.03)
    assert exp.data['a2'] == pytest.approx(0.76, abs=0.03)
    assert exp.data['b2'] == pytest.approx(0.0845, rel=0.10)
    assert [c.passed for c in exp.checks] == [True, True, True]
    assert (bench.figures_dir and exp.figures == ['fig_identification.png'])


def test_impedance_loop_renders_a_spring_under_a_constant_push(bench):
    """K = 100 N/m, C = 50 N·s/m, 10 N along task y: the end-point settles 0.10 m further out."""
    from pneubot_sim.batch import run_scenario
    model = bench.model
    plant = bench.plant({'crosstalk_enabled': False})
    hold = np.asarray(model.home_xy, dtype=float)
    loop = ImpedanceLoop(model, bench.servo_config(controller='pole_placement'), 100.0, 50.0, plant.dt_control,
                         lambda t: hold, 0.5, bench.mapping)
    push = np.array([0.0, 10.0, 0.0])
    out = run_scenario(plant, loop, 4.5, extra_force=lambda t: push if t >= 0.5 else np.zeros(3))
    offset = np.array(loop.log['offset'])
    moved = out['endpoint'][-50:].mean(axis=0) - hold
    print(f'offset {offset[-1] * 1e3} mm, end-point moved {moved * 1e3} mm, tare {loop.tare.reason}')
    assert loop.tare.ok
    assert offset[-1, 1] == pytest.approx(0.10, rel=0.03)       # F / K, after 8 time constants C / K
    assert abs(offset[-1, 0]) < 0.005
    assert moved[1] == pytest.approx(offset[-1, 1], abs=0.005)  # the robot follows its offset
    assert abs(moved[0]) < 0.005


def test_sim_loop_stats_does_not_count_what_the_observer_lost_as_skipped():
    from pneubot_bench.signals import sim_loop_stats
    rows = [(k * 0.004, 0.002, 0.004) for k in range(1000)]
    del rows[300:310]                        # ten valve_states this process never got
    del rows[700]                            # and one sample the sim did not take
    rows[500] = (rows[500][0], math.nan, math.nan)      # the command of sample 499 came late
    told = sim_loop_stats(rows, 0.004, lost=10)
    assert (told['expected'], told['skipped'], told['unanswered'], told['lost_at_observer']) == (1000, 1, 1, 10)
    assert told['missed_pct'] == pytest.approx(0.2)
    blind = sim_loop_stats(rows, 0.004)      # without the lost count the losses read as skips
    assert blind['skipped'] == 11


def test_split_loop_stats_pools_the_open_and_the_closed_segments_of_one_run():
    from pneubot_bench.signals import split_loop_stats
    t_start, dt = 1_700_000_000.0, 0.01          # wall-clock stamps, as the realtime sim's
    segments = [{'open': k % 2 == 1, 't0': t_start + k, 't1': t_start + k + 1.0} for k in range(4)]
    rows = []
    for k in range(400):
        t = t_start + k * dt + 1e-6
        opened = int(k * dt) % 2 == 1
        rows.append((t, 0.003 if opened else 0.001, 0.01))
    rows[150] = (rows[150][0], math.nan, math.nan)       # a command after the next sample, page open
    del rows[50:53]                                      # three samples not taken, page closed
    rows.append((t_start + 4.5, 0.05, 0.01))             # after the last segment: in neither
    split = split_loop_stats(rows, dt, segments)
    opened, closed = split['open'], split['closed']
    assert (opened['segments'], closed['segments']) == (2, 2)
    assert opened['seconds'] == pytest.approx(2.0) and closed['seconds'] == pytest.approx(2.0)
    assert (opened['samples'], opened['skipped'], opened['unanswered']) == (200, 0, 1)
    assert (closed['samples'], closed['skipped'], closed['unanswered']) == (197, 3, 0)
    # The first sample of each segment has no round trip of its own in the segment.
    assert opened['round_trip_ms']['n'] == 2 * 99 - 1 and closed['round_trip_ms']['n'] == 2 * 99 - 3
    assert opened['round_trip_ms']['p99'] == pytest.approx(3.0)
    assert closed['round_trip_ms']['max'] == pytest.approx(1.0)   # the late row after the end is in neither


def test_loop_stats_counts_skipped_unanswered_and_late_samples_and_ignores_jitter():
    from pneubot_bench.signals import loop_stats
    dt_ns = 10_000_000
    stamps = [k * dt_ns for k in range(200)]
    stamps[50] += 7_000_000                 # a late callback followed by an on-time one: jitter, not a skip
    del stamps[120]                          # one sample the timer skipped
    samples = [(s, s + 1_000_000) for s in stamps]
    commands = {s: s + 3_000_000 for s in stamps}
    commands[stamps[80]] = stamps[80] + 15_000_000     # answered after the next sample: late
    del commands[stamps[90]]                            # never answered
    st = loop_stats(samples, commands, 0.01)
    assert (st['expected'], st['skipped'], st['unanswered'], st['late']) == (200, 1, 1, 1)
    assert st['missed_pct'] == pytest.approx(100.0 * 2 / 200)
    assert st['latency_ms']['p50'] == pytest.approx(3.0)
    assert st['latency_ms']['max'] == pytest.approx(15.0)
    assert st['one_way_ms']['p50'] == pytest.approx(1.0)
    assert st['period_ms']['max'] == pytest.approx(20.0)     # around the skipped sample
