"""Therapy trajectories: minimum-jerk timing, shapes, YAML loading, the player."""

import math

import numpy as np
import pytest

from pneubot_admittance.errors import TrajectoryError
from pneubot_admittance.trajectory import (
    Circle, ExtendRetract, FigureEight, Reach, Sequence, Trajectory, TrajectoryPlayer,
    load_trajectory, minimum_jerk)

SHIPPED = {                 # file: (duration s, largest distance from the anchor m)
    'extend_retract.yaml': (30.0, 0.20),
    'reach.yaml': (36.0, 0.15),
    'circle.yaml': (16.0, 0.12),
    'figure_eight.yaml': (24.0, 0.10),
}


def test_minimum_jerk_boundary_conditions_and_derivatives():
    s, ds, dds = minimum_jerk(np.array([0.0, 1.0]))
    np.testing.assert_array_equal(s, [0.0, 1.0])
    np.testing.assert_array_equal(ds, [0.0, 0.0])
    np.testing.assert_array_equal(dds, [0.0, 0.0])
    s, ds, dds = minimum_jerk(0.5)
    assert (float(s), float(ds), float(dds)) == (0.5, 1.875, 0.0)
    # derivatives agree with finite differences of s
    tau = np.linspace(0.01, 0.99, 99)
    h = 1e-6
    np.testing.assert_allclose(minimum_jerk(tau)[1],
                               (minimum_jerk(tau + h)[0] - minimum_jerk(tau - h)[0]) / (2 * h),
                               atol=1e-6)
    np.testing.assert_allclose(minimum_jerk(tau)[2],
                               (minimum_jerk(tau + h)[1] - minimum_jerk(tau - h)[1]) / (2 * h),
                               atol=1e-5)
    # clipped outside [0, 1]: at rest before and after
    assert float(minimum_jerk(-0.3)[0]) == 0.0 and float(minimum_jerk(1.7)[0]) == 1.0


def test_extend_retract_follows_fig_8():
    seg = ExtendRetract(amplitude_m=0.20, axis='y', duration_s=4.0, dwell_s=1.0)
    assert seg.duration_s == 10.0
    times = np.array([0.0, 2.0, 4.0, 4.5, 5.0, 7.0, 9.0, 9.5, 10.0])
    p, v, a = seg.evaluate(times)
    np.testing.assert_allclose(p[:, 1], [0.0, 0.10, 0.20, 0.20, 0.20, 0.10, 0.0, 0.0, 0.0],
                               atol=1e-15)
    np.testing.assert_array_equal(p[:, 0], 0.0)                   # no motion in x
    np.testing.assert_allclose(v[[0, 2, 3, 4, 6, 7, 8], 1], 0.0, atol=1e-15)
    np.testing.assert_allclose(a[[0, 2, 4, 6], 1], 0.0, atol=1e-15)
    assert v[1, 1] == pytest.approx(1.875 * 0.20 / 4.0)           # peak speed, extending
    assert v[5, 1] == pytest.approx(-1.875 * 0.20 / 4.0)          # and retracting


SEGMENTS = [
    ExtendRetract(amplitude_m=-0.1, axis='x', duration_s=2.0, dwell_s=0.5),
    Reach(target_xy=(0.05, 0.12), duration_s=1.5, dwell_s=0.3),
    Circle(radius_m=0.06, period_s=4.0, turns=2),
    Circle(radius_m=0.04, period_s=3.0, initial_direction='down'),
    FigureEight(width_m=0.2, height_m=0.08, period_s=5.0),
]


@pytest.mark.parametrize('seg', SEGMENTS, ids=lambda s: s.type_name)
def test_segments_are_smooth_and_their_derivatives_agree(seg):
    start = np.array([0.01, -0.02])
    t = np.linspace(0.0, seg.duration_s, 2001)
    p, v, a = seg.evaluate(t, start)
    np.testing.assert_allclose(p[0], start, atol=1e-15)
    np.testing.assert_allclose(p[-1], seg.end_offset(start), atol=1e-12)
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-12)       # start and end at rest
    np.testing.assert_allclose(a[[0, -1]], 0.0, atol=1e-12)
    dt = t[1] - t[0]
    np.testing.assert_allclose(np.gradient(p, dt, axis=0)[1:-1], v[1:-1],
                               atol=2e-4 * np.max(np.abs(v)))
    # minimum-jerk moves start and end with a jerk step: allow j_max dt there
    jerk_max = np.max(np.abs(np.diff(a, axis=0))) / dt
    np.testing.assert_allclose(np.gradient(v, dt, axis=0)[1:-1], a[1:-1],
                               atol=2e-3 * np.max(np.abs(a)) + jerk_max * dt)


