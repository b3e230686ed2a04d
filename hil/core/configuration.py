"""Strict TOML configuration loading into frozen dataclasses.

A config file is read with ``tomllib`` and mapped onto a tree of frozen
dataclasses (the schema, ``hil.core.config``).  Every key must be known, every
value must have the declared type, and every numeric field may declare a range
with ``field(metadata={"range": (lo, hi)})``; ``"unit"`` and ``"doc"`` in the metadata, where a
key's suffix or comment does not say it, go into the reference (docs/config.md,
``hil.sim.config_reference``).  A mistake raises ``ConfigError``
whose one-line message names the file and the dotted key, e.g.::

    configs/boat.toml: observers.smo.xy.phi: expected a number, got a string "abc"

A value is shown with its TOML type in words and clipped (``common.user_input.show_value``).

A config file may name a ``base`` file (relative to itself); its tables are
merged over the base's, key by key, so a field-day config only states what
differs from its base (``configs/boat.toml``, or ``configs/default.toml`` for a simulation).
A config file is read as ``common.user_input.read_user_file`` reads a user's file: a regular file
of at most ``MAX_CONFIG_BYTES``, else one line saying what it is (a directory, a pipe, a device, a
symlink loop...); a ``base`` that cannot be read is reported on the file whose ``base`` key names it.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import math
import os
import sys
import tomllib
import types
import typing
from pathlib import Path
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

from common.compiled import source_path
from common.user_input import UserFileError, clip, read_user_file, show_path, show_value, toml_text

T = TypeVar("T")

MAX_CONFIG_BYTES = 16 << 20  # a config file larger than this is refused unread (ours are kilobytes)


class ConfigError(ValueError):
    """A user error in a config file: one line, naming the file and the key."""

    def __init__(self, source: str, where: str, message: str) -> None:
        self.source = source
        self.where = where = clip(where)  # a --set item without "=" is echoed here
        self.message = message
        super().__init__(f"{source}: {where}: {message}" if where else f"{source}: {message}")


def _type_name(tp: Any) -> str:
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(tp, str(tp))


Origins = dict[str, str]  # dotted key path -> the file that set it (for error messages)


def _source_of(origins: Origins | None, where: str, fallback: str) -> str:
    """The file that set ``where`` (or its nearest table), so an error points at the right file."""
    if origins:
        path = where
        while path:
            if path in origins:
                return origins[path]
            path = path.rpartition(".")[0]
            if "[" in path:
                path = path.split("[", 1)[0]
    return fallback


def _convert(
    value: Any, tp: Any, where: str, source: str, meta: typing.Mapping[str, Any], default: Any = None,
    origins: Origins | None = None,
) -> Any:
    source = _source_of(origins, where.split("[", 1)[0], source)
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(value, options[0], where, source, meta, default, origins)
    if origin is typing.Literal:
        allowed = get_args(tp)
        if value not in allowed:
            raise ConfigError(source, where, f"expected one of {', '.join(toml_text(a) for a in allowed)}, "
                                             f"got {show_value(value)}")
        return value
    if origin is tuple:
        args = get_args(tp)
        if not isinstance(value, list):
            raise ConfigError(source, where, f"expected a list, got {show_value(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]", source, meta) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(source, where, f"expected a list of {len(args)} values, got {len(value)}")
        return tuple(_convert(v, a, f"{where}[{i}]", source, meta) for i, (v, a) in enumerate(zip(value, args)))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, where, f"expected a table, got {show_value(value)}")
        return build(tp, value, source, where, default, origins)  # type: ignore[arg-type]
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, where, f"expected a number, got {show_value(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(source, where, f"expected a finite number, got {toml_text(value)}")
    elif tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, where, f"expected an integer, got {show_value(value)}")
    elif tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, where, f"expected true or false, got {show_value(value)}")
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, where, f"expected a string, got {show_value(value)}")
    rng = meta.get("range")
    if rng is not None and isinstance(value, (int, float)):
        lo, hi = rng
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise ConfigError(source, where, f"{toml_text(value)} is outside the allowed range [{lo}, {hi}]")
    return value


def field_types(cls: type) -> dict[str, Any]:
    """Each field's type as the source writes it (``tuple[float, float]``, ``Literal[...]``).

    A class compiled by mypyc (``make install`` compiles the loop's modules, ``common.compiled``)
    keeps only erased types in its annotations (``tuple``, ``type``), so for one the annotations are
    read from its module's source and evaluated in the module's namespace, as
    ``typing.get_type_hints`` evaluates the string annotations of ``from __future__ import
    annotations``.
    """
    known = _FIELD_TYPES.get(cls)
    if known is None:
        known = _FIELD_TYPES[cls] = _read_field_types(cls)
    return known


_FIELD_TYPES: dict[type, dict[str, Any]] = {}


def _read_field_types(cls: type) -> dict[str, Any]:
    module = sys.modules[cls.__module__]
    file = getattr(module, "__file__", None) or ""
    if file.endswith(".py"):
        return get_type_hints(cls)
    source = source_path(cls.__module__)
    node = _class_nodes(source)[cls.__name__]
    namespace = dict(vars(module))
    hints: dict[str, Any] = {}
    for base in reversed(cls.__mro__[1:]):
        if dataclasses.is_dataclass(base):
            hints.update(field_types(base))
    for item in node.body:
        if isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name):
            hints[item.target.id] = eval(compile(ast.Expression(item.annotation), str(source), "eval"), namespace)
    return hints


@functools.cache
def _class_nodes(source: Path) -> dict[str, ast.ClassDef]:
    """The top-level classes of a module's source, parsed once."""
    tree = ast.parse(source.read_text(encoding="utf-8"), str(source))
    return {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}


def build(
    cls: type[T], data: dict[str, Any], source: str, where: str = "", defaults: Any = None,
    origins: Origins | None = None,
) -> T:
    """Build dataclass ``cls`` from a mapping, strictly (unknown keys and wrong types are errors).

    Keys the mapping leaves out keep the values of ``defaults`` (an instance of ``cls``), else the
    field's own default: a table that sets one key of a nested preset changes only that key.
    """
    hints = field_types(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key in data:
        if key not in fields:
            path = f"{where}.{key}" if where else key
            raise ConfigError(
                _source_of(origins, path, source), path, f"unknown key (known keys: {', '.join(sorted(fields))})"
            )
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        path = f"{where}.{name}" if where else name
        if defaults is not None:
            default = getattr(defaults, name)
        elif f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = dataclasses.MISSING
        if name in data:
            sub_default = default if dataclasses.is_dataclass(default) else None
            kwargs[name] = _convert(data[name], hints[name], path, source, f.metadata, sub_default, origins)
        elif default is dataclasses.MISSING:
            raise ConfigError(_source_of(origins, where, source), path, "missing required key")
        else:
            kwargs[name] = default
    obj = cls(**kwargs)
    validate = getattr(obj, "validate", None)
    if callable(validate):
        problem = validate()
        if problem:
            raise ConfigError(_source_of(origins, where, source), where or "(top level)", problem)
    return obj


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """Tables merged key by key; any other value in ``over`` replaces the base's."""
    merged = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def _record_origins(data: dict[str, Any], source: str, origins: Origins, prefix: str = "") -> None:
    for key, value in data.items():
        path = f"{prefix}.{key}" if prefix else key
        origins[path] = source
        if isinstance(value, dict):
            _record_origins(value, source, origins, path)


def read_toml(path: Path, origins: Origins | None = None) -> dict[str, Any]:
    """Read a TOML file, following its ``base`` chain; errors name the file.

    ``origins``, when given, is filled with the file that set each dotted key (the last one in the
    chain wins, as the merge does).
    """
    try:
        return _read_chain(path, (), origins)
    except UserFileError as exc:
        raise ConfigError(exc.path, "", exc.reason) from None


FileId = tuple[int, int]  # (st_dev, st_ino): a file however its path is spelt


def _read_chain(path: Path, seen: tuple[FileId, ...], origins: Origins | None) -> dict[str, Any]:
    """``read_toml`` of one file of the chain, ``seen`` the files that named it; ``UserFileError``
    when ``path`` itself cannot be read."""
    source = show_path(path)
    raw = read_user_file(path, MAX_CONFIG_BYTES, "config file")
    st = os.stat(path)
    here = (st.st_dev, st.st_ino)
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(source, "", "the file is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(source, "", f"not valid TOML: {exc}") from None
    base = data.pop("base", None)
    parent: dict[str, Any] = {}
    if base is not None:
        if not isinstance(base, str):
            raise ConfigError(source, "base", f"expected a file name, got {show_value(base)}")
        base_path = path.parent / base
        try:
            if _file_id(base_path) in seen + (here,):
                raise ConfigError(source, "base", f"{toml_text(base)} loops back to a file of the base chain")
            parent = _read_chain(base_path, seen + (here,), origins)
        except UserFileError as exc:
            raise ConfigError(source, "base", f"{clip(toml_text(base))} ({exc.path}): {exc.reason}") from None
    if origins is not None:
        _record_origins(data, source, origins)
    return deep_merge(parent, data) if parent else data


def _file_id(path: Path) -> FileId | None:
    """The file at ``path``, or None when it cannot be stat'ed (reading it then says why)."""
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        return None
    return st.st_dev, st.st_ino


def with_values(obj: T, values: dict[str, Any], source: str) -> T:
    """``obj`` (a tree of frozen dataclasses, e.g. a ``Config``) with the fields at the dotted keys
    of ``values`` replaced, each converted and checked exactly as in a config file (its type, its
    range, its table's ``validate``); a bad key or value raises ``ConfigError`` naming ``source``
    and the key.  ``hil sweep --set`` and the ground station's parameters use it."""
    nested: dict[str, Any] = {}
    for key, value in values.items():
        *tables, last = key.split(".")
        table = nested
        for name in tables:
            sub = table.setdefault(name, {})
            if not isinstance(sub, dict):
                raise ConfigError(source, key, f"{name} is set as a value and as a table")
            table = sub
        table[last] = value
    return build(type(obj), nested, source, defaults=obj)


def parse_value(text: str) -> Any:
    """A value typed on the command line: a TOML value (``0.5``, ``true``, ``[1, 2]``, ``"a b"``), or
    else the text itself as a string (``smo``).  Its type is checked later, against the schema."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def parse_overrides(items: list[str] | tuple[str, ...], source: str = "--set") -> dict[str, Any]:
    """``KEY=VALUE`` assignments (``hil sim --set``) as ``{dotted key: value}`` for ``with_values``;
    one without ``=`` or with an empty key raises ``ConfigError``."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key or not all(part for part in key.split(".")):
            raise ConfigError(source, item, "expected KEY=VALUE with a dotted config key, e.g. scenario.duration_s=60")
        out[key] = parse_value(value.strip())
    return out
