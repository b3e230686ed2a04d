"""A field log as the cockpit's source: the same screens, with play / pause / speed / seek.

The log is read once (``hil.record.log_reader.read_log``) into frames at ``FRAME_HZ``, each a snapshot
with ``Core.snapshot``'s keys, built from ``/control``, ``/gps/fix``, ``/estimates/<observer>``,
``/health``, ``/config`` (the envelope) and ``/mission`` (the map); transitions and failsafes
from ``/events/*``.  The mode is the one the last ``mode`` operator event selected (its
``args``), unless ``/events/refusal`` refused it in the same tick; ``tracking`` before any.
Playback fills a ``CockpitState`` as the live link does (the Dolphie model);
its clock is the replay time, so ages and ``STALE`` read as they did on the boat.

There is no command path: ``send_event`` refuses everything, the state offers no events, and the
e-stop key stops playback.
"""

from __future__ import annotations

import bisect
import math
import tempfile
import time
from pathlib import Path
from typing import Any

from rich.text import Text

from hil.record.log_reader import read_log
from hil.ui.state import HISTORY_S, CockpitState

FRAME_HZ = 10.0
ESTIMATORS = ("smo", "sto", "smo_table_4_3")
SPEEDS = (0.125, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
TOPICS = {"/control", "/gps/fix", "/health", "/config", "/mission", "/events/transition", "/events/failsafe",
          "/events/operator", "/events/refusal"}
DEFAULT_MODE = "tracking"  # the supervisor's mode until a mode event selects another


def _mission_local(text: str, source: str, config: dict[str, Any] | None = None) -> dict[str, Any]:
    """The recorded .plan's waypoints in its local frame and, with the recorded config, the route's
    planned path (as ``Core.mission_snapshot``)."""
    from hil.record.report import planned_route
    from supervisor.mission import load_plan

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / (Path(source).name or "mission.plan")
        p.write_text(text, encoding="utf-8")
        mission = load_plan(p)
        path = mission.to_local(mission.projection())
    planned = planned_route(config, path) if config is not None else []
    return {"waypoints": [[w.x, w.y, w.acceptance_radius_m] for w in path.waypoints], "geofence": None,
            "planned_path": [[x, y] for x, y in planned] or None}


def load_frames(path: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]], dict[str, Any]]:
    """(frames, events as protocol messages sorted by t, mission) from the log at ``path``."""
    frames: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    mission: dict[str, Any] = {"waypoints": [], "geofence": None}
    envelope: dict[str, Any] = {}
    config: dict[str, Any] | None = None  # the recorded config (recorded before the mission)
    fix: dict[str, Any] | None = None
    health: dict[str, Any] = {}
    estimates: dict[str, dict[str, Any]] = {}
    mode: str = DEFAULT_MODE
    mode_change: tuple[Any, str] | None = None  # (t, the mode before) of the last mode event
    next_t = -math.inf
    for msg in read_log(path, TOPICS | {f"/estimates/{n}" for n in ESTIMATORS}):
        topic, p = msg.topic, msg.payload
        if topic.startswith("/estimates/"):
            pos, rates = p.get("positions") or [None] * 3, p.get("rates") or [None] * 3
            estimates[topic.rsplit("/", 1)[1]] = {"x": pos[0], "y": pos[1], "psi": pos[2], "vx": rates[0],
                                                  "vy": rates[1], "r": rates[2]}
        elif topic == "/control":
            t = p["t"]
            if t < next_t:
                continue
            next_t = t + 1.0 / FRAME_HZ
            state = p.get("state")
            # /health is 1 Hz: a sensor's age is the one recorded there (not grown between records:
            # the sensor kept arriving); a sensor that stopped shows up stale in the next record.
            hl = {name: dict(h) for name, h in health.items() if isinstance(h, dict)}
            frames.append({
                "t": t, "state": state, "mode": mode, "armed": state not in ("Idle", "Safe", "Recovery"),
                "available": [], "refused": [], "failsafes": {},
                "command": {"throttle_volts": p.get("throttle_volts"), "steering_volts": p.get("steering_volts")},
                "throttle_deg": p.get("throttle_deg"), "steering_deg": p.get("steering_deg"),
                "throttle_setpoint_deg": p.get("throttle_setpoint_deg"),
                "steering_setpoint_deg": p.get("steering_setpoint_deg"), "envelope": envelope,
                "gps": fix, "measured": {"x": fix["x"] if fix else None, "y": fix["y"] if fix else None, "psi": None},
                "estimates": {k: dict(v) for k, v in estimates.items()},
                "guidance": {"psi_d": p.get("psi_d"), "speed": p.get("speed"), "speed_d": p.get("speed_d"),
                             "cross_track_m": p.get("cross_track_m"), "segment": p.get("segment")},
                "heading_known": p.get("psi_known"), "health": hl, "operator_age_s": None,
            })
        elif topic == "/gps/fix":
            fix = {"t": p.get("t"), "x": p.get("x"), "y": p.get("y"), "lat": p.get("lat"), "lon": p.get("lon"),
                   "fix_quality": p.get("quality"), "satellites": p.get("satellites"), "hdop": p.get("hdop")}
        elif topic == "/health":
            health = {k: v for k, v in p.items() if k != "t"}
        elif topic == "/config":
            envelope = dict(((p.get("supervisor") or {}).get("failsafe") or {}).get("envelope") or {})
            config = p
        elif topic == "/mission":
            try:
                mission = _mission_local(p.get("text") or "", p.get("source") or "mission.plan", config)
            except Exception:  # a mission that does not load any more: no map, the rest plays
                pass
        elif topic == "/events/transition":
            events.append({"type": "transition", "data": p})
        elif topic == "/events/failsafe":
            events.append({"type": "failsafe", "data": p})
        elif topic == "/events/operator":
            mode_args = (p.get("args") or {}).get("mode")
            if "mode" in (p.get("events") or []) and isinstance(mode_args, dict) and mode_args.get("mode"):
                mode_change = (p.get("t"), mode)
                mode = str(mode_args["mode"])
        elif topic == "/events/refusal":
            rt = p.get("t")
            if (p.get("event") == "mode" and mode_change is not None and isinstance(rt, (int, float))
                    and isinstance(mode_change[0], (int, float)) and abs(rt - mode_change[0]) < 1e-5):
                mode = mode_change[1]  # the supervisor refused that mode change in the same tick
                mode_change = None
    events.sort(key=lambda m: m["data"].get("t", 0.0))
    return frames, events, mission


