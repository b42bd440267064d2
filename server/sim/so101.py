"""The simulated SO-101 rig: ten STS3215 servos on one bus, the arm, two heads on a frame.

One ``FeetechBusEmulator`` on one pseudo-terminal (``bus``) carries the arm's servos 1-6
and the heads' 7-8 (left) and 9-10 (right); every servo turns a joint of the world's
backend, so the physics sees the gripper the arm's servos place.

What is true here and unknown to the controller:

- **Encoder zeros.** Each arm joint's true zero is its nominal count (2048, the driver's
  ``zero_raw``) plus an offset drawn within ±``joint_zero_deg`` (5° by default, the
  gripper's included); the heads' zeros are off by ``ptu_zero_rad``, as on the paper's rig.
- **The arm's links** are the URDF's (``server.devices.arm.so101.kinematics``): the
  driver's nominal model is exact but for the zeros.
- **The heads** are fixed on a rigid frame: no stand device, no carriages. The frame's
  pose (where it stands, its baseline and height) is the operator's set-up, given as the
  paper rig's stand placement and a fixed ``stand_axes_mm`` (as if an ISEL stand were
  locked there); ``move_stand`` still moves the whole frame on the table.

The gripper in the world is the paper rig's parallel gripper (jaws 0-32 mm), opened by
servo 6 through the moving jaw's arc at its tip (79.8 mm from the pivot), with its stripes
where the SO-101's fiducial plate holds them: 32 mm apart whatever the opening. The
SO-101's own pivoting jaw is not modelled in the world yet (docs/so101.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.devices.arm.so101 import kinematics as kin
from server.sim.arm import GripperPose
from server.sim.emulators.feetech import FeetechBusEmulator
from server.sim.emulators.feetech_servo import Servo
from server.sim.head import HeadParams, StandPlacement, aim_angles
from server.sim.rig import SimRig
from server.sim.scene import SceneObject
from server.sim.world import World

BUS = "bus"
ARM_IDS = (1, 2, 3, 4, 5, 6)
HEAD_IDS = {"left": (7, 8), "right": (9, 10)}
NOMINAL_ZERO = 2048
STEP_RAD = 2 * math.pi / kin.STEPS_PER_REV
JOINT_ZERO_DEG = 5.0
FIDUCIAL_FRAME_MM = 32.0
"""What the stripes frame on the fiducial plate (the driver's ``fiducial_frame_mm``)."""


class _Jaw:
    """The gripper servo's joint in the world is the opening at the tips, mm (what the
    physics' jaws take): counts -> mm along the moving jaw's arc."""

    def __init__(self, geom: kin.So101Geometry, zero: float) -> None:
        self.mm_per_count = geom.jaw_length_mm * STEP_RAD
        self.zero = zero

    def to_mm(self, counts: float) -> float:
        return (counts - self.zero) * self.mm_per_count

    def to_counts(self, mm: float) -> float:
        return mm / self.mm_per_count + self.zero


@dataclass
class _Head:
    """A head as the world reads it: true angles from its two servos' counts."""

    pan: Servo
    tilt: Servo
    pan_zero: float
    tilt_zero: float

    def pan_rad(self) -> float:
        return (self.pan.position() - self.pan_zero) * STEP_RAD

    def tilt_rad(self) -> float:
        return (self.tilt.position() - self.tilt_zero) * STEP_RAD


@dataclass(frozen=True)
class _Frame:
    """The heads' rigid frame: its 'axes' never move."""

    axes: tuple[float, float, float]

    def axes_mm(self) -> tuple[float, float, float]:
        return self.axes


class So101Rig(SimRig):
    def __init__(self, *args: Any, joint_zero_deg: float = JOINT_ZERO_DEG, **kw: Any) -> None:
        self.joint_zero_deg = joint_zero_deg
        self.geometry = kin.So101Geometry()
        # Defaults within the SO-101's reach (a level gripper needs P beyond ~280 mm near
        # the table), the frame 80 mm beyond the object, as the paper rig's stand.
        if kw.get("obj") is None:
            kw["obj"] = SceneObject(position=np.array([360.0, 0.0, 40.0]))
        if kw.get("head") is None:
            kw["head"] = HeadParams(stand=StandPlacement(x_mm=440.0))
        super().__init__(*args, **kw)

    def _make_devices(
        self,
        head: HeadParams,
        stand_axes_mm: tuple[float, float, float],
        ptu_zero_rad: tuple[float, float, float, float],
        kin_error_scale: float,
    ) -> World:
        rng = np.random.default_rng(self.seeds["arm"])
        offsets = rng.uniform(-1, 1, len(ARM_IDS)) * math.radians(self.joint_zero_deg)
        self.true_zero = {
            i: NOMINAL_ZERO + o / STEP_RAD for i, o in zip(ARM_IDS, offsets, strict=True)
        }
        """Counts at each arm joint's URDF zero, as built."""
        for k, i in enumerate((7, 8, 9, 10)):
            self.true_zero[i] = NOMINAL_ZERO + ptu_zero_rad[k] / STEP_RAD
        self.jaw = _Jaw(self.geometry, self.true_zero[6])
        joints = {i: f"so101.servo{i}" for i in range(1, 11)}
        self.bus = FeetechBusEmulator(self.backend, range(1, 11), joints=joints, seed=0)
        self.bus.servo(6).set_transmission(self.jaw.to_mm, self.jaw.to_counts)
        arm_axes = [self.bus.servo(i).axis for i in ARM_IDS[:5]]
        self.backend.attach_gripper(arm_axes, self.bus.servo(6).axis, self.gripper_pose)
        self.heads = {
            side: _Head(self.bus.servo(p), self.bus.servo(t), self.true_zero[p], self.true_zero[t])
            for side, (p, t) in HEAD_IDS.items()
        }
        self.frame = _Frame(stand_axes_mm)
        # The SO-101's own gripper, as built: the fiducial plate's stripes, a fixed jaw and
        # one on a pivot (as the rig's jaws otherwise are: a trial's model errors kept).
        plate = dataclasses.replace(
            self.backend.gripper_geometry,
            stripe_frame_mm=FIDUCIAL_FRAME_MM,
            pivot_mm=self.geometry.jaw_length_mm,
        )
        self.backend.gripper_geometry = plate
        return World(head, self.backend, self.heads["left"], self.heads["right"], self.frame, plate)

    @property
    def emulators(self) -> dict[str, Any]:
        return {BUS: self.bus}

    # -- the truth of the arm -------------------------------------------------------------

    def true_joints(self, counts: np.ndarray) -> np.ndarray:
        """Model angles q1..q5 the servos' counts really put the joints at."""
        zero = np.array([self.true_zero[i] for i in ARM_IDS[:5]])
        return kin.from_urdf((np.asarray(counts, float) - zero) * STEP_RAD)

    def gripper_pose(self, counts: np.ndarray, opening_mm: float) -> GripperPose:
        q = self.true_joints(counts)
        pose = kin.fk(self.geometry, q)
        return GripperPose(
            position=pose[:3].copy(),
            yaw=float(q[0]),
            pitch=float(pose[3]),
            roll=float(pose[4]),
            opening_mm=float(opening_mm),
        )

    # -- the task ----------------------------------------------------------------------------

    def initialize(self) -> None:
        """The operator's set-up: both heads pointed roughly at the object (their servos
        set where the drivers will read them at connect), the world at rest."""
        self.backend.settle()
        target = self.world.object_centroid()
        for side, h in self.heads.items():
            pan, tilt = aim_angles(self.world.head, side, target, self.frame.axes)
            pan += self.rng.uniform(-1, 1) * self._aim_error
            tilt += self.rng.uniform(-1, 1) * self._aim_error
            h.pan.set_position(round(h.pan_zero + pan / STEP_RAD))
            h.tilt.set_position(round(h.tilt_zero + tilt / STEP_RAD))

    def bump_ptu(self, side: str, pan_deg: float, tilt_deg: float) -> None:
        """A knock: the head turns, its servos' counts with it (a servo knows where it is)."""
        h = self.heads[side]
        h.pan.set_position(h.pan.position() + math.radians(pan_deg) / STEP_RAD)
        h.tilt.set_position(h.tilt.position() + math.radians(tilt_deg) / STEP_RAD)

    def displace_carriage(self, axis: int, mm: float) -> None:
        raise ValueError("the SO-101 rig's heads stand on a fixed frame: it has no carriages")


def make_sim_rig(kind: str, **kw: Any) -> SimRig:
    """The simulated rig of a ``[rig] kind``: ``paper`` or ``so101``."""
    if kind == "so101":
        return So101Rig(**kw)
    if kind == "paper":
        return SimRig(**kw)
    raise ValueError(f"no simulated rig {kind!r} (paper, so101)")
