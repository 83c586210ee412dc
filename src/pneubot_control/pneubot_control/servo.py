"""The joint servo of one sample, ROS-free: what ``servo_node`` runs per /joint_states.

Per joint (Richardson et al. 2005, Sections 3-4 and 6):

    U_des = C(demand, measured)            feedback: PID or RST pole placement
    U_ff  = (g(q) - tau_ex) / k_tau        feed-forward: the model's gravity torque (optional)
                                           and the torque opposing the patient's
          + (tau_id(q_d, qd_d, qdd_d) - g(q_d)) / k_tau
                                           optional (dynamics_feedforward): the inverse
                                           dynamics of the desired motion (feedforward.py)
    U_act = sat((U_des + U_ff) / g(theta)) linearising element, then the valve range

with k_tau the torque per volt at the linkage's reference angle and g(theta)
the normalised linkage gain, both from the robot model. The feedback
controller's own clamp is kept at the valve range expressed in torque-linear
units (u_limit * g(theta)), so its anti-windup sees the real saturation.

Example
-------
>>> servo = Servo(ServoConfig(), RobotModel.load())          # doctest: +SKIP
>>> step = servo.update(q_meas, demand, tau_ex)              # doctest: +SKIP
>>> step.output                                              # V per joint

:class:`DemandMatcher` pairs each joint-states sample with the joint demand
that answers it (docs/design.md, "One control cycle", step 3, and "The stamp
rule"): in lockstep the demand stamped like the sample, in realtime the newest.
"""
from __future__ import annotations

import bisect
import functools
import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from pneubot_control.errors import ControlConfigError
from pneubot_control.feedforward import InverseDynamicsFeedforward
from pneubot_control.linearise import Lineariser
from pneubot_control.pid import Pid, PidGains
from pneubot_control.rst import RstController, design_rst
from pneubot_control.selftune import AdaptiveRst, SelfTuneConfig
from pneubot_common.estimate import DEFAULT_CUTOFF_HZ, VelocityEstimator

__all__ = ['RstSpec', 'ServoConfig', 'ServoStep', 'Servo', 'CONTROLLERS', 'Demand', 'DemandMatcher']

CONTROLLERS = ('pid', 'pole_placement')


@dataclass
class RstSpec:
    """Plant model and design of one joint's pole-placement controller.

    ``adaptive``: self-tuning (selftune.AdaptiveRst, settings in ServoConfig.selftune): the
    model is re-identified online and the design redone from it; a reconfigure starts it again
    from this model.
    """

    a: tuple = (-1.76, 0.76)
    b: tuple = (0.0845,)
    delay: int = 2
    adaptive: bool = False


