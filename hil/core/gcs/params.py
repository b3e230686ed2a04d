"""The config's run-time settable fields as MAVLink parameters (PARAM_REQUEST_LIST/READ, PARAM_SET).

Every number (float, int) and flag (bool) under ``hil.core.runtime.RUNTIME_SETTABLE`` (controller
gains, guidance, failsafe thresholds, the observers' channel gains) is a parameter.  Its MAVLink
name (at most 16 characters) is the table's short prefix and the field's name in capitals, its
longest words shortened until it fits::

    supervisor.heading.lambda_h            -> HDG_LAMBDA_H
    supervisor.failsafe.operator_timeout_s -> FS_OPERA_TIMEO_S (shortened to fit)

``python -m hil.core.gcs.params`` prints the whole table.  Values travel as MAVLink floats with
ArduPilot's C-cast convention (an integer parameter's float is its value).  A PARAM_SET becomes the
operator's ``param`` event: checked exactly as the config file is (type, range), taken only at rest
(Idle, Safe), and recorded; the answer is the PARAM_VALUE in force after it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, get_type_hints

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from hil.core.runtime import RUNTIME_SETTABLE

MAX_NAME = 16
PREFIXES: dict[str, str] = {
    "supervisor.surge": "SRG", "supervisor.heading": "HDG", "supervisor.heading_reference": "HREF",
    "supervisor.throttle_smc": "THR", "supervisor.steering_smc": "STR", "supervisor.guidance": "LOS",
    "supervisor.steerage": "STEER", "supervisor.failsafe": "FS", "supervisor.failsafe.envelope": "ENV",
    "observers.smo.xy": "SMOXY", "observers.smo.psi": "SMOPSI", "observers.sto.xy": "STOXY",
    "observers.sto.psi": "STOPSI",
}


@dataclass(frozen=True, slots=True)
class Param:
    name: str  # the MAVLink param_id
    key: str  # the config's dotted key
    kind: type  # float, int or bool

    @property
    def mav_type(self) -> int:
        """REAL32, INT32, and INT8 for a flag: ArduPilot's flags are AP_Int8 (MAVSDK lists no UINT8).
        A PARAM_SET is taken whatever type it names: its value is what counts."""
        return mavlink.MAV_PARAM_TYPE_REAL32 if self.kind is float else (
            mavlink.MAV_PARAM_TYPE_INT8 if self.kind is bool else mavlink.MAV_PARAM_TYPE_INT32)

    def from_float(self, value: float) -> float | int | bool:
        """A PARAM_SET's float as this parameter's type; ValueError when it is not one."""
        if not math.isfinite(value):
            raise ValueError(f"{self.name}: {value!r} is not a finite number")
        if self.kind is float:
            return float(value)
        if value != int(value):
            raise ValueError(f"{self.name}: {value!r} is not {'0 or 1' if self.kind is bool else 'an integer'}")
        if self.kind is bool:
            if value not in (0, 1):
                raise ValueError(f"{self.name}: {value!r} is not 0 or 1")
            return bool(value)
        return int(value)


def short_name(prefix: str, field_name: str) -> str:
    """PREFIX_FIELD_NAME in capitals, its longest word cut by a letter at a time until it fits."""
    words = field_name.upper().split("_")
    while len(prefix) + 1 + len("_".join(words)) > MAX_NAME:
        i = max(range(len(words)), key=lambda k: (len(words[k]), -k))
        if len(words[i]) <= 1:
            break
        words[i] = words[i][:-1]
    return f"{prefix}_{'_'.join(words)}"[:MAX_NAME]


def _scalar(tp: Any) -> type | None:
    if tp in (float, int, bool):
        return tp
    return None


def _table_of(cfg: Any, key: str) -> Any:
    obj = cfg
    for part in key.split("."):
        obj = getattr(obj, part, None)
        if obj is None:
            return None
    return obj


class ParamTable:
    """The parameters of a config, in a fixed order (their PARAM_VALUE index)."""

    def __init__(self, cfg: Any) -> None:
        params: list[Param] = []
        for table_key, prefix in PREFIXES.items():
            table = _table_of(cfg, table_key)
            if table is None or not dataclasses.is_dataclass(table):
                continue
            hints = get_type_hints(type(table))
            for f in dataclasses.fields(table):
                kind = _scalar(hints[f.name])
                key = f"{table_key}.{f.name}"
                if kind is None or not key.startswith(RUNTIME_SETTABLE):
                    continue
                params.append(Param(short_name(prefix, f.name), key, kind))
        names = [p.name for p in params]
        dupes = {n for n in names if names.count(n) > 1}
        if dupes:
            raise ValueError(f"parameter names collide: {', '.join(sorted(dupes))}")
        self.params = tuple(params)
        self.by_name = {p.name: p for p in params}
        self.index = {p.name: i for i, p in enumerate(params)}

    def __len__(self) -> int:
        return len(self.params)

    @staticmethod
    def value(cfg: Any, p: Param) -> float:
        table, _, name = p.key.rpartition(".")
        return float(getattr(_table_of(cfg, table), name))


def main() -> None:
    from hil.core.config import Config

    table = ParamTable(Config())
    for p in table.params:
        print(f"{p.name:<16}  {p.key:<50}  {p.kind.__name__}")


if __name__ == "__main__":
    main()
