"""ATI Net F/T force/torque sensor over RDT (Raw Data Transfer, UDP).

Protocol (ATI Industrial Automation, *Net F/T Installation and Operation
Manual*, 9620-05-NET FT, section "UDP Interface Using RDT"): the client
sends an 8-byte request to UDP port 49152,

==========  ======  ===================================================
field       type    value
==========  ======  ===================================================
header      uint16  0x1234
command     uint16  2 = start high-speed real-time streaming, 0 = stop
count       uint32  records to send, 0 = until told to stop
==========  ======  ===================================================

and the sensor answers with 36-byte records, all fields big-endian,

==============  ======  =================================================
rdt_sequence    uint32  counts the RDT records sent since start-up
ft_sequence     uint32  the sensor's internal sample number
status          uint32  system status word; 0 when healthy
Fx Fy Fz        int32   force, counts
Tx Ty Tz        int32   torque, counts
==============  ======  =================================================

The scaling is *not* in the records: the counts per force unit (N) and per
torque unit (N*m) are read off the sensor's own configuration page and
set in ``config/driver.yaml`` (``rdt.counts_per_force``,
``rdt.counts_per_torque``), so

.. math:: F = c_F / \\mathrm{cpf}, \\qquad T = c_T / \\mathrm{cpt}

:meth:`RdtBackend.read` never waits: it drains the socket and keeps the
newest record, counting records lost (gaps in ``rdt_sequence``).  A sensor
silent for ``rdt.timeout`` raises :class:`~pneubot_driver.backend.BackendError`.
"""

from __future__ import annotations

import select
import socket
import struct
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from pneubot_common.checks import is_finite_number
from pneubot_driver.backend import BackendError, ForceBackend, ForceSample
from pneubot_driver.errors import DriverConfigError

__all__ = ['RDT_PORT', 'RDT_HEADER', 'CMD_STOP', 'CMD_START_REALTIME',
           'RECORD_SIZE', 'RdtConfig', 'RdtRecord', 'rdt_request',
           'parse_record', 'RdtBackend']

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START_REALTIME = 0x0002
_REQUEST = struct.Struct('>HHI')
_RECORD = struct.Struct('>3I6i')
RECORD_SIZE = _RECORD.size   # 36 bytes


@dataclass(frozen=True)
class RdtRecord:
    """One decoded RDT record (counts, not yet scaled)."""

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple    # Fx, Fy, Fz, Tx, Ty, Tz


def rdt_request(command: int, count: int = 0) -> bytes:
    """The 8-byte RDT request: header 0x1234, ``command``, ``count``."""
    return _REQUEST.pack(RDT_HEADER, command, count)


def parse_record(data: bytes) -> RdtRecord:
    """Decode one 36-byte record; ValueError for any other length."""
    if len(data) != RECORD_SIZE:
        raise ValueError(f'RDT record of {len(data)} bytes: expected {RECORD_SIZE}')
    fields = _RECORD.unpack(data)
    return RdtRecord(fields[0], fields[1], fields[2], tuple(fields[3:]))


@dataclass
class RdtConfig:
    """Address and scaling of a Net F/T sensor; field ``x`` is ``rdt.x``."""

    host: str = '127.0.0.1'
    port: int = RDT_PORT
    counts_per_force: float = 1000000.0
    counts_per_torque: float = 1000000.0
    timeout_s: float = 0.1
    status_error_mask: int = 0xFFFFFFFF

    def validate(self) -> None:
        """Raise :class:`DriverConfigError` naming the parameter."""
        if not isinstance(self.host, str) or not self.host.strip():
            raise DriverConfigError(f'rdt.host = {self.host!r}: allowed a host '
                                    'name or address')
        if isinstance(self.port, bool) or not isinstance(self.port, int) or \
                not 1 <= self.port <= 65535:
            raise DriverConfigError(f'rdt.port = {self.port!r}: allowed integer '
                                    'range [1, 65535]')
        for name, unit in (('counts_per_force', 'counts/N'),
                           ('counts_per_torque', 'counts/(N*m)')):
            value = getattr(self, name)
            if isinstance(value, bool) or not (is_finite_number(value) and 0.0 < float(value) <= 1e9):
                raise DriverConfigError(
                    f'rdt.{name} = {value!r} {unit}: allowed range (0, 1e9] '
                    f'{unit} (from the sensor\'s configuration page)')
        if isinstance(self.timeout_s, bool) or not is_finite_number(self.timeout_s) or \
                not 0.001 <= self.timeout_s <= 5.0:
            raise DriverConfigError(f'rdt.timeout = {self.timeout_s!r} s: allowed '
                                    'range [0.001, 5] s')
        m = self.status_error_mask
        if isinstance(m, bool) or not isinstance(m, int) or not 0 <= m <= 0xFFFFFFFF:
            raise DriverConfigError(f'rdt.status_error_mask = {m!r}: allowed '
                                    'integer range [0, 4294967295]')


