"""Arming checks (Sec. 4.1.1's initial conditions and more): a refused arm names every failed check."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from hil.sim.config import load_config
from supervisor.failsafe import Geofence
from supervisor.mission import LocalPath, LocalWaypoint
from supervisor.supervisor import Supervisor, SupervisorInputs

CFG = load_config().supervisor
PATH = LocalPath((LocalWaypoint(100.0, 0.0, 5.0, None), LocalWaypoint(200.0, 0.0, 5.0, None)))
FENCE = Geofence(((((-50.0, -50.0), (300.0, -50.0), (300.0, 50.0), (-50.0, 50.0)), True),))


def good(t: float, **kw: Any) -> SupervisorInputs:
    base: dict[str, Any] = dict(
        t=t, dt=0.01, events=frozenset(), position=(0.0, 0.0), velocity=(0.0, 0.0), psi=None, psi_rate=None,
        psi_rel=0.0, new_fixes=(), throttle_deg=0.0, throttle_rate=0.0, steering_deg=0.0, steering_rate=0.0,
        gps_age_s=0.05, gyro_age_s=0.01, encoder_age_s=0.01, bias_ready=False, dac_ack_age_s=0.01,
    )
    base.update(kw)
    return SupervisorInputs(**base)


def try_arm(sup: Supervisor, **kw: Any) -> tuple[str, tuple[str, ...]]:
    sup.step(good(0.0, **kw))
    out = sup.step(good(0.01, events=frozenset({"arm"}), **kw))
    return out.state, sup.refused


def test_all_good_arms() -> None:
    state, refused = try_arm(Supervisor(CFG, PATH, FENCE))
    assert state == "Armed" and refused == ()


@pytest.mark.parametrize("inputs, check", [
    ({"gps_age_s": 1.5}, "gps_fresh"),
    ({"gps_age_s": math.inf}, "gps_fresh"),
    ({"gps_status": "no_fix"}, "gps_fix"),
    ({"gps_status": "low_quality"}, "gps_quality_hdop"),
    ({"gyro_age_s": 0.5}, "gyro_fresh"),
    ({"gyro_implausible": True}, "gyro_fresh"),
    ({"encoder_age_s": 0.5}, "encoders_fresh"),
    ({"throttle_deg": None, "steering_deg": None}, "encoders_fresh"),
    ({"dac_ack_age_s": math.inf}, "dac_acknowledging"),
    ({"position": (400.0, 0.0)}, "inside_geofence"),
    ({"operator_age_s": 10.0}, "operator_present"),
])
def test_each_failed_check_refuses_the_arm_by_name(inputs: dict[str, Any], check: str) -> None:
    sup = Supervisor(CFG, PATH, FENCE)
    state, refused = try_arm(sup, **inputs)
    assert state == "Idle"
    assert check in refused
    assert any(r["event"] == "arm" and check in r["reasons"] for r in sup.refusals)


@pytest.mark.parametrize("inputs, check", [
    ({"throttle_deg": 60.0}, "throttle_in_envelope"),
    ({"steering_deg": -140.0}, "steering_in_envelope"),
    ({"estop_line": True}, "estop_released"),
])
def test_envelope_and_estop_line_send_even_an_idle_boat_to_recovery_and_fail_the_checks(
    inputs: dict[str, Any], check: str
) -> None:
    """These failsafes apply in every state: the priority transition wins over the arm."""
    sup = Supervisor(CFG, PATH, FENCE)
    out = sup.step(good(0.0, events=frozenset({"arm"}), **inputs))
    assert out.state == "Recovery" and out.transition is not None and out.transition.cause == "failsafe"
    assert check in sup.arming_failures()


def test_no_mission_and_a_bad_envelope_are_refused() -> None:
    sup = Supervisor(CFG, LocalPath(()), None)
    assert "mission_loaded" in try_arm(sup)[1]
    bad_env = dataclasses.replace(CFG.failsafe.envelope, throttle_min_deg=5.0)
    cfg = dataclasses.replace(CFG, failsafe=dataclasses.replace(CFG.failsafe, envelope=bad_env))
    # The arm at 10 deg is inside [5, 50], but an envelope without neutral is not a valid config.
    assert "config_valid" in try_arm(Supervisor(cfg, PATH, None), throttle_deg=10.0)[1]


def test_a_refused_arm_lists_every_failed_check() -> None:
    state, refused = try_arm(Supervisor(CFG, PATH, FENCE), gps_age_s=9.0, gyro_age_s=9.0, encoder_age_s=9.0,
                             dac_ack_age_s=9.0, gps_status="low_quality", operator_age_s=60.0)
    assert state == "Idle"
    assert set(refused) == {"gps_fresh", "gps_quality_hdop", "gyro_fresh", "encoders_fresh", "dac_acknowledging",
                            "operator_present"}


def test_estop_latch_clears_only_with_a_fresh_arm_in_safe() -> None:
    sup = Supervisor(CFG, PATH, None)
    sup.step(good(0.0))
    assert sup.step(good(0.01, events=frozenset({"estop"}))).state == "Recovery"
    assert sup.step(good(0.02)).state == "Safe"  # throttle already at neutral
    # The hardware e-stop line is still pressed: the arm is refused and the latch stays.
    out = sup.step(good(0.03, events=frozenset({"arm"}), estop_line=True))
    assert out.state == "Safe" and "estop_released" in sup.refused
    assert sup.step(good(0.04, events=frozenset({"arm"}))).state == "Armed"


def test_unknown_and_misplaced_events_are_refused_and_named() -> None:
    sup = Supervisor(CFG, PATH, None)
    sup.step(good(0.0))
    out = sup.step(good(0.01, events=frozenset({"launch", "start"})))
    reasons = {r["event"]: r["reasons"] for r in out.refusals}
    assert reasons["launch"] == ["unknown_event"]
    assert reasons["start"] == ["not_in_Idle"]
    assert out.state == "Idle"


def test_a_client_repeating_a_refused_event_leaves_the_supervisors_memory_bounded() -> None:
    """A resume sent every tick for 20 000 ticks while Idle (a ground-station library retrying):
    every refusal is counted, a bounded number kept, and the latest is the last one kept."""
    sup = Supervisor(CFG, PATH, FENCE)
    for k in range(20_000):
        sup.step(good(k * 0.01, events=frozenset({"resume"})))
    assert sup.refusals.total == 20_000
    kept = list(sup.refusals)
    assert len(kept) == 1000 and len(sup.refusals.first(20_000)) == 100
    assert kept[-1] == {"t": 199.99, "event": "resume", "reasons": ["not_in_Idle"]} == sup.refusals[-1]
    assert sup.refusals.since(sup.refusals.total - 2) == kept[-2:]
