"""The core as a MAVLink vehicle (hil.core.gcs), driven by pymavlink as the ground station.

The core runs on the simulated boat in lockstep, ticked by the test; the ground station is a real
pymavlink connection over loopback UDP, so every byte goes through sockets, the codec and signing.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import subprocess
import sys
from collections import Counter
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from hil.core.config import DEFAULT_MISSION
from hil.core.configuration import ConfigError, with_values
from hil.core.gcs import build_vehicle, gcs_settings, write_key
from hil.core.gcs.links import signing_key
from hil.core.gcs.missions import mission_items
from hil.core.gcs.params import ParamTable
from hil.core.gcs.rover import AUTO, HOLD
from hil.core.gcs.vehicle import KILL_SWITCH_REPEAT_S
from hil.sim.config import load_config
from hil.sim.faults import FaultPlan, parse_injections
from hil.sim.harness import build_sim_core
from supervisor.mission import load_plan

REPO = Path(__file__).resolve().parents[1]
DT = 0.01


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Rig:
    """The simulated boat's core with a vehicle on udpin, and a pymavlink ground station."""

    def __init__(self, key: str | None = None, gcs_key: str | None = None, sea_state: int = 0, log=None,
                 **overrides) -> None:
        cfg = with_values(load_config(), {"ports.gcs.links": [], **overrides}, "test")
        self.mission = load_plan(DEFAULT_MISSION)
        self.harness = build_sim_core(cfg, self.mission, sea_state, 1, log=log)
        self.core = self.harness.core
        self.port = free_port()
        extra = {}
        if key is not None:
            extra["ports.gcs.signing_key_file"] = key
            cfg = with_values(cfg, extra, "test")
        self.vehicle = build_vehicle(self.core, gcs_settings(cfg, [f"udpin:127.0.0.1:{self.port}"]), self.mission,
                                     log=log, say=lambda line: None)
        self.gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}", source_system=255,
                                              source_component=190, dialect="ardupilotmega")
        if gcs_key is not None:
            self.gcs.setup_signing(signing_key(gcs_key), sign_outgoing=True)
        self.k = 0
        self.inbox: list = []
        self.faults: FaultPlan | None = None  # injected faults (hil.sim.faults), as a headless run applies them

    @property
    def state(self) -> str:
        return self.core.supervisor.chart.active

    def tick(self, n: int = 1) -> None:
        core, v, h = self.core, self.vehicle, self.harness
        for _ in range(n):
            t = self.k * DT
            if self.faults is not None:
                self.faults.before_advance(t)
            h.advance_to(t)
            if self.faults is not None:
                self.faults.before_tick(t)
            v.poll(t)
            core.read(t, DT)
            core.update(t, DT)
            core.write(t, DT)
            v.after_tick(t)
            self.k += 1

    def heartbeat(self) -> None:
        self.gcs.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def run(self, seconds: float) -> None:
        """Tick for ``seconds``, the ground station's heartbeat every second."""
        for _ in range(int(round(seconds))):
            self.heartbeat()
            self.tick(int(round(1 / DT)))

    def received(self, kind: str | None = None) -> list:
        while True:
            m = self.gcs.recv_match(blocking=False)
            if m is None:
                break
            self.inbox.append(m)
        out = [m for m in self.inbox if kind is None or m.get_type() == kind]
        return out

    def take(self, kind: str) -> list:
        msgs = self.received(kind)
        self.inbox = [m for m in self.inbox if m.get_type() != kind]
        return msgs

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.gcs.mav.command_long_send(1, 1, cmd, 0, *p)

    def ack(self, cmd: int) -> int:
        acks = [a for a in self.take("COMMAND_ACK") if a.command == cmd]
        assert len(acks) == 1, acks
        return acks[0].result

    def texts(self) -> list[str]:
        return [m.text for m in self.take("STATUSTEXT")]

    def ready_to_start(self) -> None:
        """Armed, the gyro's bias measured."""
        self.run(1)
        self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        self.tick(2)
        assert self.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
        self.run(6)

    def under_way(self) -> None:
        """Armed and started by MISSION_START, two seconds into its run."""
        self.ready_to_start()
        self.command(M.MAV_CMD_MISSION_START)
        self.run(2)

    def upload(self, items: list, mission_type: int = 0, drop: int | None = None, max_ticks: int = 2000) -> list:
        """The ground station's side of an upload; returns the MISSION_ACKs."""
        self.gcs.mav.mission_count_send(1, 1, len(items), mission_type)
        for _ in range(max_ticks):
            self.tick()
            reqs = self.take("MISSION_REQUEST_INT")
            for r in reqs:
                if r.seq != drop:
                    it = items[r.seq]
                    self.gcs.mav.mission_item_int_send(1, 1, r.seq, it.frame, it.command, 0, 1, *it.params,
                                                       int(round(it.lat * 1e7)), int(round(it.lon * 1e7)), 0.0,
                                                       mission_type)
            acks = self.take("MISSION_ACK")
            if acks:
                return acks
        return []

    def close(self) -> None:
        self.vehicle.close()
        self.harness.close()
        self.gcs.close()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def test_the_boat_introduces_itself_as_an_ardupilot_rover_boat_holding_at_rest(rig: Rig) -> None:
    rig.run(2)
    hb = rig.received("HEARTBEAT")[-1]
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_SURFACE_BOAT, M.MAV_AUTOPILOT_ARDUPILOTMEGA)
    assert hb.custom_mode == HOLD and hb.system_status == M.MAV_STATE_STANDBY
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    kinds = Counter(m.get_type() for m in rig.received())
    for kind in ("SYS_STATUS", "GPS_RAW_INT", "GLOBAL_POSITION_INT", "MISSION_CURRENT", "SERVO_OUTPUT_RAW",
                 "HOME_POSITION"):
        assert kinds[kind] >= 1, kind
    assert kinds["ATTITUDE"] == kinds["VFR_HUD"] == 0  # at rest the heading is not known yet
    gps = rig.received("GPS_RAW_INT")[-1]
    fix = rig.core.state.last_fix
    assert gps.fix_type >= M.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible == fix.satellites
    assert abs(gps.lat - fix.latitude_deg * 1e7) < 100 and abs(gps.lon - fix.longitude_deg * 1e7) < 100  # ~1 m
    status = rig.received("SYS_STATUS")[-1]
    assert status.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS


def test_arm_start_and_terminate_by_command_the_termination_taken_on_the_tick_that_reads_it(rig: Rig) -> None:
    rig.ready_to_start()
    rig.command(M.MAV_CMD_MISSION_START)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED
    assert rig.state == "InitialHeading"
    assert rig.core.transitions[-1]["origin"] == "gcs link 0"
    rig.run(20)
    assert rig.state == "Tracking"
    hb = rig.received("HEARTBEAT")[-1]
    assert hb.custom_mode == AUTO and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_ACTIVE
    nav = rig.received("NAV_CONTROLLER_OUTPUT")[-1]
    assert nav.wp_dist > 0
    rig.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    rig.tick(1)  # the tick whose poll reads the command
    assert rig.state == "Recovery"
    rig.tick(1)
    assert rig.ack(M.MAV_CMD_DO_FLIGHTTERMINATION) == M.MAV_RESULT_ACCEPTED
    assert any("Recovery" in text for text in rig.texts())


