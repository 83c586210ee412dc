"""The session report: read a recorded session, compute its numbers, draw its figures (no ROS).

``./pneubot report BAG`` where BAG is a session folder (its ``split_NNNN``
bags are read as one session), one split folder, or the ``.mcap``/``.db3`` file
of one. :func:`make_report` reads the session into arrays
(:mod:`~pneubot_session.report_data`), computes its numbers
(:mod:`~pneubot_session.report_numbers`), draws its figures
(:mod:`~pneubot_session.report_figures`: ``task_x.png``, ``task_y.png``,
``joints.png``, ``path.png``, ``speed.png``) and writes ``report.md`` (this module:
the numbers, each defined in one line; what is missing) and ``report.json`` (the
same numbers for programs).

A bag without some topic gives the report of what is there, and lists what is
missing and which numbers it would have given. A folder that is not a bag, a
split a killed recorder left without ``metadata.yaml``, or a damaged file
raises :class:`ReportError` with one line naming the file.

The names of the three modules above that the tools use (:class:`SessionData`,
:func:`load_session`, :func:`compute_numbers`, :func:`draw_figures`, ...) are
importable from here too.

Reference: Richardson et al., Control Engineering Practice 13 (2005) 291-303,
Figs. 11-15 and Section 6 (the impedance tests).

Example
-------
>>> rep = make_report('sessions/demo-20250301T093000Z/bag')     # doctest: +SKIP
>>> rep.numbers['tracking']['rms_error_mm']                      # doctest: +SKIP
{'x': 2.0, 'y': 3.0}
"""
from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import metrics
from .report_data import (TOPICS, ReportError, SessionData, load_session, progress_bar, resolve_bag,
                          session_duration_s)
from .report_figures import FIGURES, draw_figures
from .report_numbers import compute_numbers, load_model
from .bags import split_dirs

__all__ = [
    'ReportError',
    'SessionData',
    'Report',
    'TOPICS',
    'FIGURES',
    'resolve_bag',
    'load_session',
    'compute_numbers',
    'draw_figures',
    'write_markdown',
    'make_report',
    'default_out_dir',
    'progress_bar',
    'session_duration_s',
    'markdown_cell',
    'main',
]


def _fmt(v, unit=''):
    if v is None:
        return 'n/a'
    if isinstance(v, float):
        text = f'{v:.4g}'
    else:
        text = str(v)
    return f'{text} {unit}'.strip()


def markdown_cell(text):
    """Text safe inside a markdown table cell."""
    return str(text).replace('|', '\\|').replace('\n', ' ')


