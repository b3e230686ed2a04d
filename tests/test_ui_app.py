"""Pilot tests of the cockpit (``hil.ui.app``): the e-stop in every situation, arming
confirm / cancel / refusal, the modal cancelling itself, STALE display, replay controls.

Live tests run the real socket server (``hil.core.server``) on a stand-in core ticking at 100 Hz in
a thread (``hil.ui.testing``); every wait is on a condition with a generous timeout."""

from __future__ import annotations

import asyncio
import tempfile
from collections.abc import Callable
from pathlib import Path

import pytest
from textual.command import CommandPalette
from textual.widgets import Input

from hil.ui.app import CockpitApp, ConfirmScreen, LiveSource, TextPromptScreen, alert_text, screen_text
from hil.ui.replay_source import ReplaySource
from hil.ui.state import CockpitState
from hil.ui.testing import FakeCore, ThreadedLoop, fixed_snapshot

TIMEOUT = 20.0


async def until(pilot, cond: Callable[[], bool], timeout: float = TIMEOUT) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while not cond():
        if loop.time() > deadline:
            raise AssertionError("condition not met in time")
        await pilot.pause(0.02)


def run(coro) -> None:
    asyncio.run(coro)


@pytest.fixture
def sock_path():
    with tempfile.TemporaryDirectory(prefix="hil-ui-") as d:
        yield Path(d) / "core.sock"


async def _live(sock_path: Path, body, core: FakeCore | None = None, size=(100, 30)) -> None:
    with ThreadedLoop(sock_path, core=core) as loop:
        app = CockpitApp(LiveSource(sock_path))
        async with app.run_test(size=size) as pilot:
            await until(pilot, lambda: app.state.snapshot is not None)
            await body(app, pilot, loop.core)


async def _estop_reaches_core(app, pilot, core: FakeCore, key: str) -> None:
    await pilot.press(key)
    await until(pilot, lambda: core.supervisor.chart.active in ("Recovery", "Safe"))
    assert ("estop", None) in core.posted
    await until(pilot, lambda: any(m.get("state") in ("Recovery", "Safe") for m in app.state.estops))


@pytest.mark.parametrize("key", ["f9", "ctrl+e"])
def test_estop_plain(sock_path, key):
    async def body(app, pilot, core):
        await _estop_reaches_core(app, pilot, core, key)
        await until(pilot, lambda: app.state.state_name in ("Recovery", "Safe"))
    run(_live(sock_path, body))


@pytest.mark.parametrize("key", ["f9", "ctrl+e"])
def test_estop_with_the_arm_modal_open(sock_path, key):
    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await _estop_reaches_core(app, pilot, core, key)
        assert ("arm", None) not in core.posted
        await until(pilot, lambda: not isinstance(app.screen, ConfirmScreen))  # cancelled itself
        assert ("arm", None) not in core.posted
    run(_live(sock_path, body))


@pytest.mark.parametrize("key", ["f9", "ctrl+e"])
def test_estop_with_the_command_palette_open(sock_path, key):
    async def body(app, pilot, core):
        await pilot.press("ctrl+p")
        await until(pilot, lambda: isinstance(app.screen, CommandPalette))
        await pilot.press("a", "r")  # typing into the palette's input
        await _estop_reaches_core(app, pilot, core, key)
    run(_live(sock_path, body))


@pytest.mark.parametrize("key", ["f9", "ctrl+e"])
def test_estop_with_a_text_input_focused(sock_path, key):
    async def body(app, pilot, core):
        await pilot.press("m")
        await until(pilot, lambda: isinstance(app.screen, TextPromptScreen))
        inp = app.focused
        assert isinstance(inp, Input)
        await pilot.press("x")
        await _estop_reaches_core(app, pilot, core, key)
        assert "e" not in inp.value[len("tracking"):]  # ctrl+e is not the input's "end"+e
        # the prompt was for the state before the e-stop: it closes, nothing is sent from it
        await until(pilot, lambda: not isinstance(app.screen, TextPromptScreen))
        assert not any(name == "mode" for name, _ in core.posted)
    run(_live(sock_path, body))


