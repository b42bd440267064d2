"""Bringing the gripper into both views (the paper's section 6), as plain functions.

The cameras are watched while the arm moves between its search poses: a sighting on the
way is gone back to, at the pose the time of the frame says the arm was at. A gripper
seen in one image is steered by that image alone: its stripes are the image of its own
axes, at a scale the stripes' known size gives (G_l along them, G_w across), so the image
offset P -> O is a move in the gripper's frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from server.pipeline.features import GripperFeatures


def _polar(p: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    return math.hypot(p[0], p[1]), math.atan2(p[1], p[0]), float(p[2])


def between(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray, f: float
) -> np.ndarray:
    """The pose a fraction ``f`` of the way from ``a`` to ``b``, radius, heading and height
    interpolated (a joint-interpolated move turns the waist at a steady rate)."""
    ra, ha, za = _polar(a)
    rb, hb, zb = _polar(b)
    f = min(max(f, 0.0), 1.0)
    r, h, z = ra + f * (rb - ra), ha + f * (hb - ha), za + f * (zb - za)
    return np.array([r * math.cos(h), r * math.sin(h), z])


def steer(
    gripper: GripperFeatures,
    obj_uv: np.ndarray,
    heading_rad: float,
    G_l: float,
    G_w: float,
    d_x_mm: float,
) -> np.ndarray:
    """The arm move (robot frame, mm, z 0) that brings P to ``d_x_mm`` before O along the
    gripper's axis, from one image: the offset P -> O in the basis of the stripes' image
    directions (axis: g_l pixels per G_l mm, lateral: g_w pixels per G_w mm). The view's
    depth is unknown, so a height difference reads as a shift along the axis: a move to
    look again from, not to grasp from."""
    basis = np.column_stack(
        [gripper.axis_dir * (gripper.g_l / G_l), gripper.lateral_dir * (gripper.g_w / G_w)]
    )
    along, across = np.linalg.lstsq(basis, np.asarray(obj_uv, float) - gripper.p, rcond=None)[0]
    along -= d_x_mm
    c, s = math.cos(heading_rad), math.sin(heading_rad)
    return np.array([along * c - across * s, along * s + across * c, 0.0])


def _runs(poses: Sequence[Sequence[float]]) -> list[list[np.ndarray]]:
    """The arm's search poses as lines: runs of consecutive poses at one heading and height."""
    runs: list[list[np.ndarray]] = []
    for p in poses:
        q = np.asarray(p, float)
        if runs:
            last = runs[-1][-1]
            turn = abs(_polar(q)[1] - _polar(last)[1])
            if turn < math.radians(1.0) and abs(q[2] - last[2]) < 1.0:
                runs[-1].append(q)
                continue
        runs.append([q])
    return runs


def _turn(a: float, b: float) -> float:
    return abs(math.remainder(a - b, math.tau))


def _line_order(headings: list[float], first: float, side: float) -> list[int]:
    """The lines' order after the first's (at heading ``first``): from straight ahead, lines
    outward alternately, on ``side``'s first; from a side, across straight ahead to the far
    side, the lines beyond the first last (an object is more often in front of the base)."""
    if all(abs(first) <= abs(h) + 1e-9 for h in headings):
        return sorted(
            range(len(headings)), key=lambda i: (abs(headings[i]), headings[i] * side < 0)
        )
    toward = -math.copysign(1.0, first)

    def key(i: int) -> tuple[bool, float]:
        d = headings[i] - first
        return (d * toward < 0, abs(d))

    return sorted(range(len(headings)), key=key)


