"""The grasp controller: eq 8's proportional look-and-move step and the ballistic grasp.

Pure: it turns estimates into arm targets. ``server.control.loops`` runs it on devices.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from server.pipeline.features import ImageFeatures
from server.pipeline.paper import control_step


class Outcome(StrEnum):
    SUCCEEDED = "succeeded"
    LOST_TARGET = "lost_target"
    UNREACHABLE = "unreachable"
    TIMED_OUT = "timed_out"
    CANCELLED = "cancelled"
    FAULTED = "faulted"
    FAILED = "failed"
    """The grasp ran but the object was not held after the lift."""


@dataclass(frozen=True)
class GraspParams:
    gains: tuple[float, float, float] = (0.7, 0.7, 0.7)
    """K_x, K_y, K_z of eq 8 (each < 1)."""
    d_x_mm: float = 40.0
    """D_x: the reference point's offset before the object, toward the base."""
    tolerance_mm: float = 1.0
    """Stop when every axis is within this of the reference point."""
    max_repetitions: int = 30
    max_step_mm: float = 80.0
    """Longest single approach move (a wrong estimate cannot throw the arm far)."""
    min_step_mm: float = 1.5
    """An axis still out of tolerance whose proportional step is shorter than this moves by
    its whole error instead: steps under the arm's resolution would not move it at all."""
    stripe_length_mm: float = 32.0
    """G_l: the stripes' known length."""
    jaw_open_mm: float = 32.0
    """G_w during the approach (the paper's maximum opening)."""
    jaw_depth_mm: float = 18.0
    """How far the jaws reach below P (a fact of the gripper, like G_l)."""
    keep_clear_mm: float = 16.0
    """Margin round the jaws' footprint (G_l along the axis, the opening and a 4 mm plate
    each side across it, centred on P) within which O keeps the approach from bringing the
    jaws' bottom below O + ``top_clearance_mm``: half a wide object (12 mm) and 4 mm. Along
    the axis that is 32 mm from P, short of D_x, so the reference point itself lies outside;
    across it 36 mm, as a jaw reaches 20 mm to the side (a disc round P missed a jaw that
    swept down through an object 29 mm to the side of P)."""
    top_clearance_mm: float = 10.0
    """O is the object's image centroid; its top is up to ~5 mm above it (a 10 mm cylinder)."""
    clearance_mm: float = 30.0
    """Height above the object for the move over it."""
    straddle_margin_mm: float = 3.0
    """Room each side between the object's estimated width and an open jaw's inner face,
    beyond the approach's tolerance, for the rise and the move over the object to be one
    move: the open jaws then pass either side of it. In the MuJoCo world (docs/physics.md)
    the one move first touched a cylinder at 2 mm less room than that; with less room the
    arm rises first, then moves over."""
    revisit_mm: float = 0.5
    """An approach pose this close to an earlier one counts as the same: the loop is cycling
    (the arm, up to ~3.5 mm a count, cannot land nearer), and grasps from the best of them."""
    object_still_px: float = 2.0
    """O may move this far in the images over a move of the arm alone (the segmentation's
    jitter, the jaws' shadow at the blob's edge); further, and the cameras or the object
    moved under the move: a learning estimate does not learn from it (``scene_moved``)."""
    grasp_margin_mm: float = 8.0
    """Opening beyond the object's estimated size before closing."""
    lift_mm: float = 50.0
    z_min_mm: float = 23.0
    """Lowest P the approach and the grasp ask for: ``FLOOR_MARGIN_MM`` above the arm's
    workspace floor (the Movemaster's 20 mm table clearance; the grasp loop takes it from
    the arm, ``for_arm``). The unit refuses a target on the floor itself more often
    than not (ER 2, a latched fault): it checks the pose its encoder counts make, up to about
    2.5 mm off the one commanded (docs/reliability.md)."""
    fixed_jaw_mm: float | None = None
    """The arm's fixed jaw, if one stays (``ArmBase.fixed_jaw_mm``; taken from the arm,
    ``for_arm``): its inner face this far to the gripper's right of P. None: parallel jaws."""
    fixed_jaw_gap_mm: float = 5.0
    """With a fixed jaw: room between it and the object as the jaws go down (the approach's
    tolerance and the estimate's lateral error, some 2 mm at most on the SO-101 rig); then
    the gripper moves across by as much, less ``fixed_jaw_short_mm``, to bring the fixed
    jaw up to the object where it stands, and the moving jaw closes onto it. (Closing the
    moving jaw alone would push the object across, off what it stands on, and the moving
    jaw would catch that.)"""
    fixed_jaw_short_mm: float = 0.5
    """The move across stops this short of the object's estimated side: the fixed jaw does
    not push it, and the moving jaw closes the rest."""
    grasp_open_mm: float | None = None
    """How wide the jaws open over the object; None: ``jaw_open_mm`` (with a fixed jaw, the
    arm's widest, ``for_arm``)."""
    grasp_height_mm: float = 6.0
    """P this far above the object point at the grasp: the stripes then clear a small
    object's top while the jaws (``jaw_depth_mm`` deep) straddle it."""


