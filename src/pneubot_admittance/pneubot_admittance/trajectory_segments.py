"""The segments of a therapy trajectory: extend and retract, reach, circle, figure-eight, sequence.

Each segment is a motion in the task plane (x vertical up, y horizontal reach, m), relative
to the point it starts from, timed by the minimum-jerk profile
s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (Flash & Hogan 1985); :mod:`pneubot_admittance.trajectory`
strings them into a programme, reads them from YAML and plays them. Its docstring has the
schema and the references.
"""
import math

import numpy as np

from pneubot_admittance.errors import TrajectoryError

__all__ = ['MIN_JERK_PEAK_SPEED_RATIO', 'MAX_ENTRY_S', 'PHASES', 'minimum_jerk', 'Segment', 'ExtendRetract',
           'Reach', 'Circle', 'FigureEight', 'Sequence',
           # the field checks and timing helpers the loader and the player (trajectory.py) share
           'number_field', 'positive_field', 'point_field', 'integral_minimum_jerk', 'TIME_TOL_S']

MIN_JERK_PEAK_SPEED_RATIO = 1.875
"""Peak speed of a minimum-jerk move over its mean speed, s'(1/2)."""

MAX_ENTRY_S = 3600.0
"""Longest entry (segment) whose points are checked for reachability, s: a longer one is refused."""

PHASES = ('idle', 'approach', 'running', 'stopping', 'holding', 'done')
"""``TrajectoryPlayer.sample`` phases."""

_AXIS_INDEX = {'x': 0, 'y': 1}
TIME_TOL_S = 1e-9      # phase ends within this of a sample instant count as reached


def minimum_jerk(tau):
    """Minimum-jerk profile and its first two derivatives.

    s = 10 tau^3 - 15 tau^4 + 6 tau^5, ds/dtau = 30 tau^2 (1 - tau)^2,
    d2s/dtau2 = 60 tau (1 - tau) (1 - 2 tau); tau is clipped to [0, 1].

    Parameters
    ----------
    tau : float or numpy.ndarray
        Normalised time t / T.

    Returns
    -------
    (s, ds, dds)
        Same shape as ``tau``; derivatives with respect to tau (divide by T
        and T^2 for time derivatives).
    """
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    t2 = t * t
    s = t2 * t * (10.0 - 15.0 * t + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - t) ** 2
    dds = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t)
    return s, ds, dds


def integral_minimum_jerk(sigma):
    """Integral of s over [0, sigma]: 2.5 sigma^4 - 3 sigma^5 + sigma^6 (sigma in [0, 1])."""
    x = np.clip(np.asarray(sigma, dtype=float), 0.0, 1.0)
    return x ** 4 * (2.5 - 3.0 * x + x * x)


# -- field checks -------------------------------------------------------------------------

def number_field(field, value, unit):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TrajectoryError(f'must be a number in {unit}, got {value!r}', field=field)
    value = float(value)
    if not math.isfinite(value):
        raise TrajectoryError(f'must be a finite number in {unit}, got {value}', field=field)
    return value


def positive_field(field, value, unit):
    value = number_field(field, value, unit)
    if value <= 0.0:
        raise TrajectoryError(f'must be > 0 {unit}, got {value}', field=field)
    return value


def _non_negative(field, value, unit):
    value = number_field(field, value, unit)
    if value < 0.0:
        raise TrajectoryError(f'must be >= 0 {unit}, got {value}', field=field)
    return value


def _positive_int(field, value):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise TrajectoryError(f'must be a whole number >= 1, got {value!r}', field=field)
    return int(value)


def point_field(field, value):
    try:
        items = list(value)
    except TypeError:
        raise TrajectoryError(f'must be [x, y] in m, got {value!r}', field=field) from None
    if len(items) != 2:
        raise TrajectoryError(f'must be [x, y] in m (2 numbers), got {value!r}', field=field)
    return np.array([number_field(field, v, 'm') for v in items])


