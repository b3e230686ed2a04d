"""Tests of hil/record/imports.py: recordings from the field through the drivers and observers.

Reference data: tests/data/corpus (provenance and licences in tests/data/corpus/SOURCES.md):

* ``nmea/*.log`` -- gpsd's regression captures (ntpsec/gpsd test/daemon, BSD-2-Clause), no
  timestamps, bad checksums, ``$$`` leaders and garbage on purpose; ``nmea/data.log``
  (Knio/pynmea2 examples, MIT); ``nmea/nmea_log.txt`` -- ArduSub's logger text with a wall-clock
  prefix per line (clydemcqueen/ardusub_log_tools testing/, MIT);
* ``can/*`` -- python-can's reader test files (hardbyte/python-can test/data, LGPL-3.0) and
  SavvyCAN's candump example (collin80/SavvyCAN examples/candump.log, MIT);
* ``mavlink/test.BIN`` -- pymavlink's ArduPlane DataFlash test log, and ``test.BIN.py3.dumped``,
  pymavlink's expected decoding of it (ArduPilot/pymavlink tests/, LGPL-3.0).

The counts the imports must give are taken independently: from ``hil.record.check_nmea``'s line-by-line
decode (no tick grid, no transport), from the capture's own text (checksums computed here),
from python-can's readers, and from pymavlink's dump.  The corpus has no ``.tlog`` and no CAN
frame with the boat's ENCODER_COUNTS ID: those are written here, a tlog with pymavlink's
``mavutil.mavlink_connection(path, write=True)`` (8-byte big-endian microseconds + the raw
message, as MAVProxy writes it), an ASC with python-can's ``ASCWriter``.
"""

from __future__ import annotations

import math
import re
import struct
from collections import Counter
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import Any

import can
import pytest
import utm

from drivers.actuator_bus import MAX_FRAMES_PER_READ
from drivers.can_codec import ActuatorBusCodec, EncoderCounts
from common.signals import GpsFix
from hil.record.check_nmea import decode_capture, read_capture
from hil.core.config import REPO_ROOT, Config
from hil.sim.config import load_config
from hil.core.recording import DictRecorder
from hil.record.field_log import LogWriter
from hil.record.log_reader import read_log
from hil.record.imports import FieldImportError, detect_kind, format_summary, is_import, replay_import

CORPUS = Path(__file__).resolve().parent / "data" / "corpus"
NMEA = CORPUS / "nmea"
CAN_DIR = CORPUS / "can"
BIN = CORPUS / "mavlink" / "test.BIN"
DUMPED = CORPUS / "mavlink" / "test.BIN.py3.dumped"
NMEA_LOGS = sorted(NMEA.glob("*.log")) + [NMEA / "nmea_log.txt"]
CAN_LOGS = sorted(CAN_DIR.glob("*"))


