"""Chapter 3 (Mastory 2014): the arm's rigid-body SMC (Eqs. 3-28..3-33), the nonlinear arm against the
reduced link model, and every claim of ``hil.reproduce.chapter3`` as a test: passing where it
reproduces, a strict xfail with its reason where it does not (``hil reproduce chapter3`` lists the
same rows with the numbers)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hil.reproduce import chapter3 as c3
from hil.reproduce.claims import Claim
from hil.sim import arm
from hil.sim import flexible_link as fl
from supervisor.arm_control import (
    TABLE_3_4,
    TABLE_3_5,
    ArmMeasurement,
    ArmReference,
    JointSmcParams,
    arm_smc_step,
    joint_smc,
)

SQ10 = math.sqrt(10.0)


# ------------------------------------------------------------------- the SMC by hand
def test_tables_3_4_and_3_5():
    assert (TABLE_3_4.theta.model_error_bound, TABLE_3_4.r.model_error_bound) == (200.0, 50.0)
    assert (TABLE_3_4.theta.lambda_, TABLE_3_4.theta.phi, TABLE_3_4.theta.eta) == (10.0, 0.001, 10.0)
    assert (TABLE_3_5.theta.model_error_bound, TABLE_3_5.r.model_error_bound) == (5.0, 2.0)
    assert (TABLE_3_5.theta.lambda_, TABLE_3_5.r.lambda_) == (100.0, 5.0)
    assert (TABLE_3_5.theta.phi, TABLE_3_5.r.phi, TABLE_3_5.theta.eta, TABLE_3_5.r.eta) == (0.01, 0.001, 5.0, 1.0)
    for j in (TABLE_3_4.theta, TABLE_3_4.r, TABLE_3_5.theta, TABLE_3_5.r):
        assert (j.b_min, j.b_max, j.f_hat) == (1.0, 10.0, 0.0)


def test_sliding_surface_equivalent_control_and_gain():
    """Eqs. 3-30..3-33 with Table 3-4's revolute row, outside the boundary layer."""
    p = TABLE_3_4.theta
    out = joint_smc(0.01, 0.02, 0.0, 0.0, 0.5, p)
    assert out.s == pytest.approx(0.02 + 10 * 0.01)  # s = x~' + lambda x~
    assert out.u_eq == pytest.approx((0.5 - 10 * 0.02) / SQ10)  # b_hat = sqrt(1 * 10)
    k = SQ10 * (200 + 10) + (SQ10 - 1) * abs(10 * 0.02 - 0.5)  # beta = sqrt(10 / 1)
    assert out.k == pytest.approx(k)
    assert out.u == pytest.approx(out.u_eq - k / SQ10)  # sat(s / phi) = 1


def test_boundary_layer_is_linear_inside_and_saturates_outside():
    p = JointSmcParams(lambda_=10.0, eta=10.0, model_error_bound=200.0, phi=0.001)
    inside = joint_smc(0.00005, 0.0, 0.0, 0.0, 0.0, p)  # s = 0.0005 = phi / 2
    assert inside.u == pytest.approx(inside.u_eq - inside.k / SQ10 * 0.5)
    edge = joint_smc(-0.0001, 0.0, 0.0, 0.0, 0.0, p)  # s = -phi
    beyond = joint_smc(-0.01, 0.0, 0.0, 0.0, 0.0, p)  # s = -100 phi
    assert edge.u - edge.u_eq == pytest.approx(edge.k / SQ10)
    assert beyond.u - beyond.u_eq == pytest.approx(beyond.k / SQ10)


def test_arm_step_drives_both_joints_independently():
    ref = ArmReference(0.1, 0.0, 0.0, 0.35, 0.0, 0.0)
    cmd = arm_smc_step(ArmMeasurement(0.0, 0.0, 0.35, 0.0), ref, TABLE_3_5)
    assert cmd.torque > 0.0 and cmd.force == pytest.approx(0.0)  # behind in theta_1, on target in r
    assert cmd.theta.s == pytest.approx(-100 * 0.1)


