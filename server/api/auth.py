"""The bearer token, scoped one-shot tickets, and the brake on guessing.

Mutating routes need ``Authorization: Bearer <token>``. Browsers cannot set headers on a
websocket or an ``<img>`` stream, so ``POST auth/ticket`` (with the token) hands out a
ticket that ``?token=`` accepts once, within ``ttl_s``, on the one route it was asked for
(``scope``): the token itself never appears in a URL, where logs and histories would keep
it, and a ticket leaked from a camera URL opens that camera and nothing else. A credential
that is presented but wrong is refused even on open routes, so a client learns of its
mistake at once; a peer that presents too many wrong ones is refused (429) for a while.
"""

from __future__ import annotations

import hmac
import logging
import math
import secrets
import time
from collections import OrderedDict, deque

from aiohttp import web

from server.api.errors import ApiError, unauthorized
from server.logs import quote

log = logging.getLogger("graspd.api.auth")

MAX_TICKETS = 1000
"""Outstanding tickets kept; beyond that the oldest go (a flood cannot grow memory)."""
MAX_PEERS = 4096
"""Peers whose failures are remembered; beyond that the longest quiet go."""
SCOPES = (
    "ws",
    "cameras/left/stream",
    "cameras/right/stream",
    "cameras/left/snapshot",
    "cameras/right/snapshot",
)
"""What a ticket may open: the route under /api/v1 it was asked for."""
MIN_TOKEN_BITS = 128
MAKE_TOKEN = 'python -c "import secrets; print(secrets.token_urlsafe(32))"'


def token_bits(token: str) -> float:
    """At most how many bits of entropy ``token`` holds: its length times log2 of the smallest
    usual alphabet it is drawn from (hex, base64url, printable ASCII, else any character).

    An upper bound: a long word is counted as random letters. It catches what matters, a
    token too short or from too small an alphabet to resist guessing.
    """
    if not token:
        return 0.0
    alphabets = (
        set("0123456789abcdef"),
        set("0123456789ABCDEF"),
        set("0123456789"),
        set("abcdefghijklmnopqrstuvwxyz"),
        set("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789abcdefghijklmnopqrstuvwxyz-_"),
        {chr(c) for c in range(0x21, 0x7F)},
    )
    size = next((len(a) for a in alphabets if set(token) <= a), 1 << 16)
    distinct = len(set(token))
    if distinct < 8:  # 'aaaa...', 'abab...': no stronger than their few characters allow
        size = min(size, distinct)
    return len(token) * math.log2(size)


def weak_token(token: str, where: str) -> str | None:
    """Why ``token`` may not guard a daemon bound to ``where`` (beyond loopback), or None."""
    bits = token_bits(token)
    if bits >= MIN_TOKEN_BITS:
        return None
    return (
        f"refusing to bind {where} with a token of at most {bits:.0f} bits: beyond loopback "
        f"it needs {MIN_TOKEN_BITS} or more. Make one with: {MAKE_TOKEN}"
    )


class Auth:
    def __init__(
        self,
        token: str | None,
        ttl_s: float = 30.0,
        *,
        max_failures: int = 10,
        window_s: float = 60.0,
    ) -> None:
        self.token = token
        self.ttl_s = ttl_s
        self.max_failures = max_failures
        self.window_s = window_s
        self._tickets: OrderedDict[str, tuple[float, str]] = OrderedDict()
        self._failures: OrderedDict[str, deque[float]] = OrderedDict()

    @property
    def enabled(self) -> bool:
        return self.token is not None

    def check_bearer(self, header: str | None) -> bool | None:
        """True: the right token; False: a wrong one; None: no Authorization header."""
        if header is None:
            return None
        assert self.token is not None
        scheme, _, given = header.strip().partition(" ")
        # Header bytes that are not ASCII arrive as surrogates: no token has them.
        raw = given.strip().encode("utf-8", "surrogateescape")
        same = hmac.compare_digest(raw, self.token.encode())
        return scheme.lower() == "bearer" and same  # the scheme is case-insensitive

    # -- tickets ---------------------------------------------------------------------------

    def issue(self, scope: str = "ws") -> str:
        if scope not in SCOPES:
            raise ValueError(f"unknown ticket scope {scope!r}")
        now = time.monotonic()
        self._purge(now)
        ticket = secrets.token_urlsafe(24)
        self._tickets[ticket] = (now + self.ttl_s, scope)
        while len(self._tickets) > MAX_TICKETS:
            self._tickets.popitem(last=False)
        return ticket

    def redeem(self, ticket: str, scope: str) -> bool:
        """Whether ``ticket`` is valid for ``scope``; it is used up either way."""
        entry = self._tickets.pop(ticket, None)
        if entry is None:
            return False
        expiry, granted = entry
        return time.monotonic() <= expiry and hmac.compare_digest(granted, scope)

    def _purge(self, now: float) -> None:
        for ticket, (expiry, _) in list(self._tickets.items()):
            if expiry < now:
                del self._tickets[ticket]

    # -- failures --------------------------------------------------------------------------

    def _recent(self, peer: str, now: float) -> deque[float]:
        failures = self._failures.get(peer)
        if failures is None:
            return deque()
        while failures and failures[0] <= now - self.window_s:
            failures.popleft()
        return failures

    def _refuse_if_locked(self, peer: str) -> None:
        now = time.monotonic()
        failures = self._recent(peer, now)
        if len(failures) >= self.max_failures:
            retry = max(1, math.ceil(failures[0] + self.window_s - now))
            raise ApiError(
                429, "too_many_failures",
                f"too many wrong credentials from {peer}: try again in {retry} s",
            )  # fmt: skip

    def _failed(self, request: web.Request, what: str) -> ApiError:
        peer = request.remote or "?"
        now = time.monotonic()
        failures = self._recent(peer, now)
        failures.append(now)
        self._failures[peer] = failures
        self._failures.move_to_end(peer)
        while len(self._failures) > MAX_PEERS:
            self._failures.popitem(last=False)
        log.warning(
            "event=auth_failed peer=%s what=%s path=%s failures=%d",
            peer, what, quote(request.path[:200]), len(failures),
        )  # fmt: skip
        return unauthorized(
            "wrong bearer token"
            if what == "token"
            else "unknown, expired, used or out-of-scope ticket"
        )

    # -- requests --------------------------------------------------------------------------

    def authenticate(self, request: web.Request, *, scope: str | None = None) -> bool:
        """Whether the request carries a valid credential (``scope``: a ticket for that
        route, in ``?token=``, counts too).

        Raises 401 when it carries a wrong one, 429 when its peer has presented too many
        wrong ones lately. Without a token configured everyone is authenticated.
        """
        if not self.enabled:
            return True
        header = request.headers.get("Authorization")
        ticket = request.query.get("token") if scope is not None else None
        if header is None and ticket is None:
            return False
        self._refuse_if_locked(request.remote or "?")
        if self.check_bearer(header) is False:
            raise self._failed(request, "token")
        if ticket is not None:
            assert scope is not None
            if not self.redeem(ticket, scope):
                raise self._failed(request, "ticket")
            return True
        return header is not None


def via_ticket(request: web.Request) -> bool:
    """Whether the request was let in by a ticket (not by the token itself)."""
    return "token" in request.query and "Authorization" not in request.headers
