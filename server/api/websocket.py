"""``/api/v1/ws``: JSON-RPC 2.0 and telemetry on one websocket.

Who the client is gets settled at the upgrade: ``Authorization: Bearer`` or a one-shot
``?token=`` ticket (scope ``ws``) makes a session that may call mutating methods (one opened
by a ticket may not mint more tickets); without either (when reads are open) it may only
read and subscribe. A page from another origin is refused (``guard``), and so is a client
beyond ``max_websockets`` (the last ``websocket_reserve`` places are for token sessions).
Each request runs as a task of its own, so a long jog does not hold up a ``stop`` sent
after it; every message gets a reply, an unforeseen failure a JSON-RPC internal error.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random

from aiohttp import WSMsgType, web

from server.api.auth import via_ticket
from server.api.context import API_STATE
from server.api.errors import ApiError, dumps, unauthorized
from server.api.guard import check_origin
from server.api.jsonrpc import INTERNAL_ERROR, JsonRpc
from server.api.ws_client import Client

log = logging.getLogger("graspd.api.ws")

MAX_IN_FLIGHT = 32
"""Requests one client may have running; the next waits (its reader stalls meanwhile)."""
MAX_MESSAGE_BYTES = 64 * 1024
"""A longer message closes the connection (1009): a full batch of requests fits in it."""
JSONRPC = web.AppKey("jsonrpc", JsonRpc)
REFUSAL_DELAY_S = 3.0
MAX_REFUSING = 1000


async def ws_handler(request: web.Request) -> web.StreamResponse:
    api = request.app[API_STATE]
    settings = api.settings
    check_origin(request, settings)  # before the credential: a foreign page learns nothing
    authed = api.auth.authenticate(request, scope="ws")  # a wrong credential: 401
    if settings.protect_reads and not authed:
        raise unauthorized("this daemon needs a token or a ticket for the websocket")
    room = settings.max_websockets - (0 if authed else settings.websocket_reserve)
    if len(api.telemetry.clients) >= room:
        await _slow_refusal()
        raise ApiError(503, "too_many_websockets", f"{room} websockets are open; try later")
    ws = web.WebSocketResponse(
        heartbeat=api.settings.heartbeat_s, max_msg_size=MAX_MESSAGE_BYTES, compress=False
    )
    await ws.prepare(request)
    client = Client(ws, request, authed, api.settings, via_ticket=authed and via_ticket(request))
    api.telemetry.add(client)
    rpc = request.app[JSONRPC]
    tasks: set[asyncio.Task[None]] = set()
    slots = asyncio.Semaphore(MAX_IN_FLIGHT)
    log.info("event=ws_open peer=%s authed=%s", client.peer, authed)
    try:
        async for msg in ws:
            if msg.type == WSMsgType.TEXT:
                await slots.acquire()
                task = asyncio.create_task(_serve(rpc, client, msg.data))
                tasks.add(task)
                task.add_done_callback(tasks.discard)
                task.add_done_callback(lambda _: slots.release())
            elif msg.type == WSMsgType.BINARY:
                client.send('{"jsonrpc":"2.0","id":null,"error":{"code":-32700,'
                            '"message":"binary messages are not JSON-RPC",'
                            '"data":{"status":400,"code":"bad_json"}}}')  # fmt: skip
            elif msg.type == WSMsgType.ERROR:
                break
    finally:
        api.telemetry.remove(client)
        client.ended()
        # Requests under way run to their end: a stop, or a move already sent, must not be
        # cut off half-way because the client went away (shutdown cancels them anyway).
        await asyncio.gather(*tasks, return_exceptions=True)
        await client.finish()
        log.info(
            "event=ws_closed peer=%s code=%s dropped=%s", client.peer, ws.close_code, client.dropped
        )
    return ws


_refusing = 0


async def _slow_refusal() -> None:
    """Wait before saying no to a client over the cap: a flood of clients that try again at
    once would otherwise cost the loop a request each, over and over. At most
    ``MAX_REFUSING`` wait at a time (each holds a connection); the rest hear at once."""
    global _refusing
    if _refusing >= MAX_REFUSING:
        return
    _refusing += 1
    try:
        # Spread, so that clients refused together are not answered all in one loop turn.
        await asyncio.sleep(REFUSAL_DELAY_S * random.uniform(0.5, 1.5))
    finally:
        _refusing -= 1


async def _serve(rpc: JsonRpc, client: Client, text: str) -> None:
    try:
        reply, after = await rpc.handle(text, authed=client.authed, client=client)
    except Exception:
        log.exception("event=rpc_failed peer=%s", client.peer)
        failed = {"code": INTERNAL_ERROR, "message": "internal error",
                  "data": {"status": 500, "code": "internal"}}  # fmt: skip
        reply, after = dumps({"jsonrpc": "2.0", "id": None, "error": failed}), []
    if reply is not None:
        await client.reply(reply)
    for callback in after:
        with contextlib.suppress(Exception):
            callback()
