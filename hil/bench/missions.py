"""Sweep the default mission over sea states and seeds and print its tracking, observer and speed table.

    python -m hil.bench.missions [--seeds 1 2 3 4 5] [--sea-states 0 1 2 3] [--config FILE]
                                 [--mission FILE] [--json FILE] [--jobs N] [--repeat N]

Each run is the same headless simulation as ``hil sim --headless``.  With
``--jobs 1`` (the default) the runs are sequential so the realtime factors and
tick costs are not disturbed by each other.

``--repeat N`` sweeps N times, one whole sweep after the other (a run's repeats
are minutes apart, not back to back).  Every repeat of a run must give the same
summary apart from its wall-clock fields (``hil.sim.headless.WALL_CLOCK_FIELDS``),
else the sweep fails: the determinism of the issue, checked on every run of the
table.  A row then shows the fastest of its repeats (realtime factor and that
run's tick cost), as ``timeit`` reports the best of its repeats: on a host shared
with other tenants, a slower repeat measures them, not the code.  The footer gives
the median and min of the best-of-N figures and of all the runs.  ``--json`` writes
the rows' summaries (with ``--repeat``, each run's fastest repeat).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from hil.core.config import DEFAULT_MISSION

from hil.sim.config import load_config
from hil.sim.headless import WALL_CLOCK_FIELDS, run_headless
from supervisor.mission import load_plan


def _one(args: tuple[str | None, str, int, int]) -> dict[str, Any]:
    config, mission, seed, sea = args
    cfg = load_config(config)
    return run_headless(cfg, load_plan(mission), seed=seed, sea_state=sea, duration_s=cfg.scenario.duration_s)


def _deterministic(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary without the fields that depend on the machine and the moment."""
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_FIELDS}


def _realtime(summary: dict[str, Any]) -> float:
    """The run's realtime factor (simulated over wall-clock seconds)."""
    return float(summary["realtime_factor"])


def _cell(value: object, spec: str) -> str:
    """A table cell: the number in ``spec``, or ``-`` where the run has none (e.g. it never tracked)."""
    return "-" if value is None else format(value, spec)


def _worst(values: Iterable[float | None]) -> float | None:
    """The largest of the values the runs have (a run that never tracked has None)."""
    known = [float(v) for v in values if v is not None]
    return max(known) if known else None


def _why(summary: dict[str, Any]) -> str:
    """The first failsafe of a run that did not complete, else its last transition's cause."""
    failsafes = summary.get("failsafes") or []
    if failsafes:
        first = failsafes[0]
        return f"{first['condition']} at t={first['t']} s"
    events = summary.get("events") or []
    return str(events[-1]["cause"]) if events else "no transition"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.missions", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--sea-states", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--config", default=None)
    ap.add_argument("--mission", default=str(DEFAULT_MISSION))
    ap.add_argument("--json", type=Path, default=None, help="write the rows' summaries (each run's fastest repeat)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--repeat", type=int, default=1, help="sweep N times; a row shows its fastest repeat")
    a = ap.parse_args(argv)
    if a.repeat < 1:
        ap.error(f"--repeat must be at least 1, got {a.repeat}")
    jobs = [(a.config, a.mission, seed, sea) for sea in a.sea_states for seed in a.seeds]
    sweeps: list[list[dict[str, Any]]] = []
    for _ in range(a.repeat):
        if a.jobs > 1:
            with ProcessPoolExecutor(a.jobs) as pool:
                sweeps.append(list(pool.map(_one, jobs)))
        else:
            sweeps.append([_one(j) for j in jobs])
    # Per run: its repeats (same seed and config), which must agree bit for bit; the row is the fastest.
    repeats = list(zip(*sweeps))
    differing = [
        (runs[0]["sea_state"], runs[0]["seed"]) for runs in repeats
        if any(_deterministic(r) != _deterministic(runs[0]) for r in runs[1:])
    ]
    results = [max(runs, key=_realtime) for runs in repeats]
    header = (
        f"{'sea':>3} {'seed':>4} {'done':>5} {'xte rms':>8} {'xte max':>8} {'hdg rms':>8} {'spd rms':>8} "
        f"{'init hdg':>8} {'smo vel':>8} {'x rt':>6} {'tick med':>8} {'tick p99':>8}"
    )
    print(header)
    for r in results:
        tr, ih, lp = r["tracking"], r["initial_heading"], r["loop"]
        smo = r["observers"]["smo"]
        cells = [
            (tr["cross_track_rms_m"], 8, ".2f"), (tr["cross_track_max_m"], 8, ".2f"),
            (tr["heading_error_rms_deg"], 8, ".2f"), (tr["surge_speed_error_rms_mps"], 8, ".3f"),
            (ih["error_deg"], 8, ".2f"), (smo["velocity_rmse_mps"], 8, ".3f"), (r["realtime_factor"], 6, ".1f"),
            (lp["tick_us_median"], 8, ".1f"), (lp["tick_us_p99"], 8, ".1f"),
        ]
        line = f"{r['sea_state']:>3} {r['seed']:>4} {str(r['mission_complete']):>5} "
        line += " ".join(f"{_cell(v, spec):>{w}}" for v, w, spec in cells)
        if not r["mission_complete"]:
            line += f"  ended {r['final_state']}: {_why(r)}"
        print(line)
    for sea in a.sea_states:
        rs = [r for r in results if r["sea_state"] == sea]
        tracking = [r["tracking"] for r in rs]
        init_errors = [abs(e) for r in rs if (e := r["initial_heading"]["error_deg"]) is not None]
        print(
            f"sea state {sea}: complete {sum(bool(r['mission_complete']) for r in rs)}/{len(rs)}, "
            f"worst xte rms {_cell(_worst(t['cross_track_rms_m'] for t in tracking), '.2f')} m, "
            f"worst heading rms {_cell(_worst(t['heading_error_rms_deg'] for t in tracking), '.2f')} deg, "
            f"worst |initial heading error| {_cell(_worst(init_errors), '.2f')} deg, "
            f"worst smo velocity rmse {_cell(_worst(r['observers']['smo']['velocity_rmse_mps'] for r in rs), '.3f')} m/s"
        )
    rts = [_realtime(r) for r in results]
    # The interpreter matters to the realtime factor (scripts/pick-python says why).
    interpreter = f"Python {sys.version.split()[0]}, {os.path.realpath(sys.executable)}"
    if a.repeat == 1:
        print(f"realtime factor: median {statistics.median(rts):.1f}x, min {min(rts):.1f}x ({interpreter})")
    else:
        every = [_realtime(r) for sweep in sweeps for r in sweep]
        medians = ", ".join(f"{statistics.median(map(_realtime, sweep)):.1f}x" for sweep in sweeps)
        print(f"realtime factor, best of {a.repeat}: median {statistics.median(rts):.1f}x, min {min(rts):.1f}x; "
              f"all {len(every)} runs: median {statistics.median(every):.1f}x, min {min(every):.1f}x; "
              f"sweep medians {medians} ({interpreter})")
        if differing:
            print("NOT DETERMINISTIC: repeats differ for (sea state, seed) " + ", ".join(map(str, differing)))
        else:
            print(f"deterministic: the {a.repeat} repeats of every run gave the same summary apart from wall-clock fields")
    if a.json is not None:
        a.json.write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    return 0 if all(r["mission_complete"] for r in results) and not differing else 1


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("missions", main))
