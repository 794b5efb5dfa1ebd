"""A wrist force/torque sensor over ATI's Net F/T "RDT" protocol (UDP port 49152), the interface of ATI's
Net F/T and NETrs boxes and of several other vendors' Ethernet F/T sensors; what `franka_fr3` reads
instead of libfranka's joint-torque estimate when `ft_sensor=netft:HOST` is given (docs/robots.md).

The protocol (ATI Net F/T manual, "UDP interface using RDT"), big-endian throughout:
request, 8 bytes: uint16 header 0x1234, uint16 command (0 stop, 2 start real-time streaming),
uint32 sample count (0: until stopped); record, 36 bytes: uint32 rdt_sequence, uint32 ft_sequence,
uint32 status, int32 Fx Fy Fz Tx Ty Tz in counts (the sensor's calibration gives the counts per N and
per N m). The box streams at its own rate (up to 7 kHz); `read()` drains the socket and returns the
newest record, so a 100 Hz loop always gets the latest wrench, never a backlog.
"""

from __future__ import annotations

import contextlib
import socket
import struct
import time

import numpy as np
import numpy.typing as npt

from hapticlog.errors import HapticlogError

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0
CMD_START_STREAMING = 2
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")


class SensorFault(HapticlogError):
    """The F/T sensor stopped sending, or reports an error status."""


def parse_address(spec: str) -> tuple[str, int]:
    """`netft:HOST[:PORT]` as (host, port)."""
    kind, _, rest = spec.partition(":")
    host, _, port = rest.partition(":")
    if kind != "netft" or not host:
        raise HapticlogError(f"ft_sensor={spec!r}: expected netft:HOST or netft:HOST:PORT (an ATI Net F/T box)")
    try:
        return host, int(port) if port else RDT_PORT
    except ValueError:
        raise HapticlogError(f"ft_sensor={spec!r}: the port must be a number") from None


class NetFT:
    """Streaming reader of one Net F/T box: `start()`, then `read()` per control tick, `stop()`."""

    def __init__(
        self, host: str, port: int = RDT_PORT, counts_per_force: float = 1e6, counts_per_torque: float = 1e6
    ) -> None:
        self.address = (host, port)
        self.scale = np.array([1 / counts_per_force] * 3 + [1 / counts_per_torque] * 3)
        self._sock: socket.socket | None = None
        self._last: npt.NDArray[np.float64] | None = None
        self._last_time = 0.0

    def start(self, timeout: float = 1.0) -> None:
        """Ask for streaming and wait for the first record (a wrong address fails here, in `timeout`)."""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(self.address)
        self._sock.send(REQUEST.pack(RDT_HEADER, CMD_START_STREAMING, 0))
        self._sock.settimeout(timeout)
        try:
            self._take(self._sock.recv(RECORD.size))
        except OSError as err:  # timeout, or ICMP port unreachable on loopback
            self.stop()
            raise SensorFault(
                f"Net F/T at {self._where()}: no data within {timeout:g} s ({err or 'timeout'})"
            ) from None
        self._sock.setblocking(False)

    def read(self, stale_after: float = 0.05) -> npt.NDArray[np.float64]:
        """The newest wrench (N, N m, sensor frame); a SensorFault when nothing arrived for `stale_after` s."""
        if self._sock is None:
            raise SensorFault(f"Net F/T at {self._where()} is not streaming")
        newest = None
        while True:  # the backlog since the last tick: only the newest record counts
            try:
                newest = self._sock.recv(RECORD.size)
            except BlockingIOError:
                break
            except OSError as err:
                raise SensorFault(f"Net F/T at {self._where()}: {err}") from None
        if newest is not None:
            self._take(newest)
        if time.monotonic() - self._last_time > stale_after:
            raise SensorFault(
                f"Net F/T at {self._where()}: no data for {stale_after * 1000:.0f} ms; the sensor stopped"
            )
        assert self._last is not None
        return self._last

    def stop(self) -> None:
        if self._sock is None:
            return
        with contextlib.suppress(OSError):  # the box is gone already: nothing to stop
            self._sock.send(REQUEST.pack(RDT_HEADER, CMD_STOP, 0))
        self._sock.close()
        self._sock = None

    def _take(self, data: bytes) -> None:
        if len(data) != RECORD.size:
            raise SensorFault(f"Net F/T at {self._where()}: a {len(data)}-byte record, expected {RECORD.size}")
        _, _, status, *counts = RECORD.unpack(data)
        if status != 0:
            raise SensorFault(
                f"Net F/T at {self._where()}: the sensor reports status 0x{status:08x} (see its web page)"
            )
        self._last = np.asarray(counts, dtype=float) * self.scale
        self._last_time = time.monotonic()

    def _where(self) -> str:
        return f"{self.address[0]}:{self.address[1]}"
