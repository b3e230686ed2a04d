"""Contract suites for the transports, re-run against every backend (python-can's back-to-back manner).

Byte links (``ByteSource``): ``MemoryByteLink`` (the lockstep simulation's),
``SerialByteLink`` on a pseudo-terminal (a real serial device for pyserial, fed by the
simulation's ``FdByteWriter``), and ``SerialByteLink`` on pyserial's ``loop://``.

CAN buses: python-can ``memory`` (drivers/memory_can.py), ``virtual``, ``slcan`` over a
pty served by the simulated Lawicel adapter (hil/sim/slcan_adapter.py), and
``ReconnectingCanBus`` over each of the three.

Then the GPS, encoder and servo drivers run over every backend with the real codecs
(drivers.nmea.format_* for the bytes, ActuatorBusCodec with configs/boat.dbc for the
frames) and must give exactly what the pure codec gives; the simulated DAC node
zeroes its outputs 200 ms after the commands stop, over every CAN backend.

"Never blocks" is checked with ``StallMeter``: a call stalled if its thread slept in it (a
voluntary context switch, getrusage RUSAGE_THREAD) for longer than the limit.  The time slept
is the call's wall time less the thread's time on a CPU and waiting for one
(/proc/thread-self/schedstat), so a call that was preempted on a busy machine, or that slept
a moment in the kernel and then waited for the CPU, is not a stall; a read that blocks
waiting for data sleeps.  ``test_stall_meter_flags_a_blocking_read`` shows a pyserial read
with a 100 ms timeout is caught.
"""

from __future__ import annotations

import itertools
import random
import resource
import time
from dataclasses import dataclass, field
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any, Callable, Iterator

import can
import pytest
import serial

from drivers.actuator_bus import EncoderDriver, ServoDriver
from drivers.can_codec import ActuatorBusCodec, DacCommand, EncoderAngleTracker, EncoderCounts
from drivers.can_link import ReconnectingCanBus
from common.geo import UtmProjection
from drivers.gps import GpsDriver
from drivers.nmea import NmeaDecoder, NmeaFramer, format_gga, format_hdt, format_rmc, format_vtg
from drivers.serial_link import SerialByteLink
from common.signals import EncoderAngles, ServoCommand
from drivers.can_link import open_can_bus
from drivers.transports import MemoryByteLink
from hil.sim.devices import DacNodeParams, SimDacNode
from hil.sim.slcan_adapter import SimSlcanAdapter
from hil.sim.wire_links import FdByteWriter, PtyDevice

TICK_S = 0.01
DEG_PER_PULSE = 0.008675
_ids = itertools.count()


def unique(prefix: str) -> str:
    return f"{prefix}_{next(_ids)}"


# ------------------------------------------------------------------------------------------
# Measuring "never blocks"
# ------------------------------------------------------------------------------------------


def _voluntary_switches() -> int:
    return resource.getrusage(resource.RUSAGE_THREAD).ru_nvcsw


_SCHEDSTAT = Path("/proc/thread-self/schedstat")


def _running_or_runnable_s() -> float | None:
    """The calling thread's time on a CPU plus its time waiting in a run queue (s), or None
    where the kernel does not report it."""
    try:
        on_cpu_ns, waiting_ns, _ = _SCHEDSTAT.read_text().split()
    except (OSError, ValueError):
        return None
    return (int(on_cpu_ns) + int(waiting_ns)) * 1e-9


@dataclass
class StallMeter:
    """Times calls; a stall is a call in which the thread slept, for longer than ``limit_s``
    (without schedstat: a call longer than ``limit_s`` in which it slept at all)."""

    limit_s: float = TICK_S
    calls: int = 0
    max_s: float = 0.0
    stalls: list[tuple[str, float]] = field(default_factory=list)

    def __call__(self, fn: Callable[..., Any], *args: Any) -> Any:
        v0 = _voluntary_switches()
        busy0 = _running_or_runnable_s()
        t0 = time.perf_counter()
        try:
            return fn(*args)
        finally:
            dt = time.perf_counter() - t0
            busy1 = _running_or_runnable_s()
            slept = _voluntary_switches() > v0
            asleep_s = dt - (busy1 - busy0) if busy0 is not None and busy1 is not None else dt
            self.calls += 1
            self.max_s = max(self.max_s, dt)
            if slept and asleep_s > self.limit_s:
                self.stalls.append((getattr(fn, "__qualname__", repr(fn)), dt))


