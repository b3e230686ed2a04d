"""The ``hil`` command line.

    hil sim --headless [--config FILE] [--mission FILE] [--seed N] [--sea-state 0..4]
                       [--duration SECONDS] [--summary-json FILE] [--realtime]
    hil sim --headless [...] [--mode SPEC] [--inject KIND@T[+DURATION]]...   (supervisor.modes, hil.sim.faults)
    hil sim [...]                  the core in its own process and the terminal UI (hil.ui)
    hil sim --wire [--headless] [--link-dir DIR] [--devices-only] [...]   (hil.sim.wire)
    hil run --config FILE          the boat: the core on the real ports, and the UI (hil.ui)
    hil run --config FILE --headless   the boat's core alone on this terminal (attach a UI with hil ui)
    hil ui [--socket PATH]         attach a UI to a running core      hil estop [--socket PATH]
    hil stop [--socket PATH]       end the running core (actuators to 0 V, ports and field log closed)
    hil replay LOG [--headless] [--summary-json FILE] [--speed X] [--config FILE]   (hil.record.replay)
    hil report LOG -o DIR          (hil.record.report)       hil export LOG --csv DIR   (hil.record.export)
    hil bench observers [...]      (hil.bench.observers)
    hil check-nmea LOG [--chk CHK] [--json FILE]    (hil.record.check_nmea)
    hil sim|run [...] --gcs URL    ground stations over MAVLink 2 (hil.core.gcs); hil sim --headless --operator gcs
    hil gcs-key FILE               a MAVLink 2 signing passphrase for ports.gcs.signing_key_file
    hil reproduce [chapter2|chapter3|chapter4|all] -o DIR [--quick]   (hil.reproduce.command)
    hil sim [...] --set KEY=VALUE  override a config field (repeatable; hil.core.configuration.parse_overrides)
    hil missions generate KIND [...] -o FILE.plan   (hil.sim.missions_gen)
    hil sweep [...] -o DIR         many headless runs on a Dask cluster (hil.sweep, docs/sweeps.md)

Every run writes a field log (MCAP, ``hil.record.field_log``) to logs/<UTC start>.mcap, or ``--log FILE``;
``--no-log`` turns it off.

Exit codes: 0 the mission completed; 1 it did not (or ended in Recovery/Safe);
2 bad input (config, mission, arguments), with one line on stderr naming the
file and the field or line, and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import re
import os
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from hil.core.config import DEFAULT_MISSION, ConfigError
from hil.core.configuration import parse_overrides, with_values
from hil.sim.config import SEED_RANGE, load_config
from supervisor.mission import MissionError, load_plan

if TYPE_CHECKING:
    from hil.record.field_log import LogStatus

EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse prints usage + exits 2; keep it to one line
        print(f"hil: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


_NEGATIVE_NUMBER_LIST = re.compile(r"-\d*\.?\d+(,[-+]?\d*\.?\d+)+")


def _seed(text: str) -> int:
    """A simulation's seed: a whole number in ``SEED_RANGE``."""
    try:
        seed = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if not SEED_RANGE[0] <= seed <= SEED_RANGE[1]:
        raise argparse.ArgumentTypeError(f"{seed} is outside {SEED_RANGE[0]}..{SEED_RANGE[1]}")
    return seed


def _joined_number_lists(argv: list[str]) -> list[str]:
    """``--origin -33.9,18.4`` as ``--origin=-33.9,18.4``: argparse reads a value that starts with
    "-" as an option unless it is one negative number, and no option's name starts with a digit."""
    out: list[str] = []
    for token in argv:
        if (out and out[-1].startswith("--") and "=" not in out[-1]
                and _NEGATIVE_NUMBER_LIST.fullmatch(token)):
            out[-1] = f"{out[-1]}={token}"
        else:
            out.append(token)
    return out


