"""The supervisory algorithm of Sec. 4.1.1: the boat's chart, its failsafes and its controllers.

The chart is data (``STATES``, ``TRANSITIONS``; drawn in ``docs/supervisor_chart.md``
by ``python -m supervisor.diagram``)::

    Operating { Idle -> Armed -> [InitialHeading ->] Control { Tracking | PointToPoint | Prescribed
                | LosFixedThrottle | SpeedHeadingHold } -> Done;  Hold }
    Operating --(a failsafe asking for recovery)--> Recovery --[throttle at neutral]--> Safe
    InitialHeading, Control --(a failsafe asking for hold, or the operator's hold)--> Hold --resume--> the selected mode
    Safe --arm [arming checks]--> Armed (a fresh arm: the e-stop latch clears only here), --reset--> Idle

The operator selects a mode (``mode`` event with arguments, ``supervisor.modes``;
tracking by default) and starts it; a mode that steers on the absolute heading
runs the initial-heading leg first.  A ``mode`` event in Control switches at
once; ``stop`` ends the mode (Done); ``hold`` pauses it (Hold); ``resume`` leaves
Hold once no hold-level failsafe is active; ``waypoint`` makes another waypoint
the current target (at the next start, or at once while tracking).  A refused event (failed arming checks, a mode that cannot
be run, a resume while the hold's cause persists) names its reasons in
``refused`` and in ``refusals`` (a ``common.history.History``: bounded, however often a client repeats a refused request).

What each state commands (Sec. 4.1, 4.1.4):

* Idle, Safe: 0 V on both servo amplifiers.
* Armed: both axes held at neutral/centre by the generic SMC; the gyro bias is
  measured at rest.
* InitialHeading: the surge SMC tracks a speed ramp to the leg's cruise speed
  while the heading SMC holds the gyro's relative heading (the boat runs
  straight along its initial orientation); the fixes are recorded and fitted
  (``supervisor.initial_heading``, total least squares) when the leg's time is
  up; a fit that fails its gate is retried (``heading_fit_retries``) or sends
  the boat to Recovery (``heading_fit_on_fail``).
* Tracking: LOS guidance (``supervisor.guidance``) -> a heading reference model
  -> heading SMC, and the speed profile -> surge SMC, on observer estimates.
  With ``structure = "cascade"`` (default) the tracking SMCs output the
  throttle-arm and wheel angles they want, and the generic SMC (Eqs. 4-11..4-19)
  drives each servo to that angle on encoder feedback; with ``"direct"`` the
  tracking SMCs' output is the servo voltage itself, as in the dissertation.
* PointToPoint / Prescribed: the generic SMC drives each servo to the commanded
  angle / along the profile (Sec. 4.1.4's servo experiments).
* LosFixedThrottle: the heading as in Tracking; the throttle arm at the
  operator's angle.  SpeedHeadingHold: the surge SMC to the commanded speed; the
  heading SMC holds the commanded (or the entry) heading.
* Hold: throttle arm to neutral on the recovery profile; steering held at the
  angle it had.  Done: the throttle arm returns to neutral.
* Recovery: the throttle arm returns to neutral along the user-defined velocity
  profile under the generic SMC (never an instant cut); the steering gets 0 V.

No state servos on encoder feedback that is stale or has made an implausible
step: both amplifiers get 0 V instead (a geared servo does not back-drive, so
the arm stays where it is; Recovery then cannot reach Safe, and says so by
staying in Recovery: the operator uses the engine's kill switch).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Final, Literal

from common.history import History
from common.numeric import ordered_sum
from common.records import Record
from common.signals import ServoCommand, compass_deg_to_psi, wrap_pi
from supervisor.chart import Chart, StateSpec, TransitionRecord, TransitionSpec
from supervisor.controllers import (
    GenericSmcParams,
    GenericSmcState,
    HeadingReferenceParams,
    HeadingSmcParams,
    HeadingSmcState,
    ProfileState,
    SurgeSmcParams,
    SurgeSmcState,
    generic_smc_step,
    heading_reference_step,
    heading_smc_step,
    rate_limited_profile,
    surge_smc_step,
)
from supervisor.failsafe import (
    Action,
    FailsafeEvent,
    FailsafeInputs,
    FailsafeMonitor,
    FailsafeParams,
    Geofence,
)
from supervisor.guidance import (
    GuidanceOutput,
    GuidanceState,
    LosParams,
    PathState,
    los_step,
    path_los_step,
    start_guidance,
    start_path_guidance,
)
from supervisor.initial_heading import HeadingFit, HeadingFitGate, TrendResidual, fit_heading
from supervisor.mission import LocalPath, LocalWaypoint
from supervisor.path_planner import PlannedPath, TurnLimits, plan_path
from supervisor.modes import MODE_STATES, MODES, TRACKING, ModeError, ModeRequest, mode_request


def _throttle_smc() -> GenericSmcParams:
    return GenericSmcParams()


def _steering_smc() -> GenericSmcParams:
    # The outboard's centering load from a hold test: the volts that hold the wheel at an angle rise by
    # 1.0 V per rad (the mean of approaching from either side, so friction cancels); times
    # b_hat = 346 deg/s^2 per V it is 6.0 deg/s^2 per deg.  Without it the SMC's largest push,
    # u_eq + k / b_hat ~ 2.3 V, stalls the wheel near 103 deg of its 120 deg lock.
    return GenericSmcParams(centering_per_s2=6.0)


def _surge_cascade() -> SurgeSmcParams:
    return SurgeSmcParams(output_offset=10.0, output_min=0.0, output_max=50.0)


def _heading_cascade() -> HeadingSmcParams:
    return HeadingSmcParams(output_min=-120.0, output_max=120.0)


@dataclass(frozen=True, slots=True)
class AxisMotionParams:
    """Limits of the setpoint profiles handed to the generic SMC (deg/s, deg/s^2)."""

    # The setpoint profile's rate limit.
    max_rate_deg_s: float = field(default=60.0, metadata={"range": (0.1, 1000.0)})
    # The setpoint profile's acceleration limit.
    max_accel_deg_s2: float = field(default=400.0, metadata={"range": (0.1, 1e5)})


def _steering_motion() -> AxisMotionParams:
    return AxisMotionParams(max_rate_deg_s=90.0, max_accel_deg_s2=600.0)


def _recovery_motion() -> AxisMotionParams:
    return AxisMotionParams(max_rate_deg_s=8.0, max_accel_deg_s2=8.0)


@dataclass(frozen=True, slots=True)
class SteerageParams:
    """Throttle kept on while the heading SMC asks for most of the wheel's lock (the cascade only).

    An outboard steers by vectoring its thrust: the yaw moment is x_p T sin(delta), so a boat slowed
    to V_maneu with the throttle near its dead band (T ~ 50 N) has no yaw authority left against
    waves.  When |wheel setpoint| exceeds ``wheel_fraction`` of the heading SMC's output range,
    the surge SMC's output floor rises linearly, reaching dead band + ``throttle_deg`` at full lock;
    the surge SMC's integrators treat the floor as a limit.  0 disables it.
    """

    throttle_deg: float = field(default=14.0, metadata={"range": (0.0, 60.0)})
    wheel_fraction: float = field(default=0.3, metadata={"range": (0.0, 0.99)})


@dataclass(frozen=True, slots=True)
class RoughWaterParams:
    """The rough-water profile: a stiffer heading loop and wider planned turns.

    At sea state 3 the heading SMC's integral surface lags the wind's yaw moment as the boat turns,
    and the tight turns run the wheel into its lock (docs/design.md, "what limits sea state 3");
    ``lambda_h`` and ``turn_radius_margin`` replace those of ``[supervisor.heading]`` and
    ``[supervisor.guidance]`` while the profile is on.  ``detect``: "auto" puts it on when the
    initial-heading leg's heading wobble (psi_rel about its trend over the leg's ticks,
    ``initial_heading.TrendResidual``) exceeds ``leg_heading_rms_deg``, and off when it does not,
    at the end of every leg that ran its whole time (one cut short by a hold or a failsafe leaves
    the profile as it was); "always" and "never" are the operator's choice.  The profile holds from
    one leg to the next (a resume or a start that needs no leg keeps it).
    """

    detect: Literal["never", "auto", "always"] = "never"
    leg_heading_rms_deg: float = field(default=2.5, metadata={"range": (0.0, 90.0)})
    lambda_h: float = field(default=0.45, metadata={"range": (0.0, 100.0), "unit": "1/s"})
    turn_radius_margin: float = field(default=2.0, metadata={"range": (1.0, 5.0)})


def rough_water_profile(p: "SupervisorParams") -> "SupervisorParams":
    """``p`` with the rough-water profile's heading gain and turn margin in place."""
    rw = p.rough_water
    return replace(p, heading=replace(p.heading, lambda_h=rw.lambda_h),
                   guidance=replace(p.guidance, turn_radius_margin=rw.turn_radius_margin))


