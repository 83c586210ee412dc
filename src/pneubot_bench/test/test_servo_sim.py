"""The servo against the simulator (batch API): the paper's Sections 3, 4 and 6 claims, as numbers."""
import math

import numpy as np
import pytest
import yaml

from pneubot_bench.joint_experiments import step_response
from pneubot_control.pid import PidGains
from pneubot_control.servo import RstSpec, Servo, ServoConfig
from pneubot_description.model import RobotModel
from pneubot_description.paths import resource_path


@pytest.fixture(scope='module')
def model():
    return RobotModel.load()


@pytest.fixture(scope='module')
def shipped():
    """ServoConfig from the shipped config/servo.yaml."""
    with open(resource_path('config', 'servo.yaml'), encoding='utf-8') as f:
        p = yaml.safe_load(f)['pneubot_servo']['ros__parameters']
    pid = {j: PidGains(**p['pid'][j]) for j in ('joint1', 'joint2', 'joint3')}
    pp = p['pole_placement']
    rst = {j: RstSpec(tuple(pp[j]['a']), tuple(pp[j]['b']), pp[j]['delay']) for j in ('joint1', 'joint2', 'joint3')}
    return ServoConfig(pid=pid, rst=rst, pole_re=pp['pole_re'], pole_im=pp['pole_im'],
                       integral=pp['integral'], demand_filter_hz=p['demand_filter_hz'])


def _overshoots(cfg, model, **kw):
    return [step_response(cfg, joint='joint3', step_rad=s, model=model, **kw).overshoot_pct for s in (0.2, -0.2)]


def test_linearising_element_equalises_positive_and_negative_steps(shipped, model):
    # A PID with the visible overshoot of the paper's Fig. 4 (kp 0.45 V/rad, ki 1.5 V/(rad s)):
    # a well-damped loop hides the gain change in its overshoot.
    pid = dict(shipped.pid)
    pid['joint3'] = PidGains(kp=0.45, ki=1.5, kd=0.0)
    cfg = ServoConfig(**{**shipped.__dict__, 'controller': 'pid', 'linearise': True, 'pid': pid})
    with_el = _overshoots(cfg, model)
    cfg_off = ServoConfig(**{**shipped.__dict__, 'controller': 'pid', 'linearise': False, 'pid': pid})
    without = _overshoots(cfg_off, model)
    print(f'overshoot +0.2/-0.2 rad: with element {with_el[0]:.2f}/{with_el[1]:.2f} %, '
          f'without {without[0]:.2f}/{without[1]:.2f} %')
    assert abs(with_el[0] - with_el[1]) <= 2.0
    # Without it the gain rises for negative angles: the -0.2 rad step overshoots clearly more.
    assert without[1] - without[0] >= 2.0
    assert abs(without[0] - without[1]) > 3 * abs(with_el[0] - with_el[1])


@pytest.mark.parametrize('controller', ['pid', 'pole_placement'])
def test_step_settles_with_both_controllers(shipped, model, controller):
    cfg = ServoConfig(**{**shipped.__dict__, 'controller': controller})
    r = step_response(cfg, joint='joint3', step_rad=0.2, model=model, duration_s=2.0)
    settled = np.abs(r.theta - r.demand)[r.t >= 1.3]
    print(f'{controller}: rise {r.rise_time_s * 1e3:.0f} ms, overshoot {r.overshoot_pct:.1f} %, '
          f'final error {r.final_error_rad * 1e3:.2f} mrad, saturated {100 * r.saturated_share:.1f} %')
    assert r.rise_time_s < 0.3
    assert np.max(settled) < 0.01  # within 10 mrad from one second after the step


def _hf_rms(u, dt, cutoff_hz=10.0):
    from scipy.signal import butter, sosfiltfilt
    sos = butter(4, cutoff_hz, btype='high', fs=1.0 / dt, output='sos')
    return float(np.sqrt(np.mean(sosfiltfilt(sos, u) ** 2)))


