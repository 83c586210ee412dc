"""The loopback backend: zero-order-hold replay of a CSV or npz recording on the driver's clock."""

import numpy as np
import pytest

from pneubot_driver.backend import BackendError
from pneubot_driver.errors import DriverConfigError
from pneubot_driver.loopback_backend import LoopbackBackend, Recording


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


@pytest.fixture
def csv_file(tmp_path):
    path = tmp_path / 'session.csv'
    path.write_text('# recorded at 100 Hz\n'
                    't,pot1,pot2\n'
                    '0.00,1.0,5.0\n'
                    '0.01,2.0,5.5\n'
                    '0.02,3.0,6.0\n')
    return str(path)


def test_csv_replays_as_a_zero_order_hold_and_wraps(csv_file):
    rec = Recording.load(csv_file, ['pot2', 'pot1'])
    assert rec.duration_s == pytest.approx(0.03)
    clock = Clock()
    b = LoopbackBackend(rec, ['v1', 'v2'], loop=True, clock=clock)
    b.open(1.0)
    got = []
    for dt in (0.0, 0.005, 0.0101, 0.025, 0.031, 0.0411):
        clock.t = 100.0 + dt
        s = b.read()
        assert s.t_s == clock.t
        got.append(s.volts.tolist())
    # columns in the requested order; held between samples; wrapped after 30 ms
    assert got == [[5.0, 1.0], [5.0, 1.0], [5.5, 2.0], [6.0, 3.0], [5.0, 1.0], [5.5, 2.0]]
    b.write(np.array([2.5, 2.5]))
    assert b.outputs_v.tolist() == [2.5, 2.5] and b.writes == 1


def test_npz_without_loop_ends_with_an_io_error(tmp_path):
    path = str(tmp_path / 'rec.npz')
    np.savez(path, t=np.array([0.0, 0.1]), pot1=np.array([1.0, 2.0]))
    clock = Clock()
    b = LoopbackBackend(Recording.load(path, ['pot1']), ['v'], loop=False, clock=clock)
    b.open(1.0)
    clock.t += 0.15
    assert b.read().volts.tolist() == [2.0]
    clock.t += 0.06
    with pytest.raises(BackendError, match='recording ended after 0.20 s'):
        b.read()


def test_a_recording_without_a_channel_is_refused_naming_it(csv_file):
    with pytest.raises(DriverConfigError) as err:
        Recording.load(csv_file, ['pot1', 'force_a'])
    assert str(err.value).startswith(f'loopback.file = {csv_file!r}: no column \'force_a\'')
    with pytest.raises(DriverConfigError, match='no such file'):
        Recording.load(csv_file + '.missing', ['pot1'])
