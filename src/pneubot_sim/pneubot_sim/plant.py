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
  at ``physics_rate_hz``. The substep evaluates the per-joint equations on
  Python floats (on 3-element arrays numpy's call overhead outweighs the
  arithmetic); test/test_plant_speed.py holds the array form and checks that
  both give the same results to rounding;
* mismatch (docs/method.md, "A plant that differs from its model"): the plant integrates its own
  copy of the robot model's inertial parameters, each moving body's (a link with its counterweight
  and what is fixed to it, as pinocchio lumps them) scaled by ``link_mass_scale``, plus the
  patient's arm resting on the handle, a point mass ``arm_mass_kg * arm_mass_scale`` at the
  ft_sensor origin; the seal friction is scaled by ``friction_scale``, the valves' pressure gain
  by ``valve_gain_scale``, the transport delay lengthened by ``extra_delay_samples`` control
  periods and the potentiometer noise scaled by ``pot_noise_scale``. The controllers keep the
  nominal model (:class:`pneubot_description.model.RobotModel`); every default is the nominal
  plant;
* sensors: potentiometers with Gaussian noise and quantisation; a three-axis
  force sensor with noise, bias and cross-talk from the moment at the sensor
  into the force channels, reading r = f + X m + b (:meth:`Plant.sensor_model`)
  with f and m the force and moment at the sensor origin (ft_sensor frame) of
  every load beyond the gauges: the patient's push at the grip,
  ``handle_offset_m`` up the sensor's z axis; the handle's own weight, a mass
  ``handle_mass_kg`` at ``handle_com_m``, read in every pose (its mass is part
  of the URDF's ft_sensor body, so the dynamics do not change with it); and
  calibration loads at known points (:meth:`Plant.set_calibration_loads`: a
  weight hung on a jig, or a known push, on an arm held still; they act on the
  reading only). With ``crosstalk_enabled`` false, X = 0.

Example
-------
>>> plant = Plant(PlantConfig(), seed=1)             # doctest: +SKIP
>>> plant.step_control([0.0, 0.01, 0.0])             # one control period
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields

import numpy as np
import pinocchio as pin
import yaml

from pneubot_common.errors import ConfigError
from pneubot_common.force_model import GRAVITY_WORLD
from pneubot_description.model import JOINT_NAMES, RobotModel

__all__ = ['PlantConfig', 'Plant', 'SensorSample', 'SimConfigError', 'load_plant_config']


class SimConfigError(ConfigError):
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
    handle_mass_kg: float = 0.0
    handle_com_m: list = field(default_factory=lambda: [0.0, 0.0, 0.05])
    initial_q: list = field(default_factory=lambda: [0.0, 0.7380294, -1.9133967])
    # A plant that differs from the controllers' model (module docstring); defaults: the nominal plant.
    link_mass_scale: list = field(default_factory=lambda: [1.0, 1.0, 1.0])
    arm_mass_kg: float = 0.0
    arm_mass_scale: float = 1.0
    friction_scale: float = 1.0
    valve_gain_scale: float = 1.0
    extra_delay_samples: int = 0
    pot_noise_scale: float = 1.0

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
        rng('handle_mass_kg', 0.0, 5.0, 'kg')
        com = np.asarray(self.handle_com_m, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)) or np.any(np.abs(com) > 0.5):
            raise SimConfigError(f'handle_com_m = {self.handle_com_m!r} m: three values in [-0.5, 0.5] '
                                 '(ft_sensor frame)')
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
        scale = _per_joint(self.link_mass_scale, 'link_mass_scale')
        if not np.all(np.isfinite(scale)) or np.any(scale < 0.5) or np.any(scale > 2.0):
            raise SimConfigError(f'link_mass_scale = {scale.tolist()} (times the model\'s inertia): '
                                 f'each must be in [0.5, 2]')
        rng('arm_mass_kg', 0.0, 10.0, 'kg')
        rng('arm_mass_scale', 0.0, 3.0, '(times arm_mass_kg)')
        rng('friction_scale', 0.0, 10.0, '(times viscous_n_s_per_m and coulomb_n)')
        rng('valve_gain_scale', 0.1, 3.0, '(times the valves\' pressure_gain_pa_per_v)')
        rng('pot_noise_scale', 0.0, 10.0, '(times pot_noise_rad)')
        n = self.extra_delay_samples
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= 10:
            raise SimConfigError(f'extra_delay_samples = {n!r} control periods: allowed a whole number in [0, 10]')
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


