"""RoundTrip: each sample's command timed from its publication; late and missing ones told apart."""
import math

import pytest

from pneubot_common.round_trip import RoundTrip

MS = 1_000_000


def test_each_sample_reports_the_previous_ones_round_trip_and_demand_age():
    rt = RoundTrip()
    assert all(math.isnan(v) for v in rt.on_sample(100, now_ns=0))
    rt.on_command(100, [0.01, 0.02, 0.01], now_ns=4 * MS)
    rt.on_command(100, [0.5], now_ns=5 * MS)           # a second command for it: ignored
    assert rt.on_sample(200, now_ns=10 * MS) == pytest.approx((0.004, 0.02))
    assert rt.late_count == 0


def test_a_command_after_the_next_sample_is_nan_for_its_sample_and_counted_late():
    rt = RoundTrip()
    rt.on_sample(100, now_ns=0)
    rt.on_sample(200, now_ns=10 * MS)
    rt.on_command(100, [0.0], now_ns=12 * MS)           # answers the older sample
    rt.on_command(200, [0.01], now_ns=13 * MS)
    assert rt.late_count == 1
    assert rt.on_sample(300, now_ns=20 * MS) == pytest.approx((0.003, 0.01))
    assert all(math.isnan(v) for v in rt.on_sample(400, now_ns=30 * MS))   # none came for 300


def test_a_command_for_an_unknown_sample_is_ignored():
    rt = RoundTrip()
    rt.on_sample(100, now_ns=0)
    rt.on_command(12345, [0.0], now_ns=1 * MS)
    assert rt.late_count == 0 and all(math.isnan(v) for v in rt.on_sample(200, now_ns=10 * MS))
