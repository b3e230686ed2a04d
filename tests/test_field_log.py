"""Field logs (hil.record.field_log, log_reader, replay): record a run, replay it exactly, survive a crash and a bad disk."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import pytest

from hil.core.config import DEFAULT_MISSION

from hil.sim.config import load_config
from hil.record.field_log import LogWriter, default_log_path
from hil.record.log_reader import LogReadError, read_log
from hil.record.replay import replay_log
from hil.sim.headless import run_headless
from supervisor.mission import load_plan

REPO = Path(__file__).resolve().parents[1]
SHORT_S = 40.0  # armed at 1 s, leg 7-17 s, then tracking: every part of the chart but Done


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    path = tmp_path_factory.mktemp("logs") / "run.mcap"
    cfg = load_config(None)
    log = LogWriter(path)
    summary = run_headless(cfg, load_plan(DEFAULT_MISSION), seed=3, sea_state=2, duration_s=SHORT_S, log=log)
    return path, summary


def topics(path: Path) -> dict[str, int]:
    counts: dict[str, int] = {}
    for m in read_log(path):
        counts[m.topic] = counts.get(m.topic, 0) + 1
    return counts


def test_the_log_holds_raw_traffic_ticks_estimates_events_config_and_mission(recorded) -> None:
    path, summary = recorded
    assert summary["log_path"] == str(path) and summary["log"]["ok"] and summary["log"]["messages_lost"] == 0
    n = topics(path)
    ticks = int(SHORT_S * 100)
    assert n["/tick"] == ticks
    assert n["/raw/gps"] >= SHORT_S * 10 * 0.95  # one read per fix at 10 Hz (a few ticks read two)
    assert n["/raw/gyro"] >= ticks * 0.95
    assert n["/raw/can"] >= 2 * ticks * 0.99  # encoder frames received + DAC commands sent
    assert n["/estimates/smo"] > 0 and n["/control"] == ticks and n["/truth"] == ticks
    assert n["/events/transition"] == len(summary["events"]) == 3
    assert n["/events/operator"] == 2  # arm, start
    assert n["/config"] == n["/mission"] == n["/run"] == 1
    header = {m.topic: m.payload for m in read_log(path, {"/config", "/mission"})}
    assert header["/config"]["loop"]["rate_hz"] == 100.0
    assert json.loads(header["/mission"]["text"])["fileType"] == "Plan"


def test_a_selection_of_topics_reads_those_messages_and_no_others(recorded) -> None:
    from hil.record.log_reader import TopicSelection
    from hil.record.replay import REPLAY_TOPICS
    from same_values import same_values

    path, _ = recorded
    everything = list(read_log(path))
    chosen = TopicSelection(frozenset({"/tick", "/control"}), ("/estimates/",))
    assert same_values(list(read_log(path, chosen))) == same_values([m for m in everything if m.topic in chosen])
    assert {m.topic for m in read_log(path, chosen)} == {"/tick", "/control", "/estimates/smo", "/estimates/sto"}
    replayed = {m.topic for m in read_log(path, REPLAY_TOPICS)}
    assert "/truth" not in replayed and "/gyro" not in replayed and {"/raw/can", "/raw/gps", "/tick"} <= replayed


def test_two_runs_of_one_seed_record_the_same_log(recorded, tmp_path: Path) -> None:
    # The same bytes: every message (raw CAN frames and their timestamps included), the chunks'
    # boundaries (on log time) and the indexes.
    path, _summary = recorded
    again = tmp_path / "again.mcap"
    run_headless(load_config(None), load_plan(DEFAULT_MISSION), seed=3, sea_state=2, duration_s=SHORT_S,
                 log=LogWriter(again))
    first, second = list(read_log(path)), list(read_log(again))
    assert len(first) == len(second) > 0
    differing = [(a.topic, a.log_time_ns) for a, b in zip(first, second) if a != b]
    assert differing == []
    assert path.read_bytes() == again.read_bytes()


def test_replay_with_the_recorded_config_reproduces_the_run_exactly(recorded) -> None:
    path, summary = recorded
    result = replay_log(path)
    div = result["divergence"]
    assert div["exact"] and div["transition_mismatches"] == 0
    assert div["ticks_compared"] == int(SHORT_S * 100)
    assert set(div["max_abs"]) >= {"estimates.smo.rate[0]", "control.steering_volts", "control.throttle_volts"}
    assert all(v == 0.0 for v in div["max_abs"].values())
    assert [(e["from"], e["to"]) for e in result["events"]] == [(e["from"], e["to"]) for e in summary["events"]]


def test_replay_with_other_gains_runs_and_differs(recorded, tmp_path: Path) -> None:
    path, _ = recorded
    other = tmp_path / "other.toml"
    other.write_text(f'base = "{REPO / "configs" / "default.toml"}"\n[supervisor.heading]\nlambda_h = 0.6\n')
    result = replay_log(path, config=load_config(other))
    div = result["divergence"]
    assert not div["exact"]
    assert div["max_abs"]["control.steering_volts"] > 0.1  # a different heading controller
    assert div["max_abs"]["estimates.smo.rate[0]"] == 0.0  # on the same data, the observer is unchanged


def _messages(path: Path, topic_filter) -> dict[int, list[tuple[str, str]]]:
    """Each tick's messages of the topics ``topic_filter`` takes, by log time, as (topic, payload)."""
    by_time: dict[int, list[tuple[str, str]]] = {}
    for m in read_log(path):
        if topic_filter(m.topic, m.payload):
            by_time.setdefault(m.log_time_ns, []).append((m.topic, repr(m.payload)))
    return {k: sorted(v) for k, v in by_time.items()}


