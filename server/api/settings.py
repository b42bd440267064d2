"""What the API is told at start: the token, who may read, the telemetry's pace, and the
limits that keep the event loop responsive whatever clients send."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class ApiSettings:
    token: str | None = None
    """The bearer token mutating routes need; None: no authentication at all (tests only:
    ``graspd serve`` always has one, configured or generated)."""
    protect_reads: bool = False
    """Read routes, the websocket and the camera streams need the token (or a ticket) too."""
    cors_origins: tuple[str, ...] = ()
    """Origins a browser may call the API from; empty: CORS off (same origin only)."""
    telemetry_hz: float = 20.0
    """The fastest rate state updates go out at; a client may ask for less."""
    client_queue: int = 256
    """Messages waiting for one websocket client; a client that lets it fill is dropped."""
    heartbeat_s: float | None = 10.0
    """Websocket ping interval; no pong within half of it closes the connection."""
    ticket_ttl_s: float = 30.0
    """How long a one-shot ticket stays valid."""
    stream_fps: float = 25.0
    """Most frames a second an MJPEG stream is encoded at (the cameras run at 25)."""
    jpeg_quality: int = 80
    close_timeout_s: float = 1.0
    """How long a websocket close may wait for the peer before the connection is cut."""
    max_body_bytes: int = 64 * 1024
    allowed_origins: tuple[str, ...] = ()
    """Origins besides the daemon's own whose pages may open the websocket ("*": any)."""
    allowed_hosts: tuple[str, ...] = ()
    """Host names besides loopback names and IP addresses the API answers to ("*": any);
    a name the daemon does not know is refused (DNS rebinding)."""
    max_batch: int = 64
    """Requests one JSON-RPC batch may hold; a longer one is refused whole."""
    max_rpc_in_flight: int = 64
    """JSON-RPC requests being worked on at once over all websockets (stops excepted)."""
    max_websockets: int = 64
    """Websockets open at once; ``websocket_reserve`` of them only for token sessions."""
    websocket_reserve: int = 8
    max_connections: int = 2048
    """TCP connections held at once; beyond it the oldest idle one is closed (kept under
    the descriptor limit)."""
    header_timeout_s: float = 10.0
    """A connection that has not sent a whole request within this is closed (also the
    keep-alive time between requests)."""
    body_timeout_s: float = 10.0
    """A request body not read within this is answered 408."""
    auth_failures: int = 10
    """Wrong credentials one peer may present within ``auth_window_s``; then 429."""
    auth_window_s: float = 60.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.telemetry_hz) and 0 < self.telemetry_hz <= 100):
            raise ValueError("telemetry_hz must be in (0, 100]")
        if self.client_queue < 1:
            raise ValueError("client_queue must be >= 1")
        if not (math.isfinite(self.stream_fps) and self.stream_fps > 0):
            raise ValueError("stream_fps must be > 0")
        if self.token == "":
            raise ValueError("an empty token is no token: use None")
        for name in ("max_batch", "max_rpc_in_flight", "max_websockets", "max_connections",
                     "auth_failures"):  # fmt: skip
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1")
        if not 0 <= self.websocket_reserve < self.max_websockets:
            raise ValueError("websocket_reserve must be in [0, max_websockets)")
        for name in ("header_timeout_s", "body_timeout_s", "auth_window_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be > 0")

    @classmethod
    def from_server_config(cls, server: Any, token: str | None = None) -> ApiSettings:
        """From the config's [server] table; ``token`` overrides its token.

        Keys the table does not have keep their defaults, so the config can grow without
        a change here.
        """
        kw: dict[str, Any] = {
            "token": token if token is not None else (getattr(server, "token", None) or None),
            "protect_reads": bool(getattr(server, "protect_reads", False)),
            "cors_origins": tuple(getattr(server, "cors_origins", ()) or ()),
            "telemetry_hz": float(getattr(server, "telemetry_hz", 20.0)),
            "allowed_origins": tuple(getattr(server, "allowed_origins", ()) or ()),
            "allowed_hosts": tuple(getattr(server, "allowed_hosts", ()) or ()),
        }
        for name in ("max_connections", "max_websockets"):
            if getattr(server, name, None) is not None:
                kw[name] = int(getattr(server, name))
        return cls(**kw)
