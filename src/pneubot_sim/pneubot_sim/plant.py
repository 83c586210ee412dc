"""The simulated pneubot: rigid-body arm, pneumatic cylinders on linkages, valves, sensors.

No ROS here. The node ``sim_node`` and the batch API (:mod:`pneubot_sim.batch`)
drive it. Model, per joint j (all SI units):

* valves: target chamber pressures P1* = clip(P_eq + k_v u, P_atm, P_s),
  P2* = clip(P_eq - k_v u, P_atm, P_s); each chamber follows its target with a
  first-order lag ``valve_lag_s`` after a transport delay ``valve_delay_s``;
* cylinder (through-rod, area A): F = A (P1 - P2) - c_visc v_p -
  F_c tanh(v_p / v_eps), with piston velocity v_p = r(theta) theta';
* linkage: tau_j = r_j(theta_j) F_j - b_flow theta'_j with the torque arm of
  :class:`pneubot_description.model.Linkage` (larger for negative angles).
  b_flow models the pressure droop of a valve of limited flow capacity as the
  joint moves: it is what makes velocity follow force with a lag (an
  integrator plus a first-order lag, the structure the paper identified). It
  acts on the joint, not the piston: in piston space it would scale as r^2,
  the speed per volt as 1/r, and the paper's linearising element (which
  inverts the torque gain r) would over-correct instead of equalising the step
  responses as the paper reports;
* arm: M(q) q'' + C(q, q') q' + g(q) = tau + J^T f_ext + tau_limits, forward
  dynamics by pinocchio's ABA, integrated by semi-implicit (symplectic) Euler
  at ``physics_rate_hz``;
* sensors: potentiometers with Gaussian noise and quantisation; a three-axis
  force sensor with noise, bias and cross-talk from the moment at the sensor
  (the patient's force acts on a handle ``handle_offset_m`` from the sensor
  origin) into the force channels.

Example
-------
>>> plant = Plant(PlantConfig(), seed=1)             # doctest: +SKIP
>>> plant.step_control([0.0, 0.01, 0.0])             # one control period
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin
import yaml

from pneubot_description.model import JOINT_NAMES, RobotModel

__all__ = ['PlantConfig', 'Plant', 'SensorSample', 'SimConfigError', 'load_plant_config']


class SimConfigError(ValueError):
    """A simulator parameter out of range (the message names it, its unit and range)."""


def _per_joint(value, name):
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.size != 3:
        raise SimConfigError(f'{name}: expected one value or three (per joint), got {arr.size}')
    return arr


@dataclass
class PlantConfig:
    """Simulator parameters; every default is in config/sim.yaml with its unit."""

    control_rate_hz: float = 100.0
    physics_rate_hz: float = 1000.0
    valve_lag_s: float = 0.002
    valve_delay_s: float = 0.001
    flow_damping_nm_s_per_rad: list = field(default_factory=lambda: [12.75, 12.75, 7.27])
    viscous_n_s_per_m: list = field(default_factory=lambda: [20.0, 20.0, 20.0])
    coulomb_n: list = field(default_factory=lambda: [2.0, 2.0, 2.0])
    coulomb_v_eps_m_per_s: float = 0.002
    limit_stiffness_nm_per_rad: float = 2000.0
    limit_damping_nm_s_per_rad: float = 20.0
    pot_noise_rad: float = 0.0005
    pot_resolution_rad: float = 0.0002
    force_noise_n: float = 0.15
    force_bias_n: list = field(default_factory=lambda: [0.4, -0.3, 0.2])
    crosstalk: list = field(default_factory=lambda: [[0.0, 1.5, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    crosstalk_enabled: bool = True
    handle_offset_m: float = 0.08
    initial_q: list = field(default_factory=lambda: [0.0, 0.7380294, -1.9133967])

    def validate(self):
        def rng(name, lo, hi, unit, lo_open=False):
            v = getattr(self, name)
            ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
            if not ok:
                b = '(' if lo_open else '['
                raise SimConfigError(f'{name} = {v!r} {unit}: allowed {b}{lo}, {hi}]')
        rng('control_rate_hz', 1.0, 1000.0, 'Hz')
        rng('physics_rate_hz', 100.0, 20000.0, 'Hz')
        ratio = self.physics_rate_hz / self.control_rate_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise SimConfigError(
                f'physics_rate_hz = {self.physics_rate_hz} Hz must be a whole multiple of '
                f'control_rate_hz = {self.control_rate_hz} Hz')
        rng('valve_lag_s', 0.0, 0.1, 's')
        rng('valve_delay_s', 0.0, 0.1, 's')
        rng('coulomb_v_eps_m_per_s', 0.0, 1.0, 'm/s', lo_open=True)
        rng('limit_stiffness_nm_per_rad', 0.0, 1e5, 'N·m/rad')
        rng('limit_damping_nm_s_per_rad', 0.0, 1e4, 'N·m·s/rad')
        rng('pot_noise_rad', 0.0, 0.1, 'rad')
        rng('pot_resolution_rad', 0.0, 0.1, 'rad')
        rng('force_noise_n', 0.0, 20.0, 'N')
        rng('handle_offset_m', 0.0, 0.5, 'm')
        for name, unit in (('flow_damping_nm_s_per_rad', 'N·m·s/rad'), ('viscous_n_s_per_m', 'N·s/m'),
                           ('coulomb_n', 'N')):
            arr = _per_joint(getattr(self, name), name)
            if not np.all(np.isfinite(arr)) or np.any(arr < 0) or np.any(arr > 1e5):
                raise SimConfigError(f'{name} = {arr.tolist()} {unit}: each must be in [0, 1e5]')
        bias = np.asarray(self.force_bias_n, dtype=float)
        if bias.shape != (3,) or not np.all(np.isfinite(bias)) or np.any(np.abs(bias) > 50):
            raise SimConfigError(f'force_bias_n = {self.force_bias_n!r} N: three values in [-50, 50]')
        xt = np.asarray(self.crosstalk, dtype=float)
        if xt.shape not in ((2, 3), (3, 3)) or not np.all(np.isfinite(xt)) or np.any(np.abs(xt) > 50):
            raise SimConfigError(f'crosstalk: a 2x3 (or 3x3) matrix of N per N·m in [-50, 50], '
                                 f'got {self.crosstalk!r} (shape {xt.shape})')
        q0 = np.asarray(self.initial_q, dtype=float)
        if q0.shape != (3,) or not np.all(np.isfinite(q0)):
            raise SimConfigError(f'initial_q = {self.initial_q!r} rad: three finite angles')
        return self

    @property
    def substeps(self):
        return int(round(self.physics_rate_hz / self.control_rate_hz))


def load_plant_config(path, overrides=None):
    """PlantConfig from the ``plant:`` section of config/sim.yaml (unknown keys refused)."""
    with open(path, encoding='utf-8') as f:
        data = yaml.safe_load(f) or {}
    section = data.get('plant', data)
    section = dict(section)
    section.update(overrides or {})
    names = {f.name for f in fields(PlantConfig)}
    unknown = sorted(set(section) - names)
    if unknown:
        raise SimConfigError(f'{path}: unknown plant parameter {unknown[0]!r}; known: {", ".join(sorted(names))}')
    return PlantConfig(**section).validate()


@dataclass
class SensorSample:
    """What the robot's sensors report at one control instant."""

    t_s: float
    q_meas: np.ndarray          # rad, potentiometers (noisy, quantised)
    force_sensor: np.ndarray    # N, force in the ft_sensor frame (noise, bias, cross-talk)
    q_true: np.ndarray          # rad, ground truth
    qd_true: np.ndarray         # rad/s, ground truth
    p1: np.ndarray              # Pa, chamber pressures
    p2: np.ndarray


