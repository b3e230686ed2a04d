"""The rough-water profile: the initial-heading leg's heading wobble chooses it (RoughWaterParams)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from hil.cli import _print_brief
from hil.core.config import DEFAULT_CONFIG
from hil.sim.config import load_config
from hil.sim.headless import run_headless
from supervisor.initial_heading import TrendResidual
from supervisor.mission import LocalPath, LocalWaypoint, load_plan
from supervisor.supervisor import Fix, Supervisor, SupervisorInputs

CFG = load_config().supervisor
# Circles of acceptance wide enough that neither profile's 90 deg fillet at waypoint 1 is shrunk to fit.
PATH = LocalPath((LocalWaypoint(100.0, 0.0, 30.0, None), LocalWaypoint(200.0, 0.0, 30.0, None),
                  LocalWaypoint(200.0, 100.0, 30.0, None)))
DT = 0.01
DEFAULT_MISSION = DEFAULT_CONFIG.parent / "missions" / "default.plan"
WAVE_PERIOD_S = 3.5


def detrended_rms(times: list[float], values: list[float]) -> float:
    acc = TrendResidual()
    for t, v in zip(times, values):
        acc.add(t, v)
    return acc.rms()


def _reference_detrended_rms(times: list[float], values: list[float]) -> float:
    """The same by the two-pass formula: fit the line, then the residuals' RMS."""
    n = len(times)
    mt, mv = sum(times) / n, sum(values) / n
    slope = sum((t - mt) * (v - mv) for t, v in zip(times, values)) / sum((t - mt) ** 2 for t in times)
    return math.sqrt(sum((v - mv - slope * (t - mt)) ** 2 for t, v in zip(times, values)) / n)


def test_the_streaming_sums_agree_with_the_two_pass_fit_over_a_leg_of_ticks() -> None:
    ts = [0.001 * k for k in range(10_000)]  # 10 s at 1 kHz
    vs = [0.04 * math.sin(1.7 * t) + 0.01 * math.sin(9.0 * t + 0.3) - 0.002 * t + 0.1 for t in ts]
    assert detrended_rms(ts, vs) == pytest.approx(_reference_detrended_rms(ts, vs), rel=1e-9)


def test_detrended_rms_of_a_line_is_zero_and_of_a_sine_over_whole_periods_is_its_amplitude_over_root_2() -> None:
    ts = [0.1 * k for k in range(70)]  # 7 s: two periods of 3.5 s
    assert detrended_rms(ts, [0.3 + 0.02 * t for t in ts]) == pytest.approx(0.0, abs=1e-6)  # rounding only
    sine = [0.05 * math.sin(2 * math.pi * t / WAVE_PERIOD_S) for t in ts]
    # The sine's own least-squares slope over two periods is not zero, so a trend added to it is
    # removed with it and the residual is the same: compare against the sine alone, detrended.
    with_trend = [s + 0.3 + 0.02 * t for s, t in zip(sine, ts)]
    assert detrended_rms(ts, with_trend) == pytest.approx(detrended_rms(ts, sine), rel=1e-9)
    assert detrended_rms(ts, sine) == pytest.approx(0.05 / math.sqrt(2), rel=0.1)


def test_the_wobble_needs_two_samples_spread_in_time() -> None:
    assert math.isnan(detrended_rms([], []))
    assert math.isnan(detrended_rms([1.0], [0.2]))
    assert math.isnan(detrended_rms([1.0, 1.0], [0.2, 0.3]))


def _inputs(t: float, **kw: Any) -> SupervisorInputs:
    base: dict[str, Any] = dict(
        t=t, dt=DT, events=frozenset(), position=(0.0, 0.0), velocity=(0.0, 0.0), psi=None, psi_rate=None,
        psi_rel=0.0, new_fixes=(), throttle_deg=0.0, throttle_rate=0.0, steering_deg=0.0, steering_rate=0.0,
        gps_age_s=0.05, gyro_age_s=0.01, encoder_age_s=0.01, bias_ready=True, dac_ack_age_s=0.01,
    )
    base.update(kw)
    return SupervisorInputs(**base)


