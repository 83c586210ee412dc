"""Exceptions of the pneubot_admittance package.

Every validation in the ROS-free core raises one of these; the nodes catch
them and report the message (in a ``SetParametersResult`` reason, a service
response or a log line).  All subclass ``ValueError`` so that callers that
only know the standard exception still catch them.
"""

from pneubot_common.errors import ConfigError

__all__ = ['AdmittanceConfigError', 'AdmittanceInputError', 'ForceInputError', 'TrajectoryError']


class AdmittanceConfigError(ConfigError):
    """An impedance or conditioning setting is missing, malformed or out of range.

    The message names the parameter as a user types it (``stiffness.x``),
    the value, the unit and the allowed range, e.g.
    ``"stiffness.x = 600.0 N/m: allowed range [0, 500] N/m"``; for the
    renderability guard it names the fastest continuous pole in Hz and
    ``limits.max_pole_hz``.
    """


class AdmittanceInputError(ValueError):
    """A sample the admittance rule refuses: joint angles, force or reference.

    NaN, Inf, a wrong shape or a value beyond what the sensor can read; the
    message names the field (``q``, ``wrench_sensor``, ``reference``), the
    value and what is allowed.  Raised before any state is changed.
    """


class ForceInputError(AdmittanceInputError):
    """A force sample, or the rotation that resolves it, that cannot be used.

    NaN, Inf, a wrong shape, or a matrix that is not a rotation.  Raised
    before any state is changed, so a bad sample never enters the tare
    average, the low-pass or the impedance filter.
    """


class TrajectoryError(ValueError):
    """A trajectory description or a trajectory command that is refused.

    Parameters
    ----------
    reason : str
        What is wrong, with the value and the allowed range where there is one.
    path : str or None
        The trajectory file, when the error comes from loading one.
    entry : str or None
        The entry, e.g. ``"segments[1] (circle)"``; ``None`` for a top-level field.
    field : str or None
        The field within the entry, e.g. ``"radius_m"``.

    Notes
    -----
    The message reads ``"<path>: <entry>: field '<field>': <reason>"``,
    leaving out the parts that are ``None``, e.g.
    ``"reach.yaml: segments[2] (reach): field 'duration_s': must be > 0 s, got 0.0"``.
    """

    def __init__(self, reason, path=None, entry=None, field=None):
        self.reason = str(reason)
        self.path = None if path is None else str(path)
        self.entry = entry
        self.field = field
        parts = []
        if self.path is not None:
            parts.append(self.path)
        if entry is not None:
            parts.append(str(entry))
        if field is not None:
            parts.append(f"field '{field}'")
        parts.append(self.reason)
        super().__init__(': '.join(parts))

    def with_context(self, path=None, entry=None):
        """Return a copy with the file and the entry filled in where missing.

        Parameters
        ----------
        path : str or None
            The trajectory file.
        entry : str or None
            The entry name, e.g. ``"segments[0] (extend_retract)"``.

        Returns
        -------
        TrajectoryError
            The same reason and field, with the added context.
        """
        return TrajectoryError(
            self.reason,
            path=self.path if self.path is not None else path,
            entry=self.entry if self.entry is not None else entry,
            field=self.field,
        )
