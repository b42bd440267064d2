"""The telemetry messages a websocket client receives, as JSON-RPC notifications.

Each is a dataclass whose fields are the notification's ``params``; ``METHOD`` names the
notification and ``TOPIC`` the subscription that receives it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from server.control import events

M = TypeVar("M", bound="Message")


@dataclass(frozen=True)
class Message:
    METHOD: ClassVar[str]
    """The notification's JSON-RPC method."""
    TOPIC: ClassVar[str]
    """The subscription topic that receives it."""

    def notification(self) -> dict[str, Any]:
        return {"jsonrpc": "2.0", "method": self.METHOD, "params": dataclasses.asdict(self)}

    @classmethod
    def from_data(cls: type[M], data: dict[str, Any], **extra: Any) -> M:
        """From an event's dict: its fields by name, the missing ones None."""
        merged = {**data, **extra}
        return cls(**{f.name: merged.get(f.name) for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class Snapshot(Message):
    METHOD = "notify_snapshot"
    TOPIC = "*"

    topic: str
    """The subscription it starts: ``state``, ``grasp`` or ``events``."""
    time: float
    """Unix time it was taken."""
    data: Any
    """``state``: the whole state (only the subscribed fields, if any); ``grasp``: the latest
    grasp's record (null if none ran); ``events``: the latest device events, oldest first."""


@dataclass(frozen=True)
class StateUpdate(Message):
    METHOD = "notify_state_update"
    TOPIC = "state"

    time: float
    """Unix time of the state the changes bring the client to."""
    seq: int
    """Counts this client's updates from 1. There are no gaps: a client that cannot keep up
    is dropped, never skipped."""
    changes: dict[str, Any]
    """What changed since the previous message, as a JSON merge patch (RFC 7396): nested
    objects hold only the changed keys; a key that went away is null."""


@dataclass(frozen=True)
class DeviceStateChange(Message):
    METHOD = "notify_device_state"
    TOPIC = "events"

    device: str
    """The device's name (``ptu_left``, ``stand``, ``arm``, ``camera_left`` ...)."""
    state: str
    """The state entered: disconnected, connecting, homing, ready, moving or faulted."""
    previous: str
    """The state left."""
    fault: str | None
    """The latched fault's message, while there is one."""
    time: float
    """Unix time of the change."""


@dataclass(frozen=True)
class Fault(Message):
    METHOD = "notify_fault"
    TOPIC = "events"

    device: str
    """The device that latched a fault (every other moving device is halted)."""
    message: str | None
    """What went wrong, as the driver or the emergency stop put it."""
    time: float
    """Unix time the fault was latched."""


# The grasp's notifications are its events (server.control.events), fields and docs and all.


@dataclass(frozen=True)
class GraspStarted(events.GraspStarted, Message):
    METHOD = "notify_grasp_started"
    TOPIC = "grasp"


@dataclass(frozen=True)
class GraspRepetition(events.GraspRepetition, Message):
    METHOD = "notify_grasp_repetition"
    TOPIC = "grasp"


@dataclass(frozen=True)
class GraspPhase(events.GraspPhase, Message):
    METHOD = "notify_grasp_phase"
    TOPIC = "grasp"


@dataclass(frozen=True)
class GraspBallistic(events.GraspBallistic, Message):
    METHOD = "notify_grasp_ballistic"
    TOPIC = "grasp"


@dataclass(frozen=True)
class GraspOutcome(events.GraspOutcome, Message):
    METHOD = "notify_grasp_outcome"
    TOPIC = "grasp"


GRASP_MESSAGES: dict[str, type[Message]] = {
    m.KIND: m for m in (GraspStarted, GraspPhase, GraspRepetition, GraspBallistic, GraspOutcome)
}
"""ControlService's event kinds and the messages they go out as."""

TOPICS = ("state", "grasp", "events")
