"""Records (``common.records``): compared, hashed and shown by their fields, read-only once built
(compiled), and each one's ``_fields`` what its class declares and its constructor takes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from common import compiled

REPO = Path(__file__).resolve().parents[1]
# The modules that define records (``grep -l "(Record):"``); the probe below finds their records.
RECORD_MODULES = ("common.signals", "drivers.can_codec", "observers.common", "observers.smo", "observers.sto",
                  "supervisor.arm_control", "supervisor.controllers", "supervisor.guidance", "supervisor.supervisor",
                  "hil.sim.world")

_PROBE = """
import importlib, json, sys
from common import compiled
from common.records import Record
for name in sys.argv[1].split(","):
    importlib.import_module(name)
out = {"compiled": compiled.compiled(), "records": {}}
def walk(cls):
    for sub in cls.__subclasses__():
        yield sub
        yield from walk(sub)
for cls in walk(Record):
    fields = list(cls._fields)
    sentinels = [object() for _ in fields]
    built = cls(*sentinels)  # pure Python: no type checks, so an object shows where each argument lands
    annotations = {k: str(v) for k, v in cls.__annotations__.items() if "ClassVar" not in str(v)}
    record = {"fields": fields, "declared": list(annotations),
              "in_order": all(getattr(built, f) is s for f, s in zip(fields, sentinels)),
              "final": all(v.startswith("Final[") for v in annotations.values())}
    out["records"][f"{cls.__module__}.{cls.__name__}"] = record
print(json.dumps(out))
"""


def _probe(pure: bool) -> dict[str, object]:
    env = {k: v for k, v in os.environ.items() if k != compiled.PURE_ENV}
    if pure:
        env[compiled.PURE_ENV] = "1"
    out = subprocess.run([sys.executable, "-c", _PROBE, ",".join(RECORD_MODULES)], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def test_each_records_fields_are_what_its_class_declares_and_its_constructor_takes_in_order() -> None:
    probe = _probe(pure=True)
    records = probe["records"]
    assert len(records) >= 20 and "common.signals.ServoCommand" in records
    for name, r in records.items():
        assert r["fields"] == r["declared"], name  # _fields names the class's attributes, in order
        assert r["in_order"], name  # the constructor's n-th argument is the n-th field


def test_a_record_is_read_only_once_built() -> None:
    # Every field is Final (mypy refuses an assignment outside __init__), and compiled an
    # assignment raises.
    assert all(r["final"] for r in _probe(pure=True)["records"].values())
    probe = (
        "import json\n"
        "from common import compiled\n"
        "from common.signals import GyroSample, ServoCommand\n"
        "from observers.common import ObserverEstimate\n"
        "from supervisor.controllers import SmcOutput\n"
        "refused = []\n"
        "for value, name in [(ServoCommand(1.0, -2.0), 'throttle_volts'), (GyroSample(0.5, 0.01, 0.49), 'yaw_rate'),\n"
        "                    (SmcOutput(1.0, 0.1, 0.2, 0.3, False), 'u'),\n"
        "                    (ObserverEstimate(0.0, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), 'positions')]:\n"
        "    try:\n"
        "        setattr(value, name, getattr(value, name))\n"
        "    except AttributeError:\n"
        "        refused.append(name)\n"
        "print(json.dumps({'compiled': compiled.compiled(), 'refused': refused}))\n"
    )
    env = {k: v for k, v in os.environ.items() if k != compiled.PURE_ENV}
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, env=env, capture_output=True, text=True,
                         timeout=60, check=True)
    assert json.loads(out.stdout) == {"compiled": True, "refused": ["throttle_volts", "yaw_rate", "u", "positions"]}


def test_a_record_is_compared_hashed_and_shown_by_its_fields() -> None:
    from common.signals import GyroSample, ServoCommand
    from observers.common import ObserverEstimate

    a, b, c = ServoCommand(1.0, -2.0), ServoCommand(1.0, -2.0), ServoCommand(1.0, 2.0)
    assert a == b and a != c and not (a != b) and hash(a) == hash(b) and len({a: 1, b: 2}) == 1
    assert a != GyroSample(1.0, -2.0, 0.0) and a != (1.0, -2.0)  # another type is never equal
    assert repr(c) == "ServoCommand(throttle_volts=1.0, steering_volts=2.0)"
    e = ObserverEstimate(0.0, (1.0, 2.0, 0.5), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert e == ObserverEstimate(0.0, (1.0, 2.0, 0.5), (0.1, 0.0, 0.0), (0.0, 0.0, 0.0)) != ServoCommand(0.0, 0.0)
    with pytest.raises(TypeError):
        ServoCommand(1.0)  # type: ignore[call-arg]  # every field without a default is required
