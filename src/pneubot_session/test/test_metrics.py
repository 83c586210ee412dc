"""Session numbers against signals whose answer is known by hand."""
import math

import numpy as np
import pytest

from pneubot_session import metrics
from pneubot_session.metrics import MetricsError


def min_jerk(t, duration_s, amplitude_m):
    """Flash & Hogan's minimum-jerk move from 0 to amplitude over duration (held before and after)."""
    tau = np.clip(t / duration_s, 0.0, 1.0)
    return amplitude_m * (10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5)


def test_path_length_of_a_circle_is_its_circumference():
    t = np.linspace(0.0, 2.0, 4001)          # two turns of r = 0.15 m
    p = np.c_[0.15 * np.cos(2 * np.pi * t), 0.15 * np.sin(2 * np.pi * t)]
    assert metrics.path_length(p) == pytest.approx(2 * 2 * np.pi * 0.15, rel=1e-6)
    assert metrics.range_of_motion(p) == pytest.approx([0.30, 0.30], abs=1e-6)


def test_tracking_error_and_fidelity_of_known_errors():
    t = np.arange(0.0, 4.0, 0.01)
    offset = np.c_[0.010 * np.sin(np.pi * t), 0.004 * np.sin(np.pi * t)]
    wanted = np.c_[np.full_like(t, -0.1), np.full_like(t, 0.45)] + offset
    actual = wanted + np.c_[np.full_like(t, 0.002), 0.003 * np.sin(2 * np.pi * t)]
    rms, worst = metrics.tracking_error(actual, wanted)
    assert rms == pytest.approx([0.002, 0.003 / math.sqrt(2)], rel=1e-6)
    assert worst == pytest.approx([0.002, 0.003], rel=1e-6)
    fid = metrics.impedance_fidelity(actual - wanted, offset)
    assert fid == pytest.approx([0.002 / (0.010 / math.sqrt(2)), (0.003 / math.sqrt(2)) / (0.004 / math.sqrt(2))],
                                rel=1e-6)
    assert np.isnan(metrics.impedance_fidelity(actual - wanted, np.zeros_like(offset))).all()


def test_work_of_a_known_force_along_a_known_velocity():
    # p = A sin(w t), F = F0 cos(w t): P = F0 A w cos^2(w t) >= 0, W = F0 A w T / 2 over whole periods.
    w, amp, f0 = np.pi, 0.02, 5.0
    t = np.arange(0.0, 4.0 + 1e-9, 0.001)
    p = np.c_[amp * np.sin(w * t), np.zeros_like(t)]
    f = np.c_[f0 * np.cos(w * t), np.full_like(t, 3.0)]   # a constant push across the motion does no work
    work = metrics.patient_work(t, f, p)
    assert work.assisting_j == pytest.approx(f0 * amp * w * 4.0 / 2, rel=2e-3)
    assert work.resisting_j == pytest.approx(0.0, abs=1e-6)
    # Pushing against the motion: all of it resisting.
    back = metrics.patient_work(t, -f, p)
    assert back.resisting_j == pytest.approx(-f0 * amp * w * 2.0, rel=2e-3)
    assert back.assisting_j == pytest.approx(0.0, abs=1e-6)
    # A spring-like force in phase with the position: P = F0 A w / 2 sin(2 w t); each of its 4 positive
    # half-waves in 4 s gives F0 A / 2, each negative one takes it back: net 0.
    inphase = metrics.patient_work(t, np.c_[f0 * np.sin(w * t), 0 * t], p)
    assert inphase.assisting_j == pytest.approx(4 * f0 * amp / 2, rel=5e-3)
    assert inphase.resisting_j == pytest.approx(-4 * f0 * amp / 2, rel=5e-3)
    assert inphase.net_j == pytest.approx(0.0, abs=1e-4)


def test_minimum_jerk_scores_720_at_any_size_and_speed_and_noise_scores_far_more():
    for duration, amplitude, rate in ((1.0, 0.2, 1000.0), (4.0, 0.05, 100.0)):
        t = np.arange(0.0, duration + 1e-9, 1.0 / rate)
        p = np.c_[min_jerk(t, duration, amplitude), 0.5 * min_jerk(t, duration, amplitude)]
        assert metrics.dimensionless_jerk(t, p) == pytest.approx(720.0, rel=0.01)
    t = np.arange(0.0, 1.0 + 1e-9, 0.001)
    p = np.c_[min_jerk(t, 1.0, 0.2), np.zeros_like(t)]
    noisy = p + np.random.default_rng(1).normal(0.0, 1e-4, p.shape)   # 0.1 mm sensor noise
    assert metrics.dimensionless_jerk(t, noisy, window_s=0.1) > 10 * 720.0


