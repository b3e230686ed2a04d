"""The fixed-rate control loop: read -> update -> write, with swappable time policies.

Modelled on ros2_control's controller manager: each cycle calls
``read(t, period)``, ``update(t, period)`` and ``write(t, period)`` on the
cycle object with the time and the measured period passed in explicitly, so
nothing below the loop reads a clock of its own.

How the loop waits is a ``Clock`` policy:

* ``LockstepClock``: simulated time; the next tick starts as soon as the last
  one ended (as fast as the machine allows) and time advances by exactly one
  period, so runs are deterministic.  Tests and headless runs use it.
* ``WallClock``: real time (``time.monotonic``); sleeps until each tick's
  scheduled start (coarse sleep, then a short spin for the last 0.3 ms) and
  reports lateness.  The boat and live simulation use it, in a process set up
  by ``hil.core.realtime`` (real-time priority, locked memory, one CPU, the
  garbage collector in the slack between ticks).

A stall on the wall clock (the process stopped, the laptop suspended, a swap
storm) is not caught up: a tick that ends with the next deadline more than one
period in the past skips the deadlines missed, to the first one of the grid
still in the future, instead of running them back to back on stale data.  The
skipped ticks and the longest stall are in the summary, and ``on_stall`` is told
of each stall (the core's log says it).  Lockstep time never stalls.

Hooks run before ``read`` (the simulated world advances its physics there).
The loop measures each cycle's cost (read + update + write, not the hooks) with
``perf_counter_ns``.

An exception escaping a cycle does not end the loop: the cycle's ``fault``
makes the actuators safe and records it, and the loop goes on ticking (so the
DAC heartbeat and the recorder keep running) unless ``max_consecutive_faults``
cycles in a row have failed, when it re-raises.
"""

from __future__ import annotations

import math
import statistics
import time
from array import array
from dataclasses import dataclass
from typing import Callable, Protocol

from common.compiled import compiled


class Cycle(Protocol):
    def read(self, t: float, period: float) -> None: ...

    def update(self, t: float, period: float) -> None: ...

    def write(self, t: float, period: float) -> None: ...

    def fault(self, t: float, exc: BaseException) -> None:
        """An exception escaped read/update/write: make the actuators safe and record it."""
        ...


class Clock(Protocol):
    def start(self) -> None: ...

    def now(self) -> float:
        """The run time now."""
        ...

    def wait_until(self, t: float) -> float:
        """Block until run time ``t``; return the actual run time."""
        ...


class LockstepClock:
    """Simulated time: returns immediately, time is what the loop says."""

    def __init__(self) -> None:
        self._t = 0.0

    def start(self) -> None:
        self._t = 0.0

    def now(self) -> float:
        return self._t

    def wait_until(self, t: float) -> float:
        self._t = t
        return t


class WallClock:
    """Real time from time.monotonic: absolute deadlines (tick k at k periods from the start, so
    lateness never accumulates), a coarse sleep, then a short spin before each deadline.  ``slack``
    (``hil.core.realtime.SlackCollector``) is told the time left once per wait, before the sleep:
    the garbage collector runs there, never inside a tick."""

    spin_s = 0.0003

    def __init__(self, slack: Callable[[float], None] | None = None) -> None:
        self._t0 = 0.0
        self.slack = slack

    def start(self) -> None:
        self._t0 = time.monotonic()

    def now(self) -> float:
        return time.monotonic() - self._t0

    def wait_until(self, t: float) -> float:
        if self.slack is not None:
            remaining = t - self.now()
            if remaining > 0.0:
                self.slack(remaining)
        while True:
            remaining = t - self.now()
            if remaining <= 0.0:
                return self.now()
            if remaining > self.spin_s:
                time.sleep(remaining - self.spin_s)


@dataclass
class LoopStats:
    ticks: int  # ticks run
    cost_us: array  # per-tick cycle cost
    lateness_us: array  # per-tick start lateness (0 in lockstep)
    wall_time_s: float
    ticks_skipped: int = 0  # deadlines skipped after stalls (wall clock): ticks + ticks_skipped is the run's length
    longest_stall_s: float = 0.0


