"""Process launcher for the cockpit: the core in its own process, the Textual UI as its client.

* ``main_sim(args)``: ``hil sim`` (not headless): the core against the simulated boat on the wall
  clock at the loop rate, in a child process serving ``--socket``; the UI in this process.
* ``main_run(args)``: ``hil run --config FILE``: the same on the boat's configured ports.
* ``main_ui(args)``: ``hil ui``: a UI attached to a core that is already running.
* ``main_estop(args)``: ``hil estop``: a remote e-stop over the socket (exit 0 once the core is
  in Recovery or Safe).
* ``main_replay_ui(args)``: ``hil replay LOG`` (not headless): the same screens fed from a log.

The core process is ``python -m hil.launch core --spec FILE`` (``spawn_core``): it owns the loop
and safety.  The UI quitting stops it (SIGTERM: the actuators to 0 V, the ports closed, the log
closed).  A simulated boat's core also holds the read end of a lifeline pipe from this process,
so it ends when the UI dies or its terminal closes (SIGHUP) and says why in its log (this process
writes why on the lifeline as it goes: exit, SIGHUP, SIGTERM; a kill -9 says nothing); the boat's
core does not: its operator's heartbeat stops and the operator-presence failsafe takes it to
Recovery.  Its output goes to ``core.out`` beside the socket, since the UI owns the terminal (the
previous core's is kept as ``core.out.prev``).  The UI attaches to the core it started only.
"""

from __future__ import annotations

import argparse
import atexit
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from hil.core.process import already_running, core_spec, running_core, socket_path
from hil.core.protocol import prepare_socket_dir

CORE_START_TIMEOUT_S = 60.0


class CoreRunning(RuntimeError):
    """A core already serves the socket, or the core refused to start (the message is the one line to print)."""


# The write ends of the lifelines of the cores this process started: open for as long as it runs.
_LIFELINES: list[int] = []
_WORDS_INSTALLED = False


def _say_on_lifelines(word: bytes) -> None:
    """One byte on every lifeline (``hil.core.process.LIFELINE_WORDS``): why this process goes."""
    for fd in _LIFELINES:
        try:
            os.write(fd, word)
        except OSError:
            pass


def _on_fatal_signal(signum: int, frame: object) -> None:
    """SIGHUP (the terminal closed) or SIGTERM: say which on the lifelines, then die of it as before."""
    _say_on_lifelines(b"H" if signum == signal.SIGHUP else b"T")
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def _install_lifeline_words() -> None:
    """The first time this process starts a simulated core: its exit, SIGHUP and SIGTERM are said on
    the lifeline, so the core's log tells them from a kill -9 (which says nothing)."""
    global _WORDS_INSTALLED
    if _WORDS_INSTALLED:
        return
    _WORDS_INSTALLED = True
    atexit.register(_say_on_lifelines, b"X")
    try:
        for sig in (signal.SIGHUP, signal.SIGTERM):
            if signal.getsignal(sig) in (signal.SIG_DFL, None):
                signal.signal(sig, _on_fatal_signal)
    except ValueError:  # not the main thread: the exit is still said
        pass


def spawn_core(spec: dict[str, Any], *, stats_path: Path | None = None, output: Path | None = None,
               timeout: float = CORE_START_TIMEOUT_S) -> tuple[subprocess.Popen[bytes], Path]:
    """Start the core process and wait until its socket accepts; (process, its output file).
    A simulated boat's core gets the read end of a lifeline: it ends when this process does.
    A core that refuses to start in one line (exit 2: a device another process holds...) raises
    ``CoreRunning`` with that line."""
    sock = Path(spec["socket"])
    hello = running_core(sock)
    if hello is not None:
        raise CoreRunning(already_running(hello, sock))
    prepare_socket_dir(sock)
    out_path = output or sock.with_name("core.out")
    if out_path.exists():  # the previous core's log (its last line says why it stopped) is kept once
        out_path.replace(out_path.with_name(out_path.name + ".prev"))
    spec_path = sock.with_name(f"core-spec-{os.getpid()}.json")
    spec_path.write_text(json.dumps(spec), encoding="utf-8")
    cmd = [sys.executable, "-m", "hil.launch", "core", "--spec", str(spec_path)]
    if stats_path is not None:
        cmd += ["--stats-json", str(stats_path)]
    keep: tuple[int, ...] = ()
    if spec["kind"] == "sim":
        read_end, write_end = os.pipe()
        os.set_inheritable(read_end, True)
        cmd += ["--lifeline", str(read_end)]
        keep = (read_end,)
    out = open(out_path, "wb")  # noqa: SIM115 - the child's; closed here once it has it
    try:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True,  # the terminal's signals are the UI's, not the core's
                                pass_fds=keep)
    finally:
        out.close()
        if keep:
            os.close(keep[0])
            _LIFELINES.append(write_end)
            _install_lifeline_words()
    deadline = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            said = out_path.read_text(errors="replace").strip().splitlines()
            if proc.returncode == 2 and said and said[-1].startswith("hil: "):  # its one line (a device in use...)
                raise CoreRunning(said[-1])
            raise RuntimeError(f"the core exited ({proc.returncode}) before serving; see {out_path}:\n"
                               + out_path.read_text(errors="replace")[-2000:])
        if _serving(sock, proc.pid, out_path):
            return proc, out_path
        if time.monotonic() > deadline:
            stop_core(proc)
            raise RuntimeError(f"the core did not start serving {sock} within {timeout:.0f} s; see {out_path}")
        time.sleep(0.05)


