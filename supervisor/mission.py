"""Missions: QGroundControl ``.plan`` files -> waypoints in the run's local ENU frame.

The dissertation's path planner hands the guidance a "desired trajectory ...
constructed by sequentially connecting a set of waypoints" (Sec. 4.1.2,
Fig. 4-2), each with a circle of acceptance.  Here the waypoints come from a
mission planned in QGroundControl and saved as its JSON ``.plan`` file, and are
projected into the local frame of the run (Sec. 4.3: GPS fixes go to UTM; the
zone of the mission's first waypoint is kept for the whole run, see
:mod:`common.geo`).

Supported plan content (everything else is rejected with a :class:`MissionError`
that names the item and the field, so an operator never runs a mission that
means something other than what the file says):

* ``mission.items``: ``SimpleItem`` s with

  - command 16, ``MAV_CMD_NAV_WAYPOINT``: ``params[1]`` acceptance radius (m;
    0 or null -> the default; at most ``MAX_ACCEPTANCE_RADIUS_M``), ``params[4]`` latitude, ``params[5]``
    longitude.  Hold time (``params[0]``), pass radius (``params[2]``), yaw
    (``params[3]``) and altitude (``params[6]``) mean nothing to a surface
    boat and are ignored.  ``frame`` must be a global frame.
  - command 178, ``MAV_CMD_DO_CHANGE_SPEED``: ``params[1]`` speed in m/s for the
    legs that follow (-1 or 0: unchanged); ``params[0]`` speed type 0 or 1.

  Speeds (these and ``cruiseSpeed``) must be ones the boat can fly, [``MIN_SPEED_MPS``,
  ``MAX_SPEED_MPS``]; waypoints and the planned home must lie ``UTM_EDGE_MARGIN_M`` inside the UTM
  latitudes, and the home within ``MAX_HOME_DISTANCE_M`` of waypoint 0, in its UTM zone.

* ``mission.cruiseSpeed``: the cruise speed before any DO_CHANGE_SPEED.
* ``mission.plannedHomePosition``: ``[lat, lon, alt]`` (optional).
* ``geoFence`` version 2 (what QGroundControl writes today; ``GeoFenceController``):
  ``polygons`` of ``{"polygon": [[lat, lon], ...], "inclusion": bool, "version": 1}``.  Geofence
  circles and a breach return point are not supported and are rejected rather than dropped, and
  so is QGroundControl's older version-1 fence (``"polygon": [...]``), which QGroundControl itself
  no longer reads.  A polygon must enclose an area (at least ``MIN_FENCE_AREA_M2``) without
  crossing itself; every waypoint and the planned home must be inside each inclusion polygon and
  outside each exclusion polygon: a fence the route cannot keep to is refused at load (naming the
  item) rather than breached under way.
* ``rallyPoints`` version 2 with no points (rally points mean nothing here: a failsafe ends in
  Recovery, there is no return to a rally point).

The plan's sections (the top level, ``mission``, ``geoFence`` and its polygons, ``rallyPoints``)
may hold only the keys QGroundControl writes (``generator``, at the top level, is
``hil missions generate``'s record of how it made the file); an unknown key, or a ``version``
other than QGroundControl's (plan 1, mission 2, geoFence 2, polygon 1, rallyPoints 2), is refused
rather than ignored.  (Mission items' own extra keys are not checked: each field this parser reads
is.)

A plan file is read by ``common.user_input.read_user_file``: a regular file of at most
``MAX_PLAN_BYTES`` (a pipe, a device, a directory or a symlink loop is one line, unread).

This module does file I/O (``load_plan``) and validation only; the guidance
(:mod:`supervisor.guidance`) works on the :class:`LocalPath` it produces.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.geo import UtmProjection
from common.numeric import ordered_sum
from common.user_input import UserFileError, clip, read_user_file
from supervisor.failsafe import point_in_polygon

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_DO_CHANGE_SPEED = 178

DEFAULT_ACCEPTANCE_RADIUS_M = 5.0
# A waypoint's acceptance radius is at most this: ArduPilot Rover's WP_RADIUS range (0-100 m).  A
# larger circle is no waypoint (9.2e18 m counted it reached from anywhere).
MAX_ACCEPTANCE_RADIUS_M = 100.0
# The speeds the boat can fly (docs/supervisor.md, "Mission speeds"): below MIN_SPEED_MPS the outboard
# at idle has no steerage way (the heading fit and the turns' yaw rates assume the boat moves); above
# MAX_SPEED_MPS, the hull's top speed (hil.sim.hull.HullParams.top_speed_mps), the surge loop
# saturates and the boat would fly slower than the plan says.
MIN_SPEED_MPS = 1.0
MAX_SPEED_MPS = 6.0
# Waypoints and the planned home stay this far inside the UTM latitudes [-80, 84] deg: the planned
# turns (a keyhole reaches 2.7 turn radii beyond its waypoint) and the track around them must too.
UTM_EDGE_MARGIN_M = 1000.0
MAX_HOME_DISTANCE_M = 50_000.0  # the planned home from waypoint 0 (and in its UTM zone)
_M_PER_DEG_LAT = 111_320.0

# MAV_FRAME values whose x/y are latitude/longitude in degrees (GLOBAL, GLOBAL_RELATIVE_ALT,
# GLOBAL_INT, GLOBAL_RELATIVE_ALT_INT, GLOBAL_TERRAIN_ALT, GLOBAL_TERRAIN_ALT_INT).
_GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})

# QGroundControl's .plan format: each section's keys and version (tests/data/qgc_plan.schema.json).
PLAN_VERSION = 1
MISSION_VERSION = 2
GEOFENCE_VERSION = 2
FENCE_POLYGON_VERSION = 1
RALLY_POINTS_VERSION = 2
_TOP_KEYS = frozenset({"fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints", "generator"})
_MISSION_KEYS = frozenset({"version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed", "items",
                           "plannedHomePosition", "globalPlanAltitudeMode"})
_GEOFENCE_KEYS = frozenset({"version", "polygons", "circles", "breachReturn"})
_FENCE_POLYGON_KEYS = frozenset({"inclusion", "polygon", "version"})
_RALLY_POINTS_KEYS = frozenset({"version", "points"})

MAX_PLAN_BYTES = 64 << 20  # a plan file larger than this is refused unread (QGC's are kilobytes)
MIN_FENCE_AREA_M2 = 1.0  # a polygon enclosing less is a line or a point: no boat fits inside
MAX_FENCE_VERTICES = 1000  # per polygon

_COMMAND_NAMES = {
    16: "NAV_WAYPOINT",
    17: "NAV_LOITER_UNLIM",
    19: "NAV_LOITER_TIME",
    20: "NAV_RETURN_TO_LAUNCH",
    21: "NAV_LAND",
    22: "NAV_TAKEOFF",
    112: "CONDITION_DELAY",
    177: "DO_JUMP",
    178: "DO_CHANGE_SPEED",
    183: "DO_SET_SERVO",
    201: "DO_SET_ROI",
    206: "DO_SET_CAM_TRIGG_DIST",
}


class MissionError(ValueError):
    """A mission that cannot be used, with where in the file the problem is.

    ``str(err)`` is a single line ``"{path}: {where}: {message}"`` for the CLI.
    """

    def __init__(self, path: str, where: str, message: str) -> None:
        self.path = str(path)
        self.where = where
        self.message = " ".join(str(message).split())  # always one line
        super().__init__(f"{self.path}: {self.where}: {self.message}")


@dataclass(frozen=True, slots=True)
class Waypoint:
    """One NAV_WAYPOINT.  ``cruise_speed_mps`` is the speed in force on the leg that ends here
    (None when the plan sets none: the guidance then uses its own default)."""

    latitude_deg: float
    longitude_deg: float
    acceptance_radius_m: float
    cruise_speed_mps: float | None


@dataclass(frozen=True, slots=True)
class GeofencePolygon:
    """A geofence polygon; ``vertices`` are (latitude_deg, longitude_deg), the boat must stay
    inside when ``inclusion`` and outside otherwise."""

    vertices: tuple[tuple[float, float], ...]
    inclusion: bool

    def to_local(self, projection: UtmProjection) -> tuple[tuple[float, float], ...]:
        """The vertices as (x, y) in the run's local frame."""
        return tuple(projection.to_xy(lat, lon) for lat, lon in self.vertices)


