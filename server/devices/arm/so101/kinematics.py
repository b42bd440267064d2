"""Nominal kinematics of LeRobot's SO-101 arm: what its driver plans and checks with.

Pure numpy, no I/O. The numbers are the published ones: TheRobotStudio/SO-ARM100,
``Simulation/SO101/so101_new_calib.urdf`` (the joints' origins and limits), reduced here to
the arm's vertical plane (docs/so101.md shows the reduction). Millimetres and radians.

Frame R (docs/rig.md): origin on the table under the shoulder-pan axis, z up, x into the
workspace, y left. The pan, lift, elbow and wrist-flex joints keep the gripper's axis in
one vertical plane through the pan axis (the URDF's sideways offsets, 18.3 mm at the lift
axis and 18.1 mm back at the wrist, cancel to 0.2 mm), so the arm is the Movemaster's
structure with a shoulder set forward of the pan axis.

Model joints ``q1..q5`` (the controller's convention, as ``server.devices.arm.kinematics``):

- ``q1`` heading of the arm's plane, from +x toward +y;
- ``q2`` elevation of the shoulder->elbow line above the horizontal;
- ``q3`` elbow->wrist line relative to it (negative: folded down; elbow-up branch);
- ``q4`` gripper axis relative to the elbow->wrist line; ``pitch = q2 + q3 + q4``
  (0 level, -90° straight down);
- ``q5`` roll of the jaws about the gripper axis (0: they open sideways, horizontally).

The URDF's joint angles map to these by ``q = URDF_REF + URDF_SIGN * q_urdf``: its links are
L-shaped (the upper arm's elbow sits 28.0 mm forward of its 112.6 mm rise), so its zero pose
has the upper-arm line at 76.0° and the forearm line 73.8° below that.

=============================  =========  ==============================================
pan axis above the table         94.9 mm  base -> shoulder_pan origin (z 0.0949)
lift axis above the pan origin   54.2 mm  shoulder -> shoulder_lift origin (z -0.0542)
lift axis forward of pan axis    30.4 mm  same origin (x -0.0304)
shoulder -> elbow               116.0 mm  hypot(112.57, 28.0): elbow_flex origin
elbow -> wrist flex             135.0 mm  hypot(134.9, 5.2): wrist_flex origin
wrist flex -> wrist roll         61.1 mm  wrist_roll origin (y -0.0611)
wrist roll -> fixed fingertip    98.1 mm  gripperframe origin (z -0.0981)
moving jaw pivot -> its tip      79.8 mm  gripper joint origin to gripperframe
=============================  =========  ==============================================

P, the point the contract moves, is the midpoint of the two fiducial stripes on the plate
fixed to the stationary jaw (docs/so101.md): on the roll axis, ``p_beyond_roll_mm`` past the
wrist-roll joint, so roll never moves it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from server.devices.arm.kinematics import two_link

_EPS = 1e-9
STEPS_PER_REV = 4096
"""The STS3215's magnetic encoder: 4096 counts a turn (0.088° a count)."""
JOINT_NAMES = ("shoulder pan", "shoulder lift", "elbow flex", "wrist flex", "wrist roll")
URDF_REF_DEG = (0.0, 76.03, -73.82, -2.21, 90.0)
"""Model angles at the URDF's zero pose: atan2(112.57, 28.0); then the forearm's
atan2(5.2, 134.9) = 2.21° less 76.03°; the gripper axis 2.21° below the forearm line; roll
90°, since at the URDF's zero the moving jaw swings in the vertical plane."""
URDF_SIGN = (-1, -1, -1, -1, 1)
"""A positive URDF pan turns the arm clockwise seen from above; positive lift, elbow and
wrist flex each lower what follows."""
URDF_LOWER_DEG = (-110.0, -100.0, -96.83, -95.0, -157.21, -10.0)
URDF_UPPER_DEG = (110.0, 100.0, 96.83, 95.0, 162.79, 100.0)
"""Joint limits of the URDF (pan, lift, elbow, wrist flex, wrist roll, gripper), degrees."""

Joints5 = tuple[float, float, float, float, float]


@dataclass(frozen=True)
class So101Geometry:
    pan_height_mm: float = 94.9
    lift_above_pan_mm: float = 54.2
    shoulder_forward_mm: float = 30.4
    upper_arm_mm: float = 116.0
    forearm_mm: float = 135.0
    wrist_to_roll_mm: float = 61.1
    p_beyond_roll_mm: float = 80.0
    """The stripes' midpoint past the wrist-roll joint (the plate's design: over the jaws'
    gap, 18 mm short of the fixed fingertip)."""
    jaw_length_mm: float = 79.8
    """Moving jaw's pivot to its tip: the opening is the chord its tip sweeps."""
    jaw_closed_deg: float = 0.0
    """URDF gripper angle with the jaws touching."""
    jaw_max_mm: float = 50.0
    """The widest opening the driver commands (the jaw opens to 100°, the chord to 122 mm;
    beyond about 50 mm the tip swings back past the gripper's axis)."""
    jaw_depth_mm: float = 20.0
    """How far the jaws reach below P (the plate sits on the jaws' top edge)."""

    @property
    def shoulder_height_mm(self) -> float:
        return self.pan_height_mm + self.lift_above_pan_mm

    @property
    def wrist_to_p_mm(self) -> float:
        return self.wrist_to_roll_mm + self.p_beyond_roll_mm

    @property
    def full_stretch_mm(self) -> float:
        """Largest distance of P from the pan axis: arm and gripper straight and level."""
        return self.shoulder_forward_mm + self.upper_arm_mm + self.forearm_mm + self.wrist_to_p_mm


