"""What the operator and the fault injections did is in the field log, and a replay reproduces it.

Mode events (with their arguments), a mission loaded while idle, and faults on the operator's side
and the loop's (an injected overrun, a silent UI, a reported geofence breach) never reach the
drivers' raw traffic; the core records them (``/events/operator`` args, ``/tick`` late_s /
operator_age_s / geofence_breach) and ``hil.record.replay`` feeds them back, so the replay's divergence
is exactly 0.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.core.config import DEFAULT_MISSION

from hil.sim.config import load_config
from hil.sim.faults import parse_injections
from hil.record.field_log import LogWriter
from hil.record.log_reader import read_log
from hil.record.replay import replay_log
from hil.sim.harness import build_sim_core
from hil.sim.headless import run_headless
from supervisor.mission import MissionError, load_plan

CFG = load_config()


def moved_mission(tmp_path: Path, east_m: float = 30.0) -> Path:
    """The default plan with every waypoint moved ``east_m`` east (same UTM zone)."""
    doc = json.loads(Path(DEFAULT_MISSION).read_text(encoding="utf-8"))
    for item in doc["mission"]["items"]:
        if item.get("command") == 16:  # NAV_WAYPOINT: params[4], [5] are latitude, longitude
            item["params"][5] += east_m / 82000.0
    path = tmp_path / "moved.plan"
    path.write_text(json.dumps(doc), encoding="utf-8")
    return path


@pytest.mark.parametrize("specs, mode", [
    (["overrun@25+0.01", "gps-jump@28+0.5"], None),
    (["operator-lost@25"], {"mode": "speed_heading_hold", "speed_mps": 2.5}),
    (["geofence@22"], {"mode": "point_to_point", "throttle_deg": 12.0, "steering_deg": -20.0}),
])
def test_injections_and_modes_replay_exactly(tmp_path: Path, specs: list[str], mode: dict | None) -> None:
    log_path = tmp_path / "run.mcap"
    s = run_headless(CFG, load_plan(DEFAULT_MISSION), seed=2, sea_state=2, duration_s=35.0, log=LogWriter(log_path),
                     mode=mode, injections=parse_injections(specs))
    assert s["failsafes"], "the injection acted"
    result = replay_log(log_path)
    assert result["divergence"]["exact"] is True, result["divergence"]
    assert [e["to"] for e in result["events"]] == [e["to"] for e in s["events"]]
    injected = [m.payload["kind"] for m in read_log(log_path, {"/events/inject"})]
    assert injected == [spec.split("@")[0] for spec in specs]


def test_a_mission_loaded_while_idle_is_used_recorded_and_replayed(tmp_path: Path) -> None:
    moved = moved_mission(tmp_path)
    harness = build_sim_core(CFG, load_plan(DEFAULT_MISSION), 1, 1, log=(log := LogWriter(tmp_path / "m.mcap")))
    core = harness.core
    first_wp = core.supervisor.path.waypoints[0]

    def operator(t: float) -> None:
        if abs(t - 0.5) < 1e-9:
            core.load_mission(moved)

    s = run_headless(CFG, load_plan(DEFAULT_MISSION), seed=1, sea_state=1, duration_s=25.0, harness=harness, log=log,
                     hooks=[operator])
    new_wp = core.supervisor.path.waypoints[0]
    assert new_wp.x - first_wp.x == pytest.approx(30.0, rel=0.05)  # 30 m of longitude at 42.4 deg N
    assert core.mission_version == 1 and s["refusals"] == []
    args = [m.payload.get("args", {}) for m in read_log(tmp_path / "m.mcap", {"/events/operator"})]
    assert any("mission" in a and a["mission"]["source"] == str(moved) for a in args)
    assert replay_log(tmp_path / "m.mcap")["divergence"]["exact"] is True


def test_a_mission_is_refused_while_moving_and_a_bad_file_names_what_is_wrong(tmp_path: Path) -> None:
    harness = build_sim_core(CFG, load_plan(DEFAULT_MISSION), 1, 1)
    core = harness.core
    errors: list[str] = []
    bad = tmp_path / "bad.plan"
    bad.write_text("{not json", encoding="utf-8")

    def operator(t: float) -> None:
        for when, path in ((0.5, bad), (20.0, moved_mission(tmp_path))):
            if abs(t - when) < 1e-9:
                try:
                    core.load_mission(path)
                except MissionError as exc:
                    errors.append(str(exc))

    run_headless(CFG, load_plan(DEFAULT_MISSION), seed=1, sea_state=1, duration_s=21.0, harness=harness, hooks=[operator])
    assert len(errors) == 2
    assert str(bad) in errors[0]
    assert "Idle or Safe only, not in Tracking" in errors[1]
    assert core.mission_version == 0
