"""The flexible beams of Chapter 2: the pinned-free beam driven by a torque at its pin and the
clamped-free beam driven by two bonded piezoelectric patches, by the assumed-modes method.

Mastory, C. G., *Non-linear robust observers for systems with non-collocated sensors and actuators*,
PhD dissertation, Wayne State University, 2014: Chapter 2 and Appendices A and B.

Pinned-free beam (Fig. 2-1, Sec. 2.1.1).  The in-plane deflection w(x, t) = sum_i Phi_i(x) q_i(t)
(Eq. 2-2) with the Young-Felgar pinned-free eigenfunctions (Eq. 2-3)

    Phi_i(x) = cosh b(L-x) + cos b(L-x) - alpha_i (sinh b(L-x) + sin b(L-x)),   b = beta_i,
    tan(beta_i L) = tanh(beta_i L),
    alpha_i = (cosh beta_i L + cos beta_i L) / (sinh beta_i L + sin beta_i L),

normalised so that int_0^L Phi_i^2 dx = L (Phi_i(L) = 2).  The kinetic and strain energies
(Eqs. 2-4, 2-5), Rayleigh's dissipation (Eq. 2-6) and the torque's virtual work (Eq. 2-7) give

    rho A L q'' + C q' + (EI / L^3) diag(beta_i^4 L^4) q = Phi'(0) T,     C = diag(c_i)

i.e. the state equation x' = A x + B T (Eq. 2-8) with y = w(x*) = [Phi(x*) | 0] x (Eq. 2-9) and
G_PF(x*, s) = N(x*, s) / D(s) (Eq. 2-10).  ``source="appendix"`` (n = 2) takes A and B with
Appendix A's printed coefficients (237.721, 2496.48, the small off-diagonal terms 0.00143,
0.000461, 4.28886e-7, and B = (-5.4, 10.01) / (rho A L^2)); ``source="computed"`` builds them
from the eigenfunctions (any n).

The text's model has the elastic modes only.  A torque at a pin also turns the beam as a rigid
body: ``rigid_body=True`` adds the rotation theta about the pin (Phi_0(x) = x, mass rho A L^3 / 3,
no stiffness, generalised force T, orthogonal to the elastic modes), and the output becomes the
transverse displacement x* theta + sum_i Phi_i(x*) q_i.

Clamped-free beam (Fig. 2-2, Sec. 2.1.2).  Eigenfunctions of Eq. 2-12 (the same functions as
``hil.sim.flexible_link.mode_shape``, generalised here to n modes and to the first and third
derivatives), the piezoelectric patches between x_1 and x_2 = x_1 + L_pe doing the virtual work of
Eq. 2-13:  Q_i = -v_c (EI d_31 K_f / h_pe) [Phi_i'(x_2) - Phi_i'(x_1)],
K_f = 3 E_pe [(h + h_pe)^2 - h^2] / (2 [E_pe ((h + h_pe)^3 - h^3) + E h^3]).  ``source="appendix"``
(n = 2) takes Appendix B's printed A_CF and B_CF (12.3624, 485.519 and the small cross terms
0.0070735, 5.3786e-7, 1.495e-5): the bare beam, the patches' own mass and stiffness left out.
``source="computed"`` builds the matrices for any n; with ``PiezoPatches.include_inertia`` it
adds the patches' mass and bending stiffness over [x_1, x_2] (one patch on each face, the beam's
width), a more physical model than the text's.  The patches' place x_1 is not in the text.

``ModalModel.zero_order_hold`` is the exact discretisation of the state equation with the input
held between samples (the sampled-data runs of ``hil.reproduce.chapter2``).

Everything is deterministic: the same arguments give the same arrays, bit for bit.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import cache, cached_property
from typing import Literal

import numpy as np
from numpy.polynomial import polynomial as poly
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import brentq

BeamKind = Literal["pinned_free", "clamped_free"]


def _check(owner: str, name: str, value: float, low: float = 0.0, strict: bool = True) -> None:
    """ValueError naming ``owner.name`` unless value is finite and > low (>= low if not strict)."""
    ok = math.isfinite(value) and (value > low if strict else value >= low)
    if not ok:
        raise ValueError(f"{owner}.{name} must be {'>' if strict else '>='} {low:g}, got {value!r}")
ModelSource = Literal["appendix", "computed"]


@dataclass(frozen=True, slots=True)
class BeamSection:
    """A uniform aluminium beam (Table 2-1)."""

    length_m: float
    area_m2: float
    inertia_m4: float  # area moment of inertia I
    youngs_pa: float = 70e9
    density_kg_m3: float = 2700.0
    damping_n_s_m: float = 0.001  # c_1 = c_2 (Eq. 2-6); 0 for the undamped maps

    def __post_init__(self) -> None:
        for name in ("length_m", "area_m2", "inertia_m4", "youngs_pa", "density_kg_m3"):
            _check("BeamSection", name, getattr(self, name))
        _check("BeamSection", "damping_n_s_m", self.damping_n_s_m, strict=False)

    @property
    def ei(self) -> float:
        return self.youngs_pa * self.inertia_m4

    @property
    def rho_a(self) -> float:
        return self.density_kg_m3 * self.area_m2


PINNED_FREE_BEAM = BeamSection(length_m=1.0, area_m2=0.0000316692, inertia_m4=7.9811e-11)
CLAMPED_FREE_BEAM = BeamSection(length_m=1.0, area_m2=0.000080645, inertia_m4=6.7746e-11)
CLAMPED_FREE_WIDTH_M = 0.0254
CLAMPED_FREE_THICKNESS_M = 0.003175


@dataclass(frozen=True, slots=True)
class PiezoPatches:
    """The two PZT patches of Fig. 2-2 (Table 2-1); x_1 is not given in the text (a choice)."""

    x1_m: float = 0.0  # from the clamp; x_2 = x_1 + length_m
    length_m: float = 0.05
    thickness_m: float = 0.001
    d31_m_per_v: float = -166e-12
    youngs_pa: float = 63e9
    density_kg_m3: float = 7650.0
    include_inertia: bool = False  # add the patches' mass and stiffness to M and K (Appendix B does not)

    def __post_init__(self) -> None:
        _check("PiezoPatches", "x1_m", self.x1_m, strict=False)
        for name in ("length_m", "thickness_m", "youngs_pa", "density_kg_m3"):
            _check("PiezoPatches", name, getattr(self, name))
        if not (math.isfinite(self.d31_m_per_v) and self.d31_m_per_v != 0.0):
            raise ValueError(f"PiezoPatches.d31_m_per_v must be finite and non-zero, got {self.d31_m_per_v!r}")

    @property
    def x2_m(self) -> float:
        return self.x1_m + self.length_m


# ----------------------------------------------------------------------------- eigenfunctions
@cache
def beta_l(kind: BeamKind, n: int) -> tuple[float, ...]:
    """beta_i L of the first n elastic modes: tan b = tanh b (pinned-free), cos b cosh b = -1
    (clamped-free)."""
    if kind == "pinned_free":
        f = lambda b: math.sin(b) * math.cosh(b) - math.cos(b) * math.sinh(b)  # noqa: E731  tan = tanh
        return tuple(brentq(f, (k + 1) * math.pi + 0.5, (k + 1) * math.pi + 1.2) for k in range(n))
    f = lambda b: math.cos(b) * math.cosh(b) + 1.0  # noqa: E731
    return tuple(brentq(f, (k + 0.5) * math.pi - 0.6, (k + 0.5) * math.pi + 0.6) for k in range(n))


def _alpha(b: float) -> float:
    """alpha_i of Eqs. 2-3 and 2-12 (the same expression for both beams)."""
    return (math.cosh(b) + math.cos(b)) / (math.sinh(b) + math.sin(b))


def eigenfunction(kind: BeamKind, i: int, xi: np.ndarray | float, derivative: int = 0) -> np.ndarray:
    """Phi_i (0-based i) at xi = x / L, or its derivative-th derivative in xi (d/dx = d/dxi / L).

    Pinned-free: Eq. 2-3 (argument beta (L - x), so each xi-derivative brings a factor -beta);
    clamped-free: Eq. 2-12.  Both are normalised to int_0^1 Phi_i^2 dxi = 1."""
    b = beta_l(kind, i + 1)[i]
    a = _alpha(b)
    xi = np.asarray(xi, dtype=float)
    if kind == "pinned_free":
        z, dz = b * (1.0 - xi), -b
        # cosh + cos - a (sinh + sin) and its successive z-derivatives
        terms = (
            lambda u: np.cosh(u) + np.cos(u) - a * (np.sinh(u) + np.sin(u)),
            lambda u: np.sinh(u) - np.sin(u) - a * (np.cosh(u) + np.cos(u)),
            lambda u: np.cosh(u) - np.cos(u) - a * (np.sinh(u) - np.sin(u)),
            lambda u: np.sinh(u) + np.sin(u) - a * (np.cosh(u) - np.cos(u)),
        )
    else:
        z, dz = b * xi, b
        terms = (
            lambda u: np.cosh(u) - np.cos(u) - a * (np.sinh(u) - np.sin(u)),
            lambda u: np.sinh(u) + np.sin(u) - a * (np.cosh(u) - np.cos(u)),
            lambda u: np.cosh(u) + np.cos(u) - a * (np.sinh(u) + np.sin(u)),
            lambda u: np.sinh(u) - np.sin(u) - a * (np.cosh(u) + np.cos(u)),
        )
    if derivative not in range(4):
        raise ValueError("derivative must be 0..3")
    return dz**derivative * terms[derivative](z)


def natural_frequency_closed_form(section: BeamSection, kind: BeamKind, n: int) -> np.ndarray:
    """omega_i = (beta_i L)^2 sqrt(EI / (rho A L^4)) of the bare beam, rad/s."""
    return np.array([b * b for b in beta_l(kind, n)]) * math.sqrt(
        section.ei / (section.rho_a * section.length_m**4)
    )


# ----------------------------------------------------------------------------- the modal model
OutputShapes = Callable[[np.ndarray], np.ndarray]  # xi (m,) -> (n_coords, m) displacement per coordinate


@dataclass(frozen=True)
class ModalModel:
    """q'' = -K q - C q' + b u (mass-normalised), y = w(x*) = shapes(x*/L) . q.

    ``stiffness``, ``damping``, ``input`` are M^-1 K, M^-1 C and M^-1 Q of the assumed-modes
    equations, i.e. the lower half of A and B in Eqs. 2-8 / 2-14."""

    name: str
    stiffness: np.ndarray  # (n, n) 1/s^2
    damping: np.ndarray  # (n, n) 1/s
    input: np.ndarray  # (n,) per unit input (N m or V)
    shapes: OutputShapes
    coordinate_names: tuple[str, ...]

    @property
    def n(self) -> int:
        return len(self.input)

    @property
    def elastic(self) -> tuple[int, ...]:
        """The elastic coordinates' indices (all but a rigid rotation ``theta``)."""
        return tuple(i for i, name in enumerate(self.coordinate_names) if name != "theta")

    @property
    def a(self) -> np.ndarray:
        """A of Eq. 2-8 / 2-14, state (q, q')."""
        n = self.n
        top = np.hstack([np.zeros((n, n)), np.eye(n)])
        return np.vstack([top, np.hstack([-self.stiffness, -self.damping])])

    @property
    def b(self) -> np.ndarray:
        return np.concatenate([np.zeros(self.n), self.input])

    def output_row(self, xi: float) -> np.ndarray:
        """C of Eq. 2-9 / 2-15: [Phi(x*) | 0]."""
        return np.concatenate([self.shapes(np.array([xi]))[:, 0], np.zeros(self.n)])

    def undamped(self) -> ModalModel:
        return replace(self, damping=np.zeros_like(self.damping), name=self.name + ", undamped")

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.a)

    def zero_order_hold(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_d, B_d) of x[k+1] = A_d x[k] + B_d u[k] with u held constant over each dt_s: the exact
        discretisation of Eq. 2-8 / 2-14 between a sampled controller's updates,
        A_d = e^(A dt), B_d = int_0^dt e^(A s) ds B (from the exponential of [[A, B], [0, 0]] dt)."""
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0, got {dt_s!r}")
        m = 2 * self.n
        block = np.zeros((m + 1, m + 1))
        block[:m, :m], block[:m, m] = self.a, self.b
        e = expm(block * dt_s)
        return e[:m, :m], e[:m, m]

    def natural_frequencies(self) -> np.ndarray:
        """sqrt of the eigenvalues of M^-1 K, rad/s, ascending (0 for a rigid-body coordinate)."""
        w2 = np.sort(np.linalg.eigvals(self.stiffness).real)
        return np.sqrt(np.clip(w2, 0.0, None))

    def modal_responses(self, omega: np.ndarray) -> np.ndarray:
        """H_i(j omega) = e_i^T (K - omega^2 I + j omega C)^-1 b, shape (n, len(omega)): the response of
        coordinate i; G(x*, j omega) = sum_i shape_i(x*) H_i(j omega)."""
        omega = np.asarray(omega, dtype=float)
        n = self.n
        dyn = (
            self.stiffness[None, :, :]
            - (omega**2)[:, None, None] * np.eye(n)[None]
            + 1j * omega[:, None, None] * self.damping[None]
        )
        h = np.linalg.solve(dyn, np.broadcast_to(self.input.astype(complex), (len(omega), n))[..., None])
        return h[..., 0].T

    def transfer(self, xi: np.ndarray, omega: np.ndarray) -> np.ndarray:
        """G(x*, j omega) on the grid, shape (len(xi), len(omega)) (Eq. 2-10 / 2-16)."""
        return self.shapes(np.asarray(xi, dtype=float)).T @ self.modal_responses(omega)

    def numerators(self) -> np.ndarray:
        """n_i(s) = [adj(s^2 I + s C + K) b]_i, ascending coefficients, shape (n, 2n - 1):
        N(x*, s) = sum_i shape_i(x*) n_i(s) and D(s) = det(s^2 I + s C + K) (Eq. 2-10)."""
        p = _polynomial_matrix(self.stiffness, self.damping)
        n = self.n
        out = np.zeros((n, 2 * n - 1))
        for i in range(n):
            acc = np.zeros(1)
            for j in range(n):  # adj(P)_ij = (-1)^(i+j) det(P without row j, column i)
                minor = [[p[r][c] for c in range(n) if c != i] for r in range(n) if r != j]
                acc = poly.polyadd(acc, (-1) ** (i + j) * self.input[j] * _poly_det(minor))
            out[i, : len(acc)] = acc
        return out

    @cached_property
    def undamped_numerators(self) -> np.ndarray:
        """``numerators()`` with C = 0: even in s (the zero loci are drawn from these)."""
        return self.undamped().numerators()

    def denominator(self) -> np.ndarray:
        return _poly_det(_polynomial_matrix(self.stiffness, self.damping))

    def zeros(self, xi: float) -> np.ndarray:
        """The transmission zeros of G(x*, s) (roots of N(x*, s))."""
        coeffs = self.shapes(np.array([xi]))[:, 0] @ self.numerators()
        return _roots_ascending(coeffs)


def _polynomial_matrix(k: np.ndarray, c: np.ndarray) -> list[list[np.ndarray]]:
    n = len(k)
    return [[np.array([k[r, q], c[r, q], 1.0 if r == q else 0.0]) for q in range(n)] for r in range(n)]


def _poly_det(m: list[list[np.ndarray]]) -> np.ndarray:
    """Determinant of a small matrix of polynomials (ascending coefficients), by Laplace expansion."""
    if len(m) == 0:
        return np.ones(1)
    if len(m) == 1:
        return m[0][0]
    acc = np.zeros(1)
    for c in range(len(m)):
        minor = [row[:c] + row[c + 1 :] for row in m[1:]]
        acc = poly.polyadd(acc, (-1) ** c * poly.polymul(m[0][c], _poly_det(minor)))
    return acc


def _roots_ascending(coeffs: np.ndarray, rel_tol: float = 1e-12) -> np.ndarray:
    """Roots of an ascending-coefficient polynomial, dropping leading coefficients that are zero
    to rounding (a zero at infinity)."""
    c = np.trim_zeros(np.where(np.abs(coeffs) <= rel_tol * np.max(np.abs(coeffs)), 0.0, coeffs), "b")
    return np.roots(c[::-1]) if len(c) > 1 else np.array([], dtype=complex)


# ----------------------------------------------------------------------------- the two beams
def _elastic_shapes(kind: BeamKind, n: int) -> OutputShapes:
    return lambda xi: np.vstack([eigenfunction(kind, i, xi) for i in range(n)])


def _gauss_points(breaks: list[float], per_segment: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, 1] split at ``breaks`` (the patches' ends), so the
    piecewise section is integrated exactly to rounding."""
    nodes, weights = np.polynomial.legendre.leggauss(per_segment)
    edges = sorted({0.0, 1.0, *[b for b in breaks if 0.0 < b < 1.0]})
    xs, ws = [], []
    for a, b in itertools.pairwise(edges):
        xs.append(a + (b - a) * (nodes + 1) / 2)
        ws.append(weights * (b - a) / 2)
    return np.concatenate(xs), np.concatenate(ws)


