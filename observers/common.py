"""What every observer shares: the state vector, the measurement policy, sat().

The observers estimate, for N measured positions y_i (N = 3 on the boat: X, Y
from GPS in UTM and psi from the integrated gyro, Eq. 4-20; N = 4 on the
flexible link of Chapter 3), the positions x_i and their rates x_{i+N}.

Measurements that arrive slower than the observer's step (GPS at 10 Hz in a
100 Hz loop) are handled by one of three policies (``measurement_policy``):

* ``hold``: the last measurement is held between fixes and the sliding surface
  s_i = xhat_i - y_i (Eq. 4-22) is evaluated every step against that staircase
  (the literal reading of a dSPACE model fed by a sample-and-hold);
* ``new``: between fixes the observer only predicts (xhat_i' = xhat_{i+N}); at a
  new fix the switching terms of Eqs. 4-21/4-26 are applied once, integrated over
  the time since the previous fix (capped at ``max_update_gap_s``), i.e. the
  continuous observer sampled at the measurement rate;
* ``predict``: the measurement is extrapolated between fixes with the current
  rate estimate, y_i(t) = y_i(t_k) + xhat_{i+N} (t - t_k), and the surface is
  evaluated every step against that.

``sat`` replaces ``sgn`` in every switching term (Sec. 4.2, last paragraph).
"""

from __future__ import annotations

import math
from typing import Final, Literal, Protocol

from common.numeric import ordered_sum
from common.records import Record
from common.signals import wrap_pi

MeasurementPolicy = Literal["hold", "new", "predict"]


def sat(x: float) -> float:
    """The saturation function sat(x) = x for |x| <= 1, sgn(x) otherwise."""
    return 1.0 if x > 1.0 else -1.0 if x < -1.0 else x


class ObserverEstimate(Record):
    """Estimated positions and rates; on the boat (X, Y, psi) and (X', Y', psi')."""

    _fields = ("t", "positions", "rates", "surfaces")
    t: Final[float]
    positions: Final[tuple[float, ...]]
    rates: Final[tuple[float, ...]]
    surfaces: Final[tuple[float, ...]]  # s_i = xhat_i - y_i at this step (Eq. 4-22), for diagnostics

    def __init__(
        self, t: float, positions: tuple[float, ...], rates: tuple[float, ...], surfaces: tuple[float, ...],
    ) -> None:
        self.t = t
        self.positions = positions
        self.rates = rates
        self.surfaces = surfaces


class Measurement(Record):
    """The latest measured positions, with the time each was taken (receive time)."""

    _fields = ("values", "times")
    values: Final[tuple[float, ...]]
    times: Final[tuple[float, ...]]

    def __init__(self, values: tuple[float, ...], times: tuple[float, ...]) -> None:
        self.values = values
        self.times = times


def surface(xhat: float, y: float, angle: bool) -> float:
    """s = xhat - y, wrapped to (-pi, pi] for an angle channel."""
    return wrap_pi(xhat - y) if angle else xhat - y


class Observer(Protocol):
    """The interface both observers (and the baselines) present to the loop."""

    name: str

    def reset(self, positions: tuple[float, ...] | None = None) -> None: ...

    def step(self, t: float, dt: float, measurement: Measurement) -> ObserverEstimate: ...


def rms(values: list[float]) -> float:
    return math.sqrt(ordered_sum(v * v for v in values) / len(values)) if values else math.nan
