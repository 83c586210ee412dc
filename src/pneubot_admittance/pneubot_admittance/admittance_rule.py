"""One admittance cycle, ROS-free: what ``admittance_node`` runs per wrench sample.

Per sample k (docs/design.md, "One control cycle", step 2; docs/method.md,
sections 8 and 9), with q the measured joint angles (rad) and f_s the force
the patient applies to the robot in the ``ft_sensor`` frame (N):

1. calibration, frame and tare: the handle's own weight w(R) in the sensor's
   orientation R and the moment cross-talk are removed with the calibration in
   use (``force_model``, :class:`pneubot_common.force_model.SensorLoadModel`;
   none: w = 0, no cross-talk), and the sensor's bias b (N, fixed in the sensor
   frame, taken by ``tare`` as the mean of f_s - w(R)) before the rotation, so
   the tare holds at any pose and a handle turned at rest reads no force,

   .. math:: f_{task} = R_{task,sensor}(q) (I + X [p]_\\times)^{-1} (f_s - w(R) - b), \\qquad
             R_{task,sensor} = R_{base,task}^T R_{base,sensor}

   keeping task (x, y) and dropping the lateral z, which the 2-D stack cannot
   move along (:func:`~pneubot_admittance.conditioning.sensor_to_task`);
2. conditioning: F = deadband(lowpass(f_task)), each optional
   (:class:`~pneubot_admittance.conditioning.ForceConditioner`);
3. impedance, per task axis, ZOH-exact
   (:class:`~pneubot_admittance.impedance.ImpedanceFilter`):

   .. math:: \\frac{x_i(s)}{F(s)} = \\frac{1}{M s^2 + C s + K}

   K in N/m, C in N·s/m, M in kg; x_i (m) has the sign of F: the end-point
   moves with the push;
4. demand: p_d = p_ref + x_i (task x, y, m), held at the nearest reachable
   point of the workspace where it leaves it, and q_d = IK(p_d) with joint1 at
   ``hold.joint1`` (:meth:`~pneubot_admittance.mapping.TaskMapping.demand`);
5. feed-forward: the joint torques the force exerts at the measured pose,

   .. math:: \\tau_{ex} = J(q)^T F, \\qquad J = \\partial(x, y)/\\partial(q_2, q_3)

   in N·m, 0 for joint1; the servo opposes it
   (:meth:`~pneubot_admittance.mapping.TaskMapping.external_torques`).

Frames and signs are those of docs/design.md, "Joint names, frames and
signs": task x vertical up, y horizontal reach, origin on the joint2 axis.

The reference p_ref: until the first therapy reference after a start or a
reset, the measured end-point of the first sample (the anchor); then the
newest therapy reference (``set_reference``, or ``update``'s argument).
Safety (docs/design.md, "Start and reset"): while latched (``on_safety(False)``)
the filter is cleared every sample, x_i = 0 and p_ref follows the measured
end-point, so a demand computed before the reset is already where the floating
arm is; on the transition to OK the filter is cleared again and p_ref
re-anchored at the next sample's measured end-point: the restart is bumpless.
A change of K, C or M keeps the filter state (docs/design.md, "Parameters users
set at run time"): x_i does not jump. Nor does a tare: it changes the force from
the next sample on and leaves the filter state and the reference as they are, so
the commanded end-point moves on from where it was (the filter has no direct
feed-through: one sample moves x_i by at most dt/C times the force's change).

Example
-------
>>> from pneubot_admittance.impedance import AxisImpedance
>>> from pneubot_description.model import RobotModel
>>> model = RobotModel.load()
>>> rule = AdmittanceRule(model, 0.01, {'x': AxisImpedance(100.0, 50.0), 'y': AxisImpedance(100.0, 50.0)})
>>> q = model.ik(model.home_xy)
>>> f_s = model.rotation_task_sensor(q).T @ [0.0, 10.0, 0.0]      # 10 N along task y
>>> for _ in range(3000):
...     step = rule.update(q, f_s)
>>> round(float(step.offset_xy[1]), 4)                            # F / K, m
0.1
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pneubot_admittance.conditioning import ForceConditioner
from pneubot_admittance.errors import AdmittanceConfigError, AdmittanceInputError, ForceInputError
from pneubot_admittance.impedance import AXES, DEFAULT_MAX_POLE_HZ, PARAMETER_SPECS, ImpedanceFilter
from pneubot_admittance.mapping import TaskMapping
from pneubot_common.joint_input import ANGLE_MARGIN_RAD, JointAngleCheck
from pneubot_common.tare import Tare

__all__ = [
    'ANGLE_MARGIN_RAD', 'MAX_FORCE_N', 'IMPEDANCE_PARAMETERS', 'FORCE_PARAMETERS',
    'AdmittanceStep', 'AdmittanceRule',
]

MAX_FORCE_N = 1000.0
"""N per sensor axis: beyond any reading of the robot's sensor (limits.force is 60 N)."""
IMPEDANCE_PARAMETERS = tuple(f'{q}.{a}' for q in PARAMETER_SPECS for a in AXES)
"""``stiffness.x`` ... ``mass.y``: the live impedance settings."""
FORCE_PARAMETERS = ('force.lowpass_hz', 'force.deadband_n')
"""The live conditioning settings."""


