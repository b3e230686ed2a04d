"""Field logs: one MCAP file per run, written off the loop, readable after a crash.

Format: MCAP (https://mcap.dev; opens in Foxglove), one channel per topic, zstd-compressed
chunks.  The signals (``hil.core.recording.SIGNALS``) are ROS 2 messages (``ros2msg`` schemas,
``cdr`` encoding); the events and the run's header are JSON with a JSON schema
(``hil.record.codecs``).  The log time of a message is the run time of the tick it belongs to
(ns; lockstep time in simulation, loop time on the wall clock); the payload repeats that time
exactly as a float (``t``) so replay can compare bit for bit.

Topics:

* raw traffic, recorded by the transport taps of ``drivers.log_transports`` at the tick that
  read it: ``/raw/gps`` and ``/raw/gyro`` (bytes), ``/raw/can`` (each frame received or sent),
  ``/raw/gcs`` (the ground stations' MAVLink, both ways, per link);
* the loop: ``/tick`` (period, lateness, the operator link's age);
* decoded measurements: ``/gps/fix``, ``/gps/velocity`` (the receiver's Doppler speed and
  course), ``/gps/heading`` (HDT), ``/gyro`` (the tick's last yaw rate, the bias);
* derived: ``/estimates/<observer>``, ``/control`` (chart state, guidance, controller outputs,
  command volts, actuator angles), ``/health`` (1 Hz);
* events: ``/events/transition``, ``/events/failsafe``, ``/events/operator`` (the operator's
  actions, as the core consumed them; ``origins`` names a ground station's), ``/events/gcs``
  (each ground-station command and its result), ``/events/fault``, ``/events/heading_fit``
  (the recorder's own trouble cannot go into the file it failed to write: it goes to stderr, the
  summary's ``log`` and ``log_events``);
* the run: ``/run`` (what was run: command, seed, sea state, start UTC), ``/config`` (the full
  config, every field), ``/mission`` (the .plan text);
* the simulator's truth, when there is one: ``/truth``.

Writing: the loop packs each message into a frame (``hil.record.codecs``: one ``struct.pack`` for
a signal) appended to a buffer; each time the log time crosses a multiple of
``chunk_interval_s`` (0.5 s) the buffer goes down a pipe to the writer process
(``hil.record.mcap_writer``), which writes the MCAP chunk.  The pipe is written without blocking:
a real-time run never waits for the disk (what the pipe cannot take yet waits in memory); a
lockstep run or a headless replay (``backpressure``, no real time to keep) waits when more than
``max_pending_bytes`` are waiting, so memory stays bounded however fast it runs.  A run killed
with SIGKILL leaves a finished file (the writer process sees the pipe close and writes the
footer); if both die, the file is readable up to the last chunk, about half a second before.
If the file cannot be written (disk full, folder gone), the writer process stops writing, says
why (``error``), counts what it could not write, and the run goes on.

Reading: ``hil.record.log_reader``.
"""

from __future__ import annotations

import errno
import fcntl
import json
import math
import os
import stat
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from common.compiled import QUIET_ENV
from hil.core.config import REPO_ROOT
from hil.core.recording import LogStatus, Write
from hil.record.codecs import FRAME, SignalCodec, encode_json, event_schema, signal_codec
from hil.record.mcap_writer import CHUNK, DEFINE

LOGS_DIR = REPO_ROOT / "logs"  # (not from __file__: a compiled module's is its library's)
PIPE_SIZE = 1 << 20  # asked of the kernel for the pipe to the writer process (Linux)


def default_log_path(now: datetime | None = None) -> Path:
    """``logs/<UTC start time>.mcap`` (the folder is ``$HIL_LOGS_DIR`` when that is set)."""
    now = now or datetime.now(timezone.utc)
    folder = Path(os.environ["HIL_LOGS_DIR"]) if os.environ.get("HIL_LOGS_DIR") else LOGS_DIR
    return folder / f"{now.strftime('%Y%m%dT%H%M%S.%f')[:-3]}Z.mcap"


