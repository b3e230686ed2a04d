"""The path planner on hand-worked geometry, and the guidance that follows its path.

R = 1.2 * 10 m = 12 m throughout (TurnLimits' defaults: the heading reference's 10 m at
V_maneu = 1.5 m/s, whose rate 1.5 / 10 rad/s is below the 15 deg/s limit, times the margin).
"""

from __future__ import annotations

import math

import pytest

from supervisor.guidance import LosParams, path_los_step, start_path_guidance
from supervisor.mission import LocalWaypoint
from supervisor.path_planner import PathElement, PlannedPath, TurnLimits, distance_to, plan_path, project

R = 12.0
LIMITS = TurnLimits()


def wp(x: float, y: float, r: float = 5.0) -> LocalWaypoint:
    return LocalWaypoint(x, y, r, None)


def heading_at(el: PathElement, s: float) -> float:
    if el.kind == "line":
        return el.heading
    a = el.a_mid + el.turn * (s / el.radius - 0.5 * el.sweep)
    return a + el.turn * 0.5 * math.pi


def wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


def assert_smooth(plan: PlannedPath) -> None:
    """Consecutive elements meet, with the same heading (G1 continuity)."""
    assert plan.elements[0].point_at(0.0) == pytest.approx(plan.start, abs=1e-9)
    for a, b in zip(plan.elements, plan.elements[1:]):
        assert a.end() == pytest.approx(b.point_at(0.0), abs=1e-6)
        assert wrap(heading_at(a, a.length) - heading_at(b, 0.0)) == pytest.approx(0.0, abs=1e-6)


def min_distance(plan: PlannedPath, x: float, y: float) -> float:
    return min(distance_to(el, x, y) for el in plan.elements)


def marks(plan: PlannedPath) -> list[int]:
    return [k for el in plan.elements for _, k in el.marks]


def test_radius_from_the_heading_reference_limits() -> None:
    assert LIMITS.radius(1.5) == pytest.approx(R)
    # At 3 m/s the 15 deg/s rate limit is the tighter: 3 / 0.2618 = 11.46 m, times 1.2.
    assert LIMITS.radius(3.0) == pytest.approx(1.2 * 3.0 / math.radians(15.0))


def test_90_deg_turn_is_a_fillet_with_its_wheel_over_point_R_before_the_waypoint() -> None:
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100, 100)], LIMITS)
    kinds = [el.kind for el in plan.elements]
    assert kinds == ["line", "arc", "line"]
    (turn,) = plan.turns
    assert turn.kind == "fillet" and turn.waypoints == (1,)
    # d = R tan(45 deg) = R: the wheel-over point 12 m before the waypoint, the arc ends 12 m after it.
    assert turn.wheel_over == pytest.approx((88.0, 0.0))
    line0, arc, line1 = plan.elements
    assert line0.length == pytest.approx(88.0)
    assert arc.length == pytest.approx(R * math.pi / 2)
    assert (arc.cx, arc.cy, arc.radius, arc.turn) == pytest.approx((88.0, 12.0, R, 1))
    assert arc.end() == pytest.approx((100.0, 12.0))
    # The arc passes R (sqrt 2 - 1) = 4.97 m from the waypoint: inside its 5 m circle.
    assert turn.closest_m[0] == pytest.approx(R * (math.sqrt(2.0) - 1.0))
    assert min_distance(plan, 100.0, 0.0) == pytest.approx(4.9706, abs=1e-3)
    assert arc.marks == ((pytest.approx(R * math.pi / 4), 1),)
    assert arc.v_turn == pytest.approx(1.5)
    assert_smooth(plan)


def test_90_deg_turn_with_a_small_circle_becomes_a_keyhole() -> None:
    """The fillet would pass 4.97 m from the waypoint, outside a 3 m circle."""
    plan = plan_path([wp(0, 0), wp(100, 0, 3.0), wp(100, 100)], LIMITS)
    assert plan.turns[0].kind == "keyhole"
    assert min_distance(plan, 100.0, 0.0) == pytest.approx(0.0, abs=1e-9)


WIDE = TurnLimits(radius_margin=2.0, min_radius_margin=1.2)  # 20 m turns at V_maneu, down to 12 m


