"""The mission sweep's table keeps going when a run never tracked (it used to raise on None)."""

from __future__ import annotations

from hil import bench_missions


def test_cell_prints_a_dash_for_a_missing_value():
    assert bench_missions._cell(None, ".2f") == "-"
    assert bench_missions._cell(1.234, ".2f") == "1.23"


def test_worst_ignores_runs_without_the_value():
    assert bench_missions._worst([1.5, None, 2.5]) == 2.5
    assert bench_missions._worst([None, None]) is None


def test_why_names_the_first_failsafe_else_the_last_transition():
    with_failsafe = {
        "failsafes": [{"t": 20.4, "condition": "steering_envelope", "action": "recovery"}, {"t": 21, "condition": "x"}],
        "events": [{"cause": "failsafe"}],
    }
    assert bench_missions._why(with_failsafe) == "steering_envelope at t=20.4 s"
    assert bench_missions._why({"failsafes": [], "events": [{"cause": "operator stop"}]}) == "operator stop"
    assert bench_missions._why({}) == "no transition"
