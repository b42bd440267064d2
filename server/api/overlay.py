"""What the pipeline sees, drawn on a camera frame: blobs, the gripper, the object, the centre.

Runs in a worker thread (feature extraction and drawing take milliseconds per frame).
"""

from __future__ import annotations

import cv2
import numpy as np

from server.pipeline.features import FeatureParams, ImageFeatures, extract
from server.pipeline.segmentation import Blob

# BGR
BLOB = (160, 120, 40)
GRIPPER = (60, 220, 60)
OBJECT = (40, 120, 255)
CENTRE = (0, 220, 255)


def stripe_ends(blob: Blob, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = np.array(blob.centroid)
    half = direction * blob.length / 2
    return c - half, c + half


def parallelogram(a: Blob, b: Blob) -> np.ndarray:
    """The four corners the two stripes frame, in order round the figure."""
    d = a.direction
    db = b.direction if float(b.direction @ d) >= 0 else -b.direction
    a0, a1 = stripe_ends(a, d)
    b0, b1 = stripe_ends(b, db)
    return np.array([a0, a1, b1, b0])


def draw(image: np.ndarray, features: ImageFeatures) -> np.ndarray:
    """A colour copy of the grey ``image`` with ``features`` drawn on it."""
    out = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    for blob in features.blobs:
        x, y, w, h = blob.bbox
        cv2.rectangle(out, (x, y), (x + w, y + h), BLOB, 1)
    g = features.gripper
    if g is not None:
        corners = np.round(parallelogram(*g.stripes)).astype(np.int32)
        cv2.polylines(out, [corners.reshape(-1, 1, 2)], True, GRIPPER, 2, cv2.LINE_AA)
        p = (round(float(g.p[0])), round(float(g.p[1])))
        cv2.drawMarker(out, p, GRIPPER, cv2.MARKER_CROSS, 14, 2)
    o = features.obj
    if o is not None:
        c = (round(float(o.o[0])), round(float(o.o[1])))
        radius = max(4, round(float(np.sqrt(o.area / np.pi))))
        cv2.circle(out, c, radius, OBJECT, 2, cv2.LINE_AA)
        cv2.drawMarker(out, c, OBJECT, cv2.MARKER_TILTED_CROSS, 10, 1)
    h, w = image.shape[:2]
    cv2.drawMarker(out, (w // 2, h // 2), CENTRE, cv2.MARKER_CROSS, 24, 1)
    return out


def overlay(image: np.ndarray, params: FeatureParams | None = None) -> np.ndarray:
    return draw(image, extract(image, params))
