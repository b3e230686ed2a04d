"""Chapter 3 reproduced: the observers on the flexible spherical arm, its rigid-body SMC, the claims.

Mastory, C. G., *Non-Linear Robust Observers for Systems with Non-Collocated Sensors and Actuators*
(PhD dissertation, Wayne State University, 2014), Chapter 3.  ``reproduce(out_dir)`` runs the chapter
on the project's models and observers, writes the figures it can reproduce into ``out_dir``
(``fig_3_NN.png``, same quantities and axes as the dissertation's) and returns the claims
(``hil.reproduce.claims``), each with the dissertation's number, the project's and a status that
follows from them by the rule written in the claim's ``reason``.

The runs (seed 1; ``quick`` shortens them for the tests):

* ``free`` (Sec. 3.5, Figs. 3-3..3-12): ``hil.sim.flexible_link``, controller off, link fully
  protruded, released from Eq. 3-34; two gauges per plane (the project's default) and, on the same
  motion, the dissertation's single gauge per plane (``measurement = "tip_load"``).
* ``impulse`` (Sec. 3.7, Figs. 3-25..3-36): the link at its static deflection (Eq. 3-37) hit by a
  vertical impulsive force at the tip (``LinkParams.impulse_*``: chosen, the dissertation gives
  none), gauges through the 40 Hz 4th-order Butterworth filter of Sec. 3.6.  As in the
  dissertation the estimates are compared with q_m, and the rate estimates are integrated and
  compared with q_m (Figs. 3-29, 3-30, 3-35, 3-36).
* ``sim maneuver`` (Sec. 3.5, Figs. 3-13..3-23): ``hil.sim.arm``, the nonlinear arm driven by the
  SMC of ``supervisor.arm_control`` with Table 3-4, from Eq. 3-36, along Fig. 3-13's maneuver.
* ``exp maneuver`` (Sec. 3.7, Figs. 3-37..3-50): the same with Table 3-5, from Eq. 3-38, the
  gauges filtered at 40 Hz.
* the reduced model's ``maneuver`` (the joints follow the trajectory exactly), against the
  nonlinear arm of the sim maneuver (a model check, not a claim).
* ``free`` and ``impulse`` again on the spillover truth (``SPILLOVER``: a third clamped-free mode per plane,
  5 microstrain gauge offsets, a 16-bit ADC over +-2000 microstrain), read through the two-mode Eq. 3-15
  and observed by the same two-mode observers: the project's rows ``*.spillover`` (the same claims and
  rules, the two-mode truth's number in each reason) and ``spillover_notes`` (each part alone).

The rate figures draw the simulated truth over the estimate and add a panel with the error.

The observers are ``hil.bench.observers``' (``link_estimators`` with Tables 3-2 / 3-3, replayed
and scored by ``replay_link`` / ``score_link``).  ``sensitivity`` runs the choices the
dissertation leaves out (the hub inertia, the control rate, the impulse, the filter, the gauge
noise) and says how the numbers move with them.
"""

from __future__ import annotations

import math
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from scipy.integrate import cumulative_trapezoid
from scipy.signal import butter, sosfiltfilt

from hil.bench.observers import (
    LINK_SCORE_FROM_S,
    Trace,
    link_estimators,
    load_link_preset,
    replay_link,
    score_link,
)
from hil.reproduce.claims import ChapterResult, Claim, FigureRef, Status, within
from hil.sim import arm
from hil.sim import flexible_link as fl
from supervisor.arm_control import TABLE_3_4, TABLE_3_5

CHAPTER = 3
SEED = 1
IMPULSE_CHOICE = "impulse 0.05 N s over 2 ms and the 40 Hz filter of Sec. 3.6: chosen, docs/chapter3.md"
ARM_CHOICE = "control loop 10 kHz and hub inertia 0.5 kg m^2: chosen, docs/chapter3.md"
OBSERVERS = ("sto", "smo")
EXP_FILTER_HZ = 40.0  # Sec. 3.6
# The rules (stated in each claim's reason):
TRACK_REL = 0.1  # an estimate "accurately estimates" q_m: RMS error <= 10 % of q_m's RMS about its mean
RATE_REL = 0.2  # a rate estimate is accurate: RMS error <= 20 % of the true rate's RMS
INTEGRAL_REL = 0.1  # q_m "reconstructed" from the integrated rate: RMS error <= 10 % of q_m's RMS about its mean
CONVERGED_S = 0.1  # "quickly converge": convergence_s (hil.bench.observers) <= 0.1 s
ALIKE_FACTOR = 1.5  # "alike": the larger of two numbers <= 1.5 x the smaller
TRACKING_FRACTION = 0.01  # "good tracking": peak joint error <= 1 % of the joint's range over the maneuver
SECOND_MODE_FRACTION = 0.05  # "not excited": RMS of q_2's motion about its sag <= 5 % of q_1's
SAG_RATIO = 2.0  # "significant increase in the sagging": tip sag at B >= 2 x at A
# The spillover truth (the project's rows ``*.spillover``, docs/chapter3.md): the link with a third mode per plane
# (``LinkParams.truth_modes``), a constant offset on each gauge and a 16-bit ADC over +-2000 microstrain, read
# through Eq. 3-15 and the observers built on the two-mode model, as they would be on the real rod.
GAUGE_BIAS = (5e-6, -5e-6, 5e-6, -5e-6)  # strain: 5 microstrain, gauges a, b out of plane, a, b in plane
ADC_BITS = 16
ADC_FULL_SCALE = 2e-3  # +- strain: LSB 6.1e-8, an eighth of the gauge noise's RMS
SPILLOVER = {"truth_modes": 3, "gauge_bias_strain": GAUGE_BIAS, "adc_bits": ADC_BITS,
             "adc_full_scale_strain": ADC_FULL_SCALE}
SPILLOVER_CHOICE = ("truth with a third mode per plane, 5 microstrain gauge offsets, 16-bit ADC over +-2000 "
                    "microstrain; Eq. 3-15 and the observers on two modes")


# ------------------------------------------------------------------------------ runs
@dataclass
class ObserverRun:
    """One observer on one run: its trace, the warm-started copy (for the convergence), the scores."""

    trace: Trace
    score: dict[str, float | None]


@dataclass
class Runs:
    quick: bool
    free: fl.LinkRun
    free_tip_load: fl.LinkRun  # the same motion through one gauge per plane (Eq. 3-15 as the dissertation)
    impulse: fl.LinkRun
    sim: arm.ArmRun  # Table 3-4, Eq. 3-36
    exp: arm.ArmRun  # Table 3-5, Eq. 3-38, 40 Hz filter
    reduced: fl.LinkRun  # the reduced model's maneuver (joints exact), Eq. 3-36
    smooth: arm.ArmRun  # the nonlinear arm with Table 3-5 from Eq. 3-36 (no chattering): the model check
    obs: dict[str, dict[str, ObserverRun]] = field(default_factory=dict)  # run name -> observer -> result
    elapsed_s: dict[str, float] = field(default_factory=dict)
    spillover: dict[str, fl.LinkRun] = field(default_factory=dict)  # "free", "impulse" on the spillover truth


