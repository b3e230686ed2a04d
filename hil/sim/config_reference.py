"""The configuration reference, docs/config.md, generated from the config schema itself.

Every field of the boat's config (``hil.core.config.Config``) and of the simulation's
(``hil.sim.config.SimConfig``: ``[sim]``, ``[disturbances]``, ``[scenario]``), one table per TOML
table, with its key, type, default, the value the shipped configs give it when that differs,
unit, range and description.  Where each comes from:

* type and default: the dataclass field (``hil.core.configuration.field_types``, the default
  instance);
* range: ``field(metadata={"range": (lo, hi)})``, the range ``hil.core.configuration`` enforces;
* unit: ``metadata["unit"]``, else the key's suffix (``_s`` s, ``_deg_s`` deg/s, ``_mps`` m/s ...);
* description: ``metadata["doc"]``, else the key's comment in configs/boat.toml or
  configs/default.toml, else the comment beside (or just above) the field in its module.

``python -m hil.sim.config_reference`` writes docs/config.md; ``--check`` exits 1 when the
committed file is not what the schema renders to now (``tests/test_config_reference.py`` runs it),
as ``python -m supervisor.diagram`` does for the chart.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import io
import tokenize
import types
import typing
from pathlib import Path
from typing import Any

from common import generated_doc
from common.compiled import source_path
from hil.core.config import BOAT_CONFIG, DEFAULT_CONFIG, REPO_ROOT, SIMULATOR_SECTIONS, Config, load_config
from hil.core.configuration import _class_nodes, field_types
from hil.sim.config import SimConfig
from hil.sim.config import load_config as load_sim

DOC_PATH = REPO_ROOT / "docs" / "config.md"
REGENERATE = "python -m hil.sim.config_reference"
STALE = "the config schema"

# Key suffix -> unit, longest first (a key is matched by the first suffix it ends with).
SUFFIX_UNITS = (
    ("_deg_per_pulse", "deg/pulse"), ("_nm_s_per_rad", "N m s/rad"), ("_nm_per_rad", "N m/rad"),
    ("_kg_m2", "kg m²"), ("_v_per_s", "V/s"), ("_deg_s2", "deg/s²"), ("_deg_s", "deg/s"),
    ("_rad_s", "rad/s"), ("_mps2", "m/s²"), ("_mps", "m/s"), ("_per_s2", "1/s²"), ("_per_s", "1/s"),
    ("_per_m", "1/m"), ("_volts", "V"), ("_hz", "Hz"), ("_m2", "m²"), ("_kg", "kg"), ("_nm", "N m"),
    ("_n", "N"), ("_deg", "deg"), ("_m", "m"), ("_s", "s"),
)


def unit_of(name: str, meta: typing.Mapping[str, Any]) -> str:
    if "unit" in meta:
        return str(meta["unit"])
    return next((unit for suffix, unit in SUFFIX_UNITS if name.endswith(suffix)), "")


def type_name(tp: Any) -> str:
    """The type as a config file writes it: number, integer, `"a"` \\| `"b"`, list of ..."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        return type_name(next(a for a in args if a is not type(None))) + ", or unset"
    if origin is typing.Literal:
        return " \\| ".join(f"`{toml_value(a)}`" for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {type_name(args[0])}"
        return "[" + ", ".join(type_name(a) for a in args) + "]"
    return {float: "number", int: "integer", bool: "boolean", str: "string"}.get(tp, str(tp))


def toml_value(value: Any) -> str:
    if value is None:
        return "unset"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return repr(value)


@functools.cache
def toml_comments(path: Path) -> dict[str, str]:
    """Dotted key (or table) -> its trailing comment in a shipped config; an indented comment-only
    line continues the comment above it."""
    out: dict[str, str] = {}
    table, last = "", ""
    for line in path.read_text(encoding="utf-8").splitlines():
        code, _, comment = line.partition("#")
        code, comment = code.strip(), comment.strip()
        if not code:
            if comment and line[:1].isspace() and last:
                out[last] += " " + comment
            else:
                last = ""
            continue
        if code.startswith("["):
            table = last = code.strip("[]")
        elif "=" in code:
            key = code.split("=", 1)[0].strip()
            last = f"{table}.{key}" if table else key
        else:
            continue
        if comment:
            out[last] = comment
        else:
            last = ""
    return out


@functools.cache
def class_docstring(cls: type) -> str:
    """The class's docstring as its source has it (a compiled class may not carry ``__doc__``, and a
    dataclass without one gets a generated signature there): the same reference either way."""
    return ast.get_docstring(_class_nodes(source_path(cls.__module__))[cls.__name__]) or ""


def source_comments(cls: type) -> dict[str, str]:
    """Field name -> the comment on its line in the class's source, else the comment lines just above it."""
    out: dict[str, str] = {}
    for base in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(base):
            continue
        path = source_path(base.__module__)
        lines = path.read_text(encoding="utf-8").splitlines()
        comments = {tok.start[0]: tok.string.lstrip("# ").strip()
                    for tok in tokenize.generate_tokens(io.StringIO("\n".join(lines) + "\n").readline)
                    if tok.type == tokenize.COMMENT}
        for item in _class_nodes(path)[base.__name__].body:
            if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
                above: list[str] = []
                row = item.lineno - 1  # the lines above the field that are comments only
                while row in comments and lines[row - 1].lstrip().startswith("#"):
                    above.insert(0, comments[row])
                    row -= 1
                text = comments.get(item.end_lineno or item.lineno) or " ".join(above)
                if text:
                    out[item.target.id] = text
    return out


def _number(value: float | None) -> str:
    if value is None:
        return ""
    return str(int(value)) if float(value).is_integer() and abs(value) < 1e18 else f"{value:g}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def _get(obj: Any, key: str) -> Any:
    for name in key.split("."):
        obj = getattr(obj, name)
    return obj


def tables(obj: Any, key: str = "") -> typing.Iterator[tuple[str, Any]]:
    """(dotted table key, dataclass instance) for ``obj`` and every table below it, in schema order."""
    yield key, obj
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from tables(value, f"{key}.{f.name}" if key else f.name)


def render_table(key: str, obj: Any, shipped: dict[str, Any], comments: dict[str, str]) -> list[str]:
    cls: type = type(obj)
    leaves = [f for f in dataclasses.fields(obj) if not dataclasses.is_dataclass(getattr(obj, f.name))]
    if not leaves:
        return []
    doc = class_docstring(cls)
    doc = " ".join(doc.strip().split("\n\n")[0].split())
    lines = [f"### `[{key}]`", "", f"`{cls.__module__}.{cls.__name__}`" + (f": {doc}" if doc else "")]
    if comments.get(key):
        lines += ["", f"In the shipped config: {comments[key]}"]
    lines += ["", "| Key | Type | Default | Shipped | Unit | Range | Description |", "|---|---|---|---|---|---|---|"]
    hints, notes = field_types(cls), source_comments(cls)
    for f in leaves:
        full = f"{key}.{f.name}"
        default = getattr(obj, f.name)
        ships, before = [], default
        for where, cfg in shipped.items():  # each file's value where it differs from what it starts from
            value = _get(cfg, full)
            if value != before:
                ships.append(f"{where}: `{toml_value(value)}`")
            before = value
        lo, hi = f.metadata.get("range", (None, None))
        rng = "" if lo is None and hi is None else f"{_number(lo)} – {_number(hi)}"
        text = f.metadata.get("doc") or comments.get(full) or notes.get(f.name, "")
        lines.append("| " + " | ".join([f"`{f.name}`", type_name(hints[f.name]), f"`{toml_value(default)}`",
                                          "; ".join(ships), unit_of(f.name, f.metadata), rng, _cell(text)]) + " |")
    return lines + [""]


def render() -> str:
    """docs/config.md as the schema and the shipped configs are now."""
    schema, boat_cfg, sim_cfg = SimConfig(), load_config(BOAT_CONFIG, Config), load_sim(DEFAULT_CONFIG)
    comments = {**toml_comments(DEFAULT_CONFIG), **toml_comments(BOAT_CONFIG)}
    out = [
        "# Configuration reference",
        "",
        f"Generated by `{REGENERATE}` from the config schema (`hil.core.config.Config`, "
        "`hil.sim.config.SimConfig`) and the shipped configs; do not edit by hand "
        f"(`{REGENERATE} --check` says whether it is current; `tests/test_config_reference.py` runs it).",
        "",
        "Every key a config file may set.  A file states only what differs from the defaults (or from its "
        "`base` file, e.g. `base = \"boat.toml\"`); unknown keys, wrong types and values outside *Range* are "
        "refused with one line naming the file and the key (`hil/core/configuration.py`).  `hil sim --set "
        "KEY=VALUE` and `hil sweep --set` take the same dotted keys.",
        "",
        "* **Default**: the schema's, what a key left out gets.  **Shipped**: the value configs/boat.toml "
        "(the boat, `hil run`) or configs/default.toml (the simulation, `hil sim`: boat.toml plus the "
        "simulator's sections) gives it, where that differs from the default.",
        "* **Unit**: the field's `unit` metadata, else read from the key's suffix (`_s`, `_deg_s`, `_mps` ...); "
        "blank: dimensionless, or see the description.  **Range**: enforced on load (`metadata={\"range\": ...}`).",
        "* **Description**: the field's `doc` metadata, else its comment in the shipped config, else the comment "
        "beside it in its module; blank where there is none: the class named under the heading documents it.",
        "* *unset*: a key left out (TOML has no null): the default applies.",
        "",
        "## The boat: `hil.core.config.Config` (configs/boat.toml)",
        "",
    ]
    for section in (f.name for f in dataclasses.fields(Config)):
        for key, obj in tables(getattr(schema, section), section):
            out += render_table(key, obj, {"boat.toml": boat_cfg, "default.toml": sim_cfg}, comments)
    out += ["## The simulation: `hil.sim.config.SimConfig` (configs/default.toml)", "",
            "`hil run` ignores these sections (but still checks them); configs/boat.toml has none.", ""]
    for section in SIMULATOR_SECTIONS:
        for key, obj in tables(getattr(schema, section), section):
            out += render_table(key, obj, {"default.toml": sim_cfg}, comments)
    return "\n".join(out).rstrip("\n") + "\n"


def check(path: Path = DOC_PATH) -> str | None:
    """None if ``path`` holds what ``render()`` renders now, else the reason it does not."""
    return generated_doc.check(path, render, REGENERATE, STALE)


def main(argv: list[str] | None = None) -> int:
    return generated_doc.main(argv, path=DOC_PATH, render=render, regenerate=REGENERATE, stale=STALE,
                              description="Write (or check) docs/config.md, the configuration reference.")


if __name__ == "__main__":
    raise SystemExit(main())
