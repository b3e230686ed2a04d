"""Tests of the actuator CAN bus: drivers/can_codec.py and drivers/actuator_bus.py.

Frame layouts are checked against bytes packed by hand from configs/boat.dbc
(little-endian, ENCODER_COUNTS: 24 + 24 + 8 bits; DAC_COMMAND: int16, int16, uint8,
1 bit; 1 V LSB = 10/32768 V).

The corpus tests read tests/data/corpus/can (see tests/data/corpus/SOURCES.md):
``candump.log`` is SavvyCAN's example log (collin80/SavvyCAN, examples/candump.log,
snapshot 11b7b08d1aa69d9465249f638a7992153e3063ff, MIT); the ``.asc``/``.blf`` files are
python-can's reader test data (hardbyte/python-can, test/data/, snapshot
5d5cc168bb7bb6f0888459d75c5f5defa11c8bc5, LGPL-3.0).
"""

from __future__ import annotations

import itertools
import struct
from pathlib import Path

import can
import pytest

from drivers.actuator_bus import EncoderDriver, ServoDriver
from drivers.can_codec import (
    ActuatorBusCodec,
    CanDecodeError,
    DacCommand,
    EncoderAngleTracker,
    EncoderCounts,
    signed_count_delta,
)
from drivers.memory_can import MemoryCanBus
from drivers.ports import CONNECTING, ERROR, OK, STALE
from common.signals import ServoCommand

DEG_PER_PULSE = 0.008675  # Table 4-1
LSB = 10.0 / 32768.0  # 16-bit signed over +-10 V
CAN_CORPUS = Path(__file__).resolve().parent / "data" / "corpus" / "can"

_channel_ids = itertools.count()


@pytest.fixture(scope="module")
def codec() -> ActuatorBusCodec:
    return ActuatorBusCodec()


@pytest.fixture
def bus_pair():
    """Two memory buses on a channel no other test uses: (hil side, device side)."""
    ch = f"test_can_{next(_channel_ids)}"
    a, b = MemoryCanBus(ch), MemoryCanBus(ch)
    yield a, b
    a.shutdown()
    b.shutdown()


def enc_frame(throttle: int, steering: int, seq: int) -> can.Message:
    """ENCODER_COUNTS packed by hand: two 24-bit little-endian counters then the sequence byte."""
    data = (throttle & 0xFFFFFF).to_bytes(3, "little") + (steering & 0xFFFFFF).to_bytes(3, "little") + bytes([seq & 0xFF])
    return can.Message(arbitration_id=0x101, data=data, is_extended_id=False)


# ------------------------------------------------------------------------------------------
# Codec: layout and round trip
# ------------------------------------------------------------------------------------------


def test_dbc_frame_ids_and_dac_lsb_are_those_of_boat_dbc(codec):
    assert codec.encoder_id == 257
    assert codec.command_id == 513
    assert codec.status_id == 514
    assert codec.volt_lsb == LSB


def test_encoder_counts_encode_matches_hand_packed_little_endian_bytes(codec):
    msg = codec.encode_encoder_counts(EncoderCounts(0x123456, 0xABCDEF, 0x42))
    assert msg.arbitration_id == 0x101
    assert not msg.is_extended_id
    assert msg.dlc == 7
    assert bytes(msg.data) == bytes([0x56, 0x34, 0x12, 0xEF, 0xCD, 0xAB, 0x42])


def test_encoder_counts_decode_of_hand_packed_frame(codec):
    counts = codec.decode_encoder_counts(enc_frame(16777210, 5, 255))
    assert counts == EncoderCounts(16777210, 5, 255)


@pytest.mark.parametrize("throttle,steering,seq", [(0, 0, 0), (16777215, 1, 255), (8388608, 8388607, 128), (7, 9, 3)])
def test_encoder_counts_round_trip(codec, throttle, steering, seq):
    msg = codec.encode_encoder_counts(EncoderCounts(throttle, steering, seq))
    assert codec.decode_encoder_counts(msg) == EncoderCounts(throttle, steering, seq)


