"""Segmentation and features against the renderer's ground truth.

Scenes of the simulated rig (the experiment's random trials, as the bench builds them: the
gripper part of the way to the object, a distractor box beyond it, and here a second, smaller
distractor close beside the object), each seen by both cameras under the rig's own imaging
and under hard imaging (more noise and blur, a steep light gradient, strong vignetting, low
light). The truth is the renderer's label mask: at frame resolution to say which blob is
which, and rendered again at 4× resolution for where the visible parts of the stripes and the
object are to about a quarter pixel (the frame-resolution mask's own centroid is off by up to
a pixel: each polygon is rounded to whole pixels). Tolerances are in ``TOL`` with why.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest

from server.pipeline.features import FeatureParams, ImageFeatures, features_of
from server.pipeline.segmentation import (
    Blob,
    Segmentation,
    axis_length,
    segment,
    segment_tiled,
    segment_whole,
)
from server.sim.camera_model import Camera
from server.sim.render import ImagingParams, Renderer
from server.sim.scene import (
    LABEL_GRIPPER,
    LABEL_OBJECT_SIDE,
    LABEL_OBJECT_TOP,
    LABEL_STRIPE_A,
    LABEL_STRIPE_B,
    Solid,
)

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

K = 4
"""The truth's supersampling: its positions are good to about 1 / K px."""
SCENES = 16
FP = FeatureParams()


@dataclass(frozen=True)
class Tol:
    """Largest errors allowed, px (or relative). Over two sets of 16 scenes (seeds 5 and 17)
    the worst view's errors are about two thirds of these: the bounds sit where a change of
    behaviour shows, not at the noise. At our 2-3 px per mm a pixel is 0.3-0.5 mm."""

    centroid: float
    """A stripe's centroid against its visible region's. The contrast weights saturate
    inside and fall off over the blurred edge pixels; beside a stripe lies the black jaw on
    one side and the table on the other, so the fall-off is uneven and moves the centroid
    by a few tenths of a pixel (median 0.26 px on the rig's imaging)."""
    p: float
    """P_i, the mean of the two stripes' centroids, against the visible regions': what the
    estimators use."""
    object: float
    """The object's centroid against its visible top and side. In low light its side's
    contrast stays below the weights' saturation while the top's reaches it, so the
    centroid moves toward the top: median 0.9 px under hard imaging, 0.1 px on the rig's."""
    length: float
    """g_l against the visible stripes' length, relative: the half-height crossings of the
    blurred profile (worst 1-1.5 %, median 0.2 %)."""
    end: float
    """A stripe's end (centroid ± half the sub-pixel length along the blob's axis) against
    the visible region's: centroid, length and direction errors together."""
    chosen: float
    """The share of views whose object ``features`` chose is the object's blob."""


TOL = {
    "rig": Tol(centroid=1.0, p=0.75, object=0.5, length=0.02, end=1.5, chosen=1.0),
    # Noise σ 5-8 on 2-3× less contrast: edge pixels are in or out by chance.
    "hard": Tol(centroid=1.5, p=1.25, object=2.5, length=0.03, end=2.0, chosen=0.9),
}


def hard_imaging(rng: np.random.Generator) -> tuple[ImagingParams, float]:
    """Harder than any trial sees: noise, blur, gradient and vignetting up, light down."""
    params = ImagingParams(
        noise_sigma=float(rng.uniform(5.0, 8.0)),
        blur_sigma=float(rng.uniform(1.0, 1.6)),
        vignetting=float(rng.uniform(0.35, 0.5)),
        gradient=(float(rng.uniform(-0.35, 0.35)), float(rng.uniform(-0.3, 0.3))),
    )
    return params, float(rng.uniform(0.55, 0.75))


def scaled(cam: Camera, k: int) -> Camera:
    """The same camera with k × k pixels for each of its pixels: frame coordinate u is
    k u + (k - 1) / 2 there (pixel centres at whole numbers)."""
    i = cam.intrinsics
    intr = dataclasses.replace(
        i,
        width=i.width * k,
        height=i.height * k,
        fx=i.fx * k,
        cx=i.cx * k + (k - 1) / 2,
        cy=i.cy * k + (k - 1) / 2,
    )
    return dataclasses.replace(cam, intrinsics=intr)


@dataclass
class Region:
    """A label's visible pixels at K × resolution, in frame coordinates."""

    pts: np.ndarray
    """(n, 2) u, v of the supersampled pixels."""

    @property
    def centroid(self) -> np.ndarray:
        return np.asarray(self.pts.mean(axis=0))

    def ends(self, direction: np.ndarray) -> np.ndarray:
        """The two ends along ``direction``: where the region's width falls to half its
        core's (as ``axis_length`` measures a stripe), as points on the axis through the
        centroid, the first toward -direction."""
        c = self.centroid
        along = (self.pts - c) @ direction
        step = 1.0 / K
        bins = np.floor((along - along.min()) / step).astype(int)
        width = np.bincount(bins).astype(float)
        centres = along.min() + (np.arange(len(width)) + 0.5) * step
        span = centres[-1] - centres[0]
        half = 0.5 * np.median(width[np.abs(centres) < span / 4])
        full = np.nonzero(width >= half)[0]
        lo = centres[full[0]] - step / 2
        hi = centres[full[-1]] + step / 2
        return np.array([c + lo * direction, c + hi * direction])


