"""``hil export LOG --csv DIR``: one CSV file per topic of a field log, for MATLAB and pandas.

Each topic becomes ``DIR/<topic with / as _>.csv`` (``/estimates/smo`` ->
``estimates_smo.csv``, ``/gps/fix`` -> ``gps_fix.csv``): a header row, then one
row per message in the log's order.  The first column, ``log_time_s``, is the
message's log time in seconds (the run time of its tick; the log's nanoseconds
written as an exact decimal); the payload's own
fields follow, flattened:

* nested objects are dotted: ``gps.state``, ``supervisor.heading.lambda_h``;
* a list of numbers becomes one column per element, the name made singular:
  ``positions`` [X, Y, psi] -> ``position_0``, ``position_1``, ``position_2``;
  any other list (strings, objects, an empty list) is one column of JSON text
  (``events`` -> ``["arm"]``, ``failed_checks`` -> ``[]``);
* byte fields (``/raw/gps``, ``/raw/gyro``, ``/raw/can``, ``/raw/gcs``) become ``data_hex``
  (the bytes as hex) and ``data_bytes`` (their count);
* null is an empty cell, booleans are 1 and 0, NaN and infinities are ``NaN``,
  ``Inf`` and ``-Inf`` (read as numbers by both ``readtable`` and
  ``pandas.read_csv``), other numbers keep every digit (``repr``).

Times are seconds everywhere (``t`` in the payloads already is).  The columns
are those of the topic's first message; a field that first appears later is
added at the end, and the rows before it get an empty cell.

The log is streamed (``hil.record.log_stream``): each topic's rows go straight to a
file in DIR as they are read, so memory does not grow with the log's length.
"""

from __future__ import annotations

import argparse
import csv
import json
import hashlib
import math
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from hil.record.log_reader import LogIntegrity, LogReadError
from hil.record.log_stream import LogExtent, OutputDirError, prepare_output_dir, scan_extent, stream

EXIT_OK, EXIT_BAD_INPUT = 0, 2
TIME_COLUMN = "log_time_s"


_MAX_STEM = 120  # bytes: well under the 255 bytes a file name may have on the usual file systems


def csv_name(topic: str) -> str:
    """The file name of a topic's CSV: ``/estimates/smo`` -> ``estimates_smo.csv``; a name too long
    for a file system (another tool's topics) is cut and ends in a hash of the whole topic."""
    stem = "_".join(part for part in topic.split("/") if part) or "root"
    stem = "".join(c if c.isalnum() or c in "._-" else "_" for c in stem)
    if len(stem.encode("utf-8")) > _MAX_STEM:
        cut = stem.encode("utf-8")[:_MAX_STEM - 9].decode("utf-8", "ignore")
        stem = f"{cut}_{hashlib.sha1(topic.encode('utf-8')).hexdigest()[:8]}"
    return stem + ".csv"


def cell(v: Any) -> str:
    """One scalar as CSV text (null empty, booleans 1/0, NaN/Inf spelled for MATLAB and pandas)."""
    if v is None:
        return ""
    if v is True:
        return "1"
    if v is False:
        return "0"
    if isinstance(v, float):
        if math.isnan(v):
            return "NaN"
        if math.isinf(v):
            return "Inf" if v > 0 else "-Inf"
        return repr(v)
    return str(v)


def seconds(ns: int) -> str:
    """Nanoseconds as exact decimal seconds: 90_000_000 -> ``0.09``."""
    sign, ns = ("-", -ns) if ns < 0 else ("", ns)
    frac = f"{ns % 1_000_000_000:09d}".rstrip("0") or "0"
    return f"{sign}{ns // 1_000_000_000}.{frac}"


def _singular(key: str) -> str:
    head, _, last = key.rpartition(".")
    if len(last) > 1 and last.endswith("s") and not last.endswith("ss"):
        last = last[:-1]
    return f"{head}.{last}" if head else last


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def flatten(payload: Any) -> dict[str, str]:
    """A message's payload as {column: cell}, in the payload's field order (see the module doc)."""
    out: dict[str, str] = {}
    if not isinstance(payload, dict):
        payload = {"value": payload}
    _flatten_into(out, "", payload)
    return out


def _flatten_into(out: dict[str, str], key: str, v: Any) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flatten_into(out, f"{key}.{k}" if key else str(k), x)
    elif isinstance(v, list):
        if v and all(_is_number(x) for x in v):
            stem = _singular(key)
            for i, x in enumerate(v):
                out[f"{stem}_{i}"] = cell(x)
        else:
            out[key] = json.dumps(v, separators=(",", ":"))
    elif isinstance(v, (bytes, bytearray)):
        out[f"{key}_hex"] = bytes(v).hex()
        out[f"{key}_bytes"] = str(len(v))
    else:
        out[key] = cell(v)