class Recorder(DictRecorder):
    """A field log kept in memory (what ``hil.core.recording.Recorder`` asks of a log)."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, float, dict[str, Any]]] = []

    def put(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        self.messages.append((topic, t, payload))

    def topic(self, name: str) -> list[tuple[float, dict[str, Any]]]:
        return [(t, p) for topic, t, p in self.messages if topic == name]


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config()


def nmea_checksum_ok(line: str) -> bool:
    body, _, hh = line.strip().lstrip("$").partition("*")
    x = 0
    for ch in body.encode("ascii"):
        x ^= ch
    return len(hh) == 2 and f"{x:02X}" == hh.upper()


# ------------------------------------------------------------------------------------------
# Format detection
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", NMEA_LOGS + CAN_LOGS + [BIN], ids=lambda p: p.name)
def test_every_corpus_file_is_detected_as_its_format(path):
    expected = "nmea" if path.parent.name == "nmea" else "can" if path.parent.name == "can" else "dataflash"
    assert detect_kind(path) == expected
    assert is_import(path)


def test_detection_goes_by_content_when_the_extension_says_nothing(tmp_path):
    for src, name, kind in ((BIN, "flight.dat", "dataflash"), (CAN_DIR / "candump.log", "bus.txt", "can"),
                            (NMEA / "saab-r4.log", "gps.dump", "nmea")):
        dst = tmp_path / name
        dst.write_bytes(src.read_bytes())
        assert detect_kind(dst) == kind


# ------------------------------------------------------------------------------------------
# NMEA: the GPS driver on a replay transport
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", NMEA_LOGS, ids=lambda p: p.name)
def test_nmea_capture_gives_the_fixes_of_check_nmeas_line_by_line_decode(path, cfg):
    """Through the tick grid and the replay transport, every framed sentence is decided once and
    the fixes are those check-nmea decodes line by line (less those above the config's HDOP limit)."""
    s = replay_import(path, config=cfg)
    decoded = decode_capture(read_capture(path))
    fixes = [x for sen in decoded.sentences for x in sen.samples if isinstance(x, GpsFix)]
    expected = [f for f in fixes if f.hdop is None or f.hdop <= cfg.drivers.gps.max_hdop]
    gps = s["sources"]["gps"]
    assert s["kind"] == "nmea"
    assert s["fixes"] == gps["fixes"] == len(expected)
    assert gps["framer"]["sentences"] == decoded.framer.lines_out
    assert gps["framer"]["garbage_bytes"] == decoded.framer.garbage_bytes
    decided = sum(gps["accepted"].values()) + sum(gps["rejected"].values())
    assert decided == decoded.decoder.counters.total_accepted + decoded.decoder.counters.total_rejected
    if expected:
        assert s["estimates"]["smo"]["started"]
        assert s["first_fix"]["lat"] == expected[0].latitude_deg
        assert s["last_fix"]["lon"] == expected[-1].longitude_deg


def test_nmea_fix_count_agrees_with_the_captures_own_text(cfg):
    """nmea-rtk.log: one fix per GGA line whose checksum holds (computed here), quality >= 1, HDOP <= the limit."""
    path = NMEA / "nmea-rtk.log"
    n = 0
    for line in path.read_text(encoding="ascii", errors="replace").splitlines():
        if re.match(r"^\$..GGA,", line) and nmea_checksum_ok(line):
            f = line.split("*")[0].split(",")
            if f[2] and f[6] and int(f[6]) >= 1 and float(f[8]) <= cfg.drivers.gps.max_hdop:
                n += 1
    assert n > 100
    assert replay_import(path, config=cfg)["fixes"] == n


def test_deliberately_bad_lines_are_counted_by_reason_not_raised(cfg):
    """gp-320fw's own notes: 'Many sentences have missing or broken checksums'; firefly-II has bad
    checksums; st-teseo-liv4f has ``$$`` leaders (garbage before the sentence)."""
    cold = replay_import(NMEA / "gp-320fw-2019-04-07-coldboot.log", config=cfg)["sources"]["gps"]
    assert cold["rejected"]["no_checksum"] > 0 and cold["rejected"]["bad_checksum"] > 0
    assert replay_import(NMEA / "firefly-II.log", config=cfg)["sources"]["gps"]["rejected"]["bad_checksum"] > 0
    teseo = replay_import(NMEA / "st-teseo-liv4f.log", config=cfg)
    n_leaders = sum(1 for ln in (NMEA / "st-teseo-liv4f.log").read_bytes().splitlines() if ln.startswith(b"$$"))
    assert teseo["sources"]["gps"]["framer"]["garbage_bytes"] == n_leaders > 0
    assert teseo["pacing"] == "receiver"  # the $$ sentences' times are read after framing


def _tod(hhmmss: str) -> float:
    return int(hhmmss[0:2]) * 3600 + int(hhmmss[2:4]) * 60 + float(hhmmss[4:])


@pytest.mark.parametrize("name", ["ublox-zed-f9p-nmea.log", "telit-pls83-w.log", "bundg_zeus_9.log"])
def test_gpsd_log_is_paced_at_the_receivers_utc(name, cfg):
    """No timestamps in a gpsd log: the run lasts from the first to the last receiver time in it
    (the time fields of GGA, RMC, GNS and ZDA, the types the driver decodes with a time, read
    here; not GLL's: the driver does not decode it), to within one tick."""
    times = []
    for line in (NMEA / name).read_text(encoding="ascii", errors="replace").splitlines():
        if not (line[:1] == "$" and nmea_checksum_ok(line)):
            continue
        f = line.split("*")[0].split(",")
        field = f[1] if f[0][3:] in ("GGA", "RMC", "GNS", "ZDA") else ""
        if re.fullmatch(r"\d{6}(?:\.\d+)?", field):
            times.append(_tod(field))
    s = replay_import(NMEA / name, config=cfg)
    assert s["pacing"] == "receiver" and s["time_jumps"] == 0
    assert abs(s["duration_s"] - (max(times) - min(times))) <= 1.0 / cfg.loop.rate_hz + 1e-9
    assert s["ticks"] == pytest.approx(s["duration_s"] * cfg.loop.rate_hz + 1, abs=1)


def test_logger_text_is_paced_at_its_wall_clock_prefix(cfg):
    """nmea_log.txt: the logger's prefix times of the sentence lines (parsed here) give the run's length."""
    path = NMEA / "nmea_log.txt"
    stamps = [datetime.fromisoformat(line[:23]) for line in path.read_text(encoding="utf-8").splitlines()
              if " - $" in line]
    s = replay_import(path, config=cfg)
    assert s["format"] == "logger" and s["pacing"] == "prefix"
    assert abs(s["duration_s"] - (stamps[-1] - stamps[0]).total_seconds()) <= 1.0 / cfg.loop.rate_hz + 1e-9
    # The same capture at the receiver's own times: its RMC times (read here) instead
    rmc = [_tod(m[1]) for line in path.read_text(encoding="utf-8").splitlines()
           if (m := re.search(r"\$GPRMC,(\d{6}\.\d+),", line))]
    r = replay_import(path, config=cfg, nmea_pacing="receiver")
    assert abs(r["duration_s"] - (max(rmc) - min(rmc))) <= 1.0 / cfg.loop.rate_hz + 1e-9
    assert r["fixes"] == s["fixes"]


def test_rate_pacing_starts_an_epoch_where_a_position_sentence_repeats(cfg):
    """saab-r4.log paced at 2 Hz: one epoch per GGA (the first GGA of each receiver second, counted here)."""
    path = NMEA / "saab-r4.log"
    gga = [ln for ln in path.read_text(encoding="ascii", errors="replace").splitlines()
           if re.match(r"^\$..GGA,", ln) and nmea_checksum_ok(ln)]
    s = replay_import(path, config=cfg, nmea_pacing="rate", nmea_rate_hz=2.0)
    assert s["pacing"] == "rate" and s["pacing_rate_hz"] == 2.0
    assert abs(s["duration_s"] - (len(gga) - 1) / 2.0) <= 1.0 / cfg.loop.rate_hz + 1e-9


def _with_checksum(body: str) -> str:
    x = 0
    for ch in body.encode("ascii"):
        x ^= ch
    return f"${body}*{x:02X}\n"


def _gps_capture(seconds: int, extra: Callable[[int], str | None] = lambda k: None) -> str:
    """A 1 Hz GP receiver (RMC, GGA) at rest, with ``extra(k)``'s sentence after each second's."""
    out = []
    for k in range(seconds):
        hhmmss = f"12{k // 60:02d}{k % 60:02d}.00"
        out.append(_with_checksum(f"GPRMC,{hhmmss},A,4221.600000,N,07101.800000,W,0.00,45.0,150624,,,A"))
        out.append(_with_checksum(f"GPGGA,{hhmmss},4221.600000,N,07101.800000,W,1,10,0.9,12.0,M,-33.0,M,,"))
        if (line := extra(k)) is not None:
            out.append(_with_checksum(line))
    return "".join(out)


@pytest.mark.parametrize("other", [
    lambda k: f"IIZDA,09{k // 60:02d}{k % 60:02d}.00,15,06,2024,00,00",  # an instrument's clock, 3 h off
    lambda k: "PUBX,00,120000.00,4221.6,N,07101.8,W,0,NF,,,,,,,,,,0,0,0",  # a proprietary sentence's fixed time
    lambda k: f"INGGA,09{k % 60:02d}00.00,4221.600000,N,07101.800000,W,1,10,0.9,12.0,M,-33.0,M,,",
], ids=["iizda", "pubx", "ingga"])
def test_receiver_pacing_takes_its_clock_from_the_gnss_talkers_only(tmp_path, cfg, other):
    """A multiplexer's capture: the GPS's 1 Hz sentences with another clock interleaved.  The run
    lasts the GPS's 59 s as without the other sentences, and the observer ends where it does."""
    plain, mixed = tmp_path / "gps.nmea", tmp_path / "mux.nmea"
    plain.write_text(_gps_capture(60))
    mixed.write_text(_gps_capture(60, other))
    a, b = replay_import(plain, config=cfg), replay_import(mixed, config=cfg)
    assert b["pacing"] == "receiver" and b["time_jumps"] == 0 and b["time"]["time_outliers"] == 0
    assert b["duration_s"] == a["duration_s"] == pytest.approx(59.0, abs=1e-6)
    assert b["estimates"]["smo"]["final"] == a["estimates"]["smo"]["final"]


def test_a_capture_whose_only_times_are_an_instruments_zda_is_paced_by_rate(tmp_path, cfg):
    path = tmp_path / "ii.nmea"
    path.write_text("".join(_with_checksum(f"IIZDA,09{k // 60:02d}{k % 60:02d}.00,15,06,2024,00,00")
                            for k in range(10)))
    assert replay_import(path, config=cfg)["pacing"] == "rate"


def test_without_a_gnss_talker_the_clock_is_the_talker_of_the_fixes(tmp_path, cfg):
    """humminbird-M37 sends its fixes as $INGGA/$INRMC: their times pace it (and its ZDA's)."""
    s = replay_import(NMEA / "humminbird-M37.log", config=cfg)
    assert s["pacing"] == "receiver" and s["clock_talkers"] == ["IN"]


def test_a_receiver_clock_that_steps_back_is_a_discontinuity_not_a_stall(cfg):
    """humminbird-M37's clock steps back from 19:41:24 to 19:41:11 while its positions go on: the
    fixes after the step are not bunched into one tick."""
    r = Recorder()
    s = replay_import(NMEA / "humminbird-M37.log", config=cfg, out_log=r)
    assert s["time_jumps"] >= 1
    fix_ticks = [t for t, _ in r.topic("/gps/fix")]
    assert len(fix_ticks) == s["fixes"] == len(set(fix_ticks))


# ------------------------------------------------------------------------------------------
# Observers on the fixes
# ------------------------------------------------------------------------------------------


def _trace(r: Recorder, observer: str = "smo") -> list[tuple[float, dict[str, Any], dict[str, Any]]]:
    """(t, fix, estimate) at every tick with a new fix."""
    est = {t: p for t, p in r.topic(f"/estimates/{observer}")}
    return [(t, fix, est[t]) for t, fix in r.topic("/gps/fix")]


def test_observer_tracks_a_moving_boats_1_hz_fixes_and_its_doppler_speed(cfg):
    """bundg_zeus_9.log is a boat (depth sounder, wind, heading) at about 3 m/s with 1 Hz fixes.
    After the observer's start-up (it starts at rest at the first fix), its estimate at each fix is
    within the distance the boat covers between two fixes, and its speed, from positions only, follows
    the receiver's own Doppler speed (which the observer never sees)."""
    r = Recorder()
    s = replay_import(NMEA / "bundg_zeus_9.log", config=cfg, out_log=r)
    trace = [(t, f, e) for t, f, e in _trace(r) if t >= 20.0]
    assert len(trace) > 100
    for t, f, e in trace:
        assert math.hypot(e["positions"][0] - f["x"], e["positions"][1] - f["y"]) < 3.5  # ~3 m/s x 1 s
    doppler = s["estimates"]["smo"]["speed_vs_receiver"]
    assert doppler["n"] > 100 and doppler["rms_mps"] < 0.25 * 3.0  # within a quarter of the boat's speed
    assert s["estimates"]["smo"]["residual_at_last_fix_m"] < 1.0


def test_observer_with_gains_for_a_1_hz_receiver_holds_a_static_receiver_still(cfg, tmp_path):
    """nmea_log.txt is a receiver at rest (its RMC speeds are 0.0-0.1 kn) with 1 Hz GGA fixes.  With the
    xy boundary layer widened to phi = 2 m the observer's linear gains, applied once per fix over
    max_update_gap_s, are stable at a 1 s fix interval (Jury: 4 - 2 K1/phi g - T K4/phi g > 0 with
    g = 0.5 s, T = 1 s); the estimate stays on the fixes and its speed near 0."""
    cfg_file = tmp_path / "gps_1hz.toml"
    cfg_file.write_text(f'base = "{REPO_ROOT / "configs" / "default.toml"}"\n[observers.smo.xy]\nphi = 2.0\n')
    c = load_config(cfg_file)
    xy = c.observers.smo.xy
    g, T = c.observers.smo.max_update_gap_s, 1.0
    assert 4 - 2 * xy.k_position / xy.phi * g - T * xy.k_rate / xy.phi * g > 0
    r = Recorder()
    s = replay_import(NMEA / "nmea_log.txt", config=c, out_log=r)
    for t, f, e in _trace(r):
        assert math.hypot(e["positions"][0] - f["x"], e["positions"][1] - f["y"]) < 0.3
        assert math.hypot(e["rates"][0], e["rates"][1]) < 0.2
    assert s["estimates"]["smo"]["speed_vs_receiver"]["max_mps"] < 0.2


def test_table_4_3_observer_runs_alongside_when_the_config_asks(tmp_path):
    cfg_file = tmp_path / "both.toml"
    cfg_file.write_text(f'base = "{REPO_ROOT / "configs" / "default.toml"}"\n[observers]\ntable_4_3_alongside = true\n')
    r = Recorder()
    s = replay_import(NMEA / "ublox-zed-f9p-nmea.log", config=load_config(cfg_file), out_log=r)
    assert set(s["estimates"]) == {"smo", "sto", "smo_table_4_3"}  # the SMO and the STO always run
    assert len(r.topic("/estimates/smo_table_4_3")) == len(r.topic("/estimates/smo"))


# ------------------------------------------------------------------------------------------
# CAN: the encoder driver on a replay bus
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", CAN_LOGS, ids=lambda p: p.name)
def test_can_log_frames_all_reach_the_encoder_driver(path, cfg):
    """Every frame python-can's reader gives (read here) is handed to the encoder driver once and
    counted: none has the encoder's standard ID 257, error frames are rejected as such."""
    frames = list(can.LogReader(path))
    s = replay_import(path, config=cfg)
    enc = s["sources"]["encoders"]
    codec = ActuatorBusCodec(REPO_ROOT / "configs" / cfg.drivers.dbc)
    assert s["kind"] == "can"
    assert s["input"]["frames"] == enc["frames_read"] == len(frames)
    assert not any(m.arbitration_id == codec.encoder_id and not m.is_extended_id for m in frames)
    assert enc["encoder_samples"] == 0
    errors = sum(1 for m in frames if m.is_error_frame)
    assert enc["rejected"].get("error_frame", 0) == errors
    assert enc["other_frames"] + errors == len(frames)
    # the run lasts the log's span, plus the ticks a read of at most MAX_FRAMES_PER_READ frames needs
    # for the frames logged at the last time (candump.log: whole seconds, ~1600 frames each)
    span = frames[-1].timestamp - frames[0].timestamp
    last_bunch = sum(1 for m in frames if m.timestamp == frames[-1].timestamp)
    extra_ticks = math.ceil(last_bunch / MAX_FRAMES_PER_READ)
    assert span - 1e-6 <= s["duration_s"] <= span + extra_ticks / cfg.loop.rate_hz + 1e-6
    assert s["estimates"]["smo"] == {"started": False}


def test_a_can_log_with_garbled_lines_imports_every_good_frame_and_counts_the_rest(tmp_path, cfg):
    times = [1_700_000_000.0 + 0.01 * k for k in range(1000)]
    path = tmp_path / "garbled.log"
    write_candump(path, times)
    lines = path.read_text().splitlines(keepends=True)
    for k in (100, 200, 300):
        lines.insert(k, ["(17000xx.00) can0 101#ZZZZ\n", "garbage line here\n", "(1700000004.000000) can0\n"][k // 100 - 1])
    path.write_text("".join(lines))
    writer = LogWriter(tmp_path / "garbled.mcap")
    s = replay_import(path, config=cfg, out_log=writer)
    assert writer.close().ok
    assert s["input"]["frames"] == s["sources"]["encoders"]["frames_read"] == 1000
    assert s["input"]["garbled_lines"] == 3 and s["input"]["first_garbled"].startswith("line 101: ValueError")
    assert s["input"]["stopped"] is None
    assert "3 garbled lines skipped (the first at line 101: " in format_summary(s)
    frames = [m for m in read_log(tmp_path / "garbled.mcap", strict=True) if m.topic == "/raw/can"]
    assert len(frames) == 1000


def test_encoder_frames_in_an_asc_log_give_the_angles_of_their_counts(tmp_path, cfg):
    """ENCODER_COUNTS at 100 Hz written with python-can's ASCWriter (one frame lost on purpose, one
    short frame): samples, lost frames and the final angles follow from the counts written."""
    codec = ActuatorBusCodec(REPO_ROOT / "configs" / cfg.drivers.dbc)
    path = tmp_path / "encoders.asc"
    written = 0
    with can.ASCWriter(path) as w:
        for k in range(200):
            if k == 120:
                continue  # lost: the sequence shows the gap
            msg = codec.encode_encoder_counts(EncoderCounts(1000 + 3 * k, 5000 - 2 * k, k % 256), timestamp=k * 0.01)
            w.on_message_received(msg)
            written += 1
        w.on_message_received(can.Message(arbitration_id=codec.encoder_id, data=b"\x01\x02", is_extended_id=False,
                                          timestamp=2.5))
    r = Recorder()
    s = replay_import(path, config=cfg, out_log=r)
    enc = s["sources"]["encoders"]
    deg = cfg.drivers.encoders.throttle_deg_per_pulse
    assert enc["encoder_samples"] == written
    assert enc["rejected"]["lost_frames"] == 1
    assert enc["rejected"]["short_frame"] == 1
    assert enc["final"]["throttle_deg"] == pytest.approx(3 * 199 * deg, abs=1e-3)
    assert enc["final"]["steering_deg"] == pytest.approx(-2 * 199 * deg, abs=1e-3)
    assert len(r.topic("/raw/can")) == written + 1


# ------------------------------------------------------------------------------------------
# DataFlash
# ------------------------------------------------------------------------------------------

_DUMP_LINE = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d\.\d\d: (\w+) \{(.*)\}$")


def _dumped(types: set[str]) -> list[tuple[str, dict[str, str]]]:
    out = []
    for line in DUMPED.read_text(encoding="utf-8").splitlines():
        m = _DUMP_LINE.match(line)
        if m and m[1] in types:
            out.append((m[1], dict(item.split(" : ", 1) for item in m[2].split(", "))))
    return out


def test_dataflash_gps_and_imu_reach_the_heading_reference_and_observers(cfg):
    """test.BIN: the fixes are its GPS records with a fix (Status >= 2 in pymavlink's dump), the gyro
    samples its IMU (instance 0) records; psi is measured; the observer sits on the fixes."""
    gps = [f for _, f in _dumped({"GPS"}) if int(f["Status"]) >= 2]
    imu = _dumped({"IMU"})
    r = Recorder()
    s = replay_import(BIN, config=cfg, out_log=r)
    assert s["kind"] == "dataflash"
    assert s["fixes"] == s["sources"]["gps"]["fixes"] == len(gps)
    assert s["sources"]["gyro"]["samples"] == len(imu)
    times = [int(f["TimeUS"]) * 1e-6 for _, f in _dumped({"GPS", "IMU", "IMU2"})]
    assert abs(s["duration_s"] - (max(times) - min(times))) <= 1.0 / cfg.loop.rate_hz + 1e-9
    assert s["heading"]["measured"]
    lat, lon = float(gps[-1]["Lat"]), float(gps[-1]["Lng"])
    assert s["last_fix"]["lat"] == pytest.approx(lat, abs=1e-7) and s["last_fix"]["lon"] == pytest.approx(lon, abs=1e-7)
    for _, f, e in _trace(r):
        assert math.hypot(e["positions"][0] - f["x"], e["positions"][1] - f["y"]) < 0.5
    assert s["projection"] == "55S"  # Canberra


def test_a_corrupted_dataflash_log_imports_silently_and_counts_what_was_skipped(tmp_path, cfg, capfd):
    data = bytearray(BIN.read_bytes())
    data[20_000:20_200] = b"\xff" * 200
    p = tmp_path / "corrupt.bin"
    p.write_bytes(bytes(data))
    s = replay_import(p, config=cfg)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    assert s["input"]["corrupt"]["bad_header_bytes"] >= 190
    assert "corrupt stretches skipped by the reader: bad_header_bytes" in format_summary(s)
    assert replay_import(BIN, config=cfg)["input"]["corrupt"] == {}


# ------------------------------------------------------------------------------------------
# tlog (written here: the corpus has none)
# ------------------------------------------------------------------------------------------

T0_US = 1_700_000_000_000_000
ORIGIN = (47.60, -122.33)  # lat, lon


def write_tlog(path: Path, *, seconds: float = 30.0, speed: float = 2.0, bad_imu_at: int | None = 77,
               no_fix_at: int | None = 5, garbage: bool = False, bad_time_at: int | None = None) -> dict[str, int]:
    """A boat going due east at ``speed`` with zero yaw rate: GPS_RAW_INT at 10 Hz, HIGHRES_IMU at
    50 Hz, HEARTBEAT at 1 Hz, each record = 8-byte big-endian us timestamp + the raw message.
    ``bad_time_at``: that record's timestamp gets 0x7f as its top byte (a flipped bit on a disk)."""
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import common as mavlink

    path.touch()  # mavlink_connection opens an existing file as a log (otherwise as a serial port)
    out = mavutil.mavlink_connection(str(path), write=True)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    e0, n0, zone, letter = utm.from_latlon(*ORIGIN)
    counts: Counter[str] = Counter()

    def put(t_us: int, msg: Any, corrupt: bool = False) -> None:
        buf = bytearray(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
        if corrupt:
            buf[-1] ^= 0xFF  # the CRC no longer matches
        if counts["records"] == bad_time_at:
            t_us = (t_us & ((1 << 56) - 1)) | (0x7F << 56)
        counts["records"] += 1
        out.write(struct.pack(">Q", t_us) + bytes(buf))

    for k in range(int(seconds * 50)):
        t_us = T0_US + k * 20_000
        if k % 50 == 0:
            put(t_us, mav.heartbeat_encode(mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4))
        if k % 5 == 0:
            i = k // 5
            lat, lon = utm.to_latlon(e0 + speed * k * 0.02, n0, zone, letter)
            fix = 1 if i == no_fix_at else 3
            counts["fixes" if fix == 3 else "no_fix"] += 1
            put(t_us, mav.gps_raw_int_encode(t_us, fix, round(lat * 1e7), round(lon * 1e7), 10_000, 80, 65535,
                                             round(speed * 100), 9000, 14))
            if garbage and i == 50:
                out.write(struct.pack(">Q", t_us + 1) + b"not a mavlink frame")
        bad = k == bad_imu_at
        counts["imu_bad" if bad else "imu"] += 1
        put(t_us, mav.highres_imu_encode(k * 20_000, 0, 0, -9.8, 0, 0, 0.0, 0, 0, 0, 1013, 0, 0, 20, 0b111111), bad)
    out.close()
    return dict(counts)


def test_tlog_imu_goes_through_the_mavlink_gyro_codec_and_gps_to_the_observers(tmp_path, cfg):
    path = tmp_path / "run.tlog"
    written = write_tlog(path)
    r = Recorder()
    s = replay_import(path, config=cfg, out_log=r)
    assert detect_kind(path) == "tlog" and s["kind"] == "tlog"
    gyro, gps = s["sources"]["gyro"], s["sources"]["gps"]
    assert gyro["samples"] == written["imu"]
    assert gyro["rejected"]["bad_crc"] == written["imu_bad"] == 1
    assert gyro["other_messages"] > 0  # heartbeats and GPS_RAW_INT are not gyro messages
    assert s["fixes"] == written["fixes"] and gps["rejected"] == {"no_fix": written["no_fix"]}
    assert s["heading"]["measured"] and s["heading"]["initial_source"] == "cog"
    assert s["duration_s"] == pytest.approx(30.0 - 0.02, abs=1.0 / cfg.loop.rate_hz)
    final = s["estimates"]["smo"]["final"]
    assert final["vx_mps"] == pytest.approx(2.0, abs=0.05) and final["vy_mps"] == pytest.approx(0.0, abs=0.05)
    assert abs(final["psi_rad"]) < math.radians(2.0)  # due east: the course over ground it started from
    assert s["estimates"]["smo"]["residual_at_last_fix_m"] < 0.1
    raw = b"".join(p["data"] for _, p in r.topic("/raw/gyro"))
    assert len(raw) == gyro["bytes_in"] == path.stat().st_size - 8 * written["records"]


def test_tlog_with_garbage_between_records_does_not_raise(tmp_path, cfg):
    path = tmp_path / "garbled.tlog"
    written = write_tlog(path, garbage=True)
    s = replay_import(path, config=cfg)
    assert s["input"]["bad_records"] >= 1
    assert written["fixes"] - 2 <= s["fixes"] <= written["fixes"]


# ------------------------------------------------------------------------------------------
# Record times: a lone outlier is held, a discontinuity is stepped over (one rule, every kind)
# ------------------------------------------------------------------------------------------


def write_candump(path: Path, times: list[float]) -> None:
    """One ENCODER-free frame (ID 0x123) per time, as candump -L writes them."""
    path.write_text("".join(f"({t:.6f}) can0 123#{k & 0xFF:02X}\n" for k, t in enumerate(times)))


def test_a_lone_outlier_tlog_timestamp_is_held_and_the_rest_keep_their_times(tmp_path, cfg):
    """One record's timestamp with its top byte 0x7f (year 2^56 us): counted, held at the current
    time; every other record keeps its own time and the run records (no overflow of the log's ns)."""
    path = tmp_path / "flip.tlog"
    written = write_tlog(path, bad_time_at=700)
    writer = LogWriter(tmp_path / "flip.mcap")
    s = replay_import(path, config=cfg, out_log=writer)
    assert writer.close().ok
    assert s["time"]["time_outliers"] == 1
    assert s["time"]["out_of_order"] == 0 and s["time"]["time_jumps"] == 0 and s["time"]["gaps_skipped"] == 0
    assert s["duration_s"] == pytest.approx(30.0 - 0.02, abs=1.0 / cfg.loop.rate_hz)
    assert s["input"]["records"] == written["records"] and s["fixes"] == written["fixes"]
    ticks = [m.log_time_ns for m in read_log(tmp_path / "flip.mcap", strict=True) if m.topic == "/tick"]
    assert len(ticks) == s["ticks"] and max(ticks) <= 30e9


def test_lone_outlier_can_timestamps_far_forward_and_back_are_held(tmp_path, cfg):
    times = [1_700_000_000.0 + 0.01 * k for k in range(1000)]
    times[300], times[600] = 99_999_999_999_999.0, 1.0
    times[450] += 12.0  # a few seconds off, within MAX_GAP_S: the next frame comes back all the same
    path = tmp_path / "outliers.log"
    write_candump(path, times)
    writer = LogWriter(tmp_path / "outliers.mcap")
    s = replay_import(path, config=cfg, out_log=writer)
    assert writer.close().ok
    t = s["time"]
    assert (t["time_outliers"], t["time_jumps"], t["out_of_order"], t["gaps_skipped"]) == (3, 0, 0, 0)
    assert 9.99 - 1e-6 <= s["duration_s"] <= 9.99 + 1.0 / cfg.loop.rate_hz + 1e-6
    assert s["sources"]["encoders"]["frames_read"] == 1000


def test_times_that_jump_and_stay_there_are_a_discontinuity_stepped_over(tmp_path, cfg):
    """A clock reset (5 s back, then on from there) and a day's gap: the run advances by the last
    step and goes on, as an NMEA receiver's clock that jumps (MAX_GAP_S, BACKWARD_TOLERANCE_S)."""
    base = 1_700_000_000.0
    reset = [base + 0.01 * k for k in range(500)] + [base + 0.01 * k for k in range(500)]
    gap = [base + 0.01 * k for k in range(500)] + [base + 86_400.0 + 0.01 * k for k in range(500)]
    for name, times, forward in (("reset.log", reset, 0), ("gap.log", gap, 1)):
        write_candump(tmp_path / name, times)
        s = replay_import(tmp_path / name, config=cfg)
        t = s["time"]
        assert (t["time_jumps"], t["gaps_skipped"], t["time_outliers"], t["out_of_order"]) == (1, forward, 0, 0)
        assert 9.99 - 1e-6 <= s["duration_s"] <= 10.0 + 1e-6  # 499 steps + one step over the jump + 499
        assert s["sources"]["encoders"]["frames_read"] == 1000
    assert t["skipped_s"] == pytest.approx(86_400.0 - 5.0 + 0.01 - 0.01, abs=0.02)


def test_a_run_longer_than_a_field_log_holds_is_a_one_line_error(tmp_path, cfg):
    path = tmp_path / "slow.nmea"
    path.write_text("".join(f"$GPGGA,,,,,,0,,,,,,,,*{0x56 ^ 0:02X}\n" for _ in range(3)))
    message = _one_line_error(path, config=cfg, nmea_pacing="rate", nmea_rate_hz=1e-12)
    assert "run time" in message


# ------------------------------------------------------------------------------------------
# The MCAP log it records
# ------------------------------------------------------------------------------------------


def test_out_log_records_the_field_logs_topics(tmp_path, cfg):
    path = NMEA / "nmea_log.txt"
    writer = LogWriter(tmp_path / "import.mcap")
    s = replay_import(path, config=cfg, out_log=writer)
    status = writer.close()
    assert status.ok and status.messages_lost == 0
    by_topic: Counter[str] = Counter()
    raw = b""
    for m in read_log(tmp_path / "import.mcap", strict=True):
        by_topic[m.topic] += 1
        if m.topic == "/raw/gps":
            raw += m.payload["data"]
        if m.topic == "/run":
            assert m.payload["import_of"] == str(path) and m.payload["kind"] == "nmea"
    assert by_topic["/run"] == by_topic["/config"] == 1
    assert by_topic["/tick"] == s["ticks"]
    assert by_topic["/gps/fix"] == s["fixes"]
    assert by_topic["/estimates/smo"] > 0 and by_topic["/health"] > 0
    assert raw == read_capture(path).data  # exactly the bytes the driver was handed
    text = format_summary({**s, "log_path": status.path})
    assert str(path) in text and f"{s['fixes']} fixes" in text and status.path in text


# ------------------------------------------------------------------------------------------
# Bad input
# ------------------------------------------------------------------------------------------


def _one_line_error(path: Path, **kw: Any) -> str:
    with pytest.raises(FieldImportError) as info:
        replay_import(path, **kw)
    text = str(info.value)
    assert "\n" not in text and str(path) in text and info.value.path == str(path)
    return text


def test_missing_file_directory_and_empty_file_are_one_line_errors(tmp_path):
    assert "not found" in _one_line_error(tmp_path / "nope.log")
    assert "not a regular file" in _one_line_error(tmp_path)
    (tmp_path / "empty.log").write_bytes(b"")
    assert "empty" in _one_line_error(tmp_path / "empty.log")
    assert "not found" in _one_line_error(tmp_path / "nope.asc", kind="can")


def test_unknown_formats_are_one_line_errors(tmp_path):
    (tmp_path / "photo.jpg").write_bytes(bytes(range(256)) * 4)
    assert "unknown format" in _one_line_error(tmp_path / "photo.jpg")
    (tmp_path / "notes.md").write_text("# field day\nno data here\n")
    assert "unknown format" in _one_line_error(tmp_path / "notes.md")
    assert "unknown import kind" in _one_line_error(tmp_path / "notes.md", kind="video")
    assert "nmea pacing" in _one_line_error(tmp_path / "notes.md", kind="nmea", nmea_pacing="gps")
    assert "speed" in _one_line_error(tmp_path / "notes.md", kind="nmea", speed=0.0)


def test_a_field_log_of_this_stack_is_sent_to_hil_replay(tmp_path):
    w = LogWriter(tmp_path / "run.mcap")
    w.put("/tick", 0.0, {"t": 0.0, "period": 0.01})
    w.close()
    assert not is_import(tmp_path / "run.mcap")
    assert "hil.record.replay" in _one_line_error(tmp_path / "run.mcap")


def test_a_file_of_another_kind_than_the_one_given_is_a_one_line_error(tmp_path):
    assert "DataFlash" in _one_line_error(NMEA / "saab-r4.log", kind="dataflash")
    assert "tlog" in _one_line_error(NMEA / "saab-r4.log", kind="tlog")
    (tmp_path / "short.bin").write_bytes(BIN.read_bytes()[:3] + b"\x00" * 10)
    _one_line_error(tmp_path / "short.bin")
    (tmp_path / "nodata.log").write_text("# only a comment\n")
    assert "no NMEA data" in _one_line_error(tmp_path / "nodata.log", kind="nmea")


def test_a_truncated_blf_is_a_one_line_error(tmp_path):
    src = CAN_DIR / "test_CanMessage.blf"
    (tmp_path / "cut.blf").write_bytes(src.read_bytes()[: len(src.read_bytes()) // 2])
    _one_line_error(tmp_path / "cut.blf")


def test_an_nmea_capture_is_streamed_memory_does_not_grow_with_its_length(tmp_path: Path) -> None:
    """A capture twice as long: the import's peak memory (tracemalloc) stays the same, where reading
    it whole would add its size several times over (the bytes, the list of lines).  Both captures span
    several of the reader's 64 KiB blocks, so both hold the same at once; a capture of one block (the
    500 fixes this test once used) peaks ~100 kB lower, which made the comparison flaky."""
    import tracemalloc
    from datetime import datetime, timedelta, timezone

    from drivers.nmea import format_gga, format_rmc
    from hil.record.check_nmea import READ_BLOCK
    from hil.record.imports import replay_import

    def capture(n: int) -> Path:
        path = tmp_path / f"cap{n}.nmea"
        t0 = datetime(2026, 6, 1, 12, tzinfo=timezone.utc)
        with path.open("w", encoding="ascii") as f:
            for k in range(n):
                u = t0 + timedelta(seconds=k * 0.1)
                lat = 42.43 + k * 1e-7
                f.write(format_gga(u, lat, -82.77) + "\r\n" + format_rmc(u, lat, -82.77, 1.0, 0.0) + "\r\n")
        return path

    peaks, sizes = [], []
    for n in (1500, 3000):
        path = capture(n)
        sizes.append(path.stat().st_size)
        tracemalloc.start()
        summary = replay_import(path, kind="nmea")
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
        assert summary["sources"]["gps"]["fixes"] == n
    assert sizes[0] > 3 * READ_BLOCK and sizes[1] - sizes[0] > 200_000
    assert abs(peaks[1] - peaks[0]) < 50_000, peaks
