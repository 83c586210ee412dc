"""pneubot_driver: the hardware driver, a lifecycle node (rclpy.lifecycle).

Stands where ``pneubot_sim`` stands on the simulated robot, with the same
topics (docs/design.md, "Nodes, topics and services").  Glue only: the loop is
:class:`~pneubot_driver.driver_core.DriverCore`.

States:
* unconfigured: no link to the hardware (the module's watchdog, if any,
  holds the safe outputs); ``/safety/status`` says why (e.g. the message of
  a failed configure).
* configure: check every parameter, open the I/O module (safe outputs and
  watchdog written first) and the force sensor; on any problem one error
  naming the parameter or the host, and the node stays unconfigured.
* inactive: the timer reads and writes the safe (float) state only;
  ``/valve_command`` is ignored, the data topics are silent.
* active: commands pass through the safety supervisor (latched until
  ``/safety/reset``); the data topics are published.
* deactivate: a controlled stop to the float state (the timer keeps going).
* cleanup / shutdown / error: the safe outputs (u = 0) are written and the
  links closed.
"""

import math
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException,
                              InvalidParameterValueException)
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.time import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from pneubot_common.node_support import CONTROL_DEPTH, latched_qos, run_node, sample_depth, steady_clock
from pneubot_msgs.msg import SafetyStatus, ValveCommand, ValveState

from pneubot_driver.backend import BackendError
from pneubot_driver.driver_config import (DEFAULT_JOINTS, NODE_NAME, DriverConfig,
                                          check_value, load_safety_file,
                                          parameter_specs)
from pneubot_driver.driver_core import DriverCore
from pneubot_common.errors import ConfigError
from pneubot_driver.errors import DriverConfigError
from pneubot_driver.loopback_backend import LoopbackBackend, Recording
from pneubot_driver.modbus_backend import ModbusBackend
from pneubot_driver.rdt_backend import RdtBackend
from pneubot_common.round_trip import RoundTrip

__all__ = ['DriverNode', 'main']

LATCHED = latched_qos()
_KINDS = {'integer_array': Parameter.Type.INTEGER_ARRAY,
          'double_array': Parameter.Type.DOUBLE_ARRAY}


def _descriptor(spec):
    d = ParameterDescriptor(description=spec.text, read_only=spec.read_only)
    if spec.lo is not None:
        if isinstance(spec.default, float):
            d.floating_point_range = [FloatingPointRange(
                from_value=float(spec.lo), to_value=float(spec.hi), step=0.0)]
        elif isinstance(spec.default, int) and not isinstance(spec.default, bool):
            d.integer_range = [IntegerRange(from_value=int(spec.lo),
                                            to_value=int(spec.hi), step=1)]
    return d


