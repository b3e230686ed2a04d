"""Chapter 2 (non-collocated sensors and actuators on flexible beams): the models on hand-worked
cases, the controllers' steps, ``hil reproduce``, and every claim row as a test: passing where
it reproduces, a strict xfail with the claim's reason where it does not."""

from __future__ import annotations

import argparse
import importlib.machinery
import itertools
import json
import math
import sys
import types
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from hil.reproduce import chapter2, command
from hil.reproduce.claims import ChapterResult, Claim, FigureRef
from hil.sim import flexible_link
from hil.sim.beams import (
    CLAMPED_FREE_BEAM,
    PINNED_FREE_BEAM,
    BeamSection,
    PiezoPatches,
    clamped_free_model,
    eigenfunction,
    natural_frequency_closed_form,
    pinned_free_model,
    simulate,
)
from supervisor.beam_control import (
    ActiveDampingGains,
    SlidingModeGains,
    active_damping_sensor_gains,
    active_damping_torque,
    sliding_mode_torque,
)

# Computed once, when the tests are collected, so that each strict xfail carries its claim's reason.
CHAPTER = chapter2.build(chapter2.QUICK)


@pytest.fixture(scope="module")
def chapter() -> chapter2.Chapter2:
    return CHAPTER


def _reason(claim_id: str) -> str:
    return next((c.reason for c in CHAPTER.claims if c.id == claim_id), f"{claim_id}: no such claim")


# --------------------------------------------------------------------------- the models
def test_pinned_free_natural_frequencies_are_the_closed_form() -> None:
    # beta L = 3.92660, 7.06858, 10.21018 (tan = tanh); sqrt(EI / rho A) = sqrt(5.58677 / 0.0855068) = 8.08314
    expected = [3.92660**2 * 8.08314, 7.06858**2 * 8.08314, 10.21018**2 * 8.08314]  # 124.63, 403.87, 842.65
    assert pinned_free_model(3).natural_frequencies() == pytest.approx(expected, rel=2e-5)
    assert pinned_free_model(2, source="appendix").natural_frequencies() == pytest.approx(
        expected[:2], rel=1e-5
    )


def test_clamped_free_natural_frequencies_are_the_closed_form_without_the_patches() -> None:
    # beta L = 1.87510, 4.69409, 7.85476; sqrt(EI / rho A) = sqrt(4.74222 / 0.217742) = 4.66683
    expected = [1.87510**2 * 4.66683, 4.69409**2 * 4.66683, 7.85476**2 * 4.66683]  # 16.41, 102.83, 287.93
    bare = clamped_free_model(3)  # the text's model: the patches' own mass and stiffness left out
    assert bare.natural_frequencies() == pytest.approx(expected, rel=1e-5)
    assert bare.natural_frequencies() == pytest.approx(
        natural_frequency_closed_form(CLAMPED_FREE_BEAM, "clamped_free", 3), rel=1e-10
    )
    assert clamped_free_model(2, source="appendix").natural_frequencies() == pytest.approx(
        expected[:2], rel=1e-5
    )
    stiffened = clamped_free_model(3, patches=PiezoPatches(include_inertia=True)).natural_frequencies()
    assert stiffened[0] > expected[0] * 1.05  # the patches at the clamp stiffen it


@pytest.mark.parametrize("kind", ["pinned_free", "clamped_free"])
def test_eigenfunctions_meet_their_boundary_conditions_and_are_orthonormal(kind: str) -> None:
    for i in range(3):
        if kind == "pinned_free":
            assert float(eigenfunction(kind, i, 0.0)) == pytest.approx(
                0.0, abs=1e-9
            )  # pinned: Phi = Phi'' = 0
            assert float(eigenfunction(kind, i, 0.0, 2)) == pytest.approx(0.0, abs=1e-7)
        else:
            assert float(eigenfunction(kind, i, 0.0)) == pytest.approx(
                0.0, abs=1e-12
            )  # clamped: Phi = Phi' = 0
            assert float(eigenfunction(kind, i, 0.0, 1)) == pytest.approx(0.0, abs=1e-9)
        # free: Phi'' = Phi''' = 0
        assert float(eigenfunction(kind, i, 1.0, 2)) == pytest.approx(0.0, abs=1e-6)
        assert float(eigenfunction(kind, i, 1.0, 3)) == pytest.approx(0.0, abs=1e-5)
        for j in range(3):

            def product(x: float, i: int = i, j: int = j) -> float:
                return float(eigenfunction(kind, i, x) * eigenfunction(kind, j, x))

            inner = quad(product, 0, 1, limit=200)[0]
            assert inner == pytest.approx(1.0 if i == j else 0.0, abs=1e-7)
        x, h = 0.37, 1e-5  # each derivative is the next one's antiderivative
        for d in range(3):
            fd = (float(eigenfunction(kind, i, x + h, d)) - float(eigenfunction(kind, i, x - h, d))) / (2 * h)
            assert fd == pytest.approx(float(eigenfunction(kind, i, x, d + 1)), rel=1e-6)


