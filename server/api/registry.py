"""The endpoint registry: each endpoint is defined once, and both transports come from it.

As in Moonraker, an endpoint names its JSON-RPC method, its HTTP verb and path, its typed
parameters, whether it mutates, and one handler ``async (ctx, params) -> result``. The REST
routes (``rest``), the JSON-RPC dispatch (``jsonrpc``) and the OpenAPI document
(``openapi``) are all generated from the same ``Endpoint`` objects, so they cannot drift.
"""

from __future__ import annotations

import math
import re
from collections.abc import Awaitable, Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from server.api.errors import invalid, unauthorized

if TYPE_CHECKING:
    from server.api.context import Context

Kind = Literal["number", "integer", "boolean", "string", "strings"]
Handler = Callable[["Context", dict[str, Any]], Awaitable[Any]]

MAX_TEXT = 200
"""Characters a string parameter may hold unless it says otherwise (free text is logged and
copied into every state message: it must stay small)."""
MAX_ITEMS = 64
"""Strings a list parameter may hold."""

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


@dataclass(frozen=True)
class Param:
    name: str
    kind: Kind
    doc: str = ""
    required: bool = False
    default: Any = None
    """Filled in when the parameter is left out (None: left out of ``params``)."""
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    in_path: bool = False
    """Part of the REST path (``{name}``); over JSON-RPC an ordinary, required parameter."""
    max_length: int | None = MAX_TEXT
    """Longest string (or list item) taken; None: the handler caps it itself."""

    def parse(self, value: Any, *, text: bool) -> Any:
        """The checked value; ``text``: it came from a query string or a path, as a string."""
        if text and self.kind != "string" and isinstance(value, str):
            value = self._from_text(value)
        if self.kind == "number":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise self._wrong(value, "a number")
            if not math.isfinite(value):
                raise invalid("invalid_value", f"{self.name!r} must be a finite number")
            value = float(value)
        elif self.kind == "integer":
            if isinstance(value, bool) or not isinstance(value, int):
                raise self._wrong(value, "an integer")
        elif self.kind == "boolean":
            if not isinstance(value, bool):
                raise self._wrong(value, "true or false")
        elif self.kind == "string":
            if not isinstance(value, str):
                raise self._wrong(value, "a string")
        elif self.kind == "strings" and (
            not isinstance(value, list) or not all(isinstance(v, str) for v in value)
        ):
            raise self._wrong(value, "a list of strings")
        self._check_size(value)
        self._check_range(value)
        return value

    def _check_size(self, value: Any) -> None:
        if self.kind == "strings" and len(value) > MAX_ITEMS:
            raise invalid("too_long", f"{self.name!r} holds at most {MAX_ITEMS} items")
        if self.kind in ("string", "strings") and self.max_length is not None:
            values = value if isinstance(value, list) else [value]
            if any(len(v) > self.max_length for v in values):
                raise invalid(
                    "too_long", f"{self.name!r} must be at most {self.max_length} characters"
                )

    def _from_text(self, value: str) -> Any:
        try:
            if self.kind == "number":
                return float(value)
            if self.kind == "integer":
                return int(value)
        except ValueError:
            expected = "a number" if self.kind == "number" else "an integer"
            raise self._wrong(value, expected) from None
        if self.kind == "boolean":
            if value.lower() in _TRUE:
                return True
            if value.lower() in _FALSE:
                return False
            raise self._wrong(value, "true or false")
        if self.kind == "strings":
            return [v for v in value.split(",") if v]
        return value

    def _check_range(self, value: Any) -> None:
        values = value if isinstance(value, list) else [value]
        for v in values:
            if self.choices is not None and v not in self.choices:
                raise invalid(
                    "invalid_value", f"{self.name!r} must be one of {', '.join(self.choices)}"
                )
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                lo = -math.inf if self.minimum is None else self.minimum
                hi = math.inf if self.maximum is None else self.maximum
                if not lo <= v <= hi:
                    raise invalid(
                        "out_of_range", f"{self.name!r} must be within [{lo:g}, {hi:g}], got {v}"
                    )

    def _wrong(self, value: Any, expected: str) -> Exception:
        shown = repr(value)
        shown = shown if len(shown) <= 40 else shown[:37] + "..."
        return invalid("invalid_value", f"{self.name!r} must be {expected}, not {shown}")


