"""Joint velocity estimate: the differentiated angle through a first-order low-pass.

The robot measures joint angles only (potentiometers), so the velocity that
damps the float state and feeds the servo is estimated from successive angle
samples ``dt`` apart, the backward difference smoothed by an exponential
(first-order) low-pass of gain :math:`a`:

.. math:: \\hat{\\dot q}_k = (1 - a)\\, \\hat{\\dot q}_{k-1}
          + a\\, \\frac{q_k - q_{k-1}}{\\Delta t}, \\qquad 0 < a \\le 1

(:math:`a = 1` is the raw difference).  For a cut-off :math:`f_c`,
:math:`a = 1 - e^{-2 \\pi f_c \\Delta t}`, the pole of the ZOH-exact
discretisation of :math:`\\tau \\dot y = u - y`, :math:`\\tau = 1 / (2 \\pi f_c)`
(:meth:`VelocityEstimator.from_cutoff`).  The servo and the driver set the
filter by its cut-off (``velocity_filter_hz``, ``loop.velocity_cutoff``, both
:data:`DEFAULT_CUTOFF_HZ` by default), the sim by its own
(``pneubot_sim.sim_cycle.VELOCITY_CUTOFF_HZ``, 5.68 Hz).  Samples that come
with their own times (``update(q, t_s)``, the driver's, read when the I/O
answers) are differenced over their real interval, :math:`a` recomputed from
:math:`f_c` for each.  The first sample after a start or reset has no
predecessor: it only sets :math:`q_{k-1}`, and the estimate stays where it was
(zero after a reset).

It lives in pneubot_common, below the sim, the driver and the servo core, which
share this one estimator.  No ROS.

Example
-------
>>> est = VelocityEstimator(0.01, gain=0.5, n_joints=1)
>>> [est.update([0.01 * k]).round(6).tolist() for k in range(4)]    # 1 rad/s ramp
[[0.0], [0.5], [0.75], [0.875]]
"""

import math

import numpy as np

from pneubot_common.checks import check_int_range, check_range
from pneubot_common.errors import SafetyConfigError

__all__ = ['DEFAULT_CUTOFF_HZ', 'VelocityEstimator']

DEFAULT_CUTOFF_HZ = 10.0
"""Hz: the velocity low-pass of the servo and the driver unless configured otherwise."""


def _check_dt(dt_s):
    return check_range('velocity estimate dt_s', dt_s, 's', 0.0, math.inf, low_inclusive=False,
                       error=SafetyConfigError)


