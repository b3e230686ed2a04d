"""Streaming a field log in bounded memory: shared by ``hil report`` and ``hil export``.

* ``scan_extent``: the log's size and the time span of its messages, from the
  record headers alone (it seeks over chunk bodies), so a progress bar has a
  total also for a crashed run's log (no footer, no summary section);
* ``stream``, ``stream_frames`` and ``stream_batches``: ``hil.record.log_reader``'s readers
  with a progress bar on stderr when stderr is a terminal (the log time read of the log's span: chunks are written
  in time order, so this tracks the bytes read); nothing when it is not a tty;
* ``Envelope`` and ``Stride``: down-sampling while streaming to a bounded number
  of points, whatever the log's length.  ``Envelope`` (one signal against time)
  keeps the minimum and maximum of each bucket of samples, so spikes and the
  noise band survive decimation; ``Stride`` (rows such as x-y points of a track)
  keeps every k-th row.  Both start exact (k = 1) and double k each time they
  fill, so the log's length need not be known in advance;
* ``prepare_output_dir``: the output folder, created and checked writable up
  front, so a bad folder fails before the log is read.
"""

from __future__ import annotations

import math
import os
import struct
import sys
import tempfile
import time
from array import array
from collections.abc import Container, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np

from hil.record.codecs import SignalCodec
from hil.record.log_reader import (MCAP_MAGIC, Frame, LogIntegrity, LogMessage, LogReadError, decoded, open_log,
                                   read_batches)

_OP_FOOTER, _OP_MESSAGE, _OP_CHUNK, _OP_DATA_END = 0x02, 0x05, 0x06, 0x0F
DEFAULT_MAX_POINTS = 4000


class OutputDirError(ValueError):
    """The output folder cannot be created or written: one line naming it."""


@dataclass(frozen=True, slots=True)
class LogExtent:
    """What the record headers say about a log, without decoding a message."""

    path: Path
    size_bytes: int
    start_ns: int | None  # earliest message log time (None: no complete chunk or message)
    end_ns: int | None
    complete: bool  # finished cleanly: the data section ends and the footer is there
    chunks: int

    @property
    def span_s(self) -> float | None:
        if self.start_ns is None or self.end_ns is None:
            return None
        return (self.end_ns - self.start_ns) * 1e-9


def scan_extent(path: Path | str) -> LogExtent:
    """Walk the MCAP record headers (opcode, length) and read each chunk's message time range.

    Raises ``LogReadError`` (one line naming the file) when the file is missing, unreadable or
    not MCAP; a truncated tail just ends the scan."""
    p = Path(path)
    with open_log(p) as f:
        size = os.fstat(f.fileno()).st_size
        if f.read(8) != MCAP_MAGIC:
            raise LogReadError(f"{p}: not an MCAP log")
        start: int | None = None
        end: int | None = None
        chunks = 0
        complete = False
        pos = 8
        while pos + 9 <= size:
            f.seek(pos)
            head = f.read(9)
            if len(head) < 9:
                break
            op, length = head[0], struct.unpack_from("<Q", head, 1)[0]
            if pos + 9 + length > size:
                break  # a record cut short by a crash
            if op == _OP_CHUNK or op == _OP_MESSAGE:
                body = f.read(16 if op == _OP_CHUNK else 14)
                if op == _OP_CHUNK:
                    t0, t1 = struct.unpack_from("<QQ", body)
                    chunks += 1
                else:  # a message outside any chunk: channel (u16), sequence (u32), log time (u64)
                    t0 = t1 = struct.unpack_from("<Q", body, 6)[0]
                start = t0 if start is None else min(start, t0)
                end = t1 if end is None else max(end, t1)
            elif op == _OP_DATA_END:
                complete = True  # the summary section follows; the data is all there
                break
            elif op == _OP_FOOTER:
                complete = True
                break
            pos += 9 + length
    return LogExtent(p, size, start, end, complete, chunks)


