"""Modbus/TCP analog I/O module backend (pymodbus client).

The analog inputs (potentiometers, force amplifier) are read as **input
registers** (function code 4), the analog outputs (valves) written as
**holding registers** (function code 16, write multiple registers), one
value per channel at the register named in ``config/driver.yaml``.  Values
are ``int16``, ``uint16`` (one register), ``int32``, ``uint32`` or
``float32`` (two registers, in ``word_order``).  Counts and volts are
related by a straight line through two points,

.. math:: V = V_{lo} + (c - c_{lo}) \\frac{V_{hi} - V_{lo}}{c_{hi} - c_{lo}}

e.g. ``counts [0, 32767] <-> volts [0, 10]`` for a 15-bit 0-10 V channel
(the module's data sheet gives the two points).  Outputs are rounded to the
nearest count and clamped to ``[c_lo, c_hi]``.

The module's own **output watchdog**, where the register map names it
(``watchdog.time_register`` and one ``watchdog.safe_registers`` entry per
output): :meth:`ModbusBackend.arm_watchdog` writes each output's fallback
value, then the watchdog time, so the module drives the valves to the safe
outputs by itself when the driver stops talking to it.

Modbus: Modbus Organization, *Modbus Application Protocol Specification
V1.1b3* (2012) and *Modbus Messaging on TCP/IP Implementation Guide
V1.0b* (2006).

Example
-------
>>> cfg = ModbusConfig(host='127.0.0.1', port=5020,
...                    input_registers=[0, 1], output_registers=[0, 1])
>>> cfg.validate(n_inputs=2, n_outputs=2)
>>> LinearScale(0, 32767, 0.0, 10.0).to_volts(np.array([16383.5]))
array([5.])
"""

from __future__ import annotations

import logging
import re
import socket
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from pneubot_common.checks import is_finite_number
from pneubot_driver.backend import AnalogBackend, AnalogSample
from pneubot_driver.errors import DriverConfigError

__all__ = ['DATA_TYPES', 'LinearScale', 'WatchdogConfig', 'ModbusConfig',
           'ModbusBackend', 'register_runs']

# data type -> (registers per value, lowest count, highest count)
DATA_TYPES = {
    'int16': (1, -32768, 32767),
    'uint16': (1, 0, 65535),
    'int32': (2, -2 ** 31, 2 ** 31 - 1),
    'uint32': (2, 0, 2 ** 32 - 1),
    'float32': (2, -3.4e38, 3.4e38),
}
_MAX_READ = 125     # registers per read request (Modbus spec, 6.4)
_MAX_WRITE = 123    # registers per write-multiple request (spec, 6.12)


def _err(path: str, value, unit: str, allowed: str) -> DriverConfigError:
    unit_txt = f' {unit}' if unit else ''
    return DriverConfigError(f'{path} = {value!r}{unit_txt}: allowed {allowed}')


@dataclass(frozen=True)
class LinearScale:
    """Counts <-> volts through the two points (c_lo, V_lo), (c_hi, V_hi)."""

    counts_lo: float
    counts_hi: float
    volts_lo: float
    volts_hi: float

    def to_volts(self, counts: np.ndarray) -> np.ndarray:
        """V from counts (no clamping: an input past the range shows)."""
        c = np.asarray(counts, dtype=float)
        slope = (self.volts_hi - self.volts_lo) / (self.counts_hi - self.counts_lo)
        return self.volts_lo + (c - self.counts_lo) * slope

    def to_counts(self, volts: np.ndarray) -> np.ndarray:
        """Counts from V, clamped to [c_lo, c_hi] (floats; round for integers)."""
        v = np.asarray(volts, dtype=float)
        slope = (self.counts_hi - self.counts_lo) / (self.volts_hi - self.volts_lo)
        c = self.counts_lo + (v - self.volts_lo) * slope
        lo, hi = sorted((self.counts_lo, self.counts_hi))
        return np.clip(c, lo, hi)


@dataclass
class WatchdogConfig:
    """The module's output watchdog, as its register map names it.

    Attributes
    ----------
    time_register : int
        Holding register of the watchdog time; -1 when the module has none.
    time_s : float
        Watchdog time written at configure, s, (0, 60].
    time_unit_s : float
        Seconds per count of ``time_register`` (0.001 for ms), (0, 10].
    safe_registers : list of int
        Holding register of each output's fallback value, in output order.
    """

    time_register: int = -1
    time_s: float = 0.2
    time_unit_s: float = 0.001
    safe_registers: list = field(default_factory=list)

    @property
    def enabled(self) -> bool:
        return self.time_register >= 0


