"""The session report's input: a recorded session read into numpy arrays (no ROS).

BAG is a session folder (its ``split_NNNN`` bags are read as one session), one
split folder, or the ``.mcap``/``.db3`` file of one (:func:`pneubot_session.bags.resolve_bag`).
The bags are read with :class:`pneubot_session.bags.SessionReader` (rosbags'
``AnyReader``, the message definitions stored in them, pneubot_msgs included),
each topic of :data:`TOPICS` turned into numpy arrays (:class:`SessionData`).

Times are the messages' header stamps (docs/design.md, "The stamp rule"), in s
from the first ``/joint_states`` stamp. Topics without a header
(``/parameter_events``) are placed by their receive time minus the median
receive delay of ``/joint_states``.

A bag without some topic gives the data that is there; :attr:`SessionData.missing`
lists the rest. A folder that is not a bag, a split a killed recorder left without
``metadata.yaml``, or a damaged file raises :class:`ReportError` with one line
naming the file.

Example
-------
>>> data = load_session('sessions/demo-20250301T093000Z/bag')     # doctest: +SKIP
>>> data.t('/joint_states')[:2]                                   # doctest: +SKIP
array([0.  , 0.01])
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import bags
from .bags import BagError, Columns, SessionReader, error_line, seconds_since, stamp_to_ns
from .sessionmeta import SESSION_FILE, SessionMeta

__all__ = [
    'ReportError',
    'SessionData',
    'TOPICS',
    'JOINTS',
    'AXES',
    'PROGRESS_MIN_MESSAGES',
    'resolve_bag',
    'load_session',
    'progress_bar',
    'session_duration_s',
]

JOINTS = ('joint1', 'joint2', 'joint3')
AXES = ('x', 'y')
PROGRESS_MIN_MESSAGES = 20000   # show a progress bar for bags with more messages than this

# What each topic gives the report (for the "missing" list).
TOPICS = {
    '/joint_states': 'measured joint angles: joint plots, loop timing',
    '/sim/ground_truth': 'noise-free joint angles (simulator): the actual end-point',
    '/ft_sensor/wrench': 'the force sensor (used for the force when /admittance/state is missing)',
    '/joint_demand': 'joint demands: demand vs actual per joint',
    '/valve_command': 'the control signal (when /valve_state is missing)',
    '/valve_state': 'the applied control signal and its saturation',
    '/servo/state': 'the servo terms (saturation when /valve_state is missing)',
    '/admittance/state': 'reference, impedance offset, measured end-point, task force: '
                         'tracking and impedance numbers',
    '/therapy/reference': 'the therapy reference (when /admittance/state is missing)',
    '/safety/status': 'safety events',
    '/parameter_events': 'K and C changes over time',
}


# Topics that carry events, not samples: recorded without a message, they say nothing happened.
EVENT_TOPICS = ('/parameter_events',)


class ReportError(BagError):
    """A path that holds no readable session (not a bag, a killed split, a damaged file), or a
    report folder that cannot be created."""


class _JointMap:
    """Place JointState-like arrays into joint1..joint3 columns by name (NaN where absent)."""

    def __init__(self):
        self._cache = {}

    def __call__(self, names, values):
        key = tuple(names)
        idx = self._cache.get(key)
        if idx is None:
            idx = self._cache[key] = [key.index(j) if j in key else -1 for j in JOINTS]
        vals = np.asarray(values, dtype=float)
        return [float(vals[i]) if 0 <= i < vals.size else math.nan for i in idx]


def _xy(p):
    return (float(p.x), float(p.y))


def _extract(topic, m, log_ns, cols, jmap):
    """Append one deserialised message of ``topic`` to its collector."""
    if topic == '/parameter_events':
        for kind, params in (('new', m.new_parameters), ('changed', m.changed_parameters)):
            for prm in params:
                v = prm.value
                value = {2: float(v.integer_value), 3: float(v.double_value)}.get(int(v.type))
                if value is not None:
                    cols.add(log_ns=log_ns, event_stamp_ns=stamp_to_ns(m.stamp), node=str(m.node),
                             name=str(prm.name), kind=kind, value=value)
        return
    stamp = stamp_to_ns(m.header.stamp)
    if topic in ('/joint_states', '/sim/ground_truth'):
        cols.add(stamp_ns=stamp, log_ns=log_ns, position=jmap(m.name, m.position),
                 velocity=jmap(m.name, m.velocity))
    elif topic == '/joint_demand':
        cols.add(stamp_ns=stamp, position=jmap(m.name, m.position), effort=jmap(m.name, m.effort))
    elif topic == '/ft_sensor/wrench':
        f, tq = m.wrench.force, m.wrench.torque
        cols.add(stamp_ns=stamp, force=(f.x, f.y, f.z), torque=(tq.x, tq.y, tq.z))
    elif topic == '/valve_command':
        cols.add(stamp_ns=stamp, voltage=jmap(m.name, m.voltage))
    elif topic == '/valve_state':
        cols.add(stamp_ns=stamp, commanded=jmap(m.name, m.commanded), applied=jmap(m.name, m.applied),
                 saturated=[v > 0.5 for v in jmap(m.name, np.asarray(m.saturated, dtype=float))],
                 saturation_count=int(m.saturation_count))
    elif topic == '/servo/state':
        cols.add(stamp_ns=stamp, demand=jmap(m.name, m.demand), measured=jmap(m.name, m.measured),
                 output=jmap(m.name, m.output), output_unsaturated=jmap(m.name, m.output_unsaturated))
    elif topic == '/admittance/state':
        cols.add(stamp_ns=stamp, reference=_xy(m.reference), offset=_xy(m.offset),
                 commanded=_xy(m.commanded), measured=_xy(m.measured), force=_xy(m.force_task),
                 stiffness=tuple(float(v) for v in m.stiffness[:2]),
                 damping=tuple(float(v) for v in m.damping[:2]),
                 mass=tuple(float(v) for v in m.mass[:2]))
    elif topic == '/therapy/reference':
        cols.add(stamp_ns=stamp, point=_xy(m.point))
    elif topic == '/safety/status':
        cols.add(stamp_ns=stamp, log_ns=log_ns, state=int(m.state), reason=str(m.reason),
                 source=str(m.source))


@dataclass
class SessionData:
    """What one session's bags hold, as numpy arrays per topic.

    ``topics[name]`` maps field names to arrays (``stamp_ns`` int64 ns; vectors
    as (n, k) arrays; joint arrays in joint1..joint3 order, NaN where a joint
    is absent). ``t0_ns`` is the first ``/joint_states`` stamp (or the
    earliest stamp). ``present`` gives each recorded topic's type and count.
    """

    name: str
    path: Path
    splits: list
    present: dict
    topics: dict
    t0_ns: int
    clock_offset_ns: int
    meta: SessionMeta | None = None
    notes: list = field(default_factory=list)
    cache: dict = field(default_factory=dict, repr=False)
    namespace: str = ''          # the recorded graph's namespace ('' for none)

    @property
    def missing(self):
        """The report's topics that the bag does not hold (or holds no message of).

        A recorded /parameter_events without a message is not missing: no parameter changed
        during the session (the nodes declared theirs before the recorder started).
        """
        return [t for t in TOPICS if t not in self.topics and not (t in EVENT_TOPICS and t in self.present)]

    def has(self, topic):
        return topic in self.topics

    def t(self, topic):
        """Header-stamp times of ``topic`` in s from the session start."""
        return seconds_since(self.topics[topic]['stamp_ns'], self.t0_ns)

    def log_t(self, log_ns):
        """A receive time (ns) as session time (s): minus the median receive delay."""
        return seconds_since(log_ns, self.clock_offset_ns + self.t0_ns)


def resolve_bag(path):
    """``(name, session_dir or None, [split folders], notes)`` for a report path; raises ReportError.

    :func:`pneubot_session.bags.resolve_bag`, its error raised as the report's.
    """
    try:
        return bags.resolve_bag(path)
    except BagError as err:
        raise ReportError(str(err)) from None


def load_session(path, progress=None, namespace=None):
    """Read a session (folder of splits, one split, or its file) into a :class:`SessionData`.

    ``progress``: True shows a tqdm bar, False never, None (default) for
    bags of more than ``PROGRESS_MIN_MESSAGES`` messages on an interactive
    terminal. ``namespace``: the recorded graph's (``./pneubot up --namespace``); None finds
    it from the topics. Raises :class:`ReportError` (naming the file) for anything
    that is not a readable bag.
    """
    try:
        name, session_dir, splits, notes = bags.resolve_bag(path)
        for split in splits:
            bags.check_split(split)
    except BagError as err:
        raise ReportError(str(err)) from None
    meta = None
    if session_dir is not None and (session_dir / SESSION_FILE).is_file():
        try:
            meta = SessionMeta.read(session_dir)
        except Exception as err:  # noqa: BLE001 - a bad session.yaml does not stop the report
            notes.append(f'{session_dir / SESSION_FILE} not read: {error_line(err)}')
    collectors = {t: Columns() for t in TOPICS}
    jmap = _JointMap()
    try:
        with SessionReader(splits, namespace) as reader:
            present, ns = reader.present, reader.namespace
            bar = progress_bar(reader.count(collectors), f'reading {name}', progress)
            try:
                for topic, log_ns, msg, _ in reader.messages(collectors):
                    _extract(topic, msg, log_ns, collectors[topic], jmap)
                    if bar is not None:
                        bar.update(1)
            finally:
                if bar is not None:
                    bar.close()
    except Exception as err:  # noqa: BLE001 - a damaged chunk, a bad definition: one clear line
        where = splits[0] if len(splits) == 1 else Path(path)
        raise ReportError(f'{where}: cannot read the bag ({error_line(err)})') from None
    topics = {t: c.arrays() for t, c in collectors.items() if c.rows}
    t0, offset = _time_base(topics)
    return SessionData(name, Path(path), [s.name for s in splits], present, topics, t0, offset, meta, notes,
                       namespace=ns)


def progress_bar(total, desc, progress, unit='msg', minimum=PROGRESS_MIN_MESSAGES):
    """A tqdm bar on stderr, or None: ``progress`` True always, False never, None for ``total >=
    minimum`` on an interactive terminal."""
    if progress is False or total == 0:
        return None
    if progress is None and (total < minimum or not sys.stderr.isatty()):
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)


def _time_base(topics):
    """``(t0_ns, receive delay ns)``: the first /joint_states stamp, and median(receive - stamp)."""
    for topic in ('/joint_states', '/sim/ground_truth', '/safety/status'):
        data = topics.get(topic)
        if data is not None and 'log_ns' in data:
            stamps = data['stamp_ns']
            ok = stamps > 0
            if np.any(ok):
                offset = int(np.median(data['log_ns'][ok] - stamps[ok]))
                t0 = int(topics['/joint_states']['stamp_ns'].min()) if '/joint_states' in topics \
                    else int(stamps[ok].min())
                return t0, offset
    stamped = [d['stamp_ns'] for d in topics.values() if 'stamp_ns' in d and len(d['stamp_ns'])]
    if stamped:
        return int(min(s.min() for s in stamped)), 0
    logs = [d['log_ns'] for d in topics.values() if 'log_ns' in d and len(d['log_ns'])]
    return (int(min(s.min() for s in logs)) if logs else 0), 0


def session_duration_s(data):
    """Seconds from the session start (``t0_ns``) to the last header stamp of any topic."""
    stamped = [d['stamp_ns'] for d in data.topics.values() if 'stamp_ns' in d and len(d['stamp_ns'])]
    return round(float(seconds_since(max(int(s.max()) for s in stamped), data.t0_ns)), 3) if stamped else 0.0

