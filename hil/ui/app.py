"""The Textual cockpit: status bar, map, plots, actuators, event log; e-stop on F9 / Ctrl+E.

One ``CockpitApp`` for the live core (``LiveSource``: the socket) and for replay
(``hil.ui.replay_source.ReplaySource``): both fill a ``hil.ui.state.CockpitState``, the screens
only draw it.  Numbers redraw at 10 Hz, plots and map at 5 Hz, only the visible tab's, and a
panel repaints only when what it shows changed (``hil.ui.widgets.StripView``).

The e-stop is an App-level *priority* binding (F9, Ctrl+E): it is handled before any widget, modal,
input or the command palette sees the key, needs no confirmation, and is sent on the socket at
once (in replay it stops playback; nothing is ever sent to hardware from a replay).  Arm, start and
resume go through ``ConfirmScreen`` (focus on Cancel, confirm with ``y``, which opens nothing); it
cancels itself when the chart state or the allowed events change underneath it.  Every action is
offered (footer, palette) only when the core says the current state allows it (``available``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, Protocol

from rich.text import Text
from textual import on
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.command import DiscoveryHit, Hit, Hits, Provider
from textual.containers import Grid, Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Footer, Input, Label, Static, TabbedContent, TabPane

from hil.ui.client import LiveLink
from hil.ui.state import LINK_STALE_S, CockpitState, fmt_age, fmt_value
from hil.ui.widgets import (ACTUAL, BLUE, DESIRED, GREEN, MEASURED, ORANGE, SMO, STO, VERMILLION, YELLOW,
                            LinePlot, MapView, TextView, gauge)

NUMBERS_HZ = 10.0
PLOTS_HZ = 5.0
HEARTBEAT_S = 0.25
MODES = ("tracking", "point_to_point", "prescribed", "los_fixed_throttle", "speed_heading_hold")
MODE_HELP = {
    "tracking": "LOS guidance, surge and heading SMCs (the mission)",
    "point_to_point": "fixed throttle and wheel angles: throttle_deg=, steering_deg=",
    "prescribed": "a throttle/steering profile: profile_file=PATH",
    "los_fixed_throttle": "LOS steering at a fixed throttle: throttle_deg=",
    "speed_heading_hold": "hold speed and heading: speed_mps=, heading_deg=",
}
STATE_STYLE = {"RECOVERY": f"bold reverse {VERMILLION}", "SAFE": f"bold reverse {ORANGE}",
               "TRACKING": f"bold reverse {GREEN}", "INITIALHEADING": f"bold reverse {GREEN}",
               "ARMED": f"bold reverse {YELLOW}", "IDLE": "bold reverse", "DONE": f"bold reverse {BLUE}"}
CONFIRM_KEY = "y"


class Source(Protocol):
    """Where the cockpit's state comes from, and where its commands go."""

    state: CockpitState
    replay: bool

    def start(self, app: CockpitApp) -> None: ...

    async def stop(self) -> None: ...

    def tick(self) -> None: ...

    def send_event(self, name: str, args: dict[str, Any] | None = None, **extra: Any) -> bool: ...

    def estop(self, pressed_mono_ns: int) -> bool: ...

    def load_mission(self, path: str) -> bool: ...


class LiveSource:
    """The running core, over its Unix socket (``hil.ui.client.LiveLink``)."""

    replay = False

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.state = CockpitState(source="live")
        self.link: LiveLink | None = None
        self.app: CockpitApp | None = None
        self._ids = 0
        self._estop_pending: int | None = None  # pressed while the link was down: sent on reconnect

    def start(self, app: CockpitApp) -> None:
        self.app = app
        self.link = LiveLink(self.path, self._on_message, self._on_status)
        self.link.start()

    async def stop(self) -> None:
        if self.link is not None:
            await self.link.stop()

    def tick(self) -> None:
        if self.link is not None and self.link.connected:
            self.link.send("heartbeat")

    def _on_message(self, msg: dict[str, Any]) -> None:
        self.state.ingest(msg)
        if self.app is not None:
            self.app.on_core_message(msg)

    def _on_status(self, ok: bool, why: str | None) -> None:
        st = self.state
        was = st.connected
        st.connected = ok
        st.link_error = why
        if not ok and was:
            st.log(f"LINK LOST: {why}")
        if ok and self._estop_pending is not None and self.link is not None:
            pressed, self._estop_pending = self._estop_pending, None
            self.link.send("event", name="estop", id="estop-retry", pressed_mono_ns=pressed)
            st.log("E-STOP pressed while the link was down: sent now")
        st.version += 1

    def send_event(self, name: str, args: dict[str, Any] | None = None, **extra: Any) -> bool:
        if self.link is None:
            return False
        self._ids += 1
        fields: dict[str, Any] = {"name": name, "id": self._ids, **extra}
        if args is not None:
            fields["args"] = args
        return self.link.send("event", **fields)

    def estop(self, pressed_mono_ns: int) -> bool:
        ok = self.send_event("estop", pressed_mono_ns=pressed_mono_ns)
        if not ok:
            self._estop_pending = pressed_mono_ns
        return ok

    def load_mission(self, path: str) -> bool:
        if self.link is None:
            return False
        self._ids += 1
        return self.link.send("load_mission", path=path, id=self._ids)


