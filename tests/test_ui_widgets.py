"""The cockpit's drawing (``hil.ui.widgets``): the fast paths draw what the plain ones do, panels
repaint only on change, the map's mission layer is drawn once; the Tracking panel's heading before
it is known; the replay's mode from the recorded mode events; the rough-water flag."""

from __future__ import annotations

import asyncio
import math
import random

import numpy as np
import pytest

from hil.record.log_reader import LogMessage
from hil.ui import replay_source
from hil.ui.app import CockpitApp, numbers_text, screen_text, status_text
from hil.ui.state import CockpitState
from hil.ui.testing import FixedSource, fixed_cockpit_state, fixed_snapshot
from hil.ui.widgets import GREEN, SKY, YELLOW, BrailleCanvas, MapView, _trace


def _trace_per_sample(cv: BrailleCanvas, xs: list[float], ys: list[float | None], colour: str, near_x: float,
                      jump_y: float | None) -> None:
    """The plain way: a line from every sample to the one before (or a lone dot)."""
    prev = None
    for x, y in zip(xs, ys):
        if y is None:
            prev = None
            continue
        if prev is not None and abs(x - prev[0]) < near_x and not (jump_y is not None and abs(y - prev[1]) > jump_y):
            cv.line(prev[0], prev[1], x, y, colour)
        else:
            cv.dot(x, y, colour)
        prev = (x, y)


@pytest.mark.parametrize("seed", range(40))
def test_trace_draws_the_dots_of_a_line_per_sample(seed):
    rng = random.Random(seed)
    w, h = rng.randint(1, 70), rng.randint(1, 20)
    n = rng.randint(0, 1500)
    noise = rng.choice([0.0, 0.05, 1.0, 8.0])
    wrap = rng.random() < 0.3
    xs = sorted(rng.uniform(-3.0, 2 * w + 3.0) for _ in range(n))
    ys: list[float | None] = []
    y = rng.uniform(0, 4 * h)
    for _ in range(n):
        y += rng.gauss(0, noise)
        if wrap and rng.random() < 0.01:
            y = 4 * h - y  # a jump, as a wrapped angle makes
        ys.append(None if rng.random() < 0.02 else y)
    a, b = BrailleCanvas(w, h), BrailleCanvas(w, h)
    for cv in (a, b):
        cv.dot(1.0, 1.0, YELLOW)  # something drawn before in another colour
    near_x, jump_y = a.px / 4, (a.py / 2 if wrap else None)
    _trace_per_sample(a, xs, ys, SKY, near_x, jump_y)
    _trace(b, np.array(xs, dtype=float), np.array(ys, dtype=float), SKY, near_x, jump_y)
    assert b.dots == a.dots
    assert b.colour == a.colour


_state = fixed_cockpit_state


def test_map_mission_layer_drawn_once_while_the_view_holds():
    st = _state(50)
    m = MapView()
    first = m.map_lines(st, 60, 20)
    for k in range(50, 60):  # the boat moves inside the mission's box: the view holds
        st.ingest({"type": "snapshot", "data": fixed_snapshot(0.1 * k)}, now=100.0)
        m.map_lines(st, 60, 20)
    assert m.layer_draws == 1
    st.mission = {"waypoints": [[0.0, 0.0, 3.0], [50.0, 50.0, 3.0]], "geofence": None}
    assert m.map_lines(st, 60, 20) != first
    assert m.layer_draws == 2


def test_map_draws_the_planned_path_in_green():
    """The core's mission snapshot carries the planned path (``Core.mission_snapshot``); the map draws
    it and names it in the legend, and a loop beyond the waypoints widens the view to hold it."""
    st = _state(50)
    st.mission = {"waypoints": [[0.0, 0.0, 5.0], [100.0, 0.0, 5.0], [100.0, 100.0, 5.0]], "geofence": None}
    m = MapView()
    plain = m.map_lines(st, 60, 20)
    loop = [[100.0 + 30.0 * math.sin(a / 10), -30.0 + 30.0 * math.cos(a / 10)] for a in range(0, 63)]
    st.mission = dict(st.mission, planned_path=[[0.0, 0.0]] + loop + [[100.0, 100.0]])
    lines = m.map_lines(st, 60, 20)
    legend = "".join(text for text, _ in lines[0])
    assert "path" in legend and "path" not in "".join(text for text, _ in plain[0])
    greens = [run for row in lines[1:] for run in row if GREEN in run[1]]
    assert greens
    assert lines[-1] != plain[-1]  # the scale changed: the loop reaches 60 m south of waypoint 1