class Progress:
    """A one-line progress bar on a terminal: log time read of the log's span."""

    def __init__(self, label: str, extent: LogExtent, stream: IO[str] | None = None,
                 min_interval_s: float = 0.2) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self.label = label
        self.extent = extent
        self.min_interval_s = min_interval_s
        self._next = 0.0
        self._wall0 = time.monotonic()
        self.messages = 0
        self._look_at = 1024

    def update(self, log_time_ns: int, messages: int = 1) -> None:
        """``messages`` more read, the last at ``log_time_ns``."""
        self.messages += messages
        if not self.enabled or self.messages < self._look_at:  # look at the clock every 1024 messages
            return
        self._look_at = self.messages + 1024
        now = time.monotonic()
        if now < self._next:
            return
        self._next = now + self.min_interval_s
        self._draw(log_time_ns, now)

    def _draw(self, log_time_ns: int, now: float, final: bool = False) -> None:
        ext = self.extent
        elapsed = now - self._wall0
        mb = ext.size_bytes / 1e6
        if ext.span_s and ext.start_ns is not None:
            frac = 1.0 if final else min(1.0, max(0.0, (log_time_ns - ext.start_ns) * 1e-9 / ext.span_s))
            width = 30
            filled = int(round(frac * width))
            bar = "#" * filled + "." * (width - filled)
            text = (f"{self.label} [{bar}] {100 * frac:5.1f}% of {mb:.1f} MB, "
                    f"{ext.span_s / 60:.1f} min of log, {elapsed:.0f} s")
        else:
            text = f"{self.label} {self.messages} messages of {mb:.1f} MB, {elapsed:.0f} s"
        self.stream.write("\r" + text + "\x1b[K")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self._draw(self.extent.end_ns or 0, time.monotonic(), final=True)
            self.stream.write("\n")
            self.stream.flush()


def stream_batches(path: Path | str, topics: Container[str] | None = None, *, label: str,
                   progress_stream: IO[str] | None = None, extent: LogExtent | None = None,
                   codecs: dict[str, SignalCodec] | None = None, integrity: LogIntegrity | None = None,
                   stop_at_damage: bool = False) -> Iterator[list[Frame]]:
    """``read_batches`` with a progress bar (on a terminal only)."""
    ext = extent if extent is not None else scan_extent(path)
    bar = Progress(label, ext, progress_stream)
    try:
        for batch in read_batches(path, topics, codecs=codecs, integrity=integrity, stop_at_damage=stop_at_damage):
            bar.update(batch[-1][1], len(batch))
            yield batch
    finally:
        bar.close()


def stream_frames(path: Path | str, topics: Container[str] | None = None, *, label: str,
                  progress_stream: IO[str] | None = None, extent: LogExtent | None = None,
                  codecs: dict[str, SignalCodec] | None = None,
                  integrity: LogIntegrity | None = None) -> Iterator[Frame]:
    """``read_frames`` with a progress bar (on a terminal only)."""
    for batch in stream_batches(path, topics, label=label, progress_stream=progress_stream, extent=extent,
                                codecs=codecs, integrity=integrity):
        yield from batch


def stream(path: Path | str, topics: Container[str] | None = None, *, label: str,
           progress_stream: IO[str] | None = None, extent: LogExtent | None = None,
           codecs: dict[str, SignalCodec] | None = None, integrity: LogIntegrity | None = None) -> Iterator[LogMessage]:
    """``read_log`` with a progress bar (on a terminal only); ``integrity`` says what was skipped."""
    return decoded(stream_frames(path, topics, label=label, progress_stream=progress_stream, extent=extent,
                                 codecs=codecs, integrity=integrity), integrity)


def prepare_output_dir(path: Path | str) -> Path:
    """Create ``path`` (and its parents) and check a file can be written in it."""
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=p, prefix=".write-test-"):
            pass
    except OSError as exc:
        raise OutputDirError(f"{p}: cannot write the output folder ({exc.strerror or exc})") from None
    return p