# ------------------------------------------------------------------ modals
class ConfirmScreen(ModalScreen[bool]):
    """A deliberate action: focus on Cancel, ``y`` confirms; cancelled if the state changes."""

    BINDINGS = [Binding(CONFIRM_KEY, "confirm", "Confirm"), Binding("escape,n", "cancel", "Cancel")]

    def __init__(self, event: str, title: str, detail: str, opened_state: str | None,
                 opened_available: tuple[str, ...]) -> None:
        super().__init__()
        self.event, self.title_text, self.detail = event, title, detail
        self.opened_state, self.opened_available = opened_state, opened_available

    def compose(self) -> ComposeResult:
        with Vertical(id="confirm-box"):
            yield Label(self.title_text, id="confirm-title")
            yield Label(self.detail, id="confirm-detail")
            with Horizontal(id="confirm-buttons"):
                yield Button("Cancel", id="cancel", variant="primary")
                yield Button(f"Confirm [{CONFIRM_KEY}]", id="confirm", variant="warning")

    def on_mount(self) -> None:
        self.query_one("#cancel", Button).focus()
        self.set_interval(0.05, self._watch_state)

    def _watch_state(self) -> None:
        st = self.app.state  # type: ignore[attr-defined]
        if st.state_name != self.opened_state or self.event not in st.available:
            self.app.notify(f"{self.event} cancelled: the state changed to {str(st.state_name).upper()}",
                            severity="warning")
            self.dismiss(False)

    def action_confirm(self) -> None:
        self.dismiss(True)

    def action_cancel(self) -> None:
        self.dismiss(False)

    @on(Button.Pressed)
    def _pressed(self, ev: Button.Pressed) -> None:
        self.dismiss(ev.button.id == "confirm")


class TextPromptScreen(ModalScreen[str | None]):
    """One line of input (a mode spec, a mission file); Enter submits, Escape cancels."""

    BINDINGS = [Binding("escape", "cancel", "Cancel")]

    def __init__(self, title: str, help_text: str, value: str = "", placeholder: str = "") -> None:
        super().__init__()
        self.title_text, self.help_text, self.value, self.placeholder = title, help_text, value, placeholder

    def compose(self) -> ComposeResult:
        with Vertical(id="prompt-box"):
            yield Label(self.title_text, id="prompt-title")
            yield Input(value=self.value, placeholder=self.placeholder, id="prompt-input")
            yield Static(self.help_text, id="prompt-help")

    def on_mount(self) -> None:
        self.query_one(Input).focus()

    @on(Input.Submitted)
    def _submitted(self, ev: Input.Submitted) -> None:
        self.dismiss(ev.value.strip() or None)

    def action_cancel(self) -> None:
        self.dismiss(None)


# ------------------------------------------------------------------ palette
class CoreCommands(Provider):
    """The operator's commands the current state allows; ``mode NAME:k=v,...`` typed in full."""

    def _commands(self) -> list[tuple[str, Callable[[], Any], str]]:
        app: CockpitApp = self.app  # type: ignore[assignment]
        return app.available_commands()

    async def discover(self) -> Hits:
        for text, cb, help_text in self._commands():
            yield DiscoveryHit(text, cb, help=help_text)

    async def search(self, query: str) -> Hits:
        app: CockpitApp = self.app  # type: ignore[assignment]
        matcher = self.matcher(query)
        for text, cb, help_text in self._commands():
            score = matcher.match(text)
            if score > 0:
                yield Hit(score, matcher.highlight(text), cb, help=help_text)
        q = query.strip()
        if q.lower().startswith("mode ") and "mode" in app.state.available:
            spec = q[5:].strip()
            parsed = app.parse_mode(spec)
            if isinstance(parsed, tuple):
                yield Hit(1.0, f"Set mode {spec}", partial(app.send_mode, *parsed), help="send this mode to the core")
            else:
                yield Hit(0.5, f"mode {spec}: {parsed}", lambda: None, help="not a valid mode spec")


