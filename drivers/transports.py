"""Transports: the byte-link protocol, the in-memory byte link, reconnect bookkeeping, the CAN bus factory.

``ByteSource`` is what a byte driver (GPS, gyro) reads: ``read(now) -> bytes``,
whatever has arrived, never blocking.  Backends:

* ``MemoryByteLink`` (here) stands in for a serial line in the lockstep
  simulation: the writer (a simulated device) queues bytes with the time their
  last byte reaches the receiver (device latency plus serialization at the
  configured baud rate), and the reader (a driver) takes whatever has arrived
  by the loop time it passes in.
* ``drivers.serial_link.SerialByteLink``: a real serial port (pyserial: a USB
  adapter, a pty, ``loop://``) that reconnects by itself.

A transport that can fail without raising reports it through two optional
attributes the drivers pick up into their health (``drivers.ports.PortBase``):
``error`` (``str`` naming the port while it is down, else ``None``) and
``faults`` (a ``Counter`` of what went wrong, by reason).  ``Reconnecting`` is
the shared bookkeeping of the two reconnecting transports (serial and CAN):
state, error, counters, and an exponential back-off between open attempts so a
missing device is retried without hammering it and without blocking the loop.

A device is opened exclusively: the serial link with pyserial's ``exclusive=True``
and the SLCAN adapter with ``lock_exclusive`` on its fd, the same advisory ``flock``,
so a second process (another core) cannot open it.  A device another process holds
raises ``DeviceInUse``; ``Reconnecting`` counts it as ``faults["in_use"]``, sets
``in_use`` and retries with the back-off like any failed open.

CAN has its own module, ``drivers.can_link`` (python-can buses, opened
non-blocking, and the reconnecting bus).  ``write_nonblocking`` is the one
non-blocking ``os.write`` used by every fd writer (serial link, SLCAN, simulated
wire devices).
"""

from __future__ import annotations

import errno
import fcntl
import os
from collections import Counter, deque
from typing import Callable, Protocol

from mypy_extensions import mypyc_attr


CONNECTING, OK, ERROR, CLOSED = "connecting", "ok", "error", "closed"


class ByteSource(Protocol):
    """What a byte driver reads: the bytes that have arrived by ``now``, never blocking."""

    def read(self, now: float) -> bytes: ...


class MemoryByteLink:
    """A one-way byte pipe whose chunks become readable at their delivery time.

    ``close()`` drops what is queued and ignores writes until ``open()``, as a
    closed serial port hears nothing; a new link is open.
    """

    def __init__(self) -> None:
        self._chunks: deque[tuple[float, bytes]] = deque()
        self.bytes_written = 0
        self.bytes_dropped = 0
        self.is_open = True

    def write(self, data: bytes, deliver_at: float) -> None:
        if not self.is_open:
            self.bytes_dropped += len(data)
            return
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

    def open(self) -> None:
        self.is_open = True

    def close(self) -> None:
        self.is_open = False
        self.bytes_dropped += sum(len(data) for _, data in self._chunks)
        self._chunks.clear()


_WOULD_BLOCK = (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR)


def write_nonblocking(fd: int, data: bytes | bytearray | memoryview) -> int:
    """One ``os.write`` on a non-blocking fd: the bytes it took, 0 when it would block.

    Other OS errors (EIO of a hung-up tty, EPIPE, EBADF...) propagate as ``OSError``.
    """
    try:
        return os.write(fd, data)
    except OSError as exc:
        if exc.errno in _WOULD_BLOCK:
            return 0
        raise


@mypyc_attr(native_class=False)  # mypyc compiles no subclass of a builtin exception as a native class
class DeviceInUse(OSError):
    """The device's exclusive lock is held by another process (another core on the same device?)."""

    def __init__(self, device: str) -> None:
        super().__init__(errno.EBUSY, "in use by another process")
        self.device = device

    def __str__(self) -> str:
        return "in use by another process"


