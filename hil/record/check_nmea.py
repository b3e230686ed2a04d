"""``hil check-nmea``: run an NMEA capture through the GPS driver's own codec and hold it against gpsd.

    hil check-nmea LOG [--chk CHK] [--known FILE] [--json FILE]

What it is for: before a receiver (or a firmware update, or a new talker) goes on the boat,
replay a capture of it through exactly the code that will meet it at sea --
:class:`drivers.nmea.NmeaFramer` and :class:`drivers.nmea.NmeaDecoder`, never a second
parser -- and see what the driver makes of every line; and, for gpsd's regression logs,
check that it agrees with gpsd, an independent and widely deployed decoder.

Input (``LOG``), one of:

* a gpsd regression log (``*.log``): raw receiver bytes with ``#`` comment lines (gpsd
  documents ``# Name:``, ``# Chipset:``, ``# Date:``...; tests/data/corpus/SOURCES.md).
  ``# Delay-Cookie: C DELAY`` (gpsd's gps/fake.py: gpsfake splits the log's body at C and
  writes the pieces DELAY s apart, C itself never reaching gpsd; tcp-torture.log puts C
  inside sentences to test gpsd's packet reassembly) takes C out of every line; the delay,
  wall-clock pacing of the writes, means nothing to a decode.
  ``# Date:`` is shown but not used as the fixes' date: it is the date the log was
  submitted (garmin48.log says 2005-03-11, its receiver 2001-06-06), and gpsd itself
  reports a GGA before the first RMC/ZDA without a time, as the decoder does.
* a plain capture (``.nmea``, ``.txt``...), lines ending in CR, LF or CRLF (a missing line
  end after the last line is supplied).
* a text log whose lines carry a logger prefix, ``2023-09-01 15:56:44.626 | DEBUG | ... -
  $GPRMC,...`` (ArduSub's nmea_log.txt).  Detected when a line starts with an ISO date
  and time and has `` - $`` (or `` - !``) after it; then the text after the first such
  `` - `` is the sentence, and the logger's other lines are counted and skipped.

Output: per sentence type, what was accepted and what was rejected by reason (the
decoder's reasons, ``drivers.nmea.REJECT_REASONS``), the framer's counters (garbage
bytes, overlong lines, non-ASCII lines), and with a gpsd check file the comparison.

The gpsd check file (``--chk``; default ``LOG.chk`` when that file exists, otherwise no
comparison) is what gpsd printed for the log (SOURCES.md): every sentence it accepted,
echoed, interleaved with JSON reports.  A sentence gpsd dropped is absent.  Our framed
sentences are aligned with gpsd's echoes in order; then:

* accepted by us and echoed: the samples are compared with gpsd's report.  gpsd builds a
  TPV over a cycle of sentences of one UTC time and prints it when the cycle ends, so a fix
  (GGA, GNS, RMC) and an RMC velocity are compared with the first TPV after the echo whose
  ``time`` is the fix's UTC time (``time`` absent for a fix without a date: gpsd has none
  either), the search ending at a TPV of a later time; a VTG (no time) with the TPV gpsd
  printed right after it, or else the first TPV of the cycle of the last timed sentence
  decoded before it; an HDT heading with the first ATT after it.
  Fields and tolerances: ``lat``/``lon`` 1e-7 deg, ``speed`` 0.0015 m/s, ``track`` 0.01
  deg, ``heading`` 0.01 deg, ``time`` exact (gpsd's millisecond ISO string); ``mode``
  disagrees when gpsd's report says no fix (mode < 2 or no position) where we have one;
  ``report`` when gpsd printed no report for the fix at all (e.g. its cycle moved on).
* rejected by us and absent from gpsd's output: a reject both agree on.
* rejected by us but echoed by gpsd (field ``accept``), accepted by us but dropped by gpsd
  (``drop``), echoed by gpsd but never framed by us (``framing``): disagreements.

A disagreement that a known-differences note (``--known FILE``, TOML, format below)
explains is reported as "known, explained" with the note's reason, not as a
disagreement.  Tolerances are never widened by the note.  Format::

    [[difference]]
    file = "bundg_zeus_9.log"       # glob on the log's file name (default "*")
    sentence = '^\\$GPGGA,'         # regex searched in the sentence (default: any)
    fields = ["lat", "lon"]         # lat lon time speed track heading mode report accept drop framing
    ours = "unsupported"            # for "accept": our reject reason (default: any)
    after = '^\\$..GLL,'            # optional: a sentence gpsd echoed between ours and its report
    count = 20                      # optional: exactly how many it explains in a matching log
    reason = "why gpsd and we differ, and why we keep our behaviour"

An entry with ``count`` that explains a different number of differences in a log its
``file`` matches is itself reported (``stale``): the note must be kept true.

Not NMEA: a file that starts as a known binary format (``BINARY_MAGICS``: MCAP, DataFlash,
BLF, MF4, gzip, zip) or in which not one line holds a sentence start (``NMEA_LINE_RE``,
``$GPGGA,``) is bad input, "not an NMEA capture".  Bytes that are not printable ASCII in a
reported sentence type or sentence (a binary receiver's garbage) are escaped (``\x00``) and
cut short.  A check file whose TPV times share not one time with the capture's fixes (gpsd's
output for another capture) gives one warning line on stderr, naming the check file (and
saying when it is not named ``LOG.chk``); the report names its lines by its own name.

Exit codes: 0 everything agrees (or is explained), 1 disagreements (or a stale note
entry), 2 bad input (a missing or unreadable file, not an NMEA capture, a malformed check
or note file): one line on stderr naming the file, no traceback.  Every file is opened by
``common.user_input.open_user_file``: a pipe, a device, a directory or a symlink loop is said to
be one; the capture, held whole for the comparison, may be at most ``MAX_CHECK_BYTES``, the
check file and the note ``MAX_NOTE_BYTES``.  A run of bytes without a line end is handed to the
framer in pieces of ``MAX_LINE_BYTES`` (no NMEA line is near it; 16 MB of NUL bytes took
quadratic time as one line).
"""

