"""Velocity estimate: a first-order low-pass of the differentiated angle, checked against its equation."""

import math

import numpy as np
import pytest

from pneubot_common.errors import SafetyConfigError
from pneubot_common.estimate import VelocityEstimator

DT = 0.01


def test_constant_velocity_is_approached_geometrically():
    # A ramp of v rad/s: after n differences the estimate is v (1 - (1 - a)^n).
    v = np.array([0.5, -1.0, 2.0])
    a = 0.3
    est = VelocityEstimator(DT, a, 3)
    q0 = np.array([0.1, -0.2, 0.3])
    np.testing.assert_array_equal(est.update(q0), np.zeros(3))     # the first sample only sets q_{k-1}
    for n in range(1, 40):
        out = est.update(q0 + v * DT * n)
        np.testing.assert_allclose(out, v * (1.0 - (1.0 - a) ** n), rtol=1e-9, atol=1e-12)
    assert np.all(np.abs(out - v) < 1e-5 * np.abs(v))


def test_the_sims_gain_gives_its_old_numbers_bit_for_bit():
    # pneubot_sim had qd = 0.7 qd + 0.3 dq / dt inline; the estimator with a = 0.3 is the same floats.
    rng_q = np.random.default_rng(7)
    est = VelocityEstimator(DT, 0.3, 3)
    qd, prev = np.zeros(3), None
    q = rng_q.normal(0.0, 1.0, 3)
    for _ in range(2000):
        q = q + rng_q.normal(0.0, 0.01, 3)
        if prev is not None:
            qd = 0.7 * qd + 0.3 * (q - prev) / DT
        prev = q.copy()
        np.testing.assert_array_equal(est.update(q), qd)


def test_cutoff_gain_and_the_minus_3_db_point():
    cutoff = 10.0
    est = VelocityEstimator.from_cutoff(cutoff, DT, 1)
    assert est.gain == pytest.approx(1.0 - math.exp(-2.0 * math.pi * cutoff * DT), rel=1e-15)
    # q = sin(w t) / w: a true velocity of amplitude 1 at the cut-off
    w = 2.0 * math.pi * cutoff
    t = DT * np.arange(2000)
    y = np.array([est.update([math.sin(w * tk) / w])[0] for tk in t])
    basis = np.column_stack((np.sin(w * t[500:]), np.cos(w * t[500:])))
    amplitude = math.hypot(*np.linalg.lstsq(basis, y[500:], rcond=None)[0])
    # exactly the discrete filter a (1 - z^-1) / dt / (1 - (1 - a) z^-1), divided by w ...
    a = est.gain
    z = np.exp(1j * w * DT)
    assert amplitude == pytest.approx(abs(a * (1.0 - 1.0 / z) / DT / (1.0 - (1.0 - a) / z)) / w, rel=1e-3)
    # ... which is the continuous low-pass's 1/sqrt(2), up to sampling effects of (w dt)^2
    assert amplitude == pytest.approx(1.0 / math.sqrt(2.0), rel=0.05)


def test_same_filter_as_the_increment_form_to_rounding():
    # v += a (raw - v), as the servo core writes it: the same filter, other rounding.
    est = VelocityEstimator.from_cutoff(10.0, DT, 3)
    a = est.gain
    rng = np.random.default_rng(11)
    q = np.zeros(3)
    prev, v = q.copy(), np.zeros(3)
    est.update(q)
    for _ in range(1000):
        q = q + rng.normal(0.0, 0.01, 3)
        v = v + a * ((q - prev) / DT - v)
        prev = q.copy()
        np.testing.assert_allclose(est.update(q), v, rtol=1e-9, atol=1e-12)


def test_reset_zeroes_the_estimate_and_takes_the_pose():
    est = VelocityEstimator(DT, 0.5, 2)
    est.update([0.0, 0.0])
    est.update([0.1, -0.1])
    assert np.all(est.estimate != 0.0)
    kept = est.estimate
    est.reset([1.0, 1.0])
    np.testing.assert_array_equal(est.estimate, [0.0, 0.0])
    np.testing.assert_array_equal(kept, [5.0, -5.0])                  # a returned estimate is never changed
    np.testing.assert_allclose(est.update([1.01, 1.0]), [0.5, 0.0])   # differenced from the reset pose
    est.reset()
    assert est.previous is None
    np.testing.assert_array_equal(est.update([3.0, 3.0]), [0.0, 0.0])