def _choice(field, value, allowed):
    if value not in allowed:
        raise TrajectoryError(f'must be one of {list(allowed)}, got {value!r}', field=field)
    return value


# -- segments -----------------------------------------------------------------------------

class Segment:
    """A piece of trajectory; positions are offsets from the trajectory's anchor, m.

    Subclasses define ``duration_s``, ``type_name``, ``geometry_fields`` (the
    fields that decide where the segment goes, named when a point is not
    reachable), ``_local(t, start)`` and ``end_offset(start)``.
    """

    type_name = 'segment'
    geometry_fields = ()

    @property
    def duration_s(self):
        """Duration, s."""
        raise NotImplementedError

    def end_offset(self, start):
        """Offset where the segment ends, given the one where it starts (m)."""
        raise NotImplementedError

    def _local(self, t, start):
        raise NotImplementedError

    def evaluate(self, t_s, start=(0.0, 0.0)):
        """Position, velocity and acceleration at time(s) ``t_s`` into the segment.

        Parameters
        ----------
        t_s : float or array_like, shape (N,)
            Time from the segment's start, s; clipped to [0, duration_s].
        start : array_like, shape (2,)
            Offset from the anchor at which the segment starts, m.

        Returns
        -------
        (p, v, a) : numpy.ndarray, shape (N, 2) (or (2,) for a scalar t_s)
            Offset from the anchor (m), velocity (m/s), acceleration (m/s^2).
        """
        scalar = np.ndim(t_s) == 0
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.duration_s)
        p, v, a = self._local(t, np.asarray(start, dtype=float))
        if scalar:
            return p[0], v[0], a[0]
        return p, v, a


def _along(direction, s, ds, dds, scale_t):
    """Offsets, velocities, accelerations for a move along ``direction`` with profile s."""
    d = np.asarray(direction, dtype=float)
    return (np.outer(s, d), np.outer(ds / scale_t, d), np.outer(dds / scale_t ** 2, d))


class ExtendRetract(Segment):
    """Extend by ``amplitude_m`` along one axis, dwell, retract, dwell (Fig. 8).

    Extension over [0, T], dwell over [T, T + W], retraction over
    [T + W, 2T + W], dwell to 2T + 2W, each move minimum-jerk.  The paper's
    task-space test extends horizontally in y and returns to the start.

    Parameters
    ----------
    amplitude_m : float
        Extension, m (non-zero; its sign gives the direction).
    axis : {'y', 'x'}
        Task axis: 'y' horizontal reach, 'x' vertical.
    duration_s : float
        T, duration of each move, s (> 0).
    dwell_s : float
        W, rest at each end, s (>= 0).
    """

    type_name = 'extend_retract'
    geometry_fields = ('amplitude_m',)

    def __init__(self, amplitude_m=0.20, axis='y', duration_s=4.0, dwell_s=1.0):
        self.amplitude_m = number_field('amplitude_m', amplitude_m, 'm')
        if self.amplitude_m == 0.0:
            raise TrajectoryError('must be non-zero, in m, got 0.0', field='amplitude_m')
        self.axis = _choice('axis', axis, tuple(_AXIS_INDEX))
        self.move_s = positive_field('duration_s', duration_s, 's')
        self.dwell_s = _non_negative('dwell_s', dwell_s, 's')

    @property
    def duration_s(self):
        return 2.0 * (self.move_s + self.dwell_s)

    def end_offset(self, start):
        return np.asarray(start, dtype=float).copy()

    def _local(self, t, start):
        move, dwell = self.move_s, self.dwell_s
        s_out, ds_out, dds_out = minimum_jerk(t / move)
        s_back, ds_back, dds_back = minimum_jerk((t - move - dwell) / move)
        returning = t >= move + dwell
        s = np.where(returning, 1.0 - s_back, s_out)
        ds = np.where(returning, -ds_back, ds_out)
        dds = np.where(returning, -dds_back, dds_out)
        direction = np.zeros(2)
        direction[_AXIS_INDEX[self.axis]] = self.amplitude_m
        p, v, a = _along(direction, s, ds, dds, move)
        return p + start, v, a


