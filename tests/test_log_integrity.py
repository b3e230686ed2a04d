"""Damaged and cut-short field logs (hil.record.log_reader's LogIntegrity): a chunk that fails its CRC
or does not decompress is skipped by report and export and ends a replay where it starts; a log cut
short says so; a message that does not decode is skipped and counted; a replay never records over
the log it reads."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from hil.core.config import DEFAULT_MISSION
from hil.record.export import csv_name, export_csv
from hil.record.field_log import LogWriter
from hil.record.log_reader import LogIntegrity, read_log
from hil.record.replay import ReplayError, replay_log
from hil.sim.config import load_config
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("logs") / "run.mcap"
    run_headless(load_config(None), load_plan(DEFAULT_MISSION), seed=5, sea_state=2, duration_s=20.0,
                 log=LogWriter(path))
    return path


def _hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=REPO, capture_output=True, text=True, timeout=120)


def _chunks(path: Path) -> list[tuple[int, int, int, int]]:
    """(file offset, length, first and last message log time ns) of each chunk, from the log's summary."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [(c.chunk_start_offset, c.chunk_length, c.message_start_time, c.message_end_time)
            for c in summary.chunk_indexes]


def _ticks_between(path: Path, start_ns: int, end_ns: int) -> int:
    return sum(1 for m in read_log(path, {"/tick"}) if start_ns <= m.log_time_ns <= end_ns)


def _damage(src: Path, dst: Path, chunk: int) -> tuple[int, int]:
    """A copy of ``src`` with the middle of one chunk's compressed records inverted; that chunk's times."""
    offset, length, start_ns, end_ns = _chunks(src)[chunk]
    data = bytearray(src.read_bytes())
    middle = offset + length // 2
    for i in range(middle, middle + 4):
        data[i] ^= 0xFF
    dst.write_bytes(bytes(data))
    return start_ns, end_ns