# ------------------------------------------------------------------ the app
class CockpitApp(App[int]):
    """The cockpit on a ``Source`` (the live core or a replayed log)."""

    CSS_PATH = "cockpit.tcss"
    TITLE = "boat-hil"
    COMMANDS = App.COMMANDS | {CoreCommands}
    BINDINGS = [
        Binding("f9", "estop", "E-STOP", priority=True, key_display="F9/^E"),
        Binding("ctrl+e", "estop", "E-STOP", priority=True, key_display="^E", show=False),
        Binding("a", "arm", "Arm"),
        Binding("s", "start", "Start"),
        Binding("u", "resume", "Resume"),
        Binding("x", "stop", "Stop"),
        Binding("d", "disarm", "Disarm"),
        Binding("r", "reset", "Reset"),
        Binding("m", "mode", "Mode"),
        Binding("l", "load_mission", "Mission"),
        Binding("space", "play_pause", "Play/Pause"),
        Binding("plus,equals_sign", "speed(2.0)", "Faster", key_display="+"),
        Binding("minus", "speed(0.5)", "Slower", key_display="-"),
        Binding("right", "seek(10)", "+10s", key_display="→", priority=True),
        Binding("left", "seek(-10)", "-10s", key_display="←", priority=True),
        Binding("1", "tab('overview')", "Overview", show=False),
        Binding("2", "tab('plots')", "Plots", show=False),
        Binding("3", "tab('observers')", "Observers", show=False),
    ]
    LIVE_ONLY = {"arm", "start", "resume", "stop", "disarm", "reset", "mode", "load_mission"}
    REPLAY_ONLY = {"play_pause", "speed", "seek"}

    def __init__(self, source: Source, *, timers: bool = True) -> None:
        super().__init__()
        self.source = source
        self.state = source.state
        self._use_timers = timers
        self._available: tuple[str, ...] = ()
        self._panels: dict[str, TextView] = {}

    # ---------------------------------------------------------- layout
    def compose(self) -> ComposeResult:
        yield TextView(id="status")
        with TabbedContent(initial="overview", id="tabs"):
            with TabPane("1 Overview", id="overview"):
                with Horizontal():
                    yield MapView(id="map")
                    with Vertical(id="side"):
                        yield TextView(id="numbers")
                        yield TextView(id="actuators")
                        yield TextView(id="events")
            with TabPane("2 Plots", id="plots"):
                with Grid(classes="grid2"):
                    yield LinePlot("Heading", [("smo.psi", "psi", ACTUAL), ("psi_d", "psi_d", DESIRED)],
                                   unit="deg", scale=57.29577951308232, wrap_deg=True, id="p-heading")
                    yield LinePlot("Surge speed", [("speed", "u", ACTUAL), ("speed_d", "u_d", DESIRED)],
                                   unit="m/s", id="p-speed")
                    yield LinePlot("Throttle arm", [("throttle_deg", "angle", ACTUAL),
                                                    ("throttle_setpoint_deg", "set", DESIRED)], unit="deg", id="p-thr")
                    yield LinePlot("Wheel", [("steering_deg", "angle", ACTUAL),
                                             ("steering_setpoint_deg", "set", DESIRED)], unit="deg", id="p-str")
            with TabPane("3 Observers", id="observers"):
                with Grid(classes="grid3"):
                    for key, title, unit, scale, wrap in (
                            ("x", "X", "m", 1.0, False), ("y", "Y", "m", 1.0, False),
                            ("psi", "psi", "deg", 57.29577951308232, True), ("vx", "X'", "m/s", 1.0, False),
                            ("vy", "Y'", "m/s", 1.0, False), ("r", "psi'", "deg/s", 57.29577951308232, False)):
                        series = [(f"smo.{key}", "SMO", SMO), (f"sto.{key}", "STO", STO)]
                        if key in ("x", "y", "psi"):
                            series.insert(0, (f"meas.{key}", "meas", MEASURED))
                        yield LinePlot(title, series, unit=unit, scale=scale, wrap_deg=wrap, id=f"o-{key}")
        if self.source.replay:
            yield TextView(id="replaybar")
        yield Footer()

    def on_mount(self) -> None:
        self.source.start(self)
        if self._use_timers:
            self.set_interval(1.0 / NUMBERS_HZ, self.refresh_numbers)
            self.set_interval(1.0 / PLOTS_HZ, self.refresh_plots)
            self.set_interval(HEARTBEAT_S, self.source.tick)
        self.refresh_numbers()

    async def on_unmount(self) -> None:
        await self.source.stop()

    # ---------------------------------------------------------- bindings
    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in self.REPLAY_ONLY:
            return self.source.replay
        if action in self.LIVE_ONLY:  # offered only when the core says the state allows it
            if self.source.replay:
                return False
            if action == "load_mission":
                return self.state.state_name == "Idle"
            return action in self.state.available
        return True

    def available_commands(self) -> list[tuple[str, Callable[[], Any], str]]:
        av = self.state.available
        out: list[tuple[str, Callable[[], Any], str]] = []
        names = {"arm": ("Arm...", "confirm, then arm (checks run in the core)"),
                 "start": ("Start mission...", "confirm, then the initial-heading leg and the mission"),
                 "resume": ("Resume...", "confirm, then resume"),
                 "stop": ("Stop", "stop the run (controlled)"), "disarm": ("Disarm", "back to Idle"),
                 "reset": ("Reset", "Safe -> Idle")}
        for ev, (text, help_text) in names.items():
            if ev in av:
                out.append((text, partial(self.do_action, ev), help_text))
        if "mode" in av:
            for m in self.mode_names():
                out.append((f"Mode: {m}", partial(self.prompt_mode, m), MODE_HELP.get(m, "")))
        if not self.source.replay and self.state.state_name == "Idle":
            out.append(("Load mission...", partial(self.do_action, "load_mission"), "a QGroundControl .plan file"))
        out.append(("E-STOP", self.action_estop, "F9 / Ctrl+E, any time"))
        return out

    @staticmethod
    def mode_names() -> tuple[str, ...]:
        try:
            from supervisor import modes

            names = getattr(modes, "MODE_NAMES", None) or getattr(modes, "MODES", None)
            if names:
                return tuple(names)
        except Exception:
            pass
        return MODES

    @staticmethod
    def parse_mode(spec: str) -> tuple[str, dict[str, Any]] | str:
        try:
            from supervisor.modes import parse_mode_spec
        except ImportError:
            name, _, rest = spec.partition(":")
            args: dict[str, Any] = {}
            for kv in filter(None, rest.split(",")):
                k, _, v = kv.partition("=")
                try:
                    args[k.strip()] = float(v)
                except ValueError:
                    args[k.strip()] = v.strip()
            return (name.strip(), args) if name.strip() else "empty mode"
        try:
            parsed = parse_mode_spec(spec)
        except Exception as exc:  # the parser's message is for the operator
            return str(exc)
        if isinstance(parsed, dict):  # {"mode": NAME, ...}: the event's args as they are
            args = dict(parsed)
            return str(args.pop("mode")), args
        name, args = parsed
        return name, dict(args)

    # ---------------------------------------------------------- actions
    def action_estop(self) -> None:
        pressed = time.monotonic_ns()
        if self.source.replay:
            self.source.estop(pressed)
            self.state.log("E-STOP in replay: playback stopped (nothing is sent anywhere)")
            self.notify("E-STOP: replay paused", severity="warning")
            return
        if self.source.estop(pressed):
            self.state.log("E-STOP sent")
            self.notify("E-STOP sent", severity="error", timeout=3)
        else:
            self.state.log("E-STOP NOT SENT: no link to the core; it is sent on reconnect. USE THE KILL SWITCH")
            self.notify("E-STOP NOT SENT: no link to the core. Use the kill switch.", severity="error", timeout=10)
        self.refresh_numbers()

    def action_arm(self) -> None:
        self._confirm("arm", "ARM the boat?", "Holds both axes at neutral and measures the gyro bias.")

    def action_start(self) -> None:
        self._confirm("start", "START the mission?", "The boat runs the initial-heading leg, then the mission.")

    def action_resume(self) -> None:
        self._confirm("resume", "RESUME?", "The boat moves again.")

    def _confirm(self, event: str, title: str, detail: str) -> None:
        st = self.state
        if event not in st.available:
            self.notify(f"{event} is not possible in {str(st.state_name).upper()}", severity="warning")
            return

        def done(ok: bool | None) -> None:
            if ok:
                if self.source.send_event(event):
                    self.state.log(f"{event} sent")
                else:
                    self.notify(f"{event} NOT sent: no link to the core", severity="error")

        self.push_screen(ConfirmScreen(event, title, detail, st.state_name, tuple(st.available)), done)

    def action_stop(self) -> None:
        self._direct("stop")

    def action_disarm(self) -> None:
        self._direct("disarm")

    def action_reset(self) -> None:
        self._direct("reset")

    def _direct(self, event: str) -> None:
        if event not in self.state.available:
            self.notify(f"{event} is not possible in {str(self.state.state_name).upper()}", severity="warning")
            return
        if self.source.send_event(event):
            self.state.log(f"{event} sent")
        else:
            self.notify(f"{event} NOT sent: no link to the core", severity="error")

    def do_action(self, name: str) -> None:
        getattr(self, f"action_{name}")()

    def action_mode(self) -> None:
        self.prompt_mode(str(self.state.get("mode") or "tracking"))

    def prompt_mode(self, name: str) -> None:
        if "mode" not in self.state.available:
            self.notify(f"no mode change in {str(self.state.state_name).upper()}", severity="warning")
            return
        help_text = "\n".join(f"{m}: {MODE_HELP.get(m, '')}" for m in self.mode_names())

        def done(spec: str | None) -> None:
            if spec is None:
                return
            parsed = self.parse_mode(spec)
            if isinstance(parsed, str):
                self.notify(f"mode not sent: {parsed}", severity="error")
                return
            self.send_mode(*parsed)

        self.push_screen(TextPromptScreen("Mode  NAME[:key=value,...]", help_text, value=name), done)

    def send_mode(self, name: str, args: dict[str, Any]) -> None:
        if self.source.send_event("mode", {"mode": name, **args}):
            self.state.log(f"mode {name} {args or ''} sent")
        else:
            self.notify("mode NOT sent: no link to the core", severity="error")

    def action_load_mission(self) -> None:
        def done(path: str | None) -> None:
            if path and not self.source.load_mission(path):
                self.notify("mission NOT sent: no link to the core", severity="error")

        self.push_screen(TextPromptScreen("Load mission (.plan)", "a path the core can read", placeholder="missions/x.plan"),
                         done)

    def action_play_pause(self) -> None:
        getattr(self.source, "play_pause", lambda: None)()

    def action_speed(self, factor: float) -> None:
        getattr(self.source, "change_speed", lambda f: None)(factor)

    def action_seek(self, seconds: float) -> None:
        getattr(self.source, "seek_by", lambda s: None)(seconds)

    def action_tab(self, tab: str) -> None:
        self.query_one(TabbedContent).active = tab  # drawn on TabActivated

    # ---------------------------------------------------------- core messages
    def on_core_message(self, msg: dict[str, Any]) -> None:
        if msg.get("type") == "result" and msg.get("refused") and not msg.get("accepted"):
            self.notify(f"{str(msg.get('event')).upper()} REFUSED: failed checks: {', '.join(msg['refused'])}",
                        severity="error", timeout=15)
        elif msg.get("type") == "error":
            self.notify(f"core: {msg.get('error')}", severity="error", timeout=8)

    # ---------------------------------------------------------- drawing
    def _active_tab(self) -> str | None:
        try:
            return self.query_one("#tabs", TabbedContent).active
        except Exception:  # not mounted yet / being torn down
            return None

    def _show(self, selector: str, text: Text) -> None:
        """``text`` into a panel (which repaints only what changed)."""
        w = self._panels.get(selector)
        if w is None:
            w = self._panels[selector] = self.query_one(selector, TextView)
        w.show_text(text)

    def refresh_numbers(self, every_tab: bool = False) -> None:
        """The status bar (and replay bar) and, on the Overview tab (or ``every_tab``), its panels."""
        st = self.state
        if hasattr(self.source, "tick_replay"):
            self.source.tick_replay()
        av = tuple(st.available)
        if av != self._available and self.screen_stack:  # (an app being torn down has no screen left)
            self._available = av
            self.refresh_bindings()
        try:
            self._show("#status", status_text(st))
            if every_tab or self._active_tab() == "overview":  # hidden, they are drawn when shown
                self._show("#numbers", numbers_text(st))
                self._show("#actuators", actuators_text(st, self.query_one("#actuators").size.width))
                ev = self.query_one("#events", TextView)
                n = max(1, ev.size.height - 1)
                events = Text("Events\n", "bold") + Text("\n".join(list(st.events)[-n:]))
                events.no_wrap, events.overflow = True, "ellipsis"  # a long event ends in …
                self._show("#events", events)
            if self.source.replay:
                self._show("#replaybar", self.source.bar_text())  # type: ignore[attr-defined]
        except Exception:  # not mounted yet / being torn down
            pass

    def refresh_plots(self) -> None:
        """The visible tab's plots and map (each repaints only if what it shows changed)."""
        tab = self._active_tab()
        if tab is None:
            return
        try:
            pane = self.query_one(f"#{tab}")
        except Exception:
            return
        for plot in pane.query(LinePlot):
            plot.draw(self.state)
        for chart in pane.query(MapView):
            chart.draw(self.state)

    @on(TabbedContent.TabActivated)
    def _tab_shown(self) -> None:
        self.refresh_numbers()
        self.call_after_refresh(self.refresh_plots)  # once the pane has its size

    def redraw_all(self) -> None:
        """Everything now, shown or not (tests and snapshots: no timers)."""
        self.refresh_numbers(every_tab=True)
        for plot in self.query(LinePlot):
            plot.draw(self.state)
        for chart in self.query(MapView):
            chart.draw(self.state)


