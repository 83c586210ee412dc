"""./pneubot bench: the paper's experiments on the simulator, and the live graph's timing.

The experiments and their figures of merit: the package's documentation (pneubot_bench/__init__.py)
and bench/README.md.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

from pneubot_bench.assist_experiments import exp_assist
from pneubot_bench.context import DEFAULT_DOMAIN_ID, Bench
from pneubot_bench.endurance import exp_endurance
from pneubot_bench.load import exp_load
from pneubot_bench.mismatch_experiments import exp_mismatch
from pneubot_bench.paper_experiments import (exp_demand_filter, exp_identification, exp_impedance,
                                             exp_linearising, exp_task_space)
from pneubot_bench.results import BenchError, Check, Experiment, Row, exit_code, render_table, write_results
from pneubot_bench.speed import exp_speed
from pneubot_bench.timing import exp_timing

__all__ = ['EXPERIMENTS', 'main']


EXPERIMENTS = {1: exp_linearising, 2: exp_identification, 3: exp_demand_filter, 4: exp_task_space,
               5: exp_impedance, 6: exp_timing, 7: exp_speed, 8: exp_endurance, 9: exp_load, 10: exp_assist,
               11: exp_mismatch}
# Left out of the quick run (the one `./pneubot test` makes) unless named with --only: the grid of
# mismatched plants takes minutes, and its floors for pole placement with integral action do not
# hold yet (README, "Results": one extra sample of valve delay makes that design unstable), which
# the full benchmark reports as FAIL.
FULL_RUN_ONLY = (11,)


def _parse(argv):
    p = argparse.ArgumentParser(prog='pneubot bench', description=__doc__.split('\n')[0])
    p.add_argument('--quick', action='store_true',
                   help='the short run (under 2 minutes; 100 Hz timing only, no recorded sessions)')
    p.add_argument('--out', default=None, help='results folder (default bench/results/<date>[-quick])')
    p.add_argument('--only', default=None, help='comma-separated experiment numbers, e.g. 1,2,5')
    p.add_argument('--seed', type=int, default=0, help='seed of the sensor noise and the PRBS (default 0)')
    p.add_argument('--endurance-s', type=float, default=None,
                   help='simulated s per recorded session of experiment 8 (default 60; the endurance spec says 600)')
    p.add_argument('--timing-s', type=float, default=None, help='s of the timing window (default 30, quick 10)')
    p.add_argument('--stop-trials', type=int, default=None, help='kill -9 trials of the servo (default 3, quick 1)')
    p.add_argument('--load-s', type=float, default=None, help='s of the load test, experiment 9 (default 60, quick 30)')
    p.add_argument('--profile', action='store_true',
                   help='experiment 6 also runs the 100 Hz graph profiled: where each node\'s CPU goes '
                        '(executor, publish, messages, numpy, ours); not used by any floor')
    p.add_argument('--domain-id', type=int, default=DEFAULT_DOMAIN_ID,
                   help=f'ROS_DOMAIN_ID of the bench\'s graphs (default {DEFAULT_DOMAIN_ID})')
    return p.parse_args(argv)


def _choose(only, quick):
    if not only:
        return [n for n in EXPERIMENTS if not (quick and n in FULL_RUN_ONLY)]
    try:
        chosen = sorted({int(x) for x in only.split(',') if x.strip()})
    except ValueError:
        raise BenchError(f'--only = {only!r}: comma-separated numbers from 1 to {max(EXPERIMENTS)}') from None
    bad = [n for n in chosen if n not in EXPERIMENTS]
    if bad or not chosen:
        raise BenchError(f'--only = {only!r}: experiments are numbered 1 to {max(EXPERIMENTS)}')
    return chosen


def main(argv=None):
    """``./pneubot bench [--quick] [--out DIR] [--only N,..]``: run, print the table, write the results."""
    args = _parse(sys.argv[1:] if argv is None else argv)
    try:
        chosen = _choose(args.only, args.quick)
        bench = Bench(quick=args.quick, out=args.out, seed=args.seed, domain_id=args.domain_id,
                      endurance_s=args.endurance_s, timing_s=args.timing_s, stop_trials=args.stop_trials,
                      load_s=args.load_s, profile=args.profile)
    except BenchError as err:
        print(f'pneubot bench: {err}', file=sys.stderr)
        return 2
    os.environ['ROS_DOMAIN_ID'] = str(bench.domain_id)
    from pneubot_common.node_support import use_graph_environment
    use_graph_environment()
    os.makedirs(bench.out, exist_ok=True)
    load_start = os.getloadavg()
    bench.say(f'{"quick" if bench.quick else "full"} run of experiments {", ".join(map(str, chosen))}; '
              f'{os.cpu_count()} cores, load average {load_start[0]:.2f}; results in {bench.out}')
    t_all = time.monotonic()
    done = []
    for i, n in enumerate(chosen, 1):
        fn = EXPERIMENTS[n]
        bench.say(f'[{i}/{len(chosen)}] experiment {n}: {fn.__doc__.split(chr(10))[0].split(": ", 1)[-1].rstrip(".")}')
        t0 = time.monotonic()
        try:
            exp = fn(bench)
        except Exception as exc:        # noqa: BLE001 - one failed experiment must not hide the others
            exp = Experiment(n, fn.__doc__.split('\n')[0])
            exp.rows.append(Row('experiment ran', f'error: {type(exc).__name__}: {exc}', '',
                                Check(f'experiment {n} ran', 0, '>', 0)))
            exp.notes.append(f'error: {type(exc).__name__}: {exc}')
        exp.wall_s = time.monotonic() - t0
        if n == 5 and 'batch_rtf' in exp.data:
            bench.shared['impedance_rtf'] = exp.data['batch_rtf']
        failed = [c for c in exp.checks if not c.passed]
        bench.say(f'    done in {exp.wall_s:.1f} s' + (f' ({exp.skipped})' if exp.skipped else '')
                  + (f'; FAIL: {", ".join(c.name + " " + c.describe() for c in failed)}' if failed else ''))
        done.append(exp)
    total = time.monotonic() - t_all
    path_md, path_json = write_results(bench, done, total, load_start)
    print()
    print(render_table(done, markdown=False))
    print()
    code = exit_code(done)
    n_checks = sum(len(e.checks) for e in done)
    n_fail = sum(1 for e in done for c in e.checks if not c.passed)
    bench.say(f'{n_checks - n_fail} of {n_checks} checks passed in {total:.0f} s; {path_md}, {path_json}')
    return code


if __name__ == '__main__':
    sys.exit(main())
