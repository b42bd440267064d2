"""What the API is told at start: the token, who may read, and the telemetry's pace."""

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

    def __post_init__(self) -> None:
        if not (math.isfinite(self.telemetry_hz) and 0 < self.telemetry_hz <= 100):
            raise ValueError("telemetry_hz must be in (0, 100]")
        if self.client_queue < 1:
            raise ValueError("client_queue must be >= 1")
        if not (math.isfinite(self.stream_fps) and self.stream_fps > 0):
            raise ValueError("stream_fps must be > 0")
        if self.token == "":
            raise ValueError("an empty token is no token: use None")

    @classmethod
    def from_server_config(cls, server: Any, token: str | None = None) -> ApiSettings:
        """From the config's [server] table; ``token`` overrides its token.

        Keys the table does not have (yet) keep their defaults, so the config can grow
        ``protect_reads``, ``cors_origins`` and ``telemetry_hz`` without a change here.
        """
        return cls(
            token=token if token is not None else (getattr(server, "token", None) or None),
            protect_reads=bool(getattr(server, "protect_reads", False)),
            cors_origins=tuple(getattr(server, "cors_origins", ()) or ()),
            telemetry_hz=float(getattr(server, "telemetry_hz", 20.0)),
        )
