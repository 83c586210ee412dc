"""Recover the split a killed recorder left open (``./pneubot recover DIR``).

After ``kill -9`` the last split of a session has no ``metadata.yaml``, and its
MCAP file stops somewhere in the data section: no summary, no footer, maybe a
chunk cut in half. :func:`recover_split` reads the file sequentially with the
``mcap`` library's ``StreamReader`` up to the last complete record (a chunk is
used only when it was written whole, so a cut chunk ends the read), and writes
the schemas, channels and messages it got into a fresh bag with
``rosbags.rosbag2.Writer`` (metadata version 9). The new bag's
``metadata.yaml`` has the per-topic counts, the start time and duration, each
topic's type, serialisation format, offered QoS profiles and RIHS01 type hash
(recomputed from the message definition stored in the schema), so rosbags'
Reader and AnyReader, rosbag2 and Foxglove open it. The original file is kept
beside it as ``<name>.mcap.orig`` (``keep_original=False`` deletes it).

A sqlite3 split is recovered the same way from the rows its last committed
transaction holds (the session writer commits every ``flush_s``).

Reference: MCAP specification, mcap.dev/spec (records, chunks, summary).

Example
-------
>>> for r in recover('sessions/20250301T093000Z'):     # doctest: +SKIP
...     print(r.summary())
"""
from __future__ import annotations

import argparse
import shutil
import sqlite3
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .bags import bag_files, split_dirs
from .bagwriter import TopicQos
from .sessionmeta import SESSION_FILE, SessionMeta, SessionMetaError, utc_iso

__all__ = ['RecoverError', 'RecoveredSplit', 'recover', 'recover_split', 'needs_recovery', 'main']

_EMPTY_HASH = 'RIHS01_' + '0' * 64


class RecoverError(ValueError):
    """A path that holds no split to recover."""


@dataclass
class RecoveredSplit:
    """What :func:`recover_split` read back from one split."""

    path: Path
    storage: str
    counts: dict = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    bytes_total: int = 0
    stopped_at: str = ''
    file_mtime_ns: int = 0

    @property
    def message_count(self):
        return sum(self.counts.values())

    def summary(self):
        span = ''
        if self.start_ns is not None:
            span = f', {(self.end_ns - self.start_ns) / 1e9:.3f} s from {utc_iso(self.start_ns)}'
        return (f'{self.path}: recovered {self.message_count} messages on {len(self.counts)} topics'
                f'{span} from {self.bytes_total} bytes of {self.storage}; {self.stopped_at}')


def needs_recovery(split_dir):
    """True for a split folder with a bag file but no metadata.yaml."""
    split_dir = Path(split_dir)
    return not (split_dir / 'metadata.yaml').is_file() and bool(bag_files(split_dir))


def _rihs01(name, msgdef):
    """RIHS01 hash of ``name`` from its concatenated .msg definition (REP 2011)."""
    store = get_typestore(Stores.EMPTY)
    try:
        store.register(get_types_from_msg(msgdef, name))
        return store.hash_rihs01(name)
    except Exception:  # noqa: BLE001 - fall back to rosbags' Jazzy store, then a zero hash
        try:
            return get_typestore(Stores.ROS2_JAZZY).hash_rihs01(name)
        except Exception:  # noqa: BLE001
            return _EMPTY_HASH


def _qos_list(text):
    """rosbags Qos list from a stored ``offered_qos_profiles`` string (v9 list or v8 codes)."""
    if not text:
        return []
    try:
        items = yaml.safe_load(text) if isinstance(text, str) else text
        if isinstance(items, str):  # v8 in a v9 writer's channel: a YAML string holding the list
            items = yaml.safe_load(items)
        return [TopicQos.from_dict(item).to_rosbags() for item in (items or [])]
    except (yaml.YAMLError, ValueError, TypeError, KeyError, AttributeError):
        return []  # a damaged profile: the topic is kept, its QoS recorded as unknown


