"""Reading field logs (``hil.record.field_log`` writes them): streamed, in file order, in bounded memory.

* ``read_frames``: the messages undecoded, ``(channel, log time ns, data)``, and ``read_batches``
  the same a chunk at a time: what a replay reads (``hil.record.replay`` compares the derived
  signals as the bytes the log holds);
* ``read_log``: the same messages with their payloads decoded into dicts, as the JSON encoding
  gave them (bytes as bytes, None where unknown): what report, export and the UI read.

Both encodings read the same: CDR signals through the layout the log's own schema gives
(``channel_codec``: a log written when a signal's fields were other types reads as it was written),
JSON events and the JSON signals of logs from before CDR (``hil.record.codecs.decode_legacy_json``).
A crashed run's file, without a footer and cut inside a chunk, reads up to its last complete
record; one that ends (or is damaged) before its first chunk is complete, where the run's header
is, holds nothing to read and raises ``LogReadError`` (replay, report and export say the same
line).  A chunk whose data fails its CRC (``uncompressed_crc``) or does not decompress is
skipped whole and the reading goes on with the next one; a message whose payload does not decode
is skipped.  What a read skipped, and whether it reached the footer, it says in a
``LogIntegrity`` the caller passes (``integrity.describe`` is its one line).  Inside a chunk the records are split here, one ``unpack_from`` per header (the ``mcap``
library's stream reader reads a message field by field); the records outside chunks go through
the library.  Compiled with the loop's modules (``common.compiled``): a replay's reading is part
of its tick.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Container, Iterator
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO, Final

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.reader import SeekingReader
from mcap.stream_reader import StreamReader, get_chunk_data_stream
from mcap.writer import MCAP0_MAGIC

from common.user_input import UserFileError, open_user_file
from hil.record.codecs import SignalCodec, codec_from_schema, decode_legacy_json, signal_codec


MCAP_MAGIC: Final = MCAP0_MAGIC
"""A field log's first (and last) 8 bytes: MCAP's magic, ``\\x89MCAP0\\r\\n``."""


def looks_like_mcap(head: bytes) -> bool:
    """True when ``head``, a file's first bytes, starts as an MCAP file of any version does."""
    return head[:5] == MCAP_MAGIC[:5]


class LogReadError(ValueError):
    """A log that cannot be read at all (missing, not MCAP): one line naming the file."""


@dataclass(frozen=True, slots=True)
class DamagedChunk:
    """A chunk skipped: the log times its messages span (ns, from the chunk's header) and why."""

    start_ns: int
    end_ns: int
    reason: str


@dataclass(slots=True)
class LogIntegrity:
    """What one read of a log found: whether it reached the footer (``complete``; a crashed run's
    log has none), why it ended before it (``ended``: cut short, damaged framing), the chunks it
    skipped as damaged, and the messages whose payload did not decode, by topic."""

    complete: bool = False
    ended: str | None = None
    stopped_at_damage: bool = False
    damaged_chunks: list[DamagedChunk] = field(default_factory=list)
    undecodable: dict[str, int] = field(default_factory=dict)

    def describe(self) -> str | None:
        """One line on what was not read, or None when the log was read whole."""
        parts: list[str] = []
        if self.damaged_chunks:
            first = self.damaged_chunks[0]
            where = f"log time {first.start_ns / 1e9:.2f}-{first.end_ns / 1e9:.2f} s ({first.reason})"
            if self.stopped_at_damage:
                parts.append(f"a damaged chunk at {where}: read up to it (hil report and hil export read past it)")
            else:
                parts.append(f"{len(self.damaged_chunks)} damaged chunk(s) skipped, the first at {where}")
        if self.undecodable:
            total = sum(self.undecodable.values(), 0)
            topics = ", ".join(sorted(self.undecodable)[:3])
            parts.append(f"{total} message(s) that do not decode skipped ({topics})")
        if not self.complete and not self.stopped_at_damage:
            parts.append(f"the log ends without its footer ({self.ended or 'cut short'}: a crashed run?), "
                         "read to its last complete chunk")
        return "; ".join(parts) if parts else None

    def as_dict(self) -> dict[str, Any]:
        return {"complete": self.complete, "ended": self.ended, "stopped_at_damage": self.stopped_at_damage,
                "damaged_chunks": [{"start_s": c.start_ns / 1e9, "end_s": c.end_ns / 1e9, "reason": c.reason}
                                   for c in self.damaged_chunks],
                "undecodable": dict(self.undecodable)}


