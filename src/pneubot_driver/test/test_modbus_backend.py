"""The Modbus/TCP backend against pymodbus's own server (IoModuleEmulator) on 127.0.0.1.

Register values are set and read on the server side as raw uint16 words,
packed here with struct, independently of the backend's encoding.
"""

import socket
import struct
import time

import numpy as np
import pytest

from pneubot_driver.backend import BackendError
from pneubot_driver.errors import DriverConfigError
from pneubot_driver.modbus_backend import (LinearScale, ModbusBackend, ModbusConfig,
                                           WatchdogConfig, register_runs)
from pneubot_driver.testing import IoModuleEmulator, free_port


@pytest.fixture
def module():
    with IoModuleEmulator(watchdog=(40, 0.001, [50, 51, 52], [0, 1, 2])) as emu:
        yield emu


def backend_for(emu, inputs=('a', 'b', 'c'), outputs=('x', 'y', 'z'), **kw):
    cfg = ModbusConfig(host=emu.host, port=emu.port,
                       input_registers=kw.pop('input_registers', [0, 1, 5]),
                       output_registers=kw.pop('output_registers', [0, 1, 2]), **kw)
    b = ModbusBackend(cfg, list(inputs), list(outputs))
    b.open(1.0)
    return b


def test_int16_inputs_scale_to_volts_including_a_gap_in_the_map(module):
    # 0..32767 counts <-> 0..10 V; registers 0, 1 and 5 (two read requests)
    module.set_input_counts(0, [16384, -3277])
    module.set_input_counts(5, [32767])
    b = backend_for(module)
    try:
        t0 = time.monotonic()
        s = b.read()
        assert t0 <= s.t_s <= time.monotonic()
        np.testing.assert_allclose(s.volts, [16384 * 10 / 32767, -3277 * 10 / 32767, 10.0],
                                   rtol=0, atol=1e-12)
        assert register_runs([0, 1, 5], 1, 125) == [(0, 2, [0, 1]), (5, 1, [2])]
    finally:
        b.close()


@pytest.mark.parametrize('word_order', ['big', 'little'])
def test_float32_inputs_in_either_word_order(module, word_order):
    hi, lo = struct.unpack('>HH', struct.pack('>f', 3.25))
    words = [hi, lo] if word_order == 'big' else [lo, hi]
    module.set_inputs(2, words)
    b = backend_for(module, inputs=('a',), outputs=('x',), data_type='float32',
                    word_order=word_order, input_registers=[2], output_registers=[8],
                    input_counts=[0.0, 10.0], output_counts=[0.0, 10.0])
    try:
        assert b.read().volts[0] == pytest.approx(3.25, abs=1e-6)
        b.write(np.array([7.5]))
        got = module.holding(8, 2)
        raw = (got if word_order == 'big' else got[::-1])
        assert struct.unpack('>f', struct.pack('>HH', *raw))[0] == pytest.approx(7.5)
    finally:
        b.close()


def test_outputs_are_rounded_counts_clamped_to_the_scale(module):
    b = backend_for(module)
    try:
        b.write(np.array([2.49, 10.0, 12.0]))
        # 2.49 V * 3276.7 counts/V = 8158.98 -> 8159; 12 V clamps to 32767
        assert module.holding(0, 3) == [8159, 32767, 32767]
        b.write(np.array([-1.0, 0.0, 5.0]))
        assert module.holding(0, 3) == [0, 0, 16384]
        assert LinearScale(0, 32767, 0.0, 10.0).to_counts(np.array([5.0]))[0] == \
            pytest.approx(16383.5)
    finally:
        b.close()


def test_watchdog_registers_are_armed_and_the_module_falls_back_after_its_time(module):
    cfg_wd = WatchdogConfig(time_register=40, time_s=0.1, time_unit_s=0.001,
                            safe_registers=[50, 51, 52])
    b = backend_for(module, watchdog=cfg_wd)
    try:
        b.write(np.array([9.0, 8.0, 7.0]))
        assert b.arm_watchdog(np.array([2.49, 2.49, 2.49])) is True
        assert module.holding(40, 1) == [100]              # 0.1 s in ms
        assert module.holding(50, 3) == [8159, 8159, 8159]
        # silence the link: after 0.1 s the module's outputs are the safe values
        t_last = module.last_request_s
        time.sleep(0.25)
        assert module.holding(0, 3) == [8159, 8159, 8159]
        t_trip, silent = module.watchdog_trips[0]
        assert 0.1 <= t_trip - t_last <= 0.15, t_trip - t_last
    finally:
        b.close()


