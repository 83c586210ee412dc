r"""ARX identification of a joint: PRBS excitation, batch and recursive LS.

Model (sample time :math:`T_s`, backward shift :math:`q^{-1}`):

.. math::

    A(q^{-1})\,y_k = q^{-d} B(q^{-1})\,u_k + e_k,\qquad
    A = 1 + a_1 q^{-1} + \dots + a_{n_a} q^{-n_a},\quad
    B = b_0 + b_1 q^{-1} + \dots + b_{n_b - 1} q^{-(n_b - 1)}

written as the linear regression :math:`y_k = \varphi_k^\top \vartheta + e_k`
with :math:`\varphi_k = [-y_{k-1}, \dots, -y_{k-n_a}, u_{k-d}, \dots,
u_{k-d-n_b+1}]` and :math:`\vartheta = [a_1, \dots, b_0, \dots]`.  The
paper's joint3 model (Richardson et al. 2005, Eq. (1)) is
:math:`n_a = 2, n_b = 1, d = 2`: ``a=[-1.76, 0.76]``, ``b=[0.0845]``.

References
----------
L. Ljung, *System Identification: Theory for the User*, 2nd ed., Prentice
Hall, 1999: Sections 4.2 (ARX), 7.3 (least squares), 11.2 (recursive least
squares with forgetting factor).
"""

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from pneubot_control.errors import ControlConfigError, check_int_range, check_range

__all__ = ['ArxModel', 'Rls', 'fit_arx', 'prbs', 'resample_model']


