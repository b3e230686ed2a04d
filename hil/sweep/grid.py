"""The rows of a sweep: the cross product of missions, seeds, sea states and ``--set`` values.

Everything the user typed is checked here, before a single run starts: a bad ``--set`` key or value
(``hil.core.configuration.with_values``, exactly as in a config file), a mission that does not load,
a seed range that is not one.  A bad input raises ``GridError`` (one line, exit 2).

A row's ``key`` is a hash of the code version (``code_version``: the project's Python sources),
the config's content (the resolved config with the overrides applied), the mission's content,
the seed and the sea state: a rerun into the same directory skips every row whose key is there.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import re
import shlex
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any, Final

from hil.core.config import DEFAULT_MISSION, ConfigError
from hil.core.configuration import parse_value, with_values
from hil.sim.config import SEED_RANGE, SimConfig, load_config
from supervisor.mission import MissionError, parse_plan, read_plan_text

REPO_ROOT = Path(__file__).resolve().parents[2]
CODE_PACKAGES = ("hil", "supervisor", "observers", "common", "drivers")
MAX_ROWS = 1_000_000  # a sweep plans at most this many runs (a row is ~1 kB before it runs; a run, minutes)


class GridError(ValueError):
    """Bad sweep input: one line for the command line."""


@dataclass(frozen=True)
class MissionFile:
    path: str  # as given (or as generated), for the reproduction command
    text: str
    sha: str
    generator: str = ""  # a generated mission's ``hil missions generate`` command, which writes ``path``

    @property
    def name(self) -> str:
        return Path(self.path).stem


@dataclass(frozen=True)
class Row:
    """One run of the sweep."""

    mission: MissionFile
    seed: int
    sea_state: int
    overrides: tuple[tuple[str, str], ...]  # (dotted key, value as typed), in the order given
    config: SimConfig = field(repr=False)
    config_path: str | None
    config_sha: str
    code_version: str

    @property
    def key(self) -> str:
        text = "\n".join([self.code_version, self.config_sha, self.mission.sha, str(self.seed), str(self.sea_state)])
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def command(self) -> str:
        """The ``hil sim`` command that reproduces this row."""
        argv = ["hil", "sim", "--headless"]
        if self.config_path is not None:
            argv += ["--config", self.config_path]
        argv += ["--mission", self.mission.path, "--seed", str(self.seed), "--sea-state", str(self.sea_state)]
        for k, v in self.overrides:
            argv += ["--set", f"{k}={v}"]
        return " ".join(shlex.quote(a) for a in [*argv, "--no-log"])

    def identity(self) -> dict[str, Any]:
        """The row's columns that say what was run."""
        out: dict[str, Any] = {"key": self.key, "mission": self.mission.name, "mission_path": self.mission.path,
                               "mission_sha": self.mission.sha[:16], "seed": self.seed, "sea_state": self.sea_state}
        for k, v in self.overrides:  # the value itself where it is a scalar (heat maps), else as typed
            value = parse_value(v)
            out[f"set.{k}"] = value if isinstance(value, (int, float, bool, str)) else v
        out.update(config_sha=self.config_sha[:16], code_version=self.code_version, command=self.command(),
                   mission_command=self.mission.generator)
        return out


def reproduction(row: dict[str, Any]) -> str:
    """The shell line that reproduces a table row: its ``hil sim`` command, after the ``hil missions
    generate`` command that writes its mission where the sweep generated it."""
    generator = row.get("mission_command") or ""
    return f"{generator} && {row['command']}" if generator else str(row["command"])