def test_recovery_that_cannot_reach_safe_is_said_at_critical_when_it_starts_and_every_ten_seconds(rig: Rig) -> None:
    """The encoders stale in Recovery: the arm is held where it is (the kill switch is the way out)."""
    rig.under_way()  # ~9 s in, on the initial-heading leg (the throttle arm well off neutral)
    rig.faults = FaultPlan(parse_injections(["encoder-stale@12+25"]), rig.harness)
    rig.take("STATUSTEXT")
    said_at: list[float] = []  # the end of each second of the run in which the text's first chunk came
    for _ in range(30):  # the encoders stale from 12 s to 37 s: Recovery from ~12.2 s, held there
        rig.run(1)
        for m in rig.take("STATUSTEXT"):
            if m.chunk_seq == 0 and m.text.startswith("USE THE ENGINE KILL SWITCH"):
                assert m.severity == M.MAV_SEVERITY_CRITICAL
                said_at.append(round(rig.k * 0.01, 2))
    assert said_at[0] == pytest.approx(13.02)  # in the second Recovery began (12.2 s)
    assert said_at == pytest.approx([said_at[0] + k * KILL_SWITCH_REPEAT_S for k in range(3)])
    assert rig.state == "Recovery" and rig.core.safe_unreachable == ()  # the encoders are back: on to Safe



def test_a_field_log_that_fails_is_said_to_the_ground_stations_once(rig: Rig) -> None:
    rig.run(1)
    rig.take("STATUSTEXT")
    rig.core.note_log_error(rig.core.state.t, "cannot write the log: No space left on device (run.mcap)")
    rig.run(2)
    texts = [m for m in rig.take("STATUSTEXT") if m.chunk_seq == 0 and m.text.startswith("FIELD LOG FAILED")]
    assert len(texts) == 1 and texts[0].severity == M.MAV_SEVERITY_ERROR


def test_a_forced_disarm_is_the_e_stop_and_a_plain_disarm_under_way_is_refused(rig: Rig) -> None:
    rig.ready_to_start()
    rig.command(M.MAV_CMD_MISSION_START)
    rig.run(3)
    rig.take("COMMAND_ACK")
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_DENIED
    assert rig.state == "InitialHeading"
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    rig.tick(1)
    assert rig.state == "Recovery"


def test_arming_needs_the_ground_stations_heartbeat_and_a_refusal_names_each_failed_check() -> None:
    r = Rig()
    try:
        r.tick(1)
        r.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)  # no HEARTBEAT yet
        r.tick(2)
        assert r.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_TEMPORARILY_REJECTED
        assert any("HEARTBEAT" in text for text in r.texts())
        r.heartbeat()
        r.tick(1)  # t = 0.02 s: no fix yet, the encoders not heard
        r.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        r.tick(2)
        assert r.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_TEMPORARILY_REJECTED
        refusal = r.core.refusals[-1]
        assert refusal["event"] == "arm" and refusal["reasons"]
        texts = "".join(r.texts())
        for check in refusal["reasons"]:
            assert check in texts
        assert r.state == "Idle"
    finally:
        r.close()


def test_modes_set_the_ardupilot_way_auto_starts_hold_pauses_and_manual_is_refused(rig: Rig) -> None:
    rig.ready_to_start()
    rig.gcs.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED and rig.state == "InitialHeading"
    rig.run(2)
    rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, HOLD)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_ACCEPTED and rig.state == "Hold"
    assert rig.received("HEARTBEAT") and rig.core.transitions[-1]["cause"] == "operator hold"
    rig.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)  # MANUAL
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_DO_SET_MODE) == M.MAV_RESULT_DENIED and rig.state == "Hold"
    rig.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 1)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_DO_PAUSE_CONTINUE) == M.MAV_RESULT_ACCEPTED and rig.state == "InitialHeading"


def test_an_unknown_command_is_unsupported_and_counted(rig: Rig) -> None:
    rig.run(1)
    rig.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    rig.command(31337)
    rig.tick(2)
    acks = {a.command: a.result for a in rig.take("COMMAND_ACK")}
    assert acks == {M.MAV_CMD_NAV_RETURN_TO_LAUNCH: M.MAV_RESULT_UNSUPPORTED, 31337: M.MAV_RESULT_UNSUPPORTED}
    assert rig.vehicle.commands["NAV_RETURN_TO_LAUNCH UNSUPPORTED"] == 1 and rig.state == "Idle"


def _local(path) -> list[tuple[float, float, float, float | None]]:
    return [(w.x, w.y, w.acceptance_radius_m, w.cruise_speed_mps) for w in path.waypoints]


def test_an_uploaded_mission_is_the_same_mission_as_its_plan_file_and_downloads_back(rig: Rig) -> None:
    other = load_plan(REPO / "configs" / "missions" / "default.plan")
    items = mission_items(other)
    # A different route in the same place: the default's waypoints in reverse order.
    wps = [it for it in items[1:] if it.command == 16][::-1]
    route = [items[0]] + [type(it)(k + 1, it.command, it.frame, it.params, it.lat, it.lon) for k, it in enumerate(wps)]
    rig.run(1)
    acks = rig.upload(route)
    assert [a.type for a in acks] == [M.MAV_MISSION_ACCEPTED]
    rig.tick(1)
    core = rig.core
    assert core.mission_version == 1 and len(core.supervisor.path.waypoints) == len(wps)
    # The same route as a .plan file, loaded the cockpit's way, is the same path.
    from hil.core.gcs.missions import plan_text
    from supervisor.mission import parse_plan

    same = parse_plan(plan_text(route[1:], [], (route[0].lat, route[0].lon)), "file")
    assert _local(core.supervisor.path) == _local(same.to_local(core.projection))
    # Download: MISSION_COUNT, then each item.
    rig.gcs.mav.mission_request_list_send(1, 1, 0)
    rig.tick(1)
    count = rig.take("MISSION_COUNT")[-1].count
    assert count == len(route)
    got = []
    for seq in range(count):
        rig.gcs.mav.mission_request_int_send(1, 1, seq, 0)
        rig.tick(1)
        got.append(rig.take("MISSION_ITEM_INT")[-1])
    assert [(g.x, g.y) for g in got[1:]] == [(round(it.lat * 1e7), round(it.lon * 1e7)) for it in route[1:]]
    assert [g.param2 for g in got[1:]] == [it.params[1] for it in route[1:]]


def test_an_uploaded_item_0_is_ignored_as_ardupilot_does_home_stays(rig: Rig) -> None:
    """ArduPilot stores item 0 but always reads home back in its place (AP_Mission::read_cmd_from_storage)."""
    import dataclasses

    items = mission_items(rig.mission)
    home = items[0]
    far = dataclasses.replace(home, lat=home.lat + 0.001, lon=home.lon + 0.001, frame=6)
    rig.run(1)
    assert [a.type for a in rig.upload([far] + items[1:])] == [M.MAV_MISSION_ACCEPTED]
    rig.tick(2)
    assert rig.core.mission.home == rig.mission.home
    assert len(rig.core.mission.waypoints) == len(rig.mission.waypoints)
    rig.command(M.MAV_CMD_GET_HOME_POSITION)
    rig.tick(2)
    pos = rig.take("HOME_POSITION")[-1]
    assert (pos.latitude, pos.longitude) == (round(home.lat * 1e7), round(home.lon * 1e7))


def test_an_upload_with_a_missing_item_times_out_and_changes_nothing(rig: Rig) -> None:
    items = mission_items(rig.mission)
    rig.run(1)
    before = _local(rig.core.supervisor.path)
    acks = rig.upload(items, drop=2)
    assert [a.type for a in acks] == [M.MAV_MISSION_OPERATION_CANCELLED]
    assert _local(rig.core.supervisor.path) == before and rig.core.mission_version == 0
    assert any("timed out waiting for item 2" in t for t in rig.texts())


