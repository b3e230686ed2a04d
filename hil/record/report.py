"""``hil report LOG -o DIR``: the figures of a run, ``summary.json`` and ``index.html``, from its field log.

The log (``hil.record.field_log``) is streamed once, tick by tick (a tick is its
``/tick`` message and everything recorded until the next one), and every
signal is decimated while it streams (``hil.record.log_stream.Envelope``: the minimum
and maximum of each bucket of samples, at most ``--max-points`` points a
series), so memory stays flat from a one-minute to a one-hour log.  The
statistics in ``summary.json`` are computed on every sample, not on the
decimated series.

Figures (PNG, matplotlib's Agg canvas; Okabe-Ito colours, each series also
with its own line style and marker so the figures read in grey):

* ``trajectory.png``: the true track (``/truth``, simulation only), the GPS
  fixes (``/gps/fix``), each observer's estimate, the mission's waypoints with
  their circles of acceptance (Fig. 4-2) and the geofence;
* ``initial_heading.png`` (Fig. 4-1): the leg's fixes relative to its start
  while the chart was in InitialHeading, those the fit used (fast enough), the
  total-least-squares line (refitted with ``supervisor.initial_heading`` on the
  reconstructed fixes and checked against ``/events/heading_fit``), the fitted
  course and the initial heading, with the true heading when there is one;
* ``surge_speed.png`` (Fig. 4-3): the desired surge speed and the speed the
  surge SMC controls (``/control``), and the true speed along the heading;
* ``observer_x.png``, ``observer_y.png``, ``observer_psi.png``,
  ``observer_x_rate.png``, ``observer_y_rate.png``, ``observer_psi_rate.png``
  (Figs. 4-6 to 4-11): measured (X, Y: the GPS fixes; X', Y': their finite
  differences; psi: the heading reference psi_rel + psi_0 the observers are fed;
  psi': its rate), true and estimated by every observer in the log, and each
  estimate's error against the truth (against the measurement without truth);
* ``actuators.png``: the servo-amplifier voltages (+-10 V) and the throttle and
  steering angles with their setpoints (and the simulator's true angles);
* ``tracking.png``: the cross-track error and the heading error against psi_d;
* ``timeline.png``: the chart's states over time, operator actions, failsafes,
  faults and the recorder's own errors.

``summary.json``: what the run was (``/run``), its duration and ticks, time in
each chart state and the transitions, the initial heading, tracking statistics
(as ``hil.sim.metrics`` computes them in the run: against the truth when the log has
it; the controllers' own view from the estimates always), each observer's errors
(against the truth, and against the measurements), events, and the log's
statistics (size, complete or cut short, messages per topic).  ``index.html``
shows the figures with their captions (static HTML, no external assets).
"""

from __future__ import annotations

import argparse
import gc
import html
import json
import math
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from common.signals import wrap_pi
from hil.record.log_reader import LogIntegrity, LogMessage, LogReadError
from hil.record.log_stream import (
    DEFAULT_MAX_POINTS,
    Envelope,
    LogExtent,
    OutputDirError,
    Stride,
    as_float,
    break_gaps,
    prepare_output_dir,
    scan_extent,
    stream,
)
from supervisor.initial_heading import HeadingFit, HeadingFitGate, fit_heading
from supervisor.mission import LocalPath, Mission, MissionError, parse_plan
from supervisor.supervisor import MOVING_STATES  # the states in which the boat is under way

EXIT_OK, EXIT_BAD_INPUT = 0, 2
HEADER_TOPICS = ("/run", "/config", "/mission")
EVENTS_KEPT = 1000  # per kind, for the timeline and summary.json (all are counted)
STATE_SEGMENTS_KEPT = 20000
DEG = 180.0 / math.pi

# Okabe & Ito (2008), colour-blind safe.
BLACK, ORANGE, SKY, GREEN, YELLOW, BLUE, VERMILLION, PURPLE = (
    "#000000", "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7")
# Matplotlib line properties (keyword arguments of Axes.plot).
TRUTH_STYLE: dict[str, Any] = {"color": BLACK, "linestyle": "-", "linewidth": 1.1, "zorder": 5}
MEASURED_STYLE: dict[str, Any] = {"color": ORANGE, "linestyle": ":", "linewidth": 1.4, "marker": "o",
                                  "markersize": 3.5, "markerfacecolor": "none", "zorder": 2}
DESIRED_STYLE: dict[str, Any] = {"color": ORANGE, "linestyle": "-", "linewidth": 2.0}
_OBSERVER_LINES = ((BLUE, "--"), (VERMILLION, "-."), (GREEN, (0, (5, 1, 1, 1, 1, 1))), (PURPLE, (0, (3, 1))),
                   (SKY, (0, (1, 1))), ("#666666", (0, (6, 2))))
_OBSERVER_MARKERS = ("s", "^", "D", "v", "o", "x", "P", "*", "<", ">")
# 30 distinct (colour, line style, marker) combinations, one per observer; the first (the controllers'
# feed) is drawn over the others, which are translucent so a chattering estimate does not hide the rest.
OBSERVER_STYLES: tuple[dict[str, Any], ...] = tuple(
    {"color": c, "linestyle": ls, "linewidth": 1.2, "marker": _OBSERVER_MARKERS[i % len(_OBSERVER_MARKERS)],
     "markersize": 4.0, "zorder": 4 if i == 0 else 3, "alpha": 1.0 if i == 0 else 0.7}
    for i, (c, ls) in enumerate(_OBSERVER_LINES[k % len(_OBSERVER_LINES)] for k in range(30)))

STATE_STYLES = {  # chart state -> (colour, hatch)
    "Idle": ("#BBBBBB", ""), "Armed": (YELLOW, ".."), "InitialHeading": (SKY, "//"), "Tracking": (GREEN, ""),
    "Done": (BLUE, "\\\\"), "Recovery": (ORANGE, "xx"), "Safe": (VERMILLION, "++"),
}
OTHER_STATE_STYLES = ((PURPLE, "oo"), ("#888888", "--"), (SKY, "||"))

# The six observed quantities: key, label, unit, figure of the dissertation, file.
QUANTITIES = (
    ("x", "X", "m", "4-6", "observer_x.png"),
    ("y", "Y", "m", "4-7", "observer_y.png"),
    ("psi", "ψ", "deg", "4-8", "observer_psi.png"),
    ("x_rate", "X'", "m/s", "4-9", "observer_x_rate.png"),
    ("y_rate", "Y'", "m/s", "4-10", "observer_y_rate.png"),
    ("psi_rate", "ψ'", "deg/s", "4-11", "observer_psi_rate.png"),
)


class ReportError(ValueError):
    """The log holds nothing to report (no ticks): one line naming the file."""


# ------------------------------------------------------------------------------------------ statistics
@dataclass
class _Rms:
    """Streaming RMS and largest magnitude of a signal."""

    sum_sq: float = 0.0
    n: int = 0
    max_abs: float = 0.0

    def add(self, e: float) -> None:
        self.sum_sq += e * e
        self.n += 1
        if abs(e) > self.max_abs:
            self.max_abs = abs(e)

    def rms(self, scale: float = 1.0) -> float | None:
        return round(scale * math.sqrt(self.sum_sq / self.n), 6) if self.n else None

    def peak(self, scale: float = 1.0) -> float | None:
        return round(scale * self.max_abs, 6) if self.n else None


