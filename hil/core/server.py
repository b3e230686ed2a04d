"""The core's side of the UI channel: a non-blocking ``AF_UNIX`` server polled from the loop.

``CoreServer.poll(t)`` runs in the loop's ``before_read`` hook, in the loop's own thread, so
nothing else ever touches the core's state.  Each poll accepts, reads what has arrived, hands
operator events to ``Core.post_event`` (an e-stop read in tick k's hook is consumed by tick k's
update), and every ``publish_every`` ticks sends a snapshot.  ``after_update(t)`` (optional, run
after the tick's update) reports what became of the events; without it the next poll does.

The loop never waits on a client: sockets are non-blocking, one ``send`` per client per tick,
and each client has a bounded output buffer.  A slow client loses snapshots (counted); one whose
buffer of must-deliver messages (transitions, results) overflows is disconnected.  A client that
vanishes is closed.  Bad input (malformed JSON, unknown type or event, bad arguments) is counted
per reason and answered with an ``error`` message; nothing a client sends can raise into the loop.
"""

from __future__ import annotations

import errno
import os
import socket
import sys
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common.history import History
from hil.core.protocol import OPERATOR_EVENTS, LineBuffer, ProtocolError, decode_line, encode_safe, prepare_socket_dir

RECV_BYTES = 65536
SNAPSHOT_BUFFER_BYTES = 64 * 1024  # above this a client gets no new snapshot until it has read
MAX_BUFFER_BYTES = 4 * 1024 * 1024  # above this (must-deliver messages) the client is dropped
MAX_CLIENTS = 16
HISTORY = 200  # transitions / failsafe events sent to a client when it connects


class SocketInUse(RuntimeError):
    """Another core is already serving on this socket."""


@dataclass
class _Client:
    sock: socket.socket
    cid: int
    buf: LineBuffer = field(default_factory=LineBuffer)
    out: bytearray = field(default_factory=bytearray)
    role: str = "ui"
    dropped_snapshots: int = 0
    errors: Counter[str] = field(default_factory=Counter)
    closed: bool = False


@dataclass
class _Pending:
    client: _Client | None
    name: str
    msg_id: Any
    state_before: str
    tick: int
    recv_mono_ns: int
    pressed_mono_ns: int | None = None
    refusals_before: int | None = None  # supervisor.refusals.total when posted: its own refusals follow
    queued: bool = False  # an e-stop the client queued while its link was down