def test_movements_are_found_at_rests_and_reversals():
    t = np.arange(-0.5, 3.5, 0.002)
    out_and_back = np.where(t < 1.5, min_jerk(t, 1.0, 0.2), 0.2 - min_jerk(t - 1.5, 1.0, 0.2))
    p = np.c_[out_and_back, np.zeros_like(t)]
    segs = metrics.movement_segments(t, p)
    assert len(segs) == 2
    starts = [t[a] for a, _ in segs]
    ends = [t[b] for _, b in segs]
    assert starts == pytest.approx([0.0, 1.5], abs=0.03) and ends == pytest.approx([1.0, 2.5], abs=0.03)
    sm = metrics.movement_smoothness(t, p)
    assert sm.movements == 2
    assert sm.median_dsj == pytest.approx(720.0, rel=0.05)
    # A half-cosine move scores pi^6 / 8 (jerk (A/2)(pi/D)^3 sin): checks the definition, not just 720.
    t2 = np.arange(0.0, 1.0 + 1e-9, 0.001)
    half_cos = np.c_[0.1 * (1 - np.cos(np.pi * t2)) / 2, 0 * t2]
    assert metrics.dimensionless_jerk(t2, half_cos) == pytest.approx(np.pi ** 6 / 8, rel=0.01)


def test_force_cycles_of_a_sinusoid_even_with_noise():
    t = np.arange(0.0, 5.0, 0.001)
    f = np.c_[8.0 * np.cos(2 * np.pi * 1.0 * t), 2.0 * np.sin(2 * np.pi * 3.0 * t)]   # x dominates
    cycles, axis = metrics.force_cycles(f)
    assert (cycles, axis) == (5.0, 0)        # crossings at 0.25, 0.75, ... 4.75 s: 10
    noisy = f + np.random.default_rng(2).normal(0.0, 0.15, f.shape)   # 0.15 N sensor noise
    assert metrics.force_cycles(noisy) == (5.0, 0)
    # Without hysteresis the noise around each crossing counts too.
    assert metrics.force_cycles(noisy, hysteresis_n=0.0)[0] > 5.0


def test_force_magnitude_peak_and_mean():
    t = np.arange(0.0, 2.0, 0.0005)
    f = np.c_[3.0 * np.cos(np.pi * t), 4.0 * np.cos(np.pi * t)]   # |F| = 5 |cos|
    peak, mean = metrics.force_magnitude(f)
    assert peak == pytest.approx(5.0)
    assert mean == pytest.approx(5.0 * 2 / np.pi, rel=1e-4)


def test_saturation_share_and_loop_timing():
    t = np.arange(0, 101) * 0.01
    flags = np.zeros((101, 3), dtype=bool)
    flags[20:45, 1] = True                  # 25 of the 100 intervals
    assert metrics.time_share(t, flags) == pytest.approx([0.0, 0.25, 0.0])
    assert metrics.time_share(t, flags.any(axis=1)) == pytest.approx(0.25)
    stamps = np.delete(np.arange(1000) * 0.01, [300, 301, 302, 700])   # a 40 ms and a 20 ms gap
    lt = metrics.loop_timing(stamps)
    assert lt.period_p50_s == pytest.approx(0.01)
    assert lt.period_max_s == pytest.approx(0.04)
    assert (lt.gaps, lt.missed, lt.samples) == (2, 4, 996)


def test_bad_inputs_are_refused_with_the_field_named():
    with pytest.raises(MetricsError, match='strictly increasing'):
        metrics.patient_work([0.0, 0.0, 0.1], np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(MetricsError, match='pos has 2 samples; 3'):
        metrics.dimensionless_jerk([0.0, 0.1, 0.2], np.zeros((2, 2)))
    with pytest.raises(MetricsError, match='path length 0 m'):
        metrics.dimensionless_jerk(np.arange(10) * 0.01, np.zeros((10, 2)), window_s=0.0)
    with pytest.raises(MetricsError, match='NaN'):
        metrics.force_cycles([[1.0, np.nan]])
    assert issubclass(MetricsError, ValueError)
