"""Property-based tests (hypothesis) of the CAN decoders: drivers/can_codec.py and drivers/actuator_bus.py.

The oracle is the frame layout of configs/boat.dbc (ENCODER_COUNTS, ID 0x101 standard, 7
bytes little-endian: throttle 24 bits, steering 24 bits, sequence 8 bits) and the rules the
modules' docstrings state: error frames, remote frames, short frames and undecodable frames
are counted by reason and never give a sample; frames with other IDs (or an extended ID) are
ignored and counted; the 24-bit counters' wrap is undone in both directions; lost frames are
counted from the sequence byte.  Random arbitration IDs, DLCs and payloads are generated
here and classified by those rules independently of the code under test.
"""

from __future__ import annotations

import itertools
from collections import Counter, deque

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.actuator_bus import EncoderDriver
from drivers.can_codec import (
    ActuatorBusCodec,
    CanDecodeError,
    EncoderAngleTracker,
    EncoderCounts,
    signed_count_delta,
)
from drivers.memory_can import MemoryCanBus

DEG_PER_PULSE = 0.008675  # Table 4-1
MOD = 1 << 24
HALF = 1 << 23
ENCODER_ID = 0x101
FAST = settings(max_examples=80, deadline=None)
_channels = itertools.count()

CODEC = ActuatorBusCodec()


def le_fields(data: bytes) -> tuple[int, int, int]:
    """ENCODER_COUNTS by hand from the DBC: bytes 0-2, 3-5 little-endian, byte 6."""
    return int.from_bytes(data[0:3], "little"), int.from_bytes(data[3:6], "little"), data[6]


# ------------------------------------------------------------------------------------------
# Frame strategies
# ------------------------------------------------------------------------------------------

payload = st.binary(min_size=0, max_size=8)


@st.composite
def data_frames(draw: st.DrawFn) -> can.Message:
    extended = draw(st.booleans())
    arb = draw(st.one_of(st.just(ENCODER_ID), st.integers(0, 0x1FFFFFFF if extended else 0x7FF)))
    return can.Message(arbitration_id=arb, is_extended_id=extended, data=draw(payload))


@st.composite
def encoder_id_frames(draw: st.DrawFn) -> can.Message:
    """Standard ID 0x101 with any length, often short: the frames the codec must judge."""
    return can.Message(arbitration_id=ENCODER_ID, is_extended_id=False, data=draw(st.binary(min_size=0, max_size=8)))


@st.composite
def remote_frames(draw: st.DrawFn) -> can.Message:
    extended = draw(st.booleans())
    arb = draw(st.one_of(st.just(ENCODER_ID), st.integers(0, 0x7FF)))
    return can.Message(arbitration_id=arb, is_extended_id=extended, is_remote_frame=True, dlc=draw(st.integers(0, 8)))


@st.composite
def error_frames(draw: st.DrawFn) -> can.Message:
    return can.Message(
        arbitration_id=draw(st.one_of(st.just(ENCODER_ID), st.integers(0, 0x1FFFFFFF))),
        is_extended_id=draw(st.booleans()),
        is_error_frame=True,
        data=draw(payload),
    )


@st.composite
def dlc_mismatch_frames(draw: st.DrawFn) -> can.Message:
    """A frame whose DLC says fewer bytes than it carries (a garbled header)."""
    data = draw(st.binary(min_size=7, max_size=8))
    return can.Message(arbitration_id=ENCODER_ID, is_extended_id=False, data=data, dlc=draw(st.integers(0, 6)), check=False)


@st.composite
def fd_frames(draw: st.DrawFn) -> can.Message:
    """CAN FD frames, on the encoder's ID or another, of any FD length (7 bytes included)."""
    arb = draw(st.one_of(st.just(ENCODER_ID), st.integers(0, 0x7FF)))
    size = draw(st.sampled_from([0, 7, 8, 12, 16, 20, 24, 32, 48, 64]))
    return can.Message(arbitration_id=arb, is_extended_id=False, is_fd=True, data=draw(st.binary(min_size=size, max_size=size)))


