"""The packages type-check: mypy (the project's ``[tool.mypy]`` settings) finds no error in them.

mypyc compiles the loop's modules from the same annotations (``common.compiled``), and a name
that holds two types in one function, a ``str | None`` added to a ``str`` or a config of the
wrong class are each a bug mypy names before a user meets it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from common.compiled import PACKAGES

REPO = Path(__file__).resolve().parents[1]


def test_the_packages_type_check(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "mypy_cache"), *PACKAGES],
        cwd=REPO, capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    assert "Success: no issues found" in done.stdout
