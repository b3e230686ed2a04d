"""Headless simulated missions: the core against the simulated boat on lockstep time.

``run_headless`` builds the simulated boat and the core, plays the operator's
script (select the mode, arm, then start once the gyro bias window has passed),
applies the fault injections (``hil.sim.faults``), runs the loop until the mode is
done (plus a settling time), the chart reaches Safe, or the duration runs out,
and returns the summary of the issue (tracking, observers against truth, loop
cost, events, failsafes, recovery).  An interactive run (``hil.ui``) uses the
same runner with no script, its own hooks, and no stop when done.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

from common.numeric import ordered_sum
from hil.core.loop import LockstepClock, Loop, WallClock, loop_summary, ticks_for
from hil.core.realtime import SlackCollector, realtime_process
from hil.core.recording import RunLog, log_failed_text, record_run_header, wall_clock_utc
from hil.core.runtime import Core
from hil.sim.config import SimConfig
from hil.sim.harness import SimHarness, build_sim_core
from hil.sim.metrics import RunMetrics
from supervisor.mission import Mission
from supervisor.modes import MODE_STATES
from supervisor.path_planner import PathElement
from supervisor.supervisor import planned_paths

if TYPE_CHECKING:
    from hil.sim.faults import Injection


@dataclass
class OperatorScript:
    """The headless operator: arm at ``arm_at_s``, start ``start_after_armed_s`` after arming.
    With ``mode`` (a ``mode`` event's arguments, ``supervisor.modes``), that mode is selected
    on the tick of the arm; ``post`` hands the events to the core."""

    arm_at_s: float
    start_after_armed_s: float
    mode: dict[str, Any] | None = None
    _armed_posted: bool = False
    _start_posted: bool = False

    def post(self, t: float, core: Core) -> None:
        for ev in self.events(t):
            core.post_event(ev, self.mode if ev == "mode" else None)

    def events(self, t: float) -> list[str]:
        out = []
        if not self._armed_posted and t >= self.arm_at_s:
            if self.mode is not None:
                out.append("mode")
            out.append("arm")
            self._armed_posted = True
        elif self._armed_posted and not self._start_posted and t >= self.arm_at_s + self.start_after_armed_s:
            out.append("start")
            self._start_posted = True
        return out


def run_headless(
    cfg: SimConfig,
    mission: Mission,
    *,
    seed: int,
    sea_state: int,
    duration_s: float | None,
    realtime: bool = False,
    harness: SimHarness | None = None,
    log: RunLog | None = None,
    command: str = "hil sim --headless",
    mode: dict[str, Any] | None = None,
    injections: list[Injection] | None = None,
    scripted_operator: bool = True,
    hooks: list[Callable[[float], None]] | None = None,
    after_tick: list[Callable[[float], None]] | None = None,
    stop: Callable[[], bool] | None = None,
    stop_when_done: bool = True,
) -> dict[str, Any]:
    """Run the operator's script to the end of the mission; ``harness`` (e.g. the wire harness of
    ``hil.sim.wire``) replaces the in-memory one, and is closed at the end either way.

    With ``log`` (a ``hil.core.recording.RunLog``: ``hil.record.field_log.LogWriter``; the harness must have been built with it, so its
    transports are tapped) the run, config, mission and the simulator's truth are recorded too,
    and the log is closed at the end; the summary gives ``log_path`` and the log's status.

    ``mode``: the mode the scripted operator selects (default tracking); ``injections``: faults
    (``hil.sim.faults``); ``scripted_operator=False``: no script (an operator drives the core through
    ``hooks``, each called with the tick time before the read, and ``after_tick``, after the
    tick's write); ``stop``: asked after each tick whether to end the run (a signal handler's flag);
    ``stop_when_done=False``: run on after Done/Safe until ``duration_s`` (may be ``math.inf``) or
    ``stop``.  ``duration_s=None``: until the mission ends (Done, Safe; a Hold that times out ends in
    Safe), under the ceiling of ``duration_ceiling_s``; the summary's ``stopped_by`` says which
    rule ended the run (``done``, ``safe``, ``duration``, ``ceiling`` or ``stop``)."""
    if harness is None:
        harness = build_sim_core(cfg, mission, sea_state, seed, log=log)
    realtime = realtime or harness.needs_wall_clock
    core, world = harness.core, harness.world
    ceiling = duration_s is None
    if duration_s is None:
        truth0 = world.truth()
        duration_s = duration_ceiling_s(cfg, mission, (truth0.x, truth0.y))
    stopped_by: list[str] = []
    write_truth = None
    if log is not None:
        # A lockstep run starts when its simulated GPS clock does: two runs of a seed log the same bytes.
        start_utc = wall_clock_utc() if realtime else cfg.sim.gps.start_utc
        record_run_header(log, cfg, mission, command=command, seed=seed, sea_state=sea_state, start_utc=start_utc)
        write_truth = log.writer("/truth")
        if log.error is None and core.on_log_error is None:  # (one not created was said when opened; a
            core.on_log_error = _say_log_failed                  # core process says it in its own log)
    metrics = RunMetrics()
    script = OperatorScript(cfg.scenario.arm_at_s, cfg.scenario.start_after_armed_s, mode) if scripted_operator else None
    faults = None
    if injections:
        from hil.sim.faults import FaultPlan

        faults = FaultPlan(injections, harness, log)
    done_since: list[float] = []
    recovery = RecoveryMetrics(cfg.supervisor.recovery_motion.max_rate_deg_s)

    def before_read(t: float) -> None:
        if faults is not None:
            faults.before_advance(t)
        harness.advance_to(t)
        if faults is not None:
            faults.before_tick(t)
        if script is not None:
            script.post(t, core)
        for hook in hooks or ():
            hook(t)

    def should_stop(t: float) -> bool:
        for hook in after_tick or ():
            hook(t)
        truth = world.truth()
        metrics.update(core, truth)
        recovery.update(t, core.supervisor.chart.active, world.throttle.omega)
        if write_truth is not None:
            write_truth(t, truth.x, truth.y, truth.psi, truth.vx, truth.vy, truth.r, truth.throttle_deg, truth.steering_deg)
        if stop is not None and stop():
            stopped_by.append("stop")
            return True
        state = core.supervisor.chart.active
        if stop_when_done and state in ("Done", "Safe"):
            if not done_since:
                done_since.append(t)
            if t - done_since[0] >= cfg.scenario.stop_after_done_s:
                stopped_by.append("done" if state == "Done" else "safe")
                return True
        elif done_since:  # left Done/Safe (a re-arm): the next Done/Safe waits its own time
            done_since.clear()
        return False

    clock = WallClock() if realtime else LockstepClock()
    loop = Loop(cfg.loop.rate_hz, clock, core)
    loop.on_lateness = core.set_lateness
    loop.on_stall = core.note_stall
    loop.before_read.append(before_read)
    max_ticks = ticks_for(duration_s, cfg.loop.rate_hz)
    wall0 = time.perf_counter()
    rt_status = None
    try:
        if isinstance(clock, WallClock):
            with realtime_process(cfg.loop.priority, cfg.loop.cpu, cfg.loop.lock_memory, _say) as rt_status:
                clock.slack = SlackCollector(rt_status)
                stats = loop.run(should_stop, max_ticks)
        else:
            stats = loop.run(should_stop, max_ticks)
    finally:
        harness.close()
        log_status = log.close() if log is not None else None
        if log_status is not None and not log_status.ok:
            core.note_log_error(core.state.t, log_status.error)
    wall = time.perf_counter() - wall0
    sim_time = (stats.ticks + stats.ticks_skipped) / cfg.loop.rate_hz
    if not stopped_by:
        stopped_by.append("ceiling" if ceiling else "duration")
    sup = core.supervisor
    final_state = sup.chart.active
    summary: dict[str, object] = {
        "mission_complete": sup.mission_complete and final_state == "Done",
        "mode_complete": mode_complete(sup.mode_name, final_state, sup.mission_complete, core.transitions),
        "final_state": final_state,
        "waypoints_reached": metrics.waypoints_reached,
        "waypoints_total": len(sup.path.waypoints),
        **metrics.summary(),
        "loop": {**loop_summary(stats, cfg.loop.rate_hz),
                 **({"realtime": rt_status.as_dict()} if rt_status is not None else {})},
        "sim_time_s": round(sim_time, 6),
        "stopped_by": stopped_by[0],
        "duration_limit_s": round(duration_s, 6) if math.isfinite(duration_s) else None,
        "duration_limit_source": "ceiling" if ceiling else "duration",
        "wall_time_s": round(wall, 3),
        "realtime_factor": round(sim_time / wall, 2) if wall > 0 else None,
        "events": core.transitions,
        "mode": core.supervisor.mode_name,
        "failsafes": core.failsafe_events,
        "recovery": recovery.summary(),
        "refusals": core.refusals.first(100),
        "refusal_count": core.refusals.total,
        "heading_fits": core.heading_fits,
        "rough_water": {"detect": sup.configured.rough_water.detect, "active": sup.rough_water,
                        "leg_heading_rms_deg": None if sup.leg_heading_rms_deg is None
                        else round(sup.leg_heading_rms_deg, 4)},
        "injections": [inj.describe() for inj in injections or ()],
        "fault_to_action": fault_to_action(injections or [], core.failsafe_events, cfg.loop.rate_hz),
        "log_path": log_status.path if log_status is not None else None,
        "log": dataclasses.asdict(log_status) if log_status is not None else None,
        "log_events": core.log_events,
        "faults": core.faults[:100],
        "fault_count": len(core.faults),
        "seed": seed,
        "sea_state": sea_state,
        "sensors": {
            "gps_fixes_sent": world.gps.fixes_sent,
            "gps_spikes": world.gps.spikes,
            "gps_dropouts": world.gps.dropouts,
            "encoder_frames_lost": world.encoders.frames_lost,
            "gyro_messages_lost": world.gyro.dropouts,
            "gyro_bias_true_dps": round(world.gyro.bias * 57.29577951308232, 6),
            "gyro_bias_mean_rate_at_rest_dps": round((core.bias.bias or 0.0) * 57.29577951308232, 6),
            "gyro_bias_at_start_dps": None if core.rest_bias is None else round(core.rest_bias * 57.29577951308232, 6),
            "gyro_bias_source": core.rest_bias_source,
            "gyro_bias_final_dps": round(core.heading.bias * 57.29577951308232, 6),
            "heading_aiding": core.heading.aiding_source,
        },
        "health": {
            "gps": core.gps.health.snapshot(core.state.t),
            "gyro": core.gyro.health.snapshot(core.state.t),
            "encoders": core.encoders.health.snapshot(core.state.t),
            "servo": core.servo.health.snapshot(core.state.t),
        },
    }
    return summary


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _say_log_failed(t: float, error: str) -> None:
    """The field log's trouble, on the tick it is seen (the summary repeats it at the end)."""
    _say(f"hil: t={t:.2f} s: {log_failed_text(error)}")


