"""``hil sim --wire``: the simulated boat's devices on real transports, in real time.

The simulated boat (``hil.sim.world``) runs on the wall clock and its devices
speak on the wires the boat's laptop has:

* the GPS writes NMEA 0183 into a pseudo-terminal, paced at its baud rate
  (``hil.sim.wire_links.FdByteWriter`` on a ``PtyDevice``);
* the gyro writes MAVLink (or the line protocol) into a pseudo-terminal, or
  sends MAVLink datagrams to a UDP port on loopback (``ports.gyro.transport``);
* the encoder node and the DAC node sit behind a simulated SLCAN USB-CAN adapter
  on a pseudo-terminal (``hil.sim.slcan_adapter``), which python-can's ``slcan``
  interface opens exactly as it opens a CANable on the boat.

Each device's pseudo-terminal is reached through a stable symlink in the run's
link directory (``gps``, ``gyro``, ``can``), as ``/dev/serial/by-id`` names are on
the boat, so a reader keeps its path across a re-plug.  The names are printed
at start, so another program (``cat``, ``gpspipe`` via ``gpsd``, a second
instance) can read them.

The core is built by ``hil.core.ports.build_core`` on ``open_boat_ports``, from the same config as the
boat, with only the device names replaced (and the CAN interface set to
``slcan``, the only adapter a pseudo-terminal can stand in for); with
``devices_only`` the core is not started and the devices serve whoever opens
them.
"""

from __future__ import annotations

import dataclasses
import itertools
import tempfile
from collections.abc import Callable
from pathlib import Path

import can

from common.geo import UtmProjection
from drivers.can_link import open_can_bus
from hil.core.config import PortsConfig
from hil.core.loop import WallClock
from hil.core.ports import build_core, open_boat_ports
from hil.core.recording import Recorder
from hil.core.runtime import build_geofence
from hil.sim.config import SimConfig
from hil.sim.devices import ByteSink
from hil.sim.harness import SimHarness, build_world
from hil.sim.slcan_adapter import SimSlcanAdapter
from hil.sim.wire_links import FdByteWriter, PtyDevice
from hil.sim.world import SimWorld
from supervisor.mission import LocalPath, Mission

_channels = itertools.count()


@dataclasses.dataclass
class WireDevices:
    """The simulated devices' ends of the wires."""

    link_dir: Path
    gps_pty: PtyDevice
    gps_writer: FdByteWriter
    gyro_pty: PtyDevice | None
    gyro_writer: ByteSink  # FdByteWriter or drivers.udp_link.UdpSender; both also have flush(now)
    slcan: SimSlcanAdapter

    def names(self, cfg: SimConfig) -> dict[str, str]:
        gyro = self.gyro_pty.path if self.gyro_pty is not None else f"udp {cfg.ports.gyro.udp_bind}"
        return {"gps": self.gps_pty.path, "gyro": gyro, "can": self.slcan.path}

    def pump(self, now: float) -> None:
        self.gps_writer.flush(now)
        self.gyro_writer.flush(now)  # type: ignore[attr-defined]
        self.slcan.poll()

    def close(self) -> None:
        self.slcan.close()
        self.gps_pty.close()
        if self.gyro_pty is not None:
            self.gyro_pty.close()
        close = getattr(self.gyro_writer, "close", None)
        if close is not None:
            close()


def wire_ports(cfg: SimConfig, devices: WireDevices) -> SimConfig:
    """The boat's config with the device names replaced by the simulated devices' (and CAN on slcan)."""
    p = cfg.ports
    ports = PortsConfig(
        gps=dataclasses.replace(p.gps, serial=dataclasses.replace(p.gps.serial, device=devices.gps_pty.path)),
        gyro=dataclasses.replace(
            p.gyro,
            serial=dataclasses.replace(p.gyro.serial, device=devices.gyro_pty.path if devices.gyro_pty else ""),
        ),
        can=dataclasses.replace(p.can, interface="slcan", channel=devices.slcan.path),
    )
    return dataclasses.replace(cfg, ports=ports)