def run_leg(sup: Supervisor, wobble_deg: float, t0: float = 0.0, hold_after_s: float | None = None) -> float:
    """Arm, start and run the initial-heading leg east at 3 m/s with the heading wobbling by
    ``wobble_deg`` (amplitude) at the waves' period, into Tracking (or, with ``hold_after_s``, the
    operator's hold that many seconds into the leg, into Hold); returns the time."""
    t = t0
    sup.step(_inputs(t))
    t += DT
    assert sup.step(_inputs(t, events=frozenset({"arm"}))).state == "Armed"
    t += DT
    assert sup.step(_inputs(t, events=frozenset({"start"}))).state == "InitialHeading"
    leg_t0, x = t, 0.0
    throttle = steering = 0.0  # the servos follow their setpoints (no stall)
    for k in range(int(round((sup.p.initial_heading_duration_s + 1.0) / DT))):
        t += DT
        x += 3.0 * DT
        fixes = (Fix(t, x, 0.0),) if k % 10 == 0 else ()
        psi_rel = math.radians(wobble_deg) * math.sin(2 * math.pi * (t - leg_t0) / WAVE_PERIOD_S)
        hold = hold_after_s is not None and t - leg_t0 >= hold_after_s
        out = sup.step(_inputs(t, position=(x, 0.0), velocity=(3.0, 0.0), psi_rel=psi_rel, psi_rate=0.0,
                               new_fixes=fixes, throttle_deg=throttle, steering_deg=steering,
                               events=frozenset({"hold"}) if hold else frozenset()))
        throttle = out.throttle_setpoint_deg if out.throttle_setpoint_deg is not None else throttle
        steering = out.steering_setpoint_deg if out.steering_setpoint_deg is not None else steering
        if out.state == ("Hold" if hold_after_s is not None else "Tracking"):
            return t
    raise AssertionError(f"the leg did not end in Tracking: {sup.chart.active}")


def _with_detect(detect: str) -> Any:
    return dataclasses.replace(CFG, rough_water=dataclasses.replace(CFG.rough_water, detect=detect))


def test_a_calm_leg_keeps_the_operators_gains_and_a_rough_one_takes_the_profile() -> None:
    rw = CFG.rough_water
    assert rw.detect == "auto"  # configs/boat.toml
    calm = Supervisor(CFG, PATH, None)
    run_leg(calm, wobble_deg=0.5)
    assert calm.leg_heading_rms_deg == pytest.approx(0.5 / math.sqrt(2), rel=0.15)
    assert not calm.rough_water and calm.p is calm.configured

    rough = Supervisor(CFG, PATH, None)
    run_leg(rough, wobble_deg=5.0)
    assert rough.leg_heading_rms_deg == pytest.approx(5.0 / math.sqrt(2), rel=0.15)
    assert rough.leg_heading_rms_deg > rw.leg_heading_rms_deg
    assert rough.rough_water
    assert rough.p.heading.lambda_h == rw.lambda_h != CFG.heading.lambda_h
    assert rough.p.guidance.turn_radius_margin == rw.turn_radius_margin != CFG.guidance.turn_radius_margin
    assert rough.configured is CFG  # the operator's parameters are kept as they were
    # The path the boat follows is planned with the profile's wider turns.
    radius = {}
    for name, sup in (("calm", calm), ("rough", rough)):
        plan = sup.planned_path
        assert plan is not None
        (corner,) = [turn for turn in plan.turns if turn.waypoints == (1,)]
        radius[name] = corner.radius_m
    assert radius["rough"] == pytest.approx(
        radius["calm"] * rw.turn_radius_margin / CFG.guidance.turn_radius_margin, rel=1e-9)


@pytest.mark.parametrize("detect, wobble_deg, expected", [
    ("never", 5.0, False), ("always", 0.5, True), ("auto", 0.5, False), ("auto", 5.0, True),
])
def test_the_operators_choice_overrides_the_leg(detect: str, wobble_deg: float, expected: bool) -> None:
    sup = Supervisor(_with_detect(detect), PATH, None)
    assert sup.rough_water is (detect == "always")  # before any leg
    run_leg(sup, wobble_deg)
    assert sup.rough_water is expected
    assert (sup.p.heading.lambda_h == CFG.rough_water.lambda_h) is expected


