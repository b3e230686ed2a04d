"""The pure NMEA 0183 codec of the GPS driver: bytes in -> typed samples out, and back (no I/O).

The same code runs against the real receiver (a serial port), the simulated receiver
(which formats sentences with the ``format_*`` functions below) and replay of a
recorded byte stream, so all three exercise the path that meets the real device
(docs/drivers.md).  Three parts, kept apart as in pynmea2:

``NmeaFramer`` -- bytes -> sentence strings.  Framing rules:

* A sentence starts at a ``$`` (or ``!``, the encapsulation leader) and ends at CR,
  LF or CRLF (CR-only and LF-only receivers exist; an empty line is nothing).
* Bytes outside a sentence (terminal noise, NUL padding, comments) are counted in
  ``garbage_bytes`` and dropped.
* A ``$`` or ``!`` inside a line restarts the sentence there (``$$GPGGA...``, or a
  sentence whose end was lost and the next one ran into it); the discarded part is
  counted in ``garbage_bytes``.
* A line longer than ``max_length`` characters (default 100, counted from the leader,
  line end excluded; NMEA's own limit is 82 with CRLF, but high-precision receivers
  emit ~90) is dropped whole up to the next line end and counted in ``overlong_lines``.
  While it is being dropped a leader does not restart it.
* A line holding a byte >= 0x80 is dropped and counted in ``non_ascii_lines``.
  Other control bytes inside a line (NUL, TAB...) are passed on; the decoder rejects
  the line as "malformed".  (A NUL does not change an XOR checksum, so only this
  check stops a NUL-padded line from passing.)

``NmeaDecoder`` -- one sentence -> samples of :mod:`common.signals`.  Stricter than
pynmea2, which accepts missing checksums, leading/trailing whitespace, a missing
``$`` and silently hands back the raw string when a field does not convert.  Here a
line is either turned into samples or rejected with exactly one reason, counted in
``counters.rejected[reason]``; ``decode`` never raises on bad input.  Reasons:

``no_checksum``   no ``*`` checksum delimiter (a checksum is REQUIRED).
``bad_checksum``  the ``*HH`` field is not two hex digits (either case), or does not
                  match the XOR of the characters between the leader and ``*``.
``malformed``     not starting with ``$``/``!``, a non-printable or reserved character
                  (``$ ! *``) inside, a bad address field, a wrong field count, a
                  non-numeric number (``nan``, ``1e3`` and ``1.5`` satellites included), an
                  unknown hemisphere, status, mode, navigational status or unit letter.
``unsupported``   valid checksum, but a sentence this stack does not use (GSV, GLL,
                  proprietary ``$P...``, encapsulated ``!...``, queries...).
``out_of_range``  a number outside its domain: latitude > 90, longitude > 180, minutes
                  >= 60, hour 24+, minute 60+, second 61+, month 13, day 32, a negative
                  speed or coordinate, a course or heading outside [0, 360], a fix
                  quality > 9, or a position outside the UTM range of the projection.
``no_fix``        the receiver says it has none: GGA quality 0, RMC status V, RMC/VTG
                  mode N, GNS modes all N, an empty latitude/longitude, or a GGA/GNS
                  whose quality claims a fix but whose satellites in use are 00 (as
                  gpsd: receivers send that while they lose the fix, a held or
                  dead-reckoned position).  An empty satellite field is "not
                  reported", not zero: the quality field decides.
``fix_not_measured``  the receiver says its position is not a measurement: GGA quality 6
                  (estimated, dead reckoning), 7 (manual input) or 8 (simulator; Garmin
                  GPSmap 76S and Geko 201 in simulator mode send it), the same as the best
                  constellation's GNS mode letter (E, M, S), or an RMC/VTG mode E, M or S.
                  Quality 9 (SBAS on some receivers) is a fix.
``low_quality``   GGA/GNS fix quality < ``min_fix_quality``, fewer satellites in use
                  than ``min_satellites`` (when reported), or HDOP > ``max_hdop``; an RMC
                  that is the receiver's position sentence (below) with a quality below
                  ``min_fix_quality`` (its velocity with it).
``velocity_without_fix``  an RMC's or VTG's speed and course when the receiver's last position
                  sentence did not give an accepted fix (below), or gave it more than
                  ``fix_hold_s`` ago: gpsd reports no speed or track in no-fix mode either.
``empty``         the sentence is well formed but carries no value (``$GPHDT,,T``,
                  a VTG without speed, a ZDA before the receiver knows the time).

Sentences decoded (talker-agnostic: GP, GN, GL, GA, GB, BD, GQ, HE, IN, II... all go),
with the field layouts pynmea2 declares for them:

* GGA and GNS -> GpsFix.  GNS's quality is that of its best constellation mode letter
  (R 4, F 5, P 3, D 2, A 1, then E 6, M 7, S 8, which are rejected: "AE" is a fix of
  quality 1).  A receiver sending both gives one fix per epoch: the second of a GGA/GNS
  pair with the same UTC time is accepted but not emitted (``counters.duplicates``).
* The NMEA 4.1 navigational status (RMC's and GNS's 13th field) must be S, C, U or V (V: the
  equipment gives no status, which u-blox, Furuno and Telit receivers send with valid fixes);
  it is checked, not used.
* RMC -> GpsVelocity, and a GpsFix (satellites/HDOP None, quality from the NMEA 2.3 mode
  letter, 1 without one) as long as no GGA/GNS with a valid checksum has been seen.
  An accepted RMC (status A) sets the date; a V one is not trusted with it.
* A velocity (RMC's, VTG's) is vouched for by a fix: it is taken only when the receiver's last
  position sentence -- GGA or GNS, or the RMC itself while the receiver sends neither -- was
  accepted as a fix, at most ``fix_hold_s`` (receive time) before it.  So the epoch's fix decides
  for the velocities after it, and a receiver that sends RMC/VTG before its GGA has them vouched
  for by the previous epoch's.  A GGA/GNS pair of one epoch (the same UTC time) is one position:
  Furuno GL-GA's rejected GGA (00 satellites, beside its GNS's 11) does not undo the GNS's fix.
* VTG -> GpsVelocity (knots field preferred, km/h when knots is empty; no time field, so
  ``receiver_time`` is None).  Knots, as gpsd does: RMC has only knots, so the RMC and the
  VTG of one epoch then give the same speed instead of two differently rounded ones
  (``5.8,N,10.7,K`` is 2.984 m/s in knots and 2.972 m/s in km/h).  HDT -> GpsHeading.
* ZDA -> sets the date, no sample.  GSA -> accepted and counted, no sample yet.

A fix's ``receiver_time`` is the sentence's UTC time of day on the last date seen in
RMC or ZDA, rolled over a midnight that falls between the two (more than 12 h apart),
or ``None`` until a date has been seen.  Speeds: 1 kn = 1852/3600 m/s.

``format_*`` / ``with_checksum`` -- the simulated receiver's output, character for
character what a u-blox-style NMEA 2.3+ receiver emits (ddmm.mmmmm, hhmmss.ss, ddmmyy,
mode indicator ``A``), without the CR/LF the transport appends.
"""

from __future__ import annotations

import math
import operator
import re
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, date, datetime, timedelta
from functools import reduce
from typing import Final, NamedTuple

import pynmea2

from common.geo import ProjectionError, UtmProjection
from common.signals import GpsFix, GpsHeading, GpsVelocity

__all__ = [
    "KNOT_MPS",
    "REJECT_REASONS",
    "DecoderCounters",
    "GpsSample",
    "NmeaDecoder",
    "NmeaFramer",
    "RejectInfo",
    "format_gga",
    "format_hdt",
    "format_rmc",
    "format_vtg",
    "format_zda",
    "nmea_checksum",
    "with_checksum",
]

