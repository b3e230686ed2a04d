"""Run metrics against the simulator's truth: tracking, observers, initial heading, loop cost.

Only the simulation harness uses this (the core never sees the truth).

* Tracking metrics are taken while the chart is in Tracking, on the route's legs
  (from waypoint 0 on; the approach from where the initial-heading leg ended to
  waypoint 0 is often a U-turn and is reported on its own): the cross-track
  error of the TRUE position from the active segment's line, the heading error
  of the TRUE heading from the psi_d the heading SMC tracks (the reference
  model's output), and the surge-speed error of the TRUE speed along the segment
  from the desired profile.  The raw LOS angle's error is kept beside it.
* On a planned path (``supervisor.guidance.turns = "fillet"``) also, over the same ticks: the
  distance of the TRUE position from the planned path (the nearest of the active element and its
  neighbours), the largest excursion outside a planned turn (on its arcs, and on the first 2R of
  the line after it: the boat swinging wide onto the next leg), and the surge-speed error on the
  lines only (the straight legs).  The polyline fields stay as they were.
* Observer metrics are taken from the start of the initial-heading leg (when the
  boat moves) for X, Y, X', Y', and from the moment the initial heading is known
  for psi and psi'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.signals import wrap_pi
from hil.core.runtime import Core
from hil.sim.world import Truth
from supervisor.guidance import GuidanceOutput, PathState
from supervisor.path_planner import distance_to, project
from supervisor.supervisor import MOVING_STATES


def _rms(sum_sq: float, n: int) -> float | None:
    return round(math.sqrt(sum_sq / n), 6) if n else None


@dataclass
class _ObserverErrors:
    pos_sq: float = 0.0
    vel_sq: float = 0.0
    n_xy: int = 0
    psi_sq: float = 0.0
    r_sq: float = 0.0
    n_psi: int = 0
    vel_peak: float = 0.0


@dataclass
class RunMetrics:
    xte_sq: float = 0.0
    xte_max: float = 0.0
    hdg_sq: float = 0.0
    los_sq: float = 0.0
    speed_sq: float = 0.0
    n_track: int = 0
    observers: dict[str, _ObserverErrors] = field(default_factory=dict)
    leg_start_true_psi: float | None = None
    estimated_leg_psi0: float | None = None
    waypoints_reached: int = 0
    approach_xte_max: float = 0.0
    approach_hdg_sq: float = 0.0
    n_approach: int = 0
    path_sq: float = 0.0
    path_max: float = 0.0
    n_path: int = 0
    overshoot_max: float = 0.0
    straight_speed_sq: float = 0.0
    n_straight: int = 0

    def update(self, core: Core, truth: Truth) -> None:
        out = core.state.output
        if out is None:
            return
        state = out.state
        if state == "InitialHeading" and self.leg_start_true_psi is None:
            self.leg_start_true_psi = truth.psi
        if out.initial_psi_offset is not None:
            self.estimated_leg_psi0 = out.initial_psi_offset  # psi at the leg's start (psi_rel = 0 there)
        g = out.guidance
        # waypoint_reached is the index of the LAST waypoint reached on the step (several may be, in
        # order: repeated waypoints, circles that overlap, marks passed at once): count by index.
        reached = g.waypoint_reached if g is not None else None
        if reached is not None and reached >= self.waypoints_reached:
            self.waypoints_reached = reached + 1
        # Segment 0 is the approach from where the initial-heading leg ended to waypoint 0 (often a
        # U-turn); the route's legs start at waypoint 0.  The approach is reported on its own.
        psi_d = out.psi_d
        if state == "Tracking" and g is not None and psi_d is not None and not g.complete:
            self._score_tracking(core, truth, g, psi_d)
        moving = state in MOVING_STATES
        heading_known = core.heading.known
        shifting = out.initial_psi_offset is not None
        score_psi = moving and heading_known and state != "InitialHeading" and not shifting
        observers = self.observers
        for name, est in core.state.estimates.items():
            errs = observers.get(name)
            if errs is None:  # (not setdefault: that would build an _ObserverErrors every tick)
                errs = observers[name] = _ObserverErrors()
            if moving:
                positions, rates = est.positions, est.rates
                ex, ey = positions[0] - truth.x, positions[1] - truth.y
                evx, evy = rates[0] - truth.vx, rates[1] - truth.vy
                errs.pos_sq += ex * ex + ey * ey
                ev2 = evx * evx + evy * evy
                errs.vel_sq += ev2
                speed_error = math.sqrt(ev2)
                if speed_error > errs.vel_peak:  # max(errs.vel_peak, speed_error)
                    errs.vel_peak = speed_error
                errs.n_xy += 1
            # psi is scored from the tick after the initial heading is applied: on that tick the estimate
            # is still the one from before the shift (the core shifts the observers after the supervisor).
            if score_psi:
                ep = wrap_pi(est.positions[2] - truth.psi)
                er = est.rates[2] - truth.r
                errs.psi_sq += ep * ep
                errs.r_sq += er * er
                errs.n_psi += 1

    def _score_tracking(self, core: Core, truth: Truth, g: GuidanceOutput, psi_d: float) -> None:
        """One tick in Tracking: the approach leg (segment 0) apart, then the route's errors."""
        if g.segment == 0:
            self.approach_xte_max = max(self.approach_xte_max, abs(g.cross_track_m))
            e = wrap_pi(truth.psi - psi_d)
            self.approach_hdg_sq += e * e
            self.n_approach += 1
            return
        gs = core.supervisor._guidance
        assert gs is not None
        if isinstance(gs, PathState):
            tx, ty = self._path_sample(gs, g.element, truth)
        else:
            tx, ty = g.tangent
        dx, dy = truth.x - gs.start_x, truth.y - gs.start_y
        xte = tx * dy - ty * dx
        self.xte_sq += xte * xte
        if abs(xte) > self.xte_max:  # max(self.xte_max, abs(xte))
            self.xte_max = abs(xte)
        e = wrap_pi(truth.psi - psi_d)
        self.hdg_sq += e * e
        e_los = wrap_pi(truth.psi - g.psi_d)
        self.los_sq += e_los * e_los
        if core.cfg.supervisor.surge_speed_source == "along_track":
            sp = truth.vx * tx + truth.vy * ty - g.surge_speed_d
        else:
            sp = truth.vx * math.cos(truth.psi) + truth.vy * math.sin(truth.psi) - g.surge_speed_d
        self.speed_sq += sp * sp
        self.n_track += 1
        if isinstance(gs, PathState) and gs.plan.elements[g.element].kind == "line":
            self.straight_speed_sq += sp * sp
            self.n_straight += 1

    def _path_sample(self, gs: PathState, i: int, truth: Truth) -> tuple[float, float]:
        """Score the distance from the planned path and the turn overshoot; return the unit vector of
        the polyline leg the boat is on (previous waypoint -> the one it heads for)."""
        els = gs.plan.elements
        el = els[i]
        dist = distance_to(el, truth.x, truth.y)
        for j in (i - 1, i + 1):
            if 0 <= j < len(els):
                d = distance_to(els[j], truth.x, truth.y)
                if d < dist:
                    dist = d
        self.path_sq += dist * dist
        self.n_path += 1
        if dist > self.path_max:
            self.path_max = dist
        s, e, _ = project(el, truth.x, truth.y)
        outside = 0.0
        if el.kind == "arc":
            outside = -el.turn * e  # outward from the arc's centre
        elif el.after_turn and i > 0 and s <= 2.0 * els[i - 1].radius:
            outside = -el.after_turn * e  # swinging wide onto the leg after the turn
        if outside > self.overshoot_max:
            self.overshoot_max = outside
        w = gs.plan.waypoints[gs.segment]
        lx, ly = w.x - gs.start_x, w.y - gs.start_y
        length = math.hypot(lx, ly)
        return (lx / length, ly / length) if length > 0.0 else (1.0, 0.0)  # (a leg of zero length: no line)

    def summary(self) -> dict[str, object]:
        init: dict[str, float | None] = {"true_deg": None, "estimated_deg": None, "error_deg": None}
        if self.leg_start_true_psi is not None:
            init["true_deg"] = round(math.degrees(self.leg_start_true_psi), 4)
        if self.estimated_leg_psi0 is not None and self.leg_start_true_psi is not None:
            init["estimated_deg"] = round(math.degrees(wrap_pi(self.estimated_leg_psi0)), 4)
            init["error_deg"] = round(math.degrees(wrap_pi(self.estimated_leg_psi0 - self.leg_start_true_psi)), 4)
        n = self.n_track
        tracking = {
            "cross_track_rms_m": _rms(self.xte_sq, n),
            "cross_track_max_m": round(self.xte_max, 6) if n else None,
            "heading_error_rms_deg": round(math.degrees(math.sqrt(self.hdg_sq / n)), 6) if n else None,
            "heading_error_vs_los_rms_deg": round(math.degrees(math.sqrt(self.los_sq / n)), 6) if n else None,
            "surge_speed_error_rms_mps": _rms(self.speed_sq, n),
            "samples": n,
            "path_cross_track_rms_m": _rms(self.path_sq, self.n_path),
            "path_cross_track_max_m": round(self.path_max, 6) if self.n_path else None,
            "turn_overshoot_max_m": round(self.overshoot_max, 6) if self.n_path else None,
            "surge_speed_error_straight_rms_mps": _rms(self.straight_speed_sq, self.n_straight),
            "approach_cross_track_max_m": round(self.approach_xte_max, 6),
            "approach_heading_error_rms_deg": round(math.degrees(math.sqrt(self.approach_hdg_sq / self.n_approach)), 6)
            if self.n_approach
            else None,
        }
        observers = {}
        for name, e in self.observers.items():
            observers[name] = {
                "position_rmse_m": _rms(e.pos_sq, e.n_xy),
                "velocity_rmse_mps": _rms(e.vel_sq, e.n_xy),
                "velocity_peak_mps": round(e.vel_peak, 6),
                "heading_rmse_deg": round(math.degrees(math.sqrt(e.psi_sq / e.n_psi)), 6) if e.n_psi else None,
                "yaw_rate_rmse_dps": round(math.degrees(math.sqrt(e.r_sq / e.n_psi)), 6) if e.n_psi else None,
            }
        return {"initial_heading": init, "tracking": tracking, "observers": observers}
