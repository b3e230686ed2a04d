"""How a field log's messages are encoded: ROS 2 CDR for the signals, JSON for the events.

The signals (``hil.core.recording.SIGNALS``: every tick's /tick, /control, /estimates/*, the raw
traffic, ...) are written as ROS 2 messages: a ``ros2msg`` schema per signal and the ``cdr``
message encoding, which Foxglove and every ROS 2 tool decode.  A message is the 4-byte
encapsulation header (CDR, little-endian) and the fields in order, each aligned to its size
(counted from after the header); a ``string`` or ``uint8[]`` is a uint32 count and its bytes, and
comes last.  Values that may be unknown have no null in CDR: a float is NaN, an int32 is
-2147483648 and an int8 (a bool that may be unknown) is -1; they read back as None.  The derived
values (commands, setpoints, guidance, the estimates' rates, the gyro's rate and bias, the truth's
heading, velocities and angles) are float32, 7 significant digits, and a magnitude beyond
float32's 3.4e38 is written as an infinity; times, the tick's period and positions (UTM metres)
are float64 (``hil.core.recording.SIGNALS`` gives each field's type).

A log is read with the layout its own schemas give (``codec_from_schema``), so a log written
when a field was float64 reads as it was written.

The loop packs a signal with one ``struct.pack`` call that builds the whole frame it hands to
the writer process (``hil.record.mcap_writer``): frame header (channel, log time, length) and
the CDR message together.  ``SignalCodec.writer_source`` is that function's generated source,
``decoder_source`` the reader's; both are written out for the current layouts into
``hil.record.signal_cdr`` (``python -m hil.record.codecs``), which ``make install`` compiles.

The events and the run's header (/run, /config, /mission, /events/*, /health) stay JSON with a
JSON schema.  Logs written before the signals were CDR (every topic JSON, bytes as base64, CAN
data as hex) are read through ``decode_legacy_json``, which gives the same payloads as CDR does.
"""

from __future__ import annotations

import base64
import json
import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from hil.core.recording import SIGNALS, Field, signal_schema

CDR_LE = b"\x00\x01\x00\x00"
FRAME = struct.Struct("<HqI")  # channel id, log time ns, payload length: one message on the pipe
INT32_NULL = -(2**31)
NAN = math.nan

# Field type -> (struct code, alignment, ros2msg type, the value written for None).
_CDR_TYPES: dict[str, tuple[str, int, str, str | None]] = {
    "f64": ("d", 8, "float64", None),
    "f64?": ("d", 8, "float64", "NAN"),
    "f32": ("f", 4, "float32", None),
    "f32?": ("f", 4, "float32", "NAN"),
    "i32": ("i", 4, "int32", None),
    "i32?": ("i", 4, "int32", "INT32_NULL"),
    "u32": ("I", 4, "uint32", None),
    "bool": ("?", 1, "bool", None),
    "bool?": ("b", 1, "int8", "-1"),
    "vec3": ("3d", 8, "float64[3]", None),
    "vec3f": ("3f", 4, "float32[3]", None),
    "rx|tx": ("B", 1, "uint8", None),
}
_MISSING: dict[str, Any] = {"f64": NAN, "f64?": None, "f32": NAN, "f32?": None, "i32": 0, "i32?": None, "u32": 0,
                           "bool": False, "bool?": None, "vec3": (NAN, NAN, NAN), "vec3f": (NAN, NAN, NAN),
                           "rx|tx": "rx", "str": "", "bytes": b""}
_COMMENTS = {"f64?": "NaN when unknown", "f32?": "NaN when unknown", "i32?": "-2147483648 when unknown",
             "bool?": "1 true, 0 false, -1 unknown", "rx|tx": "0 received, 1 sent"}
_F32 = struct.Struct("<f")
_FLOAT32_MAX = _F32.unpack(b"\xff\xff\x7f\x7f")[0]
_VECTORS = ("vec3", "vec3f")
_FLOAT32S = ("f32", "f32?", "vec3f")