def test_clamped_free_eigenfunctions_are_those_of_the_chapter_3_link() -> None:
    xi = np.linspace(0.0, 1.0, 11)
    for i in range(2):
        for d in (0, 2):
            assert eigenfunction("clamped_free", i, xi, d) == pytest.approx(
                flexible_link.mode_shape(i, xi, d), abs=1e-9
            )


def test_the_transfer_function_is_c_inverse_sia_b_and_n_over_d() -> None:
    model = pinned_free_model(2, source="appendix")
    for xi, w in ((0.2, 180.0), (0.63, 510.0), (0.9, 60.0)):
        direct = model.output_row(xi) @ np.linalg.solve(1j * w * np.eye(4) - model.a, model.b)
        assert model.transfer(np.array([xi]), np.array([w]))[0, 0] == pytest.approx(direct, rel=1e-9)
        num = model.shapes(np.array([xi]))[:, 0] @ model.numerators()
        assert np.polyval(num[::-1], 1j * w) / np.polyval(model.denominator()[::-1], 1j * w) == pytest.approx(
            direct, rel=1e-9
        )


def test_appendix_b_is_the_bare_clamped_free_beam() -> None:
    printed, computed = clamped_free_model(2, source="appendix"), clamped_free_model(2)
    # Appendix B's D_CF / (A^2 L^8 rho^2 h_pe): b_3 = 497.881 A L^4 EI rho + L^6 c^2, b_5 = 6002.16 EI^2, ...
    s = CLAMPED_FREE_BEAM
    rho_a, ei, c, L = s.rho_a, s.ei, s.damping_n_s_m, s.length_m
    b1 = rho_a**2 * L**8
    den = [6002.16 * ei**2, ei * L**3 * (485.519 + 12.3625) * c, 497.881 * L**4 * ei * rho_a + L**6 * c * c]
    assert printed.denominator() == pytest.approx(np.array([*den, rho_a * L**7 * 2 * c, b1]) / b1, rel=1e-5)
    assert np.sort(np.abs(printed.poles())) == pytest.approx(np.sort(np.abs(computed.poles())), rel=1e-5)
    assert printed.input == pytest.approx(computed.input, rel=1e-4)
    assert computed.input[0] > 0  # d_31 < 0 and Phi_1' rises from the clamp: B_CF > 0 (Appendix B's sign)
    with pytest.raises(ValueError):
        clamped_free_model(2, patches=PiezoPatches(include_inertia=True), source="appendix")


def test_the_transfer_function_has_appendix_as_coefficients() -> None:
    # Appendix A: a_1 = A L^6 rho (-5.4 Phi_1 + 10.01 Phi_2), a_2 = L^5 (-5.4 c_2 Phi_1 + 10.01 c_1 Phi_2),
    # a_3 = EI L^2 (-13482 Phi_1 + 2379.24 Phi_2), b_1 = A^2 L^8 rho^2, b_2 = A L^7 rho (c_1 + c_2),
    # b_3 = 2734.21 A L^4 EI rho + L^6 c_1 c_2, b_4 = EI L^3 (2496.49 c_1 + 237.722 c_2), b_5 = 593466 EI^2
    s = PINNED_FREE_BEAM
    rho_a, ei, c, L = s.rho_a, s.ei, s.damping_n_s_m, s.length_m
    model = pinned_free_model(2, source="appendix")
    b1 = rho_a**2 * L**8
    den = [593466 * ei**2, ei * L**3 * (2496.49 + 237.722) * c, 2734.21 * L**4 * ei * rho_a + L**6 * c * c]
    den = np.array([*den, rho_a * L**7 * 2 * c, b1]) / b1
    # to 1e-5: A_PF prints 237.721 and 2496.48 where b_3, b_4 use 2734.21, 237.722 and 2496.49
    assert model.denominator() == pytest.approx(den, rel=1e-5)
    phi = model.shapes(np.array([0.37]))[:, 0]
    a1 = -5.4 * phi[0] + 10.01 * phi[1]
    num = np.array([ei * L**2 * (-13482 * phi[0] + 2379.24 * phi[1]), L**5 * c * a1, rho_a * L**6 * a1]) / b1
    assert phi @ model.numerators() == pytest.approx(num, rel=1e-4)


