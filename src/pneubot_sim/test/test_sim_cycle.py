"""The sim node's cycle without ROS (pneubot_sim.sim_cycle, sim_params): timing, inputs, refusals."""
import math

import numpy as np
import pytest
import yaml

from pneubot_common.safety import SafetyConfig, SafetyState, SafetySupervisor, make_float_voltage
from pneubot_description.model import JOINT_NAMES
from pneubot_description.paths import resource_path
from pneubot_sim.patient import Patient, PatientConfig
from pneubot_sim.sim_cycle import PATIENT_FORCE_LIMIT_N, SimCycle
from pneubot_sim.sim_params import INJECTION_PARAMETERS, PATIENT_PARAMETERS, check_injection, patient_config

DT = 0.01


@pytest.fixture
def cycle(model, quiet_plant):
    with open(resource_path('config', 'safety.yaml'), encoding='utf-8') as f:
        cfg = SafetyConfig.from_dict(yaml.safe_load(f) or {})
    safety = SafetySupervisor(cfg, list(JOINT_NAMES), make_float_voltage(model.balance_voltage,
                                                                         cfg.damping_v_per_rad_s), period_s=DT)
    return SimCycle(model, quiet_plant(), Patient(PatientConfig()), safety, JOINT_NAMES, DT, lockstep=True)


def _run(c, n, command=None):
    """``n`` lockstep cycles, each answered (if ``command(q)`` is given) like the servo would."""
    out = None
    for _ in range(n):
        now = c.integrate(None)
        sample = c.sample(now)
        out = c.decide(now, sample)             # the sample is out: its command answers it
        if command is not None and sample is not None:
            assert c.on_command(now, now, list(JOINT_NAMES), list(command(sample.q_meas)), [0.0] * 3) is None
    return out


def test_lockstep_time_is_k_dt_and_a_sensor_gap_takes_no_sample(cycle):
    _run(cycle, 5)
    assert cycle.k_sim == 5 and cycle.t_sim == pytest.approx(5 * DT, abs=1e-12)
    assert cycle.last_sample_t == pytest.approx(0.05, abs=1e-12)
    cycle.gap_until = cycle.t_sim + 0.025
    _run(cycle, 2)                                   # 0.06 and 0.07 s: silent
    assert cycle.last_sample_t == pytest.approx(0.05, abs=1e-12)
    _run(cycle, 1)                                   # 0.08 s: sampled again
    assert cycle.last_sample_t == pytest.approx(0.08, abs=1e-12)


def test_holding_commands_after_a_reset_keep_the_arm_still(cycle, model):
    _run(cycle, 3, command=model.balance_voltage)
    ok, message = cycle.safety.reset(cycle.t_sim)
    assert ok, message
    q0 = cycle.plant.q.copy()
    out = _run(cycle, 50, command=model.balance_voltage)
    assert cycle.safety.state == SafetyState.OK
    np.testing.assert_allclose(out.u, model.balance_voltage(cycle.velocity.previous), atol=1e-9)
    assert np.abs(cycle.plant.q - q0).max() < 0.01             # rad in 0.5 s of holding
    assert cycle.refused_count == 0


def test_a_command_in_another_joint_order_is_held_in_the_joint_order(cycle):
    now = cycle.integrate(None)
    cycle.decide(now, cycle.sample(now))
    names = [JOINT_NAMES[2], JOINT_NAMES[0], JOINT_NAMES[1]]
    assert cycle.on_command(now, now, names, [0.3, 0.1, 0.2], [0.0, 0.0, 0.0]) is None
    np.testing.assert_allclose(cycle.commanded, [0.1, 0.2, 0.3])


def test_malformed_commands_are_refused_and_counted(cycle):
    now = cycle.integrate(None)
    cycle.decide(now, cycle.sample(now))
    shape = cycle.on_command(now, now, list(JOINT_NAMES), [0.0, 0.0], [])
    assert shape.key == 'shape' and '3 names, 2 voltages, 0 demand ages' in shape.text
    assert cycle.shape_refused == 1 and cycle.refused_count == 1
    ages = cycle.on_command(now, now, list(JOINT_NAMES), [0.0] * 3, [0.0, 0.0])
    assert ages.key == 'shape' and cycle.refused_count == 2
    stale = cycle.on_command(now, now - 10.0, list(JOINT_NAMES), [0.0] * 3, [0.0] * 3)
    assert stale.key == 'stamp' and stale.text.startswith('refused valve_command')
    assert cycle.refused_count == 3
    np.testing.assert_array_equal(cycle.commanded, cycle.plant.u_applied)     # none was taken


@pytest.mark.parametrize('force, frame, key', [
    ((math.nan, 0.0, 0.0), 'task', 'patient'),
    ((PATIENT_FORCE_LIMIT_N + 1.0, 0.0, 0.0), '', 'patient'),
    ((1.0, 2.0, 0.0), 'base_link', 'patient_frame')])
def test_a_bad_patient_push_is_refused_and_the_last_one_kept(cycle, force, frame, key):
    assert cycle.on_patient_wrench((3.0, -4.0, 0.0), 'task') is None
    refusal = cycle.on_patient_wrench(force, frame)
    assert refusal.key == key
    np.testing.assert_array_equal(cycle.f_topic, [3.0, -4.0, 0.0])


def test_the_patient_reference_and_stiffness_take_finite_values_only(cycle):
    cycle.on_reference(0.1, 0.4)
    cycle.on_reference(math.nan, 0.5)
    assert cycle.patient_reference == (0.1, 0.4)
    cycle.on_stiffness([120.0, 80.0])
    cycle.on_stiffness([math.inf, 80.0])
    cycle.on_stiffness([1.0])
    assert cycle.patient_stiffness == (120.0, 80.0)


def test_late_cycles_are_counted_from_one_and_a_half_periods():
    c = SimCycle.__new__(SimCycle)
    c.dt, c.last_output, c.late_count = DT, None, 0
    assert c.check_late(1.000) is None
    assert c.check_late(1.015) is None                      # exactly 1.5 periods: on time
    warning = c.check_late(1.040)
    assert warning.key == 'late' and '25 ms since the previous' in warning.text and c.late_count == 1


def test_parameter_tables_and_injection_ranges():
    names = [r.name for r in PATIENT_PARAMETERS + INJECTION_PARAMETERS]
    assert len(names) == len(set(names)) == 17
    assert check_injection('inject_sensor_gap_s', 60.0) is None
    assert check_injection('inject_sensor_gap_s', 61.0) == 'inject_sensor_gap_s = 61.0 s: allowed range [0, 60] s'
    assert check_injection('inject_cycle_delay_s', -0.1) == 'inject_cycle_delay_s = -0.1 s: allowed range [0, 0.5] s'
    assert check_injection('seed', 5) is None
    defaults = {r.name: r.default for r in PATIENT_PARAMETERS}
    cfg = patient_config(lambda n: {**defaults, 'patient.effort_start': 0.4}[n])
    assert cfg.kind == 'none' and cfg.effort_start == 0.4 and cfg.effort_end is None
    assert cfg.force_xy_n == (0.0, 0.0)