def test_the_next_leg_decides_again_and_a_param_change_at_rest_keeps_the_decision() -> None:
    sup = Supervisor(CFG, PATH, None)
    t = run_leg(sup, wobble_deg=5.0)
    assert sup.rough_water
    t += DT
    sup.step(_inputs(t, events=frozenset({"stop"})))
    while sup.chart.active not in ("Idle", "Safe", "Done"):
        t += DT
        sup.step(_inputs(t))
    t += DT
    sup.step(_inputs(t, events=frozenset({"disarm"})))
    assert sup.chart.active in ("Idle", "Safe"), sup.chart.active
    # A param change at rest: the operator's new gains, with the profile still in force on top.
    changed = dataclasses.replace(CFG, heading=dataclasses.replace(CFG.heading, eta=0.02))
    assert sup.set_params(changed) is None
    assert sup.configured is changed and sup.rough_water
    assert sup.p.heading.eta == 0.02 and sup.p.heading.lambda_h == CFG.rough_water.lambda_h
    # The next leg is calm: the profile comes off.
    run_leg(sup, wobble_deg=0.5, t0=t + DT)
    assert not sup.rough_water and sup.p is sup.configured


@pytest.mark.parametrize("sea_state, detect, expected", [(0, "auto", False), (4, "auto", True), (4, "never", False)])
def test_a_simulated_run_measures_the_sea_on_its_leg_and_reports_the_profile(
    sea_state: int, detect: str, expected: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    """The simulated waves at sea state 4 (300 N m RMS of yaw moment) wobble the leg's heading well
    above the threshold; calm water does not wobble it at all."""
    cfg = load_config()
    cfg = dataclasses.replace(cfg, supervisor=_with_detect(detect))
    summary = run_headless(cfg, load_plan(DEFAULT_MISSION), seed=3, sea_state=sea_state, duration_s=25.0)
    rw = summary["rough_water"]
    threshold = cfg.supervisor.rough_water.leg_heading_rms_deg
    if sea_state == 0:
        assert rw["leg_heading_rms_deg"] < 0.1 * threshold
    else:
        assert rw["leg_heading_rms_deg"] > threshold
    assert rw == {"detect": detect, "active": expected, "leg_heading_rms_deg": rw["leg_heading_rms_deg"]}
    (fit,) = summary["heading_fits"]
    assert fit["rough_water"] is expected and fit["leg_heading_rms_deg"] == rw["leg_heading_rms_deg"]
    assert [e["to"] for e in summary["events"]][:3] == ["Armed", "InitialHeading", "Tracking"]
    _print_brief(summary)
    assert (f"rough water: profile {'on' if expected else 'off'} ({detect}; the leg's heading wobble "
            f"{rw['leg_heading_rms_deg']} deg)") in capsys.readouterr().out


def test_the_calibration_bench_counts_the_legs_above_the_threshold(capsys: pytest.CaptureFixture[str]) -> None:
    from hil.bench import rough_water

    assert rough_water.main(["--missions", str(DEFAULT_MISSION), "--seeds", "3-4", "--sea-states", "0", "4"]) == 0
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:-1]]
            for line in capsys.readouterr().out.splitlines() if line.startswith("| ") and line[2].isdigit()}
    assert rows["0"][0] == "2" and rows["0"][-1] == "0 (0 %)"
    assert rows["4"][0] == "2" and rows["4"][-1] == "2 (100 %)"



def test_a_leg_cut_short_by_a_hold_leaves_the_profile_as_it_was() -> None:
    sup = Supervisor(CFG, PATH, None)
    run_leg(sup, wobble_deg=5.0, hold_after_s=4.0)  # 4 s of the 10 s leg, wobbling as a rough sea does
    assert sup.chart.active == "Hold"
    assert sup.leg_heading_rms_deg is not None and sup.leg_heading_rms_deg > CFG.rough_water.leg_heading_rms_deg
    assert not sup.rough_water and sup.p is sup.configured
