"""Guidance: desired heading and surge speed along a waypoint path (dissertation Sec. 4.1.2), or
along the planned path of ``supervisor.path_planner`` (issue 15).

What it computes every tick, for the surge-speed and heading controllers of
Sec. 4.1.3 (which track ``\\dot{\\bar x}_{i_d}`` and ``psi_d``, Eqs. 4-5a, 4-5b):

* Segments and circles of acceptance (Fig. 4-2).  The path is the boat's position
  when guidance starts -> waypoint 0 -> waypoint 1 -> ...  On segment i the
  along-track coordinate ``xbar`` is the projection of the boat onto the
  segment, measured from its start.  "Once the vessel enters a circle of
  acceptance, the guidance system will shift its tracking focus to the
  subsequent segment", also when the segment is not completed.  Optionally
  (``switch_on_passing``) the switch also happens when ``xbar`` passes the
  segment length, so a boat that misses a small circle does not turn back.
  After the last waypoint the guidance reports ``complete``.

* Heading: variable-radius line of sight.  A circle of radius
  ``R = max(R_min, k_R |e|)`` around the boat (``e`` the signed cross-track
  error, positive LEFT of the segment direction) meets the segment's line at
  the LOS point ahead of the boat, a lookahead ``delta = sqrt(R^2 - e^2)``
  along the line, so ``psi_d = wrap_pi(alpha_path + atan2(-e, delta))``.
  The radius grows with the error, so far from the path the boat heads back
  at a bounded intercept angle, at most atan(1/sqrt(k_R^2 - 1)) = 41.8 deg
  off the path direction for k_R = 1.5, instead of perpendicularly.

* Surge speed: the per-segment profile of Fig. 4-3 (accelerate, cruise, slow
  to the maneuvering speed at the waypoint), as a function of ``xbar`` in
  ``[0, L]``::

      v_d = min(V_cruise, sqrt(v_start^2 + 2 a xbar), sqrt(V_maneu^2 + 2 d (L - xbar)))

  ``v_start`` is the desired speed when the segment was entered (at least
  ``V_maneu`` on every segment after the first, so ``v_d >= V_maneu``
  mid-route; on the first segment it is the boat's speed at start, possibly
  zero).  The desired acceleration along the segment is
  ``a_d = (dv_d/dxbar) * dxbar/dt = (dv_d/dxbar) * v_d`` on the active branch:
  ``+a`` accelerating, ``0`` cruising, ``-d`` decelerating.  A boat at rest at
  the start gets ``v_d = 0`` with ``a_d = +a``: a consistent reference
  (``xbar = a t^2 / 2``) that a controller with acceleration feed-forward
  follows; in the dissertation the initial-heading leg (Sec. 4.1.1) leaves
  the boat moving anyway.  ``V_cruise`` is the mission's cruise speed for
  the leg (QGC DO_CHANGE_SPEED / cruiseSpeed), else ``LosParams.v_cruise_mps``;
  the maneuvering speed used on a leg is ``min(V_maneu, V_cruise)``.  Mid-route
the deceleration reaches V_maneu at the circle of acceptance (where the boat
starts the turn), not at the waypoint itself.  After
  the last waypoint the deceleration branch continues past it, without the
  ``V_maneu`` floor, to rest ``V_maneu^2 / (2 d)`` metres beyond it, along the
  extended last segment, so the reference never jumps; the supervisor decides
  what to do on ``complete``.

Degenerate segments (shorter than 1 m, e.g. a boat starting on waypoint 0 or a
repeated waypoint) are skipped and count as reached.

* The planned path (``LosParams.turns = "fillet"``, the default): ``path_los_step`` follows
  the lines and arcs of :mod:`supervisor.path_planner` (turns the boat can make, planned once per
  start from the boat's pose) with the same LOS law, chi the path's direction at the boat's
  projection: ``psi_d = wrap_pi(chi + atan2(-e, delta))``.  On an arc of radius R about C, with
  rho = |boat - C|, the cross-track is ``e = turn (R - rho)`` and chi the tangent there.  The
  arc's turn rate ``v kappa`` (kappa the path's mean curvature over the next ``turn_lead_s``) is
  fed forward to the heading reference, which without it lags a steadily turning target by
  2 zeta v kappa / wn (24 deg at 1.5 m/s on R = 12 m, i.e. ~5 m outside the arc).  Circles of
  acceptance keep their meaning: the next waypoint is reached inside its circle, or on passing its
  mark on the path (the middle of a fillet, the start of a keyhole), and the path's elements are
  followed in order either way.  Speed: Fig. 4-3 on each line, to the turn's speed at its
  wheel-over point; the arc's speed (V_maneu for turns of ``slow_turn_deg`` or more) on it.

* Drift compensation on the planned path (adaptive LOS after Fossen, Pettersen & Galeazzi,
  "Line-of-sight path following for Dubins paths with adaptive sideslip compensation of drift
  forces", IEEE TCST 2015, with the drift held in the earth frame).  A current or a steady wind
  carries the boat across the path at d.n (n the path's left normal), and plain LOS settles where
  ``atan(e / delta)`` balances it: e = delta tan(asin(d.n / U)), 1.6 m for 0.4 m/s at 3 m/s.  The
  heading crabs into the estimate, ``psi_d = wrap_pi(chi + atan2(-e, delta) - asin(d.n / U))``
  (U the desired speed, at least 0.5 m/s; the crab at most ``crab_max_deg``), and on the lines the
  estimate integrates the cross-track error, ``d' = k e (delta / R) n`` (k ``drift_gain``;
  |d| at most ``drift_max_mps``).  Linearised, ``e'' + (U / delta) e' + k e = 0``: k = 0.01 s^-2 is
  critically damped at U / delta = 0.2 s^-1.  Held as a vector over ground, the estimate stays
  right when the path turns: on the next survey line, flown the other way, the crab is already the
  opposite one.  It is integrated neither on the arcs nor on a line's first 2 R_min (24 m), where
  the boat's lag in the turn and its settling from it, not the drift, put it off the path (on three
  canonical missions, turns90, lawnmower20 and random, seeds 1-5, that settling integrated raised the path error at sea state 0
  from 0.652 m RMS without the estimate to 0.701; left out, 0.673, and 1.083 -> 1.069 m at sea
  states 2-3, 1.107 without).  A heading error of the observers (the initial-heading fit) also
  offsets the boat, across the path in its own frame: the estimate takes it in on one line and
  carries it, wrongly signed, onto a reversed one, where it integrates out again.

Everything here is pure: ``los_step(state, path, x, y, params)`` returns the new
state and the output and does no I/O.  It uses only ``math`` on floats
because it runs every tick at 100 Hz.  Measured cost per step (CPython 3.11.7
on the development machine, ``timeit`` of 200 000 ``los_step`` calls on the
default 7-waypoint plan): about 3.2 us mid-segment and about 4.4 us on a step
that switches segment, i.e. under 0.05 % of a 10 ms tick.  ``path_los_step`` on the same plan
(process time, ``timeit`` best of 3 x 200 000 calls, CPython 3.11.2 on a shared 2-core host
where ``los_step`` took 2.3 us mid-segment): 3.0 us mid-line, 3.2 us mid-arc, 4.8 us on a step
that switches element; planning the path (``plan_path``, once per start or set-current) 0.18 ms, and 0.2-7 ms
with the approach from the boat's pose (its search onto the first leg; measured with perf_counter).  NaN
positions give NaN outputs (no exception in the loop); the failsafe rules
judge the fix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, Literal

from common.records import Record
from common.signals import RAD_PER_DEG, finite, wrap_pi
from supervisor.mission import LocalPath
from supervisor.path_planner import PathElement, PlannedPath, project

MIN_SEGMENT_LENGTH_M = 1.0
_DRIFT_MIN_SPEED_MPS = 0.5  # the speed the crab angle is computed for at least (a boat starting from rest)


@dataclass(frozen=True, slots=True)
class LosParams:
    """Guidance parameters (radii in m, speeds in m/s, accelerations in m/s^2)."""

    min_radius_m: float = 12.0
    radius_gain: float = 1.5
    v_cruise_mps: float = 3.0
    v_maneuver_mps: float = 1.5
    accel_mps2: float = 0.3  # the speed profile's acceleration a (Fig. 4-3)
    decel_mps2: float = 0.3  # the speed profile's deceleration d to V_maneu at each waypoint (Fig. 4-3)
    # Polyline turns: the next segment also starts once xbar passes the segment's length, not only
    # inside the circle of acceptance (the fillet path always counts a waypoint passed at its mark).
    switch_on_passing: bool = True
    # "fillet": follow the path of supervisor.path_planner (lines joined by turns the boat can make);
    # "polyline": the dissertation's segments between the waypoints (Fig. 4-2).
    turns: Literal["fillet", "polyline"] = "fillet"
    turn_radius_margin: float = 1.2  # planned radius = margin * the heading reference's tightest turn
    # A fillet that would pass outside its waypoint's circle of acceptance shrinks, down to this margin
    # (or turn_radius_margin if that is smaller), before the corner is flown as a keyhole instead.
    turn_radius_margin_min: float = 1.2
    slow_turn_deg: float = 20.0  # turns at least this sharp are flown at V_maneu, gentler ones at cruise
    # The turn rate fed forward is the path's mean curvature over the next turn_lead_s (at the desired
    # speed): a ramp of the rate, centred half of it ahead of each change of curvature, since the heading
    # reference (10 deg/s^2) and the hull (Nomoto T = 1.5 s) need about 1.5 s to change the turn rate.
    turn_lead_s: float = 3.0
    # Drift compensation on the planned path (ALOS with the drift held in the earth frame): the
    # integral gain k (1/s^2) of the drift estimate, d' = k e (delta / R) n on the lines, 0 to turn it
    # off; its bound (m/s); and the largest crab angle it may command (deg).
    drift_gain: float = 0.01
    drift_max_mps: float = 1.0
    crab_max_deg: float = 30.0

    def __post_init__(self) -> None:
        positive = {
            "min_radius_m": self.min_radius_m,
            "v_cruise_mps": self.v_cruise_mps,
            "v_maneuver_mps": self.v_maneuver_mps,
            "accel_mps2": self.accel_mps2,
            "decel_mps2": self.decel_mps2,
        }
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"LosParams.{name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.radius_gain) and self.radius_gain > 1.0):
            # With k_R <= 1 the circle stops meeting the path once k_R |e| > R_min.
            raise ValueError(f"LosParams.radius_gain must be > 1, got {self.radius_gain!r}")
        if not (math.isfinite(self.turn_radius_margin) and 1.0 <= self.turn_radius_margin <= 5.0):
            raise ValueError(f"LosParams.turn_radius_margin must be in [1, 5], got {self.turn_radius_margin!r}")
        if not (math.isfinite(self.turn_radius_margin_min) and 1.0 <= self.turn_radius_margin_min <= 5.0):
            raise ValueError(f"LosParams.turn_radius_margin_min must be in [1, 5], got {self.turn_radius_margin_min!r}")
        if not (math.isfinite(self.turn_lead_s) and 0.0 <= self.turn_lead_s <= 10.0):
            raise ValueError(f"LosParams.turn_lead_s must be in [0, 10], got {self.turn_lead_s!r}")
        if not (math.isfinite(self.drift_gain) and 0.0 <= self.drift_gain <= 1.0):
            raise ValueError(f"LosParams.drift_gain must be in [0, 1] 1/s^2, got {self.drift_gain!r}")
        if not (math.isfinite(self.drift_max_mps) and 0.0 <= self.drift_max_mps <= 3.0):
            raise ValueError(f"LosParams.drift_max_mps must be in [0, 3], got {self.drift_max_mps!r}")
        if not (math.isfinite(self.crab_max_deg) and 0.0 <= self.crab_max_deg <= 60.0):
            raise ValueError(f"LosParams.crab_max_deg must be in [0, 60], got {self.crab_max_deg!r}")
        if not (math.isfinite(self.slow_turn_deg) and 0.0 <= self.slow_turn_deg <= 180.0):
            raise ValueError(f"LosParams.slow_turn_deg must be in [0, 180], got {self.slow_turn_deg!r}")


@dataclass(frozen=True, slots=True)
class GuidanceState:
    """Which segment is tracked: from (start_x, start_y) to ``path.waypoints[segment]``.

    ``v_start`` is the desired speed when that segment was entered (the start of its
    acceleration branch).  When ``complete`` the last segment stays the reference.
    """

    segment: int
    start_x: float
    start_y: float
    v_start: float
    complete: bool


class GuidanceOutput(Record):
    """Desired state for the controllers, and the geometry it came from.

    ``tangent`` is the unit vector of the segment, so ``xbar_dot = vx*tx + vy*ty``.
    ``waypoint_reached`` is the index of the (last) waypoint reached on this step.  On a planned
    path (``path_los_step``) ``segment`` is the waypoint the boat heads for, ``element`` the path
    element tracked and ``curvature`` its signed curvature (1/m, > 0 turning left); on the
    polyline ``element`` is -1 and ``curvature`` 0.  ``crab`` (rad, > 0 heading right of the
    path) is the angle ``psi_d`` turns into the drift estimate ``drift`` (east, north; m/s); 0 on
    the polyline.
    """

    _fields = ("psi_d", "surge_speed_d", "surge_accel_d", "along_track_m", "cross_track_m", "segment", "segment_length_m", "path_angle", "tangent", "lookahead_m", "waypoint_reached", "complete", "curvature", "element", "crab", "drift")
    psi_d: Final[float]
    surge_speed_d: Final[float]
    surge_accel_d: Final[float]
    along_track_m: Final[float]
    cross_track_m: Final[float]
    segment: Final[int]
    segment_length_m: Final[float]
    path_angle: Final[float]
    tangent: Final[tuple[float, float]]
    lookahead_m: Final[float]
    waypoint_reached: Final[int | None]
    complete: Final[bool]
    curvature: Final[float]
    element: Final[int]
    crab: Final[float]
    drift: Final[tuple[float, float]]

    def __init__(
        self, psi_d: float, surge_speed_d: float, surge_accel_d: float, along_track_m: float, cross_track_m: float,
        segment: int, segment_length_m: float, path_angle: float, tangent: tuple[float, float], lookahead_m: float,
        waypoint_reached: int | None, complete: bool, curvature: float = 0.0, element: int = -1, crab: float = 0.0,
        drift: tuple[float, float] = (0.0, 0.0),
    ) -> None:
        self.psi_d = psi_d
        self.surge_speed_d = surge_speed_d
        self.surge_accel_d = surge_accel_d
        self.along_track_m = along_track_m
        self.cross_track_m = cross_track_m
        self.segment = segment
        self.segment_length_m = segment_length_m
        self.path_angle = path_angle
        self.tangent = tangent
        self.lookahead_m = lookahead_m
        self.waypoint_reached = waypoint_reached
        self.complete = complete
        self.curvature = curvature
        self.element = element
        self.crab = crab
        self.drift = drift


def start_guidance(path: LocalPath, x: float, y: float, v_now: float) -> GuidanceState:
    """Start tracking ``path`` from the boat's position (x, y) moving at ``v_now`` m/s."""
    if not path.waypoints:
        raise ValueError("the path has no waypoints")
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"start position ({x!r}, {y!r}) is not finite")
    v = v_now if math.isfinite(v_now) and v_now > 0.0 else 0.0
    return GuidanceState(segment=0, start_x=x, start_y=y, v_start=v, complete=False)