any_frame = st.one_of(
    data_frames(), encoder_id_frames(), remote_frames(), error_frames(), dlc_mismatch_frames(), fd_frames()
)


def classify(msg: can.Message) -> str:
    """What the documented rules say of a frame: a reject reason, "other", or "sample"."""
    if msg.is_error_frame:
        return "error_frame"
    if msg.arbitration_id != ENCODER_ID or msg.is_extended_id:
        return "other"
    if msg.is_remote_frame:
        return "remote_frame"
    if msg.is_fd:
        return "fd_frame"
    if msg.dlc < 7 or len(msg.data) < 7:
        return "short_frame"
    if msg.dlc > 7 or len(msg.data) > 7:
        return "long_frame"
    return "sample"


def expected_lost(sequences: list[int]) -> int:
    return sum((b - a) % 256 - 1 for a, b in zip(sequences, sequences[1:]) if (b - a) % 256 > 1)


def sequence_verdicts(sequences: list[int]) -> tuple[list[str], int]:
    """The documented sequence rule, frames in order and the encoders fresh: each decodable frame's
    verdict ("sample"; "duplicate_frame" for the last taken's sequence; "out_of_order" for 1..127
    behind it) and the frames counted lost (those skipped by the steps forward, 1..128)."""
    verdicts: list[str] = []
    taken: list[int] = []
    for seq in sequences:
        ahead = (seq - taken[-1]) % 256 if taken else 1
        verdicts.append("duplicate_frame" if ahead == 0 else "out_of_order" if ahead > 128 else "sample")
        if verdicts[-1] == "sample":
            taken.append(seq)
    return verdicts, expected_lost(taken)


# ------------------------------------------------------------------------------------------
# Codec
# ------------------------------------------------------------------------------------------


@FAST
@given(st.binary(min_size=7, max_size=7))
def test_decode_of_any_7_byte_payload_is_the_dbc_layout(data):
    counts = CODEC.decode_encoder_counts(can.Message(arbitration_id=ENCODER_ID, is_extended_id=False, data=data))
    assert (counts.throttle_count, counts.steering_count, counts.sequence) == le_fields(data)


@FAST
@given(any_frame)
def test_decode_either_gives_the_dbc_fields_or_raises_can_decode_error_with_the_documented_reason(msg):
    kind = classify(msg)
    try:
        counts = CODEC.decode_encoder_counts(msg)
    except CanDecodeError as exc:
        if kind == "other":  # the codec does not look at the ID; the driver filters IDs first
            assert exc.reason in {"error_frame", "remote_frame", "fd_frame", "short_frame", "long_frame"}
        else:
            assert exc.reason == kind
        return
    assert kind in {"sample", "other"}
    assert (counts.throttle_count, counts.steering_count, counts.sequence) == le_fields(bytes(msg.data))


@FAST
@given(st.integers(0, MOD - 1), st.integers(0, MOD - 1), st.integers(0, 255))
def test_encode_then_decode_round_trips_and_is_little_endian(throttle, steering, seq):
    msg = CODEC.encode_encoder_counts(EncoderCounts(throttle, steering, seq))
    assert (msg.arbitration_id, msg.is_extended_id, msg.dlc) == (ENCODER_ID, False, 7)
    assert le_fields(bytes(msg.data)) == (throttle, steering, seq)
    assert CODEC.decode_encoder_counts(msg) == EncoderCounts(throttle, steering, seq)


# ------------------------------------------------------------------------------------------
# 24-bit wrap and lost frames
# ------------------------------------------------------------------------------------------

moves = st.lists(st.integers(-(HALF - 1), HALF - 1), max_size=60)


