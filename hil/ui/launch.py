"""Process launcher for the cockpit: the core in its own process, the Textual UI as its client.

* ``main_sim(args)``: ``hil sim`` (not headless): the core against the simulated boat on the wall
  clock at the loop rate, in a child process serving ``--socket``; the UI in this process.
* ``main_run(args)``: ``hil run --config FILE``: the same on the boat's configured ports.
* ``main_ui(args)``: ``hil ui``: a UI attached to a core that is already running.
* ``main_estop(args)``: ``hil estop``: a remote e-stop over the socket (exit 0 once the core is
  in Recovery or Safe).
* ``main_replay_ui(args)``: ``hil replay LOG`` (not headless): the same screens fed from a log.

The core process is ``python -m hil.ui.launch core --spec FILE``: it owns the loop and safety;
the UI quitting stops it (SIGTERM: the actuators to 0 V, the ports closed, the log closed), the
UI dying or freezing does not (its heartbeat stops and the operator-presence failsafe acts).
Its output goes to ``core.out`` beside the socket, since the UI owns the terminal.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from hil.ui.protocol import DEFAULT_SOCKET, prepare_socket_dir

CORE_START_TIMEOUT_S = 60.0


# ---------------------------------------------------------------- the core process
def core_spec(args: argparse.Namespace, kind: str) -> dict[str, Any]:
    """What the core process needs from the command line, as JSON-able data."""
    def p(name: str) -> str | None:
        v = getattr(args, name, None)
        return None if v is None else str(v)

    return {
        "kind": kind, "config": p("config"), "mission": p("mission"), "seed": getattr(args, "seed", None),
        "sea_state": getattr(args, "sea_state", None), "duration": getattr(args, "duration", None),
        "wire": bool(getattr(args, "wire", False)), "link_dir": p("link_dir"), "mode": getattr(args, "mode", None),
        "log": p("log"), "no_log": bool(getattr(args, "no_log", False)), "inject": list(getattr(args, "inject", []) or []),
        "socket": str(socket_path(args)), "command": " ".join(["hil", *sys.argv[1:]]) if sys.argv else f"hil {kind}",
    }


def socket_path(args: argparse.Namespace) -> Path:
    return Path(getattr(args, "socket", None) or DEFAULT_SOCKET)


def run_core(spec: dict[str, Any], stats_path: Path | None = None, ready: Any = None) -> int:
    """The core's loop on the wall clock, serving the UI socket, until SIGTERM/SIGINT or the duration.

    The simulated boat runs through ``hil.simulate.run_headless`` (no scripted operator: the UI is
    the operator; the server polled before each tick's read, told after each tick), so the
    interactive run records, injects faults and summarises exactly as the headless one does."""
    from hil.config_schema import DEFAULT_MISSION, load_config
    from hil.faults import parse_injections
    from hil.field_log import LogWriter, default_log_path
    from hil.ui.server import CoreServer
    from supervisor.mission import load_plan
    from supervisor.modes import parse_mode_spec

    cfg = load_config(Path(spec["config"]) if spec.get("config") else None)
    mission = load_plan(Path(spec["mission"]) if spec.get("mission") else DEFAULT_MISSION)
    sim = spec["kind"] == "sim"
    seed = spec["seed"] if spec.get("seed") is not None else cfg.scenario.seed
    sea = spec["sea_state"] if spec.get("sea_state") is not None else cfg.scenario.sea_state
    injections = parse_injections(list(spec.get("inject") or []))
    log = None
    if not spec.get("no_log"):
        log = LogWriter(Path(spec["log"]) if spec.get("log") else default_log_path(), backpressure=False)
        if log.error is not None:
            print(f"hil: {log.error}; the run goes on WITHOUT a field log", file=sys.stderr, flush=True)
    harness = None
    if sim:
        if spec.get("wire"):
            from hil import wire

            harness, _devices, _ = wire.build_wire_harness(
                cfg, mission, sea, seed, link_dir=Path(spec["link_dir"]) if spec.get("link_dir") else None, log=log)
        else:
            from hil.runtime import build_sim_core

            harness = build_sim_core(cfg, mission, sea, seed, log=log)
        core = harness.core
    else:
        from hil.runtime import build_core, build_geofence
        from hil.wire import open_boat_ports

        projection = mission.projection()
        gps, gyro, bus = open_boat_ports(cfg)
        core = build_core(cfg, mission.to_local(projection), projection, gps, gyro, bus, log=log,
                          geofence=build_geofence(cfg, mission, projection))
    if spec.get("mode"):
        try:
            core.post_event("mode", parse_mode_spec(spec["mode"]))
        except Exception as exc:  # noqa: BLE001 - reported, the run goes on in the default mode
            print(f"hil: --mode {spec['mode']!r} not applied: {exc}", file=sys.stderr, flush=True)
    server = CoreServer(core, Path(spec["socket"]), kind=spec["kind"], rate_hz=cfg.loop.rate_hz,
                        publish_every=max(1, round(cfg.loop.rate_hz / 20.0)))
    stop = {"flag": False}

    def _stop(signum: int, frame: object) -> None:
        stop["flag"] = True

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    duration = float(spec["duration"]) if spec.get("duration") else math.inf
    server.start()
    print(f"core: serving {server.path} (pid {os.getpid()}, {spec['kind']}, {cfg.loop.rate_hz:g} Hz)", flush=True)
    if ready is not None:
        ready()
    try:
        if harness is not None:
            from hil.simulate import run_headless

            summary = run_headless(
                cfg, mission, seed=seed, sea_state=sea, duration_s=duration, realtime=True, harness=harness, log=log,
                command=spec.get("command", "hil sim"), injections=injections, scripted_operator=False,
                hooks=[server.poll], after_tick=[server.after_update], stop=lambda: stop["flag"], stop_when_done=False)
        else:
            summary = _run_boat(cfg, mission, core, server, log, duration, lambda: stop["flag"], spec)
    finally:
        server.close()
    loop = summary["loop"]
    out = {
        "ticks": loop["ticks"], "rate_hz": cfg.loop.rate_hz, "wall_time_s": summary["wall_time_s"],
        "lateness_us": {"median": loop["lateness_us_median"], "p99": loop["lateness_us_p99"],
                        "max": loop["lateness_us_max"], "first_tick": loop["lateness_us_first_tick"]},
        "tick_cost_us": {"median": loop["tick_us_median"], "p99": loop["tick_us_p99"]},
        "final_state": summary["final_state"], "transitions": summary["events"], "failsafes": summary["failsafes"],
        "estops": server.estops, "server_errors": dict(server.errors), "server_internal_errors": server.internal_errors,
        "snapshots_sent": server.snapshots_sent, "log_path": summary["log_path"], "cpu_s": round(time.process_time(), 3),
    }
    print(f"core: stopped after {out['ticks']} ticks; lateness median {out['lateness_us']['median']} us, "
          f"p99 {out['lateness_us']['p99']} us, max {out['lateness_us']['max']} us; final state "
          f"{out['final_state']}; field log {out['log_path']}", flush=True)
    if stats_path is not None:
        stats_path.write_text(json.dumps(out, indent=1, default=str) + "\n", encoding="utf-8")
    return 0


def _run_boat(cfg: Any, mission: Any, core: Any, server: Any, log: Any, duration: float, stop: Any,
              spec: dict[str, Any]) -> dict[str, Any]:
    """The boat: the core on its real ports on the wall clock (no simulated world, no truth)."""
    from hil.loop import Loop, WallClock
    from hil.simulate import loop_summary, record_run_header

    if log is not None:
        record_run_header(log, cfg, mission, command=spec.get("command", "hil run"), seed=None, sea_state=None)

    def after(t: float) -> bool:
        server.after_update(t)
        return bool(stop())

    loop = Loop(cfg.loop.rate_hz, WallClock(), core)
    loop.on_lateness = core.set_lateness
    loop.before_read.append(server.poll)
    try:
        stats = loop.run(after, int(round(duration * cfg.loop.rate_hz)) if math.isfinite(duration) else 1 << 62)
    finally:
        core.close()
        log_status = log.close() if log is not None else None
    return {
        "loop": loop_summary(stats, cfg.loop.rate_hz),
        "wall_time_s": round(stats.wall_time_s, 3), "final_state": core.supervisor.chart.active,
        "events": core.transitions, "failsafes": core.failsafe_events,
        "log_path": log_status.path if log_status is not None else None,
    }


def spawn_core(spec: dict[str, Any], *, stats_path: Path | None = None, output: Path | None = None,
               timeout: float = CORE_START_TIMEOUT_S) -> tuple[subprocess.Popen[bytes], Path]:
    """Start the core process and wait until its socket accepts; (process, its output file)."""
    sock = Path(spec["socket"])
    prepare_socket_dir(sock)
    out_path = output or sock.with_name("core.out")
    spec_path = sock.with_name(f"core-spec-{os.getpid()}.json")
    spec_path.write_text(json.dumps(spec), encoding="utf-8")
    cmd = [sys.executable, "-m", "hil.ui.launch", "core", "--spec", str(spec_path)]
    if stats_path is not None:
        cmd += ["--stats-json", str(stats_path)]
    out = open(out_path, "wb")  # noqa: SIM115 - the child's; closed here once it has it
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)  # the terminal's signals are the UI's, not the core's
    finally:
        out.close()
    deadline = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            raise RuntimeError(f"the core exited ({proc.returncode}) before serving; see {out_path}:\n"
                               + out_path.read_text(errors="replace")[-2000:])
        if _serving(sock, proc.pid, out_path):
            return proc, out_path
        if time.monotonic() > deadline:
            stop_core(proc)
            raise RuntimeError(f"the core did not start serving {sock} within {timeout:.0f} s; see {out_path}")
        time.sleep(0.05)


def _serving(sock: Path, pid: int, out_path: Path) -> bool:
    try:
        text = out_path.read_text(errors="replace")
    except OSError:
        return False
    if f"(pid {pid}," not in text:
        return False  # an older core's socket, or not bound yet
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(str(sock))
        return True
    except OSError:
        return False
    finally:
        s.close()


def stop_core(proc: subprocess.Popen[bytes], timeout: float = 15.0) -> int:
    """SIGTERM (the core makes the actuators safe and closes its log), SIGKILL if it hangs."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


# ---------------------------------------------------------------- entry points
def _run_app(app: Any) -> int:
    app.run()
    return int(app.return_code or 0)


def _main_with_core(args: argparse.Namespace, kind: str) -> int:
    from hil.ui.app import CockpitApp, LiveSource

    spec = core_spec(args, kind)
    try:
        proc, out_path = spawn_core(spec)
    except RuntimeError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    code = 0
    try:
        code = _run_app(CockpitApp(LiveSource(Path(spec["socket"]))))
    finally:
        stop_core(proc)
        tail = out_path.read_text(errors="replace").strip().splitlines()
        for line in tail[-3:]:
            print(line)
    return code


def main_sim(args: argparse.Namespace) -> int:
    return _main_with_core(args, "sim")


def main_run(args: argparse.Namespace) -> int:
    if getattr(args, "headless", False):  # the core alone on this terminal; attach with `hil ui`
        return run_core(core_spec(args, "boat"))
    return _main_with_core(args, "boat")


def main_ui(args: argparse.Namespace) -> int:
    from hil.ui.app import CockpitApp, LiveSource

    return _run_app(CockpitApp(LiveSource(socket_path(args))))


def main_estop(args: argparse.Namespace) -> int:
    """A remote e-stop: send it, wait (5 s at most) for the core to say it acted."""
    from hil.ui.client import SyncClient

    path = socket_path(args)
    try:
        c = SyncClient(path, role="estop")
    except OSError as exc:
        print(f"hil: no core at {path} ({exc.strerror or exc})", file=sys.stderr)
        return 2
    try:
        c.event("estop", id="estop", pressed_mono_ns=time.monotonic_ns())
        msg = c.wait_for(lambda m: m["type"] == "estop", 5.0)
    except (OSError, TimeoutError, ConnectionError) as exc:
        print(f"hil: e-stop sent, no confirmation from the core ({exc})", file=sys.stderr)
        return 1
    finally:
        c.close()
    state = msg.get("state")
    print(f"e-stop: core in {str(state).upper()} (was {str(msg.get('state_before')).upper()})")
    return 0 if state in ("Recovery", "Safe") else 1


def main_replay_ui(args: argparse.Namespace) -> int:
    from hil.ui.app import CockpitApp
    from hil.ui.replay_source import ReplaySource

    src = ReplaySource(Path(args.log_file), speed=getattr(args, "speed", None) or 1.0)
    return _run_app(CockpitApp(src))


def _main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.ui.launch")
    sub = p.add_subparsers(dest="what", required=True)
    c = sub.add_parser("core", help="the core process (started by hil sim / hil run)")
    c.add_argument("--spec", type=Path, required=True)
    c.add_argument("--stats-json", type=Path, default=None)
    a = p.parse_args(argv)
    spec = json.loads(a.spec.read_text(encoding="utf-8"))
    try:
        a.spec.unlink()
    except OSError:
        pass
    return run_core(spec, a.stats_json)


if __name__ == "__main__":
    raise SystemExit(_main())
