"""The core process as a user meets it (hil.core.process, hil.launch, hil.ui.launch): a second core
on a socket is turned away in one line with exit 2; ``hil stop`` ends a core; the boat's core
keeps running through SIGHUP (a closed terminal never stops the boat's loop); a simulated boat's
core ends with the process that started it (its UI) and says why in its log."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hil.core.process import ChartWatch, CoreLog, PortWatch, running_core

REPO = Path(__file__).resolve().parents[1]
BOAT = REPO / "configs" / "boat.toml"
STAMP = re.compile(r"^t=\d+\.\d\d \d\d:\d\d:\d\d\.\d\dZ ")  # the core's t and the UTC time of day


def _unstamped(out: str) -> list[str]:
    """The core's log lines without their time (every line has one)."""
    lines = out.splitlines()
    assert all(STAMP.match(line) for line in lines), out
    return [STAMP.sub("", line) for line in lines]


def _wait_for(what: Callable[[], bool], timeout_s: float, label: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not what():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {label}")
        time.sleep(0.05)


def _hil(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout_s)


@pytest.fixture
def boat_core(tmp_path: Path) -> Iterator[tuple[subprocess.Popen[str], Path]]:
    """``hil run --headless`` on configs/boat.toml (its ports absent: the drivers retry, the core idles)."""
    sock = tmp_path / "run" / "core.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "run", "--headless", "--config", str(BOAT), "--socket", str(sock),
         "--no-log", "--duration", "120"],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        _wait_for(lambda: running_core(sock) is not None or proc.poll() is not None, 30.0, "the core's socket")
        assert proc.poll() is None, proc.communicate()[0]
        yield proc, sock
    finally:
        if proc.poll() is None:
            proc.terminate()
            proc.wait(timeout=10)


def test_a_second_core_is_turned_away_in_one_line_and_hil_stop_ends_the_first(boat_core) -> None:
    proc, sock = boat_core
    hello = running_core(sock)
    assert hello is not None and hello["pid"] == proc.pid and hello["core"] == "boat"
    for second in (["run", "--headless", "--config", str(BOAT)], ["run", "--config", str(BOAT)]):
        done = _hil(*second, "--socket", str(sock), "--no-log", "--duration", "5")
        lines = done.stderr.strip().splitlines()
        assert done.returncode == 2, (second, done.stdout, done.stderr)
        assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
        assert f"pid {proc.pid}" in lines[0] and "hil ui" in lines[0] and "hil stop" in lines[0], lines[0]
    assert proc.poll() is None  # the first core was not disturbed

    stop = _hil("stop", "--socket", str(sock))
    assert stop.returncode == 0, stop.stderr
    assert f"pid {proc.pid}" in stop.stdout and "0 V" in stop.stdout
    out, _ = proc.communicate(timeout=15)
    assert proc.returncode == 0, out
    assert "core: stopped (SIGTERM)" in out
    assert running_core(sock) is None
    again = _hil("stop", "--socket", str(sock))
    assert again.returncode == 2 and "no core is running" in again.stderr


def test_the_boats_core_keeps_running_through_sighup(boat_core) -> None:
    proc, sock = boat_core
    os.kill(proc.pid, signal.SIGHUP)
    time.sleep(1.0)
    assert proc.poll() is None
    assert running_core(sock) is not None
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=15)
    assert proc.returncode == 0 and "core: stopped (SIGINT)" in out, out
    assert "SIGHUP" in out  # said, and ignored


def test_the_boats_core_says_which_ports_are_down_and_why(boat_core) -> None:
    proc, sock = boat_core
    time.sleep(1.0)
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=15)
    lines = _unstamped(out)
    gps = [line for line in lines if line.startswith("core: gps: down: ")]
    assert len(gps) == 1, out  # said once, not at every reopening
    assert "usb-Hemisphere_V101-if00-port0" in gps[0] and gps[0].endswith("No such file or directory"), gps[0]
    assert any(line.startswith("core: encoders: down: CAN socketcan can0") for line in lines), out
    assert "Traceback" not in out


class _Ports:
    """A core's ``health_snapshot`` as scripted: one dict of port states per call."""

    def __init__(self, script: list[dict[str, tuple[str, str | None, float | None]]]) -> None:
        self.script = script

    def health_snapshot(self, t: float) -> dict[str, dict[str, object]]:
        now = self.script.pop(0)
        return {name: {"state": state, "error": error, "age_s": age} for name, (state, error, age) in now.items()}


