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


def _disc(img: np.ndarray, centre, radius, value) -> None:
    c = (round(centre[0] * 16), round(centre[1] * 16))
    cv2.circle(img, c, round(radius * 16), (value,), -1, cv2.LINE_AA, shift=4)


def test_touching_and_nearly_touching_blobs() -> None:
    f = _frame()
    f[100:120, 100:120] = 230
    f[120:140, 120:140] = 230  # corner to corner: one 8-connected component
    f[100:120, 200:220] = 230
    f[100:120, 221:241] = 230  # a one-pixel gap: two
    f[200:230, 300:310] = 230
    f[200:230, 312:322] = 230  # two stripes two pixels apart
    _rect(f, (400, 400), 80, 9, 80, 230)
    _rect(f, (414, 400), 80, 9, 100, 230)  # crossing: one blob
    for k in range(12):  # a chain of small discs, merging into one
        _disc(f, (500 + 9.5 * k, 300 + 3 * k), 5, 220)
    blobs = segment(f).blobs
    assert sorted(b.area for b in blobs)[:5] == [300, 300, 400, 400, 800]
    assert len(blobs) == 7 and max(b.area for b in blobs) > 600


def test_holes_and_islands_in_them() -> None:
    # An island in another blob's hole is a blob of its own; the ring's pixels are the
    # ring's alone, though its box holds the island.
    f = _frame()
    f[150:250, 550:650] = 230
    f[170:230, 570:630] = 35
    f[190:210, 590:610] = 230  # a square ring round a square
    cv2.circle(f, (300, 300), 80, (230,), -1, cv2.LINE_AA)
    cv2.circle(f, (300, 300), 55, (35,), -1, cv2.LINE_AA)
    cv2.circle(f, (300, 300), 25, (230,), -1, cv2.LINE_AA)  # an island, itself with a hole
    cv2.circle(f, (300, 300), 8, (35,), -1, cv2.LINE_AA)
    seg = segment(f)
    assert len(seg.blobs) == 4
    ring = next(b for b in seg.blobs if b.bbox == (550, 150, 100, 100))
    square = next(b for b in seg.blobs if b.bbox == (590, 190, 20, 20))
    assert (ring.area, square.area) == (100 * 100 - 60 * 60, 400)
    assert ring.centroid == pytest.approx((599.5, 199.5), abs=1e-9)  # the hole's centre
    assert np.count_nonzero(seg.mask(ring)) == ring.area


def test_thin_blobs() -> None:
    f = _frame()
    f[100:160, 300:302] = 230  # two columns wide
    f[200:202, 100:180] = 230  # two rows
    bar = next(b for b in segment(f).blobs if b.bbox == (300, 100, 2, 60))
    assert bar.area == 120
    assert bar.centroid == pytest.approx((300.5, 129.5), abs=1e-9)
    assert abs(abs(bar.orientation) - np.pi / 2) < 1e-9
    assert bar.length == pytest.approx(60.0, rel=1e-3)


def test_isolated_bright_pixels_are_no_blobs() -> None:
    f = _frame()
    rng = np.random.default_rng(5)
    f[rng.integers(0, 576, 900), rng.integers(0, 768, 900)] = 200
    _rect(f, (300, 300), 70, 9, 90, 230)
    _rect(f, (380, 300), 70, 9, 90, 230)
    cv2.circle(f, (340, 160), 15, (215,), -1, cv2.LINE_AA)
    feats = extract(f)
    assert len(feats.blobs) == 3
    assert feats.gripper is not None and feats.obj is not None


def test_blobs_cut_by_the_border_are_reported_not_measured() -> None:
    f = _frame(0.5)
    cv2.circle(f, (0, 0), 25, (230,), -1, cv2.LINE_AA)
    cv2.circle(f, (767, 575), 20, (230,), -1, cv2.LINE_AA)
    f[100:140, 0:2] = 230
    cv2.circle(f, (200, 200), 15, (230,), -1, cv2.LINE_AA)  # and one whole
    feats = extract(f)
    assert len(feats.blobs) == 4
    assert feats.obj is not None and feats.obj.o == pytest.approx([200.0, 200.0], abs=0.2)


@pytest.mark.parametrize("size", [(384, 288), (770, 575), (1536, 1152)])
def test_other_frame_sizes(size: tuple[int, int]) -> None:
    w, h = size
    k = w / 768
    xs = np.linspace(0.0, 1.0, w)[None, :]
    f = np.clip(35 + 60 * xs + np.zeros((h, 1)), 0, 255).astype(np.uint8)
    _rect(f, (0.39 * w, 0.69 * h), 70 * k, 9 * k, 90, 230)
    _rect(f, (0.49 * w, 0.69 * h), 70 * k, 9 * k, 90, 230)
    cv2.circle(f, (round(0.45 * w), round(0.43 * h)), round(16 * k), (215,), -1, cv2.LINE_AA)
    feats = extract(f)
    assert feats.gripper is not None and feats.obj is not None
    assert feats.gripper.g_l == pytest.approx(70 * k, rel=0.05)
    assert feats.obj.o == pytest.approx([0.45 * w, 0.43 * h], abs=0.6)


def test_tiny_and_read_only_frames() -> None:
    assert segment(np.full((3, 5), 200, np.uint8)).blobs == []  # smaller than min_area
    img = _frame(0.3)
    _rect(img, (300, 400), 70, 9, 90, 230)
    _rect(img, (380, 400), 70, 9, 90, 230)
    img.flags.writeable = False  # as camera buffers often are
    feats = extract(img)
    assert feats.gripper is not None and feats.gripper.g_l == pytest.approx(70.0, rel=0.05)
