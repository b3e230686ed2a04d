"""Tests of drivers/log_sources.py: DataFlash GPS/IMU and CAN logs as sources.

Reference data (tests/data/corpus, see tests/data/corpus/SOURCES.md):

* ``mavlink/test.BIN`` -- pymavlink's ArduPlane DataFlash test log (ArduPilot/pymavlink
  tests/test.BIN, LGPL-3.0), and ``test.BIN.py3.dumped``, pymavlink's expected decoding of it
  (mavlogdump's text: ``<local time>.<hundredths>: <TYPE> {Field : value, ...}``).  The GPS
  and IMU values read here are compared with that text field by field.  The dump's clock is
  local time of the machine that made it (UTC+11, AEDT: the log is from Canberra) and was
  made by a pymavlink that took GPS-UTC as 15 s (the current DFReader takes 18 s, the offset
  in force since 2017-01-01): 11 h 3 s between the dump's clock and UTC.
* ``can/*`` -- python-can's reader test files (hardbyte/python-can test/data, LGPL-3.0) and
  SavvyCAN's candump example (collin80/SavvyCAN examples/candump.log, MIT).  Frame counts are
  compared with python-can's format-specific readers and, where the format is plain text,
  with counts taken from the text itself.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta
from pathlib import Path

import can
import pytest
import utm

from drivers.can_codec import ActuatorBusCodec, EncoderCounts
from common.geo import UtmProjection
from drivers.log_sources import CanLogFrames, DataFlashLog, EncoderLog, LogSourceError, can_log_frames
from common.signals import GpsFix, GpsVelocity, GyroSample

CORPUS = Path(__file__).resolve().parent / "data" / "corpus"
BIN = CORPUS / "mavlink" / "test.BIN"
DUMPED = CORPUS / "mavlink" / "test.BIN.py3.dumped"
CAN_DIR = CORPUS / "can"
CAN_FILES = sorted(CAN_DIR.glob("*"))

_DUMP_LINE = re.compile(r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d)\.(\d\d): (\w+) \{(.*)\}$")


def dumped(types: set[str]) -> list[tuple[str, datetime, dict[str, str]]]:
    """(type, dump clock, fields) of the dumped lines of these types, in order."""
    out = []
    for line in DUMPED.read_text(encoding="utf-8").splitlines():
        m = _DUMP_LINE.match(line)
        assert m is not None, line
        stamp, hundredths, name, body = m.groups()
        if name in types:
            fields = dict(item.split(" : ", 1) for item in body.split(", "))
            clock = datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S") + timedelta(milliseconds=10 * int(hundredths))
            out.append((name, clock, fields))
    return out


@pytest.fixture(scope="module")
def bin_samples() -> list[GpsFix | GpsVelocity | GyroSample]:
    return list(DataFlashLog(BIN))


# ------------------------------------------------------------------------------------------
# DataFlash: GPS against pymavlink's dump
# ------------------------------------------------------------------------------------------


def test_gps_fixes_match_the_dump_count_time_and_position(bin_samples):
    fixes = [s for s in bin_samples if isinstance(s, GpsFix)]
    ref = dumped({"GPS"})
    assert len(ref) == 5
    assert len(fixes) == len(ref)
    for fix, (_, _, f) in zip(fixes, ref):
        assert round(fix.t * 1e6) == int(f["TimeUS"])
        # Lat/Lng are int32 1e-7 deg in the log: the stored integers agree exactly
        assert round(fix.latitude_deg * 1e7) == round(float(f["Lat"]) * 1e7)
        assert round(fix.longitude_deg * 1e7) == round(float(f["Lng"]) * 1e7)
        assert fix.latitude_deg == pytest.approx(float(f["Lat"]), abs=1e-12)
        assert fix.longitude_deg == pytest.approx(float(f["Lng"]), abs=1e-12)
        assert fix.altitude_m == pytest.approx(float(f["Alt"]), abs=1e-9)
        assert fix.satellites == int(f["NSats"])
        assert fix.hdop == pytest.approx(float(f["HDop"]), abs=1e-12)
        assert f["Status"] == "3" and fix.fix_quality == 1  # ArduPilot 3D fix = GGA quality 1 (GPS fix)


def test_gps_receiver_time_is_gps_week_and_ms_less_18_leap_seconds(bin_samples):
    fixes = [s for s in bin_samples if isinstance(s, GpsFix)]
    ref = dumped({"GPS"})
    gps_epoch = datetime(1980, 1, 6, tzinfo=UTC)
    for fix, (_, _, f) in zip(fixes, ref):
        expected = gps_epoch + timedelta(weeks=int(f["GWk"]), milliseconds=int(f["GMS"])) - timedelta(seconds=18)
        assert fix.receiver_time == expected
    # The dump's clock starts at the first fix's GPS time: its UTC + 11 h (AEDT) + 3 s (15 vs 18 leap s)
    _, first_clock, _ = ref[0]
    assert fixes[0].receiver_time.replace(tzinfo=None) + timedelta(hours=11, seconds=3) == first_clock
    assert fixes[0].receiver_time == datetime(2017, 10, 29, 1, 47, 10, tzinfo=UTC)


def test_gps_utm_in_the_zone_of_the_first_fix(bin_samples):
    fixes = [s for s in bin_samples if isinstance(s, GpsFix)]
    log = DataFlashLog(BIN)
    list(log)
    assert log.projection == UtmProjection(55, False)  # 149.17 E -> zone 55, southern hemisphere
    for fix in fixes:
        e, n, zone, letter = utm.from_latlon(fix.latitude_deg, fix.longitude_deg)
        assert (zone, letter < "N") == (55, True)
        assert (fix.x, fix.y) == (pytest.approx(e, abs=1e-6), pytest.approx(n, abs=1e-6))


def test_gps_velocity_is_speed_and_course_of_each_fix(bin_samples):
    vels = [s for s in bin_samples if isinstance(s, GpsVelocity)]
    ref = dumped({"GPS"})
    assert len(vels) == len(ref)
    for v, (_, _, f) in zip(vels, ref):
        assert v.speed_mps == float(f["Spd"])
        assert v.course_compass_deg == float(f["GCrs"])
        assert round(v.t * 1e6) == int(f["TimeUS"])


def test_given_projection_is_used():
    proj = UtmProjection(56, False)
    fix = next(s for s in DataFlashLog(BIN, proj) if isinstance(s, GpsFix))
    assert (fix.x, fix.y) == pytest.approx(proj.to_xy(fix.latitude_deg, fix.longitude_deg))


# ------------------------------------------------------------------------------------------
# DataFlash: IMU gyro z against the dump
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("instance,name", [(0, "IMU"), (1, "IMU2")])
def test_gyro_is_minus_gyrz_rad_s_frd_to_enu_with_timeus(instance, name):
    gyro = [s for s in DataFlashLog(BIN, imu_instance=instance) if isinstance(s, GyroSample)]
    ref = dumped({name})
    assert len(ref) == 45
    assert len(gyro) == len(ref)
    for s, (_, _, f) in zip(gyro, ref):
        assert s.yaw_rate == -float(f["GyrZ"])  # float32 in the log; repr round-trips exactly
        assert round(s.t * 1e6) == int(f["TimeUS"])
        assert s.device_time_s == s.t


def test_samples_come_in_the_order_of_the_log(bin_samples):
    ours = ["GPS" if isinstance(s, GpsFix) else "IMU" for s in bin_samples if not isinstance(s, GpsVelocity)]
    assert ours == [name for name, _, _ in dumped({"GPS", "IMU"})]
    assert [s.t for s in bin_samples] == sorted(s.t for s in bin_samples)


def test_counts_and_no_rejects_on_the_corpus_log():
    log = DataFlashLog(BIN)
    list(log)
    assert log.counts == {"gps_fix": 5, "gps_velocity": 5, "gyro": 45}
    assert log.rejected == {}
    list(log)  # iterating again starts over
    assert log.counts["gyro"] == 45


def test_truncated_log_gives_a_prefix_of_the_samples(tmp_path, bin_samples):
    short = tmp_path / "short.BIN"
    short.write_bytes(BIN.read_bytes()[:30000])
    got = list(DataFlashLog(short))
    assert 0 < len(got) < len(bin_samples)
    assert got == bin_samples[: len(got)]


# ------------------------------------------------------------------------------------------
# DataFlash: bad files
# ------------------------------------------------------------------------------------------


def _one_line_naming(exc: LogSourceError, path: Path) -> None:
    text = str(exc)
    assert text.startswith(str(path) + ": ")
    assert "\n" not in text


def test_missing_file_is_a_one_line_error_naming_it(tmp_path):
    p = tmp_path / "nope.BIN"
    with pytest.raises(LogSourceError, match="file not found") as e:
        DataFlashLog(p)
    _one_line_naming(e.value, p)


def test_directory_empty_file_and_other_format_are_refused(tmp_path):
    empty = tmp_path / "empty.BIN"
    empty.write_bytes(b"")
    text = tmp_path / "text.BIN"
    text.write_text("2017-10-29 12:47:13.71: FMT {Type : 128}\n")
    for p, what in ((tmp_path, "is a directory, not a log"), (empty, "empty file"), (text, "not an ArduPilot DataFlash log")):
        with pytest.raises(LogSourceError, match=what) as e:
            DataFlashLog(p)
        _one_line_naming(e.value, p)


def test_dataflash_header_followed_by_garbage_is_refused(tmp_path, capsys):
    p = tmp_path / "garbage.BIN"
    p.write_bytes(bytes([0xA3, 0x95, 0x80]) + bytes(range(256)) * 12)
    with pytest.raises(LogSourceError, match="not a readable DataFlash log") as e:
        list(DataFlashLog(p))
    _one_line_naming(e.value, p)
    assert capsys.readouterr().out == ""  # pymavlink's complaints do not reach stdout


def test_a_corrupted_stretch_is_counted_silently_and_the_samples_around_it_kept(tmp_path, capfd, bin_samples):
    """Bytes overwritten in the middle of the log: pymavlink resynchronises (its indexer, in C,
    prints a line per bad byte on the process's own output); nothing reaches stdout or stderr,
    what it skipped is counted, and the samples before and after the stretch are read."""
    data = bytearray(BIN.read_bytes())
    data[20_000:20_200] = b"\xff" * 200
    p = tmp_path / "corrupt.BIN"
    p.write_bytes(bytes(data))
    log = DataFlashLog(p)
    got = list(log)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert log.corrupt["bad_header_bytes"] >= 190
    assert len(bin_samples) - 5 <= len(got) and all(g in bin_samples for g in got)
    assert got[0] == bin_samples[0] and got[-1] == bin_samples[-1]
    clean = DataFlashLog(BIN)
    list(clean)
    assert clean.corrupt == {}


def test_unreadable_file_is_refused(tmp_path, monkeypatch):
    p = tmp_path / "locked.BIN"
    p.write_bytes(b"\xa3\x95\x80")
    def denied(*args, **kwargs):  # as for a 0600 file of another user (the tests may run as root)
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr("common.user_input.os.open", denied)
    with pytest.raises(LogSourceError, match=r"cannot read \(Permission denied\)") as e:
        DataFlashLog(p)
    _one_line_naming(e.value, p)


def test_dumped_text_is_not_a_dataflash_log():
    with pytest.raises(LogSourceError, match="not an ArduPilot DataFlash log"):
        DataFlashLog(DUMPED)


# ------------------------------------------------------------------------------------------
# CAN logs: every corpus file opens; counts as python-can's readers give them
# ------------------------------------------------------------------------------------------

READERS = {".asc": can.ASCReader, ".blf": can.BLFReader, ".log": can.CanutilsLogReader, ".trc": can.TRCReader}


def reader_frames(path: Path) -> list[can.Message]:
    with READERS[path.suffix](path) as r:
        return list(r)


@pytest.mark.parametrize("path", CAN_FILES, ids=[p.name for p in CAN_FILES])
def test_every_corpus_can_log_gives_the_frames_of_its_python_can_reader(path):
    ours = list(can_log_frames(path))
    ref = reader_frames(path)
    assert len(ours) == len(ref) > 0
    assert sum(m.is_error_frame for _, m in ours) == sum(m.is_error_frame for m in ref)
    for (t, m), r in zip(ours, ref):
        assert t == r.timestamp
        assert m.equals(r)


def _text_counts(path: Path) -> tuple[int | None, int | None]:
    """(frames, error frames) counted from a text log's own lines, where the format is simple."""
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    if path.suffix == ".log":  # candump -l: "(time) iface ID#data", one frame a line
        frames = [ln for ln in lines if re.match(r"^\(\d+\.\d+\) \S+ [0-9A-Fa-f]+#", ln)]
        errors = [ln for ln in frames if int(ln.split()[2].split("#")[0], 16) & 0x20000000]  # CAN_ERR_FLAG
        return len(frames), len(errors)
    if path.suffix == ".trc":  # PEAK: V1.1 "N) offset Rx|Tx ...", V2.x "N offset DT|RR|FD|FB|FE|BI|RE|ET ..."
        v1 = [ln for ln in lines if re.match(r"^\s*\d+\)\s+[\d.]+\s+(Rx|Tx)\s", ln)]
        v2 = [ln for ln in lines if re.match(r"^\s*\d+\s+[\d.]+\s+(DT|RR|FD|FB|FE|BI|RE|ET)\s", ln)]
        return len(v1) + len(v2), sum(1 for ln in v2 if re.match(r"^\s*\d+\s+[\d.]+\s+ET\s", ln))
    if path.suffix == ".asc":  # Vector: one "ErrorFrame" event a line
        return None, sum("ErrorFrame" in ln for ln in lines)
    return None, None


@pytest.mark.parametrize("path", CAN_FILES, ids=[p.name for p in CAN_FILES])
def test_corpus_can_log_counts_agree_with_the_files_own_text(path):
    frames, errors = _text_counts(path)
    ours = [m for _, m in can_log_frames(path)]
    if frames is not None:
        assert len(ours) == frames
    if errors is not None:
        assert sum(m.is_error_frame for m in ours) == errors


@pytest.mark.parametrize("path", CAN_FILES, ids=[p.name for p in CAN_FILES])
def test_encoder_log_counts_every_corpus_frame_once(path):
    log = EncoderLog(path)
    decoded = list(log)
    frames = [m for _, m in can_log_frames(path)]
    encoder_id = [m for m in frames if m.arbitration_id == 0x101 and not m.is_extended_id and not m.is_error_frame]
    assert log.frames == len(frames)
    assert log.error_frames == sum(m.is_error_frame for m in frames)
    assert log.other_frames == len(frames) - log.error_frames - len(encoder_id)
    assert log.encoder_frames == len(decoded) <= len(encoder_id)
    assert log.encoder_frames + sum(log.rejected.values()) == len(encoder_id) + log.error_frames


# ------------------------------------------------------------------------------------------
# CAN logs: encoder frames written by python-can's writers come back through the codec
# ------------------------------------------------------------------------------------------


def _recording(codec: ActuatorBusCodec, t0: float) -> tuple[list[can.Message], list[tuple[float, EncoderCounts]]]:
    counts = [EncoderCounts(((1 << 24) - 4 + 3 * k) % (1 << 24), 5000 - 7 * k, (250 + k) % 256) for k in range(10)]
    frames: list[can.Message] = []
    expected = []
    for k, c in enumerate(counts):
        t = t0 + 0.01 * k
        frames.append(codec.encode_encoder_counts(c, timestamp=t))
        expected.append((t, c))
        frames.append(can.Message(timestamp=t + 0.001, arbitration_id=0x18EBFF00, data=bytes(8), is_extended_id=True))
    frames += [
        can.Message(timestamp=t0 + 1.0, arbitration_id=0x101, data=bytes(6), is_extended_id=False),  # short
        can.Message(timestamp=t0 + 1.1, arbitration_id=0x101, is_remote_frame=True, dlc=7, is_extended_id=False),
        can.Message(timestamp=t0 + 1.2, arbitration_id=0x101, data=bytes(7), is_extended_id=True),  # other (extended)
        can.Message(timestamp=t0 + 1.3, arbitration_id=0x201, data=bytes(6), is_extended_id=False),  # other
        can.Message(timestamp=t0 + 1.4, is_error_frame=True, arbitration_id=0, dlc=0),
    ]
    return frames, expected


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_encoder_frames_recorded_by_python_can_writers_decode_with_their_times(tmp_path, suffix):
    codec = ActuatorBusCodec()
    t0 = 1_700_000_000.0
    frames, expected = _recording(codec, t0)
    path = tmp_path / f"rec{suffix}"
    with can.Logger(path) as logger:
        for m in frames:
            logger.on_message_received(m)
    log = EncoderLog(path, codec)
    got = list(log)
    assert [c for _, c in got] == [c for _, c in expected]
    base = got[0][0] - (expected[0][0] - t0)  # ASC stores times relative to the first frame
    assert [t - base for t, _ in got] == pytest.approx([t - t0 for t, _ in expected], abs=1e-5)
    assert log.encoder_frames == 10
    assert log.other_frames == 12
    assert log.error_frames == 1
    assert log.rejected == {"short_frame": 1, "remote_frame": 1, "error_frame": 1}
    assert log.frames == len(frames)


# ------------------------------------------------------------------------------------------
# CAN logs: bad files
# ------------------------------------------------------------------------------------------


def test_can_log_missing_unknown_format_and_directory_are_one_line_errors(tmp_path):
    unknown = tmp_path / "x.unknown"
    unknown.write_text("hello\n")
    cases = [(tmp_path / "nope.asc", "file not found"), (unknown, "not a CAN log format"), (tmp_path, "is a directory, not a log")]
    for p, what in cases:
        with pytest.raises(LogSourceError, match=what) as e:
            list(can_log_frames(p))
        _one_line_naming(e.value, p)
    with pytest.raises(LogSourceError, match="file not found"):
        EncoderLog(tmp_path / "nope.blf")


@pytest.mark.parametrize(
    "name,content",
    [
        ("garbage.blf", bytes(range(256)) * 8),
        ("empty.blf", b""),
        ("badlines.log", b"(1.000000) vcan0 12G#ZZ\n(2.000000) vcan0\n"),
        ("binary.asc", bytes([0xA7, 0xFF, 0x00, 0x80]) * 100),
    ],
)
def test_corrupt_can_logs_raise_log_source_error_naming_the_file(tmp_path, name, content):
    p = tmp_path / name
    p.write_bytes(content)
    with pytest.raises(LogSourceError, match="corrupt CAN log") as e:
        list(EncoderLog(p))
    _one_line_naming(e.value, p)


def test_a_blf_cut_short_gives_the_frames_before_the_cut_and_says_where_it_stopped(tmp_path):
    """python-can's BLF reader fails on the third object of a BLF cut at 300 bytes (its own frames,
    read here, before it fails): those two are yielded, the rest is one error, one line."""
    p = tmp_path / "trunc.blf"
    p.write_bytes((CAN_DIR / "test_CanMessage.blf").read_bytes()[:300])
    before = []
    with pytest.raises(Exception):
        for m in can.LogReader(p):
            before.append(m)
    log = CanLogFrames(p)
    assert [(m.timestamp, m.arbitration_id, bytes(m.data)) for _, m in log] == [
        (m.timestamp, m.arbitration_id, bytes(m.data)) for m in before] and len(before) == 2
    assert log.stopped is not None and log.stopped.startswith("stopped at frame 3 (") and "\n" not in log.stopped
    cut = tmp_path / "cut.blf"
    cut.write_bytes((CAN_DIR / "test_CanMessage.blf").read_bytes()[:150])  # before its first frame
    with pytest.raises(LogSourceError, match="corrupt CAN log at frame 1"):
        list(can_log_frames(cut))


def test_a_blf_cut_at_an_object_boundary_says_so_from_its_headers_file_size(tmp_path):
    """python-can's BLF reader ends quietly where a cut falls between two objects; the file
    header's own size of the file tells the cut from a whole log."""
    src = tmp_path / "whole.blf"
    with can.Logger(str(src)) as writer:
        for k in range(2000):
            writer.on_message_received(can.Message(timestamp=1.0 + 0.01 * k, arbitration_id=0x123, data=[k & 0xFF]))
    whole = CanLogFrames(src)
    assert len(list(whole)) == 2000 and whole.stopped is None
    data = src.read_bytes()
    for n in range(len(data) - 1, len(data) // 2, -1):  # the longest cut python-can reads without an error
        cut = tmp_path / "cut.blf"
        cut.write_bytes(data[:n])
        try:
            expected = len(list(can.LogReader(cut)))
        except Exception:  # noqa: BLE001 - a cut inside an object
            continue
        break
    log = CanLogFrames(cut)
    assert len(list(log)) == expected
    assert log.stopped is not None and "cut short" in log.stopped
    header_only = tmp_path / "header.blf"
    header_only.write_bytes(data[:144])  # the file header alone: not one frame
    with pytest.raises(LogSourceError) as refused:
        list(CanLogFrames(header_only))
    message = str(refused.value)
    assert message.count("corrupt CAN log") == 1 and "cut short" in message, message


def test_garbled_candump_lines_are_skipped_and_counted_every_good_frame_read(tmp_path):
    p = tmp_path / "partly.log"
    p.write_text("(1.000000) vcan0 123#0102\n(2.000000) vcan0 124#03\n(3.000000) vcan0 XYZ#00\n"
                 "garbage\n\n(4.000000) vcan0\n(5.000000) vcan0 125#04\n\xff\xfe(6.0) v 1#\n(7.000000) vcan0 126#\n")
    log = CanLogFrames(p)
    assert [(t, m.arbitration_id) for t, m in log] == [(1.0, 0x123), (2.0, 0x124), (5.0, 0x125), (7.0, 0x126)]
    assert log.garbled_lines == 4 and log.stopped is None
    assert log.first_garbled == "line 3: ValueError: invalid literal for int() with base 16: 'XYZ'"


def test_a_garbled_asc_line_is_skipped_and_the_header_holds_after_it(tmp_path):
    """``base dec`` in the header: the frames after a refused line are still read in decimal (the
    reader that goes on after it is given the header lines again)."""
    p = tmp_path / "dec.asc"
    p.write_text("date Tue Nov 14 22:13:20.0 2023\nbase dec  timestamps absolute\ninternal events logged\n"
                 "Begin Triggerblock Tue Nov 14 22:13:20.0 2023\n 0.000000 Start of measurement\n"
                 " 0.010000 1  100             Rx   d 2 1 2\n"
                 " 0.020000 1  101             Rx   d 3 ZZ QQ 3\n"
                 "complete garbage\n"
                 " 0.030000 1  102             Rx   d 2 10 20\n"
                 "End TriggerBlock\n")
    log = CanLogFrames(p)
    got = [(t, m.arbitration_id, bytes(m.data)) for t, m in log]
    assert got == [(0.01, 100, bytes([1, 2])), (0.03, 102, bytes([10, 20]))]
    assert log.garbled_lines == 1 and log.first_garbled is not None and log.first_garbled.startswith("line 7: ")


def test_what_pythoncans_trc_reader_logs_is_counted_not_printed(tmp_path, capfd):
    """TRCReader logs a line it cannot split (raw bytes and all) and drops it: counted here instead."""
    corpus = Path(__file__).parent / "data" / "corpus" / "can" / "test_CanMessage_V1_1.trc"
    lines = corpus.read_bytes().splitlines(keepends=True)
    header = [ln for ln in lines if ln.startswith(b";")]
    body = [ln for ln in lines if b" Tx " in ln][:3]
    p = tmp_path / "garbled.trc"
    p.write_bytes(b"".join(header + body[:1] + [b"\x8f\xff\x01 bad\n"] + body[1:]))
    log = CanLogFrames(p)
    frames = list(log)
    assert len(frames) == 3
    assert log.garbled_lines == 1 and log.first_garbled is not None and "python-can: TRCReader" in log.first_garbled
    assert "\n" not in log.first_garbled and log.first_garbled.isascii()
    assert capfd.readouterr().err == ""
