"""The core-side server (``hil.core.server``): bad input is counted and answered, never raised; a
slow or vanished client never blocks or breaks the loop; an e-stop is acted on in the tick whose
hook read it."""

from __future__ import annotations

import socket
import tempfile
import time
from pathlib import Path

import pytest

from hil.ui.client import SyncClient
from hil.core.protocol import DEFAULT_SOCKET, LineBuffer, ProtocolError, decode_line, encode
from hil.core.server import CoreServer, SocketInUse
from hil.ui.testing import FakeCore


@pytest.fixture
def served():
    with tempfile.TemporaryDirectory(prefix="hil-srv-") as d:
        core = FakeCore()
        srv = CoreServer(core, Path(d) / "core.sock")
        srv.start()
        state = {"t": 0.0}

        def tick(n: int = 1) -> None:
            for _ in range(n):
                srv.poll(state["t"])
                core.update(state["t"])
                srv.after_update(state["t"])
                state["t"] += 0.01

        yield core, srv, tick
        srv.close()


def _client(srv: CoreServer, tick) -> SyncClient:
    c = SyncClient(srv.path, timeout=5.0)
    tick(2)
    return c


def _pump_until(c: SyncClient, tick, pred, n: int = 500):
    """The first message so far (read or now arriving) for which ``pred`` holds."""
    for _ in range(n):
        for m in c.messages:
            if pred(m):
                return m
        tick()
        c.pump(0.001)
    raise AssertionError("no such message")


def test_socket_dir_is_private_and_default_path_is_per_user(served):
    core, srv, tick = served
    assert srv.path.parent.stat().st_mode & 0o077 == 0
    assert str(DEFAULT_SOCKET).endswith("core.sock")


def test_estop_acted_on_in_the_same_tick(served):
    core, srv, tick = served
    c = _client(srv, tick)
    c.event("estop", id=7)
    time.sleep(0.05)
    srv.poll(1.0)
    assert core._pending == [("estop", None)]  # posted in the hook, before this tick's update
    core.update(1.0)
    srv.after_update(1.0)
    assert core.supervisor.chart.active == "Recovery"
    msg = _pump_until(c, tick, lambda m: m["type"] == "estop")
    assert msg["state"] == "Recovery" and msg["stamped"] == "after_update" and msg["t"] == 1.0
    res = _pump_until(c, tick, lambda m: m["type"] == "result" and m["id"] == 7)
    assert res["state"] == "Recovery"
    c.close()


@pytest.mark.parametrize("line, reason", [
    (b"this is not json\n", "malformed"),
    (b"[1, 2]\n", "malformed"),
    (b'{"v": 99, "type": "event"}\n', "malformed"),
    (b'{"v": 1, "type": "teleport"}\n', "unknown_type"),
    (b'{"v": 1, "type": "event", "name": "self_destruct"}\n', "unknown_event"),
    (b'{"v": 1, "type": "event", "name": "mode", "args": [1]}\n', "bad_args"),
    (b'{"v": 1, "type": "event", "name": "mode"}\n', "bad_args"),
    (b'\xff\xfe\n', "malformed"),
])
def test_bad_input_is_counted_and_answered(served, line, reason):
    core, srv, tick = served
    c = _client(srv, tick)
    c.sock.sendall(line)
    err = _pump_until(c, tick, lambda m: m["type"] == "error")
    assert err["reason"] == reason and srv.errors[reason] == 1
    assert core.posted == []
    c.event("estop")  # the connection still works
    _pump_until(c, tick, lambda m: m["type"] == "estop")
    c.close()


def test_an_overlong_line_is_refused():
    buf = LineBuffer(max_line=100)
    out = list(buf.feed(b"x" * 150))
    assert isinstance(out[0], ProtocolError)
    rest = list(buf.feed(b"yyy\n" + encode("heartbeat")))  # the rest of the long line is dropped
    assert len(rest) == 1 and decode_line(rest[0])["type"] == "heartbeat"


def test_heartbeats_reach_operator_seen(served):
    core, srv, tick = served
    c = _client(srv, tick)
    for _ in range(3):
        c.send("heartbeat")
    time.sleep(0.05)
    tick(3)
    assert core.heartbeats == 3
    c.close()


def test_a_client_that_never_reads_does_not_block_the_loop(served):
    core, srv, tick = served
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.connect(str(srv.path))  # connects, never reads
    t0 = time.monotonic()
    tick(20000)  # 4000 snapshots of ~2 kB: far more than the socket buffers
    assert time.monotonic() - t0 < 120  # it returned at all (no blocking send); not a timing assertion
    assert srv.clients and srv.clients[0].dropped_snapshots > 0
    s.close()


def test_a_vanished_client_is_closed_and_the_loop_goes_on(served):
    core, srv, tick = served
    c = _client(srv, tick)
    c.close()
    tick(20)
    assert srv.clients == []
    c2 = _client(srv, tick)
    c2.event("estop")
    _pump_until(c2, tick, lambda m: m["type"] == "estop")
    c2.close()


