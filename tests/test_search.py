"""The gripper search's plain parts: the pose between two of a move's ends, and the steer
from one image (tests/test_grasp_daemon.py runs the search itself)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.control.search import between, steer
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
