"""The MAVLink mission protocol's items, as the boat's missions and back.

A mission a ground station uploads (MISSION_COUNT, then MISSION_ITEM_INT per MISSION_REQUEST_INT) is
turned into the text of a QGroundControl ``.plan`` and loaded as the cockpit's ``l`` key loads a file
(the ``mission`` event): the same parser checks it and the field log records the same text, so a
route uploaded over MAVLink is exactly the route of the same ``.plan`` file.

Items as ArduPilot numbers them: item 0 of the mission is home (a ground station sends and expects
it; the boat's home is the plan's ``plannedHomePosition`` or, without one, the first waypoint), then
NAV_WAYPOINT (16: acceptance radius in param 2, latitude and longitude in x and y) and
DO_CHANGE_SPEED (178: param 2 the speed).  The geofence is the FENCE mission type: polygon vertices
(5001 inclusion, 5002 exclusion; param 1 the polygon's vertex count).  Fence circles and rally
points are refused (the ``.plan`` parser refuses circles too).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from supervisor.mission import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_WAYPOINT, GeofencePolygon, Mission

MISSION, FENCE, RALLY = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                         mavlink.MAV_MISSION_TYPE_RALLY)
FENCE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLES = (mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})
MAX_ITEMS = 2000


@dataclass(frozen=True, slots=True)
class Item:
    """One mission item, in MISSION_ITEM_INT's terms (x, y in degrees here, not 1e7 units)."""

    seq: int
    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float = 0.0


class ItemError(ValueError):
    """An item the boat cannot take: its MISSION_ACK result and the one-line reason."""

    def __init__(self, result: int, reason: str) -> None:
        self.result = result
        super().__init__(reason)


def check_item(item: Item, mission_type: int) -> None:
    """Refuse (``ItemError``) what the boat cannot do, with the MISSION_ACK code a ground station shows."""
    where = f"item {item.seq}"
    if mission_type == MISSION:
        if item.seq == 0:
            return  # home: ArduPilot's item 0, not a waypoint
        if item.command not in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_DO_CHANGE_SPEED):
            raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED,
                            f"{where}: command {item.command} not supported (16 NAV_WAYPOINT, 178 DO_CHANGE_SPEED)")
    elif mission_type == FENCE:
        if item.command in FENCE_CIRCLES:
            raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED, f"{where}: fence circles are not supported (polygons are)")
        if item.command not in (FENCE_INCLUSION, FENCE_EXCLUSION):
            raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED, f"{where}: command {item.command} is not a fence vertex")
    else:
        raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED, f"mission type {mission_type} is not supported")
    if item.command == MAV_CMD_DO_CHANGE_SPEED:
        return
    if item.frame not in GLOBAL_FRAMES:
        raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"{where}: frame {item.frame} is not a global frame")
    if not (math.isfinite(item.lat) and -90.0 <= item.lat <= 90.0):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"{where}: latitude {item.lat} out of range")
    if not (math.isfinite(item.lon) and -180.0 <= item.lon <= 180.0):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"{where}: longitude {item.lon} out of range")
    if item.command == MAV_CMD_NAV_WAYPOINT and not (math.isfinite(item.params[1]) and item.params[1] >= 0.0):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM2, f"{where}: acceptance radius {item.params[1]} m")


def _simple(command: int, frame: int, params: list[float | None]) -> dict:
    return {"type": "SimpleItem", "command": command, "frame": frame, "autoContinue": True, "params": params}


def plan_text(route: list[Item], fence: list[Item], home: tuple[float, float] | None) -> str:
    """The ``.plan`` text of a route (items after home) and a fence (vertex items)."""
    items = []
    for it in route:
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            items.append(_simple(it.command, 2, [it.params[0], it.params[1], it.params[2], it.params[3], 0, 0, 0]))
        else:
            items.append(_simple(it.command, it.frame, [it.params[0], it.params[1], it.params[2], it.params[3],
                                                        it.lat, it.lon, it.alt]))
    mission: dict = {"version": 2, "items": items}
    if home is not None:
        mission["plannedHomePosition"] = [home[0], home[1], 0]
    polygons = []
    k = 0
    while k < len(fence):
        n = max(1, int(fence[k].params[0]))
        vertices = fence[k:k + n]
        polygons.append({"polygon": [[v.lat, v.lon] for v in vertices],
                         "inclusion": fence[k].command == FENCE_INCLUSION, "version": 1})
        k += n
    doc = {"fileType": "Plan", "version": 1, "groundStation": "hil (MAVLink upload)", "mission": mission,
           "geoFence": {"version": 2, "polygons": polygons, "circles": []},
           "rallyPoints": {"version": 2, "points": []}}
    return json.dumps(doc, indent=1)


_PLAN_PARAM = {4: "x (latitude)", 5: "y (longitude)", 6: "z"}
_ITEM_PATH = re.compile(r"mission\.items\[(\d+)\](?:\.params\[(\d+)\])?(.*)")
_POLYGON_PATH = re.compile(r"geoFence\.polygons\[(\d+)\](?:\.polygon(?:\[(\d+)\])?)?(.*)")


