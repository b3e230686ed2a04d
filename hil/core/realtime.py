"""A real-time loop's process on a general-purpose OS: what the user may have, asked for and said.

``realtime_process(params, say)`` is a context manager around a loop on the wall clock (``hil run``,
``hil sim`` with the cockpit or ``--realtime``).  On entry it asks, each independently, for

* the garbage collector out of the tick: ``gc.freeze()`` (what start-up allocated is never scanned
  again) and automatic collection off; ``collect_in_slack`` then collects in the time left before
  the next tick (the youngest generation when it has filled, the older ones now and then, each only
  when the slack is long enough for it), so a collection never lands inside a tick;
* ``SCHED_FIFO`` at ``loop.priority`` (``os.sched_setscheduler``): the kernel runs the loop before
  any ordinary process the moment its sleep ends; the process's other threads (the field log's
  writer) one step below it, since a thread that holds the interpreter and waits for a CPU behind
  ordinary processes would make the loop wait too;
* the process's memory locked (``mlockall(MCL_CURRENT | MCL_FUTURE)``): no page fault in a tick;
* one CPU (``loop.cpu``; by default the last one), so the loop is not migrated between cores.

What is refused (an unprivileged user: no ``CAP_SYS_NICE`` / ``RLIMIT_RTPRIO``, ``RLIMIT_MEMLOCK``)
gets one line through ``say`` and the loop runs without it.  On exit everything is given back, so a
test or a UI in the same process is left as it was.  The kernel's real-time throttling
(``sched_rt_runtime_us``, 95 % by default) keeps a runaway loop from starving the machine.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

MCL_CURRENT, MCL_FUTURE = 1, 2
GEN0_FULL = 700  # gc's default threshold for the youngest generation
SLACK_GEN0_S = 0.0003  # the slack a young-generation collection needs (it takes ~10 us)
SLACK_OLDER_S = 0.002  # an older generation's (objects since start-up's freeze only)
OLDER_EVERY = 20  # one generation-1 collection per this many young ones; generation 2 per this many of those


@dataclass
class RealtimeStatus:
    """What the process was granted."""

    gc_frozen: bool = False
    scheduler: str = "SCHED_OTHER"
    priority: int = 0
    memory_locked: bool = False
    cpu: int | None = None
    refused: list[str] = field(default_factory=list)
    collections: list[int] = field(default_factory=lambda: [0, 0, 0])  # in the slack, per generation

    def as_dict(self) -> dict[str, object]:
        return {"gc_frozen": self.gc_frozen, "scheduler": self.scheduler, "priority": self.priority,
                "memory_locked": self.memory_locked, "cpu": self.cpu, "refused": list(self.refused),
                "collections_in_slack": list(self.collections)}


class SlackCollector:
    """Garbage collection in the time between ticks (``WallClock.slack``)."""

    def __init__(self, status: RealtimeStatus) -> None:
        self.status = status
        self._young = 0

    def __call__(self, remaining_s: float) -> None:
        if remaining_s < SLACK_GEN0_S or gc.get_count()[0] < GEN0_FULL:
            return
        generation = 0
        if self._young >= OLDER_EVERY and remaining_s >= SLACK_OLDER_S:
            generation = 2 if self.status.collections[1] % OLDER_EVERY == OLDER_EVERY - 1 else 1
            self._young = 0
        gc.collect(generation)
        self._young += 1
        self.status.collections[generation] += 1


def _other_threads() -> list[int]:
    """The process's other threads (Linux: /proc/self/task), by thread id."""
    me = threading.get_native_id()
    try:
        return [int(t) for t in os.listdir("/proc/self/task") if int(t) != me]
    except OSError:
        return []


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        return ctypes.CDLL(name or "libc.so.6", use_errno=True)
    except OSError:
        return None


def loop_cpu(cpu: int | None) -> int | None:
    """The CPU the loop is pinned to for its ``[loop] cpu`` setting: that CPU, the last one this
    process may use for None, no pinning (None) for -1 or on a machine of one CPU."""
    if cpu == -1 or not hasattr(os, "sched_getaffinity"):
        return None
    cpus = sorted(os.sched_getaffinity(0))
    if cpu is None:
        return cpus[-1] if len(cpus) > 1 else None
    return cpu


@contextmanager
def realtime_process(priority: int, cpu: int | None, lock_memory: bool,
                     say: Callable[[str], None]) -> Iterator[RealtimeStatus]:
    """The real-time settings for the loop's duration (module docstring); ``priority`` 0 asks for no
    real-time scheduling, ``cpu`` -1 for no pinning, None for the last CPU."""
    status = RealtimeStatus()
    was_enabled = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    status.gc_frozen = True
    old_policy = old_param = old_affinity = None
    if priority > 0 and hasattr(os, "sched_setscheduler"):
        try:
            old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            status.scheduler, status.priority = "SCHED_FIFO", priority
            others = _other_threads()
            for tid in others:  # a thread that holds the interpreter must not wait behind ordinary processes
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(max(1, priority - 1)))
        except (PermissionError, OSError) as exc:
            old_policy = None
            status.refused.append("SCHED_FIFO")
            say(f"hil: real-time scheduling refused ({exc.strerror or exc}): the loop runs as an ordinary process "
                "(give the user CAP_SYS_NICE or an rtprio limit for tighter deadlines)")
    libc = _libc() if lock_memory else None
    if lock_memory:
        if libc is not None and libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            status.memory_locked = True
        else:
            err = ctypes.get_errno() if libc is not None else 0
            status.refused.append("mlockall")
            say(f"hil: memory not locked ({os.strerror(err) if err else 'no libc'}): a page fault may delay a tick")
    target = loop_cpu(cpu) if hasattr(os, "sched_setaffinity") else None
    if target is not None:
        try:
            old_affinity = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {target})
            status.cpu = target
        except OSError as exc:
            old_affinity = None
            status.refused.append("affinity")
            say(f"hil: CPU {target} refused ({exc.strerror}): the loop may move between cores")
    try:
        yield status
    finally:
        if old_affinity is not None:
            os.sched_setaffinity(0, old_affinity)
        if status.memory_locked and libc is not None:
            libc.munlockall()
        if old_policy is not None and old_param is not None:
            for tid in _other_threads():
                try:
                    os.sched_setscheduler(tid, old_policy, old_param)
                except OSError:  # a thread that has ended meanwhile
                    pass
            os.sched_setscheduler(0, old_policy, old_param)
        gc.unfreeze()
        if was_enabled:
            gc.enable()
