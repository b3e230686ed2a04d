"""The core as a MAVLink vehicle: what telemetry costs a tick, how fast a termination acts, how long
a mission takes to upload (``hil.core.gcs``).

``python -m hil.bench.gcs [--seconds S] [--trials N]`` measures, on the simulated boat with a
pymavlink ground station on loopback UDP:

* the vehicle's cost per tick (its poll before the read plus its answers, status texts, telemetry
  and sends after the update), median / p99 / max, and its share of the 10 ms tick; once with the
  default telemetry, once while a ground station downloads the whole parameter list;
* a termination (MAV_CMD_DO_FLIGHTTERMINATION) sent at a random moment in Tracking: the ticks
  from the tick that reads it to the core in Recovery (lockstep), and on the wall clock the time
  from the ground station's send to its STATUSTEXT saying Recovery (a round trip);
* the upload of a 100-waypoint mission on the wall clock at 100 Hz, over UDP and over a simulated
  57 600 baud telemetry radio (a pseudo-terminal as the vehicle's serial link, signed, relayed to
  the ground station at 5 760 bytes/s each way, as a SiK radio's air rate allows).
"""

from __future__ import annotations

import argparse
import math
import os
import random
import select
import socket
import statistics
import threading
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: E402

from hil.core.config import DEFAULT_MISSION  # noqa: E402
from hil.core.configuration import with_values  # noqa: E402
from hil.core.gcs import build_vehicle, gcs_settings, write_key  # noqa: E402
from hil.core.gcs.links import signing_key  # noqa: E402
from hil.core.gcs.missions import Item  # noqa: E402
from hil.core.loop import percentile  # noqa: E402
from hil.sim.config import load_config  # noqa: E402
from hil.sim.harness import build_sim_core  # noqa: E402
from hil.sim.headless import run_headless  # noqa: E402
from supervisor.mission import load_plan  # noqa: E402

DT = 0.01
RADIO_BYTES_PER_S = 5760.0


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _cfg(**overrides: Any) -> Any:
    return with_values(load_config(), {"ports.gcs.links": [], **overrides}, "bench")


def _gcs(port: int, key: bytes | None = None) -> Any:
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190,
                                      dialect="ardupilotmega")
    if key is not None:
        conn.setup_signing(key, sign_outgoing=True)
    return conn


def _heartbeat(conn: Any) -> None:
    conn.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def _drain(conn: Any) -> list[Any]:
    out = []
    while (m := conn.recv_match(blocking=False)) is not None:
        out.append(m)
    return out


class _Lockstep:
    """The simulated core with a vehicle on udpin, ticked here; each tick's vehicle cost kept."""

    def __init__(self, seed: int = 1) -> None:
        cfg = _cfg()
        mission = load_plan(DEFAULT_MISSION)
        self.harness = build_sim_core(cfg, mission, 1, seed)
        self.core = self.harness.core
        self.port = _free_port()
        self.vehicle = build_vehicle(self.core, gcs_settings(cfg, [f"udpin:127.0.0.1:{self.port}"]), mission,
                                     say=lambda line: None)
        self.gcs = _gcs(self.port)
        self.k = 0
        self.cost_us: list[float] = []

    def tick(self) -> None:
        t = self.k * DT
        core, v = self.core, self.vehicle
        self.harness.advance_to(t)
        c0 = time.perf_counter_ns()
        v.poll(t)
        c1 = time.perf_counter_ns()
        core.read(t, DT)
        core.update(t, DT)
        core.write(t, DT)
        c2 = time.perf_counter_ns()
        v.after_tick(t)
        c3 = time.perf_counter_ns()
        self.cost_us.append(((c1 - c0) + (c3 - c2)) / 1000.0)
        self.k += 1

    def run(self, seconds: float) -> None:
        for _ in range(int(round(seconds / DT))):
            if self.k % 100 == 0:
                _heartbeat(self.gcs)
                _drain(self.gcs)
            self.tick()

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(1, 1, cmd, 0, *p)

    def to_tracking(self) -> None:
        self.run(1.0)
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.run(7.0)
        self.command(M.MAV_CMD_MISSION_START)
        self.run(13.0)

    def close(self) -> None:
        self.vehicle.close()
        self.harness.close()
        self.gcs.close()


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": round(statistics.median(values), 1), "p99": round(percentile(values, 99.0), 1),
            "max": round(max(values), 1)}


def tick_cost(seconds: float) -> dict[str, Any]:
    rig = _Lockstep()
    try:
        rig.to_tracking()
        rig.cost_us.clear()
        rig.run(seconds)
        telemetry = _stats(rig.cost_us)
        rig.cost_us.clear()
        rig.gcs.mav.param_request_list_send(1, 1)
        rig.run(2.0)
        params = _stats(rig.cost_us)
    finally:
        rig.close()
    return {"telemetry": telemetry, "param_list": params}