def _speed_profile(
    xbar: float, length: float, v_start: float, v_cruise: float, v_maneu: float,
    accel: float, decel: float, floor: bool, short_m: float = 0.0,
) -> tuple[float, float]:
    """Fig. 4-3: (v_d, a_d) at along-track ``xbar`` of a segment of ``length``.

    Mid-route (``floor``) the deceleration reaches V_maneu ``short_m`` before the
    waypoint, at the circle of acceptance where the turn begins, not at its centre.
    """
    if floor:
        length -= short_m
    v = v_cruise
    a_d = 0.0
    v_acc = math.sqrt(v_start * v_start + 2.0 * accel * xbar) if xbar > 0.0 else v_start
    if v_acc < v:
        v, a_d = v_acc, accel
    v_dec_sq = v_maneu * v_maneu + 2.0 * decel * (length - xbar)
    if floor and v_dec_sq < v_maneu * v_maneu:
        v_dec, dec_slope = v_maneu, 0.0  # overshoot mid-route: hold V_maneu
    elif v_dec_sq > 0.0:
        v_dec, dec_slope = math.sqrt(v_dec_sq), -decel
    else:
        v_dec, dec_slope = 0.0, 0.0  # past the final stop point
    if v_dec < v:
        v, a_d = v_dec, dec_slope
    return v, a_d