def test_encoder_counts_encode_reduces_out_of_range_values_modulo_field_width(codec):
    msg = codec.encode_encoder_counts(EncoderCounts(-1, 1 << 24, 257))
    assert bytes(msg.data) == bytes([0xFF, 0xFF, 0xFF, 0x00, 0x00, 0x00, 0x01])


def test_dac_command_encode_matches_hand_packed_little_endian_bytes(codec):
    # 5 V -> 16384 = 0x4000; -2.5 V -> -8192 = 0xE000 (two's complement); seq 7; enable bit 0 of byte 5.
    msg = codec.encode_dac_command(DacCommand(5.0, -2.5, 7, True))
    assert msg.arbitration_id == 0x201
    assert msg.dlc == 6
    expected = struct.pack("<hhBB", 16384, -8192, 7, 1)
    assert bytes(msg.data) == expected == bytes([0x00, 0x40, 0x00, 0xE0, 0x07, 0x01])


def test_dac_command_decode_of_hand_packed_frame(codec):
    msg = can.Message(arbitration_id=0x201, data=struct.pack("<hhBB", -32768, 32767, 200, 0), is_extended_id=False)
    cmd = codec.decode_dac_command(msg)
    assert cmd.throttle_volts == -10.0
    assert cmd.steering_volts == pytest.approx(10.0 - LSB, abs=1e-12)
    assert cmd.sequence == 200
    assert cmd.enable is False


@pytest.mark.parametrize("volts", [0.0, 1.0, -1.0, 3.3, -7.77, 9.9, -9.99, LSB * 0.49, -LSB * 0.51])
def test_dac_command_round_trip_within_half_an_lsb(codec, volts):
    cmd = codec.decode_dac_command(codec.encode_dac_command(DacCommand(volts, -volts, 9, True)))
    assert abs(cmd.throttle_volts - volts) <= LSB / 2 + 1e-12
    assert abs(cmd.steering_volts + volts) <= LSB / 2 + 1e-12
    assert cmd.sequence == 9 and cmd.enable is True


def test_dac_command_one_volt_is_3277_counts(codec):
    # 1 / (10/32768) = 3276.8 -> nearest integer 3277 = 0x0CCD
    msg = codec.encode_dac_command(DacCommand(1.0, 0.0, 0, False))
    assert bytes(msg.data[:2]) == bytes([0xCD, 0x0C])


@pytest.mark.parametrize(
    "volts,expected",
    [
        (10.0, 10.0 - LSB),
        (12.5, 10.0 - LSB),
        (9.99990, 10.0 - LSB),
        (-10.0, -10.0),
        (-25.0, -10.0),
        (float("nan"), 0.0),
        (4.0, 4.0),
    ],
)
def test_clamp_volts_to_minus_10_and_10_minus_lsb_nan_to_zero(codec, volts, expected):
    assert codec.clamp_volts(volts) == pytest.approx(expected, abs=1e-12)


def test_dac_command_over_range_encodes_int16_extremes_not_overflow(codec):
    msg = codec.encode_dac_command(DacCommand(50.0, -50.0, 0, True))
    assert bytes(msg.data[:4]) == bytes([0xFF, 0x7F, 0x00, 0x80])


def test_dac_command_nan_encodes_zero_volts(codec):
    msg = codec.encode_dac_command(DacCommand(float("nan"), float("nan"), 1, True))
    assert bytes(msg.data[:4]) == bytes(4)


def test_decode_encoder_counts_rejects_short_error_and_remote_frames_by_reason(codec):
    with pytest.raises(CanDecodeError) as e:
        codec.decode_encoder_counts(can.Message(arbitration_id=0x101, data=bytes(6), is_extended_id=False))
    assert e.value.reason == "short_frame"
    with pytest.raises(CanDecodeError) as e:
        codec.decode_encoder_counts(can.Message(arbitration_id=0x101, is_remote_frame=True, dlc=7, is_extended_id=False))
    assert e.value.reason == "remote_frame"
    with pytest.raises(CanDecodeError) as e:
        codec.decode_encoder_counts(can.Message(arbitration_id=0x101, is_error_frame=True, data=bytes(7)))
    assert e.value.reason == "error_frame"


