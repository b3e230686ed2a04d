"""CAN frames of the actuator bus, encoded and decoded from ``configs/boat.dbc``.

The frames are described once, in the DBC file, and cantools does the bit
layout and scaling (docs/drivers.md).  This module adds the project's own parts:

* 24-bit up/down counter wrap: counts are turned into angles by accumulating the
  signed difference between successive counts modulo 2^24, so the angle stays
  continuous when the counter wraps in either direction (Sec. 4.3: "24-bit
  up/down counters"); 0.008675 deg/pulse by default (Table 4-1).
* the zero reference (counts at throttle neutral / wheel centred), taken from the
  first frame (the power-up procedure puts both there) or given in the config;
* the frame sequence counter, so lost frames are counted;
* DAC commands clamped to +-10 V before encoding.

cantools' ``Message.encode``/``decode`` validate the whole signal tree and pack
through bitstruct on every call (3-4 us a frame; six frames cross the bus each
simulated tick).  ``FrameLayout`` keeps cantools' own definitions and conversions
(each signal's start bit, length, sign and ``conversion``, read from the DBC) and
does only the packing itself, with integer shifts, for frames whose signals are
all little-endian (ours are); it gives the same bytes and values as cantools
(``tests/test_can_properties.py`` checks it on random values) at under 1 us, each
frame's packing compiled into straight-line functions (``FrameLayout.source``).
The typed frames also encode from and decode to plain field values (``*_fields``)
for the drivers and simulated nodes that use them every tick, and build their
python-can Messages by their slots (checked against the constructor at import).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import can
import cantools

from common.compiled import ROOT
from common.records import Record
from common.signals import finite

COUNTER_MODULUS = 1 << 24
HALF_COUNTER = 1 << 23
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


def _linear(conversion: object) -> tuple[object, object] | None:
    """(scale, offset) of a plain cantools ``LinearConversion`` (integer raw values), else None.

    For those the packing below does cantools' own arithmetic inline, operation for operation:
    ``round((value - offset) / scale)`` to raw (``numeric_scaled_to_raw``) and ``raw * scale + offset``
    back (``raw_to_scaled``), skipping two method calls a signal.  Any other conversion is called."""
    if type(conversion) is cantools.database.conversion.LinearConversion and not conversion.is_float:
        return conversion.scale, conversion.offset
    return None


class FrameLayout:
    """A DBC frame of little-endian integer signals, packed with shifts (cantools' definitions).

    ``encode``/``decode`` take and give a dict by signal name, as cantools does; ``pack``/``unpack``
    (and ``pack_raw``/``unpack_raw``, raw values) take and give the values as a tuple in the order
    of ``names`` (the DBC's, or the ``order`` given), which the codec's typed frames below use: no
    dict per frame."""

    def __init__(self, frame: cantools.database.Message, order: tuple[str, ...] | None = None) -> None:
        """``order``: the signal names in the order ``pack``/``unpack`` use (default the DBC's)."""
        self.frame = frame
        self.length = frame.length
        # name, start bit, mask, lowest and highest raw value, sign bit (0: unsigned), the conversion
        # (None where it is the identity: scale 1, offset 0, as for counters and flags).
        self.fields: list[tuple[str, int, int, int, int, int, object]] = []
        for sig in frame.signals:
            if sig.byte_order != "little_endian" or sig.is_float or sig.is_multiplexer or sig.multiplexer_ids:
                raise ValueError(f"{frame.name}.{sig.name}: only plain little-endian integer signals are packed here")
            n = sig.length
            lo, hi = (-(1 << (n - 1)), (1 << (n - 1)) - 1) if sig.is_signed else (0, (1 << n) - 1)
            conv = sig.conversion
            identity = conv.scale == 1 and conv.offset == 0 and isinstance(conv.scale, int) and isinstance(conv.offset, int)
            self.fields.append((sig.name, sig.start, (1 << n) - 1, lo, hi, (1 << (n - 1)) if sig.is_signed else 0,
                                None if identity else conv))
        if order is not None:
            by_name = {f[0]: f for f in self.fields}
            if sorted(order) != sorted(by_name):
                raise ValueError(f"{frame.name}: order {order} does not name its signals {tuple(by_name)}")
            self.fields = [by_name[name] for name in order]
        self.names = tuple(f[0] for f in self.fields)
        # The fields again with each conversion's (scale, offset) when it is a plain linear one.
        self._fast = tuple(
            (name, start, mask, lo, hi, sign, conversion, None if conversion is None else _linear(conversion))
            for name, start, mask, lo, hi, sign, conversion in self.fields
        )
        self._compile()

    def _misfit(self, index: int, value: object) -> None:
        name, mask = self._fast[index][0], self._fast[index][2]
        raise ValueError(f"{self.frame.name}.{name}: {value!r} does not fit in {mask.bit_length()} bits")

    def _compile(self) -> None:
        """The packing as functions of this frame: ``pack(*values)`` / ``unpack(data)`` with the
        conversions, ``pack_raw`` / ``unpack_raw`` without (raw integer values), each a straight line
        of the fields' shifts, masks, bounds and conversions (written in as ``dataclasses`` writes an
        ``__init__``; several frames cross the bus every tick, and a loop over the fields costs nearly
        twice as much).  The source is kept in ``self.source``; for DAC_STATUS it reads::

            def pack(v0, v1, v2, v3, v4):
                r0 = round((v0 - offset0) / scale0)
                if not -32768 <= r0 <= 32767: _misfit(0, v0)
                ...
                r4 = round(v4)
                if not 0 <= r4 <= 1: _misfit(4, v4)
                return ((r0 & 65535) << 0 | (r1 & 65535) << 16 | ... | (r4 & 1) << 41).to_bytes(6, 'little')
            def unpack(data):
                packed = int.from_bytes(data[:6], 'little')
                r0 = (packed >> 0) & 65535
                if r0 & 32768: r0 -= 65536
                ...
                return (r0 * scale0 + offset0, r1 * scale1 + offset1, r2, r3, r4, )

        The conversions are cantools' own: ``round((value - offset) / scale)`` and ``raw * scale + offset``
        for a ``LinearConversion`` (its ``numeric_scaled_to_raw``/``raw_to_scaled``, operation for
        operation), the conversion's methods for any other."""
        namespace: dict[str, object] = {"_misfit": self._misfit}
        args: list[str] = []
        pack_body: list[str] = []
        pack_raw_body: list[str] = []
        unpack_body: list[str] = []
        shifted: list[str] = []
        scaled: list[str] = []
        raw: list[str] = []
        for i, (_name, start, mask, lo, hi, sign, conversion, linear) in enumerate(self._fast):
            v, r = f"v{i}", f"r{i}"
            if conversion is None:
                to_raw, to_value = f"round({v})", r
            elif linear is not None:
                namespace[f"scale{i}"], namespace[f"offset{i}"] = linear
                to_raw, to_value = f"round(({v} - offset{i}) / scale{i})", f"{r} * scale{i} + offset{i}"
            else:
                namespace[f"conversion{i}"] = conversion
                to_raw = f"conversion{i}.numeric_scaled_to_raw({v})"
                to_value = f"conversion{i}.raw_to_scaled({r}, False)"
            bounds = f"    if not {lo} <= {r} <= {hi}: _misfit({i}, {v})"
            args.append(v)
            pack_body += [f"    {r} = {to_raw}", bounds]
            pack_raw_body += [f"    {r} = round({v})", bounds]
            shifted.append(f"({r} & {mask}) << {start}")
            unpack_body.append(f"    {r} = (packed >> {start}) & {mask}")
            if sign:
                unpack_body.append(f"    if {r} & {sign}: {r} -= {mask + 1}")
            scaled.append(to_value)
            raw.append(r)
        signature = ", ".join(args)
        packed = f"    return ({' | '.join(shifted) or '0'}).to_bytes({self.length}, 'little')"
        head = f"    packed = int.from_bytes(data[:{self.length}], 'little')"
        self.source = "\n".join([
            f"def pack({signature}):", *pack_body, packed,
            f"def pack_raw({signature}):", *pack_raw_body, packed,
            "def unpack(data):", head, *unpack_body, f"    return ({''.join(x + ', ' for x in scaled)})",
            "def unpack_raw(data):", head, *unpack_body, f"    return ({''.join(x + ', ' for x in raw)})",
        ]) + "\n"
        exec(compile(self.source, f"<FrameLayout {self.frame.name}>", "exec"), namespace)
        # The signals' values in ``names`` order -> the frame's bytes, and back.
        self.pack: Callable[..., bytes] = namespace["pack"]  # type: ignore[assignment]
        self.pack_raw: Callable[..., bytes] = namespace["pack_raw"]  # type: ignore[assignment]
        self.unpack: Callable[[bytes | bytearray], tuple[float | int, ...]]
        self.unpack = namespace["unpack"]  # type: ignore[assignment]
        self.unpack_raw: Callable[[bytes | bytearray], tuple[int, ...]]
        self.unpack_raw = namespace["unpack_raw"]  # type: ignore[assignment]

    def encode(self, values: dict[str, float | int], scaling: bool = True) -> bytes:
        """The frame's bytes, as ``Message.encode(values, strict=False)`` packs them."""
        return (self.pack if scaling else self.pack_raw)(*[values[name] for name in self.names])

    def decode(self, data: bytes, scaling: bool = True) -> dict[str, float | int]:
        """The signals' values, as ``Message.decode(data, decode_choices=False, scaling=...)`` gives them."""
        return dict(zip(self.names, (self.unpack if scaling else self.unpack_raw)(data)))


# The python-can Message of a standard data frame, as the constructor makes it:
# ``can.Message(arbitration_id=..., data=..., is_extended_id=False, timestamp=...)``.
_FRAME_SLOTS: Final = frozenset({
    "timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel", "is_fd",
    "is_rx", "bitrate_switch", "error_state_indicator", "data", "dlc",
})


def _message_by_constructor(arbitration_id: int, data: bytes, timestamp: float) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, timestamp=timestamp)


def _message_by_slots(arbitration_id: int, data: bytes, timestamp: float) -> can.Message:
    """The same Message with its slots set as the constructor sets them, without binding its
    thirteen keyword parameters (a third of the cost of a frame; three frames a tick)."""
    msg = object.__new__(can.Message)
    msg.timestamp = timestamp
    msg.arbitration_id = arbitration_id
    msg.is_extended_id = False
    msg.is_remote_frame = False
    msg.is_error_frame = False
    msg.channel = None
    msg.is_fd = False
    msg.is_rx = True
    msg.bitrate_switch = False
    msg.error_state_indicator = False
    msg.data = bytearray(data)
    msg.dlc = len(msg.data)
    return msg


def _frame_maker() -> Callable[[int, bytes, float], can.Message]:
    """``_message_by_slots`` if it makes what python-can's constructor makes (the same slots, set to
    the same values), else the constructor: a python-can whose Message differs keeps working."""
    slots = set(getattr(can.Message, "__slots__", ())) - {"__weakref__"}
    ref = _message_by_constructor(0x123, b"\x01\x02\x03", 1.5)
    fast = _message_by_slots(0x123, b"\x01\x02\x03", 1.5)
    same = slots == _FRAME_SLOTS and not hasattr(ref, "__dict__") and all(
        type(getattr(ref, name)) is type(getattr(fast, name)) and getattr(ref, name) == getattr(fast, name)
        for name in _FRAME_SLOTS
    )
    return _message_by_slots if same else _message_by_constructor


_new_frame: Final = _frame_maker()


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
        return _new_frame(self.encoder_id, data, timestamp)

    @staticmethod
    def _check_frame(msg: can.Message, frame: cantools.database.Message, length: int) -> None:
        """CanDecodeError with the reason unless ``msg`` carries the ``length`` data bytes of ``frame``:
        an error frame, a remote frame, or fewer bytes (DLC or data) than the DBC frame holds.  The
        typed decoders below then unpack ``msg.data`` in place (its first ``length`` bytes)."""
        if msg.is_error_frame:
            raise CanDecodeError("error_frame", "CAN error frame")
        if msg.is_remote_frame:
            raise CanDecodeError("remote_frame", "remote frame carries no data")
        if msg.dlc < length or len(msg.data) < length:
            raise CanDecodeError("short_frame", f"{frame.name} needs {length} bytes, got {len(msg.data)}")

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
        return _new_frame(self.command_id, data, timestamp)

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
        return _new_frame(self.status_id, data, timestamp)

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


class EncoderAngleTracker:
    """Counts -> continuous angles (deg) with wrap handling, zero reference and lost-frame detection.

    ``deg_per_pulse``: the encoders' scale, one value for both or (throttle, steering)."""

    def __init__(
        self,
        deg_per_pulse: float | tuple[float, float],
        zero_counts: tuple[int, int] | None = None,
    ) -> None:
        scale = deg_per_pulse if isinstance(deg_per_pulse, tuple) else (deg_per_pulse, deg_per_pulse)
        self.throttle_deg_per_pulse, self.steering_deg_per_pulse = scale
        self.zero_counts = zero_counts
        self._last: EncoderCounts | None = None
        self._pulses = [0, 0]
        self.lost_frames = 0
        self.wraps = 0

    def update(self, counts: EncoderCounts) -> tuple[float, float]:
        last = self._last
        if last is None:
            if self.zero_counts is None:
                self.zero_counts = (counts.throttle_count, counts.steering_count)
            self._pulses = [
                signed_count_delta(counts.throttle_count, self.zero_counts[0]),
                signed_count_delta(counts.steering_count, self.zero_counts[1]),
            ]
        else:
            gap = (counts.sequence - last.sequence) % 256
            if gap > 1:
                self.lost_frames += gap - 1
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
        return self._pulses[0] * self.throttle_deg_per_pulse, self._pulses[1] * self.steering_deg_per_pulse
