"""Tests for supervisor.failsafe: the rules table, debouncing (hold_s), release (clear_s), severity."""

from __future__ import annotations

import ast
import math

import pytest

from common.compiled import source_path
from supervisor.failsafe import (
    RULES,
    Action,
    AngleJumpDetector,
    Geofence,
    GpsJumpDetector,
    point_in_polygon,
    EnvelopeParams,
    FailsafeInputs,
    FailsafeMonitor,
    FailsafeParams,
    Rule,
)
from drivers.ports import Health


def inputs(t: float, **kw) -> FailsafeInputs:
    base = dict(
        t=t,
        estop=False,
        throttle_deg=0.0,
        steering_deg=0.0,
        gps_age_s=0.05,
        gyro_age_s=0.01,
        encoder_age_s=0.01,
        armed=True,
    )
    base.update(kw)
    return FailsafeInputs(**base)


def monitor(**kw) -> FailsafeMonitor:
    return FailsafeMonitor(FailsafeParams(**kw))


def test_all_clear_is_no_action():
    act, events = monitor().update(inputs(0.0))
    assert act is Action.NONE
    assert events == []


def test_estop_is_active_on_the_same_update():
    m = monitor()
    m.update(inputs(0.0))
    act, events = m.update(inputs(0.01, estop=True))
    assert act is Action.RECOVERY
    assert [(e.t, e.condition, e.action) for e in events] == [(0.01, "estop", "recovery")]


def test_estop_applies_even_when_disarmed():
    act, _ = monitor().update(inputs(0.0, estop=True, armed=False))
    assert act is Action.RECOVERY


@pytest.mark.parametrize(
    "field, value, rule",
    [
        ("throttle_deg", 57.5, "throttle_envelope"),
        ("throttle_deg", -20.5, "throttle_envelope"),
        ("steering_deg", 131.0, "steering_envelope"),
        ("steering_deg", -131.0, "steering_envelope"),
    ],
)
def test_envelope_breach_without_hold_is_immediate(field, value, rule):
    act, events = monitor(envelope_hold_s=0.0).update(inputs(0.0, **{field: value}))
    assert act is Action.RECOVERY
    assert [e.condition for e in events] == [rule]


@pytest.mark.parametrize("field, value", [("throttle_deg", 57.0), ("throttle_deg", -20.0), ("steering_deg", 130.0)])
def test_envelope_edges_are_inside(field, value):
    act, _ = monitor().update(inputs(0.0, **{field: value}))
    assert act is Action.NONE


def test_envelope_with_unknown_angle_is_not_a_breach():
    act, _ = monitor().update(inputs(0.0, throttle_deg=None, steering_deg=None))
    assert act is Action.NONE


def test_envelope_breach_waits_for_hold_s():
    m = monitor(envelope_hold_s=0.5)
    t = 0.0
    act, events = m.update(inputs(t, throttle_deg=60.0))
    assert act is Action.NONE and events == []
    for n in range(1, 50):  # 0.01 .. 0.49 s into the breach
        act, events = m.update(inputs(n * 0.01, throttle_deg=60.0))
        assert act is Action.NONE, n
        assert events == []
    act, events = m.update(inputs(0.5, throttle_deg=60.0))
    assert act is Action.RECOVERY
    assert [e.condition for e in events] == ["throttle_envelope"]


def test_envelope_hold_restarts_when_the_breach_clears():
    m = monitor(envelope_hold_s=0.5)
    m.update(inputs(0.0, throttle_deg=60.0))
    m.update(inputs(0.4, throttle_deg=60.0))
    m.update(inputs(0.45, throttle_deg=10.0))  # back inside: the debounce restarts
    act, _ = m.update(inputs(0.5, throttle_deg=60.0))
    assert act is Action.NONE
    act, _ = m.update(inputs(0.99, throttle_deg=60.0))
    assert act is Action.NONE
    act, _ = m.update(inputs(1.0, throttle_deg=60.0))
    assert act is Action.RECOVERY