@dataclass
class ModbusConfig:
    """Connection, register map and scaling of a Modbus/TCP I/O module.

    Field ``x`` is the parameter ``modbus.x`` of ``config/driver.yaml``.
    """

    host: str = '127.0.0.1'
    port: int = 502
    device_id: int = 1
    timeout_s: float = 0.02
    data_type: str = 'int16'
    word_order: str = 'big'
    input_registers: list = field(default_factory=list)
    output_registers: list = field(default_factory=list)
    input_counts: list = field(default_factory=lambda: [0.0, 32767.0])
    input_volts: list = field(default_factory=lambda: [0.0, 10.0])
    output_counts: list = field(default_factory=lambda: [0.0, 32767.0])
    output_volts: list = field(default_factory=lambda: [0.0, 10.0])
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)

    @property
    def width(self) -> int:
        """Registers per value."""
        return DATA_TYPES[self.data_type][0]

    def input_scale(self) -> LinearScale:
        return LinearScale(*self.input_counts, *self.input_volts)

    def output_scale(self) -> LinearScale:
        return LinearScale(*self.output_counts, *self.output_volts)

    def validate(self, n_inputs: int, n_outputs: int) -> None:
        """Raise :class:`DriverConfigError` naming the parameter unless the
        connection settings are in range, there is one register per channel,
        no two values share a register, and the scales are proper lines."""
        if not isinstance(self.host, str) or not self.host.strip():
            raise _err('modbus.host', self.host, '', 'a host name or address')
        for path, value, lo, hi in (('modbus.port', self.port, 1, 65535),
                                    ('modbus.device_id', self.device_id, 0, 255)):
            if isinstance(value, bool) or not isinstance(value, int) \
                    or not lo <= value <= hi:
                raise _err(path, value, '', f'integer range [{lo}, {hi}]')
        if not is_finite_number(self.timeout_s) or not 0.001 <= self.timeout_s <= 1.0:
            raise _err('modbus.timeout', self.timeout_s, 's', 'range [0.001, 1] s')
        if self.data_type not in DATA_TYPES:
            raise _err('modbus.data_type', self.data_type, '',
                       f'one of {sorted(DATA_TYPES)}')
        if self.word_order not in ('big', 'little'):
            raise _err('modbus.word_order', self.word_order, '',
                       "'big' (high word first) or 'little'")
        width = self.width
        _check_registers('modbus.input_registers', self.input_registers,
                         n_inputs, 'one per channel in io.inputs', width)
        _check_registers('modbus.output_registers', self.output_registers,
                         n_outputs, 'one per channel in io.outputs', width)
        _check_overlap([('modbus.input_registers', self.input_registers)], width)
        holding = [('modbus.output_registers', self.output_registers)]
        wd = self.watchdog
        if wd.enabled:
            if isinstance(wd.time_register, bool) or \
                    not isinstance(wd.time_register, int) or \
                    wd.time_register > 65535:
                raise _err('modbus.watchdog.time_register', wd.time_register,
                           '', 'integer range [-1, 65535] (-1: no watchdog)')
            if not is_finite_number(wd.time_s) or not 0.0 < wd.time_s <= 60.0:
                raise _err('modbus.watchdog.time', wd.time_s, 's', 'range (0, 60] s')
            if not is_finite_number(wd.time_unit_s) or not 0.0 < wd.time_unit_s <= 10.0:
                raise _err('modbus.watchdog.time_unit', wd.time_unit_s, 's',
                           'range (0, 10] s per count')
            counts = wd.time_s / wd.time_unit_s
            if not 1.0 <= round(counts) <= 65535:
                raise _err('modbus.watchdog.time', wd.time_s, 's',
                           f'1 to 65535 counts of {wd.time_unit_s:g} s')
            _check_registers('modbus.watchdog.safe_registers',
                             wd.safe_registers, n_outputs,
                             'one per channel in io.outputs', width)
            holding.append(('modbus.watchdog.time_register', [wd.time_register]))
            holding.append(('modbus.watchdog.safe_registers', wd.safe_registers))
        _check_overlap(holding, width, single={'modbus.watchdog.time_register'})
        lo_c, hi_c = DATA_TYPES[self.data_type][1:]
        for name in ('input', 'output'):
            counts = getattr(self, f'{name}_counts')
            volts = getattr(self, f'{name}_volts')
            for path, pair in ((f'modbus.{name}_counts', counts),
                               (f'modbus.{name}_volts', volts)):
                if len(pair) != 2 or not all(is_finite_number(x) for x in pair):
                    raise _err(path, pair, '', 'two finite numbers [lo, hi]')
            if counts[0] == counts[1]:
                raise _err(f'modbus.{name}_counts', counts, 'counts',
                           'two different counts')
            if volts[0] == volts[1]:
                raise _err(f'modbus.{name}_volts', volts, 'V', 'two different volts')
            for c in counts:
                if not lo_c <= c <= hi_c:
                    raise _err(f'modbus.{name}_counts', counts, 'counts',
                               f'within the {self.data_type} range '
                               f'[{lo_c:g}, {hi_c:g}]')


