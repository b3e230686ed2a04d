"""Unit tests of the transports: drivers/transports.py (MemoryByteLink, Backoff, Reconnecting,
open_can_bus), the python-can ``memory`` backend (drivers/memory_can.py), drivers/serial_link.py,
drivers/can_link.py, and the simulation's wire side (hil/sim/wire_links.py, hil/sim/slcan_adapter.py).

The behaviour every backend shares is in tests/test_port_contracts.py; here are the parts
particular to one: back-off timing, the SLCAN protocol as the adapter speaks it, bus-off
handling with a bus whose state the test sets, partial writes, node re-pointing."""

from __future__ import annotations

import itertools
import time

import can
import pytest

from drivers import memory_can
from drivers.memory_can import MemoryCanBus
from drivers.can_link import open_can_bus
from drivers.transports import MemoryByteLink

_ids = itertools.count()


def channel() -> str:
    return f"test_transports_{next(_ids)}"


@pytest.fixture
def buses():
    """Factory of memory buses that are all shut down after the test."""
    made: list[can.BusABC] = []

    def make(ch: str, **kwargs) -> can.BusABC:
        bus = MemoryCanBus(ch, **kwargs)
        made.append(bus)
        return bus

    yield make
    for bus in made:
        bus.shutdown()


def msg(i: int, data: bytes = b"\x01\x02", ext: bool = False) -> can.Message:
    return can.Message(arbitration_id=i, data=data, is_extended_id=ext)


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (m := bus.recv(0.0)) is not None:
        out.append(m)
    return out


# ------------------------------------------------------------------------------------------
# MemoryByteLink
# ------------------------------------------------------------------------------------------


def test_byte_link_chunk_not_readable_before_its_delivery_time():
    link = MemoryByteLink()
    link.write(b"abc", 1.0)
    assert link.read(0.0) == b""
    assert link.read(0.999999) == b""
    assert link.pending() == 1
    assert link.read(1.0) == b"abc"
    assert link.pending() == 0
    assert link.read(2.0) == b""


def test_byte_link_delivers_chunks_in_order_as_their_times_pass():
    link = MemoryByteLink()
    link.write(b"A", 0.10)
    link.write(b"BB", 0.20)
    link.write(b"CCC", 0.30)
    assert link.read(0.05) == b""
    assert link.read(0.15) == b"A"
    assert link.read(0.35) == b"BBCCC"
    assert link.bytes_written == 6


def test_byte_link_keeps_write_order_even_if_a_later_chunk_is_due_earlier():
    link = MemoryByteLink()
    link.write(b"first", 0.5)
    link.write(b"second", 0.2)  # a serial line cannot overtake: waits behind the first chunk
    assert link.read(0.3) == b""
    assert link.read(0.5) == b"firstsecond"


def test_byte_link_empty_read_returns_empty_bytes():
    assert MemoryByteLink().read(123.0) == b""


# ------------------------------------------------------------------------------------------
# Memory CAN bus contract
# ------------------------------------------------------------------------------------------


def test_frame_reaches_every_other_bus_on_the_channel_not_the_sender(buses):
    ch = channel()
    a, b, c = buses(ch), buses(ch), buses(ch)
    a.send(msg(0x10))
    assert a.recv(0.0) is None
    got_b, got_c = b.recv(0.0), c.recv(0.0)
    assert got_b.arbitration_id == 0x10 and got_c.arbitration_id == 0x10
    assert bytes(got_b.data) == b"\x01\x02"
    assert b.recv(0.0) is None and c.recv(0.0) is None


def test_frames_arrive_in_send_order(buses):
    ch = channel()
    a, b = buses(ch), buses(ch)
    for i in range(50):
        a.send(msg(i, bytes([i])))
    b.send(msg(0x7FF))
    assert [m.arbitration_id for m in drain(b)] == list(range(50))
    assert [m.arbitration_id for m in drain(a)] == [0x7FF]


def test_received_frame_keeps_the_senders_nonzero_timestamp(buses):
    ch = channel()
    a, b = buses(ch), buses(ch)
    a.send(can.Message(arbitration_id=1, data=b"", timestamp=12.345))
    assert b.recv(0.0).timestamp == 12.345


def test_a_frame_sent_at_time_zero_keeps_its_timestamp(buses):
    # Simulated time starts at 0.0; a wall-clock stamp there made two runs of one seed log differently.
    ch = channel()
    a, b = buses(ch), buses(ch)
    a.send(can.Message(arbitration_id=1, data=b"", timestamp=0.0))
    assert b.recv(0.0).timestamp == 0.0


def test_different_channels_are_isolated(buses):
    a, b = buses(channel()), buses(channel())
    a.send(msg(1))
    assert b.recv(0.0) is None


def test_receive_own_messages_echoes_to_the_sender(buses):
    ch = channel()
    a, b = buses(ch, receive_own_messages=True), buses(ch)
    a.send(msg(5))
    assert a.recv(0.0).arbitration_id == 5
    assert b.recv(0.0).arbitration_id == 5