def termination_ticks(trials: int) -> list[int]:
    rng = random.Random(7)
    out = []
    for trial in range(trials):
        rig = _Lockstep(seed=trial + 1)
        try:
            rig.to_tracking()
            for _ in range(rng.randrange(0, 200)):
                rig.tick()
            rig.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
            read_at = rig.k  # the next tick's poll reads it (loopback UDP has delivered it)
            while rig.core.supervisor.chart.active not in ("Recovery", "Safe"):
                rig.tick()
            out.append(rig.k - 1 - read_at)
        finally:
            rig.close()
    return out


# ---------------------------------------------------------------- the wall clock
class _RealtimeCore:
    """The simulated core on the wall clock in a thread, its vehicle on ``link``."""

    def __init__(self, link: str, key_file: str | None = None) -> None:
        over = {"ports.gcs.signing_key_file": key_file} if key_file else {}
        cfg = _cfg(**over)
        self.mission = load_plan(DEFAULT_MISSION)
        self.harness = build_sim_core(cfg, self.mission, 1, 1)
        self.vehicle = build_vehicle(self.harness.core, gcs_settings(cfg, [link]), self.mission,
                                     say=lambda line: None)
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        run_headless(load_config(), self.mission, seed=1, sea_state=1, duration_s=math.inf, realtime=True,
                     harness=self.harness, scripted_operator=False, hooks=[self.vehicle.poll],
                     after_tick=[self.vehicle.after_tick], stop=lambda: self._stop, stop_when_done=False)

    def __enter__(self) -> _RealtimeCore:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop = True
        self.thread.join(timeout=10)
        self.vehicle.close()


def _route(n: int) -> list[Item]:
    """n waypoints on a 60 m grid east of the default mission's start, home first."""
    m = load_plan(DEFAULT_MISSION)
    lat0, lon0 = m.waypoints[0].latitude_deg, m.waypoints[0].longitude_deg
    items = [Item(0, 16, 0, (0.0, 0.0, 0.0, 0.0), lat0, lon0)]
    for k in range(n):
        row, col = divmod(k, 10)
        lat = lat0 + row * 60.0 / 111_320.0
        lon = lon0 + (col if row % 2 == 0 else 9 - col) * 60.0 / (111_320.0 * math.cos(math.radians(lat0)))
        items.append(Item(k + 1, 16, 3, (0.0, 6.0, 0.0, 0.0), lat, lon))
    return items


def upload_seconds(conn: Any, items: list[Item], timeout_s: float = 120.0) -> float:
    """The ground station's side of an upload; the time from MISSION_COUNT to MISSION_ACK accepted."""
    _drain(conn)
    t0 = time.monotonic()
    conn.mav.mission_count_send(1, 1, len(items), 0)
    while time.monotonic() - t0 < timeout_s:
        m = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=0.5)
        if m is None:
            continue
        if m.get_type() == "MISSION_ACK":
            if m.type != M.MAV_MISSION_ACCEPTED:
                raise RuntimeError(f"upload refused: MISSION_ACK {m.type}")
            return time.monotonic() - t0
        it = items[m.seq]
        conn.mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, 0, 1, *it.params, int(round(it.lat * 1e7)),
                                       int(round(it.lon * 1e7)), 0.0, 0)
    raise RuntimeError("upload timed out")


def _wait_heard(conn: Any, timeout_s: float = 10.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        _heartbeat(conn)
        if conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5) is not None:
            return
    raise RuntimeError("the vehicle never answered")


def udp_upload_and_termination(n: int, repeats: int) -> dict[str, Any]:
    port = _free_port()
    items = _route(n)
    with _RealtimeCore(f"udpin:127.0.0.1:{port}") as rt:
        conn = _gcs(port)
        _wait_heard(conn)
        uploads = [upload_seconds(conn, items) for _ in range(repeats)]
        # Termination round trip: arm, start, then terminate and wait for the STATUSTEXT.
        for cmd, wait in ((M.MAV_CMD_COMPONENT_ARM_DISARM, 7.0), (M.MAV_CMD_MISSION_START, 3.0)):
            _heartbeat(conn)  # a command needs the ground station present
            conn.mav.command_long_send(1, 1, cmd, 0, 1 if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM else 0, 0, 0, 0, 0, 0, 0)
            t_end = time.monotonic() + wait
            while time.monotonic() < t_end:
                _heartbeat(conn)
                time.sleep(0.5)
        _drain(conn)
        state = rt.harness.core.supervisor.chart.active
        t0 = time.monotonic_ns()
        conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_FLIGHTTERMINATION, 0, 1, 0, 0, 0, 0, 0, 0)
        round_trip_ms = None
        while time.monotonic_ns() - t0 < 2e9:
            m = conn.recv_match(type="STATUSTEXT", blocking=True, timeout=0.2)
            if m is not None and "Recovery" in m.text:
                round_trip_ms = (time.monotonic_ns() - t0) / 1e6
                break
        conn.close()
    return {"uploads_s": uploads, "termination_round_trip_ms": round_trip_ms, "state_before": state}


