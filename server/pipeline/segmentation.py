"""Binarisation and blob measurement.

The paper's image processor binarised the frames; we get grey levels under uneven light, so
the threshold is relative to a local background estimate: a min-filtered, blurred
low-resolution copy of the frame (bright blobs are small, so the minimum filter removes
them and keeps the lighting), upsampled to the frame. Then the components of the bright
pixels, each measured by its moments weighted by its contrast over the background.

Coarse to fine, because full-resolution passes over the whole frame are what costs (under
load each is a few hundred microseconds): the upsampled background over a tile is at least
the least of the 3 × 3 low-resolution values round it, so a tile whose brightest pixel is
not above that plus the contrast holds no bright pixel. Only boxes round the other tiles
(a few per cent of a frame) are upsampled, thresholded and labelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_ERODE = np.ones((7, 7), np.uint8)
_AROUND = np.ones((3, 3), np.uint8)
_NEAR = np.ones((5, 5), np.uint8)
PAD = 3
"""Pixels around a blob's box that ``axis_length`` reads by default."""
MAX_BOXES = 32
"""More separate boxes of candidate tiles than this: one box round them all."""
MERGE_SLACK_PX = 65536
"""Two boxes are measured as one when their union adds at most this many pixels."""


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


# -- the background and the threshold -----------------------------------------------------------