def test_recv_returns_none_when_empty(buses):
    bus = buses(channel())
    assert bus.recv(0.0) is None
    t0 = time.monotonic()
    assert bus.recv(0.02) is None
    assert time.monotonic() - t0 < 1.0


def test_send_after_shutdown_raises_can_operation_error():
    ch = channel()
    a, b = MemoryCanBus(ch), MemoryCanBus(ch)
    a.shutdown()
    with pytest.raises(can.CanOperationError):
        a.send(msg(1))
    with pytest.raises(can.CanOperationError):
        a.recv(0.0)
    b.send(msg(2))  # the shut-down bus no longer receives and the peer keeps working
    b.shutdown()
    assert ch not in memory_can._channels


def test_shutdown_twice_is_harmless():
    bus = MemoryCanBus(channel())
    bus.shutdown()
    bus.shutdown()


def test_can_bus_factory_opens_the_memory_interface():
    ch = channel()
    a = can.Bus(interface="memory", channel=ch)
    b = can.Bus(interface="memory", channel=ch)
    try:
        assert isinstance(a, MemoryCanBus)
        a.send(msg(0x123, b"\xaa"))
        m = b.recv(0.0)
        assert m.arbitration_id == 0x123 and bytes(m.data) == b"\xaa"
        assert m.channel == ch
    finally:
        a.shutdown()
        b.shutdown()


def test_can_filters_are_honoured_by_recv(buses):
    ch = channel()
    tx = buses(ch)
    rx = buses(ch, can_filters=[{"can_id": 0x100, "can_mask": 0x7F0, "extended": False}])
    for i in (0x100, 0x200, 0x10F, 0x110, 0x105):
        tx.send(msg(i))
    got = []
    while True:
        m = rx.recv(0.005)  # with a timeout, recv skips filtered frames until the queue is empty
        if m is None:
            break
        got.append(m.arbitration_id)
    assert got == [0x100, 0x10F, 0x105]


def test_set_filters_after_open_applies(buses):
    ch = channel()
    tx, rx = buses(ch), buses(ch)
    rx.set_filters([{"can_id": 0x18EBFF00, "can_mask": 0x1FFFFFFF, "extended": True}])
    tx.send(msg(0x18EBFF00, ext=True))
    tx.send(msg(0x100))
    assert rx.recv(0.005).arbitration_id == 0x18EBFF00
    assert rx.recv(0.005) is None


def test_recv_zero_timeout_returns_matching_frame_queued_behind_filtered_one(buses):
    ch = channel()
    tx = buses(ch)
    rx = buses(ch, can_filters=[{"can_id": 0x100, "can_mask": 0x7FF}])
    tx.send(msg(0x200))
    tx.send(msg(0x100))
    m = rx.recv(0.0)
    assert m is not None and m.arbitration_id == 0x100


# ------------------------------------------------------------------------------------------
# open_can_bus
# ------------------------------------------------------------------------------------------


def test_open_can_bus_memory_with_bitrate():
    ch = channel()
    a = open_can_bus("memory", ch, bitrate=500000)
    b = open_can_bus("memory", ch)
    try:
        a.send(msg(7))
        assert b.recv(0.0).arbitration_id == 7
    finally:
        a.shutdown()
        b.shutdown()


def test_open_can_bus_virtual_ignores_bitrate():
    ch = channel()
    a = open_can_bus("virtual", ch, bitrate=250000)
    b = open_can_bus("virtual", ch)
    try:
        a.send(msg(9))
        assert b.recv(1.0).arbitration_id == 9
    finally:
        a.shutdown()
        b.shutdown()


def test_open_can_bus_unknown_interface_raises_oserror_naming_interface_and_channel():
    with pytest.raises(OSError) as e:
        open_can_bus("no_such_interface", "chan42")
    text = str(e.value)
    assert "no_such_interface" in text and "chan42" in text
    assert isinstance(e.value.__cause__, can.CanError)


# ------------------------------------------------------------------------------------------
# MemoryByteLink close/open, write_nonblocking, Backoff, Reconnecting
# ------------------------------------------------------------------------------------------

import errno  # noqa: E402
import os  # noqa: E402
import tty  # noqa: E402
from collections import Counter  # noqa: E402
from pathlib import Path  # noqa: E402

import serial  # noqa: E402

from drivers.actuator_bus import EncoderDriver, ServoDriver  # noqa: E402
from drivers.can_codec import ActuatorBusCodec, DacStatus, EncoderAngleTracker, EncoderCounts  # noqa: E402
from drivers.can_link import ReconnectingCanBus  # noqa: E402
from common.geo import UtmProjection  # noqa: E402
from drivers.gps import GpsDriver  # noqa: E402
from drivers.serial_link import SerialByteLink, serial_settings  # noqa: E402
from common.signals import ServoCommand  # noqa: E402
from drivers.transports import Backoff, Reconnecting, write_nonblocking  # noqa: E402
from hil.sim.slcan_adapter import SimSlcanAdapter, format_frame, frame_bits, parse_frame  # noqa: E402
from hil.sim.wire_links import FdByteWriter, PtyDevice, open_raw_pty  # noqa: E402


class FakeClock:
    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