class VelocityEstimator:
    """Velocity of ``n_joints`` angles sampled every ``dt_s``, one :meth:`update` per sample.

    Parameters
    ----------
    dt_s : float
        Sample period, s (finite, > 0).
    gain : float
        Low-pass gain a per sample, (0, 1]: the weight of the new difference.
    n_joints : int
        Angles per sample (>= 1).

    Attributes
    ----------
    estimate : numpy.ndarray
        Current velocity estimate, rad/s: a new array at each update (never
        changed in place, so a caller may keep the one it was given).
    previous : numpy.ndarray or None
        Angles of the last sample, rad; None before the first.
        Setting ``previous = None`` and ``estimate = 0`` is :meth:`reset`.
    previous_t_s : float or None
        Time of the last stamped sample, s; None before one (or after an unstamped one).
    cutoff_hz : float
        Cut-off of the low-pass, Hz: the one asked for (:meth:`from_cutoff`), or the
        one the gain has at ``dt_s`` (infinite for a = 1).
    """

    def __init__(self, dt_s, gain, n_joints):
        self.dt_s = _check_dt(dt_s)
        self.gain = check_range('velocity estimate gain', gain, '', 0.0, 1.0, low_inclusive=False,
                                error=SafetyConfigError)
        self.n_joints = check_int_range('velocity estimate n_joints', n_joints, '', 1, error=SafetyConfigError)
        # 1 - a once, here: with a = 0.3 it is exactly 0.7, so the sim's numbers are its old ones.
        self._keep = 1.0 - self.gain
        self.cutoff_hz = -math.log(self._keep) / (2.0 * math.pi * self.dt_s) if self._keep > 0.0 else math.inf
        self.estimate = np.zeros(self.n_joints)
        self.previous = None
        self.previous_t_s = None
        self._stamped = False          # from_cutoff(stamped=True): any cut-off > 0 (with_cutoff keeps it)

    @property
    def estimate(self):
        return self._estimate

    @estimate.setter
    def estimate(self, value):
        # Always a new array of n_joints floats: a scalar set by hand (``estimate = 0``) is
        # broadcast here, so update has one form to work on.
        self._estimate = np.array(np.broadcast_to(np.asarray(value, dtype=float), (self.n_joints,)))

    @property
    def previous(self):
        return self._previous

    @previous.setter
    def previous(self, value):
        # As ``estimate``: n_joints floats (or None), so update can take them as they are.
        self._previous = None if value is None else np.array(value, dtype=float).reshape(self.n_joints)

    @classmethod
    def from_cutoff(cls, cutoff_hz, dt_s, n_joints, stamped=False):
        """The estimator whose low-pass has the cut-off ``cutoff_hz``, Hz.

        ``cutoff_hz`` must lie in (0, 1/(2 dt)) (below the Nyquist frequency of ``dt_s``),
        unless ``stamped``: samples fed with their own times (``update(q, t_s)``) need not
        come every ``dt_s``, and any finite cut-off > 0 is taken (the caller's own range applies).
        """
        hz, dt = float(cutoff_hz), _check_dt(dt_s)
        if stamped:
            hz = check_range('velocity estimate cut-off', cutoff_hz, 'Hz', 0.0, math.inf, low_inclusive=False,
                             error=SafetyConfigError)
        elif not (math.isfinite(hz) and 0.0 < hz < 0.5 / dt):
            raise SafetyConfigError(f'velocity estimate cut-off = {hz} Hz: allowed (0, {0.5 / dt:g}) Hz '
                                    '(below the Nyquist frequency)')
        est = cls(dt, 1.0 - math.exp(-2.0 * math.pi * hz * dt), n_joints)
        est.cutoff_hz = hz
        est._stamped = stamped
        return est

    def with_cutoff(self, cutoff_hz, dt_s=None):
        """An estimator with the cut-off ``cutoff_hz`` (Hz) and period ``dt_s`` (s; None: this one's)
        that carries on from this one: same estimate, same last angles and stamp."""
        new = VelocityEstimator.from_cutoff(cutoff_hz, self.dt_s if dt_s is None else dt_s, self.n_joints,
                                            stamped=self._stamped)
        new.estimate, new.previous, new.previous_t_s = self.estimate, self.previous, self.previous_t_s
        return new

    def update(self, q, t_s=None):
        """One sample of the angles (rad), taken at ``t_s`` (s) if given; returns the new estimate (rad/s).

        Without ``t_s`` the samples are ``dt_s`` apart and the gain is fixed.  With it, the
        difference is over the real interval since the last stamped sample, the gain that
        of :attr:`cutoff_hz` over that interval; a sample not later than the last one
        only replaces the last angles (the estimate is kept).

        Raises ``ValueError`` for a sample that is not ``n_joints`` angles (nothing changes).
        """
        q = np.array(q, dtype=float)
        if q.shape != (self.n_joints,):
            raise ValueError(f'velocity estimate: {q.size} angles for {self.n_joints} joints')
        if t_s is None:
            if self._previous is not None:
                # Element by element in floats (numpy on a few angles costs more than the arithmetic):
                # the same operations, in the same order, as keep * estimate + gain * (q - previous) / dt.
                keep, gain, dt = self._keep, self.gain, self.dt_s
                self._estimate = np.array([keep * e + gain * (x - p) / dt for e, x, p in
                                           zip(self._estimate.tolist(), q.tolist(), self._previous.tolist())])
            self._previous, self.previous_t_s = q, None
            return self._estimate
        t_s = float(t_s)
        if self._previous is not None and self.previous_t_s is not None and t_s > self.previous_t_s:
            dt = t_s - self.previous_t_s
            a = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * dt)
            self._estimate = self._estimate + a * ((q - self._previous) / dt - self._estimate)
        self._previous, self.previous_t_s = q, t_s
        return self._estimate

    def reset(self, q=None, t_s=None):
        """Restart: zero estimate; ``q`` (rad), if given, is the previous sample, taken at ``t_s`` (s)."""
        self._estimate = np.zeros(self.n_joints)
        self.previous = q                # the setter makes it n_joints floats (or None)
        self.previous_t_s = None if q is None or t_s is None else float(t_s)
