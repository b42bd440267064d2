"""Scene nodes as plain values: what one viser primitive shows, in metres.

Nodes are frozen dataclasses of tuples, so that two scenes compare by value and only the
nodes that changed are sent to the browser again. ``add`` draws a node under a name
(viser replaces a node added again under the same name).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Rgb = tuple[int, int, int]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)


def metres(v_mm: Any) -> Vec3:
    """A point or vector in mm (the code's unit) as metres (the view's unit)."""
    x, y, z = (float(c) / 1000.0 for c in v_mm)
    return (x, y, z)


@dataclass(frozen=True)
class Axes:
    """A coordinate frame drawn as three axes."""

    position_m: Vec3
    """Origin in the robot frame R."""
    wxyz: Quat = IDENTITY
    """Orientation in R (scalar first)."""
    length_m: float = 0.05
    """Length of each axis."""

    def add(self, scene: Any, name: str) -> Any:
        return scene.add_frame(
            name,
            axes_length=self.length_m,
            axes_radius=self.length_m / 25,
            wxyz=self.wxyz,
            position=self.position_m,
        )


@dataclass(frozen=True)
class Points:
    """A point cloud: one point per entry."""

    points_m: tuple[Vec3, ...]
    """The points in R."""
    color: Rgb
    """One colour for all of them."""
    size_m: float = 0.008
    """Point size."""

    def add(self, scene: Any, name: str) -> Any:
        return scene.add_point_cloud(
            name,
            points=np.array(self.points_m, dtype=np.float32).reshape(-1, 3),
            colors=self.color,
            point_size=self.size_m,
            point_shape="circle",
            precision="float32",
        )


@dataclass(frozen=True)
class Segments:
    """Straight line segments."""

    segments_m: tuple[tuple[Vec3, Vec3], ...]
    """Start and end of each segment, in R."""
    color: Rgb
    """One colour for all of them."""
    thickness_m: float = 0.002
    """Line thickness."""

    def add(self, scene: Any, name: str) -> Any:
        return scene.add_line_segments(
            name,
            points=np.array(self.segments_m, dtype=np.float32).reshape(-1, 2, 3),
            colors=self.color,
            thickness=self.thickness_m,
        )


@dataclass(frozen=True)
class Box:
    """A box, possibly translucent."""

    position_m: Vec3
    """Centre in R."""
    dimensions_m: Vec3
    """Size along its own x, y, z."""
    color: Rgb
    wxyz: Quat = IDENTITY
    """Orientation in R."""
    opacity: float | None = None
    """None: opaque."""

    def add(self, scene: Any, name: str) -> Any:
        return scene.add_box(
            name,
            color=self.color,
            dimensions=self.dimensions_m,
            opacity=self.opacity,
            wxyz=self.wxyz,
            position=self.position_m,
            cast_shadow=False,
        )


@dataclass(frozen=True)
class Sphere:
    """A small ball marking a point (an object's centre of gravity)."""

    position_m: Vec3
    """Centre in R."""
    radius_m: float
    color: Rgb
    opacity: float | None = None
    """None: opaque."""

    def add(self, scene: Any, name: str) -> Any:
        return scene.add_icosphere(
            name,
            radius=self.radius_m,
            color=self.color,
            subdivisions=2,
            opacity=self.opacity,
            position=self.position_m,
            cast_shadow=False,
        )


@dataclass(frozen=True)
class Quad:
    """A flat four-cornered patch seen from both sides (an object plane Π)."""

    corners_m: tuple[Vec3, Vec3, Vec3, Vec3]
    """Corners in R, in order around the patch."""
    color: Rgb
    opacity: float = 0.25
    """Translucent, so that what lies behind stays visible."""

    def add(self, scene: Any, name: str) -> Any:
        return scene.add_mesh_simple(
            name,
            vertices=np.array(self.corners_m, dtype=np.float32),
            faces=np.array([[0, 1, 2], [0, 2, 3]], dtype=np.uint32),
            color=self.color,
            opacity=self.opacity,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )


@dataclass(frozen=True)
class Frustum:
    """A camera's field of view (OpenCV axes: x right, y down, z forward)."""

    position_m: Vec3
    """Optical centre in R."""
    wxyz: Quat
    """Camera orientation in R."""
    fov_y_rad: float
    """Vertical field of view."""
    aspect: float
    """Image width over height, in angle."""
    color: Rgb
    depth_m: float = 0.08
    """How far the drawn frustum reaches."""

    def add(self, scene: Any, name: str) -> Any:
        return scene.add_camera_frustum(
            name,
            fov=self.fov_y_rad,
            aspect=self.aspect,
            scale=self.depth_m,
            thickness=0.002,
            color=self.color,
            wxyz=self.wxyz,
            position=self.position_m,
        )


Node = Axes | Points | Segments | Box | Sphere | Quad | Frustum