def number(name: str, doc: str = "", lo: float | None = None, hi: float | None = None,
           **kw: Any) -> Param:  # fmt: skip
    return Param(name, "number", doc, minimum=lo, maximum=hi, **kw)


@dataclass(frozen=True)
class Endpoint:
    method: str
    """The JSON-RPC method name (``grasp.start``); also the OpenAPI operationId."""
    handler: Handler
    verb: str | None = None
    path: str | None = None
    """Under ``/api/v1/`` (``grasp/{id}``); None: a websocket-only method."""
    params: tuple[Param, ...] = ()
    mutates: bool = False
    """Changes something (the rig, the simulator, a session): needs the token."""
    summary: str = ""
    status: int = 200
    """The REST status of success (202 for work that goes on after the reply)."""
    simulated: bool = False
    """Only on the simulated rig: 404 ``not_simulated`` otherwise."""
    any_of: tuple[str, ...] = ()
    """At least one of these parameters must be given."""
    errors: tuple[int, ...] = ()
    """Statuses this endpoint may answer besides the generic ones (for the OpenAPI)."""
    result: Mapping[str, Any] | None = None
    """JSON schema of the result (for the OpenAPI); None: an object."""
    by_name: dict[str, Param] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "by_name", {p.name: p for p in self.params})
        if (self.verb is None) != (self.path is None):
            raise ValueError(f"{self.method}: give both verb and path, or neither")
        if self.path is not None:
            named = set(re.findall(r"{(\w+)}", self.path))
            declared = {p.name for p in self.params if p.in_path}
            if named != declared:
                raise ValueError(f"{self.method}: path parameters {named} != {declared}")

    def validate(
        self,
        raw: Mapping[str, Any],
        *,
        text: bool = False,
        path: Mapping[str, str] | None = None,
    ) -> dict[str, Any]:
        """Checked parameters; raises a 422 ApiError naming the first bad one.

        ``raw``: the body or query (``text``: query strings); ``path``: REST path values, which
        the body may not repeat.
        """
        unknown = sorted(set(raw) - set(self.by_name))
        if path is not None:
            unknown += sorted(k for k in raw if k in path)
        if unknown:
            expected = ", ".join(p.name for p in self.params if not (path and p.in_path))
            raise invalid(
                "unknown_field",
                f"unknown parameter(s) {', '.join(unknown)}; expected {expected or 'none'}",
            )
        given = {**raw, **(path or {})}
        out: dict[str, Any] = {}
        for p in self.params:
            if p.name not in given or given[p.name] is None:
                if p.required or p.in_path:
                    raise invalid("missing_field", f"parameter {p.name!r} is required")
                if p.default is not None:
                    out[p.name] = p.default
                continue
            from_text = text or (path is not None and p.name in path)
            out[p.name] = p.parse(given[p.name], text=from_text)
        if self.any_of and not any(name in out for name in self.any_of):
            raise invalid("missing_field", f"give at least one of {', '.join(self.any_of)}")
        return out


class Registry:
    def __init__(self, endpoints: Iterable[Endpoint] = ()) -> None:
        self._by_method: dict[str, Endpoint] = {}
        self._routes: set[tuple[str, str]] = set()
        for e in endpoints:
            self.add(e)

    def add(self, endpoint: Endpoint) -> None:
        if endpoint.method in self._by_method:
            raise ValueError(f"method {endpoint.method!r} is registered twice")
        if endpoint.verb is not None and endpoint.path is not None:
            route = (endpoint.verb, endpoint.path)
            if route in self._routes:
                raise ValueError(f"route {route} is registered twice")
            self._routes.add(route)
        self._by_method[endpoint.method] = endpoint

    def get(self, method: str) -> Endpoint | None:
        return self._by_method.get(method)

    def __iter__(self) -> Iterator[Endpoint]:
        return iter(self._by_method.values())

    def rest(self) -> list[Endpoint]:
        return [e for e in self if e.path is not None]


async def invoke(endpoint: Endpoint, ctx: Context, params: dict[str, Any]) -> Any:
    """Call ``endpoint`` for either transport, after the checks both share."""
    if endpoint.mutates and not ctx.authed:
        raise unauthorized(f"{endpoint.method} changes the rig: a valid bearer token is required")
    if endpoint.simulated:
        ctx.api.rig()  # 404 not_simulated on real hardware
    return await endpoint.handler(ctx, params)
