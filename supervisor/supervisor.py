"""The supervisory algorithm of Sec. 4.1.1: the boat's chart, its failsafes and its controllers.

The chart (data, drawn by ``Chart.to_mermaid``)::

    Operating { Idle -> Armed -> InitialHeading -> Tracking -> Done }
    Operating --(any failsafe asking for recovery: e-stop, envelope, stale sensor)--> Recovery
    Recovery --[throttle at neutral]--> Safe --reset--> Idle       (latched until the operator resets)

What each state commands (Sec. 4.1, 4.1.4):

* Idle, Safe: 0 V on both servo amplifiers.
* Armed: both axes held at neutral/centre by the generic SMC; the gyro bias is
  measured at rest.
* InitialHeading: the surge SMC tracks a speed ramp to the leg's cruise speed
  while the heading SMC holds the gyro's relative heading (the boat runs
  straight along its initial orientation); the fixes are recorded and fitted
  (``supervisor.initial_heading``) when the leg's time is up.
* Tracking: LOS guidance (``supervisor.guidance``) -> a heading reference model
  -> heading SMC, and the speed profile -> surge SMC, on observer estimates.
  With ``structure = "cascade"`` (default) the tracking SMCs output the
  throttle-arm and wheel angles they want, and the generic SMC (Eqs. 4-11..4-19)
  drives each servo to that angle on encoder feedback; with ``"direct"`` the
  tracking SMCs' output is the servo voltage itself, as in the dissertation.
* Done: the throttle arm returns to neutral along the deceleration profile.
* Recovery: the throttle arm returns to neutral along the user-defined velocity
  profile under the generic SMC (never an instant cut); the steering gets 0 V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from drivers.signals import ServoCommand, wrap_pi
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
from supervisor.failsafe import Action, FailsafeEvent, FailsafeInputs, FailsafeMonitor, FailsafeParams
from supervisor.guidance import GuidanceOutput, GuidanceState, LosParams, los_step, start_guidance
from supervisor.initial_heading import HeadingFit, HeadingFitGate, fit_heading
from supervisor.mission import LocalPath


def _throttle_smc() -> GenericSmcParams:
    return GenericSmcParams()


def _steering_smc() -> GenericSmcParams:
    return GenericSmcParams()


def _surge_cascade() -> SurgeSmcParams:
    return SurgeSmcParams(output_offset=10.0, output_min=0.0, output_max=50.0)


def _heading_cascade() -> HeadingSmcParams:
    return HeadingSmcParams(output_min=-120.0, output_max=120.0)


@dataclass(frozen=True, slots=True)
class AxisMotionParams:
    """Limits of the setpoint profiles handed to the generic SMC (deg/s, deg/s^2)."""

    max_rate_deg_s: float = field(default=60.0, metadata={"range": (0.1, 1000.0)})
    max_accel_deg_s2: float = field(default=400.0, metadata={"range": (0.1, 1e5)})


def _steering_motion() -> AxisMotionParams:
    return AxisMotionParams(max_rate_deg_s=90.0, max_accel_deg_s2=600.0)


def _recovery_motion() -> AxisMotionParams:
    return AxisMotionParams(max_rate_deg_s=8.0, max_accel_deg_s2=8.0)


@dataclass(frozen=True, slots=True)
class SupervisorParams:
    structure: Literal["cascade", "direct"] = "cascade"
    # The speed the surge SMC controls in Tracking: "along_track" is the dissertation's xbar_dot (the
    # velocity projected on the active segment, Sec. 4.1.2); it drops by cos(turn angle) the instant
    # the segment switches, and the SMC then opens the throttle in the middle of the turn.
    # "heading_axis" projects the velocity on the boat's heading instead (its surge speed over ground).
    surge_speed_source: Literal["heading_axis", "along_track"] = "heading_axis"
    initial_heading_duration_s: float = field(default=10.0, metadata={"range": (2.0, 120.0)})
    initial_heading_speed_mps: float = field(default=3.0, metadata={"range": (0.3, 8.0)})
    initial_heading_accel_mps2: float = field(default=0.5, metadata={"range": (0.01, 5.0)})
    heading_fit_gate: HeadingFitGate = field(default_factory=HeadingFitGate)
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
    failsafe: FailsafeParams = field(default_factory=FailsafeParams)


STATES: tuple[StateSpec, ...] = (
    StateSpec("Operating", initial="Idle", doc="normal operation; every failsafe watches it"),
    StateSpec("Idle", parent="Operating", entry="zero_outputs", doc="servo amplifiers at 0 V"),
    StateSpec("Armed", parent="Operating", entry="arm", doc="axes held at neutral; gyro bias measured at rest"),
    StateSpec("InitialHeading", parent="Operating", entry="start_leg", exit="finish_leg", doc="LS heading leg"),
    StateSpec("Tracking", parent="Operating", entry="start_tracking", doc="LOS + surge/heading SMC"),
    StateSpec("Done", parent="Operating", entry="start_stopping", doc="mission complete; throttle to neutral"),
    StateSpec("Recovery", entry="start_recovery", doc="throttle to neutral on the deceleration profile, 0 V steering"),
    StateSpec("Safe", entry="zero_outputs", doc="at rest; latched until the operator resets"),
)

TRANSITIONS: tuple[TransitionSpec, ...] = (
    TransitionSpec("Operating", "Recovery", guard="failsafe_recovery", cause="failsafe", priority=True),
    TransitionSpec("Idle", "Armed", event="arm", guard="arming_checks", cause="operator arm"),
    TransitionSpec("Armed", "Idle", event="disarm", cause="operator disarm"),
    TransitionSpec("Armed", "InitialHeading", event="start", guard="ready_to_start", cause="operator start"),
    TransitionSpec("InitialHeading", "Tracking", guard="leg_done_fit_ok", cause="initial heading fitted"),
    TransitionSpec("InitialHeading", "Recovery", guard="leg_done_fit_failed", cause="initial heading fit failed"),
    TransitionSpec("Tracking", "Done", guard="mission_complete", cause="mission complete"),
    TransitionSpec("Done", "Idle", event="disarm", guard="throttle_at_neutral", cause="operator disarm"),
    TransitionSpec("Recovery", "Safe", guard="throttle_at_neutral", cause="throttle arm at neutral"),
    TransitionSpec("Safe", "Idle", event="reset", cause="operator reset"),
)


def build_chart() -> Chart:
    return Chart(STATES, TRANSITIONS, initial="Operating")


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


@dataclass(frozen=True, slots=True)
class Fix:
    t: float
    x: float
    y: float


@dataclass(frozen=True, slots=True)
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


@dataclass(frozen=True, slots=True)
class SupervisorOutput:
    state: str
    command: ServoCommand
    transition: TransitionRecord | None
    failsafe_events: tuple[FailsafeEvent, ...]
    guidance: GuidanceOutput | None
    psi_d: float | None
    speed: float | None
    speed_d: float | None
    throttle_setpoint_deg: float | None
    steering_setpoint_deg: float | None
    heading_fit: HeadingFit | None  # the leg's fit, on the tick it completes
    initial_psi_offset: float | None  # psi_0 for the heading reference, on that tick


class Supervisor:
    """The chart plus the controllers it starts and stops; one ``step`` per tick."""

    def __init__(self, params: SupervisorParams, path: LocalPath) -> None:
        self.p = params
        self.path = path
        self.chart = build_chart()
        self.failsafes = FailsafeMonitor(params.failsafe)
        self.failsafe_action = Action.NONE
        self._inputs: SupervisorInputs | None = None
        self._surge = SurgeSmcState()
        self._heading_smc = HeadingSmcState()
        self._axes = {
            "throttle": _Axis(params.throttle_smc, params.throttle_motion),
            "steering": _Axis(params.steering_smc, params.steering_motion),
        }
        self._dt = 0.0
        self._psi_ref = ProfileState(0.0, 0.0, 0.0)
        self._guidance: GuidanceState | None = None
        self._guidance_out: GuidanceOutput | None = None
        self._leg: list[tuple[float, float, float, float]] = []
        self._leg_speed_d = 0.0
        self._fit: HeadingFit | None = None
        self._fit_reported = False
        self._psi_offset: float | None = None
        self.mission_complete = False
        self.estop_latched = False
        self.fault_latched = False
        self.refused: tuple[str, ...] = ()
        self._command = ServoCommand.zero()
        self._outputs: dict[str, float | None] = {}
        self._started = False

    # ----------------------------------------------------------------- guards
    def guard_failsafe_recovery(self, t: float) -> bool:
        return self.failsafe_action >= Action.RECOVERY

    def guard_arming_checks(self, t: float) -> bool:
        i = self._inputs
        assert i is not None
        failed = []
        if i.gps_age_s > self.p.failsafe.gps_stale_s:
            failed.append("gps_fresh")
        if i.gyro_age_s > self.p.failsafe.gyro_stale_s:
            failed.append("gyro_fresh")
        if i.encoder_age_s > self.p.failsafe.encoder_stale_s or i.throttle_deg is None:
            failed.append("encoders_fresh")
        env = self.p.failsafe.envelope
        if i.throttle_deg is not None and not env.throttle_min_deg <= i.throttle_deg <= env.throttle_max_deg:
            failed.append("throttle_in_envelope")
        if i.steering_deg is not None and not env.steering_min_deg <= i.steering_deg <= env.steering_max_deg:
            failed.append("steering_in_envelope")
        if len(self.path.waypoints) < 1:
            failed.append("mission_loaded")
        self.refused = tuple(failed)
        return not failed

    def guard_ready_to_start(self, t: float) -> bool:
        i = self._inputs
        return i is not None and i.bias_ready and i.position is not None

    def _leg_done(self, t: float) -> bool:
        return self.chart.time_in("InitialHeading", t) >= self.p.initial_heading_duration_s

    def guard_leg_done_fit_ok(self, t: float) -> bool:
        return self._leg_done(t) and self._fit_leg().ok

    def guard_leg_done_fit_failed(self, t: float) -> bool:
        return self._leg_done(t) and not self._fit_leg().ok

    def guard_mission_complete(self, t: float) -> bool:
        return self.mission_complete

    def guard_throttle_at_neutral(self, t: float) -> bool:
        i = self._inputs
        return (
            i is not None
            and i.throttle_deg is not None
            and abs(i.throttle_deg) <= self.p.neutral_tolerance_deg
            and abs(self._axes["throttle"].profile.position) < 1e-9
        )

    # ---------------------------------------------------------------- actions
    def action_zero_outputs(self, t: float) -> None:
        self._command = ServoCommand.zero()

    def action_arm(self, t: float) -> None:
        i = self._inputs
        self._axes["throttle"].restart(i.throttle_deg if i and i.throttle_deg is not None else 0.0, 0.0)
        self._axes["steering"].restart(i.steering_deg if i and i.steering_deg is not None else 0.0, 0.0)

    def action_start_leg(self, t: float) -> None:
        self._heading_smc = HeadingSmcState()
        self._leg = []
        self._fit = None
        self._fit_reported = False
        self._surge = SurgeSmcState()
        self._leg_speed_d = 0.0

    def action_finish_leg(self, t: float) -> None:
        self._fit_leg()

    def action_start_tracking(self, t: float) -> None:
        i = self._inputs
        assert i is not None and i.position is not None
        v = math.hypot(*i.velocity) if i.velocity else 0.0
        self._guidance = start_guidance(self.path, i.position[0], i.position[1], v)
        psi = self._absolute_psi(i)
        self._psi_ref = ProfileState(psi if psi is not None else 0.0, i.psi_rate or 0.0, 0.0)
        self._heading_smc = HeadingSmcState()

    def action_start_stopping(self, t: float) -> None:
        self._sync_throttle_profile()

    def action_start_recovery(self, t: float) -> None:
        self._sync_throttle_profile()

    def _sync_throttle_profile(self) -> None:
        """Start the deceleration profile where the arm is; keep its motion only if it already heads to neutral."""
        i = self._inputs
        ax = self._axes["throttle"]
        theta = i.throttle_deg if i and i.throttle_deg is not None else ax.profile.position
        rate = i.throttle_rate if i else 0.0
        limit = self.p.recovery_motion.max_rate_deg_s
        toward_neutral = rate * theta < 0.0
        ax.restart(theta, max(-limit, min(limit, rate)) if toward_neutral else 0.0)

    def _absolute_psi(self, i: SupervisorInputs) -> float | None:
        """The observer's psi; on the tick the leg's fit completes, the runtime has not yet applied
        the new offset to the heading reference and the observers, so add it here."""
        if i.psi is None:
            return None
        if self._fit is not None and not self._fit_reported and self._psi_offset is not None:
            return i.psi + self._psi_offset
        return i.psi

    # ------------------------------------------------------------ the leg fit
    def _fit_leg(self) -> HeadingFit:
        if self._fit is None:
            if self._leg:
                times, xs, ys, rels = zip(*self._leg)
                x0, y0 = xs[0], ys[0]
                fit = fit_heading(
                    list(times), [x - x0 for x in xs], [y - y0 for y in ys], self.p.heading_fit_gate
                )
                mean_rel = sum(rels) / len(rels)
                self._psi_offset = wrap_pi(fit.heading - mean_rel) if fit.ok else None
            else:
                fit = fit_heading([], [], [], self.p.heading_fit_gate)
            self._fit = fit
        return self._fit

    # ------------------------------------------------------------------ step
    def step(self, i: SupervisorInputs) -> SupervisorOutput:
        self._inputs = i
        self._dt = i.dt
        t = i.t
        if "estop" in i.events:
            self.estop_latched = True
        if "fault" in i.events:
            self.fault_latched = True
        if "reset" in i.events and self.chart.in_state("Safe"):
            self.estop_latched = False
            self.fault_latched = False
            self.failsafes.reset()
        if not self._started:
            self.chart.start(t, self)
            self._started = True
        armed = not (self.chart.in_state("Idle") or self.chart.in_state("Safe") or self.chart.in_state("Recovery"))
        action, fs_events = self.failsafes.update(
            FailsafeInputs(
                t,
                self.estop_latched,
                i.throttle_deg,
                i.steering_deg,
                i.gps_age_s,
                i.gyro_age_s,
                i.encoder_age_s,
                armed,
                self.fault_latched,
            )
        )
        self.failsafe_action = action if self.chart.in_state("Operating") else Action.NONE
        if self.chart.active == "InitialHeading":
            speed = math.hypot(*i.velocity) if i.velocity else 0.0
            if speed >= self.p.heading_fit_gate.min_speed_mps:
                for fix in i.new_fixes:
                    self._leg.append((fix.t, fix.x, fix.y, i.psi_rel))
        record = self.chart.step(t, i.events, self)
        self._outputs = {}
        self._guidance_out = None
        self._command = self._control(self.chart.active, i)
        fit_out: HeadingFit | None = None
        offset_out: float | None = None
        if self._fit is not None and not self._fit_reported and self.chart.active != "InitialHeading":
            fit_out, offset_out = self._fit, self._psi_offset
            self._fit_reported = True
        o = self._outputs
        return SupervisorOutput(
            self.chart.active,
            self._command,
            record,
            tuple(fs_events),
            self._guidance_out,
            o.get("psi_d"),
            o.get("speed"),
            o.get("speed_d"),
            o.get("throttle_sp"),
            o.get("steering_sp"),
            fit_out,
            offset_out,
        )

    # --------------------------------------------------------------- control
    def _axis_volts(self, axis: str, theta: float | None, rate: float, target: float, recovery: bool = False) -> float:
        """Generic SMC (Eqs. 4-11..4-19) driving one servo along a rate-limited profile to ``target``."""
        ax = self._axes[axis]
        if theta is None:
            return 0.0
        motion = self.p.recovery_motion if recovery else ax.motion
        ax.profile = rate_limited_profile(ax.profile, target, motion.max_rate_deg_s, motion.max_accel_deg_s2, self._dt)
        self._outputs[f"{axis}_sp"] = ax.profile.position
        ax.smc_state, out = generic_smc_step(
            ax.smc_state, theta, rate, ax.profile.position, ax.profile.velocity, ax.profile.acceleration, ax.smc, self._dt
        )
        return out.u

    def _control(self, state: str, i: SupervisorInputs) -> ServoCommand:
        if state in ("Idle", "Safe"):
            return ServoCommand.zero()
        if state == "Recovery":
            return ServoCommand(self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, 0.0, recovery=True), 0.0)
        if state in ("Armed", "Done"):
            return ServoCommand(
                self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, 0.0, recovery=(state == "Done")),
                self._axis_volts("steering", i.steering_deg, i.steering_rate, 0.0),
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
            self._heading_smc, hold = heading_smc_step(
                self._heading_smc, i.psi_rel, i.psi_rate or 0.0, 0.0, 0.0, 0.0, self.p.heading, i.dt
            )
            wheel = self._axis_volts("steering", i.steering_deg, i.steering_rate, hold.u)
            return ServoCommand(throttle_cmd, wheel)
        if state == "Tracking":
            return self._track(i)
        return ServoCommand.zero()

    def _surge_command(self, speed: float, speed_d: float, accel_d: float, i: SupervisorInputs) -> float:
        self._surge, out = surge_smc_step(self._surge, speed, speed_d, accel_d, self.p.surge, i.dt)
        self._outputs["speed"] = speed
        self._outputs["speed_d"] = speed_d
        if self.p.structure == "direct":
            return out.u
        return self._axis_volts("throttle", i.throttle_deg, i.throttle_rate, out.u)

    def _track(self, i: SupervisorInputs) -> ServoCommand:
        assert self._guidance is not None
        psi = self._absolute_psi(i)
        if i.position is None or i.velocity is None or psi is None or i.psi_rate is None:
            return ServoCommand.zero()
        self._guidance, g = los_step(self._guidance, self.path, i.position[0], i.position[1], self.p.guidance)
        self._guidance_out = g
        if g.complete:
            self.mission_complete = True
        if self.p.surge_speed_source == "along_track":
            speed = i.velocity[0] * g.tangent[0] + i.velocity[1] * g.tangent[1]
        else:
            speed = i.velocity[0] * math.cos(psi) + i.velocity[1] * math.sin(psi)
        throttle_cmd = self._surge_command(speed, g.surge_speed_d, g.surge_accel_d, i)
        self._psi_ref = heading_reference_step(self._psi_ref, g.psi_d, self.p.heading_reference, i.dt, speed)
        ref = self._psi_ref
        self._outputs["psi_d"] = ref.position
        self._heading_smc, out = heading_smc_step(
            self._heading_smc, psi, i.psi_rate, ref.position, ref.velocity, ref.acceleration, self.p.heading, i.dt
        )
        if self.p.structure == "direct":
            return ServoCommand(throttle_cmd, out.u)
        return ServoCommand(throttle_cmd, self._axis_volts("steering", i.steering_deg, i.steering_rate, out.u))