KNOT_MPS: Final[float] = 1852.0 / 3600.0
"""One international knot in m/s."""

KMH_MPS: Final[float] = 1.0 / 3.6

REJECT_REASONS: Final[tuple[str, ...]] = (
    "no_checksum",
    "bad_checksum",
    "malformed",
    "unsupported",
    "out_of_range",
    "no_fix",
    "fix_not_measured",
    "low_quality",
    "velocity_without_fix",
    "empty",
)

GpsSample = GpsFix | GpsVelocity | GpsHeading

_UTC: Final = UTC
_ONE_DAY: Final = timedelta(days=1)


# ---------------------------------------------------------------------------------------------
# Framing
# ---------------------------------------------------------------------------------------------

_EOL_RE: Final = re.compile(rb"[\r\n]")
_LEADER_SPLIT_RE: Final = re.compile(rb"(?=[$!])")
_LEADER_BYTES: Final = frozenset(b"$!")
_FRAMING_RE: Final = re.compile(rb"[$!\r\n]")  # a byte that ends or restarts a sentence


class NmeaFramer:
    """Cut a receiver's byte stream into sentences; keeps a partial line across :meth:`feed` calls.

    Counters (plain ints, read them freely): ``bytes_in``, ``lines_out``, ``garbage_bytes``,
    ``overlong_lines``, ``non_ascii_lines``.  See the module docstring for the rules.
    """

    __slots__ = (
        "_dropping",
        "_line",
        "bytes_in",
        "garbage_bytes",
        "lines_out",
        "max_length",
        "non_ascii_lines",
        "overlong_lines",
    )

    def __init__(self, max_length: int = 100) -> None:
        if max_length < 2:
            raise ValueError(f"max_length must be at least 2 characters, got {max_length!r}")
        self.max_length = max_length
        self.bytes_in = 0
        self.lines_out = 0
        self.garbage_bytes = 0
        self.overlong_lines = 0
        self.non_ascii_lines = 0
        self._line = bytearray()  # the sentence in progress: empty, or a leader + <= max_length-1 bytes
        self._dropping = False  # inside an overlong line, until the next line end

    @property
    def pending(self) -> int:
        """Bytes of the unfinished sentence held for the next :meth:`feed`."""
        return len(self._line)

    def reset(self) -> None:
        """Forget the unfinished sentence (e.g. after reopening the port); counters are kept."""
        self._line.clear()
        self._dropping = False

    def feed(self, data: bytes) -> list[str]:
        """Add received bytes; return the sentences they complete (leader included, no CR/LF)."""
        n = len(data)
        # What a read mostly holds: exactly one whole sentence (leader, no other leader or line end
        # inside, CR LF, not overlong, ASCII) with nothing pending.  The loop below would take it
        # the same way -- one sentence out, no garbage -- so it is given here without the loop.
        if (
            type(data) is bytes and n > 2 and not self._line and not self._dropping and data[0] in _LEADER_BYTES
            and data[n - 2 :] == b"\r\n" and n - 2 <= self.max_length and data.isascii()
            and _FRAMING_RE.search(data, 1, n - 2) is None
        ):
            self.bytes_in += n
            self.lines_out += 1
            return [data[: n - 2].decode("ascii")]
        self.bytes_in += n
        out: list[str] = []
        pos = 0
        while pos < n:
            m = _EOL_RE.search(data, pos)
            if m is None:
                self._absorb(data[pos:])
                break
            end = m.start()
            if end > pos:
                self._absorb(data[pos:end])
            self._end_of_line(out)
            pos = end + 1
        return out

    def _absorb(self, chunk: bytes) -> None:
        """Add bytes that contain no line end."""
        if self._dropping:
            return
        line = self._line
        pieces = _LEADER_SPLIT_RE.split(chunk)
        head = pieces[0]  # bytes before the first leader in this chunk (may be empty)
        if head:
            if line:
                line += head
                if len(line) > self.max_length:
                    self._start_dropping()
                    return
            else:
                self.garbage_bytes += len(head)
        for piece in pieces[1:]:  # each starts with a leader
            if line:
                self.garbage_bytes += len(line)  # restarted at this leader
                line.clear()
            line += piece
            if len(line) > self.max_length:
                self._start_dropping()
                return

    def _start_dropping(self) -> None:
        self.overlong_lines += 1
        self._line.clear()
        self._dropping = True

    def _end_of_line(self, out: list[str]) -> None:
        if self._dropping:
            self._dropping = False
            return
        line = self._line
        if not line:
            return
        if line.isascii():
            out.append(line.decode("ascii"))
            self.lines_out += 1
        else:
            self.non_ascii_lines += 1
        line.clear()


# ---------------------------------------------------------------------------------------------
# Decoding
# ---------------------------------------------------------------------------------------------


class _Reject(Exception):
    """Internal: the line is rejected for ``reason``; ``detail`` names what was wrong."""

    __slots__ = ("detail", "reason")

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(reason, detail)
        self.reason = reason
        self.detail = detail


@dataclass(frozen=True, slots=True)
class RejectInfo:
    """The last rejected line, for a health display or a log message."""

    reason: str
    detail: str
    line: str
    t: float


@dataclass(slots=True)
class DecoderCounters:
    """What the decoder did with every line: ``accepted[sentence_type]``, ``rejected[reason]``.

    ``duplicates`` counts GGA/GNS fixes not emitted because the other of the two sentence
    types already gave a fix for the same receiver epoch (both are accepted).
    """

    accepted: Counter[str] = field(default_factory=Counter)
    rejected: Counter[str] = field(default_factory=Counter)
    duplicates: int = 0
    last_reject: RejectInfo | None = None

    @property
    def total_accepted(self) -> int:
        return sum(self.accepted.values(), 0)

    @property
    def total_rejected(self) -> int:
        return sum(self.rejected.values(), 0)


_HEX_DIGITS: Final = frozenset("0123456789ABCDEFabcdef")
_ADDRESS_RE: Final = re.compile(r"[A-Z0-9]{5}")
_UNSIGNED: Final = r"(?:\d+(?:\.\d*)?|\.\d+)"
_NUMBER_RE: Final = re.compile(rf"[+-]?{_UNSIGNED}")
_COORD_RE: Final = re.compile(r"(\d*)(\d\d(?:\.\d*)?)")  # (degrees)(minutes), unsigned
_TIME_RE: Final = re.compile(r"(\d\d)(\d\d)(\d\d(?:\.\d+)?)")
_DATE_RE: Final = re.compile(r"(\d\d)(\d\d)(\d\d)")
_YEAR_RE: Final = re.compile(r"\d{4}")

# Mode indicator (NMEA 2.3+ RMC/VTG/GLL, one per constellation in GNS) -> GGA fix-quality code.
_MODE_QUALITY: Final[dict[str, int]] = {
    "A": 1,  # autonomous
    "D": 2,  # differential / SBAS
    "P": 3,  # precise
    "R": 4,  # RTK fixed
    "F": 5,  # RTK float
    "E": 6,  # estimated (dead reckoning)
    "M": 7,  # manual input
    "S": 8,  # simulator
    "N": 0,  # no fix
}
_GNS_MODE_PRIORITY: Final = "RFPDAEMS"  # the best constellation mode decides the quality
# Fix qualities that are no measurement of where the receiver is: estimated (dead reckoning), manual
# input, simulator -- and the mode letters that say so (E, M, S).  gpsd keeps them apart (STATUS_DR,
# STATUS_TIME, STATUS_SIM); here they are rejected "fix_not_measured".  Quality 9 (SBAS on some
# receivers; NMEA 0183 itself defines no 9) stays a fix.
_NOT_MEASURED_QUALITIES: Final = frozenset({6, 7, 8})
_NOT_MEASURED_MODES: Final = frozenset(m for m, q in _MODE_QUALITY.items() if q in _NOT_MEASURED_QUALITIES)


