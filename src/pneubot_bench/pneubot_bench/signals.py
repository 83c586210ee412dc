"""Figures computed from arrays, ROS-free: chatter above a frequency, percentiles, RMS, loop timing.

The timing figures follow the stamp rule (docs/design.md): a valve command answers the joint
state whose stamp it carries.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['hf_rms', 'percentiles', 'rms', 'sim_loop_stats', 'split_loop_stats', 'loop_stats']


def hf_rms(u, dt_s, cutoff_hz=10.0):
    """RMS (unit of u) of u above ``cutoff_hz``: 4th-order Butterworth high-pass, zero phase."""
    from scipy.signal import butter, sosfiltfilt
    sos = butter(4, cutoff_hz, btype='high', fs=1.0 / dt_s, output='sos')
    return float(np.sqrt(np.mean(sosfiltfilt(sos, np.asarray(u, dtype=float)) ** 2)))


def percentiles(x, scale=1.0):
    """p50, p99 and max of x (times ``scale``), NaN for an empty x."""
    x = np.asarray(x, dtype=float) * scale
    if x.size == 0:
        return {'p50': math.nan, 'p99': math.nan, 'max': math.nan, 'n': 0}
    return {'p50': float(np.percentile(x, 50)), 'p99': float(np.percentile(x, 99)),
            'max': float(np.max(x)), 'n': int(x.size)}


def rms(x, axis=0):
    return np.sqrt(np.mean(np.asarray(x, dtype=float) ** 2, axis=axis))


def sim_loop_stats(rows, dt_s, lost=0):
    """Timing figures from the sim's own /valve_state: a sample's command came before the next, or not.

    ``rows``: (stamp s, round trip s, demand age s) per sample, round trip NaN when the command
    answering the previous sample had not arrived by this one. ``expected`` samples of the
    timer's schedule over the window, ``skipped`` the ones never taken, ``missed`` = skipped +
    samples whose command came after the next sample (``unanswered``), as % of expected;
    ``round_trip_ms`` over the answered ones (publication of a sample to the arrival of its
    command, at the sim); ``period_ms`` between consecutive stamps. ``lost``: messages the
    observer was told it lost in transport (samples the sim took, so not skipped;
    ``lost_at_observer``, and their commands are not judged).
    """
    a = np.array(rows, dtype=float).reshape(-1, 3)
    if len(a) < 5:
        return {'samples': int(len(a))}
    stamps = a[:, 0]
    expected = int(round((stamps[-1] - stamps[0]) / dt_s)) + 1
    skipped = max(expected - len(a) - int(lost), 0)
    answered = np.isfinite(a[1:, 1])
    unanswered = int(np.sum(~answered))
    rt = a[1:, 1][answered]
    return {'samples': int(len(a)), 'expected': expected, 'skipped': skipped, 'unanswered': unanswered,
            'lost_at_observer': int(lost),
            'missed_pct': 100.0 * (skipped + unanswered) / max(expected, 1),
            'round_trip_ms': percentiles(rt, 1e3), 'period_ms': percentiles(np.diff(stamps), 1e3),
            'demand_age_ms': percentiles(a[1:, 2][answered], 1e3),
            'round_trip_all_ms': (rt * 1e3).tolist(), 'period_all_ms': (np.diff(stamps) * 1e3).tolist()}


def split_loop_stats(rows, dt_s, segments):
    """:func:`sim_loop_stats` of the rows in each segment, pooled by kind: ``{'open': ..., 'closed': ...}``.

    ``segments``: dicts with ``open`` (bool), ``t0`` and ``t1`` (s, the stamps' clock); a row
    belongs to the segment with ``t0 <= stamp < t1`` (rows between segments to none). Each kind
    gets ``segments``, ``seconds`` (their length), ``samples``, ``skipped`` and ``unanswered``
    (summed over its segments, each counted as :func:`sim_loop_stats` does) and ``round_trip_ms``
    (percentiles of every answered sample of its segments together).
    """
    a = np.array(rows, dtype=float).reshape(-1, 3)
    out = {}
    for kind, want in (('open', True), ('closed', False)):
        mine = [s for s in segments if bool(s['open']) == want]
        total = {'segments': len(mine), 'seconds': float(sum(s['t1'] - s['t0'] for s in mine)),
                 'samples': 0, 'skipped': 0, 'unanswered': 0}
        rt_ms = []
        for seg in mine:
            part = sim_loop_stats(a[(a[:, 0] >= seg['t0']) & (a[:, 0] < seg['t1'])], dt_s)
            total['samples'] += part['samples']
            total['skipped'] += part.get('skipped', 0)
            total['unanswered'] += part.get('unanswered', 0)
            rt_ms += part.get('round_trip_all_ms', [])
        total['round_trip_ms'] = percentiles(rt_ms)
        out[kind] = total
    return out


def loop_stats(samples, commands, dt_s, tail=5):
    """Timing figures of a control loop from sample stamps and command arrivals.

    Parameters
    ----------
    samples : sequence of (stamp_ns, arrival_ns)
        Each sensor sample's stamp and its arrival at the observer (ns, one clock).
    commands : dict
        stamp_ns -> arrival_ns of the command answering that sample (the stamp rule).
    dt_s : float
        Nominal period, s.
    tail : int
        Last samples left out of the answered / latency count (their commands may be in flight).

    Returns
    -------
    dict
        ``expected`` = round((last - first stamp) / dt) + 1 samples of the schedule;
        ``skipped`` = expected - received (jitter, a late sample followed by an early
        one, skips nothing); ``unanswered`` = samples without a command; ``missed_pct``
        = (skipped + unanswered) / expected; ``late`` = commands arriving more than dt
        after their sample; ``period_ms``, ``latency_ms`` (command arrival - stamp) and
        ``one_way_ms`` (sample arrival - stamp) as p50 / p99 / max.
    """
    js = np.array(list(samples), dtype=np.int64).reshape(-1, 2)
    if len(js) < tail + 5:
        return {'samples': int(len(js))}
    stamps, arrivals = js[:, 0], js[:, 1]
    period = np.diff(stamps) * 1e-9
    expected = int(round((stamps[-1] - stamps[0]) * 1e-9 / dt_s)) + 1
    skipped = max(expected - len(stamps), 0)
    body = stamps[:-tail] if tail else stamps
    answered = np.array([int(k) in commands for k in body])
    latency = np.array([(commands[int(k)] - k) * 1e-9 for k in body if int(k) in commands])
    unanswered = int(np.sum(~answered))
    late = int(np.sum(latency > dt_s))
    return {
        'samples': int(len(stamps)), 'expected': expected, 'skipped': skipped, 'unanswered': unanswered,
        'late': late, 'missed_pct': 100.0 * (skipped + unanswered) / max(expected, 1),
        'late_pct': 100.0 * late / max(len(latency), 1),
        'period_ms': percentiles(period, 1e3), 'latency_ms': percentiles(latency, 1e3),
        'one_way_ms': percentiles((arrivals - stamps) * 1e-9, 1e3),
        'latency_all_ms': (latency * 1e3).tolist(), 'period_all_ms': (period * 1e3).tolist(),
    }
