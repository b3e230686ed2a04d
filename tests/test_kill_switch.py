"""Recovery that cannot reach Safe (the encoders stale or the DAC silent: at 0 V the throttle arm stays
where it is) is said where a headless operator looks: one line on the core's log when it starts and
one when it ends (``hil.core.process.KillSwitchWatch``), and a STATUSTEXT at CRITICAL to the ground
stations when it starts and every ``KILL_SWITCH_REPEAT_S`` while it lasts (tests/test_gcs.py).  The
cockpit's alert is the same definition (``hil.core.runtime.safe_unreachable``; its screen:
tests/test_ui_app.py).

Lockstep runs of the simulated boat (sea state 1, seed 1) with a fault injected (``hil.sim.faults``).
"""

from __future__ import annotations

import pytest

from hil.core.config import DEFAULT_MISSION
from hil.core.process import KillSwitchWatch
from hil.core.runtime import safe_unreachable
from hil.sim.config import load_config
from hil.sim.faults import parse_injections
from hil.sim.harness import build_sim_core
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

KILL = "USE THE ENGINE KILL SWITCH: RECOVERY CANNOT REACH SAFE"


def core_log(inject: str, duration_s: float) -> tuple[list[tuple[float, str]], dict]:
    """The kill-switch lines of the core's log, (t, line), and the run's summary."""
    cfg, mission = load_config(), load_plan(DEFAULT_MISSION)
    harness = build_sim_core(cfg, mission, 1, 1)
    core = harness.core
    lines: list[tuple[float, str]] = []
    summary = run_headless(cfg, mission, seed=1, sea_state=1, duration_s=duration_s, harness=harness,
                           injections=parse_injections([inject]), stop_when_done=False,
                           after_tick=[KillSwitchWatch(core, lambda line: lines.append((core.state.t, line)))])
    return lines, summary


def test_encoders_stale_in_recovery_are_said_when_it_starts_and_when_it_ends() -> None:
    lines, summary = core_log("encoder-stale@30+10", 50.0)
    recovery = next(ev for ev in summary["events"] if ev["to"] == "Recovery")
    assert [f["condition"] for f in summary["failsafes"]][:1] == ["encoder_stale"]
    assert len(lines) == 2
    (t0, start), (t1, end) = lines
    assert t0 == recovery["t"]  # on the tick Recovery begins with the encoders already stale
    assert start.startswith(f"core: {KILL} (ENCODERS STALE, THROTTLE ARM HELD AT ")
    # The encoders are back at 40 s (the rule's clear time after): Recovery goes on to Safe.
    assert 40.0 < t1 < 42.0 and end == "core: Recovery can reach Safe again"
    assert summary["final_state"] == "Safe"


def test_a_silent_dac_in_recovery_is_said() -> None:
    lines, summary = core_log("dac-silent@30+20", 45.0)
    assert [f["condition"] for f in summary["failsafes"]][:1] == ["dac_silent"]
    assert lines and lines[0][1].startswith(f"core: {KILL} (DAC SILENT, THROTTLE ARM HELD AT ")


def test_outside_recovery_nothing_is_unreachable() -> None:
    stale = {"encoders": {"state": "stale", "error": None}, "servo": {"state": "ok", "error": None}}
    assert safe_unreachable("Tracking", stale, {"encoder_stale": "recovery"}) == ()
    assert safe_unreachable("Recovery", stale, {}) == ("encoders stale",)
    ok = {"encoders": {"state": "ok", "error": None}, "servo": {"state": "ok", "error": None}}
    assert safe_unreachable("Recovery", ok, {"dac_silent": "recovery"}) == ("DAC silent",)
    assert safe_unreachable("Recovery", ok, {}) == ()
