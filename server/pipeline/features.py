"""Gripper and object features of one image (the paper's section 5.2, Fig. 5).

Gripper: oblong blobs paired by parallelism and size; the gripper point P_i is the mean of
the pair's centroids. g_l is the stripes' image length, g_w the image distance between them
(the jaw opening). The stripe direction is the image of the gripper's axis, the direction
between the stripes the image of its lateral axis. Object: the smallest blob above the area
threshold that is not a stripe.

Image directions are oriented by how the cameras are mounted (a fact of the rig, not a
calibration): image up is the robot's +x (away from the base), image left its +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from server.pipeline.segmentation import (
    Blob,
    Segmentation,
    SegmentationParams,
    axis_length,
    extent_along,
    segment,
)


@dataclass(frozen=True)
class FeatureParams:
    segmentation: SegmentationParams = field(default_factory=SegmentationParams)
    stripe_min_elongation: float = 3.0
    stripe_max_angle_deg: float = 12.0
    """Largest angle between the two stripes of a pair."""
    stripe_max_length_ratio: float = 1.4
    object_min_area: float = 60.0


@dataclass(frozen=True)
class GripperFeatures:
    p: np.ndarray
    """P_i: the gripper point (u, v), mean of the stripes' centroids."""
    g_l: float
    """Stripe image length (px)."""
    g_w: float
    """Image distance between the stripes' centroids (px): the parallelogram's side."""
    axis_dir: np.ndarray
    """Unit image direction of the gripper's axis (stripes), oriented toward robot +x."""
    lateral_dir: np.ndarray
    """Unit image direction from one stripe's centroid to the other's, oriented toward +y
    (the image of the gripper's lateral axis)."""
    stripes: tuple[Blob, Blob]


@dataclass(frozen=True)
class ObjectFeatures:
    o: np.ndarray
    """O_i: the object's centre of gravity in the image (u, v)."""
    area: float
    blob: Blob
    width_px: float | None = None
    """Its extent across the jaws' direction (for the final opening)."""


@dataclass(frozen=True)
class ImageFeatures:
    gripper: GripperFeatures | None
    obj: ObjectFeatures | None
    blobs: list[Blob]
    object_width_px: float | None
    """The object's extent across the jaws' direction (for the final opening)."""
    candidates: tuple[ObjectFeatures, ...] = ()
    """Every blob that could be the object (``obj`` is one of them): where several are
    seen, the operator's choice picks among them (``server.control.target``)."""


