r"""Pole-placement (RST) joint controller with the demand filter H.

Plant, in the backward-shift operator :math:`q^{-1}` (sample time
:math:`T_s`):

.. math::

    A(q^{-1})\,y_k = q^{-d} B(q^{-1})\,u_k,\qquad
    A = 1 + a_1 q^{-1} + \dots,\quad B = b_0 + b_1 q^{-1} + \dots

(the paper's joint3 model, Richardson et al. 2005 Eq. (1), is
``a=[-1.76, 0.76]``, ``b=[0.0845]``, ``d=2``).  Controller:

.. math::

    R(q^{-1})\,u_k = T(q^{-1})\,r_k - S(q^{-1})\,y_k .

R and S solve the Diophantine equation

.. math::

    A R + q^{-d} B S = A_m A_o

for the desired closed-loop polynomial :math:`A_m` and the observer
polynomial :math:`A_o`; with :math:`T = t_0 A_o`, :math:`t_0 = A_m(1)/B(1)`,
the demand response is

.. math::

    y = \frac{q^{-d} B T}{A_m A_o} r = \frac{t_0\, q^{-d} B}{A_m} r,

independent of :math:`A_o`.  The paper's demand filter H (Fig. 6, Eq. (2))
is this observer polynomial, :math:`A_o = H = 1 - h q^{-1}`,
:math:`h = e^{-2\pi f_c T_s}` (or its square for the second-order
option): it leaves the demand response alone and appears only in the noise
path, where :math:`1/H` is a low-pass (see docs/method.md, "The demand filter H").

With a model feed-forward :math:`u_{ff}` that already carries the demand
(the servo's inverse dynamics, feedforward.py) the loop must not push a second
time: :math:`y = q^{-d} B (T r + R u_{ff}) / (A R + q^{-d} B S)` equals r for
the exact inverse :math:`u_{ff} = A r / (q^{-d} B)` only when :math:`T = S`.
``error_feedback`` designs that form, :math:`R u = S (r - y)`: the feedback
then acts on the tracking error alone.

Integral action, for zero steady-state error under a constant load such as
residual gravity, is the fixed factor :math:`(1 - q^{-1})` in R.

Auxiliary poles (``auxiliary_poles``) are further observer poles,
:math:`A_o = H \prod_i (1 - \alpha_i q^{-1})`: like H they leave the demand
response alone (T carries them too) and shape only the loop's robustness.
With integral action one real pole near 1 (pneubot uses 0.95) makes the
integrator's closed-loop pole slow instead of the minimal solution's pole at
the origin; less phase lag at the crossover, where an unmodelled delay turns
the phase, raises the loop's delay margin (Landau and Zito, *Digital Control
Systems*, Springer 2006, the "auxiliary poles" of pole placement; the numbers
for pneubot's joints, and the faster poles tried, are in docs/method.md, "The
integral design's delay margin: an auxiliary pole").

References
----------
K. J. Astrom and B. Wittenmark, *Computer-Controlled Systems: Theory and
Design*, 3rd ed., Prentice Hall, 1997: Chapter 5 (pole placement, a
polynomial approach: Diophantine equation, Sylvester matrix, observer
polynomial) and Chapter 9, "Nonlinear actuators" (anti-windup of the
general controller R u = T r - S y).
"""

import math
import operator
from dataclasses import dataclass, field

import numpy as np

from pneubot_control.errors import (
    ControlConfigError, check_int_range, check_range)

__all__ = ['RstDesign', 'RstOutput', 'RstController', 'design_rst',
           'demand_filter_polynomial', 'solve_diophantine', 'closed_loop_radius', 'stability_margins']

_INTEGRATOR = np.array([1.0, -1.0])


def _as_coefficients(name, values, unit, allow_empty):
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.ndim != 1 or (arr.size == 0 and not allow_empty):
        raise ControlConfigError(
            f'{name} = {values!r} {unit}: must be a list of numbers'
            f'{"" if allow_empty else " with at least one entry"}')
    if not np.all(np.isfinite(arr)):
        raise ControlConfigError(
            f'{name} = {values!r} {unit}: every coefficient must be finite')
    return arr


def _poly_add(p, q):
    n = max(len(p), len(q))
    out = np.zeros(n)
    out[:len(p)] += p
    out[:len(q)] += q
    return out