def turn_limits(p: "SupervisorParams") -> TurnLimits:
    """The boat's turning limits for the path planner: the heading reference's tightest turn (its
    min radius and rate limit) and the guidance's speeds and margin."""
    g, ref = p.guidance, p.heading_reference
    return TurnLimits(min_radius_m=ref.min_turn_radius_m, max_rate_rad_s=math.radians(ref.max_rate_deg_s),
                      radius_margin=g.turn_radius_margin, min_radius_margin=g.turn_radius_margin_min,
                      v_cruise_mps=g.v_cruise_mps,
                      v_maneuver_mps=g.v_maneuver_mps, slow_turn_rad=math.radians(g.slow_turn_deg))


def planned_paths(p: "SupervisorParams", waypoints: Sequence[LocalWaypoint],
                  start: tuple[float, float] | None = None) -> tuple[PlannedPath, PlannedPath]:
    """The path planned through ``waypoints`` with the calm turn limits and with the rough-water
    profile's (the supervisor takes one of them at the initial-heading leg): what a bound that
    must hold either way (a run's duration, a geofence's margin) is taken over."""
    return (plan_path(waypoints, turn_limits(p), start=start),
            plan_path(waypoints, turn_limits(rough_water_profile(p)), start=start))


def steerage_floor(wheel_setpoint_deg: float, p: "SupervisorParams") -> float | None:
    """The throttle-arm floor (deg) for the heading SMC's wheel setpoint, or None (no floor).

    Zero up to ``steerage.wheel_fraction`` of the heading SMC's output range, then linear to
    dead band + ``steerage.throttle_deg`` at full lock (``SteerageParams``)."""
    sp = p.steerage
    if sp.throttle_deg <= 0.0:
        return None
    lock = max(abs(p.heading.output_min), abs(p.heading.output_max))
    demand = abs(wheel_setpoint_deg) / lock
    if demand <= sp.wheel_fraction:
        return None
    ramp = min(1.0, (demand - sp.wheel_fraction) / (1.0 - sp.wheel_fraction))
    return p.surge.output_offset + ramp * sp.throttle_deg


@dataclass(frozen=True, slots=True)
class SupervisorParams:
    structure: Literal["cascade", "direct"] = "cascade"
    # The speed the surge SMC controls in Tracking: "along_track" is the dissertation's xbar_dot (the
    # velocity projected on the active segment, Sec. 4.1.2); it drops by cos(turn angle) the instant
    # the segment switches, and the SMC then opens the throttle in the middle of the turn.
    # "heading_axis" projects the velocity on the boat's heading instead (its surge speed over ground).
    surge_speed_source: Literal["heading_axis", "along_track"] = "heading_axis"
    # The initial-heading leg's length (Sec. 4.1.1, Fig. 4-1): its fixes are fitted when it is up.
    initial_heading_duration_s: float = field(default=10.0, metadata={"range": (2.0, 120.0)})
    # The speed the surge SMC ramps up to on the initial-heading leg.
    initial_heading_speed_mps: float = field(default=3.0, metadata={"range": (0.3, 8.0)})
    # That ramp's acceleration; also SpeedHeadingHold's ramp to its commanded speed.
    initial_heading_accel_mps2: float = field(default=0.5, metadata={"range": (0.01, 5.0)})
    heading_fit_gate: HeadingFitGate = field(default_factory=HeadingFitGate)
    # A leg whose fit fails its gate: run it again (up to heading_fit_retries times), or Recovery.
    heading_fit_on_fail: Literal["retry", "recovery"] = "retry"
    heading_fit_retries: int = field(default=2, metadata={"range": (0, 20)})  # legs run again before Recovery
    # A Hold the operator does not resume (or stop) within this long ends in Recovery.
    hold_timeout_s: float = field(default=120.0, metadata={"range": (1.0, 3600.0)})
    # The geofence: the mission's .plan geoFence polygons, and/or this polygon ([lat, lon] vertices,
    # an inclusion fence) from the config.  "none" turns the geofence off.
    geofence_source: Literal["mission", "config", "both", "none"] = "mission"
    geofence_polygon: tuple[tuple[float, float], ...] = ()
    # The throttle arm counts as at neutral (Recovery -> Safe, Done -> Idle) within this of 0 deg.
    neutral_tolerance_deg: float = field(default=1.0, metadata={"range": (0.01, 20.0)})
    surge: SurgeSmcParams = field(default_factory=_surge_cascade)
    heading: HeadingSmcParams = field(default_factory=_heading_cascade)
    heading_reference: HeadingReferenceParams = field(default_factory=HeadingReferenceParams)
    throttle_smc: GenericSmcParams = field(default_factory=_throttle_smc)
    steering_smc: GenericSmcParams = field(default_factory=_steering_smc)
    throttle_motion: AxisMotionParams = field(default_factory=AxisMotionParams)
    steering_motion: AxisMotionParams = field(default_factory=_steering_motion)
    recovery_motion: AxisMotionParams = field(default_factory=_recovery_motion)
    guidance: LosParams = field(default_factory=LosParams)
    steerage: SteerageParams = field(default_factory=SteerageParams)
    rough_water: RoughWaterParams = field(default_factory=RoughWaterParams)
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)


# The operator's events (``Core.post_event``); anything else is refused and recorded.  ``hold``
# pauses a mode (Hold, as a failsafe hold does; ``resume`` goes on); ``waypoint`` makes another
# waypoint the current target (args ``{"index": i}``); ``mission`` and ``param`` are the core's
# (hil.core.runtime), taken before the chart sees the tick's events.
OPERATOR_EVENTS: tuple[str, ...] = ("arm", "disarm", "start", "resume", "stop", "hold", "mode", "mission", "estop",
                                    "reset", "waypoint", "param")

# States in which the operator may load another mission (nothing is moving).
MISSION_LOAD_STATES: tuple[str, ...] = ("Idle", "Safe")

# States in which the boat is under way (the observers are scored there; the report draws them).
MOVING_STATES: tuple[str, ...] = ("InitialHeading", *MODE_STATES.values(), "Hold", "Done")

# Modes that run after the initial-heading leg when the heading is not known yet (supervisor.modes).
_HEADING_MODES = ("tracking", "los_fixed_throttle", "speed_heading_hold")