def durations(quick: bool) -> dict[str, float | None]:
    """Seconds simulated per run (None: the whole maneuver, 15 s).  ``quick`` (the tests) shortens the exp
    maneuver (to its first 3 s: the estimates follow q_m, and the convergence from Eq. 3-38 is over in the
    first 0.1 s; the statuses come out as the full run's, the numbers a little different: docs/chapter3.md)
    and the model check's runs; the rest run in full, their claims depend on the length."""
    return {"free": 3.0, "impulse": 3.0, "sim": None, "exp": 3.0 if quick else None,
            "check": 3.0 if quick else None}


def observe(run: fl.LinkRun, warm: bool) -> dict[str, ObserverRun]:
    """Both observers of Tables 3-2 / 3-3 on a run, scored against the truth (``score_link``)."""
    factories = link_estimators(load_link_preset())
    out = {}
    for name in OBSERVERS:
        tr = replay_link(run, factories[name])
        w = replay_link(run, factories[name], warm=True) if warm else None
        out[name] = ObserverRun(tr, score_link(run, tr, w))
    return out


def run_all(quick: bool = False) -> Runs:
    d = durations(quick)
    p = fl.LinkParams()
    pexp = replace(p, strain_filter_hz=EXP_FILTER_HZ)
    clock: dict[str, float] = {}

    def timed(name: str, f: Callable[[], object]) -> object:
        t0 = time.perf_counter()
        r = f()
        clock[name] = time.perf_counter() - t0
        return r

    free = timed("free", lambda: fl.simulate(p, "free", SEED, d["free"]))
    assert isinstance(free, fl.LinkRun)
    tip = replace(free, q_measured=fl.measure(replace(p, measurement="tip_load"), free.q, free.length,
                                              np.random.default_rng(SEED)))
    runs = Runs(
        quick, free, tip,
        timed("impulse", lambda: fl.simulate(pexp, "impulse", SEED, d["impulse"])),  # type: ignore[arg-type]
        timed("sim maneuver", lambda: arm.simulate(arm.ArmParams(smc=TABLE_3_4, start="eq_3_36"), SEED,
                                                   d["sim"])),  # type: ignore[arg-type]
        timed("exp maneuver", lambda: arm.simulate(arm.ArmParams(link=pexp, smc=TABLE_3_5, start="eq_3_38"), SEED,
                                                   d["exp"])),  # type: ignore[arg-type]
        timed("reduced maneuver", lambda: fl.simulate(p, "maneuver", SEED, d["check"])),  # type: ignore[arg-type]
        timed("smooth maneuver", lambda: arm.simulate(arm.ArmParams(smc=TABLE_3_5, start="eq_3_36"), SEED,
                                                      d["check"])),  # type: ignore[arg-type]
    )
    for name, pl in (("free", p), ("impulse", pexp)):
        run = timed(f"{name} spillover", lambda pl=pl, name=name: fl.simulate(  # type: ignore[misc]
            replace(pl, **SPILLOVER), name, SEED, d[name]))
        assert isinstance(run, fl.LinkRun)
        runs.spillover[name] = run
    t0 = time.perf_counter()
    runs.obs["free.spillover"] = observe(runs.spillover["free"], warm=False)
    runs.obs["impulse.spillover"] = observe(runs.spillover["impulse"], warm=False)
    runs.obs["free"] = observe(runs.free, warm=True)
    runs.obs["free_tip_load"] = observe(runs.free_tip_load, warm=False)
    runs.obs["impulse"] = observe(runs.impulse, warm=False)
    runs.obs["sim"] = observe(runs.sim.link, warm=False)
    runs.obs["exp"] = observe(runs.exp.link, warm=True)
    clock["observers"] = time.perf_counter() - t0
    runs.elapsed_s = clock
    return runs


# --------------------------------------------------------------------------- metrics
def _rms(a: np.ndarray) -> float:
    return float(np.sqrt(np.mean(a * a)))


def scored(run: fl.LinkRun) -> np.ndarray:
    return run.t >= LINK_SCORE_FROM_S


def rel_error(est: np.ndarray, ref: np.ndarray, sel: np.ndarray, about_mean: bool = True) -> float:
    """RMS(est - ref) / RMS(ref - mean(ref)) (or / RMS(ref)) over ``sel``."""
    r = ref[sel]
    scale = _rms(r - r.mean()) if about_mean else _rms(r)
    return _rms(est[sel] - r) / scale


def integrated_rate(run: fl.LinkRun, trace: Trace, i: int, t0: float = LINK_SCORE_FROM_S) -> np.ndarray:
    """q_im(t0) + int_t0^t q_ie' dt (Figs. 3-29, 3-30): NaN before t0."""
    sel = run.t >= t0
    out = np.full(len(run.t), np.nan)
    k0 = int(np.argmax(sel))
    out[sel] = run.q_measured[k0, i] + cumulative_trapezoid(trace.rates[sel, i], run.t[sel], initial=0.0)
    return out


def integral_error(run: fl.LinkRun, trace: Trace, i: int) -> float:
    sel = scored(run)
    return rel_error(integrated_rate(run, trace, i), run.q_measured[:, i], sel)


def rate_error(run: fl.LinkRun, trace: Trace, i: int) -> float:
    return rel_error(trace.rates[:, i], run.q_dot[:, i], scored(run), about_mean=False)


def tracking_error(run: fl.LinkRun, trace: Trace, i: int) -> float:
    """Against q_m, as the dissertation's figures compare q_ie with q_im."""
    return rel_error(trace.positions[:, i], run.q_measured[:, i], scored(run))


def ratio(a: float, b: float) -> float:
    """The larger over the smaller."""
    return max(a, b) / min(a, b)


def sag_about_static(run: fl.LinkRun, mode: int) -> np.ndarray:
    """q_mode minus the static sag of the current length (the vibration)."""
    p = fl.LinkParams()
    lengths = np.round(run.length, 4)
    cache = {lv: fl.static_deflection(p, float(lv))[mode] for lv in np.unique(lengths)}
    return run.q[:, mode] - np.array([cache[lv] for lv in lengths])


def high_frequency_share(run: fl.LinkRun, i: int, above_hz: float = 200.0) -> float:
    """RMS of the true q_i' above ``above_hz`` (what a 5 kHz chattering SMC adds) over the RMS of q_i'."""
    sos = butter(4, above_hz, fs=1.0 / float(run.t[1] - run.t[0]), output="sos")
    v = run.q_dot[:, i]
    return _rms(v - sosfiltfilt(sos, v)) / _rms(v)


