"""The core: drivers -> observers -> supervisor -> controllers -> drivers, once per tick.

``Core`` is the cycle the loop runs (``hil.core.loop``).  It owns the ports, the
heading reference (integrated gyro), the observers and the supervisor, and
nothing else: it never reads the simulator's truth.  ``hil.core.ports.build_core``
puts it on its drivers: the boat's transports, the simulator's (``hil.sim.harness``)
or a field log's (``hil.record.replay``), the same codecs and drivers every time.

Operator events (arm, start, resume, mode, estop, reset, disarm) arrive through
``Core.post_event``; they are consumed at the next tick's update, so an e-stop
posted before a tick's read is acted on in that tick.  ``Core.snapshot`` is what
a UI (``hil.ui``) or any other client is shown: plain JSON-able data.

After a stall on the wall clock the observers propagate over the whole measured
gap, but the supervisor's controllers, profiles and reference models are given
at most ``CONTROL_DT_MAX_PERIODS`` periods a tick, so nothing jumps by the stall.

``safe_unreachable`` is the one definition of "Recovery cannot reach Safe" (the
encoders stale or the DAC silent: use the engine kill switch), read from the
snapshot's fields by the cockpit and from the ports' health by the core
(``Core.safe_unreachable``, said on the core's log and to the ground stations).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Callable, Collection, Mapping
from typing import TYPE_CHECKING, Any

from common.geo import UtmProjection
from common.history import History
from common.signals import EncoderAngles, GpsFix, GyroSample, ServoCommand
from drivers.gps import GpsSample
from drivers.gyro import GyroBiasEstimator
from hil.core.config import Config
from hil.core.configuration import ConfigError, with_values
from hil.core.estimation import Estimation, Observer
from hil.core.recording import Recorder, Write
from observers.common import ObserverEstimate
from observers.heading_reference import HeadingReference
from supervisor.controllers import RateEstimator
from supervisor.failsafe import AngleJumpDetector, Geofence, GpsJumpDetector
from supervisor.mission import LocalPath, Mission, MissionError
from supervisor.supervisor import Fix, Supervisor, SupervisorInputs, SupervisorOutput

if TYPE_CHECKING:
    from hil.core.ports import Ports

# The config's tables an operator may change while the core runs (at rest): controller gains,
# guidance, failsafe thresholds and the observers' channel gains (the ``param`` event).
RUNTIME_SETTABLE: tuple[str, ...] = (
    "supervisor.surge.", "supervisor.heading.", "supervisor.heading_reference.", "supervisor.throttle_smc.",
    "supervisor.steering_smc.", "supervisor.guidance.", "supervisor.steerage.", "supervisor.failsafe.",
    "observers.smo.xy.", "observers.smo.psi.", "observers.sto.xy.", "observers.sto.psi.",
)

# The largest dt (in nominal periods) the supervisor's control laws take in one tick: after a stall
# they move as if one or two ticks had passed, not the whole gap (a profile at 8 deg/s would jump 40
# deg after a 5 s stall).  Lockstep ticks are one period: unchanged.
CONTROL_DT_MAX_PERIODS = 2.0

# An operator transition's cause names its event ("operator start", "operator resume tracking"),
# except these: the word in the cause -> the event (Safe -> Armed, "operator re-arm", is an ``arm``).
_CAUSE_EVENTS: dict[str, str] = {"re-arm": "arm"}


def encoders_lost(health: Mapping[str, Mapping[str, object]], failsafes: Collection[str]) -> bool:
    """The throttle-arm / wheel angles come from encoders that are stale or failing (or the rule says
    so).  ``health``: by port, a ``Health.snapshot`` (``state``, ``error``); ``failsafes``: the active
    rules' names."""
    h = health.get("encoders") or {}
    return h.get("state") == "stale" or bool(h.get("error")) or "encoder_stale" in failsafes


def dac_lost(health: Mapping[str, Mapping[str, object]], failsafes: Collection[str]) -> bool:
    """The DAC node does not acknowledge the commands (its health stale or failing, or the rule says
    so): the commands to the servos are not arriving."""
    h = health.get("servo") or {}
    return h.get("state") == "stale" or bool(h.get("error")) or "dac_silent" in failsafes


