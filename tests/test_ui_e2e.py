"""End to end: ``hil sim`` with the UI in a detached tmux session (no TTY needed), F9 sent with
``tmux send-keys``, the core (a separate process) checked in Recovery over its socket and on the
captured pane; then Ctrl+Q ends the UI and the core with it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from hil.ui.client import SyncClient

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT = 90.0

pytestmark = pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed")


def _wait(pred, timeout: float = TIMEOUT, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while True:
        v = pred()
        if v:
            return v
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _tmux(*args: str, sock: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["tmux", "-L", sock, *args], capture_output=True, text=True, timeout=30)


def test_f9_in_tmux_puts_the_core_in_recovery():
    with tempfile.TemporaryDirectory(prefix="hil-e2e-") as d:
        core_sock = Path(d) / "core.sock"
        tmux_sock = f"hil-e2e-{os.getpid()}"
        cmd = f"cd {ROOT} && {sys.executable} -m hil sim --no-log --socket {core_sock}"
        env = {**os.environ, "TERM": "xterm-256color"}
        subprocess.run(["tmux", "-L", tmux_sock, "new-session", "-d", "-s", "hil", "-x", "120", "-y", "40", cmd],
                       check=True, env=env, timeout=30)
        client = None
        try:
            def pane() -> str:
                return _tmux("capture-pane", "-p", "-t", "hil", sock=tmux_sock).stdout

            _wait(lambda: "IDLE" in pane(), what="the UI showing IDLE")
            client = _wait(lambda: _connect(core_sock), what="the core's socket")
            # the UI's heartbeats reach the core (the operator-presence failsafe is watching)
            _wait(lambda: _snapshot(client).get("operator_age_s") is not None, what="the UI's heartbeat")
            _tmux("send-keys", "-t", "hil", "F9", sock=tmux_sock)
            snap = _wait(lambda: (lambda s: s if s.get("state") in ("Recovery", "Safe") else None)(_snapshot(client)),
                         what="the core in Recovery")
            assert snap["state"] in ("Recovery", "Safe")
            assert any(m["type"] == "estop" and m["state"] == "Recovery" for m in client.messages)
            _wait(lambda: "RECOVERY" in pane() or "SAFE" in pane(), what="the UI showing RECOVERY")
            _tmux("send-keys", "-t", "hil", "C-q", sock=tmux_sock)
            _wait(lambda: _tmux("has-session", "-t", "hil", sock=tmux_sock).returncode != 0, what="the UI to exit")
            _wait(lambda: not core_sock.exists(), what="the core to stop")
        finally:
            if client is not None:
                client.close()
            _tmux("kill-server", sock=tmux_sock)


def _connect(path: Path) -> SyncClient | None:
    try:
        return SyncClient(path)
    except OSError:
        return None


def _snapshot(c: SyncClient) -> dict:
    c.pump(0.1)
    return c.latest or {}