def _check_registers(path: str, regs: Sequence, n: int, what: str,
                     width: int) -> None:
    if len(regs) != n:
        raise _err(path, list(regs), '', f'{n} registers ({what})')
    for i, r in enumerate(regs):
        if isinstance(r, bool) or not isinstance(r, int) or \
                not 0 <= r <= 65536 - width:
            raise _err(f'{path}[{i}]', r, '', f'integer range [0, {65536 - width}]')


def _check_overlap(groups, width: int, single=frozenset()) -> None:
    """Every register used once across ``groups`` [(path, registers)]."""
    owner = {}
    for path, regs in groups:
        w = 1 if path in single else width
        for i, r in enumerate(regs):
            here = path if path in single else f'{path}[{i}]'
            for k in range(r, r + w):
                if k in owner:
                    raise DriverConfigError(
                        f'{here} = {r}: register {k} overlaps {owner[k]}; '
                        f'allowed each register once ({width} per '
                        f'{"value" if width > 1 else "register"})')
                owner[k] = f'{here} = {r}'


def register_runs(registers: Sequence[int], width: int,
                  max_len: int) -> list:
    """Group values into requests of contiguous registers.

    Returns ``[(start, count, [value indices in order])]``; a request never
    spans a gap (modules answer "illegal address" for unmapped registers)
    and holds at most ``max_len`` registers.
    """
    order = sorted(range(len(registers)), key=lambda i: registers[i])
    runs = []
    for i in order:
        r = registers[i]
        if runs and runs[-1][0] + runs[-1][1] == r and \
                runs[-1][1] + width <= max_len:
            start, count, idx = runs[-1]
            runs[-1] = (start, count + width, idx + [i])
        else:
            runs.append((r, width, [i]))
    return runs


