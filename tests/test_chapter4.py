"""Chapter 4 (Mastory 2014), the boat: every claim of ``hil.reproduce.chapter4`` as a test, passing where it
reproduces, a strict xfail with its reason where it does not (``hil reproduce chapter4`` lists the same rows
with the numbers), and the chapter's own measures (the yaw-rate lag, the measurements' errors) by hand.

The claims come from ``chapter4.run_all(quick=True)``: Fig. 4-1's legs over seeds 1..3, the observers on seed 2's
whole mission and on seed 1's first 120 s with spikes (the full reproduction: seeds 1..10 and 1..3, the whole
mission; the same statuses, docs/chapter4.md)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.bench import observers as bo
from hil.reproduce import chapter4 as c4
from hil.reproduce.claims import Claim
from observers.common import Measurement


# ----------------------------------------------------------------- the measures by hand
def _ticks(n: int, dt: float, r: np.ndarray, psi_meas: np.ndarray | None = None) -> list[bo.Tick]:
    out = []
    for k in range(n):
        t = k * dt
        m = Measurement((float(k), 0.0, 0.0 if psi_meas is None else float(psi_meas[k])), (t, t, t))
        out.append(bo.Tick(t, dt, m, None, [], [], (float(k), 0.0, 0.0, 0.0, 0.0, float(r[k])), True, True))
    return out


def test_yaw_rate_lag_finds_a_known_delay_and_its_sign():
    dt, n = 0.01, 3000
    t = np.arange(n) * dt
    r = np.sin(0.7 * t) + 0.5 * np.sin(2.3 * t)
    ticks = _ticks(n, dt, r)
    for delay in (0, 4, 11):
        est = np.full((n, 3), np.nan)
        est[:, 2] = np.concatenate([np.full(delay, r[0]), r[: n - delay]])  # behind the truth by `delay` ticks
        assert c4.yaw_rate_lag_s(ticks, bo.Trace(est.copy(), est.copy())) == pytest.approx(delay * dt)
    lead = np.full((n, 3), np.nan)
    lead[:, 2] = np.concatenate([r[5:], np.full(5, r[-1])])
    assert c4.yaw_rate_lag_s(ticks, bo.Trace(lead.copy(), lead.copy())) == pytest.approx(-0.05)
    assert c4.yaw_rate_lag_s(ticks, bo.Trace(np.full((n, 3), np.nan), np.full((n, 3), np.nan))) is None


def test_measurement_errors_count_each_fix_once_and_wrap_psi():
    n = 100
    psi = np.full(n, math.radians(1.0) - 2 * math.pi)  # 1 deg off, a turn away
    ticks = _ticks(n, 0.01, np.zeros(n), psi)
    for k, tk in enumerate(ticks):  # a 0.5 m error on X; the fix arrives at every 10th tick and is held
        fresh = k - k % 10
        tk.meas = Measurement((float(fresh) + 0.5, 0.0, float(psi[k])), (fresh * 0.01,) * 3)
    e = c4.measurement_errors(ticks)
    assert e["x_m"] == pytest.approx(0.5) and e["y_m"] == pytest.approx(0.0)  # at the fresh ticks only
    assert e["psi_deg"] == pytest.approx(1.0)


# ------------------------------------------------------------------------- the claims
@pytest.fixture(scope="module")
def runs() -> c4.Runs:
    return c4.run_all(quick=True)


@pytest.fixture(scope="module")
def claims(runs: c4.Runs) -> dict[str, Claim]:
    return {c.id: c for c in c4.claims(runs)}


def test_fig_4_1_legs_carry_their_fixes(runs):
    """Seed 1's legs bring the fixes Fig. 4-1 plots: a straight run of about 20 m along the fitted line."""
    for h in c4.FIG_4_1_HEADINGS_DEG:
        r = next(x for x in runs.legs if x["heading_deg"] == h and x["seed"] == 1)
        xy = np.array(r["fixes"])
        assert len(xy) >= 50
        a = math.radians(r["fit"]["heading_deg"])
        rel = xy - xy[0]
        along = rel @ np.array([math.cos(a), math.sin(a)])
        assert along[-1] - along[0] > 15.0


