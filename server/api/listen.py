"""The API on a TCP port, with the limits no handler can set itself.

- A connection must send a whole request within ``header_timeout_s`` of its start or of
  its last request's end, so a client that never finishes its headers is cut.
- A long accept queue (``BACKLOG``), so that a flood of new connections does not drop the
  operator's, taken in bursts of ``ACCEPT_BURST``.
- At most ``max_connections`` are held: beyond it the connection idle longest (no request
  being served) is closed, so a flood of idle connections can neither exhaust the
  descriptors nor keep the operator's ``POST stop`` out. Requests under way, streams and
  websockets (capped on their own) are never cut for it. The cap stays under the
  process's descriptor limit, whose soft value is raised toward the hard one if need be
  (the usual 1024 would otherwise make the cap small, and a flood that is evicted comes
  straight back: each churned connection costs the loop more than one held until its
  header timeout).
- aiohttp's own replies to a request it cannot parse (400, 431 ...) are made JSON like every
  other error, and carry the framing headers.
"""

from __future__ import annotations

import asyncio
import gc
import ipaddress
import json
import logging
import resource
import socket
from collections import OrderedDict
from collections.abc import AsyncIterator
from typing import Any

from aiohttp import web
from aiohttp.web_protocol import RequestHandler

from server.api.context import API_STATE
from server.api.errors import HTTP_CODES
from server.api.guard import add_framing_headers

log = logging.getLogger("graspd.api")

BACKLOG = 4096
"""Connections the kernel queues for accept (aiohttp's default: 128). A full queue drops a
new connection's SYN, and the client tries again only a second later: under a flood of
connections the operator's ``POST stop`` must find room, even if it waits a moment."""
FD_RESERVE = 256
"""Descriptors kept for everything but client connections (ptys, cameras, files, workers)."""
ACCEPT_BURST = 64
"""Connections accepted at one wake-up of the loop (asyncio takes its listen backlog): a
burst is accepted before any of it can be evicted, so descriptors peak at
``max_connections`` + this."""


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
    """Holds at most ``limit`` connections; the one idle longest goes to make room, and one
    idle for ``idle_timeout_s`` (no whole request yet, or none since the last) is closed.

    Idle means no request being served: a connection still sending its headers is idle.
    The timeout is swept here, a few connections at a time, rather than left to aiohttp's
    keep-alive timer: a flood opened at once would time out at once, and closing a
    thousand connections in one go stalls the loop for longer than a stop may take.
    """

    SWEEP_EVERY_S = 0.02
    SWEEP_MAX = 20
    """Closed per sweep at most: about 1000 a second, in slices of a millisecond or two."""

    def __init__(self, limit: int, idle_timeout_s: float) -> None:
        self.limit = limit
        self.idle_timeout_s = idle_timeout_s
        self._open: dict[RequestHandler, None] = {}
        self._idle: OrderedDict[RequestHandler, float] = OrderedDict()
        """Idle connections by when they became idle, longest first."""
        self.evicted = 0
        self.timed_out = 0

    def watch(self, server: web.Server) -> None:
        """Count ``server``'s connections (its requests: ``middleware`` in the app)."""
        made, lost = server.connection_made, server.connection_lost
        loop = asyncio.get_running_loop()

        def connection_made(handler: RequestHandler, transport: asyncio.Transport) -> None:
            made(handler, transport)
            self._open[handler] = None
            self._idle[handler] = loop.time()
            if len(self._open) > self.limit:
                victim = next(iter(self._idle)) if self._idle else handler
                self._close(victim)
                self.evicted += 1

        def connection_lost(handler: RequestHandler, exc: BaseException | None = None) -> None:
            self._forget(handler)
            lost(handler, exc)

        # aiohttp has no hook for a new connection; its manager is the one place that sees
        # every one come and go.
        server.connection_made = connection_made  # type: ignore[method-assign]
        server.connection_lost = connection_lost  # type: ignore[method-assign]

    async def sweep(self) -> None:
        """Close the connections idle too long, for ever (a task)."""
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(self.SWEEP_EVERY_S)
            deadline = loop.time() - self.idle_timeout_s
            for _ in range(self.SWEEP_MAX):
                oldest = next(iter(self._idle.items()), None)
                if oldest is None or oldest[1] > deadline:
                    break
                self._close(oldest[0])
                self.timed_out += 1

    def _close(self, handler: RequestHandler) -> None:
        self._forget(handler)
        handler.force_close()

    def _forget(self, handler: RequestHandler) -> None:
        self._open.pop(handler, None)
        self._idle.pop(handler, None)

    @web.middleware
    async def middleware(self, request: web.Request, handler: Any) -> web.StreamResponse:
        protocol = request.protocol
        self._idle.pop(protocol, None)  # busy: neither evicted nor timed out
        try:
            response: web.StreamResponse = await handler(request)
            return response
        finally:
            if protocol in self._open:
                self._idle[protocol] = asyncio.get_running_loop().time()  # idle again

    @property
    def open(self) -> int:
        return len(self._open)


