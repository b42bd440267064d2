"""The grasp controller: eq 8's proportional look-and-move step and the ballistic grasp.

Pure: it turns estimates into arm targets. ``server.control.loops`` runs it on devices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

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
    clearance_mm: float = 30.0
    """Height above the object for the move over it."""
    grasp_margin_mm: float = 8.0
    """Opening beyond the object's estimated size before closing."""
    lift_mm: float = 50.0
    z_min_mm: float = 23.0
    """Lowest P the approach and the grasp ask for: 3 mm above the arm's workspace floor
    (20 mm, the table clearance). The unit refuses a target on the floor itself more often
    than not (ER 2, a latched fault): it checks the pose its encoder counts make, up to about
    2.5 mm off the one commanded (docs/reliability.md)."""
    grasp_height_mm: float = 6.0
    """P this far above the object point at the grasp: the stripes then clear a small
    object's top while the jaws (``jaw_depth_mm`` deep) straddle it."""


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
    # Never ask for P below the table clearance: a wrong estimate stops at the floor.
    cmd[2] = max(float(cmd[2]), params.z_min_mm - float(arm_xyz[2]))
    return Step(error, cmd, reached)


@dataclass(frozen=True)
class BallisticPlan:
    above: np.ndarray
    """P right over the object, with clearance."""
    grasp: np.ndarray
    """P where the jaws straddle the object."""
    lift: np.ndarray
    opening_mm: float
    """Jaw opening before closing: the object's size plus the margin."""


def ballistic_plan(
    arm_xyz: np.ndarray, displacement: np.ndarray, object_size_mm: float | None, params: GraspParams
) -> BallisticPlan:
    """The open-loop grasp (the paper's section 6): over the object, down, open, close, lift."""
    o = arm_xyz + displacement
    above = np.array([o[0], o[1], max(o[2] + params.clearance_mm, arm_xyz[2])])
    z = max(o[2] + params.grasp_height_mm, params.z_min_mm)
    grasp = np.array([o[0], o[1], z])
    lift = grasp + np.array([0.0, 0.0, params.lift_mm])
    size = object_size_mm if object_size_mm and math.isfinite(object_size_mm) else 20.0
    opening = min(params.jaw_open_mm, size + params.grasp_margin_mm)
    return BallisticPlan(above, grasp, lift, opening)