@pytest.mark.parametrize("lat,lon,result", [(95.0, 10.0, M.MAV_MISSION_INVALID_PARAM5_X),
                                            (42.0, 181.0, M.MAV_MISSION_INVALID_PARAM6_Y)])
def test_out_of_range_coordinates_are_refused_with_their_parameter(rig: Rig, lat: float, lon: float, result: int) -> None:
    items = mission_items(rig.mission)
    bad = type(items[2])(2, 16, 3, items[2].params, lat, lon)
    rig.run(1)
    acks = rig.upload(items[:2] + [bad] + items[3:])
    assert [a.type for a in acks] == [result] and rig.core.mission_version == 0


def test_a_mission_upload_during_tracking_is_denied_with_the_reason(rig: Rig) -> None:
    rig.under_way()
    acks = rig.upload(mission_items(rig.mission))
    assert [a.type for a in acks] == [M.MAV_MISSION_DENIED]
    assert any("InitialHeading" in t for t in rig.texts())


def test_a_mission_in_another_utm_zone_is_refused(rig: Rig) -> None:
    items = mission_items(rig.mission)
    moved = [type(it)(it.seq, it.command, it.frame, it.params, it.lat, it.lon + 12.0) for it in items]
    rig.run(1)
    acks = rig.upload(moved)
    assert [a.type for a in acks] == [M.MAV_MISSION_INVALID]
    # The fence in force (the default mission's) is the first to refuse a route moved out of it.
    text = "".join(rig.texts())
    assert "UTM zone" in text or "the inclusion fence contains none of the waypoints" in text, text


def test_clear_then_arming_is_refused_for_want_of_a_mission(rig: Rig) -> None:
    rig.run(1)
    rig.gcs.mav.mission_clear_all_send(1, 1, 0)
    rig.tick(2)
    assert [a.type for a in rig.take("MISSION_ACK")] == [M.MAV_MISSION_ACCEPTED]
    assert rig.core.supervisor.path.waypoints == ()
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert "mission_loaded" in rig.core.refusals[-1]["reasons"]


def test_set_current_makes_the_route_start_at_that_waypoint(rig: Rig) -> None:
    from hil.core.gcs.missions import item_seq

    seq = item_seq(mission_items(rig.mission), 2)  # the route's third waypoint (a speed item may come first)
    rig.run(1)
    rig.gcs.mav.mission_set_current_send(1, 1, seq)
    rig.tick(2)
    assert rig.core.supervisor.start_waypoint == 2
    assert rig.received("MISSION_CURRENT")[-1].seq == seq


def test_parameters_list_read_and_set_checked_like_the_config_file(rig: Rig) -> None:
    table = ParamTable(rig.core.cfg)
    rig.run(1)
    rig.gcs.mav.param_request_list_send(1, 1)
    rig.tick(20)
    values = {m.param_id: m for m in rig.take("PARAM_VALUE")}
    assert len(values) == len(table) and all(m.param_count == len(table) for m in values.values())
    assert values["HDG_ETA"].param_value == pytest.approx(rig.core.cfg.supervisor.heading.eta)
    # Out of range: refused, the value in force sent back, the reason named.
    rig.gcs.mav.param_set_send(1, 1, b"HDG_ETA", -1.0, M.MAV_PARAM_TYPE_REAL32)
    rig.tick(2)
    back = rig.take("PARAM_VALUE")
    assert back and back[-1].param_value == pytest.approx(rig.core.cfg.supervisor.heading.eta)
    assert any("outside the allowed range" in t for t in rig.texts())
    assert rig.core.refusals[-1]["event"] == "param"
    # In range: taken by the supervisor's heading SMC.
    rig.gcs.mav.param_set_send(1, 1, b"HDG_ETA", 0.05, M.MAV_PARAM_TYPE_REAL32)
    rig.tick(2)
    assert rig.core.cfg.supervisor.heading.eta == pytest.approx(0.05)
    assert rig.core.supervisor.p.heading.eta == pytest.approx(0.05)
    assert rig.take("PARAM_VALUE")[-1].param_value == pytest.approx(0.05)
    # An observer gain: the observer keeps its state and takes the gain.
    rig.gcs.mav.param_set_send(1, 1, b"SMOXY_PHI", 0.7, M.MAV_PARAM_TYPE_REAL32)
    rig.tick(2)
    assert rig.core.observers["smo"].params.channels[0].phi == pytest.approx(0.7)


def test_parameters_are_not_set_while_armed(rig: Rig) -> None:
    rig.ready_to_start()
    eta = rig.core.cfg.supervisor.heading.eta
    rig.gcs.mav.param_set_send(1, 1, b"HDG_ETA", 0.07, M.MAV_PARAM_TYPE_REAL32)
    rig.tick(2)
    assert rig.core.cfg.supervisor.heading.eta == eta
    assert rig.take("PARAM_VALUE")[-1].param_value == pytest.approx(eta)
    assert any("disarmed" in t for t in rig.texts())


@pytest.mark.parametrize("value", [-1.0, 0.07])  # out of range (refused here), in range but armed (by the core)
def test_a_refused_parameter_retried_is_answered_each_time_with_the_old_value_and_said_once(rig: Rig,
                                                                                          value: float) -> None:
    """MAVSDK retries a PARAM_SET whose PARAM_VALUE is not the value it asked for: each retry gets the
    value in force, the refusal's text is said once (its repeats counted once, a second later)."""
    if value > 0:
        rig.ready_to_start()
    else:
        rig.run(1)
    eta = rig.core.cfg.supervisor.heading.eta
    rig.texts()
    for _ in range(5):  # 5 attempts in 0.75 s
        rig.gcs.mav.param_set_send(1, 1, b"HDG_ETA", value, M.MAV_PARAM_TYPE_REAL32)
        rig.tick(15)
    values = [p.param_value for p in rig.take("PARAM_VALUE") if p.param_id == "HDG_ETA"]
    assert values == [pytest.approx(eta)] * 5 and rig.core.cfg.supervisor.heading.eta == eta
    said = "".join(rig.texts())
    assert said.count("HDG_ETA") == 1, said
    rig.tick(40)
    said = "".join(rig.texts())
    assert said.count("HDG_ETA") == 1 and "(x4 in the last" in said, said


def test_parameter_names_are_unique_and_fit_mavlink() -> None:
    table = ParamTable(load_config())
    assert len(table) > 50
    assert all(len(p.name) <= 16 for p in table.params)
    assert len({p.name for p in table.params}) == len(table)


def test_with_signing_unsigned_wrongly_signed_and_replayed_packets_are_refused(tmp_path: Path) -> None:
    key_file = tmp_path / "gcs.key"
    passphrase = write_key(key_file)
    assert oct(key_file.stat().st_mode & 0o777) == "0o600"
    unsigned = Rig(key=str(key_file))
    try:
        unsigned.run(1)
        unsigned.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        unsigned.tick(2)
        assert unsigned.received("COMMAND_ACK") == [] and unsigned.state == "Idle"
        assert unsigned.vehicle.links[0].stats.errors["signature_refused"] >= 2
    finally:
        unsigned.close()
    wrong = Rig(key=str(key_file), gcs_key="not the passphrase")
    try:
        wrong.run(1)
        wrong.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        wrong.tick(2)
        assert wrong.state == "Idle" and wrong.vehicle.links[0].stats.errors["signature_refused"] >= 2
    finally:
        wrong.close()
    signed = Rig(key=str(key_file), gcs_key=passphrase)
    try:
        sent: list[bytes] = []
        real_write = signed.gcs.write
        signed.gcs.write = lambda buf: (sent.append(bytes(buf)), real_write(buf))[1]
        signed.run(2)
        signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        signed.tick(2)
        assert signed.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED and signed.state == "Armed"
        signed.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        signed.tick(2)
        assert signed.state == "Idle"
        refused = signed.vehicle.links[0].stats.errors["signature_refused"]
        real_write(sent[-2])  # the arm command, replayed byte for byte
        signed.tick(2)
        assert signed.state == "Idle" and signed.vehicle.links[0].stats.errors["signature_refused"] == refused + 1
    finally:
        signed.close()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(junk=st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=8))
