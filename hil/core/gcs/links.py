"""A ground station's link: where it is (an endpoint string), its transport, and MAVLink 2 on it.

Endpoints are written as pymavlink and MAVProxy write them:

* ``udpin:HOST:PORT``: the core listens (``udp:`` means the same).  What it sends goes to the ground
  station in command (``GcsLink.commander``), or, while none is, to the address last heard from;
  an answer goes to the ground station that asked; the vehicle sends its heartbeat and telemetry to
  every ground station heard lately (``GcsLink.peers``, ``GcsLink.to_each``).  Only a packet the codec accepted (a whole frame,
  signed when signing is on) tells where a ground station is.  ``udpin:0.0.0.0:14550`` is reachable
  from the network, ``udpin:127.0.0.1:...`` not.
* ``udpout:HOST:PORT``: the core sends to a ground station listening there (QGroundControl listens on
  14550) and hears its replies on the same socket.
* ``serial:DEVICE:BAUD``, or ``DEVICE,BAUD`` / ``DEVICE:BAUD`` for a path under ``/dev/``: a
  telemetry radio (a SiK radio at 57600 baud), or any pyserial URL.

Every transport is non-blocking: ``recv`` returns what has arrived, datagram by datagram with its
sender's address (nothing when nothing has),
``send`` hands the OS what fits and counts the rest as dropped, so a stalled or unplugged link never
delays a tick.  A serial port that cannot be opened, or fails, is retried every ``REOPEN_S``.

``GcsLink`` puts a pymavlink ``MAVLink`` codec on a transport: robust parsing (a garbled packet is
a counted reason, never an exception), each UDP datagram parsed on its own (a datagram holds whole
frames: the garbage of one never eats the next; a frame cut short or failing its CRC is searched for
the start of a whole frame inside it), a serial link parsed as a stream, MAVLink 2 signing when a key
is given (unsigned or wrongly
signed packets refused and counted, replayed ones too: pymavlink keeps each stream's timestamp),
and a byte budget for what may wait (telemetry, parameter lists) at the link's rate.
"""

from __future__ import annotations

import errno
import hashlib
import ipaddress
import socket
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import ardupilotmega as mavlink

REOPEN_S = 2.0
RECV_MAX_BYTES = 65536  # per link per tick
UDP_BYTES_PER_S = 1_000_000.0  # the budget of what may wait, on a UDP link
SIGNING_EPOCH_UNIX_S = 1420070400  # MAVLink 2 signing timestamps count 10 us from 2015-01-01
MAX_FALSE_STARTS = 1024  # frame start bytes in one datagram that give no frame, at most (a flood's cost bound)
FRAME_STARTS = (mavlink.PROTOCOL_MARKER_V1, mavlink.PROTOCOL_MARKER_V2)

Address = tuple[str, int]
GcsId = tuple[int, int]  # a ground station: its system id and component id


class EndpointError(ValueError):
    """An endpoint string that does not say where a ground station is."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    kind: Literal["udpin", "udpout", "serial"]
    text: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def loopback(self) -> bool:
        """Reachable from this machine only (a UDP socket on a loopback address)."""
        if self.kind == "serial":
            return False
        try:
            return ipaddress.ip_address(socket.gethostbyname(self.host)).is_loopback
        except (OSError, ValueError):
            return False

    @property
    def bytes_per_s(self) -> float:
        return self.baud / 10.0 if self.kind == "serial" else UDP_BYTES_PER_S


def parse_endpoint(text: str) -> Endpoint:
    """``udpin:HOST:PORT``, ``udpout:HOST:PORT``, ``serial:DEVICE:BAUD``, ``/dev/...,BAUD``."""
    t = text.strip()
    if t.startswith("/dev/") or t.startswith("serial:"):
        rest = t.removeprefix("serial:")
        sep = "," if "," in rest else ":"
        device, _, baud = rest.rpartition(sep)
        if not device or not baud.isdigit() or not 300 <= int(baud) <= 4_000_000:
            raise EndpointError(f"{text!r}: a serial link is DEVICE,BAUD or serial:DEVICE:BAUD (baud 300-4000000)")
        return Endpoint("serial", t, device=device, baud=int(baud))
    kind, _, rest = t.partition(":")
    kind = "udpin" if kind == "udp" else kind
    if kind not in ("udpin", "udpout"):
        raise EndpointError(f"{text!r}: not a link (udpin:HOST:PORT, udpout:HOST:PORT, serial:DEVICE:BAUD)")
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise EndpointError(f"{text!r}: expected {kind}:HOST:PORT with a port 1-65535")
    return Endpoint(kind, t, host=host, port=int(port))  # type: ignore[arg-type]


def signing_key(passphrase: str) -> bytes:
    """The 32-byte MAVLink 2 signing key of a passphrase, as MAVProxy (``signing setup``) and
    QGroundControl derive it: SHA-256 of the passphrase."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


