"""Chapter 4 reproduced: the boat's initial heading (Fig. 4-1) and the STO against the SMO (Sec. 4.4).

Mastory, C. G., "Theoretical and experimental validation of nonlinear robust observers" (PhD
dissertation, Wayne State University, 2014), Chapter 4.  ``reproduce(out_dir)`` runs the chapter on
the simulated boat, writes the figures (``fig_4_NN*.png``, the dissertation's quantities and axes)
into ``out_dir`` and returns the claims (``hil.reproduce.claims``), each with the dissertation's
number, the project's and a status that follows from them by the rule written in its ``reason``.

The runs:

* Fig. 4-1 (Sec. 4.1.1): ``hil.bench.initial_heading.leg_error_deg``, the boat from rest at each of
  the dissertation's three headings (117.34, -126.57, 142 deg w.r.t. east), sea state 2, through the
  bias window and the 10 s straight leg; the total-least-squares fit of the fixes against the true
  heading at the leg's start.  Seeds 1..10 (``quick``: 1..3).
* Sec. 4.4 (Figs. 4-6..4-11): ``hil.bench.observers.record_boat_run``, the lockstep default mission
  (sea state 2) with the default sensor noise (``noisy``) and with GPS multipath spikes at 20x the
  default rate (``spikes``), seeds 1..3 (``quick``: ``OBS_QUICK``, one seed per scenario).  Every
  estimator is replayed on what the core's SMO received (``replay_boat``) and scored against the
  truth (``score_boat``); the spikes' own effect is ``spike_response`` (the same recording with the
  spike fixes taken out).  Two pairs of observers, both with fhat = 0 as the dissertation: the
  dissertation's Tables 4-2 / 4-3 (``configs/observers/sto_table_4_2.toml``, ``smo_table_4_3.toml``)
  and the project's tuned presets (``sto_tuned.toml`` and the configured SMO's gains).

``sensitivity`` runs the choices the dissertation leaves out (the STO's F for X, Y; the observer's
rate for Table 4-3; the sea state and the leg's speed for Fig. 4-1) and says how the numbers move.
"""

from __future__ import annotations

import math
import statistics
import textwrap
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from hil.bench import observers as bo
from hil.bench.initial_heading import FIG_4_1_HEADINGS_DEG, leg_error_deg
from hil.reproduce.claims import ChapterResult, Claim, FigureRef, Status
from hil.sim.config import load_config
from observers.smo import SlidingModeObserver, SmoParams
from observers.sto import boat_sto

CHAPTER = 4
SEA_STATE = 2
HEADING_SEEDS, HEADING_SEEDS_QUICK = tuple(range(1, 11)), (1, 2, 3)
OBS_SEEDS = (1, 2, 3)
# quick (the tests): per scenario one seed and its length (None: the whole mission).  The noisy run is seed 2's
# whole mission: the STO's convergence is judged over the mission's later turns too (docs/chapter4.md); the
# spikes rows need only seed 1's first 120 s.
OBS_QUICK = {"noisy": (2, None), "spikes": (1, 120.0)}  # the quick runs: the leg, the cold start at 60 s and the first turns of the mission
SCENARIOS = ("noisy", "spikes")
PAIRS = {"tables": ("sto_table_4_2", "smo_table_4_3"), "tuned": ("sto", "smo")}
PAIR_TEXT = {"tables": "Tables 4-2 / 4-3", "tuned": "the tuned presets"}
# The rules (stated in each claim's reason):
HEADING_TOL_DEG = 2.0  # "accurately estimate the initial boat orientation": |estimate - truth| <= 2 deg
ACCURACY_FACTOR = 1.5  # "high accuracy": RMSE against the truth <= 1.5 x the measurement's own RMSE
BASELINE_FACTOR = 1.5  # the target: velocity RMSE within 1.5 x the best baseline's
CONVERGED_S = 10.0  # "rapidly converging": a cold start at 60 s agrees with the running copy within 10 s
TRACKS_MPS = bo.COLD_ERROR_BOUND  # an estimator with a larger velocity RMSE tracks nothing (hil.bench.observers)
IMMUNE_FACTOR = 0.5  # "totally immune" (Figs. 4-10a, b): the STO's spike response <= half the SMO's
LAG_MAX_S = 0.1  # "a very slight phase lag" (Fig. 4-11): 0 <= lag <= 0.1 s (one GPS fix interval)
POSITIONS_ONLY = ("kf", "alpha_beta", "levant", "finite_difference")
GENTLE_F = (0.25, 0.5, 1.0, 2.0)  # the STO's F for X, Y in the sensitivity runs (the tuned preset: 1.0)


