"""The admittance rule, one sample per call, tested directly (no ROS).

The numbers are those of the node tests (test_admittance_node.py, beside this file): 10 N on
K = 100 N/m, C = 50 N·s/m moves the demanded end-point 0.10 m (within 2 mm after
3 s = 6 time constants C/K); K -> 200 N/m halves it without a jump of x_i.
"""
import math

import numpy as np
import pytest

from pneubot_admittance.admittance_rule import AdmittanceRule, AdmittanceStep
from pneubot_admittance.errors import AdmittanceConfigError, AdmittanceInputError, ForceInputError
from pneubot_admittance.impedance import AxisImpedance, ImpedanceFilter1D

DT_S = 0.01
BIAS_SENSOR_N = np.array([0.4, -0.3, 0.2])      # config/sim.yaml force_bias_n: fixed in the sensor frame


def make_rule(model, mapping, k=(100.0, 100.0), c=(50.0, 50.0), **kw):
    axes = {'x': AxisImpedance(k[0], c[0]), 'y': AxisImpedance(k[1], c[1])}
    return AdmittanceRule(model, DT_S, axes, mapping=mapping, **kw)


def sensor_force(model, q, force_task_xy, bias=(0.0, 0.0, 0.0)):
    """What the sensor reads (ft_sensor frame, N) for a task-plane force at pose q, plus a sensor-frame bias."""
    r_task_sensor = model.rotation_task_sensor(q)
    return r_task_sensor.T @ np.array([force_task_xy[0], force_task_xy[1], 0.0]) + np.asarray(bias)


# ------------------------------------------------------------------------------ F / K per axis

@pytest.mark.parametrize('axis', [0, 1], ids=['x', 'y'])
def test_constant_force_settles_at_f_over_k_on_each_axis(model, mapping, axis):
    """10 N along one task axis, K = 100 N/m on it (200 on the other): the demanded end-point moves
    F/K = 0.10 m along it, and not at all along the other."""
    k = [200.0, 200.0]
    k[axis] = 100.0
    rule = make_rule(model, mapping, k=k)
    q = model.ik(model.home_xy)
    push = [0.0, 0.0]
    push[axis] = 10.0
    f_s = sensor_force(model, q, push)
    steps = [rule.update(q, f_s) for _ in range(300)]
    anchor = steps[0].reference_xy
    assert anchor == pytest.approx(model.home_xy, abs=1e-9)            # held at the measured end-point
    moved = model.fk(steps[-1].q_demand) - anchor
    other = 1 - axis
    print(f'axis {"xy"[axis]}: 10 N on K = 100 N/m moved the demand {moved[axis] * 1e3:.3f} mm '
          f'({moved[other] * 1e3:.2e} mm on the other axis)')
    assert moved[axis] == pytest.approx(0.10, abs=2e-3)
    assert moved[other] == pytest.approx(0.0, abs=1e-9)
    assert steps[-1].commanded_xy == pytest.approx(anchor + steps[-1].offset_xy, abs=1e-12)
    # The sequence is the ZOH filter's, sample by sample.
    ref = ImpedanceFilter1D(AxisImpedance(100.0, 50.0), DT_S)
    expected = [ref.update(10.0) for _ in range(300)]
    assert np.max(np.abs([s.offset_xy[axis] for s in steps] - np.array(expected))) < 1e-12
    # tau_ex = J^T F at the measured pose, 0 for joint1; the force as the filter saw it.
    first = steps[0]
    assert isinstance(first, AdmittanceStep)
    assert first.tau_ex[0] == 0.0
    assert first.tau_ex[1:] == pytest.approx(model.jacobian(q).T @ push, rel=1e-9, abs=1e-12)
    assert first.force_task == pytest.approx(push, abs=1e-9)
    assert first.q_demand[0] == model.hold_joint1
    assert not first.workspace_limited and not first.latched and not first.tared


def test_tau_ex_is_the_node_tests_closed_form(model, mapping):
    """At home, 10 N along y: dy/dq2 = -x, dy/dq3 = -l3 sin(q2 + q3) (test_admittance_node.py, beside this file)."""
    rule = make_rule(model, mapping)
    q = model.ik(model.home_xy)
    step = rule.update(q, sensor_force(model, q, (0.0, 10.0)))
    assert step.tau_ex[1] == pytest.approx(-model.home_xy[0] * 10.0, rel=1e-9)
    assert step.tau_ex[2] == pytest.approx(-model.l3 * math.sin(q[1] + q[2]) * 10.0, rel=1e-9)


