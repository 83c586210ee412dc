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

A real module or sensor answers in its own time, whatever the computer that
tests it is doing.  A thread of a busy test process answers only when that
process's interpreter lets it (one GIL, shared with the test's executors), so
the graph tests serve them from a process of their own, at a real-time
priority above the control processes where the OS allows it:
:class:`StandInProcess` (``StandInProcess(IoModuleEmulator, watchdog=...)``)
forwards attribute reads, writes and method calls to the stand-in in its
process.
"""

from __future__ import annotations

import asyncio
import logging
import socket
import struct
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

__all__ = ['free_port', 'RegisterWrite', 'IoModuleEmulator', 'RdtResponder', 'StandInProcess',
           'HARDWARE_PRIORITY']

# SCHED_FIFO priority of a stand-in's process: above the control processes (50), as hardware
# answers whatever the computer does.
HARDWARE_PRIORITY = 60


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
        self._gap: Optional[float] = None
        self.stall: Optional[tuple] = None
        self.held: list = []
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

    def warm_up(self, timeout_s: float = 2.0) -> None:
        """Serve one read of each block to a client of our own, then forget it.

        A fresh process runs the server's request path for the first time on the first
        request, slowly (tens of ms: first imports and allocations); a driver's first read
        at configure would then time out on a stand-in where a real module answers at once.
        """
        from pymodbus.client import ModbusTcpClient
        client = ModbusTcpClient(self.host, port=self.port, timeout=timeout_s)
        try:
            if client.connect():
                client.read_input_registers(0, count=self._n_in)
                client.read_holding_registers(0, count=self._n_hold)
        finally:
            client.close()
        with self._lock:
            self.requests = 0
            self.last_request_s = None

    def stop_answering(self, gap_s: float) -> None:
        """A module that stops answering for ``gap_s`` (a bus stall, a busy module).

        The first input-register read that arrives afterwards starts the stall
        ``stall = (t0, t0 + gap_s)``: every request arriving in it is held and answered at its
        end (``held``: arrival, function code, time answered, each as time.monotonic()).
        """
        with self._lock:
            self.stall, self.held, self._gap = None, [], float(gap_s)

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
            if self._gap is not None and self.stall is None and func_code == 4:
                self.stall = (now, now + self._gap)
                self._gap = None
            stall = self.stall
        if stall is not None and stall[0] <= now < stall[1]:
            await asyncio.sleep(stall[1] - now)
            with self._lock:
                self.held.append((now, func_code, time.monotonic()))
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

    def set_counts(self, counts: Sequence[int]) -> None:
        """(Fx, Fy, Fz, Tx, Ty, Tz) in counts, sent from the next record on."""
        values = np.asarray(counts, dtype=np.int64)
        if values.shape != (6,):
            raise ValueError(f'counts = {counts!r}: six integers (Fx, Fy, Fz, Tx, Ty, Tz) expected')
        self.counts = values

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


class StandInProcess:
    """A stand-in (:class:`IoModuleEmulator`, :class:`RdtResponder`) in a process of its own.

    ``StandInProcess(IoModuleEmulator, watchdog=wd)`` builds ``IoModuleEmulator(watchdog=wd)``
    in a new process (a fresh interpreter), and this object then stands for it: attribute reads and writes
    and method calls go to it through a pipe (``emu.holding(0, 6)``, ``rdt.silent = True``;
    in-place changes of a returned value, such as ``rdt.counts[:] = ...``, do not travel: use
    the stand-in's setters).  :meth:`start` and :meth:`stop` are the stand-in's own (serve, stop
    serving: the registers stay); :meth:`close` ends the process, and so does leaving a
    ``with`` block.  The process runs at SCHED_FIFO ``priority`` where the OS allows it.
    Times the stand-ins record are ``time.monotonic()``, one clock for every process.
    """

    def __init__(self, cls, *args, priority: Optional[int] = HARDWARE_PRIORITY, **kwargs) -> None:
        # A fresh interpreter (not fork: the test process has DDS threads), on a socket pair.
        ours, theirs = socket.socketpair()
        code = 'from pneubot_driver.testing import _serve_stand_in; _serve_stand_in(%d)' % theirs.fileno()
        process = subprocess.Popen([sys.executable, '-c', code], pass_fds=(theirs.fileno(),))
        theirs.close()
        conn = Connection(ours.detach())
        self.__dict__.update(_cls=cls, _conn=conn, _lock=threading.Lock(), _closed=False,
                             _process=process)
        try:
            conn.send((cls, args, kwargs, priority))
            if not conn.poll(20.0):
                raise RuntimeError('its process did not come up within 20 s')
            status, value = conn.recv()
        except (EOFError, OSError, RuntimeError) as exc:
            self.close()
            raise RuntimeError(f'{cls.__name__} stand-in: {exc or "its process ended"} '
                               f'(exit code {process.poll()})') from None
        if status != 'ok':
            self.close()
            raise RuntimeError(f'{cls.__name__} stand-in could not be built: {value}')

    def _ask(self, op: str, name: str, payload=None):
        with self._lock:
            if self._closed:
                raise RuntimeError(f'{self._cls.__name__} stand-in: its process was closed')
            self._conn.send((op, name, payload))
            if not self._conn.poll(20.0):
                raise RuntimeError(f'{self._cls.__name__} stand-in: no answer to {op} {name} '
                                   'within 20 s')
            status, value = self._conn.recv()
        if status == 'error':
            raise value
        return value

    def __getattr__(self, name: str):
        if name.startswith('__'):
            raise AttributeError(name)
        value = self._ask('get', name)
        if value is _Method:
            return lambda *a, **kw: self._ask('call', name, (a, kw))
        return value

    def __setattr__(self, name: str, value) -> None:
        self._ask('set', name, value)

    def start(self, *args, **kwargs) -> 'StandInProcess':
        """Serve again after :meth:`stop` (same port, same registers)."""
        self._ask('call', 'start', (args, kwargs))
        return self

    def stop(self, *args, **kwargs) -> None:
        """Stop serving; the process and the stand-in's state stay."""
        self._ask('call', 'stop', (args, kwargs))

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the stand-in and end its process (idempotent)."""
        if self._closed:
            return
        with self._lock:
            self.__dict__['_closed'] = True
            try:
                self._conn.send(('close', '', None))
            except (OSError, ValueError):
                pass
            try:
                self._process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(timeout_s)
            self._conn.close()

    def __enter__(self) -> 'StandInProcess':
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Method:
    """Marker: the attribute asked for is a method (called through the pipe)."""


def _serve_stand_in(fd: int) -> None:
    """The stand-in's process: build and start it, then answer the pipe until told to close."""
    conn = Connection(fd)
    cls, args, kwargs, priority = conn.recv()
    if priority:
        from pneubot_common.realtime import make_realtime
        make_realtime(priority, lock_memory=False)     # threads started below inherit it
    try:
        obj = cls(*args, **kwargs)
        obj.start()
        if hasattr(obj, 'warm_up'):
            obj.warm_up()
    except Exception as exc:  # noqa: BLE001 - reported to the parent
        conn.send(('error', repr(exc)))
        return
    conn.send(('ok', None))
    try:
        while True:
            try:
                op, name, payload = conn.recv()
            except (EOFError, OSError):
                break
            if op == 'close':
                break
            try:
                if op == 'get':
                    value = getattr(obj, name)
                    value = _Method if callable(value) else value
                elif op == 'set':
                    setattr(obj, name, payload)
                    value = None
                else:
                    a, kw = payload
                    value = getattr(obj, name)(*a, **kw)
                    value = None if value is obj else value
                conn.send(('ok', value))
            except Exception as exc:  # noqa: BLE001 - raised again in the parent
                try:
                    conn.send(('error', exc))
                except Exception:  # noqa: BLE001 - an exception that does not pickle
                    conn.send(('error', RuntimeError(repr(exc))))
    finally:
        obj.stop()