def test_custom_envelope():
    env = EnvelopeParams(throttle_min_deg=-5.0, throttle_max_deg=30.0)
    act, _ = monitor(envelope=env).update(inputs(0.0, throttle_deg=31.0))
    assert act is Action.RECOVERY


@pytest.mark.parametrize(
    "field, value, rule, action",
    [("gps_age_s", 1.5, "gps_stale", Action.HOLD), ("gps_age_s", 5.5, "gps_lost", Action.RECOVERY),
     ("gyro_age_s", 0.3, "gyro_stale", Action.RECOVERY), ("encoder_age_s", 0.3, "encoder_stale", Action.RECOVERY),
     ("dac_ack_age_s", 0.3, "dac_silent", Action.RECOVERY), ("gyro_implausible", True, "gyro_implausible", Action.RECOVERY),
     ("encoder_implausible", True, "encoder_implausible", Action.RECOVERY),
     ("outside_geofence", True, "geofence", Action.RECOVERY), ("operator_age_s", 3.5, "operator_lost", Action.RECOVERY),
     ("gps_glitch_age_s", 0.5, "gps_glitch", Action.HOLD), ("lateness_s", 0.02, "loop_late", Action.WARN)],
)
def test_sensor_operator_and_loop_rules_only_when_armed(field, value, rule, action):
    disarmed, ev_d = monitor().update(inputs(0.0, armed=False, **{field: value}))
    assert disarmed is Action.NONE and ev_d == []
    armed, ev_a = monitor().update(inputs(0.0, armed=True, **{field: value}))
    assert armed is action
    assert rule in [e.condition for e in ev_a]
    assert next(e.action for e in ev_a if e.condition == rule) == action.name.lower()


@pytest.mark.parametrize(
    "field, value, rule",
    [("gps_age_s", 5.5, "gps_lost"), ("gyro_age_s", 0.3, "gyro_stale"), ("encoder_age_s", 0.3, "encoder_stale"),
     ("operator_age_s", 3.5, "operator_lost"), ("outside_geofence", True, "geofence"), ("lateness_s", 0.1, "loop_overrun"),
     ("dac_ack_age_s", 0.3, "dac_silent")],
)
def test_in_recovery_only_a_silent_dac_is_recorded(field, value, rule):
    """Recovery is not armed; a DAC that stops acknowledging there is a failsafe event all the same
    (the commands to neutral are not arriving): no other sensor rule changes."""
    _, events = monitor().update(inputs(0.0, armed=False, in_recovery=True, **{field: value}))
    assert [e.condition for e in events] == (["dac_silent"] if rule == "dac_silent" else [])


def test_stale_thresholds_are_strict_greater_than():
    act, _ = monitor(gps_stale_s=1.0).update(inputs(0.0, gps_age_s=1.0))
    assert act is Action.NONE
    act, _ = monitor(gps_stale_s=1.0).update(inputs(0.0, gps_age_s=1.0001))
    assert act is Action.HOLD
    act, _ = monitor(gps_lost_s=5.0).update(inputs(0.0, gps_age_s=5.0001))
    assert act is Action.RECOVERY


@pytest.mark.parametrize("status, rule", [("no_fix", "gps_fix_lost"), ("low_quality", "gps_quality")])
def test_gps_status_rules_hold_after_their_debounce(status, rule):
    m = monitor(gps_quality_hold_s=0.5)
    for k in range(50):  # 0.00 .. 0.49 s: debouncing
        act, events = m.update(inputs(k * 0.01, gps_status=status))
        assert act is Action.NONE and events == []
    act, events = m.update(inputs(0.5, gps_status=status))
    assert act is Action.HOLD and [e.condition for e in events] == [rule]


def test_servo_stall_needs_its_hold_time():
    m = monitor(servo_stall_hold_s=0.5)
    assert m.update(inputs(0.0, servo_stalled=True))[0] is Action.NONE
    assert m.update(inputs(0.49, servo_stalled=True))[0] is Action.NONE
    assert m.update(inputs(0.5, servo_stalled=True))[0] is Action.RECOVERY