def test_the_poles_are_fixed_and_the_damping_is_c_over_2_rho_a_l() -> None:
    model = pinned_free_model(2, source="appendix")

    def by_frequency(z: np.ndarray) -> np.ndarray:
        return z[np.argsort(z.imag)]

    poles = by_frequency(np.roots(model.denominator()[::-1]))
    assert poles == pytest.approx(by_frequency(model.poles()), rel=1e-9)
    sigma = PINNED_FREE_BEAM.damping_n_s_m / (2 * PINNED_FREE_BEAM.rho_a * PINNED_FREE_BEAM.length_m)
    assert poles.real == pytest.approx([-sigma] * 4, rel=1e-3)
    computed = pinned_free_model(2)
    assert np.sort(np.abs(computed.poles())) == pytest.approx(np.sort(np.abs(model.poles())), rel=1e-5)


def test_the_flip_range_is_where_the_high_frequency_gain_vanishes() -> None:
    # by hand: -5.4 Phi_1(x) + 10.01 Phi_2(x) = 0 at x/L = 0.5115 (the zero goes to infinity) and
    # -5.4 (7.06858)^4 Phi_1 + 10.01 (3.92660)^4 Phi_2 = 0 at 0.7023 (the zero comes through the origin)
    def phi(i: int, x: float) -> float:
        return float(eigenfunction("pinned_free", i, x))

    def a1(x: float) -> float:
        return -5.4 * phi(0, x) + 10.01 * phi(1, x)

    def a3(x: float) -> float:
        return -5.4 * 7.06858**4 * phi(0, x) + 10.01 * 3.92660**4 * phi(1, x)

    model = pinned_free_model(2, source="appendix")
    regions = chapter2.sensor_regions(model, 401)
    assert [r.g for r in regions] == [+1, None, -1, None]
    assert regions[0].end == pytest.approx(brentq(a1, 0.45, 0.6), abs=1e-6) == pytest.approx(0.5115, abs=1e-4)
    assert (
        regions[1].end == pytest.approx(brentq(a3, 0.65, 0.73), abs=1e-6) == pytest.approx(0.7023, abs=1e-4)
    )
    assert regions[2].end == pytest.approx(brentq(a1, 0.88, 0.95), abs=1e-6)


def test_zeros_at_0_2_are_imaginary_and_damped_like_the_poles() -> None:
    model = pinned_free_model(2, source="appendix")
    zeros = model.zeros(0.2)
    assert np.abs(zeros.imag) == pytest.approx([235.72] * 2, abs=0.01)
    # c_1 = c_2: a_2 / a_1 = c / (rho A L), the zeros decay as the poles do
    assert zeros.real == pytest.approx(model.poles().real[:2], rel=1e-6)
    assert chapter2.imaginary_zero_frequencies(model, 0.2) == pytest.approx([abs(zeros[0].imag)], rel=1e-6)


def test_the_rigid_rotation_adds_a_double_pole_at_the_origin() -> None:
    rigid = pinned_free_model(2, rigid_body=True)
    assert rigid.natural_frequencies()[0] == 0.0
    assert chapter2.pole_zero_pattern(rigid, 0.1) == "pole(0)-zero-pole-zero-pole"  # near the pin: collocated


def test_a_run_is_the_same_bit_for_bit() -> None:
    model = pinned_free_model(2, source="appendix")
    res = chapter2.Resolution(run_s=0.05)
    a, b = chapter2.smc_run(model, 0.2, +1, res), chapter2.smc_run(model, 0.2, +1, res)
    assert np.array_equal(a.run.q, b.run.q) and np.array_equal(a.run.u, b.run.u)