class Reach(Segment):
    """Point-to-point minimum-jerk reach to ``target_xy``, then an optional dwell.

    Parameters
    ----------
    target_xy : array_like, shape (2,)
        Target as an offset from the trajectory's anchor, m (task x, y).
    duration_s : float
        Duration of the move, s (> 0).
    dwell_s : float
        Rest at the target, s (>= 0).
    """

    type_name = 'reach'
    geometry_fields = ('target_xy',)

    def __init__(self, target_xy, duration_s, dwell_s=0.0):
        self.target_xy = point_field('target_xy', target_xy)
        self.move_s = positive_field('duration_s', duration_s, 's')
        self.dwell_s = _non_negative('dwell_s', dwell_s, 's')

    @property
    def duration_s(self):
        return self.move_s + self.dwell_s

    def end_offset(self, start):
        return self.target_xy.copy()

    def _local(self, t, start):
        s, ds, dds = minimum_jerk(t / self.move_s)
        p, v, a = _along(self.target_xy - start, s, ds, dds, self.move_s)
        return p + start, v, a


class _PhaseShape(Segment):
    """A closed curve c(phi), phi = 2 pi turns s(t/T), T = period_s * turns."""

    def __init__(self, period_s, turns):
        self.period_s = positive_field('period_s', period_s, 's')
        self.turns = _positive_int('turns', turns)

    @property
    def duration_s(self):
        return self.period_s * self.turns

    def end_offset(self, start):
        return np.asarray(start, dtype=float).copy()

    def _curve(self, phi):
        """c(phi), dc/dphi, d2c/dphi2, each (N, 2), with c(0) = 0."""
        raise NotImplementedError

    def _local(self, t, start):
        total = self.duration_s
        s, ds, dds = minimum_jerk(t / total)
        span = 2.0 * math.pi * self.turns
        phi, dphi, ddphi = span * s, span * ds / total, span * dds / total ** 2
        c, dc, ddc = self._curve(phi)
        v = dc * dphi[:, None]
        a = ddc * (dphi ** 2)[:, None] + dc * ddphi[:, None]
        return c + start, v, a


class Circle(_PhaseShape):
    """Circle through the start point, centre ``radius_m`` further along +y (reach).

    c(phi) = (d r sin phi, r (1 - cos phi)), d = +1 when the motion starts
    upward (+x), -1 downward.  The phase follows the minimum-jerk profile,
    so the hand starts and ends at rest; the mean period is ``period_s``
    (the angular speed peaks at 1.875 times the mean, mid-way).

    Parameters
    ----------
    radius_m : float
        r, m (> 0).
    period_s : float
        Mean time per turn, s (> 0).
    turns : int
        Whole turns (>= 1), so the circle ends where it started.
    initial_direction : {'up', 'down'}
        Which way along task x the hand first moves.
    """

    type_name = 'circle'
    geometry_fields = ('radius_m',)

    def __init__(self, radius_m, period_s, turns=1, initial_direction='up'):
        self.radius_m = positive_field('radius_m', radius_m, 'm')
        self.initial_direction = _choice('initial_direction', initial_direction, ('up', 'down'))
        super().__init__(period_s, turns)

    def _curve(self, phi):
        r = self.radius_m
        d = 1.0 if self.initial_direction == 'up' else -1.0
        sin, cos = np.sin(phi), np.cos(phi)
        c = np.column_stack((d * r * sin, r * (1.0 - cos)))
        dc = np.column_stack((d * r * cos, r * sin))
        ddc = np.column_stack((-d * r * sin, r * cos))
        return c, dc, ddc


