"""``./pneubot calibrate joints|force``: walk a person through calibrating the sensors.

Reads the analog inputs straight from the I/O module named in the driver's
parameter files (the driver must not be running; this tool never writes an
output), asks at the terminal for the known angle or load of each step,
averages the readings, fits the calibration and writes it as a ROS
parameter file for ``pneubot_driver``, to pass after ``config/driver.yaml``::

    ./pneubot calibrate joints --output config/calibration.yaml
    python scripts/run_driver.py --ros-args --params-file config/calibration.yaml

* ``joints``: per joint, two or more known angles (degrees, from a jig or an
  inclinometer); least-squares offset and gain
  (:func:`~pneubot_driver.calibration.fit_joint`), and with three or more
  points optionally the table of the points themselves.
* ``force``: the readings with no load, then known loads (Fx Fy Fz in N, in
  the ``ft_sensor`` frame, e.g. a hanging 1 kg is ``0 0 -9.81`` when z points
  up); the least-squares 3 x N matrix
  (:func:`~pneubot_driver.calibration.fit_force_matrix`).  The zero offset
  is not stored: the driver's tare (``/ft_sensor/tare``) takes it at run time.
* ``force --loads``: the guided procedure of
  :mod:`pneubot_driver.force_procedure` (docs/design.md, "Force calibration"):
  the handle at rest in several poses (the orientation from the potentiometers
  and the robot model), and in some of them known loads at known points (a
  weight hung on the handle or a jig, or a known push); the calibration matrix
  with its condition number and residual per axis, the moment cross-talk, the
  handle's mass and the bias, or a refusal naming what the loads do not
  determine. The file holds the driver's ``force.matrix`` and the admittance's
  ``force_calibration`` (its ``force_calibration_file``). On the simulator:
  ``--sim`` (``./pneubot calibrate`` runs ``pneubot_bench.calibrate_sim``, so
  this module never imports the simulator).

An existing output file is updated, other entries kept.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from typing import Callable, Optional

import numpy as np
import yaml

from pneubot_driver.backend import BackendError
from pneubot_driver.calibration import fit_force_matrix, fit_joint
from pneubot_driver.driver_config import NODE_NAME, DriverConfig, load_params_file
from pneubot_common.errors import ConfigError
from pneubot_common.force_model import STANDARD_GRAVITY
from pneubot_driver.errors import DriverConfigError

__all__ = ['main', 'Session']


class Session:
    """One calibration at the terminal.

    Parameters
    ----------
    config : DriverConfig
    backend : AnalogBackend
        Opened by :meth:`run`; only read.
    ask : callable
        ``ask(prompt) -> str`` (``input``).
    say : callable
        ``say(text)`` (``print``).
    samples : int
        Readings averaged per step (at ``1 / rate_hz`` intervals).
    """

    def __init__(self, config: DriverConfig, backend, ask: Callable[[str], str] = input,
                 say: Callable[[str], None] = print, samples: int = 50,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.config = config
        self.backend = backend
        self.ask = ask
        self.say = say
        self.samples = samples
        self.sleep = sleep

    def average(self) -> np.ndarray:
        """Mean input volts over :attr:`samples` readings, and their spread."""
        rows = []
        for _ in range(self.samples):
            rows.append(self.backend.read().volts)
            self.sleep(self.config.period_s)
        rows = np.array(rows)
        return rows.mean(axis=0), rows.std(axis=0)

    def joints(self, names) -> dict:
        cfg = self.config
        out = {}
        self.say('Joint calibration. Make the arm safe to move by hand (air off or '
                 'valves vented); this tool drives no valve.')
        for name in names:
            cal = next(c for c in cfg.joint_cal.joints if c.joint == name)
            k = cfg.inputs.index(cal.channel)
            volts, angles = [], []
            self.say(f'\n{name} (potentiometer {cal.channel}): move it to a known '
                     'angle, hold it there, and type the angle in degrees; an empty '
                     'line when you have given two or more.')
            while True:
                answer = self.ask(f'{name} angle [deg] > ').strip()
                if not answer:
                    if len(set(np.round(volts, 3))) >= 2:
                        break
                    self.say('  need two or more angles at different readings')
                    continue
                try:
                    deg = float(answer)
                except ValueError:
                    self.say(f'  {answer!r} is not a number of degrees')
                    continue
                mean, spread = self.average()
                volts.append(float(mean[k]))
                angles.append(math.radians(deg))
                self.say(f'  {deg:g} deg: {mean[k]:.4f} V (spread {spread[k] * 1e3:.2f} mV)')
            offset, gain = fit_joint(volts, angles)
            resid = np.degrees(np.array(angles) - gain * (np.array(volts) - offset))
            entry = {'offset': round(offset, 6), 'gain': round(gain, 6)}
            self.say(f'  {name}: offset {offset:.4f} V, gain {gain:.5f} rad/V; '
                     f'largest residual {np.max(np.abs(resid)):.2f} deg')
            if len(volts) >= 3:
                yes = self.ask('  also store the points as a table (non-linear '
                               'track)? [y/N] > ').strip().lower()
                if yes.startswith('y'):
                    order = np.argsort(volts)
                    entry['table_volts'] = [round(float(volts[i]), 6) for i in order]
                    entry['table_rad'] = [round(float(angles[i]), 6) for i in order]
            out[name] = entry
        return {'calibration': out}

    def force(self) -> dict:
        cfg = self.config
        if cfg.force is None:
            raise DriverConfigError("force.source = 'rdt': the Net F/T is calibrated by "
                                    'its maker; set rdt.counts_per_force and '
                                    'rdt.counts_per_torque from its configuration page')
        idx = [cfg.inputs.index(c) for c in cfg.force.channels]
        n = len(idx)
        self.say(f'Force calibration of channels {cfg.force.channels}.')
        self.ask('Remove every load from the handle, then press Enter > ')
        zero, spread = self.average()
        zero = zero[idx]
        self.say(f'  no load: {np.array2string(zero, precision=4)} V')
        volts, loads = [], []
        self.say(f'Apply known loads, one at a time: type Fx Fy Fz in N in the '
                 f'ft_sensor frame (a hanging 1 kg with z up: 0 0 -9.81); at least '
                 f'{n} along different directions; an empty line to finish.')
        while True:
            answer = self.ask('load Fx Fy Fz [N] > ').strip()
            if not answer:
                if len(loads) >= n:
                    try:
                        matrix = fit_force_matrix(volts, loads, zero)
                        break
                    except ValueError as exc:
                        self.say(f'  {exc}')
                        continue
                self.say(f'  need {n} or more loads')
                continue
            try:
                f = [float(x) for x in answer.replace(',', ' ').split()]
                if len(f) != 3:
                    raise ValueError
            except ValueError:
                self.say(f'  {answer!r}: type three numbers, Fx Fy Fz in N')
                continue
            mean, _ = self.average()
            volts.append(mean[idx])
            loads.append(f)
            self.say(f'  {f}: {np.array2string(mean[idx], precision=4)} V')
        pred = (matrix @ (np.array(volts) - zero).T).T
        err = np.max(np.linalg.norm(pred - np.array(loads), axis=1))
        self.say(f'  matrix (N/V, rows Fx, Fy, Fz):\n{np.array2string(matrix, precision=4)}'
                 f'\n  largest error on the loads {err:.3f} N')
        return {'force': {'matrix': [round(float(x), 6) for x in matrix.ravel()]}}

    def force_loads(self, grip_m) -> dict:
        """The guided load procedure; the calibration file's sections (module docstring)."""
        from pneubot_description.model import RobotModel
        from pneubot_driver.errors import CalibrationFitError
        from pneubot_driver.force_procedure import ForceProcedure
        cfg = self.config
        if cfg.force is None:
            raise DriverConfigError("force.source = 'rdt': the load procedure reads the amplifier channels; "
                                    'a Net F/T is calibrated by its maker')
        model = RobotModel.load()
        idx = [cfg.inputs.index(c) for c in cfg.force.channels]
        proc = ForceProcedure(grip_m)
        self.say('Force calibration with loads. For each pose: move the arm there (air off or valves '
                 'vented), let the handle hang free, press Enter. Then, in the first poses, hang known '
                 'weights or apply known pushes: "MASS_KG X Y Z" (a weight at point x y z, m, in the '
                 'ft_sensor frame) or "push FX FY FZ X Y Z" (N in base_link, at the point); an empty line '
                 'for the next pose. Loads along + and - each axis, at two or more points; poses over as '
                 'wide a range of angles as the arm allows. "fit" when done.')
        while True:
            answer = self.ask(f'pose {len(proc.rotations) + 1}: Enter at rest, or "fit" > ').strip().lower()
            if answer == 'fit':
                try:
                    result = proc.fit()
                    break
                except CalibrationFitError as exc:
                    self.say(f'  {exc}')
                    continue
            mean, _ = self.average()
            q = cfg.joint_cal.angles(mean)
            if not np.all(np.isfinite(q)):
                self.say(f'  a joint angle did not read ({np.round(q, 3).tolist()} rad): check the potentiometers')
                continue
            rot = model.fk_frames(q)[1].rotation
            pose = proc.add_pose(rot, mean[idx])
            self.say(f'  pose {pose + 1}: joints {np.round(np.degrees(q), 1).tolist()} deg, at rest '
                     f'{np.array2string(mean[idx], precision=4)}')
            while True:
                answer = self.ask(f'  load in pose {pose + 1} ({len(proc.loads)} so far) > ').strip()
                if not answer:
                    break
                words = answer.replace(',', ' ').split()
                try:
                    if words[0].lower() == 'push' and len(words) == 7:
                        force, point = [float(x) for x in words[1:4]], [float(x) for x in words[4:7]]
                    elif len(words) == 4:
                        force = [0.0, 0.0, -float(words[0]) * STANDARD_GRAVITY]
                        point = [float(x) for x in words[1:4]]
                    else:
                        raise ValueError
                except ValueError:
                    self.say(f'  {answer!r}: type MASS_KG X Y Z, or push FX FY FZ X Y Z')
                    continue
                mean, _ = self.average()
                proc.add_load(pose, force, point, mean[idx])
                self.say(f'  {force} N at {point} m: {np.array2string(mean[idx] - proc.no_load[pose], precision=4)}'
                         ' above the pose at rest')
        self.say(result.summary())
        return result.sections('hardware')

    def run(self, what: str, joint_names=None, loads=False, grip_m=(0.0, 0.0, 0.08)) -> dict:
        self.backend.open(self.config.connect_timeout_s)
        try:
            if what == 'joints':
                return self.joints(joint_names or self.config.joints)
            if loads:
                return self.force_loads(grip_m)
            return self.force()
        finally:
            self.backend.close()


