"""Tests for observers.sto (Eqs. 3-17..3-23, 4-21..4-25): gains, rules, readings, policies, the
Lyapunov conditions along trajectories, and the dissertation's findings of Sec. 4.4 on simulated data."""

from __future__ import annotations

import dataclasses
import math
import random
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.signals import wrap_pi
from observers.common import Measurement, sat
from observers.smo import SlidingModeObserver, SmoChannelParams, SmoParams
from observers.sto import (
    SelfTuningObserver,
    StoBoatConfig,
    StoChannelParams,
    StoParams,
    StoState,
    boat_sto,
    sto_init,
    sto_step,
)

NEG_INF = float("-inf")
TABLE_4_2 = StoChannelParams()  # the defaults are Table 4-2
TUNED = StoBoatConfig().xy
SMO_TUNED = SmoChannelParams(eta=0.01, rate_error_upper_bound=1.39, rate_error_desired=0.7, model_error_bound=1.0, phi=0.5)
POLICIES = ("hold", "new", "predict")


def params(ch: StoChannelParams = TUNED, n: int = 1, policy: str = "new", angle: bool = False, **kw) -> StoParams:
    return StoParams((ch,) * n, (angle,) * n, measurement_policy=policy, **kw)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- gains
def test_table_4_2_defaults_and_gains():
    ch = TABLE_4_2
    assert (ch.eta, ch.rate_error_upper_bound, ch.model_error_bound, ch.phi, ch.f_hat) == (1e-5, 0.001, 1e-4, 1e-4, 0.0)
    assert ch.k_position == pytest.approx(0.00101)  # Eq. 4-24
    assert ch.u_bound == ch.model_error_bound  # U = F by default
    assert ch.xi2_min == 0.5  # three triangular rules
    assert ch.k_switch == pytest.approx((1e-4 + 1e-4) / 0.5 + 1e-5)  # 4-25 over the partition
    assert ch.learning_rate == pytest.approx(ch.learning_fraction * 0.00101 * ch.k_switch / 1e-4)
    assert ch.gamma_constant == pytest.approx((1e-4 + 1e-4 + 1e-5) / (1e-8 * 0.5))


def test_one_rule_has_xi2_one():
    ch = dataclasses.replace(TUNED, rules=1)
    assert ch.xi2_min == 1.0
    assert ch.k_switch == pytest.approx(2 * ch.model_error_bound + ch.eta)


def test_learned_bound_overrides_f():
    ch = dataclasses.replace(TUNED, learned_bound=0.3)
    assert ch.u_bound == 0.3
    assert ch.k_switch == pytest.approx((ch.model_error_bound + 0.3) / 0.5 + ch.eta)


# ----------------------------------------------------------------------- fuzzy rules
@given(st.floats(-20.0, 20.0), st.sampled_from([2, 3, 5, 7]))
def test_firing_is_a_ruspini_partition_of_two_adjacent_rules(v, m):
    ch = dataclasses.replace(TUNED, rules=m, rule_span=4.0)
    i, f = ch.firing(0.0, v)
    assert 0 <= i <= m - 2 and 0.0 <= f <= 1.0
    w = [0.0] * m
    w[i] += 1.0 - f
    w[i + 1] += f
    assert sum(w) == pytest.approx(1.0)
    xi2 = sum(x * x for x in w) / sum(w) ** 2
    assert ch.xi2_min - 1e-12 <= xi2 <= 1.0
    # the firing centre is where the input is: z = v / span, centres -1 + 2k/(m-1)
    z = max(-1.0, min(1.0, v / 4.0))
    assert -1.0 + 2.0 * (i + f) / (m - 1) == pytest.approx(z)


def test_rule_input_position_uses_the_position_and_centre():
    ch = dataclasses.replace(TUNED, rules=3, rule_input="position", rule_center=1.0, rule_span=2.0)
    assert ch.firing(3.0, -100.0) == (1, pytest.approx(1.0))  # z = +1: the last rule
    assert ch.firing(1.0, 100.0) == (1, pytest.approx(0.0))  # z = 0: the middle rule alone
    assert ch.firing(-1.0, 0.0) == (0, pytest.approx(0.0))  # z = -1: the first rule


def test_firing_of_a_diverged_estimate_does_not_raise():
    assert TUNED.firing(0.0, math.nan) == (0, 0.0)