def test_a_wide_fillet_outside_the_circle_shrinks_to_pass_through_it() -> None:
    """At margin 2 the 90 deg fillet (R = 20 m) would pass 8.28 m from the waypoint, outside its 5 m
    circle: it shrinks to R = 5 / (sqrt 2 - 1) = 12.07 m, which passes at 5 m, instead of a keyhole."""
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100, 100)], WIDE)
    (turn,) = plan.turns
    r_fit = 5.0 / (math.sqrt(2.0) - 1.0)
    assert turn.kind == "fillet" and turn.radius_m == pytest.approx(r_fit)
    assert turn.closest_m[0] == pytest.approx(5.0)
    assert turn.wheel_over == pytest.approx((100.0 - r_fit, 0.0))
    arc = plan.elements[1]
    assert (arc.kind, arc.radius) == ("arc", pytest.approx(r_fit))
    assert_smooth(plan)


def test_a_wide_fillet_inside_the_circle_keeps_its_radius() -> None:
    """60 deg at R = 20 m passes 20 (1/cos 30 deg - 1) = 3.09 m from the waypoint: no shrinking."""
    th = math.radians(60.0)
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100 + 100 * math.cos(th), 100 * math.sin(th))], WIDE)
    (turn,) = plan.turns
    assert turn.kind == "fillet" and turn.radius_m == pytest.approx(20.0)


@pytest.mark.parametrize("limits", [TurnLimits(radius_margin=2.0, min_radius_margin=2.0),
                                    TurnLimits(radius_margin=1.2, min_radius_margin=1.0)])
def test_a_fillet_that_cannot_shrink_enough_is_a_keyhole_of_the_full_radius(limits: TurnLimits) -> None:
    """Margin 2 with no room to shrink, or 100 deg at margin 1.2: the least radius (20 m; 10 m,
    passing 10 (1/cos 50 deg - 1) = 5.56 m from the waypoint) still misses the 5 m circle."""
    th = math.radians(90.0 if limits.min_radius_margin == 2.0 else 100.0)
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100 + 100 * math.cos(th), 100 * math.sin(th))], limits)
    (turn,) = plan.turns
    assert turn.kind == "keyhole" and turn.radius_m == pytest.approx(limits.radius(1.5))
    assert min_distance(plan, 100.0, 0.0) == pytest.approx(0.0, abs=1e-9)


def test_145_deg_turn_is_a_keyhole_through_the_waypoint() -> None:
    th = math.radians(145.0)
    w2 = (100.0 + 100.0 * math.cos(th), 100.0 * math.sin(th))
    plan = plan_path([wp(0, 0), wp(100, 0), wp(*w2)], LIMITS)
    (turn,) = plan.turns
    # A fillet would pass R (1/cos 72.5 deg - 1) = 27.9 m from the waypoint: no.
    assert turn.kind == "keyhole"
    arcs = [el for el in plan.elements if el.kind == "arc"]
    assert arcs[0].point_at(0.0) == pytest.approx((100.0, 0.0))
    assert arcs[-1].end() == pytest.approx((100.0, 0.0))
    # It turns away first (right), loops left, and comes back right: net +145 deg.
    assert arcs[0].turn == -1 and arcs[-1].turn == -1
    assert sum(a.turn * a.sweep for a in arcs) == pytest.approx(th)
    # Outer arcs phi, middle |theta| + 2 phi; the centres C1, C3 at R from W, C2 at 2R from both.
    c1 = (100.0, -R)
    c3 = (100.0 + R * math.sin(th), -R * math.cos(th))
    mid = [a for a in arcs if a.turn == 1]
    c2 = (mid[0].cx, mid[0].cy)
    assert math.dist(c1, c2) == pytest.approx(2 * R)
    assert math.dist(c3, c2) == pytest.approx(2 * R)
    assert marks(plan) == [0, 1, 2]
    assert_smooth(plan)


