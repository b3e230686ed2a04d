"""3-DOF surge/sway/yaw model of the 16-ft outboard boat.

State: position ``x, y`` (ENU, m), heading ``psi`` (rad, CCW from east) and the
body velocities relative to the water ``u`` (surge, forward), ``v`` (sway, to
port), ``r`` (yaw rate, CCW).  The body frame is z-up; Clarke's NED-derived
matrices are invariant under the flip diag(1, -1, -1), so they apply as they are.

Equations (Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control,
2nd ed. 2021, Ch. 6-7 and App. D):

    M nu_r' + N(U) nu_r + d_q(nu_r) = tau_thrust + tau_wind + tau_wave
    eta' = R(psi) nu_r + v_current

* ``M`` = rigid-body + added mass, sway/yaw added mass from Clarke, Gedling and
  Hine (1983) as coded in Fossen's PythonVehicleSimulator ``clarke83``; surge
  added mass Xudot = -0.1 m (same source).
* ``N(U)`` = Clarke's linear sway/yaw derivatives (damping and linearized
  Coriolis) scaled by the speed U (floored at ``min_damping_speed_mps`` so the
  boat at rest still has some yaw/sway damping).
* Surge damping is linear plus quadratic, Xu u + Xuu |u| u, calibrated so the
  maximum thrust gives the top speed; surge also feels the rigid-body
  centripetal term m v r.
* ``d_q`` = cross-flow drag in sway and yaw (strip theory, Cd ~ 1).
* Thrust vectoring by the outboard (Sec. 4.1, the issue): thrust T at steering
  angle delta (positive turns the boat CCW) gives surge T cos(delta), sway
  -T sin(delta) and yaw moment -x_p T sin(delta), with x_p ~ -L/2.

Integrated with semi-implicit Euler at the simulator's physics step; pure-Python
floats because 3x3 numpy calls would cost more than the arithmetic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from math import cos, sin, sqrt  # bound once: Hull.step runs five times a control tick

RHO_WATER = 1025.0


@dataclass(frozen=True, slots=True)
class HullParams:
    """Hull parameters.  Dimensions from Sec. 4.3 (16-ft Tracker); the rest are estimates, marked."""

    length_m: float = field(default=4.9, metadata={"range": (2.0, 20.0)})  # Sec. 4.3, 16 ft
    beam_m: float = field(default=1.73, metadata={"range": (0.5, 6.0)})  # 16-ft Tracker spec sheet
    draft_m: float = field(default=0.22, metadata={"range": (0.05, 2.0)})  # estimate
    block_coefficient: float = field(default=0.45, metadata={"range": (0.2, 0.9)})  # estimate, used by Clarke's formulas
    mass_kg: float = field(default=500.0, metadata={"range": (50.0, 1e5)})  # estimate: hull, 25 hp outboard, two crew
    radius_of_gyration_m: float = field(default=1.225, metadata={"range": (0.1, 10.0)})  # R66 = 0.25 L (Fossen)
    top_speed_mps: float = field(default=6.0, metadata={"range": (1.0, 20.0)})  # the issue: speed range up to ~6 m/s
    max_thrust_n: float = field(default=1500.0, metadata={"range": (10.0, 1e5)})  # estimate, with Xuu gives top speed
    surge_linear_damping: float = field(default=50.0, metadata={"range": (0.0, 1e4)})  # Xu, N s/m, estimate
    thruster_x_m: float = field(default=-2.45, metadata={"range": (-20.0, 0.0)})  # x_p = -L/2 (the issue)
    crossflow_drag_coefficient: float = field(default=1.0, metadata={"range": (0.0, 3.0)})  # Fossen 6.4, estimate
    # floor of U in the speed-scaled sway/yaw damping N(U), so the boat at rest keeps some
    min_damping_speed_mps: float = field(default=0.5, metadata={"range": (0.0, 5.0)})


@dataclass(slots=True)
class HullState:
    x: float = 0.0
    y: float = 0.0
    psi: float = 0.0
    u: float = 0.0
    v: float = 0.0
    r: float = 0.0


def _inverse3(m: list[list[float]]) -> list[list[float]]:
    a, b, c = m[0]
    d, e, f = m[1]
    g, h, i = m[2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return [
        [(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det],
        [(f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det],
        [(d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det],
    ]


class Hull:
    """The boat's rigid-body and hydrodynamic model; ``step`` advances it by dt."""

    def __init__(self, params: HullParams, state: HullState | None = None) -> None:
        p = params
        self.params = p
        self.state = state or HullState()
        L, B, T, Cb = p.length_m, p.beam_m, p.draft_m, p.block_coefficient
        m = p.mass_kg
        iz = m * p.radius_of_gyration_m**2
        # Clarke (1983) nondimensional derivatives (Fossen's clarke83).
        s = math.pi * (T / L) ** 2
        yvdot = -s * (1 + 0.16 * Cb * B / T - 5.1 * (B / L) ** 2)
        yrdot = -s * (0.67 * B / L - 0.0033 * (B / T) ** 2)
        nvdot = -s * (1.1 * B / L - 0.041 * (B / T))
        nrdot = -s * (1 / 12 + 0.017 * Cb * (B / T) - 0.33 * (B / L))
        yv = -s * (1 + 0.4 * Cb * (B / T))
        yr = -s * (-1 / 2 + 2.2 * (B / L) - 0.08 * (B / T))
        nv = -s * (1 / 2 + 2.4 * (T / L))
        nr = -s * (1 / 4 + 0.039 * (B / T) - 0.56 * (B / L))
        # Dimensionalize (Fossen 2021, App. D): mass-like terms by 0.5 rho L^3 (x L^4, L^5 for yaw),
        # damping-like terms by 0.5 rho L^2 U (x L^3, L^4 for yaw).
        k_m = 0.5 * RHO_WATER * L**3
        k_d = 0.5 * RHO_WATER * L**2
        self.mass_matrix = [
            [m + 0.1 * m, 0.0, 0.0],
            [0.0, m - yvdot * k_m, -yrdot * k_m * L],
            [0.0, -nvdot * k_m * L, iz - nrdot * k_m * L**2],
        ]
        self._minv = _inverse3(self.mass_matrix)
        # Linear sway/yaw damping per unit speed (N(U) = U * this).
        self._n_per_speed = (-yv * k_d, -yr * k_d * L, -nv * k_d * L, -nr * k_d * L**2)
        rho_cd = 0.5 * RHO_WATER * T * p.crossflow_drag_coefficient
        self._yvv = rho_cd * L
        self._nrr = rho_cd * 2.0 * (L / 2.0) ** 4 / 4.0
        self._xu = p.surge_linear_damping
        self._xuu = max(0.0, (p.max_thrust_n - self._xu * p.top_speed_mps) / p.top_speed_mps**2)
        self._mass = m
        mi = self._minv
        self._k = (
            self._xu, self._xuu, m, self._yvv, self._nrr, p.thruster_x_m, p.min_damping_speed_mps,
            *self._n_per_speed, mi[0][0], mi[1][1], mi[1][2], mi[2][1], mi[2][2],
        )

    def surge_drag(self, u: float) -> float:
        """Surge damping force at surge speed u (N), positive opposing forward motion."""
        return self._xu * u + self._xuu * abs(u) * u

    def step(
        self,
        dt: float,
        thrust_n: float,
        steer_rad: float,
        tau_env: tuple[float, float, float],
        current_xy: tuple[float, float],
    ) -> None:
        """Advance by dt with the given thrust, steering angle, environmental forces and current."""
        st = self.state
        u, v, r = st.u, st.v, st.r
        xu, xuu, mass, yvv, nrr, x_p, u_min, nyv, nyr, nnv, nnr, m00, m11, m12, m21, m22 = self._k
        fy_thrust = -thrust_n * sin(steer_rad)
        fx = thrust_n * cos(steer_rad) + tau_env[0] - (xu + xuu * abs(u)) * u + mass * v * r
        speed = sqrt(u * u + v * v)
        if speed < u_min:
            speed = u_min
        fy = fy_thrust + tau_env[1] - yvv * abs(v) * v - speed * (nyv * v + nyr * r)
        fn = x_p * fy_thrust + tau_env[2] - nrr * abs(r) * r - speed * (nnv * v + nnr * r)
        u += m00 * fx * dt
        v += (m11 * fy + m12 * fn) * dt
        r += (m21 * fy + m22 * fn) * dt
        psi = st.psi + r * dt
        c, s = cos(psi), sin(psi)
        st.x += (u * c - v * s + current_xy[0]) * dt
        st.y += (u * s + v * c + current_xy[1]) * dt
        if psi > math.pi:
            psi -= 2.0 * math.pi
        elif psi <= -math.pi:
            psi += 2.0 * math.pi
        st.psi = psi
        st.u, st.v, st.r = u, v, r

    def ground_velocity(self, current_xy: tuple[float, float]) -> tuple[float, float]:
        """Velocity over ground in ENU (m/s)."""
        st = self.state
        c, s = math.cos(st.psi), math.sin(st.psi)
        return (st.u * c - st.v * s + current_xy[0], st.u * s + st.v * c + current_xy[1])
