"""Field-log numbers of issue 7: replay speed, peak memory, log size, loop lateness with and without recording.

    python -m hil.bench.logs [--long-minutes M] [--json FILE] [--work-dir DIR] [--keep]

What it measures, each in a child process (``python -m hil ...``, the installed CLI's own code):

* **log size per minute** and **headless replay speed** (x real time) of a 10-minute mission
  log: ``hil sim --headless --duration 600 --log L`` with a config that keeps the run ticking
  after the mission ends (``scenario.stop_after_done_s = 3600``, over ``configs/default.toml``),
  then ``hil replay L --headless --no-log``;
* **peak memory** (the child's peak RSS, ``ru_maxrss`` of ``os.wait4``) of ``hil replay`` on a
  1-minute and on a long (default 60-minute, ``--long-minutes``) log, without recording
  (``--no-log``) and recording the replay's own log (``--log``), so that memory staying flat
  from the short to the long log can be seen.  The long log is recorded here, under the work
  directory (``/tmp/bench_logs_*`` unless ``--work-dir``), and deleted at the end (unless
  ``--keep`` or ``--work-dir``): it is never committed;
* **loop lateness** on the wall clock, ``hil sim --headless --realtime --duration 60`` with
  ``--log X`` and with ``--no-log``: the summary's ``loop.lateness_us_median/p99/max``.

Prints a table and, with ``--json FILE``, writes every number (and the commands that gave it).
Wall-clock numbers depend on the machine and its load: run it on a quiet machine.

Bad input: ``--long-minutes`` that is not positive, an unwritable ``--json`` file or work
directory, or a child run that fails, ends the benchmark with one line on stderr (exit 2 for
bad arguments, 1 for a failed run) naming what failed; no traceback.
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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.compiled import PURE_ENV
from hil.core.config import DEFAULT_CONFIG, REPO_ROOT

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


class BenchError(RuntimeError):
    """A child run failed or a file could not be written: one line."""


@dataclass(frozen=True, slots=True)
class ChildRun:
    """What one child process did: its command, exit code, wall time, peak RSS and stderr tail."""

    argv: tuple[str, ...]
    returncode: int
    wall_s: float
    max_rss_kib: int
    stderr_tail: str

    @property
    def command(self) -> str:
        return " ".join(["hil", *self.argv])


def run_child(argv: list[str], *, ok_codes: tuple[int, ...] = (0, 1), pure: bool = False) -> ChildRun:
    """``python -m hil ARGV`` in a child process; its peak RSS from ``os.wait4``'s rusage (KiB on Linux).

    Exit code 1 (mission not complete, or a replay that diverged) is a result, not a failure;
    anything outside ``ok_codes`` raises BenchError with the child's last stderr line.  ``pure``: the
    child runs the pure Python of the compiled modules (``common.compiled``)."""
    cmd = [sys.executable, "-m", "hil", *argv]
    env = {k: v for k, v in os.environ.items() if k != PURE_ENV}
    if pure:
        env[PURE_ENV] = "1"
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, cwd=REPO_ROOT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        tail = err.read().decode("utf-8", "replace").strip().splitlines()[-1:] or [""]
    run = ChildRun(tuple(argv), proc.returncode, wall, int(usage.ru_maxrss), tail[0])
    if run.returncode not in ok_codes:
        raise BenchError(f"`{run.command}` exited {run.returncode}: {run.stderr_tail}")
    return run


def read_json(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise BenchError(f"{path}: no readable summary ({exc})") from None


def write_long_config(work: Path) -> Path:
    """A config over the default one whose runs keep ticking for up to an hour after the mission ends."""
    cfg = work / "long_run.toml"
    cfg.write_text(f'base = "{DEFAULT_CONFIG}"\n\n[scenario]\nstop_after_done_s = 3600.0\n', encoding="utf-8")
    return cfg


def record(work: Path, cfg: Path, name: str, duration_s: float, mission: Path | None = None,
           pure: bool = False) -> dict[str, Any]:
    """Record a lockstep mission log of ``duration_s`` (of ``mission``, else the default one); its
    size, sim time and the recording's speed (``pure``: as pure Python)."""
    log, summary = work / f"{name}.mcap", work / f"{name}.json"
    run = run_child(["sim", "--headless", "--config", str(cfg), "--duration", f"{duration_s:g}",
                     *(["--mission", str(mission)] if mission is not None else []),
                     "--log", str(log), "--summary-json", str(summary)], pure=pure)
    s = read_json(summary)
    size = log.stat().st_size
    sim_s = float(s["sim_time_s"])
    return {
        "command": run.command,
        "log": str(log),
        "sim_time_s": sim_s,
        "bytes": size,
        "mib_per_minute": round(size / (1 << 20) / (sim_s / 60.0), 3),
        "record_realtime_factor": s["realtime_factor"],
        "record_max_rss_mib": round(run.max_rss_kib / 1024.0, 1),
        "messages_written": (s.get("log") or {}).get("messages_written"),
        "messages_lost": (s.get("log") or {}).get("messages_lost"),
    }


