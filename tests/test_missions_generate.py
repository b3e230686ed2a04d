"""``hil missions generate``: every kind writes a .plan that QGroundControl's documented format
accepts (tests/data/qgc_plan.schema.json) and that ``supervisor.mission.load_plan`` loads, with
the geometry asked for; origins in either hemisphere; a route across a UTM zone boundary; the
canonical suite is what its commands make; bad options exit 2 with one line."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

from common.geo import UtmProjection
from hil.cli import main as cli_main
from hil.sim import missions_gen
from hil.sim.missions_gen import KINDS, SUITE, SUITE_DIR, GenerateError, generate, plan_document, write_suite
from supervisor.mission import load_plan

REPO = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((REPO / "tests" / "data" / "qgc_plan.schema.json").read_text())
VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=REPO, capture_output=True, text=True, timeout=60)


def legs(path: Path) -> list[tuple[float, float]]:
    """(length m, compass course deg) of each leg, in the first waypoint's zone."""
    wps = load_plan(path).to_local().waypoints
    return [(math.hypot(b.x - a.x, b.y - a.y), math.degrees(math.atan2(b.x - a.x, b.y - a.y)) % 360)
            for a, b in zip(wps, wps[1:])]


def test_the_schema_rejects_what_qgroundcontrol_would() -> None:
    doc = plan_document(generate("polygon", sides=4))
    assert not list(VALIDATOR.iter_errors(doc))
    for breaking in (lambda d: d.update(fileType="Mission"), lambda d: d["mission"].update(version=1),
                     lambda d: d["mission"]["items"][0]["params"].pop(),
                     lambda d: d["mission"]["items"][0].update(type="Simple"),
                     lambda d: d["geoFence"].pop("circles"), lambda d: d.pop("rallyPoints")):
        bad = json.loads(json.dumps(doc))
        breaking(bad)
        assert list(VALIDATOR.iter_errors(bad))


@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("origin", ["42.43,-82.77", "-33.9,18.4", "78.2,15.6", "-79.5,-120.1", "0.1,-0.1"])
def test_every_kind_writes_a_plan_qgc_and_the_stack_accept(tmp_path: Path, kind: str, origin: str, capsys) -> None:
    out = tmp_path / f"{kind}.plan"
    rc = cli_main(["missions", "generate", kind, "--seed", "7", f"--origin={origin}", "-o", str(out)])
    err = capsys.readouterr().err
    if kind == "zone-crossing" and origin.startswith("78.2"):  # Svalbard's special zones: said, not written
        assert rc == 2 and len(err.strip().splitlines()) == 1 and not out.exists(), err
        return
    assert rc == 0, err
    doc = json.loads(out.read_text())
    assert not [e.message for e in VALIDATOR.iter_errors(doc)]
    mission = load_plan(out)
    assert len(mission.waypoints) >= 2
    lat0 = float(origin.split(",")[0])
    assert mission.projection().northern == (lat0 >= 0)
    assert mission.geofence and mission.geofence[0].inclusion


@pytest.mark.parametrize("origin", ["-33.9,18.4", "-45.5,-71.9", "-0.5,170.2"])
def test_a_southern_or_western_origin_may_follow_its_option_as_a_separate_word(tmp_path: Path, origin: str,
                                                                                capsys) -> None:
    """``--origin -33.9,18.4`` as a user types it; argparse alone would take the value for an option."""
    out = tmp_path / "s.plan"
    assert cli_main(["missions", "generate", "lawnmower", "--origin", origin, "-o", str(out)]) == 0, capsys.readouterr().err
    lat, lon = (float(v) for v in origin.split(","))
    first = load_plan(out).waypoints[0]
    assert (first.latitude_deg, first.longitude_deg) == pytest.approx((lat, lon), abs=1e-9)


def test_lawnmower_geometry(tmp_path: Path) -> None:
    out = tmp_path / "l.plan"
    assert hil("missions", "generate", "lawnmower", "--heading", "30", "--line-length", "250", "--spacing", "35",
               "--count", "5", "-o", str(out)).returncode == 0
    lg = legs(out)
    assert len(lg) == 2 * 5 - 1
    for i, (length, course) in enumerate(lg):
        if i % 2 == 0:  # the lines, alternately out and back
            assert length == pytest.approx(250, abs=0.05)
            assert course == pytest.approx(30 if i % 4 == 0 else 210, abs=0.05)
        else:  # the steps across
            assert length == pytest.approx(35, abs=0.05)


def test_zigzag_turns_by_the_angle(tmp_path: Path) -> None:
    out = tmp_path / "z.plan"
    assert hil("missions", "generate", "zigzag", "--turn-angle", "70", "--heading", "0", "-o", str(out)).returncode == 0
    courses = [c for _, c in legs(out)]
    turns = [((b - a + 180) % 360) - 180 for a, b in zip(courses, courses[1:])]
    assert turns and all(abs(abs(t) - 70) < 0.05 for t in turns)
    assert all(t1 == pytest.approx(-t2, abs=0.1) for t1, t2 in zip(turns, turns[1:]))