class Plant:
    """State and integration of the simulated robot (see the module docstring)."""

    def __init__(self, config: PlantConfig | None = None, model: RobotModel | None = None, seed=0):
        self.cfg = (config or PlantConfig()).validate()
        self.model = model or RobotModel.load()
        self.pin_model = self.model.model
        self.pin_data = self.pin_model.createData()
        self.rng = np.random.default_rng(seed)
        self.dt_physics = 1.0 / self.cfg.physics_rate_hz
        self.dt_control = 1.0 / self.cfg.control_rate_hz
        self.substeps = self.cfg.substeps
        lk = [self.model.linkages[j] for j in JOINT_NAMES]
        self._a = np.array([x.a_m for x in lk])
        self._b = np.array([x.b_m for x in lk])
        self._phi0 = np.array([x.phi0_rad for x in lk])
        self._area = np.array([self.model.areas_m2[j] for j in JOINT_NAMES])
        self._b_flow = _per_joint(self.cfg.flow_damping_nm_s_per_rad, 'flow_damping_nm_s_per_rad')
        self._c_visc = _per_joint(self.cfg.viscous_n_s_per_m, 'viscous_n_s_per_m')
        self._f_coulomb = _per_joint(self.cfg.coulomb_n, 'coulomb_n')
        v = self.model.valves
        self._kv, self._peq, self._ps, self._patm = (v.pressure_gain_pa_per_v, v.p_eq_pa,
                                                     v.p_supply_pa, v.p_atm_pa)
        self._lag_alpha = (1.0 - math.exp(-self.dt_physics / self.cfg.valve_lag_s)
                           if self.cfg.valve_lag_s > 0 else 1.0)
        self._delay_steps = int(round(self.cfg.valve_delay_s / self.dt_physics))
        xt = np.asarray(self.cfg.crosstalk, dtype=float)
        self._crosstalk = np.vstack([xt, np.zeros((1, 3))]) if xt.shape == (2, 3) else xt
        self._ft_frame = self.model.ft_frame
        self.actuators_enabled = True
        self.limits_enabled = True
        self.reset(self.cfg.initial_q)

    # ------------------------------------------------------------------ state
    def reset(self, q, qd=None):
        """Put the arm at rest at q (rad), chambers at the pressures that hold it there."""
        self.q = np.array(q, dtype=float)
        self.qd = np.zeros(3) if qd is None else np.array(qd, dtype=float)
        self.t = 0.0
        u0 = self.model.balance_voltage(self.q)
        self.p1 = np.clip(self._peq + self._kv * u0, self._patm, self._ps)
        self.p2 = np.clip(self._peq - self._kv * u0, self._patm, self._ps)
        self._u_queue = [u0.copy() for _ in range(self._delay_steps)]
        self.u_applied = u0.copy()
        self.f_ext_base = np.zeros(3)
        self.tau_act = np.zeros(3)
        self.qdd = np.zeros(3)

    def torque_arm(self, q):
        phi = q + self._phi0
        length = np.sqrt(self._a ** 2 + self._b ** 2 - 2.0 * self._a * self._b * np.cos(phi))
        return self._a * self._b * np.sin(phi) / length

    def end_point(self, q=None):
        """Ground-truth end-point (x, y) in the task frame (m)."""
        return self.model.fk_planar(*(self.q if q is None else q)[1:3])

    def end_point_velocity(self):
        """Ground-truth end-point velocity (x, y) in the task frame (m/s)."""
        return self.model.jacobian(self.q) @ self.qd[1:3]

    def energy(self):
        """Kinetic plus gravitational potential energy (J), for the conservation test."""
        m = self.model.mass_matrix(self.q)
        ke = 0.5 * self.qd @ m @ self.qd
        pe = pin.computePotentialEnergy(self.pin_model, self.pin_data, self.q)
        return float(ke + pe)

    # ------------------------------------------------------------------ stepping
    def _physics_step(self, u):
        h = self.dt_physics
        if self._delay_steps:
            self._u_queue.append(u)
            u_valve = self._u_queue.pop(0)
        else:
            u_valve = u
        q, qd = self.q, self.qd
        r = self.torque_arm(q)
        if self.actuators_enabled:
            dp = self._kv * u_valve
            p1t = np.clip(self._peq + dp, self._patm, self._ps)
            p2t = np.clip(self._peq - dp, self._patm, self._ps)
            self.p1 += self._lag_alpha * (p1t - self.p1)
            self.p2 += self._lag_alpha * (p2t - self.p2)
            vp = r * qd
            force = (self._area * (self.p1 - self.p2) - self._c_visc * vp
                     - self._f_coulomb * np.tanh(vp / self.cfg.coulomb_v_eps_m_per_s))
            tau = r * force - self._b_flow * qd
        else:
            tau = np.zeros(3)
        self.tau_act = tau
        tau_total = tau.copy()
        if self.limits_enabled:
            lo, hi = self.model.lower, self.model.upper
            below, above = q < lo, q > hi
            if below.any() or above.any():
                k, c = self.cfg.limit_stiffness_nm_per_rad, self.cfg.limit_damping_nm_s_per_rad
                tau_total += np.where(below, k * (lo - q) - c * np.minimum(qd, 0.0), 0.0)
                tau_total += np.where(above, k * (hi - q) - c * np.maximum(qd, 0.0), 0.0)
        if self.f_ext_base.any():
            jac = pin.computeFrameJacobian(self.pin_model, self.pin_data, q, self._ft_frame,
                                           pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            tau_total += jac[:3, :].T @ self.f_ext_base
        qdd = pin.aba(self.pin_model, self.pin_data, q, qd, tau_total)
        self.qdd = np.asarray(qdd)
        # Semi-implicit Euler: velocity first, then position with the new velocity.
        self.qd = qd + h * self.qdd
        self.q = q + h * self.qd
        self.t += h

    def step_control(self, u, f_ext_task=None):
        """Advance one control period with control voltages u (V) held, and a patient force.

        ``f_ext_task``: force (N) the patient applies at the end-point, in the task
        frame (x up, y reach, z lateral), held over the period.
        """
        u = np.asarray(u, dtype=float)
        self.u_applied = u.copy()
        if f_ext_task is None:
            self.f_ext_base = np.zeros(3)
        else:
            self.f_ext_base = self.model.rotation_base_task(self.q) @ np.asarray(f_ext_task, dtype=float)
        for _ in range(self.substeps):
            self._physics_step(u)

    # ------------------------------------------------------------------ sensors
    def sample(self):
        """Read the sensors now: noisy, quantised potentiometers and the force sensor."""
        cfg = self.cfg
        q_meas = self.q + self.rng.normal(0.0, cfg.pot_noise_rad, 3) if cfg.pot_noise_rad > 0 else self.q.copy()
        if cfg.pot_resolution_rad > 0:
            q_meas = np.round(q_meas / cfg.pot_resolution_rad) * cfg.pot_resolution_rad
        o_task, o_ft = self.model.fk_frames(self.q)
        f_sensor = o_ft.rotation.T @ self.f_ext_base
        if cfg.crosstalk_enabled and self.f_ext_base.any():
            # Moment at the sensor from a force applied on the handle, offset along sensor z.
            moment = np.cross([0.0, 0.0, cfg.handle_offset_m], f_sensor)
            f_sensor = f_sensor + self._crosstalk @ moment
        f_meas = f_sensor + np.asarray(cfg.force_bias_n, dtype=float)
        if cfg.force_noise_n > 0:
            f_meas = f_meas + self.rng.normal(0.0, cfg.force_noise_n, 3)
        return SensorSample(self.t, q_meas, f_meas, self.q.copy(), self.qd.copy(),
                            self.p1.copy(), self.p2.copy())
