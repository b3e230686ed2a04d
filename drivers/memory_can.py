"""An in-process CAN bus for the lockstep simulation: a python-can ``BusABC`` backend.

python-can's own ``virtual`` interface deep-copies every frame for every
receiver and goes through a thread-safe ``queue.Queue``; in a single-threaded
lockstep simulation at 100 Hz that costs more than the rest of the CAN path
together (measured ~25 us a frame).  This backend keeps python-can's contract
(``send``/``recv``, filters, ``shutdown``, the ``BusABC`` test suite's
semantics: a frame reaches every *other* bus on the channel, FIFO, never the
sender) with plain deques, and treats a sent ``can.Message`` as immutable, as
the drivers do.  It is registered with python-can as interface ``"memory"`` through
python-can's plugin entry point (``[project.entry-points."can.interface"]`` in
pyproject.toml), so ``can.Bus(interface="memory", channel=...)`` works.

Use ``virtual`` where threads share a bus (the wire simulation, tests of
threading); use this in the lockstep loop.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import can
from can.bus import LOG, BusABC
from mypy_extensions import mypyc_attr

_channels: dict[str, list["MemoryCanBus"]] = {}


@mypyc_attr(allow_interpreted_subclasses=True)  # tests make faulty buses from it
class MemoryCanBus(BusABC):
    """Frames go to every other bus on the same channel name, in order."""

    def __init__(self, channel: str = "memory", receive_own_messages: bool = False, **kwargs: Any) -> None:
        self.channel_info = f"memory channel {channel!r}"
        self._channel_name = str(channel)
        self._queue: deque[can.Message] = deque()
        self._receive_own = receive_own_messages
        self._open = True
        _channels.setdefault(self._channel_name, []).append(self)
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._open:
            raise can.CanOperationError("the memory bus is shut down")
        # The frame keeps the sender's timestamp, 0.0 included: the lockstep loop stamps its frames
        # with simulated time, and a wall-clock stamp (python-can's ``virtual`` stamps unset ones)
        # would make two runs of one seed record different logs.
        msg.channel = self._channel_name
        for bus in _channels.get(self._channel_name, ()):
            if bus is not self or self._receive_own:
                bus._queue.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """``BusABC.recv``; the lockstep loop's poll, ``recv(0)`` (five a tick), without its timing loop.

        With ``timeout`` 0 (or less) ``BusABC.recv`` makes exactly one ``_recv_internal`` attempt
        and returns its frame or None: done here directly (same filtering, same debug log line),
        without its two ``time()`` calls.  A positive or no timeout (a thread waiting for another's
        frame) goes to ``BusABC.recv``."""
        if timeout is None or timeout > 0.0:
            return super().recv(timeout)
        msg, already_filtered = self._recv_internal(timeout)
        if msg is not None and (already_filtered or self._matches_filters(msg)):
            if LOG.isEnabledFor(self.RECV_LOGGING_LEVEL):  # (what LOG.log asks first)
                LOG.log(self.RECV_LOGGING_LEVEL, "Received: %s", msg)
            return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """Never blocks (the lockstep loop polls); applies the filters itself so that a frame the filters
        drop does not hide a matching one queued behind it from ``recv(0)``."""
        if not self._open:
            raise can.CanOperationError("the memory bus is shut down")
        queue = self._queue
        while queue:
            msg = queue.popleft()
            if self._filters is None or self._matches_filters(msg):  # no filters: every frame matches
                return msg, True
        return None, True

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            peers = _channels.get(self._channel_name, [])
            if self in peers:
                peers.remove(self)
            if not peers:
                _channels.pop(self._channel_name, None)
        super().shutdown()

