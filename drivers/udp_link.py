"""Datagrams over UDP on the loopback as a byte transport: ``UdpByteLink`` (driver side) and ``UdpSender`` (sim side).

MAVLink's usual transport besides a serial line is UDP (an autopilot or a MAVLink router
sends to port 14550/14551).  ``UdpByteLink`` is a :class:`drivers.transports.ByteSource`:
``read(now)`` returns the payloads of every datagram waiting on a non-blocking socket
(at most ``max_datagrams_per_read`` a call), concatenated in arrival order; a MAVLink codec
(:class:`drivers.gyro.MavlinkGyroCodec`) parses that stream as it parses a serial one, and
the line codec (:class:`drivers.gyro.LineGyroCodec`) works the same.  It never blocks and
never raises in ``read``.

Addresses are ``"host:port"`` (``"[::1]:port"`` for IPv6) with an IP literal or
``localhost`` as host.  **Only loopback addresses** (127.0.0.0/8, ::1) are accepted unless
``allow_non_loopback=True`` is passed explicitly: the boat's control link must not be
reachable from a network the laptop happens to be on, and the simulated wire never leaves
the machine.  A malformed or refused address raises :class:`AddressError` (a ``ValueError``,
a configuration error) when the object is made.

Faults follow the convention of ``drivers.transports`` that ``drivers.ports.PortBase``
copies into a driver's health: ``error`` (a one-line reason naming the address while the
link is failing, else ``None``) and ``faults`` (a ``Counter`` by reason):

``open_failed``  the bind failed (the port is taken...): ``read`` tries again at most every
                 ``retry_s`` of the loop time it is given; ``open()`` returns False.
``recv_error``   the socket failed on receive (other than "nothing there"): the socket is
                 closed and re-bound like a failed open.  ``ECONNREFUSED`` (an ICMP error left
                 by an earlier send) is counted but keeps the socket.

``state`` is ``connecting`` (not bound yet), ``ok``, ``error`` or ``closed`` (by ``close()``;
only ``open()`` binds again).  Counters: ``datagrams_in``, ``bytes_in``, ``last_peer``.

``UdpSender(target)`` stands in for a device on a real-time wire: the simulated device
calls ``write(data, deliver_at)`` as it does on a ``MemoryByteLink`` (one datagram per
write), and the wall-clock loop calls ``flush(now)``, which sends, in order, every queued
datagram whose ``deliver_at <= now`` (a later one waits behind an earlier one, as on a
line).  Send errors (a datagram too large, ...) drop that datagram, counted in
``faults["send_failed"]`` and ``bytes_dropped``; a full send buffer leaves the rest queued
for the next flush (``faults["would_block"]``).  ``flush`` never raises.
"""

from __future__ import annotations

import errno
import ipaddress
import math
import socket
from collections import Counter, deque
from typing import Final

DEFAULT_BIND: Final = "127.0.0.1:14551"
MAX_DATAGRAM_BYTES: Final = 65535
CONNECTING, OK, ERROR, CLOSED = "connecting", "ok", "error", "closed"
_LOOPBACK_NAMES: Final = {"localhost": "127.0.0.1"}


class AddressError(ValueError):
    """A UDP address that is malformed, or not loopback where only loopback is allowed."""


def parse_udp_address(text: str, *, allow_non_loopback: bool = False, what: str = "address") -> tuple[int, str, int]:
    """``"host:port"`` or ``"[v6]:port"`` -> (address family, host, port); AddressError when bad or not loopback."""
    if not isinstance(text, str):
        raise AddressError(f"{what} {text!r}: expected a string 'host:port'")
    s = text.strip()
    if s.startswith("["):
        host, sep, port = s[1:].partition("]:")
    else:
        host, sep, port = s.rpartition(":")
        if ":" in host:  # an IPv6 literal must be bracketed: "::1:5" could be either
            sep = ""
    if not sep or not host or not port.isdigit() or int(port) > 65535:
        raise AddressError(f"{what} {text!r}: expected host:port with a port 0..65535 (IPv6 as [::1]:port)")
    host = _LOOPBACK_NAMES.get(host.lower(), host)
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        raise AddressError(f"{what} {text!r}: the host must be an IP address or localhost") from None
    if not ip.is_loopback and not allow_non_loopback:
        raise AddressError(
            f"{what} {text!r} is not a loopback address: the boat's links must not be reachable from the network "
            "(pass allow_non_loopback=True to use it anyway)"
        )
    return (socket.AF_INET6 if ip.version == 6 else socket.AF_INET), str(ip), int(port)


def _format(host: str, port: int) -> str:
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


