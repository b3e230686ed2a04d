"""Failsafe scenarios on simulated time, in the manner of PX4's failsafe tests (``hil.sim.faults``).

Each fault is injected during a mission (Tracking from 17 s; the fault at 30 s) through the same
``run_headless`` the CLI's ``--inject`` uses.  Every test asserts the chart's state sequence, the
rule and action chosen, the timing against the rule's threshold (within one control tick), and
the actuator commands during recovery: the throttle arm within the recovery profile's rate limit,
the steering at 0 V.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import pytest

from hil.core.config import DEFAULT_MISSION

from hil.sim.config import load_config
from hil.sim.faults import EXPECTED_RULES, KINDS, FaultSpecError, parse_injection, parse_injections
from hil.sim.harness import build_sim_core
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

T_FAULT = 30.0
TICK = 0.01
CFG = load_config()
FS = CFG.supervisor.failsafe
LIMIT = CFG.supervisor.recovery_motion.max_rate_deg_s


@dataclass
class Row:
    t: float
    state: str
    throttle_volts: float
    steering_volts: float
    gps_status: str
    gyro_last: float | None
    encoder_last: float | None
    ack_last: float | None
    operator_last: float | None


@dataclass
class Run:
    summary: dict[str, Any]
    rows: list[Row] = field(default_factory=list)

    def states(self) -> list[str]:
        """The chart's states in order, each once."""
        out: list[str] = []
        for r in self.rows:
            if not out or out[-1] != r.state:
                out.append(r.state)
        return out

    def first(self, state: str) -> Row:
        return next(r for r in self.rows if r.state == state)

    def failsafe(self, condition: str) -> dict[str, Any]:
        return next(f for f in self.summary["failsafes"] if f["condition"] == condition)

    def before(self, t: float) -> Row:
        """The last row before ``t``."""
        return [r for r in self.rows if r.t < t - 1e-9][-1]


def run(specs: list[str], duration_s: float = 45.0, seed: int = 1, sea_state: int = 2) -> Run:
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, sea_state, seed)
    core = harness.core
    out = Run({})

    def probed(t: float) -> None:  # after each tick's update and write
        cmd = core.state.command
        out.rows.append(Row(t, core.supervisor.chart.active, cmd.throttle_volts, cmd.steering_volts, core.gps_status,
                            core.gyro.health.last_good_t, core.encoders.health.last_good_t, core.servo.last_ack_t,
                            core.operator_last_seen_t))

    out.summary = run_headless(CFG, mission, seed=seed, sea_state=sea_state, duration_s=duration_s, harness=harness,
                               injections=parse_injections(specs), after_tick=[probed])
    return out


def assert_recovery_commands(r: Run, reaches_safe: bool = True) -> None:
    """Steering at 0 V throughout Recovery; the throttle arm within the profile's limit once it has
    come within it (it cannot stop at once: Recovery starts from wherever the arm was going)."""
    rec = [row for row in r.rows if row.state == "Recovery"]
    assert rec, "never in Recovery"
    assert all(row.steering_volts == 0.0 for row in rec)
    s = r.summary["recovery"]
    assert s["max_throttle_rate_deg_s"] <= 1.1 * LIMIT  # the generic SMC tracks the profile to within 10 %
    if reaches_safe:
        assert s["safe_t"] is not None and r.states()[-1] == "Safe"
        assert all(row.throttle_volts == 0.0 and row.steering_volts == 0.0 for row in r.rows if row.state == "Safe")


def test_every_kind_has_expected_rules_that_exist() -> None:
    from supervisor.failsafe import RULES

    names = {rule.name for rule in RULES}
    assert set(EXPECTED_RULES) == set(KINDS)
    assert all(set(rules) <= names for rules in EXPECTED_RULES.values())


@pytest.mark.parametrize("text, message", [
    ("gps-loss", "expected KIND@T"), ("nope@3", "unknown kind"), ("gps-loss@3+0", "positive"),
    ("gps-loss@x", "expected KIND@T"),
])
def test_bad_injection_specs_are_refused_with_a_message(text: str, message: str) -> None:
    with pytest.raises(FaultSpecError, match=message):
        parse_injection(text)


def test_injection_spec_with_and_without_duration() -> None:
    assert parse_injection("gps-jump@12.5+3").end_s == pytest.approx(15.5)
    assert math.isinf(parse_injection("estop@40").duration_s)


