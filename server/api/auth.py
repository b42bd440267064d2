"""The bearer token and one-shot tickets.

Mutating routes need ``Authorization: Bearer <token>``. Browsers cannot set headers on a
websocket or an ``<img>`` stream, so ``POST auth/ticket`` (with the token) hands out a
ticket that ``?token=`` accepts once, within ``ttl_s``: the token itself never appears in a
URL, where logs and histories would keep it. A credential that is presented but wrong is
refused even on open routes, so a client learns of its mistake at once.
"""

from __future__ import annotations

import hmac
import secrets
import time
from collections import OrderedDict

from aiohttp import web

from server.api.errors import unauthorized

MAX_TICKETS = 1000
"""Outstanding tickets kept; beyond that the oldest go (a flood cannot grow memory)."""


class Auth:
    def __init__(self, token: str | None, ttl_s: float = 30.0) -> None:
        self.token = token
        self.ttl_s = ttl_s
        self._tickets: OrderedDict[str, float] = OrderedDict()

    @property
    def enabled(self) -> bool:
        return self.token is not None

    def check_bearer(self, header: str | None) -> bool | None:
        """True: the right token; False: a wrong one; None: no Authorization header."""
        if header is None:
            return None
        assert self.token is not None
        scheme, _, given = header.strip().partition(" ")
        same = hmac.compare_digest(given.strip().encode(), self.token.encode())
        return scheme.lower() == "bearer" and same  # the scheme is case-insensitive

    def issue(self) -> str:
        now = time.monotonic()
        self._purge(now)
        ticket = secrets.token_urlsafe(24)
        self._tickets[ticket] = now + self.ttl_s
        while len(self._tickets) > MAX_TICKETS:
            self._tickets.popitem(last=False)
        return ticket

    def redeem(self, ticket: str) -> bool:
        """Whether ``ticket`` is valid; it is used up either way."""
        expiry = self._tickets.pop(ticket, None)
        return expiry is not None and time.monotonic() <= expiry

    def _purge(self, now: float) -> None:
        for ticket, expiry in list(self._tickets.items()):
            if expiry < now:
                del self._tickets[ticket]

    def authenticate(self, request: web.Request, *, ticket: bool = False) -> bool:
        """Whether the request carries a valid credential (``ticket``: ``?token=`` counts).

        Raises 401 when it carries a wrong one. Without a token configured everyone is.
        """
        if not self.enabled:
            return True
        verdict = self.check_bearer(request.headers.get("Authorization"))
        if verdict is False:
            raise unauthorized("wrong bearer token")
        if ticket and "token" in request.query:
            if not self.redeem(request.query["token"]):
                raise unauthorized("unknown, expired or already used ticket")
            return True
        return bool(verdict)
