"""Tests of drivers/gyro.py: MAVLink IMU messages decoded with pymavlink, the $GYR line protocol,
FRD -> ENU sign, message loss, the driver on a byte link, and the bias estimator.

MAVLink units come from pymavlink's generated dialect (``fieldunits_by_name``, built from
common.xml): HIGHRES_IMU.zgyro rad/s (float), SCALED_IMU*.zgyro mrad/s (int16), RAW_IMU.zgyro
raw sensor units.  Body axes FRD (z down), so a CCW (ENU z-up) yaw rate of +0.1 rad/s is
zgyro = -0.1.  Messages are packed by pymavlink itself (``MAVLink.send`` into a buffer, which
also advances the sequence number as a real sender does); MAVLink v1 frames come from
pymavlink's separate v1.0 dialect.  Line-protocol checksums are computed here with a plain
XOR loop, independently of drivers.nmea.
"""

from __future__ import annotations

import math
import os
import select
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v10 import common as mavlink1
from pymavlink.dialects.v20 import common as mavlink

from drivers.gyro import (
    ARDUPILOT_RAW_IMU_SCALE_RAD_S,
    GyroBiasEstimator,
    GyroDriver,
    LineGyroCodec,
    MavlinkGyroCodec,
    encode_highres_imu,
    format_gyr_line,
)
from drivers.ports import CONNECTING, OK
from common.signals import GyroSample
from drivers.transports import MemoryByteLink

FAST = settings(max_examples=60, deadline=None)


class Wire:
    """A pymavlink sender whose ``send`` appends to a buffer: pymavlink packs, CRCs and sequences."""

    def __init__(self, system: int = 1, component: int = 1, dialect=mavlink) -> None:
        self.buf = bytearray()
        self.mav = dialect.MAVLink(self, srcSystem=system, srcComponent=component)

    def write(self, data: bytes) -> None:
        self.buf += data

    def send(self, msg, v1: bool = False) -> bytes:
        start = len(self.buf)
        if v1:
            self.mav.send(msg, force_mavlink1=True)
        else:
            self.mav.send(msg)
        return bytes(self.buf[start:])

    def highres(self, zgyro: float, time_usec: int = 1000, fields_updated: int = 0b111111, v1: bool = False) -> bytes:
        return self.send(
            self.mav.highres_imu_encode(time_usec, 0, 0, -9.8, 0, 0, zgyro, 0, 0, 0, 1013.0, 0, 0, 20.0, fields_updated),
            v1,
        )

    def scaled(self, zgyro_mrad_s: int, time_boot_ms: int = 1000, which: str = "scaled_imu") -> bytes:
        enc = getattr(self.mav, f"{which}_encode")
        return self.send(enc(time_boot_ms, 0, 0, -1000, 0, 0, zgyro_mrad_s, 0, 0, 0))

    def raw(self, zgyro: int, time_usec: int = 5_000_000) -> bytes:
        return self.send(self.mav.raw_imu_encode(time_usec, 0, 0, 0, 0, 0, zgyro, 0, 0, 0))

    def heartbeat(self) -> bytes:
        return self.send(self.mav.heartbeat_encode(1, 3, 0, 0, 4))

    def attitude(self) -> bytes:
        return self.send(self.mav.attitude_encode(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0))


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def xor_checksum(body: str) -> int:
    c = 0
    for b in body.encode("ascii"):
        c ^= b
    return c


def gyr(body: str, hh: str | None = None, end: bytes = b"\r\n") -> bytes:
    """A line with its checksum computed here (or the given ``hh``)."""
    return f"${body}*{xor_checksum(body):02X}".encode() + end if hh is None else f"${body}*{hh}".encode() + end


# ------------------------------------------------------------------------------------------
# MAVLink: units and scale of each IMU message, against pymavlink's dialect
# ------------------------------------------------------------------------------------------

UNIT_RAD_S = {"rad/s": 1.0, "mrad/s": 1e-3}


@pytest.mark.parametrize(
    "name,zgyro",
    [("HIGHRES_IMU", -0.375), ("SCALED_IMU", 250), ("SCALED_IMU2", -1234), ("SCALED_IMU3", 12345)],
)
def test_zgyro_is_scaled_by_the_unit_common_xml_gives_and_negated_frd_to_enu(name, zgyro):
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    unit = cls.fieldunits_by_name["zgyro"]
    w = Wire()
    data = w.highres(zgyro) if name == "HIGHRES_IMU" else w.scaled(zgyro, which=name.lower())
    (s,) = MavlinkGyroCodec().decode(data, 3.0)
    assert s.yaw_rate == pytest.approx(-zgyro * UNIT_RAD_S[unit], rel=1e-12)
    assert s.t == 3.0


