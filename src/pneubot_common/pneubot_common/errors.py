"""The configuration error every pneubot package's own errors derive from.

A setting that is missing, malformed or out of range raises a subclass of
:class:`ConfigError` whose message names the field, the value given, the unit and
what is allowed, e.g. ``"safety.limits.force (force_limit_n) = -3.0 N: allowed
range (0, 500] N"``. It subclasses ``ValueError``, so callers that only know the
standard exception still catch it.
"""

__all__ = ['ConfigError', 'SafetyConfigError']


class ConfigError(ValueError):
    """A setting is missing, malformed or out of range (the message says which and why)."""


class SafetyConfigError(ConfigError):
    """A safety or velocity-estimate setting is missing, malformed or out of range."""