@dataclass(frozen=True, slots=True)
class LocalWaypoint:
    """A waypoint in the local ENU frame (x = UTM easting, y = UTM northing, metres)."""

    x: float
    y: float
    acceptance_radius_m: float
    cruise_speed_mps: float | None


@dataclass(frozen=True, slots=True)
class LocalPath:
    """The desired trajectory of Fig. 4-2: waypoints connected in order."""

    waypoints: tuple[LocalWaypoint, ...]

    @property
    def total_length_m(self) -> float:
        """Sum of the leg lengths from the first waypoint to the last."""
        wps = self.waypoints
        return ordered_sum(math.hypot(b.x - a.x, b.y - a.y) for a, b in zip(wps, wps[1:]))


@dataclass(frozen=True, slots=True)
class Mission:
    """A validated mission as read from a plan file."""

    waypoints: tuple[Waypoint, ...]
    geofence: tuple[GeofencePolygon, ...]
    home: tuple[float, float] | None
    source: str

    def projection(self) -> UtmProjection:
        """The UTM zone (and hemisphere) of the first waypoint, kept for the whole run."""
        first = self.waypoints[0]
        return UtmProjection.for_origin(first.latitude_deg, first.longitude_deg)

    def to_local(self, projection: UtmProjection | None = None) -> LocalPath:
        """The waypoints in ``projection`` (default: :meth:`projection`)."""
        proj = projection if projection is not None else self.projection()
        local = []
        for wp in self.waypoints:
            x, y = proj.to_xy(wp.latitude_deg, wp.longitude_deg)
            local.append(LocalWaypoint(x, y, wp.acceptance_radius_m, wp.cruise_speed_mps))
        return LocalPath(tuple(local))


