"""The safety supervisor's settings: timeouts, limits, the task workspace, the valve range.

ROS-free. :class:`SafetyConfig` holds every setting of :mod:`pneubot_common.safety`, each
checked with an error that names its YAML path, its attribute, the value, the unit and
the allowed range; ``SafetyConfig.from_dict`` reads ``config/safety.yaml``. The sim and
the driver declare their ``timeouts.*`` and ``limits.*`` parameters from one table,
:func:`parameter_specs`, and read them back with :func:`with_parameters`
(docs/design.md, "Safety").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np

from pneubot_common.checks import check_range
from pneubot_common.errors import SafetyConfigError

__all__ = ['TaskWorkspace', 'SafetyConfig', 'SafetyParameter', 'parameter_specs', 'with_parameters']

PerJoint = Union[float, Sequence[float]]


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------

def _config_error(path: str, attr: str, value: Any, unit: str,
                  allowed: str) -> SafetyConfigError:
    unit_txt = f' {unit}' if unit else ''
    return SafetyConfigError(
        f'safety.{path} ({attr}) = {value!r}{unit_txt}: allowed {allowed}')


def _check_real(path: str, attr: str, value: Any, unit: str,
                lo: float, hi: float, lo_open: bool, hi_open: bool) -> float:
    """Return ``value`` as float if finite and within the interval, else raise."""
    return check_range(f'safety.{path} ({attr})', value, unit, lo, hi,
                       not lo_open, not hi_open, error=SafetyConfigError)


def _per_joint_values(path: str, attr: str, value: Any, unit: str,
                      n_joints: Optional[int]) -> list:
    """Expand a scalar or a per-joint list into a list of raw entries."""
    if np.ndim(value) == 0:
        return [value] if n_joints is None else [value] * n_joints
    entries = list(value)
    if len(entries) == 0 or (n_joints is not None and len(entries) != n_joints):
        want = 'a non-empty list' if n_joints is None else \
            f'a scalar or a list of {n_joints} (one per joint)'
        raise _config_error(path, attr, value, unit, want)
    return entries


@dataclass
class TaskWorkspace:
    """Axis-aligned box in the task frame that the end-point must stay in.

    Task frame (docs/design.md): origin on the joint2 axis, x vertical up,
    y horizontal reach away from the base; all bounds in m.
    """

    x_min: float = -0.50
    x_max: float = 0.40
    y_min: float = 0.20
    y_max: float = 0.80

    def validate(self) -> None:
        """Raise :class:`SafetyConfigError` unless each bound is finite, within
        [-5, 5] m, and min < max on both axes."""
        for name in ('x_min', 'x_max', 'y_min', 'y_max'):
            _check_real(f'workspace.{name}', f'workspace.{name}',
                        getattr(self, name), 'm', -5.0, 5.0, False, False)
        for axis in ('x', 'y'):
            lo = float(getattr(self, f'{axis}_min'))
            hi = float(getattr(self, f'{axis}_max'))
            if not lo < hi:
                raise _config_error(
                    f'workspace.{axis}_max', f'workspace.{axis}_max', hi, 'm',
                    f'range ({lo:g}, 5] m (above workspace.{axis}_min)')

    def contains(self, xy: Sequence[float]) -> bool:
        """True when the task-frame point ``xy = (x, y)`` (m) is inside the
        box, bounds included."""
        x, y = float(xy[0]), float(xy[1])
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max

    def describe(self) -> str:
        """The box as text, e.g. ``x [-0.5, 0.4] y [0.2, 0.8] m``."""
        return (f'x [{self.x_min:g}, {self.x_max:g}] '
                f'y [{self.y_min:g}, {self.y_max:g}] m')


# (yaml section, yaml key) -> SafetyConfig attribute.  The section names are
# those of docs/design.md (timeouts.command, limits.force, limits.stop_time, ...).
_YAML_KEYS = {
    ('timeouts', 'command'): 'command_timeout_s',
    ('timeouts', 'demand'): 'demand_timeout_s',
    ('timeouts', 'sensor'): 'sensor_timeout_s',
    ('timeouts', 'late_cycles'): 'late_cycles',
    ('limits', 'force'): 'force_limit_n',
    ('limits', 'stop_time'): 'stop_time_s',
    ('valve', 'u_min'): 'u_min',
    ('valve', 'u_max'): 'u_max',
    ('float', 'damping'): 'damping_v_per_rad_s',
}
_YAML_PATH = {attr: f'{sec}.{key}' for (sec, key), attr in _YAML_KEYS.items()}
_YAML_PATH['workspace'] = 'workspace'


@dataclass
class SafetyConfig:
    """Thresholds of the safety supervisor (docs/design.md, "Safety").

    Attributes
    ----------
    command_timeout_s : float
        ``timeouts.command``: longest gap between accepted valve commands,
        s, (0, 1]. Default 0.05 (5 samples at 100 Hz).
    demand_timeout_s : float
        ``timeouts.demand``: oldest joint demand a command may be computed
        from, s, (0, 1]. Default 0.05.
    sensor_timeout_s : float
        ``timeouts.sensor``: oldest own sensor sample that still counts as
        fresh, s, (0, 1]. Default 0.03. Applied by the caller, which passes
        the result as :attr:`SafetyInputs.sensors_fresh` (see
        :func:`samples_fresh`).
    late_cycles : int
        ``timeouts.late_cycles``: late control cycles in a row that latch,
        [1, 1000]. Default 10.
    force_limit_n : float
        ``limits.force``: ceiling on the measured end-point force magnitude,
        N, (0, 500]. Default 60.
    workspace : TaskWorkspace
        ``workspace``: task-frame box for the measured end-point, m.
    stop_time_s : float
        ``limits.stop_time``: duration of the ramp to the safe state, s,
        (0, 2]. Default 0.1.
    u_min, u_max : float or sequence of float
        ``valve.u_min``, ``valve.u_max``: valve command range, V, scalar or
        one per joint; u_min in [-100, 0), u_max in (0, 100]: 0 V (equal
        chamber pressures) must lie inside. Defaults -10, +10.
    damping_v_per_rad_s : float or sequence of float
        ``float.damping``: velocity damping of the float state,
        V/(rad/s), [0, 10], scalar or one per joint. Default 0.03 each (see
        ``config/safety.yaml`` for the reasoning).
    """

    command_timeout_s: float = 0.05
    demand_timeout_s: float = 0.05
    sensor_timeout_s: float = 0.03
    late_cycles: int = 10
    force_limit_n: float = 60.0
    workspace: TaskWorkspace = field(default_factory=TaskWorkspace)
    stop_time_s: float = 0.1
    u_min: PerJoint = -10.0
    u_max: PerJoint = 10.0
    damping_v_per_rad_s: PerJoint = field(
        default_factory=lambda: [0.03, 0.03, 0.03])

    def validate(self, n_joints: Optional[int] = None) -> None:
        """Check every field; raise :class:`SafetyConfigError` naming the
        field, the value, the unit and the allowed range.

        Parameters
        ----------
        n_joints : int, optional
            When given, per-joint lists must have this length.
        """
        for attr in ('command_timeout_s', 'demand_timeout_s',
                     'sensor_timeout_s'):
            _check_real(_YAML_PATH[attr], attr, getattr(self, attr), 's',
                        0.0, 1.0, True, False)
        late = self.late_cycles
        if (isinstance(late, bool) or not isinstance(late, (int, np.integer))
                or not 1 <= late <= 1000):
            raise _config_error(_YAML_PATH['late_cycles'], 'late_cycles',
                                late, 'cycles', 'integer range [1, 1000]')
        _check_real(_YAML_PATH['force_limit_n'], 'force_limit_n',
                    self.force_limit_n, 'N', 0.0, 500.0, True, False)
        _check_real(_YAML_PATH['stop_time_s'], 'stop_time_s',
                    self.stop_time_s, 's', 0.0, 2.0, True, False)
        if not isinstance(self.workspace, TaskWorkspace):
            raise _config_error('workspace', 'workspace', self.workspace, 'm',
                                'a TaskWorkspace or a mapping of x_min, '
                                'x_max, y_min, y_max')
        self.workspace.validate()
        for attr, lo, hi, lo_open, hi_open, unit in (
                ('u_min', -100.0, 0.0, False, True, 'V'),
                ('u_max', 0.0, 100.0, True, False, 'V'),
                ('damping_v_per_rad_s', 0.0, 10.0, False, False, 'V/(rad/s)')):
            path = _YAML_PATH[attr]
            value = getattr(self, attr)
            entries = _per_joint_values(path, attr, value, unit, n_joints)
            for i, entry in enumerate(entries):
                where = attr if len(entries) == 1 and np.ndim(value) == 0 \
                    else f'{attr}[{i}]'
                _check_real(path, where, entry, unit, lo, hi, lo_open, hi_open)

    def per_joint(self, attr: str, n_joints: int) -> np.ndarray:
        """``u_min``, ``u_max`` or ``damping_v_per_rad_s`` as an array of
        ``n_joints`` floats (a scalar is repeated)."""
        if attr not in ('u_min', 'u_max', 'damping_v_per_rad_s'):
            raise SafetyConfigError(
                f'per_joint: {attr!r} is not a per-joint field; allowed '
                "'u_min', 'u_max', 'damping_v_per_rad_s'")
        entries = _per_joint_values(_YAML_PATH[attr], attr,
                                    getattr(self, attr), '', n_joints)
        return np.array([float(e) for e in entries])

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'SafetyConfig':
        """Build and validate a config from the ``safety:`` YAML section.

        Accepts the docs/design.md layout (``timeouts: {command, demand, sensor,
        late_cycles}``, ``limits: {force, stop_time}``, ``valve: {u_min,
        u_max}``, ``workspace: {x_min, x_max, y_min, y_max}``,
        ``float: {damping}``), optionally wrapped in ``{'safety': {...}}``,
        and the flat attribute names (``command_timeout_s``, ...).  Missing
        keys keep their defaults; an unknown key or a field given twice
        raises :class:`SafetyConfigError`.
        """
        if not isinstance(d, Mapping):
            raise SafetyConfigError(
                f'safety: expected a mapping, got {type(d).__name__}')
        if set(d) == {'safety'} and isinstance(d['safety'], Mapping):
            d = d['safety']
        sections = {sec for sec, _ in _YAML_KEYS}
        attrs = {f.name for f in dataclasses.fields(cls)}
        kwargs: dict = {}

        def put(attr: str, value: Any, path: str) -> None:
            if attr in kwargs:
                raise SafetyConfigError(
                    f'safety.{path} ({attr}) given twice')
            kwargs[attr] = value

        for key, value in d.items():
            if key in sections:
                if not isinstance(value, Mapping):
                    raise SafetyConfigError(
                        f'safety.{key} = {value!r}: expected a mapping')
                for sub, sub_value in value.items():
                    attr = _YAML_KEYS.get((key, sub))
                    if attr is None:
                        allowed = sorted(k for s, k in _YAML_KEYS if s == key)
                        raise SafetyConfigError(
                            f'safety.{key}.{sub}: unknown key; allowed '
                            f'{allowed}')
                    put(attr, sub_value, f'{key}.{sub}')
            elif key in attrs:
                put(key, value, _YAML_PATH.get(key, key))
            else:
                raise SafetyConfigError(
                    f'safety.{key}: unknown key; allowed sections '
                    f'{sorted(sections | {"workspace"})} or fields '
                    f'{sorted(attrs)}')
        ws = kwargs.get('workspace')
        if isinstance(ws, Mapping):
            known = {f.name for f in dataclasses.fields(TaskWorkspace)}
            unknown = set(ws) - known
            if unknown:
                raise SafetyConfigError(
                    f'safety.workspace.{sorted(unknown)[0]}: unknown key; '
                    f'allowed {sorted(known)}')
            kwargs['workspace'] = TaskWorkspace(**ws)
        for attr in ('u_min', 'u_max', 'damping_v_per_rad_s'):
            if attr in kwargs and np.ndim(kwargs[attr]) > 0:
                kwargs[attr] = list(kwargs[attr])
        config = cls(**kwargs)
        config.validate()
        return config


# ---------------------------------------------------------------------------
# The ROS parameters both the sim and the driver declare
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class SafetyParameter:
    """One ``timeouts.*`` or ``limits.*`` parameter of a node that runs the supervisor.

    Attributes
    ----------
    name : str
        Parameter name, the YAML path of ``config/safety.yaml`` (``timeouts.command``).
    attr : str
        The :class:`SafetyConfig` attribute it sets (``command_timeout_s``).
    default : float or int
        The value of that attribute in the config the table was built from.
    unit : str
        Unit of the value (``s``, ``N``, ``cycles``).
    lo, hi : float
        Range the parameter descriptor declares, inclusive.
    description : str
        What the value means, without unit or range (each node adds those its own way).
    integer : bool
        An integer parameter (IntegerRange), else a double.
    """

    name: str
    attr: str
    default: Union[float, int]
    unit: str
    lo: float
    hi: float
    description: str
    integer: bool = False


# name, unit, declared range, description; the attribute comes from _YAML_KEYS.
_PARAMETERS = (
    ('timeouts.command', 's', 0.001, 1.0, 'longest gap between valve commands; a longer one latches a stop'),
    ('timeouts.demand', 's', 0.001, 1.0, 'oldest joint demand a command may use; an older one latches a stop'),
    ('timeouts.sensor', 's', 0.001, 1.0, 'oldest own joint and force sample that counts as fresh; '
                                         'sensors silent longer latch a stop'),
    ('timeouts.late_cycles', 'cycles', 1, 1000, 'late control cycles in a row that latch a stop'),
    ('limits.force', 'N', 1.0, 500.0, 'ceiling on the measured force magnitude'),
    ('limits.stop_time', 's', 0.001, 2.0, 'ramp time of the controlled stop to the float state'),
)


def parameter_specs(config: Optional[SafetyConfig] = None) -> tuple:
    """The ``timeouts.*`` and ``limits.*`` parameters, defaults from ``config``.

    Parameters
    ----------
    config : SafetyConfig, optional
        Where the defaults come from (the node's ``safety_config_file``);
        ``SafetyConfig()`` when None.

    Returns
    -------
    tuple of SafetyParameter
        In declaration order.

    Example
    -------
    >>> [(s.name, s.default, s.unit) for s in parameter_specs()][:2]
    [('timeouts.command', 0.05, 's'), ('timeouts.demand', 0.05, 's')]
    """
    config = config or SafetyConfig()
    specs = []
    for name, unit, lo, hi, text in _PARAMETERS:
        attr = _YAML_KEYS[tuple(name.split('.'))]
        default = getattr(config, attr)
        specs.append(SafetyParameter(name, attr, default, unit, lo, hi, text,
                                     integer=isinstance(default, (int, np.integer))
                                     and not isinstance(default, bool)))
    return tuple(specs)


def with_parameters(config: SafetyConfig, values: Mapping[str, Any]) -> SafetyConfig:
    """A copy of ``config`` with the parameters of :func:`parameter_specs` set from
    ``values`` (parameter name -> value; names not given keep their value).  Not
    validated: the caller validates, knowing the joint count."""
    changes = {}
    for name, unit, lo, hi, text in _PARAMETERS:
        if name in values:
            changes[_YAML_KEYS[tuple(name.split('.'))]] = values[name]
    return dataclasses.replace(config, **changes)
