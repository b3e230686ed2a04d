"""Tests for supervisor.mission: QGroundControl .plan parsing, validation and projection."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import pytest

from common.geo import UtmProjection
from supervisor.mission import (
    GeofencePolygon,
    LocalPath,
    LocalWaypoint,
    Mission,
    MissionError,
    load_plan,
    parse_plan,
)

DEFAULT_PLAN = Path(__file__).resolve().parents[1] / "configs" / "missions" / "default.plan"


# ----------------------------------------------------------------------------------------------
# helpers


def geodesic_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """WGS-84 ellipsoidal distance (Vincenty's inverse formula), the reference for the UTM check."""
    a = 6378137.0
    f = 1.0 / 298.257223563
    b = a * (1.0 - f)
    lam_l = math.radians(lon2 - lon1)
    u1 = math.atan((1.0 - f) * math.tan(math.radians(lat1)))
    u2 = math.atan((1.0 - f) * math.tan(math.radians(lat2)))
    su1, cu1, su2, cu2 = math.sin(u1), math.cos(u1), math.sin(u2), math.cos(u2)
    lam = lam_l
    for _ in range(200):
        sl, cl = math.sin(lam), math.cos(lam)
        s_sigma = math.hypot(cu2 * sl, cu1 * su2 - su1 * cu2 * cl)
        if s_sigma == 0.0:
            return 0.0
        c_sigma = su1 * su2 + cu1 * cu2 * cl
        sigma = math.atan2(s_sigma, c_sigma)
        s_alpha = cu1 * cu2 * sl / s_sigma
        c2_alpha = 1.0 - s_alpha * s_alpha
        c2sm = c_sigma - 2.0 * su1 * su2 / c2_alpha if c2_alpha != 0.0 else 0.0
        c = f / 16.0 * c2_alpha * (4.0 + f * (4.0 - 3.0 * c2_alpha))
        lam_prev = lam
        lam = lam_l + (1.0 - c) * f * s_alpha * (
            sigma + c * s_sigma * (c2sm + c * c_sigma * (-1.0 + 2.0 * c2sm * c2sm))
        )
        if abs(lam - lam_prev) < 1e-12:
            break
    u_sq = c2_alpha * (a * a - b * b) / (b * b)
    k_a = 1.0 + u_sq / 16384.0 * (4096.0 + u_sq * (-768.0 + u_sq * (320.0 - 175.0 * u_sq)))
    k_b = u_sq / 1024.0 * (256.0 + u_sq * (-128.0 + u_sq * (74.0 - 47.0 * u_sq)))
    d_sigma = k_b * s_sigma * (
        c2sm
        + k_b
        / 4.0
        * (
            c_sigma * (-1.0 + 2.0 * c2sm * c2sm)
            - k_b / 6.0 * c2sm * (-3.0 + 4.0 * s_sigma * s_sigma) * (-3.0 + 4.0 * c2sm * c2sm)
        )
    )
    return b * k_a * (sigma - d_sigma)


def bearing_psi(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Initial great-circle bearing as psi (rad, CCW from east)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dl = math.radians(lon2 - lon1)
    north = math.cos(p1) * math.sin(p2) - math.sin(p1) * math.cos(p2) * math.cos(dl)
    east = math.sin(dl) * math.cos(p2)
    return math.atan2(north, east)


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2.0 * math.pi) - math.pi)


def waypoint_item(lat: Any, lon: Any, radius: Any = 6, *, frame: int = 3) -> dict[str, Any]:
    return {
        "AMSLAltAboveTerrain": None,
        "Altitude": 0,
        "AltitudeMode": 1,
        "autoContinue": True,
        "command": 16,
        "doJumpId": 1,
        "frame": frame,
        "params": [0, radius, 0, None, lat, lon, 0],
        "type": "SimpleItem",
    }


def speed_item(speed: Any) -> dict[str, Any]:
    return {
        "autoContinue": True,
        "command": 178,
        "doJumpId": 1,
        "frame": 2,
        "params": [1, speed, -1, 0, 0, 0, 0],
        "type": "SimpleItem",
    }


def make_plan(items: list[dict[str, Any]], **mission_extra: Any) -> dict[str, Any]:
    mission: dict[str, Any] = {
        "cruiseSpeed": 2,
        "firmwareType": 3,
        "hoverSpeed": 1,
        "items": items,
        "plannedHomePosition": None,
        "vehicleType": 10,
        "version": 2,
    }
    mission.update(mission_extra)
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": mission,
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def parse(doc: dict[str, Any], **kwargs: Any) -> Mission:
    return parse_plan(json.dumps(doc), "test.plan", **kwargs)


def two_waypoints() -> list[dict[str, Any]]:
    return [waypoint_item(42.43, -82.77), waypoint_item(42.431, -82.77)]