def test_a_joint_reaches_its_target_within_the_sliding_conditions_bound():
    """x'' = b u + f with b = 2 in [b_min, b_max] and |f| = |3 sin 5t| < F = 5 (Table 3-5's revolute row):
    the boundary layer is reached within |s(0)| / eta and x then stays within phi / lambda of x_d."""
    p = TABLE_3_5.theta
    dt, x, v, t = 1e-4, 0.1, 0.0, 0.0
    s0 = p.lambda_ * x
    reached = None
    for k in range(int(3.0 / dt)):
        u = joint_smc(x, v, 0.0, 0.0, 0.0, p).u
        a = 2.0 * u + 3.0 * math.sin(5.0 * t)
        x, v, t = x + v * dt, v + a * dt, t + dt
        if reached is None and abs(v + p.lambda_ * x) <= p.phi:
            reached = t
    assert reached is not None and reached <= s0 / p.eta
    assert abs(x) <= 1.05 * p.phi / p.lambda_
    assert reached > 0.01  # it did have to travel


# --------------------------------------------------------------------- the arm model
def _energy(m: arm.ArmModel, x: np.ndarray) -> float:
    mm, _ = m.mass(x)
    v = x[6:]
    return 0.5 * float(v @ mm @ v) + 0.5 * m.ei / x[1] ** 3 * float(m.k4 @ (x[2:4] ** 2 + x[4:6] ** 2))


def test_nonlinear_arm_conserves_energy_without_damping_gravity_or_control():
    lp = dataclasses.replace(fl.LinkParams(), damping=(0.0, 0.0, 0.0, 0.0), g=0.0)
    m = arm.ArmModel(arm.ArmParams(link=lp))
    x = [0.1, 0.7, 0.01, -0.002, 0.005, 0.001, 0.8, 0.1, 0.1, 0.5, -0.2, 0.3]
    e0 = _energy(m, np.array(x))
    dt = 1e-4
    for _ in range(3000):
        d1 = x[6:] + m.accel(x, (0.0, 0.0))
        y = [a + 0.5 * dt * b for a, b in zip(x, d1)]
        d2 = y[6:] + m.accel(y, (0.0, 0.0))
        y = [a + 0.5 * dt * b for a, b in zip(x, d2)]
        d3 = y[6:] + m.accel(y, (0.0, 0.0))
        y = [a + dt * b for a, b in zip(x, d3)]
        d4 = y[6:] + m.accel(y, (0.0, 0.0))
        x = [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, d1, d2, d3, d4)]
    assert abs(x[1] - 0.7) > 0.02  # the link did slide and the arm turn
    assert _energy(m, np.array(x)) == pytest.approx(e0, rel=1e-7)


def test_accel_in_floats_is_the_matrix_form():
    m = arm.ArmModel(arm.ArmParams())
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = np.array([0.1, 0.7, 0.01, -0.002, 0.005, 0.001, 0.8, 0.3, 0.1, 0.5, -0.2, 0.3]) * rng.uniform(0.5, 1.5, 12)
        assert m.accel(x.tolist(), (1.0, 2.0)) == pytest.approx(m.accel_matrix(x, (1.0, 2.0)).tolist(), rel=1e-9)


def test_rigid_input_gains_stay_in_the_tables_range_over_the_maneuver():
    m = arm.ArmModel(arm.ArmParams())
    for length in np.linspace(0.61, 0.9, 7):
        b1, b2 = m.rigid_input_gains(float(length))
        assert 1.0 <= b1 <= 10.0 and 1.0 <= b2 <= 10.0


