"""Path planning: the mission's waypoints joined by turns the boat can make (issue 15, part 1).

The dissertation's guidance tracks the polyline through the waypoints (Sec. 4.1.2, Fig. 4-2)
and turns only when a circle of acceptance is entered; a boat that cannot turn on the spot then
swings wide of every sharp corner.  This module plans, once per start of the guidance, a path
of straight lines and circular arcs the boat can follow: every arc has a radius the heading
loop can fly at the speed the boat has in it.  ``supervisor.guidance.path_los_step`` follows
it with the same LOS law as the polyline.  Pure functions on floats, no I/O.

Geometry (a turn at vertex W between the incoming leg direction u_in and the outgoing u_out;
theta the signed heading change, positive to the left):

* Turning radius.  The heading reference never asks for a yaw rate above
  ``r_max = min(max_rate, v / R_min)`` (``supervisor.controllers.HeadingReferenceParams``), so
  at speed v the tightest turn it flies is ``max(R_min, v / max_rate)``.  The planned radius
  keeps a margin for LOS to correct errors on the arc:
  ``R(v) = margin * max(R_min, v / max_rate)``.
* Speed into the turn.  A turn of ``|theta| >= slow_turn`` is flown at the maneuvering speed
  ``V_maneu`` of Fig. 4-3 (the speed profile reaches it at the wheel-over point); a gentler
  one at the legs' cruise speed (it needs no slowing: the radius above already fits that speed).
* Fillet (fly-by, ArduPilot Rover's S-curve corner, a ship's wheel-over): an arc of R tangent
  to both legs.  The wheel-over point is ``d = R tan(|theta|/2)`` before W on the incoming leg,
  the arc ends d after W on the outgoing one, and it passes ``m = R (1/cos(|theta|/2) - 1)``
  from W at its middle.  It is used when both legs have room for d (a leg shared with the
  neighbouring turn must hold both tangent lengths) and when ``m <= r_acc``, so the planned
  path enters the waypoint's circle of acceptance.  (R = 12 m, r_acc = 5 m: up to 90.2 deg.)
  A fillet with ``m > r_acc`` first shrinks to ``R = r_acc / (1/cos(|theta|/2) - 1)``, which passes
  through the circle's edge, if that is no less than the least radius (``R(v)`` with
  ``min_radius_margin``): a wide turn (a rough-water margin) stays a fly-by at the corners it fits.
* Keyhole (fly-over loop) for a sharper turn or a leg too short for the fillet: the path runs
  through W itself, turns away from the turn by phi, loops the other way by |theta| + 2 phi and
  turns back by phi onto the outgoing leg, through W again.  Three arcs of R with centres
  ``C1 = W + R n_away(u_in)``, ``C3 = W + R n_away(u_out)`` and C2 at 2R from both
  (``|C1 C3| = 2R sin(|theta|/2)``, ``|C2 - (C1 + C3)/2| = sqrt(4R^2 - |C1 C3|^2/4)``); of the
  two such C2 the shorter path is kept.  A 180 deg keyhole loops 300 deg (60 + 300 + 60 deg of
  heading change, 7.3 R of path) and reaches sqrt(3) R + R beyond W.
* U-turn at a survey's line ends: two consecutive turns the same way, adding to more than 90 deg,
  whose shared leg cannot hold both fillets (lines closer than 2R), or adding to at least 135 deg
  (a reversal) on a leg shorter than ``UTURN_LEG_RADII`` R = 4R (the line a fillet pair would
  leave between them, under 2R, is too short for LOS to settle on, so the pair is one turn).  A Dubins path from W_k on the incoming
  heading to W_k+1 on the outgoing heading, the shorter of two: the three-arc (CCC) construction
  above (an omega turn, when its centres are at most 4R apart) and the same-way CSC (arcs about
  C1 = W_k + s R n(h_in), C3 = W_k+1 + s R n(h_out), joined by the line along C1 -> C3; lines 40 m
  apart: two quarter circles beyond the line ends and 2R less of line between).  The path runs
  through both waypoints and ends on the next line at W_k+1, heading along it, so a survey line
  is flown from its start, not from a fillet's end R tan(theta/2) into it.
* The approach (``plan_path`` with ``start_heading``): the path from the boat starts with the arc
  (radius R at the boat's speed) that turns it from its heading toward the first waypoint, the
  first arc of the Dubins CS path to that point, so the approach line begins where the boat can be
  on it instead of at its position (a boat heading 20-40 deg off the line swung across it and was
  still settling at waypoint 0).  A boat heading away from waypoint 0 (the end of the
  initial-heading leg, when the route starts where the boat set off) turns back on that first
  arc, up to 270 deg, where no path without a loop passes through the circle.
* Collinear waypoints (|theta| < ``STRAIGHT_RAD``) are passed on one line, without slowing;
  waypoints within ``MIN_LEG_M`` of the one before (duplicates) are merged with it.

Circles of acceptance keep their meaning (Sec. 4.1.2): a waypoint counts as reached when the boat
is inside its circle.  The planner makes the planned path enter every circle: a fillet passes
m <= r_acc from W, keyholes and U-turns pass through W, the approach within r_acc of waypoint 0.  Each element carries marks (along-track
position, waypoint): a boat whose tracking error keeps it outside the circle counts the waypoint
as reached on passing its mark (a fillet's middle, a keyhole's start, the end of a line), as
``LosParams.switch_on_passing`` does on the polyline, so it never turns back for it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Literal

from common.numeric import ordered_sum
from common.signals import wrap_pi
from supervisor.mission import LocalWaypoint

MIN_LEG_M = 1.0  # a waypoint closer than this to the previous one is the same vertex
STRAIGHT_RAD = 1e-4  # a heading change below this is no turn (collinear waypoints)
MAX_ARC_SWEEP_RAD = 2.0 * math.pi / 3.0  # arcs are split so the projection on each is unique
UTURN_LEG_RADII = 4.0  # two same-way turns reversing the heading on a leg shorter than this many radii
UTURN_MIN_RAD = math.radians(135.0)  # ... and adding to at least this much are one U-turn
APPROACH_MAX_JOIN_M = 60.0  # the approach joins the first leg at most this far beyond its waypoint
APPROACH_MAX_FIRST_ARC_RAD = 1.5 * math.pi  # a boat heading away from waypoint 0 turns back on one arc
_EPS = 1e-9

TurnKind = Literal["straight", "fillet", "keyhole", "uturn", "approach"]


@dataclass(frozen=True, slots=True)
class TurnLimits:
    """What the boat can turn: the heading reference's limits and the speeds into the turns."""

    min_radius_m: float = 10.0  # HeadingReferenceParams.min_turn_radius_m
    max_rate_rad_s: float = math.radians(15.0)  # HeadingReferenceParams.max_rate_deg_s
    radius_margin: float = 1.2
    min_radius_margin: float = 1.2  # a fillet too wide for its circle of acceptance shrinks to this margin
    v_cruise_mps: float = 3.0  # LosParams.v_cruise_mps (legs whose waypoint sets no speed)
    v_maneuver_mps: float = 1.5  # LosParams.v_maneuver_mps
    slow_turn_rad: float = math.radians(20.0)

    def radius(self, speed_mps: float) -> float:
        """R(v) = margin * max(R_min, v / max_rate), at least 1 m."""
        return self._radius(self.radius_margin, speed_mps)

    def least_radius(self, speed_mps: float) -> float:
        """The smallest radius a fillet may shrink to: R(v) with ``min(radius_margin,
        min_radius_margin)`` for the margin."""
        return self._radius(min(self.radius_margin, self.min_radius_margin), speed_mps)

    def _radius(self, margin: float, speed_mps: float) -> float:
        return max(1.0, margin * max(self.min_radius_m, speed_mps / self.max_rate_rad_s))


