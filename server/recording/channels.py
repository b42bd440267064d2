"""The channels graspd publishes, defined once: the MCAP recorder and the live Foxglove
server both read this list, so a recording and the live view have the same topics,
schemas and messages.

JSON on every channel, each with a JSON schema derived from its message dataclass
(``schema.json_schema``); Foxglove's own schema names where Foxglove has one (its panels
recognise them by name), ``graspd.*`` otherwise.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

from server.recording.messages import (
    CompressedImage,
    DeviceStateMessage,
    GraspEventMessage,
    OutcomeMessage,
    RepetitionMessage,
)
from server.recording.scene_messages import FrameTransform, SceneUpdate
from server.recording.schema import json_schema

SIDES = ("left", "right")
DEVICE_STATE = "/devices/state"
GRASP_EVENT = "/grasp/event"
GRASP_REPETITION = "/grasp/repetition"
GRASP_OUTCOME = "/grasp/outcome"
TF = "/tf"
SCENE = "/scene"


def camera_topic(side: str) -> str:
    return f"/camera/{side}"


@dataclass(frozen=True)
class ChannelSpec:
    """A topic and what its messages are."""

    topic: str
    """Foxglove's topic name (``/camera/left``)."""
    message: type
    """The message dataclass."""
    schema_name: str
    """The schema's name (``foxglove.CompressedImage``: Foxglove's own, so its panels know it)."""

    def schema_data(self) -> bytes:
        """The JSON schema, as both sinks register it."""
        return json.dumps(json_schema(self.message, self.schema_name)).encode()


CHANNELS = [
    ChannelSpec(DEVICE_STATE, DeviceStateMessage, "graspd.DeviceState"),
    ChannelSpec(GRASP_EVENT, GraspEventMessage, "graspd.GraspEvent"),
    ChannelSpec(GRASP_REPETITION, RepetitionMessage, "graspd.GraspRepetition"),
    ChannelSpec(GRASP_OUTCOME, OutcomeMessage, "graspd.GraspOutcome"),
    *(ChannelSpec(camera_topic(s), CompressedImage, "foxglove.CompressedImage") for s in SIDES),
    ChannelSpec(TF, FrameTransform, "foxglove.FrameTransform"),
    ChannelSpec(SCENE, SceneUpdate, "foxglove.SceneUpdate"),
]
"""Every channel, in the order they are registered."""
