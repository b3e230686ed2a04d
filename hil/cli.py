"""The ``hil`` command line.

    hil sim --headless [--config FILE] [--mission FILE] [--seed N] [--sea-state 0..4]
                       [--duration SECONDS] [--summary-json FILE] [--realtime]
    hil sim --wire [--headless] [--link-dir DIR] [--devices-only] [...]   (hil.wire)
    hil check-nmea LOG [--chk CHK] [--json FILE]    (hil.check_nmea)

Exit codes: 0 the mission completed; 1 it did not (or ended in Recovery/Safe);
2 bad input (config, mission, arguments), with one line on stderr naming the
file and the field or line, and no traceback.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path

from hil.config_schema import DEFAULT_MISSION, ConfigError, load_config
from supervisor.mission import MissionError, load_plan

EXIT_OK, EXIT_INCOMPLETE, EXIT_BAD_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse prints usage + exits 2; keep it to one line
        print(f"hil: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hil", description="Hardware-in-the-loop stack for the autonomous 16-ft boat.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sim = sub.add_parser("sim", help="run the simulated boat")
    sim.add_argument("--headless", action="store_true", help="no UI: run the mission and print a summary")
    sim.add_argument("--config", type=Path, default=None, help="TOML config (default configs/default.toml)")
    sim.add_argument("--mission", type=Path, default=None, help="QGroundControl .plan (default configs/missions/default.plan)")
    sim.add_argument("--seed", type=int, default=None)
    sim.add_argument("--sea-state", type=int, choices=range(0, 5), default=None, metavar="0..4")
    sim.add_argument("--duration", type=float, default=None, metavar="SECONDS")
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
    from hil import check_nmea

    check = sub.add_parser("check-nmea", help="decode an NMEA capture and compare it with gpsd's expected output")
    check_nmea.configure_parser(check)
    return p


def _run_sim(args: argparse.Namespace) -> int:
    from hil.simulate import run_headless

    cfg = load_config(args.config)
    mission = load_plan(args.mission or DEFAULT_MISSION)
    if args.duration is not None and not args.duration > 0:
        print(f"hil: --duration must be positive, got {args.duration}", file=sys.stderr)
        return EXIT_BAD_INPUT
    seed = args.seed if args.seed is not None else cfg.scenario.seed
    sea = args.sea_state if args.sea_state is not None else cfg.scenario.sea_state
    duration = args.duration if args.duration is not None else cfg.scenario.duration_s
    if not args.headless:
        print("hil: the terminal UI is not built yet; running headless", file=sys.stderr)
    if (args.link_dir or args.devices_only) and not args.wire:
        print("hil: --link-dir and --devices-only need --wire", file=sys.stderr)
        return EXIT_BAD_INPUT
    harness = None
    if args.wire:
        from hil import wire

        if args.devices_only:
            served = wire.run_devices_only(
                cfg, mission, sea, seed, duration, link_dir=args.link_dir, on_ready=lambda n: _print_ports(n, cfg)
            )
            print(json.dumps(served))
            return EXIT_OK
        harness, devices, _ = wire.build_wire_harness(cfg, mission, sea, seed, link_dir=args.link_dir)
        _print_ports(devices.names(cfg), cfg)
    summary = run_headless(
        cfg, mission, seed=seed, sea_state=sea, duration_s=duration, realtime=args.realtime, harness=harness,
    )
    text = json.dumps(summary, indent=2)
    if args.summary_json is not None:
        try:
            args.summary_json.write_text(text + "\n", encoding="utf-8")
        except OSError as exc:
            print(f"hil: {args.summary_json}: cannot write the summary ({exc.strerror})", file=sys.stderr)
            return EXIT_BAD_INPUT
    _print_brief(summary)
    return EXIT_OK if summary["mission_complete"] else EXIT_INCOMPLETE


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
        f"mission_complete={s['mission_complete']} final_state={s['final_state']} "
        f"waypoints={s['waypoints_reached']}/{s['waypoints_total']} sea_state={s['sea_state']} seed={s['seed']}",
        f"initial heading: true={ih['true_deg']} est={ih['estimated_deg']} error={ih['error_deg']} deg",
        f"tracking: cross-track rms={tr['cross_track_rms_m']} max={tr['cross_track_max_m']} m, "
        f"heading rms={tr['heading_error_rms_deg']} deg, surge speed rms={tr['surge_speed_error_rms_mps']} m/s",
    ]
    for name, o in obs.items():
        lines.append(
            f"observer {name}: position {o['position_rmse_m']} m, velocity {o['velocity_rmse_mps']} m/s, "
            f"heading {o['heading_rmse_deg']} deg, yaw rate {o['yaw_rate_rmse_dps']} deg/s"
        )
    lp = s["loop"]
    lines.append(
        f"loop: {lp['ticks']} ticks at {lp['rate_hz']} Hz, tick {lp['tick_us_median']} us median / "
        f"{lp['tick_us_p99']} us p99; sim {s['sim_time_s']} s in {s['wall_time_s']} s = {s['realtime_factor']}x real time"
    )
    print("\n".join(lines))


def _sigterm(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # unwinds through the loop's finally: actuators to 0 V, ports closed


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _sigterm)
    try:
        if args.command == "sim":
            return _run_sim(args)
        if args.command == "check-nmea":
            from hil import check_nmea

            return check_nmea.run(args)
    except (ConfigError, MissionError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("hil: interrupted", file=sys.stderr)
        return EXIT_INCOMPLETE
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    raise SystemExit(main())
