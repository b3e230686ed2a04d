"""Tests of drivers/nmea.py: framing, strict decoding, formatting, and real receiver logs.

The corpus tests read tests/data/corpus/nmea (see tests/data/corpus/SOURCES.md):
``*.log`` and ``*.log.chk`` are gpsd's regression logs and gpsd's own output for them
(ntpsec/gpsd, test/daemon/, snapshot 46977faa8f94eb036ca68c24a3fc0d233732e707,
BSD-2-Clause), except ``data.log``, which is pynmea2's example log (Knio/pynmea2,
examples/data.log, MIT); ``nmea_log.txt`` is a Blue Robotics ArduSub NMEA log
(clydemcqueen/ardusub_log_tools, testing/nmea_log.txt, MIT).
"""

from __future__ import annotations

import math
import operator
import re
from datetime import UTC, date, datetime, timedelta
from functools import reduce
from pathlib import Path

import pynmea2
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.geo import UtmProjection
from drivers.nmea import (
    KNOT_MPS,
    REJECT_REASONS,
    GpsSample,
    NmeaDecoder,
    NmeaFramer,
    format_gga,
    format_hdt,
    format_rmc,
    format_vtg,
    format_zda,
    with_checksum,
)
from common.signals import GpsFix, GpsHeading, GpsVelocity
from hil.record.check_nmea import decode_capture, read_capture
from same_values import same_values

T0 = datetime(2024, 3, 18, 13, 28, 20, 600000, tzinfo=UTC)
CORPUS = Path(__file__).resolve().parent / "data" / "corpus"
NMEA_CORPUS = CORPUS / "nmea"

# A real sentence (pynmea2's documentation example) and its checksum.
PYNMEA2_GGA = "$GPGGA,184353.07,1929.045,S,02410.506,E,1,04,2.6,100.00,M,-33.9,M,,0000*6D"


def xor_checksum(body: str) -> int:
    """Independent of the module under test."""
    return reduce(operator.xor, body.encode("ascii"), 0)


def fixes(samples: list[GpsSample]) -> list[GpsFix]:
    return [s for s in samples if isinstance(s, GpsFix)]


def velocities(samples: list[GpsSample]) -> list[GpsVelocity]:
    return [s for s in samples if isinstance(s, GpsVelocity)]


def one_fix(samples: list[GpsSample]) -> GpsFix:
    assert len(samples) == 1 and isinstance(samples[0], GpsFix), samples
    return samples[0]


def one_velocity(samples: list[GpsSample]) -> GpsVelocity:
    assert len(samples) == 1 and isinstance(samples[0], GpsVelocity), samples
    return samples[0]


def fix_and_velocity(samples: list[GpsSample]) -> tuple[GpsFix, GpsVelocity]:
    assert len(samples) == 2 and isinstance(samples[0], GpsFix) and isinstance(samples[1], GpsVelocity), (
        samples
    )
    return samples[0], samples[1]


def with_a_fix(**options: object) -> NmeaDecoder:
    """A decoder whose last position sentence was an accepted fix (a GGA at receive time 0): the
    velocities that follow within ``fix_hold_s`` are taken."""
    decoder = NmeaDecoder(None, **options)  # type: ignore[arg-type]
    one_fix(decoder.decode(format_gga(T0, 41.5, -93.7), 0.0))
    return decoder


def minutes_tolerance_deg(decimals: int) -> float:
    """Half a unit of the last minute digit, in degrees, plus float slack."""
    return 0.5 * 10.0**-decimals / 60.0 + 1e-12


latitudes = st.floats(min_value=-80.0, max_value=84.0, allow_nan=False)
longitudes = st.floats(min_value=-180.0, max_value=180.0, allow_nan=False)
utc_times = st.datetimes(
    min_value=datetime(2000, 1, 1), max_value=datetime(2079, 12, 31), timezones=st.just(UTC)
)


# ---------------------------------------------------------------------------------------------
# Formatting and round trips
# ---------------------------------------------------------------------------------------------


def test_with_checksum_reproduces_a_real_receiver_sentence() -> None:
    assert with_checksum(PYNMEA2_GGA[1:-3]) == PYNMEA2_GGA


def test_with_checksum_refuses_reserved_characters() -> None:
    for body in ("$GPGGA,1", "GPGGA,1*00", "GPGGA,\r\n", "GPGGA,é"):
        with pytest.raises(ValueError):
            with_checksum(body)


def test_format_gga_matches_the_receiver_layout_exactly() -> None:
    s = format_gga(T0, 41.5749702, -93.75055864, fix_quality=2, satellites=9, hdop=1.0, altitude_m=278.02)
    body = "GPGGA,132820.60,4134.49821,N,09345.03352,W,2,09,1.0,278.0,M,0.0,M,,"
    assert s == f"${body}*{xor_checksum(body):02X}"


def test_format_rmc_vtg_hdt_zda_match_the_receiver_layout_exactly() -> None:
    rmc = format_rmc(T0, -33.5, 151.25, 5.0 * KNOT_MPS, 92.3)
    assert rmc[: rmc.index("*")] == "$GPRMC,132820.60,A,3330.00000,S,15115.00000,E,5.000,92.30,180324,,,A"
    vtg = format_vtg(5.0 * KNOT_MPS, None, talker="GN")
    assert vtg[: vtg.index("*")] == "$GNVTG,,T,,M,5.000,N,9.260,K,A"
    hdt = format_hdt(7.125)
    assert hdt[: hdt.index("*")] in ("$HEHDT,7.12,T", "$HEHDT,7.13,T")
    assert format_zda(T0)[: format_zda(T0).index("*")] == "$GPZDA,132820.60,18,03,2024,00,00"
    invalid = format_rmc(T0, 0.0, 0.0, 0.0, None, valid=False)
    assert invalid[: invalid.index("*")] == "$GPRMC,132820.60,V,,,,,,,180324,,,N"


def test_formatted_sentences_pass_pynmea2_strict_checksum() -> None:
    for s in (
        format_gga(T0, 12.3, -45.6),
        format_rmc(T0, 12.3, -45.6, 3.0, 181.0),
        format_vtg(3.0, 181.0),
        format_hdt(181.0),
        format_zda(T0),
    ):
        assert pynmea2.parse(s, check=True).render(dollar=True, newline=False).upper() == s.upper()


@pytest.mark.parametrize(
    ("lat", "lon"),
    [
        (41.5749702, -93.75055864),  # Iowa: N, W
        (-33.8567844, 151.2152967),  # Sydney: S, E
        (-54.8019, -68.3030),  # Ushuaia: S, W
        (64.1466, -21.9426),  # Reykjavik
        (0.0, 0.0),
        (0.0000001, -0.0000001),  # rounds to 0 minutes: never "-0"
        (-0.5, 179.9999999),  # rounds to 180 deg
        (83.99, -179.99),
        (-79.99, 6.0),
    ],
)
def test_gga_round_trip_recovers_position_in_every_hemisphere(lat: float, lon: float) -> None:
    decoder = NmeaDecoder(None)
    fix = one_fix(decoder.decode(format_gga(T0, lat, lon, satellites=7, hdop=1.3, altitude_m=-12.5), 1.0))
    assert abs(fix.latitude_deg - lat) <= minutes_tolerance_deg(5)
    assert abs(fix.longitude_deg - lon) <= minutes_tolerance_deg(5)
    assert (fix.fix_quality, fix.satellites, fix.hdop, fix.altitude_m) == (1, 7, 1.3, -12.5)
    assert fix.t == 1.0
    assert math.isnan(fix.x) and math.isnan(fix.y)


@settings(max_examples=300, deadline=None)
@given(lat=latitudes, lon=longitudes, decimals=st.integers(0, 8), utc=utc_times)
def test_gga_round_trip_is_within_half_a_minute_digit(
    lat: float, lon: float, decimals: int, utc: datetime
) -> None:
    decoder = NmeaDecoder(None)
    decoder.decode(format_zda(utc), 0.0)
    fix = one_fix(decoder.decode(format_gga(utc, lat, lon, decimals=decimals), 0.0))
    assert abs(fix.latitude_deg - lat) <= minutes_tolerance_deg(decimals)
    assert abs(fix.longitude_deg - lon) <= minutes_tolerance_deg(decimals)
    expected_time = (utc + timedelta(microseconds=5000)).replace(microsecond=0) + timedelta(
        microseconds=(utc + timedelta(microseconds=5000)).microsecond // 10000 * 10000
    )
    assert fix.receiver_time == expected_time


@settings(max_examples=200, deadline=None)
@given(lat=latitudes, lon=longitudes, decimals=st.integers(1, 8))
def test_formatted_minutes_are_quantized_to_the_decimals_asked(lat: float, lon: float, decimals: int) -> None:
    fields = format_gga(T0, lat, lon, decimals=decimals).split(",")
    for value in (fields[2], fields[4]):
        whole, frac = value.split(".")
        assert len(frac) == decimals
        assert int(whole[-2:]) < 60
    assert len(fields[2].split(".")[0]) == 4 and len(fields[4].split(".")[0]) == 5
    fix = one_fix(NmeaDecoder(None).decode(format_gga(T0, lat, lon, decimals=decimals), 0.0))
    for deg in (fix.latitude_deg, fix.longitude_deg):
        units = abs(deg) * 60.0 * 10**decimals
        assert abs(units - round(units)) < 1e-3


@pytest.mark.parametrize(
    ("lat", "lon", "lat_text", "lon_text"),
    [
        (12 + 59.999996 / 60, 0.0, "1300.00000,N", "00000.00000,E"),
        (-(12 + 59.999996 / 60), -(179 + 59.999996 / 60), "1300.00000,S", "18000.00000,W"),
        (44.9999999999, 9.99999999999, "4500.00000,N", "01000.00000,E"),
        (12 + 59.999994 / 60, 0.0, "1259.99999,N", "00000.00000,E"),
    ],
)
def test_minute_rounding_carries_into_the_next_degree(
    lat: float, lon: float, lat_text: str, lon_text: str
) -> None:
    fields = format_gga(T0, lat, lon).split(",")
    assert ",".join(fields[2:4]) == lat_text
    assert ",".join(fields[4:6]) == lon_text


