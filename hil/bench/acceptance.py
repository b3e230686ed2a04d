"""Issue 15's tracking targets over the mission suite and generated random missions, by ``hil sweep``.

    python -m hil.bench.acceptance [--seeds A-B] [--random N] [--random-from SEED] [--spread] [--no-suite]
                                   [--sea-states 0 1 2 3] [--config FILE] [--jobs N] -o DIR

Sweeps, each the ``hil sweep`` command a user runs (printed with the results; rerunning this into
the same DIR resumes them):

1. the suite ``configs/missions/suite/`` over ``--seeds`` (default 1-5) and ``--sea-states``
   (``--no-suite``: not run);
2. ``--random N`` missions of ``hil missions generate random`` (seeds ``--random-from`` on, default
   1..N: 8 waypoints, turns up to 180 deg, legs 30-1000 m), one simulation seed each, over the same
   sea states; with ``--spread`` each mission at one sea state instead of all (the seeds split
   into consecutive blocks, one per sea state, one sweep each): N runs rather than N x sea states,
   for more routes in the same time.

From the sweeps' ``runs.csv`` it prints the targets (every mission completes with no failsafe;
path cross-track RMS <= 1.5 m in 95 % of runs and <= 2.5 m in all; path cross-track max <= 5 m in
95 %; heading error RMS <= 5 deg; surge speed error RMS <= 0.3 m/s on the straight legs) for each
sweep, each sea state and all runs, and the worst runs with the ``hil sim`` command that
reproduces each.  ``--config`` runs both sweeps on another config (e.g.
``configs/controllers/rough_water.toml``).  Section ``acceptance`` of docs/benchmarks.md
(``--section NAME`` another, ``--no-publish`` none).
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from hil.bench.publish import REPO_ROOT
from hil.sweep.grid import reproduction

SUITE = REPO_ROOT / "configs" / "missions" / "suite"
TARGETS: tuple[tuple[str, str, float, float], ...] = (
    # label, column, limit, share of runs that must be within it
    ("path cross-track RMS <= 1.5 m in 95 %", "tracking.path_cross_track_rms_m", 1.5, 0.95),
    ("path cross-track RMS <= 2.5 m in all", "tracking.path_cross_track_rms_m", 2.5, 1.0),
    ("path cross-track max <= 5 m in 95 %", "tracking.path_cross_track_max_m", 5.0, 0.95),
    ("heading error RMS <= 5 deg", "tracking.heading_error_rms_deg", 5.0, 1.0),
    ("surge speed error RMS <= 0.3 m/s on the straight legs", "tracking.surge_speed_error_straight_rms_mps", 0.3, 1.0),
)


def _number(text: str | None) -> float | None:
    try:
        return float(text) if text not in (None, "") else None
    except ValueError:
        return None


def read_rows(directory: Path) -> list[dict[str, Any]]:
    with open(directory / "runs.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def completed(row: dict[str, Any]) -> bool:
    """Completed its mission with no failsafe (the sweep's exit 0 for the row)."""
    return row.get("exit_code") == "0" and row.get("mission_complete") == "True" and row.get("failsafe_count") == "0"


def target_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The targets over ``rows`` as markdown table lines (met / not met, the count, the worst)."""
    lines = ["| target | met | result |", "|---|---|---|"]
    done = sum(1 for r in rows if completed(r))
    lines.append(f"| every mission completes, no failsafe | {'yes' if done == len(rows) else 'no'} | {done}/{len(rows)} |")
    for label, column, limit, share in TARGETS:
        values = [_number(r.get(column)) for r in rows]
        ok = sum(1 for v in values if v is not None and v <= limit)
        known = [v for v in values if v is not None]
        worst = f", worst {max(known):.2f}" if known else ""
        met = "yes" if rows and ok >= share * len(rows) else "no"
        lines.append(f"| {label} | {met} | {ok}/{len(rows)} ({100.0 * ok / max(1, len(rows)):.0f} %){worst} |")
    return lines


def sweep(args: list[str], directory: Path) -> tuple[str, float]:
    """Run ``hil sweep ARGS -o DIRECTORY``; its command line and wall time."""
    cmd = [sys.executable, "-m", "hil", "sweep", *args, "--no-progress", "-o", str(directory)]
    shown = "hil sweep " + " ".join(args) + f" -o {directory}"
    print(f"$ {shown}", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    rc = subprocess.run(cmd, cwd=REPO_ROOT, check=False).returncode
    if rc not in (0, 1):  # 1: some run missed its mission or had a failsafe, which the table shows
        raise SystemExit(f"hil sweep exited {rc}: {shown}")
    return shown, time.perf_counter() - t0


def _from_repo(path: str) -> str:
    """``path`` (relative to the working directory) as the sweeps, run in the repository, read it."""
    full = Path(path).resolve()
    return str(full.relative_to(REPO_ROOT)) if full.is_relative_to(REPO_ROOT) else str(full)


def _random_sets(args: argparse.Namespace) -> list[tuple[str, str, list[str], Path]]:
    """The random missions' sweeps: (title, ``--generate`` spec, ``--sea-states`` args, directory)."""
    if args.random == 0:
        return []
    first = args.random_from
    if not args.spread:
        last = first + args.random - 1
        spec = f"random:{args.random}" if first == 1 else f"random:{first}-{last}"
        return [(f"{args.random} generated random missions (seeds {first}-{last}), seed 1", spec,
                 ["--sea-states", *args.sea_states], args.output / "random")]
    block = args.random // len(args.sea_states)
    out = []
    for k, sea in enumerate(args.sea_states):
        a = first + k * block
        b = a + block - 1
        out.append((f"{block} generated random missions (seeds {a}-{b}), seed 1, sea state {sea}",
                    f"random:{a}-{b}", ["--sea-states", sea], args.output / f"random-ss{sea}"))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.acceptance", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1-5", help="the suite's seeds (hil sweep --seeds)")
    ap.add_argument("--random", type=int, default=200, help="generated random missions, one seed each")
    ap.add_argument("--random-from", type=int, default=1, metavar="SEED", help="the first random mission's seed")
    ap.add_argument("--spread", action="store_true",
                    help="each random mission at one sea state (consecutive blocks of seeds), not at all of them")
    ap.add_argument("--no-suite", action="store_true", help="only the random missions")
    ap.add_argument("--sea-states", nargs="+", default=["0", "1", "2", "3"])
    ap.add_argument("--config", default=None, metavar="FILE", help="hil sweep --config (default configs/default.toml)")
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("-o", "--output", required=True, type=Path)
    args = ap.parse_args(argv)
    config_and_jobs = ((["--config", _from_repo(args.config)] if args.config else [])
                       + (["--jobs", str(args.jobs)] if args.jobs else []))
    if args.random < 0 or args.random_from < 1 or (args.spread and args.random % len(args.sea_states)):
        ap.error("--random must be >= 0 (with --spread, a multiple of the sea states' count) and --random-from >= 1")
    groups: list[tuple[str, str, float, list[dict[str, Any]]]] = []
    if not args.no_suite:
        suite_dir = args.output / "suite"
        shown, wall = sweep(["--missions", str(SUITE.relative_to(REPO_ROOT)), "--seeds", args.seeds,
                             "--sea-states", *args.sea_states, *config_and_jobs], suite_dir)
        groups.append((f"the suite ({len(list(SUITE.glob('*.plan')))} missions), seeds {args.seeds}", shown, wall,
                       read_rows(suite_dir)))
    for name, generate, sea_args, random_dir in _random_sets(args):
        shown, wall = sweep(["--generate", generate, "--seeds", "1", *sea_args, *config_and_jobs], random_dir)
        groups.append((name, shown, wall, read_rows(random_dir)))
    everything = [r for *_, rows in groups for r in rows]
    for name, shown, wall, rows in groups:
        print(f"### {name}: {len(rows)} runs, {wall / 60:.1f} min\n\n`{shown}`\n")
        print("\n".join(target_lines(rows)) + "\n")
    print("### by sea state, all runs\n")
    print("| sea state | runs | completed, no failsafe | path RMS <= 1.5 m | path max <= 5 m | heading RMS <= 5 deg "
          "| worst path RMS / max (m) | worst heading RMS (deg) |")
    print("|---|---|---|---|---|---|---|---|")
    for sea in args.sea_states:
        rows = [r for r in everything if r.get("sea_state") == sea]
        if not rows:
            continue
        cells = []
        for column, limit in (("tracking.path_cross_track_rms_m", 1.5), ("tracking.path_cross_track_max_m", 5.0),
                              ("tracking.heading_error_rms_deg", 5.0)):
            values = [_number(r.get(column)) for r in rows]
            cells.append(f"{sum(1 for v in values if v is not None and v <= limit)}/{len(rows)}")
        worst = {c: max((v for v in (_number(r.get(c)) for r in rows) if v is not None), default=float("nan"))
                 for c in ("tracking.path_cross_track_rms_m", "tracking.path_cross_track_max_m",
                           "tracking.heading_error_rms_deg")}
        print(f"| {sea} | {len(rows)} | {sum(1 for r in rows if completed(r))}/{len(rows)} | {' | '.join(cells)} | "
              f"{worst['tracking.path_cross_track_rms_m']:.2f} / {worst['tracking.path_cross_track_max_m']:.2f} | "
              f"{worst['tracking.heading_error_rms_deg']:.2f} |")
    print(f"\n### all {len(everything)} runs\n")
    print("\n".join(target_lines(everything)) + "\n")
    print("### the worst runs by path cross-track max, each with the command that reproduces it\n")
    ranked = sorted(everything, key=lambda r: -(_number(r.get("tracking.path_cross_track_max_m")) or float("inf")))
    for r in ranked[:8]:
        print(f"- path max {_number(r.get('tracking.path_cross_track_max_m')) or float('nan'):.2f} m, "
              f"RMS {_number(r.get('tracking.path_cross_track_rms_m')) or float('nan'):.2f} m, "
              f"heading {_number(r.get('tracking.heading_error_rms_deg')) or float('nan'):.2f} deg, "
              f"{r.get('final_state')}: `{reproduction(r)}`")
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    sys.exit(run_published("acceptance", main))
