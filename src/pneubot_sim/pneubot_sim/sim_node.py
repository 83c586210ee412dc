"""pneubot_sim: the simulated robot, with the same topics as the hardware driver (docs/design.md).

Each cycle: integrate the last period with the held valve output, sample and
publish the sensors stamped with the sample time, then let the safety module
decide the output for the next period from the newest valve command (so a
command answering sample k acts from sample k+1 on, as on the real robot).

Clock modes: ``realtime`` (a wall-clock timer at the control rate) and
``lockstep`` (the sim publishes /clock and advances when the command stamped
like the current sample arrives; a wall-clock timeout latches a stop).
"""
import math
import re
import sys
import time

import numpy as np
import yaml
from geometry_msgs.msg import PointStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pneubot_description.model import JOINT_NAMES, RobotModel
from pneubot_common.node_support import (CONTROL_DEPTH, create_draining_subscription, drain, latched_qos,
                                              parameter_descriptor as _desc, run_node, sample_depth,
                                              stamp_from_seconds as _stamp, stamp_to_ns,
                                              stamp_to_seconds as _seconds)
from pneubot_description.paths import resource_path
from pneubot_common.estimate import VelocityEstimator
from pneubot_common.round_trip import RoundTrip
from pneubot_common.safety import (SafetyConfig, SafetyInputs, SafetyState, SafetySupervisor,
                                   make_float_voltage, samples_fresh)
from pneubot_common.safety_config import parameter_specs, with_parameters
from pneubot_msgs.msg import AssistState, SafetyStatus, ValveCommand, ValveState
from pneubot_sim.patient import TRACKING_KINDS, Patient, PatientConfig
from pneubot_sim.plant import Plant, SimConfigError, load_plant_config

VELOCITY_GAIN = 0.3     # per sample, low-pass gain of the velocity estimate (5.7 Hz at 100 Hz)


