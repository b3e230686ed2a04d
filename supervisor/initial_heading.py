"""Initial heading from a straight leg: a least-squares line through the fixes (Sec. 4.1.1, Fig. 4-1).

The boat runs straight for a few seconds; its X/Y relative to the start are
fitted by a line and the line's direction, with respect to east, is the initial
heading.  An ordinary y-on-x regression breaks down when the leg runs near due
north or south (x barely changes), so the fit here is the total-least-squares
(orthogonal) line: the principal axis of the fixes' covariance,

    C = [[Sxx, Sxy], [Sxy, Syy]],   direction angle = 0.5 atan2(2 Sxy, Sxx - Syy),

which treats x and y alike and is exact for every heading.  The sense along the
line comes from the displacement over time (the line has no arrow of its own).

Quality gate (from the config): enough fixes, a minimum distance run along the
line, and a maximum RMS of the perpendicular residuals.  Fixes taken below a
minimum speed (the start of the leg, still accelerating) are not used.

The leg also measures the sea: the heading SMC holds the gyro's relative heading
psi_rel at 0 along it, so what is left of psi_rel about its straight-line trend in
time (``TrendResidual``, over every tick of the leg) is the yaw the waves give this boat, the
part no heading loop on the outboard takes out (docs/design.md, "what limits sea
state 3").  The supervisor's rough-water profile is chosen from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from common.numeric import ordered_sum


@dataclass(frozen=True, slots=True)
class HeadingFitGate:
    min_fixes: int = field(default=20, metadata={"range": (2, 100000)})  # fewer fixes in the fit: it fails
    # The fixes' extent along the fitted line shorter than this: the fit fails.
    min_distance_m: float = field(default=10.0, metadata={"range": (0.0, 10000.0)})
    # The fixes' RMS distance from the fitted line larger than this: the fit fails.
    max_residual_rms_m: float = field(default=1.5, metadata={"range": (0.0, 1000.0)})
    # Fixes taken while the boat is still slower than this are left out of the fit: at a crawl the
    # current's drift, not the heading, sets the course over ground.
    min_speed_mps: float = field(default=1.5, metadata={"range": (0.0, 20.0)})


@dataclass(frozen=True, slots=True)
class HeadingFit:
    heading: float  # rad, CCW from east, along the direction of travel
    n: int
    distance_m: float
    residual_rms_m: float
    failed_checks: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.failed_checks


def fit_heading(
    times: list[float], xs: list[float], ys: list[float], gate: HeadingFitGate = HeadingFitGate()
) -> HeadingFit:
    """Orthogonal least-squares line through (x, y) and its direction of travel."""
    n = len(xs)
    if n < 2:
        return HeadingFit(math.nan, n, 0.0, math.nan, ("min_fixes",))
    mx, my, mt = ordered_sum(xs) / n, ordered_sum(ys) / n, ordered_sum(times) / n
    sxx = ordered_sum((x - mx) ** 2 for x in xs)
    syy = ordered_sum((y - my) ** 2 for y in ys)
    sxy = ordered_sum((x - mx) * (y - my) for x, y in zip(xs, ys))
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    ux, uy = math.cos(angle), math.sin(angle)
    # Sense of travel: the along-line coordinate should grow with time.
    trend = ordered_sum((t - mt) * ((x - mx) * ux + (y - my) * uy) for t, x, y in zip(times, xs, ys))
    if trend < 0.0:
        ux, uy, angle = -ux, -uy, angle + math.pi
    along = [(x - mx) * ux + (y - my) * uy for x, y in zip(xs, ys)]
    perp = [-(x - mx) * uy + (y - my) * ux for x, y in zip(xs, ys)]
    distance = max(along) - min(along)
    resid = math.sqrt(ordered_sum(p * p for p in perp) / n)
    failed = []
    if n < gate.min_fixes:
        failed.append("min_fixes")
    if distance < gate.min_distance_m:
        failed.append("min_distance")
    if resid > gate.max_residual_rms_m:
        failed.append("max_residual")
    heading = math.atan2(math.sin(angle), math.cos(angle))
    return HeadingFit(heading, n, distance, resid, tuple(failed))


class TrendResidual:
    """Streaming RMS of samples (t, v) about their least-squares straight line in t, in O(1)
    memory: from the sums of t, v, t^2, v^2 and t v,

        rss = S_vv - S_tv^2 / S_tt   (each S centred on the means),   rms = sqrt(rss / n).

    Times should be taken from a nearby origin (the leg's start) to keep the sums well conditioned."""

    __slots__ = ("n", "_st", "_sv", "_stt", "_svv", "_stv")

    def __init__(self) -> None:
        self.n = 0
        self._st = self._sv = self._stt = self._svv = self._stv = 0.0

    def add(self, t: float, v: float) -> None:
        self.n += 1
        self._st += t
        self._sv += v
        self._stt += t * t
        self._svv += v * v
        self._stv += t * v

    def rms(self) -> float:
        """The residuals' RMS; nan for fewer than 2 samples or no spread in time."""
        n = self.n
        if n < 2:
            return math.nan
        stt = self._stt - self._st * self._st / n
        if stt <= 1e-12 * max(1.0, self._stt):
            return math.nan
        svv = self._svv - self._sv * self._sv / n
        stv = self._stv - self._st * self._sv / n
        return math.sqrt(max(0.0, svv - stv * stv / stt) / n)
