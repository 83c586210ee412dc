"""Experiments on the simulated joint, ROS-free: identification and step responses.

These drive :mod:`pneubot_sim` through its batch API with the algorithms of
:mod:`pneubot_control`; ``./pneubot identify``, ``./pneubot tune`` and the bench run them.

* :func:`identify_joint` excites one joint in closed loop around a weak PI,
  as the paper did, with a PRBS added to the linearised input u_des, and fits
  the ARX model of the paper's structure (na = 2, nb = 1, delay 2) by least
  squares to (u_des, theta).
* :func:`step_response` runs one joint's step with the servo of
  :mod:`pneubot_control.servo` and returns the time series and figures
  (overshoot and rise time of :mod:`pneubot_control.step_metrics`, ISTE, share of
  saturated samples).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pneubot_control.servo import Servo, ServoConfig
from pneubot_control.step_metrics import overshoot_pct, rise_time
from pneubot_control.sysid import fit_arx, prbs
from pneubot_control.tune import iste

__all__ = ['IdentifyResult', 'identify_joint', 'step_response', 'StepResult']


@dataclass
class IdentifyResult:
    model: object           # pneubot_control.sysid.ArxModel
    t: np.ndarray
    u_des: np.ndarray       # V, the linearised input that was fitted
    theta: np.ndarray       # rad, measured angle of the joint
    predicted: np.ndarray   # rad, one-step prediction of the model
    joint: str


def _plant(seed, q0, plant_overrides=None):
    from pneubot_sim.plant import Plant, PlantConfig, load_plant_config
    from pneubot_description.paths import resource_path
    try:
        cfg = load_plant_config(resource_path('config', 'sim.yaml'), plant_overrides)
    except FileNotFoundError:
        cfg = PlantConfig(**(plant_overrides or {}))
    plant = Plant(cfg, seed=seed)
    plant.reset(q0)
    return plant


def _identify(plant, joint, amplitude_v, duration_s, seed, na, nb, delay, linearise, min_hold=3):
    from pneubot_sim.batch import run_scenario
    model = plant.model
    j = model.joint_names.index(joint)
    q0 = plant.q.copy()
    dt = plant.dt_control
    n = int(round(duration_s / dt))
    excitation = prbs(n, amplitude_v, seed, min_hold=min_hold)
    gains = [model.linkages[name].gain for name in model.joint_names]
    kp = np.array([0.5, 1.0, 0.5])
    ki = np.array([0.3, 0.5, 0.3])
    state = {'i': np.zeros(3), 'k': 0, 'u_des': np.zeros(n)}

    def controller(t, s):
        y = s.q_meas
        e = q0 - y
        state['i'] += e * dt
        u_des = kp * e + ki * state['i']
        k = state['k']
        u_des[j] += excitation[k]
        bal = model.balance_voltage(y)
        g = np.array([float(gains[i](y[i])) if linearise else 1.0 for i in range(3)])
        u_act = u_des / g + bal
        state['u_des'][k] = u_act[j] * g[j]
        state['k'] = k + 1
        return np.clip(u_act, -model.valves.u_limit_v, model.valves.u_limit_v)

    out = run_scenario(plant, controller, duration_s)
    u = state['u_des']
    y = out['q_meas'][:, j]
    arx = fit_arx(u, y, na, nb, delay, dt_s=dt)
    pred = np.full_like(y, np.nan)
    p = arx.predict(u, y)
    pred[len(y) - len(p):] = p
    return IdentifyResult(arx, out['t'], u, y, pred, joint)


def identify_joint(joint='joint3', amplitude_v=0.04, duration_s=20.0, seed=0, na=2, nb=1,
                   delay=2, pose=None, plant_overrides=None, plant=None, linearise=True, min_hold=3):
    """Excite ``joint`` of the sim with a PRBS (V) and fit an ARX model (see module docstring).

    ``min_hold``: the PRBS's shortest level, in samples (1: white up to the Nyquist rate, for a
    model that fast closed-loop poles are designed on; 3, the default: the paper-form fit).

    ``pose``: joint angles (rad) to identify about; default the home pose with
    the joint at its linkage reference angle. Returns :class:`IdentifyResult`.
    """
    if plant is None:
        from pneubot_description.model import RobotModel
        model = RobotModel.load()
        q0 = model.ik(model.home_xy) if pose is None else np.asarray(pose, dtype=float)
        if pose is None:
            q0[model.joint_names.index(joint)] = model.linkages[joint].ref_rad
        plant = _plant(seed, q0, plant_overrides)
    return _identify(plant, joint, amplitude_v, duration_s, seed, na, nb, delay, linearise, min_hold)


@dataclass
class StepResult:
    t: np.ndarray
    demand: np.ndarray
    theta: np.ndarray        # rad, ground truth of the stepped joint
    u: np.ndarray            # V, valve command of the stepped joint
    overshoot_pct: float
    rise_time_s: float
    iste: float
    saturated_share: float
    final_error_rad: float


def step_response(config: ServoConfig, joint='joint3', step_rad=0.2, about_rad=None, duration_s=2.0,
                  t_step_s=0.3, seed=0, plant_overrides=None, model=None):
    """One joint's step with the servo of ``config``; the other joints hold their pose."""
    from pneubot_description.model import RobotModel
    from pneubot_sim.batch import run_scenario
    model = model or RobotModel.load()
    j = model.joint_names.index(joint)
    q0 = model.ik(model.home_xy)
    q0[j] = model.linkages[joint].ref_rad if about_rad is None else about_rad
    plant = _plant(seed, q0, plant_overrides)
    servo = Servo(replace(config), model)
    servo.reset(q0, servo.holding_feedback(q0))
    target = q0.copy()
    target[j] += step_rad

    def controller(t, s):
        return servo.update(s.q_meas, target if t >= t_step_s else q0).output

    out = run_scenario(plant, controller, duration_s)
    t = out['t']
    theta = out['q_true'][:, j]
    demand = np.where(t >= t_step_s, target[j], q0[j])
    after = t >= t_step_s
    y = (theta[after] - q0[j]) / step_rad
    lim = model.valves.u_limit_v
    return StepResult(t, demand, theta, out['u'][:, j], overshoot_pct(y, 0.0, 1.0),
                      rise_time(t[after], theta[after], q0[j], target[j]),
                      iste(t[after] - t_step_s, demand[after], theta[after]),
                      float(np.mean(np.abs(out['u'][after, j]) >= lim * 0.999)),
                      float(target[j] - theta[-1]))