def _replay_source() -> ReplaySource:
    frames = [fixed_snapshot(0.1 * k) for k in range(600)]
    for f in frames:
        f["available"] = []
    return ReplaySource(frames=frames, events=[], mission=FakeCore().mission_snapshot())


@pytest.mark.parametrize("key", ["f9", "ctrl+e"])
def test_estop_in_replay_stops_playback_and_sends_nothing(key):
    async def main():
        src = _replay_source()
        app = CockpitApp(src)
        async with app.run_test(size=(100, 30)) as pilot:
            await until(pilot, lambda: src.rt > src.t_start)  # playing
            await pilot.press(key)
            await pilot.pause()
            assert not src.playing
            rt = src.rt
            await pilot.pause(0.3)
            assert src.rt == rt
            assert any("playback stopped" in line for line in app.state.events)
            await pilot.press("a")  # no command path in replay
            await pilot.pause()
            assert not isinstance(app.screen, ConfirmScreen)
            assert src.refused_commands == 0 and app.state.available == []
    run(main())


def test_replay_play_pause_speed_seek():
    async def main():
        src = _replay_source()
        app = CockpitApp(src)
        async with app.run_test(size=(100, 30)) as pilot:
            await pilot.press("space")
            assert not src.playing
            rt0 = src.rt
            await pilot.press("right")
            assert src.rt == pytest.approx(rt0 + 10.0)
            assert app.state.get("t") == pytest.approx(0.1 * int((rt0 + 10.0) / 0.1 + 1e-9))
            await pilot.press("left")
            assert src.rt == pytest.approx(rt0)
            # histories rebuilt for the earlier time: the frames up to rt0, once each
            assert len(app.state.series["speed"]) == sum(1 for f in src.frames if f["t"] <= rt0)
            await pilot.press("plus")
            assert src.speed == 2.0
            await pilot.press("minus", "minus")
            assert src.speed == 0.5
            await pilot.press("space")
            await until(pilot, lambda: src.rt > src.t_start)
    run(main())


def test_arm_confirm_with_y_and_focus_on_cancel(sock_path):
    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        assert app.focused is not None and app.focused.id == "cancel"
        await pilot.press("a")  # the opening key again does not confirm
        await pilot.pause(0.1)
        assert ("arm", None) not in core.posted and isinstance(app.screen, ConfirmScreen)
        await pilot.press("y")
        await until(pilot, lambda: core.supervisor.chart.active == "Armed")
        assert ("arm", None) in core.posted
    run(_live(sock_path, body))


@pytest.mark.parametrize("how", ["enter", "escape"])
def test_arm_cancel(sock_path, how):
    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press(how)  # enter presses the focused Cancel
        await until(pilot, lambda: not isinstance(app.screen, ConfirmScreen))
        await pilot.pause(0.1)
        assert ("arm", None) not in core.posted and core.supervisor.chart.active == "Idle"
    run(_live(sock_path, body))


def test_refused_arm_shows_the_failed_checks_by_name(sock_path):
    core = FakeCore()
    core.fail_arm = ("gps_fresh", "throttle_in_envelope")

    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await until(pilot, lambda: app.state.last_refused == ["gps_fresh", "throttle_in_envelope"])
        assert core.supervisor.chart.active == "Idle"
        assert any("REFUSED: gps_fresh, throttle_in_envelope" in line for line in app.state.events)
        notes = [n.message for n in app._notifications]
        assert any("gps_fresh" in m and "throttle_in_envelope" in m for m in notes)
        app.redraw_all()
        await pilot.pause()
        assert "refused: gps_fresh, throttle_in_envelope" in screen_text(app)
    run(_live(sock_path, body, core=core))