def test_operator_rule_is_off_without_an_operator_link():
    assert monitor().update(inputs(0.0, operator_age_s=None))[0] is Action.NONE
    assert monitor(operator_timeout_s=3.0).update(inputs(0.0, operator_age_s=3.0))[0] is Action.NONE


def test_loop_overrun_is_recovery_after_its_hold_and_late_alone_is_a_warning():
    m = monitor(loop_late_s=0.01, loop_overrun_s=0.05, loop_overrun_hold_s=0.02)
    act, events = m.update(inputs(0.0, lateness_s=0.1))
    assert act is Action.WARN and [e.condition for e in events] == ["loop_late"]
    assert m.update(inputs(0.01, lateness_s=0.1))[0] is Action.WARN
    act, events = m.update(inputs(0.02, lateness_s=0.1))
    assert act is Action.RECOVERY and [e.condition for e in events] == ["loop_overrun"]


def test_never_received_sensor_is_stale_once_armed():
    # The core passes Health.age: infinite until the first good sample, then the time since it.
    h = Health("gps", 1.0)
    assert h.age(5.0) == math.inf
    h.good(4.2)
    assert h.age(5.0) == pytest.approx(0.8)
    act, _ = monitor().update(inputs(0.0, gps_age_s=Health("gps", 1.0).age(0.0)))
    assert act is Action.RECOVERY


def test_rule_stays_active_until_clear_for_clear_s():
    m = monitor()
    m.update(inputs(0.0, estop=True))
    for t in (0.25, 0.5, 0.75, 1.2):  # clear since t = 0.25; clear_s = 1.0
        act, _ = m.update(inputs(t))
        assert act is Action.RECOVERY, t
        assert "estop" in m.active
    act, _ = m.update(inputs(1.25))
    assert act is Action.NONE
    assert m.active == {}


def test_clear_timer_restarts_when_condition_returns():
    m = monitor()
    m.update(inputs(0.0, estop=True))
    m.update(inputs(0.5))  # clear from 0.5
    act, events = m.update(inputs(1.0, estop=True))  # back before 1.5
    assert act is Action.RECOVERY
    assert events == []  # still the same activation: no new event
    m.update(inputs(1.2))  # clear from 1.2
    act, _ = m.update(inputs(1.6))  # 1.1 s after the first clearing, only 0.4 s after the second
    assert act is Action.RECOVERY
    act, _ = m.update(inputs(2.2))
    assert act is Action.NONE


def test_custom_clear_s():
    rule = Rule("flag", Action.WARN, lambda i, p: i.estop, clear_s=0.0)
    m = FailsafeMonitor(FailsafeParams(), rules=(rule,))
    assert m.update(inputs(0.0, estop=True))[0] is Action.WARN
    assert m.update(inputs(0.01))[0] is Action.NONE  # released on the first clear tick


def _ranked_rules():
    return (
        Rule("warn", Action.WARN, lambda i, p: i.throttle_deg is not None and i.throttle_deg > 1.0, clear_s=0.0),
        Rule("hold", Action.HOLD, lambda i, p: i.steering_deg is not None and i.steering_deg > 1.0, clear_s=0.0),
        Rule("recover", Action.RECOVERY, lambda i, p: i.estop, clear_s=0.0),
    )


@pytest.mark.parametrize(
    "throttle, steering, estop, expected",
    [
        (0.0, 0.0, False, Action.NONE),
        (5.0, 0.0, False, Action.WARN),
        (0.0, 5.0, False, Action.HOLD),
        (5.0, 5.0, False, Action.HOLD),
        (5.0, 0.0, True, Action.RECOVERY),
        (5.0, 5.0, True, Action.RECOVERY),
    ],
)
def test_most_severe_action_wins(throttle, steering, estop, expected):
    m = FailsafeMonitor(FailsafeParams(), rules=_ranked_rules())
    act, _ = m.update(inputs(0.0, throttle_deg=throttle, steering_deg=steering, estop=estop))
    assert act is expected


def test_action_ranking():
    assert Action.NONE < Action.WARN < Action.HOLD < Action.RECOVERY


