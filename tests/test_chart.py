"""Tests for supervisor.chart (the table-driven hierarchical chart) and the boat's chart in supervisor.supervisor."""

from __future__ import annotations

from collections import deque

import pytest

from supervisor.chart import Chart, StateSpec, TransitionSpec
from supervisor.supervisor import STATES, TRANSITIONS, build_chart


class Ctx:
    """Records every action; guards are flags set by the test."""

    def __init__(self) -> None:
        self.log: list[str] = []
        self.flags: dict[str, bool] = {}
        self.guard_calls: list[tuple[str, float]] = []

    def __getattr__(self, name: str):
        if name.startswith("action_"):
            return lambda t, _n=name[len("action_"):]: self.log.append(_n)
        if name.startswith("guard_"):
            key = name[len("guard_"):]

            def guard(t: float, _k=key) -> bool:
                self.guard_calls.append((_k, t))
                return self.flags.get(_k, False)

            return guard
        raise AttributeError(name)


# P { A (initial), B }  and Out, outside P.
SMALL_STATES = (
    StateSpec("P", initial="A", entry="enter_P", exit="exit_P", during="during_P"),
    StateSpec("A", parent="P", entry="enter_A", exit="exit_A", during="during_A"),
    StateSpec("B", parent="P", entry="enter_B", exit="exit_B", during="during_B"),
    StateSpec("Out", entry="enter_Out", exit="exit_Out", during="during_Out"),
)
SMALL_TRANSITIONS = (
    TransitionSpec("P", "Out", guard="kill", cause="killed", priority=True),
    TransitionSpec("P", "Out", event="x", cause="parent x"),  # listed before A's own "x"
    TransitionSpec("A", "B", event="go", cause="go"),
    TransitionSpec("A", "B", event="x", cause="child x"),
    TransitionSpec("B", "A", guard="back"),
    TransitionSpec("P", "Out", event="leave"),
    TransitionSpec("Out", "P", after_s=2.0, cause="timeout"),
)


def small_chart() -> tuple[Chart, Ctx]:
    chart = Chart(SMALL_STATES, SMALL_TRANSITIONS, initial="P")
    ctx = Ctx()
    chart.start(0.0, ctx)
    return chart, ctx


def ev(*names: str) -> frozenset[str]:
    return frozenset(names)


# -------------------------------------------------------------------- entry / exit order
def test_start_enters_outermost_first_and_lands_on_initial_leaf():
    chart, ctx = small_chart()
    assert chart.active == "A"
    assert ctx.log == ["enter_P", "enter_A"]
    assert chart.in_state("P") and chart.in_state("A") and not chart.in_state("B")


def test_sibling_transition_keeps_the_parent():
    chart, ctx = small_chart()
    ctx.log.clear()
    rec = chart.step(1.0, ev("go"), ctx)
    assert chart.active == "B"
    assert ctx.log == ["exit_A", "enter_B", "during_B"]  # P is neither exited nor entered
    assert (rec.t, rec.source, rec.target, rec.cause) == (1.0, "A", "B", "go")


def test_leaving_the_composite_exits_innermost_first():
    chart, ctx = small_chart()
    chart.step(1.0, ev("go"), ctx)
    ctx.log.clear()
    rec = chart.step(2.0, ev("leave"), ctx)
    assert chart.active == "Out"
    assert ctx.log == ["exit_B", "exit_P", "enter_Out", "during_Out"]
    assert (rec.source, rec.target) == ("B", "Out")
    assert rec.cause == "leave"  # no cause: the label


def test_entering_the_composite_enters_outermost_first():
    chart, ctx = small_chart()
    chart.step(1.0, ev("leave"), ctx)
    ctx.log.clear()
    chart.step(3.0, ev(), ctx)  # after(2 s) in Out
    assert chart.active == "A"
    assert ctx.log == ["exit_Out", "enter_P", "enter_A", "during_A"]


