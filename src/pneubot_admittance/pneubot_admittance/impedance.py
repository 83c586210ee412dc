"""Impedance (admittance) filter per task axis, discretised exactly.

Position-based impedance control (Richardson et al., Control Engineering
Practice 13 (2005) 291-303, Section 6) moves the demanded end-point by

.. math:: \\frac{x_i(s)}{F(s)} = \\frac{1}{M s^2 + C s + K}

per task axis, where F (N) is the measured force the patient applies to
the robot, x_i (m) the offset added to the therapy reference, K (N/m) the
stiffness, C (N·s/m) the damping and M (kg) the mass.  The force sensor is
sampled, and between samples the force the filter sees is held constant,
so the zero-order-hold (ZOH) discretisation is exact: at every sample
instant the discrete output equals the continuous system's response to
the held force (Franklin, Powell & Workman, *Digital Control of Dynamic
Systems*, 3rd ed., 1998, Section 6.3).

Only K and C are used in therapy (M = 0: a first-order filter); the paper
found K = 50 N/m, C = 50 N·s/m to be about the smallest usable values (zero
K and C are impossible in practice because of the robot's inertia and
delay).  The ranges and the renderability guard are those of the
parameter table in docs/design.md ("Parameters users set at run time").

Example
-------
>>> filt = ImpedanceFilter(0.01, {'x': AxisImpedance(100.0, 50.0),
...                               'y': AxisImpedance(100.0, 50.0)})
>>> for _ in range(3000):
...     xi = filt.update(10.0, 0.0)
>>> round(xi[0], 4)       # 10 N on a 100 N/m spring
0.1
"""

import math
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm

from pneubot_admittance.errors import AdmittanceConfigError, ForceInputError
from pneubot_common.checks import check_range, format_interval

__all__ = [
    'STIFFNESS_RANGE',
    'DAMPING_RANGE',
    'MASS_RANGE',
    'DEFAULT_MAX_POLE_HZ',
    'MINIMUM_USABLE',
    'AXES',
    'PARAMETER_SPECS',
    'ParameterSpec',
    'AxisImpedance',
    'continuous_poles',
    'fastest_pole_hz',
    'check_impedance',
    'zoh_matrices',
    'ImpedanceFilter1D',
    'ImpedanceFilter',
]

STIFFNESS_RANGE = (0.0, 500.0)
"""Allowed stiffness K, N/m (inclusive)."""
DAMPING_RANGE = (10.0, 500.0)
"""Allowed damping C, N·s/m (inclusive); C > 0 keeps the M = 0 filter proper."""
MASS_RANGE = (0.0, 20.0)
"""Allowed mass M, kg (inclusive); 0 is the therapy setting."""
DEFAULT_MAX_POLE_HZ = 2.0
"""Default ``limits.max_pole_hz``: fastest impedance pole the position loop follows, Hz."""
AXES = ('x', 'y')
"""Task axes: x vertical up, y horizontal reach (docs/design.md, "Joint names, frames and signs")."""


class ParameterSpec(NamedTuple):
    """How one impedance quantity is exposed as a ROS parameter."""

    unit: str
    range: tuple
    description: str


PARAMETER_SPECS = {
    'stiffness': ParameterSpec(
        'N/m', STIFFNESS_RANGE,
        'K: stiffness of the impedance filter along task axis {axis}, N/m'),
    'damping': ParameterSpec(
        'N·s/m', DAMPING_RANGE,
        'C: damping of the impedance filter along task axis {axis}, N·s/m'),
    'mass': ParameterSpec(
        'kg', MASS_RANGE,
        'M: mass of the impedance filter along task axis {axis}, kg (0 in therapy)'),
}
"""Unit, inclusive range and descriptor text per quantity; parameter ``<quantity>.<axis>``."""


@dataclass(frozen=True)
class AxisImpedance:
    """Impedance of one task axis.

    Attributes
    ----------
    stiffness : float
        K, N/m.
    damping : float
        C, N·s/m.
    mass : float
        M, kg; 0 gives the first-order filter x' = (F - K x) / C.
    """

    stiffness: float
    damping: float
    mass: float = 0.0


