"""Safety supervisor: the last word before the valves.

One module, shared by ``pneubot_sim`` and ``pneubot_driver``, that decides
each control cycle which voltage reaches the valve pair of each joint
(docs/design.md, "Safety").  It
imports no ROS: the node turns messages and clocks into plain numbers, calls
:meth:`SafetySupervisor.on_command` for each ``/valve_command`` and
:meth:`SafetySupervisor.step` once per control cycle, and publishes what
comes back.

States (numbers as the ``pneubot_msgs/SafetyStatus`` constants)::

    NOT_STARTED --reset()--> OK --trigger--> PROTECTIVE_STOP --reset()--> OK
         |                                        ^
         +-------------------stop()---------------+

Triggers, checked in this order, each latching ``PROTECTIVE_STOP`` from OK:

===========================  ====================================  ===========
trigger                      reason (start of the text)            source
===========================  ====================================  ===========
NaN/Inf in a command         ``NaN in valve command (joint2)``     command
demand age > demand timeout  ``joint demand stale``                command
no command for timeout       ``no valve command for 60 ms``        watchdog
own sensors not fresh        ``sensors silent``                    sensors
joint angle reading failed   ``joint angle reading failed``        sensors
force reading not finite     ``force reading not finite``          sensors
|F| above the force limit    ``force 72.0 N above limit 60 N``     force
end-point outside the box    ``end-point (...) outside workspace`` workspace
late cycles in a row         ``10 late cycles in a row``           timing
``/safety/stop``             ``stop requested``                    service
===========================  ====================================  ===========

The first two act when the command arrives, the rest in :meth:`step`.  While
latched, the first cause is kept as the reason; later triggers do not
restart the ramp.  A command outside the valve range is clamped and counted,
not latched: saturation is normal operation.  A command stamped more than
``timeouts.command`` ago, or in the future, is refused and counted, not
latched, when the caller gives the time on the stamps' clock
(:meth:`SafetySupervisor.on_command`, ``stamp_now_s``).

Samples, not seconds: given the control period (``period_s``, as the sim and the driver
do), "no valve command for ``timeouts.command``" means that many samples left unanswered
(50 ms = 5 samples at 100 Hz), and a command is stale when it answers none of the last that
many samples (``SafetyInputs.sample_stamp_s``). A dead controller stops the robot within the
same 5 samples as before; a cycle that itself came late, because the whole machine stalled
(a virtual machine's host not running it for 100 ms, say), leaves no sample unanswered and
stops nothing: the late cycles are counted (``timeouts.late_cycles`` in a row latch), and a
simulated plant does not move while its cycle waits. Without ``period_s`` the timeouts are
wall-clock seconds.

Safe state ("float"): per joint the voltage that balances the modelled
residual gravity torque at the current pose, with velocity damping,

.. math:: u_f(q, \\dot q) = u_g(q) - d \\, \\dot q

supplied by the caller as ``float_voltage(q, qd_est)`` (see
:func:`make_float_voltage`).  Where the joint angle itself failed
(``q is None`` or not finite) the safe value is 0 V per joint: equal chamber
pressures.  Entering the safe state is a controlled stop, a linear ramp from
the voltage applied at the instant of the latch, :math:`u_0`, latched at time
:math:`t_0`,

.. math:: u(t) = (1 - \\alpha) u_0 + \\alpha u_f(t), \\quad
          \\alpha = \\min\\left(1, \\frac{t - t_0}{T_{stop}}\\right)

so with a constant float value the change per cycle of length
:math:`\\Delta t` is :math:`|u_0 - u_f| \\Delta t / T_{stop}` and the float
value is reached at :math:`t_0 + T_{stop}`; afterwards the output tracks
:math:`u_f`.  A linear ramp is used rather than a cosine one because its
largest step per cycle is the smallest possible for a given stop time (a
cosine ramp's is pi/2 times larger).  This is a stop category 2 in the sense
of IEC 60204-1, 9.2.2 (controlled stop, power left on the actuators), the
protective stop of ISO 10218-1, 5.5.3.

Start-up: the supervisor starts latched as ``NOT_STARTED`` and outputs the
float value itself, with no ramp, since no command has been applied that it
could step away from (the driver sets its valve outputs to this value when
it opens them).  After :meth:`SafetySupervisor.reset` (from ``NOT_STARTED``
or ``PROTECTIVE_STOP``) the stored command is applied as it is, without a
ramp: the servo and admittance nodes watch ``/safety/status`` and restart
bumplessly from the measured pose on the transition to OK, so the first
command after a reset is expected to be close to what the valves already
hold.  A servo that does not do so will see a step at the reset.

Times are in seconds on one monotonic clock (wall clock in ``realtime``,
simulated time in ``lockstep``); voltages in V, angles in rad, forces in N,
positions in m in the task frame (x vertical up, y horizontal reach, origin
on the joint2 axis).

Examples
--------
>>> import numpy as np
>>> cfg = SafetyConfig()
>>> sup = SafetySupervisor(cfg, ['joint1', 'joint2', 'joint3'],
...                        lambda q, qd: np.zeros(3))
>>> inputs = SafetyInputs(now_s=0.0, q=np.zeros(3), qd_est=np.zeros(3),
...                       endpoint_xy=np.array([0.0, 0.5]), force_n=0.0)
>>> sup.on_command(0.0, 0.0, [1.0, 2.0, 3.0], 0.0,
...                ['joint1', 'joint2', 'joint3']).accepted
True
>>> sup.reset(inputs)
(True, 'reset; cleared: not started')
>>> sup.step(inputs).u
array([1., 2., 3.])
"""

