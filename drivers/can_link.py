"""A reconnecting CAN bus: python-can's ``recv``/``send``/``shutdown`` that never blocks the loop.

``ReconnectingCanBus(interface, channel, bitrate, **kwargs)`` builds its bus with
``open_can_bus`` (below; any python-can interface: ``memory``,
``virtual``, ``slcan`` on a CANable or a pty, ``socketcan``...) and stands in for a
``can.BusABC`` in ``EncoderDriver`` and ``ServoDriver`` (which may share one).

Faults:

* A ``CanError``/``OSError`` (or any other exception) from the bus -- the USB
  adapter unplugged, its pty gone -- shuts the bus down, sets ``error`` (naming
  interface and channel), counts ``faults["bus_error"]`` and goes to state
  ``error``.  Later ``recv``/``send`` calls reopen it with exponential back-off
  (``backoff_initial_s`` doubling to ``backoff_max_s``, reset once the reopened bus
  has carried a frame).  The attempt is the interface's constructor: for
  ``slcan`` that is a non-blocking open of the serial port and five short writes
  (``open_can_bus`` turns python-can's 2 s post-open sleep off); an interface
  whose constructor blocks would block here too.
* While down, ``recv`` returns ``None`` at once (whatever its timeout) and ``send``
  raises ``can.CanOperationError`` -- which the drivers count as ``send_failed``.
  ``send`` passes a ``send_timeout_s`` timeout (5 ms) to interfaces that take one
  (socketcan waits on the socket that long at most; slcan never waits, see below); a
  timeout or a full transmit buffer is counted (``send_timeouts``) and raised, but it
  is not a reason to reconnect.
* A line python-can cannot parse (slcan raises ``ValueError``/``IndexError`` on a
  garbled line, and ``NonBlockingSlcanBus`` ``GarbledLine`` on one that is not
  ASCII, e.g. line noise ``\\xff\\r``) is counted as ``faults["garbled"]`` and
  skipped: the bus stays up.
* A bus that has carried frames and then hears none for ``silent_reopen_s``
  (``SILENT_REOPEN_S``, 1 s) is reopened through the same path
  (``faults["silent"]``): an adapter whose channel was closed under it (its ``C``
  command from elsewhere, a firmware reset) sends nothing until it is opened
  again.  On the boat's bus the encoders alone send 100 frames a second, and the
  ``encoder_stale``/``dac_silent`` failsafes (0.2 s, 0.25 s) have acted long before
  1 s; a reopened bus is reopened for silence again only once it has carried a
  frame, so a bus with no node on it is not reopened over and over.
* A device another process holds (``drivers.transports.DeviceInUse``, another core
  on the same adapter) fails to open: ``faults["in_use"]`` and ``in_use``.
* ``bus.state`` is read every ``state_poll_s`` (interfaces without error-state
  support always say ACTIVE): ERROR (bus-off) counts ``faults["bus_off"]`` and
  restarts the bus, as a CAN controller needs after bus-off; entering PASSIVE
  counts ``faults["error_passive"]`` and is shown in ``bus_state``.
* Error frames are passed on (the encoder driver counts them as rejects) and
  counted in ``error_frames``.

``NonBlockingSlcanBus`` is python-can's slcan interface with one change, the write:
python-can writes each line with pyserial's write timeout and then ``tcdrain``s; a
full transmit buffer blocks for the timeout (forever without one) and, on a busy
machine, pyserial raises its write timeout even after a line went out whole (it
checks the clock between the write and the return: with five CPU-bound processes
on this 2-core machine, 7 of 15 runs of 240 sends hit it, about one send in 500).  This class queues each line and writes it with one
non-blocking ``os.write`` (the rest of a partial write goes out on the next send or
recv); when more than ``max_tx_bytes`` are waiting the send raises
``can.CanTimeoutError`` (a transient: counted in ``send_timeouts``, no reconnect).
It also opens the adapter exclusively: before the first line goes to the adapter it
takes the lock pyserial's ``exclusive=True`` takes (``flock``) on python-can's serial
port, so a second process neither opens the adapter nor writes its ``C``/``O``
commands to it (``DeviceInUse``); and a received line that is not ASCII raises
``GarbledLine`` (a ``ValueError``) with the line dropped, where python-can raises
``CanOperationError``, its error for a failed port, and keeps the bytes.
``open_can_bus("slcan", ...)`` builds this class.  Everything else -- the commands on
open and close, the parsing of received lines -- is python-can's.

python-can's slcan returns ``None`` from ``recv`` for every line that is not a frame
(the adapter's ``z``/``\\r`` acknowledgements), so a frame queued behind an ack
would wait one tick; ``recv`` therefore retries (a bounded number of times)
while the serial port still has bytes waiting.

Filters given to ``set_filters`` are re-applied on every reopen.  ``shutdown`` (the
owner's, after the drivers' last frame: the servo's 0 V) shuts python-can's bus down,
so it closes the adapter's channel and port and never warns that it "was not properly
shut down".
"""

