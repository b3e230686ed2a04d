"""Chapter 2 reproduced: non-collocated sensors and actuators on flexible beams.

Mastory, C. G., *Non-linear robust observers for systems with non-collocated sensors and actuators*,
PhD dissertation, Wayne State University, 2014: Chapter 2 (Secs. 2.1-2.4, Tables 2-1 and 2-2,
Figs. 2-3..2-21) and Appendices A and B.

What is computed here, from ``hil.sim.beams`` (the plants) and ``supervisor.beam_control`` (the
controllers):

* the phase-angle maps of G(x*, j omega) over x*/L in [0, 1] and omega (Figs. 2-3, 2-4, 2-6,
  2-7, 2-8), with the loci of the imaginary zeros (PF-1, PF-2, CF-1, CF-2) from the undamped
  numerator N(x*, s) (a polynomial in s^2), and the minimum / non-minimum phase intervals of x*;
* the sensor's regions: the intervals of x*/L where every zero of G is imaginary (minimum phase),
  and there the sign of the high-frequency gain C B = sum_i Phi_i(x*) b_i, which is the g_PF the
  sliding-mode controller needs (Eq. 2-23).  Their ends are refined by bisection to 1e-9 L, so
  they do not depend on the maps' grid;
* the magnitude plots and pole-zero patterns of Fig. 2-5, point A of Fig. 2-12;
* the closed-loop runs of Figs. 2-9..2-21 (SMC and active damping at x*/L = 0.2, 0.6, 0.8),
  from x_PF(0) = [0.01 0 0 0] (Sec. 2.4);
* the same for the more physical models where they change a result: the pinned-free beam with
  its rigid rotation about the pin, the clamped-free beam with the patches' own mass and
  stiffness (the dissertation's numbers come from the models of Appendices A and B).
* the project's own sampled-data rows (``.sampled_1khz``, ``.sampled_10khz``): the stable runs of
  Figs. 2-9, 2-15 and 2-16 as a rig would run them (``Rig``, ``sampled_run``): the controller
  stepped at 1 or 10 kHz with a zero-order hold, a 2 N m torque limit, a noisy quantised laser
  deflection sensor, w' by a filtered difference, active damping's q_i' (Eq. 2-24) from a
  Kalman filter; each beside the zero-order hold alone.

Claim status rule (``_agree``): a number reproduces when it agrees with the dissertation's to the
precision the dissertation prints (half a unit in its last digit) unless the claim states another
tolerance; a verdict (a word: stable, unstable, a pole-zero pattern) reproduces when it is the same
word, computed by the stated rule.

Choices where the dissertation is silent (named again in the claims and in docs/chapter2.md):
the maps' frequency axes (0..1400 rad/s for the pinned-free beam: the dissertation's region ends
0.507 and 0.9 are where the zero loci leave such a window, see ``window_edges``; 0..400 rad/s for
the clamped-free beam), the piezo patches' place (x_1 = 0, at the clamp; sensitivity for other
x_1), the run length (2 s) and the verdict rule (``verdict``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import brentq

from hil.reproduce.claims import ChapterResult, Claim, Status, Value, within
from hil.sim.beams import (
    BeamKind,
    BeamRun,
    ModalModel,
    PiezoPatches,
    beta_l,
    clamped_free_model,
    eigenfunction,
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

CHAPTER = 2
PF_OMEGA_MAX = 1400.0  # rad/s, the pinned-free maps' frequency axis (a choice, see the module docstring)
CF_OMEGA_MAX = 400.0  # rad/s, the clamped-free maps'
Q0 = (0.01, 0.0)  # Sec. 2.4: x_PF(0) = [0.01 0 0 0]
FIG5_SENSORS = (0.2, 0.6, 0.72, 0.88)


@dataclass(frozen=True, slots=True)
class Resolution:
    """How finely things are computed.  The claims depend only on ``run_s``, ``sample_s``, ``rtol``
    and ``region_points`` (the maps are drawn, the regions are refined by bisection)."""

    map_points_x: int = 1001
    map_points_omega: int = 1401
    region_points: int = 2001
    run_s: float = 2.0
    sample_s: float = 1e-4
    rtol: float = 1e-6


FULL = Resolution()
QUICK = Resolution(map_points_x=101, map_points_omega=141)


# ------------------------------------------------------------------------------ zeros and regions
def _p_roots(model: ModalModel, xi: float) -> np.ndarray:
    """Roots in p = s^2 of the undamped numerator N(x*, s) (even in s)."""
    coeffs = model.shapes(np.array([xi]))[:, 0] @ model.undamped_numerators
    even = coeffs[::2]
    scale = np.max(np.abs(even))
    even = np.trim_zeros(np.where(np.abs(even) <= 1e-12 * scale, 0.0, even), "b")
    return np.roots(even[::-1]) if len(even) > 1 else np.array([], dtype=complex)


def imaginary_zero_frequencies(model: ModalModel, xi: float) -> np.ndarray:
    """omega > 0 of the imaginary zeros +-j omega of the undamped G(x*, s), ascending."""
    p = _p_roots(model, xi)
    real = np.abs(p.imag) <= 1e-9 * np.maximum(np.abs(p), 1.0)
    return np.sort(np.sqrt(-p.real[real & (p.real < 0)]))


def is_minimum_phase(model: ModalModel, xi: float) -> bool:
    """Every zero imaginary (undamped): no zero in the right half plane once damped."""
    p = _p_roots(model, xi)
    return bool(np.all((np.abs(p.imag) <= 1e-9 * np.maximum(np.abs(p), 1.0)) & (p.real < 0)))


def high_frequency_gain(model: ModalModel, xi: float) -> float:
    """C B = sum_i Phi_i(x*) b_i: the B_2 of Eq. 2-17 the SMC's sign must match."""
    return float(model.shapes(np.array([xi]))[:, 0] @ model.input)


@dataclass(frozen=True, slots=True)
class SensorRegion:
    start: float  # x*/L
    end: float
    minimum_phase: bool
    gain_sign: int  # sign of C B: the g_PF that makes the SMC's sliding attractive

    @property
    def g(self) -> int | None:
        """The g_PF of Eq. 2-23 for a sensor here; None where G is non-minimum phase (no sign works)."""
        return self.gain_sign if self.minimum_phase else None


def sensor_regions(model: ModalModel, points: int = 2001) -> list[SensorRegion]:
    """The intervals of x*/L in [0, 1] of constant (minimum phase, sign C B), ends to 1e-9."""

    def kind(x: float) -> tuple[bool, int]:
        return is_minimum_phase(model, x), int(np.sign(high_frequency_gain(model, x)))

    xs = np.linspace(0.0, 1.0, points)
    xs[0] = 1e-6  # at the pin / clamp the sensor reads nothing (Phi = 0)
    kinds = [kind(float(x)) for x in xs]
    edges, labels = [0.0], [kinds[0]]
    for k in range(1, len(xs)):
        if kinds[k] != kinds[k - 1]:
            lo, hi = float(xs[k - 1]), float(xs[k])
            while hi - lo > 1e-9:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if kind(mid) == kinds[k - 1] else (lo, mid)
            edges.append(0.5 * (lo + hi))
            labels.append(kinds[k])
    edges.append(1.0)
    return [SensorRegion(edges[i], edges[i + 1], labels[i][0], labels[i][1]) for i in range(len(labels))]


def zero_loci(model: ModalModel, xs: np.ndarray) -> np.ndarray:
    """Imaginary-zero frequencies per x (NaN-padded), shape (len(xs), n - 1)."""
    out = np.full((len(xs), model.n - 1), np.nan)
    for k, x in enumerate(xs):
        w = imaginary_zero_frequencies(model, float(x))
        out[k, : len(w)] = w
    return out


def pole_zero_pattern(model: ModalModel, xi: float) -> str:
    """The order of the poles and imaginary zeros along j omega, e.g. "pole-zero-pole" (Fig. 2-5);
    a pole at omega = 0 (the rigid rotation) is written "pole(0)"."""
    marks = [(w, "pole(0)" if w == 0.0 else "pole") for w in model.natural_frequencies()]
    marks += [(w, "zero") for w in imaginary_zero_frequencies(model, xi)]
    return "-".join(name for _, name in sorted(marks))


