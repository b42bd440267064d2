"""``/api/v1/ws``: JSON-RPC 2.0 and telemetry on one websocket.

Who the client is gets settled at the upgrade: ``Authorization: Bearer`` or a one-shot
``?token=`` ticket makes a session that may call mutating methods; without either (when
reads are open) it may only read and subscribe. Each request runs as a task of its own, so
a long jog does not hold up a ``stop`` sent after it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging

from aiohttp import WSMsgType, web

from server.api.context import API_STATE
from server.api.errors import unauthorized
from server.api.jsonrpc import JsonRpc
from server.api.ws_client import Client

log = logging.getLogger("graspd.api.ws")

MAX_IN_FLIGHT = 32
"""Requests one client may have running; the next waits (its reader stalls meanwhile)."""
MAX_MESSAGE_BYTES = 256 * 1024
JSONRPC = web.AppKey("jsonrpc", JsonRpc)


async def ws_handler(request: web.Request) -> web.StreamResponse:
    api = request.app[API_STATE]
    authed = api.auth.authenticate(request, ticket=True)  # a wrong credential: 401
    if api.settings.protect_reads and not authed:
        raise unauthorized("this daemon needs a token or a ticket for the websocket")
    ws = web.WebSocketResponse(
        heartbeat=api.settings.heartbeat_s, max_msg_size=MAX_MESSAGE_BYTES, compress=False
    )
    await ws.prepare(request)
    client = Client(ws, request, authed, api.settings)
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


async def _serve(rpc: JsonRpc, client: Client, text: str) -> None:
    try:
        reply, after = await rpc.handle(text, authed=client.authed, client=client)
    except Exception:
        log.exception("event=rpc_failed peer=%s", client.peer)
        return
    if reply is not None:
        await client.reply(reply)
    for callback in after:
        with contextlib.suppress(Exception):
            callback()