def test_panels_repaint_only_on_change():
    async def main():
        app = CockpitApp(FixedSource(_state()), timers=False)
        async with app.run_test(size=(120, 40)) as pilot:
            app.redraw_all()
            await pilot.pause()
            m = app.query_one("#map", MapView)
            numbers = app.query_one("#numbers")
            r_map, r_num = m.repaints, numbers.repaints
            app.redraw_all()  # nothing new
            await pilot.pause()
            assert (m.repaints, numbers.repaints) == (r_map, r_num)
            app.state.ingest({"type": "snapshot", "data": fixed_snapshot(40.0)}, now=100.0)
            app.redraw_all()
            await pilot.pause()
            assert m.repaints == r_map + 1 and numbers.repaints == r_num + 1
            assert "leg 1" in screen_text(app)
    asyncio.run(main())


def test_heading_shown_only_once_known():
    st = CockpitState(source="live", clock=lambda: 100.0)
    snap = fixed_snapshot(5.0)
    snap["heading_known"] = False
    st.ingest({"type": "snapshot", "data": snap}, now=100.0)
    text = numbers_text(st).plain
    assert "heading not known yet" in text
    psi_line = next(line for line in text.splitlines() if line.strip().startswith("psi"))
    assert psi_line.split()[:2] == ["psi", "--"]
    snap = fixed_snapshot(5.1)
    st.ingest({"type": "snapshot", "data": snap}, now=100.0)
    psi_line = next(line for line in numbers_text(st).plain.splitlines() if line.strip().startswith("psi"))
    assert psi_line.split()[1] == f"{math.degrees(snap['estimates']['smo']['psi']):.1f}"


def test_the_status_line_says_rough_while_the_rough_water_profile_is_on():
    st = CockpitState(source="live", clock=lambda: 100.0)
    for rough in (False, True, False):
        snap = fixed_snapshot(5.0)
        snap["rough_water"] = rough
        st.ingest({"type": "snapshot", "data": snap}, now=100.0)
        first_line = status_text(st).plain.splitlines()[0]
        assert ("ROUGH" in first_line) is rough
        assert f"mode {snap['mode']}" in first_line


def test_replay_mode_from_the_recorded_mode_events(monkeypatch):
    def control(t: float) -> LogMessage:
        return LogMessage("/control", int(t * 1e9), {"t": t, "state": "Tracking", "psi_known": True})

    def mode_event(t: float, name: str) -> LogMessage:
        return LogMessage("/events/operator", int(t * 1e9),
                          {"t": t, "events": ["mode"], "args": {"mode": {"mode": name, "throttle_deg": 10.0}}})

    log = [control(0.0), LogMessage("/events/operator", 500_000_000, {"t": 0.5, "events": ["arm"]}), control(1.0),
           mode_event(1.5, "point_to_point"), control(2.0),
           mode_event(2.5, "prescribed"),
           LogMessage("/events/refusal", int(2.5e9), {"t": 2.5, "event": "mode", "reasons": ["not_idle"]}),
           control(3.0)]
    monkeypatch.setattr(replay_source, "read_log", lambda path, topics: iter(log))
    frames, _, _ = replay_source.load_frames("unused.mcap")  # type: ignore[arg-type]
    assert [f["mode"] for f in frames] == ["tracking", "tracking", "point_to_point", "point_to_point"]


def test_plot_headers_and_the_overview_agree_after_recovery():
    """One rule: the value now.  In Recovery the guidance has no desired speed or heading: the
    Plots headers say ``--`` as the Overview does, not the last value before."""
    from hil.ui.widgets import LinePlot

    st = CockpitState(source="live", clock=lambda: 100.0)
    for k in range(20):
        st.ingest({"type": "snapshot", "data": fixed_snapshot(0.1 * k)}, now=100.0)
    snap = fixed_snapshot(2.0, "Recovery")
    snap["guidance"] = {"speed": 1.5}
    snap["throttle_setpoint_deg"] = None
    st.ingest({"type": "snapshot", "data": snap}, now=100.0)
    speed = LinePlot("Surge speed", [("speed", "u", SKY), ("speed_d", "u_d", GREEN)], unit="m/s")
    heading = LinePlot("Heading", [("smo.psi", "psi", SKY), ("psi_d", "psi_d", GREEN)], unit="deg",
                       scale=57.29577951308232, wrap_deg=True)
    thr = LinePlot("Throttle arm", [("throttle_deg", "angle", SKY), ("throttle_setpoint_deg", "set", GREEN)])
    head = lambda p: "".join(text for text, _ in p.plot_lines(st, 60, 10)[0])  # noqa: E731
    assert "u 1.50" in head(speed) and "u_d --" in head(speed)
    assert "psi_d --" in head(heading)
    assert "angle 18.00" in head(thr) and "set --" in head(thr)
    numbers = numbers_text(st).plain
    assert "u_d         --" in numbers and "psi_d         --" in numbers


