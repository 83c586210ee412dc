"""Reading recorded sessions: their splits, their topics as arrays, their stamps (no ROS).

The one place the session tools (report, replay, recover, the bench) find a session's
bag files and read them. A session folder holds consecutive splits ``split_0000/`` ...
(:mod:`pneubot_session.sessionmeta`), each a rosbag2 bag (``metadata.yaml`` and one
``.mcap`` or ``.db3``); :class:`SessionReader` reads a list of splits as one with rosbags'
``AnyReader``, using the message definitions stored in them, and names each topic as in
an un-namespaced graph (a graph started with ``--namespace`` records ``NS/joint_states``;
``/parameter_events`` and ``/rosout`` stay global, docs/design.md).

Stamps are ``builtin_interfaces/Time`` (of a rosbags dataclass or a live ROS message):
:func:`stamp_to_ns` gives exact integer ns (stamps are compared as equal or not, the stamp
rule of docs/design.md), :func:`stamp_to_seconds` float s, and :func:`seconds_since` turns
arrays of ns into s from a start. The first two are pneubot_description's node_support
functions, the one definition for every package.

Every per-sample topic of the graph (docs/design.md, "QoS") must hold every sample of the
session: the stamp rule gives each message the stamp of the sample it was computed from,
so a sample missing from a topic is a stamp present on the others and absent from it
(:func:`missing_samples`).

Example
-------
>>> name, session_dir, splits, notes = resolve_bag('sessions/demo/bag')     # doctest: +SKIP
>>> with SessionReader(splits) as reader:                                   # doctest: +SKIP
...     for topic, log_ns, msg, raw in reader.messages(['/joint_states']):
...         t_ns = stamp_to_ns(msg.header.stamp)
>>> stamps = read_stamps('sessions/demo/bag', PER_SAMPLE_TOPICS)            # doctest: +SKIP
>>> missing_samples(stamps)                                                 # doctest: +SKIP
{}
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from pneubot_common.node_support import stamp_to_ns, stamp_to_seconds

from .sessionmeta import SESSION_FILE, split_dirs

__all__ = [
    'BagError',
    'PER_SAMPLE_TOPICS',
    'GLOBAL_TOPICS',
    'BAG_SUFFIXES',
    'stamp_to_ns',
    'stamp_to_seconds',
    'seconds_since',
    'split_dirs',
    'bag_files',
    'resolve_bag',
    'check_split',
    'error_line',
    'graph_namespace',
    'local_topic',
    'SessionReader',
    'Columns',
    'read_stamps',
    'missing_samples',
]

#: Topics with one message per control sample, stamped with that sample (docs/design.md).
PER_SAMPLE_TOPICS = ('/joint_states', '/ft_sensor/wrench', '/sim/ground_truth', '/valve_state',
                     '/valve_command', '/joint_demand', '/servo/state', '/admittance/state')
#: Topics that stay global under a namespace (docs/design.md): recorded and read unprefixed.
GLOBAL_TOPICS = ('/parameter_events', '/rosout')
#: The storage files of one split.
BAG_SUFFIXES = ('.mcap', '.db3')
_SPLIT_RE = re.compile(r'^split_\d{4,}$')


class BagError(ValueError):
    """A path that holds no readable session (not a bag, a killed split, a damaged file)."""


# ---------------------------------------------------------------------------- stamps
def seconds_since(stamps_ns, t0_ns=0):
    """Integer ns (one or an array) as float s from ``t0_ns``: ``(ns - t0_ns) / 1e9``.

    The difference is taken in int64 ns first, so a session time keeps its ns resolution
    even when the stamps are wall-clock (about 1.7e18 ns).
    """
    return (np.asarray(stamps_ns, dtype=np.int64) - t0_ns) / 1e9


# ---------------------------------------------------------------------------- finding the splits
def bag_files(split_dir):
    """The storage files (``.mcap``, ``.db3``) of one split folder, sorted by name."""
    return sorted(p for p in Path(split_dir).iterdir() if p.suffix in BAG_SUFFIXES and p.is_file())


def _session_name(path):
    path = Path(path).resolve()
    if path.name == 'bag' or _SPLIT_RE.match(path.name):
        return f'{path.parent.name}/{path.name}'
    return path.name


def resolve_bag(path):
    """``(name, session_dir or None, [split folders], notes)`` of a session path; raises BagError.

    ``path`` is a session folder (its complete ``split_NNNN`` folders, in order, with a note
    for each split a killed recorder left without ``metadata.yaml``), one split folder, or
    the ``.mcap``/``.db3`` file of one. ``session_dir`` is the folder holding ``session.yaml``
    when there is one.
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or folder')
    if p.is_file():
        if p.suffix in BAG_SUFFIXES:
            if not (p.parent / 'metadata.yaml').is_file():
                raise BagError(f'{p}: its folder has no metadata.yaml (a split left by a killed '
                               f'recorder?); run ./pneubot recover {p.parent} first')
            p = p.parent
        else:
            raise BagError(f'{p}: not a rosbag2 bag (expected a session folder, a split folder '
                           'with metadata.yaml, or its .mcap/.db3 file)')
    if (p / 'metadata.yaml').is_file():
        session = p.parent if (p.parent / SESSION_FILE).is_file() else None
        return _session_name(p), session, [p], []
    splits = split_dirs(p)
    if splits:
        complete = [s for s in splits if (s / 'metadata.yaml').is_file()]
        notes = [f'{s.name} has no metadata.yaml (left by a killed recorder?) and is not in this report; '
                 f'./pneubot recover {p} rebuilds it' for s in splits if s not in complete]
        if not complete:
            raise BagError(f'{p}: none of its {len(splits)} splits has a metadata.yaml (a killed '
                           f'recorder?); run ./pneubot recover {p} first')
        return _session_name(p), p, complete, notes
    if any(q.suffix in BAG_SUFFIXES for q in p.iterdir() if q.is_file()):
        raise BagError(f'{p}: has a bag file but no metadata.yaml (a split left by a killed recorder?); '
                       f'run ./pneubot recover {p} first')
    raise BagError(f'{p}: not a rosbag2 bag or session folder (no metadata.yaml, no split_NNNN folders)')


