"""The sliding-mode controllers of Sec. 4.1.3 and 4.1.4, as pure steps.

Nominal input gains and their uncertainty (Eqs. 4-3a/b, 4-12a/b):
    b_hat = sqrt(b_min b_max),  beta = sqrt(b_max / b_min)

Surge-speed SMC (Eqs. 4-5a, 4-6a, 4-7, 4-8a, 4-9a), on the speed along the
active segment xbar_dot and its desired profile (xbar_dot_d, xbar_ddot_d):
    x~_s  = integral (xbar_dot - xbar_dot_d) dt                       (4-5a)
    s_1   = (d/dt + lambda_s)^2 integral x~_s dt
          = (xbar_dot - xbar_dot_d) + 2 lambda_s x~_s + lambda_s^2 integral x~_s   (4-6a)
    u_1eq = [ -fhat_s + xbar_ddot_d - 2 lambda_s x~_s' - lambda_s^2 x~_s ] / b_hat_1   (4-8a)
    k_1   = beta_1 (eta_s + F_s) + |beta_1 - 1| |fhat_s + 2 lambda_s x~_s' + lambda_s^2 x~_s - xbar_ddot_d|   (4-9a)
    u_1   = u_1eq - (k_1 / b_hat_1) sat(s_1 / Phi_1)                  (4-7 with sat)
    Phi_1 = max(phi, k_1 / omega_s)   with boundary_layer_bandwidth_per_s = omega_s > 0
  The layer widens with k_1 so that the switching term's gain inside it, k_1 / Phi_1, never exceeds
  omega_s: a layer that scales with k, as in Slotine & Li's balance condition (Applied Nonlinear
  Control, 1991, Sec. 7.2), with a bandwidth of its own rather than lambda_s.  k_1 grows with
  |fhat_s| = c v^2: with a fixed layer the loop's gain at 4.5 m/s would be about twice that at 3.

Heading SMC (Eqs. 4-5b, 4-6b, 4-7, 4-8b, 4-9b), heading error wrapped to (-pi, pi]
(optionally with the integral surface and the nominal yaw model, see HeadingSmcParams):
    x~_h  = psi - psi_d                                              (4-5b)
    s_2   = x~_h' + lambda_h x~_h                                     (4-6b)
    u_2eq = [ -fhat_h + psi_ddot_d - lambda_h x~_h' ] / b_hat_2       (4-8b)
    k_2   = beta_2 (eta_h + F_h) + |beta_2 - 1| |fhat_h + lambda_h x~_h' - psi_ddot_d|   (4-9b)
    u_2   = u_2eq - (k_2 / b_hat_2) sat(s_2 / Phi_2)

Generic SMC of the throttle arm and the steering wheel on encoder feedback
(Eqs. 4-11 to 4-19), used for point-to-point moves, prescribed profiles, the
recovery deceleration profile and, in the cascade, to follow the angle the
tracking SMCs ask for:
    x~    = theta - theta_d                                          (4-14)
    s     = x~' + lambda x~                                          (4-13)
    u_eq  = [ -fhat + theta_ddot_d - lambda x~' ] / b_hat            (4-16, with the desired acceleration)
    k     = beta (eta + F) + |beta - 1| |fhat + lambda x~' - theta_ddot_d|   (4-18)
    u     = u_eq - (k / b_hat) sat(s / phi)                          (4-19)
  and, by default, with the integral surface of Eq. 4-6a's form in place of 4-13
  (see ``GenericSmcParams``): s = x~' + 2 lambda x~ + lambda^2 integral x~,
  u_eq = [ -fhat + theta_ddot_d - 2 lambda x~' - lambda^2 x~ ] / b_hat, the integral running only
  while |x~| is inside a window.  fhat carries the gearhead's Coulomb friction and, on the wheel, the
  outboard's centering load (GenericSmcParams).

Every output saturates (the servo voltages at +-10 V, Sec. 4.1.2).  Where the
tracking SMC's u is an actuator angle (the cascade), it also saturates at the
actuator's safe envelope.  The surge SMC's integrators stop integrating while
the output is saturated in the direction of the error (conditional
integration), so a long saturation does not wind them up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Final, Protocol

from common.records import Record
from common.signals import RAD_PER_DEG, wrap_pi
from observers.common import sat


class SmcOutput(Record):
    _fields = ("u", "u_eq", "s", "k", "saturated")
    u: Final[float]
    u_eq: Final[float]
    s: Final[float]
    k: Final[float]
    saturated: Final[bool]

    def __init__(self, u: float, u_eq: float, s: float, k: float, saturated: bool) -> None:
        self.u = u
        self.u_eq = u_eq
        self.s = s
        self.k = k
        self.saturated = saturated


class SlidingLawParams(Protocol):
    """What ``sliding_law`` reads of an SMC's parameters (the boat's three SMCs, the arm's joints)."""

    @property
    def b_min(self) -> float: ...
    @property
    def b_max(self) -> float: ...
    @property
    def eta(self) -> float: ...
    @property
    def model_error_bound(self) -> float: ...
    @property
    def phi(self) -> float: ...
    @property
    def output_min(self) -> float: ...
    @property
    def output_max(self) -> float: ...