def test_estop_reaches_recovery_on_the_tick_and_safe_with_the_profile() -> None:
    r = run(["estop@30"])
    assert r.states() == ["Idle", "Armed", "InitialHeading", "Tracking", "Recovery", "Safe"]
    assert r.first("Recovery").t == pytest.approx(T_FAULT)
    assert r.summary["fault_to_action"][0] == {"kind": "estop", "t": 30.0, "condition": "estop", "action": "recovery",
                                               "delay_s": 0.0, "delay_ticks": 0}
    assert_recovery_commands(r)


def test_geofence_breach_is_recovery_on_the_tick() -> None:
    r = run(["geofence@30"])
    assert r.failsafe("geofence")["t"] == pytest.approx(T_FAULT)
    assert r.first("Recovery").t == pytest.approx(T_FAULT)
    assert_recovery_commands(r)


def test_overrun_warns_at_once_and_recovers_after_the_hold() -> None:
    r = run(["overrun@30"])
    assert r.failsafe("loop_late") == {"t": 30.0, "condition": "loop_late", "action": "warn"}
    assert r.failsafe("loop_overrun")["t"] == pytest.approx(T_FAULT + FS.loop_overrun_hold_s)
    assert r.first("Recovery").t == pytest.approx(T_FAULT + FS.loop_overrun_hold_s)
    assert_recovery_commands(r)


def test_gyro_silence_is_recovery_one_stale_time_after_the_last_sample() -> None:
    r = run(["gyro-stale@30"])
    k = r.first("Recovery")
    last = r.before(k.t).gyro_last
    assert last is not None and last <= T_FAULT
    assert FS.gyro_stale_s < k.t - last <= FS.gyro_stale_s + TICK + 1e-9
    assert r.failsafe("gyro_stale")["action"] == "recovery"
    assert_recovery_commands(r)


def test_dac_silence_is_recovery_one_ack_timeout_after_the_last_ack() -> None:
    r = run(["dac-silent@30"])
    k = r.first("Recovery")
    last = r.before(k.t).ack_last
    assert last is not None and last <= T_FAULT + TICK
    assert FS.dac_ack_timeout_s < k.t - last <= FS.dac_ack_timeout_s + TICK + 1e-9
    assert_recovery_commands(r)


def test_encoder_silence_is_recovery_and_no_servoing_without_feedback() -> None:
    r = run(["encoder-stale@30"])
    k = r.first("Recovery")
    last = r.before(k.t).encoder_last
    assert last is not None
    assert FS.encoder_stale_s < k.t - last <= FS.encoder_stale_s + TICK + 1e-9
    # Without encoder feedback nothing is servoed: both amplifiers at 0 V, so the arm is not brought
    # to neutral and the chart stays in Recovery (it cannot confirm neutral).
    assert all(row.throttle_volts == 0.0 and row.steering_volts == 0.0 for row in r.rows if row.t >= k.t)
    assert r.states()[-1] == "Recovery"
    assert r.summary["recovery"]["safe_t"] is None


def test_encoder_miscount_is_recovery_on_the_next_frame_and_the_encoder_is_not_trusted() -> None:
    r = run(["encoder-jump@30"])
    f = r.failsafe("encoder_implausible")
    assert T_FAULT < f["t"] <= T_FAULT + 2 * TICK  # the node's next frame (100 Hz) carries the miscount
    k = r.first("Recovery")
    assert k.t == f["t"]
    assert all(row.throttle_volts == 0.0 and row.steering_volts == 0.0 for row in r.rows if row.t >= k.t)


def test_gps_fix_loss_holds_then_recovers_when_it_lasts() -> None:
    r = run(["gps-loss@30"])
    first_no_fix = next(row.t for row in r.rows if row.gps_status == "no_fix")
    assert T_FAULT < first_no_fix <= T_FAULT + 0.2  # the receiver's next epoch (10 Hz) plus its latency
    hold = r.failsafe("gps_fix_lost")
    assert hold["action"] == "hold"
    assert abs(hold["t"] - (first_no_fix + FS.gps_quality_hold_s)) <= TICK + 1e-9
    assert r.first("Hold").t == hold["t"]
    lost = r.failsafe("gps_lost")
    assert lost["action"] == "recovery"
    assert r.states() == ["Idle", "Armed", "InitialHeading", "Tracking", "Hold", "Recovery", "Safe"]
    # Hold coasts: the throttle arm goes toward neutral, the wheel is held (driven, not 0 V).
    held = [row for row in r.rows if row.state == "Hold"]
    assert any(row.steering_volts != 0.0 for row in held)
    assert_recovery_commands(r)