def test_every_frame_decoder_refuses_can_fd_and_a_length_other_than_the_dbcs(codec):
    """configs/boat.dbc's frames are classic CAN of 7 (ENCODER_COUNTS) and 6 bytes: an FD frame (even of
    that length) or a longer one is refused by reason, never decoded (canq/mixed_fd.log, canfd64.log,
    long_dlc.log)."""
    for decode, length in ((codec.decode_encoder_counts, 7), (codec.decode_dac_command, 6), (codec.decode_dac_status, 6)):
        cases = [
            (can.Message(data=bytes(length), is_fd=True), "fd_frame"),
            (can.Message(data=bytes(64), is_fd=True), "fd_frame"),
            (can.Message(data=bytes(length + 1)), "long_frame"),
            (can.Message(data=bytes(length), dlc=length + 1, check=False), "long_frame"),
        ]
        for msg, reason in cases:
            with pytest.raises(CanDecodeError) as e:
                decode(msg)  # (the decoders do not look at the ID: the drivers pick the frames by it)
            assert e.value.reason == reason, (decode, msg)
        decode(can.Message(data=bytes(length)))


def test_encoder_driver_and_dac_node_refuse_fd_and_long_frames_by_reason(codec, bus_pair):
    from hil.sim.devices import DacNodeParams, SimDacNode

    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    node.send(enc_frame(1000, 0, 1))
    node.send(can.Message(arbitration_id=0x101, data=bytes(12), is_extended_id=False, is_fd=True))
    node.send(can.Message(arbitration_id=0x101, data=bytes(enc_frame(1001, 0, 2).data) + b"\xff", is_extended_id=False))
    node.send(enc_frame(1002, 0, 2))
    out = drv.read(0.1)
    assert [s.sequence for s in out] == [1, 2] and out[-1].throttle_deg == pytest.approx(2 * DEG_PER_PULSE)
    assert drv.health.rejected == {"fd_frame": 1, "long_frame": 1}
    dac = SimDacNode(DacNodeParams(), node, codec)
    good = codec.encode_dac_command(DacCommand(2.0, 1.0, 5, True))
    hil.send(can.Message(arbitration_id=0x201, data=bytes(good.data), is_extended_id=False, is_fd=True))
    hil.send(can.Message(arbitration_id=0x201, data=bytes(good.data) + b"\x00\x00", is_extended_id=False))
    hil.send(good)
    dac.poll(0.2)
    assert (dac.frames_received, dac.frames_rejected) == (1, 2)
    servo = ServoDriver(hil, codec)
    status = codec.encode_dac_status_fields(1.0, 1.0, 0, False, False)
    servo.take_status(0.3, can.Message(arbitration_id=0x202, data=bytes(status.data), is_extended_id=False, is_fd=True))
    servo.take_status(0.3, can.Message(arbitration_id=0x202, data=bytes(status.data) + b"\x00", is_extended_id=False))
    assert servo.last_status is None
    assert servo.health.rejected == {"status_fd_frame": 1, "status_long_frame": 1}


# ------------------------------------------------------------------------------------------
# 24-bit counter wrap, zero reference, lost frames
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "new,old,expected",
    [(5, 16777210, 11), (16777210, 5, -11), (100, 40, 60), (40, 100, -60), (0, 0, 0), (1 << 23, 0, 1 << 23)],
)
def test_signed_count_delta_undoes_the_24_bit_wrap(new, old, expected):
    assert signed_count_delta(new, old) == expected


def test_tracker_wrap_up_16777210_to_5_is_plus_11_pulses():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    assert tr.update(EncoderCounts(16777210, 16777210, 0)) == (0.0, 0.0)
    thr, steer = tr.update(EncoderCounts(5, 5, 1))
    assert thr == pytest.approx(11 * 0.008675, abs=1e-12)  # 0.095425 deg
    assert steer == pytest.approx(0.095425, abs=1e-12)
    assert tr.wraps == 2