@dataclass(frozen=True, slots=True)
class PathElement:
    """A line (from (x0, y0) along (tx, ty)) or an arc (centre (cx, cy), ``radius``, ``turn`` +1
    counter-clockwise / -1 clockwise, radial angle ``a_mid`` at its middle, ``sweep`` > 0).

    ``heading`` is a line's direction.  ``v_turn`` an arc's desired speed (None on lines);
    ``v_cruise`` a line's.  ``marks``: (along-track m, waypoint index) passed on the element.
    ``after_turn``: on a line that follows a turn, that turn's direction (+1 / -1, else 0), for
    the overshoot metric.
    """

    kind: Literal["line", "arc"]
    x0: float
    y0: float
    length: float
    heading: float
    tx: float = 0.0
    ty: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    radius: float = 0.0
    turn: int = 0
    a_mid: float = 0.0
    sweep: float = 0.0
    v_turn: float | None = None
    v_cruise: float = 0.0
    marks: tuple[tuple[float, int], ...] = ()
    after_turn: int = 0

    def point_at(self, s: float) -> tuple[float, float]:
        """The point ``s`` metres along the element (s in [0, length])."""
        if self.kind == "line":
            return self.x0 + s * self.tx, self.y0 + s * self.ty
        a = self.a_mid + self.turn * (s / self.radius - 0.5 * self.sweep)
        return self.cx + self.radius * math.cos(a), self.cy + self.radius * math.sin(a)

    def end(self) -> tuple[float, float]:
        return self.point_at(self.length)


