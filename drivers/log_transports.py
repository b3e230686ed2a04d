"""Transports for field logs: taps that record what crosses a transport, and replay transports.

Recording sits between a driver and its transport, so what is logged is exactly
what the driver was handed, at the tick it was handed it:

* ``TapByteSource(source, record)``: ``read(now)`` passes the source's bytes on
  and calls ``record(now, data)`` for every non-empty read;
* ``TapCanBus(bus, write, clock)``: ``recv`` and ``send`` pass through, and every frame
  received (``rx``) or sent (``tx``) goes to ``write`` (``write_frame``: the ``/raw/can``
  signal's fields) at the loop time of the tick (``clock.now``).

Every other attribute (``error``, ``faults``, ``status``, ``open``, ``close``...)
is the wrapped transport's, so drivers and health see no difference.

Replay feeds the same drivers from the log (``hil.record.replay`` owns the reading):

* ``ReplayByteSource``: ``read(now)`` returns the recorded chunks whose tick
  time is <= now, in order;
* ``ReplayCanBus``: ``recv`` returns the recorded received frames due by the
  current tick (``set_time``); ``send`` drives nothing (no hardware in replay),
  it keeps the frames so replay can compare them with the recorded ones.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any, Protocol

import can
from mypy_extensions import mypyc_attr

from drivers.can_codec import new_frame
from drivers.transports import ByteSource

ByteRecord = Callable[[float, bytes], None]
# /raw/can's writer (hil.core.recording.SIGNALS): t, timestamp, id, direction, extended, remote,
# error, dlc, data.
FrameWrite = Callable[[float, float, int, str, bool, bool, bool, int, bytes], None]


class TickClock(Protocol):
    """The loop time of the tick being run (a CAN frame carries no loop time of its own)."""

    now: float


def write_frame(write: FrameWrite, t: float, direction: str, msg: can.Message) -> None:
    """One CAN frame, received (``rx``) or sent (``tx``), into /raw/can's writer at loop time ``t``."""
    write(t, msg.timestamp, msg.arbitration_id, direction, msg.is_extended_id, msg.is_remote_frame,
          msg.is_error_frame, msg.dlc, bytes(msg.data))


class TapByteSource:
    """A byte transport whose reads are also recorded."""

    def __init__(self, source: ByteSource, record: ByteRecord) -> None:
        self._source = source
        self._record = record

    def read(self, now: float) -> bytes:
        data = self._source.read(now)
        if data:
            self._record(now, data)
        return data

    def __getattr__(self, name: str) -> Any:  # error, faults, status(), open(), close()...
        return getattr(self._source, name)


class TapCanBus:
    """A CAN bus (python-can ``BusABC`` or ``ReconnectingCanBus``) whose frames are also recorded."""

    def __init__(self, bus: Any, write: FrameWrite, clock: TickClock) -> None:
        self._bus = bus
        self._write = write
        self._clock = clock

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self._bus.recv(timeout)
        if msg is not None:
            write_frame(self._write, self._clock.now, "rx", msg)
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout)
        write_frame(self._write, self._clock.now, "tx", msg)

    def shutdown(self) -> None:
        self._bus.shutdown()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)


def frame_from_dict(d: dict[str, Any]) -> can.Message:
    """A recorded frame (``/raw/can``'s payload as ``hil.record.log_reader.read_log`` gives it: data as bytes)."""
    return new_frame(int(d["id"]), bytes(d["data"]), float(d["timestamp"]), bool(d["extended"]), bool(d["remote"]),
                     bool(d["error"]), int(d["dlc"]))


class ReplayByteSource:
    """Recorded byte chunks, handed out at the tick they were read at."""

    def __init__(self) -> None:
        self._chunks: deque[tuple[float, bytes]] = deque()
        self.error: str | None = None

    def push(self, t: float, data: bytes) -> None:
        self._chunks.append((t, data))

    def read(self, now: float) -> bytes:
        chunks = self._chunks
        out = []
        while chunks and chunks[0][0] <= now:
            out.append(chunks.popleft()[1])
        return b"".join(out)

    def open(self) -> None:
        pass

    def close(self) -> None:
        pass


@mypyc_attr(allow_interpreted_subclasses=True)  # an import counts what it hands out
class ReplayCanBus:
    """Recorded received frames for the encoder driver; sent frames kept, never driven."""

    def __init__(self) -> None:
        self._rx: deque[tuple[float, can.Message]] = deque()
        self.sent: list[can.Message] = []
        self.now = float("-inf")

    def push(self, t: float, msg: can.Message) -> None:
        self._rx.append((t, msg))

    def set_time(self, now: float) -> None:
        self.now = now

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._rx and self._rx[0][0] <= self.now:
            return self._rx.popleft()[1]
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def take_sent(self) -> list[can.Message]:
        sent, self.sent = self.sent, []
        return sent

    def shutdown(self) -> None:
        pass
