"""The boat's ports, wired once: the drivers on their transports, for the boat, the simulation and imports.

``build_ports`` puts the drivers (``drivers.gps``, ``drivers.gyro``, ``drivers.actuator_bus``) on
whatever transports it is given: the boat's serial lines and CAN adapter (``open_boat_ports``),
the simulator's in-memory links, pseudo-terminals, or a recording being imported.  With a
recorder every transport is tapped (``drivers.log_transports``): the bytes and frames a driver
is handed are recorded at the tick that read them.  ``build_core`` puts the core
(``hil.core.runtime.Core``) on a complete set of ports.

Every value a driver needs comes from the config's ``[drivers]`` and ``[ports]`` sections (the
devices' rates, the encoders' scale, the DBC file, the lines' settings) and the failsafe
thresholds the ports' health reports against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import can

from common.geo import UtmProjection
from drivers.actuator_bus import EncoderDriver, ServoDriver
from drivers.can_codec import ActuatorBusCodec, EncoderAngleTracker
from drivers.can_link import ReconnectingCanBus
from drivers.encoder_zero import LOG_TOPIC as KEPT_ZERO_TOPIC, EncoderZero, RecordedZero, ZeroFile
from drivers.gps import GpsDriver
from drivers.gyro import GyroCodec, GyroDriver, LineGyroCodec, MavlinkGyroCodec
from drivers.log_transports import TapByteSource, TapCanBus
from drivers.serial_link import SerialByteLink
from drivers.transports import ByteSource
from hil.core.config import REPO_ROOT, Config, SerialPortConfig
from hil.core.recording import Recorder
from hil.core.runtime import Core
from supervisor.failsafe import Geofence
from supervisor.mission import LocalPath


@dataclass
class TickTime:
    """The loop time of the tick being run: what a tapped CAN frame is recorded at (a frame carries
    no loop time of its own).  The core, or an import's tick grid, sets ``now`` each tick."""

    now: float = 0.0


@dataclass
class Ports:
    """The drivers of one run; any of them may be absent (an import of a GPS capture has no CAN)."""

    gps: GpsDriver | None = None
    gyro: GyroDriver | None = None
    encoders: EncoderDriver | None = None
    servo: ServoDriver | None = None
    tick: TickTime = field(default_factory=TickTime)

    def close(self) -> None:
        for port in (self.servo, self.encoders, self.gyro, self.gps):
            if port is not None:
                port.close()


def actuator_codec(cfg: Config) -> ActuatorBusCodec:
    """The actuator bus's frames, from the config's DBC file (``configs/<drivers.dbc>``)."""
    return ActuatorBusCodec(REPO_ROOT / "configs" / cfg.drivers.dbc)


def gyro_codec(cfg: Config) -> GyroCodec:
    g = cfg.ports.gyro
    return MavlinkGyroCodec(raw_scale_rad_s=g.raw_imu_scale_rad_s) if g.protocol == "mavlink" else LineGyroCodec()


