"""Users' files that are not what a reader reads (common.user_input): every command says so in one
line naming the file and the reason, exit 2, without blocking on a pipe or reading a device."""

from __future__ import annotations

import datetime
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from common.user_input import SHOWN_CHARS, UserFileError, open_user_file, read_user_file, show_value

REPO = Path(__file__).resolve().parents[1]

FIFO = "is a named pipe (FIFO), not a regular file"
LOOP = "a symlink loop (too many levels of symbolic links)"
DEVICE = "is a device, not a regular file"


# ------------------------------------------------------------------------------- the helper
@pytest.fixture
def odd_files(tmp_path: Path) -> dict[str, Path]:
    """A named pipe, a symlink to itself and a directory."""
    fifo, loop, folder = tmp_path / "fifo", tmp_path / "loop", tmp_path / "folder"
    os.mkfifo(fifo)
    loop.symlink_to(loop.name)
    folder.mkdir()
    return {"fifo": fifo, "loop": loop, "folder": folder}


def test_each_kind_of_path_that_is_no_file_is_named(odd_files: dict[str, Path], tmp_path: Path) -> None:
    expected = {"fifo": FIFO, "loop": LOOP, "folder": "is a directory, not a plan file"}
    for name, reason in expected.items():
        with pytest.raises(UserFileError) as info:
            read_user_file(odd_files[name], 100, "plan file")  # the pipe has no writer: it must not wait
        assert (info.value.reason, str(info.value)) == (reason, f"{odd_files[name]}: {reason}")
    with pytest.raises(UserFileError, match=f"^/dev/zero: {DEVICE}$"):
        read_user_file("/dev/zero", 100)
    with pytest.raises(UserFileError, match="file not found$"):
        read_user_file(tmp_path / "nope", 100)
    with pytest.raises(UserFileError, match="a part of the path is a file, not a directory$"):
        (tmp_path / "f").write_text("x")
        read_user_file(tmp_path / "f" / "g", 100)


def test_a_socket_and_a_nul_byte_are_named(tmp_path: Path) -> None:
    path = tmp_path / "s"
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(path))
        with pytest.raises(UserFileError, match="is a socket, not a regular file$"):
            open_user_file(path)
    with pytest.raises(UserFileError) as info:
        open_user_file("a\0b")
    assert str(info.value) == "a\\u0000b: the file name holds a NUL byte"


def test_a_file_over_the_limit_is_refused_unread(tmp_path: Path) -> None:
    big = tmp_path / "big"
    with big.open("wb") as f:
        f.truncate(2 << 20)  # sparse
    with pytest.raises(UserFileError, match=r"larger than 1 MiB: not a config file$"):
        read_user_file(big, 1 << 20, "config file")
    assert read_user_file(big, 2 << 20) == bytes(2 << 20)


def test_values_are_shown_with_their_type_in_words_and_clipped() -> None:
    assert show_value("abc") == 'a string "abc"'
    assert show_value(datetime.date(1979, 5, 27)) == "a date 1979-05-27"
    assert show_value(["serial:/dev/null:abc"]) == 'a list ["serial:/dev/null:abc"]'
    assert show_value(True) == "a boolean true"
    assert show_value({"a": 1}) == "a table {a = 1}"
    long = show_value("A" * 100_000)
    assert long.endswith("... (100000 characters)") and len(long) < SHOWN_CHARS + 40
    assert "\n" not in show_value("two\nlines")


# ---------------------------------------------------------------------------- the commands
def run_hil(*args: str) -> subprocess.CompletedProcess[str]:
    # (the timeout only keeps a regression, a blocked open, from hanging the suite)
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300)


def assert_one_line(proc: subprocess.CompletedProcess[str], *needles: str) -> str:
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


SIM = ("sim", "--headless", "--no-log", "--duration", "1")
COMMANDS = {
    "config": lambda p, out: (*SIM, "--config", str(p)),
    "mission": lambda p, out: (*SIM, "--mission", str(p)),
    "replay": lambda p, out: ("replay", str(p), "--headless", "--no-log"),
    "report": lambda p, out: ("report", str(p), "-o", str(out)),
    "export": lambda p, out: ("export", str(p), "--csv", str(out)),
    "check-nmea": lambda p, out: ("check-nmea", str(p)),
}


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("kind, reason", [("fifo", FIFO), ("loop", LOOP)])
def test_every_reader_refuses_a_pipe_and_a_loop_at_once(odd_files, tmp_path, command, kind, reason) -> None:
    path = odd_files[kind]
    proc = run_hil(*COMMANDS[command](path, tmp_path / "out"))
    assert_one_line(proc, f"{path}: ", reason)  # (the mission's line has "file: " between them)


