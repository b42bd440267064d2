"""What the cameras see, as convex solids in the robot frame.

The scene follows docs/rig.md's segmentation brief: a dark table and arm, black jaws with white
stripes on their top edges, a bright object on a thin dark post (the pedestal that sets its
height), and optional bright distractors larger than the object.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from server.sim.geometry import BOX_FACES, box_corners, rot_y, rot_z

# Intensities before lighting (0-255).
TABLE = 42
ARM = 30
JAW = 14
STRIPE = 235
OBJECT_TOP = 215
OBJECT_SIDE = 170
POST = 55

# Labels for ground-truth masks.
LABEL_OBJECT_TOP = 1
LABEL_OBJECT_SIDE = 2
LABEL_STRIPE_A = 3
LABEL_STRIPE_B = 4
LABEL_GRIPPER = 5
LABEL_OTHER = 6


PIVOT_FIXED_FACE_MM = 16.0
"""A pivoting gripper's fixed jaw: its inner face this far from P across the axis (P is over
the gap's centre at a 32 mm opening)."""


@dataclass(frozen=True)
class GripperGeometry:
    """The jaws as built (the controller knows G_l and the commanded opening only)."""

    stripe_length_mm: float = 32.0
    """G_l: length of each white stripe."""
    stripe_width_mm: float = 4.0
    jaw_length_mm: float = 34.0
    jaw_thickness_mm: float = 4.0
    jaw_height_mm: float = 18.0
    """From the stripe (top edge) down to the jaw tip (the controller's jaw depth)."""
    stripe_frame_mm: float | None = None
    """None: each stripe on its jaw's top edge, as far apart as the jaws. A width: the
    stripes on a plate fixed to the gripper, this far apart whatever the opening (the
    SO-101's fiducial plate, docs/so101.md)."""
    pivot_mm: float | None = None
    """None: two parallel jaws, symmetric about P (the Movemaster's). A length: one jaw fixed
    (on -y, its inner face ``PIVOT_FIXED_FACE_MM`` from P) and the other turning about a
    vertical axis this far behind its tip, lying against the fixed one at angle 0 (the
    SO-101's, 79.8 mm); its opening is then the arc its tip has swung (so101_gripper.xml)."""

    def off_nominal(self, length: float, spacing: float, depth: float) -> GripperGeometry:
        """The jaws as built off these nominal ones by relative errors: stripes ``length``
        longer, their centres further apart by ``spacing`` × (G_w − opening) (thicker jaws, each
        stripe still covering its jaw's top edge), jaws ``depth`` deeper (0: as nominal)."""
        return GripperGeometry(
            stripe_length_mm=self.stripe_length_mm * (1 + length),
            stripe_width_mm=self.stripe_width_mm * (1 + spacing),
            jaw_length_mm=self.jaw_length_mm,
            jaw_thickness_mm=self.jaw_thickness_mm * (1 + spacing),
            jaw_height_mm=self.jaw_height_mm * (1 + depth),
            stripe_frame_mm=self.stripe_frame_mm,
            pivot_mm=self.pivot_mm,
        )


@dataclass
class SceneObject:
    """A graspable (or distracting) object standing on a post of its base height."""

    position: np.ndarray
    """Centre of its base in R, mm; z is the post's height (0: on the table)."""
    shape: str = "cylinder"
    """``cylinder`` or ``box``."""
    diameter_mm: float = 15.0
    height_mm: float = 10.0
    size_mm: tuple[float, float, float] = (15.0, 15.0, 10.0)
    """Box size (x, y, z) for ``shape = box``."""
    yaw_rad: float = 0.0
    post_diameter_mm: float = 6.0
    brightness: float = 1.0

    @property
    def top_centre(self) -> np.ndarray:
        return self.position + np.array([0.0, 0.0, self.height])

    @property
    def height(self) -> float:
        return self.height_mm if self.shape == "cylinder" else self.size_mm[2]

    @property
    def half_width(self) -> float:
        """Largest horizontal half-extent (what the jaws must clear)."""
        if self.shape == "cylinder":
            return self.diameter_mm / 2
        return float(np.hypot(self.size_mm[0], self.size_mm[1]) / 2)


@dataclass
class Solid:
    """A convex solid: faces (each k x 3, counter-clockwise from outside) or a cylinder."""

    faces: list[np.ndarray] = field(default_factory=list)
    intensity: list[float] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    cylinder: tuple[np.ndarray, float, float] | None = None  # base centre, radius, height
    cyl_axis: np.ndarray | None = None
    """The cylinder's axis (unit, base to top); None: upright."""
    cyl_intensity: tuple[float, float] = (OBJECT_SIDE, OBJECT_TOP)
    cyl_labels: tuple[int, int] = (LABEL_OBJECT_SIDE, LABEL_OBJECT_TOP)
    centre: np.ndarray = field(default_factory=lambda: np.zeros(3))


def box_solid(
    centre: np.ndarray, rot: np.ndarray, size: tuple[float, float, float], value: float, label: int
) -> Solid:
    corners = box_corners(centre, rot, np.asarray(size) / 2)
    faces = [corners[list(f)] for f in BOX_FACES]
    return Solid(faces, [value] * 6, [label] * 6, centre=centre)


