"""Inverse-dynamics feed-forward on the batch simulator: tracking with and without it."""
import math

import numpy as np
import pytest
import yaml

from pneubot_control.pid import PidGains
from pneubot_control.servo import Servo, ServoConfig
from pneubot_description.model import RobotModel
from pneubot_description.paths import resource_path


@pytest.fixture(scope='module')
def model():
    return RobotModel.load()


AMPLITUDE_RAD = np.array([0.0, 0.15, 0.2])
FREQUENCY_HZ = np.array([0.0, 0.4, 0.5])


def _trajectory(q0, t):
    """Sinusoids on joint2 and joint3, faded in over the first second (smooth from rest)."""
    w = 2.0 * math.pi * FREQUENCY_HZ
    s, ds, fade = (t, 1.0, True) if t < 1.0 else (1.0, 0.0, False)
    q = q0 + AMPLITUDE_RAD * np.sin(w * t) * s
    qd = AMPLITUDE_RAD * (w * np.cos(w * t) * s + np.sin(w * t) * ds)
    qdd = AMPLITUDE_RAD * (-w ** 2 * np.sin(w * t) * s + (2.0 * w * np.cos(w * t) if fade else 0.0))
    return q, qd, qdd


def _track(model, cfg, plant_cfg, duration_s=6.0):
    from pneubot_sim.batch import run_scenario
    from pneubot_sim.plant import Plant
    q0 = model.ik(model.home_xy)
    plant = Plant(plant_cfg, model, seed=0)
    plant.reset(q0)
    servo = Servo(cfg, model)
    servo.reset(q0, servo.holding_feedback(q0))

    def controller(t, s):
        q, qd, qdd = _trajectory(q0, t)
        return servo.update(s.q_meas, q, None, qd, qdd).output

    out = run_scenario(plant, controller, duration_s)
    desired = np.array([_trajectory(q0, t)[0] for t in out['t']])
    err = (out['q_true'] - desired)[out['t'] >= 2.0]
    return np.sqrt(np.mean(err ** 2, axis=0)), float(np.mean(np.abs(out['u']) >= 0.1199))


def test_feedforward_cuts_the_tracking_error_on_a_matching_noise_free_plant(model):
    """PID (config/servo.yaml gains), joint2 0.15 rad at 0.4 Hz and joint3 0.2 rad at 0.5 Hz.

    The simulator's joint damping (the valves' flow droop, config/sim.yaml) is the model's
    largest velocity term; the rigid-body inverse dynamics alone is a small part of the torque.
    """
    from pneubot_sim.plant import PlantConfig
    with open(resource_path('config', 'servo.yaml'), encoding='utf-8') as f:
        p = yaml.safe_load(f)['pneubot_servo']['ros__parameters']
    pid = {j: PidGains(**p['pid'][j]) for j in model.joint_names}
    plant_cfg = PlantConfig(pot_noise_rad=0.0, pot_resolution_rad=0.0, force_noise_n=0.0)
    damping = tuple(plant_cfg.flow_damping_nm_s_per_rad)
    rms = {}
    for label, kw in (('feedback only', {}),
                      ('rigid body', dict(dynamics_feedforward=True)),
                      ('rigid body + damping', dict(dynamics_feedforward=True,
                                                    dynamics_damping_nm_s_per_rad=damping))):
        rms[label], sat = _track(model, ServoConfig(controller='pid', pid=pid, **kw), plant_cfg)
        assert sat == 0.0
    print('tracking RMS error joint2 / joint3 (mrad): ' + '; '.join(
        f'{k} {v[1] * 1e3:.2f} / {v[2] * 1e3:.2f}' for k, v in rms.items()))
    fb, rb, full = rms['feedback only'], rms['rigid body'], rms['rigid body + damping']
    assert fb[2] > 0.02                       # a real tracking error to remove
    # joint3 (kd = 0): the matching feed-forward leaves a twentieth of the error.
    assert full[2] < 0.1 * fb[2]
    # joint2: a third; its PID's derivative acts on the measured angle and damps the motion.
    assert full[1] < 0.45 * fb[1]
    # The rigid-body part alone changes little: the inertia torques are small here.
    assert np.all(rb[1:] < 1.05 * fb[1:])


def test_inverse_dynamics_leaves_little_tracking_error_on_the_noise_free_matched_robot(model, tmp_path):
    """Experiment 4's trajectory (one extend-and-retract cycle) on the simulator without sensor noise, the
    plant the robot model describes: with the inverse-dynamics feed-forward (the identified models' damping)
    the integral pole placement (T = S) leaves a worst end-point error of 0.21 mm where it had 4.32 mm
    without, and the PID 0.76 mm where it had 4.41: what is left is what the rigid-body model and a viscous
    damping do not hold, the valves' lag and the pressure dynamics."""
    from pneubot_bench.context import Bench
    from pneubot_bench.loops import TrackingLoop, extend_retract
    from pneubot_bench.paper_experiments import MOTION_CONTROLLERS, TASK_CONTROLLERS, model_damping
    from pneubot_sim.batch import run_scenario
    bench = Bench(quick=True, out=str(tmp_path), seed=0)
    traj, ref_fn = extend_retract(bench, 1, 0.5)
    quiet = {'pot_noise_rad': 0.0, 'pot_resolution_rad': 0.0, 'force_noise_n': 0.0}
    integral = [n for n in MOTION_CONTROLLERS if 'integral' in n][0]
    runs = {'PID': TASK_CONTROLLERS['PID'], 'PID ff': MOTION_CONTROLLERS['PID + inverse dynamics'],
            'integral': {k: v for k, v in MOTION_CONTROLLERS[integral].items() if k != 'dynamics_feedforward'},
            'integral ff': dict(MOTION_CONTROLLERS[integral], dynamics_damping_nm_s_per_rad=model_damping(bench))}
    runs['PID ff'] = dict(runs['PID ff'], dynamics_damping_nm_s_per_rad=model_damping(bench))
    worst = {}
    for name, over in runs.items():
        loop = TrackingLoop(model, bench.servo_config(**over), ref_fn)
        out = run_scenario(bench.plant(quiet), loop, 0.5 + traj.duration_s)
        err = np.linalg.norm(out['endpoint'] - np.array(loop.log_ref), axis=1)[out['t'] >= 0.5]
        worst[name] = 1e3 * float(err.max())
    print({k: round(v, 3) for k, v in worst.items()})
    assert worst['integral'] > 4.0 and worst['PID'] > 4.0
    assert worst['integral ff'] < 0.3 and worst['integral ff'] < worst['integral'] / 15
    assert worst['PID ff'] < 1.0