def tile_stats(img: np.ndarray, s: int) -> tuple[np.ndarray, np.ndarray]:
    """The mean (rounded) and the brightest pixel of every s × s tile (uint8; the frame's
    size a multiple of s, s at most 16): down the rows of each band of s, then across."""
    h, w = img.shape
    band = img.reshape(h // s, s, w)
    top, total = band[:, 0].copy(), band[:, 0].astype(np.uint16)
    for k in range(1, s):
        np.maximum(top, band[:, k], out=top)
        np.add(total, band[:, k], out=total)
    tops, sums = top[:, 0::s].copy(), total[:, 0::s].copy()
    for k in range(1, s):
        np.maximum(tops, top[:, k::s], out=tops)
        np.add(sums, total[:, k::s], out=sums)
    return np.asarray(cv2.convertScaleAbs(sums, alpha=1.0 / (s * s))), tops


def from_mean(mean: np.ndarray) -> np.ndarray:
    """The background estimate from the low-resolution mean (``tile_stats``)."""
    return np.asarray(cv2.blur(cv2.erode(mean, _ERODE), (5, 5)))


def background_small(img: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """The background estimate at 1 / ``background_scale`` of the frame's size."""
    h, w = img.shape
    s = params.background_scale
    return from_mean(
        cv2.resize(img, (max(1, w // s), max(1, h // s)), interpolation=cv2.INTER_AREA)
    )


def background(img: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """The background estimate over the whole frame (``background_small`` upsampled)."""
    h, w = img.shape
    return np.asarray(
        cv2.resize(background_small(img, params), (w, h), interpolation=cv2.INTER_LINEAR)
    )


def upsample(small: np.ndarray, s: int, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    """The whole frame's upsample of ``small`` by s over columns x0 … x1 - 1 and rows
    y0 … y1 - 1, from a crop one low-resolution pixel wider than the rectangle all round:
    each pixel then has the same four source pixels as in the whole (the crop's own edge
    clamping falls outside the rectangle, except where the frame ends too)."""
    sh, sw = small.shape
    cx0, cy0 = max(0, x0 // s - 1), max(0, y0 // s - 1)
    cx1, cy1 = min(sw, -(-x1 // s) + 1), min(sh, -(-y1 // s) + 1)
    crop = small[cy0:cy1, cx0:cx1]
    up = cv2.resize(crop, ((cx1 - cx0) * s, (cy1 - cy0) * s), interpolation=cv2.INTER_LINEAR)
    return np.asarray(up[y0 - cy0 * s : y1 - cy0 * s, x0 - cx0 * s : x1 - cx0 * s])


def binarise(img: np.ndarray, params: SegmentationParams) -> tuple[np.ndarray, np.ndarray]:
    """Mask of bright pixels (uint8 0/255) and the background it was measured against."""
    bg = background(img, params)
    level = cv2.add(bg, np.full_like(bg, params.contrast))
    return np.asarray(cv2.compare(img, level, cv2.CMP_GT)), bg


def contrast_weights(img: np.ndarray, bg: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """The moment weights: the grey level above the background on bright pixels (above
    ``contrast``), saturated at twice it (the interior weighs evenly whatever the light,
    while anti-aliased edge pixels keep the centroid sub-pixel), 0 elsewhere, so that the
    weights are also the mask."""
    weights = np.asarray(cv2.subtract(img, bg))
    cv2.threshold(weights, params.contrast, 0, cv2.THRESH_TOZERO, dst=weights)
    cv2.min(weights, 2 * params.contrast, dst=weights)
    return weights


def _area(b: tuple[int, int, int, int]) -> int:
    return (b[2] - b[0]) * (b[3] - b[1])


def candidate_boxes(
    tops: np.ndarray, small: np.ndarray, params: SegmentationParams
) -> list[tuple[int, int, int, int]]:
    """Disjoint boxes (x0, y0, x1, y1, in tiles) that hold every component whole.

    A component's pixels are 8-connected and lie in tiles that can hold a bright pixel, so
    its tiles are an 8-connected group, inside the box of the group's outer contour (or of
    the group round it, if it lies in a hole of one). Boxes that overlap are merged, so no
    component reaches from one box into another; so are boxes whose union adds at most
    ``MERGE_SLACK_PX`` pixels: a box costs a dozen OpenCV calls whatever its size.
    """
    slack = MERGE_SLACK_PX // params.background_scale**2
    # The least threshold level round each tile (255 where none can be exceeded).
    # A tile passes if its brightest pixel reaches it: GE, a grey level of margin.
    least = cv2.erode(cv2.add(small, params.contrast), _AROUND)
    cand = cv2.compare(tops, least, cv2.CMP_GE)
    contours, _ = cv2.findContours(cand, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    rects = [cv2.boundingRect(c) for c in contours]
    if len(rects) > MAX_BOXES:  # a noisy frame: one box round them all
        rects = [cv2.boundingRect(cand)]
    boxes = [(x, y, x + w, y + h) for x, y, w, h in rects]
    merged = True
    while merged:  # passes until no two overlap (few: the boxes are few)
        merged, out = False, list[tuple[int, int, int, int]]()
        for b in boxes:
            for k, a in enumerate(out):
                u = (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))
                overlap = a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]
                if overlap or _area(u) - _area(a) - _area(b) <= slack:
                    out[k], merged = u, True
                    break
            else:
                out.append(b)
        boxes = out
    return boxes


# -- segmentation -------------------------------------------------------------------------------


class Segmentation:
    """The blobs of one frame with their weights, and what measuring them further reads:
    the frame and its background estimate (the frame must not change meanwhile)."""

    def __init__(
        self,
        blobs: list[Blob],
        image: np.ndarray,
        weights: dict[int, np.ndarray],
        small: np.ndarray,
        scale: int,
        full: np.ndarray | None = None,
    ) -> None:
        self.blobs = blobs
        self.image = image
        self._weights = weights
        self._small, self._scale, self._full = small, scale, full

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

    def background(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """The full-resolution background (uint8) over columns x0 … x1 - 1, rows y0 … y1 - 1."""
        if self._full is not None:
            return self._full[y0:y1, x0:x1]
        return upsample(self._small, self._scale, x0, y0, x1, y1)

    def above(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Grey level above the local background, 0 below it (uint8), over the rectangle."""
        img = self.image[y0:y1, x0:x1]
        return np.asarray(cv2.subtract(img, self.background(x0, y0, x1, y1)))


def _measure(area: int, weight: np.ndarray, x: int, y: int, label: int) -> Blob | None:
    """A component's blob from its weights over its bounding box at (x, y)."""
    h, w = weight.shape
    m = cv2.moments(weight)  # uint8: always an image (never read as a list of points)
    m00 = m["m00"]
    if m00 <= 0:
        return None
    mu20, mu02, mu11 = m["mu20"] / m00, m["mu02"] / m00, m["mu11"] / m00
    common = math.sqrt(max(0.0, ((mu20 - mu02) / 2) ** 2 + mu11**2))
    l1 = (mu20 + mu02) / 2 + common
    l2 = max((mu20 + mu02) / 2 - common, 1e-9)
    return Blob(
        area=float(area),
        centroid=(x + m["m10"] / m00, y + m["m01"] / m00),
        orientation=0.5 * math.atan2(2 * mu11, mu20 - mu02),
        length=math.sqrt(12 * l1),
        width=math.sqrt(12 * l2),
        bbox=(x, y, w, h),
        label=label,
    )


def components(
    weights: np.ndarray, params: SegmentationParams, x0: int = 0, y0: int = 0, label: int = 0
) -> dict[Blob, np.ndarray]:
    """The 8-connected components of the nonzero ``weights`` (whose top-left pixel is
    (x0, y0) in the frame) of at least ``min_area`` pixels: each blob and its weights over
    its bounding box, numbered from ``label``."""
    # Outer contours give the components' boxes without a labelling pass (OpenCV's
    # connectedComponentsWithStats is several times slower than all of this); in RETR_CCOMP
    # every component's outer boundary is at the top level, islands in holes too.
    contours, hierarchy = cv2.findContours(weights, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    outer = [c for k, c in enumerate(contours) if hierarchy[0][k][3] < 0]
    rects = [cv2.boundingRect(c) for c in outer]
    found: dict[Blob, np.ndarray] = {}
    for n, (contour, (x, y, w, h)) in enumerate(zip(outer, rects, strict=True)):
        if w * h < params.min_area:
            continue  # too few pixels whatever it holds (noise: most contours)
        weight = weights[y : y + h, x : x + w]
        # Another component reaching into the box: keep the pixels connected to the contour.
        others = (r for k, r in enumerate(rects) if k != n)
        if any(u < x + w and x < u + uw and v < y + h and y < v + vh for u, v, uw, vh in others):
            count, labels = cv2.connectedComponents(weight, connectivity=8)
            if count > 2:
                cx, cy = contour[0, 0]
                weight = weight * (labels == labels[cy - y, cx - x])
        area = cv2.countNonZero(weight)
        if area < params.min_area:
            continue
        blob = _measure(area, weight, x0 + x, y0 + y, label + n)
        if blob is not None:
            found[blob] = weight
    return found


def segment_whole(img: np.ndarray, params: SegmentationParams) -> Segmentation:
    """``segment`` over the whole frame: the background upsampled, thresholded, labelled."""
    bg = background(img, params)
    found = components(contrast_weights(img, bg, params), params)
    by_label = {b.label: wt for b, wt in found.items()}
    return Segmentation(list(found), img, by_label, bg, 1, full=bg)


def segment_tiled(img: np.ndarray, params: SegmentationParams) -> Segmentation:
    """``segment`` coarse to fine (the frame's size a multiple of the background scale)."""
    s = params.background_scale
    mean, tops = tile_stats(img, s)
    small = from_mean(mean)
    found: dict[Blob, np.ndarray] = {}
    for n, (tx0, ty0, tx1, ty1) in enumerate(candidate_boxes(tops, small, params)):
        x0, y0, x1, y1 = tx0 * s, ty0 * s, tx1 * s, ty1 * s
        bg = upsample(small, s, x0, y0, x1, y1)
        box = contrast_weights(img[y0:y1, x0:x1], bg, params)
        found.update(components(box, params, x0, y0, n << 16))  # labels unique
    by_label = {b.label: wt for b, wt in found.items()}
    return Segmentation(list(found), img, by_label, small, s)


def segment(img: np.ndarray, params: SegmentationParams | None = None) -> Segmentation:
    """Connected bright components of a grey frame, with their moments: coarse to fine
    where the frame's size is a multiple of the background scale, else over the whole."""
    params = params or SegmentationParams()
    h, w = img.shape
    s = params.background_scale
    if h % s or w % s or not 1 < s <= 16:
        return segment_whole(img, params)
    return segment_tiled(img, params)


# -- measures of one blob -----------------------------------------------------------------------


def extent_along(seg: Segmentation, blob: Blob, direction: np.ndarray) -> float:
    """Width of a blob along an image direction (pixels), from its thresholded pixels."""
    ys, xs = np.nonzero(seg.weights(blob))
    if len(xs) == 0:
        return 0.0
    proj = xs * float(direction[0]) + ys * float(direction[1])
    return float(proj.max() - proj.min() + 1.0)


def axis_length(seg: Segmentation, blob: Blob, bin_px: float = 1.0, pad: int = PAD) -> float:
    """Sub-pixel length of an oblong blob along its major axis: the distance between the
    half-height crossings of its contrast profile projected onto the axis.

    Moments of the thresholded blob overstate the length of a blurred stripe (the ramp at
    each end is cut by the threshold and over-weighted), by 2-4 % at our blur: enough to
    bias every scale that G_l sets. Half height is where a symmetric blur leaves an edge.

    Bins of a whole pixel: on a stripe near the image axes the pixels project to about whole
    numbers along it, so half-pixel bins alternate full and empty, the core's median halves
    and the crossings move out (by up to 9 % of the length against the renderer's truth).
    """
    x, y, w, h = blob.bbox
    hh, ww = seg.shape
    x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(ww, x + w + pad), min(hh, y + h + pad)
    own = np.zeros((y1 - y0, x1 - x0), np.uint8)
    own[y - y0 : y - y0 + h, x - x0 : x - x0 + w] = seg.weights(blob)
    # The blob and the pixels 2 px round it (the ramps the threshold cut), over the box.
    grey = np.where(cv2.dilate(own, _NEAR), seg.above(x0, y0, x1, y1), 0)
    cu, cv = blob.centroid
    along = np.add.outer(
        (np.arange(y0, y1) - cv) * math.sin(blob.orientation),
        (np.arange(x0, x1) - cu) * math.cos(blob.orientation),
    )
    start = float(along.min()) - bin_px  # an empty bin before the profile, and one after
    bins = ((along - start) / bin_px).astype(np.intp).ravel()
    profile = np.bincount(bins, weights=grey.ravel(), minlength=int(bins.max()) + 2)
    centres = start + (np.arange(len(profile)) + 0.5) * bin_px
    core = np.sort(profile[np.abs(centres) < blob.length / 4])
    m = len(core)
    half = 0.25 * float(core[(m - 1) // 2] + core[m // 2]) if m else 0.0  # half the median
    if half <= 0:
        return blob.length  # no core to measure against
    bright = np.nonzero(profile >= half)[0]
    first, last = int(bright[0]), int(bright[-1])

    def crossing(i_out: int, i_in: int) -> float:
        a, b = profile[i_out], profile[i_in]
        t = (half - a) / (b - a) if b != a else 0.5
        return float(centres[i_out] + t * (centres[i_in] - centres[i_out]))

    return crossing(last + 1, last) - crossing(first - 1, first)