def test_severity_drops_when_the_worst_rule_releases():
    m = FailsafeMonitor(FailsafeParams(), rules=_ranked_rules())
    assert m.update(inputs(0.0, throttle_deg=5.0, estop=True))[0] is Action.RECOVERY
    assert m.update(inputs(0.01, throttle_deg=5.0))[0] is Action.WARN


def test_events_list_each_rule_once_when_it_becomes_active():
    m = monitor()
    act, events = m.update(inputs(0.0, estop=True, throttle_deg=80.0, gps_age_s=6.0))
    assert act is Action.RECOVERY
    assert [e.condition for e in events] == ["estop", "throttle_envelope", "gps_lost", "gps_stale"]  # table order
    assert [e.action for e in events] == ["recovery", "recovery", "recovery", "hold"]
    assert all(e.t == 0.0 for e in events)
    for n in range(1, 20):  # still active: no repeats
        _, events = m.update(inputs(n * 0.01, estop=True, throttle_deg=80.0, gps_age_s=6.0))
        assert events == []
    _, events = m.update(inputs(0.2, estop=True, throttle_deg=80.0, gps_age_s=6.0, steering_deg=140.0))
    assert [e.condition for e in events] == ["steering_envelope"]  # only the new one


def test_event_again_after_release_and_reactivation():
    m = monitor()
    m.update(inputs(0.0, estop=True))
    m.update(inputs(0.1))
    m.update(inputs(1.2))  # released (clear since 0.1 for 1.1 s)
    assert m.active == {}
    _, events = m.update(inputs(1.3, estop=True))
    assert [e.condition for e in events] == ["estop"]


def test_reset_clears_everything():
    m = monitor(envelope_hold_s=0.5)
    m.update(inputs(0.0, estop=True, throttle_deg=70.0))
    m.reset()
    assert m.active == {}
    act, events = m.update(inputs(0.1, throttle_deg=70.0))
    assert act is Action.NONE  # the hold restarts after reset
    assert events == []


def test_rules_table_names_and_actions():
    names = [r.name for r in RULES]
    assert {"estop", "throttle_envelope", "steering_envelope", "gps_stale", "gyro_stale", "encoder_stale"} <= set(names)
    assert names[0] == "estop"
    assert len(set(names)) == len(names)
    assert all(r.doc for r in RULES)
    # Ranked: the table lists the rules from the most severe action down.
    actions = [r.action for r in RULES]
    assert actions == sorted(actions, reverse=True)
    assert {Action.WARN, Action.HOLD, Action.RECOVERY} <= set(actions)
    # Every rule is documented in the module's table.
    import supervisor.failsafe as fs

    doc = ast.get_docstring(ast.parse(source_path(fs.__name__).read_text())) or ""  # (compiled: no __doc__)
    assert all(r.name in doc for r in RULES)


def test_gps_jump_detector_ignores_spikes_and_motion_and_sees_a_jump():
    d = GpsJumpDetector(jump_m=15.0)
    x = 0.0
    for k in range(20):  # 5 m/s east at 10 Hz, with the velocity known
        x += 0.5
        assert not d.add(k * 0.1, x, 0.0, (5.0, 0.0))
    assert not d.add(2.0, x + 0.5 + 8.0, 0.0, (5.0, 0.0))  # an 8 m multipath spike
    assert not d.add(2.1, x + 1.0, 0.0, (5.0, 0.0))  # back (9.5 m from the spike's prediction)
    assert d.add(2.2, x + 1.5 + 40.0, 0.0, (5.0, 0.0))  # a 40 m jump
    assert d.age(2.2) == 0.0 and d.age(3.0) == pytest.approx(0.8)
    assert not d.add(2.3, x + 2.0 + 40.0, 0.0, (5.0, 0.0))  # consistent after the jump