def test_tracker_wrap_down_5_to_16777210_is_minus_11_pulses():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    tr.update(EncoderCounts(5, 5, 0))
    thr, steer = tr.update(EncoderCounts(16777210, 16777210, 1))
    assert thr == pytest.approx(-0.095425, abs=1e-12)
    assert steer == pytest.approx(-0.095425, abs=1e-12)


def test_tracker_angle_stays_continuous_across_many_wraps():
    # Counter starts 20 pulses below the wrap and climbs 1000 pulses in steps of 7, then goes back down.
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    start = (1 << 24) - 20
    seq = 0
    for k in range(0, 1001, 7):
        thr, _ = tr.update(EncoderCounts((start + k) % (1 << 24), 0, seq))
        seq = (seq + 1) % 256
        assert thr == pytest.approx(k * 0.008675, abs=1e-9)
    for k in range(994, -301, -7):
        thr, _ = tr.update(EncoderCounts((start + k) % (1 << 24), 0, seq))
        seq = (seq + 1) % 256
        assert thr == pytest.approx(k * 0.008675, abs=1e-9)
    assert tr.lost_frames == 0


def test_tracker_zero_reference_is_the_first_frame():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    assert tr.update(EncoderCounts(1234567, 7654321, 10)) == (0.0, 0.0)
    assert tr.zero_counts == (1234567, 7654321)
    thr, steer = tr.update(EncoderCounts(1234567 + 1000, 7654321 - 200, 11))
    assert thr == pytest.approx(8.675, abs=1e-9)
    assert steer == pytest.approx(-1.735, abs=1e-9)


def test_tracker_configured_zero_reference_across_the_wrap():
    # zero at 16777200; first frame at 5 is +21 pulses; steering zero 100, frame 90 is -10 pulses
    tr = EncoderAngleTracker(DEG_PER_PULSE, zero_counts=(16777200, 100))
    thr, steer = tr.update(EncoderCounts(5, 90, 0))
    assert thr == pytest.approx(21 * 0.008675, abs=1e-12)
    assert steer == pytest.approx(-0.08675, abs=1e-12)


def test_tracker_counts_lost_frames_from_sequence_gaps():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    for seq in (10, 11, 14, 15, 20):  # 12, 13 lost; 16..19 lost
        tr.update(EncoderCounts(0, 0, seq))
    assert tr.lost_frames == 6


def test_tracker_counts_lost_frames_across_the_8_bit_sequence_wrap():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    tr.update(EncoderCounts(0, 0, 254))
    tr.update(EncoderCounts(0, 0, 2))  # 255, 0, 1 lost
    assert tr.lost_frames == 3
    tr.update(EncoderCounts(0, 0, 3))
    assert tr.lost_frames == 3


def test_tracker_sequence_255_to_0_is_not_a_loss():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    for seq in (253, 254, 255, 0, 1):
        tr.update(EncoderCounts(0, 0, seq))
    assert tr.lost_frames == 0


def test_tracker_refuses_a_late_frame_without_counting_255_lost_and_keeps_its_angle():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    tr.update(EncoderCounts(100, 0, 9))
    assert tr.update(EncoderCounts(102, 0, 11)) == pytest.approx((2 * DEG_PER_PULSE, 0.0))
    assert tr.lost_frames == 1  # 10 had not come when 11 did
    assert tr.update(EncoderCounts(101, 0, 10)) is None and tr.refusal == "out_of_order"
    assert tr.update(EncoderCounts(102, 0, 11)) is None and tr.refusal == "duplicate_frame"
    assert tr.update(EncoderCounts(0, 0, 11 - 127)) is None and tr.refusal == "out_of_order"  # 127 back
    assert tr.update(EncoderCounts(103, 0, 12)) == pytest.approx((3 * DEG_PER_PULSE, 0.0))
    assert tr.lost_frames == 1
    tr.update(EncoderCounts(103, 0, 12 + 128))  # 128 ahead: forward, 127 lost
    assert tr.lost_frames == 128


