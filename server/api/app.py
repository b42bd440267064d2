"""The HTTP API: a route table over the supervisor.

Handlers read the supervisor from the app (``SUPERVISOR``); new endpoints are one handler
and one line in ``ROUTES``. With a token configured, every API request must carry it.
"""

from __future__ import annotations

import dataclasses
import hmac
import json
import math
from collections.abc import Awaitable, Callable
from functools import partial
from typing import Any

import numpy as np
from aiohttp import web

from server.daemon.control import ControlService, GraspBusy
from server.daemon.supervisor import Supervisor
from server.devices.errors import NotReady

SUPERVISOR = web.AppKey("supervisor", Supervisor)
CONTROL = web.AppKey("control", ControlService)
TOKEN = web.AppKey("token", str)
API = "/api/v1"

Handler = Callable[[web.Request], Awaitable[web.StreamResponse]]


def _plain(value: Any) -> Any:
    """JSON for what snapshots hold besides plain types: numpy values, dataclasses."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _finite(value: Any) -> Any:
    # NaN and inf are not JSON; an unknown value is null.
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    return value


def json_response(data: Any, status: int = 200) -> web.Response:
    dumps = partial(json.dumps, default=_plain, allow_nan=False)
    return web.json_response(_finite(data), status=status, dumps=dumps)


# -- handlers ------------------------------------------------------------------------------------


async def get_state(request: web.Request) -> web.StreamResponse:
    return json_response(request.app[SUPERVISOR].snapshot())


async def get_events(request: web.Request) -> web.StreamResponse:
    try:
        since = float(request.query["since"]) if "since" in request.query else None
    except ValueError:
        raise web.HTTPBadRequest(text="since must be a Unix time") from None
    events = [dataclasses.asdict(e) for e in request.app[SUPERVISOR].events(since)]
    return json_response({"events": events})


def _error(status: int, code: str, message: str) -> web.Response:
    return json_response({"error": {"code": code, "message": message}}, status)


async def post_grasp(request: web.Request) -> web.StreamResponse:
    control = request.app[CONTROL]
    method = None
    if request.can_read_body:
        try:
            body = await request.json()
        except ValueError:
            return _error(400, "bad_json", "the body is not JSON")
        if not isinstance(body, dict):
            return _error(422, "bad_body", "the body must be a JSON object")
        method = body.get("method")
    try:
        record = control.start_grasp(method)
    except GraspBusy as e:
        return _error(409, "grasp_running", str(e))
    except NotReady as e:
        return _error(503, "not_ready", str(e))
    except ValueError as e:
        return _error(422, "bad_method", str(e))
    return json_response({"id": record.id, "state": record.state}, 202)


async def get_grasp(request: web.Request) -> web.StreamResponse:
    record = request.app[CONTROL].grasp(request.match_info["id"])
    if record is None:
        return _error(404, "no_such_grasp", f"no grasp {request.match_info['id']!r}")
    return json_response(record.as_dict())


async def post_grasp_cancel(request: web.Request) -> web.StreamResponse:
    cancelled = await request.app[CONTROL].cancel()
    return json_response({"cancelled": cancelled})


ROUTES: list[tuple[str, str, Handler]] = [
    ("GET", f"{API}/state", get_state),
    ("GET", f"{API}/events", get_events),
    ("POST", f"{API}/grasp", post_grasp),
    ("GET", f"{API}/grasp/{{id}}", get_grasp),
    ("POST", f"{API}/grasp/cancel", post_grasp_cancel),
]


# -- the app --------------------------------------------------------------------------------------


@web.middleware
async def _require_token(request: web.Request, handler: Handler) -> web.StreamResponse:
    token = request.app.get(TOKEN)
    if token and request.path.startswith(API):
        given = request.headers.get("Authorization", "")
        if not hmac.compare_digest(given.encode(), f"Bearer {token}".encode()):
            raise web.HTTPUnauthorized(text="a valid bearer token is required")
    return await handler(request)


def make_app(
    supervisor: Supervisor, token: str | None = None, control: ControlService | None = None
) -> web.Application:
    """The API over ``supervisor``; ``token`` defaults to the config's [server] token."""
    app = web.Application(middlewares=[_require_token])
    app[SUPERVISOR] = supervisor
    app[CONTROL] = control or ControlService(supervisor)
    token = token if token is not None else supervisor.config.server.token
    if token:
        app[TOKEN] = token
    for method, path, handler in ROUTES:
        app.router.add_route(method, path, handler)
    return app
