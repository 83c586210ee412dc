"""The bench's results: floor checks, summary rows, one experiment's record, results.md and results.json.

Example
-------
>>> from pneubot_bench.results import Check
>>> Check('worst error', 4.2, '<=', 5.0, 'mm').passed
True
"""
from __future__ import annotations

import json
import math
import os
import platform
from dataclasses import dataclass, field

import numpy as np

__all__ = ['BenchError', 'Check', 'Row', 'Experiment', 'fmt', 'jsonable', 'render_table', 'exit_code',
           'write_results']


class BenchError(ValueError):
    """A bench option out of range (the message names it, its value and what is allowed)."""


# ---------------------------------------------------------------------------------------- checks

@dataclass
class Check:
    """One floor (or specification) of the benchmark: ``value op limit``, e.g. 4.2 mm <= 5 mm.

    A NaN or missing value fails: a floor that could not be measured is not met.
    """

    name: str
    value: float
    op: str
    limit: float
    unit: str = ''
    kind: str = 'floor'       # 'floor' (bench/README.md, "Floors") or 'spec' (docs/design.md)
    timing: bool = False      # a wall-clock figure of this machine (CI checks the others only)

    _OPS = {'<=': lambda v, lim: v <= lim, '<': lambda v, lim: v < lim,
            '>=': lambda v, lim: v >= lim, '>': lambda v, lim: v > lim}

    def __post_init__(self):
        if self.op not in self._OPS:
            raise BenchError(f'check {self.name!r}: op = {self.op!r}; one of {", ".join(self._OPS)}')

    @property
    def passed(self):
        v = self.value
        if v is None or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
            return False
        return bool(self._OPS[self.op](float(v), float(self.limit)))

    @property
    def verdict(self):
        return 'PASS' if self.passed else 'FAIL'

    def describe(self):
        """'4.20 mm <= 5 mm' with the measured value in front."""
        return f'{fmt(self.value)} {self.unit} {self.op} {fmt(self.limit)} {self.unit}'.replace('  ', ' ')

    def to_dict(self):
        return {'name': self.name, 'value': jsonable(self.value), 'op': self.op, 'limit': self.limit,
                'unit': self.unit, 'kind': self.kind, 'timing': self.timing, 'passed': self.passed}


@dataclass
class Row:
    """One line of the summary table: a figure, ours, the paper's or reference value, its check."""

    label: str
    ours: str
    reference: str = ''
    check: Check | None = None


@dataclass
class Experiment:
    """What one experiment measured."""

    number: int
    title: str
    rows: list = field(default_factory=list)
    data: dict = field(default_factory=dict)
    figures: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    details: list = field(default_factory=list)     # markdown blocks for results.md
    wall_s: float = 0.0
    skipped: str = ''

    @property
    def checks(self):
        return [r.check for r in self.rows if r.check is not None]

    def to_dict(self):
        return {'number': self.number, 'title': self.title, 'wall_s': self.wall_s, 'skipped': self.skipped,
                'rows': [{'label': r.label, 'ours': r.ours, 'reference': r.reference,
                          'check': r.check.to_dict() if r.check else None} for r in self.rows],
                'data': jsonable(self.data), 'figures': self.figures, 'notes': self.notes}


def fmt(v, digits=3):
    if v is None:
        return 'n/a'
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    v = float(v)
    if not math.isfinite(v):
        return 'inf' if v > 0 else ('nan' if math.isnan(v) else '-inf')
    if v == 0:
        return '0'
    mag = abs(v)
    if mag >= 1000 or mag < 1e-3:
        return f'{v:.{digits}g}'
    return f'{v:.{max(0, digits - 1 - int(math.floor(math.log10(mag))))}f}'


def jsonable(x):
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return x if math.isfinite(x) else None
    return x


# ---------------------------------------------------------------------------------------- report