MINIMUM_USABLE = AxisImpedance(stiffness=50.0, damping=50.0, mass=0.0)
"""The paper's smallest usable setting, K = 50 N/m, C = 50 N·s/m (Section 6)."""


def _fmt(value):
    """Format a number for a message: shortest round-trip form."""
    return repr(float(value)) if math.isfinite(value) else str(float(value))


def _fmt_range(rng, unit):
    return f'{format_interval(rng[0], rng[1])} {unit}'


def continuous_poles(imp):
    """Poles of x_i/F = 1/(M s^2 + C s + K), rad/s.

    Parameters
    ----------
    imp : AxisImpedance
        The impedance (finite values, M >= 0, C > 0 or M > 0).

    Returns
    -------
    numpy.ndarray
        One pole, -K/C, for M = 0; the two roots of M s^2 + C s + K otherwise
        (complex for C^2 < 4 M K).
    """
    m, c, k = float(imp.mass), float(imp.damping), float(imp.stiffness)
    if m == 0.0:
        return np.array([-k / c])
    return np.roots([m, c, k])


def fastest_pole_hz(imp):
    """Fastest pole of the impedance, as a frequency |s| / (2 pi), Hz.

    For M = 0 this is K / (2 pi C) (e.g. K = 500 N/m, C = 10 N·s/m: 7.96 Hz);
    for M > 0 the larger modulus of the two roots of M s^2 + C s + K (for a
    complex pair, the natural frequency sqrt(K/M) / (2 pi)).

    Parameters
    ----------
    imp : AxisImpedance
        The impedance.

    Returns
    -------
    float
        Hz.
    """
    return float(np.max(np.abs(continuous_poles(imp)))) / (2.0 * math.pi)


def _check_max_pole_hz(max_pole_hz):
    return check_range('limits.max_pole_hz', max_pole_hz, 'Hz', 0.0, math.inf,
                       low_inclusive=False, error=AdmittanceConfigError)


def check_impedance(axis_name, imp, max_pole_hz=DEFAULT_MAX_POLE_HZ):
    """Refuse an impedance the robot cannot render.

    Checks, in order: each of K, C, M is a finite number inside its range
    (``STIFFNESS_RANGE``, ``DAMPING_RANGE``, ``MASS_RANGE``, inclusive); then
    the renderability guard: the fastest continuous pole (``fastest_pole_hz``)
    must not exceed ``max_pole_hz``, because the joint position loops cannot
    follow a faster offset and the filter would then only inject force noise
    into the demand.  The paper's minimum usable setting, K = C = 50 (pole at
    0.16 Hz), and all five of its tests pass.  For M > 0 the mass pole, near
    -C/M, counts too: with the default 2 Hz limit a mass needs roughly
    M >= C / (4 pi) kg (0.8 kg at C = 10, 4 kg at C = 50).

    Parameters
    ----------
    axis_name : str
        Task axis, ``'x'`` or ``'y'``; used in the parameter names of the message.
    imp : AxisImpedance
        The candidate impedance.
    max_pole_hz : float, optional
        ``limits.max_pole_hz``, Hz (> 0).

    Raises
    ------
    AdmittanceConfigError
        Naming the parameter (``stiffness.x``), the value, unit and range;
        or the pole frequency and ``limits.max_pole_hz``.

    Examples
    --------
    >>> check_impedance('y', AxisImpedance(170.0, 50.0))   # the paper's test 2
    >>> try:
    ...     check_impedance('x', AxisImpedance(500.0, 10.0))
    ... except AdmittanceConfigError as err:
    ...     print(str(err).split(') ')[1][:38])
    has its fastest pole at 7.96 Hz, above
    """
    limit = _check_max_pole_hz(max_pole_hz)
    values = {'stiffness': imp.stiffness, 'damping': imp.damping, 'mass': imp.mass}
    for quantity, value in values.items():
        spec = PARAMETER_SPECS[quantity]
        check_range(f'{quantity}.{axis_name}', value, spec.unit, *spec.range,
                    error=AdmittanceConfigError)
    pole_hz = fastest_pole_hz(imp)
    if pole_hz > limit:
        desc = ', '.join(
            f'{q}.{axis_name} = {_fmt(v)} {PARAMETER_SPECS[q].unit}' for q, v in values.items())
        if float(imp.mass) == 0.0:
            hint = f'K/(2 pi C); lower stiffness.{axis_name} or raise damping.{axis_name}'
        else:
            hint = (f'raise mass.{axis_name}, lower damping.{axis_name} or '
                    f'stiffness.{axis_name}, or set mass.{axis_name} = 0')
        raise AdmittanceConfigError(
            f'impedance on axis {axis_name} ({desc}) has its fastest pole at '
            f'{pole_hz:.2f} Hz, above limits.max_pole_hz = {limit:g} Hz that the '
            f'position loop can follow ({hint})')