@dataclass(frozen=True)
class TopicSelection:
    """Topics by name and by prefix (``"/estimates/"``), for ``read_log``'s ``topics``."""

    names: frozenset[str] = frozenset()
    prefixes: tuple[str, ...] = ()

    def __contains__(self, topic: object) -> bool:
        return isinstance(topic, str) and (topic in self.names or topic.startswith(self.prefixes))


@dataclass(frozen=True, slots=True)
class LogMessage:
    topic: str
    log_time_ns: int
    payload: dict[str, Any]


@dataclass(frozen=True, slots=True, eq=False)
class LogChannel:
    """A channel as the reader holds it: its id in the file, its topic, the CDR layout the log
    holds its messages in (None for JSON) and how a message becomes a payload dict."""

    id: int
    topic: str
    codec: SignalCodec | None
    decode: Callable[[bytes], dict[str, Any]]


Frame = tuple[LogChannel, int, bytes]  # a message undecoded: its channel, log time (ns), data


def open_log(path: Path) -> BinaryIO:
    """The log opened for reading at its start, after checking it is MCAP; ``LogReadError`` (one
    line naming the file) when it is missing, not a regular file (``open_user_file``: a pipe, a
    device, a directory, a symlink loop), unreadable, empty or something else."""
    try:
        f = open_user_file(path, what="log")  # the caller closes it
    except UserFileError as exc:
        raise LogReadError(str(exc)) from None
    head = f.read(5)
    if not looks_like_mcap(head):
        f.close()
        raise LogReadError(f"{path}: empty file" if not head else f"{path}: not an MCAP log")
    f.seek(0)
    return f


def cut_before_header(path: Path | str, integrity: LogIntegrity) -> LogReadError:
    """The one line for a log that ends or is damaged before its first chunk, the run's header, is
    read: nothing of it can be replayed, reported or exported."""
    why = "damaged" if integrity.damaged_chunks else "cut short"
    return LogReadError(f"{path}: the log is {why} before the end of its first chunk, which holds the run's "
                        "header: nothing to read (a run killed as it started?)")


def channel_codec(channel: Channel, schema: Schema | None) -> SignalCodec:
    """A CDR channel's codec, laid out as the log's own schema says (a log written when a signal's
    fields were other types reads as it was written)."""
    topic = channel.topic
    current = signal_codec(topic)
    if schema is None or schema.encoding != "ros2msg":
        if current is None:
            raise LogReadError(f"{topic}: a CDR channel this version does not know")
        return current
    text = schema.data.decode("utf-8", "replace")
    if current is not None and text == current.ros2msg():
        return current
    try:
        return codec_from_schema(topic, text)
    except ValueError as exc:
        raise LogReadError(str(exc)) from None


def _json_decoder(topic: str) -> Callable[[bytes], dict[str, Any]]:
    def decode(data: bytes) -> dict[str, Any]:
        return decode_legacy_json(topic, data)

    return decode


def _decoder(channel: Channel, codec: SignalCodec | None) -> Callable[[bytes], dict[str, Any]]:
    """How a channel's messages become payload dicts: CDR through its codec (``channel_codec``), JSON
    as ``decode_legacy_json`` reads it (the events; the signals of logs from before CDR)."""
    if codec is not None:
        return codec.decoder()
    if channel.message_encoding == "json":
        return _json_decoder(channel.topic)
    raise LogReadError(f"{channel.topic}: message encoding {channel.message_encoding!r} is not one this log reader knows")


class _Channels:
    """The channels defined so far: the wanted ones by id; ``codecs`` filled with every CDR topic's."""

    def __init__(self, topics: Container[str] | None, codecs: dict[str, SignalCodec] | None) -> None:
        self.topics = topics
        self.codecs = codecs
        self.schemas: dict[int, Schema] = {}
        self.wanted: dict[int, LogChannel] = {}

    def define(self, record: Schema | Channel) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record
            return
        want = self.topics is None or record.topic in self.topics
        codec = (channel_codec(record, self.schemas.get(record.schema_id))
                 if record.message_encoding == "cdr" and (want or self.codecs is not None) else None)
        if self.codecs is not None and codec is not None:
            self.codecs[record.topic] = codec
        if want:
            self.wanted[record.id] = LogChannel(record.id, record.topic, codec, _decoder(record, codec))
        else:
            self.wanted.pop(record.id, None)


class _DamagedChunk(ValueError):
    """A chunk whose data does not decompress or fails its CRC (its reason is the message)."""


