"""Self-tuning fuzzy sliding-mode observer (STO) for N measured positions (Sec. 3.2 and Sec. 4.2).

Same interface as ``observers.smo`` (frozen params, ``reset``, ``step``, ``shift_position``,
the hold/new/predict policies of ``observers.common``, angle channels wrapped); the
position channel and the policies are ``observers.sliding``'s, shared with the SMO.

Equations, line by line (channel j, measured y_j, estimates xhat_j, xhat_{j+N})
------------------------------------------------------------------------------

* Eq. 4-22 / 3-18:  s_j = xhat_j - y_j                      (``observers.sliding``)
* Eq. 4-21a / 3-17a: xhat_j' = xhat_{j+N} - K_j sat(s_j/phi_j)   (``observers.sliding``)
* Eq. 4-24 / 3-21:  K_j = eta_j + |x~_{j+N}|_upper_bound          (``k_position``)
* Eq. 4-21b / 3-17b:
      xhat_{j+N}' = fhat_{j+N} + [ sum_k w_k r_k / sum_k w_k
                                   - gamma_j s_j^2 sum_k w_k^2 / (sum_k w_k)^2 sat(s_j/phi_j) ]
  first term: ``learned`` (the weighted-average output of the m rules), second term:
  ``correct`` (the switching term), sat for sgn (end of Sec. 3.2 / Sec. 4.2).
* the rule update, whose result the bracket is:
      r_k(t) = r_k(t - dt) - gamma s^2 sat(s/phi) w_k / sum(w)        (``correct``'s memory)

What the dissertation leaves open, and the choices made here
-------------------------------------------------------------

Rules and membership functions.  One input per channel, z_j = (input - rule_center) /
rule_span clipped to [-1, 1], where the input is the channel's rate estimate
xhat_{j+N} (``rule_input = "rate"``, the boat) or its position estimate xhat_j
(``"position"``, the flexible link, whose unknown acceleration -w^2(L) q is a function of
q).  m triangular membership functions with centres c_k = -1 + 2k/(m-1) form a Ruspini
partition (sum_k w_k = 1; the end ones are shoulders), so at most two adjacent rules
fire, with w and 1 - w, and xi^2 := sum w^2 / (sum w)^2 lies in [xi2_min, 1],
xi2_min = 1/2 (m >= 2) or 1 (m = 1).  The consequents start at 0 (no model: fhat = 0 and
nothing learned) and are kept in [-U, U], U = ``learned_bound`` (default F, since the
learned term stands for -(f - fhat) and |f - fhat| <= F by F's definition).

The literal structure has one gamma doing two jobs: the same gamma s^2 sat(s/phi) is the
switching term of the rate channel and the step of every consequent.  Inequality 4-25
asks the switching term to exceed F + the rules' output, i.e. an O(F) step of the
consequents at every update, whatever the update period dt: integrated, the learned
term then has an integral gain of order F / dt, unbounded as dt -> 0.  That is what
the quick checks in the issue saw (``reading`` keeps both literal readings for the
benchmark):

* ``"literal_4_25"``: gamma set each update from 4-25,
  gamma s^2 = (F + |sum w r / sum w| + eta) / xi^2.  Each update moves the output by
  -(F + |u| + eta) sat: with sat of one sign |u| doubles per update (geometric growth);
  nothing bounds V.
* ``"literal_constant"``: one constant gamma satisfying 4-25 over the operating range
  |s| >= phi, |u| <= U: gamma = (F + U + eta) / (phi^2 xi2_min), the update applied at
  every update step.  Inside the boundary layer both the switching term and the
  learning are cubic in s (no linear damping of the rate error), and the integral gain
  gamma s^2 / dt grows as the step shrinks: the linearised loop below violates its
  Routh condition and diverges at a 1 ms step.

``"derived"`` (the default) keeps the structure and separates the two jobs:

* switching term: gamma_j is set each step as 4-25 prescribes it, proportional to
  1/s_j^2, so that gamma_j s_j^2 = K_sw,j, a constant with
      K_sw = (F + U) / xi2_min + eta                              (``k_switch``)
  for which 4-25 holds at every step and every firing pattern:
  gamma s^2 xi^2 >= F + U + eta xi2_min > F + |sum w r / sum w|;
* rule update: dt is the rule-update period (the integration step for hold/predict,
  the time since the previous fix for ``new``: the same continuous law whatever the
  loop rate), with gamma_l s^2 = Gamma dt, i.e.
      r_k(t) = r_k(t - dt) - Gamma dt sat(s/phi) w_k / sum(w),    projected on [-U, U]
      Gamma = rho K_j K_sw / phi,  0 < rho < 1 (``learning_fraction``)   (``learning_rate``)

Lyapunov argument (derived reading).  Errors s = x~_j = xhat_j - x_j (noise-free y),
e = x~_{j+N} = xhat_{j+N} - x_{j+N}, df = fhat - f, |df| <= F, u = sum_k xi_k r_k:

    s' = e - K sat(s/phi)                                            (4-23a)
    e' = df + u - K_sw xi^2 sat(s/phi)                              (4-23b)

1. Sliding condition 3-20 outside the boundary layer (|s| >= phi, sat = sgn s):
   s s' = s e - K |s| <= -(K - |e|) |s| <= -eta |s| while |e| <= |x~|_upper_bound,
   because K = eta + |x~|_upper_bound (4-24).  s reaches the layer in finite time and
   stays in it.
2. V = e^2 / 2 (3-22) outside the layer: the bracket has the sign of -s and
   |bracket| >= K_sw xi2_min - U = F + eta xi2_min > |df|, so e' has the sign of -s and
   |e'| >= eta xi2_min: V decreases (at a rate >= eta xi2_min |e|) whenever e has the sign
   of s, which is inequality 4-25's purpose.  (When e and s differ in sign, 1. returns s
   into the layer at the rate >= eta.)
3. Inside the layer (the sliding regime, sat(s/phi) = e / K by the equivalent
   injection), with r* the consequents that best cancel df (residual eps, |eps| <= eps_max)
   and the composite V2 = e^2/2 + (K / (2 Gamma)) sum_k (r_k - r*_k)^2:
       V2' = e (df + u* + xi.(r - r*)) - (K_sw xi^2 / K) e^2 - xi.(r - r*) e
           = e eps - (K_sw xi^2 / K) e^2  <  0   for |e| > eps_max K / (K_sw xi2_min),
   the cross terms cancel (that is why the update carries sat(s/phi) w_k / sum w) and the
   projection on [-U, U] only lowers V2.  This is Eq. 3-27 / 4-28 with F replaced by what
   the rules have not learned, eps_max: the rate error's boundary layer shrinks as the
   rules learn, where the SMO's stays at F K / K_{j+N}.
4. The quasi-steady injection in 3. needs the s-loop faster than the learning.  Inside
   the layer, linearised, with a = K/phi, b = K_sw xi^2/phi, c = Gamma xi^2/phi (the common
   mode of the rules): s''' + a s'' + b s' + c s = 0, Hurwitz iff a b > c, i.e.
   Gamma phi / (K K_sw) = rho < 1 for every firing pattern (xi^2 cancels).  Choosing Gamma
   from rho makes the observer stable by construction.  The sampled implementation also
   needs a dt, b dt^2, c dt^3 small (explicit Euler, or one correction per fix with
   ``new``); ``hil.bench.observers`` reports the presets' values.

Pure-Python floats (N = 3: cheaper than numpy calls; ``hil.bench.observers`` measures both).  The
boat's configuration (the ``new`` policy, the derived reading) has its channel loop in ``sto_step``
with the rate law written out; every other one is ``observers.sliding.step_channels`` with the laws.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Final, Literal, NamedTuple

from common.records import Record
from common.signals import wrap_pi
from observers.common import Measurement, MeasurementPolicy, ObserverEstimate
from observers.nominal_models import NOMINAL_MODELS
from observers.sliding import NEG_INF, RateLaw, step_channels

StoReading = Literal["derived", "literal_4_25", "literal_constant"]
RuleInput = Literal["rate", "position"]
Consequents = tuple[float, ...]


@dataclass(frozen=True, slots=True)
class StoChannelParams:
    """One channel's design values; the defaults are Table 4-2 (m, the rules and rho are this module's)."""

    eta: float = field(default=1e-5, metadata={"range": (0.0, 1e6)})  # eta_j (sliding margin)
    rate_error_upper_bound: float = field(default=0.001, metadata={"range": (0.0, 1e6)})  # |x~_{j+N}|_upper bound
    model_error_bound: float = field(default=1e-4, metadata={"range": (0.0, 1e6)})  # F_{j+N}
    phi: float = field(default=1e-4, metadata={"range": (1e-9, 1e6)})  # boundary-layer thickness phi_j
    f_hat: float = 0.0  # nominal fhat_{j+N}; 0 as in Tables 3-2, 4-2
    rules: int = field(default=3, metadata={"range": (1, 15)})  # m
    rule_input: RuleInput = "rate"  # the rules' input: the rate estimate xhat_{j+N} or the position xhat_j
    rule_center: float = 0.0  # z_j = (input - rule_center) / rule_span, clipped to [-1, 1]
    rule_span: float = field(default=1.0, metadata={"range": (1e-9, 1e9)})
    learning_fraction: float = field(default=0.111, metadata={"range": (1e-6, 0.99)})  # rho < 1 (Routh)
    learned_bound: float | None = None  # U; None: F
    # how gamma of Eqs. 4-21b/4-25 is read: derived | literal_4_25 | literal_constant (module docstring)
    reading: StoReading = "derived"

    # ------------------------------------------------------------------ derived gains
    @property
    def k_position(self) -> float:
        """K_j of Eq. 4-24 / 3-21."""
        return self.eta + self.rate_error_upper_bound

    @property
    def xi2_min(self) -> float:
        """The smallest sum w^2 / (sum w)^2 of the partition: 1/2 for m >= 2, 1 for one rule."""
        return 1.0 if self.rules == 1 else 0.5

    @property
    def u_bound(self) -> float:
        """U: the consequents are kept in [-U, U]."""
        return self.model_error_bound if self.learned_bound is None else self.learned_bound

    @property
    def k_switch(self) -> float:
        """K_sw = gamma s^2 of the derived reading: 4-25 holds at every step (module docstring)."""
        return (self.model_error_bound + self.u_bound) / self.xi2_min + self.eta

    @property
    def learning_rate(self) -> float:
        """Gamma = rho K_j K_sw / phi_j: a b > c of the linearised loop by construction."""
        return self.learning_fraction * self.k_position * self.k_switch / self.phi

    @property
    def gamma_constant(self) -> float:
        """The literal constant gamma: 4-25 over |s| >= phi, |u| <= U (``reading = "literal_constant"``)."""
        return (self.model_error_bound + self.u_bound + self.eta) / (self.phi * self.phi * self.xi2_min)

    # ------------------------------------------- fuzzy rules and rate law (``StoRateLaw``)
    def firing(self, x: float, v: float) -> tuple[int, float]:
        """(i, f): rules i and i + 1 fire with w_i = 1 - f and w_{i+1} = f (sum w = 1)."""
        return StoRateLaw(self).firing(x, v)

    def learned(self, x: float, v: float, memory: Consequents) -> float:
        """sum_k w_k r_k(t - dt) / sum_k w_k: the first term of the bracket of Eq. 4-21b."""
        return StoRateLaw(self).learned(x, v, memory)

    def correct(self, sw: float, s: float, x: float, v: float, h: float, memory: Consequents) -> tuple[float, Consequents]:
        """The switching term of Eq. 4-21b, -gamma s^2 xi^2 sat(s/phi), and r_k(t) after the update over h."""
        return StoRateLaw(self).correct(sw, s, x, v, h, memory)


class StoRateLaw(RateLaw):
    """One channel's rate law for ``observers.sliding`` (its ``RateLaw``), with the derived gains of
    ``StoChannelParams`` computed once: ``StoParams`` holds one per channel (``laws``)."""

    __slots__ = (
        "eta", "gamma_constant", "k_position", "k_switch", "learning_rate", "model_error_bound", "phi", "reading",
        "derived", "last_pair", "rule_center", "rule_on_rate", "rule_span", "rules", "rules_less_1",
        "rules_less_2", "single", "u_bound",
    )

    def __init__(self, ch: StoChannelParams) -> None:
        self.k_position, self.phi, self.eta = ch.k_position, ch.phi, ch.eta
        self.model_error_bound, self.u_bound = ch.model_error_bound, ch.u_bound
        self.k_switch, self.learning_rate, self.gamma_constant = ch.k_switch, ch.learning_rate, ch.gamma_constant
        self.rules, self.reading = ch.rules, ch.reading
        self.derived = ch.reading == "derived"
        self.single = ch.rules == 1
        # m - 1 as a float (multiplying by it is multiplying by the int, without the mixed-type operation),
        # m - 2, the last rule a pair can start at, and m - 2 as a float (the same, for comparing and
        # subtracting).
        self.rules_less_1, self.rules_less_2 = float(ch.rules - 1), ch.rules - 2
        self.last_pair = float(ch.rules - 2)
        self.rule_on_rate = ch.rule_input == "rate"
        self.rule_center, self.rule_span = ch.rule_center, ch.rule_span

    # -------------------------------------------------------------- fuzzy rules
    def firing(self, x: float, v: float) -> tuple[int, float]:
        """(i, f): rules i and i + 1 fire with w_i = 1 - f and w_{i+1} = f (sum w = 1)."""
        if self.single:
            return 0, 0.0
        z = ((v if self.rule_on_rate else x) - self.rule_center) / self.rule_span  # clipped to [-1, 1]:
        if z >= 1.0:  # the last rule's shoulder: u = m - 1 below, i = m - 2, f = 1 exactly
            return self.rules_less_2, 1.0
        if not z > -1.0:  # the first rule's shoulder (NaN, a diverged estimate, too): u = 0, never raises
            return 0, 0.0
        u = (z + 1.0) * 0.5 * self.rules_less_1  # the input on the rules' axis, 0 .. m - 1
        # i = min(int(u), m - 2), f = u - i; the first and the last pair (every pair of m <= 3) without
        # the conversion to int, the costliest operation here.
        if u < 1.0:
            return 0, u
        if u >= self.last_pair:
            return self.rules_less_2, u - self.last_pair
        i = int(u)
        return i, u - i

    # ----------------------------------------------------- rate law (observers.sliding)
    def learned(self, x: float, v: float, memory: Consequents) -> float:
        """sum_k w_k r_k(t - dt) / sum_k w_k: the first term of the bracket of Eq. 4-21b."""
        if self.single:
            return memory[0]
        i, f = self.firing(x, v)
        return memory[i] * (1.0 - f) + memory[i + 1] * f

    def correct(self, sw: float, s: float, x: float, v: float, h: float, memory: Consequents) -> tuple[float, Consequents]:
        """The switching term of Eq. 4-21b, -gamma s^2 xi^2 sat(s/phi), and r_k(t) after the update over h."""
        if self.single:
            return self._correct_one_rule(sw, s, h, memory)
        i, f = self.firing(x, v)
        g = 1.0 - f  # w_i (w_{i+1} = f)
        xi2 = g * g + f * f
        r = list(memory)
        if self.derived:
            step = self.learning_rate * h * sw  # gamma_l s^2 sat = Gamma dt sat
            bound = self.u_bound  # projected on [-U, U]
            ri = memory[i] - step * g
            rj = memory[i + 1] - step * f
            r[i] = bound if ri > bound else -bound if ri < -bound else ri
            r[i + 1] = bound if rj > bound else -bound if rj < -bound else rj
            return -self.k_switch * xi2 * sw, tuple(r)  # gamma s^2 = K_sw (gamma ~ 1/s^2, as 4-25)
        if self.reading == "literal_4_25":
            gs2 = (self.model_error_bound + abs(memory[i] * g + memory[i + 1] * f) + self.eta) / xi2  # 4-25
        else:  # literal_constant
            gs2 = self.gamma_constant * s * s
        step = gs2 * sw
        r[i] = memory[i] - step * g
        r[i + 1] = memory[i + 1] - step * f
        return -gs2 * xi2 * sw, tuple(r)

    def _correct_one_rule(self, sw: float, s: float, h: float, memory: Consequents) -> tuple[float, Consequents]:
        """``correct`` with m = 1: w_0 = 1, xi^2 = 1."""
        if self.derived:
            r0 = memory[0] - self.learning_rate * h * sw
            bound = self.u_bound
            return -self.k_switch * 1.0 * sw, (bound if r0 > bound else -bound if r0 < -bound else r0,)
        if self.reading == "literal_4_25":
            gs2 = (self.model_error_bound + abs(memory[0]) + self.eta) / 1.0
        else:  # literal_constant
            gs2 = self.gamma_constant * s * s
        return -gs2 * 1.0 * sw, (memory[0] - gs2 * sw,)


@dataclass(frozen=True, slots=True)
class StoParams:
    channels: tuple[StoChannelParams, ...]
    angle_channels: tuple[bool, ...]
    measurement_policy: MeasurementPolicy = "new"
    substeps: int = 1
    max_update_gap_s: float = 0.5
    # A nominal model fhat(positions, rates) -> accelerations (Eq. 4-20); None keeps the channels'
    # constant f_hat (0 in Tables 3-2, 4-2).
    nominal_model: Callable[[Sequence[float], Sequence[float]], Sequence[float]] | None = None
    # Derived from the channels once (not parameters): their rate laws and constant fhat, and the
    # channels' constants for ``sto_step``'s own loop where it applies (the ``new`` policy, every
    # channel the derived reading with two rules or more), None elsewhere.
    laws: tuple[StoRateLaw, ...] = field(init=False, repr=False, compare=False)
    f_hats: tuple[float, ...] = field(init=False, repr=False, compare=False)
    new_derived: tuple[_DerivedChannel, ...] | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        laws = tuple(StoRateLaw(ch) for ch in self.channels)
        object.__setattr__(self, "laws", laws)
        object.__setattr__(self, "f_hats", tuple(ch.f_hat for ch in self.channels))
        fast = self.measurement_policy == "new" and bool(laws)
        fast = fast and all(law.derived and not law.single for law in laws)
        object.__setattr__(self, "new_derived", tuple(
            _DerivedChannel(law.phi, law.k_position, law.rule_on_rate, law.rule_center, law.rule_span,
                            law.rules_less_1, law.rules_less_2, law.last_pair, law.learning_rate, law.u_bound,
                            -law.u_bound, -law.k_switch, angle)
            for law, angle in zip(laws, self.angle_channels)
        ) if fast else None)


class _DerivedChannel(NamedTuple):
    """A channel's constants as ``sto_step``'s loop reads them: ``StoRateLaw``'s, -U and -K_sw."""

    phi: float
    k_position: float
    rule_on_rate: bool
    rule_center: float
    rule_span: float
    rules_less_1: float
    rules_less_2: int
    last_pair: float
    learning_rate: float
    u_bound: float
    minus_u_bound: float
    minus_k_switch: float
    angle: bool