def test_gps_hdop_degradation_holds_after_its_debounce() -> None:
    r = run(["gps-hdop@30+3"], duration_s=40.0)
    first_bad = next(row.t for row in r.rows if row.gps_status == "low_quality")
    hold = r.failsafe("gps_quality")
    assert hold["action"] == "hold"
    assert abs(hold["t"] - (first_bad + FS.gps_quality_hold_s)) <= TICK + 1e-9
    assert r.states()[-1] == "Hold"  # 3 s is shorter than gps_lost_s: no recovery
    assert "gps_lost" not in [f["condition"] for f in r.summary["failsafes"]]


def test_gps_jump_holds_on_the_fix_that_jumped() -> None:
    r = run(["gps-jump@30"], duration_s=36.0)
    hold = r.failsafe("gps_glitch")
    assert T_FAULT < hold["t"] <= T_FAULT + 0.2
    assert r.first("Hold").t == hold["t"]
    assert r.states()[-1] == "Hold"


def test_seized_steering_servo_is_recovery_after_the_stall_hold() -> None:
    r = run(["servo-stuck@30"])
    f = r.failsafe("servo_stalled")
    assert f["action"] == "recovery"
    assert T_FAULT + FS.servo_stall_hold_s <= f["t"] <= T_FAULT + 5.0
    assert_recovery_commands(r)


def test_operator_silence_is_recovery_one_timeout_after_the_last_heartbeat() -> None:
    r = run(["operator-lost@30"])
    k = r.first("Recovery")
    last = r.before(k.t).operator_last
    assert last is not None and T_FAULT - 0.1 - 1e-9 <= last < T_FAULT
    assert FS.operator_timeout_s < k.t - last <= FS.operator_timeout_s + TICK + 1e-9
    assert_recovery_commands(r)


def test_hold_resumes_only_once_the_cause_has_cleared() -> None:
    """A 0.5 s GPS jump: Hold; a resume while the glitch rule is active is refused by name; a resume
    after it has cleared (window + clear time) returns to Tracking."""
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 2, 1)
    core = harness.core

    def operator(t: float) -> None:
        if abs(t - 31.0) < 1e-9 or abs(t - 36.0) < 1e-9:
            core.post_event("resume")

    s = run_headless(CFG, mission, seed=1, sea_state=2, duration_s=40.0, harness=harness,
                     injections=parse_injections(["gps-jump@30+0.5"]), hooks=[operator])
    states = [e["to"] for e in s["events"]]
    assert states[-2:] == ["Hold", "Tracking"]
    refused = [r for r in s["refusals"] if r["event"] == "resume"]
    assert refused and refused[0]["t"] == pytest.approx(31.0) and "gps_glitch" in refused[0]["reasons"]
    assert s["events"][-1]["t"] == pytest.approx(36.0) and s["events"][-1]["cause"] == "operator resume tracking"


def test_resumed_tracking_restarts_the_surge_speed_filter_at_the_speed_then() -> None:
    """After Hold the surge SMC's speed low-pass starts again at the speed of the first tick back in
    Tracking, not at the speed it last saw six seconds (and a slowdown) before."""
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 2, 1)
    core = harness.core
    seen: list[tuple[float, str, float | None, float | None]] = []

    def operator(t: float) -> None:
        if abs(t - 36.0) < 1e-9:
            core.post_event("resume")

    def after_tick(t: float) -> None:
        out = core.state.output
        sup = core.supervisor
        seen.append((t, sup.chart.active, sup._surge.speed_f, out.speed if out is not None else None))

    run_headless(CFG, mission, seed=1, sea_state=2, duration_s=37.0, harness=harness,
                 injections=parse_injections(["gps-jump@30+0.5"]), hooks=[operator], after_tick=[after_tick])
    assert CFG.supervisor.surge.speed_filter_tau_s > 0.0
    before = [row for row in seen if row[1] == "Tracking" and row[0] < 30.0][-1]
    back = next(row for row in seen if row[1] == "Tracking" and row[0] >= 36.0)
    assert back[3] is not None and back[2] == back[3]  # restarted at the measured speed
    assert abs(before[2] - back[3]) > 0.1  # (the Hold slowed the boat: a stale start would differ)