def demand_filter_polynomial(cutoff_hz, dt_s, order=1):
    r"""Return the demand filter (observer) polynomial H in :math:`q^{-1}`.

    .. math::

        H(q^{-1}) = (1 - h q^{-1})^n,\qquad h = e^{-2\pi f_c T_s},

    so that :math:`1/H` is an n-th order low-pass with each pole at the
    cut-off :math:`f_c` (Hz) mapped by :math:`z = e^{s T_s}`.

    Parameters
    ----------
    cutoff_hz : float
        Cut-off :math:`f_c` (Hz) in [0, Nyquist); 0 switches the filter off
        (returns ``[1.0]``).
    dt_s : float
        Sample time :math:`T_s` (s).
    order : int
        n, 1 or 2.

    Examples
    --------
    >>> demand_filter_polynomial(6.0, 0.01)
    array([ 1.        , -0.68592217])
    """
    dt_s = check_range('dt_s', dt_s, 's', 0.0, 1.0, low_inclusive=False)
    nyquist_hz = 0.5 / dt_s
    cutoff_hz = check_range('demand_filter_hz', cutoff_hz, 'Hz', 0.0, nyquist_hz,
                            high_inclusive=False)
    order = check_int_range('demand_filter_order', order, '', 1, 2)
    if cutoff_hz == 0.0:
        return np.array([1.0])
    h = math.exp(-2.0 * math.pi * cutoff_hz * dt_s)
    poly = np.array([1.0])
    for _ in range(order):
        poly = np.convolve(poly, [1.0, -h])
    return poly


def solve_diophantine(a, bd, acl):
    r"""Solve :math:`A R + B_d S = A_{cl}` for R, S by a Sylvester matrix.

    All polynomials are coefficient arrays in ascending powers of
    :math:`q^{-1}`.  The minimal solution is taken: :math:`\deg S =
    \deg A - 1`, :math:`\deg R = \max(\deg B_d - 1, \deg A_{cl} - \deg A)`;
    when :math:`\deg A_{cl}` is smaller than the system needs, the extra
    closed-loop poles are at the origin (Astrom & Wittenmark 1997, Ch. 5).

    Parameters
    ----------
    a : array_like
        A, with ``a[0] != 0``.
    bd : array_like
        :math:`B_d = q^{-d} B` (leading zeros for the delay).
    acl : array_like
        Desired closed-loop polynomial.

    Returns
    -------
    r, s : numpy.ndarray

    Raises
    ------
    ControlConfigError
        If A and :math:`B_d` have a common factor (the Sylvester matrix is
        singular), so the poles cannot be placed.
    """
    a = np.asarray(a, dtype=float)
    bd = np.asarray(bd, dtype=float)
    acl = np.asarray(acl, dtype=float)
    na, nb, ncl = len(a) - 1, len(bd) - 1, len(acl) - 1
    if na < 1 or nb < 1:
        raise ControlConfigError(
            f'plant A = {a.tolist()}, q^-d B = {bd.tolist()}: need deg A >= 1 '
            f'and deg q^-d B >= 1')
    nr = max(nb - 1, ncl - na)
    size = na + nr + 1          # = (nr + 1) unknowns in R + na in S
    sylvester = np.zeros((size, size))
    for j in range(nr + 1):
        sylvester[j:j + na + 1, j] = a
    for j in range(na):
        sylvester[j:j + nb + 1, nr + 1 + j] = bd
    rhs = np.zeros(size)
    rhs[:ncl + 1] = acl
    cond = np.linalg.cond(sylvester)
    if not np.isfinite(cond) or cond > 1e12:
        raise ControlConfigError(
            f'plant A = {a.tolist()}, q^-d B = {bd.tolist()}: A and B have a '
            f'common factor (Sylvester matrix condition number {cond:.3g}); '
            f'the poles cannot be placed')
    x = np.linalg.solve(sylvester, rhs)
    return x[:nr + 1], x[nr + 1:]


