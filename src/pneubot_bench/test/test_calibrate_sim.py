"""./pneubot calibrate force --loads --sim: the procedure recovers the simulator's own sensor model."""

import numpy as np
import pytest

from pneubot_bench import calibrate_sim
from pneubot_common.force_model import load_force_calibration


def test_the_sims_sensor_and_handle_are_recovered(tmp_path):
    lines = []
    out = tmp_path / 'force_cal.yaml'
    rc = calibrate_sim.main(['force', '--loads', '--sim', '--output', str(out)], say=lines.append)
    assert rc == 0, lines
    print('\n'.join(lines))
    assert sum('pose ' in line and '/9' in line for line in lines) == 9          # progress per pose
    model, info = load_force_calibration(out)
    result, truth, check = calibrate_sim.run()
    print(check)
    assert check['worst_entry_pct'] < 0.5          # per entry of A, B and the grip matrix
    assert check['mass_pct'] < 5.0
    np.testing.assert_allclose(model.crosstalk, truth['moment_gain'], atol=0.01)
    np.testing.assert_allclose(model.grip_m, truth['grip_m'])
    assert model.mass_kg == pytest.approx(0.4, rel=0.05) and info.sha256


def test_a_sensor_without_crosstalk_reads_none_and_entry_errors_are_per_row():
    result, truth, check = calibrate_sim.run({'crosstalk_enabled': False}, samples=20)
    assert float(np.max(np.abs(result.crosstalk))) < 0.01
    assert check['A_pct'] < 0.5
    assert calibrate_sim.entry_errors([[1.0, 0.01], [0.0, 2.0]], [[1.0, 0.0], [0.0, 1.0]]) == pytest.approx(100.0)
