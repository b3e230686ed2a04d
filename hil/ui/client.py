"""The UI's side of the channel: ``LiveLink`` (asyncio, runs in the Textual app's event loop) and
``SyncClient`` (blocking, for ``hil estop``, the benchmark and tests).

The heartbeat comes from the UI's own event loop on purpose: a UI that freezes stops sending it,
and the core's operator-presence failsafe notices.  ``LiveLink.send`` writes at once (an e-stop
does not wait for a timer); it never raises: a dead core is shown, not thrown.  ``abandon`` ends
the reconnecting (``hil.ui.app.LiveSource`` does when another core answers on the socket).
"""

from __future__ import annotations

import asyncio
import select
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.core.protocol import LineBuffer, ProtocolError, decode_line, encode_safe

RECONNECT_S = 0.5


class LiveLink:
    """A reconnecting connection to the core on ``path``; ``on_message(msg)`` for each message."""

    def __init__(self, path: Path, on_message: Callable[[dict[str, Any]], None],
                 on_status: Callable[[bool, str | None], None] | None = None, role: str = "ui") -> None:
        self.path = Path(path)
        self.on_message = on_message
        self.on_status = on_status or (lambda ok, why: None)
        self.role = role
        self._writer: asyncio.StreamWriter | None = None
        self._task: asyncio.Task[None] | None = None
        self.sent = 0
        self.send_failures = 0
        self.bad_lines = 0

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except (asyncio.CancelledError, Exception):
                pass
        self._close_writer()

    def abandon(self) -> None:
        """Close the connection and stop reconnecting (the core that answered is not this UI's);
        no status is reported for it: the caller says why."""
        self._close_writer()
        if self._task is not None:
            self._task.cancel()

    @property
    def connected(self) -> bool:
        return self._writer is not None

    def send(self, msg_type: str, **fields: Any) -> bool:
        """Write one message now; False if there is no connection (the caller shows it)."""
        w = self._writer
        if w is None or w.is_closing():
            self.send_failures += 1
            return False
        try:
            w.write(encode_safe(msg_type, **fields))
        except (OSError, RuntimeError):
            self.send_failures += 1
            return False
        self.sent += 1
        return True

    def _close_writer(self) -> None:
        w, self._writer = self._writer, None
        if w is not None:
            try:
                w.close()
            except Exception:
                pass

    async def _run(self) -> None:
        while True:
            try:
                reader, writer = await asyncio.open_unix_connection(str(self.path), limit=4 * 1024 * 1024)
            except OSError as exc:
                self.on_status(False, f"no core at {self.path} ({exc.strerror or exc})")
                await asyncio.sleep(RECONNECT_S)
                continue
            self._writer = writer
            self.send("hello", role=self.role)
            self.on_status(True, None)
            why = "the core closed the connection"
            try:
                while True:
                    line = await reader.readline()
                    if not line:
                        break
                    if not line.endswith(b"\n"):
                        break
                    try:
                        msg = decode_line(line)
                    except ProtocolError:
                        self.bad_lines += 1
                        continue
                    self.on_message(msg)
            except (OSError, asyncio.IncompleteReadError, ValueError) as exc:
                why = f"link lost ({exc})"
            self._close_writer()
            self.on_status(False, why)
            await asyncio.sleep(RECONNECT_S)


class SyncClient:
    """A blocking client: ``send``, and ``wait_for(predicate, timeout)`` over the incoming messages."""

    def __init__(self, path: Path, role: str = "monitor", timeout: float = 5.0) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        self.sock.settimeout(timeout)
        self.sock.connect(str(path))
        self.buf = LineBuffer()
        self.messages: list[dict[str, Any]] = []
        self.latest: dict[str, Any] | None = None  # the last snapshot's data
        self.send("hello", role=role)

    def send(self, msg_type: str, **fields: Any) -> None:
        self.sock.sendall(encode_safe(msg_type, **fields))

    def event(self, name: str, args: dict[str, Any] | None = None, **extra: Any) -> None:
        fields: dict[str, Any] = {"name": name, **extra}
        if args is not None:
            fields["args"] = args
        self.send("event", **fields)

    def pump(self, timeout: float) -> list[dict[str, Any]]:
        """Read what arrives within ``timeout`` seconds (at least one recv if data is ready)."""
        got: list[dict[str, Any]] = []
        r, _, _ = select.select([self.sock], [], [], max(0.0, timeout))
        if not r:
            return got
        data = self.sock.recv(1 << 20)
        if not data:
            raise ConnectionError("the core closed the connection")
        for line in self.buf.feed(data):
            if isinstance(line, ProtocolError):
                continue
            try:
                msg = decode_line(line)
            except ProtocolError:
                continue
            if msg["type"] == "snapshot":
                self.latest = msg["data"]
            got.append(msg)
        self.messages.extend(got)
        if len(self.messages) > 10000:
            del self.messages[:5000]
        return got

    def wait_for(self, pred: Callable[[dict[str, Any]], bool], timeout: float) -> dict[str, Any]:
        """The first message (from now on) for which ``pred`` is true; ``TimeoutError`` after ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no such message in time")
            for msg in self.pump(min(left, 0.2)):
                if pred(msg):
                    return msg

    def wait_state(self, states: str | tuple[str, ...], timeout: float) -> dict[str, Any]:
        want = (states,) if isinstance(states, str) else states
        if self.latest is not None and self.latest.get("state") in want:
            return self.latest
        return self.wait_for(lambda m: m["type"] == "snapshot" and m["data"].get("state") in want, timeout)["data"]

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
