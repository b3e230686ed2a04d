"""Headless simulated missions: the core against the simulated boat on lockstep time.

``run_headless`` builds the simulated boat and the core, plays the operator's
script (arm, then start once the gyro bias window has passed), runs the loop
until the mission is done (plus a settling time), the chart reaches Safe, or
the duration runs out, and returns the summary of the issue (tracking, observers
against truth, loop cost, events).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from hil.config_schema import Config
from hil.field_log import LogWriter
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
    log: LogWriter | None = None,
    command: str = "hil sim --headless",
) -> dict[str, object]:
    """Run the operator's script to the end of the mission; ``harness`` (e.g. the wire harness of
    ``hil.wire``) replaces the in-memory one, and is closed at the end either way.

    With ``log`` (a ``hil.field_log.LogWriter``; the harness must have been built with it, so its
    transports are tapped) the run, config, mission and the simulator's truth are recorded too,
    and the log is closed at the end; the summary gives ``log_path`` and the log's status."""
    if harness is None:
        harness = build_sim_core(cfg, mission, sea_state, seed, log=log)
    realtime = realtime or harness.needs_wall_clock
    core, world = harness.core, harness.world
    if log is not None:
        record_run_header(log, cfg, mission, command=command, seed=seed, sea_state=sea_state)
    metrics = RunMetrics()
    script = OperatorScript(cfg.scenario.arm_at_s, cfg.scenario.start_after_armed_s)
    done_since: list[float] = []

    def before_read(t: float) -> None:
        harness.advance_to(t)
        for ev in script.events(t):
            core.post_event(ev)

    def should_stop(t: float) -> bool:
        truth = world.truth()
        metrics.update(core, truth)
        if log is not None:
            log.put("/truth", t, {"t": t, "x": truth.x, "y": truth.y, "psi": truth.psi, "vx": truth.vx, "vy": truth.vy,
                                  "r": truth.r, "throttle_deg": truth.throttle_deg, "steering_deg": truth.steering_deg})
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
        log_status = log.close() if log is not None else None
    wall = time.perf_counter() - wall0
    lateness = list(stats.lateness_us)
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
            "lateness_us_median": round(median(lateness), 2),
            "lateness_us_p99": round(percentile(lateness, 99.0), 2),
            "lateness_us_max": round(max(lateness), 2) if lateness else 0.0,
        },
        "sim_time_s": round(sim_time, 6),
        "wall_time_s": round(wall, 3),
        "realtime_factor": round(sim_time / wall, 2) if wall > 0 else None,
        "events": core.transitions,
        "failsafes": core.failsafe_events,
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


def record_run_header(
    log: LogWriter, cfg: Config, mission: Mission, *, command: str, seed: int | None, sea_state: int | None
) -> None:
    """What the run was: the command, seed and sea state, the full config, and the mission's text."""
    log.put("/run", 0.0, {
        "command": command, "seed": seed, "sea_state": sea_state,
        "start_utc": datetime.now(timezone.utc).isoformat(timespec="milliseconds"),
    })
    log.put("/config", 0.0, dataclasses.asdict(cfg))
    try:
        text = Path(mission.source).read_text(encoding="utf-8-sig")
    except OSError:
        text = ""
    log.put("/mission", 0.0, {"source": mission.source, "text": text})


# Fields that depend on the machine and the moment, not on the seed and config (and the log's name).
WALL_CLOCK_FIELDS = ("wall_time_s", "realtime_factor", "loop", "log_path", "log")
