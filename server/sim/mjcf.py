"""The MuJoCo model of the world: the scene's MJCF (``assets/graspd_rig``) plus what a trial
varies, the posts and the objects on them.

Millimetres in the rest of the simulator, metres here (MuJoCo's SI units).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from server.sim.scene import PIVOT_FIXED_FACE_MM, GripperGeometry, SceneObject

ASSETS = Path(__file__).parent / "assets" / "graspd_rig"
SCENE_XML = ASSETS / "scene.xml"
PIVOT_GRIPPER_XML = ASSETS / "so101_gripper.xml"
"""The SO-101's gripper: a fixed jaw and a moving one on a pivot (``GripperGeometry.pivot_mm``)."""
MM = 1e-3

GRIPPER_GEOMS = ("palm", "jaw_left", "jaw_right")
"""The parts of the arm that take part in contacts (the rest is only drawn)."""


@dataclass(frozen=True)
class Built:
    model: mujoco.MjModel
    object_bodies: tuple[int, ...]
    object_geoms: tuple[int, ...]


def _yaw_quat(yaw: float) -> list[float]:
    return [float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2))]


def _jaws(spec: mujoco.MjSpec, g: GripperGeometry) -> None:
    """The jaws as built: inner faces at ±q as in gripper.xml, ``g``'s thickness and depth."""
    for name, side in (("jaw_left", 1.0), ("jaw_right", -1.0)):
        geom = spec.geom(name)
        half_y, half_z = g.jaw_thickness_mm * MM / 2, g.jaw_height_mm * MM / 2
        geom.size = [g.jaw_length_mm * MM / 2, half_y, half_z]
        geom.pos = [0.0, side * half_y, -half_z]


def _pivot_gripper_scene(scene: Path, g: GripperGeometry) -> mujoco.MjSpec:
    """The scene with the SO-101's pivoting gripper (``PIVOT_GRIPPER_XML``) in place of the
    parallel one; its moving jaw's pivot ``g.pivot_mm`` behind the tips."""
    xml = scene.read_text().replace('file="gripper.xml"', f'file="{PIVOT_GRIPPER_XML.name}"')
    spec = mujoco.MjSpec.from_string(
        xml, include={PIVOT_GRIPPER_XML.name: PIVOT_GRIPPER_XML.read_bytes()}
    )
    assert g.pivot_mm is not None
    half_len = g.jaw_length_mm * MM / 2
    jaw = spec.body("jaw_left")
    jaw.pos = [half_len - g.pivot_mm * MM, -PIVOT_FIXED_FACE_MM * MM, 0.0]
    half_y, half_z = g.jaw_thickness_mm * MM / 2, g.jaw_height_mm * MM / 2
    moving, fixed = spec.geom("jaw_left"), spec.geom("jaw_right")
    moving.size = fixed.size = [half_len, half_y, half_z]
    moving.pos = [g.pivot_mm * MM - half_len, half_y, -half_z]
    fixed.pos = [0.0, -PIVOT_FIXED_FACE_MM * MM - half_y, -half_z]
    return spec


def build(
    objects: list[SceneObject], scene: Path = SCENE_XML, gripper: GripperGeometry | None = None
) -> Built:
    """The scene with a post under each raised object and each object a free body resting
    on it (placed touching its support, upright at its yaw); the jaws ``gripper``'s."""
    if gripper is not None and gripper.pivot_mm is not None:
        spec = _pivot_gripper_scene(scene, gripper)
    else:
        spec = mujoco.MjSpec.from_file(str(scene))
        if gripper is not None and gripper != GripperGeometry():  # the XML's own, exactly
            _jaws(spec, gripper)
    support = spec.find_default("support")
    world = spec.worldbody
    for i, obj in enumerate(objects):
        x, y, z = (float(v) * MM for v in obj.position)
        if z > 0.5 * MM:  # the post, as the renderer draws it (post_solid)
            s = obj.post_diameter_mm * MM / 2
            world.add_geom(
                default=support,
                name=f"post{i}",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[s, s, z / 2],
                pos=[x, y, z / 2],
            )
        cls = spec.find_default("object" if i == 0 else "distractor")
        body = world.add_body(
            name=f"object{i}", pos=[x, y, z + obj.height * MM / 2], quat=_yaw_quat(obj.yaw_rad)
        )
        body.add_freejoint(name=f"object{i}")
        if obj.shape == "cylinder":
            kind, size = (
                mujoco.mjtGeom.mjGEOM_CYLINDER,
                [obj.diameter_mm * MM / 2, obj.height_mm * MM / 2, 0],
            )
        else:
            kind, size = mujoco.mjtGeom.mjGEOM_BOX, [v * MM / 2 for v in obj.size_mm]
        body.add_geom(default=cls, name=f"object{i}", type=kind, size=size)
    model = spec.compile()
    n = len(objects)
    return Built(
        model,
        tuple(model.body(f"object{i}").id for i in range(n)),
        tuple(model.geom(f"object{i}").id for i in range(n)),
    )