def window_edges(model: ModalModel, omega_max: float, regions: list[SensorRegion]) -> list[float]:
    """Where a zero locus leaves a map whose frequency axis ends at omega_max: inside each minimum-
    phase region that ends with a zero at infinity, the x* at which the largest imaginary zero
    crosses omega_max (the sensitivity of the regions' ends read off a map to the map's axis)."""
    edges = []
    for r in regions:
        if not r.minimum_phase:
            continue
        top = lambda x: imaginary_zero_frequencies(model, x)[-1] - omega_max  # noqa: E731
        for a, b in ((r.start + 1e-7, 0.5 * (r.start + r.end)), (0.5 * (r.start + r.end), r.end - 1e-7)):
            try:
                if top(a) * top(b) < 0:
                    edges.append(float(brentq(top, a, b, xtol=1e-10)))
            except IndexError:  # no imaginary zero at an end
                continue
    return sorted(edges)


def phase_map(model: ModalModel, xs: np.ndarray, omegas: np.ndarray) -> np.ndarray:
    """The phase of G(x*, j omega) in degrees, (len(xs), len(omegas))."""
    return np.degrees(np.angle(model.transfer(xs, omegas)))


def point_a(model: ModalModel, xi: float) -> tuple[float, float]:
    """Fig. 2-12's point A: the omega between omega_1 and omega_2 where |G_PF1| = |G_PF2|, with
    G_PFi = Phi_i(x*) H_i, and the phase difference there (degrees, in [0, 180])."""
    w1, w2 = model.natural_frequencies()[:2]
    shapes = model.shapes(np.array([xi]))[:, 0]

    def parts(w: float) -> np.ndarray:
        return shapes * model.modal_responses(np.array([w]))[:, 0]

    gap = lambda w: math.log(abs(parts(w)[0])) - math.log(abs(parts(w)[1]))  # noqa: E731
    wa = float(brentq(gap, w1 * 1.001, w2 * 0.999, xtol=1e-12))
    g = parts(wa)
    diff = abs(math.degrees(np.angle(g[0] / g[1])))
    return wa, diff


# ------------------------------------------------------------------------------ closed-loop runs
@dataclass(frozen=True)
class ControlRun:
    """A closed-loop run of one controller with the sensor at x*/L = xi."""

    xi: float
    model: ModalModel
    run: BeamRun

    @property
    def w(self) -> np.ndarray:
        return self.run.deflection(self.model, self.xi)

    def modal_deflections(self) -> np.ndarray:
        """Phi_i(x*) q_i(t): each elastic mode's part of w(x*, t) (Figs. 2-10, 2-17, 2-21), (n_elastic, m)."""
        elastic = list(self.model.elastic)
        return self.model.shapes(np.array([self.xi]))[elastic, 0][:, None] * self.run.q[elastic]


TABLE_2_2_SMC = SlidingModeGains()
TABLE_2_2_ACTIVE_DAMPING = ActiveDampingGains()


def smc_run(
    model: ModalModel, xi: float, sign: int, res: Resolution, gains: SlidingModeGains = TABLE_2_2_SMC
) -> ControlRun:
    """Eq. 2-20 (sign +1) or 2-23 (sign -1) on w(x*), w'(x*)."""
    shapes = model.shapes(np.array([xi]))[:, 0]

    def feedback(q: np.ndarray, qd: np.ndarray) -> float:
        return sliding_mode_torque(float(shapes @ q), float(shapes @ qd), gains, sign).torque

    q0 = _initial(model)
    run = simulate(model, feedback, q0, res.run_s, res.sample_s, rtol=res.rtol)
    return ControlRun(xi, model, run)


def ad_run(
    model: ModalModel, xi: float, res: Resolution, gains: ActiveDampingGains = TABLE_2_2_ACTIVE_DAMPING
) -> ControlRun:
    """Eqs. 2-24 / 2-26 on the elastic modes' velocities at the sensor, Phi_i(x*) q_i'."""
    shapes = model.shapes(np.array([xi]))[:, 0]
    elastic = model.elastic
    sensor_gains = active_damping_sensor_gains(gains, tuple(float(shapes[i]) for i in elastic))

    def feedback(_q: np.ndarray, qd: np.ndarray) -> float:
        return active_damping_torque(tuple(float(shapes[i] * qd[i]) for i in elastic), sensor_gains)

    # the rigid rotation is not fed back (Eq. 2-24): only the elastic modes are watched for divergence
    run = simulate(
        model, feedback, _initial(model), res.run_s, res.sample_s, rtol=res.rtol, watched=tuple(elastic)
    )
    return ControlRun(xi, model, run)


def _initial(model: ModalModel) -> np.ndarray:
    """q(0) = (0.01, 0, ...) on the elastic coordinates (a rigid rotation starts at 0)."""
    q0 = np.zeros(model.n)
    first = model.elastic[0]
    q0[first : first + len(Q0)] = Q0[: model.n - first]
    return q0


# ------------------------------------------------------------------------------ sampled-data runs
@dataclass(frozen=True, slots=True)
class Rig:
    """How a real rig would run the controllers: the assumptions of the ``.sampled_*`` rows (the
    project's own, not the dissertation's; docs/chapter2.md, "What is idealised").

    * the controller is stepped at ``rate_hz`` and its torque held between steps (zero-order
      hold; the plant between samples is discretised exactly, ``ModalModel.zero_order_hold``);
    * the pin motor gives at most ``torque_limit_nm``: 2 N m bends the 6.35 mm rod at the pin to
      T c / I = 80 MPa, under a third of 6061-T6's yield (276 MPa, reached at 6.9 N m); a small
      direct-drive motor of the size the 85 g rod carries;
    * w(x*) is read by a laser triangulation sensor: 50 mm range, a 16-bit converter
      (LSB 50 mm / 65536 = 0.76 um), white noise ``noise_m`` RMS (seeded), clipped to the range;
    * the SMC's w' is the backward difference of the reading through a first-order low-pass
      at ``rate_filter_rad_s`` (2000 rad/s: 6.7 deg of lag at 235 rad/s);
    * active damping's q_i' (Eq. 2-24), which one deflection sensor does not give, come from a
      steady-state Kalman filter on the controller's own two-mode model, the measured w and the
      applied torque, with ``unmodelled_torque_nm`` RMS of process noise (friction, cogging).
      Its model is the plant's: no spillover, by construction.

    ``ideal``: exact w, w' (or q') at the samples and no torque limit: the zero-order hold alone."""

    rate_hz: float
    torque_limit_nm: float = 2.0
    noise_m: float = 5e-6
    range_m: float = 50e-3
    bits: int = 16
    rate_filter_rad_s: float = 2000.0
    unmodelled_torque_nm: float = 0.05
    seed: int = 1
    ideal: bool = False

    @property
    def lsb_m(self) -> float:
        return self.range_m / 2**self.bits

    def read(self, w: float, noise_draw: float) -> float:
        """The sensor's reading of w (m): noise, clipped to +-range / 2, quantised to the LSB."""
        if self.ideal:
            return w
        half = self.range_m / 2
        return self.lsb_m * round(min(half, max(-half, w + self.noise_m * noise_draw)) / self.lsb_m)

    def limit(self, torque: float) -> float:
        if self.ideal:
            return torque
        return min(self.torque_limit_nm, max(-self.torque_limit_nm, torque))


@dataclass(frozen=True)
class SampledRun:
    """A sampled-data run: the state at the samples (t_k = k dt), the torque held over [t_k, t_k+1)."""

    t: np.ndarray
    w: np.ndarray  # the true w(x*, t_k)
    q: np.ndarray  # (n, m)
    u: np.ndarray
    diverged: bool