def _chart_tables(p: SupervisorParams) -> tuple[tuple[StateSpec, ...], tuple[TransitionSpec, ...]]:
    """The boat's chart; its temporal guards come from the parameters (the leg's duration, how long a
    Hold may last), so the chart drawn in docs/ is the one of the default config."""
    states = [
        StateSpec("Operating", initial="Idle", doc="normal operation; every failsafe watches it"),
        StateSpec("Idle", parent="Operating", entry="zero_outputs", doc="servo amplifiers at 0 V"),
        StateSpec("Armed", parent="Operating", entry="arm", doc="axes held at neutral; gyro bias measured at rest"),
        StateSpec("InitialHeading", parent="Operating", entry="start_leg", exit="finish_leg",
                  doc="straight leg; TLS line fit of the fixes gives the initial heading (Fig. 4-1)"),
        StateSpec("Control", parent="Operating", initial="Tracking", doc="the operator's control modes"),
        StateSpec("Tracking", parent="Control", entry="start_tracking",
                  doc="LOS guidance -> surge-speed and heading SMCs on observer estimates"),
        StateSpec("PointToPoint", parent="Control", entry="start_mode",
                  doc="each servo to a commanded angle on encoder feedback (generic SMC)"),
        StateSpec("Prescribed", parent="Control", entry="start_mode",
                  doc="throttle-arm and steering-angle profiles in time"),
        StateSpec("LosFixedThrottle", parent="Control", entry="start_tracking",
                  doc="LOS heading control; throttle arm held at the operator's angle"),
        StateSpec("SpeedHeadingHold", parent="Control", entry="start_mode",
                  doc="GPS surge-speed SMC; steering regulator holding a constant heading"),
        StateSpec("Hold", parent="Operating", entry="start_hold",
                  doc="coast: throttle arm to neutral slowly, steering held; resume when clear"),
        StateSpec("Done", parent="Operating", entry="start_stopping", doc="mode finished; throttle to neutral"),
        StateSpec("Recovery", entry="start_recovery", doc="throttle to neutral on the recovery profile, 0 V steering"),
        StateSpec("Safe", entry="zero_outputs", doc="at rest; latched until the operator re-arms (or resets)"),
    ]
    T = TransitionSpec
    tr = [
        T("Operating", "Recovery", guard="failsafe_recovery", cause="failsafe", priority=True),
        T("InitialHeading", "Hold", guard="failsafe_hold", cause="failsafe hold", priority=True),
        T("Control", "Hold", guard="failsafe_hold", cause="failsafe hold", priority=True),
        T("Idle", "Armed", event="arm", guard="arming_checks", cause="operator arm"),
        T("Armed", "Idle", event="disarm", cause="operator disarm"),
        T("Armed", "InitialHeading", event="start", guard="start_needs_leg", cause="operator start"),
    ]
    for mode, state in MODE_STATES.items():
        tr.append(T("Armed", state, event="start", guard=f"start_{mode}", cause=f"operator start {mode}"))
    leg = p.initial_heading_duration_s
    for mode in _HEADING_MODES:
        tr.append(T("InitialHeading", MODE_STATES[mode], guard=f"leg_ok_{mode}", after_s=leg,
                    cause="initial heading fitted"))
    tr += [
        T("InitialHeading", "InitialHeading", guard="leg_failed_retry", after_s=leg,
          cause="initial heading fit failed: retry"),
        T("InitialHeading", "Recovery", guard="leg_failed", after_s=leg, cause="initial heading fit failed"),
        T("InitialHeading", "Done", event="stop", cause="operator stop"),
    ]
    for mode, state in MODE_STATES.items():
        tr.append(T("Control", state, event="mode", guard=f"switch_{mode}", cause=f"operator mode {mode}"))
    tr += [
        T("Control", "InitialHeading", event="mode", guard="switch_needs_leg", cause="operator mode (heading leg first)"),
        T("InitialHeading", "Hold", event="hold", cause="operator hold"),
        T("Control", "Hold", event="hold", cause="operator hold"),
        T("Tracking", "Done", guard="mission_complete", cause="mission complete"),
        T("LosFixedThrottle", "Done", guard="mission_complete", cause="mission complete"),
        T("Prescribed", "Done", guard="profile_complete", cause="profile complete"),
        T("Control", "Done", event="stop", cause="operator stop"),
    ]
    for mode, state in MODE_STATES.items():
        tr.append(T("Hold", state, event="resume", guard=f"resume_{mode}", cause=f"operator resume {mode}"))
    tr += [
        T("Hold", "InitialHeading", event="resume", guard="resume_needs_leg", cause="operator resume (heading leg)"),
        T("Hold", "Done", event="stop", cause="operator stop"),
        T("Hold", "Recovery", after_s=p.hold_timeout_s, cause="hold timed out (no resume)"),
        T("Done", "Idle", event="disarm", guard="throttle_at_neutral", cause="operator disarm"),
        T("Recovery", "Safe", guard="throttle_at_neutral", cause="throttle arm at neutral"),
        T("Safe", "Armed", event="arm", guard="arming_checks", cause="operator re-arm"),
        T("Safe", "Idle", event="reset", cause="operator reset"),
    ]
    return tuple(states), tuple(tr)


STATES, TRANSITIONS = _chart_tables(SupervisorParams())  # the default config's chart (drawn in docs/)


def build_chart(params: SupervisorParams | None = None) -> Chart:
    states, transitions = _chart_tables(params or SupervisorParams())
    return Chart(states, transitions, initial="Operating")


class _Axis:
    """One servo axis under the generic SMC: its setpoint profile and its controller state."""

    def __init__(self, smc: GenericSmcParams, motion: AxisMotionParams) -> None:
        self.smc, self.motion = smc, motion
        self.profile = ProfileState(0.0, 0.0, 0.0)
        self.smc_state = GenericSmcState()

    def restart(self, position: float, velocity: float) -> None:
        """A new move starts from where the axis is; the integral of the old one is dropped."""
        self.profile = ProfileState(position, velocity, 0.0)
        self.smc_state = GenericSmcState()


class Fix(Record):
    _fields = ("t", "x", "y")
    t: Final[float]
    x: Final[float]
    y: Final[float]

    def __init__(self, t: float, x: float, y: float) -> None:
        self.t = t
        self.x = x
        self.y = y


