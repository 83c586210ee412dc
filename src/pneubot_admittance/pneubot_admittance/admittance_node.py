"""pneubot_admittance: the impedance (admittance) filter between the force sensor and the servo.

On each wrench sample k (docs/design.md, "One control cycle") the node turns the messages
into numbers, calls :class:`pneubot_admittance.admittance_rule.AdmittanceRule` (the
equations are there) and publishes ``joint_demand`` (position: the demand, effort:
tau_ex) and ``admittance/state``, both with the wrench's stamp.

K, C and M are live parameters (``ros2 param set /pneubot_admittance stiffness.y 170.0``): the
on-set callback validates with the rule's checks, the post-set callback applies them.

Each wrench is paired with the joint states of its sample (same stamp, or newer): a
wrench that arrives before them waits for them, or for the next wrench, so the
update uses the pose of its own sample whichever message the executor takes first.

``admittance/state.force_base`` is the measured force (untared) resolved in base_link, as the safety
force limit sees it; ``force_task`` is the conditioned (tared) task-plane force the filter and tau_ex use.
"""
import sys
import time

from geometry_msgs.msg import PointStamped, WrenchStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from pneubot_admittance.admittance_rule import AdmittanceRule
from pneubot_admittance.errors import AdmittanceConfigError, AdmittanceInputError
from pneubot_admittance.impedance import AXES, DEFAULT_MAX_POLE_HZ, MINIMUM_USABLE, PARAMETER_SPECS, AxisImpedance
from pneubot_description.errors import ModelConfigError, UnreachableError
from pneubot_description.model import JOINT_NAMES, RobotModel
from pneubot_common.force_model import ForceModelError, load_force_calibration
from pneubot_common.node_support import (CONTROL_DEPTH, JointStateInput, Refusals, create_draining_subscription,
                                         drain, latched_qos, parameter_descriptor as _desc, run_node, sample_depth,
                                         stamp_to_ns as _stamp_ns)
from pneubot_msgs.msg import AdmittanceState, SafetyStatus

STALE_SAMPLES = 3              # wrench periods without a usable sample before the state says stale
STALE_WALL_S = 1.0             # s of wall time without a wrench: stale even if the ROS clock stopped
# In lockstep the chain itself waits up to a second for a slow node (the sim's lockstep_timeout_s,
# the servo's lockstep_wait_s), most often at start-up: stale only after longer than that.
STALE_WALL_LOCKSTEP_S = 3.0
STALE_CHECK_PERIOD_S = 0.1     # s, steady-clock period of the staleness check (10 Hz)
WARN_PERIOD_S = 2.0            # s (wall), at most one warning per kind of refusal this often
SENSOR_FRAMES = ('', 'ft_sensor')
TASK_FRAMES = ('', 'task')


