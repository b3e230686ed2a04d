"""The stack's speed and real-time numbers side by side, in one run (``make bench-speed``).

    python -m hil.bench.speed [--minutes M] [--repeats N] [--no-load-runs] [--json FILE]

Each measured in a child process (``python -m hil ...``, what a user runs), as in ``hil.bench.logs``:

* headless simulation of the default mission (seed 1, sea state 2, 100 Hz, lockstep) with
  recording (the default) and with ``--no-log``: x real time; the log's size per simulated minute
  and whether a message was lost; the same two as the pure Python of the compiled modules
  (``HIL_PURE_PYTHON=1``, docs/speed.md);
* ``hil replay LOG --headless`` of that log, as a user runs it (recording a log of its own) and
  with ``--no-log``: x real time; the peak memory without a log;
* these five ``--repeats`` times (default 5), one round after another, each speed given as the
  median of its rounds and their range: this host's speed changes by up to 2x within minutes (a
  neighbour on its physical cores), so one run says little;
* an hour's recording (a generated 8-line lawnmower survey, 60 simulated minutes): messages
  written and lost, and its replay's peak memory beside the short log's;
* on the wall clock, ``hil sim --headless --realtime`` with recording for ``--minutes`` each, at
  100 Hz and at 1 kHz, each once alone and once with a competing CPU load on the other core (a
  busy process pinned there): the loop's lateness (median, p99, max, us), ``loop_late`` events,
  what the process was granted (``hil.core.realtime``), and the host's steal time on each CPU
  during the run (/proc/stat: a virtual machine's CPU taken by its host, when no deadline the
  guest sets can be kept; ``hil.bench.platform`` measures the machine's own wake-up latency,
  the floor under these);
* each observer's step (SMO, STO at N = 3) and an NMEA sentence to a UTM fix, in microseconds.

The Python Vehicle Simulator (Fossen) is the reference, measured on this machine by hand (it is not
on the package registry): its 3-DOF ``shipClarke83`` at 94x and its 6-DOF ``otter`` at 12x real
time at 100 Hz, with no drivers, observers or supervisor.  The issue's targets are printed beside
each number.  Wall-clock numbers depend on the machine's load: run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import timeit
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from hil.bench.logs import BenchError, read_json, record, replay, run_child
from hil.core.config import DEFAULT_CONFIG

T = TypeVar("T")

REFERENCE = {"PVS shipClarke83 (3-DOF)": 94.0, "PVS otter (6-DOF)": 12.0}


def _config(work: Path, name: str, body: str) -> Path:
    path = work / f"{name}.toml"
    path.write_text(f'base = "{DEFAULT_CONFIG}"\n{body}', encoding="utf-8")
    return path


LONG_MISSION = ("lawnmower", "--line-length", "1000", "--spacing", "40", "--count", "8")  # 8.3 km: ~70 min at 2 m/s


def _spread(values: list[float]) -> str:
    """The median of a measure's rounds, and their range when there are several."""
    med = round(statistics.median(values), 2)
    return f"{med:g}" if len(values) == 1 else f"{med:g} ({min(values):g}-{max(values):g}, {len(values)} runs)"


def headless(work: Path, repeats: int) -> dict[str, Any]:
    cfg = _config(work, "quiet", "[ports.gcs]\nlinks = []\n")
    speeds: dict[str, list[float]] = {"with_log": [], "no_log": [], "pure_with_log": [], "pure_no_log": [], "replay": [],
                                 "replay_with_log": []}
    for _ in range(repeats):
        with_log = record(work, cfg, "speed", 900.0)
        no_log = _no_log(work, cfg, pure=False)
        pure_with_log = record(work, cfg, "speed_pure", 900.0, pure=True)
        pure_no_log = _no_log(work, cfg, pure=True)
        rep = replay(work, Path(with_log["log"]), "speed", recording=False)
        rep_logged = replay(work, Path(with_log["log"]), "speed_logged", recording=True)
        for key, value in (("with_log", with_log["record_realtime_factor"]), ("no_log", no_log["realtime_factor"]),
                           ("pure_with_log", pure_with_log["record_realtime_factor"]),
                           ("pure_no_log", pure_no_log["realtime_factor"]), ("replay", rep["replay_speed_x"]),
                           ("replay_with_log", rep_logged["replay_speed_x"])):
            speeds[key].append(float(value))
    # An hour of recording: nothing lost, and the replay's memory against the short log's.
    long_plan = work / "long.plan"
    run_child(["missions", "generate", *LONG_MISSION, "-o", str(long_plan)], ok_codes=(0,))
    long_log = record(work, cfg, "long", 3600.0, mission=long_plan)
    long_rep = replay(work, Path(long_log["log"]), "long", recording=False)
    return {"with_log": with_log, "replay": rep, "replay_with_log": rep_logged, "speeds": speeds,
            "long": long_log, "long_replay": long_rep, "compiled": no_log["loop"].get("compiled")}


