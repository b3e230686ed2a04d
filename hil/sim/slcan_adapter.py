"""A simulated SLCAN (Lawicel) USB-CAN adapter on a pseudo-terminal, bridged to a simulated CAN bus.

The core opens ``can.Bus(interface="slcan", channel=adapter.path)`` exactly as it
opens a CANable on the boat; the adapter answers on the pty's master side and
puts the frames on an in-process python-can bus (the ``memory`` channel the
simulated encoder node and DAC node use, ``hil.sim.devices``), and writes the frames
of that bus to the host as SLCAN lines.  ``poll()`` pumps both directions and
never blocks; call it every tick (or more often).  It runs in real time (its
``clock``, ``time.monotonic``), as the adapter hardware does.

Protocol (the Lawicel CAN232/CANUSB command set, as python-can's slcan interface
uses it; every command ends in CR, replies end in CR, errors are BEL):

* ``Sn`` bitrate n = 0..8 (10k..1M; 9 = 83.3k), ``sxxyy`` BTR registers (accepted,
  bitrate kept) -- only while closed.  python-can sends ``C``, ``Sn``, an empty line
  (its CAN FD data-bitrate code for "none"), then ``O`` on open, and ``C`` on shutdown.
* ``O`` open, ``L`` open listen-only, ``C`` close.  ``C`` on a closed channel and ``O``
  on an open one are OK (python-can sends ``C`` first and, when it sets a bitrate,
  ``O`` twice); switching between ``O`` and ``L`` needs a ``C`` first.
* ``tiiildd..`` / ``Tiiiiiiiildd..`` data frames, ``riiil`` / ``Riiiiiiiil`` remote
  frames: sent on the bus when open (not listen-only), acknowledged ``z`` CR / ``Z``
  CR (Lawicel auto-poll replies), else BEL.
* frames from the bus go to the host in the same four formats, with a 4-hex-digit
  millisecond timestamp (0..EA5F, wrapping at 60 s) when ``Z1`` is set.
* ``V`` -> ``V1013``, ``N`` -> ``N`` + serial number, ``F`` -> status flags (bit 1 transmit
  FIFO full; cleared by reading), ``Zn`` timestamps, ``M``/``m``
  acceptance code/mask (accepted, not applied), ``A``/``X`` accepted; CAN FD
  (``d D b B Yn``) and unknown commands -> BEL, counted in ``rejected``.
* A line that does not parse (bad hex, wrong length, an ID out of range, DLC > 8, a
  non-ASCII byte, a line over 64 characters) is answered with BEL and counted in
  ``garbled`` by reason; nothing is raised.  Error frames and CAN FD frames on the
  bus have no SLCAN form here and are counted in ``not_forwarded``.

Bus capacity: every frame crossing the adapter (both directions share the one
bus) takes its worst-case time on the wire at the configured bitrate -- 47 + 8n
bits plus the worst-case stuff bits for an 11-bit ID, 67 + 8n plus stuffing for a
29-bit ID (ISO 11898-1, including the 3-bit interframe space) -- charged to a
token bucket that holds at most ``burst_window_s`` of bus time.  So the adapter
never forwards more frames than a real bus at that bitrate could carry (about
3 700 eight-byte standard frames/s at 500 kbit/s, 7 400 at 1 Mbit/s), while the frames the
simulation queued between two polls (at most ``burst_window_s`` apart) still go
out at once.  Frames of the simulated nodes beyond that wait in their senders'
queue (as under arbitration) and are taken when the bus has time for them.  The
host's frames wait in a transmit FIFO of ``queue_limit`` frames; while it is full
the adapter reads no more from the pty, so the host's lines wait in the pty as they
would behind a USB endpoint that NAKs (a transmit command that still finds the FIFO
full is answered BEL and counted in ``overruns``, flag bit 1).

While the channel is closed (before ``O``, after ``C``) nothing is forwarded: frames
from the bus are drained and counted in ``dropped_closed``.  A host that has not
opened the pty (the master reads EIO) gets nothing: frames are counted in
``dropped_no_host``, as a CDC-ACM adapter's data is dropped by a closed tty.

``unplug()`` closes the pty (the host's port fails; until ``plug()`` the frames on the
bus are drained and counted in ``dropped_closed``); ``plug()`` makes a new pty
(re-pointing ``link_path``, see ``hil.sim.wire_links.PtyDevice``) and resets the
adapter to its power-up state (closed, default bitrate, no timestamps).
"""

