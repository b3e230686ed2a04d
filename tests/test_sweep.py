"""``hil sweep`` end to end on a few short rows: the embedded Dask cluster and one joined with
``--address`` (``dask scheduler`` + ``dask worker``), a row bit for bit the summary of the
``hil sim`` command the table gives for it, resume, a row that times out, bad input (exit 2, one
line, nothing run)."""

from __future__ import annotations

import csv
import json
import os
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from hil.sim.headless import WALL_CLOCK_FIELDS
from hil.sim.missions_gen import generate, write_plan
from hil.sweep.engines import WORKER_ENV
from hil.sweep.grid import reproduction
from hil.sweep.table import Journal

REPO = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(REPO), **WORKER_ENV}
SET = "supervisor.heading.lambda_h=0.3,0.45"
SHORT = ["--set", "scenario.stop_after_done_s=0"]  # end at Done: a swept key with one value


def hil(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=REPO, env=ENV, capture_output=True, text=True,
                          timeout=timeout)


def rows_of(directory: Path) -> list[dict]:
    return pq.read_table(directory / "runs.parquet").to_pylist()


def journal_lines(directory: Path) -> int:
    return len((directory / "rows.jsonl").read_text().splitlines())


@pytest.fixture(scope="module")
def short_plan(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One 30 m leg: a complete mission in ~70 simulated seconds (most of it the initial-heading leg)."""
    path = tmp_path_factory.mktemp("missions") / "short.plan"
    write_plan(path, generate("zigzag", heading=0.0, leg_length=30.0, count=1))
    return path


@pytest.fixture(scope="module")
def embedded(short_plan: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, subprocess.CompletedProcess[str]]:
    out = tmp_path_factory.mktemp("sweep")
    proc = hil("sweep", "--missions", str(short_plan), "--seeds", "1-2", "--sea-states", "1", "--set", SET, *SHORT,
               "--keep-summaries", "--no-progress", "-o", str(out))
    return out, proc


def test_embedded_sweep_writes_one_row_per_run(embedded) -> None:
    out, proc = embedded
    assert proc.returncode == 0, proc.stderr
    rows = rows_of(out)
    assert len(rows) == 4 and len({r["key"] for r in rows}) == 4
    assert sorted((r["seed"], r["set.supervisor.heading.lambda_h"]) for r in rows) == [(1, 0.3), (1, 0.45), (2, 0.3), (2, 0.45)]
    for r in rows:
        assert r["exit_code"] == 0 and r["status"] == "ok" and r["failsafe_count"] == 0 and r["sea_state"] == 1
        assert r["tracking.cross_track_rms_m"] > 0 and r["observers.smo.position_rmse_m"] > 0
        assert r["mission"] == "short" and "--set supervisor.heading.lambda_h=" in r["command"]
        assert r["stopped_by"] == "done"
    with (out / "runs.csv").open() as f:
        table = list(csv.DictReader(f))
    assert [t["key"] for t in table] == [r["key"] for r in rows]
    assert {t["stopped_by"] for t in table} == {"done"}  # why each run stopped (the ceiling, a timeout: not done)
    assert float(table[0]["tracking.cross_track_rms_m"]) == rows[0]["tracking.cross_track_rms_m"]
    # Two gains of the heading SMC: different runs, not one run copied.
    by = {(r["seed"], r["set.supervisor.heading.lambda_h"]): r["tracking.heading_error_rms_deg"] for r in rows}
    assert by[(1, 0.3)] != by[(1, 0.45)]
    report = (out / "report.html").read_text()
    assert report.count("<img") >= 3 and "Worst runs" in report and "hil sim --headless" in report


def test_a_row_is_its_hil_sim_command_bit_for_bit(embedded) -> None:
    out, _ = embedded
    row = max(rows_of(out), key=lambda r: (r["seed"], r["set.supervisor.heading.lambda_h"]))  # a sample row
    argv = row["command"].split()
    assert argv[:3] == ["hil", "sim", "--headless"]
    summary_json = out / "direct.json"
    proc = hil(*argv[1:], "--summary-json", str(summary_json))
    assert proc.returncode == 0, proc.stderr
    direct = json.loads(summary_json.read_text())
    swept = json.loads((out / "summaries" / f"{row['key']}.json").read_text())
    strip = lambda s: {k: v for k, v in s.items() if k not in WALL_CLOCK_FIELDS}  # noqa: E731
    assert strip(swept) == strip(direct)
    assert row["tracking.cross_track_rms_m"] == direct["tracking"]["cross_track_rms_m"]


def test_resume_runs_only_the_missing_rows(embedded, short_plan: Path) -> None:
    out, _ = embedded
    before = journal_lines(out)
    again = hil("sweep", "--missions", str(short_plan), "--seeds", "1-2", "--sea-states", "1", "--set", SET, *SHORT,
                "--no-progress", "-o", str(out))
    assert again.returncode == 0, again.stderr
    assert "4 runs, 4 already in" in again.stderr and "to run" in again.stderr and journal_lines(out) == before
    more = hil("sweep", "--missions", str(short_plan), "--seeds", "1-3", "--sea-states", "1", *SHORT,
               "--set", "supervisor.heading.lambda_h=0.3", "--no-progress", "-o", str(out))
    assert more.returncode == 0, more.stderr
    assert "3 runs, 2 already in" in more.stderr and journal_lines(out) == before + 1
    assert sorted(r["seed"] for r in rows_of(out)) == [1, 2, 3]  # the table is the sweep asked for


def test_a_row_that_times_out_is_a_row_with_its_error(tmp_path: Path) -> None:
    # A survey of 20 km (some 8 000 simulated s) cannot finish in 1 s of wall-clock time: the stack
    # runs at a few hundred times real time.
    long_plan = tmp_path / "long.plan"
    write_plan(long_plan, generate("lawnmower", heading=0.0, line_length=2000.0, spacing=40.0, count=10))
    proc = hil("sweep", "--missions", str(long_plan), "--seeds", "1", "--timeout", "1", "--no-progress",
               "-o", str(tmp_path / "sweep"))
    assert proc.returncode == 1, proc.stderr
    (row,) = rows_of(tmp_path / "sweep")
    assert row["status"] == "timeout" and row["exit_code"] == 1 and "timeout" in row["error"]
    assert 0 < row["sim_time_s"] < 4000
    assert "1 runs timed out, crashed or hung: --retry-errors reruns them" in proc.stderr, proc.stderr
    again = hil("sweep", "--missions", str(long_plan), "--seeds", "1", "--timeout", "30", "--no-progress",
                "-o", str(tmp_path / "sweep"))  # nothing to run: the row is the journal's
    assert again.returncode == 1 and "1 already in" in again.stderr
    assert "(1 of them in an earlier run into" in again.stderr and "--retry-errors reruns them" in again.stderr, again.stderr


def test_generated_missions_are_rows_and_files(tmp_path: Path) -> None:
    proc = hil("sweep", "--generate", "polygon:2", "--seeds", "1", "--set", "scenario.duration_s=5",
               "--no-progress", "-o", str(tmp_path))
    assert proc.returncode == 1, proc.stderr  # 5 simulated seconds: no mission is completed
    rows = rows_of(tmp_path)
    assert sorted(r["mission"] for r in rows) == ["polygon-1", "polygon-2"]
    assert all(r["status"] == "incomplete" and r["sim_time_s"] == 5.0 for r in rows)
    for r in rows:  # the row's command runs the file that was written
        assert Path(r["mission_path"]).is_file() and f"--mission {r['mission_path']}" in r["command"]
    assert rows[0]["mission_sha"] != rows[1]["mission_sha"]
    # and its mission command writes that file again, byte for byte, where the sweep wrote it
    row = rows[1]
    written = Path(row["mission_path"]).read_bytes()
    Path(row["mission_path"]).unlink()
    argv = shlex.split(row["mission_command"])
    assert argv[:3] == ["hil", "missions", "generate"] and argv[-2:] == ["-o", row["mission_path"]]
    regenerated = hil(*argv[1:])
    assert regenerated.returncode == 0, regenerated.stderr
    assert Path(row["mission_path"]).read_bytes() == written
    assert reproduction(row) == f"{row['mission_command']} && {row['command']}"


def test_generated_seeds_are_1_to_n_or_a_range() -> None:
    from hil.sweep.command import _generator_seeds
    from hil.sweep.grid import GridError

    assert list(_generator_seeds("x:3", "3") or []) == [1, 2, 3]
    assert list(_generator_seeds("x:11-13", "11-13") or []) == [11, 12, 13]
    assert list(_generator_seeds("x:7-7", "7-7") or []) == [7]
    for bad in ("", "0-3", "a-b", "-3", "3-", "1.5"):
        assert _generator_seeds("x:" + bad, bad) is None, bad
    for empty in ("0", "4-2"):  # as --seeds says it
        with pytest.raises(GridError, match=rf"--generate x:{empty}: '{empty}' is an empty range"):
            _generator_seeds("x:" + empty, empty)


@pytest.mark.parametrize("args, message", [
    (["--seeds", "1-100000000"], r"--seeds: the sweep would plan 100000000 runs, more than the 1000000"),
    (["--seeds", "1-1000", "--sea-states", "0", "1", "2", "3", "--set", "scenario.duration_s=1,2,3,4,5,6,7,8,9,10,11,12,"
      "13,14,15,16,17,18,19,20,21,22,23,24,25,26,27,28,29,30,31,32,33,34,35,36,37,38,39,40,41,42,43,44,45,46,47,48,"
      "49,50,51,52,53,54,55,56,57,58,59,60,61,62,63,64,65,66,67,68,69,70,71,72,73,74,75,76,77,78,79,80,81,82,83,84,"
      "85,86,87,88,89,90,91,92,93,94,95,96,97,98,99,100,101,102,103,104,105,106,107,108,109,110,111,112,113,114,115,"
      "116,117,118,119,120,121,122,123,124,125,126,127,128,129,130,131,132,133,134,135,136,137,138,139,140,141,142,"
      "143,144,145,146,147,148,149,150,151,152,153,154,155,156,157,158,159,160,161,162,163,164,165,166,167,168,169,"
      "170,171,172,173,174,175,176,177,178,179,180,181,182,183,184,185,186,187,188,189,190,191,192,193,194,195,196,"
      "197,198,199,200,201,202,203,204,205,206,207,208,209,210,211,212,213,214,215,216,217,218,219,220,221,222,223,"
      "224,225,226,227,228,229,230,231,232,233,234,235,236,237,238,239,240,241,242,243,244,245,246,247,248,249,250,251"],
     r"1 missions x 251 --set combinations x 4 sea states x 1000 seeds: the sweep would plan 1004000 runs"),
    (["--generate", "random:5-1"], r"--generate random:5-1: '5-1' is an empty range"),
    (["--generate", "random:1-100000000"], r"--generate random:1-100000000: the sweep would plan 100000000 runs"),
])
def test_a_sweep_too_big_or_empty_is_refused_before_it_is_built(tmp_path: Path, args: list[str], message: str) -> None:
    import argparse
    import re

    from hil.sweep.command import configure_parser, run

    parser = argparse.ArgumentParser()
    configure_parser(parser)
    t0 = time.monotonic()
    with pytest.MonkeyPatch.context() as mp:
        err: list[str] = []
        mp.setattr(sys, "stderr", type("E", (), {"write": lambda self, s: err.append(s), "flush": lambda self: None})())
        assert run(parser.parse_args([*args, "--no-progress", "-o", str(tmp_path / "out")])) == 2
    assert time.monotonic() - t0 < 20.0
    text = "".join(err)
    assert text.count("\n") == 1 and re.search(message, text), text
    assert not (tmp_path / "out").exists()


def test_a_sweep_into_a_file_is_refused_first(tmp_path: Path) -> None:
    existing = tmp_path / "existing"
    existing.write_text("x")
    proc = hil("sweep", "--seeds", "1-100000000", "-o", str(existing))
    assert proc.returncode == 2 and proc.stderr.strip().splitlines() == [f"hil: -o {existing}: exists and is not a directory"]


def test_a_mission_files_reproduction_is_its_hil_sim_command() -> None:
    row = {"command": "hil sim --headless --mission a.plan --seed 1 --sea-state 0 --no-log", "mission_command": ""}
    assert reproduction(row) == row["command"]
    assert reproduction({"command": row["command"]}) == row["command"]  # a table from before the column


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, within_s: float = 30.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < within_s:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            return
        except OSError:
            time.sleep(0.2)
    raise AssertionError(f"dask scheduler not listening on {port} after {within_s} s")


def test_a_sweep_through_address_on_a_cluster_started_by_dask_itself(embedded, short_plan: Path, tmp_path: Path) -> None:
    bin_dir = Path(sys.executable).parent
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for_port(port)
        procs.append(subprocess.Popen([str(bin_dir / "dask"), "worker", address, "--nworkers", "2", "--nthreads", "1",
                                       "--no-dashboard"], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        proc = hil("sweep", "--missions", str(short_plan), "--seeds", "1-2", "--sea-states", "1", "--set", SET, *SHORT,
                   "--address", address, "--no-progress", "-o", str(tmp_path))
        assert proc.returncode == 0, proc.stderr
        assert f"on dask at {address}" in proc.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    joined = {r["key"]: r for r in rows_of(tmp_path)}
    local = Journal(embedded[0]).rows  # every row the embedded cluster ran (its table is the last sweep's)
    assert joined.keys() <= local.keys() and len(joined) == 4
    wall = {"run_wall_s", "wall_time_s", "realtime_factor"}

    def same(row: dict) -> dict:  # a table has the union of the columns: None where a run has no such field
        return {k: v for k, v in row.items() if k not in wall and not k.startswith("loop.") and v is not None}

    for key, row in joined.items():  # the same rows, the same numbers, on the other cluster
        assert same(row) == same(local[key])


def test_joining_no_cluster_is_bad_input(tmp_path: Path, short_plan: Path) -> None:
    proc = hil("sweep", "--missions", str(short_plan), "--address", f"tcp://127.0.0.1:{_free_port()}",
               "--no-progress", "-o", str(tmp_path / "x"), timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr  # before the plan line
    assert "cannot reach the Dask scheduler" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()


def _listener(answer: bytes | None) -> tuple[socket.socket, int]:
    """A TCP listener on a free port that is no Dask scheduler: it sends ``answer`` to each
    connection (an HTTP reply, garbage), or nothing at all (None), and keeps it open."""
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    kept: list[socket.socket] = []

    def serve() -> None:
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            kept.append(conn)
            if answer is not None:
                try:
                    conn.recv(65536)
                    conn.sendall(answer)
                except OSError:
                    pass

    threading.Thread(target=serve, daemon=True).start()
    return srv, srv.getsockname()[1]


@pytest.mark.parametrize("kind", ["notanaddress", "http", "silent", "http-server", "garbage"])
def test_an_address_that_is_no_dask_scheduler_is_one_line_and_exit_2(tmp_path: Path, short_plan: Path,
                                                                       kind: str) -> None:
    answers = {"silent": None, "http-server": b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n",
               "garbage": bytes(range(256)) * 64}
    srv, port = _listener(answers[kind]) if kind in answers else (None, _free_port())
    address = {"notanaddress": "notanaddress", "http": f"http://127.0.0.1:{port}"}.get(kind, f"tcp://127.0.0.1:{port}")
    try:  # the subprocess's timeout is the bound: a hang fails the test
        proc = hil("sweep", "--missions", str(short_plan), "--address", address, "--no-progress",
                   "-o", str(tmp_path / "x"), timeout=90)
    finally:
        if srv is not None:
            srv.close()
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"hil: --address {address}: ") and "Traceback" not in proc.stderr, proc.stderr
    said = lines[0].split(": ", 2)[2]
    assert said.startswith("not a Dask address" if kind in ("notanaddress", "http") else
                           ("something listens there but does not answer", "what answers there is not a Dask")), said
    assert not (tmp_path / "x").exists()


def test_jobs_with_address_is_refused(tmp_path: Path) -> None:
    proc = hil("sweep", "--jobs", "2", "--address", "tcp://127.0.0.1:8786", "-o", str(tmp_path / "x"), timeout=60)
    assert proc.returncode == 2 and "--jobs sizes the embedded cluster" in proc.stderr and not (tmp_path / "x").exists()


@pytest.mark.parametrize("args,needle", [
    (["--set", "supervisor.heading.lambda_q=1,2"], "supervisor.heading.lambda_q: unknown key"),
    (["--set", "supervisor.heading.lambda_h=0.5,abc"], 'expected a number, got a string "abc"'),
    (["--set", "loop.rate_hz=100,5000"], "outside the allowed range"),
    (["--set", "scenario.seed=1,2"], "scenario.seed is swept with --seeds, not --set"),
    (["--set", "scenario.sea_state=1,2"], "scenario.sea_state is swept with --sea-states, not --set"),
    (["--set", "scenario.duration_s"], "expected KEY=V1,V2"),
    (["--set", "scenario.duration_s=10,"], "an empty value"),
    (["--seeds", "5-2"], "empty range"),
    (["--sea-states", "7"], "not a sea state"),
    (["--generate", "spiral:2"], "--generate"),
    (["--generate", "polygon:4-2"], "--generate polygon:4-2: '4-2' is an empty range"),
    (["--missions", "nope.plan"], "nope.plan"),
])
def test_bad_input_exits_2_with_one_line_before_anything_runs(tmp_path: Path, args: list[str], needle: str) -> None:
    out = tmp_path / "out"
    proc = hil("sweep", *args, "-o", str(out), timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert not out.exists()


def test_a_worker_running_other_code_answers_the_row_without_running_it(short_plan: Path) -> None:
    """A worker of another checkout, or of the other build (compiled / pure Python), must not run a
    row: its records would not unpickle, or its numbers would be labelled with the client's code."""
    import pickle

    from hil.sim.config import load_config
    from hil.sweep.task import row_code, run_row

    version, is_compiled = row_code()
    config = pickle.dumps(load_config())
    for other, named in (((version, not is_compiled), "pure Python"), (("0" * 12, is_compiled), "code 000000000000")):
        out = run_row(config, other, short_plan.read_text(), str(short_plan), 1, 0, None)
        assert out["status"] == "other_code" and out["summary"] is None and out["exit_code"] == 1
        assert "this worker runs other code" in out["error"] and named in out["error"], out["error"]


def _misbehave(config, code, text, source, seed, sea_state, timeout_s):  # shipped to the workers by value
    if seed == 1:  # hangs without ticking: only the sweep's hard limit ends it
        time.sleep(3600)
    if seed == 2:  # takes its worker process down
        os._exit(3)
    return {"exit_code": 0, "status": "ok", "summary": None, "error": None, "run_wall_s": 0.0}  # a good run


def test_a_hung_run_and_a_dead_worker_are_rows_and_the_sweep_goes_on(tmp_path: Path, short_plan: Path) -> None:
    import cloudpickle

    from hil.sweep import command
    from hil.sweep.grid import build_rows, load_missions

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    rows = build_rows(None, load_missions([short_plan]), [1, 2, 3], [1], [("scenario.stop_after_done_s", ["0"])])
    journal = Journal(tmp_path)
    t0 = time.monotonic()
    # The hard limit (2 x 1 s + 12 s) counts from submission: the good row may wait for the dead worker's restart.
    command.execute(rows, "dask", None, 2, 1.0, journal, None, command.Progress(3, sys.stderr, False),
                    fn=_misbehave, grace_s=12.0)
    journal.close()
    status = {journal.rows[r.key]["seed"]: journal.rows[r.key]["status"] for r in rows}
    assert status == {1: "hung", 2: "crashed", 3: "ok"}, status
    assert "KilledWorker" in journal.rows[rows[1].key]["error"]
    assert time.monotonic() - t0 < 120


@pytest.mark.parametrize("item,needle", [("scenario.bogus=1", "scenario.bogus: unknown key"),
                                         ("scenario.duration_s=abc", "expected a number"),
                                         ("scenario.duration_s", "expected KEY=VALUE")])
def test_hil_sim_set_is_checked_as_the_config_file(item: str, needle: str) -> None:
    proc = hil("sim", "--headless", "--no-log", "--set", item, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and needle in proc.stderr, proc.stderr


def test_report_tells_apart_missions_that_share_a_file_name() -> None:
    from hil.sweep.report import mission_labels

    rows = [{"mission": "same", "mission_path": "d1/same.plan", "mission_sha": "aaaa1111"},
            {"mission": "same", "mission_path": "d2/same.plan", "mission_sha": "bbbb2222"},
            {"mission": "same", "mission_path": "d1/same.plan", "mission_sha": "aaaa1111"},
            {"mission": "other", "mission_path": "d1/other.plan", "mission_sha": "cccc3333"},
            {"mission": "same", "mission_path": "x/d1/same.plan", "mission_sha": "dddd4444"}]
    labels = mission_labels(rows)
    assert len(set(labels.values())) == len(labels) == 4
    assert labels["d1/other.plan"] == "other"
    assert mission_labels(rows[:2]) == {"d1/same.plan": "d1/same", "d2/same.plan": "d2/same"}
    assert labels["x/d1/same.plan"] == "same-dddd4444"


def test_a_torn_last_journal_line_does_not_swallow_the_next_row(tmp_path: Path) -> None:
    first = {"key": "a", "status": "ok", "exit_code": 0}
    (tmp_path / "rows.jsonl").write_text(json.dumps(first) + "\n" + json.dumps({"key": "b", "status": "ok"})[:-9])
    journal = Journal(tmp_path)
    assert set(journal.rows) == {"a"}  # the torn line is skipped
    journal.add({"key": "c", "status": "ok", "exit_code": 0})
    journal.close()
    assert set(Journal(tmp_path).rows) == {"a", "c"}


def test_reused_rows_take_this_sweeps_names_and_twin_files_are_both_listed(tmp_path: Path, short_plan: Path) -> None:
    missions = tmp_path / "m"
    missions.mkdir()
    (missions / "old-name.plan").write_text(short_plan.read_text())
    out = tmp_path / "out"
    first = hil("sweep", "--missions", str(missions), "--seeds", "1", "--sea-states", "1", *SHORT, "--no-progress",
                "-o", str(out))
    assert first.returncode == 0, first.stderr
    (missions / "old-name.plan").rename(missions / "new-name.plan")
    (missions / "twin.plan").write_text(short_plan.read_text())
    again = hil("sweep", "--missions", str(missions), "--seeds", "1", "--sea-states", "1", *SHORT, "--no-progress",
                "-o", str(out))
    assert again.returncode == 0, again.stderr
    assert "2 runs, 2 already in" in again.stderr and "0 to run" in again.stderr and journal_lines(out) == 1
    assert "are the same mission" in again.stderr
    rows = rows_of(out)
    assert sorted(r["mission"] for r in rows) == ["new-name", "twin"] and len({r["key"] for r in rows}) == 1
    for r in rows:  # the names, paths and commands of this sweep; the numbers of the one run
        assert r["mission_path"] == str(missions / f"{r['mission']}.plan") and f"--mission {r['mission_path']}" in r["command"]
        assert r["tracking.cross_track_rms_m"] == rows[0]["tracking.cross_track_rms_m"]
    with (out / "runs.csv").open() as f:
        assert [t["mission"] for t in csv.DictReader(f)] == [r["mission"] for r in rows]
    assert "old-name" not in (out / "report.html").read_text()


def test_ctrl_c_writes_the_tables_of_the_rows_finished_and_exits_130(tmp_path: Path, short_plan: Path) -> None:
    import signal

    out = tmp_path / "out"
    args = ["sweep", "--missions", str(short_plan), "--seeds", "1-40", "--sea-states", "1", *SHORT, "--no-progress",
            "-o", str(out)]
    # A new session: the SIGINT goes to the whole process group, as a terminal's Ctrl+C does (the workers too).
    proc = subprocess.Popen([sys.executable, "-m", "hil", *args], cwd=REPO, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        t0 = time.monotonic()
        while not ((out / "rows.jsonl").exists() and journal_lines(out) >= 1) and proc.poll() is None:
            assert time.monotonic() - t0 < 180, "no row finished"
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err, err
    done = journal_lines(out)
    assert 1 <= done < 40 and len(rows_of(out)) == done and (out / "runs.csv").is_file() and (out / "report.html").is_file()
    assert f"{done} of 40 rows in the tables" in err, err
    again = hil("sweep", *args[1:-2], "--seeds", "1-2", "-o", str(out))  # resume: what finished is not run again
    assert again.returncode == 0 and f"{2 - min(done, 2)} to run" in again.stderr, again.stderr


def test_a_cluster_without_workers_stops_the_sweep_and_leaves_its_rows_for_the_next(tmp_path: Path, short_plan: Path) -> None:
    from hil.sweep import command
    from hil.sweep.grid import build_rows, load_missions

    port = _free_port()
    sched = subprocess.Popen([str(Path(sys.executable).parent / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                              str(port), "--no-dashboard"], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_port(port)
        rows = build_rows(None, load_missions([short_plan]), [1, 2], [1], [])
        journal = Journal(tmp_path)
        # a 1 s timeout: without the no-worker stop, the rows would be "hung" 2 x 1 + 1 s after submission
        complete = command.execute(rows, "dask", f"tcp://127.0.0.1:{port}", None, 1.0, journal, None,
                                   command.Progress(2, sys.stderr, False), grace_s=1.0, no_workers_s=4.0)
        journal.close()
    finally:
        sched.terminate()
        sched.wait(timeout=30)
    assert complete is False
    assert Journal(tmp_path).rows == {}  # no row recorded: the next run runs them


def test_progress_is_redrawn_each_second_on_a_terminal_and_each_minute_in_a_pipe() -> None:
    import io

    from hil.sweep.command import Progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    now = [0.0]
    tty = Tty()
    p = Progress(10, tty, True, clock=lambda: now[0])
    for t in (0.5, 1.0, 1.6, 2.7):  # nothing finishes: the line still moves, once a second at most
        now[0] = t
        p.tick(waiting=t > 2)
    frames = tty.getvalue().split("\r\x1b[K")[1:]  # each frame clears the line it redraws
    assert len(frames) == 3 and "elapsed 0m02s" in frames[-1] and "waiting for workers" in frames[-1], frames
    assert "waiting" not in frames[1]
    pipe = io.StringIO()
    p = Progress(10, pipe, True, clock=lambda: now[0])
    for t in range(3, 200, 1):
        now[0] = float(t)
        p.tick()
    lines = pipe.getvalue().splitlines()
    assert len(lines) == 3 and all("\x1b" not in line and "0/10" in line for line in lines), lines


def test_a_worker_that_cannot_import_the_project_says_why_in_the_row(tmp_path: Path, short_plan: Path) -> None:
    from hil.sweep import command
    from hil.sweep.grid import build_rows, load_missions

    broken = tmp_path / "broken" / "hil"
    broken.mkdir(parents=True)
    (broken / "__init__.py").write_text('raise ImportError("this hil is broken")\n')
    bin_dir, port = Path(sys.executable).parent, _free_port()
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        _wait_for_port(port)
        procs.append(subprocess.Popen([str(bin_dir / "dask"), "worker", f"tcp://127.0.0.1:{port}", "--nthreads", "1",
                                       "--no-dashboard"], env={**ENV, "PYTHONPATH": str(broken.parent)}, cwd=tmp_path,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        rows = build_rows(None, load_missions([short_plan]), [1], [1], [])
        journal = Journal(tmp_path)
        assert command.execute(rows, "dask", f"tcp://127.0.0.1:{port}", None, 60.0, journal, None,
                               command.Progress(1, sys.stderr, False), no_workers_s=60.0)
        journal.close()
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            p.wait(timeout=30)
    (row,) = journal.rows.values()
    assert row["status"] == "other_code" and "ImportError: this hil is broken" in row["error"], row["error"]


def test_text_columns_are_text_in_parquet_even_when_all_empty(tmp_path: Path) -> None:
    import pyarrow as pa

    from hil.sweep.table import write_tables

    write_tables(tmp_path, [{"key": "a", "exit_code": 0, "status": "ok", "error": None, "stopped_by": None}])
    schema = pq.read_schema(tmp_path / "runs.parquet")
    assert schema.field("error").type == pa.string() and schema.field("stopped_by").type == pa.string()


def _grpc_like_listener() -> tuple[socket.socket, int]:
    """A listener that answers HTTP/2's preface with a SETTINGS frame, as a gRPC server (Ray's head) does."""
    return _listener(bytes([0, 0, 0, 4, 0, 0, 0, 0, 0]))


@pytest.mark.parametrize("kind", ["notanaddress", "http", "nothing", "silent", "http-server", "grpc"])
def test_a_ray_address_is_checked_before_ray_is_asked(kind: str) -> None:
    from hil.sweep.engines import EngineError, check_ray_address

    answers = {"silent": None, "http-server": b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n"}
    srv, port = (_grpc_like_listener() if kind == "grpc" else _listener(answers[kind]) if kind in answers
                 else (None, _free_port()))
    address = {"notanaddress": "notanaddress", "http": f"http://127.0.0.1:{port}"}.get(kind, f"127.0.0.1:{port}")
    try:
        if kind == "grpc":
            check_ray_address(address, timeout_s=5.0)  # a head's GCS port: accepted
            return
        with pytest.raises(EngineError) as caught:
            check_ray_address(address, timeout_s=0.5)
    finally:
        if srv is not None:
            srv.close()
    said = str(caught.value)
    assert said.startswith(f"--address {address}: ") and "\n" not in said, said
    expected = {"notanaddress": "not a Ray address", "http": "not a Ray address", "nothing": "cannot reach the Ray head",
                "silent": "does not answer as a Ray head", "http-server": "is not a Ray head"}[kind]
    assert expected in said, said


class _GoneEngine:
    """An engine whose cluster goes away after its first run: every later handle fails for that."""

    name = "ray"
    slots = 1

    class ClusterGone(Exception):
        pass

    def __init__(self, address: str | None, jobs: int | None) -> None:
        self.submitted = 0

    def submit(self, fn, *args):
        self.submitted += 1
        return self.submitted

    def wait(self, handles, timeout_s):
        return handles[:1]

    def result(self, handle):
        if handle > 1:
            raise self.ClusterGone("the local raylet died")
        return {"exit_code": 0, "summary": None}

    def kill(self, handle) -> None: ...
    def cancel(self, handle) -> None: ...

    def workers(self) -> int:
        return 1

    def gone(self, exc: BaseException) -> str | None:
        return f"{type(exc).__name__}: {exc}" if isinstance(exc, self.ClusterGone) else None

    def close(self) -> None: ...


def test_a_cluster_that_goes_away_stops_the_sweep_and_leaves_its_runs_for_the_next(
        tmp_path: Path, short_plan: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from hil.sweep import command, engines
    from hil.sweep.grid import build_rows, load_missions

    monkeypatch.setitem(engines.ENGINES, "ray", _GoneEngine)
    monkeypatch.setattr(command, "_table_row", lambda row, outcome: {"key": row.key, "exit_code": 0, "status": "ok"})
    rows = build_rows(None, load_missions([short_plan]), [1, 2, 3, 4], [1], [])
    journal = Journal(tmp_path)
    complete = command.execute(rows, "ray", None, None, 60.0, journal, None, command.Progress(4, sys.stderr, False))
    journal.close()
    assert complete is False
    assert list(journal.rows) == [rows[0].key]  # the one run that finished; the others not recorded as crashed
    err = capsys.readouterr().err
    assert "the ray cluster is gone (ClusterGone: the local raylet died): stopping; 3 runs not done" in err, err
