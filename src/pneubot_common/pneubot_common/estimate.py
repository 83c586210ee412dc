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
(:meth:`VelocityEstimator.from_cutoff`); a gain held per sample, as
``pneubot_sim`` uses, is a cut-off that scales with the rate.  The first
sample after a start or reset has no predecessor: it only sets
:math:`q_{k-1}`, and the estimate stays where it was (zero after a reset).

It lives in pneubot_driver, below both of its users in the dependency chain
(description <- driver <- sim <- control), so that the sim node and the servo
core can share one estimator.  No ROS.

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

__all__ = ['VelocityEstimator']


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
    """

    def __init__(self, dt_s, gain, n_joints):
        self.dt_s = _check_dt(dt_s)
        self.gain = check_range('velocity estimate gain', gain, '', 0.0, 1.0, low_inclusive=False,
                                error=SafetyConfigError)
        self.n_joints = check_int_range('velocity estimate n_joints', n_joints, '', 1, error=SafetyConfigError)
        # 1 - a once, here: with a = 0.3 it is exactly 0.7, so the sim's numbers are its old ones.
        self._keep = 1.0 - self.gain
        self.estimate = np.zeros(self.n_joints)
        self.previous = None

    @classmethod
    def from_cutoff(cls, cutoff_hz, dt_s, n_joints):
        """The estimator whose low-pass has the cut-off ``cutoff_hz`` (Hz, in (0, 1/(2 dt)))."""
        hz, dt = float(cutoff_hz), _check_dt(dt_s)
        if not (math.isfinite(hz) and 0.0 < hz < 0.5 / dt):
            raise SafetyConfigError(f'velocity estimate cut-off = {hz} Hz: allowed (0, {0.5 / dt:g}) Hz '
                                    '(below the Nyquist frequency)')
        return cls(dt, 1.0 - math.exp(-2.0 * math.pi * hz * dt), n_joints)

    def update(self, q):
        """One sample of the angles (rad); returns the new estimate (rad/s).

        Raises ``ValueError`` for a sample that is not ``n_joints`` angles (nothing changes).
        """
        q = np.array(q, dtype=float)
        if q.shape != (self.n_joints,):
            raise ValueError(f'velocity estimate: {q.size} angles for {self.n_joints} joints')
        if self.previous is not None:
            self.estimate = self._keep * self.estimate + self.gain * (q - self.previous) / self.dt_s
        self.previous = q
        return self.estimate

    def reset(self, q=None):
        """Restart: zero estimate; ``q`` (rad), if given, is the previous sample."""
        self.estimate = np.zeros(self.n_joints)
        self.previous = None if q is None else np.array(q, dtype=float)
