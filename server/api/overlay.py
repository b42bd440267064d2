"""What the pipeline sees, drawn on a camera frame: blobs, the gripper, the object, the centre,
and the operator's chosen object, ringed twice.

Runs in a worker thread (feature extraction and drawing take milliseconds per frame).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from server.control.target import GATE_PX
from server.pipeline.features import FeatureParams, ImageFeatures, extract
from server.pipeline.segmentation import Blob

# BGR
BLOB = (160, 120, 40)
GRIPPER = (60, 220, 60)
OBJECT = (40, 120, 255)
CENTRE = (0, 220, 255)
CHOSEN = (255, 60, 255)

Chosen = list[float]
"""Where the chosen object is followed in this image (u, v)."""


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


def draw(image: np.ndarray, features: ImageFeatures, chosen: bool = False) -> np.ndarray:
    """A colour copy of the grey ``image`` with ``features`` drawn on it; ``chosen``: the
    object is the operator's choice (ringed twice, labelled)."""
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
        if chosen:
            cv2.circle(out, c, radius + 6, CHOSEN, 2, cv2.LINE_AA)
            cv2.putText(out, "target", (c[0] + radius + 8, c[1] - radius - 4),
                        cv2.FONT_HERSHEY_SIMPLEX, 0.5, CHOSEN, 1, cv2.LINE_AA)  # fmt: skip
    h, w = image.shape[:2]
    cv2.drawMarker(out, (w // 2, h // 2), CENTRE, cv2.MARKER_CROSS, 24, 1)
    return out


def overlay(
    image: np.ndarray, params: FeatureParams | None = None, chosen: Chosen | None = None
) -> np.ndarray:
    features = extract(image, params)
    if chosen is None:
        return draw(image, features)
    # The candidate nearest where the choice is followed (read only: the loops follow it).
    near = [c for c in features.candidates
            if math.hypot(c.o[0] - chosen[0], c.o[1] - chosen[1]) < GATE_PX]  # fmt: skip
    obj = min(near, key=lambda c: math.hypot(c.o[0] - chosen[0], c.o[1] - chosen[1]), default=None)
    return draw(image, dataclasses.replace(features, obj=obj), chosen=obj is not None)
