"""Replay a field log through the same drivers, observers, supervisor and controllers.

``replay_log`` streams a log written by ``hil.record.field_log`` (any ``hil sim`` or
``hil run``) and re-runs the core tick by tick on the recorded tick times and
periods: the recorded raw traffic (NMEA bytes, MAVLink bytes, received CAN
frames) goes into replay transports (``drivers.log_transports``) that hand each
driver exactly what it was handed at that tick, and the operator's recorded
actions are posted before the tick that consumed them.  Nothing is sent to
hardware: the servo driver's frames go to the replay bus, and into the replay's
own log when it writes one (``out_log``), where the recorded inputs are copied
as read (``_copy_inputs``).

With the recorded config the replay reproduces the recorded estimates,
commands and chart transitions exactly, and ``divergence`` says so: for each
recorded signal the largest absolute difference over the run (0.0 when exact;
transitions count the mismatches).  With another config (``config``: other
observer or controller gains) the same data shows what those would have done,
and ``divergence`` measures how far it went from the run.

The log is read once, in order, holding only the tick being replayed, so memory
stays flat however long the log is.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from drivers.encoder_zero import LOG_TOPIC as KEPT_ZERO_TOPIC, RecordedZero
from drivers.log_transports import FrameWrite, ReplayByteSource, ReplayCanBus, frame_from_dict, write_frame
from hil.core.config import Config, upgrade_config
from hil.core.configuration import ConfigError, build
from hil.sim.config import SimConfig
from hil.record.codecs import FRAME, signal_codec, to_float32
from hil.record.field_log import LogWriter
from hil.record.log_reader import Frame, LogChannel, LogIntegrity, TopicSelection, read_batches, read_log
from hil.record.log_stream import stream_batches
from hil.core.ports import build_core
from hil.core.runtime import Core, build_geofence
from supervisor.mission import MissionError, parse_plan

HEADER_TOPICS = ("/run", "/config", "/mission")
# What a replay reads of a log (``_ticks``): the ticks, the raw traffic, the operator's actions, the
# transitions and the derived signals it compares; with a log of its own, the truth it copies too.
# The other topics (the drivers' decoded samples, health) are skipped undecoded.
REPLAY_TOPICS = TopicSelection(frozenset({"/tick", "/raw/gps", "/raw/gyro", "/raw/can", "/events/operator",
                                          "/events/transition", "/control"}), ("/estimates/",))
REPLAY_TOPICS_LOGGED = TopicSelection(REPLAY_TOPICS.names | {"/truth"}, REPLAY_TOPICS.prefixes)


class ReplayError(ValueError):
    """The log cannot be replayed (no config or mission in it, a damaged header): one line."""


@dataclass
class Divergence:
    """Largest absolute difference per signal between the replay and the recording."""

    max_abs: dict[str, float] = field(default_factory=dict)
    transition_mismatches: int = 0
    ticks_compared: int = 0

    def add(self, name: str, recorded: Any, replayed: Any) -> None:
        if recorded == replayed:  # (the common case: equal infinities too)
            if name not in self.max_abs:
                self.max_abs[name] = 0.0
            return
        if recorded is None or replayed is None or isinstance(recorded, str) or isinstance(replayed, str):
            d = math.inf  # (equal ones returned above)
        else:
            d = abs(float(recorded) - float(replayed))
            if math.isnan(d):
                d = 0.0 if (math.isnan(float(recorded)) and math.isnan(float(replayed))) else math.inf
        if d > self.max_abs.get(name, 0.0) or name not in self.max_abs:
            self.max_abs[name] = max(d, self.max_abs.get(name, 0.0))

    @property
    def exact(self) -> bool:
        return self.transition_mismatches == 0 and all(v == 0.0 for v in self.max_abs.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "exact": self.exact,
            "ticks_compared": self.ticks_compared,
            "transition_mismatches": self.transition_mismatches,
            "max_abs": {k: (None if math.isinf(v) else v) for k, v in sorted(self.max_abs.items())},
        }


def _compare_value(div: Divergence, key: str, recorded: Any, replayed: Any, single: bool) -> None:
    """One value: equal as it is, or (a float32 field) once rounded to float32, else a divergence."""
    if recorded == replayed or (single and recorded == to_float32(replayed)):
        div.max_abs.setdefault(key, 0.0)
    else:
        div.add(key, recorded, to_float32(replayed) if single else replayed)


def _compared(topic: str) -> bool:
    """The derived signals a replay compares: the estimates and the commands."""
    return topic == "/control" or topic.startswith("/estimates/")


def _key_prefix(topic: str) -> str:
    """``/control`` -> ``control``, ``/estimates/smo`` -> ``estimates.smo``: the start of ``Divergence``'s keys."""
    return topic.strip("/").replace("/", ".")


