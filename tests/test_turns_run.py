"""Headless runs on the planned path: the summary's path fields, and no --duration (the ceiling)."""

from __future__ import annotations

import dataclasses
import math

import pytest

import hil.sim.headless as headless
from hil.bench.turns import plan_text
from hil.cli import _print_brief
from hil.sim.config import load_config
from hil.sim.headless import duration_ceiling_s, run_headless
from supervisor.mission import parse_plan

# A 90 deg turn and a 145 deg one (a keyhole), 60 m legs; the boat starts 40 m before waypoint 0.
ROUTE = [(0.0, 0.0), (60.0, 0.0), (60.0, 60.0), (60.0 + 60.0 * math.cos(math.radians(235.0)),
                                                60.0 + 60.0 * math.sin(math.radians(235.0)))]


def _mission():
    return parse_plan(plan_text(ROUTE), "route.plan")


def _cfg(turns: str = "fillet"):
    cfg = load_config(None)
    g = dataclasses.replace(cfg.supervisor.guidance, turns=turns)
    return dataclasses.replace(cfg, supervisor=dataclasses.replace(cfg.supervisor, guidance=g))


@pytest.fixture(scope="module")
def fillet_run() -> dict:
    return run_headless(_cfg(), _mission(), seed=1, sea_state=1, duration_s=None)


def test_without_a_duration_the_run_ends_with_the_mission(fillet_run: dict) -> None:
    s = fillet_run
    assert s["mission_complete"] and s["stopped_by"] == "done"
    assert s["duration_limit_source"] == "ceiling"
    assert s["sim_time_s"] < s["duration_limit_s"]
    assert not s["failsafes"]


def test_the_summary_scores_the_planned_path(fillet_run: dict) -> None:
    tr = fillet_run["tracking"]
    # The polyline's fields stay; the planned path's are beside them.
    for key in ("cross_track_rms_m", "cross_track_max_m", "path_cross_track_rms_m", "path_cross_track_max_m",
                "turn_overshoot_max_m", "surge_speed_error_straight_rms_mps"):
        assert tr[key] is not None, key
    assert tr["path_cross_track_max_m"] <= 5.0
    assert tr["turn_overshoot_max_m"] <= 5.0
    assert tr["path_cross_track_rms_m"] <= 1.5
    # The keyhole loops far from the polyline: the polyline's error is the larger there.
    assert tr["cross_track_max_m"] > 2.0 * tr["path_cross_track_max_m"]


def test_on_the_polyline_the_path_fields_are_empty() -> None:
    s = run_headless(_cfg("polyline"), _mission(), seed=1, sea_state=1, duration_s=None)
    tr = s["tracking"]
    assert tr["cross_track_rms_m"] is not None
    assert tr["path_cross_track_rms_m"] is None and tr["turn_overshoot_max_m"] is None


def test_the_ceiling_is_reported_when_it_stops_the_run(monkeypatch: pytest.MonkeyPatch, capsys) -> None:
    monkeypatch.setattr(headless, "duration_ceiling_s", lambda cfg, mission, start: 25.0)
    s = run_headless(_cfg(), _mission(), seed=1, sea_state=1, duration_s=None)
    assert s["stopped_by"] == "ceiling" and s["duration_limit_s"] == 25.0
    assert not s["mission_complete"] and s["final_state"] == "Tracking"
    _print_brief(s)
    assert "STOPPED BY THE CEILING: 25.0 s" in capsys.readouterr().out


def test_an_explicit_duration_is_reported_as_such() -> None:
    s = run_headless(_cfg(), _mission(), seed=1, sea_state=1, duration_s=20.0)
    assert s["stopped_by"] == "duration" and s["duration_limit_source"] == "duration"


def test_ceiling_is_three_times_the_planned_route_at_its_planned_speeds_plus_a_margin() -> None:
    from supervisor.path_planner import plan_path
    from supervisor.supervisor import rough_water_profile, turn_limits

    cfg = _cfg()
    mission = _mission()
    sc, sup = cfg.scenario, cfg.supervisor
    margin = sc.arm_at_s + sc.start_after_armed_s + sup.initial_heading_duration_s + sc.stop_after_done_s
    margin += sup.hold_timeout_s + 60.0
    start = (-40.0 + _wp0(mission)[0], _wp0(mission)[1])
    got = duration_ceiling_s(cfg, mission, start)
    polyline_s = (60.0 + 60.0 + 60.0 + 40.0) / 3.0  # the legs and the approach from the start at cruise
    planned_s = max(sum(el.length / (el.v_turn if el.kind == "arc" else el.v_cruise)
                        for el in plan_path(mission.to_local().waypoints, turn_limits(p), start=start).elements)
                    for p in (sup, rough_water_profile(sup)))
    assert planned_s > polyline_s  # the turns are flown slower, on a longer path
    assert got == pytest.approx(3.0 * (planned_s + 10.0 * 3.0 / 3.0) + margin, rel=1e-6)


def test_ceiling_lets_a_mission_of_keyholes_complete() -> None:
    """Lines 3 m apart: every turn is a loop of several radii, ~5x the polyline (Done at 737 s)."""
    from hil.sim.missions_gen import generate, plan_text
    from supervisor.mission import parse_plan

    route = generate("lawnmower", line_length=10.0, spacing=3.0, count=12, heading=90.0)
    mission = parse_plan(plan_text(route, "lm.plan"), "lm.plan")
    cfg = load_config(None)
    start = mission.to_local().waypoints[0]
    assert duration_ceiling_s(cfg, mission, (start.x - 30.0, start.y)) > 1.5 * 737.0


