"""Imports from the field: recordings made by other tools, replayed through the boat's drivers and observers.

    replay_import(path, *, config=None, out_log=None, kind=None) -> summary dict

What it is for: a capture from a receiver, a CAN logger or an autopilot (not a field log of
this stack: those are ``hil.record.replay``'s) is fed, on a tick grid at the config's loop rate
(``loop.rate_hz``), through the same code that meets the devices on the boat, then through
the heading reference and the observers.  There is no mission, no supervisor and no
controller: nothing is commanded, nothing is driven.

Formats (``kind``; detected from the extension and the content when not given):

``nmea``       NMEA 0183 captures, streamed by ``hil.record.check_nmea.iter_capture``: a gpsd regression
               log (``#`` comments, no timestamps), a plain capture, or a logger's text log with
               a wall-clock prefix per line (ArduSub's ``nmea_log.txt``).  The bytes go, line by
               line, into a ``drivers.log_transports.ReplayByteSource`` read by
               ``drivers.gps.GpsDriver`` (its ``NmeaFramer`` and ``NmeaDecoder``, checksums
               required, the config's ``drivers.gps.min_fix_quality``, ``min_satellites`` and ``max_hdop``).
               Pacing (``nmea_pacing``): ``prefix``, the logger's wall-clock time of each line;
               ``receiver``, the receiver's own UTC time of day in its sentences: a GGA, GNS,
               RMC or ZDA (``CLOCK_TYPES``, the types the driver decodes with a time) of a GNSS
               talker (``GNSS_TALKERS``: GP, GN, GL, GA, GB, BD, GQ, QZ, GI), or, in a capture
               with none, of the talkers whose fixes carry a time (humminbird-M37's ``$INGGA``);
               never a proprietary sentence's (``$PUBX``) or another talker's (an instrument's
               ``$IIZDA`` on a multiplexer: counted in ``not_a_clock``); a line without one
               keeps the time of the last one; midnight rolls over; ``rate``, a new epoch every ``1 / nmea_rate_hz`` s (default the
               config's ``drivers.gps.rate_hz``), an epoch ending where a position sentence type
               (GGA, GNS, RMC, GLL) repeats.  ``auto``: ``prefix`` for a logger's text,
               ``receiver`` when any sentence carries a time, else ``rate``.  The receiver's
               and the logger's times are judged as every kind's record times are (below):
               humminbird-M37's clock that steps back 13 s while its positions go on is a
               discontinuity (``time_jumps``), a sentence late by up to
               ``BACKWARD_TOLERANCE_S`` is held (``time_backwards``, the same count as
               ``time.out_of_order``).
``can``        python-can logs (ASC, BLF, TRC, MF4, candump ``.log``), read by
               ``drivers.log_sources.CanLogFrames`` (a text log's garbled lines skipped and
               counted in ``input.garbled_lines``, the first in ``input.first_garbled``; a
               binary log that fails mid-file gives the frames before and ``input.stopped``,
               one line saying where); every frame goes into a
               ``ReplayCanBus`` read by ``drivers.actuator_bus.EncoderDriver`` (ENCODER_COUNTS
               of ``configs/boat.dbc``; other IDs counted as ``other_frames``).  Times: the
               frames' timestamps.
``dataflash``  ArduPilot DataFlash ``.bin``: the GPS fixes, velocities and IMU gyro samples of
               ``drivers.log_sources.DataFlashLog`` (the format holds decoded records, not a
               device's bytes), at the autopilot's ``TimeUS``; what pymavlink skipped in a
               corrupt stretch is counted in ``input.corrupt`` (never printed).
``tlog``       MAVLink telemetry logs (8-byte big-endian microsecond timestamp + one raw
               MAVLink message, as MAVProxy and Mission Planner write them), read by pymavlink's
               ``mavutil.mavlogfile``: every message's bytes (also those pymavlink flags as
               bad) go into a ``ReplayByteSource`` read by ``drivers.gyro.GyroDriver`` with
               ``MavlinkGyroCodec`` (HIGHRES_IMU, SCALED_IMU*, RAW_IMU with the config's
               ``ports.gyro.raw_imu_scale_rad_s``); GPS_RAW_INT gives the fixes (there is no
               MAVLink GPS driver on the boat): fix type as ArduPilot's GPS status
               (``ARDUPILOT_GPS_STATUS_TO_GGA_QUALITY``; no fix -> ``rejected["no_fix"]``, other
               types -> ``rejected["other_fix_type"]``), ``eph`` / 100 as HDOP, ``vel`` and
               ``cog`` as speed and course.  Times: the log's timestamps.  Garbage between
               records desynchronises pymavlink's reader until the next plausible timestamp
               (its ``scan_timestamp``); what it skips is fed to the codec and counted there.

Every sample gets the time of the tick that reads it (as on the boat).  Record times, every
kind (``_Timeline``, one rule): the run starts at 0 at the first record; a step forward of up to
``MAX_GAP_S`` advances it by that step, a step back of up to ``BACKWARD_TOLERANCE_S`` is held at
the current time (``time.out_of_order``); a record whose time leaves the line and the next
record comes back to it (a flipped bit in a tlog's or a CAN log's timestamp, far forward or
back or a few seconds off) is a lone outlier, kept and held at the current time
(``time.time_outliers``); times that jump and stay there (a clock reset, a logger paused for a
day) are a discontinuity: the run advances by the last step forward and goes on
(``time.time_jumps``; forward ones also in ``gaps_skipped``, the time stepped over in
``skipped_s``).  So no run time steps by more than ``MAX_GAP_S`` a record, and a run time past
what a field log's nanosecond log time holds (a rate pacing slower than any capture) is a
FieldImportError.

Heading and observers: the observers (``hil.core.estimation.build_smo``; also Table 4-3's when the
config runs it alongside) start at the first fix, in the UTM zone of that fix
(``common.geo.UtmProjection.for_origin``).  psi is measured only where a gyro is
(DataFlash, tlog): ``observers.heading_reference.HeadingReference`` integrates it from the
first sample with bias 0 (no rest window is known); its constant of integration is the
first HDT heading, else the first course over ground at ``cog_min_speed_mps`` or more (none:
psi stays relative to the first sample, ``heading.initial_source`` is null), after which the
configured aiding (HDT, course over ground) keeps psi and the bias on the reference as in
the core.  An NMEA or CAN import has no gyro: the psi channel has no measurement.

Summary: per source what was accepted and rejected by reason, the ticks and duration, the
fixes, the heading, and per observer the final estimate, the position innovation (each new
fix minus the previous tick's estimate advanced by its rate over one period; RMS and max)
the residual |estimate - fix| at the tick of the last fix, and ``speed_vs_receiver``: the
estimated speed against the receiver's own (Doppler) speed of each velocity sample, which
the observers never see (RMS and max).  With ``out_log`` (a
``hil.record.field_log.LogWriter``) it records ``/run``, ``/config``, ``/tick``, ``/raw/gps``
(NMEA), ``/raw/gyro`` (tlog), ``/raw/can`` (CAN), ``/gps/fix``, ``/estimates/<observer>`` and
``/health`` in ``hil.record.field_log``'s topics; the caller closes it.

Memory: every kind is streamed: CAN logs, DataFlash and tlog files record by record (queued
only until the tick that reads them), NMEA captures a block at a time (``iter_capture``: one
pass for the kind, one to the first fix, one for the run), so memory stays flat however long.

Bad input: a missing, unreadable or empty file, an unknown format, a file that is not of the
kind given, or a file corrupt past what its reader skips raises :class:`FieldImportError`,
one line naming the file.  Bad records inside a readable file (the corpus's bad checksums,
garbage, error frames, bad CRCs) are counted by reason, never raised.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import struct
import time
from collections import Counter, deque
from collections.abc import Callable
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any, Final, Literal

import can

from drivers.actuator_bus import EncoderDriver
from common.geo import ProjectionError, UtmProjection
from drivers.gps import GpsDriver
from drivers.gyro import GyroDriver, MavlinkGyroCodec
from drivers.log_sources import (
    ARDUPILOT_GPS_STATUS_TO_GGA_QUALITY,
    DATAFLASH_MAGIC,
    CanLogFrames,
    DataFlashLog,
    LogSourceError,
)
from drivers.log_transports import ReplayByteSource, ReplayCanBus
from drivers.nmea import NmeaDecoder, NmeaFramer
from common.signals import GpsFix, GpsHeading, GpsVelocity, GyroSample, compass_deg_to_psi
from hil.record.log_reader import looks_like_mcap
from hil.record.check_nmea import NMEA_LINE_RE, CaptureInfo, InputError, iter_capture, scan_capture
from hil.core.config import Config
from hil.core.estimation import Estimation
from hil.core.ports import TickTime, build_ports
from hil.core.recording import Recorder, wall_clock_utc
from hil.sim.config import load_config

Kind = Literal["nmea", "can", "dataflash", "tlog"]
KINDS: Final[tuple[str, ...]] = ("nmea", "can", "dataflash", "tlog")
NmeaPacing = Literal["auto", "prefix", "receiver", "rate"]

MAX_GAP_S: Final = 60.0
"""A record time this much or less after the last one advances the run by it; more is an outlier or a
discontinuity (``_Timeline``)."""
BACKWARD_TOLERANCE_S: Final = 1.0
"""A record time this much or less before the last one is held (a late record); more is an outlier or a
discontinuity (``_Timeline``)."""

CAN_SUFFIXES: Final = frozenset({".asc", ".blf", ".trc", ".mf4"})
NMEA_SUFFIXES: Final = frozenset({".nmea", ".txt"})
_CANDUMP_RE: Final = re.compile(rb"^\s*\(\d+(?:\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]+#", re.MULTILINE)
_LOGGER_TIME_RE: Final = re.compile(rb"^(\d{4}-\d\d-\d\d[ T]\d\d:\d\d:\d\d(?:\.\d+)?)")
_POSITION_TYPES: Final = frozenset({"GGA", "GNS", "RMC", "GLL"})
_TLOG_MIN_US, _TLOG_MAX_US = 946_684_800_000_000, 4_102_444_800_000_000  # 2000-01-01 .. 2100-01-01
_MAVLINK_STX: Final = (0xFE, 0xFD)
_UNIX_EPOCH: Final = datetime(1970, 1, 1, tzinfo=timezone.utc)
_SNIFF_BYTES: Final = 65536
_NEG_INF: Final = float("-inf")


class FieldImportError(ValueError):
    """A recording that cannot be imported: one line, naming the file."""

    def __init__(self, path: str | os.PathLike[str], message: str) -> None:
        self.path = str(path)
        self.message = message
        super().__init__(f"{self.path}: {message}")


# ---------------------------------------------------------------------------------------------
# Format detection
# ---------------------------------------------------------------------------------------------


def _head(p: Path, n: int = _SNIFF_BYTES) -> bytes:
    try:
        with p.open("rb") as f:
            return f.read(n)
    except FileNotFoundError:
        raise FieldImportError(p, "file not found") from None
    except IsADirectoryError:
        raise FieldImportError(p, "not a regular file") from None
    except OSError as exc:
        raise FieldImportError(p, f"cannot read the file ({exc.strerror or exc})") from None


def _looks_like_tlog(head: bytes) -> bool:
    if len(head) < 9:
        return False
    (us,) = struct.unpack(">Q", head[:8])
    return _TLOG_MIN_US <= us <= _TLOG_MAX_US and head[8] in _MAVLINK_STX


def detect_kind(path: str | os.PathLike[str]) -> Kind:
    """The import kind of a file, from its extension and its first 64 KiB; FieldImportError if none fits."""
    p = Path(path)
    if not p.exists():
        raise FieldImportError(p, "file not found")
    if not p.is_file():
        raise FieldImportError(p, "not a regular file")
    head = _head(p)
    if not head:
        raise FieldImportError(p, "empty file")
    suffix = p.suffix.lower()
    if looks_like_mcap(head):
        raise FieldImportError(p, "an MCAP field log of this stack, not an import: replay it with hil.record.replay")
    if head.startswith(DATAFLASH_MAGIC):
        return "dataflash"
    if suffix == ".tlog" or _looks_like_tlog(head):
        return "tlog"
    if suffix in CAN_SUFFIXES or _CANDUMP_RE.search(head):
        return "can"
    if suffix == ".bin":
        return "dataflash"  # DataFlashLog says what is wrong with it
    if suffix in NMEA_SUFFIXES or NMEA_LINE_RE.search(head):
        return "nmea"
    raise FieldImportError(
        p, f"unknown format ({suffix or 'no suffix'}): not NMEA, a CAN log, a DataFlash .bin or a MAVLink .tlog"
    )


# ---------------------------------------------------------------------------------------------
# Samples that come decoded (DataFlash, the tlog's GPS): a queue read like a driver
# ---------------------------------------------------------------------------------------------


class _SampleQueue:
    """Decoded samples handed out, re-stamped with the reading tick's time, at the first tick >= their time."""

    def __init__(self) -> None:
        self._q: deque[tuple[float, Any]] = deque()

    def push(self, t: float, sample: Any) -> None:
        self._q.append((t, sample))

    def read(self, now: float) -> list[Any]:
        q, out = self._q, []
        while q and q[0][0] <= now:
            out.append(q.popleft()[1].replace(t=now))
        return out