def test_angle_jump_detector_allows_the_servo_speed_only():
    d = AngleJumpDetector(max_rate_deg_s=250.0, margin_deg=1.0)
    assert not d.add(0.0, 0.0, 0.0)
    assert not d.add(0.01, 1.0, -1.0)  # 100 deg/s: a servo moving at full speed
    assert not d.add(0.02, 4.4, -1.0)  # 3.4 deg in 10 ms: within 250 deg/s + 1 deg
    assert d.add(0.03, 24.4, -1.0)  # a 20 deg miscount
    assert d.add(0.04, 24.4, 10.0)  # on the steering axis too


def test_two_encoder_frames_read_on_one_tick_are_a_frame_period_apart():
    """An adapter batches frames: two read on the same tick (the same receive time) were sent one
    period apart (their sequence numbers say so), so a wheel slewing at 108 deg/s is no jump."""
    d = AngleJumpDetector(max_rate_deg_s=150.0, margin_deg=1.0, frame_period_s=0.01)
    assert not d.add(1.0, 0.0, 0.0, 0x7E)
    assert not d.add(1.0, 0.0, 1.08, 0x7F)  # the same tick: 1.08 deg in one 10 ms frame period
    assert not d.add(1.02, 0.0, 2.16 + 1.5, 0x81)  # a frame lost: two periods, 3.0 deg allowed + margin
    assert not d.add(1.02, 0.0, 2.16 + 1.5 + 1.4, 0x82 & 0xFF)
    assert d.add(1.02, 0.0, 30.0, 0x83)  # a miscount is still one
    wrap = AngleJumpDetector(max_rate_deg_s=150.0, margin_deg=1.0, frame_period_s=0.01)
    assert not wrap.add(2.0, 5.0, 0.0, 0xFF)
    assert not wrap.add(2.0, 6.4, 0.0, 0x00)  # the sequence wraps: still one period
    legacy = AngleJumpDetector(max_rate_deg_s=150.0, margin_deg=1.0)  # without the period: receive times only
    assert not legacy.add(1.0, 0.0, 0.0, 1)
    assert legacy.add(1.0, 0.0, 1.08, 2)


def test_geofence_inclusion_and_exclusion():
    square = ((0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0))
    hole = ((4.0, 4.0), (6.0, 4.0), (6.0, 6.0), (4.0, 6.0))
    fence = Geofence(((square, True), (hole, False)))
    assert not fence.breached(2.0, 2.0)
    assert fence.breached(5.0, 5.0)  # inside the exclusion polygon
    assert fence.breached(12.0, 5.0)  # outside the inclusion polygon
    assert point_in_polygon(5.0, 5.0, square) and not point_in_polygon(-1.0, 5.0, square)


def test_envelope_validate():
    assert EnvelopeParams().validate() is None
    assert EnvelopeParams(throttle_min_deg=10.0, throttle_max_deg=5.0).validate() is not None
    assert "neutral" in EnvelopeParams(throttle_min_deg=1.0, throttle_max_deg=5.0).validate()


def test_clear_s_releases_exactly_clear_s_after_clearing_on_a_tick_grid():
    m = monitor()
    m.update(inputs(15 * 0.01, estop=True))
    m.update(inputs(16 * 0.01))  # clear from t = 0.16
    act, _ = m.update(inputs(116 * 0.01))  # exactly clear_s = 1.0 later on the 100 Hz grid
    assert act is Action.NONE


def test_one_tick_later_than_a_stall_is_loop_overrun_at_once():
    m = monitor(loop_late_s=0.01, loop_overrun_s=0.05, loop_overrun_hold_s=0.02, loop_stall_s=0.2)
    act, events = m.update(inputs(0.0, lateness_s=0.15))  # a hiccup: late, not yet an overrun
    assert act is Action.WARN and [e.condition for e in events] == ["loop_late"]
    m.update(inputs(0.01))  # on time again
    m = monitor(loop_late_s=0.01, loop_overrun_s=0.05, loop_overrun_hold_s=0.02, loop_stall_s=0.2)
    act, events = m.update(inputs(5.0, lateness_s=5.0))  # the first tick after a 5 s stall
    assert act is Action.RECOVERY and "loop_overrun" in [e.condition for e in events]
