"""Throttle-arm and steering-wheel servo axes, the outboard's thrust map, encoders and DAC.

Each axis (Sec. 4.3, Table 4-1): a 12 V DC motor (Faulhaber 3564 K 012 B) with a
415:1 planetary gearhead (38/2), driven by a +-10 V analog servo amplifier
(AMC B15A8) in current mode, so the command voltage sets motor torque.  At the
gearhead output:

    J theta'' = k_v * v_dac * (1 -/+ omega/omega_0) - b omega - friction - k_load theta

* torque per volt ``k_v`` and reflected inertia ``J`` are estimates from the
  motor's data (rotor inertia x 415^2 plus the linkage); the back-EMF limit is
  modelled by the available torque falling to zero at the no-load speed;
* Coulomb and static friction (stick-slip): a small voltage does not move the
  axis, as on the real gearhead;
* hard end stops (the axis stops dead, inelastic);
* the DAC is 16-bit over +-10 V (quantized command), with a watchdog that zeroes
  both outputs when no command frame has arrived for ``watchdog_s``;
* the encoder is 100 pulses/rev on the motor shaft -> 0.008675 deg/pulse at the
  output (Table 4-1), counted by a 24-bit up/down counter that wraps.

Throttle-arm angle -> thrust: a neutral dead band (the shift detent), forward
thrust growing to ``max_thrust`` at ``full_deg``, reverse with a fraction of it,
and a first-order engine/propeller lag.  Wheel angle -> outboard angle through
the steering ratio (about +-30 deg of outboard).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.signals import DEG_PER_RAD, RAD_PER_DEG

COUNTER_MODULUS = 1 << 24


@dataclass(frozen=True, slots=True)
class ServoAxisParams:
    """One servo axis at the gearhead output.  Values are estimates unless marked."""

    # k_v: gearhead-output torque per amplifier volt (current mode)
    torque_per_volt_nm: float = field(default=2.0, metadata={"range": (0.01, 100.0), "unit": "N m/V"})
    inertia_kg_m2: float = field(default=0.27, metadata={"range": (1e-4, 100.0)})  # 1.25e-6 kg m^2 x 415^2 + linkage
    # omega_0: the back-EMF limit, where the available torque falls to zero
    no_load_speed_deg_s: float = field(default=100.0, metadata={"range": (1.0, 2000.0)})
    viscous_nm_s_per_rad: float = field(default=0.5, metadata={"range": (0.0, 100.0)})  # b: viscous friction
    coulomb_nm: float = field(default=1.0, metadata={"range": (0.0, 100.0)})  # Coulomb friction while moving
    # at rest the axis stays stuck while the drive torque is at most this
    static_nm: float = field(default=1.3, metadata={"range": (0.0, 100.0)})
    # k_load: a load spring toward 0 deg (the - k_load theta term)
    load_spring_nm_per_rad: float = field(default=0.0, metadata={"range": (0.0, 1000.0)})
    min_deg: float = -60.0  # end stop
    max_deg: float = 60.0  # end stop

    def validate(self) -> str | None:
        if self.min_deg >= self.max_deg:
            return f"min_deg ({self.min_deg}) must be below max_deg ({self.max_deg})"
        return None


@dataclass(frozen=True, slots=True)
class OutboardParams:
    """Throttle-arm angle -> thrust and wheel angle -> outboard angle.  Estimates."""

    # no thrust while |throttle arm| is within this (the shift detent)
    dead_band_deg: float = field(default=10.0, metadata={"range": (0.0, 45.0)})
    # the throttle-arm angle of full thrust ([sim.hull] max_thrust_n)
    full_forward_deg: float = field(default=55.0, metadata={"range": (1.0, 90.0)})
    # thrust = max x ((|arm| - dead band) / (full - dead band))^exponent
    thrust_exponent: float = field(default=1.3, metadata={"range": (0.5, 3.0)})
    # reverse thrust as a fraction of forward at the same arm angle
    reverse_fraction: float = field(default=0.4, metadata={"range": (0.0, 1.0)})
    # time constant of the first-order engine/propeller lag (0: none)
    engine_lag_s: float = field(default=0.4, metadata={"range": (0.0, 5.0)})
    wheel_to_outboard_ratio: float = field(default=4.0, metadata={"range": (0.5, 50.0)})  # wheel deg per outboard deg
    max_outboard_deg: float = field(default=30.0, metadata={"range": (1.0, 60.0)})  # outboard angle limit


class ServoAxis:
    """The motor, gearhead, linkage and end stops of one axis."""

    def __init__(self, params: ServoAxisParams, angle_deg: float = 0.0) -> None:
        self.params = params
        self.theta = math.radians(angle_deg)
        self.omega = 0.0
        self._min = math.radians(params.min_deg)
        self._max = math.radians(params.max_deg)
        self._omega0 = math.radians(params.no_load_speed_deg_s)
        self.stuck = False  # fault injection: a seized gearhead
        # The parameters ``step`` reads, copied once (the params are frozen): the world steps two
        # axes five times per control tick, and attribute reads of the params cost more than the
        # arithmetic.  The values and the expressions are the same as reading ``self.params``.
        self._kv = params.torque_per_volt_nm
        self._k_load = params.load_spring_nm_per_rad
        self._static = params.static_nm
        self._coulomb = params.coulomb_nm
        self._inertia = params.inertia_kg_m2
        # The viscous term's denominator 1 + dt b / J depends on dt only: kept for the last dt.
        self._den_dt = math.nan
        self._den = 1.0

    @property
    def angle_deg(self) -> float:
        return self.theta * DEG_PER_RAD  # math.degrees

    def step(self, dt: float, volts: float) -> None:
        if self.stuck:
            self.omega = 0.0
            return
        omega = self.omega
        tau_cmd = self._kv * volts
        # Back-EMF: the available torque falls to zero at the no-load speed in the direction of motion.
        if tau_cmd * omega > 0.0:
            tau_cmd *= max(0.0, 1.0 - abs(omega) / self._omega0)
        tau_drive = tau_cmd - self._k_load * self.theta
        static = self._static
        if omega == 0.0 and abs(tau_drive) <= static:
            return  # stuck by static friction
        friction = self._coulomb * (1.0 if omega > 0.0 else -1.0 if omega < 0.0 else math.copysign(1.0, tau_drive))
        # Semi-implicit in the viscous term: stable for any dt.
        inertia = self._inertia
        if dt != self._den_dt:
            self._den_dt = dt
            self._den = 1.0 + dt * self.params.viscous_nm_s_per_rad / inertia
        new_omega = (omega + dt * (tau_drive - friction) / inertia) / self._den
        if omega != 0.0 and new_omega * omega < 0.0 and abs(tau_drive) <= static:
            new_omega = 0.0  # friction stops it; it does not reverse by itself
        theta = self.theta + new_omega * dt
        if theta > self._max:
            theta, new_omega = self._max, 0.0
        elif theta < self._min:
            theta, new_omega = self._min, 0.0
        self.theta, self.omega = theta, new_omega


class Encoder:
    """Optical encoder counted by a 24-bit up/down counter that wraps."""

    def __init__(self, deg_per_pulse: float, counter_at_zero: int) -> None:
        self.deg_per_pulse = deg_per_pulse
        self.counter_at_zero = counter_at_zero % COUNTER_MODULUS

    def count(self, angle_deg: float) -> int:
        return (self.counter_at_zero + math.floor(angle_deg / self.deg_per_pulse + 0.5)) % COUNTER_MODULUS


class Outboard:
    """Thrust and outboard angle from the throttle-arm and wheel angles, with the engine lag."""

    def __init__(self, params: OutboardParams, max_thrust_n: float) -> None:
        self.params = params
        self.max_thrust_n = max_thrust_n
        self.thrust_n = 0.0
        # Constants of the thrust map and the steering link, read once (the params are frozen);
        # each is the same expression of the same values as the formulas below had inline.
        self._dead_band = params.dead_band_deg
        self._span = params.full_forward_deg - params.dead_band_deg
        self._exponent = params.thrust_exponent
        self._reverse_fraction = params.reverse_fraction
        self._ratio = params.wheel_to_outboard_ratio
        self._max_outboard = params.max_outboard_deg
        # The engine lag's gain dt / (lag + dt) for the last dt (``step`` is called with one dt).
        self._gain_dt = math.nan
        self._gain = 1.0

    def thrust_setpoint(self, throttle_deg: float) -> float:
        a = abs(throttle_deg)
        if a <= self._dead_band:
            return 0.0
        x = (a - self._dead_band) / self._span
        frac = (x if x < 1.0 else 1.0) ** self._exponent  # min(1.0, x), as min compares
        if throttle_deg > 0:
            return self.max_thrust_n * frac
        return -self.max_thrust_n * self._reverse_fraction * frac

    def step(self, dt: float, throttle_deg: float) -> float:
        target = self.thrust_setpoint(throttle_deg)
        if dt != self._gain_dt:
            lag = self.params.engine_lag_s
            self._gain_dt = dt
            self._gain = dt / (lag + dt) if lag > 0 else 1.0
        self.thrust_n += (target - self.thrust_n) * self._gain
        return self.thrust_n

    def steer_rad(self, wheel_deg: float) -> float:
        # max(-m, min(m, wheel / ratio)), spelled as the comparisons min/max make (same value, NaN included).
        m = self._max_outboard
        outboard = wheel_deg / self._ratio
        outboard = outboard if outboard < m else m
        outboard = outboard if outboard > -m else -m
        return outboard * RAD_PER_DEG  # math.radians


class Dac:
    """16-bit DAC over +-10 V with a command watchdog (zeroes outputs when commands stop)."""

    def __init__(self, bits: int = 16, full_scale_v: float = 10.0, watchdog_s: float = 0.2) -> None:
        self.lsb = 2.0 * full_scale_v / (1 << bits)
        self.full_scale_v = full_scale_v
        self.watchdog_s = watchdog_s
        self.outputs = (0.0, 0.0)
        self.last_command_t = -math.inf
        self.silenced = False  # fault injection: the DAC node stops acknowledging / applying

    def quantize(self, volts: float) -> float:
        # max(-fs, min(fs - lsb, volts)), spelled as the comparisons min/max make (same value, NaN included).
        fs, lsb = self.full_scale_v, self.lsb
        high = fs - lsb
        v = volts if volts < high else high
        v = v if v > -fs else -fs
        return round(v / lsb) * lsb

    def command(self, t: float, throttle_v: float, steering_v: float) -> None:
        if self.silenced:
            return
        self.outputs = (self.quantize(throttle_v), self.quantize(steering_v))
        self.last_command_t = t

    def output_at(self, t: float) -> tuple[float, float]:
        if t - self.last_command_t > self.watchdog_s:
            self.outputs = (0.0, 0.0)
        return self.outputs