def test_polygon_is_closed_with_n_equal_sides(tmp_path: Path) -> None:
    out = tmp_path / "p.plan"
    assert hil("missions", "generate", "polygon", "--sides", "7", "--radius", "100", "-o", str(out)).returncode == 0
    wps = load_plan(out).waypoints
    assert len(wps) == 8 and wps[0].latitude_deg == pytest.approx(wps[-1].latitude_deg, abs=1e-7)
    sides = [length for length, _ in legs(out)]
    assert max(sides) - min(sides) < 0.05 and sides[0] == pytest.approx(2 * 100 * math.sin(math.pi / 7), abs=0.05)


def test_random_turns_and_legs_within_their_bounds_and_seeded() -> None:
    a, b, c = (generate("random", seed=s, waypoints=40) for s in (5, 5, 6))
    assert a.waypoints == b.waypoints and a.waypoints != c.waypoints
    proj = UtmProjection.for_origin(*a.waypoints[0])
    xy = [proj.to_xy(*w) for w in a.waypoints]
    lengths = [math.dist(p, q) for p, q in zip(xy, xy[1:])]
    assert 30 - 0.05 <= min(lengths) and max(lengths) <= 1000 + 0.05
    courses = [math.degrees(math.atan2(q[0] - p[0], q[1] - p[1])) for p, q in zip(xy, xy[1:])]
    turns = [abs(((y - x + 180) % 360) - 180) for x, y in zip(courses, courses[1:])]
    assert max(turns) <= 180 and max(turns) > 90  # drawn over the whole range, not a narrow cone


def test_racetrack_laps_return_to_the_start() -> None:
    r = generate("racetrack", heading=0, length=200, radius=30, laps=3, arc_points=4)
    assert len(r.waypoints) == 1 + 3 * 2 * (1 + 4)
    assert r.length_m == pytest.approx(3 * (2 * 200 + 2 * math.pi * 30), rel=0.02)  # chords a bit short of the arcs
    start = r.waypoints[0]
    assert r.waypoints[-1] == pytest.approx(start, abs=1e-7)


@pytest.mark.parametrize("origin,heading", [((42.43, -82.77), 270.0), ((-45.2, -71.9), 95.0), ((10.0, 2.9), 80.0)])
def test_zone_crossing_crosses_a_boundary_and_the_stack_keeps_one_zone(tmp_path: Path, origin, heading) -> None:
    route = generate("zone-crossing", origin=origin, heading=heading, length=900)
    zones = [UtmProjection.for_origin(*w).zone_number for w in route.waypoints]
    assert zones[0] != zones[-1]
    out = tmp_path / "zc.plan"
    missions_gen.write_plan(out, route)
    path = load_plan(out).to_local()  # projected in the first waypoint's zone for the whole run
    assert path.total_length_m == pytest.approx(900, rel=1e-3)


def test_the_suite_is_what_its_commands_make(tmp_path: Path) -> None:
    assert write_suite(tmp_path) == 0
    made = sorted(p.name for p in tmp_path.iterdir())
    assert made == sorted(SUITE) == sorted(p.name for p in SUITE_DIR.glob("*.plan"))
    for name in made:
        assert (tmp_path / name).read_text() == (SUITE_DIR / name).read_text(), f"{name}: run `hil missions suite`"
        assert not list(VALIDATOR.iter_errors(json.loads((SUITE_DIR / name).read_text())))
    kinds = {json.loads((SUITE_DIR / n).read_text())["generator"]["kind"] for n in made}
    assert kinds == set(KINDS)


@pytest.mark.parametrize("args,needle", [
    (["random", "--waypoints", "1"], "--waypoints"),
    (["zigzag", "--turn-angle", "200"], "--turn-angle"),
    (["polygon", "--origin", "95,0"], "latitude"),
    (["lawnmower", "--spacing", "abc"], "--spacing"),
    (["spiral"], "spiral"),
    (["zone-crossing", "--heading", "0"], "east or west"),
])
def test_bad_options_exit_2_with_one_line(tmp_path: Path, args: list[str], needle: str) -> None:
    out = tmp_path / "x.plan"
    proc = hil("missions", "generate", *args, "-o", str(out))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr, proc.stderr
    assert not out.exists()


def test_generate_refuses_what_it_cannot_make() -> None:
    with pytest.raises(GenerateError, match="UTM range"):
        generate("lawnmower", origin=(83.99, 0.0), heading=0.0, line_length=5000)


def test_a_fence_margin_the_planned_turns_breach_is_refused() -> None:
    from hil.sim.missions_gen import GenerateError, generate, plan_text

    route = generate("lawnmower", line_length=150.0, spacing=10.0, count=4, heading=0.0)
    with pytest.raises(GenerateError, match=r"--fence-margin 20 m: the planned turns reach .* use at least \d+ m"):
        plan_text(route, "x.plan", fence_margin_m=20.0)
    assert plan_text(route, "x.plan", fence_margin_m=100.0)
    assert plan_text(route, "x.plan", fence_margin_m=0.0)  # no fence


def test_random_min_leg_longer_than_max_leg_is_refused() -> None:
    from hil.sim.missions_gen import GenerateError, generate

    with pytest.raises(GenerateError, match=r"--min-leg 500 m is longer than --max-leg 100 m"):
        generate("random", min_leg=500.0, max_leg=100.0)
