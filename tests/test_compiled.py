"""The loop's modules compiled by mypyc (``make install``, ``common.compiled``): they run after the
build, a seed gives the same summary and the same field log's bytes compiled and as pure Python,
and the pure Python is chosen when the build does not match the sources."""

from __future__ import annotations

import importlib.machinery
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from common import compiled
from hil.sim.headless import WALL_CLOCK_FIELDS

REPO = Path(__file__).resolve().parents[1]


def _hil(args: list[str], *, pure: bool) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != compiled.PURE_ENV}
    if pure:
        env[compiled.PURE_ENV] = "1"
    return subprocess.run([sys.executable, "-m", "hil", *args], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=300)


def test_make_install_built_the_compiled_modules_and_they_run() -> None:
    probe = "from common import compiled; print(compiled.compiled(), compiled.why_pure())"
    env = {k: v for k, v in os.environ.items() if k != compiled.PURE_ENV}
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.split()[0] == "True", f"the compiled modules do not run: {out.stdout.strip()} {out.stderr.strip()}"


def test_a_seed_runs_the_same_compiled_and_as_pure_python(tmp_path: Path) -> None:
    runs = {}
    log, summary = tmp_path / "run.mcap", tmp_path / "run.json"  # one path: the log's /run holds the command
    for pure in (False, True):
        name = "pure" if pure else "compiled"
        done = _hil(["sim", "--headless", "--seed", "3", "--sea-state", "2", "--duration", "60",
                     "--log", str(log), "--summary-json", str(summary)], pure=pure)
        assert done.returncode in (0, 1), done.stderr
        assert done.stdout.strip().endswith("(pure Python)" if pure else "(compiled)"), done.stdout[-300:]
        s = json.loads(summary.read_text())
        assert s["loop"]["compiled"] is (not pure)
        runs[name] = ({k: v for k, v in s.items() if k not in WALL_CLOCK_FIELDS}, log.read_bytes())
    assert runs["compiled"][0] == runs["pure"][0]
    assert runs["compiled"][1] == runs["pure"][1]  # the field log, byte for byte


def _manifest(path: Path, digests: dict[str, str]) -> Path:
    path.write_text(json.dumps({"python": sys.implementation.cache_tag, "sources": digests}))
    return path


def test_the_pure_python_runs_when_the_build_does_not_match_the_sources(tmp_path: Path,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(compiled.PURE_ENV, raising=False)
    digests = {m: compiled.source_digest(m) for m in compiled.MODULES}
    monkeypatch.setattr(compiled, "MANIFEST", tmp_path / "absent.json")
    assert compiled._why_pure() == "not built"
    monkeypatch.setattr(compiled, "MANIFEST", _manifest(tmp_path / "moved.json", digests))
    monkeypatch.setattr(compiled, "MODULES", (*compiled.MODULES, "hil.sim.no_such_module"))
    assert compiled._why_pure() == "hil/sim/no_such_module.py: its source is missing"
    monkeypatch.setattr(compiled, "MODULES", compiled.MODULES[:-1])
    monkeypatch.setattr(compiled, "MANIFEST", _manifest(tmp_path / "edited.json",
                                                        {**digests, "supervisor.supervisor": "0" * 64}))
    assert compiled._why_pure() == "supervisor/supervisor.py changed since the build"
    (tmp_path / "other.json").write_text(json.dumps({"python": "cpython-99", "sources": digests}))
    monkeypatch.setattr(compiled, "MANIFEST", tmp_path / "other.json")
    assert compiled._why_pure() == f"built for cpython-99, this is {sys.implementation.cache_tag}"
    monkeypatch.setattr(compiled, "MANIFEST", _manifest(tmp_path / "ok.json", digests))
    real = compiled.extension_path
    assert compiled._why_pure() is None or real("hil.sim.hull") is None
    monkeypatch.setattr(compiled, "extension_path", lambda m: None if m == "hil.sim.hull" else real(m) or tmp_path)
    assert compiled._why_pure() == "hil.sim.hull: its compiled extension is missing"
    monkeypatch.setenv(compiled.PURE_ENV, "1")
    assert compiled._why_pure() == f"{compiled.PURE_ENV} is set"


def _none_then_call_then_read(source: str) -> list[str]:
    """``self.a = None``, then a call, then a read of ``self.a`` in one function: mypy keeps ``self.a``
    narrowed to None across the call (which may set it), and mypyc compiles the read as None, a
    TypeError at run time (the supervisor's guidance output was one: a software fault at 17 s)."""
    import ast

    found = []
    for fn in ast.walk(ast.parse(source)):
        if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        events: list[tuple[int, int, str, str]] = []
        for node in ast.walk(fn):
            if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) and node.value.value is None:
                for target in node.targets:
                    for t in target.elts if isinstance(target, ast.Tuple) else [target]:
                        if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self":
                            events.append((node.end_lineno or node.lineno, 1 << 30, "none", t.attr))
            elif isinstance(node, ast.Call):
                events.append((node.lineno, node.col_offset, "call", ""))
            elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "self"
                  and isinstance(node.ctx, ast.Load)):
                events.append((node.lineno, node.col_offset, "read", node.attr))
        events.sort()
        for i, (line, _, kind, attr) in enumerate(events):
            if kind != "none":
                continue
            called = False
            for later_line, _, later_kind, later_attr in events[i + 1:]:
                called = called or later_kind == "call"
                if later_kind == "read" and later_attr == attr and called:
                    found.append(f"{fn.name}: self.{attr} = None at line {line}, read at {later_line} after a call")
                    break
    return found