class Envelope:
    """One signal against time in at most ``max_points`` points: per bucket of k samples, its
    minimum and maximum (in time order).  k starts at 1 and doubles when the buckets fill."""

    __slots__ = ("max_buckets", "k", "_buckets", "_n", "_tmin", "_vmin", "_tmax", "_vmax", "count")

    def __init__(self, max_points: int = DEFAULT_MAX_POINTS) -> None:
        self.max_buckets = max(2, max_points // 2)
        self.k = 1
        self._buckets = array("d")  # tmin, vmin, tmax, vmax per completed bucket
        self._n = 0
        self._tmin = self._vmin = self._tmax = self._vmax = 0.0
        self.count = 0  # samples offered (finite ones)

    def add(self, t: float, v: float | None) -> None:
        if v is None or not math.isfinite(v):
            return
        self.count += 1
        if self._n == 0:
            self._tmin = self._tmax = t
            self._vmin = self._vmax = v
        else:
            if v < self._vmin:
                self._tmin, self._vmin = t, v
            if v > self._vmax:
                self._tmax, self._vmax = t, v
        self._n += 1
        if self._n >= self.k:
            self._buckets.extend((self._tmin, self._vmin, self._tmax, self._vmax))
            self._n = 0
            if len(self._buckets) >= 4 * self.max_buckets:
                self._halve()

    def _halve(self) -> None:
        b = self._buckets
        merged = array("d")
        for i in range(0, len(b) - 4, 8):
            tmin, vmin, tmax, vmax = b[i:i + 4]
            t2, v2, t3, v3 = b[i + 4:i + 8]
            if v2 < vmin:
                tmin, vmin = t2, v2
            if v3 > vmax:
                tmax, vmax = t3, v3
            merged.extend((tmin, vmin, tmax, vmax))
        if (len(b) // 4) % 2:
            merged.extend(b[-4:])
        self._buckets = merged
        self.k *= 2

    def points(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept points, in time order."""
        b = np.frombuffer(self._buckets, dtype=float).reshape(-1, 4) if self._buckets else np.empty((0, 4))
        if self._n:
            b = np.vstack([b, [[self._tmin, self._vmin, self._tmax, self._vmax]]])
        if not len(b):
            return np.empty(0), np.empty(0)
        first_is_min = b[:, 0] <= b[:, 2]
        t1 = np.where(first_is_min, b[:, 0], b[:, 2])
        v1 = np.where(first_is_min, b[:, 1], b[:, 3])
        t2 = np.where(first_is_min, b[:, 2], b[:, 0])
        v2 = np.where(first_is_min, b[:, 3], b[:, 1])
        t = np.column_stack([t1, t2]).ravel()
        v = np.column_stack([v1, v2]).ravel()
        keep = np.ones(len(t), dtype=bool)
        keep[1::2] = t2 != t1  # a bucket whose min and max are one sample: one point
        return t[keep], v[keep]

    def __len__(self) -> int:
        return self.count


class Stride:
    """Rows (e.g. x, y of a track) in at most ``max_points`` rows: every k-th row offered, k
    doubling when full, so the kept rows stay evenly spaced over the whole log."""

    __slots__ = ("max_points", "k", "rows", "count")

    def __init__(self, max_points: int = DEFAULT_MAX_POINTS) -> None:
        self.max_points = max(2, max_points)
        self.k = 1
        self.rows: list[tuple[Any, ...]] = []
        self.count = 0

    def add(self, *row: Any) -> None:
        if self.count % self.k == 0:
            self.rows.append(row)
            if len(self.rows) > self.max_points:
                self.rows = self.rows[::2]
                self.k *= 2
        self.count += 1

    def columns(self, n: int) -> list[np.ndarray]:
        """The kept rows as ``n`` float arrays (None -> NaN)."""
        if not self.rows:
            return [np.empty(0) for _ in range(n)]
        a = np.array([[np.nan if v is None else v for v in r[:n]] for r in self.rows], dtype=float)
        return [a[:, i] for i in range(n)]

    def __len__(self) -> int:
        return self.count


def break_gaps(t: np.ndarray, *series: np.ndarray, factor: float = 20.0) -> tuple[np.ndarray, ...]:
    """Insert NaN where consecutive times are more than ``factor`` x the median step apart, so a
    line plot does not bridge a gap (a signal absent for a while)."""
    if len(t) < 3:
        return (t, *series)
    dt = np.diff(t)
    positive = dt[dt > 0]
    if not len(positive):
        return (t, *series)
    gaps = np.nonzero(dt > factor * float(np.median(positive)))[0]
    if not len(gaps):
        return (t, *series)
    idx = gaps + 1
    out_t = np.insert(t, idx, np.nan)
    return (out_t, *(np.insert(s.astype(float), idx, np.nan) for s in series))


def as_float(v: Any) -> float | None:
    """A payload number as float; None for null, booleans, strings."""
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)
