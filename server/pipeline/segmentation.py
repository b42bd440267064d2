"""Binarisation and blob measurement.

The paper's image processor binarised the frames; we get grey levels under uneven light, so
the threshold is relative to a local background estimate: a min-filtered, blurred
low-resolution copy of the frame (bright blobs are small, so the minimum filter removes
them and keeps the lighting).

Coarse to fine: the full-resolution threshold level is a bilinear interpolation of the
low-resolution one, so over each ``background_scale``-square tile it is at least the least
of the 3 × 3 low-resolution levels around the tile. A tile whose brightest pixel stays below
that bound holds no bright pixel; only boxes around the other tiles (a few per cent of a
frame) get the full-resolution background, threshold, components and contrast. The result
is that of thresholding and labelling the whole frame (``segment_whole_frame``, which also
serves frame sizes that are not a multiple of the scale), to the bit.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from server.pipeline import kernels

_ERODE = np.ones((7, 7), np.uint8)
_AROUND = np.ones((3, 3), np.uint8)
PAD = 3
"""Pixels around a blob's box that ``axis_length`` reads by default (and ``segment`` keeps)."""
MERGE_SLACK_PX = 65536
"""Two boxes of candidate tiles are measured as one when their union adds at most this many
pixels: a box's fixed cost (a dozen OpenCV calls) is worth about that many pixels' work."""
MAX_BOXES = 32
"""More separate boxes than this: one box round them all (a noisy frame)."""


@dataclass(frozen=True)
class Blob:
    area: float
    """Pixels in the component."""
    centroid: tuple[float, float]
    """(u, v), intensity-weighted, pixels."""
    orientation: float
    """Major axis angle in the image, radians in (-π/2, π/2]."""
    length: float
    """Major axis length of the equivalent rectangle, sqrt(12 λ1), pixels."""
    width: float
    """Minor axis length of the equivalent rectangle, pixels."""
    bbox: tuple[int, int, int, int]
    """x, y, w, h."""
    label: int
    """The component's number: unique among its frame's blobs."""

    @property
    def elongation(self) -> float:
        return self.length / max(self.width, 1e-6)

    @property
    def direction(self) -> np.ndarray:
        return np.array([np.cos(self.orientation), np.sin(self.orientation)])


@dataclass(frozen=True)
class SegmentationParams:
    contrast: int = 45
    """Grey levels above the local background that count as bright."""
    min_area: int = 30
    """Components smaller than this are noise."""
    background_scale: int = 8
    """Downsampling factor of the background estimate."""


# -- the background -----------------------------------------------------------------------------


def tile_stats(img: np.ndarray, s: int) -> tuple[np.ndarray, np.ndarray]:
    """The sum (uint16, s at most 16) and the brightest pixel of every s × s tile (the
    frame's size a multiple of s): one compiled pass over the frame."""
    img = np.ascontiguousarray(img)
    if s == kernels.TILE_STATS_SCALE:
        return kernels.tile_stats_8(img)
    return kernels.tile_stats(img, s)


def _tile_sums(img: np.ndarray, s: int) -> np.ndarray:
    return tile_stats(img, s)[0]


def tile_max(img: np.ndarray, s: int) -> np.ndarray:
    """The brightest pixel of every s × s tile (the frame's size a multiple of s)."""
    return tile_stats(img, s)[1]


def _area_mean(sums: np.ndarray, s: int) -> np.ndarray:
    return np.asarray(cv2.convertScaleAbs(sums, alpha=1.0 / (s * s)))