def replay(work: Path, log: Path, name: str, *, recording: bool) -> dict[str, Any]:
    """``hil replay LOG --headless`` without (``--no-log``) or with recording; speed and peak RSS."""
    summary = work / f"replay_{name}.json"
    argv = ["replay", str(log), "--headless", "--summary-json", str(summary)]
    argv += ["--log", str(work / f"replay_{name}.mcap")] if recording else ["--no-log"]
    run = run_child(argv)
    s = read_json(summary)
    if recording:
        (work / f"replay_{name}.mcap").unlink(missing_ok=True)
    return {
        "command": run.command,
        "exit_code": run.returncode,
        "replayed_time_s": s["replayed_time_s"],
        "replay_speed_x": s["replay_speed_x"],
        "wall_time_s": round(run.wall_s, 2),
        "max_rss_mib": round(run.max_rss_kib / 1024.0, 1),
        "divergence_exact": s["divergence"]["exact"],
    }


def lateness(work: Path, *, recording: bool, duration_s: float = 60.0) -> dict[str, Any]:
    """``hil sim --headless --realtime``: the loop's start lateness (us) with or without recording."""
    name = "realtime_log" if recording else "realtime_nolog"
    summary = work / f"{name}.json"
    argv = ["sim", "--headless", "--realtime", "--duration", f"{duration_s:g}", "--summary-json", str(summary)]
    argv += ["--log", str(work / f"{name}.mcap")] if recording else ["--no-log"]
    run = run_child(argv)
    s = read_json(summary)
    lp = s["loop"]
    return {
        "command": run.command,
        "ticks": lp["ticks"],
        "lateness_us_median": lp["lateness_us_median"],
        "lateness_us_p99": lp["lateness_us_p99"],
        "lateness_us_max": lp["lateness_us_max"],
        "tick_us_median": lp["tick_us_median"],
        "tick_us_p99": lp["tick_us_p99"],
    }


def bench(work: Path, long_minutes: float, progress: bool = True) -> dict[str, Any]:
    def say(msg: str) -> None:
        if progress:
            print(f"[bench_logs] {msg}", file=sys.stderr, flush=True)

    cfg = write_long_config(work)
    out: dict[str, Any] = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
    say("recording a 10-minute log (lockstep)")
    ten = record(work, cfg, "log_10min", 600.0)
    say("replaying it")
    out["ten_minutes"] = {"record": ten, "replay": replay(work, Path(ten["log"]), "10min", recording=False)}
    say("recording a 1-minute log")
    one = record(work, cfg, "log_1min", 60.0)
    say(f"recording a {long_minutes:g}-minute log")
    long = record(work, cfg, "log_long", long_minutes * 60.0)
    memory: dict[str, Any] = {}
    for name, rec in (("1min", one), ("long", long)):
        for recording in (False, True):
            say(f"replaying the {name} log {'recording' if recording else 'without recording'}")
            memory[f"{name}_{'log' if recording else 'nolog'}"] = {
                "log_minutes": round(rec["sim_time_s"] / 60.0, 2), "log_bytes": rec["bytes"],
                **replay(work, Path(rec["log"]), name, recording=recording),
            }
    out["memory"] = memory
    out["log_size"] = {"1min": one, "10min": ten, "long": long}
    say("60 s on the wall clock with recording, then without")
    out["lateness"] = {"with_log": lateness(work, recording=True), "no_log": lateness(work, recording=False)}
    return out