def nominal_gain(b_min: float, b_max: float) -> tuple[float, float]:
    """(b_hat, beta) of Eqs. 4-3a/b and 4-12a/b."""
    return math.sqrt(b_min * b_max), math.sqrt(b_max / b_min)


def sliding_law(
    s: float, shaped: float, f_hat: float, accel_d: float, p: SlidingLawParams,
    offset: float = 0.0, output_min: float | None = None, bandwidth: float = 0.0,
) -> tuple[float, SmcOutput]:
    """Eqs. 4-7/4-8/4-9 (and 4-15/4-16/4-18) shared by the three SMCs, sat(s/phi) for sgn(s).

    ``shaped`` is the surface's own feedback term (lambda x~' for Eq. 4-6b/4-13, 2 lambda x~' +
    lambda^2 x~ for the (d/dt + lambda)^2 surfaces), so u_eq = (-fhat + x_d'' - shaped) / b_hat and
    k = beta (eta + F) + |beta - 1| |fhat + shaped - x_d''|.  Returns the unclamped u and the output.
    """
    b_hat, beta = nominal_gain(p.b_min, p.b_max)
    u_eq = (-f_hat + accel_d - shaped) / b_hat
    k = beta * (p.eta + p.model_error_bound) + abs(beta - 1.0) * abs(f_hat + shaped - accel_d)
    phi = p.phi if bandwidth <= 0.0 or k <= p.phi * bandwidth else k / bandwidth
    u_raw = u_eq - (k / b_hat) * sat(s / phi) + offset
    lo = p.output_min if output_min is None else output_min
    u = min(p.output_max, max(lo, u_raw))
    return u_raw, SmcOutput(u, u_eq, s, k, u != u_raw)


def _bounds_problem(b_min: float, b_max: float, u_min: float, u_max: float) -> str | None:
    if not 0.0 < b_min <= b_max:
        return f"need 0 < b_min ({b_min}) <= b_max ({b_max})"
    if u_min >= u_max:
        return f"output_min ({u_min}) must be below output_max ({u_max})"
    return None


@dataclass(frozen=True, slots=True)
class SurgeSmcParams:
    # lambda_s of the surface s_1 (Eq. 4-6a)
    lambda_s: float = field(default=0.15, metadata={"range": (0.0, 100.0), "unit": "1/s"})
    eta: float = field(default=0.02, metadata={"range": (0.0, 100.0)})  # eta_s of k_1, Eq. 4-9a (m/s^2)
    model_error_bound: float = field(default=0.1, metadata={"range": (0.0, 100.0)})  # F_s
    b_min: float = 0.03
    b_max: float = 0.09  # upper bound of the input gain b_1 (Eq. 4-3a), units of b_min
    # boundary layer Phi_1 of sat(s_1 / Phi_1), m/s (widened by boundary_layer_bandwidth_per_s)
    phi: float = field(default=1.0, metadata={"range": (1e-6, 100.0)})
    f_hat: float = 0.0  # constant part of the nominal model fhat_s (Eq. 4-8a), m/s^2
    # Nominal drag: fhat_s = f_hat - c xbar_dot |xbar_dot| (quadratic hull resistance over mass, 1/m),
    # so the throttle that holds a speed comes from u_eq rather than from the integrators alone.
    # 0 gives fhat_s = f_hat, as in the dissertation.
    drag_coefficient_per_m: float = field(default=0.05, metadata={"range": (0.0, 10.0)})
    output_offset: float = 0.0  # added to u (e.g. the throttle dead band in the cascade)
    output_min: float = -10.0  # lower limit of u (throttle deg in the cascade, volts in the direct structure)
    output_max: float = 10.0  # upper limit of u (throttle deg in the cascade, volts in the direct structure)
    # First-order low-pass (time constant, s) on the measured speed before the law: the observer's
    # speed steps at each 10 Hz fix, and the law's gain of ~10 throttle deg per m/s of speed error
    # (2 lambda_s / b_hat from u_eq plus k / (b_hat phi)) turned those steps into throttle-arm
    # reversals several times a second.  0 (this default) feeds the speed straight in, as the
    # dissertation does; configs/default.toml sets 0.5 s (docs/design.md).
    speed_filter_tau_s: float = field(default=0.0, metadata={"range": (0.0, 10.0)})
    # omega_s, 1/s: the layer is max(phi, k / omega_s), so the gain inside it is at most omega_s;
    # 0 (this default) keeps phi fixed, as the dissertation does.
    boundary_layer_bandwidth_per_s: float = field(default=0.0, metadata={"range": (0.0, 100.0)})

    def validate(self) -> str | None:
        return _bounds_problem(self.b_min, self.b_max, self.output_min, self.output_max)