def _no_log(work: Path, cfg: Path, *, pure: bool) -> dict[str, Any]:
    summary = work / f"nolog{'_pure' if pure else ''}.json"
    run_child(["sim", "--headless", "--config", str(cfg), "--no-log", "--summary-json", str(summary)], pure=pure)
    return read_json(summary)


class Burner:
    """A busy process on the CPU the loop is not pinned to (the loop takes the last one)."""

    def __init__(self) -> None:
        cpus = sorted(os.sched_getaffinity(0))
        self.cpu = cpus[0]
        self.proc = subprocess.Popen([sys.executable, "-c", "while True: pass"],
                                     preexec_fn=lambda: os.sched_setaffinity(0, {self.cpu}))

    def __enter__(self) -> Burner:
        return self

    def __exit__(self, *exc: object) -> None:
        self.proc.kill()
        self.proc.wait()


def steal_ms() -> dict[str, float]:
    """Per CPU, the time the hypervisor ran something else while this VM's CPU wanted to run
    (``steal`` in /proc/stat), ms; empty where the kernel does not say."""
    out: dict[str, float] = {}
    try:
        lines = Path("/proc/stat").read_text().splitlines()
    except OSError:
        return out
    tick_ms = 1000.0 / os.sysconf("SC_CLK_TCK")
    for line in lines:
        fields = line.split()
        if fields and fields[0].startswith("cpu") and fields[0] != "cpu" and len(fields) > 8:
            out[fields[0]] = int(fields[8]) * tick_ms
    return out


def beside_load(run: Callable[[], T], load: bool) -> tuple[T, dict[str, float]]:
    """``run()`` alone or, with ``load``, beside a ``Burner``; and the host's steal time on each CPU
    while it ran (ms)."""
    steal0 = steal_ms()
    if load:
        with Burner():
            result = run()
    else:
        result = run()
    return result, {cpu: round(ms - steal0.get(cpu, 0.0), 1) for cpu, ms in steal_ms().items()}


def wall_clock(work: Path, rate_hz: float, minutes: float, load: bool) -> dict[str, Any]:
    name = f"rt_{int(rate_hz)}hz_{'load' if load else 'alone'}"
    cfg = _config(work, name, f"[loop]\nrate_hz = {rate_hz:g}\n[ports.gcs]\nlinks = []\n"
                              "[scenario]\nstop_after_done_s = 3600.0\n")
    summary = work / f"{name}.json"
    argv = ["sim", "--headless", "--realtime", "--config", str(cfg), "--duration", f"{minutes * 60:g}",
            "--log", str(work / f"{name}.mcap"), "--summary-json", str(summary)]
    _, steal = beside_load(lambda: run_child(argv), load)
    s = read_json(summary)
    (work / f"{name}.mcap").unlink(missing_ok=True)
    lp = s["loop"]
    return {"rate_hz": rate_hz, "load": load, "ticks": lp["ticks"], "median": lp["lateness_us_median"],
            "p99": lp["lateness_us_p99"], "p99_9": lp.get("lateness_us_p99_9"), "max": lp["lateness_us_max"],
            "over_1ms": lp.get("ticks_late_over_1ms"), "tick_us_median": lp["tick_us_median"],
            "loop_late": sum(1 for f in s["failsafes"] if f["condition"] == "loop_late"),
            "messages_lost": (s.get("log") or {}).get("messages_lost"), "realtime": lp.get("realtime"),
            "host_steal_ms": steal}


def micro() -> dict[str, float]:
    from drivers.nmea import _benchmark as nmea_benchmark
    from hil.core.config import Config
    from hil.core.estimation import build_observers
    from observers.common import Measurement

    out: dict[str, float] = {}
    for name, obs in build_observers(Config()).items():
        obs.reset((0.0, 0.0, 0.0))
        k = [0]

        def step() -> None:
            k[0] += 1
            t = k[0] * 0.01
            obs.step(t, 0.01, Measurement((0.1 * t, 0.2 * t, 0.01), (t, t, t)))
        out[f"{name} step"] = statistics.median(timeit.repeat(step, number=5000, repeat=5)) / 5000 * 1e6
    nmea = nmea_benchmark()
    if "GGA" in nmea:
        out["NMEA GGA to a UTM fix"] = nmea["GGA"]
    return out


