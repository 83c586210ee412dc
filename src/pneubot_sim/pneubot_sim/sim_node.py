"""pneubot_sim: the simulated robot, with the same topics as the hardware driver (docs/design.md).

Each cycle (the ROS-free pneubot_sim.sim_cycle.SimCycle): integrate the last period with the
held valve output, sample and publish the sensors stamped with the sample time, then let the
safety module decide the output for the next period from the newest valve command (so a
command answering sample k acts from sample k+1 on, as on the real robot). Its own parameters
are the tables of pneubot_sim.sim_params.

Clock modes: ``realtime`` (a wall-clock timer at the control rate) and
``lockstep`` (the sim publishes /clock and advances when the command stamped
like the current sample arrives; a wall-clock timeout latches a stop).
"""
import math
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
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger

from pneubot_description.model import JOINT_NAMES, RobotModel
from pneubot_common.node_support import (CONTROL_DEPTH, create_draining_subscription, drain, latched_qos,
                                         parameter_descriptor as _desc, run_node, sample_depth,
                                         stamp_from_seconds as _stamp, stamp_to_ns, stamp_to_seconds as _seconds)
from pneubot_description.paths import resource_path
from pneubot_common.round_trip import RoundTrip
from pneubot_common.safety import SafetyConfig, SafetyState, SafetySupervisor, make_float_voltage
from pneubot_common.safety_config import parameter_specs, with_parameters
from pneubot_msgs.msg import AssistState, SafetyStatus, ValveCommand, ValveState
from pneubot_sim.patient import TRACKING_KINDS, Patient
from pneubot_sim.plant import Plant, SimConfigError, load_plant_config
from pneubot_sim.sim_cycle import SimCycle
from pneubot_sim.sim_params import INJECTION_PARAMETERS, PATIENT_PARAMETERS, check_injection, patient_config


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
        for row in PATIENT_PARAMETERS + INJECTION_PARAMETERS:
            p(row.name, row.default, _desc(row.text, row.lo, row.hi, read_only=row in PATIENT_PARAMETERS,
                                           integer=row.integer))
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
        patient = Patient(patient_config(gp))
        self.dt = 1.0 / cfg.control_rate_hz
        self.lockstep = gp('clock_mode') == 'lockstep'
        if gp('clock_mode') not in ('realtime', 'lockstep'):
            raise SimConfigError(f'clock_mode = {gp("clock_mode")!r}: realtime or lockstep')
        safety = SafetySupervisor(base, list(JOINT_NAMES),
                                  make_float_voltage(self.model.balance_voltage, base.damping_v_per_rad_s),
                                  on_transition=self._on_transition, period_s=self.dt)
        self.core = SimCycle(self.model, Plant(cfg, self.model, seed=gp('seed')), patient, safety, JOINT_NAMES,
                             self.dt, self.lockstep)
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
        if gp('patient.kind') in TRACKING_KINDS:
            self.create_subscription(PointStamped, 'therapy/reference',
                                     lambda m: self.core.on_reference(m.point.x, m.point.y), CONTROL_DEPTH)
        if gp('patient.kind') == 'slacking':
            self.create_subscription(AssistState, 'assist/state', lambda m: self.core.on_stiffness(m.stiffness),
                                     latched_qos())
        # Messages built once and filled each cycle.
        self.msg_joints = JointState(name=list(JOINT_NAMES))
        self.msg_truth = JointState(name=list(JOINT_NAMES))
        self.msg_wrench = WrenchStamped(header=Header(frame_id='ft_sensor'))
        self.msg_valve = ValveState(name=list(JOINT_NAMES))
        self.msg_clock = ClockMsg()
        self.create_service(Trigger, 'safety/stop', self._srv_stop)
        self.create_service(Trigger, 'safety/reset', self._srv_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)

        self.last_warn = {}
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

    # ------------------------------------------------------------------ time
    def _now(self):
        """Seconds on the control clock: ROS time in realtime, simulated time in lockstep."""
        if self.lockstep:
            return self.core.t_sim
        return self.get_clock().now().nanoseconds * 1e-9

    # ------------------------------------------------------------------ the cycle
    def _tick(self):
        drain(self.sub_command, self._on_command)      # every command that came, before this cycle
        now = self._now()
        warning = self.core.check_late(now)
        if warning is not None:
            self._warn(warning.key, warning.text)
        self.cycle(now, late=warning is not None)
        if self.cycle_delay_s > 0.0:
            time.sleep(self.cycle_delay_s)   # fault injection only: the cycle overruns, as on an overloaded machine

    def cycle(self, now, late=False):
        """One control cycle at ``now`` (s; lockstep: the next sample's time is the core's): integrate,
        publish the sample, decide and publish the next period's output. The realtime timer, a command
        answering the lockstep sample and the lockstep watchdog call it."""
        now = self.core.integrate(now)
        sample = self._publish_sample(now)
        out = self.core.decide(now, sample, late)
        self._publish_valve_state(now, out)

    def _publish_sample(self, now=None):
        now = self._now() if now is None else now
        stamp = _stamp(now)
        if self.lockstep:
            self.msg_clock.clock = stamp
            self.pub_clock.publish(self.msg_clock)
        s = self.core.sample(now)
        if s is None:
            self.reported_round_trip = (math.nan, math.nan)
            return None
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
        # Only while read (a recorder, a test): a publish with no reader still converts, ~0.1 ms a cycle.
        if self.pub_truth.get_subscription_count():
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
        c, plant = self.core, self.core.plant
        vs = self.msg_valve
        vs.header.stamp = _stamp(now)
        vs.commanded = c.commanded.tolist()
        vs.applied = np.asarray(out.u, dtype=float).tolist()
        vs.pressure_1 = plant.p1.tolist()
        vs.pressure_2 = plant.p2.tolist()
        vs.saturated = [bool(x) for x in out.clamped]
        vs.saturation_count = c.saturation_count
        vs.refused_count = c.refused_count
        vs.round_trip, vs.demand_age = self.reported_round_trip
        vs.late_count = self.round_trip.late_count
        self.pub_valve.publish(vs)

    # ------------------------------------------------------------------ lockstep
    def _lockstep_watchdog(self):
        waited = (self.wall.now() - self.wait_since).nanoseconds * 1e-9
        if waited > self.get_parameter('lockstep_timeout_s').value:
            t = self.core.t_sim
            if self.core.safety.state == SafetyState.OK:
                self.core.safety.stop(f'no valve command for sample {t:.2f} s within {waited:.2f} s (lockstep)',
                                      'pneubot_sim', now_s=t)
            self.cycle(t)  # keep the plant and the clock going toward the safe state

    # ------------------------------------------------------------------ inputs
    def _warn(self, key, text):
        now = self.wall.now().nanoseconds * 1e-9
        if now - self.last_warn.get(key, -1e9) > 2.0:
            self.last_warn[key] = now
            self.get_logger().warning(text)

    def _on_command(self, msg):
        self.round_trip.on_command(stamp_to_ns(msg.header.stamp), msg.demand_age, time.monotonic_ns())
        refusal = self.core.on_command(self._now(), _seconds(msg.header.stamp), msg.name, msg.voltage,
                                       msg.demand_age)
        if refusal is not None:
            self._warn(refusal.key, refusal.text)
            if refusal.key in ('shape', 'stamp'):
                return                 # refused before the safety module: not the lockstep's answer
        if self.lockstep and self.pending_stamp == (msg.header.stamp.sec, msg.header.stamp.nanosec):
            self.pending_stamp = None
            self.cycle(self.core.t_sim)

    def _on_patient_wrench(self, msg):
        f = msg.wrench.force
        refusal = self.core.on_patient_wrench((f.x, f.y, f.z), msg.header.frame_id)
        if refusal is not None:
            self._warn(refusal.key, refusal.text)

    # ------------------------------------------------------------------ safety
    def _on_transition(self, tr):
        self._publish_status(tr.new, tr.reason, tr.source or 'pneubot_sim')
        text = f'safety: {tr.old.name} -> {tr.new.name}: {tr.reason}'
        if tr.new == SafetyState.OK:   # two call sites: rclpy fixes one severity per call site
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    def _publish_status(self, state, reason, source):
        msg = SafetyStatus(state=int(state), reason=reason, source=source)
        msg.header.stamp = _stamp(self._now())
        self.pub_status.publish(msg)

    def _srv_stop(self, _req, res):
        self.core.safety.stop('stop requested (/safety/stop)', 'service', now_s=self._now())
        res.success, res.message = True, 'protective stop latched'
        return res

    def _srv_reset(self, _req, res):
        ok, message = self.core.safety.reset(self._now())
        res.success, res.message = bool(ok), message
        return res

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params):
        for prm in params:
            reason = check_injection(prm.name, prm.value)
            if reason is not None:
                return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params):
        for prm in params:
            if prm.name == 'inject_sensor_gap_s' and prm.value > 0:
                self.core.gap_until = self._now() + float(prm.value)
                self.get_logger().warning(f'fault injection: sensors silent for {prm.value:.3f} s')
            if prm.name == 'inject_cycle_delay_s':
                self.cycle_delay_s = float(prm.value)
                self.get_logger().warning(f'fault injection: each control cycle {prm.value * 1e3:.0f} ms longer')


def main(args=None):
    return run_node(SimNode, args, name='pneubot_sim', config_errors=(SimConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main(sys.argv))
