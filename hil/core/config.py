"""The core's part of the config file: the loop, the boat's devices and ports, observers, supervisor.

One frozen dataclass tree, each part owned by the module it configures.  It holds what the boat
itself needs, and nothing of the simulator's: the simulator's sections (``[sim]``,
``[disturbances]``, ``[scenario]``) extend it in ``hil.sim.config``.  What a real device has (its
output rate, the encoders' scale, a serial line's baud rate) lives here, under ``[drivers]`` and
``[ports]``; the simulated devices are built from the same values.

``load_config(path, schema)`` reads a TOML file (following its ``base`` chain) with
``hil.core.configuration``'s strict rules into ``schema`` (``Config`` or an extension of it).
Every field, its TOML key, type, default, unit and range, is listed in docs/config.md, generated
from this schema by ``python -m hil.sim.config_reference``; configs/boat.toml (the boat) and
configs/default.toml (the simulation) set and comment only some of them.
``upgrade_config`` rewrites the keys of older layouts (a field log's recorded config) onto this one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from typing import Any, TypeVar

from hil.core.configuration import ConfigError, build, read_toml
from observers.common import MeasurementPolicy
from observers.heading_reference import HeadingAidingParams
from observers.smo import SmoChannelParams
from observers.sto import StoBoatConfig
from supervisor.supervisor import SupervisorParams

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO_ROOT / "configs" / "default.toml"  # the simulated boat (hil.sim.config)
BOAT_CONFIG = REPO_ROOT / "configs" / "boat.toml"  # the boat: no simulator sections
DEFAULT_MISSION = REPO_ROOT / "configs" / "missions" / "default.plan"


@dataclass(frozen=True, slots=True)
class LoopParams:
    rate_hz: float = field(default=100.0, metadata={"range": (1.0, 2000.0)})
    # Retired: read by no code (a late tick is [supervisor.failsafe] loop_late_s); kept so that the
    # configs and the field logs that state it still load and replay.
    overrun_warn_s: float = field(default=0.005, metadata={"range": (0.0, 1.0)})
    # On the wall clock (hil.core.realtime): SCHED_FIFO priority (0: none), the CPU the loop is pinned
    # to (-1: none; the default, None, the last one), memory locked.  Refused ones: one line, and without.
    priority: int = field(default=50, metadata={"range": (0, 99)})
    cpu: int | None = None  # the CPU the loop is pinned to (-1: none; unset: the last one)
    lock_memory: bool = True  # mlockall the process's memory, so no page fault lands in a tick


def _smo_xy_tuned() -> SmoChannelParams:
    """X, Y: K_1 = 1.4 m/s, K_4 = 2.0 m/s^2; inside the boundary layer w_n = 2 rad/s, zeta = 0.7."""
    return SmoChannelParams(eta=0.01, rate_error_upper_bound=1.39, rate_error_desired=0.7, model_error_bound=1.0, phi=0.5)


def _smo_psi_tuned() -> SmoChannelParams:
    """psi from the integrated gyro at 100 Hz: w_n = 10 rad/s inside the boundary layer."""
    return SmoChannelParams(eta=0.01, rate_error_upper_bound=0.5, rate_error_desired=0.05, model_error_bound=0.5, phi=0.05)


@dataclass(frozen=True, slots=True)
class SmoConfig:
    """The SMO preset; the defaults are the tuned preset (Table 4-3 is configs/observers/smo_table_4_3.toml)."""

    xy: SmoChannelParams = field(default_factory=_smo_xy_tuned)
    psi: SmoChannelParams = field(default_factory=_smo_psi_tuned)
    measurement_policy: MeasurementPolicy = "new"
    nominal_model: Literal["zero", "coordinated_turn"] = "coordinated_turn"
    # explicit-Euler substeps per observer step (the hold and predict policies; new ignores it)
    substeps: int = field(default=1, metadata={"range": (1, 1000)})
    # new policy: the longest time since the previous fix that a fix's switching terms integrate over
    max_update_gap_s: float = field(default=0.5, metadata={"range": (0.01, 10.0)})


def table_4_3_channel() -> SmoChannelParams:
    """Table 4-3 of the dissertation (SMO): eta 0.01, |x~|_ub 0.1, |x~|_desired 0.001, F 0.3, phi 0.001."""
    return SmoChannelParams(eta=0.01, rate_error_upper_bound=0.1, rate_error_desired=0.001, model_error_bound=0.3, phi=0.001)


@dataclass(frozen=True, slots=True)
class ObserversConfig:
    # Both observers always run on the same measurements; this one feeds the controllers.
    feed_controllers: Literal["smo", "sto"] = "smo"
    # Also run the SMO with Table 4-3's values on the same measurements (reported as smo_table_4_3,
    # never feeding the controllers), with the configured measurement policy and fhat = 0.
    table_4_3_alongside: bool = False
    smo: SmoConfig = field(default_factory=SmoConfig)
    sto: StoBoatConfig = field(default_factory=StoBoatConfig)
    heading: HeadingAidingParams = field(default_factory=HeadingAidingParams)


ENCODER_DEG_PER_PULSE = 0.008675  # Table 4-1: the throttle-arm and steering-wheel encoders


@dataclass(frozen=True, slots=True)
class GpsDriverConfig:
    """The GPS receiver: what it sends (set on the receiver) and what the driver accepts."""

    rate_hz: float = field(default=10.0, metadata={"range": (0.1, 50.0)})  # epochs a second
    min_fix_quality: int = field(default=1, metadata={"range": (1, 9)})
    max_hdop: float = field(default=5.0, metadata={"range": (0.1, 99.0)})
    # A GGA/GNS with fewer satellites in use is not a fix (00: "no_fix", as gpsd); 0 trusts the
    # quality field alone, for a receiver that always sends 00 (Furuno GL-GA's GGA beside its GNS).
    min_satellites: int = field(default=1, metadata={"range": (0, 64)})


@dataclass(frozen=True, slots=True)
class GyroDriverConfig:
    rate_hz: float = field(default=100.0, metadata={"range": (1.0, 1000.0)})  # samples a second
    bias_window_s: float = field(default=5.0, metadata={"range": (0.1, 600.0)})


@dataclass(frozen=True, slots=True)
class EncodersConfig:
    """The encoder node on the actuator bus: ENCODER_COUNTS frames, the encoders' scale and zero."""

    rate_hz: float = field(default=100.0, metadata={"range": (1.0, 1000.0)})  # frames a second
    # the throttle-arm encoder's scale (Table 4-1)
    throttle_deg_per_pulse: float = field(default=ENCODER_DEG_PER_PULSE, metadata={"range": (1e-6, 1.0)})
    # the steering-wheel encoder's scale (Table 4-1)
    steering_deg_per_pulse: float = field(default=ENCODER_DEG_PER_PULSE, metadata={"range": (1e-6, 1.0)})
    # The zero (counts at throttle neutral / wheel centred) of a node whose counters are calibrated
    # once; unset: kept from the core that ran before while the node's counters continue, else
    # taken from the first frame (docs/drivers.md, "The encoders' zero").  Both or neither.
    throttle_zero_count: int | None = field(default=None, metadata={
        "range": (0, (1 << 24) - 1),
        "doc": "the throttle counter at neutral, calibrated (unset: kept or first frame)"})
    steering_zero_count: int | None = field(default=None, metadata={
        "range": (0, (1 << 24) - 1),
        "doc": "the steering counter with the wheel centred, calibrated (unset: kept or first frame)"})
    # Each axis's travel, end stop to end stop: a first frame further than this from the zero or the
    # last counts a core recorded is a node whose counters began again (the zero is not kept).
    throttle_travel_deg: float = field(default=120.0, metadata={
        "range": (1.0, 3600.0), "doc": "the throttle arm's travel, end stop to end stop (the kept zero's check)"})
    steering_travel_deg: float = field(default=280.0, metadata={
        "range": (1.0, 3600.0), "doc": "the steering wheel's travel, end stop to end stop (the kept zero's check)"})

    def validate(self) -> str | None:
        if (self.throttle_zero_count is None) != (self.steering_zero_count is None):
            return "throttle_zero_count and steering_zero_count are set together (a calibrated zero) or not at all"
        return None

    @property
    def calibrated_zero(self) -> tuple[int, int] | None:
        """The config's zero counts (throttle, steering), or None."""
        if self.throttle_zero_count is None or self.steering_zero_count is None:
            return None
        return self.throttle_zero_count, self.steering_zero_count