def test_nonlinear_arm_holding_still_vibrates_as_the_reduced_model():
    """Joints held by the SMC at theta_1 = 0, l = 0.9 m from Eq. 3-34: the same free vibration."""
    nl = arm.simulate(arm.ArmParams(smc=TABLE_3_5, start="eq_3_34", reference="free"), 1, 0.5).link
    red = fl.simulate(fl.LinkParams(), "free", 1, 0.5)
    sel = np.ones(len(red.t), dtype=bool)
    assert c3.rel_error(nl.q[:, 0], red.q[:, 0], sel) < 0.01
    assert c3.rel_error(nl.q[:, 1], red.q[:, 1], sel) < 0.03
    assert np.max(np.abs(nl.q[:, 2:])) < 1e-4 * np.max(np.abs(red.q[:, 0]))  # nothing turns the arm


def test_arm_runs_are_deterministic():
    p = arm.ArmParams(smc=TABLE_3_5, start="eq_3_38")
    a, b = arm.simulate(p, 7, 0.2), arm.simulate(p, 7, 0.2)
    assert np.array_equal(a.link.q, b.link.q) and np.array_equal(a.link.q_measured, b.link.q_measured)
    assert np.array_equal(a.torque, b.torque)


def test_impulse_scenario_starts_at_the_static_deflection_and_the_tap_excites_both_modes():
    p = fl.LinkParams()
    run = fl.simulate(p, "impulse", 1, 0.6)
    assert run.q[0, :2] == pytest.approx(fl.static_deflection(p, 0.9))  # Eq. 3-37
    before = run.t < p.impulse_at_s
    assert np.ptp(run.q[before, 0]) < 1e-9  # at rest on its sag until the tap
    after = run.t > p.impulse_at_s + 0.01
    assert np.ptp(run.q[after, 0]) > 0.01 and np.ptp(run.q[after, 1]) > 1e-4


# ------------------------------------------------------------- the spillover truth
def test_third_mode_frequency_is_the_clamped_free_beams():
    """Without the payload the assumed modes are the beam's own: f_i = beta_i^2 / (2 pi l^2) sqrt(EI / rho A)."""
    p = fl.LinkParams(payload_kg=0.0)
    got = fl.natural_frequencies_hz(p, 0.9, 3)
    for b, f in zip(fl.BETA3, got):
        assert f == pytest.approx(b * b / (2 * math.pi * 0.81) * math.sqrt(p.ei / p.rho_a), rel=1e-9)
    assert fl.BETA3[2] == pytest.approx(7.854757, abs=1e-6)
    z = fl.damping_ratios(fl.LinkParams(), 0.9, 3)
    assert z[2] == pytest.approx(z[1], rel=0.01)  # the default third-mode damping: the second mode's ratio


def test_two_mode_truth_is_unchanged_by_the_three_mode_code():
    """The third mode at rest and uncoupled (no payload, no gravity) leaves the first two as the two-mode model."""
    p = fl.LinkParams(payload_kg=0.0, g=0.0, strain_noise=0.0)
    two = fl.simulate(p, "free", 1, 0.3)
    three = fl.simulate(dataclasses.replace(p, truth_modes=3), "free", 1, 0.3)
    assert np.max(np.abs(three.q - two.q)) < 1e-9 and np.max(np.abs(three.q_third)) < 1e-12
    assert np.max(np.abs(three.q_measured - two.q_measured)) < 1e-8


def test_third_mode_leaks_into_q_m_and_offsets_shift_it():
    p = fl.LinkParams(strain_noise=0.0)
    run = fl.simulate(p, "free", 1, 0.2)
    length, rng = run.length, np.random.default_rng(0)
    q3 = np.zeros((len(length), 2))
    q3[:, 0] = 1e-4  # the third mode out of plane only
    leak = fl.measure(p, run.q, length, rng, q3) - fl.measure(p, run.q, length, rng)
    c = fl.curvature_matrices(p, length[:1])[0]
    want = np.linalg.solve(c, fl.third_mode_curvatures(p, length[:1])[0] * 1e-4)
    assert leak[:, :2] == pytest.approx(np.tile(want, (len(length), 1)), rel=1e-9)
    assert np.all(leak[:, 2:] == 0.0)
    bias = (5e-6, -5e-6, 0.0, 0.0)
    shift = fl.measure(dataclasses.replace(p, gauge_bias_strain=bias), run.q, length, rng) - fl.measure(p, run.q, length, rng)
    assert shift[:, :2] == pytest.approx(np.tile(np.linalg.solve(c, np.array(bias[:2]) / p.radius_m), (len(length), 1)),
                                         rel=1e-6)


