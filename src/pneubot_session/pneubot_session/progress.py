"""One patient's progress across sessions: ``./pneubot progress PATIENT_ID [--sessions DIR] [--out DIR]``.

Every session folder under DIR (default ``sessions/``, searched at any depth)
whose ``session.yaml`` names the patient is read (recovered sessions
included: ``./pneubot recover`` keeps their ``session.yaml``), in the order
of their start date. Each is loaded with :func:`report.load_session`, cut
into movements and measured with the session report's own movement-quality
numbers (:func:`movement_report.movement_numbers`, so the report and the
trend agree), and the session aggregate (:func:`movement.session_aggregate`)
becomes one row. Written into OUT (default ``DIR/progress-<PATIENT_ID>``):

* ``progress.csv``: one row per session: ``date`` (UTC start, ISO 8601),
  ``session`` (the folder, relative to DIR), ``duration_s``, ``preset``,
  then one column per measure named with its unit (:data:`movement.COLUMNS`);
  empty where a measure could not be computed. For the clinic's own tools.
* ``progress.md``: the same numbers as a table (one column per session) with
  each measure's definition, and the sessions that were skipped, with why.
* ``trend_<group>.png``: one figure per group of measures (smoothness; speed
  and time; accuracy; range; force and work), one panel per measure, the
  session dates on the x axis.

A session of the patient that cannot be used is skipped and named with the
reason (a bag that cannot be read, a split a killed recorder left, no
therapy reference or one that never moved); a session of another patient is
not listed at all. A ``session.yaml`` that cannot be read is listed as
skipped (its patient is unknown).

References: Balasubramanian et al. (2015), J. NeuroEng. Rehabil. 12:112
(SPARC); Rohrer et al. (2002), J. Neuroscience 22(18), 8297-8304 (movement
measures that change with recovery).

Example
-------
>>> prog = make_progress('P0042', 'sessions')            # doctest: +SKIP
>>> [row.values['sparc_mean'] for row in prog.rows]
"""
from __future__ import annotations

import argparse
import csv
import datetime as _dt
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from . import movement
from .movement_report import movement_numbers
from .report import ReportError, load_session, progress_bar, session_duration_s
from .sessionmeta import SESSION_FILE, SessionMeta, SessionMetaError, validate_patient_id

__all__ = ['ProgressError', 'SessionRow', 'Skipped', 'Progress', 'find_sessions', 'collect', 'write_csv',
           'write_markdown', 'draw_trends', 'format_table', 'make_progress', 'main', 'CSV_FIXED']

CSV_FIXED = ('date', 'session', 'duration_s', 'preset')
TABLE_COLUMNS = ('movements', 'sparc_mean', 'peak_speed_mean_m_per_s', 'path_length_ratio_mean',
                 'tracking_error_rms_mm', 'hull_area_cm2', 'patient_work_share')
_UNITS = (('_m_per_s', 'm/s'), ('_cm2', 'cm²'), ('_mm', 'mm'), ('_s', 's'), ('_n', 'N'), ('_j', 'J'))


class ProgressError(ValueError):
    """No progress can be shown: an invalid patient id, no sessions folder, no session of the patient."""


@dataclass
class SessionRow:
    """One measured session: its date, folder, duration, preset and the aggregate measures."""

    date: str
    session: str
    duration_s: float
    preset: str
    values: dict
    recovered: list = field(default_factory=list)

    def when(self):
        return _parse_date(self.date)


@dataclass
class Skipped:
    """A session of the patient that was not measured, and why."""

    session: str
    reason: str


@dataclass
class Progress:
    """What :func:`make_progress` wrote."""

    patient_id: str
    out_dir: Path
    csv: Path
    markdown: Path
    figures: list
    rows: list
    skipped: list


def _parse_date(text):
    if not text:
        return None
    try:
        when = _dt.datetime.fromisoformat(str(text).replace('Z', '+00:00'))
    except ValueError:
        return None
    return when if when.tzinfo is not None else when.replace(tzinfo=_dt.timezone.utc)


def _rel(path, root):
    try:
        return Path(path).resolve().relative_to(Path(root).resolve()).as_posix() or '.'
    except ValueError:
        return str(path)


def find_sessions(root, patient_id):
    """``(mine, unreadable)``: the patient's ``[(folder, SessionMeta)]`` by start date, and
    ``[Skipped]`` for each ``session.yaml`` under ``root`` that cannot be read."""
    root = Path(root)
    mine, unreadable = [], []
    for meta_file in sorted(root.rglob(SESSION_FILE)):
        folder = meta_file.parent
        try:
            meta = SessionMeta.read(folder)
        except Exception as err:  # noqa: BLE001 - YAML, a refused field, an unreadable file: one line
            text = (str(err).strip() or type(err).__name__).splitlines()[0][:200]
            unreadable.append(Skipped(_rel(folder, root), f'{SESSION_FILE} cannot be read, its patient is '
                                                          f'unknown ({text})'))
            continue
        if meta.patient_id == patient_id:
            mine.append((folder, meta))
    never = _dt.datetime.min.replace(tzinfo=_dt.timezone.utc)
    mine.sort(key=lambda fm: (_parse_date(fm[1].start) is None, _parse_date(fm[1].start) or never, str(fm[0])))
    return mine, unreadable