def project(el: PathElement, x: float, y: float) -> tuple[float, float, float]:
    """(s, e, chi) of (x, y) on ``el``: along-track from its start (may be < 0 or > length),
    signed cross-track (> 0 left of the path direction) and the path's direction there."""
    if el.kind == "line":
        px = x - el.x0
        py = y - el.y0
        return px * el.tx + py * el.ty, el.tx * py - el.ty * px, el.heading
    dx = x - el.cx
    dy = y - el.cy
    ang = math.atan2(dy, dx)
    turn = el.turn
    phi = wrap_pi(turn * (ang - el.a_mid))  # unique for sweep <= MAX_ARC_SWEEP_RAD
    return (el.radius * (phi + 0.5 * el.sweep), turn * (el.radius - math.hypot(dx, dy)),
            ang + turn * 0.5 * math.pi)


def distance_to(el: PathElement, x: float, y: float) -> float:
    """Distance from (x, y) to the element (its end points beyond its ends)."""
    s, e, _ = project(el, x, y)
    if 0.0 <= s <= el.length:
        return abs(e)
    ex, ey = el.point_at(0.0 if s < 0.0 else el.length)
    return math.hypot(x - ex, y - ey)


@dataclass(frozen=True, slots=True)
class TurnPlan:
    """How the turn at a vertex is flown: ``waypoints`` (indices; a U-turn has two vertices'),
    ``kind``, heading change ``angle_rad`` (> 0 left), ``radius_m``, ``speed_mps``, the wheel-over
    point (where the turn begins) and how close the planned path comes to each waypoint."""

    waypoints: tuple[int, ...]
    kind: TurnKind
    angle_rad: float
    radius_m: float
    speed_mps: float
    wheel_over: tuple[float, float]
    closest_m: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class PlannedPath:
    """The elements from the start (the boat, or waypoint ``first_waypoint``) to the last waypoint."""

    elements: tuple[PathElement, ...]
    waypoints: tuple[LocalWaypoint, ...]  # the mission's, all of them (marks use their indices)
    first_waypoint: int
    start: tuple[float, float]
    turns: tuple[TurnPlan, ...]

    @property
    def length_m(self) -> float:
        return ordered_sum(el.length for el in self.elements)

    def points(self, step_m: float = 2.0) -> list[tuple[float, float]]:
        """The path sampled every ``step_m`` or finer (arcs at least every 10 deg), for drawing."""
        out = [self.start]
        for el in self.elements:
            step = step_m if el.kind == "line" else min(step_m, el.radius * math.radians(10.0))
            n = max(1, math.ceil(el.length / step)) if el.kind == "arc" else 1
            out.extend(el.point_at(el.length * k / n) for k in range(1, n + 1))
        return out


def plan_path(
    waypoints: Sequence[LocalWaypoint],
    limits: TurnLimits,
    start: tuple[float, float] | None = None,
    first: int = 0,
    start_heading: float | None = None,
    start_speed: float = 0.0,
) -> PlannedPath:
    """Plan the path from ``start`` (default: waypoint ``first``) through waypoints ``first``...

    With ``start_heading`` (the boat's heading at ``start``, moving at ``start_speed``) the approach
    is a path the boat can fly from that pose onto the first leg (``_approach``).
    Raises ValueError when there is no waypoint from ``first`` on or a coordinate is not finite.
    """
    if (start is not None and start_heading is not None and math.isfinite(start_heading)
            and all(math.isfinite(c) for c in start)):
        lead = _approach(waypoints, limits, start, first, start_heading, start_speed)
        if lead is not None:
            return lead
    return _plan_from(waypoints, limits, start, first)