def gripper_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Gripper frame in R: x along the gripper axis, y to its left, z up at pitch 0."""
    from server.sim.geometry import rot_x

    return np.asarray(rot_z(yaw) @ rot_y(-pitch) @ rot_x(roll))


def gripper_solids(
    p: np.ndarray, yaw: float, pitch: float, roll: float, opening: float, g: GripperGeometry
) -> list[Solid]:
    """Body, forearm, the two jaws and their stripes; P is the stripes' square centre."""
    r = gripper_rotation(yaw, pitch, roll)
    out: list[Solid] = []
    body_len = 40.0
    body_c = p + r @ np.array([-(g.jaw_length_mm / 2 + body_len / 2), 0.0, -4.0])
    out.append(box_solid(body_c, r, (body_len, 32 + 2 * g.jaw_thickness_mm + 8, 22), ARM, 6))
    # Forearm: back toward the base and up, as a 5-DOF arm's last link reaches the wrist.
    fa_dir = r @ np.array([-np.cos(0.5), 0.0, np.sin(0.5)])
    fa_c = body_c + fa_dir * 95.0
    fa_rot = np.column_stack([fa_dir, r[:, 1], np.cross(fa_dir, r[:, 1])])
    out.append(box_solid(fa_c, fa_rot, (150.0, 30.0, 26.0), ARM, LABEL_OTHER))
    jaw_size = (g.jaw_length_mm, g.jaw_thickness_mm, g.jaw_height_mm)
    for k, side in enumerate((1.0, -1.0)):
        y_jaw = side * (opening / 2 + g.jaw_thickness_mm / 2)
        jaw_c = p + r @ np.array([0.0, y_jaw, -g.jaw_height_mm / 2])
        jaw_rot = r
        if g.pivot_mm is not None:
            jaw_c, jaw_rot = _pivot_jaw(p, r, opening, g, moving=side > 0)
        out.append(box_solid(jaw_c, jaw_rot, jaw_size, JAW, LABEL_GRIPPER))
        if g.stripe_frame_mm is not None:
            y_jaw = side * (g.stripe_frame_mm / 2 + g.jaw_thickness_mm / 2)
        stripe_c = p + r @ np.array([0.0, y_jaw, 0.4])
        stripe = (g.stripe_length_mm, g.stripe_width_mm, 0.8)
        out.append(box_solid(stripe_c, r, stripe, STRIPE, LABEL_STRIPE_A + k))
    return out


def _pivot_jaw(
    p: np.ndarray, r: np.ndarray, opening: float, g: GripperGeometry, moving: bool
) -> tuple[np.ndarray, np.ndarray]:
    """A pivoting gripper's jaw (``GripperGeometry.pivot_mm``): its box's centre and frame."""
    assert g.pivot_mm is not None
    t, half_len = g.jaw_thickness_mm, g.jaw_length_mm / 2
    if not moving:
        return p + r @ np.array([0.0, -PIVOT_FIXED_FACE_MM - t / 2, -g.jaw_height_mm / 2]), r
    q = opening / g.pivot_mm  # the arc its tip swung, over its radius
    pivot = np.array([half_len - g.pivot_mm, -PIVOT_FIXED_FACE_MM, 0.0])
    turn = rot_z(q)
    local = pivot + turn @ np.array([g.pivot_mm - half_len, t / 2, -g.jaw_height_mm / 2])
    return p + r @ local, r @ turn


def post_solid(obj: SceneObject) -> list[Solid]:
    """The thin dark post that holds the object at its height (none on the table)."""
    if obj.position[2] <= 0.5:
        return []
    post_c = obj.position - np.array([0.0, 0.0, obj.position[2] / 2])
    s = obj.post_diameter_mm
    return [box_solid(post_c, np.eye(3), (s, s, float(obj.position[2])), POST, LABEL_OTHER)]


def body_solid(
    obj: SceneObject, base: np.ndarray, primary: bool, rotation: np.ndarray | None = None
) -> Solid:
    """The object itself with its base centre at ``base``, its frame ``rotation`` (its z
    axis the object's; default: upright at its own yaw)."""
    rot = rot_z(obj.yaw_rad) if rotation is None else np.asarray(rotation)
    up = rot[:, 2]
    top_label = LABEL_OBJECT_TOP if primary else LABEL_OTHER
    side_label = LABEL_OBJECT_SIDE if primary else LABEL_OTHER
    b = obj.brightness
    if obj.shape == "cylinder":
        return Solid(
            cylinder=(base, obj.diameter_mm / 2, obj.height_mm),
            cyl_axis=None if up[2] == 1.0 else up,  # upright: the exact z-aligned rings
            cyl_intensity=(OBJECT_SIDE * b, OBJECT_TOP * b),
            cyl_labels=(side_label, top_label),
            centre=base + up * (obj.height_mm / 2),
        )
    c = base + up * (obj.size_mm[2] / 2)
    sol = box_solid(c, rot, obj.size_mm, OBJECT_SIDE * b, side_label)
    sol.intensity[5] = OBJECT_TOP * b
    sol.labels[5] = top_label
    return sol
