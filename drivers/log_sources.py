"""Recorded logs as sources: ArduPilot DataFlash logs (GPS, gyro) and python-can CAN logs (encoders).

Replay and offline analysis read the same typed samples as the live drivers
(:mod:`common.signals`), decoded by the libraries that wrote or documented the formats.
The conformance data are in ``tests/data/corpus`` (provenance and licences in
``tests/data/corpus/SOURCES.md``): ``mavlink/test.BIN`` (pymavlink's ArduPlane test log)
with pymavlink's expected dump ``test.BIN.py3.dumped``, and python-can's and SavvyCAN's CAN
logs in ``can/``.

DataFlash (``.BIN``): :class:`DataFlashLog`
    Read with pymavlink's ``DFReader_binary`` (the reader ``mavutil.mavlink_connection``
    picks for a ``.bin`` path).  Yields, in log order:

    * GPS (instance ``gps_instance``) -> :class:`GpsFix` and :class:`GpsVelocity`.
      ``Lat``/``Lng`` deg (stored as int32 1e-7 deg), ``Alt`` m, ``HDop``, ``NSats``,
      ``Spd`` m/s and ``GCrs`` deg clockwise from north; ``x``/``y`` through
      :class:`common.geo.UtmProjection` (the zone of the first fix unless one is given).
      ``fix_quality`` is GGA's: ArduPilot ``Status`` 2 (2D) and 3 (3D) -> 1, 4 (DGPS) -> 2,
      5 (RTK float) -> 5, 6 (RTK fixed) -> 4; status 0/1 (no GPS, no fix) gives no sample
      (``rejected["no_fix"]``).  ``receiver_time`` is the GPS's own time (``GWk`` weeks +
      ``GMS`` ms since 1980-01-06) minus the 18 s GPS-UTC offset in force since 2017-01-01
      (``GPS_UTC_OFFSET_S``; older logs would need the offset of their date).
    * IMU (instance ``imu_instance``: ``IMU``/``IMU2``/``IMU3`` in older logs, the ``I``
      column in newer ones) -> :class:`GyroSample` with ``yaw_rate = -GyrZ`` (ArduPilot logs
      body rates in rad/s, FRD axes; the project's yaw rate is ENU, CCW positive).  A sample
      logged with ``GH`` = 0 (gyro unhealthy) is rejected ``gyro_unhealthy``; a rate that is
      not finite or above 20 rad/s ``out_of_range``.

    A file that starts as a DataFlash log but holds no valid record, or whose formats the
    reader refuses, raises LogSourceError.  What pymavlink prints about a corrupt stretch (its
    C indexer on the process's own stdout/stderr, its parser on Python's) is kept off the
    terminal and counted in ``corrupt``: ``bad_header_bytes`` (bytes the indexer found no
    record at), ``resyncs`` and ``skipped_bytes`` (stretches the parser skipped),
    ``bad_records``, ``unknown_types``, ``other_complaints``.

    Every sample's ``t`` is the message's ``TimeUS`` (``TimeMS`` in old logs) in seconds:
    the autopilot's clock since boot, the time the message was logged.  The IMU's
    ``device_time_s`` is the same.

CAN logs (ASC, BLF, TRC, candump ``.log``, and whatever else ``can.LogReader`` reads):
    :class:`CanLogFrames` (and :func:`can_log_frames`) yields ``(t, can.Message)`` for every
    recorded frame, ``t`` being the frame's timestamp as python-can's reader gives it
    (seconds; ASC relative to the measurement start, BLF/candump/TRC as recorded).  A text
    log goes to python-can's reader line by line: a line it refuses is skipped and counted
    (``garbled_lines``, the first in ``first_garbled``) and a new reader goes on after it,
    given the log's header lines again.  What python-can's readers log about a record they drop
    (TRCReader logs the raw line, binary bytes and all) is kept off the terminal and counted the
    same way (``garbled_lines``).  A binary log (BLF, MF4) that fails mid-file gives the
    frames before it and says where it stopped (``stopped``), also a BLF cut at an object
    boundary (python-can ends there without an error; its header's file size says more).  :class:`EncoderLog` feeds them through
    :meth:`drivers.can_codec.ActuatorBusCodec.decode_encoder_counts` (``configs/boat.dbc``)
    and yields ``(t, EncoderCounts)``: frames with other IDs (or extended IDs) are counted in
    ``other_frames``, error frames in ``error_frames``, and frames with the encoder ID that do
    not decode in ``rejected`` by the codec's reason (``error_frame``, ``remote_frame``, ``fd_frame``,
    ``short_frame``, ``long_frame``; ``malformed`` for anything else).

Bad input: a file that is missing, not a regular file (``common.user_input.open_user_file``
says which: a directory, a pipe, a device, a symlink loop), unreadable, empty where the format
cannot be, not of its format, or corrupt past what the reader can skip raises
:class:`LogSourceError` with one line naming the file (``"<path>: <what is wrong>"``), a
user error for the CLI to print without a traceback (a CAN log: only when not one frame could
be read).  pymavlink skips corrupt DataFlash records by itself.  Bad records inside a
readable log are counted, never raised.
"""

