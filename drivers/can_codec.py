"""CAN frames of the actuator bus, encoded and decoded from ``configs/boat.dbc``.

The frames are described once, in the DBC file, and cantools does the bit
layout and scaling (docs/drivers.md).  This module adds the project's own parts:

* 24-bit up/down counter wrap: counts are turned into angles by accumulating the
  signed difference between successive counts modulo 2^24, so the angle stays
  continuous when the counter wraps in either direction (Sec. 4.3: "24-bit
  up/down counters"); 0.008675 deg/pulse by default (Table 4-1).
* the zero reference (counts at throttle neutral / wheel centred): given (the config's
  calibrated zero), chosen at the first frame (``first_zero``: ``drivers.encoder_zero`` keeps
  the zero of the core that ran before while the node's counters continue), or taken from the
  first frame (the power-up procedure puts both there);
* the frame sequence counter (8 bits), so lost frames are counted and late ones refused: the
  step from the last frame taken, in (-128, 128], is forward for 1..128 (step - 1 frames lost),
  a repeat for 0 and a late frame for -127..-1 (``sequence_step``).  A late or repeated frame
  is refused (``EncoderAngleTracker.update`` gives None): its counts are older than the sample
  already given, and it is not 255 lost frames.  A frame that comes after a later one was
  counted lost when the later one came (a swapped pair: one lost, one late).  After a silence
  (the driver: the encoders stale) any step is forward, the node may have restarted; and the
  third of refused frames in a row that are in sequence with each other (``RESYNC_AFTER_REFUSED``:
  a node restarted within the stale time, its sequence begun again) is taken, the sequence
  followed from it;
* DAC commands clamped to +-10 V before encoding;
* every decoder takes only the frame the DBC declares: a classic CAN data frame of its length
  (an error, remote, CAN FD, shorter or longer frame is a ``CanDecodeError`` by reason).

cantools' ``Message.encode``/``decode`` validate the whole signal tree and pack
through bitstruct on every call (3-4 us a frame; six frames cross the bus each
simulated tick).  ``FrameLayout`` keeps cantools' own definitions and conversions
(each signal's start bit, length, sign and ``conversion``, read from the DBC) and
does only the packing itself, with integer shifts, for frames whose signals are
all little-endian (ours are); it gives the same bytes and values as cantools
(``tests/test_can_properties.py`` checks it on random values), in loops over the
frame's signals that ``make install`` compiles with the rest of the loop.
The typed frames also encode from and decode to plain field values (``*_fields``)
for the drivers and simulated nodes that use them every tick, and build their
python-can Messages by their slots (checked against the constructor at import).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import can
import cantools

from common.compiled import ROOT
from common.records import Record
from common.signals import finite

COUNTER_MODULUS = 1 << 24
HALF_COUNTER = 1 << 23
SEQUENCE_MODULUS = 1 << 8
HALF_SEQUENCE = 1 << 7
DEFAULT_DBC = ROOT / "configs" / "boat.dbc"  # (ROOT: a compiled module's __file__ is its library's)


class CanDecodeError(ValueError):
    """A frame that does not decode; ``reason`` is the counter key."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


class EncoderCounts(Record):
    _fields = ("throttle_count", "steering_count", "sequence")
    throttle_count: Final[int]
    steering_count: Final[int]
    sequence: Final[int]

    def __init__(self, throttle_count: int, steering_count: int, sequence: int) -> None:
        self.throttle_count = throttle_count
        self.steering_count = steering_count
        self.sequence = sequence


@dataclass(frozen=True, slots=True)
class DacCommand:
    throttle_volts: float
    steering_volts: float
    sequence: int
    enable: bool


@dataclass(frozen=True, slots=True)
class DacStatus:
    throttle_volts: float
    steering_volts: float
    acked_sequence: int
    watchdog_tripped: bool
    estop_input: bool


# How a signal's raw integer and its value relate (``FrameLayout``).
_IDENTITY: Final = 0  # value = raw (cantools' IdentityConversion: counters, flags)
_LINEAR: Final = 1    # value = raw * scale + offset, scale a float (cantools' LinearConversion)
_CALLED: Final = 2    # any other conversion: its own numeric_scaled_to_raw / raw_to_scaled