def test_tracker_takes_up_a_sequence_begun_again_at_its_third_frame():
    """A node restarted within the stale time: its frames 0, 1, 2... step back from the last one
    taken; the first two are refused, the third (each the one after the other) is taken."""
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    tr.update(EncoderCounts(100, 0, 110))
    assert tr.update(EncoderCounts(100, 0, 0)) is None and tr.update(EncoderCounts(101, 0, 1)) is None
    assert tr.update(EncoderCounts(102, 0, 2)) == pytest.approx((2 * DEG_PER_PULSE, 0.0))
    assert tr.resyncs == 1 and tr.lost_frames == 0
    assert tr.update(EncoderCounts(103, 0, 3)) == pytest.approx((3 * DEG_PER_PULSE, 0.0))
    # Late frames that are not a sequence of their own are refused however many come.
    for seq in (1, 0, 2, 1):
        assert tr.update(EncoderCounts(103, 0, seq)) is None
    assert tr.resyncs == 1


def test_tracker_out_of_sequence_takes_any_step_forward_as_after_a_silence():
    tr = EncoderAngleTracker(DEG_PER_PULSE)
    tr.update(EncoderCounts(100, 0, 200))
    assert tr.update(EncoderCounts(150, 0, 10), in_order=False) == pytest.approx((50 * DEG_PER_PULSE, 0.0))
    assert tr.lost_frames == 65  # 201..255, 0..9: what the sequence says, modulo 256
    tr.update(EncoderCounts(150, 0, 10), in_order=False)
    assert tr.lost_frames == 65


# ------------------------------------------------------------------------------------------
# EncoderDriver on a memory bus
# ------------------------------------------------------------------------------------------


def test_encoder_driver_counts_swapped_frames_out_of_order_not_as_255_lost(codec, bus_pair):
    """canq/out_of_order.log: adjacent frames swapped (11 before 10): one lost when 11 comes,
    10 refused out_of_order when it does; a repeated frame is a duplicate; no sample of either."""
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    for seq in (8, 9, 11, 10, 12, 12, 13):
        node.send(enc_frame(1000 + seq, 0, seq))
    out = drv.read(0.1)
    assert [s.sequence for s in out] == [8, 9, 11, 12, 13]
    assert out[-1].throttle_deg == pytest.approx(5 * DEG_PER_PULSE)
    assert drv.health.rejected == {"lost_frames": 1, "out_of_order": 1, "duplicate_frame": 1}


def test_encoder_driver_takes_a_restarted_sequence_once_the_encoders_are_stale(codec, bus_pair):
    """A node that restarts its sequence behind the last one is refused while the encoders are
    fresh (its frames look late) and read again once they are stale (``stale_after_s``)."""
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE), stale_after_s=0.1)
    node.send(enc_frame(500, 0, 100))
    drv.read(1.0)
    node.send(enc_frame(510, 0, 0))
    assert drv.read(1.05) == [] and drv.health.rejected == {"out_of_order": 1}
    node.send(enc_frame(520, 0, 1))
    (s,) = drv.read(1.2)
    assert s.throttle_deg == pytest.approx(20 * DEG_PER_PULSE) and drv.health.state == OK


def test_encoder_driver_publishes_angles_from_frames(codec, bus_pair):
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    node.send(enc_frame(16777210, 1000, 7))
    node.send(enc_frame(5, 1000 - 115, 8))
    out = drv.read(1.0)
    assert [s.sequence for s in out] == [7, 8]
    assert out[0].throttle_deg == 0.0 and out[0].steering_deg == 0.0
    assert out[1].throttle_deg == pytest.approx(0.095425, abs=1e-12)
    assert out[1].steering_deg == pytest.approx(-115 * 0.008675, abs=1e-12)  # -0.997625
    assert out[1].t == 1.0
    assert drv.latest == out[1]
    assert drv.health.accepted == 2
    assert drv.health.state == OK