@dataclass(frozen=True)
class AdmittanceStep:
    """The outcome of one sample (task frame x up, y reach; arrays are new each sample).

    Attributes
    ----------
    q_demand : numpy.ndarray, shape (3,)
        Joint demand (joint1, joint2, joint3), rad: ``/joint_demand`` position.
    tau_ex : numpy.ndarray, shape (3,)
        J(q)^T F at the measured pose, N·m, 0 for joint1: ``/joint_demand`` effort.
    commanded_xy : numpy.ndarray, shape (2,)
        End-point demand, m: reference + offset, or the nearest reachable point to it.
    offset_xy : numpy.ndarray, shape (2,)
        Impedance offset x_i, m (0 while latched).
    force_task : numpy.ndarray, shape (2,)
        Conditioned (tared) task-plane force the filter and tau_ex used, N.
    force_base : numpy.ndarray, shape (3,)
        Measured (untared) force resolved in base_link, N, as the safety force limit sees it.
    reference_xy : numpy.ndarray, shape (2,)
        Reference in force, m: the therapy reference, or the anchor.
    measured_xy : numpy.ndarray, shape (2,)
        Measured end-point, m.
    workspace_limited : bool
        True when reference + offset was not reachable and the demand is held at ``commanded_xy``.
    limit_reason : str
        Why ('' when not limited).
    tared : bool
        True once a tare has succeeded.
    latched : bool
        True when the sample was computed with the safety module latched.
    """

    q_demand: np.ndarray
    tau_ex: np.ndarray
    commanded_xy: np.ndarray
    offset_xy: np.ndarray
    force_task: np.ndarray
    force_base: np.ndarray
    reference_xy: np.ndarray
    measured_xy: np.ndarray
    workspace_limited: bool
    limit_reason: str
    tared: bool
    latched: bool


def _vector(values, size, name, unit, what):
    try:
        vec = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise AdmittanceInputError(f'{name} = {values!r}: expected {size} numbers ({what}) in {unit}') from None
    if vec.shape != (size,):
        raise AdmittanceInputError(f'{name} has {vec.size} components: expected {size} ({what}) in {unit}')
    return vec