def los_step(
    state: GuidanceState, path: LocalPath, x: float, y: float, params: LosParams
) -> tuple[GuidanceState, GuidanceOutput]:
    """One guidance update at boat position (x, y): segment switching, LOS heading, speed profile."""
    wps = path.waypoints
    last = len(wps) - 1
    seg = state.segment
    sx = state.start_x
    sy = state.start_y
    v_start = state.v_start
    complete = state.complete
    reached: int | None = None
    carry: float | None = None  # desired speed at a switch, the next segment's v_start

    while True:
        wp = wps[seg]
        v_cruise = wp.cruise_speed_mps if wp.cruise_speed_mps is not None else params.v_cruise_mps
        v_maneu = params.v_maneuver_mps if params.v_maneuver_mps < v_cruise else v_cruise
        if carry is not None:
            v_start = carry if carry > v_maneu else v_maneu
            carry = None
        dx = wp.x - sx
        dy = wp.y - sy
        length = math.hypot(dx, dy)
        if length < MIN_SEGMENT_LENGTH_M:
            if complete:
                return _complete_degenerate(state, path, x, y, params, reached)
            reached = seg
            if seg == last:
                complete = True
                state = GuidanceState(seg, sx, sy, v_start, True)
                return _complete_degenerate(state, path, x, y, params, reached)
            carry = v_start
            sx, sy = wp.x, wp.y
            seg += 1
            continue
        tx = dx / length
        ty = dy / length
        px = x - sx
        py = y - sy
        xbar = px * tx + py * ty
        e = tx * py - ty * px  # > 0: boat left of the path direction
        if complete:
            break
        if math.hypot(x - wp.x, y - wp.y) <= wp.acceptance_radius_m or (
            params.switch_on_passing and xbar >= length
        ):
            reached = seg
            if seg == last:
                complete = True
                break
            carry, _ = _speed_profile(
                xbar, length, v_start, v_cruise, v_maneu, params.accel_mps2, params.decel_mps2, True,
                wp.acceptance_radius_m,
            )
            sx, sy = wp.x, wp.y
            seg += 1
            continue
        break

    radius = params.radius_gain * abs(e)
    if radius < params.min_radius_m:
        radius = params.min_radius_m
    delta_sq = radius * radius - e * e
    delta = math.sqrt(delta_sq) if delta_sq > 0.0 else 0.0
    alpha = math.atan2(ty, tx)
    psi_d = wrap_pi(alpha + math.atan2(-e, delta))
    v_d, a_d = _speed_profile(
        xbar, length, v_start, v_cruise, v_maneu, params.accel_mps2, params.decel_mps2,
        not complete, wps[seg].acceptance_radius_m if seg != last else 0.0,
    )
    if seg != state.segment or complete != state.complete:
        state = GuidanceState(seg, sx, sy, v_start, complete)
    return state, GuidanceOutput(
        psi_d=psi_d,
        surge_speed_d=v_d,
        surge_accel_d=a_d,
        along_track_m=xbar,
        cross_track_m=e,
        segment=seg,
        segment_length_m=length,
        path_angle=alpha,
        tangent=(tx, ty),
        lookahead_m=delta,
        waypoint_reached=reached,
        complete=complete,
    )