@dataclass
class _ObserverStats:
    pos: _Rms = field(default_factory=_Rms)  # |(ex, ey)| against truth, while moving
    vel: _Rms = field(default_factory=_Rms)
    psi: _Rms = field(default_factory=_Rms)  # once the initial heading is known, after the leg
    rate: _Rms = field(default_factory=_Rms)
    pos_gps: _Rms = field(default_factory=_Rms)  # against the GPS fix, at each fix, while moving
    psi_meas: _Rms = field(default_factory=_Rms)  # against the measured psi, same window as psi

    def as_dict(self, has_truth: bool) -> dict[str, Any]:
        out: dict[str, Any] = {
            "vs_measurements": {
                "position_rms_m": self.pos_gps.rms(), "position_samples": self.pos_gps.n,
                "heading_rms_deg": self.psi_meas.rms(DEG), "heading_samples": self.psi_meas.n,
            },
        }
        if has_truth:
            out.update({
                "position_rmse_m": self.pos.rms(), "velocity_rmse_mps": self.vel.rms(),
                "velocity_peak_mps": self.vel.peak(), "heading_rmse_deg": self.psi.rms(DEG),
                "yaw_rate_rmse_dps": self.rate.rms(DEG), "samples_xy": self.pos.n, "samples_psi": self.psi.n,
            })
        return out


@dataclass
class _EventList:
    kept: list[dict[str, Any]] = field(default_factory=list)
    count: int = 0

    def add(self, item: dict[str, Any]) -> None:
        self.count += 1
        if len(self.kept) < EVENTS_KEPT:
            self.kept.append(item)


# ------------------------------------------------------------------------------------------ collection
def planned_route(config: dict[str, Any], path: LocalPath) -> list[tuple[float, float]]:
    """The route's planned path from waypoint 0 (``supervisor.path_planner``; the approach from the
    boat's start is not in it), from a recorded mission and the recorded config's guidance and
    heading reference, sampled for drawing.  [] on the polyline, for a log recorded before the
    planner (its config says nothing of it: ``upgrade_config``), or a config that does not load."""
    from hil.core.config import upgrade_config
    from hil.core.configuration import build
    from hil.sim.config import SimConfig
    from supervisor.path_planner import plan_path
    from supervisor.supervisor import turn_limits

    if not path.waypoints:
        return []
    try:
        sup = build(SimConfig, upgrade_config(config), "/config").supervisor
        if sup.guidance.turns != "fillet":
            return []
        return plan_path(path.waypoints, turn_limits(sup)).points()
    except Exception:  # a config or mission this version cannot plan: no planned path drawn
        return []


