"""The core process: what it is told, how it ends, and how a second one is turned away.

``hil sim`` and ``hil run`` start the core in a process of its own (``python -m hil.launch core
--spec FILE``, built by ``hil.launch``); the cockpit is a client of it.  This module holds the
core process's own rules, whatever it drives:

* ``core_spec``: what the process is told, as JSON-able data (the command line's options).
* ``running_core``: whether a core already serves a socket, and which (its ``hello``: kind and
  pid), so a second ``hil sim`` / ``hil run`` says so in one line (``already_running``) instead of
  starting.
* ``Lifetime``: when the process ends.  SIGTERM and SIGINT end it (the actuators to 0 V, the ports
  and the log closed).  A simulated boat's core ends with its UI: the UI holds the write end of a
  pipe (the *lifeline*) and the core sees it close when the UI exits, is killed or loses its
  terminal; SIGHUP ends it too.  The UI writes one byte on it as it goes (exit, SIGHUP, SIGTERM:
  ``LIFELINE_WORDS``), so the core's log tells a closed terminal from a killed UI.  The boat's core keeps running when its UI goes (the
  operator-presence failsafe takes the boat to Recovery) and ignores SIGHUP, so a closed terminal
  never stops the boat's loop; ``hil ui`` attaches a new UI, ``hil stop`` ends it.
* ``PortWatch``: a line on the core's log when a device port goes down (naming the device and
  why), comes back, goes stale, or has sent nothing some seconds after the start, so a headless
  core on the boat says at once that a cable is out.
* ``StallWatch``: a line on the core's log on the tick after the loop stalled (the process stopped
  or starved of the CPU: the ticks it skipped), at most one a second.
* ``KillSwitchWatch``: a line on the core's log when Recovery cannot reach Safe (the encoders
  stale or the DAC silent: the cockpit's kill-switch alert) and when that ends.
* ``run_boat``: the boat's loop on its real ports on the wall clock.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import select
import signal
import socket
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from hil.core.loop import Loop, WallClock, loop_summary, ticks_for
from hil.core.protocol import DEFAULT_SOCKET, LineBuffer, ProtocolError, decode_line
from hil.core.realtime import SlackCollector, realtime_process
from hil.core.recording import RunLog, record_run_header, wall_clock_utc
from hil.core.runtime import Core, kill_switch_text
from hil.core.server import CoreServer
from supervisor.mission import Mission

LIFELINE_CHECK_S = 0.1  # how often the core looks at its UI's lifeline


def socket_path(args: argparse.Namespace) -> Path:
    return Path(getattr(args, "socket", None) or DEFAULT_SOCKET)


def core_spec(args: argparse.Namespace, kind: str) -> dict[str, Any]:
    """What the core process needs from the command line, as JSON-able data."""
    def p(name: str) -> str | None:
        v = getattr(args, name, None)
        return None if v is None else str(v)

    return {
        "kind": kind, "config": p("config"), "mission": p("mission"), "seed": getattr(args, "seed", None),
        "sea_state": getattr(args, "sea_state", None), "duration": getattr(args, "duration", None),
        "wire": bool(getattr(args, "wire", False)), "link_dir": p("link_dir"), "mode": getattr(args, "mode", None),
        "log": p("log"), "no_log": bool(getattr(args, "no_log", False)), "inject": list(getattr(args, "inject", []) or []),
        "gcs": list(getattr(args, "gcs", []) or []), "overrides": list(getattr(args, "overrides", []) or []),
        "socket": str(socket_path(args)), "command": " ".join(["hil", *sys.argv[1:]]) if sys.argv else f"hil {kind}",
    }


# ---------------------------------------------------------------- one core a socket
def running_core(sock: Path, timeout_s: float = 2.0) -> dict[str, Any] | None:
    """The ``hello`` of the core serving ``sock`` (``core``: sim or boat, ``pid``), or None when no
    core answers there (no socket, or a dead core's)."""
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(timeout_s)
    try:
        s.connect(str(sock))
        buf = LineBuffer()
        while True:
            data = s.recv(65536)
            if not data:
                return None
            for line in buf.feed(data):
                if isinstance(line, ProtocolError):
                    continue
                try:
                    msg = decode_line(line)
                except ProtocolError:
                    continue
                if msg.get("type") == "hello":
                    return msg
    except (OSError, TimeoutError):
        return None
    finally:
        s.close()


def already_running(hello: dict[str, Any], sock: Path) -> str:
    """The one line a second ``hil sim`` / ``hil run`` prints instead of starting."""
    kind = "the boat's" if hello.get("core") == "boat" else "a simulated boat's"
    opt = "" if Path(sock) == DEFAULT_SOCKET else f" --socket {sock}"  # the commands as they would find it
    return (f"hil: {kind} core is already running (pid {hello.get('pid')}, socket {sock}): "
            f"attach a UI with 'hil ui{opt}', stop it with 'hil stop{opt}'")


# ---------------------------------------------------------------- how the process ends
@dataclass
class Lifetime:
    """Why and when the core process stops (module docstring).  ``stop_requested`` is polled by the
    loop after each tick; ``reason`` says why, for the core's log."""

    kind: str  # "sim" or "boat"
    lifeline_fd: int | None = None  # the read end of the UI's pipe (simulation only)
    reason: str | None = None
    _next_check_t: float = field(default=0.0, repr=False)
    _words: list[bytes] = field(default_factory=list, repr=False)  # what the UI wrote on its lifeline

    def install(self, say: Callable[[str], None]) -> None:
        self._say = say
        signal.signal(signal.SIGTERM, self._on_signal)
        signal.signal(signal.SIGINT, self._on_signal)
        signal.signal(signal.SIGHUP, self._on_hangup)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.reason = self.reason or signal.Signals(signum).name

    def _on_hangup(self, signum: int, frame: object) -> None:
        if self.kind == "sim":
            self.reason = self.reason or "SIGHUP (its terminal closed)"
        else:
            self._say("core: SIGHUP ignored: the boat's core keeps running ('hil ui' attaches, 'hil stop' ends it)")

    def stop_requested(self, t: float) -> bool:
        if self.reason is not None:
            return True
        if self.lifeline_fd is not None and t >= self._next_check_t:
            self._next_check_t = t + LIFELINE_CHECK_S
            word = _lifeline_word(self.lifeline_fd, self._words)
            if word is not None:
                self.reason = word
        return self.reason is not None


# What the UI writes on its lifeline as it goes (``hil.ui.launch``), and what the core's log then
# says; a lifeline that closes without a word is a UI killed with SIGKILL (or one that died as hard).
LIFELINE_WORDS = {
    b"H": "its UI's terminal closed: SIGHUP to the UI",
    b"T": "its UI was terminated: SIGTERM to the UI",
    b"X": "its UI exited",
}
LIFELINE_SILENT = "its UI was killed: its lifeline closed without a word, as after a kill -9"


def _lifeline_word(fd: int, words: list[bytes]) -> str | None:
    """Why the UI is gone, once the pipe's write end is closed (None while it is open): the last
    word it wrote (``LIFELINE_WORDS``), or ``LIFELINE_SILENT``.  ``words`` keeps what was read
    before the close."""
    try:
        while True:
            readable, _, _ = select.select([fd], [], [], 0)
            if not readable:
                return None
            data = os.read(fd, 64)
            if data == b"":
                break
            words.extend(data[i:i + 1] for i in range(len(data)))
    except OSError:
        pass
    for w in reversed(words):
        if w in LIFELINE_WORDS:
            return LIFELINE_WORDS[w]
    return LIFELINE_SILENT


def say(line: str) -> None:
    """A line of the core's log (its stdout); a terminal that is gone never stops the loop."""
    try:
        print(line, flush=True)
    except (OSError, ValueError):
        pass


class CoreLog:
    """The core's log as its lines are said: each starts with the core's time, the run's ``t`` (the
    core's tick time, ``t_source``; ``t=-`` before there is a core), then, on the wall clock, the UTC
    time of day the line was said: ``t=123.45 13:19:13.21Z core: gps: stale: ...``.  The time is
    read only when a line is said (lines are rare): nothing is done per tick."""

    def __init__(self, write: Callable[[str], None] = say, wall_clock: bool = True,
                 utc: Callable[[], float] = time.time) -> None:
        self._write, self._utc = write, (utc if wall_clock else None)
        self.t_source: Callable[[], float] | None = None

    def __call__(self, line: str) -> None:
        self._write(f"{self.stamp()} {line}")

    def stamp(self) -> str:
        t = None if self.t_source is None else self.t_source()
        head = "t=-" if t is None else f"t={t:.2f}"
        if self._utc is not None:
            now = self._utc()
            head += f" {time.strftime('%H:%M:%S', time.gmtime(now))}.{int(now % 1.0 * 100.0):02d}Z"
        return head


# ---------------------------------------------------------------- the chart on the core's log
class ChartWatch:
    """An ``after_tick`` hook: a line on the core's log on the tick the chart changes state
    (``core: TRACKING -> RECOVERY (failsafe)``, the cause as the chart gives it, and where an
    operator's event came from) and on the tick a failsafe rule fires (``core: failsafe
    encoder_stale: recovery``), failsafes first (they are the cause).  It reads the core's
    ``transitions`` and ``failsafe_events`` lists: a tick where nothing happened costs two length
    comparisons."""

    def __init__(self, core: Core, say: Callable[[str], None]) -> None:
        self._core, self._say = core, say
        self._transitions = len(core.transitions)
        self._failsafes = len(core.failsafe_events)

    def __call__(self, t: float) -> None:
        core = self._core
        if len(core.failsafe_events) != self._failsafes:
            for ev in core.failsafe_events[self._failsafes:]:
                self._say(f"core: failsafe {ev['condition']}: {ev['action']}")
            self._failsafes = len(core.failsafe_events)
        if len(core.transitions) != self._transitions:
            for tr in core.transitions[self._transitions:]:
                origin = f", from {tr['origin']}" if tr.get("origin") else ""
                self._say(f"core: {str(tr['from']).upper()} -> {str(tr['to']).upper()} ({tr['cause']}{origin})")
            self._transitions = len(core.transitions)


# ---------------------------------------------------------------- the loop and Recovery on the core's log
class StallWatch:
    """An ``after_tick`` hook: on the tick after the loop stalled (``Core.note_stall``, told by the
    loop when it skips the deadlines it missed), ``loop: stalled 5.01 s (the process was stopped or
    starved of the CPU): 500 ticks skipped``.  At most one line each ``every_s``: the stalls of a
    loop that keeps falling behind are said together (how many, the longest, the ticks skipped)."""

    def __init__(self, core: Core, say: Callable[[str], None], every_s: float = 1.0) -> None:
        self._core, self._say, self._every_s = core, say, every_s
        self._seen = core.stalls
        self._next_t = -math.inf
        self._pending: tuple[int, float, int] = (0, 0.0, 0)  # stalls not said yet: count, longest, ticks skipped

    def __call__(self, t: float) -> None:
        core = self._core
        if core.stalls != self._seen:  # at most one stall a tick (the loop skips once, at a tick's end)
            self._seen = core.stalls
            n, longest, skipped = self._pending
            stall_s, ticks = core.last_stall
            self._pending = (n + 1, max(longest, stall_s), skipped + ticks)
        n, longest, skipped = self._pending
        if n == 0 or t < self._next_t:
            return
        self._next_t = t + self._every_s
        self._pending = (0, 0.0, 0)
        what = f"stalled {longest:.2f} s" if n == 1 else f"stalled {n} times, the longest {longest:.2f} s"
        self._say(f"loop: {what} (the process was stopped or starved of the CPU): {skipped} ticks skipped")


class KillSwitchWatch:
    """An ``after_tick`` hook: a line on the core's log when Recovery cannot reach Safe
    (``Core.safe_unreachable``: the cockpit's alert, ``hil.core.runtime.kill_switch_text``), again
    when its reasons change, and one when it ends."""

    def __init__(self, core: Core, say: Callable[[str], None]) -> None:
        self._core, self._say = core, say
        self._said: tuple[str, ...] = ()

    def __call__(self, t: float) -> None:
        core = self._core
        reasons = core.safe_unreachable
        if reasons == self._said:
            return
        self._said = reasons
        if reasons:
            self._say(f"core: {kill_switch_text(reasons, core.state.throttle_deg)}")
        else:
            state = core.supervisor.chart.active
            self._say("core: Recovery can reach Safe again" if state == "Recovery"
                      else f"core: Recovery cannot reach Safe: over ({state.upper()})")


# ---------------------------------------------------------------- ports on the core's log
# What a port that receives but gives no good sample is most likely fed, by port (the stale line's hint).
_FRAMING_REJECTS = {"gps": {"no_checksum", "bad_checksum", "malformed"},
                    "gyro": {"bad_crc", "garbage", "malformed", "unknown_message", "lost_messages"}}
_WRONG_FEED = {"gps": "wrong baud rate, or not NMEA?", "gyro": "wrong baud rate, or not the gyro's protocol?"}


def _size(n: int) -> str:
    return f"{n} B" if n < 1000 else f"{n / 1000:.1f} kB"


class PortWatch:
    """An ``after_tick`` hook: once a second, compares each port's health (``Core.health_snapshot``)
    with what it last said and says the changes in one line each: ``down`` with the transport's
    error (the device and the OS's reason), ``back``, ``stale`` (no good sample for longer than the
    port allows; for the servo, no DAC_STATUS acknowledging the commands) and ``ok`` again, and ``nothing received`` once when a port that has neither sent
    a good sample nor failed is still connecting ``silent_after_s`` after the start.  The health itself (counters, ages) is in the field log's
    /health and the cockpit; this is the headless operator's view of it.

    A stale port, or one still connecting at ``silent_after_s``, that has received bytes since its
    last good sample says what came (``_received``): the bytes (the driver's ``bytes_in`` less its
    ``bytes_at_good``; GPS and gyro), the sentences accepted (GPS), the frames from other CAN ids
    (encoders) and the rejects by reason since the last once-a-second look at which the port was
    ok (so a second's worth of old rejects may be among them); and, when nothing framed, the
    likely cause (a wrong baud rate), so a GPS fed garbage is not taken for a dead one."""

    def __init__(self, core: Core, say: Callable[[str], None], every_s: float = 1.0,
                 silent_after_s: float = 5.0) -> None:
        self._core, self._say = core, say
        self._every_s, self._silent_after_s = every_s, silent_after_s
        self._next_t: float | None = None
        self._start_t = 0.0
        self._said: dict[str, tuple[str, str | None]] = {}
        self._silent_said: set[str] = set()
        self._base: dict[str, tuple[dict[str, int], int]] = {}  # at the last look while ok: rejects, other frames

    def __call__(self, t: float) -> None:
        if self._next_t is None:
            self._start_t = self._next_t = t
        if t < self._next_t:
            return
        self._next_t = t + self._every_s
        for name, snapshot in self._core.health_snapshot(t).items():
            health = cast(dict[str, object], snapshot)  # drivers.ports.Health.snapshot
            state, error = str(health["state"]), health["error"]
            said = self._said.get(name, ("connecting", None))
            if (state, error) != said:
                line = self._change(name, said[0], state, error, health["age_s"])
                if line is not None:
                    self._say(line + (self._received(name, health) if state == "stale" else ""))
                self._said[name] = (state, None if error is None else str(error))
            if state != "connecting":
                self._silent_said.add(name)  # heard from, or said down: never "nothing received"
            elif name not in self._silent_said and t - self._start_t >= self._silent_after_s:
                self._silent_said.add(name)
                came = self._received(name, health)
                what = "no good sample" if came else "nothing received"
                self._say(f"core: {name}: {what} {t - self._start_t:.0f} s after the start{came}")
            if state == "ok":
                self._base[name] = (dict(cast(Mapping[str, int], health.get("rejected") or {})),
                                    int(getattr(getattr(self._core, name, None), "other_frames", 0)))

    def _received(self, name: str, health: Mapping[str, object]) -> str:
        """`` (27.0 kB received since then; rejected no_checksum 4; 0 sentences accepted: wrong baud rate,
        or not NMEA?)``: what the port received since its last good sample, or "" when nothing."""
        port = getattr(self._core, name, None)
        base_rejects, base_other = self._base.get(name, ({}, 0))
        rejects = {reason: n - base_rejects.get(reason, 0)
                   for reason, n in cast(Mapping[str, int], health.get("rejected") or {}).items()
                   if n > base_rejects.get(reason, 0)}
        parts: list[str] = []
        bytes_in = getattr(port, "bytes_in", None)
        got = 0 if bytes_in is None else int(bytes_in) - int(getattr(port, "bytes_at_good", 0))
        if got > 0:
            parts.append(f"{_size(got)} received since then")
        other = int(getattr(port, "other_frames", 0)) - base_other
        if other > 0:
            parts.append(f"{other} frames from other CAN ids")
        if not parts and not rejects:
            return ""
        if rejects:
            parts.append("rejected " + ", ".join(f"{reason} {n}" for reason, n in sorted(rejects.items())))
        decoder = getattr(port, "decoder", None)
        if got > 0 and decoder is not None:
            sentences = int(decoder.counters.total_accepted) - int(getattr(port, "sentences_at_good", 0))
            parts.append(f"{sentences} sentences accepted")
        else:
            sentences = 0
        framing = _FRAMING_REJECTS.get(name)
        if got > 0 and sentences == 0 and name in _WRONG_FEED and framing is not None and set(rejects) <= framing:
            parts[-1] += f": {_WRONG_FEED[name]}"
        return f" ({'; '.join(parts)})"

    @staticmethod
    def _change(name: str, was: str, state: str, error: object, age_s: object) -> str | None:
        if state == "error":
            return f"core: {name}: down: {error}"
        if was == "error":
            return f"core: {name}: back ({state})"
        if state == "stale":
            if name == "servo":  # its age is the DAC node's acknowledgement's (drivers.actuator_bus)
                return f"core: servo: stale: no DAC_STATUS for {age_s} s"
            return f"core: {name}: stale: no good sample for {age_s} s"
        if state == "ok" and was == "stale":
            return f"core: {name}: ok again"
        return None


# ---------------------------------------------------------------- the boat
def run_boat(cfg: Any, mission: Mission, core: Core, log: RunLog | None, duration_s: float,
             stop: Callable[[float], bool], command: str, hooks: list[Callable[[float], None]],
             after_tick: list[Callable[[float], None]], say: Callable[[str], None] = say) -> dict[str, Any]:
    """The boat: the core on its real ports on the wall clock (no simulated world, no truth);
    ``hooks`` run before each tick's read (the UI server's and the ground stations' polls),
    ``after_tick`` after its update; ``say``: the core's log (the real-time setup's lines)."""
    if log is not None:
        record_run_header(log, cfg, mission, command=command, seed=None, sea_state=None,
                          start_utc=wall_clock_utc())

    def after(t: float) -> bool:
        for hook in after_tick:
            hook(t)
        return stop(t)

    clock = WallClock()
    loop = Loop(cfg.loop.rate_hz, clock, core)
    loop.on_lateness = core.set_lateness
    loop.on_stall = core.note_stall
    loop.before_read.extend(hooks)
    max_ticks = ticks_for(duration_s, cfg.loop.rate_hz)
    try:
        with realtime_process(cfg.loop.priority, cfg.loop.cpu, cfg.loop.lock_memory, say) as rt_status:
            clock.slack = SlackCollector(rt_status)
            stats = loop.run(after, max_ticks)
    finally:
        core.close()
        log_status = log.close() if log is not None else None
        if log_status is not None and not log_status.ok:  # (a writer that failed at the end says so only then)
            core.note_log_error(core.state.t, log_status.error)
    return {
        "loop": {**loop_summary(stats, cfg.loop.rate_hz), "realtime": rt_status.as_dict()},
        "wall_time_s": round(stats.wall_time_s, 3), "final_state": core.supervisor.chart.active,
        "events": core.transitions, "failsafes": core.failsafe_events,
        "log_path": log_status.path if log_status is not None else None,
    }


def process_stats(summary: dict[str, Any], server: CoreServer, rate_hz: float, cpu_s: float) -> dict[str, Any]:
    """What the core process reports when it ends (``--stats-json``, and its last log lines)."""
    loop = summary["loop"]
    return {
        "ticks": loop["ticks"], "rate_hz": rate_hz, "wall_time_s": summary["wall_time_s"],
        "lateness_us": {"median": loop["lateness_us_median"], "p99": loop["lateness_us_p99"],
                        "max": loop["lateness_us_max"], "first_tick": loop["lateness_us_first_tick"]},
        "tick_cost_us": {"median": loop["tick_us_median"], "p99": loop["tick_us_p99"]},
        "ticks_skipped": loop["ticks_skipped"], "longest_stall_s": loop["longest_stall_s"],
        "realtime": loop.get("realtime"),
        "final_state": summary["final_state"], "transitions": summary["events"], "failsafes": summary["failsafes"],
        "estops": server.estops, "server_errors": dict(server.errors), "server_internal_errors": server.internal_errors,
        "snapshots_sent": server.snapshots_sent, "log_path": summary["log_path"], "cpu_s": round(cpu_s, 3),
        "log_events": list(server.core.log_events),
    }


def write_stats(path: Path, stats: dict[str, Any]) -> None:
    path.write_text(json.dumps(stats, indent=1, default=str) + "\n", encoding="utf-8")