def duration_ceiling_s(cfg: SimConfig, mission: Mission, start_xy: tuple[float, float]) -> float:
    """How long a run with no ``--duration`` may last: 3x the time the route takes at its planned
    speeds, plus a margin.

    The route's time: the larger of the PLANNED path's (``supervisor.path_planner.plan_path`` from the
    boat's start through the waypoints, with its keyholes, U-turns and loops, each element at its
    planned speed: a line at its cruise speed, an arc at its turn speed; planned with the calm and
    the rough-water profile's turn margins, the wider turns being the longer) and the polyline's
    (start -> waypoint 0 -> ... -> the last waypoint at the slowest cruise speed of the mission's
    legs, or the guidance's default: the route a ``turns = "polyline"`` guidance flies), plus the
    initial-heading leg.  The factor 3 allows for the accelerations, the approach and the boat's lag.
    The margin: the script's time to arm and start, the leg, the time after Done before the run
    stops, and a Hold's timeout (a Hold that is never resumed ends in Recovery, and the run then
    ends in Safe)."""
    path = mission.to_local(mission.projection())
    sup = cfg.supervisor
    g = sup.guidance
    wps = path.waypoints
    length = path.total_length_m
    if wps:
        length += math.hypot(wps[0].x - start_xy[0], wps[0].y - start_xy[1])
    speeds = [w.cruise_speed_mps for w in wps if w.cruise_speed_mps is not None] or [g.v_cruise_mps]
    route_s = length / min(speeds)
    for plan in planned_paths(sup, wps, start=start_xy):
        route_s = max(route_s, ordered_sum(el.length / _planned_speed(el) for el in plan.elements))
    route_s += sup.initial_heading_duration_s * sup.initial_heading_speed_mps / min(speeds)
    sc = cfg.scenario
    margin = sc.arm_at_s + sc.start_after_armed_s + sup.initial_heading_duration_s + sc.stop_after_done_s
    margin += sup.hold_timeout_s + 60.0
    return 3.0 * route_s + margin


