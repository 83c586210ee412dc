"""Controllers for the batch API (:func:`pneubot_sim.batch.run_scenario`): tracking and impedance.

Each is called once per control period with the plant's sample and returns the valve command.
"""
from __future__ import annotations

import numpy as np

__all__ = ['TrackingLoop', 'ImpedanceLoop', 'extend_retract']


class TrackingLoop:
    """Batch controller: the reference end-point through inverse kinematics into the servo.

    ``controller(t, sample)`` for :func:`pneubot_sim.batch.run_scenario`; ``reference(t)``
    gives the task-frame end-point (m). Logs the reference of every sample.

    With the servo's ``dynamics_feedforward`` on, the joint velocity and acceleration of the
    reference (central differences of the inverse kinematics, step ``DIFF_STEP_S``) feed its
    inverse dynamics. (Taking them 10-30 ms ahead, for the valves' delay and lag, changed the
    worst error of experiment 4's trajectory by under 0.03 mm: the trajectory is slow.)
    """

    DIFF_STEP_S = 0.005

    def __init__(self, model, servo_config, reference):
        from pneubot_control.servo import Servo
        self.model = model
        self.reference = reference
        self.servo = Servo(servo_config, model)
        self.motion = bool(servo_config.dynamics_feedforward)
        q0 = model.ik(reference(0.0))
        self.servo.reset(q0, self.servo.holding_feedback(q0))
        self.log_ref = []

    def joint_motion(self, t_s):
        """Joint velocity (rad/s) and acceleration (rad/s^2) of the reference at ``t_s``."""
        h = self.DIFF_STEP_S
        q_m, q_0, q_p = (self.model.ik(np.asarray(self.reference(t), dtype=float)) for t in (t_s - h, t_s, t_s + h))
        return (q_p - q_m) / (2.0 * h), (q_p - 2.0 * q_0 + q_m) / (h * h)

    def __call__(self, t_s, sample):
        ref = np.asarray(self.reference(t_s), dtype=float)
        self.log_ref.append(ref)
        if not self.motion:
            return self.servo.update(sample.q_meas, self.model.ik(ref)).output
        qd, qdd = self.joint_motion(t_s)
        return self.servo.update(sample.q_meas, self.model.ik(ref), None, qd, qdd).output


class ImpedanceLoop:
    """Batch controller: the admittance node's rule and the servo, one control period per call.

    Per sample, the admittance's cycle is :class:`~pneubot_admittance.admittance_rule.AdmittanceRule`,
    the code ``admittance_node`` runs (docs/design.md, "One control cycle"): the sensor force,
    its bias removed in the sensor frame, rotated into the task frame at the measured pose,
    run through x_i/F = 1/(C s + K) per axis, added to the reference and limited to the
    reachable workspace; tau_ex = J^T F feeds the servo's feed-forward. As ``./pneubot up``
    starts the graph (docs/design.md, "Start and reset"): until ``t_start_s`` the rule is
    latched and the sensor only watched while the servo holds the home pose; at
    ``t_start_s`` the sensor is tared over that still window and the safety status turns
    OK, and the filter starts.

    Parameters
    ----------
    model, servo_config
        Robot model and :class:`~pneubot_control.servo.ServoConfig`.
    stiffness, damping : float
        K (N/m) and C (N·s/m), the same on both task axes, M = 0.
    dt_s : float
        Control period, s.
    reference : callable
        reference(t_s) -> task (x, y) in m, for t_s >= t_start_s.
    t_start_s : float
        End of the tare window, s.
    mapping : TaskMapping, optional
        Shared workspace mapping (its construction takes a moment).
    force_model : pneubot_common.force_model.SensorLoadModel, optional
        The force calibration in use (the admittance's ``force_calibration_file``); None: none.
    """

    def __init__(self, model, servo_config, stiffness, damping, dt_s, reference, t_start_s, mapping=None,
                 force_model=None):
        from pneubot_admittance.admittance_rule import AdmittanceRule
        from pneubot_admittance.impedance import AxisImpedance
        from pneubot_admittance.mapping import TaskMapping
        from pneubot_control.servo import Servo
        self.model = model
        self.reference = reference
        self.t_start_s = float(t_start_s)
        self.rule = AdmittanceRule(model, dt_s, {a: AxisImpedance(stiffness, damping) for a in ('x', 'y')},
                                   tare_window_s=self.t_start_s, mapping=mapping or TaskMapping(model),
                                   force_model=force_model)
        self.rule.on_safety(False)          # latched until t_start_s, as the graph starts
        self.servo = Servo(servo_config, model)
        self.hold_xy = np.asarray(model.home_xy, dtype=float)
        self.q_hold = model.ik(self.hold_xy)
        self.servo.reset(self.q_hold, self.servo.holding_feedback(self.q_hold))
        self.tare = None
        self.log = {'ref': [], 'offset': [], 'force': []}

    def __call__(self, t_s, sample):
        q = sample.q_meas
        if t_s < self.t_start_s - 1e-9:
            step = self.rule.update(q, sample.force_sensor)      # latched: the tare window fills
            ref, q_d, tau = self.hold_xy, self.q_hold, None
        else:
            if self.tare is None:
                self.tare = self.rule.tare()       # ./pneubot up: /admittance/tare, then /safety/reset
                self.rule.on_safety(True)
            step = self.rule.update(q, sample.force_sensor, self.reference(t_s))
            ref, q_d, tau = step.reference_xy, step.q_demand, step.tau_ex
        self.log['ref'].append(ref)
        self.log['offset'].append(step.offset_xy)
        self.log['force'].append(step.force_task)
        return self.servo.update(q, q_d, tau).output


def extend_retract(bench, repetitions, t0_s):
    """The common scenario: 0.20 m in +y over 4 s (minimum jerk), 1 s dwell, back, 1 s dwell."""
    from pneubot_admittance.trajectory import ExtendRetract, Trajectory
    traj = Trajectory([ExtendRetract(amplitude_m=0.20, axis='y', duration_s=4.0, dwell_s=1.0)],
                      repetitions=repetitions, start_xy=bench.model.home_xy)
    return traj, (lambda t: traj.evaluate(max(t - t0_s, 0.0))[0])
