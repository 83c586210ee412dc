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


# --- the tracking patients (improving, slacking, tiring) ------------------------------------------

def test_improving_effort_grows_with_practice_within_and_across_sessions():
    """a = 1 - exp(-(session * session_s + t) / tau), tau = 60 s: 0 at the first start, 1 - 1/e
    after 60 s; the next session (session_s 120 s) starts where two minutes of practice left it."""
    first = Patient(PatientConfig(kind='improving'))
    assert first.effort(0.0).tolist() == [0.0, 0.0]
    assert first.effort(60.0)[0] == pytest.approx(1.0 - math.exp(-1.0), rel=1e-12)
    efforts = [first.effort(t)[0] for t in range(0, 300, 10)]
    assert np.all(np.diff(efforts) > 0.0) and efforts[-1] < 1.0
    second = Patient(PatientConfig(kind='improving', session=1, session_s=120.0))
    assert second.effort(0.0)[0] == pytest.approx(first.effort(120.0)[0], rel=1e-12)
    assert second.effort(30.0)[0] > first.effort(30.0)[0]


def test_tiring_effort_falls_within_a_session():
    """a = exp(-t / tau), tau = 20 s: full effort at the start, 1/e after 20 s, under 0.01 after 100 s."""
    patient = Patient(PatientConfig(kind='tiring'))
    assert patient.effort(0.0).tolist() == [1.0, 1.0]
    assert patient.effort(20.0)[1] == pytest.approx(math.exp(-1.0), rel=1e-12)
    assert patient.effort(100.0)[1] < 0.01
    custom = Patient(PatientConfig(kind='tiring', effort_start=0.8, effort_end=0.2, effort_time_s=5.0))
    assert custom.effort(5.0)[0] == pytest.approx(0.2 + 0.6 * math.exp(-1.0), rel=1e-12)


def test_slacking_effort_falls_as_the_robot_helps_per_axis():
    """Full effort up to K = 60 N/m, none from 150 N/m, linear between (105 N/m: half); per axis;
    K unknown counts as no help."""
    patient = Patient(PatientConfig(kind='slacking'))
    np.testing.assert_allclose(patient.effort(0.0, (50.0, 105.0)), [1.0, 0.5], rtol=1e-12)
    np.testing.assert_allclose(patient.effort(0.0, (150.0, 300.0)), [0.0, 0.0])
    assert patient.effort(0.0, None).tolist() == [1.0, 1.0]


def test_tracking_force_is_arm_resistance_plus_effort_times_pull():
    """F = -b v + a k_t (r - p): b = 20 N·s/m, k_t = 300 N/m. No reference: resistance only. The
    session time counts from the first reference: a tiring patient seen first at t = 50 s is at
    full effort then, at 1/e twenty seconds later."""
    patient = Patient(PatientConfig(kind='tiring'))
    v = np.array([0.0, 0.1])
    np.testing.assert_allclose(patient.force(50.0, np.zeros(2), v), [0.0, -2.0, 0.0])
    p, r = np.array([0.0, 0.45]), np.array([0.01, 0.46])
    np.testing.assert_allclose(patient.force(50.0, p, v, r), [3.0, 1.0, 0.0], atol=1e-12)
    f = patient.force(70.0, p, np.zeros(2), r)
    np.testing.assert_allclose(f[:2], 300.0 * 0.01 * math.exp(-1.0), rtol=1e-12)


@pytest.mark.parametrize('effort, k', [(0.0, 50.0), (0.0, 200.0), (1.0, 50.0)])
def test_tracking_error_of_a_ramp_is_b_v_over_k_plus_effort_k_t(effort, k):
    """Physics: on the admittance C x' + K x = F with p = r + x and F = -b p' - a k_t x, a ramp
    r' = v settles at x = -b v / (K + a k_t): 0.1 m/s with b = 20 N·s/m gives 40 mm at K = 50 N/m,
    10 mm at 200 N/m, 5.7 mm with full effort at 50 N/m (k_t = 300 N/m). Effort and K both help."""
    patient = Patient(PatientConfig(kind='tiring', effort_start=effort, effort_end=effort))
    c_n_s_per_m, dt, v = 50.0, 0.001, 0.1
    x = x_prev = 0.0
    for i in range(20000):
        t = i * dt
        r = np.array([0.0, v * t])
        p = r + np.array([0.0, x])
        pd = np.array([0.0, v + (x - x_prev) / dt])
        f = patient.force(t, p, pd, r)[1]
        x_prev, x = x, x + dt * (f - k * x) / c_n_s_per_m
    assert x == pytest.approx(-20.0 * v / (k + effort * 300.0), rel=0.01)


@pytest.mark.parametrize('kwargs, text', [
    ({'kind': 'tiring', 'effort_start': 1.5}, 'patient effort_start = 1.5'),
    ({'kind': 'improving', 'effort_time_s': 0.0}, 'patient effort_time_s = 0.0 s'),
    ({'kind': 'slacking', 'slack_k_full_n_per_m': 200.0}, 'must be above slack_k_full_n_per_m'),
    ({'kind': 'tiring', 'damping_n_s_per_m': -1.0}, 'patient damping_n_s_per_m = -1.0'),
])
def test_tracking_patient_refusals_name_the_field(kwargs, text):
    with pytest.raises(SimConfigError, match=text):
        Patient(PatientConfig(**kwargs))
