"""hil report and hil export on a recorded simulated run: the files, their content, bad input, long-log machinery."""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from hil.record import export, report
from hil.core.config import DEFAULT_MISSION
from hil.sim.config import load_config
from hil.record.export import csv_name, flatten
from hil.record.field_log import LogWriter
from hil.record.log_reader import read_log
from hil.record.log_stream import Envelope, Stride, scan_extent, stream
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

REPO = Path(__file__).resolve().parents[1]
SIM_S = 40.0
FIGURES = ("trajectory.png", "initial_heading.png", "surge_speed.png", "observer_x.png", "observer_y.png",
           "observer_psi.png", "observer_x_rate.png", "observer_y_rate.png", "observer_psi_rate.png",
           "actuators.png", "tracking.png", "timeline.png")


def _parser(module) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    module.configure_parser(p)
    return p


def _counts(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for m in read_log(path):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    return counts


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A 40 s run (arm, rest, initial-heading leg, tracking) with both observers."""
    d = tmp_path_factory.mktemp("run")
    cfg_file = d / "two_observers.toml"
    cfg_file.write_text(f'base = "{REPO / "configs" / "default.toml"}"\n[observers]\ntable_4_3_alongside = true\n')
    path = d / "run.mcap"
    summary = run_headless(load_config(cfg_file), load_plan(DEFAULT_MISSION), seed=3, sea_state=2,
                           duration_s=SIM_S, log=LogWriter(path))
    return path, summary


@pytest.fixture(scope="module")
def counts(recorded) -> dict[str, int]:
    return _counts(recorded[0])


@pytest.fixture(scope="module")
def reported(recorded, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("report") / "out"
    rc = report.run(_parser(report).parse_args([str(recorded[0]), "-o", str(out)]))
    return out, rc


@pytest.fixture(scope="module")
def exported(recorded, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, int]:
    out = tmp_path_factory.mktemp("export") / "csv"
    rc = export.run(_parser(export).parse_args([str(recorded[0]), "--csv", str(out)]))
    return out, rc


def _rows(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="", encoding="utf-8") as f:
        r = list(csv.reader(f))
    return r[0], r[1:]


# ------------------------------------------------------------------------------------------ report
def test_report_writes_every_figure_the_summary_and_the_index(reported) -> None:
    out, rc = reported
    assert rc == 0
    for name in (*FIGURES, "summary.json", "index.html"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert [f["file"] for f in summary["figures"]] == list(FIGURES)
    assert summary["figures_skipped"] == []


def test_the_figures_are_real_images_with_content(reported) -> None:
    out, _ = reported
    for name in FIGURES:
        img = imread(out / name)
        h, w = img.shape[:2]
        assert h >= 400 and w >= 700, (name, img.shape)
        rgb = img[..., :3]
        ink = np.mean(np.any(rgb < 0.9, axis=-1))  # share of pixels that are not (near) white
        q = (rgb * 255).astype(np.uint32)
        colours = len(np.unique((q[..., 0] << 16) | (q[..., 1] << 8) | q[..., 2]))
        assert 0.01 < ink < 0.9, (name, ink)
        assert colours > 50, (name, colours)


def test_index_html_shows_every_figure_with_its_caption_and_no_external_asset(reported) -> None:
    out, _ = reported
    page = (out / "index.html").read_text()
    srcs = re.findall(r'<img src="([^"]+)"', page)
    assert srcs == list(FIGURES)
    assert page.count("<figcaption>") == len(FIGURES)
    assert not re.search(r'(src|href)="(https?:)?//', page)
    assert 'href="summary.json"' in page


def test_summary_says_what_the_run_was_and_its_states(reported, recorded) -> None:
    out, _ = reported
    path, run = recorded
    s = json.loads((out / "summary.json").read_text())
    assert s["run"]["seed"] == 3 and s["run"]["sea_state"] == 2 and s["run"]["command"].startswith("hil sim")
    assert s["mission"]["waypoints"] == run["waypoints_total"]
    assert s["duration_s"] == pytest.approx(SIM_S) and s["ticks"] == int(SIM_S * 100)
    assert s["has_truth"] is True
    states = s["states"]
    assert states["final"] == run["final_state"]
    assert states["transitions"] == run["events"]
    assert sum(states["time_in_state_s"].values()) == pytest.approx(SIM_S)
    assert states["time_in_state_s"]["InitialHeading"] == pytest.approx(
        run["events"][2]["t"] - run["events"][1]["t"])
    assert s["operator"]["count"] == 2 and [e["events"] for e in s["operator"]["events"]] == [["arm"], ["start"]]
    assert s["failsafes"]["count"] == len(run["failsafes"])


def test_summary_statistics_from_the_log_match_the_run_s_own_metrics(reported, recorded) -> None:
    """Tracking, observer and initial-heading numbers recomputed from the log equal hil.sim.metrics' in the run."""
    out, _ = reported
    _, run = recorded
    s = json.loads((out / "summary.json").read_text())
    ih = s["initial_heading"]
    for k in ("true_deg", "estimated_deg", "error_deg"):
        assert ih[k] == pytest.approx(run["initial_heading"][k], abs=1e-4)
    assert ih["refit_matches_log"] is True  # the leg's fixes were reconstructed exactly
    trk = s["tracking"]
    assert trk["reference"] == "truth"
    for k in ("cross_track_rms_m", "cross_track_max_m", "heading_error_rms_deg", "surge_speed_error_rms_mps",
              "approach_cross_track_max_m", "approach_heading_error_rms_deg"):
        assert trk[k] == pytest.approx(run["tracking"][k], rel=1e-3, abs=1e-6), k
    assert trk["samples"] == pytest.approx(run["tracking"]["samples"], abs=2)
    assert set(s["observers"]) == set(run["observers"]) == {"smo", "sto", "smo_table_4_3"}
    for name, o in s["observers"].items():
        for k in ("position_rmse_m", "velocity_rmse_mps", "heading_rmse_deg", "yaw_rate_rmse_dps"):
            assert o[k] == pytest.approx(run["observers"][name][k], rel=1e-6, abs=1e-6), (name, k)
        assert o["vs_measurements"]["position_samples"] > 0


def test_summary_log_stats_count_every_message(reported, recorded, counts) -> None:
    out, _ = reported
    path, _ = recorded
    stats = json.loads((out / "summary.json").read_text())["log_stats"]
    assert stats["messages_per_topic"] == counts
    assert stats["messages"] == sum(counts.values())
    assert stats["size_bytes"] == path.stat().st_size
    assert stats["complete"] is True and stats["chunks"] >= 1


def test_the_plotted_series_stay_within_the_point_budget(recorded) -> None:
    col = report.collect(recorded[0], max_points=60)
    assert len(col.series) > 40 and col.tracks
    for name, env in col.series.items():
        t, v = env.points()
        assert len(t) <= 60, name
        assert np.all(np.diff(t) >= 0), name
    assert all(len(tr.rows) <= 60 for tr in col.tracks.values())
    assert col.series["ctl.throttle_volts"].count == int(SIM_S * 100)  # every sample was seen


# ------------------------------------------------------------------------------------------ export
def test_export_writes_one_csv_per_topic_with_a_row_per_message(exported, counts) -> None:
    out, rc = exported
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(csv_name(t) for t in counts)
    for topic, n in counts.items():
        header, rows = _rows(out / csv_name(topic))
        assert header[0] == "log_time_s"
        assert len(rows) == n, topic
        assert all(len(r) == len(header) for r in rows), topic


def test_export_flattens_the_columns(exported) -> None:
    out, _ = exported
    header, rows = _rows(out / "estimates_smo.csv")
    assert header == ["log_time_s", "t", "position_0", "position_1", "position_2", "rate_0", "rate_1", "rate_2"]
    header, _ = _rows(out / "control.csv")
    assert {"state", "throttle_volts", "steering_volts", "throttle_deg", "steering_setpoint_deg", "speed_d",
            "psi_rel", "psi_known"} <= set(header)
    header, rows = _rows(out / "health.csv")
    assert "gps.state" in header and "servo.accepted" in header
    header, rows = _rows(out / "config.csv")
    assert len(rows) == 1 and rows[0][header.index("loop.rate_hz")] == "100.0"
    assert rows[0][header.index("observers.table_4_3_alongside")] == "1"
    header, rows = _rows(out / "events_operator.csv")
    assert [json.loads(r[header.index("events")]) for r in rows] == [["arm"], ["start"]]


def test_export_keeps_every_digit_and_the_raw_bytes(exported, recorded) -> None:
    out, _ = exported
    path, _ = recorded
    truth = [m for _, m in zip(range(50), read_log(path, {"/truth"}))]
    header, rows = _rows(out / "truth.csv")
    for m, row in zip(truth, rows):
        assert float(row[header.index("log_time_s")]) == m.log_time_ns / 1e9  # the exact decimal
        assert float(row[header.index("x")]) == m.payload["x"] and float(row[header.index("psi")]) == m.payload["psi"]
    gps = [m.payload for _, m in zip(range(20), read_log(path, {"/raw/gps"}))]
    header, rows = _rows(out / "raw_gps.csv")
    assert header == ["log_time_s", "t", "data_hex", "data_bytes"]
    for p, row in zip(gps, rows):
        raw = p["data"]
        assert bytes.fromhex(row[2]) == raw and int(row[3]) == len(raw)
    assert bytes.fromhex(rows[0][2]).startswith(b"$GP")


def test_flatten_rules() -> None:
    flat = flatten({"t": 1.5, "ok": True, "n": None, "nan": math.nan, "inf": -math.inf, "positions": [1.0, 2, 3],
                    "names": ["a", "b"], "empty": [], "gps": {"state": "ok", "rejected": {"checksum": 2}}})
    assert flat == {"t": "1.5", "ok": "1", "n": "", "nan": "NaN", "inf": "-Inf", "position_0": "1.0",
                    "position_1": "2", "position_2": "3", "names": '["a","b"]', "empty": "[]", "gps.state": "ok",
                    "gps.rejected.checksum": "2"}


def test_export_pads_rows_when_a_field_first_appears_later(tmp_path: Path) -> None:
    log = tmp_path / "grow.mcap"
    w = LogWriter(log)
    w.put("/health", 0.0, {"t": 0.0, "gps": {"rejected": {}}})
    w.put("/health", 1.0, {"t": 1.0, "gps": {"rejected": {"checksum": 3}}})
    w.put("/health", 2.0, {"t": 2.0, "gps": {"rejected": {}}})
    w.close()
    out = tmp_path / "csv"
    assert export.run(_parser(export).parse_args([str(log), "--csv", str(out)])) == 0
    header, rows = _rows(out / "health.csv")
    assert header == ["log_time_s", "t", "gps.rejected.checksum"]
    assert rows == [["0.0", "0.0", ""], ["1.0", "1.0", "3"], ["2.0", "2.0", ""]]
    assert not list(out.glob(".*"))  # no part files left behind


# ------------------------------------------------------------------------------------------ other logs
def _without(src: Path, dst: Path, drop: tuple[str, ...], until_s: float = SIM_S) -> Path:
    """A copy of the log's first ``until_s`` seconds without the topics that start with one of ``drop``."""
    w = LogWriter(dst)
    for m in read_log(src):
        if m.log_time_ns > until_s * 1e9:
            break
        if not m.topic.startswith(drop):
            w.put(m.topic, m.log_time_ns * 1e-9, m.payload)
    w.close()
    return dst


def test_report_without_truth_uses_the_measurements(recorded, tmp_path: Path) -> None:
    """A field log (no simulator): tracking from the controllers' view, errors against the measurements."""
    field = _without(recorded[0], tmp_path / "field.mcap", ("/truth",), until_s=25.0)  # leg 7-17 s, waypoint 0 by 25 s
    out = tmp_path / "report"
    s = report.make_report(field, out, max_points=300, dpi=60)
    assert s["has_truth"] is False
    assert s["tracking"]["reference"] == "estimates"
    assert s["tracking"]["cross_track_rms_m"] == s["tracking"]["controller_view"]["cross_track_rms_m"] > 0
    assert "position_rmse_m" not in s["observers"]["smo"]
    assert s["observers"]["smo"]["vs_measurements"]["heading_rms_deg"] is not None
    assert s["initial_heading"]["true_deg"] is None and s["initial_heading"]["estimated_deg"] is not None
    assert [f["file"] for f in s["figures"]] == list(FIGURES)


def test_report_of_observers_only_skips_the_controller_figures_and_says_why(recorded, tmp_path: Path) -> None:
    """As an import replays a capture: ticks, fixes and estimates, no controllers, chart or truth."""
    log = _without(recorded[0], tmp_path / "import.mcap", ("/truth", "/control", "/events"), until_s=12.0)
    s = report.make_report(log, tmp_path / "report", max_points=200, dpi=50)
    drawn = {f["file"] for f in s["figures"]}
    skipped = {f["file"]: f["reason"] for f in s["figures_skipped"]}
    assert drawn == {"trajectory.png"} | {f for f in FIGURES if f.startswith("observer_")}
    assert set(skipped) == {"initial_heading.png", "surge_speed.png", "actuators.png", "tracking.png",
                            "timeline.png"}
    assert all(skipped.values())
    page = (tmp_path / "report" / "index.html").read_text()
    assert all(f in page for f in skipped)
    assert s["states"]["final"] is None and s["observers"]["smo"]["vs_measurements"]["position_samples"] > 0


def test_chart_states_come_from_the_transitions_when_the_log_has_no_control(recorded, reported,
                                                                             tmp_path: Path) -> None:
    log = _without(recorded[0], tmp_path / "events_only.mcap", ("/truth", "/control"))
    col = report.collect(log, max_points=100)
    s = report.build_summary(col, scan_extent(log))
    full = json.loads((reported[0] / "summary.json").read_text())["states"]
    assert s["states"]["final"] == full["final"]
    assert s["states"]["time_in_state_s"] == pytest.approx(full["time_in_state_s"])
    assert [st for _, st in col.state_segments] == ["Idle", "Armed", "InitialHeading", "Tracking"]


def test_a_log_cut_short_by_a_crash_still_reports_and_exports(recorded, tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    data = recorded[0].read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    extent = scan_extent(cut)
    assert not extent.complete and extent.span_s is not None and extent.span_s < SIM_S
    col = report.collect(cut, max_points=100)
    assert 0 < col.ticks < int(SIM_S * 100)
    out = tmp_path / "csv"
    assert export.run(_parser(export).parse_args([str(cut), "--csv", str(out)])) == 0
    _, rows = _rows(out / "tick.csv")
    assert len(rows) == col.ticks


# ------------------------------------------------------------------------------------------ long-log machinery
def test_envelope_is_bounded_exact_when_short_and_keeps_the_extremes() -> None:
    short = Envelope(max_points=100)
    for i in range(40):
        short.add(i * 0.01, float(i % 7))
    t, v = short.points()
    assert list(t) == [i * 0.01 for i in range(40)] and list(v) == [float(i % 7) for i in range(40)]
    env = Envelope(max_points=100)
    n = 100_000
    for i in range(n):
        x = math.sin(i * 1e-3)
        if i == 61_234:
            x = 50.0  # one spike
        if i == 7_000:
            x = -20.0
        env.add(i * 0.01, x)
    t, v = env.points()
    assert len(t) <= 100 and env.count == n
    assert v.max() == 50.0 and t[np.argmax(v)] == pytest.approx(612.34)
    assert v.min() == -20.0
    assert np.all(np.diff(t) >= 0) and t[0] == 0.0 and t[-1] > 0.95 * n * 0.01


def test_stride_is_bounded_and_evenly_spaced() -> None:
    s = Stride(max_points=50)
    for i in range(10_000):
        s.add(i, 2 * i)
    i, j = s.columns(2)
    assert 25 <= len(i) <= 50 and np.all(j == 2 * i)
    assert len(set(np.diff(i))) == 1 and i[0] == 0 and i[-1] > 9_000


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bar_on_a_terminal_only(recorded) -> None:
    tty, pipe = _Tty(), io.StringIO()
    n_tty = sum(1 for _ in stream(recorded[0], {"/tick"}, label="x", progress_stream=tty))
    n_pipe = sum(1 for _ in stream(recorded[0], {"/tick"}, label="x", progress_stream=pipe))
    assert n_tty == n_pipe == int(SIM_S * 100)
    assert "100.0%" in tty.getvalue() and "\r" in tty.getvalue() and tty.getvalue().endswith("\n")
    assert pipe.getvalue() == ""


# ------------------------------------------------------------------------------------------ bad input
def _bad(module, argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    rc = module.run(_parser(module).parse_args(argv))
    err = capsys.readouterr().err
    assert rc == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize("module,flag", [(report, "-o"), (export, "--csv")])
def test_bad_input_is_one_line_naming_the_file(module, flag, recorded, tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.mcap"
    assert str(missing) in _bad(module, [str(missing), flag, str(tmp_path / "o1")], capsys)
    text = tmp_path / "notes.txt"
    text.write_text("not a log\n")
    err = _bad(module, [str(text), flag, str(tmp_path / "o2")], capsys)
    assert str(text) in err and "not an MCAP log" in err
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    err = _bad(module, [str(recorded[0]), flag, str(blocker / "out")], capsys)
    assert str(blocker / "out") in err
    assert not (tmp_path / "o1").exists() and not (tmp_path / "o2").exists()


def test_report_of_a_log_without_ticks_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "empty.mcap"
    w = LogWriter(log)
    w.put("/run", 0.0, {"command": "x"})
    w.close()
    err = _bad(report, [str(log), "-o", str(tmp_path / "out")], capsys)
    assert str(log) in err and "/tick" in err
