"""A stall on the wall clock (the process stopped, the laptop suspended): the loop skips the deadlines
it missed instead of running them back to back, the control laws take at most
``CONTROL_DT_MAX_PERIODS`` periods a tick, and the core's log says it once.

The core runs on the simulated boat (sea state 1, seed 1) under a fake wall clock whose time is
what the test says: each wait returns at its deadline, and once, at ``stall_at``, the time jumps by
``stall_s``, either in the wait before a tick (the tick starts late) or inside the tick (it ends
late).  Lockstep time never skips.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import SimpleNamespace

import pytest

from hil.core.config import DEFAULT_MISSION
from hil.core.loop import LockstepClock, Loop, LoopStats, loop_summary
from hil.core.process import StallWatch
from hil.core.runtime import CONTROL_DT_MAX_PERIODS, Core
from hil.sim.config import load_config
from hil.sim.harness import build_sim_core
from hil.sim.headless import OperatorScript
from supervisor.mission import load_plan


class JumpingClock:
    """A wall clock whose time jumps by ``stall_s`` once at ``stall_at``: in the wait before the tick
    (``inside_tick=False``) or when ``jump`` is called from inside the tick."""

    def __init__(self, stall_at: float, stall_s: float, inside_tick: bool) -> None:
        self.stall_at, self.stall_s, self.inside_tick = stall_at, stall_s, inside_tick
        self._now = 0.0
        self.jumped = False

    def start(self) -> None:
        self._now = 0.0

    def now(self) -> float:
        return self._now

    def jump(self) -> None:
        if not self.jumped and self._now >= self.stall_at - 1e-9:
            self.jumped = True
            self._now += self.stall_s

    def wait_until(self, t: float) -> float:
        self._now = max(self._now, t)
        if not self.inside_tick:
            self.jump()
        return self._now


@dataclass
class Row:
    t: float
    state: str
    throttle_volts: float
    steering_volts: float
    throttle_setpoint_deg: float | None


@dataclass
class Run:
    stats: LoopStats
    core: Core
    rows: list[Row]
    lines: list[tuple[float, str]] = field(default_factory=list)  # the core's log: (t, line)

    def rows_after(self, t: float) -> list[Row]:
        return [r for r in self.rows if r.t > t]


def run(stall_at: float, stall_s: float, inside_tick: bool, estop_at: float | None = None,
        until_s: float = 60.0) -> Run:
    cfg = load_config()
    harness = build_sim_core(cfg, load_plan(DEFAULT_MISSION), sea_state=1, seed=1)
    core, world = harness.core, harness.world
    script = OperatorScript(cfg.scenario.arm_at_s, cfg.scenario.start_after_armed_s)
    clock = JumpingClock(stall_at, stall_s, inside_tick)
    rows: list[Row] = []
    lines: list[tuple[float, str]] = []
    watch = StallWatch(core, lambda line: lines.append((core.state.t, line)))

    def before(t: float) -> None:
        world.advance_to(t)
        for ev in script.events(t):
            core.post_event(ev)
        if estop_at is not None and abs(t - estop_at) < 1e-9:
            core.post_event("estop")
        if inside_tick:
            clock.jump()

    def after(t: float) -> bool:
        watch(t)
        out = core.state.output
        assert out is not None
        rows.append(Row(t, out.state, out.command.throttle_volts, out.command.steering_volts,
                        out.throttle_setpoint_deg))
        return False

    loop = Loop(cfg.loop.rate_hz, clock, core)
    loop.on_lateness = core.set_lateness
    loop.on_stall = core.note_stall
    loop.before_read.append(before)
    try:
        stats = loop.run(after, int(round(until_s * cfg.loop.rate_hz)))
    finally:
        harness.close()
    return Run(stats, core, rows, lines)


@pytest.mark.parametrize("inside_tick", [False, True], ids=["before-the-tick", "inside-the-tick"])
def test_a_stall_in_tracking_skips_the_missed_ticks_and_sends_no_full_scale_pulse(inside_tick: bool) -> None:
    r = run(stall_at=35.0, stall_s=1.5, inside_tick=inside_tick)
    period = 1.0 / load_config().loop.rate_hz
    # No burst: every tick that ran started at least a period after the one before it.
    times = [row.t for row in r.rows]
    assert min(b - a for a, b in zip(times, times[1:])) >= period - 1e-9
    assert abs(r.stats.ticks_skipped - 150) <= 1
    assert r.stats.ticks + r.stats.ticks_skipped == 6000  # the run's length is still its 60 s
    assert r.stats.longest_stall_s == pytest.approx(1.5, abs=0.011)
    summary = loop_summary(r.stats, 1.0 / period)
    assert summary["ticks_skipped"] == r.stats.ticks_skipped
    assert summary["longest_stall_s"] == pytest.approx(1.5, abs=0.011)
    # Recovery from the first tick after the stall (loop_overrun: one tick later than loop_stall_s),
    # and the wheel's command after it no larger than in the 5 s before it (it went to full scale,
    # -10 V, with the whole 1.5 s as the SMC's dt).
    after = [row for row in r.rows_after(35.0) if row.t < 37.0]
    assert {row.state for row in after} == {"Recovery"}
    before = max(abs(row.steering_volts) for row in r.rows if 30.0 <= row.t <= 35.0)
    assert max(abs(row.steering_volts) for row in after) <= before + 1.0
    # The core's log says it once, on the tick after the stall.
    first_after = r.rows_after(35.0 + 1e-9)[0 if inside_tick else 1].t
    assert r.lines == [(first_after, f"loop: stalled 1.50 s (the process was stopped or starved of the CPU): "
                                     f"{r.stats.ticks_skipped} ticks skipped")]


@pytest.mark.parametrize("inside_tick", [False, True], ids=["before-the-tick", "inside-the-tick"])
def test_a_stall_in_recovery_does_not_jump_the_throttle_profile(inside_tick: bool) -> None:
    r = run(stall_at=40.5, stall_s=5.0, inside_tick=inside_tick, estop_at=40.0)
    cfg = load_config()
    limit = cfg.supervisor.recovery_motion.max_rate_deg_s
    recovery = [row for row in r.rows if row.state == "Recovery"]
    assert recovery[0].t == pytest.approx(40.0) and r.rows[-1].state == "Safe"
    setpoints = [row.throttle_setpoint_deg for row in recovery if row.throttle_setpoint_deg is not None]
    assert setpoints[0] > 20.0  # cruising: the profile has a long way to neutral
    # Over the stall too, the profile moves at most its rate for the capped dt a tick (it jumped the
    # whole 5 s x 8 deg/s = 40 deg, straight to neutral, before the cap).
    step = max(abs(b - a) for a, b in zip(setpoints, setpoints[1:]))
    assert step <= limit * CONTROL_DT_MAX_PERIODS / cfg.loop.rate_hz + 1e-9
    assert all(row.steering_volts == 0.0 for row in recovery)


def test_lockstep_never_skips_however_long_a_tick_takes() -> None:
    class Cycle:
        def __init__(self) -> None:
            self.ticks: list[tuple[float, float]] = []

        def read(self, t: float, period: float) -> None:
            self.ticks.append((t, period))

        def update(self, t: float, period: float) -> None:
            if len(self.ticks) % 100 == 50:
                time.sleep(0.05)  # five periods of the wall clock: lockstep time does not see them

        def write(self, t: float, period: float) -> None:
            pass

        def fault(self, t: float, exc: BaseException) -> None:
            raise AssertionError(exc)

    cycle = Cycle()
    loop = Loop(100.0, LockstepClock(), cycle)
    stats = loop.run(lambda t: False, 500)
    assert stats.ticks == 500 and stats.ticks_skipped == 0 and stats.longest_stall_s == 0.0
    assert [t for t, _ in cycle.ticks] == [k * 0.01 for k in range(500)]
    assert all(abs(p - 0.01) < 1e-12 for _, p in cycle.ticks)  # no tick saw the sleeps as a gap


def test_stalls_within_a_second_are_said_together() -> None:
    core = SimpleNamespace(stalls=0, last_stall=(0.0, 0))
    lines: list[str] = []
    watch = StallWatch(core, lines.append)  # type: ignore[arg-type]

    def stall(t: float, stall_s: float, skipped: int) -> None:
        core.stalls += 1
        core.last_stall = (stall_s, skipped)
        watch(t)

    stall(10.0, 0.05, 4)
    stall(10.2, 0.08, 7)
    stall(10.5, 0.03, 2)
    watch(10.9)
    assert lines == ["loop: stalled 0.05 s (the process was stopped or starved of the CPU): 4 ticks skipped"]
    watch(11.0)
    watch(11.5)
    assert lines[1:] == ["loop: stalled 2 times, the longest 0.08 s (the process was stopped or starved of "
                         "the CPU): 9 ticks skipped"]