def eigen_coordinates(run: fl.LinkRun, plane: int = 0) -> np.ndarray:
    """The motion about the static sag in the link's true modes (the eigenvectors of M^-1 K at the run's
    first length): the assumed modes q_1, q_2 are coupled through the payload, these are not."""
    p = fl.LinkParams()
    m, k = fl.modal_matrices(p, float(run.length[0]))
    _, vecs = np.linalg.eig(np.linalg.solve(m, k))
    order = np.argsort(np.abs(np.linalg.eigvals(np.linalg.solve(m, k))))
    q = run.q[:, 2 * plane : 2 * plane + 2] - (fl.static_deflection(p, float(run.length[0])) if plane == 0 else 0.0)
    return np.linalg.solve(vecs[:, order], q.T).T


def dwell_mean(run: fl.LinkRun, t0: float, t1: float, i: int) -> float:
    sel = (run.t >= t0) & (run.t < t1)
    return float(np.mean(run.q[sel, i]))


# ---------------------------------------------------------------------------- claims
def _sig(x: float, digits: int = 4) -> float:
    """x to ``digits`` significant digits (the table's numbers)."""
    return float(f"{x:.{digits}g}")


def _ok(cond: bool) -> Status:
    return "reproduced" if cond else "not reproduced"


def claims(runs: Runs) -> list[Claim]:
    p = fl.LinkParams()
    out: list[Claim] = []

    def add(cid: str, fig: str, text: str, diss: object, proj: object, status: Status, reason: str) -> None:
        out.append(Claim(cid, CHAPTER, fig, text, diss, proj, status, reason))  # type: ignore[arg-type]

    # -- the model (Sec. 3.5, Eq. 3-37)
    for length, pos, (f1, f2) in ((0.9, "extended", (2.38, 25.96)), (0.61, "retracted", (4.40, 55.78))):
        got = fl.natural_frequencies_hz(p, length)
        for k, want in enumerate((f1, f2)):
            add(f"ch3.model.f{k + 1}_{pos}", "Sec. 3.5",
                f"natural frequency {k + 1} of the link at l = {length} m ({pos}), Hz", want, _sig(got[k]),
                within(got[k], want, rel=0.01), "reproduced when within 1 % (Table 3-1, clamped-free modes, payload)")
    sq = fl.static_deflection(p, p.max_protrusion_m)
    add("ch3.model.static_q1", "Eq. 3-37", "static deflection q_1 of the fully protruded link", -0.0238,
        round(float(sq[0]), 5), within(float(sq[0]), -0.0238, rel=0.02), "reproduced when within 2 %")
    add("ch3.model.static_q2", "Eq. 3-37", "static deflection q_2 of the fully protruded link", 0.00046,
        round(float(sq[1]), 6), within(float(sq[1]), 0.00046, rel=0.1),
        "reproduced when within 10 %; the same assumed-modes model that gives q_1 and both frequency pairs "
        "gives q_2 = 0.000355 (gravity on the link and the payload); the text does not say what else its q_2 holds")

    # -- Eq. 3-15 (Figs. 3-3, 3-4): q_m against q on the free run
    sel = scored(runs.free)
    for i in range(2):
        two = rel_error(runs.free.q_measured[:, i], runs.free.q[:, i], sel)
        add(f"ch3.eq315.two_gauges_q{i + 1}", f"Fig. 3-{3 + i}",
            f"Eq. 3-15 gives q_{i + 1}m close to q_{i + 1} (two gauges per plane, the project's default)",
            "accurate (no number)", _sig(two), _ok(two <= TRACK_REL),
            f"RMS(q_m - q) / RMS(q - mean) over the free run; reproduced when <= {TRACK_REL}")
        one = rel_error(runs.free_tip_load.q_measured[:, i], runs.free.q[:, i], sel)
        add(f"ch3.eq315.single_gauge_q{i + 1}", f"Fig. 3-{3 + i}, Sec. 3.2",
            f"Eq. 3-15 from one gauge per plane (the equivalent tip load) gives q_{i + 1}m close to q_{i + 1}",
            "accurate (no number)", _sig(one), _ok(one <= TRACK_REL),
            f"the same rule (<= {TRACK_REL}); one strain per plane fixes the ratio q_2m / q_1m by l, so "
            "q_2m is the static shape's share of the tip load, not the second mode")
    tl = runs.obs["free_tip_load"]
    for name in OBSERVERS:
        e = rate_error(runs.free, tl[name].trace, 1)
        add(f"ch3.eq315.single_gauge_{name}_q2_rate", "Figs. 3-8, 3-12",
            f"the {name.upper()} fed by the single-gauge q_m estimates q_2' (free vibration)", "accurate (no number)",
            _sig(e), _ok(e <= RATE_REL),
            f"RMS(q_2e' - q_2') / RMS(q_2') from {LINK_SCORE_FROM_S} s; reproduced when <= {RATE_REL}")

    # -- the free run (Figs. 3-5..3-12)
    fo = runs.obs["free"]
    for name in OBSERVERS:
        conv = fo[name].score["convergence_s"]
        add(f"ch3.free.{name}_convergence", "Figs. 3-5..3-12",
            f"the {name.upper()} converges quickly from zero (Eq. 3-35) with fhat = 0", "quickly (no number)",
            None if conv is None else round(conv * 1000.0, 1), _ok(conv is not None and conv <= CONVERGED_S),
            f"ms until its q_1' stays within 5 % of a warm-started copy (hil.bench.observers); reproduced when "
            f"<= {CONVERGED_S * 1000:.0f} ms")
        for i in range(2):
            e = rate_error(runs.free, fo[name].trace, i)
            add(f"ch3.free.{name}_q{i + 1}_rate", f"Fig. 3-{7 + i + (4 if name == 'smo' else 0)}",
                f"the {name.upper()} estimates q_{i + 1}' accurately (free vibration, Eq. 3-34)",
                "accurate (no number)", _sig(e), _ok(e <= RATE_REL),
                f"RMS(q_e' - q') / RMS(q') from {LINK_SCORE_FROM_S} s; reproduced when <= {RATE_REL}; the gauge noise "
                "(5e-7 strain, chosen) is what the observers' bandwidth lets through (docs/chapter3.md)")
    r_sto, r_smo = fo["sto"].score["q1_rate_rmse"], fo["smo"].score["q1_rate_rmse"]
    c_sto, c_smo = fo["sto"].score["convergence_s"], fo["smo"].score["convergence_s"]
    assert r_sto is not None and r_smo is not None
    add("ch3.alike.free_accuracy", "Sec. 3.8", "the STO and the SMO estimate alike on the link (q_1' RMSE, free run)",
        1.0, _sig(ratio(r_sto, r_smo)), _ok(ratio(r_sto, r_smo) <= ALIKE_FACTOR),
        f"larger / smaller q_1' RMSE (STO {r_sto:.3f}, SMO {r_smo:.3f} 1/s); alike when <= {ALIKE_FACTOR}; with "
        "noise-free gauges both are below 0.01 of q_1' (docs/chapter3.md): they differ in the gauge noise they pass")
    conv_ratio = None if c_sto is None or c_smo is None else ratio(c_sto, c_smo)
    add("ch3.alike.free_convergence", "Sec. 3.8", "the STO and the SMO converge alike on the link (free run)",
        1.0, None if conv_ratio is None else round(conv_ratio, 2), _ok(conv_ratio is not None and conv_ratio <= ALIKE_FACTOR),
        f"larger / smaller convergence time (STO {1000 * (c_sto or math.nan):.1f}, SMO {1000 * (c_smo or math.nan):.1f} ms); "
        f"alike when <= {ALIKE_FACTOR} (the convergence rule of hil.bench.observers)")

    # -- the impulse tests (Figs. 3-25..3-36), against q_m as in the experiment
    io = runs.obs["impulse"]
    for name, first in (("sto", 25), ("smo", 31)):
        for i in range(2):
            e = tracking_error(runs.impulse, io[name].trace, i)
            add(f"ch3.impulse.{name}_q{i + 1}", f"Fig. 3-{first + i}",
                f"the {name.upper()}'s q_{i + 1}e accurately estimates q_{i + 1}m after an impulsive force (Eq. 3-37)",
                "accurate (no number)", _sig(e), _ok(e <= TRACK_REL),
                f"RMS(q_e - q_m) / RMS(q_m - mean) from {LINK_SCORE_FROM_S} s; reproduced when <= {TRACK_REL} "
                f"({IMPULSE_CHOICE})")
            e = integral_error(runs.impulse, io[name].trace, i)
            add(f"ch3.impulse.{name}_q{i + 1}_integrated", f"Fig. 3-{first + 4 + i}",
                f"q_{i + 1}m is reconstructed by integrating the {name.upper()}'s q_{i + 1}e'", "reconstructed (no number)",
                _sig(e), _ok(e <= INTEGRAL_REL),
                f"q_m({LINK_SCORE_FROM_S} s) + int q_e' dt against q_m: RMS error / RMS(q_m - mean); reproduced when "
                f"<= {INTEGRAL_REL} ({IMPULSE_CHOICE})")

    # -- the maneuvers: tracking (Figs. 3-14, 3-15, 3-37, 3-38)
    for key, run, figs, table in (("sim", runs.sim, (14, 15), "Table 3-4, Eq. 3-36"),
                                  ("exp", runs.exp, (37, 38), "Table 3-5, Eq. 3-38")):
        th_range = 2.0 * math.atan2(p.line_y_m, p.line_x_m)
        r_range = (p.max_protrusion_m - (p.line_x_m - p.second_link_m)) / 2.0
        e_th = float(np.max(np.abs(run.link.theta - run.theta_d)))
        e_r = float(np.max(np.abs(run.r - run.r_d)))
        add(f"ch3.{key}.tracking_theta", f"Fig. 3-{figs[0]}", f"the SMC tracks theta_1d ({table}), peak error in deg",
            "tracks (no number)", _sig(math.degrees(e_th)), _ok(e_th <= TRACKING_FRACTION * th_range),
            f"reproduced when <= {TRACKING_FRACTION:.0%} of theta_1's range ({math.degrees(th_range):.1f} deg; "
            f"{ARM_CHOICE})")
        add(f"ch3.{key}.tracking_r", f"Fig. 3-{figs[1]}", f"the SMC tracks r_d ({table}), peak error in mm",
            "tracks (no number)", _sig(1000.0 * e_r), _ok(e_r <= TRACKING_FRACTION * r_range),
            f"reproduced when <= {TRACKING_FRACTION:.0%} of r's range ({1000 * r_range:.0f} mm; {ARM_CHOICE})")

    # -- the maneuvers: the observers (Figs. 3-16..3-23 against the truth; 3-39..3-50 against q_m)
    so = runs.obs["sim"]
    for name, first in (("sto", 16), ("smo", 20)):
        for i, fig in ((0, first + 2), (2, first + 3)):
            e = rate_error(runs.sim.link, so[name].trace, i)
            rms_rate = _rms(runs.sim.link.q_dot[scored(runs.sim.link), i])
            hf = high_frequency_share(runs.sim.link, i)
            add(f"ch3.sim.{name}_q{i + 1}_rate", f"Fig. 3-{fig}",
                f"the {name.upper()} estimates q_{i + 1}' during the maneuver (Table 3-4)", "accurate (no number)",
                _sig(e), _ok(e <= RATE_REL),
                f"RMS(q_e' - q') / RMS(q') from {LINK_SCORE_FROM_S} s; reproduced when <= {RATE_REL}; the true "
                f"q_{i + 1}' has an RMS of {rms_rate:.3g} 1/s"
                + (f", {hf:.0%} of it above 200 Hz (the link's response to the 10 kHz loop's chattering, which the "
                   "gauges cannot resolve)" if hf > 0.5 else "")
                + f", against which the gauge noise the observer passes counts (gauge noise 5e-7 strain and {ARM_CHOICE})")
    eo = runs.obs["exp"]
    for name, first in (("sto", 39), ("smo", 45)):
        for i, fig in ((0, first), (2, first + 1)):
            e = tracking_error(runs.exp.link, eo[name].trace, i)
            add(f"ch3.exp.{name}_q{i + 1}", f"Fig. 3-{fig}",
                f"the {name.upper()}'s q_{i + 1}e accurately estimates q_{i + 1}m during the maneuver (Table 3-5)",
                "accurate (no number)", _sig(e), _ok(e <= TRACK_REL),
                f"RMS(q_e - q_m) / RMS(q_m - mean); reproduced when <= {TRACK_REL} ({ARM_CHOICE}; 40 Hz filter)")
        for i, fig in ((0, first + 4), (2, first + 5)):
            e = integral_error(runs.exp.link, eo[name].trace, i)
            add(f"ch3.exp.{name}_q{i + 1}_integrated", f"Fig. 3-{fig}",
                f"q_{i + 1}m is reconstructed by integrating the {name.upper()}'s q_{i + 1}e' (maneuver, Table 3-5)",
                "reconstructed (no number)", _sig(e), _ok(e <= INTEGRAL_REL),
                f"q_m({LINK_SCORE_FROM_S} s) + int q_e' dt against q_m; reproduced when <= {INTEGRAL_REL} (the "
                f"integral runs over the whole maneuver, so any bias of q_e' accumulates; {ARM_CHOICE}; 40 Hz filter)")
    er_sto, er_smo = eo["sto"].score["q1_rate_rmse"], eo["smo"].score["q1_rate_rmse"]
    assert er_sto is not None and er_smo is not None
    add("ch3.alike.exp_accuracy", "Sec. 3.7 (Figs. 3-45..3-50)",
        "the SMO estimates with the STO's accuracy during the maneuver (q_1' RMSE, Table 3-5)", 1.0,
        _sig(ratio(er_sto, er_smo)), _ok(ratio(er_sto, er_smo) <= ALIKE_FACTOR),
        f"larger / smaller q_1' RMSE against the truth (STO {er_sto:.3f}, SMO {er_smo:.3f} 1/s); alike when <= {ALIKE_FACTOR}")
    ec_sto, ec_smo = eo["sto"].score["convergence_s"], eo["smo"].score["convergence_s"]
    ec = None if ec_sto is None or ec_smo is None else ratio(ec_sto, ec_smo)
    add("ch3.alike.exp_convergence", "Sec. 3.7 (Figs. 3-45..3-50)",
        "the SMO converges at the STO's rate during the maneuver (Table 3-5, Eq. 3-38)", 1.0,
        None if ec is None else round(ec, 2), _ok(ec is not None and ec <= ALIKE_FACTOR),
        f"larger / smaller convergence time (STO {1000 * (ec_sto or math.nan):.1f}, SMO {1000 * (ec_smo or math.nan):.1f} ms); "
        f"alike when <= {ALIKE_FACTOR}")

    # -- what the maneuver does to the link (Sec. 3.5, Fig. 3-16; Sec. 3.7)
    v1, v2 = _rms(sag_about_static(runs.sim.link, 0)), _rms(sag_about_static(runs.sim.link, 1))
    add("ch3.sim.second_mode_not_excited", "Sec. 3.5",
        "the joint actuators' bandwidth does not excite the second elastic mode during the maneuver", "not excited",
        _sig(v2 / v1), _ok(v2 / v1 <= SECOND_MODE_FRACTION),
        f"RMS of q_2 about its static sag / the same of q_1 (Table 3-4 run); reproduced when <= {SECOND_MODE_FRACTION}")
    man = fl.Maneuver(p, "maneuver")
    t_b = man.legs[0][0] + man.legs[0][1]  # the dwell at B
    sag_a = dwell_mean(runs.sim.link, p.to_start_s, man.legs[0][0], 0)
    basis = "the run's mean q_1 over the dwell at B / over the dwell at A (Table 3-4)"
    if t_b + p.dwell_s <= runs.sim.link.t[-1]:
        sag = dwell_mean(runs.sim.link, t_b, t_b + p.dwell_s, 0) / sag_a
        add("ch3.sim.sag_increases_at_b", "Fig. 3-16", "the sag increases significantly from A to B", "significant",
            _sig(sag), _ok(sag >= SAG_RATIO), f"{basis}; reproduced when >= {SAG_RATIO}")
    else:
        add("ch3.sim.sag_increases_at_b", "Fig. 3-16", "the sag increases significantly from A to B", "significant",
            None, "not comparable", f"{basis}: the run ends before B")
    spillover_claims(runs, add)
    modes = runs.free.q.shape[1] // 2
    add("ch3.exp.higher_modes_near_b_c", "Sec. 3.7 (Figs. 3-41, 3-42)",
        "high-frequency components appear in q_1e', q_3e' near B and C (higher-order dynamics)", "appear", None,
        "not comparable" if modes < 3 else "reproduced",
        f"the models carry {modes} modes per plane (Eqs. 3-10, 3-11), so there are no higher-order dynamics to show")
    return out


