"""Valve pairs: V_eq + g u and V_eq - g u, clamped to the valve's 0-10 V; the shipped numbers."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from pneubot_driver.driver_config import load_params_file
from pneubot_driver.errors import DriverConfigError
from pneubot_driver.valve_mapping import ValveMapping, ValvePair

ROOT = Path(__file__).resolve().parents[3]
OUTPUTS = ['e1', 'r1', 'e2', 'r2']


def mapping(**kw):
    pairs = [ValvePair('joint1', 'e1', 'r1', v_eq=2.5, gain=20.0),
             ValvePair('joint2', 'e2', 'r2', **{'v_eq': 5.0, 'gain': 10.0, **kw})]
    return ValveMapping(pairs, OUTPUTS)


def test_one_control_voltage_moves_the_two_valves_in_opposite_senses():
    m = mapping()
    out, sat, u_eff = m.outputs(np.array([0.1, -0.2]))
    np.testing.assert_allclose(out, [4.5, 0.5, 3.0, 7.0])
    assert not sat.any()
    np.testing.assert_allclose(u_eff, [0.1, -0.2])
    np.testing.assert_allclose(m.safe_outputs(), [2.5, 2.5, 5.0, 5.0])
    np.testing.assert_allclose(m.control_voltages(out), [0.1, -0.2])


def test_saturation_clamps_to_the_valve_range_and_is_reported():
    m = mapping(v_min=1.0, v_max=8.0)
    out, sat, u_eff = m.outputs(np.array([0.2, 0.45]))
    # joint1: 2.5 - 4.0 = -1.5 -> 0 V; joint2: 5 + 4.5 = 9.5 -> 8 V, 5 - 4.5 = 0.5 -> 1 V
    np.testing.assert_allclose(out, [6.5, 0.0, 8.0, 1.0])
    assert sat.tolist() == [True, True]
    # the pressure difference the pair really makes
    np.testing.assert_allclose(u_eff, [6.5 / 40.0, 7.0 / 20.0])


@pytest.mark.parametrize('kw, text', [
    (dict(v_max=12.0), "valves.joint2.v_max = 12.0 V: allowed range [0, 10] V"),
    (dict(v_min=-1.0), "valves.joint2.v_min = -1.0 V: allowed range [0, 10] V"),
    (dict(v_eq=9.0, v_max=8.0), 'valves.joint2.v_eq = 9.0 V'),
    (dict(gain=0.0), 'valves.joint2.gain = 0.0 V/V'),
])
def test_a_valve_range_outside_0_to_10_V_is_refused_naming_the_field(kw, text):
    with pytest.raises(DriverConfigError) as err:
        mapping(**kw)
    assert str(err.value).startswith(text), str(err.value)


def test_every_output_is_the_valve_of_exactly_one_pair():
    with pytest.raises(DriverConfigError, match="valves.joint2.extend = 'e1': already"):
        ValveMapping([ValvePair('joint1', 'e1', 'r1'), ValvePair('joint2', 'e1', 'r2')],
                     OUTPUTS)
    with pytest.raises(DriverConfigError, match="channel 'r2' drives no valve"):
        ValveMapping([ValvePair('joint1', 'e1', 'r1'), ValvePair('joint2', 'e2', 'r1x')],
                     OUTPUTS + ['r1x'])


def test_shipped_equilibrium_and_gain_reproduce_the_models_pressures():
    """driver.yaml's v_eq and g against config/robot.yaml's valve model."""
    params = load_params_file(str(ROOT / 'config' / 'driver.yaml'))
    # float(): PyYAML reads "3.5e5" (no sign in the exponent) as a string
    robot = {k: float(v) for k, v in
             yaml.safe_load((ROOT / 'config' / 'robot.yaml').read_text())['valves'].items()}
    k_p = params['valves.pa_per_volt']
    for j in ('joint1', 'joint2', 'joint3'):
        pair = {k: params[f'valves.{j}.{k}'] for k in ('v_eq', 'gain', 'v_min', 'v_max')}
        v_eq_expected = (robot['p_eq_pa'] - robot['p_atm_pa']) / k_p
        assert pair['v_eq'] == pytest.approx(v_eq_expected, abs=0.005)
        assert pair['gain'] == pytest.approx(robot['pressure_gain_pa_per_v'] / k_p, rel=1e-3)
        # the model's pressure clamps, atmosphere and supply, lie in the valve's range
        assert pair['v_min'] <= (robot['p_atm_pa'] - robot['p_atm_pa']) / k_p
        assert (robot['p_supply_pa'] - robot['p_atm_pa']) / k_p <= pair['v_max']
