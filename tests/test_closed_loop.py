"""The whole stack on simulated time: missions complete, runs are deterministic, faults end safe.

The numbers of the README come from ``make bench``; these tests hold looser bounds over a few
seeds and sea states so that they stay quick and still fail when the loop breaks.
"""

from __future__ import annotations

import pytest

from hil.core.config import DEFAULT_MISSION
from hil.core.ports import TickTime

from hil.sim.config import load_config
from hil.sim.harness import build_sim_core
from hil.sim.headless import WALL_CLOCK_FIELDS, run_headless
from supervisor.mission import load_plan


@pytest.fixture(scope="module")
def cfg():  # type: ignore[no-untyped-def]
    return load_config()


@pytest.fixture(scope="module")
def mission():  # type: ignore[no-untyped-def]
    return load_plan(DEFAULT_MISSION)


@pytest.mark.parametrize("seed,sea_state", [(1, 0), (2, 2), (4, 3)])
def test_default_mission_completes_with_bounded_tracking_errors(cfg, mission, seed: int, sea_state: int) -> None:
    s = run_headless(cfg, mission, seed=seed, sea_state=sea_state, duration_s=900.0)
    assert s["mission_complete"] is True
    assert s["final_state"] == "Done"
    assert s["waypoints_reached"] == s["waypoints_total"] == 7
    tr = s["tracking"]
    assert tr["cross_track_rms_m"] < 2.5
    assert tr["heading_error_rms_deg"] < 8.0
    assert s["observers"]["smo"]["velocity_rmse_mps"] < 0.3
    if sea_state <= 2:
        assert abs(s["initial_heading"]["error_deg"]) < 3.5
    assert s["fault_count"] == 0
    assert [e["to"] for e in s["events"]] == ["Armed", "InitialHeading", "Tracking", "Done"]


def test_same_seed_gives_the_same_run_bit_for_bit(cfg, mission) -> None:
    a = run_headless(cfg, mission, seed=7, sea_state=2, duration_s=60.0)
    b = run_headless(cfg, mission, seed=7, sea_state=2, duration_s=60.0)
    for key in WALL_CLOCK_FIELDS:
        a.pop(key)
        b.pop(key)
    assert a == b


def test_different_seeds_give_different_runs(cfg, mission) -> None:
    a = run_headless(cfg, mission, seed=7, sea_state=2, duration_s=30.0)
    b = run_headless(cfg, mission, seed=8, sea_state=2, duration_s=30.0)
    assert a["observers"] != b["observers"]


def test_an_exception_in_the_cycle_zeroes_the_servos_and_ends_in_recovery(cfg, mission) -> None:
    harness = build_sim_core(cfg, mission, 0, 1)
    core = harness.core

    class BuggyTickTime(TickTime):
        """Raises once, from inside the core's read, five seconds into Tracking (a bug in the cycle:
        the core's own code is compiled, so the bug is planted in what it calls)."""

        tracking_ticks = 0

        @property  # type: ignore[override]
        def now(self) -> float:
            return self._now

        @now.setter
        def now(self, t: float) -> None:
            self._now = t
            if core.supervisor.chart.active == "Tracking":
                BuggyTickTime.tracking_ticks += 1
                if BuggyTickTime.tracking_ticks == 500:
                    raise RuntimeError("injected bug in the cycle")

    core.ports.tick = BuggyTickTime()
    s = run_headless(cfg, mission, seed=1, sea_state=0, duration_s=80.0, harness=harness)
    assert s["fault_count"] == 1
    assert "injected bug in the cycle" in s["faults"][0]["error"]
    assert [e["to"] for e in s["events"]][-2:] == ["Recovery", "Safe"]
    assert any(f["condition"] == "software_fault" for f in s["failsafes"])


def test_direct_structure_runs_the_throttle_out_of_its_envelope_and_recovers_safely(mission) -> None:
    # The dissertation's direct structure (SMC volts straight to a torque-mode servo amplifier) cannot
    # hold the throttle arm: the envelope failsafe must catch it and bring the arm back to neutral.
    from hil.core.config import REPO_ROOT

    cfg = load_config(REPO_ROOT / "configs" / "controllers" / "direct.toml")
    assert cfg.supervisor.structure == "direct"
    s = run_headless(cfg, mission, seed=1, sea_state=0, duration_s=40.0)
    assert s["mission_complete"] is False
    assert s["final_state"] == "Safe"
    assert s["failsafes"][0]["condition"] == "throttle_envelope"
    assert [e["to"] for e in s["events"]][-2:] == ["Recovery", "Safe"]