class _SignalPacking:
    """A signal as the packing reads it, from its cantools definition: start bit, mask, lowest and
    highest raw value, sign bit (0: unsigned), how raw and value relate (the kinds above), scale and
    offset (for _LINEAR) and the conversion itself (for _CALLED)."""

    def __init__(self, sig: Any) -> None:
        n: int = sig.length
        self.start: int = sig.start
        self.mask = (1 << n) - 1
        self.lo, self.hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, self.mask)
        self.sign = (1 << (n - 1)) if sig.is_signed else 0
        conv = sig.conversion
        scale, offset = conv.scale, conv.offset
        self.kind = _CALLED
        if scale == 1 and offset == 0 and type(scale) is int and type(offset) is int:
            self.kind = _IDENTITY
        elif (type(conv) is cantools.database.conversion.LinearConversion and not conv.is_float
              and type(scale) is float and type(offset) in (int, float)):
            self.kind = _LINEAR
        self.scale = float(scale) if self.kind == _LINEAR else 1.0
        self.offset = float(offset) if self.kind == _LINEAR else 0.0
        self.conversion: Any = conv


class FrameLayout:
    """A DBC frame of little-endian integer signals, packed with shifts (cantools' definitions).

    ``encode``/``decode`` take and give a dict by signal name, as cantools does; ``pack``/``unpack``
    (and ``pack_raw``/``unpack_raw``, raw values) take and give the values as a tuple in the order
    of ``names`` (the DBC's, or the ``order`` given), which the codec's typed frames below use: no
    dict per frame.

    The conversions are cantools' own, operation for operation: ``round((value - offset) / scale)``
    to raw and ``raw * scale + offset`` back for a ``LinearConversion`` with a float scale (its
    ``numeric_scaled_to_raw`` and ``raw_to_scaled``, done inline), the conversion's methods for any
    other; raw integers are packed with shifts and masks into the frame's little-endian bytes."""

    def __init__(self, frame: cantools.database.Message, order: tuple[str, ...] | None = None) -> None:
        """``order``: the signal names in the order ``pack``/``unpack`` use (default the DBC's)."""
        self.frame = frame
        self.length: int = frame.length
        by_name: dict[str, Any] = {}
        for sig in frame.signals:
            if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer or sig.multiplexer_ids:
                raise ValueError(f"{frame.name}.{sig.name}: only plain little-endian integer signals are packed here")
            by_name[sig.name] = sig
        if order is not None and sorted(order) != sorted(by_name):
            raise ValueError(f"{frame.name}: order {order} does not name its signals {tuple(by_name)}")
        self.names: tuple[str, ...] = tuple(by_name) if order is None else order
        self._signals = [_SignalPacking(by_name[name]) for name in self.names]

    def _misfit(self, index: int, value: object) -> None:
        raise ValueError(f"{self.frame.name}.{self.names[index]}: {value!r} does not fit in "
                         f"{self._signals[index].mask.bit_length()} bits")

    def _packed(self, values: tuple[Any, ...], scaling: bool) -> bytes:
        if len(values) != len(self._signals):
            raise TypeError(f"{self.frame.name}: {len(self._signals)} values, not {len(values)}")
        packed = 0
        i = 0
        for sig in self._signals:
            v = values[i]
            r: int
            kind = sig.kind
            if not scaling or kind == _IDENTITY:
                r = v if type(v) is int else round(v)
            elif kind == _LINEAR:
                r = round((float(v) - sig.offset) / sig.scale)
            else:
                r = sig.conversion.numeric_scaled_to_raw(v)
            if not sig.lo <= r <= sig.hi:
                self._misfit(i, v)
            packed |= (r & sig.mask) << sig.start
            i += 1
        return packed.to_bytes(self.length, "little")

    def pack(self, *values: Any) -> bytes:
        """The frame's bytes from the signals' values in ``names`` order."""
        return self._packed(values, True)

    def pack_raw(self, *values: Any) -> bytes:
        """The frame's bytes from the signals' raw integers in ``names`` order."""
        return self._packed(values, False)

    # The bytes past the frame's length (a longer payload) are the integer's high bits, which no
    # signal's mask reaches: no slice is needed.

    def unpack(self, data: bytes | bytearray) -> tuple[float | int, ...]:
        """The signals' values in ``names`` order from the frame's first ``length`` bytes."""
        packed = int.from_bytes(data, "little")
        out: list[float | int] = []
        for sig in self._signals:
            r = (packed >> sig.start) & sig.mask
            if r & sig.sign:
                r -= sig.mask + 1
            kind = sig.kind
            if kind == _IDENTITY:
                out.append(r)
            elif kind == _LINEAR:
                out.append(r * sig.scale + sig.offset)
            else:
                out.append(sig.conversion.raw_to_scaled(r, False))
        return tuple(out)

    def unpack_raw(self, data: bytes | bytearray) -> tuple[int, ...]:
        """The signals' raw integers in ``names`` order from the frame's first ``length`` bytes."""
        packed = int.from_bytes(data, "little")
        out: list[int] = []
        for sig in self._signals:
            r = (packed >> sig.start) & sig.mask
            if r & sig.sign:
                r -= sig.mask + 1
            out.append(r)
        return tuple(out)

    def encode(self, values: dict[str, float | int], scaling: bool = True) -> bytes:
        """The frame's bytes, as ``Message.encode(values, strict=False)`` packs them."""
        return self._packed(tuple([values[name] for name in self.names]), scaling)

    def decode(self, data: bytes, scaling: bool = True) -> dict[str, float | int]:
        """The signals' values, as ``Message.decode(data, decode_choices=False, scaling=...)`` gives them."""
        return dict(zip(self.names, (self.unpack if scaling else self.unpack_raw)(data)))


