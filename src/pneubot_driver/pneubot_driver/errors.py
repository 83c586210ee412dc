"""Exceptions of the pneubot_driver package.

The node's parameter callbacks catch these and report the message, which
names the setting, the value, the unit and the allowed range.
"""

from pneubot_common.errors import ConfigError

__all__ = ['DriverConfigError', 'CalibrationFitError']


class DriverConfigError(ConfigError):
    """A driver setting is missing, malformed or out of range.

    Subclasses ``pneubot_common.errors.ConfigError`` (a ``ValueError``), as the
    safety settings' ``SafetyConfigError`` does: catch ``ConfigError`` for both.
    The message names the field (its YAML path and its Python attribute), the
    value given, the unit and the allowed range, e.g. ``"modbus.timeout
    (timeout_s) = 0.5 s: allowed ..."``.
    """


class CalibrationFitError(ValueError):
    """A calibration fit refused: the loads or poses do not determine the unknowns.

    Subclasses ``ValueError``.  The message names the data field, what is not
    excited (the axis or parameter, e.g. ``Fz`` or ``Mx``), the condition
    number found and the bound allowed, and what to do about it.

    Attributes
    ----------
    missing : tuple of str
        The axes or parameters the data do not determine (``('Fz',)``).
    condition_number : float
        Of the column-scaled regressor (``inf`` when rank-deficient).
    """

    def __init__(self, message, missing=(), condition_number=float('inf')):
        super().__init__(message)
        self.missing = tuple(missing)
        self.condition_number = float(condition_number)