class StoState(Record):
    _fields = ("positions", "rates", "last_times", "anchors", "consequents")
    positions: Final[tuple[float, ...]]
    rates: Final[tuple[float, ...]]
    last_times: Final[tuple[float, ...]]  # time of the last measurement used, per channel
    anchors: Final[tuple[float, ...]]  # the last measurement values (for hold/predict)
    consequents: Final[tuple[Consequents, ...]]  # r_k per channel

    def __init__(
        self, positions: tuple[float, ...], rates: tuple[float, ...], last_times: tuple[float, ...],
        anchors: tuple[float, ...], consequents: tuple[Consequents, ...],
    ) -> None:
        self.positions = positions
        self.rates = rates
        self.last_times = last_times
        self.anchors = anchors
        self.consequents = consequents


def sto_init(params: StoParams, positions: tuple[float, ...] | None = None) -> StoState:
    """Zero rates and consequents; positions zero unless given (Eq. 3-35: converging from zero)."""
    n = len(params.channels)
    pos = positions if positions is not None else (0.0,) * n
    return StoState(pos, (0.0,) * n, (float("-inf"),) * n, pos, tuple((0.0,) * ch.rules for ch in params.channels))


def sto_step(state: StoState, t: float, dt: float, meas: Measurement, params: StoParams) -> tuple[StoState, ObserverEstimate]:
    """One observer step of length dt ending at t (pure).

    With the ``new`` policy and every channel in the derived reading (``params.new_derived``: the
    boat's STO), the loop of ``observers.sliding.step_channels`` with ``StoRateLaw``'s ``firing``,
    ``learned`` and ``correct`` written out in it, the same operations on the same values
    (``tests/test_sto.py`` checks the two bit for bit): at N = 3 the six calls a step would cost more
    than the arithmetic.  Every other case is ``step_channels`` with the laws."""
    channels = params.new_derived
    if channels is None:
        return _step_channels(state, t, dt, meas, params)
    nominal = params.nominal_model
    fhats = nominal(state.positions, state.rates) if nominal is not None else params.f_hats
    max_gap = params.max_update_gap_s
    n = len(params.laws)
    values, times = meas.values, meas.times
    positions, rates, last_times, anchors, consequents = (state.positions, state.rates, state.last_times, state.anchors,
                                                          state.consequents)
    shortest = min(len(positions), len(rates), len(values), len(times), len(last_times), len(anchors), len(consequents),
                   len(fhats))
    if shortest < n:  # as step_channels: refuse a short measurement or state
        raise IndexError(f"{n} channels, but a measurement or state of {shortest}")
    xs: list[float] = []
    vs: list[float] = []
    lts: list[float] = []
    ss: list[float] = []
    rs: list[Consequents] = []
    for j in range(n):
        x, v, y, ty, last_t, r, fhat = positions[j], rates[j], values[j], times[j], last_times[j], consequents[j], fhats[j]
        (phi, k_position, on_rate, center, span, rules_less_1, rules_less_2, last_pair, learning_rate, bound,
         minus_bound, minus_k_switch, angle) = channels[j]
        # learned: rules i and i + 1 fire with 1 - f and f (firing), sum w r / sum w (Eq. 4-21b)
        z = ((v if on_rate else x) - center) / span
        if z >= 1.0:
            i, f = rules_less_2, 1.0
        elif z > -1.0:
            u = (z + 1.0) * 0.5 * rules_less_1
            if u < 1.0:
                i, f = 0, u
            elif u >= last_pair:
                i, f = rules_less_2, u - last_pair
            else:
                i = int(u)
                f = u - i
        else:
            i, f = 0, 0.0
        a = fhat + (r[i] * (1.0 - f) + r[i + 1] * f)
        x += v * dt  # Eq. 4-21a without correction (no new fix in this step)
        v += a * dt  # rate channel: fhat + learned term
        s = wrap_pi(x - y) if angle else x - y  # Eq. 4-22
        if ty > last_t:  # a new fix: the switching terms, integrated over the time since the last one
            if last_t == NEG_INF:
                gap = dt
            else:  # min(ty - last_t, max_gap)
                gap = ty - last_t
                if max_gap < gap:
                    gap = max_gap
            sw = s / phi
            sw = 1.0 if sw > 1.0 else -1.0 if sw < -1.0 else sw  # sat(s_j/phi_j)
            x -= k_position * sw * gap  # -K_j sat(s_j/phi_j), Eq. 4-21a, integrated over the gap
            # correct: the firing now, r_k(t) = r_k(t - dt) - Gamma dt sat w_k projected on [-U, U], and the
            # switching term -K_sw xi^2 sat over the gap (Eq. 4-21b)
            z = ((v if on_rate else x) - center) / span
            if z >= 1.0:
                i, f = rules_less_2, 1.0
            elif z > -1.0:
                u = (z + 1.0) * 0.5 * rules_less_1
                if u < 1.0:
                    i, f = 0, u
                elif u >= last_pair:
                    i, f = rules_less_2, u - last_pair
                else:
                    i = int(u)
                    f = u - i
            else:
                i, f = 0, 0.0
            g = 1.0 - f
            step = learning_rate * gap * sw
            ri = r[i] - step * g
            rj = r[i + 1] - step * f
            ri = bound if ri > bound else minus_bound if ri < minus_bound else ri
            rj = bound if rj > bound else minus_bound if rj < minus_bound else rj
            if rules_less_2 == 1:  # three rules, the pair (0, 1) or (1, 2): the tuple built at once
                r = (ri, rj, r[2]) if i == 0 else (r[0], ri, rj)
            else:
                r = r[:i] + (ri, rj) + r[i + 2:]
            v += minus_k_switch * (g * g + f * f) * sw * gap
            last_t = ty
        xs.append(wrap_pi(x) if angle else x)
        vs.append(v)
        lts.append(last_t)
        ss.append(s)
        rs.append(r)
    x_t, v_t = tuple(xs), tuple(vs)
    return StoState(x_t, v_t, tuple(lts), anchors[:n], tuple(rs)), ObserverEstimate(t, x_t, v_t, tuple(ss))