class SimNode(Node):
    def __init__(self):
        super().__init__('pneubot_sim')
        p = self.declare_parameter
        p('clock_mode', 'realtime',
          _desc('realtime (wall-clock timer) or lockstep (/clock, waits for each command)', read_only=True))
        p('sim_config_file', resource_path('config', 'sim.yaml'),
          _desc('plant parameters (config/sim.yaml)', read_only=True))
        p('safety_config_file', resource_path('config', 'safety.yaml'),
          _desc('safety defaults (config/safety.yaml)', read_only=True))
        p('seed', 0, _desc('seed of the sensor noise', 0, 2**31 - 1, read_only=True, integer=True))
        p('lockstep_timeout_s', 1.0,
          _desc('s, wall-clock wait for a command in lockstep before a protective stop', 0.05, 60.0))
        p('crosstalk_enabled', True,
          _desc('force-sensor cross-talk from the moment at the sensor (the paper\'s main error source)',
                read_only=True))
        p('patient.kind', 'none', _desc('patient: none, constant, circle, steps (scripted force); improving, '
                                        'slacking, tiring (follow therapy/reference, pneubot_sim/patient.py)',
                                        read_only=True))
        p('patient.amplitude_n', 8.0, _desc('N, amplitude of the circular push', 0.0, 100.0, read_only=True))
        p('patient.frequency_hz', 0.5, _desc('Hz, frequency of the circular push', 0.0, 20.0, read_only=True))
        p('patient.force_x_n', 0.0, _desc('N, constant force along task x', -100.0, 100.0, read_only=True))
        p('patient.force_y_n', 0.0, _desc('N, constant force along task y', -100.0, 100.0, read_only=True))
        p('patient.start_s', 0.0, _desc('s, simulated time the scripted force starts', 0.0, 1e6, read_only=True))
        for name, value, text, lo, hi in (
                ('damping_n_s_per_m', 20.0, "N·s/m, the tracking patient arm's viscous resistance", 0.0, 1000.0),
                ('track_stiffness_n_per_m', 300.0, 'N/m, its pull toward the reference at full effort', 0.0, 5000.0),
                ('effort_start', -1.0, 'effort a_0 in [0, 1]; -1: the kind\'s default', -1.0, 1.0),
                ('effort_end', -1.0, 'effort a_1 in [0, 1]; -1: the kind\'s default', -1.0, 1.0),
                ('effort_time_s', -1.0, 's, effort time constant tau; -1: the kind\'s default', -1.0, 1e6),
                ('session_s', 120.0, 's, improving: practice per earlier session', 0.0, 1e6),
                ('slack_k_full_n_per_m', 60.0, 'N/m, slacking: full effort at or below this K', 0.0, 500.0),
                ('slack_k_none_n_per_m', 150.0, 'N/m, slacking: no effort from this K on', 0.0, 500.0)):
            p(f'patient.{name}', value, _desc(text, lo, hi, read_only=True))
        p('patient.session', 0, _desc('improving: sessions of practice before this one', 0, 100000,
                                      read_only=True, integer=True))
        p('inject_sensor_gap_s', 0.0, _desc('s, set to silence the sensors for this long (fault injection)', 0.0, 60.0))
        p('inject_cycle_delay_s', 0.0, _desc('s, realtime only: each control cycle takes this much longer (fault '
                                             'injection: above half a period every cycle is late); 0 = off', 0.0, 0.5))
        try:
            safety_file = yaml.safe_load(open(self.get_parameter('safety_config_file').value, encoding='utf-8'))
            base = SafetyConfig.from_dict(safety_file or {})
        except (OSError, ValueError) as exc:
            raise SimConfigError(f'safety config: {exc}') from exc
        specs = parameter_specs(base)
        for spec in specs:
            p(spec.name, spec.default, _desc(f'{spec.unit}, {spec.description}', spec.lo, spec.hi,
                                             read_only=True, integer=spec.integer))
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        base = with_parameters(base, {spec.name: gp(spec.name) for spec in specs})
        base.validate()

        self.model = RobotModel.load()
        cfg = load_plant_config(gp('sim_config_file'), {'crosstalk_enabled': gp('crosstalk_enabled')})
        self.plant = Plant(cfg, self.model, seed=gp('seed'))
        self.patient = Patient(PatientConfig(
            kind=gp('patient.kind'), amplitude_n=gp('patient.amplitude_n'),
            frequency_hz=gp('patient.frequency_hz'),
            force_xy_n=(gp('patient.force_x_n'), gp('patient.force_y_n')), start_s=gp('patient.start_s'),
            damping_n_s_per_m=gp('patient.damping_n_s_per_m'),
            track_stiffness_n_per_m=gp('patient.track_stiffness_n_per_m'),
            **{n: (None if gp(f'patient.{n}') < 0 else gp(f'patient.{n}'))
               for n in ('effort_start', 'effort_end', 'effort_time_s')},
            session=gp('patient.session'), session_s=gp('patient.session_s'),
            slack_k_full_n_per_m=gp('patient.slack_k_full_n_per_m'),
            slack_k_none_n_per_m=gp('patient.slack_k_none_n_per_m')))
        self.dt = 1.0 / cfg.control_rate_hz
        self.lockstep = gp('clock_mode') == 'lockstep'
        if gp('clock_mode') not in ('realtime', 'lockstep'):
            raise SimConfigError(f'clock_mode = {gp("clock_mode")!r}: realtime or lockstep')
        self.safety = SafetySupervisor(
            base, list(JOINT_NAMES),
            make_float_voltage(self.model.balance_voltage, base.damping_v_per_rad_s),
            on_transition=self._on_transition, period_s=self.dt)
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)

        # Per-sample topics keep 1 s of samples for a slow reader (docs/design.md, "QoS").
        depth = sample_depth(cfg.control_rate_hz)
        self.pub_joints = self.create_publisher(JointState, 'joint_states', depth)
        self.pub_wrench = self.create_publisher(WrenchStamped, 'ft_sensor/wrench', depth)
        self.pub_valve = self.create_publisher(ValveState, 'valve_state', depth)
        self.pub_truth = self.create_publisher(JointState, 'sim/ground_truth', depth)
        self.pub_status = self.create_publisher(SafetyStatus, 'safety/status', latched_qos())
        self.pub_desc = self.create_publisher(String, 'robot_description', latched_qos())
        with open(self.model.urdf_path, encoding='utf-8') as f:
            self.pub_desc.publish(String(data=f.read()))
        # Relative: under a namespace the clock is NAME/clock, remapped in every node of the graph.
        self.pub_clock = self.create_publisher(ClockMsg, 'clock', depth) if self.lockstep else None
        self.sub_command = create_draining_subscription(self, ValveCommand, 'valve_command', self._on_command,
                                                        CONTROL_DEPTH)
        self.create_subscription(WrenchStamped, 'sim/patient_wrench', self._on_patient_wrench, CONTROL_DEPTH)
        # A tracking patient follows the therapy reference, and the slacking one feels K (the assistance
        # layer's latched state); the other patients need neither, so nothing is subscribed for them.
        self.patient_reference = None      # (x, y) m, the newest therapy/reference
        self.patient_stiffness = None      # (Kx, Ky) N/m, from assist/state
        if gp('patient.kind') in TRACKING_KINDS:
            self.create_subscription(PointStamped, 'therapy/reference', self._on_reference, CONTROL_DEPTH)
        if gp('patient.kind') == 'slacking':
            self.create_subscription(AssistState, 'assist/state', self._on_assist_state, latched_qos())
        # Messages built once and filled each cycle.
        self.msg_joints = JointState(name=list(JOINT_NAMES))
        self.msg_truth = JointState(name=list(JOINT_NAMES))
        self.msg_wrench = WrenchStamped()
        self.msg_wrench.header.frame_id = 'ft_sensor'
        self.msg_valve = ValveState(name=list(JOINT_NAMES))
        self.msg_clock = ClockMsg()
        self.create_service(Trigger, 'safety/stop', self._srv_stop)
        self.create_service(Trigger, 'safety/reset', self._srv_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)

        self.f_topic = np.zeros(3)
        self.u_hold = self.plant.u_applied.copy()
        self.commanded = self.u_hold.copy()
        self.t_sim = 0.0
        self.k_sim = 0
        self.gap_until = -1.0
        self.last_sample_t = None
        self.velocity = VelocityEstimator(self.dt, VELOCITY_GAIN, len(JOINT_NAMES))
        self.saturation_count = 0
        self.refused_count = 0
        self.late_count = 0
        self.shape_refused = 0  # malformed commands refused here, before the safety module
        self.last_warn = {}
        self.last_output = None
        self.cycle_delay_s = gp('inject_cycle_delay_s')
        # Round trip of each sample, measured here (wall clock): publication -> its command.
        self.round_trip = RoundTrip()
        self.reported_round_trip = (math.nan, math.nan)   # of the previous sample, in valve_state
        self._publish_status(SafetyState.NOT_STARTED, 'not started', 'pneubot_sim')
        if self.lockstep:
            self.pending_stamp = None
            self.wait_since = self.wall.now()
            self._publish_sample()
            self.create_timer(0.02, self._lockstep_watchdog, clock=self.wall)
        else:
            # A steady-clock timer: see node_support.STEADY_TIMERS.
            self.create_timer(self.dt, self._tick, clock=self.wall)
        self.get_logger().info(
            f'pneubot_sim {gp("clock_mode")} at {cfg.control_rate_hz:.0f} Hz (physics '
            f'{cfg.physics_rate_hz:.0f} Hz), patient {gp("patient.kind")}, cross-talk '
            f'{"on" if cfg.crosstalk_enabled else "off"}')

    # The velocity estimator's state under the names the node tests use to home the arm.
    @property
    def prev_q(self):
        """Measured angles of the last sample, rad; None before the first."""
        return self.velocity.previous

    @prev_q.setter
    def prev_q(self, q):
        self.velocity.previous = None if q is None else np.array(q, dtype=float)

    @property
    def qd_est(self):
        """Estimated joint velocities, rad/s."""
        return self.velocity.estimate

    @qd_est.setter
    def qd_est(self, qd):
        self.velocity.estimate = np.array(qd, dtype=float)

    # ------------------------------------------------------------------ time
    def _now(self):
        """Seconds on the control clock: ROS time in realtime, simulated time in lockstep."""
        if self.lockstep:
            return self.t_sim
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ the cycle
    def _tick(self):
        drain(self.sub_command, self._on_command)      # every command that came, before this cycle
        now = self._now()
        late = self.last_output is not None and now - self.last_output > 1.5 * self.dt
        if late:
            self.late_count += 1
            self._warn('late', f'late control cycle: {(now - self.last_output) * 1e3:.0f} ms since the previous '
                               f'(period {self.dt * 1e3:.0f} ms); {self.late_count} late since start')
        self.last_output = now
        self._cycle(now, late)
        if self.cycle_delay_s > 0.0:
            time.sleep(self.cycle_delay_s)   # fault injection only: the cycle overruns, as on an overloaded machine

    def _cycle(self, now, late=False):
        # 1. the last period, with the output the safety module chose for it
        f_task = self.patient.force(self.plant.t, self.plant.end_point(), self.plant.end_point_velocity(),
                                    self.patient_reference, self.patient_stiffness)
        f_task = f_task + self.f_topic
        self.plant.step_control(self.u_hold, f_task if f_task.any() else None)
        if self.lockstep:
            self.k_sim += 1
            self.t_sim = self.k_sim * self.dt
            now = self.t_sim
        # 2. the sensors
        sample = self._publish_sample(now)
        # 3. the safety module decides the next period's output
        q = None if sample is None else sample.q_meas
        fresh = samples_fresh(now, [self.last_sample_t], self.safety.config.sensor_timeout_s)
        endpoint = None if q is None else self.model.fk_planar(q[1], q[2])
        force = 0.0 if sample is None else float(np.linalg.norm(sample.force_sensor))
        # In a sensor gap the velocity is unknown: no damping on a stale estimate (it would drive the arm).
        qd_est = self.qd_est if sample is not None else np.zeros(3)
        out = self.safety.step(SafetyInputs(now_s=now, q=q if q is not None else self.prev_q,
                                            qd_est=qd_est, endpoint_xy=endpoint if endpoint is not None else (
                                                self.model.fk_planar(self.prev_q[1], self.prev_q[2])
                                                if self.prev_q is not None else None),
                                            force_n=force, sensors_fresh=fresh, late=late,
                                            sample_stamp_s=None if sample is None else now))
        self.u_hold = np.asarray(out.u, dtype=float)
        self.saturation_count = int(out.counts.get('clamped', 0))
        self.refused_count = (self.shape_refused + int(out.counts.get('refused', 0))
                              + int(out.counts.get('duplicates', 0)))
        self._publish_valve_state(now, out)

    def _publish_sample(self, now=None):
        now = self._now() if now is None else now
        stamp = _stamp(now)
        if self.lockstep:
            self.msg_clock.clock = stamp
            self.pub_clock.publish(self.msg_clock)
        if now < self.gap_until:
            self.reported_round_trip = (math.nan, math.nan)
            return None
        s = self.plant.sample()
        self.velocity.update(s.q_meas)
        self.last_sample_t = now
        js = self.msg_joints
        js.header.stamp = stamp
        js.position = s.q_meas.tolist()
        # The previous sample's command came by now, or it is NaN in this cycle's valve_state.
        self.reported_round_trip = self.round_trip.on_sample(stamp_to_ns(stamp), time.monotonic_ns())
        self.pub_joints.publish(js)
        w = self.msg_wrench
        w.header.stamp = stamp
        f = w.wrench.force
        f.x, f.y, f.z = s.force_sensor.tolist()
        self.pub_wrench.publish(w)
        gt = self.msg_truth
        gt.header.stamp = stamp
        gt.position = s.q_true.tolist()
        gt.velocity = s.qd_true.tolist()
        self.pub_truth.publish(gt)
        if self.lockstep:
            self.pending_stamp = (stamp.sec, stamp.nanosec)
            self.wait_since = self.wall.now()
        return s

    def _publish_valve_state(self, now, out):
        vs = self.msg_valve
        vs.header.stamp = _stamp(now)
        vs.commanded = self.commanded.tolist()
        vs.applied = np.asarray(out.u, dtype=float).tolist()
        vs.pressure_1 = self.plant.p1.tolist()
        vs.pressure_2 = self.plant.p2.tolist()
        vs.saturated = [bool(c) for c in out.clamped]
        vs.saturation_count = self.saturation_count
        vs.refused_count = self.refused_count
        vs.round_trip, vs.demand_age = self.reported_round_trip
        vs.late_count = self.round_trip.late_count
        self.pub_valve.publish(vs)

    # ------------------------------------------------------------------ lockstep
    def _lockstep_watchdog(self):
        waited = (self.wall.now() - self.wait_since).nanoseconds * 1e-9
        if waited > self.get_parameter('lockstep_timeout_s').value:
            if self.safety.state == SafetyState.OK:
                self.safety.stop(f'no valve command for sample {self.t_sim:.2f} s within '
                                 f'{waited:.2f} s (lockstep)', 'pneubot_sim', now_s=self.t_sim)
            self._cycle(self.t_sim)  # keep the plant and the clock going toward the safe state

    # ------------------------------------------------------------------ inputs
    def _warn(self, key, text):
        now = self.wall.now().nanoseconds * 1e-9
        if now - self.last_warn.get(key, -1e9) > 2.0:
            self.last_warn[key] = now
            self.get_logger().warning(text)

    def _on_command(self, msg):
        self.round_trip.on_command(stamp_to_ns(msg.header.stamp), msg.demand_age, time.monotonic_ns())
        stamp_s = _seconds(msg.header.stamp)
        now = self._now()
        n = len(msg.name)
        if len(msg.voltage) != n or len(msg.demand_age) not in (0, n):
            verdict_reason = (f'valve_command: {n} names, {len(msg.voltage)} voltages, '
                              f'{len(msg.demand_age)} demand ages; expected one of each per joint')
            self.shape_refused += 1
            self.refused_count += 1
            self._warn('shape', f'refused {verdict_reason}')
            return
        # The oldest joint demand governs; np.max (unlike max) lets a NaN age through to the check.
        age = float(np.max(msg.demand_age)) if len(msg.demand_age) else 0.0
        # A command answers one of this node's samples, stamped on the clock of now: the safety
        # module refuses it first if its stamp is more than timeouts.command old or in the future.
        verdict = self.safety.on_command(now, stamp_s, list(msg.voltage), age, list(msg.name), stamp_now_s=now)
        if verdict.stale_stamp:
            self.refused_count += 1
            self._warn('stamp', f'refused valve_command {verdict.reason}')
            return
        if not verdict.accepted:
            # Throttle per kind of refusal: the reason without its numbers (stamps, ages).
            self._warn(re.sub(r'[-+]?\d+(\.\d+)?', '#', verdict.reason.split(':')[0]),
                       f'refused valve_command: {verdict.reason}')
        else:
            order = {name: i for i, name in enumerate(msg.name)}
            self.commanded = np.array([msg.voltage[order[j]] for j in JOINT_NAMES])
        if self.lockstep and self.pending_stamp == (msg.header.stamp.sec, msg.header.stamp.nanosec):
            self.pending_stamp = None
            self._cycle(self.t_sim)

    def _on_reference(self, msg):
        if math.isfinite(msg.point.x) and math.isfinite(msg.point.y):
            self.patient_reference = (msg.point.x, msg.point.y)

    def _on_assist_state(self, msg):
        if len(msg.stiffness) == 2 and all(math.isfinite(k) for k in msg.stiffness):
            self.patient_stiffness = (msg.stiffness[0], msg.stiffness[1])

    def _on_patient_wrench(self, msg):
        f = np.array([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z])
        if not np.all(np.isfinite(f)) or np.any(np.abs(f) > 200.0):
            self._warn('patient', f'refused sim/patient_wrench {f.tolist()} N: finite, |F| <= 200 N per axis')
            return
        if msg.header.frame_id not in ('', 'task'):
            self._warn('patient_frame', f'refused sim/patient_wrench in frame {msg.header.frame_id!r}: use task')
            return
        self.f_topic = f

    # ------------------------------------------------------------------ safety
    def _on_transition(self, tr):
        self._publish_status(tr.new, tr.reason, tr.source or 'pneubot_sim')
        text = f'safety: {tr.old.name} -> {tr.new.name}: {tr.reason}'
        if tr.new == SafetyState.OK:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    def _publish_status(self, state, reason, source):
        msg = SafetyStatus(state=int(state), reason=reason, source=source)
        msg.header.stamp = _stamp(self._now())
        self.pub_status.publish(msg)

    def _srv_stop(self, _req, res):
        self.safety.stop('stop requested (/safety/stop)', 'service', now_s=self._now())
        res.success, res.message = True, 'protective stop latched'
        return res

    def _srv_reset(self, _req, res):
        ok, message = self.safety.reset(self._now())
        res.success, res.message = bool(ok), message
        return res

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params):
        for prm in params:
            if prm.name == 'inject_sensor_gap_s' and not (0.0 <= float(prm.value) <= 60.0):
                return SetParametersResult(successful=False,
                                           reason=f'inject_sensor_gap_s = {prm.value} s: allowed [0, 60]')
            if prm.name == 'inject_cycle_delay_s' and not (0.0 <= float(prm.value) <= 0.5):
                return SetParametersResult(successful=False,
                                           reason=f'inject_cycle_delay_s = {prm.value} s: allowed [0, 0.5]')
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params):
        for prm in params:
            if prm.name == 'inject_sensor_gap_s' and prm.value > 0:
                self.gap_until = self._now() + float(prm.value)
                self.get_logger().warning(f'fault injection: sensors silent for {prm.value:.3f} s')
            if prm.name == 'inject_cycle_delay_s':
                self.cycle_delay_s = float(prm.value)
                self.get_logger().warning(f'fault injection: each control cycle {prm.value * 1e3:.0f} ms longer')


def main(args=None):
    return run_node(SimNode, args, name='pneubot_sim', config_errors=(SimConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main(sys.argv))