# ----------------------------------------------------------------------------------------------
# Loading and parsing


def load_plan(path: str | Path, default_acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M) -> Mission:
    """Read and validate a QGroundControl ``.plan`` file.  Raises :class:`MissionError`."""
    return parse_plan(read_plan_text(path), str(path), default_acceptance_radius_m)


def read_plan_text(path: str | Path) -> str:
    """The text of a plan file (``read_user_file``: a regular file of at most ``MAX_PLAN_BYTES``,
    refused unread otherwise), UTF-8 with or without a BOM.  Raises :class:`MissionError`."""
    try:
        data = read_user_file(path, MAX_PLAN_BYTES, "plan file")
    except UserFileError as exc:
        raise MissionError(exc.path, "file", exc.reason) from None
    try:
        return data.decode("utf-8-sig")  # tolerate a BOM
    except UnicodeDecodeError as exc:
        raise MissionError(str(path), "file", f"not UTF-8 text (byte {exc.start})") from None


def parse_plan(
    text: str, source: str, default_acceptance_radius_m: float = DEFAULT_ACCEPTANCE_RADIUS_M
) -> Mission:
    """Validate the text of a QGroundControl ``.plan`` file; ``source`` names it in errors."""
    if not (math.isfinite(default_acceptance_radius_m) and default_acceptance_radius_m > 0.0):
        raise ValueError(f"default_acceptance_radius_m must be > 0, got {default_acceptance_radius_m!r}")
    p = _Parser(source)
    if text.lstrip().startswith("QGC WPL"):
        p.fail("file", "QGC WPL 110 text missions are not supported: save it as a .plan from QGroundControl")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        where = f"line {exc.lineno} column {exc.colno}"
        raise MissionError(source, where, f"not valid JSON: {exc.msg}") from None
    except RecursionError:
        raise MissionError(source, "file", "not valid JSON: nested too deeply") from None

    top = p.obj(doc, "(top level)")
    file_type = top.get("fileType")
    if file_type != "Plan":
        p.fail("fileType", f'must be "Plan", got {_show(file_type)}')
    p.keys(top, _TOP_KEYS, "")
    p.version(top, "", PLAN_VERSION, required=False)

    mission = p.obj(p.required(top, "mission", ""), "mission")
    p.keys(mission, _MISSION_KEYS, "mission")
    p.version(mission, "mission", MISSION_VERSION, required=False)
    waypoints, items_of = _parse_items(p, mission, default_acceptance_radius_m)
    home = _parse_home(p, mission)
    _parse_rally_points(p, top)
    geofence = _parse_geofence(p, top)
    projection = UtmProjection.for_origin(waypoints[0].latitude_deg, waypoints[0].longitude_deg)
    if home is not None:
        _check_home(p, home, projection, waypoints[0])
    _check_geofence(p, geofence, waypoints, items_of, home, projection)
    return Mission(waypoints=waypoints, geofence=geofence, home=home, source=source)