def test_highres_imu_round_trip_ccw_plus_0_1_comes_back_plus_0_1():
    data = encode_highres_imu(Wire().mav, 1_234_567, 0.1)
    (s,) = MavlinkGyroCodec().decode(data, 2.0)
    assert s.yaw_rate == f32(0.1)  # float32 on the wire
    assert s.device_time_s == pytest.approx(1.234567, abs=1e-12)


def test_highres_imu_wire_zgyro_is_minus_yaw_rate_frd():
    (m,) = mavlink.MAVLink(None).parse_buffer(encode_highres_imu(Wire().mav, 0, 0.1))
    assert m.get_type() == "HIGHRES_IMU"
    assert m.zgyro == f32(-0.1)
    assert m.fields_updated & 32  # HIGHRES_IMU_UPDATED_ZGYRO


def test_encode_highres_imu_advances_the_sequence_as_mavlink_send_does():
    mav = Wire().mav
    parser = mavlink.MAVLink(None)
    seqs = [parser.parse_buffer(encode_highres_imu(mav, k, 0.0))[0].get_seq() for k in range(258)]
    assert seqs[:3] == [0, 1, 2] and seqs[255:] == [255, 0, 1]


@pytest.mark.parametrize("rate", [-1.5, -0.001, 0.0, 0.25, 3.0])
def test_highres_imu_round_trip_is_float32_exact(rate):
    (s,) = MavlinkGyroCodec().decode(encode_highres_imu(Wire().mav, 10, rate), 0.0)
    assert s.yaw_rate == f32(rate)


def test_scaled_imu_device_time_from_time_boot_ms():
    (s,) = MavlinkGyroCodec().decode(Wire().scaled(100, time_boot_ms=2500), 0.0)
    assert s.yaw_rate == pytest.approx(-0.1, abs=1e-12)
    assert s.device_time_s == pytest.approx(2.5)


def test_raw_imu_without_a_scale_is_rejected():
    codec = MavlinkGyroCodec()
    assert codec.decode(Wire().raw(100), 0.0) == []
    assert codec.rejected == {"raw_imu_without_scale": 1}


def test_raw_imu_with_a_scale_uses_it_and_ardupilot_scale_is_mrad_s():
    codec = MavlinkGyroCodec(raw_scale_rad_s=0.002)
    (s,) = codec.decode(Wire().raw(100, time_usec=7_000_000), 0.0)
    assert s.yaw_rate == pytest.approx(-0.2, abs=1e-12)
    assert s.device_time_s == pytest.approx(7.0)
    # ArduPilot's RAW_IMU equals its SCALED_IMU (common.xml): the same counts, the same rate
    w = Wire()
    (a,) = MavlinkGyroCodec(raw_scale_rad_s=ARDUPILOT_RAW_IMU_SCALE_RAD_S).decode(w.raw(-321), 0.0)
    (b,) = MavlinkGyroCodec().decode(w.scaled(-321), 0.0)
    assert a.yaw_rate == pytest.approx(b.yaw_rate, abs=1e-15) == pytest.approx(0.321)


@pytest.mark.parametrize("bad", [0.0, -1e-3, float("nan"), float("inf")])
def test_raw_scale_must_be_positive(bad):
    with pytest.raises(ValueError, match="raw_scale_rad_s"):
        MavlinkGyroCodec(raw_scale_rad_s=bad)


def test_highres_imu_without_the_zgyro_updated_bit_gives_no_sample():
    w = Wire()
    codec = MavlinkGyroCodec()
    assert codec.decode(w.highres(0.5, fields_updated=0b011111), 0.0) == []  # bit 5 (32) clear
    assert codec.rejected == {"zgyro_not_updated": 1}
    (s,) = codec.decode(w.highres(0.5, fields_updated=32), 0.0)
    assert s.yaw_rate == -0.5


def test_implausible_rate_is_rejected_out_of_range():
    codec = MavlinkGyroCodec()
    assert codec.decode(encode_highres_imu(Wire().mav, 0, 25.0), 0.0) == []
    assert codec.decode(encode_highres_imu(Wire().mav, 0, float("nan")), 0.0) == []
    assert codec.rejected == {"out_of_range": 2}


# ------------------------------------------------------------------------------------------
# MAVLink: framing v1/v2, interleaved messages, corruption, loss
# ------------------------------------------------------------------------------------------


