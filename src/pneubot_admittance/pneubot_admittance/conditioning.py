"""Force input conditioning: frame change, tare, low-pass and deadband.

The wrench on ``/ft_sensor/wrench`` is the force the patient applies to the
robot, in the ``ft_sensor`` frame (docs/design.md, "Joint names, frames and signs").  Before
it reaches the impedance filter it is

1. rotated into the ``task`` frame with the current kinematics
   (``sensor_to_task``);
2. tared: a still-window average, taken on request, is subtracted from then
   on (a 1 N bias is a 20 mm offset at K = 50 N/m).  The node tares in the
   sensor frame, before the rotation (``pneubot_common.tare.Tare``: the bias
   is fixed there), so ``ForceConditioner`` does the two steps below only;
3. optionally low-pass filtered (first order, off by default);
4. optionally passed through a continuous deadband.

Task frame: origin on the joint2 axis, **x vertical up**, **y horizontal
reach** (away from the base), and z = x × y the lateral axis, normal to the
plane in which joint2 and joint3 move (with joint1 = 0: task y = base x,
task x = base z, task z = base y).  The 2-D controller of Richardson et al.
(Control Engineering Practice 13 (2005) 291-303, Section 6) acts in the x-y
plane only, so the lateral component is dropped: the arm cannot move along
it except through joint1, which is held.

Example
-------
>>> import numpy as np
>>> cond = ForceConditioner(0.01, deadband_n=0.5)
>>> cond.update([3.0, 0.25]).round(6).tolist()      # 0.5 N off each axis, none left of 0.25 N
[2.5, 0.0]
"""

import math
import numpy as np

from pneubot_admittance.errors import AdmittanceConfigError, ForceInputError
from pneubot_common.checks import check_range
from pneubot_common.tare import DEFAULT_STILL_THRESHOLD_N

__all__ = [
    'ForceConditioner',
    'deadband',
    'lowpass_coefficient',
    'task_rotation_from_base',
    'sensor_to_task3',
    'sensor_to_task',
]

_ROTATION_TOL = 1e-6