def collect(root, patient_id, progress=None, model=None, log=None):
    """Load and measure every session of ``patient_id`` under ``root``; ``(rows, skipped, found)``.

    ``progress``: True a tqdm bar, False nothing, None a bar on an
    interactive terminal and otherwise one line per session on ``log``
    (default ``sys.stderr``).
    """
    log = sys.stderr if log is None else log
    found, skipped = find_sessions(root, patient_id)
    bar = progress_bar(len(found), f'sessions of {patient_id}', progress, unit='session', minimum=1)
    rows = []
    if found and model is None:
        from .report_numbers import load_model
        model, _ = load_model()
    try:
        for k, (folder, meta) in enumerate(found):
            name = _rel(folder, root)
            if bar is None and progress is not False:
                print(f'pneubot progress: [{k + 1}/{len(found)}] reading {name}', file=log, flush=True)
            try:
                data = load_session(folder, progress=False)
            except ReportError as err:
                skipped.append(Skipped(name, f'the bag cannot be read: {err}'))
                continue
            finally:
                if bar is not None:
                    bar.update(1)
            numbers, why = movement_numbers(data, model)
            if numbers is None:
                skipped.append(Skipped(name, why))
                continue
            rows.append(SessionRow(meta.start or '', name, session_duration_s(data), meta.preset or '',
                                   dict(numbers['aggregate']), list(meta.recovered)))
    finally:
        if bar is not None:
            bar.close()
    return rows, skipped, found


def _csv_value(v):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ''
    return f'{v:.6g}' if isinstance(v, float) else str(v)


def write_csv(rows, path):
    """``progress.csv``: :data:`CSV_FIXED` then one column per measure of :data:`movement.COLUMNS`."""
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(list(CSV_FIXED) + list(movement.COLUMNS))
        for r in rows:
            w.writerow([r.date, r.session, _csv_value(float(r.duration_s)), r.preset]
                       + [_csv_value(r.values.get(c)) for c in movement.COLUMNS])
    return Path(path)


def _short_date(row):
    when = row.when()
    return when.strftime('%Y-%m-%d %H:%M') if when is not None else (row.date or 'no date')


def _num(v):
    return 'n/a' if v is None or (isinstance(v, float) and not math.isfinite(v)) else f'{v:.4g}'


def write_markdown(patient_id, rows, skipped, path, figures=()):
    """``progress.md``: one column per session, one row per measure with its definition; skipped sessions."""
    lines = [f'# Progress of patient {patient_id}', '',
             f'{len(rows)} session{"s" if len(rows) != 1 else ""} measured, oldest first. Each number is the '
             'aggregate over the session\'s movements, cut from its therapy reference (see the "Movement quality" '
             'section of each session report).', '']
    lines += ['| measure | ' + ' | '.join(_short_date(r) for r in rows) + ' | definition |',
              '|---|' + '---|' * len(rows) + '---|']
    lines.append('| session | ' + ' | '.join(f'`{r.session}`' + (' (recovered)' if r.recovered else '')
                                             for r in rows) + ' | folder under the sessions folder |')
    lines.append('| duration_s | ' + ' | '.join(_num(r.duration_s) for r in rows) + ' | recorded time, s |')
    lines.append('| preset | ' + ' | '.join(r.preset or 'n/a' for r in rows) + ' | impedance preset |')
    for name, definition in movement.DEFINITIONS.items():
        lines.append(f'| `{name}` | ' + ' | '.join(_num(r.values.get(name)) for r in rows)
                     + f' | {definition.replace("|", "/")} |')
    lines += ['', '## Skipped', '']
    lines += [f'- `{s.session}`: {s.reason}' for s in skipped] or ['none']
    if figures:
        lines += ['', '## Trends', ''] + [f'- [{Path(f).name}]({Path(f).name})' for f in figures]
    Path(path).write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return Path(path)


def _unit(name):
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return ''