def write_markdown(data, numbers, figures, path):
    """Write ``report.md``: the session, the numbers with their definitions, what is missing."""
    d = metrics.DEFINITIONS
    n = numbers
    lines = [f'# Session report: {data.name}', '']
    stops = n.get('stops', [])
    if stops:
        first = stops[0]
        total = sum(st['end_s'] - st['start_s'] for st in stops)
        lines += [f'**The therapy was interrupted**: protective stop at t = {first["start_s"]:.2f} s: '
                  f'{first["reason"]} (source {first["source"]})'
                  + ('; never reset' if first.get('never_reset') else f'; reset at t = {first["end_s"]:.2f} s')
                  + f'. {len(stops)} stop{"s" if len(stops) != 1 else ""}, {total:.1f} s of '
                  f'{_fmt(n["duration_s"], "s")} in a protective stop (shaded in the figures); '
                  'the arm floated meanwhile, so its motion then is not tracking.', '']
    elif n.get('safety_events'):
        lines += ['No protective stop after the reset.', '']
    lines += [f'- bag: `{data.path}` ({len(data.splits)} split{"s" if len(data.splits) != 1 else ""}: '
              f'{", ".join(data.splits)})', f'- duration: {_fmt(n["duration_s"], "s")} (from the first '
              '/joint_states stamp)']
    if 'meta' in n:
        m = n['meta']
        lines += [f'- patient (pseudonym): {m["patient_id"] or "not given"}; preset: {m["preset"] or "n/a"}; '
                  f'trajectory: {m["trajectory"] or "n/a"}; mode: {m["mode"]}',
                  f'- recorded {m["start"]} to {m["end"] or "(no end: recorder killed)"} UTC; '
                  f'{"simulated time" if m["sim_time"] else "wall-clock"} stamps; closed cleanly: '
                  f'{m["closed_cleanly"]}; messages lost: {m["lost"]}'
                  + (f'; recovered splits: {", ".join(m["recovered"])}' if m['recovered'] else ''),
                  '- force calibration: ' + (f'`{m["force_calibration"]["file"]}` of {m["force_calibration"]["date"]} '
                                             f'(sha256 {m["force_calibration"]["sha256"][:16]})'
                                             if m.get('force_calibration') else 'none')]
    lines += [f'- actual end-point: {n["actual_source"] or "not available"}', '']
    lines += ['## Topics', '', '| topic | type | messages |', '|---|---|---|']
    for topic, e in sorted(data.present.items()):
        lines.append(f'| `{topic}` | {e["type"]} | {e["messages"]} |')
    lines.append('')
    if data.missing:
        lines += ['Missing from the bag, with what they would have given:', '']
        lines += [f'- `{t}`: {TOPICS[t]}' for t in data.missing]
        lines.append('')
    lines += ['## Control', '']
    if 'tracking' in n:
        tr = n['tracking']
        lines += [f'Over {tr["samples"]} samples of /admittance/state.', '',
                  '| number | x (vertical) | y (reach) |', '|---|---|---|',
                  f'| RMS tracking error (mm) | {_fmt(tr["rms_error_mm"]["x"])} | {_fmt(tr["rms_error_mm"]["y"])} |',
                  f'| worst tracking error (mm) | {_fmt(tr["worst_error_mm"]["x"])} | '
                  f'{_fmt(tr["worst_error_mm"]["y"])} |',
                  f'| RMS impedance offset (mm) | {_fmt(tr["rms_offset_mm"]["x"])} | '
                  f'{_fmt(tr["rms_offset_mm"]["y"])} |',
                  f'| impedance fidelity | {_fmt(tr["impedance_fidelity"]["x"])} | '
                  f'{_fmt(tr["impedance_fidelity"]["y"])} |']
    if 'force' in n:
        fo = n['force']
        lines.append(f'| force range (N) | {_fmt(fo["min_n"]["x"])} to {_fmt(fo["max_n"]["x"])} | '
                     f'{_fmt(fo["min_n"]["y"])} to {_fmt(fo["max_n"]["y"])} |')
    lines.append('')
    for key in ('rms_error', 'worst_error', 'fidelity', 'force_range'):
        lines.append(f'- {d[key]}')
    if 'force' in n:
        lines.append(f'- force from {n["force"]["source"]}')
    lines.append('')
    if 'saturation' in n:
        s = n['saturation']
        per = ', '.join(f'{j} {100 * v:.2f} %' for j, v in s['per_joint'].items())
        lines += [f'Saturation time share: {100 * s["any"]:.2f} % (any joint; {per})'
                  + (f'; {s["count"]} commands clamped in all' if 'count' in s else '')
                  + f', from {s["source"]}.', f'- {d["saturation"]}', '']
    if 'loop_timing' in n:
        lt = n['loop_timing']
        lines += [f'Loop timing (/joint_states stamps, {lt["samples"]} samples): period p50 '
                  f'{lt["period_p50_ms"]:g} ms, p99 {lt["period_p99_ms"]:g} ms, max {lt["period_max_ms"]:g} ms; '
                  f'{lt["gaps"]} gaps, {lt["missed_samples"]} missed samples.', f'- {d["loop_timing"]}', '']
    lines += ['## Safety events', '']
    if n['safety_events']:
        lines += ['| time (s) | state | reason | source |', '|---|---|---|---|']
        lines += [f'| {e["t_s"]:.3f} | {e["state"]} | {markdown_cell(e["reason"])} | '
                  f'{markdown_cell(e["source"])} |' for e in n['safety_events']]
    else:
        lines.append('none recorded' + (' (no /safety/status in the bag)' if 'safety_events' in n['unavailable']
                                        else ''))
    lines += ['', '## Impedance changes', '']
    if n['impedance_changes']:
        lines += ['| time (s) | parameter | old | new |', '|---|---|---|---|']
        lines += [f'| {c["t_s"]:.3f} | {c["parameter"]} | {_fmt(c["old"])} | {_fmt(c["new"])} |'
                  for c in n['impedance_changes']]
    else:
        lines.append('none during the session')
    lines += ['', '## Patient', '']
    p = n.get('patient') or {}
    if p:
        rom = p['range_of_motion_mm']
        rows = [('range of motion (mm)', f'x {_fmt(rom["x"])}, y {_fmt(rom["y"])}', 'range_of_motion'),
                ('path length (mm)', _fmt(p['path_length_mm']), 'path_length')]
        if 'force_peak_n' in p:
            rows.append(('peak / mean force (N)', f'{_fmt(p["force_peak_n"])} / {_fmt(p["force_mean_n"])}',
                         'force_peak_mean'))
        if 'work_j' in p:
            w = p['work_j']
            rows.append(('work on the robot (J)', f'assisting {_fmt(w["assisting"])}, resisting '
                         f'{_fmt(w["resisting"])}, net {_fmt(w["net"])}', 'work'))
        if 'smoothness_dsj' in p:
            rows.append(('smoothness (dimensionless squared jerk)',
                         f'{_fmt(p["smoothness_dsj"])} over {p["movements"]} movements (of '
                         f'{p["movements_from"]})', 'smoothness'))
        if 'force_cycles' in p:
            rows.append(('force cycles', f'{_fmt(p["force_cycles"])} (axis {p["force_cycles_axis"]})',
                         'force_cycles'))
        lines += ['| number | value | definition |', '|---|---|---|']
        lines += [f'| {a} | {b} | {markdown_cell(d[c])} |' for a, b, c in rows]
        lines.append(f'\nOver {p["samples"]} samples of the actual end-point ({n["actual_source"]}).')
    else:
        lines.append('not available: ' + n['unavailable'].get('patient', 'no end-point'))
    from .movement_report import movement_markdown
    lines += ['', '## Movement quality', ''] + movement_markdown(n)
    if n['unavailable']:
        lines += ['', '## Not computed', '']
        lines += [f'- {k}: {v}' for k, v in n['unavailable'].items()]
    lines += ['', '## Figures', '']
    lines += [f'- [{f}]({f}): {what}' for f, what in figures.items()]
    if n.get('notes'):
        lines += ['', '## Notes', ''] + [f'- {x}' for x in n['notes']]
    Path(path).write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return Path(path)