def _chunk_data(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed and checked against its CRC (0: none written)."""
    try:
        if chunk.compression == "zstd":
            data: bytes = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif chunk.compression == "":
            data = chunk.data
        else:
            stream, size = get_chunk_data_stream(chunk)  # lz4, from another tool's writer: the library's reading
            data = bytes(stream.read(size))
    except Exception as exc:  # noqa: BLE001 - zstd's and lz4's errors: the chunk is damaged, not the log
        raise _DamagedChunk(f"does not decompress: {exc}") from None
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise _DamagedChunk("its data fails its CRC")
    return data


# A record is its opcode (a byte), its body's length (u64) and the body (MCAP spec, "Records"); a
# Message's body starts with its channel id, sequence, log time and publish time (22 bytes).
_RECORD_LENGTH: Final = struct.Struct("<Q")
_MESSAGE_RECORD_HEAD: Final = struct.Struct("<QHIQ")  # body length, channel id, sequence, log time
_MESSAGE_HEAD_LEN: Final = 22
_OP_SCHEMA: Final = 0x03
_OP_CHANNEL: Final = 0x04
_OP_MESSAGE: Final = 0x05


def _chunk_records(data: bytes, channels: _Channels, batch: list[Frame]) -> None:
    """A chunk's records (MCAP spec, "Chunk"): its schemas and channels defined, its wanted messages
    appended to ``batch`` undecoded.  Raises ValueError or struct.error where the chunk is damaged,
    what came before it left in ``batch``."""
    wanted = channels.wanted  # (grows as the chunk defines channels)
    message_record_head, record_length = _MESSAGE_RECORD_HEAD, _RECORD_LENGTH
    offset = 0
    end = len(data)
    while offset < end:
        opcode = data[offset]
        start = offset + 9
        length: int
        if opcode == _OP_MESSAGE:  # a message's head read with its length: one unpack
            channel_id: int
            log_time: int
            length, channel_id, _, log_time = message_record_head.unpack_from(data, offset + 1)
            offset = start + length
            if offset > end or length < _MESSAGE_HEAD_LEN:
                raise ValueError("a chunk's message record runs past its end or is short")
            channel = wanted.get(channel_id)  # None: not wanted, or no channel
            if channel is not None:
                batch.append((channel, log_time, data[start + _MESSAGE_HEAD_LEN:offset]))
            continue
        (length,) = record_length.unpack_from(data, offset + 1)
        offset = start + length
        if offset > end:
            raise ValueError("a chunk's record runs past its end")
        if opcode == _OP_SCHEMA:
            channels.define(Schema.read(ReadDataStream(BytesIO(data[start:offset]))))
        elif opcode == _OP_CHANNEL:
            channels.define(Channel.read(ReadDataStream(BytesIO(data[start:offset]))))


def read_batches(
    path: Path | str, topics: Container[str] | None = None, *, strict: bool = False,
    codecs: dict[str, SignalCodec] | None = None, integrity: LogIntegrity | None = None,
    stop_at_damage: bool = False,
) -> Iterator[list[Frame]]:
    """The log's messages in file order (the order they were recorded), streamed and undecoded, a
    chunk's at a time (about half a second of a run): lists of ``(channel, log time ns, data)``;
    ``topics``: only these (a set, or a ``TopicSelection``), the others skipped.  A damaged chunk
    is skipped and the reading goes on (``stop_at_damage``: it ends there, as a replay wants,
    whose state after a gap would not be the recorded one); ``integrity`` says what was skipped
    and whether the footer was reached.  ``strict``: a truncated or damaged log raises
    ``LogReadError`` instead.  ``codecs``, when given, is filled with each CDR topic's codec as its
    channel is read, wanted or not (the field types the log holds)."""
    p = Path(path)
    found = integrity if integrity is not None else LogIntegrity()
    with open_log(p) as f:
        channels = _Channels(topics, codecs)
        wanted = channels.wanted
        reader: StreamReader | None = StreamReader(f, skip_magic=False, emit_chunks=True)
        batch: list[Frame] = []
        read_any = False  # a chunk or a message read: the log's header was
        read_to = 0  # the file offset after the last chunk read
        while reader is not None:  # again after each damaged record the summary lets it step over
            try:
                for record in reader.records:
                    if isinstance(record, Chunk):
                        read_to = f.tell()
                        try:
                            _chunk_records(_chunk_data(record), channels, batch)
                            read_any = True
                        except LogReadError:
                            raise
                        except (_DamagedChunk, ValueError, struct.error) as exc:
                            # (a CRC that passes over records that do not parse: the complete ones are kept)
                            found.damaged_chunks.append(
                                DamagedChunk(record.message_start_time, record.message_end_time, str(exc)))
                            if strict:
                                raise LogReadError(f"{p}: damaged chunk at log time "
                                                   f"{record.message_start_time / 1e9:.2f} s ({exc})") from None
                            if batch:
                                read_any = True
                                yield batch
                                batch = []
                            if stop_at_damage:
                                found.stopped_at_damage = True
                                break
                            continue
                        if batch:
                            yield batch
                            batch = []
                    elif isinstance(record, (Schema, Channel)):
                        channels.define(record)
                    elif isinstance(record, Message):
                        read_any = True
                        channel = wanted.get(record.channel_id)
                        if channel is not None:
                            yield [(channel, record.log_time, record.data)]
                    elif isinstance(record, Footer):
                        found.complete = True
                reader = None
            except LogReadError:
                raise
            except (McapError, EOFError, ValueError, struct.error) as exc:
                damaged_at = f.tell()
                ended = ("cut short" if isinstance(exc, (EOFError, EndOfFile)) or not str(exc)
                         else f"damaged framing: {exc}")
                if batch:  # a chunk's complete records before the damage
                    read_any = True
                    yield batch
                    batch = []
                if strict:
                    raise LogReadError(f"{p}: truncated or damaged log ({exc})") from None
                reader = _step_over(f, read_to, damaged_at, ended, channels, found)
                if reader is None:
                    found.ended = ended
                elif stop_at_damage:
                    found.stopped_at_damage = True
                    reader = None
        if not read_any and (found.ended is not None or found.damaged_chunks):
            raise cut_before_header(p, found)


def _step_over(f: BinaryIO, read_to: int, damaged_at: int, reason: str, channels: _Channels,
               found: LogIntegrity) -> StreamReader | None:
    """After a damaged record between chunks (its opcode or length, where the reading cannot go on
    from it): when the log's footer and summary are whole, the reader that goes on at the next
    chunk the summary indexes past the damage, the chunks skipped recorded as one damaged span
    (the summary's schemas and channels defined, in case their records were in it).  None for a
    log without them (a crashed run's, cut short): it ends there."""
    try:
        f.seek(0)  # (the reader checks the magic where it starts)
        summary = SeekingReader(f).get_summary()
    except Exception:  # noqa: BLE001 - no whole footer or summary: the log ends at the damage
        return None
    if summary is None:
        return None
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    skipped = [c for c in indexes if read_to <= c.chunk_start_offset < damaged_at]
    after = [c for c in indexes if c.chunk_start_offset >= damaged_at]
    for schema in summary.schemas.values():
        channels.define(schema)
    for channel in summary.channels.values():
        channels.define(channel)
    if skipped:
        found.damaged_chunks.append(DamagedChunk(min(c.message_start_time for c in skipped),
                                                 max(c.message_end_time for c in skipped), reason))
    if not after:  # the damage was after the last chunk: the summary and footer are read
        found.complete = True
        return None
    f.seek(after[0].chunk_start_offset)
    return StreamReader(f, skip_magic=True, emit_chunks=True)


def read_frames(
    path: Path | str, topics: Container[str] | None = None, *, strict: bool = False,
    codecs: dict[str, SignalCodec] | None = None, integrity: LogIntegrity | None = None,
) -> Iterator[Frame]:
    """``read_batches``' messages one by one."""
    for batch in read_batches(path, topics, strict=strict, codecs=codecs, integrity=integrity):
        yield from batch


def decoded(frames: Iterator[Frame], integrity: LogIntegrity | None = None) -> Iterator[LogMessage]:
    """Frames as messages, each payload decoded by its channel; a payload that does not decode (a
    damaged or foreign message) is skipped and counted in ``integrity.undecodable``."""
    skipped = integrity.undecodable if integrity is not None else {}
    for channel, log_time, data in frames:
        try:
            payload = channel.decode(data)
        except (ValueError, TypeError, KeyError, struct.error):
            skipped[channel.topic] = skipped.get(channel.topic, 0) + 1
            continue
        yield LogMessage(channel.topic, log_time, payload)


def read_log(
    path: Path | str, topics: Container[str] | None = None, *, strict: bool = False,
    codecs: dict[str, SignalCodec] | None = None, integrity: LogIntegrity | None = None,
) -> Iterator[LogMessage]:
    """``read_frames``' messages decoded: each payload a dict, as the JSON encoding gave it."""
    return decoded(read_frames(path, topics, strict=strict, codecs=codecs, integrity=integrity), integrity)