def _utm_state(mission: bool) -> CockpitState:
    st = CockpitState(source="live", clock=lambda: 100.0)
    if mission:
        st.ingest({"type": "hello", "core": "sim", "pid": 1,
                   "mission": {"waypoints": [[354000.0, 4698900.0, 5.0], [354400.0, 4699000.0, 5.0]]}}, now=100.0)
    for k in range(100):
        snap = fixed_snapshot(0.5 * k)
        for d in [snap["measured"], *snap["estimates"].values()]:
            d["x"] += 354250.0
            d["y"] += 4698950.0
        st.ingest({"type": "snapshot", "data": snap}, now=100.0)
    return st


def test_observer_x_y_are_offsets_from_a_named_reference_with_a_time_axis():
    from hil.ui.widgets import LinePlot

    plot = LinePlot("X", [("meas.x", "meas", YELLOW), ("smo.x", "SMO", SKY)], unit="m", offset="x")
    lines = plot.plot_lines(_utm_state(mission=True), 70, 12)
    text = ["".join(t for t, _ in line) for line in lines]
    assert text[0].startswith("X [m from H]")
    assert "meas 389.30" in text[0]  # 354250 + 40 + 2 * 49.5 + 0.3 - 354000
    assert not any("e+0" in line for line in text)
    top, bottom = text[1].split()[0], text[-2].split()[0]
    assert top != bottom and float(top) > float(bottom)  # the scale can be read
    assert "-60s" in text[-1] and "-30s" in text[-1] and "0s t=49.5" in text[-1]
    y = LinePlot("Y", [("meas.y", "meas", YELLOW)], unit="m", offset="y").plot_lines(_utm_state(mission=False), 70, 12)
    assert "".join(t for t, _ in y[0]).startswith("Y [m from 1st fix]")
    assert "meas 24.75" in "".join(t for t, _ in y[0])  # 0.5 m/s for 49.5 s since the first fix


def test_a_small_plot_says_its_span_in_the_title():
    from hil.ui.widgets import LinePlot

    lines = LinePlot("X'", [("smo.vx", "SMO", SKY)], unit="m/s").plot_lines(_utm_state(mission=True), 60, 5)
    assert "".join(t for t, _ in lines[0]).startswith("X' [m/s] last 60 s")
    assert len(lines) == 5


def _lines_per_cell(cv: BrailleCanvas, style: str = "") -> list:
    """``BrailleCanvas.lines`` the plain way: every cell visited."""
    pre = style + " " if style else ""
    out = []
    for r in range(cv.h):
        runs, text, cur = [], [], None
        for i in range(r * cv.w, r * cv.w + cv.w):
            if i in cv.chars:
                ch, st = cv.chars[i]
                st = pre + st if st else style
            elif cv.dots[i]:
                ch = chr(0x2800 + cv.dots[i])
                st = pre + cv.colour[i] if cv.colour[i] else style
            else:
                ch, st = " ", style
            if st != cur:
                if text:
                    runs.append(("".join(text), cur or ""))
                text, cur = [ch], st
            else:
                text.append(ch)
        if text:
            runs.append(("".join(text), cur or ""))
        out.append(tuple(runs))
    return out


@pytest.mark.parametrize("seed", range(30))
def test_canvas_lines_visit_only_the_drawn_cells_and_give_the_same_runs(seed):
    rng = random.Random(seed)
    cv = BrailleCanvas(rng.randint(1, 90), rng.randint(1, 30))
    for _ in range(rng.choice([0, 1, 5, 60, 600])):
        cv.dot(rng.uniform(-2, cv.px + 2), rng.uniform(-2, cv.py + 2), rng.choice([SKY, YELLOW, GREEN, None]))
    for _ in range(rng.choice([0, 1, 4])):
        cv.char(rng.uniform(0, cv.px), rng.uniform(0, cv.py), rng.choice("Ho@"), rng.choice(["bold", ""]))
    for style in ("", "dim"):
        assert cv.lines(style) == _lines_per_cell(cv, style)