def test_adc_quantises_and_saturates():
    p = fl.LinkParams(adc_bits=4, adc_full_scale_strain=8e-3)  # LSB 1e-3 strain
    out = fl.adc(p, np.array([0.0014, -0.0016, 0.5, -0.5]))
    assert out.tolist() == pytest.approx([0.001, -0.002, 0.007, -0.008])
    assert fl.adc(fl.LinkParams(), np.array([1.234e-7]))[0] == 1.234e-7  # no ADC: read exactly


def test_spillover_changes_the_free_run_only_through_the_third_mode(runs):
    """The offsets and the ADC alone leave the rates as on the two-mode truth; the third mode alone is what
    breaks Eq. 3-15 and the rates (docs/chapter3.md), and the offsets do not ramp in the integrated rates."""
    notes = c3.spillover_notes(runs)
    third = next(n for n in notes if "third mode alone" in n)
    offsets = next(n for n in notes if "gauge offsets alone" in n)
    assert float(third.split("q_1m ")[1].split(",")[0]) > 0.1
    two = c3.rate_error(runs.free, runs.obs["free"]["smo"].trace, 0)
    assert f"SMO q_1' {two:.3f}" in offsets
    b, drift = c3.rate_drift(runs.free, runs.obs["free"]["sto"].trace, 0)
    assert abs(drift) < 1e-3 and abs(b) < 1e-3


# ------------------------------------------------------------------------ the claims
@pytest.fixture(scope="module")
def runs() -> c3.Runs:
    return c3.run_all(quick=True)


@pytest.fixture(scope="module")
def claims(runs: c3.Runs) -> dict[str, Claim]:
    return {c.id: c for c in c3.claims(runs)}


def test_the_reduced_model_is_enough_when_the_smc_does_not_chatter(runs):
    """On the maneuver from Eq. 3-36, the nonlinear arm under Table 3-5 moves the link as the reduced model
    with exact joints does; under Table 3-4 at a 10 kHz loop the boundary layer chatters (T_1 = +-211 N m)
    and the link's motion departs from it."""
    check = c3.model_check(runs)
    q1, q3 = check["Table 3-5"]
    assert q1 < 0.01 and q3 < 0.03
    assert check["Table 3-4"][1] > 0.2
    assert np.max(np.abs(runs.sim.torque)) > 200.0


