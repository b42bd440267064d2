"""The gripper search's plain parts: sweeps from the arm's poses, poses between two ends of
a sweep, and the steer from one image (tests/test_grasp_daemon.py runs the search itself)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.control.search import between, steer, sweeps
from server.pipeline.features import GripperFeatures

C, S = 230 * math.cos(0.2), 230 * math.sin(0.2)
POSES = [(230.0, 0.0, 110.0), (230.0, 0.0, 70.0), (C, S, 110.0), (C, -S, 110.0), (270.0, 0, 110.0)]


def test_sweeps_are_arcs_of_one_radius_and_height_in_heading_order_alternating() -> None:
    arcs = sweeps(POSES)
    assert [len(a) for a in arcs] == [3, 1, 1]
    first = arcs[0]
    assert [round(math.atan2(p[1], p[0]), 3) for p in first] == [-0.2, 0.0, 0.2]
    assert arcs[1] == [(230.0, 0.0, 70.0)] and arcs[2] == [(270.0, 0.0, 110.0)]
    two = sweeps([*POSES, (230 * math.cos(0.3), 230 * math.sin(0.3), 70.0)])
    assert [round(math.atan2(p[1], p[0]), 3) for p in two[1]] == [0.3, 0.0]  # reversed


def test_between_follows_the_arc_the_waist_turns() -> None:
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