# ------------------------------------------------------------------------------ runs
@dataclass
class BoatRun:
    """One recording (scenario, seed): its scores per estimator, and the traces kept for the figures."""

    scenario: str
    seed: int
    duration_s: float | None
    ticks: list[bo.Tick]
    scores: dict[str, dict[str, Any]]
    measurement: dict[str, float]  # the fixes' and the heading measurement's own RMSE against the truth
    lag_s: dict[str, float | None]
    traces: dict[str, bo.Trace] = field(default_factory=dict)
    spike_response: dict[str, float | None] = field(default_factory=dict)
    clean: list[bo.Tick] | None = None


@dataclass
class Runs:
    quick: bool
    legs: list[dict[str, Any]]  # leg_error_deg rows (seed 1's with the fixes)
    boat: dict[tuple[str, int], BoatRun]
    elapsed_s: dict[str, float] = field(default_factory=dict)

    def runs_of(self, scenario: str) -> list[BoatRun]:
        return [r for (sc, _), r in sorted(self.boat.items()) if sc == scenario]

    def first(self, scenario: str) -> BoatRun:
        """The run whose traces are kept (the figures, the sensitivity runs)."""
        return self.runs_of(scenario)[0]


def seeds_text(rs: list[BoatRun]) -> str:
    seeds = ", ".join(str(r.seed) for r in rs)
    d = rs[0].duration_s
    return f"seed{'s' if len(rs) > 1 else ''} {seeds}" + (f", first {d:g} s" if d is not None else "")


def measurement_errors(ticks: list[bo.Tick]) -> dict[str, float]:
    """RMSE against the truth of the fixes the core took (X, Y at the tick each arrived, m) and of the heading
    measurement psi (the integrated gyro with its aiding, deg), on the ticks ``score_boat`` scores."""
    ex, ey, epsi = [], [], []
    last = bo.NEG_INF
    for tk in ticks:
        m = tk.meas
        if m is None:
            continue
        if m.times[0] > last:
            last = m.times[0]
            if tk.score_xy:
                ex.append(m.values[0] - tk.truth[0])
                ey.append(m.values[1] - tk.truth[1])
        if tk.score_psi:
            epsi.append(math.remainder(m.values[2] - tk.truth[2], math.tau))
    rms = lambda a: float(np.sqrt(np.mean(np.square(a))))  # noqa: E731
    return {"x_m": rms(ex), "y_m": rms(ey), "psi_deg": math.degrees(rms(epsi))}


def yaw_rate_lag_s(ticks: list[bo.Tick], trace: bo.Trace, max_lag_s: float = 1.0) -> float | None:
    """The delay of the estimated psi' behind the true psi' (s, > 0: behind) maximising their correlation
    over the ticks where psi is scored (Fig. 4-11); None when the estimate has no psi'."""
    sel = np.array([tk.score_psi for tk in ticks])
    est = trace.rates[sel, 2]
    true = np.array([tk.truth[5] for tk in ticks])[sel]
    if not np.all(np.isfinite(est)) or len(est) < 10:
        return None
    dt = float(ticks[1].t - ticks[0].t)
    n = int(round(max_lag_s / dt))
    est, true = est - est.mean(), true - true.mean()

    def corr(k: int) -> float:
        a, b = (est[k:], true[: len(true) - k]) if k >= 0 else (est[:k], true[-k:])
        return float((a * b).sum() / math.sqrt(float((a * a).sum()) * float((b * b).sum())))  # (no BLAS: its threads)

    best = max(range(-n, n + 1), key=corr)
    return round(best * dt, 4)


KEPT = ("sto", "smo", "sto_table_4_2", "smo_table_4_3")


def record(scenario: str, seed: int, duration_s: float | None, keep: bool) -> BoatRun:
    ticks, cfg = bo.record_boat_run(scenario, seed, duration_s)
    factories = bo.boat_estimators(cfg)
    clean = bo.despiked(ticks)[0] if scenario == "spikes" else None
    run = BoatRun(scenario, seed, duration_s, ticks, {}, measurement_errors(ticks), {}, clean=clean if keep else None)
    # the spikes scenario gives the spike rows only: the four observers, no cold starts
    names = KEPT if clean is not None else (*KEPT, "receiver", *POSITIONS_ONLY)
    for name in names:
        f = factories[name]
        tr = bo.replay_boat(ticks, f)
        cold = bo.replay_boat(ticks, f, bo.COLD_START_S) if name in KEPT and clean is None else None
        run.scores[name] = bo.score_boat(ticks, tr, cold)
        if name in KEPT:
            run.lag_s[name] = yaw_rate_lag_s(ticks, tr)
            if keep:
                run.traces[name] = tr
            if clean is not None:
                run.spike_response[name] = bo.spike_response(ticks, clean, f)
    if not keep:
        run.ticks = []
    return run