def test_180_deg_reversal_is_the_symmetric_keyhole() -> None:
    plan = plan_path([wp(0, 0), wp(100, 0), wp(0, 0.0001 * 0 + 1e-3)], LIMITS)
    (turn,) = plan.turns
    assert turn.kind == "keyhole"
    arcs = [el for el in plan.elements if el.kind == "arc"]
    # 60 deg right, 300 deg left, 60 deg right: 7 pi R / 3 of path; it reaches sqrt(3) R + R past W.
    assert sum(a.length for a in arcs) == pytest.approx(7.0 * math.pi * R / 3.0, rel=1e-3)
    reach = max(x for x, _ in plan.points(0.5))
    assert reach - 100.0 == pytest.approx(math.sqrt(3.0) * R + R, abs=0.05)
    assert_smooth(plan)


def lawnmower(spacing: float) -> list[LocalWaypoint]:
    return [wp(0, 0), wp(200, 0), wp(200, spacing), wp(0, spacing)]


def test_lawnmower_40_m_one_u_turn_over_both_line_ends() -> None:
    """Lines 40 m < 4R apart: one same-way CSC U-turn from (200, 0) heading east to (200, 40)
    heading west: quarter circles about (200, 12) and (200, 28), the line x = 212 between."""
    plan = plan_path(lawnmower(40.0), LIMITS)
    (turn,) = plan.turns
    assert turn.kind == "uturn" and turn.waypoints == (1, 2)
    assert [el.kind for el in plan.elements] == ["line", "arc", "line", "arc", "line"]
    first, a1, mid, a3, last = plan.elements
    assert first.end() == pytest.approx((200.0, 0.0))
    assert (a1.cx, a1.cy, a1.turn, a1.sweep) == pytest.approx((200.0, R, 1, math.pi / 2))
    assert mid.point_at(0.0) == pytest.approx((200.0 + R, R)) and mid.heading == pytest.approx(math.pi / 2)
    assert mid.length == pytest.approx(40.0 - 2 * R)
    assert mid.v_cruise == pytest.approx(LIMITS.v_maneuver_mps)  # flown at the turn's speed
    assert (a3.cx, a3.cy, a3.sweep) == pytest.approx((200.0, 40.0 - R, math.pi / 2))
    # The next line is flown from its start: the path is on it at waypoint 2, heading along it.
    assert last.point_at(0.0) == pytest.approx((200.0, 40.0)) and last.heading == pytest.approx(math.pi)
    assert last.length == pytest.approx(200.0)
    assert marks(plan) == [0, 1, 2, 3]
    assert_smooth(plan)


def test_two_45_deg_turns_on_a_short_leg_keep_their_fillets() -> None:
    """A racetrack's polygonal end (45 deg turns 30 m apart) is no reversal: fillets, not a U-turn."""
    c = math.sqrt(0.5)
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100 + 30 * c, 30 * c), wp(100 + 30 * c, 30 * c + 30), wp(0, 100)],
                     LIMITS)
    assert [t.kind for t in plan.turns][:2] == ["fillet", "fillet"]


def test_lines_at_least_4R_apart_keep_their_two_fillets() -> None:
    plan = plan_path(lawnmower(4 * R + 1.0), LIMITS)
    assert [t.kind for t in plan.turns] == ["fillet", "fillet"]
    assert plan.elements[2].length == pytest.approx(4 * R + 1.0 - 2 * R)
    assert_smooth(plan)


@pytest.mark.parametrize("spacing", [10.0, 20.0])
def test_lines_closer_than_two_radii_get_one_u_turn_through_both_ends(spacing: float) -> None:
    plan = plan_path(lawnmower(spacing), LIMITS)
    (turn,) = plan.turns
    assert turn.kind == "uturn" and turn.waypoints == (1, 2)
    arcs = [el for el in plan.elements if el.kind == "arc"]
    assert arcs[0].point_at(0.0) == pytest.approx((200.0, 0.0))
    assert arcs[-1].end() == pytest.approx((200.0, spacing))
    # Omega turn: C1 = (200, -R), C3 = (200, s + R), C2 at 2R from both, beyond the line ends.
    mid = [a for a in arcs if a.turn == 1][0]
    q = math.sqrt(4 * R * R - ((spacing + 2 * R) / 2) ** 2)
    assert (mid.cx, mid.cy) == pytest.approx((200.0 + q, spacing / 2))
    assert sum(a.turn * a.sweep for a in arcs) == pytest.approx(math.pi)
    last = plan.elements[-1]
    assert last.kind == "line" and last.point_at(0.0) == pytest.approx((200.0, spacing))
    assert last.heading == pytest.approx(math.pi)
    assert marks(plan) == [0, 1, 2, 3]
    assert_smooth(plan)