@dataclass
class View:
    img: np.ndarray
    labels: np.ndarray
    """The frame-resolution label mask."""
    regions: dict[int, Region]
    stripe_axes: dict[int, np.ndarray]
    """Each stripe's image direction: its solid's end-face centres projected."""
    imaging: str

    @property
    def cut(self) -> bool:
        """Whether a stripe or the object reaches the frame's border (features do not
        measure such blobs: their centroids and lengths are false)."""
        pts = np.vstack([r.pts for r in self.regions.values()])
        (u0, v0), (u1, v1) = pts.min(axis=0), pts.max(axis=0)
        return bool(u0 < 1 or v0 < 1 or u1 > 766 or v1 > 574 or len(self.regions) < 3)


def _stripe_axis(cam: Camera, solid: Solid) -> np.ndarray:
    corners = np.unique(np.vstack(solid.faces), axis=0)
    c = corners.mean(axis=0)
    axis = np.linalg.svd(corners - c)[2][0]  # the box's longest direction
    half = float(np.ptp((corners - c) @ axis)) / 2
    a, b = cam.project(np.vstack([c - half * axis, c + half * axis]))
    d = b - a
    return np.asarray(d / np.linalg.norm(d))


def _regions(hi: np.ndarray) -> dict[int, Region]:
    out = {}
    for label in (LABEL_STRIPE_A, LABEL_STRIPE_B, LABEL_OBJECT_TOP):
        mask = hi == label
        if label == LABEL_OBJECT_TOP:  # the object's blob is its top and visible side
            mask |= hi == LABEL_OBJECT_SIDE
        ys, xs = np.nonzero(mask)
        if len(xs):
            pts = (np.column_stack([xs, ys]).astype(float) - (K - 1) / 2) / K
            out[label] = Region(pts)
    return out


@pytest.fixture(scope="module")
def views() -> list[View]:
    return make_views(SCENES, seed=17)


def make_views(n: int, seed: int) -> list[View]:
    """Both cameras' views of ``n`` scenes, each under the rig's imaging and hard imaging."""
    from server.bench import frames

    rng = np.random.default_rng(seed)
    fine = Renderer(768 * K, 576 * K, ImagingParams(noise_sigma=0.0), seed=0)
    out: list[View] = []
    for scene in frames.scenes(n, seed=seed):
        o = np.array(scene.spec.object_base_mm, float)
        side = np.array([-o[1], o[0]]) / np.hypot(o[0], o[1])
        # A second distractor, smaller than the one beyond but bigger than the object, on a
        # post as high as the object's, 35 mm to its side: bright, near, in the same plane
        # (one on the table below would lie over the object in an oblique view).
        x, y = o[:2] + 35.0 * side * (1 if rng.random() < 0.5 else -1)
        scene.rig.add_distractor(float(x), float(y), float(o[2]), 20.0)
        for cam_side in ("left", "right"):
            cam, solids = scene.rig.world.view(cam_side)
            _, hi = fine.render(scaled(cam, K), solids, labels=True, noise=False)
            assert hi is not None
            regions = _regions(hi)
            stripes = {s.labels[0]: s for s in solids if s.labels[:1] in ([3], [4])}
            axes = {k: _stripe_axis(cam, s) for k, s in stripes.items()}
            img, lab = scene.rig.renderers[cam_side].render(cam, solids, labels=True)
            assert lab is not None
            out.append(View(img, lab, regions, axes, "rig"))
            imaging, light = hard_imaging(rng)
            seed = int(rng.integers(1 << 30))
            hard = Renderer(768, 576, imaging, seed=seed)
            img, lab = hard.render(cam, solids, labels=True, light=light)
            assert lab is not None
            out.append(View(img, lab, regions, axes, "hard"))
    return out


def _label_of(seg: Segmentation, blob, labels: np.ndarray) -> int:
    """The truth label most of a blob's pixels have."""
    x, y, w, h = blob.bbox
    return int(np.bincount(labels[y : y + h, x : x + w][seg.mask(blob)]).argmax())


def _inside(bbox: tuple[int, int, int, int], w: int = 768, h: int = 576) -> bool:
    x, y, bw, bh = bbox
    return x > 0 and y > 0 and x + bw < w and y + bh < h


