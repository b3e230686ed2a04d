"""A real serial port as a ``ByteSource`` that never blocks, never raises, and reopens itself.

``SerialByteLink`` opens a port through ``serial.serial_for_url`` (a device path such
as ``/dev/ttyUSB0``, ``/dev/serial/by-id/...`` or a pty's ``/dev/pts/N``, or a pyserial
URL such as ``loop://``) with a zero read timeout, and ``read(now)`` returns whatever
bytes are waiting (at most ``max_read_bytes``) in one non-blocking call.  The port is
opened exclusively (pyserial's ``exclusive=True``: an ``flock`` on it), so a second
process cannot open it and steal its bytes; a port another process holds fails to open
with ``DeviceInUse`` (``faults["in_use"]``, retried with the back-off as below).

Faults: when the port goes away (an unplugged USB adapter, a pty whose master
closed) pyserial reports it on the next read -- EIO, or "ready to read but returned no
data" -- and the link closes the port, sets ``error`` (naming the port), counts the
reason in ``faults`` (``read_error``, ``write_error``, ``node_gone``, ``open_failed``) and
goes to state ``error``.  Later reads (and writes) reopen it with exponential back-off
(``backoff_initial_s`` doubling to ``backoff_max_s``, reset once the reopened port has
delivered bytes), so a missing device costs one failed ``open()`` -- a non-blocking
``O_NONBLOCK`` open -- every few seconds at most.  Every ``node_check_s`` the link also
checks that the device path still names the device it has open (``stat`` vs
``fstat``); a vanished or re-pointed node (udev removes and recreates
``/dev/serial/by-id`` links on unplug/replug) closes the port so the new device is
opened.  That is how a reopened device at a new ``/dev/ttyUSBn`` or ``/dev/pts/N`` is
found: open the stable symlink, not the numbered node.

``write(data)`` (for devices we command) queues up to ``max_tx_bytes`` and writes what
the port takes without blocking; the rest goes out on later reads/writes.  Bytes that
cannot be queued, or are pending when the port fails, are dropped and counted in
``bytes_dropped``.  Bytes written while the port is closed are lost, as on a wire.

``PortBase._read_source`` copies ``error`` and ``faults`` into the driver's health.
Settings that cannot be right (a bytesize of 9, parity "X", an empty port name) raise
``ValueError`` at construction: they are configuration errors, not device faults.
"""

from __future__ import annotations

import os
import time
from typing import Callable

import serial

from drivers.transports import DeviceInUse, Reconnecting, write_nonblocking

_PARITY = {
    "N": serial.PARITY_NONE,
    "NONE": serial.PARITY_NONE,
    "E": serial.PARITY_EVEN,
    "EVEN": serial.PARITY_EVEN,
    "O": serial.PARITY_ODD,
    "ODD": serial.PARITY_ODD,
    "M": serial.PARITY_MARK,
    "MARK": serial.PARITY_MARK,
    "S": serial.PARITY_SPACE,
    "SPACE": serial.PARITY_SPACE,
}
_STOPBITS = {"1": serial.STOPBITS_ONE, "1.5": serial.STOPBITS_ONE_POINT_FIVE, "2": serial.STOPBITS_TWO}


def serial_settings(bytesize: int | str, parity: str, stopbits: float | int | str) -> tuple[int, str, float]:
    """Config-style serial settings (``8``/``"8"``, ``"N"``/``"none"``, ``1``/``"1.5"``) as pyserial's values."""
    try:
        size = int(bytesize)
    except (TypeError, ValueError):
        size = 0
    if size not in (5, 6, 7, 8):
        raise ValueError(f"bytesize must be 5, 6, 7 or 8, got {bytesize!r}")
    par = _PARITY.get(str(parity).strip().upper())
    if par is None:
        raise ValueError(f"parity must be one of N E O M S (or none/even/odd/mark/space), got {parity!r}")
    stop_key = str(stopbits).strip()
    stop_key = {"1.0": "1", "2.0": "2"}.get(stop_key, stop_key)
    if stop_key not in _STOPBITS:
        raise ValueError(f"stopbits must be 1, 1.5 or 2, got {stopbits!r}")
    return size, par, _STOPBITS[stop_key]


