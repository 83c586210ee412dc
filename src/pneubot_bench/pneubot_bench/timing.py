"""Experiment 6: timing of the live graph (realtime, every node its own process)."""
from __future__ import annotations

import math
import os
import shutil
import time

from pneubot_bench.context import pyplot, save_figure
from pneubot_bench.live_graph import GRAPH_NODES, RelayPair, relay_domain, timing_run
from pneubot_bench.results import Check, Experiment, Row, fmt

__all__ = ['CPU_RATIO_FLOOR', 'exp_timing']


def _relay_cpu(bench, seconds):
    """CPU (% of one core) of a bare rclpy JointState relay pair at 100 Hz alone (:class:`RelayPair`)."""
    with RelayPair(bench, relay_domain(bench)) as pair:
        pair.settle()
        c0, w0 = pair.cpu_seconds(), time.monotonic()
        time.sleep(seconds)
        c1, w1 = pair.cpu_seconds(), time.monotonic()
    return 100.0 * (c1 - c0) / (w1 - w0)


RT_P99_FLOOR_MS = 4.0        # round trip at the sim, 100 Hz (docs/design.md, "Runtime")
CPU_RATIO_FLOOR = 2.2        # the four graph nodes' CPU against a bare relay pair's, 100 Hz
TIMING_250_S = 60.0          # s of the 250 Hz window in the full run


def _timing_rows(exp, tag, s, rate, floors):
    """The rows of one timing run; ``floors``: this run is the one the floors judge."""
    sim = s.get('sim', {})
    if sim.get('samples', 0) < 10:
        exp.rows.append(Row(f'{tag}: samples received', str(sim.get('samples', 0)), '',
                            Check(f'{tag} samples received', 0, '>', 0) if floors else None))
        return
    per, rt = sim['period_ms'], sim['round_trip_ms']
    exp.rows.append(Row(f'{tag}: sim loop period p50 / p99 / max (ms)',
                        f'{fmt(per["p50"])} / {fmt(per["p99"])} / {fmt(per["max"])}', f'{1e3 / rate:g}'))
    exp.rows.append(Row(f'{tag}: missed samples, at the sim (skipped + command after the next sample) (%)',
                        f'{fmt(sim["missed_pct"])} ({sim["skipped"]} + {sim["unanswered"]} of {sim["expected"]}'
                        + (f'; {sim["lost_at_observer"]} lost by the bench process, not judged'
                           if sim.get('lost_at_observer') else '') + ')',
                        '0', Check(f'missed samples, {tag}', sim['skipped'] + sim['unanswered'], '<=', 0, '',
                                   timing=True) if floors else None))
    exp.rows.append(Row(f'{tag}: round trip at the sim, sample → command p50 / p99 / max (ms)',
                        f'{fmt(rt["p50"])} / {fmt(rt["p99"])} / {fmt(rt["max"])}',
                        f'≤ {RT_P99_FLOOR_MS:g} (p99)',
                        Check(f'round trip p99 at the sim, {tag}', rt['p99'], '<=', RT_P99_FLOOR_MS, 'ms',
                              timing=True) if floors and rate == 100.0 else None))
    lat = s.get('latency_ms')
    if lat:
        exp.rows.append(Row(f'{tag}: round trip through the bench process p50 / p99 (ms)',
                            f'{fmt(lat["p50"])} / {fmt(lat["p99"])}'))
    cpu = s['cpu_pct']
    graph = sum(v for n, v in cpu.items() if n in GRAPH_NODES)
    exp.rows.append(Row(f'{tag}: CPU per node (% of one core)',
                        ', '.join(f'{n.replace("pneubot_", "")} {fmt(v, 2)}' for n, v in cpu.items())
                        + f'; graph {fmt(graph, 3)}'))
    stops = [e['reason'] for e in s['safety_events'] if e['state'] == 2]
    exp.rows.append(Row(f'{tag}: protective stops during the window', str(len(stops)) + (
        f' ({"; ".join(sorted(set(stops)))})' if stops else '')
        + ('' if s.get('ok_at_start') else '; latched at its start'), '0',
        Check(f'protective stops, {tag}', len(stops) + (0 if s.get('ok_at_start') else 1), '<=', 0, '',
              timing=True) if floors else None))
    for note in s.get('graph_notes', []):
        exp.notes.append(f'{tag}: {note}')


