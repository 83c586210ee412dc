"""Stand-ins for the driver's hardware, speaking the real protocols on loopback.

For the tests and for bench work without a rig; the driver is never tested
against a mock of its own code:

* :class:`IoModuleEmulator`: **pymodbus's own Modbus/TCP server** with a
  register datastore standing in for an analog I/O module: input registers
  the test sets (potentiometer and force-amplifier counts), holding
  registers the driver writes (valve outputs), a log of every write with
  its arrival time, and an emulation of the module's **output watchdog**
  (when no request has arrived for the watchdog time, the outputs are set
  to the fallback values the driver programmed; any request restarts it).
* :class:`RdtResponder`: an ATI Net F/T in miniature on UDP: answers the
  RDT request (header 0x1234; command 2 starts streaming, 0 stops) with
  36-byte records (rdt_sequence, ft_sequence, status, Fx..Tz as int32
  big-endian) at a fixed rate.  Its packing is written here from the
  protocol description, independently of :mod:`pneubot_driver.rdt_backend`.

Both run in a thread of their own and must be stopped (they are context
managers).  No ROS here.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

__all__ = ['free_port', 'RegisterWrite', 'IoModuleEmulator', 'RdtResponder']


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    """A port on 127.0.0.1 that nothing listens on just now."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class RegisterWrite:
    """One write request as the module saw it."""

    t_s: float          # time.monotonic() at arrival
    address: int        # first holding register
    values: tuple       # register values (uint16)