def safe_unreachable(state: str | None, health: Mapping[str, Mapping[str, object]],
                     failsafes: Collection[str]) -> tuple[str, ...]:
    """Why Recovery cannot reach Safe ("encoders stale", "DAC silent"), or () when it can or the chart
    is not in Recovery: at 0 V the throttle arm stays where it is, and the engine's kill switch is the
    way out."""
    if state != "Recovery":
        return ()
    return tuple(why for why, lost in (("encoders stale", encoders_lost(health, failsafes)),
                                       ("DAC silent", dac_lost(health, failsafes))) if lost)


def kill_switch_text(reasons: Collection[str], throttle_deg: float | None) -> str:
    """What the operator is told while ``safe_unreachable`` gives ``reasons``: the cockpit's alert,
    the core's log line and the ground stations' STATUSTEXT."""
    held = f" HELD AT {throttle_deg:.0f} DEG" if throttle_deg is not None else " NOT AT NEUTRAL"
    why = " / ".join(r.upper() for r in reasons)
    return f"USE THE ENGINE KILL SWITCH: RECOVERY CANNOT REACH SAFE ({why}, THROTTLE ARM{held})"


@dataclass
class CoreState:
    """What the core knows at the end of a tick (read by metrics, the UI, the recorder)."""

    t: float = 0.0
    last_fix: GpsFix | None = None
    estimates: dict[str, ObserverEstimate] = field(default_factory=dict)
    output: SupervisorOutput | None = None
    command: ServoCommand = field(default_factory=ServoCommand.zero)
    throttle_deg: float | None = None
    steering_deg: float | None = None