def _planned_speed(el: PathElement) -> float:
    """The speed the guidance asks for on a planned element: an arc's turn speed, a line's cruise."""
    return el.v_turn if el.kind == "arc" and el.v_turn is not None else el.v_cruise


def mode_complete(mode: str, final_state: str, mission_complete: bool, transitions: list[dict[str, object]]) -> bool:
    """Whether the run did what its mode asks without a failsafe stopping it: the mission done
    (tracking, LOS with a fixed throttle), the profile played to its end (prescribed), or the mode
    still running, or stopped by the operator, when the run's time ran out (point-to-point, speed/heading hold)."""
    if any(tr["to"] in ("Recovery", "Hold") for tr in transitions):
        return False
    if mode in ("tracking", "los_fixed_throttle"):
        return mission_complete and final_state == "Done"
    if mode == "prescribed":
        return final_state == "Done"
    return final_state in (MODE_STATES[mode], "Done")


@dataclass
class RecoveryMetrics:
    """When the chart first entered Recovery and reached Safe, and the throttle arm's rate (the
    simulator's truth, deg/s) on the way: ``entry_throttle_rate_deg_s`` is how fast the arm was
    moving when Recovery began (it cannot stop at once), ``max_throttle_rate_deg_s`` the fastest
    after the arm first came within ``limit_deg_s`` (the recovery profile's limit, Sec. 4.1.1)."""

    limit_deg_s: float
    entered_t: float | None = None
    safe_t: float | None = None
    entry_throttle_rate_deg_s: float = 0.0
    max_throttle_rate_deg_s: float = 0.0
    _settled: bool = False

    def update(self, t: float, state: str, throttle_omega_rad_s: float) -> None:
        rate = abs(throttle_omega_rad_s) * 57.29577951308232
        if state == "Recovery" and self.safe_t is None:
            if self.entered_t is None:
                self.entered_t = t
                self.entry_throttle_rate_deg_s = rate
            self._settled = self._settled or rate <= self.limit_deg_s
            if self._settled:
                self.max_throttle_rate_deg_s = max(self.max_throttle_rate_deg_s, rate)
        elif state == "Safe" and self.entered_t is not None and self.safe_t is None:
            self.safe_t = t

    def summary(self) -> dict[str, object] | None:
        if self.entered_t is None:
            return None
        return {"entered_t": round(self.entered_t, 6), "safe_t": None if self.safe_t is None else round(self.safe_t, 6),
                "duration_s": None if self.safe_t is None else round(self.safe_t - self.entered_t, 6),
                "entry_throttle_rate_deg_s": round(self.entry_throttle_rate_deg_s, 4),
                "max_throttle_rate_deg_s": round(self.max_throttle_rate_deg_s, 4),
                "profile_limit_deg_s": self.limit_deg_s}