def _plant_model(model, cfg):
    """The plant's own pinocchio model: a copy of ``model``'s, its inertias scaled, the patient's arm added.

    Body j (joint j's link, with its counterweight and the parts fixed to it, as pinocchio lumps
    them) has its mass and rotational inertia multiplied by ``link_mass_scale[j]``, its centre of
    mass unchanged, so its gravity torque and its inertia scale by the same factor. The patient's
    arm is a point mass at the ft_sensor origin (the handle), part of joint3's body. The controllers'
    model is left as it is.
    """
    own = pin.Model(model.model)
    scale = _per_joint(cfg.link_mass_scale, 'link_mass_scale')
    for j, s in enumerate(scale.tolist(), start=1):
        body = own.inertias[j]
        own.inertias[j] = pin.Inertia(body.mass * s, body.lever.copy(), body.inertia * s)
    arm_kg = cfg.arm_mass_kg * cfg.arm_mass_scale
    if arm_kg > 0.0:
        frame = own.frames[model.ft_frame]
        jid = frame.parentJoint
        own.inertias[jid] = own.inertias[jid] + frame.placement.act(
            pin.Inertia(arm_kg, np.zeros(3), np.zeros((3, 3))))
    return own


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
        self.pin_model = _plant_model(self.model, self.cfg)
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
        self._c_visc = _per_joint(self.cfg.viscous_n_s_per_m, 'viscous_n_s_per_m') * self.cfg.friction_scale
        self._f_coulomb = _per_joint(self.cfg.coulomb_n, 'coulomb_n') * self.cfg.friction_scale
        v = self.model.valves
        self._kv, self._peq, self._ps, self._patm = (v.pressure_gain_pa_per_v * self.cfg.valve_gain_scale,
                                                     v.p_eq_pa, v.p_supply_pa, v.p_atm_pa)
        self._lag_alpha = (1.0 - math.exp(-self.dt_physics / self.cfg.valve_lag_s)
                           if self.cfg.valve_lag_s > 0 else 1.0)
        self._delay_steps = (int(round(self.cfg.valve_delay_s / self.dt_physics))
                             + int(self.cfg.extra_delay_samples) * self.substeps)
        xt = np.asarray(self.cfg.crosstalk, dtype=float)
        self._crosstalk = np.vstack([xt, np.zeros((1, 3))]) if xt.shape == (2, 3) else xt
        self._force_bias = np.asarray(self.cfg.force_bias_n, dtype=float)
        self._handle_com = np.asarray(self.cfg.handle_com_m, dtype=float)
        self._calibration_loads = None      # (forces N base_link (k, 3), points m ft_sensor (k, 3))
        self._ft_frame = self.model.ft_frame
        # The physics substep works on Python floats, joint by joint: on 3-element arrays each
        # numpy call costs more than the arithmetic it does, and a control period runs ten
        # substeps. Per joint, the constants of the substep's equations (same rounding as the
        # array form: a^2 + b^2 and 2ab are formed as there):
        self._joint_consts = tuple(zip(
            self._phi0.tolist(), (self._a * self._a + self._b * self._b).tolist(),
            (2.0 * self._a * self._b).tolist(), (self._a * self._b).tolist(), self._area.tolist(),
            self._c_visc.tolist(), self._f_coulomb.tolist(), self._b_flow.tolist(),
            self.model.lower.tolist(), self.model.upper.tolist()))
        # pinocchio's ABA takes numpy vectors: these three are refilled in place every substep
        # rather than built anew.
        self._q_pin, self._qd_pin, self._tau_pin = np.zeros(3), np.zeros(3), np.zeros(3)
        self.actuators_enabled = True
        self.limits_enabled = True
        self.reset(self.cfg.initial_q)

    # ------------------------------------------------------------------ state
    def reset(self, q, qd=None):
        """Put the arm at rest at q (rad), chambers at the pressures that hold it there."""
        self.q = np.array(q, dtype=float)
        self.qd = np.zeros(3) if qd is None else np.array(qd, dtype=float)
        self.t = 0.0
        u0 = self.balance_voltage(self.q)
        self.p1 = np.clip(self._peq + self._kv * u0, self._patm, self._ps)
        self.p2 = np.clip(self._peq - self._kv * u0, self._patm, self._ps)
        # Valve commands in flight (the transport delay), oldest first, one per physics step.
        self._u_queue = deque([tuple(u0.tolist())] * self._delay_steps)
        self.u_applied = u0.copy()
        self.f_ext_base = np.zeros(3)
        self.tau_act = np.zeros(3)
        self.qdd = np.zeros(3)

    def gravity(self, q):
        """The plant's own gravity torque per joint at pose q (N·m): its masses, not the model's."""
        return np.array(pin.computeGeneralizedGravity(self.pin_model, self.pin_data, np.asarray(q, dtype=float)))

    def mass_matrix(self, q):
        """The plant's own joint-space mass matrix M(q) (kg·m^2)."""
        m = pin.crba(self.pin_model, self.pin_data, np.asarray(q, dtype=float))
        return np.triu(m) + np.triu(m, 1).T

    def balance_voltage(self, q):
        """Per-joint voltage (V) whose steady chamber pressures hold the plant's own gravity at q (unclamped)."""
        q = np.asarray(q, dtype=float)
        return self.gravity(q) / (self.torque_arm(q) * self._area * 2.0 * self._kv)

    def torque_arm(self, q):
        """Torque arm r(q) (m) of each joint's cylinder linkage, as an array (the substep inlines it)."""
        phi = q + self._phi0
        length = np.sqrt(self._a ** 2 + self._b ** 2 - 2.0 * self._a * self._b * np.cos(phi))
        return self._a * self._b * np.sin(phi) / length

    def end_point(self, q=None):
        """Ground-truth end-point (x, y) in the task frame (m)."""
        q2, q3 = (self.q if q is None else np.asarray(q, dtype=float))[1:3].tolist()
        return self.model.fk_planar(q2, q3)

    def end_point_velocity(self):
        """Ground-truth end-point velocity (x, y) in the task frame (m/s)."""
        return self.model.jacobian(self.q).dot(self.qd[1:3])

    def energy(self):
        """Kinetic plus gravitational potential energy (J), for the conservation test."""
        m = self.mass_matrix(self.q)
        ke = 0.5 * self.qd @ m @ self.qd
        pe = pin.computePotentialEnergy(self.pin_model, self.pin_data, self.q)
        return float(ke + pe)

    # ------------------------------------------------------------------ stepping
    def _physics_step(self, u, q, qd, p1, p2, push_tau):
        """One physics step of h = 1 / physics_rate_hz; updates the lists q, qd, p1, p2 in place.

        ``u``: control voltages (V) entering the valve delay line; ``q`` (rad), ``qd``
        (rad/s), ``p1``, ``p2`` (Pa): the state as three floats each; ``push_tau``: the
        joint torques J^T f_ext (N·m) of the patient's force, or None. Per joint j
        (the module docstring has the model)::

            r   = a b sin(phi) / sqrt(a^2 + b^2 - 2 a b cos(phi)),  phi = q + phi0   (m)
            Pi  += alpha (clip(P_eq +/- k_v u, P_atm, P_s) - Pi)                    (Pa)
            v_p = r q'                                                               (m/s)
            F   = A (P1 - P2) - c_visc v_p - F_c tanh(v_p / v_eps)                   (N)
            tau = r F - b_flow q'                                                    (N·m)

        plus, beyond a joint limit, the end stop k (lim - q) - c q' (q' into the stop
        only), then q'' from pinocchio's ABA and semi-implicit Euler. Returns the
        actuator torques (N·m, list) and q'' (rad/s^2, the array ABA returned).
        """
        queue = self._u_queue
        if self._delay_steps:
            queue.append(u)
            u = queue.popleft()
        kv, peq, patm, ps, alpha = self._kv, self._peq, self._patm, self._ps, self._lag_alpha
        v_eps = self.cfg.coulomb_v_eps_m_per_s
        k_lim, c_lim = self.cfg.limit_stiffness_nm_per_rad, self.cfg.limit_damping_nm_s_per_rad
        actuated, limits = self.actuators_enabled, self.limits_enabled
        q_pin, qd_pin, tau_pin = self._q_pin, self._qd_pin, self._tau_pin   # equal to q, qd on entry
        tau_act = [0.0, 0.0, 0.0]
        for j, (phi0, a2b2, two_ab, ab, area, c_visc, f_c, b_flow, lo, hi) in enumerate(self._joint_consts):
            qj, qdj = q[j], qd[j]
            tau = 0.0
            if actuated:
                phi = qj + phi0
                r = ab * math.sin(phi) / math.sqrt(a2b2 - two_ab * math.cos(phi))   # m, torque arm
                dp = kv * u[j]                                                      # Pa
                p1t, p2t = peq + dp, peq - dp
                p1t = patm if p1t < patm else (ps if p1t > ps else p1t)
                p2t = patm if p2t < patm else (ps if p2t > ps else p2t)
                p1j = p1[j] = p1[j] + alpha * (p1t - p1[j])
                p2j = p2[j] = p2[j] + alpha * (p2t - p2[j])
                vp = r * qdj                                                        # m/s
                force = area * (p1j - p2j) - c_visc * vp - f_c * math.tanh(vp / v_eps)   # N
                tau = r * force - b_flow * qdj                                      # N·m
            tau_act[j] = tau
            if limits:
                if qj < lo:
                    tau += k_lim * (lo - qj) - c_lim * min(qdj, 0.0)
                elif qj > hi:
                    tau += k_lim * (hi - qj) - c_lim * max(qdj, 0.0)
            if push_tau is not None:
                tau += push_tau[j]
            tau_pin[j] = tau
        qdd = pin.aba(self.pin_model, self.pin_data, q_pin, qd_pin, tau_pin)
        # Semi-implicit Euler: velocity first, then position with the new velocity.
        h = self.dt_physics
        for j, qdd_j in enumerate(qdd.tolist()):
            qd[j] = qd_pin[j] = qd[j] + h * qdd_j
            q[j] = q_pin[j] = q[j] + h * qd[j]
        self.t += h
        return tau_act, qdd

    def _push_torques(self, f_base):
        """Joint torques J^T f (N·m, list) of a force f_base (N, base_link) at the ft_sensor origin, now."""
        jac = pin.computeFrameJacobian(self.pin_model, self.pin_data, self._q_pin, self._ft_frame,
                                       pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        # f^T J_linear = (J^T f)^T: the same sums as jac[:3].T @ f, with less numpy overhead.
        return f_base.dot(jac[:3]).tolist()

    def step_control(self, u, f_ext_task=None):
        """Advance one control period with control voltages u (V) held, and a patient force.

        ``f_ext_task``: force (N) the patient applies at the end-point, in the task
        frame (x up, y reach, z lateral), held over the period.
        """
        u = np.asarray(u, dtype=float)
        if u.shape != (3,):
            raise ValueError(f'u: expected three control voltages (V), one per joint, got shape {u.shape}')
        self.u_applied = u.copy()
        if f_ext_task is None:
            self.f_ext_base = np.zeros(3)
        else:
            self.f_ext_base = self.model.rotation_base_task(self.q) @ np.asarray(f_ext_task, dtype=float)
        f_base = self.f_ext_base if any(self.f_ext_base.tolist()) else None
        # The state as lists of floats for the substeps; _q_pin and _qd_pin mirror q and qd for pinocchio.
        q, qd, p1, p2 = self.q.tolist(), self.qd.tolist(), self.p1.tolist(), self.p2.tolist()
        self._q_pin[:], self._qd_pin[:] = q, qd
        u_cmd = tuple(u.tolist())
        for _ in range(self.substeps):
            push_tau = None if f_base is None else self._push_torques(f_base)
            tau_act, qdd = self._physics_step(u_cmd, q, qd, p1, p2, push_tau)
        # New arrays for q and qd, the pressures in place: as the array form did.
        self.q, self.qd = np.array(q), np.array(qd)
        self.p1[:], self.p2[:] = p1, p2
        self.tau_act, self.qdd = np.array(tau_act), qdd

    # ------------------------------------------------------------------ sensors
    def sensor_model(self):
        """The force sensor's true model (module docstring), for a calibration to be checked against.

        ``force_gain`` (3 x 3, reading per N: the identity), ``moment_gain`` (3 x 3, X in N per
        N·m, zero with cross-talk off), ``bias_n``, ``grip_m`` (the push's point, m, sensor
        frame), ``handle_mass_kg``, ``handle_com_m``.
        """
        return {'force_gain': np.eye(3),
                'moment_gain': self._crosstalk.copy() if self.cfg.crosstalk_enabled else np.zeros((3, 3)),
                'bias_n': self._force_bias.copy(), 'grip_m': np.array([0.0, 0.0, self.cfg.handle_offset_m]),
                'handle_mass_kg': float(self.cfg.handle_mass_kg), 'handle_com_m': self._handle_com.copy()}

    def set_calibration_loads(self, forces_base=None, points_sensor=None):
        """Known loads on the sensor from now on: forces (N, base_link, one row each) at points (m,
        ft_sensor frame); None clears them. They enter the force reading only (the arm is held still)."""
        if forces_base is None:
            self._calibration_loads = None
            return
        f = np.atleast_2d(np.asarray(forces_base, dtype=float))
        p = np.atleast_2d(np.asarray(points_sensor, dtype=float))
        if f.shape[1:] != (3,) or p.shape != f.shape or not (np.all(np.isfinite(f)) and np.all(np.isfinite(p))):
            raise ValueError(f'calibration loads: {f.shape} forces (N) at {p.shape} points (m); allowed one '
                             'finite (x, y, z) point per finite (x, y, z) force')
        self._calibration_loads = (f, p)

    def _sensor_wrench(self, o_ft):
        """Force (N) and moment (N·m) at the sensor origin, ft_sensor frame, of every load beyond it."""
        rot_t = o_ft.rotation.T
        f = rot_t.dot(self.f_ext_base)
        m = np.array([-self.cfg.handle_offset_m * f[1], self.cfg.handle_offset_m * f[0], 0.0])
        if self.cfg.handle_mass_kg > 0.0:
            w = rot_t.dot(self.cfg.handle_mass_kg * GRAVITY_WORLD)
            f, m = f + w, m + np.cross(self._handle_com, w)
        if self._calibration_loads is not None:
            forces = self._calibration_loads[0] @ o_ft.rotation          # rows R^T f
            f = f + forces.sum(axis=0)
            m = m + np.cross(self._calibration_loads[1], forces).sum(axis=0)
        return f, m

    def sample(self):
        """Read the sensors now: noisy, quantised potentiometers and the force sensor."""
        cfg = self.cfg
        sigma = cfg.pot_noise_rad * cfg.pot_noise_scale     # rad
        q_meas = self.q + self.rng.normal(0.0, sigma, 3) if sigma > 0 else self.q.copy()
        if cfg.pot_resolution_rad > 0:
            # Round to the nearest step (rint: round half to even, as np.round), in place: q_meas is ours.
            q_meas /= cfg.pot_resolution_rad
            np.rint(q_meas, out=q_meas)
            q_meas *= cfg.pot_resolution_rad
        if self.cfg.handle_mass_kg > 0.0 or self._calibration_loads is not None:
            f_sensor, moment = self._sensor_wrench(self.model.fk_frames(self.q)[1])
            if cfg.crosstalk_enabled:
                f_sensor = f_sensor + self._crosstalk.dot(moment)
            f_meas = f_sensor + self._force_bias
        elif any(self.f_ext_base.tolist()):
            o_ft = self.model.fk_frames(self.q)[1]
            f_sensor = o_ft.rotation.T.dot(self.f_ext_base)
            if cfg.crosstalk_enabled:
                # Moment at the sensor from a force applied on the handle, offset h along sensor z:
                # m = (0, 0, h) x f = (-h f_y, h f_x, 0) (N·m).
                h = cfg.handle_offset_m
                moment = np.array([-h * f_sensor[1], h * f_sensor[0], 0.0])
                f_sensor += self._crosstalk.dot(moment)
            f_meas = f_sensor + self._force_bias
        else:
            f_meas = self._force_bias.copy()     # no force: the sensor reads its bias (and noise)
        if cfg.force_noise_n > 0:
            f_meas += self.rng.normal(0.0, cfg.force_noise_n, 3)
        return SensorSample(self.t, q_meas, f_meas, self.q.copy(), self.qd.copy(),
                            self.p1.copy(), self.p2.copy())