def _received(topic: str, payload: dict) -> bool:
    """What a replay is handed: the raw traffic received, and the simulator's truth."""
    if topic == "/raw/can":
        return payload["direction"] == "rx"
    return topic in ("/raw/gps", "/raw/gyro", "/truth")


def _derived(topic: str, payload: dict) -> bool:
    """What a replay computes: the estimates, the commands, the servo's frames."""
    if topic == "/raw/can":
        return payload["direction"] == "tx"
    return topic == "/control" or topic.startswith("/estimates/")


def test_the_replay_writes_its_own_log_and_that_replays_too(recorded, tmp_path: Path) -> None:
    path, _ = recorded
    second = tmp_path / "replay.mcap"
    log = LogWriter(second)
    replay_log(path, out_log=log)
    assert log.close().messages_lost == 0
    assert topics(second)["/tick"] == int(SHORT_S * 100)
    assert replay_log(second)["divergence"]["exact"]
    # An exact replay's log holds, tick by tick, what the run's did: what it was handed and what it computed.
    assert _messages(second, _received) == _messages(path, _received)
    assert _messages(second, _derived) == _messages(path, _derived)


def test_a_replay_with_other_gains_logs_its_own_commands_on_the_recorded_inputs(recorded, tmp_path: Path) -> None:
    path, _ = recorded
    other = tmp_path / "other.toml"
    other.write_text(f'base = "{REPO / "configs" / "default.toml"}"\n[supervisor.heading]\nlambda_h = 0.6\n')
    second = tmp_path / "replay.mcap"
    log = LogWriter(second)
    replay_log(path, config=load_config(other), out_log=log)
    assert log.close().messages_lost == 0
    assert _messages(second, _received) == _messages(path, _received)
    replayed, recorded_derived = _messages(second, _derived), _messages(path, _derived)
    assert replayed.keys() == recorded_derived.keys()  # every tick computed again, on the recorded ticks
    assert replayed != recorded_derived
    assert replay_log(second, config=load_config(other))["divergence"]["exact"]  # and its log replays itself


