"""Bringing the gripper into both views (the paper's section 6), as plain functions.

The cameras are watched while the arm moves between its search poses: a sighting on the
way is gone back to, at the pose the time of the frame says the arm was at. A gripper
seen in one image is steered by that image alone: its stripes are the image of its own
axes, at a scale the stripes' known size gives (G_l along them, G_w across), so the image
offset P -> O is a move in the gripper's frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from server.pipeline.features import GripperFeatures


def _polar(p: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    return math.hypot(p[0], p[1]), math.atan2(p[1], p[0]), float(p[2])


def between(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, f: float
) -> np.ndarray:
    """The pose a fraction ``f`` of the way from ``a`` to ``b``, radius, heading and height
    interpolated (a joint-interpolated move turns the waist at a steady rate)."""
    ra, ha, za = _polar(a)
    rb, hb, zb = _polar(b)
    f = min(max(f, 0.0), 1.0)
    r, h, z = ra + f * (rb - ra), ha + f * (hb - ha), za + f * (zb - za)
    return np.array([r * math.cos(h), r * math.sin(h), z])


def steer(
    gripper: GripperFeatures,
    obj_uv: np.ndarray,
    heading_rad: float,
    G_l: float,
    G_w: float,
    d_x_mm: float,
) -> np.ndarray:
    """The arm move (robot frame, mm, z 0) that brings P to ``d_x_mm`` before O along the
    gripper's axis, from one image: the offset P -> O in the basis of the stripes' image
    directions (axis: g_l pixels per G_l mm, lateral: g_w pixels per G_w mm). The view's
    depth is unknown, so a height difference reads as a shift along the axis: a move to
    look again from, not to grasp from."""
    basis = np.column_stack(
        [gripper.axis_dir * (gripper.g_l / G_l), gripper.lateral_dir * (gripper.g_w / G_w)]
    )
    along, across = np.linalg.lstsq(basis, np.asarray(obj_uv, float) - gripper.p, rcond=None)[0]
    along -= d_x_mm
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([along * c - across * s, along * s + across * c, 0.0])