class ModbusBackend(AnalogBackend):
    """Analog I/O over Modbus/TCP with the synchronous pymodbus client.

    Each :meth:`read` and :meth:`write` is one request/response per run of
    contiguous registers, bounded by ``config.timeout_s``; no retries (a
    late sample is as useless to the loop as a missing one).  A request
    that fails or times out raises :class:`BackendError` and closes the
    socket; :meth:`open` is the only place that connects.
    """

    def __init__(self, config: ModbusConfig, inputs: Sequence[str],
                 outputs: Sequence[str]) -> None:
        super().__init__(inputs, outputs)
        config.validate(len(self.inputs), len(self.outputs))
        self.config = config
        self._client = None
        self._in_scale = config.input_scale()
        self._out_scale = config.output_scale()
        self._in_runs = register_runs(config.input_registers, config.width, _MAX_READ)
        self._out_runs = register_runs(config.output_registers, config.width,
                                       _MAX_WRITE)
        # pymodbus logs every failed request itself; we report our own error.
        logging.getLogger('pymodbus').setLevel(logging.CRITICAL)

    @property
    def device(self) -> str:
        return f'modbus {self.config.host}:{self.config.port}'

    # -- link -------------------------------------------------------------------
    def open(self, timeout_s: float) -> None:
        from pymodbus.client import ModbusTcpClient
        self.close()
        cfg = self.config
        client = ModbusTcpClient(cfg.host, port=cfg.port, timeout=timeout_s,
                                 retries=0, reconnect_delay=0)
        try:
            # Our own connect, to report why it failed (pymodbus only logs it).
            sock = socket.create_connection((cfg.host, cfg.port), timeout=timeout_s)
        except socket.timeout:
            raise self._fail(f'did not answer within {timeout_s:g} s') from None
        except OSError as exc:
            raise self._fail(f'did not answer ({exc.strerror or exc})') from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client.socket = sock
        self._client = client
        # The module answers Modbus, not only TCP: the first exchange may take the whole open
        # budget (a session's first request is the slow one, on a module as on its stand-in);
        # from then on every request waits at most the request timeout.
        client.comm_params.timeout_connect = timeout_s
        try:
            self._read_registers()
        finally:
            client.comm_params.timeout_connect = cfg.timeout_s
        self.health.connected = True
        self.health.reason = ''

    def close(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            client.close()
        self.health.connected = False

    # -- exchange ---------------------------------------------------------------
    def _checked(self, what: str, call):
        from pymodbus.exceptions import ModbusException
        client = self._client
        if client is None or client.socket is None:
            raise self._fail(f'{what}: not connected')
        try:
            response = call(client)
        except (ModbusException, OSError) as exc:
            raise self._fail(f'{what}: {_short(exc)}') from None
        if response.isError():
            raise self._fail(f'{what}: the module answered {response}')
        return response

    def _read_registers(self) -> np.ndarray:
        cfg = self.config
        values = np.empty(len(cfg.input_registers))
        for start, count, idx in self._in_runs:
            resp = self._checked(
                f'reading input registers {start}..{start + count - 1}',
                lambda c, s=start, n=count: c.read_input_registers(
                    s, count=n, device_id=cfg.device_id))
            values[idx] = self._decode(resp.registers)
        return values

    def read(self) -> AnalogSample:
        t0 = time.monotonic()
        counts = self._read_registers()
        t1 = time.monotonic()
        self._ok()
        return AnalogSample(t_s=0.5 * (t0 + t1),
                            volts=self._in_scale.to_volts(counts))

    def write(self, volts: np.ndarray) -> None:
        volts = np.asarray(volts, dtype=float)
        if volts.shape != (len(self.outputs),):
            raise ValueError(f'{volts.size} output voltages for '
                             f'{len(self.outputs)} channels')
        self._write_values(self._out_runs, self._out_scale.to_counts(volts))
        self._ok()

    def arm_watchdog(self, safe_volts: np.ndarray) -> bool:
        """Write each output's fallback value, then the watchdog time."""
        wd = self.config.watchdog
        if not wd.enabled:
            return False
        safe = self._out_scale.to_counts(np.asarray(safe_volts, dtype=float))
        runs = register_runs(wd.safe_registers, self.config.width, _MAX_WRITE)
        self._write_values(runs, safe)
        ticks = int(round(wd.time_s / wd.time_unit_s))
        self._checked(f'writing watchdog time register {wd.time_register}',
                      lambda c: c.write_registers(
                          wd.time_register, [ticks],
                          device_id=self.config.device_id))
        return True

    def _write_values(self, runs, counts: np.ndarray) -> None:
        for start, count, idx in runs:
            regs = self._encode(counts[idx])
            self._checked(
                f'writing holding registers {start}..{start + count - 1}',
                lambda c, s=start, r=regs: c.write_registers(
                    s, r, device_id=self.config.device_id))

    # -- registers <-> counts -----------------------------------------------------
    def _datatype(self):
        from pymodbus.client import ModbusTcpClient
        return getattr(ModbusTcpClient.DATATYPE, self.config.data_type.upper())

    def _decode(self, registers: Sequence[int]) -> np.ndarray:
        from pymodbus.client import ModbusTcpClient
        width = self.config.width
        out = []
        for k in range(0, len(registers), width):
            out.append(ModbusTcpClient.convert_from_registers(
                list(registers[k:k + width]), self._datatype(),
                word_order=self.config.word_order))
        return np.asarray(out, dtype=float)

    def _encode(self, counts: np.ndarray) -> list:
        from pymodbus.client import ModbusTcpClient
        regs = []
        floating = self.config.data_type == 'float32'
        for c in counts:
            value = float(c) if floating else int(round(float(c)))
            regs += ModbusTcpClient.convert_to_registers(
                value, self._datatype(), word_order=self.config.word_order)
        return regs


def _short(exc: Exception) -> str:
    """pymodbus's message without its "Modbus Error: [Connection] Client
    host:port:" prefix."""
    text = str(exc).strip() or type(exc).__name__
    text = re.sub(r'^Modbus Error:\s*', '', text)
    text = re.sub(r'^\[[A-Za-z ]+\]\s*', '', text)
    text = re.sub(r'^Modbus\w*Client\s+\S+:\d+:?\s*', '', text)
    return text[:1].lower() + text[1:]
