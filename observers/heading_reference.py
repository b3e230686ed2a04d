"""The measured yaw angle psi: the gyro's yaw rate integrated from the initial heading, optionally aided.

Sec. 4.1.1: the gyro gives yaw rate, so psi is its time integral, and the
constant of integration comes from the least-squares initial-heading leg.  This
module keeps

    psi(t) = psi_0 + psi_rel(t),   psi_rel(t) = integral over the leg and after of (gyro - b) dt

with dt from the IMU's own sample clock (the loop's receive times bunch several
samples into one tick) and trapezoidal integration.  When the leg's fit gives
the course chi_0 along the fitted line, psi_0 = chi_0 - mean(psi_rel over the
leg's fixes): the boat's mean heading over the leg is taken to be the fitted
course (the residual is the drift angle due to current and wind).

The bias b: measured at rest while Armed (the mean rate over a window).  On the
water "at rest" is not still: wind turns a drifting boat and waves yaw it, and a
0.5 deg/s error in b is 150 deg after five minutes.  So:

* if the GPS is a GPS compass (HDT, like the Hemisphere V101 of Table 4-1), the
  rest-window bias subtracts the HDT heading's least-squares slope over the same
  window (what the boat really turned);
* with ``aiding`` enabled, a second-order complementary filter keeps psi and b
  on a drift-free reference once the initial heading is known:

      psi' = (gyro - b) + k_1 wrap(psi_ref - psi),   b' = -k_2 wrap(psi_ref - psi)
      k_1 = 2 zeta w,  k_2 = w^2

  with psi_ref = HDT when fresh (w = ``hdt_bandwidth``), else the GPS course
  over ground when the boat runs straight and fast enough (w =
  ``cog_bandwidth``; the course differs from the heading by the drift angle, so
  this bandwidth is low).  ``aiding = "none"`` is the dissertation's pure
  integration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from drivers.signals import GpsHeading, GpsVelocity, GyroSample, compass_deg_to_psi, wrap_pi


@dataclass(frozen=True, slots=True)
class HeadingAidingParams:
    aiding: Literal["none", "hdt", "cog", "auto"] = "auto"  # auto: HDT when fresh, else COG
    hdt_bandwidth_rad_s: float = field(default=0.4, metadata={"range": (1e-4, 10.0)})
    cog_bandwidth_rad_s: float = field(default=0.02, metadata={"range": (1e-4, 10.0)})
    damping_ratio: float = field(default=0.8, metadata={"range": (0.1, 5.0)})
    hdt_stale_s: float = field(default=1.0, metadata={"range": (0.05, 60.0)})
    cog_min_speed_mps: float = field(default=1.5, metadata={"range": (0.0, 20.0)})
    cog_max_yaw_rate_deg_s: float = field(default=2.0, metadata={"range": (0.0, 180.0)})
    max_innovation_deg: float = field(default=30.0, metadata={"range": (0.1, 180.0)})  # larger: rejected (glitch)


class HeadingReference:
    """Integrated-gyro heading with bias removal, the initial-heading offset and optional aiding."""

    def __init__(self, params: HeadingAidingParams | None = None, nominal_period_s: float = 0.01,
                 max_gap_s: float = 0.5) -> None:
        self.p = params or HeadingAidingParams()
        self.nominal_period_s = nominal_period_s
        self.max_gap_s = max_gap_s
        self.bias = 0.0
        self.integrating = False
        self.psi_rel = 0.0
        self.offset: float | None = None
        self.last_rate = 0.0
        self.last_t = float("-inf")
        self._last_device_t: float | None = None
        self.gaps = 0
        self._hdt_t = float("-inf")
        self.aiding_source = "none"
        self.rejected_innovations = 0
        # Rest-window record of HDT (for the bias) while Armed.
        self._rest_hdt: list[tuple[float, float]] = []

    # ------------------------------------------------------------------ bias at rest
    def add_rest_hdt(self, sample: GpsHeading) -> None:
        psi = compass_deg_to_psi(sample.heading_compass_deg)
        if self._rest_hdt:
            psi = self._rest_hdt[-1][1] + wrap_pi(psi - self._rest_hdt[-1][1])  # unwrap
        self._rest_hdt.append((sample.t, psi))

    def clear_rest(self) -> None:
        self._rest_hdt = []

    def rest_turn_rate(self, window_s: float, expected_rate_hz: float = 10.0) -> float | None:
        """Least-squares slope of HDT over the rest window (rad/s), if HDT covered most of it."""
        pts = self._rest_hdt
        if len(pts) < 0.8 * window_s * expected_rate_hz or len(pts) < 3:
            return None
        n = len(pts)
        mt = sum(p[0] for p in pts) / n
        mp = sum(p[1] for p in pts) / n
        stt = sum((p[0] - mt) ** 2 for p in pts)
        if stt <= 0.0:
            return None
        return sum((p[0] - mt) * (p[1] - mp) for p in pts) / stt

    # ------------------------------------------------------------------ integration
    def start(self, bias: float) -> None:
        """Start integrating (beginning of the initial-heading leg) with the measured bias."""
        self.bias = bias
        self.integrating = True
        self.psi_rel = 0.0
        self._last_device_t = None

    def add(self, sample: GyroSample) -> None:
        rate = sample.yaw_rate - self.bias
        if self.integrating:
            dt = self.nominal_period_s
            if sample.device_time_s is not None and self._last_device_t is not None:
                measured = sample.device_time_s - self._last_device_t
                if 0.0 < measured <= self.max_gap_s:
                    dt = measured
                else:
                    self.gaps += 1
            self.psi_rel += 0.5 * (rate + self.last_rate) * dt
            self._last_device_t = sample.device_time_s
        self.last_rate = rate
        self.last_t = sample.t

    def set_initial_heading(self, psi0: float) -> None:
        """psi at the start of the leg (psi_rel = 0 there), from the leg's fit."""
        self.offset = psi0

    # ------------------------------------------------------------------ aiding
    def _correct(self, psi_ref: float, bandwidth: float, dt: float) -> None:
        innovation = wrap_pi(psi_ref - self.psi)
        if abs(innovation) > math.radians(self.p.max_innovation_deg):
            self.rejected_innovations += 1
            return
        k1 = 2.0 * self.p.damping_ratio * bandwidth
        k2 = bandwidth * bandwidth
        self.psi_rel += k1 * innovation * dt
        self.bias -= k2 * innovation * dt

    def add_hdt(self, sample: GpsHeading, dt: float) -> None:
        self._hdt_t = sample.t
        if self.offset is None or self.p.aiding not in ("hdt", "auto"):
            return
        self.aiding_source = "hdt"
        self._correct(compass_deg_to_psi(sample.heading_compass_deg), self.p.hdt_bandwidth_rad_s, dt)

    def add_cog(self, sample: GpsVelocity, dt: float) -> None:
        if self.offset is None or self.p.aiding not in ("cog", "auto") or sample.course_compass_deg is None:
            return
        if self.p.aiding == "auto" and sample.t - self._hdt_t <= self.p.hdt_stale_s:
            return  # HDT is fresh: it is the better reference
        if sample.speed_mps < self.p.cog_min_speed_mps:
            return
        if abs(math.degrees(self.last_rate)) > self.p.cog_max_yaw_rate_deg_s:
            return
        self.aiding_source = "cog"
        self._correct(compass_deg_to_psi(sample.course_compass_deg), self.p.cog_bandwidth_rad_s, dt)

    @property
    def known(self) -> bool:
        return self.offset is not None

    @property
    def psi(self) -> float:
        """Unwrapped psi (rad); psi_rel alone until the initial heading is known."""
        return self.psi_rel + (self.offset or 0.0)