from __future__ import annotations

import time
from typing import Any, Callable

import can
import serial
from can.interfaces.slcan import slcanBus

from drivers.transports import OK, DeviceInUse, Reconnecting, lock_exclusive, write_nonblocking


# python-can's slcan interface sleeps 2 s after opening the port (for adapters that reset on open) and
# reads with a 1 ms serial timeout; neither may happen inside the control loop.
_NONBLOCKING_DEFAULTS: dict[str, dict[str, object]] = {"slcan": {"sleep_after_open": 0.0, "timeout": 0.0}}


def open_can_bus(interface: str, channel: str, bitrate: int | None = None, **kwargs: Any) -> can.BusABC:
    """A python-can bus; ``memory``/``virtual`` need no hardware.  Errors name the interface and channel.

    ``slcan`` is python-can's slcan interface with non-blocking line writes
    (``NonBlockingSlcanBus`` below), opened without python-can's 2 s post-open
    sleep and with a 0 s serial read timeout unless the caller says otherwise, so opening
    it, ``send`` and ``recv(0)`` never block.
    """
    for key, value in _NONBLOCKING_DEFAULTS.get(interface, {}).items():
        kwargs.setdefault(key, value)
    try:
        if interface == "slcan":
            return NonBlockingSlcanBus(channel, bitrate=bitrate, **kwargs)
        if bitrate is not None and interface != "virtual":
            return can.Bus(interface=interface, channel=channel, bitrate=bitrate, **kwargs)
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except DeviceInUse:
        raise
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise OSError(f"CAN interface {interface!r} channel {channel!r}: {exc}") from exc


BusFactory = Callable[..., can.BusABC]

MAX_SKIPS_PER_RECV = 64  # garbled lines / non-frame lines skipped in one recv call
SILENT_REOPEN_S = 1.0  # a bus that carried frames and then none for this long is reopened (module docstring)