def sweep_path(
    poses: Sequence[Sequence[float]], here: Sequence[float] | np.ndarray
) -> list[np.ndarray]:
    """The order in which to sweep the arm's search poses from ``here``, every leg watched.

    Runs of poses at one heading and height are lines. The first pass (the first height)
    begins on the line nearest ``here``'s heading, entered at ``here``'s radius (from
    above: at its next pose on the way out) and run to its farther end; the other lines
    follow as ``_line_order`` has them, each entered at its nearer end; the first line's
    part left behind comes last. Later passes follow alike. Starting below the first
    height, P rises straight up first: the start is clear of everything, the way sideways
    at its height may not be."""
    runs = _runs(poses)
    if not runs:
        return []
    r0, h0, z0 = _polar(here)
    path: list[np.ndarray] = []
    if z0 < runs[0][0][2] - 10.0:
        path.append(np.array([here[0], here[1], runs[0][0][2]]))
    passes: dict[float, list[list[np.ndarray]]] = {}
    for run in runs:
        passes.setdefault(round(float(run[0][2]), 1), []).append(run)
    for k, lines in enumerate(passes.values()):
        headings = [_polar(run[0])[1] for run in lines]
        rest: list[np.ndarray] = []
        if k == 0:
            i0 = min(range(len(lines)), key=lambda i: abs(headings[i]))
            line = lines[i0]
            radii = [_polar(p)[0] for p in line]
            if radii[0] > radii[-1]:
                line, radii = line[::-1], radii[::-1]
            entry = min(max(r0, radii[0]), radii[-1])
            h, z = _polar(line[0])[1:]
            out = [p for p in line if _polar(p)[0] > entry + 1.0]
            back = [p for p in line[::-1] if _polar(p)[0] < entry - 1.0]
            if entry - radii[0] > radii[-1] - entry:  # the inner end is the farther
                out, back = back, out
            if path or not out:  # risen to the line's height, or nowhere further out
                path.append(np.array([entry * math.cos(h), entry * math.sin(h), z]))
            path += out  # from above, straight down the line's way (watched all along)
            rest = back
            order = [i for i in _line_order(headings, headings[i0], h0) if i != i0]
        else:
            here_h = _polar(path[-1])[1] if path else h0
            i0 = min(range(len(lines)), key=lambda i: _turn(headings[i], here_h))
            order = _line_order(headings, headings[i0], h0)
        for i in order:
            line = lines[i]
            if path and np.linalg.norm(line[-1] - path[-1]) < np.linalg.norm(line[0] - path[-1]):
                line = line[::-1]
            path += line
        path += rest
    return path


CLOSE_IN_HOVER_MM = 20.0
"""How far above the reference point the search hands the gripper over: the approach's
own corridor (its tips D_x - G_l/2 before O's centre, past any object's half-width), and
in the default rig's narrow views still inside both: higher, P's image leaves the frame."""

CLOSE_IN_OVER_O_MM = 65.0
"""How high over O a move's line must pass to go straight: the jaws' 18 mm, an object's
top and a margin, and the 20 mm a long joint-interpolated move may dip."""


def close_in_target(
    here: np.ndarray, displacement: np.ndarray, d_x_mm: float, z_min_mm: float
) -> list[np.ndarray]:
    """The moves, by one estimate of P -> O (``displacement``), to a little above the
    reference point D_x before O along the gripper's axis, where the approach takes over:
    one move if its line passes high enough over O (the jaws' depth, an object's height, a
    joint-interpolated move's dip), else sideways at ``here``'s height first, then down."""
    o = here + displacement
    u = np.array([o[0], o[1], 0.0]) / max(float(np.hypot(o[0], o[1])), 1e-9)
    t = o - d_x_mm * u
    t[2] = max(float(t[2]), z_min_mm) + CLOSE_IN_HOVER_MM
    d = t - here
    f = float(np.clip(np.dot((o - here)[:2], d[:2]) / max(float(np.dot(d[:2], d[:2])), 1e-9), 0, 1))
    if here[2] + f * d[2] >= o[2] + CLOSE_IN_OVER_O_MM or t[2] >= here[2]:
        return [t]
    return [np.array([t[0], t[1], here[2]]), t]