def _pynmea2_fields(sentence_type: str) -> dict[str, int]:
    """Field name -> index, from the sentence as pynmea2 declares it."""
    cls = pynmea2.TalkerSentence.sentence_types[sentence_type]
    return dict(cls.name_to_idx)


_GGA: Final = _pynmea2_fields("GGA")
_GNS: Final = _pynmea2_fields("GNS")
_RMC: Final = _pynmea2_fields("RMC")
_VTG: Final = _pynmea2_fields("VTG")
_HDT: Final = _pynmea2_fields("HDT")
_ZDA: Final = _pynmea2_fields("ZDA")


class _PositionLayout(NamedTuple):
    """Where GGA and GNS keep the fields of a fix (indices into pynmea2's data list)."""

    timestamp: int
    lat: int
    lat_dir: int
    lon: int
    lon_dir: int
    num_sats: int
    hdop: int
    altitude: int
    altitude_units: int  # -1: the sentence has no unit field (GNS)


_GGA_LAYOUT: Final = _PositionLayout(
    timestamp=_GGA["timestamp"],
    lat=_GGA["lat"],
    lat_dir=_GGA["lat_dir"],
    lon=_GGA["lon"],
    lon_dir=_GGA["lon_dir"],
    num_sats=_GGA["num_sats"],
    hdop=_GGA["horizontal_dil"],
    altitude=_GGA["altitude"],
    altitude_units=_GGA["altitude_units"],
)
_GNS_LAYOUT: Final = _PositionLayout(
    timestamp=_GNS["timestamp"],
    lat=_GNS["lat"],
    lat_dir=_GNS["lat_dir"],
    lon=_GNS["lon"],
    lon_dir=_GNS["lon_dir"],
    num_sats=_GNS["num_sats"],
    hdop=_GNS["hdop"],
    altitude=_GNS["altitude"],
    altitude_units=-1,
)
_POSITION_TIME: Final = 0  # the UTC time: the first field of GGA, GNS and RMC alike
_GGA_GNS_PAIRS: Final = (("GGA", "GNS"), ("GNS", "GGA"))  # (this sentence, the epoch's other)
assert _GGA["timestamp"] == _GNS["timestamp"] == _RMC["timestamp"] == _POSITION_TIME

_SENTENCE_CLASSES: Final[dict[str, type[pynmea2.TalkerSentence]]] = {
    name: pynmea2.TalkerSentence.sentence_types[name]
    for name in ("GGA", "GNS", "RMC", "VTG", "HDT", "ZDA", "GSA")
}

# Whether every class above keeps the fields as given (pynmea2's TalkerSentence.__init__:
# ``self.data = list(data)``), so that its ``data`` is the split fields themselves.
_PLAIN_DATA: Final = all(cls.__init__ is pynmea2.TalkerSentence.__init__ for cls in _SENTENCE_CLASSES.values())

# Field counts accepted per sentence (older NMEA versions have fewer fields; the gpsd corpus
# holds 13-field GGAs without the DGPS station id, 11-field pre-2.3 RMCs, 8-field VTGs).
_FIELD_COUNTS: Final[dict[str, frozenset[int]]] = {
    "GGA": frozenset({13, 14}),
    "GNS": frozenset({12, 13}),  # 13 = NMEA 4.1 navigational status
    "RMC": frozenset({11, 12, 13}),  # 12 = NMEA 2.3 mode, 13 = NMEA 4.1 navigational status
    "VTG": frozenset({8, 9}),  # 9 = NMEA 2.3 mode
    "HDT": frozenset({2}),
    "ZDA": frozenset({6}),
    "GSA": frozenset({17, 18}),  # 18 = NMEA 4.1 system id
}


# The fast path of ``NmeaDecoder.decode``: a GGA as receivers send it, framing, fields and checksum
# digits in one match (``NmeaDecoder._gga_fast``).  Each field has a shape the careful path (``_check``,
# ``_gga``, ``_position_fix``) accepts and converts the same way: the time as ``_TIME_RE``, the
# coordinates as ``_COORD_RE`` with two and three degree digits, quality 1-9, the satellites digits or
# empty, HDOP ``_NUMBER_RE`` unsigned, the altitude ``_NUMBER_RE`` in M, 13 or 14 fields, and the body
# printable ASCII without $ ! * (``_FREE_FIELD``: the fields nothing reads).  No line end, no other
# leader.  A line that does not match -- any other field, an empty position, another sentence -- is
# decoded the careful way, which alone says why a line is rejected; so is a match whose checksum is
# wrong.  (No possessive quantifiers: CPython 3.11.2's ``(?:\.\d+)?+,`` matches ".,".)
_FREE_FIELD: Final = r"[\x20\x22\x23\x25-\x29\x2b\x2d-\x7e]*"  # printable ASCII but , ! $ *
_GGA_FAST: Final = re.compile(
    r"\$([A-OQ-Z0-9][A-Z0-9]GGA,"  # the talker (P... is proprietary), the type
    r"(\d\d)(\d\d)(\d\d(?:\.\d+)?),"  # time
    r"(\d\d)(\d\d(?:\.\d*)?),([NS]),(\d\d\d)(\d\d(?:\.\d*)?),([EW]),"  # latitude, longitude
    rf"([1-9]),(\d*),({_UNSIGNED})?,({_NUMBER_RE.pattern})?,M,"  # quality, satellites, HDOP, altitude
    rf"{_FREE_FIELD},{_FREE_FIELD},{_FREE_FIELD}(?:,{_FREE_FIELD})?)"  # geoid, M, DGPS age (, station)
    r"\*([0-9A-Fa-f]{2})",
    re.ASCII,  # \d is 0-9, as in the ASCII body the careful path insists on
)


def nmea_checksum(body: str) -> int:
    """XOR of the characters between the leader and ``*`` (NMEA 0183 checksum)."""
    return _xor_of_bytes(body.encode("ascii"))


_M512: Final = (1 << 512) - 1
_M256: Final = (1 << 256) - 1
_M128: Final = (1 << 128) - 1
_M64: Final = (1 << 64) - 1


def _xor_of_bytes(data: bytes) -> int:
    """``reduce(operator.xor, data, 0)``, in about half the time for a GGA: the bytes read as one integer
    (< 2^(8 n) for n bytes) folded in halves, each fold XOR-ing the high half's bytes onto the low half's,
    until one byte is left (the folds wider than the integer, identities, skipped).  Up to 24 bytes (an
    HDT) and beyond 128, ``reduce`` itself: there it is the quicker."""
    n = len(data)
    if n <= 24 or n > 128:
        return reduce(operator.xor, data, 0)
    x = int.from_bytes(data, "little")
    if n > 64:
        x = (x >> 512) ^ (x & _M512)
    if n > 32:
        x = (x >> 256) ^ (x & _M256)
    x = (x >> 128) ^ (x & _M128)
    x = (x >> 64) ^ (x & _M64)
    x = (x >> 32) ^ (x & 0xFFFFFFFF)
    x = (x >> 16) ^ (x & 0xFFFF)
    return (x >> 8) ^ (x & 0xFF)


def _number(s: str, what: str) -> float:
    if _NUMBER_RE.fullmatch(s) is None:
        raise _Reject("malformed", f"{what} {s!r} is not a number")
    return float(s)


def _nonneg(s: str, what: str) -> float:
    v = _number(s, what)
    if v < 0.0:
        raise _Reject("out_of_range", f"{what} {s!r} is negative")
    return v


