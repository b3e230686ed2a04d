"""The loop's modules compiled ahead of time by mypyc, and the switch back to their pure Python.

``make install`` compiles ``MODULES`` (``scripts/build-compiled``): the same source, type-checked
by mypy and translated to C, one extension module beside each ``.py`` and their shared library
``hil/native__mypyc``.  The source stays the program: nothing here is written for the compiler.

Which runs is decided once, when the first of the project's packages is imported (``install``):

* the compiled modules, when every one was built from its source as it is now (``MANIFEST``
  holds each source's SHA-256 at build time);
* the pure Python of all of them otherwise: ``HIL_PURE_PYTHON=1``, no build, or a source edited
  since the build (one line says which; ``make install`` rebuilds).  Never a mix: a compiled
  module calls the other compiled modules directly, so one pure module among them would leave its
  old compiled code running behind it.

``compiled()`` tells which is running; ``hil sim``'s summary says it (``loop.compiled``).
"""

from __future__ import annotations

import hashlib
import importlib.abc
import importlib.machinery
import importlib.util
import json
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "build" / "compiled.json"
PURE_ENV = "HIL_PURE_PYTHON"
QUIET_ENV = "HIL_COMPILED_QUIET"  # set for the project's own child processes (the log's writer): the parent said it
GROUP = "hil.native"  # the shared library: hil/native__mypyc
PACKAGES = ("common", "drivers", "observers", "supervisor", "hil")  # the project's top-level packages

# The tick's modules: the simulated world and devices, the drivers, their codecs and the log's
# taps, the observers, the supervisor and its controllers, the core's update and its loop, the
# run's metrics, the log's packing and writing, and a replay's reading and comparing of the log
# (docs/speed.md).
MODULES: tuple[str, ...] = (
    "common.geo", "common.numeric", "common.records", "common.signals",
    "drivers.actuator_bus", "drivers.can_codec", "drivers.gps", "drivers.gyro", "drivers.log_transports",
    "drivers.memory_can", "drivers.nmea", "drivers.ports", "drivers.transports",
    "observers.common", "observers.heading_reference", "observers.nominal_models", "observers.sliding",
    "observers.smo", "observers.sto",
    "supervisor.chart", "supervisor.controllers", "supervisor.failsafe", "supervisor.guidance",
    "supervisor.initial_heading", "supervisor.modes", "supervisor.path_planner", "supervisor.supervisor",
    "hil.core.estimation", "hil.core.loop", "hil.core.runtime",
    "hil.record.field_log", "hil.record.log_reader", "hil.record.replay", "hil.record.signal_cdr",
    "hil.sim.actuators", "hil.sim.devices", "hil.sim.disturbances", "hil.sim.hull", "hil.sim.metrics",
    "hil.sim.randomness", "hil.sim.world",
)
_MODULE_SET = frozenset(MODULES)

_decided = False
_why: str | None = None  # why the pure Python runs; None: the compiled modules do


def source_path(module: str) -> Path:
    return ROOT.joinpath(*module.split(".")).with_suffix(".py")


def source_digest(module: str) -> str:
    return hashlib.sha256(source_path(module).read_bytes()).hexdigest()


def _why_pure() -> str | None:
    """None when the compiled modules may run, else why not (one line)."""
    if os.environ.get(PURE_ENV, "") not in ("", "0"):
        return f"{PURE_ENV} is set"
    try:
        built = json.loads(MANIFEST.read_text(encoding="utf-8"))
        digests = built["sources"]
        if not isinstance(digests, dict):
            raise TypeError
    except (OSError, ValueError, KeyError, TypeError):
        return "not built"
    if set(digests) != _MODULE_SET:
        return "built for another list of modules"
    if built.get("python") != sys.implementation.cache_tag:
        return f"built for {built.get('python')}, this is {sys.implementation.cache_tag}"
    for module in MODULES:
        try:
            digest = source_digest(module)
        except OSError:
            return f"{source_path(module).relative_to(ROOT)}: its source is missing"
        if digests.get(module) != digest:
            return f"{source_path(module).relative_to(ROOT)} changed since the build"
    for module in (*MODULES, GROUP + "__mypyc"):
        if extension_path(module) is None:
            return f"{module}: its compiled extension is missing"
    return None


def extension_path(module: str) -> Path | None:
    """The module's compiled extension beside its source, if there is one."""
    base = ROOT.joinpath(*module.split("."))
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = base.with_name(base.name + suffix)
        if candidate.exists():
            return candidate
    return None


class _SourceFinder(importlib.abc.MetaPathFinder):
    """Finds a project module as its ``.py`` where an extension beside it would otherwise win:
    every module of ``MODULES`` when the pure Python runs (``pure``), and always a module no longer
    in ``MODULES`` whose extension an earlier build left (``scripts/build-compiled`` removes those;
    until it runs they must not shadow the source)."""

    def __init__(self, pure: bool) -> None:
        self.pure = pure

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> importlib.machinery.ModuleSpec | None:
        if fullname in _MODULE_SET:
            return importlib.util.spec_from_file_location(fullname, source_path(fullname)) if self.pure else None
        if fullname.partition(".")[0] not in PACKAGES or extension_path(fullname) is None:
            return None
        source = source_path(fullname)
        return importlib.util.spec_from_file_location(fullname, source) if source.is_file() else None



def install() -> None:
    """Decide once which runs and put the finder of sources first.  Called by each of the
    project's top-level packages before any of their modules is imported."""
    global _decided, _why
    if _decided:
        return
    _decided = True
    _why = why = _why_pure()
    sys.meta_path.insert(0, _SourceFinder(pure=why is not None))
    if why is not None:
        if why not in (f"{PURE_ENV} is set", "not built") and not os.environ.get(QUIET_ENV):
            print(f"hil: the compiled modules are not used ({why}); running the pure Python "
                  "(`make install` rebuilds them)", file=sys.stderr)


def compiled() -> bool:
    """True when the compiled modules run (after ``install``)."""
    install()
    return _why is None


def why_pure() -> str | None:
    """Why the pure Python runs, or None when the compiled modules do."""
    install()
    return _why