class _CountingReplayBus(ReplayCanBus):
    """A ReplayCanBus that counts the frames pushed and handed to the driver (so the end can drain it)."""

    def __init__(self) -> None:
        super().__init__()
        self.pushed = 0
        self.handed = 0

    def push(self, t: float, msg: can.Message) -> None:
        super().push(t, msg)
        self.pushed += 1

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = super().recv(timeout)
        if msg is not None:
            self.handed += 1
        return msg


# ---------------------------------------------------------------------------------------------
# The pipeline: ports -> heading reference -> observers, once per tick
# ---------------------------------------------------------------------------------------------


@dataclasses.dataclass
class _Innovation:
    n: int = 0
    sum_sq: float = 0.0
    max: float = 0.0

    def add(self, d: float) -> None:
        self.n += 1
        self.sum_sq += d * d
        self.max = max(self.max, d)

    def as_dict(self, unit: str = "m") -> dict[str, Any]:
        return {"n": self.n, f"rms_{unit}": _r(math.sqrt(self.sum_sq / self.n)) if self.n else None,
                f"max_{unit}": _r(self.max) if self.n else None}


def _r(v: float | None, nd: int = 4) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, nd)


class _Pipeline:
    """What the core does with the drivers' samples up to the observers (``hil.core.runtime.Core.update``
    without the supervisor), plus the import's initial heading and bookkeeping."""

    def __init__(self, cfg: Config, log: Recorder | None) -> None:
        self.cfg = cfg
        self.log = log
        self.period = 1.0 / cfg.loop.rate_hz
        self.gps: Any = None  # GpsDriver or _SampleQueue
        self.gyro: Any = None  # GyroDriver or _SampleQueue
        self.encoders: EncoderDriver | None = None
        self.bus: ReplayCanBus | None = None  # its clock follows the ticks
        self.estimation = Estimation(cfg, log)  # the core's measurement processing, shared
        self.heading = self.estimation.heading
        self.observers = self.estimation.observers
        self.estimates = self.estimation.estimates
        self.innovation = {name: _Innovation() for name in self.observers}
        self.residual: dict[str, float] = {}  # |estimate - fix| at the tick of the last fix
        self.doppler = {name: _Innovation() for name in self.observers}  # |speed - the receiver's own speed|
        self.counts: Counter[str] = Counter()
        self.ticks = 0
        self.t_first: float | None = None
        self.t_last = 0.0
        self.tick_time = TickTime()  # the tick being run (the CAN tap stamps frames with it)
        self.last_fix: GpsFix | None = None
        self.first_fix: GpsFix | None = None
        self.last_encoder: Any = None
        self.initial_source: str | None = None
        self._hdt_seen_t = _NEG_INF
        self._next_health_t = 0.0

    # -------------------------------------------------------------- ports (hil.core.ports, as the core's)
    def nmea_gps(self, projection: UtmProjection) -> ReplayByteSource:
        src = ReplayByteSource()
        self.gps = build_ports(self.cfg, projection, gps=src, log=self.log, tick=self.tick_time).gps
        return src

    def mavlink_gyro(self) -> ReplayByteSource:
        src = ReplayByteSource()
        decoder = MavlinkGyroCodec(raw_scale_rad_s=self.cfg.ports.gyro.raw_imu_scale_rad_s)
        self.gyro = build_ports(self.cfg, gyro=src, gyro_decoder=decoder, log=self.log, tick=self.tick_time).gyro
        return src

    def encoder_bus(self) -> _CountingReplayBus:
        bus = _CountingReplayBus()
        self.bus = bus
        # (a ReplayCanBus is python-can's bus as the encoder driver uses it: recv, send, shutdown)
        self.encoders = build_ports(self.cfg, bus=bus, servo=False, log=self.log,  # type: ignore[arg-type]
                                    tick=self.tick_time).encoders
        return bus

    def close(self) -> None:
        for port in (self.gps, self.gyro, self.encoders):
            close = getattr(port, "close", None)
            if callable(close):
                close()

    # -------------------------------------------------------------- one tick
    def tick(self, t: float) -> None:
        period, log = self.period, self.log
        self.tick_time.now = t
        if self.t_first is None:
            self.t_first = t
        if log is not None:
            log.put("/tick", t, {"t": t, "period": period, "late_s": 0.0})
        if self.bus is not None:
            self.bus.set_time(t)
        gps_samples = self.gps.read(t) if self.gps is not None else []
        gyro_samples = self.gyro.read(t) if self.gyro is not None else []
        encoder_samples = self.encoders.read(t) if self.encoders is not None else []
        heading = self.heading
        # The constant of integration of psi, before the samples are used: the first HDT, else the
        # first course over ground from a boat that moves (without a fresh HDT).
        doppler: float | None = None
        for s in gps_samples:
            if isinstance(s, GpsFix):
                self.counts["fixes"] += 1
                if self.first_fix is None:
                    self.first_fix = s
            elif isinstance(s, GpsHeading):
                self.counts["headings"] += 1
                self._initial_heading(compass_deg_to_psi(s.heading_compass_deg), "hdt")
                self._hdt_seen_t = t
            elif isinstance(s, GpsVelocity):
                self.counts["velocities"] += 1
                doppler = s.speed_mps
                if (s.course_compass_deg is not None and s.speed_mps >= heading.p.cog_min_speed_mps
                        and t - self._hdt_seen_t > heading.p.hdt_stale_s):
                    self._initial_heading(compass_deg_to_psi(s.course_compass_deg), "cog")
        fixes = self.estimation.take_gps(t, gps_samples)
        new_fix = fixes[-1] if fixes else None
        self.counts["gyro_samples"] += len(gyro_samples)
        if gyro_samples and not heading.integrating:
            heading.start(0.0)
        self.estimation.take_gyro(t, gyro_samples)
        if encoder_samples:
            self.counts["encoder_samples"] += len(encoder_samples)
            self.last_encoder = encoder_samples[-1]
        if new_fix is not None:
            self.last_fix = new_fix
        previous = dict(self.estimates)
        self.estimation.step_observers(t, period)
        for name, est in self.estimates.items():
            prev = previous.get(name)
            if new_fix is not None and prev is not None:
                px = prev.positions[0] + prev.rates[0] * period
                py = prev.positions[1] + prev.rates[1] * period
                self.innovation[name].add(math.hypot(new_fix.x - px, new_fix.y - py))
            if new_fix is not None:
                self.residual[name] = math.hypot(est.positions[0] - new_fix.x, est.positions[1] - new_fix.y)
            if doppler is not None:
                self.doppler[name].add(abs(math.hypot(est.rates[0], est.rates[1]) - doppler))
        if log is not None and t >= self._next_health_t:
            self._next_health_t = t + 1.0
            log.put("/health", t, {"t": t, **self.health(t)})
        self.ticks += 1
        self.t_last = t

    def _initial_heading(self, psi_ref: float, source: str) -> None:
        """The constant of integration of psi, once: psi = psi_ref now (HDT, else course over ground)."""
        h = self.heading
        if h.offset is not None:
            return
        self.estimation.set_initial_heading(psi_ref - h.psi_rel)
        self.initial_source = source

    def health(self, t: float) -> dict[str, Any]:
        return {name: port.health.snapshot(t) for name, port in
                (("gps", self.gps), ("gyro", self.gyro), ("encoders", self.encoders))
                if port is not None and hasattr(port, "health")}

    # -------------------------------------------------------------- summary
    def observer_summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in self.observers:
            est = self.estimates.get(name)
            if est is None:
                out[name] = {"started": False}
                continue
            x, y, psi = est.positions
            vx, vy, r = est.rates
            out[name] = {
                "started": True,
                "final": {
                    "t": _r(est.t, 6), "x": _r(x, 3), "y": _r(y, 3), "psi_rad": _r(psi, 5), "vx_mps": _r(vx),
                    "vy_mps": _r(vy), "r_rad_s": _r(r, 5), "speed_mps": _r(math.hypot(vx, vy)),
                },
                "residual_at_last_fix_m": _r(self.residual.get(name)),
                "position_innovation": self.innovation[name].as_dict(),
                "speed_vs_receiver": self.doppler[name].as_dict("mps"),
            }
        return out


