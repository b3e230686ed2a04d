"""The spherical arm of Chapter 3 with its flexible third link: the nonlinear model the SMC drives.

Mastory, C. G., PhD dissertation, Wayne State University, 2014, Sec. 3.1 (Eqs. 3-1..3-14) and 3.4.
Generalized coordinates alpha = (theta_1, l, q_1, q_2, q_3, q_4), l = 2 r the protruded length
(so the prismatic joint's generalized force is F: delta W = 2 F delta r = F delta l, Eq. 3-12).
The second joint is inactive and the arm horizontal (A, B, C of Fig. 3-13 lie at z_0 = 0).

Kinetic energy (Eqs. 3-1, 3-4, 3-5, 3-8).  A point of the flexible portion at z = l xi from the
clamp (radius rho_0 = L_2 from k_1) is at (rho_0 + z, v, u) in the frame turning with theta_1,
with u = sum a_i(xi) q_i, v = sum a_i(xi) q_{i+2} (Eqs. 3-10, 3-11; a_i = phi_i of
``hil.sim.flexible_link``, the clamped-free modes of the current length) and the position of
Eq. 3-6/3-7 (no foreshortening).  The link slides through the clamp, so a material point moves
with z' = l' and its deflection changes at Du = a.q' + l' (b.q), b_i = phi_i'(xi) (1 - xi) / l
(the mode shapes stretch with l).  Its velocity in the turning frame is
    (l' - theta_1' v,  (rho_0 + z) theta_1' + Dv,  Du),
the payload's is that at xi = 1 (a point mass: Eq. 3-5's rotary inertia I_p is not given), the
segment of the third link inside the second is a rigid rod moving with (l', radius x theta_1')
(Eq. 3-4), and links 1 and 2 add I_hub theta_1'^2 / 2 (Eq. 3-1).  So T = alpha'^T M(alpha) alpha' / 2,
with M(l, q) in closed form from the modal integrals (``_Integrals``).
Potential energy (Eq. 3-9): EI/(2 l^3) sum beta_i^4 (q_i^2 + q_{i+2}^2) and gravity
g (rho A l A.q + m_p t.q) (A_i = int phi_i dxi, t_i = phi_i(1)).  Dissipation (Eq. 3-13):
C = diag(0, 0, c_33 .. c_66).  Lagrange's equations (Eq. 3-14):
    M alpha'' = (T_1, F, 0, 0, 0, 0) - (M' alpha' - grad_alpha(alpha'^T M alpha') / 2) - grad V - C alpha'.
Linearised in q this gives back the reduced model of ``hil.sim.flexible_link`` (its M, K,
gravity, theta_1'' and Coriolis forcing); what it adds is what that model leaves out: the
flexible motion acting back on the joints, the stretching of the mode shapes with l', the
centrifugal terms of theta_1'^2, and joints that are driven (by the SMC of
``supervisor.arm_control``) instead of prescribed.

Not in Table 3-1: the inertia of links 1 and 2 about k_1 (``hub_inertia_kg_m2``; only m_2 =
9.424 kg is given).  It is chosen so that the revolute joint's input gain b_r1 = 1/J(l) lies inside
Tables 3-4/3-5's [1, 10] over the maneuver (0.5 kg m^2: b_r1 = 1.3 .. 1.5; a uniform rod of m_2 about
its end would be 1.06 kg m^2, b_r1 ~ 0.8, which ``hil.reproduce.chapter3`` also runs).

Simulation: fixed-step RK4 at the gauges' ``sample_hz`` (10 kHz), the controller a sampled-data
loop (zero-order hold) at ``control_hz`` (10 kHz unless set), the joints read exactly (encoder
quantisation not modelled), the desired trajectories those of ``flexible_link.Maneuver``; the
strain gauges and Eq. 3-15 are ``flexible_link.measure``, so a run is a ``LinkRun`` the observers'
bench replays and scores as it does the reduced model's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from hil.sim import flexible_link as fl
from supervisor.arm_control import ArmMeasurement, ArmReference, ArmSmcParams, TABLE_3_4, arm_smc_step

ArmStart = Literal["eq_3_34", "eq_3_36", "eq_3_38"]


@dataclass(frozen=True, slots=True)
class ArmParams:
    """The link (Table 3-1, ``LinkParams``), the unlisted hub inertia, the SMC and its loop rate."""

    link: fl.LinkParams = field(default_factory=fl.LinkParams)
    hub_inertia_kg_m2: float = field(default=0.5, metadata={"range": (0.0, 100.0)})
    smc: ArmSmcParams = TABLE_3_4
    control_hz: float = field(default=10000.0, metadata={"range": (1.0, 1e6)})  # must divide sample_hz
    start: ArmStart = "eq_3_36"
    # the desired joints: Fig. 3-13's maneuver, or ``free``: held at theta_1 = 0, l = 0.9 m
    reference: fl.LinkScenario = "maneuver"

    def __post_init__(self) -> None:
        """The fields' ranges, ``control_hz`` dividing the link's ``sample_hz``, a two-mode link (``ValueError``
        naming the field)."""
        fl.check_fields(self, "ArmParams")
        if not isinstance(self.link, fl.LinkParams):
            raise ValueError(f"ArmParams.link: a LinkParams, got {type(self.link).__name__}")
        every = int(round(self.link.sample_hz / self.control_hz))
        if every < 1 or abs(every * self.control_hz - self.link.sample_hz) > 1e-6 * self.link.sample_hz:
            raise ValueError(f"ArmParams.control_hz: {self.control_hz!r} Hz must divide the link's sample_hz "
                             f"({self.link.sample_hz!r} Hz)")
        if self.link.truth_modes != 2:
            raise ValueError("ArmParams.link.truth_modes: the nonlinear arm carries two modes per plane (a third "
                             "mode is the reduced model's, hil.sim.flexible_link)")
        if self.start not in ("eq_3_34", "eq_3_36", "eq_3_38"):
            raise ValueError(f"ArmParams.start: eq_3_34, eq_3_36 or eq_3_38, got {self.start!r}")
        if self.reference not in ("free", "maneuver"):
            raise ValueError(f"ArmParams.reference: free or maneuver, got {self.reference!r}")


@dataclass(frozen=True, slots=True)
class _Integrals:
    """int_0^1 over xi of the mode shapes a_i = phi_i and b-shapes beta_i = phi_i' (1 - xi)."""

    A: np.ndarray  # int a_i
    B: np.ndarray  # int xi a_i
    E: np.ndarray  # E_ij = int beta_i a_j
    H: np.ndarray  # H_ij = int beta_i beta_j
    tip: np.ndarray  # a_i(1)


