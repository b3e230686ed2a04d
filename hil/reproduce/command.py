"""``hil reproduce [chapter2|chapter3|chapter4|all] -o DIR``: the dissertation's figures and claims
from the project's own runs, in one report.

Each chapter is a module of ``CHAPTERS`` with ``reproduce(out_dir: Path, ...) -> ChapterResult``;
it writes its PNGs into ``DIR/<chapter>/``.  This command writes ``DIR/index.html`` (per chapter:
its notes, its claims table and its figures) and ``DIR/claims.json`` (every claim row, the fields
of ``hil.reproduce.claims.Claim``).  A chapter whose module is not in the project yet is named in
one line of the report (and on stderr), not a traceback.  Adding a chapter is one line in
``CHAPTERS``.

Before computing anything the command checks that it can write DIR, DIR/<chapter>/,
DIR/claims.json and DIR/index.html (``preflight``).  Exit codes (also in ``--help``):
0 written; 2 the output cannot be written (one line naming the path and what is wrong);
130 interrupted (Ctrl+C).  ``claims.json`` is ``{"command", "quick", "claims": [rows]}``.
"""

from __future__ import annotations

import argparse
import html
import importlib
import importlib.util
import inspect
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from hil.reproduce.claims import ChapterResult, Claim

CHAPTERS: dict[str, str] = {
    "chapter2": "hil.reproduce.chapter2",
    "chapter3": "hil.reproduce.chapter3",
    "chapter4": "hil.reproduce.chapter4",
}
EXIT_OK, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 2, 130
REPORT_FILES = ("claims.json", "index.html")
EPILOG = (
    "exit codes: 0 written; 2 DIR, DIR/<chapter>/, DIR/claims.json or DIR/index.html cannot be "
    "written (checked before computing); 130 interrupted (Ctrl+C: DIR may then hold a part of the "
    "figures beside an older report)"
)
_STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:auto}"
    "table{border-collapse:collapse;font-size:13px}"
    "td,th{border:1px solid #ccc;padding:3px 6px;vertical-align:top}"
    "tr.reproduced td:nth-child(6){background:#dfd}"
    "tr.not-reproduced td:nth-child(6){background:#fdd}"
    "tr.not-comparable td:nth-child(6){background:#eee}"
    "figure{display:inline-block;margin:6px;width:560px}img{width:100%}"
)


@dataclass(frozen=True)
class ChapterOutcome:
    name: str
    result: ChapterResult | None  # None: the chapter's module is not in the project yet
    missing: str = ""


def run_chapters(names: list[str], out_dir: Path, quick: bool = False) -> list[ChapterOutcome]:
    """Import each chapter lazily and run it into ``out_dir / name``."""
    outcomes = []
    for name in names:
        module_name = CHAPTERS[name]
        if importlib.util.find_spec(module_name) is None:
            outcomes.append(
                ChapterOutcome(name, None, f"{name}: not in the project yet ({module_name} does not exist)")
            )
            continue
        module = importlib.import_module(module_name)
        kwargs = {"quick": quick} if "quick" in inspect.signature(module.reproduce).parameters else {}
        outcomes.append(ChapterOutcome(name, module.reproduce(out_dir / name, **kwargs)))
    return outcomes


def claims_json(outcomes: list[ChapterOutcome], command: str = "", quick: bool = False) -> dict[str, object]:
    """``DIR/claims.json``: the command, whether it ran ``--quick`` (Chapter 3's ch3.exp.* rows
    depend on it) and every claim row."""
    return {
        "command": command,
        "quick": quick,
        "claims": [c.to_json() for o in outcomes if o.result for c in o.result.claims],
    }


class OutputError(Exception):
    """The output cannot be written: the message names the path and what is wrong."""


def _probe(folder: Path) -> None:
    """Raise OSError unless a file can be created (and removed) in ``folder``."""
    with tempfile.TemporaryFile(dir=folder):
        pass


def preflight(out_dir: Path, names: list[str]) -> None:
    """Make ``out_dir`` and check that the command can write into it, into each ``out_dir/<name>``
    and over ``claims.json`` and ``index.html``; raise ``OutputError`` with one line if not."""

    def why(path: Path, exc: OSError) -> OutputError:
        return OutputError(f"{path}: {exc.strerror or exc}")

    if out_dir.exists() and not out_dir.is_dir():
        raise OutputError(f"{out_dir}: not a directory")
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise why(out_dir, exc) from None
    def writable(d: Path) -> None:
        try:
            _probe(d)
        except OSError as exc:
            raise OutputError(f"{d}: cannot write into it ({exc.strerror or exc})") from None

    writable(out_dir)
    for name in names:
        sub = out_dir / name
        if sub.exists() and not sub.is_dir():
            raise OutputError(f"{sub}: not a directory (a file is in the way of the chapter's figures)")
        if sub.is_dir():
            writable(sub)
    for name in REPORT_FILES:
        path = out_dir / name
        if path.is_dir():
            raise OutputError(f"{path}: is a directory (the report writes a file there)")
        if path.exists() and not os.access(path, os.W_OK):
            raise OutputError(f"{path}: not writable")


