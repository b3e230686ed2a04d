"""MAVProxy -- a ground station no one here wrote -- flies the simulated boat through ``hil sim --gcs``.

``hil sim --headless --operator gcs --gcs udpin:127.0.0.1:P`` runs on the wall clock with no scripted
operator; ``mavproxy.py --master=udpout:127.0.0.1:P`` is driven through its own command line, as an
operator types it: it connects and shows the mode, uploads a route (``wp load`` of a QGC WPL file:
the default mission's waypoints in reverse), reads it back (``wp list``), arms, starts the mission
(``mode AUTO``) and sends the e-stop (``disarm force``, the forced disarm).  Each step is checked in
MAVProxy's output, in the core's summary and in its field log.  About 30 s of wall clock.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from contextlib import suppress
from pathlib import Path

import pytest

from hil.core.gcs.missions import mission_items
from hil.record.log_reader import read_log
from supervisor.mission import load_plan, parse_plan

REPO = Path(__file__).resolve().parents[1]
_CANDIDATES = (str(Path(sys.executable).with_name("mavproxy.py")), shutil.which("mavproxy.py"))
MAVPROXY = next((p for p in _CANDIDATES if p and os.access(p, os.X_OK)), None)
pytestmark = pytest.mark.skipif(MAVPROXY is None, reason="mavproxy.py is not installed (the [test] extras bring it)")


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Console:
    """MAVProxy's stdin and what it has printed."""

    def __init__(self, proc: subprocess.Popen, out: Path) -> None:
        self.proc, self.out = proc, out

    def text(self) -> str:
        return self.out.read_text(errors="replace")

    def send(self, line: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def wait_for(self, pattern: str, timeout_s: float, after: int = 0) -> re.Match:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = re.compile(pattern).search(self.text(), after)
            if m:
                return m
            time.sleep(0.1)
        raise AssertionError(f"MAVProxy never printed {pattern!r}; its output ends:\n{self.text()[-3000:]}")


def _kill(proc: subprocess.Popen) -> None:
    with suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        with suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=5)


def test_mavproxy_uploads_reads_back_arms_starts_and_stops_the_boat(tmp_path: Path) -> None:
    port = free_port()
    config = tmp_path / "sim.toml"
    config.write_text(f'base = "{REPO / "configs" / "default.toml"}"\n[ports.gcs]\nlinks = []\n')
    mission = load_plan(REPO / "configs" / "missions" / "default.plan")
    items = mission_items(mission)
    route = [items[0]] + [it for it in items[1:] if it.command == 16][::-1]
    wpl = tmp_path / "route.txt"
    wpl.write_text("QGC WPL 110\n" + "".join(
        f"{k}\t0\t{it.frame if k else 0}\t16\t0\t{it.params[1]}\t0\t0\t{it.lat:.8f}\t{it.lon:.8f}\t0\t1\n"
        for k, it in enumerate(route)))
    summary_path, log_path = tmp_path / "summary.json", tmp_path / "run.mcap"
    sim = subprocess.Popen(
        [sys.executable, "-m", "hil", "sim", "--headless", "--operator", "gcs", "--config", str(config),
         "--gcs", f"udpin:127.0.0.1:{port}", "--duration", "80", "--log", str(log_path),
         "--summary-json", str(summary_path)],
        cwd=REPO, stdout=(tmp_path / "sim.out").open("w"), stderr=subprocess.STDOUT, start_new_session=True)
    state = tmp_path / "mavproxy"
    state.mkdir()
    env = {**os.environ, "HOME": str(state), "MPLCONFIGDIR": str(state / "mpl")}
    mp_out = tmp_path / "mavproxy.out"
    mp = subprocess.Popen(
        [MAVPROXY, f"--master=udpout:127.0.0.1:{port}", f"--state-basedir={state}", "--aircraft=boat", "--nowait"],
        cwd=state, env=env, stdin=subprocess.PIPE, stdout=mp_out.open("w"), stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    con = Console(mp, mp_out)
    try:
        con.wait_for(r"Detected vehicle 1:1", 20)
        con.wait_for(r"HOLD>", 10)  # MAVProxy shows the Rover mode from the HEARTBEAT
        con.send(f"wp load {wpl}")
        con.wait_for(rf"Sent all {len(route)} waypoints", 15)
        mark = len(con.text())
        con.send("wp list")
        listed = con.wait_for(rf"Saved {len(route)} waypoints", 15, mark)
        rows = re.findall(r"^16 \d+ ([-\d.]+) ([-\d.]+) ", con.text()[mark:listed.end()], re.M)
        assert [(round(float(a), 6), round(float(b), 6)) for a, b in rows[1:]] == \
            [(round(it.lat, 6), round(it.lon, 6)) for it in route[1:]]
        con.send("arm throttle")
        con.wait_for(r"COMPONENT_ARM_DISARM: ACCEPTED", 10)
        time.sleep(6.5)  # the gyro's bias window
        con.send("mode AUTO")
        con.wait_for(r"DO_SET_MODE: ACCEPTED", 10)
        con.wait_for(r"AUTO>", 10)
        time.sleep(3)
        mark = len(con.text())
        con.send("disarm force")
        con.wait_for(r"-> Recovery", 10, mark)
        time.sleep(1.5)
        con.send("exit")
    finally:
        _kill(mp)
        sim.wait(timeout=120)
    s = json.loads(summary_path.read_text())
    kinds = [(e["command"], e["result"]) for e in s["gcs"]["outcomes"]]
    assert ("MISSION_UPLOAD", "ACCEPTED") in kinds and ("DO_SET_MODE", "ACCEPTED") in kinds
    assert kinds.count(("COMPONENT_ARM_DISARM", "ACCEPTED")) == 2
    states = [(e["from"], e["to"]) for e in s["events"]]
    assert states[:3] == [("Idle", "Armed"), ("Armed", "InitialHeading"), ("InitialHeading", "Recovery")]
    assert any(e["to"] == "Recovery" and e.get("origin") == "gcs link 0" for e in s["events"])
    assert s["waypoints_total"] == len(route) - 1
    # The field log holds the upload as the operator's mission event: the same route as a .plan.
    missions = [m.payload for m in read_log(log_path, {"/events/operator"}) if "mission" in m.payload["events"]]
    assert len(missions) == 1 and missions[0]["origins"]["mission"] == "gcs link 0"
    uploaded = parse_plan(missions[0]["args"]["mission"]["text"], "log")
    assert len(uploaded.waypoints) == len(route) - 1
    for w, it in zip(uploaded.waypoints, route[1:]):
        assert abs(w.latitude_deg - it.lat) < 2e-7 and abs(w.longitude_deg - it.lon) < 2e-7
    raw = sum(1 for _ in read_log(log_path, {"/raw/gcs"}))
    assert raw > 100
