"""The acceptance benchmark's arithmetic: which targets a set of sweep rows meets."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from hil.bench.acceptance import _from_repo, _random_sets, completed, target_lines
from hil.bench.publish import REPO_ROOT


def _row(rms: float, mx: float = 2.0, hdg: float = 2.0, spd: float = 0.1, exit_code: str = "0",
         complete: str = "True", failsafes: str = "0") -> dict[str, str]:
    return {"exit_code": exit_code, "mission_complete": complete, "failsafe_count": failsafes,
            "tracking.path_cross_track_rms_m": str(rms), "tracking.path_cross_track_max_m": str(mx),
            "tracking.heading_error_rms_deg": str(hdg), "tracking.surge_speed_error_straight_rms_mps": str(spd)}


def _met(lines: list[str]) -> dict[str, str]:
    return {cells[1].strip(): cells[2].strip() for cells in (line.split("|") for line in lines[2:])}


def test_95_percent_means_19_of_20() -> None:
    rows = [_row(1.0) for _ in range(19)] + [_row(2.0)]
    met = _met(target_lines(rows))
    assert met["path cross-track RMS <= 1.5 m in 95 %"] == "yes"
    assert met["path cross-track RMS <= 2.5 m in all"] == "yes"
    rows[0] = _row(1.6)
    met = _met(target_lines(rows))
    assert met["path cross-track RMS <= 1.5 m in 95 %"] == "no"


def test_a_target_for_every_run_misses_on_one_run_and_an_unknown_value_counts_as_a_miss() -> None:
    rows = [_row(1.0) for _ in range(30)]
    rows[3] = _row(1.0, hdg=5.2)
    rows[4]["tracking.surge_speed_error_straight_rms_mps"] = ""
    met = _met(target_lines(rows))
    assert met["heading error RMS <= 5 deg"] == "no"
    assert met["surge speed error RMS <= 0.3 m/s on the straight legs"] == "no"
    assert met["path cross-track max <= 5 m in 95 %"] == "yes"


def test_completed_needs_the_mission_done_no_failsafe_and_exit_0() -> None:
    assert completed(_row(1.0))
    assert not completed(_row(1.0, failsafes="1"))
    assert not completed(_row(1.0, complete="False"))
    assert not completed(_row(1.0, exit_code=""))  # a row that crashed or timed out
    assert _met(target_lines([_row(1.0), _row(1.0, exit_code="1")]))["every mission completes, no failsafe"] == "no"


def test_a_config_path_is_read_from_the_working_directory_and_passed_as_the_repository_sees_it(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(REPO_ROOT / "configs")
    assert _from_repo("controllers/rough_water.toml") == "configs/controllers/rough_water.toml"
    monkeypatch.chdir(tmp_path)
    assert _from_repo("field.toml") == str(tmp_path.resolve() / "field.toml")


def _args(*argv: str) -> argparse.Namespace:
    ns = argparse.Namespace(random=200, random_from=1, spread=False, sea_states=["0", "1", "2", "3"],
                            output=Path("/out"))
    it = iter(argv)
    for key in it:
        setattr(ns, key, next(it))
    return ns


def test_the_random_missions_run_at_every_sea_state_or_spread_one_block_of_seeds_per_sea_state() -> None:
    (whole,) = _random_sets(_args())
    assert whole[1:] == ("random:200", ["--sea-states", "0", "1", "2", "3"], Path("/out/random"))
    (later,) = _random_sets(_args("random", 10, "random_from", 11))
    assert later[1] == "random:11-20"
    spread = _random_sets(_args("random", 200, "random_from", 11, "spread", True))
    assert [(spec, seas, d.name) for _, spec, seas, d in spread] == [
        ("random:11-60", ["--sea-states", "0"], "random-ss0"), ("random:61-110", ["--sea-states", "1"], "random-ss1"),
        ("random:111-160", ["--sea-states", "2"], "random-ss2"), ("random:161-210", ["--sea-states", "3"], "random-ss3"),
    ]
    assert _random_sets(_args("random", 0)) == []
