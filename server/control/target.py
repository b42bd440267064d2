"""The operator's choice of object, kept frame to frame in both images.

Where several candidates are seen, the operator clicks one in either image. Its match in
the other image comes from what the verged heads measure without calibration: both optical
axes pass through the point they fixate (at each image's centre), so an object near it is
seen at about the same angular offset from the centre in both images (the offset in pixels
over each head's learnt pixels-per-radian gain). The choice is then tracked: each new
frame's candidate nearest to where the chosen one was (moved by what the head did since),
never the default rule's smallest blob. A grasp's acquisition chooses the same way when the
operator did not (``auto``), and its object is also known by its image area: what the two
heads fixate must be alike in area, and only a candidate of that size is ever it.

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


def correspond(
    chosen: ObjectFeatures,
    chosen_feats: ImageFeatures,
    feats: ImageFeatures,
    centre: tuple[tuple[float, float], tuple[float, float]],
    gains: tuple[tuple[float, float], tuple[float, float]],
) -> tuple[ObjectFeatures, float]:
    """The other image's candidate that corresponds to the chosen one, and how far it sits
    from where the layout carries the chosen one (1: at ``MATCH_TOLERANCE_PX``).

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
    gaps = np.max(np.abs(theirs - here) / tol, axis=1)
    k = int(np.argmin(gaps))
    return feats.candidates[k], float(gaps[k])


def match(
    chosen: ObjectFeatures,
    chosen_feats: ImageFeatures,
    feats: ImageFeatures,
    centre: tuple[tuple[float, float], tuple[float, float]],
    gains: tuple[tuple[float, float], tuple[float, float]],
) -> ObjectFeatures:
    """The other image's candidate that corresponds to the chosen one (``correspond``)."""
    return correspond(chosen, chosen_feats, feats, centre, gains)[0]


AREA_RATIO = 2.0
"""How much the same object's image area may differ between the two heads' cameras (of one
kind, the lenses' focal lengths within some ±10 %): by the square of its distances' ratio
and of the lenses', little else. A bright distractor is 2.5 times the object's area or
more (scenarios/README.md). Areas in pixels, not over the learnt gains: a gain learnt from
a move while the blob taken switched objects is off by up to 5 times."""


MAX_ELONGATION = 1.5
"""The object, a cylinder or a box seen from above and aside, is a compact blob (1.0-1.2 in
the simulated rig's views); a piece of a distractor cut by another object or the arm is
often oblong, and smaller than the whole."""


def compact(c: ObjectFeatures) -> bool:
    """Whether a candidate has the object's shape (not a fragment) for the acquisition."""
    return c.blob.elongation < MAX_ELONGATION


def alike(a: float, b: float) -> bool:
    """Whether two image areas may be one object's, seen by the two heads."""
    return 1 / AREA_RATIO <= a / b <= AREA_RATIO


@dataclass
class TargetTrack:
    """Where the chosen object is expected in each image; empty until the operator chooses."""

    uv: dict[str, np.ndarray] = field(default_factory=dict)
    chosen_at: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Where it was when chosen (for the API's answer and the overlay)."""
    auto: bool = False
    """Chosen by a grasp's acquisition, not by the operator: dropped when the grasp ends."""
    slack: dict[str, float] = field(default_factory=dict)
    """How far beyond ``GATE_PX`` it is looked for: half the image motion the heads' moves
    were predicted to make since it was last seen (the gains that predict it are learnt,
    and may be off)."""
    area: dict[str, float] = field(default_factory=dict)
    """Its image area when last seen: an acquisition's object not seen where expected (the
    stand moved, a head was bumped) is taken up again by its size."""

    @property
    def active(self) -> bool:
        return bool(self.uv)

    def choose(
        self,
        uv: dict[str, np.ndarray],
        auto: bool = False,
        areas: dict[str, float] | None = None,
    ) -> None:
        self.uv = {s: np.asarray(p, float).copy() for s, p in uv.items()}
        self.chosen_at = {s: (float(p[0]), float(p[1])) for s, p in self.uv.items()}
        self.auto = auto
        self.slack.clear()
        self.area = dict(areas or {})

    def clear(self) -> None:
        self.uv.clear()
        self.chosen_at.clear()
        self.slack.clear()
        self.area.clear()
        self.auto = False

    def follow(self, side: str, feats: ImageFeatures) -> ImageFeatures:
        """``feats`` with the tracked candidate as the object (None if it is not near where
        it was expected, nor, for an acquisition's choice, of its size anywhere: a whole
        view shifted keeps it, a gripper hiding it leaves only distractors, 2.5 times its
        size or more); unchanged when nothing is chosen."""
        expected = self.uv.get(side)
        if expected is None:
            return feats
        known = self.area.get(side) if self.auto else None
        # An acquisition's object is only ever one of its size (not a neighbour the gripper
        # left in view when it hid the object); the operator's is the one where it was.
        like = [c for c in feats.candidates if known is None or alike(c.area, known)]
        best, best_d = None, GATE_PX + self.slack.get(side, 0.0)
        for c in like:
            d = math.hypot(float(c.o[0] - expected[0]), float(c.o[1] - expected[1]))
            if d < best_d:
                best, best_d = c, d
        if best is None and known is not None:
            like = [c for c in like if compact(c)]
            best = min(
                like,
                key=lambda c: math.hypot(float(c.o[0] - expected[0]), float(c.o[1] - expected[1])),
                default=None,
            )
        if best is not None:
            self.uv[side] = best.o.copy()
            self.slack[side] = 0.0
            self.area[side] = best.area
        width = None if best is None else best.width_px
        return dataclasses.replace(feats, obj=best, object_width_px=width)

    def head_moved(self, side: str, image_motion_px: tuple[float, float]) -> None:
        """The head turned: the object's image moves by about ``image_motion_px``."""
        if side in self.uv:
            self.uv[side] = self.uv[side] + np.asarray(image_motion_px, float)
            self.slack[side] = self.slack.get(side, 0.0) + 0.5 * math.hypot(*image_motion_px)

    def as_dict(self) -> dict[str, list[float] | None]:
        return {s: (None if s not in self.uv else [float(v) for v in self.uv[s]]) for s in SIDES}