@dataclass(frozen=True, eq=False)
class RstDesign:
    """A designed RST controller: the plant, the polynomials and the choices.

    Polynomials are numpy arrays of coefficients in ascending powers of
    :math:`q^{-1}`; ``R[0] == 1``.

    Attributes
    ----------
    a, b : numpy.ndarray
        Plant A without its leading 1 and B (as given to :func:`design_rst`).
    delay : int
        Plant delay d (samples).
    dt_s : float
        Sample time (s) of the model and the controller.
    poles : numpy.ndarray
        Requested closed-loop poles (z-plane, complex).
    R, S, T : numpy.ndarray
        Controller polynomials (R includes the integrator when ``integral``).
    Am, Ao : numpy.ndarray
        Desired closed-loop polynomial and observer polynomial (H times the
        auxiliary poles' factors).
    t0 : float
        Reference gain, :math:`A_m(1)/B(1)`.
    integral : bool
    demand_filter_hz : float
    demand_filter_order : int
    auxiliary_poles : numpy.ndarray
        The auxiliary observer poles (z-plane, complex), empty if none.
    error_feedback : bool
        T = S (the feedback acts on the error; see the module docstring).
    """

    a: np.ndarray
    b: np.ndarray
    delay: int
    dt_s: float
    poles: np.ndarray
    R: np.ndarray
    S: np.ndarray
    T: np.ndarray
    Am: np.ndarray
    Ao: np.ndarray
    t0: float
    integral: bool
    demand_filter_hz: float
    demand_filter_order: int
    auxiliary_poles: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    error_feedback: bool = False

    @property
    def A(self):
        """Plant A including the leading 1."""
        return np.concatenate(([1.0], self.a))

    @property
    def Bd(self):
        """Plant :math:`q^{-d} B` (leading zeros for the delay)."""
        return np.concatenate((np.zeros(self.delay), self.b))

    def characteristic_polynomial(self):
        r"""Return :math:`A R + q^{-d} B S` computed from the designed R, S."""
        return _poly_add(np.convolve(self.A, self.R), np.convolve(self.Bd, self.S))

    def closed_loop_poles(self, include_origin=False):
        """Return the roots (z-plane) of :math:`A R + q^{-d} B S`.

        Poles at the origin that come from the minimal-degree solution (the
        trailing zero coefficients) are left out unless ``include_origin``.
        """
        char = self.characteristic_polynomial()
        if not include_origin:
            scale = np.max(np.abs(char))
            keep = np.nonzero(np.abs(char) > 1e-12 * scale)[0]
            char = char[:keep[-1] + 1]
        return np.roots(char)

    def observer_poles(self):
        """Return the roots of the observer polynomial :math:`A_o` (H and the auxiliary poles)."""
        return np.roots(self.Ao) if len(self.Ao) > 1 else np.array([], complex)


def _auxiliary_polynomial(auxiliary_poles):
    aux = np.atleast_1d(np.asarray(auxiliary_poles, dtype=complex)).ravel()
    if aux.size == 0:
        return np.array([1.0]), aux
    if not np.all(np.isfinite(aux)) or np.any(np.abs(aux) >= 1.0):
        raise ControlConfigError(
            f'auxiliary_poles = {aux.tolist()} (z-plane): allowed |p| < 1 (inside the unit circle)')
    poly = np.poly(aux)
    if np.max(np.abs(poly.imag)) > 1e-9:
        raise ControlConfigError(
            f'auxiliary_poles = {aux.tolist()} (z-plane): complex poles must come in conjugate pairs')
    return poly.real.copy(), aux