class _Collector:
    """Everything the report needs, gathered tick by tick in bounded memory."""

    def __init__(self, max_points: int) -> None:
        self.max_points = max_points
        self.series: dict[str, Envelope] = {}
        self.tracks: dict[str, Stride] = {}
        self.counts: dict[str, int] = {}
        self.integrity = LogIntegrity()  # what the reading skipped, and whether it reached the footer
        self.header: dict[str, dict[str, Any]] = {}
        self.mission: Mission | None = None
        self.path: LocalPath | None = None
        self.mission_error: str | None = None
        self.origin: tuple[float, float] | None = None
        self.observers: list[str] = []
        self.obs_stats: dict[str, _ObserverStats] = {}
        self.has_truth = False
        # the loop
        self.ticks = 0
        self.first_t: float | None = None
        self.last_t = 0.0
        self.last_period = 0.0
        # the chart
        self.state: str | None = None
        self.state_time: dict[str, float] = {}
        self.state_segments: list[tuple[float, str]] = []
        self.state_segments_dropped = 0
        self.transitions = _EventList()
        self.failsafes = _EventList()
        self.operator = _EventList()
        self.faults = _EventList()
        self.log_errors = _EventList()
        self.last_health: dict[str, Any] | None = None
        # the initial-heading leg (the last one, if the run had several)
        self.leg: Stride | None = None
        self.leg_true_psi: float | None = None
        self.heading_fit: dict[str, Any] | None = None
        self.psi_offset: float | None = None
        # tracking
        self.trk = {k: _Rms() for k in ("xte", "hdg", "los", "speed", "est_xte", "est_hdg", "est_speed",
                                        "approach_xte", "approach_hdg")}
        # previous values for rates
        self._prev_fix: tuple[float, float, float] | None = None
        self._prev_psi_rel: float | None = None
        self._meas_psi_unwrapped: float | None = None
        self._truth_psi_unwrapped: float | None = None
        self._speed_source = "heading_axis"
        self._feed = "smo"
        self._gate = HeadingFitGate()

    # ------------------------------------------------------------------ helpers
    def s(self, name: str) -> Envelope:
        e = self.series.get(name)
        if e is None:
            e = self.series[name] = Envelope(self.max_points)
        return e

    def track(self, name: str) -> Stride:
        tr = self.tracks.get(name)
        if tr is None:
            tr = self.tracks[name] = Stride(self.max_points)
        return tr

    def local(self, x: float, y: float) -> tuple[float, float]:
        if self.origin is None:
            self.origin = (x, y)
        return x - self.origin[0], y - self.origin[1]

    def planned_path(self) -> list[tuple[float, float]]:
        """The route's planned path from waypoint 0 (``planned_route``)."""
        cfg = self.header.get("/config")
        if self.path is None or not isinstance(cfg, dict):
            return []
        return planned_route(cfg, self.path)

    # ------------------------------------------------------------------ header
    def add_header(self, m: LogMessage) -> None:
        self.header.setdefault(m.topic, m.payload)
        if m.topic == "/config" and isinstance(m.payload, dict):
            cfg = m.payload
            sup = cfg.get("supervisor", {}) if isinstance(cfg.get("supervisor"), dict) else {}
            self._speed_source = sup.get("surge_speed_source", self._speed_source)
            gate = sup.get("heading_fit_gate")
            if isinstance(gate, dict):
                try:
                    self._gate = HeadingFitGate(**gate)
                except TypeError:
                    pass
            obs = cfg.get("observers", {})
            if isinstance(obs, dict):
                self._feed = obs.get("feed_controllers", self._feed)
        elif (m.topic == "/mission" and isinstance(m.payload, dict) and m.payload.get("text")
              and self.mission is None):
            try:
                mission = parse_plan(m.payload["text"], f"/mission ({m.payload.get('source', '?')})")
            except MissionError as exc:
                self.mission_error = str(exc)
                return
            self.mission = mission
            self.path = mission.to_local(mission.projection())
            if self.path.waypoints and self.origin is None:
                self.origin = (self.path.waypoints[0].x, self.path.waypoints[0].y)

    # ------------------------------------------------------------------ one tick
    def add_tick(self, tick: dict[str, Any], msgs: list[LogMessage]) -> None:
        t = float(tick["t"])
        period = float(tick.get("period") or 0.0)
        if self.first_t is None:
            self.first_t = t
        self.ticks += 1
        self.last_t, self.last_period = t, period

        fixes: list[dict[str, Any]] = []
        estimates: dict[str, dict[str, Any]] = {}
        control: dict[str, Any] | None = None
        truth: dict[str, Any] | None = None
        for m in msgs:
            topic, p = m.topic, m.payload
            if topic == "/gps/fix":
                fixes.append(p)
            elif topic.startswith("/estimates/"):
                estimates[topic.removeprefix("/estimates/")] = p
            elif topic == "/control":
                control = p
            elif topic == "/truth":
                truth = p
            elif topic == "/events/heading_fit":
                self.heading_fit = p
                self.psi_offset = as_float(p.get("psi_offset"))
            elif topic == "/events/transition":
                self.transitions.add(p)
            elif topic == "/events/failsafe":
                self.failsafes.add(p)
            elif topic == "/events/operator":
                self.operator.add(p)
            elif topic == "/events/fault":
                self.faults.add(p)
            elif topic == "/events/log":
                self.log_errors.add(p)
            elif topic == "/health":
                self.last_health = p
            elif topic in HEADER_TOPICS:
                self.add_header(m)
        for name in estimates:
            if name not in self.obs_stats:  # the controllers' feed first: it is drawn over the others
                self.observers.insert(0 if name == self._feed else len(self.observers), name)
                self.obs_stats[name] = _ObserverStats()

        state_before = self.state
        state = control.get("state") if control else state_before
        changed = state != state_before
        if state is not None:
            self.state_time[state] = self.state_time.get(state, 0.0) + period
            if changed:
                if len(self.state_segments) < STATE_SEGMENTS_KEPT:
                    self.state_segments.append((t, state))
                else:
                    self.state_segments_dropped += 1
        self.state = state

        truth_xy = truth_psi = None
        if truth is not None:
            self.has_truth = True
            truth_xy = self._add_truth(t, truth)
            truth_psi = self._truth_psi_unwrapped
        meas_psi = self._add_heading_measurement(t, period, control, changed, truth_psi)
        self._add_fixes(t, fixes, estimates, state_before, state)
        if state == "InitialHeading" and state_before != "InitialHeading":
            self.leg_true_psi = float(truth["psi"]) if truth is not None else None
        ref_psi = truth_psi if truth_psi is not None else meas_psi
        for name, est in estimates.items():
            self._add_estimate(t, name, est, truth, truth_xy, ref_psi, meas_psi, fixes, state, control)
        if control is not None:
            self._add_control(t, control, truth, estimates.get(self._feed))

    def finish(self) -> None:
        """A log with transitions but no /control (no per-tick state): the states from the transitions."""
        kept = self.transitions.kept
        if self.state_segments or not kept or self.first_t is None:
            return
        self.state_segments = [(self.first_t, str(kept[0].get("from")))]
        self.state_segments += [(float(e.get("t", 0.0)), str(e.get("to"))) for e in kept]
        end = self.last_t + self.last_period
        for (t0, st), nxt in zip(self.state_segments, self.state_segments[1:] + [(end, "")]):
            self.state_time[st] = self.state_time.get(st, 0.0) + max(0.0, nxt[0] - t0)
        self.state = self.state_segments[-1][1]

    def _add_truth(self, t: float, truth: dict[str, Any]) -> tuple[float, float]:
        x, y = self.local(float(truth["x"]), float(truth["y"]))
        psi = float(truth["psi"])
        prev = self._truth_psi_unwrapped
        psi_u = psi if prev is None else prev + wrap_pi(psi - prev)
        self._truth_psi_unwrapped = psi_u
        self.track("truth").add(x, y)
        self.s("truth.x").add(t, x)
        self.s("truth.y").add(t, y)
        self.s("truth.psi").add(t, psi_u * DEG)
        self.s("truth.x_rate").add(t, as_float(truth.get("vx")))
        self.s("truth.y_rate").add(t, as_float(truth.get("vy")))
        r = as_float(truth.get("r"))
        self.s("truth.psi_rate").add(t, r * DEG if r is not None else None)
        vx, vy = as_float(truth.get("vx")), as_float(truth.get("vy"))
        if vx is not None and vy is not None:
            self.s("truth.surge").add(t, vx * math.cos(psi) + vy * math.sin(psi))
        self.s("truth.throttle_deg").add(t, as_float(truth.get("throttle_deg")))
        self.s("truth.steering_deg").add(t, as_float(truth.get("steering_deg")))
        return x, y

    def _add_heading_measurement(self, t: float, period: float, control: dict[str, Any] | None, changed: bool,
                                 truth_psi: float | None) -> float | None:
        """psi as the observers are fed it (psi_rel + psi_0 once known) and its rate."""
        if control is None:
            return None
        psi_rel = as_float(control.get("psi_rel"))
        if psi_rel is None:
            return None
        known = bool(control.get("psi_known"))
        if known and self.psi_offset is None:
            return None
        psi = psi_rel + (self.psi_offset if known and self.psi_offset is not None else 0.0)
        if truth_psi is not None:
            psi = truth_psi + wrap_pi(psi - truth_psi)
        elif self._meas_psi_unwrapped is not None:
            psi = self._meas_psi_unwrapped + wrap_pi(psi - self._meas_psi_unwrapped)
        self._meas_psi_unwrapped = psi
        self.s("meas.psi").add(t, psi * DEG)
        prev = self._prev_psi_rel
        self._prev_psi_rel = psi_rel
        if prev is not None and period > 0 and not changed and self.state != "Idle" and self.state != "Armed":
            self.s("meas.psi_rate").add(t, (psi_rel - prev) / period * DEG)
        return psi

    def _add_fixes(self, t: float, fixes: list[dict[str, Any]], estimates: dict[str, dict[str, Any]],
                   state_before: str | None, state: str | None) -> None:
        if state_before == "InitialHeading" and fixes:
            feed = estimates.get(self._feed)
            rates = feed.get("rates") if feed else None
            speed = math.hypot(rates[0], rates[1]) if rates else 0.0
            used = speed >= self._gate.min_speed_mps
            if self.leg is None:
                self.leg = Stride(self.max_points)
            for f in fixes:
                self.leg.add(t, float(f["x"]), float(f["y"]), used)
        elif state == "InitialHeading" and state_before != "InitialHeading":
            self.leg = None  # a new leg starts (the supervisor takes fixes from the next tick on)
        for f in fixes:
            fx, fy = float(f["x"]), float(f["y"])
            x, y = self.local(fx, fy)
            self.track("gps").add(x, y)
            self.s("meas.x").add(t, x)
            self.s("meas.y").add(t, y)
            prev = self._prev_fix
            if prev is not None and 0.0 < t - prev[0] <= 1.0:
                self.s("meas.x_rate").add(t, (fx - prev[1]) / (t - prev[0]))
                self.s("meas.y_rate").add(t, (fy - prev[2]) / (t - prev[0]))
            self._prev_fix = (t, fx, fy)

    def _add_estimate(self, t: float, name: str, est: dict[str, Any], truth: dict[str, Any] | None,
                      truth_xy: tuple[float, float] | None, ref_psi: float | None, meas_psi: float | None,
                      fixes: list[dict[str, Any]], state: str | None, control: dict[str, Any] | None) -> None:
        pos, rates = est.get("positions"), est.get("rates")
        if not pos or not rates or len(pos) < 3 or len(rates) < 3:
            return
        x, y = self.local(float(pos[0]), float(pos[1]))
        psi = float(pos[2])
        if ref_psi is not None:
            psi = ref_psi + wrap_pi(psi - ref_psi)
        p = f"est.{name}."
        self.track(name).add(x, y)
        self.s(p + "x").add(t, x)
        self.s(p + "y").add(t, y)
        self.s(p + "psi").add(t, psi * DEG)
        self.s(p + "x_rate").add(t, float(rates[0]))
        self.s(p + "y_rate").add(t, float(rates[1]))
        self.s(p + "psi_rate").add(t, float(rates[2]) * DEG)
        st = self.obs_stats[name]
        moving = state is None or state in MOVING_STATES  # no chart (an import): every sample
        # psi is compared from the tick after the initial heading is applied (hil.sim.metrics does the same):
        # on that tick the recorded estimate predates the shift.
        psi_known = bool(control and control.get("psi_known") and not control.get("initial_heading_applied"))
        psi_window = moving and psi_known and state != "InitialHeading"
        e = f"err.{name}."
        if truth is not None and truth_xy is not None:
            ex, ey = x - truth_xy[0], y - truth_xy[1]
            evx, evy = float(rates[0]) - float(truth["vx"]), float(rates[1]) - float(truth["vy"])
            ep = wrap_pi(float(pos[2]) - float(truth["psi"]))
            er = float(rates[2]) - float(truth["r"])
            for key, v in (("x", ex), ("y", ey), ("x_rate", evx), ("y_rate", evy)):
                self.s(e + key).add(t, v)
            if psi_known:  # before, the estimate is relative to the leg's start
                self.s(e + "psi").add(t, ep * DEG)
                self.s(e + "psi_rate").add(t, er * DEG)
            if moving:
                st.pos.add(math.hypot(ex, ey))
                st.vel.add(math.hypot(evx, evy))
            if psi_window:
                st.psi.add(ep)
                st.rate.add(er)
        for f in fixes:
            gx, gy = self.local(float(f["x"]), float(f["y"]))
            self.s(e + "x_vs_meas").add(t, x - gx)
            self.s(e + "y_vs_meas").add(t, y - gy)
            if moving:
                st.pos_gps.add(math.hypot(x - gx, y - gy))
        if meas_psi is not None:
            d = wrap_pi(float(pos[2]) - meas_psi)
            self.s(e + "psi_vs_meas").add(t, d * DEG)  # the observer's own input: comparable from the start
            if psi_window:
                st.psi_meas.add(d)

    def _add_control(self, t: float, c: dict[str, Any], truth: dict[str, Any] | None,
                     feed: dict[str, Any] | None) -> None:
        for key in ("speed", "speed_d", "throttle_volts", "steering_volts", "throttle_deg", "steering_deg",
                    "throttle_setpoint_deg", "steering_setpoint_deg", "cross_track_m"):
            self.s("ctl." + key).add(t, as_float(c.get(key)))
        psi_d = as_float(c.get("psi_d"))
        segment = c.get("segment")
        if c.get("state") != "Tracking" or psi_d is None or segment is None:
            return
        segment = int(segment)
        xte_est = as_float(c.get("cross_track_m"))
        feed_pos = feed.get("positions") if feed else None
        if segment == 0:  # the approach from where the leg ended to waypoint 0: reported on its own
            if xte_est is not None:
                self.trk["approach_xte"].add(xte_est)
            if truth is not None:
                self.trk["approach_hdg"].add(wrap_pi(float(truth["psi"]) - psi_d))
            return
        if xte_est is not None:
            self.trk["est_xte"].add(xte_est)
        if feed_pos:
            self.trk["est_hdg"].add(wrap_pi(float(feed_pos[2]) - psi_d))
            self.s("trk.est_hdg").add(t, wrap_pi(float(feed_pos[2]) - psi_d) * DEG)
        speed, speed_d = as_float(c.get("speed")), as_float(c.get("speed_d"))
        if speed is not None and speed_d is not None:
            self.trk["est_speed"].add(speed - speed_d)
        if truth is None or self.path is None or segment >= len(self.path.waypoints):
            return
        a, b = self.path.waypoints[segment - 1], self.path.waypoints[segment]
        length = math.hypot(b.x - a.x, b.y - a.y)
        if length <= 0.0:
            return
        tx, ty = (b.x - a.x) / length, (b.y - a.y) / length
        tr_x, tr_y, tr_psi = float(truth["x"]), float(truth["y"]), float(truth["psi"])
        xte = tx * (tr_y - a.y) - ty * (tr_x - a.x)
        self.trk["xte"].add(xte)
        self.s("trk.xte").add(t, xte)
        self.trk["hdg"].add(wrap_pi(tr_psi - psi_d))
        self.s("trk.hdg").add(t, wrap_pi(tr_psi - psi_d) * DEG)
        los = as_float(c.get("los_psi_d"))
        if los is not None:
            self.trk["los"].add(wrap_pi(tr_psi - los))
        if speed_d is not None:
            vx, vy = float(truth["vx"]), float(truth["vy"])
            if self._speed_source == "along_track":
                v = vx * tx + vy * ty
            else:
                v = vx * math.cos(tr_psi) + vy * math.sin(tr_psi)
            self.trk["speed"].add(v - speed_d)


