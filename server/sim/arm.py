"""The simulated arm's truth: encoder quantisation and the real arm's kinematic errors.

The controller (the emulator's Movemaster model) plans with the nominal geometry and puts
each joint on the nearest encoder count; the real arm then sits where its *true* geometry
puts those counts. Two effects separate what the arm reports from where P really is:

- **Encoder quantisation.** 900 counts per joint revolution: one count is 0.4°
  (``ENCODER_STEP_RAD``). At full stretch (500 mm from the yaw axis) one count of the base
  or shoulder joint moves P by 500 mm × 0.00698 rad = **3.49 mm**, the paper's "about
  3.5 mm in the worst case"; close to the base it is smaller (about 1.7 mm at a radius of
  150 mm and z = 50 mm, where the shoulder's lever is 250 mm). ``positioning_resolution``
  computes this figure at any joint configuration: the largest displacement of P caused by
  one count of any one joint.
- **Kinematic errors** of the real arm against the nominal model, drawn once per seed:
  every link length off by up to ±1 mm and every joint's zero off by up to ±0.2°
  (uniform, times ``kin_error_scale``). The arm's WH report is the nominal FK of its
  counts, so it differs from the true pose by a few millimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from server.devices.arm.kinematics import ArmGeometry, fk, ik

ENCODER_COUNTS_PER_REV = 900
ENCODER_STEP_RAD = 2 * math.pi / ENCODER_COUNTS_PER_REV  # 0.4°
LINK_ERROR_MM = 1.0
ZERO_OFFSET_ERROR_RAD = math.radians(0.2)


@dataclass
class GripperPose:
    """Where the real gripper is, in R: what the world model and the renderer draw."""

    position: np.ndarray
    """True P (mm)."""
    yaw: float
    """Heading of the gripper axis in the xy plane (rad): atan2 of the radial direction."""
    pitch: float
    """Elevation of the gripper axis (rad; 0 level, negative pointing down)."""
    roll: float
    """Rotation of the jaws about the gripper axis (rad; 0: jaws vertical plates)."""
    opening_mm: float
    """Gap between the jaws."""

    def axis(self) -> np.ndarray:
        """Unit vector along the gripper axis, from the wrist toward the jaws' tips."""
        cp = math.cos(self.pitch)
        return np.array([cp * math.cos(self.yaw), cp * math.sin(self.yaw), math.sin(self.pitch)])

    def jaw_normal(self) -> np.ndarray:
        """Unit vector from one jaw to the other (the opening direction; +y of the gripper).

        At roll 0 it is horizontal, to the left of the gripper axis.
        """
        side = np.array([-math.sin(self.yaw), math.cos(self.yaw), 0.0])
        up = np.cross(self.axis(), side)
        return math.cos(self.roll) * side + math.sin(self.roll) * up


@dataclass(frozen=True)
class KinematicErrors:
    link_mm: tuple[float, float, float, float]
    """Errors of shoulder height, upper arm, forearm and wrist-to-P (true - nominal)."""
    zero_offsets_rad: tuple[float, float, float, float, float]
    """True joint angle minus the angle the encoder count stands for, per joint."""

    @classmethod
    def sample(cls, seed: int | np.random.SeedSequence, scale: float = 1.0) -> KinematicErrors:
        rng = np.random.default_rng(seed)
        links = rng.uniform(-LINK_ERROR_MM, LINK_ERROR_MM, 4) * scale
        zeros = rng.uniform(-ZERO_OFFSET_ERROR_RAD, ZERO_OFFSET_ERROR_RAD, 5) * scale
        return cls(
            (float(links[0]), float(links[1]), float(links[2]), float(links[3])),
            (float(zeros[0]), float(zeros[1]), float(zeros[2]), float(zeros[3]), float(zeros[4])),
        )