class _RunTooLong(ValueError):
    """A tick time beyond what a field log's nanosecond log time holds (replay_import names the file)."""


class _Timeline:
    """The one rule for record times, every kind: a record's own time (s, any origin) -> its run time.

    The run starts at 0 at the first timed record.  Each timed record after it is judged with the
    record before it (the last one in line) and the next timed record (it waits for that one,
    with the records without a time after it):

    * a step forward of at most ``MAX_GAP_S`` advances the run by that step; a step back of at
      most ``BACKWARD_TOLERANCE_S`` is held at the current time (``out_of_order``: a late record);
    * a record the next one leaves again, back in line with the record before (a time far
      forward or back, or a few seconds off, then the records return to their own times: a
      flipped bit, a garbled field) is a lone outlier, held at the current time
      (``time_outliers``);
    * any other step is a jump, and when the next record goes on from it the times jumped and
      stay there: a discontinuity (``time_jumps``; forward ones also in ``gaps_skipped`` and
      ``skipped_s``), where the run advances by the last step forward and goes on from there.
      Jumped-from-and-left-again is an outlier, and the next record the new one to judge.

    The last record (or one followed by ``MAX_PENDING`` records without a time) is judged with
    the one before only.  A time that is not finite is an outlier.  ``wrap_s``: the times are
    times of day (a step across midnight is the short way round).  ``emit(run_time, item)`` gets
    every item once, in order, with run times that never go back and never step by more than
    ``MAX_GAP_S``: no record can take the run anywhere its neighbours do not.
    """

    MAX_PENDING: Final = 10_000

    def __init__(self, emit: Callable[[float, Any], None], first_step_s: float, wrap_s: float | None = None) -> None:
        self._emit = emit
        self._wrap = wrap_s
        self.t = 0.0  # the current run time
        self._step = first_step_s  # the last step forward: what a discontinuity advances by
        self._base: float | None = None  # the own time of the last record in line (unwrapped)
        self._origin = 0.0  # the own time at run time 0, moved by each discontinuity
        self._pending: list[tuple[float | None, Any]] = []  # the record being judged, then the untimed ones after it
        self.time_jumps = 0
        self.gaps_skipped = 0
        self.skipped_s = 0.0
        self.out_of_order = 0
        self.time_outliers = 0

    def _unwrapped(self, own: float) -> float:
        """A time of day moved by whole days to within half a day of the last record in line."""
        w, base = self._wrap, self._base
        if w is None or base is None:
            return own
        return own + w * round((base - own) / w)

    @staticmethod
    def _in_line(d: float) -> bool:
        return -BACKWARD_TOLERANCE_S <= d <= MAX_GAP_S

    def add(self, own: float | None, item: Any) -> None:
        """One record, with its own time (None: it has none and takes the time of the one before)."""
        if own is not None and not math.isfinite(own):
            self.time_outliers += 1
            own = None
        pending = self._pending
        if own is None:
            if not pending:
                self._emit(self.t, item)
                return
            pending.append((None, item))
            if len(pending) > self.MAX_PENDING:
                self._judge(None)
            return
        if self._base is None:  # the first timed record: run time 0
            self._base = self._origin = own
            self._emit(self.t, item)
            return
        u = self._unwrapped(own)
        if pending:
            self._judge(u)
        self._pending.append((u, item))

    def _judge(self, following: float | None) -> None:
        """Place the record waiting, given the own time of the timed record after it (None: none)."""
        judged = self._pending[0][0]
        base = self._base
        assert judged is not None and base is not None
        if following is not None and self._in_line(following - base) and not self._in_line(following - judged):
            self.time_outliers += 1  # it left the line and the next one came back to it
        elif self._in_line(judged - base):
            d = judged - base
            if d >= 0.0:
                if d > 0.0:
                    self._step = d
                self._base = judged
                self.t = judged - self._origin  # not a sum of steps: the records' own spacing, exactly
            else:
                self.out_of_order += 1
        elif following is None or self._in_line(following - judged):
            self.time_jumps += 1
            if judged > base:
                self.gaps_skipped += 1
                self.skipped_s += judged - base - self._step
            self.t += self._step
            self._base, self._origin = judged, judged - self.t
        else:
            self.time_outliers += 1
        pending, self._pending = self._pending, []
        for _, item in pending:
            self._emit(self.t, item)

    def finish(self) -> None:
        """The end of the records: the one waiting is placed."""
        if self._pending:
            self._judge(None)

    def as_dict(self) -> dict[str, Any]:
        return {"time_jumps": self.time_jumps, "gaps_skipped": self.gaps_skipped,
                "skipped_s": _r(self.skipped_s, 3), "out_of_order": self.out_of_order,
                "time_outliers": self.time_outliers}


