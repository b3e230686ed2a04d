"""The real-time process settings (hil.core.realtime): asked for, refused in one line, given back."""

from __future__ import annotations

import gc
import os
import sys

import pytest

from hil.core import realtime
from hil.core.loop import Loop, WallClock
from hil.core.realtime import SlackCollector, realtime_process


def test_everything_is_given_back_on_exit() -> None:
    before = (gc.isenabled(), sys.getswitchinterval(), os.sched_getscheduler(0), sorted(os.sched_getaffinity(0)))
    lines: list[str] = []
    with realtime_process(10, None, True, lines.append) as status:
        assert not gc.isenabled() and status.gc_frozen
        if "SCHED_FIFO" not in status.refused:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO and status.priority == 10
        if status.cpu is not None:
            assert os.sched_getaffinity(0) == {status.cpu}
    after = (gc.isenabled(), sys.getswitchinterval(), os.sched_getscheduler(0), sorted(os.sched_getaffinity(0)))
    assert after == before and gc.get_freeze_count() == 0
    assert len(lines) == len(status.refused)


def test_a_refusal_is_one_line_and_the_loop_runs_without_it(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    lines: list[str] = []
    with realtime_process(50, -1, False, lines.append) as status:
        assert status.scheduler == "SCHED_OTHER" and status.refused == ["SCHED_FIFO"]
    assert len(lines) == 1 and "real-time scheduling refused" in lines[0] and "\n" not in lines[0]


def test_the_collector_runs_in_the_slack_only_when_there_is_room() -> None:
    status = realtime.RealtimeStatus()
    collect = SlackCollector(status)
    gc.disable()
    try:
        junk = [[i] for i in range(realtime.GEN0_FULL + 10)]  # noqa: F841 - fills the young generation
        collect(realtime.SLACK_GEN0_S / 2)  # too little slack: nothing
        assert status.collections == [0, 0, 0]
        collect(realtime.SLACK_GEN0_S * 2)
        assert status.collections[0] == 1
        collect(realtime.SLACK_GEN0_S * 2)  # the young generation is empty now: nothing to do
        assert status.collections[0] == 1
    finally:
        gc.enable()


def test_a_wall_clock_loop_tells_the_slack_before_each_wait() -> None:
    seen: list[float] = []

    class Cycle:
        def read(self, t, period): pass
        def update(self, t, period): pass
        def write(self, t, period): pass
        def fault(self, t, exc): raise exc

    loop = Loop(200.0, WallClock(slack=seen.append), Cycle())
    stats = loop.run(lambda t: False, 20)
    assert stats.ticks == 20 and len(seen) >= 15 and all(0.0 < s <= 0.005 + 1e-3 for s in seen)


def test_the_loop_takes_the_last_cpu_unless_told_and_none_for_minus_one(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1, 3})
    assert realtime.loop_cpu(None) == 3  # the last this process may use
    assert realtime.loop_cpu(1) == 1
    assert realtime.loop_cpu(-1) is None  # no pinning
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {2})
    assert realtime.loop_cpu(None) is None  # one CPU: nothing to pin to
    assert realtime.loop_cpu(2) == 2