from __future__ import annotations

import contextlib
import ctypes
import gzip
import io
import logging
import math
import os
import re
import sys
import tempfile
from collections import Counter, deque
from collections.abc import Callable, Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Final

import can
from can.io.generic import TextIOMessageReader
from can.io.player import MESSAGE_READERS

from drivers.can_codec import ActuatorBusCodec, CanDecodeError, EncoderCounts
from common.geo import ProjectionError, UtmProjection
from common.user_input import UserFileError, clip, open_user_file
from drivers.gyro import MAX_RATE_RAD_S
from common.signals import GpsFix, GpsVelocity, GyroSample

GPS_EPOCH: Final = datetime(1980, 1, 6, tzinfo=UTC)
GPS_UTC_OFFSET_S: Final = 18  # leap seconds between GPS time and UTC since 2017-01-01 (IERS Bulletin C)
ARDUPILOT_GPS_STATUS_TO_GGA_QUALITY: Final[dict[int, int]] = {2: 1, 3: 1, 4: 2, 5: 5, 6: 4}
DATAFLASH_MAGIC: Final = bytes([0xA3, 0x95, 0x80])  # record header (0xA3 0x95) + the first record: FMT (128)


class LogSourceError(ValueError):
    """A log that cannot be read: one line, naming the file."""

    def __init__(self, path: str | os.PathLike[str], message: str) -> None:
        self.path = str(path)
        self.message = message
        super().__init__(f"{self.path}: {message}")


def _open(path: str | os.PathLike[str]) -> io.BufferedReader:
    """``open_user_file``'s file (regular, readable, opened without blocking), or LogSourceError."""
    try:
        return open_user_file(path, what="log")  # type: ignore[return-value]
    except UserFileError as exc:
        raise LogSourceError(exc.path, exc.reason) from None


def _check_file(path: str | os.PathLike[str]) -> Path:
    """The path of a regular, readable file, or LogSourceError saying what it is not."""
    _open(path).close()
    return Path(path)


def _head(p: Path, n: int) -> bytes:
    with _open(p) as f:
        try:
            return f.read(n)
        except OSError as exc:
            raise LogSourceError(p, f"cannot read the file ({exc.strerror or exc})") from None


# ---------------------------------------------------------------------------------------------
# ArduPilot DataFlash
# ---------------------------------------------------------------------------------------------


_COMPLAINTS: Final = (
    ("bad header", "bad_header_bytes"),  # its indexer, one line per byte that starts no record
    ("unknown msg type", "unknown_types"),
    ("Skipped", "resyncs"),  # its parser, once per stretch of bad bytes it skips
    ("Failed to parse", "bad_records"),
    ("bad msg at offset", "bad_records"),
)
_SKIPPED_RE: Final = re.compile(r"Skipped (\d+) bad bytes")


def _count_complaints(text: str, into: Counter[str]) -> None:
    """pymavlink's printed complaints about a log, counted by what they say (``_COMPLAINTS``)."""
    for line in text.splitlines():
        for start, name in _COMPLAINTS:
            if start in line:
                into[name] += 1
                if m := _SKIPPED_RE.search(line):
                    into["skipped_bytes"] += int(m[1])
                break
        else:
            if line.strip():
                into["other_complaints"] += 1


