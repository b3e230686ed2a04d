"""Tests for hil.bench.observers: the recording feeds every estimator what the core's SMO gets, the
scenarios, the metrics, the JSON shape, the numpy cost variants, and the presets it reads."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from hil.bench import observers as bo
from hil.core.config import REPO_ROOT
from hil.core.estimation import build_smo
from observers.common import Measurement
from observers.smo import SlidingModeObserver, SmoParams
from observers.sto import StoBoatConfig, StoChannelParams, boat_sto

REQUIRED = ("velocity_rmse_mps", "velocity_peak_mps", "heading_rmse_deg", "yaw_rate_rmse_dps", "convergence_s",
            "smoothness", "step_us")


@pytest.fixture(scope="module")
def recording() -> tuple[list[bo.Tick], object]:
    return bo.record_boat_run("noisy", seed=3, duration_s=25.0)


def test_recording_is_what_the_cores_smo_gets(recording):
    """Replaying the core's own SMO on the recording reproduces the core's estimates bit for bit."""
    ticks, cfg = recording
    trace = bo.replay_boat(ticks, lambda: build_smo(cfg))
    checked = 0
    for k, tk in enumerate(ticks):
        if tk.core_estimate is not None:
            assert tuple(trace.positions[k]) == tk.core_estimate.positions
            assert tuple(trace.rates[k]) == tk.core_estimate.rates
            checked += 1
    assert checked > 2000
    assert any(tk.shifts for tk in ticks)  # the initial heading's shift_position was recorded and replayed
    assert any(tk.velocities for tk in ticks)  # and the receiver's Doppler samples


def test_scoring_windows_follow_the_chart(recording):
    ticks, _ = recording
    t_xy = [tk.t for tk in ticks if tk.score_xy]
    t_psi = [tk.t for tk in ticks if tk.score_psi]
    assert t_xy[0] == pytest.approx(7.0)  # the initial-heading leg starts at arm + 6 s
    assert t_psi[0] > 16.9  # psi once the initial heading is known (the leg lasts 10 s)


def test_numpy_variants_match_the_pure_observers(recording):
    ticks, cfg = recording
    c = cfg.observers.smo
    smo_p = SmoParams((c.xy, c.xy, c.psi), (False, False, True))
    sto = boat_sto(StoBoatConfig())
    pairs = [(lambda: SlidingModeObserver(smo_p), lambda: bo.NumpySmo(smo_p)),
             (lambda: boat_sto(StoBoatConfig()), lambda: bo.NumpySto(sto.params))]
    for pure, vec in pairs:
        a, b = bo.replay_boat(ticks, pure), bo.replay_boat(ticks, vec)
        ok = np.isfinite(a.rates[:, 0])
        assert ok.sum() > 2000
        assert np.allclose(a.rates[ok], b.rates[ok], rtol=0, atol=1e-9)
        assert np.allclose(a.positions[ok], b.positions[ok], rtol=0, atol=1e-6)


def test_cold_start_begins_at_its_time_from_zero_rates(recording):
    ticks, cfg = recording
    cold = bo.replay_boat(ticks, lambda: build_smo(cfg), start_t=20.0)
    t = np.array([tk.t for tk in ticks])
    assert np.all(np.isnan(cold.rates[t < 20.0]))
    first = int(np.nonzero(t >= 20.0)[0][0])
    assert np.all(np.abs(cold.rates[first]) < 0.1)  # one step from zero


def test_convergence_time():
    t = np.arange(0.0, 10.0, 0.01)
    cold = np.where(t < 3.0, 1.0, 0.0)
    warm = np.zeros_like(t)
    assert bo.convergence_time(t, cold, warm, 1.0, 0.1, 0.01) == pytest.approx(2.0, abs=0.02)
    assert bo.convergence_time(t, cold, warm, 1.0, 0.1, 0.5) == pytest.approx(2.45, abs=0.02)  # the running mean
    assert bo.convergence_time(t, np.ones_like(t), warm, 1.0, 0.1, 0.01) is None  # never agrees
    late = np.where(t > 9.985, 1.0, 0.0)  # disagrees at the last sample
    assert bo.convergence_time(t, late, warm, 1.0, 0.1, 0.01) is None


def test_despiked_takes_out_exactly_the_injected_spikes(recording):
    ticks, _ = recording
    fix_times = sorted({tk.meas.times[0] for tk in ticks if tk.meas is not None and tk.t > 10})
    spiked_at = set(fix_times[10:13]) | {fix_times[50]}
    spiked = [dataclasses.replace(tk, meas=Measurement((tk.meas.values[0] + 5.0,) + tk.meas.values[1:], tk.meas.times))
              if tk.meas is not None and tk.meas.times[0] in spiked_at else tk for tk in ticks]
    natural = bo.despiked(ticks)[1]  # the default noise's own spikes (this seed has one, at 24.37 s)
    assert natural <= 2
    clean, n = bo.despiked(spiked)
    assert n == len(spiked_at) + natural
    for a, b in zip(clean, ticks):
        if a.meas is not None and a.meas.times[0] in spiked_at:
            assert abs(a.meas.values[0] - b.meas.values[0]) < 0.5  # back near the unspiked fix
    assert bo.spike_response(spiked, clean, lambda: build_smo(recording[1])) > 0.05


def test_dropout_silences_the_gps_for_its_length():
    ticks, _ = bo.record_boat_run("dropout", seed=1, duration_s=16.0, dropout=(10.0, 2.0))
    fixes = sorted({tk.meas.times[0] for tk in ticks if tk.meas is not None})
    assert not [f for f in fixes if 10.1 < f < 12.0]  # (the fix received at 10.07 s was sampled at 10.0 s)
    assert [f for f in fixes if 12.0 <= f < 12.5]


def _args(**kw) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    bo.configure_parser(p)
    argv = []
    for k, v in kw.items():
        flag = "--" + k.replace("_", "-")
        argv += [flag] if v is True else [flag, str(v)]
    return p.parse_args(argv)


def test_boat_json_has_the_issues_shape(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert bo.run(_args(scenario="noisy", seeds=1, duration=25, json=out)) == 0
    data = json.loads(out.read_text())
    table = data["scenarios"]["noisy"]
    for name in bo.CORE_ESTIMATORS:
        for key in REQUIRED:
            assert key in table[name], (name, key)
    assert table["receiver"]["heading_rmse_deg"] is None and table["receiver"]["yaw_rate_rmse_dps"] is None
    for name in ("sto", "smo", "kf"):
        assert table[name]["velocity_rmse_mps"] > 0 and table[name]["step_us"] > 0
        assert table[name]["heading_rmse_deg"] is not None
    assert table["numpy_smo"]["step_us"] > 0
    printed = capsys.readouterr().out
    assert "scenario noisy" in printed and "sto " in printed


def test_link_json(tmp_path):
    out = tmp_path / "link.json"
    assert bo.run(_args(plant="link", scenario="free", seeds=1, duration=0.3, json=out, no_cost=True)) == 0
    table = json.loads(out.read_text())["scenarios"]["free"]
    assert table["smo"]["diverged_at_s"] is None and table["smo"]["q1_rate_rmse"] > 0
    assert table["sto_literal_constant"]["diverged_at_s"] is not None


def test_bad_scenario_is_exit_2(capsys):
    assert bo.run(_args(scenario="free")) == 2  # a link scenario for the boat
    assert "--scenario" in capsys.readouterr().err
    assert bo.run(_args(seeds=0)) == 2


def test_runs_as_a_module():
    r = subprocess.run([sys.executable, "-m", "hil.bench.observers", "--help"], capture_output=True, text=True,
                       cwd=REPO_ROOT, timeout=60)
    assert r.returncode == 0 and "--plant" in r.stdout and "--scenario" in r.stdout


# ---------------------------------------------------------------------------- presets
def test_sto_table_4_2_preset():
    c = bo.load_sto_preset(bo.PRESETS / "sto_table_4_2.toml")
    for ch in (c.xy, c.psi):
        assert (ch.eta, ch.rate_error_upper_bound, ch.model_error_bound, ch.phi, ch.f_hat) == (1e-5, 0.001, 1e-4, 1e-4, 0.0)
    assert c.nominal_model == "zero"


def test_sto_tuned_preset_file_is_the_default():
    assert bo.load_sto_preset(bo.PRESETS / "sto_tuned.toml") == StoBoatConfig()


def test_link_preset_is_tables_3_2_and_3_3():
    p = bo.load_link_preset()
    assert (p.sto.eta, p.sto.rate_error_upper_bound, p.sto.model_error_bound, p.sto.phi) == (1.0, 0.001, 1000.0, 1e-4)
    assert (p.smo.eta, p.smo.rate_error_upper_bound, p.smo.rate_error_desired, p.smo.model_error_bound, p.smo.phi) == (
        5.0, 0.01, 0.01, 30.0, 0.001)


def test_scenario_configs():
    clean, sea = bo.scenario_config("clean")
    assert sea == 2 and clean.sim.gps.white_sigma_m == 0.0 and clean.sim.gyro.noise_sigma_deg_s == 0.0
    spikes, _ = bo.scenario_config("spikes")
    noisy, _ = bo.scenario_config("noisy")
    assert spikes.sim.gps.spike_probability == pytest.approx(20 * noisy.sim.gps.spike_probability)
    assert bo.scenario_config("sea-state-3")[1] == 3


def test_estimator_names():
    ticks_cfg = bo.scenario_config("noisy")[0]
    names = bo.boat_estimators(ticks_cfg)
    assert set(bo.CORE_ESTIMATORS) <= set(names)
    smo = names["smo"]()
    assert smo.params.nominal_model is None  # fhat = 0, as the dissertation
    assert names["sto_literal_4_25"]().params.channels[0].reading == "literal_4_25"
    assert isinstance(names["sto"]().params.channels[0], StoChannelParams)
    assert math.isclose(names["smo_table_4_3"]().params.channels[0].k_rate, 33.0)


@pytest.mark.parametrize("duration", ["-1", "0", "nan", "inf", "0.05"])
def test_link_bad_duration_is_one_line_and_exit_2(duration, capsys):
    assert bo.main(["--plant", "link", "--scenario", "free", "--seeds", "1", "--no-cost", "--duration", duration]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--duration" in err


def test_link_config_is_the_observers_preset(tmp_path, capsys):
    """``--config`` for the link is applied (the observers' preset) or refused in one line, never ignored."""
    missing = tmp_path / "missing.toml"
    assert bo.main(["--plant", "link", "--scenario", "free", "--seeds", "1", "--no-cost", "--duration", "0.2",
                    "--config", str(missing)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.toml" in err and "file not found" in err
    bad = tmp_path / "bad.toml"
    bad.write_text((REPO_ROOT / "configs/observers/link_tables_3_2_3_3.toml").read_text().replace("[sto]", "[sto]\netaa = 1", 1))
    assert bo.main(["--plant", "link", "--scenario", "free", "--seeds", "1", "--no-cost", "--duration", "0.2",
                    "--config", str(bad)]) == 2
    assert "etaa" in capsys.readouterr().err
    # applied: a preset whose SMO has a 100 times wider boundary layer gives a different SMO row
    base = (REPO_ROOT / "configs/observers/link_tables_3_2_3_3.toml").read_text()
    assert base.count("phi = 0.001\n") == 1
    rows = []
    for name, text in (("same", base), ("wide", base.replace("phi = 0.001\n", "phi = 0.1\n"))):
        cfg, out = tmp_path / f"{name}.toml", tmp_path / f"{name}.json"
        cfg.write_text(text)
        assert bo.main(["--plant", "link", "--scenario", "free", "--seeds", "1", "--no-cost", "--duration", "0.2",
                        "--config", str(cfg), "--json", str(out)]) == 0
        rows.append(json.loads(out.read_text())["scenarios"]["free"]["smo"])
    assert rows[1]["q1_rmse"] > 10 * rows[0]["q1_rmse"]
