"""Yaw-rate gyro drivers: MAVLink IMU messages (pymavlink) and a plain line protocol for a bare rate gyro.

A gyro driver is a pure codec (bytes -> :class:`~common.signals.GyroSample`) on a byte
transport (``drivers.transports.ByteSource``: an in-memory link, a serial port, a UDP
socket).  :class:`GyroDriver` takes either codec below; both satisfy :class:`GyroCodec`.
Every sample is the yaw rate about the ENU z axis (up), rad/s, positive counter-clockwise
(this project's psi convention, as in the dissertation), stamped with the loop time of the
read that completed it and, when the device sends one, its own clock.

MAVLink (an autopilot board used as the IMU): :class:`MavlinkGyroCodec`
----------------------------------------------------------------------

Parsed by pymavlink (``MAVLink.parse_char`` with ``robust_parsing``), MAVLink v1 (0xFE) and
v2 (0xFD) frames alike, in any mix.  One shortcut, which changes no result: while pymavlink's
parser holds no partial frame, the complete unsigned frames of the gyro messages at the start
of a read are checked and unpacked by the codec itself with pymavlink's own definitions of
those messages (CRC_EXTRA, payload layout, zero padding of a truncated v2 payload), without
the parser's byte-at-a-time state machine and message objects (~2.5 us a message instead
of ~13, timeit on the development VM); the first frame that is anything else (another
message, a bad CRC, a signature, a partial frame, garbage) and everything after it go to
``parse_char``.  The simulated gyro's encoder has the same shortcut
(:func:`encode_highres_imu`, byte for byte ``pack``'s output, ~1.5 us instead of ~4.5).
Messages giving samples and their units (MAVLink common.xml, as shipped with pymavlink,
``fieldunits_by_name``):

* HIGHRES_IMU (105): ``zgyro`` float, rad/s; ``time_usec`` us.  Only when bit 5
  (``HIGHRES_IMU_UPDATED_ZGYRO`` = 32) of ``fields_updated`` is set: otherwise ``zgyro``
  is not a new reading and the message is rejected ``zgyro_not_updated``.
* SCALED_IMU / SCALED_IMU2 / SCALED_IMU3 (26/116/129): ``zgyro`` int16, mrad/s;
  ``time_boot_ms`` ms.
* RAW_IMU (27): ``zgyro`` int16 in the sensor's raw units; ``time_usec`` us.  The spec says
  the raw values carry no scaling (common.xml now labels the field mrad/s and notes that
  on ArduPilot RAW_IMU is identical to SCALED_IMU), so the scale is never guessed: it comes
  from ``raw_scale_rad_s`` (rad/s per count; :data:`ARDUPILOT_RAW_IMU_SCALE_RAD_S` = 0.001
  for ArduPilot).  Without it RAW_IMU is rejected ``raw_imu_without_scale``.

MAVLink body axes are FRD (z down), so a positive ``zgyro`` is a clockwise (starboard)
turn: ``yaw_rate = -zgyro``.

One IMU only: an autopilot may send several IMUs (SCALED_IMU2/3, HIGHRES_IMU ``id`` > 0)
whose biases differ; mixing them would make the bias estimate and the integrated heading
jump.  The codec locks onto the first stream that gives a sample (sender system and
component, message type, IMU ``id``), exposed as ``stream``; IMU messages of other
streams are counted in ``other_imu_messages``.  Pass ``messages`` to restrict the
message types used.

Bad input (``decode`` never raises).  Rejects are counted in ``rejected[reason]``:

``bad_crc``                the frame's CRC does not match (pymavlink's check, with the
                           message's CRC_EXTRA); no sample.
``garbage``                a run of bytes outside any MAVLink frame.
``unknown_message``        a frame whose message id this dialect (common) does not define:
                           its CRC cannot be checked (pymavlink returns ``UNKNOWN_<id>``).
``malformed``              any other frame pymavlink could not decode, or a parser error
                           (the parser is then restarted).
``raw_imu_without_scale``  RAW_IMU without ``raw_scale_rad_s``.
``zgyro_not_updated``      HIGHRES_IMU whose ``fields_updated`` lacks the z-gyro bit.
``out_of_range``           a rate that is not finite or above ``max_rate_rad_s`` (20 rad/s).

Other messages (HEARTBEAT, ATTITUDE...) are not rejects: they are counted in
``other_messages``.  Message loss: every MAVLink frame carries a sequence number that its
sender increments per message (all message types), so a gap of ``d`` (1 < d <= 128, modulo
256) in the sequence of one (system, component) means ``d - 1`` messages lost on the way,
counted in ``lost_messages``; a frame dropped for a bad CRC is also lost, so it is counted
in both.  A step of 0 or of more than 128 (a duplicate, a reordered datagram, a sender that
restarted) is not loss: counted in ``sequence_resets``, and tracking restarts there.

Plain serial line protocol for a bare rate gyro: :class:`LineGyroCodec`
------------------------------------------------------------------------

For a microcontroller that reads an analog yaw-rate sensor and prints one line per
sample (NMEA 0183 framing and checksum, so any terminal or NMEA tool can read it)::

    $GYR,<device_time_ms>,<yaw_rate_deg_s>,<temperature_c>*HH<CR><LF>

``device_time_ms``  the microcontroller's clock, ms since its boot: decimal digits,
                    0 .. 4294967295 (a uint32 counter; it wraps).
``yaw_rate_deg_s``  the yaw rate in deg/s, decimal with optional sign and fraction
                    (``-12.345``; no exponent, no ``nan``), |rate| <= 1000 deg/s.
                    **Positive is clockwise seen from above** (the bow swinging to
                    starboard), as NMEA's rate of turn (ROT) and MAVLink's FRD z axis;
                    the codec converts: ``yaw_rate = -radians(yaw_rate_deg_s)``.
``temperature_c``   the sensor's temperature in deg C, same number syntax, -60 .. 150;
                    empty when the device has no thermometer (kept in
                    ``last_temperature_c``, not in the sample).
``HH``              two hex digits (either case): XOR of every character between ``$``
                    and ``*``, as NMEA 0183.  Required.

Lines end in CR LF (CR or LF alone is accepted).  :func:`format_gyr_line` writes the
line the simulated device sends (rate to 0.001 deg/s, temperature to 0.1 deg C).
Framing is :class:`drivers.nmea.NmeaFramer`'s (partial lines are kept across reads; a
``$`` restarts a sentence), with ``max_line`` (default 82, NMEA's limit) characters.
Rejects, by reason:

``garbage_bytes``  bytes outside a sentence (counted in bytes, not lines).
``overlong``       a line longer than ``max_line``, dropped whole.
``non_ascii``      a line holding a byte >= 0x80.
``no_checksum``    no ``*``.
``bad_checksum``   ``*HH`` is not two hex digits, or does not match.
``malformed``      a reserved or non-printable character inside, a wrong field count, a
                   field that is not a number of the syntax above.
``out_of_range``   a field outside its range above.

A checksum-valid sentence of another type (``$GPGGA``...) is counted in
``other_messages``.  The line protocol has no sequence number, so ``lost_messages`` stays
0: a lost line shows only as the rejects above or as the gap in ``device_time_s``.

Bias
----

The gyro's constant bias is the mean rate over a window at rest (while Armed), estimated by
:class:`GyroBiasEstimator` (window ``drivers.gyro.bias_window_s`` in the config) and
removed by whoever integrates (``observers/heading_reference.py``).
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Collection
from typing import Final, NamedTuple, Protocol

from pymavlink.dialects.v20 import common as mavlink

from drivers.nmea import NmeaFramer, nmea_checksum, with_checksum
from drivers.ports import Health, PortBase
from common.signals import DEG_PER_RAD, RAD_PER_DEG, GyroSample, finite
from drivers.transports import ByteSource

# rad/s per unit of ``zgyro``, by message (None: the configured raw scale)
GYRO_MESSAGE_SCALES: Final[dict[str, float | None]] = {
    "HIGHRES_IMU": 1.0,  # rad/s
    "SCALED_IMU": 1e-3,  # mrad/s
    "SCALED_IMU2": 1e-3,
    "SCALED_IMU3": 1e-3,
    "RAW_IMU": None,  # raw sensor units
}
SCALED_IDS = frozenset(n for n, s in GYRO_MESSAGE_SCALES.items() if s == 1e-3)
ARDUPILOT_RAW_IMU_SCALE_RAD_S: Final = 1e-3
"""ArduPilot sends RAW_IMU identical to SCALED_IMU (common.xml, RAW_IMU description): mrad/s."""
HIGHRES_IMU_UPDATED_ZGYRO: Final = 32  # common.xml, HIGHRES_IMU_UPDATED_FLAGS
MAX_RATE_RAD_S: Final = 20.0  # ~1150 deg/s: beyond any yaw-rate sensor's range
MAX_SEQUENCE_STEP: Final = 128  # a larger step of the 8-bit sequence is a reset, not a loss

# The frame headers after the magic byte, as pymavlink's ``mav20_unpacker``/``mav10_unpacker``:
# v2 (len, incompat, compat, seq, system, component, msgid low 16 bits, msgid high 8 bits), v1
# (len, seq, system, component, msgid).
_V2_HEADER: Final = struct.Struct("<BBBBBBHB")
_V1_HEADER: Final = struct.Struct("<BBBBB")
_V2_HEADER_LEN: Final = 10
_V1_HEADER_LEN: Final = 6


_MARKER_V2: Final = mavlink.PROTOCOL_MARKER_V2
_MARKER_V1: Final = mavlink.PROTOCOL_MARKER_V1
# The frame as ``_pack_v2`` writes it: the magic byte and the v2 header, then the CRC.
_V2_FRAME_HEADER: Final = struct.Struct("<BBBBBBBHB")
_CRC: Final = struct.Struct("<H")


def _crc16(buf: bytes) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``buf`` (pymavlink's ``x25crc``, without its object)."""
    fast = mavlink.mcrf4xx
    return fast(buf, 0xFFFF) if fast is not None else mavlink.x25crc(buf).crc