def sampled_run(
    model: ModalModel,
    xi: float,
    law: str,
    rig: Rig,
    sign: int = 1,
    run_s: float = 2.0,
    smc_gains: SlidingModeGains = TABLE_2_2_SMC,
    ad_gains: ActiveDampingGains = TABLE_2_2_ACTIVE_DAMPING,
) -> SampledRun:
    """The SMC (``law="smc"``, Eqs. 2-19..2-23 with g_PF = ``sign``) or active damping (``"ad"``,
    Eq. 2-24 / 2-26) on ``model`` (elastic only) with the sensor at x*/L = ``xi``, run as ``rig``
    says, from x_PF(0) = [0.01 0 0 0]; stops as diverged when any |q_i| > 1 m."""
    if law not in ("smc", "ad"):
        raise ValueError(f"law is 'smc' or 'ad', got {law!r}")
    dt = 1.0 / rig.rate_hz
    ad_, bd = model.zero_order_hold(dt)
    n = model.n
    c = np.concatenate([model.shapes(np.array([xi]))[:, 0], np.zeros(n)])
    steps = round(run_s * rig.rate_hz)
    draws = np.random.default_rng(rig.seed).standard_normal(steps)
    x = np.concatenate([_initial(model), np.zeros(n)])
    if law == "ad":
        shapes = c[:n]
        sensor_gains = active_damping_sensor_gains(ad_gains, tuple(float(p) for p in shapes))
        r = rig.noise_m**2 + rig.lsb_m**2 / 12
        process = rig.unmodelled_torque_nm**2 * np.outer(bd, bd) + 1e-20 * np.eye(2 * n)
        p = solve_discrete_are(ad_.T, c[:, None], process, np.array([[r]]))
        gain = p @ c / (c @ p @ c + r)  # the filter's correction x_hat += gain (y - C x_hat)
        x_hat = np.zeros(2 * n)
    a = math.exp(-rig.rate_filter_rad_s * dt)
    w_prev, w_dot = None, 0.0
    ws, qs, us = np.empty(steps), np.empty((n, steps)), np.empty(steps)
    diverged = False
    for k in range(steps):
        w = float(c @ x)
        y = rig.read(w, float(draws[k]))
        if law == "smc":
            if rig.ideal:
                w_dot = float(c[:n] @ x[n:])
            elif w_prev is not None:
                w_dot = a * w_dot + (1.0 - a) * (y - w_prev) / dt
            w_prev = y
            torque = sliding_mode_torque(y, w_dot, smc_gains, sign).torque
        else:
            if rig.ideal:
                velocities = x[n:]
            else:
                x_hat = x_hat + gain * (y - float(c @ x_hat))
                velocities = x_hat[n:]
            torque = active_damping_torque(
                tuple(float(shapes[i] * velocities[i]) for i in range(n)), sensor_gains
            )
        torque = rig.limit(torque)
        ws[k], qs[:, k], us[k] = w, x[:n], torque
        x = ad_ @ x + bd * torque
        if law == "ad" and not rig.ideal:
            x_hat = ad_ @ x_hat + bd * torque
        if float(np.max(np.abs(x[:n]))) > 1.0:
            diverged, steps = True, k + 1
            break
    return SampledRun(np.arange(steps) * dt, ws[:steps], qs[:, :steps], us[:steps], diverged)


def envelope_ratio(signal: np.ndarray, diverged: bool) -> float:
    """max |signal| over the last tenth of the run / max |signal| over the first tenth (inf if the
    run diverged)."""
    if diverged:
        return math.inf
    tenth = max(len(signal) // 10, 1)
    first = float(np.max(np.abs(signal[:tenth])))
    return float(np.max(np.abs(signal[-tenth:]))) / first if first > 0 else math.inf


def verdict(ratio: float) -> str:
    """The stated rule: "stable" (decaying) when the last tenth's envelope is <= 0.1 of the first
    tenth's, "unstable" when the run diverged or it grew > 10 times, else "bounded"."""
    return "stable" if ratio <= 0.1 else "unstable" if ratio > 10.0 else "bounded"


def equal_and_opposite(run: ControlRun) -> float:
    """RMS(Phi_1 q_1 + Phi_2 q_2) / RMS(Phi_1 q_1) over the last quarter of the run: 0 when the two
    elastic modes' parts of w(x*) are equal and opposite (Figs. 2-10, 2-17)."""
    parts = run.modal_deflections()[:2]
    quarter = parts.shape[1] // 4
    tail = parts[:, -quarter:]
    return float(np.sqrt(np.mean(tail.sum(axis=0) ** 2)) / np.sqrt(np.mean(tail[0] ** 2)))


def sustained(run: ControlRun) -> float:
    """RMS of the first elastic mode's part over the last quarter / over the second quarter of the
    run (1 when the oscillation neither decays nor grows)."""
    part = run.modal_deflections()[0]
    quarter = len(part) // 4
    return float(np.sqrt(np.mean(part[-quarter:] ** 2)) / np.sqrt(np.mean(part[quarter : 2 * quarter] ** 2)))


def active_damping_poles(model: ModalModel, gains: ActiveDampingGains) -> np.ndarray:
    """The eigenvalues of Eq. 2-25's A - B [0 K_bar] (the same for every x*, Eq. 2-26)."""
    return np.linalg.eigvals(model.a - np.outer(model.b, np.concatenate([np.zeros(model.n), gains.k_bar])))


def oscillation_opposition(model: ModalModel, gains: ActiveDampingGains, xi: float) -> float:
    """For the active-damping closed loop A - B [0 K_bar] (Eq. 2-25): |Phi(x*) . v| / |Phi_1(x*) v_1| of
    its oscillatory eigenvector v (the slowest-decaying complex pair), 0 when that oscillation's two
    modal parts cancel at the sensor."""
    k = np.concatenate([np.zeros(model.n), gains.k_bar])
    vals, vecs = np.linalg.eig(model.a - np.outer(model.b, k))
    complex_pairs = np.nonzero(vals.imag > 1e-6)[0]
    v = vecs[: model.n, complex_pairs[np.argmax(vals.real[complex_pairs])]]
    shapes = model.shapes(np.array([xi]))[:, 0]
    return float(abs(shapes @ v) / abs(shapes[0] * v[0]))


@dataclass(frozen=True)
class Spectrum:
    omega: np.ndarray  # rad/s
    magnitude: np.ndarray
    peak: float  # rad/s, interpolated
    half_width: float  # rad/s, half the -3 dB width of the peak
    bin: float  # 2 pi / record length


def torque_spectrum(
    run: ControlRun, skip_s: float = 0.1, band: tuple[float, float] = (20.0, PF_OMEGA_MAX)
) -> Spectrum:
    """|FFT| of T(0, t) after ``skip_s`` (the reaching phase), Hann window, zero-padded 16 times; the
    peak in ``band`` by parabolic interpolation of the log magnitude (Figs. 2-11, 2-18)."""
    t, u = run.run.t, run.run.u
    keep = t >= skip_s
    u = u[keep] * np.hanning(int(keep.sum()))
    dt = float(t[1] - t[0])
    nfft = 16 * len(u)
    mag = np.abs(np.fft.rfft(u, nfft)) * 2.0 / len(u)
    omega = 2 * math.pi * np.fft.rfftfreq(nfft, dt)
    inband = np.nonzero((omega >= band[0]) & (omega <= band[1]))[0]
    k = int(inband[np.argmax(mag[inband])])
    la, lb, lc = np.log(mag[k - 1 : k + 2])
    shift = 0.5 * (la - lc) / (la - 2 * lb + lc)
    step = float(omega[1] - omega[0])
    peak = float(omega[k] + shift * step)
    half = mag[k] / math.sqrt(2.0)
    lo, hi = k, k
    while lo > 0 and mag[lo] > half:
        lo -= 1
    while hi < len(mag) - 1 and mag[hi] > half:
        hi += 1
    return Spectrum(omega, mag, peak, 0.5 * float(omega[hi] - omega[lo]), 2 * math.pi / (len(u) * dt))


# ------------------------------------------------------------------------------ the claims
def _half_unit(printed: str) -> float:
    """Half a unit in the last digit of a number as the dissertation prints it."""
    decimals = len(printed.split(".")[1]) if "." in printed else 0
    return 0.5 * 10.0**-decimals


def _agree(project: float, printed: str) -> Status:
    return within(project, float(printed), abs_=_half_unit(printed))


RESIDUE_FLOOR = 1e-10


def _residue(value: float) -> Value:
    """A rounding-level residue as a claim prints it: "< 1e-10" below RESIDUE_FLOOR (its digits
    change with the numpy / BLAS build), else to 3 digits.  The status is computed from the value."""
    return f"< {RESIDUE_FLOOR:.0e}" if abs(value) < RESIDUE_FLOOR else float(f"{value:.2e}")


def _same(project: str, dissertation: str) -> Status:
    return "reproduced" if project == dissertation else "not reproduced"


@dataclass
class Chapter2:
    """Everything the claims and the figures are drawn from."""

    res: Resolution
    models: dict[str, ModalModel] = field(default_factory=dict)
    regions: dict[str, list[SensorRegion]] = field(default_factory=dict)
    runs: dict[str, ControlRun] = field(default_factory=dict)
    sampled: dict[str, SampledRun] = field(default_factory=dict)  # the .sampled_* rows' rig runs
    claims: list[Claim] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)

    def add(
        self,
        id_: str,
        figure: str,
        claim: str,
        dissertation: Value,
        project: Value,
        status: Status,
        reason: str,
    ) -> None:
        self.claims.append(Claim(id_, CHAPTER, figure, claim, dissertation, project, status, reason))

    def claim(self, id_: str) -> Claim:
        return next(c for c in self.claims if c.id == id_)