def lock_exclusive(fd: int, device: str) -> None:
    """Take the lock pyserial's ``exclusive=True`` takes (``flock``, not waiting); ``DeviceInUse`` if it is held."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError as exc:
        raise DeviceInUse(device) from exc


class Backoff:
    """Exponential back-off between attempts: ``initial_s``, doubling, capped at ``max_s``."""

    def __init__(self, initial_s: float = 0.1, max_s: float = 2.0, factor: float = 2.0) -> None:
        if not (initial_s > 0.0 and max_s >= initial_s and factor >= 1.0):
            raise ValueError(f"back-off needs 0 < initial_s <= max_s and factor >= 1, got {initial_s}, {max_s}, {factor}")
        self.initial_s, self.max_s, self.factor = initial_s, max_s, factor
        self.delay_s = initial_s
        self.next_attempt_at = -float("inf")

    def due(self, now: float) -> bool:
        return now >= self.next_attempt_at

    def failed(self, now: float) -> None:
        """Schedule the next attempt ``delay_s`` from now, then lengthen the delay."""
        self.next_attempt_at = now + self.delay_s
        self.delay_s = min(self.max_s, self.delay_s * self.factor)

    def reset(self) -> None:
        self.delay_s = self.initial_s


@mypyc_attr(allow_interpreted_subclasses=True)  # the serial and CAN links are its subclasses
class Reconnecting:
    """State, error and counters of a transport that reopens itself; subclasses do the I/O.

    Subclasses implement ``_do_open()`` (raise on failure; must not block) and
    ``_do_close()`` (must not raise), and call ``_fault(reason, exc)`` when the
    open device fails and ``_proven()`` when it delivered data (which resets the
    back-off: a device that opens and fails at once is retried ever more slowly).

    ``state``: ``connecting`` (no attempt yet), ``ok`` (open), ``error`` (down,
    reopening on later calls once the back-off allows), ``closed`` (by ``close()``;
    only ``open()`` reopens).  ``error``: why it is down, naming the device, or
    ``None`` while ok.  ``faults``: counts by reason (``open_failed`` and the
    subclass's reasons; ``in_use`` for a device another process holds, when ``in_use``
    is also True until an open succeeds).  ``reconnects``: successful opens after the
    open device failed (not the first open, however many attempts it took, nor
    ``open()`` after ``close()``).
    """

    def __init__(self, name: str, backoff_initial_s: float, backoff_max_s: float, clock: Callable[[], float]) -> None:
        self.name = name
        self.clock = clock
        self.backoff = Backoff(backoff_initial_s, backoff_max_s)
        self.state = CONNECTING
        self.error: str | None = None
        self.last_error: str | None = None
        self.faults: Counter[str] = Counter()
        self.opens = 0
        self.reconnects = 0
        self.open_failures = 0
        self.in_use = False
        self._had_fault = False

    @property
    def is_up(self) -> bool:
        return self.state == OK

    def open(self) -> bool:
        """Open now, ignoring the back-off (also after ``close()``).  True when open; never raises."""
        if self.state == OK:
            return True
        return self._attempt()

    def close(self) -> None:
        """Close and stay closed until ``open()``; never raises."""
        if self.state == OK:
            self._do_close()
        self.state = CLOSED
        self.error = None

    def _ensure_open(self) -> bool:
        """Open, reopening when the back-off allows; True when the device is usable now."""
        if self.state == OK:
            return True
        if self.state == CLOSED or not self.backoff.due(self.clock()):
            return False
        return self._attempt()

    def _attempt(self) -> bool:
        try:
            self._do_open()
        except Exception as exc:  # noqa: BLE001 - any open failure is a reason to retry later, never to raise
            self._do_close()
            self.open_failures += 1
            self.in_use = isinstance(exc, DeviceInUse)
            self.faults["in_use" if self.in_use else "open_failed"] += 1
            self._down(f"{self.name}: cannot open: {exc}")
            return False
        self.in_use = False
        self.opens += 1
        if self._had_fault:
            self.reconnects += 1
        self.state = OK
        self.error = None
        return True

    def _fault(self, reason: str, exc: BaseException | str) -> None:
        """The open device failed: close it, count the reason, reopen later."""
        self._do_close()
        self.faults[reason] += 1
        self._had_fault = True
        self._down(f"{self.name}: {reason}: {exc}")

    def _down(self, message: str) -> None:
        self.state = ERROR
        self.error = self.last_error = message
        self.backoff.failed(self.clock())

    def _proven(self) -> None:
        self.backoff.reset()

    def _do_open(self) -> None:
        raise NotImplementedError

    def _do_close(self) -> None:
        raise NotImplementedError

    def status(self) -> dict[str, object]:
        return {
            "state": self.state,
            "error": self.error,
            "last_error": self.last_error,
            "faults": dict(self.faults),
            "opens": self.opens,
            "reconnects": self.reconnects,
            "open_failures": self.open_failures,
            "in_use": self.in_use,
            "retry_in_s": max(0.0, round(self.backoff.next_attempt_at - self.clock(), 3)) if self.state == ERROR else None,
        }
