"""A document the code writes (``docs/supervisor_chart.md``, ``docs/config.md``): the command line
that writes it, or checks that the committed file is what the code renders now (``--check``, exit
1 when not: what the tests run, so the document cannot drift from the code)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path


def check(path: Path, render: Callable[[], str], regenerate: str, stale: str) -> str | None:
    """None if ``path`` holds what ``render()`` gives now, else the reason it does not (``stale``:
    what it is out of date with)."""
    if not path.exists():
        return f"{path} does not exist; generate it with `{regenerate}`"
    if path.read_text(encoding="utf-8") != render():
        return f"{path} is out of date with {stale}; regenerate it with `{regenerate}` and commit it"
    return None


def main(argv: list[str] | None, *, path: Path, render: Callable[[], str], regenerate: str, stale: str,
         description: str) -> int:
    """``[--check] [--output FILE]``: write the document, or check it (0 up to date, 1 not)."""
    ap = argparse.ArgumentParser(prog=regenerate, description=description)
    ap.add_argument("--check", action="store_true", help="exit 1 if the committed document is out of date")
    ap.add_argument("--output", type=Path, default=path, help=f"the document (default {path})")
    args = ap.parse_args(argv)
    if args.check:
        problem = check(args.output, render, regenerate, stale)
        if problem:
            print(problem, file=sys.stderr)
            return 1
        print(f"{args.output} is up to date")
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(render(), encoding="utf-8")
    print(f"wrote {args.output}")
    return 0
