"""Failsafe rules as a table: condition -> action, ranked by severity (PX4 commander's model).

Each rule names a condition (evaluated on ``FailsafeInputs`` with the time
passed in), the action it asks for, how long the condition must hold before it
acts (``hold_s``, debouncing) and how long it must be clear before the rule
releases (``clear_s``).  The most severe active action wins.  Recovery is
latched by the chart (Sec. 4.1.1: a shutdown flag), so a rule that clears does
not bring the boat out of Recovery; only the operator re-arming does.

Conditions of this first version: operator e-stop, the safe envelopes of the
throttle arm and steering wheel (Sec. 4.1.1, 4.1.4), and stale GPS, gyro or
encoder data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Callable


class Action(IntEnum):
    NONE = 0
    WARN = 1
    HOLD = 2
    RECOVERY = 3


@dataclass(frozen=True, slots=True)
class EnvelopeParams:
    """Safe operating envelopes (deg) of Sec. 4.1.1: [theta_min, theta_max] per axis."""

    throttle_min_deg: float = -20.0
    throttle_max_deg: float = 57.0
    steering_min_deg: float = -130.0
    steering_max_deg: float = 130.0

    def validate(self) -> str | None:
        if self.throttle_min_deg >= self.throttle_max_deg or self.steering_min_deg >= self.steering_max_deg:
            return "each envelope needs min below max"
        if not (self.throttle_min_deg < 0.0 < self.throttle_max_deg):
            return "the throttle envelope must contain neutral (0 deg)"
        return None


@dataclass(frozen=True, slots=True)
class FailsafeParams:
    gps_stale_s: float = field(default=1.0, metadata={"range": (0.05, 60.0)})
    gyro_stale_s: float = field(default=0.2, metadata={"range": (0.01, 60.0)})
    encoder_stale_s: float = field(default=0.2, metadata={"range": (0.01, 60.0)})
    envelope_hold_s: float = field(default=0.0, metadata={"range": (0.0, 10.0)})
    envelope: EnvelopeParams = field(default_factory=EnvelopeParams)


@dataclass(frozen=True, slots=True)
class FailsafeInputs:
    t: float
    estop: bool
    throttle_deg: float | None
    steering_deg: float | None
    gps_age_s: float
    gyro_age_s: float
    encoder_age_s: float
    armed: bool  # the rules on sensors apply once the boat is armed
    software_fault: bool = False  # an exception escaped the control cycle


@dataclass(frozen=True, slots=True)
class Rule:
    name: str
    action: Action
    condition: Callable[[FailsafeInputs, FailsafeParams], bool]
    hold_s: Callable[[FailsafeParams], float] = lambda p: 0.0
    clear_s: float = 1.0
    doc: str = ""


def _outside(value: float | None, lo: float, hi: float) -> bool:
    return value is not None and not (lo <= value <= hi)


RULES: tuple[Rule, ...] = (
    Rule("estop", Action.RECOVERY, lambda i, p: i.estop, doc="operator e-stop (UI key, hardware line, remote)"),
    Rule("software_fault", Action.RECOVERY, lambda i, p: i.software_fault, doc="an exception in the control cycle"),
    Rule(
        "throttle_envelope",
        Action.RECOVERY,
        lambda i, p: _outside(i.throttle_deg, p.envelope.throttle_min_deg, p.envelope.throttle_max_deg),
        lambda p: p.envelope_hold_s,
        doc="throttle arm outside [theta_min, theta_max] (Sec. 4.1.4)",
    ),
    Rule(
        "steering_envelope",
        Action.RECOVERY,
        lambda i, p: _outside(i.steering_deg, p.envelope.steering_min_deg, p.envelope.steering_max_deg),
        lambda p: p.envelope_hold_s,
        doc="steering wheel outside [theta_min, theta_max] (Sec. 4.1.4)",
    ),
    Rule("gps_stale", Action.RECOVERY, lambda i, p: i.armed and i.gps_age_s > p.gps_stale_s, doc="no GPS fix"),
    Rule("gyro_stale", Action.RECOVERY, lambda i, p: i.armed and i.gyro_age_s > p.gyro_stale_s, doc="no gyro"),
    Rule(
        "encoder_stale",
        Action.RECOVERY,
        lambda i, p: i.armed and i.encoder_age_s > p.encoder_stale_s,
        doc="no encoder frames",
    ),
)


@dataclass(frozen=True, slots=True)
class FailsafeEvent:
    t: float
    condition: str
    action: str


class FailsafeMonitor:
    """Evaluates the rules each tick; reports newly active rules and the winning action."""

    def __init__(self, params: FailsafeParams, rules: tuple[Rule, ...] = RULES) -> None:
        self.params = params
        self.rules = rules
        self._since: dict[str, float] = {}
        self._clear_since: dict[str, float] = {}
        self.active: dict[str, Action] = {}

    def update(self, inputs: FailsafeInputs) -> tuple[Action, list[FailsafeEvent]]:
        t = inputs.t
        events: list[FailsafeEvent] = []
        for rule in self.rules:
            if rule.condition(inputs, self.params):
                self._clear_since.pop(rule.name, None)
                start = self._since.setdefault(rule.name, t)
                if rule.name not in self.active and t - start >= rule.hold_s(self.params) - 1e-9:
                    self.active[rule.name] = rule.action
                    events.append(FailsafeEvent(t, rule.name, rule.action.name.lower()))
            else:
                self._since.pop(rule.name, None)
                if rule.name in self.active:
                    cleared = self._clear_since.setdefault(rule.name, t)
                    if t - cleared >= rule.clear_s - 1e-9:
                        del self.active[rule.name]
                        self._clear_since.pop(rule.name, None)
        worst = max(self.active.values(), default=Action.NONE)
        return worst, events

    def reset(self) -> None:
        self._since.clear()
        self._clear_since.clear()
        self.active.clear()