def _check_well_posed(imp):
    """Refuse values for which 1/(M s^2 + C s + K) is not a usable filter."""
    m, c, k = float(imp.mass), float(imp.damping), float(imp.stiffness)
    for name, value, unit in (('stiffness', k, 'N/m'), ('damping', c, 'N·s/m'),
                              ('mass', m, 'kg')):
        if not (math.isfinite(value) and value >= 0.0):
            raise AdmittanceConfigError(
                f'{name} = {_fmt(value)} {unit}: must be a finite number >= 0')
    if m == 0.0 and c == 0.0:
        raise AdmittanceConfigError(
            f'damping = 0.0 N·s/m with mass = 0.0 kg: x = F/K has no dynamics; '
            f'damping must be > 0 when mass is 0 (range {_fmt_range(DAMPING_RANGE, "N·s/m")})')


def zoh_matrices(imp, dt_s):
    """Exact zero-order-hold discretisation of the impedance in state space.

    Continuous model, for M > 0 with state z = [x, v]:

    .. math:: \\dot z = \\begin{bmatrix}0 & 1\\\\ -K/M & -C/M\\end{bmatrix} z
              + \\begin{bmatrix}0\\\\ 1/M\\end{bmatrix} F

    and for M = 0 with state z = [x]: x' = (F - K x)/C (K = 0: an integrator).
    With F held over one sample, z[k+1] = A_d z[k] + B_d F[k] with
    A_d = e^{A dt} and B_d = (integral_0^dt e^{A t} dt) B, both read off one
    matrix exponential of the block matrix [[A, B], [0, 0]] dt (Van Loan,
    IEEE Trans. Automatic Control 23 (1978) 395-404).

    Parameters
    ----------
    imp : AxisImpedance
        The impedance.
    dt_s : float
        Sample period, s (> 0).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray)
        A_d (n x n) and B_d (n,), n = 2 for M > 0 and 1 for M = 0.
    """
    _check_well_posed(imp)
    dt_s = _check_dt(dt_s)
    m, c, k = float(imp.mass), float(imp.damping), float(imp.stiffness)
    if m > 0.0:
        a = np.array([[0.0, 1.0], [-k / m, -c / m]])
        b = np.array([0.0, 1.0 / m])
    else:
        a = np.array([[-k / c]])
        b = np.array([1.0 / c])
    n = a.shape[0]
    block = np.zeros((n + 1, n + 1))
    block[:n, :n] = a * dt_s
    block[:n, n] = b * dt_s
    phi = expm(block)
    return phi[:n, :n].copy(), phi[:n, n].copy()


def _check_dt(dt_s):
    return check_range('dt_s', dt_s, 's', 0.0, math.inf, low_inclusive=False,
                       error=AdmittanceConfigError)


