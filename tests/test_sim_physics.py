"""Tests of the simulated physics: hil/sim/actuators.py, hull.py, disturbances.py, randomness.py.

Expected numbers are worked by hand from the default parameters:

* servo axis: k_v = 2 N m/V, static friction 1.3 N m -> the axis breaks away above 0.65 V;
  at 10 V the steady speed solves k_v V (1 - w/w0) = b w + c:
  w = (20 - 1) / (0.5 + 20 / 1.745329) = 1.588740 rad/s = 91.03 deg/s (w0 = 100 deg/s);
* outboard: dead band 10 deg, full 55 deg, exponent 1.3, max 1500 N, reverse 40 %:
  32.5 deg -> 1500 x 0.5^1.3 = 609.19 N;
* hull: Xuu = (1500 - 50 x 6) / 6^2 = 33.33 N s^2/m^2, so drag(6 m/s) = 300 + 1200 = 1500 N;
* DAC: LSB = 20 V / 65536 = 0.00030517578125 V.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.sim.actuators import (
    COUNTER_MODULUS,
    Dac,
    Encoder,
    Outboard,
    OutboardParams,
    ServoAxis,
    ServoAxisParams,
)
from hil.sim.disturbances import Environment, SeaStateParams, WindageParams
from hil.sim.hull import Hull, HullParams, HullState
from hil.sim.randomness import RandomSource

DT = 0.002
LSB = 20.0 / 65536.0


def run_axis(axis: ServoAxis, volts: float, seconds: float, dt: float = DT) -> None:
    for _ in range(round(seconds / dt)):
        axis.step(dt, volts)


# ------------------------------------------------------------------------------------------
# Servo axis
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("volts", [0.3, 0.6, 0.65, -0.65, -0.5])
def test_servo_axis_stays_put_below_static_friction(volts):
    axis = ServoAxis(ServoAxisParams(), angle_deg=5.0)
    run_axis(axis, volts, 1.0)
    assert axis.angle_deg == pytest.approx(5.0, abs=1e-12)
    assert axis.omega == 0.0


@pytest.mark.parametrize("volts", [0.7, 1.0, -1.0, 5.0])
def test_servo_axis_moves_above_static_friction_in_the_commanded_direction(volts):
    axis = ServoAxis(ServoAxisParams())
    run_axis(axis, volts, 0.2)
    assert math.copysign(1.0, axis.angle_deg) == math.copysign(1.0, volts)
    assert abs(axis.angle_deg) > 0.5


def test_servo_axis_speed_at_10_v_is_the_back_emf_limited_91_deg_s():
    axis = ServoAxis(ServoAxisParams(), angle_deg=-60.0)
    run_axis(axis, 10.0, 0.3)
    assert axis.angle_deg < 60.0  # still travelling
    assert math.degrees(axis.omega) == pytest.approx(91.03, rel=0.005)


def test_servo_axis_without_losses_approaches_but_never_exceeds_no_load_speed():
    p = ServoAxisParams(viscous_nm_s_per_rad=0.0, coulomb_nm=0.0, static_nm=0.0, min_deg=-1e4, max_deg=1e4)
    axis = ServoAxis(p)
    peak = 0.0
    for _ in range(500):
        axis.step(DT, 10.0)
        peak = max(peak, math.degrees(axis.omega))
    assert math.degrees(axis.omega) == pytest.approx(100.0, rel=0.005)
    assert peak <= 100.0 + 1e-9


def test_servo_axis_stops_dead_at_its_end_stops():
    axis = ServoAxis(ServoAxisParams(min_deg=-60.0, max_deg=60.0))
    run_axis(axis, 10.0, 2.0)
    assert axis.angle_deg == pytest.approx(60.0, abs=1e-9)
    assert axis.omega == 0.0
    run_axis(axis, 10.0, 0.5)  # still pushing into the stop
    assert axis.angle_deg == pytest.approx(60.0, abs=1e-9)
    run_axis(axis, -10.0, 3.0)
    assert axis.angle_deg == pytest.approx(-60.0, abs=1e-9)
    assert axis.omega == 0.0


def test_servo_axis_coasts_to_a_stop_and_does_not_reverse_at_zero_volts():
    axis = ServoAxis(ServoAxisParams())
    run_axis(axis, 5.0, 0.2)
    assert axis.omega > 0.5
    angles = []
    for _ in range(500):
        axis.step(DT, 0.0)
        angles.append(axis.angle_deg)
    assert axis.omega == 0.0
    assert all(b >= a for a, b in zip(angles, angles[1:]))  # never moves backwards


def test_servo_axis_with_load_spring_settles_where_drive_minus_spring_equals_coulomb():
    # k_v V - k_s theta = coulomb  ->  theta = (2 x 1 - 1) / 2 = 0.5 rad = 28.648 deg
    p = ServoAxisParams(min_deg=-140.0, max_deg=140.0, load_spring_nm_per_rad=2.0)
    axis = ServoAxis(p)
    run_axis(axis, 1.0, 8.0)
    assert axis.angle_deg == pytest.approx(math.degrees(0.5), abs=0.01)
    assert abs(axis.omega) < 1e-4


def test_stuck_servo_axis_does_not_move():
    axis = ServoAxis(ServoAxisParams(), angle_deg=3.0)
    axis.stuck = True
    run_axis(axis, 10.0, 0.5)
    assert axis.angle_deg == pytest.approx(3.0)


# ------------------------------------------------------------------------------------------
# Encoder
# ------------------------------------------------------------------------------------------


def test_encoder_count_wraps_at_2_pow_24():
    enc = Encoder(0.008675, counter_at_zero=16777200)
    assert COUNTER_MODULUS == 16777216
    assert enc.count(0.0) == 16777200
    assert enc.count(20 * 0.008675) == 4  # 16777220 - 2^24
    assert enc.count(-5 * 0.008675) == 16777195
    assert Encoder(0.008675, 0).count(-5 * 0.008675) == 16777211


def test_encoder_counter_at_zero_is_reduced_modulo_2_pow_24():
    assert Encoder(0.008675, (1 << 24) + 3).count(0.0) == 3


@pytest.mark.parametrize(
    "angle,pulses",
    [(0.004, 0), (0.005, 1), (0.008675, 1), (1.0, 115), (-1.0, -115), (45.0, 5187), (-0.0044, -1)],
)
def test_encoder_quantizes_to_0_008675_deg_per_pulse(angle, pulses):
    # 1 / 0.008675 = 115.27 pulses/deg; 45 deg = 5187.3 pulses; rounding to the nearest pulse
    enc = Encoder(0.008675, counter_at_zero=1000)
    assert enc.count(angle) - 1000 == pulses


# ------------------------------------------------------------------------------------------
# Outboard
# ------------------------------------------------------------------------------------------


@pytest.fixture
def outboard() -> Outboard:
    return Outboard(OutboardParams(), max_thrust_n=1500.0)


@pytest.mark.parametrize("deg", [0.0, 3.0, 9.99, 10.0, -10.0, -5.0])
def test_outboard_thrust_zero_in_the_dead_band(outboard, deg):
    assert outboard.thrust_setpoint(deg) == 0.0


def test_outboard_thrust_map_hand_values(outboard):
    assert outboard.thrust_setpoint(32.5) == pytest.approx(1500 * 0.5**1.3, rel=1e-12)  # 609.19 N
    assert outboard.thrust_setpoint(32.5) == pytest.approx(609.19, abs=0.01)
    assert outboard.thrust_setpoint(55.0) == pytest.approx(1500.0)
    assert outboard.thrust_setpoint(80.0) == pytest.approx(1500.0)


def test_outboard_reverse_is_reverse_fraction_of_forward(outboard):
    assert outboard.thrust_setpoint(-55.0) == pytest.approx(-600.0)
    assert outboard.thrust_setpoint(-32.5) == pytest.approx(-0.4 * 609.19, abs=0.01)
    assert outboard.thrust_setpoint(-90.0) == pytest.approx(-600.0)


def test_outboard_forward_thrust_is_monotone(outboard):
    degs = [i * 0.25 for i in range(0, 361)]  # 0 .. 90 deg
    thrust = [outboard.thrust_setpoint(d) for d in degs]
    assert all(b >= a for a, b in zip(thrust, thrust[1:]))
    inside = [outboard.thrust_setpoint(d) for d in degs if 10.0 < d <= 55.0]
    assert all(b > a for a, b in zip(inside, inside[1:]))  # strictly increasing between dead band and full


def test_outboard_engine_lag_reaches_63_percent_after_one_time_constant(outboard):
    for _ in range(200):  # 0.4 s = engine_lag_s
        outboard.step(DT, 55.0)
    assert outboard.thrust_n == pytest.approx(0.632 * 1500.0, rel=0.01)


def test_outboard_steering_ratio_and_limit(outboard):
    assert outboard.steer_rad(60.0) == pytest.approx(math.radians(15.0))
    assert outboard.steer_rad(-60.0) == pytest.approx(math.radians(-15.0))
    assert outboard.steer_rad(140.0) == pytest.approx(math.radians(30.0))
    assert outboard.steer_rad(-200.0) == pytest.approx(math.radians(-30.0))


# ------------------------------------------------------------------------------------------
# DAC
# ------------------------------------------------------------------------------------------


def test_dac_lsb_is_20_v_over_65536():
    assert Dac().lsb == 0.00030517578125


@pytest.mark.parametrize(
    "volts,expected",
    [
        (1.0, 3277 * LSB),  # 3276.8 LSB -> 3277
        (0.0001, 0.0),  # 0.33 LSB
        (0.00016, LSB),  # 0.52 LSB
        (-0.00016, -LSB),
        (10.0, 10.0 - LSB),
        (11.0, 10.0 - LSB),
        (-10.0, -10.0),
        (-12.0, -10.0),
    ],
)
def test_dac_quantizes_to_the_lsb_and_clamps(volts, expected):
    assert Dac().quantize(volts) == pytest.approx(expected, abs=1e-15)


def test_dac_watchdog_zeroes_outputs_0_2_s_after_the_last_command():
    dac = Dac()
    dac.command(1.0, 2.0, -3.0)
    assert dac.output_at(1.0) == (pytest.approx(6554 * LSB), pytest.approx(-9830 * LSB))
    assert dac.output_at(1.19) != (0.0, 0.0)
    assert dac.output_at(1.21) == (0.0, 0.0)
    dac.command(1.3, 1.0, 1.0)  # a new command brings them back
    assert dac.output_at(1.3) == (pytest.approx(3277 * LSB), pytest.approx(3277 * LSB))


def test_dac_without_any_command_outputs_zero():
    assert Dac().output_at(0.0) == (0.0, 0.0)


def test_silenced_dac_ignores_commands_and_watchdog_trips():
    dac = Dac()
    dac.command(0.0, 5.0, 5.0)
    dac.silenced = True
    for k in range(1, 30):
        dac.command(k * 0.01, 5.0, 5.0)
    assert dac.output_at(0.25) == (0.0, 0.0)


# ------------------------------------------------------------------------------------------
# Hull
# ------------------------------------------------------------------------------------------


def test_hull_surge_drag_is_calibrated_to_max_thrust_at_top_speed():
    h = Hull(HullParams())
    assert h.surge_drag(6.0) == pytest.approx(1500.0)
    assert h.surge_drag(3.0) == pytest.approx(150.0 + 300.0)
    assert h.surge_drag(-3.0) == pytest.approx(-450.0)


def test_hull_full_thrust_reaches_top_speed_6_m_s():
    h = Hull(HullParams())
    for _ in range(2000):  # 20 s
        h.step(0.01, 1500.0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0))
    assert h.state.u == pytest.approx(6.0, abs=0.02)
    assert h.state.v == pytest.approx(0.0, abs=1e-12)
    assert h.state.r == pytest.approx(0.0, abs=1e-12)
    assert h.state.x > 90.0 and h.state.y == pytest.approx(0.0, abs=1e-9)  # psi = 0: east


def test_hull_at_rest_drifts_with_the_current_only():
    h = Hull(HullParams(), HullState(x=10.0, y=20.0))
    for _ in range(1000):  # 10 s
        h.step(0.01, 0.0, 0.0, (0.0, 0.0, 0.0), (0.5, -0.2))
    assert h.state.x == pytest.approx(15.0, abs=1e-9)
    assert h.state.y == pytest.approx(18.0, abs=1e-9)
    assert h.state.u == 0.0 and h.state.v == 0.0
    assert h.ground_velocity((0.5, -0.2)) == (pytest.approx(0.5), pytest.approx(-0.2))


def _turn(steer_deg: float) -> tuple[Hull, list[tuple[float, float]]]:
    h = Hull(HullParams(), HullState(u=3.0))
    thrust = 450.0  # drag at 3 m/s: the thrust that held 3 m/s straight
    for _ in range(3000):  # 30 s to settle into the turn
        h.step(0.01, thrust, math.radians(steer_deg), (0.0, 0.0, 0.0), (0.0, 0.0))
    track = []
    for _ in range(3000):
        h.step(0.01, thrust, math.radians(steer_deg), (0.0, 0.0, 0.0), (0.0, 0.0))
        track.append((h.state.x, h.state.y))
    return h, track


def test_hull_30_deg_outboard_turn_at_3_m_s_has_radius_between_5_and_20_m():
    h, track = _turn(30.0)
    st = h.state
    assert st.r > 0.0  # positive steering turns CCW
    radius = math.hypot(st.u, st.v) / st.r
    assert 5.0 < radius < 20.0
    xs, ys = [p[0] for p in track], [p[1] for p in track]
    # the track over 30 s covers several full circles: its extent is the diameter
    assert (max(xs) - min(xs)) / 2 == pytest.approx(radius, rel=0.03)
    assert (max(ys) - min(ys)) / 2 == pytest.approx(radius, rel=0.03)


def test_hull_turn_is_mirror_symmetric():
    left, _ = _turn(30.0)
    right, _ = _turn(-30.0)
    assert right.state.r == pytest.approx(-left.state.r, rel=1e-9)
    assert right.state.v == pytest.approx(-left.state.v, rel=1e-9)
    assert right.state.u == pytest.approx(left.state.u, rel=1e-9)


# ------------------------------------------------------------------------------------------
# Disturbances
# ------------------------------------------------------------------------------------------


def test_calm_sea_gives_no_current():
    env = Environment(SeaStateParams(), WindageParams(), 4.9, RandomSource(1))
    assert env.step_current(0.01) == (0.0, 0.0)
    assert env.current_xy == (0.0, 0.0)


def test_air_drag_of_a_moving_boat_is_continuous_as_the_wind_goes_to_zero():
    # u = 2 m/s in still air: X = -0.5 * 1.225 * 2^2 * 1.4 * 0.7 = -2.401 N
    calm = Environment(SeaStateParams(), WindageParams(), 4.9, RandomSource(1))
    breath = Environment(SeaStateParams(wind_mean_mps=1e-9), WindageParams(), 4.9, RandomSource(1))
    assert breath.forces(0.01, 0.3, 2.0, 0.0)[0] == pytest.approx(-2.401, rel=1e-6)
    assert calm.forces(0.01, 0.3, 2.0, 0.0)[0] == pytest.approx(-2.401, rel=1e-6)


def test_calm_sea_and_boat_at_rest_feel_exactly_nothing():
    env = Environment(SeaStateParams(), WindageParams(), 4.9, RandomSource(1))
    assert env.forces(0.01, 0.3, 0.0, 0.0) == (0.0, 0.0, 0.0)


def test_steady_current_toward_east():
    sea = SeaStateParams(current_mean_mps=0.5, current_direction_deg=90.0)
    env = Environment(sea, WindageParams(), 4.9, RandomSource(2))
    cx, cy = env.step_current(1.0)
    assert cx == pytest.approx(0.5) and cy == pytest.approx(0.0, abs=1e-12)


def test_beam_wind_from_north_pushes_east_heading_boat_to_starboard():
    # psi = 0 (bow east), wind 10 m/s FROM north: relative wind toward -y (starboard).
    # Y = 0.5 * 1.225 * 100 * 3.0 * 0.9 * sin(-90 deg) = -165.375 N
    sea = SeaStateParams(wind_mean_mps=10.0, wind_direction_deg=0.0)
    env = Environment(sea, WindageParams(), 4.9, RandomSource(3))
    fx, fy, fn = env.forces(0.01, 0.0, 0.0, 0.0)
    assert fy == pytest.approx(-165.375, rel=1e-9)
    assert fx == pytest.approx(0.0, abs=1e-9)
    assert fn == pytest.approx(0.0, abs=1e-9)


def test_head_wind_pushes_the_boat_back():
    # bow east, wind FROM east 10 m/s: X = 0.5 * 1.225 * 100 * 1.4 * 0.7 * cos(180 deg) = -60.025 N
    sea = SeaStateParams(wind_mean_mps=10.0, wind_direction_deg=90.0)
    env = Environment(sea, WindageParams(), 4.9, RandomSource(4))
    fx, fy, _ = env.forces(0.01, 0.0, 0.0, 0.0)
    assert fx == pytest.approx(-60.025, rel=1e-9)
    assert fy == pytest.approx(0.0, abs=1e-9)


def test_wind_gusts_have_the_configured_standard_deviation():
    sea = SeaStateParams(wind_mean_mps=10.0, wind_gust_sigma_mps=1.0, wind_gust_tau_s=0.5)
    env = Environment(sea, WindageParams(), 4.9, RandomSource(5))
    speeds = []
    for _ in range(20000):
        env.forces(0.1, 0.0, 0.0, 0.0)
        speeds.append(env.wind_speed)
    assert np.mean(speeds) == pytest.approx(10.0, abs=0.1)
    assert np.std(speeds) == pytest.approx(1.0, rel=0.08)


# ------------------------------------------------------------------------------------------
# RandomSource
# ------------------------------------------------------------------------------------------


def test_random_source_same_seed_same_sequence():
    a, b = RandomSource(1234), RandomSource(1234)
    seq_a = [(a.normal(), a.uniform(-2.0, 3.0)) for _ in range(5000)]
    seq_b = [(b.normal(), b.uniform(-2.0, 3.0)) for _ in range(5000)]
    assert seq_a == seq_b


def test_random_source_different_seeds_differ():
    a, b = RandomSource(1), RandomSource(2)
    assert [a.normal() for _ in range(10)] != [b.normal() for _ in range(10)]
    assert [a.uniform() for _ in range(10)] != [b.uniform() for _ in range(10)]


def test_random_source_draws_are_numpy_pcg64_streams():
    rs = RandomSource(99)
    normals = [rs.normal() for _ in range(5000)]  # crosses the 4096 block boundary
    expected = np.random.Generator(np.random.PCG64(99)).standard_normal(8192)[:5000]
    assert normals == expected.tolist()


def test_random_source_uniform_range_and_moments():
    rs = RandomSource(7)
    u = np.array([rs.uniform(2.0, 4.0) for _ in range(20000)])
    assert u.min() >= 2.0 and u.max() < 4.0
    assert u.mean() == pytest.approx(3.0, abs=0.02)
    n = np.array([rs.normal() for _ in range(20000)])
    assert n.mean() == pytest.approx(0.0, abs=0.04)
    assert n.std() == pytest.approx(1.0, abs=0.03)