def test_time_rounding_carries_into_the_next_day() -> None:
    rmc = format_rmc(datetime(2023, 12, 31, 23, 59, 59, 996000, tzinfo=UTC), 1.0, 1.0, 0.0, 0.0)
    assert rmc.split(",")[1] == "000000.00" and rmc.split(",")[9] == "010124"


def test_course_rounding_wraps_to_zero_not_360() -> None:
    assert format_vtg(1.0, 359.996).split(",")[1] == "0.00"
    assert format_vtg(1.0, -90.0).split(",")[1] == "270.00"


def test_formatters_refuse_naive_times_and_impossible_values() -> None:
    with pytest.raises(ValueError):
        format_gga(datetime(2024, 1, 1), 1.0, 1.0)
    with pytest.raises(ValueError):
        format_gga(T0, 90.5, 1.0)
    with pytest.raises(ValueError):
        format_gga(T0, 1.0, math.nan)
    with pytest.raises(ValueError):
        format_vtg(-0.1, 0.0)
    with pytest.raises(ValueError):
        format_hdt(10.0, talker="he")


@settings(max_examples=200, deadline=None)
@given(
    lat=latitudes,
    lon=longitudes,
    speed=st.floats(min_value=0.0, max_value=60.0),
    course=st.one_of(st.none(), st.floats(min_value=0.0, max_value=359.99)),
    utc=utc_times,
)
def test_rmc_round_trip_gives_velocity_fix_and_time(
    lat: float, lon: float, speed: float, course: float | None, utc: datetime
) -> None:
    decoder = NmeaDecoder(None)
    fix, velocity = fix_and_velocity(decoder.decode(format_rmc(utc, lat, lon, speed, course), 2.0))
    assert abs(fix.latitude_deg - lat) <= minutes_tolerance_deg(5)
    assert abs(fix.longitude_deg - lon) <= minutes_tolerance_deg(5)
    assert (fix.fix_quality, fix.satellites, fix.hdop) == (1, None, None)
    assert abs(velocity.speed_mps - speed) <= 0.0005 * KNOT_MPS + 1e-12
    if course is None:
        assert velocity.course_compass_deg is None
    else:
        assert velocity.course_compass_deg is not None
        assert abs((velocity.course_compass_deg - course + 180.0) % 360.0 - 180.0) <= 0.005 + 1e-9
    assert fix.receiver_time == velocity.receiver_time
    assert fix.receiver_time is not None and abs((fix.receiver_time - utc).total_seconds()) <= 0.005
    assert decoder.last_date == fix.receiver_time.date()


@settings(max_examples=200, deadline=None)
@given(
    speed=st.floats(min_value=0.0, max_value=60.0),
    course=st.one_of(st.none(), st.floats(min_value=0.0, max_value=359.99)),
)
def test_vtg_round_trip_gives_velocity(speed: float, course: float | None) -> None:
    velocity = one_velocity(with_a_fix().decode(format_vtg(speed, course), 0.0))
    assert abs(velocity.speed_mps - speed) <= 0.0005 * KNOT_MPS + 1e-12  # from the knots field
    assert (velocity.course_compass_deg is None) == (course is None)


@settings(max_examples=200, deadline=None)
@given(heading=st.floats(min_value=0.0, max_value=359.994))
def test_hdt_round_trip_gives_heading(heading: float) -> None:
    [sample] = NmeaDecoder(None).decode(format_hdt(heading), 0.5)
    assert isinstance(sample, GpsHeading) and sample.t == 0.5
    assert abs(sample.heading_compass_deg - heading) <= 0.005 + 1e-9


def test_gga_fix_is_projected_with_the_decoders_projection() -> None:
    projection = UtmProjection.for_origin(-33.85, 151.21)
    fix = one_fix(NmeaDecoder(projection).decode(format_gga(T0, -33.8567844, 151.2152967, decimals=7), 0.0))
    assert (fix.x, fix.y) == projection.to_xy(fix.latitude_deg, fix.longitude_deg)
    assert 330_000 < fix.x < 340_000 and 6_250_000 < fix.y < 6_260_000


# ---------------------------------------------------------------------------------------------
# Decoder semantics
# ---------------------------------------------------------------------------------------------


def test_talker_does_not_matter() -> None:
    decoder = NmeaDecoder(None)
    for talker in ("GP", "GN", "GL", "GA", "GB", "BD", "GQ", "HE", "IN", "II"):
        assert len(fixes(decoder.decode(format_gga(T0, 10.0, 20.0, talker=talker), 0.0))) == 1
    assert decoder.counters.accepted["GGA"] == 10


def test_gga_receiver_time_needs_a_date_from_rmc_or_zda() -> None:
    decoder = NmeaDecoder(None)
    before = one_fix(decoder.decode(format_gga(T0, 10.0, 20.0), 0.0))
    assert before.receiver_time is None
    assert decoder.decode(format_zda(T0), 0.0) == []
    assert decoder.counters.accepted["ZDA"] == 1
    after = one_fix(decoder.decode(format_gga(T0 + timedelta(seconds=1), 10.0, 20.0), 0.0))
    assert after.receiver_time == datetime(2024, 3, 18, 13, 28, 21, 600000, tzinfo=UTC)
    assert after.receiver_time.tzinfo is not None and after.receiver_time.utcoffset() == timedelta(0)


def test_gga_receiver_time_rolls_over_midnight_after_the_dating_rmc() -> None:
    decoder = NmeaDecoder(None)
    decoder.decode(
        format_rmc(datetime(2024, 2, 28, 23, 59, 59, 500000, tzinfo=UTC), 1.0, 1.0, 0.0, None), 0.0
    )
    fix = one_fix(
        decoder.decode(format_gga(datetime(2024, 2, 29, 0, 0, 0, 100000, tzinfo=UTC), 1.0, 1.0), 0.0)
    )
    assert fix.receiver_time == datetime(2024, 2, 29, 0, 0, 0, 100000, tzinfo=UTC)
    decoder.decode(format_zda(datetime(2024, 3, 1, 0, 0, 0, 200000, tzinfo=UTC)), 0.0)
    late = one_fix(
        decoder.decode(format_gga(datetime(2024, 2, 29, 23, 59, 59, 900000, tzinfo=UTC), 1.0, 1.0), 0.0)
    )
    assert late.receiver_time == datetime(2024, 2, 29, 23, 59, 59, 900000, tzinfo=UTC)


def test_a_leap_second_lands_on_the_next_minute() -> None:
    decoder = NmeaDecoder(None)
    decoder.decode(format_zda(datetime(2016, 12, 31, 23, 59, 59, tzinfo=UTC)), 0.0)
    fix = one_fix(decoder.decode(gga_with(time="235960.00"), 0.0))
    assert fix.receiver_time == datetime(2017, 1, 1, tzinfo=UTC)


def test_rmc_gives_a_fix_only_until_the_receiver_sends_gga() -> None:
    decoder = NmeaDecoder(None)
    rmc = format_rmc(T0, 10.0, 20.0, 1.0, 45.0)
    assert [type(s) for s in decoder.decode(rmc, 0.0)] == [GpsFix, GpsVelocity]
    decoder.decode(format_gga(T0, 10.0, 20.0), 0.0)
    assert [type(s) for s in decoder.decode(rmc, 0.0)] == [GpsVelocity]


def test_rmc_mode_indicator_sets_the_fallback_fix_quality() -> None:
    body = format_rmc(T0, 10.0, 20.0, 1.0, 45.0)[1:-3]
    fix, _ = fix_and_velocity(NmeaDecoder(None).decode(with_checksum(body[:-1] + "D"), 0.0))
    assert fix.fix_quality == 2
    # Below min_fix_quality the RMC, the receiver's position sentence, is no fix: nor its velocity.
    below = NmeaDecoder(None, min_fix_quality=2)
    assert below.decode(with_checksum(body), 0.0) == [] and below.counters.rejected == {"low_quality": 1}


def test_gns_gives_a_fix_with_quality_from_its_best_constellation_mode() -> None:
    line = "$GNGNS,120213.000,5957.0062,N,01100.6429,E,NDD,11,1.3,168.9,39.5,,,V*57"
    fix = one_fix(NmeaDecoder(None).decode(line, 0.0))
    assert fix.fix_quality == 2 and fix.satellites == 11 and fix.hdop == 1.3 and fix.altitude_m == 168.9
    assert abs(fix.latitude_deg - (59 + 57.0062 / 60)) < 1e-12


def test_navigational_status_v_means_no_status_and_the_fix_is_kept() -> None:
    """NMEA 4.1's 13th field of RMC (and GNS): u-blox, Furuno and Telit send V with valid fixes."""
    for status in ("S", "C", "U", "V"):
        fix, _ = fix_and_velocity(NmeaDecoder(None).decode(with_checksum(rmc_with()[1:-3] + "," + status), 0.0))
        assert fix.fix_quality == 1


def test_gga_and_gns_of_one_epoch_give_one_fix() -> None:
    decoder = NmeaDecoder(None)
    gga = "$GPGGA,120213.000,5957.0062,N,01100.6429,E,2,11,1.3,168.9,M,39.5,M,,*"
    gga = with_checksum(gga[1:-1])
    gns = "$GNGNS,120213.000,5957.0062,N,01100.6429,E,NDD,11,1.3,168.9,39.5,,,V*57"
    assert len(decoder.decode(gga, 0.0)) == 1
    assert decoder.decode(gns, 0.0) == []
    assert decoder.counters.duplicates == 1
    assert decoder.counters.accepted == {"GGA": 1, "GNS": 1}