# --------------------------------------------------------------------------- the controllers
def test_sliding_mode_torque_is_eqs_2_19_to_2_23() -> None:
    g = SlidingModeGains()
    assert g.b2_hat == pytest.approx(math.sqrt(5000)) and g.beta == pytest.approx(math.sqrt(50))
    out = sliding_mode_torque(w=1e-4, w_dot=-2e-4, gains=g)
    s = -2e-4 + 5 * 1e-4
    k = g.beta * (1e4 + 100) + (g.beta - 1) * abs(5 * -2e-4)
    assert out.s == pytest.approx(s) and out.k == pytest.approx(k)
    assert out.torque == pytest.approx(-(5 * -2e-4) / g.b2_hat - k / g.b2_hat * s / 0.001)
    assert sliding_mode_torque(1e-4, -2e-4, g, sign=-1).torque == pytest.approx(-out.torque)
    assert sliding_mode_torque(1.0, 0.0, g).torque == pytest.approx(-k_at(g, 0.0) / g.b2_hat)  # saturated
    with pytest.raises(ValueError):
        sliding_mode_torque(0.0, 0.0, g, sign=0)


def k_at(g: SlidingModeGains, w_dot: float) -> float:
    return g.beta * (g.f2_bound + g.eta) + abs(g.beta - 1) * abs(g.f2_hat + g.lam * w_dot)


def test_active_damping_gains_undo_the_mode_shapes_eq_2_26() -> None:
    gains = ActiveDampingGains()
    for shapes in ((-0.966, 1.400), (0.5, -0.2), (1.9, 1.1)):
        k = active_damping_sensor_gains(gains, shapes)
        assert [ki * p for ki, p in zip(k, shapes)] == pytest.approx(list(gains.k_bar))
        assert active_damping_torque((shapes[0] * 2.0, shapes[1] * -3.0), k) == pytest.approx(
            -(-96 * 2.0 + 140 * -3.0)
        )
    with pytest.raises(ValueError):
        active_damping_sensor_gains(gains, (0.0, 1.0))


# --------------------------------------------------------------------------- every claim row
REPRODUCED = [
    "ch2.appendix.a31",
    "ch2.appendix.b4",
    "ch2.appendix.B3",
    "ch2.appendix.B4",
    "ch2.appendix.a3_1",
    "ch2.appendix.a3_2",
    "ch2.appendix.b3",
    "ch2.appendix_b.a31",
    "ch2.appendix_b.a42",
    "ch2.appendix_b.b3",
    "ch2.appendix_b.b5",
    "ch2.pf.gminus_start",
    "ch2.pf.gminus_end",
    "ch2.pf.nmp_at_0.6",
    "ch2.pf.pattern_0.2",
    "ch2.pf.pattern_0.6",
    "ch2.pf.pattern_0.72",
    "ch2.pf.fine_lines",
    "ch2.pf.pattern_0.88",
    "ch2.pf.nodes",
    "ch2.pf.point_a_phase",
    "ch2.pf3.imag_zero_0.6",
    "ch2.cf.mode1_nodes",
    "ch2.cf.partition",
    "ch2.cf.nodes",
    "ch2.pf3.nodes",
    "ch2.cf3.nodes",
    "ch2.smc_0.2",
    "ch2.smc_0.6",
    "ch2.smc_0.6.gminus",
    "ch2.smc_0.8",
    "ch2.smc_0.8.gminus",
    "ch2.smc_rigid_0.2",
    "ch2.smc_0.2.equal_opposite",
    "ch2.smc_0.2.sustained",
    "ch2.ad_0.2",
    "ch2.ad_0.6",
    "ch2.ad_0.8",
    "ch2.ad_0.2.torque_peak",
    "ch2.ad_0.2.torque_dc",
    "ch2.smc_0.2.sampled_10khz",
    "ch2.smc_0.8.gminus.sampled_1khz",
    "ch2.smc_0.8.gminus.sampled_10khz",
    "ch2.ad_0.2.sampled_1khz",
    "ch2.ad_0.2.sampled_10khz",
]
# id -> the phrase of the claim's reason that says why it does not reproduce (checked below)
NOT_REPRODUCED = {
    "ch2.appendix.a42": "a_PF42's 2496.48 is truncated, not rounded",
    "ch2.appendix.b5": "b_5 was formed from the truncated value",
    "ch2.appendix.coupling": "the printed cross terms are quadrature residue",
    "ch2.appendix_b.coupling": "the printed cross terms are quadrature residue",
    "ch2.appendix_b.a3": "a_3's 12.3625 is one unit above it",
    "ch2.appendix.b4_c2": "b_4's 237.722 is one unit above it",
    "ch2.pf.flip_range": "the dissertation's ends are where the loci leave its map",
    "ch2.pf.np1": "rule: +-0.05 rad/s",
    "ch2.pf.point_a_omega": "rule: +-0.05 rad/s",
    "ch2.pf.flip_range.rigid": "the dissertation's numbers come from the elastic-only model",
    "ch2.pf.np1.rigid": "the dissertation's 235.8 comes from the elastic-only model",
    "ch2.smc3_0.6": "so the sliding surface's zero dynamics are unstable",
    "ch2.smc_0.2.torque_peak": "it sits on the zero at x*/L = 0.2",
    "ch2.ad_0.2.equal_opposite": "rule: <= 0.01 (as for the SMC)",
    "ch2.ad_0.2.oscillation_opposite": "the gains are nearly, not exactly, the mode shapes at 0.2",
    "ch2.ad_0.2.rigid": "Eq. 2-24 does not act on the rotation",
    "ch2.smc_rigid_0.8.gminus": "the dissertation's remedy g_PF = -1 rests on the elastic-only model",
    "ch2.smc_0.2.sampled_1khz": "the dissertation's runs are continuous, noiseless and unlimited",
}
NOT_COMPARABLE = ["ch2.pf3.regions", "ch2.pf3.low_frequency"]


