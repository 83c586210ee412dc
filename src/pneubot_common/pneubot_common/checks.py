"""Range checks for settings: one message shape for every package.

ROS-free. Each check returns the value in its checked type or raises a
:class:`~pneubot_common.errors.ConfigError` subclass (the ``error`` argument,
so each package raises its own) whose message names the field, the value, the
unit and what is allowed::

    kp = -1.0 V/rad: allowed range [0, inf) V/rad
    dt_s = nan s is not a finite number: allowed range (0, inf) s
    n_samples = 1 samples: allowed integers in [2, inf) samples
    antiwindup = 'none': allowed values 'clamp', 'back_calculation'

A node's parameter callback calls the same check as the core's constructor,
catches the error and reports its message (docs/design.md, "Parameters").

Example
-------
>>> check_range('dt_s', 0.01, 's', 0.0, 1.0, low_inclusive=False)
0.01
>>> check_range('kp', -1.0, 'V/rad', 0.0)
Traceback (most recent call last):
...
pneubot_common.errors.ConfigError: kp = -1.0 V/rad: allowed range [0, inf) V/rad
"""

import math
import numbers

from pneubot_common.errors import ConfigError

__all__ = ['is_finite_number', 'format_interval', 'check_range', 'check_int_range', 'check_choice']


def is_finite_number(value):
    """True for a finite real number (an int, a float, a numpy scalar), False for a bool or anything else."""
    if isinstance(value, (bool, str, bytes)):
        return False
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def format_interval(low, high, low_inclusive=True, high_inclusive=True):
    """The interval as text, e.g. ``[0, 1)``; an infinite end is always open."""
    left = '[' if low_inclusive and math.isfinite(low) else '('
    right = ']' if high_inclusive and math.isfinite(high) else ')'
    return f'{left}{low:g}, {high:g}{right}'


def _shown(value):
    """A value as a message shows it: an integer as given, any other number as a float."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return repr(int(value))
    return repr(float(value))


def check_range(name, value, unit='', low=-math.inf, high=math.inf,
                low_inclusive=True, high_inclusive=True, *, error=ConfigError):
    """Return ``value`` as a float if it is a finite number inside the interval.

    Parameters
    ----------
    name : str
        Field name used in the message (e.g. ``'pid.joint3.kp'``).
    value : float
        The value to check; a bool or a string is not a number here.
    unit : str
        Unit written after the value and the range (``''`` if none).
    low, high : float
        Interval ends; infinite ends are open.
    low_inclusive, high_inclusive : bool
        Whether the finite ends belong to the interval.
    error : type
        The :class:`ConfigError` subclass to raise.

    Returns
    -------
    float
        ``float(value)``.

    Raises
    ------
    ConfigError
        (``error``) If the value is not a real number, not finite, or outside the range.
    """
    allowed = format_interval(low, high, low_inclusive, high_inclusive)
    suffix = f' {unit}' if unit else ''
    try:
        if isinstance(value, (bool, str, bytes)):
            raise TypeError
        number = float(value)
    except (TypeError, ValueError):
        raise error(f'{name} = {value!r}{suffix}: not a number; allowed range '
                    f'{allowed}{suffix}') from None
    if not math.isfinite(number):
        raise error(f'{name} = {number!r}{suffix} is not a finite number: allowed range '
                    f'{allowed}{suffix}')
    inside = number >= low if low_inclusive else number > low
    inside = inside and (number <= high if high_inclusive else number < high)
    if not inside:
        raise error(f'{name} = {_shown(value)}{suffix}: allowed range {allowed}{suffix}')
    return number


def check_int_range(name, value, unit, low, high=None, *, error=ConfigError):
    """Return ``value`` as an int if it is an integer in ``[low, high]``.

    ``high=None`` means no upper limit; a float with an integer value counts
    (``3.0``), a bool does not.  Raises ``error`` naming the field, the value,
    the unit and the range otherwise.
    """
    suffix = f' {unit}' if unit else ''
    upper = 'inf)' if high is None else f'{high}]'
    is_int = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if not is_int and not isinstance(value, bool):
        try:
            is_int = float(value).is_integer()
        except (TypeError, ValueError, OverflowError):
            is_int = False
    if not is_int or int(value) < low or (high is not None and int(value) > high):
        raise error(f'{name} = {value!r}{suffix}: allowed integers in '
                    f'[{low}, {upper}{suffix}')
    return int(value)


def check_choice(name, value, choices, *, error=ConfigError):
    """Return ``value`` if it is one of ``choices``, else raise ``error`` listing them."""
    if value not in choices:
        listed = ', '.join(repr(c) for c in choices)
        raise error(f'{name} = {value!r}: allowed values {listed}')
    return value