def test_encoder_driver_rejects_short_error_remote_frames_by_reason_without_samples(codec, bus_pair):
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    node.send(can.Message(arbitration_id=0x101, data=bytes(6), is_extended_id=False))
    node.send(can.Message(arbitration_id=0x101, data=b"", is_extended_id=False))
    node.send(can.Message(is_error_frame=True))
    node.send(can.Message(arbitration_id=0x101, is_error_frame=True, data=bytes(7), is_extended_id=False))
    node.send(can.Message(arbitration_id=0x101, is_remote_frame=True, dlc=7, is_extended_id=False))
    assert drv.read(0.5) == []
    assert drv.health.rejected == {"short_frame": 2, "error_frame": 2, "remote_frame": 1}
    assert drv.health.accepted == 0
    assert drv.latest is None
    assert drv.other_frames == 0
    assert drv.health.state == CONNECTING
    # The tracker never saw them: the next good frame is the zero reference.
    node.send(enc_frame(500, 600, 1))
    (s,) = drv.read(0.6)
    assert (s.throttle_deg, s.steering_deg) == (0.0, 0.0)


def test_encoder_driver_ignores_and_counts_frames_with_other_ids(codec, bus_pair):
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    node.send(can.Message(arbitration_id=0x100, data=bytes(7), is_extended_id=False))
    node.send(can.Message(arbitration_id=0x201, data=bytes(6), is_extended_id=False))
    node.send(can.Message(arbitration_id=0x18EBFF00, data=bytes(8), is_extended_id=True))
    node.send(can.Message(arbitration_id=0x102, is_remote_frame=True, dlc=7, is_extended_id=False))
    node.send(enc_frame(1, 2, 3))
    out = drv.read(0.1)
    assert len(out) == 1
    assert drv.other_frames == 4
    assert sum(drv.health.rejected.values()) == 0


def test_encoder_driver_ignores_extended_id_frame_with_the_same_number(codec, bus_pair):
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    node.send(can.Message(arbitration_id=0x101, data=bytes(7), is_extended_id=True))
    assert drv.read(0.1) == []
    assert drv.other_frames == 1


def test_encoder_driver_counts_lost_frames_in_health(codec, bus_pair):
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    for seq in (253, 254, 1, 2, 6):  # lost: 255, 0 (2) and 3, 4, 5 (3)
        node.send(enc_frame(0, 0, seq))
    out = drv.read(0.2)
    assert len(out) == 5  # a gap still gives a sample
    assert drv.health.rejected["lost_frames"] == 5
    assert drv.tracker.lost_frames == 5


def test_encoder_driver_drains_more_than_one_read_worth_of_frames(codec, bus_pair):
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
    for k in range(300):
        node.send(enc_frame(k, 0, k))
    first = drv.read(0.0)
    second = drv.read(0.01)
    assert len(first) + len(second) == 300
    assert len(first) == 256  # MAX_FRAMES_PER_READ
    assert second[-1].throttle_deg == pytest.approx(299 * 0.008675)
    assert drv.tracker.lost_frames == 0


def test_encoder_driver_goes_stale_after_stale_after_s_without_frames(codec, bus_pair):
    hil, node = bus_pair
    drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE), stale_after_s=0.1)
    assert drv.read(0.0) == [] and drv.health.state == CONNECTING
    node.send(enc_frame(0, 0, 0))
    drv.read(1.0)
    assert drv.health.state == OK
    drv.read(1.09)
    assert drv.health.state == OK
    drv.read(1.11)
    assert drv.health.state == STALE


def test_encoder_driver_reports_bus_error_after_shutdown(codec):
    bus = MemoryCanBus(f"test_can_{next(_channel_ids)}")
    drv = EncoderDriver(bus, codec, EncoderAngleTracker(DEG_PER_PULSE))
    bus.shutdown()
    assert drv.read(0.0) == []
    assert drv.health.rejected["bus_error"] == 1
    assert drv.health.state == ERROR


# ------------------------------------------------------------------------------------------
# ServoDriver
# ------------------------------------------------------------------------------------------


