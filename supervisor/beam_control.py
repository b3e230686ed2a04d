"""The structural controllers of Sec. 2.3 for the pinned-free beam, as pure steps (no I/O).

Mastory, C. G., *Non-linear robust observers for systems with non-collocated sensors and actuators*,
PhD dissertation, Wayne State University, 2014: Sec. 2.3 and Table 2-2.

Sliding-mode controller (Sec. 2.3.1) on the deflection at the sensor, w = w_PF(x*, t), with the
nominal model w'' = f_2 + B_2 T (Eq. 2-17):
    B_2_hat = sqrt(B_2min B_2max),   beta = sqrt(B_2max / B_2min)                      (2-18b)
    s       = w' + lambda w                                                           (2-19)
    T_eq    = -(f_2_hat + lambda w') / B_2_hat                                         (2-21)
    k       = beta (F_2 + eta) + |beta - 1| |f_2_hat + lambda w'|                      (2-22, with equality)
    T       = [T_eq - (k / B_2_hat) sat(s / phi)] g_PF                                 (2-20 with sat, 2-23)
g_PF = +1 is Eq. 2-20; g_PF = -1 where the sensor and the actuator are on opposite sides of the
nodal line (the sign is read from the phase maps and locked once the sensor is placed).

Active damping controller (Sec. 2.3.2), on the modal velocities at the sensor
w_i'(x*, t) = Phi_i(x*) q_i'(t):
    T   = -sum_i K_i w_i'(x*, t) = -sum_i K_bar_i q_i'                                  (2-24)
    K_i = K_bar_i / |Phi_i(x*)| sgn(Phi_i(x*))                                         (2-26)
with K_bar_1 < 0, K_bar_2 > 0 (the Routh-Hurwitz ranges).  With Eq. 2-26, K_i Phi_i(x*) = K_bar_i
whatever x* is: the closed loop (Eq. 2-25) does not depend on the sensor's place.

The gains are checked when made (phi, lambda, B_2min, B_2max > 0, B_2min <= B_2max, F_2, eta >= 0;
one K_bar_i per mode): a ValueError names the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.numeric import ordered_sum
from observers.common import sat


@dataclass(frozen=True, slots=True)
class SlidingModeGains:
    """Table 2-2, sliding-mode controller."""

    f2_hat: float = 0.0
    f2_bound: float = 1e4  # F_2
    b2_min: float = 10.0
    b2_max: float = 500.0
    lam: float = 5.0  # lambda_PF, 1/s
    eta: float = 100.0
    phi: float = 0.001  # boundary layer, m/s

    def __post_init__(self) -> None:
        for name, low, strict in (
            ("b2_min", 0.0, True),
            ("b2_max", 0.0, True),
            ("lam", 0.0, True),
            ("phi", 0.0, True),
            ("f2_bound", 0.0, False),
            ("eta", 0.0, False),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and (value > low if strict else value >= low)):
                raise ValueError(f"SlidingModeGains.{name} must be {'>' if strict else '>='} 0, got {value!r}")
        if not math.isfinite(self.f2_hat):
            raise ValueError(f"SlidingModeGains.f2_hat must be finite, got {self.f2_hat!r}")
        if self.b2_min > self.b2_max:
            raise ValueError(f"SlidingModeGains.b2_min ({self.b2_min:g}) must be <= b2_max ({self.b2_max:g})")

    @property
    def b2_hat(self) -> float:
        return math.sqrt(self.b2_min * self.b2_max)

    @property
    def beta(self) -> float:
        return math.sqrt(self.b2_max / self.b2_min)


@dataclass(frozen=True, slots=True)
class SlidingModeOutput:
    torque: float  # T(0, t), N m
    torque_eq: float  # T_eq (Eq. 2-21)
    s: float  # the sliding variable (Eq. 2-19)
    k: float  # the switching gain (Eq. 2-22)


def sliding_mode_torque(w: float, w_dot: float, gains: SlidingModeGains, sign: int = 1) -> SlidingModeOutput:
    """Eqs. 2-19..2-23: the torque at the pin from the deflection (and its rate) at the sensor;
    ``sign`` is g_PF (+1: Eq. 2-20; -1: Eq. 2-23 with the sensor beyond the nodal line)."""
    if sign not in (1, -1):
        raise ValueError("g_PF is +1 or -1")
    s = w_dot + gains.lam * w
    nominal = gains.f2_hat + gains.lam * w_dot
    torque_eq = -nominal / gains.b2_hat
    k = gains.beta * (gains.f2_bound + gains.eta) + abs(gains.beta - 1.0) * abs(nominal)
    torque = (torque_eq - k / gains.b2_hat * sat(s / gains.phi)) * sign
    return SlidingModeOutput(torque, torque_eq, s, k)


@dataclass(frozen=True, slots=True)
class ActiveDampingGains:
    """Table 2-2, active damping controller: K_bar_1, K_bar_2 (N m s)."""

    k_bar: tuple[float, ...] = (-96.0, 140.0)

    def __post_init__(self) -> None:
        if not self.k_bar or not all(math.isfinite(k) for k in self.k_bar):
            raise ValueError(f"ActiveDampingGains.k_bar must be one or more finite gains, got {self.k_bar!r}")


def active_damping_sensor_gains(
    gains: ActiveDampingGains, mode_shapes_at_sensor: tuple[float, ...]
) -> tuple[float, ...]:
    """K_i of Eq. 2-26 from K_bar_i and Phi_i(x*); a sensor on a node of mode i cannot see it."""
    if len(mode_shapes_at_sensor) != len(gains.k_bar):
        raise ValueError(
            f"mode_shapes_at_sensor: {len(mode_shapes_at_sensor)} shapes for {len(gains.k_bar)} gains "
            "(ActiveDampingGains.k_bar): one Phi_i(x*) per gain"
        )
    if any(p == 0.0 for p in mode_shapes_at_sensor):
        raise ValueError("the sensor is on a node of a mode it must damp")
    return tuple(kb / abs(p) * math.copysign(1.0, p) for kb, p in zip(gains.k_bar, mode_shapes_at_sensor))


def active_damping_torque(
    modal_velocities_at_sensor: tuple[float, ...], sensor_gains: tuple[float, ...]
) -> float:
    """Eq. 2-24: T = -sum_i K_i w_i'(x*, t)."""
    if len(modal_velocities_at_sensor) != len(sensor_gains):
        raise ValueError(
            f"modal_velocities_at_sensor: {len(modal_velocities_at_sensor)} velocities for "
            f"{len(sensor_gains)} sensor_gains"
        )
    return -ordered_sum(k * v for k, v in zip(sensor_gains, modal_velocities_at_sensor))
