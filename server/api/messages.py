"""The telemetry messages a websocket client receives, as JSON-RPC notifications.

Each is a dataclass whose fields are the notification's ``params``; ``METHOD`` names the
notification and ``TOPIC`` the subscription that receives it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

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
class DeviceState(Message):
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


@dataclass(frozen=True)
class GraspStarted(Message):
    METHOD = "notify_grasp_started"
    TOPIC = "grasp"

    id: str
    """The grasp's id (``GET grasp/{id}``)."""
    method: str | None
    """How the reach is estimated: paper, lsq or adaptive."""
    time: float
    """Unix time it started."""


@dataclass(frozen=True)
class GraspRepetition(Message):
    METHOD = "notify_grasp_repetition"
    TOPIC = "grasp"

    id: str
    """The grasp's id."""
    repetition: int
    """Counts the look-and-move steps from 1."""
    time: float
    """Unix time of the look."""
    arm_mm: list[float]
    """Where the arm reported the gripper point P (robot frame, mm)."""
    estimate_mm: list[float]
    """The estimated displacement from P to the object (mm)."""
    error_mm: list[float]
    """The estimated error to the reference point per axis x, y, z (mm)."""
    command_mm: list[float]
    """The relative move commanded for this step (mm)."""
    reached: bool
    """Every axis within tolerance: the ballistic grasp follows."""
    compute_ms: float
    """Time the estimate took."""


@dataclass(frozen=True)
class GraspBallistic(Message):
    METHOD = "notify_grasp_ballistic"
    TOPIC = "grasp"

    id: str | None
    """The grasp's id."""
    size_mm: float | None
    """The object's estimated size across the jaws (null: not measured)."""
    opening_mm: float
    """The jaw opening set before closing."""
    time: float
    """Unix time the ballistic phase began."""


@dataclass(frozen=True)
class GraspOutcome(Message):
    METHOD = "notify_grasp_outcome"
    TOPIC = "grasp"

    id: str
    """The grasp's id."""
    outcome: str | None
    """succeeded, failed, lost_target, unreachable, timed_out, cancelled or faulted."""
    reason: str | None
    """Why, in words."""
    repetitions: int
    """Look-and-move steps it took."""
    final_error_mm: list[float] | None
    """The estimated per-axis error to the reference point when the loop stopped."""
    started: float
    """Unix time it started."""
    ended: float | None
    """Unix time it ended."""


GRASP_MESSAGES: dict[str, type[Message]] = {
    "grasp_started": GraspStarted,
    "grasp_repetition": GraspRepetition,
    "grasp_ballistic": GraspBallistic,
    "grasp_outcome": GraspOutcome,
}
"""ControlService's event kinds and the messages they go out as."""

TOPICS = ("state", "grasp", "events")