def _angle(s: str, what: str) -> float:
    """A bearing in degrees in [0, 360]; 360 is reported as 0."""
    v = _number(s, what)
    if not 0.0 <= v <= 360.0:
        raise _Reject("out_of_range", f"{what} {s!r} is outside [0, 360] deg")
    return 0.0 if v == 360.0 else v


def _count(s: str, what: str) -> int | None:
    if not s:
        return None
    if not s.isdigit():
        if s[:1] == "-" and s[1:].isdigit():
            raise _Reject("out_of_range", f"{what} {s!r} is negative")
        raise _Reject("malformed", f"{what} {s!r} is not a whole number")
    return int(s)


def _coordinate(
    value: str, hemisphere: str, max_deg: float, positive: str, negative: str, what: str
) -> float:
    """``(d)ddmm.mmmm`` + hemisphere letter -> signed degrees."""
    m = _COORD_RE.fullmatch(value)
    if m is None:
        if value[:1] == "-" and _NUMBER_RE.fullmatch(value) is not None:
            raise _Reject("out_of_range", f"{what} {value!r} is negative (the sign is the hemisphere's)")
        raise _Reject("malformed", f"{what} {value!r} is not (d)ddmm.mmm")
    return _degrees(m[1], m[2], hemisphere, max_deg, positive, negative, what)


def _degrees(
    deg_text: str, min_text: str, hemisphere: str, max_deg: float, positive: str, negative: str, what: str
) -> float:
    """``_coordinate`` of a field split into its ``_COORD_RE`` groups: the range checks and the conversion."""
    minutes = float(min_text)
    if minutes >= 60.0:
        raise _Reject("out_of_range", f"{what} {deg_text + min_text!r} has minutes >= 60")
    deg = (int(deg_text) if deg_text else 0) + minutes / 60.0
    if deg > max_deg:
        raise _Reject("out_of_range", f"{what} {deg_text + min_text!r} is beyond {max_deg:g} deg")
    if hemisphere == positive:
        return deg
    if hemisphere == negative:
        return -deg
    raise _Reject("malformed", f"{what} hemisphere {hemisphere!r} is not {positive} or {negative}")


def _time_of_day(s: str) -> float | None:
    """``hhmmss(.sss)`` -> seconds since midnight UTC; None if empty.  ss = 60 (leap second) passes."""
    if not s:
        return None
    m = _TIME_RE.fullmatch(s)
    if m is None:
        raise _Reject("malformed", f"time {s!r} is not hhmmss.ss")
    return _seconds(m[1], m[2], m[3])


def _seconds(hh_text: str, mm_text: str, ss_text: str) -> float:
    """``_time_of_day`` of a field split into its ``_TIME_RE`` groups."""
    hh, mm, ss = int(hh_text), int(mm_text), float(ss_text)
    if hh > 23 or mm > 59 or ss >= 61.0:
        raise _Reject("out_of_range", f"time {hh_text + mm_text + ss_text!r} is not a time of day")
    return hh * 3600.0 + mm * 60.0 + ss


def _check_date(year: int, month: int, day: int, text: str) -> date:
    try:
        return date(year, month, day)
    except ValueError:
        raise _Reject("out_of_range", f"date {text!r} is not a calendar date") from None


def _rmc_date(s: str) -> date | None:
    """``ddmmyy`` -> date (years 80-99 -> 19yy, 00-79 -> 20yy); None if empty."""
    if not s:
        return None
    m = _DATE_RE.fullmatch(s)
    if m is None:
        raise _Reject("malformed", f"date {s!r} is not ddmmyy")
    yy = int(m[3])
    return _check_date(yy + (1900 if yy >= 80 else 2000), int(m[2]), int(m[1]), s)


def _utc(day: date, tod: float) -> datetime:
    # timedelta rounds to the microsecond; a leap second 23:59:60 lands on the next midnight,
    # the nearest instant a datetime can hold.
    return datetime(day.year, day.month, day.day, tzinfo=_UTC) + timedelta(seconds=tod)


_NAV_STATUS: Final = frozenset({"", "S", "C", "U", "V"})  # NMEA 4.1: safe, caution, unsafe, no status
_RMC_NAV_STATUS: Final = _RMC["nav_status"]
_GNS_NAV_STATUS: Final = 12  # the 13th field; pynmea2's GNS stops at the 12th


def _check_nav_status(d: list[str], index: int, what: str) -> None:
    """The NMEA 4.1 navigational status, when present, must be one of its letters (it is not used)."""
    if len(d) > index and d[index] not in _NAV_STATUS:
        raise _Reject("malformed", f"{what} navigational status {d[index]!r} is not S, C, U or V")


def _mode(s: str, what: str) -> str:
    """An RMC's or VTG's mode indicator (empty before NMEA 2.3): N is no fix, E/M/S no measurement."""
    if s and s not in _MODE_QUALITY:
        raise _Reject("malformed", f"{what} mode indicator {s!r} is not one of ADEFMNPRS")
    if s == "N":
        raise _Reject("no_fix", f"{what} mode indicator N (no fix)")
    if s in _NOT_MEASURED_MODES:
        raise _Reject("fix_not_measured", f"{what} mode indicator {s} (estimated, manual or simulated)")
    return s