NOT_REPRODUCED = {
    "ch3.model.static_q2": "Eq. 3-37's q_2 = 0.00046; the model that gives q_1 and the frequencies gives 0.000355",
    "ch3.eq315.single_gauge_q2": "one strain per plane fixes q_2m / q_1m by l: q_2m is not the second mode",
    "ch3.eq315.single_gauge_sto_q2_rate": "fed the single-gauge q_2m, the STO estimates its rate, not q_2'",
    "ch3.eq315.single_gauge_smo_q2_rate": "fed the single-gauge q_2m, the SMO estimates its rate, not q_2'",
    "ch3.free.sto_q1_rate": "the STO's q_1' carries the gauge noise its bandwidth passes (relative RMSE 0.36)",
    "ch3.free.sto_q2_rate": "the STO's q_2' carries the gauge noise its bandwidth passes (relative RMSE 0.37)",
    "ch3.free.smo_q1_rate": "the SMO's q_1' carries the gauge noise (relative RMSE 0.22 > 0.2)",
    "ch3.alike.free_accuracy": "STO q_1' RMSE 0.152 vs SMO 0.093 1/s on the free run",
    "ch3.alike.free_convergence": "STO 49.5 ms vs SMO 14.4 ms to converge on the free run",
    "ch3.sim.sto_q1_rate": "over the whole maneuver q_1' is small against the gauge noise the STO passes",
    "ch3.sim.sto_q3_rate": "the in-plane q_3' is small against the gauge noise the STO passes",
    "ch3.sim.smo_q1_rate": "over the whole maneuver q_1' is small against the gauge noise the SMO passes",
    "ch3.sim.smo_q3_rate": "the in-plane q_3' is small against the gauge noise the SMO passes",
    "ch3.alike.exp_convergence": "from Eq. 3-38 the STO takes about 4 times the SMO's time to converge",
    "ch3.exp.higher_modes_near_b_c": "not comparable: the models carry two modes per plane",
    # the spillover truth (third mode, gauge offsets, ADC): the project's rows
    "ch3.eq315.two_gauges_q1.spillover": "the third mode's strain leaks into q_1m through the two-mode Eq. 3-15",
    "ch3.eq315.two_gauges_q2.spillover": "the third mode's strain leaks into q_2m through the two-mode Eq. 3-15",
    "ch3.free.sto_q1_rate.spillover": "the STO passes the third mode's spillover into q_1'",
    "ch3.free.sto_q2_rate.spillover": "the STO passes the third mode's spillover into q_2'",
    "ch3.free.smo_q1_rate.spillover": "the SMO passes the third mode's spillover into q_1'",
    "ch3.free.smo_q2_rate.spillover": "the SMO passes the third mode's spillover into q_2'",
}
REPRODUCED = (
    "ch3.model.f1_extended", "ch3.model.f2_extended", "ch3.model.f1_retracted", "ch3.model.f2_retracted",
    "ch3.model.static_q1", "ch3.eq315.two_gauges_q1", "ch3.eq315.two_gauges_q2", "ch3.eq315.single_gauge_q1",
    "ch3.free.sto_convergence", "ch3.free.smo_convergence", "ch3.free.smo_q2_rate",
    "ch3.impulse.sto_q1", "ch3.impulse.sto_q2", "ch3.impulse.smo_q1", "ch3.impulse.smo_q2",
    "ch3.impulse.sto_q1_integrated", "ch3.impulse.sto_q2_integrated", "ch3.impulse.smo_q1_integrated",
    "ch3.impulse.smo_q2_integrated",
    "ch3.sim.tracking_theta", "ch3.sim.tracking_r", "ch3.exp.tracking_theta", "ch3.exp.tracking_r",
    "ch3.exp.sto_q1", "ch3.exp.sto_q3", "ch3.exp.smo_q1", "ch3.exp.smo_q3",
    "ch3.exp.sto_q1_integrated", "ch3.exp.sto_q3_integrated", "ch3.exp.smo_q1_integrated",
    "ch3.exp.smo_q3_integrated", "ch3.alike.exp_accuracy",
    "ch3.sim.second_mode_not_excited", "ch3.sim.sag_increases_at_b",
    # the spillover truth: after the 40 Hz filter, against q_m (which carries the spillover)
    "ch3.impulse.sto_q1.spillover", "ch3.impulse.sto_q2.spillover", "ch3.impulse.smo_q1.spillover",
    "ch3.impulse.smo_q2.spillover", "ch3.impulse.sto_q1_integrated.spillover",
    "ch3.impulse.sto_q2_integrated.spillover", "ch3.impulse.smo_q1_integrated.spillover",
    "ch3.impulse.smo_q2_integrated.spillover",
)
ROWS = [pytest.param(cid, id=cid) for cid in REPRODUCED] + [
    pytest.param(cid, id=cid, marks=pytest.mark.xfail(strict=True, reason=why)) for cid, why in NOT_REPRODUCED.items()]


def test_every_row_has_a_test(claims):
    assert set(claims) == set(REPRODUCED) | set(NOT_REPRODUCED)
    assert len(claims) == len(REPRODUCED) + len(NOT_REPRODUCED)


@pytest.mark.parametrize("cid", ROWS)
def test_claim(claims, cid):
    c = claims[cid]
    assert c.chapter == 3 and c.reason
    assert c.status == "reproduced", f"{c.claim}: dissertation {c.dissertation}, project {c.project} ({c.reason})"