class ReplaySource:
    """Plays ``frames`` into a ``CockpitState`` on the wall clock times ``speed``."""

    replay = True

    def __init__(self, path: Path | None = None, *, speed: float = 1.0, frames: list[dict[str, Any]] | None = None,
                 events: list[dict[str, Any]] | None = None, mission: dict[str, Any] | None = None,
                 wall: Any = time.monotonic) -> None:
        if frames is None:
            assert path is not None
            frames, events, mission = load_frames(path)
        self.path = path
        self.frames = frames
        self.events = events or []
        self._frame_t = [f["t"] for f in frames]
        self._event_t = [e["data"].get("t", 0.0) for e in self.events]
        self.t_start = self._frame_t[0] if frames else 0.0
        self.t_end = self._frame_t[-1] if frames else 0.0
        self.rt = self.t_start
        self.speed = speed
        self.playing = True
        self._wall = wall
        self._last_wall: float | None = None
        self.state = CockpitState(source="replay", clock=lambda: self.rt)
        self.state.mission = mission or {"waypoints": [], "geofence": None}
        self.state.connected = True
        self.state.core_kind = "replay"
        self._fi = 0  # next frame to ingest
        self._ei = 0
        self.refused_commands = 0

    # the Source protocol
    def start(self, app: Any) -> None:
        self.state.log(f"replay of {self.path}: {len(self.frames)} frames, "
                       f"{self.t_end - self.t_start:.1f} s; no commands are sent anywhere")
        self._goto(self.rt)

    async def stop(self) -> None:
        pass

    def tick(self) -> None:  # no heartbeat: there is no core
        pass

    def send_event(self, name: str, args: dict[str, Any] | None = None, **extra: Any) -> bool:
        self.refused_commands += 1
        return False

    def estop(self, pressed_mono_ns: int) -> bool:
        self.playing = False
        self._last_wall = None
        return True

    def load_mission(self, path: str) -> bool:
        return False

    # playback
    def tick_replay(self) -> None:
        now = self._wall()
        if self.playing:
            if self._last_wall is not None:
                rt = min(self.t_end, self.rt + (now - self._last_wall) * self.speed)
                self._goto(rt)
                if rt >= self.t_end:
                    self.playing = False
            self._last_wall = now
        else:
            self._last_wall = None

    def play_pause(self) -> None:
        self.playing = not self.playing
        if self.playing and self.rt >= self.t_end:
            self.seek_to(self.t_start)
        self._last_wall = None

    def change_speed(self, factor: float) -> None:
        want = self.speed * factor
        self.speed = min(SPEEDS, key=lambda s: abs(math.log(s / want)))

    def seek_by(self, seconds: float) -> None:
        self.seek_to(self.rt + seconds)

    def seek_to(self, t: float) -> None:
        self._goto(max(self.t_start, min(self.t_end, t)))

    def _goto(self, rt: float) -> None:
        st = self.state
        if self._fi > 0 and rt < self.frames[self._fi - 1]["t"]:
            st.reset_history()
            self._fi = self._ei = 0
        end = bisect.bisect_right(self._frame_t, rt)
        begin = max(self._fi, bisect.bisect_left(self._frame_t, rt - HISTORY_S))
        self.rt = rt
        for f in self.frames[begin:end]:
            st.ingest({"type": "snapshot", "data": f}, now=f["t"])
        self._fi = max(self._fi, end)
        eend = bisect.bisect_right(self._event_t, rt)
        for e in self.events[self._ei:eend]:
            st.ingest(e, now=rt)
        self._ei = max(self._ei, eend)
        st.last_rx = rt
        st.version += 1

    def bar_text(self) -> Text:
        t = Text(no_wrap=True, overflow="ellipsis")
        t.append(" REPLAY ", "bold reverse")
        t.append(" PLAY " if self.playing else " PAUSED ", "bold")
        t.append(f"{self.speed:g}x  t {self.rt - self.t_start:7.1f} / {self.t_end - self.t_start:.1f} s")
        t.append("  space play/pause  +/- speed  ←/→ seek 10 s", "dim")
        return t
