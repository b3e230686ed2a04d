"""The core <-> UI channel: JSON lines over an ``AF_UNIX`` ``SOCK_STREAM`` socket.

One message per line, UTF-8 JSON objects, each with ``"v"`` (``VERSION``) and ``"type"``.
The socket lives in a directory only its user can enter (mode 0700), so the channel is not
reachable from the network nor from other users.

Core -> UI:

* ``hello``: ``{"v", "type": "hello", "core": "sim"|"boat", "rate_hz", "mission": {...}, "pid",
  "instance" (this core's identity: a UI attaches to one core only), "client" (this connection's number)}``,
  then the recent failsafe events and transitions in time order
* ``snapshot``: ``{"type": "snapshot", "data": Core.snapshot(t)}`` at about 20 Hz
* ``transition`` / ``failsafe``: one chart transition / failsafe event (``data``), never dropped; a
  failsafe is sent before the transition it caused
* ``result``: what became of an event the client sent (``id``, ``event``, ``state_before``,
  ``state``, ``refused`` (the reasons the supervisor refused *this* event with: an arm's failed
  checks, a mode's error, ``not_in_<state>``), ``accepted``)
* ``estop``: an e-stop was acted on (``recv_mono_ns``, ``recovery_mono_ns``, ``pressed_mono_ns``,
  ``state``, ``client`` and ``role`` of the sender, ``queued``: sent after the sender's link came
  back); sent to every client
* ``bye``: the core is closing (``reason``, e.g. ``core stopped: SIGTERM``), its last message
* ``error``: a client's message was refused (``error``: why); the connection stays open

UI -> core:

* ``heartbeat``: the operator's UI is alive (the core's operator-presence failsafe watches it)
* ``event``: ``{"type": "event", "name", "args"?, "id"?, "pressed_mono_ns"?, "queued"?}`` (``OPERATOR_EVENTS``)
* ``load_mission``: ``{"type": "load_mission", "path", "id"?}``
* ``hello``: optional, ``{"type": "hello", "role": "ui"|"monitor"|"estop"}``

Times named ``*_mono_ns`` are ``time.monotonic_ns()``, one clock for every process on the host.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from supervisor.supervisor import OPERATOR_EVENTS  # noqa: F401 - one list of the operator's events: the supervisor's

VERSION = 1
MAX_LINE_BYTES = 1 << 20  # a line longer than this is a broken client, not a message



def _default_socket() -> Path:
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    base = Path(runtime) / "hil" if runtime else Path(f"/tmp/hil-{os.getuid()}")
    return base / "core.sock"


DEFAULT_SOCKET: Path = _default_socket()


class ProtocolError(ValueError):
    """A line that is not a message of this protocol."""


def prepare_socket_dir(path: Path) -> None:
    """Create the socket's directory with mode 0700 (and tighten it if it exists and is ours)."""
    d = path.parent
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = d.stat()
    if st.st_uid == os.getuid() and st.st_mode & 0o077:
        os.chmod(d, 0o700)


def encode(msg_type: str, **fields: Any) -> bytes:
    """One message as a line of bytes."""
    return (json.dumps({"v": VERSION, "type": msg_type, **fields}, separators=(",", ":"), allow_nan=False,
                       default=_default) + "\n").encode()


def _default(obj: Any) -> Any:
    if isinstance(obj, (tuple, set, frozenset)):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    return repr(obj)


def encode_safe(msg_type: str, **fields: Any) -> bytes:
    """``encode``, with NaN / infinity turned into null (JSON has none)."""
    try:
        return encode(msg_type, **fields)
    except ValueError:
        return encode(msg_type, **_clean(fields))


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return v if v == v and v not in (float("inf"), float("-inf")) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def decode_line(line: bytes) -> dict[str, Any]:
    """A line as a message; ``ProtocolError`` saying why not."""
    try:
        msg = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ProtocolError(f"malformed JSON: {exc}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("a message must be a JSON object")
    if msg.get("v") != VERSION:
        raise ProtocolError(f"protocol version {msg.get('v')!r} not supported (this side speaks {VERSION})")
    if not isinstance(msg.get("type"), str):
        raise ProtocolError("a message needs a string 'type'")
    return msg


class LineBuffer:
    """Bytes in, complete lines out; a line over ``MAX_LINE_BYTES`` is dropped and reported."""

    def __init__(self, max_line: int = MAX_LINE_BYTES) -> None:
        self._buf = bytearray()
        self._max = max_line
        self._discarding = False

    def feed(self, data: bytes) -> Iterator[bytes | ProtocolError]:
        self._buf += data
        while True:
            i = self._buf.find(b"\n")
            if i < 0:
                if len(self._buf) > self._max:
                    self._buf.clear()
                    if not self._discarding:
                        self._discarding = True
                        yield ProtocolError(f"line longer than {self._max} bytes")
                return
            line = bytes(self._buf[:i])
            del self._buf[: i + 1]
            if self._discarding:
                self._discarding = False
                continue
            if line.strip():
                yield line
