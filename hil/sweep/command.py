"""``hil sweep``: the command line and the loop that hands rows to the engine.

    hil sweep [--missions FILE_OR_DIR ...] [--generate KIND:N|KIND:A-B ...] [--seeds A-B] [--sea-states 0 1 2 3]
              [--set KEY=V1,V2,... ...] [--config FILE] [--engine dask|ray] [--address ADDR] [--jobs N]
              [--timeout SECONDS] [--retry-errors] [--keep-summaries] -o DIR

Exit 0 when every run completed its mission without a failsafe, 1 otherwise, 2 for bad input
(one line on stderr, before anything runs).  docs/sweeps.md says more.
"""

from __future__ import annotations

import argparse
import json
import math
import pickle
import shlex
import sys
import time
from pathlib import Path
from typing import Any, Callable, TextIO

from hil.sweep.engines import ENGINES, EngineError, preflight, start
from hil.sweep.grid import (GridError, MissionFile, Row, build_rows, check_rows, load_missions, parse_seeds,
                            parse_sets, seed_range)
from hil.sweep.table import Journal, make_row, write_tables
from hil.sweep.task import row_code, run_row

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
HARD_GRACE_S = 30.0  # beyond twice the timeout (a queued row waits at most one run): the run is hung


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--missions", nargs="+", type=Path, default=[], metavar="FILE_OR_DIR",
                   help="missions (.plan files, or directories of them; default configs/missions/default.plan)")
    p.add_argument("--generate", nargs="+", default=[], metavar="KIND:N",
                   help="N generated missions of KIND (hil missions generate, seeds 1..N; KIND:A-B: seeds A..B), "
                        "written to DIR/missions/")
    p.add_argument("--seeds", default="1", metavar="A-B", help="seeds: A-B, N or A,B,C (default 1)")
    p.add_argument("--sea-states", nargs="+", type=int, default=None, metavar="N",
                   help="sea states 0..4 (default the config's scenario.sea_state)")
    p.add_argument("--set", nargs="+", action="extend", default=[], dest="sets", metavar="KEY=V1,V2,...",
                   help="sweep a config field over values, e.g. supervisor.heading.lambda_h=0.2,0.3,0.45")
    p.add_argument("--config", type=Path, default=None, help="TOML config (default configs/default.toml)")
    p.add_argument("--engine", choices=sorted(ENGINES), default="dask")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="join a running cluster (dask: tcp://HOST:8786; ray: HOST:6379) instead of an embedded one")
    p.add_argument("--jobs", type=int, default=None, metavar="N", help="embedded cluster's workers (default: cores)")
    p.add_argument("--timeout", type=float, default=1800.0, metavar="SECONDS",
                   help="per-run wall-clock limit (default 1800): the run is stopped and is a row with its error")
    p.add_argument("--retry-errors", action="store_true", help="rerun the rows that crashed or timed out")
    p.add_argument("--keep-summaries", action="store_true", help="also write each run's summary to DIR/summaries/KEY.json")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("-o", "--output", type=Path, required=True, metavar="DIR")


def _generator_seeds(spec: str, text: str) -> range | None:
    """``N`` -> seeds 1..N; ``A-B`` -> seeds A..B; None if neither; an empty range, or one past the
    largest seed or ``MAX_ROWS``, is refused as ``--seeds`` refuses it."""
    first, sep, last = text.partition("-")
    if not sep:
        first, last = "1", text
    if not (first.isdigit() and last.isdigit()) or int(first) < 1:
        return None
    seeds = seed_range(f"--generate {spec}", text, int(first), int(last))
    check_rows(f"--generate {spec}", len(seeds))
    return seeds


def _generated(specs: list[str], directory: Path) -> list[MissionFile]:
    """``KIND:N``: N missions of KIND with seeds 1..N (``KIND:A-B``: seeds A..B;
    ``hil.sim.missions_gen``'s defaults), to be written to ``DIR/missions/KIND-SEED.plan`` once the
    whole sweep has been validated."""
    import hashlib

    from hil.sim.missions_gen import KINDS, GenerateError, generate, plan_text

    out = []
    for spec in specs:
        kind, sep, count = spec.partition(":")
        seeds = _generator_seeds(spec, count) if sep else None
        if kind not in KINDS or seeds is None:
            raise GridError(f"--generate: expected KIND:N or KIND:A-B with KIND one of {', '.join(KINDS)}, "
                            f"got {spec!r}")
        for seed in seeds:
            path = directory / "missions" / f"{kind}-{seed}.plan"
            try:
                text = plan_text(generate(kind, seed=seed), str(path))
            except GenerateError as exc:
                raise GridError(f"--generate {spec}: {exc}") from None
            command = " ".join(shlex.quote(a) for a in ["hil", "missions", "generate", kind, "--seed", str(seed),
                                                         "-o", str(path)])
            out.append(MissionFile(str(path), text, hashlib.sha256(text.encode()).hexdigest(), command))
    return out