# ------------------------------------------------------------------ text panels
def _sensor(st: CockpitState, name: str) -> tuple[str, str]:
    h = (st.get("health") or {}).get(name) or {}
    state = h.get("state")
    age = h.get("age_s")
    if h.get("error"):
        return f"ERROR {h['error']}"[:24], f"bold {VERMILLION}"
    text = fmt_age(age, state == "stale")
    return text, (f"bold {VERMILLION}" if state == "stale" else "")


def status_text(st: CockpitState) -> Text:
    t = Text(no_wrap=True, overflow="ellipsis")
    age = st.snapshot_age()
    stale = age is not None and age > LINK_STALE_S
    name = st.state_name
    label = "--" if name is None else name.upper()
    t.append(f" {label} ", STATE_STYLE.get(label, "bold reverse"))
    if stale:
        t.append(f" STALE {age:.1f}s ", f"bold reverse {VERMILLION}")
    mode = st.get("mode")
    t.append("  mode ", "dim")
    t.append(str(mode) if mode is not None else "--")
    if st.get("rough_water"):
        t.append(" ROUGH", f"bold {ORANGE}")  # the supervisor's rough-water profile is in force
    armed = st.get("armed")
    t.append("  ")
    t.append("--" if armed is None else ("ARMED" if armed else "disarmed"), f"bold {YELLOW}" if armed else "")
    fs = st.get("failsafes") or {}
    if fs:
        t.append("  FAILSAFE " + ",".join(f"{k}:{v}" for k, v in fs.items()), f"bold {VERMILLION}")
    if st.source == "replay":
        t.append("  REPLAY (no commands)", f"bold {ORANGE}")
    else:
        link = st.link_age()
        t.append("  link ", "dim")
        if not st.connected:
            t.append("DOWN" + (f" {link:.1f}s" if link is not None else ""), f"bold reverse {VERMILLION}")
        else:
            t.append(fmt_age(link, link is not None and link > LINK_STALE_S),
                     f"bold {VERMILLION}" if link is not None and link > LINK_STALE_S else "")
        _gcs_links(t, st)
    t.append("\n")
    gps = st.get("gps") or {}
    t.append(" fix ", "dim")
    if not gps:
        t.append("--")
    else:
        q = gps.get("fix_quality")
        t.append(_FIX.get(q, f"q{q}") if q is not None else "--")
        sats = gps.get("satellites")
        hdop = gps.get("hdop")
        t.append(f" {sats if sats is not None else '--'} sat HDOP {hdop:.1f}" if hdop is not None
                 else f" {sats if sats is not None else '--'} sat HDOP --")
    for name_, short in (("gps", "gps"), ("gyro", "gyro"), ("encoders", "enc"), ("servo", "servo")):
        text, style = _sensor(st, name_)
        t.append(f"  {short} ", "dim")
        t.append(text, style)
    return t