def _parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    p = _Parser(prog="hil", description="Hardware-in-the-loop stack for the autonomous 16-ft boat.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sim = sub.add_parser("sim", help="run the simulated boat")
    sim.add_argument("--headless", action="store_true", help="no UI: run the mission and print a summary")
    sim.add_argument("--config", type=Path, default=None, help="TOML config (default configs/default.toml)")
    sim.add_argument("--mission", type=Path, default=None, help="QGroundControl .plan (default configs/missions/default.plan)")
    sim.add_argument("--seed", type=_seed, default=None, help=f"0..{SEED_RANGE[1]} (default scenario.seed)")
    sim.add_argument("--sea-state", type=int, choices=range(0, 5), default=None, metavar="0..4")
    sim.add_argument("--duration", type=float, default=None, metavar="SECONDS",
                     help="stop after this long (default: when the mission ends, under a ceiling of 3x the planned path's time)")
    sim.add_argument("--summary-json", type=Path, default=None, metavar="FILE")
    sim.add_argument("--realtime", action="store_true", help="run on the wall clock instead of lockstep time")
    sim.add_argument(
        "--wire", action="store_true",
        help="real time, the devices on pseudo-terminals / SLCAN / UDP, read through the boat's own drivers",
    )
    sim.add_argument("--link-dir", type=Path, default=None, metavar="DIR",
                     help="with --wire: where the stable device names (gps, gyro, can) are made")
    sim.add_argument("--devices-only", action="store_true",
                     help="with --wire: serve the simulated devices only; another program reads them")
    sim.add_argument("--mode", default=None, metavar="SPEC",
                     help="the control mode the operator starts, NAME[:key=value,...] (supervisor.modes), "
                          "e.g. point_to_point:throttle_deg=20,steering_deg=-10 (default tracking)")
    sim.add_argument("--inject", action="append", default=[], metavar="KIND@T[+DURATION]",
                     help="inject a fault at T s for DURATION s (repeatable; hil.sim.faults lists the kinds)")
    sim.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                     help="override a config field (repeatable), checked as in the file, e.g. scenario.duration_s=60")
    sim.add_argument("--operator", choices=("script", "gcs"), default="script",
                     help="headless: who arms and starts the boat: the scripted operator, or a ground station (gcs)")
    _gcs_argument(sim)
    _socket_argument(sim)
    _log_arguments(sim)
    run = sub.add_parser("run", help="the boat: the core on the configured ports, and the terminal UI")
    run.add_argument("--config", type=Path, required=True, help="the boat's TOML config")
    run.add_argument("--mission", type=Path, default=None, help="QGroundControl .plan")
    run.add_argument("--headless", action="store_true", help="no UI on this terminal (attach one with hil ui)")
    run.add_argument("--duration", type=float, default=None, metavar="SECONDS", help="stop after this long")
    _gcs_argument(run)
    _socket_argument(run)
    _log_arguments(run)
    ui = sub.add_parser("ui", help="attach the terminal UI to a running core")
    _socket_argument(ui)
    estop = sub.add_parser("estop", help="send an e-stop to a running core (a remote e-stop)")
    _socket_argument(estop)
    stop = sub.add_parser("stop", help="end the running core (SIGTERM: actuators to 0 V, ports and log closed)")
    _socket_argument(stop)
    key = sub.add_parser("gcs-key", help="make a MAVLink 2 signing passphrase file for ports.gcs.signing_key_file")
    key.add_argument("key_file", type=Path, metavar="FILE")
    rp = sub.add_parser("replay", help="replay a field log through the drivers, observers, supervisor, controllers")
    rp.add_argument("log_file", type=Path, metavar="LOG")
    rp.add_argument("--headless", action="store_true", help="no UI: replay and print a summary")
    rp.add_argument("--summary-json", type=Path, default=None, metavar="FILE")
    rp.add_argument("--speed", type=float, default=None, metavar="X", help="pace the replay at X times real time")
    rp.add_argument("--config", type=Path, default=None,
                    help="replace the recorded config (other gains: what they would have done on the same data)")
    rp.add_argument("--kind", choices=("nmea", "can", "dataflash", "tlog"), default=None,
                    help="a recording from another tool: its format (default: from its extension and content)")
    rp.add_argument("--nmea-pacing", choices=("auto", "prefix", "receiver", "rate"), default="auto",
                    help="NMEA capture: pace by the logger's prefix, the receiver's UTC, or --nmea-rate")
    rp.add_argument("--nmea-rate", type=float, default=None, metavar="HZ",
                    help="NMEA capture without times: one epoch every 1/HZ s (default drivers.gps.rate_hz)")
    _log_arguments(rp)
    # Commands whose modules are heavy (matplotlib, scipy) get their arguments only when invoked,
    # so `hil sim` and `hil --help` do not pay for importing them.
    invoked = next((a for a in (argv or []) if not a.startswith("-")), None)

    def lazy(parser: argparse.ArgumentParser, name: str, module: str) -> None:
        if invoked == name:
            importlib.import_module(module).configure_parser(parser)
        else:
            parser.add_argument("rest", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)

    lazy(sub.add_parser("report", help="figures, summary.json and index.html from a field log"), "report", "hil.record.report")
    lazy(sub.add_parser("export", help="one CSV per signal of a field log (MATLAB, pandas)"), "export", "hil.record.export")
    bench = sub.add_parser("bench", help="benchmarks")
    bench_sub = bench.add_subparsers(dest="bench", required=True, parser_class=_Parser)
    lazy(bench_sub.add_parser("observers", help="every estimator on the same simulated runs, against truth"),
         "bench", "hil.bench.observers")
    lazy(sub.add_parser("missions", help="missions to test on: hil missions generate KIND -o FILE.plan"),
         "missions", "hil.sim.missions_gen")
    lazy(sub.add_parser("sweep", help="many headless runs (missions x seeds x sea states x --set) on Dask"),
         "sweep", "hil.sweep.command")
    lazy(sub.add_parser("check-nmea", help="decode an NMEA capture and compare it with gpsd's expected output"),
         "check-nmea", "hil.record.check_nmea")
    lazy(sub.add_parser("reproduce", help="the dissertation's figures and claims from the project's runs"),
         "reproduce", "hil.reproduce.command")
    return p


