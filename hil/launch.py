"""The core process, composed: a core on the simulated boat or on the boat's ports, with its recorder.

``python -m hil.launch core --spec FILE [--stats-json FILE] [--lifeline FD]`` is the process
``hil sim`` and ``hil run`` start (``hil.ui.launch.spawn_core``); ``hil run --headless`` runs
``run_core`` in its own process.  This module is where the layers meet: the core
(``hil.core``), the simulator (``hil.sim``) and the recorder (``hil.record.field_log``); the
core process's own rules (signals, lifeline, one core a socket) are ``hil.core.process``'s.

The simulated boat runs through ``hil.sim.headless.run_headless`` with no scripted operator (the
UI is the operator; the server polled before each tick's read, told after each tick), so the
interactive run records, injects faults and summarises exactly as the headless one does.

The boat's core opens its devices before anything else (the field log, the drivers): a device
another process holds (another core, on another socket) is one line naming it and exit 2, with
nothing commanded; at the end it closes them after the core's own close (the servo's 0 V).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from drivers.can_link import ReconnectingCanBus
from drivers.transports import ByteSource, Reconnecting
from hil.core.config import DEFAULT_MISSION, Config, ConfigError
from hil.core.config import load_config as load_boat_config
from hil.core.configuration import parse_overrides, with_values
from hil.core.gcs import build_vehicle, gcs_settings
from hil.core.ports import build_core, kept_zero_file, open_boat_ports
from hil.core.recording import log_failed_text
from hil.core.process import (
    ChartWatch,
    CoreLog,
    KillSwitchWatch,
    Lifetime,
    PortWatch,
    StallWatch,
    already_running,
    process_stats,
    run_boat,
    running_core,
    write_stats,
)
from hil.core.runtime import build_geofence
from hil.core.server import CoreServer, SocketInUse
from hil.record.field_log import LogWriter, default_log_path
from hil.sim.config import load_config
from hil.sim.faults import parse_injections
from supervisor.mission import MissionError, load_plan
from supervisor.modes import parse_mode_spec

BoatDevices = tuple[ByteSource, ByteSource, ReconnectingCanBus]  # open_boat_ports: gps, gyro, can


def run_core(spec: dict[str, Any], stats_path: Path | None = None, lifeline_fd: int | None = None,
             note: str | None = None) -> int:
    """The core's loop on the wall clock, serving the UI socket, until it is told to stop
    (``hil.core.process.Lifetime``) or the duration ends; exit 2 when a core already serves the socket
    or another process holds one of the boat's devices.
    ``note``: a line for stderr once the checks have passed (the socket, the config, the boat's devices:
    a refusal is its one line alone), saying why the core runs headless."""
    sock = Path(spec["socket"])
    hello = running_core(sock)
    if hello is not None:
        print(already_running(hello, sock), file=sys.stderr)
        return 2
    sim = spec["kind"] == "sim"
    config_path = Path(spec["config"]) if spec.get("config") else None
    # The boat's config has no simulator sections (configs/boat.toml); the simulation's adds them.
    sim_cfg = load_config(config_path) if sim else None
    overrides = parse_overrides(list(spec.get("overrides") or [])) if spec.get("overrides") else None
    if sim_cfg is not None and overrides:  # (checked by the command line before the core was started)
        sim_cfg = with_values(sim_cfg, overrides, "--set")
    cfg: Config = sim_cfg if sim_cfg is not None else load_boat_config(config_path, Config)
    mission = load_plan(Path(spec["mission"]) if spec.get("mission") else DEFAULT_MISSION)
    injections = parse_injections(list(spec.get("inject") or []))
    gcs = gcs_settings(cfg, list(spec.get("gcs") or []))  # checked before anything opens
    devices = None if sim else open_boat_ports(cfg)
    if devices is not None:  # before the log and the drivers: nothing is recorded or commanded on refusal
        held = device_in_use(devices)
        if held is not None:
            close_devices(devices)
            print(held, file=sys.stderr)
            return 2
    if note is not None:
        print(note, file=sys.stderr)
    say = CoreLog()  # the core's log: each line with the core's t and the UTC time of day
    log = None
    if not spec.get("no_log"):
        log = LogWriter(Path(spec["log"]) if spec.get("log") else default_log_path(), backpressure=False)
        if log.error is not None:
            say(f"hil: {log.error}; the run goes on WITHOUT a field log")
    harness = None
    if sim_cfg is not None:
        seed = spec["seed"] if spec.get("seed") is not None else sim_cfg.scenario.seed
        sea = spec["sea_state"] if spec.get("sea_state") is not None else sim_cfg.scenario.sea_state
        if spec.get("wire"):
            from hil.sim import wire

            harness, _devices, _ = wire.build_wire_harness(
                sim_cfg, mission, sea, seed, link_dir=Path(spec["link_dir"]) if spec.get("link_dir") else None, log=log)
        else:
            from hil.sim.harness import build_sim_core

            harness = build_sim_core(sim_cfg, mission, sea, seed, log=log)
        core = harness.core
    else:
        assert devices is not None
        projection = mission.projection()
        gps, gyro, bus = devices
        # (a ReconnectingCanBus is python-can's bus as the drivers use it: recv, send, shutdown)
        core = build_core(cfg, mission.to_local(projection), projection, gps, gyro, bus,  # type: ignore[arg-type]
                          log=log, geofence=build_geofence(cfg, mission, projection),
                          zero_file=kept_zero_file(cfg), say=say)  # the encoders' zero, kept across restarts
    say.t_source = lambda: core.state.t
    core.on_log_error = lambda t, error: say(f"core: {log_failed_text(error)}")
    if spec.get("mode"):
        try:
            core.post_event("mode", parse_mode_spec(spec["mode"]))
        except Exception as exc:  # noqa: BLE001 - reported, the run goes on in the default mode
            say(f"hil: --mode {spec['mode']!r} not applied: {exc}")
    vehicle = build_vehicle(core, gcs, mission, log=log, say=say)
    server = CoreServer(core, sock, kind=spec["kind"], rate_hz=cfg.loop.rate_hz,
                        publish_every=max(1, round(cfg.loop.rate_hz / 20.0)))
    hooks = [server.poll] + ([vehicle.poll] if vehicle is not None else [])
    after_tick: list[Callable[[float], None]] = [server.after_update, ChartWatch(core, say), PortWatch(core, say),
                                                 StallWatch(core, say), KillSwitchWatch(core, say)]
    if vehicle is not None:
        after_tick.append(vehicle.after_tick)
    lifetime = Lifetime(spec["kind"], lifeline_fd if sim else None)
    lifetime.install(say)
    duration = float(spec["duration"]) if spec.get("duration") else math.inf
    try:
        server.start()
    except SocketInUse:  # a core started between the check above and here
        print(already_running(running_core(sock) or {}, sock), file=sys.stderr)
        if harness is not None:
            harness.close()
        else:
            core.close()
        if devices is not None:
            close_devices(devices)
        if vehicle is not None:
            vehicle.close()
        if log is not None:
            log.close()
        return 2
    say(f"core: serving {server.path} (pid {os.getpid()}, {spec['kind']}, {cfg.loop.rate_hz:g} Hz)")
    try:
        if sim_cfg is not None:
            from hil.sim.headless import run_headless

            summary = run_headless(
                sim_cfg, mission, seed=seed, sea_state=sea, duration_s=duration, realtime=True, harness=harness, log=log,
                command=spec.get("command", "hil sim"), injections=injections, scripted_operator=False,
                hooks=hooks, after_tick=after_tick,
                stop=lambda: lifetime.stop_requested(core.state.t), stop_when_done=False)
        else:
            summary = run_boat(cfg, mission, core, log, duration, lifetime.stop_requested,
                               spec.get("command", "hil run"), hooks, after_tick, say=say)
    finally:
        if devices is not None:  # after run_boat's core.close(): the servo's 0 V went out first
            close_devices(devices)
        server.close(f"core stopped: {lifetime.reason}" if lifetime.reason else "core stopped")
        if vehicle is not None:
            vehicle.close()
    stats = process_stats(summary, server, cfg.loop.rate_hz, time.process_time())
    if vehicle is not None:
        stats["gcs"] = vehicle.summary()
    why = f" ({lifetime.reason})" if lifetime.reason else ""
    say(f"core: stopped{why} after {stats['ticks']} ticks; lateness median {stats['lateness_us']['median']} us, "
        f"p99 {stats['lateness_us']['p99']} us, max {stats['lateness_us']['max']} us; final state "
        f"{stats['final_state']}; field log {stats['log_path']}"
        + (f" FAILED at t={stats['log_events'][0]['t']:.2f} s: {stats['log_events'][0]['error']}"
           if stats["log_events"] else ""))
    if stats_path is not None:
        write_stats(stats_path, stats)
    return 0


def device_in_use(devices: BoatDevices) -> str | None:
    """Open the boat's devices; the one line for the first that another process holds, else None."""
    for role, device in zip(("gps", "gyro", "can"), devices):
        if isinstance(device, Reconnecting) and not device.open() and device.in_use:
            return f"hil: {device.name} ({role}) is in use by another process: is another core running on it?"
    return None


def close_devices(devices: BoatDevices) -> None:
    """Close the boat's transports (the CAN bus's shuts python-can's bus down properly); never raises."""
    for device in devices:
        closer = getattr(device, "close", None)
        if callable(closer):
            closer()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.launch")
    sub = p.add_subparsers(dest="what", required=True)
    c = sub.add_parser("core", help="the core process (started by hil sim / hil run)")
    c.add_argument("--spec", type=Path, required=True)
    c.add_argument("--stats-json", type=Path, default=None)
    c.add_argument("--lifeline", type=int, default=None, help="read end of the UI's pipe (simulation)")
    a = p.parse_args(argv)
    spec = json.loads(a.spec.read_text(encoding="utf-8"))
    try:
        a.spec.unlink()
    except OSError:
        pass
    try:
        return run_core(spec, a.stats_json, a.lifeline)
    except (ConfigError, MissionError) as exc:  # a user error: one line in core.out, no traceback
        print(f"hil: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