def _region_containing(regions: list[SensorRegion], x: float) -> SensorRegion:
    return next(r for r in regions if r.start <= x <= r.end)


def _fmt_regions(regions: list[SensorRegion]) -> str:
    return "; ".join(
        f"[{r.start:.4f}, {r.end:.4f}] " + (f"g={r.g:+d}" if r.g is not None else "NMP") for r in regions
    )


def build(res: Resolution = FULL) -> Chapter2:
    """Compute the models, regions, runs and every claim of Chapter 2."""
    ch = Chapter2(res)
    t0 = time.perf_counter()
    pf = ch.models["pf2"] = pinned_free_model(2, source="appendix")
    ch.models["pf2_computed"] = pinned_free_model(2)
    pf3 = ch.models["pf3"] = pinned_free_model(3)
    rigid = ch.models["pf2_rigid"] = pinned_free_model(2, rigid_body=True)
    ch.models["pf3_rigid"] = pinned_free_model(3, rigid_body=True)
    cf2 = ch.models["cf2"] = clamped_free_model(2, source="appendix")
    ch.models["cf2_computed"] = clamped_free_model(2)
    ch.models["cf3"] = clamped_free_model(3)
    ch.models["cf2_patches"] = clamped_free_model(2, patches=PiezoPatches(include_inertia=True))
    for key in ("pf2", "pf3", "pf2_rigid", "cf2", "cf3", "cf2_patches"):
        ch.regions[key] = sensor_regions(ch.models[key], res.region_points)
    ch.timings_s["regions"] = time.perf_counter() - t0

    _appendix_claims(ch)
    _map_claims(ch, pf, pf3, rigid, cf2)
    t1 = time.perf_counter()
    _control_claims(ch, pf, pf3, rigid)
    ch.timings_s["runs"] = time.perf_counter() - t1
    poles = ", ".join(
        f"{z.real:.2f}{z.imag:+.2f}j"
        for z in active_damping_poles(pf, TABLE_2_2_ACTIVE_DAMPING)
        if z.imag >= 0
    )
    ch.notes += [
        (
            "Claim rule: a number reproduces when it agrees to the precision the dissertation prints (half "
            "a unit in its last digit) unless the claim says otherwise; a verdict when it is the same word "
            "by the stated rule."
        ),
        (
            f"The pinned-free maps' frequency axis is 0..{PF_OMEGA_MAX:.0f} rad/s and the clamped-free maps' "
            f"0..{CF_OMEGA_MAX:.0f} rad/s (choices; the dissertation's axes are not in its text)."
        ),
        (
            "The piezo patches sit at x_1 = 0 (at the clamp, x_2 = 0.05 m; a choice: the text says 'near "
            "the clamped end'); Fig. 2-7 (x_1) shows the loci for other x_1.  As in Appendix B, the "
            "patches' own mass and stiffness are left out; Fig. 2-7 (patches) shows the map with them."
        ),
        (
            f"Runs: {res.run_s} s from x_PF(0) = [0.01 0 0 0], LSODA (rtol {res.rtol:g}), sampled every "
            f"{res.sample_s:g} s; a run stops as diverged when any |q_i| > 1 m.  Verdict rule: stable when "
            "the last tenth's envelope is <= 0.1 of the first tenth's, unstable when diverged or > 10 times."
        ),
        "Figs. 2-1 and 2-2 are the beams' schematics: not drawn.",
        (
            "With Eq. 2-26, K_i Phi_i(x*) = K_bar_i for every x*: the active-damping closed loop (Eq. 2-25) "
            f"is the same wherever the sensor is; only w(x*) differs.  Its eigenvalues: {poles} 1/s."
        ),
    ]
    return ch


def _appendix_claims(ch: Chapter2) -> None:
    """Appendices A and B's printed coefficients against the eigenfunctions'."""
    b4 = [b**4 for b in beta_l("pinned_free", 2)]
    slopes = [float(eigenfunction("pinned_free", i, 0.0, 1)) for i in range(2)]
    c4 = [b**4 for b in beta_l("clamped_free", 2)]
    why = {
        "a42": "b_4 of the same appendix prints 2496.49: a_PF42's 2496.48 is truncated, not rounded",
        "b5": (
            f"237.721 x 2496.48 (the appendix's own a_PF31, a_PF42) = {237.721 * 2496.48:.1f}: b_5 was "
            "formed from the truncated value"
        ),
        "B.a3": "a_CF31 of the same appendix prints 12.3624: a_3's 12.3625 is one unit above it",
        "b4_c2": "a_PF31 of the same appendix prints 237.721: b_4's 237.722 is one unit above it",
    }
    rows = (
        ("A", "a31", "237.721", b4[0], "(beta_1 L)^4 in a_PF31"),
        ("A", "a42", "2496.48", b4[1], "(beta_2 L)^4 in a_PF42"),
        ("A", "b4", "2496.49", b4[1], "(beta_2 L)^4 in b_4"),
        ("A", "b3", "2734.21", b4[0] + b4[1], "(beta_1 L)^4 + (beta_2 L)^4 in b_3"),
        ("A", "b4_c2", "237.722", b4[0], "(beta_1 L)^4 in b_4 (the factor of c_2)"),
        ("A", "b5", "593466", b4[0] * b4[1], "(beta_1 L)^4 (beta_2 L)^4 in b_5"),
        ("A", "B3", "-5.4", slopes[0], "L dPhi_1/dx(0) in B_PF"),
        ("A", "B4", "10.01", slopes[1], "L dPhi_2/dx(0) in B_PF"),
        ("A", "a3_1", "-13482", slopes[0] * b4[1], "L dPhi_1/dx(0) (beta_2 L)^4 in a_3"),
        ("A", "a3_2", "2379.24", slopes[1] * b4[0], "L dPhi_2/dx(0) (beta_1 L)^4 in a_3"),
        ("B", "a31", "12.3624", c4[0], "(beta_1 L)^4 in a_CF31"),
        ("B", "a42", "485.519", c4[1], "(beta_2 L)^4 in a_CF42"),
        ("B", "a3", "12.3625", c4[0], "(beta_1 L)^4 in a_3"),
        ("B", "b3", "497.881", c4[0] + c4[1], "(beta_1 L)^4 + (beta_2 L)^4 in b_3"),
        ("B", "b5", "6002.16", c4[0] * c4[1], "(beta_1 L)^4 (beta_2 L)^4 in b_5"),
    )
    for appendix_letter, idx, printed, value, what in rows:
        status = _agree(value, printed)
        key = f"ch2.appendix.{idx}" if appendix_letter == "A" else f"ch2.appendix_b.{idx}"
        tag = idx if appendix_letter == "A" else f"B.{idx}"
        ch.add(
            key,
            f"Appendix {appendix_letter}",
            f"Appendix {appendix_letter}'s coefficient {what} is {printed}",
            float(printed),
            round(value, 6),
            status,
            (
                "from tan(bL) = tanh(bL) and Eq. 2-3"
                if appendix_letter == "A"
                else "from cos(bL) cosh(bL) = -1"
            )
            + "; rule: half a unit in the printed last digit"
            + (f"; {why[tag]}" if tag in why else ""),
        )
    nodes, weights = np.polynomial.legendre.leggauss(64)
    xi = (nodes + 1) / 2
    appendices: tuple[tuple[str, BeamKind, str, str, str], ...] = (
        ("A", "pinned_free", "0.00143", "pf2_computed", "pf2"),
        ("B", "clamped_free", "0.0070735", "cf2_computed", "cf2"),
    )
    for appendix_letter, kind, printed, computed_key, appendix_key in appendices:
        computed, appendix = ch.models[computed_key], ch.models[appendix_key]
        drift = float(
            np.max(np.abs(np.sort(np.abs(appendix.poles())) / np.sort(np.abs(computed.poles())) - 1))
        )
        # the stiffness cross term is (EI / rho A L^4) int_0^1 Phi_1'' Phi_2'' dxi (K_12 / M with M = rho A L)
        cross = float(eigenfunction(kind, 0, xi, 2) * eigenfunction(kind, 1, xi, 2) @ weights / 2)
        name = "PF" if appendix_letter == "A" else "CF"
        ch.add(
            "ch2.appendix.coupling" if appendix_letter == "A" else "ch2.appendix_b.coupling",
            f"Appendix {appendix_letter}",
            f"Appendix {appendix_letter}'s A_{name} couples the modes (|a_{name}32| = {printed} EI / (rho A "
            "L^4))",
            float(printed),
            _residue(cross),
            _agree(abs(cross), printed),
            f"int_0^1 Phi_1'' Phi_2'' dxi = {_residue(cross)} (Gauss-Legendre, 64 points): the eigenfunctions are "
            "orthogonal, so the printed cross terms are quadrature residue; the appendix's model and the "
            f"computed one have the same poles to {drift:.1e} (relative); rule: half a unit in the printed "
            "last digit",
        )