_MAX_RUN_S: Final = 9.0e9
"""The latest tick time: a field log's log time is an unsigned 64-bit count of ns (1.8e10 s)."""


class _Grid:
    """The tick grid: ``due(T)`` runs every tick before a record's run time T (from a
    :class:`_Timeline`) and says when to push the record; ``finish`` runs the ticks that read
    the last ones."""

    def __init__(self, pipeline: _Pipeline, speed: float | None = None) -> None:
        self.p = pipeline
        self.speed = speed  # pace the ticks at this many times real time (None: as fast as it goes)
        self._wall0: float | None = None
        self._t0 = 0.0
        self.period = pipeline.period
        self.k = 0
        self._unread = False  # records pushed since the last tick

    @property
    def next_t(self) -> float:
        return self.k * self.period

    def timeline(self, emit: Callable[[float, Any], None], first_step_s: float | None = None,
                 wrap_s: float | None = None) -> _Timeline:
        """The records' times on this grid: ``emit(T, item)`` is called with T already due."""
        return _Timeline(lambda T, item: emit(self.due(T), item),
                         self.period if first_step_s is None else first_step_s, wrap_s)

    def due(self, T: float) -> float:
        """The time a record of run time T is pushed at (the ticks before it have run)."""
        if not T <= _MAX_RUN_S:
            raise _RunTooLong(f"a run time of {T:.6g} s, beyond the {_MAX_RUN_S:.3g} s a field log holds")
        while self.next_t < T:
            self.step()
        self._unread = True
        return T

    def step(self) -> None:
        t = self.next_t
        self.p.tick(t)
        self.k += 1
        self._unread = False
        if self.speed is not None:
            if self._wall0 is None:
                self._wall0, self._t0 = time.perf_counter(), t
            ahead = (t - self._t0) / self.speed - (time.perf_counter() - self._wall0)
            if ahead > 0:
                time.sleep(ahead)

    def finish(self, pending: Callable[[], bool] | None = None, max_extra: int = 100_000) -> None:
        """Ticks until every record pushed has been read (at least one tick at or after the last)."""
        if self._unread or self.p.ticks == 0:
            self.step()  # the first tick at or after the last record's time
        extra = 0
        while pending is not None and pending() and extra < max_extra:
            self.step()
            extra += 1


