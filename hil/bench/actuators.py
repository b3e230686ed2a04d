"""How hard the controllers work the servos: throttle-arm and wheel activity while Tracking.

``python -m hil.bench.actuators [--seeds 2] [--sea-state 2] [--config FILE] [--json FILE]`` runs the
default mission (``hil.sim.headless.run_headless``) and reads the simulator's true arm and wheel angles
after every tick in the Tracking state.  Per run it reports, for each axis:

- ``rate_rms_deg_s``: RMS of the angle's rate over 10 ms steps;
- ``direction_changes_per_s``: how often the axis reverses (two successive 10 ms steps in opposite
  directions, each faster than ``REVERSAL_MIN_RATE_DEG_S``, so that encoder-level dither and a
  servo at rest do not count);
- ``travel_deg``: the total angle travelled.

Travel and reversals are what wear a gearhead; the speed loop answering the waves' surge moves the
arm legitimately, while a controller passing each 10 Hz step of the speed estimate to the arm (what
``[supervisor.surge] speed_filter_tau_s`` is for) shows up as reversals several times a second.
The tracking errors of the same run are printed beside them, so a change is judged on both.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.core.config import DEFAULT_MISSION

from hil.sim.config import load_config
from hil.sim.harness import build_sim_core
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

REVERSAL_MIN_RATE_DEG_S = 0.5
TRACKING = "Tracking"


@dataclass
class AxisActivity:
    """Running activity of one servo axis from its angle, sampled every ``dt`` seconds."""

    dt: float
    samples: int = 0
    sum_sq_rate: float = 0.0
    travel_deg: float = 0.0
    direction_changes: int = 0
    _last_angle: float | None = field(default=None, repr=False)
    _last_rate: float = field(default=0.0, repr=False)

    def add(self, angle_deg: float) -> None:
        if self._last_angle is not None:
            step = angle_deg - self._last_angle
            rate = step / self.dt
            self.samples += 1
            self.sum_sq_rate += rate * rate
            self.travel_deg += abs(step)
            if (rate * self._last_rate < 0.0 and abs(rate) > REVERSAL_MIN_RATE_DEG_S
                    and abs(self._last_rate) > REVERSAL_MIN_RATE_DEG_S):
                self.direction_changes += 1
            self._last_rate = rate
        self._last_angle = angle_deg

    def break_run(self) -> None:
        """The axis left the measured state: the next angle starts a new stretch."""
        self._last_angle = None
        self._last_rate = 0.0

    def summary(self) -> dict[str, float]:
        seconds = self.samples * self.dt
        return {
            "rate_rms_deg_s": round(math.sqrt(self.sum_sq_rate / self.samples), 3) if self.samples else 0.0,
            "direction_changes_per_s": round(self.direction_changes / seconds, 3) if seconds else 0.0,
            "travel_deg": round(self.travel_deg, 1),
            "seconds": round(seconds, 2),
        }


def measure(config: str | None, seed: int, sea_state: int) -> dict[str, Any]:
    """One run of the default mission: both axes' activity in Tracking and the run's tracking errors."""
    cfg = load_config(config)
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(cfg, mission, sea_state, seed)
    dt = 1.0 / cfg.loop.rate_hz
    throttle, steering = AxisActivity(dt), AxisActivity(dt)
    chart = harness.core.supervisor.chart

    def after_tick(_t: float) -> None:
        if chart.active != TRACKING:
            throttle.break_run()
            steering.break_run()
            return
        truth = harness.world.truth()
        throttle.add(truth.throttle_deg)
        steering.add(truth.steering_deg)

    s = run_headless(cfg, mission, seed=seed, sea_state=sea_state, duration_s=900.0, harness=harness,
                     after_tick=[after_tick])
    return {"seed": seed, "sea_state": sea_state, "mission_complete": s["mission_complete"],
            "throttle": throttle.summary(), "steering": steering.summary(), "tracking": s["tracking"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.actuators", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[2])
    ap.add_argument("--sea-state", type=int, default=2)
    ap.add_argument("--config", default=None)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    runs = [measure(a.config, seed, a.sea_state) for seed in a.seeds]
    print(f"servo activity in Tracking, sea state {a.sea_state} (rate RMS deg/s, direction changes /s, travel deg)")
    print("seed  done  arm rate  arm rev/s  arm travel  wheel rate  wheel rev/s  wheel travel   xte rms  hdg rms  spd rms")
    for r in runs:
        th, st, tr = r["throttle"], r["steering"], r["tracking"]
        if not th["seconds"]:
            print(f"{r['seed']:4d}  {str(r['mission_complete']):>4s}  never tracked")
            continue
        print(f"{r['seed']:4d}  {str(r['mission_complete']):>4s}  {th['rate_rms_deg_s']:8.2f}  "
              f"{th['direction_changes_per_s']:9.2f}  {th['travel_deg']:10.0f}  {st['rate_rms_deg_s']:10.2f}  "
              f"{st['direction_changes_per_s']:11.2f}  {st['travel_deg']:12.0f}  {tr['cross_track_rms_m']:8.2f}  "
              f"{tr['heading_error_rms_deg']:7.2f}  {tr['surge_speed_error_rms_mps']:7.3f}")
    if a.json is not None:
        a.json.write_text(json.dumps({"runs": runs}, indent=2))
    return 0


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("actuators", main))