def design_rst(a, b, delay, poles, dt_s, demand_filter_hz=0.0,
               demand_filter_order=1, integral=False, auxiliary_poles=(), error_feedback=False):
    r"""Design an RST pole-placement controller with demand filter H.

    Solves :math:`A R + q^{-d} B S = A_m A_o` (Sylvester matrix, numpy),
    with :math:`A_m = \prod_i (1 - p_i q^{-1})` from the requested poles,
    :math:`A_o = H` from :func:`demand_filter_polynomial`, the integrator
    :math:`(1 - q^{-1})` as a fixed factor of R when ``integral``, and
    :math:`T = t_0 A_o`, :math:`t_0 = A_m(1)/B(1)` (unit DC gain).

    Parameters
    ----------
    a : sequence of float
        :math:`a_1, a_2, \dots` of A (the leading 1 is implied).
    b : sequence of float
        :math:`b_0, b_1, \dots` of B (rad/V per sample for the joints).
    delay : int
        d >= 1 (samples).
    poles : sequence of complex
        Desired closed-loop poles in the z-plane, inside the unit circle,
        complex ones in conjugate pairs (e.g. ``[0.3+0.05j, 0.3-0.05j]``).
    dt_s : float
        Sample time (s) the model was identified at.
    demand_filter_hz : float
        Cut-off of H (Hz); 0 switches H off (:math:`A_o = 1`).
    demand_filter_order : int
        1 (the paper's H) or 2 (two poles at the same cut-off).
    integral : bool
        Add integral action.
    auxiliary_poles : sequence of complex
        Further observer poles (z-plane, inside the unit circle, complex ones
        in conjugate pairs), multiplied into :math:`A_o` after H; the demand
        response stays :math:`t_0 q^{-d} B / A_m`.
    error_feedback : bool
        :math:`T = S` (feedback on the error, for use with a model feed-forward
        of the demand) instead of :math:`T = t_0 A_o`.

    Returns
    -------
    RstDesign

    Raises
    ------
    ControlConfigError
        Bad coefficients, delay, poles, sample time or filter setting, or a
        plant whose A and B share a factor.

    Examples
    --------
    >>> d = design_rst([-1.76, 0.76], [0.0845], 2, [0.3+0.05j, 0.3-0.05j],
    ...                0.01, demand_filter_hz=6.0)
    >>> np.allclose(np.sort_complex(d.closed_loop_poles()),
    ...             np.sort_complex([0.3-0.05j, 0.3+0.05j, -d.Ao[1]]))
    True
    """
    a = _as_coefficients('a', a, '(dimensionless)', allow_empty=False)
    b = _as_coefficients('b', b, 'rad/V', allow_empty=False)
    delay = check_int_range('delay', delay, 'samples', 1)
    dt_s = check_range('dt_s', dt_s, 's', 0.0, 1.0, low_inclusive=False)
    integral = bool(integral)
    ao = demand_filter_polynomial(demand_filter_hz, dt_s, demand_filter_order)
    aux_poly, aux = _auxiliary_polynomial(auxiliary_poles)
    ao = np.convolve(ao, aux_poly)

    pole_arr = np.atleast_1d(np.asarray(poles, dtype=complex))
    if pole_arr.ndim != 1 or pole_arr.size == 0:
        raise ControlConfigError(
            f'poles = {poles!r} (z-plane): give at least one closed-loop pole')
    if not np.all(np.isfinite(pole_arr)) or np.any(np.abs(pole_arr) >= 1.0):
        raise ControlConfigError(
            f'poles = {pole_arr.tolist()} (z-plane): allowed |p| < 1 '
            f'(inside the unit circle)')
    am_complex = np.poly(pole_arr)
    if np.max(np.abs(am_complex.imag)) > 1e-9:
        raise ControlConfigError(
            f'poles = {pole_arr.tolist()} (z-plane): complex poles must come '
            f'in conjugate pairs (pole_re +/- j pole_im)')
    am = am_complex.real.copy()

    b_sum = float(np.sum(b))
    if abs(b_sum) < 1e-12 * max(1.0, float(np.max(np.abs(b)))):
        raise ControlConfigError(
            f'b = {b.tolist()} rad/V: B(1) = {b_sum:g}, the plant has no '
            f'steady-state gain; allowed B(1) != 0')

    A = np.concatenate(([1.0], a))
    bd = np.concatenate((np.zeros(delay), b))
    a_design = np.convolve(A, _INTEGRATOR) if integral else A
    r1, s = solve_diophantine(a_design, bd, np.convolve(am, ao))
    r = np.convolve(r1, _INTEGRATOR) if integral else r1
    # d >= 1 makes the q^0 coefficient of A R equal A_cl(0) = 1.
    r[0] = 1.0
    t0 = float(np.sum(am)) / b_sum
    return RstDesign(
        a=a, b=b, delay=delay, dt_s=dt_s, poles=pole_arr, R=r, S=s,
        T=s.copy() if error_feedback else t0 * ao, Am=am, Ao=ao, t0=t0, integral=integral,
        demand_filter_hz=float(demand_filter_hz),
        demand_filter_order=int(demand_filter_order), auxiliary_poles=aux,
        error_feedback=bool(error_feedback))


def _char_with(design, extra_delay, gain):
    num = np.concatenate((np.zeros(design.delay + int(extra_delay)), float(gain) * design.b))
    return _poly_add(np.convolve(design.A, design.R), np.convolve(num, design.S))


def closed_loop_radius(design, extra_delay=0, gain=1.0, oscillatory=False):
    r"""Largest |root| of :math:`A R + g\,q^{-(d + e)} B S`: the design on its model, mis-delayed.

    Parameters
    ----------
    design : RstDesign
    extra_delay : int
        e, samples of delay the plant has beyond the model's d.
    gain : float
        g, the plant's gain over the model's.
    oscillatory : bool
        Only the complex roots (the loop's oscillating modes; 0 if none).

    Returns
    -------
    float
        Above 1 the linear loop is unstable.
    """
    roots = np.roots(np.trim_zeros(_char_with(design, extra_delay, gain), 'b'))
    if oscillatory:
        roots = roots[np.abs(roots.imag) > 1e-9]
    return float(np.max(np.abs(roots), initial=0.0))


