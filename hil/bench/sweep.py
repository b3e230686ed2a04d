"""The sweep's engine, measured: Dask distributed against Ray on this machine, then ``hil sweep``
itself on 1000 runs, embedded and on a two-worker cluster joined by ``--address``.

    python -m hil.bench.sweep [--runs N] [--duration S] [--repeat N] [--big N] [--big-duration S] [--no-big]

1. Start-up: from nothing to a cluster of one worker per core that has run a task on every
   worker (the workers' imports of the simulator included), and the memory (RSS) of every
   process the engine started, warm, next to this process's.
2. Overhead per run: the same N rows (the default mission, sea state 2, seeds 1..N, each cut to
   ``--duration`` simulated seconds: ``hil.sweep.task.run_row``, what ``hil sweep`` runs) in a
   plain sequential loop in this process and on each engine with ONE worker (so the difference
   is the engine's cost alone, not the second core), warm, in turn ``--repeat`` times (the
   fastest of each kept); overhead = (engine - loop) / N, and as a share of a run, split into
   dispatch (engine wall time less the runs' own) and the run itself slower inside a worker.
   And with one worker per core, against the loop: the speed-up.
3. ``hil sweep`` on ``--big`` rows (seeds x sea states 0-3, ``--big-duration`` simulated seconds
   each), embedded, then the same sweep on ``dask scheduler`` + ``dask worker --nworkers 2`` joined
   with ``--address``: wall time, rate, and the time per run against the loop's.

The machine is shared: the load average before and after each part is printed with it.
"""

from __future__ import annotations

import argparse
import math
import os
import pickle
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from hil.bench.publish import REPO_ROOT, run_published
from hil.core.config import DEFAULT_MISSION
from hil.core.configuration import with_values
from hil.sim.config import load_config
from hil.sweep.engines import WORKER_ENV, start
from hil.sweep.task import row_code, run_row


def _load() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def _tree_rss_mb(root: psutil.Process) -> tuple[float, float]:
    """(this process's RSS, the RSS of every process below it), MiB."""
    own = root.memory_info().rss
    kids = 0
    for p in root.children(recursive=True):
        try:
            kids += p.memory_info().rss
        except psutil.Error:
            pass
    return own / 2**20, kids / 2**20


def _warm(engine, n: int, args: tuple) -> None:
    """Run ``n`` rows at once, so that every worker has imported and built a simulation."""
    handles = [engine.submit(run_row, *args) for _ in range(n)]
    while handles:
        for h in engine.wait(handles, 5.0):
            engine.result(h)
            handles.remove(h)


def _timed_batch(engine, rows: list[tuple]) -> tuple[float, float]:
    """(wall time of the batch, the sum of the runs' own wall times inside the workers)."""
    t0 = time.perf_counter()
    handles = [engine.submit(run_row, *r) for r in rows]
    pending, inside = list(handles), 0.0
    while pending:
        for h in engine.wait(pending, 5.0):
            out = engine.result(h)
            assert out["status"] in ("ok", "incomplete"), out
            inside += out["run_wall_s"]
            pending.remove(h)
    return time.perf_counter() - t0, inside


def engine_part(runs: int, duration: float, repeat: int) -> None:
    cfg = with_values(load_config(None), {"scenario.duration_s": duration}, "bench")
    text = Path(DEFAULT_MISSION).read_text()
    config, code = pickle.dumps(cfg), row_code()
    rows = [(config, code, text, str(DEFAULT_MISSION), seed, 2, None) for seed in range(1, runs + 1)]
    cores = os.cpu_count() or 1
    print(f"## Engines: {runs} runs of the default mission, sea state 2, {duration:g} simulated s each; "
          f"each batch {repeat} times, the fastest kept ({_load()})")

    def loop() -> float:
        t0 = time.perf_counter()
        for r in rows:
            run_row(*r)
        return time.perf_counter() - t0

    me = psutil.Process()
    base_rss, _ = _tree_rss_mb(me)
    for name in ("dask", "ray"):
        for jobs in (1, cores):
            t0 = time.perf_counter()
            engine = start(name, None, jobs)
            _warm(engine, 2 * jobs, rows[0])
            t_start = time.perf_counter() - t0
            own, kids = _tree_rss_mb(me)
            t_seq, t_run, inside = math.inf, math.inf, 0.0
            for _ in range(repeat):  # the loop and the engine in turn, so both see the same load
                t_seq = min(t_seq, loop())
                t, t_in = _timed_batch(engine, rows)
                if t < t_run:
                    t_run, inside = t, t_in
            t1 = time.perf_counter()
            engine.close()
            t_close = time.perf_counter() - t1
            per = t_seq / runs
            if jobs == 1:
                over = (t_run - t_seq) / runs
                what = (f"overhead {over * 1000:+.1f} ms a run = {100 * over / per:+.1f} % of a run "
                        f"(dispatch {1000 * (t_run - inside) / runs:.1f} ms, the run itself inside the worker "
                        f"{100 * (inside - t_seq) / t_seq:+.1f} %)")
            else:
                what = f"speed-up {t_seq / t_run:.2f}x on {jobs} workers (efficiency {100 * t_seq / t_run / jobs:.0f} %)"
            print(f"{name:4s} {jobs} worker(s): start-up (warm) {t_start:.2f} s, shutdown {t_close:.2f} s; "
                  f"memory {kids:.0f} MiB in its processes + {own - base_rss:+.0f} MiB here; loop {t_seq:.2f} s "
                  f"({per * 1000:.0f} ms a run), engine {t_run:.2f} s: {what}")
    print(f"({_load()})")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sweep(args: list[str], out: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "hil", "sweep", *args, "--no-progress", "-o", str(out)],
                          cwd=REPO_ROOT, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode == 2:
        raise SystemExit(f"hil sweep failed: {done.stderr.strip()}")
    return wall, done.returncode


