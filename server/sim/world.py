"""The world model: one truth that the emulators move and the cameras see.

The emulators own the device state (pan/tilt angles, stand axes, arm joints); the world
reads them at the instant of each frame, so that a frame shows the rig as it is while it
moves. It also owns the objects and decides, when the jaws close, whether they hold one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from server.sim.camera_model import Camera
from server.sim.head import HeadParams, camera
from server.sim.scene import (
    GripperGeometry,
    SceneObject,
    Solid,
    body_solid,
    gripper_rotation,
    gripper_solids,
    post_solid,
)


class PtuLike(Protocol):
    def pan_rad(self) -> float: ...
    def tilt_rad(self) -> float: ...


class StandLike(Protocol):
    def axes_mm(self) -> tuple[float, float, float]: ...


class PoseLike(Protocol):
    position: np.ndarray
    yaw: float
    pitch: float
    roll: float
    opening_mm: float


class ArmLike(Protocol):
    def gripper_pose(self) -> Any: ...


@dataclass
class Hold:
    """An object held in the jaws: its base centre in the gripper frame."""

    index: int
    offset: np.ndarray


@dataclass
class World:
    head: HeadParams
    ptu_left: PtuLike
    ptu_right: PtuLike
    stand: StandLike
    arm: ArmLike
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    objects: list[SceneObject] = field(default_factory=list)
    """objects[0] is the one to grasp; the rest are distractors."""
    hold: Hold | None = None
    knocked: bool = False
    """The jaws came down on the object instead of around it."""

    # -- cameras -----------------------------------------------------------------------------

    def camera(self, side: str) -> Camera:
        ptu = self.ptu_left if side == "left" else self.ptu_right
        return camera(self.head, side, ptu.pan_rad(), ptu.tilt_rad(), self.stand.axes_mm())

    # -- objects -------------------------------------------------------------------------------

    def object_base(self, index: int = 0) -> np.ndarray:
        obj = self.objects[index]
        if self.hold is not None and self.hold.index == index:
            pose = self.arm.gripper_pose()
            r = gripper_rotation(pose.yaw, pose.pitch, pose.roll)
            return np.asarray(pose.position + r @ self.hold.offset)
        return obj.position

    def object_centroid(self, index: int = 0) -> np.ndarray:
        """The object's centre of gravity (the paper's O), in R."""
        obj = self.objects[index]
        return self.object_base(index) + np.array([0.0, 0.0, obj.height / 2])

    def place_object(self, obj: SceneObject) -> None:
        self.hold = None
        self.knocked = False
        if self.objects:
            self.objects[0] = obj
        else:
            self.objects.append(obj)

    # -- solids --------------------------------------------------------------------------------

    def solids(self) -> list[Solid]:
        pose = self.arm.gripper_pose()
        out = gripper_solids(
            pose.position, pose.yaw, pose.pitch, pose.roll, pose.opening_mm, self.gripper
        )
        for i, obj in enumerate(self.objects):
            # A held object leaves its post behind.
            out += post_solid(obj)
            out.append(body_solid(obj, self.object_base(i), i == 0))
        return out

    # -- the jaws --------------------------------------------------------------------------------

    def jaw_stop(self, pose: PoseLike, target_mm: float) -> float:
        """Opening at which closing jaws stop; grasps (or knocks) the object as it happens."""
        if target_mm >= pose.opening_mm:  # opening: let go
            if self.hold is not None:
                self._drop()
            return target_mm
        if self.hold is not None or not self.objects or self.knocked:
            return target_mm
        obj = self.objects[0]
        r = gripper_rotation(pose.yaw, pose.pitch, pose.roll)
        e = r.T @ (obj.position - pose.position)  # object base in the gripper frame
        g = self.gripper
        jaw_lo = -g.jaw_height_mm
        overlap = min(0.0, e[2] + obj.height) - max(jaw_lo, e[2])
        along = abs(e[0]) <= g.jaw_length_mm / 2 - 1.0
        if overlap < 2.0 or not along:
            return target_mm  # nothing between the jaws
        half = obj.half_width
        if abs(e[1]) + half > pose.opening_mm / 2:
            self.knocked = True  # a jaw came down on the object
            return target_mm
        width = 2 * half if obj.shape == "cylinder" else self._box_width(obj, r)
        if target_mm >= width:
            return target_mm
        # Parallel jaws centre the object as they close.
        self.hold = Hold(0, np.array([e[0], 0.0, e[2]]))
        return width

    @staticmethod
    def _box_width(obj: SceneObject, r: np.ndarray) -> float:
        lateral = r[:, 1]
        c, s = np.cos(obj.yaw_rad), np.sin(obj.yaw_rad)
        ax, ay = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
        return float(abs(lateral @ ax) * obj.size_mm[0] + abs(lateral @ ay) * obj.size_mm[1])

    def _drop(self) -> None:
        assert self.hold is not None
        i = self.hold.index
        base = self.object_base(i)
        self.hold = None
        # It falls onto whatever is below: its post if still above it, else the table.
        obj = self.objects[i]
        on_post = np.hypot(*(base[:2] - obj.position[:2])) < obj.half_width
        z = obj.position[2] if on_post else 0.0
        obj.position = np.array([base[0], base[1], z])

    def holding(self) -> bool:
        return self.hold is not None

    # -- truth -----------------------------------------------------------------------------------

    def truth(self) -> dict[str, Any]:
        pose = self.arm.gripper_pose()
        cams = {}
        for side in ("left", "right"):
            cam = self.camera(side)
            k = cam.intrinsics
            cams[side] = {
                "centre_mm": cam.pose.centre.tolist(),
                "rotation": cam.pose.rotation.tolist(),
                "optical_axis": cam.pose.optical_axis.tolist(),
                "intrinsics": {"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "k1": k.k1},
            }
        st = self.head.stand
        return {
            "gripper": {
                "position_mm": np.asarray(pose.position).tolist(),
                "yaw_rad": float(pose.yaw),
                "opening_mm": float(pose.opening_mm),
            },
            "object": {
                "centroid_mm": self.object_centroid().tolist() if self.objects else None,
                "base_mm": self.object_base().tolist() if self.objects else None,
                "shape": self.objects[0].shape if self.objects else None,
                "held": self.holding(),
                "knocked": self.knocked,
            },
            "cameras": cams,
            "stand": {
                "x_mm": st.x_mm,
                "y_mm": st.y_mm,
                "yaw_rad": st.yaw_rad,
                "axes_mm": list(self.stand.axes_mm()),
            },
            "ptu": {
                "left": [self.ptu_left.pan_rad(), self.ptu_left.tilt_rad()],
                "right": [self.ptu_right.pan_rad(), self.ptu_right.tilt_rad()],
            },
        }
