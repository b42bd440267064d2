"""The API on a TCP port, with the limits no handler can set itself.

- A connection must send a whole request within ``header_timeout_s`` (aiohttp's keep-alive
  timer, which runs from the connection's start), so a client that never finishes its
  headers is cut.
- At most ``max_connections`` are held: beyond it the connection idle longest (no request
  being served) is closed, so a flood of idle connections can neither exhaust the
  descriptors nor keep the operator's ``POST stop`` out. Requests under way, streams and
  websockets (capped on their own) are never cut for it.
- aiohttp's own replies to a request it cannot parse (400, 431 ...) are made JSON like every
  other error, and carry the framing headers.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections import OrderedDict
from typing import Any

from aiohttp import web
from aiohttp.web_protocol import RequestHandler

from server.api.context import API_STATE
from server.api.errors import HTTP_CODES
from server.api.guard import add_framing_headers

log = logging.getLogger("graspd.api")


class ApiRequest(web.Request):
    async def _prepare_hook(self, response: web.StreamResponse) -> None:
        # The one hook aiohttp calls for every response, its own error replies included
        # (those bypass the middlewares and on_response_prepare).
        await super()._prepare_hook(response)
        add_framing_headers(response)
        if (
            response.status >= 400
            and isinstance(response, web.Response)
            and response.content_type != "application/json"
        ):
            text = (response.text or response.reason or "").strip().splitlines()
            message = text[0][:200] if text else response.reason
            body = {"error": {"code": HTTP_CODES.get(response.status, "http_error"),
                              "message": message}}  # fmt: skip
            data = json.dumps(body).encode()
            response.body = data
            response.content_type = "application/json"
            # The header was set from the text body already, and is not recomputed.
            response.headers["Content-Length"] = str(len(data))


class ConnectionCap:
    """Holds at most ``limit`` connections; the one idle longest goes to make room."""

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self._open: dict[RequestHandler, None] = {}
        self._idle: OrderedDict[RequestHandler, None] = OrderedDict()
        self.evicted = 0

    def watch(self, server: web.Server) -> None:
        """Count ``server``'s connections (its requests: ``middleware`` in the app)."""
        made, lost = server.connection_made, server.connection_lost

        def connection_made(handler: RequestHandler, transport: asyncio.Transport) -> None:
            made(handler, transport)
            self._open[handler] = None
            self._idle[handler] = None
            if len(self._open) > self.limit:
                victim = next(iter(self._idle)) if self._idle else handler
                self._forget(victim)
                self.evicted += 1
                victim.force_close()

        def connection_lost(handler: RequestHandler, exc: BaseException | None = None) -> None:
            self._forget(handler)
            lost(handler, exc)

        # aiohttp has no hook for a new connection; its manager is the one place that sees
        # every one come and go.
        server.connection_made = connection_made  # type: ignore[method-assign]
        server.connection_lost = connection_lost  # type: ignore[method-assign]

    def _forget(self, handler: RequestHandler) -> None:
        self._open.pop(handler, None)
        self._idle.pop(handler, None)

    @web.middleware
    async def middleware(self, request: web.Request, handler: Any) -> web.StreamResponse:
        protocol = request.protocol
        self._idle.pop(protocol, None)  # busy: not to be evicted
        try:
            response: web.StreamResponse = await handler(request)
            return response
        finally:
            if protocol in self._open:
                self._idle[protocol] = None  # idle again, the most recently used

    @property
    def open(self) -> int:
        return len(self._open)


async def start(
    app: web.Application, host: str, port: int, **runner_kw: Any
) -> tuple[web.AppRunner, web.TCPSite, ConnectionCap]:
    """Serve ``app`` (``make_app``'s) on ``host``:``port``; ``runner.cleanup()`` when done."""
    settings = app[API_STATE].settings
    cap = ConnectionCap(settings.max_connections)
    app.middlewares.insert(0, cap.middleware)  # before setup freezes the app
    runner = web.AppRunner(app, keepalive_timeout=settings.header_timeout_s, **runner_kw)
    await runner.setup()
    try:
        server = runner.server
        assert server is not None
        cap.watch(server)
        loop = asyncio.get_running_loop()
        max_body = settings.max_body_bytes

        def request_factory(message: Any, payload: Any, protocol: Any, writer: Any,
                            task: Any) -> web.BaseRequest:  # fmt: skip
            return ApiRequest(message, payload, protocol, writer, task, loop,
                              client_max_size=max_body)  # fmt: skip

        server.request_factory = request_factory
        site = web.TCPSite(runner, host, port)
        await site.start()
    except BaseException:
        await runner.cleanup()
        raise
    return runner, site, cap