def test_random_bytes_on_the_link_never_crash_nor_command_the_boat(rig: Rig, junk: list[bytes]) -> None:
    rig.tick(1)
    before = (rig.state, len(rig.core.transitions), rig.core.mission_version, rig.core.params_version)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for chunk in junk:
        sock.sendto(chunk, ("127.0.0.1", rig.port))
    sock.close()
    rig.tick(2)
    assert rig.vehicle.internal_errors == []
    assert (rig.state, len(rig.core.transitions), rig.core.mission_version, rig.core.params_version) == before


def test_cockpit_and_ground_station_e_stops_in_the_same_tick(rig: Rig) -> None:
    rig.under_way()
    rig.take("COMMAND_ACK")
    rig.core.post_event("estop")  # F9
    rig.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    rig.tick(1)
    assert rig.state == "Recovery"
    rig.tick(1)
    assert rig.ack(M.MAV_CMD_DO_FLIGHTTERMINATION) == M.MAV_RESULT_ACCEPTED
    assert [tr["to"] for tr in rig.core.transitions].count("Recovery") == 1


def test_a_ground_station_in_command_that_disappears_is_the_operator_lost_failsafe(rig: Rig) -> None:
    rig.under_way()
    assert rig.state == "InitialHeading" and rig.vehicle.in_command == 0
    rig.tick(int(rig.core.cfg.supervisor.failsafe.operator_timeout_s / DT) + 50)  # no more heartbeats
    assert rig.state == "Recovery"
    assert any(f["condition"] == "operator_lost" for f in rig.core.failsafe_events)


def test_a_config_taking_unsigned_commands_from_the_network_is_refused() -> None:
    cfg = with_values(load_config(), {"ports.gcs.links": []}, "test")
    with pytest.raises(ConfigError, match="reachable from the network"):
        gcs_settings(cfg, ["udpin:0.0.0.0:14550"])
    with pytest.raises(ConfigError, match="signing"):
        gcs_settings(cfg, ["serial:/dev/ttyUSB0:57600"])
    with pytest.raises(ConfigError, match="links\\[0\\]"):
        gcs_settings(cfg, ["tcp:nowhere"])
    gcs_settings(cfg, ["udpin:127.0.0.1:14550", "udpout:localhost:14550"])  # loopback: unsigned is fine


def test_the_command_line_refuses_an_unsigned_network_link_in_one_line(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "hil", "sim", "--headless", "--gcs", "udpin:0.0.0.0:14550",
                        "--no-log"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "signing" in r.stderr


def test_ground_station_commands_replay_exactly(tmp_path: Path) -> None:
    from hil.core.recording import record_run_header
    from hil.record.field_log import LogWriter
    from hil.record.log_reader import read_log
    from hil.record.replay import replay_log

    log_path = tmp_path / "gcs.mcap"
    log = LogWriter(log_path)
    r = Rig(log=log)
    try:
        record_run_header(log, r.core.cfg, r.mission, command="test", seed=1, sea_state=0,
                              start_utc="2024-06-15T14:00:00+00:00")
        r.run(1)
        r.gcs.mav.param_set_send(1, 1, b"HDG_ETA", 0.05, M.MAV_PARAM_TYPE_REAL32)
        r.tick(2)
        r.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        r.run(7)
        r.command(M.MAV_CMD_MISSION_START)
        r.run(15)
        r.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
        r.run(3)
        assert r.state in ("Recovery", "Safe")
        assert r.core.cfg.supervisor.heading.eta == pytest.approx(0.05)
    finally:
        r.vehicle.close()
        r.harness.close()
        log.close()
        r.gcs.close()
    final = r.state
    topics = Counter(m.topic for m in read_log(log_path))
    assert topics["/raw/gcs"] > 50 and topics["/events/gcs"] >= 3
    summary = replay_log(log_path)
    assert summary["divergence"]["exact"], summary["divergence"]
    assert summary["final_state"] == final


def test_a_fence_polygon_uploads_with_the_route_kept_and_a_fence_circle_is_refused(rig: Rig) -> None:
    from hil.core.gcs.missions import FENCE_INCLUSION, Item

    wp = rig.mission.waypoints[0]
    d = 0.01  # about 1 km around the first waypoint
    corners = [(wp.latitude_deg - d, wp.longitude_deg - d), (wp.latitude_deg - d, wp.longitude_deg + d),
               (wp.latitude_deg + d, wp.longitude_deg + d), (wp.latitude_deg + d, wp.longitude_deg - d)]
    fence = [Item(k, FENCE_INCLUSION, 0, (4.0, 0.0, 0.0, 0.0), lat, lon) for k, (lat, lon) in enumerate(corners)]
    route_before = _local(rig.core.supervisor.path)
    rig.run(1)
    acks = rig.upload(fence, mission_type=M.MAV_MISSION_TYPE_FENCE)
    assert [a.type for a in acks] == [M.MAV_MISSION_ACCEPTED]
    rig.tick(1)
    assert _local(rig.core.supervisor.path) == route_before
    polygons = rig.core.supervisor.geofence.polygons
    assert len(polygons) == 1 and polygons[0][1] is True and len(polygons[0][0]) == 4
    circle = [Item(0, M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, (500.0, 0.0, 0.0, 0.0), wp.latitude_deg,
                   wp.longitude_deg)]
    acks = rig.upload(circle, mission_type=M.MAV_MISSION_TYPE_FENCE)
    assert [a.type for a in acks] == [M.MAV_MISSION_UNSUPPORTED]
    rig.gcs.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_FENCE)
    rig.tick(1)
    assert rig.take("MISSION_COUNT")[-1].count == 4


# ---------------------------------------------------------------- one bad message never drops the rest
NAN = float("nan")


def _packed(rig: Rig, *msgs) -> bytes:
    return b"".join(m.pack(rig.gcs.mav) for m in msgs)