PAGE_TAG = '100 Hz, console page open'
PAGE_WORSE_FLOOR = 1.10      # the loop's round trip p99 with a page open / closed, same graph


def _console_missing():
    """Why the run with a console page cannot be made here (no browser, no playwright), or None."""
    from pneubot_console.headless import BrowserMissing, check_chromium
    try:
        check_chromium()
    except BrowserMissing as err:
        return str(err)
    return None


def _page_rows(exp, with_page):
    """The loop with the console's page open against closed, in the same graph (alternating segments)."""
    page = with_page.get('page', {})
    split = with_page.get('page_split')
    console_pct = fmt(with_page['cpu_pct'].get('pneubot_console', math.nan), 2)
    if split is None or not split['open']['segments'] or not split['closed']['segments']:
        why = f'page not open: {page.get("error", "no segments")}'
        exp.rows.append(Row('100 Hz with the console page open: round trip p99 with / without (same graph)',
                            f'not measured ({why}); console CPU {console_pct} %', f'≤ {PAGE_WORSE_FLOOR:g}',
                            Check('round trip p99 with a console page / without', math.inf, '<=',
                                  PAGE_WORSE_FLOOR, 'x', timing=True)))
        return
    opened, closed = split['open'], split['closed']
    rt1, rt0 = opened['round_trip_ms']['p99'], closed['round_trip_ms']['p99']
    ratio = rt1 / rt0 if rt0 > 0 else math.inf
    live = sum(seg['live_messages'] for seg in page['segments'])
    n = opened['segments'] + closed['segments']
    exp.rows.append(Row(f'100 Hz with the console page open: round trip p99 with / without (one graph, {n} '
                        f'segments of {fmt(opened["seconds"] / opened["segments"])} s, closed and open in turn)',
                        f'{fmt(ratio)} ({fmt(rt1)} / {fmt(rt0)} ms; {opened["round_trip_ms"]["n"]} / '
                        f'{closed["round_trip_ms"]["n"]} commands); console CPU {console_pct} %; the page: '
                        f'{live} live messages in {fmt(opened["seconds"])} s open '
                        f'({fmt(live / opened["seconds"] if opened["seconds"] > 0 else 0.0)} Hz)',
                        f'≤ {PAGE_WORSE_FLOOR:g}', Check('round trip p99 with a console page / without', ratio, '<=',
                                                        PAGE_WORSE_FLOOR, 'x', timing=True)))
    missed1 = opened['skipped'] + opened['unanswered']
    missed0 = closed['skipped'] + closed['unanswered']
    exp.rows.append(Row('100 Hz with the console page open: missed samples with / without (same graph)',
                        f'{missed1} / {missed0}', '0',
                        Check('missed samples with a console page open', missed1, '<=', 0, '', timing=True)))


PROFILED_TAG = '100 Hz, profiled'


def _profile_rows(exp, stats, folder):
    """One row per graph node: its threads' CPU and the split of its spinning thread's (profile_split)."""
    from pneubot_bench.profile_split import split
    for name in GRAPH_NODES:
        path = os.path.join(folder, f'{name}.prof')
        threads = stats.get('threads', {}).get(name)
        if not os.path.exists(path) or threads is None:
            exp.rows.append(Row(f'{PROFILED_TAG}: where {name}\'s CPU goes', 'no profile written', ''))
            continue
        parts, total = split(path)
        shares = ', '.join(f'{k} {100.0 * v / total:.0f} %' for k, v in parts.items()
                           if total > 0 and v > 0.005 * total)
        exp.rows.append(Row(f'{PROFILED_TAG}: where {name}\'s CPU goes (% of one core; shares of its spinning '
                            'thread)', f'spinning thread {fmt(threads["main"], 2)}, other threads '
                            f'{fmt(threads["others"], 2)}; {shares}', ''))
    exp.notes.append(f'{PROFILED_TAG} (--profile): the graph again, each node profiled on its spinning thread\'s '
                     'CPU clock (PNEUBOT_PROFILE_DIR, the profiles in profiles/, over the whole spin); cProfile '
                     'adds to every Python call, so the Python shares are over-stated, and it does not see numpy '
                     'operators, ufuncs or pinocchio calls apart from the code that makes them ("ours"). '
                     '"executor" is rclpy\'s C++ executor with the take and conversion of each message it '
                     'delivers; "publish" the conversion, serialisation and UDP sends; "messages" the message '
                     'classes\' Python; "other" built-ins (pneubot_bench.profile_split).')