class _Rewriter:
    """A fresh bag in a temporary folder, filled as the damaged one is read."""

    def __init__(self, split_dir, storage):
        self.split_dir = split_dir
        self.tmp_root = split_dir.parent / f'.{split_dir.name}.recovering'
        if self.tmp_root.exists():
            shutil.rmtree(self.tmp_root)
        self.tmp_root.mkdir()
        plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
        self.bag = Writer(self.tmp_root / split_dir.name, version=9, storage_plugin=plugin)
        self.bag.set_custom_data('pneubot.split', split_dir.name)
        self.bag.set_custom_data('pneubot.recovered', 'true')
        self.bag.open()
        self.conns = {}
        self.counts = {}
        self.start_ns = None
        self.end_ns = None

    def connect(self, key, topic, msgtype, msgdef, rihs01, encoding, qos_text):
        if key in self.conns:
            return
        self.conns[key] = self.bag.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01 or _rihs01(msgtype, msgdef),
            serialization_format=encoding or 'cdr', offered_qos_profiles=_qos_list(qos_text))
        self.counts.setdefault(topic, 0)

    def write(self, key, t_ns, data):
        conn = self.conns.get(key)
        if conn is None:
            return False
        self.bag.write(conn, t_ns, data)
        self.counts[conn.topic] += 1
        self.start_ns = t_ns if self.start_ns is None else min(self.start_ns, t_ns)
        self.end_ns = t_ns if self.end_ns is None else max(self.end_ns, t_ns)
        return True

    def finish(self, original, keep_original):
        self.bag.close()
        new_dir = self.tmp_root / self.split_dir.name
        if keep_original:
            original.rename(original.with_name(original.name + '.orig'))
        else:
            original.unlink()
        for item in sorted(new_dir.iterdir(), key=lambda p: p.name == 'metadata.yaml'):
            item.replace(self.split_dir / item.name)  # metadata.yaml last: its presence means done
        shutil.rmtree(self.tmp_root)

    def abort(self):
        try:
            self.bag.abort()
        finally:
            shutil.rmtree(self.tmp_root, ignore_errors=True)


def _read_mcap(path, out):
    """Copy every complete record of ``path`` into ``out``; returns why reading stopped."""
    schemas = {}
    with path.open('rb') as f:
        # No record is longer than the file: a cut or damaged length field ends the read instead of
        # asking for gigabytes; chunk CRCs (where written) stop at a chunk whose bytes were damaged.
        reader = StreamReader(f, skip_magic=False, emit_chunks=False, validate_crcs=True,
                              record_size_limit=max(1, path.stat().st_size))
        try:
            for record in reader.records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    schema = schemas.get(record.schema_id)
                    if schema is None:
                        continue
                    msgdef = schema.data.decode('utf-8')
                    out.connect(record.id, record.topic, schema.name, msgdef, None,
                                record.message_encoding, record.metadata.get('offered_qos_profiles', ''))
                elif isinstance(record, Message):
                    out.write(record.channel_id, record.log_time, record.data)
                elif isinstance(record, (DataEnd, Footer)):
                    return 'the file was complete (it has its data-end record)'
        except (McapError, EOFError, struct.error, ValueError, MemoryError, OverflowError) as err:
            return f'read up to the last complete record ({type(err).__name__} at the cut)'
    return 'read to the end of the file'