def test_port_watch_says_each_change_once_and_a_silent_port_after_its_grace() -> None:
    ok, stale = ("ok", None, 0.1), ("stale", None, 2.5)
    unplugged = ("error", "serial port /dev/ttyUSB0: read_error: [Errno 5] Input/output error", None)
    connecting = ("connecting", None, None)
    script = [
        {"gps": connecting, "gyro": connecting},  # t = 0: a quiet start
        {"gps": ok, "gyro": connecting},
        {"gps": ok, "gyro": connecting},
        {"gps": unplugged, "gyro": connecting},   # t = 3
        {"gps": unplugged, "gyro": connecting},
        {"gps": connecting, "gyro": connecting},  # t = 5: reopened; the gyro silent for 5 s
        {"gps": ok, "gyro": stale},
        {"gps": stale, "gyro": ok},
        {"gps": ok, "gyro": ok},
    ]
    said: list[str] = []
    watch = PortWatch(_Ports(script), said.append, every_s=1.0, silent_after_s=5.0)  # type: ignore[arg-type]
    for tick in range(0, 850):  # 100 Hz: the health is read once a second
        watch(tick / 100.0)
    assert said == [
        "core: gps: down: serial port /dev/ttyUSB0: read_error: [Errno 5] Input/output error",
        "core: gps: back (connecting)",
        "core: gyro: nothing received 5 s after the start",
        "core: gyro: stale: no good sample for 2.5 s",
        "core: gps: stale: no good sample for 2.5 s",
        "core: gyro: ok again",
        "core: gps: ok again",
    ]


def test_port_watch_says_a_silent_dac_node_in_one_line() -> None:
    """Field finding 3: the DAC node stops acknowledging (the commands still go out); the core's
    log says so once, as for any port gone stale, and once more when it answers again."""
    from hil.core.config import DEFAULT_MISSION
    from hil.sim.config import load_config
    from hil.sim.faults import parse_injections
    from hil.sim.harness import build_sim_core
    from hil.sim.headless import run_headless
    from supervisor.mission import load_plan

    cfg, mission = load_config(), load_plan(DEFAULT_MISSION)
    harness = build_sim_core(cfg, mission, 2, 1)
    said: list[str] = []
    run_headless(cfg, mission, seed=1, sea_state=2, duration_s=24.0, harness=harness,
                 injections=parse_injections(["dac-silent@20+2"]),
                 after_tick=[PortWatch(harness.core, said.append)])
    servo = [line for line in said if line.startswith("core: servo: ")]
    assert len(servo) == 2, said
    assert servo[0].startswith("core: servo: stale: no DAC_STATUS for ") and servo[1] == "core: servo: ok again"
    assert "nothing received" not in " ".join(said)


@pytest.mark.parametrize("how, why", [
    ("exit", "core: stopped (its UI exited)"),
    ("kill", "core: stopped (its UI was killed: its lifeline closed without a word"),
    ("hup", "core: stopped (its UI's terminal closed: SIGHUP to the UI)"),
])
def test_a_simulated_core_ends_with_the_ui_that_started_it(tmp_path: Path, how: str, why: str) -> None:
    """The UI process (here a stand-in that starts the core as ``hil sim`` does, then exits, is
    killed with SIGKILL, or loses its terminal: SIGHUP): its lifeline closes and the core stops
    within a second, saying which."""
    sock = tmp_path / "sim" / "core.sock"
    ui = textwrap.dedent(f"""
        import sys, time
        from hil.ui.launch import spawn_core
        spec = {{"kind": "sim", "config": None, "mission": None, "seed": 1, "sea_state": 0, "duration": None,
                 "wire": False, "link_dir": None, "mode": None, "log": None, "no_log": True, "inject": [],
                 "socket": {str(sock)!r}, "command": "hil sim"}}
        proc, out = spawn_core(spec)
        print(proc.pid, flush=True)
        if {how!r} == "exit":
            sys.exit(0)
        time.sleep(600)
    """)
    parent = subprocess.Popen([sys.executable, "-c", ui], cwd=REPO, stdout=subprocess.PIPE, text=True)
    try:
        assert parent.stdout is not None
        core_pid = int(parent.stdout.readline())
        hello = running_core(sock)
        assert hello is not None and hello["pid"] == core_pid and hello["core"] == "sim"
        if how == "kill":
            parent.kill()
        elif how == "hup":
            parent.send_signal(signal.SIGHUP)
        parent.wait(timeout=30)

        def core_gone() -> bool:  # ended: no such process, or a zombie nobody has reaped yet
            try:
                stat = Path(f"/proc/{core_pid}/stat").read_text()
            except FileNotFoundError:
                return True
            return stat.rsplit(")", 1)[1].split()[0] == "Z"

        _wait_for(lambda: running_core(sock, timeout_s=0.2) is None, 10.0, "the core to stop serving")
        _wait_for(core_gone, 10.0, "the core process to end")
        log = (sock.with_name("core.out")).read_text()
        assert why in log, log
    finally:
        if parent.poll() is None:
            parent.kill()