def _long(rig: Rig, cmd: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    return rig.gcs.mav.command_long_encode(1, 1, cmd, 0, *p)


def test_an_e_stop_behind_messages_that_fail_in_the_same_datagram_is_taken_and_every_command_answered(
        rig: Rig) -> None:
    rig.under_way()
    rig.take("COMMAND_ACK")
    rig.gcs.write(_packed(rig, _long(rig, M.MAV_CMD_REQUEST_MESSAGE, 300),  # PROTOCOL_VERSION, as QGC asks
                          _long(rig, M.MAV_CMD_DO_SET_MODE, NAN, HOLD),
                          _long(rig, M.MAV_CMD_DO_FLIGHTTERMINATION, 1)))
    rig.tick(1)
    assert rig.state == "Recovery"
    rig.tick(1)
    acks = {a.command: a.result for a in rig.take("COMMAND_ACK")}
    assert acks == {M.MAV_CMD_REQUEST_MESSAGE: M.MAV_RESULT_UNSUPPORTED, M.MAV_CMD_DO_SET_MODE: M.MAV_RESULT_DENIED,
                    M.MAV_CMD_DO_FLIGHTTERMINATION: M.MAV_RESULT_ACCEPTED}
    assert rig.vehicle.internal_errors == []


def test_a_handler_that_raises_is_answered_failed_counted_and_the_rest_of_the_batch_handled(
        rig: Rig, monkeypatch: pytest.MonkeyPatch) -> None:
    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(rig.vehicle, "_request_message", broken)
    rig.under_way()
    rig.take("COMMAND_ACK")
    rig.gcs.write(_packed(rig, _long(rig, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_SYS_STATUS),
                          _long(rig, M.MAV_CMD_DO_FLIGHTTERMINATION, 1)))
    rig.tick(1)
    assert rig.state == "Recovery"
    rig.tick(1)
    acks = {a.command: a.result for a in rig.take("COMMAND_ACK")}
    assert acks == {M.MAV_CMD_REQUEST_MESSAGE: M.MAV_RESULT_FAILED, M.MAV_CMD_DO_FLIGHTTERMINATION: M.MAV_RESULT_ACCEPTED}
    assert rig.vehicle.internal_errors == ["RuntimeError: a bug"]
    assert rig.vehicle.commands["REQUEST_MESSAGE FAILED"] == 1


@pytest.mark.parametrize("cmd,params,result", [
    (M.MAV_CMD_COMPONENT_ARM_DISARM, (NAN, 0), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_MODE, (NAN, HOLD), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_MODE, (1, NAN), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1e6), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_SET_MESSAGE_INTERVAL, (M.MAVLINK_MSG_ID_ATTITUDE, NAN), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_REQUEST_MESSAGE, (NAN,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_MISSION_CURRENT, (NAN,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_FLIGHTTERMINATION, (NAN,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_PAUSE_CONTINUE, (NAN,), M.MAV_RESULT_DENIED),
    (M.MAV_CMD_DO_SET_MISSION_CURRENT, (1e12,), M.MAV_RESULT_DENIED),
])
def test_nan_and_absurd_command_parameters_are_answered_never_raised(rig: Rig, cmd: int, params: tuple,
                                                                     result: int) -> None:
    rig.run(1)
    rig.command(cmd, *params)
    rig.tick(2)
    assert rig.ack(cmd) == result
    assert rig.vehicle.internal_errors == [] and rig.state == "Idle"


def test_a_nan_second_parameter_of_a_disarm_is_not_the_forced_disarm(rig: Rig) -> None:
    rig.ready_to_start()
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, NAN)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED and rig.state == "Idle"
    assert rig.vehicle.internal_errors == []


# ---------------------------------------------------------------- a UDP datagram is parsed on its own
def test_a_short_garbled_datagram_does_not_make_the_link_deaf(rig: Rig) -> None:
    rig.run(1)
    rig.gcs.write(b"\xfd\xff")  # a MAVLink 2 start and a length of 255, nothing more
    rig.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)  # the next datagram, in the same tick
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES) == M.MAV_RESULT_ACCEPTED
    assert sum(rig.vehicle.links[0].stats.errors.values()) >= 1


@pytest.mark.parametrize("junk", [pytest.param(10, id="the start of the same frame"),
                                  pytest.param(b"\xfd\xff", id="a start that claims 255 bytes")])
def test_a_frame_cut_short_before_a_whole_one_in_a_datagram_still_yields_the_whole_one(rig: Rig, junk) -> None:
    rig.run(1)
    good = _packed(rig, _long(rig, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES))
    rig.gcs.write((good[:junk] if isinstance(junk, int) else junk) + good)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES) == M.MAV_RESULT_ACCEPTED


def test_an_e_stop_behind_a_frame_that_fails_its_crc_and_holds_start_bytes_is_taken(rig: Rig) -> None:
    # The bad frame's params are full of 0xFD (a MAVLink 2 start, then a length of 253): every false
    # start inside it claims the rest of the datagram.  The e-stop behind it is still read.
    rig.under_way()
    rig.take("COMMAND_ACK")
    fd = struct.unpack("<f", b"\xfd\xfd\xfd\xfd")[0]
    bad = bytearray(_packed(rig, _long(rig, M.MAV_CMD_DO_SET_MODE, fd, fd, fd, fd, fd, fd, fd)))
    bad[-1] ^= 0xFF  # its CRC
    rig.gcs.write(bytes(bad) + _packed(rig, _long(rig, M.MAV_CMD_DO_FLIGHTTERMINATION, 1)))
    rig.tick(1)
    assert rig.state == "Recovery"
    rig.tick(1)
    acks = {a.command: a.result for a in rig.take("COMMAND_ACK")}
    assert acks == {M.MAV_CMD_DO_FLIGHTTERMINATION: M.MAV_RESULT_ACCEPTED}
    assert rig.vehicle.links[0].stats.errors  # the bad bytes counted


def test_a_serial_link_still_parses_a_stream_a_frame_split_over_two_reads() -> None:
    from hil.core.gcs.links import GcsLink, parse_endpoint

    frame = M.MAVLink(None, 255, 190).command_long_encode(1, 1, 520, 0, 1, 0, 0, 0, 0, 0, 0).pack(
        M.MAVLink(None, 255, 190))

    class Radio:
        chunks = [frame[:7], frame[7:]]

        def recv(self):
            return [(self.chunks.pop(0), None)] if self.chunks else []

    link = GcsLink(0, parse_endpoint("serial:/dev/null:57600"), 1, 1)
    link._transport = Radio()
    assert link.receive(0.0)[1] == []
    _, msgs = link.receive(0.01)
    assert [m.get_type() for m in msgs] == ["COMMAND_LONG"]


# ---------------------------------------------------------------- where the boat answers (udpin)
def test_with_signing_a_refused_packet_does_not_take_the_reply_address(tmp_path: Path) -> None:
    key_file = tmp_path / "gcs.key"
    passphrase = write_key(key_file)
    r = Rig(key=str(key_file), gcs_key=passphrase)
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.1", 0))
    intruder.setblocking(False)
    unsigned = M.MAVLink(None, 250, 190)
    try:
        r.run(1)
        r.take("HEARTBEAT")
        for _ in range(30):
            intruder.sendto(b"junk", ("127.0.0.1", r.port))
            intruder.sendto(unsigned.heartbeat_encode(M.MAV_TYPE_GCS, 8, 0, 0, 0).pack(unsigned), ("127.0.0.1", r.port))
            r.tick(10)
        assert len(r.take("HEARTBEAT")) >= 2  # the signed ground station still hears the boat
        with pytest.raises(BlockingIOError):
            intruder.recv(4096)
    finally:
        intruder.close()
        r.close()


# ---------------------------------------------------------------- presence: the ground station in command
def _other_gcs(rig: Rig, system: int = 200):
    return mavutil.mavlink_connection(f"udpout:127.0.0.1:{rig.port}", source_system=system, source_component=190,
                                      dialect="ardupilotmega")


def _drain(conn, kind: str) -> list:
    out = []
    while (m := conn.recv_match(blocking=False)) is not None:
        if m.get_type() == kind:
            out.append(m)
    return out


def _holding(rig: Rig) -> None:
    rig.under_way()
    rig.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 0)
    rig.run(1)
    assert rig.state == "Hold"


