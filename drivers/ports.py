"""Device ports: what the loop sees of each device, whatever the backend.

A port (GPS, gyro, encoders, servo amplifiers) is opened and closed safely any
number of times (and is a context manager), is read or written once per tick
with the loop time passed in, and publishes its health: state, the age of its
last good sample, and counters of what it accepted and rejected, by reason.

Backends split a pure codec (bytes in -> samples out; commands in -> frames out)
from a transport (serial port, CAN bus, in-memory queue, recorded log), so the
same codec runs on the boat, in the lockstep simulation and in replay
(docs/drivers.md).

Faults never leave a port: a transport that raises ``OSError`` on read is
recorded in the health (``error``, ``rejected["read_error"]``), and a transport
that reports its own state (``error`` while down, ``faults`` by reason: the
reconnecting serial link and CAN bus) has it copied into the health on every
read, so a port whose device is unplugged shows state ``error`` with the reason
and its counters, and recovers by itself when the transport reconnects.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

from drivers.transports import ByteSource
from common.signals import EncoderAngles, GpsFix, GpsHeading, GpsVelocity, GyroSample, ServoCommand

CONNECTING, OK, STALE, ERROR = "connecting", "ok", "stale", "error"
_ABSENT = object()


def absorb_counts(into: Counter[str], seen: Counter[str], counts: Mapping[str, int]) -> None:
    """Add to ``into`` what ``counts`` (a running total kept elsewhere) gained since ``seen``; update ``seen``."""
    for reason, total in counts.items():
        gained = total - seen[reason]
        if gained > 0:
            into[reason] += gained
            seen[reason] = total


@dataclass
class Health:
    """Health of one driver.  ``state`` is derived from the sample age at ``update``."""

    name: str
    stale_after_s: float
    state: str = CONNECTING
    last_good_t: float | None = None
    accepted: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    error: str | None = None

    def good(self, t: float) -> None:
        self.accepted += 1
        self.last_good_t = t

    def reject(self, reason: str, count: int = 1) -> None:
        self.rejected[reason] += count

    def age(self, t: float) -> float:
        return math.inf if self.last_good_t is None else t - self.last_good_t

    def update(self, t: float) -> str:
        if self.error is not None:
            self.state = ERROR
        elif self.last_good_t is None:
            self.state = CONNECTING
        else:  # age(t), written out (every port updates its health every tick)
            self.state = OK if t - self.last_good_t <= self.stale_after_s else STALE
        return self.state

    def snapshot(self, t: float) -> dict[str, object]:
        age = self.age(t)
        return {
            "state": self.update(t),
            "age_s": None if math.isinf(age) else round(age, 4),
            "accepted": self.accepted,
            "rejected": dict(self.rejected),
            "error": self.error,
        }


@runtime_checkable
class Port(Protocol):
    health: Health

    def open(self) -> None: ...

    def close(self) -> None: ...


class GpsPort(Port, Protocol):
    def read(self, t: float) -> list[GpsFix | GpsVelocity | GpsHeading]: ...


class GyroPort(Port, Protocol):
    def read(self, t: float) -> list[GyroSample]: ...


class EncoderPort(Port, Protocol):
    def read(self, t: float) -> list[EncoderAngles]: ...


class ServoPort(Port, Protocol):
    def write(self, t: float, command: ServoCommand) -> None: ...

    def safe(self, t: float) -> None:
        """Command 0 V on both axes now (used on close, on exceptions, on signals)."""
        ...


class PortBase:
    """Open/close bookkeeping shared by every driver; subclasses implement _open/_close."""

    health: Health

    def __init__(self) -> None:
        self.is_open = False
        self._transport_faults_seen: Counter[str] = Counter()
        self._silent_transport: object = _ABSENT  # the last transport found to report nothing of its own

    def open(self) -> None:
        if not self.is_open:
            self._open()
            self.is_open = True

    def close(self) -> None:
        if self.is_open:
            try:
                self._close()
            finally:
                self.is_open = False

    def _read_source(self, source: ByteSource, t: float) -> bytes:
        """Bytes from a transport; an OS error (unplugged port) goes to health, never up the loop.

        A transport that reports its own faults (``error``/``faults``, e.g. ``SerialByteLink``)
        has them copied into the health here.
        """
        try:
            data = source.read(t)
        except OSError as exc:
            self.health.error = str(exc)
            self.health.reject("read_error")
            return b""
        self.health.error = None
        self._sync_transport(source)
        return data

    def _sync_transport(self, transport: object) -> None:
        """Copy a transport's ``error`` (while it is down) and new ``faults`` counts into the health.

        Transports without these attributes (``MemoryByteLink``, a bare ``can.BusABC``) leave the
        health as the driver set it; such a transport is remembered, so the lookups (through a
        tap's ``__getattr__`` each tick) are made once, not on every read.  Every transport that
        reports sets both attributes when it is built.
        """
        if transport is self._silent_transport:
            return
        error: object = getattr(transport, "error", _ABSENT)
        faults: object = getattr(transport, "faults", _ABSENT)
        if error is _ABSENT and faults is _ABSENT:
            self._silent_transport = transport
            return
        if error is not _ABSENT:
            self.health.error = error if error is None else str(error)
        if isinstance(faults, Mapping) and faults:
            absorb_counts(self.health.rejected, self._transport_faults_seen, faults)

    def _open_transport(self, transport: object) -> None:
        """Open a transport the port owns (a byte link), if it has an ``open``; never raises past the port."""
        opener = getattr(transport, "open", None)
        if callable(opener):
            try:
                opener()
            except OSError as exc:
                self.health.error = str(exc)
                self.health.reject("open_failed")

    def _close_transport(self, transport: object) -> None:
        closer = getattr(transport, "close", None)
        if callable(closer):
            try:
                closer()
            except OSError:
                pass

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def __enter__(self) -> "PortBase":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
