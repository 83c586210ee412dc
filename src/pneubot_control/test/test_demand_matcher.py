"""DemandMatcher: each joint-states sample paired with its joint demand, and the demand's age.

The servo node's lockstep rule (docs/design.md, "One control cycle", step 3): the
demand stamped like the sample, waited for; the newest demand otherwise. Ages
are counted in samples (docs/design.md, "Safety").
"""
import numpy as np
import pytest

from pneubot_control.servo import Demand, DemandMatcher

DT_S = 0.01


def key(k):
    """The exact stamp of sample k as the node keys it: (sec, nanosec) at 100 Hz from t = 1000 s."""
    ns = 1000 * 1_000_000_000 + k * 10_000_000
    return (ns // 1_000_000_000, ns % 1_000_000_000)


def stamp(k):
    return 1000.0 + k * DT_S


def demand(k, value=None):
    q = np.full(3, float(k) if value is None else value)
    return Demand(q, np.zeros(3), stamp(k))


def test_lockstep_answers_each_sample_with_the_demand_stamped_like_it():
    m = DemandMatcher(DT_S)
    for k in range(5):
        assert m.refusal(demand(k)) is None
        assert m.add(key(k), demand(k)) is None              # nothing waits: the demand came first
        run = m.sample(key(k), stamp(k), f'sample {k}', match_exact=True, now_s=0.0)
        assert len(run) == 1 and run[0][0] == f'sample {k}' and run[0][1].stamp_s == stamp(k)
        assert m.age_s(stamp(k), run[0][1].stamp_s) == 0.0
    assert m.waiting is None


def test_a_sample_waits_for_its_demand_and_the_demand_releases_it():
    m = DemandMatcher(DT_S)
    m.add(key(0), demand(0))
    m.sample(key(0), stamp(0), 'sample 0', True, now_s=10.0)
    assert m.sample(key(1), stamp(1), 'sample 1', True, now_s=10.01) == []     # its demand has not come
    assert m.waiting == (key(1), 'sample 1')
    assert m.waited_s(10.05) == pytest.approx(0.04)
    assert m.add(key(1), demand(1)) == 'sample 1'                                # released, answered by it
    assert m.waiting is None and m.waited_s(11.0) is None
    assert m.release() is None


def test_a_demand_that_never_comes_is_answered_by_the_newest_at_the_next_sample_or_the_timeout():
    m = DemandMatcher(DT_S)
    m.add(key(0), demand(0))
    m.sample(key(0), stamp(0), 'sample 0', True)
    assert m.sample(key(1), stamp(1), 'sample 1', True, now_s=5.0) == []
    # The next sample: the one waiting is answered with the newest demand (sample 0's), and this one waits.
    run = m.sample(key(2), stamp(2), 'sample 2', True, now_s=5.01)
    assert [(p, d.stamp_s) for p, d in run] == [('sample 1', stamp(0))]
    assert m.waiting == (key(2), 'sample 2')
    # Its demand does not come either: the caller's wait runs out and releases it with the newest.
    assert m.waited_s(5.6) == pytest.approx(0.59)
    payload, newest = m.release()
    assert payload == 'sample 2' and newest.stamp_s == stamp(0)
    assert m.age_s(stamp(2), newest.stamp_s) == pytest.approx(2 * DT_S)       # two samples old


def test_a_late_demand_for_an_answered_sample_does_not_answer_a_later_one():
    m = DemandMatcher(DT_S)
    m.add(key(0), demand(0))
    m.sample(key(0), stamp(0), 'sample 0', True)
    m.sample(key(1), stamp(1), 'sample 1', True)
    m.sample(key(2), stamp(2), 'sample 2', True)               # sample 1 answered with demand 0
    assert m.add(key(1), demand(1)) is None                    # late: sample 2 still waits for its own
    assert m.waiting == (key(2), 'sample 2')
    assert m.latest.stamp_s == stamp(1)


def test_without_exact_matching_every_sample_takes_the_newest_demand_at_once():
    m = DemandMatcher(DT_S)
    assert m.sample(key(0), stamp(0), 'sample 0', False) == [('sample 0', None)]   # none yet
    m.add(key(0), demand(0, 0.5))
    for k in (1, 2, 3):
        (payload, d), = m.sample(key(k), stamp(k), f'sample {k}', False)
        assert payload == f'sample {k}' and d.q[0] == 0.5
        assert m.age_s(stamp(k), d.stamp_s) == pytest.approx(k * DT_S)
    assert m.waiting is None


def test_old_and_future_demands_are_refused_with_the_stamps():
    m = DemandMatcher(DT_S, ahead_s=0.05)
    m.sample(key(10), stamp(10), 'sample 10', False)
    m.add(key(10), demand(10))
    kind, text = m.refusal(demand(9))
    assert kind == 'demand_old' and f'{stamp(9):.6f} s' in text and f'{stamp(10):.6f} s' in text
    assert m.refusal(demand(14)) is None                         # 40 ms ahead: within the 50 ms
    kind, text = m.refusal(demand(16))
    assert kind == 'demand_future' and '0.060 s after the newest joint state' in text
    assert m.refusal(demand(10)) is None                          # the same stamp again: not older


def test_only_the_newest_demands_are_kept():
    m = DemandMatcher(DT_S, keep=50)
    for k in range(120):
        m.add(key(k), demand(k))
    assert sorted(m.demands) == [key(k) for k in range(70, 120)]
    assert m.sample(key(69), stamp(69), 'sample 69', True) == []      # its demand was dropped: it waits
    (payload, d), = m.sample(key(70), stamp(70), 'sample 70', True)
    assert payload == 'sample 70' and d.stamp_s == stamp(70)
    assert m.waiting == (key(69), 'sample 69')      # answered by the caller's timeout or the next miss


def test_a_restart_drops_the_demands_of_samples_before_it():
    m = DemandMatcher(DT_S)
    for k in range(5):
        m.add(key(k), demand(k))
    m.restart(stamp(3))
    assert sorted(m.demands) == [key(3), key(4)] and m.latest.stamp_s == stamp(4)
    m.restart(stamp(6))
    assert m.demands == {} and m.latest is None
    assert m.sample(key(6), stamp(6), 'sample 6', False) == [('sample 6', None)]


def test_the_age_counts_samples_not_the_time_between_stamps():
    """A stall of the whole machine (no samples for 0.5 s) ages nothing; missing samples count as
    the stamp difference only beyond the samples remembered."""
    m = DemandMatcher(DT_S, sample_memory=64)
    for k in range(10):
        m.sample(key(k), stamp(k), k, False)
    m.sample(key(60), stamp(60), 60, False)                     # the next sample, 0.5 s later
    assert m.age_s(stamp(60), stamp(9)) == pytest.approx(DT_S)  # one sample after the demand's
    assert m.age_s(stamp(9), stamp(9)) == 0.0
    for k in range(61, 200):
        m.sample(key(k), stamp(k), k, False)
    assert len(m.recent_stamps) == 64
    assert m.age_s(stamp(199), stamp(100)) == pytest.approx(0.99)        # forgotten: the stamp difference
    assert m.age_s(stamp(199), stamp(150)) == pytest.approx(49 * DT_S)   # remembered: 49 samples