def test_a_second_core_on_the_same_socket_is_refused(served):
    core, srv, tick = served
    with pytest.raises(SocketInUse):
        CoreServer(FakeCore(), srv.path).start()


def test_a_dead_cores_socket_is_replaced():
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "core.sock"
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.bind(str(p))
        s.close()  # a socket file nobody listens on
        srv = CoreServer(FakeCore(), p)
        srv.start()
        srv.close()


def test_new_client_gets_history_once(served):
    core, srv, tick = served
    c = _client(srv, tick)
    c.event("arm")
    _pump_until(c, tick, lambda m: m["type"] == "transition")
    c2 = SyncClient(srv.path)
    tick(20)
    msgs = []
    for _ in range(20):
        msgs += c2.pump(0.01)
        tick()
    assert [m["data"]["to"] for m in msgs if m["type"] == "transition"] == ["Armed"]
    c.close()
    c2.close()


def _result(c: SyncClient, tick, msg_id):
    return _pump_until(c, tick, lambda m: m["type"] == "result" and m.get("id") == msg_id)


def test_a_mode_change_reports_its_own_result_never_a_stale_arm_refusal(served):
    core, srv, tick = served
    core.fail_arm = ("gps_fresh", "gps_fix")
    c = _client(srv, tick)
    c.event("arm", id=1)
    res = _result(c, tick, 1)
    assert not res["accepted"] and res["refused"] == ["gps_fresh", "gps_fix"]
    assert core.supervisor.refused == ("gps_fresh", "gps_fix")  # the supervisor keeps it
    c.event("mode", {"mode": "point_to_point", "throttle_deg": 15.0, "steering_deg": 5.0}, id=2)
    res = _result(c, tick, 2)
    assert res["accepted"] and res["refused"] == []  # not the arm's old checks
    assert core.supervisor.mode_name == "point_to_point"
    c.event("mode", {"mode": "los_fixed_throttle", "throttle_deg": 70.0}, id=3)
    res = _result(c, tick, 3)
    assert not res["accepted"] and "outside the envelope" in res["refused"][0]
    assert core.supervisor.mode_name == "point_to_point"
    c.close()


def test_a_mode_change_in_recovery_is_refused_with_the_reason(served):
    core, srv, tick = served
    core.encoders_stale = True  # Recovery stays
    c = _client(srv, tick)
    c.event("estop", id=1)
    _result(c, tick, 1)
    c.event("mode", {"mode": "tracking"}, id=2)
    res = _result(c, tick, 2)
    assert not res["accepted"] and res["refused"] == ["in_recovery"]
    c.close()


def test_an_estop_names_its_sender_and_a_queued_one_says_so(served):
    core, srv, tick = served
    a = _client(srv, tick)
    b = SyncClient(srv.path, role="ui")
    tick(2)
    hello_a = _pump_until(a, tick, lambda m: m["type"] == "hello")
    hello_b = _pump_until(b, tick, lambda m: m["type"] == "hello")
    assert hello_a["instance"] == hello_b["instance"] == srv.instance and hello_a["client"] != hello_b["client"]
    b.event("estop", id="estop-retry", queued=True)
    msg = _pump_until(a, tick, lambda m: m["type"] == "estop")
    assert msg["client"] == hello_b["client"] and msg["role"] == "ui" and msg["queued"] is True
    a.close()
    b.close()


def test_a_failsafe_is_sent_before_the_transition_it_caused(served):
    core, srv, tick = served
    c = _client(srv, tick)
    core.trip("gps_lost")
    _pump_until(c, tick, lambda m: m["type"] == "transition")
    kinds = [m["type"] for m in c.messages if m["type"] in ("failsafe", "transition")]
    assert kinds[:2] == ["failsafe", "transition"]
    c2 = SyncClient(srv.path)  # the history a new client gets: in the same order
    tick(5)
    _pump_until(c2, tick, lambda m: m["type"] == "transition")
    kinds = [m["type"] for m in c2.messages if m["type"] in ("failsafe", "transition")]
    assert kinds[:2] == ["failsafe", "transition"]
    c.close()
    c2.close()


def test_closing_says_bye_with_the_reason():
    with tempfile.TemporaryDirectory() as d:
        srv = CoreServer(FakeCore(), Path(d) / "core.sock")
        srv.start()
        c = SyncClient(srv.path)
        for _ in range(3):
            srv.poll(0.0)
        srv.close("core stopped: SIGTERM")
        msgs = []
        try:
            for _ in range(5):
                msgs += c.pump(0.2)
        except ConnectionError:
            pass
        assert any(m["type"] == "bye" and m["reason"] == "core stopped: SIGTERM" for m in msgs)
        c.close()


def test_already_running_names_the_socket_option_the_other_commands_need():
    from hil.core.process import already_running

    line = already_running({"core": "sim", "pid": 42}, Path("/tmp/x/core.sock"))
    assert "'hil ui --socket /tmp/x/core.sock'" in line and "'hil stop --socket /tmp/x/core.sock'" in line
    assert "--socket" not in already_running({"core": "sim", "pid": 42}, DEFAULT_SOCKET)