def _approach(
    waypoints: Sequence[LocalWaypoint], limits: TurnLimits, start: tuple[float, float], first: int,
    heading: float, speed: float,
) -> PlannedPath | None:
    """The plan from the boat's pose: a Dubins CSC path from (start, heading) onto the route's first
    leg at Q = W + t u (W waypoint ``first``, u its leg's direction), its arcs at most 180 deg (or,
    where no such path exists, its first at most 270 deg: a boat heading away from W turns back on
    it), through W's circle of acceptance, for the smallest t in steps of 1 m (at most half the leg
    and APPROACH_MAX_JOIN_M); its arcs first of the gentle radius v R(V_maneu) / V_maneu (the yaw
    rate of the route's turns), then of R(v), then (when the margin is wider than the least, as in
    the rough-water profile) of the least radius R(v) a fillet may shrink to.  Then the plan from
    Q.  None (the plain plan) when the boat is on W, the route has one waypoint, or no such path
    exists."""
    wps = tuple(waypoints)
    w0 = wps[first]
    group = [first]
    k1 = first + 1
    while k1 < len(wps) and math.hypot(wps[k1].x - w0.x, wps[k1].y - w0.y) < MIN_LEG_M:
        group.append(k1)  # duplicates of W are reached with it
        k1 += 1
    if k1 >= len(wps) or math.hypot(w0.x - start[0], w0.y - start[1]) < MIN_LEG_M:
        return None
    leg = math.hypot(wps[k1].x - w0.x, wps[k1].y - w0.y)
    h_leg = math.atan2(wps[k1].y - w0.y, wps[k1].x - w0.x)
    r_acc = min(wps[i].acceptance_radius_m for i in group)
    v = min(max(speed, limits.v_maneuver_mps), _cruise(wps, first, limits))
    r_route = limits.radius(limits.v_maneuver_mps)
    radii = sorted({max(limits.radius(v), v * r_route / limits.v_maneuver_mps), limits.radius(v),
                    limits.least_radius(v)}, reverse=True)
    steps = int(min(0.5 * leg, APPROACH_MAX_JOIN_M))

    def plan(r: float, q: tuple[float, float], els: list[PathElement]) -> PlannedPath:
        j = min(range(len(els)), key=lambda i: distance_to(els[i], w0.x, w0.y))
        at = min(max(project(els[j], w0.x, w0.y)[0], 0.0), els[j].length)
        els[j] = _with_marks(els[j], tuple((at, i) for i in group))
        rest = _plan_from(wps, limits, q, k1)
        turn = TurnPlan(tuple(group), "approach", wrap_pi(h_leg - heading), r, v, start,
                        (min(distance_to(el, w0.x, w0.y) for el in els),))
        return PlannedPath(tuple(els) + rest.elements, wps, first, (float(start[0]), float(start[1])),
                           (turn,) + rest.turns)

    # The first (radius, Q) with a loop-free path wins; failing any, the first with a looped one.
    looped: tuple[float, tuple[float, float], list[PathElement]] | None = None
    for r in radii:
        for step in range(steps + 1):
            q = (w0.x + step * math.cos(h_leg), w0.y + step * math.sin(h_leg))
            best: list[PathElement] | None = None
            best_looped: list[PathElement] | None = None
            for s1, s3 in ((1, 1), (-1, -1), (1, -1), (-1, 1)):
                pieces = _csc(start, heading, q, h_leg, r, s1, s3)
                if pieces is None or pieces[0][2] > APPROACH_MAX_FIRST_ARC_RAD or pieces[2][2] > math.pi:
                    continue
                loops = pieces[0][2] > math.pi
                if loops and looped is not None:
                    continue  # a fallback is already held
                els = _pieces_to_elements(pieces, r, v, v)
                if min(distance_to(el, w0.x, w0.y) for el in els) > r_acc + _EPS:
                    continue
                held = best_looped if loops else best
                length = ordered_sum(el.length for el in els)
                if held is None or length < ordered_sum(el.length for el in held):
                    if loops:
                        best_looped = els
                    else:
                        best = els
            if best is not None:
                return plan(r, q, best)
            if looped is None and best_looped is not None:
                looped = (r, q, best_looped)
    return plan(*looped) if looped is not None else None


def _pieces_to_elements(
    pieces: list[tuple[tuple[float, float], int, float, float]], r: float, v_turn: float, v_line: float,
    marks: list[tuple[float, int]] | None = None,
) -> list[PathElement]:
    """The elements of a Dubins path's pieces (arcs (centre, turn, sweep, radial angle at the start);
    lines (start, 0, length, heading)): arcs at ``v_turn``, lines at ``v_line``; ``marks`` (along the
    whole path) go to the piece they fall on, the last piece keeping those at or beyond its end."""
    out: list[PathElement] = []
    marks = list(marks or [])
    for q, (p_or_c, turn, sweep, a_from) in enumerate(pieces):
        final = q == len(pieces) - 1
        if turn == 0:
            ln = sweep
            if ln < 1e-6:
                continue
            own = tuple((min(max(m, 0.0), ln), i) for m, i in marks if -1e-9 <= m < ln - 1e-9 or (final and m >= 0.0))
            out.append(PathElement("line", p_or_c[0], p_or_c[1], ln, a_from, tx=math.cos(a_from), ty=math.sin(a_from),
                                   v_cruise=v_line, marks=own, after_turn=pieces[q - 1][1] if q else 0))
            marks = [(m - ln, i) for m, i in marks]
            continue
        p0 = (p_or_c[0] + r * math.cos(a_from), p_or_c[1] + r * math.sin(a_from))
        _add_arc(out, p_or_c, r, turn, p0, sweep, v_turn, marks, final=final)
        marks = [(m - r * sweep, i) for m, i in marks]
    return out