class _ImuLayout(NamedTuple):
    """Where a gyro message's fields lie in its payload, from pymavlink's definition of it."""

    name: str
    unpacker: struct.Struct
    crc_extra: bytes  # the CRC_EXTRA byte appended to the checked bytes
    zgyro: int  # indices into the unpacked payload
    time: int  # time_usec or time_boot_ms
    fields_updated: int  # -1: no such field
    imu_id: int  # -1: no such field
    no_imu_id: int  # the IMU id without the field: what ``getattr(msg, "id", 0)`` gives (the class's message id)


def _imu_layout(name: str) -> _ImuLayout:
    cls = mavlink.mavlink_map[getattr(mavlink, f"MAVLINK_MSG_ID_{name}")]
    assert all(n == 1 for n in cls.lengths), f"{name} has array fields"

    def index(field: str) -> int:
        return cls.orders[cls.fieldnames.index(field)] if field in cls.fieldnames else -1

    return _ImuLayout(
        name, cls.unpacker, bytes((cls.crc_extra,)), index("zgyro"),
        index("time_boot_ms" if name in SCALED_IDS else "time_usec"), index("fields_updated"), index("id"),
        int(getattr(cls, "id", 0) or 0),
    )


_HIGHRES_IMU: Final = mavlink.MAVLink_highres_imu_message
_HIGHRES_IMU_PACK: Final = _HIGHRES_IMU.unpacker.pack  # the payload's fields in wire order, then id
_HIGHRES_IMU_FIELDS_UPDATED: Final = 0b0000000111111  # bits 0-5: x/y/z acceleration and x/y/z gyro updated


