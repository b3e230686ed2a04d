"""Failsafe rules as a table: condition -> action, ranked by severity (PX4 commander's model).

Each rule names a condition (evaluated on ``FailsafeInputs``, the time passed
in), the action it asks for, how long the condition must hold before it acts
(``hold_s``, debouncing) and how long it must be clear before the rule releases
(``clear_s``).  The most severe active action wins:

* ``WARN``: shown and recorded, nothing else changes;
* ``HOLD``: coast (the chart's Hold state: throttle arm to neutral slowly on the
  recovery profile, steering held where it is); the operator resumes when the
  condition has cleared;
* ``RECOVERY``: Sec. 4.1.1's shutdown: throttle arm to neutral on the
  user-defined velocity profile, 0 V on the steering, then Safe.  Recovery is
  latched by the chart: a rule that clears does not bring the boat out of it,
  only the operator re-arming from Safe does.

The table (``RULES``; thresholds in ``FailsafeParams``, from the config):

=====================  ========  =====================================================
rule                   action    condition
=====================  ========  =====================================================
estop                  RECOVERY  e-stop from the UI key, the remote command (``hil estop``)
                                 or the hardware input line (DAC_STATUS.estop_input)
software_fault         RECOVERY  an exception escaped the control cycle
throttle_envelope      RECOVERY  throttle arm outside [theta_min, theta_max] (Secs. 4.1.1, 4.1.4)
steering_envelope      RECOVERY  steering wheel outside [theta_min, theta_max] (Secs. 4.1.1, 4.1.4)
dac_silent             RECOVERY  no DAC_STATUS acknowledging the commands for ``dac_ack_timeout_s``
                                 (evaluated in Recovery too: recorded, the kill switch shown)
encoder_stale          RECOVERY  no encoder frame for ``encoder_stale_s``
encoder_implausible    RECOVERY  an angle step faster than the servo can move
servo_stalled          RECOVERY  an axis driven with at least ``servo_stall_volts`` that does not
                                 move (``servo_stall_rate_deg_s``) for ``servo_stall_hold_s`` (seized)
gyro_stale             RECOVERY  no gyro sample for ``gyro_stale_s``
gyro_implausible       RECOVERY  a yaw rate beyond ``gyro_max_rate_deg_s``
gps_lost               RECOVERY  no accepted fix for ``gps_lost_s``
operator_lost          RECOVERY  no heartbeat from the operator's UI for ``operator_timeout_s``
geofence               RECOVERY  the boat's position outside the geofence
loop_overrun           RECOVERY  ticks late by more than ``loop_overrun_s`` for ``loop_overrun_hold_s``
                                 (at once for one tick late by more than ``loop_stall_s``: a stall)
gps_stale              HOLD      no accepted fix for ``gps_stale_s``
gps_fix_lost           HOLD      the receiver reports no fix (GGA quality 0, RMC status V)
gps_quality            HOLD      fixes rejected for quality below / HDOP above the configured limits
gps_glitch             HOLD      a position jump beyond what the boat can do (``gps_jump_m``)
loop_late              WARN      a tick late by more than ``loop_late_s``
=====================  ========  =====================================================

The rules on sensors, the operator and the loop apply while the boat is armed
(``armed``: an Operating state but Idle); e-stop, software fault and the
envelopes apply always.  Recovery drives the servos too (the throttle arm to
neutral) but is not armed: there only ``dac_silent`` applies as well
(``in_recovery``), since a DAC node that does not acknowledge means the commands
bringing the throttle to neutral are not arriving and Recovery cannot reach Safe:
the event is recorded and the operator told to use the kill switch (the chart
is already in Recovery, so no action changes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Callable


class Action(IntEnum):
    NONE = 0
    WARN = 1
    HOLD = 2
    RECOVERY = 3


@dataclass(frozen=True, slots=True)
class EnvelopeParams:
    """Safe operating envelopes (deg) of Secs. 4.1.1 and 4.1.4: [theta_min, theta_max] per axis."""

    throttle_min_deg: float = -20.0  # throttle arm's theta_min; must be below neutral (0)
    throttle_max_deg: float = 57.0  # throttle arm's theta_max; must be above neutral (0)
    steering_min_deg: float = -130.0  # steering wheel's theta_min
    steering_max_deg: float = 130.0  # steering wheel's theta_max

    def validate(self) -> str | None:
        if self.throttle_min_deg >= self.throttle_max_deg or self.steering_min_deg >= self.steering_max_deg:
            return "each envelope needs min below max"
        if not (self.throttle_min_deg < 0.0 < self.throttle_max_deg):
            return "the throttle envelope must contain neutral (0 deg)"
        return None


@dataclass(frozen=True, slots=True)
class FailsafeParams:
    gps_stale_s: float = field(default=1.0, metadata={"range": (0.05, 60.0)})
    gps_lost_s: float = field(default=5.0, metadata={"range": (0.1, 600.0)})
    gps_quality_hold_s: float = field(default=0.5, metadata={"range": (0.0, 60.0)})
    # A fix further than this from where the last one and the estimated velocity put the boat.
    # The simulated receiver's multipath spikes reach 8 m; at 10 Hz the boat moves < 1 m a fix.
    gps_jump_m: float = field(default=15.0, metadata={"range": (1.0, 10000.0)})
    gps_glitch_window_s: float = field(default=2.0, metadata={"range": (0.0, 60.0)})
    gyro_stale_s: float = field(default=0.2, metadata={"range": (0.01, 60.0)})
    gyro_max_rate_deg_s: float = field(default=100.0, metadata={"range": (1.0, 2000.0)})
    encoder_stale_s: float = field(default=0.2, metadata={"range": (0.01, 60.0)})
    # The servos' no-load speed is about 100 deg/s: a faster step between two frames is not motion.
    encoder_max_rate_deg_s: float = field(default=250.0, metadata={"range": (1.0, 1e5)})
    # Added to encoder_max_rate_deg_s x the frame interval: the largest step not counted as a jump.
    encoder_jump_margin_deg: float = field(default=1.0, metadata={"range": (0.0, 360.0)})
    # A seized servo: driven hard (static friction is about 0.65 V worth of torque) and not moving.
    servo_stall_volts: float = field(default=3.0, metadata={"range": (0.1, 10.0)})
    servo_stall_rate_deg_s: float = field(default=0.5, metadata={"range": (0.0, 100.0)})
    servo_stall_hold_s: float = field(default=0.5, metadata={"range": (0.0, 60.0)})
    dac_ack_timeout_s: float = field(default=0.25, metadata={"range": (0.01, 60.0)})
    operator_timeout_s: float = field(default=3.0, metadata={"range": (0.1, 600.0)})
    loop_late_s: float = field(default=0.01, metadata={"range": (0.0, 10.0)})
    loop_overrun_s: float = field(default=0.05, metadata={"range": (0.0, 10.0)})
    loop_overrun_hold_s: float = field(default=0.02, metadata={"range": (0.0, 10.0)})
    # One tick this late is loop_overrun at once (a stall: the DAC node's 200 ms watchdog has cut the outputs)
    loop_stall_s: float = field(default=0.2, metadata={"range": (0.0, 10.0)})
    envelope_hold_s: float = field(default=0.0, metadata={"range": (0.0, 10.0)})
    envelope: EnvelopeParams = field(default_factory=EnvelopeParams)


# A plain class, not a dataclass: built once a tick, and mypyc compiles a class's own __init__
# (supervisor.supervisor.SupervisorInputs says what that saves).  Never mutated.
class FailsafeInputs:
    t: float
    estop: bool
    throttle_deg: float | None
    steering_deg: float | None
    gps_age_s: float
    gyro_age_s: float
    encoder_age_s: float
    armed: bool  # the rules on sensors apply once the boat is armed
    in_recovery: bool  # dac_silent applies in Recovery too (the commands to neutral must arrive)
    software_fault: bool  # an exception escaped the control cycle
    gps_status: str  # "ok", "no_fix" (receiver has none), "low_quality" (quality / HDOP rejected)
    gps_glitch_age_s: float  # since the last position jump
    gyro_implausible: bool
    encoder_implausible: bool
    servo_stalled: bool  # an axis driven with >= servo_stall_volts is not moving
    dac_ack_age_s: float
    operator_age_s: float | None  # None: no operator link to watch
    outside_geofence: bool
    lateness_s: float

    def __init__(
        self, *, t: float, estop: bool, throttle_deg: float | None, steering_deg: float | None,
        gps_age_s: float, gyro_age_s: float, encoder_age_s: float, armed: bool, software_fault: bool = False,
        gps_status: str = "ok", gps_glitch_age_s: float = float("inf"), gyro_implausible: bool = False,
        encoder_implausible: bool = False, servo_stalled: bool = False, dac_ack_age_s: float = 0.0,
        operator_age_s: float | None = None, outside_geofence: bool = False, lateness_s: float = 0.0,
        in_recovery: bool = False,
    ) -> None:
        self.t = t
        self.estop = estop
        self.throttle_deg = throttle_deg
        self.steering_deg = steering_deg
        self.gps_age_s = gps_age_s
        self.gyro_age_s = gyro_age_s
        self.encoder_age_s = encoder_age_s
        self.armed = armed
        self.in_recovery = in_recovery
        self.software_fault = software_fault
        self.gps_status = gps_status
        self.gps_glitch_age_s = gps_glitch_age_s
        self.gyro_implausible = gyro_implausible
        self.encoder_implausible = encoder_implausible
        self.servo_stalled = servo_stalled
        self.dac_ack_age_s = dac_ack_age_s
        self.operator_age_s = operator_age_s
        self.outside_geofence = outside_geofence
        self.lateness_s = lateness_s


@dataclass(frozen=True, slots=True)
class Rule:
    name: str
    action: Action
    condition: Callable[[FailsafeInputs, FailsafeParams], bool]
    hold_s: Callable[[FailsafeParams], float] = lambda p: 0.0
    clear_s: float = 1.0
    doc: str = ""
    # How long the condition had been true already when a tick first sees it (None: from that tick)
    true_for_s: Callable[[FailsafeInputs, FailsafeParams], float] | None = None


def _outside(value: float | None, lo: float, hi: float) -> bool:
    return value is not None and not (lo <= value <= hi)


RULES: tuple[Rule, ...] = (
    Rule("estop", Action.RECOVERY, lambda i, p: i.estop, doc="operator e-stop (UI key, hardware line, remote)"),
    Rule("software_fault", Action.RECOVERY, lambda i, p: i.software_fault, doc="an exception in the control cycle"),
    Rule(
        "throttle_envelope",
        Action.RECOVERY,
        lambda i, p: _outside(i.throttle_deg, p.envelope.throttle_min_deg, p.envelope.throttle_max_deg),
        lambda p: p.envelope_hold_s,
        doc="throttle arm outside [theta_min, theta_max] (Secs. 4.1.1, 4.1.4)",
    ),
    Rule(
        "steering_envelope",
        Action.RECOVERY,
        lambda i, p: _outside(i.steering_deg, p.envelope.steering_min_deg, p.envelope.steering_max_deg),
        lambda p: p.envelope_hold_s,
        doc="steering wheel outside [theta_min, theta_max] (Secs. 4.1.1, 4.1.4)",
    ),
    Rule("dac_silent", Action.RECOVERY,
         lambda i, p: (i.armed or i.in_recovery) and i.dac_ack_age_s > p.dac_ack_timeout_s,
         doc="the DAC node does not acknowledge the commands (in Recovery too)"),
    Rule("encoder_stale", Action.RECOVERY, lambda i, p: i.armed and i.encoder_age_s > p.encoder_stale_s,
         doc="no encoder frames"),
    Rule("encoder_implausible", Action.RECOVERY, lambda i, p: i.armed and i.encoder_implausible,
         doc="an encoder angle step faster than the servo can move"),
    Rule("servo_stalled", Action.RECOVERY, lambda i, p: i.armed and i.servo_stalled,
         lambda p: p.servo_stall_hold_s, doc="a servo driven hard that does not move (seized)"),
    Rule("gyro_stale", Action.RECOVERY, lambda i, p: i.armed and i.gyro_age_s > p.gyro_stale_s, doc="no gyro"),
    Rule("gyro_implausible", Action.RECOVERY, lambda i, p: i.armed and i.gyro_implausible,
         doc="a yaw rate no boat makes"),
    Rule("gps_lost", Action.RECOVERY, lambda i, p: i.armed and i.gps_age_s > p.gps_lost_s,
         doc="no GPS fix for long"),
    Rule("operator_lost", Action.RECOVERY,
         lambda i, p: i.armed and i.operator_age_s is not None and i.operator_age_s > p.operator_timeout_s,
         doc="no heartbeat from the operator's UI"),
    Rule("geofence", Action.RECOVERY, lambda i, p: i.armed and i.outside_geofence, doc="outside the geofence"),
    # One tick later than loop_stall_s (the loop stalled): the hold counts as served.
    Rule("loop_overrun", Action.RECOVERY, lambda i, p: i.armed and i.lateness_s > p.loop_overrun_s,
         lambda p: p.loop_overrun_hold_s, doc="the control loop is not keeping its rate",
         true_for_s=lambda i, p: p.loop_overrun_hold_s if i.lateness_s > p.loop_stall_s else 0.0),
    Rule("gps_stale", Action.HOLD, lambda i, p: i.armed and i.gps_age_s > p.gps_stale_s, doc="no GPS fix"),
    Rule("gps_fix_lost", Action.HOLD, lambda i, p: i.armed and i.gps_status == "no_fix",
         lambda p: p.gps_quality_hold_s, doc="the receiver reports no fix"),
    Rule("gps_quality", Action.HOLD, lambda i, p: i.armed and i.gps_status == "low_quality",
         lambda p: p.gps_quality_hold_s, doc="fix quality or HDOP outside the configured limits"),
    Rule("gps_glitch", Action.HOLD, lambda i, p: i.armed and i.gps_glitch_age_s <= p.gps_glitch_window_s,
         doc="a position jump beyond what the boat can do"),
    Rule("loop_late", Action.WARN, lambda i, p: i.armed and i.lateness_s > p.loop_late_s, doc="a late tick"),
)


@dataclass(frozen=True, slots=True)
class FailsafeEvent:
    t: float
    condition: str
    action: str


class FailsafeMonitor:
    """Evaluates the rules each tick; reports newly active rules and the winning action."""

    def __init__(self, params: FailsafeParams, rules: tuple[Rule, ...] = RULES) -> None:
        self.rules = rules
        self.set_params(params)
        self._since: dict[str, float] = {}
        self._clear_since: dict[str, float] = {}
        self.active: dict[str, Action] = {}

    def set_params(self, params: FailsafeParams) -> None:
        """Other thresholds; the rules' timers keep running."""
        self.params = params
        self._holds = {rule.name: rule.hold_s(params) for rule in self.rules}

    def update(self, inputs: FailsafeInputs) -> tuple[Action, list[FailsafeEvent]]:
        t = inputs.t
        events: list[FailsafeEvent] = []
        params = self.params
        since, clear_since, active, holds = self._since, self._clear_since, self.active, self._holds
        for rule in self.rules:
            name = rule.name
            if rule.condition(inputs, params):
                if clear_since:
                    clear_since.pop(name, None)
                start = since.get(name)
                if start is None:
                    start = since[name] = t - rule.true_for_s(inputs, params) if rule.true_for_s is not None else t
                if name not in active and t - start >= holds[name] - 1e-9:
                    active[name] = rule.action
                    events.append(FailsafeEvent(t, name, rule.action.name.lower()))
            elif since or active:  # (the common tick: nothing pending, nothing active)
                since.pop(name, None)
                if name in active:
                    cleared = clear_since.setdefault(name, t)
                    if t - cleared >= rule.clear_s - 1e-9:
                        del active[name]
                        clear_since.pop(name, None)
        worst = max(active.values(), default=Action.NONE) if active else Action.NONE
        return worst, events

    def active_at_least(self, action: Action) -> list[str]:
        """The active rules asking for ``action`` or worse (a refused resume names them)."""
        return [name for name, a in self.active.items() if a >= action]

    def reset(self) -> None:
        self._since.clear()
        self._clear_since.clear()
        self.active.clear()