class Loop:
    """Runs ``cycle`` at ``rate_hz`` until ``should_stop(t)`` or ``max_ticks`` periods (the grid's
    length: ticks skipped after a stall count toward it, so a duration keeps its meaning)."""

    def __init__(self, rate_hz: float, clock: Clock, cycle: Cycle, max_consecutive_faults: int = 100) -> None:
        self.period = 1.0 / rate_hz
        self.clock = clock
        self.cycle = cycle
        self.before_read: list[Callable[[float], None]] = []
        # Told each tick's lateness (s, 0 in lockstep) before the hooks: the core's overrun failsafe.
        self.on_lateness: Callable[[float], None] | None = None
        # Told of each stall (its length in s, the ticks skipped) at the end of the tick that saw it.
        self.on_stall: Callable[[float, int], None] | None = None
        self.max_consecutive_faults = max_consecutive_faults
        self.faults = 0

    def run(self, should_stop: Callable[[float], bool], max_ticks: int) -> LoopStats:
        cost = array("d")
        late = array("d")
        clock, cycle, hooks = self.clock, self.cycle, self.before_read
        perf = time.perf_counter_ns
        # Looked up once (the clock and the arrays do not change during a run).
        lockstep = isinstance(clock, LockstepClock)
        wait_until, late_append, cost_append = clock.wait_until, late.append, cost.append
        wall0 = time.perf_counter()
        clock.start()
        last_t = 0.0
        k = 0  # the next tick's place on the grid of deadlines
        ran = 0
        skipped = 0
        longest_stall = 0.0
        consecutive = 0
        while k < max_ticks:
            scheduled = k * self.period
            t = wait_until(scheduled)
            late_append((t - scheduled) * 1e6)
            t = scheduled if lockstep else t
            if self.on_lateness is not None:
                self.on_lateness(t - scheduled)
            period = self.period if k == 0 else t - last_t
            for hook in hooks:
                hook(scheduled)
            c0 = perf()
            try:
                cycle.read(t, period)
                cycle.update(t, period)
                cycle.write(t, period)
                consecutive = 0
            except Exception as exc:  # a bug, not bad input: the drivers reject bad input themselves
                self.faults += 1
                consecutive += 1
                cycle.fault(t, exc)
                if consecutive >= self.max_consecutive_faults:
                    raise
            cost_append((perf() - c0) * 1e-3)
            last_t = t
            k += 1
            ran += 1
            if should_stop(t):
                break
            if not lockstep:
                now = clock.now()
                if now - k * self.period > self.period:
                    # Stalled: on to the first deadline still in the future, on the same grid.
                    resume = max(k + 1, math.floor(now / self.period) + 1)
                    stall = now - scheduled  # how far past its deadline this tick ended
                    skipped += resume - k
                    longest_stall = max(longest_stall, stall)
                    if self.on_stall is not None:
                        self.on_stall(stall, resume - k)
                    k = resume
        return LoopStats(ran, cost, late, time.perf_counter() - wall0, skipped, longest_stall)


def loop_summary(stats: LoopStats, rate_hz: float) -> dict[str, object]:
    """The loop's tick cost and lateness (us), and the ticks skipped after stalls (wall clock).  The
    first tick's lateness is the start-up on the wall clock (imports, first reads): reported apart,
    not mixed into the others."""
    lateness = list(stats.lateness_us)
    first_late = lateness[0] if lateness else 0.0
    steady = lateness[1:] if len(lateness) > 1 else lateness
    costs = list(stats.cost_us)
    return {
        "rate_hz": rate_hz,
        "ticks": stats.ticks,
        "tick_us_median": round(median(costs), 2),
        "tick_us_p99": round(percentile(costs, 99.0), 2),
        "lateness_us_median": round(median(steady), 2),
        "lateness_us_p99": round(percentile(steady, 99.0), 2),
        "lateness_us_p99_9": round(percentile(steady, 99.9), 2),
        "lateness_us_max": round(max(steady), 2) if steady else 0.0,
        "ticks_late_over_1ms": sum(1 for x in steady if x > 1000.0),
        "lateness_us_first_tick": round(first_late, 2),
        "ticks_skipped": stats.ticks_skipped,
        "longest_stall_s": round(stats.longest_stall_s, 3),
        "compiled": compiled(),  # the loop's modules compiled by mypyc, or their pure Python
    }


def percentile(values: list[float], q: float) -> float:
    """The q-th percentile by the nearest-rank method (NaN for no values)."""
    if not values:
        return math.nan
    s = sorted(values)
    idx = min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))
    return s[idx]


def median(values: list[float]) -> float:
    return statistics.median(values) if values else math.nan


UNBOUNDED_TICKS = 1 << 62


def ticks_for(duration_s: float, rate_hz: float) -> int:
    """The ticks a run of ``duration_s`` makes: as many as fit in it (a run never lasts longer than
    asked; 1e-9 of a tick forgives the decimal's rounding, so 900 s at 100 Hz is 90 000 ticks), at
    least one; unbounded for an infinite duration."""
    ticks = duration_s * rate_hz
    if not math.isfinite(ticks) or ticks >= UNBOUNDED_TICKS:
        return UNBOUNDED_TICKS
    return max(1, math.floor(ticks + 1e-9))