class SurgeSmcState(Record):
    _fields = ("x_s", "x_s_int", "speed_f")
    x_s: Final[float]  # x~_s = integral of the speed error (4-5a)
    x_s_int: Final[float]  # integral of x~_s
    speed_f: Final[float | None]  # the low-passed speed (speed_filter_tau_s), None before the first step

    def __init__(self, x_s: float = 0.0, x_s_int: float = 0.0, speed_f: float | None = None) -> None:
        self.x_s = x_s
        self.x_s_int = x_s_int
        self.speed_f = speed_f


def surge_smc_step(
    state: SurgeSmcState, speed: float, speed_d: float, accel_d: float, p: SurgeSmcParams, dt: float,
    floor: float | None = None,
) -> tuple[SurgeSmcState, SmcOutput]:
    """One step of the surge SMC.  ``floor`` raises output_min for this step (the steerage floor of
    the cascade, ``SteerageParams``); the integrators treat it as the output's limit."""
    lam = p.lambda_s
    tau = p.speed_filter_tau_s
    if tau > 0.0:  # backward-Euler first-order low-pass, started at the first speed it sees
        speed_f = speed if state.speed_f is None else state.speed_f + dt / (tau + dt) * (speed - state.speed_f)
        speed = speed_f
    else:
        speed_f = None
    e = speed - speed_d  # x~_s'
    x_s, x_s_int = state.x_s, state.x_s_int
    s = e + 2.0 * lam * x_s + lam * lam * x_s_int
    f_hat = p.f_hat - p.drag_coefficient_per_m * speed * abs(speed)
    lo = p.output_min if floor is None or floor < p.output_min else min(floor, p.output_max)
    u_raw, out = sliding_law(
        s, 2.0 * lam * e + lam * lam * x_s, f_hat, accel_d, p, p.output_offset, lo, p.boundary_layer_bandwidth_per_s
    )
    # Conditional integration: hold the integrators when saturated and the error would push further.
    if not (out.saturated and ((u_raw > p.output_max and e < 0.0) or (u_raw < lo and e > 0.0))):
        x_s_int += x_s * dt
        x_s += e * dt
    return SurgeSmcState(x_s, x_s_int, speed_f), out