def run_all(quick: bool = False) -> Runs:
    clock: dict[str, float] = {}
    t0 = time.perf_counter()
    cfg = load_config()
    legs = [leg_error_deg(cfg, h, s, SEA_STATE, with_fixes=(s == 1))
            for h in FIG_4_1_HEADINGS_DEG for s in (HEADING_SEEDS_QUICK if quick else HEADING_SEEDS)]
    clock["Fig. 4-1 legs"] = time.perf_counter() - t0
    boat: dict[tuple[str, int], BoatRun] = {}
    for scenario in SCENARIOS:
        t0 = time.perf_counter()
        plan = [OBS_QUICK[scenario]] if quick else [(seed, None) for seed in OBS_SEEDS]
        for k, (seed, duration) in enumerate(plan):
            boat[(scenario, seed)] = record(scenario, seed, duration, keep=(k == 0))
        clock[f"{scenario} runs"] = time.perf_counter() - t0
    return Runs(quick, legs, boat, clock)


# --------------------------------------------------------------------------- claims
def _sig(x: float | None, digits: int = 4) -> float | None:
    return None if x is None else float(f"{x:.{digits}g}")


def _ok(cond: bool) -> Status:
    return "reproduced" if cond else "not reproduced"


def _worst(values: list[float | None]) -> float | None:
    """The largest (None if any is None: that run has no number)."""
    return None if any(v is None for v in values) else max(values)  # type: ignore[type-var]


def _mean(values: list[float | None]) -> float | None:
    return None if any(v is None for v in values) else statistics.fmean(values)  # type: ignore[arg-type]


