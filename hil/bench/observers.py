"""``hil bench observers``: the STO, the SMO and the baselines on the same simulated runs, against truth.

    hil bench observers [--plant boat|link] [--scenario NAME|all] [--seeds N] [--json FILE]
                        [--duration S] [--config FILE] [--no-cost]
    python -m hil.bench.observers ...                      (the same, on its own)

Boat (``--plant boat``, the default).  Each scenario runs the foundation's lockstep
simulation of the default mission (``hil.sim.harness.build_sim_core``, the operator
script of ``hil.sim.headless``, ``hil.core.loop``: the simulated boat, GPS and gyro on their
wire formats through the boat's drivers).  A recorder sits in the core's observer
table, so it gets exactly what the core's SMO gets (``Core.update``: the reset at the
first fix with (X, Y, psi), every tick's ``Measurement`` of the GPS's X, Y and the
heading reference's psi with their receive times, the initial heading's
``shift_position``), and the GPS driver's Doppler samples (RMC/VTG) are tapped for
the receiver baseline.  Every estimator is then run on that recording (none of them
feeds the controllers, so the run does not depend on them) and scored against
``world.truth()`` of the same tick: X, Y, X', Y' from the start of the initial-heading
leg, psi, psi' once the initial heading is known (as ``hil.sim.metrics``).

Scenarios (sea state 2 unless named): ``clean`` (``configs/observers/bench_clean.toml``:
no GPS, Doppler, HDT or gyro noise, no spikes, dropouts or gyro bias), ``noisy`` (the
default noise of ``configs/default.toml``), ``spikes`` (``bench_spikes.toml``: multipath
spikes at 20x the default rate), ``dropout`` (default noise and a 5 s GPS outage from
t = 120 s, injected with ``SimGps.silent_until``), ``sea-state-3``.  Seeds 1..N.

Metrics: RMSE and peak error of X, Y (m), psi (deg), X', Y' (m/s), psi' (deg/s);
``velocity_rmse_mps`` / ``velocity_peak_mps`` of the velocity vector (as ``hil sim``'s
summary); ``convergence_s``: a second copy of each estimator starts at t = 60 s (in
Tracking, at cruise speed) from zero rates (positions at the measurement), and this is
the time until its velocity stays within 0.1 m/s of the copy that has run since the
start (both see the same measurements, so what is left is the transient from zero), as
a 1 s running mean; none for an estimator whose velocity RMSE exceeds 0.5 m/s;
``smoothness``: RMS of the second difference of the X', Y' estimates from tick to tick
(m/s); ``spike_response_mps`` (scenario ``spikes``): the peak difference of the velocity
estimate between the recording and the same recording with the spike fixes replaced by
the previous fix's error (``despiked``), i.e. what the spikes alone did; ``step_us``:
the median cost of one ``step`` (timeit on the last 3000 recorded ticks, 9 passes that go
round the estimators in turn, so a change of the machine's load hits them all alike),
with the pure-Python observers and the numpy variants of this module (``numpy_smo``,
``numpy_sto``) side by side.

Link (``--plant link``): ``hil.sim.flexible_link``, scenarios ``free`` (Eq. 3-34,
link fully protruded) and ``maneuver`` (Fig. 3-13 from Eq. 3-36), q_m from the strain
gauges (Eq. 3-15) at 10 kHz, every estimator from zero (Eq. 3-35) with Tables 3-2 / 3-3
(``configs/observers/link_tables_3_2_3_3.toml``, or the preset ``--config`` names: a bad one is one line and
exit 2) and fhat = 0; scored on q_1..q_4 and
their rates from t = 0.1 s on; convergence: the time until the q_1' estimate of the run from zero stays
within 5 % of the true q_1' RMS of a run started at the true q(0) (10 ms running mean); none if
the q_1' RMSE exceeds half the true q_1' RMS.

Estimators: ``sto`` (``observers.sto``, tuned boat preset, fhat = 0), ``smo`` (the
configured SMO's gains with fhat = 0, as the dissertation), ``kf``, ``alpha_beta``,
``levant``, ``finite_difference``, ``receiver`` (``observers.baselines``), and for
reference ``smo_configured`` (the core's SMO, coordinated-turn fhat), ``smo_table_4_3``,
``sto_table_4_2``, the STO's literal readings ``sto_literal_4_25``,
``sto_literal_constant`` (``observers.sto``'s docstring) with the tuned gains, and
``sto_gentle`` (the tuned STO with F = 0.25 m/s^2 on X, Y: ``GENTLE_XY``).
Baseline presets (``BOAT_BASELINES``, ``LINK_BASELINES``) were picked for the lowest
velocity RMSE on seed 101 of ``noisy`` (boat) and of ``free`` (link), seeds that no table
uses, by the one-parameter sweeps in their comments.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import timeit
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from common.signals import GpsVelocity, wrap_pi
from hil.core.config import DEFAULT_MISSION, REPO_ROOT
from hil.sim.config import SimConfig, load_config
from hil.core.configuration import ConfigError, build, read_toml
from hil.core.loop import LockstepClock, Loop
from hil.core.estimation import build_smo
from hil.sim.harness import build_sim_core
from hil.sim.headless import OperatorScript, duration_ceiling_s
from hil.sim import flexible_link
from observers.baselines import (
    AlphaBetaChannelParams,
    FiniteDifferenceParams,
    KalmanChannelParams,
    LevantChannelParams,
    ReceiverDoppler,
    alpha_beta,
    finite_difference,
    kalman,
    levant,
)
from observers.common import Measurement, MeasurementPolicy, ObserverEstimate
from observers.smo import SlidingModeObserver, SmoChannelParams, SmoParams
from observers.sto import SelfTuningObserver, StoBoatConfig, StoChannelParams, StoParams, StoReading, boat_sto
from supervisor.mission import load_plan

BOAT_SCENARIOS = ("clean", "noisy", "spikes", "dropout", "sea-state-3")
LINK_SCENARIOS = ("free", "maneuver")
CORE_ESTIMATORS = ("sto", "smo", "kf", "alpha_beta", "levant", "finite_difference", "receiver")
PRESETS = REPO_ROOT / "configs" / "observers"
COLD_START_S = 60.0
COLD_TOLERANCE = 0.1  # m/s: a cold-started copy has converged when it agrees with the running one this well
COLD_ERROR_BOUND = 0.5  # m/s: an estimator with a larger velocity RMSE has no convergence time (it tracks nothing)
LINK_COLD_TOLERANCE = 0.05  # of the RMS of the true q_1'
LINK_COLD_ERROR_BOUND = 0.5  # of the RMS of the true q_1': a larger q_1' RMSE has no convergence time
LINK_SCORE_FROM_S = 0.1  # the link's errors are scored from here on (both Table observers converge sooner)
DROPOUT = (120.0, 5.0)  # start, length (s)
NEG_INF = float("-inf")

Factory = Callable[[], Any]


# ---------------------------------------------------------------------------- presets
@dataclass(frozen=True, slots=True)
class BaselinePresets:
    """One channel preset for X, Y and one for psi (boat), or one for every q_i (link: xy only)."""

    kf_xy: KalmanChannelParams
    kf_psi: KalmanChannelParams
    ab_xy: AlphaBetaChannelParams
    ab_psi: AlphaBetaChannelParams
    levant_xy: LevantChannelParams
    levant_psi: LevantChannelParams
    fd_xy: FiniteDifferenceParams
    fd_psi: FiniteDifferenceParams


# Boat (X, Y from a 10 Hz GPS, psi from the integrated gyro at 100 Hz), swept on seed 101 of "noisy"
# (velocity RMSE for X, Y; yaw-rate RMSE for psi):
BOAT_BASELINES = BaselinePresets(
    kf_xy=KalmanChannelParams(accel_psd=1.0, measurement_sigma=0.6),  # q 0.01..3 x R 0.1..0.6: 0.277..0.90
    kf_psi=KalmanChannelParams(accel_psd=0.5, measurement_sigma=0.003),  # q 0.01..10: 0.45..0.62 deg/s
    ab_xy=AlphaBetaChannelParams(maneuver_sigma=1.0, measurement_sigma=0.3, period_s=0.1),  # 0.05..3: 0.28..0.70
    ab_psi=AlphaBetaChannelParams(maneuver_sigma=10.0, measurement_sigma=0.003, period_s=0.01),  # 0.1..300
    levant_xy=LevantChannelParams(lipschitz=0.7),  # L 0.1..5 m/s^2: 0.28..0.96 m/s
    levant_psi=LevantChannelParams(lipschitz=0.5),  # L 0.1..10 rad/s^2: 0.39..3.96 deg/s
    fd_xy=FiniteDifferenceParams(time_constant_s=1.0),  # tau 0.1..5 s: 0.36..1.84 m/s
    fd_psi=FiniteDifferenceParams(time_constant_s=0.03),  # tau 0..1 s: 0.47..2.84 deg/s
)

# Link (q_m at 10 kHz; q_1 ~ 0.02 at 2-4 Hz, q_2 ~ 0.005 at 26-56 Hz), swept on seed 101 of "free" (the
# RMSE of the q' vector from 0.1 s on); they start from zero (Eq. 3-35), hence the KF's initial P_pp:
LINK_BASELINES = BaselinePresets(
    kf_xy=KalmanChannelParams(accel_psd=1.0, measurement_sigma=5e-5, initial_rate_sigma=1.0,
                              initial_position_sigma=0.05),  # q 1..1e7: 0.028..1.55
    kf_psi=KalmanChannelParams(),
    ab_xy=AlphaBetaChannelParams(maneuver_sigma=60.0, measurement_sigma=5e-5, period_s=1e-4),  # 1..1e5: 0.026..4.1
    ab_psi=AlphaBetaChannelParams(),
    levant_xy=LevantChannelParams(lipschitz=100.0),  # L 10..1e4: 0.037..1.53
    levant_psi=LevantChannelParams(),
    fd_xy=FiniteDifferenceParams(time_constant_s=0.002),  # tau 3e-4..3e-2: 0.049..0.23
    fd_psi=FiniteDifferenceParams(),
)


# The STO designed gentler than the SMO (F = 0.25 m/s^2 < the boat's accelerations), for reference: the
# design with which Sec. 4.4's "smoother, immune to spikes" shows up (tests/test_sto.py).
GENTLE_XY = {"model_error_bound": 0.25, "rate_error_upper_bound": 1.0, "learning_fraction": 0.5}


def load_sto_preset(path: Path) -> StoBoatConfig:
    """The ``[observers.sto]`` table of a config file (following ``base``) as a ``StoBoatConfig``."""
    data = read_toml(path)
    return build(StoBoatConfig, data.get("observers", {}).get("sto", {}), str(path), "observers.sto")


@dataclass(frozen=True, slots=True)
class LinkPreset:
    """``configs/observers/link_tables_3_2_3_3.toml``: one channel preset per observer for q_1..q_4."""

    measurement_policy: MeasurementPolicy = "new"
    substeps: int = field(default=1, metadata={"range": (1, 1000)})
    sto: StoChannelParams = field(default_factory=StoChannelParams)
    smo: SmoChannelParams = field(default_factory=SmoChannelParams)


def load_link_preset(path: Path = PRESETS / "link_tables_3_2_3_3.toml") -> LinkPreset:
    return build(LinkPreset, read_toml(path), str(path))


def _baselines(b: BaselinePresets, angles: tuple[bool, ...]) -> dict[str, Factory]:
    def pick(xy: Any, psi: Any) -> tuple[Any, ...]:
        return tuple(psi if a else xy for a in angles)

    return {
        "kf": lambda: kalman(pick(b.kf_xy, b.kf_psi), angles),
        "alpha_beta": lambda: alpha_beta(pick(b.ab_xy, b.ab_psi), angles),
        "levant": lambda: levant(pick(b.levant_xy, b.levant_psi), angles),
        "finite_difference": lambda: finite_difference(pick(b.fd_xy, b.fd_psi), angles),
    }


def boat_estimators(cfg: SimConfig) -> dict[str, Factory]:
    """Every boat estimator by name, as factories of fresh instances."""
    sto_cfg: StoBoatConfig = getattr(cfg.observers, "sto", None) or StoBoatConfig()
    table_4_2 = load_sto_preset(PRESETS / "sto_table_4_2.toml")
    smo_cfg = cfg.observers.smo
    angles = (False, False, True)

    def smo_zero() -> SlidingModeObserver:
        return SlidingModeObserver(SmoParams((smo_cfg.xy, smo_cfg.xy, smo_cfg.psi), angles,
                                             smo_cfg.measurement_policy, smo_cfg.substeps, smo_cfg.max_update_gap_s))

    def literal(reading: StoReading) -> Factory:
        c = replace(sto_cfg, xy=replace(sto_cfg.xy, reading=reading), psi=replace(sto_cfg.psi, reading=reading))
        return lambda: boat_sto(c)

    out: dict[str, Factory] = {"sto": lambda: boat_sto(sto_cfg), "smo": smo_zero}
    out.update(_baselines(BOAT_BASELINES, angles))
    out["receiver"] = lambda: ReceiverDoppler(3)
    out["smo_configured"] = lambda: build_smo(cfg)
    out["smo_table_4_3"] = lambda: build_smo(cfg, table_4_3=True)
    out["sto_table_4_2"] = lambda: boat_sto(table_4_2)
    out["sto_literal_4_25"] = literal("literal_4_25")
    out["sto_literal_constant"] = literal("literal_constant")
    gentle = replace(sto_cfg, xy=replace(sto_cfg.xy, **GENTLE_XY))  # type: ignore[arg-type]
    out["sto_gentle"] = lambda: boat_sto(gentle)
    return out


def link_estimators(preset: LinkPreset) -> dict[str, Factory]:
    angles = (False,) * 4
    pol, sub = preset.measurement_policy, preset.substeps

    def sto(reading: StoReading) -> Factory:
        ch = replace(preset.sto, reading=reading)
        return lambda: SelfTuningObserver(StoParams((ch,) * 4, angles, pol, sub))

    out: dict[str, Factory] = {
        "sto": sto("derived"),
        "smo": lambda: SlidingModeObserver(SmoParams((preset.smo,) * 4, angles, pol, sub)),
    }
    out.update(_baselines(LINK_BASELINES, angles))
    out["sto_literal_4_25"] = sto("literal_4_25")
    out["sto_literal_constant"] = sto("literal_constant")
    return out


# -------------------------------------------------------------------------- recording
@dataclass
class Tick:
    t: float
    dt: float
    meas: Measurement | None  # None before the core started its observers
    reset: tuple[float, ...] | None
    shifts: list[tuple[int, float]]
    velocities: list[GpsVelocity]
    truth: tuple[float, float, float, float, float, float]  # x, y, psi, vx, vy, r
    score_xy: bool
    score_psi: bool
    core_estimate: ObserverEstimate | None = None  # the core's own SMO at this tick (checks the recording)


class _Recorder:
    """Sits in ``Core.observers``: records what the core gives its observers."""

    name = "recorder"

    def __init__(self) -> None:
        self.reset_to: tuple[float, ...] | None = None
        self.meas: Measurement | None = None
        self.dt = 0.0
        self.shifts: list[tuple[int, float]] = []

    def reset(self, positions: tuple[float, ...] | None = None) -> None:
        self.reset_to = positions

    def step(self, t: float, dt: float, measurement: Measurement) -> ObserverEstimate:
        self.meas, self.dt = measurement, dt  # dt: the loop's measured period, as the core passes it
        return ObserverEstimate(t, measurement.values, (0.0,) * 3, (0.0,) * 3)

    def shift_position(self, channel: int, delta: float) -> None:
        self.shifts.append((channel, delta))


def scenario_config(scenario: str, base: Path | None = None) -> tuple[SimConfig, int]:
    """The config and sea state of a boat scenario."""
    files = {"clean": PRESETS / "bench_clean.toml", "spikes": PRESETS / "bench_spikes.toml"}
    cfg = load_config(files.get(scenario, base))
    sea = 3 if scenario == "sea-state-3" else cfg.scenario.sea_state
    return cfg, sea


def record_boat_run(scenario: str, seed: int, duration_s: float | None = None, base: Path | None = None,
                    dropout: tuple[float, float] = DROPOUT) -> tuple[list[Tick], SimConfig]:
    """One lockstep run of the default mission; returns what the core's observers got, tick by tick.

    ``dropout`` (start, length) is the GPS outage of scenario ``dropout``."""
    cfg, sea = scenario_config(scenario, base)
    mission = load_plan(DEFAULT_MISSION)
    harness = build_sim_core(cfg, mission, sea, seed)
    core, world = harness.core, harness.world
    rec = _Recorder()
    core.observers["bench.recorder"] = rec  # type: ignore[assignment]
    velocities: list[GpsVelocity] = []
    script = OperatorScript(cfg.scenario.arm_at_s, cfg.scenario.start_after_armed_s)
    ticks: list[Tick] = []
    done_since: list[float] = []

    def before_read(t: float) -> None:
        harness.advance_to(t)
        if scenario == "dropout" and abs(t - dropout[0]) < 0.5 / cfg.loop.rate_hz:
            world.gps.silent_until = t + dropout[1]
        for ev in script.events(t):
            core.post_event(ev)

    def should_stop(t: float) -> bool:
        velocities.extend(s for s in core.gps_samples if isinstance(s, GpsVelocity))
        tr = world.truth()
        out = core.state.output
        state = out.state if out is not None else "Idle"
        moving = state in ("InitialHeading", "Tracking", "Done")
        ticks.append(Tick(
            t, rec.dt if rec.meas is not None else 1.0 / cfg.loop.rate_hz, rec.meas, rec.reset_to, rec.shifts, list(velocities),
            # psi is scored once the initial heading is known, from the tick after its shift_position (the
            # estimate of the shift's own tick is the one before the constant of integration arrived)
            (tr.x, tr.y, tr.psi, tr.vx, tr.vy, tr.r), moving,
            moving and core.heading.known and state != "InitialHeading" and not rec.shifts,
            core.state.estimates.get("smo"),
        ))
        rec.meas, rec.reset_to, rec.shifts = None, None, []
        velocities.clear()
        if state in ("Done", "Safe"):
            if not done_since:
                done_since.append(t)
            return t - done_since[0] >= cfg.scenario.stop_after_done_s
        return False

    loop = Loop(cfg.loop.rate_hz, LockstepClock(), core)
    loop.before_read.append(before_read)
    duration = duration_s if duration_s is not None else cfg.scenario.duration_s
    if duration is None:  # as hil sim: until the mission ends, under the route's ceiling
        truth = world.truth()
        duration = duration_ceiling_s(cfg, mission, (truth.x, truth.y))
    try:
        loop.run(should_stop, int(round(duration * cfg.loop.rate_hz)))
    finally:
        harness.close()
    return ticks, cfg


# ------------------------------------------------------------------------------ replay
class Diverged(Exception):
    pass


DIVERGED_RATE = 1e6  # a rate estimate this large (m/s, rad/s, 1/s) counts as diverged


def _finite(est: ObserverEstimate) -> bool:
    return all(math.isfinite(v) for v in est.positions) and all(
        math.isnan(v) or abs(v) < DIVERGED_RATE for v in est.rates)


@dataclass
class Trace:
    """An estimator's estimates on a recording (NaN where it did not run or had diverged)."""

    positions: np.ndarray  # (n, N)
    rates: np.ndarray  # (n, N)
    diverged_at: float | None = None


