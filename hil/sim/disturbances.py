"""Environmental disturbances by sea state 0-4: current, wind gusts, waves.

* Current: speed and direction as first-order Gauss-Markov processes around a
  mean (Fossen 2021, Sec. 10.3: V_c' + mu V_c = w).
* Wind: mean speed with Gauss-Markov gusts; force and moment from a simple
  Isherwood-like projection on frontal/lateral areas:
  X = -q A_F C_X cos(g), Y = q A_L C_Y sin(g), N = q A_L L C_N sin(2g), with
  q = rho_air V_rw^2 / 2 and g the wind angle of attack relative to the bow.
* Waves: wave-induced surge/sway forces and yaw moment from second-order linear
  wave filters h(s) = K s / (s^2 + 2 zeta w0 s + w0^2) driven by white noise
  (Fossen 2021, Sec. 10.2.1), peak frequency and gain per sea state.

Magnitudes per sea state are documented in ``configs/default.toml``
([disturbances.sea_state_N]); they describe small-boat conditions on a lake or
sheltered bay (SS0 calm, SS2 ~0.3 m waves, SS4 ~1.5 m waves).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from hil.sim.randomness import RandomSource

RHO_AIR = 1.225


@dataclass(frozen=True, slots=True)
class SeaStateParams:
    current_mean_mps: float = field(default=0.0, metadata={"range": (0.0, 3.0)})  # the current's mean speed
    # the current speed's Gauss-Markov sigma about the mean
    current_sigma_mps: float = field(default=0.0, metadata={"range": (0.0, 1.0)})
    current_direction_deg: float = 0.0  # direction the current flows toward, compass deg
    # the current direction's Gauss-Markov sigma about current_direction_deg
    current_direction_sigma_deg: float = field(default=0.0, metadata={"range": (0.0, 180.0)})
    # time constant of the current's speed and direction processes
    current_tau_s: float = field(default=300.0, metadata={"range": (1.0, 1e5)})
    wind_mean_mps: float = field(default=0.0, metadata={"range": (0.0, 40.0)})  # the wind's mean speed
    # the gusts' Gauss-Markov sigma
    wind_gust_sigma_mps: float = field(default=0.0, metadata={"range": (0.0, 20.0)})
    wind_gust_tau_s: float = field(default=5.0, metadata={"range": (0.1, 1000.0)})  # the gusts' time constant
    wind_direction_deg: float = 0.0  # direction the wind blows FROM, compass deg
    # the wave filters' 2 pi / w0
    wave_peak_period_s: float = field(default=3.0, metadata={"range": (0.5, 30.0)})
    wave_damping_ratio: float = field(default=0.1, metadata={"range": (0.01, 1.0)})  # the wave filters' zeta
    wave_surge_force_n: float = field(default=0.0, metadata={"range": (0.0, 1e5)})  # RMS of the filtered force
    wave_sway_force_n: float = field(default=0.0, metadata={"range": (0.0, 1e5)})  # RMS of the filtered force
    # RMS of the filtered moment
    wave_yaw_moment_nm: float = field(default=0.0, metadata={"range": (0.0, 1e6)})


@dataclass(frozen=True, slots=True)
class WindageParams:
    frontal_area_m2: float = field(default=1.4, metadata={"range": (0.0, 100.0)})  # estimate: hull + console + crew
    lateral_area_m2: float = field(default=3.0, metadata={"range": (0.0, 500.0)})  # estimate
    cx: float = 0.7  # C_X: X = -q A_F C_X cos(g)
    cy: float = 0.9  # C_Y: Y = q A_L C_Y sin(g)
    cn: float = 0.1  # C_N: N = q A_L L C_N sin(2g)


class _GaussMarkov:
    """x' = -x / tau + w, stationary standard deviation sigma (exact discretization)."""

    def __init__(self, sigma: float, tau: float, rng: RandomSource, start: float | None = None) -> None:
        self.sigma, self.tau, self.rng = sigma, tau, rng
        self.value = sigma * rng.normal() if start is None else start
        self._dt = -1.0
        self._a = self._b = 0.0

    def step(self, dt: float) -> float:
        if dt != self._dt:
            self._dt = dt
            self._a = math.exp(-dt / self.tau)
            self._b = self.sigma * math.sqrt(1.0 - self._a * self._a)
        self.value = self._a * self.value + self._b * self.rng.normal()
        return self.value


