"""Driver cost: decode cost per NMEA sentence and per CAN frame, and the drivers' share of a tick.

    python -m hil.bench.drivers [--seconds S] [--wire-seconds S] [--json FILE]

1. Codec cost (median of repeated timings, microseconds): one NMEA sentence of
   each type through ``drivers.nmea.NmeaDecoder`` (``drivers.nmea._benchmark``),
   one ENCODER_COUNTS frame through ``ActuatorBusCodec.decode_encoder_counts``
   plus the counter tracker, one DAC_COMMAND encode.
2. The drivers in the loop: the default simulated mission (GPS at 10 Hz with
   GGA/RMC/VTG/HDT, gyro MAVLink at 100 Hz, encoders at 100 Hz, one DAC command
   per 100 Hz tick), timing ``Core.read`` (the GPS, gyro and encoder drivers)
   and ``Core.write`` (the servo driver) each tick with ``perf_counter_ns``:
   median and p99 per tick, and the mean as a share of the 10 ms period.  Once
   on in-memory transports (lockstep), once on the wire (``hil.sim.wire``: pyserial
   on pseudo-terminals, python-can's slcan through the simulated adapter, in
   real time), where the system calls and the SLCAN text protocol add their cost.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import timeit
from pathlib import Path
from typing import Any

from drivers.can_codec import ActuatorBusCodec, DacCommand, EncoderAngleTracker, EncoderCounts
from drivers.nmea import _benchmark as nmea_benchmark
from hil.core.config import DEFAULT_MISSION, REPO_ROOT
from hil.sim.config import load_config
from hil.core.loop import LockstepClock, WallClock
from hil.sim.harness import build_sim_core
from hil.sim.headless import OperatorScript
from supervisor.mission import load_plan


def _median_us(fn, number: int = 20000, repeat: int = 7) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6


def can_codec_costs() -> dict[str, float]:
    codec = ActuatorBusCodec(REPO_ROOT / "configs" / "boat.dbc")
    tracker = EncoderAngleTracker(0.008675)
    frames = [codec.encode_encoder_counts(EncoderCounts(1000 * i, (2**24 - 500 * i) % 2**24, i % 256)) for i in range(256)]
    index = iter(range(10**9))

    def decode_one() -> None:
        msg = frames[next(index) % 256]
        tracker.update(codec.decode_encoder_counts(msg))

    command = DacCommand(1.25, -3.5, 7, True)
    return {
        "ENCODER_COUNTS decode + wrap tracking": _median_us(decode_one),
        "DAC_COMMAND encode": _median_us(lambda: codec.encode_dac_command(command, timestamp=0.0)),
    }


def _percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def drivers_in_the_loop(seconds: float, seed: int = 1, sea_state: int = 2,
                        wire: bool = False) -> dict[str, float | int | str]:
    """Time the drivers each tick over ``seconds`` of the default mission (lockstep, or real time on the wire)."""
    cfg = load_config(None)
    mission = load_plan(DEFAULT_MISSION)
    if wire:
        from hil.sim.wire import build_wire_harness

        harness = build_wire_harness(cfg, mission, sea_state, seed)[0]
    else:
        harness = build_sim_core(cfg, mission, sea_state, seed)
    core = harness.core
    script = OperatorScript(cfg.scenario.arm_at_s, cfg.scenario.start_after_armed_s)
    period = 1.0 / cfg.loop.rate_hz
    clock = WallClock() if harness.needs_wall_clock else LockstepClock()
    read_us: list[float] = []
    write_us: list[float] = []
    try:
        clock.start()
        for k in range(int(seconds * cfg.loop.rate_hz)):
            scheduled = k * period
            t = clock.wait_until(scheduled)
            harness.advance_to(scheduled)
            for event in script.events(scheduled):
                core.post_event(event)
            t0 = time.perf_counter_ns()
            core.read(t, period)
            t1 = time.perf_counter_ns()
            core.update(t, period)
            t2 = time.perf_counter_ns()
            core.write(t, period)
            t3 = time.perf_counter_ns()
            read_us.append((t1 - t0) / 1e3)
            write_us.append((t3 - t2) / 1e3)
        health = {name: port.health.snapshot(t) for name, port in
                  (("gps", core.gps), ("gyro", core.gyro), ("encoders", core.encoders))}
    finally:
        harness.close()
    total = [r + w for r, w in zip(read_us, write_us)]
    return {
        "transports": "pty + slcan (real time)" if wire else "in-memory (lockstep)",
        "ticks": len(total),
        "samples_accepted": ", ".join(f"{n} {h['accepted']}" for n, h in health.items()),
        "read_us_median": round(statistics.median(read_us), 2),
        "read_us_p99": round(_percentile(read_us, 0.99), 2),
        "write_us_median": round(statistics.median(write_us), 2),
        "write_us_p99": round(_percentile(write_us, 0.99), 2),
        "drivers_us_mean": round(statistics.fmean(total), 2),
        "share_of_tick_percent": round(100.0 * statistics.fmean(total) / (period * 1e6), 3),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.drivers", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated seconds of the in-loop measurement")
    ap.add_argument("--wire-seconds", type=float, default=30.0, help="real seconds of the measurement on the wire")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    result: dict[str, dict[str, Any]] = {
        "nmea_decode_us": {k: round(v, 2) for k, v in nmea_benchmark().items()},
        "can_codec_us": {k: round(v, 2) for k, v in can_codec_costs().items()},
        "drivers_in_loop": drivers_in_the_loop(a.seconds),
        "drivers_on_the_wire": drivers_in_the_loop(a.wire_seconds, wire=True),
    }
    for section, values in result.items():
        print(section)
        for name, value in values.items():
            print(f"  {name:40s} {value}")
    if a.json is not None:
        a.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("drivers", main))