def _ticks(messages: Iterator[LogMessage],
           col: _Collector) -> Iterator[tuple[dict[str, Any], list[LogMessage]]]:
    """Group the stream by tick; the header topics go to the collector wherever they are."""
    tick: dict[str, Any] | None = None
    group: list[LogMessage] = []
    counts = col.counts
    for m in messages:
        counts[m.topic] = counts.get(m.topic, 0) + 1
        if m.topic == "/tick":
            if tick is not None:
                yield tick, group
            tick, group = m.payload, []
        elif m.topic in HEADER_TOPICS:
            col.add_header(m)
        elif tick is not None and not m.topic.startswith("/raw/"):
            group.append(m)
    if tick is not None:
        yield tick, group


def collect(log: Path | str, *, max_points: int = DEFAULT_MAX_POINTS, extent: LogExtent | None = None,
            progress_stream: IO[str] | None = None) -> _Collector:
    """Stream the log once into a collector."""
    col = _Collector(max_points)
    frames = stream(log, label="report", progress_stream=progress_stream, extent=extent, integrity=col.integrity)
    for tick, group in _ticks(frames, col):
        col.add_tick(tick, group)
    col.finish()
    return col


# ------------------------------------------------------------------------------------------ summary
def _r(v: float | None, nd: int = 6) -> float | None:
    return None if v is None else round(v, nd)


