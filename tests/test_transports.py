"""Tests of drivers/transports.py (MemoryByteLink, open_can_bus) and the python-can
``memory`` backend of drivers/memory_can.py (python-can style back-to-back bus contract)."""

from __future__ import annotations

import itertools
import time

import can
import pytest

from drivers import memory_can
from drivers.memory_can import MemoryCanBus
from drivers.transports import MemoryByteLink, open_can_bus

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