def _group(label: int) -> tuple[int, ...]:
    return (LABEL_OBJECT_TOP, LABEL_OBJECT_SIDE) if label == LABEL_OBJECT_TOP else (label,)


def _blob_of(seg: Segmentation, v: View, label: int) -> Blob:
    """The one blob that is mostly ``label`` (the object: its top and side)."""
    mine = [b for b in seg.blobs if _label_of(seg, b, v.labels) in _group(label)]
    assert len(mine) == 1, (v.imaging, label, len(mine))
    return mine[0]


def _measure(v: View) -> tuple[ImageFeatures, dict[str, float]]:
    """The features of a view and their errors against the truth."""
    seg = segment(v.img)
    f = features_of(seg, FP)
    assert f.gripper is not None
    got = {_label_of(seg, s, v.labels) for s in f.gripper.stripes}
    assert got == {LABEL_STRIPE_A, LABEL_STRIPE_B}  # the pair is the two stripes
    errs: dict[str, float] = {}
    truth_p = []
    for s in f.gripper.stripes:
        label = _label_of(seg, s, v.labels)
        region, d = v.regions[label], v.stripe_axes[label]
        truth_p.append(region.centroid)
        errs[f"centroid {label}"] = float(np.linalg.norm(np.array(s.centroid) - region.centroid))
        ends = region.ends(d)
        length = axis_length(seg, s)
        errs[f"length {label}"] = abs(length / float(np.linalg.norm(ends[1] - ends[0])) - 1)
        u = s.direction if float(s.direction @ d) > 0 else -s.direction
        mine = np.array([np.array(s.centroid) + k * length / 2 * u for k in (-1, 1)])
        errs[f"end {label}"] = float(np.max(np.linalg.norm(mine - ends, axis=1)))
    errs["p"] = float(np.linalg.norm(f.gripper.p - np.mean(truth_p, axis=0)))
    obj = _blob_of(seg, v, LABEL_OBJECT_TOP)
    errs["object"] = float(
        np.linalg.norm(np.array(obj.centroid) - v.regions[LABEL_OBJECT_TOP].centroid)
    )
    errs["chosen"] = float(f.obj is not None and f.obj.blob == obj)
    return f, errs


def _whole(views: list[View], imaging: str) -> list[View]:
    mine = [v for v in views if v.imaging == imaging]
    whole = [v for v in mine if not v.cut]
    assert len(whole) >= 0.9 * len(mine)  # the bench's poses: few views cut
    return whole


@pytest.mark.parametrize("imaging", ["rig", "hard"])
def test_features_against_the_truth(views: list[View], imaging: str) -> None:
    tol = TOL[imaging]
    errs: dict[str, list[float]] = {}
    for v in _whole(views, imaging):
        for k, e in _measure(v)[1].items():
            errs.setdefault(k.split()[0], []).append(e)
    worst = {k: max(e) for k, e in errs.items()}
    chosen = float(np.mean(errs.pop("chosen")))
    print(f"\n{imaging}: worst { ({k: round(e, 3) for k, e in worst.items()}) }, chosen {chosen}")
    assert worst["centroid"] <= tol.centroid
    assert worst["object"] <= tol.object
    assert worst["p"] <= tol.p
    assert worst["length"] <= tol.length
    assert worst["end"] <= tol.end
    # features.find_object takes the smallest round blob: under hard imaging a dim
    # distractor's side can break off as a smaller one and be taken for the object.
    assert chosen >= tol.chosen


def test_every_blob_is_something_bright_and_every_bright_thing_a_blob(
    views: list[View],
) -> None:
    for v in views:
        seg = segment(v.img)
        found = {_label_of(seg, b, v.labels) for b in seg.blobs}
        # Nothing on the table, nor the black jaws, is bright to the segmentation ...
        assert not found & {0, LABEL_GRIPPER}, v.imaging
        # ... and the stripes and the object each are one blob of their own.
        for label in (LABEL_STRIPE_A, LABEL_STRIPE_B, LABEL_OBJECT_TOP):
            _blob_of(seg, v, label)
        # The distractors are blobs too: the bright boxes beyond and beside the object.
        assert len([b for b in seg.blobs if _inside(b.bbox)]) >= 4


def test_coarse_to_fine_finds_what_the_whole_frame_does(views: list[View]) -> None:
    # The tile bound must be conservative: no blob of thresholding the whole frame is lost.
    # (The two upsample the background apart, so a pixel at the threshold may differ.)
    p = FP.segmentation
    for v in views:
        tiled, whole = segment_tiled(v.img, p).blobs, segment_whole(v.img, p).blobs
        assert len(tiled) == len(whole)
        for a in tiled:
            b = min(whole, key=lambda b: np.hypot(*np.subtract(a.centroid, b.centroid)))
            assert abs(a.area - b.area) <= 0.01 * b.area
            assert np.hypot(*np.subtract(a.centroid, b.centroid)) < 0.05