@dataclass
class ServoConfig:
    """Everything the servo needs besides the robot model (units in the names)."""

    dt_s: float = 0.01
    controller: str = 'pid'
    joints: tuple = ('joint1', 'joint2', 'joint3')
    pid: dict = field(default_factory=lambda: {
        j: PidGains(kp=0.45, ki=1.2, kd=0.012, derivative_filter_s=0.02) for j in ('joint1', 'joint2', 'joint3')})
    rst: dict = field(default_factory=lambda: {j: RstSpec() for j in ('joint1', 'joint2', 'joint3')})
    model_dt_s: float = 0.01
    pole_re: float = 0.3
    pole_im: float = 0.05
    integral: bool = False
    # Auxiliary observer poles of the RST design (z-plane, real in [0, 1)): robustness to an
    # unmodelled delay, the demand response unchanged (rst.py, docs/method.md).
    auxiliary_poles: tuple = ()
    demand_filter_hz: float = 6.0
    demand_filter_order: int = 1
    antiwindup: bool = True
    linearise: bool = True
    feedforward: bool = True
    gravity_compensation: bool = True
    u_limit_v: float = 0.12
    velocity_filter_hz: float = DEFAULT_CUTOFF_HZ
    # Inverse-dynamics feed-forward of the desired motion (Servo.update's demand_velocity and
    # demand_acceleration); damping per joint in N·m·s/rad, None: the URDF's joint damping.
    # With it on, pole placement runs as error feedback, T = S (rst.py): the feed-forward carries
    # the demand, the feedback the error.
    dynamics_feedforward: bool = False
    dynamics_damping_nm_s_per_rad: tuple | None = None
    selftune: SelfTuneConfig = field(default_factory=SelfTuneConfig)

    def validate(self):
        if self.controller not in CONTROLLERS:
            raise ControlConfigError(f'controller = {self.controller!r}: one of {", ".join(CONTROLLERS)}')
        if not (math.isfinite(self.dt_s) and 1e-4 <= self.dt_s <= 1.0):
            raise ControlConfigError(f'dt_s = {self.dt_s!r} s: allowed [0.0001, 1]')
        if abs(self.model_dt_s - self.dt_s) > 1e-9:
            raise ControlConfigError(
                f'pole_placement.sample_time = {self.model_dt_s} s but the servo runs at {self.dt_s} s: '
                'convert the model (pneubot_control.sysid.resample_model) or identify it at this rate '
                '(./pneubot identify --rate)')
        if not (0.0 <= self.pole_re ** 2 + self.pole_im ** 2 < 1.0):
            raise ControlConfigError(
                f'poles {self.pole_re} ± {self.pole_im}j: must lie inside the unit circle')
        aux = tuple(self.auxiliary_poles)
        if not all(isinstance(p, (int, float)) and math.isfinite(p) and 0.0 <= p < 1.0 for p in aux):
            raise ControlConfigError(
                f'auxiliary_poles = {list(aux)!r} (z-plane): allowed real poles in [0, 1), or none')
        if not (0.0 <= self.demand_filter_hz < 0.5 / self.dt_s):
            raise ControlConfigError(
                f'demand_filter_hz = {self.demand_filter_hz} Hz: allowed [0, {0.5 / self.dt_s:g}) (0 disables)')
        if self.demand_filter_order not in (1, 2):
            raise ControlConfigError(f'demand_filter_order = {self.demand_filter_order}: 1 or 2')
        if not (math.isfinite(self.u_limit_v) and 0.0 < self.u_limit_v <= 10.0):
            raise ControlConfigError(f'u_limit_v = {self.u_limit_v} V: allowed (0, 10]')
        if not (0.0 < self.velocity_filter_hz < 0.5 / self.dt_s):
            raise ControlConfigError(
                f'velocity_filter_hz = {self.velocity_filter_hz} Hz: allowed (0, {0.5 / self.dt_s:g})')
        if self.dynamics_damping_nm_s_per_rad is not None:
            damp = np.asarray(self.dynamics_damping_nm_s_per_rad, dtype=float).reshape(-1)
            if damp.shape != (len(self.joints),) or not np.all(np.isfinite(damp)) or np.any(damp < 0):
                raise ControlConfigError(
                    f'dynamics_damping_nm_s_per_rad = {self.dynamics_damping_nm_s_per_rad!r} N·m·s/rad: '
                    f'allowed {len(self.joints)} values in [0, inf), one per joint, or None')
        for j in self.joints:
            if j not in self.pid or j not in self.rst:
                raise ControlConfigError(f'joint {j}: needs pid.{j}.* and pole_placement.{j}.* entries')
            self.pid[j].validate()
        if any(self.rst[j].adaptive for j in self.joints):
            self.selftune.validate()
        return self


@dataclass
class ServoStep:
    """Every term of one sample, per joint (arrays in joint order; V unless stated)."""

    demand: np.ndarray          # rad, after joint-limit clamping
    measured: np.ndarray        # rad
    error: np.ndarray           # rad
    velocity_estimate: np.ndarray   # rad/s
    feedback: np.ndarray        # U_des
    feedforward: np.ndarray     # U_ff
    output_unsaturated: np.ndarray  # U_act before the valve range
    output: np.ndarray          # U_act, sent to the valves
    demand_clamped: np.ndarray  # bool
    linearise_clamped: np.ndarray   # bool