def test_closed_memory_link_drops_queued_and_new_bytes_until_reopened():
    link = MemoryByteLink()
    link.write(b"queued", 0.0)
    link.close()
    link.write(b"lost", 0.0)
    assert link.read(1.0) == b"" and link.bytes_dropped == 10
    link.open()
    link.write(b"new", 0.0)
    assert link.read(1.0) == b"new"


def test_write_nonblocking_returns_zero_when_the_pipe_is_full_and_raises_on_a_closed_reader():
    r, w = os.pipe()
    os.set_blocking(w, False)
    try:
        total = 0
        while (n := write_nonblocking(w, b"x" * 65536)) > 0:
            total += n
        assert total > 0 and n == 0  # full: 0, not an exception
        os.close(r)
        r = -1
        with pytest.raises(BrokenPipeError):
            write_nonblocking(w, b"x")
    finally:
        os.close(w)
        if r >= 0:
            os.close(r)


def test_backoff_doubles_to_its_cap_and_resets():
    b = Backoff(0.125, 0.5)  # binary fractions: the sums below are exact
    assert b.due(0.0)
    b.failed(0.0)
    assert not b.due(0.124) and b.due(0.125)
    b.failed(0.125)
    assert not b.due(0.374) and b.due(0.375)
    b.failed(0.375)  # 0.5
    b.failed(0.875)  # capped at 0.5
    assert not b.due(1.374) and b.due(1.375)
    b.reset()
    b.failed(2.0)
    assert not b.due(2.124) and b.due(2.125)
    with pytest.raises(ValueError):
        Backoff(0.0, 1.0)


class FlakyDevice(Reconnecting):
    """A Reconnecting whose opens fail while ``present`` is False."""

    def __init__(self, clock: FakeClock) -> None:
        super().__init__("flaky device", 0.125, 0.5, clock)
        self.present = False
        self.attempts = 0
        self.closes = 0

    def _do_open(self) -> None:
        self.attempts += 1
        if not self.present:
            raise OSError("no such device")

    def _do_close(self) -> None:
        self.closes += 1


def test_reconnecting_retries_on_the_backoff_schedule_and_counts():
    clock = FakeClock()
    dev = FlakyDevice(clock)
    assert dev.state == "connecting"
    assert not dev._ensure_open() and dev.state == "error" and dev.attempts == 1
    assert dev.error is not None and "flaky device" in dev.error and "no such device" in dev.error
    for dt in (0.0625, 0.03125):  # not yet due
        clock.advance(dt)
        assert not dev._ensure_open()
    assert dev.attempts == 1
    clock.advance(0.03125)
    assert not dev._ensure_open() and dev.attempts == 2  # after 0.125 s; next after 0.25 s
    clock.advance(0.125)
    assert not dev._ensure_open() and dev.attempts == 2
    dev.present = True
    clock.advance(0.125)
    assert dev._ensure_open() and dev.state == "ok" and dev.error is None
    # the first open is not a reconnect, however many attempts it took
    assert (dev.open_failures, dev.faults["open_failed"], dev.opens, dev.reconnects) == (2, 2, 1, 0)
    dev._fault("read_error", OSError("EIO"))
    assert dev.state == "error" and dev.faults["read_error"] == 1 and "read_error" in (dev.error or "")
    clock.advance(0.25)
    assert not dev._ensure_open()  # the back-off was not reset (no data proved the device): 0.5 s now
    clock.advance(0.25)
    assert dev._ensure_open() and dev.reconnects == 1
    dev.close()
    assert dev.state == "closed" and dev.error is None
    clock.advance(10.0)
    assert not dev._ensure_open()  # closed stays closed
    assert dev.open() and dev.state == "ok"


def test_open_can_bus_slcan_does_not_sleep_after_opening():
    master, path = open_raw_pty()
    try:
        t0 = time.monotonic()
        bus = open_can_bus("slcan", path, bitrate=500000)
        try:
            assert time.monotonic() - t0 < 1.0  # python-can's default sleeps 2 s here
            assert bus.serialPortOrig.timeout == 0.0
        finally:
            bus.shutdown()
        expected = b"C\rS6\r\rO\rO\rC\r"  # what python-can's slcan sends on open and shutdown
        sent = bytearray()
        deadline = time.monotonic() + 1.0
        while len(sent) < len(expected) and time.monotonic() < deadline:
            try:
                sent += os.read(master, 1024)
            except OSError:  # EAGAIN, or EIO once the host has closed and nothing is left
                time.sleep(0.001)
        assert bytes(sent) == expected
    finally:
        os.close(master)


# ------------------------------------------------------------------------------------------
# SerialByteLink details
# ------------------------------------------------------------------------------------------


def test_serial_settings_accept_config_strings_and_reject_nonsense():
    assert serial_settings("8", "none", "1") == (8, serial.PARITY_NONE, serial.STOPBITS_ONE)
    assert serial_settings(7, "E", 2) == (7, serial.PARITY_EVEN, serial.STOPBITS_TWO)
    assert serial_settings(8, "o", "1.5") == (8, serial.PARITY_ODD, serial.STOPBITS_ONE_POINT_FIVE)
    for bad in ((9, "N", 1), (8, "X", 1), (8, "N", 3), ("eight", "N", 1)):
        with pytest.raises(ValueError):
            serial_settings(*bad)