@contextlib.contextmanager
def _output_kept() -> Iterator[io.StringIO]:
    """What is printed meanwhile, on Python's streams and on the process's own fds 1 and 2
    (pymavlink's C indexer prints there), kept in the StringIO yielded, not shown.  The fds are
    the process's: for the main thread of a command-line import, never around the control loop."""
    kept = io.StringIO()
    sys.stdout.flush()
    sys.stderr.flush()
    with tempfile.TemporaryFile() as tmp:
        saved = os.dup(1), os.dup(2)
        try:
            os.dup2(tmp.fileno(), 1)
            os.dup2(tmp.fileno(), 2)
            with contextlib.redirect_stdout(kept), contextlib.redirect_stderr(kept):
                yield kept
        finally:
            with contextlib.suppress(Exception):
                ctypes.CDLL(None).fflush(None)  # C stdio's buffers, into the file before it goes
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            tmp.seek(0)
            kept.write(tmp.read().decode("utf-8", "replace"))


def _instance(name: str, base: str, msg: object) -> int | None:
    """Sensor instance of a DataFlash message: the ``I`` column, else the name's digit (IMU2 -> 1)."""
    if name == base:
        return int(getattr(msg, "I", 0))
    suffix = name[len(base) :]
    return int(suffix) - 1 if suffix.isdigit() else None


def _message_time(msg: object) -> float | None:
    us = getattr(msg, "TimeUS", None)
    if us is not None:
        return float(us) * 1e-6
    ms = getattr(msg, "TimeMS", None)
    return None if ms is None else float(ms) * 1e-3


