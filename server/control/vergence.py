"""Vergence control (the paper's section 5.1): independent pan and tilt loops per camera.

Each loop centres the object's centroid: pan corrects the horizontal image error, tilt the
vertical one. The pixels-per-radian gain is not known (no intrinsics), so each loop starts
from a rough guess and learns its gain from the unit's own moves: the object's image
motion over the commanded angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class AxisLoop:
    gain_px_per_rad: float
    """Learnt image motion per radian; its sign is fixed by how the camera is mounted."""
    deadband_px: float = 2.0
    max_step_rad: float = 0.35
    learn_min_rad: float = 0.002
    """Moves smaller than this teach nothing (the resolution is 0.9 mrad)."""
    learnt: int = 0

    def step(self, error_px: float) -> float:
        """Angle to move so that the error goes to zero (0 inside the deadband)."""
        if abs(error_px) <= self.deadband_px:
            return 0.0
        move = -error_px / self.gain_px_per_rad
        return max(-self.max_step_rad, min(self.max_step_rad, move))

    def observe(self, moved_rad: float, image_motion_px: float) -> None:
        """Refine the gain from one move of this axis and the object's image motion."""
        if abs(moved_rad) < self.learn_min_rad:
            return
        measured = image_motion_px / moved_rad
        ratio = measured / self.gain_px_per_rad
        if not 0.2 <= ratio <= 5.0:
            return  # the object moved by itself, or was mis-detected: not a measurement
        w = 1.0 if self.learnt == 0 else 0.5
        self.gain_px_per_rad = (1 - w) * self.gain_px_per_rad + w * measured
        self.learnt += 1


PRIOR_GAIN_PX_PER_RAD = 1500.0
"""The gains' starting guess, before any move has taught them: a 768-pixel-wide CCIR
camera with the usual 6-8 mm lens sees about 29° across, some 1500 pixels per radian. A
rough prior, not a calibration: the first move's image motion replaces it (a lens of half
or twice that focal length costs one more step)."""


@dataclass
class CameraVergence:
    centre: tuple[float, float] = (384.0, 288.0)
    """Image centre: where the optical axis is taken to be."""
    pan: AxisLoop = field(default_factory=lambda: AxisLoop(PRIOR_GAIN_PX_PER_RAD))
    tilt: AxisLoop = field(default_factory=lambda: AxisLoop(PRIOR_GAIN_PX_PER_RAD))
    aim_px: tuple[float, float] = (0.0, 0.0)
    """Where the object is held, from the centre (px): (0, 0), the paper's fixation, but
    while a grasp frames the gripper beside it (``VergenceLoop.frame``)."""

    def step(self, obj_uv: tuple[float, float]) -> tuple[float, float]:
        """(Δpan, Δtilt) in radians for the object seen at ``obj_uv``."""
        du, dv = self._off(obj_uv)
        return self.pan.step(du), self.tilt.step(dv)

    def _off(self, obj_uv: tuple[float, float]) -> tuple[float, float]:
        return (
            obj_uv[0] - self.centre[0] - self.aim_px[0],
            obj_uv[1] - self.centre[1] - self.aim_px[1],
        )

    def observe(
        self, moved: tuple[float, float], before: tuple[float, float], after: tuple[float, float]
    ) -> None:
        self.pan.observe(moved[0], after[0] - before[0])
        self.tilt.observe(moved[1], after[1] - before[1])

    def error_px(self, obj_uv: tuple[float, float]) -> float:
        du, dv = self._off(obj_uv)
        return max(abs(du), abs(dv))

    def field_of_view_rad(self) -> tuple[float, float]:
        """The view's width and height in radians, as the gains know them (the image is
        twice the centre)."""
        return (
            2 * self.centre[0] / abs(self.pan.gain_px_per_rad),
            2 * self.centre[1] / abs(self.tilt.gain_px_per_rad),
        )


