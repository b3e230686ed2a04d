"""The operator's control modes (supervisor.modes): specs, profiles, and each mode in the closed loop."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from common.signals import compass_deg_to_psi, wrap_pi
from hil.core.config import DEFAULT_MISSION, REPO_ROOT
from hil.sim.config import load_config
from hil.sim.harness import build_sim_core
from hil.sim.headless import run_headless
from supervisor.failsafe import EnvelopeParams
from supervisor.mission import load_plan
from supervisor.modes import ModeError, Profile, load_profile, mode_request, parse_mode_spec

CFG = load_config()


# ------------------------------------------------------------------------------- specs and profiles
def test_specs_parse_into_event_arguments() -> None:
    assert parse_mode_spec("tracking") == {"mode": "tracking"}
    assert parse_mode_spec("point-to-point:throttle_deg=20, steering_deg=-10") == {
        "mode": "point_to_point", "throttle_deg": 20.0, "steering_deg": -10.0}
    assert parse_mode_spec("speed_heading_hold:speed_mps=3") == {"mode": "speed_heading_hold", "speed_mps": 3.0}
    assert parse_mode_spec("prescribed:points=0/0/0;5/20/-5")["profile"] == [[0.0, 0.0, 0.0], [5.0, 20.0, -5.0]]


@pytest.mark.parametrize("spec, message", [
    ("bogus", "unknown mode"),
    ("point_to_point:throttle_deg=20", "steering_deg is required"),
    ("point_to_point:throttle_deg=abc,steering_deg=0", "must be a number"),
    ("point_to_point:throttle_deg=nan,steering_deg=0", "finite"),
    ("tracking:speed=3", "unknown argument"),
    ("speed_heading_hold:speed_mps=30", "speed_mps must be in"),
    ("prescribed", "exactly one of profile or profile_file"),
    ("prescribed:points=0/0/0;0/5/5", "increase strictly"),
    ("prescribed:points=0/0", "is not \\[t, throttle_deg, steering_deg\\]"),
    ("prescribed:profile_file=/no/such/profile.csv", "cannot read the profile"),
    ("point_to_point:throttle_deg", "is not key=value"),
    ("point_to_point:throttle_deg=10,throttle_deg=20,steering_deg=0", "throttle_deg is given twice \\('10' and '20'\\)"),
    ("tracking:mode=prescribed", "mode is given twice"),
])
def test_bad_specs_name_what_is_wrong(spec: str, message: str) -> None:
    with pytest.raises(ModeError, match=message):
        parse_mode_spec(spec)


def test_commanded_angles_outside_the_envelope_are_refused() -> None:
    env = EnvelopeParams()
    with pytest.raises(ModeError, match="outside the envelope"):
        mode_request({"mode": "point_to_point", "throttle_deg": 60.0, "steering_deg": 0.0}, env)
    with pytest.raises(ModeError, match="steering angle 200"):
        mode_request({"mode": "prescribed", "profile": [[0, 0, 0], [1, 0, 200]]}, env)
    assert mode_request({"mode": "point_to_point", "throttle_deg": 57.0, "steering_deg": -130.0}, env).state == "PointToPoint"


def test_profile_interpolates_and_holds_its_ends() -> None:
    p = Profile((1.0, 3.0, 5.0), (0.0, 20.0, 20.0), (0.0, 0.0, -10.0))
    assert p.at(0.0) == (0.0, 0.0)
    assert p.at(2.0) == (10.0, 0.0)
    assert p.at(4.0) == (20.0, -5.0)
    assert p.at(9.0) == (20.0, -10.0)
    assert p.duration_s == 5.0


def test_profile_files_csv_and_toml(tmp_path: Path) -> None:
    shipped = load_profile(REPO_ROOT / "configs" / "profiles" / "throttle_steps.csv")
    assert shipped.times[0] == 0.0 and max(shipped.throttle_deg) == 25.0
    toml = tmp_path / "p.toml"
    toml.write_text("points = [[0, 0, 0], [4, 10, 5]]\n")
    assert load_profile(toml).at(2.0) == (5.0, 2.5)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,angle\n0,0\n")
    with pytest.raises(ModeError, match="header must name"):
        load_profile(bad)


def test_needs_heading() -> None:
    assert mode_request({"mode": "tracking"}).needs_heading
    assert mode_request({"mode": "los_fixed_throttle", "throttle_deg": 20}).needs_heading
    assert not mode_request({"mode": "speed_heading_hold", "speed_mps": 2}).needs_heading
    assert mode_request({"mode": "speed_heading_hold", "speed_mps": 2, "heading_deg": 90}).needs_heading
    assert not mode_request({"mode": "point_to_point", "throttle_deg": 0, "steering_deg": 0}).needs_heading


# ---------------------------------------------------------------------------------- closed loop
def run_mode(spec: str, duration_s: float, sea_state: int = 1, hooks: list[Any] | None = None) -> tuple[dict[str, Any], Any]:
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, sea_state, 1)
    samples: list[tuple[float, str, float, float, float, float]] = []
    core, world = harness.core, harness.world

    def probed(t: float) -> None:  # after each tick's update and write
        tr = world.truth()
        samples.append((t, core.supervisor.chart.active, tr.throttle_deg, tr.steering_deg,
                        tr.vx * math.cos(tr.psi) + tr.vy * math.sin(tr.psi), tr.psi))

    summary = run_headless(CFG, mission, seed=1, sea_state=sea_state, duration_s=duration_s, harness=harness,
                           mode=parse_mode_spec(spec), hooks=hooks, after_tick=[probed])
    return summary, samples


def test_point_to_point_drives_each_servo_to_its_angle_on_encoder_feedback() -> None:
    s, samples = run_mode("point_to_point:throttle_deg=15,steering_deg=-25", 25.0)
    assert [e["to"] for e in s["events"]] == ["Armed", "PointToPoint"]
    assert s["mode_complete"] and s["failsafes"] == []
    settled = [row for row in samples if row[0] >= 20.0]
    assert all(abs(row[2] - 15.0) < 1.0 and abs(row[3] + 25.0) < 1.0 for row in settled)


def test_prescribed_profile_is_followed_and_then_done() -> None:
    s, samples = run_mode("prescribed:points=0/0/0;4/20/0;12/20/-30;16/0/0", 30.0)
    starts = [e["t"] for e in s["events"] if e["to"] == "Prescribed"]
    assert len(starts) == 1
    t0 = starts[0]
    done = next(e["t"] for e in s["events"] if e["to"] == "Done")
    assert done == pytest.approx(t0 + 16.0, abs=0.011)
    # On the plateau the arm is at the profile's angle, and along the ramp within a few degrees of it
    # (the axis profile behind it is rate limited).
    plateau = [row for row in samples if t0 + 6.0 <= row[0] <= t0 + 8.0]
    assert all(abs(row[2] - 20.0) < 1.0 for row in plateau)
    ramp = [row for row in samples if t0 + 9.0 <= row[0] <= t0 + 11.0]
    expected = [-30.0 * (row[0] - t0 - 4.0) / 8.0 for row in ramp]
    assert max(abs(row[3] - e) for row, e in zip(ramp, expected)) < 3.0
    assert s["mode_complete"] and s["final_state"] == "Done"


def test_speed_heading_hold_without_heading_holds_the_entry_heading() -> None:
    s, samples = run_mode("speed_heading_hold:speed_mps=3", 45.0)
    assert [e["to"] for e in s["events"]] == ["Armed", "SpeedHeadingHold"]
    t0 = s["events"][-1]["t"]
    psi0 = next(row[5] for row in samples if row[0] >= t0)
    late = [row for row in samples if row[0] >= t0 + 20.0]
    speeds = [row[4] for row in late]
    assert abs(sum(speeds) / len(speeds) - 3.0) < 0.2
    assert max(abs(math.degrees(wrap_pi(row[5] - psi0))) for row in late) < 8.0
    assert s["mode_complete"]


def test_speed_heading_hold_with_a_compass_heading_runs_the_leg_first() -> None:
    s, samples = run_mode("speed_heading_hold:speed_mps=2.5,heading_deg=90", 60.0)
    assert [e["to"] for e in s["events"]] == ["Armed", "InitialHeading", "SpeedHeadingHold"]
    t0 = s["events"][-1]["t"]
    late = [row for row in samples if row[0] >= t0 + 20.0]
    target = compass_deg_to_psi(90.0)  # east
    errors = [abs(math.degrees(wrap_pi(row[5] - target))) for row in late]
    assert sum(errors) / len(errors) < 5.0
    assert abs(sum(row[4] for row in late) / len(late) - 2.5) < 0.3


def test_los_with_the_throttle_held_by_the_operator_completes_the_mission() -> None:
    s, samples = run_mode("los_fixed_throttle:throttle_deg=22", 500.0)
    assert [e["to"] for e in s["events"]] == ["Armed", "InitialHeading", "LosFixedThrottle", "Done"]
    assert s["mission_complete"] and s["mode_complete"]
    t0 = s["events"][2]["t"]
    done = s["events"][3]["t"]
    held = [row[2] for row in samples if t0 + 5.0 <= row[0] < done]
    # The generic SMC holds the arm inside the gearhead's static-friction band: it sticks ~0.75 deg
    # to one side of 22 until the integral breaks it loose, then jumps to the other side (every ~20 s;
    # one jump overshoots to 1.16 deg).  Held, not drifting on its spring: within 1.5 deg, 0.8 RMS.
    assert max(abs(a - 22.0) for a in held) < 1.5
    assert math.sqrt(sum((a - 22.0) ** 2 for a in held) / len(held)) < 0.8


def test_mode_switch_while_running_and_operator_stop() -> None:
    """Tracking, then speed/heading hold by a mode event, then stop: Done with the arm to neutral."""
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(CFG, mission, 1, 1)
    core = harness.core

    def operator(t: float) -> None:
        if abs(t - 30.0) < 1e-9:
            core.post_event("mode", {"mode": "speed_heading_hold", "speed_mps": 2.0})
        if abs(t - 40.0) < 1e-9:
            core.post_event("mode", {"mode": "point_to_point", "throttle_deg": 99.0, "steering_deg": 0.0})
        if abs(t - 45.0) < 1e-9:
            core.post_event("stop")

    s = run_headless(CFG, mission, seed=1, sea_state=1, duration_s=60.0, harness=harness, hooks=[operator])
    to = [(e["to"], e["t"]) for e in s["events"]]
    assert [x for x, _ in to] == ["Armed", "InitialHeading", "Tracking", "SpeedHeadingHold", "Done"]
    assert dict(to)["SpeedHeadingHold"] == pytest.approx(30.0) and dict(to)["Done"] == pytest.approx(45.0)
    bad = [r for r in s["refusals"] if r["event"] == "mode"]
    assert len(bad) == 1 and "outside the envelope" in bad[0]["reasons"][0]
    assert s["mode"] == "speed_heading_hold"  # the refused request did not replace the running mode