class GpsJumpDetector:
    """A fix further than ``jump_m`` from where the previous fix and the velocity put the boat.

    One multipath spike (a few metres, back on the next fix) stays below the threshold; a jump
    (the receiver's solution moves by tens of metres and stays there) is seen on the fix where
    it happens, and the rule ``gps_glitch`` holds for ``gps_glitch_window_s`` after it."""

    def __init__(self, jump_m: float) -> None:
        self.jump_m = jump_m
        self._last: tuple[float, float, float] | None = None
        self.last_jump_t: float | None = None
        self.jumps = 0

    def add(self, t: float, x: float, y: float, velocity: tuple[float, float] | None) -> bool:
        last = self._last
        self._last = (t, x, y)
        if last is None:
            return False
        dt = t - last[0]
        vx, vy = velocity if velocity is not None else (0.0, 0.0)
        dx, dy = x - (last[1] + vx * dt), y - (last[2] + vy * dt)
        if dx * dx + dy * dy > self.jump_m * self.jump_m:
            self.last_jump_t = t
            self.jumps += 1
            return True
        return False

    def age(self, t: float) -> float:
        return float("inf") if self.last_jump_t is None else t - self.last_jump_t


class AngleJumpDetector:
    """An encoder angle step between two frames faster than the servo can move (a miscount).

    The time between two frames is the larger of their receive times' difference and, with the
    frames' 8-bit ``sequence`` and the node's ``frame_period_s``, the frames' own interval: an
    adapter hands frames over in batches, so two read on one tick were sent a period apart."""

    def __init__(self, max_rate_deg_s: float, margin_deg: float, frame_period_s: float = 0.0) -> None:
        self.max_rate, self.margin, self.frame_period = max_rate_deg_s, margin_deg, frame_period_s
        self._last: tuple[float, float, float, int | None] | None = None
        self.jumps = 0

    def add(self, t: float, throttle_deg: float, steering_deg: float, sequence: int | None = None) -> bool:
        last = self._last
        self._last = (t, throttle_deg, steering_deg, sequence)
        if last is None:
            return False
        dt = max(t - last[0], 0.0)
        if sequence is not None and last[3] is not None:
            dt = max(dt, ((sequence - last[3]) & 0xFF) * self.frame_period)
        limit = self.max_rate * dt + self.margin
        if abs(throttle_deg - last[1]) > limit or abs(steering_deg - last[2]) > limit:
            self.jumps += 1
            return True
        return False


def point_in_polygon(x: float, y: float, vertices: tuple[tuple[float, float], ...]) -> bool:
    """Ray casting (even-odd rule); points on an edge count as inside for either sense."""
    inside = False
    n = len(vertices)
    for k in range(n):
        x1, y1 = vertices[k]
        x2, y2 = vertices[(k + 1) % n]
        if (y1 > y) != (y2 > y):
            x_cross = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
            if x < x_cross:
                inside = not inside
    return inside


@dataclass(frozen=True, slots=True)
class Geofence:
    """Polygons in the local frame: the boat must be inside every inclusion polygon and outside
    every exclusion polygon (QGroundControl's semantics for ``geoFence.polygons``)."""

    polygons: tuple[tuple[tuple[tuple[float, float], ...], bool], ...]  # (vertices, inclusion)

    def breached(self, x: float, y: float) -> bool:
        for vertices, inclusion in self.polygons:
            if point_in_polygon(x, y, vertices) != inclusion:
                return True
        return False

    @property
    def empty(self) -> bool:
        return not self.polygons