def test_an_estimate_and_pose_set_by_hand_are_the_reset_they_stand_for():
    # ``estimate = 0`` and ``previous = [...]`` (a list) act as reset([...]): the same numbers after.
    by_hand, by_reset = VelocityEstimator(DT, 0.5, 2), VelocityEstimator(DT, 0.5, 2)
    for est in (by_hand, by_reset):
        est.update([0.0, 0.0])
        est.update([0.1, -0.1])
    by_hand.estimate, by_hand.previous = 0, [1.0, 1.0]
    by_reset.reset([1.0, 1.0])
    assert by_hand.estimate.shape == (2,) and by_hand.estimate.dtype == float
    for q in ([1.01, 1.0], [1.03, 0.98], [1.04, 0.97]):
        np.testing.assert_array_equal(by_hand.update(q), by_reset.update(q))
    with pytest.raises(ValueError):
        by_hand.estimate = [1.0, 2.0, 3.0]                  # not 2 joints: refused, not broadcast
    with pytest.raises(ValueError):
        by_hand.previous = [1.0]
    np.testing.assert_array_equal(by_hand.estimate, by_reset.estimate)


@pytest.mark.parametrize('make, text', [
    (lambda: VelocityEstimator(DT, 0.0, 3), 'gain = 0.0'),
    (lambda: VelocityEstimator(DT, 1.5, 3), r'gain = 1.5: allowed range \(0, 1\]'),
    (lambda: VelocityEstimator(0.0, 0.3, 3), 'dt_s = 0.0 s'),
    (lambda: VelocityEstimator(DT, math.nan, 3), 'gain = nan'),
    (lambda: VelocityEstimator(DT, 0.3, 0), 'n_joints = 0'),
    (lambda: VelocityEstimator.from_cutoff(50.0, DT, 3), r'cut-off = 50.0 Hz: allowed \(0, 50\) Hz'),
    (lambda: VelocityEstimator.from_cutoff(-1.0, DT, 3), 'cut-off = -1.0 Hz'),
])
def test_bad_settings_are_refused(make, text):
    with pytest.raises(SafetyConfigError, match=text):
        make()


def test_a_sample_of_the_wrong_size_changes_nothing():
    est = VelocityEstimator(DT, 0.5, 3)
    est.update([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match='2 angles for 3 joints'):
        est.update([1.0, 1.0])
    np.testing.assert_array_equal(est.previous, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(est.update([0.01, 0.0, 0.0]), [0.5, 0.0, 0.0])


def test_stamped_samples_are_differenced_over_their_real_interval():
    est = VelocityEstimator.from_cutoff(10.0, DT, 1, stamped=True)
    assert est.update([0.0], 1.0).tolist() == [0.0]                  # the first only sets the previous sample
    a = 1.0 - math.exp(-2.0 * math.pi * 10.0 * 0.02)                 # a for the 20 ms the sample took
    np.testing.assert_allclose(est.update([0.02], 1.02), [a * 1.0], rtol=1e-15)
    kept = est.estimate
    assert est.update([0.5], 1.02) is kept                          # same stamp: the estimate stays
    np.testing.assert_allclose(est.update([0.51], 1.03), kept + (1.0 - math.exp(-2.0 * math.pi * 0.1))
                               * ((0.51 - 0.5) / 0.01 - kept), rtol=1e-15)
    # a stamped estimator takes a cut-off above the nominal period's Nyquist frequency
    assert VelocityEstimator.from_cutoff(80.0, DT, 1, stamped=True).cutoff_hz == 80.0


def test_a_new_cutoff_keeps_the_estimate_and_the_last_sample():
    est = VelocityEstimator.from_cutoff(10.0, DT, 2)
    for k in range(20):
        est.update([0.01 * k, -0.02 * k])
    slower = est.with_cutoff(1.0)
    np.testing.assert_array_equal(slower.estimate, est.estimate)
    np.testing.assert_array_equal(slower.previous, est.previous)
    assert slower.cutoff_hz == 1.0 and slower.gain == pytest.approx(1.0 - math.exp(-2.0 * math.pi * 0.01))
    before = slower.estimate.copy()
    after = slower.update([0.20, -0.40])                               # the ramp goes on at 1, -2 rad/s
    np.testing.assert_allclose(after, before + slower.gain * (np.array([1.0, -2.0]) - before), rtol=1e-12)
    assert VelocityEstimator(DT, 0.3, 1).cutoff_hz == pytest.approx(-math.log(0.7) / (2.0 * math.pi * DT))
