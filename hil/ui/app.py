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
offered (footer, palette) only when the core says the current state allows it (``available``)
and the link to it is up; the command palette and the mode prompt close on a chart state change.

The live source attaches to one core: the one it started (its pid), or else the first that
answers; another core on the same socket later is not adopted (``LiveSource``).  An e-stop
pressed with the link down is queued for that same core for ``ESTOP_QUEUE_S`` and shown with its
age.  A standing alert line says what the operator must do when the cockpit cannot help: the
link down, a pending e-stop, a Recovery that cannot reach Safe (stale encoders, silent DAC): the engine kill
switch.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, Protocol

from rich.markup import escape
from rich.text import Text
from textual import on
from textual.app import App, ComposeResult
from textual.binding import Binding
from textual.command import CommandPalette, DiscoveryHit, Hit, Hits, Provider
from textual.containers import Grid, Horizontal, Vertical
from textual.screen import ModalScreen
from textual.widgets import Button, Footer, Input, Label, Static, TabbedContent, TabPane
from textual.widgets._footer import FooterKey

from hil.core.runtime import kill_switch_text, safe_unreachable as core_safe_unreachable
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
ESTOP_QUEUE_S = 5.0  # an e-stop pressed with the link down is sent on reconnect within this, else dropped
START_DETAIL = {
    "tracking": "The boat runs the initial-heading leg, then the mission.",
    "point_to_point": "The throttle arm and the wheel go to the mode's fixed angles (no heading leg, no mission).",
    "prescribed": "The throttle arm and the wheel follow the mode's profile (no heading leg, no mission).",
    "los_fixed_throttle": "The initial-heading leg, then LOS steering along the mission at the mode's throttle.",
    "speed_heading_hold": "The boat holds the mode's speed and heading (a heading leg first if it needs one).",
}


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

    def __init__(self, path: Path, core_pid: int | None = None) -> None:
        self.path = Path(path)
        self.state = CockpitState(source="live")
        self.link: LiveLink | None = None
        self.app: CockpitApp | None = None
        self._ids = 0
        self.core_pid = core_pid  # the core this UI started (None: the first core that answers)
        self._core: tuple[Any, Any] | None = None  # (pid, instance) of the core this UI is attached to
        self._verified = False  # this connection's hello named that core
        self._estop_pending: int | None = None  # pressed while the link was down: sent on reconnect
        self._estop_pending_at: float | None = None  # (monotonic s)

    @property
    def estop_pending_age(self) -> float | None:
        return None if self._estop_pending_at is None else time.monotonic() - self._estop_pending_at

    def start(self, app: CockpitApp) -> None:
        self.app = app
        self.link = LiveLink(self.path, self._on_message, self._on_status)
        self.link.start()

    async def stop(self) -> None:
        if self.link is not None:
            await self.link.stop()

    def tick(self) -> None:
        age = self.estop_pending_age
        if age is not None and age > ESTOP_QUEUE_S:
            self._estop_pending = self._estop_pending_at = None
            self.state.log(f"queued E-STOP dropped: not sent within {ESTOP_QUEUE_S:g} s")
        if self.link is not None and self.link.connected and self._verified:
            self.link.send("heartbeat")

    def _on_message(self, msg: dict[str, Any]) -> None:
        st = self.state
        if msg.get("type") == "hello":
            ident = (msg.get("pid"), msg.get("instance"))
            want = self._core or ((self.core_pid, None) if self.core_pid is not None else None)
            if want is not None and (ident[0] != want[0] or (want[1] is not None and ident[1] != want[1])):
                self._foreign(msg)
                return
            self._core, self._verified = ident, True
        elif not self._verified:
            return  # nothing from a core before its hello says it is ours
        st.ingest(msg)
        if msg.get("type") == "hello":
            self._send_queued_estop()
        if self.app is not None:
            self.app.on_core_message(msg)

    def _foreign(self, msg: dict[str, Any]) -> None:
        """Another core answers on the socket: this UI does not attach to it (its e-stop, its
        heartbeat, its operator are not this UI's); it stops reconnecting and says so."""
        st = self.state
        mine = self._core[0] if self._core else self.core_pid
        st.foreign_core = (f"ANOTHER CORE (pid {msg.get('pid')}) SERVES THE SOCKET: NOT ATTACHED (this UI's core, "
                           f"pid {mine}, is gone). Quit; 'hil ui' attaches to the new one")
        st.log(f"a different core (pid {msg.get('pid')}) answered on {self.path}: not attached, not reconnecting")
        if self._estop_pending is not None:
            st.log("queued E-STOP dropped: it was for the core that is gone")
            self._estop_pending = self._estop_pending_at = None
        self._verified = False
        st.connected = False
        st.version += 1
        if self.link is not None:
            self.link.abandon()

    def _send_queued_estop(self) -> None:
        if self._estop_pending is None or self.link is None:
            return
        pressed, age = self._estop_pending, self.estop_pending_age or 0.0
        self._estop_pending = self._estop_pending_at = None
        if self.link.send("event", name="estop", id="estop-retry", pressed_mono_ns=pressed, queued=True):
            self.state.log(f"E-STOP pressed {age:.1f}s ago while the link was down: sent now")

    def _on_status(self, ok: bool, why: str | None) -> None:
        st = self.state
        was = st.connected
        self._verified = False  # until this connection's hello
        st.connected = False  # connected once this connection's hello names the core
        st.link_error = why
        if not ok and was:
            st.log(f"LINK LOST: {st.bye or why}")
        st.version += 1

    def send_event(self, name: str, args: dict[str, Any] | None = None, **extra: Any) -> bool:
        if self.link is None or not self._verified:
            return False
        self._ids += 1
        fields: dict[str, Any] = {"name": name, "id": self._ids, **extra}
        if args is not None:
            fields["args"] = args
        return self.link.send("event", **fields)

    def estop(self, pressed_mono_ns: int) -> bool:
        ok = self.send_event("estop", pressed_mono_ns=pressed_mono_ns)
        if not ok and self.state.foreign_core is None:  # (for the core that is gone: never sent)
            self._estop_pending = pressed_mono_ns
            self._estop_pending_at = time.monotonic()
        return ok

    def load_mission(self, path: str) -> bool:
        if self.link is None or not self._verified:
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
                yield Button(escape(f"Confirm [{CONFIRM_KEY}]"), id="confirm", variant="warning")

    def on_mount(self) -> None:
        self.query_one("#cancel", Button).focus()
        self.set_interval(0.05, self._watch_state)

    def _watch_state(self) -> None:
        st = self.app.state  # type: ignore[attr-defined]
        if st.source == "live" and not st.connected:
            self.app.notify(f"{self.event} cancelled: the link to the core is down", severity="warning")
            self.dismiss(False)
        elif st.state_name != self.opened_state or self.event not in st.available:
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

    def __init__(self, title: str, help_text: str, value: str = "", placeholder: str = "",
                 purpose: str = "") -> None:
        super().__init__()
        self.title_text, self.help_text, self.value, self.placeholder = title, help_text, value, placeholder
        self.purpose = purpose  # "mode", "mission": closed when the chart state changes (CockpitApp)
        self.opened_state: str | None = None  # the chart state it was opened in (set by the app)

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
                parsed = app.check_mode(*parsed) or parsed
            if isinstance(parsed, tuple):
                yield Hit(1.0, f"Set mode {spec}", partial(app.send_mode, *parsed), help="send this mode to the core")
            else:
                text = parsed if parsed.startswith("mode ") else f"mode {spec}: {parsed}"  # (no prefix twice)
                yield Hit(0.5, text, lambda: None, help="not a valid mode spec (not sent)")


