"""Where a run's heading error comes from: the lines or the arcs, slow or fast, the estimate's share.

    python -m hil.bench.heading_errors --mission FILE [--seed N] [--sea-state N] [--config FILE]
                                       [--set KEY=VALUE ...]

One ``hil sim --headless`` run (``run_headless``) on the planned path (``turns = "fillet"``).  After
every tick in Tracking past the approach leg (the samples of the summary's
``tracking.heading_error_rms_deg``) it takes the heading error ``e = truth psi - psi_d``, the
element the guidance is on (line or arc), the heading estimate's own error (truth psi - the
observer's psi the supervisor steers by) and the true wheel angle.  Per element kind and for all
samples it prints the RMS of e, of its slow part (a centred moving mean over ``--window`` s,
default 10) and of its fast part (e less the slow part), the estimate's error, and the share of
time the wheel was beyond 100 deg.  docs/design.md ("Drift, the GPS's own error, and what limits
sea state 3") reads sea state 3 with it.  Prints only; it publishes no section.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from itertools import accumulate
from pathlib import Path

WHEEL_NEAR_LOCK_DEG = 100.0


@dataclass(frozen=True, slots=True)
class Sample:
    kind: str  # the planned path's element: "line" or "arc"
    error: float  # truth psi - psi_d, rad, wrapped
    estimate_error: float  # truth psi - the observer's psi, rad, wrapped
    wheel_deg: float  # the true wheel angle


def moving_mean(values: list[float], width: int) -> list[float]:
    """The mean of ``values`` over ``width`` samples centred on each (fewer at the ends)."""
    sums = [0.0, *accumulate(values)]
    n = len(values)
    out = []
    for i in range(n):
        lo, hi = max(0, i - width // 2), min(n, i - width // 2 + width)
        out.append((sums[hi] - sums[lo]) / (hi - lo))
    return out


def _rms_deg(values: list[float]) -> float:
    return math.degrees(math.sqrt(sum(v * v for v in values) / len(values))) if values else math.nan


def split(samples: list[Sample], window: int) -> dict[str, dict[str, float]]:
    """Per element kind and "all": RMS (deg) of the error, its slow part (moving mean over ``window``
    samples of the whole run, so a stretch is not cut at each element's ends) and fast part, the
    estimate's error, and the percentage of samples with the wheel beyond WHEEL_NEAR_LOCK_DEG."""
    slow = moving_mean([s.error for s in samples], window)
    out: dict[str, dict[str, float]] = {}
    for kind in ("line", "arc", "all"):
        idx = [i for i, s in enumerate(samples) if kind == "all" or s.kind == kind]
        out[kind] = {
            "samples": len(idx),
            "error_rms_deg": _rms_deg([samples[i].error for i in idx]),
            "slow_rms_deg": _rms_deg([slow[i] for i in idx]),
            "fast_rms_deg": _rms_deg([samples[i].error - slow[i] for i in idx]),
            "estimate_error_rms_deg": _rms_deg([samples[i].estimate_error for i in idx]),
            "wheel_near_lock_pct": (100.0 * sum(1 for i in idx if abs(samples[i].wheel_deg) > WHEEL_NEAR_LOCK_DEG)
                                    / len(idx)) if idx else math.nan,
        }
    return out


def collect(mission_path: Path, seed: int, sea_state: int, config: str | None,
            overrides: list[str]) -> tuple[dict[str, object], list[Sample], float]:
    """Run the mission headless; its summary, the samples and the tick (s)."""
    from hil.core.configuration import parse_overrides, with_values
    from hil.sim.config import load_config
    from hil.sim.harness import build_sim_core
    from hil.sim.headless import run_headless
    from supervisor.guidance import PathState
    from supervisor.mission import load_plan

    cfg = load_config(config)
    if overrides:
        cfg = with_values(cfg, parse_overrides(overrides), "--set")
    mission = load_plan(mission_path)
    harness = build_sim_core(cfg, mission, sea_state, seed)
    core, sup = harness.core, harness.core.supervisor
    samples: list[Sample] = []

    def after_tick(_t: float) -> None:
        out, state, inputs = core.state.output, sup._guidance, sup._inputs
        if (out is None or out.guidance is None or out.psi_d is None or out.state != "Tracking"
                or out.guidance.complete or out.guidance.segment == 0 or not isinstance(state, PathState)
                or inputs is None):
            return
        psi_hat = sup._absolute_psi(inputs)
        truth = harness.world.truth()
        samples.append(Sample(
            state.plan.elements[state.element].kind,
            math.remainder(truth.psi - out.psi_d, math.tau),
            math.remainder(truth.psi - psi_hat, math.tau) if psi_hat is not None else 0.0,
            truth.steering_deg,
        ))

    summary = run_headless(cfg, mission, seed=seed, sea_state=sea_state, duration_s=None, harness=harness,
                           after_tick=[after_tick])
    return summary, samples, 1.0 / cfg.loop.rate_hz


def main(argv: list[str] | None = None) -> int:
    from hil.core.config import ConfigError

    ap = argparse.ArgumentParser(prog="python -m hil.bench.heading_errors", description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, required=True, metavar="FILE")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sea-state", type=int, default=2, choices=range(5))
    ap.add_argument("--config", default=None, metavar="FILE")
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE", help="config overrides, as hil sim --set")
    ap.add_argument("--window", type=float, default=10.0, help="the slow part's moving mean, seconds")
    a = ap.parse_args(argv)
    try:
        summary, samples, tick_s = collect(a.mission, a.seed, a.sea_state, a.config, a.set)
    except (ConfigError, OSError, ValueError) as exc:  # a bad config, --set, or mission (MissionError)
        print(f"hil.bench.heading_errors: {exc}", file=sys.stderr)
        return 2
    if not samples:
        print('hil.bench.heading_errors: no Tracking samples on a planned path (turns = "fillet")', file=sys.stderr)
        return 1
    table = split(samples, max(1, round(a.window / tick_s)))
    tr = summary["tracking"]
    assert isinstance(tr, dict)
    print(f"{a.mission} seed {a.seed} sea state {a.sea_state}: heading RMS {tr['heading_error_rms_deg']} deg, "
          f"path max {tr['path_cross_track_max_m']} m")
    print(f"{'':5s} {'samples':>8s} {'error':>7s} {'slow':>7s} {'fast':>7s} {'estimate':>9s} {'wheel>100':>10s}")
    for kind, row in table.items():
        print(f"{kind:5s} {row['samples']:8.0f} {row['error_rms_deg']:7.2f} {row['slow_rms_deg']:7.2f} "
              f"{row['fast_rms_deg']:7.2f} {row['estimate_error_rms_deg']:9.2f} {row['wheel_near_lock_pct']:9.1f}%")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
