"""``hil run``: the boat's core on real ports, end to end, against devices served by another process.

``hil sim --wire --devices-only`` serves the simulated GPS and gyro on pseudo-terminals and the
encoder and DAC nodes behind a simulated SLCAN adapter; ``hil run --headless --config FILE`` is the
boat's command with only the device names changed in its config.  A client on the core's socket
arms the boat, ``hil estop`` (the remote e-stop) stops it, and the field log ``hil run`` wrote
replays exactly; a second ``hil run`` on the still-powered devices keeps the first's encoder zero.
Real time: waits are on conditions with generous timeouts.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from hil.record.replay import replay_log
from hil.ui.client import SyncClient

REPO = Path(__file__).resolve().parents[1]


def _wait_for(predicate, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def _serving(sock: Path) -> bool:
    try:
        SyncClient(sock, role="monitor").close()
        return True
    except OSError:
        return False


def _serve_devices(tmp_path: Path, duration_s: float) -> tuple[subprocess.Popen[str], Path]:
    """The simulated devices served by another process, and a boat config naming their ports."""
    devices = subprocess.Popen(
        [sys.executable, "-m", "hil", "sim", "--headless", "--wire", "--devices-only", "--duration", f"{duration_s:g}",
         "--link-dir", str(tmp_path / "dev")],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert devices.stdout is not None
        names = dict(devices.stdout.readline().split()[:2] for _ in range(3))
        assert set(names) == {"gps", "gyro", "can"}
    except BaseException:
        devices.kill()
        raise
    cfg = tmp_path / "boat.toml"
    cfg.write_text(
        f'base = "{REPO / "configs" / "boat.toml"}"\n'
        f'[ports.gps.serial]\ndevice = "{names["gps"]}"\n'
        f'[ports.gyro.serial]\ndevice = "{names["gyro"]}"\n'
        f'[ports.can]\ninterface = "slcan"\nchannel = "{names["can"]}"\n',
        encoding="utf-8",
    )
    return devices, cfg


def test_hil_run_on_served_devices_arms_takes_a_remote_estop_and_its_log_replays_and_a_restart_keeps_the_zero(
        tmp_path: Path) -> None:
    devices, cfg = _serve_devices(tmp_path, 60)
    core = None
    try:
        sock, log = tmp_path / "run" / "core.sock", tmp_path / "boat.mcap"
        core = subprocess.Popen(
            [sys.executable, "-m", "hil", "run", "--headless", "--config", str(cfg), "--socket", str(sock),
             "--log", str(log), "--duration", "50"],
            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )
        _wait_for(lambda: _serving(sock), 30.0, "the core's socket")
        client = SyncClient(sock, role="ui")
        try:
            # The sensors come up over the ptys and SLCAN; arm once the core says it can.
            def armed() -> bool:
                client.event("arm")
                msgs = client.pump(0.5)
                return any(m.get("type") == "snapshot" and m.get("data", {}).get("state") == "Armed" for m in msgs)

            _wait_for(armed, 20.0, "the core to arm")
        finally:
            client.close()
        estop = subprocess.run([sys.executable, "-m", "hil", "estop", "--socket", str(sock)], cwd=REPO,
                               capture_output=True, text=True, timeout=30)
        assert estop.returncode == 0, estop.stderr
        assert "RECOVERY" in estop.stdout or "SAFE" in estop.stdout
        core.send_signal(signal.SIGTERM)
        out, _ = core.communicate(timeout=30)
        assert core.returncode == 0, out
        assert "final state" in out
        assert ("encoders: zero taken from the first frame (no zero kept for this CAN channel): the throttle arm "
                "must be at neutral and the wheel centred now") in out
        # A core started again while the encoder node stays powered keeps the first one's zero.
        restarted = subprocess.run(
            [sys.executable, "-m", "hil", "run", "--headless", "--config", str(cfg), "--socket", str(sock),
             "--log", str(tmp_path / "restarted.mcap"), "--duration", "3"],
            cwd=REPO, capture_output=True, text=True, timeout=60,
        )
        assert restarted.returncode == 0, restarted.stdout + restarted.stderr
        assert "encoders: zero kept from the core that ran until " in restarted.stdout, restarted.stdout
        assert "(the node's counters continue): throttle arm at 0.0 deg, wheel 0.0 deg" in restarted.stdout
    finally:
        for proc in (core, devices):
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.wait()
    result = replay_log(log)
    assert [e["to"] for e in result["events"]][:2] == ["Armed", "Recovery"]
    assert result["divergence"]["exact"] is True, result["divergence"]
    assert not os.path.exists(sock)  # the core removed its socket
    assert replay_log(tmp_path / "restarted.mcap")["divergence"]["exact"] is True  # with the kept zero


def test_hil_run_says_when_its_field_log_fails_and_names_it_in_its_last_line(tmp_path: Path) -> None:
    """A log that cannot be written further (here a file-size limit; on the boat a full disk): one
    line on the tick it happens, and the last line says the log failed, not that it is whole."""
    import resource

    devices, cfg = _serve_devices(tmp_path, 40)
    try:
        limit = 100 * 1024  # a few seconds of an idle boat's log

        def small_files() -> None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

        core = subprocess.run(
            [sys.executable, "-m", "hil", "run", "--headless", "--config", str(cfg), "--socket",
             str(tmp_path / "run" / "core.sock"), "--log", str(tmp_path / "boat.mcap"), "--duration", "15"],
            cwd=REPO, capture_output=True, text=True, timeout=120, preexec_fn=small_files,
        )
    finally:
        devices.kill()
        devices.wait()
    out = core.stdout + core.stderr
    failed = [line for line in out.splitlines() if "core: FIELD LOG FAILED:" in line]
    assert len(failed) == 1 and "File too large" in failed[0], out
    last = [line for line in out.splitlines() if "core: stopped" in line][-1]
    assert "FAILED at t=" in last and "File too large" in last, out