def build_ports(
    cfg: Config,
    projection: UtmProjection | None = None,
    *,
    gps: ByteSource | None = None,
    gyro: ByteSource | None = None,
    gyro_decoder: GyroCodec | None = None,
    bus: can.BusABC | None = None,
    servo: bool = True,
    log: Recorder | None = None,
    tick: TickTime | None = None,
    zero_file: ZeroFile | None = None,
    recorded_zero: RecordedZero | None = None,
    say: Callable[[str], None] | None = None,
) -> Ports:
    """The drivers on the given transports, opened.  ``gps`` needs ``projection`` (the run's UTM
    zone); ``gyro_decoder`` replaces the configured protocol's codec; ``servo=False`` leaves the
    servo driver out (nothing is commanded: an import); ``tick``: the clock of the tick being run,
    when ports built apart share one.  The encoders' zero (``drivers.encoder_zero``): ``zero_file``
    is read and kept (the boat), ``recorded_zero`` is what it held (a replay), ``say`` the core's log."""
    fs = cfg.supervisor.failsafe
    d = cfg.drivers
    ports = Ports(tick=tick if tick is not None else TickTime())
    tick = ports.tick
    if gps is not None:
        if projection is None:
            raise ValueError("a GPS port needs the run's UTM projection")
        if log is not None:
            gps = TapByteSource(gps, log.writer("/raw/gps"))
        ports.gps = GpsDriver(gps, projection, min_fix_quality=d.gps.min_fix_quality, max_hdop=d.gps.max_hdop,
                              min_satellites=d.gps.min_satellites,
                              stale_after_s=fs.gps_stale_s)
    if gyro is not None:
        if log is not None:
            gyro = TapByteSource(gyro, log.writer("/raw/gyro"))
        ports.gyro = GyroDriver(gyro, gyro_decoder or gyro_codec(cfg), stale_after_s=fs.gyro_stale_s)
    if bus is not None:
        if log is not None:
            bus = TapCanBus(bus, log.writer("/raw/can"), tick)  # type: ignore[assignment]
        codec = actuator_codec(cfg)
        e = d.encoders
        scale = (e.throttle_deg_per_pulse, e.steering_deg_per_pulse)
        zero = EncoderZero.build(scale, (e.throttle_travel_deg, e.steering_travel_deg), e.calibrated_zero,
                                 zero_file=zero_file, recorded=recorded_zero, say=say)
        if zero is not None and zero.recorded is not None and log is not None:
            log.put(KEPT_ZERO_TOPIC, 0.0, zero.recorded.as_dict())  # what a replay chooses from (hil.record.replay)
        tracker = EncoderAngleTracker(scale, e.calibrated_zero, zero.choose if zero is not None else None)
        if servo:
            ports.servo = ServoDriver(bus, codec, slew_limit_v_per_s=d.servo.slew_v_per_s,
                                      stale_after_s=fs.dac_ack_timeout_s)  # stale: as dac_silent
        ports.encoders = EncoderDriver(bus, codec, tracker, stale_after_s=fs.encoder_stale_s,
                                       on_status=ports.servo.take_status if ports.servo is not None else None,
                                       zero=zero)
    for port in (ports.gps, ports.gyro, ports.encoders, ports.servo):
        if port is not None:
            port.open()
    return ports


def kept_zero_file(cfg: Config) -> ZeroFile:
    """The state file in which the boat's cores keep the encoders' zero for the next (its CAN channel's)."""
    return ZeroFile.for_channel(cfg.ports.can.interface, cfg.ports.can.channel)


def open_boat_ports(cfg: Config) -> tuple[ByteSource, ByteSource, ReconnectingCanBus]:
    """The boat's transports from ``cfg.ports``: GPS serial, gyro serial or UDP, the actuator CAN bus.

    None of them blocks or raises once built: a missing device is reported in its health and
    reopened with back-off (``drivers.serial_link``, ``drivers.can_link``)."""
    p = cfg.ports
    gps = _serial(p.gps.serial)
    if p.gyro.transport == "udp":
        from drivers.udp_link import UdpByteLink

        gyro: ByteSource = UdpByteLink(p.gyro.udp_bind)
    else:
        gyro = _serial(p.gyro.serial)
    bus = ReconnectingCanBus(p.can.interface, p.can.channel, p.can.bitrate)
    return gps, gyro, bus


def _serial(c: SerialPortConfig) -> SerialByteLink:
    return SerialByteLink(c.device, c.baudrate, bytesize=c.bytesize, parity=c.parity, stopbits=c.stopbits)


def build_core(
    cfg: Config, path: LocalPath, projection: UtmProjection, gps_source: ByteSource, gyro_source: ByteSource,
    bus: can.BusABC, log: Recorder | None = None, geofence: Geofence | None = None, *,
    zero_file: ZeroFile | None = None, recorded_zero: RecordedZero | None = None,
    say: Callable[[str], None] | None = None,
) -> Core:
    """The core on the drivers on the given transports: the same code on the boat, in the lockstep
    simulation (in-memory links), on the wire (pseudo-terminals, SLCAN, UDP) and in replay; the
    encoders' zero as ``build_ports`` says."""
    ports = build_ports(cfg, projection, gps=gps_source, gyro=gyro_source, bus=bus, log=log,
                        zero_file=zero_file, recorded_zero=recorded_zero, say=say)
    core = Core(cfg, path, ports, geofence)
    core.projection = projection
    core.log = log
    return core
