"""Tests of drivers/gyro.py: MAVLink IMU messages decoded with pymavlink, FRD -> ENU sign, bias estimator.

MAVLink units (common.xml): HIGHRES_IMU.zgyro rad/s (float), SCALED_IMU*.zgyro mrad/s (int16),
RAW_IMU.zgyro raw sensor units.  Body axes FRD (z down), so a CCW (ENU z-up) yaw rate of
+0.1 rad/s is zgyro = -0.1.
"""

from __future__ import annotations

import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from drivers.gyro import GyroBiasEstimator, GyroDriver, MavlinkGyroCodec, encode_highres_imu
from drivers.ports import CONNECTING, OK
from drivers.signals import GyroSample
from drivers.transports import MemoryByteLink


def new_mav() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def scaled_imu(mav, zgyro_mrad_s: int, time_boot_ms: int = 1000, which: str = "scaled_imu") -> bytes:
    enc = getattr(mav, f"{which}_encode")
    return enc(time_boot_ms, 0, 0, -1000, 0, 0, zgyro_mrad_s, 0, 0, 0).pack(mav)


def raw_imu(mav, zgyro_raw: int, time_usec: int = 5_000_000) -> bytes:
    return mav.raw_imu_encode(time_usec, 0, 0, 0, 0, 0, zgyro_raw, 0, 0, 0).pack(mav)


# ------------------------------------------------------------------------------------------
# Codec
# ------------------------------------------------------------------------------------------


def test_highres_imu_round_trip_ccw_plus_0_1_comes_back_plus_0_1():
    data = encode_highres_imu(new_mav(), 1_234_567, 0.1)
    (s,) = MavlinkGyroCodec().decode(data, 2.0)
    assert s.yaw_rate == pytest.approx(0.1, abs=1e-7)  # float32 on the wire
    assert s.yaw_rate > 0
    assert s.t == 2.0


def test_highres_imu_wire_zgyro_is_minus_yaw_rate_frd():
    data = encode_highres_imu(new_mav(), 0, 0.1)
    parser = mavlink.MAVLink(None)
    (m,) = parser.parse_buffer(data)
    assert m.get_type() == "HIGHRES_IMU"
    assert m.zgyro == pytest.approx(-0.1, abs=1e-7)


@pytest.mark.parametrize("rate", [-1.5, -0.001, 0.0, 0.25, 3.0])
def test_highres_imu_round_trip_is_float32_exact(rate):
    (s,) = MavlinkGyroCodec().decode(encode_highres_imu(new_mav(), 10, rate), 0.0)
    assert s.yaw_rate == f32(rate)


def test_device_time_from_time_usec():
    (s,) = MavlinkGyroCodec().decode(encode_highres_imu(new_mav(), 1_234_567, 0.0), 0.0)
    assert s.device_time_s == pytest.approx(1.234567, abs=1e-12)


def test_scaled_imu_zgyro_100_mrad_s_is_yaw_rate_minus_0_1():
    (s,) = MavlinkGyroCodec().decode(scaled_imu(new_mav(), 100, time_boot_ms=2500), 0.0)
    assert s.yaw_rate == pytest.approx(-0.1, abs=1e-12)
    assert s.device_time_s == pytest.approx(2.5)


@pytest.mark.parametrize("which", ["scaled_imu2", "scaled_imu3"])
def test_scaled_imu2_and_3_are_mrad_s_too(which):
    (s,) = MavlinkGyroCodec().decode(scaled_imu(new_mav(), -250, which=which), 0.0)
    assert s.yaw_rate == pytest.approx(0.25, abs=1e-12)


def test_raw_imu_without_a_scale_is_rejected():
    codec = MavlinkGyroCodec()
    assert codec.decode(raw_imu(new_mav(), 100), 0.0) == []
    assert codec.rejected == {"raw_imu_without_scale": 1}


def test_raw_imu_with_a_scale_uses_it():
    codec = MavlinkGyroCodec(raw_scale_rad_s=0.002)
    (s,) = codec.decode(raw_imu(new_mav(), 100, time_usec=7_000_000), 0.0)
    assert s.yaw_rate == pytest.approx(-0.2, abs=1e-12)
    assert s.device_time_s == pytest.approx(7.0)


def test_other_messages_are_counted_not_sampled():
    mav = new_mav()
    codec = MavlinkGyroCodec()
    hb = mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)
    assert codec.decode(hb + hb, 0.0) == []
    assert codec.other_messages == 2
    assert codec.rejected == {}


def test_implausible_rate_is_rejected_out_of_range():
    codec = MavlinkGyroCodec()
    assert codec.decode(encode_highres_imu(new_mav(), 0, 25.0), 0.0) == []
    assert codec.decode(encode_highres_imu(new_mav(), 0, float("nan")), 0.0) == []
    assert codec.rejected == {"out_of_range": 2}


def test_every_single_corrupted_byte_never_yields_a_sample():
    good = encode_highres_imu(new_mav(), 42, 0.3)
    for i in range(len(good)):
        for flip in (0x01, 0x80):
            bad = bytearray(good)
            bad[i] ^= flip
            codec = MavlinkGyroCodec()
            assert codec.decode(bytes(bad), 0.0) == [], f"byte {i} ^ {flip:#x} gave a sample"


def test_corrupted_payload_byte_is_counted_bad_crc_and_next_message_still_decodes():
    mav = new_mav()
    first = bytearray(encode_highres_imu(mav, 1, 0.1))
    first[20] ^= 0xFF  # inside the payload
    second = encode_highres_imu(mav, 2, 0.2)
    codec = MavlinkGyroCodec()
    out = codec.decode(bytes(first) + second, 0.0)
    assert [s.device_time_s for s in out] == [pytest.approx(2e-6)]
    assert codec.rejected.get("bad_crc") == 1


def test_message_split_across_reads_is_reassembled():
    data = encode_highres_imu(new_mav(), 5, -0.2)
    codec = MavlinkGyroCodec()
    assert codec.decode(data[:10], 0.0) == []
    (s,) = codec.decode(data[10:], 0.01)
    assert s.yaw_rate == f32(-0.2)
    assert s.t == 0.01


def test_several_messages_in_one_read_come_out_in_order():
    mav = new_mav()
    data = b"".join(encode_highres_imu(mav, k * 10_000, 0.01 * k) for k in range(5))
    out = MavlinkGyroCodec().decode(data, 0.0)
    assert [round(s.yaw_rate, 6) for s in out] == [0.0, 0.01, 0.02, 0.03, 0.04]


# ------------------------------------------------------------------------------------------
# Driver on a byte link
# ------------------------------------------------------------------------------------------


def test_gyro_driver_reads_samples_at_delivery_time_and_counts_rejects():
    mav = new_mav()
    link = MemoryByteLink()
    link.write(encode_highres_imu(mav, 10_000, 0.05), 0.012)
    bad = bytearray(encode_highres_imu(mav, 20_000, 0.05))
    bad[-1] ^= 0x55  # CRC byte
    link.write(bytes(bad), 0.022)
    link.write(raw_imu(mav, 3), 0.023)
    drv = GyroDriver(link, MavlinkGyroCodec(), stale_after_s=0.1)
    assert drv.read(0.011) == [] and drv.health.state == CONNECTING
    (s,) = drv.read(0.012)
    assert s.yaw_rate == f32(0.05) and s.t == 0.012
    assert drv.health.state == OK
    assert drv.read(0.03) == []
    assert drv.health.rejected == {"bad_crc": 1, "raw_imu_without_scale": 1}
    assert drv.health.accepted == 1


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
