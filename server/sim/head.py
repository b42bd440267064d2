"""The active stereo head: ISEL stand plus two pan-tilt units, as docs/rig.md fixes them.

Stand frame S: y along the baseline, z up; placed near the robot frame R with a small yaw.
Each pan axis is fixed, horizontal and perpendicular to the baseline (S's x axis); the tilt
axis is carried by the pan axis; at pan = tilt = 0 a camera looks straight down. The optical
axis in S is then d = (sin ϑ, cos ϑ sin φ, −cos ϑ cos φ), which makes the paper's equations
(1) and (2) exact. The optical centre sits ``centre_offset`` off the axes' crossing and the
camera is mounted with a small ``roll``: both unknown to the controller.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from server.sim.camera_model import Camera, CameraPose, Intrinsics
from server.sim.geometry import rot_x, rot_y, rot_z

# Camera frame at rest (pan = tilt = 0) in S: looking down (z_c = -z_S), image right = -y_S
# (toward the right camera), image down = -x_S.
R_REST = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).T


@dataclass(frozen=True)
class Mounting:
    centre_offset: tuple[float, float, float] = (4.0, -3.0, -45.0)
    """Optical centre relative to the pan/tilt axes' crossing, in the camera's rest frame
    expressed in S (mm): mostly along the optical axis (the lens sits below the axes)."""
    roll_rad: float = 0.01
    """Rotation of the sensor about the optical axis."""


@dataclass(frozen=True)
class StandPlacement:
    x_mm: float = 380.0
    """Stand origin in R: the baseline's midpoint at the vertical axis' zero."""
    y_mm: float = 0.0
    yaw_rad: float = 0.02
    """Misalignment of the baseline with R's y axis."""
    base_height_mm: float = 400.0
    """Height of the axes' crossing above the table with the vertical axis at 0."""
    inner_half_baseline_mm: float = 100.0
    """Half the baseline with both horizontal axes at 0 (baseline 200 mm)."""


@dataclass(frozen=True)
class HeadParams:
    stand: StandPlacement = field(default_factory=StandPlacement)
    left: Mounting = field(default_factory=Mounting)
    right: Mounting = field(default_factory=lambda: Mounting((-3.0, 4.0, -42.0), -0.012))
    intrinsics_left: Intrinsics = field(default_factory=Intrinsics)
    intrinsics_right: Intrinsics = field(
        default_factory=lambda: Intrinsics(fx=1480.0, aspect=1.01, cx=390.0, cy=280.0, k1=-0.15)
    )


def optical_axis_in_stand(pan: float, tilt: float) -> np.ndarray:
    """d = (sin ϑ, cos ϑ sin φ, −cos ϑ cos φ) (docs/rig.md)."""
    return np.asarray(rot_x(pan) @ rot_y(-tilt) @ np.array([0.0, 0.0, -1.0]))


def stand_to_robot(stand: StandPlacement) -> np.ndarray:
    return rot_z(stand.yaw_rad)


def axes_crossing_in_stand(
    stand: StandPlacement, side: str, left_mm: float, right_mm: float, height_mm: float
) -> np.ndarray:
    """Pan/tilt axes' crossing of one camera in S, from the ISEL axes (x left, y right, z up)."""
    if side == "left":
        y = stand.inner_half_baseline_mm + left_mm
    else:
        y = -(stand.inner_half_baseline_mm + right_mm)
    return np.array([0.0, y, stand.base_height_mm + height_mm])


def camera_pose(
    params: HeadParams,
    side: str,
    pan: float,
    tilt: float,
    axes_mm: tuple[float, float, float],
    *,
    ideal: bool = False,
) -> CameraPose:
    """True pose of one camera. ``ideal`` drops the mounting offset and roll (for tests)."""
    stand = params.stand
    mount = params.left if side == "left" else params.right
    r_sr = stand_to_robot(stand)
    r_head = rot_x(pan) @ rot_y(-tilt)
    a_s = axes_crossing_in_stand(stand, side, *axes_mm)
    offset = np.zeros(3) if ideal else np.array(mount.centre_offset)
    c_s = a_s + r_head @ offset
    roll = 0.0 if ideal else mount.roll_rad
    rot = r_sr @ r_head @ R_REST @ rot_z(roll)
    centre = r_sr @ c_s + np.array([stand.x_mm, stand.y_mm, 0.0])
    return CameraPose(rotation=rot, centre=centre)


def camera(
    params: HeadParams,
    side: str,
    pan: float,
    tilt: float,
    axes_mm: tuple[float, float, float],
    *,
    ideal: bool = False,
) -> Camera:
    intr = params.intrinsics_left if side == "left" else params.intrinsics_right
    return Camera(intr, camera_pose(params, side, pan, tilt, axes_mm, ideal=ideal))


def aim_angles(
    params: HeadParams, side: str, target: np.ndarray, axes_mm: tuple[float, float, float]
) -> tuple[float, float]:
    """Pan and tilt that point the axes' crossing's optical axis at ``target`` (R, mm).

    Used by the simulator to start a scene verged; the controller verges from images.
    """
    stand = params.stand
    r_sr = stand_to_robot(stand)
    a_r = r_sr @ axes_crossing_in_stand(stand, side, *axes_mm) + np.array(
        [stand.x_mm, stand.y_mm, 0.0]
    )
    d = r_sr.T @ (target - a_r)
    d = d / np.linalg.norm(d)
    tilt = float(np.arcsin(np.clip(d[0], -1.0, 1.0)))
    pan = float(np.arctan2(d[1], -d[2]))
    return pan, tilt