def build_summary(col: _Collector, extent: LogExtent) -> dict[str, Any]:
    first = col.first_t or 0.0
    duration = col.last_t - first + col.last_period if col.ticks else 0.0
    trk = col.trk
    init: dict[str, Any] = {"true_deg": None, "estimated_deg": None, "error_deg": None}
    fit = col.heading_fit
    if col.leg_true_psi is not None:
        init["true_deg"] = round(math.degrees(col.leg_true_psi), 4)
    if col.psi_offset is not None:
        init["estimated_deg"] = round(math.degrees(wrap_pi(col.psi_offset)), 4)
        if col.leg_true_psi is not None:
            init["error_deg"] = round(math.degrees(wrap_pi(col.psi_offset - col.leg_true_psi)), 4)
    if fit is not None:
        heading = as_float(fit.get("heading"))
        init.update({
            "fit_course_deg": (None if heading is None or math.isnan(heading)
                               else round(math.degrees(heading), 4)),
            "fit_fixes": fit.get("n"), "fit_distance_m": _r(as_float(fit.get("distance_m"))),
            "fit_residual_rms_m": _r(as_float(fit.get("residual_rms_m"))),
            "failed_checks": fit.get("failed_checks"),
            # the leg's heading wobble and the rough-water profile it chose (absent in older logs)
            "leg_heading_rms_deg": _r(as_float(fit.get("leg_heading_rms_deg"))),
            "rough_water": fit.get("rough_water"),
        })
    refit = _refit(col)
    if refit is not None:
        init["refit_course_deg"] = None if math.isnan(refit.heading) else round(math.degrees(refit.heading), 4)
        init["refit_matches_log"] = bool(
            fit is not None and refit.n == fit.get("n")
            and (math.isnan(refit.heading) or abs(wrap_pi(refit.heading - float(fit["heading"]))) < 1e-9))
    reference = "truth" if col.has_truth and trk["xte"].n else "estimates"
    tracking: dict[str, Any] = {
        "reference": reference,
        "samples": trk["xte"].n if reference == "truth" else trk["est_xte"].n,
        "cross_track_rms_m": trk["xte"].rms() if reference == "truth" else trk["est_xte"].rms(),
        "cross_track_max_m": trk["xte"].peak() if reference == "truth" else trk["est_xte"].peak(),
        "heading_error_rms_deg": trk["hdg"].rms(DEG) if reference == "truth" else trk["est_hdg"].rms(DEG),
        "heading_error_vs_los_rms_deg": trk["los"].rms(DEG) if reference == "truth" else None,
        "surge_speed_error_rms_mps": trk["speed"].rms() if reference == "truth" else trk["est_speed"].rms(),
        "approach_cross_track_max_m": trk["approach_xte"].peak(),
        "approach_heading_error_rms_deg": trk["approach_hdg"].rms(DEG),
        "controller_view": {
            "cross_track_rms_m": trk["est_xte"].rms(), "cross_track_max_m": trk["est_xte"].peak(),
            "heading_error_rms_deg": trk["est_hdg"].rms(DEG),
            "surge_speed_error_rms_mps": trk["est_speed"].rms(),
            "samples": trk["est_xte"].n,
        },
    }
    mission = None
    if col.mission is not None and col.path is not None:
        mission = {"source": col.mission.source, "waypoints": len(col.path.waypoints),
                   "route_length_m": round(col.path.total_length_m, 3),
                   "geofence_polygons": len(col.mission.geofence)}
    elif col.mission_error:
        mission = {"error": col.mission_error}
    transitions = col.transitions.kept
    return {
        "log": str(extent.path),
        "run": col.header.get("/run"),
        "mission": mission,
        "duration_s": round(duration, 6),
        "ticks": col.ticks,
        "rate_hz": round(col.ticks / duration, 3) if duration > 0 else None,
        "first_tick_s": col.first_t,
        "last_tick_s": col.last_t,
        "has_truth": col.has_truth,
        "states": {
            "final": col.state,
            "reached_done": "Done" in col.state_time,
            "time_in_state_s": {k: round(v, 6) for k, v in col.state_time.items()},
            "transitions": transitions,
            "transition_count": col.transitions.count,
        },
        "initial_heading": init,
        "tracking": tracking,
        "observers": {name: col.obs_stats[name].as_dict(col.has_truth) for name in col.observers},
        "failsafes": {"count": col.failsafes.count, "events": col.failsafes.kept},
        "operator": {"count": col.operator.count, "events": col.operator.kept},
        "faults": {"count": col.faults.count, "events": col.faults.kept[:100]},
        "log_errors": {"count": col.log_errors.count, "events": col.log_errors.kept[:100]},
        "health_final": col.last_health,
        "log_stats": {
            "path": str(extent.path),
            "size_bytes": extent.size_bytes,
            "complete": extent.complete,
            "integrity": col.integrity.as_dict(),
            "integrity_note": col.integrity.describe(),
            "chunks": extent.chunks,
            "messages": sum(col.counts.values(), 0),
            "messages_per_topic": dict(sorted(col.counts.items())),
            "bytes_per_minute": round(extent.size_bytes / (duration / 60.0)) if duration > 0 else None,
        },
    }


def _refit(col: _Collector) -> HeadingFit | None:
    """The leg's fit redone on the reconstructed fixes (None without a leg)."""
    if col.leg is None or not col.leg.rows:
        return None
    used = [r for r in col.leg.rows if r[3]]
    if not used:
        return fit_heading([], [], [], col._gate)
    x0, y0 = used[0][1], used[0][2]
    return fit_heading([r[0] for r in used], [r[1] - x0 for r in used], [r[2] - y0 for r in used], col._gate)


# ------------------------------------------------------------------------------------------ figures
@dataclass(frozen=True)
class FigureInfo:
    file: str
    title: str
    caption: str