# Poles: the shipped servo's (config/servo.yaml, 0.5 +- 0.1j) and the paper's (0.3 +- 0.05j).
# The rise time with H stays within the 10 % the bench allows as far as the identified model fits the
# plant: on the joint3 model identified with a white PRBS (config/servo.yaml) -1.3 and +2.4 %;
# on the --hold 3, 0.04 V model +8.2 and +16.5 %.
@pytest.mark.parametrize('poles', [(0.5, 0.1), (0.3, 0.05)], ids=['shipped', 'paper'])
@pytest.mark.parametrize('integral, floor1, floor2', [(False, 3.0, 10.0), (True, 2.0, 6.0)])
def test_demand_filter_removes_control_chatter_on_the_sim(shipped, model, integral, floor1, floor2, poles):
    """Paper Section 4: the same response, far less high-frequency control with H."""
    out = {}
    for hz, order in ((0.0, 1), (6.0, 1), (6.0, 2)):
        cfg = ServoConfig(**{**shipped.__dict__, 'controller': 'pole_placement', 'integral': integral,
                             'pole_re': poles[0], 'pole_im': poles[1], 'demand_filter_hz': hz,
                             'demand_filter_order': order})
        noisy = step_response(cfg, joint='joint3', step_rad=0.05, model=model, duration_s=4.0)
        clean = step_response(cfg, joint='joint3', step_rad=0.05, model=model, duration_s=4.0,
                              plant_overrides={'pot_noise_rad': 0.0, 'pot_resolution_rad': 0.0})
        out[(hz, order)] = (clean.rise_time_s, _hf_rms(noisy.u[noisy.t >= 1.5], 0.01), clean.saturated_share)
    base = out[(0.0, 1)]
    r1, r2 = base[1] / out[(6.0, 1)][1], base[1] / out[(6.0, 2)][1]
    change = out[(6.0, 1)][0] / base[0] - 1.0
    print(f'poles {poles[0]} +- {poles[1]}j, integral {integral}: control RMS above 10 Hz {base[1] * 1e3:.2f} mV '
          f'without H, ratios {r1:.2f} (1st-order H) and {r2:.2f} (2nd); rise {base[0] * 1e3:.1f} / '
          f'{out[(6.0, 1)][0] * 1e3:.1f} / {out[(6.0, 2)][0] * 1e3:.1f} ms ({100 * change:+.1f} % with the '
          f'1st-order H); saturated {100 * max(v[2] for v in out.values()):.1f} % of the time')
    assert r1 >= floor1 and r2 >= floor2
    assert all(v[2] < 0.02 for v in out.values())  # a real loop, not a limit cycle at the valve limits
    if not integral:
        # By design (T = t0 H) the demand response does not change with H; on the simulator, whose
        # dynamics the identified model only approximates, it changes a little.
        assert abs(change) <= 0.10


def test_feedforward_balances_the_patient_force(model):
    """Paper Section 6: with feedback off, the feed-forward alone keeps the joints from yielding."""
    from pneubot_sim.batch import run_scenario
    from pneubot_sim.plant import Plant, PlantConfig

    q0 = model.ik(model.home_xy)
    force = np.array([0.0, 10.0, 0.0])  # 10 N along task y, on the robot
    moved = {}
    for ff in (False, True):
        plant = Plant(PlantConfig(pot_noise_rad=0.0, pot_resolution_rad=0.0), model, seed=0)
        plant.reset(q0)
        zero = {j: PidGains(kp=0.0, ki=0.0, kd=0.0) for j in model.joint_names}
        servo = Servo(ServoConfig(pid=zero, feedforward=ff), model)
        # Feedback gains are zero: the controllers only hold the gravity-balancing output they
        # were reset to, and the feed-forward (when on) is the only answer to the push.
        servo.reset(q0, servo.holding_feedback(q0))

        def controller(t, s):
            tau = np.zeros(3)
            tau[1:] = model.task_torques(s.q_meas, force[:2])
            return servo.update(s.q_meas, q0, tau).output

        out = run_scenario(plant, controller, 1.0, extra_force=lambda t: force)
        moved[ff] = float(np.linalg.norm(out['endpoint'][-1] - out['endpoint'][0]))
    print(f'end-point moved in 1 s under 10 N: {moved[False] * 1e3:.1f} mm without feed-forward, '
          f'{moved[True] * 1e3:.1f} mm with')
    assert moved[False] > 0.05
    assert moved[True] < 0.1 * moved[False]


def test_rst_antiwindup_keeps_a_saturating_fast_step_tame(shipped, model):
    """Faster poles than the paper's saturate the valves; the anti-windup form stays tame."""
    base = {**shipped.__dict__, 'controller': 'pole_placement', 'integral': True,
            'pole_re': 0.2, 'pole_im': 0.05}
    aw = step_response(ServoConfig(**{**base, 'antiwindup': True}), joint='joint3', step_rad=0.4,
                       model=model, duration_s=2.5)
    naive = step_response(ServoConfig(**{**base, 'antiwindup': False}), joint='joint3', step_rad=0.4,
                          model=model, duration_s=2.5)
    print(f'0.4 rad step, poles 0.2±0.05j: saturated {100 * aw.saturated_share:.0f} % of the time; '
          f'anti-windup: overshoot {aw.overshoot_pct:.1f} %, final error {aw.final_error_rad * 1e3:.1f} mrad, '
          f'ISTE {aw.iste:.2e}; naive: final error {naive.final_error_rad * 1e3:.0f} mrad, ISTE {naive.iste:.2e}')
    assert aw.saturated_share > 0.05
    assert aw.overshoot_pct < 10.0
    assert abs(aw.final_error_rad) < 0.02
    # The naive form winds up: it overshoots and settles far more slowly.
    assert naive.iste > 3.0 * aw.iste
    assert abs(naive.final_error_rad) > 5 * abs(aw.final_error_rad)


