"""./pneubot calibrate joints|force: a scripted person at the terminal, the module emulated."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from pneubot_driver.calibrate_cli import main
from pneubot_driver.driver_config import DriverConfig, load_params_file
from pneubot_driver.testing import IoModuleEmulator

ROOT = Path(__file__).resolve().parents[3]
COUNTS_PER_V = 32767 / 10.0


class Person:
    """Answers the prompts in order; before each answer, sets the module's inputs."""

    def __init__(self, emu, script):
        self.emu = emu
        self.script = list(script)
        self.prompts = []

    def __call__(self, prompt):
        self.prompts.append(prompt)
        answer, inputs = self.script.pop(0)
        for address, volts in inputs.items():
            self.emu.set_input_counts(address, [int(round(v * COUNTS_PER_V)) for v in volts])
        return answer


@pytest.fixture
def rig(tmp_path):
    with IoModuleEmulator() as emu:
        params = tmp_path / 'rig.yaml'
        params.write_text(yaml.safe_dump({'pneubot_driver': {'ros__parameters': {
            'modbus': {'host': emu.host, 'port': emu.port}}}}))
        yield emu, [str(ROOT / 'config' / 'driver.yaml'), str(params)], tmp_path


def run(rig_files, what, person, out, *extra):
    argv = [what, '--output', str(out), '--samples', '3']
    for f in rig_files:
        argv += ['--params-file', f]
    lines = []
    rc = main(argv + list(extra), ask=person, say=lines.append, sleep=lambda s: None)
    return rc, lines


def test_joints_fit_offset_and_gain_and_the_driver_reads_the_file_back(rig):
    emu, files, tmp = rig
    # joint2's potentiometer (register 1): 4.2 V at 0 rad, 0.6 rad/V
    v = lambda deg: [4.2 + np.radians(deg) / 0.6]   # noqa: E731
    person = Person(emu, [('0', {1: v(0)}), ('30', {1: v(30)}), ('-20', {1: v(-20)}),
                          ('', {}), ('n', {})])
    out = tmp / 'cal.yaml'
    rc, lines = run(files, 'joints', person, out, '--joints', 'joint2')
    assert rc == 0, lines
    params = load_params_file(str(out))
    assert params['calibration.joint2.offset'] == pytest.approx(4.2, abs=2e-4)
    assert params['calibration.joint2.gain'] == pytest.approx(0.6, rel=1e-3)
    assert 'calibration.joint2.table_volts' not in params
    # the written file is a valid layer over driver.yaml
    merged = {**load_params_file(files[0]), **params}
    cfg = DriverConfig.from_params(merged)
    assert cfg.joint_cal.joints[1].angle(4.2 + 0.3) == pytest.approx(0.18, abs=1e-3)


def test_force_matrix_is_recovered_from_known_loads(rig):
    emu, files, tmp = rig
    c_true = np.array([[25.0, 1.0, 0.0], [0.0, 30.0, -1.0], [0.5, 0.0, 40.0]])
    v0 = np.array([0.2, 0.1, 0.3])

    def inputs(f):
        return {3: list(np.linalg.solve(c_true, f) + v0)}

    loads = [[0, 0, -9.81], [0, -9.81, 0], [-9.81, 0, 0], [0, 0, -19.62]]
    script = [('', inputs([0, 0, 0]))]
    script += [(' '.join(map(str, f)), inputs(f)) for f in loads]
    script += [('', {})]
    out = tmp / 'cal.yaml'
    out.write_text(yaml.safe_dump({'pneubot_driver': {'ros__parameters': {
        'calibration': {'joint1': {'offset': 4.9}}}}}))
    rc, lines = run(files, 'force', Person(emu, script), out)
    assert rc == 0, lines
    params = load_params_file(str(out))
    # 16-bit quantisation of 0..10 V: about 0.3 mV per count
    np.testing.assert_allclose(np.array(params['force.matrix']).reshape(3, 3), c_true,
                               rtol=0.01, atol=0.3)
    assert params['calibration.joint1.offset'] == 4.9      # kept


def test_a_module_that_does_not_answer_is_reported(tmp_path):
    params = tmp_path / 'rig.yaml'
    params.write_text(yaml.safe_dump({'pneubot_driver': {'ros__parameters': {
        'modbus': {'host': '127.0.0.1', 'port': 1}, 'io': {'connect_timeout': 0.2}}}}))
    lines = []
    rc = main(['joints', '--params-file', str(ROOT / 'config' / 'driver.yaml'),
               '--params-file', str(params), '--output', str(tmp_path / 'x.yaml')],
              ask=lambda p: '', say=lines.append)
    assert rc == 1
    assert lines[-1].startswith('pneubot calibrate: modbus 127.0.0.1:1: did not answer')
    assert not (tmp_path / 'x.yaml').exists()


def test_force_loads_guided_procedure_fits_crosstalk_and_handle(rig):
    """--loads at the terminal: poses from the potentiometers, pushes at jig points, then 'fit'."""
    from pneubot_common.force_model import load_force_calibration
    from pneubot_description.model import RobotModel
    emu, files, tmp = rig
    params = {}
    for f in files:
        params.update(load_params_file(f))
    cfg = DriverConfig.from_params(params)
    model = RobotModel.load()
    c_true = np.array([[25.0, 1.0, 0.0], [0.0, 30.0, -1.0], [0.5, 0.0, 40.0]])      # N/V
    x_true = np.array([[0.0, 1.5, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    v0, mass, com = np.array([2.0, 2.1, 2.3]), 0.4, np.array([0.0, 0.0, 0.05])

    def inputs(q, loads=()):
        rot = model.fk_frames(q)[1].rotation
        w = rot.T @ np.array([0.0, 0.0, -mass * 9.80665])
        f, m = w.copy(), np.cross(com, w)
        for force, point in loads:
            fs = rot.T @ np.asarray(force, float)
            f, m = f + fs, m + np.cross(point, fs)
        return {0: list(cfg.joint_cal.volts(q)) + list(np.linalg.solve(c_true, f + x_true @ m) + v0)}

    poses = [(0.0, q2, q3) for q2, q3 in ((0.2, -1.9), (0.9, -1.2), (-0.3, -2.3), (1.2, -2.4))]
    script = []
    for i, q in enumerate(poses):
        script.append(('', inputs(q)))
        if i < 2:
            for point in ((0, 0, 0.08), (0, 0, 0.2), (0.1, 0, 0.08)):
                for d in np.vstack([np.eye(3), -np.eye(3)]) * 20.0:
                    script.append((f'push {d[0]} {d[1]} {d[2]} {point[0]} {point[1]} {point[2]}',
                                   inputs(q, [(d, point)])))
        script.append(('', {}))
    script.append(('fit', {}))
    out = tmp / 'force_cal.yaml'
    rc, lines = run(files, 'force', Person(emu, script), out, '--loads')
    assert rc == 0, lines
    text = '\n'.join(lines)
    assert 'condition number' in text and 'handle: mass' in text
    got = load_params_file(str(out))
    np.testing.assert_allclose(np.array(got['force.matrix']).reshape(3, 3), c_true, rtol=0.01, atol=0.3)
    cal, info = load_force_calibration(out)
    np.testing.assert_allclose(cal.crosstalk, x_true, atol=0.03)
    assert cal.mass_kg == pytest.approx(mass, rel=0.05) and len(info.sha256) == 64