def _finite_vector(values, size, what):
    try:
        vec = np.asarray(values, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ForceInputError(f'{what} = {values!r}: expected {size} numbers') from None
    if vec.shape != (size,):
        raise ForceInputError(f'{what} has {vec.size} components: expected {size}')
    if not all(math.isfinite(v) for v in vec.tolist()):      # scalar tests: cheaper than numpy's on 2-3 values
        raise ForceInputError(f'{what} = {vec.tolist()} is not finite')
    return vec


def task_rotation_from_base(joint1_rad):
    """Rotation R_task_base taking base_link components into task components.

    The task plane turns with joint1 about base z (vertical).  Expressed in
    base_link, the task axes are x_t = (0, 0, 1) (up), y_t = (cos q1, sin q1, 0)
    (reach) and z_t = x_t × y_t = (-sin q1, cos q1, 0) (lateral); they are the
    rows of R_task_base, so f_task = R_task_base @ f_base.  Compose with the
    sensor's orientation from the kinematics, R_task_sensor =
    R_task_base @ R_base_sensor, for ``sensor_to_task``.

    Parameters
    ----------
    joint1_rad : float
        Base joint angle, rad.

    Returns
    -------
    numpy.ndarray
        3 x 3 rotation matrix.
    """
    c, s = math.cos(joint1_rad), math.sin(joint1_rad)
    return np.array([[0.0, 0.0, 1.0],
                     [c, s, 0.0],
                     [-s, c, 0.0]])


def _check_rotation(rotation):
    try:
        rot = np.asarray(rotation, dtype=float)
    except (TypeError, ValueError):
        raise ForceInputError(f'R_task_sensor = {rotation!r}: expected a 3 x 3 rotation') from None
    if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
        raise ForceInputError(
            f'R_task_sensor must be a finite 3 x 3 matrix, got shape {rot.shape}')
    err = float(np.max(np.abs(rot.T @ rot - np.eye(3))))
    if err > _ROTATION_TOL or np.linalg.det(rot) < 0.0:
        raise ForceInputError(
            f'R_task_sensor is not a rotation (|R^T R - I| = {err:.2e}, '
            f'det = {np.linalg.det(rot):.6f}): allowed |R^T R - I| <= {_ROTATION_TOL:g}, det = +1')
    return rot


def sensor_to_task3(force_sensor_xyz, R_task_sensor):
    """Rotate a force from the ft_sensor frame into the task frame, all 3 components.

    f_task = R_task_sensor · f_sensor (a force is a free vector: no lever arm).

    Parameters
    ----------
    force_sensor_xyz : array_like, shape (3,)
        Force on the robot in ft_sensor components, N.
    R_task_sensor : array_like, shape (3, 3)
        Rotation whose columns are the sensor axes expressed in the task frame.

    Returns
    -------
    numpy.ndarray, shape (3,)
        (x up, y reach, z lateral), N.

    Raises
    ------
    ForceInputError
        For a non-finite force or a matrix that is not a proper rotation.
    """
    force = _finite_vector(force_sensor_xyz, 3, 'force_sensor_xyz')
    return _check_rotation(R_task_sensor) @ force


def sensor_to_task(force_sensor_xyz, R_task_sensor):
    """Task-plane force (x up, y reach) from a sensor-frame force, N.

    As ``sensor_to_task3``, dropping the lateral task z component, which
    the 2-D impedance controller does not act on.

    Returns
    -------
    numpy.ndarray, shape (2,)
        (F_x, F_y) in the task frame, N.
    """
    return sensor_to_task3(force_sensor_xyz, R_task_sensor)[:2]


def deadband(force_n, width_n):
    """Continuous deadband: zero inside ±width, shifted toward 0 by width outside.

    d(f) = sign(f) · max(|f| - w, 0), per component, so d is continuous and
    has slope 1 outside the band (no step at the edge).

    Parameters
    ----------
    force_n : array_like
        Force components, N.
    width_n : float
        Half-width w of the band, N (>= 0; 0 is the identity).

    Returns
    -------
    numpy.ndarray
        Same shape as ``force_n``, N.
    """
    f = np.asarray(force_n, dtype=float)
    if width_n == 0.0:
        # sign(f) max(|f|, 0) is f itself (a product by +-1 is exact) with -0 as +0, as f + 0 gives
        # (a scalar for a scalar): the per-sample default, off.
        return f + 0.0
    return np.sign(f) * np.maximum(np.abs(f) - float(width_n), 0.0)


def lowpass_coefficient(cutoff_hz, dt_s):
    """Pole a of the ZOH-exact first-order low-pass, y[k+1] = a y[k] + (1 - a) u[k].

    Discretises tau y' = u - y, tau = 1/(2 pi f_c), for an input held over
    each sample: a = exp(-2 pi f_c dt).  DC gain 1; |H| = 1/sqrt(2) at f_c
    up to sampling effects of order (2 pi f_c dt)^2.

    Parameters
    ----------
    cutoff_hz : float
        f_c, Hz (> 0).
    dt_s : float
        Sample period, s (> 0).

    Returns
    -------
    float
    """
    return math.exp(-2.0 * math.pi * float(cutoff_hz) * float(dt_s))


class ForceConditioner:
    """Low-pass and deadband of the task-plane force, one call per sample.

    ``update(f)`` returns deadband(lowpass(f)). The bias is removed before this, in the
    sensor frame where it is fixed (``pneubot_common.tare.Tare``, as the admittance rule does);
    this class keeps the stillness threshold that tare uses.

    Parameters
    ----------
    dt_s : float
        Sample period, s (> 0).
    lowpass_hz : float, optional
        First-order low-pass cut-off, Hz; 0 (default) turns it off.  Must be
        below the Nyquist frequency 1/(2 dt).
    deadband_n : float, optional
        Deadband half-width per axis, N (>= 0; default 0: off).
    still_threshold_n : float, optional
        Largest per-axis standard deviation, N, that a tare window may show;
        above it the tare is refused (someone is pushing or the arm moves).
    """

    def __init__(self, dt_s, lowpass_hz=0.0, deadband_n=0.0, still_threshold_n=DEFAULT_STILL_THRESHOLD_N):
        self._dt_s = check_range('dt_s', dt_s, 's', 0.0, math.inf, low_inclusive=False,
                                 error=AdmittanceConfigError)
        self.set_lowpass(lowpass_hz)
        self.set_deadband(deadband_n)
        self._still_threshold_n = check_range('still_threshold_n', still_threshold_n, 'N', 0.0,
                                              math.inf, low_inclusive=False,
                                              error=AdmittanceConfigError)
        self._lp_state = None

    # -- settings ---------------------------------------------------------------

    def set_lowpass(self, lowpass_hz):
        """Set the low-pass cut-off, Hz (0: off); the filter state is kept."""
        hz = float(lowpass_hz)
        nyquist = 0.5 / self._dt_s
        if not (math.isfinite(hz) and 0.0 <= hz < nyquist):
            raise AdmittanceConfigError(
                f'force.lowpass_hz = {hz} Hz: allowed 0 (off) or (0, {nyquist:g}) Hz '
                f'(below the Nyquist frequency)')
        self._lowpass_hz = hz
        self._lp_a = lowpass_coefficient(hz, self._dt_s) if hz > 0.0 else 0.0

    def set_deadband(self, deadband_n):
        """Set the deadband half-width, N (0: off)."""
        self._deadband_n = check_range('force.deadband_n', deadband_n, 'N', 0.0,
                                       error=AdmittanceConfigError)

    @property
    def lowpass_hz(self):
        """Low-pass cut-off in force, Hz (0: off)."""
        return self._lowpass_hz

    @property
    def deadband_n(self):
        """Deadband half-width in force, N."""
        return self._deadband_n

    @property
    def still_threshold_n(self):
        """Per-axis standard deviation a tare window may show, N."""
        return self._still_threshold_n

    # -- per sample ---------------------------------------------------------------

    def update(self, f_task_xy):
        """Condition one sample of the task-plane force.

        Parameters
        ----------
        f_task_xy : array_like, shape (2,)
            (F_x, F_y) in the task frame, N, as from ``sensor_to_task``.

        Returns
        -------
        numpy.ndarray, shape (2,)
            deadband(lowpass(f)), N.

        Raises
        ------
        ForceInputError
            For a non-finite or malformed sample; no state changes.
        """
        force = _finite_vector(f_task_xy, 2, 'f_task_xy')
        if self._lowpass_hz > 0.0:
            if self._lp_state is None:
                self._lp_state = force.copy()      # start settled: no start-up ramp
            else:
                a = self._lp_a
                self._lp_state = a * self._lp_state + (1.0 - a) * force
            force = self._lp_state.copy()
        else:
            self._lp_state = force.copy()
        return deadband(force, self._deadband_n)
