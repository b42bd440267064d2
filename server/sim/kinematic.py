"""The kinematic backend: joints follow their commanded profiles, objects stay put.

Nothing touches anything. A hold is decided by a geometric rule when the jaws close (the
rule the simulated world used before contact physics): parallel jaws that close around the
object with enough overlap hold it; a jaw that comes down on it "knocks" it (and nothing
happens). Emulators made on their own (tests, ``graspd sim`` without a world) run on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.sim.arm import GripperPose
from server.sim.backend import Backend, Contact, ObjectPose, ObjectStatus, upright
from server.sim.clock import SimClock
from server.sim.motion import Axis, Trapezoid
from server.sim.scene import GripperGeometry, SceneObject, gripper_rotation


@dataclass
class Hold:
    """An object held in the jaws: its base centre in the gripper frame."""

    index: int
    offset: np.ndarray


class KinematicBackend(Backend):
    def __init__(self, clock: SimClock, gripper: GripperGeometry | None = None) -> None:
        super().__init__(clock)
        self.gripper_geometry = gripper or GripperGeometry()
        self.hold_state: Hold | None = None
        self._touch: Contact | None = None
        """The jaws came down on the object instead of around it, or closed on it."""

    def advance(self, dt: float) -> None:
        self.t += dt

    def contacts(self) -> list[Contact]:
        return []

    # -- objects -----------------------------------------------------------------------------

    def _objects_changed(self) -> None:
        self.hold_state = None
        self._touch = None

    def add(self, obj: SceneObject) -> None:
        with self.lock:  # a distractor does not disturb a hold
            self.objects.append(obj)

    def object_pose(self, index: int) -> ObjectPose:
        with self.lock:
            obj = self.objects[index]
            hold = self.hold_state
            if hold is not None and hold.index == index:
                pose = self.gripper_pose()
                assert pose is not None
                r = gripper_rotation(pose.yaw, pose.pitch, pose.roll)
                return upright(obj, pose.position + r @ hold.offset)
            return upright(obj, obj.position)

    def object_status(self, index: int) -> ObjectStatus:
        hold = self.hold_state
        held = hold is not None and hold.index == index
        return ObjectStatus("held" if held else "resting", self._touch if index == 0 else None)

    @property
    def knocked(self) -> bool:
        return self._touch is not None and self.hold_state is None

    # -- the jaws ----------------------------------------------------------------------------

    def _commanded(self, axes: list[Axis]) -> None:
        if self._gripper is None:
            return
        jaw = self._gripper[1]
        if jaw not in axes or jaw.move.target >= jaw.move.start:
            return  # only closing jaws meet the object
        m = jaw.move
        pose = self.gripper_pose(m.start)  # as the move begins
        assert pose is not None
        stop = self.jaw_stop(pose, m.target)
        goal = min(m.start, max(m.target, stop))
        jaw.move = Trapezoid(m.start, goal, m.speed, m.accel, m.t0)

    def jaw_stop(self, pose: GripperPose, target_mm: float) -> float:
        """Opening at which closing jaws stop; grasps (or knocks) the object as it happens."""
        if self.hold_state is not None or not self.objects or self.knocked:
            return target_mm
        obj = self.objects[0]
        r = gripper_rotation(pose.yaw, pose.pitch, pose.roll)
        e = r.T @ (obj.position - pose.position)  # object base in the gripper frame
        g = self.gripper_geometry
        jaw_lo = -g.jaw_height_mm
        overlap = min(0.0, e[2] + obj.height) - max(jaw_lo, e[2])
        along = abs(e[0]) <= g.jaw_length_mm / 2 - 1.0
        if overlap < 2.0 or not along:
            return target_mm  # nothing between the jaws
        half = obj.half_width
        if abs(e[1]) + half > pose.opening_mm / 2:
            self._touch = self._contact("jaw", pose)  # a jaw came down on the object
            return target_mm
        width = 2 * half if obj.shape == "cylinder" else self._box_width(obj, r)
        if target_mm >= width:
            return target_mm
        # Parallel jaws centre the object as they close.
        self.hold_state = Hold(0, np.array([e[0], 0.0, e[2]]))
        self._touch = self._contact("jaws", pose)
        return width

    def _contact(self, what: str, pose: GripperPose) -> Contact:
        p = pose.position
        return Contact(self.t, what, "object", (float(p[0]), float(p[1]), float(p[2])), 0.0)

    @staticmethod
    def _box_width(obj: SceneObject, r: np.ndarray) -> float:
        lateral = r[:, 1]
        c, s = np.cos(obj.yaw_rad), np.sin(obj.yaw_rad)
        ax, ay = np.array([c, s, 0.0]), np.array([-s, c, 0.0])
        return float(abs(lateral @ ax) * obj.size_mm[0] + abs(lateral @ ay) * obj.size_mm[1])


def as_backend(world: Backend | SimClock) -> Backend:
    """The backend an emulator runs on: the rig's, or a kinematic one of its own."""
    return world if isinstance(world, Backend) else KinematicBackend(world)