@FAST
@given(st.integers(0, MOD - 1), st.integers(0, MOD - 1), moves)
def test_counter_wrap_both_directions_round_trips_any_moves_under_half_the_range(start_t, start_s, steps):
    """Throttle moves by +m and steering by -m each frame, through encode/decode and the tracker."""
    tracker = EncoderAngleTracker(DEG_PER_PULSE)
    first = CODEC.encode_encoder_counts(EncoderCounts(start_t, start_s, 0))
    assert tracker.update(CODEC.decode_encoder_counts(first)) == (0.0, 0.0)
    total = 0
    crossings = 0
    for k, m in enumerate(steps, start=1):
        before = total
        total += m
        crossings += ((start_t + total) // MOD != (start_t + before) // MOD) + (
            (start_s - total) // MOD != (start_s - before) // MOD
        )
        frame = CODEC.encode_encoder_counts(EncoderCounts(start_t + total, start_s - total, k))
        throttle_deg, steering_deg = tracker.update(CODEC.decode_encoder_counts(frame))
        assert throttle_deg == total * DEG_PER_PULSE
        assert steering_deg == -total * DEG_PER_PULSE
    assert tracker.wraps == crossings
    assert tracker.lost_frames == 0


@FAST
@given(st.integers(0, MOD - 1), st.integers(0, MOD - 1))
def test_signed_count_delta_is_the_short_way_round(new, old):
    d = signed_count_delta(new, old)
    assert -HALF < d <= HALF
    assert (old + d) % MOD == new


@FAST
@given(st.integers(0, 255), st.lists(st.integers(0, 127), max_size=40))
def test_lost_frames_are_the_frames_skipped_in_the_sequence(first_seq, gaps):
    """Up to 127 frames skipped (a step of 128 forward); a longer step is a late frame (below)."""
    tracker = EncoderAngleTracker(DEG_PER_PULSE)
    seq = first_seq
    tracker.update(EncoderCounts(0, 0, seq))
    for gap in gaps:
        seq = (seq + gap + 1) % 256
        tracker.update(EncoderCounts(0, 0, seq))
    assert tracker.lost_frames == sum(gaps)


@FAST
@given(st.integers(0, 255), st.integers(0, 127), st.integers(1, 127))
def test_a_frame_up_to_127_behind_the_last_is_refused_and_changes_nothing(first_seq, ahead, back):
    tracker = EncoderAngleTracker(DEG_PER_PULSE)
    tracker.update(EncoderCounts(0, 0, first_seq))
    last = (first_seq + ahead + 1) % 256
    angles = tracker.update(EncoderCounts(40, 0, last))
    assert tracker.update(EncoderCounts(7, 7, last - back)) is None and tracker.refusal == "out_of_order"
    assert tracker.update(EncoderCounts(7, 7, last)) is None and tracker.refusal == "duplicate_frame"
    assert tracker.lost_frames == ahead
    assert tracker.update(EncoderCounts(41, 0, last + 1)) == (angles[0] + DEG_PER_PULSE, 0.0)


# ------------------------------------------------------------------------------------------
# EncoderDriver over the memory bus: nothing raises, every reject counted, no garbled sample
# ------------------------------------------------------------------------------------------