def claims(runs: Runs) -> list[Claim]:
    out: list[Claim] = []

    def add(cid: str, fig: str, text: str, diss: object, proj: object, status: Status, reason: str) -> None:
        out.append(Claim(cid, CHAPTER, fig, text, diss, proj, status, reason))  # type: ignore[arg-type]

    # -- Fig. 4-1: the initial heading from the least-squares line of the leg's fixes
    for h in FIG_4_1_HEADINGS_DEG:
        r = next(x for x in runs.legs if x["heading_deg"] == h and x["seed"] == 1)
        err = r["error_deg"]
        tag = f"{h:g}".replace("-", "minus_").replace(".", "_")
        add(f"ch4.fig41.heading_{tag}", "Fig. 4-1, Sec. 4.1.1",
            f"the least-squares line of the 10 s leg's fixes gives the initial heading (boat started at {h:g} deg "
            "w.r.t. east, sea state 2, seed 1)", h, None if r["estimated_deg"] is None else round(r["estimated_deg"], 2),
            _ok(err is not None and abs(err) <= HEADING_TOL_DEG),
            f"the project's estimate (deg); the truth at the leg's start is {r['true_deg']:.2f} deg, error "
            f"{'none' if err is None else f'{err:+.2f}'} deg; 'accurately' (no number): reproduced when "
            f"|error| <= {HEADING_TOL_DEG:g} deg")
    errs = [x["error_deg"] for x in runs.legs]
    worst = None if any(e is None for e in errs) else max(abs(e) for e in errs)
    n_in = sum(1 for e in errs if e is not None and abs(e) <= HEADING_TOL_DEG)
    hs = sorted({x["seed"] for x in runs.legs})
    add("ch4.fig41.every_seed", "Fig. 4-1, Sec. 4.1.1",
        "the initial heading is accurate on every leg (the three headings, sea state 2, over seeds)", "accurate (no number)",
        None if worst is None else round(worst, 2), _ok(worst is not None and worst <= HEADING_TOL_DEG),
        f"the worst |error| (deg) over seeds {hs[0]}..{hs[-1]} x 3 headings ({n_in} of {len(errs)} within "
        f"{HEADING_TOL_DEG:g} deg); reproduced when <= {HEADING_TOL_DEG:g}; the fixes give the course over ground, and "
        "sea state 2's 0.1 m/s current across the 3 m/s leg sets the boat off its heading by up to 1.9 deg")

    # -- Tables 4-2 / 4-3 as the presets hold them (Eqs. 4-24, 4-25, 4-28)
    cfg = load_config(bo.PRESETS / "smo_table_4_3.toml")
    smo_xy = cfg.observers.smo.xy
    add("ch4.table43.gains", "Table 4-3, Eqs. 4-24, 4-28",
        "Table 4-3 gives the SMO K_i = eta + |x~|_ub = 0.11 and K_{i+3} = F K_i / |x~|_desired = 33", [0.11, 33.0],
        [_sig(smo_xy.k_position), _sig(smo_xy.k_rate)],
        _ok(math.isclose(smo_xy.k_position, 0.11, rel_tol=1e-9) and math.isclose(smo_xy.k_rate, 33.0, rel_tol=1e-9)),
        "the gains of configs/observers/smo_table_4_3.toml; reproduced when equal to 1e-9")
    sto42 = bo.load_sto_preset(bo.PRESETS / "sto_table_4_2.toml")
    k42 = boat_sto(sto42).params.channels[0].k_position
    add("ch4.table42.gains", "Table 4-2, Eq. 4-24", "Table 4-2 gives the STO K_i = eta + |x~|_ub = 0.00101", 0.00101,
        _sig(k42), _ok(math.isclose(k42, 0.00101, rel_tol=1e-9)),
        "K_i of configs/observers/sto_table_4_2.toml; reproduced when equal to 1e-9 (the rules and rho are not in "
        "Table 4-2: the tuned preset's)")

    noisy = runs.runs_of("noisy")
    spikes = runs.runs_of("spikes")
    seed_text, spike_text = seeds_text(noisy), seeds_text(spikes)
    meas_xy = statistics.fmean([math.hypot(r.measurement["x_m"], r.measurement["y_m"]) / math.sqrt(2) for r in noisy])
    meas_psi = statistics.fmean([r.measurement["psi_deg"] for r in noisy])

    def mean_score(name: str, key: str, rs: list[BoatRun] = noisy) -> float | None:
        return _mean([r.scores[name][key] for r in rs])

    for pair, (sto, smo) in PAIRS.items():
        ptxt = PAIR_TEXT[pair]
        for name, obs in ((sto, "STO"), (smo, "SMO")):
            o = obs.lower()
            xr = _mean([math.hypot(r.scores[name]["x_rmse_m"], r.scores[name]["y_rmse_m"]) / math.sqrt(2)
                        for r in noisy])
            add(f"ch4.{pair}.{o}_xy", "Figs. 4-6, 4-7",
                f"the {obs} ({ptxt}, fhat = 0) estimates X and Y with high accuracy", "high accuracy (no number)",
                _sig(None if xr is None else xr / meas_xy), _ok(xr is not None and xr <= ACCURACY_FACTOR * meas_xy),
                f"RMS of the X, Y errors against the truth over the fixes' own ({xr:.3g} m vs {meas_xy:.3g} m; {seed_text}); "
                f"reproduced when <= {ACCURACY_FACTOR}")
            pr = mean_score(name, "heading_rmse_deg")
            add(f"ch4.{pair}.{o}_psi", "Fig. 4-8",
                f"the {obs} ({ptxt}) estimates the yaw angle with high accuracy", "high accuracy (no number)",
                _sig(None if pr is None else pr / meas_psi), _ok(pr is not None and pr <= ACCURACY_FACTOR * meas_psi),
                f"psi RMSE against the truth over the heading measurement's own ({pr:.3g} vs {meas_psi:.3g} deg; "
                f"{seed_text}); reproduced when <= {ACCURACY_FACTOR}")
            convs = [r.scores[name]["convergence_s"] for r in noisy]
            conv = _worst(convs)
            per_seed = ", ".join("none" if c is None else f"{c:g}" for c in convs)
            add(f"ch4.{pair}.{o}_convergence", "Sec. 4.5",
                f"the {obs} ({ptxt}) converges rapidly", "rapidly (no number)", conv,
                _ok(conv is not None and conv <= CONVERGED_S),
                f"s until a copy cold-started at {bo.COLD_START_S:g} s (zero rates) stays within {bo.COLD_TOLERANCE} m/s "
                f"of the running one for good, worst over {seed_text} ({per_seed}; none: the estimator's velocity RMSE "
                f"exceeds {TRACKS_MPS} m/s, it tracks nothing); reproduced when <= {CONVERGED_S:g} s (the "
                "initial-heading leg)" + ("; the STO's copies agree within 6 s, then part at a later turn until the "
                "cold copy's rules have learnt what the running one's learnt before"
                if o == "sto" and pair == "tuned" and conv is not None and conv > CONVERGED_S else ""))
            v = mean_score(name, "velocity_rmse_mps")
            rec = mean_score("receiver", "velocity_rmse_mps")
            assert rec is not None
            add(f"ch4.{pair}.{o}_velocity", "Figs. 4-9, 4-10; Sec. 4.5",
                f"the {obs} ({ptxt}) estimates X', Y' accurately: within {BASELINE_FACTOR}x of the best baseline "
                "(the issue's target)", BASELINE_FACTOR, _sig(None if v is None else v / rec),
                _ok(v is not None and v <= BASELINE_FACTOR * rec),
                f"velocity RMSE over the best baseline's, the receiver's own RMC/VTG Doppler velocity ({v:.3g} vs "
                f"{rec:.3g} m/s; {seed_text}); reproduced when <= {BASELINE_FACTOR}")
            if pair == "tuned":
                best = min(POSITIONS_ONLY, key=lambda b: mean_score(b, "velocity_rmse_mps") or math.inf)
                vb = mean_score(best, "velocity_rmse_mps")
                assert vb is not None and v is not None
                add(f"ch4.tuned.{o}_beats_positions_only", "Figs. 4-9, 4-10",
                    f"the {obs} (tuned) estimates X', Y' better than every estimator that uses the positions only",
                    "better (no number)", _sig(v / vb), _ok(v < vb),
                    f"velocity RMSE over the best positions-only baseline's ({best}: {v:.3g} vs {vb:.3g} m/s; "
                    f"{seed_text}); reproduced when < 1")
            lag = _worst([r.lag_s[name] for r in noisy])
            lo = None if any(r.lag_s[name] is None for r in noisy) else min(r.lag_s[name] for r in noisy)  # type: ignore
            add(f"ch4.{pair}.{o}_yaw_rate_lag", "Fig. 4-11",
                f"the {obs}'s psi' ({ptxt}) follows the true psi' with a very slight phase lag", "very slight (no number)",
                lag, _ok(lag is not None and lo is not None and lo >= 0.0 and lag <= LAG_MAX_S),
                f"the delay (s) of the estimated psi' maximising its correlation with the true psi', the largest over "
                f"{seed_text}; reproduced when 0 <= lag <= {LAG_MAX_S} s")

        # smoother (Figs. 4-8..4-10), less moved by spikes (Figs. 4-9, 4-10a, b)
        vs, vm = mean_score(sto, "velocity_rmse_mps"), mean_score(smo, "velocity_rmse_mps")
        tracks = vs is not None and vm is not None and vs <= TRACKS_MPS and vm <= TRACKS_MPS
        track_text = (f"both must track (velocity RMSE <= {TRACKS_MPS} m/s: STO {vs:.3g}, SMO {vm:.3g} m/s), "
                      "else the smoother of the two is the one that ignores its measurements")
        ss, sm = mean_score(sto, "smoothness"), mean_score(smo, "smoothness")
        assert ss is not None and sm is not None
        add(f"ch4.{pair}.sto_smoother", "Figs. 4-8..4-10, Sec. 4.5",
            f"the STO's X', Y' estimates are smoother than the SMO's ({ptxt})", "smoother (no number)",
            _sig(ss / sm), _ok(tracks and ss < sm),
            f"STO over SMO smoothness (RMS of the tick-to-tick second difference of X', Y': {ss:.3g} vs {sm:.3g} m/s; "
            f"{seed_text}); reproduced when < 1 and {track_text}")
        rs_, rm_ = _mean([r.spike_response[sto] for r in spikes]), _mean([r.spike_response[smo] for r in spikes])
        ratio = None if rs_ is None or rm_ is None else rs_ / rm_
        spike_reason = (f"STO over SMO spike response (peak |v(spiked) - v(spikes taken out)| on the spikes scenario: "
                        f"{rs_ if rs_ is None else f'{rs_:.3g}'} vs {rm_ if rm_ is None else f'{rm_:.3g}'} m/s; {spike_text})")
        add(f"ch4.{pair}.sto_less_moved_by_spikes", "Fig. 4-9, Sec. 4.5",
            f"the SMO is sensitive to spikes in the signal, the STO somewhat immune ({ptxt})", "less moved (no number)",
            _sig(ratio), _ok(tracks and ratio is not None and ratio < 1.0),
            f"{spike_reason}; reproduced when < 1 and {track_text}")
        add(f"ch4.{pair}.sto_immune_to_spikes", "Figs. 4-10a, 4-10b",
            f"the STO is totally immune to the freak spikes the SMO reflects ({ptxt})", IMMUNE_FACTOR,
            _sig(ratio), _ok(tracks and ratio is not None and ratio <= IMMUNE_FACTOR),
            f"{spike_reason}; 'totally immune' (no number): reproduced when <= {IMMUNE_FACTOR} and {track_text}")
        ps, pm = mean_score(sto, "velocity_peak_mps", spikes), mean_score(smo, "velocity_peak_mps", spikes)
        if pair == "tuned":
            assert ps is not None and pm is not None
            add("ch4.tuned.sto_spike_peak_half", "Figs. 4-10a, 4-10b (the issue's target)",
                "on the spikes scenario the STO's peak velocity error is at most half the SMO's", IMMUNE_FACTOR,
                _sig(ps / pm), _ok(ps <= IMMUNE_FACTOR * pm),
                f"STO over SMO peak velocity error over the whole spikes run ({ps:.3g} vs {pm:.3g} m/s; {spike_text}); "
                f"reproduced when <= {IMMUNE_FACTOR}; the peaks come from the maneuvers as much as from the spikes")
    return out


