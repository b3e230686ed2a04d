"""Headless simulated missions: the core against the simulated boat on lockstep time.

``run_headless`` builds the simulated boat and the core, plays the operator's
script (arm, then start once the gyro bias window has passed), runs the loop
until the mission is done (plus a settling time), the chart reaches Safe, or
the duration runs out, and returns the summary of the issue (tracking, observers
against truth, loop cost, events).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from hil.config_schema import Config
from hil.loop import LockstepClock, Loop, WallClock
from hil.metrics import RunMetrics, median, percentile
from hil.runtime import SimHarness, build_sim_core
from supervisor.mission import Mission


@dataclass
class OperatorScript:
    """The headless operator: arm at ``arm_at_s``, start ``start_after_armed_s`` after arming."""

    arm_at_s: float
    start_after_armed_s: float
    _armed_posted: bool = False
    _start_posted: bool = False

    def events(self, t: float) -> list[str]:
        out = []
        if not self._armed_posted and t >= self.arm_at_s:
            out.append("arm")
            self._armed_posted = True
        elif self._armed_posted and not self._start_posted and t >= self.arm_at_s + self.start_after_armed_s:
            out.append("start")
            self._start_posted = True
        return out


def run_headless(
    cfg: Config,
    mission: Mission,
    *,
    seed: int,
    sea_state: int,
    duration_s: float,
    realtime: bool = False,
    harness: SimHarness | None = None,
) -> dict[str, object]:
    """Run the operator's script to the end of the mission; ``harness`` (e.g. the wire harness of
    ``hil.wire``) replaces the in-memory one, and is closed at the end either way."""
    if harness is None:
        harness = build_sim_core(cfg, mission, sea_state, seed)
    realtime = realtime or harness.needs_wall_clock
    core, world = harness.core, harness.world
    metrics = RunMetrics()
    script = OperatorScript(cfg.scenario.arm_at_s, cfg.scenario.start_after_armed_s)
    done_since: list[float] = []

    def before_read(t: float) -> None:
        harness.advance_to(t)
        for ev in script.events(t):
            core.post_event(ev)

    def should_stop(t: float) -> bool:
        metrics.update(core, world.truth())
        state = core.supervisor.chart.active
        if state in ("Done", "Safe"):
            if not done_since:
                done_since.append(t)
            return t - done_since[0] >= cfg.scenario.stop_after_done_s
        return False

    loop = Loop(cfg.loop.rate_hz, WallClock() if realtime else LockstepClock(), core)
    loop.before_read.append(before_read)
    max_ticks = int(round(duration_s * cfg.loop.rate_hz))
    wall0 = time.perf_counter()
    try:
        stats = loop.run(should_stop, max_ticks)
    finally:
        harness.close()
    wall = time.perf_counter() - wall0
    sim_time = stats.ticks / cfg.loop.rate_hz
    sup = core.supervisor
    final_state = sup.chart.active
    costs = list(stats.cost_us)
    summary: dict[str, object] = {
        "mission_complete": sup.mission_complete and final_state == "Done",
        "final_state": final_state,
        "waypoints_reached": metrics.waypoints_reached,
        "waypoints_total": len(sup.path.waypoints),
        **metrics.summary(),
        "loop": {
            "rate_hz": cfg.loop.rate_hz,
            "ticks": stats.ticks,
            "tick_us_median": round(median(costs), 2),
            "tick_us_p99": round(percentile(costs, 99.0), 2),
        },
        "sim_time_s": round(sim_time, 6),
        "wall_time_s": round(wall, 3),
        "realtime_factor": round(sim_time / wall, 2) if wall > 0 else None,
        "events": core.transitions,
        "failsafes": core.failsafe_events,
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


WALL_CLOCK_FIELDS = ("wall_time_s", "realtime_factor", "loop")