def _step_channels(
    state: StoState, t: float, dt: float, meas: Measurement, params: StoParams
) -> tuple[StoState, ObserverEstimate]:
    """``sto_step`` by ``step_channels`` and the rate laws: every policy, reading and number of rules."""
    x, v, last_times, anchors, surfaces, memories = step_channels(
        state.positions, state.rates, state.last_times, state.anchors, state.consequents, t, dt, meas,
        params.laws, params.f_hats, params.angle_channels, params.nominal_model,
        params.measurement_policy, params.substeps, params.max_update_gap_s,
    )
    return StoState(x, v, last_times, anchors, memories), ObserverEstimate(t, x, v, surfaces)


class SelfTuningObserver:
    """Stateful wrapper around the pure ``sto_step`` (the interface of ``SlidingModeObserver``)."""

    name = "sto"

    def __init__(self, params: StoParams) -> None:
        self.params = params
        self.state = sto_init(params)

    def reset(self, positions: tuple[float, ...] | None = None) -> None:
        self.state = sto_init(self.params, positions)

    def shift_position(self, channel: int, delta: float) -> None:
        """Add ``delta`` to one channel's position estimate and anchor (a new constant of integration).

        Rules on the rate keep what they learned; rules on an angle's position see a shifted input."""
        st = self.state
        pos = list(st.positions)
        anchors = list(st.anchors)
        pos[channel] += delta
        anchors[channel] += delta
        if self.params.angle_channels[channel]:
            pos[channel] = wrap_pi(pos[channel])
        self.state = StoState(tuple(pos), st.rates, st.last_times, tuple(anchors), st.consequents)

    def step(self, t: float, dt: float, measurement: Measurement) -> ObserverEstimate:
        self.state, est = sto_step(self.state, t, dt, measurement, self.params)
        return est


