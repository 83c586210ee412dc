"""Linearising element between the joint controller and the valves.

The cylinder pushes its link through a linkage, so the joint torque per
valve volt depends on the joint angle (the angle of action).  The
linearising element divides the controller output by that angle-dependent
gain, so that the controller's output ``U_des`` maps to joint torque with a
constant gain (Richardson et al., Control Engineering Practice 13 (2005),
Section 3: "a trigonometric function of the angle of action, placed between
the controller output and the plant input").

The feed-forward force element (Section 6) is in the same torque-linear
units: :func:`feedforward_volts` turns the external joint torque into the
opposing ``U_des`` term that is added before the lineariser.
"""

import math

from pneubot_control.errors import ControlConfigError, check_range

__all__ = ['Lineariser', 'feedforward_volts']


class Lineariser:
    r"""Divide the desired torque-linear command by the joint's gain.

    .. math::

        U_\mathrm{act} = \frac{U_\mathrm{des}}{\max\big(g(\theta),\,
        g_\mathrm{min}\big)}

    where :math:`g(\theta)` is the torque-per-volt gain of the joint at
    angle :math:`\theta`, normalised to 1 at the reference angle, so that
    ``U_des`` is in volts-at-the-reference-angle (torque-linear units) and
    ``U_act`` in valve volts.  Near a linkage singularity :math:`g \to 0` and
    the division would demand unbounded voltage; there the gain is clamped
    at ``min_gain`` and the clamp is flagged.

    Parameters
    ----------
    gain_fn : callable
        ``gain_fn(theta_rad) -> float``: normalised torque-per-volt gain
        (dimensionless, 1 at the reference angle).  The robot model
        (``pneubot_description``) provides it from the linkage geometry.
    min_gain : float
        Lower guard on the gain, in (0, 1] (dimensionless).

    Examples
    --------
    >>> lin = Lineariser(lambda theta: 1.0 + 0.5 * theta)
    >>> lin.apply(1.0, 1.0)
    (0.6666666666666666, False)
    >>> lin.apply(1.0, -1.9)          # g = 0.05 < 0.2: clamped
    (5.0, True)
    """

    def __init__(self, gain_fn, min_gain=0.2):
        if not callable(gain_fn):
            raise ControlConfigError(
                f'gain_fn = {gain_fn!r}: must be a callable theta_rad -> gain')
        self._gain_fn = gain_fn
        self.min_gain = check_range('min_gain', min_gain, '(dimensionless)',
                                    0.0, 1.0, low_inclusive=False)

    @classmethod
    def identity(cls):
        """Return a lineariser with g = 1 everywhere (the element switched off)."""
        return cls(lambda theta_rad: 1.0, min_gain=1.0)

    def gain(self, theta_rad):
        """Return ``(g_used, clamped)``: the guarded gain at ``theta_rad``.

        A non-finite gain from ``gain_fn`` counts as clamped (the guard value
        is used), so a model failure never reaches the valves as NaN.
        """
        g = float(self._gain_fn(float(theta_rad)))
        if not math.isfinite(g) or g < self.min_gain:
            return self.min_gain, True
        return g, False

    def apply(self, u_des, theta_rad):
        """Return ``(u_act, clamped)`` for one sample.

        Parameters
        ----------
        u_des : float
            Controller output plus feed-forward, in torque-linear volts (V at
            the reference angle).
        theta_rad : float
            Measured joint angle (rad).

        Returns
        -------
        u_act : float
            Valve command (V), ``u_des / g``.
        clamped : bool
            True when the gain was below ``min_gain`` (or not finite) and the
            guard value was used instead.
        """
        g, clamped = self.gain(theta_rad)
        return self.divide(u_des, g), clamped

    @staticmethod
    def divide(u_des, g):
        """Return ``u_des / g`` (V): :meth:`apply` with the gain :meth:`gain` already gave.

        For a caller that needs the same guarded gain twice in one sample (the servo's RST clamp
        and the valve command), so the angle is looked up once.

        >>> lin = Lineariser(lambda theta: 1.0 + 0.5 * theta)
        >>> g, clamped = lin.gain(1.0)
        >>> Lineariser.divide(1.0, g) == lin.apply(1.0, 1.0)[0]
        True
        """
        return float(u_des) / g


def feedforward_volts(tau_ex_nm, torque_per_volt_nm_per_v):
    r"""Return the feed-forward command that opposes an external joint torque.

    .. math::

        u_\mathrm{ff} = -\frac{\tau_\mathrm{ex}}{k_\tau}

    in torque-linear volts (V at the reference angle), to be added to the
    feedback output before the linearising element and the clamp, so that
    the cylinder produces a torque equal and opposite to the patient's
    (Richardson et al. 2005, Section 6, the feed-forward force element).

    Parameters
    ----------
    tau_ex_nm : float
        Torque the measured external force exerts on the joint (N m),
        :math:`\tau_\mathrm{ex} = J^\top F` (sign as in docs/design.md).
    torque_per_volt_nm_per_v : float
        :math:`k_\tau`, joint torque per valve volt at the reference angle
        (N m/V), > 0, from the robot model.

    Examples
    --------
    >>> feedforward_volts(2.0, 4.0)
    -0.5
    """
    k_tau = check_range('torque_per_volt_nm_per_v', torque_per_volt_nm_per_v,
                        'N m/V', 0.0, low_inclusive=False)
    return -float(tau_ex_nm) / k_tau
