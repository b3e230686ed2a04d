"""The encoders' zero (throttle neutral, wheel centred) and keeping it across core restarts.

The encoder node's two 24-bit counters power up at an arbitrary value and count for as long as
the node is powered; a core restarted while the node stays powered must not take the arm's angle
of that moment for neutral.  The zero comes from one of three places (docs/drivers.md):

* the config (``[drivers.encoders] throttle_zero_count`` / ``steering_zero_count``), for a node
  whose counters are calibrated once; the first frame then sets nothing;
* the core that ran before on the same CAN channel: each core records its zero and its latest
  counts in a small state file (``ZeroFile``: written atomically, at most every
  ``WRITE_EVERY_S`` and at close).  A new core whose first frame continues those counts (within
  each axis's travel of the recorded counts and of the zero: the node was not power-cycled) keeps
  that zero (``continues``);
* otherwise the first frame, as the power-up procedure requires: the arm at neutral, the wheel
  centred.

``EncoderZero`` makes that choice at the first frame (the tracker's ``first_zero`` hook), says it
in one line on the core's log, and keeps the state file current.  Only the boat's core
(``hil run``) has a state file; a replay is given the recorded zero its run read
(``RecordedZero``, in the field log) and chooses the same way, with no file and no line.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drivers.can_codec import COUNTER_MODULUS, EncoderAngleTracker, signed_count_delta

WRITE_EVERY_S = 0.5  # the state file's latest counts are at most this old (loop time)
FORMAT = 1  # the state file's layout
LOG_TOPIC = "/encoders/kept_zero"  # the field log's copy of the RecordedZero a boat core read

Counts = tuple[int, int]  # (throttle, steering) counter readings


@dataclass(frozen=True, slots=True)
class RecordedZero:
    """What a core left in its state file: its zero, its latest counts, and when (UTC, s)."""

    zero: Counts
    last: Counts
    until_utc: float

    def as_dict(self) -> dict[str, Any]:
        return {"format": FORMAT, "zero": list(self.zero), "last": list(self.last), "until_utc": self.until_utc}

    @staticmethod
    def from_dict(doc: Mapping[str, Any]) -> RecordedZero:
        """ValueError naming what is wrong unless ``doc`` is a state file's content."""
        if doc.get("format") != FORMAT:
            raise ValueError(f"format {doc.get('format')!r}, not {FORMAT}")
        zero, last = _counts(doc.get("zero")), _counts(doc.get("last"))
        until = doc.get("until_utc")
        if isinstance(until, bool) or not isinstance(until, (int, float)) or not math.isfinite(until):
            raise ValueError(f"until_utc {until!r} is not a time")
        return RecordedZero(zero, last, float(until))

    @property
    def until_text(self) -> str:
        return time.strftime("%H:%M:%S UTC", time.gmtime(self.until_utc))


def _counts(value: object) -> Counts:
    if (not isinstance(value, list) or len(value) != 2
            or not all(type(v) is int and 0 <= v < COUNTER_MODULUS for v in value)):
        raise ValueError(f"{value!r} is not two 24-bit counts")
    return value[0], value[1]


def continues(recorded: RecordedZero, counts: Counts, travel_pulses: Counts) -> bool:
    """The node's counts ``counts`` continue ``recorded``: on each axis within its travel of the
    recorded latest counts and of the recorded zero (the counter's wrap undone).  Counters that
    began again at a power-up land there by chance only (an axis's travel is < 1 % of 2^24)."""
    return all(
        abs(signed_count_delta(now, last)) <= travel and abs(signed_count_delta(now, zero)) <= travel
        for now, last, zero, travel in zip(counts, recorded.last, recorded.zero, travel_pulses)
    )


def state_dir() -> Path:
    """``$XDG_STATE_HOME/hil`` or ``~/.local/state/hil`` (the XDG base directories)."""
    base = os.environ.get("XDG_STATE_HOME") or str(Path.home() / ".local" / "state")
    return Path(base) / "hil"


class ZeroFile:
    """The state file of the encoder node on one CAN channel: read once, rewritten atomically."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @staticmethod
    def for_channel(interface: str, channel: str, directory: Path | None = None) -> ZeroFile:
        slug = re.sub(r"[^A-Za-z0-9._-]+", "_", f"{interface}-{channel}").strip("_")
        return ZeroFile((directory or state_dir()) / f"encoders-{slug}.json")

    def load(self) -> tuple[RecordedZero | None, str]:
        """The recorded zero, or None and why not (no file: "")."""
        try:
            data = self.path.read_bytes()
        except FileNotFoundError:
            return None, ""
        except OSError as exc:
            return None, f"{self.path} is unreadable ({exc})"
        try:
            doc = json.loads(data.decode("utf-8"))
            if not isinstance(doc, dict):
                raise ValueError("not a JSON object")
            return RecordedZero.from_dict(doc), ""
        except ValueError as exc:
            return None, f"{self.path} is damaged ({exc})"

    def save(self, recorded: RecordedZero) -> None:
        """Write-temp-then-rename: a reader (or a core killed mid-write) sees the old file or the new."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(recorded.as_dict()) + "\n", encoding="utf-8")
        os.replace(tmp, self.path)