def _map_claims(ch: Chapter2, pf: ModalModel, pf3: ModalModel, rigid: ModalModel, cf2: ModalModel) -> None:
    regions = ch.regions["pf2"]
    plus = _region_containing(regions, 0.2)
    minus = _region_containing(regions, 0.8)
    edges = window_edges(pf, PF_OMEGA_MAX, regions)
    edge_note = (
        f"the zero goes to infinity (sum_i Phi_i(x*) b_i = 0) at {plus.end:.4f}; it crosses omega = "
        f"{imaginary_zero_frequencies(pf, 0.507)[-1]:.0f} rad/s at 0.507 and "
        f"{imaginary_zero_frequencies(pf, 0.9)[-1]:.0f} rad/s at 0.9: on a map cut at {PF_OMEGA_MAX:.0f} "
        "rad/s the loci leave it at "
        + ", ".join(f"{e:.4f}" for e in edges)
        + ", i.e. the dissertation's ends are where the loci leave its map"
    )
    ch.add(
        "ch2.pf.flip_range",
        "Sec. 2.2, Fig. 2-3",
        "pole-zero flipping (imaginary zeros, g_PF = +1) for 0 <= x*/L <= 0.507",
        0.507,
        round(plus.end, 4),
        _agree(plus.end, "0.507"),
        edge_note,
    )
    ch.add(
        "ch2.pf.gminus_start",
        "Sec. 2.3.1",
        "g_PF = -1 from x*/L = 0.702 (the zero re-appears through the origin)",
        0.702,
        round(minus.start, 4),
        _agree(minus.start, "0.702"),
        "where a_3(x*) = 0; rule: half a unit in the last printed digit",
    )
    ch.add(
        "ch2.pf.gminus_end",
        "Sec. 2.3.1, Fig. 2-3",
        "g_PF = -1 up to x*/L = 0.9 (no nodal line beyond)",
        0.9,
        round(minus.end, 4),
        _agree(minus.end, "0.9"),
        "where a_1(x*) = 0 (the zero goes to infinity); rule: half a unit in the last printed digit (0.05)",
    )
    ch.add(
        "ch2.pf.nmp_at_0.6",
        "Sec. 2.2, Fig. 2-3",
        "at x*/L = 0.6 there is no imaginary zero: G_PF is non-minimum phase",
        "non-minimum phase",
        "minimum phase" if is_minimum_phase(pf, 0.6) else "non-minimum phase",
        _same("minimum phase" if is_minimum_phase(pf, 0.6) else "non-minimum phase", "non-minimum phase"),
        f"zeros in s^2: {', '.join(f'{p.real:.4g}' for p in _p_roots(pf, 0.6))} (positive: a real pair)",
    )
    expected = {0.2: "pole-zero-pole", 0.6: "pole-pole", 0.72: "zero-pole-pole", 0.88: "pole-pole-zero"}
    for xi, pattern in expected.items():
        got = pole_zero_pattern(pf, xi)
        zs = imaginary_zero_frequencies(pf, xi)
        ch.add(
            f"ch2.pf.pattern_{xi}",
            "Fig. 2-5",
            f"at x*/L = {xi} the magnitude plot shows {pattern}",
            pattern,
            got,
            _same(got, pattern),
            "poles "
            + ", ".join(f"{w:.1f}" for w in pf.natural_frequencies())
            + " rad/s; imaginary zeros "
            + (", ".join(f"{w:.1f}" for w in zs) or "none")
            + " rad/s",
        )
    node_gap = _node_gap(pf, 2)
    ch.add(
        "ch2.pf.nodes",
        "Sec. 2.2, Fig. 2-3",
        "the loci PF-1, PF-2 cross the natural-frequency lines at the modes' nodes",
        0.0,
        _residue(node_gap),
        within(node_gap, 0.0, abs_=1e-6),
        "largest |x where a zero equals omega_i - node of mode i|; rule: <= 1e-6 L",
    )
    z02 = float(imaginary_zero_frequencies(pf, 0.2)[0])
    ch.add(
        "ch2.pf.np1",
        "Sec. 2.4.1, Fig. 2-4",
        "NP-1: N_PF(0.2, j omega*) = 0 at omega*_0.2 = 235.8 rad/s",
        235.8,
        round(z02, 3),
        _agree(z02, "235.8"),
        f"the zero of Appendix A's model is {235.8 - z02:.3f} rad/s ({(235.8 - z02) / 2.358:.2f} %) below "
        "the printed value (with the eigenfunctions' unrounded coefficients: "
        f"{imaginary_zero_frequencies(ch.models['pf2_computed'], 0.2)[0]:.3f} rad/s); rule: +-0.05 rad/s",
    )
    wa, diff = point_a(pf, 0.2)
    ch.add(
        "ch2.pf.point_a_omega",
        "Fig. 2-12",
        "point A: |G_PF1| = |G_PF2| at omega*_0.2 = 235.8 rad/s",
        235.8,
        round(wa, 3),
        _agree(wa, "235.8"),
        f"with structural damping; A sits on the zero of ch2.pf.np1 ({z02:.3f} rad/s); rule: +-0.05 rad/s",
    )
    ch.add(
        "ch2.pf.point_a_phase",
        "Fig. 2-12",
        "at point A the phases of G_PF1 and G_PF2 differ by pi (180 deg)",
        180.0,
        round(diff, 4),
        within(diff, 180.0, abs_=0.5),
        "rule: within 0.5 deg",
    )
    at_np1 = float(phase_map(pf, np.array([0.2]), np.array([z02]))[0, 0])
    undamped = phase_map(pf.undamped(), np.linspace(0.0, 1.0, 101), np.linspace(10.0, PF_OMEGA_MAX, 141))
    off_axis = float(np.max(np.abs(np.sin(np.radians(undamped)))))
    fine = (
        "gradual with damping, abrupt without" if 10.0 < abs(at_np1) < 170.0 and off_axis < 1e-9 else "not so"
    )
    ch.add(
        "ch2.pf.fine_lines",
        "Figs. 2-3, 2-4",
        "the phase changes gradually near the nodal lines with structural damping (the fine lines) and "
        "abruptly without it",
        "gradual with damping, abrupt without",
        fine,
        _same(fine, "gradual with damping, abrupt without"),
        f"damped phase at NP-1 {at_np1:.2f} deg; undamped, max |sin(phase)| on a 101 x 141 grid "
        f"{off_axis:.1e} (only 0 and 180 deg); rule: 10 < |phase at NP-1| < 170 deg and max |sin| < 1e-9",
    )
    # n = 3: how the regions move; Sec. 2.4.1's statement about x* = 0.6
    r3 = ch.regions["pf3"]
    ch.add(
        "ch2.pf3.regions",
        "Fig. 2-6",
        "with n = 3 the partition is similar at low frequencies (no numbers given)",
        None,
        _fmt_regions(r3),
        "not comparable",
        "the dissertation gives no n = 3 ranges; n = 2: " + _fmt_regions(regions),
    )
    origin = [
        float(
            brentq(
                lambda x, m=m: float(m.shapes(np.array([x]))[:, 0] @ m.undamped_numerators[:, 0]), 0.6, 0.75
            )
        )
        for m in (pf, pf3)
    ]
    z3_02 = imaginary_zero_frequencies(pf3, 0.2)
    ch.add(
        "ch2.pf3.low_frequency",
        "Fig. 2-6",
        "with n = 3 the map's partition is similar to n = 2's at low frequencies (no numbers given)",
        None,
        f"PF-2 at 0.2: {z02:.1f} -> {z3_02[0]:.1f} rad/s; PF-1 through the origin at {origin[0]:.4f} -> "
        f"{origin[1]:.4f}",
        "not comparable",
        "the dissertation says 'similar'; the project's n = 2 -> n = 3 shifts of the low-frequency loci; n "
        f"= 3 adds a locus near the pin at {z3_02[1]:.1f} rad/s (between omega_2 and omega_3)",
    )
    z3 = imaginary_zero_frequencies(pf3, 0.6)
    ch.add(
        "ch2.pf3.imag_zero_0.6",
        "Sec. 2.4.1, Fig. 2-6",
        "with n = 3, G_PF(0.6, s) has imaginary zeros",
        "yes",
        "yes" if len(z3) else "no",
        _same("yes" if len(z3) else "no", "yes"),
        f"imaginary zeros at {', '.join(f'{w:.1f}' for w in z3)} rad/s; but also the real pair "
        + ", ".join(
            f"+-{math.sqrt(p.real):.1f}" for p in _p_roots(pf3, 0.6) if p.real > 0 and abs(p.imag) < 1e-9
        )
        + " rad/s: still non-minimum phase",
    )
    # the more physical model: the rigid rotation about the pin
    rr = ch.regions["pf2_rigid"]
    rplus = _region_containing(rr, 0.2)
    ch.add(
        "ch2.pf.flip_range.rigid",
        "Sec. 2.2, Fig. 2-3 (rigid rotation)",
        "with the rigid rotation about the pin: imaginary zeros and g_PF = +1 for 0 <= x*/L <= 0.507",
        0.507,
        round(rplus.end, 4),
        _agree(rplus.end, "0.507"),
        "the dissertation's numbers come from the elastic-only model (Appendix A "
        "has no rigid mode); with it the regions are " + _fmt_regions(rr),
    )
    z02r = imaginary_zero_frequencies(rigid, 0.2)
    ch.add(
        "ch2.pf.np1.rigid",
        "Sec. 2.4.1 (rigid rotation)",
        "with the rigid rotation: the zero at x*/L = 0.2 near 235.8 rad/s",
        235.8,
        round(float(z02r[-1]), 3),
        _agree(float(z02r[-1]), "235.8"),
        "the rigid mode adds a double pole at 0 and a zero; zeros "
        + ", ".join(f"{w:.1f}" for w in z02r)
        + " rad/s: the dissertation's 235.8 comes from the elastic-only model",
    )
    # the clamped-free beam
    phi1 = eigenfunction("clamped_free", 0, np.linspace(1e-3, 1.0, 2001))
    nodes1 = int(np.count_nonzero(np.diff(np.sign(phi1))))
    ch.add(
        "ch2.cf.mode1_nodes",
        "Sec. 2.1",
        "the first elastic mode of the clamped-free beam has no node",
        0,
        nodes1,
        within(nodes1, 0, abs_=0),
        "sign changes of Phi_CF1 on (0, L]",
    )
    cr = ch.regions["cf2"]
    kinds = sorted({"minimum phase" if r.minimum_phase else "non-minimum phase" for r in cr})
    ch.add(
        "ch2.cf.partition",
        "Sec. 2.2, Fig. 2-7",
        "the clamped-free map (n = 2) is partitioned into minimum and non-minimum phase regions",
        "both",
        "both" if len(kinds) == 2 else kinds[0],
        _same("both" if len(kinds) == 2 else kinds[0], "both"),
        "Appendix B's model, x_1 = 0 (a choice, fig2-07x.png for others); regions "
        + _fmt_regions(cr)
        + "; with the patches' mass and stiffness (fig2-07p.png): "
        + _fmt_regions(ch.regions["cf2_patches"]),
    )
    gap = _node_gap(cf2, 2)
    ch.add(
        "ch2.cf.nodes",
        "Sec. 2.2, Fig. 2-7",
        "the loci CF-1, CF-2 cross the natural-frequency lines at the modes' nodes",
        0.0,
        _residue(gap),
        within(gap, 0.0, abs_=1e-6),
        "largest |x where a zero equals omega_i - node of mode i| (Appendix B's model; its small cross "
        "terms make the nodes those of the model's eigenvectors); rule: <= 1e-6 L",
    )
    for key, fig, loci in (("pf3", "Fig. 2-6", "the loci"), ("cf3", "Fig. 2-8", "CF-1, CF-2")):
        gap3 = _node_gap(ch.models[key], 3)
        ch.add(
            f"ch2.{key}.nodes",
            fig,
            f"with n = 3, {loci} cross the natural-frequency lines omega_1..omega_3 at the modes' nodes",
            0.0,
            _residue(gap3),
            within(gap3, 0.0, abs_=1e-6),
            "largest |x where a zero equals omega_i - node of mode i| over the three modes; rule: <= 1e-6 L",
        )


