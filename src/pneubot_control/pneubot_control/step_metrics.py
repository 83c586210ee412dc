"""Figures of a step response, ROS-free: 10-90 % rise time, peak overshoot, settling time.

Each takes the samples of a step from ``y0`` to ``y1`` (either direction: a step down
is measured on the same normalised response as a step up),

    f(t) = (y(t) - y0) / (y1 - y0),

so f goes from 0 to 1. ``t`` (s) and ``y`` are the samples from the step on.

* rise time (s): from f first reaching 0.1 to f first reaching 0.9, each crossing
  interpolated linearly between the two samples around it (at 100 Hz a 20 ms rise is
  two samples; without the interpolation it could only be 10, 20 or 30 ms);
* overshoot (%): max(0, max(f) - 1) * 100;
* settling time (s): the first sample from which f stays within ``band`` of 1 to the
  end (2 % by default), not interpolated.

The bench (pneubot_bench) and the control tests measure their steps with these.

Example
-------
>>> import numpy as np
>>> t = np.arange(0.0, 1.0, 0.01)
>>> round(rise_time(t, 1.0 - np.exp(-t / 0.1), 0.0, 1.0), 3)      # tau ln 9
0.22
"""
from __future__ import annotations

import numpy as np

__all__ = ['crossing_time', 'rise_time', 'overshoot_pct', 'settling_time']


def _fraction(y, y0, y1):
    if y1 == y0:
        raise ValueError(f'step from y0 = {y0} to y1 = {y1}: y1 must differ from y0')
    return (np.asarray(y, dtype=float) - y0) / (y1 - y0)


def _first_crossing(t, frac, level):
    above = np.nonzero(frac >= level)[0]
    if above.size == 0:
        return None
    i = above[0]
    if i == 0:
        return float(t[0])
    f0, f1 = frac[i - 1], frac[i]
    return float(t[i - 1] + (level - f0) / (f1 - f0) * (t[i] - t[i - 1]))


def crossing_time(t, y, y0, y1, fraction):
    """First time (s) y has covered ``fraction`` of the step, interpolated between samples; inf if never."""
    found = _first_crossing(np.asarray(t, dtype=float), _fraction(y, y0, y1), fraction)
    return float('inf') if found is None else found


def rise_time(t, y, y0, y1):
    """10-90 % rise time (s) of y from y0 to y1, the crossings interpolated between samples; inf if never."""
    frac = _fraction(y, y0, y1)
    t = np.asarray(t, dtype=float)
    t10, t90 = _first_crossing(t, frac, 0.1), _first_crossing(t, frac, 0.9)
    if t10 is None or t90 is None:
        return float('inf')
    return t90 - t10


def overshoot_pct(y, y0, y1):
    """Peak overshoot (%) of y past y1, in percent of the step: max(0, max(f) - 1) * 100."""
    return max(0.0, float(np.max(_fraction(y, y0, y1))) - 1.0) * 100.0


def settling_time(t, y, y0, y1, band=0.02):
    """Time (s) of the first sample from which |f - 1| <= ``band`` to the end; inf if the last is outside.

    Measured from t[0] (pass the samples from the step on, and subtract the step's time).
    """
    if not 0.0 < band < 1.0:
        raise ValueError(f'band = {band}: allowed (0, 1), a fraction of the step')
    t = np.asarray(t, dtype=float)
    outside = np.nonzero(np.abs(_fraction(y, y0, y1) - 1.0) > band)[0]
    if outside.size == 0:
        return float(t[0])
    if outside[-1] == t.size - 1:
        return float('inf')
    return float(t[outside[-1] + 1])