def _parse_items(p: "_Parser", mission: dict[str, Any],
                 default_radius: float) -> tuple[tuple[Waypoint, ...], tuple[str, ...]]:
    """The waypoints, and the item each came from (``mission.items[i]``, for the checks that follow)."""
    speed: float | None = None
    if mission.get("cruiseSpeed") is not None:
        speed = p.speed(mission["cruiseSpeed"], "mission.cruiseSpeed")

    items = p.required(mission, "items", "mission")
    if not isinstance(items, list):
        p.fail("mission.items", f"must be a list of mission items, got {_kind(items)}")

    waypoints: list[Waypoint] = []
    items_of: list[str] = []
    for i, raw in enumerate(items):
        where = f"mission.items[{i}]"
        item = p.obj(raw, where)
        item_type = item.get("type")
        if item_type == "ComplexItem":
            kind = item.get("complexItemType")
            what = f" ({_show(kind)})" if kind is not None else ""
            p.fail(
                f"{where}.type",
                f"ComplexItem{what} is not supported; convert it to waypoints in QGroundControl",
            )
        if item_type != "SimpleItem":
            p.fail(f"{where}.type", f'must be "SimpleItem", got {_show(item_type)}')

        command = p.required(item, "command", where)
        if isinstance(command, bool) or not isinstance(command, int):
            p.fail(f"{where}.command", f"must be an integer MAV_CMD, got {_show(command)}")
        auto = item.get("autoContinue", True)
        if not isinstance(auto, bool):
            p.fail(f"{where}.autoContinue", f"must be true or false, got {_show(auto)}")
        if not auto:
            p.fail(f"{where}.autoContinue", "false (stop at this item) is not supported")

        params = p.required(item, "params", where)
        if not isinstance(params, list) or len(params) != 7:
            got = f"{len(params)} entries" if isinstance(params, list) else _kind(params)
            p.fail(f"{where}.params", f"must be a list of 7 numbers or nulls, got {got}")
        for k, value in enumerate(params):
            if value is not None and not _is_number(value):
                p.fail(f"{where}.params[{k}]", f"must be a number or null, got {_show(value)}")

        if command == MAV_CMD_NAV_WAYPOINT:
            frame = item.get("frame", 3)
            if isinstance(frame, bool) or frame not in _GLOBAL_FRAMES:
                p.fail(
                    f"{where}.frame",
                    f"{_show(frame)} is not a global (latitude/longitude) MAV_FRAME; use one of "
                    f"{', '.join(str(f) for f in sorted(_GLOBAL_FRAMES))}",
                )
            lat = p.inside_utm(p.latitude(params[4], f"{where}.params[4]"), f"{where}.params[4]")
            lon = p.longitude(params[5], f"{where}.params[5]")
            radius = params[1]
            if radius is None or radius == 0:
                radius_m = default_radius
            else:
                radius_m = float(radius)
                if not (math.isfinite(radius_m) and 0.0 <= radius_m <= MAX_ACCEPTANCE_RADIUS_M):
                    p.fail(
                        f"{where}.params[1]",
                        f"acceptance radius {_show(radius)} m is outside [0, {MAX_ACCEPTANCE_RADIUS_M:g}] m "
                        "(0: default)",
                    )
            waypoints.append(Waypoint(lat, lon, radius_m, speed))
            items_of.append(where)
        elif command == MAV_CMD_DO_CHANGE_SPEED:
            speed_type = params[0]
            if speed_type is not None and speed_type not in (0, 1):
                p.fail(
                    f"{where}.params[0]",
                    f"speed type {_show(speed_type)} is not supported (0 airspeed or 1 ground speed)",
                )
            new_speed = params[1]
            if new_speed is None:
                p.fail(f"{where}.params[1]", "speed is missing (null); use -1 for unchanged")
            if new_speed not in (-1, 0):
                speed = p.speed(new_speed, f"{where}.params[1]")
        else:
            name = _COMMAND_NAMES.get(command)
            label = f"{command} ({name})" if name else str(command)
            p.fail(
                f"{where}.command",
                f"command {label} is not supported; only 16 (NAV_WAYPOINT) and 178 (DO_CHANGE_SPEED)",
            )

    if len(waypoints) < 2:
        found = len(waypoints)
        p.fail("mission.items", f"a mission needs at least 2 waypoints (NAV_WAYPOINT), found {found}")
    return tuple(waypoints), tuple(items_of)


