"""WGS-84 latitude/longitude <-> local UTM coordinates in one fixed zone.

The dissertation converts the GPS fixes to UTM (Sec. 4.3, Kawase 2012).  A run
keeps the zone of the mission's first waypoint for its whole duration, also when
the route or the boat crosses a zone boundary or the equator: positions stay
continuous (the projection is simply extended past the zone's edge, which the
transverse Mercator formulas allow with growing but, over a few km, negligible
scale error).  Southern-hemisphere zones use the 10 000 km false northing.

The conversion itself is the ``utm`` package's; this module only pins the zone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import utm


class ProjectionError(ValueError):
    """A latitude/longitude that cannot be projected (out of range or not finite)."""


def check_latlon(latitude_deg: float, longitude_deg: float) -> None:
    """Raise ProjectionError naming the bad coordinate."""
    if not (math.isfinite(latitude_deg) and -80.0 <= latitude_deg <= 84.0):
        raise ProjectionError(f"latitude {latitude_deg!r} is outside the UTM range [-80, 84] deg")
    if not (math.isfinite(longitude_deg) and -180.0 <= longitude_deg <= 180.0):
        raise ProjectionError(f"longitude {longitude_deg!r} is outside [-180, 180] deg")


@dataclass(frozen=True, slots=True)
class UtmProjection:
    """A UTM zone fixed for a whole run."""

    zone_number: int
    northern: bool

    @classmethod
    def for_origin(cls, latitude_deg: float, longitude_deg: float) -> "UtmProjection":
        """The zone (and hemisphere) that contains the given origin, usually the first waypoint."""
        check_latlon(latitude_deg, longitude_deg)
        _, _, zone_number, _ = utm.from_latlon(latitude_deg, longitude_deg)
        return cls(zone_number=int(zone_number), northern=latitude_deg >= 0.0)

    def to_xy(self, latitude_deg: float, longitude_deg: float) -> tuple[float, float]:
        """(easting, northing) in metres, in this zone whatever zone the point lies in."""
        check_latlon(latitude_deg, longitude_deg)
        easting, northing, _, _ = utm.from_latlon(
            latitude_deg, longitude_deg, force_zone_number=self.zone_number, force_northern=self.northern
        )
        return float(easting), float(northing)

    def to_latlon(self, x: float, y: float) -> tuple[float, float]:
        """Inverse of :meth:`to_xy`."""
        lat, lon = utm.to_latlon(x, y, self.zone_number, northern=self.northern, strict=False)
        return float(lat), float(lon)

    @property
    def label(self) -> str:
        return f"{self.zone_number}{'N' if self.northern else 'S'}"
