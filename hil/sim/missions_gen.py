"""Missions to test on: QGroundControl ``.plan`` files generated from a few parameters.

    hil missions generate KIND [--seed N] [--origin LAT,LON] [--heading DEG] [--speed M/S]
                               [--acceptance M] [--fence-margin M] [kind's options] -o FILE.plan

Kinds (``KINDS``): ``lawnmower`` (parallel lines: length, spacing, count), ``zigzag`` (legs of
one length, alternating turns of one angle), ``polygon`` (n sides, closed), ``random`` (n
waypoints, turns drawn up to ``--max-turn`` deg, legs drawn in [``--min-leg``, ``--max-leg``] m),
``racetrack`` (two straights joined by half circles, laps) and ``zone-crossing`` (a straight route
across the UTM zone boundary nearest the origin).

The geometry is laid out in metres in the UTM zone of the origin (``common.geo``: the zone the
run itself keeps) and converted to latitude/longitude; any origin the zone policy accepts
(latitude in [-80, 84] deg, either hemisphere) is allowed, and the whole route must stay inside
that range.  ``--heading`` is the compass direction of the first leg; without it the seed draws
one, so ``--seed`` varies every kind (``hil sweep --generate KIND:N`` makes N missions with seeds
1..N).  The output is what QGroundControl writes (``fileType`` Plan, mission version 2 of
``SimpleItem`` NAV_WAYPOINTs in a global frame, an inclusion geofence around the route with
``--fence-margin``, no rally points) and always loads with ``supervisor.mission.parse_plan``.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from common.geo import ProjectionError, UtmProjection, check_latlon
from common.numeric import ordered_sum
from supervisor.mission import MAV_CMD_NAV_WAYPOINT, MAX_SPEED_MPS, MIN_SPEED_MPS, Mission, MissionError, parse_plan

# The default mission's first waypoint (Lake St. Clair): the origin when none is given.
DEFAULT_ORIGIN = (42.4293938, -82.7713515)
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_SURFACE_BOAT = 11
DEFAULT_FENCE_MARGIN_M = 100.0  # the inclusion fence around a generated route (--fence-margin)


class GenerateError(ValueError):
    """Parameters that make no mission (one line for the command line)."""


@dataclass(frozen=True, slots=True)
class Route:
    """A generated route: waypoints as (latitude, longitude) and the parameters that made it."""

    kind: str
    waypoints: tuple[tuple[float, float], ...]
    params: dict[str, Any]
    length_m: float


Offsets = list[tuple[float, float]]  # (east, north) metres from the origin


def _step(heading_deg: float, length: float) -> tuple[float, float]:
    h = math.radians(heading_deg)
    return length * math.sin(h), length * math.cos(h)


def _walk(headings_and_lengths: list[tuple[float, float]]) -> Offsets:
    """Points from the origin along legs given as (compass heading deg, length m)."""
    pts: Offsets = [(0.0, 0.0)]
    for heading, length in headings_and_lengths:
        dx, dy = _step(heading, length)
        pts.append((pts[-1][0] + dx, pts[-1][1] + dy))
    return pts


def lawnmower(heading: float, line_length: float, spacing: float, count: int) -> Offsets:
    """``count`` parallel lines of ``line_length`` m, ``spacing`` m apart, turning right then left."""
    side = heading + 90.0
    pts: Offsets = []
    for i in range(count):
        ox, oy = _step(side, i * spacing)
        a, b = (0.0, line_length) if i % 2 == 0 else (line_length, 0.0)
        for along in (a, b):
            dx, dy = _step(heading, along)
            pts.append((ox + dx, oy + dy))
    return pts


def zigzag(heading: float, leg_length: float, turn_angle: float, count: int) -> Offsets:
    """``count`` legs of ``leg_length`` m; the course changes by ``turn_angle`` deg, alternately
    right and left, about the mean ``heading``."""
    half = turn_angle / 2.0
    return _walk([(heading + (half if i % 2 == 0 else -half), leg_length) for i in range(count)])


def polygon(heading: float, sides: int, radius: float) -> Offsets:
    """A closed regular polygon of ``sides`` sides inscribed in a circle of ``radius`` m; the first
    side runs along ``heading``."""
    side = 2.0 * radius * math.sin(math.pi / sides)
    return _walk([(heading + i * 360.0 / sides, side) for i in range(sides)])


def random_route(rng: random.Random, heading: float, waypoints: int, max_turn: float,
                 min_leg: float, max_leg: float) -> Offsets:
    """``waypoints`` points: each leg's length uniform in [min_leg, max_leg] m, each turn uniform in
    [-max_turn, max_turn] deg."""
    legs, course = [], heading
    for i in range(waypoints - 1):
        if i > 0:
            course += rng.uniform(-max_turn, max_turn)
        legs.append((course, rng.uniform(min_leg, max_leg)))
    return _walk(legs)


def racetrack(heading: float, length: float, radius: float, laps: int, arc_points: int) -> Offsets:
    """Two straights of ``length`` m, ``2 radius`` m apart, joined by right-hand half circles of
    ``radius`` m drawn with ``arc_points`` waypoints each, ``laps`` times round."""
    ux, uy = _step(heading, 1.0)
    rx, ry = _step(heading + 90.0, 1.0)

    def at(along: float, across: float) -> tuple[float, float]:
        return along * ux + across * rx, along * uy + across * ry

    pts: Offsets = [(0.0, 0.0)]
    for _ in range(laps):
        # Out along the first straight and round to the right; back along the second and round.
        for end_along, end_across, sign in ((length, 0.0, 1.0), (0.0, 2.0 * radius, -1.0)):
            pts.append(at(end_along, end_across))
            for k in range(1, arc_points + 1):
                a = math.pi * k / arc_points
                pts.append(at(end_along + sign * radius * math.sin(a), radius - sign * radius * math.cos(a)))
    return pts


def zone_boundary_near(lon: float) -> float:
    """The UTM zone boundary (a multiple of 6 deg from -180) nearest ``lon``, never +-180."""
    b = -180.0 + 6.0 * round((lon + 180.0) / 6.0)
    return min(max(b, -174.0), 174.0)


def _route_from(kind: str, origin: tuple[float, float], offsets: Offsets, params: dict[str, Any]) -> Route:
    try:
        proj = UtmProjection.for_origin(*origin)
        x0, y0 = proj.to_xy(*origin)
        wps = []
        for dx, dy in offsets:
            lat, lon = proj.to_latlon(x0 + dx, y0 + dy)
            lon = (lon + 180.0) % 360.0 - 180.0
            check_latlon(lat, lon)
            wps.append((round(lat, 8), round(lon, 8)))
    except ProjectionError as exc:
        raise GenerateError(f"the route leaves the UTM range: {exc}") from None
    length = ordered_sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(offsets, offsets[1:]))
    return Route(kind, tuple(wps), params, length)


def generate(kind: str, *, seed: int = 1, origin: tuple[float, float] = DEFAULT_ORIGIN,
             heading: float | None = None, **opts: Any) -> Route:
    """The route of ``kind`` with the kind's options (``KINDS[kind]``'s defaults for those left out)."""
    if kind not in KINDS:
        raise GenerateError(f"unknown mission kind {kind!r} (kinds: {', '.join(KINDS)})")
    try:
        check_latlon(*origin)
    except ProjectionError as exc:
        raise GenerateError(f"--origin: {exc}") from None
    spec = KINDS[kind]
    unknown = set(opts) - set(spec.defaults)
    if unknown:
        raise GenerateError(f"{kind}: unknown option(s) {', '.join(sorted(unknown))}")
    values = {**spec.defaults, **{k: v for k, v in opts.items() if v is not None}}
    if kind == "random" and values["min_leg"] > values["max_leg"]:
        raise GenerateError(f"random: --min-leg {values['min_leg']:g} m is longer than --max-leg {values['max_leg']:g} m")
    rng = random.Random(f"{kind}:{seed}")
    if heading is not None:
        course = heading
    elif kind == "zone-crossing":  # east or west, within 30 deg, so the route reaches the boundary
        course = round(rng.choice((90.0, 270.0)) + rng.uniform(-30.0, 30.0), 3)
    else:
        course = round(rng.uniform(0.0, 360.0), 3)
    if kind == "zone-crossing":
        boundary = zone_boundary_near(origin[1])
        # Start before_m west (or east, for a westward course) of the boundary, in the start's zone.
        east = math.sin(math.radians(course))
        if abs(east) < 0.5:
            raise GenerateError("zone-crossing: --heading must run east or west (within 60 deg of 90 or 270)")
        before = values["before_m"]
        start_lon = boundary - math.copysign(1.0, east) * before / (111_320.0 * math.cos(math.radians(origin[0])))
        origin = (origin[0], start_lon)
    offsets = spec.build(rng, course, values)
    route = _route_from(kind, origin, offsets, {"seed": seed, "origin": list(origin), "heading_deg": course, **values})
    if kind == "zone-crossing":
        zones = {UtmProjection.for_origin(lat, lon).zone_number for lat, lon in route.waypoints}
        if len(zones) < 2:
            raise GenerateError("zone-crossing: the route does not cross a zone boundary here "
                                "(a special zone, e.g. Norway's 32V); lengthen it or move the origin")
    return route


@dataclass(frozen=True, slots=True)
class KindSpec:
    """A mission kind: its options (name -> (default, help, check)) and its geometry."""

    options: dict[str, tuple[Any, str, Callable[[Any], bool]]]
    build: Callable[[random.Random, float, dict[str, Any]], Offsets]
    help: str

    @property
    def defaults(self) -> dict[str, Any]:
        return {name: d for name, (d, _, _) in self.options.items()}


def _pos(v: float) -> bool:
    return math.isfinite(v) and v > 0


KINDS: dict[str, KindSpec] = {
    "lawnmower": KindSpec(
        {"line_length": (300.0, "length of each line, m", _pos), "spacing": (40.0, "distance between lines, m", _pos),
         "count": (4, "number of lines (>= 1)", lambda v: v >= 1)},
        lambda rng, h, o: lawnmower(h, o["line_length"], o["spacing"], o["count"]),
        "parallel survey lines"),
    "zigzag": KindSpec(
        {"leg_length": (150.0, "length of each leg, m", _pos),
         "turn_angle": (90.0, "course change at each vertex, deg (0, 180]", lambda v: 0 < v <= 180),
         "count": (6, "number of legs (>= 1)", lambda v: v >= 1)},
        lambda rng, h, o: zigzag(h, o["leg_length"], o["turn_angle"], o["count"]),
        "legs alternating right and left turns"),
    "polygon": KindSpec(
        {"sides": (6, "number of sides (>= 3)", lambda v: v >= 3), "radius": (150.0, "circumradius, m", _pos)},
        lambda rng, h, o: polygon(h, o["sides"], o["radius"]),
        "a closed regular polygon"),
    "random": KindSpec(
        {"waypoints": (8, "number of waypoints (>= 2)", lambda v: v >= 2),
         "max_turn": (180.0, "largest turn drawn, deg [0, 180]", lambda v: 0 <= v <= 180),
         "min_leg": (30.0, "shortest leg drawn, m", _pos), "max_leg": (1000.0, "longest leg drawn, m", _pos)},
        lambda rng, h, o: random_route(rng, h, o["waypoints"], o["max_turn"], o["min_leg"], o["max_leg"]),
        "random turns up to 180 deg and legs of 30-1000 m"),
    "racetrack": KindSpec(
        {"length": (300.0, "length of each straight, m", _pos), "radius": (40.0, "radius of the turns, m", _pos),
         "laps": (2, "laps (>= 1)", lambda v: v >= 1), "arc_points": (4, "waypoints per half circle (>= 2)", lambda v: v >= 2)},
        lambda rng, h, o: racetrack(h, o["length"], o["radius"], o["laps"], o["arc_points"]),
        "two straights joined by half circles"),
    "zone-crossing": KindSpec(
        {"length": (1000.0, "route length, m", _pos), "before_m": (300.0, "distance from the start to the boundary, m", _pos),
         "legs": (4, "number of legs (>= 1)", lambda v: v >= 1)},
        lambda rng, h, o: _walk([(h, o["length"] / o["legs"])] * o["legs"]),
        "a straight route across the UTM zone boundary nearest the origin"),
}


def plan_document(route: Route, *, speed_mps: float = 2.0, acceptance_m: float = 0.0,
                  fence_margin_m: float = DEFAULT_FENCE_MARGIN_M) -> dict[str, Any]:
    """The QGroundControl ``.plan`` JSON of ``route`` (mission version 2, SimpleItems)."""
    items = []
    for i, (lat, lon) in enumerate(route.waypoints):
        items.append({
            "AMSLAltAboveTerrain": None, "Altitude": 0, "AltitudeMode": 1, "autoContinue": True,
            "command": MAV_CMD_NAV_WAYPOINT, "doJumpId": i + 1, "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT,
            "params": [0, acceptance_m, 0, None, lat, lon, 0], "type": "SimpleItem",
        })
    polygons = []
    if fence_margin_m > 0:
        polygons.append({"inclusion": True, "polygon": _fence(route, fence_margin_m), "version": 1})
    home = route.waypoints[0]
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": speed_mps, "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA, "globalPlanAltitudeMode": 1,
            "hoverSpeed": 1, "items": items, "plannedHomePosition": [home[0], home[1], 0],
            "vehicleType": MAV_TYPE_SURFACE_BOAT, "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
        "generator": {"command": "hil missions generate", "kind": route.kind, **route.params,
                      "length_m": round(route.length_m, 3)},
    }


def _fence(route: Route, margin_m: float) -> list[list[float]]:
    """A rectangle (in the first waypoint's UTM zone) around the route, ``margin_m`` m out."""
    proj = UtmProjection.for_origin(*route.waypoints[0])
    xy = [proj.to_xy(lat, lon) for lat, lon in route.waypoints]
    x0, x1 = min(p[0] for p in xy) - margin_m, max(p[0] for p in xy) + margin_m
    y0, y1 = min(p[1] for p in xy) - margin_m, max(p[1] for p in xy) + margin_m
    out = []
    for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        lat, lon = proj.to_latlon(x, y)
        try:
            check_latlon(lat, (lon + 180.0) % 360.0 - 180.0)
        except ProjectionError as exc:
            raise GenerateError(f"the geofence leaves the UTM range ({exc}); use a smaller --fence-margin") from None
        out.append([round(lat, 8), round((lon + 180.0) % 360.0 - 180.0, 8)])
    return out


# The fence must hold the planned path (its U-turns and keyholes swing out beyond the waypoints) and
# this much more: the boat's tracking error around it (its turn overshoot is a few metres).
FENCE_TRACK_ALLOWANCE_M = 10.0


def plan_text(route: Route, source: str, **plan_opts: Any) -> str:
    """The ``.plan`` text of ``route``, checked with ``parse_plan``, and its fence against the path
    the boat plans through it (``check_fence_margin``)."""
    text = json.dumps(plan_document(route, **plan_opts), indent=4) + "\n"
    try:
        mission = parse_plan(text, source)
    except MissionError as exc:  # a generator defect, not the user's: say so plainly
        raise GenerateError(f"generated plan does not load ({exc})") from None
    margin = plan_opts.get("fence_margin_m", DEFAULT_FENCE_MARGIN_M)
    if margin > 0:
        check_fence_margin(mission, margin)
    return text


def check_fence_margin(mission: Mission, margin_m: float) -> None:
    """Refuse a ``--fence-margin`` the boat's own path breaches: the path the supervisor plans through the
    waypoints (default config, calm and rough-water turn margins) reaches beyond the waypoints' box by
    its excursion, and the fence must hold that plus ``FENCE_TRACK_ALLOWANCE_M``."""
    from supervisor.supervisor import SupervisorParams, planned_paths

    wps = mission.to_local().waypoints
    x0, x1 = min(w.x for w in wps), max(w.x for w in wps)
    y0, y1 = min(w.y for w in wps), max(w.y for w in wps)
    excursion = 0.0
    for plan in planned_paths(SupervisorParams(), wps):
        for x, y in plan.points():
            excursion = max(excursion, x0 - x, x - x1, y0 - y, y - y1)
    needed = excursion + FENCE_TRACK_ALLOWANCE_M
    if margin_m < needed:
        raise GenerateError(f"--fence-margin {margin_m:g} m: the planned turns reach {excursion:.1f} m beyond the "
                            f"waypoints, so the boat would breach its own fence; use at least {math.ceil(needed):d} m")


def write_plan(path: Path, route: Route, **plan_opts: Any) -> str:
    """Write the ``.plan`` of ``route`` to ``path``; its text."""
    text = plan_text(route, str(path), **plan_opts)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return text


# ----------------------------------------------------------------------------------------------
# The command line (hil.cli hands ``hil missions ...`` here)


def _origin(text: str) -> tuple[float, float]:
    """``LAT,LON`` (a negative latitude needs ``--origin=-33.9,18.4``)."""
    try:
        lat, lon = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None
    try:
        check_latlon(lat, lon)
    except ProjectionError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return lat, lon


def _checked(tp: type, check: Callable[[Any], bool], what: str) -> Callable[[str], Any]:
    def convert(text: str) -> Any:
        try:
            value = tp(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'an integer' if tp is int else 'a number'}, got {text!r}") from None
        if not check(value):
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed ({what})")
        return value
    return convert


# The canonical suite, configs/missions/suite/ (``hil missions suite`` rewrites it; a test checks
# the files are what these commands make).  Sizes keep each under ~15 simulated minutes.
SUITE_DIR = Path(__file__).resolve().parents[2] / "configs" / "missions" / "suite"
SUITE: dict[str, list[str]] = {
    "lawnmower.plan": ["lawnmower", "--heading", "0", "--line-length", "200", "--spacing", "40", "--count", "4"],
    "lawnmower-tight.plan": ["lawnmower", "--heading", "135", "--line-length", "150", "--spacing", "15", "--count", "6"],
    "zigzag-60.plan": ["zigzag", "--heading", "45", "--turn-angle", "60", "--leg-length", "120", "--count", "6"],
    "zigzag-120.plan": ["zigzag", "--heading", "300", "--turn-angle", "120", "--leg-length", "120", "--count", "6"],
    "polygon-4.plan": ["polygon", "--heading", "90", "--sides", "4", "--radius", "120"],
    "polygon-8.plan": ["polygon", "--heading", "10", "--sides", "8", "--radius", "150"],
    "random-1.plan": ["random", "--seed", "1", "--waypoints", "6", "--max-leg", "300"],
    "random-2.plan": ["random", "--seed", "2", "--waypoints", "6", "--max-leg", "300"],
    "random-long.plan": ["random", "--seed", "3", "--waypoints", "4"],
    "racetrack.plan": ["racetrack", "--heading", "200", "--length", "250", "--radius", "40", "--laps", "2"],
    "zone-crossing.plan": ["zone-crossing", "--heading", "270", "--length", "800"],
    "south-zone-crossing.plan": ["zone-crossing", "--origin=-45.2,-71.9", "--heading", "95", "--length", "800"],
    "south-lawnmower.plan": ["lawnmower", "--origin=-33.9,18.4", "--heading", "60", "--line-length", "200",
                             "--spacing", "40", "--count", "4"],
}


def configure_parser(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="missions_command", required=True)
    suite = sub.add_parser("suite", help=f"rewrite the canonical suite ({len(SUITE)} missions, SUITE)")
    suite.add_argument("-o", "--output", type=Path, default=SUITE_DIR, metavar="DIR")
    gen = sub.add_parser("generate", help="write a QGroundControl .plan of a generated mission")
    kinds = gen.add_subparsers(dest="kind", required=True, metavar="KIND")
    for name, spec in KINDS.items():
        k = kinds.add_parser(name, help=spec.help)
        k.add_argument("-o", "--output", type=Path, required=True, metavar="FILE.plan")
        k.add_argument("--seed", type=int, default=1, help="draws the heading (when not given) and a random route")
        k.add_argument("--origin", type=_origin, default=DEFAULT_ORIGIN, metavar="LAT,LON",
                       help=f"first waypoint (default {DEFAULT_ORIGIN[0]},{DEFAULT_ORIGIN[1]})")
        k.add_argument("--heading", type=_checked(float, math.isfinite, "finite"), default=None, metavar="DEG",
                       help="compass heading of the first leg (default: drawn from the seed)")
        k.add_argument("--speed", type=_checked(float, lambda v: MIN_SPEED_MPS <= v <= MAX_SPEED_MPS,
                                                f"the boat's [{MIN_SPEED_MPS:g}, {MAX_SPEED_MPS:g}] m/s"),
                       default=2.0, metavar="M/S", help="cruise speed")
        k.add_argument("--acceptance", type=_checked(float, lambda v: math.isfinite(v) and v >= 0, ">= 0"),
                       default=0.0, metavar="M", help="acceptance radius (0: the stack's default)")
        k.add_argument("--fence-margin", type=_checked(float, lambda v: math.isfinite(v) and v >= 0, ">= 0"),
                       default=DEFAULT_FENCE_MARGIN_M, metavar="M",
                       help="inclusion geofence this far around the route (0: none)")
        for opt, (default, help_text, check) in spec.options.items():
            k.add_argument(f"--{opt.replace('_', '-')}", dest=opt, type=_checked(type(default), check, help_text),
                           default=None, help=f"{help_text} (default {default})")


def run(args: argparse.Namespace) -> int:
    if args.missions_command == "suite":
        return write_suite(args.output)
    opts = {name: getattr(args, name) for name in KINDS[args.kind].options}
    try:
        route = generate(args.kind, seed=args.seed, origin=args.origin, heading=args.heading, **opts)
        write_plan(args.output, route, speed_mps=args.speed, acceptance_m=args.acceptance,
                   fence_margin_m=args.fence_margin)
    except GenerateError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"hil: {args.output}: cannot write ({exc.strerror})", file=sys.stderr)
        return 2
    print(f"{args.output}: {route.kind}, {len(route.waypoints)} waypoints, {route.length_m:.0f} m "
          f"(~{route.length_m / args.speed:.0f} s at {args.speed:g} m/s)")
    return 0


def write_suite(directory: Path) -> int:
    """Write every mission of ``SUITE`` into ``directory`` with the same parser and generator."""
    parser = argparse.ArgumentParser(prog="hil missions")
    configure_parser(parser)
    for name, argv in SUITE.items():
        rc = run(parser.parse_args(["generate", *argv, "-o", str(directory / name)]))
        if rc:
            return rc
    return 0