def pinned_free_model(
    n: int = 2,
    section: BeamSection = PINNED_FREE_BEAM,
    source: ModelSource = "computed",
    rigid_body: bool = False,
) -> ModalModel:
    """The pinned-free beam with the torque T(0, t) at its pin (Eqs. 2-1..2-10)."""
    L, ei, rho_a, c = section.length_m, section.ei, section.rho_a, section.damping_n_s_m
    if source == "appendix":
        if n != 2 or rigid_body:
            raise ValueError("Appendix A gives the n = 2 elastic model only")
        s, d = ei / (rho_a * L**4), c / (rho_a * L)
        stiffness = np.array([[237.721, 0.00143], [0.000461, 2496.48]]) * s
        damping = np.array([[1.0, 4.28886e-7], [4.28886e-7, 1.0]]) * d
        return ModalModel(
            "pinned-free, n = 2, Appendix A",
            stiffness,
            damping,
            np.array([-5.4, 10.01]) / (rho_a * L**2),
            _elastic_shapes("pinned_free", 2),
            ("q1", "q2"),
        )
    # Assumed modes with the exact eigenfunctions: M = rho A L I, K = EI/L^3 diag(beta^4 L^4),
    # C = c I, Q = Phi'(0) T with Phi'(0) = dPhi/dxi(0) / L.
    b4 = np.array(beta_l("pinned_free", n)) ** 4
    stiffness = np.diag(b4) * ei / (rho_a * L**4)
    damping = np.eye(n) * c / (rho_a * L)
    slopes = np.array([float(eigenfunction("pinned_free", i, 0.0, 1)) / L for i in range(n)])
    inp = slopes / (rho_a * L)
    shapes = _elastic_shapes("pinned_free", n)
    names = tuple(f"q{i + 1}" for i in range(n))
    label = f"pinned-free, n = {n}"
    if rigid_body:  # theta about the pin: M_00 = rho A L^3 / 3, K_00 = 0, Q_0 = T, w = x theta
        stiffness = np.pad(stiffness, ((1, 0), (1, 0)))
        damping = np.pad(damping, ((1, 0), (1, 0)))
        inp = np.concatenate([[3.0 / (rho_a * L**3)], inp])
        elastic = shapes
        shapes = lambda xi: np.vstack([L * np.asarray(xi, dtype=float)[None, :], elastic(xi)])  # noqa: E731
        names = ("theta", *names)
        label += " + rigid rotation"
    return ModalModel(label, stiffness, damping, inp, shapes, names)