def _rewritten(src: Path, dst: Path, change) -> Path:
    """A copy of ``src`` written again through ``LogWriter``, each message as ``change(message,
    tick index)`` gives it: a list of (topic, payload)."""
    log, tick = LogWriter(dst), -1
    for m in read_log(src):
        tick += m.topic == "/tick"
        for topic, payload in change(m, tick):
            log.put(topic, m.log_time_ns * 1e-9, payload)
    assert log.close().messages_lost == 0
    return dst


def test_replay_compares_every_field_the_log_holds_of_the_commands_and_estimates(recorded, tmp_path: Path) -> None:
    # A recorded field no command depends on changed at one tick, the chart's state at another,
    # an estimate at a third, and an observer the replay does not run: each is a divergence under
    # its own key.  (A signal the log lacks at a tick is not compared there.)
    path, _ = recorded

    def tamper(m, tick):
        p = dict(m.payload)
        if m.topic == "/control" and tick == 3000:
            p["los_psi_d"] += 0.25
        elif m.topic == "/control" and tick == 3100:
            p["state"] = "Hold"
        elif m.topic == "/estimates/sto" and tick == 3300:
            p["rates"] = [p["rates"][0], p["rates"][1] - 0.5, p["rates"][2]]
        elif m.topic == "/estimates/sto" and tick == 3400:
            return [(m.topic, p), ("/estimates/ekf", p)]
        return [(m.topic, p)]

    exact = replay_log(_rewritten(path, tmp_path / "copy.mcap", lambda m, tick: [(m.topic, m.payload)]))["divergence"]
    assert exact["exact"] and "control.los_psi_d" in exact["max_abs"] and "control.state" in exact["max_abs"]
    div = replay_log(_rewritten(path, tmp_path / "tampered.mcap", tamper))["divergence"]
    assert not div["exact"] and div["transition_mismatches"] == 0
    assert div["max_abs"]["control.los_psi_d"] == pytest.approx(0.25, abs=1e-6)
    assert div["max_abs"]["estimates.sto.rate[1]"] == pytest.approx(0.5, abs=1e-6)
    assert div["max_abs"]["control.state"] is None and div["max_abs"]["estimates.ekf"] is None  # (infinite)
    changed = {"control.los_psi_d", "estimates.sto.rate[1]", "control.state", "estimates.ekf"}
    assert {k for k, v in div["max_abs"].items() if v != 0.0} == changed
    assert set(div["max_abs"]) == set(exact["max_abs"]) | {"estimates.ekf"}


MCAP_MAGIC = b"\x89MCAP0\r\n"


def _start_realtime_run(path: Path) -> subprocess.Popen[bytes]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil", "sim", "--headless", "--realtime", "--duration", "60", "--log", str(path)],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 20
    while not (path.exists() and path.stat().st_size > 0) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(4.0)
    return proc


def _children(pid: int) -> list[int]:
    text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    return [int(c) for c in text.split()]


def _last_tick_within_a_second_of(path: Path, kill_wall: float) -> None:
    run = next(m.payload for m in read_log(path, {"/run"}))
    start = datetime.fromisoformat(run["start_utc"]).timestamp()
    last_tick = max(m.payload["t"] for m in read_log(path, {"/tick"}))
    # The run's clock started a little after start_utc was taken, so this bound is conservative.
    assert start + last_tick >= kill_wall - 1.0, (start, last_tick, kill_wall)


def test_a_run_killed_with_sigkill_leaves_a_finished_log(tmp_path: Path) -> None:
    """The writer process outlives the run: it sees the pipe close and finishes the file."""
    path = tmp_path / "killed.mcap"
    proc = _start_realtime_run(path)
    try:
        writers = _children(proc.pid)
        assert writers, "the run has no writer process"
        kill_wall = time.time()
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and any(Path(f"/proc/{w}").exists() for w in writers):
            time.sleep(0.05)
    finally:
        proc.kill()
    assert path.read_bytes().endswith(MCAP_MAGIC)  # the footer is there
    messages = list(read_log(path, strict=True))  # and the whole file reads strictly
    assert messages[0].topic == "/run" and sum(m.topic == "/tick" for m in messages) > 100
    _last_tick_within_a_second_of(path, kill_wall)


