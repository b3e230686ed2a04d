"""Tests for supervisor.guidance: variable-radius LOS, circles of acceptance, speed profile."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supervisor.guidance import (
    GuidanceOutput,
    GuidanceState,
    LosParams,
    los_step,
    start_guidance,
)
from supervisor.mission import LocalPath, LocalWaypoint, load_plan

DEFAULT_PLAN = Path(__file__).resolve().parents[1] / "configs" / "missions" / "default.plan"
DEG = math.pi / 180.0


def path_of(*points: tuple[float, float], radius: float = 5.0, speed: float | None = None) -> LocalPath:
    return LocalPath(tuple(LocalWaypoint(x, y, radius, speed) for x, y in points))


def step_at(
    path: LocalPath,
    start: tuple[float, float],
    boat: tuple[float, float],
    params: LosParams,
    v_now: float = 0.0,
) -> tuple[GuidanceState, GuidanceOutput]:
    state = start_guidance(path, start[0], start[1], v_now)
    return los_step(state, path, boat[0], boat[1], params)


def angle_diff(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2.0 * math.pi) - math.pi)


# ----------------------------------------------------------------------------------------------
# LOS geometry, worked by hand


def test_boat_5_m_left_of_path_with_10_m_radius_steers_minus_30_deg() -> None:
    _, out = step_at(path_of((100, 0)), (0, 0), (50, 5), LosParams(min_radius_m=10.0))
    assert out.cross_track_m == pytest.approx(5.0)
    assert out.along_track_m == pytest.approx(50.0)
    assert out.lookahead_m == pytest.approx(math.sqrt(75.0))
    assert out.psi_d == pytest.approx(-30.0 * DEG)
    assert out.path_angle == pytest.approx(0.0)
    assert out.tangent == pytest.approx((1.0, 0.0))


def test_boat_5_m_right_of_path_steers_plus_30_deg() -> None:
    _, out = step_at(path_of((100, 0)), (0, 0), (50, -5), LosParams(min_radius_m=10.0))
    assert out.cross_track_m == pytest.approx(-5.0)
    assert out.psi_d == pytest.approx(30.0 * DEG)


def test_boat_on_the_path_steers_along_it_with_lookahead_equal_to_min_radius() -> None:
    _, out = step_at(path_of((100, 0)), (0, 0), (40, 0), LosParams(min_radius_m=12.0))
    assert out.psi_d == pytest.approx(0.0)
    assert out.lookahead_m == pytest.approx(12.0)


def test_large_cross_track_grows_the_radius_and_bounds_the_intercept_angle() -> None:
    params = LosParams(min_radius_m=10.0, radius_gain=1.5)
    _, out = step_at(path_of((1000, 0)), (0, 0), (50, 20), params)
    # R = 1.5 * 20 = 30 > 10, delta = sqrt(30^2 - 20^2)
    assert out.lookahead_m == pytest.approx(math.sqrt(500.0))
    assert out.psi_d == pytest.approx(-math.atan2(20.0, math.sqrt(500.0)))
    _, far = step_at(path_of((1000, 0)), (0, 0), (50, 400), params)
    assert far.lookahead_m == pytest.approx(400.0 * math.sqrt(1.25))
    assert far.psi_d == pytest.approx(-math.atan(1.0 / math.sqrt(1.25)))  # -41.8 deg, same as at 20 m
    assert far.psi_d == pytest.approx(out.psi_d)


@pytest.mark.parametrize("path_deg", [0.0, 37.0, 90.0, 135.0, 180.0, -135.0, -90.0, -10.0])
@pytest.mark.parametrize("offset", [-5.0, 0.0, 5.0])
def test_heading_follows_any_path_angle_and_stays_wrapped(path_deg: float, offset: float) -> None:
    a = path_deg * DEG
    tx, ty = math.cos(a), math.sin(a)
    nx, ny = -ty, tx  # left normal
    start = (1000.0, 2000.0)
    end = (start[0] + 200 * tx, start[1] + 200 * ty)
    boat = (start[0] + 60 * tx + offset * nx, start[1] + 60 * ty + offset * ny)
    _, out = step_at(path_of(end), start, boat, LosParams(min_radius_m=10.0))
    assert -math.pi < out.psi_d <= math.pi
    assert out.cross_track_m == pytest.approx(offset)
    expected = a - math.atan2(offset, math.sqrt(100.0 - offset * offset))
    assert angle_diff(out.psi_d, expected) < 1e-9
    assert angle_diff(out.path_angle, a) < 1e-9


def test_due_west_on_the_path_is_plus_pi_not_minus_pi() -> None:
    _, out = step_at(path_of((-100, 0)), (0, 0), (-30, 0), LosParams())
    assert out.psi_d == math.pi


def test_due_west_boat_left_of_path_wraps_to_plus_150_and_right_to_minus_150() -> None:
    params = LosParams(min_radius_m=10.0)
    _, left = step_at(path_of((-100, 0)), (0, 0), (-50, -5), params)  # left of a westward path is south
    _, right = step_at(path_of((-100, 0)), (0, 0), (-50, 5), params)
    assert left.cross_track_m == pytest.approx(5.0)
    assert left.psi_d == pytest.approx(150.0 * DEG)
    assert right.psi_d == pytest.approx(-150.0 * DEG)


def test_due_north_and_due_south_paths() -> None:
    params = LosParams(min_radius_m=10.0)
    _, north = step_at(path_of((0, 100)), (0, 0), (5, 50), params)  # right of a northward path
    assert north.psi_d == pytest.approx(90.0 * DEG + 30.0 * DEG)
    _, south = step_at(path_of((0, -100)), (0, 0), (5, -50), params)  # left of a southward path
    assert south.psi_d == pytest.approx(-90.0 * DEG - 30.0 * DEG)


@settings(max_examples=300, deadline=None)
@given(
    sx=st.floats(-1e3, 1e3),
    sy=st.floats(-1e3, 1e3),
    ex=st.floats(-1e3, 1e3),
    ey=st.floats(-1e3, 1e3),
    bx=st.floats(-2e3, 2e3),
    by=st.floats(-2e3, 2e3),
)
def test_los_heading_is_wrapped_and_within_the_intercept_bound(
    sx: float, sy: float, ex: float, ey: float, bx: float, by: float
) -> None:
    if math.hypot(ex - sx, ey - sy) < 2.0:
        return
    path = LocalPath((LocalWaypoint(ex, ey, 0.0, None),))  # radius 0: never switches by circle
    params = LosParams(switch_on_passing=False)
    _, out = step_at(path, (sx, sy), (bx, by), params)
    assert -math.pi < out.psi_d <= math.pi
    bound = math.atan(1.0 / math.sqrt(params.radius_gain**2 - 1.0)) + 1e-9
    assert angle_diff(out.psi_d, out.path_angle) <= bound
    # steering toward the path: the heading error's sign is opposite to the cross-track error
    turn = math.remainder(out.psi_d - out.path_angle, 2.0 * math.pi)
    assert turn * out.cross_track_m <= 1e-9
    assert math.hypot(*out.tangent) == pytest.approx(1.0)
    assert 0.0 <= out.surge_speed_d <= params.v_cruise_mps


# ----------------------------------------------------------------------------------------------
# circles of acceptance, passing, completion


def test_entering_the_circle_of_acceptance_switches_to_the_next_segment() -> None:
    path = path_of((100, 0), (100, 100), radius=5.0)
    state = start_guidance(path, 0, 0, 2.0)
    state, out = los_step(state, path, 90, 0, LosParams())
    assert (out.segment, out.waypoint_reached) == (0, None)
    state, out = los_step(state, path, 96, 1, LosParams())  # 4.1 m from waypoint 0
    assert out.waypoint_reached == 0
    assert out.segment == state.segment == 1
    assert (state.start_x, state.start_y) == (100, 0)
    assert out.path_angle == pytest.approx(90.0 * DEG)
    assert out.segment_length_m == pytest.approx(100.0)
    state, out = los_step(state, path, 97, 3, LosParams())
    assert (out.segment, out.waypoint_reached) == (1, None)


def test_circle_switch_happens_before_the_segment_is_completed() -> None:
    path = path_of((100, 0), (100, 100), radius=8.0)
    state, out = step_at(path, (0, 0), (93, 0), LosParams())
    assert out.waypoint_reached == 0 and state.segment == 1


def test_passing_the_waypoint_outside_its_circle_switches_only_with_switch_on_passing() -> None:
    path = path_of((100, 0), (200, 0), radius=5.0)
    _, out = step_at(path, (0, 0), (101, 8), LosParams(switch_on_passing=True))
    assert (out.waypoint_reached, out.segment) == (0, 1)
    _, out = step_at(path, (0, 0), (101, 8), LosParams(switch_on_passing=False))
    assert (out.waypoint_reached, out.segment) == (None, 0)
    assert out.along_track_m == pytest.approx(101.0)


def test_reaching_the_last_waypoint_completes_the_mission() -> None:
    path = path_of((100, 0), (200, 0), radius=5.0)
    params = LosParams()
    state, out = step_at(path, (0, 0), (97, 0), params)
    assert (out.waypoint_reached, out.complete) == (0, False)
    state, out = los_step(state, path, 190, 0, params)
    assert (out.waypoint_reached, out.complete, state.complete) == (None, False, False)
    state, out = los_step(state, path, 196, 0, params)
    assert (out.waypoint_reached, out.complete, state.complete) == (1, True, True)
    assert out.segment == 1
    state, out = los_step(state, path, 199, 0, params)
    assert (out.waypoint_reached, out.complete) == (None, True)


def test_after_completion_the_speed_ramps_down_to_rest_past_the_last_waypoint() -> None:
    path = path_of((100, 0), radius=5.0)
    params = LosParams(v_maneuver_mps=1.5, decel_mps2=0.3)
    state, out = step_at(path, (0, 0), (96, 0), params, v_now=3.0)
    assert out.complete
    speeds = []
    for x in (96.0, 98.0, 100.0, 102.0, 103.0, 100.0 + 1.5**2 / 0.6, 110.0):
        state, out = los_step(state, path, x, 0.0, params)
        speeds.append(out.surge_speed_d)
        assert out.complete
    assert speeds[0] == pytest.approx(math.sqrt(1.5**2 + 2 * 0.3 * 4))
    assert speeds[2] == pytest.approx(1.5)
    assert all(b < a for a, b in zip(speeds[:6], speeds[1:6]))
    assert speeds[5] == pytest.approx(0.0, abs=1e-6) and speeds[6] == 0.0


def test_boat_starting_on_the_first_waypoint_skips_the_degenerate_segment() -> None:
    path = path_of((10, 0), (110, 0))
    state, out = step_at(path, (10.5, 0), (10.5, 0), LosParams())
    assert out.waypoint_reached == 0
    assert out.segment == state.segment == 1
    assert out.segment_length_m == pytest.approx(100.0)


def test_repeated_waypoint_is_skipped() -> None:
    path = path_of((100, 0), (100, 0.3), (100, 100), radius=3.0)
    state, out = step_at(path, (0, 0), (98, 0), LosParams())
    assert out.waypoint_reached == 1
    assert out.segment == 2
    assert out.path_angle == pytest.approx(90.0 * DEG, abs=0.01)


def test_degenerate_last_segment_completes_and_keeps_a_finite_heading() -> None:
    path = path_of((100, 0), (100, 0.2), radius=3.0)
    state, out = step_at(path, (0, 0), (98, 0), LosParams())
    assert out.complete and out.waypoint_reached == 1
    assert out.path_angle == pytest.approx(0.0)
    assert math.isfinite(out.psi_d) and math.isfinite(out.surge_speed_d)
    state, out = los_step(state, path, 99, 0, LosParams())
    assert out.complete and out.waypoint_reached is None


def test_los_step_is_pure() -> None:
    path = path_of((100, 0), (100, 100))
    state = start_guidance(path, 0, 0, 1.0)
    before = dataclasses.replace(state)
    first = los_step(state, path, 96, 1, LosParams())
    second = los_step(state, path, 96, 1, LosParams())
    assert state == before
    assert first == second
    with pytest.raises(dataclasses.FrozenInstanceError):
        state.segment = 3  # type: ignore[misc]


# ----------------------------------------------------------------------------------------------
# surge-speed profile (Fig. 4-3)


def test_speed_profile_accelerates_cruises_and_decelerates_along_a_segment() -> None:
    params = LosParams(v_cruise_mps=3.0, v_maneuver_mps=1.5, accel_mps2=0.3, decel_mps2=0.3)
    path = path_of((300, 0), (300, 300), radius=1.0)
    state = start_guidance(path, 0, 0, 0.0)

    def at(xbar: float) -> GuidanceOutput:
        return los_step(state, path, xbar, 0.0, params)[1]

    # acceleration branch from rest: v = sqrt(2 a xbar), a_d = +a
    assert at(0.0).surge_speed_d == pytest.approx(0.0)
    assert at(0.0).surge_accel_d == pytest.approx(0.3)
    assert at(5.0).surge_speed_d == pytest.approx(math.sqrt(2 * 0.3 * 5))
    assert at(5.0).surge_accel_d == pytest.approx(0.3)
    # cruise from 15 m (3^2 / 0.6) to (300 - 1) - (9 - 2.25) / 0.6 = 287.75 m: V_maneu is
    # reached at the circle of acceptance (radius 1 m), where the turn starts
    assert at(16.0).surge_speed_d == pytest.approx(3.0)
    assert at(150.0).surge_speed_d == pytest.approx(3.0)
    assert at(150.0).surge_accel_d == 0.0
    assert at(287.5).surge_speed_d == pytest.approx(3.0)
    # deceleration branch: v = sqrt(V_m^2 + 2 d (L - R_accept - xbar)), a_d = -d
    assert at(294.0).surge_speed_d == pytest.approx(math.sqrt(1.5**2 + 2 * 0.3 * 5))
    assert at(294.0).surge_accel_d == pytest.approx(-0.3)
    assert at(297.9).surge_speed_d == pytest.approx(math.sqrt(1.5**2 + 2 * 0.3 * 1.1))
    assert at(298.95).surge_speed_d == pytest.approx(math.sqrt(1.5**2 + 2 * 0.3 * 0.05))
    xs = [float(x) for x in range(0, 299)]
    speeds = [at(x).surge_speed_d for x in xs]
    peak = speeds.index(max(speeds))
    assert all(b >= a for a, b in zip(speeds[:peak], speeds[1 : peak + 1]))
    assert all(b <= a for a, b in zip(speeds[peak:], speeds[peak + 1 :]))


def test_desired_acceleration_is_dv_dxbar_times_v() -> None:
    params = LosParams()
    path = path_of((200, 0), (200, 200), radius=1.0)
    state = start_guidance(path, 0, 0, 0.5)
    for xbar in (3.0, 100.0, 195.0):
        h = 1e-4
        v_lo = los_step(state, path, xbar - h, 0.0, params)[1].surge_speed_d
        v_hi = los_step(state, path, xbar + h, 0.0, params)[1].surge_speed_d
        out = los_step(state, path, xbar, 0.0, params)[1]
        assert out.surge_accel_d == pytest.approx((v_hi - v_lo) / (2 * h) * out.surge_speed_d, abs=1e-6)


def test_short_segment_has_a_triangular_profile_below_cruise() -> None:
    params = LosParams(v_cruise_mps=3.0, v_maneuver_mps=1.5, accel_mps2=0.3, decel_mps2=0.3)
    path = path_of((100, 0), (110, 0), (110, 30), radius=1.0)
    state, out = step_at(path, (0, 0), (99.5, 0), params, v_now=3.0)
    assert state.segment == 1
    _, mid = los_step(state, path, 105.0, 0.0, params)
    assert mid.surge_speed_d < 3.0
    v_peak = min(math.sqrt(state.v_start**2 + 2 * 0.3 * 5), math.sqrt(1.5**2 + 2 * 0.3 * (5 - 1)))
    assert mid.surge_speed_d == pytest.approx(v_peak)


def test_waypoint_cruise_speed_overrides_the_default() -> None:
    path = path_of((300, 0), radius=1.0, speed=2.2)
    _, out = step_at(path, (0, 0), (150, 0), LosParams(v_cruise_mps=3.0), v_now=2.0)
    assert out.surge_speed_d == pytest.approx(2.2)


def test_speed_carries_over_a_switch_without_dropping_below_the_entry_speed() -> None:
    params = LosParams(v_maneuver_mps=1.5)
    path = path_of((200, 0), (200, 200), radius=10.0)
    state = start_guidance(path, 0, 0, 3.0)
    state, before = los_step(state, path, 189.9, 0.0, params)  # 10.1 m out: still segment 0
    assert before.segment == 0
    state, after = los_step(state, path, 190.5, 0.0, params)
    assert after.waypoint_reached == 0
    # the old segment slowed to V_maneu at the circle of acceptance; the new one starts there
    assert before.surge_speed_d == pytest.approx(math.sqrt(1.5**2 + 2 * 0.3 * 0.1))
    assert after.surge_speed_d == pytest.approx(1.5)
    assert before.surge_speed_d - 0.1 < after.surge_speed_d <= before.surge_speed_d
    assert state.v_start == pytest.approx(after.surge_speed_d)


def test_later_segments_never_ask_less_than_the_maneuvering_speed_even_past_the_end() -> None:
    params = LosParams(v_maneuver_mps=1.5, switch_on_passing=False)
    path = path_of((100, 0), (200, 0), (300, 0), radius=2.0)
    state, out = step_at(path, (0, 0), (99, 0), params, v_now=0.0)
    assert state.segment == 1
    for x in (100.0, 150.0, 199.0, 205.0, 230.0):
        _, out = los_step(state, path, x, 3.0, params)
        assert out.surge_speed_d >= 1.5
    _, out = los_step(state, path, 230.0, 3.0, params)
    assert out.surge_speed_d == pytest.approx(1.5) and out.surge_accel_d == 0.0


def _simulate(path: LocalPath, start: tuple[float, float], params: LosParams, dt: float = 0.1):
    """Kinematic boat: speed = v_d, heading slews to psi_d at <= 0.35 rad/s."""
    state = start_guidance(path, start[0], start[1], 0.0)
    x, y = start
    _, first = los_step(state, path, x, y, params)
    psi = first.psi_d
    log: list[GuidanceOutput] = []
    for _ in range(int(2000 / dt)):
        state, out = los_step(state, path, x, y, params)
        log.append(out)
        if out.complete:
            break
        err = math.remainder(out.psi_d - psi, 2.0 * math.pi)
        psi += max(-0.35 * dt, min(0.35 * dt, err))
        v = max(out.surge_speed_d, 0.2)
        x += v * math.cos(psi) * dt
        y += v * math.sin(psi) * dt
    return log


def test_default_plan_is_flown_to_completion_with_speed_never_below_maneuvering_mid_route() -> None:
    mission = load_plan(DEFAULT_PLAN)
    proj = mission.projection()
    path = mission.to_local(proj)
    assert mission.home is not None
    params = LosParams()
    log = _simulate(path, proj.to_xy(*mission.home), params)
    assert log[-1].complete
    reached = [o.waypoint_reached for o in log if o.waypoint_reached is not None]
    assert reached == list(range(len(path.waypoints)))
    first_switch = next(i for i, o in enumerate(log) if o.waypoint_reached == 0)
    mid_route = log[first_switch:-1]
    assert min(o.surge_speed_d for o in mid_route) >= params.v_maneuver_mps - 1e-12
    assert max(o.surge_speed_d for o in log) == pytest.approx(3.0)  # the plan's DO_CHANGE_SPEED
    assert max(abs(o.cross_track_m) for o in mid_route) < 15.0
    # the acceleration reference has the sign of the speed change
    for a, b in zip(mid_route, mid_route[1:]):
        if a.segment == b.segment and a.surge_speed_d + 1e-9 < b.surge_speed_d < 3.0 - 1e-9:
            assert b.surge_accel_d > 0.0
        if a.segment == b.segment and b.surge_speed_d < a.surge_speed_d - 1e-9:
            assert b.surge_accel_d < 0.0


# ----------------------------------------------------------------------------------------------
# parameters and start


@pytest.mark.parametrize(
    "field, value",
    [("min_radius_m", 0.0), ("radius_gain", 1.0), ("v_maneuver_mps", -1.0), ("accel_mps2", math.nan)],
)
def test_bad_los_params_are_rejected(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        LosParams(**{field: value})


def test_start_guidance_begins_at_the_boat_with_its_speed() -> None:
    path = path_of((100, 0))
    assert start_guidance(path, 3.0, 4.0, 1.2) == GuidanceState(0, 3.0, 4.0, 1.2, False)
    assert start_guidance(path, 3.0, 4.0, -0.4).v_start == 0.0
    with pytest.raises(ValueError):
        start_guidance(LocalPath(()), 0.0, 0.0, 0.0)


def test_slow_switch_off_a_short_first_segment_is_raised_to_the_maneuvering_speed() -> None:
    params = LosParams(v_maneuver_mps=1.5, accel_mps2=0.3)
    path = path_of((3, 0), (103, 0), radius=1.0)
    state = start_guidance(path, 0, 0, 0.0)
    _, slow = los_step(state, path, 1.9, 0.0, params)
    assert slow.surge_speed_d == pytest.approx(math.sqrt(2 * 0.3 * 1.9))  # below V_maneu: accelerating
    state, out = los_step(state, path, 2.2, 0.0, params)
    assert out.waypoint_reached == 0
    assert state.v_start == pytest.approx(1.5)
    assert out.surge_speed_d == pytest.approx(1.5)
