"""Tests for supervisor.controllers: the SMCs of Sec. 4.1.3/4.1.4 (Eqs. 4-3..4-19) and the profiles.

Every expected number is worked by hand from the equations in the module docstring
(the arithmetic is written out next to each assertion).
"""

from __future__ import annotations

import math

import pytest

from supervisor.controllers import (
    GenericSmcParams,
    GenericSmcState,
    HeadingReferenceParams,
    HeadingSmcParams,
    HeadingSmcState,
    ProfileState,
    RateEstimator,
    SurgeSmcParams,
    SurgeSmcState,
    generic_smc_step,
    heading_reference_step,
    heading_smc_step,
    nominal_gain,
    rate_limited_profile,
    surge_smc_step,
)

DEG = math.pi / 180.0

# b_min = 1, b_max = 4 -> b_hat = sqrt(4) = 2, beta = sqrt(4) = 2: easy hand arithmetic.
EASY_B = {"b_min": 1.0, "b_max": 4.0}


# ----------------------------------------------------------------- nominal gain (4-3a/b, 4-12a/b)
def test_nominal_gain_is_geometric_mean_and_sqrt_ratio():
    b_hat, beta = nominal_gain(0.03, 0.09)
    assert b_hat == pytest.approx(math.sqrt(0.0027))  # sqrt(0.03 * 0.09) = 0.0519615
    assert b_hat == pytest.approx(0.05196152422706632)
    assert beta == pytest.approx(math.sqrt(3.0))  # sqrt(0.09 / 0.03)


def test_nominal_gain_of_equal_bounds_has_no_uncertainty():
    b_hat, beta = nominal_gain(2.5, 2.5)
    assert b_hat == pytest.approx(2.5)
    assert beta == pytest.approx(1.0)


def test_nominal_gain_bounds_are_symmetric_around_b_hat():
    # b_hat / beta = b_min and b_hat * beta = b_max (the point of the geometric mean).
    b_hat, beta = nominal_gain(200.0, 600.0)
    assert b_hat / beta == pytest.approx(200.0)
    assert b_hat * beta == pytest.approx(600.0)


# ------------------------------------------------------------------------------- surge SMC
def _surge_params(**kw) -> SurgeSmcParams:
    base = dict(lambda_s=0.5, eta=0.1, model_error_bound=0.2, phi=1.0, f_hat=0.0, drag_coefficient_per_m=0.0,
                output_offset=0.0, output_min=-10.0, output_max=10.0, **EASY_B)
    base.update(kw)
    return SurgeSmcParams(**base)


def test_surge_smc_step_matches_hand_computed_u_s_k_with_zero_fhat():
    p = _surge_params()
    st = SurgeSmcState(x_s=0.4, x_s_int=-0.2)
    new, out = surge_smc_step(st, speed=1.0, speed_d=1.5, accel_d=0.1, p=p, dt=0.1)
    # e = x~_s' = 1.0 - 1.5 = -0.5
    # s = e + 2 lam x_s + lam^2 int = -0.5 + 2*0.5*0.4 + 0.25*(-0.2) = -0.15
    assert out.s == pytest.approx(-0.15)
    # u_eq = (-0 + 0.1 - 2*0.5*(-0.5) - 0.25*0.4) / 2 = (0.1 + 0.5 - 0.1) / 2 = 0.25
    assert out.u_eq == pytest.approx(0.25)
    # k = beta (eta + F) + |beta - 1| |0 + 2*0.5*(-0.5) + 0.25*0.4 - 0.1| = 2*0.3 + 1*0.5 = 1.1
    assert out.k == pytest.approx(1.1)
    # u = u_eq - (k / b_hat) sat(s / phi) = 0.25 - 0.55 * (-0.15) = 0.3325
    assert out.u == pytest.approx(0.3325)
    assert out.saturated is False
    # integrators: int += x_s dt = -0.2 + 0.04; x_s += e dt = 0.4 - 0.05
    assert new.x_s_int == pytest.approx(-0.16)
    assert new.x_s == pytest.approx(0.35)


