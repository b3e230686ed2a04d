"""The core as a MAVLink 2 vehicle: ground stations see the boat, plan its mission, arm it and stop it.

``MavlinkVehicle`` is polled by the loop like the cockpit's server (``hil.core.server``): ``poll(t)``
runs before the tick's read (what the links brought is handled, commands become the operator's
events, consumed by this tick's update: a termination read in tick k puts the core in Recovery in
tick k, as F9 does), ``after_tick(t)`` after its update (the answers: COMMAND_ACK, MISSION_ACK,
PARAM_VALUE, then STATUSTEXT for every new transition, failsafe and refusal, and the kill-switch text
at CRITICAL while Recovery cannot reach Safe, every ``KILL_SWITCH_REPEAT_S``; then the telemetry that
is due).  Nothing a ground station sends can raise into the loop: garbled packets are counted by
reason; each message is handled on its own, so a handler's bug (counted, reported once, the command
answered FAILED) never drops the messages after it in the same tick (an e-stop among them).  A
command's parameter that is NaN (MAVLink's 'unused') where a number is needed is refused (DENIED).

What a ground station asks is done through the same doors as the cockpit's keys, with the same
rules: the operator's events (``Core.post_event``, recorded and replayed), a mission as the text of
a ``.plan`` (``hil.core.gcs.missions``), a parameter as a ``param`` event (``hil.core.gcs.params``).
The conventions are ArduPilot Rover's (``hil.core.gcs.rover``).  Each command is answered once, after
the tick that took it: ACCEPTED when it did what it asks, TEMPORARILY_REJECTED when arming checks
failed (a STATUSTEXT names each), DENIED when the state cannot take it, UNSUPPORTED when the boat
does not know it.

Operator presence belongs to a ground station (its system and component ids), not to a link: a
command that makes the boat move (arm, start, resume, a mode change: ``MOVING_EVENTS``) needs that
ground station's HEARTBEAT within ``supervisor.failsafe.operator_timeout_s`` and puts it *in
command*; its HEARTBEATs, and no other's, are then the operator's presence (``Core.operator_seen``),
so losing them is the ``operator_lost`` failsafe however many other ground stations are heard.
Holding, disarming and the e-stop never wait for a heartbeat.  On a udpin link the heartbeat, the
telemetry and the status texts go to every ground station whose HEARTBEAT came within the operator
timeout (at most ``MAX_PEERS``; packed once), and every answer to the one that asked.  A cockpit attached at the
same time is a presence source of its own.

All traffic, both ways, goes into the field log (``/raw/gcs``), each command's outcome into
``/events/gcs``; replay reproduces the commands' effects from the operator's events.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from functools import partial
from collections import Counter, deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from common.signals import psi_to_compass_deg
from hil.core.gcs import rover
from hil.core.gcs.links import GcsId, GcsLink
from hil.core.gcs.missions import (
    FENCE,
    MAX_ITEMS,
    MISSION,
    RALLY,
    Item,
    ItemError,
    check_item,
    fence_items,
    fence_polygons_ok,
    item_seq,
    mavlink_refusal,
    mission_items,
    plan_text,
    waypoint_index,
)
from hil.core.gcs.params import ParamTable
from hil.core.recording import Recorder, log_failed_text
from hil.core.runtime import kill_switch_text
from supervisor.mission import Mission, MissionError
from supervisor.supervisor import MISSION_LOAD_STATES as REST_STATES

M = mavlink
FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param 2: disarm whatever the state
ITEM_TIMEOUT_S = 1.5  # an upload's wait for the next item before asking again
ITEM_RETRIES = 5
PARAMS_PER_TICK = 20  # a parameter list streams at most this many PARAM_VALUEs a tick
STATUSTEXT_CHARS = 50
OUTCOMES_KEPT = 200  # the last commands' outcomes kept for the summary (all are counted and logged)
# The STATUSTEXTs a ground station's request causes (refusals, warnings: not transitions nor
# failsafes) go through one limit: the same text at most once per TEXT_REPEAT_S (its repeats counted
# and said once, "... (x37 in the last 1.0 s)"), and at most TEXTS_PER_S of them a second in all.
TEXT_REPEAT_S = 1.0
TEXTS_PER_S = 10
# Recovery cannot reach Safe: the kill-switch text is said again this often while it lasts.
KILL_SWITCH_REPEAT_S = 10.0
MAX_PEERS = 8  # udpin: the ground stations (heard within the operator timeout) the telemetry goes to
_UINT16_MAX = 0xFFFF  # MISSION_CURRENT.total when there is no mission (0 means "not supported")
# The operator's events that make the boat move (or change how it moves): they need the ground
# station's recent HEARTBEAT, and its heartbeats are the operator's presence from then on.
MOVING_EVENTS = frozenset({"arm", "start", "resume", "mode"})

# Telemetry and its default interval (s); SET_MESSAGE_INTERVAL / REQUEST_DATA_STREAM change it per link.
DEFAULT_INTERVALS_S: dict[int, float] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0, M.MAVLINK_MSG_ID_SYS_STATUS: 1.0, M.MAVLINK_MSG_ID_GPS_RAW_INT: 0.5,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.25, M.MAVLINK_MSG_ID_ATTITUDE: 0.25, M.MAVLINK_MSG_ID_VFR_HUD: 0.25,
    M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 0.5, M.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.5, M.MAVLINK_MSG_ID_HOME_POSITION: 5.0,
}
# REQUEST_DATA_STREAM's groups (ArduPilot's), for ground stations that still ask that way.
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    M.MAV_DATA_STREAM_EXTENDED_STATUS: (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT,
                                        M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, M.MAVLINK_MSG_ID_MISSION_CURRENT),
    M.MAV_DATA_STREAM_POSITION: (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,),
    M.MAV_DATA_STREAM_EXTRA1: (M.MAVLINK_MSG_ID_ATTITUDE,),
    M.MAV_DATA_STREAM_EXTRA2: (M.MAVLINK_MSG_ID_VFR_HUD,),
    M.MAV_DATA_STREAM_RC_CHANNELS: (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    M.MAV_DATA_STREAM_RAW_CONTROLLER: (M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,),
}
_FIX_TYPE = {0: M.GPS_FIX_TYPE_NO_FIX, 1: M.GPS_FIX_TYPE_3D_FIX, 2: M.GPS_FIX_TYPE_DGPS, 3: M.GPS_FIX_TYPE_3D_FIX,
             4: M.GPS_FIX_TYPE_RTK_FIXED, 5: M.GPS_FIX_TYPE_RTK_FLOAT, 6: M.GPS_FIX_TYPE_2D_FIX}
SENSORS = (M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_PROPULSION
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | M.MAV_SYS_STATUS_PREARM_CHECK | M.MAV_SYS_STATUS_LOGGING)
_PORT_BITS = (("gps", M.MAV_SYS_STATUS_SENSOR_GPS), ("gyro", M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
              ("encoders", M.MAV_SYS_STATUS_SENSOR_PROPULSION), ("servo", M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS))


@dataclass
class _Pending:
    """A command turned into events this tick, answered after the tick's update."""

    link: GcsLink
    kind: str  # "command", "mode_message", "param", "mission", "set_current"
    command: int
    events: list[str]
    state_before: str
    src: tuple[int, int]
    refusals_before: int
    version_before: int = 0
    extra: Any = None


@dataclass
class _Said:
    """A rate-limited text: when it was last said (or first held back), how many since were not said,
    and where the last of them was going."""

    t: float
    held: int
    severity: int
    link: GcsLink | None
    to: GcsId | None