class GyroCodec(Protocol):
    """What :class:`GyroDriver` needs of a codec."""

    rejected: dict[str, int]
    rejected_total: int
    other_messages: int
    lost_messages: int

    def decode(self, data: bytes, t: float) -> list[GyroSample]: ...


class _Counters:
    """Reject counters shared by the codecs."""

    def __init__(self) -> None:
        self.rejected: dict[str, int] = {}
        self.rejected_total = 0
        self.other_messages = 0
        self.lost_messages = 0

    def _reject(self, reason: str, count: int = 1) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + count
        self.rejected_total += count


def _bad_data_reason(reason: str) -> str:
    r = reason.lower()
    if "crc" in r:
        return "bad_crc"
    if "prefix" in r:
        return "garbage"
    return "malformed"


class MavlinkGyroCodec(_Counters):
    """MAVLink bytes -> GyroSample; pure apart from pymavlink's parser state.  See the module docstring."""

    def __init__(
        self,
        raw_scale_rad_s: float | None = None,
        *,
        messages: Collection[str] | None = None,
        max_rate_rad_s: float = MAX_RATE_RAD_S,
        plain_frames: bool = True,
    ) -> None:
        """``plain_frames``: whole frames at the start of a read are unpacked by their layout, the
        parser taking the rest (the same samples and counts, measured cheaper); False: all by the
        parser."""
        super().__init__()
        self.plain_frames = plain_frames
        if raw_scale_rad_s is not None and not (math.isfinite(raw_scale_rad_s) and raw_scale_rad_s > 0.0):
            raise ValueError(f"raw_scale_rad_s must be a positive number or None, got {raw_scale_rad_s!r}")
        unknown = set(messages or ()) - set(GYRO_MESSAGE_SCALES)
        if unknown:
            raise ValueError(f"messages {sorted(unknown)} are not gyro messages ({', '.join(GYRO_MESSAGE_SCALES)})")
        self.raw_scale_rad_s = raw_scale_rad_s
        self.max_rate_rad_s = max_rate_rad_s
        self._scales = {n: s for n, s in GYRO_MESSAGE_SCALES.items() if messages is None or n in messages}
        self._layouts = {getattr(mavlink, f"MAVLINK_MSG_ID_{n}"): _imu_layout(n) for n in self._scales}
        self._parser = self._new_parser()
        self._last_seq: dict[tuple[int, int], int] = {}
        self.stream: tuple[int, int, str, int] | None = None  # (system, component, message, IMU id)
        self.other_imu_messages = 0
        self.sequence_resets = 0

    @staticmethod
    def _new_parser() -> mavlink.MAVLink:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        return parser

    def _messages(self, data: bytes) -> list[mavlink.MAVLink_message]:
        """Every message the parser completes with these bytes (the loop of ``parse_buffer``, guarded)."""
        out: list[mavlink.MAVLink_message] = []
        chunk = data
        while True:
            try:
                msg = self._parser.parse_char(chunk)
            except Exception:  # noqa: BLE001 - robust parsing should not raise; if it does, start over
                self._reject("malformed")
                self._parser = self._new_parser()
                return out
            if msg is None:
                return out
            out.append(msg)
            chunk = b""

    def _track_sequence(self, system: int, component: int, seq: int) -> None:
        key = (system, component)
        last = self._last_seq.get(key)
        self._last_seq[key] = seq
        if last is None:
            return
        step = (seq - last) % 256
        if 1 <= step <= MAX_SEQUENCE_STEP:
            self.lost_messages += step - 1
        else:
            self.sequence_resets += 1

    def decode(self, data: bytes, t: float) -> list[GyroSample]:
        out: list[GyroSample] = []
        if self.plain_frames and self._parser.buf_len() == 0:
            taken = self._plain_frames(data, t, out)
            if taken:
                data = data[taken:]
        if not data:
            return out
        for msg in self._messages(data):
            name = msg.get_type()
            if name == "BAD_DATA":
                self._reject(_bad_data_reason(str(getattr(msg, "reason", ""))))
                continue
            if name.startswith("UNKNOWN_"):
                self._reject("unknown_message")  # header unverified: not trusted with the sequence either
                continue
            system, component = msg.get_srcSystem(), msg.get_srcComponent()
            self._track_sequence(system, component, msg.get_seq())
            if name not in self._scales:
                self.other_messages += 1
                continue
            time_raw = msg.time_boot_ms if name in SCALED_IDS else msg.time_usec
            self._imu_sample(
                name, system, component, int(getattr(msg, "id", 0) or 0), msg.zgyro, time_raw,
                getattr(msg, "fields_updated", 0), t, out,
            )
        return out

    def _plain_frames(self, data: bytes, t: float, out: list[GyroSample]) -> int:
        """The shortcut of the module docstring: decode the complete unsigned frames of the gyro
        messages at the start of ``data`` (the parser holding nothing); returns the bytes taken."""
        layouts = self._layouts
        pos, n = 0, len(data)
        while pos < n:
            magic = data[pos]
            if magic == _MARKER_V2:
                if n - pos < _V2_HEADER_LEN:
                    break
                mlen, incompat, _compat, seq, system, component, id_low, id_high = _V2_HEADER.unpack_from(data, pos + 1)
                if incompat:
                    break  # signed (or not a valid frame): the parser's
                msg_id = id_low | (id_high << 16)
                header_len = _V2_HEADER_LEN
            elif magic == _MARKER_V1:
                if n - pos < _V1_HEADER_LEN:
                    break
                mlen, seq, system, component, msg_id = _V1_HEADER.unpack_from(data, pos + 1)
                header_len = _V1_HEADER_LEN
            else:
                break
            layout = layouts.get(msg_id)
            end = pos + header_len + mlen + 2
            if layout is None or end > n:
                break
            crc_at = end - 2
            if _crc16(data[pos + 1 : crc_at] + layout.crc_extra) != data[crc_at] | (data[crc_at + 1] << 8):
                break  # the parser rejects it, with pymavlink's reason
            unpacker = layout.unpacker
            size = unpacker.size
            if mlen < size:  # a v2 payload's trailing zeros are not sent
                values = unpacker.unpack(data[pos + header_len : crc_at] + bytes(size - mlen))
            else:
                values = unpacker.unpack_from(data, pos + header_len)
            pos = end
            self._track_sequence(system, component, seq)
            self._imu_sample(
                layout.name, system, component, int(values[layout.imu_id] or 0) if layout.imu_id >= 0 else layout.no_imu_id,
                values[layout.zgyro], values[layout.time],
                values[layout.fields_updated] if layout.fields_updated >= 0 else 0, t, out,
            )
        return pos

    def _imu_sample(
        self, name: str, system: int, component: int, imu_id: int, zgyro: float, time_raw: int,
        fields_updated: int, t: float, out: list[GyroSample],
    ) -> None:
        """One gyro message of the accepted types (its sequence already tracked): a sample, or why not."""
        stream = (system, component, name, imu_id)
        if self.stream is not None and stream != self.stream:
            self.other_imu_messages += 1
            return
        scale = self._scales[name]
        if scale is None:
            if self.raw_scale_rad_s is None:
                self._reject("raw_imu_without_scale")
                return
            scale = self.raw_scale_rad_s
        if name == "HIGHRES_IMU" and not (fields_updated & HIGHRES_IMU_UPDATED_ZGYRO):
            self._reject("zgyro_not_updated")
            return
        rate = float(zgyro) * scale
        if not (finite(rate) and abs(rate) <= self.max_rate_rad_s):
            self._reject("out_of_range")
            return
        device_time = float(time_raw) * 1e-3 if name in SCALED_IDS else float(time_raw) * 1e-6
        self.stream = stream
        out.append(GyroSample(t, -rate, device_time))  # FRD z-down -> ENU z-up