def exp_timing(bench):
    """Experiment 6: realtime graph timing at 100 Hz (and 250 Hz in the full run), each node its own process."""
    exp = Experiment(6, 'Timing of the live graph (realtime, one process per node)')
    bench.say(f'  bare relay pair (default executor) at 100 Hz for {bench.timing_s:g} s')
    relay = _relay_cpu(bench, bench.timing_s)
    runs = [('100 Hz', 100.0, bench.timing_s, True, None)]
    missing = _console_missing()
    if missing is None:
        runs += [(PAGE_TAG, 100.0, bench.timing_s, True, None)]
    else:
        exp.notes.append(f'{PAGE_TAG}: not run ({missing})')
    if not bench.quick:
        runs += [('250 Hz', 250.0, TIMING_250_S, True, None),
                 ('100 Hz, old settings', 100.0, bench.timing_s, False, 'default')]
    if bench.profile:
        runs += [(PROFILED_TAG, 100.0, bench.timing_s, True, None)]
        shutil.rmtree(os.path.join(bench.out, 'profiles'), ignore_errors=True)   # no earlier run's profile
    res = {}
    for tag, rate, secs, rt, executor in runs:
        how = 'events executor, SCHED_FIFO' if rt else 'default executor, normal priority'
        page = tag == PAGE_TAG
        bench.say(f'  realtime graph at {rate:g} Hz for {secs:g} s ({how}'
                  + ('; the console running, its page open in headless chromium' if page else '') + ')')
        # The CPU ratio's runs have the relay pair beside them, timed over the same window: the
        # machine's speed moved by a third between 5 s windows of one steady graph here.
        res[tag] = timing_run(bench, rate, secs, stop_trials=bench.stop_trials if tag == '100 Hz' else 0,
                               realtime=rt, executor=executor, tag='-page' if page else ('' if rt else '-old'),
                               page=page, relay=tag in ('100 Hz', '100 Hz, old settings'),
                               profile_dir=os.path.join(bench.out, 'profiles') if tag == PROFILED_TAG else None)
        if 'stop_trials' in res[tag]:
            bench.shared['stop_trials'] = res[tag].pop('stop_trials')
    strip = lambda d: {k: (strip(v) if isinstance(v, dict) else v) for k, v in d.items()  # noqa: E731
                       if not k.endswith('_all_ms')}
    exp.data = {tag: strip(s) for tag, s in res.items()}
    exp.data['relay_pair_cpu_pct'] = relay
    if 250.0 in bench.shared.get('models', {}):
        exp.data['models_250hz'] = bench.shared['models'][250.0]
    for tag, rate, _, rt, _ in runs:
        if tag == PROFILED_TAG:
            _profile_rows(exp, res[tag], os.path.join(bench.out, 'profiles'))
        else:
            _timing_rows(exp, tag, res[tag], rate, floors=rt)
    if PAGE_TAG in res:
        _page_rows(exp, res[PAGE_TAG])
    graph = {tag: sum(v for n, v in s['cpu_pct'].items() if n in GRAPH_NODES) for tag, s in res.items()}
    beside = res['100 Hz'].get('relay_cpu_pct', math.nan)
    ratio = graph['100 Hz'] / beside if beside > 0 else math.inf
    alone = graph['100 Hz'] / relay if relay > 0 else math.inf
    old = ''
    if '100 Hz, old settings' in graph and res['100 Hz, old settings'].get('relay_cpu_pct', 0.0) > 0:
        old_beside = res['100 Hz, old settings']['relay_cpu_pct']
        old = (f'; old settings {fmt(graph["100 Hz, old settings"] / old_beside)} '
               f'({fmt(graph["100 Hz, old settings"], 3)} % / {fmt(old_beside, 3)} %)')
    exp.rows.append(Row('100 Hz: CPU of the four graph nodes / a bare relay pair beside them (same window)',
                        f'{fmt(ratio)} ({fmt(graph["100 Hz"], 3)} % / {fmt(beside, 3)} %; the pair alone, '
                        f'before the graph: {fmt(relay, 3)} %, {fmt(alone)} x)' + old,
                        f'≤ {CPU_RATIO_FLOOR:g}', Check('graph CPU / relay pair CPU, 100 Hz', ratio, '<=',
                                                      CPU_RATIO_FLOOR, 'x', timing=True)))
    sp = bench.servo_params()
    shipped = sp['controller'] + (f' {sp["pole_placement"]["pole_re"]}±{sp["pole_placement"]["pole_im"]}i'
                                  if sp['controller'] == 'pole_placement' else '')
    exp.notes.append(
        f'Nodes: sim (patient pushing in a circle, ±8 N), servo (shipped config: {shipped}), admittance '
        '(K = C = 50), trajectory (extend and retract, started), each from its runner script, the control '
        'processes (sim, servo, admittance) at SCHED_FIFO on the events executor unless "old settings" '
        '(rclpy\'s default executor, normal priority, as before this change). Missed samples and the '
        'round trip are the sim\'s own: each /valve_state carries the time from publishing the previous '
        'sample to the arrival of its command, NaN when it came after the next sample. In that window the '
        'bench subscribes to nothing per sample but /valve_state, so the CPU figures are the graph\'s own (a '
        'monitor on /joint_states and /valve_command costs the sim and the servo a reader each, which the '
        'relay pair does not have); afterwards, for at most 5 s, it times the commands it receives itself '
        '(its own executor delay included: "through the bench process").')
    exp.notes.append('The relay pair: pneubot_session.relay, a timer publisher and a subscriber that republishes '
                     'each JointState, rclpy.spin on the default executor, normal priority, 100 Hz, on ROS domain '
                     f'{relay_domain(bench)} (next to the graph\'s). The ratio\'s figure is the pair running '
                     'beside the graph, timed over the same window, so that both see the same machine: the CPU of '
                     'one steady graph moved between 27 % and 46 % from one 5 s window to the next here (every '
                     'node alike, the machine\'s speed). The pair alone, just before the graph, is given beside it.')
    exp.notes.append('At 250 Hz the sim runs a temporary copy of config/sim.yaml with control_rate_hz 250, and the '
                     'servo the pole-placement models of config/servo.yaml converted to 0.004 s by '
                     'pneubot_control.sysid.resample_model (pole_placement.sample_time 0.004), or, where a model '
                     'has no continuous equivalent (a B root on the negative real axis), identified on the sim '
                     'at 250 Hz (data: models_250hz, "how").')
    exp.notes.append('Timings were taken on a 2-core machine shared with other work: compare the ratios within '
                     'one run; the absolute figures move from day to day.')
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for tag, s in res.items():
        if tag == PROFILED_TAG:
            continue            # its timing is the profiler's as much as the graph's
        sim = s.get('sim', {})
        if sim.get('round_trip_all_ms'):
            axes[0].hist(sim['round_trip_all_ms'], bins=80, histtype='step', label=tag, density=True)
            axes[1].hist(sim['period_all_ms'], bins=80, histtype='step', label=tag, density=True)
    axes[0].set_xlabel('sample → valve command round trip at the sim (ms)')
    axes[1].set_xlabel('sim loop period (ms)')
    for ax in axes:
        ax.set_yscale('log')
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    exp.figures.append(save_figure(bench, fig, 'fig_timing.png'))
    return exp
