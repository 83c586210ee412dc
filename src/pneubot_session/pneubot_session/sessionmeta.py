"""Session metadata: the small ``session.yaml`` beside a session's bags.

A session folder holds the rosbag2 splits (``split_0000/``, ...) and
``session.yaml``::

    pneubot_session:
      format: 1
      patient_id: P0042          # pseudonym, or null when none was given
      preset: test1              # impedance preset (config/impedance/<preset>.yaml)
      trajectory: extend_retract
      mode: sim                  # sim | hardware | unknown
      software_version: 0.1.0
      storage: mcap
      split_s: 60.0
      start: '2025-03-01T09:30:00.000Z'   # UTC wall clock, ISO 8601
      end: '2025-03-01T09:45:12.345Z'     # null while recording (or after kill -9)
      sim_time: false            # true: the bags' stamps are simulated time (/clock), not UTC
      closed_cleanly: true
      splits: [split_0000, split_0001]
      recovered: []              # splits rebuilt by `pneubot recover`
      lost: 0                    # messages received but not written (all topics)
      force_calibration: {file: /abs/force_cal.yaml, date: '2025-02-27T08:00:00Z', sha256: 3f...}
                                 # the force calibration in use (null: none)
      topics: {/joint_states: {type: sensor_msgs/msg/JointState, received: 6000, written: 6000}}

No names and no health data: the patient is a pseudonym checked by
:func:`validate_patient_id`, and preset and trajectory are identifiers, not
free text.

Patient-id rule (refused otherwise, with the reason):

1. 1 to 32 characters from ``A-Z a-z 0-9 _ -`` (no spaces, dots, ``@``);
2. at least one digit: a purely alphabetic word may be a name;
3. at most one run of three or more letters (``anna_berg_7`` reads as a name);
4. no run of 9 or more digits (a phone, national or insurance number);
5. no 8-digit run that is a calendar date, ``YYYYMMDD`` or ``DDMMYYYY`` with
   the year in 1900..2099 (a date of birth).

So ``P0042``, ``S1-P017``, ``site3_p042`` pass; ``JohnSmith``, ``john smith``,
``anna_berg_7``, ``P19800101``, ``0791234567890`` do not. The rule cannot
prove an id is a pseudonym; it refuses the common ways personal data slips in.
"""
from __future__ import annotations

import datetime as _dt
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path

import yaml

__all__ = [
    'SessionMetaError',
    'SessionMeta',
    'validate_patient_id',
    'PATIENT_ID_RULE',
    'SESSION_FILE',
    'MODES',
    'split_dirs',
    'utc_iso',
    'utc_stamp',
    'software_version',
]

SESSION_FILE = 'session.yaml'
FORMAT = 1
MODES = ('sim', 'hardware', 'unknown')
PATIENT_ID_RULE = ('1-32 characters of A-Z a-z 0-9 _ -, at least one digit, at most one run of 3+ '
                   'letters, no run of 9+ digits, no 8-digit date (YYYYMMDD or DDMMYYYY)')
_ID_RE = re.compile(r'^[A-Za-z0-9_-]{1,32}$')
_NAME_RE = re.compile(r'^[A-Za-z0-9_.-]{0,64}$')
_SPLIT_RE = re.compile(r'^split_\d{4,}$')


class SessionMetaError(ValueError):
    """A session-metadata field that is refused (a patient id that may identify someone, ...)."""


def _is_date(digits):
    for y, m, d in ((digits[0:4], digits[4:6], digits[6:8]), (digits[4:8], digits[2:4], digits[0:2])):
        year, month, day = int(y), int(m), int(d)
        if 1900 <= year <= 2099:
            try:
                _dt.date(year, month, day)
                return True
            except ValueError:
                pass
    return False


def validate_patient_id(patient_id):
    """Return ``patient_id`` if it passes the pseudonym rule (module docstring), else raise.

    ``None`` or ``''`` means "not given" and returns None.
    """
    if patient_id is None or patient_id == '':
        return None
    pid = str(patient_id)

    def refuse(why):
        raise SessionMetaError(f'patient_id = {pid!r} is refused: {why} (allowed: {PATIENT_ID_RULE}); '
                               'use the pseudonym from the clinic\'s key list, e.g. P0042')

    if not _ID_RE.match(pid):
        refuse('it has a character outside A-Z a-z 0-9 _ - or is longer than 32')
    if not re.search(r'\d', pid):
        refuse('it has no digit, so it may be a name')
    if len(re.findall(r'[A-Za-z]{3,}', pid)) > 1:
        refuse('it has two or more words of letters, so it may be a name')
    if re.search(r'\d{9,}', pid):
        refuse('it has a run of 9 or more digits, like a phone or insurance number')
    for run in re.findall(r'(?=(\d{8}))', pid):
        if _is_date(run):
            refuse(f'{run} reads as a date, like a date of birth')
    return pid


