"""Snapshot tests of the cockpit's screens with fixed data, as plain text against committed files.

Regenerate after a deliberate change of the layout with
``UPDATE_UI_SNAPSHOTS=1 .venv/bin/python -m pytest tests/test_ui_snapshot.py`` and review the diff."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import pytest

from hil.ui.app import CockpitApp, screen_text
from hil.ui.state import CockpitState
from hil.ui.testing import FakeCore, fixed_snapshot

DATA = Path(__file__).parent / "data"


class _Fixed:
    replay = False

    def __init__(self) -> None:
        self.state = CockpitState(source="live", clock=lambda: 100.0)
        st = self.state
        st.ingest({"type": "hello", "core": "sim", "pid": 1, "mission": FakeCore().mission_snapshot()}, now=100.0)
        for k in range(300):
            st.ingest({"type": "snapshot", "data": fixed_snapshot(0.1 * k)}, now=100.0)
        st.ingest({"type": "transition", "data": {"t": 1.0, "from": "Idle", "to": "Armed", "cause": "operator arm"}})
        st.ingest({"type": "failsafe", "data": {"t": 29.0, "condition": "gps_stale", "action": "hold"}})

    def start(self, app) -> None:
        pass

    async def stop(self) -> None:
        pass

    def tick(self) -> None:
        pass

    def send_event(self, *a, **k) -> bool:
        return False

    def estop(self, pressed: int) -> bool:
        return False

    def load_mission(self, path: str) -> bool:
        return False


async def _render(size: tuple[int, int], tab: str) -> str:
    app = CockpitApp(_Fixed(), timers=False)
    async with app.run_test(size=size) as pilot:
        await pilot.press(tab)
        app.redraw_all()
        await pilot.pause()
        return screen_text(app) + "\n"


@pytest.mark.parametrize("size, tab, name", [
    ((80, 24), "1", "ui_snapshot_overview_80x24.txt"),
    ((120, 40), "1", "ui_snapshot_overview_120x40.txt"),
    ((80, 24), "2", "ui_snapshot_plots_80x24.txt"),
    ((120, 40), "3", "ui_snapshot_observers_120x40.txt"),
])
def test_main_screen_snapshot(size, tab, name):
    text = asyncio.run(_render(size, tab))
    path = DATA / name
    if os.environ.get("UPDATE_UI_SNAPSHOTS") or not path.exists():
        path.write_text(text, encoding="utf-8")
        if not os.environ.get("UPDATE_UI_SNAPSHOTS"):
            pytest.skip(f"{name} written (first run); commit it")
    assert text == path.read_text(encoding="utf-8"), f"the screen differs from {path} (UPDATE_UI_SNAPSHOTS=1 to regenerate)"