def test_learned_is_the_weighted_average_of_the_consequents():
    ch = dataclasses.replace(TUNED, rules=3, rule_span=4.0)
    r = (-1.0, 0.5, 2.0)
    assert ch.learned(0.0, 0.0, r) == pytest.approx(0.5)  # the middle rule alone
    assert ch.learned(0.0, 2.0, r) == pytest.approx(0.5 * 0.5 + 0.5 * 2.0)  # halfway to the last rule
    assert ch.learned(0.0, 99.0, r) == pytest.approx(2.0)


# ------------------------------------------------------------------------ readings
def test_derived_correction_by_hand():
    ch = dataclasses.replace(TUNED, rules=3, rule_span=4.0)
    r = (0.0, 0.1, -0.2)
    v = 2.0  # rules 1 and 2 fire with 1/2 each: xi^2 = 1/2
    dv, r2 = ch.correct(0.4, 0.2, 0.0, v, 0.1, r)
    assert dv == pytest.approx(-ch.k_switch * 0.5 * 0.4)  # -gamma s^2 xi^2 sat with gamma s^2 = K_sw
    step = ch.learning_rate * 0.1 * 0.4  # Gamma dt sat
    assert r2 == pytest.approx((0.0, 0.1 - step * 0.5, -0.2 - step * 0.5))


def test_derived_projection_keeps_the_consequents_in_u():
    ch = dataclasses.replace(TUNED, rules=1)
    dv, r = ch.correct(1.0, 10.0, 0.0, 0.0, 1000.0, (0.0,))
    assert r == (-ch.u_bound,)
    dv, r = ch.correct(-1.0, -10.0, 0.0, 0.0, 1000.0, (0.0,))
    assert r == (ch.u_bound,)


def test_literal_4_25_moves_the_output_by_f_plus_u_each_update():
    ch = dataclasses.replace(TUNED, rules=3, rule_span=4.0, reading="literal_4_25")
    r = (0.0, 0.3, 0.0)
    u_old = ch.learned(0.0, 1.0, r)
    dv, r2 = ch.correct(1.0, 1.0, 0.0, 1.0, 0.1, r)
    u_new = ch.learned(0.0, 1.0, r2)
    assert u_new - u_old == pytest.approx(-(ch.model_error_bound + abs(u_old) + ch.eta))  # independent of dt
    assert dv == pytest.approx(u_new - u_old)  # the bracket of 4-21b is the rules' output after the update
    _, r3 = ch.correct(1.0, 1.0, 0.0, 1.0, 1e-6, r)
    assert r3 == r2  # the update does not scale with the update period


def test_literal_constant_uses_one_gamma_times_s_squared():
    ch = dataclasses.replace(TUNED, rules=1, reading="literal_constant")
    dv, r = ch.correct(1.0, 2.0, 0.0, 0.0, 0.01, (0.0,))
    assert dv == pytest.approx(-ch.gamma_constant * 4.0)
    assert r == pytest.approx((-ch.gamma_constant * 4.0,))


# sat(s/phi) in [-1, 1]: zero, or at least 1e-300 in magnitude.  The test recovers the gain as -dv/sw, and for
# a subnormal sw (hypothesis found 5e-324) the product dv = -gain * sw has lost the gain's digits already.
SWITCH_VALUES = st.one_of(st.just(0.0), st.floats(1e-300, 1.0), st.floats(-1.0, -1e-300))