def test_every_claim_row_is_a_test(chapter: chapter2.Chapter2) -> None:
    ids = [c.id for c in chapter.claims]
    assert len(ids) == len(set(ids))
    assert sorted(ids) == sorted(REPRODUCED + list(NOT_REPRODUCED) + NOT_COMPARABLE)


@pytest.mark.parametrize("claim_id", REPRODUCED)
def test_claim_reproduces(chapter: chapter2.Chapter2, claim_id: str) -> None:
    assert chapter.claim(claim_id).status == "reproduced", chapter.claim(claim_id)


@pytest.mark.parametrize(
    "claim_id",
    [pytest.param(i, marks=pytest.mark.xfail(strict=True, reason=_reason(i))) for i in NOT_REPRODUCED],
)
def test_claim_not_reproduced(chapter: chapter2.Chapter2, claim_id: str) -> None:
    assert chapter.claim(claim_id).status == "reproduced", chapter.claim(claim_id)


def test_not_reproduced_claims_carry_the_tests_reasons(chapter: chapter2.Chapter2) -> None:
    for claim_id, phrase in NOT_REPRODUCED.items():
        c = chapter.claim(claim_id)
        assert c.status == "not reproduced" and phrase in c.reason, c


def test_the_n3_regions_are_reported_not_compared(chapter: chapter2.Chapter2) -> None:
    for claim_id in NOT_COMPARABLE:
        c = chapter.claim(claim_id)
        assert c.status == "not comparable" and c.dissertation is None and c.project
    regions = chapter.regions["pf3"]
    assert regions[0].start == 0.0 and regions[-1].end == 1.0
    assert all(a.end == b.start for a, b in itertools.pairwise(regions))
    assert regions[0].g == +1 and regions[0].end < chapter.regions["pf2"][0].end  # n = 3 shrinks the +1 range


def test_the_active_damping_loop_does_not_depend_on_the_sensor(chapter: chapter2.Chapter2) -> None:
    q = [chapter.runs[f"ad_{x}"].run.q for x in (0.2, 0.6, 0.8)]
    # the same loop to the solver's tolerance (rtol 1e-6 on q(0) = 0.01 m); w(x*) differs
    assert np.allclose(q[0], q[1], rtol=0, atol=1e-7) and np.allclose(q[0], q[2], rtol=0, atol=1e-7)
    assert not np.allclose(chapter.runs["ad_0.2"].w, chapter.runs["ad_0.8"].w, rtol=0, atol=1e-4)


def test_the_torques_impulse_turns_the_rigid_beam(chapter: chapter2.Chapter2) -> None:
    # angular momentum about the pin: (rho A L^3 / 3) theta'(t) = int_0^t T dt (the elastic modes carry none)
    run = chapter.runs["ad_rigid_0.2"].run
    inertia = PINNED_FREE_BEAM.rho_a * PINNED_FREE_BEAM.length_m**3 / 3
    assert inertia * run.q_dot[0, -1] == pytest.approx(np.trapezoid(run.u, run.t), rel=1e-3)
    assert abs(run.q_dot[0, -1]) > 10.0  # it keeps turning: Eq. 2-24 does not act on the rotation


def test_the_window_explains_the_dissertations_ends(chapter: chapter2.Chapter2) -> None:
    edges = chapter2.window_edges(chapter.models["pf2"], chapter2.PF_OMEGA_MAX, chapter.regions["pf2"])
    assert edges == pytest.approx([0.507, 0.9], abs=0.001)
    wide = chapter2.window_edges(chapter.models["pf2"], 1e5, chapter.regions["pf2"])
    assert wide == pytest.approx([chapter.regions["pf2"][0].end, chapter.regions["pf2"][2].end], abs=1e-4)


