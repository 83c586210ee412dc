"""The batch API: the digital controller's timing, and a 2-DOF scenario (real-time factor printed)."""

import numpy as np
import pytest

from pneubot_sim.batch import run_scenario
from pneubot_sim.patient import Patient, PatientConfig

K_PULSE = 20          # sample whose answer carries the pulse
PULSE_V = 0.05        # V, on joint3


def _run_with_pulse(plant, model, pulse_at):
    u_hold = model.balance_voltage(plant.q)

    def controller(_t, _sample):
        controller.k += 1
        u = u_hold.copy()
        if controller.k - 1 == pulse_at:
            u[2] += PULSE_V
        return u
    controller.k = 0
    return run_scenario(plant, controller, 0.5)


def test_the_command_answering_sample_k_acts_from_sample_k_plus_1(quiet_plant, model):
    """A 0.05 V pulse in the answer to sample 20 is applied over the period that starts
    at sample 21 (u_applied[21]); the arm is bit-for-bit unchanged up to and including
    sample 21 and first responds at sample 22 (measured +2.5e-3 rad): two samples of delay."""
    base = _run_with_pulse(quiet_plant(), model, pulse_at=None)
    out = _run_with_pulse(quiet_plant(), model, pulse_at=K_PULSE)
    assert out['u'][K_PULSE, 2] - base['u'][K_PULSE, 2] == pytest.approx(PULSE_V)
    diff_applied = out['u_applied'][:, 2] - base['u_applied'][:, 2]
    assert np.flatnonzero(diff_applied).tolist() == [K_PULSE + 1]
    dq = out['q_true'][:, 2] - base['q_true'][:, 2]
    first = int(np.flatnonzero(dq)[0])
    print(f'pulse answered at sample {K_PULSE}: applied at {K_PULSE + 1}, first response at '
          f'sample {first} ({dq[first]:.2e} rad), {dq[first + 1]:.2e} rad one sample later')
    assert first == K_PULSE + 2
    assert dq[first] > 1e-6 and dq[first + 1] > dq[first]
    # Before the pulse acted, the measured samples were identical too.
    assert np.array_equal(out['q_meas'][:K_PULSE + 2], base['q_meas'][:K_PULSE + 2])


def test_batch_series_have_one_row_per_control_sample(quiet_plant):
    plant = quiet_plant()
    out = run_scenario(plant, lambda _t, s: plant.u_applied, 0.37)
    assert out['t'].shape == (37,) and out['q_true'].shape == (37, 3)
    np.testing.assert_allclose(np.diff(out['t']), 0.01, atol=1e-12)
    assert out['t'][0] == 0.0


def test_2dof_scenario_real_time_factor(make_plant, model):
    """30 s, physics 1 kHz: a PD + gravity-balance position hold of joint2 and joint3
    (joint1 held) against the paper's circular push of 8 N at 0.5 Hz. Asserted: the
    end-point stays within 15 mm of home (measured 8 mm) and nothing diverges.
    Printed, not asserted: the real-time factor (target >= 20x on one core;
    measured about 25x)."""
    plant = make_plant(seed=1)
    q0 = plant.q.copy()
    home = plant.end_point()
    kp = np.array([0.5, 1.2, 1.2])       # V/rad, on the linearised input
    kd = np.array([0.0, 0.01, 0.01])     # V s/rad, on the differenced angle
    g = [model.linkages[j].gain for j in ('joint1', 'joint2', 'joint3')]
    prev = {'q': q0.copy()}
    u_lim = model.valves.u_limit_v

    def controller(_t, s):
        y = s.q_meas
        qd = (y - prev['q']) / plant.dt_control
        prev['q'] = y.copy()
        u_des = kp * (q0 - y) - kd * qd
        u = np.array([u_des[i] / g[i](y[i]) for i in range(3)]) + model.balance_voltage(y)
        return np.clip(u, -u_lim, u_lim)

    patient = Patient(PatientConfig(kind='circle', amplitude_n=8.0, frequency_hz=0.5))
    out = run_scenario(plant, controller, 30.0, patient=patient)
    rtf = 30.0 / out['wall_s']
    err = np.linalg.norm(out['endpoint'] - home, axis=1)
    print(f'30 s 2-DOF scenario at 1 kHz physics: {out["wall_s"]:.2f} s wall, '
          f'real-time factor {rtf:.1f}x; end-point error max {err.max() * 1e3:.1f} mm')
    assert out['q_true'].shape == (3000, 3)
    assert np.all(np.isfinite(out['q_true']))
    assert err.max() < 0.015
    assert np.max(np.abs(out['force_task'][500:, :2])) == pytest.approx(8.0, abs=0.05)