def format_table(r: dict[str, Any]) -> str:
    ten = r["ten_minutes"]
    lines = [
        "field logs (issue 7, numbers to report)",
        f"  10-minute mission log: {ten['record']['bytes'] / (1 << 20):.2f} MiB, "
        f"{ten['record']['mib_per_minute']:.3f} MiB/min; recorded at {ten['record']['record_realtime_factor']}x; "
        f"replayed headless at {ten['replay']['replay_speed_x']}x real time "
        f"({ten['replay']['replayed_time_s']} s in {ten['replay']['wall_time_s']} s, exact={ten['replay']['divergence_exact']})",
        "",
        f"  {'replay of':<22} {'log min':>8} {'log MiB':>8} {'peak RSS MiB':>13} {'speed x':>8} {'wall s':>7}",
    ]
    for key, m in r["memory"].items():
        name, rec = key.rsplit("_", 1)
        label = f"{name} log, {'recording' if rec == 'log' else '--no-log'}"
        lines.append(f"  {label:<22} {m['log_minutes']:>8.2f} {m['log_bytes'] / (1 << 20):>8.2f} "
                     f"{m['max_rss_mib']:>13.1f} {m['replay_speed_x']:>8} {m['wall_time_s']:>7.1f}")
    lines.append("")
    lines.append(f"  {'log size':<22} {'minutes':>8} {'MiB':>8} {'MiB/min':>8}")
    for name, s in r["log_size"].items():
        lines.append(f"  {name:<22} {s['sim_time_s'] / 60:>8.2f} {s['bytes'] / (1 << 20):>8.2f} {s['mib_per_minute']:>8.3f}")
    lines.append("")
    lines.append(f"  {'60 s wall clock':<22} {'late med':>9} {'late p99':>9} {'late max':>9} {'tick med':>9} {'tick p99':>9}  (us)")
    for name, s in r["lateness"].items():
        lines.append(f"  {name:<22} {s['lateness_us_median']:>9} {s['lateness_us_p99']:>9} {s['lateness_us_max']:>9} "
                     f"{s['tick_us_median']:>9} {s['tick_us_p99']:>9}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.bench.logs", description=__doc__.split("\n", 1)[0])
    p.add_argument("--long-minutes", type=float, default=60.0, metavar="M", help="length of the long log (default 60)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write every number as JSON")
    p.add_argument("--work-dir", type=Path, default=None, metavar="DIR", help="where the logs go (default /tmp/bench_logs_*)")
    p.add_argument("--keep", action="store_true", help="keep the recorded logs")
    args = p.parse_args(argv)
    if not args.long_minutes > 0:
        print(f"bench_logs: --long-minutes must be positive, got {args.long_minutes}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        work = args.work_dir or Path(tempfile.mkdtemp(prefix="bench_logs_", dir="/tmp"))
        work.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"bench_logs: {args.work_dir}: cannot make the work directory ({exc.strerror or exc})", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        result = bench(work, args.long_minutes)
        result["work_dir"] = str(work)
        if args.json is not None:
            try:
                args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
            except OSError as exc:
                raise BenchError(f"{args.json}: cannot write the JSON ({exc.strerror or exc})") from None
    except BenchError as exc:
        print(f"bench_logs: {exc}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        if not args.keep and args.work_dir is None:
            shutil.rmtree(work, ignore_errors=True)
    print(format_table(result))
    return EXIT_OK


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("logs", main))