def test_mavlink_v1_and_v2_frames_of_one_sender_mixed_all_decode_in_order():
    w = Wire()
    a = w.highres(-0.1, time_usec=1, v1=True)
    b = w.highres(-0.2, time_usec=2)
    c = w.highres(-0.3, time_usec=3, v1=True)
    assert (a[0], b[0], c[0]) == (0xFE, 0xFD, 0xFE)  # STX of MAVLink 1 and 2
    codec = MavlinkGyroCodec()
    out = codec.decode(a + b + c, 0.0)
    assert [s.yaw_rate for s in out] == [f32(0.1), f32(0.2), f32(0.3)]
    assert [s.device_time_s for s in out] == pytest.approx([1e-6, 2e-6, 3e-6])
    assert codec.lost_messages == 0 and codec.sequence_resets == 0
    assert codec.rejected == {}


def test_mavlink_v1_frames_from_the_v1_0_dialect_decode():
    v1 = Wire(dialect=mavlink1)
    data = v1.highres(-0.125, time_usec=9) + v1.heartbeat() + v1.highres(0.5, time_usec=10)
    assert data[0] == 0xFE
    codec = MavlinkGyroCodec()
    out = codec.decode(data, 0.0)
    assert [s.yaw_rate for s in out] == [0.125, -0.5]
    assert [s.device_time_s for s in out] == [pytest.approx(9e-6), pytest.approx(1e-5)]
    assert codec.other_messages == 1 and codec.lost_messages == 0
    (s,) = MavlinkGyroCodec().decode(Wire(dialect=mavlink1).scaled(-40), 0.0)
    assert s.yaw_rate == pytest.approx(0.04)


def test_a_second_imu_message_type_of_the_same_board_is_another_stream():
    w = Wire()
    codec = MavlinkGyroCodec()
    out = codec.decode(w.highres(-0.1) + w.scaled(300) + w.highres(-0.3), 0.0)
    assert [s.yaw_rate for s in out] == [f32(0.1), f32(0.3)]
    assert codec.stream == (1, 1, "HIGHRES_IMU", 0)
    assert codec.other_imu_messages == 1


def test_heartbeat_and_attitude_interleaved_are_counted_not_sampled():
    w = Wire()
    data = w.heartbeat() + w.highres(0.01) + w.attitude() + w.highres(0.02) + w.heartbeat()
    codec = MavlinkGyroCodec()
    out = codec.decode(data, 0.0)
    assert [s.yaw_rate for s in out] == [f32(-0.01), f32(-0.02)]
    assert codec.other_messages == 3
    assert codec.rejected == {} and codec.lost_messages == 0


def test_corrupted_crc_is_rejected_counted_and_the_message_is_lost():
    w = Wire()
    first = w.highres(0.1, time_usec=1)
    bad = bytearray(w.highres(0.2, time_usec=2))
    bad[-1] ^= 0x01  # CRC byte
    third = w.highres(0.3, time_usec=3)
    codec = MavlinkGyroCodec()
    out = codec.decode(first + bytes(bad) + third, 0.0)
    assert [s.device_time_s for s in out] == [1e-6, 3e-6]
    assert codec.rejected == {"bad_crc": 1}
    assert codec.lost_messages == 1  # sequence 0, (1 dropped), 2


def test_corrupted_payload_byte_is_counted_bad_crc_and_next_message_still_decodes():
    w = Wire()
    first = bytearray(w.highres(0.1, time_usec=1))
    first[20] ^= 0xFF  # inside the payload
    second = w.highres(0.2, time_usec=2)
    codec = MavlinkGyroCodec()
    out = codec.decode(bytes(first) + second, 0.0)
    assert [s.device_time_s for s in out] == [pytest.approx(2e-6)]
    assert codec.rejected.get("bad_crc") == 1


def test_every_single_corrupted_byte_never_yields_a_sample():
    good = encode_highres_imu(Wire().mav, 42, 0.3)
    for i in range(len(good)):
        for flip in (0x01, 0x80):
            bad = bytearray(good)
            bad[i] ^= flip
            codec = MavlinkGyroCodec()
            assert codec.decode(bytes(bad), 0.0) == [], f"byte {i} ^ {flip:#x} gave a sample"