class NmeaDecoder:
    """Turn checked NMEA sentences into :class:`GpsFix`, :class:`GpsVelocity`, :class:`GpsHeading`.

    ``projection`` gives the fixes' ``x``/``y`` (UTM easting/northing in the run's zone);
    with ``None`` they are NaN.  Fixes of quality 6, 7 or 8 are rejected "fix_not_measured"; those
    with a GGA/GNS quality below ``min_fix_quality``, fewer
    satellites in use than ``min_satellites`` or an HDOP above ``max_hdop`` (when the sentence
    reports them) are rejected "low_quality"; with 00 satellites in use, "no_fix".

    State kept between lines: the last date (from RMC or ZDA), whether a GGA/GNS has been
    seen (then RMC stops giving fixes), and the epoch of the last GGA/GNS fix.

    Cost per decode, median of ``timeit`` over 7 x 20 000 calls on a moving position
    (``python -m drivers.nmea`` prints it; Debian's CPython 3.11.2 on the 2-core machine,
    2026-12-24, the medians of 5 runs on a loaded machine, beside the commit before the GGA
    fast path, the two run alternately):

    =================================  =======  ======
    GGA, with a UtmProjection          8.6 us   (14.5)
    GGA, ``projection=None``           6.2 us   (9.7)
    RMC after a GGA (velocity only)    12.4 us  (12.4)
    RMC, no GGA (velocity + fix)       18.4 us  (18.5)
    VTG                                5.4 us   (5.2)
    HDT                                3.9 us   (3.7)
    GSV (rejected "unsupported")       5.8 us   (5.3)
    =================================  =======  ======

    A GGA of the usual shape is decoded in one regular-expression match (``_GGA_FAST``), the
    field checks and conversions shared with the careful path; every other line pays a slice
    to find it is not one.  The projection (``common.geo``: ``utm``'s formulas on Python
    floats) is the difference between the first two rows.  A one-entry memo skips it when the
    position repeats (boat at rest, the GGA and GNS of one epoch).
    """

    __slots__ = (
        "_date",
        "_date_tod",
        "_fix_position",
        "_fix_t",
        "_handlers",
        "_last_fix_epoch",
        "_midnight",
        "_position",
        "_seen_position_sentence",
        "_xy_key",
        "_xy_value",
        "counters",
        "fast_gga",
        "fast_gga_lines",
        "fix_hold_s",
        "max_hdop",
        "min_fix_quality",
        "min_satellites",
        "projection",
    )

    def __init__(
        self,
        projection: UtmProjection | None,
        *,
        min_fix_quality: int = 1,
        max_hdop: float | None = None,
        min_satellites: int = 1,
        fast_gga: bool = True,
        fix_hold_s: float | None = None,
    ) -> None:
        """``fast_gga``: a GGA of the usual shape in one match (``_GGA_FAST``, the same samples and
        counts, measured cheaper); False: every line the careful way.  ``fast_gga_lines`` counts
        the lines the fast way decoded or rejected (not those it left, with a wrong checksum).
        ``fix_hold_s``: how long (receive time) an accepted fix vouches for the velocities after
        it at most (the next position sentence decides first); None: no limit (``GpsDriver``: 1.5 s)."""
        if min_satellites < 0:
            raise ValueError(f"min_satellites must be >= 0, got {min_satellites!r}")
        if min_fix_quality < 1:
            raise ValueError(f"min_fix_quality must be >= 1 (0 means no fix), got {min_fix_quality!r}")
        if max_hdop is not None and not max_hdop > 0.0:
            raise ValueError(f"max_hdop must be positive or None, got {max_hdop!r}")
        if fix_hold_s is not None and not fix_hold_s > 0.0:
            raise ValueError(f"fix_hold_s must be positive or None, got {fix_hold_s!r}")
        self.projection = projection
        self.min_fix_quality = min_fix_quality
        self.min_satellites = min_satellites
        self.max_hdop = max_hdop
        self.fix_hold_s = fix_hold_s
        self.counters = DecoderCounters()
        self.fast_gga = fast_gga
        self.fast_gga_lines = 0
        self._handlers: dict[str, Callable[[list[str], float], list[GpsSample]]] = {
            "GGA": self._gga,
            "GNS": self._gns,
            "RMC": self._rmc,
            "VTG": self._vtg,
            "HDT": self._hdt,
            "ZDA": self._zda,
            "GSA": self._gsa,
        }
        self._date: date | None = None
        self._date_tod: float = 0.0
        self._midnight: datetime | None = None
        self._seen_position_sentence = False
        self._fix_t: float | None = None  # receive time of the last accepted fix, while it vouches
        self._fix_position = ("", "")  # that fix's sentence type and UTC time field
        self._position = ("", "")  # the same of the position sentence being decoded
        self._last_fix_epoch: tuple[str, float] | None = None
        self._xy_key: tuple[float, float] | None = None
        self._xy_value: tuple[float, float] = (math.nan, math.nan)

    @property
    def last_date(self) -> date | None:
        """The UTC date last reported by RMC or ZDA."""
        return self._date

    def decode(self, line: str, t: float) -> list[GpsSample]:
        """Samples from one sentence (``$...*HH``, CR/LF optional), stamped with receive time ``t``.

        Returns [] for a rejected line (counted in ``counters.rejected``) and for accepted
        sentences that carry no sample (ZDA, GSA).  Never raises on bad input.
        """
        try:
            # A GGA of the usual shape in one match (``_GGA_FAST``); anything else the careful way.
            is_gga = self.fast_gga and _PLAIN_DATA and type(line) is str and line[3:6] == "GGA"
            fast = _GGA_FAST.fullmatch(line) if is_gga else None
            if fast is not None and (samples := self._gga_fast(fast, t)) is not None:
                sentence_type = "GGA"
            else:
                sentence_type, data = self._check(line)
                samples = self._handlers[sentence_type](data, t)
        except _Reject as r:
            self._reject(r.reason, r.detail, line, t)
            return []
        except Exception as e:  # noqa: BLE001 - bad input must never take the loop down
            self._reject("malformed", f"unexpected {type(e).__name__}: {e}", line, t)
            return []
        self.counters.accepted[sentence_type] += 1
        return samples

    def _reject(self, reason: str, detail: str, line: str, t: float) -> None:
        self.counters.rejected[reason] += 1
        self.counters.last_reject = RejectInfo(
            reason, detail, line if isinstance(line, str) else repr(line), t
        )

    def _check(self, line: str) -> tuple[str, list[str]]:
        """Framing and checksum strictness; returns (sentence type, data fields) or raises _Reject."""
        if line[-1:] in ("\n", "\r"):
            line = line.rstrip("\r\n")
        if not line:
            raise _Reject("malformed", "empty line")
        leader = line[0]
        if leader != "$" and leader != "!":
            raise _Reject("malformed", "does not start with $ or !")
        star = line.rfind("*")
        if star < 0:
            raise _Reject("no_checksum", "no *HH checksum")
        hh = line[star + 1 :]
        if len(hh) != 2 or hh[0] not in _HEX_DIGITS or hh[1] not in _HEX_DIGITS:
            raise _Reject("bad_checksum", f"checksum field {hh!r} is not two hex digits")
        body = line[1:star]
        if not (body.isascii() and body.isprintable()):
            raise _Reject("malformed", "non-printable character inside the sentence")
        if "$" in body or "!" in body or "*" in body:
            raise _Reject("malformed", "reserved character ($ ! *) inside the sentence")
        computed = _xor_of_bytes(body.encode("ascii"))
        if computed != int(hh, 16):
            raise _Reject("bad_checksum", f"checksum {hh} does not match the computed {computed:02X}")
        # The checksum holds: from here on the line is what the receiver sent.
        comma = body.find(",")
        address = body if comma < 0 else body[:comma]
        if leader == "!":
            raise _Reject("unsupported", f"encapsulation sentence !{address}")
        if address[:1] == "P":
            raise _Reject("unsupported", f"proprietary sentence ${address}")
        if _ADDRESS_RE.fullmatch(address) is None:
            raise _Reject("malformed", f"address field {address!r} is not talker + 3-letter type")
        sentence_type = address[2:]
        counts = _FIELD_COUNTS.get(sentence_type)
        if counts is None:
            raise _Reject("unsupported", f"sentence type {sentence_type} is not used")
        if comma < 0:
            raise _Reject("malformed", f"{sentence_type} without data fields")
        # The data fields, as pynmea2's sentence object holds them (its ``data`` is the split list:
        # TalkerSentence.__init__ copies it, which _PLAIN_DATA checks at import) and read by the
        # field indices pynmea2 declares for the type (_pynmea2_fields).  pynmea2.parse()'s regex
        # and checksum steps are done, more strictly, above; the object itself is built only for a
        # pynmea2 whose sentence classes do more than keep the fields (~1 us a sentence saved).
        data: list[str] = body[comma + 1 :].split(",")
        if not _PLAIN_DATA:
            data = _SENTENCE_CLASSES[sentence_type](address[:2], sentence_type, data).data
        if len(data) not in counts:
            raise _Reject("malformed", f"{sentence_type} with {len(data)} fields")
        if sentence_type in ("GGA", "GNS") or (sentence_type == "RMC" and not self._seen_position_sentence):
            self._position_sentence(sentence_type, data[_POSITION_TIME])
        if sentence_type in ("GGA", "GNS"):
            self._seen_position_sentence = True
        return sentence_type, data

    # -- helpers ------------------------------------------------------------------------------

    def _receiver_time(self, tod: float | None) -> datetime | None:
        """Time of day on the last date seen, rolled over a midnight between the two sentences."""
        midnight = self._midnight
        if tod is None or midnight is None:
            return None
        delta = tod - self._date_tod
        if delta < -43200.0:  # e.g. GGA 00:00:00 after the RMC of 23:59:59 gave the date
            midnight += _ONE_DAY
        elif delta > 43200.0:  # a late GGA 23:59:59 after the RMC of 00:00:00
            midnight -= _ONE_DAY
        return midnight + timedelta(seconds=tod)

    def _remember_date(self, day: date, tod: float) -> None:
        if day != self._date:
            self._date = day
            self._midnight = datetime(day.year, day.month, day.day, tzinfo=_UTC)
        self._date_tod = tod

    def _xy(self, lat: float, lon: float) -> tuple[float, float]:
        if self.projection is None:
            return math.nan, math.nan
        key = (lat, lon)
        if key != self._xy_key:  # a one-entry memo: GGA+GNS of one epoch, a boat at rest
            try:
                self._xy_value = self.projection.to_xy(lat, lon)
            except ProjectionError as e:
                raise _Reject("out_of_range", str(e)) from None
            self._xy_key = key
        return self._xy_value

    def _check_quality(self, quality: int, hdop: float | None, what: str, satellites: int | None = None) -> None:
        if quality in _NOT_MEASURED_QUALITIES:
            raise _Reject("fix_not_measured", f"{what} fix quality {quality} (estimated, manual or simulated)")
        if quality < self.min_fix_quality:
            raise _Reject("low_quality", f"{what} fix quality {quality} < {self.min_fix_quality}")
        if satellites is not None and satellites < self.min_satellites:
            if satellites == 0:
                raise _Reject("no_fix", f"{what} fix quality {quality} with 00 satellites in use")
            raise _Reject("low_quality", f"{what} {satellites} satellites in use < {self.min_satellites}")
        if self.max_hdop is not None and hdop is not None and hdop > self.max_hdop:
            raise _Reject("low_quality", f"{what} HDOP {hdop:g} > {self.max_hdop:g}")

    def _position_sentence(self, sentence_type: str, time_text: str) -> None:
        """A position sentence (GGA/GNS; RMC while the receiver sends neither) of UTC ``time_text``: the
        velocities after it are vouched for only if it is accepted -- or if the other of a GGA/GNS
        pair of its epoch already gave an accepted fix (a GGA with 00 satellites beside its epoch's
        GNS, as Furuno's GL-GA sends them)."""
        self._position = (sentence_type, time_text)
        fix_type, fix_time = self._fix_position
        if not (time_text and time_text == fix_time and (sentence_type, fix_type) in _GGA_GNS_PAIRS):
            self._fix_t = None

    def _accepted_fix(self, t: float) -> None:
        """The position sentence being decoded gave an accepted fix at receive time ``t``."""
        self._fix_t = t
        self._fix_position = self._position

    def _check_velocity_fix(self, what: str, t: float) -> None:
        """A velocity (RMC's, VTG's) is taken only after an accepted fix: the receiver's last position
        sentence (GGA/GNS; RMC when the receiver sends neither) gave one, at most ``fix_hold_s`` ago."""
        fix_t = self._fix_t
        if fix_t is None:
            raise _Reject("velocity_without_fix", f"{what}: the last position sentence was not an accepted fix")
        hold = self.fix_hold_s
        if hold is not None and t - fix_t > hold:
            raise _Reject("velocity_without_fix", f"{what}: the last accepted fix is {t - fix_t:.3f} s old (> {hold:g} s)")

    def _position_fix(
        self, what: str, d: list[str], at: _PositionLayout, quality: int, t: float
    ) -> list[GpsSample]:
        lat_s = d[at.lat]
        lon_s = d[at.lon]
        if not lat_s or not lon_s:
            raise _Reject("no_fix", f"{what} without latitude/longitude")
        lat = _coordinate(lat_s, d[at.lat_dir], 90.0, "N", "S", "latitude")
        lon = _coordinate(lon_s, d[at.lon_dir], 180.0, "E", "W", "longitude")
        tod = _time_of_day(d[at.timestamp])
        satellites = _count(d[at.num_sats], "satellites")
        hdop_s = d[at.hdop]
        hdop = _nonneg(hdop_s, "HDOP") if hdop_s else None
        alt_s = d[at.altitude]
        altitude = _number(alt_s, "altitude") if alt_s else None
        if alt_s and at.altitude_units >= 0 and d[at.altitude_units] != "M":
            raise _Reject("malformed", f"altitude unit {d[at.altitude_units]!r} is not M")
        return self._fix(what, t, lat, lon, tod, quality, satellites, hdop, altitude)

    def _fix(
        self, what: str, t: float, lat: float, lon: float, tod: float | None, quality: int,
        satellites: int | None, hdop: float | None, altitude: float | None,
    ) -> list[GpsSample]:
        """A GGA/GNS's decoded fields -> the fix: the quality limits, the projection, one fix per epoch."""
        self._check_quality(quality, hdop, what, satellites)
        x, y = self._xy(lat, lon)
        self._accepted_fix(t)
        if tod is not None:
            epoch = self._last_fix_epoch
            self._last_fix_epoch = (what, tod)
            if epoch is not None and epoch[1] == tod and epoch[0] != what:
                self.counters.duplicates += 1  # the GGA and the GNS of one epoch: one fix
                return []
        return [GpsFix(t, self._receiver_time(tod), lat, lon, x, y, quality, satellites, hdop, altitude)]

    # -- sentences ----------------------------------------------------------------------------

    def _gga(self, d: list[str], t: float) -> list[GpsSample]:
        q = d[_GGA["gps_qual"]]
        if not q:
            raise _Reject("no_fix", "GGA without fix quality")
        if not q.isdigit():
            raise _Reject("malformed", f"GGA fix quality {q!r} is not a digit")
        quality = int(q)
        if quality == 0:
            raise _Reject("no_fix", "GGA fix quality 0")
        if quality > 9:
            raise _Reject("out_of_range", f"GGA fix quality {q!r} > 9")
        return self._position_fix("GGA", d, _GGA_LAYOUT, quality, t)

    def _gga_fast(self, m: re.Match[str], t: float) -> list[GpsSample] | None:
        """``_check`` and ``_gga`` of a line ``_GGA_FAST`` matched: of their checks, those its shape leaves
        to fail, in their order, and the same conversions; None (nothing done) if the checksum is wrong."""
        (body, hh, mm, ss, lat_deg, lat_min, lat_dir, lon_deg, lon_min, lon_dir, quality, satellites, hdop,
         altitude, checksum) = m.groups()
        if _xor_of_bytes(body.encode("ascii")) != int(checksum, 16):
            return None
        self.fast_gga_lines += 1
        self._seen_position_sentence = True
        self._position_sentence("GGA", m.string[m.start(2) : m.end(4)])
        lat = _degrees(lat_deg, lat_min, lat_dir, 90.0, "N", "S", "latitude")
        lon = _degrees(lon_deg, lon_min, lon_dir, 180.0, "E", "W", "longitude")
        tod = _seconds(hh, mm, ss)
        return self._fix(
            "GGA", t, lat, lon, tod, int(quality), int(satellites) if satellites else None,
            float(hdop) if hdop is not None else None, float(altitude) if altitude is not None else None,
        )

    def _gns(self, d: list[str], t: float) -> list[GpsSample]:
        _check_nav_status(d, _GNS_NAV_STATUS, "GNS")
        modes = d[_GNS["mode_indicator"]]
        if not modes:
            raise _Reject("no_fix", "GNS without mode indicator")
        if any(c not in _MODE_QUALITY for c in modes):
            raise _Reject("malformed", f"GNS mode indicator {modes!r} is not made of ADEFMNPRS")
        for c in _GNS_MODE_PRIORITY:
            if c in modes:
                quality = _MODE_QUALITY[c]
                break
        else:
            raise _Reject("no_fix", f"GNS mode indicator {modes!r}")
        return self._position_fix("GNS", d, _GNS_LAYOUT, quality, t)

    def _rmc(self, d: list[str], t: float) -> list[GpsSample]:
        status = d[_RMC["status"]]
        if status == "V":
            raise _Reject("no_fix", "RMC status V (receiver warning)")
        if status != "A":
            raise _Reject("malformed", f"RMC status {status!r} is not A or V")
        mode = _mode(d[_RMC["mode_indicator"]], "RMC") if len(d) > _RMC["mode_indicator"] else ""
        _check_nav_status(d, _RMC_NAV_STATUS, "RMC")
        lat_s, lon_s = d[_RMC["lat"]], d[_RMC["lon"]]
        if not lat_s or not lon_s:
            raise _Reject("no_fix", "RMC without latitude/longitude")
        lat = _coordinate(lat_s, d[_RMC["lat_dir"]], 90.0, "N", "S", "latitude")
        lon = _coordinate(lon_s, d[_RMC["lon_dir"]], 180.0, "E", "W", "longitude")
        tod = _time_of_day(d[_RMC["timestamp"]])
        day = _rmc_date(d[_RMC["datestamp"]])
        speed_s = d[_RMC["spd_over_grnd"]]
        speed_kn = _nonneg(speed_s, "speed") if speed_s else None
        course_s = d[_RMC["true_course"]]
        course = _angle(course_s, "course") if course_s else None
        receiver_time = _utc(day, tod) if day is not None and tod is not None else None
        out: list[GpsSample] = []
        if not self._seen_position_sentence:  # no GGA/GNS from this receiver: RMC is the fix
            quality = _MODE_QUALITY[mode] if mode else 1
            self._check_quality(quality, None, "RMC")
            x, y = self._xy(lat, lon)
            out.append(GpsFix(t, receiver_time, lat, lon, x, y, quality, None, None, None))
            self._accepted_fix(t)
        elif speed_kn is not None:
            self._check_velocity_fix("RMC", t)
        if speed_kn is not None:
            out.append(GpsVelocity(t, receiver_time, speed_kn * KNOT_MPS, course))
        if receiver_time is not None:  # accepted: now (and only now) the date is remembered
            assert day is not None and tod is not None
            self._remember_date(day, tod)
        return out

    def _vtg(self, d: list[str], t: float) -> list[GpsSample]:
        if len(d) > _VTG["faa_mode"]:
            _mode(d[_VTG["faa_mode"]], "VTG")
        for name, unit in (
            ("true_track_sym", "T"),
            ("mag_track_sym", "M"),
            ("spd_over_grnd_kts_sym", "N"),
            ("spd_over_grnd_kmph_sym", "K"),
        ):
            sym = d[_VTG[name]]
            if sym and sym != unit:
                raise _Reject("malformed", f"VTG unit {sym!r} where {unit} belongs")
        kmh = d[_VTG["spd_over_grnd_kmph"]]
        knots = d[_VTG["spd_over_grnd_kts"]]
        if knots:  # as RMC (knots only) and gpsd: one rounding for both velocity sentences
            speed = _nonneg(knots, "speed kn") * KNOT_MPS
        elif kmh:
            speed = _nonneg(kmh, "speed km/h") * KMH_MPS
        else:
            raise _Reject("empty", "VTG without speed")
        course_s = d[_VTG["true_track"]]
        course = _angle(course_s, "course") if course_s else None
        self._check_velocity_fix("VTG", t)
        return [GpsVelocity(t, None, speed, course)]

    def _hdt(self, d: list[str], t: float) -> list[GpsSample]:
        heading_s = d[_HDT["heading"]]
        if not heading_s:
            raise _Reject("empty", "HDT without heading")
        if d[_HDT["hdg_true"]] != "T":
            raise _Reject("malformed", f"HDT reference {d[_HDT['hdg_true']]!r} is not T")
        return [GpsHeading(t, _angle(heading_s, "heading"))]

    def _zda(self, d: list[str], t: float) -> list[GpsSample]:
        ts, dd, mm, yyyy = (d[_ZDA[n]] for n in ("timestamp", "day", "month", "year"))
        if not (ts and dd and mm and yyyy):
            raise _Reject("empty", "ZDA without time or date")
        tod = _time_of_day(ts)
        if not (dd.isdigit() and mm.isdigit() and _YEAR_RE.fullmatch(yyyy)):
            raise _Reject("malformed", f"ZDA date {dd!r},{mm!r},{yyyy!r} is not dd,mm,yyyy")
        day = _check_date(int(yyyy), int(mm), int(dd), f"{dd},{mm},{yyyy}")
        assert tod is not None
        self._remember_date(day, tod)
        return []

    def _gsa(self, d: list[str], t: float) -> list[GpsSample]:
        return []  # DOPs and satellites used: accepted, not turned into a sample yet