from __future__ import annotations

import argparse
import bisect
import fnmatch
import json
import math
import re
import sys
import tomllib
from collections import Counter
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any, BinaryIO, Final

from drivers.nmea import REJECT_REASONS, GpsSample, NmeaDecoder, NmeaFramer
from common.signals import GpsFix, GpsHeading, GpsVelocity
from common.user_input import UserFileError, open_user_file, read_user_file
from hil.record.log_reader import MCAP_MAGIC

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_DISAGREE",
    "EXIT_OK",
    "FIELDS",
    "TOLERANCES",
    "Capture",
    "CheckItem",
    "Comparison",
    "DecodedCapture",
    "Difference",
    "BINARY_MAGICS",
    "InputError",
    "KnownDifference",
    "NMEA_LINE_RE",
    "Sentence",
    "check",
    "compare",
    "configure_parser",
    "decode_capture",
    "gpsd_time",
    "load_known",
    "read_capture",
    "scan_capture",
    "iter_capture",
    "CaptureInfo",
    "read_gpsd_check",
    "format_report",
    "printable",
    "report_dict",
    "run",
]

EXIT_OK, EXIT_DISAGREE, EXIT_BAD_INPUT = 0, 1, 2

TOLERANCES: Final[dict[str, float]] = {
    "lat": 1e-7,  # deg
    "lon": 1e-7,  # deg
    "speed": 0.0015,  # m/s
    "track": 0.01,  # deg
    "heading": 0.01,  # deg
}
"""Largest |ours - gpsd| that agrees, per numeric field.  ``time`` must be equal."""

FIELDS: Final[tuple[str, ...]] = (
    "lat",
    "lon",
    "time",
    "speed",
    "track",
    "heading",
    "mode",
    "report",
    "accept",
    "drop",
    "framing",
)
"""Every field a difference can be about (see the module docstring)."""

_LOGGER_RE: Final = re.compile(rb"^\d{4}-\d\d-\d\d[ T]\d\d:\d\d:\d\d[^ ]*? .*? - (?=[$!])")
NMEA_LINE_RE: Final = re.compile(rb"[$!](?:[A-Z0-9]{5}|P[A-Z0-9]{3,4}),")
"""Bytes that look like an NMEA sentence's start: ``$GPGGA,``, ``!AIVDM,``, proprietary ``$PUBX,``."""
BINARY_MAGICS: Final[tuple[tuple[bytes, str], ...]] = (
    (MCAP_MAGIC[:5], "an MCAP file, a field log: hil replay reads it"),
    (b"\xa3\x95", "an ArduPilot DataFlash log"),
    (b"LOGG", "a BLF CAN log"),
    (b"MDF ", "an MF4 measurement file"),
    (b"\x1f\x8b", "gzip-compressed: decompress it first"),
    (b"PK\x03\x04", "a zip archive"),
)
"""The first bytes of formats that are not NMEA text, and what they are."""

_DATE_HEADER_RE: Final = re.compile(rb"^#\s*Date:\s*(.*?)\s*$")
_DELAY_COOKIE_RE: Final = re.compile(rb"^#\s*Delay-Cookie:\s*(\S+)\s+\S+")


class InputError(Exception):
    """Bad input: the message is one line that names the file."""


# ---------------------------------------------------------------------------------------------
# Reading and decoding a capture
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Capture:
    """A capture's receiver bytes, by line, with the log's own wrapping taken off.

    ``lines`` holds (1-based line number in the file, the bytes to feed the framer with the
    line's own CR/LF).  ``kind`` is ``"gpsd-log"`` (it had ``#`` comments), ``"logger"``
    (logger-prefixed text) or ``"plain"``.
    """

    path: Path
    kind: str
    lines: tuple[tuple[int, bytes], ...]
    comment_lines: int
    logger_lines: int  # logger lines without a sentence, skipped
    date_header: str | None
    unterminated: bool  # the last line had no line end (one is supplied)
    delay_cookie: bytes | None = None  # gpsd's write delimiter, taken out of the lines

    @property
    def data(self) -> bytes:
        """The bytes the framer is fed, in one piece."""
        return b"".join(chunk for _, chunk in self.lines)


@dataclass(frozen=True, slots=True)
class CaptureInfo:
    """What one streaming pass over a capture learns: its kind and counts (``scan_capture``)."""

    path: Path
    kind: str
    line_count: int  # lines that hold receiver bytes
    comment_lines: int
    logger_lines: int
    date_header: str | None
    unterminated: bool
    delay_cookie: bytes | None = None  # gpsd's ``# Delay-Cookie:`` delimiter, taken out of the lines


READ_BLOCK = 1 << 16  # 64 KiB: the lines of one block are all that is held at once
MAX_LINE_BYTES = 1 << 20  # bytes without a line end are handed on in pieces of this (NMEA: 82 a line)
MAX_CHECK_BYTES = 256 << 20  # check-nmea holds the capture whole; an import streams any size
MAX_NOTE_BYTES = 64 << 20  # a gpsd check file, a known-differences note


def _open(path: Path, limit: int | None, what: str) -> BinaryIO:
    """``open_user_file``'s file, or InputError naming the file and why not."""
    try:
        return open_user_file(path, limit, what)
    except UserFileError as e:
        raise InputError(str(e)) from None


