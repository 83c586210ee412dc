"""pneubot_servo: one joint-space controller per joint, event-driven on /joint_states.

Turns messages into numbers, calls :class:`pneubot_control.servo.Servo`, and
publishes /valve_command (stamped like the joint states it answers, with the
age of the demand used) and /servo/state. In lockstep (use_sim_time) it waits
for the /joint_demand stamped like the joint states; in realtime it uses the
newest demand. On the transition of /safety/status to OK it restarts from the
measured pose (docs/design.md, "Start and reset").

The stamp matching and the demand age are :class:`pneubot_control.servo.DemandMatcher`'s:
the age in each command counts samples (joint states) between the demand's sample
and this one, times the period, so a stall of the whole machine takes no samples and
ages nothing. Until the first demand after a reset it grows from the reset, so an
admittance that never answers stops the robot.
"""
import math
import sys

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from pneubot_control.errors import ControlConfigError
from pneubot_control.pid import PidGains
from pneubot_control.servo import CONTROLLERS, Demand, DemandMatcher, RstSpec, Servo, ServoConfig
from pneubot_description.model import JOINT_NAMES, RobotModel
from pneubot_common.joint_input import order_by_name
from pneubot_common.node_support import (CONTROL_DEPTH, JointStateInput, Refusals, create_draining_subscription,
                                         drain, latched_qos, parameter_descriptor as _desc, run_node, sample_depth,
                                         stamp_to_seconds as _seconds)
from pneubot_msgs.msg import SafetyStatus, ServoState, ValveCommand

DEMAND_AHEAD_S = 0.05    # s, a joint demand stamped further after the newest joint state is refused
PUBLISHER_CHECK_S = 0.5  # s (wall), how often lockstep looks again whether anyone publishes demands
SAMPLE_MEMORY = 64       # joint-state stamps kept to count a demand's age in samples