def test_confirm_modal_cancels_itself_when_the_state_changes(sock_path):
    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        core.post_event("estop")  # another e-stop source (the remote one), underneath the modal
        await until(pilot, lambda: not isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")  # too late: nothing to confirm
        await pilot.pause(0.1)
        assert ("arm", None) not in core.posted
        assert any("cancelled" in n.message for n in app._notifications)
    run(_live(sock_path, body))


def test_actions_offered_only_when_the_state_allows(sock_path):
    async def body(app, pilot, core):
        await pilot.press("s")  # start is not possible in Idle
        await pilot.pause(0.1)
        assert not isinstance(app.screen, ConfirmScreen)
        texts = [t for t, _, _ in app.available_commands()]
        assert "Arm..." in texts and "Start mission..." not in texts and "E-STOP" in texts
        assert any(t.startswith("Mode: ") for t in texts)
    run(_live(sock_path, body))


def test_mode_change_through_the_prompt(sock_path):
    async def body(app, pilot, core):
        await pilot.press("m")
        await until(pilot, lambda: isinstance(app.screen, TextPromptScreen))
        inp = app.screen.query_one(Input)
        inp.value = "point_to_point:throttle_deg=20,steering_deg=-10"
        await pilot.press("enter")
        await until(pilot, lambda: any(name == "mode" for name, _ in core.posted))
        args = next(a for n, a in core.posted if n == "mode")
        assert args["mode"] == "point_to_point"
        assert float(args["throttle_deg"]) == 20.0 and float(args["steering_deg"]) == -10.0
    run(_live(sock_path, body))


class _StaticSource:
    """A source whose state the test sets; its clock is the test's."""

    replay = False

    def __init__(self) -> None:
        self.now = 100.0
        self.state = CockpitState(source="live", clock=lambda: self.now)
        self.sent: list[tuple[str, object]] = []

    def start(self, app) -> None:
        pass

    async def stop(self) -> None:
        pass

    def tick(self) -> None:
        pass

    def send_event(self, name, args=None, **extra) -> bool:
        self.sent.append((name, args))
        return True

    def estop(self, pressed_mono_ns: int) -> bool:
        return self.send_event("estop")

    def load_mission(self, path: str) -> bool:
        return True


def test_dashes_before_the_first_sample():
    async def main():
        src = _StaticSource()
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(80, 24)) as pilot:
            app.redraw_all()
            await pilot.pause()
            text = screen_text(app)
            assert text.splitlines()[0].strip().startswith("--")
            assert "fix --" in text and "gps --" in text and "psi         --" in text
    run(main())