def test_vtg_takes_the_knots_field_as_rmc_and_gpsd_do_and_falls_back_to_kmh() -> None:
    # bundg_zeus_9.log: "5.8,N,10.7,K" is 2.984 m/s in knots, 2.972 m/s in km/h; the RMC of the
    # same epoch says 5.8 kn, and gpsd reports 2.984.
    kn = one_velocity(with_a_fix().decode(with_checksum("GPVTG,235.1,T,233.7,M,5.8,N,10.7,K,A"), 0.0))
    assert abs(kn.speed_mps - 5.8 * 1852 / 3600) < 1e-12
    rmc = one_velocity(NmeaDecoder(None).decode(rmc_with(speed="5.8"), 0.0)[1:])
    assert rmc.speed_mps == kn.speed_mps
    kmh = one_velocity(with_a_fix().decode(with_checksum("GPVTG,10.0,T,,M,,N,9.6,K,A"), 0.0))
    assert kmh.speed_mps == pytest.approx(9.6 / 3.6)


def test_course_field_empty_gives_none() -> None:
    v = one_velocity(with_a_fix().decode(with_checksum("GPVTG,,T,,M,0.004,N,0.008,K,A"), 0.0))
    assert v.course_compass_deg is None and v.vx == 0.0


def test_gsa_is_accepted_without_samples() -> None:
    decoder = NmeaDecoder(None)
    assert decoder.decode("$GPGSA,A,3,01,,,,13,20,22,,,,28,,3.1,2.1,2.0*3A", 0.0) == []
    assert decoder.counters.accepted == {"GSA": 1} and not decoder.counters.rejected


def test_trailing_crlf_is_tolerated() -> None:
    assert len(NmeaDecoder(None).decode(PYNMEA2_GGA + "\r\n", 0.0)) == 1


# ---------------------------------------------------------------------------------------------
# Checksums and reject reasons
# ---------------------------------------------------------------------------------------------


def test_checksum_is_required() -> None:
    decoder = NmeaDecoder(None)
    assert decoder.decode(PYNMEA2_GGA[:-3], 0.0) == []
    assert decoder.counters.rejected == {"no_checksum": 1}


def test_wrong_checksum_is_rejected() -> None:
    decoder = NmeaDecoder(None)
    assert decoder.decode(PYNMEA2_GGA[:-2] + "6E", 0.0) == []
    assert decoder.decode(PYNMEA2_GGA[:-1], 0.0) == []  # one hex digit
    assert decoder.decode(PYNMEA2_GGA[:-2] + "+D", 0.0) == []  # int() would accept "+D"
    assert decoder.counters.rejected == {"bad_checksum": 3}


def test_lowercase_checksum_hex_is_accepted() -> None:
    decoder = NmeaDecoder(None)
    assert len(fixes(decoder.decode(PYNMEA2_GGA[:-2] + "6d", 0.0))) == 1
    assert decoder.counters.accepted == {"GGA": 1}


def gga_with(**changes: str) -> str:
    """A valid GGA (checksum recomputed) with some fields replaced by raw text."""
    names = [
        "time",
        "lat",
        "ns",
        "lon",
        "ew",
        "q",
        "sats",
        "hdop",
        "alt",
        "altu",
        "geo",
        "geou",
        "age",
        "sta",
    ]
    fields = dict(
        zip(
            names,
            [
                "132820.60",
                "4134.49821",
                "N",
                "09345.03352",
                "W",
                "1",
                "10",
                "0.9",
                "278.0",
                "M",
                "-31.4",
                "M",
                "",
                "",
            ],
        )
    )
    fields.update(changes)
    return with_checksum("GPGGA," + ",".join(fields[n] for n in names))


def rmc_with(**changes: str) -> str:
    names = ["time", "status", "lat", "ns", "lon", "ew", "speed", "course", "date", "mv", "mvd", "mode"]
    fields = dict(
        zip(
            names,
            [
                "132820.60",
                "A",
                "4134.49821",
                "N",
                "09345.03352",
                "W",
                "1.500",
                "92.30",
                "180324",
                "",
                "",
                "A",
            ],
        )
    )
    fields.update(changes)
    return with_checksum("GPRMC," + ",".join(fields[n] for n in names))


REJECTED_LINES: list[tuple[str, str, dict]] = [
    ("no_checksum", PYNMEA2_GGA[:-3], {}),
    ("no_checksum", "$GPHDT,123.4,T", {}),
    ("bad_checksum", PYNMEA2_GGA[:-2] + "00", {}),
    ("bad_checksum", "$GPHDT,123.4,T*7", {}),
    ("malformed", "GPHDT,123.4,T*00", {}),
    ("malformed", "", {}),
    ("malformed", with_checksum("GPGGA,132820.60,4134.49821,N")[:-3] + "\t*00", {}),
    ("malformed", gga_with(time="13x820.60"), {}),
    ("malformed", gga_with(lat="41a4.49821"), {}),
    ("malformed", gga_with(ns="X"), {}),
    ("malformed", gga_with(q="A"), {}),
    ("malformed", gga_with(sats="1.5"), {}),
    ("malformed", gga_with(hdop="nan"), {}),
    ("malformed", gga_with(alt="1e3"), {}),
    ("malformed", gga_with(altu="F"), {}),
    ("malformed", with_checksum("GPGGA,132820.60,4134.49821,N,09345.03352,W,1,10,0.9"), {}),  # field count
    ("malformed", with_checksum("GPHDT,123.4,T,X"), {}),
    ("malformed", with_checksum("GPHDT,123.4,M"), {}),
    ("malformed", with_checksum("GPHDT"), {}),
    ("malformed", with_checksum("gpHDT,123.4,T"), {}),
    ("malformed", rmc_with(status="X"), {}),
    ("malformed", rmc_with(mode="Z"), {}),
    ("malformed", rmc_with(date="18032"), {}),
    ("malformed", with_checksum("GPVTG,10.0,T,,M,5.2,N,9.6,X,A"), {}),
    ("malformed", with_checksum("GPZDA,132820.60,18,03,24,00,00"), {}),
    ("malformed", with_checksum(rmc_with()[1:-3] + ",X"), {}),  # NMEA 4.1 navigational status
    ("malformed", "$GNGNS,120213.000,5957.0062,N,01100.6429,E,NDD,11,1.3,168.9,39.5,,,A*40", {}),
    ("unsupported", "$GPGSV,3,1,11,01,78,221,47,03,09,042,00,04,05,242,00,06,04,149,00*70", {}),
    ("unsupported", "$GPGLL,4527.458,S,16709.165,E,225309,A*3E", {}),
    ("unsupported", "$PGRME,9.1,M,15.0,M,12.0,M*21", {}),
    ("unsupported", "!AIVDM,1,1,,B,177KQJ5000G?tO`K>RA1wUbN0TKH,0*5C", {}),
    ("unsupported", with_checksum("GPXYZ,1,2,3"), {}),
    ("out_of_range", gga_with(lat="9100.00000"), {}),
    ("out_of_range", gga_with(lat="8960.00000"), {}),
    ("out_of_range", gga_with(lon="18100.00000"), {}),
    ("out_of_range", gga_with(lon="-09345.03352"), {}),
    ("out_of_range", gga_with(time="252820.60"), {}),
    ("out_of_range", gga_with(time="136020.60"), {}),
    ("out_of_range", gga_with(sats="-1"), {}),
    ("out_of_range", gga_with(hdop="-0.5"), {}),
    ("out_of_range", rmc_with(date="181324"), {}),  # month 13
    ("out_of_range", rmc_with(date="300224"), {}),  # 30 February
    ("out_of_range", rmc_with(speed="-1.0"), {}),
    ("out_of_range", rmc_with(course="360.5"), {}),
    ("out_of_range", with_checksum("GPVTG,10.0,T,,M,-5.2,N,,K,A"), {}),
    ("out_of_range", with_checksum("HEHDT,-1.0,T"), {}),
    ("out_of_range", with_checksum("GPZDA,132820.60,18,13,2024,00,00"), {}),
    ("out_of_range", gga_with(lat="8500.00000"), {"projection": UtmProjection(15, True)}),  # not UTM
    ("no_fix", gga_with(q="0"), {}),
    ("no_fix", gga_with(lat="", ns=""), {}),
    ("no_fix", rmc_with(status="V"), {}),
    ("no_fix", rmc_with(mode="N"), {}),
    ("no_fix", with_checksum("GPVTG,,T,,M,,N,,K,N"), {}),
    ("no_fix", "$GNGNS,053229.438,,,,,NNNN,00,,,0.0,,0000*63", {}),
    ("no_fix", format_rmc(T0, 1.0, 1.0, 0.0, None, valid=False), {}),
    ("no_fix", gga_with(q="1", sats="00"), {}),  # gpsd: mode 1 (a receiver losing its fix)
    ("no_fix", gga_with(q="2", sats="0"), {}),
    ("no_fix", "$GNGNS,120213.000,5957.0062,N,01100.6429,E,NDD,00,1.3,168.9,39.5,,,V*57", {}),
    ("fix_not_measured", gga_with(q="6"), {}),  # estimated (dead reckoning)
    ("fix_not_measured", gga_with(q="7"), {}),  # manual input
    ("fix_not_measured", gga_with(q="8"), {}),  # simulator (Garmin GPSmap 76S, Geko 201)
    ("fix_not_measured", gga_with(q="8"), {"fast_gga": False}),
    ("fix_not_measured", gga_with(q="6"), {"min_fix_quality": 9}),  # before the quality limit
    ("fix_not_measured", rmc_with(mode="E"), {}),
    ("fix_not_measured", rmc_with(mode="M"), {}),
    ("fix_not_measured", rmc_with(mode="S"), {}),
    ("fix_not_measured", with_checksum("GPVTG,10.0,T,,M,5.2,N,9.6,K,E"), {}),
    ("fix_not_measured", with_checksum("GPVTG,10.0,T,,M,5.2,N,9.6,K,S"), {}),
    ("fix_not_measured", with_checksum("GNGNS,120213.000,5957.0062,N,01100.6429,E,NEE,11,1.3,168.9,39.5,,,V"), {}),
    ("fix_not_measured", with_checksum("GNGNS,120213.000,5957.0062,N,01100.6429,E,MS,11,1.3,168.9,39.5,,,V"), {}),
    ("velocity_without_fix", format_vtg(1.5, 92.3), {}),  # no position sentence yet
    ("velocity_without_fix", with_checksum("GPVTG,0.00,T,,,0.00,N,0.00,K"), {}),  # NMEA 2.2: no mode
    ("low_quality", gga_with(q="1"), {"min_fix_quality": 2}),
    ("low_quality", gga_with(hdop="2.6"), {"max_hdop": 2.5}),
    ("low_quality", gga_with(sats="03"), {"min_satellites": 4}),
    ("empty", with_checksum("GPHDT,,T"), {}),
    ("empty", "$GPHDT,,*4F", {}),
    ("empty", with_checksum("GPVTG,,T,,M,,N,,K"), {}),
    ("empty", with_checksum("GPZDA,,,,,,"), {}),
]