def piezo_gain(
    section: BeamSection, patches: PiezoPatches, thickness_m: float = CLAMPED_FREE_THICKNESS_M
) -> float:
    """EI d_31 K_f / h_pe of Eq. 2-13, N m per V."""
    h, hp, e, ep = thickness_m, patches.thickness_m, section.youngs_pa, patches.youngs_pa
    kf = 3 * ep * ((h + hp) ** 2 - h**2) / (2 * (ep * ((h + hp) ** 3 - h**3) + e * h**3))
    return section.ei * patches.d31_m_per_v * kf / hp


def clamped_free_model(
    n: int = 2,
    section: BeamSection = CLAMPED_FREE_BEAM,
    patches: PiezoPatches = PiezoPatches(),
    source: ModelSource = "computed",
    width_m: float = CLAMPED_FREE_WIDTH_M,
    thickness_m: float = CLAMPED_FREE_THICKNESS_M,
) -> ModalModel:
    """The clamped-free beam with the two PZT patches' voltage v_c as input (Eqs. 2-11..2-16)."""
    L, rho_a = section.length_m, section.rho_a
    if patches.x2_m > L:
        raise ValueError(
            f"PiezoPatches.x1_m: the patches end at x_1 + length = {patches.x2_m:g} m, beyond the beam "
            f"(L = {L:g} m)"
        )

    def slope(x: float) -> np.ndarray:
        return np.array([float(eigenfunction("clamped_free", i, x / L, 1)) / L for i in range(n)])

    # Eq. 2-13: Q_i = (EI d_31 K_f / h_pe) [Phi_i'(x_1) - Phi_i'(x_2)] per volt
    q = piezo_gain(section, patches, thickness_m) * (slope(patches.x1_m) - slope(patches.x2_m))
    shapes = _elastic_shapes("clamped_free", n)
    names = tuple(f"q{i + 1}" for i in range(n))
    if source == "appendix":
        if n != 2 or patches.include_inertia:
            raise ValueError("Appendix B gives the n = 2 bare-beam model only")
        s, d = section.ei / (rho_a * L**4), section.damping_n_s_m / (rho_a * L)
        stiffness = np.array([[12.3624, -0.0070735], [-5.3786e-7, 485.519]]) * s
        damping = np.array([[1.0, -1.495e-5], [-1.495e-5, 1.0]]) * d
        minv = np.array([[1.0, -1.495e-5], [-1.495e-5, 1.0]]) / (rho_a * L)  # as B_CF prints it
        return ModalModel("clamped-free, n = 2, Appendix B", stiffness, damping, minv @ q, shapes, names)
    xi, weight = _gauss_points([patches.x1_m / L, patches.x2_m / L])
    phi = np.vstack([eigenfunction("clamped_free", i, xi) for i in range(n)])
    phi2 = np.vstack([eigenfunction("clamped_free", i, xi, 2) for i in range(n)]) / L**2
    mass_per_m = np.full_like(xi, rho_a)
    ei = np.full_like(xi, section.ei)
    if patches.include_inertia:
        on = (xi * L > patches.x1_m) & (xi * L < patches.x2_m)  # Gauss nodes never sit on the ends
        h2 = thickness_m / 2
        mass_per_m[on] += 2 * patches.density_kg_m3 * width_m * patches.thickness_m
        ei[on] += patches.youngs_pa * 2 * width_m * ((h2 + patches.thickness_m) ** 3 - h2**3) / 3
    m = (phi[:, None, :] * phi[None, :, :] * mass_per_m) @ weight * L
    k = (phi2[:, None, :] * phi2[None, :, :] * ei) @ weight * L
    c = np.eye(n) * section.damping_n_s_m
    minv = np.linalg.inv(m)
    label = f"clamped-free, n = {n}" + (", patches' mass and stiffness" if patches.include_inertia else "")
    return ModalModel(label, minv @ k, minv @ c, minv @ q, shapes, names)


