"""One process a device, and the CAN link's faults that are not an unplugged adapter.

On pseudo-terminals (a pty is a real serial port to pyserial and python-can):

* the serial link and the slcan bus open their device exclusively: a second opener is refused
  (``in use by another process``) and writes nothing to the adapter, and retries with the back-off;
* ``hil run`` on a device another process holds prints one line naming it and exits 2, with
  nothing written to the actuator bus (headless; with the cockpit, the same line before any UI);
* ``hil run`` ends with the servo's 0 V frame and then python-can's close of the channel, and
  python-can never says the bus "was not properly shut down";
* a non-ASCII line on the slcan line is a garbled line, counted, with the bus kept up;
* a bus silent for ``SILENT_REOPEN_S`` after carrying frames is reopened (its channel opened again).
"""

from __future__ import annotations

import argparse
import gc
import logging
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest

from common.geo import UtmProjection
from drivers.can_codec import ActuatorBusCodec
from drivers.can_link import SILENT_REOPEN_S, ReconnectingCanBus
from drivers.gps import GpsDriver
from drivers.serial_link import SerialByteLink
from hil.core.process import core_spec
from hil.sim.slcan_adapter import parse_frame
from hil.sim.wire_links import open_raw_pty
from hil.ui.launch import CoreRunning, spawn_core
from test_transports import FakeClock

REPO = Path(__file__).resolve().parents[1]
FRAME = b"t1017" + bytes(7).hex().encode() + b"\r"  # an ENCODER_COUNTS-sized frame on ID 0x101


@pytest.fixture
def pty():  # type: ignore[no-untyped-def]
    """A pty's (non-blocking master fd, slave path); the master closed afterwards."""
    master, path = open_raw_pty()
    yield master, path
    os.close(master)


@pytest.fixture
def boat_ptys():  # type: ignore[no-untyped-def]
    """Three ptys standing for the GPS, the gyro and the CAN adapter: (master fd, slave path) each,
    the masters closed afterwards."""
    ptys = [open_raw_pty() for _ in range(3)]
    yield ptys
    for master, _ in ptys:
        os.close(master)


def _drain(master: int) -> bytes:
    """What the host has written to the pty so far."""
    out = bytearray()
    while True:
        try:
            chunk = os.read(master, 65536)
        except (BlockingIOError, OSError):  # nothing more (EAGAIN), or EIO once no host has it open
            return bytes(out)
        if not chunk:
            return bytes(out)
        out += chunk


def _feed(bus: ReconnectingCanBus, master: int, data: bytes):  # type: ignore[no-untyped-def]
    """Write ``data`` as the adapter and return the first frame the bus reads (waiting for the pty)."""
    os.write(master, data)
    for _ in range(200):
        msg = bus.recv(0)
        if msg is not None:
            return msg
        time.sleep(0.005)
    return None


# ---------------------------------------------------------------- exclusive opens
def test_a_second_serial_link_on_a_port_is_refused_and_retries_until_the_first_closes(pty) -> None:
    _, path = pty
    clock = FakeClock()
    first = SerialByteLink(path, 38400)
    second = SerialByteLink(path, 38400, clock=clock)
    try:
        assert first.open()
        assert second.read(clock()) == b""
        assert second.state == "error" and second.in_use
        assert second.error == f"serial port {path}: cannot open: in use by another process"
        assert second.faults == {"in_use": 1}
        first.close()
        clock.advance(0.2)  # past the back-off: the usual retry opens it
        second.read(clock())
        assert second.state == "ok" and not second.in_use
    finally:
        first.close()
        second.close()


def test_a_gps_port_taken_by_another_process_while_unplugged_is_down_in_use_in_its_health(pty) -> None:
    _, path = pty
    clock = FakeClock()
    driver = GpsDriver(SerialByteLink(path, 38400, clock=clock), UtmProjection(17, True), stale_after_s=1.0)
    other = SerialByteLink(path, 38400)
    try:
        assert other.open()  # e.g. another core, started while the adapter was out
        driver.open()
        driver.read(clock())
        driver.health.update(clock())
        assert driver.health.state == "error"
        assert driver.health.error == f"serial port {path}: cannot open: in use by another process"
        assert driver.health.rejected["in_use"] >= 1
    finally:
        driver.close()
        other.close()