def test_unknown_message_id_is_rejected_by_reason():
    w = Wire()
    frame = bytearray(w.heartbeat())
    frame[7:10] = (60000).to_bytes(3, "little")  # MAVLink 2 msgid field: an id common.xml does not define
    codec = MavlinkGyroCodec()
    assert len(codec.decode(bytes(frame) + w.highres(0.1), 0.0)) == 1
    assert codec.rejected == {"unknown_message": 1}
    assert codec.other_messages == 0


def test_garbage_between_messages_is_counted_and_skipped():
    w = Wire()
    codec = MavlinkGyroCodec()
    out = codec.decode(b"hello" + w.highres(0.1) + b"\x00\x01\x02" + w.highres(0.2), 0.0)
    assert len(out) == 2
    assert codec.rejected == {"garbage": 2}


def test_lost_messages_counted_from_the_sequence_across_its_wrap():
    w = Wire()
    frames = [w.highres(0.001 * (k % 7), time_usec=k) for k in range(600)]
    dropped = {3, 4, 5, 254, 255, 256, 257, 300, 511, 512}
    codec = MavlinkGyroCodec()
    out = codec.decode(b"".join(f for k, f in enumerate(frames) if k not in dropped), 0.0)
    assert len(out) == 600 - len(dropped)
    assert codec.lost_messages == len(dropped)
    assert codec.sequence_resets == 0


@FAST
@given(st.lists(st.integers(0, 40), min_size=1, max_size=40))
def test_lost_messages_equal_the_messages_dropped_between_received_ones(gaps):
    """Send a message, drop ``gap`` messages, send one, ... : every gap < 128 is counted exactly."""
    w = Wire()
    data = bytearray(w.highres(0.0))
    for gap in gaps:
        for _ in range(gap):
            w.highres(0.0)  # sent by the device, lost on the way
        data += w.highres(0.0)
    codec = MavlinkGyroCodec()
    assert len(codec.decode(bytes(data), 0.0)) == len(gaps) + 1
    assert codec.lost_messages == sum(gaps)


def test_duplicate_or_reordered_message_is_a_sequence_reset_not_a_loss():
    w = Wire()
    a, b = w.highres(0.1), w.highres(0.2)
    codec = MavlinkGyroCodec()
    codec.decode(a + a + b, 0.0)  # a duplicated datagram
    codec.decode(a, 0.0)  # then an old one arrives late
    assert codec.lost_messages == 0
    assert codec.sequence_resets == 2


def test_two_senders_interleaved_are_tracked_apart_and_only_the_first_imu_is_used():
    one, two = Wire(system=1), Wire(system=2)
    data = b"".join(one.highres(0.1) + two.highres(0.9) for _ in range(5))
    codec = MavlinkGyroCodec()
    out = codec.decode(data, 0.0)
    assert [s.yaw_rate for s in out] == [f32(-0.1)] * 5
    assert codec.other_imu_messages == 5
    assert codec.lost_messages == 0


def test_second_imu_of_the_same_board_is_not_mixed_in():
    w = Wire()
    data = b"".join(w.scaled(10, which="scaled_imu") + w.scaled(-500, which="scaled_imu2") for _ in range(3))
    codec = MavlinkGyroCodec()
    assert [s.yaw_rate for s in codec.decode(data, 0.0)] == [pytest.approx(-0.01)] * 3
    restricted = MavlinkGyroCodec(messages={"SCALED_IMU2"})
    assert [s.yaw_rate for s in restricted.decode(data, 0.0)] == [pytest.approx(0.5)] * 3
    assert restricted.other_messages == 3


def test_unknown_message_name_in_messages_is_refused():
    with pytest.raises(ValueError, match="ATTITUDE"):
        MavlinkGyroCodec(messages={"ATTITUDE"})


def test_message_split_across_reads_is_reassembled():
    data = encode_highres_imu(Wire().mav, 5, -0.2)
    codec = MavlinkGyroCodec()
    assert codec.decode(data[:10], 0.0) == []
    (s,) = codec.decode(data[10:], 0.01)
    assert s.yaw_rate == f32(-0.2)
    assert s.t == 0.01


@FAST
@given(
    st.lists(
        st.one_of(
            st.floats(-10.0, 10.0, width=32).map(lambda r: ("msg", r)),
            st.binary(min_size=1, max_size=30).filter(lambda b: 0xFD not in b and 0xFE not in b).map(lambda b: ("junk", b)),
        ),
        max_size=25,
    ),
    st.lists(st.integers(1, 60), max_size=20),
)
def test_garbage_without_frame_markers_never_hides_a_message_whatever_the_read_sizes(items, cuts):
    w = Wire()
    stream = b"".join(w.highres(-r) if kind == "msg" else r for kind, r in items)
    codec = MavlinkGyroCodec()
    out: list[GyroSample] = []
    pos = 0
    for n in cuts:
        out += codec.decode(stream[pos : pos + n], 0.0)
        pos += n
    out += codec.decode(stream[pos:], 0.0)
    assert [s.yaw_rate for s in out] == [r for kind, r in items if kind == "msg"]
    assert codec.lost_messages == 0
    assert set(codec.rejected) <= {"garbage"}


