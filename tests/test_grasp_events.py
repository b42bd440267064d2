"""One schema for the grasp's events: the API's and the recorder's messages are them."""

from __future__ import annotations

import dataclasses

from server.api.messages import GRASP_MESSAGES
from server.control import events
from server.recording.messages import OutcomeMessage, RepetitionMessage
from server.recording.schema import json_schema


def names(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)]


def test_every_api_grasp_notification_is_an_event_with_its_fields() -> None:
    for kind, message in GRASP_MESSAGES.items():
        event = events.KINDS[kind]
        assert issubclass(message, event)
        assert names(message) == names(event)


def test_the_recorders_channels_extend_the_events() -> None:
    assert issubclass(RepetitionMessage, events.GraspRepetition)
    assert names(RepetitionMessage) == [*names(events.GraspRepetition), "object_mm"]
    assert issubclass(OutcomeMessage, events.GraspOutcome)
    schema = json_schema(RepetitionMessage)
    assert set(schema["required"]) == set(names(RepetitionMessage))


def test_an_event_goes_to_listeners_as_its_kind_and_fields() -> None:
    rep = events.GraspRepetition(
        "g1", 1.0, 2, [1.0, 2.0, 3.0], [0.0, 0.0, 1.0], [0.1, 0.1, 0.1], [0.0, 0.0, 0.5], False, 3.0
    )
    assert rep.KIND == "grasp_repetition"
    assert RepetitionMessage.from_event(rep.data()).object_mm == [1.0, 2.0, 4.0]