# ---------------------------------------------------------------------------------------------
# Formatting (the simulated receiver)
# ---------------------------------------------------------------------------------------------

_TALKER_RE: Final = re.compile(r"[A-Z0-9]{2}")


# ``f"{n:02d}"`` for 0-99 and ``f"{n:02X}"`` for 0-255, looked up rather than formatted (the time and
# date fields and the checksum of every sentence the simulated receiver sends).
_TWO_DIGITS: Final = tuple(f"{n:02d}" for n in range(100))
_HEX_BYTE: Final = tuple(f"{n:02X}" for n in range(256))


def with_checksum(body: str) -> str:
    """``GPGGA,...`` -> ``$GPGGA,...*HH`` (uppercase hex).  No CR/LF."""
    if not (body.isascii() and body.isprintable()) or "$" in body or "!" in body or "*" in body:
        raise ValueError(f"NMEA body must be printable ASCII without $ ! *: {body!r}")
    return f"${body}*{_HEX_BYTE[nmea_checksum(body)]}"


_VALID_TALKERS: set[str] = set()  # talkers already checked (a receiver uses one or two)


def _talker(talker: str) -> str:
    if talker in _VALID_TALKERS:
        return talker
    if _TALKER_RE.fullmatch(talker) is None:
        raise ValueError(f"talker must be two uppercase letters or digits, got {talker!r}")
    _VALID_TALKERS.add(talker)
    return talker


