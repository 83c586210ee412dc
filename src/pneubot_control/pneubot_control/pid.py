"""Discrete PID joint controller with filtered derivative and anti-windup.

One update per sample at a fixed sample time.  The derivative acts on the
measurement, not the error, so a step in the demand gives no derivative
kick; it passes a first-order filter so potentiometer noise is not
amplified without bound.  Two anti-windup schemes are offered: back
calculation (tracking) and conditional integration (clamping), after
K. J. Astrom and T. Hagglund, *Advanced PID Control*, ISA 2006, Sections
3.3-3.5 and 13.3.
"""

import math
from dataclasses import dataclass

from pneubot_control.errors import ControlConfigError, check_choice, check_range

__all__ = ['ANTIWINDUP_MODES', 'PidGains', 'PidOutput', 'Pid']

ANTIWINDUP_MODES = ('back_calculation', 'conditional', 'none')


@dataclass(frozen=True)
class PidGains:
    r"""Gains and limits of one PID loop.

    The control law, in continuous time, is

    .. math::

        u = k_p e + k_i \int e\,dt - k_d \frac{s}{T_f s + 1} y,
        \qquad e = r - y,

    followed by the clamp :math:`u_\mathrm{min} \le u \le u_\mathrm{max}`.

    Attributes
    ----------
    kp : float
        Proportional gain (V/rad), >= 0.
    ki : float
        Integral gain (V/(rad s)), >= 0.
    kd : float
        Derivative gain (V s/rad), >= 0.
    derivative_filter_s : float
        Time constant :math:`T_f` of the derivative filter (s), >= 0; 0 gives
        the plain backward difference.
    u_min, u_max : float
        Output clamp (V), ``u_min < u_max``; infinite for no clamp.
    antiwindup : str
        ``'back_calculation'``, ``'conditional'`` or ``'none'``.
    tracking_s : float or None
        Tracking time constant :math:`T_t` of back calculation (s), > 0.
        ``None`` picks Astrom & Hagglund's rule :math:`T_t = \sqrt{T_i T_d}`
        (:math:`T_i = k_p/k_i`, :math:`T_d = k_d/k_p`), or :math:`T_t = T_i`
        when there is no derivative action.
    """

    kp: float
    ki: float
    kd: float
    derivative_filter_s: float = 0.02
    u_min: float = -math.inf
    u_max: float = math.inf
    antiwindup: str = 'back_calculation'
    tracking_s: float | None = None

    def validate(self):
        """Check every field; return ``self``.

        Raises
        ------
        ControlConfigError
            Naming the field, the value, the unit and the allowed range.
        """
        check_range('kp', self.kp, 'V/rad', 0.0)
        check_range('ki', self.ki, 'V/(rad s)', 0.0)
        check_range('kd', self.kd, 'V s/rad', 0.0)
        check_range('derivative_filter_s', self.derivative_filter_s, 's', 0.0)
        check_choice('antiwindup', self.antiwindup, ANTIWINDUP_MODES)
        if self.tracking_s is not None:
            check_range('tracking_s', self.tracking_s, 's', 0.0,
                        low_inclusive=False)
        for name in ('u_min', 'u_max'):
            value = getattr(self, name)
            try:
                bad = math.isnan(float(value))
            except (TypeError, ValueError):
                bad = True
            if bad:
                raise ControlConfigError(
                    f'{name} = {value!r} V: not a number; allowed range '
                    f'[-inf, inf] V with u_min < u_max')
        if not float(self.u_min) < float(self.u_max):
            raise ControlConfigError(
                f'u_max = {self.u_max!r} V: allowed range '
                f'(u_min, inf] V with u_min = {self.u_min!r} V')
        return self

    def tracking_time_s(self):
        """Return the back-calculation tracking time constant :math:`T_t` (s).

        ``inf`` when there is no integral action (nothing to wind up); 0
        for pure integral control (the integrator tracks in one sample).
        """
        if self.tracking_s is not None:
            return float(self.tracking_s)
        if self.ki <= 0.0:
            return math.inf
        if self.kp <= 0.0:
            return 0.0  # pure I: no time scale; track in one sample
        ti_s = self.kp / self.ki
        if self.kd <= 0.0:
            return ti_s
        return math.sqrt(ti_s * self.kd / self.kp)


@dataclass(frozen=True)
class PidOutput:
    """One PID sample: the clamped output and its terms (all in V).

    ``u_unsat = p + i + d`` (with ``i`` the integrator value used for this
    sample); ``u`` is ``u_unsat`` clamped to the limits.
    """

    u: float
    u_unsat: float
    p: float
    i: float
    d: float