# ---------------------------------------------------------------- transports
class _Udp:
    def __init__(self, ep: Endpoint) -> None:
        self.ep = ep
        self.peer: tuple[str, int] | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        if ep.kind == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((ep.host, ep.port))
        else:
            self.peer = (socket.gethostbyname(ep.host), ep.port)

    def recv(self) -> list[tuple[bytes, Address | None]]:
        datagrams: list[tuple[bytes, Address | None]] = []
        size = 0
        while size < RECV_MAX_BYTES:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # the last datagram met a closed port: nobody there yet
                continue
            datagrams.append((data, addr))
            size += len(data)
        return datagrams

    def send(self, data: bytes, to: Address | None = None) -> int:
        """``data`` to ``to`` (udpin: a ground station's address) or else to the peer."""
        dest = to if to is not None and self.ep.kind == "udpin" else self.peer
        if dest is None:
            return 0  # no ground station has spoken yet (udpin)
        try:
            return self.sock.sendto(data, dest)
        except (BlockingIOError, InterruptedError, ConnectionRefusedError):
            return 0
        except OSError as exc:
            if exc.errno in (errno.ENETUNREACH, errno.EHOSTUNREACH, errno.ENOBUFS, errno.EMSGSIZE):
                return 0
            raise

    def close(self) -> None:
        self.sock.close()


class _Serial:
    def __init__(self, ep: Endpoint) -> None:
        import serial  # pyserial

        self.port = serial.serial_for_url(ep.device, baudrate=ep.baud, timeout=0, write_timeout=0)

    def recv(self) -> list[tuple[bytes, Address | None]]:
        n = self.port.in_waiting
        data = self.port.read(min(n, RECV_MAX_BYTES)) if n else b""
        return [(data, None)] if data else []

    def send(self, data: bytes, to: Address | None = None) -> int:
        """``data`` to the radio (one peer: ``to`` does not apply)."""
        import serial

        try:
            return self.port.write(data) or 0
        except serial.SerialTimeoutException:  # the OS buffer is full: what did not fit is dropped
            return 0

    def close(self) -> None:
        self.port.close()


def open_transport(ep: Endpoint) -> _Udp | _Serial:
    return _Serial(ep) if ep.kind == "serial" else _Udp(ep)