def physical_lines(path: Path) -> Iterator[bytes]:
    """The file's lines with their own ends, as ``bytes.splitlines(keepends=True)`` splits them
    (CR, LF, CRLF), read a block at a time: memory stays flat however long the capture (a line
    longer than ``MAX_LINE_BYTES`` comes in pieces of it)."""
    with _open(path, None, "capture file") as f:
        pending: list[bytes] = []  # a line not ended yet, in pieces (joined once: linear time)
        held = 0
        while True:
            try:
                block = f.read(READ_BLOCK)
            except OSError as e:
                raise InputError(f"{path}: cannot read the capture ({e.strerror or e})") from None
            if not block:
                break
            if b"\n" not in block and b"\r" not in block:  # the line goes on
                pending.append(block)
                held += len(block)
                if held >= MAX_LINE_BYTES:
                    yield b"".join(pending)
                    pending, held = [], 0
                continue
            lines = (b"".join(pending) + block).splitlines(keepends=True)
            # The last piece may continue in the next block (no end yet, or a CR whose LF follows).
            tail = lines.pop() if lines and (lines[-1][-1:] != b"\n") else b""
            pending, held = ([tail], len(tail)) if tail else ([], 0)
            yield from lines
        if pending:
            yield b"".join(pending)


def scan_capture(path: Path) -> CaptureInfo:
    """One pass: gpsd log (``#`` comments), logger-prefixed text, or plain; the counts."""
    logger = comments = logger_lines = kept = 0
    date_header: str | None = None
    cookie: bytes | None = None
    last = b""
    for text in physical_lines(path):  # first: is any line logger-prefixed?
        if _LOGGER_RE.match(text):
            logger = 1
            break
    for text in physical_lines(path):
        if text.startswith(b"#"):
            comments += 1
            m = _DATE_HEADER_RE.match(text.rstrip(b"\r\n"))
            if m and date_header is None:
                date_header = m[1].decode("ascii", "replace")
            if cookie is None and (c := _DELAY_COOKIE_RE.match(text)):
                cookie = c[1]
            continue
        if logger and _LOGGER_RE.match(text) is None:
            logger_lines += 1
            continue
        kept += 1
        last = text
    unterminated = kept > 0 and last[-1:] not in (b"\r", b"\n")
    kind = "logger" if logger else "gpsd-log" if comments else "plain"
    return CaptureInfo(path, kind, kept, comments, logger_lines, date_header, unterminated, cookie)


def iter_capture(info: CaptureInfo) -> Iterator[tuple[int, bytes, bytes]]:
    """(line number, the receiver's bytes with the line's end, the logger's prefix or b"") per
    line that holds receiver bytes, streamed; an unterminated last line gets a line end."""
    logger, cookie = info.kind == "logger", info.delay_cookie
    for number, text in enumerate(physical_lines(info.path), 1):
        if text.startswith(b"#"):
            continue
        if cookie is not None:
            text = text.replace(cookie, b"")  # gpsfake splits the load there and never sends it
        prefix = b""
        if logger:
            m = _LOGGER_RE.match(text)
            if m is None:
                continue
            prefix, text = text[: m.end()], text[m.end():]
        if text[-1:] not in (b"\r", b"\n"):
            text += b"\n"  # only the last line can lack its end
        yield number, text, prefix


def read_capture(path: Path) -> Capture:
    """Read ``path`` whole as a gpsd log, a plain capture or a logger-prefixed text log (for the
    comparison with gpsd's expected output; ``hil.record.imports`` streams with ``iter_capture``)."""
    info = scan_capture(path)
    lines = tuple((number, text) for number, text, _ in iter_capture(info))
    return Capture(path, info.kind, lines, info.comment_lines, info.logger_lines, info.date_header, info.unterminated,
                   info.delay_cookie)


def printable(text: str, limit: int) -> str:
    """``text`` cut to ``limit`` characters, anything not printable ASCII escaped (``\\x00``)."""
    cut = text[:limit]
    out = "".join(c if c.isascii() and c.isprintable() else c.encode("unicode_escape").decode("ascii")
                  for c in cut)
    return out + ("..." if len(text) > limit else "")


@dataclass(frozen=True, slots=True)
class Sentence:
    """One framed sentence and what the decoder made of it."""

    index: int  # order among the capture's framed sentences
    line: int  # line number in the capture file
    text: str
    accepted: bool
    reason: str | None  # the reject reason, None when accepted
    detail: str | None
    samples: tuple[GpsSample, ...]

    @property
    def sentence_type(self) -> str:
        """``GGA`` for ``$GPGGA,...``; a proprietary or odd address as it stands, at most 12
        characters, bytes that are not printable ASCII escaped (a binary receiver's garbage)."""
        address = self.text[1:].split(",", 1)[0].split("*", 1)[0]
        if len(address) == 5 and address.isalnum() and address.isascii() and address.isupper() and address[0] != "P":
            return address[2:]
        return printable(address, 12) if address else "?"


@dataclass(frozen=True, slots=True)
class DecodedCapture:
    capture: Capture
    sentences: tuple[Sentence, ...]
    framer: NmeaFramer
    decoder: NmeaDecoder


def decode_capture(capture: Capture) -> DecodedCapture:
    """Feed the capture line by line through the driver's framer and decoder."""
    framer = NmeaFramer()
    decoder = NmeaDecoder(None)  # no projection: the codec checks positions anywhere on Earth
    counters = decoder.counters
    out: list[Sentence] = []
    for number, chunk in capture.lines:
        for text in framer.feed(chunk):
            rejected_before = counters.total_rejected
            samples = decoder.decode(text, 0.0)  # receive time: not in a capture
            if counters.total_rejected != rejected_before:
                last = counters.last_reject
                assert last is not None
                out.append(Sentence(len(out), number, text, False, last.reason, last.detail, ()))
            else:
                out.append(Sentence(len(out), number, text, True, None, None, tuple(samples)))
    return DecodedCapture(capture, tuple(out), framer, decoder)