class DataFlashLog:
    """GPS fixes/velocities and gyro samples of an ArduPilot DataFlash log, in log order.

    Iterating opens the file again each time; counters (``counts`` of what was yielded,
    ``rejected`` by reason) restart with each iteration.  ``projection`` is the one given,
    or after iterating the zone of the first fix.
    """

    GPS_NAMES: Final = ("GPS", "GPS2", "GPS3")
    IMU_NAMES: Final = ("IMU", "IMU2", "IMU3")

    def __init__(
        self,
        path: str | os.PathLike[str],
        projection: UtmProjection | None = None,
        *,
        gps_instance: int = 0,
        imu_instance: int = 0,
    ) -> None:
        self.path = _check_file(path)
        head = _head(self.path, len(DATAFLASH_MAGIC))
        if not head:
            raise LogSourceError(self.path, "empty file")
        if head != DATAFLASH_MAGIC:
            raise LogSourceError(self.path, "not an ArduPilot DataFlash log (no 0xA3 0x95 FMT record at the start)")
        self.projection = projection
        self.gps_instance = gps_instance
        self.imu_instance = imu_instance
        self.counts: Counter[str] = Counter()
        self.rejected: Counter[str] = Counter()
        self.corrupt: Counter[str] = Counter()  # what pymavlink skipped, by its complaint (_COMPLAINTS)

    def __iter__(self) -> Iterator[GpsFix | GpsVelocity | GyroSample]:
        from pymavlink import DFReader  # imported here: pymavlink's mavutil pulls in a lot

        self.counts.clear()
        self.rejected.clear()
        self.corrupt.clear()
        said = io.StringIO()
        try:
            with _output_kept() as said:  # the reader's complaints, counted, never printed
                log = DFReader.DFReader_binary(str(self.path))
        except Exception as exc:  # noqa: BLE001 - whatever the reader raises, it is this file's fault
            raise LogSourceError(self.path, f"not a readable DataFlash log ({type(exc).__name__}: {exc})") from None
        finally:
            _count_complaints(said.getvalue(), self.corrupt)
        if not sum(getattr(log, "counts", None) or [1], 0):  # the reader's index found no record at all
            log.close()
            raise LogSourceError(self.path, "not a readable DataFlash log (no valid record)")
        wanted = set(self.GPS_NAMES + self.IMU_NAMES)
        said = io.StringIO()
        try:
            while True:
                try:
                    with contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):  # its parser's
                        msg = log.recv_match(type=wanted)
                except Exception as exc:  # noqa: BLE001
                    samples = sum(self.counts.values(), 0)
                    raise LogSourceError(self.path, f"corrupt DataFlash log after {samples} samples ({exc})") from None
                if said.tell():
                    _count_complaints(said.getvalue(), self.corrupt)
                    said.seek(0)
                    said.truncate()
                if msg is None:
                    return
                name = msg.get_type()
                if name.startswith("GPS"):
                    if _instance(name, "GPS", msg) == self.gps_instance:
                        yield from self._gps(msg)
                elif _instance(name, "IMU", msg) == self.imu_instance:
                    sample = self._imu(msg)
                    if sample is not None:
                        yield sample
        finally:
            log.close()

    def _gps(self, msg: object) -> list[GpsFix | GpsVelocity]:
        t = _message_time(msg)
        quality = ARDUPILOT_GPS_STATUS_TO_GGA_QUALITY.get(int(getattr(msg, "Status", 0)))
        if t is None:
            self.rejected["no_time"] += 1
            return []
        if quality is None:
            self.rejected["no_fix"] += 1
            return []
        lat, lon = float(getattr(msg, "Lat")), float(getattr(msg, "Lng"))
        try:
            if self.projection is None:
                self.projection = UtmProjection.for_origin(lat, lon)
            x, y = self.projection.to_xy(lat, lon)
        except ProjectionError:
            self.rejected["out_of_range"] += 1
            return []
        week, ms = int(getattr(msg, "GWk", 0)), int(getattr(msg, "GMS", 0))
        utc = (
            GPS_EPOCH + timedelta(weeks=week, milliseconds=ms) - timedelta(seconds=GPS_UTC_OFFSET_S) if week > 0 else None
        )
        alt = getattr(msg, "Alt", None)
        hdop = getattr(msg, "HDop", None)
        sats = getattr(msg, "NSats", None)
        fix = GpsFix(
            t,
            utc,
            lat,
            lon,
            x,
            y,
            quality,
            None if sats is None else int(sats),
            None if hdop is None else float(hdop),
            None if alt is None else float(alt),
        )
        out: list[GpsFix | GpsVelocity] = [fix]
        self.counts["gps_fix"] += 1
        speed, course = getattr(msg, "Spd", None), getattr(msg, "GCrs", None)
        if speed is not None and math.isfinite(float(speed)) and float(speed) >= 0.0:
            crs = None if course is None or not math.isfinite(float(course)) else float(course) % 360.0
            out.append(GpsVelocity(t, utc, float(speed), crs))
            self.counts["gps_velocity"] += 1
        return out

    def _imu(self, msg: object) -> GyroSample | None:
        t = _message_time(msg)
        if t is None:
            self.rejected["no_time"] += 1
            return None
        if int(getattr(msg, "GH", 1)) == 0:
            self.rejected["gyro_unhealthy"] += 1
            return None
        rate = float(getattr(msg, "GyrZ"))
        if not (math.isfinite(rate) and abs(rate) <= MAX_RATE_RAD_S):
            self.rejected["out_of_range"] += 1
            return None
        self.counts["gyro"] += 1
        return GyroSample(t, -rate, t)  # FRD z-down -> ENU z-up


# ---------------------------------------------------------------------------------------------
# CAN logs
# ---------------------------------------------------------------------------------------------


class _LineFeed:
    """A text CAN log's lines, handed one at a time to a python-can reader as its file.

    python-can's text readers are generators that end at their first exception; the feed stays
    open across them (the reader's ``stop`` closing it does nothing), so a new reader takes the
    lines after a garbled one, with the log's header lines (ASC's ``base``/``timestamps``, TRC's
    ``;$COLUMNS``...) put in front again.  ``number`` is the physical line last taken from the
    file.  Bytes that are not UTF-8 are replaced (a reader then skips or refuses the line) and
    the line is counted in ``not_text``.
    """

    HEADER_MAX: Final = 1000  # lines kept as the header: those before the first frame

    def __init__(self, lines: Iterator[bytes]) -> None:
        self._f = lines
        self.number = 0
        self.not_text = 0
        self._front: deque[str] = deque()
        self._taken: list[str] | None = []  # the file's lines so far, until the header is known
        self.header: list[str] | None = None

    def __iter__(self) -> _LineFeed:
        return self

    def __next__(self) -> str:
        if self._front:
            return self._front.popleft()
        raw = next(self._f)
        self.number += 1
        try:
            line = raw.decode("utf-8")
        except UnicodeDecodeError:
            self.not_text += 1
            line = raw.decode("utf-8", "replace")
        if self._taken is not None:
            self._taken.append(line)
            if len(self._taken) > self.HEADER_MAX:
                self.fix_header()
        return line

    def readline(self) -> str:
        return next(self, "")

    def fix_header(self) -> None:
        """The lines taken before the one just taken are the header (at the first frame or error)."""
        if self.header is None:
            self.header = (self._taken or [])[:-1][: self.HEADER_MAX]
            self._taken = None

    def restart(self) -> None:
        self._front = deque(self.header or ())

    def close(self) -> None:
        """The reader's ``stop``: the file stays open for the next reader."""


