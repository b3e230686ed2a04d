"""WGS-84 latitude/longitude <-> local UTM coordinates in one fixed zone.

The dissertation converts the GPS fixes to UTM (Sec. 4.3, Kawase 2012).  A run
keeps the zone of the mission's first waypoint for its whole duration, also when
the route or the boat crosses a zone boundary or the equator: positions stay
continuous (the projection is simply extended past the zone's edge, which the
transverse Mercator formulas allow with growing but, over a few km, negligible
scale error).  Southern-hemisphere zones use the 10 000 km false northing.

The conversion is the ``utm`` package's: its constants and its formulas, operation for
operation in its order, evaluated here on Python floats (``math``) instead of the numpy
scalars ``utm`` computes with when numpy is installed.  Same IEEE operations, same
results bit for bit (``tests/test_nmea.py`` checks against ``utm`` itself), at ~1.6 us a
point instead of ~20 (numpy's per-scalar calls, and the range checks that reduce a
scalar with ``numpy.min``/``max``); ``_from_latlon`` says what it does differently from
``utm``'s text to get there, and why the results stay the same.  ``for_origin`` still asks
``utm`` for the zone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import utm
from utm import conversion as _utm
from utm.conversion import zone_number_to_central_longitude

from common.signals import DEG_PER_RAD, RAD_PER_DEG

# utm's constants, declared as the floats they are, so that a compiled build (``common.compiled``)
# evaluates the formulas on doubles: the same values, the same operations.  utm computes P2..P5
# with numpy's sqrt (numpy float64 scalars); R is the int 6378137, the same double in every
# operation it takes part in.
K0: float = float(_utm.K0)
E: float = float(_utm.E)
E_P2: float = float(_utm.E_P2)
M1: float = float(_utm.M1)
M2: float = float(_utm.M2)
M3: float = float(_utm.M3)
M4: float = float(_utm.M4)
R: float = float(_utm.R)
_P2: float = float(_utm.P2)
_P3: float = float(_utm.P3)
_P4: float = float(_utm.P4)
_P5: float = float(_utm.P5)
_PI = math.pi
_TWO_PI = 2 * _PI  # mod_angle's 2 * pi
# utm's constant products, computed once (the same products as in its expressions)
_58_E_P2 = 58 * E_P2
_330_E_P2 = 330 * E_P2
# The central meridian of each zone in radians: math.radians(zone_number_to_central_longitude(zone)).
_CENTRAL_LON_RAD = {zone: math.radians(zone_number_to_central_longitude(zone)) for zone in range(1, 61)}


def _central_lon_rad(zone_number: int) -> float:
    """The zone's central meridian in radians, as utm computes it."""
    try:
        return _CENTRAL_LON_RAD[zone_number]
    except KeyError:  # not a zone: utm's own error, or its value
        return math.radians(zone_number_to_central_longitude(zone_number))


def _mod_angle(value: float) -> float:
    """``utm.conversion.mod_angle``: an angle in radians to [-pi, pi)."""
    return (value + _PI) % (2 * _PI) - _PI