@pytest.mark.parametrize(
    ("reason", "line", "options"), REJECTED_LINES, ids=[f"{r}:{ln[:24]}" for r, ln, _ in REJECTED_LINES]
)
def test_each_reject_reason_is_produced_counted_and_yields_no_sample(
    reason: str, line: str, options: dict
) -> None:
    options = dict(options)
    decoder = NmeaDecoder(options.pop("projection", None), **options)
    assert decoder.decode(line, 3.0) == []
    assert decoder.counters.rejected == {reason: 1}
    assert not decoder.counters.accepted
    assert decoder.counters.last_reject is not None
    assert decoder.counters.last_reject.reason == reason and decoder.counters.last_reject.line == line
    assert not decoder.counters.last_reject.detail.startswith("unexpected")


def test_quality_9_and_a_measured_gns_constellation_beside_an_estimated_one_stay_fixes() -> None:
    """GGA quality 9 is SBAS on some receivers (gpsd leaves its status alone); 6, 7 and 8 are not
    measured positions.  A GNS whose best constellation is measured (A) gives that quality."""
    assert one_fix(NmeaDecoder(None).decode(gga_with(q="9"), 0.0)).fix_quality == 9
    assert one_fix(NmeaDecoder(None, fast_gga=False).decode(gga_with(q="9"), 0.0)).fix_quality == 9
    gns = with_checksum("GNGNS,120213.000,5957.0062,N,01100.6429,E,EAS,11,1.3,168.9,39.5,,,V")
    assert one_fix(NmeaDecoder(None).decode(gns, 0.0)).fix_quality == 1


def test_a_velocity_is_taken_only_after_an_accepted_fix_of_its_epoch() -> None:
    """hemi.log (19:40:50): GGA quality 1 with 00 satellites (no fix, as gpsd), then a VTG with mode
    A whose course jumps each epoch; haicom-305N.log: GGA quality 0 then ``$GPVTG,0.00,T,,,0.00,N,
    0.00,K,A``.  gpsd reports no speed or track there; neither does the decoder."""
    decoder = with_a_fix()
    vtg = format_vtg(1.5, 92.3)
    assert one_velocity(decoder.decode(vtg, 0.05)).speed_mps == pytest.approx(1.5, abs=0.001)
    hemi_gga = "$GPGGA,194050.00,4221.8237733,N,07101.9411707,W,1,00,3.3,10.835,M,-33.320,M,,*62"
    assert decoder.decode(hemi_gga, 0.1) == []
    assert decoder.decode("$GPVTG,330.63,T,345.26,M,0.00,N,0.00,K,A*20", 0.1) == []
    assert decoder.decode(rmc_with(), 0.1) == []  # an RMC's speed and course too
    assert decoder.decode(format_gga(T0, 41.5, -93.7, fix_quality=0), 0.2) == []
    assert decoder.decode("$GPVTG,0.00,T,,,0.00,N,0.00,K,A*70", 0.2) == []
    assert decoder.counters.rejected == {"no_fix": 2, "velocity_without_fix": 3}
    assert decoder.counters.last_reject is not None and "not an accepted fix" in decoder.counters.last_reject.detail
    # The next accepted fix vouches for the velocities after it, an RMC's and a VTG's.
    one_fix(decoder.decode(format_gga(T0, 41.5, -93.7), 0.3))
    assert len(velocities(decoder.decode(rmc_with(), 0.3))) == 1
    one_velocity(decoder.decode(vtg, 0.3))
    # A fix that is not measured (quality 8), or whose HDOP is too large, vouches for nothing; nor
    # does the fix before it, even of the same second (a receiver repeating its epoch).
    for gga, options in ((gga_with(time="132821.60", q="8"), {}), (gga_with(hdop="9.9"), {"max_hdop": 5.0})):
        decoder = with_a_fix(**options)
        assert decoder.decode(gga, 0.1) == [] and decoder.decode(vtg, 0.1) == []
        assert decoder.counters.rejected["velocity_without_fix"] == 1


def test_an_accepted_fix_vouches_for_velocities_for_fix_hold_s() -> None:
    """Receive times: a VTG more than ``fix_hold_s`` after the last accepted fix (its epoch's GGA lost
    on the line, or never sent) is rejected; None holds the fix until the next position sentence."""
    vtg = format_vtg(1.5, 92.3)
    decoder = with_a_fix(fix_hold_s=0.15)
    one_velocity(decoder.decode(vtg, 0.15))
    assert decoder.decode(vtg, 0.16) == [] and decoder.counters.rejected == {"velocity_without_fix": 1}
    assert decoder.counters.last_reject is not None and "0.160 s old" in decoder.counters.last_reject.detail
    one_velocity(with_a_fix().decode(vtg, 1000.0))
    with pytest.raises(ValueError, match="fix_hold_s"):
        NmeaDecoder(None, fix_hold_s=0.0)


def test_the_gps_driver_holds_a_fix_for_the_velocities_after_it_at_most_1_5_s() -> None:
    """1.5 periods of a 1 Hz receiver: its RMC and VTG before the next epoch's GGA are taken
    (quirk captures send RMC, GGA, VTG a second); a VTG 1.6 s after the last fix is not."""
    from drivers.gps import GpsDriver
    from drivers.transports import MemoryByteLink

    link = MemoryByteLink()
    driver = GpsDriver(link, UtmProjection.for_origin(41.5, -93.7))
    assert driver.decoder.fix_hold_s == 1.5
    link.write((format_gga(T0, 41.5, -93.7) + "\r\n").encode(), 1.0)
    link.write((format_vtg(1.5, 92.3) + "\r\n").encode(), 2.0)
    link.write((format_vtg(1.5, 92.3) + "\r\n").encode(), 2.6)  # the next epoch's GGA lost on the line
    assert [type(s) for t in (1.0, 2.0, 2.6) for s in driver.read(t)] == [GpsFix, GpsVelocity]
    assert driver.health.rejected == {"velocity_without_fix": 1}


def test_an_rmc_only_receiver_vouches_for_its_own_velocity_and_the_vtg_after_it() -> None:
    decoder = NmeaDecoder(None)
    fix_and_velocity(decoder.decode(rmc_with(), 0.0))
    one_velocity(decoder.decode(format_vtg(1.5, 92.3), 0.0))
    assert decoder.decode(rmc_with(time="132821.60", status="V"), 0.1) == []
    assert decoder.decode(format_vtg(1.5, 92.3), 0.1) == []
    assert decoder.counters.rejected == {"no_fix": 1, "velocity_without_fix": 1}
    # The receiver's first GGA, of the RMC's second but not measured, ends the RMC's word.
    decoder = NmeaDecoder(None)
    fix_and_velocity(decoder.decode(rmc_with(), 0.0))
    assert decoder.decode(gga_with(q="6"), 0.0) == [] and decoder.decode(format_vtg(1.5, 92.3), 0.0) == []


def test_a_gns_vouches_for_the_velocities_after_the_rejected_gga_of_its_epoch() -> None:
    """furuno_gl_ga.log: each epoch's GNS (mode NDD, 11 satellites) is a fix, the GGA after it says
    00 satellites (no fix); the RMC that follows is of an epoch with a fix.  A GGA of another second,
    or another GNS of the same second, is a new position sentence."""
    gns = with_checksum("GNGNS,120214.000,5957.0062,N,01100.6429,E,NDD,11,1.3,168.9,39.5,,,V")
    gga = "$GNGGA,120214.000,5957.0062,N,01100.6429,E,2,00,1.3,168.9,M,39.5,M,,*4D"
    rmc = "$GNRMC,120214.000,A,5957.0062,N,01100.6429,E,0.00,0.00,310722,,,D,V*0D"
    decoder = NmeaDecoder(None)
    one_fix(decoder.decode(gns, 0.0))
    assert decoder.decode(gga, 0.0) == [] and decoder.counters.rejected == {"no_fix": 1}
    one_velocity(decoder.decode(rmc, 0.0))
    assert decoder.decode(with_fields(gns, {7: "00"}), 0.1) == []  # the same second, a GNS again
    assert decoder.decode(rmc, 0.1) == []
    assert decoder.counters.rejected == {"no_fix": 2, "velocity_without_fix": 1}