class ImpedanceFilter1D:
    """The impedance x_i/F = 1/(M s^2 + C s + K) of one axis, ZOH-exact.

    Each ``update(F[k])`` holds F[k] over one sample and returns x_i at the
    end of it, x_i((k+1) dt): exactly the continuous response to the held
    force (see ``zoh_matrices``).  The offset thus answers a force within the
    sample in which it was measured.

    Parameters
    ----------
    imp : AxisImpedance
        The impedance.  Only well-posedness is checked here (finite, >= 0,
        C > 0 when M = 0); the therapy ranges and the renderability guard
        are ``check_impedance``'s job (``ImpedanceFilter`` applies it).
    dt_s : float
        Sample period, s.

    Attributes
    ----------
    state : (float, float)
        (x_i in m, dx_i/dt in m/s).  For M = 0 the velocity follows from the
        force: v = (F - K x)/C, with the last force applied.
    """

    def __init__(self, imp, dt_s):
        self._dt_s = _check_dt(dt_s)
        self._imp = None
        self._x = 0.0
        self._v = 0.0
        self._force_n = 0.0
        self._configure(imp)

    def _configure(self, imp):
        a_d, b_d = zoh_matrices(imp, self._dt_s)
        self._imp = AxisImpedance(float(imp.stiffness), float(imp.damping), float(imp.mass))
        self._a_d = a_d.tolist()   # plain floats: fast scalar updates, float results
        self._b_d = b_d.tolist()
        self._second_order = self._imp.mass > 0.0

    @property
    def impedance(self):
        """AxisImpedance in force."""
        return self._imp

    @property
    def dt_s(self):
        """Sample period, s."""
        return self._dt_s

    @property
    def state(self):
        """(x_i in m, velocity in m/s)."""
        return (self._x, self._v)

    def _first_order_velocity(self, x, force_n):
        return (force_n - self._imp.stiffness * x) / self._imp.damping

    def update(self, force_n):
        """Advance one sample with ``force_n`` held; return x_i at the sample's end.

        Parameters
        ----------
        force_n : float
            Force along this axis, N (the force applied to the robot).

        Returns
        -------
        float
            x_i, m.

        Raises
        ------
        ForceInputError
            For NaN or Inf; the state is left unchanged.
        """
        f = float(force_n)
        if not math.isfinite(f):
            raise ForceInputError(f'force = {f} N is not a finite number')
        a, b = self._a_d, self._b_d
        if self._second_order:
            x = a[0][0] * self._x + a[0][1] * self._v + b[0] * f
            v = a[1][0] * self._x + a[1][1] * self._v + b[1] * f
        else:
            x = a[0][0] * self._x + b[0] * f
            v = self._first_order_velocity(x, f)
        self._x, self._v, self._force_n = x, v, f
        return x

    def set_impedance(self, imp):
        """Change K, C or M, keeping the state; x_i never jumps.

        For M > 0 after the change, x and v carry over unchanged.  For M = 0
        after the change, x carries over and the velocity is re-derived from
        the last force with the new coefficients, v = (F - K x)/C: with no
        mass the velocity may change at once, as the physics says.

        Parameters
        ----------
        imp : AxisImpedance
            The new impedance (well-posedness checked; on error nothing changes).
        """
        self._configure(imp)
        if not self._second_order:
            self._v = self._first_order_velocity(self._x, self._force_n)

    def reset(self, x=0.0, v=0.0):
        """Set the state to (x m, v m/s) and forget the last force.

        For M = 0 the velocity is reported as given until the next update,
        which re-derives it from the force.
        """
        x, v = float(x), float(v)
        if not (math.isfinite(x) and math.isfinite(v)):
            raise AdmittanceConfigError(f'reset state ({x} m, {v} m/s) is not finite')
        self._x, self._v, self._force_n = x, v, 0.0