def _from_latlon(latitude: float, longitude: float, zone_number: int, northern: bool) -> tuple[float, float]:
    """``utm.from_latlon`` with ``force_zone_number`` and ``force_northern`` (range already checked).

    utm's operations in its order.  The integer literals of its expressions are written as floats
    (``2.0 * lat_rad`` for ``2 * lat_rad``: Python converts the int to that double anyway, and a
    float-float operation is the interpreter's fast path), its constant products (``58 * E_P2``)
    and each zone's central meridian are computed once, and ``mod_angle`` is inline."""
    central_lon_rad = _central_lon_rad(zone_number)
    lat_rad = latitude * RAD_PER_DEG  # math.radians
    lat_sin = math.sin(lat_rad)
    lat_cos = math.cos(lat_rad)

    lat_tan = lat_sin / lat_cos
    lat_tan2 = lat_tan * lat_tan
    lat_tan4 = lat_tan2 * lat_tan2

    lon_rad = longitude * RAD_PER_DEG

    n = R / math.sqrt(1.0 - E * lat_sin**2)
    c = E_P2 * lat_cos**2

    a = lat_cos * ((lon_rad - central_lon_rad + _PI) % _TWO_PI - _PI)  # mod_angle(lon_rad - central_lon_rad)
    a2 = a * a
    a3 = a2 * a
    a4 = a3 * a
    a5 = a4 * a
    a6 = a5 * a

    m = R * (M1 * lat_rad - M2 * math.sin(2.0 * lat_rad) + M3 * math.sin(4.0 * lat_rad) - M4 * math.sin(6.0 * lat_rad))

    easting = K0 * n * (a + a3 / 6.0 * (1.0 - lat_tan2 + c) +
                        a5 / 120.0 * (5.0 - 18.0 * lat_tan2 + lat_tan4 + 72.0 * c - _58_E_P2)) + 500000.0

    northing = K0 * (m + n * lat_tan * (a2 / 2.0 +
                                        a4 / 24.0 * (5.0 - lat_tan2 + 9.0 * c + 4.0 * c**2) +
                                        a6 / 720.0 * (61.0 - 58.0 * lat_tan2 + lat_tan4 + 600.0 * c - _330_E_P2)))
    if not northern:
        northing += 10000000.0
    return easting, northing


def _to_latlon(easting: float, northing: float, zone_number: int, northern: bool) -> tuple[float, float]:
    """``utm.to_latlon`` with ``northern`` and ``strict=False``."""
    x = easting - 500000
    y = northing if northern else northing - 10000000

    m = y / K0
    mu = m / (R * M1)

    p_rad = mu + _P2 * math.sin(2 * mu) + _P3 * math.sin(4 * mu) + _P4 * math.sin(6 * mu) + _P5 * math.sin(8 * mu)

    p_sin = math.sin(p_rad)
    p_sin2 = p_sin * p_sin

    p_cos = math.cos(p_rad)

    p_tan = p_sin / p_cos
    p_tan2 = p_tan * p_tan
    p_tan4 = p_tan2 * p_tan2

    ep_sin = 1 - E * p_sin2
    ep_sin_sqrt = math.sqrt(1 - E * p_sin2)

    n = R / ep_sin_sqrt
    r = (1 - E) / ep_sin

    c = E_P2 * p_cos**2
    c2 = c * c

    d = x / (n * K0)
    d2 = d * d
    d3 = d2 * d
    d4 = d3 * d
    d5 = d4 * d
    d6 = d5 * d

    latitude = p_rad - (p_tan / r) * (
                 d2 / 2 -
                 d4 / 24 * (5 + 3 * p_tan2 + 10 * c - 4 * c2 - 9 * E_P2) +
                 d6 / 720 * (61 + 90 * p_tan2 + 298 * c + 45 * p_tan4 - 252 * E_P2 - 3 * c2))

    longitude = (d -
                 d3 / 6 * (1 + 2 * p_tan2 + c) +
                 d5 / 120 * (5 - 2 * c + 28 * p_tan2 - 3 * c2 + 8 * E_P2 + 24 * p_tan4)) / p_cos

    longitude = _mod_angle(longitude + _central_lon_rad(zone_number))

    return latitude * DEG_PER_RAD, longitude * DEG_PER_RAD  # math.degrees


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
        if not (-80.0 <= latitude_deg <= 84.0 and -180.0 <= longitude_deg <= 180.0):  # (NaN fails too)
            check_latlon(latitude_deg, longitude_deg)  # raises, naming the coordinate
        return _from_latlon(float(latitude_deg), float(longitude_deg), self.zone_number, self.northern)

    def to_latlon(self, x: float, y: float) -> tuple[float, float]:
        """Inverse of :meth:`to_xy`."""
        return _to_latlon(float(x), float(y), self.zone_number, self.northern)

    @property
    def label(self) -> str:
        return f"{self.zone_number}{'N' if self.northern else 'S'}"