FLOOR_MARGIN_MM = 3.0
"""The grasp's lowest P above the arm's own floor (see ``GraspParams.z_min_mm``)."""


def for_arm(
    params: GraspParams,
    floor_mm: float | None,
    fixed_jaw_mm: float | None = None,
    widest_mm: float | None = None,
) -> GraspParams:
    """``params`` for the arm that runs the grasp: the lowest P just above its own floor
    (unchanged if it cannot tell), and its gripper's fixed jaw, if it has one, with the
    jaws opening to their widest (``widest_mm``) over the object."""
    if floor_mm is not None:
        params = dataclasses.replace(params, z_min_mm=floor_mm + FLOOR_MARGIN_MM)
    if fixed_jaw_mm is not None:
        params = dataclasses.replace(params, fixed_jaw_mm=fixed_jaw_mm, grasp_open_mm=widest_mm)
    return params


def radial(xy: np.ndarray) -> np.ndarray:
    """Unit horizontal direction from the base to ``xy`` (the gripper's axis, no wrist yaw)."""
    r = math.hypot(float(xy[0]), float(xy[1]))
    return np.array([xy[0] / r, xy[1] / r, 0.0]) if r > 1e-9 else np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class Step:
    error: np.ndarray
    """Estimated P minus the reference point, negated: reference − P per axis (mm)."""
    command: np.ndarray
    """The move eq 8 asks for (mm), after the step limit."""
    reached: bool


def approach_step(displacement: np.ndarray, arm_xyz: np.ndarray, params: GraspParams) -> Step:
    """Eq 8 toward the reference point D_x before the object, along the gripper's axis."""
    u = radial(arm_xyz + displacement)
    error = displacement - params.d_x_mm * u
    # An object low on the table puts the reference point below the lowest P allowed: aim
    # at that floor instead, or z would never come within tolerance (the grasp then closes
    # the jaws round the object's upper part, as ``ballistic_plan`` clamps too).
    floor = params.z_min_mm - float(arm_xyz[2])
    low = float(error[2]) < floor
    error[2] = max(float(error[2]), floor)
    reached = bool(np.all(np.abs(error) <= params.tolerance_mm))
    cmd = control_step(displacement, params.gains, params.d_x_mm, u)
    if low:
        cmd[2] = params.gains[2] * error[2]  # eq 8's z toward the floor, not below it
    small = (np.abs(cmd) < params.min_step_mm) & (np.abs(error) > params.tolerance_mm)
    cmd = np.where(small, error, cmd)
    n = float(np.linalg.norm(cmd))
    if n > params.max_step_mm:
        cmd = cmd * (params.max_step_mm / n)
    # With O under the jaws' footprint anywhere along the move, descend no lower than where
    # the jaws' bottom clears it: a gripper that starts above the object would otherwise
    # land a jaw on its top, or sweep one through it, on the way down.
    if over_the_object(displacement, arm_xyz, cmd, params):
        floor = float(displacement[2]) + params.jaw_depth_mm + params.top_clearance_mm
        cmd[2] = max(float(cmd[2]), min(0.0, floor))
    # Never ask for P below the table clearance: a wrong estimate stops at the floor.
    cmd[2] = max(float(cmd[2]), params.z_min_mm - float(arm_xyz[2]))
    return Step(error, cmd, reached)


def over_the_object(
    displacement: np.ndarray, arm_xyz: np.ndarray, cmd: np.ndarray, params: GraspParams, n: int = 9
) -> bool:
    """Whether O (``displacement`` from P) comes within ``keep_clear_mm`` of the jaws'
    footprint anywhere on the straight move ``cmd`` from ``arm_xyz`` (sampled at ``n``
    points; the gripper points radially, so the footprint turns with the heading)."""
    along_max = params.stripe_length_mm / 2 + params.keep_clear_mm
    across_max = params.jaw_open_mm / 2 + 4.0 + params.keep_clear_mm
    for t in np.linspace(0.0, 1.0, n):
        p = arm_xyz[:2] + t * cmd[:2]
        o = displacement[:2] - t * cmd[:2]  # O from P there
        u = radial(p)[:2]
        along, across = float(o @ u), float(o[1] * u[0] - o[0] * u[1])
        if abs(along) < along_max and abs(across) < across_max:
            return True
    return False


def cycling_at_best(
    visits: list[tuple[np.ndarray, float]], xyz: np.ndarray, error_mm: float, revisit_mm: float
) -> bool:
    """Whether the approach should stop here, short of the tolerance: the arm is back where
    it has been (or did not move), so its resolution cannot do better than the poses it has
    cycled through since, and this pose's estimated error (the largest axis) is, to within
    ``revisit_mm``, the least of theirs. ``visits``: (arm pose, estimated error) of the
    earlier repetitions, in order."""
    back = [i for i, (v, _) in enumerate(visits) if float(np.linalg.norm(xyz - v)) <= revisit_mm]
    if not back:
        return False
    return error_mm <= min(e for _, e in visits[back[0] :]) + revisit_mm