class Servo:
    """Three joint loops with linearising element, feed-forward and saturation."""

    def __init__(self, config: ServoConfig, model):
        self.cfg = config.validate()
        self.model = model
        self.n = len(config.joints)
        idx = {j: i for i, j in enumerate(model.joint_names)}
        # An index array, not a list: numpy converts a list index on every use (per sample).
        self._idx = np.array([idx[j] for j in config.joints], dtype=np.intp)
        self.lower = model.lower[self._idx]
        self.upper = model.upper[self._idx]
        self.k_tau = np.array([model.torque_per_volt(j) for j in config.joints])
        self.linearisers = self._linearisers(config)
        self._controllers = self._build(config)
        self._dynamics = InverseDynamicsFeedforward(model, config.joints,
                                                    config.dynamics_damping_nm_s_per_rad)
        # The velocity estimate the paper used: the differentiated potentiometer angle, low-passed.
        self._velocity = VelocityEstimator.from_cutoff(config.velocity_filter_hz, config.dt_s, self.n)
        self._last_feedback = np.zeros(self.n)
        self._origin = np.zeros(self.n)
        self._last_demand = np.zeros(self.n)

    # ------------------------------------------------------------------ build
    def _linearisers(self, cfg):
        # The model's gain bound to the joint (a partial, not a lambda: one call less per use);
        # Lineariser.gain takes float() of its result.
        return [Lineariser(functools.partial(self.model.linearising_gain, j)) if cfg.linearise
                else Lineariser.identity() for j in cfg.joints]

    def _build(self, cfg):
        out = []
        for j in cfg.joints:
            if cfg.controller == 'pid':
                gains = replace(cfg.pid[j], u_min=-cfg.u_limit_v, u_max=cfg.u_limit_v)
                out.append(Pid(gains, cfg.dt_s))
            else:
                spec = cfg.rst[j]
                design = design_rst(list(spec.a), list(spec.b), int(spec.delay),
                                    [complex(cfg.pole_re, cfg.pole_im), complex(cfg.pole_re, -cfg.pole_im)],
                                    cfg.dt_s, demand_filter_hz=cfg.demand_filter_hz,
                                    demand_filter_order=cfg.demand_filter_order, integral=cfg.integral,
                                    auxiliary_poles=tuple(cfg.auxiliary_poles),
                                    error_feedback=cfg.dynamics_feedforward)
                kind = AdaptiveRst if spec.adaptive else RstController
                extra = (cfg.selftune,) if spec.adaptive else ()
                out.append(kind(design, *extra, -cfg.u_limit_v, cfg.u_limit_v, antiwindup=cfg.antiwindup))
        return out

    def reconfigure(self, config: ServoConfig, measured):
        """Swap controller kind, gains or design bumplessly: the new one continues from the last output."""
        config.validate()
        if config.controller == 'pid' and self.cfg.controller == 'pid' and config.dt_s == self.cfg.dt_s:
            # Same kind: keep each PID's state (error, filtered derivative) and re-base its
            # integrator on the new gains (Pid.set_gains), so the output does not step.
            new = self._controllers
            for i, j in enumerate(config.joints):
                new[i].set_gains(replace(config.pid[j], u_min=-config.u_limit_v, u_max=config.u_limit_v))
        else:
            # A new kind or design takes over from the last output at the present error: the
            # demand it answers is the last one, not the measurement (no k_p e step).
            new = self._build(config)
            for i, ctl in enumerate(new):
                ctl.reset(float(measured[i] - self._origin[i]), float(self._last_feedback[i]),
                          demand=float(self._last_demand[i] - self._origin[i]))
        if (config.velocity_filter_hz, config.dt_s) != (self.cfg.velocity_filter_hz, self.cfg.dt_s):
            # A new cut-off takes effect at once; the estimate and the last angle carry over.
            self._velocity = self._velocity.with_cutoff(config.velocity_filter_hz, config.dt_s)
        if config.dynamics_damping_nm_s_per_rad != self.cfg.dynamics_damping_nm_s_per_rad:
            self._dynamics = InverseDynamicsFeedforward(self.model, config.joints,
                                                        config.dynamics_damping_nm_s_per_rad)
        self.cfg = config
        self._controllers = new
        self.linearisers = self._linearisers(config)

    def reset(self, measured, feedback_v=None):
        """Restart from the measured pose: controllers hold it, starting from ``feedback_v`` (U_des)."""
        fb = np.zeros(self.n) if feedback_v is None else np.asarray(feedback_v, dtype=float)
        # The controllers work on angles relative to the pose at the reset: a pole-placement
        # design whose identified A(1) is not exactly 0 has a DC gain of 1 + eps, and eps times
        # an absolute angle of -1.9 rad is a few mrad of steady error; times a deviation, nothing.
        self._origin = np.asarray(measured, dtype=float).copy()
        for i, ctl in enumerate(self._controllers):
            ctl.reset(0.0, float(fb[i]))
        self._last_feedback = fb.copy()
        self._last_demand = self._origin.copy()
        self._velocity.reset(measured)

    def holding_feedback(self, measured):
        """U_des that balances gravity at the measured pose (torque-linear V): a bumpless start.

        Zero with gravity compensation on: the feed-forward then carries the gravity torque.
        """
        if self.cfg.gravity_compensation:
            return np.zeros(self.n)
        q = np.zeros(3)
        q[self._idx] = measured
        u = self.model.balance_voltage(q)[self._idx]
        g = np.array([lin.gain(measured[i])[0] for i, lin in enumerate(self.linearisers)])
        return u * g

    # ------------------------------------------------------------------ one sample
    def update(self, measured, demand, tau_ex=None, demand_velocity=None, demand_acceleration=None):
        """One control sample: measured and demanded angles (rad), tau_ex (N·m) -> ServoStep.

        ``demand_velocity`` (rad/s) and ``demand_acceleration`` (rad/s^2) of the desired
        trajectory feed the inverse dynamics when ``dynamics_feedforward`` is on (either
        may be None: zero).
        """
        cfg = self.cfg
        q = np.asarray(measured, dtype=float)
        d_raw = np.asarray(demand, dtype=float)
        # np.clip's result (NaN passes through both) without its Python-level dispatch.
        d = np.minimum(np.maximum(d_raw, self.lower), self.upper)
        clamped = d != d_raw
        vel = self._velocity.update(q)
        ff = np.zeros(self.n)
        if cfg.feedforward and tau_ex is not None:
            ff = -np.asarray(tau_ex, dtype=float) / self.k_tau
        if cfg.gravity_compensation:
            q_full = np.zeros(3)
            q_full[self._idx] = q
            ff = ff + self.model.gravity(q_full)[self._idx] / self.k_tau
        if cfg.dynamics_feedforward and (demand_velocity is not None or demand_acceleration is not None):
            zero = np.zeros(self.n)
            ff = ff + self._dynamics.motion_volts(
                d, zero if demand_velocity is None else demand_velocity,
                zero if demand_acceleration is None else demand_acceleration)
        fb, u_unsat, u, lin_clamped = [], [], [], []
        lim = cfg.u_limit_v
        # The per-joint work in Python floats (the same IEEE double operations as on numpy
        # scalars, without their per-operation cost); the arrays are built once at the end.
        loop = zip(self._controllers, self.linearisers, q.tolist(), d.tolist(), ff.tolist(),
                   self._origin.tolist())
        for ctl, lin, q_i, d_i, ff_i, origin_i in loop:
            # One gain per joint and sample: the clamp below and the linearising element
            # use the same guarded g(q_i).
            g, lin_clamped_i = lin.gain(q_i)
            if isinstance(ctl, (RstController, AdaptiveRst)):
                # The RST clamp in torque-linear units, less the feed-forward share, so its
                # anti-windup sees the valves' real saturation.
                ctl.u_min = min(-lim * g - ff_i, -1e-6)
                ctl.u_max = max(lim * g - ff_i, 1e-6)
            res = ctl.update(d_i - origin_i, q_i - origin_i)
            fb.append(res.u)
            u_act = lin.divide(res.u + ff_i, g)
            u_unsat.append(u_act)
            u.append(min(max(u_act, -lim), lim))
            lin_clamped.append(lin_clamped_i)
        fb = np.array(fb, dtype=float)
        self._last_feedback = fb
        self._last_demand = d.copy()
        return ServoStep(d, q, d - q, vel, fb, ff, np.array(u_unsat, dtype=float), np.array(u, dtype=float),
                         clamped, np.array(lin_clamped, dtype=bool))