def test_circle_geometry():
    circle = Circle(radius_m=0.06, period_s=4.0, turns=2)
    t = np.linspace(0.0, circle.duration_s, 8001)
    p, v, _ = circle.evaluate(t)
    centre = np.array([0.0, 0.06])                              # 0.06 m further along reach
    np.testing.assert_allclose(np.linalg.norm(p - centre, axis=1), 0.06, atol=1e-12)
    assert np.max(p[:, 1]) == pytest.approx(0.12, abs=1e-6)   # the diameter, in reach
    assert v[1, 0] > 0.0                                        # first moves up
    assert circle.duration_s == 8.0


def test_figure_eight_geometry():
    fig = FigureEight(width_m=0.2, height_m=0.08, period_s=5.0, turns=1)
    p = fig.evaluate(np.linspace(0.0, fig.duration_s, 4001))[0]
    assert np.max(p[:, 1]) == pytest.approx(0.10, abs=1e-5)
    assert np.min(p[:, 1]) == pytest.approx(-0.10, abs=1e-5)
    assert np.max(p[:, 0]) == pytest.approx(0.04, abs=1e-5)
    assert np.min(p[:, 0]) == pytest.approx(-0.04, abs=1e-5)


def test_sequence_of_reaches_with_repetitions():
    seq = Sequence([Reach((0.0, 0.1), 1.0), Reach((0.05, 0.0), 2.0, dwell_s=0.5),
                    Reach((0.0, 0.0), 1.0)], repetitions=3)
    assert seq.duration_s == pytest.approx(3 * 4.5)
    p, v, _ = seq.evaluate(np.array([1.0, 3.0, 3.5, 4.5, 5.5, 9.0]))
    np.testing.assert_allclose(p, [[0.0, 0.1], [0.05, 0.0], [0.05, 0.0], [0.0, 0.0],
                                   [0.0, 0.1], [0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(v, 0.0, atol=1e-12)
    traj = Trajectory(seq.segments, repetitions=3, start_xy=(0.2, 0.4))
    np.testing.assert_allclose(traj.evaluate(1.0)[0], [0.2, 0.5])
    np.testing.assert_allclose(traj.last_point(), [0.2, 0.4])


# -- the player ----------------------------------------------------------------------------

def _play(player, t0, t1, dt):
    times = np.arange(t0, t1 + 0.5 * dt, dt)
    samples = [player.sample(t) for t in times]
    xy = np.array([s[0] for s in samples])
    vxy = np.array([s[1] for s in samples])
    return times, xy, vxy, [s[2] for s in samples]


def test_start_approaches_from_an_arbitrary_point_without_a_jump(dt_s):
    traj = Trajectory([ExtendRetract(0.2)], start_xy=(0.0, 0.4))
    v_max = 0.05
    player = TrajectoryPlayer(traj, dt_s, approach_speed_mps=v_max)
    assert player.sample(0.0) == (None, None, 'idle')
    current = np.array([0.3, 0.2])
    assert player.start(current, t_s=1.0)
    distance = float(np.linalg.norm(current - [0.0, 0.4]))
    assert player.approach_duration_s == pytest.approx(
        math.ceil(1.875 * distance / v_max / dt_s - 1e-9) * dt_s)
    assert not player.start([0.0, 0.0], t_s=1.5)                    # busy: refused
    times, xy, vxy, phases = _play(player, 1.0, 1.0 + player.approach_duration_s + 10.5, dt_s)
    np.testing.assert_allclose(xy[0], current, atol=1e-15)          # starts where the arm is
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    approach = np.array([ph == 'approach' for ph in phases])
    assert np.max(steps[approach[1:]]) <= v_max * dt_s * (1.0 + 1e-9)
    assert np.max(np.linalg.norm(vxy[approach], axis=1)) <= v_max * (1.0 + 1e-9)
    # whole play: no step larger than the faster of the approach and the trajectory (0.094 m/s)
    assert np.max(steps) <= max(v_max, 1.875 * 0.2 / 4.0) * dt_s * (1.0 + 1e-9)
    assert phases[0] == 'approach' and 'running' in phases and phases[-1] == 'done'
    first_running = phases.index('running')
    np.testing.assert_allclose(xy[first_running], [0.0, 0.4], atol=1e-9)
    np.testing.assert_allclose(xy[-1], [0.0, 0.4], atol=1e-12)
    np.testing.assert_allclose(vxy[-1], 0.0)
    i_peak = first_running + 400                                    # 4 s into the run
    np.testing.assert_allclose(xy[i_peak], [0.0, 0.6], atol=1e-9)


def test_a_short_approach_lasts_the_minimum(dt_s):
    player = TrajectoryPlayer(Trajectory([Reach((0.1, 0.0), 1.0)]), dt_s, min_approach_s=0.5)
    player.start([0.2, 0.3], t_s=0.0)                             # no start_xy: anchored here
    assert player.approach_duration_s == pytest.approx(0.5)
    np.testing.assert_allclose(player.anchor_xy, [0.2, 0.3])
    xy, _, phase = player.sample(0.5 + 1.0)
    assert phase == 'done'
    np.testing.assert_allclose(xy, [0.3, 0.3])


def test_stop_decelerates_smoothly_and_holds(dt_s):
    traj = Trajectory([ExtendRetract(0.2)], start_xy=(0.0, 0.4))
    player = TrajectoryPlayer(traj, dt_s, stop_time_s=0.5)
    player.start([0.0, 0.4], t_s=0.0)                               # approach of 0.5 s
    t_stop = 0.5 + 2.0                                              # mid-extension: 0.094 m/s
    before = _play(player, 0.0, t_stop - dt_s, dt_s)
    p0, v0, _ = player.sample(t_stop)
    assert v0[1] == pytest.approx(0.09375)
    assert player.stop(t_stop)
    assert player.phase == 'stopping'
    times, xy, vxy, phases = _play(player, t_stop, t_stop + 1.5, dt_s)
    np.testing.assert_allclose(xy[0], p0, atol=1e-15)               # position continuous
    np.testing.assert_allclose(vxy[0], v0, atol=1e-15)              # velocity continuous
    speed = vxy[:, 1]
    stopping = np.array([ph == 'stopping' for ph in phases])
    assert np.all(np.diff(speed[stopping]) <= 1e-15)                # only slows down
    assert stopping.sum() == 50                                     # 0.5 s at 100 Hz
    assert phases[-1] == 'holding'
    np.testing.assert_allclose(xy[-1], p0 + v0 * 0.5 / 2.0, atol=1e-12)
    held = xy[stopping.sum():]
    assert np.all(held == xy[-1])                                   # holds still
    assert np.all(vxy[stopping.sum():] == 0.0)
    steps = np.abs(np.diff(np.concatenate((before[1][:, 1], xy[:, 1]))))
    assert np.max(steps) <= 0.09375 * dt_s * (1.0 + 1e-9)
    # the reported velocity is the derivative of the reported position
    np.testing.assert_allclose(np.gradient(xy[:50, 1], dt_s)[1:-1], speed[1:49], atol=2e-4)
    assert not player.stop(t_stop + 2.0)                             # already holding


def test_hold_and_restart_after_hold(dt_s):
    player = TrajectoryPlayer(Trajectory([Reach((0.0, 0.1), 1.0)], start_xy=(0.1, 0.4)), dt_s)
    player.hold([0.12, 0.41])
    xy, v, phase = player.sample(3.0)
    assert phase == 'holding'
    np.testing.assert_allclose(xy, [0.12, 0.41])
    np.testing.assert_array_equal(v, [0.0, 0.0])
    assert player.start(xy, t_s=3.0)
    np.testing.assert_allclose(player.sample(3.0)[0], [0.12, 0.41])


def test_start_refuses_an_unreachable_anchored_trajectory(dt_s):
    reachable = lambda p: p[1] <= 0.55                              # noqa: E731
    player = TrajectoryPlayer(Trajectory([ExtendRetract(0.2)]), dt_s, reachable=reachable)
    with pytest.raises(TrajectoryError, match=r"segments\[0\] \(extend_retract\).*amplitude_m"):
        player.start([0.0, 0.4], t_s=0.0)
    assert player.phase == 'idle'
    assert player.start([0.0, 0.3], t_s=0.0)


# -- YAML ----------------------------------------------------------------------------------

GOOD_HEADER = 'start_xy: [0.0, 0.4]\nrepetitions: 2\nsegments:\n'

INVALID = [
    ('missing_field.yaml', GOOD_HEADER + '  - {type: circle, period_s: 4.0}\n',
     'segments[0] (circle)', 'radius_m', 'missing'),
    ('unknown_type.yaml', GOOD_HEADER + '  - {type: reach, target_xy: [0, 0.1], duration_s: 1}\n'
     '  - {type: spiral, radius_m: 0.1}\n', 'segments[1]', 'type', "unknown type 'spiral'"),
    ('zero_duration.yaml', GOOD_HEADER + '  - {type: extend_retract, amplitude_m: 0.2, '
     'duration_s: 0.0}\n', 'segments[0] (extend_retract)', 'duration_s', 'must be > 0 s'),
    ('negative_period.yaml', GOOD_HEADER + '  - {type: reach, target_xy: [0, 0.1], '
     'duration_s: 1}\n  - {type: figure_eight, name: big eight, width_m: 0.2, height_m: 0.1, '
     'period_s: -3}\n', "segments[1] 'big eight' (figure_eight)", 'period_s', 'must be > 0 s'),
    ('typo.yaml', GOOD_HEADER + '  - {type: reach, target_xy: [0, 0.1], duration_s: 1, '
     'dwel_s: 1}\n', 'segments[0] (reach)', 'dwel_s', 'unknown field'),
    ('string_number.yaml', GOOD_HEADER + '  - {type: circle, radius_m: "0.05", period_s: 4}\n',
     'segments[0] (circle)', 'radius_m', 'must be a number'),
    ('bad_point.yaml', GOOD_HEADER + '  - {type: reach, target_xy: [0.1], duration_s: 1}\n',
     'segments[0] (reach)', 'target_xy', 'must be [x, y]'),
    ('fractional_turns.yaml', GOOD_HEADER + '  - {type: circle, radius_m: 0.05, period_s: 4, '
     'turns: 1.5}\n', 'segments[0] (circle)', 'turns', 'whole number'),
    ('no_segments.yaml', 'start_xy: [0.0, 0.4]\n', None, 'segments', 'missing'),
    ('empty_segments.yaml', 'segments: []\n', None, 'segments', 'non-empty list'),
    ('zero_repetitions.yaml', 'repetitions: 0\nsegments:\n  - {type: extend_retract, '
     'amplitude_m: 0.2, duration_s: 4}\n', None, 'repetitions', 'whole number >= 1'),
]


@pytest.mark.parametrize('name, text, entry, field, reason', INVALID, ids=[c[0] for c in INVALID])
def test_invalid_files_are_refused_naming_file_entry_and_field(
        write_yaml, name, text, entry, field, reason):
    path = write_yaml(name, text)
    with pytest.raises(TrajectoryError) as err:
        load_trajectory(path)
    message = str(err.value)
    assert str(path) in message
    assert f"field '{field}'" in message
    assert reason in message
    if entry is not None:
        assert entry in message
    assert err.value.field == field and err.value.path == str(path)


def test_unreachable_point_is_refused_at_load(write_yaml):
    path = write_yaml('too_far.yaml', GOOD_HEADER +
                      '  - {type: reach, name: out, target_xy: [0.0, 0.05], duration_s: 1}\n'
                      '  - {type: extend_retract, amplitude_m: 0.2, duration_s: 4.0}\n')

    def reachable(point):                   # a workspace that ends at 0.6 m of reach
        return point[1] <= 0.6

    with pytest.raises(TrajectoryError) as err:
        load_trajectory(path, reachable=reachable)
    message = str(err.value)
    assert str(path) in message
    assert 'segments[1] (extend_retract)' in message
    assert "field 'amplitude_m'" in message and 'is not reachable' in message
    # the first unreachable point, found on a 20 ms grid, lies just past 0.6 m
    y = float(message.split('point (')[1].split(')')[0].split(',')[1])
    assert 0.6 < y <= 0.61
    # the anchor itself
    with pytest.raises(TrajectoryError, match="field 'start_xy'.*not reachable"):
        load_trajectory(path, reachable=lambda p: p[1] < 0.3)
    # and the same file loads where the workspace is large enough
    traj = load_trajectory(path, reachable=lambda p: p[1] <= 0.7)
    assert traj.duration_s == pytest.approx(2 * (1.0 + 10.0))


def test_unreadable_and_malformed_files_are_named(write_yaml, tmp_path):
    missing = tmp_path / 'nowhere.yaml'
    with pytest.raises(TrajectoryError, match='nowhere.yaml: cannot read'):
        load_trajectory(missing)
    bad = write_yaml('bad.yaml', 'segments: [unclosed\n')
    with pytest.raises(TrajectoryError, match='bad.yaml: not valid YAML'):
        load_trajectory(bad)


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_shipped_trajectories_load(config_dir, name):
    duration, reach = SHIPPED[name]
    traj = load_trajectory(config_dir / 'trajectories' / name)
    assert traj.duration_s == pytest.approx(duration)
    anchor = np.array([0.1, 0.4])
    t = np.linspace(0.0, traj.duration_s, int(traj.duration_s / 0.01) + 1)
    p, v, _ = traj.evaluate(t, anchor_xy=anchor)
    np.testing.assert_allclose(p[0], anchor)
    np.testing.assert_allclose(p[-1], anchor, atol=1e-12)           # every one returns home
    np.testing.assert_allclose(v[[0, -1]], 0.0, atol=1e-12)
    assert np.max(np.linalg.norm(v, axis=1)) < 0.15                 # gentle, m/s
    if reach is not None:
        assert np.max(np.linalg.norm(p - anchor, axis=1)) == pytest.approx(reach, abs=1e-4)
    traj.check_reachable(lambda q: np.linalg.norm(q - anchor) <= 0.25, anchor_xy=anchor)