class CoreServer:
    """Serve ``core`` (a ``hil.core.runtime.Core``) on the Unix socket ``path``."""

    def __init__(self, core: Any, path: Path, *, kind: str = "sim", rate_hz: float = 100.0,
                 publish_every: int = 5) -> None:
        self.core = core
        self.path = Path(path)
        self.kind = kind
        self.rate_hz = rate_hz
        self.publish_every = max(1, publish_every)
        self.clients: list[_Client] = []
        self.errors: Counter[str] = Counter()  # bad input, by reason (every client)
        self.internal_errors: list[str] = []  # the server's own bugs: counted, reported once, never raised
        self._mission_version = getattr(core, "mission_version", 0)
        self._plan = getattr(getattr(core, "supervisor", None), "planned_path", None)  # the map's planned path
        self.estops: list[dict[str, Any]] = []  # every e-stop acted on (the benchmark reads them)
        self.snapshots_sent = 0
        self._sock: socket.socket | None = None
        self.instance = uuid.uuid4().hex[:12]  # this server's identity in its hello (a pid can be reused)
        self._ids = 0
        self._tick = 0
        self._pending: list[_Pending] = []
        self._sent_transitions = 0
        self._sent_failsafes = 0

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        prepare_socket_dir(self.path)
        if self.path.exists() or self.path.is_symlink():
            probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            try:
                probe.connect(str(self.path))
            except OSError:
                self.path.unlink()  # a dead core's socket
            else:
                raise SocketInUse(f"{self.path}: a core is already running there")
            finally:
                probe.close()
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(str(self.path))
        os.chmod(self.path, 0o600)
        s.listen(8)
        s.setblocking(False)
        self._sock = s

    def close(self, reason: str | None = None) -> None:
        """Stop serving; every client is told first (``bye`` with ``reason``) that the core is closing."""
        self._broadcast(encode_safe("bye", reason=reason or "the core is stopping"))
        for c in list(self.clients):
            self._flush(c)
            self._drop(c)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            try:
                self.path.unlink()
            except OSError:
                pass

    # ------------------------------------------------------------ the hooks
    def poll(self, t: float) -> None:
        """The loop's ``before_read`` hook: accept, read, post events, publish, send."""
        try:
            self._resolve(final=False)
            self._tick += 1
            self._accept()
            for c in list(self.clients):
                self._read(c, t)
            if self._tick % self.publish_every == 0 and self.clients:
                self._publish(t)
            for c in list(self.clients):
                self._flush(c)
        except Exception as exc:  # a bug here must not stop the boat's loop
            self._internal(exc)

    def after_update(self, t: float) -> None:
        """Run after the tick's update: report the events it consumed (the e-stop's Recovery), and
        send the map again when the core has loaded another mission or planned another path."""
        try:
            version = getattr(self.core, "mission_version", 0)
            sup = getattr(self.core, "supervisor", None)
            plan = getattr(sup, "planned_path", None)  # replanned at each start (the approach from the boat)
            if version != self._mission_version or plan is not self._plan:
                self._mission_version = version
                self._plan = plan
                self._broadcast(encode_safe("mission", data=self.core.mission_snapshot()))
            if self._pending:
                self._resolve(final=True)
                for c in list(self.clients):
                    self._flush(c)
        except Exception as exc:
            self._internal(exc)

    # ------------------------------------------------------------ internals
    def _internal(self, exc: BaseException) -> None:
        msg = f"{type(exc).__name__}: {exc}"
        if not self.internal_errors:
            print(f"hil ui server: {msg} (counted; the loop goes on)", file=sys.stderr)
        if len(self.internal_errors) < 100:
            self.internal_errors.append(msg)

    def _accept(self) -> None:
        assert self._sock is not None
        while True:
            try:
                conn, _ = self._sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                if exc.errno in (errno.EMFILE, errno.ENFILE, errno.ENOBUFS, errno.ENOMEM):
                    self.errors["accept_failed"] += 1
                    return
                raise
            conn.setblocking(False)
            try:
                conn.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 256 * 1024)
            except OSError:
                pass
            if len(self.clients) >= MAX_CLIENTS:
                try:
                    conn.send(encode_safe("error", error=f"too many clients ({MAX_CLIENTS})"), socket.MSG_NOSIGNAL)
                except OSError:
                    pass
                conn.close()
                self.errors["too_many_clients"] += 1
                continue
            self._ids += 1
            c = _Client(conn, self._ids)
            self.clients.append(c)
            self._send_hello(c)

    def _send_hello(self, c: _Client) -> None:
        core = self.core
        try:
            mission = core.mission_snapshot()
        except Exception as exc:  # the core's API not there yet: the UI draws no mission
            mission = {"waypoints": [], "geofence": None, "error": str(exc)}
        c.out += encode_safe("hello", core=self.kind, rate_hz=self.rate_hz, pid=os.getpid(), client=c.cid,
                             instance=self.instance, mission=mission)
        # In time order; a failsafe before the transition it caused on the same tick.
        history = ([(float(ev.get("t") or 0.0), 0, "failsafe", ev) for ev in core.failsafe_events[-HISTORY:]]
                   + [(float(tr.get("t") or 0.0), 1, "transition", tr) for tr in core.transitions[-HISTORY:]])
        for _, _, kind, data in sorted(history, key=lambda h: (h[0], h[1])):
            c.out += encode_safe(kind, data=data)

    def _read(self, c: _Client, t: float) -> None:
        try:
            data = c.sock.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c)
            return
        if not data:
            self._drop(c)
            return
        for item in c.buf.feed(data):
            if isinstance(item, ProtocolError):
                self._refuse(c, "line_too_long", str(item))
                continue
            try:
                msg = decode_line(item)
            except ProtocolError as exc:
                self._refuse(c, "malformed", str(exc))
                continue
            self._handle(c, msg, t)

    def _refuse(self, c: _Client, reason: str, text: str, msg_id: Any = None) -> None:
        self.errors[reason] += 1
        c.errors[reason] += 1
        c.out += encode_safe("error", reason=reason, error=text, id=msg_id)

    def _handle(self, c: _Client, msg: dict[str, Any], t: float) -> None:
        kind = msg["type"]
        msg_id = msg.get("id")
        if kind == "heartbeat":
            self.core.operator_seen(t)
        elif kind == "event":
            self._event(c, msg, msg_id)
        elif kind == "hello":
            role = msg.get("role")
            c.role = role if isinstance(role, str) else "ui"
        elif kind == "load_mission":
            self._load_mission(c, msg, msg_id)
        else:
            self._refuse(c, "unknown_type", f"unknown message type {kind!r}", msg_id)

    def _event(self, c: _Client, msg: dict[str, Any], msg_id: Any) -> None:
        name = msg.get("name")
        args = msg.get("args")
        if name not in OPERATOR_EVENTS:
            self._refuse(c, "unknown_event", f"unknown event {name!r} (known: {', '.join(OPERATOR_EVENTS)})", msg_id)
            return
        if args is not None and not isinstance(args, dict):
            self._refuse(c, "bad_args", "args must be a JSON object", msg_id)
            return
        if name == "mode" and (args is None or not isinstance(args.get("mode"), str)):
            self._refuse(c, "bad_args", "a mode event needs args {\"mode\": NAME, ...}", msg_id)
            return
        pressed = msg.get("pressed_mono_ns")
        refusals = getattr(self.core.supervisor, "refusals", None)
        self.core.post_event(name, args)
        self._pending.append(_Pending(
            c, name, msg_id, self.core.supervisor.chart.active, self._tick, time.monotonic_ns(),
            pressed if isinstance(pressed, int) else None,
            refusals.total if isinstance(refusals, History) else None, msg.get("queued") is True))

    def _load_mission(self, c: _Client, msg: dict[str, Any], msg_id: Any) -> None:
        loader = getattr(self.core, "load_mission", None)
        path = msg.get("path")
        if not isinstance(path, str) or not path:
            self._refuse(c, "bad_args", "load_mission needs a 'path'", msg_id)
        elif loader is None:
            self._refuse(c, "unsupported", "this core cannot load a mission while running", msg_id)
        else:
            try:
                loader(path)
            except Exception as exc:  # a bad file: its message, to the operator
                self._refuse(c, "mission_refused", str(exc), msg_id)
                return
            # Checked and queued: it takes effect at the next tick (after_update broadcasts the map).
            c.out += encode_safe("result", id=msg_id, event="load_mission", accepted=True)

    def _resolve(self, final: bool) -> None:
        """Report the events the last update consumed (``final``: called right after it)."""
        if not self._pending:
            return
        sup = self.core.supervisor
        state = sup.chart.active
        now = time.monotonic_ns()
        for p in self._pending:
            if p.name == "estop":
                rec = {"recv_mono_ns": p.recv_mono_ns, "recovery_mono_ns": now, "pressed_mono_ns": p.pressed_mono_ns,
                       "state_before": p.state_before, "state": state, "stamped": "after_update" if final else "next_tick",
                       "t": self.core.state.t, "client": p.client.cid if p.client else None,
                       "role": p.client.role if p.client else None, "queued": p.queued}
                self.estops.append(rec)
                self._broadcast(encode_safe("estop", **rec))
            if p.client is not None and not p.client.closed:
                refused = self._refusals_of(p)
                changed = state != p.state_before
                p.client.out += encode_safe(
                    "result", id=p.msg_id, event=p.name, state_before=p.state_before, state=state,
                    accepted=not refused and (changed or p.name in ("mode", "estop")), refused=refused)
        self._pending.clear()

    def _refusals_of(self, p: _Pending) -> list[str]:
        """The reasons the supervisor refused this event with on the tick that consumed it (its
        ``refusals`` entries since the event was posted), never another event's (``refused`` is the
        last refused arm's checks, and it stays)."""
        refusals = getattr(self.core.supervisor, "refusals", None)
        if p.refusals_before is None or not isinstance(refusals, History):
            return list(getattr(self.core.supervisor, "refused", ()) or ()) if p.name == "arm" else []
        out: list[str] = []
        for r in refusals.since(p.refusals_before):
            if r.get("event") == p.name:
                out.extend(str(x) for x in r.get("reasons") or ())
        return list(dict.fromkeys(out))

    def _broadcast(self, line: bytes) -> None:
        for c in self.clients:
            c.out += line

    def _publish(self, t: float) -> None:
        core = self.core
        try:
            snap = core.snapshot(t)
        except Exception as exc:
            self.errors["snapshot_failed"] += 1
            if self.errors["snapshot_failed"] == 1:
                self._internal(exc)
            snap = None
        if snap is not None:
            line = encode_safe("snapshot", data=snap, mono_ns=time.monotonic_ns())
            for c in self.clients:
                if len(c.out) > SNAPSHOT_BUFFER_BYTES:
                    c.dropped_snapshots += 1  # a slow client: it gets the next one it has room for
                else:
                    c.out += line
            self.snapshots_sent += 1
        for ev in core.failsafe_events[self._sent_failsafes:]:  # before the transitions they caused
            self._broadcast(encode_safe("failsafe", data=ev))
        self._sent_failsafes = len(core.failsafe_events)
        for tr in core.transitions[self._sent_transitions:]:
            self._broadcast(encode_safe("transition", data=tr))
        self._sent_transitions = len(core.transitions)

    def _flush(self, c: _Client) -> None:
        if c.closed or not c.out:
            return
        if len(c.out) > MAX_BUFFER_BYTES:
            self.errors["client_too_slow"] += 1
            self._drop(c)
            return
        try:
            n = c.sock.send(c.out, socket.MSG_NOSIGNAL)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c)
            return
        del c.out[:n]

    def _drop(self, c: _Client) -> None:
        c.closed = True
        try:
            c.sock.close()
        except OSError:
            pass
        if c in self.clients:
            self.clients.remove(c)
