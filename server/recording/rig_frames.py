"""The rig as Foxglove frames and scene entities: pure functions of what the daemon knows.

Frames (parent → child; the robot frame R is ``robot``, on the table's plane):

- ``world → robot``: the robot's base (identity: R is the world here).
- ``robot → arm``: the arm turned about its base toward the reported gripper (the Movemaster
  has no wrist yaw, so the gripper points radially); ``arm → gripper``: the reported P.
- ``robot → estimate_gripper`` and ``robot → estimate_object``: P and O = P + estimate at the
  grasp's last look (the controller's own numbers).
- Simulated only, from the truth: ``robot → stand``, ``stand → head_left|right`` (the pan-tilt
  unit's orientation; placed at the camera's optical centre, since the truth gives no axes'
  crossing), ``head → camera_left|right`` (the camera's rest orientation and mounting roll:
  the optical frame, x right, y down, z forward, which the images' ``frame_id`` names),
  ``robot → truth_gripper``, ``robot → truth_object``.

The controller knows neither the stand nor the cameras, so with real hardware those frames
are absent rather than guessed. The scene has an ``estimate`` entity (P, O, the reference
point and the path of P over the looks) and, simulated, a ``truth`` entity (true gripper,
jaws, object), translucent, like the 3-D view's layers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.recording.messages import RepetitionMessage, Time
from server.recording.scene_messages import (
    IDENTITY,
    Color,
    CubePrimitive,
    FrameTransform,
    KeyValuePair,
    LinePrimitive,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Vector3,
)

ROOT = "world"
ROBOT = "robot"
SIDES = ("left", "right")
FOREVER = Time(0, 0)

P_COLOR = Color(1.0, 0.59, 0.0, 1.0)
O_COLOR = Color(0.9, 0.16, 0.78, 1.0)
REF_COLOR = Color(1.0, 0.9, 0.0, 1.0)
TRUE_P_COLOR = Color(0.35, 0.86, 0.47, 0.35)
TRUE_O_COLOR = Color(0.47, 0.9, 1.0, 0.35)


def metres(v_mm: Any) -> Vector3:
    x, y, z = (float(c) / 1000.0 for c in v_mm)
    return Vector3(x, y, z)


def yaw(angle_rad: float) -> Quaternion:
    return Quaternion(0.0, 0.0, math.sin(angle_rad / 2), math.cos(angle_rad / 2))


def quaternion(rotation: Any) -> Quaternion:
    """A rotation matrix as a unit quaternion (the largest-component branch, stable)."""
    m = np.asarray(rotation, float)
    t = float(np.trace(m))
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        q = (
            (m[2, 1] - m[1, 2]) / s,
            (m[0, 2] - m[2, 0]) / s,
            (m[1, 0] - m[0, 1]) / s,
            s / 4,
        )
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-12))
        v = [0.0, 0.0, 0.0]
        v[i] = s / 4
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    norm = math.sqrt(sum(c * c for c in q))
    x, y, z, w = (float(c) / norm for c in q)
    return Quaternion(x, y, z, w)


def _rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _head_rotation(pan: float, tilt: float) -> np.ndarray:
    """The pan-tilt unit's rotation in the stand frame: pan about x, then tilt about −y."""
    cp, sp, ct, st = math.cos(pan), math.sin(pan), math.cos(-tilt), math.sin(-tilt)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    ry = np.array([[ct, 0.0, st], [0.0, 1.0, 0.0], [-st, 0.0, ct]])
    return rx @ ry


def _tf(stamp: Time, parent: str, child: str, t: Vector3, r: Quaternion) -> FrameTransform:
    return FrameTransform(stamp, parent, child, t, r)


def frame_transforms(
    stamp: Time,
    arm_mm: Sequence[float] | None,
    last: RepetitionMessage | None,
    truth: dict[str, Any] | None,
) -> list[FrameTransform]:
    """Every frame the daemon can place now (see the module's list)."""
    zero = Vector3(0.0, 0.0, 0.0)
    out = [_tf(stamp, ROOT, ROBOT, zero, IDENTITY)]
    if arm_mm is not None:
        x, y, z = (float(c) for c in arm_mm)
        out.append(_tf(stamp, ROBOT, "arm", zero, yaw(math.atan2(y, x))))
        out.append(_tf(stamp, "arm", "gripper", metres((math.hypot(x, y), 0.0, z)), IDENTITY))
    if last is not None:
        out.append(_tf(stamp, ROBOT, "estimate_gripper", metres(last.arm_mm), IDENTITY))
        out.append(_tf(stamp, ROBOT, "estimate_object", metres(last.object_mm), IDENTITY))
    if truth is not None:
        out.extend(_truth_frames(stamp, truth))
    return out