def test_rearm_after_estop_needs_a_fresh_arm_and_then_runs_again() -> None:
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 1, 1)
    core = harness.core

    def operator(t: float) -> None:
        if abs(t - 12.0) < 1e-9:
            core.post_event("arm")  # during Recovery: refused, not queued
        if abs(t - 25.0) < 1e-9:
            core.post_event("arm")  # in Safe: a fresh arm
        if abs(t - 32.0) < 1e-9:
            core.post_event("start")

    s = run_headless(CFG, mission, seed=1, sea_state=1, duration_s=45.0, harness=harness,
                     injections=parse_injections(["estop@10"]), hooks=[operator], stop_when_done=False)
    to = [(e["to"], e["t"]) for e in s["events"]]
    assert [x for x, _ in to] == ["Armed", "InitialHeading", "Recovery", "Safe", "Armed", "InitialHeading", "Tracking"]
    assert dict(to)["Recovery"] == pytest.approx(10.0)
    assert any(r["event"] == "arm" and r["t"] == pytest.approx(12.0) for r in s["refusals"])
    assert s["failsafes"] == [{"t": 10.0, "condition": "estop", "action": "recovery"}]


def test_a_second_safe_after_a_rearm_waits_its_own_settling_time_before_the_run_stops() -> None:
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 1, 1)
    core = harness.core

    def operator(t: float) -> None:
        if abs(t - 20.0) < 1e-9:
            core.post_event("arm")  # in Safe since about 14.5 s
        if abs(t - 24.0) < 1e-9:
            core.post_event("estop")

    s = run_headless(CFG, mission, seed=1, sea_state=1, duration_s=80.0, harness=harness,
                     injections=parse_injections(["estop@10"]), hooks=[operator])
    to = [(e["to"], e["t"]) for e in s["events"]]
    assert [x for x, _ in to][-3:] == ["Armed", "Recovery", "Safe"]
    second_safe = to[-1][1]
    assert s["stopped_by"] == "safe"
    assert s["sim_time_s"] == pytest.approx(second_safe + CFG.scenario.stop_after_done_s, abs=0.05)


def test_the_hardware_estop_line_on_the_dac_node_reaches_recovery_and_blocks_the_rearm() -> None:
    """The switch wired to the DAC node: its level rides on DAC_STATUS; pressed at 30 s."""
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 2, 1)
    core, world = harness.core, harness.world

    def operator(t: float) -> None:
        if abs(t - 30.0) < 1e-9:
            world.dac.estop_input = True
        if abs(t - 40.0) < 1e-9:
            core.post_event("arm")  # still pressed: refused

    s = run_headless(CFG, mission, seed=1, sea_state=2, duration_s=41.0, harness=harness, hooks=[operator],
                     stop_when_done=False)
    f = s["failsafes"][0]
    assert f["condition"] == "estop" and 30.0 < f["t"] <= 30.03  # the next DAC_STATUS, one tick later
    assert [e["to"] for e in s["events"]][-2:] == ["Recovery", "Safe"]
    refused = [r for r in s["refusals"] if r["event"] == "arm"]
    assert refused and "estop_released" in refused[-1]["reasons"]


def test_a_boat_driven_out_of_the_mission_geofence_is_sent_to_recovery() -> None:
    """No injection: point-to-point at 20 deg throttle runs the boat straight out of the .plan's fence."""
    from supervisor.modes import parse_mode_spec

    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 1, 1)
    core = harness.core
    fence = core.supervisor.geofence
    assert fence is not None
    outside_at: list[float] = []

    def watch(t: float) -> None:
        est = core.state.estimates.get("smo")
        if est is not None and not outside_at and fence.breached(est.positions[0], est.positions[1]):
            outside_at.append(t)

    s = run_headless(CFG, mission, seed=1, sea_state=1, duration_s=90.0, harness=harness, after_tick=[watch],
                     mode=parse_mode_spec("point_to_point:throttle_deg=20,steering_deg=-15"))
    f = next(f for f in s["failsafes"] if f["condition"] == "geofence")
    assert f["action"] == "recovery"
    assert outside_at and f["t"] == pytest.approx(outside_at[0], abs=1e-6)  # the tick the estimate left it
    assert s["final_state"] == "Safe" and s["recovery"]["max_throttle_rate_deg_s"] <= 1.1 * LIMIT


def test_a_hold_not_resumed_times_out_into_recovery() -> None:
    """The chart's temporal guard: Hold --after(hold_timeout_s)--> Recovery."""
    import dataclasses

    cfg = dataclasses.replace(CFG, supervisor=dataclasses.replace(CFG.supervisor, hold_timeout_s=3.0))
    s = run_headless(cfg, load_plan(DEFAULT_MISSION), seed=1, sea_state=2, duration_s=45.0,
                     injections=parse_injections(["gps-jump@30"]))
    hold = next(e for e in s["events"] if e["to"] == "Hold")
    rec = next(e for e in s["events"] if e["to"] == "Recovery")
    assert rec["cause"] == "hold timed out (no resume)"
    assert rec["t"] == pytest.approx(hold["t"] + 3.0, abs=1e-6)
    assert s["final_state"] == "Safe"