# --------------------------------------------------------------------------- hil reproduce
@pytest.fixture
def fake_chapter(monkeypatch: pytest.MonkeyPatch) -> str:
    name = "tests_fake_reproduce_chapter"
    module = types.ModuleType(name)
    module.__spec__ = importlib.machinery.ModuleSpec(name, None)

    def reproduce(out_dir: Path) -> ChapterResult:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "f.png").write_bytes(b"")
        claim = Claim("x.one", 9, "Fig. 9-1", "a <claim>", 1.5, 1.5, "reproduced", "equal")
        return ChapterResult(9, [claim], [FigureRef("Fig. 9-1", "f.png", "cap")], ["a note"], 0.1)

    module.reproduce = reproduce  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setattr(
        command, "CHAPTERS", {"chapter9": name, "chapter8": "hil.reproduce.chapter8_not_here"}
    )
    return name


def test_reproduce_writes_the_report_and_names_a_missing_chapter(
    tmp_path: Path, fake_chapter: str, capsys: pytest.CaptureFixture[str]
) -> None:
    args = argparse.Namespace(chapter="all", output=tmp_path / "out", quick=True)
    assert command.run(args) == command.EXIT_OK
    written = json.loads((tmp_path / "out" / "claims.json").read_text())
    assert written["quick"] is True and written["command"] == "hil reproduce all --quick"
    rows = written["claims"]
    assert rows == [
        {
            "id": "x.one",
            "chapter": 9,
            "figure": "Fig. 9-1",
            "claim": "a <claim>",
            "dissertation": 1.5,
            "project": 1.5,
            "status": "reproduced",
            "reason": "equal",
        }
    ]
    page = (tmp_path / "out" / "index.html").read_text()
    assert "a &lt;claim&gt;" in page and "chapter9/f.png" in page
    assert "chapter8: not in the project yet" in page
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "chapter8: not in the project yet" in err and "Traceback" not in err


def _reproduce(output: Path, quick: bool = False) -> int:
    return command.run(argparse.Namespace(chapter="all", output=output, quick=quick))


def _one_line_error(capsys: pytest.CaptureFixture[str], *phrases: str) -> None:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for phrase in phrases:
        assert phrase in err, err


def test_reproduce_refuses_a_file_as_dir_before_computing(
    tmp_path: Path, fake_chapter: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "afile").write_text("")
    assert _reproduce(tmp_path / "afile") == command.EXIT_BAD_INPUT
    _one_line_error(capsys, "afile: not a directory")


def test_reproduce_refuses_a_file_in_the_way_of_a_chapter(
    tmp_path: Path, fake_chapter: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "chapter9").write_text("")
    assert _reproduce(tmp_path) == command.EXIT_BAD_INPUT
    _one_line_error(capsys, "chapter9: not a directory")
    assert not (tmp_path / "claims.json").exists() and not (tmp_path / "index.html").exists()