# ------------------------------------------------------------------------- the boat's preset
def _sto_xy_tuned() -> StoChannelParams:
    """X, Y (m, m/s): the SMO preset's design values (eta, |x~|_ub, F = 1 m/s^2, phi = 0.5 m).

    K = 1.4 m/s (Eq. 4-24), K_sw = 2 (F + U) + eta = 4.01 m/s^2 (4-25 with U = F), Gamma = rho K K_sw / phi
    with rho = 1/9 (a triple pole of the linearised loop when xi^2 = 1); three rules on X' (or Y') over
    +-4 m/s.  Inside the layer a = 2.8 1/s, b = 4..8 1/s^2, c = 1.2..2.5 1/s^3: one correction per 0.1 s fix
    is well inside the sampled loop's stability region (a T = 0.28)."""
    return StoChannelParams(
        eta=0.01, rate_error_upper_bound=1.39, model_error_bound=1.0, phi=0.5, rules=3, rule_input="rate",
        rule_span=4.0, learning_fraction=0.111,
    )


def _sto_psi_tuned() -> StoChannelParams:
    """psi (rad, rad/s) from the integrated gyro at 100 Hz: F = 1.25 rad/s^2 (the waves' yaw accelerations),
    phi = 0.02 rad, rho = 0.5, rules on psi' over +-0.5 rad/s (a = 25.5 1/s, b = 125..250 1/s^2 at T = 0.01 s)."""
    return StoChannelParams(
        eta=0.01, rate_error_upper_bound=0.5, model_error_bound=1.25, phi=0.02, rules=3, rule_input="rate",
        rule_span=0.5, learning_fraction=0.5,
    )