# ------------------------------------------------------------------------------ a live K change

def test_a_live_stiffness_change_keeps_the_offset_continuous(model, mapping, k_change_offsets):
    """K_y 100 -> 200 N/m after 3 s of 10 N: x_i moves less than one sample at the new velocity
    (F - K x)/C at the switch, and settles at 0.05 m."""
    rule = make_rule(model, mapping)
    q = model.ik(model.home_xy)
    f_s = sensor_force(model, q, (0.0, 10.0))
    switch_at = 300
    offsets = []
    for i in range(600):
        if i == switch_at:
            rule.check_settings({'stiffness.y': 200.0})                  # as the node: validate, then apply
            assert rule.apply_settings({'stiffness.y': 200.0}) == {'y': AxisImpedance(200.0, 50.0, 0.0)}
        offsets.append(rule.update(q, f_s).offset_xy[1])
    x_before, x_after = offsets[switch_at - 1], offsets[switch_at]
    print(f'K 100 -> 200 N/m: x_i {x_before * 1e3:.3f} -> {x_after * 1e3:.3f} mm across the switch, '
          f'{offsets[-1] * 1e3:.3f} mm at the end')
    assert x_before == pytest.approx(0.10, abs=2e-3)
    assert abs(x_after - x_before) <= abs(10.0 - 200.0 * x_before) / 50.0 * DT_S
    assert x_after > 0.095                                   # no reset, no step to 0.05 m
    assert offsets[-1] == pytest.approx(0.05, abs=2e-3)
    # The whole sequence is the ZOH filter with its state carried across the change.
    expected = k_change_offsets(10.0, 100.0, 200.0, 50.0, switch_at, 600, DT_S)
    assert np.max(np.abs(np.array(offsets) - expected)) < 1e-12


@pytest.mark.filterwarnings('ignore:overflow encountered:RuntimeWarning')    # mass.x = 5e-324 kg, refused
def test_refused_settings_name_the_setting_and_change_nothing(model, mapping):
    rule = make_rule(model, mapping)
    q = model.ik(model.home_xy)
    for _ in range(10):
        rule.update(q, sensor_force(model, q, (0.0, 10.0)))
    state = rule.filter.state('y')
    cases = {
        'stiffness.y': ({'stiffness.y': 600.0}, ('stiffness.y = 600.0 N/m', '[0, 500] N/m')),
        'damping.x': ({'damping.x': 5.0}, ('damping.x = 5.0', '[10, 500]')),
        'guard': ([('stiffness.x', 500.0), ('damping.x', 10.0)], ('7.96 Hz', 'limits.max_pole_hz = 2 Hz')),
        'force.lowpass_hz': ({'force.lowpass_hz': 80.0}, ('force.lowpass_hz = 80.0 Hz', '50')),
        'force.deadband_n': ({'force.deadband_n': -1.0}, ('force.deadband_n = -1.0 N',)),
        'not computable': ({'mass.x': 5e-324}, ('mass.x = 5e-324', 'cannot be computed')),
    }
    for what, (changes, words) in cases.items():
        with pytest.raises(AdmittanceConfigError) as err:
            rule.check_settings(changes)
        for word in words:
            assert word in str(err.value), f'{what}: {word!r} not in {str(err.value)!r}'
    assert rule.filter.params('y') == AxisImpedance(100.0, 50.0, 0.0)
    assert rule.filter.params('x') == AxisImpedance(100.0, 50.0, 0.0)
    assert rule.filter.state('y') == state
    assert rule.check_settings({'stiffness.x': 500.0, 'rate_hz': 250.0}) == {'x': AxisImpedance(500.0, 50.0, 0.0)}


# ------------------------------------------------------------------------------ safety latch and reset