class AdmittanceRule:
    """Sensor force and measured pose to joint demand and tau_ex, one sample per ``update``.

    Parameters
    ----------
    model : pneubot_description.model.RobotModel
        Kinematics (``fk_frames``, ``ik``, ``jacobian``), joint limits, workspace.
    dt_s : float
        Sample period, s (one filter step per wrench sample).
    axes : Mapping[str, AxisImpedance], optional
        Impedance of task axes ``'x'`` and ``'y'``; default K = C = 50, M = 0 on both.
    max_pole_hz : float, optional
        ``limits.max_pole_hz``, Hz: fastest impedance pole accepted.
    lowpass_hz, deadband_n : float, optional
        ``force.lowpass_hz`` (Hz, 0 off) and ``force.deadband_n`` (N, 0 off).
    joint1_rad : float or None, optional
        ``hold.joint1``, rad; default the model's (ignored when ``mapping`` is given).
    tare_window_s : float, optional
        s of recent samples a ``tare`` averages: max(2, round(tare_window_s / dt_s)) samples.
    mapping : TaskMapping, optional
        A mapping to share (its construction takes a moment).
    force_model : pneubot_common.force_model.SensorLoadModel, optional
        The force calibration in use (cross-talk, grip point, the handle's payload); None: none.

    Raises
    ------
    AdmittanceConfigError
        For an impedance, conditioning or tare setting out of range.
    """

    def __init__(self, model, dt_s, axes=None, max_pole_hz=DEFAULT_MAX_POLE_HZ, lowpass_hz=0.0, deadband_n=0.0,
                 joint1_rad=None, tare_window_s=0.5, mapping=None, force_model=None):
        self.model = model
        self.dt_s = float(dt_s)
        self.filter = ImpedanceFilter(self.dt_s, axes, max_pole_hz)
        self.conditioner = ForceConditioner(self.dt_s, lowpass_hz, deadband_n)
        self.mapping = mapping if mapping is not None else TaskMapping(model, joint1_rad)
        self.sensor_tare = Tare(max(2, int(round(float(tare_window_s) / self.dt_s))), 3,
                                self.conditioner.still_threshold_n, error=AdmittanceConfigError,
                                input_error=ForceInputError)
        self._angles = JointAngleCheck(model.joint_names, model.lower, model.upper, ANGLE_MARGIN_RAD,
                                       error=AdmittanceInputError)
        self.force_model = force_model
        self.reference = None            # task (x, y) in force, m
        self.anchor_pending = True       # re-anchor the reference at the measured end-point
        self.q_demand = None             # previous joint demand, rad (seeds the nearest-point search)
        self.safety_ok = None            # None until the first safety status

    # ------------------------------------------------------------------ input checks
    def check_joint_angles(self, q):
        """q (3,) rad as an array, or AdmittanceInputError naming the joint and the allowed range."""
        return self._angles.check(_vector(q, 3, 'q', 'rad', 'joint1, joint2, joint3'))

    @staticmethod
    def check_wrench(wrench_sensor):
        """Sensor-frame force (3,) N as an array, or ForceInputError: each axis finite, within MAX_FORCE_N."""
        try:
            f = _vector(wrench_sensor, 3, 'wrench_sensor', 'N', 'ft_sensor x, y, z')
        except AdmittanceInputError as err:
            raise ForceInputError(str(err)) from None
        x, y, z = f.tolist()
        if not all(math.isfinite(v) and abs(v) <= MAX_FORCE_N for v in (x, y, z)):
            raise ForceInputError(f'wrench_sensor = ({x}, {y}, {z}) N: each axis finite and within '
                                  f'+-{MAX_FORCE_N:g} N')
        return f

    @staticmethod
    def check_reference(reference_xy):
        """Therapy reference (2,) m as an array, or AdmittanceInputError naming it."""
        p = _vector(reference_xy, 2, 'reference', 'm', 'task x, y')
        x, y = p.tolist()
        if not (math.isfinite(x) and math.isfinite(y)):
            raise AdmittanceInputError(f'reference = ({x}, {y}) m: not finite')
        return p

    # ------------------------------------------------------------------ events between samples
    def set_reference(self, reference_xy):
        """Follow this therapy reference (task x, y, m) from the next sample on; ends the anchor hold."""
        self.reference = self.check_reference(reference_xy)
        self.anchor_pending = False

    def on_safety(self, ok):
        """The safety status: OK (True) or latched (False). Returns True on a restart (the transition to OK):
        the offset is cleared and the reference re-anchors at the next sample's measured end-point."""
        restart = bool(ok) and self.safety_ok is not True
        if restart:
            self.filter.reset()
            self.anchor_pending = True
        self.safety_ok = bool(ok)
        return restart

    def tare(self):
        """Take the sensor-frame bias over the last ``tare_window_s`` of raw samples; a Tare.Result.

        Refused, the bias unchanged, when too few were seen or they varied (someone touched the handle).
        """
        return self.sensor_tare.take()

    # ------------------------------------------------------------------ settings
    def check_settings(self, changes):
        """Validate a batch of live settings without applying any; return the impedance per axis touched.

        ``changes``: a mapping or (name, value) pairs, names as in docs/design.md (``stiffness.y``,
        ``force.lowpass_hz``); names of other settings are ignored.

        Raises
        ------
        AdmittanceConfigError
            Naming the setting, the value and the allowed range; or, for a value inside the ranges
            the filter cannot be computed with (mass.x = 5e-324 kg: the pole finder overflows),
            every value given and the arithmetic error.
        """
        pairs = list(changes.items() if isinstance(changes, Mapping) else changes)
        impedance = {}
        try:
            for name, value in pairs:
                if name in IMPEDANCE_PARAMETERS:
                    impedance[name] = value
                elif name == 'force.lowpass_hz':
                    ForceConditioner(self.dt_s, lowpass_hz=value)        # the core's check only
                elif name == 'force.deadband_n':
                    ForceConditioner(self.dt_s, deadband_n=value)
            return self.filter.validate_parameters(impedance)
        except AdmittanceConfigError:
            raise
        except TypeError as err:
            raise AdmittanceConfigError(str(err)) from err
        except (ArithmeticError, ValueError) as err:
            given = ', '.join(f'{name} = {value!r}' for name, value in pairs)
            raise AdmittanceConfigError(f'{given}: refused, the impedance cannot be computed ({err})') from err

    def apply_settings(self, changes):
        """Apply validated settings, keeping the filter state (x_i does not jump); return
        {axis: AxisImpedance} of the axes changed."""
        pairs = list(changes.items() if isinstance(changes, Mapping) else changes)
        axes = self.filter.validate_parameters({n: v for n, v in pairs if n in IMPEDANCE_PARAMETERS})
        for axis, imp in axes.items():
            self.filter.set_axis(axis, imp)
        for name, value in pairs:
            if name == 'force.lowpass_hz':
                self.conditioner.set_lowpass(value)
            elif name == 'force.deadband_n':
                self.conditioner.set_deadband(value)
        return axes

    # ------------------------------------------------------------------ the cycle
    def update(self, q, wrench_sensor, reference=None):
        """One sample: measured q (3,) rad and the sensor-frame force (3,) N -> AdmittanceStep.

        ``reference``: a therapy reference (task x, y, m) that arrived with this sample, as
        ``set_reference``; None keeps the one in force.

        Raises
        ------
        AdmittanceInputError
            For a q, force or reference that is not finite, of the wrong shape or out of range
            (ForceInputError for the force); nothing changes.
        UnreachableError
            Only if the demand cannot be computed at all (non-finite); never expected.
        """
        q = self.check_joint_angles(q)
        f_sensor = self.check_wrench(wrench_sensor)
        if reference is not None:
            self.set_reference(reference)
        o_task, o_ft = self.model.fk_frames(q)
        # The handle's weight in this orientation, then the bias, fixed in the sensor frame: both
        # removed there, before the rotation, so the tare stays right as the arm turns.
        model = self.force_model
        f_free = f_sensor if model is None else f_sensor - model.gravity_reading(o_ft.rotation)
        f_push = self.sensor_tare.remove(f_free)
        if model is not None:
            f_push = model.unmix @ f_push
        # f_task = R_task_sensor f_sensor (conditioning.sensor_to_task), without its check of the
        # rotation: a product of two of the model's own frames is one (the check was an eighth of
        # this node's time per sample at 250 Hz), and f_push is finite (check_wrench, the tare).
        f_raw = (o_task.rotation.T @ o_ft.rotation @ f_push)[:2]
        self.sensor_tare.record(f_free)
        force = self.conditioner.update(f_raw)
        offset = np.array(self.filter.update(force[0], force[1]))
        tau = self.mapping.external_torques(q, force)
        measured = o_task.actInv(o_ft).translation[:2].copy()
        latched = self.safety_ok is False
        if latched:
            # Latched: follow the measured end-point with no offset, so a demand computed before
            # the reset is seen is already where the floating arm is (bumpless restart).
            self.filter.reset()
            offset = np.zeros(2)
            self.anchor_pending = True
        if self.anchor_pending:
            self.reference, self.anchor_pending = measured.copy(), False
        result = self.mapping.demand(self.reference, offset, self.q_demand)
        self.q_demand = result.q
        return AdmittanceStep(
            q_demand=np.asarray(result.q, dtype=float), tau_ex=np.asarray(tau, dtype=float),
            commanded_xy=np.asarray(result.commanded_xy, dtype=float), offset_xy=offset,
            force_task=np.asarray(force, dtype=float)[:2], force_base=o_ft.rotation @ f_sensor,
            reference_xy=self.reference.copy(), measured_xy=measured,
            workspace_limited=bool(result.limited), limit_reason=result.reason,
            tared=bool(self.sensor_tare.tared), latched=latched)