def _complete_degenerate(
    state: GuidanceState, path: LocalPath, x: float, y: float, params: LosParams, reached: int | None
) -> tuple[GuidanceState, GuidanceOutput]:
    """Completed on a last segment shorter than 1 m: steer along the last real leg of the path
    (or hold east if there is none) and stop; rare, so not optimised."""
    wps = path.waypoints
    end = wps[-1]
    ax, ay = state.start_x, state.start_y
    for k in range(len(wps) - 1, 0, -1):
        if math.hypot(wps[k].x - wps[k - 1].x, wps[k].y - wps[k - 1].y) >= MIN_SEGMENT_LENGTH_M:
            ax, ay = wps[k - 1].x, wps[k - 1].y
            end = wps[k]
            break
    dx = end.x - ax
    dy = end.y - ay
    length = math.hypot(dx, dy)
    if length >= MIN_SEGMENT_LENGTH_M:
        tx, ty = dx / length, dy / length
    else:
        tx, ty, length = 1.0, 0.0, 0.0
        ax, ay = end.x, end.y
    px = x - ax
    py = y - ay
    xbar = px * tx + py * ty
    e = tx * py - ty * px
    radius = max(params.min_radius_m, params.radius_gain * abs(e))
    delta = math.sqrt(max(radius * radius - e * e, 0.0))
    alpha = math.atan2(ty, tx)
    v_cruise = end.cruise_speed_mps if end.cruise_speed_mps is not None else params.v_cruise_mps
    v_maneu = min(params.v_maneuver_mps, v_cruise)
    v_d, a_d = _speed_profile(
        xbar, length, state.v_start, v_cruise, v_maneu, params.accel_mps2, params.decel_mps2, False
    )
    if length == 0.0:
        v_d, a_d = 0.0, 0.0
    return state, GuidanceOutput(
        psi_d=wrap_pi(alpha + math.atan2(-e, delta)),
        surge_speed_d=v_d,
        surge_accel_d=a_d,
        along_track_m=xbar,
        cross_track_m=e,
        segment=state.segment,
        segment_length_m=length,
        path_angle=alpha,
        tangent=(tx, ty),
        lookahead_m=delta,
        waypoint_reached=reached,
        complete=True,
    )


