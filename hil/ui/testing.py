"""A stand-in core for the UI's tests (and a demo without the simulator): the operator-facing chart
(Idle -> Armed -> InitialHeading -> Tracking; e-stop or another failsafe (``trip``) -> Recovery ->
Safe -> reset -> Idle), arm checks that can be made to fail, mode changes checked as the supervisor
does (refused in Recovery and outside the envelope, in ``refusals``), encoders that can go stale
(Recovery then never reaches Safe), and ``Core.snapshot``'s keys with fixed, deterministic values.

``ThreadedLoop`` runs a ``CoreServer`` on it at a fixed rate in a thread, standing in for the loop
process (the real one is ``hil.ui.launch.run_core``).  ``fixed_cockpit_state`` and ``FixedSource``
feed the cockpit fixed data with no core at all (snapshot and drawing tests)."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from common.history import History
from hil.core.server import CoreServer
from hil.ui.state import CockpitState

EVENTS_BY_STATE = {
    "Idle": ["arm", "mode", "mission", "estop"], "Armed": ["disarm", "start", "mode", "estop"],
    "InitialHeading": ["stop", "estop"], "Tracking": ["stop", "mode", "estop"], "Done": ["disarm", "estop"],
    "Recovery": ["estop"], "Safe": ["reset", "mode", "mission", "estop"],
}


class FakeCore:
    """The parts of ``hil.core.runtime.Core`` the server and the UI use."""

    def __init__(self) -> None:
        self.supervisor = SimpleNamespace(chart=SimpleNamespace(active="Idle"), refused=(), mode_name="tracking",
                                          refusals=History())
        self.state = SimpleNamespace(t=0.0)
        self.transitions: list[dict[str, Any]] = []
        self.failsafe_events: list[dict[str, Any]] = []
        self.fail_arm: tuple[str, ...] = ()  # checks that fail when armed
        self.posted: list[tuple[str, dict[str, Any] | None]] = []
        self.heartbeats = 0
        self.gps_age = 0.05
        self.gps_status = "ok"  # the receiver's word on its fix ("no_fix": it has none)
        self.encoders_stale = False  # the encoders stop: a Recovery cannot reach Safe
        self.dac_silent = False  # the DAC node stops acknowledging: a Recovery cannot reach Safe either
        self.failsafes: dict[str, str] = {}  # the active failsafe rules (the snapshot's ``failsafes``)
        self._trips: list[str] = []
        self._pending: list[tuple[str, dict[str, Any] | None]] = []

    def post_event(self, name: str, args: dict[str, Any] | None = None) -> None:
        self._pending.append((name, args))
        self.posted.append((name, args))

    def trip(self, condition: str) -> None:
        """A failsafe asking for recovery fires at the next update (``gps_lost``, ``encoder_stale``)."""
        self._trips.append(condition)

    def _refuse(self, t: float, event: str, reasons: list[str]) -> None:
        sup = self.supervisor
        if event == "arm":
            sup.refused = tuple(reasons)  # as the supervisor: the last refused arm's, never cleared
        sup.refusals.append({"t": round(t, 6), "event": event, "reasons": list(reasons)})

    def operator_seen(self, t: float) -> None:
        self.heartbeats += 1

    def _go(self, t: float, target: str, cause: str) -> None:
        sup = self.supervisor
        self.transitions.append({"t": round(t, 6), "from": sup.chart.active, "to": target, "cause": cause})
        sup.chart.active = target

    def update(self, t: float) -> None:
        self.state.t = t
        sup = self.supervisor
        events = self._pending
        self._pending = []
        for cond in self._trips:
            self.failsafes[cond] = "recovery"
            self.failsafe_events.append({"t": round(t, 6), "condition": cond, "action": "recovery"})
            if sup.chart.active not in ("Recovery", "Safe"):
                self._go(t, "Recovery", "failsafe")
        self._trips = []
        for name, args in events:
            s = sup.chart.active
            if name == "estop" and s not in ("Recovery", "Safe"):
                self.failsafes["estop"] = "recovery"
                self.failsafe_events.append({"t": round(t, 6), "condition": "estop", "action": "recovery"})
                self._go(t, "Recovery", "failsafe")
            elif name == "arm" and s == "Idle":
                if self.fail_arm:
                    self._refuse(t, "arm", list(self.fail_arm))
                else:
                    self._go(t, "Armed", "operator arm")
            elif name == "arm":
                self._refuse(t, "arm", [f"not_in_{s}"])
            elif name == "disarm" and s in ("Armed", "Done"):
                self._go(t, "Idle", "operator disarm")
            elif name == "start" and s == "Armed":
                self._go(t, "InitialHeading", "operator start")
            elif name == "reset" and s == "Safe":
                self.failsafes.clear()
                self._go(t, "Idle", "operator reset")
            elif name == "mode" and args:
                thr = args.get("throttle_deg")
                if s == "Recovery":
                    self._refuse(t, "mode", ["in_recovery"])
                elif isinstance(thr, (int, float)) and not -5.0 <= thr <= 45.0:
                    self._refuse(t, "mode", [f"mode {args.get('mode')}: throttle angle {thr:g} deg is outside the "
                                             "envelope [-5, 45]"])
                else:
                    sup.mode_name = args.get("mode")
        if (sup.chart.active == "Recovery" and not self.encoders_stale and not self.dac_silent and self.transitions
                and t - self.transitions[-1]["t"] >= 0.05):
            self._go(t, "Safe", "throttle arm at neutral")
            self.failsafes = {k: v for k, v in self.failsafes.items() if k == "estop"}  # the e-stop latch stays

    def mission_snapshot(self) -> dict[str, Any]:
        return {"waypoints": [[0.0, 0.0, 6.0], [120.0, 0.0, 6.0], [120.0, 80.0, 6.0], [0.0, 80.0, 6.0]],
                "geofence": None}

    def snapshot(self, t: float) -> dict[str, Any]:
        snap = fixed_snapshot(t, self.supervisor.chart.active, mode=self.supervisor.mode_name,
                              refused=list(self.supervisor.refused), gps_age=self.gps_age)
        snap["failsafes"] = dict(self.failsafes)
        snap["gps_status"] = self.gps_status
        if self.encoders_stale:
            snap["health"]["encoders"] = {"state": "stale", "age_s": 14.8, "accepted": 1000, "rejected": {},
                                          "error": None}
            snap["throttle_deg"] = 27.0  # the last value the dead encoders gave
        if self.dac_silent:
            snap["health"]["servo"] = {"state": "stale", "age_s": 3.2, "accepted": 1000, "rejected": {},
                                       "error": None}
            snap["failsafes"]["dac_silent"] = "recovery"
        return snap


def fixed_snapshot(t: float, state: str = "Tracking", *, mode: str = "tracking", refused: list[str] | None = None,
                   gps_age: float | None = 0.05, gps_state: str = "ok") -> dict[str, Any]:
    """A snapshot with the keys of ``Core.snapshot`` and values that are a function of ``t`` only."""
    import math

    x, y, psi = 40.0 + 2.0 * t, 10.0 + 0.5 * t, 0.3 + 0.01 * math.sin(t)
    est = {"x": x, "y": y, "psi": psi, "vx": 2.0, "vy": 0.5, "r": 0.01 * math.cos(t)}
    armed = state not in ("Idle", "Safe", "Recovery")
    return {
        "t": t, "state": state, "mode": mode, "armed": armed, "available": list(EVENTS_BY_STATE.get(state, [])),
        "refused": refused or [], "failsafes": {},
        "command": {"throttle_volts": 2.5, "steering_volts": -1.25},
        "throttle_deg": 18.0, "steering_deg": -6.0, "throttle_setpoint_deg": 20.0, "steering_setpoint_deg": -5.0,
        "envelope": {"throttle_min_deg": -5.0, "throttle_max_deg": 45.0, "steering_min_deg": -30.0,
                     "steering_max_deg": 30.0},
        "gps": {"t": t, "x": x + 0.3, "y": y - 0.2, "lat": 42.43, "lon": -71.23, "fix_quality": 4, "satellites": 14,
                "hdop": 0.7},
        "measured": {"x": x + 0.3, "y": y - 0.2, "psi": psi + 0.002},
        "estimates": {"smo": est, "sto": {**est, "x": x - 0.1, "vx": 2.05}},
        "guidance": {"psi_d": 0.31, "speed": 2.06, "speed_d": 2.1, "cross_track_m": 0.42, "segment": 1},
        "heading_known": True,
        "health": {
            "gps": {"state": gps_state, "age_s": gps_age, "accepted": 100, "rejected": {}, "error": None},
            "gyro": {"state": "ok", "age_s": 0.01, "accepted": 1000, "rejected": {}, "error": None},
            "encoders": {"state": "ok", "age_s": 0.01, "accepted": 1000, "rejected": {}, "error": None},
            "servo": {"state": "ok", "age_s": 0.01, "accepted": 1000, "rejected": {}, "error": None},
        },
        "operator_age_s": 0.1, "transitions": 0, "failsafe_events": 0,
    }


class ThreadedLoop:
    """``FakeCore`` + ``CoreServer`` ticking at ``rate_hz`` in a thread (the server's own rules hold:
    only this thread touches the core)."""

    def __init__(self, path: Path, rate_hz: float = 100.0, core: FakeCore | None = None) -> None:
        self.core = core or FakeCore()
        self.server = CoreServer(self.core, path, kind="sim", rate_hz=rate_hz)
        self.period = 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.ticks = 0

    def __enter__(self) -> ThreadedLoop:
        self.server.start()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.server.close()

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            t = self.ticks * self.period
            self.server.poll(t)
            self.core.update(t)
            self.server.after_update(t)
            self.ticks += 1
            delay = t0 + self.ticks * self.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)


def fixed_cockpit_state(n: int = 300) -> CockpitState:
    """A cockpit state fed ``n`` fixed snapshots (10 Hz) of ``FakeCore``'s mission, its clock at 100 s."""
    st = CockpitState(source="live", clock=lambda: 100.0)
    st.ingest({"type": "hello", "core": "sim", "pid": 1, "mission": FakeCore().mission_snapshot()}, now=100.0)
    for k in range(n):
        st.ingest({"type": "snapshot", "data": fixed_snapshot(0.1 * k)}, now=100.0)
    return st


class FixedSource:
    """A cockpit source that only holds ``state``: no core, nothing sent."""

    replay = False

    def __init__(self, state: CockpitState) -> None:
        self.state = state

    def start(self, app: Any) -> None:
        pass

    async def stop(self) -> None:
        pass

    def tick(self) -> None:
        pass

    def send_event(self, *a: Any, **k: Any) -> bool:
        return False

    def estop(self, pressed: int) -> bool:
        return False

    def load_mission(self, path: str) -> bool:
        return False
