"""The ATI Net F/T RDT backend against a small RDT responder on 127.0.0.1 (UDP)."""

import socket
import struct
import time

import numpy as np
import pytest

from pneubot_driver.backend import BackendError
from pneubot_driver.errors import DriverConfigError
from pneubot_driver.rdt_backend import RdtBackend, RdtConfig, parse_record, rdt_request
from pneubot_driver.testing import RdtResponder, free_port

CPF = 1000000.0    # counts per N, as a Net F/T configuration page shows it
CPT = 1000.0       # counts per N*m


@pytest.fixture
def sensor():
    with RdtResponder(rate_hz=1000.0) as r:
        yield r


def open_backend(r, **kw):
    b = RdtBackend(RdtConfig(host=r.host, port=r.port, counts_per_force=CPF,
                             counts_per_torque=CPT, **kw))
    b.open(1.0)
    return b


def wait_sample(b, pred, timeout_s=1.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        s = b.read()
        if s is not None and pred(s):
            return s
        time.sleep(0.002)
    raise AssertionError('no matching RDT sample')


def test_request_and_record_layout_follow_the_protocol():
    assert rdt_request(2, 0) == bytes.fromhex('1234000200000000')
    assert rdt_request(0) == bytes.fromhex('1234000000000000')
    raw = struct.pack('>3I6i', 7, 99, 0, 1, -2, 3, -4, 5, -6)
    assert len(raw) == 36
    rec = parse_record(raw)
    assert (rec.rdt_sequence, rec.ft_sequence, rec.status) == (7, 99, 0)
    assert rec.counts == (1, -2, 3, -4, 5, -6)
    with pytest.raises(ValueError):
        parse_record(raw[:-1])


def test_counts_are_scaled_by_the_configured_counts_per_unit(sensor):
    sensor.counts[:] = [12_500_000, -3_000_000, 750_000, 1500, -250, 0]
    b = open_backend(sensor)
    try:
        assert sensor.requests[0] == (2, 0)     # start streaming, until stopped
        s = wait_sample(b, lambda s: True)
        np.testing.assert_allclose(s.wrench, [12.5, -3.0, 0.75, 1.5, -0.25, 0.0],
                                   rtol=0, atol=1e-12)
        assert s.ok and s.status == 0
        assert time.monotonic() - s.t_s < 0.05
        sensor.counts[2] = -20_000_000
        s2 = wait_sample(b, lambda s: s.wrench[2] == -20.0)
        assert s2.sequence > s.sequence
    finally:
        b.close()
    time.sleep(0.02)
    assert sensor.requests[-1] == (0, 0)       # close sends "stop streaming"


def test_status_word_flags_a_record_and_gaps_count_lost_records(sensor):
    b = open_backend(sensor, status_error_mask=0x80000000)
    try:
        sensor.status = 0x00000001          # not in the mask: still fine
        assert wait_sample(b, lambda s: s.status == 1).ok
        sensor.status = 0x80000001
        assert not wait_sample(b, lambda s: s.status == 0x80000001).ok
        assert b.flagged > 0
        lost0 = b.lost
        sensor.seq_step = 2                 # every other record missing
        time.sleep(0.05)
        b.read()
        assert b.lost - lost0 >= 10
    finally:
        b.close()


def test_a_silent_sensor_raises_after_its_timeout(sensor):
    b = open_backend(sensor, timeout_s=0.05)
    try:
        wait_sample(b, lambda s: True)
        sensor.silent = True
        time.sleep(0.02)
        b.read()                            # 20 ms: within the timeout
        time.sleep(0.06)
        with pytest.raises(BackendError, match=r'no record for \d+ ms \(timeout 50 ms\)'):
            b.read()
        assert not b.is_open
        sensor.silent = False
        b.open(0.5)                         # the reconnect: start streaming again
        assert sensor.requests[-1] == (2, 0)
    finally:
        b.close()


def test_a_sensor_that_does_not_answer_is_named():
    port = free_port(socket.SOCK_DGRAM)
    b = RdtBackend(RdtConfig(host='127.0.0.1', port=port))
    with pytest.raises(BackendError) as err:
        b.open(0.3)
    assert str(err.value).startswith(f'rdt 127.0.0.1:{port}: did not answer')


@pytest.mark.parametrize('kw, text', [
    (dict(counts_per_force=0.0), 'rdt.counts_per_force = 0.0 counts/N'),
    (dict(counts_per_torque=-5.0), 'rdt.counts_per_torque = -5.0'),
    (dict(port=0), 'rdt.port = 0'),
    (dict(timeout_s=10.0), 'rdt.timeout = 10.0 s'),
])
def test_bad_settings_are_refused(kw, text):
    with pytest.raises(DriverConfigError) as err:
        RdtConfig(**kw).validate()
    assert str(err.value).startswith(text)