def encode_highres_imu(mav: mavlink.MAVLink, time_usec: int, yaw_rate_ccw: float) -> bytes:
    """The bytes an autopilot sends for one HIGHRES_IMU sample (used by the simulated gyro).

    Advances ``mav.seq`` as ``MAVLink.send`` does (``pack`` alone does not), so that a
    receiver sees consecutive sequence numbers and can count the messages lost between them.
    Packed by :func:`_pack_v2` (``pack``'s bytes without its message object) unless ``mav`` signs.
    """
    if mav.signing.sign_outgoing or type(mav) is not mavlink.MAVLink:
        return pack_message(mav, mav.highres_imu_encode(
            time_usec, 0.0, 0.0, -9.80665, 0.0, 0.0, -yaw_rate_ccw, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0, 20.0,
            _HIGHRES_IMU_FIELDS_UPDATED,
        ))
    payload = _HIGHRES_IMU_PACK(
        time_usec, 0.0, 0.0, -9.80665, 0.0, 0.0, -yaw_rate_ccw, 0.0, 0.0, 0.0, 1013.25, 0.0, 0.0, 20.0,
        _HIGHRES_IMU_FIELDS_UPDATED, 0,  # id = 0, the default
    )
    data = _pack_v2(mav, _HIGHRES_IMU, payload)
    mav.seq = (mav.seq + 1) % 256
    return data