def test_during_runs_for_the_active_leaf_when_nothing_fires():
    chart, ctx = small_chart()
    ctx.log.clear()
    assert chart.step(0.5, ev(), ctx) is None
    assert ctx.log == ["during_A"]


# ---------------------------------------------------------------- hierarchy, priority
def test_parent_transition_applies_to_each_child():
    for setup in ((), ("go",)):
        chart, ctx = small_chart()
        for e in setup:
            chart.step(0.5, ev(e), ctx)
        leaf = chart.active
        rec = chart.step(1.0, ev("leave"), ctx)
        assert chart.active == "Out"
        assert rec.source == leaf


def test_child_transition_wins_over_parent_on_the_same_event():
    chart, ctx = small_chart()
    rec = chart.step(1.0, ev("x"), ctx)
    assert chart.active == "B"
    assert rec.cause == "child x"


def test_parent_transition_fires_when_the_child_has_none_for_the_event():
    chart, ctx = small_chart()
    chart.step(1.0, ev("go"), ctx)  # in B, which has no "x"
    rec = chart.step(2.0, ev("x"), ctx)
    assert chart.active == "Out"
    assert rec.cause == "parent x"


def test_priority_transition_wins_over_the_childs_own():
    chart, ctx = small_chart()
    ctx.flags["kill"] = True
    rec = chart.step(1.0, ev("go", "x"), ctx)
    assert chart.active == "Out"
    assert rec.cause == "killed"
    assert rec.source == "A"


def test_at_most_one_transition_per_step():
    chart, ctx = small_chart()
    ctx.flags["back"] = True  # B -> A would be enabled right after A -> B
    chart.step(1.0, ev("go"), ctx)
    assert chart.active == "B"
    chart.step(1.01, ev(), ctx)
    assert chart.active == "A"


# ---------------------------------------------------------------- temporal, events, guards
def test_after_s_measures_time_since_the_source_was_entered():
    chart, ctx = small_chart()
    chart.step(10.0, ev("leave"), ctx)  # Out entered at t = 10
    assert chart.step(11.999, ev(), ctx) is None
    assert chart.active == "Out"
    assert chart.time_in("Out", 11.5) == pytest.approx(1.5)
    rec = chart.step(12.0, ev(), ctx)
    assert chart.active == "A"
    assert rec.cause == "timeout"


def test_after_s_restarts_on_reentry():
    chart, ctx = small_chart()
    chart.step(1.0, ev("leave"), ctx)
    chart.step(3.0, ev(), ctx)  # back in P/A at t = 3
    chart.step(3.5, ev("leave"), ctx)  # Out again at t = 3.5
    chart.step(5.0, ev(), ctx)
    assert chart.active == "Out"  # only 1.5 s in Out this time
    chart.step(5.5, ev(), ctx)
    assert chart.active == "A"


def test_event_transitions_need_their_event():
    chart, ctx = small_chart()
    chart.step(1.0, ev("unrelated"), ctx)
    assert chart.active == "A"
    chart.step(2.0, ev("unrelated", "go"), ctx)
    assert chart.active == "B"


def test_guard_names_are_resolved_on_the_context_with_the_time():
    chart, ctx = small_chart()
    chart.step(1.0, ev("go"), ctx)
    chart.step(2.0, ev(), ctx)
    assert chart.active == "B"  # guard_back() returned False
    assert ("back", 2.0) in ctx.guard_calls
    ctx.flags["back"] = True
    rec = chart.step(3.0, ev(), ctx)
    assert chart.active == "A"
    assert rec.cause == "[back]"


def test_missing_guard_method_is_an_error():
    class Bare:
        def __getattr__(self, name):
            if name.startswith("action_"):
                return lambda t: None
            raise AttributeError(name)

    chart = Chart(SMALL_STATES, SMALL_TRANSITIONS, initial="P")
    chart.start(0.0, Bare())
    with pytest.raises(AttributeError):
        chart.step(1.0, ev(), Bare())


