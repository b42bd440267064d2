"""Strict TOML tables: a parsed table onto a typed dataclass, converted by msgspec.

msgspec does the type conversion (strictly: no string for a number, no float for an
integer, ``__post_init__`` checks included). What it does not do is refuse a key a dataclass
does not have, and say which key was meant: ``check_keys`` does that first, so that a
misspelt key is an error naming the key, its table and (through ``ConfigError``) the file,
rather than a setting silently left at its default. On a rig that moves, a default taken by
mistake is a hazard.

Used by the daemon's config (``server.daemon.config``), the device tables
(``server.devices.registry``) and the experiment scenarios (``server.experiments.scenario``).
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import re
import tomllib
import types
import typing
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import msgspec

T = TypeVar("T")


class ConfigError(ValueError):
    """A file that cannot be used; the message names the file and the key."""

    def __init__(self, file: str | os.PathLike[str], message: str) -> None:
        self.file = str(file)
        self.detail = message
        super().__init__(f"config error in {file}: {message}")


class Invalid(ValueError):
    """A table that cannot be used; the message names the key and the table (not the file)."""


def where(table: str) -> str:
    return f"in [{table}]" if table else "at the top level"


def read_toml(path: str | os.PathLike[str]) -> dict[str, Any]:
    path = Path(path)
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(path, "no such file") from None
    except OSError as e:
        raise ConfigError(path, f"cannot read: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path, f"not valid TOML: {e}") from None


def load(cls: type[T], path: str | os.PathLike[str]) -> T:
    """A settings dataclass from a TOML file; fields the file leaves out keep their defaults."""
    data = read_toml(path)
    try:
        return convert(cls, data, base=cls())
    except Invalid as e:
        raise ConfigError(path, str(e)) from None


def convert(cls: type[T], data: Mapping[str, Any], *, base: T | None = None, table: str = "") -> T:
    """A ``cls`` from the table ``data``; what it leaves out comes from ``base`` if given
    (deep: a sub-table given in part keeps ``base``'s other keys), else from the defaults.

    Raises ``Invalid`` naming the first unknown key or wrong value and its table.
    """
    check_keys(cls, data, table)
    merged = overlay(msgspec.to_builtins(base), data) if base is not None else data
    try:
        return msgspec.convert(merged, cls, strict=True)
    except msgspec.ValidationError as e:
        raise Invalid(explain(str(e), table)) from None


def overlay(under: Any, over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(under) if isinstance(under, Mapping) else {}
    for key, value in over.items():
        below = out.get(key)
        deeper = isinstance(value, Mapping) and isinstance(below, Mapping)
        out[key] = overlay(below, value) if deeper else value
    return out


def given_in(data: Mapping[str, Any], *keys: str) -> bool:
    """Whether the document itself sets the dotted key (not a default)."""
    node: Any = data
    for k in keys:
        if not isinstance(node, Mapping) or k not in node:
            return False
        node = node[k]
    return True


def fields_of(tp: Any) -> dict[str, Any] | None:
    """The field types of a dataclass (None for anything else)."""
    if not (isinstance(tp, type) and dataclasses.is_dataclass(tp)):
        return None
    hints = typing.get_type_hints(tp)
    return {f.name: hints[f.name] for f in dataclasses.fields(tp) if f.init}


def check_keys(tp: Any, data: Any, table: str) -> None:
    """Refuse a key that no field of ``tp`` (or of a dataclass inside it) has."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal and data not in args:
        # msgspec would say "invalid enum value"; the file's author wants the choices.
        key, _, parent = table.rpartition(".")[::-1]
        choices = ", ".join(repr(a) for a in args)
        raise Invalid(f"key '{key}' {where(parent)} must be one of {choices}")
    if origin in (typing.Union, types.UnionType):
        # TOML has no null: an optional table is one of the union's dataclasses, if any.
        tables = [a for a in args if fields_of(a) is not None]
        if len(tables) == 1:
            check_keys(tables[0], data, table)
        return
    fields = fields_of(tp)
    if fields is not None and isinstance(data, Mapping):
        for key, value in data.items():
            if key not in fields:
                close = difflib.get_close_matches(key, list(fields), n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                raise Invalid(f"unknown key '{key}' {where(table)}{hint}")
            check_keys(fields[key], value, f"{table}.{key}" if table else key)
    elif origin is dict and isinstance(data, Mapping) and len(args) == 2:
        for key, value in data.items():
            check_keys(args[1], value, f"{table}.{key}" if table else key)
    elif origin in (list, tuple) and isinstance(data, list) and args:
        same = origin is list or args[-1] is Ellipsis
        for i, value in enumerate(data):
            check_keys(args[0] if same else args[min(i, len(args) - 1)], value, f"{table}[{i}]")


_WORDS = {
    "int": "an integer",
    "float": "a number",
    "bool": "true or false",
    "str": "a string",
    "array": "an array",
    "object": "a table",
}
_GOT = {**_WORDS, "float": "a float", "bool": "a boolean"}
_AT = re.compile(r"^(?P<what>.*) - at `\$(?P<path>.*)`$", re.DOTALL)
_EXPECTED = re.compile(r"^Expected `(?P<want>[^`]+)`, got `(?P<got>[^`]+)`$")


def no_table(key: str, table: str, value: Any) -> Invalid:
    """The error for a value where a table belongs, in ``explain``'s words."""
    got = {bool: "a boolean", int: "an integer", float: "a float", str: "a string"}
    kind = got.get(type(value), "an array" if isinstance(value, list) else type(value).__name__)
    return Invalid(f"key '{key}' {where(table)} must be a table, not {kind}")


def explain(message: str, table: str = "") -> str:
    """msgspec's "Expected `int`, got `str` - at `$.server.port`" in the file's own terms:
    "key 'port' in [server] must be an integer, not a string"."""
    m = _AT.match(message)
    what, path = (m["what"], m["path"]) if m else (message, "")
    steps = [s for s in re.split(r"\.(?![^\[]*\])", path.lstrip(".")) if s] if path else []
    if table:
        steps = [*table.split("."), *steps]
    key = steps[-1] if steps else ""
    parent = ".".join(steps[:-1])
    e = _EXPECTED.match(what)
    if e is not None:
        # TOML has no null: an optional key is left out, so "or nothing" would mislead.
        wants = [w for w in e["want"].split(" | ") if w != "null"]
        want = " or ".join(_WORDS.get(w, f"`{w}`") for w in wants)
        got = _GOT.get(e["got"], e["got"])
        return f"key '{key}' {where(parent)} must be {want}, not {got}"
    if what.startswith("Invalid enum value"):
        return f"key '{key}' {where(parent)}: {what[0].lower()}{what[1:]}"
    missing = re.match(r"Object missing required field `(\w+)`$", what)
    if missing is not None:
        return f"missing key '{missing[1]}' {where('.'.join(steps))}"
    n = re.match(r"Expected `array` of length (\d+), got (\d+)$", what)
    if n is not None:
        return f"key '{key}' {where(parent)} must hold {n[1]} items, not {n[2]}"
    # A __post_init__ check: the message is the table's own.
    return f"[{'.'.join(steps)}]: {what}" if steps else what