# ---------------------------------------------------------------------------------------------
# gpsd's check file
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CheckItem:
    """One line of a gpsd ``.chk``: an echoed sentence or a JSON report (``report["class"]``)."""

    line: int
    sentence: str | None
    report: dict[str, Any] | None


def read_gpsd_check(path: Path) -> tuple[CheckItem, ...]:
    """gpsd's output for a log (SOURCES.md): echoed sentences and JSON reports, in order."""
    try:
        text = read_user_file(path, MAX_NOTE_BYTES, "gpsd check file").decode("ascii", errors="replace")
    except UserFileError as e:
        raise InputError(str(e)) from None
    items: list[CheckItem] = []
    for number, line in enumerate(text.splitlines(), 1):
        line = line.rstrip("\r")
        if line.startswith("{"):
            try:
                report = json.loads(line)
            except json.JSONDecodeError as e:
                raise InputError(f"{path}:{number}: not a JSON report ({e.msg})") from None
            if not isinstance(report, dict):
                raise InputError(f"{path}:{number}: not a JSON object")
            if report.get("class") == "TPV" and not (
                isinstance(report.get("time", ""), str) and isinstance(report.get("mode", 0), int)
            ):
                raise InputError(f"{path}:{number}: TPV with a non-text time or a non-integer mode")
            items.append(CheckItem(number, None, report))
        elif line[:1] in ("$", "!"):
            items.append(CheckItem(number, line, None))
        elif line.strip():
            raise InputError(f"{path}:{number}: neither an echoed sentence nor a JSON report")
    return tuple(items)


def gpsd_time(t: datetime | None) -> str | None:
    """A receiver time as gpsd prints it in a TPV (ISO 8601, milliseconds, ``Z``).

    A time with a sub-millisecond part cannot be printed exactly and gives ``...+NNNus``, so
    it never equals gpsd's string.
    """
    if t is None:
        return None
    text = t.strftime("%Y-%m-%dT%H:%M:%S.") + f"{t.microsecond // 1000:03d}Z"
    return text if t.microsecond % 1000 == 0 else f"{text}+{t.microsecond % 1000}us"


# ---------------------------------------------------------------------------------------------
# Known differences
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class KnownDifference:
    """One entry of the known-differences note (see the module docstring)."""

    index: int
    file: str
    sentence: re.Pattern[str] | None
    fields: frozenset[str]
    ours: str | None
    after: re.Pattern[str] | None
    count: int | None
    reason: str

    def applies_to_file(self, name: str) -> bool:
        return fnmatch.fnmatchcase(name, self.file)


_KNOWN_KEYS: Final = frozenset({"file", "sentence", "fields", "ours", "after", "count", "reason"})


def load_known(path: Path) -> tuple[KnownDifference, ...]:
    """Read a known-differences note; InputError names the file and the entry that is wrong."""
    try:
        doc = tomllib.loads(read_user_file(path, MAX_NOTE_BYTES, "known-differences note").decode("utf-8"))
    except UserFileError as e:
        raise InputError(str(e)) from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML ({e})") from None
    entries = doc.get("difference", [])
    if not isinstance(entries, list) or set(doc) - {"difference"}:
        raise InputError(f"{path}: expected only [[difference]] tables")
    out: list[KnownDifference] = []
    for i, entry in enumerate(entries, 1):
        where = f"{path}: [[difference]] #{i}"
        if not isinstance(entry, dict):
            raise InputError(f"{where}: not a table")
        unknown = set(entry) - _KNOWN_KEYS
        if unknown:
            raise InputError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        reason = entry.get("reason")
        if not isinstance(reason, str) or not reason.strip():
            raise InputError(f"{where}: 'reason' (a non-empty string) is required")
        fields = entry.get("fields")
        if not (isinstance(fields, list) and fields and all(f in FIELDS for f in fields)):
            raise InputError(f"{where}: 'fields' must be a non-empty list of {', '.join(FIELDS)}")
        ours = entry.get("ours")
        if ours is not None and ours not in REJECT_REASONS:
            raise InputError(f"{where}: 'ours' {ours!r} is not a reject reason ({', '.join(REJECT_REASONS)})")
        count = entry.get("count")
        if count is not None and (not isinstance(count, int) or isinstance(count, bool) or count < 0):
            raise InputError(f"{where}: 'count' must be a whole number >= 0")
        file = entry.get("file", "*")
        if not isinstance(file, str):
            raise InputError(f"{where}: 'file' must be a string")
        patterns: dict[str, re.Pattern[str] | None] = {}
        for key in ("sentence", "after"):
            value = entry.get(key)
            if value is None:
                patterns[key] = None
                continue
            if not isinstance(value, str):
                raise InputError(f"{where}: '{key}' must be a regex string")
            try:
                patterns[key] = re.compile(value)
            except re.error as e:
                raise InputError(f"{where}: '{key}' is not a valid regex ({e})") from None
        out.append(
            KnownDifference(
                index=i,
                file=file,
                sentence=patterns["sentence"],
                fields=frozenset(fields),
                ours=ours,
                after=patterns["after"],
                count=count,
                reason=reason.strip(),
            )
        )
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# Comparison
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Difference:
    """One field on which we and gpsd differ, and the note entry that explains it (if any)."""

    file: str
    line: int  # in the capture (0 for a "framing" difference: gpsd's echo we never framed)
    sentence: str
    field: str
    ours: Any
    gpsd: Any
    chk_line: int | None  # the .chk line of gpsd's report (or echo)
    known: KnownDifference | None = None
    between: tuple[str, ...] = ()  # sentences gpsd echoed between ours and its report

    def as_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "file": self.file,
            "line": self.line,
            "sentence": self.sentence,
            "field": self.field,
            "ours": self.ours,
            "gpsd": self.gpsd,
            "chk_line": self.chk_line,
        }
        if self.known is not None:
            d["known"] = self.known.index  # the entry of the note ("known" in the report: its reason)
        return d


