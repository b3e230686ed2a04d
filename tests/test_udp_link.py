"""Tests of drivers/udp_link.py: UDP on the loopback as a gyro transport (MAVLink and the $GYR lines).

Every socket here is bound to 127.0.0.1 (or ::1) with port 0, so the system picks a free
port and nothing is reachable from outside the machine.  Datagrams on the loopback arrive
at once in practice but not by contract, so the tests wait for the bytes they expect with
``select`` (bounded at 2 s) instead of assuming them; no test asserts a duration.
"""

from __future__ import annotations

import math
import select
import socket

import pytest
from pymavlink.dialects.v20 import common as mavlink

from drivers.gyro import GyroDriver, LineGyroCodec, MavlinkGyroCodec, encode_highres_imu, format_gyr_line
from drivers.udp_link import AddressError, UdpByteLink, UdpSender, parse_udp_address

WAIT_S = 2.0


def read_bytes(link: UdpByteLink, n: int, now: float = 0.0) -> bytes:
    """Read until ``n`` bytes have come (or nothing more comes within WAIT_S)."""
    got = b""
    while len(got) < n:
        ready, _, _ = select.select([link.fileno()], [], [], WAIT_S)
        if not ready:
            break
        got += link.read(now)
    return got


def target_of(link: UdpByteLink) -> str:
    host, port = link.address
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


@pytest.fixture
def link():
    lk = UdpByteLink("127.0.0.1:0")
    assert lk.open()
    yield lk
    lk.close()


# ------------------------------------------------------------------------------------------
# Addresses: loopback only unless allowed
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "text,host,port",
    [("127.0.0.1:14551", "127.0.0.1", 14551), ("127.4.5.6:0", "127.4.5.6", 0), ("localhost:9", "127.0.0.1", 9),
     ("[::1]:14550", "::1", 14550), (" 127.0.0.1:1 ", "127.0.0.1", 1)],
)
def test_loopback_addresses_are_accepted(text, host, port):
    _, h, p = parse_udp_address(text)
    assert (h, p) == (host, port)


@pytest.mark.parametrize("text", ["0.0.0.0:14551", "192.0.2.7:14551", "[::]:14550", "[2001:db8::1]:1", "[::ffff:192.0.2.1]:5"])
def test_non_loopback_addresses_are_refused_unless_explicitly_allowed(text):
    with pytest.raises(AddressError, match="not a loopback address"):
        UdpByteLink(text)
    with pytest.raises(AddressError, match="not a loopback address"):
        UdpSender(text)
    assert parse_udp_address(text, allow_non_loopback=True)[2] > 0
    UdpByteLink(text, allow_non_loopback=True)  # made, not bound: no socket is opened by the constructor


@pytest.mark.parametrize("text", ["127.0.0.1", "127.0.0.1:", ":14551", "127.0.0.1:70000", "127.0.0.1:x", "boat.local:14551", "::1:5"])
def test_malformed_addresses_are_refused_naming_the_text(text):
    with pytest.raises(AddressError) as e:
        UdpByteLink(text)
    assert repr(text) in str(e.value)


def test_sender_needs_a_real_port():
    with pytest.raises(AddressError, match="port 0"):
        UdpSender("127.0.0.1:0")


# ------------------------------------------------------------------------------------------
# The link: binding, reading, faults
# ------------------------------------------------------------------------------------------


def test_bound_link_reads_nothing_at_once_and_binds_lazily_on_first_read():
    lk = UdpByteLink("127.0.0.1:0")
    assert lk.state == "connecting" and lk.fileno() == -1
    assert lk.read(0.0) == b""
    assert lk.state == "ok" and lk.address[1] != 0
    assert lk.read(0.0) == b""
    lk.close()
    assert lk.state == "closed" and lk.read(1.0) == b"" and lk.fileno() == -1  # stays closed until open()


def test_datagrams_are_read_in_order_and_counted(link):
    with UdpSender(target_of(link)) as tx:
        for k in range(5):
            tx.write(b"D%d;" % k, deliver_at=0.0)
        assert tx.flush(0.0) == 5
        got = read_bytes(link, 15)
    assert got == b"D0;D1;D2;D3;D4;"
    assert link.datagrams_in == 5 and link.bytes_in == 15
    assert link.last_peer is not None and link.last_peer[0] == "127.0.0.1"
    assert link.error is None and link.faults == {}


def test_sender_flushes_only_what_is_due_in_order(link):
    with UdpSender(target_of(link)) as tx:
        tx.write(b"a", 0.10)
        tx.write(b"b", 0.30)
        tx.write(b"c", 0.20)  # due earlier but queued behind b, as on a line
        assert tx.flush(0.05) == 0 and tx.pending() == 3
        assert tx.flush(0.15) == 1
        assert read_bytes(link, 1) == b"a"
        assert tx.flush(0.25) == 0
        assert tx.flush(0.30) == 2
        assert read_bytes(link, 2) == b"bc"
        assert (tx.datagrams_sent, tx.bytes_sent, tx.pending()) == (3, 3, 0)


