"""MCAP recording: a grasp's file read back, a file never closed, one file per grasp."""

from __future__ import annotations

import asyncio
import base64
import json
import re
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from mcap.reader import make_reader
from rig_support import embedded_daemon

from server.daemon.config import DaemonConfig
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.recording import CHANNELS, Recorder, read_messages

TOPICS = {
    "/devices/state",
    "/grasp/event",
    "/grasp/repetition",
    "/grasp/outcome",
    "/camera/left",
    "/camera/right",
    "/tf",
    "/scene",
}


@pytest.fixture
async def daemon():
    async with embedded_daemon() as rig:
        yield rig


async def _grasp(ctl: ControlService):
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.repetitions, record.reason
    return record


async def test_a_grasp_file_reads_back_with_its_channels_and_counts(daemon, tmp_path) -> None:
    sup, ctl = daemon
    rec = Recorder(sup, ctl, tmp_path)
    await rec.start()
    try:
        record = await _grasp(ctl)
        await rec.drain()
        assert rec.current is None  # closed at the outcome
    finally:
        await rec.close()
    [path] = rec.files
    assert path.parent == tmp_path
    assert re.fullmatch(rf"\d{{8}}T\d{{6}}\.\d{{3}}Z-grasp-{record.id}\.mcap", path.name)

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == TOPICS
        for ch in channels.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        cam_schema = summary.schemas[channels["/camera/left"].schema_id]
        assert cam_schema.name == "foxglove.CompressedImage"
        props = json.loads(cam_schema.data)["properties"]
        assert props["data"] == {"type": "string", "contentEncoding": "base64"}
        assert set(props["timestamp"]["properties"]) == {"sec", "nsec"}
        counts = {
            t: summary.statistics.channel_message_counts.get(c.id, 0) for t, c in channels.items()
        }
        messages = [(ch.topic, json.loads(m.data)) for _, ch, m in reader.iter_messages()]

    assert counts["/grasp/repetition"] == len(record.repetitions)
    assert counts["/grasp/outcome"] == 1
    assert counts["/camera/left"] >= 1 and counts["/camera/right"] >= 1
    reps = [m for t, m in messages if t == "/grasp/repetition"]
    assert [r["repetition"] for r in reps] == list(range(1, len(record.repetitions) + 1))
    first = record.repetitions[0]
    assert reps[0]["arm_mm"] == first["arm_mm"] and reps[0]["command_mm"] == first["command_mm"]
    assert np.allclose(reps[0]["object_mm"], np.add(first["arm_mm"], first["estimate_mm"]))
    [outcome] = [m for t, m in messages if t == "/grasp/outcome"]
    assert outcome["id"] == record.id and outcome["outcome"] == record.outcome
    # Every device's state as the file opened, then the changes the grasp made (arm moves).
    states = [m for t, m in messages if t == "/devices/state"]
    assert {s["device"] for s in states if s["initial"]} == set(sup.devices)
    assert any(s["device"] == "arm" and s["state"] == "moving" for s in states)
    # A frame is a JPEG of the camera's image.
    frame = next(m for t, m in messages if t == "/camera/left")
    assert frame["format"] == "jpeg" and frame["frame_id"] == "camera_left"
    img = cv2.imdecode(np.frombuffer(base64.b64decode(frame["data"]), np.uint8), 0)
    assert img.shape == (576, 768)
    # The rig's frames and the scene: the estimate of the last look and the truth layer.
    children = {m["child_frame_id"] for t, m in messages if t == "/tf"}
    assert {"gripper", "estimate_object", "camera_left", "camera_right", "stand"} <= children
    scenes = [m for t, m in messages if t == "/scene"]
    assert {e["id"] for e in scenes[-1]["entities"]} == {"estimate", "truth"}
    assert any(e["id"] == "estimate" and e["spheres"] for s in scenes for e in s["entities"])