def model_limits_rad() -> tuple[np.ndarray, np.ndarray]:
    """Limits of ``q1..q5`` in the model's convention (URDF limits through REF and SIGN)."""
    ref, sign = np.radians(URDF_REF_DEG), np.array(URDF_SIGN, float)
    a = ref + sign * np.radians(URDF_LOWER_DEG[:5])
    b = ref + sign * np.radians(URDF_UPPER_DEG[:5])
    return np.minimum(a, b), np.maximum(a, b)


def to_urdf(q: np.ndarray) -> np.ndarray:
    """Model angles -> the URDF's joint angles (rad)."""
    return (np.asarray(q, float) - np.radians(URDF_REF_DEG)) * np.array(URDF_SIGN, float)


def from_urdf(q_urdf: np.ndarray) -> np.ndarray:
    return np.radians(URDF_REF_DEG) + np.array(URDF_SIGN, float) * np.asarray(q_urdf, float)


def fk(geom: So101Geometry, joints: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Pose ``(x, y, z, pitch, roll)`` of P for model angles ``q1..q5`` (rad)."""
    q1, q2, q3, q4, q5 = (float(v) for v in joints)
    fore = q2 + q3
    pitch = fore + q4
    r = (
        geom.shoulder_forward_mm
        + geom.upper_arm_mm * math.cos(q2)
        + geom.forearm_mm * math.cos(fore)
        + geom.wrist_to_p_mm * math.cos(pitch)
    )
    z = (
        geom.shoulder_height_mm
        + geom.upper_arm_mm * math.sin(q2)
        + geom.forearm_mm * math.sin(fore)
        + geom.wrist_to_p_mm * math.sin(pitch)
    )
    return np.array([r * math.cos(q1), r * math.sin(q1), z, pitch, q5])


def within_limits(joints: np.ndarray) -> tuple[bool, str]:
    lower, upper = model_limits_rad()
    for i, (q, lo, hi) in enumerate(zip(joints, lower, upper, strict=True)):
        if not math.isfinite(q) or q < lo - _EPS or q > hi + _EPS:
            return False, (
                f"{JOINT_NAMES[i]} {math.degrees(q):.1f}° outside "
                f"{math.degrees(lo):.0f}..{math.degrees(hi):.0f}°"
            )
    return True, "ok"


def solve(
    geom: So101Geometry, x: float, y: float, z: float, pitch: float, roll: float
) -> tuple[np.ndarray | None, str]:
    """Elbow-up inverse kinematics with the joint limits; the reason when there is none."""
    if not all(math.isfinite(v) for v in (x, y, z, pitch, roll)):
        return None, "pose has a non-finite value"
    r = math.hypot(x, y)
    if r < 1.0:
        return None, "P on the pan axis has no defined heading"
    q1 = math.atan2(y, x)
    rw = r - geom.shoulder_forward_mm - geom.wrist_to_p_mm * math.cos(pitch)
    zw = z - geom.shoulder_height_mm - geom.wrist_to_p_mm * math.sin(pitch)
    elbow = two_link(rw, zw, geom.upper_arm_mm, geom.forearm_mm)
    if isinstance(elbow, str):
        return None, elbow
    q2, q3 = elbow
    q4 = pitch - q2 - q3
    joints = np.array([q1, q2, q3, q4, roll])
    ok, why = within_limits(joints)
    return (joints, "ok") if ok else (None, why)


def jaw_angle_rad(geom: So101Geometry, opening_mm: float) -> float:
    """URDF gripper angle for an opening at the tips (the chord of the moving jaw's swing)."""
    s = min(max(opening_mm / (2 * geom.jaw_length_mm), 0.0), 1.0)
    return math.radians(geom.jaw_closed_deg) + 2 * math.asin(s)


def jaw_opening_mm(geom: So101Geometry, angle_rad: float) -> float:
    swing = max(angle_rad - math.radians(geom.jaw_closed_deg), 0.0)
    return 2 * geom.jaw_length_mm * math.sin(min(swing, math.pi) / 2)


@dataclass(frozen=True)
class Encoders:
    """Servo counts <-> URDF angles, from nominal zeros the config gives (never measured:
    the real zeros are unknown, and the method does not need them)."""

    zero_raw: tuple[int, ...]
    direction: tuple[int, ...]

    def _zd(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The first ``n`` joints' zeros and directions (the arm's five without the jaw)."""
        return np.array(self.zero_raw[:n], float), np.array(self.direction[:n], float)

    def to_raw(self, q_urdf: np.ndarray) -> np.ndarray:
        q = np.asarray(q_urdf, float)
        z, d = self._zd(len(q))
        return np.rint(z + d * q * STEPS_PER_REV / (2 * math.pi))

    def to_urdf(self, raw: np.ndarray) -> np.ndarray:
        r = np.asarray(raw, float)
        z, d = self._zd(len(r))
        return (r - z) * d * 2 * math.pi / STEPS_PER_REV