class Progress:
    """``[#####.....] 120/1000  3.20 runs/s  12 failed  elapsed 6m15s  ETA 4m35s`` on stderr: redrawn
    in place every second on a terminal (``waiting for workers`` while the cluster has none), a line
    a minute otherwise (and at the end), whether or not a run finished in that minute."""

    TTY_EVERY_S, PIPE_EVERY_S = 1.0, 60.0

    def __init__(self, total: int, out: TextIO, enabled: bool, clock: Callable[[], float] = time.monotonic) -> None:
        self.total, self.out, self.enabled, self.clock = total, out, enabled, clock
        self.tty = out.isatty()
        self.t0 = clock()
        self.last = -math.inf if self.tty else self.t0  # off a terminal: the first line a minute in
        self.done = self.failed = 0
        self.waiting = False
        self.drawn = False

    def step(self, failed: bool) -> None:
        self.done += 1
        self.failed += failed
        self.tick(self.waiting, force=self.done == self.total)

    def line(self, now: float) -> str:
        elapsed = now - self.t0
        rate = self.done / elapsed if elapsed > 0 else 0.0
        eta = f"ETA {_mmss((self.total - self.done) / rate)}" if rate > 0 else "ETA -"
        bar = "#" * int(30 * self.done / self.total)
        return (f"[{bar:.<30}] {self.done}/{self.total}  {rate:.2f} runs/s  {self.failed} failed  "
                f"elapsed {_mmss(elapsed)}  {'waiting for workers' if self.waiting else eta}")

    def tick(self, waiting: bool = False, force: bool = False) -> None:
        """Redraw if its time has come (each second on a terminal, each minute off one)."""
        self.waiting = waiting
        now = self.clock()
        if not self.enabled or not (force or now - self.last >= (self.TTY_EVERY_S if self.tty else self.PIPE_EVERY_S)):
            return
        self.last = now
        self.out.write(("\r\x1b[K" + self.line(now)) if self.tty else self.line(now) + "\n")
        self.drawn = True
        self.out.flush()

    def finish(self) -> None:
        """End the terminal's redrawn line, so what follows starts on a line of its own."""
        if self.enabled and self.tty and self.drawn:
            self.out.write("\n")
            self.out.flush()
            self.drawn = False


def _mmss(seconds: float) -> str:
    seconds = max(0.0, seconds)
    return f"{int(seconds // 60)}m{int(seconds % 60):02d}s"


def _table_row(row: Row, outcome: dict[str, Any]) -> dict[str, Any]:
    """A finished run's table row, with the summary's ``stopped_by`` (done, safe, duration, ceiling,
    stop: which rule ended the run; a text, so not among the summary's numbers) when it has one."""
    result = make_row(row.identity(), outcome)
    stopped_by = (outcome.get("summary") or {}).get("stopped_by")
    if stopped_by is not None:
        result["stopped_by"] = stopped_by
    return result


def _error_row(row: Row, status: str, error: str) -> dict[str, Any]:
    return make_row(row.identity(), {"exit_code": EXIT_FAILED, "status": status, "error": error})


def _unable(engine: Any) -> tuple[dict[str, str], int]:
    return engine.unable() if hasattr(engine, "unable") else ({}, 0)


def _crashed_row(engine: Any, row: Row, exc: Exception) -> dict[str, Any]:
    """A row whose worker died under it; when a worker cannot import this project (Dask's
    ``KilledWorker`` then hides the cause), the row's error says which and why, and if none of
    the workers can, the row never ran: ``other_code``, retried by the next run."""
    error = f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}"
    if type(exc).__name__ != "KilledWorker":
        return _error_row(row, "crashed", error)
    bad, answered = _unable(engine)
    if not bad:
        return _error_row(row, "crashed", error)
    why = "; ".join(f"{w}: {' '.join(e.split())[:200]}" for w, e in sorted(bad.items()))
    status = "other_code" if len(bad) == answered else "crashed"
    return _error_row(row, status, f"a worker cannot import this project ({why}); {error}")