def _ignore(t: float, *values: Any) -> None:
    pass


class _Packing:
    """The log side a codec's writer packs into (``SignalCodec.make_writer``): no chunks; a value
    that does not fit its field leaves the buffer empty (compared field by field instead)."""

    next_chunk_t = math.inf
    queued = 0

    def chunk_boundary(self, t: float) -> None:  # pragma: no cover - next_chunk_t is infinite
        pass

    def unencodable(self, topic: str, exc: Exception) -> None:
        pass


class _SignalComparison:
    """One compared signal: the replayed values packed as the recorder packs them and compared, as
    bytes, with the recorded message of the tick; field by field (``_compare_value``) when the
    bytes differ or the log holds the signal in another layout (JSON, an older CDR layout).  With
    a log of the replay's own, the packed message is what goes into it."""

    def __init__(self, topic: str, recorder: ReplayRecorder) -> None:
        codec = signal_codec(topic)
        assert codec is not None
        self.topic = topic
        self.codec = codec
        self.recorder = recorder
        self.buf = bytearray()
        self.pack = codec.make_writer(_Packing(), self.buf, 0)
        prefix = _key_prefix(topic)
        # Each field after t and its divergence keys: a vector's by index ("positions" -> "position[0]").
        self.keys: list[tuple[str, tuple[str, ...] | str]] = [
            (f.name, tuple(f"{prefix}.{f.name.removesuffix('s')}[{i}]" for i in range(3))
             if f.type in ("vec3", "vec3f") else f"{prefix}.{f.name}") for f in codec.fields[1:]]
        self.all_keys = [k for _, key in self.keys for k in ((key,) if isinstance(key, str) else key)]
        self.seen = False
        self.out_log = recorder.out_log
        self.forward = recorder.out_log.writer(topic) if recorder.out_log is not None else _ignore

    def compare(self, t: float, *values: Any) -> None:
        recorded = self.recorder.recorded.pop(self.topic, None)
        out_log = self.out_log
        if recorded is None and out_log is None:  # the log has none this tick: nothing to compare
            return
        buf = self.buf
        buf.clear()
        self.pack(t, *values)
        message = buf[FRAME.size:]
        if out_log is not None:
            if buf:
                out_log.put_encoded(self.topic, round(t * 1e9), message)
            else:  # a value that does not fit its field: the log's own writer counts it
                self.forward(t, *values)
        if recorded is None:
            return
        channel, data = recorded
        if channel.codec is self.codec and message == data:
            if not self.seen:
                self.seen = True
                for key in self.all_keys:
                    self.recorder.divergence.max_abs.setdefault(key, 0.0)
            return
        self._compare_fields(channel, data, values)

    def _compare_fields(self, channel: LogChannel, data: bytes, values: tuple[Any, ...]) -> None:
        div, recorded = self.recorder.divergence, channel.decode(data)
        single = channel.codec.float32_fields if channel.codec is not None else frozenset()
        for (name, key), value in zip(self.keys, values):
            if name not in recorded:  # a field the log's layout does not have
                continue
            rec = recorded[name]
            if isinstance(key, str):
                _compare_value(div, key, rec, value, name in single)
            else:
                for k, a, b in zip(key, rec, value):
                    _compare_value(div, k, a, b, name in single)


