"""UI benchmark: control-loop lateness with the cockpit running and plotting vs headless, e-stop
latency from key press to Recovery in the core, and the UI's CPU use.

    python -m hil.bench.ui [--minutes 10] [--presses 100] [--json FILE]
    python -m hil.bench.ui --ui-only-seconds 30 [--json FILE]

Each run is the real core process (``hil.ui.launch.run_core``: simulated boat, wall clock,
recording its field log as ``make run`` does; 100 Hz, the e-stop runs also at 1 kHz) with the
mission armed and started by a monitor client.  "ui" runs the
cockpit (``hil ui``) in a detached tmux session (120x40) that cycles its tabs every 10 s so every
plot redraws; "headless" the same run without it.  Lateness is the loop's own per-tick start
lateness (first tick excluded).  The e-stop run presses F9 with ``tmux send-keys`` ``--presses``
times (reset in between) and takes the core's stamp after the update that entered Recovery:
key press (tmux send-keys) -> Recovery, and UI key handler -> Recovery.  UI CPU = the UI
process's user+system CPU time / wall time over the plotting run (from /proc).

``--ui-only-seconds S`` runs only the UI CPU measurement, per tab: the same core and cockpit
(120x40), armed and started, then for each tab (Overview, Plots, Observers) 2 s to settle and
``S`` seconds measured while the boat tracks (the state the core reports at the end of each tab's
window is recorded next to it).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hil.core.config import DEFAULT_CONFIG
from hil.core.loop import median
from hil.ui.client import SyncClient
from hil.ui.launch import spawn_core, stop_core


def _spec(sock: Path, rate_hz: float = 100.0) -> dict[str, Any]:
    """The core as ``make run`` starts it (recording its field log), at ``rate_hz``, no ground station."""
    config = sock.with_name(f"{sock.stem}.toml")
    config.write_text(f'base = "{DEFAULT_CONFIG}"\n[loop]\nrate_hz = {rate_hz:g}\n[ports.gcs]\nlinks = []\n',
                      encoding="utf-8")
    return {"kind": "sim", "config": str(config), "mission": None, "seed": None, "sea_state": None, "duration": None,
            "wire": False, "link_dir": None, "mode": None, "log": str(sock.with_name(f"{sock.stem}.mcap")),
            "no_log": False, "socket": str(sock), "command": "hil bench-ui"}


def _tmux(sock: str, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["tmux", "-L", sock, *args], capture_output=True, text=True, timeout=30)


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _start_ui(core_sock: Path, tmux_sock: str) -> int:
    cmd = f"exec {sys.executable} -m hil ui --socket {core_sock}"
    subprocess.run(["tmux", "-L", tmux_sock, "new-session", "-d", "-s", "ui", "-x", "120", "-y", "40", cmd],
                   check=True, env={**os.environ, "TERM": "xterm-256color"}, timeout=30)
    pid = int(_tmux(tmux_sock, "display", "-p", "-t", "ui", "#{pane_pid}").stdout.strip())
    deadline = time.monotonic() + 60
    while "IDLE" not in _tmux(tmux_sock, "capture-pane", "-p", "-t", "ui").stdout:
        if time.monotonic() > deadline:
            raise RuntimeError("the UI did not come up")
        time.sleep(0.2)
    return pid


def _arm_and_start(c: SyncClient) -> None:
    c.wait_state("Idle", 30)
    deadline = time.monotonic() + 60
    while (c.latest or {}).get("state") != "Armed":  # the first fixes take a moment: arm until it holds
        if time.monotonic() > deadline:
            raise RuntimeError(f"could not arm: {(c.latest or {}).get('refused')}")
        c.event("arm")
        c.pump(1.0)
        c.pump(0.2)
    deadline = time.monotonic() + 120
    while (c.latest or {}).get("state") == "Armed":  # start is refused until the gyro bias is measured
        if time.monotonic() > deadline:
            raise RuntimeError("could not start the mission")
        c.event("start")
        c.pump(1.0)
        c.pump(0.2)


TAB_EVERY_S = 10.0


def run_lateness(minutes: float, with_ui: bool, work: Path) -> dict[str, Any]:
    sock = work / ("ui.sock" if with_ui else "headless.sock")
    stats = work / ("ui-stats.json" if with_ui else "headless-stats.json")
    proc, _ = spawn_core(_spec(sock), stats_path=stats, output=work / f"core-{sock.stem}.out")
    tmux_sock = f"hil-bench-{os.getpid()}"
    out: dict[str, Any] = {}
    try:
        c = SyncClient(sock, timeout=10)
        pid = _start_ui(sock, tmux_sock) if with_ui else None
        _arm_and_start(c)
        cpu0, w0 = (_cpu_s(pid), time.monotonic()) if pid else (0.0, time.monotonic())
        end = w0 + minutes * 60
        k = 0
        next_tab = w0 + TAB_EVERY_S
        while time.monotonic() < end:
            c.pump(min(1.0, max(0.0, end - time.monotonic())))
            if pid and time.monotonic() >= next_tab:  # the operator looks at each tab in turn, 10 s each
                k += 1
                next_tab += TAB_EVERY_S
                _tmux(tmux_sock, "send-keys", "-t", "ui", "123"[k % 3])
        if pid:
            out["ui_cpu_fraction"] = round((_cpu_s(pid) - cpu0) / (time.monotonic() - w0), 4)
        out["final_state"] = (c.latest or {}).get("state")
        c.close()
    finally:
        if with_ui:
            _tmux(tmux_sock, "kill-server")
        stop_core(proc)
    s = json.loads(stats.read_text())
    out.update({"lateness_us": s["lateness_us"], "ticks": s["ticks"], "tick_cost_us": s["tick_cost_us"],
                "core_cpu_s": s["cpu_s"]})
    return out


def run_estop(presses: int, work: Path, rate_hz: float) -> dict[str, Any]:
    sock = work / f"estop{int(rate_hz)}.sock"
    proc, _ = spawn_core(_spec(sock, rate_hz), stats_path=work / f"estop{int(rate_hz)}-stats.json",
                         output=work / f"core-estop{int(rate_hz)}.out")
    tmux_sock = f"hil-bench-e-{os.getpid()}"
    key_to_rec: list[float] = []
    ui_to_rec: list[float] = []
    recv_to_rec: list[float] = []
    try:
        c = SyncClient(sock, timeout=10)
        _start_ui(sock, tmux_sock)
        for _ in range(presses):
            c.wait_state("Idle", 30)
            n0 = len(c.messages)
            t0 = time.monotonic_ns()
            _tmux(tmux_sock, "send-keys", "-t", "ui", "F9")
            msg = c.wait_for(lambda m: m["type"] == "estop", 30)
            assert len(c.messages) > n0
            key_to_rec.append((msg["recovery_mono_ns"] - t0) / 1e6)
            if msg.get("pressed_mono_ns"):
                ui_to_rec.append((msg["recovery_mono_ns"] - msg["pressed_mono_ns"]) / 1e6)
            recv_to_rec.append((msg["recovery_mono_ns"] - msg["recv_mono_ns"]) / 1e6)
            assert msg["state"] == "Recovery", msg
            c.wait_state("Safe", 30)
            c.event("reset")
        c.close()
    finally:
        _tmux(tmux_sock, "kill-server")
        stop_core(proc)

    def summary(v: list[float]) -> dict[str, float]:
        return {"median_ms": round(median(v), 3), "max_ms": round(max(v), 3), "n": len(v)}

    return {"rate_hz": rate_hz, "tick_ms": round(1000.0 / rate_hz, 3),
            "key_press_to_recovery": summary(key_to_rec), "ui_handler_to_recovery": summary(ui_to_rec),
            "core_receive_to_recovery": summary(recv_to_rec)}


TABS = (("1", "overview"), ("2", "plots"), ("3", "observers"))


def run_ui_cpu(seconds: float, work: Path) -> dict[str, Any]:
    """The UI process's CPU fraction on each tab while the boat is tracking."""
    sock = work / "cpu.sock"
    proc, _ = spawn_core(_spec(sock), stats_path=work / "cpu-stats.json", output=work / "core-cpu.out")
    tmux_sock = f"hil-bench-c-{os.getpid()}"
    out: dict[str, Any] = {"seconds_per_tab": seconds}
    try:
        c = SyncClient(sock, timeout=10)
        pid = _start_ui(sock, tmux_sock)
        _arm_and_start(c)
        c.wait_state("Tracking", 120)
        for key, name in TABS:
            _tmux(tmux_sock, "send-keys", "-t", "ui", key)
            settle = time.monotonic() + 2.0
            while time.monotonic() < settle:
                c.pump(0.2)
            cpu0, w0 = _cpu_s(pid), time.monotonic()
            end = w0 + seconds
            while time.monotonic() < end:
                c.pump(min(0.5, max(0.0, end - time.monotonic())))
            out[name] = {"ui_cpu_fraction": round((_cpu_s(pid) - cpu0) / (time.monotonic() - w0), 4),
                         "state_at_end": (c.latest or {}).get("state")}
        c.close()
    finally:
        _tmux(tmux_sock, "kill-server")
        stop_core(proc)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.bench.ui", description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="length of each lateness run (default 10)")
    p.add_argument("--presses", type=int, default=100, help="e-stop presses at each rate (default 100)")
    p.add_argument("--estop-rates", type=float, nargs="+", default=[100.0, 1000.0], metavar="HZ",
                   help="loop rates of the e-stop runs (default 100 1000)")
    p.add_argument("--ui-only-seconds", type=float, default=None,
                   help="only the UI's CPU fraction per tab while tracking, this long on each tab")
    p.add_argument("--json", type=Path, default=None, help="write the numbers here too")
    a = p.parse_args(argv)
    if shutil.which("tmux") is None:
        print("hil.bench.ui: needs tmux", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="hil-bench-ui-") as d:
        work = Path(d)
        if a.ui_only_seconds is not None:
            result: dict[str, Any] = {"ui_cpu": run_ui_cpu(a.ui_only_seconds, work)}
        else:
            result = {
                "minutes": a.minutes,
                "headless": run_lateness(a.minutes, False, work),
                "ui": run_lateness(a.minutes, True, work),
                "estop": [run_estop(a.presses, work, rate) for rate in a.estop_rates],
            }
    text = json.dumps(result, indent=2)
    print(text)
    if a.json is not None:
        a.json.write_text(text + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("ui", main))