def test_a_run_and_its_writer_killed_together_leave_a_log_readable_to_within_a_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    proc = _start_realtime_run(path)
    try:
        writers = _children(proc.pid)
        assert writers, "the run has no writer process"
        kill_wall = time.time()
        # The writer first: killed after the run, it could see the pipe close and finish the file
        # if this process were preempted between the two kills (a loaded machine).
        for pid in [*writers, proc.pid]:
            os.kill(pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        proc.kill()
    _last_tick_within_a_second_of(path, kill_wall)
    with pytest.raises(LogReadError):  # the strict reader says the file was cut short
        list(read_log(path, strict=True))


def test_an_unwritable_log_folder_and_a_full_disk_leave_the_run_going(tmp_path: Path) -> None:
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("x")
    for target in (blocker / "run.mcap", Path("/dev/full")):
        out = tmp_path / "summary.json"
        proc = subprocess.run(
            [sys.executable, "-m", "hil", "sim", "--headless", "--duration", "30", "--log", str(target),
             "--summary-json", str(out)],
            cwd=REPO, capture_output=True, text=True, timeout=120,
        )
        assert "Traceback" not in proc.stderr
        summary = json.loads(out.read_text())
        assert summary["sim_time_s"] == 30.0 and summary["final_state"] == "Tracking"  # the run went on
        assert summary["log"]["ok"] is False and str(target) in summary["log"]["error"]
        assert summary["log_events"] and str(target) in summary["log_events"][0]["error"]
        said = [line for line in proc.stderr.splitlines() if str(target) in line]
        assert len(said) == 1, proc.stderr  # said once, where it happened
        if target == Path("/dev/full"):  # a write that fails mid-run: said on the tick it is seen, not at the end
            at = re.search(r"t=([0-9.]+) s: FIELD LOG FAILED", said[0])
            assert at is not None and float(at.group(1)) == pytest.approx(summary["log_events"][0]["t"], abs=0.01)
            # (lockstep outruns the writer process: its report comes some simulated seconds after the failure)
            assert float(at.group(1)) < summary["sim_time_s"] - 1.0, said[0]


def test_a_run_logs_into_the_repositorys_logs_folder_unless_told_otherwise(monkeypatch, tmp_path: Path) -> None:
    monkeypatch.delenv("HIL_LOGS_DIR", raising=False)
    assert default_log_path().parent == REPO / "logs"  # (compiled too, where __file__ is the library's)
    monkeypatch.setenv("HIL_LOGS_DIR", str(tmp_path))
    assert default_log_path().parent == tmp_path


def test_a_missing_or_foreign_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(LogReadError, match="file not found"):
        list(read_log(tmp_path / "nope.mcap"))
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"$GPGGA,not an mcap file\r\n")
    with pytest.raises(LogReadError, match="not an MCAP log"):
        list(read_log(foreign))
    # hil replay takes other tools' recordings too (hil.record.imports): an NMEA capture is one of them,
    # a file of no known kind is a clear one-line error.
    binary = tmp_path / "picture.mcap"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    proc = subprocess.run([sys.executable, "-m", "hil", "replay", str(binary), "--headless", "--no-log"],
                          cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and str(binary) in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_replay_draws_a_progress_bar_on_a_terminal_and_replays_the_same(recorded, monkeypatch) -> None:
    import io

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    path, _ = recorded
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    result = replay_log(path, progress=True)
    assert result["divergence"]["exact"]
    assert "hil replay [" in terminal.getvalue() and "100.0%" in terminal.getvalue()


def test_a_file_where_the_logs_folder_would_be_is_named_as_not_a_directory(tmp_path: Path) -> None:
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    log = LogWriter(blocker / "run.mcap")
    log.close()
    assert log.error == f"cannot create the log {blocker / 'run.mcap'}: {blocker} is a file, not a directory"
