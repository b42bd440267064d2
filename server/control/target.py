"""The operator's choice of object, kept frame to frame in both images.

Where several candidates are seen, the operator clicks one in either image. Its match in
the other image comes from what the verged heads measure without calibration: both optical
axes pass through the point they fixate (at each image's centre), so an object near it is
seen at about the same angular offset from the centre in both images (the offset in pixels
over each head's learnt pixels-per-radian gain). The choice is then tracked: each new
frame's candidate nearest to where the chosen one was (moved by what the head did since),
never the default rule's smallest blob.

Pure: no I/O; the loops hand it features and head moves.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from server.pipeline.features import ImageFeatures, ObjectFeatures

SIDES = ("left", "right")
PICK_RADIUS_PX = 40.0
"""A click this far from a candidate's centre (beyond its own size) picks nothing."""
MATCH_TOLERANCE_PX = (30.0, 60.0)
"""How far (columns, rows) a candidate may sit from where the layout's shift carries its
match: rows looser, since a row of objects along the baseline is seen at a different slope
from each side."""
GATE_PX = 45.0
"""A tracked object is looked for this far from where it was expected."""


class NoCandidate(ValueError):
    """Nothing that could be the object near the click (or in the other image)."""


def other(side: str) -> str:
    return "right" if side == "left" else "left"


def pick(feats: ImageFeatures, uv: tuple[float, float]) -> ObjectFeatures:
    """The candidate under (or nearest to) a click; NoCandidate if none is near it."""
    best, best_d = None, math.inf
    for c in feats.candidates:
        radius = math.sqrt(c.area / math.pi)
        d = math.hypot(float(c.o[0]) - uv[0], float(c.o[1]) - uv[1]) - radius
        if d < best_d:
            best, best_d = c, d
    if best is None or best_d > PICK_RADIUS_PX:
        near = ", ".join(f"({c.o[0]:.0f}, {c.o[1]:.0f})" for c in feats.candidates)
        raise NoCandidate(
            f"no object within {PICK_RADIUS_PX:.0f} px of ({uv[0]:.0f}, {uv[1]:.0f})"
            + (f"; candidates at {near}" if near else "; no candidate is seen")
        )
    return best


def match(
    chosen: ObjectFeatures,
    chosen_feats: ImageFeatures,
    feats: ImageFeatures,
    centre: tuple[tuple[float, float], tuple[float, float]],
    gains: tuple[tuple[float, float], tuple[float, float]],
) -> ObjectFeatures:
    """The other image's candidate that corresponds to the chosen one.

    Objects on a table at about the depth the heads look at keep their layout from one
    image to the other, shifted by where each head happens to look (each may fixate a
    different object): the shift is the one, among the candidate pairs', that carries the
    most of one image's candidates onto the other's; the chosen one's match is where that
    shift carries it. Offsets are angles (pixels from the centre over each head's learnt
    pixels-per-radian), so two heads with different lenses still compare.

    ``centre`` and ``gains`` are (chosen image's, other image's)."""
    if not feats.candidates:
        raise NoCandidate("the other image shows no candidate object")

    def angles(cands: tuple[ObjectFeatures, ...], k: int) -> np.ndarray:
        c, g = np.asarray(centre[k], float), np.asarray(gains[k], float)
        return np.array([(x.o - c) / g for x in cands]).reshape(-1, 2)

    mine = angles(chosen_feats.candidates or (chosen,), 0)
    theirs = angles(feats.candidates, 1)
    tol = np.asarray(MATCH_TOLERANCE_PX) / np.abs(np.asarray(gains[1], float))
    best: tuple[int, float, np.ndarray] | None = None
    for a in mine:
        for b in theirs:
            shift = b - a
            off = np.abs(mine[:, None, :] + shift - theirs[None]) / tol
            gaps = np.min(np.max(off, axis=2), axis=1)
            near = gaps <= 1.0
            score = (int(near.sum()), -float(gaps[near].sum()))
            if best is None or score > best[:2]:
                best = (*score, shift)
    assert best is not None
    here = angles((chosen,), 0)[0] + best[2]
    k = int(np.argmin(np.max(np.abs(theirs - here) / tol, axis=1)))
    return feats.candidates[k]


@dataclass
class TargetTrack:
    """Where the chosen object is expected in each image; empty until the operator chooses."""

    uv: dict[str, np.ndarray] = field(default_factory=dict)
    chosen_at: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Where it was when chosen (for the API's answer and the overlay)."""

    @property
    def active(self) -> bool:
        return bool(self.uv)

    def choose(self, uv: dict[str, np.ndarray]) -> None:
        self.uv = {s: np.asarray(p, float).copy() for s, p in uv.items()}
        self.chosen_at = {s: (float(p[0]), float(p[1])) for s, p in self.uv.items()}

    def clear(self) -> None:
        self.uv.clear()
        self.chosen_at.clear()

    def follow(self, side: str, feats: ImageFeatures) -> ImageFeatures:
        """``feats`` with the tracked candidate as the object (None if it is not near where
        it was expected); unchanged when nothing is chosen."""
        expected = self.uv.get(side)
        if expected is None:
            return feats
        best, best_d = None, GATE_PX
        for c in feats.candidates:
            d = math.hypot(float(c.o[0] - expected[0]), float(c.o[1] - expected[1]))
            if d < best_d:
                best, best_d = c, d
        if best is not None:
            self.uv[side] = best.o.copy()
        width = None if best is None else best.width_px
        return dataclasses.replace(feats, obj=best, object_width_px=width)

    def head_moved(self, side: str, image_motion_px: tuple[float, float]) -> None:
        """The head turned: the object's image moves by about ``image_motion_px``."""
        if side in self.uv:
            self.uv[side] = self.uv[side] + np.asarray(image_motion_px, float)

    def as_dict(self) -> dict[str, list[float] | None]:
        return {s: (None if s not in self.uv else [float(v) for v in self.uv[s]]) for s in SIDES}
