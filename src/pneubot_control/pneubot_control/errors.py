"""Exceptions and value checks of the pneubot_control package.

The servo node's parameter callbacks call the same checks as the algorithm
modules, catch :class:`ControlConfigError` and report its message, which
names the field, the value, the unit and the allowed range.
"""

import functools

from pneubot_common import checks
from pneubot_common.errors import ConfigError

__all__ = ['ControlConfigError', 'check_range', 'check_int_range', 'check_choice']


class ControlConfigError(ConfigError):
    """A controller, identification or tuning setting is out of range.

    Subclasses :class:`pneubot_common.errors.ConfigError`, a ``ValueError``, so
    that callers that only know the standard exception still catch it.  The message names the field, the value
    given, the unit and the allowed range, e.g.
    ``"kp = -1.0 V/rad: allowed range [0, inf) V/rad"``.
    """


# The checks are pneubot_common's, raising this package's error.
check_range = functools.partial(checks.check_range, error=ControlConfigError)
check_int_range = functools.partial(checks.check_int_range, error=ControlConfigError)
check_choice = functools.partial(checks.check_choice, error=ControlConfigError)