# The python-can Message of a frame on the bus, as the constructor makes it:
# ``can.Message(arbitration_id=..., data=..., is_extended_id=..., is_remote_frame=...,
# is_error_frame=..., dlc=..., timestamp=...)``, the other parameters left at their defaults.
_FRAME_SLOTS: Final = frozenset({
    "timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel", "is_fd",
    "is_rx", "bitrate_switch", "error_state_indicator", "data", "dlc",
})

_MESSAGE: Final = can.Message


def _message_by_constructor(
    arbitration_id: int, data: bytes | bytearray, timestamp: float, extended: bool = False,
    remote: bool = False, error: bool = False, dlc: int | None = None,
) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended, is_remote_frame=remote,
                       is_error_frame=error, dlc=dlc, timestamp=timestamp)


def _message_by_slots(
    arbitration_id: int, data: bytes | bytearray, timestamp: float, extended: bool = False,
    remote: bool = False, error: bool = False, dlc: int | None = None,
) -> can.Message:
    """The same Message with its slots set as the constructor sets them, without binding its
    thirteen keyword parameters (a third of the cost of a frame; three frames a tick)."""
    msg = object.__new__(_MESSAGE)
    msg.timestamp = timestamp
    msg.arbitration_id = arbitration_id
    msg.is_extended_id = extended
    msg.is_remote_frame = remote
    msg.is_error_frame = error
    msg.channel = None
    msg.is_fd = False
    msg.is_rx = True
    msg.bitrate_switch = False
    msg.error_state_indicator = False
    # As the constructor: a remote frame carries no data, a bytearray is kept, anything else copied.
    payload = bytearray() if remote else data if type(data) is bytearray else bytearray(data)
    msg.data = payload
    msg.dlc = len(payload) if dlc is None else dlc
    return msg


def _slots_make_what_the_constructor_makes() -> bool:
    """Whether ``_message_by_slots`` makes what python-can's constructor makes (the same slots, set
    to the same values, for a data frame, an extended remote frame and an error frame)."""
    slots = set(getattr(can.Message, "__slots__", ())) - {"__weakref__"}
    cases: list[tuple[Any, ...]] = [
        (0x123, b"\x01\x02\x03", 1.5),
        (0x1ABCDEF, bytearray(b"\x01"), 2.5, True, True, False, 4),
        (0x0, b"\x00" * 8, 0.0, False, False, True, None),
    ]
    same = slots == _FRAME_SLOTS
    for case in cases:
        ref, fast = _message_by_constructor(*case), _message_by_slots(*case)
        same = same and not hasattr(ref, "__dict__") and all(
            type(getattr(ref, name)) is type(getattr(fast, name)) and getattr(ref, name) == getattr(fast, name)
            for name in _FRAME_SLOTS
        )
    return same