def _rearm_after(fault: str) -> tuple[list[str], list[float]]:
    """The default mission with ``fault`` while tracking, a fresh arm at 170 s and a start at 176 s:
    the chart's states and the heading's error against the truth (deg) from the start on."""
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 1, 1)
    core = harness.core
    errors: list[float] = []

    def operator(t: float) -> None:
        if abs(t - 170.0) < 1e-9:
            core.post_event("arm")
        if abs(t - 176.0) < 1e-9:
            core.post_event("start")
        if t > 176.5 and core.heading.known:
            errors.append(abs(math.degrees(math.remainder(core.heading.psi - harness.world.truth().psi, math.tau))))

    s = run_headless(CFG, mission, seed=1, sea_state=1, duration_s=240.0, harness=harness,
                     injections=parse_injections([fault]), hooks=[operator], stop_when_done=False)
    return [x["to"] for x in s["events"]], errors


def test_a_start_after_a_rearm_keeps_the_heading_the_gyro_carried_through_safe() -> None:
    """E-stop while tracking (the heading known, the boat turned since its leg), Safe, a fresh arm
    and a start: the start needs no leg (the heading is known) and the heading must stay the
    boat's, not jump back to the one it had at the first leg's start."""
    to, errors = _rearm_after("estop@150")
    assert to[-4:] == ["Recovery", "Safe", "Armed", "Tracking"], to  # no second leg: the heading is known
    assert errors and max(errors) < 5.0, max(errors)


def test_a_rearm_after_a_gyro_gap_flies_the_initial_heading_leg_again() -> None:
    """The gyro stale for 3 s while tracking: what the boat turned then is not in the integrated
    heading, so the re-arm forgets it and the start flies the leg again, ending on the true heading."""
    to, errors = _rearm_after("gyro-stale@150+3")
    assert to[-5:] == ["Recovery", "Safe", "Armed", "InitialHeading", "Tracking"], to
    assert errors and max(errors) < 5.0, max(errors)
def test_the_servo_health_is_the_dac_nodes_acknowledgement_not_the_last_command_sent() -> None:
    """Field finding 3: with the DAC node silent the commands still go out; the servo's health
    (the cockpit's ``servo`` age, /health's ``servo.age_s``) must show the node stale."""
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 2, 1)
    core = harness.core
    seen: dict[float, dict[str, Any]] = {}

    def probed(t: float) -> None:
        for at in (29.5, 31.0):
            if at not in seen and t >= at - 1e-9:
                seen[at] = {**core.health_snapshot(t)["servo"], "ack": core.servo.last_ack_t, "t": t}

    summary = run_headless(CFG, mission, seed=1, sea_state=2, duration_s=31.5, harness=harness,
                           injections=parse_injections(["dac-silent@30"]), after_tick=[probed])
    before, after = seen[29.5], seen[31.0]
    assert before["state"] == "ok" and before["age_s"] <= FS.dac_ack_timeout_s
    assert after["state"] == "stale"
    assert after["age_s"] == pytest.approx(after["t"] - after["ack"], abs=1e-3) and after["age_s"] > 0.9
    assert after["accepted"] > before["accepted"]  # the commands kept going out
    assert summary["health"]["servo"]["state"] == "stale"


def test_a_dac_that_goes_silent_in_recovery_is_a_failsafe_event() -> None:
    """Field finding 3: the e-stop at 30 s, the DAC node silent from 30.5 s while Recovery brings
    the throttle to neutral: dac_silent is recorded (the cockpit then points at the kill switch)."""
    r = run(["estop@30", "dac-silent@30.5"], duration_s=36.0)
    f = r.failsafe("dac_silent")
    assert f["action"] == "recovery"
    last = r.before(f["t"]).ack_last
    assert last is not None and FS.dac_ack_timeout_s < f["t"] - last <= FS.dac_ack_timeout_s + TICK + 1e-9
    assert next(row for row in r.rows if row.t >= f["t"] - 1e-9).state == "Recovery"
    assert r.states() == ["Idle", "Armed", "InitialHeading", "Tracking", "Recovery", "Safe"]  # (the sim's node drives on)