def test_satellites_in_use_decide_a_fix_only_when_reported() -> None:
    """00 satellites in use is no fix (as gpsd); an empty field is not reported, so the quality
    field decides; ``min_satellites=0`` trusts the quality field alone (Furuno GL-GA's GGA always
    says 00 beside its GNS's 11)."""
    furuno_gga = "$GNGGA,120214.000,5957.0062,N,01100.6429,E,2,00,1.3,168.9,M,39.5,M,,*4D"
    assert fixes(NmeaDecoder(None).decode(furuno_gga, 0.0)) == []
    trusting = one_fix(NmeaDecoder(None, min_satellites=0).decode(furuno_gga, 0.0))
    assert trusting.fix_quality == 2 and trusting.satellites == 0
    unreported = one_fix(NmeaDecoder(None).decode(gga_with(sats=""), 0.0))
    assert unreported.satellites is None
    assert one_fix(NmeaDecoder(None, min_satellites=4).decode(gga_with(sats="04"), 0.0)).satellites == 4
    with pytest.raises(ValueError, match="min_satellites"):
        NmeaDecoder(None, min_satellites=-1)


def test_every_documented_reject_reason_has_a_concrete_line() -> None:
    assert {r for r, _, _ in REJECTED_LINES} == set(REJECT_REASONS)


def test_the_same_fields_are_accepted_when_valid() -> None:
    """The reject table's templates are themselves accepted (so each row isolates one defect)."""
    decoder = NmeaDecoder(UtmProjection(15, True))
    assert len(fixes(decoder.decode(gga_with(), 0.0))) == 1
    assert len(velocities(decoder.decode(rmc_with(), 0.0))) == 1
    assert decoder.counters.accepted == {"GGA": 1, "RMC": 1}


def test_a_rejected_rmc_does_not_change_the_remembered_date() -> None:
    decoder = NmeaDecoder(None)
    decoder.decode(rmc_with(date="170324"), 0.0)
    decoder.decode(rmc_with(date="181324"), 0.0)
    decoder.decode(rmc_with(date="190324", status="V"), 0.0)
    assert decoder.last_date == date(2024, 3, 17)


# ---------------------------------------------------------------------------------------------
# Framer
# ---------------------------------------------------------------------------------------------

GGA_LINE = format_gga(T0, 41.5749702, -93.75055864)
RMC_LINE = format_rmc(T0, 41.5749702, -93.75055864, 1.5, 92.3)


def test_framer_keeps_partial_lines_across_feeds() -> None:
    data = (GGA_LINE + "\r\n" + RMC_LINE + "\r\n").encode()
    for cut in range(len(data) + 1):
        framer = NmeaFramer()
        assert framer.feed(data[:cut]) + framer.feed(data[cut:]) == [GGA_LINE, RMC_LINE]
    framer = NmeaFramer()
    assert [line for b in data for line in framer.feed(bytes([b]))] == [GGA_LINE, RMC_LINE]
    assert framer.bytes_in == len(data) and framer.lines_out == 2 and framer.garbage_bytes == 0


def test_framer_counts_and_drops_garbage_and_nul_between_sentences() -> None:
    framer = NmeaFramer()
    out = framer.feed(b"foobar\r\n\x00\x00" + GGA_LINE.encode() + b"\r\n\x00\x00\x00junk")
    assert out == [GGA_LINE]
    assert framer.garbage_bytes == 6 + 2 + 3 + 4


def test_framer_passes_nul_inside_a_line_on_and_the_decoder_rejects_it() -> None:
    # NUL does not change an XOR checksum, so only the printable check stops this line.
    padded = GGA_LINE[:20] + "\x00\x00" + GGA_LINE[20:]
    [line] = NmeaFramer().feed(padded.encode() + b"\n")
    decoder = NmeaDecoder(None)
    assert decoder.decode(line, 0.0) == [] and decoder.counters.rejected == {"malformed": 1}


def test_framer_restarts_at_a_dollar_inside_a_line() -> None:
    framer = NmeaFramer()
    assert framer.feed(b"$" + GGA_LINE.encode() + b"\r\n") == [GGA_LINE]  # "$$GPGGA,..."
    assert framer.garbage_bytes == 1
    lost_end = "$GPGSA,A,1,,,,,"
    assert framer.feed((lost_end + RMC_LINE + "\r\n").encode()) == [RMC_LINE]
    assert framer.garbage_bytes == 1 + len(lost_end)


def test_framer_drops_overlong_lines_whole() -> None:
    framer = NmeaFramer(max_length=len(GGA_LINE))
    too_long = GGA_LINE + "X"
    out = framer.feed((too_long + "$GPGGA,inside\r\n" + GGA_LINE + "\r\n").encode())
    assert out == [GGA_LINE]  # the exact limit passes; the "$" past the limit did not restart
    assert framer.overlong_lines == 1
    out = framer.feed(too_long.encode()) + framer.feed(b"$GPHDT,1.0,T*") + framer.feed(b"00\r\n")
    assert out == [] and framer.overlong_lines == 2  # nor in a later feed
    default = NmeaFramer()
    assert default.feed(("$GPTXT," + "A" * 94 + "\r\n").encode()) == []  # 101 characters
    assert default.feed(("$GPTXT," + "A" * 93 + "\r\n").encode()) == ["$GPTXT," + "A" * 93]
    assert default.overlong_lines == 1


def test_framer_accepts_cr_only_lf_only_and_crlf_endings() -> None:
    for eol in (b"\r", b"\n", b"\r\n", b"\n\r", b"\r\r\n"):
        framer = NmeaFramer()
        assert framer.feed(GGA_LINE.encode() + eol + RMC_LINE.encode() + eol) == [GGA_LINE, RMC_LINE]
        assert framer.garbage_bytes == 0


def test_framer_rejects_lines_with_non_ascii_bytes() -> None:
    framer = NmeaFramer()
    bad = GGA_LINE.encode()[:30] + b"\xe9" + GGA_LINE.encode()[30:]
    assert framer.feed(bad + b"\r\n" + RMC_LINE.encode() + b"\r\n") == [RMC_LINE]
    assert framer.non_ascii_lines == 1


def test_framer_reset_forgets_the_partial_line() -> None:
    framer = NmeaFramer()
    framer.feed(GGA_LINE.encode()[:40])
    assert framer.pending == 40
    framer.reset()
    assert framer.feed(GGA_LINE.encode()[40:] + b"\r\n") == []


# ---------------------------------------------------------------------------------------------
# Properties
# ---------------------------------------------------------------------------------------------
#
# What the issue asks of bad input, each as a property over generated sentences: random bytes,
# truncation at every position, flipped bits (the checksum's included), fields out of range,
# empty fields, junk in numeric fields, very long lines.  Every decode is checked by
# ``decode_counted``: nothing raises past the decoder, and every line is either accepted or
# rejected with exactly one reason, counted once, with no sample.

NMEA_ALPHABET = b"$!*,.\r\n\x00GPNARMCVTHDZSE0123456789-"
SENTENCE_TYPES = ("GGA", "RMC", "VTG", "HDT", "ZDA")


def decode_counted(decoder: NmeaDecoder, line: str) -> list[GpsSample]:
    """``decoder.decode(line)``, checking the accounting of that one line."""
    accepted = dict(decoder.counters.accepted)
    rejected = dict(decoder.counters.rejected)
    samples = decoder.decode(line, 0.0)
    new_accepted = {k: n - accepted.get(k, 0) for k, n in decoder.counters.accepted.items()}
    new_rejected = {k: n - rejected.get(k, 0) for k, n in decoder.counters.rejected.items()}
    new_accepted = {k: n for k, n in new_accepted.items() if n}
    new_rejected = {k: n for k, n in new_rejected.items() if n}
    if new_rejected:
        [(reason, n)] = new_rejected.items()  # exactly one reason...
        assert n == 1 and not new_accepted and samples == [], (line, new_rejected, new_accepted, samples)
        assert reason in REJECT_REASONS
        last = decoder.counters.last_reject
        assert last is not None and last.reason == reason and last.line == line
        assert not last.detail.startswith("unexpected"), last  # a planned reject, not a caught crash
    else:
        assert len(new_accepted) == 1 and sum(new_accepted.values()) == 1, (line, new_accepted)
    return samples


def reject_reason(line: str, **options: object) -> str | None:
    """The reason a fresh decoder rejects ``line`` with (None: accepted)."""
    decoder = NmeaDecoder(None, **options)  # type: ignore[arg-type]
    decode_counted(decoder, line)
    return None if not decoder.counters.rejected else next(iter(decoder.counters.rejected))


def fields_of(line: str) -> list[str]:
    """``$GPGGA,a,b*HH`` -> ``["GPGGA", "a", "b"]``."""
    return line[1 : line.rindex("*")].split(",")


def with_fields(line: str, changes: dict[int, str]) -> str:
    """The sentence with some fields replaced, checksum recomputed."""
    fields = fields_of(line)
    for i, value in changes.items():
        fields[i] = value
    return with_checksum(",".join(fields))


def valid_sentence(kind: str, utc: datetime, lat: float, lon: float, speed: float, course: float) -> str:
    return {
        "GGA": lambda: format_gga(utc, lat, lon),
        "RMC": lambda: format_rmc(utc, lat, lon, speed, course),
        "VTG": lambda: format_vtg(speed, course),
        "HDT": lambda: format_hdt(course),
        "ZDA": lambda: format_zda(utc),
    }[kind]()


valid_sentences = st.builds(
    valid_sentence,
    st.sampled_from(SENTENCE_TYPES),
    utc_times,
    latitudes,
    longitudes,
    st.floats(min_value=0.0, max_value=60.0),
    st.floats(min_value=0.0, max_value=359.99),
)

