r"""The force sensor's calibration in use: moment cross-talk and the handle's weight. ROS-free.

What ``./pneubot calibrate force --loads`` identifies (docs/design.md, "Force calibration") and the
admittance applies to each wrench before its tare and its rotation into the task frame. A
three-axis sensor whose channels are in N (the driver's ``force.matrix`` applied, or the
simulator) still reads part of the moment at its origin as force,

.. math:: r = f + X m + b

with f and m the force and moment at the sensor origin in the ``ft_sensor`` frame, X the
cross-talk (N of reading per N·m, 3 x 3, columns Mx My Mz) and b the bias. Two loads act there:

* the patient's push f_p at the grip point p (m, sensor frame): m = p x f_p, so it reads
  :math:`(I + X [p]_\times) f_p`;
* the handle's own weight, a mass m_h (kg) whose mass times centre of mass is m_h c (kg·m), with
  :math:`g_s = R^\top g` gravity in the sensor frame (R: the sensor's orientation in base_link,
  g = (0, 0, -9.80665) m/s^2): it reads :math:`w(R) = m_h g_s + X ((m_h c) \times g_s)`
  (:meth:`SensorLoadModel.gravity_reading`), which changes as the handle turns.

So the push is

.. math:: f_p = (I + X [p]_\times)^{-1} (r - w(R) - b)

(:meth:`SensorLoadModel.push`); the tare takes b as the mean of r - w(R) over a still window, the
same in every pose. With X = 0 and m_h = 0 (:meth:`SensorLoadModel.identity`) the push is r - b,
the rule of a sensor without a calibration.

The calibration file (YAML, written by ``./pneubot calibrate force --loads``) holds the model under
``pneubot_admittance: ros__parameters: force_calibration:`` (a valid ROS parameter file, and the
driver's ``force.matrix`` under ``pneubot_driver`` for an amplifier), with the date it was made;
:func:`load_force_calibration` reads it and gives the file, date and SHA-256 for ``session.yaml``.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from pneubot_common.errors import ConfigError

__all__ = ['STANDARD_GRAVITY', 'GRAVITY_WORLD', 'ForceModelError', 'SensorLoadModel', 'CalibrationInUse',
           'load_force_calibration', 'force_calibration_section', 'SECTION']

# The one value of g of the force side (the driver's calibration, the simulator's handle and loads,
# the bench). The arm's dynamics (pinocchio's model: the simulator, the servo's gravity
# compensation, the safety module's hold voltage) use pinocchio's default, 9.81: the shipped
# servo models were identified on that simulator (docs/faults.md, "Found and left").
STANDARD_GRAVITY = 9.80665                                   # m/s^2
GRAVITY_WORLD = np.array([0.0, 0.0, -STANDARD_GRAVITY])     # m/s^2 in base_link (z up)
GRAVITY_WORLD.setflags(write=False)                          # shared by every importer: read-only
SECTION = 'force_calibration'
_NODE = 'pneubot_admittance'


class ForceModelError(ConfigError):
    """A calibration file or value that cannot be used (the message names the field and what is allowed)."""


def _skew(p):
    x, y, z = (float(v) for v in p)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _values(name, value, shape, lo, hi, unit):
    try:
        a = np.asarray(value, dtype=float).reshape(shape)
    except (TypeError, ValueError):
        raise ForceModelError(f'{name} = {value!r}: allowed {int(np.prod(shape))} numbers ({unit})') from None
    if not np.all(np.isfinite(a)) or np.any(a < lo) or np.any(a > hi):
        raise ForceModelError(f'{name} = {np.round(a, 6).tolist()!r} {unit}: allowed finite values in '
                              f'[{lo:g}, {hi:g}] {unit}')
    return a


@dataclass(frozen=True, eq=False)
class SensorLoadModel:
    """Cross-talk X, grip point p and the handle's mass m_h and m_h c (module docstring).

    Attributes
    ----------
    crosstalk : numpy.ndarray, (3, 3)
        X, N of reading per N·m of moment at the sensor origin; ``force_calibration.crosstalk``,
        9 values row after row, each in [-50, 50].
    grip_m : numpy.ndarray, (3,)
        p, where the patient pushes, m, sensor frame; ``force_calibration.grip_m``, each in [-0.5, 0.5].
    mass_kg : float
        m_h, kg, [0, 10]; ``force_calibration.payload.mass_kg``.
    mass_com_kg_m : numpy.ndarray, (3,)
        m_h c, kg·m, each in [-5, 5]; ``force_calibration.payload.mass_com_kg_m``.
    """

    crosstalk: np.ndarray
    grip_m: np.ndarray
    mass_kg: float = 0.0
    mass_com_kg_m: np.ndarray = None

    def __post_init__(self):
        x = _values(f'{SECTION}.crosstalk', self.crosstalk, (3, 3), -50.0, 50.0, 'N/(N·m)')
        p = _values(f'{SECTION}.grip_m', self.grip_m, (3,), -0.5, 0.5, 'm')
        m = float(_values(f'{SECTION}.payload.mass_kg', self.mass_kg, (), 0.0, 10.0, 'kg'))
        mc = _values(f'{SECTION}.payload.mass_com_kg_m',
                     np.zeros(3) if self.mass_com_kg_m is None else self.mass_com_kg_m, (3,), -5.0, 5.0, 'kg·m')
        grip = np.eye(3) + x @ _skew(p)
        if abs(np.linalg.det(grip)) < 1e-6:
            raise ForceModelError(f'{SECTION}.crosstalk with grip_m {p.tolist()}: I + X [p]x is singular; '
                                  'allowed a cross-talk that leaves a push at the grip readable')
        object.__setattr__(self, 'crosstalk', x)
        object.__setattr__(self, 'grip_m', p)
        object.__setattr__(self, 'mass_kg', m)
        object.__setattr__(self, 'mass_com_kg_m', mc)
        object.__setattr__(self, '_unmix', np.linalg.inv(grip))

    @classmethod
    def identity(cls):
        """No cross-talk, no handle weight: the push is the reading less the bias."""
        return cls(np.zeros((3, 3)), np.zeros(3))

    @property
    def unmix(self) -> np.ndarray:
        """:math:`(I + X [p]_\\times)^{-1}`: the reading of a push at the grip back to the push."""
        return self._unmix.copy()

    def gravity_reading(self, rotation) -> np.ndarray:
        """w(R), N: what the handle at rest adds to the reading with the sensor at orientation ``rotation``."""
        g_s = np.asarray(rotation, dtype=float).T @ GRAVITY_WORLD
        return self.mass_kg * g_s + self.crosstalk @ np.cross(self.mass_com_kg_m, g_s)

    def push(self, reading, rotation, bias=None) -> np.ndarray:
        """The patient's push f_p (N, sensor frame) from a reading, the orientation and the bias."""
        r = np.asarray(reading, dtype=float) - self.gravity_reading(rotation)
        if bias is not None:
            r = r - np.asarray(bias, dtype=float)
        return self._unmix @ r

    def to_dict(self) -> dict:
        """The ``force_calibration`` fields of the file (lists of floats)."""
        return {'crosstalk': [round(float(v), 9) for v in self.crosstalk.ravel()],
                'grip_m': [round(float(v), 9) for v in self.grip_m],
                'payload': {'mass_kg': round(self.mass_kg, 9),
                            'mass_com_kg_m': [round(float(v), 9) for v in self.mass_com_kg_m]}}

    @classmethod
    def from_dict(cls, d) -> 'SensorLoadModel':
        if not isinstance(d, dict):
            raise ForceModelError(f'{SECTION} = {d!r}: allowed a mapping with crosstalk, grip_m, payload')
        missing = [k for k in ('crosstalk', 'grip_m', 'payload') if k not in d]
        if missing:
            raise ForceModelError(f'{SECTION}.{missing[0]}: missing; allowed a file written by '
                                  './pneubot calibrate force --loads')
        payload = d['payload'] if isinstance(d['payload'], dict) else {}
        return cls(d['crosstalk'], d['grip_m'], payload.get('mass_kg', math.nan),
                   payload.get('mass_com_kg_m', [0.0, 0.0, 0.0]))