@dataclass(frozen=True, slots=True)
class ServoDriverConfig:
    slew_v_per_s: float | None = None  # a limit on the command's rate of change (None: none)


@dataclass(frozen=True, slots=True)
class DriversConfig:
    gps: GpsDriverConfig = field(default_factory=GpsDriverConfig)
    gyro: GyroDriverConfig = field(default_factory=GyroDriverConfig)
    encoders: EncodersConfig = field(default_factory=EncodersConfig)
    servo: ServoDriverConfig = field(default_factory=ServoDriverConfig)
    dbc: str = "boat.dbc"  # relative to configs/


@dataclass(frozen=True, slots=True)
class SerialPortConfig:
    """A serial line (pyserial).  ``device`` may be any pyserial URL (``/dev/serial/by-id/...``,
    ``/dev/ttyUSB0``, ``loop://``); a by-id path survives re-plugging, so reconnects find the device."""

    device: str = ""  # the serial device or pyserial URL
    baudrate: int = field(default=19200, metadata={"range": (300, 4_000_000)})  # bits a second
    bytesize: int = field(default=8, metadata={"range": (5, 8)})  # data bits a character
    parity: Literal["N", "E", "O", "M", "S"] = "N"  # none, even, odd, mark, space
    stopbits: Literal[1, 2] = 1  # stop bits a character


