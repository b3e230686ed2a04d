"""The operator's control modes (Sec. 4.1, 4.1.4) and how they are asked for.

A mode is selected with a ``mode`` event carrying its arguments, or on the
command line / in the UI as one spec string ``NAME[:key=value,...]``::

    tracking                                       LOS guidance -> surge-speed and heading SMCs (the mission)
    point_to_point:throttle_deg=20,steering_deg=-10   each servo to a commanded angle on encoder feedback
    prescribed:profile_file=configs/profiles/throttle_steps.csv  throttle-arm / steering-angle profiles
    prescribed:points=0/0/0;5/20/0;20/20/-15       the same, inline: t/throttle_deg/steering_deg;...
    los_fixed_throttle:throttle_deg=25             LOS heading control, throttle arm held by the operator
    speed_heading_hold:speed_mps=3[,heading_deg=45]   GPS surge-speed SMC, steering holding a heading

Headings given by the operator are compass degrees (0 = north, 90 = east), the
way a chart and a compass show them; inside, psi is CCW from east as in the
dissertation.  Without ``heading_deg`` the speed/heading mode holds the heading
the boat had when the mode started (the gyro's relative heading: no
initial-heading leg needed).  A mode that steers on the absolute heading
(tracking, los_fixed_throttle, speed_heading_hold with heading_deg) runs the
initial-heading leg first when the heading is not known yet.

A prescribed profile is a list of (t, throttle_deg, steering_deg) points, t in
seconds from the mode's start, interpolated linearly and held after the last
point; the mode ends (the chart goes to Done) after the last point.  From a
file: CSV with the header ``t,throttle_deg,steering_deg``, or TOML with
``points = [[t, throttle_deg, steering_deg], ...]``.
"""

from __future__ import annotations

import bisect
import csv
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.user_input import UserFileError, read_user_file

MODES: tuple[str, ...] = ("tracking", "point_to_point", "prescribed", "los_fixed_throttle", "speed_heading_hold")

# The chart state each mode runs in (supervisor.supervisor).
MODE_STATES: dict[str, str] = {
    "tracking": "Tracking",
    "point_to_point": "PointToPoint",
    "prescribed": "Prescribed",
    "los_fixed_throttle": "LosFixedThrottle",
    "speed_heading_hold": "SpeedHeadingHold",
}

_ALIASES = {name.replace("_", "-"): name for name in MODES} | {
    "p2p": "point_to_point", "los-throttle": "los_fixed_throttle", "speed-heading": "speed_heading_hold",
}

# Arguments each mode takes: name -> (type, required).
_ARGS: dict[str, dict[str, tuple[type, bool]]] = {
    "tracking": {},
    "point_to_point": {"throttle_deg": (float, True), "steering_deg": (float, True)},
    "prescribed": {"profile": (list, False), "profile_file": (str, False)},
    "los_fixed_throttle": {"throttle_deg": (float, True)},
    "speed_heading_hold": {"speed_mps": (float, True), "heading_deg": (float, False)},
}

MAX_PROFILE_BYTES = 4 << 20  # a profile file: a table of points (larger is not one)
MAX_SPEED_MPS = 8.0  # the hull's speed range (about 6 m/s) with margin: a larger request is a typo


class ModeError(ValueError):
    """A mode request that cannot be run; the message names the mode and the argument."""


@dataclass(frozen=True, slots=True)
class Profile:
    """Piecewise-linear throttle-arm and steering-angle profile (deg) in time from the mode's start."""

    times: tuple[float, ...]
    throttle_deg: tuple[float, ...]
    steering_deg: tuple[float, ...]

    @property
    def duration_s(self) -> float:
        return self.times[-1]

    def at(self, t: float) -> tuple[float, float]:
        """The profile's (throttle, steering) angles at ``t`` s from its start (held outside it)."""
        ts = self.times
        if t <= ts[0]:
            return self.throttle_deg[0], self.steering_deg[0]
        if t >= ts[-1]:
            return self.throttle_deg[-1], self.steering_deg[-1]
        k = bisect.bisect_right(ts, t) - 1
        w = (t - ts[k]) / (ts[k + 1] - ts[k])
        th, st = self.throttle_deg, self.steering_deg
        return th[k] + w * (th[k + 1] - th[k]), st[k] + w * (st[k + 1] - st[k])


