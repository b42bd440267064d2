"""The rig's Foxglove frames: composed along the tree, they put each camera and the gripper
where the truth and the arm's report say."""

from __future__ import annotations

import json
import math

import numpy as np

from server.recording.channels import CHANNELS
from server.recording.messages import RepetitionMessage, Time, encode
from server.recording.rig_frames import frame_transforms, quaternion, scene_update
from server.recording.scene_messages import FrameTransform
from server.sim.rig import SimRig


def _matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _in_root(tfs: list[FrameTransform], frame: str) -> tuple[np.ndarray, np.ndarray]:
    """The frame's rotation and origin (mm) in ``world``, following parents."""
    by_child = {t.child_frame_id: t for t in tfs}
    rot, pos = np.eye(3), np.zeros(3)
    while frame in by_child:
        t = by_child[frame]
        r = _matrix(t.rotation)
        tr = 1000 * np.array([t.translation.x, t.translation.y, t.translation.z])
        rot, pos = r @ rot, r @ pos + tr
        frame = t.parent_frame_id
    assert frame == "world"
    return rot, pos


def _rep(arm, est, err) -> RepetitionMessage:
    return RepetitionMessage.from_event(
        {"id": "g1", "repetition": 1, "time": 0.0, "arm_mm": arm, "estimate_mm": est,
         "error_mm": err, "command_mm": [0, 0, 0], "reached": False}
    )  # fmt: skip


def test_quaternions_round_trip_every_branch() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        q *= np.sign(np.linalg.det(q))
        assert np.allclose(_matrix(quaternion(q)), q, atol=1e-9)
    for r in (np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0]), np.diag([-1.0, -1.0, 1.0])):
        assert np.allclose(_matrix(quaternion(r)), r)


def test_the_frames_place_cameras_gripper_and_estimates_where_they_are() -> None:
    rig = SimRig(seed=2)
    truth = rig.truth().as_dict()
    arm = [250.0, 40.0, 180.0]
    rep = _rep(arm, [30.0, -5.0, -120.0], [-10.0, -5.0, -120.0])
    tfs = frame_transforms(Time(1, 0), arm, rep, truth)
    children = [t.child_frame_id for t in tfs]
    assert len(children) == len(set(children))
    assert set(children) == {
        "robot", "arm", "gripper", "estimate_gripper", "estimate_object", "stand",
        "head_left", "head_right", "camera_left", "camera_right", "truth_gripper",
        "truth_object",
    }  # fmt: skip
    for side in ("left", "right"):
        cam = truth["cameras"][side]
        rot, pos = _in_root(tfs, f"camera_{side}")
        assert np.allclose(pos, cam["centre_mm"], atol=1e-6)
        assert np.allclose(rot, cam["rotation"], atol=1e-9)
    rot, pos = _in_root(tfs, "gripper")
    assert np.allclose(pos, arm)
    assert math.isclose(math.atan2(rot[1, 0], rot[0, 0]), math.atan2(arm[1], arm[0]))
    assert np.allclose(_in_root(tfs, "estimate_object")[1], [280.0, 35.0, 60.0])
    assert np.allclose(_in_root(tfs, "truth_object")[1], truth["object"]["centroid_mm"])
    # With real hardware (no truth) only what the controller knows.
    assert {t.child_frame_id for t in frame_transforms(Time(1, 0), arm, None, None)} == {
        "robot", "arm", "gripper"
    }  # fmt: skip


def test_the_scene_and_transforms_match_their_schemas() -> None:
    schemas = {c.schema_name: json.loads(c.schema_data()) for c in CHANNELS}
    rig = SimRig(seed=2)
    rep = _rep([250.0, 40.0, 180.0], [30.0, -5.0, -120.0], [-10.0, -5.0, -120.0])
    update = scene_update(Time(1, 0), "g1", [rep, rep], rig.truth().as_dict())
    assert [e.id for e in update.entities] == ["estimate", "truth"]
    doc = json.loads(encode(update))
    entity = doc["entities"][0]
    assert len(entity["spheres"]) == 3 and entity["lines"][0]["type"] == 0
    schema = schemas["foxglove.SceneUpdate"]
    entity_schema = schema["properties"]["entities"]["items"]
    assert set(entity) == set(entity_schema["required"])
    assert set(entity_schema["properties"]["spheres"]["items"]["required"]) == {"pose", "size",
                                                                               "color"}  # fmt: skip
    tf = json.loads(encode(frame_transforms(Time(1, 0), None, None, None)[0]))
    assert set(tf) == set(schemas["foxglove.FrameTransform"]["required"])
    assert set(tf["rotation"]) == {"x", "y", "z", "w"}