def test_switching_controller_at_run_time_is_bumpless(shipped, model):
    """PID -> pole placement -> PID while holding a pose against a 5 N push: no jump in the command."""
    from pneubot_sim.plant import Plant, PlantConfig

    q0 = model.ik(model.home_xy)
    plant = Plant(PlantConfig(pot_noise_rad=0.0, pot_resolution_rad=0.0), model, seed=0)
    plant.reset(q0)
    servo = Servo(ServoConfig(**{**shipped.__dict__, 'controller': 'pid'}), model)
    servo.reset(q0, servo.holding_feedback(q0))
    outputs, switches = [], {400: 'pole_placement', 500: 'pid'}
    u_hold = plant.u_applied.copy()
    for k in range(600):
        s = plant.sample()
        if k in switches:
            servo.reconfigure(ServoConfig(**{**shipped.__dict__, 'controller': switches[k]}), s.q_meas)
        u = servo.update(s.q_meas, q0).output
        outputs.append(u.copy())
        plant.step_control(u_hold, np.array([0.0, 5.0, 0.0]))  # the controllers carry a load
        u_hold = u
    out = np.array(outputs)
    jumps = np.abs(np.diff(out, axis=0))
    at_switch = max(jumps[k - 1].max() for k in switches)
    print(f'largest command change at a switch {at_switch * 1e3:.3f} mV; elsewhere '
          f'{np.delete(jumps, [k - 1 for k in switches], axis=0).max() * 1e3:.3f} mV')
    assert np.abs(out[399]).max() > 5e-3  # the controllers were holding a real load at the switch
    # The new controller starts from the current output at the present error: the change at a
    # switch is below the usual sample-to-sample change (0.05 against 3.3 mV here).
    assert at_switch < 1e-3


def test_a_gain_change_with_a_holding_error_continues_from_the_last_output(shipped, model):
    """Bumpless at a non-zero error: new PID gains take over at the last output.

    A proportional-derivative joint3 (no integral) holds its pose against a 10 N push, so the
    error at the change is several mrad; re-initialising as if the error were zero would step the
    command by the new proportional gain times it (kp 0.45 -> 5 V/rad).
    """
    from pneubot_sim.plant import Plant, PlantConfig

    q0 = model.ik(model.home_xy)
    plant = Plant(PlantConfig(pot_noise_rad=0.0, pot_resolution_rad=0.0), model, seed=0)
    plant.reset(q0)
    pid = dict(shipped.pid)
    pid['joint3'] = PidGains(kp=0.45, ki=0.0, kd=0.0)
    cfg = ServoConfig(**{**shipped.__dict__, 'controller': 'pid', 'pid': pid, 'feedforward': False})
    servo = Servo(cfg, model)
    servo.reset(q0, servo.holding_feedback(q0))
    stiff = dict(pid)
    stiff['joint3'] = PidGains(kp=5.0, ki=0.0, kd=0.0)
    u_hold, outputs, errors, k_change = plant.u_applied.copy(), [], [], 300
    for k in range(301):
        s = plant.sample()
        if k == k_change:
            servo.reconfigure(ServoConfig(**{**cfg.__dict__, 'pid': stiff}), s.q_meas)
        step = servo.update(s.q_meas, q0)
        outputs.append(step.output.copy())
        errors.append(float(step.error[2]))
        plant.step_control(u_hold, np.array([10.0, 0.0, 0.0]))
        u_hold = step.output
    out = np.array(outputs)[:, 2]
    jump = abs(out[k_change] - out[k_change - 1])
    naive = (5.0 - 0.45) * abs(errors[k_change])
    print(f'error at the change {errors[k_change] * 1e3:.2f} mrad; command change there {jump * 1e3:.3f} mV '
          f'(a zero-error restart would step by {naive * 1e3:.1f} mV)')
    assert abs(errors[k_change]) > 2e-3                  # a real error to step on
    assert jump < 0.05 * naive


def test_a_new_velocity_filter_cutoff_takes_effect_at_once(shipped, model):
    """velocity_filter_hz changed at run time: the estimate continues, with the new low-pass."""
    q0 = model.ik(model.home_xy)
    cfg = ServoConfig(**{**shipped.__dict__, 'controller': 'pid', 'velocity_filter_hz': 10.0})
    fast, slow = Servo(cfg, model), Servo(cfg, model)
    for s in (fast, slow):
        s.reset(q0)
    ramp = lambda k: q0 + np.array([0.0, 0.0, 0.2 * 0.01 * k])  # noqa: E731 - 0.2 rad/s on joint3
    for k in range(1, 50):
        v_before = [s.update(ramp(k), q0).velocity_estimate[2] for s in (fast, slow)]
    slow.reconfigure(ServoConfig(**{**cfg.__dict__, 'velocity_filter_hz': 0.5}), ramp(49))
    # The ramp stops: the 10 Hz estimate falls by exp(-2 pi 10 dt) = 0.53 per sample, the 0.5 Hz one by 0.97.
    v_after = [s.update(ramp(49), q0).velocity_estimate[2] for s in (fast, slow)]
    print(f'before {v_before}, one sample after the ramp stops {v_after} rad/s')
    assert v_before[0] == pytest.approx(0.2, rel=1e-3) and v_before[1] == pytest.approx(0.2, rel=1e-3)
    assert v_after[0] == pytest.approx(0.2 * math.exp(-2 * math.pi * 10.0 * 0.01), rel=1e-6)
    assert v_after[1] == pytest.approx(0.2 * math.exp(-2 * math.pi * 0.5 * 0.01), rel=1e-3)