@lru_cache(maxsize=1)
def code_version() -> str:
    """A hash of every Python source of the project (committed or not): the code a run ran."""
    h = hashlib.sha256()
    for pkg in CODE_PACKAGES:
        for path in sorted((REPO_ROOT / pkg).rglob("*.py")):
            h.update(str(path.relative_to(REPO_ROOT)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:12]


def parse_seeds(text: str) -> list[int]:
    """``A-B`` (inclusive), ``N``, or ``A,B,C``; at most ``MAX_ROWS`` seeds (counted before the list is built)."""
    ranges: list[range] = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?", part)
        if not m:
            raise GridError(f"--seeds: expected A-B, N or A,B,C of whole numbers from 0, got {text!r}")
        a, b = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        ranges.append(seed_range("--seeds", part.strip(), a, b))
    check_rows("--seeds", sum(len(r) for r in ranges))
    return list(dict.fromkeys(seed for r in ranges for seed in r))


def seed_range(option: str, text: str, first: int, last: int) -> range:
    """Seeds ``first``..``last`` as typed in ``text``: refused (one line naming ``option``) when empty or
    above the largest seed; the one rule of ``--seeds`` and ``--generate KIND:A-B``."""
    if last < first:
        raise GridError(f"{option}: {text!r} is an empty range")
    if last > SEED_RANGE[1]:
        raise GridError(f"{option}: {last} is above the largest seed, {SEED_RANGE[1]}")
    return range(first, last + 1)


def check_rows(what: str, count: int) -> None:
    """Refuse a sweep of more than ``MAX_ROWS`` rows before any of them is built."""
    if count > MAX_ROWS:
        raise GridError(f"{what}: the sweep would plan {count} runs, more than the {MAX_ROWS} a sweep may "
                        "(split it into several sweeps)")


def split_values(text: str) -> list[str]:
    """``V1,V2,...`` split on the commas outside brackets and quotes (``[1, 2],[3, 4]`` is two)."""
    out, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


SWEPT_BY_OPTION: Final = {"scenario.seed": "--seeds", "scenario.sea_state": "--sea-states"}
"""Config keys a row takes from its own columns: a ``--set`` of them would change nothing a run does."""


def parse_sets(items: list[str]) -> list[tuple[str, list[str]]]:
    """``KEY=V1,V2,...`` -> [(key, [values as typed])]."""
    out: list[tuple[str, list[str]]] = []
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        if not sep or not key or not all(key.split(".")):
            raise GridError(f"--set: expected KEY=V1,V2,... with a dotted config key, got {item!r}")
        vals = split_values(values)
        if any(v == "" for v in vals):
            raise GridError(f"--set: {key}: an empty value in {values!r}")
        if key in (k for k, _ in out):
            raise GridError(f"--set: {key} is given twice")
        if key in SWEPT_BY_OPTION:
            raise GridError(f"--set: {key} is swept with {SWEPT_BY_OPTION[key]}, not --set")
        out.append((key, vals))
    return out


def load_missions(paths: list[Path]) -> list[MissionFile]:
    """Every ``.plan`` named (a directory: its ``*.plan`` files, sorted), each checked with ``parse_plan``."""
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(p.glob("*.plan"))
            if not found:
                raise GridError(f"--missions: {p}: no .plan files in this directory")
            files.extend(found)
        else:
            files.append(p)
    out = []
    for f in dict.fromkeys(files):
        try:
            text = read_plan_text(f)
            parse_plan(text, str(f))
        except MissionError as exc:
            raise GridError(f"--missions: {exc}") from None
        out.append(MissionFile(str(f), text, hashlib.sha256(text.encode()).hexdigest()))
    return out


def config_sha(cfg: SimConfig) -> str:
    """The config's content: its resolved fields (after the base chain and the overrides)."""
    return hashlib.sha256(repr(cfg).encode()).hexdigest()


def build_rows(config_path: Path | None, missions: list[MissionFile], seeds: list[int],
               sea_states: list[int] | None, sets: list[tuple[str, list[str]]]) -> list[Row]:
    """The cross product, every override combination validated as the config file is."""
    try:
        base = load_config(config_path)
    except ConfigError as exc:
        raise GridError(str(exc)) from None
    seas = sea_states if sea_states else [base.scenario.sea_state]
    for s in seas:
        if not 0 <= s <= 4:
            raise GridError(f"--sea-states: {s} is not a sea state 0..4")
    if not missions:
        missions = load_missions([DEFAULT_MISSION])
    n_combos = math.prod(len(vals) for _, vals in sets)
    check_rows(f"{len(missions)} missions x {n_combos} --set combinations x {len(seas)} sea states x "
               f"{len(seeds)} seeds", len(missions) * n_combos * len(seas) * len(seeds))
    combos = list(itertools.product(*[[(k, v) for v in vals] for k, vals in sets])) or [()]
    configs: list[tuple[tuple[tuple[str, str], ...], SimConfig, str]] = []
    for combo in combos:
        try:
            cfg = with_values(base, {k: parse_value(v) for k, v in combo}, "--set") if combo else base
        except ConfigError as exc:
            raise GridError(str(exc)) from None
        configs.append((tuple(combo), cfg, config_sha(cfg)))
    version = code_version()
    cfg_text = str(config_path) if config_path is not None else None
    return [Row(m, seed, sea, combo, cfg, cfg_text, sha, version)
            for m in missions for (combo, cfg, sha) in configs for sea in seas for seed in seeds]
