"""Unit tests of the simulated patient: scripted forces, the arm model, refusals."""

import math

import numpy as np
import pytest

from pneubot_sim.batch import run_scenario
from pneubot_sim.patient import Patient, PatientConfig
from pneubot_sim.plant import SimConfigError

RATE_HZ = 100.0


def _series(patient, t0, t1):
    t = np.arange(t0, t1, 1.0 / RATE_HZ)
    return t, np.array([patient.scripted(tk) for tk in t])


def test_circle_amplitude_and_frequency_after_the_ramp():
    """The paper's circular push: after the 1 s ramp |F| = 8 N (1e-9 N), Fx = A sin(wt),
    Fy = A cos(wt); the FFT peak of Fx over 8 s is at 0.5 Hz (bin 0.125 Hz)."""
    patient = Patient(PatientConfig(kind='circle', amplitude_n=8.0, frequency_hz=0.5, ramp_s=1.0))
    t, f = _series(patient, 1.0, 9.0)
    np.testing.assert_allclose(np.hypot(f[:, 0], f[:, 1]), 8.0, atol=1e-9)
    np.testing.assert_allclose(f[:, 0], 8.0 * np.sin(2 * np.pi * 0.5 * t), atol=1e-9)
    spectrum = np.abs(np.fft.rfft(f[:, 0]))
    freqs = np.fft.rfftfreq(len(t), 1.0 / RATE_HZ)
    assert freqs[np.argmax(spectrum)] == pytest.approx(0.5, abs=0.07)
    assert np.max(f[:, 0]) == pytest.approx(8.0, abs=0.01)
    assert np.min(f[:, 1]) == pytest.approx(-8.0, abs=0.01)


def test_circle_ramp_starts_from_zero_without_a_step():
    """At t = 0 the force is 0; at ramp/2 the smoothstep gives half the amplitude. The
    largest change per 10 ms sample stays below A w dt + 1.5 A dt / ramp = 0.37 N
    (measured 0.25 N, the circle's own rate), where without the ramp Fy jumps by 8 N."""
    patient = Patient(PatientConfig(kind='circle', amplitude_n=8.0, frequency_hz=0.5, ramp_s=1.0))
    np.testing.assert_allclose(patient.scripted(0.0), [0.0, 0.0], atol=1e-12)
    assert np.hypot(*patient.scripted(0.5)) == pytest.approx(4.0, abs=1e-9)
    _, f = _series(patient, -0.05, 1.5)
    bound = 8.0 * 2 * np.pi * 0.5 / RATE_HZ + 1.5 * 8.0 / RATE_HZ
    assert np.max(np.abs(np.diff(f, axis=0))) < bound
    abrupt = Patient(PatientConfig(kind='circle', amplitude_n=8.0, frequency_hz=0.5, ramp_s=0.0))
    _, f = _series(abrupt, -0.05, 0.5)
    assert np.max(np.abs(np.diff(f, axis=0))) == pytest.approx(8.0)


def test_constant_force_after_start_and_ramp():
    patient = Patient(PatientConfig(kind='constant', force_xy_n=(3.0, -5.0), start_s=2.0, ramp_s=0.5))
    np.testing.assert_allclose(patient.scripted(1.9), [0.0, 0.0])
    np.testing.assert_allclose(patient.scripted(2.25), [1.5, -2.5], atol=1e-12)
    np.testing.assert_allclose(patient.scripted(2.6), [3.0, -5.0])
    np.testing.assert_allclose(patient.force(10.0, np.zeros(2), np.zeros(2)), [3.0, -5.0, 0.0])


def test_steps_are_held_from_their_time_without_fade():
    patient = Patient(PatientConfig(kind='steps', steps=[[2.0, 0.0, 4.0], [1.0, 5.0, 0.0]], ramp_s=1.0))
    np.testing.assert_allclose(patient.scripted(0.99), [0.0, 0.0])
    np.testing.assert_allclose(patient.scripted(1.0), [5.0, 0.0])     # no fade-in on steps
    np.testing.assert_allclose(patient.scripted(1.5), [5.0, 0.0])
    np.testing.assert_allclose(patient.scripted(2.0), [0.0, 4.0])
    np.testing.assert_allclose(patient.scripted(30.0), [0.0, 4.0])


def test_csv_is_interpolated_linearly(tmp_path):
    path = tmp_path / 'push.csv'
    path.write_text('# recorded push\nt_s,fx_n,fy_n\n0.0,0.0,0.0\n1.0,2.0,-4.0\n3.0,2.0,6.0\n')
    patient = Patient(PatientConfig(kind='csv', csv_path=str(path), ramp_s=0.0))
    np.testing.assert_allclose(patient.scripted(0.5), [1.0, -2.0])
    np.testing.assert_allclose(patient.scripted(2.0), [2.0, 1.0])
    np.testing.assert_allclose(patient.scripted(10.0), [2.0, 6.0])  # held after the last row