def _node_gap(model: ModalModel, n_modes: int) -> float:
    """max over the first ``n_modes`` modes and their interior nodes of |x_zero(omega_i) - x_node|,
    x_zero the sensor place near the node where the zero locus crosses omega_i (N(x*, j omega_i) = 0):
    N(x, j omega_i) is proportional to mode i's shape at x, so the loci cross omega_i at its nodes."""
    w2, vecs = np.linalg.eig(model.undamped().stiffness)
    order = np.argsort(w2.real)
    xs = np.linspace(1e-3, 1.0, 4001)
    worst = 0.0
    for col in order[:n_modes]:
        mode = vecs[:, col].real
        at_omega = _num_at(model, math.sqrt(w2[col].real))

        def shape(x: float, mode: np.ndarray = mode) -> float:
            return float(mode @ model.shapes(np.array([x]))[:, 0])

        def numerator(x: float, at_omega: np.ndarray = at_omega) -> float:
            return float(np.real(model.shapes(np.array([x]))[:, 0] @ at_omega))

        for k in np.nonzero(np.diff(np.sign(mode @ model.shapes(xs))))[0]:
            node = brentq(shape, xs[k], xs[k + 1])
            a, b = node - 0.01, node + 0.01
            if numerator(a) * numerator(b) < 0:
                worst = max(worst, abs(brentq(numerator, a, b, xtol=1e-12) - node))
            else:  # no crossing near the node: the loci miss it
                worst = math.inf
    return worst


def _num_at(model: ModalModel, omega: float) -> np.ndarray:
    """n_i(j omega) of the undamped model (the per-coordinate numerators at s = j omega)."""
    nums = model.undamped_numerators
    s = 1j * omega
    return np.array([np.polyval(row[::-1], s) for row in nums])