def _read_sqlite(path, out):
    """Copy every committed message of ``path`` into ``out``; returns a note."""
    conn = sqlite3.connect(f'file:{path}', uri=True)  # rolls back a hot journal on open
    try:
        defs = {row[0]: (row[1], row[2]) for row in conn.execute(
            'SELECT topic_type, encoded_message_definition, type_description_hash FROM message_definitions')}
        for tid, name, typ, fmt, qos, thash in conn.execute(
                'SELECT id, name, type, serialization_format, offered_qos_profiles, '
                'type_description_hash FROM topics ORDER BY id'):
            msgdef, dhash = defs.get(typ, ('', ''))
            out.connect(tid, name, typ, msgdef, thash or dhash, fmt, qos)
        for tid, t_ns, data in conn.execute('SELECT topic_id, timestamp, data FROM messages ORDER BY id'):
            out.write(tid, t_ns, data)
    except (sqlite3.DatabaseError, ValueError) as err:  # ValueError: a damaged text column (not UTF-8)
        return f'read the committed rows up to a database error ({err})'
    finally:
        conn.close()
    return 'read every committed row'


def recover_split(split_dir, keep_original=True):
    """Rebuild one split's bag and metadata.yaml from its storage file; returns a RecoveredSplit."""
    split_dir = Path(split_dir)
    if not split_dir.is_dir():
        raise RecoverError(f'{split_dir} is not a folder')
    files = bag_files(split_dir)
    if len(files) != 1:
        raise RecoverError(f'{split_dir} holds {len(files)} .mcap/.db3 files; one is expected')
    original = files[0]
    storage = 'mcap' if original.suffix == '.mcap' else 'sqlite3'
    out = _Rewriter(split_dir, storage)
    try:
        note = (_read_mcap if storage == 'mcap' else _read_sqlite)(original, out)
        stat = original.stat()
        result = RecoveredSplit(split_dir, storage, dict(out.counts), out.start_ns, out.end_ns,
                                stat.st_size, note, stat.st_mtime_ns)
        out.finish(original, keep_original)
    except BaseException:
        out.abort()
        raise
    return result


def recover(path, keep_original=True):
    """Recover every split of a session folder that lacks metadata.yaml (or the one split given).

    Updates the session's ``session.yaml`` (end: when the killed file was last
    written; ``closed_cleanly: false``; ``recovered``) when there is one.
    Returns the list of :class:`RecoveredSplit` (empty when nothing needed it).
    """
    path = Path(path)
    if not path.is_dir():
        raise RecoverError(f'{path} is not a folder')
    if bag_files(path):
        session_dir, todo = path.parent, ([path] if needs_recovery(path) else [])
    else:
        session_dir = path
        todo = [p for p in split_dirs(path) if needs_recovery(p)]
        if not split_dirs(path):
            raise RecoverError(f'{path} holds neither a split (.mcap/.db3) nor split_NNNN folders')
    results = [recover_split(p, keep_original) for p in todo]
    meta_file = session_dir / SESSION_FILE
    if results and meta_file.is_file():
        try:
            meta = SessionMeta.read(session_dir)
        except (SessionMetaError, OSError, yaml.YAMLError):
            return results
        if meta.end is None:  # the last write to disk, wall clock (the stamps may be sim time)
            meta.end = utc_iso(max(r.file_mtime_ns for r in results))
        meta.closed_cleanly = False
        meta.recovered = sorted(set(meta.recovered) | {r.path.name for r in results})
        meta.splits = [p.name for p in split_dirs(session_dir)]
        meta.write(session_dir)
    return results


def main(argv=None):
    """``python -m pneubot_session.recover DIR``: recover a session (or one split), print what was read."""
    parser = argparse.ArgumentParser(
        prog='pneubot recover',
        description='Rebuild the bag and metadata.yaml of a split left by a killed recorder.')
    parser.add_argument('dir', help='a session folder, or one split folder')
    parser.add_argument('--discard-original', action='store_true',
                        help='delete the damaged file instead of keeping it as <name>.orig')
    args = parser.parse_args(argv)
    try:
        results = recover(args.dir, keep_original=not args.discard_original)
    except RecoverError as err:
        print(f'pneubot recover: {err}', file=sys.stderr)
        return 2
    if not results:
        print(f'{args.dir}: every split is complete; nothing to recover')
    for r in results:
        print(r.summary())
    return 0


if __name__ == '__main__':
    sys.exit(main())