class ImpedanceFilter:
    """One ``ImpedanceFilter1D`` per task axis (x vertical up, y reach).

    Every setting passes ``check_impedance`` before it is used: a rejected
    value raises ``AdmittanceConfigError`` and leaves the old one in force.

    Parameters
    ----------
    dt_s : float
        Sample period, s.
    axes : Mapping[str, AxisImpedance], optional
        Impedance for ``'x'`` and ``'y'``; default ``MINIMUM_USABLE`` for both.
    max_pole_hz : float, optional
        ``limits.max_pole_hz``, Hz.
    """

    def __init__(self, dt_s, axes=None, max_pole_hz=DEFAULT_MAX_POLE_HZ):
        self._max_pole_hz = _check_max_pole_hz(max_pole_hz)
        if axes is None:
            axes = {name: MINIMUM_USABLE for name in AXES}
        if set(axes) != set(AXES):
            raise AdmittanceConfigError(
                f'axes = {sorted(axes)}: exactly the task axes {list(AXES)} are required')
        for name in AXES:
            check_impedance(name, axes[name], self._max_pole_hz)
        self._filters = {name: ImpedanceFilter1D(axes[name], dt_s) for name in AXES}

    @property
    def max_pole_hz(self):
        """``limits.max_pole_hz`` in force, Hz."""
        return self._max_pole_hz

    def _axis(self, name):
        if name not in self._filters:
            raise AdmittanceConfigError(f"axis '{name}': allowed axes {list(AXES)}")
        return self._filters[name]

    def update(self, fx, fy):
        """Advance both axes one sample; return (x_i along x, x_i along y), m.

        Parameters
        ----------
        fx, fy : float
            Task-frame force components, N.

        Raises
        ------
        ForceInputError
            If either component is NaN or Inf; neither axis is advanced.
        """
        fx, fy = float(fx), float(fy)
        if not (math.isfinite(fx) and math.isfinite(fy)):
            raise ForceInputError(f'force = ({fx}, {fy}) N is not finite')
        return (self._filters['x'].update(fx), self._filters['y'].update(fy))

    def set_axis(self, name, imp):
        """Validate, then apply, the impedance of axis ``name``; state carries over."""
        axis = self._axis(name)
        check_impedance(name, imp, self._max_pole_hz)
        axis.set_impedance(imp)

    def params(self, name):
        """AxisImpedance in force on axis ``name``."""
        return self._axis(name).impedance

    def state(self, name):
        """(x_i in m, velocity in m/s) of axis ``name``."""
        return self._axis(name).state

    @property
    def offset(self):
        """Current offset (x_i along x, x_i along y), m, as a numpy array."""
        return np.array([self._filters['x'].state[0], self._filters['y'].state[0]])

    def reset(self):
        """Clear the offset and velocity of both axes (re-anchor after a safety reset)."""
        for axis in self._filters.values():
            axis.reset()

    def validate_parameters(self, changes):
        """Check a batch of parameter changes against the settings in force.

        For the node's on-set callback: nothing is applied.  Each name is
        ``<quantity>.<axis>`` as in docs/design.md; quantities not named keep
        their current values, and the combined set per axis must pass
        ``check_impedance``.

        Parameters
        ----------
        changes : Mapping[str, float]
            E.g. ``{'stiffness.y': 170.0}``.

        Returns
        -------
        dict[str, AxisImpedance]
            The validated impedance of every axis touched, for ``set_axis``.

        Raises
        ------
        AdmittanceConfigError
            For an unknown name, a bad value or a set that fails the guard.
        """
        pending = {}
        for full_name, value in changes.items():
            quantity, _, axis = str(full_name).partition('.')
            if quantity not in PARAMETER_SPECS or axis not in AXES:
                raise AdmittanceConfigError(
                    f"'{full_name}' is not an impedance parameter: expected "
                    f"<{'|'.join(PARAMETER_SPECS)}>.<{'|'.join(AXES)}>")
            spec = PARAMETER_SPECS[quantity]
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise AdmittanceConfigError(
                    f'{full_name} = {value!r}: must be a number in '
                    f'{_fmt_range(spec.range, spec.unit)}') from None
            current = pending.get(axis, self.params(axis))
            pending[axis] = replace(current, **{quantity: value})
        for axis, imp in pending.items():
            check_impedance(axis, imp, self._max_pole_hz)
        return pending