# The fields (index in fields_of) each sentence needs for its sample; a GGA/RMC without one of
# its position fields, or a GGA without fix quality / an RMC without status, gives no fix.
POSITION_FIELDS = {"GGA": {2, 3, 4, 5, 6}, "RMC": {2, 3, 4, 5, 6}}
# Numeric fields the decoder reads (VTG's km/h only when knots is empty).
NUMERIC_FIELDS = {
    "GGA": (1, 2, 4, 6, 7, 8, 9),
    "RMC": (1, 3, 5, 7, 8, 9),
    "VTG": (1, 5),
    "HDT": (1,),
    "ZDA": (1, 2, 3, 4),
}


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.one_of(st.binary(max_size=64), st.lists(st.sampled_from(NMEA_ALPHABET), max_size=64).map(bytes)),
        max_size=8,
    )
)
def test_random_bytes_never_raise_and_frame_to_clean_lines(chunks: list[bytes]) -> None:
    framer = NmeaFramer(max_length=60)
    decoder = NmeaDecoder(UtmProjection(15, True))
    for chunk in chunks:
        for line in framer.feed(chunk):
            assert line[0] in "$!" and "\r" not in line and "\n" not in line
            assert len(line) <= 60 and line.isascii()
            for fix in fixes(decode_counted(decoder, line)):  # only from a sentence whose checksum holds
                star = line.rindex("*")
                assert int(line[star + 1 :], 16) == xor_checksum(line[1:star])
                assert -90.0 <= fix.latitude_deg <= 90.0 and -180.0 <= fix.longitude_deg <= 180.0
    assert framer.bytes_in == sum(len(c) for c in chunks)


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="$*,.0123456789ABCDEFGHNPRSTVWZ-", max_size=90))
def test_random_text_lines_never_raise(text: str) -> None:
    decoder = NmeaDecoder(None)
    for candidate in (text, "$GPGGA," + text, "$GPRMC," + text, "$GPVTG," + text):
        decode_counted(decoder, candidate)
        decode_counted(decoder, with_checksum(candidate.lstrip("$").replace("$", "").replace("*", "")))


def _only_hex_case_differs(original: str, flipped: str) -> bool:
    star = original.rindex("*")
    return original[:star] == flipped[:star] and original[star:].upper() == flipped[star:].upper()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lat=latitudes, lon=longitudes, utc=utc_times, kind=st.sampled_from(["GGA", "RMC"]))
def test_a_single_flipped_bit_is_never_accepted_as_a_different_fix(
    lat: float, lon: float, utc: datetime, kind: str
) -> None:
    line = format_gga(utc, lat, lon) if kind == "GGA" else format_rmc(utc, lat, lon, 2.0, 10.0)
    [original] = fixes(NmeaDecoder(None).decode(line, 0.0))
    raw = line.encode() + b"\r\n"
    for i in range(len(line)):
        for bit in range(8):
            flipped = bytearray(raw)
            flipped[i] ^= 1 << bit
            framer = NmeaFramer()
            decoder = NmeaDecoder(None)
            got = [s for out in framer.feed(bytes(flipped)) for s in fixes(decode_counted(decoder, out))]
            # Also straight into the decoder, bypassing the framer's own defences.
            direct = fixes(decode_counted(NmeaDecoder(None), flipped[:-2].decode("latin-1")))
            for fix in got + direct:
                assert same_values(fix) == same_values(original)
                assert _only_hex_case_differs(line, flipped[:-2].decode("latin-1"))


@settings(max_examples=60, deadline=None)
@given(line=valid_sentences)
def test_a_flipped_checksum_bit_is_rejected_as_bad_checksum_unless_it_only_changes_case(line: str) -> None:
    expected = with_a_fix().decode(line, 0.0)  # (a VTG needs a fix before it)
    star = line.rindex("*")
    for i in (star + 1, star + 2):
        for bit in range(8):
            flipped = bytearray(line.encode("latin-1"))
            flipped[i] ^= 1 << bit
            text = flipped.decode("latin-1")
            decoder = with_a_fix()
            samples = decode_counted(decoder, text)
            if _only_hex_case_differs(line, text):  # "*6d" for "*6D": the same checksum
                assert same_values(samples) == same_values(expected) and not decoder.counters.rejected
            else:
                assert decoder.counters.rejected == {"bad_checksum": 1}, (line, text)
            # Through the framer: non-ASCII is dropped there (counted), a "$" restarts the line.
            framer, framed = NmeaFramer(), with_a_fix()
            via_framer = [x for out in framer.feed(bytes(flipped) + b"\r\n") for x in decode_counted(framed, out)]
            assert same_values(via_framer) == same_values(expected if _only_hex_case_differs(line, text) else [])
            assert framer.lines_out + framer.non_ascii_lines >= 1


@settings(max_examples=60, deadline=None)
@given(line=valid_sentences)
def test_truncating_a_valid_sentence_anywhere_never_yields_a_sample(line: str) -> None:
    decoder = NmeaDecoder(None)
    for cut in range(len(line)):
        assert decode_counted(decoder, line[:cut]) == []
        assert NmeaFramer().feed(line[:cut].encode() + b"\r\n") in ([], [line[:cut]])
        # A sentence whose end was lost runs into the next one: the framer restarts there.
        framer = NmeaFramer()
        assert framer.feed((line[:cut] + line + "\r\n").encode()) == [line]
        assert framer.garbage_bytes == cut
    assert not decoder.counters.accepted
    assert decoder.counters.total_rejected == len(line)
    whole = with_a_fix()  # (a VTG needs a fix before it)
    samples = decode_counted(whole, line)
    assert whole.counters.accepted and (samples or line[3:6] == "ZDA")  # ZDA only sets the date


def out_of_range_fields() -> st.SearchStrategy[tuple[str, dict[int, str]]]:
    """(sentence type, fields to replace) with one value outside its domain, by the NMEA format."""
    minutes = st.integers(0, 5999999).map(lambda m: f"{m // 100000:02d}.{m % 100000:05d}")
    bad_minutes = st.integers(6000000, 9999999).map(lambda m: f"{m // 100000:02d}.{m % 100000:05d}")
    lat = st.one_of(
        st.builds(lambda d, m: f"{d:02d}{m}", st.integers(91, 99), minutes),  # latitude 91..99
        st.builds(lambda m: f"90{m}", minutes.filter(lambda m: float(m) > 0)),  # just past the pole
        st.builds(lambda d, m: f"{d:02d}{m}", st.integers(0, 89), bad_minutes),  # minutes >= 60
    )
    lon = st.one_of(
        st.builds(lambda d, m: f"{d:03d}{m}", st.integers(181, 999), minutes),
        st.builds(lambda m: f"180{m}", minutes.filter(lambda m: float(m) > 0)),
        st.builds(lambda d, m: f"{d:03d}{m}", st.integers(0, 179), bad_minutes),
    )
    hhmmss = st.one_of(
        st.builds(lambda h, rest: f"{h:02d}{rest}", st.integers(24, 99), st.just("0000.00")),  # hour 24+
        st.builds(lambda m: f"12{m:02d}00.00", st.integers(60, 99)),  # minute 60+
        st.builds(lambda s: f"1200{s:02d}.00", st.integers(61, 99)),  # second 61+ (60: a leap second)
    )
    ddmmyy = st.one_of(
        st.builds(lambda m: f"15{m:02d}24", st.one_of(st.just(0), st.integers(13, 99))),  # month 13
        st.builds(lambda d: f"{d:02d}0324", st.one_of(st.just(0), st.integers(32, 99))),  # day 32
    )
    negative = st.floats(min_value=-999.0, max_value=-0.001).map(lambda v: f"{v:.3f}")
    beyond_circle = st.floats(min_value=360.01, max_value=999.0).map(lambda v: f"{v:.2f}")
    return st.one_of(
        st.tuples(st.just("GGA"), lat.map(lambda v: {2: v})),
        st.tuples(st.just("GGA"), lon.map(lambda v: {4: v})),
        st.tuples(st.just("GGA"), hhmmss.map(lambda v: {1: v})),
        st.tuples(st.just("GGA"), st.integers(10, 99).map(lambda q: {6: str(q)})),  # fix quality > 9
        st.tuples(st.just("GGA"), st.integers(1, 99).map(lambda n: {7: f"-{n}"})),  # satellites
        st.tuples(st.just("GGA"), negative.map(lambda v: {8: v})),  # HDOP
        st.tuples(st.just("RMC"), lat.map(lambda v: {3: v})),
        st.tuples(st.just("RMC"), lon.map(lambda v: {5: v})),
        st.tuples(st.just("RMC"), hhmmss.map(lambda v: {1: v})),
        st.tuples(st.just("RMC"), ddmmyy.map(lambda v: {9: v})),
        st.tuples(st.just("RMC"), negative.map(lambda v: {7: v})),  # speed
        st.tuples(st.just("RMC"), beyond_circle.map(lambda v: {8: v})),  # course
        st.tuples(st.just("VTG"), beyond_circle.map(lambda v: {1: v})),
        st.tuples(st.just("VTG"), negative.map(lambda v: {5: v})),
        st.tuples(st.just("HDT"), st.one_of(beyond_circle, negative).map(lambda v: {1: v})),
        st.tuples(st.just("ZDA"), hhmmss.map(lambda v: {1: v})),
        st.tuples(st.just("ZDA"), st.one_of(st.just(0), st.integers(13, 99)).map(lambda m: {3: f"{m:02d}"})),
        st.tuples(st.just("ZDA"), st.one_of(st.just(0), st.integers(32, 99)).map(lambda d: {2: f"{d:02d}"})),
    )


@settings(max_examples=300, deadline=None)
@given(change=out_of_range_fields(), utc=utc_times, lat=latitudes, lon=longitudes)
def test_a_field_out_of_range_is_rejected_as_out_of_range(
    change: tuple[str, dict[int, str]], utc: datetime, lat: float, lon: float
) -> None:
    kind, fields = change
    line = with_fields(valid_sentence(kind, utc, lat, lon, 2.0, 10.0), fields)
    assert reject_reason(line) == "out_of_range", line