def build_wire_devices(
    cfg: SimConfig, mission: Mission, sea_state: int, seed: int, *, link_dir: Path | None = None
) -> tuple[SimWorld, WireDevices, LocalPath, UtmProjection, can.BusABC, list[Callable[[], None]]]:
    """The simulated boat with its devices on pseudo-terminals (and UDP); their ends, and what closes them."""
    own_dir = link_dir is None
    link_dir = Path(tempfile.mkdtemp(prefix="hil-wire-")) if link_dir is None else link_dir
    link_dir.mkdir(parents=True, exist_ok=True)
    gps_pty = PtyDevice(link_dir / "gps")
    gps_master, _ = gps_pty.open()
    gps_writer = FdByteWriter(gps_master)
    gyro_pty: PtyDevice | None = None
    gyro_writer: ByteSink
    if cfg.ports.gyro.transport == "udp":
        from drivers.udp_link import UdpSender

        gyro_writer = UdpSender(cfg.ports.gyro.udp_bind)
    else:
        gyro_pty = PtyDevice(link_dir / "gyro")
        gyro_master, _ = gyro_pty.open()
        gyro_writer = FdByteWriter(gyro_master)
    channel = f"hil-wire-{next(_channels)}"
    sim_bus = open_can_bus("memory", channel)  # the encoder node and the DAC node
    adapter_bus = open_can_bus("memory", channel)  # the adapter's own controller on the same bus
    slcan = SimSlcanAdapter(adapter_bus, link_path=link_dir / "can", default_bitrate=cfg.ports.can.bitrate)
    devices = WireDevices(link_dir, gps_pty, gps_writer, gyro_pty, gyro_writer, slcan)
    world, path, projection = build_world(cfg, mission, sea_state, seed, gps_writer, gyro_writer, sim_bus)
    closers: list[Callable[[], None]] = [devices.close, sim_bus.shutdown, adapter_bus.shutdown]
    if own_dir:
        closers.append(lambda: _remove_dir(link_dir))
    return world, devices, path, projection, sim_bus, closers


def build_wire_harness(
    cfg: SimConfig, mission: Mission, sea_state: int, seed: int, *, link_dir: Path | None = None,
    log: Recorder | None = None,
) -> tuple[SimHarness, WireDevices, SimConfig]:
    """The simulated boat on the wire and the core reading it through the boat's own transports.

    Returns the harness, the devices (``names``), and the config the core runs with."""
    world, devices, path, projection, _, closers = build_wire_devices(cfg, mission, sea_state, seed, link_dir=link_dir)
    wire_cfg = wire_ports(cfg, devices)
    try:
        gps_source, gyro_source, bus = open_boat_ports(wire_cfg)
        core = build_core(wire_cfg, path, projection, gps_source, gyro_source, bus, log=log,  # type: ignore[arg-type]
                      geofence=build_geofence(wire_cfg, mission, projection))
    except BaseException:
        for close in closers:
            close()
        raise
    # On close the core's last frame (0 V, disabled) is on its way through the adapter: let it reach
    # the DAC node before the cable is pulled, as it would on the boat's adapter.
    # The host's bus is shut down (python-can sends the adapter "C") only after that.
    closers[:0] = [lambda: _close_sources(gps_source, gyro_source), lambda: _deliver_last_frames(devices, world),
                   bus.shutdown]
    harness = SimHarness(core, world, (), projection, closers, devices.pump, needs_wall_clock=True)
    return harness, devices, wire_cfg


def _deliver_last_frames(devices: WireDevices, world: SimWorld, span_s: float = 0.02) -> None:
    """Pump the SLCAN adapter for ``span_s`` of real time so the frames the host wrote reach the bus."""
    import time

    end = time.monotonic() + span_s
    while time.monotonic() < end:
        devices.slcan.poll()
        time.sleep(0.002)
    world.dac.poll(world.t)


def _close_sources(*sources: object) -> None:
    for source in sources:
        close = getattr(source, "close", None)
        if close is not None:
            close()


def _remove_dir(path: Path) -> None:
    for child in path.iterdir():
        child.unlink(missing_ok=True)
    path.rmdir()


def run_devices_only(
    cfg: SimConfig, mission: Mission, sea_state: int, seed: int, duration_s: float, *, link_dir: Path | None = None,
    on_ready: Callable[[dict[str, str]], None] | None = None,
) -> dict[str, object]:
    """Serve the simulated devices in real time for ``duration_s`` with no core of ours: another program
    (gpsd, ``hil`` on another terminal with these port names) reads the sensors and commands the DAC."""
    world, devices, _, _, _, closers = build_wire_devices(cfg, mission, sea_state, seed, link_dir=link_dir)
    clock = WallClock()
    period = 1.0 / cfg.loop.rate_hz
    try:
        if on_ready is not None:
            on_ready(devices.names(cfg))
        clock.start()
        k = 0
        while k * period < duration_s:
            t = k * period
            clock.wait_until(t)
            world.advance_to(t)
            devices.pump(t)
            k += 1
    finally:
        for close in closers:
            close()
    return {
        "sim_time_s": round(k * period, 3),
        "gps_fixes_sent": world.gps.fixes_sent,
        "gps_bytes_written": devices.gps_writer.bytes_written,
        "gps_bytes_dropped": devices.gps_writer.bytes_dropped,
        "slcan_frames_to_host": devices.slcan.frames_to_host,
        "slcan_frames_from_host": devices.slcan.frames_from_host,
    }