# ----------------------------------------------------------------------------- time simulation
@dataclass(frozen=True)
class BeamRun:
    """A closed-loop run sampled on a uniform grid: q (n, m), q' (n, m), the input u (m,)."""

    t: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    u: np.ndarray
    diverged: bool  # stopped early: |q| passed the divergence bound

    def deflection(self, model: ModalModel, xi: float) -> np.ndarray:
        return model.shapes(np.array([xi]))[:, 0] @ self.q


Feedback = Callable[[np.ndarray, np.ndarray], float]  # (q, q') -> input


def simulate(
    model: ModalModel,
    feedback: Feedback,
    q0: np.ndarray,
    t_end_s: float,
    sample_s: float = 1e-4,
    divergence_bound: float = 1.0,
    rtol: float = 1e-6,
    watched: tuple[int, ...] | None = None,
) -> BeamRun:
    """x' = A x + B u(q, q') from q(0) = q0, q'(0) = 0, by LSODA (scipy; it switches to BDF where
    the loop is stiff: the sliding-mode loops of Sec. 2.3 have a boundary-layer gain of ~1e8 1/s).
    The run stops when any watched |q_i| (default: all) exceeds ``divergence_bound`` and is then
    marked diverged."""
    n = model.n
    watch = np.array(watched if watched is not None else range(n))
    a, b = model.a, model.b

    def rhs(_t: float, x: np.ndarray) -> np.ndarray:
        return a @ x + b * feedback(x[:n], x[n:])

    def blown(_t: float, x: np.ndarray) -> float:
        return divergence_bound - float(np.max(np.abs(x[watch])))

    blown.terminal = True  # type: ignore[attr-defined]
    steps = round(t_end_s / sample_s)
    t_eval = np.arange(steps + 1) * sample_s
    x0 = np.concatenate([np.asarray(q0, dtype=float), np.zeros(n)])
    sol = solve_ivp(
        rhs, (0.0, t_eval[-1]), x0, method="LSODA", t_eval=t_eval, events=blown, rtol=rtol, atol=1e-12
    )
    q, qd = sol.y[:n], sol.y[n:]
    u = np.array([feedback(q[:, k], qd[:, k]) for k in range(q.shape[1])])
    return BeamRun(sol.t, q, qd, u, diverged=sol.status == 1)