def test_a_second_slcan_bus_on_an_adapter_is_refused_and_writes_nothing_to_it(pty) -> None:
    master, path = pty
    first = ReconnectingCanBus("slcan", path, 500_000)
    second = ReconnectingCanBus("slcan", path, 500_000)
    try:
        assert first.open()
        assert _drain(master).endswith(b"O\r")  # the first host opened the channel
        assert not second.open()
        assert second.in_use and second.faults == {"in_use": 1}
        assert second.error == f"CAN slcan {path}: cannot open: in use by another process"
        assert _drain(master) == b""  # no "C" from the second: the first's channel stays open
        assert _feed(first, master, FRAME) is not None
    finally:
        second.close()
        first.close()


def _boat_config(tmp_path: Path, gps: str, gyro: str, can: str) -> Path:
    cfg = tmp_path / "field.toml"
    cfg.write_text(
        f'base = "{REPO / "configs" / "boat.toml"}"\n'
        f'[ports.gps.serial]\ndevice = "{gps}"\n'
        f'[ports.gyro.serial]\ndevice = "{gyro}"\n'
        f'[ports.can]\ninterface = "slcan"\nchannel = "{can}"\n',
        encoding="utf-8",
    )
    return cfg


def _hil_run(cfg: Path, tmp_path: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil", "run", "--config", str(cfg), "--socket",
         str(tmp_path / "run" / "core.sock"), "--log", str(tmp_path / "run.mcap"), *args],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def test_hil_run_on_a_gps_port_another_process_holds_says_so_in_one_line_and_commands_nothing(
        tmp_path, boat_ptys) -> None:
    (_, gps), (_, gyro), (can_master, can) = boat_ptys
    holder = SerialByteLink(gps, 38400)  # another core's GPS port
    try:
        assert holder.open()
        proc = _hil_run(_boat_config(tmp_path, gps, gyro, can), tmp_path, "--headless", "--duration", "5")
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (out, err)
        assert err.splitlines() == [
            f"hil: serial port {gps} (gps) is in use by another process: is another core running on it?"]
        assert _drain(can_master) == b""  # the actuator bus was never opened, let alone commanded
        assert not (tmp_path / "run.mcap").exists()
    finally:
        holder.close()


def test_the_cockpits_hil_run_on_a_port_another_process_holds_is_the_cores_one_line(
        tmp_path, boat_ptys) -> None:
    (_, gps), (_, gyro), (_, can) = boat_ptys
    holder = SerialByteLink(gyro, 115200)
    try:
        assert holder.open()
        args = argparse.Namespace(config=_boat_config(tmp_path, gps, gyro, can), socket=tmp_path / "run" / "core.sock",
                                  duration=5, no_log=True)
        with pytest.raises(CoreRunning) as refused:  # what hil run prints, exit 2, instead of starting the UI
            spawn_core(core_spec(args, "boat"), timeout=120)
        assert str(refused.value) == (
            f"hil: serial port {gyro} (gyro) is in use by another process: is another core running on it?")
    finally:
        holder.close()


def test_hil_run_on_an_slcan_adapter_another_process_holds_leaves_its_channel_open(
        tmp_path, boat_ptys) -> None:
    (_, gps), (_, gyro), (can_master, can) = boat_ptys
    holder = ReconnectingCanBus("slcan", can, 500_000)  # another core's actuator bus
    try:
        assert holder.open()
        _drain(can_master)
        # without --headless and without a terminal: headless, and the refusal is still one line alone
        proc = _hil_run(_boat_config(tmp_path, gps, gyro, can), tmp_path, "--duration", "5")
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (out, err)
        assert err.splitlines() == [
            f"hil: CAN slcan {can} (can) is in use by another process: is another core running on it?"]
        assert _drain(can_master) == b""  # no "C" closing the holder's channel, no frame
        assert _feed(holder, can_master, FRAME) is not None
    finally:
        holder.close()


