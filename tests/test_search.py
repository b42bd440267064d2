"""The gripper search's plain parts: the pose between two of a move's ends, the steer from
one image, the sweep's order and the hand-over (tests/test_grasp_daemon.py runs the search
itself, tests/test_search_speed.py at real speed from several starts)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.control.search import CLOSE_IN_HOVER_MM, between, close_in_target, steer, sweep_path
from server.devices.arm.kinematics import Workspace
from server.devices.arm.movemaster.search import search_poses
from server.pipeline.features import GripperFeatures


def test_between_turns_the_waist_at_a_steady_rate() -> None:
    a, b = (300.0, 0.0, 100.0), (0.0, 300.0, 60.0)
    mid = between(a, b, 0.5)
    assert np.hypot(mid[0], mid[1]) == pytest.approx(300.0)
    assert math.degrees(math.atan2(mid[1], mid[0])) == pytest.approx(45.0)
    assert mid[2] == pytest.approx(80.0)
    assert between(a, b, 2.0).tolist() == pytest.approx(list(b), abs=1e-9)


def gripper(p: tuple[float, float], heading_img: float = 0.0) -> GripperFeatures:
    """Stripes 64 px long (G_l 32 mm: 2 px/mm) and 72 px apart (G_w 36 mm), the gripper's
    axis pointing image-up rotated by ``heading_img``."""
    c, s = math.cos(heading_img), math.sin(heading_img)
    axis = np.array([s, -c])
    lateral = np.array([-c, -s])
    return GripperFeatures(np.array(p), 64.0, 72.0, axis, lateral, (None, None))  # type: ignore[arg-type]


def test_a_view_of_the_gripper_and_the_object_steers_to_before_the_object() -> None:
    g = gripper((400.0, 400.0))
    # The object 100 px up (50 mm along the axis) and 36 px left (18 mm across it).
    move = steer(g, np.array([364.0, 300.0]), 0.0, 32.0, 36.0, d_x_mm=40.0)
    assert move.tolist() == pytest.approx([10.0, 18.0, 0.0])
    # Heading 90 degrees: the gripper's axis is robot +y, its lateral axis robot -x.
    move = steer(g, np.array([364.0, 300.0]), math.pi / 2, 32.0, 36.0, d_x_mm=40.0)
    assert move.tolist() == pytest.approx([-18.0, 10.0, 0.0])


POSES = search_poses(Workspace())


def _heading(p) -> float:
    return math.degrees(math.atan2(p[1], p[0]))


def test_the_sweep_starts_straight_ahead_at_the_start_radius_and_covers_every_pose() -> None:
    path = sweep_path(POSES, (250.0, 0.0, 200.0))  # home, above the scan height
    # Straight down the first line's way out, no stop at the start's radius.
    assert [tuple(np.round(p)) for p in path[:3]] == [(270, 0, 150), (330, 0, 150), (390, 0, 150)]
    # Then the lines alternately either side, nearest first; the pose left behind last.
    firsts = [round(_heading(p)) for p in path[3:]]
    assert firsts[:8] == [20] * 4 + [-20] * 4
    assert {tuple(np.round(p, 6)) for p in path} >= {tuple(np.round(p, 6)) for p in POSES}
    assert path[len(POSES) // 2 - 1][2] == 150.0 and path[-1][2] == 110.0  # higher pass first


def test_a_low_start_rises_straight_up_then_crosses_to_straight_ahead() -> None:
    here = (200.0, 260.0, 80.0)  # far left and low: the way sideways may meet an object
    path = sweep_path(POSES, here)
    assert path[0].tolist() == pytest.approx([200.0, 260.0, 150.0])
    r = math.hypot(200.0, 260.0)
    assert path[1].tolist() == pytest.approx([min(r, 390.0), 0.0, 150.0])


def test_the_hand_over_goes_sideways_first_unless_its_line_passes_high_over_the_object() -> None:
    o = np.array([300.0, 0.0, 45.0])
    # From high beyond the object: straight, its line passes over O with room to spare.
    legs = close_in_target(np.array([330.0, 0.0, 150.0]), o - [330.0, 0.0, 150.0], 40.0, 23.0)
    assert len(legs) == 1
    assert legs[0].tolist() == pytest.approx([260.0, 0.0, 45.0 + CLOSE_IN_HOVER_MM])
    # Low and beyond it: sideways at its height to over the reference point, then down.
    here = np.array([345.0, 0.0, 95.0])
    legs = close_in_target(here, o - here, 40.0, 23.0)
    assert [leg.tolist() for leg in legs] == [
        pytest.approx([260.0, 0.0, 95.0]),
        pytest.approx([260.0, 0.0, 65.0]),
    ]