def _truth_frames(stamp: Time, truth: dict[str, Any]) -> list[FrameTransform]:
    st, g = truth["stand"], truth["gripper"]
    r_stand = _rot_z(float(st["yaw_rad"]))
    origin = np.array([float(st["x_mm"]), float(st["y_mm"]), 0.0])
    out = [
        _tf(stamp, ROBOT, "stand", metres(origin), yaw(float(st["yaw_rad"]))),
        _tf(stamp, ROBOT, "truth_gripper", metres(g["position_mm"]), yaw(float(g["yaw_rad"]))),
    ]
    centroid = truth["object"]["centroid_mm"]
    if centroid is not None:
        out.append(_tf(stamp, ROBOT, "truth_object", metres(centroid), IDENTITY))
    for side in SIDES:
        cam = truth["cameras"][side]
        pan, tilt = truth["ptu"][side]
        r_head = _head_rotation(float(pan), float(tilt))
        centre_s = r_stand.T @ (np.asarray(cam["centre_mm"], float) - origin)
        # What is left of the camera's rotation once the head's is taken out: the rest pose
        # (looking down at pan = tilt = 0) and the mounting roll.
        r_cam = r_head.T @ r_stand.T @ np.asarray(cam["rotation"], float)
        out.append(_tf(stamp, "stand", f"head_{side}", metres(centre_s), quaternion(r_head)))
        out.append(
            _tf(stamp, f"head_{side}", f"camera_{side}", Vector3(0, 0, 0), quaternion(r_cam))
        )
    return out


def _ball(centre_mm: Any, diameter_m: float, color: Color) -> SpherePrimitive:
    d = Vector3(diameter_m, diameter_m, diameter_m)
    return SpherePrimitive(Pose(metres(centre_mm), IDENTITY), d, color)


def scene_update(
    stamp: Time,
    grasp_id: str | None,
    path: Sequence[RepetitionMessage],
    truth: dict[str, Any] | None,
) -> SceneUpdate:
    """The ``estimate`` entity (empty before a grasp's first look) and, simulated, ``truth``."""
    meta = [] if grasp_id is None else [KeyValuePair("grasp_id", grasp_id)]
    estimate = SceneEntity(stamp, ROBOT, "estimate", FOREVER, False, meta)
    if path:
        last = path[-1]
        reference = np.add(last.arm_mm, last.error_mm)
        estimate.spheres.extend(
            [
                _ball(last.arm_mm, 0.012, P_COLOR),
                _ball(last.object_mm, 0.015, O_COLOR),
                _ball(reference, 0.008, REF_COLOR),
            ]
        )
        if len(path) >= 2:
            points = [metres(r.arm_mm) for r in path]
            origin = Pose(Vector3(0, 0, 0), IDENTITY)
            estimate.lines.append(LinePrimitive(0, origin, 0.002, False, points, P_COLOR))
    entities = [estimate]
    if truth is not None:
        entities.append(_truth_entity(stamp, truth))
    return SceneUpdate([], entities)


def _truth_entity(stamp: Time, truth: dict[str, Any]) -> SceneEntity:
    g, obj = truth["gripper"], truth["object"]
    p = np.asarray(g["position_mm"], float)
    entity = SceneEntity(stamp, ROBOT, "truth", FOREVER, False)
    entity.spheres.append(_ball(p, 0.01, TRUE_P_COLOR))
    # The jaws' block: stripes on top (at P), jaws reaching 18 mm down.
    jaws = Pose(metres(p - (0.0, 0.0, 9.0)), yaw(float(g["yaw_rad"])))
    size = metres((34.0, float(g["opening_mm"]) + 8.0, 18.0))
    entity.cubes.append(CubePrimitive(jaws, size, TRUE_P_COLOR))
    if obj["centroid_mm"] is not None:
        entity.spheres.append(_ball(obj["centroid_mm"], 0.015, TRUE_O_COLOR))
    return entity