def test_collinear_and_duplicate_waypoints_are_passed_on_one_line() -> None:
    plan = plan_path([wp(0, 0), wp(50, 0), wp(50.3, 0), wp(100, 0), wp(100, 100)], LIMITS)
    first = plan.elements[0]
    assert first.kind == "line" and first.length == pytest.approx(100.0 - R)
    assert [k for _, k in first.marks] == [0, 1, 2]
    assert [s for s, _ in first.marks] == pytest.approx([0.0, 50.0, 50.0])  # the duplicate: with 1
    assert [t.waypoints for t in plan.turns] == [(3,)]
    assert marks(plan) == [0, 1, 2, 3, 4]
    assert_smooth(plan)


def test_a_leg_shorter_than_the_turns_need_gets_keyholes() -> None:
    """A jog: 90 deg left, 5 m, 90 deg right.  Two fillets need R + R = 24 m of the 5 m leg."""
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100, 5), wp(200, 5)], LIMITS)
    assert [t.kind for t in plan.turns] == ["keyhole", "keyhole"]
    assert min_distance(plan, 100.0, 0.0) == pytest.approx(0.0, abs=1e-9)
    assert min_distance(plan, 100.0, 5.0) == pytest.approx(0.0, abs=1e-9)
    assert_smooth(plan)


def test_a_turn_that_the_first_leg_is_too_short_for() -> None:
    plan = plan_path([wp(5, 0), wp(100, 100)], LIMITS, start=(0.0, 0.0))
    assert [t.kind for t in plan.turns] == ["keyhole"]
    assert_smooth(plan)


def test_degenerate_missions_do_not_raise() -> None:
    plan = plan_path([wp(0, 0), wp(0.2, 0.1)], LIMITS)
    assert len(plan.elements) == 1 and marks(plan) == [0, 1]
    plan = plan_path([wp(0, 0), wp(100, 0)], LIMITS, start=(100.0, 0.5))  # starting on the last waypoint
    assert marks(plan)[-1] == 1
    with pytest.raises(ValueError):
        plan_path([wp(0, 0)], LIMITS, first=1)
    with pytest.raises(ValueError):
        plan_path([wp(0, 0), wp(1, math.nan)], LIMITS)


def test_projection_on_an_arc() -> None:
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100, 100)], LIMITS)
    arc = plan.elements[1]
    s, e, chi = project(arc, 88.0 + R * math.sin(0.3), 12.0 - R * math.cos(0.3))
    assert s == pytest.approx(R * 0.3) and e == pytest.approx(0.0, abs=1e-9)
    assert chi == pytest.approx(0.3)
    # 2 m outside the (left) turn is right of the path: e = -2.
    s, e, _ = project(arc, 88.0 + (R + 2) * math.sin(0.3), 12.0 - (R + 2) * math.cos(0.3))
    assert e == pytest.approx(-2.0)


# ---------------------------------------------------------------- the guidance on the path


def test_guidance_on_an_arc_steers_the_tangent_and_reports_its_curvature() -> None:
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100, 100)], LIMITS)
    p = LosParams()
    st = start_path_guidance(plan, 1.5)
    x, y = 88.0 + R * math.sin(0.5), 12.0 - R * math.cos(0.5)
    st, out = path_los_step(st, x, y, p)
    assert out.element == 1 and out.curvature == pytest.approx(1.0 / R)
    assert out.psi_d == pytest.approx(0.5) and out.cross_track_m == pytest.approx(0.0, abs=1e-9)
    assert out.surge_speed_d == pytest.approx(1.5) and out.surge_accel_d == 0.0
    # Outside the turn: psi_d turns further left, toward the arc.
    _, out = path_los_step(st, 88.0 + (R + 3) * math.sin(0.5), 12.0 - (R + 3) * math.cos(0.5), p)
    assert out.psi_d > 0.5 + 0.2


