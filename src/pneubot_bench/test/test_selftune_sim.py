"""Self-tuning against the simulator (batch API): joint3's valve gain falls by 30 % mid-run.

The servo is config/servo.yaml's pole placement (0.5 +- 0.1j, second-order H at 6 Hz) on the
shipped joint3 model, with the simulator's potentiometer noise and quantisation. The demand is
a square wave of +-20 mrad about the home pose, period 1 s (steps excite the loop; a smooth
demand does not, see selftune.py). At 6 s the joint3 command reaching the valves is scaled by
0.7: with P = P_eq +- k_v u, that is exactly a 30 % lower valve gain k_v (a supply-pressure
drop), pressure limits included. Also with the integral design of bench experiment 11 (integral
action, the auxiliary pole 0.95): fixed 10.47 -> 11.96 mrad (+14 %), adaptive 10.50 -> 10.68 (+1.6 %).
"""
import numpy as np
import pytest
import yaml

from pneubot_control.pid import PidGains
from pneubot_control.selftune import AdaptiveRst, SelfTuneConfig
from pneubot_control.servo import RstSpec, Servo, ServoConfig
from pneubot_description.model import RobotModel
from pneubot_description.paths import resource_path

DURATION_S, CHANGE_S, GAIN = 16.0, 6.0, 0.7
NOMINAL, AFTER = (2.0, 6.0), (10.0, 16.0)
AMPLITUDE_RAD, PERIOD_S = 0.02, 1.0


@pytest.fixture(scope='module')
def model():
    return RobotModel.load()


def _config(adaptive, integral_design=False):
    with open(resource_path('config', 'servo.yaml'), encoding='utf-8') as f:
        p = yaml.safe_load(f)['pneubot_servo']['ros__parameters']
    pp = p['pole_placement']
    rst = {j: RstSpec(tuple(pp[j]['a']), tuple(pp[j]['b']), pp[j]['delay'],
                      adaptive=adaptive and j == 'joint3') for j in ('joint1', 'joint2', 'joint3')}
    pid = {j: PidGains(**p['pid'][j]) for j in ('joint1', 'joint2', 'joint3')}
    extra = dict(integral=True, auxiliary_poles=(0.95,)) if integral_design else dict(integral=pp['integral'])
    return ServoConfig(controller='pole_placement', pid=pid, rst=rst, pole_re=pp['pole_re'],
                       pole_im=pp['pole_im'], **extra,
                       demand_filter_hz=p['demand_filter_hz'],
                       demand_filter_order=p['demand_filter_order'], selftune=SelfTuneConfig())


def _run(model, adaptive, integral_design=False):
    from pneubot_sim.plant import Plant, load_plant_config
    plant = Plant(load_plant_config(resource_path('config', 'sim.yaml')), model, seed=0)
    q0 = model.ik(model.home_xy)
    plant.reset(q0)
    servo = Servo(_config(adaptive, integral_design), model)
    servo.reset(q0, servo.holding_feedback(q0))
    n = int(round(DURATION_S / plant.dt_control))
    t, err, gain_est = np.zeros(n), np.zeros(n), np.full(n, np.nan)
    u_hold = plant.u_applied.copy()
    ctl = servo._controllers[2]
    for k in range(n):
        s = plant.sample()
        demand = q0.copy()
        demand[2] += AMPLITUDE_RAD if int(s.t_s / (PERIOD_S / 2)) % 2 else -AMPLITUDE_RAD
        step = servo.update(s.q_meas, demand)
        t[k], err[k] = s.t_s, demand[2] - s.q_true[2]
        if adaptive:
            gain_est[k] = float(np.sum(ctl.design.b))
        scale = np.array([1.0, 1.0, GAIN if s.t_s >= CHANGE_S else 1.0])
        plant.step_control(u_hold * scale)
        u_hold = step.output
    window = {name: float(np.sqrt(np.mean(err[(t >= lo) & (t < hi)] ** 2)))
              for name, (lo, hi) in (('nominal', NOMINAL), ('after', AFTER))}
    return window, t, gain_est, ctl


@pytest.mark.parametrize('integral_design', [False, True])
def test_self_tuning_restores_the_tracking_after_a_valve_gain_drop(model, integral_design):
    fixed, _, _, _ = _run(model, adaptive=False, integral_design=integral_design)
    adapt, t, gain_est, ctl = _run(model, adaptive=True, integral_design=integral_design)
    assert isinstance(ctl, AdaptiveRst)
    before = float(np.nanmean(gain_est[(t >= NOMINAL[0]) & (t < NOMINAL[1])]))
    after = float(np.nanmean(gain_est[(t >= AFTER[0]) & (t < AFTER[1])]))
    print(f'joint3 tracking RMS error (mrad), {NOMINAL[0]:g}-{NOMINAL[1]:g} s / {AFTER[0]:g}-{AFTER[1]:g} s: '
          f'fixed {fixed["nominal"] * 1e3:.2f} / {fixed["after"] * 1e3:.2f} '
          f'({100 * (fixed["after"] / fixed["nominal"] - 1):+.1f} %), adaptive '
          f'{adapt["nominal"] * 1e3:.2f} / {adapt["after"] * 1e3:.2f} '
          f'({100 * (adapt["after"] / adapt["nominal"] - 1):+.1f} %); identified B(1) '
          f'{before:.4f} -> {after:.4f} rad/V ({100 * (after / before - 1):+.1f} %, valve gain -30 %); '
          f'{ctl.redesigns} redesigns, refusals {dict(ctl.refusals)}')
    # Before the change both track alike; after it the fixed design's error stays up, the
    # adaptive one's returns to its nominal figure.
    assert adapt['nominal'] == pytest.approx(fixed['nominal'], rel=0.05)
    assert fixed['after'] > 1.08 * fixed['nominal']
    assert adapt['after'] < 1.05 * adapt['nominal']
    assert adapt['after'] < fixed['after'] - 0.5 * (fixed['after'] - fixed['nominal'])
    assert after / before < 0.85                   # the estimate saw the gain fall
