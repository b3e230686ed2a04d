"""How the boat shows itself to a ground station: ArduPilot Rover's conventions, mapped onto the chart.

Ground stations choose their mode names and commands by the HEARTBEAT's autopilot type, and treat
an unknown autopilot as PX4; the core therefore says it is ArduPilot (``MAV_AUTOPILOT_ARDUPILOTMEGA``)
on a surface boat (``MAV_TYPE_SURFACE_BOAT``) and uses Rover's mode numbers, so QGroundControl,
Mission Planner and MAVProxy show and set its modes by their usual names.

HEARTBEAT ``custom_mode`` (Rover's number) by the chart's state and the selected control mode:

    =================================  ===============  =====================================
    chart state                        Rover mode       note
    =================================  ===============  =====================================
    Idle, Armed, Hold, Done            HOLD (4)         the boat is not driven along a route
    Recovery, Safe                     HOLD (4)         system status EMERGENCY / STANDBY
    InitialHeading, Tracking           AUTO (10)        the mission (tracking selected)
    LosFixedThrottle                   STEERING (3)     LOS steering, throttle held by the operator
    SpeedHeadingHold                   ACRO (1)         speed and heading held
    PointToPoint, Prescribed           MANUAL (0)       servo angles set by the operator
    =================================  ===============  =====================================

``base_mode``: CUSTOM_MODE_ENABLED always, SAFETY_ARMED while the servos are driven (the chart's
Operating states but Idle, and Recovery), AUTO_ENABLED | GUIDED_ENABLED in AUTO.  ``system_status``: STANDBY at
rest (Idle, Armed, Done, Safe), ACTIVE under way, CRITICAL in Hold, EMERGENCY in Recovery.

Setting a mode from a ground station (SET_MODE, MAV_CMD_DO_SET_MODE):

* AUTO: Armed -> start the mission (tracking); Hold -> resume it; another control mode -> switch to
  tracking.  In Idle or Safe it is refused (arm first: the gyro's bias is measured in Armed).
* HOLD: pause (Hold) from InitialHeading or a control mode; nothing to do at rest.
* MANUAL, ACRO, STEERING: refused: they need setpoints (angles, a speed) that only the cockpit
  asks for.  Every other Rover mode (RTL, GUIDED, LOITER, ...) is refused as not supported.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink

MANUAL, ACRO, STEERING, HOLD, AUTO = 0, 1, 3, 4, 10
ROVER_MODES: dict[int, str] = {
    0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE", 8: "DOCK",
    9: "CIRCLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED", 16: "INITIALISING",
}

_BY_CONTROL_MODE = {
    "tracking": AUTO, "los_fixed_throttle": STEERING, "speed_heading_hold": ACRO,
    "point_to_point": MANUAL, "prescribed": MANUAL,
}
_UNDER_WAY = frozenset({"InitialHeading", "Tracking", "PointToPoint", "Prescribed", "LosFixedThrottle",
                        "SpeedHeadingHold"})


def rover_mode(state: str, selected_mode: str) -> int:
    """The Rover mode number shown for the chart's ``state`` with ``selected_mode`` selected."""
    if state in _UNDER_WAY:
        return _BY_CONTROL_MODE.get(selected_mode, AUTO)
    return HOLD


def base_mode(state: str, armed: bool, mode: int) -> int:
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed or state == "Recovery":  # Recovery drives the throttle arm to neutral
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if mode == AUTO:
        flags |= mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    return flags


def system_status(state: str) -> int:
    if state == "Recovery":
        return mavlink.MAV_STATE_EMERGENCY
    if state == "Hold":
        return mavlink.MAV_STATE_CRITICAL
    if state in _UNDER_WAY:
        return mavlink.MAV_STATE_ACTIVE
    return mavlink.MAV_STATE_STANDBY


def mode_events(mode: int, state: str) -> tuple[list[tuple[str, dict | None]], str | None]:
    """The operator events a ground station's mode change means in ``state``: (events, None), or
    ([], why it is refused).  An empty event list with no reason: nothing to do."""
    name = ROVER_MODES.get(mode, str(mode))
    if mode == AUTO:
        tracking = ("mode", {"mode": "tracking"})
        if state == "Armed":
            return [tracking, ("start", None)], None
        if state == "Hold":
            return [tracking, ("resume", None)], None
        if state in ("InitialHeading", "Tracking"):
            return [], None
        if state in _UNDER_WAY:
            return [tracking], None
        if state in ("Idle", "Safe"):
            return [], "AUTO: arm first (the mission starts from Armed)"
        return [], f"AUTO: not in {state}"
    if mode == HOLD:
        if state in _UNDER_WAY:
            return [("hold", None)], None
        if state == "Recovery":
            return [], "HOLD: in Recovery (reset or re-arm once Safe)"
        return [], None
    if mode in (MANUAL, ACRO, STEERING):
        return [], f"{name}: needs setpoints: select it in the cockpit"
    return [], f"mode {name} is not supported (AUTO and HOLD are)"