NO_WORKERS_S = 60.0  # a cluster without a worker this long stops the sweep


def execute(rows: list[Row], engine_name: str, address: str | None, jobs: int | None, timeout_s: float,
            journal: Journal, summaries: Path | None, progress: Progress, *,
            fn: Callable[..., dict[str, Any]] = run_row, grace_s: float = HARD_GRACE_S,
            no_workers_s: float = NO_WORKERS_S) -> bool:
    """Run ``rows`` on the engine (``fn``: ``run_row``, or a stand-in in the tests), each finished row
    into the journal at once; a run with no answer in ``2 timeout_s + grace_s`` (not counting the
    time the cluster had no worker) is killed.  False if the cluster had no worker for
    ``no_workers_s``, or the engine itself is lost (``Engine.gone``): the sweep stopped there, the
    unfinished rows left out of the journal."""
    engine = start(engine_name, address, jobs)
    code = row_code()
    config_bytes = {row.key: pickle.dumps(row.config) for row in rows}
    in_flight: dict[Any, tuple[Row, float]] = {}
    try:
        for worker, error in sorted(_unable(engine)[0].items()):
            print(f"hil sweep: worker {worker} cannot import this project: {' '.join(error.split())[:200]}",
                  file=sys.stderr)
        queue = list(rows)
        hard_s = 2 * timeout_s + grace_s
        polled = -math.inf
        idle_since: float | None = None
        while queue or in_flight:
            while queue and len(in_flight) < 2 * engine.slots:  # a row waits at most one run: its hard limit holds
                row = queue.pop(0)
                handle = engine.submit(fn, config_bytes[row.key], code, row.mission.text, row.mission.path,
                                       row.seed, row.sea_state, timeout_s)
                in_flight[handle] = (row, time.monotonic())
            for handle in engine.wait(list(in_flight), timeout_s=1.0):
                row, _ = in_flight.pop(handle)
                try:
                    outcome = engine.result(handle)
                except Exception as exc:  # noqa: BLE001 - the worker died under the run: a row with its error
                    why = engine.gone(exc)
                    if why is not None:  # not the run's doing: it and the rest are left for the next run
                        progress.finish()
                        print(f"hil sweep: the {engine.name} cluster is gone ({why}): stopping; "
                              f"{len(queue) + len(in_flight) + 1} runs not done are left for the next run",
                              file=sys.stderr)
                        return False
                    result = _crashed_row(engine, row, exc)
                else:
                    if summaries is not None and outcome.get("summary") is not None:
                        (summaries / f"{row.key}.json").write_text(json.dumps(outcome["summary"], indent=1) + "\n")
                    result = _table_row(row, outcome)
                journal.add(result)
                progress.step(result["exit_code"] != 0 or bool(result.get("failsafe_count")))
            now = time.monotonic()
            if now - polled >= 1.0:  # the cluster's workers, once a second
                idle = engine.workers() == 0
                if idle and idle_since is not None:  # no run can be hung while none can run
                    in_flight = {h: (r, t + now - polled) for h, (r, t) in in_flight.items()}
                idle_since = (idle_since or now) if idle else None
                polled = now
                if idle_since is not None and now - idle_since >= no_workers_s:
                    progress.finish()
                    print(f"hil sweep: the cluster has had no worker for {no_workers_s:g} s: stopping; "
                          f"{len(queue) + len(in_flight)} runs not done are left for the next run", file=sys.stderr)
                    return False
                progress.tick(waiting=idle_since is not None)
            for handle, (row, t_sub) in list(in_flight.items()):
                if now - t_sub > hard_s:
                    engine.kill(handle)
                    del in_flight[handle]
                    journal.add(_error_row(row, "hung", f"no answer in {hard_s:g} s: the run was killed"))
                    progress.step(True)
        return True
    finally:
        for handle in in_flight:  # stopped early (no workers, Ctrl+C): nothing is left running for us
            try:
                engine.cancel(handle)
            except Exception:  # noqa: BLE001,S110 - the engine may already be gone
                pass
        progress.finish()
        engine.close()