def test_server_going_away_raises_with_the_device_and_the_reason():
    emu = IoModuleEmulator().start()
    b = backend_for(emu)
    try:
        b.read()
        emu.stop()
        t0 = time.monotonic()
        with pytest.raises(BackendError) as err:
            b.read()
        assert time.monotonic() - t0 < 0.1
        assert err.value.device == f'modbus 127.0.0.1:{emu.port}'
        assert 'reading input registers 0..1' in str(err.value)
        assert not b.is_open and b.health.errors == 1
        with pytest.raises(BackendError, match='not connected'):
            b.write(np.zeros(3))
        emu.start()          # same port, same registers
        emu.set_input_counts(0, [3277])
        b.open(1.0)
        assert b.read().volts[0] == pytest.approx(1.0, abs=1e-3)
    finally:
        b.close()
        emu.stop()


def test_a_host_that_does_not_answer_is_named():
    port = free_port()
    cfg = ModbusConfig(host='127.0.0.1', port=port, input_registers=[0],
                       output_registers=[0])
    b = ModbusBackend(cfg, ['a'], ['x'])
    t0 = time.monotonic()
    with pytest.raises(BackendError) as err:
        b.open(0.5)
    assert time.monotonic() - t0 < 0.5
    assert str(err.value).startswith(f'modbus 127.0.0.1:{port}: did not answer')


def test_a_tcp_server_that_does_not_speak_modbus_is_refused():
    # A listener that accepts and closes: TCP answers, Modbus does not.
    srv = socket.socket()
    srv.bind(('127.0.0.1', 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    cfg = ModbusConfig(host='127.0.0.1', port=port, input_registers=[0],
                       output_registers=[0], timeout_s=0.05)
    b = ModbusBackend(cfg, ['a'], ['x'])
    try:
        with pytest.raises(BackendError, match='reading input registers'):
            b.open(0.5)
    finally:
        srv.close()


@pytest.mark.parametrize('kw, field', [
    (dict(data_type='int32', input_registers=[0, 1]), 'modbus.input_registers[1] = 1'),
    (dict(output_registers=[0, 0]), 'modbus.output_registers[1] = 0'),
    (dict(watchdog=WatchdogConfig(time_register=1, safe_registers=[10, 11])),
     'modbus.watchdog.time_register = 1'),
    (dict(watchdog=WatchdogConfig(time_register=9, safe_registers=[10, 1])),
     'modbus.watchdog.safe_registers[1] = 1'),
    (dict(input_registers=[0]), 'modbus.input_registers'),
    (dict(input_counts=[5.0, 5.0]), 'modbus.input_counts'),
    (dict(output_counts=[0.0, 70000.0]), 'modbus.output_counts'),
    (dict(port=70000), 'modbus.port'),
    (dict(data_type='int8'), 'modbus.data_type'),
])
def test_bad_register_maps_are_refused_naming_the_field(kw, field):
    cfg = ModbusConfig(**{'input_registers': [0, 2], 'output_registers': [0, 1], **kw})
    with pytest.raises(DriverConfigError) as err:
        cfg.validate(n_inputs=2, n_outputs=2)
    assert str(err.value).startswith(field), str(err.value)
    if 'overlaps' in str(err.value):
        assert 'register' in str(err.value)


def test_the_first_exchange_may_take_the_open_budget_later_ones_the_request_timeout(module):
    # A session's first request is the slow one: it gets open()'s budget, not modbus.timeout.
    module.stop_answering(0.1)
    t0 = time.monotonic()
    b = backend_for(module, timeout_s=0.02)       # backend_for opens with a 1 s budget
    try:
        assert time.monotonic() - t0 >= 0.09
        assert b.health.connected
        module.stop_answering(0.1)
        with pytest.raises(BackendError, match='reading input registers'):
            b.read()
    finally:
        b.close()