# ------------------------------------------------------------------ the footer
NARROW_COLS = 40  # at this width and less the footer keeps the e-stop whole and drops what does not fit


class CockpitFooter(Footer):
    """Textual's footer, except on a narrow terminal (``NARROW_COLS`` and less): there the e-stop
    comes first as ``F9 E-STOP``, whole, and the other keys follow only as far as they fit whole
    (the palette's key is left out); every key still works."""

    def __init__(self) -> None:
        super().__init__()
        self._narrow: bool | None = None

    def on_resize(self) -> None:
        narrow = self.app.size.width <= NARROW_COLS
        if narrow != self._narrow:
            self._narrow = narrow
            self.refresh(recompose=True)

    def compose(self) -> ComposeResult:
        items = list(super().compose())
        if self.app.size.width > NARROW_COLS:
            yield from items
            return
        keys = [w for w in items if isinstance(w, FooterKey) and w.action != "command_palette"]
        keys.sort(key=lambda k: k.action != "estop")  # (stable: the rest keep their order)
        room = self.app.size.width
        for k in keys:
            cells = len(k.key_display) + len(k.description) + 3  # " key desc " and a space between
            if k.action != "estop" and cells > room:
                break
            room -= cells
            yield k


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
        self._available: tuple[Any, ...] = ()
        self._panels: dict[str, TextView] = {}
        self._events_key: tuple[int, int, int] | None = None

    # ---------------------------------------------------------- layout
    def compose(self) -> ComposeResult:
        yield TextView(id="status")
        yield TextView(id="alert")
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
                        yield LinePlot(title, series, unit=unit, scale=scale, wrap_deg=wrap,
                                       offset=key if key in ("x", "y") else None, id=f"o-{key}")
        if self.source.replay:
            yield TextView(id="replaybar")
        yield CockpitFooter()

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
    def get_key_display(self, binding: Binding) -> str:
        if binding.action == "estop" and self.size.width <= NARROW_COLS:
            return "F9"  # (Ctrl+E still works) the label stays whole on a narrow terminal
        return super().get_key_display(binding)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        if action in self.REPLAY_ONLY:
            return self.source.replay
        if action in self.LIVE_ONLY:  # offered only when the core says the state allows it
            if self.source.replay:
                return False
            if not self.live_ok():
                return False  # nothing can reach the core: the keys are withdrawn
            if action == "load_mission":
                return "mission" in self.state.available  # the chart's MISSION_LOAD_STATES (Idle, Safe)
            return action in self.state.available
        return True

    def live_ok(self) -> bool:
        """The core can hear this UI and what it offers is current: connected, snapshot fresh."""
        st = self.state
        age = st.snapshot_age()
        return st.connected and age is not None and age <= LINK_STALE_S

    def available_commands(self) -> list[tuple[str, Callable[[], Any], str]]:
        av = self.state.available if self.live_ok() else []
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
        if not self.source.replay and "mission" in av:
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

    def check_mode(self, name: str, args: dict[str, Any]) -> str | None:
        """What the core would refuse in this mode request against the envelope the core sent
        (``supervisor.modes.mode_request``); None if it passes.  The core's answer is the truth."""
        env = self.state.get("envelope") or {}
        try:
            from supervisor.failsafe import EnvelopeParams
            from supervisor.modes import ModeError, mode_request
        except ImportError:
            return None
        try:
            envelope = EnvelopeParams(**{k: float(v) for k, v in env.items()}) if env else None
        except (TypeError, ValueError):
            envelope = None
        try:
            mode_request({"mode": name, **args}, envelope)
        except ModeError as exc:
            return str(exc)
        except Exception:  # noqa: BLE001 - the pre-check is a courtesy; the core checks anyway
            return None
        return None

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
        mode = str(self.state.get("mode") or "tracking")
        title = "START the mission?" if mode == "tracking" else f"START {mode}?"
        self._confirm("start", title, START_DETAIL.get(mode, f"The boat runs {mode}."))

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
            if isinstance(parsed, tuple):
                parsed = self.check_mode(*parsed) or parsed
            if isinstance(parsed, str):
                self.notify(f"mode not sent: {parsed}", severity="error")
                return
            self.send_mode(*parsed)

        self._prompt(TextPromptScreen("Mode  NAME[:key=value,...]", help_text, value=name, purpose="mode"), done)

    def send_mode(self, name: str, args: dict[str, Any]) -> None:
        text = mode_line(name, args)
        if self.source.send_event("mode", {"mode": name, **args}):
            msg_id = getattr(self.source, "_ids", None)
            if msg_id is not None:
                self.state.sent[msg_id] = text
            self.state.log(f"{text} sent")
        else:
            self.notify("mode NOT sent: no link to the core", severity="error")

    def _prompt(self, screen: TextPromptScreen, done: Callable[[str | None], None]) -> None:
        screen.opened_state = self.state.state_name
        self.push_screen(screen, done)

    def action_load_mission(self) -> None:
        def done(path: str | None) -> None:
            if path and not self.source.load_mission(path):
                self.notify("mission NOT sent: no link to the core", severity="error")

        self._prompt(TextPromptScreen("Load mission (.plan)",
                                      "a QGroundControl .plan the core can read (relative: to the core's directory)",
                                      placeholder="configs/missions/default.plan", purpose="mission"), done)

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
            what = "failed checks: " if msg.get("event") == "arm" else ""
            self.notify(f"{str(msg.get('event')).upper()} REFUSED: {what}{', '.join(msg['refused'])}",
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
        av = (tuple(st.available), self.live_ok())
        if av != self._available and self.screen_stack:  # (an app being torn down has no screen left)
            self._available = av
            self.refresh_bindings()
        self._close_stale_prompts()
        try:
            self._show("#status", status_text(st))
            alert = alert_text(st, self.source)
            bar = self.query_one("#alert", TextView)
            rows = len(alert.plain.splitlines())
            bar.display = rows > 0
            if rows and bar.styles.height != rows:
                bar.styles.height = rows
            self._show("#alert", alert)
            if every_tab or self._active_tab() == "overview":  # hidden, they are drawn when shown
                self._show("#numbers", numbers_text(st))
                self._show("#actuators", actuators_text(st, self.query_one("#actuators").size.width))
                ev = self.query_one("#events", TextView)
                key = (st.events_logged, ev.size.width, ev.size.height)
                if key != self._events_key:  # (wrapping the lines again only when they changed)
                    self._events_key = key
                    self._show("#events", events_text(st, ev.size.width, ev.size.height))
            if self.source.replay:
                self._show("#replaybar", self.source.bar_text())  # type: ignore[attr-defined]
        except Exception:  # not mounted yet / being torn down
            pass

    def _close_stale_prompts(self) -> None:
        """The command palette and the mode / mission prompt offer what the state they were opened
        in allowed: a chart state change closes them (as ``ConfirmScreen`` cancels itself)."""
        name = self.state.state_name
        if not self.screen_stack:
            return
        screen = self.screen
        if not (isinstance(screen, CommandPalette) or (isinstance(screen, TextPromptScreen) and screen.purpose)):
            return
        if not hasattr(screen, "opened_state"):
            setattr(screen, "opened_state", name)  # (the palette: first seen now)
        if name != getattr(screen, "opened_state") and screen.is_mounted:  # (one being mounted: at the next refresh)
            what = "command palette" if isinstance(screen, CommandPalette) else f"{screen.purpose} prompt"
            self.notify(f"{what} closed: the state changed to {str(name).upper()}", severity="warning")
            screen.dismiss(None)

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
def mode_line(name: str, args: dict[str, Any]) -> str:
    """A mode request as the event log says it: ``mode NAME key=value ...`` (a profile as its
    number of points and its span, not the points)."""
    parts = [f"mode {name}"]
    for k, v in args.items():
        if k == "profile" and isinstance(v, (list, tuple)):
            times = [p[0] for p in v if isinstance(p, (list, tuple)) and p and isinstance(p[0], (int, float))]
            span = f", {times[0]:g}-{times[-1]:g} s" if times else ""
            parts.append(f"profile=({len(v)} points{span})")
        elif isinstance(v, float):
            parts.append(f"{k}={v:g}")
        else:
            parts.append(f"{k}={v}")
    return " ".join(parts)


def _sensor(st: CockpitState, name: str) -> tuple[str, str]:
    h = (st.get("health") or {}).get(name) or {}
    if h.get("error"):
        return f"ERROR {h['error']}"[:24], f"bold {VERMILLION}"
    age, stale = st.sensor_age(name)  # (grows with the snapshot's age: never frozen at a fresh value)
    return fmt_age(age, stale), (f"bold {VERMILLION}" if stale else "")


def safe_unreachable(st: CockpitState) -> tuple[str, ...]:
    """Why Recovery cannot reach Safe, from the snapshot (``hil.core.runtime.safe_unreachable``, the
    core's own definition): () when it can."""
    return core_safe_unreachable(st.state_name, st.get("health") or {}, st.get("failsafes") or {})


def alert_text(st: CockpitState, source: Any) -> Text:
    """The standing alert line (empty when all is well): what the operator must do when the cockpit
    cannot help (the engine kill switch, in capitals, is the answer to each), and a field log that
    has stopped recording (a full disk: what is run from then on is not in it)."""
    t = Text(no_wrap=True, overflow="ellipsis")
    if st.source != "live":
        return t
    parts: list[str] = []
    pending = getattr(source, "estop_pending_age", None)
    if st.foreign_core:
        parts.append(st.foreign_core)
    if isinstance(pending, (int, float)):
        parts.append(f"E-STOP PENDING {pending:.1f}s: NOT SENT (no link; dropped after {ESTOP_QUEUE_S:g}s). "
                     "USE THE ENGINE KILL SWITCH")
    if st.snapshot is not None and not st.connected and not st.foreign_core:
        why = f" ({st.bye})" if st.bye else ""
        parts.append(f"LINK DOWN: USE THE ENGINE KILL SWITCH{why}")
    elif st.snapshot is not None and st.connected and (st.snapshot_age() or 0.0) > LINK_STALE_S:
        parts.append(f"NO DATA FROM THE CORE FOR {st.snapshot_age():.1f}s: USE THE ENGINE KILL SWITCH")
    elif reasons := safe_unreachable(st):
        thr = st.get("throttle_deg")
        parts.append(kill_switch_text(reasons, float(thr) if isinstance(thr, (int, float)) else None))
    if st.snapshot is not None and (log_error := st.get("log_error")):
        parts.append(f"FIELD LOG FAILED: NOT RECORDING ({log_error})")
    for k, part in enumerate(parts):  # one line each (the bar is as tall as it needs)
        t.append(("\n" if k else "") + f" {part} ", f"bold reverse {VERMILLION}")
    return t


def _armed_field(st: CockpitState, t: Text) -> None:
    """Whether the servos are driven, said truthfully: Recovery is not "disarmed"; in ARMED the
    state already says it."""
    name, armed = st.state_name, st.get("armed")
    if name == "Recovery":
        reasons = safe_unreachable(st)
        if reasons:
            t.append(f"  THROTTLE ARM NOT AT NEUTRAL? ({reasons[0]})", f"bold {VERMILLION}")
        else:
            t.append("  throttle arm to neutral", f"bold {ORANGE}")
        return
    if name == "Armed" and armed:
        return
    t.append("  ")
    t.append("--" if armed is None else ("ARMED" if armed else "disarmed"), f"bold {YELLOW}" if armed else "")


def _failsafe_field(st: CockpitState) -> str:
    """The active failsafe rules; in Recovery / Safe also what sent the chart there (the e-stop's
    latch stays active, a gps_lost rule clears: both are shown until the reset or the next arm)."""
    fs: dict[str, str] = dict(st.get("failsafes") or {})
    for cause in st.recovery_causes():
        fs.setdefault(cause, "recovery")
    return ",".join(f"{k}:{v}" for k, v in fs.items())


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
    _armed_field(st, t)
    fs = _failsafe_field(st)
    if fs:
        t.append("  FAILSAFE " + fs, f"bold {VERMILLION}")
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
    gps_age, gps_stale = st.sensor_age("gps")
    status = st.get("gps_status")  # the receiver's latest word ("no_fix", "low_quality"); gps is the last accepted fix
    if status == "no_fix":
        t.append("NOFIX", f"bold {VERMILLION}")
    elif status == "low_quality":
        t.append("LOWQ", f"bold {VERMILLION}")
    elif gps and gps_stale:
        t.append(fmt_age(gps_age, True), f"bold {VERMILLION}")
    if not gps:
        if status not in ("no_fix", "low_quality"):
            t.append("--")
    else:
        q = gps.get("fix_quality")
        sats = gps.get("satellites")
        hdop = gps.get("hdop")
        text = (_FIX.get(q, f"q{q}") if q is not None else "--") + (
            f" {sats if sats is not None else '--'} sat HDOP {hdop:.1f}" if hdop is not None
            else f" {sats if sats is not None else '--'} sat HDOP --")
        if status in ("no_fix", "low_quality") or gps_stale:
            t.append(f" (last {text})", "dim")  # the last accepted fix, not the receiver's state now
        else:
            t.append(text)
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


def _numbers_title(st: CockpitState, t: Text) -> None:
    """The numbers panel's title: the chart state it shows and the selected mode (once when the
    state is the mode's own, as TRACKING or POINTTOPOINT)."""
    name, mode = st.state_name, st.get("mode")
    t.append("--" if name is None else str(name).upper(), "bold")
    if mode is not None and str(mode).replace("_", "").lower() != str(name).lower():
        t.append("  mode ", "dim")
        t.append(str(mode), "bold")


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
    _numbers_title(st, t)
    if st.get("heading_known") is False:
        t.append("  heading not known yet", f"{ORANGE}")
    for a, va, b, vb, unit in rows:
        t.append(f"\n{a:>4} ", "dim")
        t.append(f"{va:>10}")
        t.append(f" {b:>5} ", "dim")
        t.append(f"{vb:>10}")
        t.append(f" {unit}", "dim")
    refused = st.last_refused  # this UI's last refused event, until accepted or the state changes
    if refused:
        t.append("\nrefused: " + ", ".join(refused), f"bold {VERMILLION}")
    return t


def events_text(st: CockpitState, width: int, height: int) -> Text:
    """The event panel: a title, then the newest events that fit, each wrapped whole to ``width``
    (continuation lines indented), so a long one (a mission file's refusal and its reasons) stays
    readable after its toast is gone.  When the newest alone is taller than the panel its start
    is what is cut."""
    import textwrap

    width = max(10, width)
    rows: list[str] = []
    room = max(1, height - 1)
    for line in reversed(st.events):
        wrapped = textwrap.wrap(line, width, subsequent_indent="  ", break_long_words=True,
                                break_on_hyphens=False) or [""]
        rows[:0] = wrapped
        if len(rows) >= room:
            rows = rows[-room:]
            break
    t = Text("Events", "bold", no_wrap=True, overflow="crop")
    if rows:
        t.append("\n" + "\n".join(rows), "")
    return t


def actuators_text(st: CockpitState, width: int) -> Text:
    age = st.snapshot_age()
    stale = f"STALE {age:.1f}s" if age is not None and age > LINK_STALE_S else None
    env = st.get("envelope") or {}
    cmd = st.get("command") or {}
    bar_w = max(8, width - 20)
    t = Text("Actuators", "bold", no_wrap=True, overflow="crop")
    enc_age, enc_stale = st.sensor_age("encoders")
    # The angles are the encoders' readings: as old as the encoders' last good sample.
    ang_age = enc_age if enc_stale and enc_age is not None else age
    ang_stale = f"STALE {ang_age:.1f}s" if enc_stale and ang_age is not None else stale
    for label, key, lo_k, hi_k, sp_key in (("thr", "throttle_deg", "throttle_min_deg", "throttle_max_deg",
                                            "throttle_setpoint_deg"),
                                           ("whl", "steering_deg", "steering_min_deg", "steering_max_deg",
                                            "steering_setpoint_deg")):
        v = st.get(key)
        lo, hi = env.get(lo_k), env.get(hi_k)
        t.append(f"\n{label} ", "dim")
        shown = ang_stale if (ang_stale and v is not None) else fmt_value(v, '6.1f', age)
        t.append(f"{shown:>10} ", f"bold {VERMILLION}" if ang_stale and v is not None else "")
        if lo is not None and hi is not None:
            margin = (hi - lo) * 0.25
            t.append_text(gauge(v, lo - margin, hi + margin, bar_w, env=(lo, hi), setpoint=st.get(sp_key),
                                stale=ang_stale))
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
