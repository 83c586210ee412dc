"""The stand-ins served from a process of their own (pneubot_driver.testing.StandInProcess).

The driver's backends talk to them over loopback exactly as to the in-process ones: the
registers and records set through the proxy arrive, writes are logged on the machine's
monotonic clock, errors come back with their type, and the process ends when closed.
"""
import os
import time

import numpy as np
import pytest

from pneubot_driver.modbus_backend import ModbusBackend, ModbusConfig
from pneubot_driver.rdt_backend import RdtBackend, RdtConfig
from pneubot_driver.testing import HARDWARE_PRIORITY, IoModuleEmulator, RdtResponder, StandInProcess


def _modbus(emu, timeout_s=0.5):
    b = ModbusBackend(ModbusConfig(host=emu.host, port=emu.port, timeout_s=timeout_s,
                                   input_registers=[0, 1], output_registers=[0, 1]),
                      ['a', 'b'], ['x', 'y'])
    b.open(2.0)
    return b


def _fifo_allowed():
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


def test_the_module_in_its_process_reads_writes_and_keeps_its_registers_over_a_restart():
    with StandInProcess(IoModuleEmulator) as emu:
        assert emu.running and emu.host == '127.0.0.1'
        emu.set_input_counts(0, [16384, -3277])          # 5 V, -1 V on the 10 V / 32767 scale
        b = _modbus(emu)
        try:
            np.testing.assert_allclose(b.read().volts, [16384 * 10 / 32767, -1.0], atol=1e-3)
            t0 = time.monotonic()
            b.write(np.array([2.5, 7.5]))
            t1 = time.monotonic()
        finally:
            b.close()
        assert emu.holding(0, 2) == [8192, 24575]
        (t_s, value), = emu.writes_to(1)
        assert value == 24575 and t0 <= t_s <= t1          # one clock for both processes
        emu.stop()
        assert not emu.running
        emu.start()
        assert emu.running and emu.holding(0, 2) == [8192, 24575]
        process = emu._process
    assert process.returncode == 0                        # closed, not killed


def test_a_stall_holds_the_requests_that_arrive_in_it():
    with StandInProcess(IoModuleEmulator) as emu:
        b = _modbus(emu)
        try:
            emu.stop_answering(0.1)
            t0 = time.monotonic()
            b.read()
            waited = time.monotonic() - t0
        finally:
            b.close()
        start, end = emu.stall
        assert end - start == pytest.approx(0.1)
        assert waited >= 0.09
        assert len(emu.held) == 1 and emu.held[0][1] == 4   # the input-register read


def test_the_force_sensor_in_its_process_streams_the_counts_it_is_given():
    with StandInProcess(RdtResponder, rate_hz=1000.0) as rdt:
        rdt.set_counts([2_000_000, -1_000_000, 500_000, 100, -50, 20])
        b = RdtBackend(RdtConfig(host=rdt.host, port=rdt.port, counts_per_force=1e6,
                                 counts_per_torque=1e3))
        b.open(2.0)
        try:
            deadline = time.monotonic() + 2.0
            sample = None
            while sample is None and time.monotonic() < deadline:
                sample = b.read()
                time.sleep(0.002)
        finally:
            b.close()
        assert sample is not None
        np.testing.assert_allclose(sample.wrench, [2.0, -1.0, 0.5, 0.1, -0.05, 0.02])
        assert rdt.requests[0] == (2, 0)
        rdt.silent = True
        assert rdt.silent is True


def test_errors_come_back_with_their_type_and_message():
    with StandInProcess(RdtResponder) as rdt:
        with pytest.raises(ValueError, match='six integers'):
            rdt.set_counts([1, 2])
        with pytest.raises(AttributeError):
            rdt.no_such_thing
    with pytest.raises(RuntimeError, match='closed'):
        rdt.sent
    with pytest.raises(RuntimeError, match='could not be built'):
        StandInProcess(RdtResponder, rate_hz='fast')


@pytest.mark.skipif(not _fifo_allowed(), reason='SCHED_FIFO not allowed for this user')
def test_the_stand_in_process_runs_above_the_control_processes():
    with StandInProcess(IoModuleEmulator) as emu:
        pid = emu._process.pid
        tids = [int(t) for t in os.listdir(f'/proc/{pid}/task')]
        assert len(tids) >= 2                               # the pipe's thread and the server's
        for tid in tids:
            assert os.sched_getscheduler(tid) == os.SCHED_FIFO
            assert os.sched_getparam(tid).sched_priority == HARDWARE_PRIORITY
