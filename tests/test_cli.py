"""The command line: exit codes and one-line messages for bad input (no tracebacks)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DEFAULT_PLAN = REPO / "configs" / "missions" / "default.plan"


def run_hil(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hil", *args], cwd=cwd, capture_output=True, text=True, timeout=300
    )


def assert_bad_input(proc: subprocess.CompletedProcess[str], *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_missing_config_file_exits_2_naming_the_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    assert_bad_input(run_hil("sim", "--headless", "--config", str(missing)), str(missing), "file not found")


def test_unknown_config_key_exits_2_naming_the_dotted_key(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('base = "%s"\n[supervisor.guidance]\nmin_radius = 3.0\n' % (REPO / "configs" / "default.toml"))
    assert_bad_input(run_hil("sim", "--headless", "--config", str(cfg)), str(cfg), "supervisor.guidance.min_radius")


def test_mistyped_config_field_exits_2_naming_the_field(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[loop]\nrate_hz = "fast"\n')
    assert_bad_input(run_hil("sim", "--headless", "--config", str(cfg)), "loop.rate_hz", "expected a number")


def test_config_value_out_of_range_exits_2(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[scenario]\nsea_state = 7\n")
    assert_bad_input(run_hil("sim", "--headless", "--config", str(cfg)), "scenario.sea_state", "range")


def test_malformed_plan_exits_2_naming_the_line(tmp_path: Path) -> None:
    plan = tmp_path / "bad.plan"
    plan.write_text('{"fileType": "Plan", "mission": {"items": [}')
    assert_bad_input(run_hil("sim", "--headless", "--mission", str(plan)), str(plan), "line 1")


def test_waypoint_with_latitude_95_exits_2_naming_the_item(tmp_path: Path) -> None:
    doc = json.loads(DEFAULT_PLAN.read_text())
    doc["mission"]["items"][2]["params"][4] = 95.0
    plan = tmp_path / "lat95.plan"
    plan.write_text(json.dumps(doc))
    assert_bad_input(run_hil("sim", "--headless", "--mission", str(plan)), "mission.items[2].params[4]", "95")


def test_bad_sea_state_argument_exits_2() -> None:
    assert_bad_input(run_hil("sim", "--headless", "--sea-state", "9"), "sea-state")


@pytest.mark.parametrize("seed, needle", [("-1", "-1 is outside 0.."), ("1.5", "'1.5'"), (str(2**64), "is outside")])
def test_a_seed_the_simulation_cannot_take_exits_2(seed: str, needle: str) -> None:
    assert_bad_input(run_hil("sim", "--headless", "--no-log", "--seed", seed), "--seed", needle)


def test_unwritable_summary_path_exits_2(tmp_path: Path) -> None:
    target = tmp_path / "no" / "such" / "dir" / "s.json"
    proc = run_hil("sim", "--headless", "--duration", "2", "--summary-json", str(target))
    assert_bad_input(proc, str(target))


def test_a_run_too_short_to_finish_exits_1_and_says_why(tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    proc = run_hil("sim", "--headless", "--duration", "20", "--summary-json", str(out))
    assert proc.returncode == 1, proc.stderr
    summary = json.loads(out.read_text())
    assert summary["mission_complete"] is False
    assert summary["final_state"] == "Tracking"
    assert [e["to"] for e in summary["events"]] == ["Armed", "InitialHeading", "Tracking"]


@pytest.mark.parametrize("field", ["mission_complete", "final_state", "waypoints_reached", "waypoints_total",
                                   "initial_heading", "tracking", "observers", "loop", "sim_time_s",
                                   "wall_time_s", "realtime_factor", "events"])
def test_summary_json_has_the_documented_fields(tmp_path: Path, field: str) -> None:
    out = tmp_path / "s.json"
    run_hil("sim", "--headless", "--duration", "25", "--summary-json", str(out))
    summary = json.loads(out.read_text())
    assert field in summary
    assert set(summary["observers"]["smo"]) >= {
        "position_rmse_m", "velocity_rmse_mps", "heading_rmse_deg", "yaw_rate_rmse_dps"
    }


@pytest.mark.parametrize("args, needles", [
    (["--mode", "warp_drive"], ["unknown mode 'warp_drive'"]),
    (["--mode", "point_to_point:throttle_deg=70,steering_deg=0"], ["throttle angle 70 deg is outside the envelope"]),
    (["--mode", "prescribed:profile_file=/no/such.csv"], ["/no/such.csv", "cannot read the profile"]),
    (["--inject", "gps-loss"], ["--inject 'gps-loss'", "KIND@T"]),
    (["--inject", "meteor@10"], ["unknown kind 'meteor'"]),
])
def test_bad_mode_and_injection_arguments_are_one_line_errors(args: list[str], needles: list[str]) -> None:
    assert_bad_input(run_hil("sim", "--headless", "--no-log", *args), *needles)


def test_an_injected_fault_is_in_the_summary_with_its_action_and_the_recovery(tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    proc = run_hil("sim", "--headless", "--no-log", "--duration", "40", "--inject", "estop@25",
                   "--summary-json", str(out))
    assert proc.returncode == 1  # the mission did not complete
    s = json.loads(out.read_text())
    assert s["failsafes"] == [{"t": 25.0, "condition": "estop", "action": "recovery"}]
    assert s["recovery"]["entered_t"] == 25.0 and s["recovery"]["safe_t"] is not None
    assert s["injections"] == [{"kind": "estop", "t": 25.0, "duration_s": None}]
    assert "failsafe at 25.0 s: estop -> recovery" in proc.stdout


def test_a_mode_run_exits_0_when_the_mode_did_what_it_was_asked(tmp_path: Path) -> None:
    out = tmp_path / "s.json"
    proc = run_hil("sim", "--headless", "--no-log", "--duration", "25", "--mode",
                   "prescribed:points=0/0/0;4/15/0;8/15/10", "--summary-json", str(out))
    assert proc.returncode == 0, proc.stderr
    s = json.loads(out.read_text())
    assert s["mode"] == "prescribed" and s["mode_complete"] and s["final_state"] == "Done"


def test_sim_without_a_terminal_runs_headless_and_says_so() -> None:
    proc = run_hil("sim", "--no-log", "--duration", "3")  # stdin/stdout are pipes here, as in CI
    assert "no terminal for the UI here: running headless" in proc.stderr
    assert "mode=tracking" in proc.stdout


def test_the_ui_without_a_terminal_exits_2_in_one_line(tmp_path: Path) -> None:
    assert_bad_input(run_hil("ui", "--socket", str(tmp_path / "core.sock")), "needs a terminal")


def test_run_without_a_terminal_runs_the_core_headless_and_says_so(tmp_path: Path) -> None:
    proc = run_hil("run", "--config", str(REPO / "configs" / "boat.toml"), "--socket", str(tmp_path / "core.sock"),
                   "--no-log", "--duration", "1")
    assert proc.returncode == 0, proc.stderr
    assert "no terminal for the UI here: running the core headless" in proc.stderr
    assert "core: stopped after 100 ticks" in proc.stdout, proc.stdout


def test_replay_without_a_terminal_replays_headless_and_says_so() -> None:
    proc = run_hil("replay", str(REPO / "tests" / "data" / "logs" / "cdr-f64-seed4.mcap"), "--no-log")
    assert "no terminal for the UI here: replaying headless" in proc.stderr
    assert proc.returncode == 0 and "divergence: 0" in proc.stdout, proc.stdout + proc.stderr


def test_kind_on_a_field_log_of_this_stack_exits_2() -> None:
    log = REPO / "tests" / "data" / "logs" / "cdr-f64-seed4.mcap"
    assert_bad_input(run_hil("replay", str(log), "--kind", "nmea", "--headless", "--no-log"), "--kind", str(log))


def test_output_cut_short_by_its_reader_ends_quietly() -> None:
    # `hil sim | head -1`: the pipe closes after the first line; no traceback, the run's own end.
    proc = subprocess.run(["bash", "-c", f"{sys.executable} -m hil sim --headless --no-log --duration 5 | head -1"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.stdout.startswith("mode=") and len(proc.stdout.splitlines()) == 1
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr


def test_ticks_for_a_duration_fit_in_it() -> None:
    from hil.core.loop import UNBOUNDED_TICKS, ticks_for

    assert ticks_for(900.0, 100.0) == 90_000 and ticks_for(0.3, 10.0) == 3  # decimals that are not exact in binary
    assert ticks_for(97.375, 100.0) == 9737 and ticks_for(0.015, 100.0) == 1  # never longer than asked...
    assert ticks_for(0.005, 100.0) == 1  # ...but at least one tick
    assert ticks_for(float("inf"), 100.0) == ticks_for(1e308, 100.0) == UNBOUNDED_TICKS


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGTERM])
def test_a_headless_run_ended_by_a_signal_writes_its_summary_and_says_so(tmp_path: Path, sig: signal.Signals) -> None:
    summary, log = tmp_path / "s.json", tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "hil", "sim", "--headless", "--realtime", "--duration", "120",
                             "--summary-json", str(summary), "--log", str(log)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not (log.exists() and log.stat().st_size > 0) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)  # into the run
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1 and "Traceback" not in err, err
    s = json.loads(summary.read_text())
    assert s["stopped_by"] == "stop" and 0 < s["sim_time_s"] < 120
    assert f"hil: {sig.name}: the run stopped at t=" in err, err
    assert s["log"]["ok"] is True
