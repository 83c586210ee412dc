"""The simulated robot's control cycle, ROS-free: what sim_node.py runs each sample (docs/design.md).

Each cycle: integrate the last period with the held valve output (:meth:`SimCycle.integrate`),
sample the sensors (:meth:`SimCycle.sample`), then let the safety supervisor decide the output for
the next period from the newest valve command (:meth:`SimCycle.decide`), so a command answering
sample k acts from sample k+1 on, as on the real robot. The node publishes what these return; the
valve commands and the patient's extra push come in through :meth:`SimCycle.on_command` and
:meth:`SimCycle.on_patient_wrench`, which say what they refused and why.

In lockstep the cycle keeps the simulated time itself: sample k is at k dt.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Optional

import numpy as np

from pneubot_common.estimate import VelocityEstimator
from pneubot_common.safety import SafetyInputs, samples_fresh

__all__ = ['SimCycle', 'Refusal', 'VELOCITY_CUTOFF_HZ', 'PATIENT_FORCE_LIMIT_N']

# Hz, low-pass cut-off of the velocity estimate that damps the float state: the per-sample gain
# 0.3 at 100 Hz, which the sim had before it was set by its cut-off like the servo's and the driver's.
VELOCITY_CUTOFF_HZ = -math.log(0.7) / (2.0 * math.pi * 0.01)     # 5.68 Hz
PATIENT_FORCE_LIMIT_N = 200.0  # N per task axis, the largest sim/patient_wrench taken


@dataclass(frozen=True)
class Refusal:
    """An input refused: ``key`` (one throttled warning per key) and the warning's text."""

    key: str
    text: str