@dataclass(frozen=True, slots=True)
class ModeRequest:
    """A mode and its arguments, checked."""

    mode: str
    throttle_deg: float | None = None
    steering_deg: float | None = None
    profile: Profile | None = None
    speed_mps: float | None = None
    heading_deg: float | None = None  # compass degrees

    @property
    def state(self) -> str:
        return MODE_STATES[self.mode]

    @property
    def needs_heading(self) -> bool:
        """Whether the mode steers on the absolute heading (the initial-heading leg must have run)."""
        return self.mode in ("tracking", "los_fixed_throttle") or (
            self.mode == "speed_heading_hold" and self.heading_deg is not None
        )

    def args(self) -> dict[str, Any]:
        """The request as a ``mode`` event's arguments (what the field log records)."""
        out: dict[str, Any] = {"mode": self.mode}
        for key in ("throttle_deg", "steering_deg", "speed_mps", "heading_deg"):
            value = getattr(self, key)
            if value is not None:
                out[key] = value
        if self.profile is not None:
            out["profile"] = [list(p) for p in zip(self.profile.times, self.profile.throttle_deg,
                                                   self.profile.steering_deg)]
        return out


TRACKING = ModeRequest("tracking")


def profile_from_points(points: Any, where: str = "profile") -> Profile:
    """A profile from [[t, throttle_deg, steering_deg], ...]: times from 0, strictly increasing."""
    if not isinstance(points, (list, tuple)) or len(points) < 1:
        raise ModeError(f"{where}: needs at least one [t, throttle_deg, steering_deg] point")
    rows = []
    for i, p in enumerate(points):
        if not isinstance(p, (list, tuple)) or len(p) != 3:
            raise ModeError(f"{where}: point {i + 1} is not [t, throttle_deg, steering_deg]: {p!r}")
        try:
            row = tuple(float(v) for v in p)
        except (TypeError, ValueError):
            raise ModeError(f"{where}: point {i + 1} has a value that is not a number: {p!r}") from None
        if not all(math.isfinite(v) for v in row):
            raise ModeError(f"{where}: point {i + 1} is not finite: {p!r}")
        rows.append(row)
    times = [r[0] for r in rows]
    if times[0] < 0.0 or any(b <= a for a, b in zip(times, times[1:])):
        raise ModeError(f"{where}: times must start at or after 0 and increase strictly")
    return Profile(tuple(times), tuple(r[1] for r in rows), tuple(r[2] for r in rows))


def load_profile(path: str | Path) -> Profile:
    """A profile file: CSV (header t,throttle_deg,steering_deg) or TOML (points = [...])."""
    path = Path(path)
    try:  # never blocking (a pipe, a device: refused unread), never more than a profile's size
        text = read_user_file(path, MAX_PROFILE_BYTES, "profile").decode("utf-8-sig")
    except UserFileError as exc:
        raise ModeError(f"{exc.path}: cannot read the profile ({exc.reason})") from None
    except UnicodeDecodeError as exc:
        raise ModeError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    if path.suffix.lower() == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ModeError(f"{path}: not valid TOML ({exc})") from None
        return profile_from_points(data.get("points"), str(path))
    reader = csv.DictReader(line for line in text.splitlines() if line.strip() and not line.startswith("#"))
    needed = {"t", "throttle_deg", "steering_deg"}
    if reader.fieldnames is None or not needed <= {f.strip() for f in reader.fieldnames}:
        raise ModeError(f"{path}: the CSV header must name t, throttle_deg, steering_deg")
    points = [[row[k.strip()] if k.strip() in row else row[k] for k in ("t", "throttle_deg", "steering_deg")]
              for row in ({k.strip(): v for k, v in r.items()} for r in reader)]
    return profile_from_points(points, str(path))


