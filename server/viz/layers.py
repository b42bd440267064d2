"""The view's layers as node tables: pure functions from the views to named nodes.

- ``static_layer``: what is true by definition: the robot frame R and the table (z = 0).
- ``controller_layer``: the controller's own data: the reported gripper, and per grasp the
  gripper P at each look, the estimated object O = P + estimate, the estimated reference
  point and the commanded moves. The controller does not know the cameras' poses, so no
  camera appears here.
- ``truth_layer``: the simulated rig's truth, translucent: the true gripper and object, the
  stand, both cameras (frustums, optical axes and the object planes Π through the true P
  perpendicular to each optical axis) and the true path at each look.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import viser.transforms as vtf

from server.viz.nodes import (
    Axes,
    Box,
    Frustum,
    Node,
    Points,
    Quad,
    Rgb,
    Segments,
    Sphere,
    metres,
)
from server.viz.views import ArmView, CameraTruth, GraspView, TruthView, Vec3

CONTROLLER = "/controller"
TRUTH = "/truth"

TABLE_MM = ((-150.0, 800.0), (-500.0, 500.0), 20.0)
"""The table's x and y extent and its thickness (its top is z = 0)."""
PLANE_SIDE_MM = 120.0
"""Side of the square drawn for each object plane Π."""
CAMERA_COLORS: dict[str, Rgb] = {"left": (70, 120, 255), "right": (255, 80, 80)}
TRUTH_OPACITY = 0.35

# Controller colours are saturated, truth colours pale: the two layers overlap on purpose.
P_COLOR: Rgb = (255, 150, 0)
O_COLOR: Rgb = (230, 40, 200)
REF_COLOR: Rgb = (255, 230, 0)
TRUE_P_COLOR: Rgb = (90, 220, 120)
TRUE_O_COLOR: Rgb = (120, 230, 255)
STAND_COLOR: Rgb = (150, 150, 160)
CHOSEN_COLOR: Rgb = (255, 60, 255)
"""The operator's chosen object, as the camera overlay rings it."""


def _yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    w, x, y, z = (float(c) for c in vtf.SO3.from_z_radians(yaw_rad).wxyz)
    return (w, x, y, z)


def _quat(rotation: np.ndarray) -> tuple[float, float, float, float]:
    w, x, y, z = (float(c) for c in vtf.SO3.from_matrix(rotation).wxyz)
    return (w, x, y, z)


def static_layer() -> dict[str, Node]:
    (x0, x1), (y0, y1), thick = TABLE_MM
    return {
        "/robot": Axes((0.0, 0.0, 0.0), length_m=0.1),
        "/table": Box(
            metres(((x0 + x1) / 2, (y0 + y1) / 2, -thick / 2)),
            metres((x1 - x0, y1 - y0, thick)),
            (60, 60, 66),
            opacity=0.6,
        ),
    }


def controller_layer(grasp: GraspView, arm: ArmView | None) -> dict[str, Node]:
    nodes: dict[str, Node] = {}
    if arm is not None:
        nodes[f"{CONTROLLER}/arm"] = Axes(metres(arm.position_mm), _yaw(arm.yaw_rad), 0.04)
    reps = grasp.repetitions
    if not reps:
        return nodes
    path = tuple(metres(r.gripper_mm) for r in reps)
    nodes[f"{CONTROLLER}/path/gripper"] = Points(path, P_COLOR)
    nodes[f"{CONTROLLER}/path/object"] = Points(
        tuple(metres(r.object_mm) for r in reps), O_COLOR, 0.006
    )
    if len(path) >= 2:
        nodes[f"{CONTROLLER}/path/line"] = Segments(tuple(itertools.pairwise(path)), P_COLOR)
    moves = tuple(
        (metres(r.gripper_mm), metres(np.add(r.gripper_mm, r.command_mm)))
        for r in reps
        if any(r.command_mm)
    )
    if moves:
        nodes[f"{CONTROLLER}/path/commands"] = Segments(moves, (255, 200, 120), 0.001)
    last = reps[-1]
    p = last.gripper_mm
    nodes[f"{CONTROLLER}/gripper"] = Axes(metres(p), _yaw(math.atan2(p[1], p[0])))
    nodes[f"{CONTROLLER}/object"] = Sphere(metres(last.object_mm), 0.0075, O_COLOR)
    nodes[f"{CONTROLLER}/reference"] = Sphere(metres(last.reference_mm), 0.004, REF_COLOR)
    return nodes