class _WaveFilter:
    """Second-order wave filter x'' + 2 zeta w0 x' + w0^2 x = w; output y = K x', scaled to RMS ``rms``."""

    def __init__(self, rms: float, period_s: float, zeta: float, rng: RandomSource) -> None:
        self.w0 = 2.0 * math.pi / period_s
        self.zeta = zeta
        self.rng = rng
        self.x = 0.0
        self.xd = 0.0
        # For white noise of intensity q, var(x') = q / (4 zeta w0).  Choose q = 1 and scale the output.
        self.gain = rms * math.sqrt(4.0 * zeta * self.w0) if rms > 0 else 0.0
        # Start in the stationary distribution so a run does not begin in a flat calm.
        self.x = rng.normal() * math.sqrt(1.0 / (4.0 * zeta * self.w0**3))
        self.xd = rng.normal() * math.sqrt(1.0 / (4.0 * zeta * self.w0))
        self._damping = 2.0 * zeta * self.w0  # 2 zeta w0
        self._stiffness = self.w0**2  # w0^2

    def step(self, dt: float) -> float:
        if self.gain == 0.0:
            return 0.0
        noise = self.rng.normal() / math.sqrt(dt)
        xdd = noise - self._damping * self.xd - self._stiffness * self.x
        self.xd += xdd * dt
        self.x += self.xd * dt
        return self.gain * self.xd


class Environment:
    """Current, wind and waves for one sea state; ``step`` returns the current and the forces."""

    def __init__(self, sea: SeaStateParams, windage: WindageParams, length_m: float, rng: RandomSource) -> None:
        self.sea, self.windage, self.length_m = sea, windage, length_m
        self._current_speed = _GaussMarkov(sea.current_sigma_mps, sea.current_tau_s, rng)
        self._current_dir = _GaussMarkov(math.radians(sea.current_direction_sigma_deg), sea.current_tau_s, rng)
        self._gust = _GaussMarkov(sea.wind_gust_sigma_mps, sea.wind_gust_tau_s, rng)
        self._waves = (
            _WaveFilter(sea.wave_surge_force_n, sea.wave_peak_period_s, sea.wave_damping_ratio, rng),
            _WaveFilter(sea.wave_sway_force_n, sea.wave_peak_period_s, sea.wave_damping_ratio, rng),
            _WaveFilter(sea.wave_yaw_moment_nm, sea.wave_peak_period_s, sea.wave_damping_ratio, rng),
        )
        self.current_xy = (0.0, 0.0)
        self.wind_speed = sea.wind_mean_mps
        # Constant angles of the sea state (frozen params), converted once: the same values as the
        # conversions ``step_current`` and ``forces`` made at every call.
        self._current_toward = math.radians(sea.current_direction_deg)
        wind_from = math.radians(sea.wind_direction_deg)
        self._wind_sin, self._wind_cos = math.sin(wind_from), math.cos(wind_from)
        self.step_current(1.0)

    def step_current(self, dt: float) -> tuple[float, float]:
        speed = self.sea.current_mean_mps + self._current_speed.step(dt)
        speed = speed if speed > 0.0 else 0.0  # max(0.0, speed), as max compares
        toward = self._current_toward + self._current_dir.step(dt)
        self.current_xy = (speed * math.sin(toward), speed * math.cos(toward))  # compass -> ENU
        return self.current_xy

    def forces(self, dt: float, psi: float, u: float, v: float) -> tuple[float, float, float]:
        """Wind + wave forces in the body frame (z-up): (X, Y, N)."""
        wv = self.windage
        wind_speed = self.sea.wind_mean_mps + self._gust.step(dt)
        self.wind_speed = wind_speed if wind_speed > 0.0 else 0.0  # max(0.0, wind_speed), as max compares
        fx = fy = fn = 0.0
        # Wind blowing FROM compass direction d moves air toward d + 180; in ENU the air velocity is
        # (-V sin d, -V cos d):
        wx, wy = -self.wind_speed * self._wind_sin, -self.wind_speed * self._wind_cos
        c, s = math.cos(psi), math.sin(psi)
        # Air velocity relative to the boat, in the body frame (in calm air, the boat's own air drag).
        urw = (wx * c + wy * s) - u
        vrw = (-wx * s + wy * c) - v
        vr2 = urw * urw + vrw * vrw
        if vr2 > 0.0:
            gamma = math.atan2(vrw, urw)  # direction the relative wind blows toward, body frame
            q = 0.5 * RHO_AIR * vr2
            fx = q * wv.frontal_area_m2 * wv.cx * math.cos(gamma)
            fy = q * wv.lateral_area_m2 * wv.cy * math.sin(gamma)
            fn = q * wv.lateral_area_m2 * self.length_m * wv.cn * math.sin(2.0 * gamma)
        surge, sway, yaw = self._waves
        return (fx + surge.step(dt), fy + sway.step(dt), fn + yaw.step(dt))
