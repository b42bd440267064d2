"""The daemon's API as one aiohttp application: REST, JSON-RPC over a websocket, telemetry,
camera streams and the OpenAPI document, all under ``/api/v1``.

Endpoints live in the ``endpoints_*`` modules, each defined once in the registry; this
module only assembles the pieces.
"""

from __future__ import annotations

import dataclasses

from aiohttp import WSCloseCode, web

from server.api import (
    endpoints_grasp,
    endpoints_jog,
    endpoints_place,
    endpoints_safety,
    endpoints_session,
    endpoints_sim,
    endpoints_state,
    endpoints_target,
)
from server.api.auth import Auth
from server.api.context import API_STATE, ApiState, rig_state
from server.api.errors import json_response
from server.api.guard import host_middleware
from server.api.guard import on_prepare as framing_headers
from server.api.jsonrpc import JsonRpc
from server.api.openapi import document
from server.api.redact import redact
from server.api.registry import Registry
from server.api.rest import API, add_routes, cors, errors_middleware
from server.api.settings import ApiSettings
from server.api.static import dashboard
from server.api.streams import CameraStreams, snapshot_handler, stream_handler
from server.api.telemetry import Telemetry
from server.api.websocket import JSONRPC, ws_handler
from server.daemon.control import ControlService
from server.daemon.jog import Operator
from server.daemon.supervisor import Supervisor

__all__ = ["API", "make_app", "registry"]

OPENAPI = web.AppKey("openapi", dict)


def registry() -> Registry:
    return Registry(
        [
            *endpoints_state.ENDPOINTS,
            *endpoints_grasp.ENDPOINTS,
            *endpoints_place.ENDPOINTS,
            *endpoints_target.ENDPOINTS,
            *endpoints_safety.ENDPOINTS,
            *endpoints_jog.ENDPOINTS,
            *endpoints_sim.ENDPOINTS,
            *endpoints_session.ENDPOINTS,
        ]
    )


def make_app(
    supervisor: Supervisor,
    token: str | None = None,
    control: ControlService | None = None,
    settings: ApiSettings | None = None,
) -> web.Application:
    """The API over ``supervisor``. ``settings`` default to the config's [server] table;
    ``token`` overrides theirs."""
    if settings is None:
        settings = ApiSettings.from_server_config(supervisor.config.server, token)
    elif token is not None:
        settings = dataclasses.replace(settings, token=token)
    control = control or ControlService(supervisor)
    reg = registry()
    operator = Operator(supervisor, control)
    telemetry = Telemetry(
        lambda: redact(rig_state(supervisor, control, operator)), supervisor, control, settings
    )
    api = ApiState(
        supervisor=supervisor,
        control=control,
        operator=operator,
        settings=settings,
        auth=Auth(
            settings.token,
            settings.ticket_ttl_s,
            max_failures=settings.auth_failures,
            window_s=settings.auth_window_s,
        ),
        registry=reg,
        telemetry=telemetry,
        streams=CameraStreams(
            supervisor, settings.stream_fps, settings.jpeg_quality, control.target
        ),
    )

    middlewares = [errors_middleware, dashboard()]  # dashboard: web/ at / and /static/
    if settings.cors_origins:
        preflight, cors_headers = cors(settings.cors_origins)
        middlewares.insert(0, preflight)
    middlewares.insert(0, host_middleware(settings))  # first: a foreign name gets nothing
    app = web.Application(middlewares=middlewares, client_max_size=settings.max_body_bytes)
    app.on_response_prepare.append(framing_headers)
    if settings.cors_origins:
        app.on_response_prepare.append(cors_headers)
    app[API_STATE] = api
    app[JSONRPC] = JsonRpc(
        api, reg, max_batch=settings.max_batch, max_in_flight=settings.max_rpc_in_flight
    )
    app[OPENAPI] = document(reg)

    add_routes(app, reg)
    app.router.add_route("GET", f"{API}/ws", ws_handler)
    app.router.add_route("GET", f"{API}/cameras/{{side:left|right}}/stream", stream_handler)
    app.router.add_route("GET", f"{API}/cameras/{{side:left|right}}/snapshot", snapshot_handler)
    app.router.add_route("GET", f"{API}/openapi.json", _openapi)

    async def started(app: web.Application) -> None:
        api.telemetry.start()

    async def shutting_down(app: web.Application) -> None:
        # Before aiohttp waits for open handlers: end the streams and the websockets.
        await api.telemetry.close(WSCloseCode.GOING_AWAY, "daemon shutting down")
        await api.streams.close()

    app.on_startup.append(started)
    app.on_shutdown.append(shutting_down)
    return app


async def _openapi(request: web.Request) -> web.StreamResponse:
    return json_response(request.app[OPENAPI])
