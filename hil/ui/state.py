"""The one state object the cockpit's screens draw (the Dolphie model: live and replay fill it alike).

``CockpitState.ingest_*`` take the protocol's messages (``hil.core.protocol``); the live link calls
them as messages arrive, a replay (``hil.ui.replay_source``) from a log's topics.  The screens
only read it.  Histories are bounded (``HISTORY_S`` at the snapshot rate) and keyed by name.

Ages: ``link_age(now)`` is the time since the last message from the core (monotonic), and every
value the core sends is as old as its snapshot.  A sensor's age is the core's own sample age plus
the snapshot's (``sensor_age``): with the link down it keeps growing instead of freezing.

The core's identity (its ``hello``: pid and instance) is kept: the live source attaches to one
core only (``hil.ui.app.LiveSource``).  ``recovery_causes`` says why the chart went to Recovery
(the failsafes of that tick, or the transition's cause), for as long as it is in Recovery or Safe.
"""

from __future__ import annotations

import bisect
import itertools
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

HISTORY_S = 120.0
HISTORY_POINTS = 2400  # 20 Hz for 120 s
EVENT_LINES = 500
LINK_STALE_S = 1.0  # values older than this (no snapshot) are shown STALE


class Series:
    """(t, value) samples, bounded; ``None`` values are gaps."""

    __slots__ = ("t", "v", "ordered")

    def __init__(self, maxlen: int = HISTORY_POINTS) -> None:
        self.t: deque[float] = deque(maxlen=maxlen)
        self.v: deque[float | None] = deque(maxlen=maxlen)
        self.ordered = True  # every t >= the one before (``window`` can bisect)

    def add(self, t: float, v: float | None) -> None:
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)):
            v = None
        if self.t and t < self.t[-1]:
            self.ordered = False
        self.t.append(t)
        self.v.append(v)

    def __len__(self) -> int:
        return len(self.t)

    def last(self) -> float | None:
        for v in reversed(self.v):
            if v is not None:
                return v
        return None

    def window(self, t_end: float, span: float) -> tuple[list[float], list[float | None]]:
        """The samples with ``t >= t_end - span``, in order."""
        t0 = t_end - span
        if self.ordered:
            i = bisect.bisect_left(self.t, t0)
            return list(itertools.islice(self.t, i, None)), list(itertools.islice(self.v, i, None))
        ts, vs = [], []
        for t, v in zip(self.t, self.v):
            if t >= t0:
                ts.append(t)
                vs.append(v)
        return ts, vs


# The signals kept as histories: name -> path into the snapshot.
def _series_values(s: dict[str, Any]) -> dict[str, float | None]:
    g = s.get("guidance") or {}
    m = s.get("measured") or {}
    out: dict[str, float | None] = {
        "psi_d": g.get("psi_d"), "speed": g.get("speed"), "speed_d": g.get("speed_d"),
        "meas.x": m.get("x"), "meas.y": m.get("y"), "meas.psi": m.get("psi"),
        "throttle_deg": s.get("throttle_deg"), "steering_deg": s.get("steering_deg"),
        "throttle_setpoint_deg": s.get("throttle_setpoint_deg"), "steering_setpoint_deg": s.get("steering_setpoint_deg"),
        "throttle_volts": (s.get("command") or {}).get("throttle_volts"),
        "steering_volts": (s.get("command") or {}).get("steering_volts"),
    }
    for obs, e in (s.get("estimates") or {}).items():
        for k in ("x", "y", "psi", "vx", "vy", "r"):
            out[f"{obs}.{k}"] = e.get(k)
    return out