def replay_boat(ticks: list[Tick], factory: Factory, start_t: float | None = None) -> Trace:
    """Run one estimator on a recording; ``start_t``: a cold start (zero rates) at that time instead."""
    est = factory()
    n = len(ticks)
    pos = np.full((n, 3), np.nan)
    rate = np.full((n, 3), np.nan)
    started = False
    diverged_at = None
    for k, tk in enumerate(ticks):
        feed = getattr(est, "add_velocity", None)
        if feed is not None:
            for v in tk.velocities:
                feed(v)
        if start_t is None:
            if tk.reset is not None:
                est.reset(tk.reset)
                started = True
        elif not started and tk.t >= start_t and tk.meas is not None:
            est.reset(tk.meas.values)
            started = True
        if not started or tk.meas is None or diverged_at is not None:
            continue
        try:
            e = est.step(tk.t, tk.dt, tk.meas)
            for ch, d in tk.shifts:
                est.shift_position(ch, d)
            if not _finite(e):
                raise Diverged
        except (Diverged, ArithmeticError, ValueError):
            diverged_at = tk.t
            continue
        pos[k] = e.positions
        rate[k] = e.rates
    return Trace(pos, rate, diverged_at)


def convergence_time(t: np.ndarray, cold: np.ndarray, warm: np.ndarray, start_t: float, tolerance: float,
                     window_s: float) -> float | None:
    """Time from ``start_t`` until the running mean (over ``window_s``) of |cold - warm| stays below
    ``tolerance`` for good: the cold-started copy agrees with the copy that was already running on the
    same measurements, so its transient from the zero state is over.  Not-yet-available estimates count as
    disagreeing; None if the copies never agree to the end (or one diverged)."""
    sel = t >= start_t
    ts = t[sel]
    if len(ts) < 2:
        return None
    gap = np.abs(cold - warm)[sel]
    gap = np.where(np.isfinite(gap), gap, 1e300)
    window = max(1, int(round(window_s / float(ts[1] - ts[0]))))
    c = np.concatenate([[0.0], np.cumsum(gap)])
    idx = np.arange(len(gap))
    lo = np.maximum(idx + 1 - window, 0)
    mean = (c[idx + 1] - c[lo]) / (idx + 1 - lo)
    above = np.nonzero(mean >= tolerance)[0]
    if not len(above):
        return 0.0
    last = int(above[-1])
    return None if last >= len(ts) - 1 else float(ts[last + 1] - start_t)