_FIRST_GARBLED_CHARS: Final = 120  # the first garbled line's reason is cut to this


class _Complaints(logging.Handler):
    """python-can's readers' log records, handed to a function instead of the terminal."""

    def __init__(self, on_record: Callable[[logging.LogRecord], None]) -> None:
        super().__init__(logging.WARNING)
        self._on_record = on_record

    def emit(self, record: logging.LogRecord) -> None:
        self._on_record(record)


@contextlib.contextmanager
def _reader_logs_kept(on_record: Callable[[logging.LogRecord], None]) -> Iterator[None]:
    """Meanwhile python-can's readers' warnings (logger ``can.io``) go to ``on_record``, not shown."""
    logger = logging.getLogger("can.io")
    handler, propagate = _Complaints(on_record), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


class CanLogFrames:
    """Every frame of a CAN log as ``(timestamp s, can.Message)``, read by python-can's readers.

    A text log (candump ``.log``, ASC, TRC, CSV; also gzipped) is fed line by line
    (:class:`_LineFeed`): a line the reader refuses is skipped and counted (``garbled_lines``,
    the first in ``first_garbled``: its line number and python-can's reason) and the reader goes
    on after it, so every good frame is read.  A binary log (BLF, MF4) that fails mid-file stops
    there: the frames before it are yielded and ``stopped`` says where and why, once.

    Raises LogSourceError (naming the file) when the file is missing or unreadable, of a format
    python-can does not read, or without a single readable frame where something was refused.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = _check_file(path)
        self.frames = 0
        self.garbled_lines = 0
        self.first_garbled: str | None = None
        self.stopped: str | None = None
        self._feed: _LineFeed | None = None  # the text log being read

    def __iter__(self) -> Iterator[tuple[float, can.Message]]:
        self.frames = self.garbled_lines = 0
        self.first_garbled = self.stopped = None
        p = self.path
        suffixes = [x.lower() for x in p.suffixes[-2:]]
        gz = bool(suffixes) and suffixes[-1] == ".gz"
        real = suffixes[-2] if gz and len(suffixes) == 2 else (suffixes[-1] if suffixes and not gz else "")
        reader_cls = MESSAGE_READERS.get(real)
        with _reader_logs_kept(self._complaint):
            if reader_cls is not None and issubclass(reader_cls, TextIOMessageReader):
                yield from self._text(reader_cls, gz)
            else:
                yield from self._binary()

    def _complaint(self, record: logging.LogRecord) -> None:
        """A record python-can's reader dropped and logged: counted as garbled, never printed."""
        where = f"line {self._feed.number}" if self._feed is not None else f"after frame {self.frames}"
        self._garbled(f"{where}: python-can: {record.getMessage()}")

    def _garbled(self, what: str) -> None:
        self.garbled_lines += 1
        if self.first_garbled is None:
            self.first_garbled = clip(ascii(what)[1:-1], _FIRST_GARBLED_CHARS)  # binary bytes escaped

    def _text(self, reader_cls: type[TextIOMessageReader], gz: bool) -> Iterator[tuple[float, can.Message]]:
        p = self.path
        raw = _open(p)  # closed below
        f: gzip.GzipFile | io.BufferedReader = gzip.GzipFile(fileobj=raw, mode="rb") if gz else raw
        feed = self._feed = _LineFeed(iter(f))
        try:
            while True:
                taken = feed.number
                try:
                    for msg in reader_cls(feed):  # type: ignore[arg-type]  # a file as far as the reader goes
                        feed.fix_header()
                        self.frames += 1
                        yield float(msg.timestamp), msg
                    break
                except (OSError, EOFError) as exc:  # the file itself (a gzip cut short): stop there
                    self._stop(exc)
                    break
                except Exception as exc:  # noqa: BLE001 - python-can's reason for refusing this line
                    feed.fix_header()
                    if feed.number == taken:  # the header alone fails: nothing after it can be read
                        self._stop(exc)
                        break
                    self._garbled(f"line {feed.number}: {type(exc).__name__}: {exc}")
                    feed.restart()
        finally:
            self._feed = None
            f.close()
            raw.close()
        if self.frames == 0 and (self.garbled_lines or feed.not_text):
            what = (f"{self.garbled_lines} garbled lines, the first at {self.first_garbled}" if self.garbled_lines
                    else f"{feed.not_text} lines not text")
            raise LogSourceError(p, f"corrupt CAN log: not one frame read ({what})")

    def _binary(self) -> Iterator[tuple[float, can.Message]]:
        p = self.path
        try:
            with can.LogReader(p) as reader:
                for msg in reader:
                    self.frames += 1
                    yield float(msg.timestamp), msg
                declared = getattr(reader, "file_size", None)  # a BLF header's own size of the file
                actual = p.stat().st_size
                if isinstance(declared, int) and actual < declared:
                    self._stop(EOFError(f"cut short: {actual} bytes of the {declared} its header declares"))
        except LogSourceError:
            raise
        except ValueError as exc:
            if self.frames == 0 and "unknown log format" in str(exc):
                raise LogSourceError(p, f"not a CAN log format python-can reads ({p.suffix or 'no suffix'})") from None
            self._stop(exc)
        except Exception as exc:  # noqa: BLE001 - struct.error, BLFParseError, OSError...: the file is bad
            self._stop(exc)

    def _stop(self, exc: BaseException) -> None:
        """A log that cannot be read past this point: an error without a frame, else where it stopped."""
        where = f"at frame {self.frames + 1} ({type(exc).__name__}: {exc})"
        if self.frames == 0:
            raise LogSourceError(self.path, f"corrupt CAN log {where}")
        self.stopped = f"stopped {where}; the {self.frames} frames before it read"