class UdpByteLink:
    """A ByteSource reading datagrams from a non-blocking UDP socket bound to a loopback address."""

    def __init__(
        self,
        bind: str = DEFAULT_BIND,
        *,
        allow_non_loopback: bool = False,
        max_datagrams_per_read: int = 256,
        retry_s: float = 1.0,
    ) -> None:
        self.family, self.host, self.port = parse_udp_address(bind, allow_non_loopback=allow_non_loopback, what="bind address")
        if max_datagrams_per_read < 1:
            raise ValueError(f"max_datagrams_per_read must be at least 1, got {max_datagrams_per_read!r}")
        if not (math.isfinite(retry_s) and retry_s >= 0.0):
            raise ValueError(f"retry_s must be a non-negative number of seconds, got {retry_s!r}")
        self.max_datagrams_per_read = max_datagrams_per_read
        self.retry_s = retry_s
        self.state = CONNECTING
        self.error: str | None = None
        self.faults: Counter[str] = Counter()
        self.datagrams_in = 0
        self.bytes_in = 0
        self.last_peer: tuple[object, ...] | None = None
        self._sock: socket.socket | None = None
        self._retry_at = -math.inf

    @property
    def name(self) -> str:
        return f"UDP {_format(self.host, self.port)}"

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) bound, the port the system chose when the bind address said 0; the configured one when closed."""
        if self._sock is None:
            return self.host, self.port
        host, port = self._sock.getsockname()[:2]
        return str(host), int(port)

    def fileno(self) -> int:
        """The socket's descriptor (for ``select`` in a wall-clock loop), -1 while unbound."""
        return -1 if self._sock is None else self._sock.fileno()

    def open(self) -> bool:
        """Bind now (also after ``close()``); True when bound.  Never raises: a failure is in ``error``/``faults``."""
        if self._sock is not None:
            return True
        sock = socket.socket(self.family, socket.SOCK_DGRAM)
        try:
            sock.setblocking(False)
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            self.faults["open_failed"] += 1
            self._down(f"cannot bind: {exc.strerror or exc}")
            return False
        self._sock = sock
        self.state = OK
        self.error = None
        return True

    def close(self) -> None:
        """Unbind and stay closed until ``open()``; never raises."""
        self._drop_socket()
        self.state = CLOSED
        self.error = None

    def read(self, now: float) -> bytes:
        sock = self._sock
        if sock is None:
            if self.state == CLOSED or now < self._retry_at:
                return b""
            if not self.open():
                self._retry_at = now + self.retry_s
                return b""
            sock = self._sock
            assert sock is not None
        chunks: list[bytes] = []
        for _ in range(self.max_datagrams_per_read):
            try:
                data, peer = sock.recvfrom(MAX_DATAGRAM_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self.faults["recv_error"] += 1
                if exc.errno == errno.ECONNREFUSED:  # ICMP from an earlier send; the socket still works
                    self.error = f"{self.name}: {exc.strerror or exc}"
                    break
                self._drop_socket()
                self._down(f"receive failed: {exc.strerror or exc}")
                self._retry_at = now + self.retry_s
                break
            chunks.append(data)
            self.datagrams_in += 1
            self.bytes_in += len(data)
            self.last_peer = peer
        if chunks and self._sock is not None:
            self.error = None
        return b"".join(chunks)

    def _down(self, reason: str) -> None:
        self.state = ERROR
        self.error = f"{self.name}: {reason}"

    def _drop_socket(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
            self._sock = None

    def __enter__(self) -> "UdpByteLink":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class UdpSender:
    """The sim side: datagrams queued with their delivery time, sent by ``flush(now)`` to a loopback target."""

    def __init__(self, target: str = DEFAULT_BIND, *, allow_non_loopback: bool = False) -> None:
        family, host, port = parse_udp_address(target, allow_non_loopback=allow_non_loopback, what="target address")
        if port == 0:
            raise AddressError(f"target address {target!r}: port 0 is not a destination")
        self.target = (host, port)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        self._queue: deque[tuple[float, bytes]] = deque()
        self.error: str | None = None
        self.faults: Counter[str] = Counter()
        self.datagrams_sent = 0
        self.bytes_sent = 0
        self.bytes_written = 0
        self.bytes_dropped = 0
        self._closed = False

    def write(self, data: bytes, deliver_at: float) -> None:
        """Queue one datagram to leave at ``deliver_at`` (loop time); dropped (counted) once closed."""
        if self._closed:
            self.bytes_dropped += len(data)
            return
        self._queue.append((deliver_at, bytes(data)))
        self.bytes_written += len(data)

    def flush(self, now: float) -> int:
        """Send, in order, every queued datagram due by ``now``; the number sent.  Never raises."""
        queue = self._queue
        sent = 0
        while queue and queue[0][0] <= now and not self._closed:
            data = queue[0][1]
            try:
                self._sock.sendto(data, self.target)
            except (BlockingIOError, InterruptedError):
                self.faults["would_block"] += 1
                break
            except OSError as exc:
                queue.popleft()
                self.faults["send_failed"] += 1
                self.bytes_dropped += len(data)
                self.error = f"UDP to {_format(*self.target)}: {exc.strerror or exc}"
                continue
            queue.popleft()
            sent += 1
            self.datagrams_sent += 1
            self.bytes_sent += len(data)
            self.error = None
        return sent

    def pending(self) -> int:
        return len(self._queue)

    def close(self) -> None:
        """Drop what is queued (counted) and close the socket; never raises."""
        self._closed = True
        self.bytes_dropped += sum(len(d) for _, d in self._queue)
        self._queue.clear()
        try:
            self._sock.close()
        except OSError:
            pass

    def __enter__(self) -> "UdpSender":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
