"""The flexible third link of Chapter 3's spherical robot: the plant the observers were validated on.

A reduced model (Sec. 3.1-3.2) of the protruding part of the third link, of length
l(t) = 2 r(t), clamped at the end of the second link and carrying the payload at its
tip.  Out-of-plane (vertical) deflection u(z, t) = sum_i Phi_i(z) q_i(t) (Eq. 3-10,
q_1, q_2) and in-plane deflection v(z, t) = sum_i Phi_i(z) q_{i+2}(t) (Eq. 3-11, q_3,
q_4), with Phi_i the clamped-free beam eigenfunctions of the current length (Young and
Felgar 1949), normalised so that int_0^l Phi_i^2 dz = l (Phi_i(l) = +-2).  The assumed-
modes method (Meirovitch 1967) on Table 3-1's data gives, per plane,

    M(l) q'' + C q' + K(l) q = Q,
    M = rho A l I + m_p Phi(l) Phi(l)^T,   K = (EI / l^3) diag(beta_1^4, beta_2^4),
    C = diag(c_33, c_44) (out of plane), diag(c_55, c_66) (in plane)   (Eq. 3-13)

with Q = -g (rho A int Phi dz + m_p Phi(l)) out of plane (gravity: the sag) and
Q = -(rho A int Phi (rho_0 + z) dz + m_p Phi(l) (rho_0 + l)) theta_1''
    -(rho A int Phi dz + m_p Phi(l)) 2 l' theta_1'           in plane
(the tangential acceleration of the link's points as the arm turns about k_1, rho_0 =
L_2 the radius of the clamp, and the Coriolis term of the sliding link).  This gives
the natural frequencies the dissertation quotes (Sec. 3.5: 2.38 / 25.96 Hz at
l = 0.9 m, 4.40 / 55.78 Hz at 0.61 m) and the static sag of Eq. 3-37 (q_1 = -0.0238 at
l = 0.9 m).  Left out (the reduced model): the terms of l' in the modal equations
other than the Coriolis force, the centrifugal stiffening (theta_1' ~ 0.4 rad/s against
w_1 >= 15 rad/s), the payload's rotary inertia, and the feedback of the flexible motion
on the rigid joints.

The rigid joints follow the maneuver of Fig. 3-13 exactly: the end-effector along the
straight line x_0 = 1.19 m from A (1.19, 0, 0) to B (1.19, 0.879, 0), to C (1.19,
-0.879, 0) and back to A, by inverse kinematics theta_1 = atan2(y, 1.19),
l = sqrt(1.19^2 + y^2) - L_2, with a quintic time scaling of y on each leg; it starts
from the arm's state of Eq. 3-36 (theta_1 = 9.4 deg, r = 0.315 m) with a joint-space
quintic to A.  Here the joints are prescribed; the arm driven by the rigid-body
sliding-mode controller of Sec. 3.4, with the flexible motion acting back on the joints, is
``hil.sim.arm`` (it uses these mode shapes and ``measure``).  ``free`` is the first data set
of Sec. 3.5: controller off, link fully protruded, released from Eq. 3-34's initial
deflection.  ``impulse`` is the first experiment of Sec. 3.7: the link fully protruded at
rest on its static deflection (Eq. 3-37) and hit by a vertical half-sine force at the tip
(``tip_force``; its size, length and time are chosen, the dissertation gives none).

Measurement (Eq. 3-15).  Two strain gauges per plane at fixed points of the link,
``gauge_from_tip_m`` from the tip, read the surface strain eps = R_3 u''(z) (plus
white noise, optionally a 4th-order Butterworth low-pass as in Sec. 3.6); the measured
modal coordinates are Eq. 3-15 written for the strains,
    q_m = [Phi_1''(z_a) Phi_2''(z_a); Phi_1''(z_b) Phi_2''(z_b)]^-1 (eps_a, eps_b) / R_3,
with the mode shapes of the current length (known from the prismatic joint's encoder).
``measurement = "tip_load"`` is the dissertation's own description instead: one gauge
per plane gives the equivalent concentrated tip load P = EI u''(z_a) / (l - z_a), whose
static deflection u(z) = P z^2 (3 l - z) / (6 EI) at L_m1 = l/2, L_m2 = l goes through
Eq. 3-15 as written; with one strain per plane q_2m is then a fixed multiple of q_1m.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq
from scipy.signal import butter, sosfilt

LinkScenario = Literal["free", "maneuver", "impulse"]


def check_fields(obj: Any, owner: str) -> None:
    """Enforce the ``metadata={"range": (lo, hi)}`` of a parameter dataclass's fields (on each element of a
    tuple); ``None`` passes where the field allows it.  A bad value raises ``ValueError`` naming the field."""
    for f in fields(obj):
        rng = f.metadata.get("range")
        if rng is None:
            continue
        value = getattr(obj, f.name)
        if value is None:
            continue
        lo, hi = rng
        for v in value if isinstance(value, tuple) else (value,):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{owner}.{f.name}: expected a finite number, got {v!r}")
            if v < lo or v > hi:
                raise ValueError(f"{owner}.{f.name}: {v!r} is outside the allowed range [{lo}, {hi}]")


@dataclass(frozen=True, slots=True)
class LinkParams:
    """Table 3-1 (robot arm data and material properties) and the measurement chain.

    Checked on construction (``ValueError`` naming the field): every ``range`` below, the gauges inside the
    protruded link and apart, the filter below the Nyquist frequency; ``simulate`` / ``measure`` check the
    gauges against the run's shortest length and ``sample_hz`` against the run."""

    g: float = field(default=9.81, metadata={"range": (0.0, 100.0)})
    second_link_m: float = field(default=0.58, metadata={"range": (1e-3, 100.0)})  # L_2: the clamp's radius from k_1
    third_link_m: float = field(default=0.93, metadata={"range": (1e-3, 100.0)})  # L_3
    radius_m: float = field(default=0.003175, metadata={"range": (1e-6, 1.0)})  # R_3
    max_protrusion_m: float = field(default=0.9, metadata={"range": (1e-3, 100.0)})  # 2 r_max
    youngs_modulus_pa: float = field(default=68.95e9, metadata={"range": (1e3, 1e13)})
    density_kg_m3: float = field(default=2712.68, metadata={"range": (1e-3, 1e5)})
    payload_kg: float = field(default=0.083, metadata={"range": (0.0, 1e3)})
    damping: tuple[float, float, float, float] = field(default=(0.1, 1.0, 0.1, 1.0),
                                                       metadata={"range": (0.0, 1e4)})  # c_33 .. c_66, N s
    # Measurement: gauges at fixed points of the link, measured from its tip (must stay protruded).
    gauge_from_tip_m: tuple[float, float] = field(default=(0.6, 0.3), metadata={"range": (0.0, 100.0)})
    strain_noise: float = field(default=5e-7, metadata={"range": (0.0, 1.0)})  # RMS, strain
    strain_filter_hz: float | None = field(default=None, metadata={"range": (1e-3, 5e5)})  # Sec. 3.6: 40 Hz
    measurement: Literal["two_gauges", "tip_load"] = "two_gauges"
    sample_hz: float = field(default=10000.0, metadata={"range": (100.0, 1e6)})
    # The maneuver of Fig. 3-13 (leg durations, s) and the start of Eq. 3-36.
    leg_s: tuple[float, float, float] = field(default=(3.0, 6.0, 3.0), metadata={"range": (1e-3, 1e4)})
    to_start_s: float = field(default=1.0, metadata={"range": (1e-3, 1e4)})
    dwell_s: float = field(default=0.5, metadata={"range": (0.0, 1e4)})
    line_x_m: float = field(default=1.19, metadata={"range": (1e-3, 100.0)})
    line_y_m: float = field(default=0.879, metadata={"range": (0.0, 100.0)})
    # ``impulse`` (Sec. 3.7, Eq. 3-37): a vertical half-sine force at the tip; none of it is in the
    # dissertation (chosen: a tap of 0.05 N s over 2 ms, downwards, 0.2 s after the observers start).
    impulse_ns: float = field(default=0.05, metadata={"range": (-100.0, 100.0)})
    impulse_ms: float = field(default=2.0, metadata={"range": (1e-3, 1e4)})
    impulse_at_s: float = field(default=0.2, metadata={"range": (0.0, 1e4)})
    # A richer truth than the observers' model (docs/chapter3.md, "Observation spillover"), off by default:
    # ``truth_modes = 3`` adds the third clamped-free mode per plane to the truth (``free`` and ``impulse``
    # scenarios and the reduced model's ``maneuver``; Eq. 3-15 and the observers stay on two modes), with
    # modal damping ``third_mode_damping`` (out of plane, in plane; N s, the default gives it the damping ratio
    # of the second mode, ``THIRD_MODE_DAMPING``); a constant offset per gauge (out of plane a, b; in plane a,
    # b; strain); an ADC of ``adc_bits`` over +-``adc_full_scale_strain`` (None: the strain read exactly),
    # reading strain + offset + noise, before the (digital) filter of Sec. 3.6.
    truth_modes: int = field(default=2, metadata={"range": (2, 3)})
    third_mode_damping: tuple[float, float] = field(default=(2.36, 2.36), metadata={"range": (0.0, 1e4)})
    gauge_bias_strain: tuple[float, float, float, float] = field(default=(0.0, 0.0, 0.0, 0.0),
                                                                 metadata={"range": (-1.0, 1.0)})
    adc_bits: int | None = field(default=None, metadata={"range": (2, 32)})
    adc_full_scale_strain: float = field(default=2e-3, metadata={"range": (1e-9, 1.0)})

    def __post_init__(self) -> None:
        check_fields(self, "LinkParams")
        if not isinstance(self.truth_modes, int) or self.truth_modes not in (2, 3):
            raise ValueError(f"LinkParams.truth_modes: 2 or 3, got {self.truth_modes!r}")
        if self.adc_bits is not None and (isinstance(self.adc_bits, bool) or not isinstance(self.adc_bits, int)):
            raise ValueError(f"LinkParams.adc_bits: an integer or None, got {self.adc_bits!r}")
        if self.measurement not in ("two_gauges", "tip_load"):
            raise ValueError(f"LinkParams.measurement: 'two_gauges' or 'tip_load', got {self.measurement!r}")
        for d in self.gauge_from_tip_m:
            if not 0.0 < d < self.max_protrusion_m:
                raise ValueError(f"LinkParams.gauge_from_tip_m: a gauge {d!r} m from the tip is not on the protruded "
                                 f"link (0 < d < max_protrusion_m = {self.max_protrusion_m} m)")
        a, b = self.gauge_from_tip_m
        if abs(a - b) < 1e-3:
            raise ValueError(f"LinkParams.gauge_from_tip_m: the two gauges ({a!r}, {b!r} m from the tip) are at one "
                             "place; Eq. 3-15 needs two distinct strains per plane (at least 1 mm apart)")
        if self.strain_filter_hz is not None and self.strain_filter_hz >= self.sample_hz / 2.0:
            raise ValueError(f"LinkParams.strain_filter_hz: {self.strain_filter_hz!r} Hz is not below the Nyquist "
                             f"frequency of sample_hz = {self.sample_hz!r} Hz")
        if self.third_link_m < self.max_protrusion_m:
            raise ValueError(f"LinkParams.max_protrusion_m: {self.max_protrusion_m!r} m is longer than the third "
                             f"link (third_link_m = {self.third_link_m!r} m)")

    @property
    def ei(self) -> float:
        return self.youngs_modulus_pa * math.pi * self.radius_m**4 / 4.0

    @property
    def rho_a(self) -> float:
        return self.density_kg_m3 * math.pi * self.radius_m**2