def to_float32(value: Any) -> Any:
    """A float as float32 holds it: beyond its range an infinity of the same sign (struct's
    ``f`` raises there); other values (None, an int, a string) as they are."""
    if isinstance(value, float):
        if value > _FLOAT32_MAX:
            return math.inf
        if value < -_FLOAT32_MAX:
            return -math.inf
        return _F32.unpack(_F32.pack(value))[0]
    return value


def _pad(offset: int, align: int) -> int:
    return (-offset) % align


def _call(name: str, args: list[str], indent: int) -> str:
    """``name(a, b, ...)`` as generated source: on one line, or an argument a line when long."""
    one_line = f"{name}({', '.join(args)})"
    if len(one_line) + indent <= 100:
        return one_line
    inner = " " * (indent + 4)
    return f"{name}(\n" + "".join(f"{inner}{a},\n" for a in args) + " " * indent + ")"


@dataclass(frozen=True)
class SignalCodec:
    """The CDR layout of one signal: its ros2msg schema, how the loop packs it, how a reader unpacks it."""

    name: str
    fields: tuple[Field, ...]
    fixed: struct.Struct  # the fixed part after the encapsulation header, with its padding
    tail: Field | None  # the last field when it is a string or bytes
    # Each fixed field's first byte in a message (the encapsulation header's 4 included); follows
    # from the fields, so not compared.
    offsets: dict[str, int] = field(compare=False)

    @classmethod
    def of(cls, name: str, fields: tuple[Field, ...]) -> SignalCodec:
        codes, offset, offsets = ["<"], 0, {}
        tail = fields[-1] if fields[-1].type in ("str", "bytes") else None
        for f in fields[:-1] if tail else fields:
            if f.type in ("str", "bytes"):
                raise ValueError(f"{name}.{f.name}: a string or bytes field must come last")
            code, align, _, _ = _CDR_TYPES[f.type]
            pad = _pad(offset, align)
            codes.append(f"{pad}x" if pad else "")
            codes.append(code)
            offsets[f.name] = 4 + offset + pad
            offset += pad + struct.calcsize("<" + code)
        if tail is not None:  # the count, aligned to 4
            pad = _pad(offset, 4)
            codes.append(f"{pad}xI" if pad else "I")
        return cls(name, fields, struct.Struct("".join(codes)), tail, offsets)

    @cached_property
    def float32_fields(self) -> frozenset[str]:
        """The fields held as float32 (a replay compares its values at that precision)."""
        return frozenset(f.name for f in self.fields if f.type in _FLOAT32S)

    @property
    def type_name(self) -> str:
        """The ROS 2 message type: ``/raw/gps`` -> ``boat_hil/msg/RawGps``."""
        return "boat_hil/msg/" + "".join(part.title() for part in self.name.strip("/").split("/"))

    def ros2msg(self) -> str:
        """The schema Foxglove reads (``ros2msg`` text)."""
        lines = [f"# {self.name} (boat-hil field log)"]
        for f in self.fields:
            kind = "string" if f.type == "str" else "uint8[]" if f.type == "bytes" else _CDR_TYPES[f.type][2]
            note = "; ".join(x for x in (f.doc, _COMMENTS.get(f.type, "")) if x)
            lines.append(f"{kind} {f.name}" + (f"  # {note}" if note else ""))
        return "\n".join(lines) + "\n"

    def writer_source(self) -> str:
        """The source of ``make_writer``'s function: the frame in one ``struct.pack`` call."""
        names = [f.name for f in self.fields]

        def packed(clip: bool) -> str:  # the pack call; ``clip``: float32 fields through to_float32
            args: list[str] = []
            for f in self.fields[:-1] if self.tail else self.fields:
                null = _CDR_TYPES[f.type][3]
                if f.type in _VECTORS:
                    args.append(f"*map(to_float32, {f.name})" if clip and f.type == "vec3f" else f"*{f.name}")
                    continue
                if f.type == "rx|tx":
                    arg = f"({f.name} == 'tx')"
                elif null is not None:
                    arg = f"{null} if {f.name} is None else {f.name}"
                else:
                    arg = f.name
                args.append(f"to_float32({arg})" if clip and f.type in _FLOAT32S else arg)
            length = str(size) if self.tail is None else f"{size} + n"
            return _call("pack", ["channel", "round(t * 1e9)", length, "CDR_LE", *args,
                                  *([] if self.tail is None else ["n"])], 12 if clip else 8)

        errors = "(struct.error, TypeError, ValueError, AttributeError, OverflowError)"
        size = 4 + self.fixed.size
        take_tail: list[str] = []
        if self.tail is not None:
            tail = self.tail.name
            # (bytes as they are; a bytearray or memoryview copied; anything else raises TypeError here)
            encode = f"{tail}.encode() + b'\\0'" if self.tail.type == "str" else \
                f"{tail} if type({tail}) is bytes else memoryview({tail}).tobytes()"
            take_tail = [f"tail = {encode}", "n = len(tail)"]
        body = ["    try:", *(f"        {line}" for line in take_tail), f"        frame = {packed(False)}",
                f"    except {errors} as exc:"]
        if any(f.type in _FLOAT32S for f in self.fields):
            # A float beyond float32's range (struct raises): written as an infinity.
            body += ["        try:",
                     *(f"            {line}" for line in take_tail),
                     f"            frame = {packed(True)}",
                     f"        except {errors}:",
                     f"            log.unencodable({self.name!r}, exc)",
                     "            return"]
        else:
            body += [f"        log.unencodable({self.name!r}, exc)",
                     "        return"]
        body.append("    extend(frame)")
        if self.tail is not None:
            body.append("    extend(tail)")
        params = _call("def write", [f"{name}: {'float' if name == 't' else 'Any'}" for name in names], 0)
        head = [f"{params} -> None:",
                "    if t >= log.next_chunk_t:",
                "        log.chunk_boundary(t)",
                "    log.queued += 1"]
        return "\n".join(head + body) + "\n"

    @property
    def spec(self) -> tuple[tuple[str, str], ...]:
        """The layout as names and types: what ``hil.record.signal_cdr``'s functions were generated for."""
        return tuple((f.name, f.type) for f in self.fields)

    @property
    def frame_format(self) -> str:
        """The ``struct`` format of a whole frame: its header, the encapsulation, the fixed fields."""
        return FRAME.format + "4s" + self.fixed.format.lstrip("<")

    def make_writer(self, log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
        """``write(t, *values)`` appending the framed message to ``buf``; ``log`` is the writer with
        ``next_chunk_t``, ``chunk_boundary(t)``, ``queued`` and ``unencodable(topic, exc)`` (a value
        that does not fit its field: counted, never raised into the loop).  The function is
        ``hil.record.signal_cdr``'s for the current layouts (compiled with the loop), else one
        generated from ``writer_source`` now (a log's older layout)."""
        generated = _generated(self, "WRITERS")
        if generated is not None:
            return generated(log, buf, channel)
        return self.writer_from_source(log, buf, channel)

    def writer_from_source(self, log: Any, buf: bytearray, channel: int) -> Callable[..., None]:
        """``make_writer``'s function made from ``writer_source`` at run time."""
        scope: dict[str, Any] = {"pack": struct.Struct(self.frame_format).pack, "extend": buf.extend,
                                 "channel": channel, "log": log, "CDR_LE": CDR_LE, "NAN": NAN,
                                 "INT32_NULL": INT32_NULL, "struct": struct, "to_float32": to_float32, "Any": Any}
        key = (self.name, self.fields)
        code = _WRITER_CODE.get(key)
        if code is None:
            code = _WRITER_CODE[key] = compile(self.writer_source(), f"<writer of {self.name}>", "exec")
        exec(code, scope)  # noqa: S102
        return scope["write"]

    def values(self, payload: dict[str, Any]) -> tuple[Any, ...]:
        """A payload dict's values in field order; a field it lacks is unknown (NaN for a float64
        that cannot be None, false, zero, empty)."""
        return tuple(payload[f.name] if f.name in payload else _MISSING[f.type] for f in self.fields)

    def encode(self, payload: dict[str, Any]) -> bytes:
        """A payload dict as CDR (the slow path: replays, imports, tests)."""
        buf = bytearray()
        self.make_writer(_NoChunks(), buf, 0)(*self.values(payload))
        return bytes(buf[FRAME.size:])

    def decoder_source(self) -> str:
        """The source of ``decode``: one ``unpack_from`` and the payload dict (None where unknown)."""
        items, k = [], 0
        for f in self.fields[:-1] if self.tail else self.fields:
            if f.type in _VECTORS:
                items.append(f"{f.name!r}: [v{k}, v{k + 1}, v{k + 2}]")
                k += 3
                continue
            v = f"v{k}"
            k += 1
            items.append(f"{f.name!r}: " + {
                "f64?": f"None if {v} != {v} else {v}", "f32?": f"None if {v} != {v} else {v}",
                "i32?": f"None if {v} == INT32_NULL else {v}", "bool?": f"None if {v} < 0 else {v} == 1",
                "rx|tx": f"'tx' if {v} else 'rx'",
            }.get(f.type, v))
        lines = ["def decode(data: Any) -> dict[str, Any]:",
                 "    if data[:4] != CDR_LE:",
                 f"        raise ValueError({self.name + ': not little-endian CDR'!r})"]
        if self.tail is not None:
            count = f"v{k}"
            lines.append(f"    {', '.join(f'v{i}' for i in range(k + 1))}, = unpack_from(data, 4)")
            lines.append(f"    tail = data[{4 + self.fixed.size}:{4 + self.fixed.size} + {count}]")
            lines.append(f"    if len(tail) != {count}:")
            lines.append(f"        raise ValueError({self.name + ': message cut short'!r})")
            value = "bytes(tail[:-1]).decode()" if self.tail.type == "str" else "bytes(tail)"
            items.append(f"{self.tail.name!r}: {value}")
        else:
            lines.append(f"    {', '.join(f'v{i}' for i in range(k))}, = unpack_from(data, 4)")
        if len(", ".join(items)) < 80:
            lines.append("    return {" + ", ".join(items) + "}")
        else:
            lines += ["    return {", *(f"        {item}," for item in items), "    }"]
        return "\n".join(lines) + "\n"

    def decode(self, data: bytes | memoryview) -> dict[str, Any]:
        """A CDR message as the payload dict the JSON encoding gave (None where unknown)."""
        return self.decoder()(data)

    def decoder(self) -> Callable[[bytes | memoryview], dict[str, Any]]:
        """``decode``'s generated function (built once per codec): ``hil.record.signal_cdr``'s for
        the current layouts, else generated from ``decoder_source`` now."""
        key = (self.name, self.fields)
        fn = _DECODERS.get(key)
        if fn is None:
            generated = _generated(self, "DECODERS")
            fn = _DECODERS[key] = generated() if generated is not None else self.decoder_from_source()
        return fn

    def decoder_from_source(self) -> Callable[[bytes | memoryview], dict[str, Any]]:
        """``decoder``'s function made from ``decoder_source`` at run time."""
        scope: dict[str, Any] = {"unpack_from": self.fixed.unpack_from, "CDR_LE": CDR_LE,
                                 "INT32_NULL": INT32_NULL, "Any": Any}
        exec(compile(self.decoder_source(), f"<decoder of {self.name}>", "exec"), scope)  # noqa: S102
        decode: Callable[[bytes | memoryview], dict[str, Any]] = scope["decode"]
        return decode


# Each layout's generated decoder, and its compiled writer source (bound per log by make_writer).
_DECODERS: dict[tuple[str, tuple[Field, ...]], Callable[[bytes | memoryview], dict[str, Any]]] = {}
_WRITER_CODE: dict[tuple[str, tuple[Field, ...]], Any] = {}


def _generated(codec: SignalCodec, table: str) -> Any:
    """``hil.record.signal_cdr``'s writer or decoder factory of ``codec``, when it was generated for
    this very layout; else None."""
    from hil.record import signal_cdr

    entry = getattr(signal_cdr, table).get(codec.name)
    if entry is None or entry[0] != codec.spec:
        return None
    return entry[1]


def _identifier(name: str) -> str:
    """``/raw/gps`` -> ``raw_gps``."""
    return name.strip("/").replace("/", "_")


def _indented(source: str, by: str = "    ") -> list[str]:
    return [by + line if line else line for line in source.splitlines()]


def signal_cdr_source() -> str:
    """The text of ``hil.record.signal_cdr``: each current signal's writer and decoder, as
    ``writer_source`` and ``decoder_source`` give them, in a module the build compiles."""
    out = ['"""The signals\' CDR writers and decoders, generated from ``hil.core.recording.SIGNALS``.',
           "",
           "Written by ``python -m hil.record.codecs`` (``SignalCodec.writer_source`` and",
           "``decoder_source`` in a module of its own, so that ``make install`` compiles them with the",
           "loop); ``tests/test_log_encoding.py`` checks that it is current.  ``hil.record.codecs`` uses a",
           "function here only for the layout it was generated for (``WRITERS``/``DECODERS``: the layout,",
           "the factory).  Do not edit: change ``SIGNALS`` and run the command again.",
           '"""',
           "",
           "from __future__ import annotations",
           "",
           "import struct",
           "from collections.abc import Callable",
           "from typing import Any",
           "",
           "from hil.record.codecs import CDR_LE, INT32_NULL, NAN, to_float32",
           ""]
    writers, decoders = [], []
    for codec in CODECS.values():
        ident = _identifier(codec.name)
        out += ["",
                f"_{ident.upper()}_SPEC = (",
                *(f"    {field!r}," for field in codec.spec),
                ")",
                f"_{ident.upper()}_FRAME = struct.Struct({codec.frame_format!r})",
                f"_{ident.upper()}_FIXED = struct.Struct({codec.fixed.format!r})",
                "",
                "",
                f"def {ident}_writer(log: Any, buf: bytearray, channel: int) -> Callable[..., None]:",
                f"    pack = _{ident.upper()}_FRAME.pack",
                "    extend = buf.extend",
                "",
                *_indented(codec.writer_source()),
                "    return write",
                "",
                "",
                f"def {ident}_decoder() -> Callable[[Any], dict[str, Any]]:",
                f"    unpack_from = _{ident.upper()}_FIXED.unpack_from",
                "",
                *_indented(codec.decoder_source()),
                "    return decode",
                ""]
        writers.append(f"    {codec.name!r}: (_{ident.upper()}_SPEC, {ident}_writer),")
        decoders.append(f"    {codec.name!r}: (_{ident.upper()}_SPEC, {ident}_decoder),")
    out += ["", "WRITERS: dict[str, tuple[tuple[tuple[str, str], ...], Callable[..., Any]]] = {", *writers, "}",
            "DECODERS: dict[str, tuple[tuple[tuple[str, str], ...], Callable[..., Any]]] = {", *decoders, "}"]
    return "\n".join(out) + "\n"


class _NoChunks:
    """The writer's side for ``encode``: no chunks, and a value that does not fit raises."""

    next_chunk_t = math.inf
    queued = 0

    def chunk_boundary(self, t: float) -> None:  # pragma: no cover - next_chunk_t is infinite
        pass

    def unencodable(self, topic: str, exc: Exception) -> None:
        raise ValueError(f"{topic}: {exc}") from exc


CODECS: dict[str, SignalCodec] = {name: SignalCodec.of(name, fields) for name, fields in SIGNALS.items()}


def signal_codec(topic: str) -> SignalCodec | None:
    """The CDR codec of a signal topic (``/estimates/sto`` -> the ``/estimates`` one), or None."""
    return CODECS.get(signal_schema(topic))


_ROS2_TYPES = {ros2: kind for kind, (_, _, ros2, null) in _CDR_TYPES.items() if null is None}
_ROS2_TYPES.update({"string": "str", "uint8[]": "bytes", "int8": "bool?"})
_NULLABLE = {"f64": "f64?", "f32": "f32?", "i32": "i32?"}


def codec_from_schema(topic: str, schema: str) -> SignalCodec:
    """The codec of a signal as a log's own ``ros2msg`` schema lays it out (``SignalCodec.ros2msg``'s
    text: a field a line, ``TYPE NAME  # note``; "when unknown" in the note marks one that may be
    None).  Raises ValueError for a schema this reader cannot lay out."""
    fields: list[Field] = []
    for line in schema.splitlines():
        text, _, note = line.partition("#")
        parts = text.split()
        if not parts:
            continue
        if len(parts) != 2 or parts[0] not in _ROS2_TYPES:
            raise ValueError(f"{topic}: a schema line this reader does not know: {line.strip()!r}")
        kind = _ROS2_TYPES[parts[0]]
        if "when unknown" in note and kind in _NULLABLE:
            kind = _NULLABLE[kind]
        fields.append(Field(parts[1], kind))  # type: ignore[arg-type]
    if not fields or fields[0].name != "t":
        raise ValueError(f"{topic}: a signal's schema starts with its log time t")
    return SignalCodec.of(signal_schema(topic), tuple(fields))


# ---------------------------------------------------------------- JSON: the events, and old logs

def _obj(properties: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "properties": properties}


_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_STR = {"type": "string"}

EVENT_SCHEMAS: dict[str, dict[str, Any]] = {
    "/run": _obj({"command": _STR, "seed": _NUM_OR_NULL, "sea_state": _NUM_OR_NULL, "start_utc": _STR}),
    "/config": {"type": "object"},
    "/mission": _obj({"source": _STR, "text": _STR}),
    "/health": _obj({"t": _NUM}),
    "/events/heading_fit": _obj({"t": _NUM, "heading": _NUM, "n": _NUM, "distance_m": _NUM,
                                 "residual_rms_m": _NUM, "failed_checks": {"type": "array", "items": _STR},
                                 "psi_offset": _NUM_OR_NULL,
                                 "leg_heading_rms_deg": _NUM_OR_NULL, "rough_water": {"type": "boolean"}}),
    "/events/transition": _obj({"t": _NUM, "from": _STR, "to": _STR, "cause": _STR}),
    "/events/failsafe": _obj({"t": _NUM, "condition": _STR, "action": _STR}),
    "/events/operator": _obj({"t": _NUM, "events": {"type": "array", "items": _STR},
                              "args": {"type": "object"}}),  # args: per event (mode: its arguments)
    "/events/refusal": _obj({"t": _NUM, "event": _STR, "reasons": {"type": "array", "items": _STR}}),
    "/events/fault": _obj({"t": _NUM, "error": _STR}),
    "/events/gcs": _obj({"t": _NUM, "link": _NUM, "command": _STR, "result": _STR,
                         "reason": {"type": ["string", "null"]}}),
}


def event_schema(topic: str) -> bytes:
    """The JSON schema of an event topic (an object schema for one not listed)."""
    return json.dumps(EVENT_SCHEMAS.get(topic, {"type": "object"})).encode()


def encode_json(payload: dict[str, Any]) -> bytes:
    return json.dumps(payload, separators=(",", ":"), allow_nan=True).encode()


_BASE64_TOPICS = ("/raw/gps", "/raw/gyro", "/raw/gcs")


def decode_legacy_json(topic: str, data: bytes) -> dict[str, Any]:
    """A message of a log whose signals were JSON, as the CDR payload reads: bytes as bytes (they
    were base64; CAN data was hex)."""
    payload: dict[str, Any] = json.loads(data)
    if topic in _BASE64_TOPICS and isinstance(payload.get("data"), str):
        payload["data"] = base64.b64decode(payload["data"])
    elif topic == "/raw/can" and isinstance(payload.get("data"), str):
        payload["data"] = bytes.fromhex(payload["data"])
    return payload


if __name__ == "__main__":  # python -m hil.record.codecs: write hil/record/signal_cdr.py
    from pathlib import Path

    target = Path(__file__).with_name("signal_cdr.py")
    target.write_text(signal_cdr_source(), encoding="utf-8")
    print(f"wrote {target}")