def _control_claims(ch: Chapter2, pf: ModalModel, pf3: ModalModel, rigid: ModalModel) -> None:
    res = ch.res
    runs = ch.runs
    runs["smc_0.2"] = smc_run(pf, 0.2, +1, res)
    runs["smc_0.6"] = smc_run(pf, 0.6, +1, res)
    runs["smc_0.6_minus"] = smc_run(pf, 0.6, -1, res)
    runs["smc_0.8"] = smc_run(pf, 0.8, +1, res)
    runs["smc_0.8_minus"] = smc_run(pf, 0.8, -1, res)
    for xi in (0.2, 0.6, 0.8):
        runs[f"ad_{xi}"] = ad_run(pf, xi, res)
    g3 = int(np.sign(high_frequency_gain(pf3, 0.6)))
    runs["smc3_0.6"] = smc_run(pf3, 0.6, g3, res)
    runs["smc_rigid_0.2"] = smc_run(rigid, 0.2, +1, res)
    runs["smc_rigid_0.8_minus"] = smc_run(rigid, 0.8, -1, res)
    runs["ad_rigid_0.2"] = ad_run(rigid, 0.2, res)

    def run_verdict(key: str, signal: str = "w") -> tuple[str, float, str]:
        r = runs[key]
        sig = r.w if signal == "w" else np.max(np.abs(r.run.q[list(r.model.elastic)]), axis=0)
        ratio = envelope_ratio(sig, r.run.diverged)
        detail = (
            f"diverged (|q| > 1 m) at t = {r.run.t[-1]:.4f} s"
            if r.run.diverged
            else f"envelope last/first tenth {ratio:.3g}"
        )
        return verdict(ratio), ratio, detail

    for key, fig, text, expect in (
        ("smc_0.2", "Fig. 2-9", "SMC (Eq. 2-20) at x*/L = 0.2 drives w(x*, t) to zero", "stable"),
        ("smc_0.6", "Fig. 2-13", "SMC (Eq. 2-20) at x*/L = 0.6: unstable", "unstable"),
        (
            "smc_0.6_minus",
            "Sec. 2.5",
            "SMC at x*/L = 0.6 is unstable with either sign (no g_PF remedies the non-minimum phase region)",
            "unstable",
        ),
        ("smc_0.8", "Fig. 2-14", "SMC (Eq. 2-20) at x*/L = 0.8: unstable", "unstable"),
        ("smc_0.8_minus", "Fig. 2-15", "SMC with g_PF = -1 (Eq. 2-23) at x*/L = 0.8: stable", "stable"),
        (
            "smc_rigid_0.2",
            "Fig. 2-9 (rigid rotation)",
            "with the rigid rotation: SMC at x*/L = 0.2 drives w(x*, t) to zero",
            "stable",
        ),
        (
            "smc_rigid_0.8_minus",
            "Fig. 2-15 (rigid rotation)",
            "with the rigid rotation: SMC with g_PF = -1 at x*/L = 0.8 is stable",
            "stable",
        ),
    ):
        got, _, detail = run_verdict(key)
        r = runs[key]
        rigid_note = (
            "; the rigid rotation splits the zeros at 0.8 into an imaginary and a real pair: the "
            "dissertation's remedy g_PF = -1 rests on the elastic-only model"
            if key == "smc_rigid_0.8_minus"
            else ""
        )
        ch.add(
            f"ch2.{key.replace('_minus', '.gminus')}",
            fig,
            text,
            expect,
            got,
            _same(got, expect),
            f"w(x*, t): {detail}; C B = {high_frequency_gain(r.model, r.xi):.4g} (the sign g_PF must match), "
            f"G {'minimum' if is_minimum_phase(r.model, r.xi) else 'non-minimum'} phase at x*/L = {r.xi}; "
            "rule: verdict() (stable <= 0.1, unstable > 10 or diverged)" + rigid_note,
        )
    got, _, detail = run_verdict("smc3_0.6")
    ch.add(
        "ch2.smc3_0.6",
        "Sec. 2.4.1, Fig. 2-6",
        "with n = 3 the SMC should theoretically stabilise the beam at x*/L = 0.6 (the imaginary zeros at "
        "a higher frequency)",
        "stable",
        got,
        _same(got, "stable"),
        f"n = 3 plant, g_PF = sign(C B) = {g3:+d}: {detail}; G_PF(0.6, s) keeps a real pair of zeros with n "
        "= 3 (ch2.pf3.imag_zero_0.6), so the sliding surface's zero dynamics are unstable",
    )
    smc = runs["smc_0.2"]
    eo = equal_and_opposite(smc)
    ch.add(
        "ch2.smc_0.2.equal_opposite",
        "Fig. 2-10",
        "SMC at 0.2: Phi_1 q_1 = -Phi_2 q_2 (the modes' parts of w(x*) equal and opposite)",
        0.0,
        round(eo, 6),
        within(eo, 0.0, abs_=0.01),
        "RMS(sum)/RMS(mode 1) over the last quarter; rule: <= 0.01",
    )
    sus = sustained(smc)
    ch.add(
        "ch2.smc_0.2.sustained",
        "Fig. 2-10",
        "SMC at 0.2: the modes' oscillation is sustained (does not die out)",
        1.0,
        round(sus, 4),
        within(sus, 1.0, abs_=0.1),
        "RMS of mode 1's part, last quarter / second quarter; rule: within 0.1 of 1",
    )
    spec = torque_spectrum(smc)
    ch.add(
        "ch2.smc_0.2.torque_peak",
        "Fig. 2-11",
        "the SMC torque's spectrum peaks at omega*_0.2 = 235.8 rad/s",
        235.8,
        round(spec.peak, 3),
        _agree(spec.peak, "235.8"),
        f"Hann-windowed FFT of T over {smc.run.t[-1] - 0.1:.1f} s (bin {spec.bin:.2f} rad/s), peak "
        f"interpolated; it sits on the zero at x*/L = 0.2 ({z02_of(pf):.3f} rad/s); the record's choice: "
        f"from the last {smc.run.t[-1] / 2:.1f} s alone "
        f"{torque_spectrum(smc, skip_s=smc.run.t[-1] / 2).peak:.3f} rad/s; rule: +-0.05 rad/s (a 'peaks at' "
        "frequency, to its printed precision; ch2.ad_0.2.torque_peak's 'smeared around' has the peak's width)",
    )
    for xi, figs in ((0.2, "Figs. 2-16, 2-17"), (0.6, "Fig. 2-19"), (0.8, "Figs. 2-20, 2-21")):
        got, _, detail = run_verdict(f"ad_{xi}", "q")
        ch.add(
            f"ch2.ad_{xi}",
            figs,
            f"active damping at x*/L = {xi}: stable, the modes' vibrations decay",
            "stable",
            got,
            _same(got, "stable"),
            f"max_i |q_i|: {detail}; rule: verdict()",
        )
    ad = runs["ad_0.2"]
    eo_ad = equal_and_opposite(ad)
    ch.add(
        "ch2.ad_0.2.equal_opposite",
        "Fig. 2-17",
        "active damping at 0.2: the modes' parts of w(x*) decay equal in magnitude and opposite in sign",
        0.0,
        round(eo_ad, 4),
        within(eo_ad, 0.0, abs_=0.01),
        "RMS(sum)/RMS(mode 1) over the last quarter; both parts carry the closed loop's slow real mode with "
        "the same sign (ch2.ad_0.2.oscillation_opposite); rule: <= 0.01 (as for the SMC)",
    )
    osc = oscillation_opposition(pf, TABLE_2_2_ACTIVE_DAMPING, 0.2)
    poles = active_damping_poles(pf, TABLE_2_2_ACTIVE_DAMPING)
    slow_real = float(max(z.real for z in poles if abs(z.imag) < 1e-9))
    kb, phi02 = TABLE_2_2_ACTIVE_DAMPING.k_bar, pf.shapes(np.array([0.2]))[:, 0]
    ch.add(
        "ch2.ad_0.2.oscillation_opposite",
        "Fig. 2-17",
        "active damping at 0.2: the modes' oscillations are equal in magnitude and opposite in sign",
        0.0,
        round(osc, 4),
        within(osc, 0.0, abs_=0.01),
        "|Phi_1 v_1 + Phi_2 v_2| / |Phi_1 v_1| for the closed loop's oscillatory eigenvector v (the ~235 "
        f"rad/s mode); the full parts also carry the slow real mode ({slow_real:.2f} 1/s, same sign in "
        f"both, ch2.ad_0.2.equal_opposite); Table 2-2's K_bar_1 / K_bar_2 = {kb[0] / kb[1]:.4f} against "
        f"Phi_1(0.2) / Phi_2(0.2) = {phi02[0] / phi02[1]:.4f}: the gains are nearly, not exactly, the mode "
        "shapes at 0.2; rule: <= 0.01",
    )
    spec_ad = torque_spectrum(ad)
    ch.add(
        "ch2.ad_0.2.torque_peak",
        "Fig. 2-18",
        "the active-damping torque's spectrum is smeared around 235.8 rad/s",
        235.8,
        round(spec_ad.peak, 3),
        within(spec_ad.peak, 235.8, abs_=spec_ad.half_width),
        f"peak {spec_ad.peak:.2f} rad/s, half -3 dB width {spec_ad.half_width:.2f} rad/s (the 'smearing'); "
        "rule: 235.8 inside the peak's half width (Fig. 2-18's spectrum is 'smeared around' it; the SMC's "
        "'peaks at', ch2.smc_0.2.torque_peak, is held to +-0.05 rad/s)",
    )
    dc_ratio = float(spec_ad.magnitude[0] / np.interp(spec_ad.peak, spec_ad.omega, spec_ad.magnitude))
    dc = "DC above the peak" if dc_ratio > 1.0 else "DC below the peak"
    ch.add(
        "ch2.ad_0.2.torque_dc",
        "Fig. 2-18",
        "the active-damping torque decays, hence a large DC component in its spectrum",
        "DC above the peak",
        dc,
        _same(dc, "DC above the peak"),
        f"|T(0)| / |T(j omega_peak)| = {dc_ratio:.2f} (the slow real mode, {slow_real:.2f} 1/s); rule: the "
        "DC line above the 235 rad/s peak",
    )
    r = runs["ad_rigid_0.2"]
    elastic_ratio = envelope_ratio(np.max(np.abs(r.run.q[list(r.model.elastic)]), axis=0), r.run.diverged)
    turn_rate = float(r.run.q_dot[0, -1])
    impulse = float(np.trapezoid(r.run.u, r.run.t))  # the torque's impulse: the beam's angular momentum
    w_got = verdict(envelope_ratio(r.w, r.run.diverged))
    ch.add(
        "ch2.ad_0.2.rigid",
        "Figs. 2-16, 2-17 (rigid rotation)",
        "with the rigid rotation: active damping at 0.2 brings w(x*, t) to rest",
        "stable",
        w_got,
        _same(w_got, "stable"),
        f"the elastic modes decay (envelope ratio {elastic_ratio:.3g}) but Eq. 2-24 does not act on the "
        f"rotation: the torque's impulse ({impulse:.3g} N m s) leaves the beam turning at {turn_rate:.3g} "
        "rad/s, so w(x*) = x* theta + ... drifts; the dissertation's runs use the elastic-only model",
    )
    _sampled_claims(ch, pf)