def point_in_polygon(x: float, y: float, poly: tuple[tuple[float, float], ...]) -> bool:
    inside = False
    for (x1, y1), (x2, y2) in zip(poly, poly[1:] + poly[:1]):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def distance_to_polygon_edges(x: float, y: float, poly: tuple[tuple[float, float], ...]) -> float:
    best = math.inf
    for (x1, y1), (x2, y2) in zip(poly, poly[1:] + poly[:1]):
        dx, dy = x2 - x1, y2 - y1
        t = max(0.0, min(1.0, ((x - x1) * dx + (y - y1) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(x - (x1 + t * dx), y - (y1 + t * dy)))
    return best


# ----------------------------------------------------------------------------------------------
# the default plan


@pytest.fixture(scope="module")
def default_mission() -> Mission:
    return load_plan(DEFAULT_PLAN)


def test_default_plan_has_six_waypoints_plus_the_first_repeated(default_mission: Mission) -> None:
    wps = default_mission.waypoints
    assert len(wps) == 7
    assert len({(w.latitude_deg, w.longitude_deg) for w in wps}) == 6
    assert (wps[0].latitude_deg, wps[0].longitude_deg) == (wps[-1].latitude_deg, wps[-1].longitude_deg)


def test_default_plan_is_a_closed_route_of_700_to_900_m(default_mission: Mission) -> None:
    path = default_mission.to_local()
    first, last = path.waypoints[0], path.waypoints[-1]
    assert math.hypot(last.x - first.x, last.y - first.y) < 0.01
    # Measured: 777.6 m.
    assert 700.0 <= path.total_length_m <= 900.0
    assert path.total_length_m == pytest.approx(777.6, abs=0.5)


def test_default_plan_legs_are_at_least_80_m_and_turns_at_most_100_deg(default_mission: Mission) -> None:
    wps = default_mission.to_local().waypoints
    legs = [(b.x - a.x, b.y - a.y) for a, b in zip(wps, wps[1:])]
    assert all(math.hypot(dx, dy) >= 80.0 for dx, dy in legs)
    headings = [math.atan2(dy, dx) for dx, dy in legs]
    turns = [angle_diff(h2, h1) for h1, h2 in zip(headings, headings[1:] + headings[:1])]
    assert max(turns) <= math.radians(100.0)


def test_default_plan_is_on_lake_st_clair_in_utm_zone_17n(default_mission: Mission) -> None:
    for w in default_mission.waypoints:
        assert 42.42 < w.latitude_deg < 42.44
        assert -82.78 < w.longitude_deg < -82.76
    assert default_mission.projection() == UtmProjection(zone_number=17, northern=True)


def test_default_plan_acceptance_radius_is_6_m(default_mission: Mission) -> None:
    assert [w.acceptance_radius_m for w in default_mission.waypoints] == [6.0] * 7


def test_default_plan_do_change_speed_sets_3_mps_over_the_2_mps_cruise(default_mission: Mission) -> None:
    doc = json.loads(DEFAULT_PLAN.read_text())
    assert doc["mission"]["cruiseSpeed"] == 2
    assert [w.cruise_speed_mps for w in default_mission.waypoints] == [3.0] * 7


def test_default_plan_home_is_about_40_m_from_the_first_waypoint(default_mission: Mission) -> None:
    assert default_mission.home is not None
    proj = default_mission.projection()
    hx, hy = proj.to_xy(*default_mission.home)
    w0 = default_mission.to_local(proj).waypoints[0]
    assert 30.0 <= math.hypot(hx - w0.x, hy - w0.y) <= 50.0


def test_default_plan_geofence_holds_route_and_home_with_about_60_m_margin(default_mission: Mission) -> None:
    assert len(default_mission.geofence) == 1
    fence = default_mission.geofence[0]
    assert fence.inclusion
    proj = default_mission.projection()
    poly = fence.to_local(proj)
    for w in default_mission.to_local(proj).waypoints:
        assert point_in_polygon(w.x, w.y, poly)
        assert 55.0 <= distance_to_polygon_edges(w.x, w.y, poly) <= 80.0
    assert default_mission.home is not None
    assert point_in_polygon(*proj.to_xy(*default_mission.home), poly)


def test_default_plan_has_qgroundcontrol_boat_header() -> None:
    doc = json.loads(DEFAULT_PLAN.read_text())
    assert doc["fileType"] == "Plan" and doc["groundStation"] == "QGroundControl"
    mission = doc["mission"]
    assert (mission["version"], mission["firmwareType"], mission["vehicleType"]) == (2, 3, 10)
    assert {item["type"] for item in mission["items"]} == {"SimpleItem"}
    assert mission["items"][0]["command"] == 178


# ----------------------------------------------------------------------------------------------
# speeds and radii


def test_do_change_speed_applies_to_the_legs_after_it() -> None:
    items = [
        waypoint_item(42.430, -82.770),
        speed_item(4.0),
        waypoint_item(42.431, -82.770),
        speed_item(-1),
        waypoint_item(42.432, -82.770),
        speed_item(0),
        waypoint_item(42.433, -82.770),
        speed_item(1.5),
        waypoint_item(42.434, -82.770),
    ]
    mission = parse(make_plan(items, cruiseSpeed=2.5))
    assert [w.cruise_speed_mps for w in mission.waypoints] == [2.5, 4.0, 4.0, 4.0, 1.5]


def test_no_cruise_speed_anywhere_leaves_waypoint_speed_none() -> None:
    doc = make_plan(two_waypoints())
    del doc["mission"]["cruiseSpeed"]
    assert [w.cruise_speed_mps for w in parse(doc).waypoints] == [None, None]


def test_zero_or_null_acceptance_radius_takes_the_default() -> None:
    items = [
        waypoint_item(42.43, -82.77, 0),
        waypoint_item(42.431, -82.77, None),
        waypoint_item(42.432, -82.77, 7.5),
    ]
    assert [w.acceptance_radius_m for w in parse(make_plan(items)).waypoints] == [5.0, 5.0, 7.5]
    with_default = parse(make_plan(items), default_acceptance_radius_m=8.0)
    assert [w.acceptance_radius_m for w in with_default.waypoints] == [8.0, 8.0, 7.5]


def test_geofence_polygons_and_home_are_parsed() -> None:
    doc = make_plan(two_waypoints(), plannedHomePosition=[42.4295, -82.7705, 175])
    doc["geoFence"]["polygons"] = [
        {"inclusion": True, "polygon": [[42.42, -82.78], [42.44, -82.78], [42.44, -82.74]], "version": 1},
        {
            "inclusion": False,
            "polygon": [[42.43, -82.775], [42.431, -82.775], [42.431, -82.774]],
            "version": 1,
        },
    ]
    mission = parse(doc)
    assert mission.home == (42.4295, -82.7705)
    assert mission.geofence == (
        GeofencePolygon(((42.42, -82.78), (42.44, -82.78), (42.44, -82.74)), True),
        GeofencePolygon(((42.43, -82.775), (42.431, -82.775), (42.431, -82.774)), False),
    )
    assert mission.source == "test.plan"


def test_local_path_total_length_sums_the_legs() -> None:
    path = LocalPath(
        (LocalWaypoint(0, 0, 5, None), LocalWaypoint(30, 40, 5, None), LocalWaypoint(30, 0, 5, None))
    )
    assert path.total_length_m == pytest.approx(90.0)


# ----------------------------------------------------------------------------------------------
# projection


def _check_local_matches_geodesic(mission: Mission, tolerance: float = 0.005) -> None:
    proj = mission.projection()
    path = mission.to_local(proj)
    for (wa, wb), (la, lb) in zip(
        zip(mission.waypoints, mission.waypoints[1:]), zip(path.waypoints, path.waypoints[1:])
    ):
        true_m = geodesic_m(wa.latitude_deg, wa.longitude_deg, wb.latitude_deg, wb.longitude_deg)
        grid_m = math.hypot(lb.x - la.x, lb.y - la.y)
        assert grid_m == pytest.approx(true_m, rel=tolerance)
        true_psi = bearing_psi(wa.latitude_deg, wa.longitude_deg, wb.latitude_deg, wb.longitude_deg)
        # grid convergence stays below ~3 deg within a few degrees of the central meridian
        assert angle_diff(math.atan2(lb.y - la.y, lb.x - la.x), true_psi) < math.radians(3.0)
    for w, lw in zip(mission.waypoints, path.waypoints):
        lat, lon = proj.to_latlon(lw.x, lw.y)
        assert lat == pytest.approx(w.latitude_deg, abs=1e-7)
        assert lon == pytest.approx(w.longitude_deg, abs=1e-7)


def test_sydney_harbour_mission_projects_to_zone_56s_with_geodesic_distances() -> None:
    items = [
        waypoint_item(-33.8500, 151.2400),
        waypoint_item(-33.8450, 151.2450),  # north-east
        waypoint_item(-33.8480, 151.2520),  # east-south-east
        waypoint_item(-33.8550, 151.2460),  # south-west
    ]
    mission = parse(make_plan(items))
    assert mission.projection() == UtmProjection(zone_number=56, northern=False)
    path = mission.to_local()
    # southern-hemisphere false northing: positive northings below 10 000 km
    assert all(0.0 < w.y < 10_000_000.0 for w in path.waypoints)
    # moving north increases y, moving east increases x
    assert path.waypoints[1].y > path.waypoints[0].y and path.waypoints[1].x > path.waypoints[0].x
    assert path.waypoints[2].x > path.waypoints[1].x and path.waypoints[2].y < path.waypoints[1].y
    _check_local_matches_geodesic(mission)


def test_east_longitude_mission_north_of_the_equator_keeps_east_positive() -> None:
    items = [waypoint_item(35.30, 139.50), waypoint_item(35.30, 139.51), waypoint_item(35.31, 139.51)]
    mission = parse(make_plan(items))
    assert mission.projection() == UtmProjection(zone_number=54, northern=True)
    path = mission.to_local()
    w0, w1, w2 = path.waypoints
    assert w1.x - w0.x == pytest.approx(geodesic_m(35.30, 139.50, 35.30, 139.51), rel=0.005)
    assert abs(w1.y - w0.y) < 0.02 * abs(w1.x - w0.x)
    assert w2.y - w1.y == pytest.approx(geodesic_m(35.30, 139.51, 35.31, 139.51), rel=0.005)
    _check_local_matches_geodesic(mission)


def test_route_across_the_utm_zone_boundary_stays_continuous_in_the_first_zone() -> None:
    # -84 deg longitude separates zones 16 and 17; the route goes west to east across it.
    lons = [-84.012, -84.006, -84.0005, -83.9995, -83.994, -83.988]
    items = [waypoint_item(42.40, lon) for lon in lons]
    mission = parse(make_plan(items))
    proj = mission.projection()
    assert proj.zone_number == 16
    path = mission.to_local(proj)
    xs = [w.x for w in path.waypoints]
    assert all(b > a for a, b in zip(xs, xs[1:]))
    geo_legs = zip(mission.waypoints, mission.waypoints[1:])
    local_legs = zip(path.waypoints, path.waypoints[1:])
    for (wa, wb), (la, lb) in zip(geo_legs, local_legs):
        true_m = geodesic_m(wa.latitude_deg, wa.longitude_deg, wb.latitude_deg, wb.longitude_deg)
        assert math.hypot(lb.x - la.x, lb.y - la.y) == pytest.approx(true_m, rel=0.005)
    # the short leg across the boundary is ~82 m, not a zone-sized jump
    assert xs[3] - xs[2] == pytest.approx(geodesic_m(42.40, -84.0005, 42.40, -83.9995), rel=0.005)
    _check_local_matches_geodesic(mission)


# ----------------------------------------------------------------------------------------------
# bad input


def test_mission_error_is_one_line_path_where_message() -> None:
    err = MissionError("a.plan", "mission.items[3].params[4]", "latitude 95 deg\nis bad")
    assert str(err) == "a.plan: mission.items[3].params[4]: latitude 95 deg is bad"
    assert (err.path, err.where) == ("a.plan", "mission.items[3].params[4]")
    assert isinstance(err, ValueError)


def test_missing_file_raises_mission_error_naming_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.plan"
    with pytest.raises(MissionError) as info:
        load_plan(missing)
    assert str(info.value) == f"{missing}: file: file not found"


def test_directory_instead_of_file_raises_mission_error(tmp_path: Path) -> None:
    with pytest.raises(MissionError, match="file: "):
        load_plan(tmp_path)


def test_bad_json_reports_line_and_column(tmp_path: Path) -> None:
    plan = tmp_path / "broken.plan"
    plan.write_text('{\n  "fileType": "Plan",\n  "mission": {,}\n}\n')
    with pytest.raises(MissionError) as info:
        load_plan(plan)
    assert info.value.where == "line 3 column 15"
    assert str(info.value).startswith(f"{plan}: line 3 column 15: not valid JSON")
    assert "\n" not in str(info.value)


def test_wrong_file_type_is_rejected() -> None:
    doc = make_plan(two_waypoints())
    doc["fileType"] = "GeoFence"
    with pytest.raises(MissionError, match=r"test\.plan: fileType: must be \"Plan\""):
        parse(doc)


def test_top_level_not_an_object_is_rejected() -> None:
    with pytest.raises(MissionError, match=r"\(top level\): must be a JSON object, got a list"):
        parse_plan("[1, 2]", "test.plan")


def test_latitude_95_names_the_field_and_the_range() -> None:
    items = two_waypoints()
    items.insert(1, speed_item(3.0))
    items.append(waypoint_item(95, -82.77))
    with pytest.raises(MissionError) as info:
        parse(make_plan(items))
    assert info.value.where == "mission.items[3].params[4]"
    assert str(info.value) == (
        "test.plan: mission.items[3].params[4]: latitude 95 deg is outside [-90, 90] deg"
    )


def test_latitude_85_is_outside_the_utm_range() -> None:
    items = [waypoint_item(85.0, 10.0), waypoint_item(84.0, 10.0)]
    with pytest.raises(MissionError, match=r"params\[4\]: latitude 85\.0 deg is outside the UTM range"):
        parse(make_plan(items))


def test_longitude_181_is_rejected() -> None:
    items = [waypoint_item(42.43, -82.77), waypoint_item(42.43, 181)]
    with pytest.raises(MissionError, match=r"items\[1\]\.params\[5\]: longitude 181 deg is outside"):
        parse(make_plan(items))


def test_nan_latitude_is_rejected() -> None:
    items = [waypoint_item(float("nan"), -82.77), waypoint_item(42.43, -82.77)]
    text = json.dumps(make_plan(items))  # json writes NaN, which Python's json reads back
    with pytest.raises(MissionError, match=r"items\[0\]\.params\[4\]: latitude must be finite"):
        parse_plan(text, "test.plan")


def test_null_latitude_is_reported_missing() -> None:
    items = [waypoint_item(None, -82.77), waypoint_item(42.43, -82.77)]
    with pytest.raises(MissionError, match=r"items\[0\]\.params\[4\]: latitude is missing"):
        parse(make_plan(items))


def test_non_numeric_longitude_is_rejected() -> None:
    items = [waypoint_item(42.43, "-82.77"), waypoint_item(42.43, -82.77)]
    with pytest.raises(MissionError, match=r"items\[0\]\.params\[5\]: must be a number or null, got \"-82"):
        parse(make_plan(items))


def test_missing_params_names_the_item() -> None:
    items = two_waypoints()
    del items[1]["params"]
    with pytest.raises(MissionError) as info:
        parse(make_plan(items))
    assert str(info.value) == "test.plan: mission.items[1].params: is missing"


def test_short_params_list_is_rejected() -> None:
    items = two_waypoints()
    items[0]["params"] = [0, 6, 0, None, 42.43]
    with pytest.raises(MissionError, match=r"items\[0\]\.params: must be a list of 7 .* got 5 entries"):
        parse(make_plan(items))


def test_unknown_command_is_rejected_with_its_number_and_name() -> None:
    items = two_waypoints()
    items.insert(1, {**speed_item(0), "command": 22})
    with pytest.raises(MissionError) as info:
        parse(make_plan(items))
    assert info.value.where == "mission.items[1].command"
    assert "22 (NAV_TAKEOFF) is not supported" in str(info.value)


def test_complex_item_is_rejected() -> None:
    items: list[dict[str, Any]] = two_waypoints()
    items.append({"type": "ComplexItem", "complexItemType": "survey", "version": 5})
    with pytest.raises(MissionError) as info:
        parse(make_plan(items))
    assert info.value.where == "mission.items[2].type"
    assert 'ComplexItem ("survey") is not supported' in str(info.value)


def test_one_waypoint_is_not_a_mission() -> None:
    with pytest.raises(MissionError) as info:
        parse(make_plan([speed_item(3.0), waypoint_item(42.43, -82.77)]))
    assert str(info.value) == (
        "test.plan: mission.items: a mission needs at least 2 waypoints (NAV_WAYPOINT), found 1"
    )


def test_negative_acceptance_radius_is_rejected() -> None:
    items = [waypoint_item(42.43, -82.77, -3), waypoint_item(42.431, -82.77)]
    with pytest.raises(MissionError, match=r"items\[0\]\.params\[1\]: acceptance radius -3 m"):
        parse(make_plan(items))


@pytest.mark.parametrize("radius", [100.5, 9223372036854775808, 1e300])
def test_an_acceptance_radius_beyond_the_bound_is_rejected(radius: float) -> None:
    """9.2e18 m counted the waypoint reached from anywhere; the bound is Rover's WP_RADIUS range."""
    items = [waypoint_item(42.43, -82.77), waypoint_item(42.431, -82.77, radius)]
    with pytest.raises(MissionError) as info:
        parse(make_plan(items))
    assert str(info.value) == (f"test.plan: mission.items[1].params[1]: acceptance radius {radius!r} m is outside "
                               "[0, 100] m (0: default)")


def test_an_acceptance_radius_at_the_bound_is_accepted() -> None:
    from supervisor.mission import MAX_ACCEPTANCE_RADIUS_M

    items = [waypoint_item(42.43, -82.77), waypoint_item(42.431, -82.77, MAX_ACCEPTANCE_RADIUS_M)]
    assert parse(make_plan(items)).waypoints[1].acceptance_radius_m == MAX_ACCEPTANCE_RADIUS_M


@pytest.mark.parametrize("speed", [12.0, -2.0, 10.5])
def test_do_change_speed_outside_0_to_10_mps_is_rejected(speed: float) -> None:
    items = [waypoint_item(42.43, -82.77), speed_item(speed), waypoint_item(42.431, -82.77)]
    with pytest.raises(MissionError, match=r"items\[1\]\.params\[1\]: speed .* m/s is outside the boat's \[1, 6\] m/s"):
        parse(make_plan(items))


def test_cruise_speed_outside_range_is_rejected() -> None:
    with pytest.raises(MissionError, match=r"mission\.cruiseSpeed: speed 15 m/s is outside"):
        parse(make_plan(two_waypoints(), cruiseSpeed=15))


def test_local_frame_waypoint_is_rejected() -> None:
    items = [waypoint_item(42.43, -82.77, frame=1), waypoint_item(42.431, -82.77)]
    with pytest.raises(MissionError, match=r"items\[0\]\.frame: 1 is not a global"):
        parse(make_plan(items))


def test_auto_continue_false_is_rejected() -> None:
    items = two_waypoints()
    items[0]["autoContinue"] = False
    with pytest.raises(MissionError, match=r"items\[0\]\.autoContinue"):
        parse(make_plan(items))


def test_missing_mission_section_is_rejected() -> None:
    doc = make_plan(two_waypoints())
    del doc["mission"]
    with pytest.raises(MissionError, match=r"test\.plan: mission: is missing"):
        parse(doc)


def test_geofence_with_two_vertices_is_rejected() -> None:
    doc = make_plan(two_waypoints())
    doc["geoFence"]["polygons"] = [{"inclusion": True, "polygon": [[42.42, -82.78], [42.44, -82.78]]}]
    with pytest.raises(MissionError, match=r"geoFence\.polygons\[0\]\.polygon: .* got 2 vertices"):
        parse(doc)


def test_geofence_vertex_latitude_out_of_range_is_rejected() -> None:
    doc = make_plan(two_waypoints())
    doc["geoFence"]["polygons"] = [
        {"inclusion": True, "polygon": [[42.42, -82.78], [142.44, -82.78], [42.44, -82.76]]}
    ]
    with pytest.raises(MissionError, match=r"geoFence\.polygons\[0\]\.polygon\[1\]\[0\]: latitude 142\.44"):
        parse(doc)


def test_geofence_circles_are_rejected_not_dropped() -> None:
    doc = make_plan(two_waypoints())
    doc["geoFence"]["circles"] = [{"circle": {"center": [42.43, -82.77], "radius": 100}, "inclusion": True}]
    with pytest.raises(MissionError, match=r"geoFence\.circles: geofence circles are not supported"):
        parse(doc)


def test_bad_home_position_is_rejected() -> None:
    with pytest.raises(MissionError, match=r"mission\.plannedHomePosition\[0\]: latitude -91"):
        parse(make_plan(two_waypoints(), plannedHomePosition=[-91, -82.77, 0]))


def test_every_error_in_a_corrupted_default_plan_is_one_line() -> None:
    doc = json.loads(DEFAULT_PLAN.read_text())
    for i, item in enumerate(doc["mission"]["items"]):
        for k in range(7):
            bad = copy.deepcopy(doc)
            bad["mission"]["items"][i]["params"][k] = {"nested": [1, 2, 3]}
            with pytest.raises(MissionError) as info:
                parse_plan(json.dumps(bad), "default.plan")
            assert info.value.where == f"mission.items[{i}].params[{k}]"
            assert "\n" not in str(info.value)


# ----------------------------------------------------------------------------------------------
# A fence or a section the parser does not read is refused, never dropped


def fenced(polygons: list[dict[str, Any]], **mission_extra: Any) -> dict[str, Any]:
    doc = make_plan(two_waypoints(), **mission_extra)
    doc["geoFence"]["polygons"] = polygons
    return doc


AROUND_ROUTE = [[42.429, -82.771], [42.432, -82.771], [42.432, -82.769], [42.429, -82.769]]


def test_qgc_version_2_fence_around_the_route_loads() -> None:
    mission = parse(fenced([{"inclusion": True, "polygon": AROUND_ROUTE, "version": 1}],
                           plannedHomePosition=[42.4301, -82.7701, 0]))
    assert mission.geofence == (GeofencePolygon(tuple((a, b) for a, b in AROUND_ROUTE), True),)


def test_qgc_version_1_fence_is_refused_not_dropped() -> None:
    doc = make_plan(two_waypoints())
    doc["geoFence"] = {"polygon": AROUND_ROUTE, "version": 1}
    with pytest.raises(MissionError, match=r"geoFence\.version: 1 \(QGroundControl's older fence format\)"):
        parse(doc)


@pytest.mark.parametrize("fence, where", [
    ({"polygon": [], "version": 2}, r"geoFence\.polygon: unknown key"),
    ({"polygons": [], "version": 99}, r"geoFence\.version: 99 is not supported"),
    ({"polygons": []}, r"geoFence\.version: is missing"),
    ({"polygons": [], "circles": [], "version": 2, "breachReturn": [42.43, -82.77, 0]}, r"geoFence\.breachReturn"),
    ({"polygons": [{"inclusion": True, "polygon": AROUND_ROUTE, "version": 1, "inclusive": True}], "version": 2},
     r"geoFence\.polygons\[0\]\.inclusive: unknown key"),
    ({"polygons": [{"inclusion": True, "polygon": AROUND_ROUTE, "version": 3}], "version": 2},
     r"geoFence\.polygons\[0\]\.version: 3 is not supported"),
])
def test_geofence_the_parser_does_not_read_is_refused(fence: dict[str, Any], where: str) -> None:
    doc = make_plan(two_waypoints())
    doc["geoFence"] = fence
    with pytest.raises(MissionError, match=where) as err:
        parse(doc)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("polygon, message", [
    ([[42.4293938, -82.7713515]] * 4, r"encloses no area"),
    ([[42.42, -82.78], [42.44, -82.76], [42.42, -82.78]], r"encloses no area"),
    ([[42.428, -82.772], [42.432, -82.768], [42.428, -82.768], [42.432, -82.772]], r"crosses itself"),
])
def test_fence_no_route_could_keep_to_is_refused(polygon: list[list[float]], message: str) -> None:
    with pytest.raises(MissionError, match=r"geoFence\.polygons\[0\]\.polygon: " + message):
        parse(fenced([{"inclusion": True, "polygon": polygon, "version": 1}]))


def test_a_waypoint_on_the_wrong_side_of_a_fence_is_refused_naming_its_item() -> None:
    far = [[42.40, -82.80], [42.401, -82.80], [42.40, -82.799]]  # around none of the waypoints
    with pytest.raises(MissionError, match=r"mission\.items\[\d+\]: the waypoint \(.*\) is outside inclusion fence "
                                           r"1 of 1: the boat would breach it"):
        parse(fenced([{"inclusion": True, "polygon": far, "version": 1}]))
    doc = fenced([{"inclusion": True, "polygon": AROUND_ROUTE, "version": 1}])
    first = next(i for i, it in enumerate(doc["mission"]["items"]) if it["command"] == 16)
    doc["mission"]["items"][first]["params"][4] = 42.50  # 8 km north, out of the fence around the route
    with pytest.raises(MissionError, match=rf"mission\.items\[{first}\]: the waypoint \(42\.500000, .*\) is outside"):
        parse(doc)


def test_home_on_the_wrong_side_of_a_fence_is_refused() -> None:
    inside = [42.4301, -82.7701, 0]
    outside = [42.428, -82.7701, 0]
    with pytest.raises(MissionError, match=r"planned home .* is outside this inclusion fence"):
        parse(fenced([{"inclusion": True, "polygon": AROUND_ROUTE, "version": 1}], plannedHomePosition=outside))
    small = [[42.4300, -82.7702], [42.4302, -82.7702], [42.4302, -82.7700], [42.4300, -82.7700]]
    with pytest.raises(MissionError, match=r"planned home .* is inside this exclusion fence"):
        parse(fenced([{"inclusion": False, "polygon": small, "version": 1}], plannedHomePosition=inside))


def test_closing_vertex_repeated_is_a_simple_polygon() -> None:
    closed = AROUND_ROUTE + [AROUND_ROUTE[0]]
    assert parse(fenced([{"inclusion": True, "polygon": closed, "version": 1}])).geofence


@pytest.mark.parametrize("edit, where", [
    (lambda d: d.update(extra=1), r"test\.plan: extra: unknown key"),
    (lambda d: d["mission"].update(cruisespeed=2), r"mission\.cruisespeed: unknown key"),
    (lambda d: d.update(version=99), r"test\.plan: version: 99 is not supported"),
    (lambda d: d.update(version="x"), r"test\.plan: version: \"x\" is not supported"),
    (lambda d: d["mission"].update(version=7), r"mission\.version: 7 is not supported"),
    (lambda d: d.update(rallyPoints="junk"), r"rallyPoints: must be a JSON object"),
    (lambda d: d["rallyPoints"].update(points=[[1000, 0, 0]]), r"rallyPoints\.points: rally points are not supported"),
    (lambda d: d["rallyPoints"].update(version=1), r"rallyPoints\.version: 1 is not supported"),
])
def test_plan_sections_the_parser_does_not_read_are_refused(edit: Any, where: str) -> None:
    doc = make_plan(two_waypoints())
    edit(doc)
    with pytest.raises(MissionError, match=where):
        parse(doc)


def test_a_plan_file_that_is_not_a_regular_small_file_is_refused_unread(tmp_path: Path) -> None:
    from supervisor.mission import MAX_PLAN_BYTES, load_plan

    with pytest.raises(MissionError, match=r"/dev/zero: file: is a device, not a regular file"):
        load_plan("/dev/zero")
    huge = tmp_path / "huge.plan"
    with open(huge, "wb") as f:
        f.truncate(MAX_PLAN_BYTES + 1)  # sparse: nothing is written
    with pytest.raises(MissionError, match=r"huge\.plan: file: larger than 64 MiB"):
        load_plan(huge)
    with pytest.raises(MissionError, match=r"file: is a directory"):
        load_plan(tmp_path)


def test_a_plan_path_that_is_a_pipe_or_a_loop_is_refused_at_once(tmp_path: Path) -> None:
    """A FIFO is opened without blocking (it waited for a writer forever)."""
    import os

    from supervisor.mission import load_plan

    fifo, loop = tmp_path / "fifo.plan", tmp_path / "loop.plan"
    os.mkfifo(fifo)
    loop.symlink_to(loop.name)
    for path, reason in ((fifo, "is a named pipe (FIFO), not a regular file"),
                         (loop, "a symlink loop (too many levels of symbolic links)")):
        with pytest.raises(MissionError) as info:
            load_plan(path)
        assert str(info.value) == f"{path}: file: {reason}"


@pytest.mark.parametrize("lat", [84.0, 83.995, -80.0, -79.995])
def test_a_waypoint_on_the_utm_limit_is_refused(lat: float) -> None:
    items = [waypoint_item(lat, 10.0), waypoint_item(lat - 0.001 if lat > 0 else lat + 0.001, 10.0)]
    with pytest.raises(MissionError, match=r"items\[0\]\.params\[4\]: latitude .* is within 1000 m of the UTM limit"):
        parse(make_plan(items))
    inside = 83.98 if lat > 0 else -79.98
    assert parse(make_plan([waypoint_item(inside, 10.0), waypoint_item(inside, 10.001)])).waypoints


@pytest.mark.parametrize("edit, where", [
    (lambda d: d["mission"].update(cruiseSpeed=0.1), r"mission\.cruiseSpeed: speed 0\.1 m/s is outside the boat's \[1, 6\]"),
    (lambda d: d["mission"].update(cruiseSpeed=10), r"mission\.cruiseSpeed: speed 10 m/s is outside the boat's \[1, 6\]"),
    (lambda d: d["mission"]["items"].insert(1, speed_item(0.05)), r"items\[1\]\.params\[1\]: speed 0\.05 m/s"),
])
def test_a_speed_the_boat_cannot_fly_is_refused(edit: Any, where: str) -> None:
    doc = make_plan(two_waypoints())
    edit(doc)
    with pytest.raises(MissionError, match=where):
        parse(doc)


def test_the_frame_message_lists_the_frames_accepted() -> None:
    items = [waypoint_item(42.43, -82.77, frame=2), waypoint_item(42.431, -82.77)]
    with pytest.raises(MissionError, match=r"frame: 2 is not a global .* use one of 0, 3, 5, 6, 10, 11$"):
        parse(make_plan(items))


@pytest.mark.parametrize("home, message", [
    ([0, 0, 0], r"is in UTM zone 31N, waypoint 0 in 17N"),
    ([42.9, -82.77, 0], r"is 52 km from waypoint 0, more than 50 km"),
])
def test_a_home_far_from_the_route_is_refused(home: list[float], message: str) -> None:
    with pytest.raises(MissionError, match=r"mission\.plannedHomePosition: " + message):
        parse(make_plan(two_waypoints(), plannedHomePosition=home))
    assert parse(make_plan(two_waypoints(), plannedHomePosition=[42.5, -82.77, 0])).home == (42.5, -82.77)


def test_a_qgc_wpl_text_mission_is_named_not_called_bad_json() -> None:
    text = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t42.43\t-82.77\t0\t1\n"
    with pytest.raises(MissionError, match=r"w\.waypoints: file: QGC WPL 110 text missions are not supported: save it as a \.plan"):
        parse_plan(text, "w.waypoints")


def test_a_fence_of_a_thousand_vertices_is_checked_for_crossings_in_milliseconds_not_seconds() -> None:
    # A MAVLink upload parses the plan at rest inside the loop: the crossing check is a sweep over
    # x, not every pair of edges.  Counted in edge pairs compared, not timed.
    import math as _math

    from supervisor import mission as _mission

    n = 1000
    circle = tuple((100 * _math.cos(2 * _math.pi * k / n), 100 * _math.sin(2 * _math.pi * k / n)) for k in range(n))
    compared = 0
    touch = _mission._segments_touch

    def counting(*args):  # type: ignore[no-untyped-def]
        nonlocal compared
        compared += 1
        return touch(*args)

    _mission._segments_touch = counting
    try:
        assert _mission._self_crossing(circle) is None
        bow = ((0.0, 0.0), (10.0, 10.0), (10.0, 0.0), (0.0, 10.0))
        assert _mission._self_crossing(bow) is not None
    finally:
        _mission._segments_touch = touch
    assert 0 < compared < n * (n - 1) // 2 // 20, compared  # (the bow: at least one pair compared)


def test_the_fastest_mission_speed_is_one_the_simulated_hull_reaches() -> None:
    from hil.sim.hull import HullParams
    from supervisor.mission import MAX_SPEED_MPS, MIN_SPEED_MPS

    assert MIN_SPEED_MPS < MAX_SPEED_MPS <= HullParams().top_speed_mps