def drive(frames: list[can.Message]) -> tuple[EncoderDriver, list]:
    ch = f"can_prop_{next(_channels)}"
    node, hil = MemoryCanBus(ch), MemoryCanBus(ch)
    try:
        drv = EncoderDriver(hil, CODEC, EncoderAngleTracker(DEG_PER_PULSE))
        for m in frames:
            node.send(m)
        out = []
        for k in range(len(frames) // 256 + 2):  # a read takes at most 256 frames
            out += drv.read(0.01 * k)
        return drv, out
    finally:
        node.shutdown()
        hil.shutdown()


@FAST
@given(st.lists(any_frame, max_size=60))
def test_driver_counts_every_frame_by_the_documented_rules_and_samples_only_good_ones(frames):
    kinds = [classify(m) for m in frames]
    decodable = [m for m, k in zip(frames, kinds) if k == "sample"]
    verdicts, lost = sequence_verdicts([m.data[6] for m in decodable])
    good = [m for m, v in zip(decodable, verdicts) if v == "sample"]
    drv, out = drive(frames)
    want = Counter(k for k in kinds + verdicts if k not in ("sample", "other"))
    if lost:
        want["lost_frames"] = lost
    assert drv.health.rejected == want
    assert drv.other_frames == kinds.count("other")
    assert len(out) == len(good) == drv.health.accepted
    assert [s.sequence for s in out] == [m.data[6] for m in good]


@FAST
@given(st.integers(0, MOD - 1), moves, st.lists(st.one_of(data_frames(), remote_frames(), error_frames()), max_size=20))
def test_driver_wrap_round_trip_with_other_traffic_interleaved(start, steps, noise):
    frames = [CODEC.encode_encoder_counts(EncoderCounts(start, start, 0))]
    totals = [0]
    for k, m in enumerate(steps, start=1):
        totals.append(totals[-1] + m)
        frames.append(CODEC.encode_encoder_counts(EncoderCounts(start + totals[-1], start - totals[-1], k)))
    mixed = list(frames)
    for i, n in enumerate(noise):  # noise never has the encoder's standard ID with data
        if classify(n) not in ("sample", "short_frame"):
            mixed.insert(min(len(mixed), 1 + 2 * i), n)
    drv, out = drive(mixed)
    assert [s.throttle_deg for s in out] == [t * DEG_PER_PULSE for t in totals]
    assert [s.steering_deg for s in out] == [-t * DEG_PER_PULSE for t in totals]
    assert drv.tracker.lost_frames == 0


class ScriptedBus(can.BusABC):
    """A bus whose recv returns (or raises) the scripted items in order, then nothing."""

    def __init__(self, items: list[object]) -> None:
        self._items: deque[object] = deque(items)
        super().__init__(channel="scripted")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._items:
            return None, False
        item = self._items.popleft()
        if isinstance(item, BaseException):
            raise item
        return item, False  # type: ignore[return-value]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass


def test_bus_error_is_counted_and_the_next_read_goes_on():
    good = CODEC.encode_encoder_counts(EncoderCounts(10, 20, 1))
    bus = ScriptedBus([can.CanOperationError("bus off"), good])
    drv = EncoderDriver(bus, CODEC, EncoderAngleTracker(DEG_PER_PULSE))
    assert drv.read(0.0) == []
    assert sum(drv.health.rejected.values()) == 1
    assert len(drv.read(0.01)) == 1
    bus.shutdown()


@FAST
@given(st.one_of(error_frames(), remote_frames()))
def test_decode_dac_command_rejects_error_and_remote_frames_by_their_own_reason(msg):
    with pytest.raises(CanDecodeError) as exc:
        CODEC.decode_dac_command(msg)
    assert exc.value.reason == ("error_frame" if msg.is_error_frame else "remote_frame")


def test_garbled_slcan_line_does_not_raise_past_the_encoder_driver():
    """python-can's slcan raises ValueError from recv() on a line it cannot parse (a real adapter on a
    noisy USB serial line): int("XYZ", 16) in SlcanBus._recv_internal.  Shown on pyserial's loop://."""
    bus = can.Bus(interface="slcan", channel="loop://", bitrate=500000, sleep_after_open=0)
    try:
        drv = EncoderDriver(bus, CODEC, EncoderAngleTracker(DEG_PER_PULSE))
        for _ in range(10):  # loop:// echoes the adapter set-up commands; slcan's recv takes one line a call
            assert drv.read(0.0) == []
        good = CODEC.encode_encoder_counts(EncoderCounts(0x123456, 0x654321, 7))
        bus.serialPortOrig.write(b"tXYZ7\r" + b"t1017" + bytes(good.data).hex().upper().encode() + b"\r")
        out = []
        for k in range(10):
            out += drv.read(0.01 * (k + 1))  # must not raise
        assert sum(drv.health.rejected.values()) == 1
        assert [(s.sequence, s.throttle_deg) for s in out] == [(7, 0.0)]
    finally:
        bus.shutdown()


# ------------------------------------------------- FrameLayout against cantools (the oracle)
_VOLTS = st.floats(min_value=-10.0, max_value=10.0 - 2.0 ** -15 * 10, allow_nan=False)


@FAST
@given(tv=_VOLTS, sv=_VOLTS, seq=st.integers(0, 255), enable=st.integers(0, 1), wd=st.integers(0, 1),
       es=st.integers(0, 1), tc=st.integers(0, MOD - 1), sc=st.integers(0, MOD - 1))
def test_frame_layout_packs_and_unpacks_as_cantools_does(tv, sv, seq, enable, wd, es, tc, sc) -> None:
    cases = (
        (CODEC._cmd, {"throttle_volts": tv, "steering_volts": sv, "sequence": seq, "enable": enable}),
        (CODEC._status, {"throttle_volts": tv, "steering_volts": sv, "acked_sequence": seq,
                         "watchdog_tripped": wd, "estop_input": es}),
        (CODEC._enc, {"throttle_count": tc, "steering_count": sc, "sequence": seq}),
    )
    from drivers.can_codec import FrameLayout

    for frame, values in cases:
        layout = FrameLayout(frame)
        data = layout.encode(values)
        assert data == frame.encode(values, strict=False)
        assert layout.decode(data) == frame.decode(data, decode_choices=False)
        assert layout.decode(data, scaling=False) == frame.decode(data, decode_choices=False, scaling=False)


@FAST
@given(payload=st.binary(min_size=6, max_size=8))
def test_frame_layout_decodes_any_payload_as_cantools_does(payload: bytes) -> None:
    from drivers.can_codec import FrameLayout

    for frame in (CODEC._cmd, CODEC._status):
        assert FrameLayout(frame).decode(payload) == frame.decode(payload[: frame.length], decode_choices=False)


def test_frame_layout_refuses_a_value_that_does_not_fit() -> None:
    from drivers.can_codec import FrameLayout

    with pytest.raises(ValueError, match="does not fit"):
        FrameLayout(CODEC._cmd).encode({"throttle_volts": 11.0, "steering_volts": 0.0, "sequence": 0, "enable": 0})


# ------------------------------------------------- frames built by their slots, against the constructor
_MESSAGE_SLOTS = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel",
                  "is_fd", "is_rx", "bitrate_switch", "error_state_indicator", "data", "dlc")