def test_surge_smc_step_with_drag_coefficient_uses_fhat_minus_c_v_abs_v():
    p = _surge_params(drag_coefficient_per_m=0.2)
    st = SurgeSmcState(x_s=0.4, x_s_int=-0.2)
    _, out = surge_smc_step(st, speed=1.0, speed_d=1.5, accel_d=0.1, p=p, dt=0.1)
    # fhat_s = 0 - 0.2 * 1 * |1| = -0.2
    # u_eq = (0.2 + 0.1 + 0.5 - 0.1) / 2 = 0.35
    assert out.u_eq == pytest.approx(0.35)
    # k = 0.6 + |-0.2 - 0.5 + 0.1 - 0.1| = 0.6 + 0.7 = 1.3
    assert out.k == pytest.approx(1.3)
    # u = 0.35 - 0.65 * (-0.15) = 0.4475
    assert out.u == pytest.approx(0.4475)
    assert out.s == pytest.approx(-0.15)  # the surface does not depend on the model


def test_surge_smc_boundary_layer_widens_to_hold_the_gain_at_its_bandwidth():
    # Same state as above (s = -0.15, k = 1.3, b_hat = 2).  With a bandwidth of 0.5 1/s the layer
    # is phi = k / 0.5 = 2.6 > 1, so inside it the switching term is bandwidth * s / b_hat.
    p = _surge_params(drag_coefficient_per_m=0.2, boundary_layer_bandwidth_per_s=0.5)
    st = SurgeSmcState(x_s=0.4, x_s_int=-0.2)
    _, out = surge_smc_step(st, speed=1.0, speed_d=1.5, accel_d=0.1, p=p, dt=0.1)
    assert out.k == pytest.approx(1.3)  # Eq. 4-9a unchanged
    assert out.u == pytest.approx(0.35 - 0.5 * (-0.15) / 2.0)  # 0.3875, not 0.4475
    # A faster boat (a larger k from its drag) gets the same switching gain, not a larger one.
    fast = surge_smc_step(st, speed=3.0, speed_d=3.5, accel_d=0.1, p=p, dt=0.1)[1]
    assert fast.k > out.k
    assert fast.u - fast.u_eq == pytest.approx(out.u - out.u_eq)


def test_surge_smc_boundary_layer_bandwidth_leaves_a_small_k_alone():
    # k = 1.3 <= phi * bandwidth = 1 * 2: the layer stays phi, as without the setting.
    p = _surge_params(drag_coefficient_per_m=0.2, boundary_layer_bandwidth_per_s=2.0)
    st = SurgeSmcState(x_s=0.4, x_s_int=-0.2)
    _, out = surge_smc_step(st, speed=1.0, speed_d=1.5, accel_d=0.1, p=p, dt=0.1)
    assert out.u == pytest.approx(0.4475)


def test_surge_smc_drag_opposes_motion_when_going_astern():
    p = _surge_params(drag_coefficient_per_m=0.2)
    _, out = surge_smc_step(SurgeSmcState(), speed=-1.0, speed_d=-1.0, accel_d=0.0, p=p, dt=0.1)
    # e = 0, s = 0; fhat = -0.2 * (-1) * 1 = +0.2 -> u_eq = -0.2 / 2 = -0.1 (push astern to hold speed)
    assert out.u_eq == pytest.approx(-0.1)
    # k = 0.6 + 1 * |0.2| = 0.8, sat(0) = 0 -> u = u_eq
    assert out.k == pytest.approx(0.8)
    assert out.u == pytest.approx(-0.1)


def test_surge_smc_output_offset_is_added_to_u():
    p = _surge_params(output_offset=10.0, output_min=0.0, output_max=50.0)
    _, out = surge_smc_step(SurgeSmcState(x_s=0.4, x_s_int=-0.2), 1.0, 1.5, 0.1, p, 0.1)
    assert out.u == pytest.approx(10.3325)
    assert out.u_eq == pytest.approx(0.25)  # u_eq itself has no offset


def test_surge_smc_saturates_high_and_freezes_integrators_when_too_slow():
    p = _surge_params(output_max=1.0)
    st = SurgeSmcState(x_s=-0.3, x_s_int=-0.1)
    new, out = surge_smc_step(st, speed=0.0, speed_d=5.0, accel_d=0.0, p=p, dt=0.1)
    assert out.u == 1.0
    assert out.saturated is True
    # error e = -5 < 0 asks for more throttle, the output is already at max: hold
    assert new == st


def test_surge_smc_saturates_low_and_freezes_integrators_when_too_fast():
    p = _surge_params(output_min=-1.0)
    st = SurgeSmcState(x_s=0.3, x_s_int=0.1)
    new, out = surge_smc_step(st, speed=5.0, speed_d=0.0, accel_d=0.0, p=p, dt=0.1)
    assert out.u == -1.0
    assert out.saturated is True
    assert new == st