class SimCycle:
    """Plant, patient and safety supervisor of the simulated robot, one sample at a time.

    ``model``: the RobotModel; ``plant``: a Plant; ``patient``: a Patient; ``safety``: a
    SafetySupervisor for the robot's joints; ``joint_names``: their order in the messages;
    ``dt``: the control period, s; ``lockstep``: the simulated time is k dt (else the caller's).
    """

    def __init__(self, model, plant, patient, safety, joint_names, dt, lockstep):
        self.model, self.plant, self.patient, self.safety = model, plant, patient, safety
        self.joint_names = list(joint_names)
        self.dt = float(dt)
        self.lockstep = bool(lockstep)
        self.f_topic = np.zeros(3)            # N, task frame: the sim/patient_wrench push
        self.patient_reference = None         # (x, y) m, the newest therapy/reference
        self.patient_stiffness = None         # (Kx, Ky) N/m, from assist/state
        self.u_hold = plant.u_applied.copy()  # V, the output held over the current period
        self.commanded = self.u_hold.copy()   # V, the newest accepted command
        self.t_sim = 0.0
        self.k_sim = 0
        self.gap_until = -1.0                 # s, the sensors are silent until then (fault injection)
        self.last_sample_t = None
        self.velocity = VelocityEstimator.from_cutoff(VELOCITY_CUTOFF_HZ, self.dt, len(self.joint_names))
        self.saturation_count = 0
        self.refused_count = 0
        self.shape_refused = 0                # malformed commands refused here, before the safety module
        self.late_count = 0
        self.last_output = None

    # ------------------------------------------------------------------ the cycle
    def check_late(self, now):
        """Note the cycle at ``now`` (s); a Refusal-like warning if it came over 1.5 periods late, else None."""
        late = self.last_output is not None and now - self.last_output > 1.5 * self.dt
        warning = None
        if late:
            self.late_count += 1
            warning = Refusal('late', f'late control cycle: {(now - self.last_output) * 1e3:.0f} ms since the '
                                      f'previous (period {self.dt * 1e3:.0f} ms); {self.late_count} late since start')
        self.last_output = now
        return warning

    def integrate(self, now):
        """The last period with the output the safety module chose for it; returns the sample time, s."""
        # The end-point and its velocity only for a patient that feels them (two model calls a cycle).
        if self.patient.uses_end_point:
            endpoint, endpoint_velocity = self.plant.end_point(), self.plant.end_point_velocity()
        else:
            endpoint = endpoint_velocity = None
        f_task = self.patient.force(self.plant.t, endpoint, endpoint_velocity,
                                    self.patient_reference, self.patient_stiffness)
        f_task = f_task + self.f_topic
        self.plant.step_control(self.u_hold, f_task if f_task.any() else None)
        if self.lockstep:
            self.k_sim += 1
            self.t_sim = self.k_sim * self.dt
            return self.t_sim
        return now

    def sample(self, now):
        """The sensors at ``now`` (a PlantSample), or None in a sensor gap."""
        if now < self.gap_until:
            return None
        s = self.plant.sample()
        self.velocity.update(s.q_meas)
        self.last_sample_t = now
        return s

    def decide(self, now, sample, late=False):
        """The safety supervisor's output for the next period (its SafetyOutput), held in ``u_hold``."""
        q = None if sample is None else sample.q_meas
        if q is None:
            q = self.velocity.previous
        fresh = samples_fresh(now, [self.last_sample_t], self.safety.config.sensor_timeout_s)
        endpoint = None if q is None else self.model.fk_planar(*q.tolist()[1:3])
        # |F| as np.linalg.norm computes it for a vector, sqrt(f . f), without its overhead.
        force = 0.0 if sample is None else math.sqrt(sample.force_sensor.dot(sample.force_sensor))
        # In a sensor gap the velocity is unknown: no damping on a stale estimate (it would drive the arm).
        qd_est = self.velocity.estimate if sample is not None else np.zeros(len(self.joint_names))
        out = self.safety.step(SafetyInputs(now_s=now, q=q, qd_est=qd_est, endpoint_xy=endpoint, force_n=force,
                                            sensors_fresh=fresh, late=late,
                                            sample_stamp_s=None if sample is None else now))
        self.u_hold = np.asarray(out.u, dtype=float)
        self.saturation_count = int(out.counts.get('clamped', 0))
        self.refused_count = (self.shape_refused + int(out.counts.get('refused', 0))
                              + int(out.counts.get('duplicates', 0)))
        return out

    # ------------------------------------------------------------------ inputs
    def on_command(self, now, stamp_s, names, voltage, demand_age):
        """A valve command stamped ``stamp_s`` (s), at ``now`` (s): None if taken, else a Refusal.

        Refused here when the arrays do not match the names (one voltage and at most one demand
        age per name); the safety supervisor refuses the rest (stamp, names, values).
        """
        n = len(names)
        if len(voltage) != n or len(demand_age) not in (0, n):
            self.shape_refused += 1
            self.refused_count += 1
            return Refusal('shape', f'refused valve_command: {n} names, {len(voltage)} voltages, '
                                    f'{len(demand_age)} demand ages; expected one of each per joint')
        # The oldest joint demand governs; a NaN age (which max alone could skip) goes through to the check.
        ages = [float(a) for a in demand_age]
        age = (math.nan if any(map(math.isnan, ages)) else max(ages)) if ages else 0.0
        voltage, names = list(voltage), list(names)
        # A command answers one of this node's samples, stamped on the clock of now: the safety
        # module refuses it first if its stamp is more than timeouts.command old or in the future.
        verdict = self.safety.on_command(now, stamp_s, voltage, age, names, stamp_now_s=now)
        if verdict.stale_stamp:
            self.refused_count += 1
            return Refusal('stamp', f'refused valve_command {verdict.reason}')
        if not verdict.accepted:
            # Throttle per kind of refusal: the reason without its numbers (stamps, ages).
            return Refusal(re.sub(r'[-+]?\d+(\.\d+)?', '#', verdict.reason.split(':')[0]),
                           f'refused valve_command: {verdict.reason}')
        if names == self.joint_names:
            self.commanded = np.array(voltage)    # already in our order (the servo's usual)
        else:
            order = {name: i for i, name in enumerate(names)}
            self.commanded = np.array([voltage[order[j]] for j in self.joint_names])
        return None

    def on_patient_wrench(self, force, frame_id) -> Optional[Refusal]:
        """The patient's extra push (N, task frame), held until the next; None if taken, else a Refusal."""
        f = np.asarray(force, dtype=float)
        if not np.all(np.isfinite(f)) or np.any(np.abs(f) > PATIENT_FORCE_LIMIT_N):
            return Refusal('patient', f'refused sim/patient_wrench {f.tolist()} N: finite, |F| <= '
                                      f'{PATIENT_FORCE_LIMIT_N:g} N per axis')
        if frame_id not in ('', 'task'):
            return Refusal('patient_frame', f'refused sim/patient_wrench in frame {frame_id!r}: use task')
        self.f_topic = f
        return None

    def on_reference(self, x, y):
        """The tracking patient's reference (m); a non-finite one is ignored."""
        if math.isfinite(x) and math.isfinite(y):
            self.patient_reference = (x, y)

    def on_stiffness(self, stiffness):
        """The slacking patient's K (N/m per task axis) from assist/state; anything but two finite ones is ignored."""
        if len(stiffness) == 2 and all(math.isfinite(k) for k in stiffness):
            self.patient_stiffness = (stiffness[0], stiffness[1])
