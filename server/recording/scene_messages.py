"""Foxglove's geometry messages as dataclasses: ``foxglove.FrameTransform`` and
``foxglove.SceneUpdate`` with the parts of them that graspd fills.

Field names and nesting are Foxglove's (its JSON encoding of the schemas), so that its 3-D
panel reads them by schema name; lengths in metres, as Foxglove expects (the code's mm are
converted where these are built, in ``rig_frames``). Primitive lists graspd never fills
(arrows, cylinders, triangles, models) are typed as plain objects and always empty.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from server.recording.messages import Time


@dataclass(frozen=True)
class Vector3:
    """A position or size, metres."""

    x: float
    """Along x."""
    y: float
    """Along y."""
    z: float
    """Along z."""


@dataclass(frozen=True)
class Quaternion:
    """A rotation (Foxglove's order: vector part first, then w)."""

    x: float
    """Vector part, x."""
    y: float
    """Vector part, y."""
    z: float
    """Vector part, z."""
    w: float
    """Scalar part."""


IDENTITY = Quaternion(0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class FrameTransform:
    """Where a child frame is in its parent (``foxglove.FrameTransform``)."""

    timestamp: Time
    """When the transform held."""
    parent_frame_id: str
    """The frame it is given in (``robot``, ``stand`` ...)."""
    child_frame_id: str
    """The frame it places (``gripper``, ``camera_left`` ...)."""
    translation: Vector3
    """The child's origin in the parent, metres."""
    rotation: Quaternion
    """The child's orientation in the parent."""


@dataclass(frozen=True)
class Pose:
    """A position and orientation in an entity's frame."""

    position: Vector3
    """Metres."""
    orientation: Quaternion
    """Rotation from the entity's frame."""


@dataclass(frozen=True)
class Color:
    """RGBA, each 0 to 1."""

    r: float
    """Red."""
    g: float
    """Green."""
    b: float
    """Blue."""
    a: float
    """Opacity (1: opaque)."""


@dataclass(frozen=True)
class SpherePrimitive:
    """A ball (an estimated or true point)."""

    pose: Pose
    """Its centre."""
    size: Vector3
    """Diameters along x, y, z, metres."""
    color: Color
    """Its colour."""


@dataclass(frozen=True)
class CubePrimitive:
    """A box (the true jaws' block)."""

    pose: Pose
    """Its centre and orientation."""
    size: Vector3
    """Edges along its x, y, z, metres."""
    color: Color
    """Its colour."""


@dataclass(frozen=True)
class LinePrimitive:
    """A polyline (an approach path)."""

    type: int
    """0: a strip through the points; 1: a closed loop; 2: separate segments."""
    pose: Pose
    """The points' origin."""
    thickness: float
    """Line width, metres (pixels when ``scale_invariant``)."""
    scale_invariant: bool
    """Width in pixels rather than metres."""
    points: list[Vector3]
    """The points, in order."""
    color: Color
    """One colour for the whole line."""
    colors: list[Color] = field(default_factory=list)
    """Per point (empty: ``color``)."""
    indices: list[int] = field(default_factory=list)
    """Which points to draw (empty: all, in order)."""


@dataclass(frozen=True)
class TextPrimitive:
    """A label."""

    pose: Pose
    """Where it sits."""
    billboard: bool
    """Always faces the viewer."""
    font_size: float
    """Pixels when ``scale_invariant``."""
    scale_invariant: bool
    """Keeps its size on screen whatever the zoom."""
    color: Color
    """Its colour."""
    text: str
    """What it says."""


@dataclass(frozen=True)
class KeyValuePair:
    """A metadata entry."""

    key: str
    """Its name."""
    value: str
    """Its value."""


@dataclass(frozen=True)
class SceneEntity:
    """A named group of primitives; a newer entity with the same id replaces it."""

    timestamp: Time
    """When it held."""
    frame_id: str
    """The frame its primitives are given in."""
    id: str
    """``estimate`` or ``truth``."""
    lifetime: Time
    """How long it stays (zero: until replaced)."""
    frame_locked: bool
    """Moves with its frame after it was sent."""
    metadata: list[KeyValuePair] = field(default_factory=list)
    """Free-form key/values (the grasp id)."""
    arrows: list[dict[str, Any]] = field(default_factory=list)
    """Unused."""
    cubes: list[CubePrimitive] = field(default_factory=list)
    """Boxes."""
    spheres: list[SpherePrimitive] = field(default_factory=list)
    """Balls."""
    cylinders: list[dict[str, Any]] = field(default_factory=list)
    """Unused."""
    lines: list[LinePrimitive] = field(default_factory=list)
    """Polylines."""
    triangles: list[dict[str, Any]] = field(default_factory=list)
    """Unused."""
    texts: list[TextPrimitive] = field(default_factory=list)
    """Labels."""
    models: list[dict[str, Any]] = field(default_factory=list)
    """Unused."""


@dataclass(frozen=True)
class SceneEntityDeletion:
    """Removes an entity (or all)."""

    timestamp: Time
    """Entities older than this go."""
    type: int
    """0: the one with ``id``; 1: all."""
    id: str
    """The entity's id (with ``type`` 0)."""


@dataclass(frozen=True)
class SceneUpdate:
    """Entities to draw and to remove (``foxglove.SceneUpdate``)."""

    deletions: list[SceneEntityDeletion]
    """Removed first."""
    entities: list[SceneEntity]
    """Then these are drawn (replacing any with the same id)."""