def test_a_waypoint_missed_by_its_circle_counts_on_passing_the_middle_of_its_turn() -> None:
    plan = plan_path([wp(0, 0), wp(100, 0, 3.0), wp(100, 100)], TurnLimits(radius_margin=1.0, min_radius_m=4.0))
    # R = 1.5 m/s / 15 deg/s = 5.73 m: the arc passes 2.37 m from W, inside its 3 m circle.
    assert plan.turns[0].kind == "fillet" and plan.turns[0].closest_m[0] == pytest.approx(2.374, abs=1e-3)
    p = LosParams()
    st = start_path_guidance(plan, 3.0)
    reached = []
    # The boat runs 1 m outside the planned path, 3.37 m from W at best: never in the 3 m circle.
    for el in plan.elements:
        for k in range(0, 50):
            s = el.length * k / 50
            x, y = el.point_at(s)
            _, _, chi = project(el, x, y)
            x, y = x + math.sin(chi) * 1.0, y - math.cos(chi) * 1.0
            st, out = path_los_step(st, x, y, p)
            if out.waypoint_reached is not None:
                reached.append((out.waypoint_reached, out.element))
    # Waypoint 1 on its arc (element 1), at the middle; the last at the end of the last line.
    assert reached == [(0, 0), (1, 1), (2, 2)]
    assert st.complete


def test_speed_slows_to_v_maneu_at_the_wheel_over_point_and_completes_at_the_end() -> None:
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100, 100)], LIMITS)
    p = LosParams()
    st = start_path_guidance(plan, 3.0)
    st, out = path_los_step(st, 50.0, 0.0, p)
    assert out.surge_speed_d == pytest.approx(3.0)
    st, out = path_los_step(st, 87.99, 0.0, p)
    assert out.surge_speed_d == pytest.approx(1.5, abs=0.01)
    st, out = path_los_step(st, 100.0, 97.0, p)  # inside the last circle
    assert out.complete and out.waypoint_reached == 2 and st.segment == 2


def test_a_collinear_waypoint_on_a_u_turns_short_leg_is_marked_in_order() -> None:
    plan = plan_path([wp(0, 0), wp(200, 0), wp(200, 5), wp(200, 10), wp(0, 10)], LIMITS)
    assert [t.kind for t in plan.turns] == ["uturn"]
    assert marks(plan) == [0, 1, 2, 3, 4]
    assert_smooth(plan)


ROUTE = [wp(0, 0), wp(120, 0), wp(120, 120)]


@pytest.mark.parametrize("start, heading_deg", [((-20.0, 7.0), 20.0), ((-19.0, -5.0), -25.0), ((-15.0, 6.0), 35.0)])
def test_the_approach_is_a_path_the_boat_can_fly_from_its_pose_onto_the_first_leg(
    start: tuple[float, float], heading_deg: float
) -> None:
    """20 m before waypoint 0, 5-7 m off the first leg and heading 20-35 deg across it at 2.7 m/s:
    a CSC (S-curve) tangent to the boat's heading, through waypoint 0's circle, onto the leg."""
    heading = math.radians(heading_deg)
    plan = plan_path(ROUTE, LIMITS, start=start, start_heading=heading, start_speed=2.7)
    assert plan.start == pytest.approx(start) and heading_at(plan.elements[0], 0.0) == pytest.approx(heading)
    assert_smooth(plan)
    approach = plan.turns[0]
    assert approach.kind == "approach" and approach.waypoints == (0,)
    assert approach.closest_m[0] == pytest.approx(min_distance(plan, 0.0, 0.0)) and approach.closest_m[0] <= 5.0
    # Its arcs: no loops, no tighter than the heading reference allows at the boat's speed.
    arcs = [el for el in plan.elements if el.kind == "arc" and el.v_turn == pytest.approx(2.7)]
    assert arcs and all(el.sweep <= math.pi and el.radius >= LIMITS.radius(2.7) for el in arcs)
    # It ends on the first leg (y = 0, heading east), within half of it, then the route's plan.
    joined = next(el for el in plan.elements if el.kind == "line" and el.length > 50.0)
    assert (joined.y0, joined.heading) == pytest.approx((0.0, 0.0), abs=1e-6) and 0.0 <= joined.x0 <= 60.0
    assert [t.kind for t in plan.turns] == ["approach", "fillet"]
    assert marks(plan) == [0, 1, 2]