from __future__ import annotations

import collections
import math
import threading
from typing import Any, Callable, Optional, Sequence, Union

import numpy as np

from pneubot_common.errors import SafetyConfigError
from pneubot_common.safety_config import SafetyConfig, TaskWorkspace
# The cycle's data and helpers (re-exported: callers import them from here too).
from pneubot_common.safety_cycle import (TIME_EPS_S, STAMP_SLACK_S, CommandVerdict, FloatVoltage, SafetyInputs,
                                         SafetyOutput, SafetyState, SafetyTransition, finite_or_none,
                                         nonfinite_word, make_float_voltage, samples_fresh)

__all__ = [
    'SafetyState',
    'TaskWorkspace',
    'SafetyConfig',
    'SafetyInputs',
    'CommandVerdict',
    'SafetyTransition',
    'SafetyOutput',
    'SafetySupervisor',
    'make_float_voltage',
    'samples_fresh',
    'STAMP_SLACK_S',
]

# ---------------------------------------------------------------------------
# The supervisor
# ---------------------------------------------------------------------------


class SafetySupervisor:
    """Latching protective stop between the servo and the valves.

    Parameters
    ----------
    config : SafetyConfig
        Thresholds; validated here against ``len(joint_names)``.
    joint_names : sequence of str
        Joint order of every array in and out (``joint1..3``).
    float_voltage : callable
        ``float_voltage(q, qd_est) -> array`` of the float (safe) voltages,
        V, at pose ``q`` (rad) and velocity ``qd_est`` (rad/s); see
        :func:`make_float_voltage`.  Not called when ``q`` failed (0 V is
        used).  Entries that are not finite are replaced by 0 V.
    on_transition : callable, optional
        Called with a :class:`SafetyTransition` at each state change, at
        once.  The same transitions are also returned, once each, in
        :attr:`SafetyOutput.events` of the next :meth:`step`: a node uses
        one of the two.

    Notes
    -----
    Methods may be called from several threads: one lock guards the state.
    See the module docstring for the triggers, the ramp and the reset rule.
    """

    def __init__(self, config: SafetyConfig, joint_names: Sequence[str],
                 float_voltage: FloatVoltage,
                 on_transition: Optional[Callable[[SafetyTransition], None]]
                 = None, period_s: Optional[float] = None) -> None:
        names = list(joint_names)
        if period_s is not None and not (math.isfinite(float(period_s)) and 1e-4 <= float(period_s) <= 1.0):
            raise SafetyConfigError(f'period_s = {period_s!r} s: allowed [0.0001, 1] s (the control period)')
        if not names or len(set(names)) != len(names) or \
                not all(isinstance(n, str) and n for n in names):
            raise SafetyConfigError(
                f'joint_names = {names!r}: allowed a non-empty list of '
                'distinct non-empty strings')
        if not callable(float_voltage):
            raise SafetyConfigError(
                f'float_voltage = {float_voltage!r}: allowed a callable '
                '(q, qd_est) -> voltages')
        config.validate(n_joints=len(names))
        self._config = config
        self._names = names
        self._name_set = frozenset(names)
        self._index = {n: i for i, n in enumerate(names)}
        self._n = len(names)
        self._float_voltage = float_voltage
        self._on_transition = on_transition
        self._u_lo = config.per_joint('u_min', self._n)
        self._u_hi = config.per_joint('u_max', self._n)
        # The cycle works on Python floats: on 3-element arrays each numpy call costs more
        # than its arithmetic. The range as (low, high) pairs per joint:
        self._u_range = tuple(zip(self._u_lo.tolist(), self._u_hi.tolist()))
        self._lock = threading.RLock()

        self._state = SafetyState.NOT_STARTED
        self._reason = 'not started'
        self._source = 'init'
        self._pending: list = []
        # Last accepted command, in supervisor joint order.
        self._u_cmd: Optional[np.ndarray] = None
        self._cmd_arrival_s: Optional[float] = None
        self._cmd_stamp_s: Optional[float] = None
        self._last_refusal: Optional[str] = None
        # What was applied, and the ramp of the current stop.
        self._u_applied: Optional[np.ndarray] = None
        self._last_step_s: Optional[float] = None
        self._last_inputs: Optional[SafetyInputs] = None
        self._ramp_from_u: Optional[np.ndarray] = None
        self._ramp_t0_s: Optional[float] = None
        self._late_in_row = 0
        self._counts = {'accepted': 0, 'refused': 0, 'duplicates': 0,
                        'clamped': 0, 'late': 0}
        # With the control period, the command timeout counts samples (see the module
        # docstring, "Samples, not seconds"): timeouts.command / period_s of them.
        self._period_s = None if period_s is None else float(period_s)
        self._cmd_samples = None if period_s is None else \
            max(1, int(round(config.command_timeout_s / float(period_s))))
        self._steps_since_cmd = 0          # cycles since the last accepted command
        self._recent_stamps: collections.deque = collections.deque(
            maxlen=self._cmd_samples or 1)

    # -- read-only views ----------------------------------------------------
    @property
    def config(self) -> SafetyConfig:
        return self._config

    @property
    def joint_names(self) -> list:
        return list(self._names)

    @property
    def state(self) -> SafetyState:
        return self._state

    @property
    def reason(self) -> str:
        return self._reason

    @property
    def source(self) -> str:
        return self._source

    @property
    def counts(self) -> dict:
        """Copy of the counters (see :class:`SafetyOutput`)."""
        with self._lock:
            return self._counts_copy()

    # -- commands -----------------------------------------------------------
    def on_command(self, now_s: float, stamp_s: float, u: Sequence[float],
                   demand_age_s: float,
                   joint_names: Sequence[str],
                   stamp_now_s: Optional[float] = None) -> CommandVerdict:
        """Check one ``/valve_command`` and store it if it is good.

        Parameters
        ----------
        now_s : float
            Arrival time, s, on the clock of :attr:`SafetyInputs.now_s`.
        stamp_s : float
            The command's stamp (the sample it answers), s.
        u : sequence of float
            Valve voltages, V, in the order of ``joint_names``.
        demand_age_s : float
            Age of the joint demand the servo used, s.
        joint_names : sequence of str
            Joint names of the command; any order, each joint exactly once.
        stamp_now_s : float, optional
            The time of arrival on the clock of the stamps, s.  When given,
            a command stamped more than ``command_timeout_s`` before it, or
            more than :data:`STAMP_SLACK_S` after it, is refused first,
            whatever else it holds: it answers an old sample (it would act
            on an old pose) or none yet.  None: the stamps' age is not
            checked, for a caller whose ``now_s`` is on another clock than
            the stamps (``pneubot_driver``: ``now_s`` monotonic, the stamps
            ROS time).  ``pneubot_sim`` passes its ``now_s``: one clock.

        Returns
        -------
        CommandVerdict
            Refused: a stamp too old or in the future (``stale_stamp``;
            counted as refused, not latched); wrong names or length, a
            non-numeric value; NaN/Inf in the voltages, stamp or age
            (latches); a stamp not newer than the last accepted one
            (counted as a duplicate, not latched); a demand older than
            ``demand_timeout_s`` (latches "joint demand stale").  A
            refused command never reaches the valves and does not feed the
            command watchdog.
        """
        now_s = self._finite_time(now_s, 'now_s')
        if stamp_now_s is not None:
            stamp_now_s = self._finite_time(stamp_now_s, 'stamp_now_s')
        with self._lock:
            if stamp_now_s is not None:
                if self._recent_stamps and self._cmd_samples:
                    stale = self._stamp_outside_samples(stamp_now_s, stamp_s)
                else:
                    stale = self._stamp_outside_window(stamp_now_s, stamp_s)
                if stale is not None:
                    # Not kept as the last refusal that blocks a reset: a late command says
                    # nothing of the next one, and a servo that is only late is caught by the
                    # command watchdog.
                    self._counts['refused'] += 1
                    return CommandVerdict(False, stale, stale_stamp=True)
            names = list(joint_names)
            if len(names) != self._n or self._name_set != set(names):
                return self._refuse(
                    f'joint names {names} do not match {self._names}')
            try:
                values = np.asarray(u, dtype=float)
            except (TypeError, ValueError):
                return self._refuse('valve voltages are not numbers')
            if values.shape != (self._n,):
                return self._refuse(
                    f'{values.size} valve voltages for {self._n} joints')
            values = values.tolist()      # floats: cheaper to check and reorder than numpy scalars
            for i, x in enumerate(values):
                if not math.isfinite(x):
                    return self._refuse_and_latch(
                        f'{nonfinite_word(x)} in valve command '
                        f'({names[i]})', now_s)
            try:
                stamp = float(stamp_s)
                age = float(demand_age_s)
            except (TypeError, ValueError):
                return self._refuse('stamp or demand age is not a number')
            for label, x in (('stamp', stamp), ('demand age', age)):
                if not math.isfinite(x):
                    return self._refuse_and_latch(
                        f'{nonfinite_word(x)} in valve command ({label})',
                        now_s)
            if self._cmd_stamp_s is not None and stamp <= self._cmd_stamp_s:
                self._counts['duplicates'] += 1
                if stamp == self._cmd_stamp_s:
                    why = f'duplicate stamp {stamp:.6f} s'
                else:
                    why = (f'out-of-order stamp {stamp:.6f} s, older than '
                           f'last accepted {self._cmd_stamp_s:.6f} s')
                return CommandVerdict(False, why)
            limit = self._config.demand_timeout_s
            if age > limit + TIME_EPS_S:
                return self._refuse_and_latch(
                    f'joint demand stale: age {age * 1e3:.0f} ms > '
                    f'{limit * 1e3:.0f} ms', now_s)
            ordered = [0.0] * self._n
            for name, x in zip(names, values):
                ordered[self._index[name]] = x
            self._u_cmd = np.array(ordered)
            self._cmd_arrival_s = now_s
            self._steps_since_cmd = 0
            self._cmd_stamp_s = stamp
            self._last_refusal = None
            self._counts['accepted'] += 1
            return CommandVerdict(True, 'accepted')

    def stop(self, reason: str = 'stop requested', source: str = 'service',
             now_s: Optional[float] = None) -> None:
        """Latch a protective stop (``/safety/stop``), also from NOT_STARTED.

        The ramp starts at ``now_s`` if given, else at the time of the last
        :meth:`step` (the voltage applied since then is the ramp's start),
        or at the next step if none has run.
        """
        t = None if now_s is None else self._finite_time(now_s, 'now_s')
        with self._lock:
            if t is None:
                t = self._last_step_s
            self._latch(reason, source, t, from_not_started=True)

    def reset(self, inputs_or_now: Union[SafetyInputs, float]
              ) -> tuple:
        """Clear a latch (``/safety/reset``) if, and only if, its cause is gone.

        Parameters
        ----------
        inputs_or_now : SafetyInputs or float
            The current measurements, or only the current time (s), in which
            case the measurements of the last :meth:`step` are judged.

        Returns
        -------
        ok : bool
        message : str
            On refusal, the cause still present, e.g. ``"reset refused: no
            valve command for 120 ms"``.

        Notes
        -----
        Conditions: the most recent valve command was accepted and arrived
        within ``command_timeout_s``; sensors fresh; joint angles, force and
        end-point valid; force within the limit; end-point in the
        workspace; the last cycle on time.  A ``stop()`` leaves no
        persistent cause.  After the reset the stored command is applied as
        it is (no ramp); the controllers are expected to restart bumplessly
        from the measured pose (module docstring).
        """
        with self._lock:
            if isinstance(inputs_or_now, SafetyInputs):
                inputs = inputs_or_now
                now_s = self._finite_time(inputs.now_s, 'inputs.now_s')
            else:
                now_s = self._finite_time(inputs_or_now, 'now_s')
                inputs = self._last_inputs
            if self._state == SafetyState.OK:
                return True, 'not latched: already OK'
            if inputs is None:
                return False, 'reset refused: no sensor sample yet'
            cause = self._first_cause(inputs, now_s, for_reset=True)
            if cause is not None:
                return False, f'reset refused: {cause[0]}'
            old_reason = self._reason
            self._ramp_from_u = None
            self._ramp_t0_s = None
            self._transition(SafetyState.OK, f'reset; cleared: {old_reason}',
                             'service', now_s)
            return True, f'reset; cleared: {old_reason}'

    # -- the control cycle ----------------------------------------------------
    def step(self, inputs: SafetyInputs) -> SafetyOutput:
        """Run the checks for one control cycle and return what to apply.

        In OK the last accepted command, clamped to [u_min, u_max]; in
        PROTECTIVE_STOP the ramp to, then the tracking of, the float value;
        in NOT_STARTED the float value.
        """
        now_s = self._finite_time(inputs.now_s, 'inputs.now_s')
        with self._lock:
            self._steps_since_cmd += 1
            if inputs.sample_stamp_s is not None:
                self._recent_stamps.append(float(inputs.sample_stamp_s))
            if inputs.late:
                self._counts['late'] += 1
                self._late_in_row += 1
            else:
                self._late_in_row = 0
            # Lists of floats up to the output (see __init__); the same operations, element
            # by element, as the array form, so the same numbers.
            q = self._angles(inputs.q)
            u_float_raw = self._float_value(inputs, q)
            u_float = _clip(u_float_raw, self._u_range)
            float_clamped = [a != b for a, b in zip(u_float, u_float_raw)]

            if self._state == SafetyState.OK:
                cause = self._first_cause(inputs, now_s, for_reset=False, q_ok=q is not None)
                if cause is not None:
                    self._latch(cause[0], cause[1], now_s)

            if self._state == SafetyState.OK:
                u_raw = self._u_cmd.tolist()
                u = _clip(u_raw, self._u_range)
                clamped = [a != b for a, b in zip(u, u_raw)]
            elif self._state == SafetyState.PROTECTIVE_STOP:
                u = self._ramp(now_s, u_float)
                clamped = float_clamped
            else:
                u = u_float
                clamped = float_clamped
            # Belt and braces: every path above is finite and in range (NaN -> 0 V; +/-Inf
            # clipped to the range, as nan_to_num and clip would).
            u = _clip([0.0 if math.isnan(x) else x for x in u], self._u_range)
            self._counts['clamped'] += sum(clamped)
            self._u_applied = np.array(u)
            self._last_step_s = now_s
            self._last_inputs = inputs
            events = tuple(self._pending)
            self._pending.clear()
            return SafetyOutput(u=np.array(u), state=self._state, reason=self._reason,
                                source=self._source, clamped=np.array(clamped, dtype=bool),
                                counts=self._counts_copy(),
                                u_float=np.array(u_float), events=events)

    # -- internals ----------------------------------------------------------
    @staticmethod
    def _finite_time(t: Any, label: str) -> float:
        x = float(t)
        if not math.isfinite(x):
            raise ValueError(f'{label} = {t!r} s: allowed a finite time')
        return x

    def _counts_copy(self) -> dict:
        counts = dict(self._counts)
        counts['late_in_row'] = self._late_in_row
        return counts

    def _stamp_outside_window(self, stamp_now_s: float,
                              stamp_s: Any) -> Optional[str]:
        """Why a command stamped ``stamp_s`` is too old or too new at
        ``stamp_now_s``, or None; a stamp that is not a finite number is left
        to the checks that follow (it latches)."""
        stamp = finite_or_none(stamp_s)
        if stamp is None:
            return None
        age_s = stamp_now_s - stamp
        limit_s = self._config.command_timeout_s
        if -STAMP_SLACK_S <= age_s <= limit_s:
            return None
        what = (f'{age_s * 1e3:.0f} ms old (more than timeouts.command '
                f'{limit_s * 1e3:.0f} ms)' if age_s > 0
                else f'{-age_s * 1e3:.0f} ms in the future')
        return f'stamped {stamp:.6f} s: {what}'

    def _stamp_outside_samples(self, stamp_now_s: float, stamp_s: Any) -> Optional[str]:
        """Why a command stamped ``stamp_s`` answers none of the last ``timeouts.command /
        period_s`` samples (older than the oldest, or ahead of the newest), or None."""
        stamp = finite_or_none(stamp_s)
        if stamp is None:
            return None
        oldest, newest = self._recent_stamps[0], self._recent_stamps[-1]
        if oldest - TIME_EPS_S <= stamp <= newest + STAMP_SLACK_S:
            return None
        age_s = stamp_now_s - stamp
        if stamp < oldest:
            return (f'stamped {stamp:.6f} s: {age_s * 1e3:.0f} ms old, older than the last '
                    f'{self._cmd_samples} samples (timeouts.command {self._config.command_timeout_s * 1e3:.0f} ms)')
        return f'stamped {stamp:.6f} s: {stamp - newest:.6f} s after the newest sample'

    def _refuse(self, why: str) -> CommandVerdict:
        self._counts['refused'] += 1
        self._last_refusal = why
        return CommandVerdict(False, why)

    def _refuse_and_latch(self, why: str, now_s: float) -> CommandVerdict:
        self._latch(why, 'command', now_s)
        return self._refuse(why)

    def _transition(self, new: SafetyState, reason: str, source: str,
                    time_s: Optional[float]) -> None:
        event = SafetyTransition(self._state, new, reason, source, time_s)
        self._state, self._reason, self._source = new, reason, source
        self._pending.append(event)
        if self._on_transition is not None:
            self._on_transition(event)

    def _latch(self, reason: str, source: str, time_s: Optional[float],
               from_not_started: bool = False) -> None:
        """OK -> PROTECTIVE_STOP (also NOT_STARTED, for an explicit stop);
        while already latched the first cause is kept."""
        if self._state == SafetyState.PROTECTIVE_STOP:
            return
        if self._state == SafetyState.NOT_STARTED and not from_not_started:
            return
        self._ramp_from_u = None if self._u_applied is None \
            else self._u_applied.copy()
        self._ramp_t0_s = time_s
        self._transition(SafetyState.PROTECTIVE_STOP, reason, source, time_s)

    def _ramp(self, now_s: float, u_float: list) -> list:
        """u = (1 - a) u0 + a u_f, a = min(1, (t - t0) / T_stop), per joint (floats)."""
        if self._ramp_t0_s is None:
            self._ramp_t0_s = now_s
        if self._ramp_from_u is None:
            self._ramp_from_u = np.array(u_float)
        alpha = (now_s - self._ramp_t0_s) / self._config.stop_time_s
        # Snap the last ramp cycle to 1 against float rounding of t - t0.
        alpha = 1.0 if alpha >= 1.0 - 1e-6 else max(0.0, alpha)
        return [(1.0 - alpha) * u0 + alpha * uf for u0, uf in zip(self._ramp_from_u.tolist(), u_float)]

    def _angles(self, q: Any) -> Optional[np.ndarray]:
        """``q`` as a float array if it is one finite angle per joint, else None (the reading failed)."""
        if q is None or np.shape(q) != (self._n,):
            return None
        try:
            q = np.asarray(q, dtype=float)
        except (TypeError, ValueError):
            return None          # not numbers: the reading failed (latches, never raises)
        if not all(map(math.isfinite, q.tolist())):
            return None
        return q

    def _float_value(self, inputs: SafetyInputs, q: Optional[np.ndarray]) -> list:
        """Float voltages at this cycle (floats) at the angles ``q`` (:meth:`_angles`); 0 V
        where the angle failed."""
        if q is None:
            return [0.0] * self._n
        qd = inputs.qd_est
        qd = np.zeros(self._n) if qd is None else np.asarray(qd, dtype=float)
        if qd.shape != (self._n,):
            qd = np.zeros(self._n)
        elif all(map(math.isfinite, qd.tolist())):
            qd = qd.copy()               # the callable gets its own array, as from np.where
        else:
            qd = np.where(np.isfinite(qd), qd, 0.0)
        u = np.asarray(self._float_voltage(q, qd), dtype=float)
        if u.shape != (self._n,):
            raise SafetyConfigError(
                f'float_voltage returned shape {u.shape}: allowed '
                f'({self._n},), one voltage per joint')
        return [x if math.isfinite(x) else 0.0 for x in u.tolist()]

    def _first_cause(self, inputs: SafetyInputs, now_s: float,
                     for_reset: bool, q_ok: Optional[bool] = None) -> Optional[tuple]:
        """First latching condition present, as (reason, source), in the
        order of docs/design.md; None if all clear. ``q_ok``: whether
        ``inputs.q`` is valid, if the caller checked already (:meth:`_angles`)."""
        cfg = self._config
        # 1. valve commands
        if for_reset and self._last_refusal is not None:
            # Commands come, but the last was not good: that is why (e.g. a servo without demands),
            # before the watchdog's view of it (no accepted command for so long).
            if self._cmd_arrival_s is None:
                return f'no valve command accepted yet; the last was refused: {self._last_refusal}', 'command'
            return f'last valve command refused: {self._last_refusal}', 'command'
        if self._cmd_arrival_s is None:
            return 'no valve command received', 'watchdog'
        elapsed = now_s - self._cmd_arrival_s
        if self._cmd_samples is not None:
            # Samples, not seconds: a cycle that came late (the machine stalled) left no
            # sample unanswered; only samples the controller did not answer count.
            unanswered = self._steps_since_cmd - (0 if for_reset else 1)
            if unanswered >= self._cmd_samples:
                return (f'no valve command for {elapsed * 1e3:.0f} ms ({unanswered} samples '
                        'unanswered)'), 'watchdog'
        elif elapsed > cfg.command_timeout_s + TIME_EPS_S:
            # This cycle itself came too late (a starved or stalled loop) while the command of
            # the previous sample did come: no sample was out to answer, so the cause is the
            # timing, not a silent controller.
            last = self._last_step_s
            if not for_reset and inputs.late and last is not None and \
                    now_s - last > cfg.command_timeout_s + TIME_EPS_S and \
                    self._cmd_arrival_s >= last - TIME_EPS_S:
                return (f'control cycle {(now_s - last) * 1e3:.0f} ms after the previous '
                        f'(more than timeouts.command {cfg.command_timeout_s * 1e3:.0f} ms)'), 'timing'
            return f'no valve command for {elapsed * 1e3:.0f} ms', 'watchdog'
        # 2. own sensors
        if not inputs.sensors_fresh:
            return (f'sensors silent (no fresh joint or force reading '
                    f'within {cfg.sensor_timeout_s * 1e3:.0f} ms)'), 'sensors'
        if q_ok is None:
            q_ok = self._angles(inputs.q) is not None
        if not q_ok:
            return 'joint angle reading failed', 'sensors'
        if inputs.force_n is None:
            return 'force reading missing', 'sensors'
        if isinstance(inputs.force_n, float):
            # A magnitude (the sim's): its norm, sqrt(f f), without the arrays.
            force = float(inputs.force_n)
            if not math.isfinite(force):
                return 'force reading not finite', 'sensors'
            magnitude = math.sqrt(force * force)
        else:
            force = np.asarray(inputs.force_n, dtype=float)
            if not np.all(np.isfinite(force)):
                return 'force reading not finite', 'sensors'
            magnitude = float(np.linalg.norm(np.atleast_1d(force)))
        # 3. force ceiling
        if magnitude > cfg.force_limit_n:
            return (f'force {magnitude:.1f} N above limit '
                    f'{cfg.force_limit_n:g} N'), 'force'
        # 4. workspace
        xy = inputs.endpoint_xy
        if xy is None:
            return 'end-point unknown', 'workspace'
        xy = np.asarray(xy, dtype=float)
        if xy.shape != (2,):
            return 'end-point not finite', 'workspace'
        xy = xy.tolist()
        if not (math.isfinite(xy[0]) and math.isfinite(xy[1])):
            return 'end-point not finite', 'workspace'
        if not cfg.workspace.contains(xy):
            return (f'end-point (x={xy[0]:.3f}, y={xy[1]:.3f}) m outside '
                    f'workspace {cfg.workspace.describe()}'), 'workspace'
        # 5. timing
        if for_reset and self._late_in_row > 0:
            return 'last control cycle was late', 'timing'
        if self._late_in_row >= cfg.late_cycles:
            return f'{self._late_in_row} late cycles in a row', 'timing'
        return None


def _clip(values: list, ranges: tuple) -> list:
    """np.clip of floats, per joint: each value into its (low, high); NaN stays NaN."""
    return [lo if x < lo else (hi if x > hi else x) for x, (lo, hi) in zip(values, ranges)]