def test_serial_link_opens_lazily_and_reports_a_missing_port(tmp_path):
    clock = FakeClock()
    missing = str(tmp_path / "ttyUSB9")
    link = SerialByteLink(missing, 9600, clock=clock, backoff_initial_s=0.1, backoff_max_s=0.4)
    assert link.state == "connecting" and link.opens == 0
    assert link.read(0.0) == b""
    assert link.state == "error" and missing in (link.error or "") and link.open_failures == 1
    assert link.write(b"$PUBX,00*33\r\n") == 0 and link.bytes_dropped == 13
    assert link.status()["retry_in_s"] == pytest.approx(0.1) and link.open_failures == 1  # no retry before
    clock.advance(0.1)
    link.read(0.1)
    assert link.open_failures == 2 and link.status()["retry_in_s"] == pytest.approx(0.2)


def test_serial_link_write_reaches_the_device_and_keeps_what_the_port_did_not_take():
    with PtyDevice() as pty:
        link = SerialByteLink(pty.path, 115200)
        try:
            assert link.write(b"$PMTK220,100*2F\r\n") == 17
            assert os.read(pty.master_fd, 100) == b"$PMTK220,100*2F\r\n"
            big = bytes(range(256)) * 400  # 100 kB: more than the pty takes, more than the tx queue holds
            accepted = link.write(big)
            assert accepted == link.max_tx_bytes  # the queue was empty: it takes 64 kB, drops the rest
            assert link.bytes_dropped == len(big) - accepted and link.tx_pending > 0
            got = bytearray()
            deadline = time.monotonic() + 2.0
            while len(got) < accepted and time.monotonic() < deadline:
                link.read(0.0)  # reads flush the rest
                try:
                    got += os.read(pty.master_fd, 65536)
                except BlockingIOError:
                    time.sleep(0.0005)
            assert bytes(got) == big[:accepted] and link.tx_pending == 0
        finally:
            link.close()


def test_serial_link_reopens_when_the_device_link_is_repointed_to_another_device(tmp_path):
    """udev re-points /dev/serial/by-id when a device is replaced; the old node may still read fine."""
    clock = FakeClock()
    old, new = PtyDevice(), PtyDevice()
    link_path = tmp_path / "by-id-gps"
    try:
        old_master, old_slave = old.open()
        new_master, new_slave = new.open()
        os.symlink(old_slave, link_path)
        link = SerialByteLink(str(link_path), 38400, clock=clock, node_check_s=0.5)
        assert link.open()
        os.replace(_symlink_tmp(tmp_path, new_slave), link_path)
        os.write(old_master, b"old")
        got = _read_some(link)
        assert got == b"old" and link.state == "ok"  # not checked yet
        clock.advance(0.5)
        link.read(0.0)
        assert link.state == "error" and link.faults["node_gone"] == 1
        clock.advance(0.1)
        link.read(0.0)
        assert link.state == "ok" and link.reconnects == 1
        os.write(new_master, b"new")
        assert _read_some(link) == b"new"
        link.close()
    finally:
        old.close()
        new.close()


def _symlink_tmp(tmp_path: Path, target: str) -> Path:
    tmp = tmp_path / "link.tmp"
    os.symlink(target, tmp)
    return tmp


def _read_some(link: SerialByteLink, timeout_s: float = 1.0) -> bytes:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        data = link.read(0.0)
        if data:
            return data
        time.sleep(0.0005)
    return b""


def test_gps_driver_open_and_close_open_and_close_its_link():
    projection = UtmProjection.for_origin(48.0, 11.0)
    with PtyDevice() as pty:
        link = SerialByteLink(pty.path, 38400)
        driver = GpsDriver(link, projection)
        driver.open()
        assert link.state == "ok"
        driver.close()
        driver.close()
        assert link.state == "closed"
        driver.open()
        assert link.state == "ok"
        driver.close()


# ------------------------------------------------------------------------------------------
# The sim's wire side: FdByteWriter, PtyDevice
# ------------------------------------------------------------------------------------------


def test_fd_writer_writes_chunks_in_order_when_due():
    r, w = os.pipe()
    try:
        writer = FdByteWriter(w)
        writer.write(b"first", 0.5)
        writer.write(b"second", 0.2)  # cannot overtake the first
        assert writer.flush(0.3) == 0
        assert writer.flush(0.5) == 11
        assert os.read(r, 100) == b"firstsecond" and writer.pending() == 0
    finally:
        os.close(r)
        os.close(w)


def test_fd_writer_keeps_what_a_full_fd_did_not_take_and_counts_a_closed_peer():
    r, w = os.pipe()
    try:
        writer = FdByteWriter(w, max_pending_bytes=1 << 20)
        data = bytes(range(256)) * 1024  # 256 kB: more than a pipe holds
        writer.write(data, 0.0)
        first = writer.flush(1.0)
        assert 0 < first < len(data) and writer.would_block == 1 and writer.pending_bytes == len(data) - first
        got = bytearray()
        while len(got) < len(data):
            got += os.read(r, 1 << 20)
            writer.flush(1.0)
        assert bytes(got) == data and writer.bytes_written == len(data)
        writer.write(b"into the void", 2.0)
        os.close(r)
        r = -1
        assert writer.flush(2.0) == 0  # EPIPE: counted, not raised
        assert writer.write_errors == Counter({"EPIPE": 1}) and writer.bytes_dropped == 13 and writer.pending() == 0
    finally:
        os.close(w)
        if r >= 0:
            os.close(r)