def spillover_claims(runs: Runs, add: Callable[..., None]) -> None:
    """The project's rows ``*.spillover``: the same claims, rules and dissertation's words as the rows they copy,
    on the spillover truth (``SPILLOVER``); each reason gives the two-mode truth's number beside it."""
    fs, fr = runs.spillover["free"], runs.free
    sel = scored(fs)
    for i in range(2):
        e, e2 = rel_error(fs.q_measured[:, i], fs.q[:, i], sel), rel_error(fr.q_measured[:, i], fr.q[:, i], scored(fr))
        add(f"ch3.eq315.two_gauges_q{i + 1}.spillover", f"Fig. 3-{3 + i} (spillover truth)",
            f"Eq. 3-15 gives q_{i + 1}m close to q_{i + 1} (two gauges per plane) when the truth has a third mode, gauge "
            "offsets and an ADC", "accurate (no number)", _sig(e), _ok(e <= TRACK_REL),
            f"the rule of ch3.eq315.two_gauges_q{i + 1} (<= {TRACK_REL}); two-mode truth {e2:.3g}: there Eq. 3-15 "
            f"inverts the matrix that made the strains, here the third mode's strain leaks into q_m ({SPILLOVER_CHOICE})")
    fo, f2 = runs.obs["free.spillover"], runs.obs["free"]
    for name in OBSERVERS:
        for i in range(2):
            e, e2 = rate_error(fs, fo[name].trace, i), rate_error(fr, f2[name].trace, i)
            add(f"ch3.free.{name}_q{i + 1}_rate.spillover", f"Fig. 3-{7 + i + (4 if name == 'smo' else 0)} (spillover truth)",
                f"the {name.upper()} estimates q_{i + 1}' accurately (free vibration) when the truth has a third mode, "
                "gauge offsets and an ADC", "accurate (no number)", _sig(e), _ok(e <= RATE_REL),
                f"the rule of ch3.free.{name}_q{i + 1}_rate (<= {RATE_REL}); two-mode truth {e2:.3g} ({SPILLOVER_CHOICE})")
    im, i2 = runs.spillover["impulse"], runs.impulse
    io, io2 = runs.obs["impulse.spillover"], runs.obs["impulse"]
    for name, first in (("sto", 25), ("smo", 31)):
        for i in range(2):
            e, e2 = tracking_error(im, io[name].trace, i), tracking_error(i2, io2[name].trace, i)
            add(f"ch3.impulse.{name}_q{i + 1}.spillover", f"Fig. 3-{first + i} (spillover truth)",
                f"the {name.upper()}'s q_{i + 1}e accurately estimates q_{i + 1}m after an impulsive force, the truth "
                "with a third mode, gauge offsets and an ADC", "accurate (no number)", _sig(e), _ok(e <= TRACK_REL),
                f"the rule of ch3.impulse.{name}_q{i + 1} (<= {TRACK_REL}); two-mode truth {e2:.3g} ({SPILLOVER_CHOICE}; "
                f"{IMPULSE_CHOICE})")
            e, e2 = integral_error(im, io[name].trace, i), integral_error(i2, io2[name].trace, i)
            add(f"ch3.impulse.{name}_q{i + 1}_integrated.spillover", f"Fig. 3-{first + 4 + i} (spillover truth)",
                f"q_{i + 1}m is reconstructed by integrating the {name.upper()}'s q_{i + 1}e', the truth with a third "
                "mode, gauge offsets and an ADC", "reconstructed (no number)", _sig(e), _ok(e <= INTEGRAL_REL),
                f"the rule of ch3.impulse.{name}_q{i + 1}_integrated (<= {INTEGRAL_REL}); two-mode truth {e2:.3g} "
                f"({SPILLOVER_CHOICE}; {IMPULSE_CHOICE})")