def _plan_from(
    waypoints: Sequence[LocalWaypoint],
    limits: TurnLimits,
    start: tuple[float, float] | None,
    first: int,
) -> PlannedPath:
    """The plan from the point ``start`` (no heading) or from waypoint ``first``."""
    wps = tuple(waypoints)
    if not 0 <= first < len(wps):
        raise ValueError(f"no waypoint {first} in a mission of {len(wps)}")
    pts = [(w.x, w.y) for w in wps[first:]] + ([start] if start is not None else [])
    if not all(math.isfinite(c) for p in pts for c in p):
        raise ValueError("a waypoint or the start is not finite")
    # Vertices: the start, then the waypoints, duplicates merged into the vertex before them.
    verts: list[tuple[float, float]] = []
    groups: list[list[int]] = []
    if start is not None:
        verts.append((float(start[0]), float(start[1])))
        groups.append([])
    for k in range(first, len(wps)):
        w = wps[k]
        if verts and math.hypot(w.x - verts[-1][0], w.y - verts[-1][1]) < MIN_LEG_M:
            groups[-1].append(k)
            continue
        verts.append((w.x, w.y))
        groups.append([k])
    start_xy = verts[0]
    if len(verts) == 1:  # everything on one spot: a 1 m line east so the guidance has a reference
        el = PathElement("line", start_xy[0], start_xy[1], MIN_LEG_M, 0.0, tx=1.0, ty=0.0,
                         v_cruise=_cruise(wps, groups[0][-1], limits), marks=tuple((0.0, k) for k in groups[0]))
        return PlannedPath((el,), wps, first, start_xy, ())

    # Corners: collinear vertices are passed on the line through them (their marks kept).
    corners = [0]
    through: list[list[tuple[tuple[float, float], list[int]]]] = [[]]  # per corner leg: vertices passed
    for j in range(1, len(verts) - 1):
        a, b, c = verts[corners[-1]], verts[j], verts[j + 1]
        if abs(_angle(a, b, c)) < STRAIGHT_RAD:
            through[-1].append((b, groups[j]))
        else:
            corners.append(j)
            through.append([])
    corners.append(len(verts) - 1)
    cv = [verts[j] for j in corners]
    cg = [groups[j] for j in corners]
    n = len(cv) - 1  # legs 0..n-1, turns at corners 1..n-1
    legs = [math.hypot(cv[j + 1][0] - cv[j][0], cv[j + 1][1] - cv[j][1]) for j in range(n)]
    hdg = [math.atan2(cv[j + 1][1] - cv[j][1], cv[j + 1][0] - cv[j][0]) for j in range(n)]
    cruise = [_cruise(wps, cg[j + 1][0], limits) for j in range(n)]  # leg j ends at corner j+1
    theta = [0.0] + [wrap_pi(hdg[k] - hdg[k - 1]) for k in range(1, n)]

    def r_acc(k: int) -> float:
        return min(wps[i].acceptance_radius_m for i in cg[k]) if cg[k] else 0.0

    # Per corner: the speed into it, the radius of its keyhole or U-turn, and its fillet's radius,
    # tangent length and miss distance.  A fillet whose arc would pass outside the circle shrinks
    # toward the least radius to pass inside it.
    speed = [0.0] * n
    radius = [0.0] * n
    fillet_radius = [0.0] * n
    tangent = [0.0] * n
    miss = [0.0] * n
    for k in range(1, n):
        v_leg = min(cruise[k - 1], cruise[k])
        speed[k] = min(limits.v_maneuver_mps, v_leg) if abs(theta[k]) >= limits.slow_turn_rad else v_leg
        radius[k] = fillet_radius[k] = limits.radius(speed[k])
        half = 0.5 * abs(theta[k])
        if half >= 0.5 * math.pi - 1e-6:
            tangent[k] = miss[k] = math.inf
            continue
        sec_less_one = 1.0 / math.cos(half) - 1.0
        if radius[k] * sec_less_one > r_acc(k) + _EPS:
            fillet_radius[k] = max(limits.least_radius(speed[k]), r_acc(k) / sec_less_one)
        tangent[k] = fillet_radius[k] * math.tan(half)
        miss[k] = fillet_radius[k] * sec_less_one

    def fits_circle(k: int) -> bool:
        return 0 < k < n and miss[k] <= r_acc(k) + _EPS

    def short_leg(k: int) -> bool:
        """Leg k, between two turns the same way that reverse the heading (together at least
        UTURN_MIN_RAD), is too short to settle on: one U-turn may fly over both ends (CSC)."""
        return (abs(theta[k]) + abs(theta[k + 1]) >= UTURN_MIN_RAD
                and legs[k] < UTURN_LEG_RADII * max(radius[k], radius[k + 1]))

    # Turn kinds, left to right; ``room`` is what the previous turn left of the incoming leg.
    kinds: list[TurnKind | None] = [None] * (n + 1)
    room = legs[0]
    k = 1
    while k < n:
        demand_next = tangent[k + 1] if fits_circle(k + 1) else 0.0
        fillet = fits_circle(k) and tangent[k] <= room + _EPS and tangent[k] + demand_next <= legs[k] + _EPS
        if (k + 1 < n and theta[k] * theta[k + 1] > 0.0 and abs(theta[k]) + abs(theta[k + 1]) > 0.5 * math.pi
                and (tangent[k] + tangent[k + 1] > legs[k] or short_leg(k))):
            r = max(radius[k], radius[k + 1])
            if _uturn(cv[k], hdg[k - 1], cv[k + 1], hdg[k + 1], r, _sign(theta[k]), short_leg(k)) is not None:
                kinds[k] = kinds[k + 1] = "uturn"
                room = legs[k + 1]
                k += 2
                continue
        if fillet:
            kinds[k] = "fillet"
            room = legs[k] - tangent[k]
            k += 1
            continue
        kinds[k] = "keyhole"
        room = legs[k]
        k += 1

    elements: list[PathElement] = []
    turns: list[TurnPlan] = []
    line_from = cv[0]
    line_marks: list[tuple[tuple[float, float], list[int]]] = [(cv[0], cg[0])]
    last_turn = 0

    def add_line(to: tuple[float, float], j: int, end_marks: list[int]) -> None:
        """The line from ``line_from`` to ``to`` on leg j, with the pending marks and ``end_marks``."""
        nonlocal last_turn
        dx, dy = to[0] - line_from[0], to[1] - line_from[1]
        length = math.hypot(dx, dy)
        marks_xy = line_marks + [(to, end_marks)]
        if length < 1e-6:  # zero-length line between two fillets: its marks go to the arc that follows
            carry.extend(k for _, ks in marks_xy for k in ks)
            return
        tx, ty = dx / length, dy / length
        marks = tuple((min(length, max(0.0, (p[0] - line_from[0]) * tx + (p[1] - line_from[1]) * ty)), k)
                      for p, ks in marks_xy for k in ks)
        elements.append(PathElement("line", line_from[0], line_from[1], length, math.atan2(ty, tx), tx=tx, ty=ty,
                                    v_cruise=cruise[j], marks=marks, after_turn=last_turn))
        last_turn = 0

    carry: list[int] = []
    k = 1
    while k < n:
        kind = kinds[k]
        line_marks.extend(through[k - 1])
        if kind == "fillet":
            d, r, s = tangent[k], fillet_radius[k], _sign(theta[k])
            entry = (cv[k][0] - d * math.cos(hdg[k - 1]), cv[k][1] - d * math.sin(hdg[k - 1]))
            exit_ = (cv[k][0] + d * math.cos(hdg[k]), cv[k][1] + d * math.sin(hdg[k]))
            add_line(entry, k - 1, [])
            centre = (entry[0] - s * r * math.sin(hdg[k - 1]), entry[1] + s * r * math.cos(hdg[k - 1]))
            arc_len = r * abs(theta[k])
            marks = [(0.0, i) for i in carry] + [(0.5 * arc_len, i) for i in cg[k]]
            carry.clear()
            _add_arc(elements, centre, r, s, entry, abs(theta[k]), speed[k], marks, final=True)
            turns.append(TurnPlan(tuple(cg[k]), "fillet", theta[k], r, speed[k], entry, (miss[k],)))
            line_from, line_marks, last_turn = exit_, [], s
            k += 1
        elif kind == "keyhole" or kind == "uturn":
            k2 = k + 1 if kind == "uturn" else k
            r = max(radius[k], radius[k2])
            v = min(speed[k], speed[k2])
            add_line(cv[k], k - 1, [])
            pieces = (_uturn(cv[k], hdg[k - 1], cv[k2], hdg[k2], r, _sign(theta[k]), short_leg(k)) if k2 != k
                      else _ccc(cv[k], hdg[k - 1], cv[k2], hdg[k2], r, -_sign(theta[k])))
            assert pieces is not None  # a keyhole (from W back to W) always exists; a U-turn was checked
            total = ordered_sum(r * sweep if turn else sweep for _, turn, sweep, _ in pieces)
            between = [i for _, ks in through[k] for i in ks] if k2 != k else []  # collinear on the short leg
            marks = [(0.0, i) for i in carry + cg[k] + between] + ([(total, i) for i in cg[k2]] if k2 != k else [])
            carry.clear()
            elements.extend(_pieces_to_elements(pieces, r, v, v, marks))  # a U-turn's line at its speed
            closest = (0.0, 0.0) if kind == "uturn" else (0.0,)
            turns.append(TurnPlan(tuple(cg[k] + (cg[k2] if k2 != k else [])), kind, theta[k] + (theta[k2] if k2 != k else 0.0),
                                  r, v, cv[k], closest))
            line_from, line_marks, last_turn = cv[k2], [], pieces[-1][1]
            k = k2 + 1
        else:  # pragma: no cover - every corner gets a kind above
            raise AssertionError(kind)
    line_marks.extend(through[n - 1])
    add_line(cv[n], n - 1, cg[n])
    if carry and elements:  # marks left over (a path ending in a zero-length line): at the very end
        last = elements[-1]
        elements[-1] = _with_marks(last, last.marks + tuple((last.length, i) for i in carry))
    return PlannedPath(tuple(elements), wps, first, start_xy, tuple(turns))