def test_fd_writer_bounds_its_queue_and_drops_while_unplugged():
    writer = FdByteWriter(None, max_pending_bytes=10)
    for k in range(5):
        writer.write(b"abcd", float(k))
    assert writer.pending_bytes <= 10 and writer.bytes_dropped == 12  # the oldest chunks went
    assert writer.flush(10.0) == 0 and writer.pending() == 0 and writer.bytes_dropped == 20


def test_pty_device_is_raw_and_unplug_removes_node_and_link(tmp_path):
    link_path = tmp_path / "ttyDEV"
    pty = PtyDevice(link_path)
    master, slave = pty.open()
    try:
        host = os.open(pty.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            assert os.path.realpath(link_path) == slave
            assert not (tty.tcgetattr(host)[3] & tty.ECHO)
            os.write(master, b"a\r\nb\x03\x00\xff")
            time.sleep(0.01)
            assert os.read(host, 100) == b"a\r\nb\x03\x00\xff"  # no CR/LF translation, no signals, 8 bits
            os.write(host, b"x\n")
            time.sleep(0.01)
            assert os.read(master, 100) == b"x\n"  # and nothing echoed back to the host
            with pytest.raises(BlockingIOError):
                os.read(host, 100)
            pty.close()
            assert not link_path.exists() and not os.path.exists(slave)
            with pytest.raises(OSError) as e:
                os.read(host, 100) or os.write(host, b"y")
            assert e.value.errno == errno.EIO
        finally:
            os.close(host)
        master2, slave2 = pty.open()
        assert os.path.realpath(link_path) == slave2 and pty.plugs == 2
    finally:
        pty.close()


# ------------------------------------------------------------------------------------------
# The simulated SLCAN adapter: the protocol as seen from a serial terminal
# ------------------------------------------------------------------------------------------


def test_frame_bits_are_the_worst_case_lengths_of_the_literature():
    # Davis, Burns, Bril, Lukkien (2007): 55 + 10n bits (11-bit ID), 80 + 10n (29-bit ID), worst-case stuffing
    for n in range(9):
        assert frame_bits(can.Message(arbitration_id=1, is_extended_id=False, data=bytes(n))) == 55 + 10 * n
        assert frame_bits(can.Message(arbitration_id=1, is_extended_id=True, data=bytes(n))) == 80 + 10 * n


def test_slcan_frames_format_and_parse_as_lawicel_lines():
    std = can.Message(arbitration_id=0x1A2, is_extended_id=False, data=b"\x01\xab")
    ext = can.Message(arbitration_id=0x1234ABCD, is_extended_id=True, data=b"")
    rtr = can.Message(arbitration_id=0x7FF, is_extended_id=False, is_remote_frame=True, dlc=8)
    assert format_frame(std) == b"t1A2201AB\r"
    assert format_frame(ext, timestamp_ms=61234) == b"T1234ABCD004D2\r"  # 61234 ms mod 60000 = 0x04D2
    assert format_frame(rtr) == b"r7FF8\r"
    for msg in (std, ext, rtr):
        back = parse_frame(format_frame(msg)[:-1])
        assert (back.arbitration_id, back.is_extended_id, back.is_remote_frame, back.dlc, bytes(back.data)) == (
            msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.dlc, bytes(msg.data))


@pytest.fixture
def adapter_and_terminal():
    """A simulated adapter on a fresh memory channel, a node on that channel, and a raw serial terminal."""
    ch = channel()
    side, node = MemoryCanBus(ch), MemoryCanBus(ch)
    clock = FakeClock()
    adapter = SimSlcanAdapter(side, clock=clock)
    term = serial.serial_for_url(adapter.path, timeout=0)
    yield adapter, node, term, clock
    term.close()
    adapter.close()
    side.shutdown()
    node.shutdown()


def converse(adapter: SimSlcanAdapter, term: serial.SerialBase, command: bytes, replies: int = 1) -> bytes:
    """Send ``command``, pump the adapter, return its replies (``replies`` of CR/BEL-terminated lines)."""
    term.write(command)
    out = bytearray()
    deadline = time.monotonic() + 1.0
    while out.count(b"\r") + out.count(b"\a") < replies and time.monotonic() < deadline:
        adapter.poll()
        out += term.read(1024)
    return bytes(out)


def test_slcan_adapter_answers_the_lawicel_commands(adapter_and_terminal):
    adapter, node, term, clock = adapter_and_terminal
    assert converse(adapter, term, b"V\r") == b"V1013\r"
    assert converse(adapter, term, b"N\r") == b"NSIM1\r"
    assert converse(adapter, term, b"S8\r") == b"\r" and adapter.bitrate == 1_000_000
    assert converse(adapter, term, b"S\r") == b"\a"
    assert converse(adapter, term, b"Z1\r") == b"\r" and adapter.timestamps
    assert converse(adapter, term, b"t1230\r") == b"\a"  # channel closed: not sent
    assert node.recv(0.0) is None
    assert converse(adapter, term, b"O\r") == b"\r" and adapter.is_open
    assert converse(adapter, term, b"S6\r") == b"\a" and adapter.bitrate == 1_000_000  # not while open
    assert converse(adapter, term, b"L\r") == b"\a"  # mode change needs C first
    assert converse(adapter, term, b"t12320102\r") == b"z\r"
    assert converse(adapter, term, b"T1FFFFFFF0\r") == b"Z\r"
    assert converse(adapter, term, b"r7FF4\r") == b"z\r"
    got = [node.recv(0.0) for _ in range(3)]
    assert [(m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data)) for m in got] == [
        (0x123, False, False, 2, b"\x01\x02"), (0x1FFFFFFF, True, False, 0, b""), (0x7FF, False, True, 4, b"")]
    clock.t = 101.234
    node.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=b"\xde\xad"))
    stamp = f"{101234 % 60000:04X}".encode()
    assert converse(adapter, term, b"") == b"t1012DEAD" + stamp + b"\r"  # with the millisecond stamp
    assert converse(adapter, term, b"F\r") == b"F00\r"
    assert converse(adapter, term, b"d1231AA\r") == b"\a"  # CAN FD: not this adapter
    assert converse(adapter, term, b"C\r") == b"\r" and not adapter.is_open
    node.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=b""))
    adapter.poll()
    assert adapter.dropped_closed == 1 and term.read(100) == b""
    assert converse(adapter, term, b"L\r") == b"\r" and adapter.listen_only
    assert converse(adapter, term, b"t1230\r") == b"\a"  # listen-only never transmits
    assert adapter.rejected == Counter({"S": 2, "t": 2, "L": 1, "d": 1})