_HALF_CENTISECOND: Final = timedelta(microseconds=5000)


def _rounded_utc(utc: datetime) -> datetime:
    """UTC rounded to the centisecond that hhmmss.ss shows (carry into the date included)."""
    if utc.tzinfo is None or utc.utcoffset() is None:
        raise ValueError("utc must be a timezone-aware datetime")
    u = utc.astimezone(_UTC) + _HALF_CENTISECOND
    return u.replace(microsecond=u.microsecond - u.microsecond % 10000)


def _hhmmss(u: datetime) -> str:
    two = _TWO_DIGITS
    return f"{two[u.hour]}{two[u.minute]}{two[u.second]}.{two[u.microsecond // 10000]}"


def _ddmm(
    value_deg: float, deg_digits: int, decimals: int, max_deg: float, positive: str, negative: str, what: str
) -> str:
    """Signed degrees -> ``ddmm.mmmmm,N`` with the minutes rounded (and carried) as a receiver does."""
    if not (math.isfinite(value_deg) and -max_deg <= value_deg <= max_deg):
        raise ValueError(f"{what} {value_deg!r} is outside [-{max_deg:g}, {max_deg:g}] deg")
    if not 0 <= decimals <= 10:
        raise ValueError(f"decimals must be in [0, 10], got {decimals!r}")
    scale = 10**decimals
    units = round(abs(value_deg) * 60.0 * scale)  # whole 10^-decimals arc-minutes: carries by itself
    deg, rest = divmod(units, 60 * scale)
    minutes, frac = divmod(rest, scale)
    # zfill: what the format specs 0{deg_digits}d / 02d / 0{decimals}d give for these non-negative
    # ints, without building the nested specs at run time (four fields an epoch).
    text = str(deg).zfill(deg_digits) + str(minutes).zfill(2)
    if decimals:
        text += "." + str(frac).zfill(decimals)
    return f"{text},{negative if value_deg < 0.0 and units else positive}"