EXIT_INTERRUPTED = 130  # Ctrl+C: the shell's convention
ERRORS = ("crashed", "timeout", "hung")  # rows kept like the others: --retry-errors reruns them


def run(args: argparse.Namespace) -> int:
    out: Path = args.output
    try:
        if out.exists() and not out.is_dir():
            raise GridError(f"-o {out}: exists and is not a directory")
        if args.jobs is not None and args.jobs < 1:
            raise GridError(f"--jobs must be at least 1, got {args.jobs}")
        if args.jobs is not None and args.address is not None:
            raise GridError("--jobs sizes the embedded cluster: with --address the cluster's own workers run the rows")
        if not args.timeout > 0:
            raise GridError(f"--timeout must be positive, got {args.timeout}")
        seeds = parse_seeds(args.seeds)
        sets = parse_sets(args.sets)
        missions = load_missions(args.missions) + _generated(args.generate, out)
        # Every row as asked, in order; rows of one key (two mission files of the same content, say)
        # are one run, listed under each of their names.
        rows = build_rows(args.config, missions, seeds, args.sea_states, sets)
        preflight(args.engine, args.address)
        out.mkdir(parents=True, exist_ok=True)
        for m in missions:
            if m.path.startswith(str(out / "missions")):
                Path(m.path).parent.mkdir(exist_ok=True)
                Path(m.path).write_text(m.text, encoding="utf-8")
    except (GridError, EngineError) as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"hil: {out}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT
    journal = Journal(out)
    retry = set(ERRORS) if args.retry_errors else set()
    retry.add("other_code")  # never ran: a worker of other code refused it
    runs = list({r.key: r for r in rows}.values())
    todo = [r for r in runs if r.key not in journal.rows or journal.rows[r.key]["status"] in retry]
    summaries = out / "summaries" if args.keep_summaries else None
    if summaries is not None:
        summaries.mkdir(exist_ok=True)
    print(f"hil sweep: {len(rows)} runs, {len(rows) - len(todo)} already in {out}, {len(todo)} to run "
          f"on {args.engine}{' at ' + args.address if args.address else ''}", file=sys.stderr)
    same: dict[str, list[str]] = {}
    for m in missions:
        same.setdefault(m.sha, []).append(m.path)
    for paths in same.values():
        if len(paths) > 1:
            print(f"hil sweep: {', '.join(paths)} are the same mission: each run once, listed under each name",
                  file=sys.stderr)
    progress = Progress(len(todo), sys.stderr, enabled=not args.no_progress and bool(todo))
    complete, interrupted = True, False
    try:
        if todo:
            complete = execute(todo, args.engine, args.address, args.jobs, args.timeout, journal, summaries, progress)
    except EngineError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        interrupted = True
    finally:
        journal.close()
    # The numbers from the journal, what was run (mission name and path, commands) from this sweep.
    table = [{**journal.rows[r.key], **r.identity()} for r in rows if r.key in journal.rows]
    write_tables(out, table)
    from hil.sweep.report import write_report

    write_report(out / "report.html", table, [k for k, _ in sets])
    bad = [r for r in table if r["exit_code"] != 0 or r.get("failsafe_count")]
    print(f"hil sweep: {len(table) - len(bad)}/{len(table)} runs completed their mission without a failsafe; "
          f"{out / 'runs.parquet'}, {out / 'runs.csv'}, {out / 'report.html'}", file=sys.stderr)
    errors = [r for r in table if r["status"] in ERRORS]
    if errors:
        ran = {t.key for t in todo}
        earlier = sum(r["key"] not in ran for r in errors)
        print(f"hil sweep: {len(errors)} runs timed out, crashed or hung"
              + (f" ({earlier} of them in an earlier run into {out}, kept whatever --timeout is now)" if earlier else "")
              + ": --retry-errors reruns them", file=sys.stderr)
    if interrupted or not complete:
        left = len({r.key for r in rows} - journal.rows.keys())
        print(f"hil sweep: {'interrupted' if interrupted else 'stopped'}: {len(table)} of {len(rows)} rows in the "
              f"tables; the same command runs the {left} left", file=sys.stderr)
        return EXIT_INTERRUPTED if interrupted else EXIT_FAILED
    return EXIT_OK if not bad else EXIT_FAILED
