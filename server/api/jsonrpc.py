"""JSON-RPC 2.0 over the registry: requests, notifications, batches, and the error codes.

Protocol errors keep the spec's codes (-32700 parse, -32600 invalid request, -32601 no such
method, -32602 invalid params). A refusal by the rig uses the HTTP status the same
endpoint answers over REST as its code, as Moonraker does (409, 503 ...); ``data`` holds
the status and the API's error code either way.

What clients send cannot hold the event loop: a batch holds at most ``max_batch`` requests
(a longer one is refused whole, -32600 with status 413), the loop is given up between a
batch's requests, and at most ``max_in_flight`` requests are worked on at once over all
connections. ``rig.stop`` jumps that queue: an e-stop never waits behind client work.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Callable
from typing import Any

from server.api.context import ApiState, Context
from server.api.errors import ApiError, as_api_error, dumps, unauthorized
from server.api.registry import Registry, invoke

PARSE_ERROR = -32700
INVALID_REQUEST = -32600
METHOD_NOT_FOUND = -32601
INVALID_PARAMS = -32602
INTERNAL_ERROR = -32603
PRIORITY = frozenset({"rig.stop"})
"""Methods that never wait for a work slot."""


def _error(id_: Any, code: int, message: str, status: int, api_code: str) -> dict[str, Any]:
    return {
        "jsonrpc": "2.0",
        "id": id_,
        "error": {"code": code, "message": message, "data": {"status": status, "code": api_code}},
    }


def error_reply(id_: Any, error: ApiError) -> dict[str, Any]:
    if error.status == 422:
        code = INVALID_PARAMS
    elif error.status >= 500 and error.code == "internal":
        code = INTERNAL_ERROR
    else:
        code = error.status
    return _error(id_, code, error.message, error.status, error.code)


class JsonRpc:
    def __init__(
        self, api: ApiState, registry: Registry, *, max_batch: int = 64, max_in_flight: int = 64
    ) -> None:
        self.api = api
        self.registry = registry
        self.max_batch = max_batch
        self._work = asyncio.Semaphore(max_in_flight)

    async def handle(
        self, text: str, *, authed: bool, client: Any = None
    ) -> tuple[str | None, list[Callable[[], None]]]:
        """The reply to one websocket message (None: only notifications) and what to run
        after it has been queued (a subscription's snapshots)."""
        after: list[Callable[[], None]] = []
        try:
            if any(f'"{m}"' in text for m in PRIORITY):
                message = json.loads(text)
            else:
                async with self._work:  # parsing is client work too
                    message = json.loads(text)
        except ValueError as e:
            unparsed = _error(None, PARSE_ERROR, f"not JSON: {e}", 400, "bad_json")
            return dumps(unparsed), after
        except RecursionError:
            deep = _error(None, PARSE_ERROR, "the JSON is nested too deeply", 400, "too_deep")
            return dumps(deep), after
        if isinstance(message, list):
            if not message:
                empty = _error(None, INVALID_REQUEST, "an empty batch", 400, "bad_request")
                return dumps(empty), after
            if len(message) > self.max_batch:
                too_many = _error(
                    None, INVALID_REQUEST,
                    f"a batch of {len(message)} requests; at most {self.max_batch}",
                    413, "batch_too_large",
                )  # fmt: skip
                return dumps(too_many), after
            texts = []
            for m in message:
                reply = await self._one(m, authed, client, after)
                if reply is not None:
                    # Each reply serialised on its own: 64 states at once held the loop.
                    texts.append(dumps(reply))
                await asyncio.sleep(0)  # the loop's other work between the requests
            return ("[" + ",".join(texts) + "]" if texts else None), after
        reply = await self._one(message, authed, client, after)
        return (dumps(reply) if reply is not None else None), after

    async def _one(
        self, message: Any, authed: bool, client: Any, after: list[Callable[[], None]]
    ) -> dict[str, Any] | None:
        if not isinstance(message, dict):
            return _error(None, INVALID_REQUEST, "a request must be an object", 400, "bad_request")
        id_ = message.get("id")
        notification = "id" not in message
        if (
            message.get("jsonrpc") != "2.0"
            or not isinstance(message.get("method"), str)
            or not (id_ is None or isinstance(id_, (str, int)))
            or isinstance(id_, bool)
        ):
            return _error(
                id_ if isinstance(id_, (str, int)) else None,
                INVALID_REQUEST,
                'a request needs "jsonrpc": "2.0", a string "method" and a string or integer "id"',
                400,
                "bad_request",
            )
        method = message["method"]
        endpoint = self.registry.get(method)
        if endpoint is None:
            if notification:
                return None
            return _error(id_, METHOD_NOT_FOUND, f"no method {method!r}", 404, "no_such_method")
        params = message.get("params", {})
        try:
            if endpoint.mutates and not authed:  # before validation, as over REST
                raise unauthorized(f"{method} changes the rig: connect with the token")
            if not isinstance(params, dict):
                raise ApiError(422, "invalid_params", "params must be an object (named)")
            checked = endpoint.validate(params)
            ctx = Context(self.api, "jsonrpc", authed, client)
            if method in PRIORITY:
                result = await invoke(endpoint, ctx, checked)
            else:
                async with self._work:
                    result = await invoke(endpoint, ctx, checked)
        except Exception as e:
            return None if notification else error_reply(id_, as_api_error(e))
        after.extend(ctx.after_reply)
        return None if notification else {"jsonrpc": "2.0", "id": id_, "result": result}
