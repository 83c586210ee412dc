"""The force sensor's tare: the mean of a still window of raw readings, taken on request. ROS-free.

One class for the driver (``/ft_sensor/tare``, the wrench in the sensor frame) and the admittance
rule (``/admittance/tare``, the force before its rotation into the task frame). A strain-gauge
sensor's bias is fixed in the sensor frame, so it is removed there: the tare then stays right as
the arm turns, where an offset taken in the task frame is right only at the pose it was taken at
(docs/method.md, section 9; docs/design.md, the driver's and the admittance's tare services).

``record(f)`` keeps the last ``n_samples`` raw readings; ``take()`` sets the bias to their mean
b = mean(f) when the window was still (every force axis's sample standard deviation, ddof = 1, at
most ``still_threshold_n``), else refuses and keeps the bias (someone is pushing, or the arm
moves); ``remove(f)`` is f - b. The first three components are forces, N; any after them (the
torques of a six-axis wrench) are averaged the same way but not part of the stillness check.

Example
-------
>>> tare = Tare(4)
>>> for f in ([1.1, 0.5, -2.0], [0.9, 0.5, -2.0], [1.1, 0.5, -2.0], [0.9, 0.5, -2.0]):
...     tare.record(f)
>>> tare.take().ok, tare.bias_n.round(6).tolist()
(True, [1.0, 0.5, -2.0])
>>> tare.remove([3.0, 0.5, -2.0]).round(6).tolist()
[2.0, 0.0, 0.0]
"""

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from pneubot_common.checks import check_int_range, check_range
from pneubot_common.errors import ConfigError

__all__ = ['DEFAULT_STILL_THRESHOLD_N', 'Tare']

DEFAULT_STILL_THRESHOLD_N = 0.5
"""Largest per-axis standard deviation of the force accepted in a tare window, N."""

FORCE_AXES = 3   # the components the stillness check looks at: (Fx, Fy, Fz)


class Tare:
    """Bias of a force sensor in its own frame: the mean of a still window, on request (module docstring).

    Parameters
    ----------
    n_samples : int
        Window, samples, in [``low``, ``high``].
    size : int, optional
        Components per reading: 3 (a force) or 6 (a wrench, forces first).
    still_threshold_n : float, optional
        Largest per-axis force standard deviation a window may show, N (> 0).
    name : str, optional
        The window's field name in a refusal, e.g. ``force.tare_samples``.
    low, high : int, optional
        The window's allowed range (``high`` None: no upper limit). A one-sample window has no
        stillness to check.
    error : type, optional
        The ConfigError subclass a bad setting raises.
    input_error : type, optional
        The ValueError subclass a reading :meth:`record` refuses raises.
    """

    @dataclass(frozen=True)
    class Result:
        """Outcome of one tare attempt (``Tare.Result``).

        Attributes
        ----------
        ok : bool
            True if the window was still enough and the bias was taken.
        offset_n : numpy.ndarray
            Mean over the window, N (and N m for torques); in force only when ``ok``.
        std_n : numpy.ndarray
            Per-component sample standard deviation over the window.
        n_samples : int
            Samples averaged (or seen, when too few).
        reason : str
            Human-readable outcome, with the numbers.
        """

        ok: bool
        offset_n: np.ndarray
        std_n: np.ndarray
        n_samples: int
        reason: str

    def __init__(self, n_samples, size=3, still_threshold_n=DEFAULT_STILL_THRESHOLD_N, *, name='tare n_samples',
                 low=2, high=None, error=ConfigError, input_error=ValueError):
        self._n = check_int_range(name, n_samples, 'samples', low, high, error=error)
        self._size = check_int_range('tare size', size, 'components', FORCE_AXES, None, error=error)
        self._still_threshold_n = check_range('still_threshold_n', still_threshold_n, 'N', 0.0, math.inf,
                                              low_inclusive=False, error=error)
        self._input_error = input_error
        self._history = deque(maxlen=self._n)
        self._bias = np.zeros(self._size)
        self._tared = False

    @property
    def n_samples(self):
        """Samples averaged by a tare."""
        return self._n

    @property
    def still_threshold_n(self):
        """Per-axis force standard deviation a tare window may show, N."""
        return self._still_threshold_n

    @property
    def bias_n(self):
        """Bias subtracted by :meth:`remove` (sensor frame), N; zero until a tare."""
        return self._bias.copy()

    @property
    def tared(self):
        """True once a tare has succeeded (its bias is in force)."""
        return self._tared

    def remove(self, reading):
        """The reading less the bias (the reading is not recorded)."""
        return np.asarray(reading, dtype=float) - self._bias

    def record(self, reading):
        """Keep one raw reading for the next tare; the oldest beyond the window goes.

        Raises ``input_error`` for a reading that is not ``size`` finite numbers; nothing is
        recorded then.
        """
        what = 'force_sensor_xyz' if self._size == FORCE_AXES else 'wrench'
        try:
            vec = np.asarray(reading, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise self._input_error(f'{what} = {reading!r}: expected {self._size} numbers') from None
        if vec.shape != (self._size,):
            raise self._input_error(f'{what} has {vec.size} components: expected {self._size}')
        if not all(math.isfinite(v) for v in vec.tolist()):    # per sample: scalar tests, cheaper than numpy's
            raise self._input_error(f'{what} = {vec.tolist()} is not finite')
        self._history.append(vec.copy())

    def take(self):
        """Tare over the last ``n_samples`` recorded readings; a :class:`Tare.Result`.

        Refused, with the bias unchanged, when fewer were recorded or when any force axis's
        standard deviation exceeds ``still_threshold_n``.
        """
        n, seen = self._n, len(self._history)
        if seen < n:
            zeros = np.zeros(self._size)
            return self.Result(False, zeros, zeros.copy(), seen, f'tare refused: only {seen} samples seen, {n} needed')
        window = np.array(self._history)
        mean = window.mean(axis=0)
        std = window.std(axis=0, ddof=1) if n > 1 else np.zeros(self._size)
        limit = self._still_threshold_n
        if np.any(std[:FORCE_AXES] > limit):
            return self.Result(False, mean, std, n, (
                f'tare refused: force varied during the {n}-sample window (std '
                f'{", ".join(f"{v:.3f}" for v in std[:FORCE_AXES])} N; still threshold {limit:g} N): keep the '
                'handle still, nobody touching it, and tare again; offset unchanged'))
        self._bias = mean.copy()
        self._tared = True
        return self.Result(True, mean, std, n, (
            f'tared over {n} samples: sensor-frame bias x {mean[0]:.3f} N, y {mean[1]:.3f} N, '
            f'z {mean[2]:.3f} N'))