def _orient(v: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return v if float(v[0] * reference[0] + v[1] * reference[1]) >= 0 else -v


UP = np.array([0.0, -1.0])  # image of robot +x
LEFT = np.array([-1.0, 0.0])  # image of robot +y


def find_gripper(
    blobs: list[Blob], params: FeatureParams, seg: Segmentation | None = None
) -> GripperFeatures | None:
    # Plain floats for the 2-vectors: numpy's dot and norm of two elements go through BLAS,
    # which costs more than the arithmetic and leaves its worker threads spinning on the
    # other cores.
    stripes = [b for b in blobs if b.elongation >= params.stripe_min_elongation]
    dirs = [(math.cos(b.orientation), math.sin(b.orientation)) for b in stripes]
    lengths: dict[int, float] = {}  # sub-pixel lengths, each stripe's once

    def length(i: int) -> float:
        if i not in lengths:
            lengths[i] = axis_length(seg, stripes[i]) if seg is not None else stripes[i].length
        return lengths[i]

    best: tuple[float, tuple[float, ...], int, int] | None = None
    max_angle = math.radians(params.stripe_max_angle_deg)
    for i, a in enumerate(stripes):
        for j in range(i + 1, len(stripes)):
            b = stripes[j]
            da = abs((a.orientation - b.orientation + math.pi / 2) % math.pi - math.pi / 2)
            if da > max_angle:
                continue
            ratio = max(a.length, b.length) / max(min(a.length, b.length), 1e-6)
            if ratio > params.stripe_max_length_ratio:
                continue
            (ax, ay), (bx, by) = dirs[i], dirs[j]
            if ax * bx + ay * by < 0:  # b's direction the way a's points
                bx, by = -bx, -by
            ux, uy = (ax + bx) / 2, (ay + by) / 2
            if uy > 0:  # toward image up (UP)
                ux, uy = -ux, -uy
            norm = math.hypot(ux, uy)
            ux, uy = ux / norm, uy / norm
            sx, sy = b.centroid[0] - a.centroid[0], b.centroid[1] - a.centroid[1]
            along = sx * ux + sy * uy
            gap = math.hypot(sx - along * ux, sy - along * uy)
            g_l = (a.length + b.length) / 2
            # A jaw pair stands side by side: small offset along, a gap of about a length.
            if gap < 0.25 * g_l or gap > 2.5 * g_l or abs(along) > 0.5 * g_l:
                continue
            g_l = (length(i) + length(j)) / 2  # the sub-pixel length, once plausible
            score = da / max_angle + (ratio - 1) + abs(along) / g_l
            # The centroids are apart along the gripper's lateral axis, so their separation
            # is that axis' image: the parallelogram's other side (Fig. 5), which in an
            # oblique view is not perpendicular to the stripes.
            g_w = math.hypot(sx, sy)
            if best is None or score < best[0]:
                best = (score, (g_l, g_w, ux, uy, sx, sy), i, j)
    if best is None:
        return None
    _, (g_l, g_w, ux, uy, sx, sy), i, j = best
    a, b = stripes[i], stripes[j]
    p_img = np.array([(a.centroid[0] + b.centroid[0]) / 2, (a.centroid[1] + b.centroid[1]) / 2])
    lateral = _orient(np.array([sx / g_w, sy / g_w]), LEFT)
    return GripperFeatures(p_img, g_l, g_w, np.array([ux, uy]), lateral, (a, b))


def object_blobs(
    blobs: list[Blob], gripper: GripperFeatures | None, params: FeatureParams
) -> list[Blob]:
    """The blobs that could be the object: big enough, not oblong, not a stripe."""
    taken = {s.label for s in gripper.stripes} if gripper else set()
    return [
        b
        for b in blobs
        if b.label not in taken
        and b.area >= params.object_min_area
        and b.elongation < params.stripe_min_elongation
    ]


def find_object(
    blobs: list[Blob], gripper: GripperFeatures | None, params: FeatureParams
) -> ObjectFeatures | None:
    candidates = object_blobs(blobs, gripper, params)
    if not candidates:
        return None
    b = min(candidates, key=lambda c: c.area)
    return ObjectFeatures(np.array(b.centroid), b.area, b)


def _inside(bbox: tuple[int, int, int, int], w: int, h: int) -> bool:
    x, y, bw, bh = bbox
    return x > 0 and y > 0 and x + bw < w and y + bh < h


def extract(img: np.ndarray, params: FeatureParams | None = None) -> ImageFeatures:
    params = params or FeatureParams()
    return features_of(segment(img, params.segmentation), params)


def features_of(seg: Segmentation, params: FeatureParams) -> ImageFeatures:
    """The features of a frame's segmentation (``extract`` after ``segment``)."""
    # A blob cut by the image border has a false centroid and length: not trusted.
    h, w = seg.shape
    whole = [b for b in seg.blobs if _inside(b.bbox, w, h)]
    g = find_gripper(whole, params, seg)
    across = g.lateral_dir if g is not None else LEFT
    candidates = tuple(
        ObjectFeatures(np.array(b.centroid), b.area, b, extent_along(seg, b, across))
        for b in object_blobs(whole, g, params)
    )
    # The object by default: the smallest candidate (distractors are larger).
    o = min(candidates, key=lambda c: c.area) if candidates else None
    width = None if o is None else o.width_px
    return ImageFeatures(g, o, seg.blobs, width, candidates)