@functools.cache
def _sums_are_area(h: int, w: int, s: int) -> bool:
    """Whether this OpenCV's INTER_AREA reduction of an h × w frame by s is the tile mean
    rounded half to even, as its generic integer-scale path computes it (by 2 it rounds
    half up); checked once per size."""
    if s < 2 or s > 16 or h % s or w % s:
        return False
    img = np.random.default_rng(h * 7919 + w).integers(0, 256, (h, w), dtype=np.uint8)
    img[: h // 2, : w // 2] = 255  # the largest sums
    ref = cv2.resize(img, (w // s, h // s), interpolation=cv2.INTER_AREA)
    return bool(np.array_equal(_area_mean(_tile_sums(img, s), s), ref))


def _from_mean(mean: np.ndarray) -> np.ndarray:
    return np.asarray(cv2.blur(cv2.erode(mean, _ERODE), (5, 5)))


def background_small(
    img: np.ndarray, params: SegmentationParams, sums: np.ndarray | None = None
) -> np.ndarray:
    """The background estimate at 1 / ``background_scale`` of the frame's size (``sums``:
    the frame's ``tile_stats`` sums, if at hand)."""
    h, w = img.shape
    s = params.background_scale
    if _sums_are_area(h, w, s):  # the same, in a fraction of the time
        return _from_mean(_area_mean(_tile_sums(img, s) if sums is None else sums, s))
    return _from_mean(cv2.resize(img, (w // s, h // s), interpolation=cv2.INTER_AREA))


def background(img: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """The background estimate over the whole frame (``background_small`` upsampled)."""
    h, w = img.shape
    return np.asarray(
        cv2.resize(background_small(img, params), (w, h), interpolation=cv2.INTER_LINEAR)
    )


def binarise(img: np.ndarray, params: SegmentationParams) -> tuple[np.ndarray, np.ndarray]:
    """Mask of bright pixels (uint8 0/255) and the background it was measured against."""
    bg = background(img, params)
    level = cv2.add(bg, np.full_like(bg, params.contrast))
    return np.asarray(cv2.compare(img, level, cv2.CMP_GT)), bg


class Background:
    """A frame's full-resolution background on any rectangle: from the whole-frame upsample
    (``full``), or for the rectangle alone from the low-resolution estimate.

    The upsample by exactly ``scale`` of a crop of the estimate has the whole frame's values
    wherever a pixel's source coordinate falls between two of the crop's pixels: the same
    source pixels and weights (the coordinate moves by a whole number of pixels with the
    crop). That is all but the outer half scale of the crop, where it would fall outside
    and is clamped instead (unless the crop reaches the frame's edge, as the whole does).
    """

    def __init__(self, small: np.ndarray, scale: int, full: np.ndarray | None = None) -> None:
        self.small, self.scale, self.full = small, scale, full

    def upsample(self, x0: int, y0: int, x1: int, y1: int) -> tuple[int, int, np.ndarray]:
        """An upsampled crop (its top-left corner in the frame, and it) with the whole
        frame's background over columns x0 … x1 - 1 and rows y0 … y1 - 1."""
        if self.full is not None:
            return x0, y0, self.full[y0:y1, x0:x1]
        s, half = self.scale, self.scale // 2
        sh, sw = self.small.shape
        cx0, cy0 = max(0, (x0 - half) // s), max(0, (y0 - half) // s)
        cx1, cy1 = min(sw, -(-(x1 + half) // s)), min(sh, -(-(y1 + half) // s))
        up = cv2.resize(
            self.small[cy0:cy1, cx0:cx1],
            ((cx1 - cx0) * s, (cy1 - cy0) * s),
            interpolation=cv2.INTER_LINEAR,
        )
        return cx0 * s, cy0 * s, np.asarray(up)

    def region(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Background (uint8) over columns x0 … x1 - 1 and rows y0 … y1 - 1."""
        ox, oy, up = self.upsample(x0, y0, x1, y1)
        return up[y0 - oy : y1 - oy, x0 - ox : x1 - ox]


@functools.cache
def crops_exact(h: int, w: int, s: int) -> bool:
    """Whether this OpenCV upsamples crops of an (h / s) × (w / s) image by s to the whole's
    values, as ``Background.region`` needs (its fixed-point bilinear arithmetic the same at
    every position of a row; checked once per size)."""
    rng = np.random.default_rng(h * 7919 + w * 31 + s)
    small = rng.integers(0, 256, (h // s, w // s), dtype=np.uint8)
    full = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    bg = Background(small, s)
    boxes = [(0, 0, w, h), (0, 0, 1, 1), (w - 1, h - 1, w, h), (0, h - s, w, h)]
    for _ in range(32):
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        x1 = int(rng.integers(x0 + 1, min(w, x0 + 40 * s) + 1))
        y1 = int(rng.integers(y0 + 1, min(h, y0 + 40 * s) + 1))
        boxes.append((x0, y0, x1, y1))
    return all(np.array_equal(bg.region(*b), full[b[1] : b[3], b[0] : b[2]]) for b in boxes)


# -- segmentation -------------------------------------------------------------------------------


Window = tuple[tuple[int, int, int, int], int, int, np.ndarray]
"""Contrast over the background, 0 below it (uint8), kept round a box: the rectangle
(x0, y0, x1, y1) where it holds, the array's top-left corner in the frame, the array."""


class Segmentation:
    """The blobs of one frame, and what measuring them further reads: each blob's pixels and
    the frame's contrast over its background, kept round the blobs (a few pixels beyond
    their boxes); elsewhere computed on demand from the frame, which must not change
    meanwhile. Nothing of the frame's size is kept."""

    def __init__(
        self,
        blobs: list[Blob],
        image: np.ndarray,
        bg: Background,
        weights: dict[int, np.ndarray],
        windows: list[Window],
    ) -> None:
        self.blobs = blobs
        self.image = image
        self._bg = bg
        self._weights = weights
        self._windows = windows

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self.image.shape[:2]
        return h, w

    def weights(self, blob: Blob) -> np.ndarray:
        """The blob's moment weights (uint8) over its bounding box: its saturated contrast
        on its own pixels (never 0 there), 0 elsewhere."""
        return self._weights[blob.label]

    def mask(self, blob: Blob) -> np.ndarray:
        """The blob's pixels (bool) over its bounding box."""
        return np.asarray(self._weights[blob.label] != 0)

    def contrast(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Grey level above the local background (float32, negative below it) over columns
        x0 … x1 - 1 and rows y0 … y1 - 1."""
        img = self.image[y0:y1, x0:x1]
        return np.asarray(cv2.subtract(img, self._bg.region(x0, y0, x1, y1), dtype=cv2.CV_32F))

    def above(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Grey level above the local background, 0 below it (uint8), over the rectangle."""
        for (u0, v0, u1, v1), ox, oy, win in self._windows:
            if u0 <= x0 and v0 <= y0 and x1 <= u1 and y1 <= v1:
                return win[y0 - oy : y1 - oy, x0 - ox : x1 - ox]
        img = self.image[y0:y1, x0:x1]
        return np.asarray(cv2.subtract(img, self._bg.region(x0, y0, x1, y1)))


def _weights(above: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """Moment weights: the contrast over the background on bright pixels (above ``contrast``),
    saturated (the interior weighs evenly whatever the light, while anti-aliased edge pixels
    keep the centroid sub-pixel); 0 elsewhere, so that they are also the mask."""
    _, bright = cv2.threshold(above, params.contrast, 0, cv2.THRESH_TOZERO)
    cv2.threshold(bright, 2 * params.contrast, 0, cv2.THRESH_TRUNC, dst=bright)
    return np.asarray(bright)


def _measure(area: int, weight: np.ndarray, x: int, y: int, label: int) -> Blob | None:
    """A component's blob from its weights over its bounding box at (x, y)."""
    h, w = weight.shape
    # uint8 weights: always an image to cv2.moments (a float32 array two columns wide would
    # be read as a list of points), with the sums of float32 ones (whole numbers, exact).
    m = cv2.moments(weight)
    m00 = m["m00"]
    if m00 <= 0:
        return None
    cu, cv = m["m10"] / m00, m["m01"] / m00
    mu20, mu02, mu11 = m["mu20"] / m00, m["mu02"] / m00, m["mu11"] / m00
    common = math.sqrt(max(0.0, ((mu20 - mu02) / 2) ** 2 + mu11**2))
    l1 = (mu20 + mu02) / 2 + common
    l2 = max((mu20 + mu02) / 2 - common, 1e-9)
    theta = 0.5 * float(np.arctan2(2 * mu11, mu20 - mu02))
    return Blob(
        area=float(area),
        centroid=(x + cu, y + cv),
        orientation=theta,
        length=math.sqrt(12 * l1),
        width=math.sqrt(12 * l2),
        bbox=(x, y, w, h),
        label=label,
    )


Found = tuple[tuple[int, int], Blob, np.ndarray]
"""A blob, its first pixel in raster order (row, column) and its weights."""


def _segmentation(
    img: np.ndarray, bg: Background, found: list[Found], windows: list[Window]
) -> Segmentation:
    # In the whole frame's findContours order: outer contours by their first pixel (where
    # the raster scan meets them, where they start), last first.
    found.sort(key=lambda f: f[0], reverse=True)
    blobs = [b for _, b, _ in found]
    return Segmentation(blobs, img, bg, {b.label: wt for _, b, wt in found}, windows)


def segment_whole_frame(img: np.ndarray, params: SegmentationParams | None = None) -> Segmentation:
    """``segment`` by thresholding and labelling the whole frame: the reference, and the
    path for frame sizes that are not a multiple of the background scale."""
    params = params or SegmentationParams()
    mask, full = binarise(img, params)
    above = np.asarray(cv2.subtract(img, full))
    weights = np.asarray(cv2.min(above, 2 * params.contrast))
    # Labels alone, and boxes from the components' outer contours: the statistics pass of
    # connectedComponentsWithStats walks every pixel, background included.
    _, labels = cv2.connectedComponents(mask, connectivity=8)
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    found: list[Found] = []
    for k, contour in enumerate(contours):
        if hierarchy[0][k][3] != -1:
            continue  # a hole's boundary, not a component's
        x, y, w, h = cv2.boundingRect(contour)
        cx, cy = int(contour[0, 0, 0]), int(contour[0, 0, 1])
        i = int(labels[cy, cx])
        roi_lab = labels[y : y + h, x : x + w] == i
        area = int(np.count_nonzero(roi_lab))
        if area < params.min_area:
            continue
        weight = weights[y : y + h, x : x + w] * roi_lab
        blob = _measure(area, weight, x, y, i)
        if blob is not None:
            found.append(((cy, cx), blob, weight))
    bg = Background(np.empty((0, 0), np.uint8), 1, full)
    h, w = img.shape
    return _segmentation(img, bg, found, [((0, 0, w, h), 0, 0, above)])


def candidate_boxes(
    tile_top: np.ndarray, small: np.ndarray, params: SegmentationParams
) -> list[list[int]]:
    """Disjoint boxes [x0, y0, x1, y1] (in tiles) that hold every component of the frame whole.

    ``tile_top`` is every tile's brightest pixel (``tile_stats``). A tile can hold a bright
    pixel only if that pixel exceeds the least threshold level of the 3 × 3 low-resolution
    pixels round the tile; it is kept if it reaches it (a grey level of margin). A
    component's pixels are 8-connected and lie in kept tiles, so its tiles are an 8-connected
    group: in the box of the group's outer contour on the tile grid, or of the group round
    it if it lies in a hole of one. Boxes that overlap, or are near (``MERGE_SLACK_PX``), are
    merged: then no box holds part of another's components (a component reaching past a
    box's edge would share a group with the box's tiles).
    """
    s = params.background_scale
    lo = cv2.erode(cv2.add(small, params.contrast), _AROUND)
    cand = cv2.compare(tile_top, lo, cv2.CMP_GE)
    contours, _ = cv2.findContours(cand, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    boxes = []
    for c in contours:
        x, y, w, h = cv2.boundingRect(c)
        boxes.append([x, y, x + w, y + h])
    if len(boxes) > MAX_BOXES:
        x, y, w, h = cv2.boundingRect(cand)
        return [[x, y, x + w, y + h]]
    slack = MERGE_SLACK_PX / (s * s)

    def area(b: list[int]) -> int:
        return (b[2] - b[0]) * (b[3] - b[1])

    changed = True
    while changed:  # passes until no two boxes merge (few: the boxes are few)
        changed = False
        out: list[list[int]] = []
        for b in boxes:
            for k, a in enumerate(out):
                u = [min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3])]
                overlap = a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
                if overlap or area(u) - area(a) - area(b) <= slack:
                    out[k] = u
                    changed = True
                    break
            else:
                out.append(b)
        boxes = out
    return boxes


def _disjoint(rects: Sequence[Sequence[int]]) -> bool:
    """Whether no two of the boxes (x, y, w, h) overlap."""
    for i, (x, y, w, h) in enumerate(rects):
        for u, v, ww, hh in rects[i + 1 :]:
            if x < u + ww and u < x + w and y < v + hh and v < y + h:
                return False
    return True


def _components(
    weights: np.ndarray, x0: int, y0: int, first_label: int, params: SegmentationParams
) -> tuple[list[Found], int]:
    """The blobs of a box's ``weights`` (at x0, y0 in the frame; 0 off the bright pixels)
    and the next free label."""
    contours, hierarchy = cv2.findContours(weights, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return [], first_label
    parents = hierarchy[0][:, 3].tolist()
    outer = [c for c, parent in zip(contours, parents, strict=True) if parent < 0]
    rects = [cv2.boundingRect(c) for c in outer]
    # A component has one outer contour. When the components' boxes do not overlap, each
    # box holds its component's pixels alone: no labelling needed.
    labels = None
    if len(rects) > 1 and (len(rects) > 8 or not _disjoint(rects)):
        labels = cv2.connectedComponents(weights, connectivity=8)[1]
    found: list[Found] = []
    for n, (contour, (x, y, w, h)) in enumerate(zip(outer, rects, strict=True)):
        cx, cy = int(contour[0, 0, 0]), int(contour[0, 0, 1])
        weight = weights[y : y + h, x : x + w]
        label = first_label + n
        if labels is not None:
            i = int(labels[cy, cx])
            weight = weight * (labels[y : y + h, x : x + w] == i)
            label = first_label + i - 1
        area = cv2.countNonZero(weight)
        if area < params.min_area:
            continue
        blob = _measure(area, weight, x0 + x, y0 + y, label)
        if blob is not None:
            found.append(((y0 + cy, x0 + cx), blob, weight))
    return found, first_label + len(outer)


def segment_boxes(
    img: np.ndarray, small: np.ndarray, boxes: list[list[int]], params: SegmentationParams
) -> Segmentation:
    """The blobs in ``boxes`` (``candidate_boxes``): the full-resolution background,
    threshold, components and moments there alone."""
    h, w = img.shape
    s = params.background_scale
    bg = Background(small, s)
    found: list[Found] = []
    windows: list[Window] = []
    label = 1
    for tx0, ty0, tx1, ty1 in boxes:
        x0, y0, x1, y1 = tx0 * s, ty0 * s, tx1 * s, ty1 * s
        # The contrast a little beyond the box too, where axis_length reads it.
        pad = (max(0, x0 - PAD), max(0, y0 - PAD), min(w, x1 + PAD), min(h, y1 + PAD))
        ox, oy, up = bg.upsample(*pad)
        uh, uw = up.shape
        # Contiguous operands: OpenCV's arithmetic on strided ones is several times slower.
        window = np.asarray(cv2.subtract(np.ascontiguousarray(img[oy : oy + uh, ox : ox + uw]), up))
        windows.append((pad, ox, oy, window))
        # img > background + contrast (saturated at 255) is img - background > contrast.
        weights = _weights(window[y0 - oy : y1 - oy, x0 - ox : x1 - ox], params)
        more, label = _components(weights, x0, y0, label, params)
        found += more
    return _segmentation(img, bg, found, windows)


def segment_tiled(img: np.ndarray, params: SegmentationParams | None = None) -> Segmentation:
    """``segment`` coarse to fine (the frame's size a multiple of the background scale, and
    ``crops_exact`` for it)."""
    params = params or SegmentationParams()
    sums, tops = tile_stats(img, params.background_scale)
    small = background_small(img, params, sums)
    return segment_boxes(img, small, candidate_boxes(tops, small, params), params)


def tiled(shape: tuple[int, ...], params: SegmentationParams) -> bool:
    """Whether ``segment`` goes coarse to fine on frames of this shape."""
    h, w = shape[:2]
    s = params.background_scale
    return s > 1 and h % s == 0 and w % s == 0 and params.contrast > 0 and crops_exact(h, w, s)


def segment(img: np.ndarray, params: SegmentationParams | None = None) -> Segmentation:
    """Connected bright components with their moments, in the order the whole frame's
    contours come in. Coarse to fine where the frame's size allows (``tiled``), else over
    the whole frame: the same blobs either way."""
    params = params or SegmentationParams()
    return (
        segment_tiled(img, params) if tiled(img.shape, params) else segment_whole_frame(img, params)
    )


# -- measures of one blob -----------------------------------------------------------------------


def extent_along(seg: Segmentation, blob: Blob, direction: np.ndarray) -> float:
    """Width of a blob along an image direction (pixels), from its thresholded pixels."""
    lo, hi = kernels.projection_range(seg.weights(blob), float(direction[0]), float(direction[1]))
    return float(hi - lo + 1.0) if blob.area > 0 else 0.0


def axis_length(seg: Segmentation, blob: Blob, bin_px: float = 0.5, pad: int = PAD) -> float:
    """Sub-pixel length of an oblong blob along its major axis: the distance between the
    half-height crossings of its contrast profile projected onto the axis.

    Moments of the thresholded blob overstate the length of a blurred stripe (the ramp at
    each end is cut by the threshold and over-weighted), by 2-4 % at our blur: enough to
    bias every scale that G_l sets. Half height is where a symmetric blur leaves an edge.
    """
    x, y, w, h = blob.bbox
    hh, ww = seg.shape
    x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(ww, x + w + pad), min(hh, y + h + pad)
    d0, d1 = np.cos(blob.orientation), np.sin(blob.orientation)  # as Blob.direction
    cu, cv = blob.centroid
    above = seg.above(x0, y0, x1, y1)
    own = seg.weights(blob)
    return float(
        kernels.axis_length(own, x - x0, y - y0, above, x0, y0, cu, cv, d0, d1, blob.length, bin_px)
    )
