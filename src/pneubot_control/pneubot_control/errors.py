"""Exceptions and value checks of the pneubot_control package.

The servo node's parameter callbacks call the same checks as the algorithm
modules, catch :class:`ControlConfigError` and report its message, which
names the field, the value, the unit and the allowed range.
"""

import math

__all__ = ['ControlConfigError', 'check_range', 'check_int_range', 'check_choice']


class ControlConfigError(ValueError):
    """A controller, identification or tuning setting is out of range.

    Subclasses ``ValueError`` so that callers that only know the standard
    exception still catch it.  The message names the field, the value
    given, the unit and the allowed range, e.g.
    ``"kp = -1.0 V/rad: allowed range [0, inf) V/rad"``.
    """


def _interval(low, high, low_inclusive, high_inclusive):
    left = '[' if low_inclusive and math.isfinite(low) else '('
    right = ']' if high_inclusive and math.isfinite(high) else ')'
    return f'{left}{low:g}, {high:g}{right}'


def check_range(name, value, unit, low=-math.inf, high=math.inf,
                low_inclusive=True, high_inclusive=True):
    """Return ``value`` as a float if it is finite and inside the interval.

    Parameters
    ----------
    name : str
        Field name used in the message (e.g. ``'pid.joint3.kp'``).
    value : float
        The value to check.
    unit : str
        Unit written after the value and the range (``''`` if none).
    low, high : float
        Interval ends; infinite ends are open.
    low_inclusive, high_inclusive : bool
        Whether the finite ends belong to the interval.

    Returns
    -------
    float
        ``float(value)``.

    Raises
    ------
    ControlConfigError
        If the value is not a real number, not finite, or outside the range.

    Examples
    --------
    >>> check_range('dt_s', 0.01, 's', 0.0, 1.0, low_inclusive=False)
    0.01
    """
    allowed = _interval(low, high, low_inclusive, high_inclusive)
    suffix = f' {unit}' if unit else ''
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ControlConfigError(
            f'{name} = {value!r}{suffix}: not a number; allowed range '
            f'{allowed}{suffix}') from None
    ok = math.isfinite(number)
    ok = ok and (number >= low if low_inclusive else number > low)
    ok = ok and (number <= high if high_inclusive else number < high)
    if not ok:
        raise ControlConfigError(
            f'{name} = {number!r}{suffix}: allowed range {allowed}{suffix}')
    return number


def check_int_range(name, value, unit, low, high=None):
    """Return ``value`` as an int if it is an integer in ``[low, high]``.

    ``high=None`` means no upper limit.  Raises :class:`ControlConfigError`
    naming the field, the value, the unit and the range otherwise.
    """
    suffix = f' {unit}' if unit else ''
    upper = 'inf)' if high is None else f'{high}]'
    is_int = isinstance(value, (int,)) and not isinstance(value, bool)
    if not is_int:
        try:
            is_int = float(value).is_integer()
        except (TypeError, ValueError, OverflowError):
            is_int = False
    if not is_int or int(value) < low or (high is not None and int(value) > high):
        raise ControlConfigError(
            f'{name} = {value!r}{suffix}: allowed integers in '
            f'[{low}, {upper}{suffix}')
    return int(value)


def check_choice(name, value, choices):
    """Return ``value`` if it is one of ``choices``, else raise.

    Raises :class:`ControlConfigError` whose message lists the choices.
    """
    if value not in choices:
        listed = ', '.join(repr(c) for c in choices)
        raise ControlConfigError(f'{name} = {value!r}: allowed values {listed}')
    return value