def test_a_simulated_core_started_for_the_cockpit_takes_the_command_lines_set(tmp_path: Path) -> None:
    """``hil sim --set KEY=VALUE`` with the cockpit: the core process runs the overridden config
    (it was dropped on the way to the core: a 100 Hz core for ``--set loop.rate_hz=50``)."""
    from hil.ui.launch import spawn_core

    sock = tmp_path / "sim" / "core.sock"
    spec = {"kind": "sim", "config": None, "mission": None, "seed": 1, "sea_state": 0, "duration": None,
            "wire": False, "link_dir": None, "mode": None, "log": None, "no_log": True, "inject": [],
            "overrides": ["loop.rate_hz=50"], "socket": str(sock), "command": "hil sim --set loop.rate_hz=50"}
    proc, _out = spawn_core(spec)
    try:
        _wait_for(lambda: running_core(sock, timeout_s=0.2) is not None, 30.0, "the core to serve")
        hello = running_core(sock)
        assert hello is not None and hello["rate_hz"] == 50.0
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_each_core_log_line_starts_with_the_cores_time_and_the_utc_time_of_day() -> None:
    said: list[str] = []
    now = {"t": 123.456}
    log = CoreLog(said.append, utc=lambda: 1_766_668_753.219)  # 2025-12-25 13:19:13.219 UTC
    log("hil: before the core")
    log.t_source = lambda: now["t"]
    log("core: gps: down: unplugged")
    CoreLog(said.append, wall_clock=False)("core: lockstep")
    assert said == ["t=- 13:19:13.21Z hil: before the core", "t=123.46 13:19:13.21Z core: gps: down: unplugged",
                    "t=- core: lockstep"]


class _Chart:
    def __init__(self) -> None:
        self.transitions: list[dict[str, object]] = []
        self.failsafe_events: list[dict[str, object]] = []


def test_chart_transitions_and_failsafes_are_said_on_the_tick_they_happen() -> None:
    core, said = _Chart(), []
    watch = ChartWatch(core, lambda line: said.append(f"{t:.2f} {line}"))  # type: ignore[arg-type]
    t = 0.0
    for tick in range(300):
        t = tick / 100.0
        if tick == 101:
            core.transitions.append({"t": t, "from": "Armed", "to": "Tracking", "cause": "operator start",
                                     "origin": "ui"})
        if tick == 237:
            core.failsafe_events.append({"t": t, "condition": "encoder_stale", "action": "recovery"})
            core.transitions.append({"t": t, "from": "Tracking", "to": "Recovery", "cause": "failsafe"})
        watch(t)
    assert said == ["1.01 core: ARMED -> TRACKING (operator start, from ui)",
                    "2.37 core: failsafe encoder_stale: recovery",
                    "2.37 core: TRACKING -> RECOVERY (failsafe)"]


class _GpsCore:
    """A core with a real GPS driver on an in-memory link (health_snapshot as the core's)."""

    def __init__(self) -> None:
        from common.geo import UtmProjection
        from drivers.gps import GpsDriver
        from drivers.transports import MemoryByteLink

        self.link = MemoryByteLink()
        self.gps = GpsDriver(self.link, UtmProjection.for_origin(41.5, -93.7), stale_after_s=0.5)

    def health_snapshot(self, t: float) -> dict[str, object]:
        return {"gps": self.gps.health.snapshot(t)}


def _gga(t: float) -> bytes:
    from datetime import UTC, datetime, timedelta

    from drivers.nmea import format_gga

    return (format_gga(datetime(2026, 12, 25, 13, 0, tzinfo=UTC) + timedelta(seconds=t), 41.5, -93.7)
            + "\r\n").encode()


def _run_gps(feed: Callable[[float], bytes], until_s: float, silent_after_s: float = 5.0) -> list[str]:
    core, said = _GpsCore(), []
    watch = PortWatch(core, said.append, silent_after_s=silent_after_s)  # type: ignore[arg-type]
    for tick in range(int(until_s * 100)):
        t = tick / 100.0
        data = feed(t)
        if data:
            core.link.write(data, t)
        core.gps.read(t)
        watch(t)
    return said


def test_a_gps_sending_garbage_is_said_to_receive_bytes_but_no_sentence() -> None:
    garbage = bytes(range(0x80, 0xC0)) * 2 + b"\r\n"  # a wrong baud rate: high bytes, the odd line end
    good = _run_gps(lambda t: _gga(t) if round(t * 100) % 10 == 0 else b"", 3.0)
    assert good == []
    said = _run_gps(lambda t: (_gga(t) if t < 1.0 else garbage) if round(t * 100) % 10 == 0 else b"", 3.0)
    assert len(said) == 1, said
    assert re.fullmatch(r"core: gps: stale: no good sample for 1\.\d+ s \(\d\.\d kB received since then; "
                        r"0 sentences accepted: wrong baud rate, or not NMEA\?\)",
                        said[0]), said[0]
    # Unplugged (nothing comes after the last fix): the plain line, no bytes claimed.
    dead = _run_gps(lambda t: _gga(t) if t < 1.0 and round(t * 100) % 10 == 0 else b"", 3.0)
    assert dead == ["core: gps: stale: no good sample for 1.0 s"] or (
        len(dead) == 1 and re.fullmatch(r"core: gps: stale: no good sample for [\d.]+ s", dead[0])), dead
    # Garbage from the start: not "nothing received".
    never = _run_gps(lambda t: garbage if round(t * 100) % 10 == 0 else b"", 2.0, silent_after_s=1.0)
    assert len(never) == 1 and never[0].startswith("core: gps: no good sample 1 s after the start ("), never
    assert "wrong baud rate, or not NMEA?" in never[0]