def big_part(n: int, duration: float) -> None:
    seeds = max(1, n // 4)
    common = ["--seeds", f"1-{seeds}", "--sea-states", "0", "1", "2", "3", "--set", f"scenario.duration_s={duration:g}"]
    shown = "hil sweep " + " ".join(common) + " -o DIR"
    cmd_rows = seeds * 4
    cfg = with_values(load_config(None), {"scenario.duration_s": duration}, "bench")
    text = Path(DEFAULT_MISSION).read_text()
    k = 8
    t0 = time.perf_counter()
    for seed in range(1, k + 1):
        run_row(pickle.dumps(cfg), row_code(), text, str(DEFAULT_MISSION), seed, seed % 4, None)
    per = (time.perf_counter() - t0) / k
    print(f"\n## hil sweep: {cmd_rows} runs (default mission, seeds 1-{seeds} x sea states 0-3, {duration:g} simulated s each)")
    print(f"a run in a sequential loop here: {per * 1000:.0f} ms (mean of {k}); {cmd_rows} of them: {cmd_rows * per:.0f} s")
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), **WORKER_ENV}
    with tempfile.TemporaryDirectory() as tmp:
        print(f"({_load()})")
        wall, rc = _sweep(common, Path(tmp) / "embedded")
        print(f"embedded (2 workers): `{shown}`: {wall:.0f} s wall = {cmd_rows / wall:.2f} runs/s, "
              f"{wall / cmd_rows * 1000:.0f} ms a run; x2 workers / loop = {2 * wall / (cmd_rows * per):.2f} (exit {rc})")
        print(f"({_load()})")
        port = _free_port()
        address = f"tcp://127.0.0.1:{port}"
        dask = str(Path(sys.executable).parent / "dask")
        procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                  env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        try:
            time.sleep(3)
            procs.append(subprocess.Popen([dask, "worker", address, "--nworkers", "2", "--nthreads", "1", "--no-dashboard"],
                                          env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
            time.sleep(5)
            wall, rc = _sweep([*common, "--address", address], Path(tmp) / "joined")
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in procs:
                p.wait(timeout=60)
        print(f"`dask scheduler` + `dask worker --nworkers 2 --nthreads 1`, `{shown} --address {address}`: "
              f"{wall:.0f} s wall = {cmd_rows / wall:.2f} runs/s (exit {rc})")
        a = Path(tmp) / "embedded" / "runs.csv"
        b = Path(tmp) / "joined" / "runs.csv"
        print(f"the two sweeps' tables: {sum(1 for _ in a.open()) - 1} and {sum(1 for _ in b.open()) - 1} rows")
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"({_load()})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.sweep", description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=16, help="rows of the engine comparison")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds of each of those rows")
    ap.add_argument("--big", type=int, default=1000, help="rows of the hil sweep measurement")
    ap.add_argument("--big-duration", type=float, default=10.0, help="simulated seconds of each of those rows")
    ap.add_argument("--repeat", type=int, default=3, help="times each batch of the engine comparison is run")
    ap.add_argument("--no-big", action="store_true")
    args = ap.parse_args(argv)
    engine_part(args.runs, args.duration, args.repeat)
    if not args.no_big:
        big_part(args.big, args.big_duration)
    return 0


if __name__ == "__main__":
    raise SystemExit(run_published("sweep", main))
