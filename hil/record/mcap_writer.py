"""The field log's writer process: framed messages in on stdin, an MCAP file out.

``hil.record.field_log.LogWriter`` starts it (``python -m hil.record.mcap_writer FD``, the log
file already open on FD) so that the MCAP records, the chunk indexes and the zstd compression run
on another core, not on the control loop's interpreter.  On stdin, frames of
``hil.record.codecs.FRAME`` (channel id, log time ns, payload length) and their payloads:

* channel ``DEFINE`` (0xFFFF): a channel's definition, JSON (id, topic, schema name, schema
  encoding, schema text, message encoding);
* channel ``CHUNK`` (0xFFFE): the end of a chunk.  The loop sends one each time its log time
  crosses a multiple of the chunk interval, so chunks end at the same messages in every run of a
  seed (the log's bytes are the same), and a real-time run's data is on disk within about one
  interval;
* any other: one message, written as it came.

On stdout, one line per event: ``written N`` after each chunk (messages written so far),
``error TEXT`` once when the file cannot be written (the process goes on reading, so the loop
never blocks on it, and counts what it drops), and ``done {json}`` at the end (written, lost,
error).  At end of input (the run closed the log, or died) the file is finished: summary and
footer.  SIGINT and SIGHUP are ignored (the run's Ctrl-C must not cut the log short).
"""

from __future__ import annotations

import json
import os
import signal
import sys
from typing import BinaryIO

import mcap.writer
import zstandard
from mcap.writer import CompressionType, IndexType, Writer

from hil.record.codecs import FRAME

DEFINE, CHUNK = 0xFFFF, 0xFFFE
PROFILE = "boat-hil"
READ_SIZE = 1 << 20
CHUNK_SIZE = 8 << 20  # the chunk interval ends chunks; this only bounds one
# Measured on a 5-minute log (0.5 s chunks): level 3 1.54 MiB a minute, 6 1.41, 9 1.40, 15 1.32
# at 10x level 6's CPU (about 1.4 us a message here).
ZSTD_LEVEL = 6


class _ZstdAtLevel:
    """``mcap.writer`` compresses each chunk with ``zstandard.compress(data)``, level 3, and has no
    setting for the level: in this process (the writer's own) its ``zstandard`` is this, which
    compresses at ``ZSTD_LEVEL``."""

    def __init__(self, level: int) -> None:
        self._compressor = zstandard.ZstdCompressor(level=level)

    def compress(self, data: bytes) -> bytes:
        return self._compressor.compress(data)


class McapSink:
    """Frames in, MCAP out; never raises on a write error (it is reported and counted)."""

    def __init__(self, file: BinaryIO, report: BinaryIO) -> None:
        self.file = file
        self.report = report
        self.written = 0
        self.lost = 0
        self.error: str | None = None
        self._channels: dict[int, int] = {}
        self._schemas: dict[tuple[str, str], int] = {}
        self.writer: Writer | None = None
        try:
            # No message indexes: 16 bytes a message, as much as the message itself; readers find a
            # time through the chunk indexes.
            mcap.writer.zstandard = _ZstdAtLevel(ZSTD_LEVEL)  # type: ignore[assignment]
            self.writer = Writer(file, compression=CompressionType.ZSTD, chunk_size=CHUNK_SIZE,
                                 index_types=IndexType.ALL & ~IndexType.MESSAGE)
            self.writer.start(profile=PROFILE, library="boat-hil field log")
        except OSError as exc:
            self._fail(exc)

    def _say(self, line: str) -> None:
        try:
            self.report.write(line.encode() + b"\n")
            self.report.flush()
        except OSError:
            pass

    def _fail(self, exc: OSError) -> None:
        if self.error is None:
            self.error = f"cannot write the log: {exc.strerror or exc}"
            self._say(f"error {self.error}")

    def define(self, body: bytes) -> None:
        d = json.loads(body)
        if self.writer is None or self.error is not None:
            return
        try:
            key = (d["schema_name"], d["schema_encoding"])
            schema = self._schemas.get(key)
            if schema is None:
                schema = self.writer.register_schema(name=d["schema_name"], encoding=d["schema_encoding"],
                                                     data=d["schema"].encode())
                self._schemas[key] = schema
            self._channels[d["id"]] = self.writer.register_channel(
                topic=d["topic"], message_encoding=d["message_encoding"], schema_id=schema)
        except OSError as exc:
            self._fail(exc)

    def message(self, channel: int, log_time_ns: int, data: bytes) -> None:
        if self.writer is None or self.error is not None:
            self.lost += 1
            return
        ns = max(0, log_time_ns)
        try:
            self.writer.add_message(self._channels[channel], log_time=ns, data=data, publish_time=ns)
            self.written += 1
        except OSError as exc:
            self.lost += 1
            self._fail(exc)

    def chunk(self) -> None:
        if self.writer is not None and self.error is None:
            try:
                self.writer.flush()
                self.file.flush()
            except OSError as exc:
                self._fail(exc)
        self._say(f"written {self.written}")

    def finish(self) -> None:
        if self.writer is not None and self.error is None:
            try:
                self.writer.finish()
            except OSError as exc:
                self._fail(exc)
        try:
            self.file.close()
        except OSError as exc:
            self._fail(exc)
        self._say("done " + json.dumps({"written": self.written, "lost": self.lost, "error": self.error}))


def pump(source: int, sink: McapSink) -> None:
    """Read frames from ``source`` until its end and hand them to ``sink``."""
    pending = bytearray()
    header = FRAME.size
    unpack = FRAME.unpack_from
    while True:
        block = os.read(source, READ_SIZE)
        if not block:
            break
        pending += block
        view = memoryview(pending)
        pos, end = 0, len(pending)
        while end - pos >= header:
            channel, ns, length = unpack(view, pos)
            if end - pos - header < length:
                break
            body = bytes(view[pos + header:pos + header + length])
            pos += header + length
            if channel == CHUNK:
                sink.chunk()
            elif channel == DEFINE:
                sink.define(body)
            else:
                sink.message(channel, ns, body)
        view.release()
        del pending[:pos]
    if pending:  # a frame cut short: the run died mid-write
        sink.lost += 1


def _ordinary_process() -> None:
    """Started by a real-time loop, do not compete with it: ordinary scheduling, any CPU."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except (AttributeError, OSError):
        pass


def main(argv: list[str]) -> int:
    for sig in (signal.SIGINT, signal.SIGHUP):
        signal.signal(sig, signal.SIG_IGN)
    _ordinary_process()
    fd = int(argv[0])
    sink = McapSink(os.fdopen(fd, "wb", buffering=1 << 20), sys.stdout.buffer)
    pump(sys.stdin.fileno(), sink)
    sink.finish()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