def can_log_frames(path: str | os.PathLike[str]) -> Iterator[tuple[float, can.Message]]:
    """Every frame of a CAN log as ``(timestamp s, can.Message)``: ``iter(CanLogFrames(path))``."""
    return iter(CanLogFrames(path))


class EncoderLog:
    """ENCODER_COUNTS of a CAN log as ``(t, EncoderCounts)``; every other frame counted.

    Counters (restart with each iteration): ``frames`` read, ``encoder_frames`` decoded,
    ``other_frames`` (other or extended IDs), ``error_frames``, ``rejected`` by reason.
    """

    def __init__(self, path: str | os.PathLike[str], codec: ActuatorBusCodec | None = None) -> None:
        self.path = _check_file(path)
        self.source = CanLogFrames(self.path)  # its garbled_lines, first_garbled and stopped
        self.codec = codec if codec is not None else ActuatorBusCodec()
        self.frames = self.encoder_frames = self.other_frames = self.error_frames = 0
        self.rejected: Counter[str] = Counter()

    def __iter__(self) -> Iterator[tuple[float, EncoderCounts]]:
        self.frames = self.encoder_frames = self.other_frames = self.error_frames = 0
        self.rejected.clear()
        codec = self.codec
        for t, msg in self.source:
            self.frames += 1
            if msg.is_error_frame:
                self.error_frames += 1
            elif msg.arbitration_id != codec.encoder_id or msg.is_extended_id:
                self.other_frames += 1
                continue
            try:
                counts = codec.decode_encoder_counts(msg)  # error frames are refused here, by reason
            except CanDecodeError as exc:
                self.rejected[exc.reason] += 1
                continue
            except Exception:  # noqa: BLE001 - cantools' own errors on a garbled payload
                self.rejected["malformed"] += 1
                continue
            self.encoder_frames += 1
            yield t, counts
