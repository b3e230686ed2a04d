"""The encoders' zero (``drivers.encoder_zero``): from the config, kept from the core that ran
before while the node's counters continue, or taken from the first frame; and a restarted core
against the same simulated encoder node, its field log replayed, and the simulation untouched."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from common.geo import UtmProjection

from drivers.can_codec import COUNTER_MODULUS, EncoderAngleTracker, EncoderCounts
from drivers.can_link import open_can_bus
from drivers.encoder_zero import EncoderZero, RecordedZero, ZeroFile, continues, state_dir
from drivers.transports import MemoryByteLink
from hil.core.config import DEFAULT_MISSION, ConfigError, EncodersConfig
from hil.core.configuration import build
from hil.core.ports import build_core
from hil.core.runtime import Core
from hil.record.field_log import LogWriter
from hil.record.replay import replay_log
from hil.sim.config import SimConfig, load_config
from hil.sim.harness import SimHarness, build_sim_core, build_world
from hil.sim.headless import run_headless
from hil.sim.world import SimWorld
from supervisor.mission import LocalPath, load_plan

DEG = 0.008675  # deg per pulse (Table 4-1)
TRAVEL = (120.0, 280.0)  # the default travels, deg
SCALE = (DEG, DEG)
_channels = itertools.count()


def _zero(recorded: RecordedZero | None = None, problem: str = "", store: ZeroFile | None = None,
          lines: list[str] | None = None, calibrated: tuple[int, int] | None = None) -> EncoderZero:
    return EncoderZero(SCALE, TRAVEL, calibrated=calibrated, recorded=recorded, problem=problem, store=store,
                       say=None if lines is None else lines.append)


def _first_angles(zero: EncoderZero, counts: tuple[int, int]) -> tuple[float, float]:
    tracker = EncoderAngleTracker(DEG, zero.calibrated, zero.choose)
    angles = tracker.update(EncoderCounts(counts[0], counts[1], 7))
    assert angles is not None
    zero.note(0.0, tracker, angles)
    return angles


def _pulses(deg: float) -> int:
    return round(deg / DEG)


# ---------------------------------------------------------------- the continuity rule
def test_counts_that_continue_the_recorded_ones_keep_the_zero_and_say_so() -> None:
    zero0 = (5_000_000, 9_000_000)
    recorded = RecordedZero(zero0, (zero0[0] + _pulses(24.0), zero0[1] + _pulses(45.0)), 1_798_210_546.85)
    lines: list[str] = []
    # The arm moved another 2 deg by hand while no core ran.
    throttle, steering = _first_angles(_zero(recorded, lines=lines), (recorded.last[0] + _pulses(2.0), recorded.last[1]))
    assert throttle == pytest.approx(26.0, abs=DEG) and steering == pytest.approx(45.0, abs=DEG)
    assert lines == ["encoders: zero kept from the core that ran until 14:55:46 UTC (the node's counters continue): "
                     "throttle arm at 26.0 deg, wheel 45.0 deg"]


def test_counts_that_do_not_continue_are_a_restarted_node_and_the_first_frame_is_the_zero() -> None:
    recorded = RecordedZero((5_000_000, 9_000_000), (5_002_766, 9_005_187), 1_798_210_546.85)
    for first in [(1_234_567, 9_005_187),  # the throttle counter elsewhere (the steering's by chance close)
                  (5_002_766 + _pulses(121.0), 9_005_187)]:  # further than the arm's whole travel
        lines: list[str] = []
        assert _first_angles(_zero(recorded, lines=lines), first) == (0.0, 0.0)
        assert lines == ["encoders: zero taken from the first frame (the node's counters do not continue those of "
                         "the core that ran until 14:55:46 UTC: the node was restarted): the throttle arm must be at "
                         "neutral and the wheel centred now"]


def test_counts_within_travel_of_the_last_but_not_of_the_zero_do_not_continue() -> None:
    zero0 = (5_000_000, 9_000_000)
    recorded = RecordedZero(zero0, (zero0[0] + _pulses(100.0), zero0[1]), 0.0)
    assert not continues(recorded, (zero0[0] + _pulses(150.0), zero0[1]), (_pulses(120.0), _pulses(280.0)))


def test_the_counters_wrap_around_2_24_between_the_two_cores() -> None:
    zero0 = (COUNTER_MODULUS - _pulses(10.0), 100)  # neutral 10 deg below the wrap; the wheel's just above 0
    last = ((zero0[0] + _pulses(8.0)) % COUNTER_MODULUS, 50)
    recorded = RecordedZero(zero0, last, 0.0)
    first = ((zero0[0] + _pulses(20.0)) % COUNTER_MODULUS, COUNTER_MODULUS - 30)  # both across the wrap
    assert first[0] < zero0[0]
    throttle, steering = _first_angles(_zero(recorded), first)
    assert throttle == pytest.approx(20.0, abs=DEG)
    assert steering == pytest.approx(-130 * DEG)


def test_a_calibrated_zero_wins_over_a_kept_one_and_over_the_first_frame(tmp_path: Path) -> None:
    store = ZeroFile(tmp_path / "z.json")
    store.save(RecordedZero((5_000_000, 9_000_000), (5_002_766, 9_005_187), 0.0))
    calibrated = (5_001_000, 9_001_000)
    lines: list[str] = []
    zero = EncoderZero.build(SCALE, TRAVEL, calibrated, zero_file=store, say=lines.append)
    assert zero is not None and zero.recorded is None  # the file is not even read
    assert _first_angles(zero, (5_002_766, 9_005_187)) == (1766 * DEG, 4187 * DEG)
    assert lines[0].startswith("encoders: zero from the config (throttle_zero_count, steering_zero_count): ")


def test_the_calibrated_zero_is_both_keys_or_neither() -> None:
    assert build(EncodersConfig, {"throttle_zero_count": 1, "steering_zero_count": 2}, "t").calibrated_zero == (1, 2)
    assert EncodersConfig().calibrated_zero is None
    with pytest.raises(ConfigError, match="set together"):
        build(EncodersConfig, {"throttle_zero_count": 1}, "t")
    with pytest.raises(ConfigError, match="range"):
        build(EncodersConfig, {"throttle_zero_count": 1 << 24, "steering_zero_count": 0}, "t")


# ---------------------------------------------------------------- the state file
def test_the_state_file_round_trips_and_leaves_no_temporary_file(tmp_path: Path) -> None:
    store = ZeroFile.for_channel("slcan", "/dev/serial/by-id/usb-CANable", tmp_path)
    assert store.path == tmp_path / "encoders-slcan-_dev_serial_by-id_usb-CANable.json"
    assert store.load() == (None, "")
    recorded = RecordedZero((1, 2), (3, 4), 1_798_210_546.85)
    store.save(recorded)
    assert store.load() == (recorded, "")
    assert [p.name for p in tmp_path.iterdir()] == [store.path.name]


def test_the_state_directory_follows_xdg_state_home(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    assert state_dir() == tmp_path / "hil"
    monkeypatch.delenv("XDG_STATE_HOME")
    assert state_dir() == Path.home() / ".local" / "state" / "hil"


@pytest.mark.parametrize("content", [b"{not json", b"\xff\xfe", b"[1, 2]", b'{"format": 1, "zero": [1, 2]}',
                                     b'{"format": 1, "zero": [1, 16777216], "last": [1, 2], "until_utc": 0}',
                                     b'{"format": 2, "zero": [1, 2], "last": [1, 2], "until_utc": 0}'])
def test_a_damaged_state_file_is_one_line_and_the_first_frame_rule(tmp_path: Path, content: bytes) -> None:
    store = ZeroFile(tmp_path / "z.json")
    store.path.write_bytes(content)
    lines: list[str] = []
    zero = EncoderZero.build(SCALE, TRAVEL, None, zero_file=store, say=lines.append)
    assert zero is not None and zero.recorded is None
    assert _first_angles(zero, (1, 2)) == (0.0, 0.0)
    assert len(lines) == 1
    assert lines[0].startswith(f"encoders: zero taken from the first frame ({store.path} is damaged (")
    assert lines[0].endswith("): the throttle arm must be at neutral and the wheel centred now")


def test_an_unreadable_state_file_and_no_state_file(tmp_path: Path) -> None:
    unreadable = ZeroFile(tmp_path)  # a directory where the file should be
    recorded, problem = unreadable.load()
    assert recorded is None and problem.startswith(f"{tmp_path} is unreadable (")
    lines: list[str] = []
    _first_angles(_zero(store=ZeroFile(tmp_path / "none.json"), lines=lines), (1, 2))
    assert lines == ["encoders: zero taken from the first frame (no zero kept for this CAN channel): "
                     "the throttle arm must be at neutral and the wheel centred now"]


def test_the_state_file_is_written_at_the_first_frame_then_at_most_every_half_second_and_at_close(
        tmp_path: Path) -> None:
    saved: list[RecordedZero] = []

    class Store(ZeroFile):
        def save(self, recorded: RecordedZero) -> None:
            saved.append(recorded)

    zero = _zero(store=Store(tmp_path / "z.json"))
    tracker = EncoderAngleTracker(DEG, None, zero.choose)
    for k in range(100):  # 1 s at 100 Hz, the arm moving a pulse a frame
        angles = tracker.update(EncoderCounts(1000 + k, 2000, (k + 1) % 256))
        assert angles is not None
        zero.note(k * 0.01, tracker, angles)
    assert [r.last[0] for r in saved] == [1000, 1050]  # t = 0 and t = 0.5
    zero.write(tracker)  # what the driver does at close
    assert saved[-1].zero == (1000, 2000) and saved[-1].last == (1099, 2000)


def test_a_state_file_that_cannot_be_written_is_said_once(tmp_path: Path) -> None:
    (tmp_path / "ro").write_text("a file where the directory should be", encoding="utf-8")
    lines: list[str] = []
    zero = _zero(store=ZeroFile(tmp_path / "ro" / "z.json"), lines=lines)
    tracker = EncoderAngleTracker(DEG, None, zero.choose)
    for k in range(3):
        angles = tracker.update(EncoderCounts(1000, 2000, k + 1))
        assert angles is not None
        zero.note(k * 1.0, tracker, angles)
    assert len(lines) == 2 and lines[1].startswith("encoders: cannot keep the zero in ")


# ---------------------------------------------------------------- a core restarted on the same encoder node
_buses: list[can.BusABC] = []


@pytest.fixture(autouse=True)
def _shut_the_buses() -> Iterator[None]:
    yield
    while _buses:
        _buses.pop().shutdown()


def _bus(channel: str) -> can.BusABC:
    _buses.append(open_can_bus("memory", channel))
    return _buses[-1]


def _sim(seed: int = 3) -> tuple[SimConfig, str, SimWorld, MemoryByteLink, MemoryByteLink, LocalPath, UtmProjection]:
    """The simulated boat (its encoder node powered up with its seed's counts) on a CAN channel of its own."""
    cfg = load_config()
    mission = load_plan(DEFAULT_MISSION)
    channel = f"encoder-zero-{next(_channels)}"
    gps, gyro = MemoryByteLink(), MemoryByteLink()
    world, path, projection = build_world(cfg, mission, 0, seed, gps, gyro, _bus(channel))
    return cfg, channel, world, gps, gyro, path, projection


def _core(cfg: SimConfig, channel: str, gps: MemoryByteLink, gyro: MemoryByteLink, path: LocalPath,
          projection: UtmProjection, store: ZeroFile, lines: list[str], log: LogWriter | None = None) -> Core:
    return build_core(cfg, path, projection, gps, gyro, _bus(channel), log=log, zero_file=store, say=lines.append)


def _hold_arm(world: SimWorld, throttle_deg: float, steering_deg: float) -> None:
    """The throttle arm and the wheel put there and held (a hand; the engine in gear)."""
    for axis, deg in ((world.throttle, throttle_deg), (world.steering, steering_deg)):
        axis.theta, axis.omega, axis.stuck = math.radians(deg), 0.0, True


def _neutral_counts(world: SimWorld) -> tuple[int, int]:
    """The simulated node's counts with the arm at neutral and the wheel centred (where it powered up)."""
    throttle, steering = world.encoders.encoders
    return throttle.count(0.0), steering.count(0.0)


def _run(world: SimWorld, core: Core, ticks: range) -> None:
    for k in ticks:
        t = k * 0.01
        world.advance_to(t)
        core.read(t, 0.01)


def test_a_core_restarted_against_the_same_encoder_node_keeps_the_angle(tmp_path: Path) -> None:
    cfg, channel, world, gps, gyro, path, projection = _sim()
    store = ZeroFile(tmp_path / "encoders.json")
    first: list[str] = []
    core = _core(cfg, channel, gps, gyro, path, projection, store, first)
    _run(world, core, range(0, 50))  # powered up at neutral
    _hold_arm(world, 24.0, 45.0)
    _run(world, core, range(50, 200))
    assert core.encoders.latest is not None and core.encoders.latest.throttle_deg == pytest.approx(24.0, abs=0.01)
    assert first[0].startswith("encoders: zero taken from the first frame (no zero kept for this CAN channel)")
    # kill -9: no close; the state file is as the core last wrote it (at most 0.5 s before).
    second: list[str] = []
    restarted = _core(cfg, channel, gps, gyro, path, projection, store, second)
    _run(world, restarted, range(200, 250))
    latest = restarted.encoders.latest
    assert latest is not None
    assert (latest.throttle_deg, latest.steering_deg) == pytest.approx((24.0, 45.0), abs=0.01)
    assert len(second) == 1 and second[0].startswith("encoders: zero kept from the core that ran until ")
    assert second[0].endswith("(the node's counters continue): throttle arm at 24.0 deg, wheel 45.0 deg")
    restarted.close()
    assert json.loads(store.path.read_text(encoding="utf-8"))["zero"] == list(_neutral_counts(world))


def test_a_power_cycled_node_is_not_taken_for_the_one_that_ran_on(tmp_path: Path) -> None:
    store = ZeroFile(tmp_path / "encoders.json")
    cfg, channel, world, gps, gyro, path, projection = _sim()
    store.save(RecordedZero(_neutral_counts(world), _neutral_counts(world), 0.0))  # another node's counters
    cfg, channel, world, gps, gyro, path, projection = _sim(seed=4)  # the node powered up again, at other counts
    lines: list[str] = []
    core = _core(cfg, channel, gps, gyro, path, projection, store, lines)
    _run(world, core, range(0, 20))
    assert core.encoders.tracker.zero_counts == _neutral_counts(world)
    assert "the node was restarted" in lines[0]


def test_a_boat_log_with_a_kept_zero_replays_exactly(tmp_path: Path) -> None:
    cfg, channel, world, gps, gyro, path, projection = _sim()
    neutral = _neutral_counts(world)
    _hold_arm(world, 24.0, 45.0)  # where the core that crashed left them
    throttle, steering = world.encoders.encoders
    store = ZeroFile(tmp_path / "encoders.json")
    store.save(RecordedZero(neutral, (throttle.count(24.0), steering.count(45.0)), 0.0))
    log = LogWriter(tmp_path / "run.mcap")
    lines: list[str] = []
    core = _core(cfg, channel, gps, gyro, path, projection, store, lines, log=log)
    harness = SimHarness(core, world, (), projection)
    run_headless(cfg, load_plan(DEFAULT_MISSION), seed=3, sea_state=0, duration_s=2.0, harness=harness, log=log,
                 scripted_operator=False, stop_when_done=False)
    assert "zero kept" in lines[0]
    assert core.encoders.latest is not None and core.encoders.latest.throttle_deg == pytest.approx(24.0, abs=0.01)
    result = replay_log(tmp_path / "run.mcap")
    assert result["divergence"]["exact"] is True, result["divergence"]
    assert result["divergence"]["max_abs"]["control.throttle_deg"] == 0.0


def test_the_in_memory_simulation_neither_reads_nor_writes_a_state_file(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path))
    cfg, mission = load_config(), load_plan(DEFAULT_MISSION)
    harness = build_sim_core(cfg, mission, 1, 5)
    assert harness.core.encoders.zero is None and harness.core.encoders.tracker.first_zero is None
    run_headless(cfg, mission, seed=5, sea_state=1, duration_s=5.0, harness=harness)
    assert list(tmp_path.iterdir()) == []


def test_replay_of_a_simulation_log_is_unchanged(tmp_path: Path) -> None:
    cfg, mission = load_config(), load_plan(DEFAULT_MISSION)
    log = LogWriter(tmp_path / "sim.mcap")
    harness = build_sim_core(cfg, mission, 1, 5, log=log)
    run_headless(cfg, mission, seed=5, sea_state=1, duration_s=30.0, harness=harness, log=log)
    result = replay_log(tmp_path / "sim.mcap")
    assert result["divergence"]["exact"] is True, result["divergence"]

