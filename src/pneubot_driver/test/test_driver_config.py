"""The driver's parameter table and its one validation: config/driver.yaml and bad input."""

from pathlib import Path

import numpy as np
import pytest

from pneubot_driver.driver_config import DriverConfig, load_params_file, parameter_specs
from pneubot_driver.errors import DriverConfigError

ROOT = Path(__file__).resolve().parents[3]
DRIVER_YAML = str(ROOT / 'config' / 'driver.yaml')


@pytest.fixture
def shipped():
    return load_params_file(DRIVER_YAML)


def test_the_shipped_file_is_valid_and_means_what_it_says(shipped):
    cfg = DriverConfig.from_params(shipped)
    assert cfg.rate_hz == 100.0 and cfg.period_s == 0.01
    assert cfg.backend == 'modbus' and cfg.modbus.port == 502
    assert cfg.inputs[:3] == ['pot1', 'pot2', 'pot3']
    # u = 0: every valve at v_eq = 2.49 V (equal chamber pressures)
    np.testing.assert_allclose(cfg.valves.safe_outputs(), [2.49] * 6)
    # the safety thresholds are config/safety.yaml's
    assert cfg.safety.command_timeout_s == 0.05
    assert cfg.safety.per_joint('u_max', 3).tolist() == [0.12] * 3
    # every parameter in the file is one the node declares
    names = {s.name for s in parameter_specs()}
    assert set(shipped) <= names


def test_timeouts_and_limits_override_the_safety_file(shipped):
    cfg = DriverConfig.from_params({**shipped, 'timeouts.command': 0.08,
                                    'limits.force': 45.0})
    assert cfg.safety.command_timeout_s == 0.08
    assert cfg.safety.force_limit_n == 45.0


def test_every_parameter_has_a_description_with_its_unit():
    for spec in parameter_specs():
        assert spec.description, spec.name
        if spec.unit:
            assert f'unit: {spec.unit}' in spec.text
        if spec.lo is not None:
            assert spec.lo <= spec.default <= spec.hi, spec.name


@pytest.mark.parametrize('change, text', [
    ({'modbus.output_registers': [0, 1, 2, 3, 4, 4]},
     'modbus.output_registers[5] = 4: register 4 overlaps modbus.output_registers[4] = 4'),
    ({'modbus.watchdog.time_register': 3,
      'modbus.watchdog.safe_registers': [10, 11, 12, 13, 14, 15]},
     'modbus.watchdog.time_register = 3: register 3 overlaps modbus.output_registers[3] = 3'),
    ({'force.matrix': [1.0, 0.0, 0.0, 0.0, 1.0, 0.0]},
     'force.matrix: 6 values; allowed 3 x 3 = 9'),
    ({'valves.joint2.v_max': 12.0},
     'valves.joint2.v_max = 12.0 V: allowed range [0, 10] V'),
    ({'valves.joint1.v_min': -0.5},
     'valves.joint1.v_min = -0.5 V: allowed range [0, 10] V'),
    ({'modbus.timeout': 0.05},
     'modbus.timeout = 0.05 s: allowed range [0.001, 0.03] s'),
    ({'calibration.joint3.channel': 'force_a'},
     "force.channels: 'force_a' is also a potentiometer"),
    ({'backend': 'serial'}, "backend = 'serial': allowed one of ['modbus', 'loopback']"),
    ({'backend': 'loopback'}, "loopback.file = '': allowed the path"),
    ({'modbus.pot': 1}, 'modbus.pot: unknown parameter of pneubot_driver'),
    ({'valves.joint2.gain': 'big'}, "valves.joint2.gain = 'big' V/V: allowed a finite number"),
    ({'limits.stop_time': 0.0}, 'limits.stop_time = 0.0 s: allowed range [0.001, 2] s'),
    ({'safety_config_file': '/nonexistent/safety.yaml'},
     "safety_config_file = '/nonexistent/safety.yaml': cannot read it"),
])
def test_bad_input_is_refused_with_one_message_naming_the_field(shipped, change, text):
    with pytest.raises(DriverConfigError) as err:
        DriverConfig.from_params({**shipped, **change})
    message = str(err.value)
    assert message.startswith(text), message
    assert '\n' not in message