class ReconnectingCanBus(Reconnecting):
    """A python-can bus that reopens itself with back-off and never raises from ``recv``."""

    def __init__(
        self,
        interface: str,
        channel: str,
        bitrate: int | None = None,
        *,
        backoff_initial_s: float = 0.1,
        backoff_max_s: float = 2.0,
        clock: Callable[[], float] = time.monotonic,
        send_timeout_s: float = 0.005,
        state_poll_s: float = 0.25,
        silent_reopen_s: float = SILENT_REOPEN_S,
        bus_factory: BusFactory = open_can_bus,
        **bus_kwargs: Any,
    ) -> None:
        super().__init__(f"CAN {interface} {channel}", backoff_initial_s, backoff_max_s, clock)
        self.interface, self.channel, self.bitrate = interface, channel, bitrate
        self.channel_info = f"reconnecting {interface} channel {channel!r}"
        self.send_timeout_s = send_timeout_s
        self.state_poll_s = state_poll_s
        self.silent_reopen_s = silent_reopen_s
        self._factory = bus_factory
        self._kwargs = bus_kwargs
        self._filters: can.typechecking.CanFilters | None = bus_kwargs.pop("can_filters", None)
        self.bus: can.BusABC | None = None
        self.bus_state: str | None = None  # "active" | "passive" (while up), None while down
        self.frames_received = 0
        self.frames_sent = 0
        self.error_frames = 0
        self.send_timeouts = 0
        self._next_state_poll = 0.0
        self._last_frame_t: float | None = None  # since the last open; None until it carried one

    # -- the BusABC subset the drivers use --------------------------------------------------

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame, or ``None`` (nothing there, or the bus is down); never raises."""
        if not self._ensure_open():
            return None
        self._poll_bus_state()
        bus = self.bus
        if bus is None:
            return None
        wait = timeout
        for _ in range(MAX_SKIPS_PER_RECV):
            try:
                msg = bus.recv(wait)
            except (ValueError, IndexError):  # python-can could not parse what the adapter sent
                self.faults["garbled"] += 1
                wait = 0.0
                continue
            except Exception as exc:  # noqa: BLE001 - CanError, OSError, SerialException...: the bus failed
                self._fault("bus_error", exc)
                return None
            if msg is not None:
                self.frames_received += 1
                if msg.is_error_frame:
                    self.error_frames += 1
                self._last_frame_t = self.clock()
                self._proven()
                return msg
            if not _bytes_waiting(bus):
                break
            wait = 0.0
        self._check_silence()
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send, or raise ``can.CanOperationError`` (bus down, or the send failed); never blocks long."""
        if not self._ensure_open():
            raise can.CanOperationError(f"{self.name}: bus down: {self.error}")
        self._poll_bus_state()
        bus = self.bus
        if bus is None:
            raise can.CanOperationError(f"{self.name}: bus down: {self.error}")
        limit = self.send_timeout_s if timeout is None else min(timeout, self.send_timeout_s)
        try:
            bus.send(msg, timeout=limit)
        except Exception as exc:  # noqa: BLE001
            if _is_timeout(exc):
                self.send_timeouts += 1
                raise can.CanOperationError(f"{self.name}: send timed out: {exc}") from exc
            self._fault("bus_error", exc)
            raise can.CanOperationError(f"{self.name}: send failed: {exc}") from exc
        self.frames_sent += 1
        self._proven()

    def shutdown(self) -> None:
        """Shut the bus down; it stays down until ``open()``."""
        self.close()

    def set_filters(self, filters: can.typechecking.CanFilters | None = None) -> None:
        self._filters = filters
        if self.bus is not None:
            self.bus.set_filters(filters)

    @property
    def filters(self) -> can.typechecking.CanFilters | None:
        return self._filters

    def __enter__(self) -> "ReconnectingCanBus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    def status(self) -> dict[str, object]:
        out = super().status()
        out.update(
            interface=self.interface,
            channel=self.channel,
            bus_state=self.bus_state,
            frames_received=self.frames_received,
            frames_sent=self.frames_sent,
            error_frames=self.error_frames,
            send_timeouts=self.send_timeouts,
        )
        return out

    # -- Reconnecting -----------------------------------------------------------------------

    def _do_open(self) -> None:
        bus = self._factory(self.interface, self.channel, self.bitrate, **self._kwargs)
        self.bus = bus
        if self._filters is not None:
            bus.set_filters(self._filters)
        self.bus_state = "active"
        self._next_state_poll = self.clock() + self.state_poll_s
        self._last_frame_t = None

    def _do_close(self) -> None:
        bus, self.bus, self.bus_state = self.bus, None, None
        if bus is None:
            return
        try:
            bus.shutdown()
        except Exception:  # noqa: BLE001 - slcan writes "C" on shutdown, which fails on a vanished port
            port = getattr(bus, "serialPortOrig", None)  # ... and then leaves its serial port open
            if port is not None:
                try:
                    port.close()
                except Exception:  # noqa: BLE001
                    pass

    # -- internals --------------------------------------------------------------------------

    def _check_silence(self) -> None:
        if self._last_frame_t is None or self.state != OK:
            return
        silent_s = self.clock() - self._last_frame_t
        if silent_s > self.silent_reopen_s:
            self._fault("silent", f"no frame for {silent_s:.1f} s (the adapter's channel closed?): reopening")

    def _poll_bus_state(self) -> None:
        if self.state != OK or self.bus is None:
            return
        now = self.clock()
        if now < self._next_state_poll:
            return
        self._next_state_poll = now + self.state_poll_s
        try:
            state = self.bus.state
        except Exception as exc:  # noqa: BLE001
            self._fault("bus_error", exc)
            return
        if state is can.BusState.ERROR:
            self._fault("bus_off", "controller is bus-off")
        elif state is can.BusState.PASSIVE:
            if self.bus_state != "passive":
                self.faults["error_passive"] += 1
            self.bus_state = "passive"
        else:
            self.bus_state = "active"


