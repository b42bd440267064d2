"""Who may talk to the API from a browser: the Host and Origin checks, and the headers
that keep the API's pages out of other sites' frames.

- Host: a browser sends the name it looked up. A page on ``evil.example`` whose name is
  re-pointed at this machine (DNS rebinding) would otherwise reach the API as if it were
  on the same origin. Loopback names, IP literals (they cannot be re-pointed) and the
  configured ``allowed_hosts`` pass; anything else is a 421.
- Origin (websocket only: browsers let any page open a websocket anywhere, and send the
  page's origin): the daemon's own origin, the configured ``allowed_origins`` and the CORS
  origins pass; a request without Origin is not from a browser page and passes too.
- Every response, errors and websockets included, says ``X-Frame-Options: DENY`` and
  ``frame-ancestors 'none'`` (clickjacking).
"""

from __future__ import annotations

import ipaddress
from typing import Any

from aiohttp import web
from yarl import URL

from server.api.errors import ApiError, error_response, forbidden
from server.api.settings import ApiSettings

LOOPBACK_NAMES = ("localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback")
FRAMING = {
    "X-Frame-Options": "DENY",
    "Content-Security-Policy": "frame-ancestors 'none'",
}
"""On every response; the dashboard's page has a fuller policy, frame-ancestors included."""


def _hostname(host: str) -> str:
    """The name part of a Host header value (``[::1]:8080`` -> ``::1``), lower case."""
    host = host.strip().lower()
    if host.startswith("["):
        return host[1 : host.find("]")] if "]" in host else host
    name, sep, port = host.rpartition(":")
    return name if sep and port.isdigit() and ":" not in name else host


def host_allowed(host: str | None, allowed: tuple[str, ...]) -> bool:
    if host is None or "*" in allowed:
        return True  # no Host header: not a browser (every browser sends one)
    name = _hostname(host).rstrip(".")
    if name in LOOPBACK_NAMES or name.endswith(".localhost"):
        return True
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        pass
    return any(name == a.lower().rstrip(".") for a in allowed)


def origin_allowed(request: web.Request, settings: ApiSettings) -> bool:
    origin = request.headers.get("Origin")
    if origin is None:
        return True
    listed = (*settings.allowed_origins, *settings.cors_origins)
    if "*" in listed or origin in listed:
        return True
    try:
        url = URL(origin)
    except ValueError:
        return False
    host = request.headers.get("Host")
    if url.host is None or host is None:
        return False
    # The dashboard's own page: the same host and port as the request (the scheme may
    # differ behind a proxy that ends TLS, so a port left out is the origin's default).
    return url.host.lower() == _hostname(host) and _port(host, url.port) == url.port


def _port(host: str, default: int | None) -> int | None:
    """The port of a Host header value, ``default`` when it names none."""
    tail = host.strip().rsplit("]", 1)[-1]
    _, sep, port = tail.rpartition(":")
    return int(port) if sep and port.isdigit() else default


def check_origin(request: web.Request, settings: ApiSettings) -> None:
    if not origin_allowed(request, settings):
        raise forbidden(
            "origin_refused",
            f"pages from {request.headers.get('Origin', '')[:100]!r} may not open the "
            "websocket; list the origin in [server] allowed_origins",
        )


def host_middleware(settings: ApiSettings) -> Any:
    @web.middleware
    async def check_host(request: web.Request, handler: Any) -> web.StreamResponse:
        if not host_allowed(request.headers.get("Host"), settings.allowed_hosts):
            name = request.headers.get("Host", "")[:100]
            refusal = ApiError(
                421,
                "host_refused",
                f"this daemon does not answer to the name {name!r}; list it in "
                "[server] allowed_hosts",
            )
            return error_response(refusal)
        response: web.StreamResponse = await handler(request)
        return response

    return check_host


def add_framing_headers(response: web.StreamResponse) -> None:
    for name, value in FRAMING.items():
        response.headers.setdefault(name, value)


async def on_prepare(request: web.Request, response: web.StreamResponse) -> None:
    add_framing_headers(response)