class Pid:
    r"""PID controller for a fixed sample time, bumpless on reset and retune.

    Discretisation (sample :math:`k`, period :math:`h`): proportional
    :math:`p_k = k_p e_k`; integral by the backward rectangle rule
    :math:`i_k = i_{k-1} + k_i h e_k`; filtered derivative of the
    measurement by the backward difference (stable for any :math:`T_f`,
    Astrom & Hagglund 2006, Section 13.3)

    .. math::

        \dot y^f_k = \frac{T_f}{T_f + h}\dot y^f_{k-1}
                    + \frac{1}{T_f + h}(y_k - y_{k-1}),
        \qquad d_k = -k_d \dot y^f_k .

    Anti-windup, when the clamp is active:

    * ``'back_calculation'``: :math:`i_k \mathrel{+}= \min(1, h/T_t)
      (u_k - u^\mathrm{unsat}_k)`, which bleeds the integrator towards the
      value that just saturates the output;
    * ``'conditional'``: the integrator is frozen in a sample where the
      unclamped output is beyond a limit and the error drives it further;
    * ``'none'``: the integrator runs freely (winds up).

    Parameters
    ----------
    gains : PidGains
        Validated on construction.
    dt_s : float
        Sample time (s), > 0.

    Examples
    --------
    >>> pid = Pid(PidGains(kp=2.0, ki=1.0, kd=0.0), dt_s=0.01)
    >>> out = pid.update(demand=0.1, measured=0.0)
    >>> round(out.p, 12), round(out.i, 12)
    (0.2, 0.001)
    """

    def __init__(self, gains, dt_s):
        self.dt_s = check_range('dt_s', dt_s, 's', 0.0, 1.0, low_inclusive=False)
        self._gains = gains.validate()
        self._integral = 0.0          # integral term (V)
        self._dy_filt = 0.0           # filtered derivative of y (rad/s)
        self._y_prev = None           # None: first sample, no derivative
        self._last = PidOutput(0.0, 0.0, 0.0, 0.0, 0.0)
        self._e_last = 0.0

    @property
    def gains(self):
        """The gains in use (a :class:`PidGains`)."""
        return self._gains

    @property
    def last_output(self):
        """The :class:`PidOutput` of the latest update."""
        return self._last

    def update(self, demand, measured):
        """Run one sample and return a :class:`PidOutput`.

        Parameters
        ----------
        demand : float
            Demanded joint angle :math:`r_k` (rad).
        measured : float
            Measured joint angle :math:`y_k` (rad).
        """
        g = self._gains
        h = self.dt_s
        y = float(measured)
        e = float(demand) - y
        if self._y_prev is not None:
            self._dy_filt = (g.derivative_filter_s * self._dy_filt
                             + (y - self._y_prev)) / (g.derivative_filter_s + h)
        self._y_prev = y
        p = g.kp * e
        d = -g.kd * self._dy_filt
        i = self._integral + g.ki * h * e
        u_unsat = p + i + d
        u = min(max(u_unsat, g.u_min), g.u_max)
        if g.antiwindup == 'conditional' and u != u_unsat \
                and (u_unsat - u) * e > 0.0:
            i = self._integral
            u_unsat = p + i + d
            u = min(max(u_unsat, g.u_min), g.u_max)
        self._integral = i
        if g.antiwindup == 'back_calculation' and u != u_unsat:
            tt_s = g.tracking_time_s()
            self._integral += (1.0 if tt_s <= h else h / tt_s) * (u - u_unsat)
        self._e_last = e
        self._last = PidOutput(u=u, u_unsat=u_unsat, p=p, i=i, d=d)
        return self._last

    def reset(self, measured, u_out=0.0, demand=None):
        """Restart so the next output continues from ``u_out``.

        The derivative history is set to ``measured`` (no kick), the filtered
        derivative to zero and the integrator so that, with the error of
        ``demand`` (default: ``measured``, zero error), the output is
        ``u_out`` clamped to the limits: a controller taking over a loop whose
        error is not zero does not step by :math:`k_p e`.

        Parameters
        ----------
        measured : float
            Measured joint angle now (rad).
        u_out : float
            Output (V) the controller should continue from, e.g. the command
            last sent by the previous controller or the safe state.
        demand : float or None
            Demanded joint angle now (rad); None for ``measured``.
        """
        g = self._gains
        u0 = min(max(float(u_out), g.u_min), g.u_max)
        e = 0.0 if demand is None else float(demand) - float(measured)
        self._y_prev = float(measured)
        self._dy_filt = 0.0
        self._integral = u0 - g.kp * e
        self._e_last = e
        self._last = PidOutput(u=u0, u_unsat=u0, p=g.kp * e, i=self._integral, d=0.0)

    def set_gains(self, gains):
        """Change gains without a jump in the output.

        The integrator is re-set so that the latest output, recomputed with
        the new proportional and derivative gains and the latest error and
        filtered derivative, equals the output last applied; at steady state
        the next output is therefore unchanged.
        """
        new = gains.validate()
        p_new = new.kp * self._e_last
        d_new = -new.kd * self._dy_filt
        u_last = min(max(self._last.u, new.u_min), new.u_max)
        self._integral = u_last - p_new - d_new
        self._gains = new