class _Radio:
    """A SiK-like radio: the vehicle's serial port (a pseudo-terminal) relayed to a ground station's
    UDP socket, each direction paced at ``bytes_per_s``."""

    def __init__(self, bytes_per_s: float) -> None:
        self.rate = bytes_per_s
        self.master, slave = os.openpty()
        self.device = os.ttyname(slave)
        self._slave = slave
        import termios
        import tty

        tty.setraw(slave)
        attrs = termios.tcgetattr(slave)
        attrs[3] &= ~termios.ECHO
        termios.tcsetattr(slave, termios.TCSANOW, attrs)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.peer: tuple[str, int] | None = None
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        to_gcs: list[tuple[float, bytes]] = []
        to_boat: list[tuple[float, bytes]] = []
        free = {"gcs": 0.0, "boat": 0.0}

        def pace(queue: list[tuple[float, bytes]], side: str, data: bytes) -> None:
            start = max(time.monotonic(), free[side])
            free[side] = start + len(data) / self.rate
            queue.append((free[side], data))

        readable: list[int | socket.socket] = [self.master, self.sock]
        while not self._stop:
            r, _, _ = select.select(readable, [], [], 0.002)
            if self.master in r:
                pace(to_gcs, "gcs", os.read(self.master, 4096))
            if self.sock in r:
                data, self.peer = self.sock.recvfrom(65535)
                pace(to_boat, "boat", data)
            now = time.monotonic()
            while to_gcs and to_gcs[0][0] <= now:
                data = to_gcs.pop(0)[1]
                if self.peer is not None:
                    self.sock.sendto(data, self.peer)
            while to_boat and to_boat[0][0] <= now:
                os.write(self.master, to_boat.pop(0)[1])

    def close(self) -> None:
        self._stop = True
        self.thread.join(timeout=2)
        os.close(self.master)
        os.close(self._slave)
        self.sock.close()


def radio_upload(n: int, repeats: int, key_dir: Path) -> dict[str, Any]:
    key_file = key_dir / "bench-gcs.key"
    if key_file.exists():
        key_file.unlink()
    passphrase = write_key(key_file)
    radio = _Radio(RADIO_BYTES_PER_S)
    items = _route(n)
    try:
        with _RealtimeCore(f"serial:{radio.device}:57600", key_file=str(key_file)):
            conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{radio.port}", source_system=255,
                                              source_component=190, dialect="ardupilotmega")
            conn.setup_signing(signing_key(passphrase), sign_outgoing=True)
            _wait_heard(conn, 20.0)
            uploads = [upload_seconds(conn, items) for _ in range(repeats)]
            conn.close()
    finally:
        radio.close()
        key_file.unlink(missing_ok=True)
    return {"uploads_s": uploads}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.bench.gcs", description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=60.0, help="simulated seconds of telemetry for the tick cost")
    p.add_argument("--trials", type=int, default=10, help="terminations at random moments")
    p.add_argument("--waypoints", type=int, default=100)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    import tempfile

    cost = tick_cost(a.seconds)
    ticks = termination_ticks(a.trials)
    udp = udp_upload_and_termination(a.waypoints, a.repeats)
    with tempfile.TemporaryDirectory() as d:
        radio = radio_upload(a.waypoints, a.repeats, Path(d))
    tick_us = DT * 1e6
    t, pl = cost["telemetry"], cost["param_list"]
    print("| measure | median | p99 | max |")
    print("|---|---|---|---|")
    print(f"| vehicle cost per tick, telemetry (us) | {t['median']} | {t['p99']} | {t['max']} |")
    print(f"| its share of the 10 ms tick | {t['median'] / tick_us:.2%} | {t['p99'] / tick_us:.2%} | "
          f"{t['max'] / tick_us:.2%} |")
    print(f"| vehicle cost per tick, parameter list streaming (us) | {pl['median']} | {pl['p99']} | {pl['max']} |")
    print()
    print(f"Termination to Recovery, lockstep, {a.trials} random moments in Tracking: "
          f"{min(ticks)}-{max(ticks)} ticks after the tick that reads it (0 = the same tick).")
    rt = udp["termination_round_trip_ms"]
    print(f"Termination on the wall clock at 100 Hz over UDP, from the ground station's send to its "
          f"STATUSTEXT saying Recovery (a round trip, from {udp['state_before']}): "
          f"{'not seen' if rt is None else f'{rt:.1f} ms'}.")
    print()
    print(f"Mission upload of {a.waypoints} waypoints ({a.waypoints + 1} items with home) on the wall clock at 100 Hz:")
    print(f"- UDP (loopback): {', '.join(f'{s:.2f}' for s in udp['uploads_s'])} s")
    print(f"- a simulated 57 600 baud radio ({RADIO_BYTES_PER_S:.0f} B/s each way, signed): "
          f"{', '.join(f'{s:.2f}' for s in radio['uploads_s'])} s")
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("gcs", main))