@settings(max_examples=300, deadline=None)
@given(line=valid_sentences, data=st.data())
def test_empty_fields_never_give_a_fix_without_a_position(line: str, data: st.DataObject) -> None:
    kind = line[3:6]
    n = len(fields_of(line))
    blank = data.draw(st.sets(st.integers(1, n - 1), min_size=1), label="blanked fields")
    blanked = with_fields(line, dict.fromkeys(blank, ""))
    decoder = NmeaDecoder(None)
    samples = decode_counted(decoder, blanked)
    if blank & POSITION_FIELDS.get(kind, set()):
        assert not fixes(samples), blanked
    if kind == "HDT" and 1 in blank:
        assert decoder.counters.rejected == {"empty": 1}  # "$GPHDT,,T"
    if kind == "VTG" and {5, 7} <= blank:
        assert samples == []
    if kind == "ZDA" and blank & {1, 2, 3, 4}:
        assert decoder.counters.rejected == {"empty": 1}


@settings(max_examples=300, deadline=None)
@given(
    line=valid_sentences,
    data=st.data(),
    junk=st.text(alphabet="0123456789.eEnaiNfx -", min_size=1, max_size=10).filter(
        lambda t: re.search(r"[a-zA-Z ]", t) is not None
    ),
)
def test_junk_in_a_numeric_field_is_rejected_as_malformed(line: str, data: st.DataObject, junk: str) -> None:
    index = data.draw(st.sampled_from(NUMERIC_FIELDS[line[3:6]]), label="field")
    changed = with_fields(line, {index: junk})  # "nan", "1e3", "12a4", "4 5"...
    assert reject_reason(changed) == "malformed", changed


@settings(max_examples=100, deadline=None)
@given(line=valid_sentences, extra=st.integers(1, 200), next_line=valid_sentences)
def test_very_long_lines_are_dropped_whole_and_the_next_sentence_survives(
    line: str, extra: int, next_line: str
) -> None:
    # Six more fields than any layout has, the last one long: straight into the decoder it is
    # a wrong field count; in the framer, past max_length, it is dropped whole and counted.
    long_line = with_checksum(",".join(fields_of(line)) + ",9" * 6 + "9" * extra)
    assert reject_reason(long_line) == "malformed"
    framer = NmeaFramer(max_length=len(line))
    out = framer.feed((long_line + "\r\n" + next_line + "\r\n").encode())
    fits = len(next_line) <= len(line)
    assert out == ([next_line] if fits else []) and framer.overlong_lines == (1 if fits else 2)
    default = NmeaFramer()
    huge = "$GPTXT," + "A" * (100 + extra) + "*00"
    assert default.feed((huge + "\r\n" + next_line + "\r\n").encode()) == [next_line]
    assert default.overlong_lines == 1 and default.lines_out == 1


# ---------------------------------------------------------------------------------------------
# The real corpus: gpsd's regression logs (see the module docstring and SOURCES.md).  Reading a
# log (comment lines, logger prefixes) is hil/record/check_nmea.py's; the comparison with gpsd's
# .chk files is tests/test_check_nmea.py's.
# ---------------------------------------------------------------------------------------------


def corpus_logs() -> list[Path]:
    return sorted(NMEA_CORPUS.glob("*.log"))


def log_bytes(path: Path) -> bytes:
    """The receiver bytes of a log, without gpsd's ``#`` header (Name, Chipset, Date...)."""
    return read_capture(path).data


def has_valid_fix_sentence(data: bytes) -> bool:
    """Independent of the decoder: a GGA with quality > 0 or an RMC with status A, checksum valid."""
    for raw in re.split(rb"[\r\n]+", data):
        m = re.search(
            rb"\$(..(?:GGA,[^,]*,\d[\d.]*,[NS],\d[\d.]*,[EW],[1-9]|RMC,[^,]*,A,\d)[^*$]*)\*([0-9A-Fa-f]{2})$",
            raw,
        )
        if m and xor_checksum(m[1].decode()) == int(m[2], 16):
            return True
    return False


def decode_log(path: Path, chunk: int = 7) -> tuple[NmeaFramer, NmeaDecoder, list[tuple[str, list]]]:
    """Feed the log in ``chunk``-byte pieces (sentences cut anywhere), decoding every line."""
    framer = NmeaFramer()
    decoder = NmeaDecoder(None)
    data = log_bytes(path)
    results = []
    for i in range(0, len(data), chunk):
        for line in framer.feed(data[i : i + chunk]):
            before = decoder.counters.total_rejected
            samples = decoder.decode(line, 0.0)
            if decoder.counters.total_rejected != before:
                last = decoder.counters.last_reject
                assert last is not None and not last.detail.startswith("unexpected"), (path.name, last)
            results.append((line, samples))
    return framer, decoder, results


@pytest.mark.parametrize("path", corpus_logs(), ids=lambda p: p.name)
def test_corpus_log_decodes_without_exception_and_yields_fixes(path: Path) -> None:
    framer, decoder, results = decode_log(path)
    n_fixes = sum(len(fixes(samples)) for _, samples in results)
    assert framer.lines_out == len(results) > 0
    if has_valid_fix_sentence(log_bytes(path)):
        assert n_fixes >= 1, (path.name, decoder.counters)
    for fix in (f for _, samples in results for f in fixes(samples)):
        assert -90.0 <= fix.latitude_deg <= 90.0 and -180.0 <= fix.longitude_deg <= 180.0


@pytest.mark.parametrize("path", corpus_logs(), ids=lambda p: p.name)
def test_corpus_log_decodes_the_same_fed_in_pieces_or_line_by_line(path: Path) -> None:
    """The framer's partial-line state across feeds changes nothing (7-byte pieces vs lines)."""
    _, pieces, results = decode_log(path)
    whole = decode_capture(read_capture(path))
    assert [line for line, _ in results] == [s.text for s in whole.sentences]
    assert same_values([samples for _, samples in results]) == same_values([list(s.samples) for s in whole.sentences])
    assert pieces.counters.rejected == whole.decoder.counters.rejected


def test_corpus_is_present() -> None:
    assert len(corpus_logs()) >= 10


def test_corpus_known_defects_get_the_right_reasons() -> None:
    """What the gpsd logs hold on purpose: firefly-II's GGAs carry wrong checksums (gpsd drops
    them too), gp-320fw's cold boot has glued, truncated and NUL-padded lines."""
    _, firefly, _ = decode_log(NMEA_CORPUS / "firefly-II.log")
    assert firefly.counters.rejected["bad_checksum"] == 23 and "GGA" not in firefly.counters.accepted
    assert firefly.counters.accepted["RMC"] == 23  # so RMC supplies the fixes
    framer, coldboot, _ = decode_log(NMEA_CORPUS / "gp-320fw-2019-04-07-coldboot.log")
    assert framer.overlong_lines >= 1 and framer.garbage_bytes > 0
    for reason in ("bad_checksum", "no_checksum", "no_fix", "malformed"):
        assert coldboot.counters.rejected[reason] >= 1, (reason, coldboot.counters)
    st_framer, _, _ = decode_log(NMEA_CORPUS / "st-teseo-liv4f.log")
    assert st_framer.garbage_bytes > 0  # its "$$" leaders


def test_ardusub_log_empty_hdt_is_rejected_as_empty() -> None:
    """nmea_log.txt: a logger's text lines; the NMEA is after ' - '. Its HDTs are '$GPHDT,,*4F'."""
    decoded = decode_capture(read_capture(NMEA_CORPUS / "nmea_log.txt"))
    counters = decoded.decoder.counters
    n_fix = sum(len(fixes(list(s.samples))) for s in decoded.sentences)
    assert counters.rejected == {"empty": 129}
    assert {s.text for s in decoded.sentences if not s.accepted} == {"$GPHDT,,*4F"}
    assert counters.accepted == {"RMC": 129, "GGA": 16} and n_fix >= 10


# -- common.geo: the utm package's formulas on floats ---------------------------------------


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-80.0, 84.0),
    st.floats(-180.0, 180.0),
    st.integers(1, 60),
    st.booleans(),
)
def test_utm_projection_gives_the_utm_packages_results_bit_for_bit(lat, lon, zone, northern):
    import utm

    p = UtmProjection(zone, northern)
    e, n, _, _ = utm.from_latlon(lat, lon, force_zone_number=zone, force_northern=northern)
    x, y = p.to_xy(lat, lon)
    assert (x, y) == (float(e), float(n))
    back = utm.to_latlon(x, y, zone, northern=northern, strict=False)
    assert p.to_latlon(x, y) == (float(back[0]), float(back[1]))


def _varied_points() -> list[tuple[float, float]]:
    """Anywhere in the UTM range, each zone's edges (both sides), the equator, the range's ends, Norway's
    32V and Svalbard's 31X-37X (whose zones utm.from_latlon picks differently)."""
    import random

    rng = random.Random(16)
    pts = [(rng.uniform(-80.0, 84.0), rng.uniform(-180.0, 180.0)) for _ in range(3000)]
    for zone in range(61):
        edge = -180.0 + 6.0 * zone
        for d in (0.0, 1e-9, -1e-9, 1e-4, -1e-4, 0.5, -0.5, 3.0, -3.0):
            if -180.0 <= edge + d <= 180.0:
                pts.append((rng.uniform(-80.0, 84.0), edge + d))
    pts += [(lat, rng.uniform(-180.0, 180.0)) for lat in (0.0, 1e-12, -1e-12, 84.0, -80.0, 56.0, 64.0, 72.0)]
    pts += [(rng.uniform(56.0, 64.0), rng.uniform(0.0, 12.0)) for _ in range(300)]
    pts += [(rng.uniform(72.0, 84.0), rng.uniform(0.0, 42.0)) for _ in range(300)]
    return pts