def test_surge_smc_integrates_while_saturated_against_the_error_direction():
    # A large desired acceleration saturates u high, but the boat is faster than desired (e > 0):
    # integrating reduces u, so conditional integration must let the integrators run.
    p = _surge_params(output_max=1.0)
    st = SurgeSmcState(x_s=0.0, x_s_int=0.0)
    new, out = surge_smc_step(st, speed=1.1, speed_d=1.0, accel_d=10.0, p=p, dt=0.1)
    assert out.saturated is True and out.u == 1.0
    assert new.x_s == pytest.approx(0.1 * 0.1)  # e dt
    assert new.x_s_int == pytest.approx(0.0)  # int += old x_s * dt = 0


def test_surge_smc_long_saturation_does_not_wind_up():
    p = _surge_params(output_max=1.0)
    st = SurgeSmcState()
    for _ in range(1000):
        st, out = surge_smc_step(st, speed=0.0, speed_d=5.0, accel_d=0.0, p=p, dt=0.01)
    assert out.saturated
    # the first step already saturates (u_raw = 2.5 + 0.55 * 1 > 1), so nothing was integrated
    assert st == SurgeSmcState()


def test_surge_smc_floor_raises_the_output_and_holds_the_integrators_when_too_fast():
    # The hand-worked step gives u = 0.3325; a floor of 2 (the steerage floor) lifts it and counts as
    # the output's limit: the boat is slower than desired (e < 0), so the integrators still run ...
    p = _surge_params()
    st = SurgeSmcState(x_s=0.4, x_s_int=-0.2)
    new, out = surge_smc_step(st, speed=1.0, speed_d=1.5, accel_d=0.1, p=p, dt=0.1, floor=2.0)
    assert (out.u, out.saturated) == (2.0, True)
    assert new == surge_smc_step(st, 1.0, 1.5, 0.1, p, 0.1)[0]
    # ... but when the floor holds the boat faster than desired (e > 0) they stop: no wind-down.
    fast, out = surge_smc_step(st, speed=2.0, speed_d=1.5, accel_d=0.0, p=p, dt=0.1, floor=2.0)
    assert (out.u, fast) == (2.0, st)


def test_surge_smc_floor_below_output_min_or_above_output_max_is_clamped_to_the_range():
    p = _surge_params(output_min=0.0, output_max=5.0)
    st = SurgeSmcState(x_s=0.4, x_s_int=-0.2)
    assert surge_smc_step(st, 1.0, 1.5, 0.1, p, 0.1, floor=-3.0) == surge_smc_step(st, 1.0, 1.5, 0.1, p, 0.1)
    assert surge_smc_step(st, 1.0, 1.5, 0.1, p, 0.1, floor=9.0)[1].u == 5.0


def test_surge_smc_speed_filter_starts_at_the_first_speed_then_low_passes_it():
    p = _surge_params(speed_filter_tau_s=0.4)
    st = SurgeSmcState(x_s=0.4, x_s_int=-0.2)
    # First step: the filter starts at the measured speed, so the law sees the hand-worked step.
    new, out = surge_smc_step(st, speed=1.0, speed_d=1.5, accel_d=0.1, p=p, dt=0.1)
    unfiltered = surge_smc_step(st, 1.0, 1.5, 0.1, _surge_params(), 0.1)
    assert out == unfiltered[1] and new.speed_f == 1.0
    # Second step, speed 2.0: speed_f = 1 + 0.1 / (0.4 + 0.1) * (2 - 1) = 1.2, so e = 1.2 - 1.5 = -0.3.
    new2, out2 = surge_smc_step(new, speed=2.0, speed_d=1.5, accel_d=0.0, p=p, dt=0.1)
    assert new2.speed_f == pytest.approx(1.2)
    assert new2.x_s == pytest.approx(new.x_s + (-0.3) * 0.1)
    # s = e + 2 lam x_s + lam^2 int with the state after the first step (x_s 0.35, int -0.16)
    assert out2.s == pytest.approx(-0.3 + 2 * 0.5 * 0.35 + 0.25 * (-0.16))