@dataclass(slots=True)
class Comparison:
    """What agreed and what did not between our decode of a log and gpsd's output."""

    chk: Path
    fixes_compared: int = 0  # accepted GGA/GNS/RMC/VTG sentences held against a gpsd TPV
    fixes_agreeing: int = 0  # ... with every field in tolerance
    headings_compared: int = 0  # accepted HDT held against a gpsd ATT
    headings_agreeing: int = 0
    fields_compared: Counter[str] = field(default_factory=Counter)
    fields_agreeing: Counter[str] = field(default_factory=Counter)
    max_abs_error: dict[str, float] = field(default_factory=dict)  # over agreeing fields
    accepted_by_both: int = 0
    rejects_agreeing: int = 0  # rejected by us, dropped by gpsd
    rejected_by_us_accepted_by_gpsd: int = 0
    accepted_by_us_dropped_by_gpsd: int = 0
    echoed_not_framed: int = 0
    gpsd_sentences: int = 0
    gpsd_reports: Counter[str] = field(default_factory=Counter)
    differences: list[Difference] = field(default_factory=list)
    stale: list[tuple[KnownDifference, int]] = field(default_factory=list)  # (entry, count explained)
    warning: str | None = None  # the check file does not look like gpsd's output for this capture

    @property
    def disagreements(self) -> list[Difference]:
        return [d for d in self.differences if d.known is None]

    @property
    def explained(self) -> list[Difference]:
        return [d for d in self.differences if d.known is not None]

    @property
    def ok(self) -> bool:
        return not self.disagreements and not self.stale


