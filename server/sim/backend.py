"""The seam between the devices and the world: one owner of the simulated world's state.

A backend owns every actuated degree of freedom (the PTUs' axes, the stand's carriages, the
arm's joints and jaws), the objects on the table and device time. The emulators are
front-ends over it: they parse bytes, set targets (``move``) and read positions; the world
(``world.World``) reads it to make frames and truth.

Device time: at ``time_scale`` > 0 it follows the wall clock; at 0 (experiments) every move
is over the moment anyone looks (``now`` advances the world to the end of every move under
way), as before, but the backend still goes through the intermediate instants, so a
physics backend sees a sweeping jaw sweep.
"""

from __future__ import annotations

import threading
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from server.sim.arm import GripperPose
from server.sim.clock import SimClock
from server.sim.motion import Axis, Move, Trapezoid
from server.sim.scene import GripperGeometry, SceneObject

PoseFn = Callable[[np.ndarray, float], GripperPose]
"""(joint positions, jaw opening) -> the true gripper pose."""

OBJECT_STATES = ("resting", "pushed", "toppled", "held", "fallen")


@dataclass(frozen=True)
class ObjectPose:
    base_mm: np.ndarray
    """Centre of the object's base face, R (mm)."""
    rotation: np.ndarray
    """The object's frame in R (3 x 3; its z axis is the cylinder's axis, a box's height)."""


@dataclass(frozen=True)
class Contact:
    """A contact between two named geoms at one instant of device time."""

    time_s: float
    a: str
    b: str
    position_mm: tuple[float, float, float]
    force_n: float


@dataclass(frozen=True)
class ObjectStatus:
    state: str
    """One of ``OBJECT_STATES``."""
    contact: Contact | None = None
    """The contact that last changed the state (None: never touched)."""


