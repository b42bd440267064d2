"""Configuration of one Feetech servo bus (one USB adapter, many servos)."""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_BAUDRATE = 1_000_000
"""The STS3215's factory setting, and the SDK's default."""


@dataclass(frozen=True)
class FeetechBusConfig:
    port: str
    """Device path (``/dev/serial/by-id/...``) or pyserial URL."""
    baudrate: int = DEFAULT_BAUDRATE
    timeout_s: float = 0.1
    """Per transaction. A servo answers within about a millisecond at 1 Mbaud; the margin is
    for USB adapters' latency timers and a loaded host."""
    retries: int = 2
    """Extra attempts for reads and pings only: a write that may move is never re-sent."""

    def __post_init__(self) -> None:
        if self.baudrate <= 0:
            raise ValueError(f"baudrate must be > 0, got {self.baudrate}")
        if self.timeout_s <= 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s}")
        if self.retries < 0:
            raise ValueError(f"retries must be >= 0, got {self.retries}")