def received(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0.0)) is not None:
        out.append(m)
    return out


def test_servo_driver_sends_one_clamped_dac_command_per_write(codec, bus_pair):
    hil, node = bus_pair
    drv = ServoDriver(hil, codec)
    drv.write(0.0, ServoCommand(12.0, -3.0))
    drv.write(0.01, ServoCommand(float("nan"), -11.0))
    frames = received(node)
    assert [m.arbitration_id for m in frames] == [0x201, 0x201]
    assert bytes(frames[0].data) == struct.pack("<hhBB", 32767, round(-3.0 / LSB), 1, 1)
    assert bytes(frames[1].data) == struct.pack("<hhBB", 0, -32768, 2, 1)
    assert drv.last_sent.throttle_volts == 0.0
    assert drv.last_sent.steering_volts == -10.0
    assert drv.health.accepted == 2


def test_servo_driver_sequence_wraps_at_256(codec, bus_pair):
    hil, node = bus_pair
    drv = ServoDriver(hil, codec)
    for k in range(257):
        drv.write(k * 0.01, ServoCommand(0.0, 0.0))
    seqs = [m.data[4] for m in received(node)]
    assert seqs[:2] == [1, 2]
    assert seqs[254:] == [255, 0, 1]


def test_servo_driver_safe_sends_zero_volts_with_enable_0(codec, bus_pair):
    hil, node = bus_pair
    drv = ServoDriver(hil, codec, slew_limit_v_per_s=1.0)
    drv.write(0.0, ServoCommand(8.0, -8.0))
    drv.safe(0.01)  # no slew limit on the way to 0 V
    frames = received(node)
    last = frames[-1]
    assert bytes(last.data) == bytes([0x00, 0x00, 0x00, 0x00, 0x02, 0x00])
    cmd = codec.decode_dac_command(last)
    assert (cmd.throttle_volts, cmd.steering_volts, cmd.enable) == (0.0, 0.0, False)
    assert drv.last_sent == ServoCommand(0.0, 0.0)


def test_servo_driver_close_sends_safe_command(codec, bus_pair):
    hil, node = bus_pair
    drv = ServoDriver(hil, codec)
    drv.open()
    drv.write(0.0, ServoCommand(3.0, 3.0))
    drv.close()
    frames = received(node)
    assert len(frames) == 2
    assert bytes(frames[1].data[:4]) == bytes(4) and frames[1].data[5] == 0


def test_servo_driver_slew_limit_respected(codec, bus_pair):
    hil, node = bus_pair
    drv = ServoDriver(hil, codec, slew_limit_v_per_s=20.0)  # 0.2 V per 10 ms tick
    drv.write(0.0, ServoCommand(0.0, 0.0))
    volts = []
    for k in range(1, 61):
        drv.write(k * 0.01, ServoCommand(5.0, -1.0))
        volts.append((drv.last_sent.throttle_volts, drv.last_sent.steering_volts))
    # throttle ramps 0.2 V a tick and reaches 5 V at tick 25; steering reaches -1 V at tick 5
    assert volts[0][0] == pytest.approx(0.2)
    assert volts[9][0] == pytest.approx(2.0)
    assert volts[23][0] == pytest.approx(4.8)
    assert volts[24][0] == pytest.approx(5.0)
    assert volts[59][0] == pytest.approx(5.0)
    assert volts[3][1] == pytest.approx(-0.8)
    assert volts[4][1] == pytest.approx(-1.0)
    frames = received(node)
    sent = [codec.decode_dac_command(m).throttle_volts for m in frames]
    steps = [b - a for a, b in zip(sent, sent[1:])]
    assert max(steps) <= 0.2 + LSB  # the frames on the wire respect the limit too (to one LSB)


def test_servo_driver_slew_limit_after_safe_ramps_from_zero(codec, bus_pair):
    hil, node = bus_pair
    drv = ServoDriver(hil, codec, slew_limit_v_per_s=10.0)
    drv.write(0.0, ServoCommand(0.0, 0.0))
    drv.safe(0.1)
    drv.write(0.2, ServoCommand(10.0, 10.0))
    assert drv.last_sent.throttle_volts == pytest.approx(1.0)  # 10 V/s x 0.1 s