def rate_drift(run: fl.LinkRun, trace: Trace, i: int) -> tuple[float, float]:
    """The mean of q_e' - q' over the scored samples, and the integrated rate's error against the truth's motion
    at the end of the run, (q_e(t0) + int q_e' dt) - q(t) with the integral from t0 = LINK_SCORE_FROM_S: a mean
    rate bias b makes the latter a ramp b (t - t0)."""
    sel = scored(run)
    k0 = int(np.argmax(sel))
    drift = integrated_rate(run, trace, i)[-1] - run.q_measured[k0, i] - (run.q[-1, i] - run.q[k0, i])
    return float(np.mean(trace.rates[sel, i] - run.q_dot[sel, i])), float(drift)


def spillover_notes(runs: Runs) -> list[str]:
    """What each part of the spillover truth does on the free run (the third mode, the offsets, the ADC alone;
    the same motion, 3 s, no warm start) and whether the offsets ramp in the integrated rates."""
    p = fl.LinkParams()
    parts: dict[str, dict[str, Any]] = {"third mode alone": {"truth_modes": 3}, "gauge offsets alone": {"gauge_bias_strain": GAUGE_BIAS},
             "16-bit ADC alone": {"adc_bits": ADC_BITS, "adc_full_scale_strain": ADC_FULL_SCALE}}
    notes = []
    two = runs.free
    f3 = fl.natural_frequencies_hz(p, p.max_protrusion_m, 3)
    z3 = fl.damping_ratios(p, p.max_protrusion_m, 3)
    notes.append(f"spillover truth: the link's true modes with three assumed modes per plane at l = 0.9 m: "
                 + ", ".join(f"{f:.2f} Hz (zeta {z:.4f})" for f, z in zip(f3, z3))
                 + f"; the third mode's RMS on the free run {_rms(runs.spillover['free'].q_third[:, 0] - runs.spillover['free'].q_third[:, 0].mean()):.3g} "  # type: ignore[index]
                 f"(q_1's {_rms(two.q[:, 0] - two.q[:, 0].mean()):.3g})")
    for label, kw in parts.items():
        run = two if "truth_modes" not in kw else fl.simulate(replace(p, **kw), "free", SEED, two.t[-1])
        if "truth_modes" not in kw:  # the same motion, measured through the changed chain, the same noise draw
            run = replace(two, q_measured=fl.measure(replace(p, **kw), two.q, two.length, np.random.default_rng(SEED)))
        o = observe(run, warm=False)
        sel = scored(run)
        eq = [rel_error(run.q_measured[:, i], run.q[:, i], sel) for i in range(2)]
        txt = [f"free run, {label}: Eq. 3-15 q_1m {eq[0]:.3g}, q_2m {eq[1]:.3g}"]
        for name in OBSERVERS:
            tr = o[name].trace
            b, drift = rate_drift(run, tr, 0)
            txt.append(f"{name.upper()} q_1' {rate_error(run, tr, 0):.3f}, q_2' {rate_error(run, tr, 1):.3f}, "
                       f"integrated q_1 {integral_error(run, tr, 0):.4f}, mean q_1' error {b:.2e} 1/s, integrated q_1 "
                       f"off the truth's motion by {drift:.2e} at {run.t[-1]:.0f} s")
        if "truth_modes" in kw:  # the released third mode rings at 82 Hz for ~0.4 s: the rates after it
            late = run.t >= 1.0
            txt.append("from 1 s on: Eq. 3-15 q_1m " + f"{rel_error(run.q_measured[:, 0], run.q[:, 0], late):.3g}, "
                       + ", ".join(f"{n.upper()} q_1' {rel_error(o[n].trace.rates[:, 0], run.q_dot[:, 0], late, False):.3f}"
                                   for n in OBSERVERS))
        notes.append("; ".join(txt))
    for name in OBSERVERS:
        tr = runs.obs["free"][name].trace
        b, drift = rate_drift(two, tr, 0)
        notes.append(f"free run, two-mode truth, {name.upper()}: mean q_1' error {b:.2e} 1/s, integrated q_1 off the "
                     f"truth's motion by {drift:.2e} at {two.t[-1]:.0f} s")
    return notes


