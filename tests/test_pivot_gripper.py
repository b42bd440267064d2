"""The SO-101's gripper: a fixed jaw and one on a pivot, in the MuJoCo world and drawn by the
renderer alike, and the grasp made for it (the object set beside the fixed jaw, the fixed
jaw brought against it, the moving one closed onto it)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.control.grasp import GraspParams, ballistic_plan, for_arm
from server.sim.mjcf import build
from server.sim.scene import (
    LABEL_GRIPPER,
    PIVOT_FIXED_FACE_MM,
    GripperGeometry,
    SceneObject,
    gripper_solids,
)

SO101 = GripperGeometry(stripe_frame_mm=32.0, pivot_mm=79.8)


def drawn_jaws(opening_mm: float) -> list[np.ndarray]:
    """The jaws' box centres as the renderer draws them (P at the origin, level, yaw 0):
    the moving jaw first, then the fixed one."""
    solids = gripper_solids(np.zeros(3), 0.0, 0.0, 0.0, opening_mm, SO101)
    return [s.centre for s in solids if s.labels and s.labels[0] == LABEL_GRIPPER]


@pytest.mark.parametrize("opening_mm", [0.0, 12.0, 32.0, 50.0])
def test_the_world_and_the_renderer_put_the_jaws_in_the_same_place(opening_mm: float) -> None:
    built = build([SceneObject(position=np.array([300.0, 0.0, 40.0]))], gripper=SO101)
    m = built.model
    d = mujoco.MjData(m)
    hand = m.joint("hand").qposadr[0]
    d.qpos[hand : hand + 7] = [0, 0, 0, 1, 0, 0, 0]  # P at the origin, the gripper level
    d.qpos[m.joint("jaw_left").qposadr[0]] = opening_mm / SO101.pivot_mm  # type: ignore[operator]
    mujoco.mj_forward(m, d)
    moving, fixed = drawn_jaws(opening_mm)
    np.testing.assert_allclose(d.geom("jaw_left").xpos * 1e3, moving, atol=1e-6)
    np.testing.assert_allclose(d.geom("jaw_right").xpos * 1e3, fixed, atol=1e-6)


def test_the_fixed_jaw_stays_and_the_moving_tip_swings_on_its_arc() -> None:
    fixed = {tuple(np.round(drawn_jaws(o)[1], 9)) for o in (0.0, 20.0, 50.0)}
    assert len(fixed) == 1  # whatever the opening
    ((_, y, _),) = fixed
    assert y == pytest.approx(-PIVOT_FIXED_FACE_MM - SO101.jaw_thickness_mm / 2)
    r, half = SO101.pivot_mm, SO101.jaw_length_mm / 2
    pivot = np.array([half - r, -PIVOT_FIXED_FACE_MM])
    for arc in (5.0, 25.0, 45.0):
        q = arc / r  # type: ignore[operator]
        centre = drawn_jaws(arc)[0][:2]
        # The box's centre lies half a jaw's length short of the tip along the jaw, half
        # its thickness outward: the tip itself is r from the pivot, r sin q across.
        along = np.array([math.cos(q), math.sin(q)])
        out = np.array([-math.sin(q), math.cos(q)])
        tip = centre + half * along - SO101.jaw_thickness_mm / 2 * out
        assert np.linalg.norm(tip - pivot) == pytest.approx(r)
        assert tip[1] - pivot[1] == pytest.approx(r * math.sin(q))


def test_with_a_fixed_jaw_the_grasp_goes_down_beside_the_object_then_across_onto_it() -> None:
    params = for_arm(GraspParams(), 20.0, fixed_jaw_mm=16.0, widest_mm=50.0)
    o = np.array([350.0, 40.0, 60.0])
    arm = o - 40.0 * np.array([o[0], o[1], 0.0]) / math.hypot(o[0], o[1])
    plan = ballistic_plan(arm, o - arm, 15.0, params)
    u = np.array([o[0], o[1], 0.0]) / math.hypot(o[0], o[1])
    left = np.array([-u[1], u[0], 0.0])

    def fixed_face_gap(p: np.ndarray) -> float:
        """From the fixed jaw's inner face to the object's near side, across the axis."""
        face = float((p - o) @ left) - 16.0
        return -7.5 - face

    assert plan.open_mm == plan.opening_mm == 50.0  # down with the moving jaw open wide
    assert fixed_face_gap(plan.grasp) == pytest.approx(params.fixed_jaw_gap_mm)
    assert plan.touch is not None
    assert fixed_face_gap(plan.touch) == pytest.approx(params.fixed_jaw_short_mm)
    assert plan.touch[2] == plan.grasp[2] and plan.lift[2] == plan.touch[2] + params.lift_mm
    np.testing.assert_allclose(plan.lift[:2], plan.touch[:2])
    # A parallel gripper's plan is as it was: no move across, closed round O.
    plain = ballistic_plan(arm, o - arm, 15.0, GraspParams())
    assert plain.touch is None and plain.open_mm == GraspParams().jaw_open_mm
    np.testing.assert_allclose(plain.closes_at, plain.grasp)
    np.testing.assert_allclose(plain.grasp[:2], o[:2])