_BY_SLOTS: Final = _slots_make_what_the_constructor_makes()


def new_frame(
    arbitration_id: int, data: bytes | bytearray, timestamp: float, extended: bool = False,
    remote: bool = False, error: bool = False, dlc: int | None = None,
) -> can.Message:
    """A python-can Message as its constructor makes it: by its slots, or by the constructor when a
    python-can's Message differs (it keeps working)."""
    if _BY_SLOTS:
        return _message_by_slots(arbitration_id, data, timestamp, extended, remote, error, dlc)
    return _message_by_constructor(arbitration_id, data, timestamp, extended, remote, error, dlc)


class ActuatorBusCodec:
    """Encode/decode the frames of the DBC; pure (no bus)."""

    def __init__(self, dbc_path: Path | str = DEFAULT_DBC) -> None:
        db = cantools.database.load_file(str(dbc_path))
        if not isinstance(db, cantools.database.can.Database):
            raise ValueError(f"{dbc_path}: not a CAN database (DBC)")
        self.db = db
        self._enc = self.db.get_message_by_name("ENCODER_COUNTS")
        self._cmd = self.db.get_message_by_name("DAC_COMMAND")
        self._status = self.db.get_message_by_name("DAC_STATUS")
        for frame in (self._enc, self._cmd, self._status):
            if frame.is_fd:  # the frames are sent and checked as classic CAN (``_check_frame``)
                raise ValueError(f"{dbc_path}: {frame.name} is a CAN FD frame; the actuator bus is classic CAN")
        # The typed frames below pack and unpack by position, in these orders.
        self._enc_layout = FrameLayout(self._enc, ("throttle_count", "steering_count", "sequence"))
        self._cmd_layout = FrameLayout(self._cmd, ("throttle_volts", "steering_volts", "sequence", "enable"))
        self._status_layout = FrameLayout(
            self._status, ("throttle_volts", "steering_volts", "acked_sequence", "watchdog_tripped", "estop_input")
        )
        self.encoder_id = self._enc.frame_id
        self.command_id = self._cmd.frame_id
        self.status_id = self._status.frame_id
        self.volt_lsb = float(self._cmd.get_signal_by_name("throttle_volts").scale)

    # Each frame encodes from its dataclass or, with ``*_fields``, from the fields' values (what the
    # drivers and the simulated nodes call each tick: no dataclass built only to be taken apart).

    def encode_encoder_counts(self, counts: EncoderCounts, timestamp: float = 0.0) -> can.Message:
        return self.encode_encoder_counts_fields(
            counts.throttle_count, counts.steering_count, counts.sequence, timestamp
        )

    def encode_encoder_counts_fields(
        self, throttle_count: int, steering_count: int, sequence: int, timestamp: float = 0.0
    ) -> can.Message:
        data = self._enc_layout.pack(
            throttle_count % COUNTER_MODULUS, steering_count % COUNTER_MODULUS, sequence % 256
        )  # every value is reduced into its field's range
        return new_frame(self.encoder_id, data, timestamp)

    @staticmethod
    def _check_frame(msg: can.Message, frame: cantools.database.Message, length: int) -> None:
        """CanDecodeError with the reason unless ``msg`` is the classic CAN data frame of ``length``
        bytes that the DBC declares ``frame`` to be: an error frame, a remote frame, a CAN FD frame
        (``fd_frame``: the DBC declares none, and an FD frame on the encoder's ID is not its counters),
        fewer bytes (DLC or data) than the frame holds (``short_frame``) or more (``long_frame``: not
        the frame the DBC describes; its bytes would otherwise be read as if they were).  The typed
        decoders below then unpack ``msg.data`` in place."""
        if msg.is_error_frame:
            raise CanDecodeError("error_frame", "CAN error frame")
        if msg.is_remote_frame:
            raise CanDecodeError("remote_frame", "remote frame carries no data")
        if msg.is_fd:
            raise CanDecodeError("fd_frame", f"CAN FD frame of {len(msg.data)} bytes on {frame.name}'s ID")
        n = len(msg.data)
        if msg.dlc < length or n < length:
            raise CanDecodeError("short_frame", f"{frame.name} needs {length} bytes, got {n} (DLC {msg.dlc})")
        if msg.dlc > length or n > length:
            raise CanDecodeError("long_frame", f"{frame.name} has {length} bytes, got {n} (DLC {msg.dlc})")

    def decode_encoder_counts(self, msg: can.Message) -> EncoderCounts:
        layout = self._enc_layout
        self._check_frame(msg, self._enc, layout.length)
        throttle, steering, sequence = layout.unpack_raw(msg.data)
        return EncoderCounts(int(throttle), int(steering), int(sequence))

    def clamp_volts(self, volts: float) -> float:
        if not finite(volts):
            return 0.0
        # max(-10.0, min(10.0 - lsb, volts)), spelled as the comparisons min/max make (same value,
        # without two builtin calls: six clamps a tick).
        high = 10.0 - self.volt_lsb
        v = volts if volts < high else high
        return v if v > -10.0 else -10.0

    def encode_dac_command(self, command: DacCommand, timestamp: float = 0.0) -> can.Message:
        return self.encode_dac_command_fields(
            command.throttle_volts, command.steering_volts, command.sequence, command.enable, timestamp
        )

    def encode_dac_command_fields(
        self, throttle_volts: float, steering_volts: float, sequence: int, enable: bool, timestamp: float = 0.0
    ) -> can.Message:
        data = self._cmd_layout.pack(
            self.clamp_volts(throttle_volts),
            self.clamp_volts(steering_volts),
            sequence % 256,
            1 if enable else 0,
        )
        return new_frame(self.command_id, data, timestamp)

    def decode_dac_command(self, msg: can.Message) -> DacCommand:
        return DacCommand(*self.decode_dac_command_fields(msg))

    def decode_dac_command_fields(self, msg: can.Message) -> tuple[float, float, int, bool]:
        """``decode_dac_command``'s fields as a tuple (throttle_volts, steering_volts, sequence, enable)."""
        layout = self._cmd_layout
        self._check_frame(msg, self._cmd, layout.length)
        tv, sv, sequence, enable = layout.unpack(msg.data)
        return float(tv), float(sv), int(sequence), bool(enable)

    def encode_dac_status(self, status: DacStatus, timestamp: float = 0.0) -> can.Message:
        return self.encode_dac_status_fields(
            status.throttle_volts, status.steering_volts, status.acked_sequence, status.watchdog_tripped,
            status.estop_input, timestamp,
        )

    def encode_dac_status_fields(
        self, throttle_volts: float, steering_volts: float, acked_sequence: int, watchdog_tripped: bool,
        estop_input: bool, timestamp: float = 0.0,
    ) -> can.Message:
        data = self._status_layout.pack(
            self.clamp_volts(throttle_volts),
            self.clamp_volts(steering_volts),
            acked_sequence % 256,
            1 if watchdog_tripped else 0,
            1 if estop_input else 0,
        )
        return new_frame(self.status_id, data, timestamp)

    def decode_dac_status(self, msg: can.Message) -> DacStatus:
        return DacStatus(*self.decode_dac_status_fields(msg))

    def decode_dac_status_fields(self, msg: can.Message) -> tuple[float, float, int, bool, bool]:
        """``decode_dac_status``'s fields as a tuple (throttle_volts, steering_volts, acked_sequence,
        watchdog_tripped, estop_input)."""
        layout = self._status_layout
        self._check_frame(msg, self._status, layout.length)
        tv, sv, acked, watchdog, estop = layout.unpack(msg.data)
        return float(tv), float(sv), int(acked), bool(watchdog), bool(estop)