# ------------------------------------------------------------------ mode shapes
def _beta() -> tuple[float, float, float]:
    """beta_i l of the clamped-free beam: cos(b) cosh(b) + 1 = 0 (the first three roots)."""
    f = lambda b: math.cos(b) * math.cosh(b) + 1.0  # noqa: E731
    return brentq(f, 1.0, 2.5), brentq(f, 4.0, 5.5), brentq(f, 7.0, 8.5)


BETA3 = _beta()  # with the third mode: the spillover truth (``LinkParams.truth_modes = 3``)
BETA = BETA3[:2]  # the model's two modes per plane


def mode_shape(i: int, xi: np.ndarray | float, derivative: int = 0) -> np.ndarray | float:
    """phi_i(xi) (or its 1st or 2nd derivative in xi) of the clamped-free beam, xi = z / l; Phi_i(z) = phi_i(z/l)."""
    b = BETA3[i]
    sig = (math.cosh(b) + math.cos(b)) / (math.sinh(b) + math.sin(b))
    x = b * np.asarray(xi, dtype=float)
    if derivative == 0:
        return np.cosh(x) - np.cos(x) - sig * (np.sinh(x) - np.sin(x))
    if derivative == 1:
        return b * (np.sinh(x) + np.sin(x) - sig * (np.cosh(x) - np.cos(x)))
    if derivative == 2:
        return b * b * (np.cosh(x) + np.cos(x) - sig * (np.sinh(x) + np.sin(x)))
    raise ValueError("derivative must be 0, 1 or 2")