def mavlink_where(where: str, route: list[Item], fence: list[Item]) -> str:
    """A ``.plan`` path of the parser's refusal (``mission.items[0].params[1]``,
    ``geoFence.polygons[0].polygon[2]``, ``mission.plannedHomePosition``) as the MAVLink items the
    client sent (``item 2 param 2``, ``fence item 2``, ``item 0 (home)``): ``route`` and ``fence`` are
    the items the ``.plan`` was made of (``plan_text``), each with its client's seq."""
    m = _ITEM_PATH.fullmatch(where)
    if m is not None:
        k = int(m.group(1))
        if k >= len(route):
            return where
        out = f"item {route[k].seq}"
        if m.group(2) is not None:
            j = int(m.group(2))
            out += f" param {j + 1}" if j < 4 else f" {_PLAN_PARAM.get(j, f'params[{j}]')}"
        return out + m.group(3)
    m = _POLYGON_PATH.fullmatch(where)
    if m is not None:
        j, start, k = int(m.group(1)), 0, 0
        while start < len(fence) and k < j:  # the polygons as plan_text cut them
            start += max(1, int(fence[start].params[0]))
            k += 1
        if start >= len(fence):
            return where
        n = max(1, int(fence[start].params[0]))
        last = min(start + n, len(fence)) - 1
        if m.group(2) is not None and start + int(m.group(2)) <= last:
            rest = {"[0]": " x (latitude)", "[1]": " y (longitude)"}.get(m.group(3), m.group(3))
            return f"fence item {fence[start + int(m.group(2))].seq}{rest}"
        return f"fence items {fence[start].seq}..{fence[last].seq}{m.group(3)}"
    if where == "mission.plannedHomePosition":
        return "item 0 (home)"
    if where == "mission.items":
        return "the route (items 1 onwards; item 0 is home)"
    return where


def mavlink_refusal(where: str, message: str, route: list[Item], fence: list[Item]) -> str:
    """The parser's refusal of an upload's ``.plan`` said in the client's MAVLink item numbers."""
    message = message.replace("(mission.plannedHomePosition)", "(item 0)")
    return f"{mavlink_where(where, route, fence)}: {message}"


def fence_polygons_ok(fence: list[Item]) -> str | None:
    """Why a fence's vertex items do not make whole polygons (each polygon's count in param 1), or None."""
    k = 0
    while k < len(fence):
        n = fence[k].params[0]
        if n != int(n) or n < 3 or k + int(n) > len(fence):
            return f"item {k}: a polygon needs its vertex count (>= 3) in param 1, got {n}"
        if any(v.command != fence[k].command or v.params[0] != n for v in fence[k:k + int(n)]):
            return f"items {k}..{k + int(n) - 1}: one polygon's vertices must agree on type and count"
        k += int(n)
    return None


def mission_items(mission: Mission | None, home: tuple[float, float] | None = None) -> list[Item]:
    """The items a ground station downloads: home, then the waypoints with a DO_CHANGE_SPEED
    wherever the speed in force changes."""
    wps = mission.waypoints if mission is not None else ()
    if home is None and mission is not None:
        home = mission.home
    if home is None and wps:
        home = (wps[0].latitude_deg, wps[0].longitude_deg)
    out = [Item(0, MAV_CMD_NAV_WAYPOINT, 0, (0.0, 0.0, 0.0, 0.0), home[0] if home else 0.0, home[1] if home else 0.0)]
    speed = None
    for wp in wps:
        if wp.cruise_speed_mps is not None and wp.cruise_speed_mps != speed:
            out.append(Item(len(out), MAV_CMD_DO_CHANGE_SPEED, 2, (1.0, wp.cruise_speed_mps, -1.0, 0.0), 0.0, 0.0))
        speed = wp.cruise_speed_mps
        out.append(Item(len(out), MAV_CMD_NAV_WAYPOINT, 3, (0.0, wp.acceptance_radius_m, 0.0, 0.0),
                        wp.latitude_deg, wp.longitude_deg))
    return out


def fence_items(polygons: tuple[GeofencePolygon, ...]) -> list[Item]:
    out: list[Item] = []
    for poly in polygons:
        cmd = FENCE_INCLUSION if poly.inclusion else FENCE_EXCLUSION
        for lat, lon in poly.vertices:
            out.append(Item(len(out), cmd, 0, (float(len(poly.vertices)), 0.0, 0.0, 0.0), lat, lon))
    return out


def waypoint_index(items: list[Item], seq: int) -> int | None:
    """The route's waypoint index of mission item ``seq`` (a DO_CHANGE_SPEED: the next waypoint's)."""
    k = -1
    for it in items[1:]:
        if it.command == MAV_CMD_NAV_WAYPOINT:
            k += 1
        if it.seq >= seq and it.command == MAV_CMD_NAV_WAYPOINT:
            return k
    return None


def item_seq(items: list[Item], index: int) -> int:
    """The mission item of the route's waypoint ``index``."""
    k = -1
    for it in items[1:]:
        if it.command == MAV_CMD_NAV_WAYPOINT:
            k += 1
            if k == index:
                return it.seq
    return 0
