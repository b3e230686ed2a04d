"""The core's port to the recorder: what a run's signals and events are recorded into.

The core, the estimation and the drivers' taps write into a ``Recorder``; they never import the
recorder's implementation (``hil.record.field_log.LogWriter`` is one, writing MCAP field logs).
A recorder never blocks and never raises into the loop: trouble (a full disk) shows in its
``error``, which the core reports once.

Two kinds of topic:

* the **signals**, recorded every tick or every sample (``SIGNALS``): each has a fixed list of
  typed fields, the first always ``t`` (the message's log time, s).  The loop records one with a
  writer taken once, ``write = log.writer("/control")``, called with the field values in order
  (``write(t, v1, v2, ...)``): no dict is built per message, and the recorder can pack the values
  straight into a binary message;
* the **events** and the run's header (anything else, rare): a dict, ``log.put(topic, t, payload)``.

``record_run_header`` writes the three topics a replay needs first: what the run was (``/run``),
its full config (``/config``) and its mission's text (``/mission``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

if TYPE_CHECKING:
    from supervisor.mission import Mission

# A field's type.  "?" marks a value that may be None (no fix yet, no guidance in this state).
FieldType = Literal["f64", "f64?", "f32", "f32?", "i32", "i32?", "u32", "bool", "bool?", "vec3", "vec3f", "str",
                    "bytes", "rx|tx"]


@dataclass(frozen=True, slots=True)
class Field:
    name: str
    type: FieldType
    doc: str = ""


def _fields(*spec: tuple[str, FieldType] | tuple[str, FieldType, str]) -> tuple[Field, ...]:
    return (Field("t", "f64", "log time of the tick, s"), *(Field(*s) for s in spec))


# The signals and their fields, in the order a writer takes them (after t).  A field of type
# "str" or "bytes" comes last (at most one per topic).  The derived signals (estimates, commands,
# truth, the gyro's rate and bias) are float32, 7 significant digits; positions (UTM metres, where
# float32 would step by 0.5 m) and what a replay needs to re-run the tick (times, the period, the
# raw traffic) are float64.
SIGNALS: dict[str, tuple[Field, ...]] = {
    # The loop: the tick's period, its lateness (the loop's plus an injected overrun), the operator
    # link's age (None when no UI is attached), an injected geofence breach.  Replayed.
    "/tick": _fields(("period", "f64"), ("late_s", "f64"), ("operator_age_s", "f64?"),
                     ("geofence_breach", "bool")),
    # Raw traffic, at the tick that read it (drivers.log_transports' taps).
    "/raw/gps": _fields(("data", "bytes", "the bytes the GPS port returned")),
    "/raw/gyro": _fields(("data", "bytes", "the bytes the gyro port returned")),
    "/raw/can": _fields(("timestamp", "f64", "the frame's own timestamp, s"), ("id", "u32"),
                        ("direction", "rx|tx"), ("extended", "bool"), ("remote", "bool"), ("error", "bool"),
                        ("dlc", "u32"), ("data", "bytes")),
    "/raw/gcs": _fields(("link", "u32"), ("direction", "rx|tx"), ("data", "bytes", "MAVLink bytes")),
    # Decoded measurements.
    "/gps/fix": _fields(("x", "f64"), ("y", "f64"),
                        ("lat", "f64"), ("lon", "f64"), ("quality", "i32"), ("satellites", "i32?"),
                        ("hdop", "f64?")),
    "/gps/velocity": _fields(("speed_mps", "f64"), ("course_compass_deg", "f64?")),
    "/gps/heading": _fields(("heading_compass_deg", "f64"),),
    "/gyro": _fields(("yaw_rate", "f32", "the tick's last sample, rad/s"), ("bias", "f32", "rad/s"),
                     ("samples", "u32", "samples this tick")),
    # Derived.  /estimates/<observer>: [X, Y, psi] and their rates.
    "/estimates": _fields(("positions", "vec3"), ("rates", "vec3f")),
    "/control": _fields(
        ("throttle_volts", "f32"), ("steering_volts", "f32"), ("throttle_deg", "f32?"), ("steering_deg", "f32?"),
        ("throttle_setpoint_deg", "f32?"), ("steering_setpoint_deg", "f32?"), ("psi_d", "f32?"), ("speed", "f32?"),
        ("speed_d", "f32?"), ("los_psi_d", "f32?"), ("cross_track_m", "f32?"), ("along_track_m", "f32?"),
        ("segment", "i32?"), ("guidance_complete", "bool?"),
        ("crab", "f32?", "rad, > 0 heading right of the path: into the drift estimate"),
        ("drift_east_mps", "f32?", "the guidance's drift estimate over ground"), ("drift_north_mps", "f32?"),
        ("psi_rel", "f32"), ("psi_known", "bool"),
        # The tick the initial heading is applied: the estimates recorded this tick predate it.
        ("initial_heading_applied", "bool"), ("state", "str", "the chart's active state"),
    ),
    # The simulator's truth, when there is one.
    "/truth": _fields(("x", "f64"), ("y", "f64"), ("psi", "f32"), ("vx", "f32"), ("vy", "f32"), ("r", "f32"),
                      ("throttle_deg", "f32"), ("steering_deg", "f32")),
}


def signal_schema(topic: str) -> str:
    """The signal a topic is an instance of (``/estimates/smo`` -> ``/estimates``), or the topic."""
    return "/estimates" if topic.startswith("/estimates/") else topic


def signal_fields(topic: str) -> tuple[Field, ...] | None:
    """The fields of a signal topic, or None for an event topic."""
    return SIGNALS.get(signal_schema(topic))


Write = Callable[..., None]


class Recorder(Protocol):
    """Takes a run's messages; never blocks the loop."""

    error: str | None

    def writer(self, topic: str) -> Write:
        """The writer of signal ``topic``: ``write(t, *values)``, the values in ``SIGNALS`` order."""
        ...

    def put(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        """One message of ``topic`` at loop time ``t`` (an event; a signal given as a dict also works)."""
        ...


class DictRecorder:
    """A recorder that takes every message as a dict: ``writer`` zips the values with the field
    names and calls ``put``.  For recorders kept in memory (tests, benchmarks)."""

    error: str | None = None

    def put(self, topic: str, t: float, payload: dict[str, Any]) -> None:
        raise NotImplementedError

    def writer(self, topic: str) -> Write:
        fields = signal_fields(topic)
        if fields is None:
            raise KeyError(f"{topic} is not a signal topic")
        names = [f.name for f in fields]

        def write(t: float, *values: Any) -> None:
            self.put(topic, t, dict(zip(names, (t, *values), strict=True)))

        return write


@dataclass
class LogStatus:
    """What a recorder did, when it closed."""

    path: str | None
    ok: bool
    error: str | None
    messages_written: int
    messages_lost: int
    bytes_written: int


class RunLog(Recorder, Protocol):
    """A run's recorder, which the run closes at its end."""

    def close(self) -> LogStatus:
        """Write what is queued and finish the log."""
        ...


def log_failed_text(error: str) -> str:
    """What the operator is told, once, when the field log fails mid-run (every route says the same)."""
    return f"FIELD LOG FAILED: {error}; the run goes on, NOT RECORDED from here"


def wall_clock_utc() -> str:
    """Now, as ``/run``'s ``start_utc`` of a run on the wall clock."""
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def record_run_header(
    log: Recorder, cfg: Any, mission: Mission, *, command: str, seed: int | None, sea_state: int | None,
    start_utc: str,
) -> None:
    """What the run was: the command, seed and sea state, when it started (ISO 8601 UTC: the wall
    clock's on the boat, the simulated clock's in a lockstep run, so that two runs of one seed
    write the same bytes), the full config, and the mission's text."""
    log.put("/run", 0.0, {"command": command, "seed": seed, "sea_state": sea_state, "start_utc": start_utc})
    log.put("/config", 0.0, dataclasses.asdict(cfg))
    try:
        text = Path(mission.source).read_text(encoding="utf-8-sig")
    except OSError:
        text = ""
    log.put("/mission", 0.0, {"source": mission.source, "text": text})
