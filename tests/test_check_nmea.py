"""Tests of ``hil check-nmea`` (hil/record/check_nmea.py): the driver's codec held against gpsd.

The corpus is tests/data/corpus/nmea (see tests/data/corpus/SOURCES.md): ``*.log`` and
``*.log.chk`` are gpsd's regression logs and what gpsd printed for them (ntpsec/gpsd,
test/daemon/, snapshot 46977faa8f94eb036ca68c24a3fc0d233732e707, BSD-2-Clause): every
sentence gpsd accepted, echoed, interleaved with its JSON reports (TPV, SKY, ATT...); a
sentence gpsd dropped is absent.  ``data.log`` is pynmea2's example log (Knio/pynmea2,
examples/data.log, MIT) and ``nmea_log.txt`` a Blue Robotics ArduSub logger's text log
(clydemcqueen/ardusub_log_tools, testing/nmea_log.txt, MIT); neither has a ``.chk``.

The known differences from gpsd, with their reasons, are tests/data/gpsd_differences.toml.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
from pathlib import Path
from typing import Any

import pytest

from hil.record.check_nmea import (
    EXIT_BAD_INPUT,
    EXIT_DISAGREE,
    EXIT_OK,
    TOLERANCES,
    InputError,
    check,
    decode_capture,
    configure_parser,
    load_known,
    read_capture,
    read_gpsd_check,
    run,
)

CORPUS = Path(__file__).resolve().parent / "data" / "corpus"
NMEA_CORPUS = CORPUS / "nmea"
KNOWN = Path(__file__).resolve().parent / "data" / "gpsd_differences.toml"

# Measured with this decoder (python -m hil.record.check_nmea LOG --known tests/data/gpsd_differences.toml):
# fixes compared, fixes agreeing, rejects agreeing (rejected by us and dropped by gpsd).
MEASURED: dict[str, tuple[int, int, int]] = {
    "beidou-gb.log": (3, 3, 0),
    "bundg_zeus_9.log": (318, 282, 0),
    "firefly-II.log": (23, 23, 23),
    "furuno_gl_ga.log": (32, 31, 0),
    "garmin48.log": (2, 2, 1),
    "gp-320fw-2019-04-07-coldboot.log": (4, 4, 38),
    "humminbird-M37.log": (30, 30, 0),
    "nmea-fuzzy-cases.log": (28, 28, 0),
    "nmea-rtk.log": (244, 244, 0),
    "saab-r4.log": (36, 35, 0),
    "st-teseo-liv4f.log": (36, 36, 1),
    "telit-pls83-w.log": (58, 58, 0),
    "triton400.log": (8, 8, 0),
    "ublox-zed-f9p-nmea.log": (87, 87, 0),
}


def corpus_files() -> list[Path]:
    """Every capture in the corpus folder (the .chk files are gpsd's output, not captures)."""
    return sorted(p for p in NMEA_CORPUS.iterdir() if p.is_file() and not p.name.endswith(".chk"))


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hil check-nmea")
    configure_parser(p)
    return p


def run_cli(*argv: str | Path) -> int:
    return run(parser().parse_args([str(a) for a in argv]))


def run_json(tmp_path: Path, *argv: str | Path) -> tuple[int, dict[str, Any]]:
    out = tmp_path / "report.json"
    code = run_cli(*argv, "--json", out)
    return code, json.loads(out.read_text())


# ---------------------------------------------------------------------------------------------
# The whole corpus, against gpsd
# ---------------------------------------------------------------------------------------------


def test_the_corpus_holds_every_log_measured() -> None:
    names = {p.name for p in corpus_files()}
    assert set(MEASURED) <= names
    with_chk = {p.name for p in NMEA_CORPUS.glob("*.log") if p.with_name(p.name + ".chk").exists()}
    assert with_chk == set(MEASURED)


@pytest.mark.parametrize("path", corpus_files(), ids=lambda p: p.name)
def test_every_corpus_log_agrees_with_gpsd_given_the_known_differences(
    path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, report = run_json(tmp_path, path, "--known", KNOWN)
    stdout = capsys.readouterr().out
    assert code == EXIT_OK, stdout
    assert report["framer"]["sentences"] > 0
    gpsd = report["gpsd"]
    if path.name not in MEASURED:  # no .chk: decoded and counted, nothing compared
        assert gpsd is None and "nothing compared" in stdout
        assert report["decoder"]["accepted_total"] >= 1
        return
    compared, agreeing, rejects_agreeing = MEASURED[path.name]
    assert gpsd["ok"] and gpsd["disagreements"] == [] and gpsd["stale_known"] == []
    assert gpsd["fixes_compared"] >= compared
    assert gpsd["fixes_agreeing"] >= agreeing
    assert gpsd["rejects_agreeing"] >= rejects_agreeing
    assert gpsd["accepted_by_us_dropped_by_gpsd"] == 0  # we never make a sample of what gpsd dropped
    assert gpsd["echoed_not_framed"] == 0  # and our framer never loses what gpsd's packet layer kept
    # Every difference is explained by an entry of the note, with the reason printed.
    for entry in gpsd["known"]:
        assert entry["reason"] in stdout


def test_corpus_totals_are_large_and_values_equal_gpsds_to_its_printed_digits() -> None:
    """Over the corpus: ~900 fix sentences compared, and where we agree we agree exactly -- the
    largest |ours - gpsd| is gpsd's own rounding when it prints (lat/lon 9 decimals, speed 3,
    track 4), far inside the tolerances."""
    known = load_known(KNOWN)
    compared = agreeing = headings = rejects = 0
    worst: dict[str, float] = {}
    for path in corpus_files():
        chk = path.with_name(path.name + ".chk")
        if not chk.exists():
            continue
        _, c = check(path, chk, known)
        assert c is not None and c.ok
        compared += c.fixes_compared
        agreeing += c.fixes_agreeing
        headings += c.headings_agreeing
        rejects += c.rejects_agreeing
        for name, err in c.max_abs_error.items():
            worst[name] = max(worst.get(name, 0.0), err)
    assert compared >= 909 and agreeing >= 871 and headings >= 12 and rejects >= 63
    assert worst["lat"] <= 5.001e-10 and worst["lon"] <= 5.001e-10  # half of gpsd's 9th decimal
    assert worst["speed"] <= 0.0005 + 1e-12
    assert worst["track"] <= 5e-5 and worst["heading"] <= 5e-4
    assert all(worst[name] < tol for name, tol in TOLERANCES.items())


def test_without_the_note_the_differences_are_disagreements(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, report = run_json(tmp_path, NMEA_CORPUS / "bundg_zeus_9.log")
    stdout = capsys.readouterr().out
    assert code == EXIT_DISAGREE
    fields = {d["field"] for d in report["gpsd"]["disagreements"]}
    assert fields == {"accept", "lat", "lon", "report", "speed", "track"}
    assert "bundg_zeus_9.log:59: lat: ours 52.85014167, gpsd's 52.85014 (chk line 59)" in stdout
    # A log with nothing to explain agrees without the note.
    assert run_cli(NMEA_CORPUS / "nmea-rtk.log") == EXIT_OK


def test_the_known_gll_overwrite_is_explained_only_where_gpsd_echoed_a_gll_between() -> None:
    """The ``after`` condition is checked: the GLL must sit between our GGA and gpsd's TPV."""
    _, c = check(NMEA_CORPUS / "bundg_zeus_9.log", NMEA_CORPUS / "bundg_zeus_9.log.chk", load_known(KNOWN))
    assert c is not None
    gll = [d for d in c.explained if d.field in ("lat", "lon")]
    assert len(gll) == 40
    assert all(any(s.startswith("$GPGLL,") for s in d.between) for d in gll)


# ---------------------------------------------------------------------------------------------
# A corrupted gpsd output makes it fail, naming the line
# ---------------------------------------------------------------------------------------------


def copy_log(tmp_path: Path, name: str) -> tuple[Path, Path]:
    log = tmp_path / name
    shutil.copyfile(NMEA_CORPUS / name, log)
    shutil.copyfile(NMEA_CORPUS / (name + ".chk"), log.with_name(name + ".chk"))
    return log, log.with_name(name + ".chk")


def edit_first_tpv(chk: Path, time: str, key: str, delta: float | None = None, value: Any = None) -> int:
    """Change ``key`` of every TPV of ``time``; return the .chk line of the first one changed."""
    lines = chk.read_text().splitlines()
    first = 0
    for i, line in enumerate(lines):
        if line.startswith('{"class":"TPV"') and f'"time":"{time}"' in line:
            report = json.loads(line)
            report[key] = report[key] + delta if delta is not None else value
            lines[i] = json.dumps(report, separators=(",", ":"))
            first = first or i + 1
    assert first, (chk, time)
    chk.write_text("\n".join(lines) + "\n")
    return first


# nmea-rtk.log lines 48 and 49: the GGA and the RMC of 13:28:21.50 (the only ones of that
# time); gpsd's TPV of that time, .chk line 99, is their report.
RTK_GGA_LINE, RTK_RMC_LINE = 48, 49
RTK_TIME = "2020-03-18T13:28:21.500Z"


@pytest.mark.parametrize(
    ("key", "delta", "agrees"),
    [
        ("lat", 2e-7, False),
        ("lat", -2e-7, False),
        ("lon", 2e-7, False),
        ("lat", 0.5e-7, True),  # inside the 1e-7 deg tolerance
        ("speed", 0.002, False),
        ("speed", 0.001, True),  # inside 0.0015 m/s
        ("track", 0.02, False),
        ("track", 0.005, True),  # inside 0.01 deg
    ],
)
def test_a_changed_tpv_value_fails_exactly_past_the_tolerance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], key: str, delta: float, agrees: bool
) -> None:
    log, chk = copy_log(tmp_path, "nmea-rtk.log")
    chk_line = edit_first_tpv(chk, RTK_TIME, key, delta)
    code = run_cli(log)
    stdout = capsys.readouterr().out
    if agrees:
        assert code == EXIT_OK, stdout
        return
    assert code == EXIT_DISAGREE
    [line] = [ln for ln in stdout.splitlines() if f": {key}: ours" in ln]
    sentence_line = RTK_GGA_LINE if key in ("lat", "lon") else RTK_RMC_LINE
    assert line.startswith(f"  nmea-rtk.log:{sentence_line}: {key}: ours ")
    assert f"(chk line {chk_line})" in line and chk_line == 99
    assert "disagreements 1" in stdout


def test_a_tpv_time_one_millisecond_off_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log, chk = copy_log(tmp_path, "nmea-rtk.log")
    edit_first_tpv(chk, RTK_TIME, "time", value="2020-03-18T13:28:21.501Z")
    assert run_cli(log) == EXIT_DISAGREE
    out = capsys.readouterr().out
    assert f"nmea-rtk.log:{RTK_GGA_LINE}: report: ours {RTK_TIME}, gpsd's no TPV" in out
    assert f"nmea-rtk.log:{RTK_RMC_LINE}: report: ours {RTK_TIME}, gpsd's no TPV" in out


def test_a_sentence_missing_from_gpsds_echo_is_accepted_by_us_but_dropped_by_gpsd(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log, chk = copy_log(tmp_path, "nmea-rtk.log")
    text = chk.read_text().splitlines()
    gga = next(i for i, ln in enumerate(text) if ln.startswith("$GPGGA,132821.50,"))
    chk.write_text("\n".join(text[:gga] + text[gga + 1 :]) + "\n")
    code, report = run_json(tmp_path, log)
    assert code == EXIT_DISAGREE
    assert report["gpsd"]["accepted_by_us_dropped_by_gpsd"] == 1
    [d] = [d for d in report["gpsd"]["disagreements"] if d["field"] == "drop"]
    assert d["sentence"].startswith("$GPGGA,132821.50,") and d["line"] == RTK_GGA_LINE
    capsys.readouterr()


def test_a_stale_note_entry_fails(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    note = tmp_path / "note.toml"
    note.write_text(
        KNOWN.read_text().replace("count = 40\n", "count = 41\n", 1)
    )
    code = run_cli(NMEA_CORPUS / "bundg_zeus_9.log", "--known", note)
    out = capsys.readouterr().out
    assert code == EXIT_DISAGREE
    assert "stale known difference (entry #3): explains 40, the note says 41" in out


# ---------------------------------------------------------------------------------------------
# Reading captures
# ---------------------------------------------------------------------------------------------


def test_logger_prefixed_lines_are_detected_and_their_other_lines_skipped(tmp_path: Path) -> None:
    capture = read_capture(NMEA_CORPUS / "nmea_log.txt")
    assert capture.kind == "logger" and capture.logger_lines == 5
    assert all(chunk.startswith(b"$") for _, chunk in capture.lines)
    assert capture.lines[0][0] == 3  # the file's third line holds the first sentence


def test_plain_capture_with_cr_only_lines_reports_file_line_numbers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = "$GPGGA,184353.07,1929.045,S,02410.506,E,1,04,2.6,100.00,M,-33.9,M,,0000*6D"
    path = tmp_path / "cr.nmea"
    path.write_bytes(f"noise\r{good}\r{good[:-2]}00\r".encode())
    code, report = run_json(tmp_path, path)
    assert code == EXIT_OK  # nothing to compare against
    assert report["kind"] == "plain" and report["gpsd"] is None
    assert report["framer"]["garbage_bytes"] == 5
    assert report["decoder"]["accepted"] == {"GGA": 1}
    assert report["decoder"]["rejected"] == {"bad_checksum": {"GGA": 1}}
    decoded, _ = check(path, None)
    assert [(s.line, s.accepted) for s in decoded.sentences] == [(2, True), (3, False)]
    capsys.readouterr()


def test_gpsd_header_date_is_reported_but_not_used_for_fix_times() -> None:
    """garmin48.log's header says 2005-03-11; its receiver says 2001-06-06 (and gpsd agrees)."""
    decoded, _ = check(NMEA_CORPUS / "garmin48.log", None)
    assert decoded.capture.kind == "gpsd-log" and decoded.capture.date_header == "2005-03-11"
    times = {x.receiver_time.date().isoformat() for s in decoded.sentences for x in s.samples
             if getattr(x, "receiver_time", None) is not None}
    assert times == {"2001-06-06"}


def test_default_check_file_is_log_dot_chk(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log, chk = copy_log(tmp_path, "triton400.log")
    _, with_default = run_json(tmp_path, log, "--known", KNOWN)
    assert with_default["gpsd"]["chk"] == str(chk)
    chk.unlink()
    _, without = run_json(tmp_path, log)
    assert without["gpsd"] is None
    capsys.readouterr()


# ---------------------------------------------------------------------------------------------
# Bad input: exit 2, one line on stderr naming the file, no traceback
# ---------------------------------------------------------------------------------------------


def one_error_line(capsys: pytest.CaptureFixture[str], must_name: str | Path) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert str(must_name) in err
    return err


def test_missing_log_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.log"
    assert run_cli(missing) == EXIT_BAD_INPUT
    one_error_line(capsys, missing)


def test_a_directory_as_log_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run_cli(tmp_path) == EXIT_BAD_INPUT
    one_error_line(capsys, tmp_path)


def test_missing_explicit_chk_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "a.nmea"
    log.write_text("$GPHDT,1.0,T*00\n")
    missing = tmp_path / "a.chk"
    assert run_cli(log, "--chk", missing) == EXIT_BAD_INPUT
    one_error_line(capsys, missing)


def test_malformed_chk_names_the_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "a.nmea"
    log.write_text("$GPHDT,1.0,T*00\n")
    chk = tmp_path / "a.nmea.chk"
    chk.write_text('$GPHDT,1.0,T*00\n{"class":"TPV",\n')
    assert run_cli(log) == EXIT_BAD_INPUT
    err = one_error_line(capsys, f"{chk}:2")
    assert "JSON" in err
    with pytest.raises(InputError):
        read_gpsd_check(chk)


@pytest.mark.parametrize(
    ("note", "complaint"),
    [
        ("[[difference]\n", "not valid TOML"),
        ('[[difference]]\nfields = ["lat"]\n', "'reason'"),
        ('[[difference]]\nfields = ["latitude"]\nreason = "x"\n', "'fields'"),
        ('[[difference]]\nfields = ["lat"]\nsentence = "("\nreason = "x"\n', "'sentence' is not a valid"),
        ('[[difference]]\nfields = ["accept"]\nours = "nope"\nreason = "x"\n', "'ours'"),
        ('[[difference]]\nfields = ["lat"]\ncount = -1\nreason = "x"\n', "'count'"),
        ('[[difference]]\nfields = ["lat"]\nreason = "x"\ntypo = 1\n', "unknown key"),
    ],
)
def test_bad_known_note_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], note: str, complaint: str
) -> None:
    path = tmp_path / "note.toml"
    path.write_text(note)
    assert run_cli(NMEA_CORPUS / "triton400.log", "--known", path) == EXIT_BAD_INPUT
    assert complaint in one_error_line(capsys, path)


def test_unwritable_json_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "no" / "such" / "dir" / "out.json"
    assert run_cli(NMEA_CORPUS / "triton400.log", "--json", target) == EXIT_BAD_INPUT
    one_error_line(capsys, target)


def test_parser_takes_log_chk_known_and_json() -> None:
    args = parser().parse_args(["x.log", "--chk", "y.chk", "--known", "k.toml", "--json", "o.json"])
    assert (args.log, args.chk, args.known, args.json) == (
        Path("x.log"), Path("y.chk"), Path("k.toml"), Path("o.json")
    )
    defaults = parser().parse_args(["x.log"])
    assert defaults.chk is None and defaults.known is None and defaults.json is None


def test_the_report_counts_every_reject_once_by_reason_and_type() -> None:
    decoded, _ = check(NMEA_CORPUS / "gp-320fw-2019-04-07-coldboot.log", None)
    rejected = [s for s in decoded.sentences if not s.accepted]
    assert len(rejected) == decoded.decoder.counters.total_rejected
    assert all(s.reason is not None and s.samples == () for s in rejected)
    assert all(re.fullmatch(r"[a-z_]+", s.reason or "") for s in rejected)


# ---------------------------------------------------------------------------------------------
# Input that is not an NMEA capture, bytes that are not text, a check file of another capture
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("content", [
    b"\x89MCAP0\r\n" + bytes(range(256)) * 4 + b"\n$GPGGA,1\n",  # a field log (MCAP magic), whatever follows
    b"\xa3\x95\x80\x80" + bytes(200),  # an ArduPilot DataFlash log
    b"hello\nthis is a README\n\n",  # text, not one line like NMEA
], ids=["mcap", "dataflash", "text"])
def test_a_file_that_is_not_an_nmea_capture_is_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes
) -> None:
    log = tmp_path / "s3.mcap"
    log.write_bytes(content)
    assert run_cli(log) == EXIT_BAD_INPUT
    assert "not an NMEA capture" in one_error_line(capsys, log)


def test_sentence_types_of_binary_garbage_are_printed_escaped_and_short(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "binary.log"
    log.write_bytes(b"$GPHDT,1.0,T*00\n" + b"$%\x0e\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\x00\n"
                    + b"$\x04\x00:\x07\x00,1\n")
    code, report = run_json(tmp_path, log)
    out = capsys.readouterr().out
    types = [t for by_type in report["decoder"]["rejected"].values() for t in by_type]
    assert len(types) >= 2
    for t in types:
        assert t.isprintable() and t.isascii() and len(t) <= 4 * 12, t
    assert "\\x00" in out and "\x00" not in out and all(c.isprintable() or c == "\n" for c in out)


def test_a_check_file_of_another_capture_is_said_in_one_warning_and_named_as_it_is(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A capture of 2024 against nmea-rtk's gpsd output: no fix time in common, and the check file's
    name is not the capture's; its lines are named by the check file's own name."""
    log = tmp_path / "base.nmea"
    log.write_text("$GPRMC,120000.00,A,4221.600000,N,07101.800000,W,5.00,45.0,150624,,,A*43\n"
                   "$GPGGA,120000.00,4221.600000,N,07101.800000,W,1,10,0.9,12.0,M,-33.0,M,,*67\n")
    chk = NMEA_CORPUS / "nmea-rtk.log.chk"
    assert run_cli(log, "--chk", chk) == EXIT_DISAGREE
    captured = capsys.readouterr()
    warnings = [ln for ln in captured.err.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and str(chk) in warnings[0] and "no fix time in common" in warnings[0]
    assert "base.nmea.chk" not in captured.out and "nmea-rtk.log.chk:" in captured.out


def test_the_check_file_of_the_capture_gives_no_warning(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log, chk = copy_log(tmp_path, "nmea-rtk.log")
    assert run_cli(log, "--chk", chk) in (EXIT_OK, EXIT_DISAGREE)
    assert "warning" not in capsys.readouterr().err


def test_a_gpsd_delay_cookie_is_taken_out_of_the_receivers_bytes(tmp_path: Path) -> None:
    """gpsd's ``# Delay-Cookie: | 0.01`` (gps/fake.py): gpsfake splits the log's body at ``|`` and
    writes the pieces, the cookie itself never reaching gpsd; so the decoder never sees it either."""
    gga = "$GPGGA,193221.00,2037.72792,N,08704.08478,W,1,04,1.7,-30.40,M,-13.9,M,,*7D"
    assert nmea_checksum_ok_here(gga)
    log = tmp_path / "torture.log"
    log.write_text(f"# Name: test\n# Delay-Cookie: | 0.01\n{gga[:7]}|{gga[7:12]}|{gga[12:30]}|{gga[30:]}\n")
    decoded = decode_capture(read_capture(log))
    assert [(s.text, s.accepted) for s in decoded.sentences] == [(gga, True)]
    plain = tmp_path / "plain.log"
    plain.write_text(f"# Name: test\n{gga[:7]}|{gga[7:]}\n")  # no cookie declared: the bar stays
    assert not decode_capture(read_capture(plain)).sentences[0].accepted


def nmea_checksum_ok_here(line: str) -> bool:
    body, _, hh = line.lstrip("$").partition("*")
    x = 0
    for ch in body.encode("ascii"):
        x ^= ch
    return f"{x:02X}" == hh


def test_bytes_without_a_line_end_come_in_bounded_pieces(tmp_path):
    """16 MB of NUL bytes as one line took quadratic time; now pieces of MAX_LINE_BYTES, every byte kept."""
    from hil.record.check_nmea import MAX_LINE_BYTES, physical_lines

    data = b"$GPGGA,1\r\n" + bytes(3 * MAX_LINE_BYTES + 5) + b"\r\n$GPRMC,2\n"
    p = tmp_path / "zeros.log"
    p.write_bytes(data)
    lines = list(physical_lines(p))
    assert b"".join(lines) == data
    assert lines[0] == b"$GPGGA,1\r\n" and lines[-1] == b"$GPRMC,2\n"
    assert all(len(line) <= MAX_LINE_BYTES + 64 * 1024 for line in lines)


@pytest.mark.parametrize("kind", ["fifo", "loop", "folder"])
def test_a_capture_path_that_is_no_file_is_one_line(tmp_path, capsys, kind):
    import os

    from hil.record.check_nmea import run

    p = tmp_path / "x.log"
    if kind == "fifo":
        os.mkfifo(p)
    elif kind == "loop":
        p.symlink_to(p.name)
    else:
        p.mkdir()
    assert run(argparse.Namespace(log=p, chk=None, known=None, json=None)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"hil check-nmea: {p}: ")
