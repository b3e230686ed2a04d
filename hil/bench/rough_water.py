"""The rough-water detector's calibration: the initial-heading leg's heading wobble by sea state.

``python -m hil.bench.rough_water [--missions PLAN ...] [--seeds A-B] [--sea-states S ...] [--config FILE]``
runs the simulated boat (``hil.sim.headless.run_headless``) through the bias window and the
initial-heading leg only, for each mission, seed and sea state, and reports the leg's heading
wobble (psi_rel about its trend over the leg, the summary's ``rough_water.leg_heading_rms_deg``;
``supervisor.supervisor.RoughWaterParams``) per sea state: its spread, and how often it exceeds the
config's threshold ``[supervisor.rough_water] leg_heading_rms_deg``, i.e. how often the profile
would come on.  The default seeds, 11-90, are kept apart from the acceptance's (1-5, 1-10).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
from pathlib import Path

from hil.core.config import DEFAULT_MISSION
from hil.sim.config import SimConfig, load_config
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

SUITE_LAWNMOWER = DEFAULT_MISSION.parent / "suite" / "lawnmower.plan"


def leg_wobble_deg(cfg: SimConfig, mission_path: Path, seed: int, sea_state: int) -> float | None:
    """The leg's heading wobble (deg) of one simulated start; None if no leg ran."""
    leg_end = cfg.scenario.arm_at_s + cfg.scenario.start_after_armed_s + cfg.supervisor.initial_heading_duration_s
    with contextlib.redirect_stdout(io.StringIO()):
        s = run_headless(cfg, load_plan(mission_path), seed=seed, sea_state=sea_state, duration_s=leg_end + 1.0)
    value = s["rough_water"]["leg_heading_rms_deg"]
    return None if value is None else float(value)


def _quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def _seed_range(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.rough_water", description=__doc__.split("\n")[0])
    ap.add_argument("--missions", type=Path, nargs="+", default=[DEFAULT_MISSION, SUITE_LAWNMOWER])
    ap.add_argument("--seeds", type=_seed_range, default=_seed_range("11-90"))
    ap.add_argument("--sea-states", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    ap.add_argument("--config", type=Path, default=None)
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    # The detector measures whatever the profile; "auto" only so that the summary says what it chose.
    cfg = dataclasses.replace(cfg, supervisor=dataclasses.replace(
        cfg.supervisor, rough_water=dataclasses.replace(cfg.supervisor.rough_water, detect="auto")))
    threshold = cfg.supervisor.rough_water.leg_heading_rms_deg
    seeds = args.seeds
    names = ", ".join(p.name for p in args.missions)
    print(f"initial-heading leg's heading wobble (deg), missions {names}, seeds {seeds[0]}-{seeds[-1]}; "
          f"threshold {threshold} deg")
    print()
    print("| sea state | legs | min | p10 | median | p90 | max | profile on |")
    print("|---|---:|---:|---:|---:|---:|---:|---|")
    for sea_state in args.sea_states:
        values = [v for m in args.missions for seed in seeds
                  if (v := leg_wobble_deg(cfg, m, seed, sea_state)) is not None]
        if not values:
            print(f"| {sea_state} | 0 | | | | | | |")
            continue
        on = sum(v > threshold for v in values)
        print(f"| {sea_state} | {len(values)} | {min(values):.2f} | {_quantile(values, 0.1):.2f} | "
              f"{_quantile(values, 0.5):.2f} | {_quantile(values, 0.9):.2f} | {max(values):.2f} | "
              f"{on} ({100.0 * on / len(values):.0f} %) |")
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("rough-water", main))