def test_surge_smc_speed_filter_cuts_the_output_travel_from_a_10_hz_staircase():
    # A speed estimate held between 10 Hz fixes with 0.05 m/s of noise on each: the output the
    # arm would follow jumps at every fix without the filter; with it, it travels far less.
    import random

    rng = random.Random(3)
    steps = [1.5 + rng.gauss(0.0, 0.05) for _ in range(300)]

    def travel(p: SurgeSmcParams) -> float:
        st, us = SurgeSmcState(), []
        for k in range(3000):  # 30 s at 100 Hz
            st, out = surge_smc_step(st, steps[k // 10], 1.5, 0.0, p, 0.01)
            us.append(out.u)
        return sum(abs(b - a) for a, b in zip(us, us[1:]))

    raw = travel(_surge_params(output_min=-50.0, output_max=50.0))
    filtered = travel(_surge_params(output_min=-50.0, output_max=50.0, speed_filter_tau_s=0.5))
    assert filtered < raw / 3, (raw, filtered)


# ----------------------------------------------------------------------------- heading SMC
def _heading_params(**kw) -> HeadingSmcParams:
    base = dict(
        lambda_h=0.5,
        eta=0.1,
        model_error_bound=0.2,
        phi=0.5,
        f_hat=0.0,
        yaw_time_constant_s=0.0,
        integral_surface=False,
        output_min=-10.0,
        output_max=10.0,
        **EASY_B,
    )
    base.update(kw)
    return HeadingSmcParams(**base)


def test_heading_error_is_wrapped_across_180_deg():
    p = _heading_params(lambda_h=1.0)
    _, out = heading_smc_step(HeadingSmcState(), 179 * DEG, 0.0, -179 * DEG, 0.0, 0.0, p, 0.01)
    # x~ = wrap(179 - (-179)) = wrap(358 deg) = -2 deg; s = lambda x~
    assert out.s == pytest.approx(-2 * DEG)
    assert abs(out.s) < 3 * DEG  # not 358 deg


def test_heading_error_wraps_the_other_way():
    p = _heading_params(lambda_h=1.0)
    _, out = heading_smc_step(HeadingSmcState(), -179 * DEG, 0.0, 179 * DEG, 0.0, 0.0, p, 0.01)
    assert out.s == pytest.approx(2 * DEG)


def test_heading_smc_first_order_surface_hand_worked():
    p = _heading_params()
    new, out = heading_smc_step(HeadingSmcState(0.7), psi=0.3, psi_rate=0.4, psi_d=0.1, psi_rate_d=0.2,
                                psi_accel_d=0.05, p=p, dt=0.1)
    # e = 0.2, e' = 0.2; s = e' + lam e = 0.2 + 0.1 = 0.3
    assert out.s == pytest.approx(0.3)
    # u_eq = (-0 + 0.05 - lam e') / b_hat = (0.05 - 0.1) / 2 = -0.025
    assert out.u_eq == pytest.approx(-0.025)
    # k = 2 * 0.3 + 1 * |0.1 - 0.05| = 0.65
    assert out.k == pytest.approx(0.65)
    # u = -0.025 - (0.65 / 2) * sat(0.3 / 0.5) = -0.025 - 0.325 * 0.6 = -0.22
    assert out.u == pytest.approx(-0.22)
    assert new == HeadingSmcState(0.7)  # the first-order surface has no integral to update


def test_heading_smc_nomoto_feed_forward_uses_minus_rate_over_T():
    p = _heading_params(yaw_time_constant_s=2.0)
    _, out = heading_smc_step(HeadingSmcState(), 0.3, 0.4, 0.1, 0.2, 0.05, p, 0.1)
    # fhat = -psi_d' / T = -0.1; u_eq = (0.1 + 0.05 - 0.1) / 2 = 0.025
    assert out.u_eq == pytest.approx(0.025)
    # k = 0.6 + |-0.1 + 0.1 - 0.05| = 0.65
    assert out.k == pytest.approx(0.65)
    assert out.u == pytest.approx(0.025 - 0.325 * 0.6)


def test_heading_smc_integral_surface_hand_worked():
    p = _heading_params(integral_surface=True, integral_window_deg=15.0)
    new, out = heading_smc_step(HeadingSmcState(0.4), 0.3, 0.4, 0.1, 0.2, 0.05, p, 0.1)
    # s = e' + 2 lam e + lam^2 I = 0.2 + 0.2 + 0.25 * 0.4 = 0.5
    assert out.s == pytest.approx(0.5)
    # shaped = 2 lam e' + lam^2 e = 0.2 + 0.05 = 0.25; u_eq = (0.05 - 0.25) / 2 = -0.1
    assert out.u_eq == pytest.approx(-0.1)
    # k = 0.6 + |0.25 - 0.05| = 0.8
    assert out.k == pytest.approx(0.8)
    # u = -0.1 - 0.4 * sat(1.0) = -0.5
    assert out.u == pytest.approx(-0.5)
    # |e| = 0.2 rad = 11.5 deg < 15 deg: I += e dt = 0.4 + 0.02
    assert new.error_integral == pytest.approx(0.42)


def test_heading_integral_only_integrates_inside_the_window():
    p = _heading_params(integral_surface=True, integral_window_deg=15.0, output_min=-1e6, output_max=1e6)
    inside, _ = heading_smc_step(HeadingSmcState(0.0), 10 * DEG, 0.0, 0.0, 0.0, 0.0, p, 0.1)
    outside, _ = heading_smc_step(HeadingSmcState(0.0), 20 * DEG, 0.0, 0.0, 0.0, 0.0, p, 0.1)
    negative_outside, _ = heading_smc_step(HeadingSmcState(0.0), -20 * DEG, 0.0, 0.0, 0.0, 0.0, p, 0.1)
    assert inside.error_integral == pytest.approx(10 * DEG * 0.1)
    assert outside.error_integral == 0.0
    assert negative_outside.error_integral == 0.0


def test_heading_integral_freezes_while_saturated():
    p = _heading_params(integral_surface=True, integral_window_deg=15.0, output_min=-0.01, output_max=0.01)
    new, out = heading_smc_step(HeadingSmcState(0.0), 10 * DEG, 0.0, 0.0, 0.0, 0.0, p, 0.1)
    assert out.saturated
    assert new.error_integral == 0.0


def test_heading_smc_output_is_clamped():
    p = _heading_params(output_min=-120.0, output_max=120.0, b_min=0.0008, b_max=0.0033)
    _, hi = heading_smc_step(HeadingSmcState(), -90 * DEG, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    _, lo = heading_smc_step(HeadingSmcState(), 90 * DEG, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    assert hi.u == 120.0 and hi.saturated
    assert lo.u == -120.0 and lo.saturated


# ----------------------------------------------------------------------------- generic SMC
def _generic_params(**kw) -> GenericSmcParams:
    base = dict(lambda_gen=2.0, eta=1.0, model_error_bound=3.0, b_min=100.0, b_max=400.0, phi=10.0,
                f_hat=0.0, coulomb_friction_deg_s2=0.0, integral_surface=False, output_min=-10.0, output_max=10.0)
    base.update(kw)
    return GenericSmcParams(**base)


def test_generic_smc_first_order_surface_hand_worked():
    p = _generic_params()
    new, out = generic_smc_step(GenericSmcState(0.3), theta=5.0, theta_rate=2.0, theta_d=4.0, theta_rate_d=1.0,
                                theta_accel_d=3.0, p=p, dt=0.01)
    # b_hat = 200, beta = 2; e = 1, e' = 1; s = 1 + 2 * 1 = 3
    assert out.s == pytest.approx(3.0)
    # u_eq = (0 + 3 - 2 * 1) / 200 = 0.005
    assert out.u_eq == pytest.approx(0.005)
    # k = 2 * (1 + 3) + 1 * |2 - 3| = 9
    assert out.k == pytest.approx(9.0)
    # u = 0.005 - (9 / 200) * sat(3 / 10) = 0.005 - 0.0135 = -0.0085
    assert out.u == pytest.approx(-0.0085)
    assert new == GenericSmcState(0.3)


def test_generic_smc_integral_surface_hand_worked():
    p = _generic_params(integral_surface=True)
    new, out = generic_smc_step(GenericSmcState(0.5), 5.0, 2.0, 4.0, 1.0, 3.0, p, 0.01)
    # s = e' + 2 lam e + lam^2 I = 1 + 4 + 4 * 0.5 = 7
    assert out.s == pytest.approx(7.0)
    # shaped = 2 lam e' + lam^2 e = 4 + 4 = 8; u_eq = (3 - 8) / 200 = -0.025
    assert out.u_eq == pytest.approx(-0.025)
    # k = 8 + |8 - 3| = 13
    assert out.k == pytest.approx(13.0)
    # u = -0.025 - (13 / 200) * 0.7 = -0.0705
    assert out.u == pytest.approx(-0.0705)
    assert new.error_integral == pytest.approx(0.51)  # 0.5 + 1 * 0.01


def test_generic_smc_fhat_enters_u_eq_and_k():
    p = _generic_params(f_hat=50.0)
    _, out = generic_smc_step(GenericSmcState(), 5.0, 2.0, 4.0, 1.0, 3.0, p, 0.01)
    # u_eq = (-50 + 3 - 2) / 200 = -0.245; k = 8 + |50 + 2 - 3| = 57
    assert out.u_eq == pytest.approx(-0.245)
    assert out.k == pytest.approx(57.0)
    assert out.u == pytest.approx(-0.245 - 57.0 / 200.0 * 0.3)


@pytest.mark.parametrize("theta, expected", [(-1000.0, 10.0), (1000.0, -10.0)])
def test_generic_smc_output_clamped_to_output_range(theta, expected):
    p = _generic_params(integral_surface=True)
    _, out = generic_smc_step(GenericSmcState(), theta, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    assert out.u == expected
    assert out.saturated


def test_generic_smc_custom_output_range():
    p = _generic_params(output_min=-2.0, output_max=3.0, integral_surface=True)
    _, hi = generic_smc_step(GenericSmcState(), -1000.0, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    _, lo = generic_smc_step(GenericSmcState(), 1000.0, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    assert (hi.u, lo.u) == (3.0, -2.0)


@pytest.mark.parametrize("theta", [-1000.0, 1000.0])
def test_generic_smc_integral_frozen_when_saturated_in_error_direction(theta):
    p = _generic_params(integral_surface=True)
    new, out = generic_smc_step(GenericSmcState(0.2), theta, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    assert out.saturated
    assert new.error_integral == 0.2


def test_generic_smc_integral_runs_when_saturated_against_error_direction():
    # e = +0.1 (above target), but a huge desired acceleration pushes u to +max: integrate.
    p = _generic_params(integral_surface=True)
    new, out = generic_smc_step(GenericSmcState(0.0), 0.1, 0.0, 0.0, 0.0, 1e5, p, 0.01)
    assert out.saturated and out.u == 10.0
    assert new.error_integral == pytest.approx(0.1 * 0.01)


def test_generic_smc_integral_runs_only_inside_its_window():
    # e = 10 deg, beyond integral_window_deg = 8: s = 2 lam e + lam^2 I = 40 + 0.8, u_eq = -40 / 200,
    # k = 8 + 40, u = -0.2 - 48 / 200 = -0.44, not saturated; the integral must not grow (integrated
    # while the wheel lagged a fast profile, it carried the wheel past its envelope on arrival) ...
    p = _generic_params(integral_surface=True)
    assert p.integral_window_deg == 8.0
    new, out = generic_smc_step(GenericSmcState(0.2), 10.0, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    assert out.s == pytest.approx(40.8) and not out.saturated
    assert out.u == pytest.approx(-0.44)
    assert new.error_integral == 0.2
    # ... and inside the window it does.
    new, _ = generic_smc_step(GenericSmcState(0.2), 5.0, 0.0, 0.0, 0.0, 0.0, p, 0.01)
    assert new.error_integral == pytest.approx(0.2 + 5.0 * 0.01)


def test_generic_smc_centering_load_enters_fhat_as_minus_c_theta():
    p = _generic_params(centering_per_s2=2.0)
    _, out = generic_smc_step(GenericSmcState(), 5.0, 2.0, 4.0, 1.0, 3.0, p, 0.01)
    # fhat = -2 * 5 = -10: u_eq = (10 + 3 - 2) / 200 = 0.055; k = 8 + |-10 + 2 - 3| = 19
    assert out.u_eq == pytest.approx(0.055)
    assert out.k == pytest.approx(19.0)
    assert out.u == pytest.approx(0.055 - 19.0 / 200.0 * 0.3)


def test_generic_smc_unsaturated_integrates_error():
    p = _generic_params(integral_surface=True)
    new, out = generic_smc_step(GenericSmcState(0.0), -0.5, 0.0, 0.0, 0.0, 0.0, p, 0.02)
    assert not out.saturated
    assert new.error_integral == pytest.approx(-0.5 * 0.02)


# ------------------------------------------------------------------- rate-limited profile
PROFILE_CASES = [
    (30.0, 60.0, 400.0, 0.01),
    (30.0, 8.0, 8.0, 0.01),
    (-5.0, 60.0, 400.0, 0.01),
    (100.0, 60.0, 400.0, 0.01),
    (0.3, 60.0, 400.0, 0.01),
]


def _run_profile(target, vmax, amax, dt, start=0.0, max_steps=100000):
    st = ProfileState(start, 0.0, 0.0)
    traj = [st]
    for _ in range(max_steps):
        st = rate_limited_profile(st, target, vmax, amax, dt)
        traj.append(st)
        if st.position == target and st.velocity == 0.0:
            break
    return traj


@pytest.mark.parametrize("target, vmax, amax, dt", PROFILE_CASES)
def test_rate_limited_profile_reaches_target_without_overshoot(target, vmax, amax, dt):
    traj = _run_profile(target, vmax, amax, dt)
    final = traj[-1]
    assert final.position == target  # exactly, not approximately
    assert final.velocity == 0.0
    assert abs(final.acceleration) <= amax + 1e-9  # the step that took off the last of the speed
    sign = math.copysign(1.0, target)
    for a, b in zip(traj, traj[1:]):
        assert sign * b.position <= sign * target  # never beyond the target
        assert sign * (b.position - a.position) >= 0.0  # monotonic: no reversal


@pytest.mark.parametrize("target, vmax, amax, dt", PROFILE_CASES)
def test_rate_limited_profile_never_exceeds_max_velocity(target, vmax, amax, dt):
    for st in _run_profile(target, vmax, amax, dt):
        assert abs(st.velocity) <= vmax + 1e-9


@pytest.mark.parametrize("target, vmax, amax, dt", PROFILE_CASES)
def test_rate_limited_profile_acceleration_within_limit_before_arrival(target, vmax, amax, dt):
    traj = _run_profile(target, vmax, amax, dt)
    for a, b in zip(traj, traj[1:]):  # every step, the arrival included
        assert abs(b.velocity - a.velocity) / dt <= amax + 1e-6
        assert abs(b.acceleration) <= amax + 1e-9


def test_rate_limited_profile_reaches_cruise_velocity_on_a_long_move():
    traj = _run_profile(100.0, 60.0, 400.0, 0.01)
    assert max(st.velocity for st in traj) == pytest.approx(60.0)
    # the move takes about d/v + v/a = 100/60 + 60/400 = 1.82 s
    assert (len(traj) - 1) * 0.01 == pytest.approx(100.0 / 60.0 + 60.0 / 400.0, abs=0.05)


def test_rate_limited_profile_stays_at_target():
    st = ProfileState(12.0, 0.0, 0.0)
    assert rate_limited_profile(st, 12.0, 60.0, 400.0, 0.01) == ProfileState(12.0, 0.0, 0.0)


@pytest.mark.parametrize("target, vmax, amax, dt", [(30.0, 8.0, 8.0, 0.01), (30.0, 60.0, 400.0, 0.01)])
def test_rate_limited_profile_arrival_step_respects_max_accel(target, vmax, amax, dt):
    traj = _run_profile(target, vmax, amax, dt)
    for a, b in zip(traj, traj[1:]):  # including the arrival step
        assert abs(b.velocity - a.velocity) / dt <= amax * 1.05


# --------------------------------------------------------------------- heading reference
def _ref_run(psi0, target, p, dt=0.01, n=2000, speed=None):
    st = ProfileState(psi0, 0.0, 0.0)
    out = [st]
    for _ in range(n):
        st = heading_reference_step(st, target, p, dt, speed)
        out.append(st)
    return out


def test_heading_reference_respects_rate_and_accel_limits():
    p = HeadingReferenceParams(natural_frequency=2.0, max_rate_deg_s=15.0, max_accel_deg_s2=10.0,
                               min_turn_radius_m=0.0)
    traj = _ref_run(0.0, 90 * DEG, p)
    assert max(abs(s.velocity) for s in traj) == pytest.approx(15 * DEG)  # reaches the limit
    for s in traj:
        assert abs(s.velocity) <= 15 * DEG + 1e-12
        assert abs(s.acceleration) <= 10 * DEG + 1e-12
    assert traj[-1].position == pytest.approx(90 * DEG, abs=0.5 * DEG)


def test_heading_reference_turns_the_short_way_across_180():
    p = HeadingReferenceParams(min_turn_radius_m=0.0)
    traj = _ref_run(170 * DEG, -170 * DEG, p, n=3000)
    # 20 deg counter-clockwise through 180, not 340 deg clockwise
    assert traj[1].velocity > 0.0
    assert all(s.velocity >= -1e-12 for s in traj[:200])
    for s in traj:
        assert -math.pi < s.position <= math.pi  # psi_d stays wrapped
    assert abs(traj[-1].position - (-170 * DEG)) < 0.5 * DEG


def test_heading_reference_rate_limited_by_speed_over_min_turn_radius():
    p = HeadingReferenceParams(natural_frequency=2.0, max_rate_deg_s=15.0, max_accel_deg_s2=100.0,
                               min_turn_radius_m=10.0)
    traj = _ref_run(0.0, 90 * DEG, p, n=500, speed=1.0)
    # r_max = min(15 deg/s, 1.0 / 10 rad/s = 5.73 deg/s)
    assert max(abs(s.velocity) for s in traj) == pytest.approx(0.1)
    fast = _ref_run(0.0, 90 * DEG, p, n=500, speed=5.0)
    # 5 / 10 = 0.5 rad/s > 15 deg/s = 0.262 rad/s: the configured rate wins
    assert max(abs(s.velocity) for s in fast) == pytest.approx(15 * DEG)


def test_heading_reference_speed_floor_of_half_a_metre_per_second():
    p = HeadingReferenceParams(natural_frequency=2.0, max_accel_deg_s2=100.0, min_turn_radius_m=10.0)
    traj = _ref_run(0.0, 90 * DEG, p, n=300, speed=0.0)
    assert max(abs(s.velocity) for s in traj) == pytest.approx(0.5 / 10.0)


def test_heading_reference_first_step_hand_worked():
    p = HeadingReferenceParams(natural_frequency=0.6, damping_ratio=1.0, max_rate_deg_s=15.0,
                               max_accel_deg_s2=10.0, min_turn_radius_m=0.0)
    st = heading_reference_step(ProfileState(0.0, 0.0, 0.0), 1 * DEG, p, 0.1)
    # acc = wn^2 err = 0.36 * 0.017453 = 0.0062832 rad/s^2 (< 10 deg/s^2); vel = acc dt; pos = vel dt
    assert st.acceleration == pytest.approx(0.36 * DEG)
    assert st.velocity == pytest.approx(0.036 * DEG)
    assert st.position == pytest.approx(0.0036 * DEG)


# ------------------------------------------------------------------------- rate estimator
def test_rate_estimator_converges_to_ramp_slope():
    est = RateEstimator(cutoff_hz=15.0)
    assert est.update(0.0, 1.0) == 0.0  # no rate from a single sample
    rate = 0.0
    for n in range(1, 101):
        rate = est.update(n * 0.01, 1.0 + 0.3 * n * 0.01)
    assert rate == pytest.approx(0.3, abs=1e-6)


def test_rate_estimator_first_difference_is_low_pass_filtered():
    est = RateEstimator(cutoff_hz=15.0)
    est.update(0.0, 0.0)
    r = est.update(0.01, 0.01)  # raw = 1.0
    tau = 1.0 / (2.0 * math.pi * 15.0)
    assert r == pytest.approx(0.01 / (tau + 0.01))  # alpha * raw, alpha = dt / (tau + dt) = 0.485
    assert 0.0 < r < 1.0


def test_rate_estimator_ignores_repeated_timestamp():
    est = RateEstimator()
    est.update(0.0, 0.0)
    r1 = est.update(0.01, 0.01)
    r2 = est.update(0.01, 5.0)  # dt = 0: no update
    assert r2 == r1


def test_generic_smc_coulomb_feedforward_pushes_in_the_direction_of_the_profile():
    # fhat_gen = -c sgn(theta_d'): u_eq gains +c / b_hat when the profile moves forward, -c / b_hat backward.
    p0 = _generic_params()
    pc = _generic_params(coulomb_friction_deg_s2=200.0)
    b_hat = math.sqrt(100.0 * 400.0)
    args = dict(theta=1.0, theta_rate=0.0, theta_d=1.0, theta_accel_d=0.0, dt=0.01)
    _, fwd0 = generic_smc_step(GenericSmcState(), theta_rate_d=5.0, p=p0, **args)
    _, fwdc = generic_smc_step(GenericSmcState(), theta_rate_d=5.0, p=pc, **args)
    _, backc = generic_smc_step(GenericSmcState(), theta_rate_d=-5.0, p=pc, **args)
    _, still = generic_smc_step(GenericSmcState(), theta_rate_d=0.0, p=pc, **args)
    assert fwdc.u_eq - fwd0.u_eq == pytest.approx(200.0 / b_hat)
    _, back0 = generic_smc_step(GenericSmcState(), theta_rate_d=-5.0, p=p0, **args)
    assert backc.u_eq - back0.u_eq == pytest.approx(-200.0 / b_hat)
    assert still.u_eq == pytest.approx(0.0)