def _check_name(name, value):
    if value is None:
        return ''
    if not _NAME_RE.match(str(value)):
        raise SessionMetaError(f'{name} = {value!r} is refused: an identifier of 0-64 characters of '
                               'A-Z a-z 0-9 _ . - is expected (no free text)')
    return str(value)


def utc_iso(t_ns=None):
    """UTC time ``t_ns`` (ns since the epoch; now when None) as ``2025-03-01T09:30:00.000Z``."""
    if t_ns is None:
        now = _dt.datetime.now(_dt.timezone.utc)
    else:
        now = _dt.datetime.fromtimestamp(t_ns / 1e9, _dt.timezone.utc)
    return now.strftime('%Y-%m-%dT%H:%M:%S.') + f'{now.microsecond // 1000:03d}Z'


def utc_stamp(t_ns=None):
    """A folder-name stamp, ``20250301T093000Z``."""
    return utc_iso(t_ns)[:19].replace('-', '').replace(':', '') + 'Z'


def software_version():
    """The installed pneubot_session version, or 'unknown'."""
    try:
        from importlib.metadata import PackageNotFoundError, version
        return version('pneubot_session')
    except (ImportError, PackageNotFoundError):
        return 'unknown'


def split_dirs(session_dir, complete_only=False):
    """The split folders of a session, in order (``complete_only``: those with metadata.yaml)."""
    root = Path(session_dir)
    out = sorted(p for p in root.iterdir() if p.is_dir() and _SPLIT_RE.match(p.name))
    if complete_only:
        out = [p for p in out if (p / 'metadata.yaml').is_file()]
    return out


@dataclass
class SessionMeta:
    """The contents of ``session.yaml`` (module docstring); validated on construction."""

    patient_id: str | None = None
    preset: str = ''
    trajectory: str = ''
    mode: str = 'unknown'
    software_version: str = field(default_factory=software_version)
    storage: str = 'mcap'
    split_s: float = 60.0
    start: str | None = None
    end: str | None = None
    sim_time: bool = False
    closed_cleanly: bool = False
    splits: list = field(default_factory=list)
    recovered: list = field(default_factory=list)
    lost: int = 0
    topics: dict = field(default_factory=dict)
    force_calibration: dict | None = None

    def __post_init__(self):
        self.patient_id = validate_patient_id(self.patient_id)
        self.preset = _check_name('preset', self.preset)
        self.trajectory = _check_name('trajectory', self.trajectory)
        if self.mode not in MODES:
            raise SessionMetaError(f'mode = {self.mode!r} is not one of {", ".join(MODES)}')
        if not self.split_s > 0:
            raise SessionMetaError(f'split_s = {self.split_s!r} s must be > 0 s')
        cal = self.force_calibration
        if cal is not None and (not isinstance(cal, dict) or set(cal) != {'file', 'date', 'sha256'}
                                or not all(isinstance(v, str) for v in cal.values())):
            raise SessionMetaError(f'force_calibration = {cal!r}: allowed null or {{file, date, sha256}} '
                                   '(strings)')

    def add_counts(self, received, written, types, lost_in_transport=None, superseded=None):
        """Add one recording interval's per-topic counts.

        ``lost_in_transport``: per topic, the messages DDS reported lost on their way to the
        recorder (its message-lost event: a sample the publisher no longer held when the
        recorder asked for it again). They were never received, so ``lost`` counts them beside
        those received and not written. ``superseded``: the same event on a topic whose
        publishers keep only their newest sample (latched state): replaced by a newer one, as
        that publisher intends; counted, not in ``lost``.
        """
        extra = {'lost_in_transport': lost_in_transport or {}, 'superseded': superseded or {}}
        for topic in set(received).union(*extra.values()):
            entry = self.topics.setdefault(topic, {'type': types.get(topic, ''), 'received': 0, 'written': 0})
            entry['received'] += int(received.get(topic, 0))
            entry['written'] += int(written.get(topic, 0))
            for key, counts in extra.items():
                if counts.get(topic):
                    entry[key] = entry.get(key, 0) + int(counts[topic])
        self.lost = sum(e['received'] - e['written'] + e.get('lost_in_transport', 0) for e in self.topics.values())

    def to_dict(self):
        return {'pneubot_session': {'format': FORMAT, **asdict(self)}}

    def write(self, session_dir):
        """Write ``session.yaml`` in ``session_dir`` atomically; returns its path."""
        path = Path(session_dir) / SESSION_FILE
        tmp = path.with_suffix('.yaml.tmp')
        tmp.write_text(yaml.safe_dump(self.to_dict(), sort_keys=False), encoding='utf-8')
        tmp.replace(path)
        return path

    @classmethod
    def read(cls, session_dir):
        """Read ``session.yaml`` of ``session_dir`` (or the file itself)."""
        path = Path(session_dir)
        if path.is_dir():
            path = path / SESSION_FILE
        data = yaml.safe_load(path.read_text(encoding='utf-8')) or {}
        body = dict(data.get('pneubot_session') or {})
        body.pop('format', None)
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in body.items() if k in known})