def check_split(split):
    """Open one split on its own so a damaged one is named; BagError if it cannot be read."""
    from rosbags.rosbag2 import Reader
    try:
        with Reader(split) as reader:
            reader.message_count
    except Exception as err:  # noqa: BLE001 - rosbags raises several kinds for a damaged bag
        raise BagError(f'{split}: cannot read this bag ({error_line(err)})') from None


def error_line(err):
    """The first line of an exception's text (its type name when it has none), at most 300 characters."""
    text = str(err).strip() or type(err).__name__
    return text.splitlines()[0][:300]


# ---------------------------------------------------------------------------- reading
def graph_namespace(topics, namespace=None):
    """The namespace of the graph recorded in ``topics`` ('' for none): ``namespace`` if given,
    else the one prefix under which /joint_states was recorded."""
    if namespace is not None:
        return '/' + namespace.strip('/') if namespace.strip('/') else ''
    if '/joint_states' in topics:
        return ''
    found = sorted({t[:-len('/joint_states')] for t in topics if t.endswith('/joint_states')})
    return found[0] if len(found) == 1 else ''


def local_topic(topic, ns):
    """A recorded topic's name as in an un-namespaced graph."""
    if ns and topic.startswith(ns + '/') and topic not in GLOBAL_TOPICS:
        return topic[len(ns):]
    return topic


