"""CAN frames of the actuator bus, encoded and decoded from ``configs/boat.dbc``.

The frames are described once, in the DBC file, and cantools does the bit
layout and scaling (DESIGN.md).  This module adds the project's own parts:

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
(``tests/test_can_properties.py`` checks it on random values) at under 1 us.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import can
import cantools

COUNTER_MODULUS = 1 << 24
HALF_COUNTER = 1 << 23
DEFAULT_DBC = Path(__file__).resolve().parents[1] / "configs" / "boat.dbc"


class CanDecodeError(ValueError):
    """A frame that does not decode; ``reason`` is the counter key."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


@dataclass(frozen=True, slots=True)
class EncoderCounts:
    throttle_count: int
    steering_count: int
    sequence: int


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


class FrameLayout:
    """A DBC frame of little-endian integer signals, packed with shifts (cantools' definitions)."""

    def __init__(self, frame: cantools.database.Message) -> None:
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

    def encode(self, values: dict[str, float | int], scaling: bool = True) -> bytes:
        """The frame's bytes, as ``Message.encode(values, strict=False)`` packs them."""
        packed = 0
        for name, start, mask, lo, hi, _sign, conversion in self.fields:
            value = values[name]
            raw = conversion.numeric_scaled_to_raw(value) if scaling and conversion is not None else round(value)  # type: ignore[attr-defined]
            if not lo <= raw <= hi:
                raise ValueError(f"{self.frame.name}.{name}: {value!r} does not fit in {mask.bit_length()} bits")
            packed |= (raw & mask) << start
        return packed.to_bytes(self.length, "little")

    def decode(self, data: bytes, scaling: bool = True) -> dict[str, float | int]:
        """The signals' values, as ``Message.decode(data, decode_choices=False, scaling=...)`` gives them."""
        packed = int.from_bytes(data[: self.length], "little")
        out: dict[str, float | int] = {}
        for name, start, mask, _lo, _hi, sign, conversion in self.fields:
            raw = (packed >> start) & mask
            if sign and raw & sign:
                raw -= mask + 1
            out[name] = conversion.raw_to_scaled(raw, False) if scaling and conversion is not None else raw  # type: ignore[attr-defined]
        return out


class ActuatorBusCodec:
    """Encode/decode the frames of the DBC; pure (no bus)."""

    def __init__(self, dbc_path: Path | str = DEFAULT_DBC) -> None:
        self.db = cantools.database.load_file(str(dbc_path))
        self._enc = self.db.get_message_by_name("ENCODER_COUNTS")
        self._cmd = self.db.get_message_by_name("DAC_COMMAND")
        self._status = self.db.get_message_by_name("DAC_STATUS")
        self._enc_layout = FrameLayout(self._enc)
        self._cmd_layout = FrameLayout(self._cmd)
        self._status_layout = FrameLayout(self._status)
        self.encoder_id = self._enc.frame_id
        self.command_id = self._cmd.frame_id
        self.status_id = self._status.frame_id
        self.volt_lsb = float(self._cmd.get_signal_by_name("throttle_volts").scale)

    def encode_encoder_counts(self, counts: EncoderCounts, timestamp: float = 0.0) -> can.Message:
        data = self._enc_layout.encode(
            {
                "throttle_count": counts.throttle_count % COUNTER_MODULUS,
                "steering_count": counts.steering_count % COUNTER_MODULUS,
                "sequence": counts.sequence % 256,
            },
        )  # every value is reduced into its field's range above
        return can.Message(arbitration_id=self.encoder_id, data=data, is_extended_id=False, timestamp=timestamp)

    @staticmethod
    def _payload(msg: can.Message, frame: cantools.database.Message) -> bytes:
        """The frame's data bytes, or CanDecodeError with the reason: an error frame, a remote frame,
        or fewer bytes (DLC or data) than the DBC frame holds."""
        if msg.is_error_frame:
            raise CanDecodeError("error_frame", "CAN error frame")
        if msg.is_remote_frame:
            raise CanDecodeError("remote_frame", "remote frame carries no data")
        if msg.dlc < frame.length or len(msg.data) < frame.length:
            raise CanDecodeError("short_frame", f"{frame.name} needs {frame.length} bytes, got {len(msg.data)}")
        return bytes(msg.data[: frame.length])

    def decode_encoder_counts(self, msg: can.Message) -> EncoderCounts:
        values = self._enc_layout.decode(self._payload(msg, self._enc), scaling=False)
        return EncoderCounts(int(values["throttle_count"]), int(values["steering_count"]), int(values["sequence"]))

    def clamp_volts(self, volts: float) -> float:
        if not math.isfinite(volts):
            return 0.0
        return max(-10.0, min(10.0 - self.volt_lsb, volts))

    def encode_dac_command(self, command: DacCommand, timestamp: float = 0.0) -> can.Message:
        data = self._cmd_layout.encode(
            {
                "throttle_volts": self.clamp_volts(command.throttle_volts),
                "steering_volts": self.clamp_volts(command.steering_volts),
                "sequence": command.sequence % 256,
                "enable": 1 if command.enable else 0,
            },
        )
        return can.Message(arbitration_id=self.command_id, data=data, is_extended_id=False, timestamp=timestamp)

    def decode_dac_command(self, msg: can.Message) -> DacCommand:
        values = self._cmd_layout.decode(self._payload(msg, self._cmd))
        return DacCommand(
            float(values["throttle_volts"]), float(values["steering_volts"]), int(values["sequence"]), bool(values["enable"])
        )

    def encode_dac_status(self, status: DacStatus, timestamp: float = 0.0) -> can.Message:
        data = self._status_layout.encode(
            {
                "throttle_volts": self.clamp_volts(status.throttle_volts),
                "steering_volts": self.clamp_volts(status.steering_volts),
                "acked_sequence": status.acked_sequence % 256,
                "watchdog_tripped": 1 if status.watchdog_tripped else 0,
                "estop_input": 1 if status.estop_input else 0,
            },
        )
        return can.Message(arbitration_id=self.status_id, data=data, is_extended_id=False, timestamp=timestamp)

    def decode_dac_status(self, msg: can.Message) -> DacStatus:
        values = self._status_layout.decode(self._payload(msg, self._status))
        return DacStatus(
            float(values["throttle_volts"]), float(values["steering_volts"]), int(values["acked_sequence"]),
            bool(values["watchdog_tripped"]), bool(values["estop_input"]),
        )


def signed_count_delta(new: int, old: int) -> int:
    """Difference of two 24-bit counter readings, in (-2^23, 2^23]: the counter's wrap undone."""
    d = (new - old) % COUNTER_MODULUS
    return d - COUNTER_MODULUS if d > HALF_COUNTER else d


class EncoderAngleTracker:
    """Counts -> continuous angles (deg) with wrap handling, zero reference and lost-frame detection."""

    def __init__(
        self,
        deg_per_pulse: float,
        zero_counts: tuple[int, int] | None = None,
    ) -> None:
        self.deg_per_pulse = deg_per_pulse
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
            for i, (new, old) in enumerate(
                ((counts.throttle_count, last.throttle_count), (counts.steering_count, last.steering_count))
            ):
                delta = signed_count_delta(new, old)
                if (old + delta) != new:  # crossed 0 <-> 2^24 - 1
                    self.wraps += 1
                self._pulses[i] += delta
        self._last = counts
        return self._pulses[0] * self.deg_per_pulse, self._pulses[1] * self.deg_per_pulse
