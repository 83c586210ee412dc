"""The robot model: kinematics, Jacobian, gravity and cylinder linkage of pneubot.

Everything is read from ``urdf/pneubot.urdf`` (link lengths, masses) and
``config/robot.yaml`` (linkage, cylinder, valves, workspace), through
pinocchio. No ROS here: the nodes and the simulator import this module.

Frames follow docs/design.md: ``base_link`` per REP 103, and the paper's task
frame ``task`` with x vertical (up) and y the horizontal reach, origin on the
joint2 axis, turning with joint1.

Example
-------
>>> m = RobotModel.load()
>>> q = m.ik([-0.10, 0.45])
>>> np.allclose(m.fk(q), [-0.10, 0.45])
True
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import yaml

from pneubot_description.errors import ModelConfigError, UnreachableError
from pneubot_description.paths import resource_path

__all__ = ['Linkage', 'ValveModel', 'RobotModel', 'JOINT_NAMES']

JOINT_NAMES = ('joint1', 'joint2', 'joint3')


@dataclass(frozen=True)
class Linkage:
    """Triangle linkage of one joint's cylinder.

    The cylinder runs between a mount at distance ``a_m`` from the joint axis
    on the proximal link and one at ``b_m`` on the distal link; the angle
    between the two mount rays is phi = theta + ``phi0_rad``. Then

        l(theta) = sqrt(a^2 + b^2 - 2 a b cos(phi))          (m)
        r(theta) = dl/dtheta = a b sin(phi) / l(theta)        (m, torque arm)

    so a cylinder force F gives the joint torque tau = F r(theta). The gain
    g(theta) = r(theta) / r(ref_rad) is what the linearising element inverts.
    """

    a_m: float
    b_m: float
    phi0_rad: float
    ref_rad: float

    def __post_init__(self):
        for name in ('a_m', 'b_m'):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value < 1.0):
                raise ModelConfigError(f'linkage {name} = {value!r} m: must be in (0, 1) m')
        for name in ('phi0_rad', 'ref_rad'):
            if not math.isfinite(getattr(self, name)):
                raise ModelConfigError(f'linkage {name} = {getattr(self, name)!r}: must be finite')
        # Constants of the per-sample expressions, computed once (the dataclass is frozen, hence
        # object.__setattr__; they are not fields, so eq, hash and repr are unchanged). Each is
        # the subexpression Python evaluated first in the original formulas, so every result is
        # the same to the bit: a**2 + b**2 - 2.0*a*b*cos(phi) groups as (a**2 + b**2) - ((2.0*a)*b)*cos.
        object.__setattr__(self, '_sq_sum', self.a_m ** 2 + self.b_m ** 2)
        object.__setattr__(self, '_two_ab', 2.0 * self.a_m * self.b_m)
        object.__setattr__(self, '_ab', self.a_m * self.b_m)
        if self.torque_arm(self.ref_rad) <= 0.0:
            raise ModelConfigError(
                f'linkage ref_rad = {self.ref_rad} rad gives a torque arm <= 0: '
                'choose phi0_rad so that sin(ref_rad + phi0_rad) > 0')
        # r(ref_rad), the constant denominator of gain().
        object.__setattr__(self, '_ref_arm', self.torque_arm(float(self.ref_rad)))

    # A float angle (the servo's and the sim's per-sample call, several per joint) takes the
    # scalar path in math: the same expressions, without numpy's per-call cost on a scalar.

    def length(self, theta):
        """Cylinder length l(theta) in m."""
        if type(theta) is float:
            return math.sqrt(self._sq_sum - self._two_ab * math.cos(theta + self.phi0_rad))
        phi = np.asarray(theta) + self.phi0_rad
        return np.sqrt(self.a_m ** 2 + self.b_m ** 2 - 2.0 * self.a_m * self.b_m * np.cos(phi))

    def torque_arm(self, theta):
        """Torque arm r(theta) = dl/dtheta in m (torque per newton of cylinder force)."""
        if type(theta) is float:
            # length() written out: the servo calls this per joint per sample.
            phi = theta + self.phi0_rad
            return self._ab * math.sin(phi) / math.sqrt(self._sq_sum - self._two_ab * math.cos(phi))
        phi = np.asarray(theta) + self.phi0_rad
        return self.a_m * self.b_m * np.sin(phi) / self.length(theta)

    def gain(self, theta):
        """Normalised gain g(theta) = r(theta) / r(ref_rad): 1 at the reference angle."""
        return self.torque_arm(theta) / self._ref_arm


@dataclass(frozen=True)
class ValveModel:
    """Pressure-proportional valve pair about an equilibrium pressure (Pa, V)."""

    pressure_gain_pa_per_v: float
    p_eq_pa: float
    p_supply_pa: float
    p_atm_pa: float
    u_limit_v: float

    def __post_init__(self):
        if not (self.p_atm_pa < self.p_eq_pa < self.p_supply_pa):
            raise ModelConfigError(
                f'valves: need p_atm_pa < p_eq_pa < p_supply_pa, got {self.p_atm_pa}, '
                f'{self.p_eq_pa}, {self.p_supply_pa} Pa')
        if not self.pressure_gain_pa_per_v > 0.0:
            raise ModelConfigError(
                f'valves pressure_gain_pa_per_v = {self.pressure_gain_pa_per_v}: must be > 0 Pa/V')
        if not self.u_limit_v > 0.0:
            raise ModelConfigError(f'valves u_limit_v = {self.u_limit_v}: must be > 0 V')

    def chamber_pressures(self, u):
        """Steady chamber pressures (P1, P2) in Pa for control voltage u, clamped to supply/atmosphere."""
        dp = self.pressure_gain_pa_per_v * np.asarray(u, dtype=float)
        p1 = np.clip(self.p_eq_pa + dp, self.p_atm_pa, self.p_supply_pa)
        p2 = np.clip(self.p_eq_pa - dp, self.p_atm_pa, self.p_supply_pa)
        return p1, p2


def _load_yaml(path):
    try:
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise ModelConfigError(f'{path}: cannot read ({exc.strerror})') from exc
    except yaml.YAMLError as exc:
        raise ModelConfigError(f'{path}: not valid YAML ({exc})') from exc
    if not isinstance(data, dict):
        raise ModelConfigError(f'{path}: expected a mapping at the top level')
    return data


def _entry(cfg, path, *keys):
    node = cfg
    for i, key in enumerate(keys):
        if not isinstance(node, dict) or key not in node:
            raise ModelConfigError(f'{path}: missing entry {".".join(keys[:i + 1])}')
        node = node[key]
    return node


class RobotModel:
    """Kinematics, Jacobian, gravity and actuation of pneubot (see module docstring)."""

    def __init__(self, urdf_path, config_path):
        self.urdf_path = os.fspath(urdf_path)
        self.config_path = os.fspath(config_path)
        try:
            self.model = pin.buildModelFromUrdf(self.urdf_path)
        except (RuntimeError, ValueError) as exc:
            raise ModelConfigError(f'{self.urdf_path}: pinocchio cannot load it ({exc})') from exc
        self.data = self.model.createData()
        names = tuple(self.model.names[1:])
        if names != JOINT_NAMES:
            raise ModelConfigError(f'{self.urdf_path}: joints {names}, expected {JOINT_NAMES}')
        cfg = _load_yaml(self.config_path)
        self.config = cfg
        self.joint_names = JOINT_NAMES
        self.lower = np.array(self.model.lowerPositionLimit)
        self.upper = np.array(self.model.upperPositionLimit)
        self.ft_frame = self.model.getFrameId('ft_sensor')
        self.task_frame = self.model.getFrameId('task')
        # Link lengths from the URDF joint placements (the one source of them).
        self.l2 = float(self.model.jointPlacements[3].translation[0])
        self.l3 = float(self.model.frames[self.ft_frame].placement.translation[0])
        # Offset of the ft_sensor frame origin from joint3's frame, in case the URDF moves it.
        self.elbow_up = str(_entry(cfg, self.config_path, 'elbow')) == 'up'
        self.hold_joint1 = float(_entry(cfg, self.config_path, 'hold', 'joint1'))
        ws = _entry(cfg, self.config_path, 'workspace')
        self.workspace = {k: float(_entry(cfg, self.config_path, 'workspace', k))
                          for k in ('x_min', 'x_max', 'y_min', 'y_max')}
        del ws
        self.home_xy = np.array([float(_entry(cfg, self.config_path, 'home', 'x')),
                                 float(_entry(cfg, self.config_path, 'home', 'y'))])
        self.linkages = {}
        self.areas_m2 = {}
        for j in JOINT_NAMES:
            lk = _entry(cfg, self.config_path, 'linkage', j)
            try:
                self.linkages[j] = Linkage(**{k: float(lk[k]) for k in ('a_m', 'b_m', 'phi0_rad', 'ref_rad')})
            except KeyError as exc:
                raise ModelConfigError(f'{self.config_path}: missing entry linkage.{j}.{exc.args[0]}') from exc
            except ModelConfigError as exc:
                raise ModelConfigError(f'{self.config_path}: {j}: {exc}') from exc
            area = float(_entry(cfg, self.config_path, 'cylinder', j, 'area_m2'))
            if not area > 0.0:
                raise ModelConfigError(f'{self.config_path}: cylinder.{j}.area_m2 = {area}: must be > 0 m^2')
            self.areas_m2[j] = area
        v = _entry(cfg, self.config_path, 'valves')
        try:
            self.valves = ValveModel(**{k: float(v[k]) for k in (
                'pressure_gain_pa_per_v', 'p_eq_pa', 'p_supply_pa', 'p_atm_pa', 'u_limit_v')})
        except KeyError as exc:
            raise ModelConfigError(f'{self.config_path}: missing entry valves.{exc.args[0]}') from exc

    @classmethod
    def load(cls, urdf_path=None, config_path=None):
        """Load from the installed (or source-tree) ``urdf/pneubot.urdf`` and ``config/robot.yaml``."""
        return cls(urdf_path or resource_path('urdf', 'pneubot.urdf'),
                   config_path or resource_path('config', 'robot.yaml'))

    # ------------------------------------------------------------------ kinematics
    def _q(self, q):
        q = np.asarray(q, dtype=float)
        if q.shape != (3,):
            raise ValueError(f'q must have 3 joint angles (rad), got shape {q.shape}')
        return q

    def fk_frames(self, q):
        """Placements (pin.SE3, in base_link) of the task frame and the ft_sensor frame."""
        # The joints, then only the two frames wanted (framesForwardKinematics would place every
        # frame of the URDF): the same products, so the same placements to the bit. pinocchio
        # returns each placement by value, so the caller gets its own.
        pin.forwardKinematics(self.model, self.data, self._q(q))
        return (pin.updateFramePlacement(self.model, self.data, self.task_frame),
                pin.updateFramePlacement(self.model, self.data, self.ft_frame))

    def fk(self, q):
        """End-point (x, y) in the task frame (m), by pinocchio forward kinematics."""
        o_task, o_ft = self.fk_frames(q)
        return (o_task.actInv(o_ft)).translation[:2].copy()

    def fk_base(self, q):
        """End-point position in base_link (m)."""
        return self.fk_frames(q)[1].translation.copy()

    def fk_planar(self, q2, q3):
        """Analytic planar forward kinematics (x up, y reach) from the URDF's link lengths."""
        x = self.l2 * math.sin(q2) + self.l3 * math.sin(q2 + q3)
        y = self.l2 * math.cos(q2) + self.l3 * math.cos(q2 + q3)
        return np.array([x, y])

    def jacobian(self, q):
        """2x2 task Jacobian d(x, y)/d(q2, q3) (m/rad)."""
        _, q2, q3 = self._q(q).tolist()
        s2, c2 = math.sin(q2), math.cos(q2)
        s23, c23 = math.sin(q2 + q3), math.cos(q2 + q3)
        return np.array([[self.l2 * c2 + self.l3 * c23, self.l3 * c23],
                         [-self.l2 * s2 - self.l3 * s23, -self.l3 * s23]])

    def ik(self, xy, joint1=None):
        """Analytic inverse kinematics of the end-point (task x, y in m) -> q (3,) in rad.

        The elbow branch is fixed by ``elbow`` in config/robot.yaml. joint1 is
        ``hold.joint1`` unless given. Raises :class:`UnreachableError` for a
        point out of reach or outside the joint limits.
        """
        x, y = (float(v) for v in np.asarray(xy, dtype=float).reshape(2))
        if not (math.isfinite(x) and math.isfinite(y)):
            raise UnreachableError(f'end-point ({x}, {y}) m is not finite')
        r2 = x * x + y * y
        c3 = (r2 - self.l2 ** 2 - self.l3 ** 2) / (2.0 * self.l2 * self.l3)
        if c3 > 1.0 or c3 < -1.0:
            raise UnreachableError(
                f'end-point (x={x:.3f}, y={y:.3f}) m is {math.sqrt(r2):.3f} m from the shoulder: '
                f'reach is {abs(self.l2 - self.l3):.3f} to {self.l2 + self.l3:.3f} m')
        s3 = math.sqrt(max(0.0, 1.0 - c3 * c3))
        if self.elbow_up:
            s3 = -s3
        q3 = math.atan2(s3, c3)
        q2 = math.atan2(x, y) - math.atan2(self.l3 * s3, self.l2 + self.l3 * c3)
        q1 = self.hold_joint1 if joint1 is None else float(joint1)
        q = np.array([q1, q2, q3])
        bad = [(n, q[i]) for i, n in enumerate(JOINT_NAMES)
               if not (self.lower[i] - 1e-12 <= q[i] <= self.upper[i] + 1e-12)]
        if bad:
            n, v = bad[0]
            i = JOINT_NAMES.index(n)
            raise UnreachableError(
                f'end-point (x={x:.3f}, y={y:.3f}) m needs {n} = {v:.3f} rad, outside its limits '
                f'[{self.lower[i]:.3f}, {self.upper[i]:.3f}] rad')
        return q

    def in_workspace(self, xy):
        """True when the task-frame point lies in the configured workspace box."""
        x, y = float(xy[0]), float(xy[1])
        w = self.workspace
        return w['x_min'] <= x <= w['x_max'] and w['y_min'] <= y <= w['y_max']

    def rotation_task_sensor(self, q):
        """Rotation of the ft_sensor frame expressed in the task frame (3x3)."""
        o_task, o_ft = self.fk_frames(q)
        return o_task.rotation.T @ o_ft.rotation

    def rotation_base_task(self, q):
        """Rotation of the task frame expressed in base_link (3x3)."""
        pin.forwardKinematics(self.model, self.data, self._q(q))     # as in fk_frames, one frame
        return pin.updateFramePlacement(self.model, self.data, self.task_frame).rotation.copy()

    # ------------------------------------------------------------------ dynamics
    def gravity(self, q):
        """Gravity torque per joint at pose q (N·m), counterbalance masses included.

        This is the generalised gravity vector g(q) of M q'' + C q' + g(q) = tau:
        the torque the actuators must supply to hold the pose.
        """
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, self._q(q)))

    def mass_matrix(self, q):
        """Joint-space mass matrix M(q) (kg·m^2)."""
        m = pin.crba(self.model, self.data, self._q(q))
        return np.triu(m) + np.triu(m, 1).T

    # ------------------------------------------------------------------ actuation
    def torque_arm(self, joint, theta):
        """Torque arm r(theta) of a joint's cylinder linkage (m)."""
        return self.linkages[joint].torque_arm(theta)

    def linearising_gain(self, joint, theta):
        """g(theta) = r(theta) / r(ref): the gain the linearising element divides by."""
        return self.linkages[joint].gain(theta)

    def torque_per_volt(self, joint, theta=None):
        """Steady joint torque per volt of control input (N·m/V) at theta (default: the reference angle).

        tau/u = r(theta) * A * 2 k_v: both chambers move by k_v * u in opposite senses.
        """
        lk = self.linkages[joint]
        th = lk.ref_rad if theta is None else theta
        return lk.torque_arm(th) * self.areas_m2[joint] * 2.0 * self.valves.pressure_gain_pa_per_v

    def balance_voltage(self, q):
        """Per-joint control voltage that balances gravity at pose q (V), unclamped."""
        g = self.gravity(q)
        return np.array([g[i] / self.torque_per_volt(j, q[i]) for i, j in enumerate(JOINT_NAMES)])

    def task_torques(self, q, force_task_xy):
        """Joint torques (tau2, tau3) that a task-frame force (Fx, Fy) at the end-point exerts: J^T F."""
        return self.jacobian(q).T @ np.asarray(force_task_xy, dtype=float)