def test_a_boat_on_the_first_leg_heading_along_it_gets_a_straight_approach() -> None:
    plan = plan_path(ROUTE, LIMITS, start=(-20.0, 0.0), start_heading=0.0, start_speed=3.0)
    assert [el.kind for el in plan.elements[:2]] == ["line", "line"]
    assert plan.elements[0].length == pytest.approx(20.0) and plan.elements[0].marks == ((20.0, 0),)


def test_a_boat_that_would_need_a_loop_gets_the_plain_approach() -> None:
    # Heading north 20 m short of waypoint 0: every path onto the leg through its circle loops.
    plain = plan_path(ROUTE, LIMITS, start=(-20.0, 0.0))
    plan = plan_path(ROUTE, LIMITS, start=(-20.0, 0.0), start_heading=math.radians(90.0), start_speed=3.0)
    assert plan == plain


def test_a_boat_heading_away_from_waypoint_0_turns_back_on_one_arc() -> None:
    # Heading west, away from waypoint 0 20 m behind it (the end of the initial-heading leg): the
    # first arc turns the boat back, more than 180 deg, then the path passes through the circle.
    plan = plan_path(ROUTE, LIMITS, start=(-20.0, 0.0), start_heading=math.pi, start_speed=3.0)
    assert_smooth(plan)
    assert plan.turns[0].kind == "approach" and plan.turns[0].closest_m[0] <= 5.0
    first = plan.elements[0]
    assert first.kind == "arc" and first.radius >= LIMITS.radius(3.0)
    turned = sum(el.sweep for el in plan.elements[:3] if el.kind == "arc" and el.turn == first.turn)
    assert math.pi < turned <= 1.5 * math.pi + 1e-9
    assert marks(plan) == [0, 1, 2]


def test_a_wide_profiles_approach_falls_back_to_the_least_radius_before_the_plain_plan() -> None:
    # The same pose with the rough-water profile's margin: no path of 2 R(v) turns back through
    # waypoint 0's circle, so the approach takes the least radius a fillet may shrink to.
    start, heading = (-20.0, 0.0), math.pi
    plan = plan_path(ROUTE, WIDE, start=start, start_heading=heading, start_speed=3.0)
    assert_smooth(plan)
    assert plan.turns[0].kind == "approach" and plan.turns[0].closest_m[0] <= 5.0
    assert plan.elements[0].kind == "arc"
    assert plan.turns[0].radius_m == pytest.approx(WIDE.least_radius(3.0)) and WIDE.least_radius(3.0) < WIDE.radius(3.0)
    # Without the least radius to fall back to, the approach is the plain plan from the boat.
    no_shrink = TurnLimits(radius_margin=2.0, min_radius_margin=2.0)
    plain = plan_path(ROUTE, no_shrink, start=start)
    assert plan_path(ROUTE, no_shrink, start=start, start_heading=heading, start_speed=3.0) == plain


# ----------------------------------------------------------------------------------------------
# Drift compensation (path_los_step's crab against the earth-frame drift estimate)


def _fly(plan: PlannedPath, p: LosParams, current: tuple[float, float], seconds: float,
         start: tuple[float, float], dt: float = 0.1) -> tuple[list[tuple[float, int, float]], object]:
    """A boat that holds psi_d exactly at the desired speed through the water, carried by
    ``current``: (t, element, cross-track) every step, and the last guidance state."""
    st = start_path_guidance(plan, 2.0)
    x, y = start
    out = []
    for k in range(int(seconds / dt)):
        st, g = path_los_step(st, x, y, p, dt)
        out.append((k * dt, g.element, g.cross_track_m))
        if g.complete:
            break
        x += (g.surge_speed_d * math.cos(g.psi_d) + current[0]) * dt
        y += (g.surge_speed_d * math.sin(g.psi_d) + current[1]) * dt
    return out, st