# ---------------------------------------------------------------------------------- demand matching

class Demand(NamedTuple):
    """One joint demand as the servo uses it."""

    q: np.ndarray           # rad, demand per joint
    tau_ex: np.ndarray      # N·m, the patient's torque per joint (its feed-forward opposes it)
    stamp_s: float          # s, stamp of the sample it answers


class DemandMatcher:
    """Pairs each joint-states sample with its joint demand, and ages the demand used.

    In lockstep (``sample(..., match_exact=True)``) a sample is answered by the
    demand stamped exactly like it; if that has not come, the sample waits for it
    (``add`` releases it), and is answered with the newest demand when the next
    sample comes or when the caller's wait runs out (``waited_s``, ``release``).
    Otherwise a sample is answered at once with the newest demand. A demand older
    than the newest one, or stamped more than ``ahead_s`` after the newest sample,
    is refused (``refusal``): it would replace the newest, its age latching a stop,
    or stay "newest" until real demands catch up with its stamp.

    The age of a demand at a sample (``age_s``) counts the samples between the
    demand's and this one, times ``dt_s`` (docs/design.md, "Safety": a stall of
    the whole machine takes no samples and ages nothing); beyond the last
    ``sample_memory`` samples, the stamp difference.

    Parameters
    ----------
    dt_s : float
        Sample period, s.
    ahead_s : float, optional
        s, how far after the newest sample a demand's stamp may be.
    keep : int, optional
        Demands kept for matching, the newest.
    sample_memory : int, optional
        Sample stamps kept for the age count.

    Sample keys are any ordered, hashable exact form of the stamp (the node's is
    (sec, nanosec)); payloads are what the caller needs to run the sample.
    """

    def __init__(self, dt_s, ahead_s=0.05, keep=50, sample_memory=64):
        self.dt_s = float(dt_s)
        self.ahead_s = float(ahead_s)
        self.keep = int(keep)
        self.sample_memory = int(sample_memory)
        self.demands = {}               # sample key -> Demand
        self.latest = None              # the newest Demand accepted
        self.waiting = None             # (key, payload): the sample waiting for its demand (lockstep)
        self.waiting_since_s = None     # the caller's clock when it began waiting, s
        self.last_stamp_s = None        # stamp of the newest sample, s
        self.recent_stamps = []         # stamps of the last sample_memory samples, s (increasing)

    def refusal(self, demand):
        """Why ``demand`` is refused, as (kind, text), or None if it may be added."""
        if self.latest is not None and demand.stamp_s < self.latest.stamp_s:
            return ('demand_old', f'refused joint_demand stamped {demand.stamp_s:.6f} s: older than the newest '
                                  f'one, {self.latest.stamp_s:.6f} s')
        if self.last_stamp_s is not None and demand.stamp_s > self.last_stamp_s + self.ahead_s:
            return ('demand_future', f'refused joint_demand stamped {demand.stamp_s:.6f} s: '
                                     f'{demand.stamp_s - self.last_stamp_s:.3f} s after the newest joint state')
        return None

    def add(self, key, demand):
        """Take a demand (check ``refusal`` first); the payload of the sample it releases, or None."""
        self.latest = demand
        self.demands[key] = demand
        if len(self.demands) > self.keep:
            for k in sorted(self.demands)[:-self.keep]:
                del self.demands[k]
        if self.waiting is not None and self.waiting[0] == key:
            payload = self.waiting[1]
            self.waiting = None
            return payload
        return None

    def sample(self, key, stamp_s, payload, match_exact, now_s=0.0):
        """A new sample; the (payload, Demand or None) pairs to run now, in order.

        ``match_exact``: lockstep with someone publishing demands. ``now_s``: the caller's clock
        (s), for ``waited_s``. Demand None: none since the start or the last ``restart``.
        """
        self.last_stamp_s = stamp_s
        self.recent_stamps.append(stamp_s)
        if len(self.recent_stamps) > self.sample_memory:
            del self.recent_stamps[0]
        if not match_exact:
            return [(payload, self.latest)]
        entry = self.demands.get(key)
        if entry is not None:
            return [(payload, entry)]
        # The demand of the previous waiting sample never came: answer it with the newest one.
        run = [] if self.waiting is None else [(self.waiting[1], self.latest)]
        self.waiting, self.waiting_since_s = (key, payload), now_s
        return run

    def waited_s(self, now_s):
        """How long (s, the caller's clock) a sample has waited for its demand; None if none waits."""
        if self.waiting is None or self.waiting_since_s is None:
            return None
        return now_s - self.waiting_since_s

    def release(self):
        """Stop waiting: (payload, newest Demand or None) of the waiting sample, or None if none waits."""
        if self.waiting is None:
            return None
        payload = self.waiting[1]
        self.waiting = None
        return payload, self.latest

    def restart(self, stamp_s):
        """A reset at sample ``stamp_s``: drop the demands computed for samples before it."""
        self.demands = {k: v for k, v in self.demands.items() if v.stamp_s >= stamp_s - 1e-9}
        if self.latest is not None and self.latest.stamp_s < stamp_s - 1e-9:
            self.latest = None

    def age_s(self, now_s, then_s):
        """Age at sample ``now_s`` of what answered sample ``then_s``, s: the samples between, times dt_s."""
        stamps = self.recent_stamps
        if not stamps or then_s < stamps[0] - 1e-6:
            return max(0.0, now_s - then_s)
        n = bisect.bisect_right(stamps, now_s + 1e-6) - bisect.bisect_right(stamps, then_s + 1e-6)
        return max(0, n) * self.dt_s