# --------------------------------------------------------------------------- figures
_STYLES = (("#000000", "-"), ("#0072B2", "-"), ("#D55E00", "--"), ("#009E73", ":"), ("#CC79A7", "-."))


def _plot(path: Path, t: np.ndarray, series: list[tuple[np.ndarray, str]], xlabel: str, ylabel: str, title: str,
          max_points: int = 8000, marker_first: bool = False) -> None:
    fig = Figure(figsize=(6.4, 3.6), dpi=110)
    ax = fig.add_subplot()
    step = max(1, len(t) // max_points)
    for k, ((y, label), (colour, ls)) in enumerate(zip(series, _STYLES)):
        if k == 0 and marker_first:
            ax.plot(t[::step], y[::step], ".", color="#999999", markersize=2, label=label)
        else:
            ax.plot(t[::step], y[::step], color=colour, linestyle=ls, linewidth=0.9, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(textwrap.fill(title, 80), fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path)


def _fig_4_1(runs: Runs, path: Path) -> None:
    fig = Figure(figsize=(5.6, 4.6), dpi=110)
    ax = fig.add_subplot()
    for (colour, _), h in zip(_STYLES[1:], FIG_4_1_HEADINGS_DEG):
        r = next(x for x in runs.legs if x["heading_deg"] == h and x["seed"] == 1)
        xy = np.array(r["fixes"])
        if not len(xy):
            continue
        rel = xy - xy[0]
        ax.plot(rel[:, 0], rel[:, 1], ".", color=colour, markersize=3,
                label=f"fixes, start at {h:g} deg")
        if r["fit"] is not None and r["fit"]["heading_deg"] is not None:
            a = math.radians(r["fit"]["heading_deg"])
            u = np.array([math.cos(a), math.sin(a)])
            c = rel.mean(axis=0)  # the line through the fixes' centroid (the fit's own leaves out the slow ones)
            along = (rel - c) @ u
            ends = np.array([c + along.min() * u, c + along.max() * u])
            ax.plot(ends[:, 0], ends[:, 1], "-", color=colour, linewidth=1.0,
                    label=f"least-squares line: {r['fit']['heading_deg']:.2f} deg")
    ax.set_xlabel("relative X (m, east)")
    ax.set_ylabel("relative Y (m, north)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title("Fig. 4-1: initial heading orientations from the least-squares line (sea state 2, seed 1)", fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6, loc="best")
    fig.tight_layout()
    fig.savefig(path)


def figures(runs: Runs, out_dir: Path) -> list[FigureRef]:
    out_dir.mkdir(parents=True, exist_ok=True)
    refs = [FigureRef("Fig. 4-1", "fig_4_1.png", "the leg's fixes relative to the start and the least-squares lines")]
    _fig_4_1(runs, out_dir / "fig_4_1.png")
    noisy, spk = runs.first("noisy"), runs.first("spikes")
    for pair, (sto, smo) in PAIRS.items():
        ptxt = PAIR_TEXT[pair]
        suffix = "" if pair == "tables" else "_tuned"
        for num, run, window in (("6", noisy, None), ("7", noisy, None), ("8", noisy, None), ("9", spk, None),
                                 ("10a", spk, None), ("10b", spk, "spike"), ("11", noisy, None)):
            tk = run.ticks
            t = np.array([k.t for k in tk])
            truth = np.array([k.truth for k in tk])
            meas = np.array([k.meas.values if k.meas is not None else (np.nan,) * 3 for k in tk])
            ts, tm = run.traces[sto], run.traces[smo]
            sel = np.array([k.score_xy for k in tk])
            if num in ("8", "11"):
                sel = np.array([k.score_psi for k in tk])
            if window == "spike":
                clean = run.clean
                assert clean is not None
                ref = bo.replay_boat(clean, bo.boat_estimators(load_config(bo.PRESETS / "bench_spikes.toml"))[smo])
                d = np.hypot(tm.rates[:, 0] - ref.rates[:, 0], tm.rates[:, 1] - ref.rates[:, 1])
                d = np.where(sel & np.isfinite(d), d, 0.0)
                centre = t[int(np.argmax(d))]
                sel = sel & (np.abs(t - centre) <= 5.0)
            if num in ("6", "7"):
                i = 0 if num == "6" else 1
                name = "X" if i == 0 else "Y"
                series = [(meas[:, i], f"{name} measured (GPS)"), (ts.positions[:, i], f"{name} STO"),
                          (tm.positions[:, i], f"{name} SMO")]
                ylabel, what = f"{name} (m)", f"measured and estimated {name}-coordinate of the boat"
            elif num == "8":
                series = [(meas[:, 2], "psi integrated (gyro)"), (ts.positions[:, 2], "psi STO"),
                          (tm.positions[:, 2], "psi SMO")]  # radians here, unwrapped and in degrees below
                ylabel, what = "psi (deg)", "integrated and estimated yaw angle"
            elif num == "11":
                series = [(np.degrees(truth[:, 5]), "psi' actual (simulated)"), (np.degrees(ts.rates[:, 2]), "psi' STO"),
                          (np.degrees(tm.rates[:, 2]), "psi' SMO")]
                ylabel, what = "dpsi/dt (deg/s)", "time rate of change of the yaw angle"
            else:
                i = 0 if num == "9" else 1
                name = "x" if i == 0 else "y"
                series = [(truth[:, 3 + i], f"{name}' actual (simulated)"), (ts.rates[:, i], f"{name}' STO"),
                          (tm.rates[:, i], f"{name}' SMO")]
                ylabel = f"d{name}/dt (m/s)"
                what = f"{name}' velocity component of the boat, GPS spikes at 20x the default rate" + (
                    ", 10 s around the SMO's largest spike response" if window else "")
            picked = [(np.degrees(np.unwrap(y[sel])) if num == "8" else y[sel], lab) for y, lab in series]
            _plot(out_dir / f"fig_4_{num}{suffix}.png", t[sel], picked, "Time (s)", ylabel,
                  f"Fig. 4-{num}: {what} ({ptxt}, fhat = 0, sea state 2, seed {run.seed})", marker_first=num in ("6", "7"))
            refs.append(FigureRef(f"Fig. 4-{num}" + (" (tuned)" if suffix else ""), f"fig_4_{num}{suffix}.png",
                                  f"{what} ({ptxt})"))
    return refs


# ------------------------------------------------------------------------ sensitivity
def sensitivity(runs: Runs) -> list[str]:
    """How the numbers move with the choices the dissertation leaves out (seed 1's recordings; new leg runs)."""
    notes: list[str] = []
    noisy, spk = runs.first("noisy"), runs.first("spikes")
    assert spk.clean is not None
    cfg = load_config()
    sto_cfg = bo.load_sto_preset(bo.PRESETS / "sto_tuned.toml")
    smo = bo.boat_estimators(cfg)["smo"]
    smo_n = bo.score_boat(noisy.ticks, bo.replay_boat(noisy.ticks, smo), None)
    parts = []
    for f in GENTLE_F:
        c = replace(sto_cfg, xy=replace(sto_cfg.xy, model_error_bound=f))

        def fac(c: Any = c) -> Any:
            return boat_sto(c)

        s = bo.score_boat(noisy.ticks, bo.replay_boat(noisy.ticks, fac), None)
        sr = bo.spike_response(spk.ticks, spk.clean, fac)
        parts.append(f"F = {f:g}: velocity RMSE {s['velocity_rmse_mps']:.3f} m/s, smoothness {s['smoothness']:.4f}, "
                     f"spike response {sr if sr is None else f'{sr:.2f}'} m/s")
    smo_sr = bo.spike_response(spk.ticks, spk.clean, smo)
    notes.append("the tuned STO's F for X, Y (m/s^2; the tuned preset 1.0, Table 4-2's 1e-4 tracks nothing), "
                 f"noisy seed {noisy.seed}, spikes seed {spk.seed}: "
                 + "; ".join(parts) + f" (the tuned SMO: {smo_n['velocity_rmse_mps']:.3f} m/s, smoothness "
                 f"{smo_n['smoothness']:.4f}, spike response {smo_sr if smo_sr is None else f'{smo_sr:.2f}'} m/s)")
    t43 = load_config(bo.PRESETS / "smo_table_4_3.toml").observers.smo
    parts = []
    for policy, sub in (("new", 1), ("hold", 10), ("new", 10)):
        def fac43(policy: str = policy, sub: int = sub) -> SlidingModeObserver:
            return SlidingModeObserver(SmoParams((t43.xy, t43.xy, t43.psi), (False, False, True), policy, sub,  # type: ignore[arg-type]
                                                 t43.max_update_gap_s))
        s = bo.score_boat(noisy.ticks, bo.replay_boat(noisy.ticks, fac43), None)
        d = s["diverged_at_s"]
        parts.append(f"{policy}, {100 * sub} Hz: " + (f"diverged at {d:.1f} s" if d is not None else
                                                      f"velocity RMSE {s['velocity_rmse_mps']:.2f} m/s, X RMSE "
                                                      f"{s['x_rmse_m']:.2f} m"))
    notes.append("Table 4-3's SMO at the observer rates the dissertation does not give (the dSPACE loop), "
                 f"noisy seed {noisy.seed}: "
                 + "; ".join(parts))
    if not runs.quick:
        legs = []
        for sea in (0, 1, 3):
            e = [leg_error_deg(cfg, h, 1, sea)["error_deg"] for h in FIG_4_1_HEADINGS_DEG]
            legs.append(f"sea state {sea}: " + ", ".join("none" if x is None else f"{x:+.2f}" for x in e))
        for speed in (2.0, 4.0):
            c2 = replace(cfg, supervisor=replace(cfg.supervisor, initial_heading_speed_mps=speed))
            e = [leg_error_deg(c2, h, 1, SEA_STATE)["error_deg"] for h in FIG_4_1_HEADINGS_DEG]
            legs.append(f"leg at {speed:g} m/s (sea state 2): " + ", ".join("none" if x is None else f"{x:+.2f}" for x in e))
        notes.append("Fig. 4-1's error (deg) at the three headings, seed 1, with what the dissertation does not give "
                     "(the sea state and the leg's speed; the run above: sea state 2, 3 m/s): " + "; ".join(legs))
    return notes


CHOICES = (
    "Fig. 4-1: the boat starts at rest at each heading, sea state 2 (0.1 m/s current), seed 1 for the rows, "
    "the leg at 3 m/s for 10 s (the dissertation's duration; its speed is not given); the truth is the simulated "
    "heading at the leg's start (the dissertation's field tests have none)",
    "the observers: 10 Hz GPS (X, Y in UTM), psi from the integrated 100 Hz gyro, a 100 Hz loop (the dSPACE rate is "
    "not given), the default mission at sea state 2; Tables 4-2 / 4-3 as written, and the project's tuned presets "
    "(configs/observers/sto_tuned.toml, the configured SMO's gains), all with fhat = 0",
    "Table 4-2 does not give the STO's rules or rho: the tuned preset's (3 rules on the rate, rho 0.111)",
    "spikes: one-fix GPS multipath spikes of 3-8 m at 20x the default rate (configs/observers/bench_spikes.toml)",
    f"rules: heading |error| <= {HEADING_TOL_DEG:g} deg; 'high accuracy': RMSE <= {ACCURACY_FACTOR}x the "
    f"measurement's own; 'rapidly': <= {CONVERGED_S:g} s; velocities within {BASELINE_FACTOR}x the best baseline; "
    f"'totally immune': <= {IMMUNE_FACTOR}x the SMO's spike response; 'very slight lag': 0..{LAG_MAX_S} s; "
    f"smoothness and spike rows only count when both observers track (velocity RMSE <= {TRACKS_MPS} m/s)",
)


def reproduce(out_dir: Path, quick: bool = False) -> ChapterResult:
    """Run Chapter 4, write its figures into ``out_dir`` and return the claims, figures and notes."""
    t0 = time.perf_counter()
    runs = run_all(quick)
    result = ChapterResult(CHAPTER, claims(runs), figures(runs, Path(out_dir)))
    t1 = time.perf_counter()
    result.notes = [*CHOICES, *sensitivity(runs)]
    runs.elapsed_s["sensitivity"] = time.perf_counter() - t1
    result.notes.append("run times (s): " + ", ".join(f"{k} {v:.1f}" for k, v in runs.elapsed_s.items()))
    result.elapsed_s = round(time.perf_counter() - t0, 1)
    return result