def test_slcan_adapter_counts_garbled_lines_and_keeps_going(adapter_and_terminal):
    adapter, node, term, _ = adapter_and_terminal
    converse(adapter, term, b"O\r")
    bad = [b"tXYZ0\r", b"t12\r", b"t1239AA\r", b"t80000\r", b"t1232AA\r", b"T123\r", b"t123\xff\r",
           b"t" + b"1" * 100 + b"\r"]
    replies = converse(adapter, term, b"".join(bad), replies=len(bad))
    assert replies == b"\a" * len(bad)
    assert adapter.garbled == Counter(
        {"bad_id": 1, "short": 2, "bad_dlc": 1, "id_out_of_range": 1, "bad_length": 1, "non_ascii": 1, "overlong": 1})
    assert node.recv(0.0) is None
    assert converse(adapter, term, b"t1231AA\r") == b"z\r"  # and the next good line goes through
    assert bytes(node.recv(0.0).data) == b"\xaa"


def test_slcan_adapter_never_forwards_more_than_the_bus_carries(adapter_and_terminal):
    adapter, node, term, clock = adapter_and_terminal
    frame = can.Message(arbitration_id=0x101, is_extended_id=False, data=bytes(8))
    bits = frame_bits(frame)
    for bitrate, code in ((500_000, b"S6\r"), (1_000_000, b"S8\r")):
        converse(adapter, term, b"C\r")  # a closed adapter drains the bus: the frames go after O
        converse(adapter, term, code)
        converse(adapter, term, b"O\r")
        for _ in range(1000):
            node.send(frame)
        start = adapter.frames_to_host
        for _ in range(100):  # 100 ms of polls, 1 ms apart
            clock.advance(0.001)
            adapter.poll()
            term.read(65536)
        forwarded = adapter.frames_to_host - start
        capacity = (0.1 + adapter.burst_window_s) * bitrate / bits  # the time, plus the bucket
        assert 0.8 * capacity <= forwarded <= capacity + 1, (bitrate, forwarded, capacity)


def test_slcan_adapter_drops_frames_while_no_host_has_the_port_open():
    ch = channel()
    side, node = MemoryCanBus(ch), MemoryCanBus(ch)
    adapter = SimSlcanAdapter(side)
    try:
        term = serial.serial_for_url(adapter.path, timeout=0)
        converse(adapter, term, b"O\r")
        term.close()
        node.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=b"\x01"))
        adapter.poll()
        assert adapter.dropped_no_host == 1 and not adapter.host_connected and adapter.frames_to_host == 0
    finally:
        adapter.close()
        side.shutdown()
        node.shutdown()


def test_slcan_adapter_unplug_fails_the_host_and_plug_comes_back_closed(adapter_and_terminal):
    adapter, node, term, _ = adapter_and_terminal
    converse(adapter, term, b"O\r")
    adapter.unplug()
    with pytest.raises(serial.SerialException):
        term.read(10)
    node.send(can.Message(arbitration_id=0x101, is_extended_id=False, data=b""))
    adapter.poll()  # unplugged: nothing raised, and the frame does not wait for the replug
    assert adapter.dropped_closed == 1
    adapter.plug()
    assert not adapter.is_open and adapter.bitrate == adapter.default_bitrate