def test_stall_meter_flags_a_blocking_read():
    with PtyDevice() as pty:
        port = serial.serial_for_url(pty.path, timeout=0.1)  # a blocking read: waits 100 ms for a byte
        try:
            meter = StallMeter()
            assert meter(port.read, 1) == b""
            assert len(meter.stalls) == 1 and meter.stalls[0][1] >= 0.1
            meter(sum, [1, 2, 3])  # a busy call that never sleeps is never a stall
            assert len(meter.stalls) == 1 and meter.calls == 2
        finally:
            port.close()


class FakeClock:
    """A clock the test moves (the reconnecting transports' back-off runs on it)."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += dt


# ------------------------------------------------------------------------------------------
# Byte-link backends
# ------------------------------------------------------------------------------------------


class ByteBackend:
    """A ByteSource under test plus the device end that feeds it."""

    name = ""
    can_lose_peer = False
    link: Any

    def feed(self, data: bytes) -> None:
        raise NotImplementedError

    def pump(self) -> None:
        pass

    def lose_peer(self) -> None:
        raise NotImplementedError

    def restore_peer(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        self.link.close()


class MemoryBackend(ByteBackend):
    name = "memory"

    def __init__(self) -> None:
        self.link = MemoryByteLink()

    def feed(self, data: bytes) -> None:
        self.link.write(data, 0.0)


class PtyBackend(ByteBackend):
    """SerialByteLink on a pty, fed by the simulation's FdByteWriter; the host opens a stable symlink."""

    name = "pty"
    can_lose_peer = True

    def __init__(self, tmp_path: Path) -> None:
        self.clock = FakeClock()
        self.pty = PtyDevice(tmp_path / unique("ttyGPS"))
        master, _ = self.pty.open()
        self.writer = FdByteWriter(master)
        self.link = SerialByteLink(self.pty.path, 38400, clock=self.clock, backoff_initial_s=0.1, backoff_max_s=0.4)
        assert self.link.open()

    def feed(self, data: bytes) -> None:
        self.writer.write(data, 0.0)
        self.writer.flush(1.0)

    def pump(self) -> None:
        self.writer.flush(1.0)

    def lose_peer(self) -> None:
        self.pty.close()
        self.writer.set_fd(None)

    def restore_peer(self) -> None:
        master, _ = self.pty.open()
        self.writer.set_fd(master)

    def close(self) -> None:
        self.link.close()
        self.pty.close()


class LoopBackend(ByteBackend):
    """pyserial's loop:// (what is written comes back); there is no peer to lose."""

    name = "loop"

    def __init__(self) -> None:
        self.link = SerialByteLink("loop://", 38400)
        assert self.link.open()

    def feed(self, data: bytes) -> None:
        assert self.link.write(data) == len(data)


