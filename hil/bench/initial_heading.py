"""Fig. 4-1 reproduced: the initial-heading leg at the dissertation's three headings, in closed loop.

``python -m hil.bench.initial_heading [--seeds N] [--sea-state S] [--json FILE]`` runs the simulated
boat (``hil.sim.headless.run_headless``) from rest at each true heading of Fig. 4-1 (117.34, -126.57 and
142 deg w.r.t. east), through the bias window and the 10 s straight leg, and reports the estimate
from the total-least-squares line fit (``supervisor.initial_heading``) against the true heading at
the leg's start, per seed.

What limits it: the fixes give the course over ground, and a current across the leg sets the boat
off its heading by the drift angle (sea state 2's 0.1 m/s current gives up to 1.9 deg at the leg's
3 m/s); wind and the steering that holds the heading add sideslip.  No fit of the fixes alone can
take that out; the estimate is what the boat's GPS can know.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from hil.core.config import DEFAULT_MISSION

from hil.sim.config import SimConfig, load_config
from hil.sim.harness import build_sim_core
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

FIG_4_1_HEADINGS_DEG = (117.34, -126.57, 142.0)


def leg_error_deg(cfg: SimConfig, heading_deg: float, seed: int, sea_state: int,
                  with_fixes: bool = False) -> dict[str, Any]:
    """One leg from rest at ``heading_deg`` (w.r.t. east): the fit and its error against the truth.

    ``with_fixes``: also ``fixes``, the GPS fixes (x, y) the core took during the leg (Fig. 4-1's points)."""
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, start_heading_deg=heading_deg))
    leg_end = cfg.scenario.arm_at_s + cfg.scenario.start_after_armed_s + cfg.supervisor.initial_heading_duration_s
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(cfg, mission, sea_state, seed)
    fixes: list[tuple[float, float]] = []
    seen: list[object] = [None]

    def take_fix(t: float) -> None:
        fix = harness.core.state.last_fix
        if fix is not None and fix is not seen[0] and harness.core.supervisor.chart.active == "InitialHeading":
            fixes.append((fix.x, fix.y))
        seen[0] = fix

    s = run_headless(cfg, mission, seed=seed, sea_state=sea_state, duration_s=leg_end + 0.5, harness=harness,
                     after_tick=[take_fix] if with_fixes else None)
    ih = s["initial_heading"]
    fits = s["heading_fits"]
    out = {"heading_deg": heading_deg, "seed": seed, "true_deg": ih["true_deg"], "estimated_deg": ih["estimated_deg"],
           "error_deg": ih["error_deg"], "fit": fits[0] if fits else None}
    if with_fixes:
        out["fixes"] = fixes
    return out


def run_sweep(cfg: SimConfig, seeds: list[int], sea_state: int) -> dict[str, Any]:
    rows = [leg_error_deg(cfg, h, seed, sea_state) for h in FIG_4_1_HEADINGS_DEG for seed in seeds]
    errors = [abs(r["error_deg"]) for r in rows if r["error_deg"] is not None]
    return {
        "sea_state": sea_state, "seeds": seeds, "rows": rows,
        "worst_abs_error_deg": max(errors) if errors else None,
        "within_2_deg": sum(1 for e in errors if e <= 2.0), "legs": len(rows),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.initial_heading", description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--sea-state", type=int, default=2)
    ap.add_argument("--config", type=Path, default=None)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    result = run_sweep(load_config(args.config), list(range(1, args.seeds + 1)), args.sea_state)
    print(f"initial-heading leg, sea state {args.sea_state}, seeds 1..{args.seeds} (error = estimate - truth, deg)")
    for h in FIG_4_1_HEADINGS_DEG:
        errs = [r["error_deg"] for r in result["rows"] if r["heading_deg"] == h]
        shown = " ".join(f"{e:+.2f}" if e is not None else "  --" for e in errs)
        print(f"  {h:8.2f} deg: {shown}")
    print(f"within 2 deg: {result['within_2_deg']}/{result['legs']}; worst {result['worst_abs_error_deg']:.2f} deg")
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("initial-heading", main))