@FAST
@given(st.lists(st.tuples(st.floats(-25.0, 25.0, width=32), st.integers(0, 2**63)), max_size=20), st.integers(0, 255))
def test_encode_highres_imu_writes_the_bytes_pymavlink_packs(samples, seq):
    mine, ref = Wire().mav, Wire().mav
    mine.seq = ref.seq = seq
    for rate, time_usec in samples:
        msg = ref.highres_imu_encode(time_usec, 0.0, 0.0, -9.80665, 0.0, 0.0, -rate, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0,
                                     20.0, 0b111111)
        expected = msg.pack(ref)
        ref.seq = (ref.seq + 1) % 256
        assert encode_highres_imu(mine, time_usec, rate) == expected
        assert mine.seq == ref.seq


def _codec_outcome(codec: MavlinkGyroCodec, reads: list[bytes]) -> tuple[object, ...]:
    samples = [(s.t, s.yaw_rate, s.device_time_s) for i, r in enumerate(reads) for s in codec.decode(r, float(i))]
    return (samples, dict(codec.rejected), codec.other_messages, codec.lost_messages, codec.sequence_resets,
            codec.other_imu_messages, codec.stream)


@FAST
@given(st.lists(st.tuples(st.sampled_from(["highres", "scaled", "raw", "v1", "heartbeat", "junk", "corrupt", "gap"]),
                          st.floats(-5.0, 5.0, width=32), st.integers(0, 255)), max_size=30),
       st.sampled_from([None, ("SCALED_IMU",), ("HIGHRES_IMU", "RAW_IMU")]))
def test_the_whole_frame_shortcut_changes_no_result(items, messages):
    """The shortcut for whole frames (module docstring) against pymavlink's parser alone, on the same reads."""
    w, w1 = Wire(), Wire(dialect=mavlink1)
    frames = []
    for kind, rate, n in items:
        if kind == "highres":
            frames.append(w.highres(-rate, time_usec=n * 1000, fields_updated=0b111111 if n % 7 else 0))
        elif kind == "scaled":
            frames.append(w.send(w.mav.scaled_imu_encode(n, 0, 0, 0, 0, 0, int(rate * 1000), 0, 0, 0, 0)))
        elif kind == "raw":
            frames.append(w.send(w.mav.raw_imu_encode(n, 0, 0, 0, 0, 0, int(rate * 1000), 0, 0, 0, n % 2, 0)))
        elif kind == "v1":
            frames.append(w1.send(w1.mav.highres_imu_encode(n, 0, 0, 0, 0, 0, rate, 0, 0, 0, 0, 0, 0, 0, 0b111111)))
        elif kind == "heartbeat":
            frames.append(w.send(w.mav.heartbeat_encode(10, 3, 0, 0, 4)))
        elif kind == "junk":
            frames.append(bytes([n, (n * 7) % 256, 0xFD])[: 1 + n % 3])
        elif kind == "corrupt":
            f = bytearray(w.highres(-rate))
            f[n % len(f)] ^= 1 + n % 255
            frames.append(bytes(f))
        else:
            w.mav.seq = n
    stream = b"".join(frames)
    kw = {"raw_scale_rad_s": 1e-3, "messages": messages}
    for reads in (frames, [stream], [stream[i : i + 5] for i in range(0, len(stream), 5)]):
        shortcut = MavlinkGyroCodec(**kw)
        reference = MavlinkGyroCodec(**kw, plain_frames=False)
        assert _codec_outcome(shortcut, reads) == _codec_outcome(reference, reads)


@FAST
@given(st.lists(st.one_of(st.binary(max_size=80), st.floats(-5, 5, width=32)), max_size=20))
def test_any_bytes_never_raise(items):
    w = Wire()
    codec = MavlinkGyroCodec()
    for item in items:
        data = w.highres(item) if isinstance(item, float) else item
        for s in codec.decode(data, 0.0):
            assert math.isfinite(s.yaw_rate) and abs(s.yaw_rate) <= 20.0


