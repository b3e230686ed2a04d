"""``hil sim --wire``: the simulated boat on pseudo-terminals, SLCAN and UDP, read by the boat's drivers.

These runs are in real time (a few seconds each): the point is the real
transports -- pyserial on a pty, python-can's ``slcan`` interface on a pty with
the simulated adapter behind it, pymavlink bytes on a pty or UDP.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.nmea import NmeaDecoder, NmeaFramer
from drivers.serial_link import SerialByteLink
from common.signals import GpsFix
from hil.core.config import DEFAULT_MISSION
from hil.sim.config import load_config
from hil.record.field_log import LogWriter
from hil.record.replay import replay_log
from hil.sim.headless import run_headless
from hil.sim.wire import build_wire_harness
from supervisor.mission import load_plan

REPO = Path(__file__).resolve().parents[1]


def _config(tmp_path: Path, extra: str = ""):
    path = tmp_path / "wire.toml"
    path.write_text(f'base = "{REPO / "configs" / "default.toml"}"\n{extra}\n', encoding="utf-8")
    return load_config(path)


@pytest.mark.parametrize("gyro", ["serial", "udp"])
def test_the_core_flies_the_leg_through_ptys_slcan_and_udp(tmp_path: Path, gyro: str) -> None:
    extra = "" if gyro == "serial" else f'[ports.gyro]\ntransport = "udp"\nudp_bind = "127.0.0.1:{_free_udp_port()}"\n'
    # The transports are the subject here, not the failsafes' timing (tests/test_failsafe*.py): on a
    # machine shared with other test workers this wall-clock run may be starved for a tenth of a
    # second, which the boat's timing rules would rightly call a fault.
    extra += ("[supervisor.failsafe]\nloop_overrun_s = 1.0\ngyro_stale_s = 1.0\nencoder_stale_s = 1.0\n"
              "dac_ack_timeout_s = 1.0\n")
    cfg = _config(tmp_path, extra)
    log = LogWriter(tmp_path / "wire.mcap")
    harness, devices, wire_cfg = build_wire_harness(
        cfg, load_plan(DEFAULT_MISSION), 2, 1, link_dir=tmp_path / "dev", log=log
    )
    names = devices.names(cfg)
    assert Path(names["gps"]).is_symlink() and os.readlink(names["gps"]).startswith("/dev/pts/")
    assert wire_cfg.ports.can.interface == "slcan" and wire_cfg.ports.can.channel == names["can"]
    assert wire_cfg.ports.gps.serial.baudrate == cfg.ports.gps.serial.baudrate  # only the names change
    summary = run_headless(
        cfg, load_plan(DEFAULT_MISSION), seed=1, sea_state=2, duration_s=9.0, harness=harness, log=log
    )
    health = summary["health"]
    # The rates of the real devices arrive through the real transports: GPS 10 Hz, gyro and encoders 100 Hz.
    assert health["gps"]["state"] == "ok" and health["gps"]["accepted"] >= 80
    assert health["gyro"]["state"] == "ok" and health["gyro"]["accepted"] >= 800
    assert health["encoders"]["state"] == "ok" and health["encoders"]["accepted"] >= 800
    # Nothing is garbled on the way; what is missing is what the simulated devices dropped on purpose.
    world = harness.world
    assert health["gps"]["rejected"] == {}
    lost = health["gyro"]["rejected"].get("lost_messages", 0)
    assert world.gyro.dropouts - 2 <= lost <= world.gyro.dropouts  # a loss at either end shows no gap
    assert set(health["gyro"]["rejected"]) <= {"lost_messages"}
    assert health["encoders"]["rejected"].get("lost_frames", 0) <= world.encoders.frames_lost
    assert set(health["encoders"]["rejected"]) <= {"lost_frames"}
    assert summary["faults"] == []
    # The DAC commands went out over SLCAN: the chart armed, started the leg, and the throttle opened.
    assert [e["to"] for e in summary["events"]] == ["Armed", "InitialHeading"], summary["failsafes"]
    assert world.throttle.angle_deg > 10.0  # past the neutral dead band
    assert not Path(names["gps"]).exists()  # closed: the device names are gone
    # A wall-clock run on real transports replays exactly: the bytes and frames at their ticks.
    assert summary["log"]["ok"]
    assert replay_log(tmp_path / "wire.mcap")["divergence"]["exact"]


def test_devices_only_serve_a_reader_that_is_not_us(tmp_path: Path) -> None:
    """``--devices-only`` prints the port names; another process opens the GPS name and reads NMEA."""
    link_dir = tmp_path / "dev"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "sim", "--headless", "--wire", "--devices-only", "--duration", "4",
         "--link-dir", str(link_dir)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline().split()
        assert first[0] == "gps" and first[1] == str(link_dir / "gps")
        link = SerialByteLink(first[1], 19200)
        framer, decoder = NmeaFramer(), NmeaDecoder(None)
        fixes = []
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            for line in framer.feed(link.read(time.monotonic())):
                fixes += [s for s in decoder.decode(line, 0.0) if isinstance(s, GpsFix)]
            time.sleep(0.02)
        link.close()
        out, err = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert proc.returncode == 0, err
    assert len(fixes) >= 15  # 10 Hz for most of 3 s
    assert decoder.counters.total_rejected == 0
    served = json.loads(out.strip().splitlines()[-1])
    assert served["gps_fixes_sent"] >= len(fixes)


def test_wire_flags_need_wire() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hil", "sim", "--headless", "--devices-only"], cwd=REPO, capture_output=True, text=True
    )
    assert proc.returncode == 2 and "need --wire" in proc.stderr and "Traceback" not in proc.stderr


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


CHILD = r"""
import json, signal, sys
from pathlib import Path
from hil.cli import _sigterm
from hil.core.config import DEFAULT_MISSION
from hil.sim.config import load_config
from hil.sim.headless import run_headless
from hil.sim.wire import build_wire_harness
from supervisor.mission import load_plan

signal.signal(signal.SIGTERM, _sigterm)
cfg, mission = load_config(None), load_plan(DEFAULT_MISSION)
harness, devices, _ = build_wire_harness(cfg, mission, 2, 1, link_dir=Path(sys.argv[1]))
world = harness.world
volts_before = []
harness.closers.insert(0, lambda: volts_before.append(world.dac.outputs(world.t)))
print("ready", flush=True)
try:
    run_headless(cfg, mission, seed=1, sea_state=2, duration_s=120.0, harness=harness)
except KeyboardInterrupt:
    pass
# Well inside the DAC's 200 ms watchdog: only the core's own 0 V command can have zeroed it.
after = world.dac.outputs(world.t + 0.05)
print(json.dumps({"before": volts_before[0], "after": after, "t": world.t}), flush=True)
"""


def test_sigterm_sends_zero_volts_to_the_dac_over_slcan(tmp_path: Path) -> None:
    import signal

    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(tmp_path / "dev")], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(9.5)  # armed at 1 s, leg started at 7 s: the throttle is commanded open
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=20)
    finally:
        proc.kill()
    result = json.loads(out.strip().splitlines()[-1])
    assert result["t"] > 8.0, err
    assert result["before"][0] != 0.0  # the amplifiers were driven when the signal came
    assert result["after"] == [0.0, 0.0]