def truth_layer(truth: TruthView) -> dict[str, Node]:
    nodes: dict[str, Node] = {}
    p = truth.gripper_mm
    nodes[f"{TRUTH}/gripper/frame"] = Axes(metres(p), _yaw(truth.gripper_yaw_rad), 0.03)
    # The jaws' block: stripes on top (at P), jaws reaching 18 mm down.
    nodes[f"{TRUTH}/gripper/jaws"] = Box(
        metres((p[0], p[1], p[2] - 9.0)),
        metres((34.0, truth.opening_mm + 8.0, 18.0)),
        TRUE_P_COLOR,
        _yaw(truth.gripper_yaw_rad),
        TRUTH_OPACITY,
    )
    if truth.object_mm is not None:
        nodes[f"{TRUTH}/object"] = Sphere(
            metres(truth.object_mm), 0.0075, TRUE_O_COLOR, TRUTH_OPACITY
        )
    if truth.chosen_mm is not None:
        nodes[f"{TRUTH}/chosen"] = Sphere(metres(truth.chosen_mm), 0.016, CHOSEN_COLOR, 0.3)
    nodes.update(_stand(truth))
    for side, cam in (("left", truth.left), ("right", truth.right)):
        nodes.update(_camera(side, cam, p, truth.object_mm))
    if truth.path:
        grippers = tuple(metres(s.gripper_mm) for s in truth.path)
        nodes[f"{TRUTH}/path/gripper"] = Points(grippers, TRUE_P_COLOR, 0.006)
        if len(grippers) >= 2:
            nodes[f"{TRUTH}/path/line"] = Segments(
                tuple(itertools.pairwise(grippers)), TRUE_P_COLOR, 0.001
            )
        objects = tuple(metres(s.object_mm) for s in truth.path if s.object_mm is not None)
        if objects:
            nodes[f"{TRUTH}/path/object"] = Points(objects, TRUE_O_COLOR, 0.006)
    return nodes


def _camera(
    side: str, cam: CameraTruth, gripper_mm: Vec3, object_mm: Vec3 | None
) -> dict[str, Node]:
    color = CAMERA_COLORS[side]
    rot = np.array(cam.rotation)
    c = np.array(cam.centre_mm)
    d = rot[:, 2]
    # Π passes through P, perpendicular to the optical axis; the axis pierces it at its foot.
    depth = float((np.array(gripper_mm) - c) @ d)
    foot = c + depth * d
    half = PLANE_SIDE_MM / 2
    ex, ey = rot[:, 0] * half, rot[:, 1] * half
    corners = (foot - ex - ey, foot + ex - ey, foot + ex + ey, foot - ex + ey)
    # The axis reaches a little beyond Π or the object, whichever is farther: vergence aims
    # it at the object.
    reach = max(depth, 0.0 if object_mm is None else float((np.array(object_mm) - c) @ d))
    base = f"{TRUTH}/cameras/{side}"
    return {
        f"{base}/frustum": Frustum(metres(c), _quat(rot), cam.fov_y_rad, cam.aspect, color),
        f"{base}/axis": Segments(((metres(c), metres(c + 1.1 * max(reach, 0.0) * d)),), color),
        f"{base}/plane": Quad(
            (metres(corners[0]), metres(corners[1]), metres(corners[2]), metres(corners[3])),
            color,
        ),
    }


def _stand(truth: TruthView) -> dict[str, Node]:
    # truth() gives the stand's placement and the cameras, not the beam's height: the beam is
    # drawn just above the cameras, which hang below their pan-tilt axes.
    centres = np.array([truth.left.centre_mm, truth.right.centre_mm])
    top = float(centres[:, 2].mean()) + 60.0
    sx, sy, _ = truth.stand_mm
    yaw = truth.stand_yaw_rad
    along = np.array([-math.sin(yaw), math.cos(yaw), 0.0])  # the baseline: S's y axis
    origin = np.array([sx, sy, top])
    offsets = (centres - origin) @ along
    span = float(np.ptp(offsets)) + 120.0
    mid = origin + along * float(offsets.mean())
    mounts = tuple(
        (metres(origin + along * off), metres(c)) for off, c in zip(offsets, centres, strict=True)
    )
    return {
        f"{TRUTH}/stand/column": Box(
            metres((sx, sy, top / 2)),
            metres((40.0, 40.0, top)),
            STAND_COLOR,
            _yaw(yaw),
            TRUTH_OPACITY,
        ),
        f"{TRUTH}/stand/beam": Box(
            metres(mid), metres((40.0, span, 30.0)), STAND_COLOR, _yaw(yaw), TRUTH_OPACITY
        ),
        f"{TRUTH}/stand/mounts": Segments(mounts, STAND_COLOR, 0.004),
    }
