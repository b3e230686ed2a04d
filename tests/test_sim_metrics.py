"""hil.sim.metrics: what the run's summary counts."""

from __future__ import annotations

from types import SimpleNamespace

from hil.sim.metrics import RunMetrics
from hil.sim.world import Truth


def _core(reached: int | None) -> SimpleNamespace:
    guidance = SimpleNamespace(waypoint_reached=reached, complete=False, segment=0)
    output = SimpleNamespace(state="Done", initial_psi_offset=None, guidance=guidance, psi_d=None)
    return SimpleNamespace(state=SimpleNamespace(output=output, estimates={}), heading=SimpleNamespace(known=True))


def test_waypoints_reached_counts_by_index_when_several_are_reached_on_one_tick() -> None:
    m = RunMetrics()
    truth = Truth(*([0.0] * len(Truth._fields)))
    for reached in (None, 1, None, 1, 4, None, 3, 5):  # waypoints 0-1 at once, 2-4 at once, then 5
        m.update(_core(reached), truth)  # type: ignore[arg-type]
    assert m.waypoints_reached == 6
