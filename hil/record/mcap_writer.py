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
import struct
import sys
import zlib
from collections import defaultdict
from typing import BinaryIO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, McapRecord, Schema, Statistics, SummaryOffset
from mcap.writer import MCAP0_MAGIC

from hil.record.codecs import FRAME

DEFINE, CHUNK = 0xFFFF, 0xFFFE
PROFILE = "boat-hil"
LIBRARY = "boat-hil field log"
READ_SIZE = 1 << 20
CHUNK_SIZE = 8 << 20  # the chunk interval ends chunks; this only bounds one
# Measured on a 5-minute log (0.5 s chunks): level 3 1.54 MiB a minute, 6 1.41, 9 1.40, 15 1.32
# at 10x level 6's CPU (about 1.4 us a message here).
ZSTD_LEVEL = 6
# A Message record's head (MCAP spec, "Message"): opcode, record length, channel id, sequence,
# log time, publish time; the data follows.
MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = MESSAGE_HEAD.size - 9  # the record's length less its data: what follows opcode and length


def _record_bytes(*records: McapRecord) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


class McapSink:
    """Frames in, MCAP out; never raises on a write error (it is reported and counted).

    The file is the one the ``mcap`` library's ``Writer`` writes with zstd chunks, chunk indexes
    and no message indexes (16 bytes a message, as much as the message itself; readers find a time
    through the chunk indexes), byte for byte (``tests/test_log_encoding.py``).  Its records are
    the library's, except each message's: the library builds and serializes a ``Message`` object
    field by field (about 6 us a message, which capped a recorded run at ~120x real time), where
    here a message is its head packed in one call and its data appended to the chunk."""

    def __init__(self, file: BinaryIO, report: BinaryIO) -> None:
        self.file = file
        self.report = report
        self.written = 0
        self.lost = 0
        self.error: str | None = None
        self._channels: dict[int, int] = {}  # the pipe's channel id -> the file's
        self._schema_ids: dict[tuple[str, str], int] = {}
        self._schema_records: list[Schema] = []
        self._channel_records: list[Channel] = []
        self._chunk = bytearray()  # the records of the chunk being built
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._stats = Statistics(message_count=0, schema_count=0, channel_count=0, attachment_count=0,
                                 metadata_count=0, chunk_count=0, message_start_time=0, message_end_time=0,
                                 channel_message_counts=defaultdict(int))
        self._compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self._offset = 0  # bytes written to the file
        self._write(MCAP0_MAGIC + _record_bytes(Header(profile=PROFILE, library=LIBRARY)))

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

    def _write(self, data: bytes) -> bool:
        """Write ``data`` to the file: False (and the error reported) if it cannot be."""
        if self.error is not None:
            return False
        try:
            self.file.write(data)
        except OSError as exc:
            self._fail(exc)
            return False
        self._offset += len(data)
        return True

    def define(self, body: bytes) -> None:
        d = json.loads(body)
        if self.error is not None:
            return
        key = (d["schema_name"], d["schema_encoding"])
        schema_id = self._schema_ids.get(key)
        if schema_id is None:
            schema_id = self._schema_ids[key] = len(self._schema_records) + 1
            schema = Schema(id=schema_id, name=d["schema_name"], encoding=d["schema_encoding"], data=d["schema"].encode())
            self._schema_records.append(schema)
            self._stats.schema_count += 1
            self._chunk += _record_bytes(schema)
        channel = Channel(id=len(self._channel_records) + 1, topic=d["topic"], message_encoding=d["message_encoding"],
                          schema_id=schema_id, metadata={})
        self._channel_records.append(channel)
        self._stats.channel_count += 1
        self._channels[d["id"]] = channel.id
        self._chunk += _record_bytes(channel)
        self._end_chunk_if_full()

    def message(self, channel: int, log_time_ns: int, data: bytes | memoryview) -> None:
        file_channel = self._channels.get(channel)
        if self.error is not None or file_channel is None:
            self.lost += 1
            return
        ns = log_time_ns if log_time_ns > 0 else 0
        self._chunk += MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), file_channel, 0, ns, ns)
        self._chunk += data
        if self._chunk_messages == 0:
            self._chunk_start = self._chunk_end = ns
        elif ns < self._chunk_start:
            self._chunk_start = ns
        elif ns > self._chunk_end:
            self._chunk_end = ns
        self._chunk_messages += 1
        self._stats.channel_message_counts[file_channel] += 1
        self.written += 1
        if len(self._chunk) > CHUNK_SIZE:
            self._end_chunk()

    def _end_chunk_if_full(self) -> None:
        if len(self._chunk) > CHUNK_SIZE:
            self._end_chunk()

    def _end_chunk(self) -> None:
        """Write the chunk built so far, if it holds a message (its schemas and channels alone wait
        for the next), and its index."""
        if self._chunk_messages == 0:
            return
        stats = self._stats
        if stats.message_count == 0:
            stats.message_start_time = self._chunk_start
        else:
            stats.message_start_time = min(stats.message_start_time, self._chunk_start)
        stats.message_end_time = max(stats.message_end_time, self._chunk_end)
        stats.message_count += self._chunk_messages
        stats.chunk_count += 1
        data = bytes(self._chunk)
        compressed = self._compressor.compress(data)
        chunk = Chunk(message_start_time=self._chunk_start, message_end_time=self._chunk_end,
                      uncompressed_size=len(data), uncompressed_crc=zlib.crc32(data), compression="zstd",
                      data=compressed)
        record = _record_bytes(chunk)
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end, chunk_start_offset=self._offset,
            chunk_length=len(record), message_index_offsets={}, message_index_length=0, compression="zstd",
            compressed_size=len(compressed), uncompressed_size=len(data)))
        if not self._write(record):  # its messages did not reach the file
            self.written -= self._chunk_messages
            self.lost += self._chunk_messages
        self._chunk.clear()
        self._chunk_messages = 0

    def chunk(self) -> None:
        self._end_chunk()
        if self.error is None:
            try:
                self.file.flush()
            except OSError as exc:
                self._fail(exc)
        self._say(f"written {self.written}")

    def finish(self) -> None:
        """The last chunk, the data's end, the summary (schemas, channels, statistics, indexes, the
        offsets of these groups) and the footer, as the mcap library's ``Writer.finish`` lays them."""
        self._end_chunk()
        if self.error is None:
            self._write(_record_bytes(DataEnd(data_section_crc=0)))
            summary_start = self._offset
            summary = RecordBuilder()
            offsets: list[SummaryOffset] = []
            groups: list[tuple[Opcode, list[McapRecord]]] = [
                (Opcode.SCHEMA, list(self._schema_records)), (Opcode.CHANNEL, list(self._channel_records)),
                (Opcode.STATISTICS, [self._stats]), (Opcode.CHUNK_INDEX, list(self._chunk_indexes)),
                (Opcode.ATTACHMENT_INDEX, []), (Opcode.METADATA_INDEX, [])]
            for opcode, records in groups:
                group_start = summary.count
                for record in records:
                    record.write(summary)
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start,
                                             group_length=summary.count - group_start))
            summary_offset_start = summary_start + summary.count
            for offset in offsets:
                offset.write(summary)
            data = summary.end()
            crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start, summary_offset_start),
                             zlib.crc32(data))
            self._write(data + _record_bytes(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                                    summary_crc=crc)) + MCAP0_MAGIC)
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
            body = view[pos + header:pos + header + length]
            pos += header + length
            if channel == CHUNK:
                sink.chunk()
            elif channel == DEFINE:
                sink.define(bytes(body))
            else:
                sink.message(channel, ns, body)
            body.release()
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