def _wp0(mission) -> tuple[float, float]:
    w = mission.to_local(mission.projection()).waypoints[0]
    return w.x, w.y


def test_the_supervisor_plans_the_route_for_the_map() -> None:
    from supervisor.supervisor import Supervisor, SupervisorParams

    path = _mission().to_local()
    sup = Supervisor(SupervisorParams(), path)
    plan = sup.planned_path
    assert plan is not None and plan.start == pytest.approx((path.waypoints[0].x, path.waypoints[0].y))
    assert sup.planned_path is plan  # cached while the mission and the parameters stay
    assert [t.kind for t in plan.turns] == ["fillet", "keyhole"]
    sup.start_waypoint = 1
    assert sup.planned_path.first_waypoint == 1
    p = SupervisorParams()
    polyline = dataclasses.replace(p, guidance=dataclasses.replace(p.guidance, turns="polyline"))
    assert Supervisor(polyline, path).planned_path is None


def test_the_report_plans_the_recorded_route_and_not_for_a_log_from_before_the_planner() -> None:
    from hil.record.report import planned_route

    import json

    recorded = json.loads(json.dumps(dataclasses.asdict(_cfg())))  # as the field log holds it
    path = _mission().to_local()
    points = planned_route(recorded, path)
    w = path.waypoints
    assert points[0] == pytest.approx((w[0].x, w[0].y))
    assert points[-1] == pytest.approx((w[-1].x, w[-1].y))
    assert any(20.0 < math.dist(p, (w[2].x, w[2].y)) < 40.0 and p[1] > w[2].y for p in points)  # the keyhole's loop
    del recorded["supervisor"]["guidance"]["turns"]  # recorded before the planner: the polyline
    assert planned_route(recorded, path) == []


def test_a_log_recorded_before_the_drift_estimate_replays_without_it() -> None:
    import json

    from hil.core.config import upgrade_config

    recorded = json.loads(json.dumps(dataclasses.asdict(_cfg())))
    assert upgrade_config(recorded)["supervisor"]["guidance"]["drift_gain"] == 0.01  # recorded with it
    del recorded["supervisor"]["guidance"]["drift_gain"]
    assert upgrade_config(recorded)["supervisor"]["guidance"]["drift_gain"] == 0.0


@pytest.mark.parametrize("name, kinds", [
    ("turns90", {"fillet"}), ("turns145", {"keyhole"}), ("turns180", {"keyhole"}),
    ("lawnmower10", {"uturn"}), ("lawnmower20", {"uturn"}), ("lawnmower40", {"uturn"}),
])
def test_the_canonical_missions_are_the_generators_and_plan_as_their_names_say(name: str, kinds: set[str]) -> None:
    from hil.bench.turns import MISSIONS_DIR, canonical_missions
    from supervisor.path_planner import plan_path
    from supervisor.supervisor import SupervisorParams, turn_limits

    text = canonical_missions()[name]
    assert (MISSIONS_DIR / f"{name}.plan").read_text(encoding="utf-8") == text  # (--write-missions)
    path = parse_plan(text, name).to_local()
    plan = plan_path(path.waypoints, turn_limits(SupervisorParams()))
    assert {t.kind for t in plan.turns} == kinds
    assert sorted(k for el in plan.elements for _, k in el.marks) == list(range(len(path.waypoints)))


def _cross_current_offsets(drift_gain: float) -> tuple[float, float]:
    """Mean cross-track (m, > 0 left) over 250-450 m of a 500 m northward line in calm water with a
    steady 0.4 m/s current toward the west (across the line, to its left): of the guidance's
    estimated position, and of the true one (which adds the GPS's own error)."""
    from hil.core.configuration import with_values
    from hil.sim.harness import build_sim_core

    cfg = with_values(load_config(None), {
        "disturbances.sea_state_0.current_mean_mps": 0.4,
        "disturbances.sea_state_0.current_direction_deg": 270.0,
        "supervisor.guidance.drift_gain": drift_gain,
    }, "test")
    mission = parse_plan(plan_text([(0.0, 0.0), (0.0, 500.0)]), "line.plan")
    path = mission.to_local(mission.projection()).waypoints
    a, b = path[0], path[1]
    length = math.hypot(b.x - a.x, b.y - a.y)
    tx, ty = (b.x - a.x) / length, (b.y - a.y) / length
    harness = build_sim_core(cfg, mission, 0, 1)
    estimated: list[float] = []
    true: list[float] = []

    def keep(t: float) -> None:
        g = harness.core.state.output.guidance if harness.core.state.output is not None else None
        truth = harness.world.truth()
        s = (truth.x - a.x) * tx + (truth.y - a.y) * ty
        if g is not None and 0.5 * length < s < 0.9 * length:
            estimated.append(g.cross_track_m)
            true.append(tx * (truth.y - a.y) - ty * (truth.x - a.x))

    summary = run_headless(cfg, mission, seed=1, sea_state=0, duration_s=None, harness=harness, after_tick=[keep])
    assert summary["mission_complete"] and len(true) > 1000
    return sum(estimated) / len(estimated), sum(true) / len(true)


def test_the_drift_estimate_takes_a_cross_current_offset_off_the_line() -> None:
    # Plain LOS holds the boat where atan(e / delta) balances the current's crab: ~1.6 m downstream.
    est_without, true_without = _cross_current_offsets(0.0)
    assert est_without > 1.2 and true_without > 1.0
    est_with, true_with = _cross_current_offsets(0.01)
    assert abs(est_with) < 0.1
    # The true track keeps the GPS's own error only: the same offset from the estimate as without.
    assert abs((true_with - est_with) - (true_without - est_without)) < 0.3
