"""Sensor calibration: potentiometer volts to joint angles, force channels to newtons.

Joint angle per joint, from its potentiometer voltage :math:`v` (V),

.. math:: \\theta = k \\, (v - v_0)

with the offset :math:`v_0` (V at 0 rad) and the gain :math:`k` (rad/V), or,
when a table of (volts, rad) points is given, the piecewise-linear curve
through them (linear extrapolation past the end points), for a
potentiometer whose track is not linear.  A reading outside the valid
window ``[volts_min, volts_max]`` (a broken wire reads the 0 V or 10 V rail)
gives NaN: the safety module treats it as a failed joint-angle reading.

Force from the amplifier channels :math:`v \\in R^N` (V) through the 3 x N
calibration matrix :math:`C` (N/V, rows Fx, Fy, Fz, as force sensors are
shipped with it),

.. math:: F = C v - F_{tare}

where the tare :math:`F_{tare}` is the mean of the untared force over the
last ``tare_samples`` samples when the tare is taken (no load on the
handle, :class:`pneubot_common.tare.Tare`, which refuses a window that was
not still).  A network sensor (RDT) delivers the six wrench components
already in N and N*m; its tare is taken the same way on all six.

The two-point and least-squares fits that :mod:`pneubot_driver.calibrate_cli`
uses are here too: :func:`fit_joint` (``numpy.polyfit``) and
:func:`fit_force_matrix` (``numpy.linalg.lstsq``).  The force sensor's
calibration matrix with offset and condition check, its moment-coupled
cross-talk and the handle's payload (mass, centre of mass, bias) are fitted
in :mod:`pneubot_driver.force_calibration`, whose names are re-exported here.

No ROS here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from pneubot_common.force_model import STANDARD_GRAVITY
from pneubot_driver.errors import CalibrationFitError, DriverConfigError
from pneubot_driver.force_calibration import (CrosstalkFit, LoadSample, MatrixFit, Payload,
                                              PayloadFit, compensate_gravity, fit_calibration_matrix,
                                              fit_crosstalk, fit_payload, gravity_reading,
                                              sensor_loads)

__all__ = ['JointCalibration', 'JointCalibrations', 'ForceCalibration',
           'fit_joint', 'fit_force_matrix', 'STANDARD_GRAVITY', 'CalibrationFitError',
           'LoadSample', 'sensor_loads', 'MatrixFit', 'fit_calibration_matrix',
           'CrosstalkFit', 'fit_crosstalk', 'Payload', 'PayloadFit', 'fit_payload',
           'gravity_reading', 'compensate_gravity']



def _num(path: str, value, unit: str, lo: float, hi: float) -> float:
    ok = not isinstance(value, bool)
    try:
        x = float(value)
    except (TypeError, ValueError):
        ok = False
    if not ok or not math.isfinite(x) or not lo <= x <= hi:
        raise DriverConfigError(f'{path} = {value!r} {unit}: allowed range '
                                f'[{lo:g}, {hi:g}] {unit}')
    return x


@dataclass
class JointCalibration:
    """Potentiometer of one joint; field ``x`` is ``calibration.<joint>.x``.

    Attributes
    ----------
    joint : str
    channel : str
        Analog input channel of the potentiometer (one of ``io.inputs``).
    offset_v : float
        ``offset``: volts at 0 rad, V, [-10.5, 10.5].
    gain_rad_per_v : float
        ``gain``: rad per volt, nonzero, |gain| <= 100 rad/V.
    volts_min, volts_max : float
        Valid reading window, V; outside it the angle is NaN.
    table_volts, table_rad : list of float, optional
        ``table_volts``/``table_rad``: at least two points, volts strictly
        increasing, radians strictly monotonic; replace offset and gain.
    """

    joint: str
    channel: str
    offset_v: float = 5.0
    gain_rad_per_v: float = 0.5
    volts_min: float = 0.1
    volts_max: float = 9.9
    table_volts: Optional[list] = None
    table_rad: Optional[list] = None

    def validate(self) -> None:
        base = f'calibration.{self.joint}'
        _num(f'{base}.offset', self.offset_v, 'V', -10.5, 10.5)
        g = _num(f'{base}.gain', self.gain_rad_per_v, 'rad/V', -100.0, 100.0)
        if g == 0.0:
            raise DriverConfigError(f'{base}.gain = 0.0 rad/V: allowed a nonzero '
                                    'gain in [-100, 100] rad/V')
        lo = _num(f'{base}.volts_min', self.volts_min, 'V', -10.5, 10.5)
        hi = _num(f'{base}.volts_max', self.volts_max, 'V', -10.5, 10.5)
        if not lo < hi:
            raise DriverConfigError(f'{base}.volts_max = {hi!r} V: allowed range '
                                    f'({lo:g}, 10.5] V (above volts_min)')
        tv, tr = self.table_volts, self.table_rad
        if tv is None and tr is None:
            return
        if tv is None or tr is None:
            missing = 'table_rad' if tr is None else 'table_volts'
            raise DriverConfigError(f'{base}.{missing}: missing; allowed both '
                                    'table_volts and table_rad, or neither')
        if len(tv) != len(tr) or len(tv) < 2:
            raise DriverConfigError(
                f'{base}.table_rad = {list(tr)!r}: allowed as many points as '
                f'table_volts ({len(tv)}), at least 2')
        v = np.array([_num(f'{base}.table_volts[{i}]', x, 'V', -10.5, 10.5)
                      for i, x in enumerate(tv)])
        r = np.array([_num(f'{base}.table_rad[{i}]', x, 'rad', -10.0, 10.0)
                      for i, x in enumerate(tr)])
        if not np.all(np.diff(v) > 0):
            raise DriverConfigError(f'{base}.table_volts = {list(tv)!r} V: allowed '
                                    'strictly increasing volts')
        d = np.diff(r)
        if not (np.all(d > 0) or np.all(d < 0)):
            raise DriverConfigError(f'{base}.table_rad = {list(tr)!r} rad: allowed '
                                    'strictly monotonic angles')

    def angle(self, volts: float) -> float:
        """Joint angle, rad, for a potentiometer reading (V); NaN outside
        the valid window or for a non-finite reading."""
        v = float(volts)
        if not math.isfinite(v) or not self.volts_min <= v <= self.volts_max:
            return math.nan
        if self.table_volts is None:
            return self.gain_rad_per_v * (v - self.offset_v)
        return float(_interp_extrapolate(v, self.table_volts, self.table_rad))

    def volts(self, angle_rad: float) -> float:
        """The inverse: the reading (V) that gives ``angle_rad``."""
        if self.table_volts is None:
            return self.offset_v + float(angle_rad) / self.gain_rad_per_v
        r, v = np.asarray(self.table_rad, float), np.asarray(self.table_volts, float)
        if r[-1] < r[0]:
            r, v = r[::-1], v[::-1]
        return float(_interp_extrapolate(float(angle_rad), r, v))


def _interp_extrapolate(x: float, xp: Sequence[float], fp: Sequence[float]) -> float:
    xp = np.asarray(xp, dtype=float)
    fp = np.asarray(fp, dtype=float)
    if x < xp[0]:
        return fp[0] + (x - xp[0]) * (fp[1] - fp[0]) / (xp[1] - xp[0])
    if x > xp[-1]:
        return fp[-1] + (x - xp[-1]) * (fp[-1] - fp[-2]) / (xp[-1] - xp[-2])
    return float(np.interp(x, xp, fp))


class JointCalibrations:
    """All joints' potentiometers, reading from one input vector.

    Parameters
    ----------
    joints : sequence of JointCalibration
        In joint order.
    inputs : sequence of str
        The backend's input channels (``io.inputs``).
    """

    def __init__(self, joints: Sequence[JointCalibration], inputs: Sequence[str]) -> None:
        self.joints = list(joints)
        inputs = list(inputs)
        for cal in self.joints:
            cal.validate()
            if cal.channel not in inputs:
                raise DriverConfigError(
                    f'calibration.{cal.joint}.channel = {cal.channel!r}: allowed '
                    f'one of io.inputs {inputs}')
        used = [c.channel for c in self.joints]
        for c in set(used):
            if used.count(c) > 1:
                raise DriverConfigError(
                    f'calibration.*.channel = {c!r}: used by more than one joint; '
                    'allowed one potentiometer channel per joint')
        self._index = [inputs.index(c.channel) for c in self.joints]

    def angles(self, volts: np.ndarray) -> np.ndarray:
        """Joint angles (rad, NaN where the reading failed) from the inputs (V)."""
        return np.array([cal.angle(volts[i]) for cal, i in zip(self.joints, self._index)])

    def volts(self, angles_rad: Sequence[float]) -> np.ndarray:
        """Per joint, the potentiometer volts for ``angles_rad``."""
        return np.array([cal.volts(q) for cal, q in zip(self.joints, angles_rad)])


@dataclass
class ForceCalibration:
    """Force amplifier channels to (Fx, Fy, Fz) through a 3 x N matrix.

    Attributes
    ----------
    channels : list of str
        ``force.channels``: the N analog inputs (one of ``io.inputs`` each).
    matrix : array_like
        ``force.matrix``: 3 x N, N/V, rows Fx, Fy, Fz; given flat (row
        after row, as a ROS parameter holds it) or as 3 rows.
    """

    channels: list
    matrix: object = field(default=None)

    def __post_init__(self) -> None:
        n = len(self.channels)
        if n < 1:
            raise DriverConfigError('force.channels = []: allowed at least one '
                                    'analog input channel')
        flat = np.asarray(self.matrix, dtype=float).ravel() \
            if self.matrix is not None else np.zeros(0)
        if flat.size != 3 * n:
            raise DriverConfigError(
                f'force.matrix: {flat.size} values; allowed 3 x {n} = {3 * n} '
                f'(rows Fx, Fy, Fz; one column per channel of force.channels '
                f'{list(self.channels)}), N/V')
        if not np.all(np.isfinite(flat)) or np.any(np.abs(flat) > 1e5):
            raise DriverConfigError(f'force.matrix = {flat.tolist()!r} N/V: allowed '
                                    'finite values within [-1e5, 1e5] N/V')
        self.c = flat.reshape(3, n)

    def bind(self, inputs: Sequence[str]) -> None:
        """Locate the channels in the backend's inputs."""
        inputs = list(inputs)
        for c in self.channels:
            if c not in inputs:
                raise DriverConfigError(f'force.channels: {c!r} is not an input; '
                                        f'allowed channels of io.inputs {inputs}')
        self._index = [inputs.index(c) for c in self.channels]

    def force(self, volts: np.ndarray) -> np.ndarray:
        """Untared (Fx, Fy, Fz), N, from the backend's input vector (V)."""
        return self.c @ np.asarray(volts, dtype=float)[self._index]