class ServoNode(Node):
    def __init__(self):
        super().__init__('pneubot_servo')
        self.model = RobotModel.load()
        d = ServoConfig()
        p = self.declare_parameter
        p('rate_hz', 100.0, _desc('Hz, the control rate (the joint states rate)', 1.0, 1000.0, read_only=True))
        p('controller', d.controller, _desc('pid or pole_placement'))
        p('linearise', d.linearise, _desc('linearising element between U_des and the valves'))
        p('feedforward', d.feedforward, _desc('feed-forward opposing tau_ex from /joint_demand effort'))
        p('gravity_compensation', d.gravity_compensation,
          _desc('feed-forward of the robot model\'s gravity torque at the measured pose'))
        p('u_limit_v', self.model.valves.u_limit_v, _desc('V, control voltage saturation', 0.001, 10.0))
        p('velocity_filter_hz', d.velocity_filter_hz,
          _desc('Hz, low-pass of the differentiated angle (velocity estimate)', 0.1, 49.0))
        p('lockstep_wait_s', 0.5,
          _desc('s, wall time to wait for the demand stamped like the joint states (lockstep)', 0.001, 10.0))
        for j in JOINT_NAMES:
            g = d.pid[j]
            # Ranges of what a loop with a +-0.12 V valve can use: kp 5 V/rad turns 0.5 mrad of
            # potentiometer noise into 2.5 mV per sample and 24 mrad of error into the full range.
            p(f'pid.{j}.kp', g.kp, _desc(f'V/rad, proportional gain of {j}', 0.0, 5.0))
            p(f'pid.{j}.ki', g.ki, _desc(f'V/(rad s), integral gain of {j}', 0.0, 20.0))
            p(f'pid.{j}.kd', g.kd, _desc(f'V s/rad, derivative gain of {j}', 0.0, 0.2))
            r = d.rst[j]
            p(f'pole_placement.{j}.a', list(r.a), _desc(f'a1, a2, ... of the identified A(z^-1) of {j}'))
            p(f'pole_placement.{j}.b', list(r.b), _desc(f'b0, b1, ... of B(z^-1) of {j} (rad/V)'))
            p(f'pole_placement.{j}.delay', int(r.delay),
              _desc(f'samples, delay of the model of {j}', 1, 20, integer=True))
            p(f'pole_placement.{j}.adaptive', bool(r.adaptive),
              _desc(f'self-tuning of {j}: RLS identifies it online, the design is redone (selftune.py)'))
        p('pole_placement.sample_time', d.model_dt_s, _desc('s, sample time the models were identified at', 1e-4, 1.0))
        p('pole_placement.pole_re', d.pole_re, _desc('real part of the closed-loop pole pair (z-plane)', -0.999, 0.999))
        p('pole_placement.pole_im', d.pole_im, _desc('imaginary part of the closed-loop pole pair', 0.0, 0.999))
        p('pole_placement.integral', d.integral, _desc('integral action (steady-state error under gravity)'))
        p('pole_placement.auxiliary_pole', 0.0,
          _desc('auxiliary observer pole (z-plane, 0: none), delay margin (docs/method.md)', 0.0, 0.999))
        p('pole_placement.antiwindup', d.antiwindup,
          _desc('anti-windup form of RST (state driven by the saturated output)'))
        p('demand_filter_hz', d.demand_filter_hz, _desc('Hz, cut-off of the demand filter H (0 disables)', 0.0, 49.0))
        p('demand_filter_order', d.demand_filter_order, _desc('order of H: 1 (paper) or 2', 1, 2, integer=True))
        self.dt = 1.0 / self.get_parameter('rate_hz').value
        try:
            self.servo = Servo(self._config(), self.model)
        except (ControlConfigError, ValueError) as exc:
            raise ControlConfigError(str(exc)) from exc   # run_node prints it as 'pneubot_servo: ...'
        self.add_on_set_parameters_callback(self._on_set)
        self.add_post_set_parameters_callback(self._post_set)

        depth = sample_depth(1.0 / self.dt)
        self.pub_cmd = self.create_publisher(ValveCommand, 'valve_command', depth)
        self.pub_state = self.create_publisher(ServoState, 'servo/state', depth)
        create_draining_subscription(self, JointState, 'joint_states', self._on_joints, CONTROL_DEPTH)
        self.sub_demand = create_draining_subscription(self, JointState, 'joint_demand', self._on_demand,
                                                       CONTROL_DEPTH)
        self.create_subscription(SafetyStatus, 'safety/status', self._on_safety, latched_qos())
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.lockstep = bool(self.get_parameter('use_sim_time').value)
        if self.lockstep:
            self.create_timer(0.01, self._lockstep_timeout, clock=self.wall)
        self.demand_publishers = (0, -1e9)      # (count, wall s of the count)
        # Messages built once and filled each sample.
        self.msg_cmd = ValveCommand(name=list(JOINT_NAMES))
        self.msg_state = ServoState(name=list(JOINT_NAMES))
        # Joint states paired with their demands, keyed by stamp (sec, nanosec); payload (q, stamp).
        self.matcher = DemandMatcher(self.dt, DEMAND_AHEAD_S, sample_memory=SAMPLE_MEMORY)
        self.safety_ok = False
        self.need_reset = True
        self.last_q = None
        self.hold_q = None
        self.reset_stamp_s = None   # stamp of the first sample after the last reset (OK)
        # Input messages refused since start (ServoState.refused_count), warned at most every 2 s each kind.
        self.refusals = Refusals(self.get_logger(), lambda: self.get_clock().now().nanoseconds)
        self.joint_input = JointStateInput(JOINT_NAMES, self.model.lower, self.model.upper, self.refusals)
        self.get_logger().info(f'pneubot_servo: {self.servo.cfg.controller} at {1 / self.dt:.0f} Hz, '
                               f'linearise {self.servo.cfg.linearise}, feed-forward {self.servo.cfg.feedforward}')

    # ------------------------------------------------------------------ configuration
    def _config(self, overrides=None):
        v = {prm.name: prm.value for prm in self._parameters.values()}
        v.update(overrides or {})
        pid = {j: PidGains(kp=float(v[f'pid.{j}.kp']), ki=float(v[f'pid.{j}.ki']), kd=float(v[f'pid.{j}.kd']))
               for j in JOINT_NAMES}
        rst = {j: RstSpec(tuple(float(x) for x in v[f'pole_placement.{j}.a']),
                          tuple(float(x) for x in v[f'pole_placement.{j}.b']),
                          int(v[f'pole_placement.{j}.delay']), bool(v[f'pole_placement.{j}.adaptive']))
               for j in JOINT_NAMES}
        aux = float(v['pole_placement.auxiliary_pole'])
        return ServoConfig(dt_s=self.dt, controller=str(v['controller']), pid=pid, rst=rst,
                           model_dt_s=float(v['pole_placement.sample_time']),
                           pole_re=float(v['pole_placement.pole_re']), pole_im=float(v['pole_placement.pole_im']),
                           integral=bool(v['pole_placement.integral']), auxiliary_poles=(aux,) if aux > 0 else (),
                           antiwindup=bool(v['pole_placement.antiwindup']),
                           demand_filter_hz=float(v['demand_filter_hz']),
                           demand_filter_order=int(v['demand_filter_order']),
                           linearise=bool(v['linearise']), feedforward=bool(v['feedforward']),
                           gravity_compensation=bool(v['gravity_compensation']),
                           u_limit_v=float(v['u_limit_v']), velocity_filter_hz=float(v['velocity_filter_hz']))

    def _on_set(self, params):
        changes = {}
        for prm in params:
            val = prm.value
            if isinstance(val, float) and not math.isfinite(val):
                return SetParametersResult(successful=False, reason=f'{prm.name} = {val}: must be finite')
            if prm.name == 'controller' and val not in CONTROLLERS:
                return SetParametersResult(successful=False,
                                           reason=f'controller = {val!r}: one of {", ".join(CONTROLLERS)}')
            changes[prm.name] = val
        try:
            cfg = self._config(changes)
            cfg.validate()
            Servo(cfg, self.model)  # designs the controllers: refuses a model that cannot be placed
        except (ControlConfigError, ValueError, np.linalg.LinAlgError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _post_set(self, params):
        measured = self.last_q if self.last_q is not None else np.zeros(3)
        self.servo.reconfigure(self._config(), measured)
        names = ', '.join(f'{p.name}={p.value}' for p in params)
        self.get_logger().info(f'servo reconfigured bumplessly: {names}')

    # ------------------------------------------------------------------ inputs
    @staticmethod
    def _ordered(msg, field):
        arr = order_by_name(msg.name, getattr(msg, field), JOINT_NAMES)
        # The ndarray method, not np.all: the same test without the function's dispatch (per message).
        return arr if arr is not None and np.isfinite(arr).all() else None

    @property
    def latest_demand(self):
        """The newest demand accepted, a Demand (q, tau_ex, stamp_s), or None."""
        return self.matcher.latest

    def _wall_s(self):
        return self.wall.now().nanoseconds * 1e-9

    def _on_demand(self, msg):
        q_d = self._ordered(msg, 'position')
        if q_d is None:
            self.refusals.refuse('demand', f'refused joint_demand: need finite positions for {", ".join(JOINT_NAMES)}')
            return
        tau = self._ordered(msg, 'effort') if len(msg.effort) else np.zeros(3)
        if tau is None:
            tau = np.zeros(3)
        entry = Demand(q_d, tau, _seconds(msg.header.stamp))
        refusal = self.matcher.refusal(entry)
        if refusal is not None:
            self.refusals.refuse(*refusal)
            return
        released = self.matcher.add((msg.header.stamp.sec, msg.header.stamp.nanosec), entry)
        if released is not None:          # the joint states that waited for this demand (lockstep)
            self._control(*released, entry)

    def _on_joints(self, msg):
        drain(self.sub_demand, self._on_demand)      # every demand that came, before this sample
        # Missing names, NaN, or an angle far outside the joint's range (a sensor fault, which would
        # wind up the velocity estimate and the controller state) are refused.
        q = self.joint_input.parse(msg)
        if q is None:
            return
        self.last_q = q
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        # Wait for the matching demand only when someone publishes demands.
        match_exact = self.lockstep and self._demand_publishers() > 0
        for (q_s, stamp), demand in self.matcher.sample(key, _seconds(msg.header.stamp), (q, msg.header.stamp),
                                                        match_exact, self._wall_s() if match_exact else 0.0):
            self._control(q_s, stamp, demand)

    def _demand_publishers(self):
        """Publishers of joint_demand, counted at most every PUBLISHER_CHECK_S (a graph query)."""
        count, at = self.demand_publishers
        now = self._wall_s()
        if now - at > PUBLISHER_CHECK_S:
            count = self.count_publishers('joint_demand')
            self.demand_publishers = (count, now)
        return count

    def _lockstep_timeout(self):
        # Lockstep: a demand that does not come within lockstep_wait_s is answered with the newest one
        # (its age then tells the safety module), so the graph never hangs on a dead admittance node.
        waited = self.matcher.waited_s(self._wall_s())
        if waited is not None and waited > self.get_parameter('lockstep_wait_s').value:
            (q, stamp), demand = self.matcher.release()
            self._control(q, stamp, demand)

    def _on_safety(self, msg):
        ok = msg.state == SafetyStatus.OK
        if ok and not self.safety_ok:
            self.need_reset = True
        self.safety_ok = ok

    # ------------------------------------------------------------------ the loop
    def _control(self, q, stamp, demand):
        stamp_s = _seconds(stamp)
        if self.need_reset:
            # Bumpless start: hold the measured pose from the gravity-balancing output.
            self.servo.reset(q, self.servo.holding_feedback(q))
            self.hold_q = q.copy()
            self.need_reset = False
            self.reset_stamp_s = stamp_s
            if self.safety_ok:
                # Demands for samples before the reset were computed for the old pose: drop them.
                # Those for this sample on (lockstep: already here) follow the measured pose: keep.
                self.matcher.restart(stamp_s)
        if demand is None:
            # No demand since the reset (or since the start): its age grows from then, so an
            # admittance that never answers (dead, however early, or never heard) stops the robot
            # within timeouts.demand, and before a reset keeps the reset refused.
            q_d, tau = self.hold_q, np.zeros(3)
            age = self.matcher.age_s(stamp_s, self.reset_stamp_s) + self.dt
        else:
            q_d, tau, d_stamp = demand
            age = self.matcher.age_s(stamp_s, d_stamp)
        if not self.safety_ok:
            # Latched: track the measured pose so the restart is bumpless; the safety module owns the valves.
            q_d = q
            tau = np.zeros(3)
        step = self.servo.update(q, q_d, tau)
        cmd = self.msg_cmd
        cmd.header.stamp = stamp
        cmd.voltage = step.output.tolist()
        cmd.demand_age = [float(age)] * 3
        self.pub_cmd.publish(cmd)
        st = self.msg_state
        st.header.stamp = stamp
        st.controller = (ServoState.CONTROLLER_PID if self.servo.cfg.controller == 'pid'
                         else ServoState.CONTROLLER_POLE_PLACEMENT)
        st.demand = step.demand.tolist()
        st.measured = step.measured.tolist()
        st.error = step.error.tolist()
        st.velocity_estimate = step.velocity_estimate.tolist()
        st.feedback = step.feedback.tolist()
        st.feedforward = step.feedforward.tolist()
        st.output_unsaturated = step.output_unsaturated.tolist()
        st.output = step.output.tolist()
        st.demand_age = [float(age)] * 3
        st.demand_clamped = step.demand_clamped.tolist()          # Python bools, as the field wants
        st.linearise_clamped = step.linearise_clamped.tolist()
        st.refused_count = self.refusals.count
        self.pub_state.publish(st)


def main(args=None):
    return run_node(ServoNode, args, name='pneubot_servo', config_errors=(ControlConfigError, ValueError))


if __name__ == '__main__':
    sys.exit(main(sys.argv))
