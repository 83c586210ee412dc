"""``./pneubot calibrate force --loads --sim``: the force calibration procedure run on the simulator.

The same procedure as on the robot (:class:`pneubot_driver.force_procedure.ForceProcedure`,
docs/design.md, "Force calibration"), the poses and loads applied by the simulator itself, no
terminal: the arm is put at rest in each pose of :data:`POSES` and held still; the handle's
reading is averaged with nothing on it, then with each load of the jig (:data:`JIG_POINTS`:
masses of :data:`MASSES_KG` pulling along + and - each base_link axis at each point) in the first
:data:`LOAD_POSES` poses (:meth:`pneubot_sim.plant.Plant.set_calibration_loads`). The fit is
checked against the simulator's own sensor model (:meth:`pneubot_sim.plant.Plant.sensor_model`):
per entry of A, B and of the matrix at the grip :math:`(A + B [p]_\\times)^{-1}`, in % of the
largest entry of its row, and the handle's mass in %.

config/sim.yaml's handle is weightless (the benchmark's figures are for that); this run puts a
handle of ``--handle-mass-kg`` (default 0.4 kg: the URDF's ft_sensor body) at ``handle_com_m``.

This module imports the simulator; the driver does not (``./pneubot calibrate`` routes ``--sim``
here).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from pneubot_common.force_model import STANDARD_GRAVITY

__all__ = ['POSES', 'JIG_POINTS', 'MASSES_KG', 'run', 'entry_errors', 'main']

# Joint angles (rad) of the poses: the sensor turns with joint2 + joint3 over -2.7 .. 0.3 rad.
POSES = [(0.0, q2, q3) for q2 in (-0.3, 0.5, 1.3) for q3 in (-2.4, -1.6, -1.0)]
LOAD_POSES = 3
# Points of a calibration jig (m, ft_sensor frame): the grip, an extension, four 0.1 m arms.
JIG_POINTS = [(0.0, 0.0, 0.08), (0.0, 0.0, 0.2), (0.1, 0.0, 0.08), (-0.1, 0.0, 0.08), (0.0, 0.1, 0.08),
              (0.0, -0.1, 0.08)]
MASSES_KG = (2.0, 5.0)


def _mean_reading(plant, samples):
    return np.mean([plant.sample().force_sensor for _ in range(samples)], axis=0)


def entry_errors(fitted, true):
    """Largest |fitted - true| per entry in % of the largest |entry| of its row (rows of zeros skipped)."""
    fitted, true = np.asarray(fitted, float), np.asarray(true, float)
    scale = np.max(np.abs(true), axis=1)
    rows = scale > 0
    return float(np.max(np.abs(fitted - true)[rows] / scale[rows, None]) * 100.0)


def run(overrides=None, samples=50, seed=1, handle_mass_kg=0.4, say=print, sim_config=None):
    """Run the procedure on a plant of config/sim.yaml (+ ``overrides``); returns (ProcedureResult, truth, check).

    ``check``: entry errors (%) of A, B and the grip matrix, the mass error (%), and their worst.
    """
    from pneubot_description.model import RobotModel
    from pneubot_description.paths import resource_path
    from pneubot_driver.force_procedure import ForceProcedure
    from pneubot_sim.plant import Plant, load_plant_config
    from pneubot_driver.force_calibration import skew

    cfg = load_plant_config(sim_config or resource_path('config', 'sim.yaml'),
                            {'handle_mass_kg': float(handle_mass_kg), **(overrides or {})})
    model = RobotModel.load()
    plant = Plant(cfg, model, seed=seed)
    truth = plant.sensor_model()
    proc = ForceProcedure(truth['grip_m'])
    directions = np.vstack([np.eye(3), -np.eye(3)])
    t0 = time.monotonic()
    for i, q in enumerate(POSES):
        plant.reset(q)
        plant.set_calibration_loads(None)
        rot = model.fk_frames(plant.q)[1].rotation
        pose = proc.add_pose(rot, _mean_reading(plant, samples))
        n = 0
        if i < LOAD_POSES:
            for point in JIG_POINTS:
                for d in directions:
                    for mass in MASSES_KG:
                        force = d * mass * STANDARD_GRAVITY
                        plant.set_calibration_loads([force], [point])
                        proc.add_load(pose, force, point, _mean_reading(plant, samples))
                        n += 1
            plant.set_calibration_loads(None)
        say(f'  pose {i + 1}/{len(POSES)} (joint2 {q[1]:+.2f}, joint3 {q[2]:+.2f} rad): at rest'
            + (f', {n} loads' if n else '') + f'  [{time.monotonic() - t0:.1f} s]')
    result = proc.fit()
    a_true, b_true = truth['force_gain'], truth['moment_gain']
    grip_true = np.linalg.inv(a_true + b_true @ skew(truth['grip_m']))
    xf = result.crosstalk_fit
    grip_fit = np.linalg.inv(xf.force_gain + xf.moment_gain @ skew(truth['grip_m']))
    check = {'A_pct': entry_errors(xf.force_gain, a_true),
             'B_pct': entry_errors(xf.moment_gain, b_true) if np.any(b_true) else 0.0,
             'grip_matrix_pct': entry_errors(grip_fit, grip_true),
             'mass_pct': (abs(result.model.mass_kg / truth['handle_mass_kg'] - 1.0) * 100.0
                          if truth['handle_mass_kg'] > 0 else float('nan')),
             'B_abs_max': float(np.max(np.abs(xf.moment_gain - b_true)))}
    check['worst_entry_pct'] = max(check['A_pct'], check['B_pct'], check['grip_matrix_pct'])
    return result, truth, check


def main(argv=None, say=print) -> int:
    p = argparse.ArgumentParser(prog='pneubot calibrate force --loads --sim', description=__doc__.split('\n')[0])
    p.add_argument('what', choices=('force',))
    p.add_argument('--loads', action='store_true', required=True, help='the load procedure (required)')
    p.add_argument('--sim', action='store_true', required=True, help='on the simulator (required here)')
    p.add_argument('--output', default='force_calibration.yaml',
                   help='calibration file to write (default: %(default)s)')
    p.add_argument('--samples', type=int, default=50, help='readings averaged per step (default: %(default)s)')
    p.add_argument('--seed', type=int, default=1, help='seed of the sensor noise (default: %(default)s)')
    p.add_argument('--handle-mass-kg', type=float, default=0.4, help='the handle put on the sensor, kg (default: 0.4)')
    p.add_argument('--sim-config', help='plant parameters (default: config/sim.yaml)')
    p.add_argument('--crosstalk-off', action='store_true', help='run on a sensor without cross-talk')
    args = p.parse_args(argv)
    if args.samples < 1:
        say(f'pneubot calibrate: --samples = {args.samples}: allowed 1 or more')
        return 2
    from pneubot_common.errors import ConfigError
    from pneubot_driver.errors import CalibrationFitError
    say(f'Force calibration on the simulator: {len(POSES)} poses at rest, loads in the first {LOAD_POSES}, '
        f'{args.samples} readings per step.')
    try:
        result, truth, check = run({'crosstalk_enabled': not args.crosstalk_off}, args.samples, args.seed,
                                   args.handle_mass_kg, say, args.sim_config)
    except (CalibrationFitError, ConfigError, OSError) as err:
        say(f'pneubot calibrate: {err}')
        return 1
    say(result.summary())
    say(f'against the simulator\'s model: worst entry error {check["worst_entry_pct"]:.3f} % (A '
        f'{check["A_pct"]:.3f} %, B {check["B_pct"]:.3f} %, matrix at the grip {check["grip_matrix_pct"]:.3f} %); '
        f'handle mass {result.model.mass_kg:.4f} kg of {truth["handle_mass_kg"]:g} kg ({check["mass_pct"]:.2f} %)')
    import yaml
    with open(args.output, 'w', encoding='utf-8') as f:
        f.write('# Force calibration, written by ./pneubot calibrate force --loads --sim; give it to the admittance '
                'as force_calibration_file (./pneubot up --force-calibration FILE).\n')
        yaml.safe_dump(result.sections('sim', driver=False), f, sort_keys=False, default_flow_style=None)
    say(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