def _gcs_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--gcs", action="append", default=[], metavar="URL",
                   help="a ground-station link (repeatable): udpout:HOST:PORT, udpin:HOST:PORT, serial:DEVICE:BAUD; "
                        "the run keeps real time (hil.core.gcs)")


def _socket_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--socket", type=Path, default=None, metavar="PATH",
                   help="the core's Unix socket (default hil.core.protocol.DEFAULT_SOCKET)")


def _log_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--log", type=Path, default=None, metavar="FILE",
                   help="the field log (MCAP; default logs/<UTC start time>.mcap)")
    p.add_argument("--no-log", action="store_true", help="do not record a field log")


def _open_log(args: argparse.Namespace, real_time: bool = False):
    """The run's field log, or None with --no-log.  A log that cannot be created is reported on
    stderr and in the summary; the run goes on without it.  Only a run that keeps real time gets
    a queue that never waits (``hil.record.field_log.LogWriter``'s backpressure)."""
    from hil.record.field_log import LogWriter, default_log_path

    if args.no_log:
        return None
    log = LogWriter(args.log or default_log_path(), backpressure=not real_time)
    if log.error is not None:
        print(f"hil: {log.error}; the run goes on WITHOUT a field log", file=sys.stderr)
    return log


def _same_file(a: Path, b: Path) -> bool:
    """``a`` names the file ``b`` (after symlinks and relative paths), whether or not ``a`` exists yet."""
    try:
        return a.resolve() == b.resolve() or (a.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def _add_log_status(summary: dict[str, Any], log_status: LogStatus | None) -> None:
    """The summary's ``log_path`` and ``log`` (the writer's status: ok, messages, bytes, error), as a simulation's."""
    import dataclasses

    summary["log_path"] = log_status.path if log_status is not None else None
    summary["log"] = dataclasses.asdict(log_status) if log_status is not None else None


def _log_line(summary: dict[str, Any]) -> str | None:
    """One line on the run's own field log: where it is and what it holds, or that it failed."""
    log = summary.get("log")
    if log is None:
        return None
    if log["ok"]:
        return f"field log: {log['path']} ({log['messages_written']} messages, {log['bytes_written']} bytes)"
    return f"FIELD LOG FAILED: {log['error']} ({log['messages_lost']} messages not recorded)"


def _print_log_line(summary: dict[str, Any]) -> None:
    line = _log_line(summary)
    if line is not None:
        print(line)


def _run_sim(args: argparse.Namespace) -> int:
    from hil.sim.headless import run_headless

    cfg = load_config(args.config)
    if args.overrides:
        cfg = with_values(cfg, parse_overrides(args.overrides), "--set")
    mission = load_plan(args.mission or DEFAULT_MISSION)
    if args.duration is not None and not args.duration > 0:
        print(f"hil: --duration must be positive, got {args.duration}", file=sys.stderr)
        return EXIT_BAD_INPUT
    seed = args.seed if args.seed is not None else cfg.scenario.seed
    sea = args.sea_state if args.sea_state is not None else cfg.scenario.sea_state
    # None: until the mission ends, under the route's ceiling (run_headless)
    duration = args.duration if args.duration is not None else cfg.scenario.duration_s
    if (args.link_dir or args.devices_only) and not args.wire:
        print("hil: --link-dir and --devices-only need --wire", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.wire and args.devices_only:
        from hil.sim import wire

        served = wire.run_devices_only(
            cfg, mission, sea, seed, duration if duration is not None else math.inf,  # until interrupted
            link_dir=args.link_dir, on_ready=lambda n: _print_ports(n, cfg)
        )
        print(json.dumps(served))
        return EXIT_OK
    from hil.sim.faults import FaultSpecError, parse_injections
    from supervisor.modes import ModeError, mode_request, parse_mode_spec

    try:
        mode = parse_mode_spec(args.mode) if args.mode is not None else None
        if mode is not None:
            mode_request(mode, cfg.supervisor.failsafe.envelope)  # outside the envelope: refused now
        injections = parse_injections(args.inject)
    except (ModeError, FaultSpecError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.headless and not args.devices_only:
        if _has_terminal():
            from hil.ui import launch

            return launch.main_sim(args)
        print("hil: no terminal for the UI here: running headless (--headless; attach a UI to a core with "
              "hil run --headless / hil ui)", file=sys.stderr)
    from hil.core.gcs import build_vehicle, gcs_settings

    gcs = gcs_settings(cfg, args.gcs)  # bad links: one line, before anything opens
    realtime = args.realtime or args.wire or bool(args.gcs)  # a ground station lives on the wall clock
    if args.operator == "gcs" and not (realtime and gcs.ports.links):
        print("hil: --operator gcs needs a ground-station link (--gcs URL)", file=sys.stderr)
        return EXIT_BAD_INPUT
    log = _open_log(args, real_time=realtime)
    harness = None
    if args.wire:
        from hil.sim import wire

        harness, devices, _ = wire.build_wire_harness(cfg, mission, sea, seed, link_dir=args.link_dir, log=log)
        _print_ports(devices.names(cfg), cfg)
    vehicle = None
    after_tick: list[Callable[[float], None]] = []
    if realtime:  # on the wall clock: a stall of the process is said when the loop sees it
        from hil.core.process import StallWatch
        from hil.sim.harness import build_sim_core

        harness = harness or build_sim_core(cfg, mission, sea, seed, log=log)
        after_tick.append(StallWatch(harness.core, lambda line: print(f"hil: {line}", file=sys.stderr, flush=True)))
        if gcs.ports.links:
            vehicle = build_vehicle(harness.core, gcs, mission, log=log)
            after_tick.append(vehicle.after_tick)
    try:
        with _StopOnSignals() as stopped:
            summary = run_headless(
                cfg, mission, seed=seed, sea_state=sea, duration_s=duration, realtime=realtime, harness=harness,
                log=log, command=" ".join(["hil", *sys.argv[1:]]) if sys.argv else "hil sim", mode=mode,
                injections=injections, scripted_operator=args.operator == "script",
                hooks=[vehicle.poll] if vehicle is not None else None, after_tick=after_tick, stop=stopped.asked,
            )
    finally:
        if vehicle is not None:
            gcs_summary = vehicle.summary()
            vehicle.close()
    if stopped.signal_name is not None:
        print(f"hil: {stopped.signal_name}: the run stopped at t={summary['sim_time_s']:g} s; its summary and "
              f"field log are whole", file=sys.stderr)
    if vehicle is not None:
        summary["gcs"] = gcs_summary
    if not _write_summary(args.summary_json, summary):
        return EXIT_BAD_INPUT
    _print_brief(summary)
    return EXIT_OK if summary["mode_complete"] else EXIT_INCOMPLETE


def _run_replay(args: argparse.Namespace) -> int:
    from common.user_input import UserFileError, open_user_file
    from hil.record.log_reader import LogReadError
    from hil.record.replay import ReplayError, replay_log

    if args.speed is not None and not args.speed > 0:
        print(f"hil: --speed must be positive, got {args.speed}", file=sys.stderr)
        return EXIT_BAD_INPUT
    cfg = load_config(args.config) if args.config is not None else None
    try:  # a pipe, a device, a directory, a symlink loop: one line, never a blocked open
        open_user_file(args.log_file, what="log").close()
    except UserFileError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.no_log and args.log is not None and _same_file(args.log, args.log_file):
        print(f"hil: --log {args.log} is the log being replayed: give the replay's own log another path",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    from hil.record.imports import is_import

    if is_import(args.log_file):
        return _run_import(args, cfg)
    if args.kind is not None:
        print(f"hil: {args.log_file} is a field log of this stack (MCAP): --kind is for recordings of other "
              "tools", file=sys.stderr)
        return EXIT_BAD_INPUT
    if not args.headless:
        if _has_terminal():
            from hil.ui import launch

            return launch.main_replay_ui(args)
        print("hil: no terminal for the UI here: replaying headless (--headless)", file=sys.stderr)
    log = _open_log(args, real_time=args.speed is not None)
    try:
        summary = replay_log(args.log_file, config=cfg, speed=args.speed, out_log=log, progress=sys.stderr.isatty())
    except (LogReadError, ReplayError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        log_status = log.close() if log is not None else None
    _add_log_status(summary, log_status)
    if not _write_summary(args.summary_json, summary):
        return EXIT_BAD_INPUT
    div = summary["divergence"]
    print(f"replayed {summary['ticks']} ticks ({summary['replayed_time_s']} s) in {summary['wall_time_s']} s "
          f"= {summary['replay_speed_x']}x; final_state={summary['final_state']}; config {summary['config']}")
    if div["exact"]:
        print("divergence: 0 (estimates, commands and transitions reproduced exactly)")
    else:
        # (None: no finite difference, a value on one side only; 0: a signal that did not diverge)
        worst = sorted(((v if v is not None else float("inf")), k) for k, v in div["max_abs"].items() if v != 0)[-5:]
        print("divergence: " + "".join(f"{k} {v:.6g}, " for v, k in reversed(worst))
              + f"transition mismatches {div['transition_mismatches']}")
    if summary["integrity_note"] is not None:
        print(f"the log read: {summary['integrity_note']}")
    _print_log_line(summary)
    if summary["integrity"]["damaged_chunks"]:
        return EXIT_INCOMPLETE  # replayed up to the damage: the rest is in hil report / export
    if cfg is None and not div["exact"]:
        return EXIT_INCOMPLETE  # the recorded config did not reproduce the run: a defect to look at
    return EXIT_OK


def _run_import(args: argparse.Namespace, cfg) -> int:
    """``hil replay`` of a recording from another tool (NMEA, CAN log, DataFlash, tlog): drivers and observers."""
    from hil.record.imports import FieldImportError, detect_kind, format_summary, replay_import

    try:
        kind = args.kind or detect_kind(args.log_file)  # bad input: one line, before a log is created
    except FieldImportError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    log = _open_log(args, real_time=args.speed is not None)
    try:
        summary = replay_import(args.log_file, config=cfg, out_log=log, kind=kind, speed=args.speed,
                                nmea_pacing=args.nmea_pacing, nmea_rate_hz=args.nmea_rate)
    except FieldImportError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        log_status = log.close() if log is not None else None
    _add_log_status(summary, log_status)
    if not _write_summary(args.summary_json, summary):
        return EXIT_BAD_INPUT
    print(format_summary(summary))
    _print_log_line(summary)
    return EXIT_OK


def _write_summary(path: Path | None, summary: dict) -> bool:
    if path is None:
        return True
    try:
        path.write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        print(f"hil: {path}: cannot write the summary ({exc.strerror})", file=sys.stderr)
        return False
    return True


def _print_ports(names: dict[str, str], cfg) -> None:
    """The simulated devices' port names, one per line, for another program to open."""
    g = cfg.ports
    print(f"gps  {names['gps']}  (NMEA 0183, {g.gps.serial.baudrate} baud)", flush=True)
    print(f"gyro {names['gyro']}  ({g.gyro.protocol})", flush=True)
    print(f"can  {names['can']}  (SLCAN adapter, {g.can.bitrate} bit/s: python-can interface 'slcan')", flush=True)


def _print_brief(s: dict) -> None:
    tr = s["tracking"]
    ih = s["initial_heading"]
    obs = s["observers"]
    lines = [
        f"mode={s['mode']} mode_complete={s['mode_complete']} "
        f"mission_complete={s['mission_complete']} final_state={s['final_state']} "
        f"waypoints={s['waypoints_reached']}/{s['waypoints_total']} sea_state={s['sea_state']} seed={s['seed']}",
        f"initial heading: true={ih['true_deg']} est={ih['estimated_deg']} error={ih['error_deg']} deg",
        f"tracking: cross-track rms={tr['cross_track_rms_m']} max={tr['cross_track_max_m']} m, "
        f"heading rms={tr['heading_error_rms_deg']} deg, surge speed rms={tr['surge_speed_error_rms_mps']} m/s",
    ]
    rw = s.get("rough_water") or {}
    if rw.get("leg_heading_rms_deg") is not None:
        lines.append(f"rough water: profile {'on' if rw['active'] else 'off'} ({rw['detect']}; the leg's heading "
                     f"wobble {rw['leg_heading_rms_deg']} deg)")
    if tr.get("path_cross_track_rms_m") is not None:
        lines.append(f"planned path: cross-track rms={tr['path_cross_track_rms_m']} max={tr['path_cross_track_max_m']} m, "
                     f"turn overshoot max={tr['turn_overshoot_max_m']} m")
    if s.get("stopped_by") == "ceiling":
        lines.append(f"STOPPED BY THE CEILING: {s['duration_limit_s']} s (3x the planned path's time plus a "
                     "margin) ran out before the mission ended; --duration sets another")
    elif s.get("stopped_by") == "duration":
        lines.append(f"stopped by --duration {s['duration_limit_s']} s before the mission ended")
    for name, o in obs.items():
        lines.append(
            f"observer {name}: position {o['position_rmse_m']} m, velocity {o['velocity_rmse_mps']} m/s, "
            f"heading {o['heading_rmse_deg']} deg, yaw rate {o['yaw_rate_rmse_dps']} deg/s"
        )
    for f in s["failsafes"]:
        lines.append(f"failsafe at {f['t']} s: {f['condition']} -> {f['action']}")
    rec = s.get("recovery")
    if rec is not None:
        lines.append(f"recovery: entered {rec['entered_t']} s, safe {rec['safe_t']} s, throttle arm "
                     f"<= {rec['max_throttle_rate_deg_s']} deg/s (profile limit {rec['profile_limit_deg_s']})")
    for r in s.get("refusals", [])[:5]:
        lines.append(f"refused at {r['t']} s: {r['event']} ({', '.join(r['reasons'])})")
    line = _log_line(s)
    if line is not None:
        lines.append(line)
    lp = s["loop"]
    stalled = (f"; {lp['ticks_skipped']} ticks skipped after stalls, the longest {lp['longest_stall_s']} s"
               if lp.get("ticks_skipped") else "")
    lines.append(
        f"loop: {lp['ticks']} ticks at {lp['rate_hz']} Hz, tick {lp['tick_us_median']} us median / "
        f"{lp['tick_us_p99']} us p99; sim {s['sim_time_s']} s in {s['wall_time_s']} s = {s['realtime_factor']}x real time"
        f"{stalled} ({'compiled' if lp.get('compiled') else 'pure Python'})"
    )
    print("\n".join(lines))


def _make_gcs_key(path: Path) -> int:
    from hil.core.gcs import write_key

    try:
        passphrase = write_key(path)
    except FileExistsError:
        print(f"hil: {path}: exists; a signing key is never overwritten", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"hil: {path}: cannot write ({exc.strerror})", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"{path}: a new MAVLink 2 signing passphrase (mode 0600).  Set ports.gcs.signing_key_file = \"{path}\";"
          f" in MAVProxy: 'signing key {passphrase}' (QGroundControl: the same passphrase as its signing key)")
    return EXIT_OK


def _sigterm(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # unwinds through the loop's finally: actuators to 0 V, ports closed


class _StopOnSignals:
    """While a headless run goes: SIGINT, SIGTERM or SIGHUP (a closed ssh session) ends it after the
    tick in progress, with its summary and the field log finished as at any other end; a second
    signal interrupts at once (``KeyboardInterrupt``)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.signal_name: str | None = None
        self._previous: dict[int, Any] = {}

    def asked(self) -> bool:
        return self.signal_name is not None

    def _on_signal(self, signum: int, frame: object) -> None:
        if self.signal_name is not None:
            raise KeyboardInterrupt
        self.signal_name = signal.Signals(signum).name

    def __enter__(self) -> _StopOnSignals:
        for sig in self.SIGNALS:
            if signal.getsignal(sig) is not signal.SIG_IGN:  # (nohup's SIGHUP, a background job's SIGINT stay ignored)
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def _has_terminal() -> bool:
    """A person at a terminal: the cockpit can draw (stdin and stdout are both a terminal)."""
    return sys.stdin.isatty() and sys.stdout.isatty()


def main(argv: list[str] | None = None) -> int:
    argv = _joined_number_lists(sys.argv[1:] if argv is None else argv)
    args = _parser(argv).parse_args(argv)
    signal.signal(signal.SIGTERM, _sigterm)
    try:
        if args.command == "sim":
            return _run_sim(args)
        if args.command == "replay":
            return _run_replay(args)
        no_terminal = args.command == "run" and not args.headless and not _has_terminal()
        if no_terminal:
            args.headless = True
        if args.command == "ui" and not _has_terminal():
            print("hil: hil ui needs a terminal (stdin and stdout are not one here)", file=sys.stderr)
            return EXIT_BAD_INPUT
        if args.command == "run" and args.headless:  # the core alone on this terminal; attach with `hil ui`
            from hil.core.process import core_spec
            from hil.launch import run_core

            return run_core(core_spec(args, "boat"), note=(
                "hil: no terminal for the UI here: running the core headless (--headless; attach a UI with hil ui)"
                if no_terminal else None))
        if args.command in ("run", "ui", "estop", "stop"):
            from hil.ui import launch

            return {"run": launch.main_run, "ui": launch.main_ui, "estop": launch.main_estop,
                    "stop": launch.main_stop}[args.command](args)
        if args.command in ("report", "export"):
            from hil.record import export, report

            return (report if args.command == "report" else export).run(args)
        if args.command == "bench":
            from hil.bench import observers as bench_observers

            return bench_observers.run(args)
        if args.command == "check-nmea":
            from hil.record import check_nmea

            return check_nmea.run(args)
        if args.command in ("missions", "sweep"):
            module = "hil.sim.missions_gen" if args.command == "missions" else "hil.sweep.command"
            return importlib.import_module(module).run(args)
        if args.command == "gcs-key":
            return _make_gcs_key(args.key_file)
        if args.command == "reproduce":
            from hil.reproduce import command as reproduce_command

            return reproduce_command.run(args)
    except (ConfigError, MissionError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return EXIT_INCOMPLETE
    except BrokenPipeError:  # what reads the output went away (`hil sim | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # the exit's flush would raise again
        return EXIT_INCOMPLETE
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
