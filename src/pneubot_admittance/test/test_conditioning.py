"""Force conditioning: frame change, tare, low-pass, deadband."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pneubot_admittance.conditioning import (
    ForceConditioner, deadband, lowpass_coefficient, sensor_to_task, sensor_to_task3,
    task_rotation_from_base)
from pneubot_admittance.errors import AdmittanceConfigError, ForceInputError
from pneubot_common.tare import Tare


# -- frames --------------------------------------------------------------------------------

def test_sensor_axes_turned_a_quarter_turn_about_lateral():
    # sensor x points along task y (reach), sensor y along task -x (down), z shared (lateral)
    r_task_sensor = np.column_stack(([0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]))
    np.testing.assert_allclose(sensor_to_task([5.0, 0.0, 0.0], r_task_sensor), [0.0, 5.0])
    np.testing.assert_allclose(sensor_to_task([0.0, 2.0, 0.0], r_task_sensor), [-2.0, 0.0])
    # a purely lateral push does not reach the 2-D controller
    np.testing.assert_allclose(sensor_to_task([0.0, 0.0, 7.0], r_task_sensor), [0.0, 0.0])
    np.testing.assert_allclose(sensor_to_task3([0.0, 0.0, 7.0], r_task_sensor), [0.0, 0.0, 7.0])


def test_task_frame_from_base_follows_design_md():
    r0 = task_rotation_from_base(0.0)
    # joint1 = 0: base x (forward) is task y (reach), base z (up) is task x, base y is lateral
    np.testing.assert_allclose(r0 @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(r0 @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(r0 @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    assert np.linalg.det(r0) == pytest.approx(1.0)
    # joint1 = +90 deg: the arm points along base y, so a push along base y is reach
    r90 = task_rotation_from_base(math.pi / 2.0)
    np.testing.assert_allclose(r90 @ [0.0, 3.0, 0.0], [0.0, 3.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(r90 @ [3.0, 0.0, 0.0], [0.0, 0.0, -3.0], atol=1e-12)


def test_random_rotation_matches_scipy_and_preserves_the_force(rng):
    rot = Rotation.random(random_state=7)
    force = rng.normal(0.0, 10.0, 3)
    task = sensor_to_task3(force, rot.as_matrix())
    np.testing.assert_allclose(task, rot.apply(force), atol=1e-12)
    assert np.linalg.norm(task) == pytest.approx(np.linalg.norm(force), rel=1e-12)
    np.testing.assert_allclose(sensor_to_task(force, rot.as_matrix()), task[:2])


@pytest.mark.parametrize('matrix, text', [
    (2.0 * np.eye(3), 'not a rotation'),
    (np.diag([1.0, 1.0, -1.0]), 'det'),
    (np.eye(2), '3 x 3'),
])
def test_non_rotations_are_refused(matrix, text):
    with pytest.raises(ForceInputError, match=text):
        sensor_to_task([1.0, 0.0, 0.0], matrix)


def test_non_finite_force_is_refused():
    with pytest.raises(ForceInputError, match='not finite'):
        sensor_to_task([1.0, math.nan, 0.0], np.eye(3))


# -- sensor-frame tare (the admittance node's admittance/tare; the class: pneubot_common/test/test_tare.py) --

SENSOR_BIAS = np.array([0.8, -0.4, 1.5])


def test_sensor_frame_bias_stays_right_as_the_arm_turns():
    """Taken at one pose, the sensor-frame bias is right at another; a task-frame offset is not."""
    r_at_tare = task_rotation_from_base(0.0)
    r_turned = Rotation.from_euler('z', 90.0, degrees=True).as_matrix() @ r_at_tare   # sensor turned 90 deg
    tare = Tare(10)
    for _ in range(10):
        tare.record(SENSOR_BIAS)                  # handle untouched: the sensor reads its bias
    assert tare.take().ok
    push_task = np.array([0.0, 10.0, 0.0])        # 10 N along reach
    reading = SENSOR_BIAS + r_turned.T @ push_task
    np.testing.assert_allclose(sensor_to_task(tare.remove(reading), r_turned), push_task[:2], atol=1e-12)
    # the same bias removed as a task-frame offset taken at the tare's pose is off by |R1 b - R0 b|
    task_offset = sensor_to_task(SENSOR_BIAS, r_at_tare)
    wrong = sensor_to_task(reading, r_turned) - task_offset
    assert np.linalg.norm(wrong - push_task[:2]) > 0.5


# -- low-pass ------------------------------------------------------------------------------

def _amplitude(y, t, freq_hz):
    """Least-squares amplitude of the freq_hz component of y(t)."""
    basis = np.column_stack((np.sin(2 * np.pi * freq_hz * t), np.cos(2 * np.pi * freq_hz * t),
                             np.ones_like(t)))
    coef = np.linalg.lstsq(basis, y, rcond=None)[0]
    return math.hypot(coef[0], coef[1])


def test_lowpass_dc_gain_is_one_and_cutoff_is_minus_3_db(dt_s):
    cutoff = 2.0
    cond = ForceConditioner(dt_s, lowpass_hz=cutoff)
    cond.update([0.0, 0.0])
    for _ in range(500):
        y = cond.update([3.0, -2.0])
    np.testing.assert_allclose(y, [3.0, -2.0], rtol=1e-9)
    for freq, expected, rel in ((cutoff, 1.0 / math.sqrt(2.0), 0.05),
                                (10.0 * cutoff, 1.0 / math.sqrt(1.0 + 100.0), 0.10)):
        cond = ForceConditioner(dt_s, lowpass_hz=cutoff)
        t = dt_s * np.arange(1000)
        u = np.sin(2.0 * np.pi * freq * t)
        y = np.array([cond.update([ui, 0.0])[0] for ui in u])
        gain = _amplitude(y[300:], t[300:], freq)
        assert gain == pytest.approx(expected, rel=rel), (freq, gain)
        # exactly the discrete filter's gain |(1 - a) / (1 - a e^{-jw dt})|
        a = lowpass_coefficient(cutoff, dt_s)
        z = np.exp(1j * 2.0 * np.pi * freq * dt_s)
        assert gain == pytest.approx(abs((1.0 - a) / (z - a)), rel=1e-3)


def test_lowpass_off_by_default_passes_the_force_unchanged(dt_s, rng):
    cond = ForceConditioner(dt_s)
    samples = rng.normal(0.0, 5.0, (20, 2))
    out = np.array([cond.update(s) for s in samples])
    np.testing.assert_array_equal(out, samples)


@pytest.mark.parametrize('kwargs, text', [
    ({'lowpass_hz': 50.0}, 'force.lowpass_hz = 50.0 Hz'),
    ({'lowpass_hz': -1.0}, 'force.lowpass_hz'),
    ({'deadband_n': -0.1}, 'force.deadband_n = -0.1 N'),
    ({'deadband_n': math.nan}, 'force.deadband_n'),
    ({'still_threshold_n': 0.0}, 'still_threshold_n'),
])
def test_bad_settings_are_refused(dt_s, kwargs, text):
    with pytest.raises(AdmittanceConfigError, match=text):
        ForceConditioner(dt_s, **kwargs)


def test_bad_sample_changes_nothing(dt_s):
    cond = ForceConditioner(dt_s, lowpass_hz=2.0)
    cond.update([1.0, 1.0])
    with pytest.raises(ForceInputError):
        cond.update([math.inf, 0.0])
    with pytest.raises(ForceInputError):
        cond.update([1.0, 2.0, 3.0])
    np.testing.assert_allclose(cond.update([1.0, 1.0]), [1.0, 1.0], atol=1e-12)


# -- deadband ------------------------------------------------------------------------------

def test_deadband_is_continuous_and_shifts_by_its_width(dt_s):
    width = 1.0
    sweep = np.linspace(-3.0, 3.0, 6001)
    out = deadband(sweep, width)
    inside = np.abs(sweep) <= width
    np.testing.assert_array_equal(out[inside], 0.0)
    np.testing.assert_allclose(out[~inside], sweep[~inside] - np.sign(sweep[~inside]) * width,
                               atol=1e-12)
    # no step anywhere: each output change is at most the input change
    assert np.max(np.abs(np.diff(out))) <= np.max(np.abs(np.diff(sweep))) * (1.0 + 1e-9)
    assert deadband(1.0 + 1e-6, width) == pytest.approx(1e-6, abs=1e-12)
    # through the conditioner, per axis
    cond = ForceConditioner(dt_s, deadband_n=width)
    np.testing.assert_allclose(cond.update([0.6, -2.5]), [0.0, -1.5])
    np.testing.assert_allclose(cond.update([1.2, -1.0]), [0.2, 0.0])


def test_deadband_off_is_the_formula_to_the_bit():
    # Width 0 takes a short path; it must give what sign(f) max(|f| - 0, 0) gives, signed zeros
    # and the scalar case included.
    f = np.array([-0.0, 0.0, 1e-300, -2.5, 7.0])
    out = deadband(f, 0.0)
    ref = np.sign(f) * np.maximum(np.abs(f) - 0.0, 0.0)
    assert out.tobytes() == ref.tobytes() and out is not f
    assert not np.signbit(deadband(-0.0, 0.0)) and np.ndim(deadband(-3.0, 0.0)) == 0