@dataclass
class Report:
    """What :func:`make_report` wrote: the folder, the files, the numbers."""

    out_dir: Path
    markdown: Path
    json: Path
    figures: list
    numbers: dict
    missing: list


def default_out_dir(path):
    """``<session>/report`` for a session folder, ``<split>_report`` beside a single split."""
    p = Path(path)
    if p.is_file():
        p = p.parent
    if not (p / 'metadata.yaml').is_file() and split_dirs(p):
        return p / 'report'
    return p.parent / f'{p.name}_report'


def make_report(path, out_dir=None, progress=None, namespace=None):
    """Read the session at ``path`` and write its figures, report.md and report.json.

    Returns a :class:`Report`. Raises :class:`ReportError` for a path that is
    not a readable bag. ``namespace``: see :func:`load_session`.
    """
    data = load_session(path, progress=progress, namespace=namespace)
    out = Path(out_dir) if out_dir is not None else default_out_dir(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ReportError(f'{out}: cannot create the report folder ({err.strerror})') from None
    model, why = load_model()
    if why:
        data.notes.append(why)
    numbers = compute_numbers(data, model=model)
    figures = draw_figures(data, numbers, out, model=model)
    numbers['figures'] = sorted(figures)
    md = write_markdown(data, numbers, figures, out / 'report.md')
    js = out / 'report.json'
    js.write_text(json.dumps(numbers, indent=2, default=_json_default) + '\n', encoding='utf-8')
    return Report(out, md, js, [out / f for f in figures], numbers, data.missing)


def _json_default(v):
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        return float(v)
    return str(v)


def main(argv=None):
    """``pneubot report BAG [--out DIR]``: write the report, print where; 2 with one line on error."""
    import argparse
    parser = argparse.ArgumentParser(
        prog='pneubot report',
        description='Write the session report of a recorded bag: figures (task axes in the style of the '
                    "paper's Figs. 11-15, joint space, end-point path), report.md and report.json. "
                    'Foxglove or PlotJuggler open the same bag for interactive plots.')
    parser.add_argument('bag', help='a session folder (its split_NNNN bags), one split folder, or its .mcap/.db3')
    parser.add_argument('--out', default=None, help='output folder (default: <session>/report, or '
                                                    '<split>_report beside a single split)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    parser.add_argument('--namespace', default=None,
                        help='the recorded graph\'s namespace (default: found from the topics)')
    args = parser.parse_args(argv)
    try:
        rep = make_report(args.bag, args.out, progress=False if args.no_progress else None,
                          namespace=args.namespace)
    except (ReportError, metrics.MetricsError) as err:
        print(f'pneubot report: {err}', file=sys.stderr)
        return 2
    print(f'pneubot report: {rep.markdown}')
    for f in rep.figures:
        print(f'pneubot report: {f}')
    if rep.missing:
        print(f'pneubot report: missing from the bag: {", ".join(rep.missing)} (see report.md)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