# A plain class, not a dataclass: built once a tick, and mypyc compiles a class's own __init__
# (a dataclass's is the interpreted one dataclasses writes: ~1.1 us against ~55 ns for 25 fields).
# Never mutated.
class SupervisorInputs:
    t: float
    dt: float
    events: frozenset[str]
    position: tuple[float, float] | None  # observer's X, Y
    velocity: tuple[float, float] | None  # observer's X', Y'
    psi: float | None  # observer's psi (None until the initial heading is known)
    psi_rate: float | None
    psi_rel: float  # integrated gyro since the leg started (for the leg's mean heading)
    new_fixes: tuple[Fix, ...]
    throttle_deg: float | None
    throttle_rate: float
    steering_deg: float | None
    steering_rate: float
    gps_age_s: float
    gyro_age_s: float
    encoder_age_s: float
    bias_ready: bool
    event_args: dict[str, dict[str, Any]]  # e.g. {"mode": {...}}
    gps_status: str  # "ok", "no_fix", "low_quality" (the receiver's latest word)
    gps_glitch_age_s: float
    gyro_implausible: bool
    encoder_implausible: bool
    dac_ack_age_s: float
    estop_line: bool  # the hardware e-stop input (DAC node), a level
    operator_age_s: float | None
    lateness_s: float
    heading_known: bool
    geofence_breach: bool  # a breach reported from outside (fault injection rehearsals)

    def __init__(
        self, *, t: float, dt: float, events: frozenset[str], position: tuple[float, float] | None,
        velocity: tuple[float, float] | None, psi: float | None, psi_rate: float | None, psi_rel: float,
        new_fixes: tuple[Fix, ...], throttle_deg: float | None, throttle_rate: float,
        steering_deg: float | None, steering_rate: float, gps_age_s: float, gyro_age_s: float,
        encoder_age_s: float, bias_ready: bool, event_args: dict[str, dict[str, Any]] | None = None,
        gps_status: str = "ok", gps_glitch_age_s: float = math.inf, gyro_implausible: bool = False,
        encoder_implausible: bool = False, dac_ack_age_s: float = 0.0, estop_line: bool = False,
        operator_age_s: float | None = None, lateness_s: float = 0.0, heading_known: bool = False,
        geofence_breach: bool = False,
    ) -> None:
        self.t = t
        self.dt = dt
        self.events = events
        self.position = position
        self.velocity = velocity
        self.psi = psi
        self.psi_rate = psi_rate
        self.psi_rel = psi_rel
        self.new_fixes = new_fixes
        self.throttle_deg = throttle_deg
        self.throttle_rate = throttle_rate
        self.steering_deg = steering_deg
        self.steering_rate = steering_rate
        self.gps_age_s = gps_age_s
        self.gyro_age_s = gyro_age_s
        self.encoder_age_s = encoder_age_s
        self.bias_ready = bias_ready
        self.event_args = {} if event_args is None else event_args
        self.gps_status = gps_status
        self.gps_glitch_age_s = gps_glitch_age_s
        self.gyro_implausible = gyro_implausible
        self.encoder_implausible = encoder_implausible
        self.dac_ack_age_s = dac_ack_age_s
        self.estop_line = estop_line
        self.operator_age_s = operator_age_s
        self.lateness_s = lateness_s
        self.heading_known = heading_known
        self.geofence_breach = geofence_breach


class SupervisorOutput(Record):
    _fields = ("state", "command", "transition", "failsafe_events", "guidance", "psi_d", "speed", "speed_d", "throttle_setpoint_deg", "steering_setpoint_deg", "heading_fit", "initial_psi_offset", "refusals")
    state: Final[str]
    command: Final[ServoCommand]
    transition: Final[TransitionRecord | None]
    failsafe_events: Final[tuple[FailsafeEvent, ...]]
    guidance: Final[GuidanceOutput | None]
    psi_d: Final[float | None]
    speed: Final[float | None]
    speed_d: Final[float | None]
    throttle_setpoint_deg: Final[float | None]
    steering_setpoint_deg: Final[float | None]
    heading_fit: Final[HeadingFit | None]  # the leg's fit, on the tick it completes
    initial_psi_offset: Final[float | None]  # psi_0 for the heading reference, on that tick
    refusals: Final[tuple[dict[str, Any], ...]]  # events refused this tick, with the reasons

    def __init__(
        self, state: str, command: ServoCommand, transition: TransitionRecord | None,
        failsafe_events: tuple[FailsafeEvent, ...], guidance: GuidanceOutput | None, psi_d: float | None,
        speed: float | None, speed_d: float | None, throttle_setpoint_deg: float | None,
        steering_setpoint_deg: float | None, heading_fit: HeadingFit | None, initial_psi_offset: float | None,
        refusals: tuple[dict[str, Any], ...] = (),
    ) -> None:
        self.state = state
        self.command = command
        self.transition = transition
        self.failsafe_events = failsafe_events
        self.guidance = guidance
        self.psi_d = psi_d
        self.speed = speed
        self.speed_d = speed_d
        self.throttle_setpoint_deg = throttle_setpoint_deg
        self.steering_setpoint_deg = steering_setpoint_deg
        self.heading_fit = heading_fit
        self.initial_psi_offset = initial_psi_offset
        self.refusals = refusals