def _parse_home(p: "_Parser", mission: dict[str, Any]) -> tuple[float, float] | None:
    raw = mission.get("plannedHomePosition")
    if raw is None:
        return None
    where = "mission.plannedHomePosition"
    if not isinstance(raw, list) or len(raw) not in (2, 3):
        p.fail(where, f"must be [latitude, longitude, altitude], got {_show(raw)}")
    return p.inside_utm(p.latitude(raw[0], f"{where}[0]"), f"{where}[0]"), p.longitude(raw[1], f"{where}[1]")


def _check_home(p: "_Parser", home: tuple[float, float], projection: UtmProjection, first: Waypoint) -> None:
    """Refuse a planned home the boat cannot be at when it starts the route: in another UTM zone than
    waypoint 0 (the run's frame) or more than ``MAX_HOME_DISTANCE_M`` from it."""
    where = "mission.plannedHomePosition"
    zone = UtmProjection.for_origin(*home)
    if zone.zone_number != projection.zone_number:
        p.fail(where, f"is in UTM zone {zone.label}, waypoint 0 in {projection.label}: a home in another zone than "
               "the route is not where this boat starts it")
    hx, hy = projection.to_xy(*home)
    wx, wy = projection.to_xy(first.latitude_deg, first.longitude_deg)
    distance = math.hypot(hx - wx, hy - wy)
    if distance > MAX_HOME_DISTANCE_M:
        p.fail(where, f"is {distance / 1000.0:.0f} km from waypoint 0, more than {MAX_HOME_DISTANCE_M / 1000.0:g} km: "
               "not where this boat starts the route")


