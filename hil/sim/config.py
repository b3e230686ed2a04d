"""The simulator's part of the config file: ``[sim]``, ``[disturbances]`` and ``[scenario]``.

``SimConfig`` is the core's ``Config`` (``hil.core.config``) with the sections that describe
only the simulated world: the hull, the servo axes, the outboard and how the simulated devices
misbehave (``[sim]``), the sea states (``[disturbances]``) and the headless operator's script
(``[scenario]``).  Every section has defaults, so a boat's config without them loads too; the
core never reads them.  A config file is read with ``load_config`` below, which validates every
section of it, the simulator's included, for every command (``hil run`` ignores the
simulator's sections but still reports a mistake in them).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from hil.core.config import Config
from hil.core.config import load_config as load_into
from hil.sim.disturbances import SeaStateParams
from hil.sim.world import SimParams


@dataclass(frozen=True, slots=True)
class SeaStates:
    sea_state_0: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_1: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_2: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_3: SeaStateParams = field(default_factory=SeaStateParams)
    sea_state_4: SeaStateParams = field(default_factory=SeaStateParams)

    def get(self, n: int) -> SeaStateParams:
        return (self.sea_state_0, self.sea_state_1, self.sea_state_2, self.sea_state_3, self.sea_state_4)[n]


SEED_RANGE = (0, 2**63 - 1)  # what the simulation's PCG64 takes (hil.sim.randomness), as a config can state it


@dataclass(frozen=True, slots=True)
class ScenarioConfig:
    """The headless run's operator script and defaults."""

    # the [disturbances] sea state simulated (hil sim --sea-state overrides it)
    sea_state: int = field(default=2, metadata={"range": (0, 4)})
    # the simulation's random seed (hil sim --seed)
    seed: int = field(default=1, metadata={"range": SEED_RANGE})
    # the headless operator arms at this sim time
    arm_at_s: float = field(default=1.0, metadata={"range": (0.0, 3600.0)})
    start_after_armed_s: float = field(default=6.0, metadata={"range": (0.0, 3600.0)})
    # None: until the mission ends (Done, Safe), under the route's ceiling (hil.sim.headless.duration_ceiling_s)
    duration_s: float | None = field(default=None, metadata={"range": (1.0, 86400.0)})
    # the run ends this long after the chart reaches Done or Safe
    stop_after_done_s: float = field(default=10.0, metadata={"range": (0.0, 3600.0)})


@dataclass(frozen=True, slots=True)
class SimConfig(Config):
    sim: SimParams = field(default_factory=SimParams)
    disturbances: SeaStates = field(default_factory=SeaStates)
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)


def load_config(path: Path | str | None = None) -> SimConfig:
    """A config file, every section validated (one-line ``ConfigError`` naming the file and key)."""
    return load_into(path, SimConfig)