from __future__ import annotations

import errno
import os
import time
from collections import Counter, deque
from typing import Callable

import can

from hil.sim.wire_links import FdByteWriter, PtyDevice

BITRATES = {"0": 10_000, "1": 20_000, "2": 50_000, "3": 100_000, "4": 125_000, "5": 250_000, "6": 500_000,
            "7": 800_000, "8": 1_000_000, "9": 83_300}
READ_CHUNK = 4096
MAX_LINE = 64  # longest valid SLCAN line is 27 characters (an extended frame with 8 bytes and a timestamp)
_OK, _BELL = b"\r", b"\a"
_HEX = frozenset(b"0123456789ABCDEFabcdef")


def frame_bits(msg: can.Message) -> int:
    """Worst-case bits a classic CAN frame occupies on the wire, interframe space included."""
    n = 0 if msg.is_remote_frame else min(8, len(msg.data))
    if msg.is_extended_id:
        return 67 + 8 * n + (54 + 8 * n - 1) // 4
    return 47 + 8 * n + (34 + 8 * n - 1) // 4


def format_frame(msg: can.Message, timestamp_ms: int | None = None) -> bytes:
    """A classic CAN frame as an SLCAN line (with CR)."""
    if msg.is_extended_id:
        head = f"{'R' if msg.is_remote_frame else 'T'}{msg.arbitration_id:08X}"
    else:
        head = f"{'r' if msg.is_remote_frame else 't'}{msg.arbitration_id:03X}"
    dlc = msg.dlc if msg.is_remote_frame else len(msg.data)
    body = "" if msg.is_remote_frame else bytes(msg.data).hex().upper()
    stamp = "" if timestamp_ms is None else f"{timestamp_ms % 60000:04X}"
    return f"{head}{dlc}{body}{stamp}\r".encode("ascii")


class SlcanParseError(ValueError):
    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(reason)


def parse_frame(line: bytes) -> can.Message:
    """A host's ``t``/``T``/``r``/``R`` command (without CR) as a frame; ``SlcanParseError`` names what is wrong."""
    kind = line[:1]
    extended = kind in (b"T", b"R")
    remote = kind in (b"r", b"R")
    id_len = 8 if extended else 3
    if len(line) < 1 + id_len + 1:
        raise SlcanParseError("short")
    id_text, dlc_text = line[1 : 1 + id_len], line[1 + id_len : 2 + id_len]
    if not set(id_text) <= _HEX:
        raise SlcanParseError("bad_id")
    arbitration_id = int(id_text, 16)
    if arbitration_id > (0x1FFFFFFF if extended else 0x7FF):
        raise SlcanParseError("id_out_of_range")
    if not dlc_text.isdigit() or int(dlc_text) > 8:
        raise SlcanParseError("bad_dlc")
    dlc = int(dlc_text)
    data_text = line[2 + id_len :]
    if remote:
        if data_text:
            raise SlcanParseError("bad_length")
        return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, is_remote_frame=True, dlc=dlc)
    if len(data_text) != 2 * dlc:
        raise SlcanParseError("bad_length")
    if not set(data_text) <= _HEX:
        raise SlcanParseError("bad_data")
    return can.Message(arbitration_id=arbitration_id, is_extended_id=extended, data=bytes.fromhex(data_text.decode()))


