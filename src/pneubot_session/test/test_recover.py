"""recover(): a split cut off by kill -9 is rebuilt up to its last complete chunk and reads back.

Also the session metadata that recover() updates (session.yaml) and its patient-id rule.
"""
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from pneubot_session.bagwriter import INFINITE_NS, SessionWriter, TopicQos, TypeRegistry
from pneubot_session.recover import RecoverError, needs_recovery, recover
from pneubot_session.sessionmeta import (
    SessionMeta, SessionMetaError, split_dirs, utc_iso, validate_patient_id)

S = 1_000_000_000
T0 = 1_700_000_000 * S

# The producer's clock for writers fed with explicit log times near T0: it stays at T0, so the
# writer's idle roll-over (which closes a quiet split once this clock passes its window) never
# closes a split between two writes; splits follow the messages' log times alone. (With the wall
# clock, years after T0, a split closed whenever the writer thread found its queue empty.)
STILL_CLOCK = lambda: T0  # noqa: E731
PER_CHUNK = 20
CHUNKS = 5
JS = 'sensor_msgs/msg/JointState'
QOS = [TopicQos(reliability='best_effort', history='unknown', depth=0, deadline_ns=INFINITE_NS)]


@pytest.fixture(scope='module')
def types():
    return TypeRegistry(prefixes=[])


def joint_state(types, k):
    store = types.typestore
    t = store.types
    msg = t[JS](header=t['std_msgs/msg/Header'](stamp=t['builtin_interfaces/msg/Time'](sec=k, nanosec=0),
                                               frame_id=''),
                name=['joint2', 'joint3'], position=np.array([0.001 * k, -0.001 * k]),
                velocity=np.array([], dtype=np.float64), effort=np.array([], dtype=np.float64))
    return bytes(store.serialize_cdr(msg, JS))


@pytest.fixture(scope='module')
def killed(tmp_path_factory, types):
    """An MCAP split as a killed recorder leaves it (no summary, no footer), and its chunk offsets."""
    root = tmp_path_factory.mktemp('killed')
    w = SessionWriter(root / 'session', split_s=600.0, types=types, flush_s=0, clock=STILL_CLOCK)
    w.add_topic('/joint_states', JS, QOS)
    for c in range(CHUNKS):
        for i in range(PER_CHUNK):
            k = c * PER_CHUNK + i
            w.write('/joint_states', joint_state(types, k), t_ns=T0 + k * 10_000_000)
        assert w.flush(wait_s=5.0)
    mcap = root / 'session' / 'split_0000' / 'split_0000.mcap'
    on_disk = mcap.read_bytes()     # what kill -9 would leave now
    w.close()
    with mcap.open('rb') as f:
        chunks = [(c.chunk_start_offset, c.chunk_length) for c in make_reader(f).get_summary().chunk_indexes]
    assert len(chunks) == CHUNKS
    return on_disk, chunks


def make_split(root, data, name='split_0000'):
    d = root / name
    d.mkdir(parents=True)
    (d / f'{name}.mcap').write_bytes(data)
    return d


def read_positions(split):
    with AnyReader([split]) as r:
        return [round(r.deserialize(d, c.msgtype).position[0] * 1000) for c, _, d in r.messages()]


