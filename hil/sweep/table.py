"""The sweep's rows on disk: the journal that makes it resumable, and ``runs.parquet`` / ``runs.csv``.

``DIR/rows.jsonl`` gets one line per finished run as soon as it finishes (so a sweep that is
interrupted keeps what it ran); a rerun reads it and skips every row whose key is there.  The
tables hold the rows of the sweep as asked: what was run (mission, seed, sea state, every
override as ``set.KEY``, the key, the ``hil sim`` command), how it ended (``exit_code``,
``status``, ``error``) and every numeric field of its summary flattened with dots
(``tracking.cross_track_rms_m``, ``observers.smo.position_rmse_m``, ...), whatever fields the
summary has; plus ``failsafe_count`` and ``final_state``.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import IO, Any, Iterable

JOURNAL = "rows.jsonl"
TEXT_COLUMNS = frozenset({"error", "final_state", "stopped_by", "mission_command", "command", "mission", "mission_path"})


def flatten_numeric(summary: dict[str, Any], prefix: str = "") -> dict[str, float | int | bool | None]:
    """Every number (and true/false) in ``summary``'s nested tables, keyed by its dotted path; lists
    (events, failsafes) are left out: they are counted by the row instead."""
    out: dict[str, float | int | bool | None] = {}
    for key, value in summary.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_numeric(value, path + "."))
        elif isinstance(value, (bool, int, float)):
            out[path] = value
    return out


def make_row(identity: dict[str, Any], outcome: dict[str, Any]) -> dict[str, Any]:
    """A table row: what was run and how it ended."""
    summary = outcome.get("summary") or {}
    row = dict(identity)
    row.update(exit_code=outcome["exit_code"], status=outcome["status"], error=outcome.get("error"),
               run_wall_s=outcome.get("run_wall_s"), final_state=summary.get("final_state"),
               failsafe_count=len(summary.get("failsafes") or []) if summary else None)
    row.update(flatten_numeric(summary))
    return row


class Journal:
    """``DIR/rows.jsonl``: rows keyed by ``key``; later lines win."""

    def __init__(self, directory: Path) -> None:
        self.path = directory / JOURNAL
        self.rows: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            for line in self.path.read_text(encoding="utf-8").splitlines():
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    continue  # a line cut short by a crash of the sweep itself
                self.rows[row["key"]] = row
        self._file: IO[str] | None = None

    def add(self, row: dict[str, Any]) -> None:
        if self._file is None:
            torn = self.path.exists() and self.path.stat().st_size > 0 and not self.path.read_bytes().endswith(b"\n")
            self._file = self.path.open("a", encoding="utf-8")
            if torn:  # end the line a crash cut short, or the next row would join it and be lost too
                self._file.write("\n")
        self._file.write(json.dumps(row, allow_nan=True) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())
        self.rows[row["key"]] = row

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def columns(rows: Iterable[dict[str, Any]]) -> list[str]:
    """Every column, in the order first seen (identity first, then outcome, then the summary's)."""
    return list(dict.fromkeys(k for r in rows for k in r))


def write_tables(directory: Path, rows: list[dict[str, Any]]) -> tuple[Path, Path]:
    """``runs.parquet`` and ``runs.csv`` with one row per run and the union of the columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = columns(rows)
    data = {}
    for c in cols:
        values = [r.get(c) for r in rows]
        kinds = {type(v) for v in values if v is not None}
        if kinds <= {int, float} and float in kinds:
            values = [None if v is None else float(v) for v in values]
        elif len(kinds) > 1:  # mixed kinds (never expected): keep the text
            values = [None if v is None else str(v) for v in values]
        # text columns typed as text even when every value is empty (so two sweeps' tables concatenate)
        data[c] = pa.array(values, type=pa.string() if c in TEXT_COLUMNS and not kinds - {str} else None)
    parquet, csv_path = directory / "runs.parquet", directory / "runs.csv"
    pq.write_table(pa.table(data), parquet)
    with csv_path.open("w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow({c: _csv(r.get(c)) for c in cols})
    return parquet, csv_path


def _csv(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    return v