def test_a_latch_then_ok_re_anchors_at_the_measured_end_point_without_a_jump(model, mapping):
    rule = make_rule(model, mapping, k=(50.0, 50.0))
    assert rule.on_safety(True)                      # the first OK is a (re)start
    rule.set_reference((-0.10, 0.45))
    q = model.ik([-0.10, 0.45])
    for _ in range(50):
        step = rule.update(q, sensor_force(model, q, (5.0, 0.0)))
    assert step.offset_xy[0] > 0.02 and not step.latched
    assert model.fk(step.q_demand) == pytest.approx(np.array([-0.10, 0.45]) + step.offset_xy, abs=1e-9)

    # Latched: the arm floats to another pose; the demand follows the measured end-point, no offset.
    assert not rule.on_safety(False)
    rule.set_reference((0.0, 0.60))                  # a reference in flight during the stop
    demands = []
    for xy in ([-0.08, 0.48], [-0.06, 0.50], [-0.05, 0.52]):
        q = model.ik(xy)
        step = rule.update(q, sensor_force(model, q, (5.0, 0.0)))
        assert step.latched
        assert np.all(step.offset_xy == 0.0) and rule.filter.state('x') == (0.0, 0.0)
        assert step.reference_xy == pytest.approx(xy, abs=1e-9)
        assert model.fk(step.q_demand) == pytest.approx(xy, abs=1e-9)
        assert step.tau_ex[1:] == pytest.approx(model.jacobian(q).T @ [5.0, 0.0], rel=1e-9)
        demands.append(step.q_demand)

    # OK: offset cleared, reference re-anchored where the arm is; the first demand is the last latched one.
    assert rule.on_safety(True)
    assert not rule.on_safety(True)                  # still OK: not another restart
    step = rule.update(q, sensor_force(model, q, (0.0, 0.0)))
    assert not step.latched
    assert step.reference_xy == pytest.approx([-0.05, 0.52], abs=1e-9)
    assert np.all(np.abs(step.offset_xy) < 1e-12)
    assert step.q_demand == pytest.approx(demands[-1], abs=1e-9)          # bumpless
    # It holds there (the in-flight reference is not followed) until a new therapy reference.
    step = rule.update(q, sensor_force(model, q, (0.0, 0.0)))
    assert step.reference_xy == pytest.approx([-0.05, 0.52], abs=1e-9)
    step = rule.update(q, sensor_force(model, q, (0.0, 0.0)), reference=(-0.05, 0.53))
    assert model.fk(step.q_demand) == pytest.approx([-0.05, 0.53], abs=1e-9)


def test_a_reference_outside_the_workspace_is_limited_and_says_why(model, mapping):
    rule = make_rule(model, mapping)
    q = model.ik(model.home_xy)
    step = rule.update(q, sensor_force(model, q, (0.0, 0.0)), reference=(-0.10, 0.90))
    assert step.workspace_limited and 'outside the workspace box' in step.limit_reason
    assert step.commanded_xy == pytest.approx([-0.10, 0.70], abs=1e-9)
    assert model.fk(step.q_demand) == pytest.approx([-0.10, 0.70], abs=1e-9)


# ------------------------------------------------------------------------------ tare

def test_a_tare_removes_a_sensor_frame_bias_at_any_pose(model, mapping, rng):
    """The bias is taken at one pose (with 0.05 N of noise) and removed, to the noise's mean, at
    three others; a task-frame offset taken at the first pose would be wrong there by 0.12-0.32 N."""
    rule = make_rule(model, mapping, tare_window_s=0.5)
    q_tare = model.ik(model.home_xy)
    assert not rule.tare().ok                                  # nothing seen yet
    for _ in range(50):
        rule.update(q_tare, BIAS_SENSOR_N + rng.normal(0.0, 0.05, 3))
    result = rule.tare()
    assert result.ok and 'sensor-frame bias' in result.reason, result.reason
    assert result.offset_n == pytest.approx(BIAS_SENSOR_N, abs=0.03)
    r_tare = model.rotation_task_sensor(q_tare)
    for xy, push in (([-0.05, 0.55], (0.0, 0.0)), ([0.20, 0.50], (3.0, -2.0)), ([-0.30, 0.35], (-1.0, 4.0))):
        q = model.ik(xy)
        step = rule.update(q, sensor_force(model, q, push, BIAS_SENSOR_N))
        assert step.tared
        residual = model.rotation_task_sensor(q) @ (result.offset_n - BIAS_SENSOR_N)
        assert step.force_task == pytest.approx(np.asarray(push) - residual[:2], abs=1e-9)
        assert np.max(np.abs(step.force_task - push)) < 0.03          # the bias is gone at this pose
        # the force_base is the untared reading in base_link
        _, o_ft = model.fk_frames(q)
        assert step.force_base == pytest.approx(o_ft.rotation @ sensor_force(model, q, push, BIAS_SENSOR_N))
        # A task-frame offset taken at the tare pose would leave more than 0.1 N here.
        task_frame_error = (model.rotation_task_sensor(q) @ BIAS_SENSOR_N - r_tare @ BIAS_SENSOR_N)[:2]
        assert np.linalg.norm(task_frame_error) > 0.1


