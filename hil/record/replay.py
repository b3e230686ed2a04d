"""Replay a field log through the same drivers, observers, supervisor and controllers.

``replay_log`` streams a log written by ``hil.record.field_log`` (any ``hil sim`` or
``hil run``) and re-runs the core tick by tick on the recorded tick times and
periods: the recorded raw traffic (NMEA bytes, MAVLink bytes, received CAN
frames) goes into replay transports (``drivers.log_transports``) that hand each
driver exactly what it was handed at that tick, and the operator's recorded
actions are posted before the tick that consumed them.  Nothing is sent to
hardware: the servo driver's frames go to the replay bus and are kept only to
be compared.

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
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.log_transports import ReplayByteSource, ReplayCanBus, frame_from_dict
from hil.core.config import Config, upgrade_config
from hil.core.configuration import ConfigError, build
from hil.sim.config import SimConfig
from hil.record.codecs import SignalCodec, to_float32
from hil.record.field_log import LogMessage, LogWriter, TopicSelection, read_log
from hil.record.log_stream import stream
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
        if recorded is None or replayed is None:
            d = 0.0 if recorded is None and replayed is None else math.inf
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


CONTROL_SIGNALS = ("throttle_volts", "steering_volts", "psi_d", "speed", "speed_d", "throttle_setpoint_deg",
                   "steering_setpoint_deg", "cross_track_m")
_CONTROL_KEYS = tuple((name, f"control.{name}") for name in CONTROL_SIGNALS)
_ESTIMATE_KEYS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {}  # observer -> position, rate keys


def _estimate_keys(observer: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    keys = _ESTIMATE_KEYS.get(observer)
    if keys is None:
        keys = _ESTIMATE_KEYS[observer] = (tuple(f"estimates.{observer}.position[{i}]" for i in range(3)),
                                           tuple(f"estimates.{observer}.rate[{i}]" for i in range(3)))
    return keys


@dataclass
class _Tick:
    t: float
    period: float
    gps: list[bytes] = field(default_factory=list)
    gyro: list[bytes] = field(default_factory=list)
    can_rx: list[dict[str, Any]] = field(default_factory=list)
    operator: list[str] = field(default_factory=list)
    operator_args: dict[str, dict[str, Any]] = field(default_factory=dict)
    operator_origins: dict[str, str] = field(default_factory=dict)
    late_s: float = 0.0
    operator_age_s: float | None = None
    geofence_breach: bool = False
    recorded: dict[str, dict[str, Any]] = field(default_factory=dict)  # derived signals of this tick
    transitions: list[dict[str, Any]] = field(default_factory=list)
    passthrough: list[LogMessage] = field(default_factory=list)  # truth: copied into the replay's log


def _ticks(messages: Iterator[LogMessage]) -> Iterator[_Tick]:
    """Group the stream by tick: a tick is its /tick message and everything recorded until the next."""
    tick: _Tick | None = None
    for m in messages:
        topic, p = m.topic, m.payload
        if topic == "/tick":
            if tick is not None:
                yield tick
            tick = _Tick(float(p["t"]), float(p["period"]), late_s=float(p.get("late_s", 0.0)),
                         operator_age_s=p.get("operator_age_s"), geofence_breach=bool(p.get("geofence_breach", False)))
            continue
        if tick is None:
            continue
        if topic == "/raw/gps":
            tick.gps.append(p["data"])
        elif topic == "/raw/gyro":
            tick.gyro.append(p["data"])
        elif topic == "/raw/can":
            if p["direction"] == "rx":
                tick.can_rx.append(p)
        elif topic == "/events/operator":
            tick.operator.extend(p["events"])
            tick.operator_args.update(p.get("args") or {})
            tick.operator_origins.update(p.get("origins") or {})
        elif topic == "/events/transition":
            tick.transitions.append(p)
        elif topic.startswith("/estimates/") or topic == "/control":
            tick.recorded[topic] = p
        elif topic == "/truth":
            tick.passthrough.append(m)
    if tick is not None:
        yield tick


def read_header(path: Path) -> dict[str, dict[str, Any]]:
    """The /run, /config and /mission messages (recorded first)."""
    header: dict[str, dict[str, Any]] = {}
    for m in read_log(path):
        if m.topic in HEADER_TOPICS:
            header[m.topic] = m.payload
        if len(header) == len(HEADER_TOPICS) or m.topic == "/tick":
            break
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
    core = build_core(cfg, path_local, projection, gps_src, gyro_src, bus, log=out_log,  # type: ignore[arg-type]
                      geofence=build_geofence(cfg, mission, projection))
    if out_log is not None:
        run = dict(header.get("/run") or {})
        out_log.put("/run", 0.0, {**run, "command": f"hil replay {p}", "replay_of": str(p)})
        out_log.put("/config", 0.0, dataclasses.asdict(cfg))
        out_log.put("/mission", 0.0, mission_doc)

    divergence = Divergence()
    n_ticks = 0
    t_first = t_last = 0.0
    wall0 = time.perf_counter()
    recorded_transitions = 0
    try:
        codecs: dict[str, SignalCodec] = {}  # filled as the log's channels are read
        topics = REPLAY_TOPICS if out_log is None else REPLAY_TOPICS_LOGGED
        messages = (stream(p, topics, label="hil replay", codecs=codecs) if progress
                    else read_log(p, topics, codecs=codecs))
        for tick in _ticks(messages):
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
            try:  # as hil.core.loop.Loop runs a cycle: an exception makes the actuators safe and is recorded
                core.read(t, tick.period)
                core.update(t, tick.period)
                core.write(t, tick.period)
            except Exception as exc:  # noqa: BLE001
                core.fault(t, exc)
            bus.take_sent()  # never driven
            _compare(divergence, core, tick, before, codecs)
            recorded_transitions += len(tick.transitions)
            if out_log is not None:
                for m in tick.passthrough:
                    out_log.put(m.topic, m.log_time_ns * 1e-9, m.payload)
            if on_tick is not None:
                on_tick(core, t)
            n_ticks += 1
            t_last = t
            if speed is not None and speed > 0:
                ahead = (t_last - t_first) / speed - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
    finally:
        core.close()
    wall = time.perf_counter() - wall0
    span = t_last - t_first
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
        "health": core.health_snapshot(core.state.t),
    }


def _compare(
    div: Divergence, core: Core, tick: _Tick, transitions_before: int, codecs: dict[str, SignalCodec]
) -> None:
    """This tick's replayed estimates, commands and transitions against the recorded ones, at the
    precision the log holds them (a float32 field: the replayed value rounded to float32)."""
    st = core.state
    for topic, rec in tick.recorded.items():
        codec = codecs.get(topic)
        single = codec.float32_fields if codec is not None else frozenset()
        if topic == "/control":
            out = st.output
            if out is None:
                continue
            cmd, g = out.command, out.guidance
            replayed = (cmd.throttle_volts, cmd.steering_volts, out.psi_d, out.speed, out.speed_d,
                        out.throttle_setpoint_deg, out.steering_setpoint_deg, g.cross_track_m if g else None)
            for (name, key), value in zip(_CONTROL_KEYS, replayed):  # CONTROL_SIGNALS' order
                _compare_value(div, key, rec.get(name), value, name in single)
            if rec.get("state") != out.state:
                div.add("control.state", 0.0, math.inf)
        else:
            name = topic.removeprefix("/estimates/")
            est = st.estimates.get(name)
            if est is None:
                div.add(f"estimates.{name}", 0.0, math.inf)
                continue
            position_keys, rate_keys = _estimate_keys(name)
            positions_single, rates_single = "positions" in single, "rates" in single
            for key, a, b in zip(position_keys, rec["positions"], est.positions):
                _compare_value(div, key, a, b, positions_single)
            for key, a, b in zip(rate_keys, rec["rates"], est.rates):
                _compare_value(div, key, a, b, rates_single)
    new = core.transitions[transitions_before:]
    rec_tr = [(r["from"], r["to"], r["cause"]) for r in tick.transitions]
    rep_tr = [(r["from"], r["to"], r["cause"]) for r in new]
    if rec_tr != rep_tr:
        div.transition_mismatches += max(len(rec_tr), len(rep_tr))