def prbs(n, amplitude, seed, min_hold=1):
    """Return a pseudo-random binary sequence of ``n`` samples, +/- ``amplitude``.

    A maximum-length sequence (``scipy.signal.max_len_seq``) whose register
    length is the smallest that gives a period of at least
    ``ceil(n / min_hold)`` bits, started from a seeded random state; each
    bit is held for ``min_hold`` samples, which moves the excitation's
    power below :math:`1/(2\\,\\mathrm{min\\_hold}\\,T_s)`.

    Parameters
    ----------
    n : int
        Number of samples, >= 1.
    amplitude : float
        Level (V), > 0.
    seed : int
        Seed of the register's initial state (same seed, same sequence).
    min_hold : int
        Samples per bit, >= 1.

    Examples
    --------
    >>> u = prbs(100, 0.5, seed=1, min_hold=4)
    >>> sorted(set(u.tolist()))
    [-0.5, 0.5]
    """
    n = check_int_range('n', n, 'samples', 1)
    amplitude = check_range('amplitude', amplitude, 'V', 0.0, low_inclusive=False)
    min_hold = check_int_range('min_hold', min_hold, 'samples', 1)
    bits_needed = -(-n // min_hold)
    nbits = max(2, int(math.ceil(math.log2(bits_needed + 1))))
    if nbits > 32:
        raise ControlConfigError(
            f'n = {n} samples with min_hold = {min_hold}: needs a {nbits}-bit '
            f'register; allowed n / min_hold < 2^32')
    rng = np.random.default_rng(seed)
    state = rng.integers(0, 2, size=nbits)
    if not state.any():
        state[0] = 1
    bits, _ = signal.max_len_seq(nbits, state=state, length=bits_needed)
    levels = np.where(bits > 0, amplitude, -amplitude)
    return np.repeat(levels, min_hold)[:n].astype(float)


def _check_orders(na, nb, delay):
    na = check_int_range('na', na, '(model order)', 0)
    nb = check_int_range('nb', nb, '(model order)', 1)
    delay = check_int_range('delay', delay, 'samples', 0)
    return na, nb, delay


def _first_index(na, nb, delay):
    """First sample whose regressor needs no data before sample 0."""
    return max(na, delay + nb - 1)


def _regressors(u, y, na, nb, delay):
    k0 = _first_index(na, nb, delay)
    n = len(y)
    cols = [-y[k0 - i:n - i] for i in range(1, na + 1)]
    cols += [u[k0 - delay - j:n - delay - j] for j in range(nb)]
    return np.column_stack(cols), k0


@dataclass(frozen=True, eq=False)
class ArxModel:
    """An identified ARX model and its fit figures.

    Attributes
    ----------
    a : numpy.ndarray
        :math:`a_1 \\dots a_{n_a}` (A's leading 1 implied).
    b : numpy.ndarray
        :math:`b_0 \\dots b_{n_b-1}` (output unit per input unit, e.g. rad/V).
    delay : int
        d (samples).
    dt_s : float or None
        Sample time (s) the model belongs to (None if unknown).
    npe : float
        Normalised one-step prediction error
        :math:`\\lVert y - \\hat y\\rVert / \\lVert y - \\bar y\\rVert`
        on the fitting data (0 = perfect; 1 = no better than the mean).
    residual_std : float
        Standard deviation of the one-step residual (output unit).
    """

    a: np.ndarray
    b: np.ndarray
    delay: int
    dt_s: float | None = None
    npe: float = math.nan
    residual_std: float = math.nan

    @property
    def A(self):
        """A with its leading 1."""
        return np.concatenate(([1.0], np.asarray(self.a, float)))

    @property
    def Bd(self):
        """:math:`q^{-d} B` (leading zeros for the delay)."""
        return np.concatenate((np.zeros(self.delay), np.asarray(self.b, float)))

    @property
    def first_index(self):
        """First sample index that one-step prediction can produce."""
        return _first_index(len(self.a), len(self.b), self.delay)

    def predict(self, u, y):
        """Return the one-step-ahead prediction :math:`\\hat y_k = \\varphi_k^\\top \\vartheta`.

        Samples before :attr:`first_index` (whose regressor would need data
        before sample 0) are NaN.
        """
        u = np.asarray(u, dtype=float)
        y = np.asarray(y, dtype=float)
        phi, k0 = _regressors(u, y, len(self.a), len(self.b), self.delay)
        yhat = np.full(len(y), np.nan)
        yhat[k0:] = phi @ np.concatenate((self.a, self.b))
        return yhat

    def simulate(self, u, y0=0.0):
        """Return the free-run (simulation) response to ``u``.

        The first :attr:`first_index` outputs are taken from ``y0`` (a
        scalar, repeated, or a sequence, e.g. the measured outputs there);
        from then on only ``u`` and the model's own past outputs are used
        (``scipy.signal.lfilter`` with initial conditions).
        """
        u = np.asarray(u, dtype=float)
        k0 = self.first_index
        y_start = np.broadcast_to(np.asarray(y0, dtype=float), (k0,)) \
            if np.ndim(y0) == 0 else np.asarray(y0, dtype=float)[:k0]
        if len(y_start) < k0:
            raise ControlConfigError(
                f'y0 has {len(y_start)} samples: need {k0} initial outputs '
                f'(or a scalar)')
        y = np.empty(len(u))
        y[:k0] = y_start
        if len(u) > k0:
            bd, a_full = self.Bd, self.A
            past_y = y[:k0][::-1]
            past_u = u[:k0][::-1]
            zi = signal.lfiltic(bd, a_full, y=past_y, x=past_u)
            y[k0:], _ = signal.lfilter(bd, a_full, u[k0:], zi=zi)
        return y


def fit_arx(u, y, na, nb, delay, dt_s=None):
    """Fit an ARX model by batch least squares (``numpy.linalg.lstsq``).

    Minimises :math:`\\sum_k (y_k - \\varphi_k^\\top\\vartheta)^2` over the
    samples whose regressor is complete (Ljung 1999, Sec. 7.3).

    Parameters
    ----------
    u, y : array_like
        Input (e.g. U_des in V) and output (joint angle in rad), same length.
    na, nb : int
        Orders: ``na >= 0`` coefficients of A after the 1, ``nb >= 1`` of B.
    delay : int
        d >= 0 (samples).
    dt_s : float, optional
        Sample time (s), stored in the model.

    Returns
    -------
    ArxModel
        With ``npe`` and ``residual_std`` of the one-step prediction.

    Raises
    ------
    ControlConfigError
        Bad orders, mismatched or non-finite data, too few samples, or data
        that do not excite the model (rank-deficient regressor matrix).

    Examples
    --------
    >>> u = prbs(500, 1.0, seed=0, min_hold=3)
    >>> truth = ArxModel(np.array([-1.76, 0.76]), np.array([0.0845]), 2)
    >>> model = fit_arx(u, truth.simulate(u), 2, 1, 2)
    >>> np.allclose(model.a, [-1.76, 0.76]) and np.allclose(model.b, [0.0845])
    True
    """
    na, nb, delay = _check_orders(na, nb, delay)
    if dt_s is not None:
        dt_s = check_range('dt_s', dt_s, 's', 0.0, low_inclusive=False)
    u = np.asarray(u, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if u.shape != y.shape:
        raise ControlConfigError(
            f'u has {u.size} samples and y has {y.size}: they must match')
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ControlConfigError('u, y: every sample must be finite')
    n_par = na + nb
    k0 = _first_index(na, nb, delay)
    if u.size - k0 < 2 * n_par:
        raise ControlConfigError(
            f'u, y have {u.size} samples: need at least {k0 + 2 * n_par} for '
            f'na = {na}, nb = {nb}, delay = {delay}')
    phi, k0 = _regressors(u, y, na, nb, delay)
    target = y[k0:]
    theta, _, rank, _ = np.linalg.lstsq(phi, target, rcond=None)
    if rank < n_par:
        raise ControlConfigError(
            f'u, y: the regressor matrix has rank {rank} < {n_par} parameters; '
            f'the input does not excite the model (use a PRBS)')
    residual = target - phi @ theta
    spread = np.linalg.norm(target - np.mean(target))
    npe = float(np.linalg.norm(residual) / spread) if spread > 0 else math.nan
    dof = max(len(residual) - n_par, 1)
    residual_std = float(math.sqrt(np.sum(residual ** 2) / dof))
    return ArxModel(a=theta[:na].copy(), b=theta[na:].copy(), delay=delay,
                    dt_s=dt_s, npe=npe, residual_std=residual_std)


class Rls:
    r"""Recursive least squares with exponential forgetting for an ARX model.

    Per sample (Ljung 1999, Sec. 11.2):

    .. math::

        K_k = \frac{P_{k-1}\varphi_k}{\lambda + \varphi_k^\top P_{k-1}\varphi_k},
        \quad
        \vartheta_k = \vartheta_{k-1} + K_k (y_k - \varphi_k^\top\vartheta_{k-1}),
        \quad
        P_k = \frac{(I - K_k\varphi_k^\top) P_{k-1}}{\lambda}.

    Parameters
    ----------
    na, nb, delay : int
        Model structure, as in :func:`fit_arx`.
    forgetting : float
        :math:`\lambda` in (0, 1]; 1 = no forgetting (the estimate then
        approaches the batch one); memory is about :math:`1/(1 - \lambda)`
        samples.
    p0 : float
        Initial covariance :math:`P_0 = p_0 I`, > 0 (large = vague prior).
    dt_s : float, optional
        Sample time (s) stored in :meth:`model`.
    """

    def __init__(self, na, nb, delay, forgetting=0.99, p0=1e3, dt_s=None):
        self.na, self.nb, self.delay = _check_orders(na, nb, delay)
        self.forgetting = check_range('forgetting', forgetting, '(dimensionless)',
                                      0.0, 1.0, low_inclusive=False)
        self.p0 = check_range('p0', p0, '(parameter variance)', 0.0,
                              low_inclusive=False)
        self.dt_s = dt_s
        n_par = self.na + self.nb
        self.theta = np.zeros(n_par)
        self.P = self.p0 * np.eye(n_par)
        self.n_updates = 0
        self._y_past = np.zeros(self.na)                   # y_{k-1} ... y_{k-na}
        self._u_past = np.zeros(self.delay + self.nb)      # u_k ... u_{k-d-nb+1}
        self._samples = 0

    def update(self, u_k, y_k):
        """Take the input applied at sample k and the output measured at k.

        The parameters are updated once the regressor is complete (after
        ``max(na, delay + nb - 1)`` samples).  Returns a copy of
        :math:`\\vartheta = [a_1, \\dots, b_0, \\dots]`.
        """
        self._u_past = np.roll(self._u_past, 1)
        self._u_past[0] = float(u_k)
        y_k = float(y_k)
        if self._samples >= _first_index(self.na, self.nb, self.delay):
            phi = np.concatenate((-self._y_past, self._u_past[self.delay:]))
            p_phi = self.P @ phi
            gain = p_phi / (self.forgetting + phi @ p_phi)
            self.theta = self.theta + gain * (y_k - phi @ self.theta)
            self.P = (self.P - np.outer(gain, p_phi)) / self.forgetting
            self.P = 0.5 * (self.P + self.P.T)
            self.n_updates += 1
        if self.na:
            self._y_past = np.roll(self._y_past, 1)
            self._y_past[0] = y_k
        self._samples += 1
        return self.theta.copy()

    def model(self):
        """Return the current estimate as an :class:`ArxModel` (no fit figures)."""
        return ArxModel(a=self.theta[:self.na].copy(), b=self.theta[self.na:].copy(),
                        delay=self.delay, dt_s=self.dt_s)


def _continuous_roots(name, roots, dt_s):
    """Map z-plane roots to the s-plane, s = ln(z)/T; refuse z on (-inf, 0]."""
    bad = [z for z in roots if abs(z.imag) < 1e-12 and z.real <= 0.0]
    if bad:
        raise ControlConfigError(
            f'{name} roots {np.round(bad, 6).tolist()} (z-plane): on the '
            f'non-positive real axis, no continuous-time equivalent; allowed '
            f'roots off (-inf, 0]')
    return np.log(roots.astype(complex)) / dt_s


def _polynomial(roots):
    return np.real(np.poly(roots)) if len(roots) else np.array([1.0])


def _dc_group_delay(poly):
    """Group delay at DC (samples) of a polynomial in q^-1: sum(i c_i) / sum(c_i)."""
    poly = np.asarray(poly, dtype=float)
    return float(np.sum(np.arange(len(poly)) * poly) / np.sum(poly))


def resample_model(model, dt_new):
    r"""Convert an ARX model to another sample time through its poles and zeros.

    Method (matched poles and zeros, matched gain, matched lag):

    1. Each pole, and each zero of B, is mapped through its continuous
       equivalent, :math:`s = \ln(z)/T`, :math:`z' = e^{s T'}`.
    2. With :math:`m` poles at :math:`z = 1` (integrators, |z - 1| < 1e-9)
       factored out as :math:`A = (1 - q^{-1})^m A_r`, the steady-state
       gain :math:`B(1)/A_r(1)` is scaled by :math:`(T'/T)^m`: the DC gain
       (m = 0) or the ramp rate per second of an integrating joint (m = 1)
       is unchanged.
    3. The delay is chosen so that the low-frequency lag in seconds is kept
       to the nearest sample: the model's DC group delay
       :math:`D = T\,(d + 	au_g(B) - 	au_g(A_r))` (:math:`	au_g(P) =
       \sum_i i\,p_i / \sum_i p_i` samples) belongs to a continuous lag
       :math:`C = D - (1 + m)\,T/2` (each hold and each sampled integrator
       lags half a sample); :math:`d' = \mathrm{round}((C + (1 + m)T'/2)/T'
       - 	au_g(B') + 	au_g(A_r'))`, at least 1 if d was.

    Exact for poles and gain; the delay is exact to half a new sample.  For
    the paper's Eq. (1) (100 Hz, d = 2) this gives d' = 3 at 200 Hz and
    d' = 2 at 50 Hz, and the round trip 100 -> 200 -> 100 Hz returns Eq. (1).
    Sampling zeros are only approximated (they have no continuous
    counterpart).

    Parameters
    ----------
    model : ArxModel
        With ``dt_s`` set.
    dt_new : float
        Target sample time (s), > 0.

    Returns
    -------
    ArxModel
        Same orders (``len(a)``, ``len(b)``), ``dt_s = dt_new``, no fit figures.

    Raises
    ------
    ControlConfigError
        ``model.dt_s`` unknown, a pole or zero on the non-positive real axis
        (no continuous equivalent), or B(1) = 0.
    """
    if model.dt_s is None:
        raise ControlConfigError(
            'model.dt_s = None s: the sample time the model was identified at '
            'is needed to convert it; allowed range (0, inf) s')
    dt_old = check_range('model.dt_s', model.dt_s, 's', 0.0, low_inclusive=False)
    dt_new = check_range('dt_new', dt_new, 's', 0.0, low_inclusive=False)
    a_full = model.A
    b = np.asarray(model.b, dtype=float)

    poles = np.roots(a_full) if len(a_full) > 1 else np.array([], complex)
    is_integrator = np.abs(poles - 1.0) < 1e-9
    m = int(np.count_nonzero(is_integrator))
    other_poles = poles[~is_integrator]
    zeros = np.roots(b) if len(b) > 1 else np.array([], complex)
    if abs(np.sum(b)) < 1e-12 * max(1.0, float(np.max(np.abs(b)))):
        raise ControlConfigError(
            f'b = {b.tolist()}: B(1) = {np.sum(b):g}, no steady-state gain to '
            f'match; allowed B(1) != 0')

    new_poles = np.exp(_continuous_roots('A', other_poles, dt_old) * dt_new)
    new_zeros = np.exp(_continuous_roots('B', zeros, dt_old) * dt_new)
    a_rest = _polynomial(other_poles)
    a_rest_new = _polynomial(new_poles)
    b_shape = _polynomial(new_zeros)
    gain_new = float(np.sum(b)) / float(np.sum(a_rest)) * (dt_new / dt_old) ** m
    b_new = b_shape * gain_new * float(np.sum(a_rest_new)) / float(np.sum(b_shape))
    a_new = a_rest_new
    for _ in range(m):
        a_new = np.convolve(a_new, [1.0, -1.0])

    lag_s = dt_old * (model.delay + _dc_group_delay(b) - _dc_group_delay(a_rest)) \
        - (1 + m) * dt_old / 2
    delay_new = int(round((lag_s + (1 + m) * dt_new / 2) / dt_new
                          - _dc_group_delay(b_new) + _dc_group_delay(a_rest_new)))
    delay_new = max(1 if model.delay >= 1 else 0, delay_new)
    return ArxModel(a=a_new[1:].copy(), b=b_new, delay=delay_new, dt_s=dt_new)