@given(SWITCH_VALUES, st.floats(-30.0, 30.0), st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_inequality_4_25_holds_at_every_step_of_the_derived_reading(sw, v, rs):
    """gamma s^2 sum(w^2)/(sum w)^2 > F + |sum w r / sum w| for every firing and every r in [-U, U]."""
    ch = dataclasses.replace(TUNED, rules=3, rule_span=4.0)
    r = tuple(x * ch.u_bound for x in rs)
    i, f = ch.firing(0.0, v)
    xi2 = (1 - f) ** 2 + f * f
    dv, _ = ch.correct(sw, 1.0, 0.0, v, 0.1, r)
    if sw != 0.0:
        gamma_s2_xi2 = -dv / sw
        assert gamma_s2_xi2 == pytest.approx(ch.k_switch * xi2)
        assert gamma_s2_xi2 > ch.model_error_bound + abs(ch.learned(0.0, v, r))


@settings(max_examples=60)
@given(st.floats(1e-3, 10.0), st.floats(1e-3, 10.0), st.floats(1e-3, 10.0), st.floats(1e-3, 0.99), st.sampled_from([1, 3, 5]))
def test_linearised_loop_is_hurwitz_for_every_rho_below_one(k_ub, f, phi, rho, m):
    """Inside the layer: s''' + a s'' + b s' + c s = 0, a = K/phi, b = K_sw xi^2/phi, c = Gamma xi^2/phi."""
    ch = StoChannelParams(eta=0.01, rate_error_upper_bound=k_ub, model_error_bound=f, phi=phi, rules=m,
                          learning_fraction=rho)
    for xi2 in (ch.xi2_min, 1.0):
        a, b, c = ch.k_position / phi, ch.k_switch * xi2 / phi, ch.learning_rate * xi2 / phi
        assert c / (a * b) == pytest.approx(rho)
        roots = np.roots([1.0, a, b, c])
        assert max(roots.real) < 0.0


def test_rho_above_one_would_not_be_hurwitz():
    # The reason learning_fraction is capped below 1: rho = 1.5 puts a root in the right half-plane.
    a, b = 2.8, 8.0
    assert max(np.roots([1.0, a, b, 1.5 * a * b]).real) > 0.0


# ------------------------------------------------------------------ one step, policies
def test_first_step_new_policy_by_hand():
    ch = dataclasses.replace(TUNED, rules=1)
    st0 = sto_init(params(ch))
    st1, est = sto_step(st0, 0.01, 0.01, Measurement((0.2,), (0.01,)), params(ch))
    sw = sat(-0.2 / ch.phi)
    assert est.surfaces == (pytest.approx(-0.2),)
    assert est.positions[0] == pytest.approx(-ch.k_position * sw * 0.01)
    assert est.rates[0] == pytest.approx(-ch.k_switch * sw * 0.01)
    assert st1.consequents[0][0] == pytest.approx(-ch.learning_rate * 0.01 * sw)
    assert st1.last_times == (0.01,)


def test_learned_term_predicts_between_fixes():
    ch = dataclasses.replace(TUNED, rules=1)
    st0 = StoState((1.0,), (2.0,), (0.5,), (1.0,), ((0.3,),))
    _, est = sto_step(st0, 0.6, 0.01, Measurement((1.0,), (0.5,)), params(ch))
    assert est.positions[0] == pytest.approx(1.02)
    assert est.rates[0] == pytest.approx(2.0 + 0.3 * 0.01)  # v' = fhat + sum w r / sum w without a fix


def _track(obs, signal, seconds=40.0, loop_hz=100, gps_hz=10, noise=0.0, seed=1, spikes=()):
    """Run an observer on y = signal(t) sampled at gps_hz in a loop_hz loop; returns t, rates, true rates."""
    rng = random.Random(seed)
    dt = 1.0 / loop_hz
    every = loop_hz // gps_hz
    obs.reset((signal(0.0)[0],))
    meas = Measurement((signal(0.0)[0],), (NEG_INF,))
    ts, rates, truth, positions = [], [], [], []
    for n in range(1, int(seconds * loop_hz) + 1):
        t = round(n * dt, 9)
        y, v = signal(t)
        if n % every == 0:
            spike = 5.0 if any(abs(t - s) < 1e-6 for s in spikes) else 0.0
            meas = Measurement((y + noise * rng.gauss(0.0, 1.0) + spike,), (t,))
        est = obs.step(t, dt, meas)
        ts.append(t)
        rates.append(est.rates[0])
        positions.append(est.positions[0])
        truth.append(v)
    return np.array(ts), np.array(rates), np.array(truth), np.array(positions)


@pytest.mark.parametrize("policy", POLICIES)
def test_ramp_is_tracked_under_every_policy(policy):
    obs = SelfTuningObserver(params(TUNED, policy=policy))
    t, v, vt, _ = _track(obs, lambda t: (1.0 + 0.5 * t, 0.5))
    assert np.max(np.abs(v[t > 25] - 0.5)) < 0.01


def test_the_rules_learn_a_constant_acceleration_the_smo_lags_behind():
    """Sec. 3.2's self-tuning: with fhat = 0 the SMO's rate lags a constant acceleration A by about
    A K_i / K_{i+N} (a type-2 loop); the STO's rules learn A and the lag goes."""
    acc = 0.4
    sig = lambda t: (0.5 * acc * t * t, acc * t)  # noqa: E731
    _, v_smo, vt, _ = _track(SlidingModeObserver(SmoParams((SMO_TUNED,), (False,))), sig, seconds=30.0)
    ch = dataclasses.replace(TUNED, rules=1)
    _, v_sto, _, _ = _track(SelfTuningObserver(params(ch)), sig, seconds=30.0)
    lag_smo = float(np.mean(np.abs(v_smo[-500:] - vt[-500:])))
    lag_sto = float(np.mean(np.abs(v_sto[-500:] - vt[-500:])))
    assert lag_smo == pytest.approx(acc * SMO_TUNED.k_position / SMO_TUNED.k_rate, rel=0.1)
    assert lag_sto < 0.05 * lag_smo


@pytest.mark.parametrize("policy", POLICIES)
def test_angle_channel_is_wrapped_across_pi(policy):
    psi = StoBoatConfig().psi
    obs = SelfTuningObserver(params(psi, policy=policy, angle=True))
    obs.reset((3.0,))
    obs.state = obs.state.replace(rates=(0.3,))
    worst_s, worst_r = 0.0, 0.0
    for n in range(1, 201):
        t = n * 0.01
        est = obs.step(t, 0.01, Measurement((wrap_pi(3.0 + 0.3 * t),), (t,)))
        worst_s = max(worst_s, abs(est.surfaces[0]))
        worst_r = max(worst_r, abs(est.rates[0] - 0.3))
        assert -math.pi < est.positions[0] <= math.pi
    assert worst_s < 0.01 and worst_r < 0.05


def test_shift_position_and_reset():
    obs = boat_sto(StoBoatConfig())
    obs.reset((1.0, 2.0, 3.0))
    obs.state = obs.state.replace(rates=(0.1, 0.2, 0.3), consequents=((0.1, 0.2, 0.3),) * 3)
    obs.shift_position(2, 0.25)
    assert obs.state.positions[:2] == (1.0, 2.0)
    assert obs.state.positions[2] == pytest.approx(wrap_pi(3.25))
    assert obs.state.anchors[2] == pytest.approx(3.25)
    assert obs.state.consequents == ((0.1, 0.2, 0.3),) * 3  # what the rules learned stays
    obs.reset()
    assert obs.state == sto_init(obs.params)


def test_boat_sto_is_x_y_psi_with_psi_an_angle():
    obs = boat_sto(StoBoatConfig())
    assert obs.params.angle_channels == (False, False, True)
    assert obs.params.channels == (StoBoatConfig().xy, StoBoatConfig().xy, StoBoatConfig().psi)
    assert obs.params.nominal_model is None  # fhat = 0, as Table 4-2


# --------------------------------------------- the Lyapunov conditions along trajectories
def _lyapunov_run(obs, ch_k: float, seconds: float = 20.0, h: float = 1e-3):
    """y = 1 + sin(0.8 t) measured every step from a zero start: returns s, e, s', e' per step (truth known)."""
    amp, w, y0 = 1.0, 0.8, 1.0
    obs.reset((0.0,))
    rows = []
    prev = None
    for n in range(int(seconds / h) + 1):
        t = n * h
        y = y0 + amp * math.sin(w * t)
        est = obs.step(t, h, Measurement((y,), (t,)))
        x, v = est.positions[0], est.rates[0]
        if prev is not None:
            tp, xp, vp = prev
            s = xp - (y0 + amp * math.sin(w * tp))
            e = vp - amp * w * math.cos(w * tp)
            sdot = (x - xp) / h - amp * w * math.cos(w * tp)
            edot = (v - vp) / h + amp * w * w * math.sin(w * tp)
            rows.append((s, e, sdot, edot))
        prev = (t, x, v)
    return np.array(rows)


@pytest.mark.parametrize("which", ["smo", "sto"])
def test_sliding_condition_3_20_and_the_decrease_of_v_outside_the_boundary_layer(which):
    """|f| = 0.64 <= F and |x'| <= 0.8 < |x~|_ub: along the trajectory from zero, outside the layer
    (|s| > phi) 1/2 d(s^2)/dt <= -eta |s| (Eq. 3-20), and V = e^2/2 decreases wherever e has the
    sign of s (Eq. 3-22 with 4-25 / 3-27); inside it the rate error settles below its bound."""
    if which == "smo":
        obs = SlidingModeObserver(SmoParams((SMO_TUNED,), (False,)))
        eta, phi, ub = SMO_TUNED.eta, SMO_TUNED.phi, SMO_TUNED.rate_error_upper_bound
    else:
        obs = SelfTuningObserver(params(TUNED))
        eta, phi, ub = TUNED.eta, TUNED.phi, TUNED.rate_error_upper_bound
    rows = _lyapunov_run(obs, 0.0)
    s, e, sdot, edot = rows.T
    outside = np.abs(s) > phi * 1.001
    assert outside.sum() > 100  # the run starts 1 m off: there is a reaching phase to check
    assert np.max(np.abs(e)) < ub  # the premise of 3-21 / 4-24 holds along the trajectory
    assert np.all(s[outside] * sdot[outside] <= -eta * np.abs(s[outside]))
    same_sign = outside & (e * s > 0)
    assert same_sign.sum() > 10
    assert np.all(e[same_sign] * edot[same_sign] < 0.0)
    late = slice(len(s) * 3 // 4, None)
    assert np.max(np.abs(s[late])) < phi  # s stays in the layer once there


# ------------------------------------------------------ Sec. 4.4: smoother, spike-immune?
def _boat_like(t: float) -> tuple[float, float]:
    """X of a boat running at 3 m/s and turning: X = 30 sin(0.1 t), X' = 3 cos(0.1 t) (0.3 m/s^2)."""
    return 30.0 * math.sin(0.1 * t), 3.0 * math.cos(0.1 * t)


def _smoothness_and_spike(obs_factory, seconds=80.0):
    t, v, vt, _ = _track(obs_factory(), _boat_like, seconds=seconds, noise=0.1)
    _, v_spiked, _, _ = _track(obs_factory(), _boat_like, seconds=seconds, noise=0.1, spikes=(50.0,))
    sel = t > 10.0
    d2 = np.diff(v[sel], 2)
    return (float(np.sqrt(np.mean(d2 * d2))), float(np.max(np.abs(v_spiked - v))),
            float(np.sqrt(np.mean((v[sel] - vt[sel]) ** 2))))


SMO_FACTORY = lambda: SlidingModeObserver(SmoParams((SMO_TUNED,), (False,)))  # noqa: E731


@pytest.mark.xfail(strict=True, reason=(
    "Does not reproduce with the tuned presets (same eta, |x~|_ub, F = 1, phi as the SMO): 4-25 makes the "
    "STO's switching gain (F + U)/xi2_min = 4 m/s^2 against the SMO's F K/|x~|_desired = 2, and the rules "
    "integrate each spike, so the STO's rate moves more under a 5 m spike and is rougher "
    "(hil bench observers --scenario spikes, seeds 1-3: spike response 0.82 vs 0.58 m/s)."))
def test_tuned_sto_is_smoother_and_moves_less_under_a_spike_than_the_tuned_smo():
    smooth_sto, spike_sto, _ = _smoothness_and_spike(lambda: SelfTuningObserver(params(TUNED)))
    smooth_smo, spike_smo, _ = _smoothness_and_spike(SMO_FACTORY)
    assert smooth_sto < smooth_smo
    assert spike_sto < spike_smo


GENTLE = dataclasses.replace(TUNED, model_error_bound=0.25, rate_error_upper_bound=1.0, learning_fraction=0.5)


def test_a_gentler_sto_is_smoother_and_spike_immune():
    """The finding does reproduce for an STO designed with a smaller F (0.25 m/s^2): smoother and less moved
    by a spike than the SMO, and on this gentle turn (0.3 m/s^2) more accurate, having learned it."""
    smooth_sto, spike_sto, rmse_sto = _smoothness_and_spike(lambda: SelfTuningObserver(params(GENTLE)))
    smooth_smo, spike_smo, rmse_smo = _smoothness_and_spike(SMO_FACTORY)
    assert smooth_sto < 0.6 * smooth_smo
    assert spike_sto < 0.8 * spike_smo
    assert rmse_sto < rmse_smo


def test_the_gentler_sto_pays_where_the_acceleration_exceeds_its_f():
    """A tight turn (3 m/s at 0.3 rad/s: 0.9 m/s^2, the approach U-turn) is beyond F = 0.25: the rules
    saturate at U = F and the switching term is too weak, so the gentle STO lags more than the SMO."""
    circle = lambda t: (10.0 * math.sin(0.3 * t), 3.0 * math.cos(0.3 * t))  # noqa: E731
    _, v_sto, vt, _ = _track(SelfTuningObserver(params(GENTLE)), circle, seconds=40.0)
    _, v_smo, _, _ = _track(SMO_FACTORY(), circle, seconds=40.0)
    rmse = lambda v: float(np.sqrt(np.mean((v[1000:] - vt[1000:]) ** 2)))  # noqa: E731
    assert rmse(v_sto) > 1.5 * rmse(v_smo)


def test_the_literal_4_25_reading_is_smoother_than_the_derived_one():
    """What the dissertation saw, with the literal per-step gamma of 4-25: the rate only changes through
    the rules' output (no direct switching jump at a fix), so it is smoother."""
    literal = dataclasses.replace(TUNED, reading="literal_4_25")
    smooth_lit, _, _ = _smoothness_and_spike(lambda: SelfTuningObserver(params(literal)))
    smooth_der, _, _ = _smoothness_and_spike(lambda: SelfTuningObserver(params(TUNED)))
    assert smooth_lit < 0.7 * smooth_der


def test_literal_constant_gamma_at_a_1_ms_step_diverges():
    """The issue's quick check: a constant gamma that satisfies 4-25 over |s| >= phi, with the rule update
    applied at every 1 ms step, diverges (integral gain gamma s^2 / dt)."""
    ch = dataclasses.replace(TUNED, reading="literal_constant")
    obs = SelfTuningObserver(params(ch, policy="hold"))
    obs.reset((0.0,))
    worst = 0.0
    for n in range(1, 20001):
        t = n * 1e-3
        est = obs.step(t, 1e-3, Measurement((30.0 * math.sin(0.1 * t),), (t,)))
        worst = max(worst, abs(est.rates[0])) if math.isfinite(est.rates[0]) else math.inf
        if worst > 1e3:
            break
    assert worst > 1e3
    derived = SelfTuningObserver(params(TUNED, policy="hold"))
    _, v, vt, _ = _track(derived, _boat_like, seconds=20.0, loop_hz=1000, gps_hz=1000)
    assert np.max(np.abs(v[5000:] - vt[5000:])) < 0.2  # the derived reading at the same step stays bounded


# ------------------------------------------------------------- firing, bit for bit
def _bits(value):
    """Floats by their IEEE bits (NaN and -0.0 included), recursively through tuples."""
    if isinstance(value, tuple):
        return tuple(_bits(v) for v in value)
    return struct.pack("<d", value) if isinstance(value, float) else value


@given(st.floats(-3.0, 3.0) | st.sampled_from([-1.0, 1.0, 1.0 - 2**-53, -1.0 + 2**-53, 0.0, -0.0, math.nan]),
       st.integers(2, 15))
def test_firing_is_the_clipped_int_formula_bit_for_bit(z_in, m):
    """firing's shoulders and end pairs without int(): the (i, f) of z clipped to [-1, 1],
    u = (z + 1) (m - 1) / 2, i = min(int(u), m - 2), f = u - i; at the input, at every rule's centre
    and next to it."""
    ch = dataclasses.replace(TUNED, rules=m, rule_center=0.0, rule_span=1.0)  # z = v
    centres = [2.0 * k / (m - 1) - 1.0 for k in range(m)]
    nearby = [math.nextafter(c, d) for c in centres for d in (-math.inf, math.inf)]
    for v in [z_in, *centres, *nearby]:
        z = 1.0 if v >= 1.0 else v if v > -1.0 else -1.0
        u = (z + 1.0) * 0.5 * float(m - 1)
        i = min(int(u), m - 2)
        assert _bits(ch.firing(0.0, v)) == _bits((i, u - i)), v


# ------------------------------------- sto_step's own loop (the new policy) against step_channels
def _general(params: StoParams) -> StoParams:
    """The same parameters with the fast loop switched off: step_channels with the rate laws."""
    general = dataclasses.replace(params)
    object.__setattr__(general, "new_derived", None)
    return general


def _wavy_measurements(n: int, steps: int, seed: int) -> list[tuple[float, float, Measurement]]:
    """Noisy positions, a gyro-like angle channel that wraps, fixes out of phase, late and missing,
    spikes, -0.0, NaN and inf."""
    rng = random.Random(seed)
    values, times = [0.0] * n, [NEG_INF] * n
    t, out = 0.0, []
    for k in range(steps):
        dt = 0.01 if rng.random() < 0.9 else rng.choice((0.001, 0.02, 0.1, 1.0))
        t += dt
        for j in range(n):
            if j == n - 1:
                if rng.random() < 0.9:
                    jump = rng.choice((0.0, 0.0, 2 * math.pi, -20.0))
                    values[j] = wrap_pi(0.4 * t) + rng.gauss(0.0, 0.05) + jump
                    times[j] = t
            elif k % 10 == 0 or rng.random() < 0.02:
                values[j] = 30.0 * math.sin(0.05 * t * (j + 1)) + rng.gauss(0.0, 0.5)
                times[j] = t - rng.choice((0.0, 0.0, 0.003, 0.7))
            r = rng.random()
            if r < 0.003:
                values[j] += rng.choice((50.0, -50.0, 1e6))
            elif r < 0.004:
                times[j] = NEG_INF
            elif r < 0.005:
                values[j] = -0.0
            elif r < 0.0053 and k > steps - 300:  # NaN sticks in an estimate: only near the end
                values[j] = math.nan
        out.append((t, dt, Measurement(tuple(values), tuple(times))))
    return out


def _fast_configurations() -> list[StoParams]:
    psi = StoBoatConfig().psi
    varied = [
        TUNED, psi, TABLE_4_2, dataclasses.replace(TUNED, rules=2), dataclasses.replace(TUNED, rules=4),
        dataclasses.replace(psi, rules=5, rule_input="position", rule_center=0.3, rule_span=2.0),
        dataclasses.replace(TUNED, rules=15, rule_span=0.5), dataclasses.replace(TUNED, learned_bound=0.05),
        dataclasses.replace(TUNED, f_hat=0.3, rule_center=-1.0), dataclasses.replace(psi, phi=1e-6, eta=0.0),
    ]
    out = [boat_sto(StoBoatConfig()).params,
           boat_sto(dataclasses.replace(StoBoatConfig(), nominal_model="coordinated_turn")).params]
    for k, ch in enumerate(varied):
        n = 1 + k % 5
        chs = tuple(varied[(k + j) % len(varied)] for j in range(n))
        out.append(StoParams(chs, tuple(j % 2 == 1 for j in range(n)), "new", 1, (0.5, 0.05, 5.0)[k % 3]))
    return out


def test_the_new_policy_loop_is_step_channels_bit_for_bit():
    """sto_step's loop for the new policy and the derived reading against the general path
    (step_channels with StoRateLaw) on varied channels, over 4 000 steps with resets and shifts."""
    configurations = _fast_configurations()
    assert all(p.new_derived is not None for p in configurations)
    for k, params in enumerate(configurations):
        n = len(params.channels)
        fast, general = SelfTuningObserver(params), SelfTuningObserver(_general(params))
        for obs in (fast, general):
            obs.reset(tuple(float(j) for j in range(n)))
        outputs = ([], [])
        for step, (t, dt, m) in enumerate(_wavy_measurements(n, 4000, seed=k)):
            for obs, out in zip((fast, general), outputs):
                if step % 1500 == 1499:
                    obs.reset()
                if step % 997 == 0:
                    obs.shift_position(n - 1, 3.0)
                est = obs.step(t, dt, m)
                out.append(_bits((est.t, est.positions, est.rates, est.surfaces, obs.state.last_times,
                                  obs.state.anchors, obs.state.consequents)))
        assert outputs[0] == outputs[1], k
        assert fast.state.consequents != sto_init(params).consequents  # the rules learned something


def test_the_new_policy_loop_applies_where_it_is_the_same_law_only():
    ch = TUNED
    assert params(ch, 3).new_derived is not None
    for other in (params(ch, 3, policy="hold"), params(ch, 3, policy="predict"), StoParams((), ()),
                  params(dataclasses.replace(ch, reading="literal_4_25"), 3),
                  params(dataclasses.replace(ch, reading="literal_constant"), 3),
                  StoParams((ch, dataclasses.replace(ch, rules=1)), (False, False))):
        assert other.new_derived is None, other


def test_the_new_policy_loop_refuses_a_short_measurement_as_step_channels_does():
    p = params(TUNED, 3)
    for short in (Measurement((0.0, 0.0), (0.1, 0.1)), Measurement((0.0,) * 3, (0.1,) * 2)):
        errors = []
        for q in (p, _general(p)):
            with pytest.raises(IndexError) as e:
                sto_step(sto_init(q), 0.1, 0.01, short, q)
            errors.append(str(e.value))
        assert errors[0] == errors[1] == "3 channels, but a measurement or state of 2"