class SimSlcanAdapter:
    """A Lawicel/CANable-style SLCAN adapter: host on a pty, CAN side on ``bus``."""

    hardware_version = "10"
    software_version = "13"

    def __init__(
        self,
        bus: can.BusABC,
        *,
        link_path: str | os.PathLike[str] | None = None,
        default_bitrate: int = 500_000,
        burst_window_s: float = 0.01,
        queue_limit: int = 64,
        serial_number: str = "SIM1",
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bus = bus
        self.pty = PtyDevice(link_path)
        self.default_bitrate = default_bitrate
        self.burst_window_s = burst_window_s
        self.queue_limit = queue_limit
        self.serial_number = serial_number
        self.clock = clock
        self._writer = FdByteWriter()
        self.garbled: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.frames_to_host = 0
        self.frames_from_host = 0
        self.dropped_closed = 0
        self.dropped_no_host = 0
        self.not_forwarded = 0
        self.overruns = 0
        self.io_errors: Counter[str] = Counter()
        self.host_connected = False
        self._reset()
        self.plug()

    # -- the cable --------------------------------------------------------------------------

    @property
    def path(self) -> str:
        """The serial port the host opens (the stable link if one was given)."""
        return self.pty.path

    def plug(self) -> str:
        """(Re)connect: a new pty, the adapter at power-up state.  Returns the new slave path."""
        master, slave_path = self.pty.open()
        self._writer.set_fd(master)
        self._reset()
        return slave_path

    def unplug(self) -> None:
        """Pull the USB cable: the pty goes away, the host's port fails."""
        self.pty.close()
        self._writer.set_fd(None)
        self._reset()

    def close(self) -> None:
        self.unplug()

    def __enter__(self) -> "SimSlcanAdapter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _reset(self) -> None:
        self.is_open = False
        self.listen_only = False
        self.bitrate = self.default_bitrate
        self.timestamps = False
        self._rx_raw = bytearray()  # host bytes read, not yet parsed
        self._inbuf = bytearray()  # the command being parsed
        self._discarding = False  # inside an overlong line, until its CR
        self._to_bus: deque[can.Message] = deque()
        self._bus_free_at = -float("inf")
        self._flags = 0
        self._writer.clear()  # what was on its way to the host is lost with the cable

    # -- pumping ----------------------------------------------------------------------------

    def poll(self) -> None:
        """Read the host's commands, move frames both ways within the bus capacity, write replies."""
        now = self.clock()
        if self.pty.master_fd is None:  # unplugged: the adapter is not on the bus
            self._drain_bus()
            return
        self._read_host(now)
        self._forward(now)
        self._writer.flush(now)

    def inject_to_host(self, raw: bytes) -> None:
        """Write raw bytes to the host as if the adapter sent them (a garbled line, line noise)."""
        self._writer.write(raw, self.clock())
        self._writer.flush(self.clock())

    @property
    def tx_pending(self) -> int:
        return len(self._to_bus)

    def _read_host(self, now: float) -> None:
        """Take the host's bytes while the transmit FIFO has room (else they wait in the pty, as a full
        USB CDC endpoint NAKs the host), and run its commands."""
        fd = self.pty.master_fd
        assert fd is not None
        while len(self._rx_raw) < READ_CHUNK and len(self._to_bus) < self.queue_limit:
            try:
                data = os.read(fd, READ_CHUNK - len(self._rx_raw))
            except OSError as exc:
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EINTR):
                    self.host_connected = True
                elif exc.errno == errno.EIO:  # no process has the slave open
                    self.host_connected = False
                else:
                    self.io_errors[errno.errorcode.get(exc.errno or 0, str(exc.errno))] += 1
                    self.host_connected = False
                break
            if not data:
                break
            self.host_connected = True
            self._rx_raw += data
            self._absorb(now)
        self._absorb(now)

    def _absorb(self, now: float) -> None:
        raw, i = self._rx_raw, 0
        while i < len(raw) and len(self._to_bus) < self.queue_limit:
            byte = raw[i]
            i += 1
            if byte == 0x0D:  # CR ends a command
                if self._discarding:
                    self._discarding = False
                    self.garbled["overlong"] += 1
                    self._reply(_BELL, now)
                else:
                    self._command(bytes(self._inbuf), now)
                self._inbuf.clear()
            elif byte == 0x0A:  # LF after CR from terminal programs: ignored
                continue
            elif not self._discarding:
                self._inbuf.append(byte)
                if len(self._inbuf) > MAX_LINE:
                    self._discarding = True
                    self._inbuf.clear()
        del raw[:i]

    def _reply(self, data: bytes, now: float) -> None:
        self._writer.write(data, now)

    def _command(self, line: bytes, now: float) -> None:
        if any(b >= 0x80 or b < 0x20 for b in line):
            self.garbled["non_ascii"] += 1
            self._reply(_BELL, now)
            return
        if not line:  # python-can's "no CAN FD data bitrate" code is an empty command
            self._reply(_OK, now)
            return
        cmd, arg = chr(line[0]), line[1:].decode("ascii")
        if cmd in "tTrR":
            self._transmit(line, now)
        elif cmd == "S":
            if self.is_open or arg not in BITRATES:
                self._bell("S", now)
            else:
                self.bitrate = BITRATES[arg]
                self._reply(_OK, now)
        elif cmd == "s":
            if not self.is_open and len(arg) == 4 and set(arg.encode()) <= _HEX:
                self._reply(_OK, now)
            else:
                self._bell("s", now)
        elif cmd in "OL" and not arg:
            if self.is_open and self.listen_only != (cmd == "L"):
                self._bell(cmd, now)  # close first to change mode
            else:  # python-can sends O twice when it sets a bitrate: opening an open channel is OK
                self.is_open, self.listen_only = True, cmd == "L"
                self._reply(_OK, now)
        elif cmd == "C":
            self.is_open = self.listen_only = False
            self._to_bus.clear()
            self._reply(_OK, now)
        elif cmd == "V" and not arg:
            self._reply(f"V{self.hardware_version}{self.software_version}\r".encode(), now)
        elif cmd == "N" and not arg:
            self._reply(f"N{self.serial_number}\r".encode(), now)
        elif cmd == "F" and not arg:
            self._reply(f"F{self._flags:02X}\r".encode(), now)
            self._flags = 0
        elif cmd == "Z" and arg in ("0", "1") and not self.is_open:
            self.timestamps = arg == "1"
            self._reply(_OK, now)
        elif cmd in "Mm" and len(arg) == 8 and set(arg.encode()) <= _HEX:
            self._reply(_OK, now)
        elif cmd in "AX" and arg in ("0", "1"):
            self._reply(_OK, now)
        else:
            self._bell(cmd, now)

    def _bell(self, cmd: str, now: float) -> None:
        self.rejected[cmd] += 1
        self._reply(_BELL, now)

    def _transmit(self, line: bytes, now: float) -> None:
        try:
            msg = parse_frame(line)
        except SlcanParseError as exc:
            self.garbled[exc.reason] += 1
            self._reply(_BELL, now)
            return
        if not self.is_open or self.listen_only:
            self._bell(chr(line[0]), now)
            return
        if len(self._to_bus) >= self.queue_limit:
            self.overruns += 1
            self._flags |= 0x02  # transmit FIFO full
            self._reply(_BELL, now)
            return
        self._to_bus.append(msg)
        self.frames_from_host += 1
        self._reply(b"Z\r" if msg.is_extended_id else b"z\r", now)

    def _next_bus_frame(self) -> can.Message | None:
        """The next frame from the simulated bus that has an SLCAN form (others are counted)."""
        while True:
            try:
                msg = self.bus.recv(0.0)
            except can.CanError:
                return None
            if msg is None:
                return None
            if msg.is_error_frame or msg.is_fd:
                self.not_forwarded += 1
                continue
            return msg

    def _drain_bus(self) -> None:
        """Closed channel or no host: what the bus carries goes nowhere (counted)."""
        while (msg := self._next_bus_frame()) is not None:
            if not self.is_open:
                self.dropped_closed += 1
            else:
                self.dropped_no_host += 1

    def _forward(self, now: float) -> None:
        """Move frames both ways while the token bucket has bus time for them.

        Frames from the simulated bus are taken only when the bus could have carried them,
        so a burst beyond the bus capacity waits in the sender's queue (arbitration), not here.
        """
        if not (self.is_open and self.host_connected):
            self._to_bus.clear()
            self._drain_bus()
            return
        while True:
            start = max(self._bus_free_at, now - self.burst_window_s)
            if start > now:
                return
            if self._to_bus:  # the adapter's own controller transmits as soon as the bus is idle
                msg = self._to_bus.popleft()
                msg.timestamp = now
                try:
                    self.bus.send(msg)
                except can.CanError:
                    self.rejected["bus_send"] += 1
            else:
                next_msg = self._next_bus_frame()
                if next_msg is None:
                    return
                msg = next_msg
                stamp = int(now * 1000) if self.timestamps else None
                self._writer.write(format_frame(msg, stamp), now)
                self.frames_to_host += 1
            self._bus_free_at = start + frame_bits(msg) / self.bitrate