@pytest.mark.parametrize("how", ["pause_continue", "mission_start", "set_mode_auto"])
def test_resuming_needs_the_ground_stations_heartbeat_and_holding_does_not(rig: Rig, how: str) -> None:
    _holding(rig)
    silent = _other_gcs(rig)
    try:
        if how == "pause_continue":
            cmd = M.MAV_CMD_DO_PAUSE_CONTINUE
            silent.mav.command_long_send(1, 1, cmd, 0, 1, 0, 0, 0, 0, 0, 0)
        elif how == "mission_start":
            cmd = M.MAV_CMD_MISSION_START
            silent.mav.command_long_send(1, 1, cmd, 0, 0, 0, 0, 0, 0, 0, 0)
        else:
            cmd = M.MAV_CMD_DO_SET_MODE
            silent.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO)
        rig.tick(3)
        assert [a.result for a in _drain(silent, "COMMAND_ACK") if a.command == cmd] == [
            M.MAV_RESULT_TEMPORARILY_REJECTED]
        assert rig.state == "Hold" and rig.vehicle.commander == (255, 190)
        silent.mav.command_long_send(1, 1, M.MAV_CMD_DO_PAUSE_CONTINUE, 0, 0, 0, 0, 0, 0, 0, 0)  # already holding
        rig.tick(3)
        assert [a.result for a in _drain(silent, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
        # Stopping never waits for a heartbeat.
        rig.run(1)
        rig.command(M.MAV_CMD_DO_PAUSE_CONTINUE, 1)
        rig.tick(2)
        assert rig.state == "InitialHeading"
        silent.mav.command_long_send(1, 1, M.MAV_CMD_DO_PAUSE_CONTINUE, 0, 0, 0, 0, 0, 0, 0, 0)
        rig.tick(3)
        assert [a.result for a in _drain(silent, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED] and rig.state == "Hold"
        assert rig.vehicle.commander == (255, 190)
    finally:
        silent.close()


def test_presence_is_the_ground_stations_in_command_not_anothers_on_the_same_link(rig: Rig) -> None:
    other = _other_gcs(rig)
    try:
        rig.under_way()
        assert rig.vehicle.commander == (255, 190)
        # The other ground station speaks: it gets its own answers, the one in command keeps the telemetry.
        rig.take("HEARTBEAT"), rig.take("COMMAND_ACK")
        other.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        other.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0)
        rig.run(2)
        assert [a.result for a in _drain(other, "COMMAND_ACK")] == [M.MAV_RESULT_ACCEPTED]
        assert len(rig.take("HEARTBEAT")) >= 2 and rig.take("COMMAND_ACK") == []
        # The one in command goes silent; the other's heartbeats are not the operator's presence.
        for _ in range(int(rig.core.cfg.supervisor.failsafe.operator_timeout_s) + 2):
            other.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            rig.tick(int(round(1 / DT)))
        assert rig.state == "Recovery"
        assert any(f["condition"] == "operator_lost" for f in rig.core.failsafe_events)
    finally:
        other.close()


def test_every_ground_station_heard_on_a_udpin_link_gets_the_heartbeat_and_telemetry(rig: Rig) -> None:
    other = _other_gcs(rig)
    try:
        rig.under_way()
        assert rig.vehicle.commander == (255, 190)
        _drain(other, "HEARTBEAT")
        other.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        rig.run(3)
        got = []
        while (m := other.recv_match(blocking=False)) is not None:
            got.append(m.get_type())
        assert got.count("HEARTBEAT") >= 2 and got.count("GLOBAL_POSITION_INT") >= 8 and "SYS_STATUS" in got
        assert len(rig.take("HEARTBEAT")) >= 3  # the one in command keeps its own
        # Answers still go to the one that asked only.
        rig.take("COMMAND_ACK")
        rig.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
        rig.tick(2)
        assert rig.ack(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES) == M.MAV_RESULT_ACCEPTED
        assert _drain(other, "COMMAND_ACK") == []
        # A ground station not heard for the operator timeout gets nothing more.
        rig.run(int(rig.core.cfg.supervisor.failsafe.operator_timeout_s) + 1)
        _drain(other, "HEARTBEAT")
        rig.run(2)
        assert _drain(other, "HEARTBEAT") == []
    finally:
        other.close()


def test_what_is_addressed_to_another_component_of_our_system_is_not_ours(rig: Rig) -> None:
    rig.run(1)
    eta = rig.core.cfg.supervisor.heading.eta
    rig.gcs.mav.command_long_send(1, 154, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    rig.gcs.mav.param_set_send(1, 154, b"HDG_ETA", 0.05, M.MAV_PARAM_TYPE_REAL32)
    rig.gcs.mav.mission_clear_all_send(1, 154, 0)
    rig.run(1)
    assert rig.take("COMMAND_ACK") == [] and rig.take("MISSION_ACK") == [] and rig.take("PARAM_VALUE") == []
    assert rig.state == "Idle" and rig.core.cfg.supervisor.heading.eta == eta and rig.core.mission_version == 0
    assert rig.vehicle.links[0].stats.errors["not_for_us"] == 3
    rig.gcs.mav.command_long_send(1, 0, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0)  # any
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES) == M.MAV_RESULT_ACCEPTED


def _fence_around_first_waypoint(rig: Rig) -> list:
    from hil.core.gcs.missions import FENCE_INCLUSION, Item

    wp = rig.mission.waypoints[0]
    d = 0.01
    corners = [(wp.latitude_deg - d, wp.longitude_deg - d), (wp.latitude_deg - d, wp.longitude_deg + d),
               (wp.latitude_deg + d, wp.longitude_deg + d), (wp.latitude_deg + d, wp.longitude_deg - d)]
    return [Item(k, FENCE_INCLUSION, 0, (4.0, 0.0, 0.0, 0.0), lat, lon) for k, (lat, lon) in enumerate(corners)]


def _count(rig: Rig, mission_type: int) -> int:
    rig.gcs.mav.mission_request_list_send(1, 1, mission_type)
    rig.tick(1)
    return rig.take("MISSION_COUNT")[-1].count


def test_clearing_the_mission_keeps_the_fence_and_home_and_clearing_all_clears_both(rig: Rig) -> None:
    route = mission_items(rig.mission)
    home = route[0]
    rig.run(1)
    assert [a.type for a in rig.upload(_fence_around_first_waypoint(rig), mission_type=M.MAV_MISSION_TYPE_FENCE)] == [
        M.MAV_MISSION_ACCEPTED]
    rig.gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    rig.tick(2)
    assert [(a.type, a.mission_type) for a in rig.take("MISSION_ACK")] == [(M.MAV_MISSION_ACCEPTED, 0)]
    assert rig.core.supervisor.path.waypoints == ()
    assert _count(rig, M.MAV_MISSION_TYPE_MISSION) == 1 and _count(rig, M.MAV_MISSION_TYPE_FENCE) == 4
    rig.command(M.MAV_CMD_GET_HOME_POSITION)
    rig.tick(2)
    pos = rig.take("HOME_POSITION")[-1]
    assert (pos.latitude, pos.longitude) == (round(home.lat * 1e7), round(home.lon * 1e7))
    # The fence is back with the next route.
    assert [a.type for a in rig.upload(route)] == [M.MAV_MISSION_ACCEPTED]
    rig.tick(1)
    assert len(rig.core.supervisor.geofence.polygons) == 1
    rig.gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_ALL)
    rig.tick(2)
    assert [(a.type, a.mission_type) for a in rig.take("MISSION_ACK")] == [
        (M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_ALL)]
    assert rig.core.supervisor.path.waypoints == () and rig.core.supervisor.geofence is None
    assert _count(rig, M.MAV_MISSION_TYPE_FENCE) == 0


def test_a_retried_command_whose_state_is_already_there_is_accepted_as_ardupilot_does(rig: Rig) -> None:
    rig.run(1)
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)  # disarm when disarmed
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED and rig.state == "Idle"
    rig.ready_to_start()
    rig.gcs.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 1, 0, 0, 0, 0, 0, 0)  # a retry
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED and rig.state == "Armed"
    rig.command(M.MAV_CMD_MISSION_START)
    rig.run(2)
    assert rig.ack(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_ACCEPTED and rig.state == "InitialHeading"
    transitions = len(rig.core.transitions)
    rig.gcs.mav.command_long_send(1, 1, M.MAV_CMD_MISSION_START, 1, 0, 0, 0, 0, 0, 0, 0)  # a retry
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    rig.tick(2)
    acks = {a.command: a.result for a in rig.take("COMMAND_ACK")}
    assert acks == {M.MAV_CMD_MISSION_START: M.MAV_RESULT_ACCEPTED, M.MAV_CMD_COMPONENT_ARM_DISARM: M.MAV_RESULT_ACCEPTED}
    assert rig.state == "InitialHeading" and len(rig.core.transitions) == transitions


def test_mission_start_at_rest_says_to_arm_first(rig: Rig) -> None:
    rig.run(1)
    rig.command(M.MAV_CMD_MISSION_START)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_MISSION_START) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert any("arm first" in t for t in rig.texts())