class ArmTruth:
    """Maps the controller's encoder angles to the reported and the true pose."""

    def __init__(
        self,
        nominal: ArmGeometry,
        seed: int | np.random.SeedSequence = 0,
        kin_error_scale: float = 1.0,
        quantise: bool = True,
        step_rad: float = ENCODER_STEP_RAD,
    ) -> None:
        self.nominal = nominal
        self.errors = KinematicErrors.sample(seed, kin_error_scale)
        dh, d1, d2, d3 = self.errors.link_mm
        self.true_geometry = replace(
            nominal,
            shoulder_height_mm=nominal.shoulder_height_mm + dh,
            upper_arm_mm=nominal.upper_arm_mm + d1,
            forearm_mm=nominal.forearm_mm + d2,
            wrist_to_p_mm=nominal.wrist_to_p_mm + d3,
        )
        self.zero_offsets = np.array(self.errors.zero_offsets_rad)
        self.quantising = quantise
        self.step_rad = step_rad
        self.play_rad = np.zeros(5)
        """Where this move's servo settling and gear backlash leave each true joint off its
        encoder count (``ArmPlay``); the encoders, and so WH, do not see it."""

    def true_joints(self, encoder_joints: np.ndarray) -> np.ndarray:
        return np.asarray(encoder_joints, dtype=float) + self.zero_offsets + self.play_rad

    def quantise(self, joints: np.ndarray) -> np.ndarray:
        """The angles of the nearest encoder counts (unchanged when not quantising)."""
        q = np.asarray(joints, dtype=float)
        if not self.quantising:
            return q.copy()
        return np.round(q / self.step_rad) * self.step_rad

    def reported_pose(self, encoder_joints: np.ndarray) -> np.ndarray:
        """What WH says: the nominal FK of the counts the encoders read."""
        return fk(self.nominal, self.quantise(encoder_joints))

    def true_pose(self, encoder_joints: np.ndarray) -> np.ndarray:
        return fk(self.true_geometry, self.true_joints(encoder_joints))

    def gripper_pose(self, encoder_joints: np.ndarray, opening_mm: float) -> GripperPose:
        q = self.true_joints(encoder_joints)
        pose = fk(self.true_geometry, q)
        return GripperPose(
            position=pose[:3].copy(),
            yaw=float(q[0]),
            pitch=float(pose[3]),
            roll=float(pose[4]),
            opening_mm=float(opening_mm),
        )


class ArmPlay:
    """Repeatability and backlash: each move lands P off where its counts say.

    Repeatability: P lands within a ball of ``repeatability_mm`` round the commanded point,
    drawn per move (through the nominal IK: the joint offsets that move P so far).
    Backlash: each joint's output lags its encoder by half ``backlash_deg`` against the way
    it last moved (the gears take up their play in the direction of motion).
    """

    def __init__(
        self,
        geometry: ArmGeometry,
        repeatability_mm: float = 0.0,
        backlash_deg: float = 0.0,
        seed: int | np.random.SeedSequence | None = None,
    ) -> None:
        self.geometry = geometry
        self.repeatability_mm = repeatability_mm
        self.backlash_rad = math.radians(backlash_deg)
        self.rng = np.random.default_rng(seed)
        self.direction = np.ones(5)
        """The way each joint last moved (+1 after homing)."""

    @property
    def active(self) -> bool:
        return self.repeatability_mm > 0 or self.backlash_rad > 0

    def offsets(self, start: np.ndarray, target: np.ndarray) -> np.ndarray:
        """The true joints' offsets from their counts for a move ``start`` → ``target``."""
        moved = np.abs(target - start) > 1e-12
        self.direction = np.where(moved, np.sign(target - start), self.direction)
        out = -self.direction * self.backlash_rad / 2
        if self.repeatability_mm > 0:
            v = self.rng.normal(size=3)
            r = self.repeatability_mm * self.rng.random() ** (1 / 3)  # uniform in the ball
            d = v / max(float(np.linalg.norm(v)), 1e-12) * r
            x, y, z, pitch, roll = (float(v) for v in fk(self.geometry, target))
            off = ik(self.geometry, x + d[0], y + d[1], z + d[2], pitch, roll)
            there = ik(self.geometry, x, y, z, pitch, roll)
            if off is not None and there is not None:
                out = out + (off - there)
        return np.asarray(out)


def positioning_resolution(
    geom: ArmGeometry, joints: np.ndarray, step_rad: float = ENCODER_STEP_RAD
) -> float:
    """Largest displacement of P (mm) that one encoder count of any one joint causes."""
    base = fk(geom, joints)[:3]
    worst = 0.0
    for j in range(5):
        for sign in (-1.0, 1.0):
            q = np.array(joints, dtype=float)
            q[j] += sign * step_rad
            worst = max(worst, float(np.linalg.norm(fk(geom, q)[:3] - base)))
    return worst


FULL_STRETCH_RESOLUTION_MM = ArmGeometry().full_stretch_mm * ENCODER_STEP_RAD
"""3.49 mm: the worst case, arm straight and level (one count of the base or shoulder)."""