def signed_count_delta(new: int, old: int) -> int:
    """Difference of two 24-bit counter readings, in (-2^23, 2^23]: the counter's wrap undone."""
    d = (new - old) % COUNTER_MODULUS
    return d - COUNTER_MODULUS if d > HALF_COUNTER else d


RESYNC_AFTER_REFUSED = 3  # refused frames in a row, each the one after the other: the sequence began again


def sequence_step(new: int, last: int) -> int:
    """Step of the 8-bit frame sequence from ``last`` to ``new``, in (-128, 128]: > 0 forward (the
    frames between lost), 0 the same frame again, < 0 a frame older than the last (late)."""
    d = (new - last) % SEQUENCE_MODULUS
    return d - SEQUENCE_MODULUS if d > HALF_SEQUENCE else d


class EncoderAngleTracker:
    """Counts -> continuous angles (deg) with wrap handling, zero reference, lost-frame counting and
    late or repeated frames refused (the module docstring).

    ``deg_per_pulse``: the encoders' scale, one value for both or (throttle, steering);
    ``zero_counts``: the zero, given; else ``first_zero(throttle_count, steering_count)`` gives it at
    the first frame (``drivers.encoder_zero.EncoderZero.choose``), else the first frame's counts."""

    def __init__(
        self,
        deg_per_pulse: float | tuple[float, float],
        zero_counts: tuple[int, int] | None = None,
        first_zero: Callable[[int, int], tuple[int, int]] | None = None,
    ) -> None:
        scale = deg_per_pulse if isinstance(deg_per_pulse, tuple) else (deg_per_pulse, deg_per_pulse)
        self.throttle_deg_per_pulse, self.steering_deg_per_pulse = scale
        self.zero_counts = zero_counts
        self.first_zero = first_zero
        self._last: EncoderCounts | None = None
        self._pulses = [0, 0]
        self.lost_frames = 0
        self.wraps = 0
        self.refusal = ""  # why ``update`` last gave None: "out_of_order" or "duplicate_frame"
        self.refused_in_row = 0  # refused frames in a row, each in sequence with the one before
        self._refused_sequence = -1  # the last refused frame's sequence number (-1: none)
        self.resyncs = 0  # times the sequence was taken up again after RESYNC_AFTER_REFUSED refusals

    def update(self, counts: EncoderCounts, in_order: bool = True) -> tuple[float, float] | None:
        """The angles after this frame; None for a frame refused (``refusal`` says why), nothing changed.

        ``in_order``: the frames come in sequence (the driver: while the encoders are fresh), so a
        step back (``sequence_step`` < 0) is a late frame and 0 a repeated one, refused unless it is
        the ``RESYNC_AFTER_REFUSED``-th in a row (then taken: the sequence began again).  False
        (after a silence): every frame is taken, the step forward modulo 256 minus one counted lost."""
        last = self._last
        if last is None:
            if self.zero_counts is None:
                first_zero = self.first_zero
                self.zero_counts = ((counts.throttle_count, counts.steering_count) if first_zero is None
                                    else first_zero(counts.throttle_count, counts.steering_count))
            self._pulses = [
                signed_count_delta(counts.throttle_count, self.zero_counts[0]),
                signed_count_delta(counts.steering_count, self.zero_counts[1]),
            ]
        else:
            if in_order:
                step = sequence_step(counts.sequence, last.sequence)
                if step <= 0:
                    follows = (self._refused_sequence >= 0
                               and sequence_step(counts.sequence, self._refused_sequence) == 1)
                    self.refused_in_row = self.refused_in_row + 1 if follows else 1
                    self._refused_sequence = counts.sequence
                    if self.refused_in_row < RESYNC_AFTER_REFUSED:
                        self.refusal = "out_of_order" if step else "duplicate_frame"
                        return None
                    self.resyncs += 1
                    step = 1  # taken up again from this frame: nothing counted lost
            else:
                step = (counts.sequence - last.sequence) % SEQUENCE_MODULUS
            if step > 1:
                self.lost_frames += step - 1
            pulses = self._pulses
            # The two counters, throttle then steering (written out: one frame a tick).
            new, old = counts.throttle_count, last.throttle_count
            delta = signed_count_delta(new, old)
            if (old + delta) != new:  # crossed 0 <-> 2^24 - 1
                self.wraps += 1
            pulses[0] += delta
            new, old = counts.steering_count, last.steering_count
            delta = signed_count_delta(new, old)
            if (old + delta) != new:
                self.wraps += 1
            pulses[1] += delta
        self._last = counts
        self.refused_in_row, self._refused_sequence = 0, -1
        return self._pulses[0] * self.throttle_deg_per_pulse, self._pulses[1] * self.steering_deg_per_pulse

    @property
    def last_counts(self) -> EncoderCounts | None:
        """The last frame taken (None before the first)."""
        return self._last