def _gps_serial() -> SerialPortConfig:
    """Hemisphere V101: NMEA 0183 at 38400 baud (10 Hz of GGA/RMC/VTG/HDT needs more than 19200)."""
    return SerialPortConfig(device="/dev/serial/by-id/usb-Hemisphere_V101-if00-port0", baudrate=38400)


def _gyro_serial() -> SerialPortConfig:
    return SerialPortConfig(device="/dev/serial/by-id/usb-ArduPilot_IMU-if00", baudrate=115200)


@dataclass(frozen=True, slots=True)
class GpsPortConfig:
    serial: SerialPortConfig = field(default_factory=_gps_serial)


@dataclass(frozen=True, slots=True)
class GyroPortConfig:
    """The yaw-rate gyro: MAVLink from an autopilot board used as the IMU, or the plain line protocol
    of ``drivers.gyro`` (a bare rate gyro behind a microcontroller); over a serial line or UDP."""

    protocol: Literal["mavlink", "line"] = "mavlink"
    transport: Literal["serial", "udp"] = "serial"
    serial: SerialPortConfig = field(default_factory=_gyro_serial)
    udp_bind: str = "127.0.0.1:14551"  # loopback only: the IMU link is not reachable from the network
    raw_imu_scale_rad_s: float | None = None  # RAW_IMU counts -> rad/s (board specific); None: RAW_IMU unused


@dataclass(frozen=True, slots=True)
class CanPortConfig:
    """The actuator CAN bus (encoder node and DAC node, frames per ``drivers.dbc``)."""

    interface: Literal["socketcan", "slcan", "virtual"] = "socketcan"
    channel: str = "can0"  # socketcan: the netdev; slcan: the serial device of the adapter
    bitrate: int = field(default=500_000, metadata={"range": (10_000, 1_000_000)})  # bit/s (virtual: unused)


@dataclass(frozen=True, slots=True)
class GcsPortConfig:
    """Ground stations over MAVLink 2 (``hil.core.gcs``): QGroundControl, Mission Planner, MAVProxy.

    ``links``: endpoints (``udpout:HOST:PORT``, ``udpin:HOST:PORT``, ``serial:DEVICE:BAUD``); they
    open in runs on the wall clock (``hil run``, ``hil sim`` with the cockpit, ``--realtime``,
    ``--gcs``).  ``signing_key_file``: a passphrase file (``hil gcs-key FILE``); MAVLink 2 signing
    is then on for every link.  A link reachable from the network (not a loopback UDP address: a
    serial radio, ``udpin:0.0.0.0:...``) needs it: a config that would take unsigned commands
    from the network is refused."""

    links: tuple[str, ...] = ()
    system_id: int = field(default=1, metadata={"range": (1, 255)})  # the core's MAVLink system id
    component_id: int = field(default=1, metadata={"range": (1, 255)})  # the core's MAVLink component id
    signing_key_file: str = ""

    def validate(self) -> str | None:
        from hil.core.gcs.links import EndpointError, parse_endpoint

        for k, text in enumerate(self.links):
            try:
                ep = parse_endpoint(text)
            except EndpointError as exc:
                return f"links[{k}]: {exc}"
            if not ep.loopback and not self.signing_key_file:
                return (f"links[{k}]: {text} is reachable from the network: it needs MAVLink 2 signing "
                        "(set ports.gcs.signing_key_file; 'hil gcs-key FILE' makes one)")
        return None