def object_shift_px(
    before: dict[str, ImageFeatures], after: dict[str, ImageFeatures]
) -> float | None:
    """How far O moved in the images (the larger of the two cameras', px) between two looks
    with the heads still between them; None where O was not seen in both looks of a camera.
    Only the arm moved, so O should not have: more than the segmentation's jitter means the
    cameras or the object moved under the move."""
    shifts = [
        float(np.linalg.norm(a.obj.o - b.obj.o))
        for b, a in ((before[s], after[s]) for s in before if s in after)
        if a.obj is not None and b.obj is not None
    ]
    return max(shifts) if shifts else None


def excitation_step(
    command: np.ndarray,
    axis: np.ndarray,
    room_mm: float = math.inf,
    min_mm: float = 5.0,
    teach_mm: float = 10.0,
    probe_mm: float = 15.0,
) -> np.ndarray:
    """The move that shows a learning estimate the gripper's ``axis`` (unit, robot frame,
    toward the object) alone, or ``command`` itself (the same object) for now.

    Eq 8's part along the axis goes first when it is long enough to teach (``teach_mm``:
    shorter moves teach little against the arm's quantisation) and, if it goes back, the
    views leave room for it alone (``room_mm``, from the images); else, once the rest of the
    step is done (the gripper level with the reference point), a probe back along the axis,
    away from the object, which the next steps undo: ``probe_mm``, or as far as the views
    leave room for, or none if that is under ``min_mm``.
    Never forward beyond the step: with stripes shorter than told the estimate is too long,
    and a probe toward the object could reach it."""
    along = float(command @ axis) * axis
    rest = command - along
    n_along = float(np.linalg.norm(along))
    backward = float(command @ axis) < 0.0
    if n_along >= teach_mm and not (backward and n_along > room_mm):
        return np.asarray(along) if float(np.linalg.norm(rest)) >= min_mm else command
    probe = min(probe_mm, room_mm)
    if float(np.linalg.norm(rest)) < min_mm and probe >= min_mm:
        return np.asarray(-probe * axis)
    return command


@dataclass(frozen=True)
class BallisticPlan:
    rise: np.ndarray | None
    """P straight above the start, reached first when the open jaws could not pass either
    side of the object on the way over it; None: one move to ``above`` (0.42 s, not 0.77 s,
    at the default rig's speed)."""
    above: np.ndarray
    """P right over the object, with clearance."""
    grasp: np.ndarray
    """P where the jaws straddle the object."""
    lift: np.ndarray
    opening_mm: float
    """Jaw opening before closing: the object's size plus the margin (with a fixed jaw, as
    wide as they went down: the moving jaw then closes the object onto the fixed one)."""
    open_mm: float
    """How wide the jaws open over the object, before going down (``grasp_open_mm``)."""
    touch: np.ndarray | None = None
    """With a fixed jaw: P after the move across from ``grasp`` that brings the fixed jaw
    against the object, before the moving one closes; None with parallel jaws."""

    @property
    def closes_at(self) -> np.ndarray:
        """P where the jaws close: ``touch`` with a fixed jaw, else ``grasp``."""
        return self.touch if self.touch is not None else self.grasp


def ballistic_plan(
    arm_xyz: np.ndarray, displacement: np.ndarray, object_size_mm: float | None, params: GraspParams
) -> BallisticPlan:
    """The open-loop grasp (the paper's section 6): over the object, down, open, close, lift.
    The paper rises, then moves over; where the open jaws straddle the object both are one."""
    o = arm_xyz + displacement
    known = bool(object_size_mm and math.isfinite(object_size_mm))
    size = object_size_mm if known and object_size_mm else 20.0
    wide = params.grasp_open_mm or params.jaw_open_mm
    opening = min(params.jaw_open_mm, size + params.grasp_margin_mm)
    room = (params.jaw_open_mm - size) / 2 - params.tolerance_mm
    at, across = o, np.zeros(3)
    if params.fixed_jaw_mm is not None:
        # One jaw stays: down with it ``fixed_jaw_gap_mm`` beside the object, across onto
        # it, and the other jaw, open wide, closes onto the object where it stands.
        u = radial(o)
        left = np.array([-u[1], u[0], 0.0])
        at = o + (params.fixed_jaw_mm - size / 2 - params.fixed_jaw_gap_mm) * left
        across = (params.fixed_jaw_gap_mm - params.fixed_jaw_short_mm) * left
        opening = wide
        room = params.fixed_jaw_gap_mm - params.tolerance_mm
    above = np.array([at[0], at[1], max(o[2] + params.clearance_mm, arm_xyz[2])])
    z = max(o[2] + params.grasp_height_mm, params.z_min_mm)
    grasp = np.array([at[0], at[1], z])
    touch = grasp + across if params.fixed_jaw_mm is not None else None
    straddles = known and room >= params.straddle_margin_mm
    rise = None if straddles else np.array([arm_xyz[0], arm_xyz[1], above[2]])
    lift = (grasp if touch is None else touch) + np.array([0.0, 0.0, params.lift_mm])
    return BallisticPlan(rise, above, grasp, lift, opening, wide, touch)