def _with_marks(el: PathElement, marks: tuple[tuple[float, int], ...]) -> PathElement:
    return replace(el, marks=marks)


def _cruise(wps: Sequence[LocalWaypoint], k: int, limits: TurnLimits) -> float:
    """The cruise speed on the leg ending at waypoint k."""
    v = wps[k].cruise_speed_mps
    return v if v is not None else limits.v_cruise_mps


def _sign(v: float) -> int:
    return 1 if v > 0.0 else -1


def _angle(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float]) -> float:
    """Signed heading change at b on the way a -> b -> c."""
    return wrap_pi(math.atan2(c[1] - b[1], c[0] - b[0]) - math.atan2(b[1] - a[1], b[0] - a[0]))


def _add_arc(
    elements: list[PathElement], centre: tuple[float, float], r: float, turn: int, p0: tuple[float, float],
    sweep: float, v: float, marks: list[tuple[float, int]], final: bool,
) -> None:
    """An arc from p0 about ``centre``, split into pieces of at most MAX_ARC_SWEEP_RAD; ``marks`` are
    along the whole arc and go to the piece they fall on (its end, on the ``final`` arc of a turn)."""
    if sweep * r < 1e-6:
        own = [i for m, i in marks if -1e-9 <= m <= 1e-6 or (final and m >= 0.0)]
        if own and elements:
            last = elements[-1]
            elements[-1] = _with_marks(last, last.marks + tuple((last.length, i) for i in own))
        return
    pieces = max(1, math.ceil(sweep / MAX_ARC_SWEEP_RAD - 1e-9))
    part = sweep / pieces
    a0 = math.atan2(p0[1] - centre[1], p0[0] - centre[0])
    for q in range(pieces):
        lo = q * part * r
        hi = (q + 1) * part * r
        last_piece = q == pieces - 1
        piece_marks = tuple((min(max(m - lo, 0.0), part * r), i) for m, i in marks
                            if lo - 1e-9 <= m < hi - 1e-9 or (final and last_piece and m >= hi - 1e-9))
        elements.append(PathElement(
            "arc", 0.0, 0.0, part * r, 0.0, cx=centre[0], cy=centre[1], radius=r, turn=turn,
            a_mid=wrap_pi(a0 + turn * (q + 0.5) * part), sweep=part, v_turn=v, marks=piece_marks))
        elements[-1] = _fix_start(elements[-1])