@dataclass(frozen=True, slots=True)
class HeadingSmcParams:
    """Heading SMC; u is the wheel angle (deg) in the cascade, volts in the direct structure.

    b (rad/s^2 of yaw acceleration per unit of u) measured on the simulated hull, wheel deg ->
    initial yaw acceleration: 0.0017 at 1.5 m/s, 0.0027 at 2 m/s, 0.0051 at 3 m/s.  The default
    b_min, b_max put b_hat below that on purpose: 1/b_hat is the loop gain, and a higher one
    was measured to track the turns better (scheduling b_hat with speed^2 was tried and did not).
    """

    # lambda_h of the surface s_2 (Eq. 4-6b, or the integral surface)
    lambda_h: float = field(default=0.3, metadata={"range": (0.0, 100.0), "unit": "1/s"})
    eta: float = field(default=0.01, metadata={"range": (0.0, 100.0)})  # eta_h of k_2, Eq. 4-9b (rad/s^2)
    model_error_bound: float = field(default=0.03, metadata={"range": (0.0, 100.0)})  # F_h
    b_min: float = 0.0008
    b_max: float = 0.0033  # upper bound of the input gain b_2 (Eq. 4-3b), units of b_min
    phi: float = field(default=0.1, metadata={"range": (1e-6, 100.0)})
    f_hat: float = 0.0  # constant part of the nominal model fhat_h (Eq. 4-8b), rad/s^2
    # Nominal yaw model on the reference: fhat_h = f_hat - psi_d' / T (first-order Nomoto, T the
    # yaw time constant), so a steady turn gets its wheel angle from u_eq instead of from an error.
    # 0 disables it (fhat_h = f_hat, as in the dissertation).
    yaw_time_constant_s: float = field(default=1.5, metadata={"range": (0.0, 100.0)})
    # Integral surface s_2 = x~_h' + 2 lambda x~_h + lambda^2 integral x~_h (Eq. 4-6a's form) instead of
    # Eq. 4-6b: wind and current put a steady yaw moment on the boat, which Eq. 4-6b can only answer
    # with a steady heading error.  The integral runs only while |x~_h| < integral_window_deg (not in
    # the middle of a turn) and the output is not saturated.
    integral_surface: bool = True
    # the integral of x~_h runs only while |x~_h| is below this
    integral_window_deg: float = field(default=15.0, metadata={"range": (0.0, 180.0)})
    output_min: float = -10.0  # lower limit of u (wheel deg in the cascade, volts in the direct structure)
    output_max: float = 10.0  # upper limit of u (wheel deg in the cascade, volts in the direct structure)

    def validate(self) -> str | None:
        return _bounds_problem(self.b_min, self.b_max, self.output_min, self.output_max)


class HeadingSmcState(Record):
    _fields = ("error_integral",)
    error_integral: Final[float]  # integral of x~_h (rad s), with integral_surface

    def __init__(self, error_integral: float = 0.0) -> None:
        self.error_integral = error_integral


def heading_smc_step(
    state: HeadingSmcState,
    psi: float,
    psi_rate: float,
    psi_d: float,
    psi_rate_d: float,
    psi_accel_d: float,
    p: HeadingSmcParams,
    dt: float,
) -> tuple[HeadingSmcState, SmcOutput]:
    lam = p.lambda_h
    e = wrap_pi(psi - psi_d)  # x~_h, wrapped where it is compared
    ed = psi_rate - psi_rate_d
    if p.integral_surface:
        s = ed + 2.0 * lam * e + lam * lam * state.error_integral
        shaped = 2.0 * lam * ed + lam * lam * e
    else:
        s = ed + lam * e
        shaped = lam * ed
    f_hat = p.f_hat - (psi_rate_d / p.yaw_time_constant_s if p.yaw_time_constant_s > 0.0 else 0.0)
    _, out = sliding_law(s, shaped, f_hat, psi_accel_d, p)
    new_state = state
    if p.integral_surface and not out.saturated and abs(e) < p.integral_window_deg * RAD_PER_DEG:
        new_state = HeadingSmcState(state.error_integral + e * dt)
    return new_state, out