@dataclass
class _Upload:
    mission_type: int
    count: int
    src: tuple[int, int]
    items: list[Item] = field(default_factory=list)
    asked_t: float = 0.0
    retries: int = 0
    use_int: bool = True


@dataclass
class _LinkState:
    intervals: dict[int, float | None] = field(default_factory=lambda: dict(DEFAULT_INTERVALS_S))
    due: dict[int, float] = field(default_factory=dict)
    params_to_send: list[int] = field(default_factory=list)
    params_for: GcsId | None = None  # who asked for the list
    upload: _Upload | None = None


class MavlinkVehicle:
    """The core on ground-station links (module docstring)."""

    def __init__(self, core: Any, links: list[GcsLink], mission: Mission, *, log: Recorder | None = None,
                 say: Callable[[str], None] | None = None) -> None:
        self.core = core
        self.links = links
        self.log = log
        self._write_traffic = log.writer("/raw/gcs") if log is not None else None
        self._say = say or (lambda line: print(line, file=sys.stderr))
        self._state = {link.index: _LinkState() for link in links}
        self._mission = mission
        self._mission_version = core.mission_version
        self._kept_by_clear: tuple[tuple[Any, ...], tuple[float, float] | None] | None = None  # fence, home
        self.params = ParamTable(core.cfg)
        self._pending: list[_Pending] = []
        self._answers: list[tuple[GcsLink, Callable[[GcsLink], None], GcsId | None]] = []
        self.in_command: int | None = None  # the link of the ground station in command
        self.commander: GcsId | None = None  # that ground station (its heartbeats are the operator's presence)
        self.commands: Counter[str] = Counter()  # outcomes, "COMMAND RESULT"
        self.outcomes: deque[dict[str, Any]] = deque(maxlen=OUTCOMES_KEPT)  # the last outcomes (all: /events/gcs)
        self._said: dict[str, _Said] = {}  # the rate-limited texts said (or held back) within TEXT_REPEAT_S
        self._texts_window: tuple[float, int] = (-math.inf, 0)  # the limit's second: its start, texts said in it
        self.texts_collapsed = 0  # rate-limited texts not said on their own (counted in a later one)
        self.internal_errors: list[str] = []
        self._sent_transitions = len(core.transitions)
        self._sent_failsafes = len(core.failsafe_events)
        self._sent_refusals = core.refusals.total
        self._sent_log_events = len(core.log_events)
        self._kill_switch_said_t = -math.inf  # when the kill-switch text was last said (-inf: not yet, this time)
        self._text_id = 0
        self._cpu: tuple[float, float | None] = (time.process_time(), None)
        self.load_permille = 0
        core.links_snapshot = self.snapshot

    # ------------------------------------------------------------ lifecycle
    def open(self, t: float = 0.0) -> None:
        for link in self.links:
            error = link.open(t)
            self._say(f"gcs: link {link.index} {link.ep.text}: " + (f"not open ({error}); retried every 2 s"
                      if error else f"open ({'signed' if link.signed else 'unsigned, loopback'})"))

    def close(self) -> None:
        for link in self.links:
            link.close()

    # ------------------------------------------------------------ hooks
    def poll(self, t: float) -> None:
        """Before the tick's read: take what the links brought."""
        for link in self.links:
            try:
                data, msgs = link.receive(t)
                if data and self.log is not None:
                    self._record_traffic(t, link, "rx", data)
            except Exception as exc:  # noqa: BLE001 - a bug here must not stop the boat's loop
                self._internal(exc)
                continue
            for msg in msgs:  # each on its own: one that fails never drops the next (an e-stop)
                try:
                    self._handle(link, msg, t)
                except Exception as exc:  # noqa: BLE001
                    self._internal(exc)
                    self._answer_failed(link, msg)
            try:
                self._service_upload(link, t)
            except Exception as exc:  # noqa: BLE001
                self._internal(exc)

    def after_tick(self, t: float) -> None:
        """After the tick's update: answers, status texts, telemetry, then send."""
        try:
            for link in self.links:
                link.sync_signing_clock()
            self._track_mission()
            self._resolve(t)
            timeout = self.core.cfg.supervisor.failsafe.operator_timeout_s
            peers = {link.index: link.peers(t, timeout, MAX_PEERS) for link in self.links}
            self._status_texts()
            for link, answer, to in self._answers:
                if to is None:  # for every ground station (a status text, a new parameter value)
                    with link.to_each(peers[link.index]):
                        answer(link)
                else:
                    with link.addressed_to(to):
                        answer(link)
            self._answers.clear()
            for link in self.links:
                with link.to_each(peers[link.index]):
                    self._telemetry(link, t)
                self._stream_params(link, t)
        except Exception as exc:  # noqa: BLE001
            self._internal(exc)
        for link in self.links:
            try:
                sent = link.flush(t)
                if sent and self.log is not None:
                    self._record_traffic(t, link, "tx", sent)
            except Exception as exc:  # noqa: BLE001
                self._internal(exc)

    # ------------------------------------------------------------ what the cockpit and summary show
    def snapshot(self, t: float) -> list[dict[str, Any]]:
        out = []
        for link in self.links:
            snap = link.snapshot(t)
            snap["in_command"] = self.in_command == link.index
            out.append(snap)
        return out

    def summary(self) -> dict[str, Any]:
        t = self.core.state.t
        return {"links": self.snapshot(t), "commands": dict(self.commands), "outcomes": list(self.outcomes),
                "internal_errors": self.internal_errors}

    # ------------------------------------------------------------ internals
    def _internal(self, exc: BaseException) -> None:
        msg = f"{type(exc).__name__}: {exc}"
        if not self.internal_errors:
            self._say(f"gcs: {msg} (counted; the loop goes on)")
        if len(self.internal_errors) < 100:
            self.internal_errors.append(msg)

    def _answer_failed(self, link: GcsLink, msg: Any) -> None:
        """A command whose handler raised is still answered once: FAILED, and counted."""
        if msg.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
            self._ack(link, (msg.get_srcSystem(), msg.get_srcComponent()), msg.command, M.MAV_RESULT_FAILED,
                      self.internal_errors[-1] if self.internal_errors else "internal error")

    def _record_traffic(self, t: float, link: GcsLink, direction: str, data: bytes) -> None:
        assert self._write_traffic is not None
        self._write_traffic(t, link.index, direction, data)

    def _handle(self, link: GcsLink, msg: Any, t: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            reason = str(getattr(msg, "reason", ""))
            key = ("signature_refused" if "signature" in reason else "bad_crc" if "CRC" in reason
                   else "bad_data")
            link.stats.errors[key] += 1
            return
        link.stats.rx_packets += 1
        cfg = self.core.cfg.ports.gcs
        if (msg.get_srcSystem(), msg.get_srcComponent()) == (cfg.system_id, cfg.component_id):
            return  # our own packets, echoed
        target = getattr(msg, "target_system", None)
        component = getattr(msg, "target_component", None)
        if (target is not None and target not in (0, cfg.system_id)
                or component is not None and component not in (0, cfg.component_id)):
            link.stats.errors["not_for_us"] += 1  # another system's, or another component's of ours
            return
        handler = _HANDLERS.get(kind)
        if handler is None:
            return
        handler(self, link, msg, t)

    # ------------------------------------------------------------ heartbeat
    def _on_heartbeat(self, link: GcsLink, msg: Any, t: float) -> None:
        if msg.type != M.MAV_TYPE_GCS:
            return
        gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        link.last_heartbeat_t = t
        link.gcs_system = gcs[0]
        link.heartbeats[gcs] = t
        if self.in_command == link.index and self.commander == gcs:
            self.core.operator_seen(t)

    def _heard_recently(self, link: GcsLink, gcs: GcsId, t: float) -> bool:
        """Whether ground station ``gcs`` sent a HEARTBEAT on ``link`` within the operator timeout."""
        timeout = self.core.cfg.supervisor.failsafe.operator_timeout_s
        heard_t = link.heartbeats.get(gcs)
        return heard_t is not None and t - heard_t <= timeout

    def _take_command(self, link: GcsLink, gcs: GcsId, t: float) -> None:
        """``gcs`` on ``link`` is in command: its heartbeats, and no other's, are the operator's presence."""
        self.in_command, self.commander = link.index, gcs
        for lk in self.links:
            lk.set_commander(gcs if lk is link else None)
        self.core.operator_seen(t)

    def _answer(self, link: GcsLink, answer: Callable[[GcsLink], None], to: GcsId | None = None) -> None:
        """``answer`` packs its message after the tick's update, sent to ground station ``to`` (udpin), or
        to the link's peer (the ground station in command) when None."""
        self._answers.append((link, answer, to))

    # ------------------------------------------------------------ commands
    def _on_command(self, link: GcsLink, msg: Any, t: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        cmd = msg.command
        if msg.get_type() == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        state = self.core.supervisor.chart.active
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[1] == FORCE_DISARM_MAGIC and p[0] != 1:
                self._command_events(link, src, cmd, [("estop", None)], t)
            elif p[0] == 1 and self.core.supervisor.armed:  # a retry: what it asks is done (as ArduPilot)
                self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED, "already armed")
            elif p[0] == 1:
                self._command_events(link, src, cmd, [("arm", None)], t)
            elif p[0] == 0 and state in REST_STATES:
                self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED, "already disarmed")
            elif p[0] == 0:
                self._command_events(link, src, cmd, [("disarm", None)], t)
            else:
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, f"{_cmd_name(cmd)}: param 1 is {p[0]}, not 0 or 1")
        elif cmd == M.MAV_CMD_DO_FLIGHTTERMINATION:
            if math.isnan(p[0]):
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, "terminate: param 1 is NaN (1 terminates)")
            elif p[0] >= 0.5:
                self._command_events(link, src, cmd, [("estop", None)], t)
            else:
                self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED, "terminate off: nothing to do")
        elif cmd == M.MAV_CMD_DO_SET_MODE:
            base, custom = _whole(p[0]), _whole(p[1])
            if base is None or custom is None:
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, f"{_cmd_name(cmd)}: params 1, 2 {p[0]}, {p[1]}: "
                             "the base and custom modes are needed")
            else:
                self._set_mode(link, src, cmd, base, custom, t)
        elif cmd == M.MAV_CMD_MISSION_START:  # AUTO: start from Armed, resume from Hold, nothing to do under way
            self._set_mode(link, src, cmd, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, rover.AUTO, t)
        elif cmd == M.MAV_CMD_DO_PAUSE_CONTINUE:  # pause: HOLD's mode change; continue: resume a Hold
            if math.isnan(p[0]):
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, "pause/continue: param 1 is NaN (0 pauses, 1 continues)")
            elif p[0] < 0.5:
                self._set_mode(link, src, cmd, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, rover.HOLD, t)
            else:
                self._command_events(link, src, cmd, [("resume", None)], t)
        elif cmd == M.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = _whole(p[0])
            if seq is None:
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, f"set current: param 1 is {p[0]}, not an item")
            else:
                self._set_current(link, src, seq, t, cmd)
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id = _whole(p[0])
            if msg_id is None or not math.isfinite(p[1]):
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, f"message interval: params 1, 2 {p[0]}, {p[1]}: "
                             "a message id and an interval are needed")
            elif msg_id not in DEFAULT_INTERVALS_S:
                self._refuse(link, src, cmd, M.MAV_RESULT_UNSUPPORTED, f"message {msg_id}: not sent by this vehicle")
            elif msg_id == M.MAVLINK_MSG_ID_HEARTBEAT and p[1] < 0:
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, "HEARTBEAT: never turned off")
            else:
                self._set_interval(link, msg_id, p[1])
                self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _whole(p[0])
            if msg_id is None:
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, f"request message: param 1 is {p[0]}, not a message id")
            else:
                self._request_message(link, src, cmd, msg_id)
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED)
            self._answer(link, self._send_autopilot_version, src)
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED)
            self._answer(link, self._send_home, src)
        else:
            # every one answered; its text rate-limited as every refusal's
            self._refuse(link, src, cmd, M.MAV_RESULT_UNSUPPORTED, f"{_cmd_name(cmd)}: not supported")

    def _on_set_mode(self, link: GcsLink, msg: Any, t: float) -> None:
        self._set_mode(link, (msg.get_srcSystem(), msg.get_srcComponent()), M.MAV_CMD_DO_SET_MODE, msg.base_mode,
                       msg.custom_mode, t)

    def _set_mode(self, link: GcsLink, src: tuple[int, int], cmd: int, base: int, custom: int, t: float) -> None:
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, "mode: only custom (Rover) modes are supported")
            return
        events, why = rover.mode_events(custom, self.core.supervisor.chart.active)
        if why is not None:
            self._refuse(link, src, cmd, M.MAV_RESULT_DENIED if "arm first" not in why
                         else M.MAV_RESULT_TEMPORARILY_REJECTED, why)
        elif not events:
            self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED)
        else:
            self._command_events(link, src, cmd, events, t)

    def _command_events(self, link: GcsLink, src: tuple[int, int], cmd: int, events: list[tuple[str, dict | None]],
                        t: float) -> None:
        """Post ``events`` now (answered after the update), or refuse at once when the chart cannot
        take them in its state (never half-done).  Events that make the boat move (``MOVING_EVENTS``)
        need the ground station's recent HEARTBEAT and put it in command."""
        needs_presence = any(name in MOVING_EVENTS for name, _ in events)
        sup = self.core.supervisor
        state = sup.chart.active
        if not state:
            self._refuse(link, src, cmd, M.MAV_RESULT_TEMPORARILY_REJECTED, f"{_cmd_name(cmd)}: the core is starting")
            return
        available = set(sup.available_events())
        missing = [name for name, _ in events if name not in available]
        if missing:
            self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, f"{_cmd_name(cmd)}: {missing[0]} not possible in {state}")
            return
        if needs_presence and not self._heard_recently(link, src, t):
            self._refuse(link, src, cmd, M.MAV_RESULT_TEMPORARILY_REJECTED,
                         f"{_cmd_name(cmd)}: no HEARTBEAT from this ground station (it must be present to command)")
            return
        for name, args in events:
            self.core.post_event(name, args, origin=f"gcs link {link.index}")
        if needs_presence:
            self._take_command(link, src, t)
        self._pending.append(_Pending(link, "command", cmd, [n for n, _ in events], state, src, self.core.refusals.total))

    def _resolve(self, t: float) -> None:
        core = self.core
        state = core.supervisor.chart.active
        for p in self._pending:
            refusals = [r for r in core.refusals.since(p.refusals_before) if r.get("event") in p.events]
            reasons = [str(x) for r in refusals for x in r.get("reasons", [])]
            if p.kind == "param":
                self._finish_param(p, reasons)
                continue
            if p.kind == "mission":
                self._finish_mission(p, reasons)
                continue
            if p.kind == "set_current":  # a refusal's STATUSTEXT goes to every link (_status_texts)
                self._answer(p.link, self._send_mission_current, p.src)
                if p.command:
                    self._ack(p.link, p.src, p.command, M.MAV_RESULT_DENIED if reasons else M.MAV_RESULT_ACCEPTED,
                              None, record=True)
                continue
            last = p.events[-1]
            if reasons:  # the refusal's STATUSTEXT, naming each reason, goes to every link (_status_texts)
                result = M.MAV_RESULT_TEMPORARILY_REJECTED if last == "arm" else M.MAV_RESULT_DENIED
                self._ack(p.link, p.src, p.command, result, f"{last} refused: {', '.join(reasons)}")
            elif _took_effect(last, p.state_before, state):
                self._ack(p.link, p.src, p.command, M.MAV_RESULT_ACCEPTED, None, record=True)
            else:
                self._refuse(p.link, p.src, p.command, M.MAV_RESULT_DENIED, f"{last}: not taken in {state}")
        self._pending.clear()

    def _ack(self, link: GcsLink, src: tuple[int, int], cmd: int, result: int, note: str | None = None,
             record: bool = True) -> None:
        self._answer(link, lambda lk: lk.mav.command_ack_send(cmd, result, 0, 0, src[0], src[1]), src)
        if record:
            self._outcome(link, _cmd_name(cmd), result, note)

    def _refuse(self, link: GcsLink, src: tuple[int, int], cmd: int, result: int, why: str) -> None:
        self._ack(link, src, cmd, result, why)
        self._status(why, M.MAV_SEVERITY_WARNING, link, src)

    def _outcome(self, link: GcsLink, what: str, result: int, reason: str | None) -> None:
        name = M.enums["MAV_RESULT"][result].name.removeprefix("MAV_RESULT_") if result in M.enums["MAV_RESULT"] \
            else str(result)
        self._record_outcome(link, what, name, reason)

    def _record_outcome(self, link: GcsLink, what: str, result: str, reason: str | None) -> None:
        """One command's outcome: counted, kept for the summary, and into the field log (/events/gcs)."""
        self.commands[f"{what} {result}"] += 1
        entry = {"t": round(self.core.state.t, 6), "link": link.index, "command": what, "result": result,
                 "reason": reason}
        self.outcomes.append(entry)
        if self.log is not None:
            self.log.put("/events/gcs", self.core.state.t, entry)

    # ------------------------------------------------------------ status texts
    def _status(self, text: str, severity: int, link: GcsLink | None = None, to: GcsId | None = None,
                limited: bool = True) -> None:
        """A STATUSTEXT (split into MAVLink 2 chunks when longer than 50 characters), to ``link``
        (ground station ``to`` on it) or to every link.  ``limited`` (every text a request causes):
        through the rate limit (``TEXT_REPEAT_S``, ``TEXTS_PER_S``)."""
        if limited:
            said = self._said.get(text)
            if said is None:
                said = self._said[text] = _Said(-math.inf, 0, severity, link, to)
            said.held += 1
            said.severity, said.link, said.to = severity, link, to
            if not self._say_held(text, said, self.core.state.t):
                self.texts_collapsed += 1
            return
        self._send_text(text, severity, link, to)

    def _text_allowed(self, t: float) -> bool:
        """Whether one more rate-limited text fits this second's ``TEXTS_PER_S`` (counted when it does)."""
        start, n = self._texts_window
        if t - start >= 1.0:
            start, n = t, 0
        if n >= TEXTS_PER_S:
            return False
        self._texts_window = (start, n + 1)
        return True

    def _say_held(self, text: str, said: _Said, t: float) -> bool:
        """Say ``text`` when its ``TEXT_REPEAT_S`` is over and this second has room: on its own for
        one, with its count for more ("... (x37 in the last 1.0 s)"); whether it was said."""
        if not said.held or t - said.t < TEXT_REPEAT_S or not self._text_allowed(t):
            return False
        if said.held > 1:
            since = f" in the last {t - said.t:.1f} s" if math.isfinite(said.t) else ""
            text = f"{text} (x{said.held}{since})"
        self._send_text(text, said.severity, said.link, said.to)
        said.t, said.held = t, 0
        return True

    def _said_again(self, t: float) -> None:
        """The rate-limited texts held back: each said once its ``TEXT_REPEAT_S`` is over, with its
        count; a text not repeated within it is forgotten."""
        for text, said in list(self._said.items()):
            if not said.held and t - said.t >= TEXT_REPEAT_S:
                del self._said[text]
            else:
                self._say_held(text, said, t)

    def _send_text(self, text: str, severity: int, link: GcsLink | None, to: GcsId | None) -> None:
        data = text.encode("utf-8", "replace")
        chunks = [data[i:i + STATUSTEXT_CHARS] for i in range(0, len(data), STATUSTEXT_CHARS)] or [b""]
        text_id = 0
        if len(chunks) > 1:
            self._text_id = self._text_id % 65535 + 1
            text_id = self._text_id
        for link_ in [link] if link is not None else self.links:
            for k, chunk in enumerate(chunks):
                self._answer(link_, partial(_send_statustext, severity=severity, text=chunk, text_id=text_id, seq=k), to)
            if len(chunks) > 1 and len(data) % STATUSTEXT_CHARS == 0:  # a last empty chunk ends the text
                self._answer(link_, partial(_send_statustext, severity=severity, text=b"", text_id=text_id,
                                            seq=len(chunks)), to)

    def _status_texts(self) -> None:
        core = self.core
        for tr in core.transitions[self._sent_transitions:]:
            sev = (M.MAV_SEVERITY_CRITICAL if tr["to"] == "Recovery" else M.MAV_SEVERITY_NOTICE if tr["to"] == "Hold"
                   else M.MAV_SEVERITY_INFO)
            self._status(f"{tr['from']} -> {tr['to']}: {tr['cause']}", sev, limited=False)
        self._sent_transitions = len(core.transitions)
        for ev in core.failsafe_events[self._sent_failsafes:]:
            sev = M.MAV_SEVERITY_CRITICAL if ev["action"] == "recovery" else M.MAV_SEVERITY_WARNING
            self._status(f"failsafe {ev['condition']}: {ev['action']}", sev, limited=False)
        self._sent_failsafes = len(core.failsafe_events)
        for r in core.refusals.since(self._sent_refusals):  # the cockpit's and the ground stations' alike
            self._status(f"{r['event']} refused: {', '.join(str(x) for x in r.get('reasons', []))}",
                         M.MAV_SEVERITY_WARNING)
        self._sent_refusals = core.refusals.total
        for ev in core.log_events[self._sent_log_events:]:  # the field log's trouble (a full disk), once
            self._status(log_failed_text(str(ev["error"])), M.MAV_SEVERITY_ERROR,
                         limited=False)
        self._sent_log_events = len(core.log_events)
        self._kill_switch_text(core.state.t)
        self._said_again(core.state.t)

    def _kill_switch_text(self, t: float) -> None:
        """While Recovery cannot reach Safe (``Core.safe_unreachable``), the cockpit's kill-switch alert
        at CRITICAL: when it starts, then every ``KILL_SWITCH_REPEAT_S``."""
        reasons = self.core.safe_unreachable
        if not reasons:
            self._kill_switch_said_t = -math.inf
        elif t - self._kill_switch_said_t >= KILL_SWITCH_REPEAT_S:
            self._kill_switch_said_t = t
            self._status(kill_switch_text(reasons, self.core.state.throttle_deg), M.MAV_SEVERITY_CRITICAL)

    # ------------------------------------------------------------ missions
    def _track_mission(self) -> None:
        core = self.core
        if core.mission_version != self._mission_version:
            self._mission_version = core.mission_version
            if core.mission is not None:
                self._mission = core.mission
                kept, self._kept_by_clear = self._kept_by_clear, None
                if kept is not None and not core.mission.waypoints:  # the route cleared: fence and home stay
                    self._mission = dataclasses.replace(core.mission, geofence=kept[0], home=kept[1])

    def _items(self, mission_type: int) -> list[Item]:
        if mission_type == MISSION:
            return mission_items(self._mission)
        if mission_type == FENCE:
            return fence_items(self._mission.geofence)
        return []

    def _on_request_list(self, link: GcsLink, msg: Any, t: float) -> None:
        mtype = getattr(msg, "mission_type", MISSION)
        n = len(self._items(mtype))
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        self._answer(link, lambda lk: lk.mav.mission_count_send(src[0], src[1], n, mtype), src)

    def _on_request_item(self, link: GcsLink, msg: Any, t: float) -> None:
        mtype = getattr(msg, "mission_type", MISSION)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        up = self._state[link.index].upload
        if up is not None:
            return  # a ground station mid-upload asks nothing of ours
        items = self._items(mtype)
        seq = msg.seq
        if not 0 <= seq < len(items):
            self._answer(link, lambda lk: lk.mav.mission_ack_send(src[0], src[1], M.MAV_MISSION_INVALID_SEQUENCE, mtype),
                         src)
            return
        it = items[seq]
        as_int = msg.get_type() == "MISSION_REQUEST_INT"
        current = 1 if seq == self._current_seq(items) else 0

        def send(lk: GcsLink) -> None:
            if as_int:
                lk.mav.mission_item_int_send(src[0], src[1], it.seq, it.frame, it.command, current, 1, *it.params,
                                             int(round(it.lat * 1e7)), int(round(it.lon * 1e7)), it.alt, mtype)
            else:
                lk.mav.mission_item_send(src[0], src[1], it.seq, it.frame, it.command, current, 1, *it.params,
                                         it.lat, it.lon, it.alt, mtype)
        self._answer(link, send, src)

    def _current_seq(self, items: list[Item]) -> int:
        return item_seq(items, self.core.supervisor.current_waypoint)

    def _mission_ack(self, link: GcsLink, src: tuple[int, int], result: int, mtype: int, why: str | None,
                     announce: bool = True) -> None:
        self._answer(link, lambda lk: lk.mav.mission_ack_send(src[0], src[1], result, mtype), src)
        name = M.enums["MAV_MISSION_RESULT"][result].name.removeprefix("MAV_MISSION_") \
            if result in M.enums["MAV_MISSION_RESULT"] else str(result)
        self._record_outcome(link, "MISSION_UPLOAD", name, why)
        if why and announce:
            self._status(why, M.MAV_SEVERITY_WARNING, link, src)

    def _on_count(self, link: GcsLink, msg: Any, t: float) -> None:
        mtype = getattr(msg, "mission_type", MISSION)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        st = self._state[link.index]
        state = self.core.supervisor.chart.active
        if mtype not in (MISSION, FENCE):
            self._mission_ack(link, src, M.MAV_MISSION_UNSUPPORTED, mtype,
                              "rally points are not supported" if mtype == RALLY else f"mission type {mtype}?")
        elif state not in REST_STATES:
            self._mission_ack(link, src, M.MAV_MISSION_DENIED, mtype,
                              f"mission refused: in {state} (load it in {' or '.join(REST_STATES)})")
        elif any(s.upload is not None for i, s in self._state.items() if i != link.index):
            self._mission_ack(link, src, M.MAV_MISSION_DENIED, mtype, "mission refused: another upload is under way")
        elif msg.count > MAX_ITEMS:
            self._mission_ack(link, src, M.MAV_MISSION_NO_SPACE, mtype, f"mission refused: over {MAX_ITEMS} items")
        elif msg.count == 0:
            self._load(link, src, mtype, [], t, clear=True)
        else:
            st.upload = _Upload(mtype, msg.count, src)
            self._ask_item(link, st.upload, t)

    def _ask_item(self, link: GcsLink, up: _Upload, t: float) -> None:
        seq = len(up.items)
        up.asked_t = t
        src = up.src
        if up.use_int:
            self._answer(link, lambda lk: lk.mav.mission_request_int_send(src[0], src[1], seq, up.mission_type), src)
        else:  # the ground station uploads MISSION_ITEM: asked the same way
            self._answer(link, lambda lk: lk.mav.mission_request_send(src[0], src[1], seq, up.mission_type), src)

    def _service_upload(self, link: GcsLink, t: float) -> None:
        up = self._state[link.index].upload
        if up is None or t - up.asked_t < ITEM_TIMEOUT_S:
            return
        if up.retries >= ITEM_RETRIES:
            self._state[link.index].upload = None
            self._mission_ack(link, up.src, M.MAV_MISSION_OPERATION_CANCELLED, up.mission_type,
                              f"mission upload timed out waiting for item {len(up.items)}")
            return
        up.retries += 1
        self._ask_item(link, up, t)

    def _on_item(self, link: GcsLink, msg: Any, t: float) -> None:
        st = self._state[link.index]
        up = st.upload
        if up is None:
            link.stats.errors["unexpected_mission_item"] += 1
            return
        mtype = getattr(msg, "mission_type", MISSION)
        if mtype != up.mission_type or msg.seq != len(up.items):
            link.stats.errors["mission_item_out_of_sequence"] += 1
            self._ask_item(link, up, t)
            return
        up.use_int = msg.get_type() == "MISSION_ITEM_INT"
        if up.use_int:
            lat, lon = msg.x / 1e7, msg.y / 1e7
        else:
            lat, lon = float(msg.x), float(msg.y)
        item = Item(msg.seq, msg.command, msg.frame, (msg.param1, msg.param2, msg.param3, msg.param4), lat, lon,
                    float(msg.z))
        try:
            check_item(item, mtype)
        except ItemError as exc:
            st.upload = None
            self._mission_ack(link, up.src, exc.result, mtype, f"mission refused: {exc}")
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._ask_item(link, up, t)
            return
        st.upload = None
        self._load(link, up.src, mtype, up.items, t)

    def _load(self, link: GcsLink, src: tuple[int, int], mtype: int, items: list[Item], t: float,
              clear: bool = False) -> None:
        """A whole upload (or a clear: of the route, which keeps the fence and home for the next route,
        or of ALL) checked as a ``.plan`` and posted as the ``mission`` event."""
        core = self.core
        source = f"MAVLink upload (link {link.index})"
        if clear and mtype in (MISSION, M.MAV_MISSION_TYPE_ALL):
            first = mission_items(self._mission)[0]  # home
            self._kept_by_clear = ((self._mission.geofence, (first.lat, first.lon) if first.lat or first.lon else None)
                                   if mtype == MISSION else None)
            core.post_event("mission", {"clear": True, "source": source}, origin=f"gcs link {link.index}")
            self._pending.append(_Pending(link, "mission", 0, ["mission"], core.supervisor.chart.active, src,
                                          core.refusals.total, core.mission_version, mtype))
            return
        current = self._mission
        if mtype == MISSION:  # item 0 is home's place, ignored as ArduPilot does: home stays the boat's
            home, route, fence = current.home, items[1:], fence_items(current.geofence)
        else:
            why = fence_polygons_ok(items)
            if why is not None:
                self._mission_ack(link, src, M.MAV_MISSION_INVALID, mtype, f"fence refused: {why}")
                return
            route, fence, home = mission_items(current)[1:], items, current.home
            if not current.waypoints:
                self._mission_ack(link, src, M.MAV_MISSION_DENIED, mtype, "fence refused: upload the route first")
                return
        text = plan_text(list(route), list(fence), home)
        try:
            core.post_mission_text(text, source, origin=f"gcs link {link.index}")
        except MissionError as exc:  # said in the client's item numbers, not the .plan's paths
            why = mavlink_refusal(exc.where, exc.message, list(route), list(fence))
            self._mission_ack(link, src, M.MAV_MISSION_INVALID, mtype, f"mission refused: {why}")
            return
        self._pending.append(_Pending(link, "mission", 0, ["mission"], core.supervisor.chart.active, src,
                                      core.refusals.total, core.mission_version, mtype))

    def _finish_mission(self, p: _Pending, reasons: list[str]) -> None:
        if self.core.mission_version > p.version_before:
            self._track_mission()
            self._mission_ack(p.link, p.src, M.MAV_MISSION_ACCEPTED, p.extra, None)
        else:
            self._kept_by_clear = None
            self._mission_ack(p.link, p.src, M.MAV_MISSION_DENIED, p.extra,
                              f"mission refused: {', '.join(reasons) or 'not taken'}", announce=not reasons)

    def _on_clear_all(self, link: GcsLink, msg: Any, t: float) -> None:
        mtype = getattr(msg, "mission_type", MISSION)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        state = self.core.supervisor.chart.active
        if state not in REST_STATES:
            self._mission_ack(link, src, M.MAV_MISSION_DENIED, mtype, f"mission clear refused: in {state}")
        elif mtype in (MISSION, M.MAV_MISSION_TYPE_ALL):  # ALL: the route, the fence (and no rally points)
            self._load(link, src, mtype, [], t, clear=True)
        elif mtype == FENCE:
            if not self._mission.waypoints:  # no route: the fence kept for the next one goes
                self._mission = dataclasses.replace(self._mission, geofence=())
                self._mission_ack(link, src, M.MAV_MISSION_ACCEPTED, mtype, None)
            else:
                self._load(link, src, FENCE, [], t)
        elif mtype == RALLY:
            self._mission_ack(link, src, M.MAV_MISSION_ACCEPTED, mtype, None)  # no rally points: nothing to clear
        else:
            self._mission_ack(link, src, M.MAV_MISSION_UNSUPPORTED, mtype, f"mission clear: type {mtype}?")

    def _on_set_current(self, link: GcsLink, msg: Any, t: float) -> None:
        self._set_current(link, (msg.get_srcSystem(), msg.get_srcComponent()), msg.seq, t, 0)

    def _set_current(self, link: GcsLink, src: tuple[int, int], seq: int, t: float, cmd: int) -> None:
        """The waypoint the guidance heads for.  Item 0 (home) is the route's first waypoint (as in
        ArduPilot, whose ``set_current_cmd(0)`` restarts the mission at item 1: MISSION_CURRENT then
        gives that waypoint's item).  The waypoint already current is answered and left alone: a
        retried request never resets the guidance."""
        index = waypoint_index(mission_items(self._mission), max(1, seq))
        if index is None:
            if cmd:
                self._refuse(link, src, cmd, M.MAV_RESULT_DENIED, f"set current: no waypoint at item {seq}")
            else:
                self._status(f"set current: no waypoint at item {seq}", M.MAV_SEVERITY_WARNING, link, src)
            return
        if index == self.core.supervisor.current_waypoint:
            # One MISSION_CURRENT a tick answers every repeat of it (as ArduPilot's queued message
            # does): a client resending on each answer (MAVSDK waiting for a seq it never gets)
            # then loops at the tick rate, not at the link's round trip.
            if (link, self._send_mission_current, src) not in self._answers:
                self._answer(link, self._send_mission_current, src)
            if cmd:
                self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED, "already current")
            return
        self.core.post_event("waypoint", {"index": index}, origin=f"gcs link {link.index}")
        self._pending.append(_Pending(link, "set_current", cmd, ["waypoint"], self.core.supervisor.chart.active, src,
                                      self.core.refusals.total))

    # ------------------------------------------------------------ parameters
    def _on_param_request_list(self, link: GcsLink, msg: Any, t: float) -> None:
        st = self._state[link.index]
        st.params_to_send = list(range(len(self.params)))
        st.params_for = (msg.get_srcSystem(), msg.get_srcComponent())

    def _on_param_request_read(self, link: GcsLink, msg: Any, t: float) -> None:
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        idx = msg.param_index
        if idx < 0:
            idx = self.params.index.get(_param_id(msg.param_id), -1)
        if 0 <= idx < len(self.params):
            self._answer(link, partial(self._send_param, idx=idx), src)
        else:
            link.stats.errors["unknown_param"] += 1
            what = (f"parameter index {msg.param_index} (0-{len(self.params) - 1})" if msg.param_index >= 0
                    else f"parameter {_param_id(msg.param_id)!r}")
            self._status(f"unknown {what}", M.MAV_SEVERITY_WARNING, link, src)

    def _on_param_set(self, link: GcsLink, msg: Any, t: float) -> None:
        name = _param_id(msg.param_id)
        param = self.params.by_name.get(name)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if param is None:
            link.stats.errors["unknown_param"] += 1
            self._status(f"unknown parameter {name!r}", M.MAV_SEVERITY_WARNING, link, src)
            self._outcome(link, f"PARAM_SET {name}", M.MAV_RESULT_DENIED, "unknown parameter")
            return
        idx = self.params.index[name]
        state = self.core.supervisor.chart.active
        why = None
        try:
            value = param.from_float(float(msg.param_value))
        except ValueError as exc:
            why = str(exc)
        if why is None and state not in REST_STATES:
            why = f"{name}: set only while disarmed ({' or '.join(REST_STATES)}), not in {state}"
        if why is not None:
            self._status(why, M.MAV_SEVERITY_WARNING, link, src)
            self._outcome(link, f"PARAM_SET {name}", M.MAV_RESULT_DENIED, why)
            self._answer(link, partial(self._send_param, idx=idx), src)
            return
        self.core.post_event("param", {"values": {param.key: value}, "source": f"MAVLink PARAM_SET {name}"},
                             origin=f"gcs link {link.index}")
        self._pending.append(_Pending(link, "param", 0, ["param"], state, src, self.core.refusals.total,
                                      self.core.params_version, idx))

    def _finish_param(self, p: _Pending, reasons: list[str]) -> None:
        name = self.params.params[p.extra].name
        if self.core.params_version > p.version_before:
            self._outcome(p.link, f"PARAM_SET {name}", M.MAV_RESULT_ACCEPTED, None)
            for link in self.links:  # every ground station learns the new value
                self._answer(link, partial(self._send_param, idx=p.extra), p.src if link is p.link else None)
        else:
            why = f"{name} refused: {', '.join(reasons) or 'not taken'}"  # the refusal's STATUSTEXT: _status_texts
            self._outcome(p.link, f"PARAM_SET {name}", M.MAV_RESULT_DENIED, why)
            self._answer(p.link, partial(self._send_param, idx=p.extra), p.src)

    def _send_param(self, link: GcsLink, idx: int) -> None:
        p = self.params.params[idx]
        link.mav.param_value_send(p.name.encode("ascii"), ParamTable.value(self.core.cfg, p), p.mav_type,
                                  len(self.params), idx)

    def _stream_params(self, link: GcsLink, t: float) -> None:
        st = self._state[link.index]
        todo = st.params_to_send
        n = 0
        with link.addressed_to(st.params_for):
            while todo and n < PARAMS_PER_TICK and link.may_send(t, 37):
                self._send_param(link, todo.pop(0))
                n += 1

    # ------------------------------------------------------------ telemetry
    def _set_interval(self, link: GcsLink, msg_id: int, interval_us: float) -> None:
        st = self._state[link.index]
        if interval_us < 0:
            st.intervals[msg_id] = None
        elif interval_us == 0:
            st.intervals[msg_id] = DEFAULT_INTERVALS_S.get(msg_id)
        else:
            st.intervals[msg_id] = max(0.01, interval_us * 1e-6)
        st.due.pop(msg_id, None)

    def _on_request_data_stream(self, link: GcsLink, msg: Any, t: float) -> None:
        groups = STREAM_GROUPS.keys() if msg.req_stream_id == M.MAV_DATA_STREAM_ALL else (msg.req_stream_id,)
        for g in groups:
            for msg_id in STREAM_GROUPS.get(g, ()):
                if not msg.start_stop or msg.req_message_rate <= 0:
                    self._set_interval(link, msg_id, -1)
                else:
                    self._set_interval(link, msg_id, 1e6 / msg.req_message_rate)

    def _request_message(self, link: GcsLink, src: tuple[int, int], cmd: int, msg_id: int) -> None:
        sender = self._senders().get(msg_id)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            sender = self._send_autopilot_version
        if sender is None:
            self._refuse(link, src, cmd, M.MAV_RESULT_UNSUPPORTED, f"message {msg_id}: not sent by this vehicle")
            return
        self._ack(link, src, cmd, M.MAV_RESULT_ACCEPTED, record=False)
        self._answer(link, sender, src)

    def _senders(self) -> dict[int, Callable[[GcsLink], None]]:
        return {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._send_heartbeat, M.MAVLINK_MSG_ID_SYS_STATUS: self._send_sys_status,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._send_gps_raw, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._send_position,
            M.MAVLINK_MSG_ID_ATTITUDE: self._send_attitude, M.MAVLINK_MSG_ID_VFR_HUD: self._send_vfr_hud,
            M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self._send_nav, M.MAVLINK_MSG_ID_MISSION_CURRENT:
            self._send_mission_current, M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._send_servo,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._send_home,
        }

    def _telemetry(self, link: GcsLink, t: float) -> None:
        st = self._state[link.index]
        senders = None
        for msg_id, interval in st.intervals.items():
            if interval is None:
                continue
            due = st.due.get(msg_id, 0.0)
            if t + 1e-9 < due:
                continue
            if msg_id != M.MAVLINK_MSG_ID_HEARTBEAT and not link.may_send(t, 60):
                continue  # the radio is full: this one waits for its next turn
            st.due[msg_id] = max(due + interval, t) if due else t + interval
            senders = senders or self._senders()
            sender = senders.get(msg_id)
            if sender is not None:
                sender(link)

    def _estimate(self) -> Any:
        return self.core.state.estimates.get(self.core.feed)

    def _latlon(self, x: float, y: float) -> tuple[int, int]:
        lat, lon = self.core.projection.to_latlon(x, y)
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def _send_heartbeat(self, link: GcsLink) -> None:
        sup = self.core.supervisor
        state = sup.chart.active
        mode = rover.rover_mode(state, sup.mode_name)
        link.mav.heartbeat_send(M.MAV_TYPE_SURFACE_BOAT, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                rover.base_mode(state, sup.armed, mode), mode, rover.system_status(state))

    def _send_sys_status(self, link: GcsLink) -> None:
        core = self.core
        t = core.state.t
        healthy = 0
        for name, bit in _PORT_BITS:
            port = getattr(core, name)
            if port.health.update(t) == "ok":
                healthy |= bit
        sup = core.supervisor
        try:  # PREARM_CHECK healthy: an arm now would pass (MAVSDK's health().is_armable reads this bit)
            if sup._inputs is not None and not _arm_failures(sup):
                healthy |= M.MAV_SYS_STATUS_PREARM_CHECK
        except Exception:  # noqa: BLE001 - before the first tick there is nothing to check
            pass
        log = core.log
        if log is not None and getattr(log, "error", None) is None:
            healthy |= M.MAV_SYS_STATUS_LOGGING
        present = SENSORS | (M.MAV_SYS_STATUS_GEOFENCE if sup.geofence is not None else 0)
        if sup.geofence is not None and "geofence" not in sup.failsafes.active:
            healthy |= M.MAV_SYS_STATUS_GEOFENCE
        cpu, wall = time.process_time(), time.monotonic()
        last_cpu, last_wall = self._cpu
        if last_wall is not None and wall > last_wall:
            self.load_permille = min(1000, int(1000 * (cpu - last_cpu) / (wall - last_wall)))
        self._cpu = (cpu, wall)
        errors = sum(sum(lk.stats.errors.values(), 0) for lk in self.links)
        enabled = present if log is not None else present & ~M.MAV_SYS_STATUS_LOGGING
        link.mav.sys_status_send(present, enabled, healthy & enabled, self.load_permille, 65535, -1, -1, 0,
                                 min(errors, 65535), 0, 0, 0, 0)

    def _send_gps_raw(self, link: GcsLink) -> None:
        fix = self.core.state.last_fix
        t_us = int(self.core.state.t * 1e6)
        if fix is None:
            link.mav.gps_raw_int_send(t_us, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 65535, 65535, 255)
            return
        hdop = 65535 if fix.hdop is None else min(65534, int(round(fix.hdop * 100)))
        est = self._estimate()
        vel, cog = 65535, 65535
        if est is not None:
            vx, vy = est.rates[0], est.rates[1]
            vel = min(65534, int(round(math.hypot(vx, vy) * 100)))
            cog = int(round(psi_to_compass_deg(math.atan2(vy, vx)) * 100)) % 36000
        link.mav.gps_raw_int_send(t_us, _FIX_TYPE.get(fix.fix_quality, M.GPS_FIX_TYPE_3D_FIX),
                                  int(round(fix.latitude_deg * 1e7)), int(round(fix.longitude_deg * 1e7)), 0, hdop,
                                  65535, vel, cog, 255 if fix.satellites is None else min(254, fix.satellites))

    def _send_position(self, link: GcsLink) -> None:
        est = self._estimate()
        if est is None or self.core.projection is None:
            return
        lat, lon = self._latlon(est.positions[0], est.positions[1])
        vx, vy = est.rates[0], est.rates[1]  # east, north
        hdg = int(round(psi_to_compass_deg(est.positions[2]) * 100)) % 36000 if self.core.heading.known else 65535
        link.mav.global_position_int_send(int(self.core.state.t * 1000) & 0xFFFFFFFF, lat, lon, 0, 0,
                                          _i16(vy * 100), _i16(vx * 100), 0, hdg)

    def _send_attitude(self, link: GcsLink) -> None:
        est = self._estimate()
        if est is None or not self.core.heading.known:  # no yaw to report (ATTITUDE has no 'unknown')
            return
        yaw = math.radians(psi_to_compass_deg(est.positions[2]))
        yaw = yaw - 2 * math.pi if yaw > math.pi else yaw
        link.mav.attitude_send(int(self.core.state.t * 1000) & 0xFFFFFFFF, 0.0, 0.0, yaw, 0.0, 0.0, -est.rates[2])

    def _send_vfr_hud(self, link: GcsLink) -> None:
        est = self._estimate()
        if not self.core.heading.known:  # its heading has no 'unknown' either; the speeds: GLOBAL_POSITION_INT
            return
        speed = math.hypot(est.rates[0], est.rates[1]) if est is not None else 0.0
        heading = int(round(psi_to_compass_deg(est.positions[2]))) % 360 if est is not None else 0
        env = self.core.cfg.supervisor.failsafe.envelope
        throttle = self.core.state.throttle_deg or 0.0
        pct = 0 if env.throttle_max_deg <= 0 else int(max(0.0, min(100.0, 100.0 * throttle / env.throttle_max_deg)))
        link.mav.vfr_hud_send(speed, speed, heading, pct, 0.0, 0.0)

    def _send_nav(self, link: GcsLink) -> None:
        core = self.core
        out = core.state.output
        est = self._estimate()
        sup = core.supervisor
        if out is None or est is None:
            return
        nav_bearing = int(round(psi_to_compass_deg(out.psi_d))) % 360 if out.psi_d is not None else 0
        wps = sup.path.waypoints
        k = sup.current_waypoint
        dist, target = 0, 0
        if 0 <= k < len(wps):
            dx, dy = wps[k].x - est.positions[0], wps[k].y - est.positions[1]
            dist = min(65535, int(round(math.hypot(dx, dy))))
            target = int(round(psi_to_compass_deg(math.atan2(dy, dx)))) % 360
        xtrack = out.guidance.cross_track_m if out.guidance is not None else 0.0
        aspd = (out.speed_d - out.speed) if out.speed_d is not None and out.speed is not None else 0.0
        link.mav.nav_controller_output_send(0.0, 0.0, _i16(nav_bearing), _i16(target), dist, 0.0, aspd,
                                            xtrack if math.isfinite(xtrack) else 0.0)

    def _send_mission_current(self, link: GcsLink) -> None:
        sup = self.core.supervisor
        items = mission_items(self._mission)
        state = sup.chart.active
        if not sup.path.waypoints:
            mstate = M.MISSION_STATE_NO_MISSION
        elif sup.mission_complete:
            mstate = M.MISSION_STATE_COMPLETE
        elif state in ("Tracking", "LosFixedThrottle") or state == "InitialHeading" and sup.mode_name == "tracking":
            mstate = M.MISSION_STATE_ACTIVE
        elif state == "Hold":
            mstate = M.MISSION_STATE_PAUSED
        else:
            mstate = M.MISSION_STATE_NOT_STARTED
        total = len(items) - 1 if len(items) > 1 else _UINT16_MAX  # without home; UINT16_MAX: no mission
        link.mav.mission_current_send(self._current_seq(items), total, mstate,
                                      1 if sup.mode_name == "tracking" else 0)

    def _send_servo(self, link: GcsLink) -> None:
        cmd = self.core.state.command  # servo 1 steering, servo 3 throttle (Rover's channels); 1500 us = 0 V

        def pwm(volts: float) -> int:
            return int(round(1500 + 50 * max(-10.0, min(10.0, volts))))
        link.mav.servo_output_raw_send(int(self.core.state.t * 1e6) & 0xFFFFFFFF, 0, pwm(cmd.steering_volts), 1500,
                                       pwm(cmd.throttle_volts), 1500, 1500, 1500, 1500, 1500)

    def _send_home(self, link: GcsLink) -> None:
        home = mission_items(self._mission)[0]
        link.mav.home_position_send(int(round(home.lat * 1e7)), int(round(home.lon * 1e7)), 0, 0.0, 0.0, 0.0,
                                    [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def _send_autopilot_version(self, link: GcsLink) -> None:
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        link.mav.autopilot_version_send(caps, _software_version(), 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0)


def _software_version() -> int:
    """The project's version (``boat-hil``'s) as AUTOPILOT_VERSION's ``flight_sw_version``: major,
    minor, patch, then FIRMWARE_VERSION_TYPE_DEV, a byte each (ArduPilot's layout); 0 when unknown."""
    try:
        from importlib.metadata import version

        parts = [int(x) for x in version("boat-hil").split(".")[:3]]
    except Exception:  # noqa: BLE001 - not installed, or not plain numbers
        return 0
    major, minor, patch = (parts + [0, 0, 0])[:3]
    return ((major & 0xFF) << 24 | (minor & 0xFF) << 16 | (patch & 0xFF) << 8
            | M.FIRMWARE_VERSION_TYPE_DEV)


def _arm_failures(sup: Any) -> list[str]:
    """The arming checks an arm now would fail.  In Safe the e-stop latch does not count: the arm
    itself clears it (a fresh arm after Recovery), unless the e-stop line is still held."""
    failed = sup.arming_failures()
    if sup.chart.in_state("Safe") and not sup._inputs.estop_line:
        failed = [f for f in failed if f != "estop_released"]
    return failed


def _send_statustext(link: GcsLink, *, severity: int, text: bytes, text_id: int, seq: int) -> None:
    link.mav.statustext_send(severity, text, text_id, seq)


def _took_effect(event: str, before: str, after: str) -> bool:
    """Whether the chart did what ``event`` asks (a mode or waypoint event: taken unless refused)."""
    if event == "arm":
        return after == "Armed"
    if event == "disarm":
        return after == "Idle"
    if event == "estop":
        return after in ("Recovery", "Safe")
    if event == "hold":
        return after == "Hold"
    if event in ("start", "resume"):
        return after != before
    return True


def _cmd_name(cmd: int) -> str:
    e = M.enums["MAV_CMD"]
    return e[cmd].name.removeprefix("MAV_CMD_") if cmd in e else str(cmd)


def _param_id(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def _whole(v: float) -> int | None:
    """A command's float parameter as the whole number it carries; None for NaN (MAVLink's 'unused'),
    an infinity or a fraction."""
    if not math.isfinite(v) or v != int(v):
        return None
    return int(v)


def _i16(v: float) -> int:
    return int(max(-32768, min(32767, round(v))))


_HANDLERS: dict[str, Callable[[MavlinkVehicle, GcsLink, Any, float], None]] = {
    "HEARTBEAT": MavlinkVehicle._on_heartbeat,
    "COMMAND_LONG": MavlinkVehicle._on_command,
    "COMMAND_INT": MavlinkVehicle._on_command,
    "SET_MODE": MavlinkVehicle._on_set_mode,
    "MISSION_REQUEST_LIST": MavlinkVehicle._on_request_list,
    "MISSION_REQUEST_INT": MavlinkVehicle._on_request_item,
    "MISSION_REQUEST": MavlinkVehicle._on_request_item,
    "MISSION_COUNT": MavlinkVehicle._on_count,
    "MISSION_ITEM_INT": MavlinkVehicle._on_item,
    "MISSION_ITEM": MavlinkVehicle._on_item,
    "MISSION_CLEAR_ALL": MavlinkVehicle._on_clear_all,
    "MISSION_SET_CURRENT": MavlinkVehicle._on_set_current,
    "PARAM_REQUEST_LIST": MavlinkVehicle._on_param_request_list,
    "PARAM_REQUEST_READ": MavlinkVehicle._on_param_request_read,
    "PARAM_SET": MavlinkVehicle._on_param_set,
    "REQUEST_DATA_STREAM": MavlinkVehicle._on_request_data_stream,
}