def _speed_knots(speed_mps: float) -> float:
    if not (math.isfinite(speed_mps) and speed_mps >= 0.0):
        raise ValueError(f"speed_mps {speed_mps!r} must be finite and >= 0")
    return speed_mps / KNOT_MPS + 0.0  # + 0.0: never "-0.000"


def _bearing(deg: float | None, decimals: int = 2) -> str:
    """Compass bearing -> ``ddd.dd`` in [0, 360), empty for None."""
    if deg is None:
        return ""
    if not math.isfinite(deg):
        raise ValueError(f"bearing {deg!r} is not finite")
    scale = 10**decimals
    units = round((deg % 360.0) * scale) % (360 * scale)  # 359.996 -> 0.00, not 360.00
    whole, frac = divmod(units, scale)
    return f"{whole}.{frac:0{decimals}d}" if decimals else f"{whole}"


def format_gga(
    utc: datetime,
    latitude_deg: float,
    longitude_deg: float,
    *,
    fix_quality: int = 1,
    satellites: int = 10,
    hdop: float = 0.9,
    altitude_m: float = 0.0,
    geoid_separation_m: float = 0.0,
    talker: str = "GP",
    decimals: int = 5,
) -> str:
    """``$GPGGA,hhmmss.ss,ddmm.mmmmm,N,dddmm.mmmmm,E,q,ss,h.h,a.a,M,g.g,M,,*HH``; with quality 0 the
    receiver's no-fix form, the position and altitude fields empty."""
    if not 0 <= fix_quality <= 9:
        raise ValueError(f"fix_quality {fix_quality!r} is not in 0..9")
    if not 0 <= satellites <= 99:
        raise ValueError(f"satellites {satellites!r} is not in 0..99")
    if not (math.isfinite(hdop) and hdop >= 0.0):
        raise ValueError(f"hdop {hdop!r} must be finite and >= 0")
    if not (math.isfinite(altitude_m) and math.isfinite(geoid_separation_m)):
        raise ValueError("altitude_m and geoid_separation_m must be finite")
    u = _rounded_utc(utc)
    if fix_quality == 0:  # no fix: the time, quality 0 and the satellites; no position, as receivers send it
        return with_checksum(f"{_talker(talker)}GGA,{_hhmmss(u)},,,,,0,{satellites:02d},{hdop:.1f},,M,,M,,")
    lat = _ddmm(latitude_deg, 2, decimals, 90.0, "N", "S", "latitude")
    lon = _ddmm(longitude_deg, 3, decimals, 180.0, "E", "W", "longitude")
    return with_checksum(
        f"{_talker(talker)}GGA,{_hhmmss(u)},{lat},{lon},{fix_quality},{satellites:02d},{hdop:.1f},"
        f"{altitude_m + 0.0:.1f},M,{geoid_separation_m + 0.0:.1f},M,,"
    )


def format_rmc(
    utc: datetime,
    latitude_deg: float,
    longitude_deg: float,
    speed_mps: float,
    course_compass_deg: float | None,
    *,
    valid: bool = True,
    talker: str = "GP",
    decimals: int = 5,
) -> str:
    """``$GPRMC,hhmmss.ss,A,ddmm.mmmmm,N,dddmm.mmmmm,E,s.sss,c.cc,ddmmyy,,,A*HH``.

    With ``valid=False`` the receiver's no-fix form: status V, empty position, speed and
    course, mode N (the date and time are still sent).
    """
    u = _rounded_utc(utc)
    date_s = f"{_TWO_DIGITS[u.day]}{_TWO_DIGITS[u.month]}{_TWO_DIGITS[u.year % 100]}"
    if not valid:
        return with_checksum(f"{_talker(talker)}RMC,{_hhmmss(u)},V,,,,,,,{date_s},,,N")
    lat = _ddmm(latitude_deg, 2, decimals, 90.0, "N", "S", "latitude")
    lon = _ddmm(longitude_deg, 3, decimals, 180.0, "E", "W", "longitude")
    knots = _speed_knots(speed_mps)
    return with_checksum(
        f"{_talker(talker)}RMC,{_hhmmss(u)},A,{lat},{lon},{knots:.3f},{_bearing(course_compass_deg)},{date_s},,,A"
    )


def format_vtg(speed_mps: float, course_compass_deg: float | None, *, talker: str = "GP") -> str:
    """``$GPVTG,c.cc,T,,M,s.sss,N,k.kkk,K,A*HH`` (no magnetic course: a GPS does not know it)."""
    knots = _speed_knots(speed_mps)
    kmh = speed_mps * 3.6 + 0.0
    return with_checksum(
        f"{_talker(talker)}VTG,{_bearing(course_compass_deg)},T,,M,{knots:.3f},N,{kmh:.3f},K,A"
    )


def format_hdt(heading_compass_deg: float, *, talker: str = "HE", decimals: int = 2) -> str:
    """``$HEHDT,h.hh,T*HH`` (true heading of a GPS compass)."""
    return with_checksum(f"{_talker(talker)}HDT,{_bearing(heading_compass_deg, decimals)},T")


def format_zda(utc: datetime, talker: str = "GP") -> str:
    """``$GPZDA,hhmmss.ss,dd,mm,yyyy,00,00*HH`` (local zone 00:00)."""
    u = _rounded_utc(utc)
    return with_checksum(f"{_talker(talker)}ZDA,{_hhmmss(u)},{u.day:02d},{u.month:02d},{u.year:04d},00,00")


# ---------------------------------------------------------------------------------------------
# Benchmark: ``python -m drivers.nmea`` (from the repository root) prints the decode costs.
# ---------------------------------------------------------------------------------------------


def _benchmark(number: int = 20000, repeat: int = 7) -> dict[str, float]:
    """Median cost in microseconds of one decode per sentence type (a moving boat: no memo hits)."""
    import itertools
    import statistics
    import timeit

    utc = datetime(2024, 3, 18, 13, 28, 20, 600000, tzinfo=_UTC)
    projection = UtmProjection.for_origin(41.57, -93.75)

    def cost(lines: list[str], decoder: NmeaDecoder) -> float:
        cycle = itertools.cycle(lines)
        decoder.decode(lines[0], 0.0)
        runs = timeit.repeat(lambda: decoder.decode(next(cycle), 0.0), number=number, repeat=repeat)
        return statistics.median(runs) / number * 1e6

    lats = [41.5749702 + i * 1e-5 for i in range(64)]
    gga = [format_gga(utc, lat, -93.75055864, altitude_m=278.0) for lat in lats]
    rmc = [format_rmc(utc, lat, -93.75055864, 1.5, 92.3) for lat in lats]
    with_gga = NmeaDecoder(projection)
    with_gga.decode(gga[0], 0.0)
    return {
        "GGA": cost(gga, NmeaDecoder(projection)),
        "GGA (projection=None)": cost(gga, NmeaDecoder(None)),
        "RMC (after a GGA: velocity only)": cost(rmc, with_gga),
        "RMC (no GGA: velocity + fix)": cost(rmc, NmeaDecoder(projection)),
        "VTG": cost([format_vtg(1.5 + i * 0.01, 92.3) for i in range(64)], with_gga),
        "HDT": cost([format_hdt(92.3 + i * 0.01) for i in range(64)], with_gga),
        "GSV (unsupported)": cost(
            ["$GPGSV,3,1,11,01,78,221,47,03,09,042,00,04,05,242,00,06,04,149,00*70"], with_gga
        ),
    }


if __name__ == "__main__":
    for name, us in _benchmark().items():
        print(f"{name:34s} {us:6.1f} us")