def _integrals(n: int = 20001) -> _Integrals:
    xi = np.linspace(0.0, 1.0, n)
    a = np.array([fl.mode_shape(i, xi) for i in range(2)])
    beta = np.array([fl.mode_shape(i, xi, 1) * (1.0 - xi) for i in range(2)])
    e = np.array([[np.trapezoid(beta[i] * a[j], xi) for j in range(2)] for i in range(2)])
    h = np.array([[np.trapezoid(beta[i] * beta[j], xi) for j in range(2)] for i in range(2)])
    return _Integrals(fl._A.copy(), fl._B.copy(), e, h, fl._TIP.copy())


INTEGRALS = _integrals()


class ArmModel:
    """M(alpha), its derivatives and the right-hand side of Lagrange's equations (module docstring)."""

    def __init__(self, p: ArmParams) -> None:
        lp = p.link
        self.p = p
        self.ra, self.mp, self.rho0, self.L3 = lp.rho_a, lp.payload_kg, lp.second_link_m, lp.third_link_m
        self.ei, self.g = lp.ei, lp.g
        self.k4 = np.array([fl.BETA[0] ** 4, fl.BETA[1] ** 4])
        self.c = np.array([0.0, 0.0, *lp.damping])
        ig = INTEGRALS
        self.A, self.B, self.E, self.H, self.t = ig.A, ig.B, ig.E, ig.H, ig.tip
        self.tt = np.outer(ig.tip, ig.tip)
        # the same as floats, for ``accel``
        self.A0, self.A1, self.B0, self.B1 = (float(v) for v in (*ig.A, *ig.B))
        self.e00, self.e01, self.e10, self.e11 = (float(v) for v in ig.E.ravel())
        self.h00, self.h01, self.h11 = float(ig.H[0, 0]), float(ig.H[0, 1]), float(ig.H[1, 1])
        self.t0, self.t1 = float(ig.tip[0]), float(ig.tip[1])
        self.k40, self.k41 = float(self.k4[0]), float(self.k4[1])
        self.c_flex = tuple(float(c) for c in lp.damping)
        self.hub = p.hub_inertia_kg_m2
        self.m_link = self.ra * self.L3 + self.mp

    def theta_inertia(self, length: float, p: np.ndarray | None = None) -> float:
        """M_theta theta: J(l) about k_1 (with the in-plane deflection p = (q_3, q_4) if given)."""
        ra, mp, rho0, l = self.ra, self.mp, self.rho0, length
        pp, tp = (0.0, 0.0) if p is None else (float(p @ p), float(self.t @ p))
        return (self.p.hub_inertia_kg_m2 + ra * (rho0**3 - (rho0 - self.L3 + l) ** 3) / 3.0
                + ra * l * (pp + rho0 * rho0 + rho0 * l + l * l / 3.0) + mp * (tp * tp + (rho0 + l) ** 2))

    def rigid_input_gains(self, length: float) -> tuple[float, float]:
        """b_r1, b_r2 of Eq. 3-28 (the rigid-body reduced model): theta_1'' per N m, r'' per N."""
        m_total = self.ra * self.L3 + self.mp
        return 1.0 / self.theta_inertia(length), 1.0 / (2.0 * m_total)  # r'' = (F / m) / 2

    def mass(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """M (6, 6) and dM/d(l, q_1, q_2, q_3, q_4) (5, 6, 6) at the state x (alpha, alpha')."""
        ra, mp, rho0 = self.ra, self.mp, self.rho0
        A, B, E, H, t = self.A, self.B, self.E, self.H, self.t
        l = float(x[1])
        q, p = x[2:4], x[4:6]
        hq, hp = H @ q, H @ p
        tp = float(t @ p)
        m = np.zeros((6, 6))
        m[0, 0] = self.theta_inertia(l, p)
        w = ra * (l * (2.0 * B - 2.0 * A) + rho0 * A)  # M_theta,l = (w - m_p t) . p
        m[0, 1] = m[1, 0] = float(w @ p) - mp * tp
        m[0, 4:6] = m[4:6, 0] = ra * l * (rho0 * A + l * B) + mp * (rho0 + l) * t
        m[1, 1] = ra * self.L3 + mp + ra * (float(p @ hp) + float(q @ hq)) / l
        m[1, 2:4] = m[2:4, 1] = ra * (E.T @ q)
        m[1, 4:6] = m[4:6, 1] = ra * (E.T @ p)
        blk = ra * l * np.eye(2) + mp * self.tt
        m[2:4, 2:4] = blk
        m[4:6, 4:6] = blk
        d = np.zeros((5, 6, 6))
        dl = d[0]
        dl[0, 0] = (-ra * (rho0 - self.L3 + l) ** 2 + ra * (float(p @ p) + rho0 * rho0 + 2.0 * rho0 * l + l * l)
                    + 2.0 * mp * (rho0 + l))
        dl[0, 1] = dl[1, 0] = float(ra * (2.0 * B - 2.0 * A) @ p)
        dl[0, 4:6] = dl[4:6, 0] = ra * (rho0 * A + 2.0 * l * B) + mp * t
        dl[1, 1] = -ra * (float(p @ hp) + float(q @ hq)) / (l * l)
        dl[2, 2] = dl[3, 3] = dl[4, 4] = dl[5, 5] = ra
        for k in range(2):
            dq = d[1 + k]
            dq[1, 1] = 2.0 * ra * hq[k] / l
            dq[1, 2:4] = dq[2:4, 1] = ra * E[k]
            dp = d[3 + k]
            dp[0, 0] = 2.0 * ra * l * p[k] + 2.0 * mp * t[k] * tp
            dp[0, 1] = dp[1, 0] = float(w[k]) - mp * t[k]
            dp[1, 1] = 2.0 * ra * hp[k] / l
            dp[1, 4:6] = dp[4:6, 1] = ra * E[k]
        return m, d

    def potential_gradient(self, x: np.ndarray) -> np.ndarray:
        l = float(x[1])
        q, p = x[2:4], x[4:6]
        kl = self.ei / l**3 * self.k4
        g = np.zeros(6)
        g[1] = self.g * self.ra * float(self.A @ q) - 1.5 * self.ei / l**4 * float(self.k4 @ (q * q + p * p))
        g[2:4] = self.g * (self.ra * l * self.A + self.mp * self.t) + kl * q
        g[4:6] = kl * p
        return g

    def accel_matrix(self, x: np.ndarray, u: tuple[float, float]) -> np.ndarray:
        """alpha'' from the matrices of ``mass`` (the reference ``accel`` is checked against)."""
        v = x[6:]
        m, d = self.mass(x)
        mdot = np.tensordot(v[1:6], d, axes=1)
        quad = np.einsum("i,kij,j->k", v, d, v)
        h = mdot @ v
        h[1:] -= 0.5 * quad
        rhs = -h - self.potential_gradient(x) - self.c * v
        rhs[0] += u[0]
        rhs[1] += u[1]
        return np.linalg.solve(m, rhs)

    def accel(self, x: list[float], u: tuple[float, float]) -> list[float]:
        """alpha'' at x = (alpha, alpha') under u = (T_1, F), in floats (what the simulation calls).

        The same equations as ``accel_matrix``, with M' alpha' and grad(alpha'^T M alpha') written out
        entry by entry and M solved by blocks: the flexible block a I + m_p t t^T of each plane by
        Sherman-Morrison, then the 2 x 2 Schur complement of the joints."""
        ra, mp, rho0, L3 = self.ra, self.mp, self.rho0, self.L3
        A0, A1, B0, B1 = self.A0, self.A1, self.B0, self.B1
        e00, e01, e10, e11 = self.e00, self.e01, self.e10, self.e11
        h00, h01, h11 = self.h00, self.h01, self.h11
        t0, t1 = self.t0, self.t1
        _, l, q0, q1, p0, p1, th_d, l_d, q0d, q1d, p0d, p1d = x
        # M (module docstring) and its derivatives
        hq0, hq1 = h00 * q0 + h01 * q1, h01 * q0 + h11 * q1
        hp0, hp1 = h00 * p0 + h01 * p1, h01 * p0 + h11 * p1
        qhq, php = q0 * hq0 + q1 * hq1, p0 * hp0 + p1 * hp1
        tp = t0 * p0 + t1 * p1
        pp = p0 * p0 + p1 * p1
        w0 = ra * (l * (2.0 * B0 - 2.0 * A0) + rho0 * A0)
        w1 = ra * (l * (2.0 * B1 - 2.0 * A1) + rho0 * A1)
        inner = rho0 - L3 + l
        m00 = (self.hub + ra * (rho0**3 - inner**3) / 3.0 + ra * l * (pp + rho0 * rho0 + rho0 * l + l * l / 3.0)
               + mp * (tp * tp + (rho0 + l) ** 2))
        m01 = w0 * p0 + w1 * p1 - mp * tp
        c0 = ra * l * (rho0 * A0 + l * B0) + mp * (rho0 + l) * t0  # M_theta,q3
        c1 = ra * l * (rho0 * A1 + l * B1) + mp * (rho0 + l) * t1
        m11 = self.m_link + ra * (php + qhq) / l
        eq0, eq1 = ra * (e00 * q0 + e10 * q1), ra * (e01 * q0 + e11 * q1)  # M_l,q1 M_l,q2
        ep0, ep1 = ra * (e00 * p0 + e10 * p1), ra * (e01 * p0 + e11 * p1)  # M_l,q3 M_l,q4
        # dM/dl
        dl00 = -ra * inner * inner + ra * (pp + rho0 * rho0 + 2.0 * rho0 * l + l * l) + 2.0 * mp * (rho0 + l)
        dl01 = ra * ((2.0 * B0 - 2.0 * A0) * p0 + (2.0 * B1 - 2.0 * A1) * p1)
        dc0 = ra * (rho0 * A0 + 2.0 * l * B0) + mp * t0
        dc1 = ra * (rho0 * A1 + 2.0 * l * B1) + mp * t1
        dl11 = -ra * (php + qhq) / (l * l)
        # dM/dp_k: (0,0), (0,1), (1,1) entries; dM/dq_k: (1,1); the E entries are constant
        dp00_0, dp00_1 = 2.0 * ra * l * p0 + 2.0 * mp * t0 * tp, 2.0 * ra * l * p1 + 2.0 * mp * t1 * tp
        dp01_0, dp01_1 = w0 - mp * t0, w1 - mp * t1
        dp11_0, dp11_1 = 2.0 * ra * hp0 / l, 2.0 * ra * hp1 / l
        dq11_0, dq11_1 = 2.0 * ra * hq0 / l, 2.0 * ra * hq1 / l
        # M' alpha'
        eqd0, eqd1 = ra * (e00 * q0d + e10 * q1d), ra * (e01 * q0d + e11 * q1d)  # (E^T q')_j ra
        epd0, epd1 = ra * (e00 * p0d + e10 * p1d), ra * (e01 * p0d + e11 * p1d)
        md00 = l_d * dl00 + p0d * dp00_0 + p1d * dp00_1
        md01 = l_d * dl01 + p0d * dp01_0 + p1d * dp01_1
        md11 = l_d * dl11 + q0d * dq11_0 + q1d * dq11_1 + p0d * dp11_0 + p1d * dp11_1
        rl = ra * l_d
        h_th = md00 * th_d + md01 * l_d + l_d * (dc0 * p0d + dc1 * p1d)
        h_l = md01 * th_d + md11 * l_d + eqd0 * q0d + eqd1 * q1d + epd0 * p0d + epd1 * p1d
        h_q0 = eqd0 * l_d + rl * q0d
        h_q1 = eqd1 * l_d + rl * q1d
        h_p0 = l_d * dc0 * th_d + epd0 * l_d + rl * p0d
        h_p1 = l_d * dc1 * th_d + epd1 * l_d + rl * p1d
        # - grad(alpha'^T M alpha') / 2
        thth, thl, ll = th_d * th_d, th_d * l_d, l_d * l_d
        h_l -= 0.5 * (dl00 * thth + 2.0 * dl01 * thl + 2.0 * th_d * (dc0 * p0d + dc1 * p1d) + dl11 * ll
                      + ra * (q0d * q0d + q1d * q1d + p0d * p0d + p1d * p1d))
        h_q0 -= 0.5 * dq11_0 * ll + l_d * ra * (e00 * q0d + e01 * q1d)
        h_q1 -= 0.5 * dq11_1 * ll + l_d * ra * (e10 * q0d + e11 * q1d)
        h_p0 -= 0.5 * (dp00_0 * thth + 2.0 * dp01_0 * thl + dp11_0 * ll) + l_d * ra * (e00 * p0d + e01 * p1d)
        h_p1 -= 0.5 * (dp00_1 * thth + 2.0 * dp01_1 * thl + dp11_1 * ll) + l_d * ra * (e10 * p0d + e11 * p1d)
        # generalized forces: controls, potential, damping
        k0, k1 = self.ei * self.k40 / l**3, self.ei * self.k41 / l**3
        g, (c3, c4, c5, c6) = self.g, self.c_flex
        f_th = u[0] - h_th
        f_l = (u[1] - h_l - g * ra * (A0 * q0 + A1 * q1)
               + 1.5 / l * (k0 * (q0 * q0 + p0 * p0) + k1 * (q1 * q1 + p1 * p1)))
        f_q0 = -h_q0 - g * (ra * l * A0 + mp * t0) - k0 * q0 - c3 * q0d
        f_q1 = -h_q1 - g * (ra * l * A1 + mp * t1) - k1 * q1 - c4 * q1d
        f_p0 = -h_p0 - k0 * p0 - c5 * p0d
        f_p1 = -h_p1 - k1 * p1 - c6 * p1d
        # solve: flexible blocks  N = a I + m_p t t^T,  N^-1 y = (y - s t (t . y)) / a
        a = ra * l
        s = mp / (a + mp * (t0 * t0 + t1 * t1))

        def ninv(y0: float, y1: float) -> tuple[float, float]:
            d = s * (t0 * y0 + t1 * y1)
            return (y0 - d * t0) / a, (y1 - d * t1) / a

        # coupling columns: q-block sees l only (eq), p-block sees theta (c) and l (ep)
        nq_l = ninv(eq0, eq1)
        np_th = ninv(c0, c1)
        np_l = ninv(ep0, ep1)
        nfq = ninv(f_q0, f_q1)
        nfp = ninv(f_p0, f_p1)
        s00 = m00 - (c0 * np_th[0] + c1 * np_th[1])
        s01 = m01 - (c0 * np_l[0] + c1 * np_l[1])
        s11 = m11 - (eq0 * nq_l[0] + eq1 * nq_l[1]) - (ep0 * np_l[0] + ep1 * np_l[1])
        r0 = f_th - (c0 * nfp[0] + c1 * nfp[1])
        r1 = f_l - (eq0 * nfq[0] + eq1 * nfq[1]) - (ep0 * nfp[0] + ep1 * nfp[1])
        det = s00 * s11 - s01 * s01
        a_th = (s11 * r0 - s01 * r1) / det
        a_l = (s00 * r1 - s01 * r0) / det
        return [a_th, a_l,
                nfq[0] - a_l * nq_l[0], nfq[1] - a_l * nq_l[1],
                nfp[0] - a_th * np_th[0] - a_l * np_l[0], nfp[1] - a_th * np_th[1] - a_l * np_l[1]]


def initial_state(p: ArmParams) -> np.ndarray:
    """(alpha, alpha') at t = 0: Eq. 3-36 (simulation) or Eq. 3-38 (experiment), r = 0.315 m, theta_1 = 9.4 deg;
    or Eq. 3-34 (theta_1 = 0, r = 0.45 m, q_1 = 0.02, q_2 = -0.005)."""
    x = np.zeros(12)
    if p.start == "eq_3_34":
        x[1], x[2], x[3] = 0.9, 0.02, -0.005
        return x
    x[0], x[1] = math.radians(9.4), 2 * 0.315
    if p.start == "eq_3_36":
        x[2] = 0.02
    else:  # Eq. 3-38: the beam was vibrating at the onset of the maneuver
        x[2], x[4], x[8], x[10] = -0.03, 0.004, -0.396, 0.05
    return x


@dataclass
class ArmRun:
    """A run of the SMC-driven arm: the link's ``LinkRun`` (for the observers) and the joints."""

    link: fl.LinkRun
    theta_d: np.ndarray  # (n,) rad
    r: np.ndarray  # (n,) m
    r_d: np.ndarray
    theta_rate: np.ndarray
    r_rate: np.ndarray
    torque: np.ndarray  # (n,) T_1 held over the sample, N m
    force: np.ndarray  # (n,) F, N


def reference(man: fl.Maneuver, t: float) -> ArmReference:
    """theta_1d, r_d (= l_d / 2) and their derivatives from the maneuver of Fig. 3-13."""
    js = man.at(t)
    return ArmReference(js.theta, js.theta_d, js.theta_dd, js.length / 2, js.length_d / 2, js.length_dd / 2)


def simulate(p: ArmParams, seed: int = 1, duration_s: float | None = None) -> ArmRun:
    """RK4 at 1/sample_hz with the SMC held over each control period; measurements as ``flexible_link``."""
    lp = p.link
    man = fl.Maneuver(lp, p.reference)
    dur = duration_s if duration_s is not None else man.duration
    fl.check_run(lp, man, dur)
    n = int(round(dur * lp.sample_hz)) + 1
    dt = 1.0 / lp.sample_hz
    every = int(round(lp.sample_hz / p.control_hz))  # an integer: ArmParams checks it
    model = ArmModel(p)
    acc = model.accel
    xs = np.empty((n, 12))
    refs = np.empty((n, 2))
    us = np.empty((n, 2))
    x = initial_state(p).tolist()
    u = (0.0, 0.0)
    h2, h6 = 0.5 * dt, dt / 6.0
    for k in range(n):
        t = k * dt
        ref = reference(man, t)
        if k % every == 0:
            cmd = arm_smc_step(ArmMeasurement(x[0], x[6], x[1] / 2, x[7] / 2), ref, p.smc)
            u = (cmd.torque, cmd.force)
        xs[k], refs[k], us[k] = x, (ref.theta, ref.r), u
        if k == n - 1:
            break
        # RK4 on (alpha, alpha'), in floats
        v1, a1 = x[6:], acc(x, u)
        y = [xi + h2 * di for xi, di in zip(x, v1 + a1)]
        v2, a2 = y[6:], acc(y, u)
        y = [xi + h2 * di for xi, di in zip(x, v2 + a2)]
        v3, a3 = y[6:], acc(y, u)
        y = [xi + dt * di for xi, di in zip(x, v3 + a3)]
        v4, a4 = y[6:], acc(y, u)
        x = [xi + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
             for xi, d1, d2, d3, d4 in zip(x, v1 + a1, v2 + a2, v3 + a3, v4 + a4)]
        if not math.isfinite(x[0] + x[1] + x[2] + x[4]):
            raise RuntimeError(f"arm integration diverged at t = {t:.4f} s")
    tt = np.arange(n) * dt
    q, q_dot, length = xs[:, 2:6], xs[:, 8:12], xs[:, 1]
    rng = np.random.default_rng(seed)
    run = fl.LinkRun(tt, q, q_dot, fl.measure(lp, q, length, rng), length, xs[:, 0])
    return ArmRun(run, refs[:, 0], length / 2, refs[:, 1], xs[:, 6], xs[:, 7] / 2, us[:, 0], us[:, 1])
