"""segment()'s coarse-to-fine path against thresholding and labelling the whole frame.

The reference is ``segment_whole_frame``: the full-resolution background, threshold,
labels and contours of the whole frame, as segment() computed them before. The fast path
must find the same blobs in the same order with the same measures, and extract() the same
features, on the bench's frames (the simulated rig) and on frames made to break it.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from axis_reference import axis_length_histogram
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.pipeline import segmentation as sg
from server.pipeline.features import FeatureParams, ImageFeatures, extract, features_of
from server.pipeline.segmentation import (
    Background,
    Blob,
    Segmentation,
    SegmentationParams,
    axis_length,
    background,
    background_small,
    candidate_boxes,
    extent_along,
    segment,
    segment_tiled,
    segment_whole_frame,
    tile_max,
)

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

TOL = 1e-9
P = SegmentationParams()
FP = FeatureParams()


# -- comparisons --------------------------------------------------------------------------------


def _same_blob(a: Blob, b: Blob) -> None:
    assert (a.area, a.bbox) == (b.area, b.bbox)
    assert a.centroid == pytest.approx(b.centroid, abs=TOL)
    assert a.orientation == pytest.approx(b.orientation, abs=TOL)
    assert a.length == pytest.approx(b.length, abs=TOL)
    assert a.width == pytest.approx(b.width, abs=TOL)


def assert_same_segmentation(fast: Segmentation, ref: Segmentation) -> None:
    # Labels are numbered differently (the reference's count every component, however
    # small); the order is the whole frame's findContours order, which extract's
    # tie-breaks follow, so it must match too.
    assert [(b.area, b.bbox) for b in fast.blobs] == [(b.area, b.bbox) for b in ref.blobs]
    assert len({b.label for b in fast.blobs}) == len(fast.blobs)
    for a, b in zip(fast.blobs, ref.blobs, strict=True):
        _same_blob(a, b)
        np.testing.assert_array_equal(fast.mask(a), ref.mask(b))
        np.testing.assert_array_equal(fast.weights(a), ref.weights(b))
        x, y, w, h = a.bbox
        hh, ww = fast.shape
        box = (max(0, x - 3), max(0, y - 3), min(ww, x + w + 3), min(hh, y + h + 3))
        np.testing.assert_array_equal(fast.above(*box), ref.above(*box))
        np.testing.assert_array_equal(fast.contrast(*box), ref.contrast(*box))


def _vec(v: np.ndarray) -> list[float]:
    return [float(x) for x in v]


def assert_same_features(f: ImageFeatures, g: ImageFeatures) -> None:
    assert [(b.area, b.bbox) for b in f.blobs] == [(b.area, b.bbox) for b in g.blobs]
    assert (f.gripper is None) == (g.gripper is None)
    if f.gripper is not None and g.gripper is not None:
        a, b = f.gripper, g.gripper
        assert _vec(a.p) == pytest.approx(_vec(b.p), abs=TOL)
        assert a.g_l == pytest.approx(b.g_l, abs=TOL)
        assert a.g_w == pytest.approx(b.g_w, abs=TOL)
        assert _vec(a.axis_dir) == pytest.approx(_vec(b.axis_dir), abs=TOL)
        assert _vec(a.lateral_dir) == pytest.approx(_vec(b.lateral_dir), abs=TOL)
        for s, t in zip(a.stripes, b.stripes, strict=True):
            _same_blob(s, t)
    assert (f.obj is None) == (g.obj is None)
    if f.obj is not None and g.obj is not None:
        _same_blob(f.obj.blob, g.obj.blob)
        assert _vec(f.obj.o) == pytest.approx(_vec(g.obj.o), abs=TOL)
    assert (f.object_width_px is None) == (g.object_width_px is None)
    if f.object_width_px is not None:
        assert f.object_width_px == pytest.approx(g.object_width_px, abs=TOL)


def check(img: np.ndarray, p: SegmentationParams = P) -> Segmentation:
    """The fast path (forced where the size allows it) and segment() against the reference;
    features too. Returns the reference segmentation."""
    ref = segment_whole_frame(img, p)
    if sg.tiled(img.shape, p):
        assert_same_segmentation(segment_tiled(img, p), ref)
    assert_same_segmentation(segment(img, p), ref)
    fp = FeatureParams(segmentation=p)
    assert_same_features(extract(img, fp), features_of(ref, fp))
    return ref


# -- frames -------------------------------------------------------------------------------------


def _base(w: int, h: int, gradient: float = 0.3, vignette: float = 0.0) -> np.ndarray:
    xs = np.linspace(0.0, 1.0, w)[None, :]
    ys = np.linspace(-1.0, 1.0, h)[:, None]
    r2 = (xs * 2 - 1) ** 2 + ys**2
    return 35 + gradient * 100 * xs - vignette * 25 * r2 + np.zeros((h, 1))


def _finish(f: np.ndarray, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    if noise:
        f = f + np.random.default_rng(seed).normal(0.0, noise, f.shape)
    return np.clip(np.round(f), 0, 255).astype(np.uint8)


def _rect(img: np.ndarray, centre, length, width, angle_deg, value) -> None:
    box = cv2.boxPoints(((centre[0], centre[1]), (length, width), angle_deg))
    cv2.fillPoly(img, [np.round(box * 16).astype(np.int32)], (value,), cv2.LINE_AA, shift=4)


def _disc(img: np.ndarray, centre, radius, value) -> None:
    c = (round(centre[0] * 16), round(centre[1] * 16))
    cv2.circle(img, c, round(radius * 16), (value,), -1, cv2.LINE_AA, shift=4)


def _canvas(w: int = 768, h: int = 576, **kw: float) -> np.ndarray:
    return _base(w, h, **kw).astype(np.float64)


@pytest.fixture(scope="module")
def rig_frames() -> list[np.ndarray]:
    """The bench's frames: 12 scenes of the simulated rig, both cameras, 768 x 576, and four
    of them rendered at half and double size."""
    from server.bench import frames

    scenes = frames.scenes(12)
    out = [img for s in scenes for img in s.pair()]
    for w, h in ((384, 288), (1536, 1152)):
        for s in scenes[:4]:
            out += list(s.pair_at_size(w, h, frames.size_renderers(s, w, h)))
    return out


def test_the_fast_path_serves_the_bench_sizes() -> None:
    # Were this OpenCV's upsample not the same on crops, segment() would fall back to the
    # whole frame (right, but slow): say so here rather than lose the speed silently.
    for w, h in ((384, 288), (768, 576), (1536, 1152)):
        assert sg.tiled((h, w), P)
    assert not sg.tiled((575, 770), P)


def test_rig_frames(rig_frames: list[np.ndarray]) -> None:
    found = 0
    for img in rig_frames:
        ref = check(img)
        f = features_of(ref, FP)
        found += f.gripper is not None and f.obj is not None
        assert ref.blobs
    assert found >= len(rig_frames) - 2  # the bench's scenes show gripper and object


def test_rig_frames_noisier_and_dimmer(rig_frames: list[np.ndarray]) -> None:
    for k, img in enumerate(rig_frames[:8]):
        dim = img.astype(np.float64) * 0.8 + 20 * np.sin(np.arange(img.shape[1]) / 90.0)
        check(_finish(dim, noise=4.0, seed=k))


# -- frames made to break it ----------------------------------------------------------------------


def test_blobs_across_tile_borders() -> None:
    f = _canvas()
    for i, (x, y) in enumerate([(64, 64), (200, 96), (320, 160), (448, 248), (560, 400)]):
        _disc(f, (x, y), 3 + 4 * i, 225)  # centred on tile corners
        _disc(f, (x + 4, y + 100), 5.5, 215)  # on a tile's middle, reaching four tiles
    f[300:308, 96:104] = 230  # exactly one tile
    f[300:309, 120:128] = 230  # one row into the next tile
    f[320:328, 135:144] = 230  # one column into the next tile
    _rect(f, (600, 150), 120, 9, 90, 230)  # a stripe along a tile column
    _rect(f, (650, 300), 120, 9, 0, 230)  # and along a tile row
    _rect(f, (300, 480), 90, 7, 45, 225)
    ref = check(_finish(f))
    assert len(ref.blobs) >= 15


def test_blobs_at_the_image_border() -> None:
    f = _canvas(gradient=0.5)
    _disc(f, (0, 0), 25, 230)
    _disc(f, (767.5, 575.5), 20, 230)
    _disc(f, (384, 0.5), 12, 220)
    _disc(f, (0.5, 300), 12, 220)
    _rect(f, (767, 200), 80, 10, 90, 230)
    _rect(f, (500, 575), 10, 80, 90, 230)
    f[100:140, 0:2] = 230  # two pixels wide, on the left edge
    _disc(f, (200, 200), 15, 230)  # and one whole
    img = _finish(f)
    ref = check(img)
    h, w = img.shape
    cut = [b for b in ref.blobs if not _inside(b, w, h)]
    assert len(cut) >= 7  # segment() reports the blobs cut by the border
    f2 = extract(img)  # extract() keeps them among its blobs, and measures none of them
    assert [b.bbox for b in f2.blobs] == [b.bbox for b in ref.blobs]
    assert f2.obj is not None and _inside(f2.obj.blob, w, h)


def _inside(b: Blob, w: int, h: int) -> bool:
    x, y, bw, bh = b.bbox
    return x > 0 and y > 0 and x + bw < w and y + bh < h


def test_touching_and_nearly_touching_blobs() -> None:
    f = _canvas()
    f[100:120, 100:120] = 230
    f[120:140, 120:140] = 230  # corner to corner: one 8-connected component
    f[100:120, 200:220] = 230
    f[100:120, 221:241] = 230  # a one-pixel gap: two
    f[200:230, 300:310] = 230
    f[200:230, 312:322] = 230  # two stripes two pixels apart, across a tile border
    _rect(f, (400, 400), 80, 9, 80, 230)
    _rect(f, (414, 400), 80, 9, 100, 230)  # crossing: one blob
    for k in range(12):  # a chain of small discs, merging into one
        _disc(f, (500 + 9.5 * k, 300 + 3 * k), 5, 220)
    ref = check(_finish(f))
    areas = sorted(b.area for b in ref.blobs)
    assert len(ref.blobs) == 7 and areas[-1] > 600


def test_hole_with_an_island() -> None:
    f = _canvas()
    cv2.circle(f, (300, 300), 80, (230,), -1, cv2.LINE_AA)
    cv2.circle(f, (300, 300), 55, (40,), -1, cv2.LINE_AA)  # the hole
    cv2.circle(f, (300, 300), 25, (230,), -1, cv2.LINE_AA)  # an island in it
    cv2.circle(f, (300, 300), 8, (40,), -1, cv2.LINE_AA)  # with a hole of its own
    f[150:250, 550:650] = 230
    f[170:230, 570:630] = 40
    f[190:210, 590:610] = 230  # a square ring round a square
    cv2.circle(f, (600, 450), 40, (225,), 3, cv2.LINE_AA)  # a thin ring, a disc inside
    cv2.circle(f, (600, 450), 12, (225,), -1, cv2.LINE_AA)
    ref = check(_finish(f))
    assert len(ref.blobs) == 6


def test_uneven_light_noise_and_a_saturated_level() -> None:
    f = _canvas(gradient=1.2, vignette=1.0)  # the right side lit to 150
    f[:, 680:] = 225  # and a band where background + contrast saturates
    _disc(f, (700, 100), 20, 255)
    rng = np.random.default_rng(3)
    for _ in range(25):
        x, y = rng.uniform(20, 660), rng.uniform(20, 556)
        _disc(f, (x, y), rng.uniform(3, 25), rng.uniform(120, 250))
    for _ in range(6):
        c = (rng.uniform(40, 640), rng.uniform(40, 536))
        _rect(f, c, rng.uniform(30, 120), rng.uniform(4, 15), rng.uniform(0, 180), 230)
    check(_finish(f, noise=8.0, seed=1))


def test_salt_noise_many_candidate_groups() -> None:
    f = _canvas()
    rng = np.random.default_rng(5)
    ys, xs = rng.integers(0, 576, 900), rng.integers(0, 768, 900)
    f[ys, xs] = 200  # isolated bright pixels: many groups, all below min_area
    _rect(f, (300, 300), 70, 9, 90, 230)
    _rect(f, (380, 300), 70, 9, 90, 230)
    _disc(f, (340, 160), 15, 215)
    img = _finish(f)
    small = background_small(img, P)
    assert len(candidate_boxes(tile_max(img, 8), small, P)) == 1  # one box round them all
    ref = check(img)
    assert features_of(ref, FP).gripper is not None


@pytest.mark.parametrize("slack", [0, sg.MERGE_SLACK_PX, 10**9])
def test_separate_or_merged_boxes(monkeypatch: pytest.MonkeyPatch, slack: int) -> None:
    monkeypatch.setattr(sg, "MERGE_SLACK_PX", slack)
    f = _canvas()
    _disc(f, (40, 40), 15, 230)
    _disc(f, (720, 530), 15, 230)
    _disc(f, (40, 530), 10, 230)
    _rect(f, (400, 300), 70, 9, 60, 230)
    _rect(f, (430, 300), 70, 9, 60, 230)  # two groups' boxes overlapping: always merged
    img = _finish(f)
    boxes = candidate_boxes(tile_max(img, 8), background_small(img, P), P)
    assert len(boxes) == {0: 4, 10**9: 1}.get(slack, len(boxes))
    check(img)


def test_thin_blobs() -> None:
    # Two columns wide: the old float32 weights two columns wide were read by cv2.moments
    # as a list of points; uint8 weights are always an image.
    f = _canvas()
    f[100:160, 300:302] = 230
    f[200:202, 100:180] = 230
    cv2.line(f, (400, 100), (500, 400), (230,), 1, cv2.LINE_AA)
    ref = check(_finish(f))
    bar = next(b for b in ref.blobs if b.bbox == (300, 100, 2, 60))
    assert bar.area == 120
    assert bar.centroid == pytest.approx((300.5, 129.5), abs=1e-6)
    assert abs(abs(bar.orientation) - np.pi / 2) < 1e-6
    assert bar.length == pytest.approx(60.0, rel=1e-3)


@pytest.mark.parametrize("size", [(384, 288), (768, 576), (1536, 1152), (770, 575), (96, 61)])
def test_sizes(size: tuple[int, int]) -> None:
    w, h = size
    k = w / 768
    f = _canvas(w, h, gradient=0.6, vignette=0.5)
    _rect(f, (0.39 * w, 0.69 * h), 70 * k, 9 * k, 90, 230)
    _rect(f, (0.49 * w, 0.69 * h), 70 * k, 9 * k, 90, 230)
    _disc(f, (0.45 * w, 0.43 * h), 16 * k, 215)
    _disc(f, (0.78 * w, 0.26 * h), 40 * k, 215)
    _disc(f, (0.05 * w, 0.9 * h), 20 * k, 230)
    check(_finish(f, noise=3.0))


@pytest.mark.parametrize("scale", [4, 6, 16])
def test_other_background_scales(scale: int) -> None:
    p = SegmentationParams(background_scale=scale)
    f = _canvas(gradient=0.8)
    for i in range(6):
        _disc(f, (60 + 110 * i, 100 + 60 * i), 6 + 5 * i, 225)
        _rect(f, (80 + 110 * i, 450), 60, 8, 30 * i, 230)
    check(_finish(f, noise=4.0), p)


blob_shapes = st.lists(
    st.tuples(
        st.sampled_from(["disc", "rect", "ring", "square"]),
        st.floats(0.0, 1.0),
        st.floats(0.0, 1.0),
        st.floats(1.0, 40.0),
        st.floats(1.0, 12.0),
        st.floats(0.0, 180.0),
        st.integers(60, 255),
    ),
    min_size=1,
    max_size=25,
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    shapes=blob_shapes,
    size=st.sampled_from([(384, 288), (768, 576), (200, 160)]),
    gradient=st.floats(0.0, 1.5),
    vignette=st.floats(0.0, 1.0),
    noise=st.sampled_from([0.0, 2.0, 6.0]),
    seed=st.integers(0, 1000),
)
def test_random_layouts(
    shapes: list[tuple[str, float, float, float, float, float, int]],
    size: tuple[int, int],
    gradient: float,
    vignette: float,
    noise: float,
    seed: int,
) -> None:
    w, h = size
    f = _canvas(w, h, gradient=gradient, vignette=vignette)
    for kind, u, v, a, b, angle, value in shapes:
        c = (u * (w - 1), v * (h - 1))
        if kind == "disc":
            _disc(f, c, a, value)
        elif kind == "rect":
            _rect(f, c, a * 3, b, angle, value)
        elif kind == "ring":
            cv2.circle(f, (round(c[0]), round(c[1])), round(a) + 2, (value,), max(1, round(b / 3)))
        else:
            x, y = round(c[0]), round(c[1])
            f[y : y + round(a), x : x + round(b)] = value
    check(_finish(f, noise=noise, seed=seed))


# -- the pieces -----------------------------------------------------------------------------------


@pytest.mark.parametrize("size", [(96, 72), (48, 36), (5, 3), (1, 1), (193, 7)])
def test_background_regions_are_the_whole_upsample(size: tuple[int, int]) -> None:
    sw, sh = size
    rng = np.random.default_rng(sw * sh)
    for s in (8, 4, 3, 5, 16):
        small = rng.integers(0, 256, (sh, sw), dtype=np.uint8)
        full = cv2.resize(small, (sw * s, sh * s), interpolation=cv2.INTER_LINEAR)
        bg = Background(small, s)
        h, w = full.shape
        rects = [(0, 0, w, h), (w - 1, h - 1, w, h), (0, 0, 1, h), (0, h - 1, w, h)]
        for _ in range(200):
            x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
            rects.append(
                (x0, y0, int(rng.integers(x0 + 1, w + 1)), int(rng.integers(y0 + 1, h + 1)))
            )
        for x0, y0, x1, y1 in rects:
            np.testing.assert_array_equal(bg.region(x0, y0, x1, y1), full[y0:y1, x0:x1])


def test_background_regions_on_rig_frames(rig_frames: list[np.ndarray]) -> None:
    rng = np.random.default_rng(0)
    for img in rig_frames[::5]:
        h, w = img.shape
        full = background(img, P)
        bg = Background(background_small(img, P), P.background_scale)
        for _ in range(50):
            x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
            x1, y1 = int(rng.integers(x0 + 1, w + 1)), int(rng.integers(y0 + 1, h + 1))
            np.testing.assert_array_equal(bg.region(x0, y0, x1, y1), full[y0:y1, x0:x1])


def test_the_tile_bound_is_conservative() -> None:
    # Over each tile the upsampled background is at least the least low-resolution value of
    # the 3 x 3 round it: so no bright pixel lies in a tile the bound rules out.
    rng = np.random.default_rng(1)
    for k in range(300):
        sh, sw = [(72, 96), (3, 4), (10, 13), (1, 7)][k % 4]
        small = [
            rng.integers(0, 256, (sh, sw), dtype=np.uint8),
            (rng.random((sh, sw)) < 0.5).astype(np.uint8) * 255,
            np.clip(rng.normal(128, 60, (sh, sw)), 0, 255).astype(np.uint8),
        ][k % 3]
        full = cv2.resize(small, (sw * 8, sh * 8), interpolation=cv2.INTER_LINEAR)
        least = full.reshape(sh, 8, sw, 8).min(axis=(1, 3))
        assert (least >= cv2.erode(small, np.ones((3, 3), np.uint8))).all()


def test_tile_statistics_and_the_area_mean(rig_frames: list[np.ndarray]) -> None:
    rng = np.random.default_rng(2)
    for s in (3, 4, 8, 16):
        img = rng.integers(0, 256, (s * 9, s * 11), dtype=np.uint8)
        blocks = img.reshape(9, s, 11, s)
        np.testing.assert_array_equal(tile_max(img, s), blocks.max(axis=(1, 3)))
        np.testing.assert_array_equal(sg._tile_sums(img, s), blocks.sum(axis=(1, 3)))
    for img in [*rig_frames[::6], rng.integers(0, 256, (576, 768), dtype=np.uint8)]:
        h, w = img.shape
        area = cv2.resize(img, (w // 8, h // 8), interpolation=cv2.INTER_AREA)
        np.testing.assert_array_equal(sg._area_mean(sg._tile_sums(img, 8), 8), area)


def _extent_nonzero(seg: Segmentation, blob: Blob, direction: np.ndarray) -> float:
    ys, xs = np.nonzero(seg.mask(blob))
    proj = xs * direction[0] + ys * direction[1]
    return float(proj.max() - proj.min() + 1.0)


def test_axis_length_and_extent_as_before(rig_frames: list[np.ndarray]) -> None:
    f = _canvas(gradient=0.4)
    for i, angle in enumerate([0, 90, 45, 30, 12, 135, 179, 89.5]):
        _rect(f, (90 + 85 * i, 150 + 30 * (i % 3)), 60 + 8 * i, 7 + i, angle, 230)
    _rect(f, (3, 400), 90, 9, 90, 230)  # at the border: the padded box clipped
    frames = [*rig_frames[::3], _finish(f, noise=2.0)]
    rng = np.random.default_rng(4)
    n = 0
    for img in frames:
        for seg in (segment(img), segment_whole_frame(img)):
            for blob in seg.blobs:
                for _ in range(3):
                    a = rng.uniform(-np.pi, np.pi)
                    d = np.array([np.cos(a), np.sin(a)])
                    assert extent_along(seg, blob, d) == pytest.approx(
                        _extent_nonzero(seg, blob, d), abs=TOL
                    )
                if blob.elongation >= 2.0:
                    n += 1
                    assert axis_length(seg, blob) == pytest.approx(
                        axis_length_histogram(seg, blob), abs=TOL
                    )
    assert n > 50


def test_axis_length_beyond_the_kept_contrast(rig_frames: list[np.ndarray]) -> None:
    # A pad wider than segment() keeps: the contrast is computed where asked.
    for img in rig_frames[:4]:
        seg = segment(img)
        for blob in seg.blobs:
            if blob.elongation >= 2.0:
                assert axis_length(seg, blob, pad=12) == pytest.approx(
                    axis_length_histogram(seg, blob, pad=12), abs=TOL
                )


def test_a_candidate_box_without_a_bright_pixel(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(sg, "MERGE_SLACK_PX", 0)
    f = np.full((576, 768), 50.0)
    _disc(f, (300, 300), 20, 50 + P.contrast)  # at the level, not above it
    f[100:110, 100:110] = 50 + P.contrast + 1  # just above
    img = _finish(f)
    small = background_small(img, P)
    assert len(candidate_boxes(tile_max(img, 8), small, P)) == 2
    ref = check(img)
    assert [b.bbox for b in ref.blobs] == [(100, 100, 10, 10)]


def _orient(v: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return v if float(v @ reference) >= 0 else -v


def _find_gripper_numpy(blobs: list[Blob], seg: Segmentation) -> tuple[np.ndarray, ...] | None:
    """find_gripper as it was, on numpy 2-vectors (p, g_l, g_w, axis, lateral)."""
    p = FP
    up, left = np.array([0.0, -1.0]), np.array([-1.0, 0.0])
    stripes = [b for b in blobs if b.elongation >= p.stripe_min_elongation]
    best = None
    max_angle = np.radians(p.stripe_max_angle_deg)
    for i, a in enumerate(stripes):
        for b in stripes[i + 1 :]:
            da = abs((a.orientation - b.orientation + np.pi / 2) % np.pi - np.pi / 2)
            if da > max_angle:
                continue
            ratio = max(a.length, b.length) / max(min(a.length, b.length), 1e-6)
            if ratio > p.stripe_max_length_ratio:
                continue
            ca, cb = np.array(a.centroid), np.array(b.centroid)
            axis = _orient((a.direction + _orient(b.direction, a.direction)) / 2, up)
            axis /= np.linalg.norm(axis)
            sep = cb - ca
            along = float(sep @ axis)
            gap = float(np.linalg.norm(sep - along * axis))
            g_l = (a.length + b.length) / 2
            if gap < 0.25 * g_l or gap > 2.5 * g_l or abs(along) > 0.5 * g_l:
                continue
            g_l = (axis_length_histogram(seg, a) + axis_length_histogram(seg, b)) / 2
            score = da / max_angle + (ratio - 1) + abs(along) / g_l
            g_w = float(np.linalg.norm(sep))
            lateral = _orient(sep / g_w, left)
            feat = ((ca + cb) / 2, np.array([g_l]), np.array([g_w]), axis, lateral)
            if best is None or score < best[0]:
                best = (score, feat)
    return None if best is None else best[1]


def test_find_gripper_as_before(rig_frames: list[np.ndarray]) -> None:
    f = _canvas()
    for k, (a, b) in enumerate([(88, 92), (90, 90), (3, -4), (45, 50), (-60, -55)]):
        x, y = 90 + 150 * k, 150 + 60 * (k % 2)
        _rect(f, (x - 35, y), 70, 9, a, 230)
        _rect(f, (x + 35, y + 5), 70, 9, b, 230)
    synthetic = [_finish(f)]
    for k in range(5):  # one pair per frame, at orientations either side of vertical
        g = _canvas(gradient=0.2 * k)
        _rect(g, (300, 300), 70, 9, 88 + k, 230)
        _rect(g, (380, 300), 70, 9, 92 - 2 * k, 230)
        synthetic.append(_finish(g))
    n = 0
    for img in [*rig_frames, *synthetic]:
        seg = segment(img)
        h, w = img.shape
        whole = [b for b in seg.blobs if _inside(b, w, h)]
        new = features_of(seg, FP).gripper
        old = _find_gripper_numpy(whole, seg)
        assert (new is None) == (old is None)
        if new is not None and old is not None:
            n += 1
            got = [*new.p, new.g_l, new.g_w, *new.axis_dir, *new.lateral_dir]
            assert got == pytest.approx([float(v) for part in old for v in part], abs=TOL)
    assert n >= len(rig_frames)