class RdtBackend(ForceBackend):
    """Stream a Net F/T sensor's records over UDP and scale them to N, N*m.

    Attributes
    ----------
    lost : int
        Records missed, from gaps in ``rdt_sequence``.
    flagged : int
        Records whose status word had a bit of ``status_error_mask`` set.
    """

    def __init__(self, config: RdtConfig) -> None:
        super().__init__()
        config.validate()
        self.config = config
        self._sock: Optional[socket.socket] = None
        self._last: Optional[ForceSample] = None
        self._last_rx_s: Optional[float] = None
        self._seq: Optional[int] = None
        self.lost = 0
        self.flagged = 0
        self._scale = np.array([config.counts_per_force] * 3 +
                               [config.counts_per_torque] * 3, dtype=float)

    @property
    def device(self) -> str:
        return f'rdt {self.config.host}:{self.config.port}'

    def open(self, timeout_s: float) -> None:
        """Start streaming and wait for the first record."""
        self.close()
        cfg = self.config
        try:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            # connect(): only the sensor's datagrams are received, and an
            # ICMP "port unreachable" shows as ConnectionRefusedError.
            sock.connect((cfg.host, cfg.port))
            sock.send(rdt_request(CMD_START_REALTIME, 0))
        except OSError as exc:
            raise self._fail(f'cannot start streaming ({exc.strerror or exc})') \
                from None
        self._sock = sock
        self._last = None
        self._last_rx_s = None
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise self._fail(f'did not answer within {timeout_s:g} s '
                                 '(no RDT record after "start streaming")')
            ready, _, _ = select.select([sock], [], [], left)
            if not ready:
                continue
            try:
                if self._drain() is not None:
                    break
            except BackendError as exc:
                raise BackendError(self.device, f'did not answer ({exc.reason})') \
                    from None
        self.health.connected = True
        self.health.reason = ''

    def close(self) -> None:
        sock, self._sock = self._sock, None
        if sock is not None:
            try:
                sock.send(rdt_request(CMD_STOP, 0))
            except OSError:
                pass
            sock.close()
        self.health.connected = False
        self._seq = None

    def read(self) -> Optional[ForceSample]:
        if self._sock is None:
            raise self._fail('not connected')
        sample = self._drain()
        now = time.monotonic()
        if sample is None and self._last_rx_s is not None and \
                now - self._last_rx_s > self.config.timeout_s:
            raise self._fail(f'no record for {1e3 * (now - self._last_rx_s):.0f} '
                             f'ms (timeout {1e3 * self.config.timeout_s:.0f} ms)')
        return self._last

    def _drain(self) -> Optional[ForceSample]:
        """Read every pending datagram; return the newest sample, if any."""
        newest = None
        while True:
            try:
                data = self._sock.recv(512)
            except BlockingIOError:
                break
            except OSError as exc:
                raise self._fail(f'receive failed ({exc.strerror or exc})') from None
            t = time.monotonic()
            try:
                record = parse_record(data)
            except ValueError:
                continue  # not a record (another packet type): ignore
            if self._seq is not None:
                gap = (record.rdt_sequence - self._seq) & 0xFFFFFFFF
                if gap == 0 or gap > 0x7FFFFFFF:
                    continue  # duplicate or reordered
                self.lost += gap - 1
            self._seq = record.rdt_sequence
            ok = (record.status & self.config.status_error_mask) == 0
            if not ok:
                self.flagged += 1
            wrench = np.asarray(record.counts, dtype=float) / self._scale
            newest = ForceSample(t_s=t, wrench=wrench, ok=ok, status=record.status,
                                 sequence=record.rdt_sequence)
            self._last_rx_s = t
            self._ok()
        if newest is not None:
            self._last = newest
        return newest