class SerialByteLink(Reconnecting):
    """A pyserial port read without blocking, reopened with back-off when it fails."""

    def __init__(
        self,
        port: str,
        baudrate: int,
        *,
        bytesize: int | str = 8,
        parity: str = "N",
        stopbits: float | int | str = 1,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
        node_check_s: float = 0.5,
        max_read_bytes: int = 4096,
        max_tx_bytes: int = 65536,
    ) -> None:
        if not port:
            raise ValueError("serial port name is empty")
        if int(baudrate) <= 0:
            raise ValueError(f"baudrate must be positive, got {baudrate!r}")
        super().__init__(f"serial port {port}", backoff_initial_s, backoff_max_s, clock)
        self.port = port
        self.baudrate = int(baudrate)
        self.bytesize, self.parity, self.stopbits = serial_settings(bytesize, parity, stopbits)
        self.node_check_s = node_check_s
        self.max_read_bytes = max_read_bytes
        self.max_tx_bytes = max_tx_bytes
        self.bytes_read = 0
        self.bytes_written = 0
        self.bytes_dropped = 0
        self.serial: serial.SerialBase | None = None
        self._fd: int | None = None
        self._rdev: int | None = None
        self._next_node_check = 0.0
        self._tx = bytearray()
        self._is_url = "://" in port

    # -- ByteSource ------------------------------------------------------------------------

    def read(self, now: float) -> bytes:
        """The bytes waiting now (possibly none); never blocks, never raises."""
        if not self._ensure_open():
            return b""
        ser = self.serial
        assert ser is not None
        try:
            if self._tx:
                self._flush_tx()
                if self.serial is None:
                    return b""
            data = ser.read(self.max_read_bytes)
        except Exception as exc:  # noqa: BLE001 - SerialException, OSError, PortNotOpenError: all mean "gone"
            self._fault("read_error", exc)
            return b""
        if data:
            self.bytes_read += len(data)
            self._proven()
        if self._rdev is not None and self.clock() >= self._next_node_check:
            self._check_node()
        return data

    def write(self, data: bytes) -> int:
        """Queue ``data`` and write what the port takes now; the number of bytes accepted (0 while down)."""
        if not data:
            return 0
        if not self._ensure_open():
            self.bytes_dropped += len(data)
            return 0
        room = max(0, self.max_tx_bytes - len(self._tx))
        accepted = data[:room]
        self.bytes_dropped += len(data) - len(accepted)
        self._tx += accepted
        self._flush_tx()
        return len(accepted)

    @property
    def tx_pending(self) -> int:
        return len(self._tx)

    def status(self) -> dict[str, object]:
        out = super().status()
        out.update(port=self.port, bytes_read=self.bytes_read, bytes_written=self.bytes_written,
                   bytes_dropped=self.bytes_dropped)
        return out

    # -- Reconnecting ----------------------------------------------------------------------

    def _do_open(self) -> None:
        ser = serial.serial_for_url(
            self.port,
            baudrate=self.baudrate,
            bytesize=self.bytesize,
            parity=self.parity,
            stopbits=self.stopbits,
            timeout=0,
            exclusive=True,
            do_not_open=True,
        )
        try:
            ser.open()  # posix: os.open(O_NONBLOCK), flock(LOCK_NB), termios: never waits for the device
        except serial.SerialException as exc:
            # pyserial's text repeats the port's name twice around the OS's reason; the reason alone
            # (the link's name already names the port).
            reason = exc.__context__
            if isinstance(reason, BlockingIOError):  # the flock: another process has the port open
                raise DeviceInUse(self.port) from exc
            if isinstance(reason, OSError) and reason.strerror:
                raise OSError(reason.errno, reason.strerror) from exc
            raise
        self.serial = ser
        fd = getattr(ser, "fd", None)
        self._fd = fd if isinstance(fd, int) else None
        self._rdev = None
        if self._fd is not None and not self._is_url:
            self._rdev = os.fstat(self._fd).st_rdev
            self._next_node_check = self.clock() + self.node_check_s

    def _do_close(self) -> None:
        ser, self.serial, self._fd, self._rdev = self.serial, None, None, None
        if self._tx:
            self.bytes_dropped += len(self._tx)
            self._tx.clear()
        if ser is None:
            return
        try:
            ser.reset_output_buffer()  # a tty's close() waits for pending output to drain
        except Exception:  # noqa: BLE001 - the port may already be gone
            pass
        try:
            ser.close()
        except Exception:  # noqa: BLE001
            pass

    # -- internals -------------------------------------------------------------------------

    def _flush_tx(self) -> None:
        ser = self.serial
        if ser is None or not self._tx:
            return
        try:
            if self._fd is not None:
                n = write_nonblocking(self._fd, self._tx)
            else:  # a URL handler: loop:// keeps a bounded queue whose put() blocks when it is full
                room = _room(ser, len(self._tx))
                n = (ser.write(bytes(self._tx[:room])) or 0) if room else 0
        except Exception as exc:  # noqa: BLE001
            self._fault("write_error", exc)
            return
        del self._tx[:n]
        self.bytes_written += n

    def _check_node(self) -> None:
        """The device path must still name the device we have open (unplug, udev re-pointing a link)."""
        self._next_node_check = self.clock() + self.node_check_s
        try:
            rdev = os.stat(self.port).st_rdev
        except OSError as exc:
            self._fault("node_gone", exc)
            return
        if rdev != self._rdev:
            self._fault("node_gone", f"{self.port} now names another device")


def _room(ser: serial.SerialBase, wanted: int) -> int:
    """How much a URL handler takes without blocking: all of it, unless it has a bounded buffer."""
    size = getattr(ser, "buffer_size", None)
    if not isinstance(size, int):
        return wanted
    return max(0, min(wanted, size - ser.in_waiting))