class Backend(ABC):
    """Device time and the actuated joints; subclasses add what the world does with them."""

    def __init__(self, clock: SimClock) -> None:
        self.clock = clock
        self.t = 0.0
        """Device seconds the world has been advanced to."""
        self._scale = clock.time_scale
        self._anchor = (clock.now(), 0.0)
        """(wall, device) instants device time is reckoned from at the current time scale."""
        self._axes: dict[str, Axis] = {}
        self.stepping = False
        """The world is being moved through device time (by the thread holding ``lock``)."""
        self.lock = threading.RLock()
        """Held while reading or changing the world: the cameras read it from their threads."""
        self._gripper: tuple[list[Axis], Axis, PoseFn] | None = None
        self.objects: list[SceneObject] = []
        """objects[0] is the one to grasp; the rest are distractors."""
        self.gripper_geometry = GripperGeometry()
        """The jaws as built (what the renderer draws and the physics feels); set before the
        first object is placed. The controller is told the nominal geometry, not this."""

    # -- joints ----------------------------------------------------------------------------

    def joint(self, name: str, position: float = 0.0) -> Axis:
        """Register an actuated degree of freedom; returns the handle its device drives."""
        if name in self._axes:
            raise ValueError(f"joint {name!r} already exists")
        axis = Axis(self, name, position)
        self._axes[name] = axis
        return axis

    def joint_positions(self) -> dict[str, float]:
        with self.lock:
            return {name: self.position(a) for name, a in self._axes.items()}

    def move(self, moves: Sequence[Move]) -> None:
        """Start moves on several axes at one instant (a joint-interpolated move)."""
        with self.lock:
            t = self.now()
            # Every start first: once one axis has its new move, looking at the world (at
            # time scale 0) would run that move to its end before the others begin.
            starts = [self.position(m.axis) for m in moves]
            for m, start in zip(moves, starts, strict=True):
                m.axis.move = Trapezoid(start, m.target, m.speed, m.accel, t)
            self._commanded([m.axis for m in moves])
            self._done_at_once()

    def hold(self, axis: Axis) -> None:
        """Stop an axis where it is now."""
        with self.lock:
            p = self.position(axis)
            axis.move = Trapezoid(p, p, 0.0, 0.0, self.now())
            self._commanded([axis])
            self._done_at_once()

    def teleport(self, axis: Axis, position: float) -> None:
        with self.lock:
            axis.move = Trapezoid(position, position, 0.0, 0.0, self.now())
            self._teleported(axis)
            self._done_at_once()

    def position(self, axis: Axis) -> float:
        """Where the world has the joint now (kinematic: its commanded profile)."""
        with self.lock:
            return axis.commanded(self.now())

    # -- time --------------------------------------------------------------------------------

    def now(self) -> float:
        """Device time now, the world advanced to it."""
        with self.lock:
            scale = self.clock.time_scale
            if scale != self._scale:  # the pace changed: reckon from here
                self._scale = scale
                self._reanchor()
            if scale == 0:
                target = max(self.t, self.horizon())
            else:
                wall, device = self._anchor
                target = max(self.t, device + (self.clock.now() - wall) / scale)
            if target > self.t:
                self.stepping = True
                try:
                    self.advance(target - self.t)
                finally:
                    self.stepping = False
            return self.t

    def _done_at_once(self) -> None:
        """At time scale 0 a move is over as it is given: the world goes through it now, in
        the commanding thread, so that no camera ever finds it given but not yet made."""
        if self.clock.time_scale == 0:
            self.now()

    def _reanchor(self) -> None:
        self._anchor = (self.clock.now(), self.t)

    def horizon(self) -> float:
        """Device instant at which everything under way has ended."""
        return max((a.move.end() for a in self._axes.values()), default=self.t)

    def settle(self) -> None:
        """Advance until every move has ended and the world is at rest."""
        with self.lock:
            self.advance(max(0.0, self.horizon() - self.t))
            self._reanchor()

    @abstractmethod
    def advance(self, dt: float) -> None:
        """Advance the world by ``dt`` device seconds (the joints follow their moves)."""

    # -- the gripper -------------------------------------------------------------------------

    def attach_gripper(self, joints: list[Axis], jaw: Axis, pose: PoseFn) -> None:
        """The arm's joints and jaw, and the true kinematics that place the gripper."""
        self._gripper = (joints, jaw, pose)

    def gripper_pose(self, opening_mm: float | None = None) -> GripperPose | None:
        """The true gripper now (with the jaws at ``opening_mm``: where they are)."""
        with self.lock:
            if self._gripper is None:
                return None
            joints, jaw, pose = self._gripper
            q = np.array([self.position(a) for a in joints])
            return pose(q, self.position(jaw) if opening_mm is None else opening_mm)

    def _commanded(self, axes: list[Axis]) -> None:  # noqa: B027 - optional hook
        """New moves on these axes (a physics backend may act on them)."""

    def _teleported(self, axis: Axis) -> None:  # noqa: B027 - optional hook
        """An axis was set without moving through the world."""

    # -- objects -----------------------------------------------------------------------------

    def place(self, obj: SceneObject) -> None:
        """Put the object to grasp into the world (replacing the last one) at rest."""
        with self.lock:
            if self.objects:
                self.objects[0] = obj
            else:
                self.objects.append(obj)
            self._objects_changed()

    def add(self, obj: SceneObject) -> None:
        """Add a distractor."""
        with self.lock:
            self.objects.append(obj)
            self._objects_changed()

    @abstractmethod
    def _objects_changed(self) -> None: ...

    @abstractmethod
    def object_pose(self, index: int) -> ObjectPose: ...

    @abstractmethod
    def object_status(self, index: int) -> ObjectStatus: ...

    @abstractmethod
    def contacts(self) -> list[Contact]:
        """The contacts in the world now."""


def upright(obj: SceneObject, base: np.ndarray) -> ObjectPose:
    c, s = np.cos(obj.yaw_rad), np.sin(obj.yaw_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return ObjectPose(np.asarray(base, float).copy(), rot)