def test_hil_run_ends_with_zero_volts_then_closes_the_slcan_channel_without_a_warning(
        tmp_path, boat_ptys) -> None:
    (_, gps), (_, gyro), (can_master, can) = boat_ptys
    proc = _hil_run(_boat_config(tmp_path, gps, gyro, can), tmp_path, "--headless", "--duration", "1", "--no-log")
    sent = bytearray()
    while proc.poll() is None:  # keep the pty's buffer from filling
        if select.select([can_master], [], [], 0.1)[0]:
            sent += _drain(can_master)
    out, err = proc.communicate(timeout=60)
    sent += _drain(can_master)
    assert proc.returncode == 0, (out, err)
    assert "not properly shut down" not in err + out
    lines = bytes(sent).split(b"\r")
    assert lines[-2:] == [b"C", b""]  # the channel closed last...
    frames = [parse_frame(line) for line in lines if line.startswith(b"t")]
    codec = ActuatorBusCodec(REPO / "configs" / "boat.dbc")
    last = codec.decode_dac_command_fields(frames[-1])  # ... after the servo's 0 V, disabled
    assert (last[0], last[1], last[3]) == (0.0, 0.0, False)


def test_a_shut_down_slcan_bus_is_not_reported_as_not_properly_shut_down(pty, caplog) -> None:
    _, path = pty
    bus = ReconnectingCanBus("slcan", path, 500_000)
    assert bus.open()
    bus.shutdown()
    with caplog.at_level(logging.WARNING, logger="can"):
        del bus
        gc.collect()
    assert not [r for r in caplog.records if "not properly shut down" in r.getMessage()]


# ---------------------------------------------------------------- line noise and a silent bus
def test_a_non_ascii_slcan_line_is_counted_garbled_and_the_bus_stays_up(pty) -> None:
    master, path = pty
    bus = ReconnectingCanBus("slcan", path, 500_000, clock=FakeClock())  # (never silent for long)
    try:
        assert bus.open()
        assert _feed(bus, master, FRAME) is not None
        msg = _feed(bus, master, b"\xff\r" + FRAME)  # line noise, then a good frame
        assert msg is not None and msg.arbitration_id == 0x101 and bytes(msg.data) == bytes(7)
        assert bus.state == "ok" and bus.error is None
        assert bus.faults == {"garbled": 1}
        assert (bus.opens, bus.frames_received) == (1, 2)
        assert _feed(bus, master, b"\x80t10") is None  # a non-ASCII start is not carried into the next line
        assert _feed(bus, master, b"\r" + FRAME) is not None
    finally:
        bus.close()


def test_a_bus_silent_after_carrying_frames_is_reopened_once_until_it_carries_one_again(pty) -> None:
    master, path = pty
    clock = FakeClock()
    bus = ReconnectingCanBus("slcan", path, 500_000, clock=clock)
    try:
        assert bus.open()
        _drain(master)
        assert _feed(bus, master, FRAME) is not None
        clock.advance(SILENT_REOPEN_S * 0.9)
        assert bus.recv(0) is None and bus.state == "ok"
        clock.advance(SILENT_REOPEN_S * 0.2)
        assert bus.recv(0) is None
        assert bus.state == "error" and bus.faults == {"silent": 1}
        assert bus.error is not None and "no frame for 1.1 s" in bus.error
        clock.advance(0.2)  # the first back-off step
        bus.recv(0)
        assert bus.state == "ok" and bus.reconnects == 1
        assert _drain(master).endswith(b"O\r")  # the channel closed under it is open again
        clock.advance(10 * SILENT_REOPEN_S)  # silent since the reopen, no frame yet: not reopened again
        assert bus.recv(0) is None and bus.state == "ok" and bus.faults == {"silent": 1}
        assert _feed(bus, master, FRAME) is not None
        clock.advance(SILENT_REOPEN_S * 1.1)
        bus.recv(0)
        assert bus.faults == {"silent": 2}
    finally:
        bus.close()