def _serving(sock: Path, pid: int, out_path: Path) -> bool:
    try:
        text = out_path.read_text(errors="replace")
    except OSError:
        return False
    if f"(pid {pid}," not in text:
        return False  # an older core's socket, or not bound yet
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        s.connect(str(sock))
        return True
    except OSError:
        return False
    finally:
        s.close()


def stop_core(proc: subprocess.Popen[bytes], timeout: float = 15.0) -> int:
    """SIGTERM (the core makes the actuators safe and closes its log), SIGKILL if it hangs."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


# ---------------------------------------------------------------- entry points
def _run_app(app: Any) -> int:
    app.run()
    return int(app.return_code or 0)


def _main_with_core(args: argparse.Namespace, kind: str) -> int:
    from hil.ui.app import CockpitApp, LiveSource

    spec = core_spec(args, kind)
    try:
        proc, out_path = spawn_core(spec)
    except CoreRunning as exc:
        print(exc, file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"hil: {exc}", file=sys.stderr)
        return 2
    code = 0
    try:
        code = _run_app(CockpitApp(LiveSource(Path(spec["socket"]), core_pid=proc.pid)))  # that core only
    finally:
        stop_core(proc)
        tail = out_path.read_text(errors="replace").strip().splitlines()
        for line in tail[-3:]:
            print(line)
    return code


def main_sim(args: argparse.Namespace) -> int:
    return _main_with_core(args, "sim")


def main_run(args: argparse.Namespace) -> int:
    return _main_with_core(args, "boat")


def main_ui(args: argparse.Namespace) -> int:
    from hil.ui.app import CockpitApp, LiveSource

    return _run_app(CockpitApp(LiveSource(socket_path(args))))


def main_estop(args: argparse.Namespace) -> int:
    """A remote e-stop: send it, wait (5 s at most) for the core to say it acted."""
    from hil.ui.client import SyncClient

    path = socket_path(args)
    try:
        c = SyncClient(path, role="estop")
    except OSError as exc:
        print(f"hil: no core at {path} ({exc.strerror or exc})", file=sys.stderr)
        return 2
    try:
        c.event("estop", id="estop", pressed_mono_ns=time.monotonic_ns())
        msg = c.wait_for(lambda m: m["type"] == "estop", 5.0)
    except (OSError, TimeoutError, ConnectionError) as exc:
        print(f"hil: e-stop sent, no confirmation from the core ({exc})", file=sys.stderr)
        return 1
    finally:
        c.close()
    state = msg.get("state")
    print(f"e-stop: core in {str(state).upper()} (was {str(msg.get('state_before')).upper()})")
    return 0 if state in ("Recovery", "Safe") else 1


def main_stop(args: argparse.Namespace, timeout_s: float = 15.0) -> int:
    """End the core serving the socket: SIGTERM to the pid its ``hello`` gives, then wait for it."""
    path = socket_path(args)
    hello = running_core(path)
    if hello is None:
        print(f"hil: no core is running at {path}", file=sys.stderr)
        return 2
    pid = int(hello["pid"])
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        print(f"hil: the core (pid {pid}) has already ended", file=sys.stderr)
        return 0
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if running_core(path, timeout_s=0.5) is None:
            print(f"hil: the core (pid {pid}) has stopped: actuators at 0 V, ports and field log closed")
            return 0
        time.sleep(0.1)
    print(f"hil: the core (pid {pid}) did not stop within {timeout_s:.0f} s; kill -9 {pid} ends it "
          "(the DAC's watchdog then zeroes the outputs)", file=sys.stderr)
    return 1


def main_replay_ui(args: argparse.Namespace) -> int:
    from hil.ui.app import CockpitApp
    from hil.ui.replay_source import ReplaySource

    src = ReplaySource(Path(args.log_file), speed=getattr(args, "speed", None) or 1.0)
    return _run_app(CockpitApp(src))