def test_utm_projection_fast_path_is_utm_bit_for_bit_on_varied_points() -> None:
    # common.geo's fast path (utm's formulas on floats, per-zone constants) against utm itself: the point's
    # own zone and hemisphere, and zones the run keeps fixed while the boat is elsewhere (a neighbour, far).
    import utm

    n = 0
    for lat, lon in _varied_points():
        _, _, own_zone, _ = utm.from_latlon(lat, lon)
        for zone in {int(own_zone), int(own_zone) % 60 + 1, (int(own_zone) + 29) % 60 + 1}:
            for northern in (True, False):
                e, north, _, _ = utm.from_latlon(lat, lon, force_zone_number=zone, force_northern=northern)
                assert UtmProjection(zone, northern).to_xy(lat, lon) == (float(e), float(north)), (lat, lon, zone)
                n += 1
    assert n > 20000


def test_the_folded_xor_is_the_xor_of_the_bytes() -> None:
    import random

    from drivers.nmea import _xor_of_bytes

    rng = random.Random(3)
    for size in [*range(0, 140), 255, 256, 1000]:
        for _ in range(20):
            data = bytes(rng.randrange(256) for _ in range(size))
            assert _xor_of_bytes(data) == reduce(operator.xor, data, 0)


# ---------------------------------------------------------------------------------------------
# The GGA fast path (drivers.nmea._GGA_FAST, NmeaDecoder._gga_fast) against the careful path: the
# same samples, counters, last reject and decoder state line by line, and the unusual lines the
# careful way.
# ---------------------------------------------------------------------------------------------



def _decoder_state(d: NmeaDecoder) -> tuple[object, ...]:
    c = d.counters
    last = c.last_reject and (c.last_reject.reason, c.last_reject.detail, c.last_reject.line, c.last_reject.t)
    return (dict(c.accepted), dict(c.rejected), c.duplicates, last, d._seen_position_sentence,
            d._last_fix_epoch, d._xy_key, d._xy_value, d.last_date)


def _both_ways(lines: list[str], **options: object) -> tuple[list, list, int]:
    """Decode ``lines`` with the fast path and without it, each on its own two decoders (a projection,
    None): the samples and the decoder's state after every decode, both ways, and how many decodes
    went the fast way (its checksum held)."""
    projection = UtmProjection.for_origin(41.57, -93.75)
    runs, taken = [], []
    for fast in (True, False):
        decoders = [NmeaDecoder(p, fast_gga=fast, **options) for p in (projection, None)]  # type: ignore[arg-type]
        runs.append([(d.decode(line, 0.1 * k), _decoder_state(d))
                     for k, line in enumerate(lines) for d in decoders])
        taken.append(sum(d.fast_gga_lines for d in decoders))
    assert taken[1] == 0
    return runs[0], runs[1], taken[0]


def _receiver_ggas() -> list[str]:
    """Valid GGAs in the shapes receivers send (formatted and hand-written): all of the fast path's shape."""
    import random

    rng = random.Random(16)
    out = []
    for k in range(400):
        out.append(format_gga(
            T0 + timedelta(seconds=0.1 * k + rng.choice((0.0, 0.004))), rng.uniform(-80.0, 84.0),
            rng.uniform(-180.0, 180.0), fix_quality=rng.choice((1, 2, 4, 5, 6, 9)),
            satellites=rng.choice((0, 3, 12)),
            hdop=rng.choice((0.0, 0.9, 2.5, 12.0)), altitude_m=rng.uniform(-50.0, 3000.0),
            geoid_separation_m=rng.uniform(-40.0, 40.0), talker=rng.choice(("GP", "GN", "GL", "BD", "II")),
            decimals=rng.choice((0, 1, 4, 5, 7, 10)),
        ))
    out += [
        PYNMEA2_GGA,  # 14 fields, a station id
        with_checksum("GPGGA,094959,5250.8776,N,00518.5177,E,1,12,0.60,-4,M,47,M,,"),  # no decimals (gpsd's)
        with_checksum("GPGGA,120218.000,5957.0062,N,01100.6429,E,2,00,1.3,168.9,M,39.4,M"),  # 13 fields
        with_checksum("GPGGA,235960.00,0000.00000,S,00000.00000,W,1,,,,M,,M,,"),  # leap second, empty fields
        with_checksum("GPGGA,120000.00,9000.0,N,18000.0,E,1,08,.9,+1.,M,0.0,M,,"),
        with_checksum("GPGGA,120000,4159.99999,N,09359.9,W,1,08,9.,12,M,a~ \"#%&'()+-/:;<=>?@[]^_`{|},M,,"),
    ]
    out.append(out[0][:-2] + out[0][-2:].lower())  # a lowercase checksum
    return out


def test_the_gga_fast_path_gives_what_the_careful_path_gives() -> None:
    """With dates (RMC, ZDA, midnights), a GNS of the same epoch before and after, repeated positions."""
    lines = []
    for k, gga in enumerate(_receiver_ggas()):
        if k % 9 == 0:
            lines.append(format_zda(T0 + timedelta(hours=k % 30)))
        if k % 7 == 0:
            lines.append(format_rmc(T0, 41.6, -93.7, 1.0, 90.0))
        f = fields_of(gga)
        gns = with_checksum(",".join([f[0][:2] + "GNS", *f[1:6], "AA", *f[7:10], f[11], "", ""]))
        lines += ([gns, gga], [gga, gga], [gga, gns], [gga], [gga])[k % 5]
    for options in ({}, {"min_fix_quality": 2, "max_hdop": 2.0, "min_satellites": 4}, {"min_satellites": 0}):
        fast, careful, taken = _both_ways(lines, **options)
        assert same_values(fast) == same_values(careful)
        assert taken >= 2 * len(_receiver_ggas())  # every GGA, by both decoders, went the fast way
    assert sum(len(fixes(samples)) for samples, _ in fast) > 500


def test_a_fast_path_line_refused_by_a_shared_check_gets_the_careful_reason() -> None:
    """Lines of the fast path's shape whose values ``_degrees``, ``_seconds`` or ``_fix`` refuse."""
    good = with_checksum("GPGGA,120000.00,4130.0,N,09345.0,W,2,08,0.9,1.0,M,0.0,M,,")
    changes = [{1: "240000.00"}, {1: "126000"}, {1: "120061.00"}, {2: "4160.0"}, {2: "9100.0"},
               {4: "18100.0"}, {4: "09360.0"}, {7: "00"}, {7: "02"}, {8: "9.9"}, {6: "1"}, {2: "8500.0"}]
    lines = [with_fields(good, c) for c in changes]
    fast, careful, taken = _both_ways(lines, min_fix_quality=2, max_hdop=5.0, min_satellites=4)
    assert same_values(fast) == same_values(careful) and taken == 2 * len(lines)  # each line, by both decoders
    reasons = [state[3][:2] for _, state in careful[::2]]  # the decoder with a projection
    assert reasons[0] == ("out_of_range", "time '240000.00' is not a time of day")
    assert reasons[3] == ("out_of_range", "latitude '4160.0' has minutes >= 60")
    assert reasons[5] == ("out_of_range", "longitude '18100.0' is beyond 180 deg")
    assert [r for r, _ in reasons[7:]] == ["no_fix", *["low_quality"] * 3, "out_of_range"]


UNUSUAL_GGAS = [
    "GPGGA,120000.,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,",  # '00.': _TIME_RE wants a digit after the dot
    "GPGGA,,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,",  # no time: a fix without receiver time
    "GPGGA,120000.00,04130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,",  # three latitude degree digits
    "GPGGA,120000.00,4130.0,N,9345.0,W,1,08,0.9,1.0,M,0.0,M,,",  # two longitude degree digits
    "GPGGA,120000.00,,,,,0,00,99.99,,,,,,",  # no fix
    "GPGGA,120000.00,4130.0,N,09345.0,W,01,08,0.9,1.0,M,0.0,M,,",
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,+0.9,1.0,M,0.0,M,,",
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,-0.0,1.0,M,0.0,M,,",
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,,F,0.0,M,,",  # no altitude, another unit
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,F,0.0,M,,",
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1e3,M,0.0,M,,",
    "GPGGA,120000.00,4130.0,n,09345.0,W,1,08,0.9,1.0,M,0.0,M,,",
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,,",  # 15 fields
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M",  # 12
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,\t",
    "PGGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,",  # proprietary
    "gpGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,",
    "GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,\x7f",
]


def test_unusual_ggas_take_the_careful_path() -> None:
    import drivers.nmea as nmea

    good = with_checksum("GPGGA,120000.00,4130.0,N,09345.0,W,1,08,0.9,1.0,M,0.0,M,,")
    lines = [f"${body}*{xor_checksum(body):02X}" for body in UNUSUAL_GGAS]
    lines += [
        good + "\r\n", good[:-1] + ("0" if good[-1] != "0" else "1"), good[: good.rindex("*")],
        "!" + good[1:], " " + good, good + "*" + good[-2:], good[:-2] + "4g",
        "$GPGGA,12\uff10000.00" + good[16:],  # a non-ASCII digit
    ]
    for line in lines:
        match = nmea._GGA_FAST.fullmatch(line)
        assert match is None or xor_checksum(match[1]) != int(match[match.lastindex], 16), line
    fast, careful, taken = _both_ways(lines)
    assert same_values(fast) == same_values(careful) and taken == 0
    reasons = [state[3] and state[3][0] for _, state in careful[::2]]
    assert reasons[0] == "malformed" and reasons[4] == "no_fix" and reasons[15] == "unsupported"
    assert one_fix(careful[2][0]).receiver_time is None  # the fix without a time, the careful way
    assert one_fix(careful[2 * len(UNUSUAL_GGAS)][0])  # the line end: accepted, the careful way


def test_the_fast_paths_free_field_is_printable_ascii_without_reserved_characters() -> None:
    from drivers.nmea import _FREE_FIELD

    free = re.compile(_FREE_FIELD)
    for c in map(chr, range(0x200)):
        printable = c.isascii() and c.isprintable() and c not in ",!$*"
        assert (free.fullmatch(c) is not None) == printable, repr(c)