def _parse_geofence(p: "_Parser", top: dict[str, Any]) -> tuple[GeofencePolygon, ...]:
    raw = top.get("geoFence")
    if raw is None:
        return ()
    fence = p.obj(raw, "geoFence")
    if fence.get("version") == 1:
        p.fail("geoFence.version", "1 (QGroundControl's older fence format) is not read, nor by QGroundControl "
               f"today; redraw the fence in QGroundControl (geoFence version {GEOFENCE_VERSION})")
    p.version(fence, "geoFence", GEOFENCE_VERSION, required=True)
    p.keys(fence, _GEOFENCE_KEYS, "geoFence")
    if "breachReturn" in fence:
        p.fail("geoFence.breachReturn", "a breach return point is not supported (a breach sends the boat to "
               "Recovery); remove it in QGroundControl")
    circles = fence.get("circles", [])
    if not isinstance(circles, list):
        p.fail("geoFence.circles", f"must be a list, got {_kind(circles)}")
    if circles:
        p.fail("geoFence.circles", "geofence circles are not supported; draw the fence as a polygon")
    polygons = fence.get("polygons", [])
    if not isinstance(polygons, list):
        p.fail("geoFence.polygons", f"must be a list, got {_kind(polygons)}")
    out: list[GeofencePolygon] = []
    for i, raw_poly in enumerate(polygons):
        where = f"geoFence.polygons[{i}]"
        poly = p.obj(raw_poly, where)
        p.keys(poly, _FENCE_POLYGON_KEYS, where)
        p.version(poly, where, FENCE_POLYGON_VERSION, required=False)
        inclusion = p.required(poly, "inclusion", where)
        if not isinstance(inclusion, bool):
            p.fail(f"{where}.inclusion", f"must be true or false, got {_show(inclusion)}")
        vertices_raw = p.required(poly, "polygon", where)
        if not isinstance(vertices_raw, list) or len(vertices_raw) < 3:
            got = f"{len(vertices_raw)} vertices" if isinstance(vertices_raw, list) else _kind(vertices_raw)
            p.fail(f"{where}.polygon", f"must be a list of at least 3 [latitude, longitude], got {got}")
        if len(vertices_raw) > MAX_FENCE_VERTICES:
            p.fail(f"{where}.polygon", f"{len(vertices_raw)} vertices, more than the {MAX_FENCE_VERTICES} supported")
        vertices: list[tuple[float, float]] = []
        for k, vertex in enumerate(vertices_raw):
            vwhere = f"{where}.polygon[{k}]"
            if not isinstance(vertex, list) or len(vertex) != 2:
                p.fail(vwhere, f"must be [latitude, longitude], got {_show(vertex)}")
            vertices.append((p.latitude(vertex[0], f"{vwhere}[0]"), p.longitude(vertex[1], f"{vwhere}[1]")))
        out.append(GeofencePolygon(tuple(vertices), inclusion))
    return tuple(out)


def _parse_rally_points(p: "_Parser", top: dict[str, Any]) -> None:
    raw = top.get("rallyPoints")
    if raw is None:
        return
    rally = p.obj(raw, "rallyPoints")
    p.keys(rally, _RALLY_POINTS_KEYS, "rallyPoints")
    p.version(rally, "rallyPoints", RALLY_POINTS_VERSION, required=False)
    points = rally.get("points", [])
    if not isinstance(points, list):
        p.fail("rallyPoints.points", f"must be a list, got {_kind(points)}")
    if points:
        p.fail("rallyPoints.points", "rally points are not supported (a failsafe ends in Recovery, not at a "
               "rally point); remove them in QGroundControl")


def _check_geofence(
    p: "_Parser", fence: tuple[GeofencePolygon, ...], waypoints: tuple[Waypoint, ...], items_of: tuple[str, ...],
    home: tuple[float, float] | None, projection: UtmProjection,
) -> None:
    """Refuse a polygon no route could keep to: no area, crossing itself, a waypoint (the item named)
    or the planned home (where the boat starts) on the wrong side of it."""
    points = [projection.to_xy(w.latitude_deg, w.longitude_deg) for w in waypoints]
    home_xy = projection.to_xy(*home) if home is not None else None
    for i, poly in enumerate(fence):
        where = f"geoFence.polygons[{i}].polygon"
        vertices = _distinct_vertices(poly.to_local(projection))
        crossing = _self_crossing(vertices) if len(vertices) >= 3 else None
        if crossing is not None:
            p.fail(where, f"crosses itself (edges {crossing[0]} and {crossing[1]}); redraw it as a simple polygon")
        area = abs(_signed_area(vertices))
        if area < MIN_FENCE_AREA_M2:
            p.fail(where, f"encloses no area ({area:.3g} m^2): its vertices lie on a line or a point")
        kind = "inclusion" if poly.inclusion else "exclusion"
        side = "outside" if poly.inclusion else "inside"
        if home_xy is not None and point_in_polygon(home_xy[0], home_xy[1], vertices) != poly.inclusion:
            p.fail(where, f"the planned home (mission.plannedHomePosition) is {side} this {kind} fence: "
                   "the boat would start in breach")
        for (x, y), item, w in zip(points, items_of, waypoints):
            if point_in_polygon(x, y, vertices) != poly.inclusion:
                p.fail(item, f"the waypoint ({w.latitude_deg:.6f}, {w.longitude_deg:.6f}) is {side} {kind} fence "
                       f"{i + 1} of {len(fence)}: the boat would breach it")


