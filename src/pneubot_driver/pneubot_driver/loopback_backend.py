"""Loopback backend: replay a recorded session's analog inputs, keep the outputs.

For bench testing the driver and the graph without hardware.  The recording
holds a time column ``t`` (s, increasing) and one column of volts per input
channel, named as in ``io.inputs``:

* CSV: a header line ``t,pot1,pot2,...`` then one row per sample;
* npz (``numpy.savez``): an array ``t`` and one array per channel name.

Replay is a zero-order hold on the driver's clock: at time
:math:`\\tau` after :meth:`~LoopbackBackend.open` the inputs are those of the
last sample with :math:`t_k - t_0 \\le \\tau` (with ``loop``, :math:`\\tau` wraps
around the recording's length, one median sample interval added so the
last sample is held as long as the others).  Without ``loop``, reading past
the end raises :class:`~pneubot_driver.backend.BackendError` ("recording
ended"), which the driver treats as a lost link.  Written outputs are kept
in :attr:`LoopbackBackend.outputs_v`, nothing else.
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from pneubot_driver.backend import AnalogBackend, AnalogSample
from pneubot_driver.errors import DriverConfigError

__all__ = ['Recording', 'LoopbackBackend']


@dataclass(frozen=True)
class Recording:
    """Recorded analog inputs: ``t`` (N,) in s and ``volts`` (N, C) in V."""

    t: np.ndarray
    channels: tuple
    volts: np.ndarray

    @classmethod
    def load(cls, path: str, channels: Sequence[str]) -> 'Recording':
        """Read the ``channels`` (and ``t``) of a CSV or npz file.

        Raises :class:`DriverConfigError` naming ``loopback.file`` when the
        file is missing, unreadable, lacks a channel, or its times do not
        increase.
        """
        where = f'loopback.file = {path!r}'
        if not os.path.isfile(path):
            raise DriverConfigError(f'{where}: no such file; allowed a CSV or '
                                    'npz recording of t and one column per '
                                    'io.inputs channel')
        try:
            if path.endswith('.npz'):
                with np.load(path) as data:
                    columns = {k: np.asarray(data[k], dtype=float) for k in data.files}
            else:
                with open(path, newline='', encoding='utf-8') as f:
                    reader = csv.reader(row for row in f if not row.startswith('#'))
                    header = [h.strip() for h in next(reader)]
                    rows = np.array([[float(x) for x in row] for row in reader
                                     if row], dtype=float)
                rows = rows.reshape(-1, len(header))
                columns = {h: rows[:, i] for i, h in enumerate(header)}
        except (OSError, ValueError, StopIteration) as exc:
            raise DriverConfigError(f'{where}: cannot read it ({exc})') from None
        missing = [c for c in ['t', *channels] if c not in columns]
        if missing:
            raise DriverConfigError(
                f'{where}: no column {missing[0]!r}; allowed a recording with '
                f'columns t, {", ".join(channels)} (has {sorted(columns)})')
        t = columns['t'].ravel()
        volts = np.column_stack([columns[c].ravel() for c in channels])
        if t.size < 1 or volts.shape[0] != t.size:
            raise DriverConfigError(f'{where}: columns of different lengths or '
                                    'empty')
        if t.size > 1 and not np.all(np.diff(t) > 0.0):
            raise DriverConfigError(f'{where}: t must increase strictly')
        if not np.all(np.isfinite(t)):
            raise DriverConfigError(f'{where}: t must be finite')
        return cls(t=t, channels=tuple(channels), volts=volts)

    @property
    def period_s(self) -> float:
        """Median sample interval, s (0.01 for a single sample)."""
        return float(np.median(np.diff(self.t))) if self.t.size > 1 else 0.01

    @property
    def duration_s(self) -> float:
        """Length of one pass: last minus first time plus one interval, s."""
        return float(self.t[-1] - self.t[0]) + self.period_s


class LoopbackBackend(AnalogBackend):
    """Replay :class:`Recording` inputs; record what is written.

    Parameters
    ----------
    recording : Recording
        Its channels must be ``inputs`` in that order.
    outputs : sequence of str
    loop : bool
        Start over at the end (default) or raise "recording ended".
    clock : callable
        Monotonic time source, s (``time.monotonic``).
    """

    def __init__(self, recording: Recording, outputs: Sequence[str],
                 loop: bool = True,
                 clock: Callable[[], float] = time.monotonic,
                 name: str = 'recording') -> None:
        super().__init__(recording.channels, outputs)
        self.recording = recording
        self.loop = bool(loop)
        self._clock = clock
        self._name = name
        self._t0 = None
        self.outputs_v = None
        self.writes = 0

    @property
    def device(self) -> str:
        return f'loopback {self._name}'

    def open(self, timeout_s: float) -> None:
        del timeout_s
        self._t0 = self._clock()
        self.health.connected = True
        self.health.reason = ''

    def close(self) -> None:
        self.health.connected = False

    def _index(self, now: float) -> int:
        rec = self.recording
        tau = now - self._t0
        if self.loop:
            tau = tau % rec.duration_s
        elif tau >= rec.duration_s:
            raise self._fail(f'recording ended after {rec.duration_s:.2f} s')
        return int(np.searchsorted(rec.t - rec.t[0], tau, side='right') - 1)

    def read(self) -> AnalogSample:
        if not self.health.connected:
            raise self._fail('not open')
        now = self._clock()
        k = self._index(now)
        self._ok()
        return AnalogSample(t_s=now, volts=self.recording.volts[k].copy())

    def write(self, volts: np.ndarray) -> None:
        if not self.health.connected:
            raise self._fail('not open')
        volts = np.asarray(volts, dtype=float)
        if volts.shape != (len(self.outputs),):
            raise ValueError(f'{volts.size} output voltages for '
                             f'{len(self.outputs)} channels')
        self.outputs_v = volts.copy()
        self.writes += 1
        self._ok()