def _merge(tree: dict, new: dict) -> dict:
    for key, value in new.items():
        if isinstance(value, dict) and isinstance(tree.get(key), dict):
            _merge(tree[key], value)
        else:
            tree[key] = value
    return tree


def write_params(path: str, section: dict) -> None:
    """Update (or create) a ROS parameter file for the driver with ``section``."""
    data = {}
    if os.path.isfile(path):
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f) or {}
    params = data.setdefault(NODE_NAME, {}).setdefault('ros__parameters', {})
    _merge(params, section)
    with open(path, 'w', encoding='utf-8') as f:
        f.write(f'# {NODE_NAME} calibration, written by ./pneubot calibrate on '
                f'{time.strftime("%Y-%m-%d %H:%M")}; pass it after config/driver.yaml.\n')
        yaml.safe_dump(data, f, sort_keys=False, default_flow_style=None)


def write_tree(path: str, tree: dict) -> None:
    """Update (or create) a parameter file with whole node sections (the load procedure's)."""
    data = {}
    if os.path.isfile(path):
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f) or {}
    _merge(data, tree)
    with open(path, 'w', encoding='utf-8') as f:
        f.write(f'# Force calibration, written by ./pneubot calibrate force --loads on '
                f'{time.strftime("%Y-%m-%d %H:%M")}: {NODE_NAME} after config/driver.yaml, and to the '
                'admittance as force_calibration_file.\n')
        yaml.safe_dump(data, f, sort_keys=False, default_flow_style=None)