@dataclass
class CockpitState:
    """What the cockpit knows: the latest snapshot, the mission, histories, the event log."""

    source: str = "live"  # "live" (a core) or "replay" (a log)
    core_kind: str | None = None  # "sim" or "boat", from the core's hello
    connected: bool = False
    link_error: str | None = None
    snapshot: dict[str, Any] | None = None
    snapshot_rx: float | None = None  # monotonic time the snapshot arrived (replay: its play time)
    mission: dict[str, Any] = field(default_factory=lambda: {"waypoints": [], "geofence": None})
    series: dict[str, Series] = field(default_factory=dict)
    track: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=HISTORY_POINTS))
    events: deque[str] = field(default_factory=lambda: deque(maxlen=EVENT_LINES))
    estops: list[dict[str, Any]] = field(default_factory=list)
    last_refused: list[str] = field(default_factory=list)  # this UI's last refused event's reasons
    last_refused_event: str | None = None
    core_pid: int | None = None  # from the core's hello
    core_instance: str | None = None
    client_id: int | None = None  # this connection's number at the core (its hello's ``client``)
    foreign_core: str | None = None  # another core answered on the socket: this UI did not attach
    bye: str | None = None  # why the core said it was closing (its ``bye``), until the next hello
    failsafe_history: deque[dict[str, Any]] = field(default_factory=lambda: deque(maxlen=200))
    last_recovery: dict[str, Any] | None = None  # the last transition into Recovery
    sent: dict[Any, str] = field(default_factory=dict)  # message id -> what this UI sent (mode changes)
    events_logged: int = 0  # lines ever logged (the event panel redraws when it moves)
    first_fix: tuple[float, float] | None = None  # the first measured position (x, y) this UI saw
    version: int = 0  # bumped by every ingest (the screens skip redraws when it has not moved)
    last_rx: float | None = None  # monotonic time of the last message of any kind
    clock: Any = time.monotonic  # replaced by a replay's play clock

    # ---------------------------------------------------------- ingest
    def ingest(self, msg: dict[str, Any], now: float | None = None) -> None:
        now = self.clock() if now is None else now
        self.last_rx = now
        kind = msg.get("type")
        if kind == "snapshot":
            self.ingest_snapshot(msg["data"], now)
        elif kind == "transition":
            self.ingest_transition(msg["data"])
        elif kind == "failsafe":
            self.ingest_failsafe(msg["data"])
        elif kind == "hello":
            self.core_kind = msg.get("core")
            self.mission = msg.get("mission") or self.mission
            self.core_pid = msg.get("pid")
            self.core_instance = msg.get("instance")
            self.client_id = msg.get("client")
            self.connected = True
            self.link_error = None
            self.bye = None
            self.log(f"connected to the core ({self.core_kind}, pid {msg.get('pid')})")
        elif kind == "mission":
            new = msg.get("data") or self.mission
            old = self.mission
            self.mission = new
            # The core sends the map again when it replans the path (each start, each resume):
            # that is not a new mission.
            if (new.get("waypoints"), new.get("geofence")) != (old.get("waypoints"), old.get("geofence")):
                self.log(f"mission loaded ({len(new.get('waypoints') or [])} waypoints)")
        elif kind == "estop":
            self.estops.append(msg)
            self.log(self._estop_line(msg))
        elif kind == "bye":
            self.bye = str(msg.get("reason") or "no reason given")
        elif kind == "result":
            self.ingest_result(msg)
        elif kind == "error":
            self.log(f"core refused: {msg.get('error')}")
        self.version += 1

    def ingest_snapshot(self, snap: dict[str, Any], now: float) -> None:
        self.snapshot = snap
        self.snapshot_rx = now
        t = snap.get("t")
        if not isinstance(t, (int, float)):
            return
        for name, v in _series_values(snap).items():
            ser = self.series.get(name)
            if ser is None:
                ser = self.series[name] = Series()
            ser.add(t, v)
        if self.first_fix is None:
            m = snap.get("measured") or {}
            if isinstance(m.get("x"), (int, float)) and isinstance(m.get("y"), (int, float)):
                self.first_fix = (float(m["x"]), float(m["y"]))
        est = (snap.get("estimates") or {}).get("smo") or next(iter((snap.get("estimates") or {}).values()), None)
        if est and est.get("x") is not None and est.get("y") is not None:
            self.track.append((est["x"], est["y"]))
        elif (snap.get("measured") or {}).get("x") is not None:
            m = snap["measured"]
            if m.get("y") is not None:
                self.track.append((m["x"], m["y"]))

    def _estop_line(self, msg: dict[str, Any]) -> str:
        """Where an e-stop the core acted on came from: this UI (pressed, or queued while the link
        was down), another client (role and number), and the state it found."""
        cid, role = msg.get("client"), msg.get("role")
        if cid is not None and cid == self.client_id:
            who = "this UI, queued while the link was down" if msg.get("queued") else "this UI"
        elif cid is None:
            who = "unknown client"
        else:
            who = f"REMOTE: {role or 'client'} #{cid}" + (", queued while its link was down" if msg.get("queued") else "")
        return (f"{_t(msg.get('t'))} E-STOP from {who}: {str(msg.get('state_before')).upper()} -> "
                f"{str(msg.get('state')).upper()}")

    def ingest_transition(self, tr: dict[str, Any]) -> None:
        if tr.get("to") == "Recovery":
            self.last_recovery = tr
        if tr.get("to") != tr.get("from"):
            self.last_refused, self.last_refused_event = [], None  # a refusal is of the state it was made in
        origin = f" [{tr['origin']}]" if tr.get("origin") else ""  # a ground station's command
        self.log(f"{_t(tr.get('t'))} {str(tr.get('from', '?')).upper()} -> {str(tr.get('to', '?')).upper()}"
                 f"  ({tr.get('cause', '')}){origin}")

    def ingest_failsafe(self, ev: dict[str, Any]) -> None:
        self.failsafe_history.append(ev)
        self.log(f"{_t(ev.get('t'))} FAILSAFE {ev.get('condition')}: {ev.get('action')}")

    def ingest_result(self, msg: dict[str, Any]) -> None:
        refused = msg.get("refused") or []
        event = msg.get("event")
        if refused and not msg.get("accepted"):
            self.last_refused, self.last_refused_event = list(refused), event
            what = self.sent.get(msg.get("id"), event) if event == "mode" else event  # the mode line sent
            self.log(f"{what} REFUSED: {', '.join(refused)}")
        elif msg.get("accepted"):
            if event == self.last_refused_event:
                self.last_refused, self.last_refused_event = [], None
            if event == "mode":
                self.log(f"{self.sent.pop(msg.get('id'), 'mode')} accepted")
        if not msg.get("accepted"):
            self.sent.pop(msg.get("id"), None)

    def log(self, line: str) -> None:
        self.events.append(line)
        self.events_logged += 1

    def reset_history(self) -> None:
        """Forget the histories and events (a replay seeking backwards)."""
        self.series.clear()
        self.track.clear()
        self.events.clear()
        self.events_logged += 1  # (what the event panel shows changed)
        self.failsafe_history.clear()
        self.last_recovery = None
        self.snapshot = None
        self.snapshot_rx = None
        self.version += 1

    # ---------------------------------------------------------- reading
    def link_age(self, now: float | None = None) -> float | None:
        if self.last_rx is None:
            return None
        return (self.clock() if now is None else now) - self.last_rx

    def snapshot_age(self, now: float | None = None) -> float | None:
        if self.snapshot_rx is None:
            return None
        return (self.clock() if now is None else now) - self.snapshot_rx

    def get(self, *path: str) -> Any:
        cur: Any = self.snapshot
        for p in path:
            if not isinstance(cur, dict):
                return None
            cur = cur.get(p)
        return cur

    def sensor_age(self, name: str, now: float | None = None) -> tuple[float | None, bool]:
        """A sensor's age now (its age at the core plus the snapshot's) and whether it is stale
        (the core says so, or the snapshot itself is old)."""
        h = (self.get("health") or {}).get(name) or {}
        age = h.get("age_s")
        snap = self.snapshot_age(now)
        snap_stale = snap is not None and snap > LINK_STALE_S
        if age is None:
            return None, snap_stale
        return age + (snap or 0.0), h.get("state") == "stale" or bool(h.get("error")) or snap_stale

    def recovery_causes(self) -> list[str]:
        """Why the chart is in Recovery / Safe now: the failsafes that fired on the tick of the last
        transition into Recovery (or that transition's cause); [] outside Recovery and Safe."""
        if self.state_name not in ("Recovery", "Safe") or self.last_recovery is None:
            return []
        tr = self.last_recovery
        t = tr.get("t")
        if tr.get("cause") == "failsafe" and isinstance(t, (int, float)):
            names = [ev.get("condition") for ev in self.failsafe_history
                     if ev.get("action") == "recovery" and isinstance(ev.get("t"), (int, float))
                     and t - 0.5 <= ev["t"] <= t + 1e-6]
            if names:
                return list(dict.fromkeys(str(n) for n in names))
        return [str(tr.get("cause") or "?")]

    def plot_origin(self) -> tuple[tuple[float, float], str] | None:
        """The reference the X / Y plots are drawn from, and its name for the axis title: the
        mission's first waypoint (``H`` on the map), else the first fix this UI saw."""
        wps = self.mission.get("waypoints") or []
        if wps and len(wps[0]) >= 2 and all(isinstance(v, (int, float)) for v in wps[0][:2]):
            return (float(wps[0][0]), float(wps[0][1])), "H"
        if self.first_fix is not None:
            return self.first_fix, "1st fix"
        return None

    @property
    def state_name(self) -> str | None:
        return self.get("state")

    @property
    def available(self) -> list[str]:
        if self.source != "live":
            return []
        return list(self.get("available") or [])


def _t(t: Any) -> str:
    return f"t={t:8.2f}" if isinstance(t, (int, float)) else "t=     --"


def fmt_value(value: float | None, fmt: str, age: float | None, stale_after: float = LINK_STALE_S) -> str:
    """A number as text: ``--`` before its first sample, ``STALE 3.2s`` when its source is old."""
    if value is None:
        return "--"
    if age is not None and age > stale_after:
        return f"STALE {age:.1f}s"
    return format(value, fmt)


def fmt_age(age: float | None, stale: bool) -> str:
    """A sensor's age: ``--`` (never seen), ``STALE 3.2s``, or ``0.05s``."""
    if age is None:
        return "--"
    if stale:
        return f"STALE {age:.1f}s"
    return f"{age:.2f}s"