def test_a_tare_is_refused_while_the_handle_is_pushed(model, mapping, rng):
    rule = make_rule(model, mapping)
    q = model.ik(model.home_xy)
    for k in range(50):
        rule.update(q, BIAS_SENSOR_N + [2.0 * math.sin(0.3 * k), 0.0, 0.0])
    result = rule.tare()
    assert not result.ok and 'varied' in result.reason
    step = rule.update(q, BIAS_SENSOR_N)
    assert not step.tared
    assert step.force_task == pytest.approx((model.rotation_task_sensor(q) @ BIAS_SENSOR_N)[:2], abs=1e-12)


# ------------------------------------------------------------------------------ bad input

def test_bad_input_is_refused_naming_the_field_and_changes_nothing(model, mapping):
    good, spoilt = make_rule(model, mapping), make_rule(model, mapping)
    q = model.ik(model.home_xy)
    f_s = sensor_force(model, q, (2.0, 3.0))
    bad = [
        (dict(q=q, wrench_sensor=[math.nan, 0.0, 1.0]), ForceInputError, ('wrench_sensor', 'finite')),
        (dict(q=q, wrench_sensor=[0.0, math.inf, 1.0]), ForceInputError, ('wrench_sensor', 'finite')),
        (dict(q=q, wrench_sensor=[0.0, 1.0]), ForceInputError, ('wrench_sensor', '2 components', 'expected 3')),
        (dict(q=q, wrench_sensor=[[1.0, 2.0], [3.0, 4.0]]), ForceInputError, ('wrench_sensor', 'expected 3')),
        (dict(q=q, wrench_sensor='ten'), ForceInputError, ('wrench_sensor', 'expected 3 numbers')),
        (dict(q=q, wrench_sensor=[0.0, 1500.0, 0.0]), ForceInputError, ('wrench_sensor', '1000 N')),
        (dict(q=[0.0, 0.5], wrench_sensor=f_s), AdmittanceInputError, ('q has 2 components', 'expected 3')),
        (dict(q=[0.0, math.nan, -1.5], wrench_sensor=f_s), AdmittanceInputError, ('q = ', 'not finite')),
        (dict(q=[0.0, 0.5, 1.0], wrench_sensor=f_s), AdmittanceInputError, ('joint3 = 1 rad', 'sensor fault')),
        (dict(q=q, wrench_sensor=f_s, reference=[0.1, math.nan]), AdmittanceInputError,
         ('reference', 'not finite')),
        (dict(q=q, wrench_sensor=f_s, reference=[0.1, 0.4, 0.0]), AdmittanceInputError,
         ('reference has 3 components', 'expected 2')),
    ]
    for k in range(4 * len(bad)):
        if k % 4 == 1:
            kwargs, kind, words = bad[(k // 4) % len(bad)]
            with pytest.raises(kind) as err:
                spoilt.update(**kwargs)
            for word in words:
                assert word in str(err.value), f'{word!r} not in {str(err.value)!r}'
        a, b = good.update(q, f_s), spoilt.update(q, f_s)
        assert np.array_equal(a.q_demand, b.q_demand) and np.array_equal(a.offset_xy, b.offset_xy)
        assert np.array_equal(a.reference_xy, b.reference_xy)
    with pytest.raises(AdmittanceInputError, match='reference'):
        spoilt.set_reference((math.inf, 0.4))
    assert spoilt.reference == pytest.approx(model.home_xy, abs=1e-9)     # the anchor stays


# ------------------------------------------------------------------------------ calibration in use

X_SIM = np.array([[0.0, 1.5, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])      # config/sim.yaml cross-talk
GRIP_M = np.array([0.0, 0.0, 0.08])


def handle_model(mass_kg=0.4):
    from pneubot_common.force_model import SensorLoadModel
    return SensorLoadModel(X_SIM, GRIP_M, mass_kg, mass_kg * np.array([0.0, 0.0, 0.05]))


def test_a_handle_turned_at_rest_reads_no_force_and_a_push_reads_true(model, mapping):
    """The 0.4 kg handle tared at home and then turned over 0.25 rad (the arm moved, nobody touching it):
    with the calibration in use the force stays 0 (to 1e-9 N) and a push reads as applied; without it
    the handle's weight and the cross-talk read as a push of 0.5 N and more."""
    cal = handle_model()
    mix = np.eye(3) + X_SIM @ np.array([[0.0, -0.08, 0.0], [0.08, 0.0, 0.0], [0.0, 0.0, 0.0]])

    def read(q, push=(0.0, 0.0)):
        _, o_ft = model.fk_frames(q)
        f = model.rotation_task_sensor(q).T @ np.array([push[0], push[1], 0.0])
        return mix @ f + cal.gravity_reading(o_ft.rotation) + BIAS_SENSOR_N

    q_home = model.ik(model.home_xy)
    rules = {'calibrated': make_rule(model, mapping, force_model=cal), 'none': make_rule(model, mapping)}
    for rule in rules.values():
        for _ in range(50):
            rule.update(q_home, read(q_home))
        assert rule.tare().ok
    worst = {}
    for name, rule in rules.items():
        errs = []
        for xy in ([-0.05, 0.60], [0.15, 0.50], [-0.25, 0.35]):
            q = model.ik(xy)
            errs.append(np.max(np.abs(rule.update(q, read(q)).force_task)))
            step = rule.update(q, read(q, (6.0, -4.0)))
            errs.append(np.max(np.abs(step.force_task - [6.0, -4.0])))
        worst[name] = max(errs)
    print(f'worst force error over three poses, at rest and pushed: {worst}')
    assert worst['calibrated'] < 1e-9
    assert worst['none'] > 0.5


def test_a_tare_never_makes_the_commanded_end_point_jump(model, mapping):
    """A 5 N drift of the bias has moved the end-point 50 mm (K = 100 N/m); the tare then zeroes the
    force. Across it, the commanded end-point moves by at most dt/C * 5 N = 1 mm per sample (the
    filter's largest step for that change of force), never the 50 mm back at once; the reference is
    not re-anchored; and the offset then returns smoothly (monotonic) to 0."""
    rule = make_rule(model, mapping, force_model=handle_model(), tare_window_s=0.2)
    rule.on_safety(True)
    q = model.ik(model.home_xy)
    _, o_ft = model.fk_frames(q)
    at_rest = handle_model().gravity_reading(o_ft.rotation) + BIAS_SENSOR_N
    drift = model.rotation_task_sensor(q).T @ np.array([0.0, 5.0, 0.0])
    for _ in range(20):
        rule.update(q, at_rest)
    assert rule.tare().ok
    steps = [rule.update(q, at_rest + drift) for _ in range(600)]
    before = steps[-1]
    assert before.offset_xy[1] == pytest.approx(0.05, abs=1e-3)
    assert rule.tare().ok
    after = [rule.update(q, at_rest + drift) for _ in range(300)]
    cmd = np.array([before.commanded_xy] + [s.commanded_xy for s in after])
    jumps = np.linalg.norm(np.diff(cmd, axis=0), axis=1)
    print(f'largest commanded step across the tare {jumps.max() * 1e3:.3f} mm; offset before '
          f'{before.offset_xy[1] * 1e3:.1f} mm, 3 s after {after[-1].offset_xy[1] * 1e3:.2f} mm')
    assert jumps.max() <= DT_S / 50.0 * 5.0 + 1e-9
    assert np.all(np.diff(cmd[:, 1]) <= 1e-12)
    assert after[0].reference_xy == pytest.approx(before.reference_xy)
    assert abs(after[-1].offset_xy[1]) < 0.05 * math.exp(-2.5) and after[-1].force_task == pytest.approx(0.0, abs=1e-9)