class EncoderZero:
    """One core's choice of zero (``choose``: the tracker's ``first_zero``) and its state file.

    ``travel_deg``: each axis's physical travel, end stop to end stop; ``calibrated``: the
    config's zero (then ``choose`` is never called); ``recorded``: what the last core left;
    ``problem``: why there is no ``recorded`` (a damaged file); ``store``: where this core keeps its
    own (None: nowhere, a replay); ``say``: the core's log (None: silent)."""

    def __init__(
        self,
        deg_per_pulse: tuple[float, float],
        travel_deg: tuple[float, float],
        *,
        calibrated: Counts | None = None,
        recorded: RecordedZero | None = None,
        problem: str = "",
        store: ZeroFile | None = None,
        say: Callable[[str], None] | None = None,
        utc: Callable[[], float] = time.time,
    ) -> None:
        self.travel_pulses = (math.ceil(travel_deg[0] / deg_per_pulse[0]), math.ceil(travel_deg[1] / deg_per_pulse[1]))
        self.calibrated, self.recorded, self.store, self.say, self.utc = calibrated, recorded, store, say, utc
        self.source = "config" if calibrated is not None else ""  # then "kept" or "first_frame"
        self._why_first = problem or ("no zero kept for this CAN channel" if store is not None else "")
        self._said = False
        self._next_write_t = -math.inf
        self._write_failed = False

    @staticmethod
    def build(
        deg_per_pulse: tuple[float, float],
        travel_deg: tuple[float, float],
        calibrated: Counts | None,
        *,
        zero_file: ZeroFile | None = None,
        recorded: RecordedZero | None = None,
        say: Callable[[str], None] | None = None,
    ) -> EncoderZero | None:
        """A core's: ``zero_file`` read (unless the zero is calibrated) and kept, or ``recorded`` (a
        replay); None with neither and no ``say`` (the simulation: the first frame's, silently)."""
        if zero_file is None and recorded is None and say is None:
            return None
        problem = ""
        if zero_file is not None and calibrated is None:
            recorded, problem = zero_file.load()
        return EncoderZero(deg_per_pulse, travel_deg, calibrated=calibrated, recorded=recorded, problem=problem,
                           store=zero_file, say=say)

    def choose(self, throttle_count: int, steering_count: int) -> Counts:
        """The zero at the first frame: the recorded one when these counts continue it, else these."""
        recorded = self.recorded
        if recorded is not None and continues(recorded, (throttle_count, steering_count), self.travel_pulses):
            self.source = "kept"
            return recorded.zero
        if recorded is not None:
            self._why_first = (f"the node's counters do not continue those of the core that ran until "
                               f"{recorded.until_text}: the node was restarted")
        self.source = "first_frame"
        return throttle_count, steering_count

    def note(self, t: float, tracker: EncoderAngleTracker, angles: tuple[float, float]) -> None:
        """After a read that took frames at loop time ``t``: the line once, the state file at most
        every ``WRITE_EVERY_S``."""
        if not self._said:
            self._said = True
            if self.say is not None:
                self.say(self.line(angles))
        if self.store is not None and t >= self._next_write_t:
            self._next_write_t = t + WRITE_EVERY_S
            self.write(tracker)

    def line(self, angles: tuple[float, float]) -> str:
        """The core's log line saying where the zero came from."""
        at = f"throttle arm at {angles[0]:.1f} deg, wheel {angles[1]:.1f} deg"
        if self.source == "config":
            return f"encoders: zero from the config (throttle_zero_count, steering_zero_count): {at}"
        if self.source == "kept" and self.recorded is not None:
            return (f"encoders: zero kept from the core that ran until {self.recorded.until_text} "
                    f"(the node's counters continue): {at}")
        why = f" ({self._why_first})" if self._why_first else ""
        return (f"encoders: zero taken from the first frame{why}: "
                "the throttle arm must be at neutral and the wheel centred now")

    def write(self, tracker: EncoderAngleTracker) -> None:
        """This core's zero and latest counts into the state file; a failure is said once, never raised."""
        last, zero = tracker.last_counts, tracker.zero_counts
        if self.store is None or last is None or zero is None:
            return
        try:
            self.store.save(RecordedZero(zero, (last.throttle_count, last.steering_count), self.utc()))
        except OSError as exc:
            if not self._write_failed and self.say is not None:
                self.say(f"encoders: cannot keep the zero in {self.store.path} ({exc}): "
                         "a restarted core will take it from its first frame")
            self._write_failed = True
