"""The load procedure's fits (force_procedure.py) on synthetic readings of a known sensor and handle."""

import math

import numpy as np
import pytest

from pneubot_common.force_model import SensorLoadModel, load_force_calibration
from pneubot_driver.errors import CalibrationFitError
from pneubot_driver.force_calibration import GRAVITY_WORLD, skew
from pneubot_driver.force_procedure import ForceProcedure

# An amplifier of 0.05 V/N with coupling, moment cross-talk like the simulator's, a 0.35 kg handle.
S3 = np.array([[0.050, 0.001, -0.0008], [0.0012, 0.048, 0.0005], [-0.0006, 0.0009, 0.040]])
X = np.array([[0.0, 1.5, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
R0 = np.array([0.11, -0.05, 0.2])
MASS, COM = 0.35, np.array([0.0, 0.0, 0.05])
GRIP = np.array([0.0, 0.0, 0.08])
POINTS = [(0, 0, 0.08), (0, 0, 0.2), (0.1, 0, 0.08), (0, -0.1, 0.08)]
NOISE_V = 0.15 / math.sqrt(50) * 0.05


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def reading(rot, rng, loads=()):
    g = rot.T @ (MASS * GRAVITY_WORLD)
    f, m = g.copy(), np.cross(COM, g)
    for force, point in loads:
        fs = rot.T @ force
        f, m = f + fs, m + np.cross(point, fs)
    return S3 @ (f + X @ m) + R0 + rng.normal(0.0, NOISE_V, 3)


def procedure(rng, points=POINTS, angles=(-1.2, -0.6, 0.0, 0.6, 1.2), load_poses=2):
    proc = ForceProcedure(GRIP)
    for i, a in enumerate(angles):
        rot = rot_y(a)
        pose = proc.add_pose(rot, reading(rot, rng))
        if i < load_poses:
            for p in points:
                for d in np.vstack([np.eye(3), -np.eye(3)]):
                    force = d * 3.0 * 9.80665
                    proc.add_load(pose, force, p, reading(rot, rng, [(force, np.asarray(p, float))]))
    return proc


def test_matrix_crosstalk_and_handle_recovered_from_noisy_loads_and_poses(tmp_path):
    rng = np.random.default_rng(11)
    res = procedure(rng).fit()
    c_true = np.linalg.inv(S3)
    err_c = np.max(np.abs(res.force_matrix - c_true)) / np.max(np.abs(c_true)) * 100.0
    err_x = float(np.max(np.abs(res.crosstalk - X)))
    print(f'matrix within {err_c:.3f} % of its largest entry, |X - X_true| {err_x:.4f} N/(N.m), mass '
          f'{res.model.mass_kg:.4f} kg of {MASS}, m c {np.round(res.model.mass_com_kg_m, 4)}\n{res.summary()}')
    assert err_c < 0.5 and err_x < 0.01
    assert abs(res.model.mass_kg / MASS - 1.0) < 0.02
    # The bias trades off against m c over +-69 deg of poses (the tare takes it at run time anyway).
    np.testing.assert_allclose(res.payload_fit.payload.force_bias_n, c_true @ R0, atol=0.15)
    assert res.moment_axes_left_out == ()
    # The model in the file: a push at the grip in a new pose, handle at rest, comes back.
    path = tmp_path / 'cal.yaml'
    import yaml
    path.write_text(yaml.safe_dump(res.sections('test', date='2026-01-02T03:04:05Z')), encoding='utf-8')
    model, info = load_force_calibration(path)
    assert info.date == '2026-01-02T03:04:05Z' and len(info.sha256) == 64
    rot = rot_y(0.9)
    push = np.array([8.0, -5.0, 3.0])
    r = reading(rot, rng, [(rot @ push, GRIP)])
    np.testing.assert_allclose(model.push(res.force_matrix @ r, rot, c_true @ R0), push, atol=0.1)
    naive = res.force_matrix @ r - c_true @ R0
    assert np.max(np.abs(naive - push)) > 1.0       # uncorrected: the weight and the cross-talk


def test_loads_at_the_grip_only_leave_the_moment_out_by_name():
    """All loads on the handle's axis: Mz is not excited, and is left out, named; the fit still holds."""
    rng = np.random.default_rng(12)
    res = procedure(rng, points=[(0, 0, 0.08), (0, 0, 0.2)]).fit()
    assert res.moment_axes_left_out == ('Mz',)
    assert float(np.max(np.abs(res.crosstalk[:, :2] - X[:, :2]))) < 0.02
    assert res.sections('t')['pneubot_admittance']['ros__parameters']['force_calibration']['fit'][
        'moment_axes_left_out'] == 'Mz'


def test_degenerate_procedures_refused_with_the_reason():
    rng = np.random.default_rng(13)
    with pytest.raises(CalibrationFitError, match='loads: none given'):
        procedure(rng, load_poses=0).fit()
    # Only vertical weights in one pose: Fx and Fy never excited.
    proc = ForceProcedure(GRIP)
    pose = proc.add_pose(np.eye(3), reading(np.eye(3), rng))
    for p in POINTS:
        for m in (1.0, 2.0, 5.0):
            force = np.array([0.0, 0.0, -m * 9.80665])
            proc.add_load(pose, force, p, reading(np.eye(3), rng, [(force, np.asarray(p, float))]))
    with pytest.raises(CalibrationFitError) as err:
        proc.fit()
    assert 'Fx' in err.value.missing and 'do not excite' in str(err.value)
    # One orientation: the mass cannot be told from the bias.
    with pytest.raises(CalibrationFitError, match='at least two orientations'):
        procedure(rng, angles=(0.3, 0.3, 0.3)).fit()
    with pytest.raises(CalibrationFitError, match='pose = 4'):
        ForceProcedure(GRIP).add_load(4, [0, 0, -9.8], [0, 0, 0], [0, 0, 0])


def test_sensor_load_model_reads_the_handle_and_the_push():
    model = SensorLoadModel(X, GRIP, MASS, MASS * COM)
    rot = rot_y(0.5)
    g = rot.T @ (MASS * GRAVITY_WORLD)
    np.testing.assert_allclose(model.gravity_reading(rot), g + X @ np.cross(COM, g), atol=1e-12)
    np.testing.assert_allclose(model.unmix, np.linalg.inv(np.eye(3) + X @ skew(GRIP)), atol=1e-12)
    ident = SensorLoadModel.identity()
    np.testing.assert_allclose(ident.push([1.0, 2.0, 3.0], rot, [0.5, 0.5, 0.5]), [0.5, 1.5, 2.5])
    from pneubot_common.force_model import ForceModelError
    with pytest.raises(ForceModelError, match=r'force_calibration.payload.mass_kg = -1.0 kg: allowed'):
        SensorLoadModel(X, GRIP, -1.0)
    with pytest.raises(ForceModelError, match='force_calibration.crosstalk'):
        SensorLoadModel([1, 2], GRIP)
