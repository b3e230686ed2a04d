"""hil.sim.metrics: what the run's summary counts."""

from __future__ import annotations

import copy
import json
from pathlib import Path

from hil.core.config import DEFAULT_MISSION
from hil.sim.config import load_config
from hil.sim.headless import run_headless
from supervisor.mission import load_plan


def test_waypoints_reached_counts_every_waypoint_when_several_are_reached_on_one_tick(tmp_path: Path) -> None:
    # The default route with its second waypoint given twice: the guidance reaches both on one tick
    # (its waypoint_reached is the last of them), and the summary counts both.
    doc = json.loads(DEFAULT_MISSION.read_text(encoding="utf-8"))
    items = doc["mission"]["items"]
    items.insert(3, copy.deepcopy(items[2]))
    for n, item in enumerate(items):
        item["doJumpId"] = n + 1
    plan = tmp_path / "repeated.plan"
    plan.write_text(json.dumps(doc), encoding="utf-8")
    mission = load_plan(plan)
    summary = run_headless(load_config(None), mission, seed=1, sea_state=0, duration_s=None)
    assert summary["mission_complete"], summary["final_state"]
    assert summary["waypoints_total"] == len(mission.waypoints) == 8
    assert summary["waypoints_reached"] == 8