def test_stale_when_a_sensor_stops():
    async def main():
        src = _StaticSource()
        st = src.state
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(80, 24)) as pilot:
            st.ingest({"type": "hello", "core": "sim", "mission": {"waypoints": []}}, now=src.now)
            st.ingest({"type": "snapshot", "data": fixed_snapshot(10.0)}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            assert "gps 0.05s" in screen_text(app)
            # the GPS stops: the core reports it stale with its age
            st.ingest({"type": "snapshot", "data": fixed_snapshot(13.2, gps_age=3.2, gps_state="stale")}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            assert "gps STALE 3.2s" in screen_text(app)
            # the core stops talking: every value is as old as the last snapshot
            src.now += 4.0
            app.redraw_all()
            await pilot.pause()
            text = screen_text(app)
            assert "STALE 4.0s" in text.splitlines()[0]
            assert "STALE 4.0s" in text.split("Actuators", 1)[0].split("TRACKING", 2)[2]
    run(main())


def test_estop_without_a_link_is_shown_and_sent_on_reconnect(sock_path):
    async def main():
        app = CockpitApp(LiveSource(sock_path))
        async with app.run_test(size=(80, 24)) as pilot:
            await pilot.press("f9")
            await pilot.pause()
            assert any("E-STOP NOT SENT" in line for line in app.state.events)
            with ThreadedLoop(sock_path) as loop:
                await until(pilot, lambda: loop.core.supervisor.chart.active in ("Recovery", "Safe"))
    run(main())


def test_layout_fits_80x24():
    async def main():
        src = _StaticSource()
        src.state.ingest({"type": "hello", "core": "sim", "mission": FakeCore().mission_snapshot()}, now=src.now)
        for k in range(100):
            src.state.ingest({"type": "snapshot", "data": fixed_snapshot(0.1 * k)}, now=src.now)
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(80, 24)) as pilot:
            for tab in ("1", "2", "3"):
                await pilot.press(tab)
                app.redraw_all()
                await pilot.pause()
                lines = screen_text(app).splitlines()
                assert len(lines) == 24
                assert "TRACKING" in lines[0] and "E-STOP" in lines[-1]
    run(main())


def test_ground_station_links_and_their_commands_are_shown():
    async def main():
        src = _StaticSource()
        st = src.state
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(80, 24)) as pilot:
            st.ingest({"type": "hello", "core": "sim", "mission": {"waypoints": []}}, now=src.now)
            snap = fixed_snapshot(10.0)
            snap["gcs"] = [{"endpoint": "udpin:127.0.0.1:14550", "heartbeat_age_s": 0.4, "signed": True,
                            "in_command": True, "error": None}]
            st.ingest({"type": "snapshot", "data": snap}, now=src.now)
            st.ingest({"type": "transition", "data": {"t": 9.0, "from": "Idle", "to": "Armed",
                                                      "cause": "operator arm", "origin": "gcs link 0"}}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            text = screen_text(app)
            assert "gcs0* 0.40s sig" in text.splitlines()[0]
            assert st.events[-1].endswith("(operator arm) [gcs link 0]")  # the event log (its own tab)
            snap["gcs"][0]["heartbeat_age_s"] = 5.0  # the ground station has gone quiet
            st.ingest({"type": "snapshot", "data": snap}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            assert "gcs0* STALE 5.0s" in screen_text(app).splitlines()[0]
    run(main())


# ------------------------------------------------------------------ the exploratory test's findings
def _status(app) -> str:
    return "\n".join(screen_text(app).splitlines()[:3])


def test_recovery_with_stale_encoders_points_at_the_kill_switch(sock_path):
    core = FakeCore()

    async def body(app, pilot, core):
        core.encoders_stale = True  # the encoders die: Recovery cannot reach Safe (0 V, the arm stays)
        await pilot.press("f9")
        await until(pilot, lambda: app.state.state_name == "Recovery" and app.state.get("throttle_deg") == 27.0)
        await pilot.pause(0.3)
        assert core.supervisor.chart.active == "Recovery"
        app.redraw_all()
        await until(pilot, lambda: "THROTTLE ARM NOT AT NEUTRAL" in screen_text(app).splitlines()[0])
        text = screen_text(app)
        top = text.splitlines()[0]
        assert "disarmed" not in top and "THROTTLE ARM NOT AT NEUTRAL" in top
        assert "FAILSAFE estop:recovery" in top
        assert "USE THE ENGINE KILL SWITCH: RECOVERY CANNOT REACH SAFE" in text
        thr = next(line for line in text.splitlines() if "thr " in line and "thr V" not in line)
        assert "STALE 14." in thr and "27.0" not in thr  # the dead encoders' last angle is not shown as current
    run(_live(sock_path, body, core=core))


def test_recovery_with_a_silent_dac_points_at_the_kill_switch(sock_path):
    """Field finding 3: the DAC node dies in Recovery: the commands to neutral are not arriving."""
    core = FakeCore()

    async def body(app, pilot, core):
        core.dac_silent = True  # the node dies as Recovery begins: 0 V from its watchdog, the arm stays
        await pilot.press("f9")
        await until(pilot, lambda: app.state.state_name == "Recovery"
                    and "dac_silent" in (app.state.get("failsafes") or {}))
        await pilot.pause(0.3)
        assert core.supervisor.chart.active == "Recovery"
        app.redraw_all()
        await until(pilot, lambda: "(DAC silent)" in screen_text(app).splitlines()[0])
        text = screen_text(app)
        top = text.splitlines()[0]
        assert "disarmed" not in top and "THROTTLE ARM NOT AT NEUTRAL? (DAC silent)" in top
        assert "USE THE ENGINE KILL SWITCH: RECOVERY CANNOT REACH SAFE (DAC SILENT, THROTTLE ARM" in text
        assert "servo STALE" in top or "servo STALE" in text
    run(_live(sock_path, body, core=core))


def test_the_failsafe_field_shows_why_recovery_happened_until_reset(sock_path):
    async def body(app, pilot, core):
        core.trip("gps_lost")
        await until(pilot, lambda: app.state.state_name == "Safe")
        app.redraw_all()
        await pilot.pause()
        assert app.state.get("failsafes") == {}  # the rule has cleared at the core
        assert "FAILSAFE gps_lost:recovery" in screen_text(app).splitlines()[0]
        await pilot.press("r")
        await until(pilot, lambda: app.state.state_name == "Idle")
        app.redraw_all()
        await pilot.pause()
        assert "FAILSAFE" not in screen_text(app).splitlines()[0]
    run(_live(sock_path, body))


def test_a_queued_estop_goes_only_to_its_core_and_a_new_core_is_not_adopted(sock_path):
    async def main():
        app = CockpitApp(LiveSource(sock_path))
        async with app.run_test(size=(100, 30)) as pilot:
            with ThreadedLoop(sock_path):
                await until(pilot, lambda: app.state.snapshot is not None and app.state.connected)
            await until(pilot, lambda: not app.state.connected)  # its core is gone
            await pilot.press("f9")
            app.redraw_all()
            await until(pilot, lambda: "E-STOP PENDING" in _status(app))
            assert "E-STOP PENDING" in _status(app) and "KILL SWITCH" in _status(app)
            with ThreadedLoop(sock_path) as other:  # another operator's core on the same socket
                await until(pilot, lambda: app.state.foreign_core is not None)
                await pilot.pause(0.5)
                assert ("estop", None) not in other.core.posted and other.core.heartbeats == 0
                assert other.core.supervisor.chart.active == "Idle"
                app.redraw_all()
                await until(pilot, lambda: "ANOTHER CORE" in _status(app))
                assert "ANOTHER CORE" in _status(app) and not app.state.connected
                assert any("queued E-STOP dropped" in line for line in app.state.events)
    run(main())


def test_a_queued_estop_expires_and_shows_its_age():
    src = LiveSource(Path("/nonexistent/core.sock"))
    assert not src.estop(123)
    assert src.estop_pending_age is not None and src.estop_pending_age < 1.0
    assert "E-STOP PENDING 0." in alert_text(src.state, src).plain
    src._estop_pending_at -= 6.0
    assert "E-STOP PENDING 6." in alert_text(src.state, src).plain
    src.tick()
    assert src.estop_pending_age is None and any("dropped" in line for line in src.state.events)


def test_estops_are_labelled_with_their_sender():
    st = CockpitState()
    st.ingest({"type": "hello", "core": "sim", "pid": 1, "client": 3, "mission": {}})
    st.ingest({"type": "estop", "t": 1.0, "client": 3, "role": "ui", "queued": False,
               "state_before": "Tracking", "state": "Recovery"})
    st.ingest({"type": "estop", "t": 2.0, "client": 5, "role": "ui", "queued": True,
               "state_before": "Idle", "state": "Recovery"})
    st.ingest({"type": "estop", "t": 3.0, "client": 7, "role": "estop", "queued": False,
               "state_before": "Safe", "state": "Safe"})
    lines = list(st.events)[-3:]
    assert "E-STOP from this UI:" in lines[0]
    assert "REMOTE: ui #5, queued" in lines[1]
    assert "REMOTE: estop #7" in lines[2]


def test_a_refused_mode_says_why_and_an_accepted_one_is_not_refused(sock_path):
    core = FakeCore()
    core.fail_arm = ("gps_fresh", "gps_fix")

    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await until(pilot, lambda: app.state.last_refused == ["gps_fresh", "gps_fix"])
        app.send_mode("point_to_point", {"throttle_deg": 15.0, "steering_deg": 5.0})
        await until(pilot, lambda: any(line == "mode point_to_point throttle_deg=15 steering_deg=5 accepted"
                                       for line in app.state.events))
        assert not any("MODE REFUSED" in n.message for n in app._notifications)
        app.send_mode("los_fixed_throttle", {"throttle_deg": 70.0})  # (the prompt pre-checks; the core too)
        await until(pilot, lambda: any("MODE REFUSED" in n.message for n in app._notifications))
        note = next(n.message for n in app._notifications if "MODE REFUSED" in n.message)
        assert "outside the envelope" in note and "gps_fresh" not in note
        assert any(line.startswith("mode los_fixed_throttle throttle_deg=70 REFUSED: ") for line in app.state.events)
        assert not any("{" in line for line in app.state.events)  # no dict repr
    run(_live(sock_path, body, core=core))


def test_the_mode_prompt_prechecks_the_envelope():
    src = _StaticSource()
    src.state.ingest({"type": "snapshot", "data": fixed_snapshot(1.0, "Idle")}, now=src.now)
    app = CockpitApp(src, timers=False)
    assert "outside" in (app.check_mode("los_fixed_throttle", {"throttle_deg": 70.0}) or "")
    assert app.check_mode("los_fixed_throttle", {"throttle_deg": 20.0}) is None


def test_the_refused_line_goes_after_a_successful_arm(sock_path):
    core = FakeCore()
    core.fail_arm = ("gps_fresh",)

    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await until(pilot, lambda: app.state.last_refused == ["gps_fresh"])
        core.fail_arm = ()
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await until(pilot, lambda: app.state.state_name == "Armed")
        app.redraw_all()
        await pilot.pause()
        assert "refused" not in screen_text(app)
        assert core.supervisor.refused == ("gps_fresh",)  # the core's field stays: the UI no longer shows it
    run(_live(sock_path, body, core=core))


def test_a_lost_fix_is_shown_as_nofix_not_as_the_last_fix():
    async def main():
        src = _StaticSource()
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(100, 30)) as pilot:
            snap = fixed_snapshot(10.0, gps_age=2.1, gps_state="stale")
            snap["gps_status"] = "no_fix"
            src.state.ingest({"type": "snapshot", "data": snap}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            line = screen_text(app).splitlines()[1]
            assert line.split()[:2] == ["fix", "NOFIX"] and "(last RTK 14 sat" in line and "gps STALE 2.1s" in line
            snap["gps_status"] = "ok"  # the receiver still says nothing new: the fix is as old as the gps
            src.state.ingest({"type": "snapshot", "data": snap}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            assert screen_text(app).splitlines()[1].split()[:3] == ["fix", "STALE", "2.1s"]
    run(main())


def test_link_down_ages_grow_the_kill_switch_line_stands_and_live_keys_go():
    async def main():
        src = _StaticSource()
        st = src.state
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(100, 30)) as pilot:
            st.ingest({"type": "hello", "core": "sim", "pid": 9, "mission": {"waypoints": []}}, now=src.now)
            st.ingest({"type": "snapshot", "data": fixed_snapshot(10.0, "Idle")}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            assert "a Arm" in screen_text(app).splitlines()[-1]
            st.ingest({"type": "bye", "reason": "core stopped: SIGTERM"}, now=src.now)
            st.connected = False
            src.now += 6.0
            app.redraw_all()
            await until(pilot, lambda: "LINK DOWN: USE THE ENGINE KILL SWITCH" in screen_text(app))
            text = screen_text(app)
            assert "LINK DOWN: USE THE ENGINE KILL SWITCH (core stopped: SIGTERM)" in text
            assert "gps STALE 6.0s" in text and "gyro STALE 6.0s" in text  # 0.05 / 0.01 s + 6 s: not frozen
            footer = text.splitlines()[-1]
            assert "E-STOP" in footer and "Arm" not in footer and "Mode" not in footer
            await pilot.press("a")
            await pilot.pause()
            assert not isinstance(app.screen, ConfirmScreen)
    run(main())


def test_the_confirm_button_shows_its_key(sock_path):
    async def body(app, pilot, core):
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await until(pilot, lambda: "Confirm [y]" in screen_text(app))
    run(_live(sock_path, body))


def test_the_palette_closes_on_a_state_change(sock_path):
    async def body(app, pilot, core):
        await pilot.press("ctrl+p")
        await until(pilot, lambda: isinstance(app.screen, CommandPalette))
        await pilot.pause(0.2)
        core.post_event("estop")  # the state changes underneath it
        await until(pilot, lambda: not isinstance(app.screen, CommandPalette))
        assert any("palette closed" in n.message for n in app._notifications)
    run(_live(sock_path, body))


def test_load_mission_is_offered_in_idle_and_safe_only():
    src = _StaticSource()
    app = CockpitApp(src, timers=False)
    for state, offered in (("Idle", True), ("Safe", True), ("Armed", False), ("Tracking", False)):
        src.state.connected = True
        src.state.ingest({"type": "snapshot", "data": fixed_snapshot(1.0, state)}, now=src.now)
        assert bool(app.check_action("load_mission", ())) is offered, state
        assert any(t == "Load mission..." for t, _, _ in app.available_commands()) is offered, state


def test_start_modal_says_what_the_selected_mode_does(sock_path):
    async def body(app, pilot, core):
        app.send_mode("point_to_point", {"throttle_deg": 10.0, "steering_deg": 0.0})
        await until(pilot, lambda: app.state.get("mode") == "point_to_point")
        await pilot.press("a")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await until(pilot, lambda: app.state.state_name == "Armed")
        await pilot.press("s")
        await until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await until(pilot, lambda: "START point_to_point?" in screen_text(app))
        text = screen_text(app)
        assert "START point_to_point?" in text and "initial-heading" not in text
        assert text.splitlines()[0].count("ARMED") == 1
    run(_live(sock_path, body))


def test_mission_loaded_only_when_a_mission_was_loaded():
    st = CockpitState()
    m = FakeCore().mission_snapshot()
    st.ingest({"type": "hello", "core": "sim", "pid": 1, "mission": m})
    st.ingest({"type": "mission", "data": {**m, "planned_path": [[0, 0], [1, 1]]}})  # replanned at start
    assert not any("mission loaded" in line for line in st.events)
    st.ingest({"type": "mission", "data": {"waypoints": [[5.0, 5.0, 3.0]], "geofence": None}})
    assert any("mission loaded (1 waypoints)" in line for line in st.events)


def test_the_mode_line_is_name_and_key_value_pairs():
    from hil.ui.app import mode_line

    assert mode_line("point_to_point", {"throttle_deg": 10.0, "steering_deg": -5.0}) == \
        "mode point_to_point throttle_deg=10 steering_deg=-5"
    assert mode_line("tracking", {}) == "mode tracking"
    assert mode_line("prescribed", {"profile": [[0.0, 0.0, 0.0], [5.0, 20.0, -5.0]]}) == \
        "mode prescribed profile=(2 points, 0-5 s)"


def test_a_key_given_twice_is_refused_in_the_palette_and_the_prompt():
    src = _StaticSource()
    src.state.ingest({"type": "snapshot", "data": fixed_snapshot(1.0, "Idle")}, now=src.now)
    app = CockpitApp(src, timers=False)
    parsed = app.parse_mode("point_to_point:throttle_deg=10,throttle_deg=20,steering_deg=0")
    assert isinstance(parsed, str) and "throttle_deg is given twice" in parsed


def test_the_palette_shows_a_key_given_twice_and_sends_nothing(sock_path):
    async def body(app, pilot, core):
        await pilot.press("ctrl+p")
        await until(pilot, lambda: isinstance(app.screen, CommandPalette))
        app.screen.query_one(Input).value = "mode point_to_point:throttle_deg=10,throttle_deg=20,steering_deg=0"
        await until(pilot, lambda: "given twice" in screen_text(app))
        await pilot.press("enter")
        await pilot.pause(0.2)
        assert not any(name == "mode" for name, _ in core.posted)
    run(_live(sock_path, body, size=(160, 40)))


def test_the_numbers_panel_is_titled_by_its_state_and_mode():
    from hil.ui.app import numbers_text

    st = CockpitState(source="live")
    for state, mode, title in (("Tracking", "tracking", "TRACKING"), ("PointToPoint", "point_to_point", "POINTTOPOINT"),
                               ("Recovery", "tracking", "RECOVERY  mode tracking"),
                               ("Safe", "point_to_point", "SAFE  mode point_to_point"),
                               ("Idle", "tracking", "IDLE  mode tracking")):
        st.ingest({"type": "snapshot", "data": fixed_snapshot(1.0, state, mode=mode)})
        first = numbers_text(st).plain.splitlines()[0]
        assert first == title, (state, first)
        assert "Tracking" not in first


def test_a_long_event_wraps_whole_in_the_event_panel():
    """A mission file's refusal keeps its reasons readable after the toast: the event panel wraps
    each line (indenting its continuation) instead of cutting it at the panel's width."""
    async def main():
        src = _StaticSource()
        st = src.state
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(100, 30)) as pilot:
            st.ingest({"type": "snapshot", "data": fixed_snapshot(1.0, "Idle")}, now=src.now)
            err = ("/data/trials/no_such_dir/mission.plan: not a QGroundControl plan: item 3 has no "
                   "coordinate; item 7 is outside the geofence; the geofence has 2 vertices")
            st.ingest({"type": "error", "error": err}, now=src.now)
            app.redraw_all()
            await pilot.pause()
            panel = app.query_one("#events")
            x = panel.region.x
            shown = [line[x:x + panel.size.width].strip() for line in screen_text(app).splitlines()]
            start = next(i for i, line in enumerate(shown) if line.startswith("core refused:"))
            joined = "".join(shown[start:start + 6])  # (the path is longer than the panel: it breaks)
            assert "".join(err.split()) in "".join(joined.split())
            assert "…" not in joined
    run(main())


def test_the_event_panel_is_wider_on_a_wide_terminal():
    async def main():
        src = _StaticSource()
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(160, 40)) as pilot:
            await pilot.pause()
            assert app.query_one("#events").size.width >= 50
        async with CockpitApp(_StaticSource(), timers=False).run_test(size=(80, 24)) as pilot:
            assert pilot.app.query_one("#events").size.width == 42
    run(main())


@pytest.mark.parametrize("width", [40, 30, 20])
def test_a_narrow_footer_keeps_the_estop_whole_and_the_keys_work(width):
    async def main():
        src = _StaticSource()
        src.state.connected = True
        src.state.ingest({"type": "snapshot", "data": fixed_snapshot(1.0, "Armed")}, now=src.now)
        app = CockpitApp(src, timers=False)
        async with app.run_test(size=(width, 10)) as pilot:
            app.redraw_all()
            await until(pilot, lambda: screen_text(app).splitlines()[-1].split()[:2] == ["F9", "E-STOP"])
            footer = screen_text(app).splitlines()[-1]
            assert footer.split()[:2] == ["F9", "E-STOP"], footer
            words = footer.split()
            assert all(w in ("F9", "E-STOP", "s", "Start", "d", "Disarm", "m", "Mode") for w in words), footer
            assert "palette" not in footer
            await pilot.press("d")  # dropped from the footer at 20 columns, still a key
            await until(pilot, lambda: ("disarm", None) in src.sent)
            await pilot.press("f9")
            await until(pilot, lambda: ("estop", None) in src.sent)
    run(main())


def test_a_field_log_that_stopped_recording_stands_in_the_alert_line():
    from hil.ui.state import CockpitState
    from hil.ui.testing import fixed_snapshot

    st = CockpitState(source="live", clock=lambda: 10.0)
    st.ingest({"type": "hello", "core": "sim", "mission": {"waypoints": []}}, now=10.0)
    st.ingest({"type": "snapshot", "data": fixed_snapshot(10.0)}, now=10.0)
    assert "FIELD LOG" not in alert_text(st, None).plain
    st.ingest({"type": "snapshot", "data": {**fixed_snapshot(10.1),
                                            "log_error": "cannot write the log: No space left on device"}}, now=10.1)
    assert "FIELD LOG FAILED: NOT RECORDING (cannot write the log: No space left on device)" in alert_text(st, None).plain