# id -> the phrase of its reason that says why it does not reproduce (checked below)
NOT_REPRODUCED = {
    "ch4.fig41.every_seed": "sets the boat off its heading",
    "ch4.tables.sto_xy": "RMS of the X, Y errors",
    "ch4.tables.sto_psi": "psi RMSE against the truth",
    "ch4.tables.sto_convergence": "it tracks nothing",
    "ch4.tables.sto_velocity": "the receiver's own RMC/VTG Doppler velocity",
    "ch4.tables.sto_yaw_rate_lag": "reproduced when 0 <= lag <= 0.1 s",
    "ch4.tables.smo_xy": "RMS of the X, Y errors",
    "ch4.tables.smo_convergence": "it tracks nothing",
    "ch4.tables.smo_velocity": "the receiver's own RMC/VTG Doppler velocity",
    "ch4.tables.sto_smoother": "the smoother of the two is the one that ignores its measurements",
    "ch4.tables.sto_less_moved_by_spikes": "the smoother of the two is the one that ignores its measurements",
    "ch4.tables.sto_immune_to_spikes": "the smoother of the two is the one that ignores its measurements",
    "ch4.tuned.sto_velocity": "the receiver's own RMC/VTG Doppler velocity",
    "ch4.tuned.smo_velocity": "the receiver's own RMC/VTG Doppler velocity",
    "ch4.tuned.smo_yaw_rate_lag": "reproduced when 0 <= lag <= 0.1 s",
    "ch4.tuned.sto_smoother": "STO over SMO smoothness",
    "ch4.tuned.sto_less_moved_by_spikes": "STO over SMO spike response",
    "ch4.tuned.sto_immune_to_spikes": "STO over SMO spike response",
    "ch4.tuned.sto_spike_peak_half": "the peaks come from the maneuvers",
}
# why, in one line each (the xfails' reasons; the numbers are the claims')
WHY = {
    "ch4.fig41.every_seed": "the current sets the boat off its heading: worst 3.44 deg over seeds 1-3 (> 2)",
    "ch4.tables.sto_xy": "Table 4-2's STO: s never stays in a 0.1 mm layer against 10 Hz fixes; positions drift",
    "ch4.tables.sto_psi": "Table 4-2's STO: the corrections saturate at 1 mm/s, psi drifts",
    "ch4.tables.sto_convergence": "Table 4-2's STO tracks nothing (velocity RMSE 2.8 m/s)",
    "ch4.tables.sto_velocity": "Table 4-2's STO: velocity RMSE 2.8 m/s",
    "ch4.tables.sto_yaw_rate_lag": "Table 4-2's STO: its psi' does not follow psi'",
    "ch4.tables.smo_xy": "Table 4-3's K_4 = 33 with phi = 0.001 chatters at every 10 Hz fix",
    "ch4.tables.smo_convergence": "Table 4-3's SMO tracks nothing (velocity RMSE 13 m/s)",
    "ch4.tables.smo_velocity": "Table 4-3's SMO: velocity RMSE 13 m/s",
    "ch4.tables.sto_smoother": "smoother only because Table 4-2's STO ignores its measurements",
    "ch4.tables.sto_less_moved_by_spikes": "spike-immune only because Table 4-2's STO ignores its measurements",
    "ch4.tables.sto_immune_to_spikes": "spike-immune only because Table 4-2's STO ignores its measurements",
    "ch4.tuned.sto_velocity": "the receiver's Doppler velocity is 3x better than the STO's",
    "ch4.tuned.smo_velocity": "the receiver's Doppler velocity is 3x better than the SMO's",
    "ch4.tuned.smo_yaw_rate_lag": "the tuned SMO's psi' lags by 0.11 s (> 0.1)",
    "ch4.tuned.sto_smoother": "Eq. 4-25 gives the STO twice the SMO's switching gain: rougher, not smoother",
    "ch4.tuned.sto_less_moved_by_spikes": "the STO's rules integrate each spike: it moves more than the SMO",
    "ch4.tuned.sto_immune_to_spikes": "the STO's rules integrate each spike: it moves more than the SMO",
    "ch4.tuned.sto_spike_peak_half": "STO peak 0.88 vs SMO 1.14 m/s: not half",
}
REPRODUCED = (
    "ch4.fig41.heading_117_34", "ch4.fig41.heading_minus_126_57", "ch4.fig41.heading_142",
    "ch4.table43.gains", "ch4.table42.gains", "ch4.tables.smo_psi", "ch4.tables.smo_yaw_rate_lag",
    "ch4.tuned.sto_xy", "ch4.tuned.sto_psi", "ch4.tuned.sto_convergence", "ch4.tuned.sto_beats_positions_only",
    "ch4.tuned.sto_yaw_rate_lag", "ch4.tuned.smo_xy", "ch4.tuned.smo_psi", "ch4.tuned.smo_convergence",
    "ch4.tuned.smo_beats_positions_only",
)
ROWS = [pytest.param(cid, id=cid) for cid in REPRODUCED] + [
    pytest.param(cid, id=cid, marks=pytest.mark.xfail(strict=True, reason=WHY[cid])) for cid in NOT_REPRODUCED]


def test_every_row_has_a_test(claims):
    assert set(claims) == set(REPRODUCED) | set(NOT_REPRODUCED) and set(WHY) == set(NOT_REPRODUCED)
    assert len(claims) == len(REPRODUCED) + len(NOT_REPRODUCED)


@pytest.mark.parametrize("cid", ROWS)
def test_claim(claims, cid):
    c = claims[cid]
    assert c.chapter == 4 and c.reason
    assert c.status == "reproduced", f"{c.claim}: dissertation {c.dissertation}, project {c.project} ({c.reason})"


def test_not_reproduced_claims_say_why(claims):
    for cid, phrase in NOT_REPRODUCED.items():
        assert claims[cid].status == "not reproduced" and phrase in claims[cid].reason, claims[cid]
