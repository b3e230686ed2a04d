"""The config file's schema: one frozen dataclass tree, each part owned by the module it configures.

``load_config(path)`` reads a TOML file (following its ``base`` chain) with
``hil.configuration``'s strict rules.  The shipped ``configs/default.toml``
documents every field, its unit and its source.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from hil.configuration import ConfigError, build, read_toml
from hil.sim.disturbances import SeaStateParams
from hil.sim.world import SimParams
from observers.common import MeasurementPolicy
from observers.heading_reference import HeadingAidingParams
from observers.smo import SmoChannelParams
from observers.sto import StoBoatConfig
from supervisor.supervisor import SupervisorParams

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO_ROOT / "configs" / "default.toml"
DEFAULT_MISSION = REPO_ROOT / "configs" / "missions" / "default.plan"


@dataclass(frozen=True, slots=True)
class LoopParams:
    rate_hz: float = field(default=100.0, metadata={"range": (1.0, 2000.0)})
    overrun_warn_s: float = field(default=0.005, metadata={"range": (0.0, 1.0)})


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
    substeps: int = field(default=1, metadata={"range": (1, 1000)})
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


@dataclass(frozen=True, slots=True)
class DriversConfig:
    gps_min_fix_quality: int = field(default=1, metadata={"range": (0, 9)})
    gps_max_hdop: float = field(default=5.0, metadata={"range": (0.1, 99.0)})
    gyro_bias_window_s: float = field(default=5.0, metadata={"range": (0.1, 600.0)})
    servo_slew_v_per_s: float | None = None
    dbc: str = "boat.dbc"  # relative to configs/


@dataclass(frozen=True, slots=True)
class SerialPortConfig:
    """A serial line (pyserial).  ``device`` may be any pyserial URL (``/dev/serial/by-id/...``,
    ``/dev/ttyUSB0``, ``loop://``); a by-id path survives re-plugging, so reconnects find the device."""

    device: str = ""
    baudrate: int = field(default=19200, metadata={"range": (300, 4_000_000)})
    bytesize: int = field(default=8, metadata={"range": (5, 8)})
    parity: Literal["N", "E", "O", "M", "S"] = "N"
    stopbits: Literal[1, 2] = 1


def _gps_serial() -> SerialPortConfig:
    """Hemisphere V101: NMEA 0183 at 19200 baud by default (set to 10 Hz GGA/RMC/VTG/HDT)."""
    return SerialPortConfig(device="/dev/serial/by-id/usb-Hemisphere_V101-if00-port0", baudrate=19200)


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
    bitrate: int = field(default=500_000, metadata={"range": (10_000, 1_000_000)})


@dataclass(frozen=True, slots=True)
class PortsConfig:
    """Where the boat's devices are (``hil run``); ``hil sim --wire`` replaces only the names."""

    gps: GpsPortConfig = field(default_factory=GpsPortConfig)
    gyro: GyroPortConfig = field(default_factory=GyroPortConfig)
    can: CanPortConfig = field(default_factory=CanPortConfig)


@dataclass(frozen=True, slots=True)
class SeaStates:
    sea_state_0: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_1: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_2: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_3: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_4: SeaStateParams = field(default_factory=SeaStateParams)

    def get(self, n: int) -> SeaStateParams:
        return (self.sea_state_0, self.sea_state_1, self.sea_state_2, self.sea_state_3, self.sea_state_4)[n]


@dataclass(frozen=True, slots=True)
class ScenarioConfig:
    """The headless run's operator script and defaults."""

    sea_state: int = field(default=2, metadata={"range": (0, 4)})
    seed: int = 1
    arm_at_s: float = field(default=1.0, metadata={"range": (0.0, 3600.0)})
    start_after_armed_s: float = field(default=6.0, metadata={"range": (0.0, 3600.0)})
    duration_s: float = field(default=900.0, metadata={"range": (1.0, 86400.0)})
    stop_after_done_s: float = field(default=10.0, metadata={"range": (0.0, 3600.0)})


@dataclass(frozen=True, slots=True)
class Config:
    loop: LoopParams = field(default_factory=LoopParams)
    drivers: DriversConfig = field(default_factory=DriversConfig)
    ports: PortsConfig = field(default_factory=PortsConfig)
    observers: ObserversConfig = field(default_factory=ObserversConfig)
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    sim: SimParams = field(default_factory=SimParams)
    disturbances: SeaStates = field(default_factory=SeaStates)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)


def load_config(path: Path | str | None = None) -> Config:
    """Load and validate a config file; raises ConfigError with a one-line message."""
    p = Path(path) if path is not None else DEFAULT_CONFIG
    origins: dict[str, str] = {}
    data = read_toml(p, origins=origins)
    return build(Config, data, str(p), origins=origins)


__all__ = ["Config", "ConfigError", "load_config", "DEFAULT_CONFIG", "DEFAULT_MISSION"]