@dataclass(frozen=True, slots=True)
class PortsConfig:
    """Where the boat's devices are (``hil run``); ``hil sim --wire`` replaces only the names."""

    gps: GpsPortConfig = field(default_factory=GpsPortConfig)
    gyro: GyroPortConfig = field(default_factory=GyroPortConfig)
    can: CanPortConfig = field(default_factory=CanPortConfig)
    gcs: GcsPortConfig = field(default_factory=GcsPortConfig)


@dataclass(frozen=True, slots=True)
class Config:
    loop: LoopParams = field(default_factory=LoopParams)
    drivers: DriversConfig = field(default_factory=DriversConfig)
    ports: PortsConfig = field(default_factory=PortsConfig)
    observers: ObserversConfig = field(default_factory=ObserversConfig)
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)


C = TypeVar("C", bound=Config)

# Keys of earlier layouts -> where they live now (a field log records its config as it was).
MOVED_KEYS: dict[str, str] = {
    "drivers.gps_min_fix_quality": "drivers.gps.min_fix_quality",
    "drivers.gps_max_hdop": "drivers.gps.max_hdop",
    "drivers.gyro_bias_window_s": "drivers.gyro.bias_window_s",
    "drivers.servo_slew_v_per_s": "drivers.servo.slew_v_per_s",
    "sim.throttle_axis.deg_per_pulse": "drivers.encoders.throttle_deg_per_pulse",
    "sim.steering_axis.deg_per_pulse": "drivers.encoders.steering_deg_per_pulse",
    "sim.gps.rate_hz": "drivers.gps.rate_hz",
    "sim.gyro.rate_hz": "drivers.gyro.rate_hz",
    "sim.encoder_node.rate_hz": "drivers.encoders.rate_hz",
    "sim.gps.baud": "ports.gps.serial.baudrate",
}


def upgrade_config(data: dict[str, Any]) -> dict[str, Any]:
    """A config mapping of an earlier layout with every key of ``MOVED_KEYS`` at its new place."""
    out = _copy_tables(data)
    for old, new in MOVED_KEYS.items():
        *old_tables, old_key = old.split(".")
        table = out
        for name in old_tables:
            table = table.get(name) if isinstance(table, dict) else None  # type: ignore[assignment]
            if table is None:
                break
        if not isinstance(table, dict) or old_key not in table:
            continue
        value = table.pop(old_key)
        *new_tables, new_key = new.split(".")
        target = out
        for name in new_tables:
            target = target.setdefault(name, {})
        target[new_key] = value
    # A config recorded before the path planner (issue 15) has no supervisor.guidance.turns: its run
    # steered on the polyline, so its replay does too.  One recorded before the drift compensation
    # has no drift_gain: its run steered without it.
    sup = out.get("supervisor")
    guidance = sup.get("guidance") if isinstance(sup, dict) else None
    if isinstance(guidance, dict):
        guidance.setdefault("turns", "polyline")
        guidance.setdefault("drift_gain", 0.0)
    return out


def _copy_tables(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _copy_tables(v) if isinstance(v, dict) else v for k, v in data.items()}


SIMULATOR_SECTIONS = ("sim", "scenario", "disturbances")  # hil.sim.config's, not the boat's


def _moved_key_hint(exc: ConfigError, schema: type) -> ConfigError:
    """An unknown key that an earlier layout had: the error says where it lives now; a simulator
    section in the boat's config says which config it belongs in."""
    new = MOVED_KEYS.get(exc.where)
    if new is not None:
        return ConfigError(exc.source, exc.where, f"this key is now {new}")
    if schema is Config and exc.where in SIMULATOR_SECTIONS:
        return ConfigError(exc.source, exc.where, "a simulator section: the boat's config (hil run; configs/boat.toml) "
                           "has none, the simulation's (hil sim; configs/default.toml) adds it")
    return exc


def load_config(path: Path | str | None = None, schema: type[C] = Config) -> C:  # type: ignore[assignment]
    """Load and validate a config file into ``schema``; raises ConfigError with a one-line message.
    Without a path: the boat's config for the core's schema, the simulation's for a larger one."""
    p = Path(path) if path is not None else BOAT_CONFIG if schema is Config else DEFAULT_CONFIG
    origins: dict[str, str] = {}
    data = read_toml(p, origins=origins)
    try:
        return build(schema, data, str(p), origins=origins)
    except ConfigError as exc:
        raise _moved_key_hint(exc, schema) from None


__all__ = ["Config", "ConfigError", "load_config", "upgrade_config", "BOAT_CONFIG", "DEFAULT_CONFIG", "DEFAULT_MISSION"]