async def test_a_file_never_closed_keeps_all_but_the_last_second(daemon, tmp_path) -> None:
    sup, ctl = daemon
    rec = Recorder(sup, ctl, tmp_path / "all", mode="all")
    await rec.start()
    try:
        record = await _grasp(ctl)
        await asyncio.sleep(1.2)
        # The crash: the file as the operating system holds it now, never finished.
        crash_ns = time.time_ns()
        cut = tmp_path / "crashed.mcap"
        assert rec.current is not None
        cut.write_bytes(rec.current.read_bytes())
    finally:
        await rec.close()

    with open(cut, "rb") as f, pytest.raises(Exception):  # noqa: B017 -- no footer, no summary
        make_reader(f).get_summary()
    msgs = list(read_messages(cut))
    by_topic = Counter(m.topic for m in msgs)
    assert by_topic["/grasp/repetition"] == len(record.repetitions)
    assert by_topic["/grasp/outcome"] == 1
    # Frames keep coming in 'all' mode: the file holds them up to about a second ago.
    assert max(m.log_time_ns for m in msgs) > crash_ns - 1_000_000_000
    assert by_topic["/camera/left"] >= 5

    # Cut inside a record: everything before it still reads.
    data = cut.read_bytes()
    cut.write_bytes(data[: len(data) - 1000])
    assert 0 < len(list(read_messages(cut))) < len(msgs)
    # The file itself, closed, is complete and indexed.
    with open(rec.files[0], "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and {c.topic for c in summary.channels.values()} == TOPICS


class FakeControl:
    def __init__(self) -> None:
        self.listeners: list[Callable[[str, dict[str, Any]], None]] = []

    def subscribe(self, listener: Callable[[str, dict[str, Any]], None]) -> Callable[[], None]:
        self.listeners.append(listener)
        return lambda: self.listeners.remove(listener)

    def emit(self, kind: str, data: dict[str, Any]) -> None:
        for listener in list(self.listeners):
            listener(kind, data)


def _fake_grasp(control: FakeControl, grasp_id: str, repetitions: int) -> None:
    control.emit("grasp_started", {"id": grasp_id, "method": "paper"})
    reps = []
    for n in range(1, repetitions + 1):
        rep = {
            "repetition": n,
            "time": time.time(),
            "arm_mm": [250.0, 0.0, 200.0],
            "estimate_mm": [50.0, 0.0, -150.0],
            "error_mm": [10.0, 0.0, -150.0],
            "command_mm": [6.0, 0.0, -90.0],
            "reached": n == repetitions,
            "compute_ms": 1.0,
        }
        reps.append(rep)
        control.emit("grasp_repetition", {"id": grasp_id, **rep})
    control.emit("grasp_ballistic", {"size_mm": 15.0, "opening_mm": 22.0})
    outcome = {"id": grasp_id, "outcome": "succeeded", "reason": "held", "started": time.time()}
    control.emit("grasp_outcome", {**outcome, "ended": time.time(), "repetitions": len(reps)})


async def test_one_file_per_grasp(tmp_path: Path) -> None:
    sup = Supervisor(DaemonConfig(), devices=[])
    await sup.start()
    control = FakeControl()
    rec = Recorder(sup, control, tmp_path)  # type: ignore[arg-type]
    await rec.start()
    try:
        assert rec.current is None  # nothing is recorded between grasps
        _fake_grasp(control, "aaa", 3)
        _fake_grasp(control, "bbb", 5)
        await rec.drain()
    finally:
        await rec.close()
    assert [p.name.split("-grasp-")[1] for p in rec.files] == ["aaa.mcap", "bbb.mcap"]
    for path, n in zip(rec.files, (3, 5), strict=True):
        topics = Counter(m.topic for m in read_messages(path))
        assert topics["/grasp/repetition"] == n
        assert topics["/grasp/event"] == 2 and topics["/grasp/outcome"] == 1


def test_channels_are_the_documented_ones() -> None:
    assert {c.topic for c in CHANNELS} == TOPICS