def test_a_cross_current_leaves_an_offset_without_the_drift_estimate_and_none_with_it() -> None:
    plan = plan_path([wp(0, 0), wp(1000, 0)], LIMITS, start=(-1.0, 0.0))
    current = (0.0, 0.25)  # 0.25 m/s to the left of the eastward line
    off = LosParams(drift_gain=0.0)
    track, _ = _fly(plan, off, current, 300.0, (-1.0, 0.0))
    # Plain LOS: the boat settles where atan(e / delta) balances the drift, e ~ R_min tan(asin(d / U)).
    settled = track[-1][2]
    assert 0.8 < settled < 1.8
    on = LosParams(drift_gain=0.01)
    track, st = _fly(plan, on, current, 300.0, (-1.0, 0.0))
    assert abs(track[-1][2]) < 0.05
    assert st.drift[1] == pytest.approx(0.25, abs=0.02)  # the estimate is the current across the line
    assert max(abs(e) for _, _, e in track) < 1.6  # converging, not swinging wide


def test_the_drift_estimate_carries_over_a_survey_u_turn_and_the_crab_turns_with_the_line() -> None:
    plan = plan_path([wp(0, 0), wp(400, 0), wp(400, 20), wp(0, 20)], LIMITS, start=(-1.0, 0.0))
    p = LosParams(drift_gain=0.01)
    current = (0.0, 0.2)
    st = start_path_guidance(plan, 2.0)
    x, y = -1.0, 0.0
    crabs: dict[int, float] = {}
    dt = 0.1
    last_line = len(plan.elements) - 1
    line_start_error = None
    for _ in range(6000):
        st, g = path_los_step(st, x, y, p, dt)
        el = plan.elements[g.element]
        if el.kind == "line" and 150.0 < g.along_track_m < 250.0:  # mid-line, at the cruise speed
            crabs[g.element] = g.crab
        if g.element == last_line and line_start_error is None:
            line_start_error = abs(g.cross_track_m)
        if g.complete:
            break
        x += (g.surge_speed_d * math.cos(g.psi_d) + current[0]) * dt
        y += (g.surge_speed_d * math.sin(g.psi_d) + current[1]) * dt
    assert g.complete
    first, back = crabs[0], crabs[last_line]
    # Eastward the boat heads right of the line (into the northward current), westward left of it:
    # the same drift across both lines, so crabs of opposite sign and the same size.
    assert first > 0.05 and back < -0.05
    assert back == pytest.approx(-first, rel=0.2)
    assert line_start_error is not None and line_start_error < 1.0


def test_the_drift_estimate_integrates_on_the_lines_past_their_first_two_radii() -> None:
    plan = plan_path([wp(0, 0), wp(100, 0), wp(100, 100)], LIMITS)
    arc = next(k for k, el in enumerate(plan.elements) if el.kind == "arc")
    st = start_path_guidance(plan, 1.5).replace(element=arc)
    el = plan.elements[arc]
    x, y = el.point_at(0.5 * el.length)
    st2, g = path_los_step(st, x + 2.0, y, LosParams(drift_gain=0.05), 0.1)  # off the arc
    assert g.element == arc and abs(g.cross_track_m) > 0.5
    assert st2.drift == (0.0, 0.0)
    line_state = start_path_guidance(plan, 1.5)
    st3, g = path_los_step(line_state, 40.0, 2.0, LosParams(drift_gain=0.05), 0.1)
    assert plan.elements[g.element].kind == "line" and st3.drift[1] > 0.0
    assert path_los_step(line_state, 40.0, 2.0, LosParams(drift_gain=0.0), 0.1)[0].drift == (0.0, 0.0)
    # The line's first 2 R_min, where the boat settles from a turn: not integrated.
    assert path_los_step(line_state, 2.0 * R - 1.0, 2.0, LosParams(drift_gain=0.05), 0.1)[0].drift == (0.0, 0.0)


def test_the_crab_is_bounded_and_a_bad_carried_estimate_starts_from_zero() -> None:
    plan = plan_path([wp(0, 0), wp(1000, 0)], LIMITS, start=(0.0, 0.0))
    st = start_path_guidance(plan, 0.0, (0.0, 3.0))  # a drift larger than any speed
    _, g = path_los_step(st, 1.0, 0.0, LosParams(crab_max_deg=25.0), 0.01)
    assert g.crab == pytest.approx(math.radians(25.0))
    assert start_path_guidance(plan, 1.0, (math.nan, 0.1)).drift == (0.0, 0.0)
    for bad in ({"drift_gain": -0.1}, {"drift_max_mps": math.inf}, {"crab_max_deg": 90.0}):
        with pytest.raises(ValueError):
            LosParams(**bad)