async def start(
    app: web.Application, host: str, port: int, **runner_kw: Any
) -> tuple[web.AppRunner, web.SockSite, ConnectionCap]:
    """Serve ``app`` (``make_app``'s) on ``host``:``port``; ``runner.cleanup()`` when done."""
    settings = app[API_STATE].settings
    cap = ConnectionCap(connection_room(settings.max_connections), settings.header_timeout_s)
    sweeping: list[asyncio.Task[None]] = []

    async def sweep_from_start(app: web.Application) -> AsyncIterator[None]:
        sweeping.append(asyncio.create_task(cap.sweep(), name="api-idle-sweep"))
        yield
        sweeping[0].cancel()
        await asyncio.gather(*sweeping, return_exceptions=True)

    # Before setup freezes the app.
    app.middlewares.insert(0, cap.middleware)
    app.cleanup_ctx.append(sweep_from_start)
    # aiohttp's own keep-alive timer stays as a backstop, later than the sweep.
    runner = web.AppRunner(app, keepalive_timeout=2 * settings.header_timeout_s, **runner_kw)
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
        sock = socket.create_server((host, port), family=_family(host), reuse_port=False)
        site = web.SockSite(runner, sock, backlog=ACCEPT_BURST)
        await site.start()
        sock.listen(BACKLOG)  # after asyncio's own listen(ACCEPT_BURST): the kernel's queue
        # What exists by now (the rig, the app) lives as long as the daemon: out of the
        # collector's sight, a full collection under a flood of clients takes milliseconds,
        # not a third of a second.
        gc.freeze()
    except BaseException:
        await runner.cleanup()
        raise
    return runner, site, cap


def connection_room(wanted: int) -> int:
    """How many connections may be held: ``wanted``, the soft descriptor limit raised for
    it if the hard one allows, else what the limit leaves."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    need = wanted + 2 * ACCEPT_BURST + FD_RESERVE
    if soft != resource.RLIM_INFINITY and soft < need:
        raised = need if hard == resource.RLIM_INFINITY else min(need, hard)
        if raised > soft:
            resource.setrlimit(resource.RLIMIT_NOFILE, (raised, hard))
            log.info("event=fd_limit_raised soft=%d was=%d", raised, soft)
            soft = raised
    room = wanted if soft == resource.RLIM_INFINITY else soft - 2 * ACCEPT_BURST - FD_RESERVE
    if room < wanted:
        log.warning("event=connection_cap_lowered cap=%d wanted=%d fd_limit=%d", room, wanted, soft)
    return max(16, min(wanted, room))


def _family(host: str) -> socket.AddressFamily:
    try:
        return socket.AF_INET6 if ipaddress.ip_address(host).version == 6 else socket.AF_INET
    except ValueError:
        return socket.AF_INET  # a name: resolved as IPv4, as aiohttp's TCPSite would first