def _gcs_links(t: Text, st: CockpitState) -> None:
    """The ground stations: each link's last heartbeat age, signed or not, * for the one in command."""
    for k, link in enumerate(st.get("gcs") or []):
        t.append(f"  gcs{k}{'*' if link.get('in_command') else ''} ", "dim")
        age = link.get("heartbeat_age_s")
        if link.get("error"):
            t.append("DOWN", f"bold {VERMILLION}")
        elif age is None:
            t.append("--")
        else:
            late = age > 3.0
            t.append(fmt_age(age, late), f"bold {VERMILLION}" if late else "")
        t.append(" sig" if link.get("signed") else " unsig", "dim")


_FIX = {0: "NOFIX", 1: "GPS", 2: "DGPS", 4: "RTK", 5: "FLOAT", 6: "DR"}


def numbers_text(st: CockpitState) -> Text:
    age = st.snapshot_age()
    ests = st.get("estimates") or {}
    e: dict[str, Any] = ests.get("smo") or next(iter(ests.values()), {}) or {}
    g = st.get("guidance") or {}
    deg = 57.29577951308232

    def d(v: Any) -> float | None:
        return None if v is None else v * deg

    known = st.get("heading_known") is True  # before, the estimate's heading has no reference
    rows = [
        ("psi", fmt_value(d(e.get("psi")), "7.1f", age) if known else "--", "psi_d", fmt_value(d(g.get("psi_d")), "7.1f", age), "deg"),
        ("u", fmt_value(g.get("speed"), "7.2f", age), "u_d", fmt_value(g.get("speed_d"), "7.2f", age), "m/s"),
        ("r", fmt_value(d(e.get("r")), "7.1f", age), "xte", fmt_value(g.get("cross_track_m"), "7.1f", age), "deg/s m"),
    ]
    t = Text(no_wrap=True, overflow="crop")
    t.append("Tracking", "bold")
    if st.get("heading_known") is False:
        t.append("  heading not known yet", f"{ORANGE}")
    for a, va, b, vb, unit in rows:
        t.append(f"\n{a:>4} ", "dim")
        t.append(f"{va:>10}")
        t.append(f" {b:>5} ", "dim")
        t.append(f"{vb:>10}")
        t.append(f" {unit}", "dim")
    refused = st.get("refused") or []
    if refused:
        t.append("\nrefused: " + ", ".join(refused), f"bold {VERMILLION}")
    return t