@pytest.mark.parametrize("command", ["config", "replay", "check-nmea"])
def test_a_device_is_refused_unread(tmp_path, command) -> None:
    """``--config /dev/zero`` read it whole until the machine ran out of memory."""
    assert_one_line(run_hil(*COMMANDS[command](Path("/dev/zero"), tmp_path / "out")), f"/dev/zero: {DEVICE}")


@pytest.mark.parametrize("command, what", [("replay", "log"), ("check-nmea", "capture file")])
def test_a_directory_is_named_as_one(odd_files, tmp_path, command, what) -> None:
    folder = odd_files["folder"]
    proc = run_hil(*COMMANDS[command](folder, tmp_path / "out"))
    assert_one_line(proc, f"{folder}: is a directory, not a {what}")


def test_a_base_that_is_a_pipe_names_the_config_holding_the_base_key(odd_files, tmp_path) -> None:
    leaf = tmp_path / "leaf.toml"
    leaf.write_text('base = "fifo"\n')
    proc = run_hil(*SIM, "--config", str(leaf))
    assert_one_line(proc, f'{leaf}: base: "fifo" ({odd_files["fifo"]}): {FIFO}')


def test_a_long_set_value_is_clipped(tmp_path) -> None:
    proc = run_hil(*SIM, "--set", "observers.smo.psi.eta=" + "A" * 100_000)
    line = assert_one_line(proc, "observers.smo.psi.eta", 'expected a number, got a string "AAAA',
                           "(100000 characters)")
    assert len(line) < 200


# ------------------------------------------------------- one cause, one line in every tool
@pytest.fixture(scope="module")
def short_logs(tmp_path_factory) -> dict[str, Path]:
    """An empty log (a run killed as its writer started) and one cut inside its first chunk."""
    folder = tmp_path_factory.mktemp("logs")
    whole = folder / "whole.mcap"
    subprocess.run([sys.executable, "-m", "hil", "sim", "--headless", "--duration", "2", "--log", str(whole)],
                   cwd=REPO, capture_output=True, timeout=300)  # (exit 1: the mission is not done in 2 s)
    assert whole.stat().st_size > 5000
    empty, cut = folder / "empty.mcap", folder / "cut.mcap"
    empty.write_bytes(b"")
    cut.write_bytes(whole.read_bytes()[:5000])  # the first chunk is longer (about half a second of a run)
    return {"empty": empty, "cut": cut}


@pytest.mark.parametrize("kind, reason", [
    ("empty", "empty file"),
    ("cut", "the log is cut short before the end of its first chunk, which holds the run's header"),
])
def test_replay_report_and_export_give_one_cause_the_same_line(short_logs, tmp_path, kind, reason) -> None:
    path = short_logs[kind]
    said = {}
    for command in ("replay", "report", "export"):
        said[command] = assert_one_line(run_hil(*COMMANDS[command](path, tmp_path / command)), f"{path}: {reason}")
    assert len({line.split(": ", 1)[1] for line in said.values()}) == 1  # the same after "hil report: " etc.


def test_the_core_refuses_a_mission_or_a_profile_that_is_a_pipe_without_waiting(odd_files: dict[str, Path]) -> None:
    """The cockpit's `l` key and its `mode prescribed:profile_file=...` reach the running core: a pipe
    there must not stop the loop (it waited for a writer, with the amplifiers enabled)."""
    from hil.sim.config import load_config
    from hil.sim.harness import build_sim_core
    from supervisor.mission import MissionError, load_plan
    from supervisor.modes import ModeError, load_profile

    cfg = load_config(None)
    harness = build_sim_core(cfg, load_plan(REPO / "configs" / "missions" / "default.plan"), 1, 1)
    try:
        with pytest.raises(MissionError, match="named pipe"):
            harness.core.load_mission(odd_files["fifo"])
    finally:
        harness.close()
    with pytest.raises(ModeError, match="named pipe"):
        load_profile(odd_files["fifo"])
    garbled = odd_files["folder"] / "profile.csv"
    garbled.write_bytes(b"t,throttle_deg,steering_deg\n0,\xff,0\n")
    with pytest.raises(ModeError, match="not UTF-8 text"):
        load_profile(garbled)