def draw_trends(patient_id, rows, out_dir):
    """One PNG per group of :data:`movement.GROUPS`, a panel per measure over the session dates."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.dates as mdates
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    dated = [(r.when(), r) for r in rows if r.when() is not None]
    written = []
    for group, names in movement.GROUPS.items():
        ncols = 2
        nrows = math.ceil(len(names) / ncols)
        fig, axes = plt.subplots(nrows, ncols, figsize=(11, 2.6 * nrows + 0.8), squeeze=False, sharex=True)
        for ax, name in zip(axes.flat, names):
            pts = [(d, r.values.get(name)) for d, r in dated]
            pts = [(d, v) for d, v in pts if v is not None and math.isfinite(v)]
            if pts:
                ax.plot([d for d, _ in pts], [v for _, v in pts], 'o-', color='C0', ms=5, lw=1.2)
            else:
                ax.text(0.5, 0.5, 'not measured', transform=ax.transAxes, ha='center', va='center')
            ax.set_title(name, fontsize=9)
            ax.set_ylabel(_unit(name) or ('count' if name == 'movements' else 'dimensionless'), fontsize=8)
            if name.startswith('dimensionless_jerk') and pts and min(v for _, v in pts) > 0:
                ax.set_yscale('log')      # spans decades between a smooth and a tremulous session
            ax.grid(True, alpha=0.3)
            locator = mdates.AutoDateLocator()
            ax.xaxis.set_major_locator(locator)
            ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))
        for ax in list(axes.flat)[len(names):]:
            ax.set_visible(False)
        for ax in axes[-1]:
            ax.set_xlabel('session date (UTC)', fontsize=8)
        fig.suptitle(f'patient {patient_id}: {group}, {len(dated)} sessions')
        fig.tight_layout()
        path = out_dir / f'trend_{group.replace(" ", "_")}.png'
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def format_table(rows):
    """A plain-text table of the key measures, one line per session, for the terminal."""
    head = ['date', 'session'] + list(TABLE_COLUMNS)
    body = [[_short_date(r), r.session] + [_num(r.values.get(c)) for c in TABLE_COLUMNS] for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body)]
    fmt = lambda cells: '  '.join(str(c).ljust(w) for c, w in zip(cells, widths))  # noqa: E731
    return '\n'.join([fmt(head), fmt(['-' * w for w in widths])] + [fmt(b) for b in body])


def make_progress(patient_id, sessions_dir='sessions', out_dir=None, progress=None, log=None):
    """Find, measure and write the progress of ``patient_id``; returns a :class:`Progress`.

    Raises :class:`ProgressError` for an invalid id (the pseudonym rule of
    sessionmeta), a missing sessions folder, no session of the patient, or
    none of them measurable.
    """
    try:
        pid = validate_patient_id(patient_id)
    except SessionMetaError as err:
        raise ProgressError(str(err)) from None
    if pid is None:
        raise ProgressError('a patient id is needed, e.g. P0042 (the pseudonym given to ./pneubot record --patient)')
    root = Path(sessions_dir)
    if not root.is_dir():
        raise ProgressError(f'{root}: no such sessions folder (give one with --sessions DIR)')
    rows, skipped, found = collect(root, pid, progress, log=log)
    if not found:
        raise ProgressError(f'no session of patient {pid} under {root} (no {SESSION_FILE} there names {pid})'
                            + (f'; {len(skipped)} {SESSION_FILE} could not be read' if skipped else ''))
    if not rows:
        why = '; '.join(f'{s.session}: {s.reason}' for s in skipped)
        raise ProgressError(f'none of the {len(found)} sessions of {pid} could be measured: {why}')
    out = Path(out_dir) if out_dir is not None else root / f'progress-{pid}'
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ProgressError(f'{out}: cannot create the output folder ({err.strerror})') from None
    csv_path = write_csv(rows, out / 'progress.csv')
    figures = draw_trends(pid, rows, out)
    md = write_markdown(pid, rows, skipped, out / 'progress.md', figures)
    return Progress(pid, out, csv_path, md, figures, rows, skipped)


def main(argv=None):
    """``pneubot progress PATIENT_ID [--sessions DIR] [--out DIR]``: 0 on success, 2 with one line on error."""
    parser = argparse.ArgumentParser(
        prog='pneubot progress',
        description="One patient's movement quality across sessions: finds every session folder whose "
                    'session.yaml has the patient id, measures each session\'s movements (as the "Movement '
                    'quality" section of its report) and writes progress.csv (a row per session), progress.md '
                    'and trend plots (trend_<group>.png), oldest session first.')
    parser.add_argument('patient_id', help='pseudonymous patient id, e.g. P0042')
    parser.add_argument('--sessions', default='sessions', help='folder searched for sessions (default sessions/)')
    parser.add_argument('--out', default=None, help='output folder (default <sessions>/progress-<PATIENT_ID>)')
    parser.add_argument('--no-progress', action='store_true', help='no progress bar or lines while loading')
    args = parser.parse_args(argv)
    try:
        prog = make_progress(args.patient_id, args.sessions, args.out, progress=False if args.no_progress else None)
    except ProgressError as err:
        print(f'pneubot progress: {err}', file=sys.stderr)
        return 2
    print(format_table(prog.rows))
    for s in prog.skipped:
        print(f'pneubot progress: skipped {s.session}: {s.reason}', file=sys.stderr)
    print(f'pneubot progress: {len(prog.rows)} sessions of {prog.patient_id}'
          + (f', {len(prog.skipped)} skipped' if prog.skipped else ''))
    for f in [prog.csv, prog.markdown, *prog.figures]:
        print(f'pneubot progress: {f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
