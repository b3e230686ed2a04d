"""What the machine itself allows on the wall clock: the wake-up latency of a loop that does nothing
(``make bench-platform``), the floor under the stack's own lateness (``hil.bench.speed``).

    python -m hil.bench.platform [--minutes M] [--rates HZ ...] [--no-load-runs] [--json FILE]

``cyclictest`` (Debian's ``rt-tests``, the Linux real-time project's latency test) runs one thread
as the stack's loop runs: ``SCHED_FIFO`` at the loop's priority (``[loop] priority``, 50), pinned
to the CPU the loop takes (the last), memory locked, sleeping to absolute deadlines at each rate
for ``--minutes``; once alone and once beside a busy process on the other CPU (the same load as
``hil.bench.speed``).  Per run: its wake-up latency (median, p99, p99.9, max, us, from its
histogram at 1 us), the wake-ups later than 1 ms, and the host's steal time on each CPU.  A
deadline the machine cannot keep for a C loop that does nothing, the stack's Python loop cannot
keep either: compare the two sections' worst ticks, not only the targets.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from hil.bench.speed import beside_load
from hil.core.realtime import loop_cpu
from hil.sim.config import load_config

HISTOGRAM_US = 20000  # cyclictest's histogram: 1 us bins up to 20 ms, the rest counted as overflows


def percentile_us(histogram: dict[int, int], overflows: int, q: float) -> float | None:
    """The ``q`` quantile (0..1) of a latency histogram of 1 us bins; None if it is in the overflows."""
    total = sum(histogram.values()) + overflows
    if total == 0:
        return None
    rank, seen = q * total, 0
    for us in sorted(histogram):
        seen += histogram[us]
        if seen >= rank:
            return float(us)
    return None


def parse_cyclictest(text: str) -> dict[str, Any]:
    """cyclictest's ``-q -h N`` output: the histogram (``us count`` lines), the max, the overflows."""
    histogram: dict[int, int] = {}
    for line in text.splitlines():
        m = re.fullmatch(r"(\d+)\s+(\d+)", line.strip())
        if m and int(m[2]):
            histogram[int(m[1])] = int(m[2])
    found = re.search(r"^# Max Latencies:\s+(\d+)", text, re.MULTILINE)
    over = re.search(r"^# Histogram Overflows:\s+(\d+)", text, re.MULTILINE)
    if found is None:
        raise ValueError("no '# Max Latencies' line in cyclictest's output")
    overflows = int(over[1]) if over else 0
    return {
        "wakeups": sum(histogram.values()) + overflows,
        "median": percentile_us(histogram, overflows, 0.5), "p99": percentile_us(histogram, overflows, 0.99),
        "p99_9": percentile_us(histogram, overflows, 0.999), "max": float(found[1]),
        "over_1ms": sum(n for us, n in histogram.items() if us > 1000) + overflows,
    }


def cyclictest(rate_hz: float, minutes: float, priority: int, cpu: int | None) -> dict[str, Any]:
    exe = shutil.which("cyclictest")
    if exe is None:
        raise RuntimeError("cyclictest is not installed (Debian's rt-tests: `make install` installs it "
                           "where it may, scripts/install-system-packages)")
    argv = [exe, "--mlockall", f"--priority={priority}", *([f"--affinity={cpu}"] if cpu is not None else []),
            "--threads=1",
            f"--interval={round(1e6 / rate_hz)}", f"--duration={max(1, round(minutes * 60))}", "--quiet",
            f"--histogram={HISTOGRAM_US}"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=minutes * 60 + 120)
    if done.returncode != 0:
        raise RuntimeError(f"cyclictest exited {done.returncode}: {done.stderr.strip()[-300:]}")
    return {**parse_cyclictest(done.stdout), "command": " ".join(["cyclictest", *argv[1:]])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m hil.bench.platform", description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=10.0, help="length of each run (default 10)")
    p.add_argument("--rates", type=float, nargs="+", default=[100.0, 1000.0], metavar="HZ")
    p.add_argument("--no-load-runs", action="store_true", help="skip the runs with a competing CPU load")
    p.add_argument("--json", type=Path, default=None, metavar="FILE")
    a = p.parse_args(argv)
    if not a.minutes > 0 or not all(r > 0 for r in a.rates):
        print("hil.bench.platform: --minutes and --rates must be positive", file=sys.stderr)
        return 2
    loop = load_config(None).loop  # the default config's, as the stack's wall-clock runs take them
    priority = loop.priority
    cpu = loop_cpu(loop.cpu)
    runs = []
    try:
        for rate in a.rates:
            for load in (False,) if a.no_load_runs else (False, True):
                print(f"[bench_platform] {a.minutes:g} min at {rate:g} Hz{' with a CPU load' if load else ''}",
                      file=sys.stderr, flush=True)
                run, steal = beside_load(lambda: cyclictest(rate, a.minutes, priority, cpu), load)
                runs.append({**run, "rate_hz": rate, "load": load, "host_steal_ms": steal})
    except (RuntimeError, ValueError, subprocess.TimeoutExpired) as exc:
        print(f"hil.bench.platform: {exc}", file=sys.stderr)
        return 1
    print("| cyclictest wake-up latency (us) | median / p99 / p99.9 / max | later than 1 ms | the host took |")
    print("|---|---|---|---|")
    for r in runs:
        where = f"{r['rate_hz']:g} Hz, {a.minutes:g} min{', CPU load on the other core' if r['load'] else ''}"
        took = ", ".join(f"{ms:g} ms of {c}" for c, ms in r["host_steal_ms"].items())
        quantiles = " / ".join("over 20 ms" if r[k] is None else f"{r[k]:g}" for k in ("median", "p99", "p99_9", "max"))
        print(f"| {where} | {quantiles} | "
              f"{r['over_1ms']} of {r['wakeups']} | {took} |")
    print(f"\nOne thread, SCHED_FIFO priority {priority}, {'any CPU' if cpu is None else f'CPU {cpu}'}, "
          "memory locked, absolute deadlines: "
          f"`{runs[0]['command']}` (and the other rates' intervals).")
    if a.json is not None:
        a.json.write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("platform", main))