class IoModuleEmulator:
    """An analog I/O module on Modbus/TCP: pymodbus's server and a datastore.

    Parameters
    ----------
    n_input_registers, n_holding_registers : int
        Size of the input-register block (addresses 0..n-1, function code 4)
        and of the holding-register block (function codes 3, 6, 16).
    watchdog : tuple, optional
        ``(time_register, time_unit_s, safe_registers, output_registers)``:
        emulate the module's output watchdog.  Armed once ``time_register``
        holds a nonzero value; when no request arrived for that many
        ``time_unit_s``, each ``output_registers[i]`` is set to the value in
        ``safe_registers[i]``.
    port : int, optional
        TCP port on 127.0.0.1 (default: a free one).
    """

    def __init__(self, n_input_registers: int = 16,
                 n_holding_registers: int = 64,
                 watchdog: Optional[tuple] = None,
                 port: Optional[int] = None) -> None:
        self.port = port or free_port()
        self.host = '127.0.0.1'
        self._n_in = int(n_input_registers)
        self._n_hold = int(n_holding_registers)
        self._watchdog = watchdog
        self._input = [0] * self._n_in
        self._holding = [0] * self._n_hold
        self._lock = threading.Lock()
        self.writes: list = []
        self.requests = 0
        self.last_request_s: Optional[float] = None
        self.watchdog_trips: list = []
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._server = None
        self._thread: Optional[threading.Thread] = None
        self._internal = False
        logging.getLogger('pymodbus').setLevel(logging.CRITICAL)

    # -- life cycle -----------------------------------------------------------------
    def start(self, timeout_s: float = 5.0) -> 'IoModuleEmulator':
        """Start serving (again, after :meth:`stop`, with the same registers)."""
        if self._thread is not None:
            raise RuntimeError('emulator already running')
        ready = threading.Event()
        failure: list = []
        self._thread = threading.Thread(target=self._serve, args=(ready, failure),
                                        name=f'modbus emulator :{self.port}',
                                        daemon=True)
        self._thread.start()
        if not ready.wait(timeout_s) or failure:
            self.stop()
            raise RuntimeError(f'modbus emulator on port {self.port} did not '
                               f'start: {failure[0] if failure else "timeout"}')
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop serving; open connections are closed (the link drops)."""
        loop, thread = self._loop, self._thread
        if loop is not None and thread is not None and thread.is_alive():
            fut = asyncio.run_coroutine_threadsafe(self._shutdown(), loop)
            try:
                fut.result(timeout_s)
            except Exception:  # noqa: BLE001 - stopping regardless
                pass
            loop.call_soon_threadsafe(loop.stop)
        if thread is not None:
            thread.join(timeout_s)
        self._thread = None
        self._loop = None
        self._server = None

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def __enter__(self) -> 'IoModuleEmulator':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- registers, from the test's side ------------------------------------------
    def set_inputs(self, address: int, values: Sequence[int]) -> None:
        """Set input registers (uint16 values) from ``address`` on."""
        with self._lock:
            for k, v in enumerate(values):
                self._input[address + k] = int(v) & 0xFFFF

    def set_input_counts(self, address: int, counts: Sequence[int]) -> None:
        """Set int16 counts (two's complement) at consecutive registers."""
        self.set_inputs(address, [int(c) & 0xFFFF for c in counts])

    def holding(self, address: int, count: int = 1) -> list:
        """Current holding registers (uint16)."""
        with self._lock:
            return list(self._holding[address:address + count])

    def holding_int16(self, address: int, count: int = 1) -> list:
        return [v - 65536 if v >= 32768 else v for v in self.holding(address, count)]

    def writes_to(self, address: int, since_s: float = -np.inf) -> list:
        """(t_s, value) of every write that covered ``address`` (uint16)."""
        out = []
        with self._lock:
            writes = list(self.writes)
        for w in writes:
            if w.t_s >= since_s and w.address <= address < w.address + len(w.values):
                out.append((w.t_s, w.values[address - w.address]))
        return out

    # -- server ---------------------------------------------------------------------
    def _serve(self, ready: threading.Event, failure: list) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        asyncio.set_event_loop(loop)
        try:
            loop.run_until_complete(self._start_server(ready, failure))
            if not failure:
                loop.run_forever()
        finally:
            pending = asyncio.all_tasks(loop)
            for task in pending:
                task.cancel()
            if pending:
                loop.run_until_complete(asyncio.gather(*pending,
                                                       return_exceptions=True))
            loop.close()

    async def _start_server(self, ready: threading.Event, failure: list) -> None:
        from pymodbus.server import ModbusTcpServer
        from pymodbus.simulator import DataType, SimData, SimDevice
        with self._lock:
            holding = list(self._holding)
            inputs = list(self._input)
        device = SimDevice(
            id=0,
            simdata=([SimData(0, values=[False] * 16, datatype=DataType.BITS)],
                     [SimData(0, values=[False] * 16, datatype=DataType.BITS)],
                     [SimData(0, values=holding, datatype=DataType.REGISTERS)],
                     [SimData(0, values=inputs, datatype=DataType.REGISTERS)]),
            action=self._action)
        try:
            self._server = ModbusTcpServer(device, address=(self.host, self.port))
            await self._server.serve_forever(background=True)
        except Exception as exc:  # noqa: BLE001 - reported to start()
            failure.append(repr(exc))
            ready.set()
            return
        if self._watchdog is not None:
            asyncio.get_running_loop().create_task(self._watch())
        ready.set()

    async def _shutdown(self) -> None:
        if self._server is not None:
            await self._server.shutdown()

    async def _action(self, func_code: int, start_address: int, address: int,
                      count: int, registers: list, set_values) -> None:
        """Called by the server for every request, with the live block."""
        now = time.monotonic()
        with self._lock:
            self.requests += 1
            self.last_request_s = now
            if func_code == 4:
                # Inputs live in our list; hand the server the current values.
                registers[address - start_address:address - start_address + count] = \
                    self._input[address:address + count]
            elif func_code in (3, 6, 16):
                # Our list is the truth (the watchdog may have changed it).
                registers[:self._n_hold] = self._holding
                if set_values:
                    values = [int(v) for v in set_values]
                    self._holding[address:address + len(values)] = values
                    self.writes.append(RegisterWrite(now, address, tuple(values)))
        return None

    async def _watch(self) -> None:
        time_reg, unit_s, safe_regs, out_regs = self._watchdog
        tripped = False
        while True:
            await asyncio.sleep(0.005)
            with self._lock:
                ticks = self._holding[time_reg]
                last = self.last_request_s
                if ticks == 0 or last is None:
                    continue
                silent = time.monotonic() - last
                if silent <= ticks * unit_s:
                    tripped = False
                    continue
                if tripped:
                    continue
                for s, o in zip(safe_regs, out_regs):
                    self._holding[o] = self._holding[s]
                tripped = True
                self.watchdog_trips.append((time.monotonic(), silent))


class RdtResponder:
    """A Net F/T sensor's RDT interface on 127.0.0.1 (UDP).

    Parameters
    ----------
    rate_hz : float
        Records per second while streaming.
    port : int, optional
        UDP port (default: a free one; the real sensor uses 49152).

    Attributes
    ----------
    counts : numpy.ndarray of int
        (Fx, Fy, Fz, Tx, Ty, Tz) in counts, sent in every record; set it.
    status : int
        Status word sent in every record.
    requests : list of (command, sample_count)
    silent : bool
        Set True to stop sending (a sensor unplugged).
    seq_step : int
        Increment of ``rdt_sequence`` per record sent (2 emulates every
        other record lost on the way).
    """

    def __init__(self, rate_hz: float = 500.0, port: Optional[int] = None) -> None:
        self.port = port or free_port(socket.SOCK_DGRAM)
        self.host = '127.0.0.1'
        self.period_s = 1.0 / float(rate_hz)
        self.counts = np.zeros(6, dtype=np.int64)
        self.status = 0
        self.requests: list = []
        self.sent = 0
        self.silent = False     # True: stop answering (sensor unplugged)
        self.seq_step = 1       # rdt_sequence increment (2: every other record lost)
        self._sock: Optional[socket.socket] = None
        self._thread: Optional[threading.Thread] = None
        self._stop = threading.Event()

    def start(self) -> 'RdtResponder':
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind((self.host, self.port))
        self._sock.settimeout(0.0)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True,
                                        name=f'rdt responder :{self.port}')
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self._sock is not None:
            self._sock.close()
        self._thread = None
        self._sock = None

    def __enter__(self) -> 'RdtResponder':
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        client = None
        remaining = 0       # records left; -1: until told to stop
        rdt_seq = 0
        ft_seq = 1000
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                data, addr = self._sock.recvfrom(64)
            except (BlockingIOError, socket.timeout):
                data = None
            except OSError:
                return
            if data is not None and len(data) == 8:
                header, command, count = struct.unpack('>HHI', data)
                if header == 0x1234:
                    self.requests.append((command, count))
                    if command == 2:
                        client, remaining = addr, (count or -1)
                        next_t = time.monotonic()
                    elif command == 0:
                        remaining = 0
            now = time.monotonic()
            if client is not None and remaining != 0 and not self.silent \
                    and now >= next_t:
                rdt_seq = (rdt_seq + self.seq_step) & 0xFFFFFFFF
                ft_seq = (ft_seq + 7) & 0xFFFFFFFF
                record = struct.pack('>3I6i', rdt_seq, ft_seq, self.status,
                                     *[int(c) for c in self.counts])
                try:
                    self._sock.sendto(record, client)
                    self.sent += 1
                except OSError:
                    pass
                if remaining > 0:
                    remaining -= 1
                next_t += self.period_s
                if next_t < now:
                    next_t = now + self.period_s
            self._stop.wait(min(0.001, max(0.0, next_t - time.monotonic())))
