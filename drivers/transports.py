"""In-memory transports: a byte link with delivery times, and the CAN bus factory.

``MemoryByteLink`` stands in for a serial line in the lockstep simulation: the
writer (a simulated device) queues bytes with the time their last byte reaches
the receiver (device latency plus serialization at the configured baud rate),
and the reader (a driver) takes whatever has arrived by the loop time it passes
in.  Real serial ports (pyserial on a pty or a USB adapter) have the same
``read(now) -> bytes`` shape.

CAN uses python-can itself: ``open_can_bus`` builds a ``can.Bus`` from an
interface name and channel (``virtual`` in process for tests and simulation;
``slcan``/``socketcan`` on the boat).
"""

from __future__ import annotations

from collections import deque
from typing import Protocol

import can


class ByteSource(Protocol):
    def read(self, now: float) -> bytes: ...


class MemoryByteLink:
    """A one-way byte pipe whose chunks become readable at their delivery time."""

    def __init__(self) -> None:
        self._chunks: deque[tuple[float, bytes]] = deque()
        self.bytes_written = 0

    def write(self, data: bytes, deliver_at: float) -> None:
        self._chunks.append((deliver_at, data))
        self.bytes_written += len(data)

    def read(self, now: float) -> bytes:
        chunks = self._chunks
        if not chunks or chunks[0][0] > now:
            return b""
        out = []
        while chunks and chunks[0][0] <= now:
            out.append(chunks.popleft()[1])
        return b"".join(out)

    def pending(self) -> int:
        return len(self._chunks)


def open_can_bus(interface: str, channel: str, bitrate: int | None = None, **kwargs: object) -> can.BusABC:
    """A python-can bus; ``virtual`` needs no hardware.  Errors name the interface and channel."""
    try:
        if bitrate is not None and interface != "virtual":
            return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise OSError(f"CAN interface {interface!r} channel {channel!r}: {exc}") from exc