def test_the_none_narrowing_hazard_finder_finds_it() -> None:
    hazard = "def step(self):\n    self.out = None\n    self.control()\n    return self.out\n"
    assert _none_then_call_then_read(hazard) == ["step: self.out = None at line 2, read at 4 after a call"]
    assert _none_then_call_then_read(hazard.replace("    self.out = None\n", "")) == []


@pytest.mark.parametrize("module", compiled.MODULES)
def test_no_compiled_module_reads_an_attribute_mypy_narrowed_to_none(module: str) -> None:
    assert _none_then_call_then_read(compiled.source_path(module).read_text()) == []


# The observers' channel loops and the UTM projection, compiled to C double arithmetic.  A value
# mypy types as Any (a ``zip`` of more than five iterables, a constant of an untyped package such
# as ``utm``) makes mypyc fall back to the interpreter's generic number protocol: the compiled step
# then runs slower than the pure Python (the observers did, before their loops were indexed).
ARITHMETIC_ON_DOUBLES = ("sliding___step_channels", "sto___sto_step", "geo____from_latlon", "geo____to_latlon")
GENERIC_ARITHMETIC = re.compile(r"\b(PyNumber_\w+|PyObject_RichCompare)\(")


def _c_function(source: str, name: str) -> str:
    """The body of the compiled function ``CPyDef_<name>`` in mypyc's C."""
    start = re.search(rf"\bCPyDef_{name}\([^;{{]*\)\s*\{{", source)
    assert start is not None, f"CPyDef_{name} is not in the build"
    return source[start.end():source.index("\n}\n", start.end())]


def test_the_generic_arithmetic_finder_finds_it() -> None:
    c = "PyObject *CPyDef_m___f(PyObject *a) {\n    r = PyNumber_Multiply(a, b);\n}\nstatic int g(void) {\n}\n"
    assert GENERIC_ARITHMETIC.findall(_c_function(c, "m___f")) == ["PyNumber_Multiply"]
    assert GENERIC_ARITHMETIC.findall(_c_function(c.replace("PyNumber_Multiply", "CPyFloat_Multiply"), "m___f")) == []


def _built_c_function(name: str) -> str:
    """The body of ``CPyDef_<name>`` in the build's C (mypyc's C for the group hil.native)."""
    source = REPO / "build" / "hil" / "__native_native.c"
    assert source.exists(), f"{source} is missing: make install builds it"
    return _c_function(source.read_text(), name)


@pytest.mark.parametrize("name", ARITHMETIC_ON_DOUBLES)
def test_the_hottest_arithmetic_is_compiled_on_doubles(name: str) -> None:
    assert GENERIC_ARITHMETIC.findall(_built_c_function(name)) == []


# The world's sub-step loop and the UTM projection call only compiled code and C's math.  A bound
# method kept in a local (``step = axis.step``), a function kept in a module variable
# (``_sin = math.sin``) or a math function mypyc does not know (``math.degrees``) is a generic call
# in mypyc's C: each argument boxed, the callee found at run time (docs/speed.md).
NATIVE_CALLS_ONLY = ("world___SimWorld___advance_to", "geo____from_latlon", "geo____to_latlon")
GENERIC_CALL = re.compile(r"\b(PyObject_Vectorcall\w*|PyObject_Call\w*)\(")


def test_the_generic_call_finder_finds_it() -> None:
    c = "char CPyDef_m___f(PyObject *a) {\n    r = PyObject_Vectorcall(a, args, 2, 0);\n}\n"
    assert GENERIC_CALL.findall(_c_function(c, "m___f")) == ["PyObject_Vectorcall"]
    assert GENERIC_CALL.findall(_c_function(c.replace("PyObject_Vectorcall", "CPyDef_m___g"), "m___f")) == []


@pytest.mark.parametrize("name", NATIVE_CALLS_ONLY)
def test_the_sub_steps_and_the_projection_call_natively(name: str) -> None:
    assert GENERIC_CALL.findall(_built_c_function(name)) == []


def test_the_build_removes_an_extension_left_beside_a_module_no_longer_compiled(monkeypatch: pytest.MonkeyPatch) -> None:
    import runpy

    monkeypatch.setenv(compiled.PURE_ENV, "1")  # the script sets it for itself: undone after the test
    build = runpy.run_path(str(REPO / "scripts" / "build-compiled"), run_name="build_compiled_under_test")
    stale = REPO / "drivers" / f"_no_longer_compiled{importlib.machinery.EXTENSION_SUFFIXES[0]}"
    stale.write_bytes(b"")
    try:
        removed = build["remove_stale_extensions"]()
    finally:
        stale.unlink(missing_ok=True)
    assert removed == [stale]
    assert all(compiled.extension_path(m) is not None for m in compiled.MODULES)  # the built ones stay


def test_an_extension_left_beside_a_module_no_longer_compiled_does_not_shadow_its_source() -> None:
    source = REPO / "drivers" / "_once_compiled.py"
    stale = REPO / "drivers" / f"_once_compiled{importlib.machinery.EXTENSION_SUFFIXES[0]}"
    source.write_text("VALUE = 'from the source'\n")
    stale.write_bytes(b"not an extension")  # importing it would fail
    try:
        for pure in (False, True):
            env = {k: v for k, v in os.environ.items() if k != compiled.PURE_ENV}
            if pure:
                env[compiled.PURE_ENV] = "1"
            out = subprocess.run([sys.executable, "-c", "import drivers._once_compiled as m; print(m.VALUE)"],
                                 cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
            assert out.stdout.strip() == "from the source", out.stderr
    finally:
        stale.unlink(missing_ok=True)
        source.unlink(missing_ok=True)