def test_servo_driver_send_failure_is_counted_and_does_not_update_last_sent(codec):
    bus = MemoryCanBus(f"test_can_{next(_channel_ids)}")
    drv = ServoDriver(bus, codec)
    drv.write(0.0, ServoCommand(1.0, 1.0))
    bus.shutdown()
    drv.write(0.01, ServoCommand(2.0, 2.0))
    assert drv.health.rejected["send_failed"] == 1
    assert drv.last_sent == ServoCommand(1.0, 1.0)
    assert drv.health.error is not None


# ------------------------------------------------------------------------------------------
# Real CAN logs through the encoder driver
# ------------------------------------------------------------------------------------------

# (file, frames python-can reads, of which error frames).  candump.log: 12974 lines, all frames;
# the ASC/BLF counts are what the files hold (e.g. logfile.asc: 4 ErrorFrame lines, 16 other events).
CORPUS_FILES = [
    ("candump.log", 12974, 0),
    ("logfile.asc", 20, 4),
    ("logfile_errorframes.asc", 12, 3),
    ("test_CanMessage.asc", 2, 0),
    ("test_CanMessage.blf", 2, 0),
    ("test_CanErrorFrameExt.blf", 2, 2),
    ("test_CanFdMessage.asc", 3, 0),
    ("test_CanFdMessage64.blf", 2, 0),
    ("test_CanRemoteMessage.asc", 3, 0),
    ("test_CanMessage_V2_1.trc", 11, 0),
]


@pytest.mark.parametrize("name,n_frames,n_error", CORPUS_FILES, ids=[c[0] for c in CORPUS_FILES])
def test_corpus_log_through_encoder_driver_counts_other_ids_and_error_frames(codec, name, n_frames, n_error):
    path = CAN_CORPUS / name
    ch = f"test_can_{next(_channel_ids)}"
    replay, hil = MemoryCanBus(ch), MemoryCanBus(ch)
    try:
        drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
        samples = []
        sent = 0
        with can.LogReader(path) as reader:
            for msg in reader:
                replay.send(msg)
                sent += 1
                if sent % 200 == 0:
                    samples += drv.read(float(sent))
        for _ in range(n_frames // 256 + 2):  # a read takes at most 256 frames
            samples += drv.read(float(sent))
        assert sent == n_frames
        assert samples == []  # no corpus frame has ID 0x101
        assert drv.other_frames == n_frames - n_error
        assert drv.health.rejected["error_frame"] == n_error
        assert sum(drv.health.rejected.values()) == n_error
    finally:
        replay.shutdown()
        hil.shutdown()


def test_encoder_frames_interleaved_with_real_traffic_are_all_decoded(codec):
    path = CAN_CORPUS / "candump.log"  # SavvyCAN examples/candump.log, MIT (SOURCES.md)
    ch = f"test_can_{next(_channel_ids)}"
    replay, hil = MemoryCanBus(ch), MemoryCanBus(ch)
    try:
        drv = EncoderDriver(hil, codec, EncoderAngleTracker(DEG_PER_PULSE))
        samples = []
        k = 0
        counter = (1 << 24) - 50  # starts just below the wrap
        with can.LogReader(path) as reader:
            for i, msg in enumerate(reader):
                replay.send(msg)
                if i % 100 == 0:
                    replay.send(enc_frame(counter + 10 * k, 0, k))
                    k += 1
                    samples += drv.read(i * 0.001)
        for _ in range(12974 // 256 + 2):
            samples += drv.read(99.0)
        assert k == 130
        assert len(samples) == 130
        assert samples[-1].throttle_deg == pytest.approx(129 * 10 * 0.008675, abs=1e-9)
        assert drv.other_frames == 12974
        assert drv.tracker.lost_frames == 0
    finally:
        replay.shutdown()
        hil.shutdown()
