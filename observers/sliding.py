"""The part the SMO and the STO share: one channel's step of Eqs. 3-17a/3-24a (4-21a) and the policies.

Both observers have the same position channel and the same sliding surface,

* Eq. 4-22 / 3-18:  s_i = xhat_i - y_i                       (wrapped for an angle channel)
* Eq. 4-21a / 3-17a / 3-24a:  xhat_i' = xhat_{i+N} - K_i sat(s_i / phi_i)

and differ only in the rate channel xhat_{i+N}' = fhat_{i+N} + (their own terms).  A rate
law (``RateLaw``) supplies those terms in two parts:

* ``learned(x, v, memory)``: an acceleration that acts at every step, with or without a
  new measurement (0 for the SMO; the STO's weighted-average rule output, the first
  term of the bracket of Eq. 4-21b);
* ``correct(sw, s, x, v, h, memory)``: the switching acceleration that acts over an
  interval h of measurement correction (the SMO's -K_{i+N} sat, Eq. 4-26; the STO's
  -gamma s^2 sum(w^2)/(sum w)^2 sat, the second term of Eq. 4-21b), and the law's
  memory after that interval (the STO's rule consequents r_k(t) from r_k(t - dt)).

``step_channels`` applies them to all N channels, under the measurement policies of
``observers.common`` (``new``: predict every step, correct once per new fix integrated
over the time since the previous fix; ``hold``/``predict``: explicit Euler with
``substeps`` per step against the held or extrapolated measurement).  sat replaces sgn
everywhere; it is written out in the channel loop (the operation of ``observers.common.sat``),
since a call costs more than it does.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from common.signals import wrap_pi
from observers.common import Measurement, MeasurementPolicy

NEG_INF = float("-inf")


class RateLaw:
    """The rate channel of one observer channel (see the module docstring): the base of
    ``observers.smo.SmoRateLaw`` and ``observers.sto.StoRateLaw``."""

    __slots__ = ()

    k_position: float  # K_i of Eq. 4-24 / 3-21 / 3-26
    phi: float  # boundary-layer thickness phi_i

    def learned(self, x: float, v: float, memory: Any) -> float:
        raise NotImplementedError

    def correct(self, sw: float, s: float, x: float, v: float, h: float, memory: Any) -> tuple[float, Any]:
        raise NotImplementedError


NominalModel = Callable[[Sequence[float], Sequence[float]], Sequence[float]]


def step_channels(
    positions: tuple[float, ...],
    rates: tuple[float, ...],
    last_times: tuple[float, ...],
    anchors: tuple[float, ...],
    memories: tuple[Any, ...],
    t: float,
    dt: float,
    meas: Measurement,
    laws: Sequence[RateLaw],
    f_hats: Sequence[float],
    angle_channels: Sequence[bool],
    nominal_model: NominalModel | None,
    policy: MeasurementPolicy,
    substeps: int,
    max_gap: float,
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[Any, ...]]:
    """One step of length dt ending at t for every channel i = 1..N; fhat from ``nominal_model`` (Eq. 4-20)
    or the constants.  Returns the channels' (x, v, last_t, anchor, s, memory), each a tuple over i.

    The channel step is written out in the loop, once per policy, with sat and the surface of Eq. 4-22
    inline: at N = 3 a function call costs more than the arithmetic it saves writing twice."""
    n = len(laws)
    values, times = meas.values, meas.times
    fhats = nominal_model(positions, rates) if nominal_model is not None else f_hats
    shortest = min(len(positions), len(rates), len(values), len(times), len(last_times), len(anchors), len(memories),
                   len(fhats), len(angle_channels))
    if shortest < n:  # refuse a short measurement or state
        raise IndexError(f"{n} channels, but a measurement or state of {shortest}")
    xs: list[float] = []
    vs: list[float] = []
    lts: list[float] = []
    ans: list[float] = []
    ss: list[float] = []
    mems: list[Any] = []
    if policy == "new":
        for i in range(n):
            x, v, y, ty, last_t, law, memory = positions[i], rates[i], values[i], times[i], last_times[i], laws[i], memories[i]
            a = fhats[i] + law.learned(x, v, memory)
            x += v * dt  # Eq. 4-21a without correction (no new fix in this step)
            v += a * dt  # rate channel: fhat (+ learned term)
            angle = angle_channels[i]
            s = wrap_pi(x - y) if angle else x - y  # Eq. 4-22
            if ty > last_t:  # a new fix: the switching terms, integrated over the time since the last one
                if last_t == NEG_INF:
                    gap = dt
                else:  # min(ty - last_t, max_gap)
                    gap = ty - last_t
                    if max_gap < gap:
                        gap = max_gap
                sw = s / law.phi
                sw = 1.0 if sw > 1.0 else -1.0 if sw < -1.0 else sw  # sat(s_i/phi_i)
                x -= law.k_position * sw * gap  # -K_i sat(s_i/phi_i), Eq. 4-21a, integrated over the gap
                dv, memory = law.correct(sw, s, x, v, gap, memory)
                v += dv * gap  # the rate channel's switching term over the gap
                last_t = ty
            xs.append(wrap_pi(x) if angle else x)
            vs.append(v)
            lts.append(last_t)
            ans.append(anchors[i])
            ss.append(s)
            mems.append(memory)
    else:
        # hold / predict: integrate over (t - dt, t] against the measurement known at the start of the
        # step; a measurement received at t takes effect from t on (causal: no step ahead of its time).
        h = dt / substeps
        predict = policy == "predict"
        for i in range(n):
            x, v, y, ty, last_t, anchor, law, memory = (positions[i], rates[i], values[i], times[i], last_times[i],
                                                        anchors[i], laws[i], memories[i])
            fhat, angle = fhats[i], angle_channels[i]
            k1, phi = law.k_position, law.phi
            extrapolate = predict and last_t != NEG_INF
            t_sub = t - dt
            s = 0.0
            for _ in range(substeps):
                # Eq. 4-22 against the held / extrapolated measurement
                s = x - (anchor + v * (t_sub - last_t) if extrapolate else anchor)
                if angle:
                    s = wrap_pi(s)
                sw = s / phi
                sw = 1.0 if sw > 1.0 else -1.0 if sw < -1.0 else sw  # sat(s_i/phi_i)
                a = fhat + law.learned(x, v, memory)
                dv, memory = law.correct(sw, s, x, v, h, memory)
                x += h * (v - k1 * sw)  # Eq. 4-21a
                v += h * (a + dv)  # Eq. 4-26 (SMO) / 4-21b (STO)
                t_sub += h
            if ty > last_t:
                anchor = y
                last_t = ty
            xs.append(wrap_pi(x) if angle else x)
            vs.append(v)
            lts.append(last_t)
            ans.append(anchor)
            ss.append(s)
            mems.append(memory)
    return tuple(xs), tuple(vs), tuple(lts), tuple(ans), tuple(ss), tuple(mems)
