"""Snapshot tests of the cockpit's screens with fixed data, as plain text against committed files.

Regenerate after a deliberate change of the layout with
``UPDATE_UI_SNAPSHOTS=1 .venv/bin/python -m pytest tests/test_ui_snapshot.py`` and review the diff."""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import pytest

from hil.ui.app import CockpitApp, screen_text
from hil.ui.testing import FixedSource, fixed_cockpit_state

DATA = Path(__file__).parent / "data"


def _fixed() -> FixedSource:
    st = fixed_cockpit_state()
    st.ingest({"type": "transition", "data": {"t": 1.0, "from": "Idle", "to": "Armed", "cause": "operator arm"}})
    st.ingest({"type": "failsafe", "data": {"t": 29.0, "condition": "gps_stale", "action": "hold"}})
    return FixedSource(st)


async def _render(size: tuple[int, int], tab: str) -> str:
    app = CockpitApp(_fixed(), timers=False)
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
