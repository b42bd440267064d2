"""The world as the cameras see it and the experimenter measures it, over its backend.

The backend (``backend.Backend``) owns the state: joints, objects, device time. This module
turns it into cameras, the solids the renderer draws and the typed ``Truth``. The heads'
angles are read through their emulators (which add each unit's calibration zero).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from server.sim.arm import GripperPose
from server.sim.backend import Backend, ObjectPose
from server.sim.camera_model import Camera
from server.sim.head import HeadParams, camera
from server.sim.scene import (
    GripperGeometry,
    SceneObject,
    Solid,
    body_solid,
    gripper_solids,
    post_solid,
)
from server.sim.truth import (
    CameraTruth,
    ContactTruth,
    GripperTruth,
    Intrinsics,
    ObjectTruth,
    StandTruth,
    Truth,
    Vec3,
)


class PtuLike(Protocol):
    def pan_rad(self) -> float: ...
    def tilt_rad(self) -> float: ...


class StandLike(Protocol):
    def axes_mm(self) -> tuple[float, float, float]: ...


def _v(a: np.ndarray | tuple[float, ...] | list[float]) -> Vec3:
    return (float(a[0]), float(a[1]), float(a[2]))


@dataclass
class World:
    head: HeadParams
    backend: Backend
    ptu_left: PtuLike
    ptu_right: PtuLike
    stand: StandLike
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    _views: dict[str, tuple[Camera, list[Solid]]] = field(default_factory=dict, repr=False)

    @property
    def objects(self) -> list[SceneObject]:
        return self.backend.objects

    # -- cameras -----------------------------------------------------------------------------

    def view(self, side: str) -> tuple[Camera, list[Solid]]:
        """What a camera sees now. While another thread is moving the world through a step
        of device time, the view as it was before (a frame taken then shows the rig as it
        was at its exposure), instead of waiting for the step."""
        if not self.backend.lock.acquire(blocking=False):
            last = self._views.get(side)
            if last is not None and self.backend.stepping:
                return last
            self.backend.lock.acquire()
        try:
            view = (self.camera(side), self.solids())
        finally:
            self.backend.lock.release()
        self._views[side] = view
        return view

    def camera(self, side: str) -> Camera:
        ptu = self.ptu_left if side == "left" else self.ptu_right
        return camera(self.head, side, ptu.pan_rad(), ptu.tilt_rad(), self.stand.axes_mm())

    # -- objects -------------------------------------------------------------------------------

    def object_pose(self, index: int = 0) -> ObjectPose:
        return self.backend.object_pose(index)

    def object_centroid(self, index: int = 0) -> np.ndarray:
        """The object's centre of gravity (the paper's O), in R."""
        pose = self.object_pose(index)
        half = self.objects[index].height / 2
        return np.asarray(pose.base_mm + pose.rotation[:, 2] * half)

    def gripper_pose(self) -> GripperPose:
        pose = self.backend.gripper_pose()
        assert pose is not None, "the world has no arm"
        return pose

    # -- solids --------------------------------------------------------------------------------

    def solids(self) -> list[Solid]:
        with self.backend.lock:  # one instant for the gripper and every object
            pose = self.gripper_pose()
            poses = [self.object_pose(i) for i in range(len(self.objects))]
        out = gripper_solids(
            pose.position, pose.yaw, pose.pitch, pose.roll, pose.opening_mm, self.gripper
        )
        for i, (obj, p) in enumerate(zip(self.objects, poses, strict=True)):
            out += post_solid(obj)  # a post stays where it stands
            out.append(body_solid(obj, p.base_mm, i == 0, p.rotation))
        return out

    # -- truth -----------------------------------------------------------------------------------

    def truth(self) -> Truth:
        with self.backend.lock:
            return self._truth()

    def _truth(self) -> Truth:
        pose = self.gripper_pose()
        cams = {}
        for side in ("left", "right"):
            cam = self.camera(side)
            k = cam.intrinsics
            rot = cam.pose.rotation
            cams[side] = CameraTruth(
                centre_mm=_v(cam.pose.centre),
                rotation=(_v(rot[0]), _v(rot[1]), _v(rot[2])),
                optical_axis=_v(cam.pose.optical_axis),
                intrinsics=Intrinsics(k.fx, k.fy, k.cx, k.cy, k.k1),
            )
        st = self.head.stand
        objects = []
        for i, obj in enumerate(self.objects):
            p = self.object_pose(i)
            status = self.backend.object_status(i)
            c = status.contact
            contact = (
                None if c is None else ContactTruth(c.time_s, c.a, c.b, c.position_mm, c.force_n)
            )
            r = p.rotation
            objects.append(
                ObjectTruth(
                    index=i,
                    shape=obj.shape,
                    base_mm=_v(p.base_mm),
                    centroid_mm=_v(self.object_centroid(i)),
                    rotation=(_v(r[0]), _v(r[1]), _v(r[2])),
                    state=status.state,
                    contact=contact,
                )
            )
        return Truth(
            gripper=GripperTruth(
                _v(pose.position), pose.yaw, pose.pitch, pose.roll, float(pose.opening_mm)
            ),
            objects=tuple(objects),
            cameras=cams,
            stand=StandTruth(
                st.x_mm, st.y_mm, st.yaw_rad, st.base_height_mm, _v(self.stand.axes_mm())
            ),
            ptu={
                "left": (self.ptu_left.pan_rad(), self.ptu_left.tilt_rad()),
                "right": (self.ptu_right.pan_rad(), self.ptu_right.tilt_rad()),
            },
        )