# ---------------------------------------------------------------------------------------------
# NMEA
# ---------------------------------------------------------------------------------------------


GNSS_TALKERS: Final = frozenset({"GP", "GN", "GL", "GA", "GB", "BD", "GQ", "QZ", "GI"})
"""The talkers of a GNSS receiver (NMEA 0183 4.11: GPS, combined, GLONASS, Galileo, BeiDou, QZSS, NavIC)."""
CLOCK_TYPES: Final = frozenset({"GGA", "GNS", "RMC", "ZDA"})
"""The sentence types ``drivers.nmea.NmeaDecoder`` decodes that carry the receiver's UTC time."""
_FIX_CLOCK_TYPES: Final = frozenset({"GGA", "GNS", "RMC"})


def _time_of_day(sentence: str, talkers: frozenset[str]) -> float | None:
    """The UTC time of day (s) of a framed sentence of a clock type (``CLOCK_TYPES``) from one of
    ``talkers``, parsed by pynmea2 (checksum required); None for any other sentence."""
    if sentence[1:3] not in talkers or sentence[3:6] not in CLOCK_TYPES or sentence[6:7] != ",":
        return None
    import pynmea2

    try:
        msg = pynmea2.parse(sentence, check=True)
    except Exception:  # noqa: BLE001 - a sentence pynmea2 cannot parse has no time to pace by
        return None
    ts = getattr(msg, "timestamp", None)
    if ts is None or not hasattr(ts, "hour"):
        return None
    return ts.hour * 3600.0 + ts.minute * 60.0 + ts.second + ts.microsecond * 1e-6


def _sentence_type(sentence: str) -> str:
    return sentence[3:6]


def _clock_talkers(info: CaptureInfo) -> frozenset[str]:
    """Whose times are the receiver's clock: the GNSS talkers when any of them sends a time
    (stops at the first), else the talkers whose fixes (GGA, GNS, RMC) carry one (an integrated
    navigation system's ``$INGGA``, humminbird-M37), else none.  Never a proprietary sentence,
    never another talker's ZDA alone (an instrument's clock)."""
    framer = NmeaFramer()
    fix_talkers: set[str] = set()
    for _, chunk, _ in iter_capture(info):
        for s in framer.feed(chunk):
            talker = s[1:3]
            if talker[:1] == "P" or _sentence_type(s) not in CLOCK_TYPES:
                continue
            if talker in GNSS_TALKERS:
                if _time_of_day(s, GNSS_TALKERS) is not None:
                    return GNSS_TALKERS
            elif _sentence_type(s) in _FIX_CLOCK_TYPES and talker not in fix_talkers:
                if _time_of_day(s, frozenset({talker})) is not None:
                    fix_talkers.add(talker)
    return frozenset(fix_talkers)


class _NmeaClock:
    """The own time of each capture line by the chosen pacing (see the module docstring), handed
    to a :class:`_Timeline` (``receiver``, ``prefix``) or used as it is (``rate``)."""

    def __init__(self, pacing: str, rate_hz: float, talkers: frozenset[str] = frozenset()) -> None:
        self.pacing = pacing
        self.epoch_s = 1.0 / rate_hz
        self.talkers = talkers  # receiver pacing: whose times are the clock (_clock_talkers)
        self.not_a_clock = 0  # receiver pacing: sentences of a clock type from another talker
        self.t = 0.0  # rate pacing: the current epoch's time
        self._seen: set[str] = set()
        self._t0: datetime | None = None
        self._framer = NmeaFramer()  # the driver's framer, on its own copy of the bytes: sentences to pace by

    def receiver(self, chunk: bytes) -> float | None:
        """The receiver's UTC time of day (s) of the line's first clock sentence; None without one."""
        found: float | None = None
        for sentence in self._framer.feed(chunk):
            if sentence[1:3] not in self.talkers:
                self.not_a_clock += _sentence_type(sentence) in CLOCK_TYPES
            elif found is None:
                found = _time_of_day(sentence, self.talkers)
        return found

    def rate(self, chunk: bytes) -> float:
        for sentence in self._framer.feed(chunk):
            kind = _sentence_type(sentence)
            if kind in _POSITION_TYPES:
                if kind in self._seen:
                    self.t += self.epoch_s
                    self._seen.clear()
                self._seen.add(kind)
        return self.t

    def prefix(self, stamp: datetime | None) -> float | None:
        """The logger's time of the line (s since its first stamped line); None without one."""
        if stamp is None:
            return None
        if self._t0 is None:
            self._t0 = stamp
        return (stamp - self._t0).total_seconds()