@FAST
@given(arbitration_id=st.integers(0, (1 << 29) - 1), data=st.binary(max_size=8), as_bytearray=st.booleans(),
       timestamp=st.floats(0.0, 1e6), extended=st.booleans(), remote=st.booleans(), error=st.booleans(),
       dlc=st.none() | st.integers(0, 8))
def test_a_frame_built_by_its_slots_is_what_the_constructor_builds(
    arbitration_id, data, as_bytearray, timestamp, extended, remote, error, dlc
) -> None:
    from drivers import can_codec
    from drivers.log_transports import frame_from_dict

    payload = bytearray(data) if as_bytearray else data
    ref = can.Message(arbitration_id=arbitration_id, data=payload, timestamp=timestamp, is_extended_id=extended,
                      is_remote_frame=remote, is_error_frame=error, dlc=dlc)
    fast = can_codec._message_by_slots(arbitration_id, payload, timestamp, extended, remote, error, dlc)
    for name in _MESSAGE_SLOTS:
        assert type(getattr(fast, name)) is type(getattr(ref, name)), name
        assert getattr(fast, name) == getattr(ref, name), name
    assert (fast.data is payload) == (ref.data is payload)  # a bytearray kept, as the constructor keeps it
    # The python-can this project pins takes the fast path, and a recorded frame's dict gives the same.
    assert can_codec._BY_SLOTS
    recorded = {"id": arbitration_id, "data": data, "timestamp": timestamp, "extended": extended, "remote": remote,
                "error": error, "dlc": len(ref.data) if dlc is None else dlc}
    again = frame_from_dict(recorded)
    assert [getattr(again, name) for name in _MESSAGE_SLOTS] == [getattr(ref, name) for name in _MESSAGE_SLOTS]
