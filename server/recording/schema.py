"""JSON schemas (the ``jsonschema`` encoding Foxglove reads) derived from message dataclasses."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any

_SCALARS: dict[Any, dict[str, Any]] = {
    str: {"type": "string"},
    int: {"type": "integer"},
    float: {"type": "number"},
    bool: {"type": "boolean"},
    # JSON has no bytes: Foxglove expects base64 text.
    bytes: {"type": "string", "contentEncoding": "base64"},
    Any: {},
}


def json_schema(cls: type, title: str | None = None) -> dict[str, Any]:
    """The schema of a dataclass's ``dataclasses.asdict`` as ``messages.encode`` writes it."""
    schema = _object(cls)
    schema["title"] = title or cls.__name__
    if cls.__doc__:
        schema["description"] = cls.__doc__.strip()
    return schema


def _object(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)
    return {
        "type": "object",
        "properties": {f.name: _of(hints[f.name]) for f in fields},
        "required": [f.name for f in fields],
    }


def _of(tp: Any) -> dict[str, Any]:
    if tp in _SCALARS:
        return dict(_SCALARS[tp])
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        return _object(tp)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        options = [a for a in args if a is not type(None)]
        nullable = len(options) < len(args)
        inner = _of(options[0]) if len(options) == 1 else {"anyOf": [_of(a) for a in options]}
        if not nullable:
            return inner
        if set(inner) == {"type"}:
            return {"type": [inner["type"], "null"]}
        return {"anyOf": [inner, {"type": "null"}]}
    if origin in (list, tuple):
        return {"type": "array", "items": _of(args[0]) if args else {}}
    if origin is dict or tp is dict:
        return {"type": "object"}
    raise TypeError(f"no JSON schema for {tp!r}")
