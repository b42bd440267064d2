"""What goes on the channels, taken from the daemon: shared by the recorder and the live
Foxglove server, so that both say the same thing.

Everything here runs on the event loop except ``compressed_image`` (JPEG encoding), which
each sink runs in a thread of its own.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import cv2

from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.camera.base import CameraBase
from server.devices.camera.frame import Frame
from server.recording.channels import (
    GRASP_EVENT,
    GRASP_OUTCOME,
    GRASP_REPETITION,
    SCENE,
    SIDES,
    TF,
)
from server.recording.messages import (
    CompressedImage,
    DeviceStateMessage,
    GraspEventMessage,
    OutcomeMessage,
    RepetitionMessage,
    Time,
)
from server.recording.rig_frames import frame_transforms, scene_update

Published = tuple[str, Any, float]
"""A topic, its message and the Unix time it is logged at."""


@dataclass
class GraspTrack:
    """The current (or last) grasp as its events told it: its id and its looks."""

    grasp_id: str | None = None
    """None before the first grasp."""
    path: list[RepetitionMessage] = field(default_factory=list)
    """Its repetitions so far, in order."""
    running: bool = False
    """Between its start and its outcome."""

    def on_control(self, kind: str, data: dict[str, Any]) -> list[Published]:
        """Follow one control event; the messages it makes, for the grasp channels."""
        now = time.time()
        if kind == "grasp_started":
            self.grasp_id, self.path, self.running = str(data["id"]), [], True
            return [(GRASP_EVENT, GraspEventMessage(self.grasp_id, kind, now, dict(data)), now)]
        if kind == "grasp_ballistic":
            return [(GRASP_EVENT, GraspEventMessage(self.grasp_id, kind, now, dict(data)), now)]
        if kind == "grasp_repetition":
            msg = RepetitionMessage.from_event(data)
            self.path.append(msg)
            return [(GRASP_REPETITION, msg, msg.time)]
        if kind == "grasp_outcome":
            self.running = False
            return [(GRASP_OUTCOME, OutcomeMessage.from_event(data), now)]
        return []


def device_states(supervisor: Supervisor, now: float) -> list[DeviceStateMessage]:
    """Every device's state now, as initial messages (a file's or a client's start)."""
    return [
        DeviceStateMessage(name, d.state.value, d.state.value, d.fault, now, True)
        for name, d in supervisor.devices.items()
    ]


def rig_messages(supervisor: Supervisor, grasp: GraspTrack, now: float) -> list[Published]:
    """The frames (one ``/tf`` message each) and the scene, as they are now."""
    stamp = Time.from_ns(int(now * 1e9))
    arm = supervisor.find(names.ARM, ArmBase)
    arm_mm = None
    if arm is not None:
        pose = arm.pose()
        xyz = (pose.get("x_mm"), pose.get("y_mm"), pose.get("z_mm"))
        arm_mm = None if any(v is None for v in xyz) else [float(v) for v in xyz if v is not None]
    # Truth only from the simulated rig, and only for the truth frames and entity.
    truth = supervisor.rig.truth().as_dict() if supervisor.rig is not None else None
    last = grasp.path[-1] if grasp.path else None
    out: list[Published] = [(TF, tf, now) for tf in frame_transforms(stamp, arm_mm, last, truth)]
    out.append((SCENE, scene_update(stamp, grasp.grasp_id, grasp.path, truth), now))
    return out


def new_frames(supervisor: Supervisor, last_seq: dict[str, int]) -> list[tuple[str, Frame]]:
    """Each camera's latest frame if it is newer than the one in ``last_seq`` (updated)."""
    out = []
    for side in SIDES:
        cam = supervisor.find(names.camera(side), CameraBase)
        frame = cam.latest() if cam is not None else None
        if frame is None or last_seq.get(side) == frame.seq:
            continue
        last_seq[side] = frame.seq
        out.append((side, frame))
    return out


def exposure_unix(frame: Frame) -> float:
    """The frame's exposure on the wall clock (frames are stamped by the monotonic one)."""
    return time.time() - (time.monotonic() - frame.t_exposure)


def compressed_image(frame: Frame, exposed: float, quality: int) -> CompressedImage:
    """The frame as a JPEG message (CPU work: not on the event loop)."""
    ok, jpeg = cv2.imencode(".jpg", frame.image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for {frame.camera}")
    return CompressedImage(Time.from_ns(int(exposed * 1e9)), frame.camera, jpeg.tobytes(), "jpeg")
