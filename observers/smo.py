"""Sliding-mode observer (SMO) for N measured positions (Sec. 3.3 and Sec. 4.2).

For channel i = 1..N with measured position y_i, estimates xhat_i (position) and
xhat_{i+N} (rate).  Line by line:

* Eq. 4-22 / 3-18 (sliding surface):  s_i = xhat_i - y_i      (wrapped for psi)
* Eq. 4-21a / 3-24a:  xhat_i'     = xhat_{i+N} - K_i     sat(s_i / phi_i)
* Eq. 4-26 / 3-24b:   xhat_{i+N}' = fhat_{i+N} - K_{i+N} sat(s_i / phi_i)
  (sat for sgn, Sec. 4.2 last paragraph; fhat = 0 in Tables 4-2/4-3)
* Eq. 4-24 / 3-26:    K_i     = eta_i + |x~_{i+N}|_upper_bound
* Eq. 4-28 / 3-27:    K_{i+N} = F_{i+N} K_i / |x~_{i+N}|_desired_accuracy

Inside the boundary layer the observer is linear with gains K_i/phi_i and
K_{i+N}/phi_i (a second-order filter with w_n^2 = K_{i+N}/phi_i and
2 zeta w_n = K_i/phi_i); outside it the corrections saturate at K_i and
K_{i+N}, which is what bounds the effect of a GPS spike.

How a measurement slower than the step is used is ``measurement_policy`` (see
``observers.common``); ``substeps`` integrates the stiff Table 4-3 gains with a
smaller explicit-Euler step.  The channel step (Eq. 4-21a, the policies) is
``observers.sliding.step_channels``, shared with the STO; this module supplies the
rate law (Eq. 4-26: no learned term, switching -K_{i+N} sat(s_i/phi_i)).
Pure-Python floats: for N = 3 a numpy call costs more than the arithmetic
(``hil.bench.observers`` measures both).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Final

from common.records import Record
from observers.common import Measurement, MeasurementPolicy, ObserverEstimate
from observers.sliding import RateLaw, step_channels


@dataclass(frozen=True, slots=True)
class SmoChannelParams:
    """One channel's design values, named as in Table 4-3."""

    eta: float = field(default=0.01, metadata={"range": (0.0, 1e6)})  # eta_i of K_i (Eq. 4-24), rate units
    rate_error_upper_bound: float = field(default=0.1, metadata={"range": (0.0, 1e6)})  # |x~_{i+N}|_upper bound
    rate_error_desired: float = field(default=0.001, metadata={"range": (1e-9, 1e6)})  # |x~_{i+N}|_desired accuracy
    model_error_bound: float = field(default=0.3, metadata={"range": (0.0, 1e6)})  # F_{i+N}
    phi: float = field(default=0.001, metadata={"range": (1e-9, 1e6)})  # boundary-layer thickness phi_i
    f_hat: float = 0.0  # nominal fhat_{i+N}; 0 as in Table 4-3

    @property
    def k_position(self) -> float:
        """K_i of Eq. 4-24."""
        return self.eta + self.rate_error_upper_bound

    @property
    def k_rate(self) -> float:
        """K_{i+N} of Eq. 4-28."""
        return self.model_error_bound * self.k_position / self.rate_error_desired

    # The rate law of ``observers.sliding`` (``SmoRateLaw``).
    def learned(self, x: float, v: float, memory: None) -> float:
        return SmoRateLaw(self).learned(x, v, memory)

    def correct(self, sw: float, s: float, x: float, v: float, h: float, memory: None) -> tuple[float, None]:
        return SmoRateLaw(self).correct(sw, s, x, v, h, memory)


class SmoRateLaw(RateLaw):
    """The rate law of ``observers.sliding`` (Eq. 4-26 / 3-24b): no learned term, switching
    -K_{i+N} sat; the gains of ``SmoChannelParams`` computed once (``SmoParams.laws``)."""

    __slots__ = ("k_position", "k_rate", "phi")

    def __init__(self, ch: SmoChannelParams) -> None:
        self.k_position, self.k_rate, self.phi = ch.k_position, ch.k_rate, ch.phi

    def learned(self, x: float, v: float, memory: None) -> float:
        return 0.0

    def correct(self, sw: float, s: float, x: float, v: float, h: float, memory: None) -> tuple[float, None]:
        return -self.k_rate * sw, None