# ------------------------------------------------------------------------------------------
# The $GYR line protocol
# ------------------------------------------------------------------------------------------


def test_gyr_line_clockwise_positive_on_the_wire_is_negative_enu_rad_s():
    (s,) = LineGyroCodec().decode(gyr("GYR,123456,10.000,25.0"), 4.0)
    assert s.yaw_rate == -math.radians(10.0)
    assert s.device_time_s == pytest.approx(123.456)
    assert s.t == 4.0


def test_gyr_line_temperature_is_kept_and_may_be_empty():
    codec = LineGyroCodec()
    codec.decode(gyr("GYR,1,-2.5,-12.5"), 0.0)
    assert codec.last_temperature_c == -12.5
    (s,) = codec.decode(gyr("GYR,2,-2.5,"), 0.0)
    assert s.yaw_rate == math.radians(2.5)
    assert codec.last_temperature_c is None


def test_format_gyr_line_writes_clockwise_deg_s_with_its_checksum():
    line = format_gyr_line(1500, 0.1, 21.04)  # 0.1 rad/s CCW = 5.7296 deg/s CCW = -5.730 on the wire
    assert line == gyr("GYR,1500,-5.730,21.0")
    assert format_gyr_line(2**32 + 7, 0.0).startswith(b"$GYR,7,")  # the device clock wraps at 2^32 ms
    with pytest.raises(ValueError):
        format_gyr_line(0, math.radians(1000.5))


def test_lowercase_checksum_and_lf_only_and_cr_only_lines_are_accepted():
    body = "GYR,10,1.0,20.0"
    hh = f"{xor_checksum(body):02x}"
    data = gyr(body, hh) + gyr(body, end=b"\n") + gyr(body, end=b"\r")
    assert len(LineGyroCodec().decode(data, 0.0)) == 3


@FAST
@given(st.integers(0, 2**32 - 1), st.floats(-17.4, 17.4), st.one_of(st.none(), st.floats(-60.0, 150.0)))
def test_format_then_decode_round_trips_to_the_wire_resolution(ms, rate, temp):
    (s,) = LineGyroCodec().decode(format_gyr_line(ms, rate, temp), 0.0)
    assert abs(s.yaw_rate - rate) <= math.radians(0.0005) + 1e-12
    assert s.device_time_s == pytest.approx(ms / 1000.0, abs=1e-9)


@pytest.mark.parametrize(
    "line,reason",
    [
        (b"$GYR,1,2.0,3.0\r\n", "no_checksum"),
        (gyr("GYR,1,2.0,3.0", hh="00"), "bad_checksum"),
        (gyr("GYR,1,2.0,3.0", hh="G1"), "bad_checksum"),
        (gyr("GYR,1,2.0,3.0", hh="5"), "bad_checksum"),
        (gyr("GYR,1,2.0"), "malformed"),
        (gyr("GYR,1,2.0,3.0,4"), "malformed"),
        (gyr("GYR,1,1e3,3.0"), "malformed"),
        (gyr("GYR,1,nan,3.0"), "malformed"),
        (gyr("GYR,1,,3.0"), "malformed"),
        (gyr("GYR,-5,2.0,3.0"), "malformed"),
        (gyr("GYR,1.5,2.0,3.0"), "malformed"),
        (gyr("GYR,1,2.0,hot"), "malformed"),
        (gyr("GYR,1,2.0\t,3.0"), "malformed"),
        (gyr("GYR,1,1000.001,3.0"), "out_of_range"),
        (gyr("GYR,4294967296,2.0,3.0"), "out_of_range"),
        (gyr("GYR,1,2.0,150.1"), "out_of_range"),
        (b"$GYR,1,\xb02.0,3.0*00\r\n", "non_ascii"),
        (b"$GYR," + b"1" * 90 + b",2.0,3.0*00\r\n", "overlong"),
    ],
)
def test_gyr_rejects_are_counted_by_reason_and_give_no_sample(line, reason):
    codec = LineGyroCodec()
    assert codec.decode(line, 0.0) == []
    assert codec.rejected == {reason: 1}
    assert codec.rejected_total == 1


def test_bytes_outside_a_sentence_are_counted_as_garbage_bytes():
    codec = LineGyroCodec()
    out = codec.decode(b"boot v1.2\r\n" + gyr("GYR,5,0.5,20.0") + b"\x00\x00", 0.0)
    assert len(out) == 1
    assert codec.rejected == {"garbage_bytes": 11}  # "boot v1.2" (9) and two NULs