def fault_to_action(injections: list[Injection], failsafes: list[dict[str, object]], rate_hz: float) -> list[dict[str, object]]:
    """Per injection: the first failsafe it was expected to set off (``hil.sim.faults.EXPECTED_RULES``)
    at or after its start, and the delay in seconds and in ticks."""
    if not injections:
        return []
    from hil.sim.faults import EXPECTED_RULES

    out: list[dict[str, object]] = []
    for inj in injections:
        rules = EXPECTED_RULES[inj.kind]
        hit = next((f for f in failsafes if f["condition"] in rules and float(f["t"]) >= inj.at_s - 1e-9), None)  # type: ignore[arg-type]
        entry: dict[str, object] = {"kind": inj.kind, "t": inj.at_s, "condition": None, "action": None,
                                    "delay_s": None, "delay_ticks": None}
        if hit is not None:
            delay = float(hit["t"]) - inj.at_s  # type: ignore[arg-type]
            entry.update(condition=hit["condition"], action=hit["action"], delay_s=round(delay, 6),
                         delay_ticks=int(round(delay * rate_hz)))
        out.append(entry)
    return out


# Fields that depend on the machine and the moment, not on the seed and config (and the log's name).
WALL_CLOCK_FIELDS = ("wall_time_s", "realtime_factor", "loop", "log_path", "log")