class ReplayRecorder:
    """The core's recorder in a replay (``hil.core.recording.Recorder``): the estimates and commands
    the core records are compared with the log's of the same tick (``recorded``, set per tick) into
    ``divergence``; everything goes on to the replay's own log when it writes one (``out_log``)."""

    def __init__(self, divergence: Divergence, out_log: LogWriter | None = None) -> None:
        self.divergence = divergence
        self.out_log = out_log
        self.error: str | None = None
        self.recorded: dict[str, tuple[LogChannel, bytes]] = {}

    def writer(self, topic: str) -> Callable[..., None]:
        if _compared(topic):
            return _SignalComparison(topic, self).compare
        return self.out_log.writer(topic) if self.out_log is not None else _ignore

    def put(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        if self.out_log is not None:
            self.out_log.put(topic, t, payload)

    def end_tick(self) -> None:
        """A signal the log holds for this tick and the replay did not record diverges."""
        for topic in self.recorded:
            self.divergence.add(_key_prefix(topic), 0.0, math.inf)
        self.recorded = {}
        if self.out_log is not None:
            self.error = self.out_log.error


class _Tick:
    """One recorded tick: its time and period, the raw traffic and operator actions it consumed,
    what the loop and the fault injection gave it, and what it recorded (a plain class: mypyc
    compiles its ``__init__``, a dataclass's stays interpreted)."""

    def __init__(self, t: float, period: float, late_s: float, operator_age_s: float | None,
                 geofence_breach: bool) -> None:
        self.t = t
        self.period = period
        self.late_s = late_s
        self.operator_age_s = operator_age_s
        self.geofence_breach = geofence_breach
        self.gps: list[bytes] = []
        self.gyro: list[bytes] = []
        self.can_rx: list[dict[str, Any]] = []
        self.operator: list[str] = []
        self.operator_args: dict[str, dict[str, Any]] = {}
        self.operator_origins: dict[str, str] = {}
        self.recorded: dict[str, tuple[LogChannel, bytes]] = {}  # derived signals, undecoded
        self.transitions: list[dict[str, Any]] = []
        self.inputs: list[Frame] = []  # the raw traffic received, and the truth: copied into the replay's log


_TICK: Final = 0
_GPS: Final = 1
_GYRO: Final = 2
_CAN: Final = 3
_OPERATOR: Final = 4
_TRANSITION: Final = 5
_DERIVED: Final = 6
_TRUTH: Final = 7
_OTHER: Final = 8


def _kind(topic: str) -> int:
    if topic.startswith("/estimates/") or topic == "/control":
        return _DERIVED
    return {"/tick": _TICK, "/raw/gps": _GPS, "/raw/gyro": _GYRO, "/raw/can": _CAN, "/events/operator": _OPERATOR,
            "/events/transition": _TRANSITION, "/truth": _TRUTH}.get(topic, _OTHER)


def _bytes_start(channel: LogChannel) -> int:
    """Where the bytes field closing a CDR message starts (``/raw/gps``' data, after its count), so
    a replay takes it without decoding the message; -1 when the channel's messages are JSON."""
    codec = channel.codec
    if codec is None or codec.tail is None or codec.tail.type != "bytes":
        return -1
    return 4 + codec.fixed.size


def _direction_at(channel: LogChannel) -> int:
    """Where a CDR ``/raw/can`` message's direction byte is (nonzero: sent), so that a replay drops
    the frames the boat sent without decoding them; -1 when its messages are JSON."""
    codec = channel.codec
    if codec is None or not any(f.name == "direction" and f.type == "rx|tx" for f in codec.fields):
        return -1
    return codec.offsets["direction"]


def _raw_bytes(channel: LogChannel, data: bytes, start: int) -> bytes:
    if start < 0:
        raw: bytes = channel.decode(data)["data"]
        return raw
    n = int.from_bytes(data[start - 4:start], "little")
    if len(data) < start + n:
        raise ValueError(f"{channel.topic}: message cut short")
    return data[start:start + n]


def _ticks(batches: Iterable[list[Frame]], keep_inputs: bool = False) -> Iterator[_Tick]:
    """Group the stream by tick: a tick is its /tick message and everything recorded until the next.
    The derived signals stay undecoded (``ReplayRecorder`` compares them as the log holds them);
    ``keep_inputs``: the tick's raw traffic received and its truth kept as read (``_Tick.inputs``)."""
    tick: _Tick | None = None
    # channel id -> kind, where its bytes start, where its direction is (/raw/can)
    kinds: dict[int, tuple[int, int, int]] = {}
    for batch in batches:
        for channel, log_time, data in batch:
            known = kinds.get(channel.id)
            if known is None:
                kind = _kind(channel.topic)
                known = kinds[channel.id] = (kind, _bytes_start(channel), _direction_at(channel) if kind == _CAN else -1)
            kind = known[0]
            if kind == _TICK:
                if tick is not None:
                    yield tick
                p = channel.decode(data)
                tick = _Tick(float(p["t"]), float(p["period"]), float(p.get("late_s", 0.0)), p.get("operator_age_s"),
                             bool(p.get("geofence_breach", False)))
            elif tick is None:
                continue
            elif kind == _DERIVED:
                tick.recorded[channel.topic] = (channel, data)
            elif kind == _CAN:
                at = known[2]
                if 0 <= at < len(data) and data[at]:
                    continue  # a frame the boat sent: the replay's servo driver sends its own
                p = channel.decode(data)
                if p["direction"] == "rx":
                    tick.can_rx.append(p)
                    if keep_inputs:
                        tick.inputs.append((channel, log_time, data))
            elif kind == _GPS:
                tick.gps.append(_raw_bytes(channel, data, known[1]))
                if keep_inputs:
                    tick.inputs.append((channel, log_time, data))
            elif kind == _GYRO:
                tick.gyro.append(_raw_bytes(channel, data, known[1]))
                if keep_inputs:
                    tick.inputs.append((channel, log_time, data))
            elif kind == _OPERATOR:
                p = channel.decode(data)
                tick.operator.extend(p["events"])
                tick.operator_args.update(p.get("args") or {})
                tick.operator_origins.update(p.get("origins") or {})
            elif kind == _TRANSITION:
                tick.transitions.append(channel.decode(data))
            elif kind == _TRUTH and keep_inputs:
                tick.inputs.append((channel, log_time, data))
    if tick is not None:
        yield tick


def read_header(path: Path) -> dict[str, dict[str, Any]]:
    """The /run, /config and /mission messages (recorded first); ``ReplayError`` when the log ends
    or is damaged before its first chunk holds them (a run of this stack cut short at its start)."""
    header: dict[str, dict[str, Any]] = {}
    integrity = LogIntegrity()
    for m in read_log(path, integrity=integrity):
        if m.topic in HEADER_TOPICS or m.topic == KEPT_ZERO_TOPIC:  # (the kept zero: before /run, if any)
            header[m.topic] = m.payload
        if all(topic in header for topic in HEADER_TOPICS) or m.topic == "/tick":
            break
    else:
        if "/config" not in header and (integrity.ended is not None or integrity.damaged_chunks):
            why = "damaged" if integrity.damaged_chunks else "cut short"
            raise ReplayError(f"{path}: the log is {why} before the end of its first chunk, which holds the "
                              "run's header: nothing to replay")
    return header


def recorded_config(path: Path, header: dict[str, dict[str, Any]]) -> Config:
    if "/config" not in header:
        raise ReplayError(f"{path}: the log holds no /config (not a run of this stack?)")
    try:
        return build(SimConfig, upgrade_config(header["/config"]), f"{path}:/config")
    except ConfigError as exc:
        raise ReplayError(f"{path}: its recorded config no longer loads ({exc})") from None


def replay_log(
    path: Path | str,
    *,
    config: Config | None = None,
    speed: float | None = None,
    out_log: LogWriter | None = None,
    on_tick: Callable[[Core, float], None] | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Replay ``path``; ``config`` replaces the recorded one; ``speed`` paces it (x real time);
    ``progress`` draws a progress bar on stderr (``hil.record.log_stream``; only on a terminal)."""
    p = Path(path)
    header = read_header(p)
    imported = (header.get("/run") or {}).get("import_of")
    if imported:
        raise ReplayError(f"{p}: a log of an import (of {imported}): replay the recording it was made from "
                          "instead (hil report and hil export read this log)")
    recorded = recorded_config(p, header)
    cfg = config or recorded
    mission_doc = header.get("/mission") or {}
    if not mission_doc.get("text"):
        raise ReplayError(f"{p}: the log holds no mission text")
    try:
        mission = parse_plan(mission_doc["text"], f"{p}:/mission ({mission_doc.get('source', '?')})")
    except MissionError as exc:
        raise ReplayError(str(exc)) from None
    projection = mission.projection()
    path_local = mission.to_local(projection)
    gps_src, gyro_src, bus = ReplayByteSource(), ReplayByteSource(), ReplayCanBus()
    kept_zero = header.get(KEPT_ZERO_TOPIC)  # the encoders' zero the boat's core read (drivers.encoder_zero)
    try:
        recorded_zero = RecordedZero.from_dict(kept_zero) if kept_zero is not None else None
    except ValueError as exc:
        raise ReplayError(f"{p}: its {KEPT_ZERO_TOPIC} does not load ({exc})") from None
    # No taps on the transports: the replay's own log takes the raw traffic received as the log
    # holds it (``_copy_inputs``), and the servo's frames from the replay bus after each tick.
    core = build_core(cfg, path_local, projection, gps_src, gyro_src, bus,  # type: ignore[arg-type]
                      geofence=build_geofence(cfg, mission, projection), recorded_zero=recorded_zero)
    divergence = Divergence()
    recorder = ReplayRecorder(divergence, out_log)
    core.log = recorder
    write_can = out_log.writer("/raw/can") if out_log is not None else None
    if out_log is not None:
        if kept_zero is not None:
            out_log.put(KEPT_ZERO_TOPIC, 0.0, kept_zero)
        run = dict(header.get("/run") or {})
        out_log.put("/run", 0.0, {**run, "command": f"hil replay {p}", "replay_of": str(p)})
        out_log.put("/config", 0.0, dataclasses.asdict(cfg))
        out_log.put("/mission", 0.0, mission_doc)

    n_ticks = 0
    t_first = t_last = last_period = 0.0
    integrity = LogIntegrity()
    wall0 = time.perf_counter()
    recorded_transitions = 0
    try:
        topics = REPLAY_TOPICS if out_log is None else REPLAY_TOPICS_LOGGED
        batches = (stream_batches(p, topics, label="hil replay", integrity=integrity, stop_at_damage=True)
                   if progress else read_batches(p, topics, integrity=integrity, stop_at_damage=True))
        inputs_as_read: dict[int, bool] = {}
        for tick in _ticks(batches, keep_inputs=out_log is not None):
            t = tick.t
            if n_ticks == 0:
                t_first = t
            for chunk in tick.gps:
                gps_src.push(t, chunk)
            for chunk in tick.gyro:
                gyro_src.push(t, chunk)
            for frame in tick.can_rx:
                bus.push(t, frame_from_dict(frame))
            bus.set_time(t)
            for event in tick.operator:
                core.post_event(event, tick.operator_args.get(event), tick.operator_origins.get(event))
            core.replay_tick_inputs(t, tick.late_s, tick.operator_age_s, tick.geofence_breach)
            before = len(core.transitions)
            recorder.recorded = tick.recorded
            try:  # as hil.core.loop.Loop runs a cycle: an exception makes the actuators safe and is recorded
                core.read(t, tick.period)
                core.update(t, tick.period)
                core.write(t, tick.period)
            except Exception as exc:  # noqa: BLE001
                core.fault(t, exc)
            if out_log is not None:  # after the tick's /tick, which starts the tick in the log
                _copy_inputs(out_log, tick.inputs, inputs_as_read)
            _record_sent(bus, write_can, t)
            recorder.end_tick()
            _compare_transitions(divergence, core.transitions[before:], tick.transitions)
            recorded_transitions += len(tick.transitions)
            if on_tick is not None:
                on_tick(core, t)
            n_ticks += 1
            t_last, last_period = t, tick.period
            if speed is not None and speed > 0:
                ahead = (t_last - t_first) / speed - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
    finally:
        core.close()  # (the servo's safe commands)
        _record_sent(bus, write_can, core.ports.tick.now)
    wall = time.perf_counter() - wall0
    span = t_last - t_first + last_period if n_ticks else 0.0  # the run's time: its last tick lasts a period too
    divergence.ticks_compared = n_ticks
    sup = core.supervisor
    return {
        "log": str(p),
        "config": "recorded" if config is None else "replaced",
        "ticks": n_ticks,
        "replayed_time_s": round(span, 6),
        "wall_time_s": round(wall, 3),
        "replay_speed_x": round(span / wall, 2) if wall > 0 else None,
        "final_state": sup.chart.active,
        "mission_complete": sup.mission_complete and sup.chart.active == "Done",
        "events": core.transitions,
        "recorded_transitions": recorded_transitions,
        "failsafes": core.failsafe_events,
        "faults": core.faults[:100],
        "divergence": divergence.as_dict(),
        "integrity": integrity.as_dict(),
        "integrity_note": integrity.describe(),
        "health": core.health_snapshot(core.state.t),
    }


def _record_sent(bus: ReplayCanBus, write: FrameWrite | None, t: float) -> None:
    """The frames the servo driver sent (never driven), into the replay's log when it has one."""
    sent = bus.take_sent()
    if write is not None:
        for msg in sent:
            write_frame(write, t, "tx", msg)


def _copy_inputs(out_log: LogWriter, inputs: list[Frame], as_read: dict[int, bool]) -> None:
    """The recorded messages into the replay's log: as read where the log's layout is the current
    one, else decoded and packed again (JSON, an older CDR layout).  ``as_read``: that answer by
    channel id, filled as channels come."""
    for channel, log_time, data in inputs:
        same = as_read.get(channel.id)
        if same is None:
            same = as_read[channel.id] = channel.codec is not None and channel.codec is signal_codec(channel.topic)
        if same:
            out_log.put_encoded(channel.topic, log_time, data)
        else:
            out_log.put(channel.topic, log_time * 1e-9, channel.decode(data))


def _compare_transitions(div: Divergence, replayed: list[dict[str, Any]], recorded: list[dict[str, Any]]) -> None:
    """This tick's chart transitions against the recorded ones: each one that differs is a mismatch."""
    rec_tr = [(r["from"], r["to"], r["cause"]) for r in recorded]
    rep_tr = [(r["from"], r["to"], r["cause"]) for r in replayed]
    if rec_tr != rep_tr:
        div.transition_mismatches += max(len(rec_tr), len(rep_tr))