def _default_params() -> str:
    from pneubot_description.paths import resource_path
    return resource_path('config', 'driver.yaml')


def _backend(cfg: DriverConfig):
    if cfg.backend == 'modbus':
        from pneubot_driver.modbus_backend import ModbusBackend
        return ModbusBackend(cfg.modbus, cfg.inputs, cfg.outputs)
    from pneubot_driver.loopback_backend import LoopbackBackend, Recording
    return LoopbackBackend(Recording.load(cfg.loopback_file, cfg.inputs), cfg.outputs,
                           loop=cfg.loopback_loop, name=cfg.loopback_file)


def main(argv=None, ask: Callable[[str], str] = input,
         say: Callable[[str], None] = print,
         sleep: Optional[Callable[[float], None]] = None) -> int:
    p = argparse.ArgumentParser(prog='pneubot calibrate', description=__doc__.split('\n')[0])
    p.add_argument('what', choices=('joints', 'force'))
    p.add_argument('--params-file', action='append', default=[],
                   help='driver parameter file(s), later ones override (default: '
                        'config/driver.yaml)')
    p.add_argument('--output', default='calibration.yaml',
                   help='parameter file to write or update (default: %(default)s)')
    p.add_argument('--joints', help='comma-separated joints (default: all)')
    p.add_argument('--samples', type=int, default=50,
                   help='readings averaged per step (default: %(default)s)')
    p.add_argument('--loads', action='store_true',
                   help='force: the guided procedure with known loads in several poses (cross-talk, '
                        'handle payload); with --sim on the simulator')
    p.add_argument('--grip-m', default='0,0,0.08',
                   help='--loads: where the patient pushes, x,y,z m in the ft_sensor frame (default: %(default)s)')
    args = p.parse_args(argv)
    try:
        params = {}
        for path in args.params_file or [_default_params()]:
            params.update(load_params_file(path))
        cfg = DriverConfig.from_params(params)
        names = args.joints.split(',') if args.joints else None
        if names:
            unknown = [n for n in names if n not in cfg.joints]
            if unknown:
                raise DriverConfigError(f'--joints: {unknown[0]!r} is not one of '
                                        f'{cfg.joints}')
        try:
            grip = [float(x) for x in args.grip_m.split(',')]
            if len(grip) != 3 or not all(math.isfinite(x) and abs(x) <= 0.5 for x in grip):
                raise ValueError
        except ValueError:
            raise DriverConfigError(f'--grip-m = {args.grip_m!r}: allowed x,y,z in m, each in [-0.5, 0.5]') from None
        session = Session(cfg, _backend(cfg), ask=ask, say=say,
                          samples=max(1, args.samples), sleep=sleep or time.sleep)
        section = session.run(args.what, names, loads=args.loads, grip_m=grip)
    except (ConfigError, BackendError, OSError) as exc:
        say(f'pneubot calibrate: {exc}')
        return 1
    except (KeyboardInterrupt, EOFError):
        say('\npneubot calibrate: stopped; nothing written')
        return 130
    if args.loads and args.what == 'force':
        write_tree(args.output, section)
    else:
        write_params(args.output, section)
    say(f'\nwrote {args.output}; use it with: python scripts/run_driver.py --ros-args '
        f'--params-file {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
