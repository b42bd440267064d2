"""One websocket client: its bounded queue, the task that writes it, its subscriptions.

Pushed messages (telemetry) never wait: a full queue drops the client. Replies to the
client's own requests wait for room instead, so only that client is slowed.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from dataclasses import dataclass, field
from typing import Any

from aiohttp import WSCloseCode, web

from server.api.errors import dumps
from server.api.messages import Message
from server.api.settings import ApiSettings

log = logging.getLogger("graspd.api.ws")

SLOW_CLIENT = WSCloseCode.POLICY_VIOLATION
MAX_QUEUED_BYTES = 4 * 1024 * 1024
"""Text waiting for one client before a pushed message drops it. Replies wait until less
than ``REPLY_ROOM_BYTES`` waits. Counted in bytes as well as in messages: a batch's reply
can be hundreds of KB, and clients that send batches without reading would otherwise park
hundreds of MB in the daemon (and its collector with them)."""
REPLY_ROOM_BYTES = 1024 * 1024


@dataclass
class StateSubscription:
    fields: list[str] | None
    period_s: float
    due: float = 0.0
    last: dict[str, Any] = field(default_factory=dict)
    seq: int = 0


class Client:
    """One websocket connection: its queue, the task that writes it, its subscriptions."""

    def __init__(
        self,
        ws: web.WebSocketResponse,
        request: web.Request,
        authed: bool,
        settings: ApiSettings,
        *,
        via_ticket: bool = False,
    ) -> None:
        self.ws = ws
        self.request = request
        self.authed = authed
        self.via_ticket = via_ticket
        """Opened by a ticket, not the token: it may not mint tickets."""
        self.peer = request.remote or "?"
        self.topics: set[str] = set()
        self.state: StateSubscription | None = None
        self.dropped: str | None = None
        self._settings = settings
        self._queue: asyncio.Queue[str] = asyncio.Queue(settings.client_queue)
        self._queued_bytes = 0
        self._reply_room = max(1, settings.client_queue // 2)
        self._room = asyncio.Event()
        self._room.set()
        self._writer = asyncio.create_task(self._write(), name=f"ws-writer-{self.peer}")
        self._closer: asyncio.Task[None] | None = None

    def send(self, text: str, *, reply: bool = False) -> bool:
        """Queue a pushed message, never waiting: a full queue drops the client (False).
        ``reply``: one that waited for room (``reply``), not held to the byte limit."""
        if self.dropped is not None:
            return False
        try:
            if not reply and self._queued_bytes + len(text) > MAX_QUEUED_BYTES:
                raise asyncio.QueueFull
            self._queue.put_nowait(text)
        except asyncio.QueueFull:
            log.warning("event=ws_dropped peer=%s reason=slow", self.peer)
            self.drop(SLOW_CLIENT, "too slow: the message queue is full")
            return False
        self._queued_bytes += len(text)
        self._update_room()
        return True

    async def reply(self, text: str) -> None:
        """Queue the reply to the client's own request once the queue is at most half full.

        Only this client's requests wait (its reader stalls, TCP pushes back on it); the
        other half of the queue stays free for telemetry, so a burst of requests from a
        client that does read is never mistaken for a client that does not.
        """
        while self.dropped is None and self._full_for_replies():
            self._room.clear()
            await self._room.wait()
        self.send(text, reply=True)

    def _full_for_replies(self) -> bool:
        return self._queue.qsize() >= self._reply_room or self._queued_bytes >= REPLY_ROOM_BYTES

    def _update_room(self) -> None:
        if not self._full_for_replies():
            self._room.set()

    def send_message(self, message: Message) -> bool:
        return self.send(dumps(message.notification()))

    async def _write(self) -> None:
        while True:
            text = await self._queue.get()
            self._queued_bytes -= len(text)
            self._update_room()
            try:
                await self.ws.send_str(text)
            except (ConnectionError, RuntimeError):
                return  # closing or gone; the reader side notices too

    def drop(self, code: int, reason: str) -> None:
        """Close the connection without waiting for the peer (idempotent)."""
        if self.dropped is not None:
            return
        self.dropped = reason
        self._room.set()  # replies waiting for room give up
        self._writer.cancel()
        self._closer = asyncio.create_task(self._close(code, reason), name=f"ws-close-{self.peer}")

    async def _close(self, code: int, reason: str) -> None:
        try:
            async with asyncio.timeout(self._settings.close_timeout_s):
                await self.ws.close(code=code, message=reason.encode()[:120])
        except (TimeoutError, ConnectionError, RuntimeError):
            pass
        finally:
            # A peer that does not read would keep a graceful close waiting for ever.
            transport = self.request.transport
            if transport is not None:
                transport.abort()

    def ended(self) -> None:
        """The connection is over: nothing more is queued, replies stop waiting for room."""
        if self.dropped is None:
            self.dropped = "closed"
        self._room.set()

    async def finish(self) -> None:
        """After the connection ended: stop the writer, wait for a close under way."""
        self.ended()
        self._writer.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self._writer
        if self._closer is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await self._closer