def stability_margins(design, n_freq=8192):
    r"""Modulus margin and delay margin of the loop :math:`L = q^{-d} B S / (A R)` on its model.

    Modulus margin :math:`\Delta M = \min_\omega |1 + L(e^{j\omega})|` (the
    distance of the Nyquist curve from -1; 0.5 or more is the usual
    requirement, Landau and Zito 2006, Sec. 2.6); delay margin: the smallest,
    over the gain crossovers :math:`|L| = 1`, of the phase margin over the
    crossover frequency, in samples: the extra delay the loop stands.

    Returns
    -------
    (float, float)
        :math:`\Delta M` (dimensionless) and the delay margin (samples; inf
        without a crossover).
    """
    w = np.linspace(1e-4, np.pi, int(n_freq))
    z1 = np.exp(-1j * w)

    def ev(p):
        return np.polyval(np.asarray(p, dtype=float)[::-1], z1)

    loop = ev(design.Bd) * ev(design.S) / (ev(design.A) * ev(design.R))
    modulus = float(np.min(np.abs(1.0 + loop)))
    mag = np.abs(loop)
    cross = np.nonzero(np.diff(np.sign(mag - 1.0)))[0]
    margins = [np.mod(np.angle(loop[i]) + np.pi, 2.0 * np.pi) / w[i] for i in cross]
    return modulus, float(min(margins, default=math.inf))


@dataclass(frozen=True)
class RstOutput:
    """One RST sample: the clamped output ``u`` and the unclamped ``u_unsat`` (V)."""

    u: float
    u_unsat: float


