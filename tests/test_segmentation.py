"""Segmentation and feature extraction on synthetic frames with known answers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from server.pipeline.features import extract
from server.pipeline.segmentation import SegmentationParams, segment


def _frame(gradient: float = 0.0) -> np.ndarray:
    """Dark table with a light gradient across it (up to ``gradient`` × 100 grey levels)."""
    h, w = 576, 768
    xs = np.linspace(0.0, 1.0, w)[None, :]
    return np.clip(35 + gradient * 100 * xs + np.zeros((h, 1)), 0, 255).astype(np.uint8)


def _rect(img: np.ndarray, centre, length, width, angle_deg, value) -> None:
    box = cv2.boxPoints(((centre[0], centre[1]), (length, width), angle_deg))
    cv2.fillPoly(img, [np.round(box * 16).astype(np.int32)], (value,), cv2.LINE_AA, shift=4)


@pytest.mark.parametrize("gradient", [0.0, 0.6])
def test_blob_moments(gradient: float) -> None:
    img = _frame(gradient)
    _rect(img, (200.3, 300.7), 80, 10, 30, 230)
    cv2.circle(img, (600, 200), 20, (220,), -1, cv2.LINE_AA)
    seg = segment(img, SegmentationParams())
    assert len(seg.blobs) == 2
    stripe = max(seg.blobs, key=lambda b: b.elongation)
    disc = min(seg.blobs, key=lambda b: b.elongation)
    assert stripe.centroid == pytest.approx((200.3, 300.7), abs=0.2)
    assert math.degrees(stripe.orientation) % 180 == pytest.approx(30.0, abs=1.0)
    assert stripe.length == pytest.approx(80.0, rel=0.05)
    assert stripe.width == pytest.approx(10.0, rel=0.2)
    assert disc.centroid == pytest.approx((600.0, 200.0), abs=0.2)
    assert disc.elongation == pytest.approx(1.0, abs=0.05)


def test_uneven_light_bright_background_is_not_an_object() -> None:
    # The right side of the table is lit up to 135 grey levels: still table, not blob.
    img = _frame(1.0)
    cv2.circle(img, (700, 300), 15, (250,), -1, cv2.LINE_AA)
    seg = segment(img, SegmentationParams())
    assert len(seg.blobs) == 1
    assert seg.blobs[0].centroid == pytest.approx((700.0, 300.0), abs=0.3)


def test_gripper_pair_and_smallest_object() -> None:
    img = _frame(0.3)
    # Two parallel stripes 70 px long, 80 px apart, pointing up the image (robot +x).
    _rect(img, (300, 400), 70, 9, 90, 230)
    _rect(img, (380, 400), 70, 9, 90, 230)
    cv2.circle(img, (350, 250), 16, (215,), -1, cv2.LINE_AA)  # the object
    cv2.circle(img, (600, 150), 40, (215,), -1, cv2.LINE_AA)  # a bigger distractor
    f = extract(img)
    assert f.gripper is not None and f.obj is not None
    assert f.gripper.p == pytest.approx([340.0, 400.0], abs=0.3)
    assert f.gripper.g_l == pytest.approx(70.0, rel=0.05)
    assert f.gripper.g_w == pytest.approx(80.0, abs=0.5)
    assert f.gripper.axis_dir == pytest.approx([0.0, -1.0], abs=0.02)  # oriented to image up
    assert f.gripper.lateral_dir == pytest.approx([-1.0, 0.0], abs=0.02)  # to image left
    assert f.obj.o == pytest.approx([350.0, 250.0], abs=0.3)  # the smaller bright blob
    assert f.object_width_px == pytest.approx(33.0, abs=2.0)


def test_no_gripper_when_stripes_are_not_parallel() -> None:
    img = _frame()
    _rect(img, (300, 400), 70, 9, 90, 230)
    _rect(img, (380, 400), 70, 9, 40, 230)
    f = extract(img)
    assert f.gripper is None
