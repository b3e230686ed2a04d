"""Each benchmark command writes what it printed into its own section of ``docs/benchmarks.md``.

``python -m hil.bench.NAME ARGS`` runs the benchmark's ``main`` with its output copied to the
terminal and kept; when ``main`` returns 0 the section ``NAME`` of ``docs/benchmarks.md`` is
replaced by that output, headed by the command as typed, the commit (and whether the checkout had
uncommitted changes), the interpreter, the machine and the date.  The other sections are left
as they are, so the file gathers the latest run of every benchmark.  ``--section NAME`` names
another section (two runs of one benchmark, e.g. on the link and on the boat); ``--no-publish``
runs the benchmark without touching the file.  Nobody edits the file by hand.  ``--help`` shows
the benchmark's own options and then these two (``PUBLISH_HELP``), for every benchmark alike.
"""

from __future__ import annotations

import datetime as dt
import io
import os
import platform
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TextIO

REPO_ROOT = Path(__file__).resolve().parents[2]
BENCHMARKS_MD = REPO_ROOT / "docs" / "benchmarks.md"

# Section name -> title, in the order the file lists them.
SECTIONS: dict[str, str] = {
    "missions": "Missions: tracking, initial heading, observers and speed over seeds and sea states",
    "drivers": "Drivers: decode cost and share of a tick, in memory and on the wire",
    "logs": "Field logs: replay speed and memory, log size, the loop with and without recording",
    "observers": "Observers against truth and against the estimators an engineer would use instead",
    "observers-link": "Observers on the flexible link (Chapter 3)",
    "ui": "The cockpit: loop lateness with the UI, e-stop latency, UI CPU",
    "failsafes": "Failsafes: time from each fault to its action, Recovery to Safe",
    "chart": "The supervisory chart's cost against python-statemachine",
    "initial-heading": "The initial-heading leg (Fig. 4-1) over seeds",
    "actuators": "Actuator activity in Tracking",
    "actuators-unfiltered": "Actuator activity in Tracking, without the surge SMC's speed low-pass",
    "gcs": "Ground stations (MAVLink): telemetry cost, termination latency, mission upload time",
    "speed": "Speed and real time side by side: simulation, replay, log size, lateness, step costs",
    "sweep": "hil sweep: Dask against Ray (start-up, overhead per run, memory), 1000 runs, a two-worker cluster",
    "turns": "Turns the boat can make: the canonical missions on the planned path (issue 15)",
    "turns-polyline": "The canonical missions on the dissertation's polyline guidance (before the planner)",
    "turns-ss4": "The canonical missions at sea state 4",
}

HEADER = """# Benchmarks

Written by the benchmark commands themselves (`hil/bench/publish.py`): each section is the
output of its command's latest run, with the command, the commit, the interpreter and the date.
Do not edit by hand; run the command again (`make bench`, `make bench-drivers`, ...).
Accuracy figures are deterministic for a commit; speeds and latencies depend on the machine and
its load at the time.
"""

PUBLISH_HELP = """
publishing (hil/bench/publish.py, the same for every benchmark):
  --section NAME  write the output into section NAME of docs/benchmarks.md (default: {name})
  --no-publish    run without touching docs/benchmarks.md
A run that exits 0 without --no-publish replaces its section of docs/benchmarks.md."""

_SECTION = re.compile(r"<!-- section: (?P<name>[\w-]+) -->\n.*?<!-- end: (?P=name) -->\n", re.S)


class _Tee(io.TextIOBase):
    """A text stream that writes to ``out`` and keeps a copy."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.kept = io.StringIO()

    def write(self, s: str) -> int:
        self.out.write(s)
        self.kept.write(s)
        return len(s)

    def flush(self) -> None:
        self.out.flush()


def _git(*args: str) -> str:
    try:
        done = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return ""
    return done.stdout.strip() if done.returncode == 0 else ""


def provenance(command: str, now: dt.datetime | None = None) -> str:
    """The lines that head a section: command, commit, interpreter, machine, date."""
    commit = _git("rev-parse", "--short=12", "HEAD") or "unknown (not a git checkout)"
    if _git("status", "--porcelain", "--untracked-files=no"):
        commit += " with uncommitted changes"
    now = now or dt.datetime.now(dt.timezone.utc)
    exe = os.path.realpath(sys.executable)
    return (
        f"- command: `{command}`\n"
        f"- commit: {commit}\n"
        f"- interpreter: Python {platform.python_version()} ({platform.python_implementation()}, {exe})\n"
        f"- machine: {platform.system()} {platform.machine()}, {os.cpu_count()} CPUs\n"
        f"- date: {now.strftime('%Y-%m-%d %H:%M UTC')}\n"
    )


def render_section(name: str, command: str, output: str, now: dt.datetime | None = None) -> str:
    title = SECTIONS.get(name, name)
    body = output.rstrip("\n").replace("```", "'''")
    return (
        f"<!-- section: {name} -->\n## {title}\n\n{provenance(command, now)}\n"
        f"```text\n{body}\n```\n<!-- end: {name} -->\n"
    )


def update_document(text: str, name: str, section: str) -> str:
    """``text`` (the file, or "" when new) with section ``name`` replaced by ``section``."""
    found = {m.group("name"): m.group(0) for m in _SECTION.finditer(text)}
    found[name] = section
    order = [n for n in SECTIONS if n in found] + sorted(n for n in found if n not in SECTIONS)
    return HEADER + "\n" + "\n".join(found[n] for n in order)


def publish(name: str, command: str, output: str, path: Path | None = None) -> None:
    path = path or BENCHMARKS_MD
    old = path.read_text(encoding="utf-8") if path.exists() else ""
    new = update_document(old, name, render_section(name, command, output))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".md.tmp")
    tmp.write_text(new, encoding="utf-8")
    os.replace(tmp, path)


def run_published(name: str, main: Callable[[list[str] | None], int], argv: list[str] | None = None) -> int:
    """Run a benchmark's ``main`` and publish its output as section ``name`` when it succeeds."""
    args = list(sys.argv[1:] if argv is None else argv)
    keep = "--no-publish" not in args
    args = [a for a in args if a != "--no-publish"]
    typed = list(args)
    section = name
    if "--section" in args:
        i = args.index("--section")
        if i + 1 >= len(args):
            print("hil.bench: --section needs a name", file=sys.stderr)
            return 2
        section = args[i + 1]
        del args[i : i + 2]
    if "-h" in args or "--help" in args:
        try:
            rc = main(args)
        except SystemExit as exc:  # argparse has printed the benchmark's own options
            rc = exc.code if isinstance(exc.code, int) else 0
        print(PUBLISH_HELP.format(name=section))
        return rc
    if not keep:
        return main(args)
    tee = _Tee(sys.stdout)
    real_stdout, sys.stdout = sys.stdout, tee
    try:
        rc = main(args)
    finally:
        sys.stdout = real_stdout
    if rc == 0:
        module = f"hil.bench.{name.replace('-', '_')}"
        command = " ".join(["python -m", module, *typed])
        try:
            publish(section, command, tee.kept.getvalue())
        except OSError as exc:
            print(f"hil.bench: could not write {BENCHMARKS_MD}: {exc}", file=sys.stderr)
            return 1
        print(f"hil.bench: section '{section}' of {BENCHMARKS_MD.relative_to(REPO_ROOT)} written", file=sys.stderr)
    return rc