@dataclass(frozen=True, slots=True)
class GenericSmcParams:
    """Generic SMC of one servo axis (angles in deg, rates in deg/s, b in deg/s^2 per volt).

    ``integral_surface`` replaces Eq. 4-13's s = x~' + lambda x~ by the surge SMC's form
    (d/dt + lambda)^2 integral x~ = x~' + 2 lambda x~ + lambda^2 integral x~ (Eq. 4-6a).  Measured
    reason: with the encoder read at 100 Hz over CAN, the proportional gain that breaks the
    gearhead's static friction (about 0.65 V) within 1 deg makes the velocity loop ring at ~10 Hz
    (a +-10 V limit cycle); a gain low enough to be stable leaves a ~20 deg dead zone.  The
    integral term removes the friction offset at a velocity-loop bandwidth the sampling allows.
    The integral runs only while |x~| < ``integral_window_deg`` (as the heading SMC's): an error
    integrated while the wheel lagged a fast profile by 20-30 deg wound up and carried the wheel past
    its envelope when it arrived.  The window is wider than the band in which the proportional part
    alone leaves the gearhead stuck by static friction (~6 deg), so no dead zone is left.
    """

    # lambda of the surface s (Eq. 4-13, or the integral surface)
    lambda_gen: float = field(default=3.0, metadata={"range": (0.0, 1000.0), "unit": "1/s"})
    eta: float = field(default=10.0, metadata={"range": (0.0, 1e6)})  # eta of k, Eq. 4-18 (deg/s^2)
    model_error_bound: float = field(default=300.0, metadata={"range": (0.0, 1e6)})  # F_gen, deg/s^2
    b_min: float = 200.0  # deg/s^2 per volt
    b_max: float = 600.0  # upper bound of the input gain b (Eq. 4-12a/b), deg/s^2 per volt
    phi: float = field(default=140.0, metadata={"range": (1e-6, 1e6)})  # deg/s
    f_hat: float = 0.0  # constant part of the nominal model fhat (Eq. 4-16), deg/s^2
    # Nominal Coulomb friction of the gearhead: fhat_gen = f_hat - c sgn(theta_d') while the profile
    # moves (deg/s^2), so a slow profile (the recovery's) does not stick and then lurch.  0 disables it.
    coulomb_friction_deg_s2: float = field(default=200.0, metadata={"range": (0.0, 1e5)})
    # Nominal centering load (the outboard's steering torque on the wheel): fhat_gen -= c theta, in
    # deg/s^2 per deg (1/s^2).  0 disables it.
    centering_per_s2: float = field(default=0.0, metadata={"range": (0.0, 1e4)})
    # s = x~' + 2 lambda x~ + lambda^2 integral x~ (Eq. 4-6a's form) in place of Eq. 4-13
    integral_surface: bool = True
    # the integral of x~ runs only while |x~| is below this
    integral_window_deg: float = field(default=8.0, metadata={"range": (0.0, 360.0)})
    output_min: float = -10.0  # servo volts
    output_max: float = 10.0  # servo volts

    def validate(self) -> str | None:
        return _bounds_problem(self.b_min, self.b_max, self.output_min, self.output_max)


class GenericSmcState(Record):
    _fields = ("error_integral",)
    error_integral: Final[float]  # integral of x~ (used with integral_surface)

    def __init__(self, error_integral: float = 0.0) -> None:
        self.error_integral = error_integral


def generic_smc_step(
    state: GenericSmcState,
    theta: float,
    theta_rate: float,
    theta_d: float,
    theta_rate_d: float,
    theta_accel_d: float,
    p: GenericSmcParams,
    dt: float,
) -> tuple[GenericSmcState, SmcOutput]:
    lam = p.lambda_gen
    e = theta - theta_d
    ed = theta_rate - theta_rate_d
    if p.integral_surface:
        ei = state.error_integral
        s = ed + 2.0 * lam * e + lam * lam * ei
        shaped = 2.0 * lam * ed + lam * lam * e  # s' - x~'' without the plant
    else:
        s = ed + lam * e
        shaped = lam * ed
    f_hat = p.f_hat - p.centering_per_s2 * theta
    if theta_rate_d > 1e-6:
        f_hat -= p.coulomb_friction_deg_s2
    elif theta_rate_d < -1e-6:
        f_hat += p.coulomb_friction_deg_s2
    u_raw, out = sliding_law(s, shaped, f_hat, theta_accel_d, p)
    new_state = state
    in_window = abs(e) < p.integral_window_deg
    if p.integral_surface and in_window and not (out.saturated and (u_raw > p.output_max) == (e < 0.0)):
        new_state = GenericSmcState(state.error_integral + e * dt)
    return new_state, out


class ProfileState(Record):
    _fields = ("position", "velocity", "acceleration")
    position: Final[float]
    velocity: Final[float]
    acceleration: Final[float]

    def __init__(self, position: float, velocity: float, acceleration: float) -> None:
        self.position = position
        self.velocity = velocity
        self.acceleration = acceleration