def fit_joint(volts: Sequence[float], angles_rad: Sequence[float]) -> tuple:
    """Least-squares line through (volts, rad) points: ``(offset_v, gain)``.

    theta = gain (v - offset).  Needs two or more distinct voltages.
    """
    v = np.asarray(volts, dtype=float)
    q = np.asarray(angles_rad, dtype=float)
    if v.size < 2 or np.ptp(v) < 1e-6:
        raise ValueError('a joint fit needs two readings at different voltages')
    gain, intercept = np.polyfit(v, q, 1)
    if gain == 0.0:
        raise ValueError('the potentiometer did not change with the angle')
    return float(-intercept / gain), float(gain)


def fit_force_matrix(volts: np.ndarray, forces_n: np.ndarray,
                     zero_volts: Optional[np.ndarray] = None) -> np.ndarray:
    """Least-squares 3 x N matrix C with F = C (v - v0), from K loads.

    Parameters
    ----------
    volts : (K, N) array
        Channel voltages with each known load, V.
    forces_n : (K, 3) array
        The known loads (Fx, Fy, Fz), N.
    zero_volts : (N,) array, optional
        Readings with no load (subtracted first).

    Raises ValueError unless the loads span the N channels (rank N).
    """
    v = np.atleast_2d(np.asarray(volts, dtype=float))
    f = np.atleast_2d(np.asarray(forces_n, dtype=float))
    if zero_volts is not None:
        v = v - np.asarray(zero_volts, dtype=float)
    if v.shape[0] != f.shape[0] or f.shape[1] != 3:
        raise ValueError(f'{v.shape[0]} readings for {f.shape[0]} loads of 3 '
                         'components')
    # F^T = V C^T  ->  C^T = lstsq(V, F)
    ct, _res, rank, _sv = np.linalg.lstsq(v, f, rcond=None)
    if rank < v.shape[1]:
        raise ValueError(f'the loads span {rank} of {v.shape[1]} channels: apply '
                         'loads along more directions')
    return ct.T