def _steal_text(run: dict[str, Any]) -> str:
    steal = run.get("host_steal_ms") or {}
    return ", ".join(f"{ms:g} ms of {cpu}" for cpu, ms in steal.items()) or "(steal not reported)"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.bench.speed", description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="length of each wall-clock run (default 10)")
    p.add_argument("--repeats", type=int, default=5, help="rounds of the headless and replay runs (default 5)")
    p.add_argument("--no-load-runs", action="store_true", help="skip the runs with a competing CPU load")
    p.add_argument("--json", type=Path, default=None, metavar="FILE")
    a = p.parse_args(argv)
    if not a.minutes > 0:
        print(f"hil.bench.speed: --minutes must be positive, got {a.minutes}", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="bench_speed_") as d:
        work = Path(d)
        try:
            h = headless(work, max(1, a.repeats))
            runs = []
            for rate in (100.0, 1000.0):
                for load in (False,) if a.no_load_runs else (False, True):
                    print(f"[bench_speed] {a.minutes:g} min at {rate:g} Hz{' with a CPU load' if load else ''}",
                          file=sys.stderr, flush=True)
                    runs.append(wall_clock(work, rate, a.minutes, load))
        except BenchError as exc:
            print(f"hil.bench.speed: {exc}", file=sys.stderr)
            return 1
    costs = micro()
    rec, rep = h["with_log"], h["replay"]
    print("| measure | this commit | target (issue 16) |")
    print("|---|---|---|")
    built = "compiled" if h["compiled"] else "pure Python: the compiled modules did not run"
    sp = h["speeds"]
    print(f"| headless simulation with recording (x real time; {built}) | {_spread(sp['with_log'])} | >= 150 |")
    print(f"| headless simulation without recording ({built}) | {_spread(sp['no_log'])} | >= 250 |")
    print(f"| the same two as pure Python (`HIL_PURE_PYTHON=1`) | {_spread(sp['pure_with_log'])}; "
          f"{_spread(sp['pure_no_log'])} | - |")
    for name, x in REFERENCE.items():
        print(f"| reference: {name}, bare model | {x:g} | - |")
    print(f"| `hil replay LOG --headless` (x real time; it records a log of its own) | "
          f"{_spread(sp['replay_with_log'])} | >= 300 |")
    print(f"| `hil replay LOG --headless --no-log` | {_spread(sp['replay'])} | - |")
    print(f"| replay peak memory (MiB, {rec['sim_time_s'] / 60:.1f} min log) | {rep['max_rss_mib']} | flat |")
    print(f"| log size (MiB per minute at 100 Hz) | {rec['mib_per_minute']} | <= 1.5 |")
    print(f"| messages lost in the log | {rec['messages_lost']} | 0 |")
    lg, lr = h["long"], h["long_replay"]
    print(f"| a {lg['sim_time_s'] / 60:.0f}-minute recording: messages written / lost; MiB per minute | "
          f"{lg['messages_written']} / {lg['messages_lost']}; {lg['mib_per_minute']} | lost 0 |")
    print(f"| replay of it: x real time; peak memory (MiB) | {lr['replay_speed_x']}; {lr['max_rss_mib']} | "
          f"flat (the {rec['sim_time_s'] / 60:.1f} min log: {rep['max_rss_mib']}) |")
    for r in runs:
        where = f"{r['rate_hz']:g} Hz, {a.minutes:g} min{', CPU load on the other core' if r['load'] else ''}"
        target = ("p99 <= 200, max <= 1000, no loop_late" if r["rate_hz"] >= 1000 else "p99 <= 200, max <= 2000")
        print(f"| lateness (us) median / p99 / p99.9 / max, {where} | {r['median']} / {r['p99']} / {r['p99_9']} / "
              f"{r['max']}; {r['over_1ms']} of {r['ticks']} ticks late by more than 1 ms; loop_late {r['loop_late']}; "
              f"lost {r['messages_lost']}; the host took {_steal_text(r)} | {target} |")
    for name, us in costs.items():
        target = "<= 10" if "NMEA" in name else "<= 5"
        print(f"| {name} (us) | {us:.2f} | {target} |")
    granted = runs[0]["realtime"] if runs else None
    if granted:
        print(f"\nThe wall-clock runs' process: {granted['scheduler']} priority {granted['priority']}, memory "
              f"{'locked' if granted['memory_locked'] else 'not locked'}, CPU {granted['cpu']}, refused "
              f"{granted['refused'] or 'nothing'}.")
    print(f"\nCommands: `{rec['command']}`; `{h['replay_with_log']['command']}`; `{rep['command']}`; "
          f"wall clock: `hil sim --headless --realtime "
          f"--duration {a.minutes * 60:g}` at 100 Hz and 1 kHz (`[loop] rate_hz`), with recording.")
    if a.json is not None:
        a.json.write_text(json.dumps({"headless": h, "wall_clock": runs, "micro_us": costs}, indent=1, default=str))
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("speed", main))