def test_a_taken_port_is_an_open_failure_retried_at_most_every_retry_s(link):
    other = UdpByteLink(target_of(link), retry_s=1.0)
    assert other.open() is False
    assert other.state == "error" and other.faults == {"open_failed": 1}
    assert target_of(link) in (other.error or "") and "bind" in (other.error or "")
    assert other.read(10.0) == b""  # tries again: fails again
    assert other.read(10.5) == b""  # within retry_s: no attempt
    assert other.faults == {"open_failed": 2}
    assert other.read(11.0) == b""
    assert other.faults == {"open_failed": 3}


def test_a_socket_failing_under_the_link_is_recorded_and_rebound_later():
    lk = UdpByteLink("127.0.0.1:0", retry_s=0.5)
    assert lk.open()
    lk._sock.close()  # the descriptor goes away behind the link's back: recvfrom raises EBADF
    assert lk.read(1.0) == b""
    assert lk.faults == {"recv_error": 1}
    assert lk.state == "error" and "receive failed" in (lk.error or "")
    assert lk.read(1.2) == b"" and lk.state == "error"  # waits retry_s
    assert lk.read(1.5) == b"" and lk.state == "ok" and lk.error is None
    lk.close()


def test_sender_drops_and_counts_a_datagram_that_cannot_be_sent_and_goes_on(link):
    with UdpSender(target_of(link)) as tx:
        tx.write(b"x" * 70000, 0.0)  # larger than any UDP datagram: EMSGSIZE
        assert tx.flush(0.0) == 0
        assert tx.faults == {"send_failed": 1} and tx.bytes_dropped == 70000 and tx.pending() == 0
        assert "UDP to 127.0.0.1:" in (tx.error or "")
        tx.write(b"ok", 0.0)
        assert tx.flush(0.0) == 1
        assert tx.error is None
        assert read_bytes(link, 2) == b"ok"


def test_closed_sender_drops_writes():
    tx = UdpSender("127.0.0.1:9")
    tx.write(b"abc", 0.0)
    tx.close()
    tx.write(b"de", 0.0)
    assert tx.flush(1.0) == 0 and tx.bytes_dropped == 5


def _has_ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _has_ipv6_loopback(), reason="no IPv6 loopback on this machine")
def test_ipv6_loopback_works_too():
    with UdpByteLink("[::1]:0") as lk, UdpSender(target_of(lk)) as tx:
        tx.write(b"six", 0.0)
        tx.flush(0.0)
        assert read_bytes(lk, 3) == b"six"


# ------------------------------------------------------------------------------------------
# Gyro drivers over UDP
# ------------------------------------------------------------------------------------------


def test_mavlink_gyro_over_udp_with_loss_corruption_and_other_messages(link):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rates = [0.01 * k for k in range(-5, 6)]
    frames = [encode_highres_imu(mav, 10_000 * k, r) for k, r in enumerate(rates)]
    bad = bytearray(frames[3])
    bad[-2] ^= 0xFF  # CRC
    frames[3] = bytes(bad)
    hb = mav.heartbeat_encode(1, 3, 0, 0, 4).pack(mav)  # pack does not advance the sequence: a reset
    sent = [f for k, f in enumerate(frames) if k != 7]  # message 7 never leaves the autopilot's radio
    drv = GyroDriver(link, MavlinkGyroCodec())
    with UdpSender(target_of(link)) as tx:
        for k, f in enumerate(sent):
            tx.write(f, deliver_at=0.01 * k)
        tx.write(hb, deliver_at=1.0)
        samples = []
        for k in range(len(sent)):
            tx.flush(0.01 * k)
            select.select([link.fileno()], [], [], WAIT_S)
            samples += drv.read(0.01 * k)
        tx.flush(1.0)
        select.select([link.fileno()], [], [], WAIT_S)
        drv.read(1.0)
    want = [r for k, r in enumerate(rates) if k not in (3, 7)]
    assert [s.yaw_rate for s in samples] == pytest.approx(want, abs=1e-7)
    assert drv.health.rejected == {"bad_crc": 1, "lost_messages": 2}
    assert drv.codec.other_messages == 1
    assert drv.health.accepted == len(want)


def test_line_gyro_over_udp_a_line_split_over_two_datagrams(link):
    line = format_gyr_line(1234, -0.05, 30.0)
    drv = GyroDriver(link, LineGyroCodec())
    with UdpSender(target_of(link)) as tx:
        tx.write(line[:9], 0.0)
        tx.write(line[9:] + format_gyr_line(1244, 0.05), 0.0)
        tx.flush(0.0)
        out = []
        while len(out) < 2 and select.select([link.fileno()], [], [], WAIT_S)[0]:
            out += drv.read(0.0)
    assert [s.yaw_rate for s in out] == pytest.approx([-0.05, 0.05], abs=math.radians(0.0005))
    assert [s.device_time_s for s in out] == [pytest.approx(1.234), pytest.approx(1.244)]


def test_gyro_driver_opens_and_closes_the_udp_link():
    lk = UdpByteLink("127.0.0.1:0")
    with GyroDriver(lk, MavlinkGyroCodec()) as drv:
        assert lk.state == "ok"
        assert drv.read(0.0) == []
    assert lk.state == "closed"