def _fix_start(el: PathElement) -> PathElement:
    """Fill an arc's (x0, y0) from its geometry (for drawing and distance)."""
    x0, y0 = el.point_at(0.0)
    return replace(el, x0=x0, y0=y0)


def _uturn(
    p0: tuple[float, float], h0: float, p1: tuple[float, float], h1: float, r: float, turn: int, csc: bool,
) -> list[tuple[tuple[float, float], int, float, float]] | None:
    """A U-turn from pose (p0, h0) to pose (p1, h1) turning ``turn``: the omega turn (CCC, first away
    from the turn) or, with ``csc``, the same-way CSC if shorter; None when neither exists."""
    best = None
    best_len = math.inf
    for pieces in (_ccc(p0, h0, p1, h1, r, -turn), _csc(p0, h0, p1, h1, r, turn, turn) if csc else None):
        if pieces is not None:
            length = ordered_sum(r * sweep if t else sweep for _, t, sweep, _ in pieces)
            if length < best_len - 1e-9:
                best, best_len = pieces, length
    return best


def _csc(
    p0: tuple[float, float], h0: float, p1: tuple[float, float], h1: float, r: float, s1: int, s3: int,
) -> list[tuple[tuple[float, float], int, float, float]] | None:
    """The Dubins CSC path from pose (p0, h0) to (p1, h1): an arc of r turning s1 about
    C1 = p0 + s1 r n(h0) (n the left normal), the line, an arc turning s3 about C3 = p1 + s3 r n(h1).
    With D = |C1 C3| the line has length L = D (s1 = s3) or sqrt(D^2 - 4 r^2) (s1 != s3) and heading
    psi = atan2(C3 - C1) + (s1 - s3) / 2 * atan2(2 r, L); it leaves C1 at radial angle psi - s1 pi/2.
    Returns [(C1, s1, sweep, a_from), (line start, 0, L, psi), (C3, s3, sweep, a_from)], or None when
    the circles coincide (s1 = s3) or overlap (s1 != s3)."""
    c1 = (p0[0] - s1 * r * math.sin(h0), p0[1] + s1 * r * math.cos(h0))
    c3 = (p1[0] - s3 * r * math.sin(h1), p1[1] + s3 * r * math.cos(h1))
    dist = math.hypot(c3[0] - c1[0], c3[1] - c1[1])
    if s1 == s3:
        if dist < 1e-6:
            return None
        length = dist
    else:
        if dist < 2.0 * r + 1e-9:
            return None
        length = math.sqrt(dist * dist - 4.0 * r * r)
    psi = math.atan2(c3[1] - c1[1], c3[0] - c1[0]) + 0.5 * (s1 - s3) * math.atan2(2.0 * r, length)
    a_line = psi - s1 * 0.5 * math.pi
    start = (c1[0] + r * math.cos(a_line), c1[1] + r * math.sin(a_line))
    sweep1, sweep3 = ((s * a) % (2.0 * math.pi) for s, a in ((s1, psi - h0), (s3, h1 - psi)))
    sweep1, sweep3 = (0.0 if sw > 2.0 * math.pi - 1e-9 else sw for sw in (sweep1, sweep3))
    return [(c1, s1, sweep1, h0 - s1 * 0.5 * math.pi), (start, 0, length, psi), (c3, s3, sweep3, psi - s3 * 0.5 * math.pi)]