def test_set_current_to_the_waypoint_already_current_or_to_home_never_resets_the_guidance(rig: Rig) -> None:
    """MAVSDK resends MISSION_SET_CURRENT(0) on every MISSION_CURRENT that is not 0: the boat answers
    each (item 0, home, is the route's first waypoint, as in ArduPilot) and leaves the guidance be."""
    from hil.core.gcs.missions import item_seq

    rig.under_way()
    for _ in range(30):
        if rig.state == "Tracking":
            break
        rig.run(1)
    sup = rig.core.supervisor
    assert rig.state == "Tracking" and sup.current_waypoint == 0
    guidance = sup._guidance
    rig.take("MISSION_CURRENT")
    for _ in range(30):
        rig.gcs.mav.mission_set_current_send(1, 1, 0)
        rig.tick(1)
    rig.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, item_seq(mission_items(rig.mission), 0))
    rig.tick(2)
    assert sup._guidance is guidance  # not planned again
    assert rig.ack(M.MAV_CMD_DO_SET_MISSION_CURRENT) == M.MAV_RESULT_ACCEPTED
    first = item_seq(mission_items(rig.mission), 0)
    assert [m.seq for m in rig.take("MISSION_CURRENT")][:30] == [first] * 30


def test_refusal_texts_a_flood_of_requests_causes_are_said_once_a_second_with_their_count(rig: Rig) -> None:
    """In Recovery every MISSION_SET_CURRENT is refused: each answered, its text said once a second."""
    from hil.core.gcs.missions import item_seq

    rig.under_way()
    rig.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    rig.tick(5)
    assert rig.state == "Recovery"
    rig.texts()
    rig.take("MISSION_CURRENT")
    seq = item_seq(mission_items(rig.mission), 2)
    for _ in range(80):  # 0.8 s, one a tick
        rig.gcs.mav.mission_set_current_send(1, 1, seq)
        rig.tick(1)
    texts = [t for t in rig.texts() if "waypoint refused" in t]
    assert len(texts) == 1 and "(x" not in texts[0]
    assert len(rig.take("MISSION_CURRENT")) >= 79  # every request still answered
    rig.tick(40)
    said = "".join(rig.texts())  # (its chunks)
    assert said.count("waypoint refused") == 1 and "(x79 in the last 1.0 s)" in said, said
    rig.tick(200)
    assert not any("waypoint refused" in t for t in rig.texts())


def test_many_different_refusal_texts_are_capped_per_second(rig: Rig) -> None:
    from hil.core.gcs.vehicle import TEXTS_PER_S

    rig.run(1)
    rig.texts()
    for k in range(50):
        rig.gcs.mav.param_request_read_send(1, 1, f"NOPE{k}".encode(), -1)
    rig.tick(2)
    assert sum("unknown parameter" in t for t in rig.texts()) == TEXTS_PER_S


def test_a_flood_of_unsupported_commands_is_each_answered_but_said_once_a_second_and_kept_bounded(rig: Rig) -> None:
    from hil.core.gcs.vehicle import OUTCOMES_KEPT

    rig.run(1)
    rig.texts()
    n = OUTCOMES_KEPT + 50
    for k in range(n):
        rig.command(31337)
        if k % 50 == 49:
            rig.tick(1)
    rig.tick(2)
    assert [a.result for a in rig.take("COMMAND_ACK")] == [M.MAV_RESULT_UNSUPPORTED] * n
    assert sum("not supported" in t for t in rig.texts()) == 1  # all within a second
    assert rig.vehicle.commands["31337 UNSUPPORTED"] == n and len(rig.vehicle.outcomes) == OUTCOMES_KEPT
    rig.tick(100)
    said = [t for t in rig.texts() if "not supported" in t]  # the repeats, counted
    assert len(said) == 1 and f"(x{n - 1} in the last" in said[0], said
    rig.tick(100)
    rig.command(31337)
    rig.tick(2)
    assert [t for t in rig.texts() if "not supported" in t] == ["31337: not supported"]


def test_recovery_still_shows_the_boat_armed_while_its_servos_are_driven(rig: Rig) -> None:
    rig.under_way()
    rig.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    rig.tick(120)
    assert rig.state == "Recovery"
    assert rig.received("HEARTBEAT")[-1].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


def test_no_heading_is_reported_before_the_heading_is_known(rig: Rig) -> None:
    rig.run(2)
    assert not rig.core.heading.known
    assert rig.take("ATTITUDE") == [] and rig.take("VFR_HUD") == []
    assert rig.take("GLOBAL_POSITION_INT")[-1].hdg == 65535
    rig.under_way()
    for _ in range(30):
        if rig.core.heading.known:
            break
        rig.run(1)
    rig.take("ATTITUDE"), rig.take("VFR_HUD"), rig.take("GLOBAL_POSITION_INT")
    rig.run(1)
    att, hud, pos = rig.take("ATTITUDE")[-1], rig.take("VFR_HUD")[-1], rig.take("GLOBAL_POSITION_INT")[-1]
    assert abs((math.degrees(att.yaw) - pos.hdg / 100 + 180) % 360 - 180) < 1.0
    assert abs((hud.heading - pos.hdg / 100 + 180) % 360 - 180) < 1.0


def test_autopilot_version_gives_the_projects_version_and_battery_voltage_is_unknown(rig: Rig) -> None:
    from importlib.metadata import version

    rig.run(1)
    rig.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
    rig.tick(2)
    v = rig.take("AUTOPILOT_VERSION")[-1].flight_sw_version
    assert ".".join(str(v >> s & 0xFF) for s in (24, 16, 8)) == version("boat-hil")
    assert v & 0xFF == M.FIRMWARE_VERSION_TYPE_DEV
    sys_status = rig.take("SYS_STATUS")[-1]  # no battery measured: the spec's 'unknown' values
    assert (sys_status.voltage_battery, sys_status.current_battery, sys_status.battery_remaining) == (65535, -1, -1)


def test_mission_current_total_leaves_out_home(rig: Rig) -> None:
    rig.run(2)
    assert rig.received("MISSION_CURRENT")[-1].total == len(mission_items(rig.mission)) - 1