def despiked(ticks: list[Tick], jump_m: float = 2.0) -> tuple[list[Tick], int]:
    """The recording with the GPS's one-fix spikes taken out: a fix whose error against the truth jumps by
    more than ``jump_m`` from the previous fix's gets the previous fix's error instead.  Returns the copy
    and the number of fixes changed (the estimators' response to the spikes is the difference of runs)."""
    out: list[Tick] = []
    last_t = NEG_INF
    good_err = (0.0, 0.0)
    fixed: dict[float, tuple[float, float]] = {}
    for tk in ticks:
        m = tk.meas
        if m is not None and m.times[0] > last_t:
            last_t = m.times[0]
            err = (m.values[0] - tk.truth[0], m.values[1] - tk.truth[1])
            if math.hypot(err[0] - good_err[0], err[1] - good_err[1]) > jump_m:
                fixed[last_t] = (tk.truth[0] + good_err[0], tk.truth[1] + good_err[1])
            else:
                good_err = err
        if m is not None and m.times[0] in fixed:
            x, y = fixed[m.times[0]]
            tk = replace(tk, meas=Measurement((x, y) + m.values[2:], m.times))
        out.append(tk)
    return out, len(fixed)


def spike_response(ticks: list[Tick], clean: list[Tick], factory: Factory) -> float | None:
    """Peak |v(with the spikes) - v(without)| over the scored ticks, m/s."""
    a, b = replay_boat(ticks, factory), replay_boat(clean, factory)
    if a.diverged_at is not None or b.diverged_at is not None:
        return None
    sxy = np.array([tk.score_xy for tk in ticks])
    d = np.hypot(a.rates[:, 0] - b.rates[:, 0], a.rates[:, 1] - b.rates[:, 1])[sxy]
    d = d[np.isfinite(d)]
    return float(d.max()) if d.size else None


