"""The loop's round trip, as the plant side (sim or driver) measures it: sample k out, its command in.

ROS-free. Per sample: the time from publishing it to the arrival of the first command stamped
like it, on one monotonic clock, and the demand age that command carried; NaN when no command
for it came before the next sample (docs/design.md, "Start-up"; ``/valve_state.round_trip``).
A command for an older sample still counts as late.

Example
-------
>>> rt = RoundTrip()
>>> rt.on_sample(10, now_ns=0)            # sample stamped 10 published at t = 0
(nan, nan)
>>> rt.on_command(10, [0.01, 0.01], now_ns=3_000_000)
>>> rt.on_sample(20, now_ns=10_000_000)   # the next sample: the previous one's round trip
(0.003, 0.01)
"""
from __future__ import annotations

import math

__all__ = ['RoundTrip']

_KEPT = 8       # samples whose publication time is kept for a late command


class RoundTrip:
    """Round trip of each sample's command, and the count of commands that came late."""

    def __init__(self):
        self._published = {}            # stamp ns -> publication time ns
        self._newest = None             # stamp ns of the newest sample
        self._current = (math.nan, math.nan)
        self.late_count = 0             # commands that came after the sample following theirs

    def on_sample(self, stamp_ns, now_ns):
        """A sample goes out; returns (round trip s, demand age s) of the previous one (NaN: none came)."""
        previous, self._current = self._current, (math.nan, math.nan)
        self._newest = int(stamp_ns)
        self._published[self._newest] = int(now_ns)
        if len(self._published) > _KEPT:
            del self._published[next(iter(self._published))]
        return previous

    def on_command(self, stamp_ns, demand_ages, now_ns):
        """A command stamped ``stamp_ns`` arrived at ``now_ns`` (only the first one per sample counts)."""
        t_pub = self._published.pop(int(stamp_ns), None)
        if t_pub is None:
            return
        if int(stamp_ns) == self._newest:
            ages = list(demand_ages)
            self._current = ((now_ns - t_pub) * 1e-9, float(max(ages)) if ages else 0.0)
        else:
            self.late_count += 1