def actuators_text(st: CockpitState, width: int) -> Text:
    age = st.snapshot_age()
    stale = f"STALE {age:.1f}s" if age is not None and age > LINK_STALE_S else None
    env = st.get("envelope") or {}
    cmd = st.get("command") or {}
    bar_w = max(8, width - 20)
    t = Text("Actuators", "bold", no_wrap=True, overflow="crop")
    for label, key, lo_k, hi_k, sp_key in (("thr", "throttle_deg", "throttle_min_deg", "throttle_max_deg",
                                            "throttle_setpoint_deg"),
                                           ("whl", "steering_deg", "steering_min_deg", "steering_max_deg",
                                            "steering_setpoint_deg")):
        v = st.get(key)
        lo, hi = env.get(lo_k), env.get(hi_k)
        t.append(f"\n{label} ", "dim")
        t.append(f"{fmt_value(v, '6.1f', age):>10} ")
        if lo is not None and hi is not None:
            margin = (hi - lo) * 0.25
            t.append_text(gauge(v, lo - margin, hi + margin, bar_w, env=(lo, hi), setpoint=st.get(sp_key), stale=stale))
        else:
            t.append("--")
    for label, key in (("thr V", "throttle_volts"), ("whl V", "steering_volts")):
        v = cmd.get(key)
        t.append(f"\n{label} ", "dim")
        t.append(f"{fmt_value(v, '+5.2f', age):>8} ")
        t.append_text(gauge(v, -10.0, 10.0, bar_w, stale=stale))
    return t


def screen_text(app: App[Any]) -> str:
    """The screen as plain text, one line per row (snapshot tests, the tmux-free checks)."""
    strips = app.screen._compositor.render_strips()
    return "\n".join("".join(seg.text for seg in strip).rstrip() for strip in strips)
