"""GPS driver: NMEA 0183 bytes from a transport -> fixes in the mission's UTM zone.

The transport gives bytes (a serial port, an in-memory link, a recorded log);
``drivers.nmea`` frames and parses them (checksum required) and converts to UTM
with the run's fixed projection.  Rejects are counted by reason in the health.
"""

from __future__ import annotations

from drivers.geo import UtmProjection
from drivers.nmea import NmeaDecoder, NmeaFramer
from drivers.ports import Health, PortBase
from drivers.signals import GpsFix, GpsHeading, GpsVelocity
from drivers.transports import ByteSource

GpsSample = GpsFix | GpsVelocity | GpsHeading


class GpsDriver(PortBase):
    """NMEA GPS receiver (GGA/RMC/VTG/HDT...) on a byte transport."""

    def __init__(
        self,
        source: ByteSource,
        projection: UtmProjection,
        *,
        min_fix_quality: int = 1,
        max_hdop: float | None = None,
        stale_after_s: float = 0.5,
    ) -> None:
        super().__init__()
        self.source = source
        self.framer = NmeaFramer()
        self.decoder = NmeaDecoder(projection, min_fix_quality=min_fix_quality, max_hdop=max_hdop)
        self.health = Health("gps", stale_after_s)
        self.latest_fix: GpsFix | None = None

    def read(self, t: float) -> list[GpsSample]:
        data = self._read_source(self.source, t)
        out: list[GpsSample] = []
        if data:
            rejected_before = sum(self.decoder.counters.rejected.values())
            for line in self.framer.feed(data):
                out.extend(self.decoder.decode(line, t))
            if sum(self.decoder.counters.rejected.values()) != rejected_before:
                self.health.rejected.clear()
                self.health.rejected.update(self.decoder.counters.rejected)
            for sample in out:
                if isinstance(sample, GpsFix):
                    self.latest_fix = sample
                    self.health.good(t)
        self.health.update(t)
        return out
