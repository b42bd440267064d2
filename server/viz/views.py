"""What the view draws, as typed values: the controller's view and the simulator's truth.

The two never mix. ``GraspView`` and ``ArmView`` are built from controller data only (the
grasp events and the arm's own reports); ``TruthView`` only from ``SimRig.truth()``.
All positions are in the robot frame R, in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from server.sim import truth as sim_truth

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


def vec3(v: Any) -> Vec3:
    x, y, z = (float(c) for c in v)
    return (x, y, z)


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


# -- the controller's view ------------------------------------------------------------------


@dataclass(frozen=True)
class Repetition:
    """One look-and-move step as the controller saw it (a ``grasp_repetition`` event)."""

    index: int
    """The repetition's number within its grasp, from 1."""
    gripper_mm: Vec3
    """P: the gripper where the arm reported it when the images were taken."""
    object_mm: Vec3
    """O as estimated: P plus the estimated displacement P→O."""
    reference_mm: Vec3
    """The estimated reference point (D_x before O): P plus the remaining error."""
    command_mm: Vec3
    """The relative move sent to the arm after this look."""
    reached: bool
    """Every axis was within tolerance of the reference point: the ballistic grasp follows."""

    @classmethod
    def from_event(cls, data: dict[str, Any]) -> Repetition:
        p = vec3(data["arm_mm"])
        return cls(
            index=int(data["repetition"]),
            gripper_mm=p,
            object_mm=_add(p, vec3(data["estimate_mm"])),
            reference_mm=_add(p, vec3(data["error_mm"])),
            command_mm=vec3(data["command_mm"]),
            reached=bool(data["reached"]),
        )


@dataclass(frozen=True)
class GraspView:
    """The current (or last) grasp, repetition by repetition."""

    grasp_id: str | None = None
    """None before the first grasp."""
    repetitions: tuple[Repetition, ...] = ()
    """In the order they ran."""
    outcome: str | None = None
    """None while the grasp runs."""


@dataclass(frozen=True)
class ArmView:
    """The gripper as the arm last reported it."""

    position_mm: Vec3
    """P as reported (``WH``)."""
    yaw_rad: float
    """The gripper points radially from the base (no wrist yaw): atan2(y, x)."""


def arm_view(pose: dict[str, float | None]) -> ArmView | None:
    """From an arm driver's ``pose()``; None until the arm has reported one."""
    x, y, z = pose.get("x_mm"), pose.get("y_mm"), pose.get("z_mm")
    if x is None or y is None or z is None:
        return None
    return ArmView((x, y, z), math.atan2(y, x))


# -- the simulator's truth --------------------------------------------------------------------


@dataclass(frozen=True)
class CameraTruth:
    """A simulated camera's true pose and field of view."""

    centre_mm: Vec3
    """Optical centre."""
    rotation: Mat3
    """World-from-camera rotation (rows of the matrix); its columns are the camera's axes
    (x right, y down, z along the optical axis) in R."""
    fov_y_rad: float
    """Vertical field of view, from the true focal length."""
    aspect: float
    """Horizontal over vertical extent of the view (angle, not pixels)."""

    @property
    def optical_axis(self) -> Vec3:
        r = self.rotation
        return (r[0][2], r[1][2], r[2][2])


@dataclass(frozen=True)
class TruthSample:
    """The true gripper and object at one repetition's look."""

    gripper_mm: Vec3
    """The true P."""
    object_mm: Vec3 | None
    """The true O (centroid); None with no object in the scene."""


@dataclass(frozen=True)
class TruthView:
    """The simulated rig as it really is."""

    gripper_mm: Vec3
    """The true P: centre of the stripes' square."""
    gripper_yaw_rad: float
    """The gripper's true heading about z."""
    opening_mm: float
    """The true jaw opening."""
    object_mm: Vec3 | None
    """The true O (centroid); None with no object in the scene."""
    held: bool
    """The object is between the closed jaws."""
    left: CameraTruth
    right: CameraTruth
    stand_mm: Vec3
    """The stand's origin on the table (baseline midpoint, vertical axis at its zero)."""
    stand_yaw_rad: float
    """The baseline's misalignment with R's y axis."""
    path: tuple[TruthSample, ...] = ()
    """The truth at each repetition of the current (or last) grasp."""
    chosen_mm: Vec3 | None = None
    """The true centroid of the object the operator's choice follows (None: no choice)."""


def camera_truth(cam: sim_truth.CameraTruth, image_size: tuple[int, int]) -> CameraTruth:
    w, h = image_size
    k = cam.intrinsics
    half_w = math.atan(w / 2 / k.fx)
    half_h = math.atan(h / 2 / k.fy)
    rows = cam.rotation
    return CameraTruth(
        centre_mm=vec3(cam.centre_mm),
        rotation=(vec3(rows[0]), vec3(rows[1]), vec3(rows[2])),
        fov_y_rad=2 * half_h,
        aspect=math.tan(half_w) / math.tan(half_h),
    )


def truth_sample(truth: sim_truth.Truth) -> TruthSample:
    obj = truth.target
    return TruthSample(vec3(truth.gripper.position_mm), None if obj is None else obj.centroid_mm)


def seen_object(truth: sim_truth.Truth, side: str, uv: list[float] | None) -> Vec3 | None:
    """The true centroid of the object seen nearest ``uv`` in ``side``'s image (the true
    camera, pinhole and k1), if any is within 60 px: what a choice followed there is."""
    if uv is None or not truth.objects:
        return None
    cam = truth.cameras[side]
    k, rot, c = cam.intrinsics, cam.rotation, cam.centre_mm
    best: tuple[float, Vec3] | None = None
    for obj in truth.objects:
        d = [obj.centroid_mm[i] - c[i] for i in range(3)]
        x, y, z = (sum(d[i] * rot[i][j] for i in range(3)) for j in range(3))
        if z <= 0:
            continue
        xn, yn = x / z, y / z
        f = 1.0 + k.k1 * (xn * xn + yn * yn)
        gap = math.hypot(k.fx * xn * f + k.cx - uv[0], k.fy * yn * f + k.cy - uv[1])
        if gap < 60.0 and (best is None or gap < best[0]):
            best = (gap, obj.centroid_mm)
    return None if best is None else best[1]


def truth_view(
    truth: sim_truth.Truth,
    image_size: tuple[int, int],
    path: tuple[TruthSample, ...] = (),
    chosen_mm: Vec3 | None = None,
) -> TruthView:
    """From ``SimRig.truth()``; ``image_size``: (width, height) of the frames, pixels."""
    g, obj, st = truth.gripper, truth.target, truth.stand
    return TruthView(
        gripper_mm=vec3(g.position_mm),
        gripper_yaw_rad=g.yaw_rad,
        opening_mm=g.opening_mm,
        object_mm=None if obj is None else obj.centroid_mm,
        held=obj is not None and obj.held,
        left=camera_truth(truth.cameras["left"], image_size),
        right=camera_truth(truth.cameras["right"], image_size),
        stand_mm=(st.x_mm, st.y_mm, 0.0),
        stand_yaw_rad=st.yaw_rad,
        path=path,
        chosen_mm=chosen_mm,
    )