def _cell(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return "" if value is None else str(value)


def _claims_table(claims: list[Claim]) -> list[str]:
    e = html.escape
    rows = [
        (
            "<table><tr><th>id</th><th>claim</th><th>section and figure</th><th>dissertation</th>"
            "<th>project</th><th>status</th><th>reason</th></tr>"
        )
    ]
    for c in claims:
        rows.append(
            "<tr "
            f'class="{e(c.status.replace(" ", "-"))}"><td><code>{e(c.id)}</code></td><td>{e(c.claim)}</td>'
            f"<td>{e(c.figure)}</td><td>{e(_cell(c.dissertation))}</td><td>{e(_cell(c.project))}</td>"
            f"<td>{e(c.status)}</td><td>{e(c.reason)}</td></tr>"
        )
    rows.append("</table>")
    return rows


def write_report(outcomes: list[ChapterOutcome], out_dir: Path, elapsed_s: float, command: str) -> None:
    e = html.escape
    claims = [c for o in outcomes if o.result for c in o.result.claims]
    counts = {
        s: sum(c.status == s for c in claims) for s in ("reproduced", "not reproduced", "not comparable")
    }
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>hil reproduce</title><style>{_STYLE}</style></head><body>",
        "<h1>The dissertation reproduced</h1>",
        "<p>Mastory, C. G., <i>Non-linear robust observers for systems with non-collocated sensors and "
        "actuators</i>, PhD dissertation, Wayne State University, 2014.  "
        f"<code>{e(command)}</code>: "
        f"{elapsed_s:.1f} s.  {len(claims)} claims: "
        + ", ".join(f"{n} {s}" for s, n in counts.items())
        + '.  <a href="claims.json">claims.json</a></p>',
    ]
    for o in outcomes:
        parts.append(f"<h2>{e(o.name)}</h2>")
        if o.result is None:
            parts.append(f"<p>{e(o.missing)}</p>")
            continue
        parts.append(f"<p>{o.result.elapsed_s:.1f} s.</p><ul>")
        parts += [f"<li>{e(n)}</li>" for n in o.result.notes]
        parts.append("</ul>")
        parts += _claims_table(o.result.claims)
        for f in o.result.figures:
            parts.append(
                f'<figure><img src="{e(o.name)}/{e(f.path)}" alt="{e(f.figure)}">'
                f"<figcaption>{e(f.figure)}: {e(f.caption)}</figcaption></figure>"
            )
    parts.append("</body></html>")
    (out_dir / "index.html").write_text("\n".join(parts) + "\n", encoding="utf-8")


def _output_dir(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty DIR (it would write into the current folder)")
    return Path(text)


def configure_parser(p: argparse.ArgumentParser) -> None:
    p.epilog = EPILOG
    p.add_argument("chapter", choices=[*CHAPTERS, "all"], help="which chapter (or all)")
    p.add_argument(
        "-o",
        "--output",
        type=_output_dir,
        required=True,
        metavar="DIR",
        help="write index.html, claims.json and the figures into DIR (created if needed; not empty)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="coarse maps and, for chapter3, shorter ch3.exp.* runs: Chapter 2's claims are the same, "
        "Chapter 3's ch3.exp.* values change (their statuses do not); claims.json records it",
    )


def run(args: argparse.Namespace) -> int:
    """The ``reproduce`` subcommand: 0 written; 2 the output cannot be written (checked before
    computing, and any OSError while writing); 130 interrupted."""
    names = list(CHAPTERS) if args.chapter == "all" else [args.chapter]
    if not str(args.output).strip():
        print("hil reproduce: an empty DIR", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        preflight(args.output, names)
        start = time.perf_counter()
        outcomes = run_chapters(names, args.output, quick=args.quick)
        elapsed = time.perf_counter() - start
        command = "hil reproduce " + args.chapter + (" --quick" if args.quick else "")
        rows = claims_json(outcomes, command, bool(args.quick))
        (args.output / "claims.json").write_text(json.dumps(rows, indent=1, allow_nan=False) + "\n", encoding="utf-8")
        write_report(outcomes, args.output, elapsed, command)
    except OutputError as exc:
        print(f"hil reproduce: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        where = exc.filename if exc.filename is not None else args.output
        print(f"hil reproduce: {where}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"hil reproduce: interrupted ({args.output} may hold a part of the figures)", file=sys.stderr)
        return EXIT_INTERRUPTED
    for o in outcomes:
        if o.result is None:
            print(f"hil reproduce: {o.missing}", file=sys.stderr)
    n = sum(len(o.result.claims) for o in outcomes if o.result)
    print(f"hil reproduce: {n} claims, index.html and claims.json in {args.output} ({elapsed:.1f} s)")
    return EXIT_OK