def test_truncated_line_restarted_by_the_next_dollar_is_rejected_and_the_next_decodes():
    codec = LineGyroCodec()
    truncated = b"$GYR,12,3."
    out = codec.decode(truncated + gyr("GYR,13,-1.0,20.0"), 0.0)
    assert [s.device_time_s for s in out] == [pytest.approx(0.013)]
    assert codec.rejected == {"garbage_bytes": len(truncated)}


def test_other_sentence_with_a_valid_checksum_is_counted_not_rejected():
    codec = LineGyroCodec()
    assert codec.decode(gyr("GPHDT,123.4,T") + gyr("TMP,25.0"), 0.0) == []
    assert codec.other_messages == 2
    assert codec.rejected == {}


@FAST
@given(
    st.lists(st.tuples(st.integers(0, 2**32 - 1), st.floats(-17.0, 17.0)), min_size=1, max_size=15),
    st.lists(st.integers(1, 40), max_size=30),
)
def test_partial_lines_across_reads_give_the_same_samples(samples, cuts):
    stream = b"".join(format_gyr_line(ms, r, 20.0) for ms, r in samples)
    whole = LineGyroCodec().decode(stream, 0.0)
    codec = LineGyroCodec()
    out: list[GyroSample] = []
    pos = 0
    for n in cuts:
        out += codec.decode(stream[pos : pos + n], 0.0)
        pos += n
    out += codec.decode(stream[pos:], 0.0)
    assert [s.yaw_rate for s in out] == [s.yaw_rate for s in whole]
    assert len(out) == len(samples)
    assert codec.rejected == {}


@FAST
@given(st.lists(st.one_of(st.binary(max_size=100), st.floats(-17.0, 17.0)), max_size=20))
def test_line_codec_never_raises_on_any_bytes(items):
    codec = LineGyroCodec()
    for item in items:
        data = format_gyr_line(1, item) if isinstance(item, float) else item
        for s in codec.decode(data, 0.0):
            assert math.isfinite(s.yaw_rate) and abs(s.yaw_rate) <= math.radians(1000.0)


# ------------------------------------------------------------------------------------------
# Driver on a byte link, either codec
# ------------------------------------------------------------------------------------------


def test_gyro_driver_reads_samples_at_delivery_time_and_counts_rejects_and_losses():
    w = Wire()
    link = MemoryByteLink()
    link.write(w.raw(3), 0.005)  # before any sample: no scale configured
    link.write(w.highres(-0.05, time_usec=10_000), 0.012)
    bad = bytearray(w.highres(-0.05, time_usec=20_000))
    bad[-1] ^= 0x55  # CRC byte
    link.write(bytes(bad), 0.022)
    w.highres(0.0)  # sent, never arrives
    link.write(w.highres(-0.05, time_usec=40_000), 0.042)
    drv = GyroDriver(link, MavlinkGyroCodec(), stale_after_s=0.1)
    assert drv.read(0.004) == [] and drv.health.state == CONNECTING
    assert drv.read(0.011) == []
    (s,) = drv.read(0.012)
    assert s.yaw_rate == f32(0.05) and s.t == 0.012
    assert drv.health.state == OK
    assert len(drv.read(0.05)) == 1
    assert drv.health.rejected == {"raw_imu_without_scale": 1, "bad_crc": 1, "lost_messages": 2}
    assert drv.health.accepted == 2
    assert drv.bytes_in == link.bytes_written


def test_gyro_driver_adds_codec_rejects_beside_what_the_transport_counted():
    link = MemoryByteLink()
    drv = GyroDriver(link, LineGyroCodec())
    drv.health.reject("read_error")  # as PortBase records a transport's failure
    link.write(b"$GYR,1,2.0,3.0*00\r\n", 0.0)
    link.write(b"$GYR,2,2.0,3.0\r\n", 0.01)
    drv.read(0.0)
    drv.read(0.01)
    assert drv.health.rejected == {"read_error": 1, "bad_checksum": 1, "no_checksum": 1}


def test_gyro_driver_with_the_line_codec():
    link = MemoryByteLink()
    link.write(format_gyr_line(10, 0.2), 0.01)
    link.write(b"$GYR,20,1.0,*00\r\n", 0.02)
    link.write(format_gyr_line(30, -0.2), 0.03)
    drv = GyroDriver(link, LineGyroCodec())
    out = drv.read(0.01) + drv.read(0.02) + drv.read(0.03)
    assert [round(s.yaw_rate, 5) for s in out] == [0.2, -0.2]
    assert drv.health.rejected == {"bad_checksum": 1}
    assert drv.health.accepted == 2