def _pack_v2(mav: mavlink.MAVLink, cls: type[mavlink.MAVLink_message], payload: bytes) -> bytes:
    """An unsigned MAVLink v2 frame of ``payload`` with ``mav``'s sequence number and ids: what
    pymavlink's ``MAVLink_message._pack`` writes (trailing zeros of the payload cut, one kept)."""
    sent = payload.rstrip(b"\x00") or payload[:1]  # all zeros: the first byte stays
    msg_id = cls.id
    frame = _V2_FRAME_HEADER.pack(
        _MARKER_V2, len(sent), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16,
    ) + sent
    return frame + _CRC.pack(_crc16(frame[1:] + bytes((cls.crc_extra,))))


def pack_message(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message) -> bytes:
    """``msg`` packed with ``mav``'s next sequence number (what ``MAVLink.send`` does without a file)."""
    data = msg.pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


def encode_heartbeat(mav: mavlink.MAVLink) -> bytes:
    """The 1 Hz HEARTBEAT an autopilot board sends (a surface boat, ArduPilot), used by the simulated IMU."""
    msg = mav.heartbeat_encode(
        mavlink.MAV_TYPE_SURFACE_BOAT, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, mavlink.MAV_STATE_ACTIVE
    )
    return pack_message(mav, msg)


# ---------------------------------------------------------------------------------------------
# The line protocol of a bare rate gyro
# ---------------------------------------------------------------------------------------------