class DriverNode(LifecycleNode):
    """The hardware driver (see the module docstring)."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self._declare_errors = {}
        base = parameter_specs()
        by_name = {s.name: s for s in base}
        joints = self._declare(by_name['joints'])
        safety_file = self._declare(by_name['safety_config_file'])
        try:
            safety = load_safety_file(safety_file or '')
        except ConfigError as exc:
            self._declare_errors['safety_config_file'] = str(exc)
            safety = None
        valid = isinstance(joints, list) and joints and \
            all(isinstance(j, str) and j for j in joints)
        self._values = {'joints': joints, 'safety_config_file': safety_file}
        self._specs = [s for s in parameter_specs(joints if valid else DEFAULT_JOINTS,
                                                  safety)
                       if s.name not in self._values]
        for spec in self._specs:
            self._values[spec.name] = self._declare(spec)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._core = None
        self._active = False
        self._timer = None
        self._pubs = {}
        self._sub = None
        self._last_status = None
        self._saturation_count = 0
        self._ignored_commands = 0
        self._next_stats_s = None
        self._wrench_published_t = None   # read time of the force sample last published
        self._round_trip = RoundTrip()     # each sample's command, timed here (ValveState.round_trip)
        self._reported_round_trip = (math.nan, math.nan)
        self._model = None
        self._model_error = None

        self._status_pub = self.create_publisher(SafetyStatus, 'safety/status', LATCHED)
        self._description_pub = self.create_publisher(String, 'robot_description',
                                                      LATCHED)
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', CONTROL_DEPTH)
        self.create_service(Trigger, 'safety/stop', self._on_stop)
        self.create_service(Trigger, 'safety/reset', self._on_reset)
        self.create_service(Trigger, 'ft_sensor/tare', self._on_tare)
        try:
            from pneubot_description.model import RobotModel
            self._model = RobotModel.load()
            with open(self._model.urdf_path, encoding='utf-8') as f:
                self._description_pub.publish(String(data=f.read()))
        except (OSError, ValueError) as exc:
            self._model_error = f'robot model: {exc}'
            self.get_logger().error(self._model_error)
        self._publish_status(0, 'driver unconfigured', 'lifecycle')
        self.autostart = bool(self._values.get('autostart'))

    # -- parameters ---------------------------------------------------------------
    def _declare(self, spec):
        """Declare one parameter; a bad override is kept as a configure error."""
        desc = _descriptor(spec)
        default = _KINDS.get(spec.kind) if spec.default is None else spec.default
        try:
            p = self.declare_parameter(spec.name, default, desc)
        except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
            override = getattr(self, '_parameter_overrides', {}).get(spec.name)
            value = None if override is None else override.value
            try:
                check_value(spec, _plain(value))
                text = f'{spec.name} = {value!r}: {exc}'
            except ConfigError as bad:
                text = str(bad)
            self._declare_errors[spec.name] = text
            p = self.declare_parameter(spec.name, default, desc, ignore_override=True)
        return None if p.type_ == Parameter.Type.NOT_SET else _plain(p.value)

    def _on_set_parameters(self, params):
        if self._core is not None:
            return SetParametersResult(
                successful=False,
                reason=f'{NODE_NAME} is configured: parameters apply at configure; '
                       'deactivate and clean up first')
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params):
        for p in params:   # a refused override, now set to a value its range allows
            self._declare_errors.pop(p.name, None)

    def _current_values(self):
        values = {'joints': self._values['joints'],
                  'safety_config_file': self._values['safety_config_file']}
        for spec in self._specs:
            p = self.get_parameter_or(spec.name, None)
            values[spec.name] = None if p is None or p.type_ == Parameter.Type.NOT_SET \
                else _plain(p.value)
        return values

    # -- lifecycle ----------------------------------------------------------------
    def on_configure(self, state):
        try:
            if self._model_error:
                raise DriverConfigError(self._model_error)
            if self._declare_errors:
                raise DriverConfigError(next(iter(self._declare_errors.values())))
            cfg = DriverConfig.from_params(self._current_values())
            core = self._build_core(cfg)
            core.open()
        except (ConfigError, BackendError) as exc:
            text = f'configure failed: {exc}'
            self.get_logger().error(text)
            self._publish_status(0, text, 'lifecycle')
            return TransitionCallbackReturn.FAILURE
        self._core = core
        # Per-sample topics keep 1 s of samples for a slow reader (docs/design.md, "QoS").
        depth = sample_depth(cfg.rate_hz)
        self._pubs = {
            'joints': self.create_lifecycle_publisher(JointState, 'joint_states', depth),
            'wrench': self.create_lifecycle_publisher(WrenchStamped, 'ft_sensor/wrench', depth),
            'valves': self.create_lifecycle_publisher(ValveState, 'valve_state', depth),
        }
        self._sub = self.create_subscription(ValveCommand, 'valve_command',
                                             self._on_command, CONTROL_DEPTH)
        # A steady-clock timer: see node_support.STEADY_TIMERS.
        self._timer = self.create_timer(cfg.period_s, self._on_timer, clock=steady_clock())
        self._next_stats_s = None     # set at the first cycle: each report covers a whole window
        force = (f'rdt {cfg.rdt.host}:{cfg.rdt.port}' if cfg.force_source == 'rdt'
                 else f'analog channels {cfg.force.channels}')
        self.get_logger().info(
            f'configured: {core.analog.device} at {cfg.rate_hz:g} Hz, force from '
            f'{force}; safe outputs written'
            + ('; module watchdog armed' if core.watchdog_armed else
               '; the module has no output watchdog in the register map'))
        self._publish_status(0, 'not started', 'init')
        return TransitionCallbackReturn.SUCCESS

    def _build_core(self, cfg):
        if cfg.backend == 'modbus':
            analog = ModbusBackend(cfg.modbus, cfg.inputs, cfg.outputs)
        else:
            rec = Recording.load(cfg.loopback_file, cfg.inputs)
            analog = LoopbackBackend(rec, cfg.outputs, loop=cfg.loopback_loop,
                                     name=cfg.loopback_file)
        force = RdtBackend(cfg.rdt) if cfg.force_source == 'rdt' else None
        return DriverCore(cfg, self._model, analog, force, on_event=self._on_event)

    def on_activate(self, state):
        self._active = True
        self.get_logger().info('active: valve commands pass through the safety '
                               'supervisor (latched until /safety/reset)')
        return super().on_activate(state)

    def on_deactivate(self, state):
        self._active = False
        if self._core is not None:
            self._core.stop('driver deactivated', 'lifecycle')
        self.get_logger().info('inactive: controlled stop to the float state')
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        self._release(write_safe=True)
        self._publish_status(0, 'driver unconfigured', 'lifecycle')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self._release(write_safe=True)
        self._publish_status(2, 'driver shut down', 'lifecycle')
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state):
        self.get_logger().error('error in a transition: writing the safe outputs')
        self._release(write_safe=True)
        self._publish_status(2, 'driver error: safe outputs written', 'lifecycle')
        return TransitionCallbackReturn.SUCCESS

    def _release(self, write_safe):
        """Timer, links and ROS entities of the configured state: gone."""
        self._active = False
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        if self._core is not None:
            if write_safe:
                self._core.close()
            self._core = None
        for pub in self._pubs.values():
            self.destroy_lifecycle_publisher(pub)
        self._pubs = {}
        if self._sub is not None:
            self.destroy_subscription(self._sub)
            self._sub = None

    def release_hardware(self, sleep=time.sleep):
        """Controlled stop and hand-over to the fallback outputs, from main()
        (not a callback: it waits, about twice the stop time)."""
        core = self._core
        if core is None:
            return
        if self._timer is not None:
            self.destroy_timer(self._timer)
            self._timer = None
        self.get_logger().info('shutting down: controlled stop, then the fallback '
                               'outputs (u = 0)')
        try:
            core.wind_down(sleep)
        finally:
            self._release(write_safe=True)

    # -- the loop -------------------------------------------------------------------
    def _on_timer(self):
        core = self._core
        if core is None:
            return
        try:
            self._step(core)
        except Exception as exc:  # noqa: BLE001 - any loop fault ends in the safe state
            core.fault(exc)
            self.get_logger().error(f'driver loop error: {exc!r}; safe outputs written',
                                    throttle_duration_sec=1.0)
            self._publish_safety(core.supervisor.state, core.supervisor.reason,
                                 core.supervisor.source)

    def _step(self, core):
        result = core.cycle()
        out = result.safety
        for event in out.events:
            text = f'safety: {event.old.name} -> {event.new.name}: {event.reason} ' \
                   f'({event.source})'
            # one call site per severity (rclpy's logger requires it)
            if event.new == 2:
                self.get_logger().warn(text)
            else:
                self.get_logger().info(text)
        self._publish_safety(out.state, out.reason, out.source)
        self._saturation_count += int(result.saturated.sum())
        if self._active:
            self._publish_data(result)
        now = time.monotonic()
        if self._next_stats_s is None:
            self._next_stats_s = now + core.config.stats_period_s
        elif now >= self._next_stats_s:
            self._next_stats_s = now + core.config.stats_period_s
            self._report_stats(core)

    def _stamp(self, t_mono):
        """ROS time of a monotonic instant (the input's read time)."""
        now = self.get_clock().now()
        age_ns = int((time.monotonic() - t_mono) * 1e9)
        return Time(nanoseconds=now.nanoseconds - age_ns,
                    clock_type=now.clock_type).to_msg()

    def _publish_data(self, r):
        cfg = self._core.config
        if r.q is not None and r.t_joint_s is not None:
            msg = JointState()
            msg.header.stamp = self._stamp(r.t_joint_s)
            msg.name = list(cfg.joints)
            msg.position = [float(x) for x in r.q]
            self._reported_round_trip = self._round_trip.on_sample(
                msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, time.monotonic_ns())
            self._pubs['joints'].publish(msg)
        # Each force sample once: the RDT backend keeps its newest record while the sensor is
        # silent (and the core keeps it while the link is down); re-sending it would hand the
        # admittance a stale force as if it were a new sample.
        if r.wrench is not None and r.t_force_s is not None and \
                r.t_force_s != self._wrench_published_t:
            self._wrench_published_t = r.t_force_s
            w = WrenchStamped()
            w.header.stamp = self._stamp(r.t_force_s)
            w.header.frame_id = 'ft_sensor'
            (w.wrench.force.x, w.wrench.force.y, w.wrench.force.z,
             w.wrench.torque.x, w.wrench.torque.y, w.wrench.torque.z) = \
                (float(x) for x in r.wrench)
            self._pubs['wrench'].publish(w)
        v = ValveState()
        v.header.stamp = self._stamp(r.t_joint_s if r.t_joint_s is not None else r.now_s)
        v.name = list(cfg.joints)
        v.commanded = [float(x) for x in r.commanded]
        v.applied = [float(x) for x in r.applied]
        p_atm = self._model.valves.p_atm_pa
        v_e, v_r, _ = cfg.valves.pair_volts(r.safety.u)
        v.pressure_1 = [float(p_atm + cfg.pa_per_volt * x) for x in v_e]
        v.pressure_2 = [float(p_atm + cfg.pa_per_volt * x) for x in v_r]
        v.saturated = [bool(x) for x in r.saturated]
        v.saturation_count = self._saturation_count
        counts = r.safety.counts
        v.refused_count = int(counts['refused'] + counts['duplicates']
                              + self._core.shape_refused)
        v.round_trip, v.demand_age = self._reported_round_trip
        v.late_count = self._round_trip.late_count
        self._pubs['valves'].publish(v)

    def _publish_safety(self, state, reason, source):
        key = (int(state), reason, source)
        if key != self._last_status:
            self._publish_status(*key)

    def _publish_status(self, state, reason, source):
        self._last_status = (int(state), reason, source)
        msg = SafetyStatus(state=int(state), reason=reason, source=source)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._status_pub.publish(msg)

    def _report_stats(self, core):
        text = core.stats.text()
        summary = core.stats.summary()
        core.stats.reset()
        self.get_logger().info(f'loop: {text}')
        status = DiagnosticStatus(name=f'{NODE_NAME}: loop', hardware_id=core.analog.device)
        late = summary.get('late', 0)
        status.level = DiagnosticStatus.OK if late == 0 else DiagnosticStatus.WARN
        status.message = text
        status.values = [KeyValue(key=k, value=f'{v:.3f}' if isinstance(v, float) else str(v))
                         for k, v in summary.items()]
        status.values.append(KeyValue(key='commands_ignored_inactive',
                                      value=str(self._ignored_commands)))
        links = []
        for backend in (core.analog, core.force_backend):
            if backend is None:
                continue
            h = backend.health
            links.append(DiagnosticStatus(
                name=f'{NODE_NAME}: {backend.device}', hardware_id=backend.device,
                level=DiagnosticStatus.OK if h.connected else DiagnosticStatus.ERROR,
                message='connected' if h.connected else (h.reason or 'not connected'),
                values=[KeyValue(key='errors', value=str(h.errors)),
                        KeyValue(key='reconnects', value=str(h.reconnects)),
                        KeyValue(key='exchanges', value=str(h.exchanges))]))
        arr = DiagnosticArray(status=[status] + links)
        arr.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(arr)

    def _on_event(self, level, text):
        if level == 'error':
            self.get_logger().error(text)
        elif level == 'warn':
            self.get_logger().warn(text)
        else:
            self.get_logger().info(text)

    # -- topics and services ----------------------------------------------------
    def _on_command(self, msg):
        self._round_trip.on_command(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                                    msg.demand_age, time.monotonic_ns())
        if not self._active or self._core is None:
            self._ignored_commands += 1
            return
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        # The stamp is the sample's (this node's clock, see _stamp): a command answering a sample
        # older than timeouts.command, or stamped ahead of now, is refused by the safety module.
        verdict = self._core.on_command(time.monotonic(), stamp, list(msg.name),
                                        list(msg.voltage), list(msg.demand_age),
                                        stamp_now_s=self.get_clock().now().nanoseconds * 1e-9)
        if not verdict.accepted:
            self.get_logger().warn(f'valve command refused: {verdict.reason}',
                                   throttle_duration_sec=1.0)

    def _on_stop(self, request, response):
        if self._core is None:
            response.success = True
            response.message = 'not configured: the driver drives no valves'
            return response
        self._core.stop('stop requested', 'service')
        response.success = True
        response.message = 'protective stop latched: controlled stop to the float state'
        return response

    def _on_reset(self, request, response):
        if self._core is None or not self._active:
            response.success = False
            response.message = ('reset refused: the driver is not active '
                                '(configure and activate it first)')
            return response
        response.success, response.message = self._core.reset()
        return response

    def _on_tare(self, request, response):
        if self._core is None:
            response.success = False
            response.message = 'tare refused: the driver is not configured'
            return response
        response.success, response.message = self._core.take_tare()
        return response


def _plain(value):
    """ROS parameter values as plain Python (arrays as lists)."""
    if isinstance(value, (list, tuple)):
        return list(value)
    if hasattr(value, 'tolist'):
        return value.tolist()
    return value


def _autostart(node):
    if node.autostart and node.trigger_configure() == TransitionCallbackReturn.SUCCESS:
        node.trigger_activate()


def main(args=None):
    return run_node(DriverNode, args, name=NODE_NAME, config_errors=(DriverConfigError,),
                    on_start=_autostart, on_stop=lambda node: node.release_hardware())


if __name__ == '__main__':
    sys.exit(main())
