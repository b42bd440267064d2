"""REST over the registry: one aiohttp route per endpoint, and the middleware that makes
every failure, aiohttp's own 404 and 405 included, the API's JSON error."""

from __future__ import annotations

import asyncio
import json
import logging
import re
from typing import Any

from aiohttp import web

from server.api.context import API_STATE, Context
from server.api.errors import (
    ApiError,
    as_api_error,
    bad_request,
    error_response,
    json_response,
    unauthorized,
)
from server.api.registry import Endpoint, Registry, invoke

log = logging.getLogger("graspd.api")

API = "/api/v1"
BODY_VERBS = ("POST", "PUT", "PATCH")


def route_path(endpoint: Endpoint) -> str:
    """The aiohttp path: a parameter with choices only matches them (others are a 404)."""
    assert endpoint.path is not None

    def pattern(m: re.Match[str]) -> str:
        p = endpoint.by_name[m.group(1)]
        if p.choices:
            alternatives = "|".join(re.escape(c) for c in p.choices)
            return f"{{{p.name}:{alternatives}}}"
        return m.group(0)

    return f"{API}/" + re.sub(r"{(\w+)}", pattern, endpoint.path)


def add_routes(app: web.Application, registry: Registry) -> None:
    for endpoint in registry.rest():
        assert endpoint.verb is not None
        app.router.add_route(endpoint.verb, route_path(endpoint), _handler(endpoint))


def _handler(endpoint: Endpoint) -> Any:
    async def handle(request: web.Request) -> web.StreamResponse:
        api = request.app[API_STATE]
        authed = api.auth.authenticate(request)
        if api.settings.protect_reads and not authed:
            raise unauthorized()
        if endpoint.mutates and not authed:
            raise unauthorized(
                f"{endpoint.method} changes the rig: a valid bearer token is required"
            )
        path = dict(request.match_info)
        if endpoint.verb in BODY_VERBS:
            body = await _body(request, api.settings.body_timeout_s)
            params = endpoint.validate(body, path=path)
        else:
            query = {k: v for k, v in request.query.items() if k != "token"}
            params = endpoint.validate(query, text=True, path=path)
        result = await invoke(endpoint, Context(api, "rest", authed), params)
        return json_response(result, endpoint.status)

    handle.__name__ = endpoint.method.replace(".", "_")
    return handle


async def _body(request: web.Request, timeout_s: float) -> dict[str, Any]:
    try:
        async with asyncio.timeout(timeout_s):  # a body trickled in must not hold a slot
            raw = await request.read()  # over client_max_size: aiohttp's 413
    except TimeoutError:
        raise ApiError(408, "timeout", f"the body did not arrive within {timeout_s:g} s") from None
    if not raw.strip():
        return {}
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as e:
        raise bad_request("bad_json", f"the body is not valid JSON: {e}") from None
    except RecursionError:
        raise bad_request("too_deep", "the body's JSON is nested too deeply") from None
    if not isinstance(data, dict):
        raise bad_request("not_object", "the body must be a JSON object")
    return data


@web.middleware
async def errors_middleware(request: web.Request, handler: Any) -> web.StreamResponse:
    try:
        response: web.StreamResponse = await handler(request)
        return response
    except web.HTTPException as e:
        if e.status < 400:
            raise  # a redirect is not an error
        response = error_response(as_api_error(e))
        if "Allow" in e.headers:
            response.headers["Allow"] = e.headers["Allow"]
        return response
    except ApiError as e:
        return error_response(e)
    except Exception as e:  # nothing a request does may take the daemon down
        return error_response(as_api_error(e))


def cors(origins: tuple[str, ...]) -> tuple[Any, Any]:
    """The preflight middleware and the response-prepare hook for ``origins``.

    Headers go on at prepare time, so streams and websockets get them too.
    """

    def allowed(request: web.Request) -> str | None:
        origin = request.headers.get("Origin")
        if origin is None:
            return None
        return origin if origin in origins or "*" in origins else None

    @web.middleware
    async def preflight(request: web.Request, handler: Any) -> web.StreamResponse:
        origin = allowed(request)
        asked = "Access-Control-Request-Method" in request.headers
        if request.method == "OPTIONS" and origin is not None and asked:
            return web.Response(status=204, headers=_cors_headers(origin, preflight=True))
        response: web.StreamResponse = await handler(request)
        return response

    async def on_prepare(request: web.Request, response: web.StreamResponse) -> None:
        origin = allowed(request)
        if origin is not None:
            response.headers.update(_cors_headers(origin, preflight=False))

    return preflight, on_prepare


def _cors_headers(origin: str, *, preflight: bool) -> dict[str, str]:
    headers = {"Access-Control-Allow-Origin": origin, "Vary": "Origin"}
    if preflight:
        headers |= {
            "Access-Control-Allow-Methods": "GET, POST, DELETE, OPTIONS",
            "Access-Control-Allow-Headers": "Authorization, Content-Type",
            "Access-Control-Max-Age": "600",
        }
    return headers