SAMPLED = (  # (run key, claim id, x*/L, law, g_PF, figure, what)
    ("smc_0.2", "ch2.smc_0.2", 0.2, "smc", +1, "Fig. 2-9", "SMC (Eq. 2-20) at x*/L = 0.2"),
    ("smc_0.8_minus", "ch2.smc_0.8.gminus", 0.8, "smc", -1, "Fig. 2-15", "SMC with g_PF = -1 at x*/L = 0.8"),
    ("ad_0.2", "ch2.ad_0.2", 0.2, "ad", +1, "Figs. 2-16, 2-17", "active damping at x*/L = 0.2"),
)
SAMPLE_RATES_HZ = (1000.0, 10000.0)


def _sampled_claims(ch: Chapter2, pf: ModalModel) -> None:
    """The project's own rows: the stable runs of Figs. 2-9, 2-15, 2-16 as a rig would run them
    (``Rig``), each beside the zero-order hold alone; the dissertation's verdicts are continuous-time."""
    t0 = time.perf_counter()
    fastest = float(min(active_damping_poles(pf, TABLE_2_2_ACTIVE_DAMPING).real))
    for key, base, xi, law, sign, fig, what in SAMPLED:
        for rate in SAMPLE_RATES_HZ:
            runs = {
                ideal: sampled_run(pf, xi, law, Rig(rate, ideal=ideal), sign, ch.res.run_s)
                for ideal in (False, True)
            }
            ch.sampled[f"{key}_{rate:.0f}"] = runs[False]

            def judged(r: SampledRun) -> tuple[str, float]:
                sig = r.w if law == "smc" else np.max(np.abs(r.q), axis=0)
                ratio = envelope_ratio(sig, r.diverged)
                return verdict(ratio), ratio

            def torque(r: SampledRun) -> str:
                if r.diverged:
                    return f"diverged (|q| > 1 m) at t = {r.t[-1] + 1 / rate:.4f} s"
                last = r.u[r.t >= r.t[-1] - 1.0]
                return (
                    f"envelope ratio {judged(r)[1]:.3g}, |T| peak {np.max(np.abs(r.u)):.3g} N m, RMS over "
                    f"the last second {np.sqrt(np.mean(last**2)):.3g} N m"
                )

            got, _ = judged(runs[False])
            real = runs[False]
            at_limit = float(np.mean(np.abs(real.u) >= Rig(rate).torque_limit_nm * (1 - 1e-12)))
            tail = real.w[-max(len(real.w) // 10, 1) :]
            khz = f"{rate / 1000:.0f}khz"
            continuous = ch.runs[key].run.u
            ch.add(
                f"{base}.sampled_{khz}",
                f"{fig} (sampled, {rate / 1000:.0f} kHz)",
                f"{what} as a rig would run it (stepped at {rate / 1000:.0f} kHz, torque held, |T| <= "
                f"{Rig(rate).torque_limit_nm:g} N m, w from a noisy quantised laser sensor): stable",
                "stable",
                got,
                _same(got, "stable"),
                f"the project's own row (Rig): {torque(real)}, {at_limit:.0%} of the samples at the limit, "
                f"max |w(x*)| over the last tenth {np.max(np.abs(tail)) * 1e3:.3g} mm"
                + ("" if law == "smc" else " (q_i' from a Kalman filter on the plant's own model)")
                + "; the zero-order hold alone (exact "
                + ("w, w'" if law == "smc" else "q'")
                + f" at the samples, no limit): {judged(runs[True])[0]}, {torque(runs[True])}"
                + (
                    ""
                    if law == "smc"
                    else f" (Eq. 2-25's fastest pole, {fastest:.0f} 1/s, is beyond any 1-10 kHz loop; the "
                    "torque limit is what keeps the sampled loop from diverging)"
                )
                + "; the "
                f"continuous run ({base}): |T| peak {np.max(np.abs(continuous)):.3g} N m; rule: verdict() "
                "on " + ("w(x*, t_k)" if law == "smc" else "max_i |q_i(t_k)|") + "; the dissertation's runs "
                "are continuous, noiseless and unlimited",
            )
    ch.timings_s["sampled runs"] = time.perf_counter() - t0


def z02_of(model: ModalModel) -> float:
    return float(imaginary_zero_frequencies(model, 0.2)[0])


# ------------------------------------------------------------------------------ figures and entry point
def reproduce(out_dir: Path, quick: bool = False) -> ChapterResult:
    """Compute Chapter 2's claims and write its figures (PNGs) into ``out_dir``; ``quick``: coarse
    maps (the claims are the same)."""
    resolution = QUICK if quick else FULL
    from hil.reproduce import chapter2_figures  # matplotlib only when drawing

    start = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    ch = build(resolution)
    t_fig = time.perf_counter()
    figures, timings = chapter2_figures.draw_all(ch, out_dir)
    ch.timings_s.update(timings)
    ch.timings_s["all figures"] = time.perf_counter() - t_fig
    notes = list(ch.notes)
    notes.append(
        f"Maps: {resolution.map_points_x} sensor places x {resolution.map_points_omega} frequencies each; "
        + ", ".join(f"{k} {v:.2f} s" for k, v in ch.timings_s.items())
        + "."
    )
    return ChapterResult(CHAPTER, ch.claims, figures, notes, time.perf_counter() - start)