def test_a_damaged_chunk_ends_a_replay_where_it_starts_and_report_and_export_read_past_it(
        recorded: Path, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged.mcap"
    start_ns, end_ns = _damage(recorded, damaged, chunk=3)
    ticks_before = _ticks_between(recorded, 0, start_ns - 1)
    ticks_in_chunk = _ticks_between(recorded, start_ns, end_ns)
    ticks_all = _ticks_between(recorded, 0, 2**63 - 1)
    assert 0 < ticks_before and 0 < ticks_in_chunk < ticks_all - ticks_before

    summary = replay_log(damaged)
    assert summary["ticks"] == ticks_before  # the exact part: up to the damage
    assert summary["divergence"]["exact"]
    chunks = summary["integrity"]["damaged_chunks"]
    assert len(chunks) == 1 and chunks[0]["start_s"] == start_ns / 1e9
    assert summary["integrity"]["stopped_at_damage"]

    proc = _hil("replay", str(damaged), "--headless", "--no-log")
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"a damaged chunk at log time {start_ns / 1e9:.2f}" in proc.stdout, proc.stdout

    integrity = LogIntegrity()
    ticks_read = sum(1 for _ in read_log(damaged, {"/tick"}, integrity=integrity))
    assert ticks_read == ticks_all - ticks_in_chunk  # everything after the damaged chunk too
    assert len(integrity.damaged_chunks) == 1 and integrity.complete

    result = export_csv(damaged, tmp_path / "csv")
    tick_csv = next(f for f in result.files if f.topic == "/tick")
    assert tick_csv.rows == ticks_all - ticks_in_chunk
    assert len(result.integrity.damaged_chunks) == 1
    proc = _hil("report", str(damaged), "-o", str(tmp_path / "report"))
    assert proc.returncode == 0 and "1 damaged chunk(s) skipped" in proc.stdout, proc.stdout + proc.stderr



def test_a_damaged_record_header_between_chunks_is_stepped_over_by_the_summary(recorded: Path, tmp_path: Path) -> None:
    """A flipped opcode where a chunk record starts: the framing cannot go on from it, but the log's
    footer and summary are whole, so the reading goes on at the next chunk the summary indexes."""
    chunks = _chunks(recorded)
    damaged = tmp_path / "opcode.mcap"
    data = bytearray(recorded.read_bytes())
    offset, _, start_ns, _ = chunks[3]
    assert data[offset] == 0x06  # a Chunk record's opcode
    data[offset:offset + 9] = bytes(9)  # its opcode and length gone
    damaged.write_bytes(bytes(data))
    ticks_all = _ticks_between(recorded, 0, 2**63 - 1)
    last_ns = chunks[-1][3]

    integrity = LogIntegrity()
    ticks = [m.log_time_ns for m in read_log(damaged, {"/tick"}, integrity=integrity)]
    assert integrity.complete and integrity.ended is None  # not taken for a crashed run's cut-short log
    assert len(integrity.damaged_chunks) == 1 and integrity.damaged_chunks[0].start_ns == start_ns
    assert ticks[-1] == last_ns and ticks_all - 100 <= len(ticks) < ticks_all  # read on to the end

    summary = replay_log(damaged)  # a replay stops at the damage, as at a damaged chunk
    assert summary["integrity"]["stopped_at_damage"] and summary["divergence"]["exact"]
    assert _ticks_between(recorded, 0, start_ns - 1) == summary["ticks"]


def test_a_log_cut_short_says_so_and_one_cut_inside_its_first_chunk_is_one_line(recorded: Path, tmp_path: Path) -> None:
    chunks = _chunks(recorded)
    cut = tmp_path / "cut.mcap"
    data = recorded.read_bytes()
    cut.write_bytes(data[:chunks[4][0] + 100])  # inside the fifth chunk: a crashed run's file
    proc = _hil("replay", str(cut), "--headless", "--no-log")
    assert proc.returncode == 0, proc.stderr
    assert "the log ends without its footer (cut short" in proc.stdout, proc.stdout
    assert "divergence: 0" in proc.stdout

    early = tmp_path / "early.mcap"
    early.write_bytes(data[:chunks[0][0] + chunks[0][1] // 2])
    proc = _hil("replay", str(early), "--headless", "--no-log")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "cut short before the end of its first chunk" in proc.stderr


def test_a_replay_never_records_over_the_log_it_reads(recorded: Path, tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    shutil.copy(recorded, log)
    before = log.read_bytes()
    link = tmp_path / "link.mcap"
    link.symlink_to(log)
    for target in (log, link):
        proc = _hil("replay", str(log), "--headless", "--log", str(target))
        assert proc.returncode == 2 and "is the log being replayed" in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert log.read_bytes() == before


def test_a_message_that_does_not_decode_is_skipped_and_counted(tmp_path: Path) -> None:
    foreign = tmp_path / "foreign.mcap"
    with open(foreign, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/other/json", "json", schema)
        for i, data in enumerate([json.dumps({"a": 1}).encode(), b"{not json", json.dumps({"a": 3}).encode()]):
            writer.add_message(channel, log_time=i * 1_000_000, data=data, publish_time=i * 1_000_000)
        writer.finish()
    integrity = LogIntegrity()
    payloads = [m.payload for m in read_log(foreign, integrity=integrity)]
    assert [p["a"] for p in payloads] == [1, 3]
    assert integrity.undecodable == {"/other/json": 1} and integrity.complete
    proc = _hil("export", str(foreign), "--csv", str(tmp_path / "csv"))
    assert proc.returncode == 0 and "1 message(s) that do not decode skipped (/other/json)" in proc.stdout, proc.stdout


def test_a_topic_too_long_for_a_file_name_gets_a_short_distinct_csv_name() -> None:
    long_a, long_b = "/x" * 200 + "/a", "/x" * 200 + "/b"
    a, b = csv_name(long_a), csv_name(long_b)
    assert a != b and len(a.encode()) <= 130 and a.endswith(".csv")
    assert csv_name("/estimates/smo") == "estimates_smo.csv"


def test_the_log_of_an_import_says_to_replay_the_recording_it_came_from(tmp_path: Path) -> None:
    capture = REPO / "tests" / "data" / "corpus" / "nmea" / "nmea-rtk.log"
    out = tmp_path / "import.mcap"
    proc = _hil("replay", str(capture), "--headless", "--log", str(out))
    assert proc.returncode == 0, proc.stderr
    with pytest.raises(ReplayError, match="a log of an import .*replay the recording it was made from"):
        replay_log(out)