# ------------------------------------------------------------- the parameters are checked
@pytest.mark.parametrize("kw, field", [
    ({"strain_noise": 5.0}, "strain_noise"), ({"strain_noise": -1e-6}, "strain_noise"),
    ({"payload_kg": -0.1}, "payload_kg"), ({"damping": (0.1, -1.0, 0.1, 1.0)}, "damping"),
    ({"sample_hz": 10.0}, "sample_hz"), ({"sample_hz": math.nan}, "sample_hz"),
    ({"gauge_from_tip_m": (1.2, 0.3)}, "gauge_from_tip_m"), ({"gauge_from_tip_m": (0.3, 0.3)}, "gauge_from_tip_m"),
    ({"strain_filter_hz": 6000.0}, "strain_filter_hz"), ({"truth_modes": 4}, "truth_modes"),
    ({"adc_bits": 1}, "adc_bits"), ({"radius_m": 0.0}, "radius_m"),
])
def test_link_params_refuse_bad_values_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=rf"^LinkParams\.{field}: "):
        fl.LinkParams(**kw)


def test_a_run_refuses_a_gauge_inside_the_second_link_and_a_too_slow_sample_rate():
    # 0.62 m from the tip: on the link fully protruded (0.9 m), inside the second link on the maneuver (l = 0.61 m at A)
    p = fl.LinkParams(gauge_from_tip_m=(0.62, 0.3))
    fl.simulate(p, "free", 1, 0.01)  # fully protruded: fine
    with pytest.raises(ValueError, match=r"^LinkParams\.gauge_from_tip_m: .*inside the second link"):
        fl.simulate(p, "maneuver", 1, 0.01)
    with pytest.raises(ValueError, match=r"^LinkParams\.sample_hz: .*highest mode"):
        fl.simulate(fl.LinkParams(sample_hz=100.0), "maneuver", 1, 0.5)  # 55.8 Hz at l = 0.61 m
    fl.simulate(fl.LinkParams(sample_hz=200.0), "maneuver", 1, 0.05)
    with pytest.raises(ValueError, match=r"^LinkParams\.sample_hz: .*fewer than 3 samples"):
        fl.simulate(fl.LinkParams(sample_hz=100.0), "free", 1, 0.01)
    for bad in (-1.0, 0.0, math.nan):
        with pytest.raises(ValueError, match=r"^duration_s: "):
            fl.simulate(fl.LinkParams(), "free", 1, bad)


@pytest.mark.parametrize("kw, field", [
    ({"hub_inertia_kg_m2": -1.0}, "hub_inertia_kg_m2"), ({"control_hz": 0.0}, "control_hz"),
    ({"control_hz": 3000.0}, "control_hz"), ({"link": fl.LinkParams(truth_modes=3)}, "link.truth_modes"),
])
def test_arm_params_refuse_bad_values_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=rf"^ArmParams\.{field}: "):
        arm.ArmParams(**kw)


# ------------------------------------------------------------- docs/chapter3.md's table
QUICK_DEPENDENT = ("ch3.exp.", "ch3.alike.exp_")  # the rows of the Table 3-5 maneuver, 3 s in the quick runs


def test_the_docs_claims_table_is_what_the_chapter_computes(claims):
    """Every row of docs/chapter3.md's claims table has the computed id and status, and (but for the Table 3-5
    maneuver's rows, which the quick runs shorten) the computed number as ``claims.json`` prints it."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "chapter3.md").read_text(encoding="utf-8")
    rows = {}
    for line in text.splitlines():
        if line.startswith("| `ch3."):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            rows[cells[0].strip("`")] = cells
    assert set(rows) == set(claims)
    for cid, cells in rows.items():
        c = claims[cid]
        assert cells[-1] == c.status, cid
        assert cells[3] == str(c.dissertation), cid
        if not cid.startswith(QUICK_DEPENDENT):
            assert cells[4] == str(c.project), (cid, cells[4], c.project)