# ----------------------------------------------------------------------------------------------
# LOS on a planned path (supervisor.path_planner): lines and arcs


class PathState(Record):
    """Tracking a planned path: the element followed, the next waypoint to reach (its index in
    the mission; ``len(waypoints)`` once all are), the desired speed when the element was
    entered, whether the mission is complete, and the drift estimate (east, north; m/s): the
    velocity over ground the current and the wind add across the path, which the heading crabs
    against.  (A record: one is built each tick the path is followed.)"""

    _fields = ("plan", "element", "next_waypoint", "v_start", "complete", "drift")
    plan: Final[PlannedPath]
    element: Final[int]
    next_waypoint: Final[int]
    v_start: Final[float]
    complete: Final[bool]
    drift: Final[tuple[float, float]]

    def __init__(self, plan: PlannedPath, element: int, next_waypoint: int, v_start: float, complete: bool,
                 drift: tuple[float, float] = (0.0, 0.0)) -> None:
        self.plan = plan
        self.element = element
        self.next_waypoint = next_waypoint
        self.v_start = v_start
        self.complete = complete
        self.drift = drift

    @property
    def segment(self) -> int:
        """The waypoint the boat heads for (the last one once complete): the polyline's segment."""
        return min(self.next_waypoint, len(self.plan.waypoints) - 1)

    @property
    def start_x(self) -> float:
        """Where the polyline leg to ``segment`` starts: the previous waypoint, or the plan's start."""
        k = self.segment
        return self.plan.start[0] if k <= self.plan.first_waypoint else self.plan.waypoints[k - 1].x

    @property
    def start_y(self) -> float:
        k = self.segment
        return self.plan.start[1] if k <= self.plan.first_waypoint else self.plan.waypoints[k - 1].y