# ---------------------------------------------------------------- the link
def _frame_length(data: bytes, start: int) -> int | None:
    """The length of the frame whose start byte is ``data[start]``, from its header (MAVLink 2:
    10 header bytes, the payload, 2 of CRC and 13 of signature when its incompat flags say signed;
    MAVLink 1: 6, the payload, 2); None when the header is cut short."""
    if data[start] == mavlink.PROTOCOL_MARKER_V2:
        if start + 3 > len(data):
            return None
        signed = data[start + 2] & mavlink.MAVLINK_IFLAG_SIGNED
        return 10 + data[start + 1] + 2 + (mavlink.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
    if start + 2 > len(data):
        return None
    return 6 + data[start + 1] + 2


def _frame_start(data: bytes, lo: int, hi: int) -> int | None:
    """The first frame start byte in ``data[lo:hi]``, or None."""
    for k in range(lo, min(hi, len(data))):
        if data[k] in FRAME_STARTS:
            return k
    return None


class _Sink:
    """The codec's 'file': what it packs goes into the link's output."""

    def __init__(self, link: GcsLink) -> None:
        self.link = link

    def write(self, data: bytes) -> None:
        link = self.link
        if link._dests:  # packed once, sent to each
            link._out.extend((dest, bytes(data)) for dest in link._dests)
        else:
            link._out.append((link._dest, bytes(data)))


@dataclass
class LinkStats:
    rx_bytes: int = 0
    tx_bytes: int = 0
    rx_packets: int = 0
    tx_dropped_bytes: int = 0
    errors: Counter[str] = field(default_factory=Counter)  # bad input and transport trouble, by reason


class GcsLink:
    """One ground-station link: a transport, a MAVLink 2 codec, counters and health."""

    def __init__(self, index: int, ep: Endpoint, system_id: int, component_id: int, key: bytes | None = None) -> None:
        self.index = index
        self.ep = ep
        self.stats = LinkStats()
        self.mav = mavlink.MAVLink(_Sink(self), srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        self.signed = key is not None
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.link_id = index & 0xFF
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)
            # As ArduPilot: only a telemetry radio's own RADIO_STATUS may come unsigned.
            self.mav.signing.allow_unsigned_callback = lambda mav, msg_id: msg_id == mavlink.MAVLINK_MSG_ID_RADIO_STATUS
        self._out: list[tuple[Address | None, bytes]] = []  # what the codec packed, with its destination
        self._dest: Address | None = None  # where what is packed now goes (None: the peer)
        self._dests: list[Address] | None = None  # or to each of these (udpin: every ground station heard)
        self._transport: _Udp | _Serial | None = None
        self._next_open_t = 0.0
        self.error: str | None = None
        self.last_heartbeat_t: float | None = None  # a ground station's HEARTBEAT, loop time
        self.gcs_system: int | None = None  # the ground station heard on this link (its system id)
        self.heartbeats: dict[GcsId, float] = {}  # each ground station's last HEARTBEAT, loop time
        self.addresses: dict[GcsId, Address] = {}  # udpin: where each ground station was last heard
        self.commander: GcsId | None = None  # the ground station in command, when it is on this link
        self._last_address: Address | None = None
        self._budget = 0.0
        self._budget_t: float | None = None

    # ------------------------------------------------------------ transport
    def open(self, t: float) -> str | None:
        """Open the transport (again); the error's one line, or None."""
        self._next_open_t = t + REOPEN_S
        try:
            self._transport = open_transport(self.ep)
        except Exception as exc:  # noqa: BLE001 - a port that is not there: reported, retried
            self._transport = None
            self.error = f"{self.ep.text}: {exc}"
            self.stats.errors["open_failed"] += 1
            return self.error
        self.error = None
        return None

    @property
    def is_open(self) -> bool:
        return self._transport is not None

    def receive(self, t: float) -> tuple[bytes, list[Any]]:
        """What arrived since the last tick: its bytes (for the field log) and its messages
        (``MAVLink_bad_data`` for a garbled or refused packet)."""
        if self._transport is None:
            if t >= self._next_open_t:
                self.open(t)
            return b"", []
        try:
            datagrams = self._transport.recv()
        except Exception as exc:  # noqa: BLE001 - an unplugged radio: closed, retried
            self._fail(t, exc)
            return b"", []
        msgs: list[Any] = []
        for data, addr in datagrams:
            self.stats.rx_bytes += len(data)
            got = (self.mav.parse_buffer(data) or []) if self.ep.kind == "serial" else self._parse_datagram(data)
            if addr is not None:
                self._heard_at(addr, got)
            msgs += got
        return b"".join(data for data, _ in datagrams), msgs

    def _parse_datagram(self, data: bytes) -> list[Any]:
        """Every frame of one UDP datagram (it holds whole frames), each parsed on its own from its
        start byte with the length its header gives.  A start that does not give a whole frame with
        a good CRC (garbage, a frame cut short, a false start inside another frame) is passed over
        one byte at a time, as ArduPilot's parser resyncs, so bad bytes never hide a whole frame
        behind them; each run of them is one ``BAD_DATA``.  A refused signature is a whole frame.
        After ``MAX_FALSE_STARTS`` false starts in one datagram its rest is one ``BAD_DATA``."""
        out: list[Any] = []
        n = len(data)
        pos = garbage = 0  # the next byte to look at; where the bad bytes not yet reported began
        false_starts = 0
        while pos < n:
            start = _frame_start(data, pos, n)
            if start is None:
                break
            length = _frame_length(data, start)
            if length is not None and start + length <= n:
                self._reset_parser()
                got = self.mav.parse_buffer(data[start:start + length]) or []
                if len(got) == 1 and (got[0].get_type() != "BAD_DATA" or "signature" in str(got[0].reason)):
                    if garbage < start:
                        out.append(mavlink.MAVLink_bad_data(data[garbage:start], "bad bytes before a frame"))
                    out.append(got[0])
                    pos = garbage = start + length
                    continue
            false_starts += 1
            if false_starts > MAX_FALSE_STARTS:
                break
            pos = start + 1
        if garbage < n:
            out.append(mavlink.MAVLink_bad_data(data[garbage:], "bad bytes or a frame cut short"))
        self._reset_parser()
        return out

    def _reset_parser(self) -> None:
        mav = self.mav
        mav.buf, mav.buf_index = bytearray(), 0
        mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        mav.have_prefix_error = False

    def _heard_at(self, addr: Address, msgs: list[Any]) -> None:
        """udpin: where the ground stations of a datagram's accepted packets are (never learnt from
        a refused packet, nor from an unsigned one on a signed link)."""
        for m in msgs:
            if m.get_type() == "BAD_DATA" or (self.signed and not m.get_signed()):
                continue
            self.addresses[(m.get_srcSystem(), m.get_srcComponent())] = addr
            self._last_address = addr
        self.set_commander(self.commander)

    def set_commander(self, gcs: GcsId | None) -> None:
        """The ground station in command when it is on this link (else None): on udpin, what is not an
        answer goes to its address (while there is none, to the address last heard from)."""
        self.commander = gcs
        if isinstance(self._transport, _Udp) and self.ep.kind == "udpin":
            commander_at = self.addresses.get(gcs) if gcs is not None else None
            self._transport.peer = commander_at or self._last_address

    @contextmanager
    def addressed_to(self, gcs: GcsId | None) -> Iterator[None]:
        """What is packed inside goes to ``gcs`` (an answer to it), not to the peer (udpin)."""
        self._dest = self.addresses.get(gcs) if gcs is not None and self.ep.kind == "udpin" else None
        try:
            yield
        finally:
            self._dest = None

    def peers(self, t: float, within_s: float, cap: int) -> list[Address]:
        """udpin: where the ground stations are whose HEARTBEAT came within ``within_s`` (the peer, the
        one in command's or the last heard, first; the most recently heard next), at most ``cap``;
        [] on other links (one peer)."""
        if self.ep.kind != "udpin" or not isinstance(self._transport, _Udp):
            return []
        out: list[Address] = [self._transport.peer] if self._transport.peer is not None else []
        for gcs, heard_t in sorted(self.heartbeats.items(), key=lambda kv: -kv[1]):
            if len(out) >= cap:
                break
            addr = self.addresses.get(gcs)
            if t - heard_t <= within_s and addr is not None and addr not in out:
                out.append(addr)
        return out

    @contextmanager
    def to_each(self, addresses: list[Address]) -> Iterator[None]:
        """What is packed inside (once) goes to each of ``addresses`` (udpin), or to the peer when
        there are fewer than two."""
        self._dests = list(addresses) if len(addresses) > 1 else None
        try:
            yield
        finally:
            self._dests = None

    def flush(self, t: float) -> bytes:
        """Send what the codec packed this tick; returns the bytes handed to the OS."""
        if not self._out:
            return b""
        by_dest: dict[Address | None, list[bytes]] = {}  # one datagram per destination, in order
        for dest, packet in self._out:
            by_dest.setdefault(dest, []).append(packet)
        self._out.clear()
        sent: list[bytes] = []
        for dest, packets in by_dest.items():
            data = b"".join(packets)
            if self._transport is None:
                self.stats.tx_dropped_bytes += len(data)
                continue
            try:
                n = self._transport.send(data, dest)
            except Exception as exc:  # noqa: BLE001
                self._fail(t, exc)
                self.stats.tx_dropped_bytes += len(data)
                continue
            self.stats.tx_bytes += n
            self.stats.tx_dropped_bytes += len(data) - n
            sent.append(data[:n])
        return b"".join(sent)

    def _fail(self, t: float, exc: BaseException) -> None:
        self.error = f"{self.ep.text}: {exc}"
        self.stats.errors["transport_failed"] += 1
        self.close()
        self._next_open_t = t + REOPEN_S

    def close(self) -> None:
        if self._transport is not None:
            try:
                self._transport.close()
            except OSError:
                pass
            self._transport = None

    def sync_signing_clock(self) -> None:
        """Keep the signing timestamp at least the wall clock's (10 us since 2015): a ground station
        that starts a new stream refuses one more than a minute behind its own clock."""
        if self.signed:
            now = int((time.time() - SIGNING_EPOCH_UNIX_S) * 1e5)
            if now > self.mav.signing.timestamp:
                self.mav.signing.timestamp = now

    # ------------------------------------------------------------ budget
    def may_send(self, t: float, nbytes: int) -> bool:
        """Whether ``nbytes`` of what may wait fit the link's rate now (a token bucket of 0.2 s)."""
        rate = self.ep.bytes_per_s
        if self._budget_t is None:
            self._budget_t, self._budget = t, rate * 0.2
        self._budget = min(rate * 0.2, self._budget + (t - self._budget_t) * rate)
        self._budget_t = t
        if self._budget < nbytes:
            return False
        self._budget -= nbytes
        return True

    # ------------------------------------------------------------ health
    def snapshot(self, t: float) -> dict[str, Any]:
        """The link's health; its ground station is the one in command when that one is on it."""
        s = self.stats
        heard_t = self.heartbeats.get(self.commander) if self.commander is not None else self.last_heartbeat_t
        return {
            "endpoint": self.ep.text, "open": self.is_open, "signed": self.signed, "error": self.error,
            "heartbeat_age_s": None if heard_t is None else round(t - heard_t, 3),
            "gcs_system": self.commander[0] if self.commander is not None else self.gcs_system, "rx_bytes": s.rx_bytes, "tx_bytes": s.tx_bytes, "rx_packets": s.rx_packets,
            "tx_packets": self.mav.total_packets_sent, "tx_dropped_bytes": s.tx_dropped_bytes, "errors": dict(s.errors),
            "signing_rejected": s.errors.get("signature_refused", 0),
        }