class Supervisor:
    """The chart plus the controllers it starts and stops; one ``step`` per tick."""

    def __init__(self, params: SupervisorParams, path: LocalPath, geofence: Geofence | None = None) -> None:
        self.configured = params  # the operator's parameters; ``p`` is them with the profile in force
        self.rough_water = False
        self.p = params
        self._use_profile(params.rough_water.detect == "always")
        self.leg_heading_rms_deg: float | None = None  # the last leg's heading wobble (rough-water detection)
        self.path = path
        self.geofence = geofence if geofence is not None and not geofence.empty else None
        self.chart = build_chart(params)
        self.failsafes = FailsafeMonitor(params.failsafe)
        self.failsafe_action = Action.NONE
        self._inputs: SupervisorInputs | None = None
        self._surge = SurgeSmcState()
        self._surge_last_t: float | None = None  # the tick the surge SMC last ran (its speed filter's age)
        self._heading_smc = HeadingSmcState()
        self._axes = {
            "throttle": _Axis(params.throttle_smc, params.throttle_motion),
            "steering": _Axis(params.steering_smc, params.steering_motion),
        }
        self._dt = 0.0
        self._psi_ref = ProfileState(0.0, 0.0, 0.0)
        self._heading_u = 0.0  # the heading SMC's last output (wheel deg in the cascade)
        self._guidance: GuidanceState | PathState | None = None
        self._guidance_out: GuidanceOutput | None = None
        self._route_plan: tuple[LocalPath, SupervisorParams, int, PlannedPath] | None = None  # planned_path's cache
        self._leg: list[tuple[float, float, float, float]] = []
        self._leg_wobble = TrendResidual()  # psi_rel about its trend over the leg's ticks (rough water)
        self._leg_t0 = 0.0
        self._leg_speed_d = 0.0
        self._leg_attempts = 0
        self._fit: HeadingFit | None = None
        self._fit_reported = False
        self._psi_offset: float | None = None
        self._finished_fit: HeadingFit | None = None  # the fit of a leg that ended this tick
        self._finished_offset: float | None = None
        self.selected: ModeRequest = TRACKING
        self._mode_started_t = 0.0
        self._mode_speed_d = 0.0
        self._hold_psi_rel = 0.0  # SpeedHeadingHold without a heading: the gyro heading at entry
        self._hold_steering_deg = 0.0  # Hold: the wheel angle held
        self.mission_complete = False
        self.start_waypoint = 0  # the waypoint tracking heads for first (the operator's ``waypoint``)
        self.estop_latched = False
        self.fault_latched = False
        self.refused: tuple[str, ...] = ()
        self.refusals: History[dict[str, Any]] = History()  # the refused events of the run (bounded)
        self._refused_now: list[dict[str, Any]] = []
        self._command = ServoCommand.zero()
        self._outputs: dict[str, float | None] = {}
        self._started = False
        self._mode_event_ok = False  # this tick's mode event was valid
        # Encoder feedback good enough to servo on: fresh, and no implausible step since the last arm
        # (a miscounting encoder stays off by the miscount: it is not trusted again until re-armed).
        self._feedback_ok = True
        self._encoder_untrusted = False

    # ------------------------------------------------------- what the UI shows
    @property
    def mode_name(self) -> str:
        return self.selected.mode

    @property
    def armed(self) -> bool:
        """Whether the servos are driven (any Operating state but Idle)."""
        return self.chart.in_state("Operating") and not self.chart.in_state("Idle")

    def available_events(self) -> list[str]:
        """The operator events the chart can take in its current state (guards not evaluated)."""
        events = set(self.chart.available_events())
        events.add("estop")
        if not self.chart.in_state("Recovery"):
            events.add("mode")
        if self.chart.active in MISSION_LOAD_STATES:
            events.add("mission")
        return [e for e in OPERATOR_EVENTS if e in events]

    # ----------------------------------------------------------------- guards
    def guard_failsafe_recovery(self, t: float) -> bool:
        return self.failsafe_action >= Action.RECOVERY

    def guard_failsafe_hold(self, t: float) -> bool:
        return self.failsafe_action == Action.HOLD

    def arming_failures(self) -> list[str]:
        """Every arming check that fails now, by name (Sec. 4.1.1's initial conditions and more)."""
        i = self._inputs
        assert i is not None
        fs = self.p.failsafe
        failed = []
        if i.estop_line or self.estop_latched:
            failed.append("estop_released")
        if i.gps_age_s > fs.gps_stale_s:
            failed.append("gps_fresh")
        if i.gps_status == "no_fix":
            failed.append("gps_fix")
        if i.gps_status == "low_quality":
            failed.append("gps_quality_hdop")
        if i.gyro_age_s > fs.gyro_stale_s or i.gyro_implausible:
            failed.append("gyro_fresh")
        if i.encoder_age_s > fs.encoder_stale_s or i.throttle_deg is None or i.encoder_implausible:
            failed.append("encoders_fresh")
        if i.dac_ack_age_s > fs.dac_ack_timeout_s:
            failed.append("dac_acknowledging")
        env = fs.envelope
        if i.throttle_deg is not None and not env.throttle_min_deg <= i.throttle_deg <= env.throttle_max_deg:
            failed.append("throttle_in_envelope")
        if i.steering_deg is not None and not env.steering_min_deg <= i.steering_deg <= env.steering_max_deg:
            failed.append("steering_in_envelope")
        if len(self.path.waypoints) < 1:
            failed.append("mission_loaded")
        if env.validate() is not None:
            failed.append("config_valid")
        if self.geofence is not None and i.position is not None and self.geofence.breached(*i.position):
            failed.append("inside_geofence")
        if i.operator_age_s is not None and i.operator_age_s > fs.operator_timeout_s:
            failed.append("operator_present")
        return failed

    def guard_arming_checks(self, t: float) -> bool:
        failed = self.arming_failures()
        if failed:
            self._refuse("arm", failed)
        return not failed

    def _ready(self) -> bool:
        i = self._inputs
        return i is not None and i.bias_ready and i.position is not None

    def _heading_known(self) -> bool:
        i = self._inputs
        return i is not None and i.heading_known and i.psi is not None

    def _can_run(self, mode: str, event: str) -> bool:
        """The selected mode is ``mode`` and it can run now without the heading leg."""
        sel = self.selected
        if sel.mode != mode:
            return False
        if mode in ("tracking", "los_fixed_throttle") and len(self.path.waypoints) < 1:
            self._refuse(event, ["mission_loaded"])
            return False
        return not sel.needs_heading or self._heading_known()

    def _needs_leg(self) -> bool:
        return self.selected.needs_heading and not self._heading_known()

    def guard_start_needs_leg(self, t: float) -> bool:
        if not self._ready():
            self._refuse("start", ["bias_measured_and_fix"])
            return False
        return self._needs_leg()

    def _leg_ok(self, t: float) -> bool:
        """(The leg's time is the transitions' temporal guard: the fit is evaluated once it is up.)"""
        return self._fit_leg().ok

    def _leg_failed(self, t: float) -> bool:
        return not self._fit_leg().ok

    def guard_leg_failed_retry(self, t: float) -> bool:
        return (self._leg_failed(t) and self.p.heading_fit_on_fail == "retry"
                and self._leg_attempts <= self.p.heading_fit_retries)

    def guard_leg_failed(self, t: float) -> bool:
        return self._leg_failed(t)

    def guard_switch_needs_leg(self, t: float) -> bool:
        return self._mode_event_ok and self._needs_leg()

    def guard_resume_needs_leg(self, t: float) -> bool:
        return self._resume_ok() and self._needs_leg()

    def _resume_ok(self) -> bool:
        blocking = self.failsafes.active_at_least(Action.HOLD)
        if blocking:
            self._refuse("resume", blocking)
            return False
        return True

    def guard_mission_complete(self, t: float) -> bool:
        return self.mission_complete

    def guard_profile_complete(self, t: float) -> bool:
        prof = self.selected.profile
        return prof is not None and t - self._mode_started_t >= prof.duration_s

    def guard_throttle_at_neutral(self, t: float) -> bool:
        i = self._inputs
        return (
            i is not None
            and i.throttle_deg is not None
            and abs(i.throttle_deg) <= self.p.neutral_tolerance_deg
            and abs(self._axes["throttle"].profile.position) < 1e-9
        )

    def __getattr__(self, name: str) -> Any:
        """The per-mode guards of the table: ``start_<mode>``, ``leg_ok_<mode>``, ``switch_<mode>``,
        ``resume_<mode>`` (one rule each, written once here)."""
        for prefix in ("guard_start_", "guard_leg_ok_", "guard_switch_", "guard_resume_"):
            if name.startswith(prefix) and name[len(prefix):] in MODES:
                mode = name[len(prefix):]
                kind = prefix[len("guard_"):-1]
                return lambda t, _m=mode, _k=kind: self._mode_guard(_k, _m, t)
        raise AttributeError(name)

    def _mode_guard(self, kind: str, mode: str, t: float) -> bool:
        if self.selected.mode != mode:
            return False
        if kind == "start":
            return self._ready() and self._can_run(mode, "start")
        if kind == "leg_ok":
            return self._leg_ok(t)
        if kind == "switch":
            return self._mode_event_ok and self._can_run(mode, "mode")
        return self._resume_ok() and self._can_run(mode, "resume")  # resume

    # ---------------------------------------------------------------- actions
    def action_zero_outputs(self, t: float) -> None:
        self._command = ServoCommand.zero()

    def action_arm(self, t: float) -> None:
        i = self._inputs
        self._axes["throttle"].restart(i.throttle_deg if i and i.throttle_deg is not None else 0.0, 0.0)
        self._axes["steering"].restart(i.steering_deg if i and i.steering_deg is not None else 0.0, 0.0)
        self.mission_complete = False
        self._leg_attempts = 0
        self._encoder_untrusted = False

    def action_start_leg(self, t: float) -> None:
        self._heading_smc = HeadingSmcState()
        self._leg = []
        self._leg_wobble = TrendResidual()
        self._leg_t0 = t
        self._fit = None
        self._fit_reported = False
        self._surge = SurgeSmcState()
        self._leg_speed_d = 0.0
        self._leg_attempts += 1

    def action_finish_leg(self, t: float) -> None:
        """Every leg's fit is reported when the leg ends, a failed one too (with its failed checks);
        the leg's heading wobble chooses the rough-water profile (``RoughWaterParams``)."""
        fit = self._fit_leg()
        self._finished_fit = fit
        self._finished_offset = self._psi_offset if fit.ok else None
        rms = self._leg_wobble.rms()
        self.leg_heading_rms_deg = math.degrees(rms) if math.isfinite(rms) else None
        ran_its_time = t - self._leg_t0 >= self.p.initial_heading_duration_s - 0.5 * self._dt
        detect = self.configured.rough_water.detect
        if detect == "auto" and ran_its_time and self.leg_heading_rms_deg is not None:
            self._use_profile(self.leg_heading_rms_deg > self.configured.rough_water.leg_heading_rms_deg)

    def _use_profile(self, rough: bool) -> None:
        """The parameters in force: the operator's, with the rough-water profile if ``rough``."""
        self.rough_water = rough
        self.p = rough_water_profile(self.configured) if rough else self.configured

    def action_start_tracking(self, t: float) -> None:
        i = self._inputs
        assert i is not None and i.position is not None
        v = math.hypot(*i.velocity) if i.velocity else 0.0
        first = self.start_waypoint if 0 < self.start_waypoint < len(self.path.waypoints) else 0
        psi = self._absolute_psi(i)
        self._guidance = self._start_guidance(first, i.position[0], i.position[1], v, psi)
        self._psi_ref = ProfileState(psi if psi is not None else 0.0, i.psi_rate or 0.0, 0.0)
        self._heading_smc = HeadingSmcState()
        # The surge SMC's state carries over from the leg (bumpless: the leg already runs at speed).
        self.mission_complete = False
        self._mode_started_t = t

    def action_start_mode(self, t: float) -> None:
        """Point-to-point, prescribed, speed/heading hold: fresh controller states from here."""
        i = self._inputs
        assert i is not None
        self._mode_started_t = t
        self._heading_smc = HeadingSmcState()
        self._surge = SurgeSmcState()
        speed = self._speed_along_heading(i)
        self._mode_speed_d = speed if speed is not None else 0.0
        self._hold_psi_rel = i.psi_rel
        psi = self._absolute_psi(i)
        self._psi_ref = ProfileState(psi if psi is not None else 0.0, i.psi_rate or 0.0, 0.0)

    def action_start_hold(self, t: float) -> None:
        i = self._inputs
        self._sync_throttle_profile(from_rest=True)
        steering = self._axes["steering"]
        self._hold_steering_deg = i.steering_deg if i and i.steering_deg is not None else steering.profile.position
        steering.restart(self._hold_steering_deg, 0.0)

    def action_start_stopping(self, t: float) -> None:
        self._sync_throttle_profile()

    def action_start_recovery(self, t: float) -> None:
        self._sync_throttle_profile(from_rest=True)

    def _sync_throttle_profile(self, from_rest: bool = False) -> None:
        """Start the deceleration profile where the arm is.  With ``from_rest`` (Recovery, Hold) the
        profile starts at rest and ramps up within the recovery limits: the arm's measured rate is
        no start for it (the generic SMC chatters around its setpoint, and a profile already running
        at the limit makes the arm overshoot the limit to catch up).  Otherwise (Done) the profile
        keeps the arm's motion when it already heads to neutral."""
        i = self._inputs
        ax = self._axes["throttle"]
        theta = i.throttle_deg if i and i.throttle_deg is not None else ax.profile.position
        rate = i.throttle_rate if i else 0.0
        limit = self.p.recovery_motion.max_rate_deg_s
        toward_neutral = rate * theta < 0.0 and not from_rest
        ax.restart(theta, max(-limit, min(limit, rate)) if toward_neutral else 0.0)

    def _absolute_psi(self, i: SupervisorInputs) -> float | None:
        """The observer's psi; on the tick the leg's fit completes, the runtime has not yet applied
        the new offset to the heading reference and the observers, so add it here."""
        if i.psi is None:
            return None
        if self._fit is not None and not self._fit_reported and self._psi_offset is not None:
            return i.psi + self._psi_offset
        return i.psi

    def _speed_along_heading(self, i: SupervisorInputs) -> float | None:
        """The surge speed over ground: the velocity on the heading (the gyro's relative heading
        when the absolute one is not known: only the speed's size is used then)."""
        if i.velocity is None:
            return None
        psi = self._absolute_psi(i)
        if psi is None or not i.heading_known:
            return math.hypot(*i.velocity)
        return i.velocity[0] * math.cos(psi) + i.velocity[1] * math.sin(psi)

    def set_mission(self, path: LocalPath, geofence: Geofence | None) -> str | None:
        """Another mission (the operator's ``mission`` event); refused (the reason returned) unless
        the chart is in one of ``MISSION_LOAD_STATES``."""
        if self.chart.active not in MISSION_LOAD_STATES:
            return f"not_in_{self.chart.active}"
        self.path = path  # no waypoints: the mission is cleared (tracking is refused: mission_loaded)
        self.start_waypoint = 0
        self.geofence = geofence if geofence is not None and not geofence.empty else None
        self._guidance = None
        self.mission_complete = False
        return None

    def _servo_stalled(self, i: SupervisorInputs) -> bool:
        """Last tick's command drove an axis hard and its encoder shows it not moving."""
        fs = self.p.failsafe
        cmd = self._command
        for volts, rate in ((cmd.throttle_volts, i.throttle_rate), (cmd.steering_volts, i.steering_rate)):
            if abs(volts) >= fs.servo_stall_volts and abs(rate) < fs.servo_stall_rate_deg_s:
                return True
        return False

    def _refuse(self, event: str, reasons: list[str]) -> None:
        if event == "arm":
            self.refused = tuple(reasons)
        entry = {"t": round(self._inputs.t, 6) if self._inputs else 0.0, "event": event, "reasons": list(reasons)}
        if entry not in self._refused_now:
            self._refused_now.append(entry)

    # ------------------------------------------------------------ the leg fit
    def _fit_leg(self) -> HeadingFit:
        if self._fit is None:
            if self._leg:
                times, xs, ys, rels = zip(*self._leg)
                x0, y0 = xs[0], ys[0]
                fit = fit_heading(
                    list(times), [x - x0 for x in xs], [y - y0 for y in ys], self.p.heading_fit_gate
                )
                mean_rel = ordered_sum(rels) / len(rels)
                self._psi_offset = wrap_pi(fit.heading - mean_rel) if fit.ok else None
            else:
                fit = fit_heading([], [], [], self.p.heading_fit_gate)
            self._fit = fit
        return self._fit

    # ------------------------------------------------------------------ step
    def _take_mode_event(self, i: SupervisorInputs) -> None:
        """A ``mode`` event selects the mode (checked against the envelope); a bad one is refused."""
        self._mode_event_ok = False
        if "mode" not in i.events:
            return
        if self.chart.in_state("Recovery"):
            self._refuse("mode", ["in_recovery"])
            return
        try:
            request = mode_request(i.event_args.get("mode", {}), self.p.failsafe.envelope)
        except ModeError as exc:
            self._refuse("mode", [str(exc)])
            return
        self.selected = request
        self._mode_event_ok = True

    def _take_waypoint_event(self, i: SupervisorInputs) -> None:
        """A ``waypoint`` event (``{"index": i}``): the guidance heads for waypoint i now (Tracking,
        LosFixedThrottle), or from the next start; refused out of range or in another moving state."""
        if "waypoint" not in i.events:
            return
        index = (i.event_args.get("waypoint") or {}).get("index")
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(self.path.waypoints):
            self._refuse("waypoint", [f"no_waypoint_{index}"])
            return
        if self._guidance is not None and self.chart.active in ("Tracking", "LosFixedThrottle"):
            if i.position is None:
                self._refuse("waypoint", ["no_position"])
                return
            speed = math.hypot(*i.velocity) if i.velocity else 0.0
            if self.p.guidance.turns == "fillet":
                self._guidance = start_path_guidance(
                    self._plan(index, i.position, self._absolute_psi(i), speed), speed, self._drift_estimate()
                )
            else:
                self._guidance = GuidanceState(segment=index, start_x=i.position[0], start_y=i.position[1],
                                               v_start=speed, complete=False)
            self.mission_complete = False
        elif self.chart.active in MISSION_LOAD_STATES or self.chart.active == "Armed":
            self.start_waypoint = index
        else:
            self._refuse("waypoint", [f"not_in_{self.chart.active}"])

    def _plan(
        self, first: int, start: tuple[float, float] | None, heading: float | None = None, speed: float = 0.0
    ) -> PlannedPath:
        """The planned path from ``start`` (the boat, heading ``heading`` at ``speed``) through
        waypoints ``first``... (path_planner; with a heading the approach is planned from the
        boat's pose onto the first leg)."""
        return plan_path(self.path.waypoints, turn_limits(self.p), start, first, heading, speed)

    def _start_guidance(
        self, first: int, x: float, y: float, v: float, heading: float | None = None
    ) -> GuidanceState | PathState:
        """Guidance from the boat at (x, y) heading ``heading`` and moving at v toward waypoint
        ``first``: on the planned path (``supervisor.guidance.turns = "fillet"``) or on the polyline."""
        if self.p.guidance.turns == "fillet":
            return start_path_guidance(self._plan(first, (x, y), heading, v), v, self._drift_estimate())
        state = start_guidance(self.path, x, y, v)
        return replace(state, segment=first) if first else state

    def _drift_estimate(self) -> tuple[float, float]:
        """The planned-path guidance's drift estimate, carried over when the path is planned again
        on the same mission (a resume, a set-current); zero for a new mission."""
        return self._guidance.drift if isinstance(self._guidance, PathState) else (0.0, 0.0)

    @property
    def planned_path(self) -> PlannedPath | None:
        """The path the guidance follows (while tracking), else the route's plan from the waypoint
        the next start heads for (without the approach from the boat); None on the polyline or with
        no mission."""
        if isinstance(self._guidance, PathState):
            return self._guidance.plan
        if self.p.guidance.turns != "fillet" or not self.path.waypoints:
            return None
        first = self.start_waypoint if 0 <= self.start_waypoint < len(self.path.waypoints) else 0
        cached = self._route_plan
        # (identity: set_mission and set_params replace the objects; a UI asks every tick)
        if cached is None or cached[0] is not self.path or cached[1] is not self.p or cached[2] != first:
            cached = self._route_plan = (self.path, self.p, first, self._plan(first, None))
        return cached[3]

    @property
    def current_waypoint(self) -> int:
        """The waypoint the guidance heads for (the next start's, when not tracking)."""
        return self._guidance.segment if self._guidance is not None else self.start_waypoint

    def set_params(self, params: SupervisorParams) -> str | None:
        """Other gains and thresholds (the operator's ``param`` event); refused (the reason returned)
        unless the chart is at rest in one of ``MISSION_LOAD_STATES``, or when a value the chart's
        timers are built from changes (that takes a new run)."""
        if self.chart.active not in MISSION_LOAD_STATES:
            return f"not_in_{self.chart.active}"
        old = self.p
        if (params.initial_heading_duration_s, params.hold_timeout_s) != (old.initial_heading_duration_s,
                                                                           old.hold_timeout_s):
            return "chart_timers_need_a_new_run"
        self.configured = params
        detect = params.rough_water.detect
        self._use_profile(detect == "always" or (detect == "auto" and self.rough_water))
        self.failsafes.set_params(params.failsafe)
        self._axes["throttle"].smc, self._axes["throttle"].motion = params.throttle_smc, params.throttle_motion
        self._axes["steering"].smc, self._axes["steering"].motion = params.steering_smc, params.steering_motion
        return None

    def step(self, i: SupervisorInputs) -> SupervisorOutput:
        self._inputs = i
        self._dt = i.dt
        self._refused_now = []
        t = i.t
        if not self._started:
            self.chart.start(t, self)
            self._started = True
        for name in i.events:
            if name not in OPERATOR_EVENTS and name != "fault":
                self._refuse(name, ["unknown_event"])
        if "estop" in i.events:
            self.estop_latched = True
        if "fault" in i.events:
            self.fault_latched = True
        if self.chart.in_state("Safe") and ("reset" in i.events or ("arm" in i.events and not i.estop_line)):
            # A fresh arm (or a reset) after Recovery: the latches clear here and nowhere else.
            self.estop_latched = False
            self.fault_latched = False
            self.failsafes.reset()
        self._take_mode_event(i)
        self._take_waypoint_event(i)
        if i.encoder_implausible:
            self._encoder_untrusted = True
        if self.chart.in_state("Safe") and "arm" in i.events:
            self._encoder_untrusted = False  # a fresh arm checks the encoders again
        self._feedback_ok = not self._encoder_untrusted and i.encoder_age_s <= self.p.failsafe.encoder_stale_s
        outside = i.geofence_breach
        if not outside and self.geofence is not None and i.position is not None:
            outside = self.geofence.breached(i.position[0], i.position[1])
        action, fs_events = self.failsafes.update(
            FailsafeInputs(
                t=t,
                estop=self.estop_latched or i.estop_line,
                throttle_deg=i.throttle_deg,
                steering_deg=i.steering_deg,
                gps_age_s=i.gps_age_s,
                gyro_age_s=i.gyro_age_s,
                encoder_age_s=i.encoder_age_s,
                armed=self.armed,
                in_recovery=self.chart.in_state("Recovery"),
                software_fault=self.fault_latched,
                gps_status=i.gps_status,
                gps_glitch_age_s=i.gps_glitch_age_s,
                gyro_implausible=i.gyro_implausible,
                encoder_implausible=i.encoder_implausible,
                servo_stalled=self._servo_stalled(i),
                dac_ack_age_s=i.dac_ack_age_s,
                operator_age_s=i.operator_age_s,
                outside_geofence=outside,
                lateness_s=i.lateness_s,
            )
        )
        self.failsafe_action = action if self.chart.in_state("Operating") else Action.NONE
        if self.chart.active == "InitialHeading":
            self._leg_wobble.add(t - self._leg_t0, i.psi_rel)
            speed = math.hypot(*i.velocity) if i.velocity else 0.0
            if speed >= self.p.heading_fit_gate.min_speed_mps:
                for fix in i.new_fixes:
                    self._leg.append((fix.t, fix.x, fix.y, i.psi_rel))
        transition = self.chart.step(t, i.events, self)
        if transition is None:
            for ev in ("arm", "start", "resume", "disarm", "stop", "reset"):
                if ev in i.events and not any(r["event"] == ev for r in self._refused_now):
                    self._refuse(ev, [f"not_in_{self.chart.active}"])
        self.refusals.extend(self._refused_now)
        self._outputs = {}
        self._command = self._control(self.chart.active, i)
        fit_out, offset_out = self._finished_fit, self._finished_offset
        self._finished_fit = self._finished_offset = None
        if fit_out is not None and fit_out is self._fit:
            self._fit_reported = True  # (a retried leg has started a new fit: that one is not reported yet)
        o = self._outputs
        return SupervisorOutput(
            self.chart.active,
            self._command,
            transition,
            tuple(fs_events),
            self._guidance_out,
            o.get("psi_d"),
            o.get("speed"),
            o.get("speed_d"),
            o.get("throttle_sp"),
            o.get("steering_sp"),
            fit_out,
            offset_out,
            tuple(self._refused_now),
        )

    # --------------------------------------------------------------- control
    def _axis_volts(self, axis: str, theta: float | None, rate: float, target: float, recovery: bool = False) -> float:
        """Generic SMC (Eqs. 4-11..4-19) driving one servo along a rate-limited profile to ``target``."""
        ax = self._axes[axis]
        if theta is None or not self._feedback_ok:
            return 0.0  # never servo on stale or untrusted encoder feedback: amplifiers off
        motion = self.p.recovery_motion if recovery else ax.motion
        ax.profile = rate_limited_profile(ax.profile, target, motion.max_rate_deg_s, motion.max_accel_deg_s2, self._dt)
        self._outputs[f"{axis}_sp"] = ax.profile.position
        ax.smc_state, out = generic_smc_step(
            ax.smc_state, theta, rate, ax.profile.position, ax.profile.velocity, ax.profile.acceleration, ax.smc, self._dt
        )
        return out.u

    def _control(self, state: str, i: SupervisorInputs) -> ServoCommand:
        self._guidance_out = None  # _track sets this tick's
        if state in ("Idle", "Safe"):
            return ServoCommand.zero()
        if state == "Recovery":
            self._never_behind_the_arm(i.t, i.throttle_deg)
            return ServoCommand(self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, 0.0, recovery=True), 0.0)
        if state in ("Armed", "Done"):
            return ServoCommand(
                self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, 0.0, recovery=(state == "Done")),
                self._axis_volts("steering", i.steering_deg, i.steering_rate, 0.0),
            )
        if state == "Hold":
            self._never_behind_the_arm(i.t, i.throttle_deg)
            return ServoCommand(
                self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, 0.0, recovery=True),
                self._axis_volts("steering", i.steering_deg, i.steering_rate, self._hold_steering_deg),
            )
        if state == "InitialHeading":
            self._leg_speed_d = min(
                self.p.initial_heading_speed_mps, self._leg_speed_d + self.p.initial_heading_accel_mps2 * i.dt
            )
            accel_d = self.p.initial_heading_accel_mps2 if self._leg_speed_d < self.p.initial_heading_speed_mps else 0.0
            speed = math.hypot(*i.velocity) if i.velocity else 0.0
            throttle_cmd = self._surge_command(speed, self._leg_speed_d, accel_d, i)
            # "Forcing the boat to move along the direction of its initial orientation" (Sec. 4.1.1):
            # hold the gyro's relative heading at 0; the absolute heading is not known yet.
            return ServoCommand(throttle_cmd, self._hold_relative_heading(i, 0.0))
        if state in ("Tracking", "LosFixedThrottle"):
            return self._track(i, fixed_throttle=state == "LosFixedThrottle")
        sel = self.selected
        if state == "PointToPoint":
            assert sel.throttle_deg is not None and sel.steering_deg is not None
            return ServoCommand(
                self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, sel.throttle_deg),
                self._axis_volts("steering", i.steering_deg, i.steering_rate, sel.steering_deg),
            )
        if state == "Prescribed":
            assert sel.profile is not None
            throttle_d, steering_d = sel.profile.at(i.t - self._mode_started_t)
            return ServoCommand(
                self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, throttle_d),
                self._axis_volts("steering", i.steering_deg, i.steering_rate, steering_d),
            )
        if state == "SpeedHeadingHold":
            return self._speed_heading_hold(i)
        return ServoCommand.zero()

    # How long after Recovery / Hold begins the arm may still be coasting from its earlier motion.
    COAST_S = 0.3

    def _never_behind_the_arm(self, t: float, theta: float | None) -> None:
        """Recovery and Hold bring the throttle arm to neutral.  While the arm still coasts from its
        earlier motion toward neutral (the first ``COAST_S``), a profile left behind it restarts at
        rest where the arm is, so the controller never drives the arm back out and then has it
        overshoot the profile's rate limit catching up."""
        ax = self._axes["throttle"]
        pos = ax.profile.position
        since = self.chart.time_in(self.chart.active, t)
        if since <= self.COAST_S and theta is not None and theta * pos >= 0.0 and abs(theta) < abs(pos):
            ax.restart(theta, 0.0)

    def _hold_relative_heading(self, i: SupervisorInputs, psi_rel_d: float) -> float:
        """The heading SMC holding the gyro's relative heading at ``psi_rel_d`` -> wheel volts."""
        self._heading_smc, hold = heading_smc_step(
            self._heading_smc, i.psi_rel, i.psi_rate or 0.0, psi_rel_d, 0.0, 0.0, self.p.heading, i.dt
        )
        if self.p.structure == "direct":
            return hold.u
        return self._axis_volts("steering", i.steering_deg, i.steering_rate, hold.u)

    def _surge_command(
        self, speed: float, speed_d: float, accel_d: float, i: SupervisorInputs, floor: float | None = None
    ) -> float:
        if self._surge_last_t is None or i.t - self._surge_last_t > 1.5 * i.dt:
            # A new stretch of surge control (a resume from Hold, a mode switch back, a re-arm): the
            # speed filter restarts at the speed now instead of at the last one it saw.
            self._surge = SurgeSmcState(self._surge.x_s, self._surge.x_s_int, None)
        self._surge_last_t = i.t
        self._surge, out = surge_smc_step(self._surge, speed, speed_d, accel_d, self.p.surge, i.dt, floor)
        self._outputs["speed"] = speed
        self._outputs["speed_d"] = speed_d
        if self.p.structure == "direct":
            return out.u
        return self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, out.u)

    def _heading_command(
        self, i: SupervisorInputs, psi: float, psi_target: float, speed: float, rate_target: float = 0.0
    ) -> float:
        """Heading reference model -> heading SMC on the absolute heading -> wheel volts.  ``rate_target``:
        the turn rate of a planned arc (curvature times speed), fed forward to the reference model."""
        assert i.psi_rate is not None
        self._psi_ref = heading_reference_step(self._psi_ref, psi_target, self.p.heading_reference, i.dt, speed,
                                               rate_target)
        ref = self._psi_ref
        self._outputs["psi_d"] = ref.position
        self._heading_smc, out = heading_smc_step(
            self._heading_smc, psi, i.psi_rate, ref.position, ref.velocity, ref.acceleration, self.p.heading, i.dt
        )
        self._heading_u = out.u
        if self.p.structure == "direct":
            return out.u
        return self._axis_volts("steering", i.steering_deg, i.steering_rate, out.u)

    def _track(self, i: SupervisorInputs, fixed_throttle: bool) -> ServoCommand:
        assert self._guidance is not None
        psi = self._absolute_psi(i)
        if i.position is None or i.velocity is None or psi is None or i.psi_rate is None:
            return ServoCommand.zero()
        if isinstance(self._guidance, PathState):
            self._guidance, g = path_los_step(self._guidance, i.position[0], i.position[1], self.p.guidance, i.dt)
        else:
            self._guidance, g = los_step(self._guidance, self.path, i.position[0], i.position[1], self.p.guidance)
        self._guidance_out = g
        if g.complete:
            self.mission_complete = True
        if self.p.surge_speed_source == "along_track":
            speed = i.velocity[0] * g.tangent[0] + i.velocity[1] * g.tangent[1]
        else:
            speed = i.velocity[0] * math.cos(psi) + i.velocity[1] * math.sin(psi)
        steering_cmd = self._heading_command(i, psi, g.psi_d, speed, g.curvature * speed)
        if fixed_throttle:
            assert self.selected.throttle_deg is not None
            self._outputs["speed"] = speed
            throttle_cmd = self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, self.selected.throttle_deg)
        else:
            throttle_cmd = self._surge_command(speed, g.surge_speed_d, g.surge_accel_d, i, self._steerage_floor())
        return ServoCommand(throttle_cmd, steering_cmd)

    def _steerage_floor(self) -> float | None:
        return None if self.p.structure == "direct" else steerage_floor(self._heading_u, self.p)

    def _speed_heading_hold(self, i: SupervisorInputs) -> ServoCommand:
        sel = self.selected
        assert sel.speed_mps is not None
        speed = self._speed_along_heading(i)
        if speed is None:
            return ServoCommand.zero()
        # The speed setpoint ramps to the commanded speed at the leg's acceleration.
        accel = self.p.initial_heading_accel_mps2
        gap = sel.speed_mps - self._mode_speed_d
        step = max(-accel * i.dt, min(accel * i.dt, gap))
        self._mode_speed_d += step
        accel_d = step / i.dt if i.dt > 0 and abs(step) < abs(gap) else 0.0
        throttle_cmd = self._surge_command(speed, self._mode_speed_d, accel_d, i)
        psi = self._absolute_psi(i)
        if sel.heading_deg is not None and psi is not None and i.psi_rate is not None:
            return ServoCommand(throttle_cmd, self._heading_command(i, psi, compass_deg_to_psi(sel.heading_deg), speed))
        return ServoCommand(throttle_cmd, self._hold_relative_heading(i, self._hold_psi_rel))