class Core:
    """The boat's control stack as a read/update/write cycle."""

    def __init__(self, cfg: Config, path: LocalPath, ports: Ports, geofence: Geofence | None = None) -> None:
        if ports.gps is None or ports.gyro is None or ports.encoders is None or ports.servo is None:
            raise ValueError("the core needs all four ports: GPS, gyro, encoders and servo")
        self.cfg = cfg
        self.ports = ports
        self.gps, self.gyro, self.encoders, self.servo = ports.gps, ports.gyro, ports.encoders, ports.servo
        self.estimation = Estimation(cfg)
        self.feed = cfg.observers.feed_controllers
        self.supervisor = Supervisor(cfg.supervisor, path, geofence)
        fs = cfg.supervisor.failsafe
        self.gps_jumps = GpsJumpDetector(fs.gps_jump_m)
        self.encoder_jumps = AngleJumpDetector(fs.encoder_max_rate_deg_s, fs.encoder_jump_margin_deg,
                                               1.0 / cfg.drivers.encoders.rate_hz)
        self._gyro_max_rate = math.radians(fs.gyro_max_rate_deg_s)
        self._gps_rejects_seen = {"no_fix": 0, "low_quality": 0}
        self.gps_status = "ok"  # the receiver's latest word: "ok", "no_fix", "low_quality"
        # The tick's lateness (s): set by the loop (hil.core.loop.Loop) before each tick, plus what a
        # fault injection adds (hil.sim.faults); recorded, and replayed from the log.
        self.lateness_s = 0.0
        self.injected_lateness_s = 0.0
        self._control_dt_max = CONTROL_DT_MAX_PERIODS / cfg.loop.rate_hz
        self._nominal_period = 1.0 / cfg.loop.rate_hz
        # The loop's stalls on the wall clock (``hil.core.loop.Loop.on_stall``): how many, the last one.
        self.stalls = 0
        self.last_stall: tuple[float, int] = (0.0, 0)  # its length (s), the ticks it skipped
        # Why Recovery cannot reach Safe, as of the last update (``safe_unreachable``; () when it can).
        self.safe_unreachable: tuple[str, ...] = ()
        self.injected_geofence_breach = False
        self.bias = GyroBiasEstimator(cfg.drivers.gyro.bias_window_s)
        self.throttle_rate = RateEstimator()
        self.steering_rate = RateEstimator()
        self.state = CoreState(estimates=self.estimation.estimates)
        self.rest_bias_source: str | None = None  # how the bias the integration starts with was measured
        self.rest_bias: float | None = None
        self.transitions: list[dict[str, object]] = []
        self.failsafe_events: list[dict[str, object]] = []
        self.refusals: History[dict[str, Any]] = History()  # operator events refused, with reasons (bounded)
        self.heading_fits: list[dict[str, Any]] = []  # every initial-heading leg's fit, failed ones too
        self.faults: list[dict[str, object]] = []
        self.log_events: list[dict[str, object]] = []  # the field log's trouble (disk full...), once
        # Told the field log's trouble once, on the tick that sees it (t, error): the run's own line.
        self.on_log_error: Callable[[float, str], None] | None = None
        self._pending_events: list[str] = []  # the operator's (recorded as such, replayed)
        self._pending_args: dict[str, dict[str, Any]] = {}  # arguments of this tick's events (mode)
        self._pending_origins: dict[str, str] = {}  # who asked, when not the cockpit (a ground station)
        self.links_snapshot: Callable[[float], list[dict[str, Any]]] | None = None  # the ground-station links
        self.operator_link_expected = False  # a UI is attached: the presence failsafe watches it
        self.projection: UtmProjection | None = None  # the run's UTM zone (set by build_core)
        self.mission_version = 0  # counts the missions loaded while running (a UI redraws its map)
        self.params_version = 0  # counts the accepted ``param`` events
        self.mission: Mission | None = None  # the mission loaded while running (None: the run's own)
        self.operator_last_seen_t: float | None = None
        self._replayed_operator_age: tuple[float | None] | None = None  # replay: the recorded age
        self._internal_events: list[str] = []  # the core's own (a fault): not replayed, they recur
        self._log: Recorder | None = None  # set with the log property (its writers with it)
        self._write_tick: Write | None = None
        self._write_control: Write | None = None
        self._log_error_reported = False
        self._next_health_t = 0.0
        self._gps_samples: list[GpsSample] = []
        self._gyro_samples: list[GyroSample] = []
        self._encoder_samples: list[EncoderAngles] = []

    @property
    def heading(self) -> HeadingReference:
        return self.estimation.heading

    @property
    def observers(self) -> dict[str, Observer]:
        return self.estimation.observers

    @property
    def log(self) -> Recorder | None:
        return self._log

    @log.setter
    def log(self, log: Recorder | None) -> None:
        self._log = log
        self.estimation.log = log
        self._write_tick = log.writer("/tick") if log is not None else None
        self._write_control = log.writer("/control") if log is not None else None

    def post_event(self, name: str, args: dict[str, Any] | None = None, origin: str | None = None) -> None:
        """An operator action, consumed at the next tick's update.

        ``name`` is one of ``supervisor.supervisor.OPERATOR_EVENTS`` (arm, disarm, start, resume,
        hold, mode, estop, reset, ...); ``mode`` carries ``args`` (``{"mode": NAME, ...}``, see
        ``supervisor.modes``).  ``origin`` names who asked when it was not the cockpit (``"gcs link
        0"``): recorded with the event and given to the transition it causes.  Unknown names are
        refused by the supervisor and recorded as such."""
        self._pending_events.append(name)
        if args is not None:
            self._pending_args[name] = dict(args)
        if origin is not None:
            self._pending_origins[name] = origin

    def load_mission(self, path: str | Path) -> None:
        """The operator loads another mission (Idle or Safe only).  The file is read and checked now
        (``MissionError`` names what is wrong); it takes effect at the next tick as a ``mission``
        event carrying the plan's text, so the field log holds it and a replay loads it too."""
        self.post_mission_text(None, str(path), path=path)

    def post_mission_text(self, text: str | None, source: str, origin: str | None = None,
                          path: str | Path | None = None) -> None:
        """A mission as the text of a ``.plan`` (a file's, or a ground station's upload): checked now
        (``MissionError``: the parse, the chart at rest, the run's UTM zone), taken at the next tick."""
        from supervisor.mission import parse_plan, read_plan_text
        from supervisor.supervisor import MISSION_LOAD_STATES

        if path is not None:  # read once, never blocking (a pipe, a device: refused unread)
            text = read_plan_text(path)
        mission = parse_plan(text or "", str(path) if path is not None else source)
        if self.supervisor.chart.active not in MISSION_LOAD_STATES:
            raise MissionError(source, "load", f"a mission can be loaded in {' or '.join(MISSION_LOAD_STATES)} "
                               f"only, not in {self.supervisor.chart.active}")
        self._check_zone(mission, source)
        self.post_event("mission", {"source": source, "text": text or ""}, origin=origin)

    def _check_zone(self, mission: Mission, where: str) -> None:
        if self.projection is not None and mission.projection() != self.projection:
            raise MissionError(where, "waypoints", f"the mission is in UTM zone {mission.projection()}, the run "
                               f"in {self.projection}: start a new run for it")

    def _apply_mission(self, args: dict[str, Any] | None) -> None:
        """A ``mission`` event: the plan's text parsed and handed to the supervisor (refused and
        recorded if it does not parse, is in another UTM zone, or the chart is not at rest)."""
        from supervisor.mission import parse_plan

        if args and args.get("clear") is True:
            reason = self.supervisor.set_mission(LocalPath(()), None)
            if reason is not None:
                self._refuse("mission", reason)
            else:
                self.mission = Mission(waypoints=(), geofence=(), home=None, source=str(args.get("source", "clear")))
                self.mission_version += 1
            return
        try:
            if not args or not isinstance(args.get("text"), str):
                raise MissionError("mission event", "args", "a mission event needs the plan's text")
            mission = parse_plan(args["text"], str(args.get("source", "mission event")))
            self._check_zone(mission, str(args.get("source", "mission event")))
        except MissionError as exc:
            self._refuse("mission", str(exc))
            return
        assert self.projection is not None
        reason = self.supervisor.set_mission(mission.to_local(self.projection),
                                             build_geofence(self.cfg, mission, self.projection))
        if reason is not None:
            self._refuse("mission", reason)
        else:
            self.mission = mission
            self.mission_version += 1

    def _apply_params(self, args: dict[str, Any] | None) -> None:
        """A ``param`` event (``{"values": {dotted key: value}, "source": ...}``): other gains or
        thresholds, checked as the config file's are, taken only at rest (Idle, Safe) and only under
        ``RUNTIME_SETTABLE``; refused and recorded otherwise."""
        values = args.get("values") if args else None
        source = str(args.get("source", "param event")) if args else "param event"
        if not isinstance(values, dict) or not values:
            self._refuse("param", "a param event needs its values")
            return
        outside = [k for k in values if not str(k).startswith(RUNTIME_SETTABLE)]
        if outside:
            self._refuse("param", f"{outside[0]}: not settable while running (set it in the config file)")
            return
        try:
            cfg = with_values(self.cfg, values, source)
        except ConfigError as exc:
            self._refuse("param", str(exc))
            return
        reason = self.supervisor.set_params(cfg.supervisor)
        if reason is not None:
            self._refuse("param", reason)
            return
        self.estimation.set_observer_config(cfg)
        self.cfg = cfg
        fs = cfg.supervisor.failsafe
        self.gps_jumps.jump_m = fs.gps_jump_m
        self.encoder_jumps.max_rate, self.encoder_jumps.margin = fs.encoder_max_rate_deg_s, fs.encoder_jump_margin_deg
        self._gyro_max_rate = math.radians(fs.gyro_max_rate_deg_s)
        self.params_version += 1

    def _refuse(self, event: str, reason: str) -> None:
        """An operator event the core itself refused (a mission, a parameter), with its reason."""
        entry = {"t": round(self.state.t, 6), "event": event, "reasons": [reason]}
        self.refusals.append(entry)
        if self.log is not None:
            self.log.put("/events/refusal", self.state.t, entry)

    def operator_seen(self, t: float) -> None:
        """The operator's UI is alive (its heartbeat reached the core at time ``t``).  The first
        call turns the operator-presence failsafe on for the rest of the run."""
        self.operator_link_expected = True
        self.operator_last_seen_t = t

    # ---------------------------------------------------------------- cycle
    def set_lateness(self, lateness_s: float) -> None:
        """How late this tick started (``hil.core.loop.Loop.on_lateness``)."""
        self.lateness_s = lateness_s

    def note_stall(self, stall_s: float, skipped: int) -> None:
        """The loop stalled ``stall_s`` and skipped ``skipped`` ticks (``hil.core.loop.Loop.on_stall``)."""
        self.stalls += 1
        self.last_stall = (stall_s, skipped)

    def replay_tick_inputs(self, t: float, late_s: float, operator_age_s: float | None, geofence_breach: bool) -> None:
        """A replayed tick's inputs that are not in the raw traffic (``hil.record.replay``): its lateness,
        the operator's link age, an injected geofence breach, as recorded in its /tick."""
        self.lateness_s, self.injected_lateness_s = late_s, 0.0
        self.operator_link_expected = operator_age_s is not None
        self._replayed_operator_age = (operator_age_s,)  # as recorded, bit for bit
        self.injected_geofence_breach = geofence_breach

    def operator_age_s(self, t: float) -> float | None:
        """Seconds since the operator's UI was last heard, or None when no UI is attached."""
        if self._replayed_operator_age is not None:
            return self._replayed_operator_age[0]
        if not self.operator_link_expected or self.operator_last_seen_t is None:
            return None
        return t - self.operator_last_seen_t

    @property
    def gps_samples(self) -> list[GpsSample]:
        """The GPS samples this tick's ``read`` took (fixes, velocities, headings)."""
        return self._gps_samples

    def read(self, t: float, period: float) -> None:
        self.ports.tick.now = t
        if self._write_tick is not None:  # the measured period, as the loop gave it (a replay feeds it back)
            self._write_tick(t, period, self.lateness_s + self.injected_lateness_s,
                             self.operator_age_s(t) if self.operator_link_expected else None,
                             self.injected_geofence_breach)
        self._gps_samples = self.gps.read(t)
        self._gyro_samples = self.gyro.read(t)
        self._encoder_samples = self.encoders.read(t)

    def update(self, t: float, period: float) -> None:
        st = self.state
        st.t = t
        new_fixes: list[Fix] = []
        in_armed = self.supervisor.chart.active == "Armed"
        at_rest = in_armed and not self.bias.ready  # the bias window (Armed, until the bias is measured)
        previous = st.estimates.get(self.feed)
        velocity = (previous.rates[0], previous.rates[1]) if previous is not None else None
        for fix in self.estimation.take_gps(t, self._gps_samples, at_rest=at_rest):
            st.last_fix = fix
            new_fixes.append(Fix(t, fix.x, fix.y))
            self.gps_jumps.add(t, fix.x, fix.y, velocity)
        self._update_gps_status(bool(new_fixes))
        gyro_implausible = any(abs(g.yaw_rate) > self._gyro_max_rate for g in self._gyro_samples)
        encoder_implausible = False
        rest_samples = 0
        if in_armed:
            for g in self._gyro_samples:
                if self.bias.ready:
                    break
                self.bias.add(g)
                rest_samples += 1
        self.estimation.take_gyro(t, self._gyro_samples, at_rest=rest_samples)
        for e in self._encoder_samples:
            st.throttle_deg = e.throttle_deg
            st.steering_deg = e.steering_deg
            self.throttle_rate.update(e.t, e.throttle_deg)
            self.steering_rate.update(e.t, e.steering_deg)
            if self.encoder_jumps.add(e.t, e.throttle_deg, e.steering_deg, e.sequence):
                encoder_implausible = True

        # Observers: all run on the same measurements (X, Y from GPS, psi from the gyro), over the
        # measured period: they propagate over a stall's whole gap.
        est = self.estimation.step_observers(t, period).get(self.feed)

        operator_events = list(self._pending_events)
        event_args = self._pending_args
        origins = self._pending_origins
        events = frozenset(operator_events + self._internal_events)
        self._pending_events.clear()
        self._pending_args = {}
        self._pending_origins = {}
        self._internal_events.clear()
        if "mission" in events:
            self._apply_mission(event_args.get("mission"))
        if "param" in events:
            self._apply_params(event_args.get("param"))
        inputs = SupervisorInputs(
            t=t,
            # Capped: the profiles, the SMCs (arm and wheel, surge, heading), the heading reference
            # model, the guidance's drift integrator and the speed ramps move at most the cap a tick.
            dt=min(period, self._control_dt_max),
            events=events,
            position=(est.positions[0], est.positions[1]) if est else None,
            velocity=(est.rates[0], est.rates[1]) if est else None,
            psi=est.positions[2] if est else None,
            psi_rate=est.rates[2] if est else None,
            psi_rel=self.heading.psi_rel,
            new_fixes=tuple(new_fixes),
            throttle_deg=st.throttle_deg,
            throttle_rate=self.throttle_rate.rate,
            steering_deg=st.steering_deg,
            steering_rate=self.steering_rate.rate,
            gps_age_s=self.gps.health.age(t),
            gyro_age_s=self.gyro.health.age(t),
            encoder_age_s=self.encoders.health.age(t),
            bias_ready=self.bias.ready,
            event_args=event_args,
            gps_status=self.gps_status,
            gps_glitch_age_s=self.gps_jumps.age(t),
            gyro_implausible=gyro_implausible,
            encoder_implausible=encoder_implausible,
            dac_ack_age_s=self.servo.ack_age(t),
            estop_line=self.servo.estop_input,
            operator_age_s=self.operator_age_s(t),
            # Late against this tick's deadline, or the gap since the last tick beyond a period: a
            # stall inside the last tick starts this one on time, after the deadlines it skipped.
            lateness_s=max(self.lateness_s + self.injected_lateness_s, period - self._nominal_period),
            heading_known=self.heading.known,
            geofence_breach=self.injected_geofence_breach,
        )
        out = self.supervisor.step(inputs)
        st.output = out
        st.command = out.command
        if out.transition is not None:
            tr = out.transition
            self.transitions.append({"t": round(tr.t, 6), "from": tr.source, "to": tr.target, "cause": tr.cause})
            word = tr.cause.split()[1] if tr.cause.startswith("operator ") else None
            event = (_CAUSE_EVENTS.get(word, word) if word is not None
                     else "estop" if tr.target == "Recovery" and "estop" in events else None)
            origin = origins.get(event) if event is not None else None
            if origin is not None:
                self.transitions[-1]["origin"] = origin
            if tr.target == "Armed":
                self.bias.reset()
                self.heading.clear_rest()
                self.heading.forget_if_gapped()
            elif tr.source == "Armed" and tr.target != "Idle":
                # The boat starts moving (the leg, or a mode that needs no leg): the gyro's integration
                # starts here, from the bias at rest: against HDT when the GPS is a compass, else the
                # mean rate at rest.
                hdt_bias = self.heading.rest_bias_hdt(self.cfg.drivers.gyro.bias_window_s)
                self.rest_bias_source = "hdt" if hdt_bias is not None else "mean_rate"
                self.rest_bias = hdt_bias if hdt_bias is not None else (self.bias.bias or 0.0)
                self.heading.start(self.rest_bias)
        for ev in out.failsafe_events:
            self.failsafe_events.append({"t": round(ev.t, 6), "condition": ev.condition, "action": ev.action})
        self.refusals.extend(out.refusals)
        if out.heading_fit is not None:
            f = out.heading_fit
            self.heading_fits.append({"t": round(t, 6), "heading_deg": round(math.degrees(f.heading), 4)
                                      if math.isfinite(f.heading) else None, "n": f.n,
                                      "distance_m": round(f.distance_m, 3), "residual_rms_m": round(f.residual_rms_m, 4)
                                      if math.isfinite(f.residual_rms_m) else None,
                                      "failed_checks": list(f.failed_checks),
                                      "leg_heading_rms_deg": None if self.supervisor.leg_heading_rms_deg is None
                                      else round(self.supervisor.leg_heading_rms_deg, 4),
                                      "rough_water": self.supervisor.rough_water})
        if out.initial_psi_offset is not None:
            self.estimation.set_initial_heading(out.initial_psi_offset)
        state = self.supervisor.chart.active
        self.safe_unreachable = () if state != "Recovery" else safe_unreachable(  # (the health read in Recovery only)
            state, {"encoders": self.encoders.health.snapshot(t), "servo": self.servo.health.snapshot(t)},
            self.supervisor.failsafes.active)

        if self.log is not None:
            self._record(t, operator_events, event_args, origins)

    def _update_gps_status(self, got_fix: bool) -> None:
        """The receiver's latest word on its fix, from the decoder's reject counters: a fix accepted
        this tick is "ok"; a GGA/RMC saying "no fix" or one rejected for quality/HDOP sets the status
        until the next accepted fix."""
        rejected = self.gps.health.rejected
        seen = self._gps_rejects_seen
        for reason in ("no_fix", "low_quality"):
            n = rejected.get(reason, 0)
            if n != seen[reason]:
                seen[reason] = n
                if not got_fix:
                    self.gps_status = reason
        if got_fix:
            self.gps_status = "ok"

    def _record(self, t: float, operator_events: list[str], event_args: dict[str, dict[str, Any]],
                origins: dict[str, str]) -> None:
        """This tick's derived signals and events, into the field log (``hil.record.field_log`` topics)."""
        log, st = self.log, self.state
        assert log is not None
        if operator_events:
            entry: dict[str, Any] = {"t": t, "events": operator_events}
            if event_args:
                entry["args"] = event_args
            if origins:
                entry["origins"] = origins
            log.put("/events/operator", t, entry)
        for refusal in st.output.refusals if st.output is not None else ():
            log.put("/events/refusal", t, refusal)
        out = st.output
        if out is not None:
            g = out.guidance
            assert self._write_control is not None
            self._write_control(
                t, out.command.throttle_volts, out.command.steering_volts, st.throttle_deg, st.steering_deg,
                out.throttle_setpoint_deg, out.steering_setpoint_deg, out.psi_d, out.speed, out.speed_d,
                g.psi_d if g else None, g.cross_track_m if g else None, g.along_track_m if g else None,
                g.segment if g else None, g.complete if g else None, g.crab if g else None,
                g.drift[0] if g else None, g.drift[1] if g else None, self.heading.psi_rel, self.heading.known,
                out.initial_psi_offset is not None, out.state)
            if out.transition is not None:
                log.put("/events/transition", t, self.transitions[-1])
            for ev in out.failsafe_events:
                log.put("/events/failsafe", t, {"t": round(ev.t, 6), "condition": ev.condition, "action": ev.action})
            if out.heading_fit is not None:
                f = out.heading_fit
                log.put("/events/heading_fit", t, {
                    "t": t, "heading": f.heading, "n": f.n, "distance_m": f.distance_m,
                    "residual_rms_m": f.residual_rms_m, "failed_checks": list(f.failed_checks),
                    "psi_offset": out.initial_psi_offset,
                    "leg_heading_rms_deg": self.supervisor.leg_heading_rms_deg, "rough_water": self.supervisor.rough_water,
                })
        if t >= self._next_health_t:
            self._next_health_t = t + 1.0
            log.put("/health", t, {"t": t, **self.health_snapshot(t)})
        self.note_log_error(t, getattr(log, "error", None))

    def note_log_error(self, t: float, error: str | None) -> None:
        """The field log's trouble in ``log_events``, once: on the first tick that sees it, else
        when the log is closed (a writer that fails on its first write may say so only then)."""
        if error is not None and not self._log_error_reported:
            self._log_error_reported = True
            self.log_events.append({"t": round(t, 6), "error": error})
            if self.on_log_error is not None:
                self.on_log_error(t, error)

    def snapshot(self, t: float) -> dict[str, Any]:
        """What the operator is shown at time ``t``: plain JSON-able data (``hil.ui`` sends it over
        its socket).  ``None`` for anything not measured yet; ages in seconds (``None`` if never).

        Keys: ``t``; ``state`` (the chart's active leaf), ``mode`` (the selected control mode),
        ``rough_water`` (the supervisor's rough-water profile is in force),
        ``armed``; ``available`` (the operator events the chart can take now); ``refused`` (the
        failed checks of the last refused arm, or of a refused mode change); ``failsafes``
        (active rule -> action); ``command`` (servo volts); ``throttle_deg``/``steering_deg`` and
        their setpoints; ``envelope``; ``gps`` (the last accepted fix: x, y, lat, lon, fix_quality,
        satellites, hdop, t); ``gps_status`` (the receiver's latest word: "ok", "no_fix", "low_quality",
        so a lost fix shows while ``gps`` still holds the last good one); ``measured`` (x, y from the GPS, psi from the heading reference);
        ``estimates`` (per observer: x, y, psi, vx, vy, r); ``guidance`` (psi_d, speed, speed_d,
        cross_track_m, segment); ``heading_known``; ``health`` (per port); ``operator_age_s``;
        ``transitions`` / ``failsafe_events`` (counts: read the lists for the new ones)."""
        st, sup = self.state, self.supervisor
        out = st.output
        fix = st.last_fix
        env = self.cfg.supervisor.failsafe.envelope
        estimates = {
            name: {"x": e.positions[0], "y": e.positions[1], "psi": e.positions[2],
                   "vx": e.rates[0], "vy": e.rates[1], "r": e.rates[2]}
            for name, e in st.estimates.items()
        }
        return {
            "t": t,
            "state": sup.chart.active,
            "mode": sup.mode_name,
            "rough_water": sup.rough_water,
            "armed": sup.armed,
            "available": list(sup.available_events()),
            "refused": list(sup.refused),
            "failsafes": {name: action.name.lower() for name, action in sup.failsafes.active.items()},
            "command": {"throttle_volts": st.command.throttle_volts, "steering_volts": st.command.steering_volts},
            "throttle_deg": st.throttle_deg,
            "steering_deg": st.steering_deg,
            "throttle_setpoint_deg": out.throttle_setpoint_deg if out else None,
            "steering_setpoint_deg": out.steering_setpoint_deg if out else None,
            "envelope": {"throttle_min_deg": env.throttle_min_deg, "throttle_max_deg": env.throttle_max_deg,
                         "steering_min_deg": env.steering_min_deg, "steering_max_deg": env.steering_max_deg},
            "gps_status": self.gps_status,
            "gps": None if fix is None else {
                "t": fix.t, "x": fix.x, "y": fix.y, "lat": fix.latitude_deg, "lon": fix.longitude_deg,
                "fix_quality": fix.fix_quality, "satellites": fix.satellites, "hdop": fix.hdop},
            "measured": {"x": fix.x if fix else None, "y": fix.y if fix else None,
                         "psi": self.heading.psi if self.heading.known else None},
            "estimates": estimates,
            "guidance": None if out is None else {
                "psi_d": out.psi_d, "speed": out.speed, "speed_d": out.speed_d,
                "cross_track_m": out.guidance.cross_track_m if out.guidance else None,
                "segment": out.guidance.segment if out.guidance else None},
            "heading_known": self.heading.known,
            "health": self.health_snapshot(t),
            "operator_age_s": None if self.operator_last_seen_t is None else t - self.operator_last_seen_t,
            "transitions": len(self.transitions),
            "failsafe_events": len(self.failsafe_events),
            "log_error": str(self.log_events[0]["error"]) if self.log_events else None,
            "gcs": self.links_snapshot(t) if self.links_snapshot is not None else [],
        }

    def mission_snapshot(self) -> dict[str, Any]:
        """The mission in the local frame, for a map: waypoints (x, y, acceptance radius), the
        planned path the guidance follows ([x, y] points, ``Supervisor.planned_path``; None on the
        polyline) and the geofence polygon (x, y vertices) if any."""
        sup = self.supervisor
        plan = sup.planned_path
        return {
            "waypoints": [[w.x, w.y, w.acceptance_radius_m] for w in sup.path.waypoints],
            "planned_path": None if plan is None else [[round(x, 2), round(y, 2)] for x, y in plan.points()],
            "geofence": None if sup.geofence is None else [
                {"vertices": [list(v) for v in vertices], "inclusion": inclusion}
                for vertices, inclusion in sup.geofence.polygons],
        }

    def health_snapshot(self, t: float) -> dict[str, object]:
        return {name: port.health.snapshot(t) for name, port in
                (("gps", self.gps), ("gyro", self.gyro), ("encoders", self.encoders), ("servo", self.servo))}

    def write(self, t: float, period: float) -> None:
        self.ports.tick.now = t
        self.servo.write(t, self.state.command)

    def fault(self, t: float, exc: BaseException) -> None:
        """An exception escaped the cycle: 0 V on both servos now, and record what happened."""
        self.state.command = ServoCommand.zero()
        self.faults.append({"t": round(t, 6), "error": f"{type(exc).__name__}: {exc}"})
        if self.log is not None:
            self.log.put("/events/fault", t, self.faults[-1])
        self._internal_events.append("fault")  # the supervisor latches Recovery (throttle back to neutral)
        try:
            self.servo.safe(t)
        except Exception as send_exc:  # the bus itself is failing; the DAC watchdog zeroes the outputs
            self.faults.append({"t": round(t, 6), "error": f"safe command not sent: {send_exc}"})

    def close(self) -> None:
        """Actuators safe first, then the ports."""
        try:
            self.servo.safe(self.state.t)
        finally:
            self.ports.close()


def build_geofence(cfg: Config, mission: Mission, projection: UtmProjection) -> Geofence | None:
    """The geofence in the local frame: the mission's polygons and/or the config's (an inclusion fence)."""
    source = cfg.supervisor.geofence_source
    polygons: list[tuple[tuple[tuple[float, float], ...], bool]] = []
    if source in ("mission", "both"):
        polygons += [(poly.to_local(projection), poly.inclusion) for poly in mission.geofence]
    if source in ("config", "both") and cfg.supervisor.geofence_polygon:
        polygons.append((tuple(projection.to_xy(lat, lon) for lat, lon in cfg.supervisor.geofence_polygon), True))
    return Geofence(tuple(polygons)) if polygons else None
