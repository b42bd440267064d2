"""Nominal kinematics of the 5-DOF arm ("Rob3i"): the model its controller computes with.

Pure numpy, no I/O. The driver checks targets with it before sending them, and the
simulator uses it twice: as the controller's model (targets -> joints, joints -> WH report)
and, with small perturbations, as the real arm's truth (``server.sim.arm``).

Frame R (docs/rig.md): origin at the arm base on the table, z up, x into the workspace, y left,
millimetres. Angles are radians here; degrees only at the device and API edges.

Joints (all radians):

- ``q1`` base yaw: heading of the arm's vertical plane, from +x toward +y.
- ``q2`` shoulder: elevation of the upper arm above the horizontal.
- ``q3`` elbow: forearm angle relative to the upper arm (0 straight, negative folds it
  down: the controller always takes this elbow-up branch).
- ``q4`` wrist pitch: gripper axis relative to the forearm.
- ``q5`` wrist roll: the jaws about the gripper axis.

A pose is ``(x, y, z, pitch, roll)`` of the gripper point P (the centre of the virtual
square the jaws' stripes frame). ``pitch = q2 + q3 + q4`` is the elevation of the gripper
axis (Movemaster convention: 0 horizontal, -90° straight down); ``roll = q5``. With no
wrist yaw the gripper always points radially from the base. The roll axis passes through P,
so roll never moves P; the jaws hang ``jaw_depth_mm`` below P at roll 0.

Default numbers (RV-M1-like, chosen so that at z = 50 mm with pitch 0 the reach covers a
radius of 150-420 mm and more):

=========================  =========  ================================================
shoulder height            250 mm     shoulder axis above the table, on the yaw axis
upper arm                  200 mm     shoulder -> elbow
forearm                    200 mm     elbow -> wrist pitch axis
wrist -> P                 100 mm     wrist pitch axis -> P, along the gripper axis
full stretch               500 mm     upper arm + forearm + wrist -> P
joint limits (deg)                    q1 ±150, q2 -30..120, q3 -145..0, q4 ±135,
                                      q5 ±180
=========================  =========  ================================================

At z = 50 mm, pitch 0, the reachable radius is about 150-445 mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_EPS = 1e-9
Joints5 = tuple[float, float, float, float, float]


@dataclass(frozen=True)
class ArmGeometry:
    shoulder_height_mm: float = 250.0
    """Height of the shoulder axis above the table; it lies on the base yaw axis (R's z)."""
    upper_arm_mm: float = 200.0
    """Shoulder axis to elbow axis."""
    forearm_mm: float = 200.0
    """Elbow axis to wrist pitch axis."""
    wrist_to_p_mm: float = 100.0
    """Wrist pitch axis to the gripper point P, along the gripper axis."""
    joint_lower_deg: Joints5 = (-150.0, -30.0, -145.0, -135.0, -180.0)
    """Lower joint limits q1..q5, degrees."""
    joint_upper_deg: Joints5 = (150.0, 120.0, 0.0, 135.0, 180.0)
    """Upper joint limits q1..q5, degrees."""
    jaw_max_mm: float = 32.0
    """Largest jaw opening (docs/rig.md: 0-32 mm)."""
    stripe_length_mm: float = 32.0
    """Length G_l of the white stripe on each jaw's top edge (about the largest opening)."""
    jaw_depth_mm: float = 18.0
    """How far the jaws reach below P (P lies on their top edges)."""

    @property
    def full_stretch_mm(self) -> float:
        """Largest distance of P from the yaw axis: arm and gripper straight and level."""
        return self.upper_arm_mm + self.forearm_mm + self.wrist_to_p_mm

    def limits_rad(self) -> tuple[np.ndarray, np.ndarray]:
        return np.radians(self.joint_lower_deg), np.radians(self.joint_upper_deg)


@dataclass(frozen=True)
class Workspace:
    """Where the driver lets P go: a cylinder shell around the base above the table.

    Kept inside what the arm can reach, so that a target the workspace accepts fails the
    controller's own check only at the edges of the wrist's range.
    """

    z_min_mm: float = 20.0
    """Table clearance: the jaws reach 18 mm below P, so this leaves 2 mm under them."""
    z_max_mm: float = 400.0
    """Highest P."""
    r_min_mm: float = 120.0
    """Smallest distance of P from the base's yaw axis (the arm folds onto itself inside)."""
    r_max_mm: float = 460.0
    """Largest distance of P from the yaw axis."""
    yaw_max_deg: float = 150.0
    """Largest heading either side of +x (the base joint's range)."""

    def check(self, x: float, y: float, z: float) -> tuple[bool, str]:
        if z < self.z_min_mm:
            return False, f"z {z:.1f} mm is below the table clearance {self.z_min_mm:.1f} mm"
        if z > self.z_max_mm:
            return False, f"z {z:.1f} mm is above the workspace top {self.z_max_mm:.1f} mm"
        r = math.hypot(x, y)
        if r < self.r_min_mm:
            return False, f"radius {r:.1f} mm is inside the minimum {self.r_min_mm:.1f} mm"
        if r > self.r_max_mm:
            return False, f"radius {r:.1f} mm is beyond the maximum {self.r_max_mm:.1f} mm"
        yaw = math.degrees(math.atan2(y, x))
        if abs(yaw) > self.yaw_max_deg:
            return False, f"heading {yaw:.1f}° is outside ±{self.yaw_max_deg:.0f}°"
        return True, "ok"


JOINT_NAMES = ("base yaw", "shoulder", "elbow", "wrist pitch", "wrist roll")


def fk(geom: ArmGeometry, joints: np.ndarray | tuple[float, ...]) -> np.ndarray:
    """Pose ``(x, y, z, pitch, roll)`` of P for joint angles ``q1..q5`` (rad)."""
    q1, q2, q3, q4, q5 = (float(v) for v in joints)
    a_fore = q2 + q3
    pitch = a_fore + q4
    r = (
        geom.upper_arm_mm * math.cos(q2)
        + geom.forearm_mm * math.cos(a_fore)
        + geom.wrist_to_p_mm * math.cos(pitch)
    )
    z = (
        geom.shoulder_height_mm
        + geom.upper_arm_mm * math.sin(q2)
        + geom.forearm_mm * math.sin(a_fore)
        + geom.wrist_to_p_mm * math.sin(pitch)
    )
    return np.array([r * math.cos(q1), r * math.sin(q1), z, pitch, q5])


def two_link(rw: float, zw: float, l1: float, l2: float) -> tuple[float, float] | str:
    """The planar shoulder-elbow solve, elbow up: shoulder and elbow angles that put the
    wrist at ``(rw, zw)`` from the shoulder (radial, up), or why there are none."""
    d2 = rw * rw + zw * zw
    c3 = (d2 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if c3 > 1 + _EPS:
        return f"beyond reach: wrist {math.sqrt(d2):.1f} mm from the shoulder > {l1 + l2:.0f}"
    if c3 < -1 - _EPS:
        return f"too close: wrist {math.sqrt(d2):.1f} mm from the shoulder"
    q3 = -math.acos(min(1.0, max(-1.0, c3)))
    q2 = math.atan2(zw, rw) - math.atan2(l2 * math.sin(q3), l1 + l2 * math.cos(q3))
    return q2, q3


def _solve(
    geom: ArmGeometry, x: float, y: float, z: float, pitch: float, roll: float
) -> tuple[np.ndarray | None, str]:
    """Elbow-up inverse kinematics, with the reason when there is no solution."""
    values = (x, y, z, pitch, roll)
    if not all(math.isfinite(v) for v in values):
        return None, "pose has a non-finite value"
    r = math.hypot(x, y)
    if r < 1.0:
        return None, "P on the base's yaw axis has no defined heading"
    q1 = math.atan2(y, x)
    rw = r - geom.wrist_to_p_mm * math.cos(pitch)
    zw = z - geom.shoulder_height_mm - geom.wrist_to_p_mm * math.sin(pitch)
    elbow = two_link(rw, zw, geom.upper_arm_mm, geom.forearm_mm)
    if isinstance(elbow, str):
        return None, elbow
    q2, q3 = elbow
    q4 = pitch - q2 - q3
    joints = np.array([q1, q2, q3, q4, roll])
    lower, upper = geom.limits_rad()
    for i, (q, lo, hi) in enumerate(zip(joints, lower, upper, strict=True)):
        if q < lo - _EPS or q > hi + _EPS:
            return None, (
                f"{JOINT_NAMES[i]} {math.degrees(q):.1f}° outside "
                f"{math.degrees(lo):.0f}..{math.degrees(hi):.0f}°"
            )
    return joints, "ok"


def ik(
    geom: ArmGeometry, x: float, y: float, z: float, pitch: float = 0.0, roll: float = 0.0
) -> np.ndarray | None:
    """Joint angles ``q1..q5`` (rad) that put P at the pose; None when unreachable."""
    joints, _ = _solve(geom, x, y, z, pitch, roll)
    return joints


def joints_within_limits(geom: ArmGeometry, joints: np.ndarray) -> tuple[bool, str]:
    lower, upper = geom.limits_rad()
    for i, (q, lo, hi) in enumerate(zip(joints, lower, upper, strict=True)):
        if not math.isfinite(q) or q < lo - _EPS or q > hi + _EPS:
            return False, (
                f"{JOINT_NAMES[i]} {math.degrees(q):.1f}° outside "
                f"{math.degrees(lo):.0f}..{math.degrees(hi):.0f}°"
            )
    return True, "ok"


def in_workspace(
    geom: ArmGeometry,
    pose: np.ndarray | tuple[float, ...],
    workspace: Workspace | None = None,
) -> tuple[bool, str]:
    """Whether P may go to ``pose`` (x, y, z mm, pitch, roll rad), with the reason if not.

    Both checks apply: the workspace's box (table clearance, radius, heading) and the arm's
    own reach and joint limits.
    """
    x, y, z, pitch, roll = (float(v) for v in pose)
    ws = workspace if workspace is not None else Workspace()
    if not all(math.isfinite(v) for v in (x, y, z, pitch, roll)):
        return False, "pose has a non-finite value"
    ok, why = ws.check(x, y, z)
    if not ok:
        return False, why
    joints, why = _solve(geom, x, y, z, pitch, roll)
    return joints is not None, why