@pytest.mark.parametrize("name", ["claims.json", "index.html"])
def test_reproduce_refuses_a_folder_named_like_the_report_before_computing(
    tmp_path: Path, fake_chapter: str, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    (tmp_path / name).mkdir()
    assert _reproduce(tmp_path) == command.EXIT_BAD_INPUT
    _one_line_error(capsys, f"{name}: is a directory")
    assert not (tmp_path / "chapter9").exists()  # nothing was computed


def test_reproduce_names_an_unwritable_folder(
    tmp_path: Path, fake_chapter: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # as root chmod does not stop a write, so the probe is made to fail the way a read-only folder does
    def refuse(folder: Path) -> None:
        raise PermissionError(13, "Permission denied", str(folder))

    monkeypatch.setattr(command, "_probe", refuse)
    assert _reproduce(tmp_path / "ro") == command.EXIT_BAD_INPUT
    _one_line_error(capsys, "ro: cannot write into it (Permission denied)")


def test_reproduce_turns_a_write_error_and_ctrl_c_into_one_line(
    tmp_path: Path, fake_chapter: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    module = sys.modules[fake_chapter]

    def full(out_dir: Path) -> ChapterResult:
        raise OSError(28, "No space left on device", str(out_dir / "f.png"))

    monkeypatch.setattr(module, "reproduce", full)
    assert _reproduce(tmp_path / "a") == command.EXIT_BAD_INPUT
    _one_line_error(capsys, "f.png: No space left on device")

    def interrupted(out_dir: Path) -> ChapterResult:
        raise KeyboardInterrupt

    monkeypatch.setattr(module, "reproduce", interrupted)
    assert _reproduce(tmp_path / "b") == command.EXIT_INTERRUPTED == 130
    _one_line_error(capsys, "interrupted")


def test_reproduce_refuses_an_empty_dir_and_documents_its_exit_codes(capsys: pytest.CaptureFixture[str]) -> None:
    from hil.cli import _parser

    argv = ["reproduce", "chapter2", "-o", ""]
    with pytest.raises(SystemExit) as stop:
        _parser(argv).parse_args(argv)
    assert stop.value.code == 2
    _one_line_error(capsys, "empty DIR")
    with pytest.raises(SystemExit):
        _parser(["reproduce", "--help"]).parse_args(["reproduce", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "exit codes: 0 written; 2" in out and "130 interrupted" in out
    assert "Chapter 3's ch3.exp.* values change" in out


def test_the_cli_declares_reproduce() -> None:
    from hil.cli import _parser

    args = _parser(["reproduce", "chapter2", "-o", "x"]).parse_args(["reproduce", "chapter2", "-o", "x"])
    assert (args.command, args.chapter, args.output) == ("reproduce", "chapter2", Path("x"))
    assert set(command.CHAPTERS) >= {"chapter2", "chapter3", "chapter4"}


# --------------------------------------------------------------------------- the sampled-data runs
def test_the_zero_order_hold_is_the_continuous_run_with_the_torque_held() -> None:
    model = pinned_free_model(2, source="appendix")
    a_d, b_d = model.zero_order_hold(1e-3)
    x = np.array([0.01, 0.0, 0.0, 0.0])
    for _ in range(50):
        x = a_d @ x + b_d * 0.3  # 0.3 N m held for 50 ms
    run = simulate(model, lambda _q, _qd: 0.3, np.array([0.01, 0.0]), 0.05, 1e-3, rtol=1e-10)
    assert x == pytest.approx(np.concatenate([run.q[:, -1], run.q_dot[:, -1]]), rel=1e-6, abs=1e-10)
    with pytest.raises(ValueError):
        model.zero_order_hold(0.0)


def test_the_rigs_sensor_is_quantised_clipped_and_noisy() -> None:
    rig = chapter2.Rig(1000.0)
    assert rig.lsb_m == pytest.approx(50e-3 / 65536)
    reading = rig.read(1.234567e-3, 0.0)
    assert reading / rig.lsb_m == pytest.approx(round(reading / rig.lsb_m), abs=1e-9)
    assert abs(reading - 1.234567e-3) <= rig.lsb_m / 2
    assert rig.read(1.0, 0.0) == pytest.approx(25e-3, abs=rig.lsb_m)  # clipped to the range
    assert rig.read(0.0, 2.0) == pytest.approx(2 * rig.noise_m, abs=rig.lsb_m)
    assert chapter2.Rig(1000.0, ideal=True).read(1.234567e-3, 2.0) == 1.234567e-3
    assert rig.limit(-50.0) == -rig.torque_limit_nm and chapter2.Rig(1e3, ideal=True).limit(-50.0) == -50.0


def test_a_sampled_run_is_seeded_and_keeps_the_torque_limit() -> None:
    model = pinned_free_model(2, source="appendix")
    rig = chapter2.Rig(1000.0)
    a = chapter2.sampled_run(model, 0.2, "smc", rig, run_s=0.2)
    b = chapter2.sampled_run(model, 0.2, "smc", rig, run_s=0.2)
    other = chapter2.sampled_run(model, 0.2, "ad", chapter2.Rig(1000.0, seed=2), run_s=0.2)
    assert np.array_equal(a.u, b.u) and np.array_equal(a.w, b.w) and len(a.t) == 200
    assert np.max(np.abs(a.u)) == pytest.approx(rig.torque_limit_nm) and np.max(np.abs(other.u)) <= 2.0
    ideal = chapter2.sampled_run(model, 0.2, "smc", chapter2.Rig(1000.0, ideal=True), run_s=0.2)
    assert np.max(np.abs(ideal.u)) > 100.0  # the unlimited SMC asks for ~1e3 N m
    with pytest.raises(ValueError):
        chapter2.sampled_run(model, 0.2, "pid", rig)


def test_the_sampled_active_damping_needs_its_torque_limit(chapter: chapter2.Chapter2) -> None:
    # Eq. 2-25's -22447 1/s pole is beyond a 10 kHz loop: with exact q' and no limit it diverges
    model = chapter.models["pf2"]
    ideal = chapter2.sampled_run(model, 0.2, "ad", chapter2.Rig(10000.0, ideal=True), run_s=0.1)
    assert ideal.diverged
    assert not chapter.sampled["ad_0.2_10000"].diverged


# --------------------------------------------------------------------------- the docs
def _docs_claims_table() -> list[list[str]]:
    text = (Path(__file__).resolve().parents[1] / "docs" / "chapter2.md").read_text(encoding="utf-8")
    lines = text.split("\n")
    start = lines.index("| id | figure | dissertation | project | status |") + 2
    rows = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split(" | ")])
    return rows


def test_the_docs_claims_table_is_the_computed_one(chapter: chapter2.Chapter2) -> None:
    # Chapter 2's claims do not depend on the maps' resolution, so the QUICK build is the command's
    computed = [
        [f"`{c.id}`", c.figure, command._cell(c.dissertation), command._cell(c.project), c.status]
        for c in chapter.claims
    ]
    documented = _docs_claims_table()
    assert [r[0] for r in documented] == [r[0] for r in computed]
    for doc_row, row in zip(documented, computed):
        assert [doc_row[0], *doc_row[2:]] == [row[0], *row[2:]]


def test_residues_print_below_their_floor() -> None:
    assert chapter2._residue(-7.81e-11) == "< 1e-10" and chapter2._residue(2.64e-12) == "< 1e-10"
    assert chapter2._residue(-3.456e-7) == -3.46e-7


# --------------------------------------------------------------------------- the parameters are checked
@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: BeamSection(length_m=-1.0, area_m2=1e-5, inertia_m4=1e-11), "BeamSection.length_m"),
        (lambda: BeamSection(length_m=1.0, area_m2=0.0, inertia_m4=1e-11), "BeamSection.area_m2"),
        (lambda: BeamSection(length_m=1.0, area_m2=1e-5, inertia_m4=float("nan")), "BeamSection.inertia_m4"),
        (lambda: BeamSection(1.0, 1e-5, 1e-11, damping_n_s_m=-5.0), "BeamSection.damping_n_s_m"),
        (lambda: PiezoPatches(x1_m=-0.1), "PiezoPatches.x1_m"),
        (lambda: PiezoPatches(length_m=0.0), "PiezoPatches.length_m"),
        (lambda: PiezoPatches(thickness_m=-1e-3), "PiezoPatches.thickness_m"),
        (lambda: PiezoPatches(d31_m_per_v=0.0), "PiezoPatches.d31_m_per_v"),
        (lambda: clamped_free_model(2, patches=PiezoPatches(x1_m=2.0)), "PiezoPatches.x1_m"),
        (lambda: SlidingModeGains(phi=0.0), "SlidingModeGains.phi"),
        (lambda: SlidingModeGains(phi=-1.0), "SlidingModeGains.phi"),
        (lambda: SlidingModeGains(b2_min=0.0), "SlidingModeGains.b2_min"),
        (lambda: SlidingModeGains(b2_min=500.0, b2_max=10.0), "SlidingModeGains.b2_min"),
        (lambda: SlidingModeGains(lam=-5.0), "SlidingModeGains.lam"),
        (lambda: SlidingModeGains(eta=-1.0), "SlidingModeGains.eta"),
        (lambda: SlidingModeGains(f2_bound=float("inf")), "SlidingModeGains.f2_bound"),
        (lambda: ActiveDampingGains(k_bar=()), "ActiveDampingGains.k_bar"),
        (lambda: active_damping_sensor_gains(ActiveDampingGains((-96.0,)), (0.5, 1.0, 2.0)), "mode_shapes_at_sensor"),
        (lambda: active_damping_torque((1.0,), (1.0, 2.0)), "modal_velocities_at_sensor"),
    ],
)
def test_bad_parameters_raise_a_value_error_naming_the_field(make, field: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        make()


def test_good_edge_parameters_are_accepted() -> None:
    assert BeamSection(1.0, 1e-5, 1e-11, damping_n_s_m=0.0).damping_n_s_m == 0.0  # the undamped maps
    assert SlidingModeGains(b2_min=10.0, b2_max=10.0).beta == 1.0
    assert clamped_free_model(2, patches=PiezoPatches(x1_m=0.95)).n == 2  # the patches end at the tip