def _logger_stamp(prefix: bytes) -> datetime | None:
    """The logger's wall-clock time at the start of a line's prefix (``iter_capture``), if any."""
    m = _LOGGER_TIME_RE.match(prefix)
    if m is None:
        return None
    try:
        return datetime.fromisoformat(m[1].decode("ascii"))
    except ValueError:
        return None


def _first_fix_projection(info: CaptureInfo, cfg: Config) -> UtmProjection | None:
    """The UTM zone of the capture's first fix the driver will accept (the driver's framer and decoder)."""
    framer = NmeaFramer()
    d = cfg.drivers.gps
    decoder = NmeaDecoder(None, min_fix_quality=d.min_fix_quality, max_hdop=d.max_hdop,
                          min_satellites=d.min_satellites)
    for _, chunk, _ in iter_capture(info):
        for text in framer.feed(chunk):
            for s in decoder.decode(text, 0.0):
                if isinstance(s, GpsFix):
                    try:
                        return UtmProjection.for_origin(s.latitude_deg, s.longitude_deg)
                    except ProjectionError:
                        continue
    return None


def _import_nmea(
    p: Path, pipe: _Pipeline, grid: _Grid, pacing: NmeaPacing, rate_hz: float | None
) -> dict[str, Any]:
    try:
        return _import_nmea_stream(p, scan_capture(p), pipe, grid, pacing, rate_hz)
    except InputError as exc:
        raise FieldImportError(p, str(exc).removeprefix(f"{p}: ")) from None


def _import_nmea_stream(
    p: Path, capture: CaptureInfo, pipe: _Pipeline, grid: _Grid, pacing: NmeaPacing, rate_hz: float | None
) -> dict[str, Any]:
    """The capture streamed twice or three times (its kind, the first fix's zone, then the run):
    memory stays flat with the capture's length."""
    if not capture.line_count:
        raise FieldImportError(p, "no NMEA data (only comments or logger lines)")
    wants_clock = pacing == "receiver" or (pacing == "auto" and capture.kind != "logger")
    talkers = _clock_talkers(capture) if wants_clock else frozenset()
    if pacing == "auto":
        if capture.kind == "logger":
            pacing = "prefix"
        elif talkers:
            pacing = "receiver"
        else:
            pacing = "rate"
    elif pacing == "prefix" and capture.kind != "logger":
        raise FieldImportError(p, "nmea pacing 'prefix' needs a logger's text log with a time on every line")
    rate = rate_hz if rate_hz is not None else pipe.cfg.drivers.gps.rate_hz
    if not (math.isfinite(rate) and rate > 0.0):
        raise FieldImportError(p, f"nmea rate must be positive, got {rate!r}")
    projection = _first_fix_projection(capture, pipe.cfg) or UtmProjection(31, True)
    src = pipe.nmea_gps(projection)
    clock = _NmeaClock(pacing, rate, talkers)
    timeline = grid.timeline(src.push, clock.epoch_s, 86400.0 if pacing == "receiver" else None)
    for _, chunk, prefix in iter_capture(capture):
        if pacing == "prefix":
            timeline.add(clock.prefix(_logger_stamp(prefix)), chunk)
        elif pacing == "receiver":
            timeline.add(clock.receiver(chunk), chunk)
        else:
            src.push(grid.due(clock.rate(chunk)), chunk)  # its own times: evenly spaced, nothing to judge
    timeline.finish()
    grid.finish()
    gps = pipe.gps
    assert isinstance(gps, GpsDriver)
    counters, fr = gps.decoder.counters, gps.framer
    return {
        "format": capture.kind,
        "pacing": pacing,
        "pacing_rate_hz": rate if pacing == "rate" else None,
        "clock_talkers": sorted(talkers) if pacing == "receiver" else None,
        "not_a_clock": clock.not_a_clock if pacing == "receiver" else None,
        "time_jumps": timeline.time_jumps,
        "time_backwards": timeline.out_of_order,
        "time": timeline.as_dict(),
        "projection": projection.label if pipe.first_fix is not None else None,
        "input": {"lines": capture.line_count, "comment_lines": capture.comment_lines,
                  "logger_lines_skipped": capture.logger_lines},
        "sources": {"gps": {
            "driver": "drivers.gps.GpsDriver",
            "fixes": pipe.counts["fixes"], "velocities": pipe.counts["velocities"],
            "headings": pipe.counts["headings"],
            "accepted": dict(sorted(counters.accepted.items())),
            "rejected": dict(sorted(gps.health.rejected.items())),
            "duplicates": counters.duplicates,
            "framer": {"bytes_in": fr.bytes_in, "sentences": fr.lines_out, "garbage_bytes": fr.garbage_bytes,
                       "overlong_lines": fr.overlong_lines, "non_ascii_lines": fr.non_ascii_lines},
        }},
    }


# ---------------------------------------------------------------------------------------------
# CAN
# ---------------------------------------------------------------------------------------------


def _import_can(p: Path, pipe: _Pipeline, grid: _Grid) -> dict[str, Any]:
    bus = pipe.encoder_bus()
    timeline = grid.timeline(bus.push)
    log = CanLogFrames(p)
    frames = 0
    try:
        for ts, msg in log:
            frames += 1
            timeline.add(ts, msg)
    except LogSourceError as exc:
        raise FieldImportError(p, exc.message) from None
    if frames == 0:
        raise FieldImportError(p, "no CAN frames in the log")
    timeline.finish()
    grid.finish(lambda: bus.handed < bus.pushed)  # more frames due at one time than a read takes
    enc = pipe.encoders
    assert enc is not None
    last = pipe.last_encoder
    return {
        "format": {".log": "candump", "": "can"}.get(p.suffix.lower(), p.suffix.lower().lstrip(".")),
        "input": {"frames": frames, "garbled_lines": log.garbled_lines, "first_garbled": log.first_garbled,
                  "stopped": log.stopped},
        "time": timeline.as_dict(),
        "sources": {"encoders": {
            "driver": "drivers.actuator_bus.EncoderDriver",
            "frames_read": bus.handed,
            "encoder_samples": pipe.counts["encoder_samples"],
            "other_frames": enc.other_frames,
            "rejected": dict(sorted(enc.health.rejected.items())),
            "final": None if last is None else {
                "throttle_deg": _r(last.throttle_deg), "steering_deg": _r(last.steering_deg)},
        }},
    }