class _Plotter:
    def __init__(self, col: _Collector, out: Path, dpi: int) -> None:
        self.col = col
        self.out = out
        self.dpi = dpi
        span = (col.last_t - (col.first_t or 0.0)) if col.ticks else 0.0
        self.t_scale, self.t_label = (60.0, "time (min)") if span > 1200 else (1.0, "time (s)")
        self.figures: list[FigureInfo] = []
        self.skipped: list[dict[str, str]] = []

    # ------------------------------------------------------------------ helpers
    def line(self, ax: Axes, name: str, style: dict[str, Any], label: str) -> np.ndarray | None:
        """Plot a series (gaps left open); its values, or None when the log has none."""
        env = self.col.series.get(name)
        if env is None or not len(env):
            return None
        t, v = env.points()
        t, v = break_gaps(t / self.t_scale, v)
        kw = dict(style)
        if "marker" in kw:
            kw["markevery"] = max(1, len(t) // 20)
        ax.plot(t, v, label=label, **kw)
        return v

    @staticmethod
    def robust_ylim(ax: Axes, values: list[np.ndarray | None]) -> bool:
        """Limit the y axis to the 0.5-99.5 % range of the plotted points (plus a margin) when a few
        outliers (GPS spikes) would otherwise flatten everything; True when it did."""
        kept = [v[np.isfinite(v)] for v in values if v is not None]
        allv = np.concatenate(kept) if kept else np.empty(0)
        if len(allv) < 50:
            return False
        lo, hi = np.percentile(allv, [0.5, 99.5])
        full_lo, full_hi = float(allv.min()), float(allv.max())
        margin = 0.15 * max(hi - lo, 1e-9)
        if (full_hi - full_lo) <= 2.0 * (hi - lo + 2 * margin):
            return False
        ax.set_ylim(lo - margin, hi + margin)
        return True

    def save(self, fig: Figure, file: str, title: str, caption: str) -> None:
        fig.savefig(self.out / file, dpi=self.dpi)
        fig.clear()
        gc.collect()  # a figure is a web of cycles: free its canvas now, not at some later collection
        self.figures.append(FigureInfo(file, title, caption))

    def skip(self, file: str, reason: str) -> None:
        self.skipped.append({"file": file, "reason": reason})

    def _state_spans(self, ax: Axes, states: tuple[str, ...]) -> None:
        """Shade the spans of ``states`` on a time axis (faint, behind the data)."""
        segs = self.col.state_segments
        end = self.col.last_t + self.col.last_period
        for i, (t0, st) in enumerate(segs):
            if st in states:
                t1 = segs[i + 1][0] if i + 1 < len(segs) else end
                ax.axvspan(t0 / self.t_scale, t1 / self.t_scale, color="#DDDDDD", alpha=0.5, linewidth=0, zorder=0)

    # ------------------------------------------------------------------ the figures
    def trajectory(self) -> None:
        col = self.col
        if not any(len(tr) for tr in col.tracks.values()):
            self.skip("trajectory.png", "no positions in the log")
            return
        fig = Figure(figsize=(8.0, 7.0), layout="constrained")
        ax = fig.add_subplot()
        if "truth" in col.tracks:
            x, y = col.tracks["truth"].columns(2)
            ax.plot(x, y, label="true track", **TRUTH_STYLE)
        if "gps" in col.tracks:
            x, y = col.tracks["gps"].columns(2)
            ax.plot(x, y, linestyle="none", marker=".", markersize=2.5, color=ORANGE, label="GPS fixes")
        for i, name in enumerate(col.observers):
            x, y = col.tracks[name].columns(2) if name in col.tracks else (np.empty(0), np.empty(0))
            st = dict(OBSERVER_STYLES[i % len(OBSERVER_STYLES)])
            st["markevery"] = max(1, len(x) // 25)
            ax.plot(x, y, label=f"estimate: {name}", **st)
        if col.path is not None and col.origin is not None:
            ox, oy = col.origin
            wx = [w.x - ox for w in col.path.waypoints]
            wy = [w.y - oy for w in col.path.waypoints]
            ax.plot(wx, wy, color=PURPLE, linestyle=(0, (1, 2)), linewidth=1.0, marker="P", markersize=8,
                    label="waypoints (route)")
            planned = col.planned_path()
            if planned:
                ax.plot([x - ox for x, _ in planned], [y - oy for _, y in planned], color=GREEN, linewidth=1.2,
                        label="planned path (from waypoint 0)")
            for k, w in enumerate(col.path.waypoints):
                ax.add_patch(Circle((w.x - ox, w.y - oy), w.acceptance_radius_m, fill=False, edgecolor=PURPLE,
                                    linestyle="--", linewidth=0.9))
                ax.annotate(str(k), (w.x - ox, w.y - oy), textcoords="offset points", xytext=(6, 6), fontsize=9)
            if col.mission is not None:
                proj = col.mission.projection()
                for poly in col.mission.geofence:
                    pts = [(x - ox, y - oy) for x, y in poly.to_local(proj)]
                    ax.add_patch(Polygon(pts, closed=True, fill=False, edgecolor=GREEN if poly.inclusion else
                                         VERMILLION, linestyle="-." if poly.inclusion else ":", linewidth=1.2))
            ax.plot([], [], color=PURPLE, linestyle="--", linewidth=0.9, label="circles of acceptance")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("X, east of waypoint 0 (m)" if col.path else "X, east of the first fix (m)")
        ax.set_ylabel("Y, north of waypoint 0 (m)" if col.path else "Y, north of the first fix (m)")
        ax.grid(True, linewidth=0.4)
        ax.legend(loc="best", fontsize=8)
        ax.set_title("Trajectory")
        src = "true track, " if "truth" in col.tracks else ""
        self.save(fig, "trajectory.png", "Trajectory",
                  f"The boat's path in the mission's UTM zone ({src}GPS fixes, and the estimates of "
                  f"{', '.join(col.observers) or 'no observer'}), with the waypoints in order and their circles "
                  "of acceptance (Fig. 4-2), the planned path the guidance follows (turns the boat can make, "
                  "supervisor/path_planner.py; the approach from the boat's start is not drawn); the geofence when "
                  "the mission has one.")

    def initial_heading(self) -> None:
        col = self.col
        if col.leg is None or not col.leg.rows:
            self.skip("initial_heading.png", "no GPS fixes while the chart was in InitialHeading")
            return
        t, x, y, used = col.leg.columns(4)
        x0, y0 = x[0], y[0]
        rx, ry = x - x0, y - y0
        u = used > 0.5
        fig = Figure(figsize=(7.5, 6.5), layout="constrained")
        ax = fig.add_subplot()
        ax.plot(rx[u], ry[u], linestyle="none", marker="o", markersize=4, color=BLUE,
                label="fixes used in the fit")
        if (~u).any():
            ax.plot(rx[~u], ry[~u], linestyle="none", marker="o", markersize=4, markerfacecolor="none",
                    color=VERMILLION, label=f"fixes below {col._gate.min_speed_mps:g} m/s (left out)")
        fit = col.heading_fit
        heading = as_float(fit.get("heading")) if fit else None
        text = []
        if heading is not None and not math.isnan(heading) and u.any():
            cx, cy = rx[u].mean(), ry[u].mean()
            d = np.array([math.cos(heading), math.sin(heading)])
            s = (rx[u] - cx) * d[0] + (ry[u] - cy) * d[1]
            ext = np.array([s.min() - 2.0, s.max() + 2.0])
            ax.plot(cx + ext * d[0], cy + ext * d[1], color=BLACK, linestyle="--", linewidth=1.2,
                    label="least-squares line (total)")
            text.append(f"fitted course: {math.degrees(heading):.2f}° from east")
        span = max(float(np.ptp(rx)), float(np.ptp(ry)), 5.0)
        if col.psi_offset is not None:
            a = col.psi_offset
            ax.annotate("", xy=(0.35 * span * math.cos(a), 0.35 * span * math.sin(a)), xytext=(0, 0),
                        arrowprops={"arrowstyle": "-|>", "color": BLUE, "linewidth": 1.8})
            ax.plot([], [], color=BLUE, linewidth=1.8, label="estimated initial heading ψ0")
            text.append(f"estimated ψ0: {math.degrees(wrap_pi(a)):.2f}°")
        if col.leg_true_psi is not None:
            a = col.leg_true_psi
            ax.annotate("", xy=(0.3 * span * math.cos(a), 0.3 * span * math.sin(a)), xytext=(0, 0),
                        arrowprops={"arrowstyle": "-|>", "color": BLACK, "linewidth": 1.2, "linestyle": ":"})
            ax.plot([], [], color=BLACK, linewidth=1.2, linestyle=":", label="true heading at the leg's start")
            text.append(f"true ψ: {math.degrees(wrap_pi(a)):.2f}°")
        if fit is not None:
            text.append(f"n = {fit.get('n')}, {float(fit.get('distance_m') or 0):.1f} m, "
                        f"residual {float(fit.get('residual_rms_m') or math.nan):.2f} m RMS")
            if fit.get("failed_checks"):
                text.append("failed: " + ", ".join(fit["failed_checks"]))
        ax.text(0.02, 0.98, "\n".join(text), transform=ax.transAxes, va="top", fontsize=9,
                bbox={"facecolor": "white", "edgecolor": "#888888", "alpha": 0.9})
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("X − X_start (m)")
        ax.set_ylabel("Y − Y_start (m)")
        ax.grid(True, linewidth=0.4)
        ax.legend(loc="lower right", fontsize=8)
        ax.set_title("Initial heading by least squares (Fig. 4-1)")
        self.save(fig, "initial_heading.png", "Initial heading (Fig. 4-1)",
                  "The GPS fixes of the initial-heading leg relative to the leg's first fix, the "
                  "total-least-squares line through those taken fast enough, its course, and the initial "
                  "heading ψ0 the gyro integration starts from (angles counter-clockwise from east).")

    def surge_speed(self) -> None:
        col = self.col
        if "ctl.speed_d" not in col.series or not len(col.series["ctl.speed_d"]):
            self.skip("surge_speed.png", "no desired speed (the controllers never ran)")
            return
        fig = Figure(figsize=(9.0, 4.5), layout="constrained")
        ax = fig.add_subplot()
        self._state_spans(ax, ("InitialHeading",))
        self.line(ax, "ctl.speed_d", DESIRED_STYLE, "desired surge speed")
        self.line(ax, "ctl.speed", dict(OBSERVER_STYLES[0]), "surge speed (controller's, from the estimates)")
        self.line(ax, "truth.surge", TRUTH_STYLE, "true speed along the heading")
        ax.set_xlabel(self.t_label)
        ax.set_ylabel("speed (m/s)")
        ax.grid(True, linewidth=0.4)
        ax.legend(loc="best", fontsize=8)
        ax.set_title("Desired and actual surge speed (Fig. 4-3)")
        self.save(fig, "surge_speed.png", "Surge speed (Fig. 4-3)",
                  "The desired speed profile (accelerate, cruise, slow to V_maneu at each waypoint) and the "
                  "speed the surge SMC controls; the initial-heading leg shaded.")

    def observers(self) -> None:
        col = self.col
        if not col.observers:
            for key, *_rest, file in QUANTITIES:
                self.skip(file, "no observer estimates in the log")
            return
        for key, sym, unit, fig_no, file in QUANTITIES:
            fig = Figure(figsize=(9.0, 6.0), layout="constrained")
            top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(2.2, 1.0))
            meas_label = {"x": "measured (GPS)", "y": "measured (GPS)",
                          "psi": "measured (integrated gyro, aided)",
                          "x_rate": "measured (GPS differences)", "y_rate": "measured (GPS differences)",
                          "psi_rate": "measured (rate of the heading reference)"}[key]
            top_values = [self.line(top, f"meas.{key}", MEASURED_STYLE, meas_label),
                          self.line(top, f"truth.{key}", TRUTH_STYLE, "true")]
            vs = "truth" if col.has_truth else "measurement"
            err_key = key if col.has_truth else f"{key}_vs_meas"
            err_values = []
            for i, name in enumerate(col.observers):
                st = OBSERVER_STYLES[i % len(OBSERVER_STYLES)]
                top_values.append(self.line(top, f"est.{name}.{key}", st, f"estimate: {name}"))
                err_values.append(self.line(bottom, f"err.{name}.{err_key}", st, f"{name} − {vs}"))
            any_err = any(v is not None for v in err_values)
            clipped = self.robust_ylim(top, top_values)
            clipped |= self.robust_ylim(bottom, err_values)
            top.set_ylabel(f"{sym} ({unit})")
            top.grid(True, linewidth=0.4)
            top.legend(loc="best", fontsize=8)
            top.set_title(f"Measured and estimated {sym} (Fig. {fig_no})")
            bottom.axhline(0.0, color="#888888", linewidth=0.6)
            bottom.set_ylabel(f"error ({unit})")
            bottom.set_xlabel(self.t_label)
            bottom.grid(True, linewidth=0.4)
            if any_err:
                bottom.legend(loc="best", fontsize=8)
            else:
                bottom.text(0.5, 0.5, f"no {vs} to compare with", transform=bottom.transAxes, ha="center")
            rel = " (relative to waypoint 0)" if key in ("x", "y") and col.path else ""
            self.save(fig, file, f"{sym} measured and estimated (Fig. {fig_no})",
                      f"{sym}{rel}: {meas_label}, " + ("true, " if col.has_truth else "")
                      + f"and the estimates of {', '.join(col.observers)}; below, each estimate minus the {vs}"
                      + (" (ψ counter-clockwise from east)" if key.startswith("psi") else "") + "."
                      + (" The y axes show the 0.5-99.5 % range of the points: a few spikes run off the plot."
                         if clipped else ""))

    def actuators(self) -> None:
        col = self.col
        if "ctl.throttle_volts" not in col.series:
            self.skip("actuators.png", "no controller output in the log")
            return
        fig = Figure(figsize=(9.0, 8.0), layout="constrained")
        ax_v, ax_t, ax_s = fig.subplots(3, 1, sharex=True)
        self.line(ax_v, "ctl.throttle_volts", dict(OBSERVER_STYLES[0]), "throttle amplifier")
        self.line(ax_v, "ctl.steering_volts", dict(OBSERVER_STYLES[1]), "steering amplifier")
        for lim in (-10.0, 10.0):
            ax_v.axhline(lim, color="#888888", linestyle=":", linewidth=0.8)
        ax_v.set_ylim(-11.0, 11.0)
        ax_v.set_ylabel("command (V)")
        ax_v.set_title("Controller voltages and actuator angles")
        for ax, axis in ((ax_t, "throttle"), (ax_s, "steering")):
            self.line(ax, f"ctl.{axis}_setpoint_deg", DESIRED_STYLE, "setpoint")
            self.line(ax, f"ctl.{axis}_deg", dict(OBSERVER_STYLES[0]), "encoder")
            self.line(ax, f"truth.{axis}_deg", TRUTH_STYLE, "true (simulator)")
            ax.set_ylabel(f"{axis} angle (deg)")
        for ax in (ax_v, ax_t, ax_s):
            ax.grid(True, linewidth=0.4)
            ax.legend(loc="best", fontsize=8)
        ax_s.set_xlabel(self.t_label)
        self.save(fig, "actuators.png", "Controller voltages and actuator angles",
                  "The servo-amplifier commands on their ±10 V scale, and the throttle-arm and steering-wheel "
                  "angles from the encoders with the setpoints the tracking controllers asked for.")

    def tracking(self) -> None:
        col = self.col
        have = [k for k in ("trk.xte", "ctl.cross_track_m") if k in col.series and len(col.series[k])]
        if not have:
            self.skip("tracking.png", "the chart never tracked the route")
            return
        fig = Figure(figsize=(9.0, 6.0), layout="constrained")
        ax_x, ax_h = fig.subplots(2, 1, sharex=True)
        self._state_spans(ax_x, ("InitialHeading",))
        self.line(ax_x, "ctl.cross_track_m", dict(OBSERVER_STYLES[0]), "guidance (from the estimates)")
        self.line(ax_x, "trk.xte", TRUTH_STYLE, "true, on the route's legs")
        ax_x.set_ylabel("cross-track error (m)")
        self.line(ax_h, "trk.est_hdg", dict(OBSERVER_STYLES[0]), "estimated ψ − ψ_d")
        self.line(ax_h, "trk.hdg", TRUTH_STYLE, "true ψ − ψ_d")
        ax_h.set_ylabel("heading error (deg)")
        ax_h.set_xlabel(self.t_label)
        for ax in (ax_x, ax_h):
            ax.axhline(0.0, color="#888888", linewidth=0.6)
            ax.grid(True, linewidth=0.4)
            ax.legend(loc="best", fontsize=8)
        ax_x.set_title("Tracking errors")
        self.save(fig, "tracking.png", "Tracking errors",
                  "Cross-track error (positive left of the leg) and heading error against the ψ_d the heading SMC "
                  "tracks, while the chart is in Tracking.")

    def timeline(self) -> None:
        col = self.col
        if not col.state_segments and not (col.failsafes.count or col.operator.count or col.faults.count):
            self.skip("timeline.png", "no chart states or events in the log")
            return
        states: list[str] = []
        for _, st in col.state_segments:
            if st not in states:
                states.append(st)
        rows = states + ["operator", "failsafe", "fault", "log error"]
        fig = Figure(figsize=(10.0, 1.2 + 0.45 * len(rows)), layout="constrained")
        ax = fig.add_subplot()
        end = col.last_t + col.last_period
        styles = dict(STATE_STYLES)
        for k, st in enumerate(s for s in states if s not in STATE_STYLES):
            styles[st] = OTHER_STATE_STYLES[k % len(OTHER_STATE_STYLES)]
        for i, (t0, st) in enumerate(col.state_segments):
            t1 = col.state_segments[i + 1][0] if i + 1 < len(col.state_segments) else end
            colour, hatch = styles[st]
            y = rows.index(st)
            ax.broken_barh([(t0 / self.t_scale, (t1 - t0) / self.t_scale)], (y - 0.35, 0.7), facecolors=colour,
                           edgecolor=BLACK, linewidth=0.5, hatch=hatch)
        marks = (("operator", col.operator, "v", BLUE, lambda e: "+".join(e.get("events", []))),
                 ("failsafe", col.failsafes, "X", VERMILLION, lambda e: f"{e.get('condition')}→{e.get('action')}"),
                 ("fault", col.faults, "D", BLACK, lambda e: str(e.get("error", ""))[:30]),
                 ("log error", col.log_errors, "s", PURPLE, lambda e: str(e.get("error", ""))[:30]))
        for name, events, marker, colour, label in marks:
            y = rows.index(name)
            ts = [float(e.get("t", 0.0)) / self.t_scale for e in events.kept]
            if ts:
                ax.plot(ts, [y] * len(ts), linestyle="none", marker=marker, color=colour, markersize=7)
            for e, tt in list(zip(events.kept, ts))[:25]:
                ax.annotate(label(e), (tt, y), textcoords="offset points", xytext=(3, 6), fontsize=7, rotation=20)
            if events.count > len(ts):
                ax.annotate(f"({events.count} in all)", (1.0, y), xycoords=("axes fraction", "data"),
                            fontsize=7, ha="right")
        ax.set_yticks(range(len(rows)), rows)
        ax.set_ylim(len(rows) - 0.4, -0.6)
        ax.set_xlim((col.first_t or 0.0) / self.t_scale, end / self.t_scale)
        ax.set_xlabel(self.t_label)
        ax.grid(True, axis="x", linewidth=0.4)
        ax.set_title("Chart states and events")
        self.save(fig, "timeline.png", "Timeline of chart states and events",
                  "When the supervisory chart was in each state (one row per state, each with its own fill "
                  "pattern), the operator's actions, failsafes (condition → action), faults in the loop and the "
                  "recorder's own errors.")


def _finite(v: Any) -> Any:
    """``v`` with every NaN or infinity replaced by None (JSON has neither)."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v


def _fmt(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def write_index(out: Path, summary: dict[str, Any], figures: list[FigureInfo]) -> None:
    """A static page: the run, its numbers, and every figure with its caption."""
    e = html.escape
    run = summary.get("run") or {}
    rows = [("log", summary["log"]), ("command", run.get("command")), ("seed", run.get("seed")),
            ("sea state", run.get("sea_state")), ("started (UTC)", run.get("start_utc")),
            ("duration (s)", summary["duration_s"]), ("ticks", summary["ticks"]),
            ("final state", summary["states"]["final"]),
            ("log size (MB)", round(summary["log_stats"]["size_bytes"] / 1e6, 2)),
            ("log complete", summary["log_stats"]["complete"])]
    trk = summary["tracking"]
    trk_rows = [("reference", trk["reference"]), ("cross-track RMS (m)", trk["cross_track_rms_m"]),
                ("cross-track max (m)", trk["cross_track_max_m"]),
                ("heading error RMS (deg)", trk["heading_error_rms_deg"]),
                ("surge speed error RMS (m/s)", trk["surge_speed_error_rms_mps"])]
    parts = [
        "<!DOCTYPE html>", "<html lang=\"en\"><head><meta charset=\"utf-8\">",
        f"<title>Run report: {e(Path(summary['log']).name)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #bbb;padding:.25em .6em;text-align:left}"
        "figure{margin:2em 0}img{max-width:100%;border:1px solid #ddd}"
        "figcaption{font-size:.95em;color:#333}</style>",
        "</head><body>", f"<h1>Run report: {e(Path(summary['log']).name)}</h1>", "<table>",
    ]
    parts += [f"<tr><th>{e(k)}</th><td>{e(_fmt(v))}</td></tr>" for k, v in rows]
    parts += ["</table>", "<h2>Tracking</h2>", "<table>"]
    parts += [f"<tr><th>{e(k)}</th><td>{e(_fmt(v))}</td></tr>" for k, v in trk_rows]
    parts.append("</table>")
    if summary["observers"]:
        parts += ["<h2>Observers</h2>", "<table><tr><th>observer</th><th>position RMSE (m)</th>"
                  "<th>velocity RMSE (m/s)</th><th>heading RMSE (deg)</th><th>yaw-rate RMSE (deg/s)</th></tr>"]
        for name, o in summary["observers"].items():
            cells = (o.get(k) for k in ("position_rmse_m", "velocity_rmse_mps", "heading_rmse_deg",
                                        "yaw_rate_rmse_dps"))
            parts.append(f"<tr><td>{e(name)}</td>" + "".join(f"<td>{e(_fmt(v))}</td>" for v in cells) + "</tr>")
        parts.append("</table>")
    parts.append("<h2>Figures</h2>")
    for i, f in enumerate(figures, 1):
        parts.append(f"<figure id=\"{e(Path(f.file).stem)}\"><img src=\"{e(f.file)}\" alt=\"{e(f.title)}\">"
                     f"<figcaption><b>Figure {i}. {e(f.title)}.</b> {e(f.caption)}</figcaption></figure>")
    skipped = summary.get("figures_skipped") or []
    if skipped:
        parts.append("<h2>Not drawn</h2><ul>")
        parts += [f"<li>{e(s['file'])}: {e(s['reason'])}</li>" for s in skipped]
        parts.append("</ul>")
    parts.append("<p><a href=\"summary.json\">summary.json</a></p></body></html>")
    (out / "index.html").write_text("\n".join(parts) + "\n", encoding="utf-8")


def make_report(log: Path | str, out_dir: Path | str, *, max_points: int = DEFAULT_MAX_POINTS, dpi: int = 110,
                progress_stream: IO[str] | None = None) -> dict[str, Any]:
    """Write the figures, summary.json and index.html of ``log`` into ``out_dir``; the summary.

    Raises ``LogReadError`` (log missing, not MCAP), ``OutputDirError`` (folder not writable) and
    ``ReportError`` (no ticks in the log), each one line naming the file."""
    wall0 = time.perf_counter()
    extent = scan_extent(log)
    out = prepare_output_dir(out_dir)
    col = collect(log, max_points=max_points, extent=extent, progress_stream=progress_stream)
    if not col.ticks:
        raise ReportError(f"{extent.path}: the log holds no /tick messages (not a run of this stack?)")
    summary = build_summary(col, extent)
    plot = _Plotter(col, out, dpi)
    try:
        for draw in (plot.trajectory, plot.initial_heading, plot.surge_speed, plot.observers, plot.actuators,
                     plot.tracking, plot.timeline):
            draw()
        summary["figures"] = [{"file": f.file, "title": f.title, "caption": f.caption} for f in plot.figures]
        summary["figures_skipped"] = plot.skipped
        summary["report"] = {"max_points_per_series": max_points, "series": len(col.series),
                             "wall_time_s": round(time.perf_counter() - wall0, 3)}
        text = json.dumps(_finite(summary), indent=2, allow_nan=False, default=str)
        (out / "summary.json").write_text(text + "\n", encoding="utf-8")
        write_index(out, summary, plot.figures)
    except OSError as exc:
        raise OutputDirError(f"{out}: cannot write the report ({exc.strerror or exc})") from None
    return summary


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("log_file", type=Path, metavar="LOG",
                   help="a field log (MCAP) written by hil sim / run / replay")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR",
                   help="write the figures, summary.json and index.html into DIR (created if needed)")
    p.add_argument("--max-points", type=int, default=DEFAULT_MAX_POINTS, metavar="N",
                   help=f"at most N points per plotted series (default {DEFAULT_MAX_POINTS})")
    p.add_argument("--dpi", type=int, default=110, help="figure resolution (default 110)")


def run(args: argparse.Namespace) -> int:
    """The ``report`` subcommand: 0 written; 2 bad input (one line on stderr naming the file)."""
    if args.max_points < 10:
        print(f"hil report: --max-points {args.max_points}: must be at least 10", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not 10 <= args.dpi <= 1200:
        print(f"hil report: --dpi {args.dpi}: must be 10 to 1200", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        summary = make_report(args.log_file, args.output, max_points=args.max_points, dpi=args.dpi)
    except (LogReadError, OutputDirError, ReportError) as exc:
        print(f"hil report: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    note = summary["log_stats"]["integrity_note"]
    tail = "" if note is None else f" ({note})"
    print(f"hil report: {len(summary['figures'])} figures, summary.json and index.html in {args.output}{tail}")
    return EXIT_OK