def scan_pattern(
    start: tuple[float, float],
    step: tuple[float, float],
    limits: dict[str, tuple[float, float]],
    rings: int = 4,
    clamp: bool = False,
) -> list[tuple[float, float]]:
    """Head poses for finding an object not in view: square rings around ``start`` (pan,
    tilt in radians), ``step`` apart per axis, nearest ring first, inside ``limits``.
    ``clamp``: a pose beyond a limit is moved onto it (kept if it is half a step or more
    from every pose kept and from the start), so that a head started near a limit still
    looks as far as the unit turns.

    The step should be a little under the field of view (so the views overlap); the field
    of view comes from the learnt gains (image size over pixels per radian), not from any
    intrinsics."""
    pan0, tilt0 = start
    lo_p, hi_p = limits.get("pan", (-math.inf, math.inf))
    lo_t, hi_t = limits.get("tilt", (-math.inf, math.inf))
    out: list[tuple[float, float]] = []
    for ring in range(1, rings + 1):
        for i in range(-ring, ring + 1):
            for j in range(-ring, ring + 1):
                if max(abs(i), abs(j)) != ring:
                    continue
                pan, tilt = pan0 + i * step[0], tilt0 + j * step[1]
                if lo_p <= pan <= hi_p and lo_t <= tilt <= hi_t:
                    out.append((pan, tilt))
                elif clamp:
                    pt = (min(max(pan, lo_p), hi_p), min(max(tilt, lo_t), hi_t))
                    if all(_apart(pt, q, step) for q in (*out, start)):
                        out.append(pt)
    # Within a ring, the poses nearest the start first (a ring's corners last).
    out.sort(key=lambda pt: (_ring(pt, start, step), math.hypot(pt[0] - pan0, pt[1] - tilt0)))
    return out


def _apart(a: tuple[float, float], b: tuple[float, float], step: tuple[float, float]) -> bool:
    return abs(a[0] - b[0]) >= 0.5 * step[0] or abs(a[1] - b[1]) >= 0.5 * step[1]


def _ring(pt: tuple[float, float], start: tuple[float, float], step: tuple[float, float]) -> int:
    return round(max(abs(pt[0] - start[0]) / step[0], abs(pt[1] - start[1]) / step[1]))


def pose_ring(
    pose: tuple[float, float], start: tuple[float, float], step: tuple[float, float]
) -> int:
    """Which of ``scan_pattern``'s rings a pose is on (0: the start)."""
    return _ring(pose, start, step)


def direction(
    angles: tuple[float, float], uv: tuple[float, float], ctl: CameraVergence
) -> tuple[float, float]:
    """The head's (pan, tilt) that would bring ``uv``, seen from ``angles``, to the centre:
    one vergence step without its limits, by the learnt gains."""
    return (
        angles[0] - (uv[0] - ctl.centre[0]) / ctl.pan.gain_px_per_rad,
        angles[1] - (uv[1] - ctl.centre[1]) / ctl.tilt.gain_px_per_rad,
    )


@dataclass(frozen=True)
class Sighting:
    """A candidate object seen during a head's scan, in the head's own angles."""

    direction: tuple[float, float]
    """Where the head would point to centre it (pan, tilt), rad."""
    area: float
    """Its image area, px² (the scan's moves teach no gain: one scale for the scan)."""
    ring: int
    """The scan ring it was seen from (0: the start)."""


def sightings(
    angles: tuple[float, float],
    candidates: list[tuple[tuple[float, float], float]],
    ctl: CameraVergence,
    ring: int,
) -> list[Sighting]:
    """The candidates of one view (image position, area px²) as sightings."""
    return [Sighting(direction(angles, uv, ctl), area, ring) for uv, area in candidates]


def scan_done(seen: list[Sighting], next_ring: int, min_rings: int = 1) -> bool:
    """Whether a head's scan may stop before ``next_ring``: the paper's rule takes the
    smallest object, and a distractor may be seen first, so the scan is not stopped at
    the first hit but goes on through ``min_rings`` rings and one ring beyond the first
    one that showed a candidate (the scene round what was first seen)."""
    if not seen:
        return False
    first = min(s.ring for s in seen)
    return next_ring > max(min_rings, first + 1)


def smallest(seen: list[Sighting]) -> Sighting | None:
    """The paper's object over the whole scan: the smallest candidate."""
    return min(seen, key=lambda s: s.area, default=None)
