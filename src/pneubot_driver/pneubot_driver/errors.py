"""Exceptions of the pneubot_driver package.

The node's parameter callbacks catch these and report the message, which
names the setting, the value, the unit and the allowed range.
"""

__all__ = ['DriverConfigError']


class DriverConfigError(ValueError):
    """A driver or safety setting is missing, malformed or out of range.

    Subclasses ``ValueError`` so that callers that only know the standard
    exception still catch it.  The message names the field (its YAML path
    and its Python attribute), the value given, the unit and the allowed
    range, e.g. ``"safety.limits.force (force_limit_n) = -3.0 N: allowed
    range (0, 500] N"``.
    """