@pytest.mark.parametrize("protocol", ["mavlink", "line"])
def test_gyro_driver_over_a_serial_port_on_a_pseudo_terminal(protocol):
    serial_link = pytest.importorskip("drivers.serial_link", exc_type=ImportError)  # another engineer's module
    master, slave = os.openpty()
    link = serial_link.SerialByteLink(os.ttyname(slave), 115200)
    if protocol == "mavlink":
        w = Wire()
        drv = GyroDriver(link, MavlinkGyroCodec())
        data = w.highres(-0.1, time_usec=1) + w.heartbeat() + w.highres(-0.2, time_usec=2)
    else:
        drv = GyroDriver(link, LineGyroCodec())
        data = format_gyr_line(1, 0.1) + b"noise" + format_gyr_line(2, 0.2)
    try:
        drv.open()
        os.write(master, data)
        out: list[GyroSample] = []
        while len(out) < 2 and select.select([slave], [], [], 2.0)[0]:
            out += drv.read(0.0)
        assert [s.yaw_rate for s in out] == pytest.approx([0.1, 0.2], abs=math.radians(0.0005))
        assert drv.bytes_in == len(data)
    finally:
        drv.close()
        os.close(master)
        os.close(slave)


class _Unplugged:
    def __init__(self) -> None:
        self.opened = self.closed = 0

    def open(self) -> None:
        self.opened += 1

    def close(self) -> None:
        self.closed += 1

    def read(self, now: float) -> bytes:
        raise OSError(5, "Input/output error")


def test_gyro_driver_opens_closes_its_transport_and_keeps_os_errors_in_health():
    src = _Unplugged()
    with GyroDriver(src, LineGyroCodec()) as drv:
        assert drv.read(0.0) == []
        assert drv.health.state == "error" and "Input/output" in (drv.health.error or "")
    assert (src.opened, src.closed) == (1, 1)


# ------------------------------------------------------------------------------------------
# Bias estimator
# ------------------------------------------------------------------------------------------


def test_bias_estimator_mean_over_its_window():
    est = GyroBiasEstimator(window_s=1.0)
    # 11 samples at t = 0, 0.1 .. 1.0: five of 0.02, six of 0.04 -> mean (0.10 + 0.24) / 11
    for k in range(11):
        assert not est.ready
        est.add(GyroSample(k / 10, 0.02 if k < 5 else 0.04))
    assert est.ready
    assert est.bias == pytest.approx(0.34 / 11, abs=1e-15)


def test_bias_estimator_5_s_window_at_100_hz_holds_501_samples_with_loop_times_built_by_addition():
    est = GyroBiasEstimator(window_s=5.0)  # the default config's window
    t = 0.0
    n = 0
    while not est.ready:
        est.add(GyroSample(t, 0.001 if n % 2 else 0.003))
        n += 1
        t += 0.01  # 500 additions of 0.01 give 5.000000000000... +- a few ulp
    assert est.samples == n == 501
    assert est.bias == pytest.approx((251 * 0.003 + 250 * 0.001) / 501, abs=1e-15)


def test_bias_estimator_window_starts_at_the_first_sample_and_ignores_later_samples():
    est = GyroBiasEstimator(window_s=0.5)
    est.add(GyroSample(10.0, 1.0))
    est.add(GyroSample(10.25, 2.0))
    assert not est.ready
    est.add(GyroSample(10.5, 3.0))
    assert est.bias == pytest.approx(2.0)
    est.add(GyroSample(10.6, 100.0))
    assert est.bias == pytest.approx(2.0)


def test_bias_estimator_reset_starts_a_new_window():
    est = GyroBiasEstimator(window_s=0.5)
    est.add(GyroSample(0.0, 1.0))
    est.add(GyroSample(0.5, 1.0))
    assert est.bias == 1.0
    est.reset()
    assert not est.ready and est.bias is None
    est.add(GyroSample(5.0, -0.5))
    est.add(GyroSample(5.5, -1.5))
    assert est.bias == pytest.approx(-1.0)


def test_bias_estimator_skips_non_finite_samples_and_refuses_a_bad_window():
    est = GyroBiasEstimator(window_s=0.1)
    est.add(GyroSample(0.0, float("nan")))
    est.add(GyroSample(0.05, 0.2))
    est.add(GyroSample(0.15, 0.4))
    assert est.bias == pytest.approx(0.3) and est.skipped == 1
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="window_s"):
            GyroBiasEstimator(bad)