# ---------------------------------------------------------------------------------------------
# DataFlash
# ---------------------------------------------------------------------------------------------


def _import_dataflash(p: Path, pipe: _Pipeline, grid: _Grid) -> dict[str, Any]:
    try:
        log = DataFlashLog(p)
    except LogSourceError as exc:
        raise FieldImportError(p, exc.message) from None
    gps, gyro = _SampleQueue(), _SampleQueue()
    pipe.gps, pipe.gyro = gps, gyro
    timeline = grid.timeline(lambda T, s: (gyro if isinstance(s, GyroSample) else gps).push(T, s))
    n = 0
    try:
        for s in log:
            n += 1
            timeline.add(s.t, s)
    except LogSourceError as exc:
        raise FieldImportError(p, exc.message) from None
    if n == 0:
        raise FieldImportError(p, "no GPS or IMU samples in the DataFlash log")
    timeline.finish()
    grid.finish()
    rejected = dict(sorted(log.rejected.items()))
    return {
        "format": "dataflash",
        "projection": log.projection.label if log.projection is not None else None,
        "input": {"samples": n, "samples_by_type": dict(sorted(log.counts.items())),
                  "corrupt": dict(sorted(log.corrupt.items()))},
        "time": timeline.as_dict(),
        "sources": {
            "gps": {"reader": "drivers.log_sources.DataFlashLog", "fixes": pipe.counts["fixes"],
                    "velocities": pipe.counts["velocities"],
                    "rejected": {k: v for k, v in rejected.items()
                                 if k in ("no_fix", "no_time", "out_of_range")}},
            "gyro": {"reader": "drivers.log_sources.DataFlashLog", "samples": pipe.counts["gyro_samples"],
                     "rejected": {k: v for k, v in rejected.items() if k in ("gyro_unhealthy",)}},
        },
        "rejected": rejected,
    }


# ---------------------------------------------------------------------------------------------
# tlog
# ---------------------------------------------------------------------------------------------


class _TlogGps:
    """GPS_RAW_INT -> GpsFix (+ GpsVelocity), in the UTM zone of the first fix."""

    U16_UNKNOWN: Final = 65535

    def __init__(self) -> None:
        self.projection: UtmProjection | None = None
        self.messages = 0
        self.rejected: Counter[str] = Counter()

    def samples(self, msg: Any, t: float) -> list[GpsFix | GpsVelocity]:
        self.messages += 1
        fix_type = int(msg.fix_type)
        quality = ARDUPILOT_GPS_STATUS_TO_GGA_QUALITY.get(fix_type)
        if quality is None:
            self.rejected["no_fix" if fix_type <= 1 else "other_fix_type"] += 1
            return []
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        try:
            if self.projection is None:
                self.projection = UtmProjection.for_origin(lat, lon)
            x, y = self.projection.to_xy(lat, lon)
        except ProjectionError:
            self.rejected["out_of_range"] += 1
            return []
        usec = int(msg.time_usec)
        utc = _UNIX_EPOCH + timedelta(microseconds=usec) if _TLOG_MIN_US <= usec <= _TLOG_MAX_US else None
        hdop = None if msg.eph == self.U16_UNKNOWN else msg.eph / 100.0
        sats = None if msg.satellites_visible == 255 else int(msg.satellites_visible)
        out: list[GpsFix | GpsVelocity] = [GpsFix(t, utc, lat, lon, x, y, quality, sats, hdop, msg.alt * 1e-3)]
        if msg.vel != self.U16_UNKNOWN:
            course = None if msg.cog == self.U16_UNKNOWN else (msg.cog / 100.0) % 360.0
            out.append(GpsVelocity(t, utc, msg.vel / 100.0, course))
        return out


def _import_tlog(p: Path, pipe: _Pipeline, grid: _Grid) -> dict[str, Any]:
    from pymavlink import mavutil

    head = _head(p, 9)
    if len(head) < 9:
        raise FieldImportError(p, "too short for a MAVLink tlog (8-byte timestamp + a message)")
    if not _looks_like_tlog(head):
        raise FieldImportError(
            p, "not a MAVLink tlog (no 8-byte timestamp followed by a MAVLink frame at the start)")
    src = pipe.mavlink_gyro()
    gps_queue = _SampleQueue()
    pipe.gps = gps_queue
    tgps = _TlogGps()
    try:
        reader = mavutil.mavlogfile(str(p), robust_parsing=True)
    except OSError as exc:
        raise FieldImportError(p, f"cannot read the file ({exc.strerror or exc})") from None
    def feed(T: float, msg: Any) -> None:
        raw = bytes(msg.get_msgbuf())
        if raw:
            src.push(T, raw)
        if msg.get_type() == "GPS_RAW_INT":
            for s in tgps.samples(msg, T):
                gps_queue.push(T, s)

    timeline = grid.timeline(feed)
    records = bad = 0
    try:
        while True:
            try:
                msg = reader.recv_msg()
            except Exception as exc:  # noqa: BLE001 - whatever pymavlink raises, it is this file's fault
                raise FieldImportError(
                    p, f"corrupt tlog after {records} records ({type(exc).__name__}: {exc})") from None
            if msg is None:
                break
            records += 1
            if msg.get_type() == "BAD_DATA":
                bad += 1
            timeline.add(float(msg._timestamp), msg)
    finally:
        reader.close()
    if records == 0:
        raise FieldImportError(p, "no MAVLink messages in the tlog")
    timeline.finish()
    grid.finish()
    gyro = pipe.gyro
    assert isinstance(gyro, GyroDriver)
    codec = gyro.codec
    assert isinstance(codec, MavlinkGyroCodec)
    return {
        "format": "tlog",
        "projection": tgps.projection.label if tgps.projection is not None else None,
        "input": {"records": records, "bad_records": bad},
        "time": timeline.as_dict(),
        "sources": {
            "gps": {
                "reader": "GPS_RAW_INT (hil.record.imports)", "messages": tgps.messages, "fixes": pipe.counts["fixes"],
                "velocities": pipe.counts["velocities"], "rejected": dict(sorted(tgps.rejected.items())),
            },
            "gyro": {
                "driver": "drivers.gyro.GyroDriver + MavlinkGyroCodec", "samples": pipe.counts["gyro_samples"],
                "bytes_in": gyro.bytes_in, "rejected": dict(sorted(gyro.health.rejected.items())),
                "other_messages": codec.other_messages, "other_imu_messages": codec.other_imu_messages,
                "lost_messages": codec.lost_messages, "stream": list(codec.stream) if codec.stream else None,
            },
        },
    }