@pytest.fixture(params=["memory", "pty", "loop"])
def byte_backend(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[ByteBackend]:
    backend: ByteBackend
    if request.param == "memory":
        backend = MemoryBackend()
    elif request.param == "pty":
        backend = PtyBackend(tmp_path)
    else:
        backend = LoopBackend()
    try:
        yield backend
    finally:
        backend.close()


def read_until(backend: ByteBackend, n: int, timeout_s: float = 2.0) -> bytes:
    """Read (and pump the device end) until ``n`` bytes have arrived or the time is up."""
    out = bytearray()
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        backend.pump()
        chunk = backend.link.read(1.0)
        if chunk:
            out += chunk
        else:
            time.sleep(0.0002)
    return bytes(out)


def test_bytes_arrive_in_order_and_complete_across_chunk_boundaries(byte_backend):
    rng = random.Random(11)
    chunks = [rng.randbytes(rng.randint(1, 300)) for _ in range(150)]  # ~22 kB: more than a pty buffers
    expected = b"".join(chunks)
    for chunk in chunks[:75]:
        byte_backend.feed(chunk)
    first = read_until(byte_backend, 1)
    for chunk in chunks[75:]:
        byte_backend.feed(chunk)
    got = first + read_until(byte_backend, len(expected) - len(first))
    assert got == expected
    assert byte_backend.link.read(1.0) == b""


def test_read_returns_nothing_at_once_when_nothing_is_there(byte_backend):
    meter = StallMeter()
    for _ in range(200):
        assert meter(byte_backend.link.read, 1.0) == b""
    byte_backend.feed(b"x")
    assert read_until(byte_backend, 1) == b"x"
    for _ in range(50):
        assert meter(byte_backend.link.read, 1.0) == b""
    assert meter.stalls == [], f"reads slept longer than a tick: {meter.stalls}"


def test_close_then_reopen_delivers_what_is_sent_after_reopening(byte_backend):
    link = byte_backend.link
    byte_backend.feed(b"$before\r\n")
    assert read_until(byte_backend, 9) == b"$before\r\n"
    link.close()
    link.close()  # twice is harmless
    assert link.read(1.0) == b""
    link.open()
    byte_backend.feed(b"$after reopening\r\n")
    assert read_until(byte_backend, 18) == b"$after reopening\r\n"


@pytest.fixture
def pty_backend(tmp_path: Path) -> Iterator[PtyBackend]:
    """The one byte backend with a device end that can go away (memory and loop:// have none)."""
    backend = PtyBackend(tmp_path)
    try:
        yield backend
    finally:
        backend.close()


def test_a_peer_that_goes_away_gives_an_error_state_and_comes_back(pty_backend):
    byte_backend = pty_backend
    assert byte_backend.can_lose_peer
    link = byte_backend.link
    byte_backend.feed(b"$one\r\n")
    assert read_until(byte_backend, 6) == b"$one\r\n"
    byte_backend.lose_peer()
    for _ in range(20):
        assert link.read(1.0) == b""  # never raises
    assert link.state == "error"
    assert link.port in (link.error or "")
    assert link.faults["read_error"] + link.faults["node_gone"] == 1
    byte_backend.clock.advance(0.1)
    assert link.read(1.0) == b""  # the retry finds no device yet (the link is gone): back-off grows
    assert link.state == "error" and link.open_failures == 1
    byte_backend.restore_peer()
    byte_backend.clock.advance(0.2)
    link.read(1.0)
    assert link.state == "ok" and link.reconnects == 1 and link.error is None
    byte_backend.feed(b"$three\r\n")
    assert read_until(byte_backend, 8).endswith(b"$three\r\n")


# ------------------------------------------------------------------------------------------
# GPS driver over every byte backend
# ------------------------------------------------------------------------------------------

ORIGIN = (48.1173, 11.5167)


def nmea_stream(epochs: int, start_s: float = 0.0) -> bytes:
    """Receiver epochs at 10 Hz (GGA, RMC, VTG, HDT), a line with a bad checksum and some line noise."""
    utc0 = datetime(2024, 6, 15, 14, 0, 0, tzinfo=timezone.utc) + timedelta(seconds=start_s)
    lines = []
    for k in range(epochs):
        utc = utc0 + timedelta(seconds=0.1 * k)
        lat, lon = ORIGIN[0] + 1e-6 * k, ORIGIN[1] - 2e-6 * k
        lines += [
            format_gga(utc, lat, lon, satellites=11, hdop=0.9),
            format_rmc(utc, lat, lon, 3.0 + 0.01 * k, 45.0),
            format_vtg(3.0 + 0.01 * k, 45.0),
            format_hdt(44.0 + 0.1 * k),
        ]
    lines.insert(5, lines[1][:-2] + "00")  # a corrupted copy of the first RMC: bad checksum
    return ("\r\n".join(lines) + "\r\n").encode("ascii").replace(b"\r\n$GPVTG", b"\r\n\x00\x00noise$GPVTG", 1)


def test_gps_driver_gives_what_the_codec_gives_over_every_byte_backend(byte_backend):
    projection = UtmProjection.for_origin(*ORIGIN)
    data = nmea_stream(10)
    framer, decoder = NmeaFramer(), NmeaDecoder(projection)
    expected = [s for line in framer.feed(data) for s in decoder.decode(line, 5.0)]
    assert len(expected) == 10 * 4  # fix (GGA), velocity (RMC), velocity (VTG), heading (HDT) an epoch
    driver = GpsDriver(byte_backend.link, projection)
    driver.open()
    for i in range(0, len(data), 97):  # the device writes in pieces that cut sentences
        byte_backend.feed(data[i : i + 97])
    samples: list[object] = []
    deadline = time.monotonic() + 2.0
    while len(samples) < len(expected) and time.monotonic() < deadline:
        byte_backend.pump()
        samples += driver.read(5.0)
    assert samples == expected
    assert driver.health.rejected == decoder.counters.rejected == {"bad_checksum": 1}
    assert driver.health.state == "ok" and driver.health.error is None
    driver.close()


def test_gps_driver_health_shows_a_lost_port_and_recovers(tmp_path):
    backend = PtyBackend(tmp_path)
    try:
        projection = UtmProjection.for_origin(*ORIGIN)
        driver = GpsDriver(backend.link, projection, stale_after_s=0.5)
        data = nmea_stream(2)
        backend.feed(data)
        deadline = time.monotonic() + 2.0
        while driver.health.accepted < 2 and time.monotonic() < deadline:
            driver.read(1.0)
        assert driver.health.update(1.0) == "ok"
        backend.lose_peer()
        assert driver.read(1.1) == []
        assert driver.health.state == "error" and backend.link.port in driver.health.error
        assert driver.health.rejected["read_error"] + driver.health.rejected["node_gone"] == 1
        backend.restore_peer()
        backend.clock.advance(0.1)
        driver.read(1.2)  # reopens
        assert driver.health.error is None and driver.health.state == "ok"  # last fix 0.2 s old
        backend.feed(nmea_stream(2, start_s=1.0))
        deadline = time.monotonic() + 2.0
        while driver.health.accepted < 4 and time.monotonic() < deadline:
            driver.read(1.3)
        assert driver.health.accepted == 4 and driver.health.update(1.3) == "ok"
        assert backend.link.reconnects == 1
    finally:
        backend.close()


# ------------------------------------------------------------------------------------------
# CAN backends
# ------------------------------------------------------------------------------------------

CAN_BACKENDS = ["memory", "virtual", "slcan", "reconnecting-memory", "reconnecting-virtual", "reconnecting-slcan"]


class CanBackend:
    """``host``: the bus under test (the core's side); ``device``: a node's bus on the same CAN."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.reconnecting = kind.startswith("reconnecting-")
        base = kind.removeprefix("reconnecting-")
        self.base = base
        self.adapter: SimSlcanAdapter | None = None
        self._extra: list[can.BusABC] = []
        channel = unique(f"contract_{base}")
        if base == "slcan":
            self.device = open_can_bus("memory", channel)
            adapter_bus = open_can_bus("memory", channel)
            self._extra.append(adapter_bus)
            self.adapter = SimSlcanAdapter(adapter_bus)
            interface, host_channel, bitrate = "slcan", self.adapter.path, 500_000
        else:
            self.device = open_can_bus(base, channel)
            interface, host_channel, bitrate = base, channel, None
        self.host: Any
        if self.reconnecting:
            self.host = ReconnectingCanBus(interface, host_channel, bitrate)
            assert self.host.open(), self.host.error
        else:
            self.host = open_can_bus(interface, host_channel, bitrate)
        if self.adapter is not None:
            assert self.pump_until(lambda: self.adapter is not None and self.adapter.is_open)

    def pump(self) -> None:
        if self.adapter is not None:
            self.adapter.poll()

    def pump_until(self, done: Callable[[], bool], timeout_s: float = 2.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.pump()
            if done():
                return True
            time.sleep(0.0002)
        return False

    def recv_n(self, bus: Any, n: int, timeout_s: float = 2.0) -> list[can.Message]:
        out: list[can.Message] = []
        deadline = time.monotonic() + timeout_s
        while len(out) < n and time.monotonic() < deadline:
            self.pump()
            msg = bus.recv(0.0)
            if msg is not None:
                out.append(msg)
            else:
                time.sleep(0.0002)
        return out

    def close(self) -> None:
        for bus in (self.host, self.device, *self._extra):
            try:
                bus.shutdown()
            except can.CanError:
                pass
        if self.adapter is not None:
            self.adapter.close()


@pytest.fixture(params=CAN_BACKENDS)
def can_backend(request: pytest.FixtureRequest) -> Iterator[CanBackend]:
    backend = CanBackend(request.param)
    try:
        yield backend
    finally:
        backend.close()


def key(msg: can.Message) -> tuple[int, bool, bool, int, bytes]:
    return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.dlc, bytes(msg.data))


def frame_set() -> list[can.Message]:
    frames = []
    for ext, ids in ((False, (0x000, 0x123, 0x7FF)), (True, (0x0, 0x1ABCDEF0, 0x1FFFFFFF))):
        for i, arbitration_id in enumerate(ids):
            for n in range(9):
                frames.append(can.Message(arbitration_id=arbitration_id, is_extended_id=ext,
                                          data=bytes((17 * i + 3 * n + j) & 0xFF for j in range(n))))
        frames.append(can.Message(arbitration_id=ids[1], is_extended_id=ext, is_remote_frame=True, dlc=0))
        frames.append(can.Message(arbitration_id=ids[2], is_extended_id=ext, is_remote_frame=True, dlc=8))
    return frames


def test_standard_and_extended_frames_of_0_to_8_bytes_round_trip_both_ways(can_backend):
    frames = frame_set()
    for msg in frames:
        can_backend.host.send(msg)
    got = can_backend.recv_n(can_backend.device, len(frames))
    assert [key(m) for m in got] == [key(m) for m in frames]
    for msg in frames:
        can_backend.device.send(msg)
    got = can_backend.recv_n(can_backend.host, len(frames))
    assert [key(m) for m in got] == [key(m) for m in frames]
    assert can_backend.recv_n(can_backend.host, 1, timeout_s=0.02) == []  # nothing extra, no echo


def test_frames_keep_their_order_in_both_directions(can_backend):
    frames = [can.Message(arbitration_id=0x100 + i % 16, is_extended_id=False, data=i.to_bytes(2, "big"))
              for i in range(120)]
    for msg in frames:
        can_backend.device.send(msg)
    down = can_backend.recv_n(can_backend.host, len(frames))
    for msg in frames:
        can_backend.host.send(msg)
    up = can_backend.recv_n(can_backend.device, len(frames))
    assert [bytes(m.data) for m in down] == [bytes(m.data) for m in frames]
    assert [bytes(m.data) for m in up] == [bytes(m.data) for m in frames]


def test_recv_0_returns_none_at_once_when_nothing_is_there(can_backend):
    meter = StallMeter()
    for _ in range(100):
        can_backend.pump()
        assert meter(can_backend.host.recv, 0.0) is None
    assert can_backend.device.recv(0.0) is None
    assert meter.stalls == []


@pytest.fixture(scope="module")
def codec() -> ActuatorBusCodec:
    return ActuatorBusCodec()


def test_bad_input_is_counted_and_the_good_frame_after_it_still_read(can_backend, codec):
    """In process, a bad input is an error frame; on the serial line, a garbled SLCAN line."""
    good = codec.encode_encoder_counts(EncoderCounts(1000, 2000, 1))
    if can_backend.adapter is not None:
        can_backend.device.send(can.Message(is_error_frame=True, arbitration_id=0x4))  # no SLCAN form: dropped
        assert can_backend.pump_until(lambda: can_backend.adapter is not None and can_backend.adapter.not_forwarded == 1)
        can_backend.adapter.inject_to_host(b"tZZZ2AABB\r")
        expected_reason = "garbled"
    else:
        can_backend.device.send(can.Message(is_error_frame=True, arbitration_id=0x4))
        expected_reason = "error_frame"
    can_backend.device.send(good)
    driver = EncoderDriver(can_backend.host, codec, EncoderAngleTracker(DEG_PER_PULSE))
    samples: list[EncoderAngles] = []
    deadline = time.monotonic() + 2.0
    while not samples and time.monotonic() < deadline:
        can_backend.pump()
        samples += driver.read(1.0)
    assert len(samples) == 1 and samples[0].sequence == 1
    assert driver.health.rejected == {expected_reason: 1}
    if can_backend.reconnecting:
        assert can_backend.host.state == "ok"  # a bad line is not a reason to reconnect
        if expected_reason == "garbled":
            assert can_backend.host.faults["garbled"] == 1
        else:
            assert can_backend.host.error_frames == 1


# ------------------------------------------------------------------------------------------
# Encoder and servo drivers over every CAN backend
# ------------------------------------------------------------------------------------------


def encoder_counts() -> list[EncoderCounts]:
    """Counters crossing the 24-bit wrap both ways, with one lost frame (sequence 6 missing)."""
    out, throttle, steering = [], (1 << 24) - 40, 25
    for seq in range(1, 31):
        throttle = (throttle + 7) % (1 << 24)
        steering = (steering - 3) % (1 << 24)
        if seq != 6:
            out.append(EncoderCounts(throttle, steering, seq))
    return out


def test_encoder_driver_gives_what_the_codec_gives_over_every_can_backend(can_backend, codec):
    counts = encoder_counts()
    tracker = EncoderAngleTracker(DEG_PER_PULSE)
    expected = []
    for c in counts:
        th, st = tracker.update(codec.decode_encoder_counts(codec.encode_encoder_counts(c)))
        expected.append(EncoderAngles(2.0, th, st, c.sequence))
    driver = EncoderDriver(can_backend.host, codec, EncoderAngleTracker(DEG_PER_PULSE))
    can_backend.device.send(can.Message(arbitration_id=0x555, is_extended_id=False, data=b"\x01"))  # not ours
    for c in counts:
        can_backend.device.send(codec.encode_encoder_counts(c))
    samples: list[EncoderAngles] = []
    deadline = time.monotonic() + 2.0
    while len(samples) < len(expected) and time.monotonic() < deadline:
        can_backend.pump()
        samples += driver.read(2.0)
    assert samples == expected
    assert driver.health.rejected == {"lost_frames": 1}
    assert driver.other_frames == 1
    assert driver.health.update(2.0) == "ok"


def servo_commands() -> list[ServoCommand]:
    return [ServoCommand(12.0 * (k - 10) / 10.0, -3.0 + 0.37 * k) for k in range(21)]  # clamps at both ends


def dac_frames(codec: ActuatorBusCodec, commands: list[ServoCommand]) -> list[DacCommand]:
    return [
        codec.decode_dac_command(codec.encode_dac_command(DacCommand(c.throttle_volts, c.steering_volts, k + 1, True)))
        for k, c in enumerate(commands)
    ]


def test_servo_driver_frames_are_what_the_codec_gives_over_every_can_backend(can_backend, codec):
    commands = servo_commands()
    driver = ServoDriver(can_backend.host, codec)
    driver.open()
    for k, command in enumerate(commands):
        driver.write(k * TICK_S, command)
    driver.close()  # one more frame: 0 V, enable 0
    got = can_backend.recv_n(can_backend.device, len(commands) + 1)
    decoded = [codec.decode_dac_command(m) for m in got]
    assert decoded[:-1] == dac_frames(codec, commands)
    assert decoded[-1] == DacCommand(0.0, 0.0, len(commands) + 1, False)
    assert driver.health.accepted == len(commands) + 1 and not driver.health.rejected


def _deliver(backend: CanBackend, node: SimDacNode, t: float, expected_frames: int) -> None:
    assert backend.pump_until(lambda: (node.poll(t), node.frames_received)[1] >= expected_frames)


def test_dac_node_zeroes_outputs_200_ms_after_commands_stop_over_every_can_backend(can_backend, codec):
    params = DacNodeParams()
    node = SimDacNode(params, can_backend.device, codec)
    driver = ServoDriver(can_backend.host, codec)
    for k in range(20):
        t = k * TICK_S
        driver.write(t, ServoCommand(4.0, -2.0))
        _deliver(can_backend, node, t, k + 1)
    t_last = 19 * TICK_S + params.latency_s  # the last command applies here; then the commands stop
    throttle, steering = node.outputs(t_last + 0.15)
    assert throttle == pytest.approx(4.0, abs=1e-3) and steering == pytest.approx(-2.0, abs=1e-3)
    assert node.outputs(t_last + params.watchdog_s - 0.005) != (0.0, 0.0)
    assert node.outputs(t_last + params.watchdog_s + 0.005) == (0.0, 0.0)
    assert node.frames_received == 20  # no zero command was sent: the node's watchdog did it


def test_dac_node_outputs_zero_at_once_on_servo_safe_and_close_over_every_can_backend(can_backend, codec):
    params = DacNodeParams()
    node = SimDacNode(params, can_backend.device, codec)
    driver = ServoDriver(can_backend.host, codec)
    driver.open()
    driver.write(0.0, ServoCommand(5.0, 5.0))
    _deliver(can_backend, node, 0.0, 1)
    assert node.outputs(0.01) != (0.0, 0.0)
    driver.safe(0.02)
    _deliver(can_backend, node, 0.02, 2)
    assert node.outputs(0.02 + params.latency_s) == (0.0, 0.0)
    driver.write(0.03, ServoCommand(5.0, 5.0))
    _deliver(can_backend, node, 0.03, 3)
    assert node.outputs(0.04) != (0.0, 0.0)
    driver.close()
    _deliver(can_backend, node, 0.05, 4)
    assert node.outputs(0.05 + params.latency_s) == (0.0, 0.0)  # long before the 200 ms watchdog