# ------------------------------------------------------------------------------------------
# ReconnectingCanBus with a bus the test controls
# ------------------------------------------------------------------------------------------


class StatefulBus(MemoryCanBus):
    """A memory bus whose controller state the test sets (python-can's ``bus.state``)."""

    next_state = can.BusState.ACTIVE

    @property
    def state(self) -> can.BusState:
        return StatefulBus.next_state

    @state.setter
    def state(self, value: can.BusState) -> None:
        StatefulBus.next_state = value


class Factory:
    """Makes StatefulBus buses, or fails while ``fail`` is set; records what it made."""

    def __init__(self) -> None:
        self.fail = False
        self.made: list[StatefulBus] = []
        self.args: list[tuple] = []

    def __call__(self, interface: str, channel_name: str, bitrate: int | None = None, **kwargs) -> can.BusABC:
        self.args.append((interface, channel_name, bitrate, kwargs))
        if self.fail:
            raise OSError(f"CAN interface {interface!r} channel {channel_name!r}: no device")
        bus = StatefulBus(channel_name)
        self.made.append(bus)
        return bus


@pytest.fixture
def wrapped():
    StatefulBus.next_state = can.BusState.ACTIVE
    ch = channel()
    clock, factory = FakeClock(), Factory()
    bus = ReconnectingCanBus("fake", ch, 500000, clock=clock, bus_factory=factory, state_poll_s=0.25,
                             backoff_initial_s=0.125, backoff_max_s=1.0, receive_own_messages=False)
    peer = MemoryCanBus(ch)
    yield bus, peer, clock, factory
    bus.shutdown()
    peer.shutdown()
    for b in factory.made:
        b.shutdown()


def test_reconnecting_bus_passes_its_arguments_and_opens_on_first_use(wrapped):
    bus, peer, _, factory = wrapped
    assert factory.args == [] and bus.state == "connecting"
    assert bus.recv(0.0) is None and bus.state == "ok"
    assert factory.args == [("fake", bus.channel, 500000, {"receive_own_messages": False})]
    peer.send(msg(0x42))
    assert bus.recv(0.0).arbitration_id == 0x42 and bus.frames_received == 1


def test_reconnecting_bus_down_returns_none_raises_on_send_and_reopens_with_backoff(wrapped):
    bus, peer, clock, factory = wrapped
    bus.open()
    factory.made[0].shutdown()  # the interface dies under us
    assert bus.recv(0.0) is None
    assert bus.state == "error" and bus.faults["bus_error"] == 1 and bus.channel in bus.error
    factory.fail = True
    with pytest.raises(can.CanOperationError):
        bus.send(msg(1))  # not due: no attempt
    assert len(factory.args) == 1
    clock.advance(0.125)
    assert bus.recv(0.0) is None and bus.open_failures == 1 and len(factory.args) == 2
    factory.fail = False
    clock.advance(0.125)
    assert bus.recv(0.0) is None and len(factory.args) == 2  # back-off doubled to 0.25 s
    clock.advance(0.125)
    bus.send(msg(7))
    assert bus.state == "ok" and bus.reconnects == 1 and peer.recv(0.0).arbitration_id == 7


def test_reconnecting_bus_restarts_after_bus_off_and_counts_error_passive_once(wrapped):
    bus, peer, clock, factory = wrapped
    bus.open()
    StatefulBus.next_state = can.BusState.PASSIVE
    for _ in range(3):
        clock.advance(0.25)
        bus.recv(0.0)
    assert bus.faults["error_passive"] == 1 and bus.bus_state == "passive" and bus.state == "ok"
    StatefulBus.next_state = can.BusState.ERROR
    clock.advance(0.25)
    assert bus.recv(0.0) is None
    assert bus.faults["bus_off"] == 1 and bus.state == "error" and "bus-off" in bus.error
    StatefulBus.next_state = can.BusState.ACTIVE
    clock.advance(0.125)
    bus.recv(0.0)
    assert bus.state == "ok" and bus.reconnects == 1 and len(factory.made) == 2 and bus.bus_state == "active"


def test_reconnecting_bus_reapplies_filters_after_reopening(wrapped):
    bus, peer, clock, factory = wrapped
    bus.set_filters([{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}])
    bus.open()
    factory.made[0].shutdown()
    bus.recv(0.0)
    clock.advance(0.125)
    bus.recv(0.0)
    assert bus.state == "ok"
    peer.send(msg(0x200))
    peer.send(msg(0x100))
    assert bus.recv(0.0).arbitration_id == 0x100
    assert factory.made[1].filters == bus.filters


def test_reconnecting_bus_send_timeout_is_raised_and_counted_but_keeps_the_bus():
    class SlowBus(MemoryCanBus):
        def send(self, m: can.Message, timeout: float | None = None) -> None:
            assert timeout == pytest.approx(0.005)
            raise can.CanOperationError("Could not write to serial device") from serial.SerialTimeoutException("Write timeout")

    bus = ReconnectingCanBus("x", channel(), bus_factory=lambda i, c, b=None, **k: SlowBus(c))
    try:
        with pytest.raises(can.CanOperationError):
            bus.send(msg(1))
        assert bus.send_timeouts == 1 and bus.state == "ok" and not bus.faults
    finally:
        bus.shutdown()