@dataclass
class TopicCsv:
    """Where one topic's rows went."""

    topic: str
    path: Path
    columns: list[str]
    rows: int


class _TopicWriter:
    """Rows to a hidden part file as they come; the header (the columns known at the end) is
    written when the topic is finished."""

    def __init__(self, topic: str, path: Path) -> None:
        self.topic = topic
        self.path = path
        self.part = path.with_name(f".{path.name}.part")
        self.columns = [TIME_COLUMN]
        self._index = {TIME_COLUMN: 0}
        self._first_width: int | None = None
        self.rows = 0
        self._file: IO[str] = open(self.part, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self._csv = csv.writer(self._file, lineterminator="\n")

    def write(self, log_time_ns: int, payload: Any) -> None:
        flat = flatten(payload)
        for k in flat:
            if k not in self._index:
                self._index[k] = len(self.columns)
                self.columns.append(k)
        if self._first_width is None:
            self._first_width = len(self.columns)
        row = [seconds(log_time_ns)]
        row.extend(flat.get(c, "") for c in self.columns[1:])
        self._csv.writerow(row)
        self.rows += 1

    def finish(self) -> TopicCsv:
        self._file.close()
        width = len(self.columns)
        with open(self.path, "w", newline="", encoding="utf-8") as out, \
                open(self.part, newline="", encoding="utf-8") as body:
            w = csv.writer(out, lineterminator="\n")
            w.writerow(self.columns)
            if self._first_width == width:
                shutil.copyfileobj(body, out)
            else:  # columns appeared after the first rows: pad those rows
                for row in csv.reader(body):
                    w.writerow(row + [""] * (width - len(row)))
        self.part.unlink()
        return TopicCsv(self.topic, self.path, list(self.columns), self.rows)

    def abandon(self) -> None:
        self._file.close()
        self.part.unlink(missing_ok=True)


@dataclass
class Export:
    """The files written (topics in order of first appearance), the log's extent and what its
    reading skipped (damaged chunks, messages that do not decode) or where it ended."""

    files: list[TopicCsv]
    extent: LogExtent
    integrity: LogIntegrity


def export_csv(log: Path | str, out_dir: Path | str, *, progress_stream: IO[str] | None = None) -> Export:
    """Stream ``log`` into one CSV per topic in ``out_dir``.

    Raises ``LogReadError`` for a log that cannot be read and ``OutputDirError`` for a folder
    that cannot be written (both one line naming the file)."""
    extent = scan_extent(log)
    out = prepare_output_dir(out_dir)
    writers: dict[str, _TopicWriter] = {}
    names: set[str] = set()
    integrity = LogIntegrity()
    try:
        for m in stream(log, label="export", progress_stream=progress_stream, extent=extent, integrity=integrity):
            w = writers.get(m.topic)
            if w is None:
                name = csv_name(m.topic)
                stem, n = name[:-4], 2
                while name in names:  # two topics that map to one name
                    name, n = f"{stem}_{n}.csv", n + 1
                names.add(name)
                try:
                    w = writers[m.topic] = _TopicWriter(m.topic, out / name)
                except OSError as exc:
                    raise OutputDirError(f"{out / name}: cannot write ({exc.strerror or exc})") from None
            try:
                w.write(m.log_time_ns, m.payload)
            except OSError as exc:
                raise OutputDirError(f"{w.part}: cannot write ({exc.strerror or exc})") from None
        try:
            return Export([w.finish() for w in writers.values()], extent, integrity)
        except OSError as exc:
            raise OutputDirError(f"{out}: cannot write the CSV files ({exc.strerror or exc})") from None
    finally:
        for w in writers.values():
            if w.part.exists():
                w.abandon()


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("log_file", type=Path, metavar="LOG",
                   help="a field log (MCAP) written by hil sim / run / replay")
    p.add_argument("--csv", type=Path, required=True, metavar="DIR", dest="csv_dir",
                   help="write one CSV per topic into DIR (created if needed)")


def run(args: argparse.Namespace) -> int:
    """The ``export`` subcommand: 0 written; 2 bad input (one line on stderr naming the file)."""
    try:
        result = export_csv(args.log_file, args.csv_dir)
    except (LogReadError, OutputDirError) as exc:
        print(f"hil export: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    files = result.files
    rows = sum((f.rows for f in files), 0)
    note = result.integrity.describe()
    tail = "" if note is None else f" ({note})"
    print(f"hil export: {len(files)} CSV files, {rows} rows, in {args.csv_dir}{tail}")
    return EXIT_OK