def test_message_intervals_only_for_what_is_sent_and_heartbeats_never_off(rig: Rig) -> None:
    rig.run(1)
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, -1)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_DENIED
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_RC_CHANNELS, 1e5)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_UNSUPPORTED
    rig.take("HEARTBEAT")
    rig.run(2)
    assert len(rig.take("HEARTBEAT")) >= 2
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_ACCEPTED


def test_home_position_is_streamed_and_its_interval_can_be_set(rig: Rig) -> None:
    rig.run(6)
    assert len(rig.take("HOME_POSITION")) >= 1  # never asked for
    rig.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION, 5e5)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_SET_MESSAGE_INTERVAL) == M.MAV_RESULT_ACCEPTED
    rig.take("HOME_POSITION")
    rig.run(2)
    assert len(rig.take("HOME_POSITION")) >= 3


def test_a_legacy_upload_is_asked_for_with_mission_request(rig: Rig) -> None:
    items = mission_items(rig.mission)
    rig.run(1)
    rig.gcs.mav.mission_count_send(1, 1, len(items), 0)
    asked = []
    for _ in range(200):
        rig.tick()
        for r in rig.take("MISSION_REQUEST_INT") + rig.take("MISSION_REQUEST"):
            asked.append(r.get_type())
            it = items[r.seq]
            rig.gcs.mav.mission_item_send(1, 1, r.seq, it.frame, it.command, 0, 1, *it.params, it.lat, it.lon, 0.0, 0)
        if rig.take("MISSION_ACK"):
            break
    assert asked == ["MISSION_REQUEST_INT"] + ["MISSION_REQUEST"] * (len(items) - 1)
    assert rig.core.mission_version == 1


def test_a_parameter_index_out_of_range_is_named(rig: Rig) -> None:
    rig.run(1)
    rig.gcs.mav.param_request_read_send(1, 1, b"", 999)
    rig.tick(2)
    assert any("999" in t for t in rig.texts())


# ---------------------------------------------------------------- what MAVSDK showed (the recheck)
def test_a_refused_upload_names_the_items_the_client_sent_not_the_plan_files_paths(rig: Rig) -> None:
    import dataclasses

    from hil.core.gcs.missions import FENCE_INCLUSION, Item

    items = mission_items(rig.mission)
    speed = next(it for it in items if it.command == M.MAV_CMD_DO_CHANGE_SPEED)
    fast = [dataclasses.replace(it, params=(1.0, 10.0, -1.0, 0.0)) if it is speed else it for it in items]
    rig.run(1)
    assert [a.type for a in rig.upload(fast)] == [M.MAV_MISSION_INVALID]
    rig.tick(2)
    said = "".join(rig.texts())  # MAVLink 2 chunks of 50 characters
    assert f"mission refused: item {speed.seq} param 2: speed 10" in said, said
    assert "mission.items" not in said and "MAVLink upload" not in said
    # A fence that leaves home outside: its items and home's item 0, as the client numbers them.
    wp = rig.mission.waypoints[0]
    d = 0.0001
    corners = [(wp.latitude_deg - d, wp.longitude_deg - d), (wp.latitude_deg - d, wp.longitude_deg + d),
               (wp.latitude_deg + d, wp.longitude_deg + d), (wp.latitude_deg + d, wp.longitude_deg - d)]
    fence = [Item(k, FENCE_INCLUSION, 0, (4.0, 0.0, 0.0, 0.0), lat, lon) for k, (lat, lon) in enumerate(corners)]
    assert [a.type for a in rig.upload(fence, mission_type=M.MAV_MISSION_TYPE_FENCE)] == [M.MAV_MISSION_INVALID]
    rig.tick(2)
    said = "".join(rig.texts())
    assert "mission refused: fence items 0..3: the planned home (item 0) is outside" in said, said
    assert "geoFence" not in said and "plannedHomePosition" not in said


def test_boolean_parameters_are_int8_as_ardupilots_ap_int8_and_set_with_either_type(rig: Rig) -> None:
    """MAVSDK lists and reads no UINT8 parameter; ArduPilot sends its flags (AP_Int8) as INT8."""
    table = ParamTable(rig.core.cfg)
    flags = [p for p in table.params if p.kind is bool]
    assert len(flags) == 4
    rig.run(1)
    rig.gcs.mav.param_request_list_send(1, 1)
    rig.tick(20)
    values = {m.param_id: m for m in rig.take("PARAM_VALUE")}
    assert {values[p.name].param_type for p in flags} == {M.MAV_PARAM_TYPE_INT8}
    assert {m.param_type for m in values.values()} == {M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32,
                                                       M.MAV_PARAM_TYPE_INT8}
    flag = flags[0]
    was = ParamTable.value(rig.core.cfg, flag)
    for value, ptype in ((1.0 - was, M.MAV_PARAM_TYPE_INT8), (was, M.MAV_PARAM_TYPE_UINT8),
                         (1.0 - was, M.MAV_PARAM_TYPE_INT32)):
        rig.gcs.mav.param_set_send(1, 1, flag.name.encode(), value, ptype)
        rig.tick(2)
        assert ParamTable.value(rig.core.cfg, flag) == value
        back = rig.take("PARAM_VALUE")[-1]
        assert (back.param_id, back.param_value, back.param_type) == (flag.name, value, M.MAV_PARAM_TYPE_INT8)


def _e_stopped_to_safe(rig: Rig) -> None:
    rig.under_way()
    rig.command(M.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    for _ in range(30):
        rig.run(1)
        if rig.state == "Safe":
            break
    assert rig.state == "Safe"
    rig.run(2)


def test_in_safe_the_prearm_bit_says_what_a_re_arm_gets_and_the_re_arm_carries_its_origin(rig: Rig) -> None:
    """MAVSDK's health().is_armable is SYS_STATUS's PREARM_CHECK health bit (ArduPilot's way)."""
    _e_stopped_to_safe(rig)
    rig.take("SYS_STATUS")
    rig.run(2)
    assert rig.take("SYS_STATUS")[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_ACCEPTED
    assert rig.state == "Armed"
    last = rig.core.transitions[-1]
    assert (last["from"], last["to"], last.get("origin")) == ("Safe", "Armed", "gcs link 0")


def test_in_safe_without_a_route_the_prearm_bit_is_clear_and_a_re_arm_refused(rig: Rig) -> None:
    _e_stopped_to_safe(rig)
    rig.gcs.mav.mission_clear_all_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    rig.run(3)
    assert not rig.take("SYS_STATUS")[-1].onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    rig.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    rig.tick(2)
    assert rig.ack(M.MAV_CMD_COMPONENT_ARM_DISARM) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert rig.state == "Safe"


def test_repeats_of_a_set_current_in_one_tick_get_one_mission_current(rig: Rig) -> None:
    """MAVSDK resends MISSION_SET_CURRENT on each MISSION_CURRENT: one answer per repeat each tick
    made a loop at the round trip (~2500/s on loopback); one per tick answers them all."""
    from hil.core.gcs.missions import item_seq

    rig.run(1)
    first = item_seq(mission_items(rig.mission), 0)
    rig.tick(1)
    rig.take("MISSION_CURRENT")
    for _ in range(20):
        rig.gcs.mav.mission_set_current_send(1, 1, first)
    rig.tick(1)
    answers = [m.seq for m in rig.take("MISSION_CURRENT")]
    assert answers and set(answers) == {first} and len(answers) <= 2, answers  # the answer (and the 1 Hz stream's)
    assert rig.vehicle.links[0].stats.rx_packets >= 20