def test_reconnecting_bus_skips_lines_the_interface_cannot_parse():
    class GarbledOnce(MemoryCanBus):
        garbled = 2

        def _recv_internal(self, timeout):
            if self.garbled:
                self.garbled -= 1
                raise ValueError("invalid literal for int() with base 16: 'XYZ'")
            return super()._recv_internal(timeout)

    ch = channel()
    peer = MemoryCanBus(ch)
    bus = ReconnectingCanBus("x", ch, bus_factory=lambda i, c, b=None, **k: GarbledOnce(c))
    try:
        bus.open()
        peer.send(msg(0x55))
        assert bus.recv(0.0).arbitration_id == 0x55
        assert bus.faults["garbled"] == 2 and bus.state == "ok"
    finally:
        bus.shutdown()
        peer.shutdown()


def test_drivers_sharing_a_reconnecting_bus_both_show_its_faults_and_never_raise(wrapped):
    bus, peer, clock, factory = wrapped
    codec = ActuatorBusCodec()
    encoders = EncoderDriver(bus, codec, EncoderAngleTracker(0.008675))
    servo = ServoDriver(bus, codec)
    bus.open()
    peer.send(codec.encode_encoder_counts(EncoderCounts(1, 2, 1)))
    assert len(encoders.read(0.0)) == 1
    servo.write(0.0, ServoCommand(1.0, 1.0))
    assert peer.recv(0.0) is not None
    factory.made[0].shutdown()
    factory.fail = True
    assert encoders.read(0.01) == []
    servo.write(0.01, ServoCommand(1.0, 1.0))
    servo.safe(0.02)
    for driver in (encoders, servo):
        assert driver.health.update(0.02) == "error" and bus.channel in driver.health.error
        assert driver.health.rejected["bus_error"] == 1
    assert servo.health.rejected["send_failed"] == 2
    clock.advance(0.125)
    encoders.read(0.12)
    servo.write(0.12, ServoCommand(1.0, 1.0))
    assert encoders.health.rejected["open_failed"] == servo.health.rejected["open_failed"] == 1
    factory.fail = False
    clock.advance(0.25)
    servo.write(0.32, ServoCommand(1.0, 1.0))
    assert servo.health.error is None and servo.health.update(0.32) != "error"  # sent again
    servo.take_status(0.33, codec.encode_dac_status(DacStatus(1.0, 1.0, servo.sequence, False, False)))
    assert servo.health.update(0.33) == "ok"  # and the node acknowledges it: the servo's health is the node's
    peer.send(codec.encode_encoder_counts(EncoderCounts(1, 2, 2)))
    assert len(encoders.read(0.33)) == 1 and encoders.health.update(0.33) == "ok"


def test_encoder_driver_on_a_raw_slcan_bus_counts_a_garbled_line_instead_of_raising():
    ch = channel()
    side, node = MemoryCanBus(ch), MemoryCanBus(ch)
    adapter = SimSlcanAdapter(side)
    host = open_can_bus("slcan", adapter.path, bitrate=500000)
    try:
        codec = ActuatorBusCodec()
        driver = EncoderDriver(host, codec, EncoderAngleTracker(0.008675))
        adapter.poll()
        adapter.inject_to_host(b"t1Q12AA\r")
        deadline = time.monotonic() + 1.0
        while not driver.health.rejected and time.monotonic() < deadline:
            driver.read(0.0)
        assert driver.health.rejected == {"garbled": 1} and "ValueError" in driver.health.error
    finally:
        host.shutdown()
        adapter.close()
        side.shutdown()
        node.shutdown()


def test_slcan_send_never_blocks_on_a_full_line_and_the_queued_lines_arrive_whole():
    ch = channel()
    side, node = MemoryCanBus(ch), MemoryCanBus(ch)
    adapter = SimSlcanAdapter(side)
    bus = ReconnectingCanBus("slcan", adapter.path, 500000)
    try:
        assert bus.open()
        frame = can.Message(arbitration_id=0x201, is_extended_id=False, data=bytes(range(6)))
        sent = 0
        t0 = time.monotonic()
        for _ in range(5000):  # 110 kB of lines; the adapter reads none of it for now
            try:
                bus.send(frame)
                sent += 1
            except can.CanOperationError:
                pass
        assert time.monotonic() - t0 < 5.0  # a blocking write would wait forever here
        assert bus.send_timeouts == 5000 - sent > 0 and bus.state == "ok" and not bus.faults
        got = 0
        deadline = time.monotonic() + 5.0
        while got < sent and time.monotonic() < deadline:
            adapter.poll()
            bus.recv(0.0)  # flushes the lines still queued in the bus
            while (m := node.recv(0.0)) is not None:
                assert bytes(m.data) == bytes(range(6))
                got += 1
        assert got == sent and not adapter.garbled  # every line that was accepted arrived, none torn
    finally:
        bus.shutdown()
        adapter.close()
        side.shutdown()
        node.shutdown()