def start_path_guidance(
    plan: PlannedPath, v_now: float, drift: tuple[float, float] = (0.0, 0.0)
) -> PathState:
    """Start following ``plan`` at its first element, the boat moving at ``v_now`` m/s, with the
    drift estimate ``drift`` (carried over from the guidance it replaces, else zero)."""
    v = v_now if math.isfinite(v_now) and v_now > 0.0 else 0.0
    dx, dy = drift
    if not (math.isfinite(dx) and math.isfinite(dy)):
        dx = dy = 0.0
    return PathState(plan, 0, plan.first_waypoint, v, False, (dx, dy))


def path_los_step(
    state: PathState, x: float, y: float, params: LosParams, dt: float = 0.0
) -> tuple[PathState, GuidanceOutput]:
    """One guidance update on a planned path at boat position (x, y), ``dt`` s after the last.

    Element switching: the next element once the along-track position passes the element's
    length (``project``).  Waypoints: reached inside the next waypoint's circle of acceptance, or on
    passing its mark (``supervisor.path_planner``); complete after the last.  Heading: the LOS law of
    the polyline, ``psi_d = chi + atan2(-e, delta)``, with chi the path's direction at the boat's
    projection (on an arc, the tangent there), less the crab angle against the drift estimate.
    Speed: Fig. 4-3 on each line, decelerating to the
    next turn's speed at its wheel-over point; an arc's own speed on it.  After the last waypoint
    the last line continues, decelerating to rest, as on the polyline.  ``curvature`` is the path's
    mean curvature over the next ``turn_lead_s`` at the desired speed (fed forward as a turn rate
    to the heading reference: a ramp into and out of each arc).
    """
    plan = state.plan
    els = plan.elements
    wps = plan.waypoints
    last_el = len(els) - 1
    last_wp = len(wps) - 1
    i = state.element
    nxt = state.next_waypoint
    v_start = state.v_start
    complete = state.complete
    reached: int | None = None
    while True:
        el = els[i]
        s, e, chi = project(el, x, y)
        if not complete:
            while nxt <= last_wp:
                w = wps[nxt]
                if math.hypot(x - w.x, y - w.y) > w.acceptance_radius_m:
                    break
                reached = nxt
                nxt += 1
            for ms, k in el.marks:
                if k >= nxt and s >= ms:
                    reached = k
                    nxt = k + 1
            if nxt > last_wp:
                complete = True
                if i != last_el:  # (the last circle entered early): the stop is on the last line
                    v_start = _element_speed(el, s, v_start, els, i, params)[0]
                    i = last_el
                    continue
        if s >= el.length and i < last_el:
            v_start = _element_speed(el, s, v_start, els, i, params)[0]
            i += 1
            continue
        break
    v_d, a_d = _element_speed(el, s, v_start, els, i, params, stop=complete or i == last_el)
    radius = params.radius_gain * abs(e)
    if radius < params.min_radius_m:
        radius = params.min_radius_m
    delta_sq = radius * radius - e * e
    delta = math.sqrt(delta_sq) if delta_sq > 0.0 else 0.0
    # Drift compensation: crab into the drift across the path, asin(d.n / U); the estimate d
    # integrates the cross-track error along the path's left normal n on the lines past their first
    # 2 R_min, where a steady offset is the drift's (on an arc, and settling from it, the boat's lag
    # in the turn would wind it up).
    drift_x, drift_y = state.drift
    n_x = -math.sin(chi)
    n_y = math.cos(chi)
    crab = 0.0
    if params.drift_gain > 0.0:
        u = v_d if v_d > _DRIFT_MIN_SPEED_MPS else _DRIFT_MIN_SPEED_MPS
        sin_crab = (drift_x * n_x + drift_y * n_y) / u
        sin_max = math.sin(params.crab_max_deg * RAD_PER_DEG)
        crab = math.asin(sin_max if sin_crab > sin_max else -sin_max if sin_crab < -sin_max else sin_crab)
        if (el.kind == "line" and s > 2.0 * params.min_radius_m and not complete and dt > 0.0
                and finite(e)):
            gain = params.drift_gain * dt * e * delta / radius
            drift_x += gain * n_x
            drift_y += gain * n_y
            size = math.hypot(drift_x, drift_y)
            if size > params.drift_max_mps:
                drift_x *= params.drift_max_mps / size
                drift_y *= params.drift_max_mps / size
    psi_d = wrap_pi(chi + math.atan2(-e, delta) - crab)
    # The curvature fed forward: its mean over the next turn_lead_s at the desired speed (a ramp).
    window = params.turn_lead_s * v_d
    kappa = 0.0
    if window > 0.0:
        j = i
        lo = s if s > 0.0 else 0.0
        hi = s + window
        while True:
            e_j = els[j]
            top = hi if hi < e_j.length or j == last_el else e_j.length
            if e_j.kind == "arc" and top > lo:
                kappa += (top - lo) * e_j.turn / e_j.radius
            if hi <= e_j.length or j == last_el:
                break
            hi -= e_j.length
            lo = 0.0
            j += 1
        kappa /= window
    elif el.kind == "arc":
        kappa = el.turn / el.radius
    if (i != state.element or nxt != state.next_waypoint or complete != state.complete
            or drift_x != state.drift[0] or drift_y != state.drift[1]):
        state = PathState(plan, i, nxt, v_start, complete, (drift_x, drift_y))
    return state, GuidanceOutput(
        psi_d=psi_d,
        surge_speed_d=v_d,
        surge_accel_d=a_d,
        along_track_m=s,
        cross_track_m=e,
        segment=nxt if nxt <= last_wp else last_wp,
        segment_length_m=el.length,
        path_angle=wrap_pi(chi),
        tangent=(math.cos(chi), math.sin(chi)),
        lookahead_m=delta,
        waypoint_reached=reached,
        complete=complete,
        curvature=kappa,
        element=i,
        crab=crab,
        drift=(drift_x, drift_y),
    )


def _element_speed(
    el: PathElement, s: float, v_start: float, els: tuple[PathElement, ...], i: int, params: LosParams,
    stop: bool = False,
) -> tuple[float, float]:
    """(v_d, a_d) on element i: an arc's speed; on a line, Fig. 4-3 from ``v_start`` to the next
    arc's speed at the line's end, or (``stop``, the last line) to rest beyond its end."""
    if el.kind == "arc":
        return (el.v_turn if el.v_turn is not None else params.v_maneuver_mps), 0.0
    v_cruise = el.v_cruise
    if stop:
        v_end = params.v_maneuver_mps if params.v_maneuver_mps < v_cruise else v_cruise
        return _speed_profile(s, el.length, v_start, v_cruise, v_end, params.accel_mps2, params.decel_mps2, False)
    nxt = els[i + 1] if i + 1 < len(els) else None
    v_end = nxt.v_turn if nxt is not None and nxt.v_turn is not None else v_cruise
    if v_end > v_cruise:
        v_end = v_cruise
    return _speed_profile(s, el.length, v_start, v_cruise, v_end, params.accel_mps2, params.decel_mps2, True)