@pytest.mark.parametrize('cut,complete', [
    ('end', CHUNKS),           # the whole file as left, every chunk complete
    ('mid3', 3),               # cut in the middle of chunk 3 (0-based): chunks 0..2 survive
    ('end1', 2),               # cut right after chunk 1, before its message index
    ('mid0', 0),               # cut inside the first chunk: nothing survives
])
def test_a_cut_split_is_rebuilt_up_to_its_last_complete_chunk(tmp_path, killed, cut, complete):
    data, chunks = killed
    at = {'end': len(data), 'mid3': chunks[3][0] + chunks[3][1] // 2,
          'end1': chunks[1][0] + chunks[1][1], 'mid0': chunks[0][0] + 100}[cut]
    split = make_split(tmp_path, data[:at])
    assert needs_recovery(split)
    with pytest.raises(FileNotFoundError, match='metadata'):
        Reader(split)                # no metadata.yaml, no footer: unreadable as left

    (result,) = recover(split)
    n = complete * PER_CHUNK
    assert result.message_count == n
    assert not needs_recovery(split)
    assert (split / 'split_0000.mcap.orig').read_bytes() == data[:at]
    assert read_positions(split) == list(range(n))
    with Reader(split) as r:
        assert r.message_count == n
        if n:
            (conn,) = r.connections
            assert conn.topic == '/joint_states' and conn.msgtype == JS
            assert conn.digest == 'RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e'
            assert conn.ext.serialization_format == 'cdr'
            assert TopicQos.from_rosbags(conn.ext.offered_qos_profiles[0]) == QOS[0]
            assert r.start_time == T0 and r.end_time == T0 + (n - 1) * 10_000_000 + 1
    meta = yaml.safe_load((split / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['version'] == 9 and meta['message_count'] == n
    if n:
        (topic,) = meta['topics_with_message_count']
        assert topic['message_count'] == n
        assert meta['duration']['nanoseconds'] == (n - 1) * 10_000_000


def test_a_killed_session_is_recovered_and_its_session_yaml_completed(tmp_path, killed, types):
    data, chunks = killed
    session = tmp_path / 'session'
    w = SessionWriter(session, split_s=600.0, types=types, flush_s=0, clock=STILL_CLOCK)
    w.add_topic('/joint_states', JS, QOS)
    for k in range(10):
        w.write('/joint_states', joint_state(types, 1000 + k), t_ns=T0 - S + k)
    w.close()
    SessionMeta(patient_id='P0042', preset='test1', start='2025-03-01T09:30:00.000Z',
                splits=['split_0000']).write(session)
    make_split(session, data[:chunks[2][0] + chunks[2][1]], name='split_0001')   # the killed one

    results = recover(session)
    assert [r.path.name for r in results] == ['split_0001'] and results[0].message_count == 60
    meta = SessionMeta.read(session)
    assert meta.recovered == ['split_0001'] and meta.splits == ['split_0000', 'split_0001']
    killed_at = (session / 'split_0001' / 'split_0001.mcap.orig').stat().st_mtime_ns
    assert meta.closed_cleanly is False and meta.end == utc_iso(killed_at)
    assert meta.patient_id == 'P0042'
    with AnyReader(split_dirs(session, complete_only=True)) as r:
        assert sum(1 for _ in r.messages()) == 70
    assert recover(session) == []    # nothing left to do


def test_a_sqlite3_split_is_recovered_from_its_committed_rows(tmp_path, types):
    w = SessionWriter(tmp_path / 's', split_s=600.0, storage='sqlite3', types=types, flush_s=0, clock=STILL_CLOCK)
    w.add_topic('/joint_states', JS, QOS)
    for k in range(30):
        w.write('/joint_states', joint_state(types, k), t_ns=T0 + k)
    assert w.flush(wait_s=5.0)                    # commit
    db = tmp_path / 's' / 'split_0000' / 'split_0000.db3'
    split = tmp_path / 'killed' / 'split_0000'
    split.mkdir(parents=True)
    shutil.copy(db, split / db.name)
    w.close()
    (result,) = recover(split)
    assert result.storage == 'sqlite3' and result.message_count == 30
    assert read_positions(split) == list(range(30))


def test_a_folder_without_splits_is_refused(tmp_path):
    with pytest.raises(RecoverError, match='neither a split'):
        recover(tmp_path)
    with pytest.raises(RecoverError, match='not a folder'):
        recover(tmp_path / 'missing')


@pytest.mark.parametrize('pid', ['P0042', 'S1-P017', 'site3_p042', 'PAT-2024-0001', '7'])
def test_pseudonyms_pass(pid):
    assert validate_patient_id(pid) == pid


@pytest.mark.parametrize('pid,why', [
    ('JohnSmith', 'no digit'), ('john smith', 'character'), ('anna_berg_7', 'two or more words'),
    ('P19800101', 'date'), ('0791234567890', '9 or more digits'), ('a.b@x1', 'character'),
    ('P' * 40 + '1', 'longer than 32'), ('01121985x', 'date'),
])
def test_ids_that_may_identify_someone_are_refused(pid, why):
    with pytest.raises(SessionMetaError, match=why):
        validate_patient_id(pid)


def test_session_yaml_round_trips_and_refuses_free_text(tmp_path):
    meta = SessionMeta(patient_id='P0042', preset='test2', trajectory='extend_retract', mode='sim',
                       start='2025-03-01T09:30:00.000Z')
    meta.add_counts({'/joint_states': 100, '/rosout': 5}, {'/joint_states': 98, '/rosout': 5},
                    {'/joint_states': JS})
    meta.write(tmp_path)
    back = SessionMeta.read(tmp_path)
    assert back == meta and back.lost == 2
    assert back.topics['/joint_states'] == {'type': JS, 'received': 100, 'written': 98}
    raw = yaml.safe_load((tmp_path / 'session.yaml').read_text())['pneubot_session']
    assert raw['format'] == 1 and raw['end'] is None
    with pytest.raises(SessionMetaError, match='preset'):
        SessionMeta(preset='knee pain, test 1')
    with pytest.raises(SessionMetaError, match='mode'):
        SessionMeta(mode='clinic')
    assert Path(tmp_path / 'session.yaml').is_file()
    # The force calibration in use: file, date, hash; round trips, and nothing else is taken.
    cal = {'file': '/data/force_cal.yaml', 'date': '2026-01-02T03:04:05Z', 'sha256': 'ab' * 32}
    meta.force_calibration = cal
    meta.write(tmp_path)
    assert SessionMeta.read(tmp_path).force_calibration == cal
    with pytest.raises(SessionMetaError, match='force_calibration'):
        SessionMeta(force_calibration={'file': '/data/force_cal.yaml', 'note': 'free text'})


def test_messages_lost_in_transport_count_as_lost_across_recording_intervals(tmp_path):
    meta = SessionMeta(mode='sim')
    meta.add_counts({'/joint_states': 100}, {'/joint_states': 100}, {'/joint_states': JS}, {'/joint_states': 3})
    meta.add_counts({'/joint_states': 50}, {'/joint_states': 49}, {'/joint_states': JS},
                    {'/servo/state': 2})                          # a topic that never arrived at all
    assert meta.topics['/joint_states'] == {'type': JS, 'received': 150, 'written': 149, 'lost_in_transport': 3}
    assert meta.topics['/servo/state'] == {'type': '', 'received': 0, 'written': 0, 'lost_in_transport': 2}
    assert meta.lost == 1 + 3 + 2
    meta.add_counts({}, {}, {}, superseded={'/safety/status': 1})    # a latched state replaced: not lost
    assert meta.topics['/safety/status'] == {'type': '', 'received': 0, 'written': 0, 'superseded': 1}
    assert meta.lost == 6
    meta.write(tmp_path)
    assert SessionMeta.read(tmp_path).lost == 6