def _distinct_vertices(vertices: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
    """The vertices without repeats of the one before (nor a last vertex repeating the first)."""
    out: list[tuple[float, float]] = []
    for v in vertices:
        if not out or v != out[-1]:
            out.append(v)
    if len(out) > 1 and out[-1] == out[0]:
        out.pop()
    return tuple(out)


def _signed_area(vertices: tuple[tuple[float, float], ...]) -> float:
    """The shoelace area (> 0 counter-clockwise)."""
    n = len(vertices)
    twice = 0.0
    for k in range(n):
        x1, y1 = vertices[k]
        x2, y2 = vertices[(k + 1) % n]
        twice += x1 * y2 - x2 * y1
    return 0.5 * twice


def _self_crossing(vertices: tuple[tuple[float, float], ...]) -> tuple[int, int] | None:
    """Two edges (k: vertex k -> k + 1) of the closed polygon that touch though not neighbours, or
    neighbours that fold back over each other; None for a simple polygon."""
    n = len(vertices)
    edges = [(vertices[k], vertices[(k + 1) % n]) for k in range(n)]
    # A sweep over x: only edges whose x extents overlap can touch (neighbours always do, at their
    # shared vertex), so each edge is checked against those still open when it opens.
    x_lo = [min(e[0][0], e[1][0]) for e in edges]
    x_hi = [max(e[0][0], e[1][0]) for e in edges]
    open_edges: list[int] = []
    for k in sorted(range(n), key=lambda i: (x_lo[i], i)):
        open_edges = [j for j in open_edges if x_hi[j] >= x_lo[k]]
        for j in open_edges:
            a, b = (j, k) if j < k else (k, j)
            neighbours = b == a + 1 or (a == 0 and b == n - 1)
            (p1, p2), (q1, q2) = edges[a], edges[b]
            if neighbours:
                shared, other_a, other_b = (p2, p1, q2) if b == a + 1 else (p1, p2, q1)
                if _orient(shared, other_a, other_b) == 0.0 and _dot(shared, other_a, other_b) > 0.0:
                    return a, b  # the two edges run back along each other
            elif _segments_touch(p1, p2, q1, q2):
                return a, b
        open_edges.append(k)
    return None


def _orient(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    """The cross product (b - a) x (c - a): > 0 when c is left of a -> b; 0 when collinear (within 1e-9 of
    the sizes, so rounding does not decide)."""
    cross = (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    scale = math.hypot(b[0] - a[0], b[1] - a[1]) * math.hypot(c[0] - a[0], c[1] - a[1])
    return 0.0 if abs(cross) <= 1e-9 * scale else cross


def _dot(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    return (b[0] - a[0]) * (c[0] - a[0]) + (b[1] - a[1]) * (c[1] - a[1])


def _segments_touch(
    p1: tuple[float, float], p2: tuple[float, float], q1: tuple[float, float], q2: tuple[float, float]
) -> bool:
    """Whether segments p1-p2 and q1-q2 share a point (crossing, touching or overlapping)."""
    d1, d2 = _orient(q1, q2, p1), _orient(q1, q2, p2)
    d3, d4 = _orient(p1, p2, q1), _orient(p1, p2, q2)
    if ((d1 > 0.0 > d2) or (d1 < 0.0 < d2)) and ((d3 > 0.0 > d4) or (d3 < 0.0 < d4)):
        return True

    def on(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float], d: float) -> bool:
        return d == 0.0 and min(a[0], b[0]) <= c[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= c[1] <= max(a[1], b[1])

    return on(q1, q2, p1, d1) or on(q1, q2, p2, d2) or on(p1, p2, q1, d3) or on(p1, p2, q2, d4)


class _Parser:
    """Field checks that raise MissionError for one source."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, message: str) -> Any:
        raise MissionError(self.source, where, message)

    def obj(self, value: Any, where: str) -> dict[str, Any]:
        if not isinstance(value, dict):
            self.fail(where, f"must be a JSON object, got {_kind(value)}")
        return value

    def required(self, obj: dict[str, Any], key: str, where: str) -> Any:
        if key not in obj:
            self.fail(f"{where}.{key}" if where else key, "is missing")
        return obj[key]

    def keys(self, obj: dict[str, Any], known: frozenset[str], where: str) -> None:
        """Refuse a key this parser does not read (it would otherwise be dropped unseen)."""
        unknown = sorted(set(obj) - known)
        if unknown:
            at = f"{where}.{unknown[0]}" if where else unknown[0]
            self.fail(at, f"unknown key (a QGroundControl plan has here only {', '.join(sorted(known))})")

    def version(self, obj: dict[str, Any], where: str, expected: int, required: bool) -> None:
        """Refuse a section ``version`` other than the one this parser reads."""
        at = f"{where}.version" if where else "version"
        if "version" not in obj:
            if required:
                self.fail(at, f"is missing (QGroundControl writes version {expected})")
            return
        value = obj["version"]
        if isinstance(value, bool) or value != expected:
            self.fail(at, f"{_show(value)} is not supported (only version {expected}, what QGroundControl writes)")

    def number(self, value: Any, where: str, what: str) -> float:
        if value is None:
            self.fail(where, f"{what} is missing (null)")
        if not _is_number(value):
            self.fail(where, f"{what} must be a number, got {_show(value)}")
        number = float(value)
        if not math.isfinite(number):
            self.fail(where, f"{what} must be finite, got {_show(value)}")
        return number

    def latitude(self, value: Any, where: str) -> float:
        lat = self.number(value, where, "latitude")
        if not -90.0 <= lat <= 90.0:
            self.fail(where, f"latitude {_show(value)} deg is outside [-90, 90] deg")
        if not -80.0 <= lat <= 84.0:
            self.fail(where, f"latitude {_show(value)} deg is outside the UTM range [-80, 84] deg")
        return lat

    def inside_utm(self, lat: float, where: str) -> float:
        """``lat`` if it is ``UTM_EDGE_MARGIN_M`` inside the UTM latitudes (a waypoint, the home)."""
        margin_deg = UTM_EDGE_MARGIN_M / _M_PER_DEG_LAT
        if not -80.0 + margin_deg <= lat <= 84.0 - margin_deg:
            edge = 84.0 if lat > 0.0 else -80.0
            self.fail(where, f"latitude {lat!r} deg is within {UTM_EDGE_MARGIN_M:g} m of the UTM limit {edge:g} deg: "
                      "the planned turns around it would leave the UTM range the run's frame is in")
        return lat

    def longitude(self, value: Any, where: str) -> float:
        lon = self.number(value, where, "longitude")
        if not -180.0 <= lon <= 180.0:
            self.fail(where, f"longitude {_show(value)} deg is outside [-180, 180] deg")
        return lon

    def speed(self, value: Any, where: str) -> float:
        speed = self.number(value, where, "speed")
        if not MIN_SPEED_MPS <= speed <= MAX_SPEED_MPS:
            self.fail(where, f"speed {_show(value)} m/s is outside the boat's [{MIN_SPEED_MPS:g}, {MAX_SPEED_MPS:g}] m/s")
        return speed


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _kind(value: Any) -> str:
    if value is None:
        return "null"
    return {dict: "an object", list: "a list", str: "a string", bool: "a boolean"}.get(
        type(value), "a number" if _is_number(value) else type(value).__name__
    )


def _show(value: Any) -> str:
    """A short one-line rendering of a JSON value for messages."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return clip(json.dumps(value) if isinstance(value, (str, list, dict)) else repr(value))