# ---------------------------------------------------------------------------------------------
# Entry point
# ---------------------------------------------------------------------------------------------


def replay_import(
    path: str | os.PathLike[str],
    *,
    config: Config | None = None,
    out_log: Recorder | None = None,
    kind: str | None = None,
    nmea_pacing: NmeaPacing = "auto",
    nmea_rate_hz: float | None = None,
    speed: float | None = None,
) -> dict[str, Any]:
    """Replay a recording from the field through the drivers and observers; the summary (module docstring).

    ``config`` defaults to ``configs/default.toml``; ``kind`` (``nmea``, ``can``, ``dataflash``,
    ``tlog``) to :func:`detect_kind`; ``speed`` paces the ticks at that many times real time (as
    ``hil replay --speed``).  Raises FieldImportError (one line, naming the file)."""
    p = Path(path)
    if kind is None:
        kind = detect_kind(p)
    elif kind not in KINDS:
        raise FieldImportError(p, f"unknown import kind {kind!r} (one of {', '.join(KINDS)})")
    else:
        head = _head(p)  # missing / unreadable / empty: the same one line whatever the kind
        if not head:
            raise FieldImportError(p, "empty file")
    if nmea_pacing not in ("auto", "prefix", "receiver", "rate"):
        raise FieldImportError(p, f"unknown nmea pacing {nmea_pacing!r} (auto, prefix, receiver, rate)")
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise FieldImportError(p, f"replay speed must be positive, got {speed!r}")
    cfg = config if config is not None else load_config()
    pipe = _Pipeline(cfg, out_log)
    grid = _Grid(pipe, speed)
    if out_log is not None:
        out_log.put("/run", 0.0, {
            "command": f"hil replay {p}", "seed": None, "sea_state": None,
            "start_utc": wall_clock_utc(),
            "import_of": str(p), "kind": kind,
        })
        out_log.put("/config", 0.0, dataclasses.asdict(cfg))
    wall0 = time.perf_counter()
    try:
        if kind == "nmea":
            detail = _import_nmea(p, pipe, grid, nmea_pacing, nmea_rate_hz)
        elif kind == "can":
            detail = _import_can(p, pipe, grid)
        elif kind == "dataflash":
            detail = _import_dataflash(p, pipe, grid)
        else:
            detail = _import_tlog(p, pipe, grid)
    except _RunTooLong as exc:
        raise FieldImportError(p, f"{exc} (the records' times or the --nmea-rate give too long a run)") from None
    finally:
        pipe.close()
    wall = time.perf_counter() - wall0
    duration = pipe.t_last - (pipe.t_first or 0.0)
    h = pipe.heading
    return {
        "file": str(p),
        "kind": kind,
        **detail,
        "ticks": pipe.ticks,
        "rate_hz": cfg.loop.rate_hz,
        "duration_s": round(duration, 6),
        "fixes": pipe.counts["fixes"],
        "first_fix": _fix_dict(pipe.first_fix),
        "last_fix": _fix_dict(pipe.last_fix),
        "heading": {
            "measured": h.integrating, "initial_source": pipe.initial_source, "aiding": h.aiding_source,
            "bias_rad_s": _r(h.bias, 6), "gyro_gaps": h.gaps, "rejected_innovations": h.rejected_innovations,
        },
        "estimates": pipe.observer_summary(),
        "health": pipe.health(pipe.t_last),
        "wall_time_s": round(wall, 3),
        "replay_speed_x": round(duration / wall, 2) if wall > 0 and duration > 0 else None,
    }


def format_summary(s: dict[str, Any]) -> str:
    """A few lines for the terminal: what was read, what the drivers made of it, where the observer ended."""
    fmt = s.get("format")
    lines = [f"imported {s['file']} ({s['kind']}{', ' + fmt if fmt and fmt != s['kind'] else ''}"
             f"{', paced by ' + s['pacing'] if s.get('pacing') else ''}): {s['ticks']} ticks, "
             f"{s['duration_s']} s in {s['wall_time_s']} s; {s['fixes']} fixes"]
    for name, src in s["sources"].items():
        got = ", ".join(f"{k} {src[k]}" for k in ("fixes", "velocities", "headings", "samples", "encoder_samples",
                                                   "frames_read", "other_frames") if src.get(k))
        rejected = ", ".join(f"{k} {v}" for k, v in src.get("rejected", {}).items()) or "none"
        lines.append(f"  {name}: {got or 'nothing'}; rejected: {rejected}")
    inp = s.get("input", {})
    if inp.get("garbled_lines"):
        lines.append(f"  input: {inp['garbled_lines']} garbled lines skipped (the first at {inp['first_garbled']})")
    if inp.get("stopped"):
        lines.append(f"  input: {inp['stopped']}")
    if inp.get("corrupt"):
        said = ", ".join(f"{k} {v}" for k, v in inp["corrupt"].items())
        lines.append(f"  input: corrupt stretches skipped by the reader: {said}")
    for name, e in s["estimates"].items():
        if not e.get("started"):
            lines.append(f"  {name}: not started (no fix)")
            continue
        f, inn, dop = e["final"], e["position_innovation"], e["speed_vs_receiver"]
        lines.append(f"  {name}: final x={f['x']} y={f['y']} psi={f['psi_rad']} rad speed={f['speed_mps']} m/s; "
                     f"innovation rms {inn['rms_m']} m max {inn['max_m']} m; "
                     f"speed vs receiver rms {dop['rms_mps']} m/s")
    if s.get("log_path"):
        lines.append(f"  field log: {s['log_path']}")
    return "\n".join(lines)


def _fix_dict(fix: GpsFix | None) -> dict[str, Any] | None:
    if fix is None:
        return None
    utc = fix.receiver_time.isoformat() if fix.receiver_time is not None else None
    return {"lat": fix.latitude_deg, "lon": fix.longitude_deg, "utc": utc}


def is_import(path: str | os.PathLike[str]) -> bool:
    """True when ``path`` is not an MCAP field log (``hil replay`` hands it to :func:`replay_import`)."""
    try:
        with Path(path).open("rb") as f:
            return not looks_like_mcap(f.read(5))
    except OSError:
        return False


__all__ = ["FieldImportError", "KINDS", "MAX_GAP_S", "detect_kind", "format_summary", "is_import", "replay_import"]