class FigureEight(_PhaseShape):
    """Horizontal figure-eight centred on the start point, lobes along y (reach).

    c(phi) = ((h/2) sin 2 phi, (w/2) sin phi): the hand crosses the start
    point twice per turn and spans ``width_m`` in y and ``height_m`` in x.
    Phase timing as for ``Circle``.

    Parameters
    ----------
    width_m : float
        w, extent along task y, m (> 0).
    height_m : float
        h, extent along task x, m (> 0).
    period_s : float
        Mean time per turn, s (> 0).
    turns : int
        Whole turns (>= 1).
    """

    type_name = 'figure_eight'
    geometry_fields = ('width_m', 'height_m')

    def __init__(self, width_m, height_m, period_s, turns=1):
        self.width_m = positive_field('width_m', width_m, 'm')
        self.height_m = positive_field('height_m', height_m, 'm')
        super().__init__(period_s, turns)

    def _curve(self, phi):
        hw, hh = 0.5 * self.width_m, 0.5 * self.height_m
        c = np.column_stack((hh * np.sin(2.0 * phi), hw * np.sin(phi)))
        dc = np.column_stack((2.0 * hh * np.cos(2.0 * phi), hw * np.cos(phi)))
        ddc = np.column_stack((-4.0 * hh * np.sin(2.0 * phi), -hw * np.sin(phi)))
        return c, dc, ddc


class Sequence(Segment):
    """Segments one after another, the whole repeated ``repetitions`` times.

    Each segment starts where the previous one ended.

    Parameters
    ----------
    segments : sequence of Segment
        One or more.
    repetitions : int
        Times the list is played (>= 1).
    """

    type_name = 'sequence'
    geometry_fields = ('segments',)

    def __init__(self, segments, repetitions=1):
        self.segments = list(segments)
        if not self.segments:
            raise TrajectoryError('must hold at least one segment', field='segments')
        for seg in self.segments:
            if not isinstance(seg, Segment):
                raise TrajectoryError(f'{seg!r} is not a Segment', field='segments')
        self.repetitions = _positive_int('repetitions', repetitions)
        self._period_s = sum(seg.duration_s for seg in self.segments)
        self._timelines = {}

    @property
    def duration_s(self):
        return self._period_s * self.repetitions

    def end_offset(self, start):
        offset = np.asarray(start, dtype=float)
        for _ in range(self.repetitions):
            for seg in self.segments:
                offset = seg.end_offset(offset)
        return offset

    def timeline(self, start=(0.0, 0.0)):
        """Every played segment in order, as (t0_s, repetition, index, segment, start_offset)."""
        return self._timeline(start)[0]

    def _timeline(self, start):
        """The timeline and its segments' start times (s), built once per start: a long programme
        (10 000 repetitions) would otherwise cost a list of every segment on each sample."""
        start = np.asarray(start, dtype=float)
        key = tuple(start.tolist())
        if key not in self._timelines:
            entries, t0, offset = [], 0.0, start
            for rep in range(self.repetitions):
                for index, seg in enumerate(self.segments):
                    entries.append((t0, rep, index, seg, offset))
                    t0 += seg.duration_s
                    offset = seg.end_offset(offset)
            if len(self._timelines) > 16:
                self._timelines.clear()
            self._timelines[key] = (entries, np.array([e[0] for e in entries]))
        return self._timelines[key]

    def _local(self, t, start):
        entries, starts = self._timeline(start)
        which = np.maximum(np.searchsorted(starts, t, side='right') - 1, 0)
        if t.size == 1:
            # One instant (the player's sample, each control period): its segment alone, without the
            # masks that sort a batch of times into segments.
            t0, _, _, seg, offset = entries[int(which[0])]
            return seg.evaluate(t - t0, offset)
        p, v, a = np.zeros((t.size, 2)), np.zeros((t.size, 2)), np.zeros((t.size, 2))
        for k in np.unique(which):
            t0, _, _, seg, offset = entries[k]
            mask = which == k
            p[mask], v[mask], a[mask] = seg.evaluate(t[mask] - t0, offset)
        return p, v, a