@dataclass(frozen=True, slots=True)
class SmoParams:
    channels: tuple[SmoChannelParams, ...]
    angle_channels: tuple[bool, ...]
    measurement_policy: MeasurementPolicy = "new"
    substeps: int = 1
    max_update_gap_s: float = 0.5
    # A nominal model fhat(positions, rates) -> accelerations, replacing the channels' constant
    # f_hat (Eq. 4-20's fhat_{o_j+3}); None keeps the constants (0 in Tables 4-2, 4-3).
    nominal_model: Callable[[Sequence[float], Sequence[float]], Sequence[float]] | None = None
    # Derived from the channels once (not parameters): their rate laws, constant fhat, and the
    # laws' (empty) memories.
    laws: tuple[SmoRateLaw, ...] = field(init=False, repr=False, compare=False)
    f_hats: tuple[float, ...] = field(init=False, repr=False, compare=False)
    memories: tuple[None, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "laws", tuple(SmoRateLaw(ch) for ch in self.channels))
        object.__setattr__(self, "f_hats", tuple(ch.f_hat for ch in self.channels))
        object.__setattr__(self, "memories", (None,) * len(self.channels))


class SmoState(Record):
    _fields = ("positions", "rates", "last_times", "anchors")
    positions: Final[tuple[float, ...]]
    rates: Final[tuple[float, ...]]
    last_times: Final[tuple[float, ...]]  # time of the last measurement used, per channel
    anchors: Final[tuple[float, ...]]  # the last measurement values (for hold/predict)

    def __init__(
        self, positions: tuple[float, ...], rates: tuple[float, ...], last_times: tuple[float, ...],
        anchors: tuple[float, ...],
    ) -> None:
        self.positions = positions
        self.rates = rates
        self.last_times = last_times
        self.anchors = anchors


def smo_init(n: int, positions: tuple[float, ...] | None = None) -> SmoState:
    """Zero initial rates; positions zero unless given (Sec. 4.4: 'converging from zero')."""
    pos = positions if positions is not None else (0.0,) * n
    return SmoState(pos, (0.0,) * n, (float("-inf"),) * n, pos)


def smo_step(state: SmoState, t: float, dt: float, meas: Measurement, params: SmoParams) -> tuple[SmoState, ObserverEstimate]:
    """One observer step of length dt ending at t (pure); the channel step is ``observers.sliding``'s."""
    x, v, last_times, anchors, surfaces, _ = step_channels(
        state.positions, state.rates, state.last_times, state.anchors, params.memories, t, dt, meas, params.laws,
        params.f_hats, params.angle_channels, params.nominal_model,
        params.measurement_policy, params.substeps, params.max_update_gap_s,
    )
    return SmoState(x, v, last_times, anchors), ObserverEstimate(t, x, v, surfaces)


class SlidingModeObserver:
    """Stateful wrapper around the pure ``smo_step``."""

    name = "smo"

    def __init__(self, params: SmoParams) -> None:
        self.params = params
        self.state = smo_init(len(params.channels))

    def reset(self, positions: tuple[float, ...] | None = None) -> None:
        self.state = smo_init(len(self.params.channels), positions)

    def shift_position(self, channel: int, delta: float) -> None:
        """Add ``delta`` to one channel's position estimate and anchor (a new constant of integration)."""
        st = self.state
        pos = list(st.positions)
        anchors = list(st.anchors)
        pos[channel] += delta
        anchors[channel] += delta
        self.state = SmoState(tuple(pos), st.rates, st.last_times, tuple(anchors))

    def step(self, t: float, dt: float, measurement: Measurement) -> ObserverEstimate:
        self.state, est = smo_step(self.state, t, dt, measurement, self.params)
        return est
