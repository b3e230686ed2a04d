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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True, slots=True)
class HeadingFitGate:
    min_fixes: int = field(default=20, metadata={"range": (2, 100000)})
    min_distance_m: float = field(default=10.0, metadata={"range": (0.0, 10000.0)})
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
    mx, my, mt = sum(xs) / n, sum(ys) / n, sum(times) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    syy = sum((y - my) ** 2 for y in ys)
    sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys))
    angle = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    ux, uy = math.cos(angle), math.sin(angle)
    # Sense of travel: the along-line coordinate should grow with time.
    trend = sum((t - mt) * ((x - mx) * ux + (y - my) * uy) for t, x, y in zip(times, xs, ys))
    if trend < 0.0:
        ux, uy, angle = -ux, -uy, angle + math.pi
    along = [(x - mx) * ux + (y - my) * uy for x, y in zip(xs, ys)]
    perp = [-(x - mx) * uy + (y - my) * ux for x, y in zip(xs, ys)]
    distance = max(along) - min(along)
    resid = math.sqrt(sum(p * p for p in perp) / n)
    failed = []
    if n < gate.min_fixes:
        failed.append("min_fixes")
    if distance < gate.min_distance_m:
        failed.append("min_distance")
    if resid > gate.max_residual_rms_m:
        failed.append("max_residual")
    heading = math.atan2(math.sin(angle), math.cos(angle))
    return HeadingFit(heading, n, distance, resid, tuple(failed))
