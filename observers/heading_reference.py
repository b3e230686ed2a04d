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
  bias is the least-squares slope of d(t) = integral of gyro dt - psi_HDT(t) over
  the rest window: the boat's real turning (wind, wave yaw) is in both terms and
  cancels sample by sample, so d(t) = b t + noise whatever the boat does.  (The
  mean rate minus the HDT heading's own slope does not cancel it: with waves of
  a 3.5 s period in a 5 s window the two differ by degrees per second.)  Without
  HDT the bias is the mean rate over the window (``drivers.gyro.GyroBiasEstimator``);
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

from dataclasses import dataclass, field
from typing import Literal

from common.numeric import ordered_sum
from common.signals import DEG_PER_RAD, RAD_PER_DEG, GpsHeading, GpsVelocity, GyroSample, compass_deg_to_psi, wrap_pi


@dataclass(frozen=True, slots=True)
class HeadingAidingParams:
    aiding: Literal["none", "hdt", "cog", "auto"] = "auto"  # auto: HDT when fresh, else COG
    # the complementary filter's bandwidth w while HDT is the reference
    hdt_bandwidth_rad_s: float = field(default=0.4, metadata={"range": (1e-4, 10.0)})
    # w while the course over ground is the reference (low: the course is off by the drift angle)
    cog_bandwidth_rad_s: float = field(default=0.02, metadata={"range": (1e-4, 10.0)})
    # the filter's zeta: k_1 = 2 zeta w, k_2 = w^2
    damping_ratio: float = field(default=0.8, metadata={"range": (0.1, 5.0)})
    # auto: HDT this recent keeps the COG from aiding
    hdt_stale_s: float = field(default=1.0, metadata={"range": (0.05, 60.0)})
    # COG aids only at least this fast ...
    cog_min_speed_mps: float = field(default=1.5, metadata={"range": (0.0, 20.0)})
    # ... and while the gyro's yaw rate is at most this (running straight)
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
        self._gaps_at_fix = 0  # ``gaps`` when the offset was set
        self.last_rate = 0.0
        self.last_t = float("-inf")
        self._last_device_t: float | None = None
        self.gaps = 0
        self._hdt_t = float("-inf")
        self.aiding_source = "none"
        self.rejected_innovations = 0
        # Rest window while Armed: the raw gyro's integral, and (t, integral, psi_HDT) at each HDT.
        self._rest_hdt: list[tuple[float, float, float]] = []
        self._rest_integral = 0.0
        self._rest_last: tuple[float, float | None, float] | None = None

    # ------------------------------------------------------------------ bias at rest
    def add_rest_gyro(self, sample: GyroSample) -> None:
        """Integrate the raw gyro over the rest window (the first term of d(t))."""
        if self._rest_last is not None:
            last_t, last_device_t, last_rate = self._rest_last
            dt = self._sample_dt(sample.device_time_s, last_device_t)
            self._rest_integral += 0.5 * (sample.yaw_rate + last_rate) * dt
        self._rest_last = (sample.t, sample.device_time_s, sample.yaw_rate)

    def add_rest_hdt(self, sample: GpsHeading) -> None:
        """One point of d(t) = integral of gyro - psi_HDT (psi_HDT unwrapped)."""
        if self._rest_last is None:
            return  # no gyro integral to compare with yet
        psi = compass_deg_to_psi(sample.heading_compass_deg)
        if self._rest_hdt:
            psi = self._rest_hdt[-1][2] + wrap_pi(psi - self._rest_hdt[-1][2])  # unwrap
        self._rest_hdt.append((sample.t, self._rest_integral, psi))

    def clear_rest(self) -> None:
        self._rest_hdt = []
        self._rest_integral = 0.0
        self._rest_last = None

    def rest_bias_hdt(self, window_s: float, expected_rate_hz: float = 10.0) -> float | None:
        """The gyro bias (rad/s) from the rest window against HDT, if HDT covered most of the window."""
        pts = self._rest_hdt
        if len(pts) < 0.8 * window_s * expected_rate_hz or len(pts) < 3:
            return None
        n = len(pts)
        mt = ordered_sum(p[0] for p in pts) / n
        md = ordered_sum(p[1] - p[2] for p in pts) / n
        stt = ordered_sum((p[0] - mt) ** 2 for p in pts)
        if stt <= 0.0:
            return None
        return ordered_sum((p[0] - mt) * (p[1] - p[2] - md) for p in pts) / stt

    # ------------------------------------------------------------------ integration
    def start(self, bias: float) -> None:
        """Start integrating (beginning of the initial-heading leg, or of a mode that needs none)
        with the measured bias.  psi_rel restarts from 0 at the start; a heading already known (a
        start after a re-arm: the gyro was integrated through Recovery and Safe) carries over, its
        offset taking in what psi_rel had, so psi is the same before and after."""
        if self.offset is not None:
            self.offset = self.psi
        self.bias = bias
        self.integrating = True
        self.psi_rel = 0.0
        self._last_device_t = None

    def add(self, sample: GyroSample) -> None:
        rate = sample.yaw_rate - self.bias
        if self.integrating:
            self.psi_rel += 0.5 * (rate + self.last_rate) * self._sample_dt(sample.device_time_s, self._last_device_t)
            self._last_device_t = sample.device_time_s
        self.last_rate = rate
        self.last_t = sample.t

    def _sample_dt(self, device_t: float | None, last_device_t: float | None) -> float:
        """The IMU's own sample interval; the nominal period when it is unknown or a gap (counted)."""
        if device_t is not None and last_device_t is not None:
            measured = device_t - last_device_t
            if 0.0 < measured <= self.max_gap_s:
                return measured
            self.gaps += 1
        return self.nominal_period_s

    def set_initial_heading(self, psi0: float) -> None:
        """psi at the start of the leg (psi_rel = 0 there), from the leg's fit."""
        self.offset = psi0
        self._gaps_at_fix = self.gaps

    def forget_if_gapped(self) -> bool:
        """At a re-arm: forget the heading when the gyro had a gap since it was fixed (what the boat
        turned in the gap is not in psi), so that the next start flies the initial-heading leg
        again; whether it was forgotten."""
        if self.offset is not None and self.gaps > self._gaps_at_fix:
            self.offset = None
            return True
        return False

    # ------------------------------------------------------------------ aiding
    def _correct(self, psi_ref: float, bandwidth: float, dt: float) -> None:
        innovation = wrap_pi(psi_ref - self.psi)
        if abs(innovation) > self.p.max_innovation_deg * RAD_PER_DEG:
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
        if abs(self.last_rate * DEG_PER_RAD) > self.p.cog_max_yaw_rate_deg_s:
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