def _bytes_waiting(bus: can.BusABC) -> bool:
    """Whether a serial-line interface (slcan) still holds unread bytes after returning ``None``."""
    port = getattr(bus, "serialPortOrig", None)
    if port is None:
        return False
    try:
        return bool(port.in_waiting)
    except Exception:  # noqa: BLE001 - the next recv reports a failing port
        return False


def _is_timeout(exc: BaseException) -> bool:
    return _caused_by(exc, (TimeoutError, can.CanTimeoutError, serial.SerialTimeoutException)) is not None


def _caused_by(exc: BaseException, kinds: tuple[type[BaseException], ...]) -> BaseException | None:
    """The first of ``exc`` and its causes (python-can wraps errors in its own) that is one of ``kinds``."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, kinds):
            return seen
        seen = seen.__cause__
    return None


class GarbledLine(ValueError):
    """A received slcan line that is not ASCII (line noise): dropped, as any line python-can cannot parse."""


class NonBlockingSlcanBus(slcanBus):
    """python-can's slcan bus, opened exclusively, whose line writes never block and whose
    non-ASCII lines are garbled lines (see the module docstring)."""

    def __init__(self, channel: str, *args: Any, max_tx_bytes: int = 4096, **kwargs: Any) -> None:
        self._tx = bytearray()
        self.max_tx_bytes = max_tx_bytes
        self.tx_dropped = 0
        self._locked = False
        try:
            super().__init__(channel, *args, **kwargs)
        except Exception as exc:
            port = getattr(self, "serialPortOrig", None)  # python-can leaves it open when its set-up fails
            if port is not None:
                port.close()
            in_use = _caused_by(exc, (DeviceInUse,))
            if in_use is not None:
                raise in_use from None
            raise

    def _write(self, string: str) -> None:
        fd = getattr(self.serialPortOrig, "fd", None)
        if not isinstance(fd, int):  # a pyserial URL handler (loop://...): python-can's own write
            super()._write(string)
            return
        if not self._locked:  # python-can's first write, right after it opened the port
            lock_exclusive(fd, str(self.serialPortOrig.port))
            self._locked = True
        self._flush_tx()
        line = string.encode() + self.LINE_TERMINATOR
        if len(self._tx) + len(line) > self.max_tx_bytes:
            self.tx_dropped += 1
            waiting = len(self._tx)
            raise can.CanTimeoutError(f"slcan {self.serialPortOrig.port}: transmit buffer full ({waiting} bytes waiting)")
        self._tx += line
        self._flush_tx()

    def _flush_tx(self) -> None:
        if not self._tx:
            return
        fd = getattr(self.serialPortOrig, "fd", None)
        if not isinstance(fd, int):
            return
        try:
            n = write_nonblocking(fd, self._tx)
        except OSError as exc:
            raise can.CanOperationError(f"Could not write to serial device: {exc}") from exc
        del self._tx[:n]

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._flush_tx()
        return super()._recv_internal(timeout)

    def _read(self, timeout: float | None) -> str | None:
        try:
            return super()._read(timeout)
        except can.CanOperationError as exc:
            if not isinstance(exc.__cause__, UnicodeDecodeError):
                raise
            line = bytes(self._buffer)
            self._buffer.clear()  # python-can decodes before clearing: the bytes would start the next line
            raise GarbledLine(f"not an slcan line: {line[:32]!r}") from exc

    @property
    def tx_pending(self) -> int:
        return len(self._tx)