@dataclass(frozen=True)
class CalibrationInUse:
    """Which calibration a session ran with: ``file`` (absolute path), ``date`` (as written in it,
    ISO 8601) and ``sha256`` (of the file's bytes); the session.yaml entry ``force_calibration``."""

    file: str
    date: str
    sha256: str

    def to_dict(self) -> dict:
        return {'file': self.file, 'date': self.date, 'sha256': self.sha256}


def force_calibration_section(model: SensorLoadModel, date=None, extra=None) -> dict:
    """The file's admittance section for ``model`` (``date``: ISO 8601, default now, UTC)."""
    when = date or _dt.datetime.now(_dt.timezone.utc).strftime('%Y-%m-%dT%H:%M:%SZ')
    body = {'date': when, **model.to_dict(), **(extra or {})}
    return {_NODE: {'ros__parameters': {SECTION: body}}}


def load_force_calibration(path) -> tuple:
    """``(SensorLoadModel, CalibrationInUse)`` from a calibration file; ForceModelError naming what is wrong."""
    p = Path(path)
    try:
        raw = p.read_bytes()
        data = yaml.safe_load(raw.decode('utf-8')) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
        raise ForceModelError(f'force_calibration_file = {str(path)!r}: cannot be read ({err}); allowed a '
                              'file written by ./pneubot calibrate force --loads') from None
    body = ((data.get(_NODE) or {}).get('ros__parameters') or {}).get(SECTION) if isinstance(data, dict) else None
    if body is None:
        raise ForceModelError(f'force_calibration_file = {str(path)!r}: no {_NODE}.ros__parameters.{SECTION} '
                              'section; allowed a file written by ./pneubot calibrate force --loads')
    model = SensorLoadModel.from_dict(body)
    return model, CalibrationInUse(str(p.resolve()), str(body.get('date', 'unknown')),
                                   hashlib.sha256(raw).hexdigest())