def _integrals(n: int = 20001, modes: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """int_0^1 phi_i dxi and int_0^1 xi phi_i dxi."""
    xi = np.linspace(0.0, 1.0, n)
    a = np.array([np.trapezoid(mode_shape(i, xi), xi) for i in range(modes)])
    b = np.array([np.trapezoid(xi * mode_shape(i, xi), xi) for i in range(modes)])
    return a, b


_A, _B = _integrals()
_TIP = np.array([float(mode_shape(0, 1.0)), float(mode_shape(1, 1.0))])
_A3, _B3 = _integrals(modes=3)
_TIP3 = np.array([float(mode_shape(i, 1.0)) for i in range(3)])


def _shape_data(modes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """int phi_i, int xi phi_i, phi_i(1) and beta_i^4 of the first ``modes`` modes."""
    if modes == 2:
        return _A, _B, _TIP, np.array([BETA[0] ** 4, BETA[1] ** 4])
    return _A3, _B3, _TIP3, np.array([b**4 for b in BETA3])


def modal_matrices(p: LinkParams, length: float, modes: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """M(l), K(l) of one plane (the assumed-modes method, module docstring), with 2 or 3 modes."""
    _, _, tip, b4 = _shape_data(modes)
    m = p.rho_a * length * np.eye(modes) + p.payload_kg * np.outer(tip, tip)
    k = p.ei / length**3 * np.diag(b4)
    return m, k


def natural_frequencies_hz(p: LinkParams, length: float, modes: int = 2) -> tuple[float, ...]:
    m, k = modal_matrices(p, length, modes)
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
    return tuple(float(math.sqrt(w) / (2 * math.pi)) for w in w2)


def damping_ratios(p: LinkParams, length: float, modes: int = 2) -> tuple[float, ...]:
    """zeta of the link's true modes (out of plane), in the order of their frequencies: -Re(s) / |s| of the
    poles of M q'' + C q' + K q = 0."""
    m, k = modal_matrices(p, length, modes)
    c = np.diag([*p.damping[:2], p.third_mode_damping[0]][:modes])
    a = np.block([[np.zeros((modes, modes)), np.eye(modes)],
                  [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    s = np.linalg.eigvals(a)
    s = s[s.imag > 0]
    s = s[np.argsort(np.abs(s))]
    return tuple(float(-v.real / abs(v)) for v in s)


def static_deflection(p: LinkParams, length: float, modes: int = 2) -> np.ndarray:
    """(q_1, q_2) (or q_1..q_3) of the sag under gravity (Eq. 3-37's initial state is this at l = 0.9 m)."""
    _, k = modal_matrices(p, length, modes)
    return np.linalg.solve(k, _gravity_force(p, length, modes))


def _gravity_force(p: LinkParams, length: float, modes: int = 2) -> np.ndarray:
    a, _, tip, _ = _shape_data(modes)
    return -p.g * (p.rho_a * length * a + p.payload_kg * tip)


# ------------------------------------------------------------------- the maneuver
def _quintic(s: float) -> tuple[float, float, float]:
    """10 s^3 - 15 s^4 + 6 s^5 and its first two derivatives in s, s in [0, 1]."""
    s = min(max(s, 0.0), 1.0)
    return (s**3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2, 60 * s * (1 - s) * (1 - 2 * s))


@dataclass(frozen=True, slots=True)
class JointState:
    theta: float
    theta_d: float
    theta_dd: float
    length: float  # l = 2 r
    length_d: float
    length_dd: float


class Maneuver:
    """theta_1(t), l(t) of Fig. 3-13's A-B-C-A path (from Eq. 3-36's start), or fixed (``free``)."""

    def __init__(self, p: LinkParams, scenario: LinkScenario) -> None:
        self.p = p
        self.scenario = scenario
        legs = [(0.0, p.line_y_m), (p.line_y_m, -p.line_y_m), (-p.line_y_m, 0.0)]
        self.legs: list[tuple[float, float, float, float]] = []  # (t0, duration, y0, y1)
        t = p.to_start_s
        for (y0, y1), dur in zip(legs, p.leg_s):
            t += p.dwell_s
            self.legs.append((t, dur, y0, y1))
            t += dur
        self.duration = t + p.dwell_s

    def start(self) -> JointState:
        if self.scenario in ("free", "impulse"):
            return JointState(0.0, 0.0, 0.0, self.p.max_protrusion_m, 0.0, 0.0)
        return JointState(math.radians(9.4), 0.0, 0.0, 2 * 0.315, 0.0, 0.0)  # Eq. 3-36

    def at(self, t: float) -> JointState:
        p = self.p
        if self.scenario in ("free", "impulse"):
            return self.start()
        a_len = p.line_x_m - p.second_link_m  # l at A
        if t < p.to_start_s:  # joint-space quintic from Eq. 3-36's state to A
            s0 = self.start()
            h, hd, hdd = _quintic(t / p.to_start_s)
            T = p.to_start_s
            dth, dl = 0.0 - s0.theta, a_len - s0.length
            return JointState(s0.theta + dth * h, dth * hd / T, dth * hdd / T**2,
                              s0.length + dl * h, dl * hd / T, dl * hdd / T**2)
        y, yd, ydd = 0.0, 0.0, 0.0
        for t0, dur, y0, y1 in self.legs:
            if t >= t0:
                h, hd, hdd = _quintic((t - t0) / dur)
                y, yd, ydd = y0 + (y1 - y0) * h, (y1 - y0) * hd / dur, (y1 - y0) * hdd / dur**2
                if t >= t0 + dur:
                    yd = ydd = 0.0
        x0 = p.line_x_m
        r2 = x0 * x0 + y * y
        rho = math.sqrt(r2)
        theta = math.atan2(y, x0)
        theta_d = x0 * yd / r2
        theta_dd = x0 * (ydd * r2 - 2.0 * y * yd * yd) / (r2 * r2)
        length = rho - p.second_link_m
        length_d = y * yd / rho
        length_dd = (yd * yd + y * ydd) / rho - (y * yd) ** 2 / rho**3
        return JointState(theta, theta_d, theta_dd, length, length_d, length_dd)


# ---------------------------------------------------------------------- the run
@dataclass
class LinkRun:
    """A simulated run sampled at ``sample_hz``: truth, what the observers measure, the joints."""

    t: np.ndarray  # (n,)
    q: np.ndarray  # (n, 4) true q_1..q_4
    q_dot: np.ndarray  # (n, 4)
    q_measured: np.ndarray  # (n, 4) q_1m..q_4m (Eq. 3-15)
    length: np.ndarray  # (n,) l = 2 r
    theta: np.ndarray  # (n,)
    q_third: np.ndarray | None = None  # (n, 2) the third mode out of plane, in plane (``truth_modes = 3``)
    q_dot_third: np.ndarray | None = None


def initial_state(scenario: LinkScenario, p: LinkParams | None = None) -> np.ndarray:
    """(q_1..q_4, q_1'..q_4') at t = 0: Eq. 3-34 (free), Eq. 3-36 (maneuver) or Eq. 3-37 (impulse: the
    static deflection of the fully protruded link, computed from ``p``)."""
    q = np.zeros(8)
    if scenario == "impulse":
        q[:2] = static_deflection(p or LinkParams(), (p or LinkParams()).max_protrusion_m)
        return q
    q[0] = 0.02
    if scenario == "free":
        q[1] = -0.005
    return q


def initial_state_3(scenario: LinkScenario, p: LinkParams) -> np.ndarray:
    """The same with the third mode (``truth_modes = 3``; x = (q_1, q_2, q_5, q_3, q_4, q_6, rates), q_5, q_6 the
    third mode out of plane and in plane): Eqs. 3-34, 3-36 say nothing of it, so q_5 = q_6 = 0 there (released
    off its sag, the third mode rings); ``impulse`` starts on the three-mode static deflection."""
    x = np.zeros(12)
    if scenario == "impulse":
        x[:3] = static_deflection(p, p.max_protrusion_m, 3)
        return x
    x[0] = 0.02
    if scenario == "free":
        x[1] = -0.005
    return x


def tip_force(p: LinkParams, t: float) -> float:
    """The ``impulse`` scenario's vertical force at the tip (N, + up): a half sine of area -impulse_ns."""
    tau = p.impulse_ms / 1000.0
    s = (t - p.impulse_at_s) / tau
    if not 0.0 <= s <= 1.0:
        return 0.0
    return -p.impulse_ns * math.pi / (2.0 * tau) * math.sin(math.pi * s)


def _rhs_factory(p: LinkParams, man: Maneuver) -> Callable[[float, np.ndarray], list[float]]:
    """The modal equations of both planes as x' = f(t, x), x = (q_1..q_4, q_1'..q_4'), in floats.

    M^-1 by Sherman-Morrison: M = a I + m_p t t^T  ->  M^-1 = (I - m_p t t^T / (a + m_p t.t)) / a."""
    c1, c2, c3, c4 = p.damping
    t1, t2 = float(_TIP[0]), float(_TIP[1])
    a1, a2 = float(_A[0]), float(_A[1])
    b1, b2 = float(_B[0]), float(_B[1])
    k1, k2 = p.ei * BETA[0] ** 4, p.ei * BETA[1] ** 4
    mp, ra, g, rho0 = p.payload_kg, p.rho_a, p.g, p.second_link_m
    tt = t1 * t1 + t2 * t2
    pulse = man.scenario == "impulse"

    def rhs(t: float, x: np.ndarray) -> list[float]:
        js = man.at(t)
        ell = js.length
        am = ra * ell
        kk = 1.0 / ell**3
        q1, q2, q3, q4, v1, v2, v3, v4 = (float(e) for e in x)
        # out of plane: gravity
        f1 = -g * (am * a1 + mp * t1) - c1 * v1 - k1 * kk * q1
        f2 = -g * (am * a2 + mp * t2) - c2 * v2 - k2 * kk * q2
        if pulse:  # the generalized forces of a tip load P: Phi_i(l) P
            tip_p = tip_force(p, t)
            f1 += t1 * tip_p
            f2 += t2 * tip_p
        # in plane: the tangential acceleration of the turning arm and the Coriolis force of the sliding link
        tip_r = mp * (rho0 + ell)
        p1_1 = ra * (rho0 * ell * a1 + ell * ell * b1) + tip_r * t1
        p1_2 = ra * (rho0 * ell * a2 + ell * ell * b2) + tip_r * t2
        cor = 2.0 * js.length_d * js.theta_d
        f3 = -p1_1 * js.theta_dd - (am * a1 + mp * t1) * cor - c3 * v3 - k1 * kk * q3
        f4 = -p1_2 * js.theta_dd - (am * a2 + mp * t2) * cor - c4 * v4 - k2 * kk * q4
        w = mp / (am + mp * tt)
        d_out = w * (t1 * f1 + t2 * f2)
        d_in = w * (t1 * f3 + t2 * f4)
        return [v1, v2, v3, v4, (f1 - t1 * d_out) / am, (f2 - t2 * d_out) / am, (f3 - t1 * d_in) / am,
                (f4 - t2 * d_in) / am]

    return rhs


def _rhs_modes(p: LinkParams, man: Maneuver, modes: int) -> Callable[[float, np.ndarray], np.ndarray]:
    """The modal equations of both planes with ``modes`` modes per plane (numpy; the same terms as
    ``_rhs_factory``), x = (out-of-plane q, in-plane q, their rates); the third mode's damping is
    ``third_mode_damping``."""
    a, b, tip, b4 = _shape_data(modes)
    c_out = np.array([p.damping[0], p.damping[1], p.third_mode_damping[0]][:modes])
    c_in = np.array([p.damping[2], p.damping[3], p.third_mode_damping[1]][:modes])
    mp, ra, g, rho0 = p.payload_kg, p.rho_a, p.g, p.second_link_m
    tt = float(tip @ tip)
    pulse = man.scenario == "impulse"
    n = modes

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        js = man.at(t)
        ell = js.length
        am = ra * ell
        kq = p.ei / ell**3 * b4
        qo, qi, vo, vi = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
        gen = am * a + mp * tip
        fo = -g * gen - c_out * vo - kq * qo
        if pulse:
            fo = fo + tip * tip_force(p, t)
        p1 = ra * (rho0 * ell * a + ell * ell * b) + mp * (rho0 + ell) * tip
        fi = -p1 * js.theta_dd - gen * (2.0 * js.length_d * js.theta_d) - c_in * vi - kq * qi
        w = mp / (am + mp * tt)
        return np.concatenate([vo, vi, (fo - tip * (w * (tip @ fo))) / am, (fi - tip * (w * (tip @ fi))) / am])

    return rhs


def curvature_matrices(p: LinkParams, length: np.ndarray) -> np.ndarray:
    """d^2 Phi_i / dz^2 at the two gauges for each length: (n, 2, 2), rows gauge a, b; columns mode 1, 2."""
    length = np.asarray(length, dtype=float)
    c = np.empty(length.shape + (2, 2))
    for row, d in enumerate(p.gauge_from_tip_m):
        xi = 1.0 - d / length
        for i in range(2):
            c[..., row, i] = mode_shape(i, xi, 2) / length**2
    return c


def third_mode_curvatures(p: LinkParams, length: np.ndarray) -> np.ndarray:
    """d^2 Phi_3 / dz^2 at the two gauges for each length: (n, 2)."""
    length = np.asarray(length, dtype=float)
    return np.stack([mode_shape(2, 1.0 - d / length, 2) / length**2 for d in p.gauge_from_tip_m], axis=-1)


def check_gauges(p: LinkParams, length: np.ndarray) -> None:
    """A clear ``ValueError`` (naming ``gauge_from_tip_m``) when a gauge is inside the second link at some
    sample, or the two gauges do not tell the two modes apart at some length (Eq. 3-15's matrix singular)."""
    length = np.asarray(length, dtype=float)
    l_min = float(np.min(length))
    for d in p.gauge_from_tip_m:
        if d >= l_min:
            raise ValueError(f"LinkParams.gauge_from_tip_m: a gauge {d!r} m from the tip is inside the second link "
                             f"when the link is protruded by {l_min:.4f} m (the run's shortest length)")
    if p.measurement == "two_gauges":
        c = curvature_matrices(p, np.array([l_min, float(np.max(length))]))
        if np.max(np.linalg.cond(c)) > 1e8:
            raise ValueError(f"LinkParams.gauge_from_tip_m: gauges {p.gauge_from_tip_m} m from the tip do not separate "
                             "the two modes (Eq. 3-15's curvature matrix is singular)")


def adc(p: LinkParams, eps: np.ndarray) -> np.ndarray:
    """The ADC: ``adc_bits`` over +-``adc_full_scale_strain`` (mid-tread, saturating); identity if ``adc_bits`` is
    None."""
    if p.adc_bits is None:
        return eps
    lsb = 2.0 * p.adc_full_scale_strain / 2**p.adc_bits
    code = np.clip(np.round(eps / lsb), -(2 ** (p.adc_bits - 1)), 2 ** (p.adc_bits - 1) - 1)
    return code * lsb


def measure(p: LinkParams, q: np.ndarray, length: np.ndarray, rng: np.random.Generator,
            q_third: np.ndarray | None = None) -> np.ndarray:
    """q_m from the gauges (Eq. 3-15), for every sample; q is (n, 4), length (n,).  ``q_third`` (n, 2), the
    truth's third mode (out of plane, in plane), adds its strain at the gauges: Eq. 3-15 inverts the two-mode
    matrix regardless, so it leaks into q_m (observation spillover).  The chain: strain + noise + offset
    (``gauge_bias_strain``), the ADC (``adc``), the filter of Sec. 3.6, Eq. 3-15."""
    check_gauges(p, length)
    c = curvature_matrices(p, length)
    eps = np.empty_like(q)  # strains: out of plane (gauge a, b), in plane (gauge a, b)
    eps[:, :2] = p.radius_m * np.einsum("kij,kj->ki", c, q[:, :2])
    eps[:, 2:] = p.radius_m * np.einsum("kij,kj->ki", c, q[:, 2:])
    if q_third is not None:
        c3 = third_mode_curvatures(p, length)
        eps[:, :2] += p.radius_m * c3 * q_third[:, :1]
        eps[:, 2:] += p.radius_m * c3 * q_third[:, 1:]
    eps += p.strain_noise * rng.standard_normal(eps.shape)
    if any(p.gauge_bias_strain):
        eps += np.asarray(p.gauge_bias_strain)
    eps = adc(p, eps)
    if p.strain_filter_hz is not None:
        sos = butter(4, p.strain_filter_hz, fs=p.sample_hz, output="sos")
        eps = sosfilt(sos, eps - eps[0], axis=0) + eps[0]  # the filter starts settled on the first reading
    kappa = eps / p.radius_m  # u'' = eps / R_3
    out = np.empty_like(q)
    if p.measurement == "two_gauges":
        inv = np.linalg.inv(c)
        out[:, :2] = np.einsum("kij,kj->ki", inv, kappa[:, :2])
        out[:, 2:] = np.einsum("kij,kj->ki", inv, kappa[:, 2:])
        return out
    length = np.asarray(length, dtype=float)
    z_a = length - p.gauge_from_tip_m[0]
    lm = np.stack([length / 2.0, length], axis=1)  # L_m1, L_m2
    phi = np.empty(length.shape + (2, 2))
    for row in range(2):
        for i in range(2):
            phi[:, row, i] = mode_shape(i, lm[:, row] / length)
    shape = lm * lm * (3.0 * length[:, None] - lm) / 6.0 / (length - z_a)[:, None]  # u(L_m) / u''(z_a)
    inv = np.linalg.inv(phi)
    for plane in (0, 2):
        u = shape * kappa[:, plane, None]  # the tip load's static deflection at L_m1, L_m2
        out[:, plane : plane + 2] = np.einsum("kij,kj->ki", inv, u)
    return out


def _piecewise(rhs: Callable[[float, np.ndarray], list[float] | np.ndarray], x0: np.ndarray, t: np.ndarray,
               breaks: list[float], pulse_step: float) -> np.ndarray:
    """DOP853 over [0, b_0], [b_0, b_1] (max_step ``pulse_step``), [b_1, end], sampled at ``t``."""
    edges = [0.0] + [b for b in breaks if 0.0 < b < t[-1]] + [float(t[-1])]
    out = np.empty((len(t), len(x0)))
    x = x0
    for i, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        sel = (t >= a) & ((t < b) if i < len(edges) - 2 else (t <= b))
        ts = t[sel]
        te = ts if len(ts) and ts[-1] == b else np.concatenate([ts, [b]])  # the last one: the next start
        sol = solve_ivp(rhs, (a, b), x, method="DOP853", t_eval=te, rtol=1e-10, atol=1e-12,
                        max_step=pulse_step if i == 1 else np.inf)
        if not sol.success:
            raise RuntimeError(f"link integration failed: {sol.message}")
        out[sel] = sol.y.T[: len(ts)]
        x = sol.y[:, -1]
    return out


def simulate(p: LinkParams, scenario: LinkScenario, seed: int = 1, duration_s: float | None = None) -> LinkRun:
    """Integrate the modal equations (DOP853) and sample truth and measurements at ``sample_hz``."""
    man = Maneuver(p, scenario)
    dur = duration_s if duration_s is not None else (3.0 if scenario == "free" else man.duration)
    check_run(p, man, dur)
    n = int(round(dur * p.sample_hz)) + 1
    t = np.arange(n) / p.sample_hz
    three = p.truth_modes == 3
    rhs = _rhs_modes(p, man, 3) if three else _rhs_factory(p, man)
    x0 = initial_state_3(scenario, p) if three else initial_state(scenario, p)
    if scenario == "impulse":  # before, during (steps of 1/20 of the pulse) and after the pulse
        x = _piecewise(rhs, x0, t, [p.impulse_at_s, p.impulse_at_s + p.impulse_ms / 1000.0], p.impulse_ms / 20000.0)
    else:
        sol = solve_ivp(rhs, (0.0, t[-1]), x0, method="DOP853", t_eval=t, rtol=1e-10, atol=1e-12)
        if not sol.success:
            raise RuntimeError(f"link integration failed: {sol.message}")
        x = sol.y.T
    joints = [man.at(float(tk)) for tk in t]
    length = np.array([j.length for j in joints])
    theta = np.array([j.theta for j in joints])
    rng = np.random.default_rng(seed)
    if not three:
        return LinkRun(t, x[:, :4], x[:, 4:], measure(p, x[:, :4], length, rng), length, theta)
    q, q_dot = x[:, [0, 1, 3, 4]], x[:, [6, 7, 9, 10]]
    q3, q3_dot = x[:, [2, 5]], x[:, [8, 11]]
    return LinkRun(t, q, q_dot, measure(p, q, length, rng, q3), length, theta, q3, q3_dot)


def shortest_length(p: LinkParams, man: Maneuver) -> float:
    """The shortest protruded length of a scenario (l at A for the maneuver, Fig. 3-13)."""
    if man.scenario in ("free", "impulse"):
        return p.max_protrusion_m
    return min(man.start().length, p.line_x_m - p.second_link_m, math.hypot(p.line_x_m, p.line_y_m) - p.second_link_m)


def check_run(p: LinkParams, man: Maneuver, duration_s: float) -> None:
    """A clear ``ValueError`` when a run cannot be made: the duration, too few samples, ``sample_hz`` at or
    below twice the highest natural frequency of the run (at its shortest length), a gauge inside the second
    link."""
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s: a positive number of seconds, got {duration_s!r}")
    if int(round(duration_s * p.sample_hz)) + 1 < 3:
        raise ValueError(f"LinkParams.sample_hz: {p.sample_hz!r} Hz gives fewer than 3 samples over {duration_s!r} s")
    l_min = shortest_length(p, man)
    f_max = max(natural_frequencies_hz(p, l_min, p.truth_modes))
    if p.sample_hz <= 2.0 * f_max:
        raise ValueError(f"LinkParams.sample_hz: {p.sample_hz!r} Hz does not resolve the link's highest mode "
                         f"({f_max:.1f} Hz at l = {l_min:.3f} m): it must exceed twice that")
    for d in p.gauge_from_tip_m:
        if d >= l_min:
            raise ValueError(f"LinkParams.gauge_from_tip_m: a gauge {d!r} m from the tip is inside the second link "
                             f"when the link is protruded by {l_min:.4f} m (the run's shortest length)")