class RstController:
    r"""Run an :class:`RstDesign` sample by sample, with anti-windup.

    With ``antiwindup=True`` the controller is written in the observer form
    of Astrom & Wittenmark (1997, Ch. 9, "Nonlinear actuators"):

    .. math::

        A_o v_k = T r_k - S y_k + (A_o - R)\,w_k,\qquad
        u_k = \operatorname{sat}(v_k),

    where :math:`w` is the *saturated* output, so the controller's state
    follows what the plant really received; without saturation it reduces
    to :math:`R u = T r - S y`.  With ``antiwindup=False`` the naive form
    :math:`R v = T r - S y`, :math:`u = \operatorname{sat}(v)` is run (its
    state follows the unsaturated :math:`v` and winds up).

    After :meth:`reset` with an output the controller cannot hold at zero
    error (no integral action, so :math:`R(1) \ne 0`), the difference is
    carried by an output bias that decays by the factor ``bias_decay`` (the
    largest requested pole magnitude) per sample, i.e. as fast as the
    designed loop, so the handover has no step.

    Parameters
    ----------
    design : RstDesign
    u_min, u_max : float
        Output clamp (V).
    antiwindup : bool
    """

    def __init__(self, design, u_min=-math.inf, u_max=math.inf, antiwindup=True):
        if not isinstance(design, RstDesign):
            raise ControlConfigError(
                f'design = {design!r}: must be an RstDesign from design_rst()')
        for name, value in (('u_min', u_min), ('u_max', u_max)):
            if math.isnan(float(value)):
                raise ControlConfigError(
                    f'{name} = {value!r} V: not a number; allowed range '
                    f'[-inf, inf] V with u_min < u_max')
        if not float(u_min) < float(u_max):
            raise ControlConfigError(
                f'u_max = {u_max!r} V: allowed range (u_min, inf] V with '
                f'u_min = {u_min!r} V')
        self.design = design
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.antiwindup = bool(antiwindup)
        self.bias_decay = float(np.max(np.abs(design.poles)))
        n = max(len(design.R), len(design.Ao))
        self._t = tuple(float(c) for c in design.T)
        self._s = tuple(float(c) for c in design.S)
        r_pad = np.zeros(n)
        r_pad[:len(design.R)] = design.R
        ao_pad = np.zeros(n)
        ao_pad[:len(design.Ao)] = design.Ao
        self._r_tail = tuple(float(c) for c in r_pad[1:])
        self._ao_tail = tuple(float(c) for c in ao_pad[1:])
        self._awr_tail = tuple(float(c) for c in (ao_pad - r_pad)[1:])
        self._r_sum = float(np.sum(design.R))
        self._ts_sum = float(np.sum(design.T) - np.sum(design.S))
        self._bias = 0.0
        self.reset(0.0, 0.0)

    def reset(self, measured, u_out=0.0, demand=None):
        """Fill the past so the controller holds ``measured`` from ``u_out``.

        Past demands are set to ``demand`` (default ``measured``), past
        measurements to ``measured`` and past outputs to the controller's
        equilibrium there; the next output, for the same demand and
        measurement, is ``u_out`` (clamped to the limits): the difference is a
        bias that decays.  With integral action (:math:`R(1) = 0`) any
        ``u_out`` is an equilibrium and is held; otherwise the equilibrium is
        :math:`(T(1) - S(1))\\,y / R(1)` and the rest is a decaying bias.
        """
        y = float(measured)
        r = y if demand is None else float(demand)
        u0 = min(max(float(u_out), self.u_min), self.u_max)
        if abs(self._r_sum) < 1e-12:
            w_eq = u0
        else:
            w_eq = self._ts_sum * y / self._r_sum
        n = len(self._r_tail)
        self._r_hist = [r] * len(self._t)
        self._y_hist = [y] * len(self._s)
        self._w_hist = [w_eq] * n
        self._v_hist = [w_eq] * n
        # The next v for this (demand, measured), the past as just filled: w_eq when r == y.
        v = sum(self._t) * r - sum(self._s) * y
        if self.antiwindup:
            v += sum(self._awr_tail) * w_eq - sum(self._ao_tail) * w_eq
        else:
            v -= sum(self._r_tail) * w_eq
        self._bias = u0 - v

    def take_over(self, demands, measured, outputs):
        """Continue a running loop with this law: fill the past with the loop's real signals.

        After it, the next :meth:`update` runs this controller's law on what the
        loop really did (an adaptive redesign swaps a new law in this way, see
        :class:`pneubot_control.selftune.AdaptiveRst`); the output bias is
        cleared.

        Parameters
        ----------
        demands, measured : sequence of float
            The loop's last demands and measurements (rad), most recent first.
        outputs : sequence of float
            The outputs the loop applied (V), most recent first.  Each sequence
            needs at least one value; a shorter one than the controller's
            memory is extended with its oldest value.
        """
        def past(name, values, n):
            vals = [float(v) for v in values]
            if not vals or not all(math.isfinite(v) for v in vals):
                raise ControlConfigError(f'{name} = {list(values)!r}: allowed at least one '
                                         'value, all finite, most recent first')
            return (vals + [vals[-1]] * n)[:n]

        self._r_hist = past('demands', demands, len(self._t))
        self._y_hist = past('measured', measured, len(self._s))
        n = len(self._r_tail)
        self._w_hist = past('outputs', outputs, n) if n else []
        self._v_hist = list(self._w_hist)
        self._bias = 0.0

    def add_output_bias(self, bias_v):
        """Add ``bias_v`` (V) to the next output; the bias decays by :attr:`bias_decay` per sample."""
        self._bias += float(bias_v)

    def update(self, demand, measured):
        """Run one sample and return an :class:`RstOutput`.

        Parameters
        ----------
        demand : float
            Demanded joint angle :math:`r_k` (rad).
        measured : float
            Measured joint angle :math:`y_k` (rad).
        """
        self._r_hist.insert(0, float(demand))
        self._r_hist.pop()
        self._y_hist.insert(0, float(measured))
        self._y_hist.pop()
        # sum(map(mul, c, x)): the products and the summation of sum(c * x for ...) (so the
        # same result to the bit), without a generator frame per term.
        v = (sum(map(operator.mul, self._t, self._r_hist))
             - sum(map(operator.mul, self._s, self._y_hist)))
        if self.antiwindup:
            v += sum(map(operator.mul, self._awr_tail, self._w_hist))
            v -= sum(map(operator.mul, self._ao_tail, self._v_hist))
        else:
            v -= sum(map(operator.mul, self._r_tail, self._w_hist))
        u_unsat = v + self._bias
        u = min(max(u_unsat, self.u_min), self.u_max)
        w = (u - self._bias) if self.antiwindup else v
        self._bias *= self.bias_decay
        if self._w_hist:
            self._w_hist.insert(0, w)
            self._w_hist.pop()
            self._v_hist.insert(0, v)
            self._v_hist.pop()
        return RstOutput(u=u, u_unsat=u_unsat)
