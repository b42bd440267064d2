"""Binarisation and blob measurement.

The paper's image processor binarised the frames; we get grey levels under uneven light, so
the threshold is relative to a local background estimate: a min-filtered, blurred
low-resolution copy of the frame (bright blobs are small, so the minimum filter removes
them and keeps the lighting).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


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


def background(img: np.ndarray, p: SegmentationParams) -> np.ndarray:
    h, w = img.shape
    s = p.background_scale
    small = cv2.resize(img, (w // s, h // s), interpolation=cv2.INTER_AREA)
    small = cv2.erode(small, np.ones((7, 7), np.uint8))
    small = cv2.blur(small, (5, 5))
    return np.asarray(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR))


def binarise(img: np.ndarray, p: SegmentationParams) -> tuple[np.ndarray, np.ndarray]:
    """Mask of bright pixels (uint8 0/255) and the background it was measured against."""
    bg = background(img, p)
    level = cv2.add(bg, np.full_like(bg, p.contrast))
    return np.asarray(cv2.compare(img, level, cv2.CMP_GT)), bg


@dataclass(frozen=True)
class Segmentation:
    blobs: list[Blob]
    labels: np.ndarray
    """Component label per pixel (0: background)."""
    contrast: np.ndarray
    """Grey level above the local background, per pixel (float32)."""


def segment(img: np.ndarray, p: SegmentationParams | None = None) -> Segmentation:
    """Connected bright components with their moments."""
    p = p or SegmentationParams()
    mask, bg = binarise(img, p)
    contrast_img = cv2.subtract(img, bg, dtype=cv2.CV_32F)
    # Labels alone, and boxes from the components' outer contours: the statistics pass of
    # connectedComponentsWithStats walks every pixel, background included, and was half of
    # the whole per-image cost (graspd bench).
    _, labels = cv2.connectedComponents(mask, connectivity=8)
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    out: list[Blob] = []
    for k, contour in enumerate(contours):
        if hierarchy[0][k][3] != -1:
            continue  # a hole's boundary, not a component's
        x, y, w, h = cv2.boundingRect(contour)
        i = int(labels[contour[0, 0, 1], contour[0, 0, 0]])
        roi_lab = labels[y : y + h, x : x + w] == i
        area = int(np.count_nonzero(roi_lab))
        if area < p.min_area:
            continue
        # Contrast over the background, saturated: the interior weighs evenly whatever the
        # light, while anti-aliased edge pixels keep the centroid sub-pixel.
        weight = np.clip(contrast_img[y : y + h, x : x + w], 0, 2 * p.contrast) * roi_lab
        m = cv2.moments(weight)
        if m["m00"] <= 0:
            continue
        cu, cv = m["m10"] / m["m00"], m["m01"] / m["m00"]
        mu20, mu02, mu11 = m["mu20"] / m["m00"], m["mu02"] / m["m00"], m["mu11"] / m["m00"]
        common = np.sqrt(max(0.0, ((mu20 - mu02) / 2) ** 2 + mu11**2))
        l1 = (mu20 + mu02) / 2 + common
        l2 = max((mu20 + mu02) / 2 - common, 1e-9)
        theta = 0.5 * np.arctan2(2 * mu11, mu20 - mu02)
        out.append(
            Blob(
                area=float(area),
                centroid=(x + cu, y + cv),
                orientation=float(theta),
                length=float(np.sqrt(12 * l1)),
                width=float(np.sqrt(12 * l2)),
                bbox=(x, y, w, h),
                label=i,
            )
        )
    return Segmentation(out, labels, contrast_img)


def extent_along(seg: Segmentation, blob: Blob, direction: np.ndarray) -> float:
    """Width of a blob along an image direction (pixels), from its thresholded pixels."""
    x, y, w, h = blob.bbox
    ys, xs = np.nonzero(seg.labels[y : y + h, x : x + w] == blob.label)
    proj = xs * direction[0] + ys * direction[1]
    return float(proj.max() - proj.min() + 1.0) if len(xs) else 0.0


def axis_length(seg: Segmentation, blob: Blob, bin_px: float = 0.5, pad: int = 3) -> float:
    """Sub-pixel length of an oblong blob along its major axis: the distance between the
    half-height crossings of its contrast profile projected onto the axis.

    Moments of the thresholded blob overstate the length of a blurred stripe (the ramp at
    each end is cut by the threshold and over-weighted), by 2-4 % at our blur: enough to
    bias every scale that G_l sets. Half height is where a symmetric blur leaves an edge.
    """
    x, y, w, h = blob.bbox
    hh, ww = seg.labels.shape
    x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(ww, x + w + pad), min(hh, y + h + pad)
    near = cv2.dilate((seg.labels[y0:y1, x0:x1] == blob.label).astype(np.uint8), np.ones((5, 5)))
    ys, xs = np.nonzero(near)
    c = np.clip(seg.contrast[y0:y1, x0:x1][ys, xs], 0, None)
    d = blob.direction
    along = (xs + x0 - blob.centroid[0]) * d[0] + (ys + y0 - blob.centroid[1]) * d[1]
    edges = np.arange(along.min() - bin_px, along.max() + 2 * bin_px, bin_px)
    profile, _ = np.histogram(along, edges, weights=c)
    centres = (edges[:-1] + edges[1:]) / 2
    core = np.abs(centres) < blob.length / 4
    if not core.any():
        return blob.length
    half = 0.5 * float(np.median(profile[core]))
    above = np.nonzero(profile >= half)[0]
    lo, hi = int(above[0]), int(above[-1])

    def crossing(i_out: int, i_in: int) -> float:
        a, b = profile[i_out], profile[i_in]
        t = (half - a) / (b - a) if b != a else 0.5
        return float(centres[i_out] + t * (centres[i_in] - centres[i_out]))

    left = crossing(lo - 1, lo) if lo > 0 else float(centres[lo])
    right = crossing(hi + 1, hi) if hi + 1 < len(profile) else float(centres[hi])
    return right - left