def rate_limited_profile(
    state: ProfileState, target: float, max_velocity: float, max_accel: float, dt: float
) -> ProfileState:
    """A smooth move toward ``target`` within velocity and acceleration limits (trapezoidal velocity).

    Used for the recovery deceleration profile (throttle arm back to neutral,
    Sec. 4.1.1/4.1.4), for the cascade's setpoints, and for point-to-point moves.
    It brakes in time, in discrete time: the speed never exceeds the largest
    speed from which steps of ``max_accel * dt`` stop it within the remaining
    distance, v_b = a dt (sqrt(1/4 + 2 |e| / (a dt^2)) - 1/2), so it arrives
    without overshoot and its last step into the target is within the limits.
    """
    err = target - state.position
    v = state.velocity
    adt = max_accel * dt
    if err == 0.0:  # at the target: only the last of the speed is left to take off, within the limit
        if v == 0.0:
            return ProfileState(target, 0.0, 0.0)
        dv = max(-adt, min(adt, -v))
        return ProfileState(target, v + dv, dv / dt if dt > 0 else 0.0)
    if max_accel > 0.0 and dt > 0.0:
        v_brake = adt * (math.sqrt(0.25 + 2.0 * abs(err) / (adt * dt)) - 0.5)
    else:
        v_brake = max_velocity
    v_target = math.copysign(min(max_velocity, v_brake), err)
    dv = max(-adt, min(adt, v_target - v))
    v_new = v + dv
    pos = state.position + v_new * dt
    if (target - pos) * err <= 0.0:  # reached: hold the target; any speed left decays next step
        pos = target
    return ProfileState(pos, v_new, dv / dt if dt > 0 else 0.0)


@dataclass(frozen=True, slots=True)
class HeadingReferenceParams:
    """Second-order reference model for psi_d with rate and acceleration limits (Fossen 2021, Sec. 12.1)."""

    natural_frequency: float = field(default=0.6, metadata={"range": (0.01, 20.0), "unit": "rad/s"})  # w_n
    damping_ratio: float = field(default=1.0, metadata={"range": (0.1, 5.0)})  # zeta
    # limit on psi_d' (also the path planner's turn-rate limit, supervisor.turn_limits)
    max_rate_deg_s: float = field(default=15.0, metadata={"range": (0.1, 360.0)})
    max_accel_deg_s2: float = field(default=10.0, metadata={"range": (0.1, 3600.0)})  # limit on psi_d''
    # The boat cannot turn tighter than this at full lock (about 9 m on the simulated hull at any
    # speed), so the reference never asks for a yaw rate above speed / radius.
    min_turn_radius_m: float = field(default=10.0, metadata={"range": (0.0, 1000.0)})


def heading_reference_step(
    state: ProfileState, psi_target: float, p: HeadingReferenceParams, dt: float, speed: float | None = None,
    rate_target: float = 0.0,
) -> ProfileState:
    """psi_d, psi_d', psi_d'' smoothly following the guidance's heading (wrapped error).

    ``rate_target`` is the target's own rate (a planned arc's curvature times the speed): with it
    psi_d'' = wn^2 (psi_t - psi_d) + 2 zeta wn (psi_t' - psi_d'), so a heading that turns at a steady
    rate is followed without the ramp lag 2 zeta psi_t' / wn (24 deg at 0.125 rad/s); 0 gives the
    model without it."""
    wn, zeta = p.natural_frequency, p.damping_ratio
    r_max, a_max = p.max_rate_deg_s * RAD_PER_DEG, p.max_accel_deg_s2 * RAD_PER_DEG
    if speed is not None and p.min_turn_radius_m > 0.0:
        r_max = min(r_max, max(abs(speed), 0.5) / p.min_turn_radius_m)
    err = wrap_pi(psi_target - state.position)
    acc = wn * wn * err - 2.0 * zeta * wn * (state.velocity - rate_target)
    acc = max(-a_max, min(a_max, acc))
    vel = max(-r_max, min(r_max, state.velocity + acc * dt))
    pos = wrap_pi(state.position + vel * dt)
    return ProfileState(pos, vel, acc)


class RateEstimator:
    """Angle rate from successive samples: finite difference through a first-order low-pass."""

    def __init__(self, cutoff_hz: float = 15.0) -> None:
        self.tau = 1.0 / (2.0 * math.pi * cutoff_hz)
        self.rate = 0.0
        self._last: tuple[float, float] | None = None

    def update(self, t: float, angle: float) -> float:
        if self._last is not None:
            dt = t - self._last[0]
            if dt > 0.0:
                raw = (angle - self._last[1]) / dt
                alpha = dt / (self.tau + dt)
                self.rate += alpha * (raw - self.rate)
        self._last = (t, angle)
        return self.rate