class LogWriter:
    """An MCAP field log written by a writer process; nothing the loop calls blocks (see the module doc)."""

    def __init__(self, path: Path, *, chunk_interval_s: float = 0.5, backpressure: bool = False,
                 max_pending_bytes: int = 16 << 20) -> None:
        self.path = Path(path)
        self.chunk_interval_s = chunk_interval_s
        self.backpressure = backpressure
        self.max_pending_bytes = max_pending_bytes
        self.error: str | None = None
        self.queued = 0  # messages handed to this writer (the generated writers count them)
        self.next_chunk_t = -math.inf
        self._written = 0  # as the writer process last said
        self._lost_here = 0
        self._buf = bytearray()
        self._pending: list[bytes] = []
        self._pending_bytes = 0
        self._writers: dict[str, Write] = {}
        self._channels: dict[str, int] = {}
        self._status = b""
        self._done: dict[str, Any] | None = None
        self._closed = False
        self._proc: subprocess.Popen[bytes] | None = None
        self._pipe = -1
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if stat.S_ISFIFO(os.stat(self.path).st_mode) if self.path.exists() else False:
                self._fail(f"cannot create the log {self.path}: a named pipe (FIFO), not a file")
                return
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        except FileExistsError:  # mkdir's word for a file where the log's folder would be
            self._fail(f"cannot create the log {self.path}: {self.path.parent} is a file, not a directory")
            return
        except OSError as exc:
            self._fail(f"cannot create the log {self.path}: {exc.strerror or exc}")
            return
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "hil.record.mcap_writer", str(fd)], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, pass_fds=(fd,), start_new_session=True, bufsize=0,
                cwd=REPO_ROOT, env={**os.environ, QUIET_ENV: "1"})
        except OSError as exc:
            self._fail(f"cannot start the log writer for {self.path}: {exc.strerror or exc}")
            return
        finally:
            os.close(fd)
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._pipe = self._proc.stdin.fileno()
        try:
            fcntl.fcntl(self._pipe, fcntl.F_SETPIPE_SZ, PIPE_SIZE)
        except (AttributeError, OSError):
            pass
        os.set_blocking(self._pipe, False)
        os.set_blocking(self._proc.stdout.fileno(), False)

    # ---------------------------------------------------------------- the loop's side
    def writer(self, topic: str) -> Write:
        """``write(t, *values)`` for signal ``topic`` (``hil.core.recording.SIGNALS``' fields)."""
        write = self._writers.get(topic)
        if write is None:
            codec = signal_codec(topic)
            if codec is None:
                raise KeyError(f"{topic} is not a signal topic")
            write = self._writers[topic] = codec.make_writer(self, self._buf, self._channel(topic, codec))
        return write

    def put(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        """One message as a dict: an event (JSON), or a signal (packed as its writer would)."""
        codec = signal_codec(topic)
        if codec is not None:
            self.writer(topic)(*codec.values(payload))
            return
        if t >= self.next_chunk_t:
            self.chunk_boundary(t)
        self.queued += 1
        try:
            data = encode_json(payload)
        except (TypeError, ValueError) as exc:  # a payload that is not JSON: a bug, recorded, not fatal
            self._lost_here += 1
            self._fail(f"unencodable message on {topic}: {exc}")
            return
        self._buf += FRAME.pack(self._channel(topic, None), round(t * 1e9), len(data))
        self._buf += data
        if len(self._buf) > self.max_pending_bytes:
            self._send()

    def put_encoded(self, topic: str, log_time_ns: int, data: bytes | bytearray) -> None:
        """One message of signal ``topic`` already in its codec's layout (``SignalCodec``): a replay
        copying what it read, or what it packed to compare."""
        channel = self._channels.get(topic)
        if channel is None:
            codec = signal_codec(topic)
            if codec is None:
                raise KeyError(f"{topic} is not a signal topic")
            channel = self._channel(topic, codec)
        t = log_time_ns * 1e-9
        if t >= self.next_chunk_t:
            self.chunk_boundary(t)
        self.queued += 1
        self._buf += FRAME.pack(channel, log_time_ns, len(data))
        self._buf += data

    def unencodable(self, topic: str, exc: Exception) -> None:
        """A signal's value that does not fit its field (a bug upstream): not written, counted, and
        the first such named in ``error``; the loop goes on."""
        self._lost_here += 1
        self._fail(f"unencodable message on {topic}: {exc}")

    def chunk_boundary(self, t: float) -> None:
        """The log time reached the next chunk's start: end the chunk, send what is buffered."""
        if self.next_chunk_t != -math.inf:
            self._buf += FRAME.pack(CHUNK, 0, 0)
        self.next_chunk_t = (math.floor(t / self.chunk_interval_s) + 1) * self.chunk_interval_s
        self._send()

    def close(self) -> LogStatus:
        """Send what is buffered, let the writer process finish the file, and collect its count."""
        if not self._closed:
            self._closed = True
            if self._buf:
                self._buf += FRAME.pack(CHUNK, 0, 0)
            self._send(block=True)
            if self._proc is not None:
                assert self._proc.stdin is not None and self._proc.stdout is not None
                try:
                    self._proc.stdin.close()
                except OSError:
                    pass
                os.set_blocking(self._proc.stdout.fileno(), True)
                while chunk := os.read(self._proc.stdout.fileno(), 65536):
                    self._status += chunk
                self._proc.wait()
                self._read_status()
                if self._done is None:
                    self._fail(f"the log writer for {self.path} stopped (exit {self._proc.returncode})")
        self.next_chunk_t = math.inf
        return self.status()

    @property
    def messages_written(self) -> int:
        return int(self._done["written"]) if self._done is not None else self._written

    @property
    def messages_lost(self) -> int:
        return self.queued - self.messages_written if self._closed else self._lost_here

    def status(self) -> LogStatus:
        size = 0
        try:
            size = self.path.stat().st_size
        except OSError:
            pass
        return LogStatus(str(self.path), self.error is None, self.error, self.messages_written,
                         self.messages_lost, size)

    # ---------------------------------------------------------------- to the writer process
    def _fail(self, message: str) -> None:
        if self.error is None:
            self.error = message

    def _channel(self, topic: str, codec: SignalCodec | None) -> int:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = len(self._channels) + 1
            if codec is not None:
                spec = {"schema_name": codec.type_name,
                        "schema_encoding": "ros2msg", "schema": codec.ros2msg(), "message_encoding": "cdr"}
            else:
                spec = {"schema_name": topic, "schema_encoding": "jsonschema",
                        "schema": event_schema(topic).decode(), "message_encoding": "json"}
            body = json.dumps({"id": channel, "topic": topic, **spec}).encode()
            self._buf += FRAME.pack(DEFINE, 0, len(body))
            self._buf += body
        return channel

    def _send(self, *, block: bool = False) -> None:
        if self._buf:
            self._pending.append(bytes(self._buf))
            self._pending_bytes += len(self._buf)
            self._buf.clear()
        if self._pipe < 0 or self._proc is None:
            self._pending.clear()
            self._pending_bytes = 0
            return
        block = block or (self.backpressure and self._pending_bytes > self.max_pending_bytes)
        if block:
            os.set_blocking(self._pipe, True)
        try:
            while self._pending:
                head = self._pending[0]
                try:
                    n = os.write(self._pipe, head)
                except BlockingIOError:
                    break
                self._pending_bytes -= n
                if n == len(head):
                    self._pending.pop(0)
                else:
                    self._pending[0] = head[n:]
        except OSError as exc:  # the writer process is gone
            self._fail(f"the log writer for {self.path} stopped: {exc.strerror or exc}"
                       if exc.errno == errno.EPIPE else f"cannot send to the log writer: {exc}")
            self._pending.clear()
            self._pending_bytes = 0
            self._pipe = -1
        finally:
            if block and self._pipe >= 0:
                os.set_blocking(self._pipe, False)
        self._read_status()

    def _read_status(self) -> None:
        if self._proc is None or self._proc.stdout is None:
            return
        if not self._closed:
            try:
                self._status += os.read(self._proc.stdout.fileno(), 65536)
            except OSError:  # (BlockingIOError: nothing new)
                pass
        *lines, self._status = self._status.split(b"\n")
        for line in lines:
            word, _, rest = line.decode(errors="replace").partition(" ")
            if word == "written":
                self._written = int(rest)
            elif word == "error":
                self._fail(f"{rest} ({self.path})")
            elif word == "done":
                self._done = json.loads(rest)
