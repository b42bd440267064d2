"""The recorded messages, one dataclass per channel, and their JSON encoding.

Each channel's JSON schema is derived from its dataclass (``schema.json_schema``), so the
two cannot drift apart. Field names follow the daemon's API and events; lengths in mm,
times in Unix seconds.
"""

from __future__ import annotations

import base64
import dataclasses
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.control.events import GraspOutcome, GraspRepetition
from server.devices.events import StateEvent


@dataclass(frozen=True)
class Time:
    """Foxglove's time: whole seconds and nanoseconds since the Unix epoch."""

    sec: int
    """Whole seconds."""
    nsec: int
    """Nanoseconds past ``sec``."""

    @classmethod
    def from_ns(cls, ns: int) -> Time:
        return cls(ns // 1_000_000_000, ns % 1_000_000_000)


@dataclass(frozen=True)
class CompressedImage:
    """A camera frame as Foxglove's ``foxglove.CompressedImage``."""

    timestamp: Time
    """When the frame was exposed."""
    frame_id: str
    """The camera's name (``camera_left``, ``camera_right``)."""
    data: bytes
    """The JPEG file's bytes (base64 in JSON)."""
    format: str
    """Always ``jpeg``."""


@dataclass(frozen=True)
class DeviceStateMessage:
    """A device's state: each change, and every device's state when a file opens."""

    device: str
    """The device's configured name (``ptu_left``, ``stand``, ``arm``, ``camera_left`` ...)."""
    state: str
    """The state entered (``ready``, ``moving``, ``faulted`` ...)."""
    previous: str
    """The state left (equal to ``state`` for an initial message)."""
    fault: str | None
    """The latched fault's message, while there is one."""
    time: float
    """Unix time of the change (of the file's opening, for an initial message)."""
    initial: bool
    """The state as the file opened, not a change."""

    @classmethod
    def from_event(cls, event: StateEvent) -> DeviceStateMessage:
        return cls(
            event.device, event.state.value, event.previous.value, event.fault, event.time, False
        )


@dataclass(frozen=True)
class GraspEventMessage:
    """A grasp's start and its switch to the ballistic grasp."""

    grasp_id: str | None
    """The grasp it belongs to."""
    kind: str
    """``grasp_started`` or ``grasp_ballistic``."""
    time: float
    """Unix time it was received."""
    data: dict[str, Any]
    """The event as the control component emitted it."""


@dataclass(frozen=True)
class RepetitionMessage(GraspRepetition):
    """One look-and-move repetition: what the controller saw, estimated and commanded (the
    event's fields, ``server.control.events.GraspRepetition``), and the object it puts O at."""

    object_mm: list[float]
    """The estimated object O: ``arm_mm + estimate_mm``."""

    @classmethod
    def from_event(cls, data: dict[str, Any]) -> RepetitionMessage:
        arm = [float(v) for v in data["arm_mm"]]
        est = [float(v) for v in data["estimate_mm"]]
        return cls(
            id=str(data["id"]),
            time=float(data["time"]),
            repetition=int(data["repetition"]),
            arm_mm=arm,
            estimate_mm=est,
            error_mm=[float(v) for v in data["error_mm"]],
            command_mm=[float(v) for v in data["command_mm"]],
            reached=bool(data["reached"]),
            compute_ms=float(data.get("compute_ms", 0.0)),
            object_mm=[a + e for a, e in zip(arm, est, strict=True)],
        )


@dataclass(frozen=True)
class OutcomeMessage(GraspOutcome):
    """How a grasp ended (the event's fields, ``server.control.events.GraspOutcome``)."""

    @classmethod
    def from_event(cls, data: dict[str, Any]) -> OutcomeMessage:
        final, outcome = data.get("final_error_mm"), data.get("outcome")
        return cls(
            id=str(data["id"]),
            time=float(data.get("time") or data.get("ended") or data["started"]),
            outcome=None if outcome is None else str(outcome),
            reason=data.get("reason"),
            repetitions=int(data.get("repetitions") or 0),
            final_error_mm=None if final is None else [float(v) for v in final],
            started=float(data["started"]),
            ended=data.get("ended"),
        )


def encode(message: Any) -> bytes:
    """A message dataclass as compact JSON."""
    return json.dumps(dataclasses.asdict(message), default=_default, separators=(",", ":")).encode()


def _default(value: Any) -> Any:
    if isinstance(value, bytes):
        return base64.b64encode(value).decode("ascii")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"cannot encode {type(value).__name__} as JSON")