def _ccc(
    p0: tuple[float, float], h0: float, p1: tuple[float, float], h1: float, r: float, first_turn: int,
) -> list[tuple[tuple[float, float], int, float, float]] | None:
    """Three tangent arcs of radius r from pose (p0, h0) to pose (p1, h1): turning ``first_turn``,
    then the other way, then ``first_turn`` again (a Dubins CCC path).  Returns
    [(centre, turn, sweep, radial angle at the arc's start)] x 3, the shorter of the two, or None
    when the end circles are more than 4r apart."""
    s = first_turn
    c1 = (p0[0] - s * r * math.sin(h0), p0[1] + s * r * math.cos(h0))
    c3 = (p1[0] - s * r * math.sin(h1), p1[1] + s * r * math.cos(h1))
    dx, dy = c3[0] - c1[0], c3[1] - c1[1]
    dist = math.hypot(dx, dy)
    if dist > 4.0 * r + 1e-9:
        return None
    if dist < 1e-9:
        nx, ny = math.cos(h0), math.sin(h0)
    else:
        nx, ny = -dy / dist, dx / dist
    q = math.sqrt(max(0.0, 4.0 * r * r - 0.25 * dist * dist))
    mx, my = 0.5 * (c1[0] + c3[0]), 0.5 * (c1[1] + c3[1])
    best: list[tuple[tuple[float, float], int, float, float]] | None = None
    best_len = math.inf
    for sign in (1.0, -1.0):
        c2 = (mx + sign * q * nx, my + sign * q * ny)
        t1 = (0.5 * (c1[0] + c2[0]), 0.5 * (c1[1] + c2[1]))
        t2 = (0.5 * (c2[0] + c3[0]), 0.5 * (c2[1] + c3[1]))
        arcs = []
        for centre, turn, a, b in ((c1, s, p0, t1), (c2, -s, t1, t2), (c3, s, t2, p1)):
            a_from = math.atan2(a[1] - centre[1], a[0] - centre[0])
            a_to = math.atan2(b[1] - centre[1], b[0] - centre[0])
            sweep = (turn * (a_to - a_from)) % (2.0 * math.pi)
            if sweep > 2.0 * math.pi - 1e-9:
                sweep = 0.0
            arcs.append((centre, turn, sweep, a_from))
        length = r * ordered_sum(a[2] for a in arcs)
        if length < best_len - 1e-9:
            best, best_len = arcs, length
    return best