def test_unknown_states_are_rejected():
    with pytest.raises(ValueError, match="unknown state Nowhere"):
        Chart(SMALL_STATES, (TransitionSpec("A", "Nowhere"),), initial="P")
    with pytest.raises(ValueError, match="unknown parent"):
        Chart((StateSpec("A", parent="Ghost"),), (), initial="A")


def test_lineage():
    chart, _ = small_chart()
    assert chart.lineage("B") == ["B", "P"]
    assert chart.lineage("Out") == ["Out"]


# ----------------------------------------------------------------------------- mermaid
def test_transition_labels():
    assert TransitionSpec("A", "B", event="go").label() == "go"
    assert TransitionSpec("A", "B", guard="ok").label() == "[ok]"
    assert TransitionSpec("A", "B", after_s=2.0).label() == "after(2 s)"
    assert TransitionSpec("A", "B", event="e", after_s=0.5, guard="g").label() == "e after(0.5 s) [g]"
    assert TransitionSpec("A", "B", cause="why").label() == "why"


def test_to_mermaid_contains_every_state_and_transition():
    chart, _ = small_chart()
    text = chart.to_mermaid()
    assert text.startswith("stateDiagram-v2\n")
    for s in SMALL_STATES:
        assert s.name in text
    for tr in SMALL_TRANSITIONS:
        assert f"{tr.source} --> {tr.target}: {tr.label()}" in text
    assert "state P {" in text
    assert "[*] --> A" in text  # P's initial child
    assert "    [*] --> P" in text  # the chart's initial state


def test_boat_chart_mermaid_has_every_state_and_transition():
    text = build_chart().to_mermaid()
    for s in STATES:
        assert s.name in text
    for tr in TRANSITIONS:
        assert f"{tr.source} --> {tr.target}: {tr.label()}" in text


# ---------------------------------------------------------------------------- the boat
def test_boat_chart_starts_in_idle():
    chart = build_chart()
    ctx = Ctx()
    chart.start(0.0, ctx)
    assert chart.active == "Idle"
    assert chart.in_state("Operating")
    assert ctx.log == ["zero_outputs"]  # Operating has no entry action, Idle's is zero_outputs


def _leaf(by_name: dict[str, StateSpec], name: str) -> str:
    while by_name[name].initial is not None:
        name = by_name[name].initial
    return name


def test_every_boat_state_is_reachable_from_idle():
    by_name = {s.name: s for s in STATES}

    def lineage(name):
        out = []
        while name is not None:
            out.append(name)
            name = by_name[name].parent
        return out

    seen_leaves = {"Idle"}
    queue = deque(["Idle"])
    while queue:
        leaf = queue.popleft()
        for tr in TRANSITIONS:
            if tr.source in lineage(leaf):  # a composite's transition applies to its children
                target = _leaf(by_name, tr.target)
                if target not in seen_leaves:
                    seen_leaves.add(target)
                    queue.append(target)
    reachable = {anc for leaf in seen_leaves for anc in lineage(leaf)}
    assert reachable == {s.name for s in STATES}


