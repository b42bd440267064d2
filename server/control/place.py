"""Putting a held object down: what the controller knows of it, and the plan. Pure.

Held is what the controller did, never what the world is: a grasp that closed the jaws on
the object, lifted, and saw it go up with the jaws (the grasp's visual check) leaves a
``Grip``; the jaws opened by any command since (a place, a release, a jog) end it. The arm
does not report its jaws' opening (it reports the commanded one), so an object slipping
out unseen is not noticed until the next look.

``PlaceLoop`` (``server.control.placing``) runs the plan on the arm.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from server.control.grasp import GraspParams, radial


@dataclass(frozen=True)
class Grip:
    """Where the held object sits in the jaws, from the grasp that took it (robot frame)."""

    grasp_id: str
    p_mm: np.ndarray
    """P when the jaws closed."""
    o_mm: np.ndarray
    """The object point O as the grasp's last estimate had it."""
    size_mm: float
    """The object's size across the jaws (by the jaws' image scale, λ_w)."""

    @property
    def base_below_p_mm(self) -> float:
        """How far the object's base lies below P: O is its centre, and its base half its
        size below O, taking it no taller than wide (the paper's cylinder is 10 mm high and
        15 mm across). Too large an estimate lets it drop a little when released; too small
        would press it into the surface, so the estimate errs large."""
        return float(self.p_mm[2] - self.o_mm[2]) + self.size_mm / 2

    def as_dict(self) -> dict[str, object]:
        return {
            "grasp": self.grasp_id,
            "p_mm": [round(float(v), 2) for v in self.p_mm],
            "o_mm": [round(float(v), 2) for v in self.o_mm],
            "size_mm": round(self.size_mm, 2),
        }


@dataclass(frozen=True)
class PlaceParams:
    clearance_mm: float = 30.0
    """The object's base this far above the target before the descent."""
    retreat_mm: float = 30.0
    """How far P goes up after the jaws open."""
    step_mm: float = 40.0
    """Longest single move down with the object: a joint-interpolated move tilts the
    gripper on its way (its pitch is 0 only at the ends). Short steps take longer, though,
    and the jaws' friction hold creeps the longer it lasts."""
    back_mm: float = 40.0
    """Then back toward the base along the gripper's axis by D_x at that height, and down
    to ``back_height_mm`` over where the jaws opened: the next grasp starts at about its
    reference point (D_x before the object, where every approach ends and both cameras see
    the gripper), not over the object, where its first step down would sweep the jaws
    through it."""
    back_height_mm: float = 5.0
    jaw_gap_mm: float = 2.0
    """The jaws' lower ends stay this far above the surface the object goes on."""
    grasp: GraspParams = field(default_factory=GraspParams)
    """The gripper's facts (jaw depth, lowest P) and the jaws' opening."""


@dataclass(frozen=True)
class PlacePlan:
    over: np.ndarray
    """P ``clearance_mm`` over ``down``, or as high as the arm is if higher."""
    down: np.ndarray
    """P where the jaws open."""
    retreat: np.ndarray
    """P straight up from ``down``."""
    behind: np.ndarray
    """P back from ``retreat`` toward the base, as high."""
    back: np.ndarray
    """P under ``behind``, a little higher than where the jaws opened."""
    drop_mm: float
    """How far above the target the object's base is (by the grip) when the jaws open:
    0 unless the jaws' depth or the lowest P keep the gripper higher."""


def place_plan(
    target_mm: np.ndarray, arm_xyz: np.ndarray, grip: Grip | None, params: PlaceParams
) -> PlacePlan:
    """Over the target, down to put the object's base on
    ``target_mm`` (x, y, z of the base), then up. Without a grip (a release somewhere the
    controller did not grasp), P goes down to the lowest the jaws allow over the surface."""
    g = params.grasp
    target = np.asarray(target_mm, float)
    below = grip.base_below_p_mm if grip is not None else 0.0
    lowest = max(target[2] + g.jaw_depth_mm + params.jaw_gap_mm, g.z_min_mm)
    z = max(target[2] + below, lowest)
    offset = np.zeros(3)
    if grip is not None:  # P's horizontal offset from O in the jaws
        offset[:2] = grip.p_mm[:2] - grip.o_mm[:2]
    down = np.array([target[0] + offset[0], target[1] + offset[1], z])
    over = down + np.array([0.0, 0.0, params.clearance_mm])
    # The carry stays at least as high as the grasp's lift left it: what the object stood
    # on (a post) may lie on the way.
    over[2] = max(float(over[2]), float(arm_xyz[2]))
    retreat = down + np.array([0.0, 0.0, params.retreat_mm])
    behind = retreat - params.back_mm * radial(retreat)
    back = np.array([behind[0], behind[1], down[2] + params.back_height_mm])
    return PlacePlan(over, down, retreat, behind, back, float(z - (target[2] + below)))


def descent(over: np.ndarray, down: np.ndarray, step_mm: float) -> list[np.ndarray]:
    """The poses from ``over`` (exclusive) to ``down`` (inclusive), at most ``step_mm``
    apart."""
    n = max(1, math.ceil(float(np.linalg.norm(down - over)) / step_mm))
    return [over + (down - over) * (k / n) for k in range(1, n + 1)]


def free_spot(
    rng: np.random.Generator,
    around_mm: np.ndarray,
    avoid_mm: list[np.ndarray],
    reachable: Callable[[np.ndarray], bool],
    *,
    ring_mm: tuple[float, float] = (35.0, 70.0),
    clear_mm: float = 40.0,
    tries: int = 200,
) -> np.ndarray | None:
    """A random spot on the table near ``around_mm`` (within ``ring_mm`` of it, so the
    cameras that look there still see it), at least ``clear_mm`` from every point of
    ``avoid_mm`` (what the controller knows stands on the table: the posts it took objects
    from, the last spot) and where ``reachable(x, y, z)`` says the arm can go. None if no
    try finds one."""
    for _ in range(tries):
        r = rng.uniform(*ring_mm)
        a = rng.uniform(0.0, 2.0 * math.pi)
        spot = np.array([around_mm[0] + r * math.cos(a), around_mm[1] + r * math.sin(a), 0.0])
        if any(float(np.hypot(*(spot[:2] - p[:2]))) < clear_mm for p in avoid_mm):
            continue
        if reachable(spot):
            return spot
    return None
