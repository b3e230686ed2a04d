"""One row of a sweep, run on a worker: exactly ``hil sim --headless`` with the row's arguments.

``run_row`` gets the row's resolved config (the overrides applied on the client, where they
were validated) as ``pickle`` bytes, with the code it was resolved by (``code_version`` and
whether the compiled modules ran): a worker that runs other code, or the other build (a compiled
record does not unpickle into its pure Python class, nor the reverse), answers the row with that
error instead of running it.  Bytes, not the object, because the engines' own serialisation of
the slotted config classes drops their fields.  It also gets the mission's text (so the run uses the content the row's key names, on any
machine), runs ``hil.sim.headless.run_headless`` as ``hil sim --headless --no-log`` does, and
returns the row's outcome: never raises.  A run past ``timeout_s`` of wall-clock time is stopped at
its next tick (the loop's ``stop``) and is a row with its error; a crash is a row with its error.
"""

from __future__ import annotations

import pickle
import time
import traceback
from typing import Any

from common.compiled import compiled
from hil.sim.config import SimConfig
from hil.sim.headless import run_headless
from supervisor.mission import parse_plan

EXIT_OK, EXIT_INCOMPLETE = 0, 1


def row_code() -> tuple[str, bool]:
    """The code this process runs: the sources' version and whether the compiled modules run."""
    from hil.sweep.grid import code_version
    return code_version(), compiled()


def run_row(config: bytes, code: tuple[str, bool], mission_text: str, mission_source: str, seed: int,
            sea_state: int, timeout_s: float | None) -> dict[str, Any]:
    """``{"exit_code", "status", "error", "run_wall_s", "summary"}``; status is ``ok``, ``incomplete``,
    ``timeout``, ``crashed`` or ``other_code`` (the worker runs other code than the client: ``code``)."""
    t0 = time.perf_counter()
    mine = row_code()
    if mine != tuple(code):
        def describe(c: tuple[str, bool] | list[Any]) -> str:
            return f"code {c[0]}, {'compiled' if c[1] else 'pure Python'}"
        return {"exit_code": EXIT_INCOMPLETE, "status": "other_code", "summary": None, "run_wall_s": 0.0,
                "error": f"this worker runs other code ({describe(mine)}) than the sweep ({describe(code)}): "
                         "start the workers from the same checkout, built the same way (make install, or "
                         "HIL_PURE_PYTHON=1 on both sides)"}
    cfg: SimConfig = pickle.loads(config)
    deadline = t0 + timeout_s if timeout_s else None
    timed_out = False

    def stop() -> bool:
        nonlocal timed_out
        timed_out = deadline is not None and time.perf_counter() > deadline
        return timed_out

    try:
        mission = parse_plan(mission_text, mission_source)
        summary = run_headless(cfg, mission, seed=seed, sea_state=sea_state, duration_s=cfg.scenario.duration_s,
                               command="hil sim --headless", injections=[],
                               stop=stop if deadline is not None else None)
    except Exception as exc:  # noqa: BLE001 - a crash is a row, never a lost sweep
        tb = traceback.format_exc(limit=-3).strip().splitlines()
        return {"exit_code": EXIT_INCOMPLETE, "status": "crashed", "summary": None,
                "error": f"{type(exc).__name__}: {exc} ({' | '.join(line.strip() for line in tb[-4:-1])})",
                "run_wall_s": round(time.perf_counter() - t0, 3)}
    wall = round(time.perf_counter() - t0, 3)
    if timed_out:
        return {"exit_code": EXIT_INCOMPLETE, "status": "timeout", "summary": summary, "run_wall_s": wall,
                "error": f"timeout: stopped after {timeout_s:g} s of wall-clock time at sim t={summary['sim_time_s']} s"}
    ok = bool(summary["mode_complete"])
    return {"exit_code": EXIT_OK if ok else EXIT_INCOMPLETE, "status": "ok" if ok else "incomplete",
            "summary": summary, "error": None, "run_wall_s": wall}