def test_boat_chart_walk_through_every_state():
    """Every state of the boat's chart is reachable by the operator's events and the guards."""
    chart = build_chart()
    ctx = Ctx()
    chart.start(0.0, ctx)
    visited = [chart.active]
    script = [
        ({"arming_checks"}, {"arm"}, "Armed"),
        ({"start_needs_leg"}, {"start"}, "InitialHeading"),
        ({"leg_ok_tracking"}, set(), "Tracking"),
        ({"failsafe_hold"}, set(), "Hold"),
        ({"resume_point_to_point"}, {"resume"}, "PointToPoint"),
        ({"switch_prescribed"}, {"mode"}, "Prescribed"),
        ({"switch_los_fixed_throttle"}, {"mode"}, "LosFixedThrottle"),
        ({"switch_speed_heading_hold"}, {"mode"}, "SpeedHeadingHold"),
        (set(), {"stop"}, "Done"),
        ({"failsafe_recovery"}, set(), "Recovery"),
        ({"throttle_at_neutral"}, set(), "Safe"),
        ({"arming_checks"}, {"arm"}, "Armed"),
        (set(), {"disarm"}, "Idle"),
    ]
    t = 0.0
    for guards, events, expected in script:
        t += 11.0  # past the leg's temporal guard (10 s), inside the hold's timeout (120 s)
        ctx.flags = {g: True for g in guards}
        chart.step(t, frozenset(events), ctx)
        assert chart.active == expected, (guards, events)
        visited.append(chart.active)
    assert set(visited) | {"Operating", "Control"} == {s.name for s in STATES}


def test_boat_failsafe_reaches_recovery_from_every_operating_state():
    for path in ([], [("arming_checks", "arm")], [("arming_checks", "arm"), ("start_needs_leg", "start")],
                 [("arming_checks", "arm"), ("start_point_to_point", "start")]):
        chart = build_chart()
        ctx = Ctx()
        chart.start(0.0, ctx)
        for i, (g, e) in enumerate(path):
            ctx.flags = {g: True}
            chart.step(1.0 + i, frozenset({e}), ctx)
        # the failsafe is a priority transition: it wins even when the state's own guard is true
        ctx.flags = {"failsafe_recovery": True, "failsafe_hold": True, "leg_ok_tracking": True, "arming_checks": True}
        rec = chart.step(10.0, frozenset({"arm", "disarm"}), ctx)
        assert chart.active == "Recovery"
        assert rec.cause == "failsafe"


def test_boat_hold_is_entered_only_while_moving():
    """A hold-level failsafe acts on the leg and the control modes; Idle and Armed do not move."""
    chart = build_chart()
    ctx = Ctx()
    chart.start(0.0, ctx)
    ctx.flags = {"failsafe_hold": True}
    chart.step(1.0, frozenset(), ctx)
    assert chart.active == "Idle"
    ctx.flags = {"failsafe_hold": True, "arming_checks": True}
    chart.step(2.0, frozenset({"arm"}), ctx)
    assert chart.active == "Armed"
    ctx.flags = {"failsafe_hold": True, "start_speed_heading_hold": True}
    chart.step(3.0, frozenset({"start"}), ctx)
    assert chart.active == "SpeedHeadingHold"
    chart.step(4.0, frozenset(), ctx)
    assert chart.active == "Hold"


def test_boat_recovery_is_latched_until_a_fresh_arm_or_reset():
    chart = build_chart()
    ctx = Ctx()
    chart.start(0.0, ctx)
    ctx.flags = {"failsafe_recovery": True}
    chart.step(1.0, frozenset(), ctx)
    ctx.flags = {"arming_checks": True}
    chart.step(1.5, frozenset({"arm"}), ctx)  # no way out of Recovery but Safe
    assert chart.active == "Recovery"
    ctx.flags = {"throttle_at_neutral": True}
    chart.step(2.0, frozenset(), ctx)
    assert chart.active == "Safe"
    chart.step(3.0, frozenset({"arm"}), ctx)  # arming checks fail: stays latched
    assert chart.active == "Safe"
    ctx.flags = {"arming_checks": True}
    chart.step(4.0, frozenset({"arm"}), ctx)
    assert chart.active == "Armed"
    ctx.flags = {"failsafe_recovery": True}
    chart.step(5.0, frozenset(), ctx)
    ctx.flags = {"throttle_at_neutral": True}
    chart.step(6.0, frozenset(), ctx)
    chart.step(7.0, frozenset({"reset"}), ctx)
    assert chart.active == "Idle"


