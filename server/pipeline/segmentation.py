"""Binarisation and blob measurement.

The paper's image processor binarised the frames; we get grey levels under uneven light, so
the threshold is relative to a local background estimate: a min-filtered, blurred
low-resolution copy of the frame (bright blobs are small, so the minimum filter removes
them and keeps the lighting), upsampled to the frame. Then the components of the bright
pixels, each measured by its moments weighted by its contrast over the background.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

_ERODE = np.ones((7, 7), np.uint8)
_NEAR = np.ones((5, 5), np.uint8)
PAD = 3
"""Pixels around a blob's box that ``axis_length`` reads by default."""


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


def background_small(img: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """The background estimate at 1 / ``background_scale`` of the frame's size."""
    h, w = img.shape
    s = params.background_scale
    small = cv2.resize(img, (max(1, w // s), max(1, h // s)), interpolation=cv2.INTER_AREA)
    return np.asarray(cv2.blur(cv2.erode(small, _ERODE), (5, 5)))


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


def contrast_weights(img: np.ndarray, bg: np.ndarray, params: SegmentationParams) -> np.ndarray:
    """The moment weights: the grey level above the background on bright pixels (above
    ``contrast``), saturated at twice it (the interior weighs evenly whatever the light,
    while anti-aliased edge pixels keep the centroid sub-pixel), 0 elsewhere, so that the
    weights are also the mask."""
    weights = np.asarray(cv2.subtract(img, bg))
    cv2.threshold(weights, params.contrast, 0, cv2.THRESH_TOZERO, dst=weights)
    cv2.min(weights, 2 * params.contrast, dst=weights)  # in place: a frame is 0.4 MB
    return weights


# -- segmentation -------------------------------------------------------------------------------


class Segmentation:
    """The blobs of one frame with their weights, and what measuring them further reads:
    the frame and its background (neither may change meanwhile)."""

    def __init__(
        self, blobs: list[Blob], image: np.ndarray, bg: np.ndarray, weights: dict[int, np.ndarray]
    ) -> None:
        self.blobs = blobs
        self.image = image
        self._bg = bg
        self._weights = weights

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

    def above(self, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """Grey level above the local background, 0 below it (uint8), over columns
        x0 … x1 - 1 and rows y0 … y1 - 1."""
        return np.asarray(cv2.subtract(self.image[y0:y1, x0:x1], self._bg[y0:y1, x0:x1]))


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


def components(weights: np.ndarray, params: SegmentationParams) -> dict[Blob, np.ndarray]:
    """The 8-connected components of the nonzero ``weights`` of at least ``min_area``
    pixels: each blob and its weights over its bounding box."""
    # Outer contours give the components' boxes without a labelling pass over the frame
    # (connectedComponentsWithStats is several times slower than the whole of this); in
    # RETR_CCOMP every component's outer boundary is at the top level, islands in holes too.
    contours, hierarchy = cv2.findContours(weights, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    found: dict[Blob, np.ndarray] = {}
    for n, contour in enumerate(contours):
        if hierarchy[0][n][3] >= 0:
            continue  # a hole's boundary
        x, y, w, h = cv2.boundingRect(contour)
        if w * h < params.min_area:
            continue  # too few pixels whatever it holds (noise: most contours)
        weight = weights[y : y + h, x : x + w]
        # Other components may reach into the box: keep the pixels connected to the contour.
        count, labels = cv2.connectedComponents(weight, connectivity=8)
        if count > 2:
            cx, cy = contour[0, 0]
            weight = weight * (labels == labels[cy - y, cx - x])
        area = cv2.countNonZero(weight)
        if area < params.min_area:
            continue
        blob = _measure(area, weight, x, y, n)
        if blob is not None:
            found[blob] = weight
    return found


def segment(img: np.ndarray, params: SegmentationParams | None = None) -> Segmentation:
    """Connected bright components of a grey frame, with their moments."""
    params = params or SegmentationParams()
    bg = background(img, params)
    found = components(contrast_weights(img, bg, params), params)
    return Segmentation(list(found), img, bg, {b.label: wt for b, wt in found.items()})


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
    # The blob and the pixels 2 px round it: the ramps the threshold cut.
    ys, xs = np.nonzero(cv2.dilate(own, _NEAR))
    grey = seg.above(x0, y0, x1, y1)[ys, xs]
    d0, d1 = math.cos(blob.orientation), math.sin(blob.orientation)
    along = (xs + (x0 - blob.centroid[0])) * d0 + (ys + (y0 - blob.centroid[1])) * d1
    start = float(along.min()) - bin_px  # an empty bin before the profile, and one after
    bins = ((along - start) / bin_px).astype(np.intp)
    profile = np.bincount(bins, weights=grey, minlength=int(bins.max()) + 2)
    centres = start + (np.arange(len(profile)) + 0.5) * bin_px
    core = np.abs(centres) < blob.length / 4
    half = 0.5 * float(np.median(profile[core])) if core.any() else 0.0
    if half <= 0:
        return blob.length  # no core to measure against
    bright = np.nonzero(profile >= half)[0]
    first, last = int(bright[0]), int(bright[-1])

    def crossing(i_out: int, i_in: int) -> float:
        a, b = profile[i_out], profile[i_in]
        t = (half - a) / (b - a) if b != a else 0.5
        return float(centres[i_out] + t * (centres[i_in] - centres[i_out]))

    return crossing(last + 1, last) - crossing(first - 1, first)