def _rms(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(np.sqrt(np.mean(a * a))) if a.size else None


def _peak(a: np.ndarray) -> float | None:
    a = a[np.isfinite(a)]
    return float(np.max(np.abs(a))) if a.size else None


def _round(v: float | None, nd: int = 4) -> float | None:
    return None if v is None or not math.isfinite(v) else round(v, nd)


def score_boat(ticks: list[Tick], trace: Trace, cold: Trace | None) -> dict[str, Any]:
    truth = np.array([tk.truth for tk in ticks])
    t = np.array([tk.t for tk in ticks])
    sxy = np.array([tk.score_xy for tk in ticks])
    spsi = np.array([tk.score_psi for tk in ticks])
    ex = trace.positions[:, 0] - truth[:, 0]
    ey = trace.positions[:, 1] - truth[:, 1]
    epsi = np.array([wrap_pi(a) if math.isfinite(a) else math.nan for a in trace.positions[:, 2] - truth[:, 2]])
    evx = trace.rates[:, 0] - truth[:, 3]
    evy = trace.rates[:, 1] - truth[:, 4]
    er = trace.rates[:, 2] - truth[:, 5]
    ev = np.hypot(evx, evy)
    if trace.diverged_at is not None:  # a diverged estimator's error is unbounded from then on
        gone = t >= trace.diverged_at
        for a in (ex, ey, epsi, evx, evy, er, ev):
            a[gone] = math.inf
    vx, vy = trace.rates[:, 0][sxy], trace.rates[:, 1][sxy]
    d2 = np.hypot(vx[2:] - 2 * vx[1:-1] + vx[:-2], vy[2:] - 2 * vy[1:-1] + vy[:-2])
    has_psi_rate = bool(np.isfinite(trace.rates[:, 2]).any())
    out: dict[str, Any] = {
        "velocity_rmse_mps": _round(_rms(ev[sxy])),
        "velocity_peak_mps": _round(_peak(ev[sxy])),
        "heading_rmse_deg": _round(math.degrees(_rms(epsi[spsi]) or math.nan)) if has_psi_rate else None,
        "yaw_rate_rmse_dps": _round(math.degrees(_rms(er[spsi]) or math.nan)) if has_psi_rate else None,
        "convergence_s": None,
        "smoothness": _round(_rms(d2), 6),
        "step_us": None,
        "x_rmse_m": _round(_rms(ex[sxy])), "x_peak_m": _round(_peak(ex[sxy])),
        "y_rmse_m": _round(_rms(ey[sxy])), "y_peak_m": _round(_peak(ey[sxy])),
        "psi_peak_deg": _round(math.degrees(_peak(epsi[spsi]) or math.nan)) if has_psi_rate else None,
        "vx_rmse_mps": _round(_rms(evx[sxy])), "vx_peak_mps": _round(_peak(evx[sxy])),
        "vy_rmse_mps": _round(_rms(evy[sxy])), "vy_peak_mps": _round(_peak(evy[sxy])),
        "yaw_rate_peak_dps": _round(math.degrees(_peak(er[spsi]) or math.nan)) if has_psi_rate else None,
        "diverged_at_s": trace.diverged_at,
    }
    if cold is not None and trace.diverged_at is None and cold.diverged_at is None:
        gap = np.hypot(cold.rates[:, 0] - trace.rates[:, 0], cold.rates[:, 1] - trace.rates[:, 1])
        tracks = (out["velocity_rmse_mps"] or math.inf) < COLD_ERROR_BOUND  # else it converges to nothing
        out["convergence_s"] = (
            _round(convergence_time(t, gap, np.zeros_like(gap), COLD_START_S, COLD_TOLERANCE, 1.0), 2) if tracks else None)
    return out


# --------------------------------------------------------------------------------- link
def replay_link(run: flexible_link.LinkRun, factory: Factory, warm: bool = False) -> Trace:
    """From zero (Eq. 3-35), or (``warm``) from the true initial q (the rates start at 0 in both scenarios)."""
    est = factory()
    est.reset(tuple(float(v) for v in run.q[0]) if warm else (0.0,) * 4)
    n = len(run.t)
    pos = np.full((n, 4), np.nan)
    rate = np.full((n, 4), np.nan)
    dt = float(run.t[1] - run.t[0])
    qm = run.q_measured.tolist()
    tl = run.t.tolist()
    diverged_at = None
    for k in range(n):
        t = tl[k]
        try:
            e = est.step(t, dt, Measurement(tuple(qm[k]), (t, t, t, t)))
            if not _finite(e):
                raise Diverged
        except (Diverged, ArithmeticError, ValueError):
            diverged_at = t
            break
        pos[k] = e.positions
        rate[k] = e.rates
    return Trace(pos, rate, diverged_at)


def score_link(run: flexible_link.LinkRun, trace: Trace, warm: Trace | None = None) -> dict[str, Any]:
    """Errors from ``LINK_SCORE_FROM_S`` on (the transient from zero is ``convergence_s``)."""
    eq = trace.positions - run.q
    ev = trace.rates - run.q_dot
    if trace.diverged_at is not None:
        gone = run.t >= trace.diverged_at
        eq[gone] = math.inf
        ev[gone] = math.inf
    scored = run.t >= LINK_SCORE_FROM_S
    eq, ev = eq[scored], ev[scored]
    v = trace.rates[scored, 0]
    d2 = v[2:] - 2 * v[1:-1] + v[:-2]
    out: dict[str, Any] = {}
    for i in range(4):
        out[f"q{i + 1}_rmse"] = _round(_rms(eq[:, i]), 7)
        out[f"q{i + 1}_peak"] = _round(_peak(eq[:, i]), 7)
        out[f"q{i + 1}_rate_rmse"] = _round(_rms(ev[:, i]), 5)
        out[f"q{i + 1}_rate_peak"] = _round(_peak(ev[:, i]), 5)
    out["rate_rmse"] = _round(_rms(np.sqrt(np.sum(ev * ev, axis=1))), 5)
    if warm is not None and trace.diverged_at is None and warm.diverged_at is None:
        rms1 = float(np.sqrt(np.mean(run.q_dot[:, 0] ** 2)))
        tracks = (out["q1_rate_rmse"] or math.inf) < LINK_COLD_ERROR_BOUND * rms1
        out["convergence_s"] = _round(convergence_time(
            run.t, trace.rates[:, 0], warm.rates[:, 0], 0.0, LINK_COLD_TOLERANCE * rms1, 0.01), 4) if tracks else None
    else:
        out["convergence_s"] = None
    out["smoothness"] = _round(_rms(d2), 7)
    out["step_us"] = None
    out["diverged_at_s"] = trace.diverged_at
    return out


# ---------------------------------------------------------------------------- cost
class NumpySmo:
    """The SMO's ``new`` policy with numpy arrays (fhat constant): only to compare the cost with floats."""

    name = "numpy_smo"

    def __init__(self, params: SmoParams) -> None:
        ch = params.channels
        self.k1 = np.array([c.k_position for c in ch])
        self.k2 = np.array([c.k_rate for c in ch])
        self.phi = np.array([c.phi for c in ch])
        self.fhat = np.array([c.f_hat for c in ch])
        self.angle = np.array(params.angle_channels)
        self.max_gap = params.max_update_gap_s
        self.reset()

    def reset(self, positions: tuple[float, ...] | None = None) -> None:
        n = len(self.k1)
        self.x = np.array(positions, dtype=float) if positions is not None else np.zeros(n)
        self.v = np.zeros(n)
        self.last = np.full(n, NEG_INF)

    def shift_position(self, channel: int, delta: float) -> None:
        self.x[channel] += delta

    def step(self, t: float, dt: float, m: Measurement) -> ObserverEstimate:
        y, ty = np.array(m.values), np.array(m.times)
        self.x = self.x + self.v * dt
        self.v = self.v + self.fhat * dt
        s = self.x - y
        s = np.where(self.angle, np.mod(s + np.pi, 2 * np.pi) - np.pi, s)
        fresh = ty > self.last
        first = self.last == NEG_INF
        gap = np.where(first, dt, np.minimum(ty - np.where(first, 0.0, self.last), self.max_gap)) * fresh
        sw = np.clip(s / self.phi, -1.0, 1.0)
        self.x = self.x - self.k1 * sw * gap
        self.v = self.v - self.k2 * sw * gap
        self.last = np.where(fresh, ty, self.last)
        self.x = np.where(self.angle, np.mod(self.x + np.pi, 2 * np.pi) - np.pi, self.x)
        return ObserverEstimate(t, tuple(self.x.tolist()), tuple(self.v.tolist()), tuple(s.tolist()))


class NumpySto(NumpySmo):
    """The STO's derived reading, ``new`` policy, with numpy arrays: only to compare the cost with floats."""

    name = "numpy_sto"

    def __init__(self, params: StoParams) -> None:
        ch = params.channels
        self.ch = ch
        self.k1 = np.array([c.k_position for c in ch])
        self.ksw = np.array([c.k_switch for c in ch])
        self.gamma = np.array([c.learning_rate for c in ch])
        self.u = np.array([c.u_bound for c in ch])
        self.phi = np.array([c.phi for c in ch])
        self.fhat = np.array([c.f_hat for c in ch])
        self.m = ch[0].rules
        self.center = np.array([c.rule_center for c in ch])
        self.span = np.array([c.rule_span for c in ch])
        self.on_rate = np.array([c.rule_input == "rate" for c in ch])
        self.angle = np.array(params.angle_channels)
        self.max_gap = params.max_update_gap_s
        self.rows = np.arange(len(ch))
        self.reset()

    def reset(self, positions: tuple[float, ...] | None = None) -> None:
        super().reset(positions)
        self.r = np.zeros((len(self.k1), self.m))

    def _firing(self) -> tuple[np.ndarray, np.ndarray]:
        z = np.clip((np.where(self.on_rate, self.v, self.x) - self.center) / self.span, -1.0, 1.0)
        u = (z + 1.0) * 0.5 * (self.m - 1)
        i = np.minimum(u.astype(int), self.m - 2)
        return i, u - i

    def step(self, t: float, dt: float, m: Measurement) -> ObserverEstimate:
        y, ty = np.array(m.values), np.array(m.times)
        i, f = self._firing()
        learned = self.r[self.rows, i] * (1.0 - f) + self.r[self.rows, i + 1] * f
        self.x = self.x + self.v * dt
        self.v = self.v + (self.fhat + learned) * dt
        s = self.x - y
        s = np.where(self.angle, np.mod(s + np.pi, 2 * np.pi) - np.pi, s)
        fresh = ty > self.last
        first = self.last == NEG_INF
        gap = np.where(first, dt, np.minimum(ty - np.where(first, 0.0, self.last), self.max_gap)) * fresh
        sw = np.clip(s / self.phi, -1.0, 1.0)
        self.x = self.x - self.k1 * sw * gap
        i, f = self._firing()
        xi2 = (1.0 - f) ** 2 + f * f
        self.v = self.v - self.ksw * xi2 * sw * gap
        step = self.gamma * gap * sw
        self.r[self.rows, i] = np.clip(self.r[self.rows, i] - step * (1.0 - f), -self.u, self.u)
        self.r[self.rows, i + 1] = np.clip(self.r[self.rows, i + 1] - step * f, -self.u, self.u)
        self.last = np.where(fresh, ty, self.last)
        self.x = np.where(self.angle, np.mod(self.x + np.pi, 2 * np.pi) - np.pi, self.x)
        return ObserverEstimate(t, tuple(self.x.tolist()), tuple(self.v.tolist()), tuple(s.tolist()))


def step_costs_us(factories: dict[str, Factory], steps: list[tuple[float, float, Measurement]],
                  start: tuple[float, ...], repeat: int = 9) -> dict[str, float | None]:
    """Median over ``repeat`` timed passes (timeit, one pass = every step once) of the mean cost of one
    ``step``, in microseconds; the passes go round the estimators in turn, so a change of the machine's
    load hits them all alike.  None for an estimator that raises on the steps."""
    instances = {name: f() for name, f in factories.items()}
    times: dict[str, list[float] | None] = {name: [] for name in instances}

    def one_pass(est: Any) -> Callable[[], None]:
        def run() -> None:
            est.reset(start)
            for t, dt, m in steps:
                est.step(t, dt, m)
        return run

    for _ in range(repeat):
        for name, est in instances.items():
            if times[name] is None:
                continue
            try:
                times[name].append(timeit.timeit(one_pass(est), number=1))  # type: ignore[union-attr]
            except (ArithmeticError, ValueError):
                times[name] = None
    return {name: None if ts is None else statistics.median(ts) / len(steps) * 1e6 for name, ts in times.items()}


def boat_costs(ticks: list[Tick], factories: dict[str, Factory], cfg: SimConfig, n: int = 3000) -> dict[str, float | None]:
    """Cost of one step of each estimator on the last ``n`` recorded ticks (N = 3), and of the numpy variants."""
    steps = [(tk.t, tk.dt, tk.meas) for tk in ticks if tk.meas is not None][-n:]
    start = steps[0][2].values
    smo_cfg = cfg.observers.smo
    smo_p = SmoParams((smo_cfg.xy, smo_cfg.xy, smo_cfg.psi), (False, False, True))
    sto_p = factories["sto"]().params
    timed = dict(factories)
    timed["numpy_smo"] = lambda: NumpySmo(smo_p)
    timed["numpy_sto"] = lambda: NumpySto(sto_p)
    return {k: _round(v, 2) for k, v in step_costs_us(timed, steps, start).items()}


# ---------------------------------------------------------------------------- report
BOAT_COLUMNS = (
    ("x_rmse_m", "X rms", 2), ("x_peak_m", "X pk", 2), ("y_rmse_m", "Y rms", 2), ("y_peak_m", "Y pk", 2),
    ("heading_rmse_deg", "psi rms", 2), ("psi_peak_deg", "psi pk", 2),
    ("vx_rmse_mps", "X' rms", 3), ("vx_peak_mps", "X' pk", 2), ("vy_rmse_mps", "Y' rms", 3),
    ("vy_peak_mps", "Y' pk", 2), ("yaw_rate_rmse_dps", "r rms", 2), ("yaw_rate_peak_dps", "r pk", 1),
    ("velocity_rmse_mps", "V rms", 3), ("velocity_peak_mps", "V pk", 2), ("convergence_s", "conv s", 1),
    ("smoothness", "smooth", 4), ("spike_response_mps", "spike", 2), ("step_us", "us", 1),
)
LINK_COLUMNS = (
    ("q1_rmse", "q1 rms", 6), ("q1_peak", "q1 pk", 5), ("q2_rmse", "q2 rms", 6), ("q3_rmse", "q3 rms", 6),
    ("q4_rmse", "q4 rms", 6), ("q1_rate_rmse", "q1' rms", 4), ("q1_rate_peak", "q1' pk", 3),
    ("q2_rate_rmse", "q2' rms", 4), ("q2_rate_peak", "q2' pk", 3), ("q3_rate_rmse", "q3' rms", 4),
    ("q4_rate_rmse", "q4' rms", 5), ("convergence_s", "conv s", 3), ("smoothness", "smooth", 6),
    ("step_us", "us", 1),
)


def _mean_over_seeds(per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean of each metric over the seeds (peaks: the largest); None when any seed has none."""
    out: dict[str, Any] = {}
    for key in per_seed[0]:
        vals = [r[key] for r in per_seed]
        if key == "diverged_at_s":
            out[key] = next((v for v in vals if v is not None), None)
        elif any(v is None for v in vals):
            out[key] = None
        elif "peak" in key:
            out[key] = max(vals)
        else:
            out[key] = round(statistics.fmean(vals), 6)
    return out


def format_table(results: dict[str, dict[str, Any]], columns: tuple[tuple[str, str, int], ...]) -> str:
    width = max(len(n) for n in results) + 1
    lines = [f"{'':{width}}" + "".join(f"{label:>9}" for _, label, _ in columns)]
    for name, r in results.items():
        cells = []
        for key, _, nd in columns:
            v = r.get(key)
            cells.append(f"{'-':>9}" if v is None else f"{v:>9.{nd}f}")
        note = f"  diverged at {r['diverged_at_s']:.2f} s" if r.get("diverged_at_s") is not None else ""
        lines.append(f"{name:{width}}" + "".join(cells) + note)
    return "\n".join(lines)


def run_boat(scenarios: list[str], seeds: list[int], duration_s: float | None, cost: bool,
             base: Path | None = None, log: Callable[[str], None] = print) -> dict[str, Any]:
    out: dict[str, Any] = {"plant": "boat", "seeds": seeds, "scenarios": {}}
    for scenario in scenarios:
        per_est: dict[str, list[dict[str, Any]]] = {}
        costs: dict[str, float | None] = {}
        for seed in seeds:
            ticks, cfg = record_boat_run(scenario, seed, duration_s, base)
            factories = boat_estimators(cfg)
            clean, n_spikes = despiked(ticks) if scenario == "spikes" else (ticks, 0)
            for name, f in factories.items():
                r = score_boat(ticks, replay_boat(ticks, f), replay_boat(ticks, f, COLD_START_S))
                if n_spikes:
                    r["spike_response_mps"] = _round(spike_response(ticks, clean, f))
                per_est.setdefault(name, []).append(r)
            if cost and not costs:
                costs = boat_costs(ticks, factories, cfg)
        table = {name: _mean_over_seeds(rs) for name, rs in per_est.items()}
        for name, us in costs.items():
            table.setdefault(name, {})["step_us"] = us
        out["scenarios"][scenario] = table
        log(f"\nscenario {scenario} (seeds {', '.join(map(str, seeds))}; X, Y m, psi deg, rates m/s, deg/s)")
        log(format_table({k: v for k, v in table.items() if "velocity_rmse_mps" in v}, BOAT_COLUMNS))
        if costs:
            log("step cost (us, N = 3): " + ", ".join(f"{k} {v}" for k, v in costs.items()))
    return out


def run_link(scenarios: list[str], seeds: list[int], cost: bool, duration_s: float | None = None,
             log: Callable[[str], None] = print, preset_path: Path | None = None) -> dict[str, Any]:
    """The link's table; ``preset_path``: the observers' preset (default ``link_tables_3_2_3_3.toml``)."""
    preset = load_link_preset() if preset_path is None else load_link_preset(preset_path)
    params = flexible_link.LinkParams()
    out: dict[str, Any] = {"plant": "link", "seeds": seeds, "scenarios": {}}
    for scenario in scenarios:
        per_est: dict[str, list[dict[str, Any]]] = {}
        costs: dict[str, float | None] = {}
        factories = link_estimators(preset)
        for seed in seeds:
            run = flexible_link.simulate(params, scenario, seed, duration_s)  # type: ignore[arg-type]
            for name, f in factories.items():
                per_est.setdefault(name, []).append(score_link(run, replay_link(run, f), replay_link(run, f, warm=True)))
            if cost and not costs:
                n = min(3000, len(run.t))
                steps = [(float(run.t[k]), float(run.t[1] - run.t[0]),
                          Measurement(tuple(run.q_measured[k].tolist()), (float(run.t[k]),) * 4)) for k in range(n)]
                costs = {k: _round(v, 2) for k, v in step_costs_us(factories, steps, (0.0,) * 4).items()}
        table = {name: _mean_over_seeds(rs) for name, rs in per_est.items()}
        for name, us in costs.items():
            table[name]["step_us"] = us
        out["scenarios"][scenario] = table
        log(f"\nlink scenario {scenario} (seeds {', '.join(map(str, seeds))}; q in Phi's units, q' per s)")
        log(format_table(table, LINK_COLUMNS))
    return out


# ------------------------------------------------------------------------------- CLI
def configure_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("--plant", choices=("boat", "link"), default="boat")
    p.add_argument("--scenario", default="all",
                   help=f"boat: {'|'.join(BOAT_SCENARIOS)}|all; link: {'|'.join(LINK_SCENARIOS)}|all")
    p.add_argument("--seeds", type=int, default=3, metavar="N", help="seeds 1..N (default 3)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="end the runs after S simulated seconds (default: the mission, as hil sim; link: 3 s free, "
                        "the whole maneuver)")
    p.add_argument("--config", type=Path, default=None,
                   help="boat: the base config (default configs/default.toml); link: the observers' preset "
                        "(default configs/observers/link_tables_3_2_3_3.toml)")
    p.add_argument("--no-cost", action="store_true", help="skip the per-step cost measurement")


def run(args: argparse.Namespace) -> int:
    names = BOAT_SCENARIOS if args.plant == "boat" else LINK_SCENARIOS
    scenarios = list(names) if args.scenario == "all" else [args.scenario]
    if any(s not in names for s in scenarios):
        print(f"hil: --scenario for the {args.plant}: one of {', '.join(names)}, all; got {args.scenario!r}",
              file=sys.stderr)
        return 2
    if args.seeds < 1:
        print("hil: --seeds must be at least 1", file=sys.stderr)
        return 2
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0.0):
        print(f"hil: --duration must be a positive number of seconds, got {args.duration}", file=sys.stderr)
        return 2
    if args.plant == "link" and args.duration is not None and args.duration <= LINK_SCORE_FROM_S:
        print(f"hil: --duration for the link must exceed {LINK_SCORE_FROM_S} s (the errors are scored from there on)",
              file=sys.stderr)
        return 2
    seeds = list(range(1, args.seeds + 1))
    if args.plant == "boat":
        result = run_boat(scenarios, seeds, args.duration, not args.no_cost, args.config)
    else:
        if args.config is not None:
            try:
                load_link_preset(args.config)
            except ConfigError as exc:
                print(f"hil: --config for the link (the observers' preset): {exc}", file=sys.stderr)
                return 2
        result = run_link(scenarios, seeds, not args.no_cost, args.duration, preset_path=args.config)
    if args.json is not None:
        args.json.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.bench.observers", description=__doc__.splitlines()[0])
    configure_parser(ap)
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    from hil.bench.publish import run_published

    raise SystemExit(run_published("observers", main))
