r"""Force-sensor calibration fits: calibration matrix, moment cross-talk, handle payload.

Three least-squares fits for the end-point force sensor, each with a check
that the data determine every unknown (otherwise :class:`CalibrationFitError`
names the axis or parameter that is not excited):

* :func:`fit_calibration_matrix`: the matrix and offset of
  :math:`w \approx C r + b` from known loads :math:`w` (3 forces, or 6
  force and torque components) and raw readings :math:`r` (the N volts of the
  three-channel analog amplifier, or the 6 raw channels of a 6-axis sensor).
* :func:`fit_crosstalk`: the moment-coupled cross-talk of a 3-axis sensor,

  .. math:: r = A f + B m + r_0 ,

  with :math:`f` the force and :math:`m` the moment at the sensor origin
  (both in the sensor frame).  Richardson et al. (2005, Section 6) name the
  sensor's sensitivity to applied torque as the main limit on performance; a
  force at a known point :math:`p` of the handle gives the known moment
  :math:`m = p \times f`, so loads at two or more points separate A from B.
  The corrected force for a push at the handle point :math:`p_h` is then
  :math:`f = (A + B [p_h]_\times)^{-1} (r - r_0)`.
* :func:`fit_payload`: the handle's mass and the sensor's bias from static
  poses, :math:`f = m R^\top g + f_b`; for a 6-axis sensor also the mass
  times the centre of mass and the torque bias,
  :math:`\tau = (m c) \times (R^\top g) + \tau_b` (the 10-parameter
  formulation of force_torque_tools' ``ft_calib``; D. Kubus, T. Kroeger,
  F. Wahl, "On-line estimation of inertial parameters using a
  recursive total least-squares approach", IROS 2008).
  :func:`gravity_reading` is the reading a handle at rest gives in a pose,
  for an admittance to subtract (:func:`compensate_gravity`).

Conventions: ``rotation`` is the sensor frame's orientation in the world
(``base_link``, z up, so gravity is :math:`(0, 0, -g)`), a 3 x 3 matrix whose
columns are the sensor axes in world coordinates; forces in N, moments and
torques in N·m, points in m, readings in their own unit (V, or counts).

How far a data set excites the unknowns is measured on the column-scaled
regressor (each column divided by its norm, after removing its mean where
the fit has an offset), whose condition number is scale-free: it is 1 for
orthogonal columns and grows as columns become combinations of each other.
A fit is refused above ``max_condition`` (default :data:`DEFAULT_MAX_CONDITION`
= 1e3: a reading error of 0.1 % of the spread may then become 100 % in the
worst-determined direction).  The axis named is the one whose column is
closest to a combination of the columns before it (a QR decomposition in the
order forces, then moments), so a load set with no vertical load names
``Fz``, and loads all applied at one point name the moments.

Example
-------
>>> rng = np.random.default_rng(0)
>>> S = np.diag([0.05, 0.05, 0.04])                      # V/N
>>> f = rng.normal(0.0, 20.0, (12, 3))
>>> fit = fit_calibration_matrix(f @ S.T, f)             # readings r = S f
>>> bool(np.allclose(fit.matrix, np.linalg.inv(S)))
True

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from pneubot_common.force_model import GRAVITY_WORLD, STANDARD_GRAVITY
from pneubot_driver.errors import CalibrationFitError

__all__ = ['DEFAULT_MAX_CONDITION', 'FORCE_AXES', 'TORQUE_AXES', 'MOMENT_AXES',
           'GRAVITY_WORLD', 'LoadSample', 'sensor_loads', 'MatrixFit',
           'fit_calibration_matrix', 'CrosstalkFit', 'fit_crosstalk', 'Payload',
           'PayloadFit', 'fit_payload', 'gravity_reading', 'compensate_gravity',
           'skew']

DEFAULT_MAX_CONDITION = 1e3
FORCE_AXES = ('Fx', 'Fy', 'Fz')
TORQUE_AXES = ('Tx', 'Ty', 'Tz')
MOMENT_AXES = ('Mx', 'My', 'Mz')
_MIN_TILT_RAD = 0.1


def skew(p) -> np.ndarray:
    """The cross-product matrix: ``skew(p) @ f == np.cross(p, f)``."""
    x, y, z = (float(v) for v in np.asarray(p, dtype=float).reshape(3))
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _array(name, value, unit, ndim, width=None) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if ndim == 2:
        a = np.atleast_2d(a)
    if a.ndim != ndim or (width is not None and a.shape[-1] not in np.atleast_1d(width)):
        want = f'{ndim}-D' + ('' if width is None else f' with {width} columns')
        raise CalibrationFitError(f'{name}: shape {a.shape}; allowed a {want} array ({unit})')
    if not np.all(np.isfinite(a)):
        raise CalibrationFitError(f'{name}: not finite; allowed finite values ({unit})')
    return a


def _rotation(name, value) -> np.ndarray:
    r = _array(name, value, 'rotation matrix', 2, 3)
    if r.shape != (3, 3) or not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or \
            np.linalg.det(r) < 0.0:
        raise CalibrationFitError(f'{name}: {np.round(r, 4).tolist()}; allowed a 3 x 3 '
                                  'rotation matrix (orthonormal, det +1)')
    return r


def _excitation(x: np.ndarray, names: Sequence[str], max_condition: float) -> tuple:
    """Condition number of the column-scaled ``x`` and the names it does not excite.

    Columns are taken in order; one is not excited when, scaled to unit
    norm, its part outside the span of the excited columns before it has a
    norm below ``1/sqrt(max_condition)`` (a column of zeros, or a
    combination of earlier ones).  When the condition number is above the
    bound and no column falls below that, the one with the smallest such
    part is named.
    """
    norms = np.linalg.norm(x, axis=0)
    dead = norms <= 1e-12 * max(1.0, float(np.max(norms, initial=0.0)))
    xs = x / np.where(dead, 1.0, norms)
    sv = np.linalg.svd(xs[:, ~dead], compute_uv=False) if np.any(~dead) else np.zeros(1)
    cond = math.inf if np.any(dead) or sv[-1] <= 0.0 else float(sv[0] / sv[-1])
    if cond <= max_condition:
        return cond, []
    basis, missing, parts = np.zeros((x.shape[0], 0)), [], []
    for i, name in enumerate(names):
        col = xs[:, i]
        if not dead[i] and basis.shape[1]:
            col = col - basis @ np.linalg.lstsq(basis, col, rcond=None)[0]
        part = 0.0 if dead[i] else float(np.linalg.norm(col))
        parts.append(part)
        if part < 1.0 / math.sqrt(max_condition):
            missing.append(name)
        else:
            basis = np.hstack([basis, xs[:, i:i + 1]])
    return cond, missing or [names[int(np.argmin(parts))]]


def _check_bound(max_condition) -> float:
    c = float(max_condition)
    if not (math.isfinite(c) and c > 1.0):
        raise CalibrationFitError(f'max_condition = {max_condition!r}: allowed a finite '
                                  'bound > 1 (dimensionless)')
    return c


# ---------------------------------------------------------------------- loads
@dataclass(frozen=True)
class LoadSample:
    """One calibration step: the pose, the known applied forces, where, and the reading.

    Attributes
    ----------
    reading : array_like, (N,)
        Raw reading with the load applied (V or counts), e.g. the mean of
        the samples taken at this step.
    force_n : array_like, (3,) or (k, 3)
        Known force(s) applied, N, in the world frame (a hanging mass m is
        ``(0, 0, -m g)``); give the sensor frame by leaving ``rotation`` at
        the identity.
    point_m : array_like, (3,) or (k, 3)
        Point of application of each force in the sensor frame, m.
    rotation : array_like, (3, 3)
        Orientation of the sensor frame in the world (the pose).
    """

    reading: object
    force_n: object
    point_m: object
    rotation: object = field(default_factory=lambda: np.eye(3))

    @classmethod
    def hanging(cls, mass_kg, point_m, rotation, reading):
        """A mass ``mass_kg`` (kg) hung at ``point_m`` (sensor frame, m) in pose ``rotation``."""
        return cls(reading, float(mass_kg) * GRAVITY_WORLD, point_m, rotation)

    def wrench(self) -> tuple:
        """Force (N) and moment (N·m) at the sensor origin, in the sensor frame."""
        rot = _rotation('LoadSample.rotation', self.rotation)
        f_w = _array('LoadSample.force_n', self.force_n, 'N', 2, 3)
        pts = _array('LoadSample.point_m', self.point_m, 'm', 2, 3)
        if pts.shape != f_w.shape:
            raise CalibrationFitError(f'LoadSample.point_m: {pts.shape[0]} points for '
                                      f'{f_w.shape[0]} forces; allowed one point per force (m)')
        f_s = f_w @ rot                      # rows: R^T f
        return f_s.sum(axis=0), np.cross(pts, f_s).sum(axis=0)


def sensor_loads(samples: Sequence[LoadSample]) -> tuple:
    """Stack samples into ``(forces_n (n, 3), moments_nm (n, 3), readings (n, N))``.

    Forces and moments at the sensor origin, in the sensor frame: the
    regressors of :func:`fit_crosstalk`; ``np.hstack([f, m])`` are the loads
    of a 6-axis :func:`fit_calibration_matrix`.
    """
    if len(samples) == 0:
        raise CalibrationFitError('samples: none given; allowed one LoadSample per load')
    fm = [s.wrench() for s in samples]
    readings = _array('LoadSample.reading', [np.ravel(s.reading) for s in samples],
                      'reading unit', 2)
    return np.array([a for a, _ in fm]), np.array([b for _, b in fm]), readings


# ---------------------------------------------------------------------- matrix
@dataclass(frozen=True, eq=False)
class MatrixFit:
    """Result of :func:`fit_calibration_matrix`: :math:`w = C r + b`.

    Attributes
    ----------
    matrix : numpy.ndarray, (M, N)
        C, load unit per reading unit (e.g. N/V).
    offset : numpy.ndarray, (M,)
        b, load unit (the zero reading maps to -b; a tare takes it at run time).
    condition_number : float
        Of the column-scaled, mean-removed readings (the regressor).
    load_condition_number : float
        The same for the loads: how well they span the output axes.
    rms_residual : numpy.ndarray, (M,)
        RMS of :math:`C r + b - w` per output axis (N, or N·m for torques).
    axes : tuple of str
        Output axis names (``Fx Fy Fz`` or ``Fx .. Tz``).
    """

    matrix: np.ndarray
    offset: np.ndarray
    condition_number: float
    load_condition_number: float
    rms_residual: np.ndarray
    axes: tuple

    def apply(self, reading) -> np.ndarray:
        """Load (N, N·m) for a raw reading, or for rows of readings."""
        return np.asarray(reading, dtype=float) @ self.matrix.T + self.offset


def fit_calibration_matrix(readings, loads, max_condition=DEFAULT_MAX_CONDITION) -> MatrixFit:
    r"""Least-squares calibration matrix and offset, :math:`w \approx C r + b`.

    Solves :math:`\min_{C, b} \sum_k \lVert C r_k + b - w_k \rVert^2`
    (``numpy.linalg.lstsq`` on :math:`[r_k^\top\ 1]`).

    Parameters
    ----------
    readings : array_like, (n, N)
        Raw readings: the N amplifier volts of a 3-axis sensor (N >= 3), or
        the 6 raw channels of a 6-axis sensor.
    loads : array_like, (n, 3) or (n, 6)
        Known applied loads in the sensor frame: (Fx, Fy, Fz) in N, or
        (Fx, Fy, Fz, Tx, Ty, Tz) in N and N·m (:func:`sensor_loads`).
    max_condition : float
        Bound on both condition numbers (see the module docstring).

    Returns
    -------
    MatrixFit

    Raises
    ------
    CalibrationFitError
        Shapes, too few loads (n >= N + 2), loads that do not span an output
        axis (named), or readings whose channels do not vary independently.
    """
    bound = _check_bound(max_condition)
    r = _array('readings', readings, 'reading unit', 2)
    w = _array('loads', loads, 'N or N·m', 2, (3, 6))
    n, n_ch = r.shape
    m = w.shape[1]
    axes = FORCE_AXES + (TORQUE_AXES if m == 6 else ())
    if w.shape[0] != n:
        raise CalibrationFitError(f'loads: {w.shape[0]} rows for {n} readings; allowed '
                                  'one load per reading')
    if n_ch < m:
        raise CalibrationFitError(f'readings: {n_ch} channels; allowed at least {m}, one '
                                  f'per output axis {" ".join(axes)}')
    if n < n_ch + 2:
        raise CalibrationFitError(f'loads: {n} given; allowed at least {n_ch + 2} (N + 2 '
                                  f'for {n_ch} channels and the offset)')
    load_cond, missing = _excitation(w - w.mean(axis=0), axes, bound)
    if missing:
        raise CalibrationFitError(
            f'loads do not excite {", ".join(missing)}: condition number {load_cond:.3g} of '
            f'the scaled loads, allowed up to {bound:g}; apply loads along '
            f'{" and ".join(missing)} (and their opposite)', missing, load_cond)
    channels = tuple(f'channel {i}' for i in range(n_ch))
    cond, flat = _excitation(r - r.mean(axis=0), channels, bound)
    if flat:
        raise CalibrationFitError(
            f'readings: {", ".join(flat)} {"does" if len(flat) == 1 else "do"} not vary '
            'independently of the others '
            f'(condition number {cond:.3g}, allowed up to {bound:g}); is a channel '
            'disconnected, or are two wired together?', flat, cond)
    x = np.hstack([r, np.ones((n, 1))])
    sol, *_ = np.linalg.lstsq(x, w, rcond=None)
    resid = x @ sol - w
    return MatrixFit(matrix=sol[:n_ch].T.copy(), offset=sol[n_ch].copy(),
                     condition_number=cond, load_condition_number=load_cond,
                     rms_residual=np.sqrt(np.mean(resid ** 2, axis=0)), axes=axes)


# ---------------------------------------------------------------------- cross-talk
@dataclass(frozen=True, eq=False)
class CrosstalkFit:
    """Result of :func:`fit_crosstalk`: :math:`r = A f + B m + r_0`.

    Attributes
    ----------
    force_gain : numpy.ndarray, (N, 3)
        A, reading unit per N.
    moment_gain : numpy.ndarray, (N, 3)
        B, reading unit per N·m (columns of moment axes left out of the fit
        are zero).
    offset : numpy.ndarray, (N,)
        :math:`r_0`, the reading with no load.
    condition_number : float
        Of the column-scaled, mean-removed regressor :math:`[f\\ m]`.
    rms_residual : numpy.ndarray, (N,)
        RMS reading residual per channel (reading unit).
    force_rms_residual_n : numpy.ndarray, (3,)
        RMS error per force axis (N) of the corrected force on the
        calibration loads, :math:`A^+ (r - r_0 - B m) - f`.
    """

    force_gain: np.ndarray
    moment_gain: np.ndarray
    offset: np.ndarray
    condition_number: float
    rms_residual: np.ndarray
    force_rms_residual_n: np.ndarray

    def crosstalk(self) -> np.ndarray:
        """:math:`A^+ B`: N of force reading per N·m of moment (the simulator's ``crosstalk``)."""
        return np.linalg.pinv(self.force_gain) @ self.moment_gain

    def matrix_at(self, point_m) -> np.ndarray:
        """3 x N matrix :math:`C = (A + B [p]_\\times)^+` for pushes at ``point_m`` (m).

        With it :math:`f = C (r - r_0)`: the driver's ``force.matrix`` (its tare
        removes :math:`r_0`) for a handle gripped at ``point_m``.
        """
        p = _array('point_m', point_m, 'm', 1, 3)
        return np.linalg.pinv(self.force_gain + self.moment_gain @ skew(p))

    def force(self, reading, point_m) -> np.ndarray:
        """Corrected force (N) of a push at ``point_m`` (sensor frame, m) from a reading."""
        return (np.asarray(reading, dtype=float) - self.offset) @ self.matrix_at(point_m).T

    def force_given_moment(self, reading, moment_nm) -> np.ndarray:
        """Corrected force (N) when the moment at the sensor (N·m) is known."""
        r = np.asarray(reading, dtype=float) - self.offset - \
            np.asarray(moment_nm, dtype=float) @ self.moment_gain.T
        return r @ np.linalg.pinv(self.force_gain).T


def fit_crosstalk(forces_n, moments_nm, readings, moment_axes=(0, 1, 2),
                  max_condition=DEFAULT_MAX_CONDITION) -> CrosstalkFit:
    r"""Fit the moment-coupled model :math:`r = A f + B m + r_0` of a 3-axis sensor.

    Least squares (``numpy.linalg.lstsq``) on the regressor
    :math:`[f_k^\top\ m_k^\top\ 1]`, one row per load.  A force at one point
    gives a moment that is a fixed linear function of it
    (:math:`m = [p]_\times f`), so B is determined only by loads at two or
    more points (or in poses that turn the force about the sensor).

    Parameters
    ----------
    forces_n, moments_nm : array_like, (n, 3)
        Force and moment at the sensor origin, sensor frame (:func:`sensor_loads`).
    readings : array_like, (n, N)
        Raw readings (N >= 3 channels).
    moment_axes : sequence of int
        Moment components in the model (0, 1, 2 = Mx, My, Mz); leave out one
        the loads cannot produce (e.g. Mz of a handle on the sensor's z axis).
    max_condition : float
        Bound on the regressor's condition number.

    Returns
    -------
    CrosstalkFit

    Raises
    ------
    CalibrationFitError
        Shapes, too few loads, or an axis (force or moment) the loads do not
        excite independently of the others: named, e.g. ``Mx, My, Mz`` for
        loads all at one point.

    Examples
    --------
    >>> A, B = np.eye(3), np.array([[0, 1.5, 0], [1.0, 0, 0], [0, 0, 0]])
    >>> rng = np.random.default_rng(1)
    >>> f = rng.normal(0, 20, (30, 3)); p = rng.normal(0, 0.1, (30, 3))
    >>> m = np.cross(p, f)
    >>> fit = fit_crosstalk(f, m, f @ A.T + m @ B.T)
    >>> bool(np.allclose(fit.moment_gain, B))
    True
    """
    bound = _check_bound(max_condition)
    f = _array('forces_n', forces_n, 'N', 2, 3)
    mom = _array('moments_nm', moments_nm, 'N·m', 2, 3)
    r = _array('readings', readings, 'reading unit', 2)
    sel = [int(i) for i in moment_axes]
    if len(set(sel)) != len(sel) or any(i not in (0, 1, 2) for i in sel):
        raise CalibrationFitError(f'moment_axes = {list(moment_axes)!r}: allowed distinct '
                                  'indices among 0, 1, 2 (Mx, My, Mz)')
    n = r.shape[0]
    if f.shape[0] != n or mom.shape[0] != n:
        raise CalibrationFitError(f'forces_n, moments_nm: {f.shape[0]} and {mom.shape[0]} rows '
                                  f'for {n} readings; allowed one each per reading')
    if r.shape[1] < 3:
        raise CalibrationFitError(f'readings: {r.shape[1]} channels; allowed at least 3')
    n_par = 3 + len(sel) + 1
    if n < n_par + 1:
        raise CalibrationFitError(f'readings: {n} loads; allowed at least {n_par + 1} for '
                                  f'{n_par} unknowns per channel')
    phi = np.hstack([f, mom[:, sel]])
    names = FORCE_AXES + tuple(MOMENT_AXES[i] for i in sel)
    cond, missing = _excitation(phi - phi.mean(axis=0), names, bound)
    if missing:
        moments = [a for a in missing if a.startswith('M')]
        hint = ('apply the loads at more than one point (different lever arms)'
                if moments else f'apply loads along {" and ".join(missing)}')
        raise CalibrationFitError(
            f'loads do not excite {", ".join(missing)} independently of the other axes: '
            f'condition number {cond:.3g} of the scaled regressor, allowed up to {bound:g}; '
            f'{hint}', missing, cond)
    x = np.hstack([phi, np.ones((n, 1))])
    sol, *_ = np.linalg.lstsq(x, r, rcond=None)
    a = sol[:3].T.copy()
    b = np.zeros((r.shape[1], 3))
    b[:, sel] = sol[3:3 + len(sel)].T
    r0 = sol[-1].copy()
    resid = x @ sol - r
    f_hat = (r - r0 - mom @ b.T) @ np.linalg.pinv(a).T
    return CrosstalkFit(a, b, r0, cond, np.sqrt(np.mean(resid ** 2, axis=0)),
                        np.sqrt(np.mean((f_hat - f) ** 2, axis=0)))


# ---------------------------------------------------------------------- payload
@dataclass(frozen=True, eq=False)
class Payload:
    """What hangs on the sensor (the handle) and the sensor's bias.

    Attributes
    ----------
    mass_kg : float
    mass_com_kg_m : numpy.ndarray, (3,)
        Mass times centre of mass :math:`m c`, sensor frame (zero when fitted
        from a 3-axis sensor, which cannot see it).
    force_bias_n : numpy.ndarray, (3,)
    torque_bias_nm : numpy.ndarray or None, (3,)
        None for a 3-axis sensor.
    crosstalk : numpy.ndarray or None, (3, 3)
        A 3-axis sensor's moment cross-talk X (N per N·m, :meth:`CrosstalkFit.crosstalk`) when the
        fit used it: the handle's weight then also reads :math:`X ((m c) \times R^\top g)`.
    """

    mass_kg: float
    mass_com_kg_m: np.ndarray
    force_bias_n: np.ndarray
    torque_bias_nm: Optional[np.ndarray] = None
    crosstalk: Optional[np.ndarray] = None

    @property
    def com_m(self) -> np.ndarray:
        """Centre of mass c (m, sensor frame)."""
        return self.mass_com_kg_m / self.mass_kg


def gravity_reading(payload: Payload, rotation, include_bias=True) -> np.ndarray:
    r"""The reading a payload at rest gives with the sensor in pose ``rotation``.

    .. math:: f = m R^\top g + f_b,\qquad \tau = (m c) \times (R^\top g) + \tau_b

    (3 values, or 6 when the payload has a torque bias), with g =
    :data:`GRAVITY_WORLD`; a 3-axis payload with a ``crosstalk`` X also reads
    :math:`X ((m c) \times R^\top g)`.  Subtract it from the reading before an
    admittance acts on it (:func:`compensate_gravity`).
    """
    g_s = _rotation('rotation', rotation).T @ GRAVITY_WORLD
    f = payload.mass_kg * g_s + (payload.force_bias_n if include_bias else 0.0)
    if payload.torque_bias_nm is None:
        if payload.crosstalk is not None:
            f = f + payload.crosstalk @ np.cross(payload.mass_com_kg_m, g_s)
        return f
    t = np.cross(payload.mass_com_kg_m, g_s) + (payload.torque_bias_nm if include_bias else 0.0)
    return np.concatenate([f, t])


def compensate_gravity(reading, payload: Payload, rotation) -> np.ndarray:
    """The external wrench alone: ``reading - gravity_reading(payload, rotation)``."""
    return np.asarray(reading, dtype=float) - gravity_reading(payload, rotation)


@dataclass(frozen=True, eq=False)
class PayloadFit:
    """Result of :func:`fit_payload`.

    Attributes
    ----------
    payload : Payload
    std : dict
        Standard error of each parameter (``mass_kg``, ``force_bias_n``, and
        for 6 axes ``mass_com_kg_m``, ``torque_bias_nm``), from the residual
        variance and :math:`(\\Phi^\\top\\Phi)^{-1}` of each block.
    residuals : numpy.ndarray, (n, 3) or (n, 6)
        Reading minus :func:`gravity_reading` per pose.
    rms_residual : numpy.ndarray, (3,) or (6,)
        Per axis (N, N·m).
    condition_number : float
        Largest of the blocks' column-scaled regressors.
    tilt_rad : float
        Largest angle between the gravity directions of two poses.
    """

    payload: Payload
    std: dict
    residuals: np.ndarray
    rms_residual: np.ndarray
    condition_number: float
    tilt_rad: float

    def check(self, rotations, readings) -> np.ndarray:
        """RMS residual per axis on other poses (a hold-out check of the fit)."""
        rots = [_rotation(f'rotations[{i}]', r) for i, r in enumerate(rotations)]
        res = np.asarray(readings, dtype=float) - np.array(
            [gravity_reading(self.payload, r) for r in rots])
        return np.sqrt(np.mean(res ** 2, axis=0))


def _block_fit(phi, y, names, bound, what):
    cond, missing = _excitation(phi, names, bound)
    if missing:
        raise CalibrationFitError(
            f'poses do not determine {", ".join(missing)} ({what}): condition number '
            f'{cond:.3g} of the scaled regressor, allowed up to {bound:g}; add poses that '
            'turn the sensor about another axis', missing, cond)
    sol, *_ = np.linalg.lstsq(phi, y, rcond=None)
    resid = y - phi @ sol
    dof = max(len(y) - len(sol), 1)
    cov = float(resid @ resid) / dof * np.linalg.inv(phi.T @ phi)
    return sol, np.sqrt(np.diag(cov)), cond


def fit_payload(rotations, readings, min_tilt_rad=_MIN_TILT_RAD,
                max_condition=DEFAULT_MAX_CONDITION, crosstalk=None, com_axes=(0, 1, 2)) -> PayloadFit:
    r"""Identify the handle's mass (and centre of mass) and the sensor bias from static poses.

    3 values per reading (a 3-axis sensor): 4 unknowns (m, f_b), by least squares on

    .. math:: f_k = m\,R_k^\top g + f_b ;

    6 values per reading (force and torque): also

    .. math:: \tau_k = (m c) \times (R_k^\top g) + \tau_b = -[R_k^\top g]_\times (m c) + \tau_b

    (10 unknowns: m, m c, f_b, tau_b; the force and torque equations share
    no unknown and are solved as two blocks).  A 3-axis sensor with a known
    moment cross-talk X (``crosstalk``, :meth:`CrosstalkFit.crosstalk`) also
    sees the handle's centre of mass through it,

    .. math:: f_k = m\,R_k^\top g - X [R_k^\top g]_\times (m c) + f_b ,

    with the components of m c named in ``com_axes`` among the unknowns
    (those X cannot see in these poses are refused by name: leave them out,
    they read nothing in any orientation about the same axes).  The handle
    must be at rest and touched by nothing else in each pose.

    Parameters
    ----------
    rotations : sequence of (3, 3)
        Sensor orientation in the world per pose (e.g. from the robot
        model's forward kinematics).
    readings : array_like, (n, 3) or (n, 6)
        Force (N) and torque (N·m) readings per pose (calibrated, untared).
    min_tilt_rad : float
        The gravity directions of two poses must differ by at least this
        angle (rad; default 0.1): with one orientation the mass and the force
        bias cannot be told apart.
    max_condition : float
        Bound on the blocks' condition numbers.
    crosstalk : array_like (3, 3), optional
        X, N per N·m, for 3-value readings (ignored for 6).
    com_axes : sequence of int
        With ``crosstalk``: the components of m c fitted (0, 1, 2 = x, y, z).

    Returns
    -------
    PayloadFit

    Raises
    ------
    CalibrationFitError
        Fewer than two differing orientations (and fewer than three for the
        centre of mass), a component of m c the poses do not determine
        (named ``mc_x`` ...), or shapes.
    """
    bound = _check_bound(max_condition)
    rots = [_rotation(f'rotations[{i}]', r) for i, r in enumerate(rotations)]
    y = _array('readings', readings, 'N or N·m', 2, (3, 6))
    n = len(rots)
    if y.shape[0] != n:
        raise CalibrationFitError(f'readings: {y.shape[0]} rows for {n} rotations; allowed '
                                  'one reading per pose')
    g_s = np.array([r.T @ GRAVITY_WORLD for r in rots])
    unit = g_s / STANDARD_GRAVITY
    tilt = float(np.max(np.arccos(np.clip(unit @ unit.T, -1.0, 1.0)))) if n else 0.0
    if n < 2 or tilt < float(min_tilt_rad):
        raise CalibrationFitError(
            f'rotations: {n} pose(s) whose gravity directions differ by at most '
            f'{tilt:.3g} rad; allowed at least two orientations differing by '
            f'{float(min_tilt_rad):g} rad or more (with one orientation the mass and the '
            'force bias cannot be told apart)', ('mass_kg',), math.inf)
    eye = np.eye(3)
    xt, sel = None, []
    if crosstalk is not None and y.shape[1] == 3:
        xt = _array('crosstalk', crosstalk, 'N/(N·m)', 2, 3)
        sel = [int(i) for i in com_axes]
        if xt.shape != (3, 3) or len(set(sel)) != len(sel) or any(i not in (0, 1, 2) for i in sel):
            raise CalibrationFitError(f'crosstalk {xt.shape}, com_axes = {list(com_axes)!r}: allowed a 3 x 3 '
                                      'cross-talk and distinct indices among 0, 1, 2 (x, y, z)')
    phi_f = np.vstack([np.hstack([eye, g[:, None]] + ([(-xt @ skew(g))[:, sel]] if xt is not None else []))
                       for g in g_s])
    names = ('fb_x', 'fb_y', 'fb_z', 'mass_kg') + tuple(('mc_x', 'mc_y', 'mc_z')[i] for i in sel)
    sol_f, std_f, cond = _block_fit(phi_f, y[:, :3].ravel(), names, bound,
                                    'force bias and mass' + (' and mass times centre of mass' if sel else ''))
    mass, fb = float(sol_f[3]), sol_f[:3].copy()
    std = {'mass_kg': float(std_f[3]), 'force_bias_n': std_f[:3]}
    mc, tb = np.zeros(3), None
    if sel:
        mc[sel] = sol_f[4:]
        std['mass_com_kg_m'] = np.zeros(3)
        std['mass_com_kg_m'][sel] = std_f[4:]
    if y.shape[1] == 6:
        phi_t = np.vstack([np.hstack([eye, -skew(g)]) for g in g_s])
        sol_t, std_t, cond_t = _block_fit(
            phi_t, y[:, 3:].ravel(), ('tb_x', 'tb_y', 'tb_z', 'mc_x', 'mc_y', 'mc_z'), bound,
            'torque bias and mass times centre of mass')
        tb, mc = sol_t[:3].copy(), sol_t[3:].copy()
        std.update(torque_bias_nm=std_t[:3], mass_com_kg_m=std_t[3:])
        cond = max(cond, cond_t)
    payload = Payload(mass, mc, fb, tb, xt)
    resid = y - np.array([gravity_reading(payload, r) for r in rots])
    return PayloadFit(payload, std, resid, np.sqrt(np.mean(resid ** 2, axis=0)), cond, tilt)
