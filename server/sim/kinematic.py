"""The kinematic backend: joints follow their commanded profiles, objects stay put.

Nothing touches anything and nothing is ever held: a world for the emulators on their own
(tests, a device without a rig) and for scenes that need no contacts. Closing jaws close
fully unless ``jaw_stop`` says where something stops them (a test's stand-in for an
object). Contacts, holds and pushes are the MuJoCo backend's (``physics.py``).
"""

from __future__ import annotations

from collections.abc import Callable

from server.sim.arm import GripperPose
from server.sim.backend import Backend, Contact, ObjectPose, ObjectStatus, upright
from server.sim.clock import SimClock
from server.sim.motion import Axis, Trapezoid

JawStop = Callable[[GripperPose, float], float]
"""(the gripper as a closing move begins, target opening) -> where the jaws stop (mm)."""


class KinematicBackend(Backend):
    def __init__(self, clock: SimClock) -> None:
        super().__init__(clock)
        self.jaw_stop: JawStop | None = None

    def advance(self, dt: float) -> None:
        self.t += dt

    def contacts(self) -> list[Contact]:
        return []

    def _objects_changed(self) -> None:
        pass

    def object_pose(self, index: int) -> ObjectPose:
        obj = self.objects[index]
        return upright(obj, obj.position)

    def object_status(self, index: int) -> ObjectStatus:
        return ObjectStatus("resting")

    def _commanded(self, axes: list[Axis]) -> None:
        if self._gripper is None or self.jaw_stop is None:
            return
        jaw = self._gripper[1]
        m = jaw.move
        if jaw not in axes or m.target >= m.start:
            return  # only closing jaws meet something
        pose = self.gripper_pose(m.start)  # as the move begins
        assert pose is not None
        goal = min(m.start, max(m.target, float(self.jaw_stop(pose, m.target))))
        jaw.move = Trapezoid(m.start, goal, m.speed, m.accel, m.t0)


def as_backend(world: Backend | SimClock) -> Backend:
    """The backend an emulator runs on: the rig's, or a kinematic one of its own."""
    return world if isinstance(world, Backend) else KinematicBackend(world)