class AdmittanceNode(Node):
    def __init__(self):
        super().__init__('pneubot_admittance')
        self.model = RobotModel.load()
        p = self.declare_parameter
        gp = lambda n: self.get_parameter(n).value  # noqa: E731
        p('rate_hz', 100.0, _desc('Hz, control rate: one filter step of 1/rate_hz per wrench sample '
                                  '(must match the sim or driver)', 1.0, 1000.0, read_only=True))
        self.dt = 1.0 / gp('rate_hz')
        for quantity, spec in PARAMETER_SPECS.items():
            for axis in AXES:
                p(f'{quantity}.{axis}', float(getattr(MINIMUM_USABLE, quantity)),
                  _desc(f'{spec.description.format(axis=axis)}; range [{spec.range[0]:g}, '
                        f'{spec.range[1]:g}] {spec.unit}', *spec.range))
        p('force.lowpass_hz', 0.0, _desc('Hz, first-order low-pass on the task force; 0 = off',
                                         0.0, 0.45 * gp('rate_hz')))
        p('force.deadband_n', 0.0, _desc('N, deadband half-width on each task force axis; 0 = off', 0.0, 20.0))
        p('limits.max_pole_hz', DEFAULT_MAX_POLE_HZ, _desc('Hz, fastest impedance pole accepted (the position '
                                                            'loop must follow it)', 0.1, 20.0, read_only=True))
        p('hold.joint1', self.model.hold_joint1,
          _desc('rad, joint1 demand (the 2-D stack holds it); default config/robot.yaml hold.joint1',
                self.model.lower[0], self.model.upper[0], read_only=True))
        p('tare_window_s', 0.5, _desc('s, window of recent samples averaged by admittance/tare',
                                      0.05, 2.0, read_only=True))
        p('force_calibration_file', '', _desc('force calibration in use (./pneubot calibrate force --loads): '
                                              'cross-talk and the handle\'s payload; empty: none', read_only=True))
        cal_file = gp('force_calibration_file')
        force_model, self.calibration = load_force_calibration(cal_file) if cal_file else (None, None)
        p('reference_timeout_s', 0.1, _desc('s, no therapy/reference this long: the state says reference_stale '
                                            '(the last reference is held)', 0.01, 10.0, read_only=True))

        axes = {a: AxisImpedance(gp(f'stiffness.{a}'), gp(f'damping.{a}'), gp(f'mass.{a}')) for a in AXES}
        self.rule = AdmittanceRule(self.model, self.dt, axes, gp('limits.max_pole_hz'), gp('force.lowpass_hz'),
                                   gp('force.deadband_n'), joint1_rad=gp('hold.joint1'),
                                   tare_window_s=gp('tare_window_s'), force_model=force_model)
        self.reference_timeout_ns = int(gp('reference_timeout_s') * 1e9)

        self.q, self.q_stamp_ns = None, None     # latest measured joint angles (rad) and their stamp
        self.pending_wrench = None       # a wrench waiting for the joint states of its sample
        self.reference_arrival = None    # ROS time of the last therapy/reference
        self.last_state = self.last_wrench_ros = self.last_wrench_wall = None
        self.wrench_stale = False
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        # Input messages refused since start (AdmittanceState.refused_count), one warning per kind per period.
        self.refusals = Refusals(self.get_logger(), lambda: self.wall.now().nanoseconds, WARN_PERIOD_S)
        self.joint_input = JointStateInput(JOINT_NAMES, self.model.lower, self.model.upper, self.refusals)
        self.stale_wall_s = STALE_WALL_LOCKSTEP_S if self.get_parameter('use_sim_time').value else STALE_WALL_S

        depth = sample_depth(gp('rate_hz'))
        self.pub_demand = self.create_publisher(JointState, 'joint_demand', depth)
        self.pub_state = self.create_publisher(AdmittanceState, 'admittance/state', depth)
        self.sub_joints = create_draining_subscription(self, JointState, 'joint_states', self._on_joint_states,
                                                       CONTROL_DEPTH)
        create_draining_subscription(self, WrenchStamped, 'ft_sensor/wrench', self._on_wrench, CONTROL_DEPTH)
        self.create_subscription(PointStamped, 'therapy/reference', self._on_reference, CONTROL_DEPTH)
        self.create_subscription(SafetyStatus, 'safety/status', self._on_safety_status, latched_qos())
        # Messages built once and filled each sample.
        self.msg_demand = JointState(name=list(JOINT_NAMES))
        self.msg_state = AdmittanceState()
        self.msg_state.header.frame_id = 'task'
        self._impedance_arrays()
        self.create_service(Trigger, 'admittance/tare', self._srv_tare)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._post_set_parameters)
        self.create_timer(STALE_CHECK_PERIOD_S, self._check_stale, clock=self.wall)
        k = [self.rule.filter.params(a) for a in AXES]
        self.get_logger().info(
            f'pneubot_admittance at {gp("rate_hz"):g} Hz: K = ({k[0].stiffness:g}, {k[1].stiffness:g}) N/m, '
            f'C = ({k[0].damping:g}, {k[1].damping:g}) N·s/m, M = ({k[0].mass:g}, {k[1].mass:g}) kg '
            f'(task x, y); force calibration: '
            + (f'{self.calibration.file} of {self.calibration.date} (sha256 {self.calibration.sha256[:12]}), '
               f'handle {force_model.mass_kg:.3f} kg' if self.calibration else 'none')
            + '; holding the measured end-point until therapy/reference')

    # ------------------------------------------------------------------ inputs
    def _on_joint_states(self, msg):
        q = self.joint_input.parse(msg)
        if q is None:
            return
        self.q, self.q_stamp_ns = q, _stamp_ns(msg.header.stamp)
        pending = self.pending_wrench
        if pending is not None and self.q_stamp_ns >= _stamp_ns(pending.header.stamp):
            self.pending_wrench = None
            self._update(pending)

    def _on_wrench(self, msg):
        drain(self.sub_joints, self._on_joint_states)   # the joint states that came before this wrench
        if msg.header.frame_id not in SENSOR_FRAMES:
            self.refusals.refuse('wrench_frame', f'ft_sensor/wrench in frame {msg.header.frame_id!r} refused: '
                                                 'expected ft_sensor')
            return
        f = msg.wrench.force
        try:
            self.rule.check_wrench((f.x, f.y, f.z))
        except AdmittanceInputError as err:
            self.refusals.refuse('wrench', f'ft_sensor/wrench refused: {err}')
            return
        if self.q is not None and self.q_stamp_ns >= _stamp_ns(msg.header.stamp):
            self._update(msg)
            return
        # The joint states of this sample have not arrived yet: wait for them, or for the next wrench.
        if self.pending_wrench is not None and self.q is not None:
            self._update(self.pending_wrench)
        elif self.q is None:
            self.get_logger().warning('ft_sensor/wrench before any joint_states: waiting',
                                      throttle_duration_sec=2.0)
        self.pending_wrench = msg

    def _on_reference(self, msg):
        xy = (float(msg.point.x), float(msg.point.y))
        try:
            if msg.header.frame_id not in TASK_FRAMES:
                raise AdmittanceInputError(f'frame {msg.header.frame_id!r}: expected task')
            self.rule.set_reference(xy)
        except AdmittanceInputError as err:
            self.refusals.refuse('reference', f'therapy/reference ({xy[0]}, {xy[1]}) m refused: {err}')
            return
        self.reference_arrival = self.get_clock().now()

    def _on_safety_status(self, msg):
        if self.rule.on_safety(msg.state == SafetyStatus.OK):
            self.reference_arrival = None
            self.get_logger().info('safety OK: offset cleared, reference re-anchored at the measured end-point')

    # ------------------------------------------------------------------ the cycle
    def _update(self, wrench):
        f = wrench.wrench.force
        try:
            step = self.rule.update(self.q, (f.x, f.y, f.z))
        except AdmittanceInputError as err:
            self.refusals.refuse('sample', f'ft_sensor/wrench sample refused: {err}')
            return
        except UnreachableError as err:   # non-finite input only; never expected here
            self.get_logger().error(f'no joint demand for this sample: {err}', throttle_duration_sec=2.0)
            return
        # The wrench's own stamp, not this node's clock at the update: in lockstep the clock can lag
        # the samples (its /clock taken after several wrenches) and then jump, which looked like
        # a 33-70 ms sensor gap where there was none.
        # time.monotonic_ns() is the steady clock of self.wall, without building an rclpy Time per sample.
        self.last_wrench_ros, self.last_wrench_wall = _stamp_ns(wrench.header.stamp), time.monotonic_ns()
        if self.wrench_stale:
            self.get_logger().info('ft_sensor/wrench flowing again')
        self.wrench_stale = False

        demand = self.msg_demand
        demand.header.stamp = wrench.header.stamp
        demand.position = step.q_demand.tolist()
        demand.effort = step.tau_ex.tolist()
        self.pub_demand.publish(demand)
        self._publish_state(wrench.header.stamp, step)

    def _impedance_arrays(self):
        """K, C, M per axis into the state message: at start and after a parameter change only."""
        imp = [self.rule.filter.params(a) for a in AXES]
        for quantity in PARAMETER_SPECS:               # stiffness, damping, mass
            setattr(self.msg_state, quantity, [float(getattr(i, quantity)) for i in imp])

    def _publish_state(self, stamp, step):
        s = self.msg_state
        s.header.stamp = stamp
        s.refused_count = self.refusals.count
        s.reference.x, s.reference.y = step.reference_xy.tolist()
        s.offset.x, s.offset.y = step.offset_xy.tolist()
        s.commanded.x, s.commanded.y = step.commanded_xy.tolist()
        s.measured.x, s.measured.y = step.measured_xy.tolist()
        s.force_task.x, s.force_task.y = step.force_task.tolist()
        s.force_base.x, s.force_base.y, s.force_base.z = step.force_base.tolist()
        s.workspace_limited = step.workspace_limited
        s.reference_stale = self._reference_stale()
        s.wrench_stale = False
        s.tared = step.tared
        if step.workspace_limited:
            s.note = f'workspace limited: {step.limit_reason}'
        elif self.reference_arrival is None:
            s.note = 'holding the measured end-point (no therapy/reference since start or reset)'
        else:
            s.note = 'holding the last reference' if s.reference_stale else 'following therapy/reference'
        self.last_state = s
        self.pub_state.publish(s)

    def _reference_stale(self):
        return (self.reference_arrival is None
                or (self.get_clock().now() - self.reference_arrival).nanoseconds > self.reference_timeout_ns)

    def _check_stale(self):
        if self.last_wrench_ros is None or self.wrench_stale:
            return
        ros_age_s = (self.get_clock().now().nanoseconds - self.last_wrench_ros) * 1e-9
        wall_age_s = (time.monotonic_ns() - self.last_wrench_wall) * 1e-9
        if ros_age_s <= STALE_SAMPLES * self.dt and wall_age_s <= self.stale_wall_s:
            return
        self.wrench_stale = True
        self.get_logger().warning(f'ft_sensor/wrench stale: none for {max(ros_age_s, wall_age_s):.3f} s; '
                                  'no new joint demand is published')
        if self.last_state is not None:
            s = self.last_state
            s.wrench_stale = True
            s.note = f'wrench stale: none for {max(ros_age_s, wall_age_s):.3f} s'
            self.pub_state.publish(s)

    # ------------------------------------------------------------------ services
    def _srv_tare(self, _req, res):
        result = self.rule.tare()      # the bias of the recent raw sensor-frame forces; refused if they varied
        res.success, res.message = result.ok, result.reason
        (self.get_logger().info if res.success else self.get_logger().warning)(f'admittance/tare: {res.message}')
        return res

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params):
        try:
            self.rule.check_settings([(prm.name, prm.value) for prm in params])
        except AdmittanceConfigError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _post_set_parameters(self, params):
        try:
            changed = self.rule.apply_settings([(prm.name, prm.value) for prm in params])
        except AdmittanceConfigError as err:   # validated in the on-set callback; never expected
            self.get_logger().error(f'parameter change not applied: {err}')
            changed = {}
        self._impedance_arrays()
        for axis, imp in changed.items():
            self.get_logger().info(f'axis {axis}: K = {imp.stiffness:g} N/m, C = {imp.damping:g} N·s/m, '
                                   f'M = {imp.mass:g} kg')


def main(args=None):
    return run_node(AdmittanceNode, args, name='pneubot_admittance', log_fatal=True,
                    config_errors=(AdmittanceConfigError, ModelConfigError, UnreachableError, ForceModelError,
                                   InvalidParameterValueException))


if __name__ == '__main__':
    sys.exit(main(sys.argv))
