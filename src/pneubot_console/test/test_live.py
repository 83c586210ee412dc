"""The live snapshot: newest values, the 10 s traces, warnings for missing nodes and stale data."""
import math

import pytest

from pneubot_console.live import SILENT_S, STALE_S, AdmittanceSample, LiveState

GRAPH = {'pneubot_sim', 'pneubot_servo', 'pneubot_admittance', 'pneubot_trajectory'}


def sample(t, y=0.45, **kw):
    base = dict(t_s=t, reference=(-0.1, 0.45), measured=(-0.1, y), force=(0.5, 3.0), stiffness=(50.0, 150.0),
                damping=(50.0, 60.0))
    base.update(kw)
    return AdmittanceSample(**base)


def test_snapshot_carries_the_newest_values_in_the_task_frame():
    live = LiveState()
    live.update_nodes(GRAPH)
    live.update_safety(1, 'reset', 'pneubot_sim')
    live.update_admittance(sample(1.00, y=0.46), wall_s=100.0)
    live.update_admittance(sample(1.05, y=0.47), wall_s=100.05)
    s = live.snapshot(100.1)
    assert s['endpoint'] == {'x': -0.1, 'y': 0.47}
    assert s['stiffness'] == {'x': 50.0, 'y': 150.0} and s['damping'] == {'x': 50.0, 'y': 60.0}
    assert s['force'] == {'x': 0.5, 'y': 3.0}
    assert s['safety'] == {'state': 'OK', 'label': 'OK', 'level': 'ok', 'reason': 'reset', 'source': 'pneubot_sim'}
    assert s['point'] == [1.05, -0.1, 0.45, -0.1, 0.47]
    assert s['data_age_s'] == pytest.approx(0.05) and not s['stale']
    assert s['warnings'] == [] and s['missing'] == []


def test_traces_keep_the_window_and_restart_when_the_stamps_go_back():
    live = LiveState(window_s=10.0)
    for k in range(301):                           # 15 s at 20 Hz
        live.update_admittance(sample(k * 0.05), wall_s=k * 0.05)
    tr = live.trace()
    assert tr[-1][0] == pytest.approx(15.0)
    assert tr[0][0] == pytest.approx(5.0)          # 10 s back, inclusive
    assert len(tr) == 201
    live.update_admittance(sample(15.0), wall_s=15.1)      # the same stamp again: not a new point
    assert len(live.trace()) == 201
    live.update_admittance(sample(0.5), wall_s=16.0)       # a restarted graph's clock
    assert [r[0] for r in live.trace()] == [0.5]


def test_missing_nodes_and_stale_data_are_warned_about():
    live = LiveState()
    assert live.snapshot(0.0)['missing'] is None           # not looked yet
    live.update_nodes({'pneubot_servo', 'pneubot_admittance'})
    live.update_admittance(sample(1.0), wall_s=10.0)
    s = live.snapshot(10.0 + STALE_S + 0.2)
    assert s['missing'] == ['pneubot_sim or pneubot_driver', 'pneubot_trajectory']
    assert s['warnings'][0] == 'node missing: pneubot_sim or pneubot_driver, pneubot_trajectory'
    assert s['warnings'][1] == 'live data stale: no /admittance/state for 0.7 s'
    assert s['stale'] and s['safety']['state'] == 'UNKNOWN'
    assert 'safety state unknown: no /safety/status yet' in s['warnings']
    live.update_nodes(GRAPH | {'pneubot_driver'})
    assert live.missing_nodes() == []


def test_flags_become_warnings_while_the_data_is_fresh():
    live = LiveState()
    live.update_nodes(GRAPH)
    live.update_safety(1, '', 'sim')
    live.update_admittance(sample(1.0, flags={'wrench_stale': True, 'workspace_limited': True}), wall_s=1.0)
    assert live.warnings(1.1) == ['force sensor silent (wrench stale)', 'end-point held at the workspace limit']


def test_nan_commanded_point_is_none_for_json():
    live = LiveState()
    live.update_admittance(sample(1.0, commanded=(math.nan, 0.4)), wall_s=1.0)
    assert live.snapshot(1.0)['commanded'] == {'x': None, 'y': 0.4}


def test_reset_needs_the_confirmation_of_the_current_reason():
    live = LiveState()
    assert 'unknown' in live.reset_refusal('x')
    live.update_safety(2, 'stop requested (safety/stop)', 'pneubot_sim')
    assert live.reset_refusal('stop requested (safety/stop)') is None
    why = live.reset_refusal('no valve command for 60 ms')
    assert why == ("reset not sent: the confirmation names 'no valve command for 60 ms' but the reason now is "
                   "'stop requested (safety/stop)'; confirm again")
    live.update_safety(1, 'reset', 'pneubot_sim')
    assert live.reset_refusal('reset') == 'nothing to reset: the safety state is OK'


def test_window_must_be_positive():
    with pytest.raises(ValueError, match='window_s = 0 s: a positive number'):
        LiveState(window_s=0)


def test_a_killed_node_still_listed_is_missing_once_its_heartbeat_is_silent():
    # kill -9 leaves a node in the DDS node list for up to the participant lease (20 s);
    # its per-sample topic stops at once.
    live = LiveState()
    live.update_nodes(GRAPH)
    for topic in ('admittance/state', 'servo/state'):
        live.update_heard(topic, 10.0)
    assert live.missing_nodes(10.0 + SILENT_S) == []           # at the limit: not yet
    live.update_heard('servo/state', 10.8)
    assert live.missing_nodes(10.8) == ['pneubot_admittance']
    assert live.warnings(10.8)[0] == 'node missing: pneubot_admittance (silent 0.8 s: stopped or died)'
    assert live.silent_s('pneubot_servo', 10.8) is None and live.silent_s('pneubot_trajectory', 10.8) is None
    # Both heartbeats silent: no samples come, so the plant is named (the one listed), with the
    # shorter silence, and not the servo and the admittance that wait for them; the trajectory has none.
    assert live.missing_nodes(12.0) == ['pneubot_sim']
    assert live.warnings(12.0)[0] == 'node missing: pneubot_sim (silent 1.2 s: stopped or died)'
    live.update_heard('admittance/state', 12.0)
    assert live.missing_nodes(12.0) == ['pneubot_servo']
    # A node never heard (the graph starting) is judged by the node list only.
    fresh = LiveState()
    fresh.update_nodes(GRAPH)
    assert fresh.missing_nodes(100.0) == []
    with pytest.raises(ValueError, match="topic = 'wrench': one of admittance/state, servo/state"):
        fresh.update_heard('wrench', 1.0)