def render_table(experiments, markdown=True):
    """The one table: experiment, figure, ours, paper or reference, floor, verdict."""
    rows = []
    for e in experiments:
        if e.skipped:
            rows.append((str(e.number), e.title, f'skipped: {e.skipped}', '', '', ''))
            continue
        for r in e.rows:
            rows.append((str(e.number), r.label, r.ours, r.reference,
                         f'{r.check.op} {fmt(r.check.limit)} {r.check.unit}'.strip() if r.check else '',
                         r.check.verdict if r.check else ''))
    head = ('#', 'figure', 'ours', 'paper / reference', 'floor', 'result')
    if markdown:
        esc = [tuple(c.replace('|', '\\|') for c in row) for row in rows]
        return '\n'.join(['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
                         + ['| ' + ' | '.join(row) + ' |' for row in esc])
    widths = [min(max(len(h), *(len(row[i]) for row in rows)) if rows else len(h), 60) for i, h in enumerate(head)]

    def line(cells):
        return '  '.join(c.ljust(w) if len(c) <= w else c for c, w in zip(cells, widths))
    return '\n'.join([line(head), line(tuple('-' * w for w in widths))] + [line(row) for row in rows])


def exit_code(experiments):
    """0 when every check passed, 1 otherwise."""
    return 0 if all(c.passed for e in experiments for c in e.checks) else 1


def _machine():
    cpu = platform.processor() or ''
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as f:
            for line in f:
                if line.startswith('model name'):
                    cpu = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    return {'cores': os.cpu_count(), 'cpu': cpu, 'python': platform.python_version(),
            'platform': platform.platform()}


def write_results(bench, experiments, total_s, load_start):
    """results.md and results.json in ``bench.out``; returns their paths."""
    os.makedirs(bench.out, exist_ok=True)
    mach = _machine()
    failed = [c for e in experiments for c in e.checks if not c.passed]
    meta = {'date_utc': bench.started.strftime('%Y-%m-%d %H:%M UTC'), 'mode': 'quick' if bench.quick else 'full',
            'machine': mach, 'load_average_start': load_start, 'load_average_end': os.getloadavg(),
            'total_wall_s': total_s, 'seed': bench.seed, 'checks_failed': len(failed),
            'checks_total': sum(len(e.checks) for e in experiments)}
    with open(os.path.join(bench.out, 'results.json'), 'w', encoding='utf-8') as f:
        json.dump({'meta': jsonable(meta), 'experiments': [e.to_dict() for e in experiments]}, f, indent=1)
    md = [f'# pneubot bench results, {meta["date_utc"]} ({meta["mode"]} run)', '',
          f'Machine: {mach["cores"]} cores ({mach["cpu"]}), Python {mach["python"]}; load average at the start '
          f'{", ".join(f"{v:.2f}" for v in load_start)}, at the end '
          f'{", ".join(f"{v:.2f}" for v in meta["load_average_end"])} (the machine is shared: timings are noisy). '
          f'Total {total_s:.0f} s. Seed {bench.seed}. Regenerate with `./pneubot bench'
          f'{" --quick" if bench.quick else ""}`.', '',
          f'**{meta["checks_total"] - len(failed)} of {meta["checks_total"]} checks passed'
          + (f'; FAILED: {"; ".join(c.name + " (" + c.describe() + ")" for c in failed)}**' if failed else '**'),
          '', render_table(experiments), '']
    for e in experiments:
        md += [f'## {e.number}. {e.title}', '']
        if e.skipped:
            md += [f'Skipped: {e.skipped}.', '']
            continue
        md += [f'Wall time {e.wall_s:.1f} s.', '']
        for block in e.details:
            md += [block, '']
        for n in e.notes:
            md += [f'- {n}']
        if e.notes:
            md.append('')
        for fig in e.figures:
            md += [f'![{fig}]({fig})', '']
    path_md = os.path.join(bench.out, 'results.md')
    with open(path_md, 'w', encoding='utf-8') as f:
        f.write('\n'.join(md))
    return path_md, os.path.join(bench.out, 'results.json')