def mode_request(args: dict[str, Any], envelope: Any = None) -> ModeRequest:
    """A ``mode`` event's arguments -> a checked request (``ModeError`` names what is wrong).

    ``envelope`` (``supervisor.failsafe.EnvelopeParams``) bounds the commanded angles: a mode may
    not command an angle outside the safe envelope."""
    if not isinstance(args, dict) or "mode" not in args:
        raise ModeError("a mode request needs a mode name")
    raw_name = str(args["mode"])
    name = _ALIASES.get(raw_name, raw_name)
    if name not in MODES:
        raise ModeError(f"unknown mode {raw_name!r} (modes: {', '.join(MODES)})")
    allowed = _ARGS[name]
    values: dict[str, Any] = {}
    for key, value in args.items():
        if key == "mode":
            continue
        if key not in allowed:
            raise ModeError(f"mode {name}: unknown argument {key!r} (takes: {', '.join(allowed) or 'none'})")
        kind, _ = allowed[key]
        if kind is float:
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ModeError(f"mode {name}: {key} must be a number, got {value!r}") from None
            if not math.isfinite(value):
                raise ModeError(f"mode {name}: {key} must be finite")
        values[key] = value
    for key, (_, required) in allowed.items():
        if required and key not in values:
            raise ModeError(f"mode {name}: {key} is required")
    profile = None
    if name == "prescribed":
        if ("profile" in values) == ("profile_file" in values):
            raise ModeError("mode prescribed: give exactly one of profile or profile_file")
        profile = (profile_from_points(values["profile"]) if "profile" in values
                   else load_profile(values["profile_file"]))
    if "speed_mps" in values and not 0.0 < values["speed_mps"] <= MAX_SPEED_MPS:
        raise ModeError(f"mode {name}: speed_mps must be in (0, {MAX_SPEED_MPS:g}] m/s")
    request = ModeRequest(
        name, values.get("throttle_deg"), values.get("steering_deg"), profile,
        values.get("speed_mps"), values.get("heading_deg"),
    )
    if envelope is not None:
        _check_envelope(request, envelope)
    return request


def _check_envelope(r: ModeRequest, env: Any) -> None:
    throttles = [r.throttle_deg] if r.throttle_deg is not None else []
    steerings = [r.steering_deg] if r.steering_deg is not None else []
    if r.profile is not None:
        throttles += list(r.profile.throttle_deg)
        steerings += list(r.profile.steering_deg)
    for v in throttles:
        if not env.throttle_min_deg <= v <= env.throttle_max_deg:
            raise ModeError(f"mode {r.mode}: throttle angle {v:g} deg is outside the envelope "
                            f"[{env.throttle_min_deg:g}, {env.throttle_max_deg:g}]")
    for v in steerings:
        if not env.steering_min_deg <= v <= env.steering_max_deg:
            raise ModeError(f"mode {r.mode}: steering angle {v:g} deg is outside the envelope "
                            f"[{env.steering_min_deg:g}, {env.steering_max_deg:g}]")


def parse_mode_spec(text: str) -> dict[str, Any]:
    """``NAME[:key=value,...]`` -> a ``mode`` event's arguments, checked (``ModeError`` if not; a
    key given twice is refused, not the last one taken).  The cockpit's prompt and palette and
    ``hil sim --mode`` all parse here.

    The profile file is read here, so the event (and the field log) carries the points."""
    name, _, rest = text.strip().partition(":")
    args: dict[str, Any] = {"mode": name.strip()}
    if rest.strip():
        for item in rest.split(","):
            key, eq, value = item.partition("=")
            if not eq or not key.strip():
                raise ModeError(f"mode spec {text!r}: {item!r} is not key=value")
            key = key.strip()
            if key in args:  # the last would win silently: the operator meant one of them
                given = "the mode's name" if key == "mode" else f"{args[key]!r}"
                raise ModeError(f"mode spec {text!r}: {key} is given twice ({given} and {value.strip()!r})")
            args[key] = value.strip()
    if "points" in args:  # inline profile: t/throttle/steering;t/throttle/steering;...
        if "profile" in args or "profile_file" in args:
            raise ModeError(f"mode spec {text!r}: give one of points, profile_file")
        args["profile"] = [p.split("/") for p in str(args.pop("points")).split(";") if p.strip()]
    return mode_request(args).args()