@dataclass(frozen=True, slots=True)
class StoBoatConfig:
    """The boat's STO (X, Y share one channel preset, psi has its own), as ``observers.sto`` in the config.

    The defaults are the tuned preset for a 10 Hz GPS in a 100 Hz loop (Table 4-2 is
    ``configs/observers/sto_table_4_2.toml``)."""

    xy: StoChannelParams = field(default_factory=_sto_xy_tuned)
    psi: StoChannelParams = field(default_factory=_sto_psi_tuned)
    measurement_policy: MeasurementPolicy = "new"
    nominal_model: Literal["zero", "coordinated_turn"] = "zero"
    # explicit-Euler substeps per observer step (the hold and predict policies; new ignores it)
    substeps: int = field(default=1, metadata={"range": (1, 1000)})
    # new policy: the longest time since the previous fix that a fix's switching terms integrate over
    max_update_gap_s: float = field(default=0.5, metadata={"range": (0.01, 10.0)})


def boat_sto(config: StoBoatConfig) -> SelfTuningObserver:
    """The STO on (X, Y, psi) with psi an angle channel."""
    return SelfTuningObserver(
        StoParams(
            channels=(config.xy, config.xy, config.psi),
            angle_channels=(False, False, True),
            measurement_policy=config.measurement_policy,
            substeps=config.substeps,
            max_update_gap_s=config.max_update_gap_s,
            nominal_model=NOMINAL_MODELS[config.nominal_model],
        )
    )