def test_arm_model_force_is_spring_and_damper_toward_its_target():
    """F = k (target - x) - c v: 100 N/m * 5 cm - 20 N s/m * 0.1 m/s = 3 N toward the target."""
    patient = Patient(PatientConfig(arm_enabled=True, arm_stiffness_n_per_m=100.0,
                                    arm_damping_n_s_per_m=20.0, arm_target_xy_m=(-0.10, 0.45)))
    f = patient.force(0.0, np.array([-0.10, 0.50]), np.array([0.0, 0.1]))
    np.testing.assert_allclose(f, [0.0, -5.0 - 2.0, 0.0])
    f = patient.force(0.0, np.array([-0.15, 0.45]), np.zeros(2))
    np.testing.assert_allclose(f, [5.0, 0.0, 0.0])


def test_arm_model_pulls_the_floating_robot_toward_its_target(make_plant, model):
    """The robot held only by its gravity balance (no position control) is pulled by
    the patient's arm model: the end-point-target distance falls from 40 mm to below
    20 mm in 3 s (measured 1.4 mm), and it moved toward the target, not elsewhere."""
    plant = make_plant()
    start = plant.end_point()
    target = start + np.array([0.0, 0.04])
    patient = Patient(PatientConfig(arm_enabled=True, arm_stiffness_n_per_m=200.0,
                                    arm_damping_n_s_per_m=20.0, arm_target_xy_m=tuple(target)))
    out = run_scenario(plant, lambda _t, s: model.balance_voltage(s.q_meas), 3.0, patient=patient)
    d0 = np.linalg.norm(out['endpoint'][0] - target)
    d1 = np.linalg.norm(out['endpoint'][-1] - target)
    print(f'arm model: distance to target {d0 * 1e3:.1f} mm -> {d1 * 1e3:.1f} mm')
    assert d0 == pytest.approx(0.04, abs=1e-6)
    assert d1 < 0.02
    assert out['force_task'][0, 1] == pytest.approx(200.0 * 0.04, rel=1e-6)


@pytest.mark.parametrize('kwargs, named', [
    ({'kind': 'spiral'}, 'kind'),
    ({'amplitude_n': -1.0}, 'amplitude_n'),
    ({'amplitude_n': 500.0}, 'amplitude_n'),
    ({'frequency_hz': float('nan')}, 'frequency_hz'),
    ({'ramp_s': -0.1}, 'ramp_s'),
    ({'start_s': float('inf')}, 'start_s'),
    ({'arm_stiffness_n_per_m': -5.0}, 'arm_stiffness_n_per_m'),
    ({'arm_damping_n_s_per_m': 1e6}, 'arm_damping_n_s_per_m'),
    ({'force_xy_n': (1.0, 2.0, 3.0)}, 'force_xy_n'),
    ({'force_xy_n': (float('nan'), 0.0)}, 'force_xy_n'),
    ({'kind': 'steps', 'steps': [[1.0, 2.0]]}, 'steps'),
    ({'kind': 'csv', 'csv_path': '/nonexistent/push.csv'}, 'csv_path'),
])
def test_bad_patient_config_is_refused_by_name(kwargs, named):
    with pytest.raises(SimConfigError, match=named) as info:
        Patient(PatientConfig(**kwargs))
    print(info.value)


@pytest.mark.parametrize('text, why', [
    ('t_s,fx_n,fy_n\n0.0,1.0,1.0\n', 'at least two rows'),
    ('t_s,fx_n,fy_n\n0.0,1.0,1.0\n0.0,2.0,2.0\n', 't_s must increase'),
    ('t_s,fx_n,fy_n\n0.0,1.0,1.0\n1.0,two,2.0\n', 'must be numbers'),
])
def test_bad_csv_is_refused_with_the_reason(tmp_path, text, why):
    path = tmp_path / 'bad.csv'
    path.write_text(text)
    with pytest.raises(SimConfigError, match=why):
        Patient(PatientConfig(kind='csv', csv_path=str(path)))


def test_the_patient_is_deterministic():
    cfg = PatientConfig(kind='circle', arm_enabled=True)
    a, b = Patient(cfg), Patient(cfg)
    for t in np.linspace(0.0, 5.0, 37):
        xy, v = np.array([-0.1 + 0.01 * math.sin(t), 0.45]), np.array([0.01, 0.0])
        assert np.array_equal(a.force(t, xy, v), b.force(t, xy, v))