class SessionReader:
    """The splits of one session read as one (rosbags ``AnyReader``), topics as in an un-namespaced graph.

    ``namespace``: the recorded graph's (``./pneubot up --namespace``); None finds it from the
    topics (:func:`graph_namespace`), '' reads the topics as recorded. Use as a context
    manager; rosbags' own errors pass through (the caller names the file).

    Attributes (once open): ``namespace``; ``present``, ``{topic: {'type', 'messages'}}`` of
    every recorded topic.
    """

    def __init__(self, splits, namespace=None):
        self.splits = [Path(s) for s in splits]
        self._wanted_namespace = namespace
        self._reader = None
        self.namespace = ''
        self.present = {}
        self._local = {}

    def __enter__(self):
        from rosbags.highlevel import AnyReader
        reader = AnyReader(self.splits)
        reader.open()
        self._reader = reader
        self.namespace = graph_namespace({c.topic for c in reader.connections}, self._wanted_namespace)
        self._local = {c.topic: local_topic(c.topic, self.namespace) for c in reader.connections}
        self.present = {}
        for c in reader.connections:
            entry = self.present.setdefault(self._local[c.topic], {'type': c.msgtype, 'messages': 0})
            entry['messages'] += c.msgcount
        return self

    def __exit__(self, *exc):
        if self._reader is not None:
            self._reader.close()
            self._reader = None
        return False

    def connections(self, topics):
        """``[(topic, rosbags connection)]`` of the recorded connections of ``topics``."""
        wanted = set(topics)
        return [(self._local[c.topic], c) for c in self._reader.connections if self._local[c.topic] in wanted]

    def count(self, topics):
        """Number of messages recorded on ``topics``."""
        return sum(c.msgcount for _, c in self.connections(topics))

    def messages(self, topics):
        """``(topic, receive time ns, deserialised message, CDR bytes)`` of ``topics``, in receive order.

        None when the session recorded none of ``topics`` (rosbags reads every message for an
        empty connection list).
        """
        reader = self._reader
        conns = [c for _, c in self.connections(topics)]
        if not conns:
            return
        for conn, log_ns, raw in reader.messages(connections=conns):
            yield self._local[conn.topic], int(log_ns), reader.deserialize(raw, conn.msgtype), raw


class Columns:
    """Row collector for one topic; ``arrays()`` stacks every field into a numpy array.

    Example
    -------
    >>> c = Columns()
    >>> c.add(stamp_ns=10, force=(1.0, 2.0)); c.add(stamp_ns=20, force=(3.0, 4.0))
    >>> c.arrays()['force'].shape
    (2, 2)
    """

    def __init__(self):
        self.rows = {}

    def add(self, **fields):
        for k, v in fields.items():
            self.rows.setdefault(k, []).append(v)

    def arrays(self):
        """``{field: numpy array}``; a field of strings stays a list."""
        out = {}
        for k, v in self.rows.items():
            if v and isinstance(v[0], str):
                out[k] = list(v)
            else:
                out[k] = np.asarray(v)
        return out


def read_stamps(session_dir, topics, complete_only=True, namespace=''):
    """``{topic: sorted stamps ns}`` of ``topics`` over every split of a session, read as one.

    ``namespace``: the recorded graph's (its topics are ``NAMESPACE/joint_states``, ...); the
    keys are the topic names without it. ``complete_only``: leave out a split still open (or
    left by a killed recorder before ``./pneubot recover``).
    """
    prefix = '/' + namespace.strip('/') if namespace and namespace.strip('/') else ''
    wanted = {prefix + t: t for t in topics}
    out = {t: [] for t in topics}
    dirs = split_dirs(session_dir, complete_only=complete_only)
    if not dirs:
        return out
    with SessionReader(dirs, namespace='') as reader:      # exactly NAMESPACE + topic, as recorded
        for topic, _, msg, _ in reader.messages(wanted):
            out[wanted[topic]].append(stamp_to_ns(msg.header.stamp))
    return {t: sorted(v) for t, v in out.items()}


def missing_samples(stamps, first_ns=None):
    """Per topic, the samples (stamps) it lacks within its recorded span: ``{topic: [stamp ns]}``.

    A sample is any stamp present on some topic of ``stamps``; a topic lacks it when the stamp
    lies between that topic's first and last message (or from ``first_ns`` on) and is not among
    its own. Topics that lack nothing are left out, so an empty dict means a complete session.
    """
    samples = sorted(set().union(*[set(v) for v in stamps.values()])) if stamps else []
    out = {}
    for topic, own in stamps.items():
        if not own:
            continue
        lo = own[0] if first_ns is None else max(own[0], first_ns)
        have = set(own)
        gone = [s for s in samples if lo <= s <= own[-1] and s not in have]
        if gone:
            out[topic] = gone
    return out
