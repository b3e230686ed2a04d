"""Turns the boat can make: the canonical missions of issue 15 over seeds and sea states.

    python -m hil.bench.turns [--seeds 1 2 3 4 5] [--sea-states 0 1 2 3] [--missions NAME ...]
                              [--turns fillet|polyline] [--write-missions] [--json FILE] [--jobs N]

The missions (``canonical_missions``; ``--write-missions`` writes them to tests/data/missions/
as QGroundControl ``.plan`` files): routes of 90, 145 and 180 deg turns, lawnmower surveys of
200 m lines 10, 20 and 40 m apart, and a random route (seeded).  Each run is ``hil sim
--headless`` with no ``--duration`` (the run ends with the mission, under the route's ceiling).
Per run: done, the failsafes, the planned-path cross-track RMS and max, the largest excursion
outside a planned turn, the polyline cross-track RMS (the field of before), heading error RMS,
surge-speed error RMS on the straight legs; for the lawnmowers, how far along each new line the
boat first is within 1 m of it (and stays so for the next 5 m).  The footer checks the issue's targets.
``--turns polyline`` runs the dissertation's polyline guidance instead (the "before").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import random
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Literal

from common.geo import UtmProjection
from hil.sim.config import load_config
from hil.sim.headless import run_headless
from supervisor.mission import Mission, parse_plan

ORIGIN = (42.4293938, -82.7713515)  # the default mission's waypoint 0 (Lake St. Clair)
MISSIONS_DIR = Path(__file__).resolve().parents[2] / "tests" / "data" / "missions"


def plan_text(points: list[tuple[float, float]], cruise_mps: float = 3.0, radius_m: float = 5.0,
              home: tuple[float, float] | None = None) -> str:
    """A QGroundControl .plan with NAV_WAYPOINTs at local (x east, y north) metres from ORIGIN."""
    proj = UtmProjection.for_origin(*ORIGIN)
    x0, y0 = proj.to_xy(*ORIGIN)
    items: list[dict[str, Any]] = []
    for k, (x, y) in enumerate(points):
        lat, lon = proj.to_latlon(x0 + x, y0 + y)
        items.append({"autoContinue": True, "command": 16, "doJumpId": k + 1, "frame": 3,
                      "params": [0, radius_m, 0, None, round(lat, 8), round(lon, 8), 0], "type": "SimpleItem"})
    hx, hy = home if home is not None else (points[0][0] - 40.0, points[0][1])
    hlat, hlon = proj.to_latlon(x0 + hx, y0 + hy)
    doc = {"fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
           "geoFence": {"circles": [], "polygons": [], "version": 2},
           "rallyPoints": {"points": [], "version": 2},
           "mission": {"cruiseSpeed": cruise_mps, "firmwareType": 3, "hoverSpeed": 1, "vehicleType": 10,
                       "version": 2, "plannedHomePosition": [round(hlat, 8), round(hlon, 8), 0], "items": items}}
    return json.dumps(doc, indent=1) + "\n"


def _zigzag(turn_deg: float, legs: int = 6, leg_m: float = 120.0) -> list[tuple[float, float]]:
    """Legs of ``leg_m`` turning ``turn_deg`` alternately left and right (90: a square wave)."""
    pts = [(0.0, 0.0)]
    heading = 0.0
    for k in range(legs):
        x, y = pts[-1]
        pts.append((x + leg_m * math.cos(heading), y + leg_m * math.sin(heading)))
        heading += math.radians(turn_deg) * (1 if k % 2 == 0 else -1)
    return pts


def _lawnmower(spacing_m: float, lines: int = 5, line_m: float = 200.0) -> list[tuple[float, float]]:
    pts: list[tuple[float, float]] = []
    for k in range(lines):
        xs = (0.0, line_m) if k % 2 == 0 else (line_m, 0.0)
        pts += [(xs[0], k * spacing_m), (xs[1], k * spacing_m)]
    return pts


def _random_route(seed: int = 15, n: int = 8) -> list[tuple[float, float]]:
    rng = random.Random(seed)
    pts = [(0.0, 0.0)]
    heading = 0.0
    for _ in range(n - 1):
        heading += math.radians(rng.uniform(-150.0, 150.0))
        leg = rng.uniform(60.0, 160.0)
        x, y = pts[-1]
        pts.append((x + leg * math.cos(heading), y + leg * math.sin(heading)))
    return pts


def canonical_missions() -> dict[str, str]:
    """Name -> .plan text."""
    return {
        "turns90": plan_text(_zigzag(90.0)),
        "turns145": plan_text(_zigzag(145.0)),
        "turns180": plan_text(_zigzag(180.0, legs=4, leg_m=150.0)),
        "lawnmower10": plan_text(_lawnmower(10.0)),
        "lawnmower20": plan_text(_lawnmower(20.0)),
        "lawnmower40": plan_text(_lawnmower(40.0)),
        "random": plan_text(_random_route()),
    }


def line_capture(summary_track: list[tuple[float, float]], mission: Mission, tol_m: float = 1.0,
                 hold_m: float = 5.0) -> list[float | None]:
    """For each survey line after the first (waypoints 2k -> 2k+1): the distance along it from its
    start at which the boat's true track is first within ``tol_m`` of the line and stays within it
    for the next ``hold_m`` of the line (None: never)."""
    path = mission.to_local(mission.projection())
    wps = path.waypoints
    out: list[float | None] = []
    for k in range(2, len(wps) - 1, 2):
        a, b = wps[k], wps[k + 1]
        length = math.hypot(b.x - a.x, b.y - a.y)
        tx, ty = (b.x - a.x) / length, (b.y - a.y) / length
        prof = []
        for x, y in summary_track:
            s = (x - a.x) * tx + (y - a.y) * ty
            e = tx * (y - a.y) - ty * (x - a.x)
            if 0.0 <= s <= length and abs(e) < 3.0 * tol_m + 5.0:
                prof.append((s, abs(e)))
        found = None
        for idx, (s, e) in enumerate(prof):
            if e <= tol_m and all(e2 <= tol_m for s2, e2 in prof[idx:] if s2 <= s + hold_m):
                found = s
                break
        out.append(None if found is None else round(found, 2))
    return out


def _one(args: tuple[str, str, int, int, str | None, Literal["fillet", "polyline"]]) -> dict[str, Any]:
    name, text, seed, sea, config, turns = args
    cfg = load_config(config)
    if turns != cfg.supervisor.guidance.turns:
        guidance = dataclasses.replace(cfg.supervisor.guidance, turns=turns)
        cfg = dataclasses.replace(cfg, supervisor=dataclasses.replace(cfg.supervisor, guidance=guidance))
    mission = parse_plan(text, f"{name}.plan")
    track: list[tuple[float, float]] = []

    def keep(t: float) -> None:  # the true track at 10 Hz, for the lawnmowers' line capture
        if round(t * 100) % 10 == 0:
            track.append((harness.world.truth().x, harness.world.truth().y))

    from hil.sim.harness import build_sim_core

    harness = build_sim_core(cfg, mission, sea, seed)
    summary = run_headless(cfg, mission, seed=seed, sea_state=sea, duration_s=None, harness=harness, after_tick=[keep])
    tr = summary["tracking"]
    row = {"mission": name, "seed": seed, "sea": sea, "done": summary["mission_complete"],
           "final_state": summary["final_state"], "stopped_by": summary.get("stopped_by"),
           "failsafes": [f["condition"] for f in summary["failsafes"]],
           "sim_time_s": summary["sim_time_s"], **tr}
    if name.startswith("lawnmower"):
        row["line_capture_m"] = line_capture(track, mission)
    return row


def _cell(v: object, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.turns", description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--sea-states", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--missions", nargs="+", default=None)
    ap.add_argument("--turns", choices=("fillet", "polyline"), default="fillet")
    ap.add_argument("--config", default=None)
    ap.add_argument("--json", default=None)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--write-missions", action="store_true", help="write the missions to tests/data/missions/")
    args = ap.parse_args(argv)
    missions = canonical_missions()
    if args.write_missions:
        MISSIONS_DIR.mkdir(parents=True, exist_ok=True)
        for name, text in missions.items():
            (MISSIONS_DIR / f"{name}.plan").write_text(text, encoding="utf-8")
    names = args.missions or list(missions)
    unknown = [n for n in names if n not in missions]
    if unknown:
        print(f"unknown missions {unknown}; known: {list(missions)}", file=sys.stderr)
        return 2
    jobs = [(n, missions[n], seed, sea, args.config, args.turns) for n in names for sea in args.sea_states
            for seed in args.seeds]
    rows = []
    with ProcessPoolExecutor(max(1, args.jobs)) as pool:
        for k, row in enumerate(pool.map(_one, jobs)):
            rows.append(row)
            print(f"[{k + 1}/{len(jobs)}] {row['mission']} SS {row['sea']} seed {row['seed']}", file=sys.stderr, flush=True)
    print(f"guidance: {args.turns}; seeds {args.seeds}, sea states {args.sea_states}")
    print(f"{'mission':12} sea seed  done stop     path rms path max overshoot poly rms  hdg rms  spd str  capture")
    for r in rows:
        cap = r.get("line_capture_m")
        print(f"{r['mission']:12} {r['sea']:3} {r['seed']:4} {str(r['done']):>5} {str(r['stopped_by']):8} "
              f"{_cell(r['path_cross_track_rms_m'], '8.2f')} {_cell(r['path_cross_track_max_m'], '8.2f')} "
              f"{_cell(r['turn_overshoot_max_m'], '9.2f')} {_cell(r['cross_track_rms_m'], '8.2f')} "
              f"{_cell(r['heading_error_rms_deg'], '8.2f')} {_cell(r['surge_speed_error_straight_rms_mps'], '8.3f')}"
              f"  {'' if cap is None else cap}" + (f"  failsafes {r['failsafes']}" if r["failsafes"] else ""))
    _targets(rows)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1), encoding="utf-8")
    return 0


def _share(values: list[float | None], limit: float) -> str:
    ok = sum(1 for v in values if v is not None and v <= limit)
    return f"{ok}/{len(values)} ({100.0 * ok / len(values):.0f} %)" if values else "-"


def _targets(rows: list[dict[str, Any]]) -> None:
    """The issue's targets over the runs (sea states 0-3)."""
    rows = [r for r in rows if r["sea"] <= 3]
    if not rows:
        return
    done = sum(1 for r in rows if r["done"] and not r["failsafes"])
    path_rms = [r["path_cross_track_rms_m"] for r in rows]
    path_max = [r["path_cross_track_max_m"] for r in rows]
    hdg = [r["heading_error_rms_deg"] for r in rows]
    spd = [r["surge_speed_error_straight_rms_mps"] for r in rows]
    worst = lambda vals: max((v for v in vals if v is not None), default=None)  # noqa: E731
    print()
    print("| target | result |")
    print("|---|---|")
    print(f"| every mission completes, no failsafe | {done}/{len(rows)} |")
    print(f"| path cross-track RMS <= 1.5 m in 95 % | {_share(path_rms, 1.5)} |")
    print(f"| path cross-track RMS <= 2.5 m in all | {_share(path_rms, 2.5)}, worst {_cell(worst(path_rms), '.2f')} m |")
    print(f"| path cross-track max <= 5 m in 95 % | {_share(path_max, 5.0)}, worst {_cell(worst(path_max), '.2f')} m |")
    print(f"| heading error RMS <= 5 deg | {_share(hdg, 5.0)}, worst {_cell(worst(hdg), '.2f')} deg |")
    print(f"| surge speed error RMS <= 0.3 m/s on the straight legs | {_share(spd, 0.3)}, worst {_cell(worst(spd), '.3f')} m/s |")
    caps = [c for r in rows if r["sea"] == 2 and "line_capture_m" in r for c in r["line_capture_m"]]
    if caps:
        print(f"| lawnmowers, SS 2: on the next line (1 m) within 20 m of its start | {_share(caps, 20.0)}, "
              f"worst {_cell(worst(caps), '.1f')} m |")


if __name__ == "__main__":
    from hil.bench.publish import run_published

    sys.exit(run_published("turns", main))
