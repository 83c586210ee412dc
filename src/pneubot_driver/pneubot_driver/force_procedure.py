r"""The force calibration procedure's data and fits, ROS-free: ``./pneubot calibrate force --loads``.

One procedure for the robot (the terminal asks for each pose and load, :mod:`calibrate_cli`) and
for the simulator (``pneubot_bench.calibrate_sim`` applies them itself), in two parts
(docs/design.md, "Force calibration"):

1. **poses**: the handle at rest, touched by nothing, in several orientations of the sensor
   (:meth:`ForceProcedure.add_pose`: the orientation from the joint angles, and the mean reading);
2. **loads** in some of those poses: a weight hung on the handle or a jig at a known point, or a
   known push, along + and - each axis (:meth:`ForceProcedure.add_load`).

:meth:`ForceProcedure.fit` then

* subtracts from each load's reading the no-load reading of its pose, which removes the bias and
  the handle's own weight exactly (the sensor is linear), and fits the moment-coupled model
  r = A f + B m (:func:`~pneubot_driver.force_calibration.fit_crosstalk`); a moment axis the
  loads do not excite is left out and named in the result (its cross-talk taken as 0);
* gives the driver's calibration matrix :math:`A^+` (3 x N, N per reading unit: the amplifier's
  ``force.matrix``) and the cross-talk :math:`X = A^+ B` (N per N·m);
* fits the handle's mass, its mass times centre of mass (the components X sees) and the bias from
  the no-load readings in N, :math:`A^+ r_k` (:func:`~pneubot_driver.force_calibration.fit_payload`
  with the cross-talk);
* refuses, naming the reason, loads that do not span the force axes or poses that do not
  separate the mass from the bias.

No ROS here.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from pneubot_common.force_model import SensorLoadModel, force_calibration_section
from pneubot_driver.errors import CalibrationFitError
from pneubot_driver.force_calibration import (DEFAULT_MAX_CONDITION, MOMENT_AXES, CrosstalkFit, LoadSample,
                                              PayloadFit, fit_crosstalk, fit_payload, sensor_loads)

__all__ = ['ForceProcedure', 'ProcedureResult']


@dataclass(frozen=True, eq=False)
class ProcedureResult:
    """What :meth:`ForceProcedure.fit` found.

    Attributes
    ----------
    crosstalk_fit : CrosstalkFit
        r = A f + B m on the load readings less their pose's no-load reading.
    force_matrix : numpy.ndarray, (3, N)
        :math:`A^+`: the amplifier's ``force.matrix`` (N per reading unit).
    crosstalk : numpy.ndarray, (3, 3)
        :math:`X = A^+ B`, N per N·m.
    payload_fit : PayloadFit
        The handle's mass, m c and the bias, in N.
    model : SensorLoadModel
        What the admittance applies (cross-talk, grip point, payload).
    moment_axes_left_out, com_axes_left_out : tuple of str
        Moment axes the loads did not excite, and components of m c the poses and X did not see.
    n_poses, n_loads : int
    """

    crosstalk_fit: CrosstalkFit
    force_matrix: np.ndarray
    crosstalk: np.ndarray
    payload_fit: PayloadFit
    model: SensorLoadModel
    moment_axes_left_out: tuple
    com_axes_left_out: tuple
    n_poses: int
    n_loads: int

    def summary(self) -> str:
        """The numbers a person checks, several lines."""
        cf, pf = self.crosstalk_fit, self.payload_fit
        p = pf.payload
        lines = [
            f'{self.n_loads} loads in {self.n_poses} poses',
            'calibration matrix A^+ (N per reading unit, rows Fx Fy Fz):\n'
            + np.array2string(self.force_matrix, precision=5),
            f'cross-talk X = A^+ B (N per N·m, columns Mx My Mz):\n{np.array2string(self.crosstalk, precision=4)}',
            f'  condition number {cf.condition_number:.3g}; RMS residual per force axis '
            f'{np.array2string(cf.force_rms_residual_n, precision=4)} N'
            + (f'; left out (not excited): {", ".join(self.moment_axes_left_out)}'
               if self.moment_axes_left_out else ''),
            f'handle: mass {p.mass_kg:.4f} kg (std {pf.std["mass_kg"]:.4f}), m c '
            f'{np.array2string(p.mass_com_kg_m, precision=5)} kg·m, bias '
            f'{np.array2string(p.force_bias_n, precision=3)} N',
            f'  condition number {pf.condition_number:.3g}; RMS residual per axis '
            f'{np.array2string(pf.rms_residual, precision=4)} N; tilt {np.degrees(pf.tilt_rad):.0f} deg'
            + (f'; not seen: {", ".join(self.com_axes_left_out)}' if self.com_axes_left_out else ''),
        ]
        return '\n'.join(lines)

    def sections(self, source: str, date: Optional[str] = None, driver: bool = True) -> dict:
        """The calibration file: the admittance's ``force_calibration`` and (``driver``) the driver's
        ``force.matrix``."""
        cf, pf = self.crosstalk_fit, self.payload_fit
        extra = {'source': source, 'fit': {
            'loads': self.n_loads, 'poses': self.n_poses,
            'force_matrix': [round(float(v), 9) for v in self.force_matrix.ravel()],
            'crosstalk_condition_number': round(float(cf.condition_number), 4),
            'crosstalk_rms_residual_n': [round(float(v), 6) for v in cf.force_rms_residual_n],
            'moment_axes_left_out': ', '.join(self.moment_axes_left_out) or 'none',
            'payload_condition_number': round(float(pf.condition_number), 4),
            'payload_rms_residual_n': [round(float(v), 6) for v in pf.rms_residual],
            'mass_std_kg': round(float(pf.std['mass_kg']), 6),
            'bias_n': [round(float(v), 6) for v in pf.payload.force_bias_n],
            'com_axes_left_out': ', '.join(self.com_axes_left_out) or 'none'}}
        out = force_calibration_section(self.model, date, extra)
        if driver:
            out['pneubot_driver'] = {'ros__parameters': {'force': {
                'matrix': [round(float(v), 9) for v in self.force_matrix.ravel()]}}}
        return out


@dataclass
class ForceProcedure:
    """Poses and loads as they are taken, then :meth:`fit` (module docstring).

    Parameters
    ----------
    grip_m : (3,) m
        Where the patient pushes, sensor frame (the handle's grip).
    max_condition : float
        Bound on the fits' condition numbers.
    """

    grip_m: object
    max_condition: float = DEFAULT_MAX_CONDITION
    rotations: list = field(default_factory=list)
    no_load: list = field(default_factory=list)
    loads: list = field(default_factory=list)     # (pose index, LoadSample of the differential reading)

    def add_pose(self, rotation, reading) -> int:
        """A pose: sensor orientation (3 x 3, base_link) and the mean reading at rest; its index."""
        r = np.asarray(rotation, dtype=float)
        LoadSample(np.zeros(1), np.zeros(3), np.zeros(3), r).wrench()       # checks the rotation
        self.rotations.append(r)
        self.no_load.append(np.asarray(reading, dtype=float).ravel())
        return len(self.rotations) - 1

    def add_load(self, pose: int, force_n, point_m, reading) -> None:
        """A known force (N, base_link; a weight m is (0, 0, -m g)) at ``point_m`` (m, sensor frame),
        applied in pose ``pose``, and the mean reading with it."""
        if not 0 <= int(pose) < len(self.rotations):
            raise CalibrationFitError(f'pose = {pose!r}: allowed the index of a pose taken (0 to '
                                      f'{len(self.rotations) - 1}); take the pose at rest first')
        diff = np.asarray(reading, dtype=float).ravel() - self.no_load[pose]
        sample = LoadSample(diff, force_n, point_m, self.rotations[pose])
        sample.wrench()
        self.loads.append((int(pose), sample))

    def fit(self) -> ProcedureResult:
        """The fits of the module docstring; CalibrationFitError naming what the data do not determine."""
        if len(self.loads) == 0:
            raise CalibrationFitError('loads: none given; allowed loads along + and - each axis, at two or more '
                                      'points, in one or more poses')
        f, m, r = sensor_loads([s for _, s in self.loads])
        axes = [0, 1, 2]
        while True:
            try:
                xfit = fit_crosstalk(f, m, r, moment_axes=axes, max_condition=self.max_condition)
                break
            except CalibrationFitError as err:
                drop = [MOMENT_AXES.index(a) for a in err.missing if a in MOMENT_AXES]
                if not drop or any(a not in MOMENT_AXES for a in err.missing):
                    raise
                axes = [a for a in axes if a not in drop]
        a_pinv = np.linalg.pinv(xfit.force_gain)
        x = xfit.crosstalk()
        y = np.array(self.no_load) @ a_pinv.T
        com = [0, 1, 2]
        while True:
            try:
                pfit = fit_payload(self.rotations, y, max_condition=self.max_condition, crosstalk=x,
                                   com_axes=com)
                break
            except CalibrationFitError as err:
                names = ('mc_x', 'mc_y', 'mc_z')
                drop = [names.index(a) for a in err.missing if a in names]
                if not drop or any(a not in names for a in err.missing):
                    raise
                com = [c for c in com if c not in drop]
        p = pfit.payload
        model = SensorLoadModel(x, np.asarray(self.grip_m, dtype=float), max(p.mass_kg, 0.0), p.mass_com_kg_m)
        return ProcedureResult(xfit, a_pinv, x, pfit, model,
                               tuple(MOMENT_AXES[i] for i in range(3) if i not in axes),
                               tuple(('mc_x', 'mc_y', 'mc_z')[i] for i in range(3) if i not in com),
                               len(self.rotations), len(self.loads))
