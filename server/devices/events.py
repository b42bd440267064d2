"""Device state events, published as Moonraker publishes its connection states."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

log = logging.getLogger("graspd.devices")


class DeviceState(StrEnum):
    DISCONNECTED = "disconnected"
    CONNECTING = "connecting"
    HOMING = "homing"
    READY = "ready"
    MOVING = "moving"
    FAULTED = "faulted"


@dataclass(frozen=True)
class StateEvent:
    device: str
    """The device's configured name (``ptu_left``, ``stand``, ``arm``, ``camera_left`` ...)."""
    state: DeviceState
    """The state entered."""
    previous: DeviceState
    """The state left."""
    fault: str | None = None
    """The latched fault's message, while there is one."""
    time: float = field(default_factory=time.time)
    """Unix time of the change."""


Listener = Callable[[StateEvent], None]


class EventBus:
    """Synchronous fan-out: listeners must not block (they queue work if they need to)."""

    def __init__(self) -> None:
        self._listeners: list[Listener] = []

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener)

    def publish(self, event: StateEvent) -> None:
        for listener in list(self._listeners):
            try:
                listener(event)
            except Exception:
                log.exception("state listener failed on %s", event)