# --------------------------------------------------------------------------- figures
_STYLES = (("#0072B2", "-"), ("#D55E00", "--"), ("#009E73", ":"), ("#CC79A7", "-."))


def _plot(path: Path, t: np.ndarray, series: list[tuple[np.ndarray, str]], ylabel: str, title: str,
          max_points: int = 6000, error: tuple[np.ndarray, np.ndarray, str] | None = None) -> None:
    """One figure; with ``error`` = (estimate, truth, label) the first series (the truth) is drawn over the others
    and a second panel shows estimate - truth, so the truth stays visible under a noisy estimate."""
    fig = Figure(figsize=(6.4, 4.8 if error else 3.6), dpi=110)
    axes = fig.subplots(2, 1, sharex=True, height_ratios=(2, 1)) if error else [fig.add_subplot()]
    ax = axes[0]
    step = max(1, len(t) // max_points)
    for k, ((y, label), (colour, ls)) in enumerate(zip(series, _STYLES)):
        ax.plot(t[::step], y[::step], color=colour, linestyle=ls, linewidth=1.0, label=label,
                zorder=3 if (error and k == 0) else 2)
    ax.set_ylabel(ylabel)
    ax.set_title(textwrap.fill(title, 80), fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    if error:
        est, ref, label = error
        axes[1].plot(t[::step], (est - ref)[::step], color="#D55E00", linewidth=0.8, label=label)
        axes[1].set_ylabel("error")
        axes[1].grid(True, alpha=0.3)
        axes[1].legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("Time (s)")
    fig.tight_layout()
    fig.savefig(path)


def figures(runs: Runs, out_dir: Path) -> list[FigureRef]:
    out_dir.mkdir(parents=True, exist_ok=True)
    refs: list[FigureRef] = []

    def fig(num: str, t: np.ndarray, series: list[tuple[np.ndarray, str]], ylabel: str, caption: str,
            error: tuple[np.ndarray, np.ndarray, str] | None = None) -> None:
        name = f"fig_3_{num.replace('-', '_').replace(' ', '_')}.png"
        _plot(out_dir / name, t, series, ylabel, f"Fig. 3-{num}: {caption}", error=error)
        refs.append(FigureRef(f"Fig. 3-{num}", name, caption))

    fr, fo = runs.free, runs.obs["free"]
    for i in range(2):
        n = i + 1
        fig(f"{3 + i}", fr.t, [(fr.q[:, i], f"q{n}(t)"), (fr.q_measured[:, i], f"q{n}m(t)")], f"q{n}",
            f"q{n} and q{n}m (Eq. 3-15, two gauges), free vibration from Eq. 3-34")
        fig(f"{3 + i} single gauge", fr.t, [(fr.q[:, i], f"q{n}(t)"), (runs.free_tip_load.q_measured[:, i], f"q{n}m(t)")],
            f"q{n}", f"q{n} and q{n}m from one gauge per plane (the dissertation's Eq. 3-15)")
        sp = runs.spillover["free"]
        fig(f"{3 + i} spillover", sp.t, [(sp.q[:, i], f"q{n}(t)"), (sp.q_measured[:, i], f"q{n}m(t)")], f"q{n}",
            f"q{n} and q{n}m (two gauges) on the spillover truth: {SPILLOVER_CHOICE}",
            error=(sp.q_measured[:, i], sp.q[:, i], f"q{n}m - q{n}"))
    for name, first in (("sto", 5), ("smo", 9)):
        tr = fo[name].trace
        for i in range(2):
            n = i + 1
            fig(f"{first + i}", fr.t, [(fr.q_measured[:, i], f"q{n}m(t)"), (tr.positions[:, i], f"q{n}e(t)")], f"q{n}",
                f"q{n}m and the {name.upper()}'s q{n}e, free vibration")
            fig(f"{first + 2 + i}", fr.t, [(fr.q_dot[:, i], f"q{n}'(t) (simulated)"), (tr.rates[:, i], f"q{n}e'(t)")],
                f"dq{n}/dt (1/s)", f"q{n}' and the {name.upper()}'s q{n}e', free vibration",
                error=(tr.rates[:, i], fr.q_dot[:, i], f"q{n}e' - q{n}'"))

    sim, p = runs.sim, fl.LinkParams()
    x = (p.second_link_m + sim.link.length) * np.cos(sim.link.theta)
    y = (p.second_link_m + sim.link.length) * np.sin(sim.link.theta)
    f = Figure(figsize=(4.8, 4.2), dpi=110)
    ax = f.add_subplot()
    ax.plot([p.line_x_m] * 2, [-p.line_y_m, p.line_y_m], color="#999999", linewidth=4, label="prescribed A-B-C-A")
    ax.plot(x, y, color="#0072B2", linewidth=1.0, label="end-effector (SMC, Table 3-4)")
    for lab, (px, py) in {"A": (p.line_x_m, 0.0), "B": (p.line_x_m, p.line_y_m), "C": (p.line_x_m, -p.line_y_m)}.items():
        ax.annotate(lab, (px, py), textcoords="offset points", xytext=(6, 0))
    ax.set_xlabel("x0 (m)")
    ax.set_ylabel("y0 (m)")
    ax.set_title("Fig. 3-13: prescribed maneuver of the end-effector", fontsize=9)
    ax.legend(fontsize=8)
    f.tight_layout()
    f.savefig(out_dir / "fig_3_13.png")
    refs.append(FigureRef("Fig. 3-13", "fig_3_13.png", "the maneuver A-B-C-A and the end-effector's path"))

    for run, (f_th, f_r), tag in ((runs.sim, (14, 15), "Table 3-4, Eq. 3-36"), (runs.exp, (37, 38), "Table 3-5, Eq. 3-38")):
        t = run.link.t
        fig(f"{f_th}", t, [(np.degrees(run.theta_d), "theta1d(t)"), (np.degrees(run.link.theta), "theta1(t)")],
            "theta1 (deg)", f"theta1d and theta1 during the tracking maneuver ({tag})")
        fig(f"{f_r}", t, [(run.r_d, "rd(t)"), (run.r, "r(t)")], "r (m)", f"rd and r during the tracking maneuver ({tag})")
    so = runs.obs["sim"]
    for name, first in (("sto", 16), ("smo", 20)):
        tr, L = so[name].trace, sim.link
        for k, i in enumerate((0, 2)):
            n = i + 1
            fig(f"{first + k}", L.t, [(L.q_measured[:, i], f"q{n}m(t)"), (tr.positions[:, i], f"q{n}e(t)")], f"q{n}",
                f"q{n}m and the {name.upper()}'s q{n}e during the tracking maneuver (Table 3-4)")
            fig(f"{first + 2 + k}", L.t, [(L.q_dot[:, i], f"q{n}'(t) (simulated)"), (tr.rates[:, i], f"q{n}e'(t)")],
                f"dq{n}/dt (1/s)", f"q{n}' and the {name.upper()}'s q{n}e' during the tracking maneuver (Table 3-4)",
                error=(tr.rates[:, i], L.q_dot[:, i], f"q{n}e' - q{n}'"))
    red, L, sm = runs.reduced, sim.link, runs.smooth.link
    n_common = min(len(red.t), len(L.t), len(sm.t))
    for i in (0, 2):
        fig(f"{16 if i == 0 else 17} model check", red.t[:n_common],
            [(red.q[:n_common, i], f"q{i + 1}: reduced model, joints exact"),
             (sm.q[:n_common, i], f"q{i + 1}: nonlinear arm, SMC Table 3-5"),
             (L.q[:n_common, i], f"q{i + 1}: nonlinear arm, SMC Table 3-4 (10 kHz)")], f"q{i + 1}",
            f"q{i + 1} of the reduced model against the nonlinear arm on the maneuver (Eq. 3-36)")

    for link_run, o, base in ((runs.impulse, runs.obs["impulse"], {"sto": 25, "smo": 31}),
                              (runs.exp.link, runs.obs["exp"], {"sto": 39, "smo": 45})):
        idx = (0, 1) if link_run is runs.impulse else (0, 2)
        what = "after an impulsive force (Eq. 3-37, 40 Hz filter)" if link_run is runs.impulse else \
            "during the tracking maneuver (Table 3-5, Eq. 3-38, 40 Hz filter)"
        t, q_m = link_run.t, link_run.q_measured
        for name, first in base.items():
            tr = o[name].trace
            for k, i in enumerate(idx):
                n = i + 1
                fig(f"{first + k}", t, [(q_m[:, i], f"q{n}m(t)"), (tr.positions[:, i], f"q{n}e(t)")],
                    f"q{n}", f"q{n}m and the {name.upper()}'s q{n}e {what}")
                fig(f"{first + 2 + k}", t, [(link_run.q_dot[:, i], f"q{n}'(t) (simulated; the experiment had none)"),
                                            (tr.rates[:, i], f"q{n}e'(t)")], f"dq{n}e/dt (1/s)",
                    f"the {name.upper()}'s q{n}e' {what}", error=(tr.rates[:, i], link_run.q_dot[:, i], f"q{n}e' - q{n}'"))
                fig(f"{first + 4 + k}", t, [(q_m[:, i], f"q{n}m(t)"),
                                            (integrated_rate(link_run, tr, i), f"integral of q{n}e' dt")],
                    f"q{n}", f"integral of the {name.upper()}'s q{n}e' against q{n}m {what}")
    return refs


# ------------------------------------------------------------------------ sensitivity
def sensitivity(quick: bool) -> list[str]:
    """How the numbers move with the choices the dissertation leaves out (short runs)."""
    p = fl.LinkParams()
    pexp = replace(p, strain_filter_hz=EXP_FILTER_HZ)
    notes: list[str] = []
    dur = 1.0 if quick else 3.0

    # the hub inertia (not in Table 3-1): tracking with Table 3-5
    for hub in (0.5, 1.06):
        r = arm.simulate(arm.ArmParams(link=pexp, smc=TABLE_3_5, start="eq_3_38", hub_inertia_kg_m2=hub), SEED, dur)
        b1 = arm.ArmModel(arm.ArmParams(hub_inertia_kg_m2=hub)).rigid_input_gains(0.63)[0]
        notes.append(f"hub inertia {hub} kg m^2 (b_r1 = {b1:.2f} at l = 0.63 m), Table 3-5, first {dur:g} s: peak "
                     f"|theta_1 - theta_1d| {math.degrees(float(np.max(np.abs(r.link.theta - r.theta_d)))):.4f} deg, "
                     f"|r - r_d| {1000 * float(np.max(np.abs(r.r - r.r_d))):.4f} mm, peak |T_1| "
                     f"{float(np.max(np.abs(r.torque))):.2f} N m")
    # the control rate (not given): Table 3-4's boundary layer phi = 0.001 with k ~ 660
    for hz in ((10000.0, 100000.0) if quick else (10000.0, 100000.0, 400000.0)):
        pl = replace(p, sample_hz=max(hz, p.sample_hz))
        r = arm.simulate(arm.ArmParams(link=pl, smc=TABLE_3_4, start="eq_3_36", control_hz=hz), SEED, 0.3)
        late = r.link.t >= 0.1
        notes.append(f"control rate {hz / 1000:g} kHz, Table 3-4, 0.1-0.3 s: RMS T_1 {_rms(r.torque[late]):.1f} N m, "
                     f"peak |T_1| {float(np.max(np.abs(r.torque[late]))):.1f} N m"
                     + (" (RMS ~ peak: the boundary layer is unstable in discrete time, T_1 switches between +-k/b_hat)"
                        if _rms(r.torque[late]) > 0.9 * float(np.max(np.abs(r.torque[late]))) else "")
                     + f", RMS F {_rms(r.force[late]):.2f} N, "
                     f"peak |theta_1 - theta_1d| "
                     f"{math.degrees(float(np.max(np.abs(r.link.theta - r.theta_d)[late]))):.5f} deg")
    # the impulse's duration (not given): how much of the second mode it excites, and the integrated rate
    for ms in (2.0, 10.0, 20.0):
        pi = replace(pexp, impulse_ms=ms)
        run = fl.simulate(pi, "impulse", SEED, dur)
        o = observe(run, warm=False)
        eta = eigen_coordinates(run)[run.t > pi.impulse_at_s]
        notes.append(f"impulse 0.05 N s over {ms:g} ms: second / first true mode RMS {_rms(eta[:, 1]) / _rms(eta[:, 0]):.4f}; "
                     f"integrated-rate error q_2 "
                     f"STO {integral_error(run, o['sto'].trace, 1):.3f}, SMO {integral_error(run, o['smo'].trace, 1):.3f}")
    # the 40 Hz filter of Sec. 3.6 and the gauge noise on the free run
    for label, pf in (("no filter", replace(p, strain_noise=5e-7)), ("40 Hz filter", replace(p, strain_filter_hz=40.0)),
                      ("noise 0", replace(p, strain_noise=0.0)), ("noise 2e-6", replace(p, strain_noise=2e-6))):
        run = fl.simulate(pf, "free", SEED, 3.0)
        o = observe(run, warm=False)
        notes.append(f"free run, {label}: q_1' relative RMSE STO {rate_error(run, o['sto'].trace, 0):.3f}, "
                     f"SMO {rate_error(run, o['smo'].trace, 0):.3f}; q_2' STO {rate_error(run, o['sto'].trace, 1):.3f}, "
                     f"SMO {rate_error(run, o['smo'].trace, 1):.3f}")
    return notes


def model_check(runs: Runs) -> dict[str, tuple[float, float]]:
    """The reduced model (joints exact) against the nonlinear arm on the maneuver from Eq. 3-36: RMS of the
    difference in q_1, q_3 over the reduced model's RMS about its mean, with Table 3-5 (``smooth``) and with
    Table 3-4 (``sim``: at a 10 kHz loop its boundary layer chatters and shakes the link)."""
    red = runs.reduced
    out = {}
    for key, nl in (("Table 3-5", runs.smooth.link), ("Table 3-4", runs.sim.link)):
        n = min(len(red.t), len(nl.t))
        sel = np.ones(n, dtype=bool)
        out[key] = (rel_error(nl.q[:n, 0], red.q[:n, 0], sel), rel_error(nl.q[:n, 2], red.q[:n, 2], sel))
    return out


def model_check_note(runs: Runs) -> str:
    n = min(len(runs.reduced.t), len(runs.smooth.link.t))
    parts = [f"SMC {k}: q_1 {a:.4f}, q_3 {b:.4f}" for k, (a, b) in model_check(runs).items()]
    return (f"reduced model (joints exact) vs the nonlinear arm on the maneuver from Eq. 3-36, first "
            f"{runs.reduced.t[n - 1]:.1f} s, RMS difference / RMS about the mean: " + "; ".join(parts))


CHOICES = (
    "hub inertia of links 1 and 2 about k_1: 0.5 kg m^2 (not in Table 3-1; b_r1 = 1/J in Tables 3-4/3-5's [1, 10])",
    "control rate 10 kHz, zero-order hold (not given); encoders read exactly",
    "impulse: 0.05 N s half-sine over 2 ms at the tip, downwards, at t = 0.2 s (not given)",
    "experiment runs (impulse, Table 3-5 maneuver): gauges through the 40 Hz 4th-order Butterworth of Sec. 3.6",
    "gauge noise 5e-7 strain RMS at 10 kHz; two gauges 0.6 m and 0.3 m from the tip (project defaults)",
    "the desired joints: Fig. 3-13 by inverse kinematics with quintic legs, a 1 s joint-space quintic from the start",
    f"rules: tracking of q_m <= {TRACK_REL}, rates <= {RATE_REL}, integrated rates <= {INTEGRAL_REL} (relative RMS), "
    f"convergence <= {CONVERGED_S} s, alike within x{ALIKE_FACTOR}, joints within {TRACKING_FRACTION:.0%} of range",
    f"the rows *.spillover (the project's): {SPILLOVER_CHOICE}; the third mode released from 0 in the free run "
    "(Eq. 3-34 gives two modes), from the three-mode sag in the impulse run; its damping ratio that of the second mode",
)


def reproduce(out_dir: Path, quick: bool = False) -> ChapterResult:
    """Run Chapter 3, write its figures into ``out_dir`` and return the claims, figures and notes."""
    t0 = time.perf_counter()
    runs = run_all(quick)
    result = ChapterResult(CHAPTER, claims(runs), figures(runs, Path(out_dir)))
    result.notes = [*CHOICES, model_check_note(runs), *spillover_notes(runs), *sensitivity(quick)]
    result.notes.append("run times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in runs.elapsed_s.items()))
    result.elapsed_s = round(time.perf_counter() - t0, 1)
    return result
