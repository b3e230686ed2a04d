"""Typed samples that cross the device ports.

Every part of the stack talks through these small immutable records of named signals
(``common.records.Record``: why they are not dataclasses is in its docstring), never through
each other's internals (docs/drivers.md, "The data flow of one tick").

Frame convention everywhere: ENU. ``x`` is the UTM easting and ``y``
the UTM northing of the mission's fixed zone, in metres; heading ``psi`` is
counter-clockwise from east in radians, as in the dissertation (Sec. 4.1.1).
Compass quantities that a receiver reports (course over ground, true heading)
keep the receiver's convention (degrees clockwise from north) and say so in
their names; convert with :func:`compass_deg_to_psi` at the edge that uses them.

Times: ``t`` is the loop clock (seconds since the run started) at which the
driver received the sample.  Receiver time (UTC of the fix) is kept beside it.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Final

from common.records import Record


# math.degrees and math.radians are one multiplication by these constants (CPython's radToDeg and
# degToRad): the same operation on the same values, so the same double.  In the compiled modules
# (common.compiled) a product is native code where a call of math.degrees is a generic call.
DEG_PER_RAD: Final = 180.0 / math.pi
RAD_PER_DEG: Final = math.pi / 180.0
_PI: Final = math.pi
_TWO_PI: Final = 2.0 * math.pi


def finite(value: float) -> bool:
    """``math.isfinite`` for a float, from the two tests the compiled modules have natively."""
    return not (math.isinf(value) or math.isnan(value))


def compass_deg_to_psi(compass_deg: float) -> float:
    """Compass bearing (deg, clockwise from north) -> psi (rad, CCW from east), wrapped to (-pi, pi]."""
    return wrap_pi((90.0 - compass_deg) * RAD_PER_DEG)


def psi_to_compass_deg(psi: float) -> float:
    """psi (rad, CCW from east) -> compass bearing (deg, clockwise from north) in [0, 360)."""
    return (90.0 - psi * DEG_PER_RAD) % 360.0


def wrap_pi(angle: float) -> float:
    """Wrap an angle in radians to (-pi, pi]; an infinite angle is a ValueError (as math.fmod's)."""
    # Python's float % is C's fmod with a negative remainder moved up by 2 pi (a zero one made
    # +0.0), the very sum the "<= 0.0" branch below makes of fmod's: the same double as with
    # math.fmod, and native code in the compiled modules (math.fmod is a generic call there).
    if math.isinf(angle):
        raise ValueError("math domain error")
    wrapped = (angle + _PI) % _TWO_PI
    if wrapped <= 0.0:
        wrapped += _TWO_PI
    return wrapped - _PI


class GpsFix(Record):
    """One position fix (from GGA, or RMC/GNS when GGA is absent)."""

    _fields = ("t", "receiver_time", "latitude_deg", "longitude_deg", "x", "y", "fix_quality", "satellites", "hdop", "altitude_m")
    t: Final[float]
    receiver_time: Final[datetime | None]
    latitude_deg: Final[float]
    longitude_deg: Final[float]
    x: Final[float]
    y: Final[float]
    fix_quality: Final[int]
    satellites: Final[int | None]
    hdop: Final[float | None]
    altitude_m: Final[float | None]

    def __init__(
        self, t: float, receiver_time: datetime | None, latitude_deg: float, longitude_deg: float, x: float,
        y: float, fix_quality: int, satellites: int | None, hdop: float | None, altitude_m: float | None = None,
    ) -> None:
        self.t = t
        self.receiver_time = receiver_time
        self.latitude_deg = latitude_deg
        self.longitude_deg = longitude_deg
        self.x = x
        self.y = y
        self.fix_quality = fix_quality
        self.satellites = satellites
        self.hdop = hdop
        self.altitude_m = altitude_m


class GpsVelocity(Record):
    """The receiver's own Doppler speed and course over ground (RMC or VTG)."""

    _fields = ("t", "receiver_time", "speed_mps", "course_compass_deg")
    t: Final[float]
    receiver_time: Final[datetime | None]
    speed_mps: Final[float]
    course_compass_deg: Final[float | None]  # None when the receiver reports no course (e.g. at rest)

    def __init__(
        self, t: float, receiver_time: datetime | None, speed_mps: float, course_compass_deg: float | None,
    ) -> None:
        self.t = t
        self.receiver_time = receiver_time
        self.speed_mps = speed_mps
        self.course_compass_deg = course_compass_deg

    @property
    def vx(self) -> float:
        """East component of the ground velocity (m/s)."""
        if self.course_compass_deg is None:
            return 0.0
        return self.speed_mps * math.sin(self.course_compass_deg * RAD_PER_DEG)

    @property
    def vy(self) -> float:
        """North component of the ground velocity (m/s)."""
        if self.course_compass_deg is None:
            return 0.0
        return self.speed_mps * math.cos(self.course_compass_deg * RAD_PER_DEG)


class GpsHeading(Record):
    """True heading from a GPS compass (HDT; the Hemisphere V101 of Table 4-1 is one)."""

    _fields = ("t", "heading_compass_deg")
    t: Final[float]
    heading_compass_deg: Final[float]

    def __init__(self, t: float, heading_compass_deg: float) -> None:
        self.t = t
        self.heading_compass_deg = heading_compass_deg


class GyroSample(Record):
    """Yaw rate about the ENU z axis (up), rad/s, positive counter-clockwise."""

    _fields = ("t", "yaw_rate", "device_time_s")
    t: Final[float]
    yaw_rate: Final[float]
    device_time_s: Final[float | None]  # the IMU's own sample clock (MAVLink time_usec), if it sends one

    def __init__(self, t: float, yaw_rate: float, device_time_s: float | None = None) -> None:
        self.t = t
        self.yaw_rate = yaw_rate
        self.device_time_s = device_time_s


class EncoderAngles(Record):
    """Throttle-arm and steering-wheel angles from the encoder counters, degrees.

    ``throttle_deg`` is positive forward of neutral; ``steering_deg`` is the
    steering-wheel (servo output) angle, positive turning the boat to port (CCW).
    """

    _fields = ("t", "throttle_deg", "steering_deg", "sequence")
    t: Final[float]
    throttle_deg: Final[float]
    steering_deg: Final[float]
    sequence: Final[int]

    def __init__(self, t: float, throttle_deg: float, steering_deg: float, sequence: int) -> None:
        self.t = t
        self.throttle_deg = throttle_deg
        self.steering_deg = steering_deg
        self.sequence = sequence


class ServoCommand(Record):
    """Command voltages to the two servo amplifiers, volts in [-10, 10]."""

    _fields = ("throttle_volts", "steering_volts")
    throttle_volts: Final[float]
    steering_volts: Final[float]

    def __init__(self, throttle_volts: float, steering_volts: float) -> None:
        self.throttle_volts = throttle_volts
        self.steering_volts = steering_volts

    @staticmethod
    def zero() -> "ServoCommand":
        return ServoCommand(0.0, 0.0)