def _angle_error(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


class _Comparer:
    """Aligns our sentences with gpsd's echoes, then holds each accepted one against gpsd's report."""

    def __init__(self, decoded: DecodedCapture, items: Sequence[CheckItem], chk: Path) -> None:
        self.decoded = decoded
        self.items = items
        self.file = decoded.capture.path.name
        self.result = Comparison(chk)
        self.echoes = [i for i, item in enumerate(items) if item.sentence is not None]
        self.result.gpsd_sentences = len(self.echoes)
        for item in items:
            if item.report is not None:
                self.result.gpsd_reports[str(item.report.get("class"))] += 1
        self.tpvs = [i for i, item in enumerate(items) if item.report and item.report.get("class") == "TPV"]
        self.echo_of: dict[int, int] = {}  # our sentence index -> its echo's item index
        self.ours_at: dict[int, Sentence] = {}  # echo item index -> our sentence
        self.cycle_time: str | None = None  # gpsd_time of the last timed sample decoded so far

    def run(self) -> Comparison:
        self._align()
        self.result.warning = self._other_capture()
        for s in self.decoded.sentences:
            echo_at = self.echo_of.get(s.index)
            if echo_at is None:
                if s.accepted:
                    self.result.accepted_by_us_dropped_by_gpsd += 1
                    self._differ(s, "drop", "accepted", "dropped", None)
                else:
                    self.result.rejects_agreeing += 1
            elif not s.accepted:
                self.result.rejected_by_us_accepted_by_gpsd += 1
                self._differ(s, "accept", s.reason, "echoed", echo_at)
            else:
                self.result.accepted_by_both += 1
                self._compare_samples(s, echo_at)
            for x in s.samples:
                if isinstance(x, (GpsFix, GpsVelocity)) and x.receiver_time is not None:
                    self.cycle_time = gpsd_time(x.receiver_time)
        for at in self.echoes:
            if at not in self.ours_at:  # gpsd echoed it; our framer never gave it
                self.result.echoed_not_framed += 1
                item = self.items[at]
                assert item.sentence is not None
                self.result.differences.append(
                    Difference(self.file, 0, item.sentence, "framing", "not framed", "echoed", item.line)
                )
        return self.result

    def _align(self) -> None:
        """Match each of our sentences with the next echo of the same text, in order."""
        echoes_of: dict[str, list[int]] = {}  # sentence text -> its echoes' item indices, ascending
        for at in self.echoes:
            text = self.items[at].sentence
            assert text is not None
            echoes_of.setdefault(text, []).append(at)
        after = -1  # item index of the last echo matched
        for s in self.decoded.sentences:
            candidates = echoes_of.get(s.text, [])
            k = bisect.bisect_right(candidates, after)
            if k < len(candidates):
                after = candidates[k]
                self.echo_of[s.index] = after
                self.ours_at[after] = s

    def _other_capture(self) -> str | None:
        """One line when the check file looks like gpsd's output for another capture: our fixes
        and gpsd's TPVs both have times and not one in common (its name said too, if not LOG.chk)."""
        ours = {gpsd_time(x.receiver_time) for s in self.decoded.sentences if s.accepted
                for x in s.samples if isinstance(x, GpsFix) and x.receiver_time is not None}
        theirs = {r.get("time") for i in self.tpvs if (r := self.items[i].report) is not None} - {None}
        if not ours or not theirs or ours & theirs:
            return None
        chk, log = self.result.chk, self.decoded.capture.path
        named = "" if chk.name == log.name + ".chk" else f", and it is not named {log.name}.chk"
        return (f"{chk} does not look like gpsd's output for {log}: no fix time in common "
                f"({len(ours)} fix times, {len(theirs)} TPV times){named}")

    # -- gpsd's reports -----------------------------------------------------------------------

    def _report_at_time(self, echo_at: int, time: str | None) -> tuple[int | None, int | None]:
        """gpsd's first TPV after ``echo_at`` with ``time`` (absent for None): (index, None).

        gpsd builds a TPV over a cycle of sentences of one UTC time and reports it when the
        cycle ends; a sentence of another time starts a new cycle.  A VTG has no time: it
        belongs to the cycle of the last timed sentence before it.

        The search stops at a TPV of a later time, gpsd having moved on without reporting
        ours: (None, index of that TPV).  (None, None): no later TPV at all.
        """
        for i in self.tpvs[bisect.bisect_right(self.tpvs, echo_at) :]:
            report = self.items[i].report
            assert report is not None
            theirs = report.get("time")
            if theirs == time:
                return i, None
            if theirs is not None and (time is None or theirs > time):
                return None, i
        return None, None

    def _report_right_after(self, echo_at: int) -> tuple[int | None, None]:
        """A TPV gpsd printed right after the echo, before the next echo: its reaction to it.

        Used for VTG, whose cycle is otherwise that of the last timed sentence we decoded;
        gpsd also takes a cycle's time from sentences we do not use (GLL), and then reports
        the VTG at once.
        """
        for i in range(echo_at + 1, len(self.items)):
            item = self.items[i]
            if item.sentence is not None:
                break
            if item.report is not None and item.report.get("class") == "TPV":
                return i, None
        return None, None

    def _first_att(self, echo_at: int) -> int | None:
        for i in range(echo_at + 1, len(self.items)):
            report = self.items[i].report
            if report is not None and report.get("class") == "ATT":
                return i
        return None

    def _between(self, echo_at: int, report_at: int) -> tuple[str, ...]:
        return tuple(
            item.sentence for item in self.items[echo_at + 1 : report_at] if item.sentence is not None
        )

    # -- fields -------------------------------------------------------------------------------

    def _compare_samples(self, s: Sentence, echo_at: int) -> None:
        fixes = [x for x in s.samples if isinstance(x, GpsFix)]
        velocities = [x for x in s.samples if isinstance(x, GpsVelocity)]
        headings = [x for x in s.samples if isinstance(x, GpsHeading)]
        if fixes or velocities:
            untimed = s.sentence_type == "VTG"
            time = self.cycle_time if untimed else gpsd_time((fixes or velocities)[0].receiver_time)
            at, moved_on = self._report_right_after(echo_at) if untimed else (None, None)
            if at is None:
                at, moved_on = self._report_at_time(echo_at, time)
            if at is None:
                later = self.items[moved_on].report if moved_on is not None else None
                theirs = "no TPV" if later is None else f"no TPV (next: {later.get('time')})"
                self._differ(s, "report", f"{'VTG of ' if untimed else ''}{time}", theirs, moved_on, echo_at)
            else:
                self.result.fixes_compared += 1
                self.result.fixes_agreeing += self._compare_tpv(s, fixes, velocities, echo_at, at)
        for h in headings:
            at = self._first_att(echo_at)
            if at is None:
                self._differ(s, "report", "heading", "no ATT", None)
                continue
            self.result.headings_compared += 1
            report = self.items[at].report
            assert report is not None
            ok = self._field(s, "heading", h.heading_compass_deg, report.get("heading"), at, echo_at, True)
            self.result.headings_agreeing += ok

    def _compare_tpv(
        self, s: Sentence, fixes: list[GpsFix], velocities: list[GpsVelocity], echo_at: int, at: int
    ) -> bool:
        report = self.items[at].report
        assert report is not None
        ok = True
        if fixes:
            fix = fixes[0]
            if not (report.get("mode", 0) >= 2 and "lat" in report and "lon" in report):
                self._differ(s, "mode", f"fix (quality {fix.fix_quality})", report.get("mode"), at, echo_at)
                return False
            ok &= self._field(s, "lat", fix.latitude_deg, report.get("lat"), at, echo_at)
            ok &= self._field(s, "lon", fix.longitude_deg, report.get("lon"), at, echo_at)
            ok &= self._field(s, "time", gpsd_time(fix.receiver_time), report.get("time"), at, echo_at)
        for v in velocities:
            ok &= self._field(s, "speed", v.speed_mps, report.get("speed"), at, echo_at)
            ok &= self._field(s, "track", v.course_compass_deg, report.get("track"), at, echo_at, True)
            if not fixes and s.sentence_type != "VTG":
                ok &= self._field(s, "time", gpsd_time(v.receiver_time), report.get("time"), at, echo_at)
        return ok

    def _field(
        self, s: Sentence, name: str, ours: Any, theirs: Any, at: int, echo_at: int, angle: bool = False
    ) -> bool:
        self.result.fields_compared[name] += 1
        if name == "time" or ours is None or theirs is None:
            agree, error = ours == theirs, 0.0
        elif isinstance(theirs, (int, float)) and not isinstance(theirs, bool):
            error = _angle_error(ours, theirs) if angle else abs(ours - theirs)
            agree = error <= TOLERANCES[name]
        else:
            agree, error = False, math.inf
        if not agree:
            self._differ(s, name, ours, theirs, at, echo_at)
            return False
        self.result.fields_agreeing[name] += 1
        if name in TOLERANCES and ours is not None:
            self.result.max_abs_error[name] = max(self.result.max_abs_error.get(name, 0.0), error)
        return True

    def _differ(
        self, s: Sentence, name: str, ours: Any, theirs: Any, at: int | None, echo_at: int | None = None
    ) -> None:
        chk_line = self.items[at].line if at is not None else None
        between = self._between(echo_at, at) if echo_at is not None and at is not None else ()
        self.result.differences.append(
            Difference(self.file, s.line, s.text, name, ours, theirs, chk_line, None, between)
        )


def _explain(comparison: Comparison, known: Sequence[KnownDifference], file: str) -> None:
    """Attach to each difference the first note entry that explains it; find stale entries."""
    used: Counter[int] = Counter()
    for i, d in enumerate(comparison.differences):
        for entry in known:
            if not entry.applies_to_file(file) or d.field not in entry.fields:
                continue
            if entry.sentence is not None and entry.sentence.search(d.sentence) is None:
                continue
            if entry.ours is not None and (d.field != "accept" or d.ours != entry.ours):
                continue
            if entry.after is not None and not any(entry.after.search(b) for b in d.between):
                continue
            comparison.differences[i] = Difference(
                d.file, d.line, d.sentence, d.field, d.ours, d.gpsd, d.chk_line, entry, d.between
            )
            used[entry.index] += 1
            break
    for entry in known:
        if entry.count is not None and entry.applies_to_file(file) and used[entry.index] != entry.count:
            comparison.stale.append((entry, used[entry.index]))


def compare(decoded: DecodedCapture, items: Sequence[CheckItem], chk: Path,
            known: Sequence[KnownDifference] = ()) -> Comparison:
    """Hold our decode of a log against gpsd's output for it (see the module docstring)."""
    comparison = _Comparer(decoded, items, chk).run()
    _explain(comparison, known, decoded.capture.path.name)
    return comparison


# ---------------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------------


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v


def report_dict(decoded: DecodedCapture, comparison: Comparison | None) -> dict[str, Any]:
    """Everything ``check-nmea`` found, as JSON-ready data."""
    cap, framer, counters = decoded.capture, decoded.framer, decoded.decoder.counters
    accepted: dict[str, int] = {}
    rejected: dict[str, dict[str, int]] = {}
    for s in decoded.sentences:
        if s.accepted:
            accepted[s.sentence_type] = accepted.get(s.sentence_type, 0) + 1
        else:
            assert s.reason is not None
            by_type = rejected.setdefault(s.reason, {})
            by_type[s.sentence_type] = by_type.get(s.sentence_type, 0) + 1
    samples = Counter(type(x).__name__ for s in decoded.sentences for x in s.samples)
    out: dict[str, Any] = {
        "log": str(cap.path),
        "kind": cap.kind,
        "lines": {
            "fed": len(cap.lines),
            "comments": cap.comment_lines,
            "logger_skipped": cap.logger_lines,
            "unterminated_last": cap.unterminated,
        },
        "date_header": cap.date_header,
        "framer": {
            "bytes_in": framer.bytes_in,
            "sentences": framer.lines_out,
            "garbage_bytes": framer.garbage_bytes,
            "overlong_lines": framer.overlong_lines,
            "non_ascii_lines": framer.non_ascii_lines,
        },
        "decoder": {
            "accepted": dict(sorted(accepted.items())),
            "rejected": {r: dict(sorted(rejected[r].items())) for r in REJECT_REASONS if r in rejected},
            "accepted_total": counters.total_accepted,
            "rejected_total": counters.total_rejected,
            "duplicates": counters.duplicates,
            "samples": dict(sorted(samples.items())),
        },
        "gpsd": None,
    }
    if comparison is None:
        return out
    c = comparison
    out["gpsd"] = {
        "chk": str(c.chk),
        "sentences_echoed": c.gpsd_sentences,
        "reports": dict(sorted(c.gpsd_reports.items())),
        "tolerances": dict(TOLERANCES),
        "fixes_compared": c.fixes_compared,
        "fixes_agreeing": c.fixes_agreeing,
        "headings_compared": c.headings_compared,
        "headings_agreeing": c.headings_agreeing,
        "fields_compared": dict(sorted(c.fields_compared.items())),
        "fields_agreeing": dict(sorted(c.fields_agreeing.items())),
        "max_abs_error": dict(sorted(c.max_abs_error.items())),
        "accepted_by_both": c.accepted_by_both,
        "rejects_agreeing": c.rejects_agreeing,
        "rejected_by_us_accepted_by_gpsd": c.rejected_by_us_accepted_by_gpsd,
        "accepted_by_us_dropped_by_gpsd": c.accepted_by_us_dropped_by_gpsd,
        "echoed_not_framed": c.echoed_not_framed,
        "disagreements": [
            {k: _json_value(v) for k, v in d.as_dict().items()} for d in c.disagreements
        ],
        "known": _known_summary(c.explained),
        "known_differences": [{k: _json_value(v) for k, v in d.as_dict().items()} for d in c.explained],
        "stale_known": [
            {"entry": e.index, "file": e.file, "expected": e.count, "explained": n, "reason": e.reason}
            for e, n in c.stale
        ],
        "ok": c.ok,
        "warning": c.warning,
    }
    return out


def _known_summary(explained: Iterable[Difference]) -> list[dict[str, Any]]:
    by_entry: dict[int, dict[str, Any]] = {}
    for d in explained:
        assert d.known is not None
        entry = by_entry.setdefault(
            d.known.index, {"entry": d.known.index, "reason": d.known.reason, "count": 0, "fields": Counter()}
        )
        entry["count"] += 1
        entry["fields"][d.field] += 1
    return [{**e, "fields": dict(sorted(e["fields"].items()))} for _, e in sorted(by_entry.items())]


def _format_value(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.10g}"
    return "-" if v is None else str(v)


def format_report(report: dict[str, Any], comparison: Comparison | None) -> str:
    """The human-readable summary printed on stdout."""
    lines = []
    ln, fr, dec = report["lines"], report["framer"], report["decoder"]
    lines.append(
        f"{report['log']}: {report['kind']}, {ln['fed']} lines fed, {ln['comments']} comment lines"
        + (f", {ln['logger_skipped']} logger lines skipped" if ln["logger_skipped"] else "")
        + (", last line unterminated" if ln["unterminated_last"] else "")
        + (f", header date {report['date_header']} (not used)" if report["date_header"] else "")
    )
    lines.append(
        f"framer: {fr['bytes_in']} bytes, {fr['sentences']} sentences, {fr['garbage_bytes']} garbage bytes, "
        f"{fr['overlong_lines']} overlong lines, {fr['non_ascii_lines']} non-ASCII lines"
    )
    acc = ", ".join(f"{t} {n}" for t, n in dec["accepted"].items()) or "none"
    lines.append(f"accepted {dec['accepted_total']}: {acc}; {dec['duplicates']} GGA/GNS duplicates")
    lines.append(f"rejected {dec['rejected_total']}:")
    for reason, by_type in dec["rejected"].items():
        detail = ", ".join(f"{t} {n}" for t, n in sorted(by_type.items(), key=lambda kv: (-kv[1], kv[0])))
        lines.append(f"  {reason} {sum(by_type.values(), 0)}: {detail}")
    g = report["gpsd"]
    if g is None or comparison is None:
        lines.append("gpsd: no check file, nothing compared")
        return "\n".join(lines)
    lines.append(
        f"gpsd {g['chk']}: {g['sentences_echoed']} sentences echoed, "
        + ", ".join(f"{n} {k}" for k, n in g["reports"].items())
    )
    lines.append(
        f"fixes compared {g['fixes_compared']}, agreeing {g['fixes_agreeing']}; "
        f"headings compared {g['headings_compared']}, agreeing {g['headings_agreeing']}"
    )
    lines.append(
        f"rejects agreeing {g['rejects_agreeing']}; rejected by us but accepted by gpsd "
        f"{g['rejected_by_us_accepted_by_gpsd']}; accepted by us but dropped by gpsd "
        f"{g['accepted_by_us_dropped_by_gpsd']}; echoed by gpsd but not framed by us {g['echoed_not_framed']}"
    )
    for k in g["known"]:
        fields = ", ".join(f"{f} {n}" for f, n in k["fields"].items())
        lines.append(f"known, explained (entry #{k['entry']}): {k['count']} ({fields}): {k['reason']}")
    for e, n in comparison.stale:
        lines.append(
            f"stale known difference (entry #{e.index}): explains {n}, the note says {e.count}: {e.reason}"
        )
    lines.append(f"disagreements {len(comparison.disagreements)}")
    for d in comparison.disagreements:
        where = f"{d.file}:{d.line}" if d.line else f"{comparison.chk.name}:{d.chk_line}"
        chk = f" (chk line {d.chk_line})" if d.chk_line is not None and d.line else ""
        lines.append(
            f"  {where}: {d.field}: ours {_format_value(d.ours)}, gpsd's {_format_value(d.gpsd)}{chk}: "
            f"{printable(d.sentence, 120)}"
        )
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------------------------


def _check_is_nmea(log: Path) -> None:
    """InputError when the file starts as a known binary format (``BINARY_MAGICS``)."""
    with _open(log, MAX_CHECK_BYTES, "capture file") as f:
        try:
            head = f.read(8)
        except OSError as e:
            raise InputError(f"{log}: cannot read the capture ({e.strerror or e})") from None
    for magic, what in BINARY_MAGICS:
        if head.startswith(magic):
            raise InputError(f"{log}: not an NMEA capture: {what}")


def check(
    log: Path, chk: Path | None, known: Sequence[KnownDifference] = ()
) -> tuple[DecodedCapture, Comparison | None]:
    """Decode ``log`` and, with ``chk``, compare with gpsd.  Raises InputError on bad input."""
    _check_is_nmea(log)
    capture = read_capture(log)
    if not any(NMEA_LINE_RE.search(chunk) for _, chunk in capture.lines):
        raise InputError(f"{log}: not an NMEA capture: not one line holds a sentence like $GPGGA,")
    decoded = decode_capture(capture)
    if chk is None:
        return decoded, None
    return decoded, compare(decoded, read_gpsd_check(chk), chk, known)


def configure_parser(p: argparse.ArgumentParser) -> None:
    """Add ``LOG``, ``--chk``, ``--known`` and ``--json`` to the ``check-nmea`` subcommand."""
    p.add_argument(
        "log",
        type=Path,
        metavar="LOG",
        help="NMEA capture: a gpsd .log, a plain .nmea/.txt or a logger's text log",
    )
    p.add_argument(
        "--chk",
        type=Path,
        default=None,
        metavar="CHK",
        help="gpsd's expected output for LOG (default: LOG.chk if it exists; otherwise nothing is compared)",
    )
    p.add_argument(
        "--known",
        type=Path,
        default=None,
        metavar="FILE",
        help="TOML note of known, explained differences from gpsd (e.g. tests/data/gpsd_differences.toml)",
    )
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write everything found as JSON")


def run(args: argparse.Namespace) -> int:
    """The ``check-nmea`` subcommand: 0 agree, 1 disagreements, 2 bad input (one line on stderr)."""
    log: Path = args.log
    chk: Path | None = args.chk
    try:
        _open(log, MAX_CHECK_BYTES, "capture file").close()
        if chk is None:
            default = log.with_name(log.name + ".chk")
            chk = default if default.is_file() else None
        else:
            _open(chk, MAX_NOTE_BYTES, "gpsd check file").close()
        known = load_known(args.known) if getattr(args, "known", None) is not None else ()
        decoded, comparison = check(log, chk, known)
        report = report_dict(decoded, comparison)
        if args.json is not None:
            try:
                args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
            except OSError as e:
                raise InputError(f"{args.json}: cannot write the JSON report ({e.strerror or e})") from None
    except InputError as e:
        print(f"hil check-nmea: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if comparison is not None and comparison.warning is not None:
        print(f"hil check-nmea: warning: {comparison.warning}", file=sys.stderr)
    print(format_report(report, comparison))
    return EXIT_OK if comparison is None or comparison.ok else EXIT_DISAGREE


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.record.check_nmea LOG ...`` until the lead registers ``hil check-nmea``."""
    parser = argparse.ArgumentParser(prog="hil check-nmea", description=__doc__.split("\n", 1)[0])
    configure_parser(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    raise SystemExit(main())
