"""GPS driver: NMEA 0183 bytes from a transport -> fixes in the mission's UTM zone.

The transport gives bytes (a serial port, an in-memory link, a recorded log);
``drivers.nmea`` frames and parses them (checksum required) and converts to UTM
with the run's fixed projection.  A velocity (RMC, VTG) is taken only while the receiver's last
position sentence was an accepted fix, at most ``FIX_HOLD_S`` (1.5 s) old.  Rejects are counted
by reason in the health,
together with the transport's faults (an unplugged serial port shows as health
state ``error`` naming the port, and the reconnect in the link's counters).

The driver owns its byte link: ``open()``/``close()`` open and close it when it
has those methods (``SerialByteLink``, ``MemoryByteLink``).
"""

from __future__ import annotations

from collections import Counter

from common.geo import UtmProjection
from drivers.nmea import NmeaDecoder, NmeaFramer
from drivers.ports import Health, PortBase, absorb_counts
from common.signals import GpsFix, GpsHeading, GpsVelocity
from drivers.transports import ByteSource

GpsSample = GpsFix | GpsVelocity | GpsHeading

FIX_HOLD_S = 1.5
"""How long (receive time) an accepted fix vouches for the velocities (RMC, VTG) after it, at most:
1.5 periods of a 1 Hz receiver, the slowest NMEA receivers (hemi.log's is 2 Hz, the V101 10 Hz).
The receiver's next position sentence (GGA/GNS) decides first: rejected, it vouches for nothing.
The limit is for a receiver whose position sentences stop while its velocities go on."""


class GpsDriver(PortBase):
    """NMEA GPS receiver (GGA/RMC/VTG/HDT...) on a byte transport."""

    def __init__(
        self,
        source: ByteSource,
        projection: UtmProjection,
        *,
        min_fix_quality: int = 1,
        max_hdop: float | None = None,
        min_satellites: int = 1,
        stale_after_s: float = 0.5,
        fix_hold_s: float = FIX_HOLD_S,
    ) -> None:
        """``fix_hold_s``: ``NmeaDecoder``'s: how long an accepted fix vouches for the velocities after
        it, at most (the next position sentence decides first)."""
        super().__init__()
        self.source = source
        self.framer = NmeaFramer()
        self.decoder = NmeaDecoder(
            projection, min_fix_quality=min_fix_quality, max_hdop=max_hdop, min_satellites=min_satellites,
            fix_hold_s=fix_hold_s,
        )
        self.health = Health("gps", stale_after_s)
        self.latest_fix: GpsFix | None = None
        # Bytes read, and the count and the decoder's accepted sentences at the last accepted fix: what
        # came since (the core's log: bytes but no good sample is a wrong baud rate, not a dead GPS).
        self.bytes_in = 0
        self.bytes_at_good = 0
        self.sentences_at_good = 0
        self._decoder_rejects_seen: Counter[str] = Counter()

    def read(self, t: float) -> list[GpsSample]:
        data = self._read_source(self.source, t)
        out: list[GpsSample] = []
        if data:
            self.bytes_in += len(data)
            decoder = self.decoder
            counters = decoder.counters
            rejected_before = counters.total_rejected
            for line in self.framer.feed(data):
                out += decoder.decode(line, t)
            if counters.total_rejected != rejected_before:
                absorb_counts(self.health.rejected, self._decoder_rejects_seen, counters.rejected)
            for sample in out:
                if isinstance(sample, GpsFix):
                    self.latest_fix = sample
                    self.health.good(t)
                    self.bytes_at_good = self.bytes_in
                    self.sentences_at_good = counters.total_accepted
        self.health.update(t)
        return out

    def _open(self) -> None:
        self._open_transport(self.source)

    def _close(self) -> None:
        self._close_transport(self.source)
