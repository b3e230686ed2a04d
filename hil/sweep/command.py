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
    """``[#####.....] 120/1000  3.2 runs/s  12 failed  ETA 4m35s`` on stderr (a line a minute off a terminal)."""

    def __init__(self, total: int, out: TextIO, enabled: bool) -> None:
        self.total, self.out, self.enabled = total, out, enabled
        self.tty = out.isatty()
        self.t0 = time.monotonic()
        self.last = 0.0
        self.done = self.failed = 0

    def step(self, failed: bool) -> None:
        self.done += 1
        self.failed += failed
        now = time.monotonic()
        if self.enabled and (self.tty or now - self.last >= 60 or self.done == self.total):
            self.last = now
            rate = self.done / max(now - self.t0, 1e-9)
            left = (self.total - self.done) / rate if rate > 0 else 0.0
            bar = "#" * int(30 * self.done / self.total)
            line = (f"[{bar:.<30}] {self.done}/{self.total}  {rate:.2f} runs/s  {self.failed} failed  "
                    f"ETA {int(left // 60)}m{int(left % 60):02d}s")
            self.out.write(("\r" + line) if self.tty else line + "\n")
            if self.tty and self.done == self.total:
                self.out.write("\n")
            self.out.flush()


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


def execute(rows: list[Row], engine_name: str, address: str | None, jobs: int | None, timeout_s: float,
            journal: Journal, summaries: Path | None, progress: Progress, *,
            fn: Callable[..., dict[str, Any]] = run_row, grace_s: float = HARD_GRACE_S) -> None:
    """Run ``rows`` on the engine (``fn``: ``run_row``, or a stand-in in the tests), each finished row
    into the journal at once; a run with no answer in ``2 timeout_s + grace_s`` is killed."""
    engine = start(engine_name, address, jobs)
    code = row_code()
    config_bytes = {row.key: pickle.dumps(row.config) for row in rows}
    try:
        queue = list(rows)
        in_flight: dict[Any, tuple[Row, float]] = {}
        limit = 2 * engine.slots  # a row waits at most one run on the engine, so its hard limit holds
        hard_s = 2 * timeout_s + grace_s
        while queue or in_flight:
            while queue and len(in_flight) < limit:
                row = queue.pop(0)
                handle = engine.submit(fn, config_bytes[row.key], code, row.mission.text, row.mission.path,
                                       row.seed, row.sea_state, timeout_s)
                in_flight[handle] = (row, time.monotonic())
            for handle in engine.wait(list(in_flight), timeout_s=1.0):
                row, _ = in_flight.pop(handle)
                try:
                    outcome = engine.result(handle)
                except Exception as exc:  # noqa: BLE001 - the worker died under the run: a row with its error
                    result = _error_row(row, "crashed", f"{type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
                else:
                    if summaries is not None and outcome.get("summary") is not None:
                        (summaries / f"{row.key}.json").write_text(json.dumps(outcome["summary"], indent=1) + "\n")
                    result = _table_row(row, outcome)
                journal.add(result)
                progress.step(result["exit_code"] != 0 or bool(result.get("failsafe_count")))
            now = time.monotonic()
            for handle, (row, t_sub) in list(in_flight.items()):
                if now - t_sub > hard_s:
                    engine.kill(handle)
                    del in_flight[handle]
                    journal.add(_error_row(row, "hung", f"no answer in {hard_s:g} s: the run was killed"))
                    progress.step(True)
    finally:
        engine.close()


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
        rows = list({r.key: r for r in build_rows(args.config, missions, seeds, args.sea_states, sets)}.values())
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
    retry = {"crashed", "timeout", "hung"} if args.retry_errors else set()
    retry.add("other_code")  # never ran: a worker of other code refused it
    todo = [r for r in rows if r.key not in journal.rows or journal.rows[r.key]["status"] in retry]
    summaries = out / "summaries" if args.keep_summaries else None
    if summaries is not None:
        summaries.mkdir(exist_ok=True)
    print(f"hil sweep: {len(rows)} runs, {len(rows) - len(todo)} already in {out}, {len(todo)} to run "
          f"on {args.engine}{' at ' + args.address if args.address else ''}", file=sys.stderr)
    progress = Progress(len(todo), sys.stderr, enabled=not args.no_progress and bool(todo))
    try:
        if todo:
            execute(todo, args.engine, args.address, args.jobs, args.timeout, journal, summaries, progress)
    except EngineError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    finally:
        journal.close()
    table = [journal.rows[r.key] for r in rows]
    write_tables(out, table)
    from hil.sweep.report import write_report

    write_report(out / "report.html", table, [k for k, _ in sets])
    bad = [r for r in table if r["exit_code"] != 0 or r.get("failsafe_count")]
    print(f"hil sweep: {len(table) - len(bad)}/{len(table)} runs completed their mission without a failsafe; "
          f"{out / 'runs.parquet'}, {out / 'runs.csv'}, {out / 'report.html'}", file=sys.stderr)
    return EXIT_OK if not bad else EXIT_FAILED
