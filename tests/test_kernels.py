"""The compiled kernels against the numpy and OpenCV code they replaced, to the bit.

segmentation's results (and so every trial's) must not move when a loop is compiled: each
kernel is compared by equality, never approximately, with a copy of the code it replaced,
on the simulated rig's frames and on inputs made to reach its edges.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from axis_reference import axis_length_numpy
from hypothesis import given, settings
from hypothesis import strategies as st

from server.pipeline import kernels
from server.pipeline.features import extract
from server.pipeline.segmentation import (
    Blob,
    Segmentation,
    axis_length,
    extent_along,
    segment,
    segment_whole_frame,
    tile_stats,
)

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

_NEAR = np.ones((5, 5), np.uint8)


def _extent_numpy(seg: Segmentation, blob: Blob, direction: np.ndarray) -> float:
    weights = seg.weights(blob)
    h, w = weights.shape
    proj = np.add.outer(np.arange(h) * direction[1], np.arange(w) * direction[0])
    lo, hi, _, _ = cv2.minMaxLoc(proj, weights)
    return float(hi - lo + 1.0)


@pytest.fixture(scope="module")
def rig_frames() -> list[np.ndarray]:
    from server.bench import frames

    return [img for s in frames.scenes(6) for img in s.pair()]


def _stripes_frame(seed: int) -> np.ndarray:
    """Stripes at many angles, axis-aligned ones among them (their pixels fall on bin edges),
    one cut by the border, on a gradient with noise."""
    rng = np.random.default_rng(seed)
    f = 40 + 60 * np.linspace(0, 1, 768)[None, :] + np.zeros((576, 1))
    for i, angle in enumerate([0, 90, 45, 30, 12, 135, 179, 89.5, 0, 90]):
        c = (70 + 75 * i, 150 + 40 * (i % 4))
        box = cv2.boxPoints((c, (55 + 6 * i, 6 + i % 5), angle))
        cv2.fillPoly(f, [np.round(box * 16).astype(np.int32)], (225,), cv2.LINE_AA, shift=4)
    f[380:470, 0:9] = 230  # at the left border: the padded box clipped
    f[500:509, 300:400] = 228  # a whole-pixel stripe, axis-aligned
    f = f + rng.normal(0, 2.0, f.shape)
    return np.clip(np.round(f), 0, 255).astype(np.uint8)


def test_axis_length_and_extent_equal_the_numpy_code(rig_frames: list[np.ndarray]) -> None:
    rng = np.random.default_rng(3)
    n = 0
    for img in [*rig_frames, _stripes_frame(0), _stripes_frame(1)]:
        for seg in (segment(img), segment_whole_frame(img)):
            for blob in seg.blobs:
                for pad in (3, 1, 12):
                    assert axis_length(seg, blob, pad=pad) == axis_length_numpy(seg, blob, pad=pad)
                for bin_px in (0.25, 1.0):
                    assert axis_length(seg, blob, bin_px) == axis_length_numpy(seg, blob, bin_px)
                # Axis-aligned with a centroid on a half pixel: every pixel on a bin edge.
                cu, cv = (round(c) + 0.5 for c in blob.centroid)
                for theta in (0.0, np.pi / 2):
                    snapped = dataclasses.replace(blob, centroid=(cu, cv), orientation=theta)
                    assert axis_length(seg, snapped) == axis_length_numpy(seg, snapped)
                for a in [0.0, np.pi / 2, *rng.uniform(-np.pi, np.pi, 3)]:
                    d = np.array([np.cos(a), np.sin(a)])
                    assert extent_along(seg, blob, d) == _extent_numpy(seg, blob, d)
                n += 1
    assert n > 100


def test_tile_stats_equal_numpy_reductions(rig_frames: list[np.ndarray]) -> None:
    rng = np.random.default_rng(5)
    images = [*rig_frames[:4], rng.integers(0, 256, (96, 160), dtype=np.uint8)]
    images.append(np.full((64, 64), 255, np.uint8))  # the largest sums
    for img in images:
        for s in (2, 4, 8, 16):
            h, w = img.shape
            tiles = img[: h - h % s, : w - w % s]
            sums, tops = tile_stats(np.ascontiguousarray(tiles), s)
            blocks = tiles.reshape(h // s, s, w // s, s)
            np.testing.assert_array_equal(sums, blocks.sum(axis=(1, 3), dtype=np.int64))
            np.testing.assert_array_equal(tops, blocks.max(axis=(1, 3)))
    strided = rig_frames[0][::2, ::2]  # a view: copied to a contiguous frame first
    np.testing.assert_array_equal(tile_stats(strided, 8)[1], tile_stats(strided.copy(), 8)[1])


def test_read_only_frames(rig_frames: list[np.ndarray]) -> None:
    # Frames from a camera buffer are often read-only: every kernel takes them.
    frozen = rig_frames[0].copy()
    frozen.flags.writeable = False
    a, b = extract(frozen), extract(rig_frames[0])
    assert a.gripper is not None and b.gripper is not None
    assert (a.gripper.g_l, a.object_width_px) == (b.gripper.g_l, b.object_width_px)


@settings(max_examples=300, deadline=None)
@given(
    start=st.floats(-2000, 2000, allow_nan=False),
    span=st.floats(0, 500, allow_nan=False),
    step=st.sampled_from([0.5, 0.25, 1.0, 0.1, 1 / 3, 2.5]),
)
def test_arange_equals_numpys(start: float, span: float, step: float) -> None:
    np.testing.assert_array_equal(
        kernels.arange(start, start + span, step), np.arange(start, start + span, step)
    )


@settings(max_examples=200, deadline=None)
@given(
    h=st.integers(1, 30),
    w=st.integers(1, 30),
    fill=st.floats(0.05, 1.0),
    left=st.integers(0, 3),
    top=st.integers(0, 3),
    right=st.integers(0, 3),
    bottom=st.integers(0, 3),
    seed=st.integers(0, 2**16),
)
def test_near_mask_is_the_5x5_dilation(
    h: int, w: int, fill: float, left: int, top: int, right: int, bottom: int, seed: int
) -> None:
    # The box round the blob is clipped where the frame ends: pads of 0 to 3 on each side.
    rng = np.random.default_rng(seed)
    own = (rng.random((h, w)) < fill).astype(np.uint8) * rng.integers(1, 91, (h, w), np.uint8)
    ref = cv2.dilate(
        cv2.copyMakeBorder(own, top, bottom, left, right, cv2.BORDER_CONSTANT, value=0), _NEAR
    )
    got = kernels.near_mask(own, left, top, h + top + bottom, w + left + right)
    np.testing.assert_array_equal(got, (ref != 0).astype(np.uint8))


@settings(max_examples=300, deadline=None)
@given(
    start=st.floats(-300, 300, allow_nan=False),
    n=st.integers(2, 60),
    picks=st.lists(st.tuples(st.integers(-2, 62), st.sampled_from([-1, 0, 1])), max_size=20),
    noise=st.floats(-1.0, 1.0),
    skew=st.sampled_from([1.0, 1 + 1e-12, 1 - 1e-12, 1.01, 0.99, 1.7]),
)
def test_bin_index_is_searchsorted(
    start: float, n: int, picks: list[tuple[int, int]], noise: float, skew: float
) -> None:
    # Values on the edges, an ulp either side of them and between them, and a first guess
    # made wrong on purpose (skew) so that the comparisons must correct it.
    edges = kernels.arange(start, start + 0.5 * n, 0.5)
    values = [start + 0.5 * noise * len(edges)]
    for k, ulps in picks:
        e = edges[min(max(k, 0), len(edges) - 1)]
        values.append(float(np.nextafter(e, np.inf * ulps)) if ulps else float(e))
    inv = skew / (edges[1] - edges[0])
    for a in values:
        expected = int(edges[1:-1].searchsorted(a, side="right"))
        assert kernels.bin_index(edges, a, inv) == expected


def test_kernels_compile_where_no_cache_can_be_written(tmp_path: Path) -> None:
    # A read-only install with a read-only home: numba has nowhere to cache and would
    # refuse to compile; the kernels then compile at every start instead.
    (tmp_path / "kernels.py").write_text(Path(kernels.__file__).read_text())
    (tmp_path / "__pycache__").write_text("")  # a file where the cache directory would go
    home = tmp_path / "home"
    home.write_text("")
    env = {**os.environ, "HOME": str(home), "XDG_CACHE_HOME": str(home)}
    env.pop("NUMBA_CACHE_DIR", None)
    code = "import kernels, numpy as np; print(kernels.tile_stats_8(np.ones((16, 24), np.uint8)))"
    run = subprocess.run(
        [sys.executable, "-B", "-c", code],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=110,
    )
    assert run.returncode == 0, run.stderr
    assert "64" in run.stdout  # the 8 x 8 tiles' sums of ones