def test_boat_available_events_follow_the_active_state():
    chart = build_chart()
    ctx = Ctx()
    chart.start(0.0, ctx)
    assert chart.available_events() == ["arm"]
    ctx.flags = {"arming_checks": True}
    chart.step(1.0, frozenset({"arm"}), ctx)
    assert set(chart.available_events()) == {"disarm", "start"}
    ctx.flags = {"start_point_to_point": True}
    chart.step(2.0, frozenset({"start"}), ctx)
    assert set(chart.available_events()) == {"mode", "stop", "hold"}


# ------------------------------------------------------------- deeper hierarchy (3 levels)
DEEP_STATES = (
    StateSpec("R", initial="P", entry="enter_R", exit="exit_R"),
    StateSpec("P", parent="R", initial="A", entry="enter_P", exit="exit_P"),
    StateSpec("A", parent="P", entry="enter_A", exit="exit_A"),
    StateSpec("B", parent="P", entry="enter_B", exit="exit_B"),
    StateSpec("Out", entry="enter_Out", exit="exit_Out"),
)
DEEP_TRANSITIONS = (
    TransitionSpec("A", "B", event="go"),
    TransitionSpec("B", "P", event="to_parent"),
    TransitionSpec("B", "R", event="to_grandparent"),
    TransitionSpec("A", "Out", event="leave"),
    TransitionSpec("Out", "B", event="into_b"),
)


def deep_chart() -> tuple[Chart, Ctx]:
    chart = Chart(DEEP_STATES, DEEP_TRANSITIONS, initial="R")
    ctx = Ctx()
    chart.start(0.0, ctx)
    return chart, ctx


def test_deep_chart_exits_and_enters_every_level_in_order():
    chart, ctx = deep_chart()
    assert ctx.log == ["enter_R", "enter_P", "enter_A"]
    ctx.log.clear()
    chart.step(1.0, ev("leave"), ctx)
    assert ctx.log == ["exit_A", "exit_P", "exit_R", "enter_Out"]
    ctx.log.clear()
    chart.step(2.0, ev("into_b"), ctx)  # straight into a non-initial grandchild
    assert chart.active == "B"
    assert ctx.log == ["exit_Out", "enter_R", "enter_P", "enter_B"]


def test_transition_to_the_parent_composite_re_enters_it():
    chart, ctx = deep_chart()
    chart.step(1.0, ev("go"), ctx)
    ctx.log.clear()
    chart.step(2.0, ev("to_parent"), ctx)
    assert chart.active == "A"
    assert ctx.log == ["exit_B", "exit_P", "enter_P", "enter_A"]
    assert chart.time_in("P", 2.5) == pytest.approx(0.5)


def test_transition_to_the_grandparent_composite_re_enters_it():
    chart, ctx = deep_chart()
    chart.step(1.0, ev("go"), ctx)
    ctx.log.clear()
    chart.step(2.0, ev("to_grandparent"), ctx)
    assert chart.active == "A"
    assert ctx.log == ["exit_B", "exit_P", "exit_R", "enter_R", "enter_P", "enter_A"]


# -------------------------------------------------------------------- before the first step
def test_before_start_the_chart_is_in_no_state():
    chart = Chart(SMALL_STATES, SMALL_TRANSITIONS, initial="P")
    assert chart.active == ""
    assert not chart.in_state("P") and not chart.in_state("A")
    assert chart.available_events() == []


def test_the_supervisor_is_not_armed_before_its_first_step():
    """A ground station's ARM can be polled before tick 0's chart step (it raised KeyError: '')."""
    from hil.sim.config import load_config
    from supervisor.mission import LocalPath, LocalWaypoint
    from supervisor.supervisor import Supervisor

    path = LocalPath((LocalWaypoint(100.0, 0.0, 5.0, None), LocalWaypoint(200.0, 0.0, 5.0, None)))
    sup = Supervisor(load_config().supervisor, path, None)
    assert sup.armed is False
    assert "arm" not in sup.available_events() and "estop" in sup.available_events()