GYR_SENTENCE: Final = "GYR"
GYR_FIELDS: Final = 4  # GYR, time, rate, temperature
MAX_LINE_RATE_DEG_S: Final = 1000.0
TEMPERATURE_RANGE_C: Final = (-60.0, 150.0)
DEVICE_TIME_MODULUS_MS: Final = 1 << 32
_HEX: Final = frozenset("0123456789ABCDEFabcdef")
_DECIMAL_RE: Final = re.compile(r"[+-]?\d+(?:\.\d+)?")


class _LineReject(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def _decimal(text: str) -> float:
    if _DECIMAL_RE.fullmatch(text) is None:
        raise _LineReject("malformed")
    return float(text)


class LineGyroCodec(_Counters):
    """``$GYR,<ms>,<deg/s clockwise>,<deg C>*HH`` lines -> GyroSample.  See the module docstring."""

    def __init__(self, max_line: int = 82, max_rate_deg_s: float = MAX_LINE_RATE_DEG_S) -> None:
        super().__init__()
        self._framer = NmeaFramer(max_length=max_line)
        self.max_rate_deg_s = max_rate_deg_s
        self.last_temperature_c: float | None = None

    def decode(self, data: bytes, t: float) -> list[GyroSample]:
        framer = self._framer
        before = (framer.garbage_bytes, framer.overlong_lines, framer.non_ascii_lines)
        lines = framer.feed(data)
        for reason, b, a in zip(
            ("garbage_bytes", "overlong", "non_ascii"),
            before,
            (framer.garbage_bytes, framer.overlong_lines, framer.non_ascii_lines),
        ):
            if a != b:
                self._reject(reason, a - b)
        out: list[GyroSample] = []
        for line in lines:
            try:
                sample = self._sample(line, t)
            except _LineReject as r:
                self._reject(r.reason)
                continue
            except Exception:  # noqa: BLE001 - bad input must never take the loop down
                self._reject("malformed")
                continue
            if sample is not None:
                out.append(sample)
        return out

    def _sample(self, line: str, t: float) -> GyroSample | None:
        star = line.rfind("*")
        if star < 0:
            raise _LineReject("no_checksum")
        hh = line[star + 1 :]
        if len(hh) != 2 or hh[0] not in _HEX or hh[1] not in _HEX:
            raise _LineReject("bad_checksum")
        body = line[1:star]
        if not body.isprintable() or "$" in body or "!" in body or "*" in body:
            raise _LineReject("malformed")
        if nmea_checksum(body) != int(hh, 16):
            raise _LineReject("bad_checksum")
        fields = body.split(",")
        if line[0] != "$" or fields[0] != GYR_SENTENCE:
            self.other_messages += 1
            return None
        if len(fields) != GYR_FIELDS:
            raise _LineReject("malformed")
        _, time_ms, rate_text, temp_text = fields
        if not (time_ms.isascii() and time_ms.isdigit()):
            raise _LineReject("malformed")
        ms = int(time_ms)
        rate_cw = _decimal(rate_text)
        temperature = _decimal(temp_text) if temp_text else None
        if ms >= DEVICE_TIME_MODULUS_MS or abs(rate_cw) > self.max_rate_deg_s:
            raise _LineReject("out_of_range")
        if temperature is not None and not TEMPERATURE_RANGE_C[0] <= temperature <= TEMPERATURE_RANGE_C[1]:
            raise _LineReject("out_of_range")
        self.last_temperature_c = temperature
        return GyroSample(t, -(rate_cw * RAD_PER_DEG), ms * 1e-3)  # clockwise on the wire -> CCW (ENU)


def format_gyr_line(device_time_ms: int, yaw_rate_ccw: float, temperature_c: float | None = None) -> bytes:
    """The line the bare rate gyro sends for one sample: ``yaw_rate_ccw`` in rad/s, CCW positive (ENU).

    The wire carries deg/s clockwise-positive to 0.001 deg/s; the device time wraps at 2^32 ms.
    """
    rate_cw = -(yaw_rate_ccw * DEG_PER_RAD)
    if not (math.isfinite(rate_cw) and abs(rate_cw) <= MAX_LINE_RATE_DEG_S):
        raise ValueError(f"yaw rate {yaw_rate_ccw!r} rad/s is outside the line protocol's +-1000 deg/s")
    temp = "" if temperature_c is None else f"{temperature_c:.1f}"
    body = f"{GYR_SENTENCE},{device_time_ms % DEVICE_TIME_MODULUS_MS},{rate_cw:.3f},{temp}"
    return (with_checksum(body) + "\r\n").encode("ascii")


# ---------------------------------------------------------------------------------------------
# Driver and bias
# ---------------------------------------------------------------------------------------------


class GyroDriver(PortBase):
    """Gyro samples from a byte transport, decoded by a :class:`GyroCodec` (MAVLink or line protocol).

    ``health.rejected`` gains what the codec's ``rejected`` and ``lost_messages`` gain (beside
    whatever the transport reports there).
    Opening/closing the driver opens/closes the transport when it has ``open``/``close``
    (a serial port, a UDP socket); a transport error goes to ``health.error``.
    """

    def __init__(self, source: ByteSource, codec: GyroCodec, stale_after_s: float = 0.1) -> None:
        super().__init__()
        self.source, self.codec = source, codec
        self.health = Health("gyro", stale_after_s)
        self.bytes_in = 0
        self.bytes_at_good = 0  # bytes_in at the last good sample (the core's log: what came since)
        self._seen = (0, 0)
        self._codec_seen: dict[str, int] = {}

    def _open(self) -> None:
        opener = getattr(self.source, "open", None)
        if callable(opener):
            opener()

    def _close(self) -> None:
        closer = getattr(self.source, "close", None)
        if callable(closer):
            closer()

    def _absorb_codec_counts(self) -> None:
        """Add what the codec's running totals gained to the health (which also holds the transport's counts)."""
        totals = dict(self.codec.rejected)
        totals["lost_messages"] = self.codec.lost_messages
        seen, rejected = self._codec_seen, self.health.rejected
        for reason, total in totals.items():
            gained = total - seen.get(reason, 0)
            if gained > 0:
                rejected[reason] += gained
                seen[reason] = total

    def read(self, t: float) -> list[GyroSample]:
        data = self._read_source(self.source, t)
        out: list[GyroSample] = []
        if data:
            self.bytes_in += len(data)
            codec = self.codec
            out = codec.decode(data, t)
            seen = (codec.rejected_total, codec.lost_messages)
            if seen != self._seen:
                self._seen = seen
                self._absorb_codec_counts()
            if out:
                self.health.accepted += len(out)
                self.health.last_good_t = t
                self.bytes_at_good = self.bytes_in
        self.health.update(t)
        return out


class GyroBiasEstimator:
    """Mean yaw rate over a window of samples taken at rest (Armed, throttle neutral).

    The window opens at the first sample added (its ``t``) and closes with the first sample
    at least ``window_s`` later (to 1 ns, so that loop times built by adding periods do not
    add a sample); the bias is then the mean of every sample added, both ends included, and
    later samples are ignored until :meth:`reset`.  Non-finite rates are skipped (counted in
    ``skipped``).
    """

    TIME_TOLERANCE_S: Final = 1e-9

    def __init__(self, window_s: float) -> None:
        if not (math.isfinite(window_s) and window_s >= 0.0):
            raise ValueError(f"window_s must be a non-negative number of seconds, got {window_s!r}")
        self.window_s = window_s
        self._sum = 0.0
        self._n = 0
        self._t0: float | None = None
        self.bias: float | None = None
        self.skipped = 0

    def reset(self) -> None:
        self._sum, self._n, self._t0, self.bias = 0.0, 0, None, None

    def add(self, sample: GyroSample) -> None:
        if self.bias is not None:
            return
        if not (finite(sample.yaw_rate) and finite(sample.t)):
            self.skipped += 1
            return
        if self._t0 is None:
            self._t0 = sample.t
        self._sum += sample.yaw_rate
        self._n += 1
        if sample.t - self._t0 >= self.window_s - self.TIME_TOLERANCE_S:
            self.bias = self._sum / self._n

    @property
    def samples(self) -> int:
        """Samples in the window so far."""
        return self._n

    @property
    def ready(self) -> bool:
        return self.bias is not None
