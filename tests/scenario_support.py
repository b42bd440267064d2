"""Measuring what a scenario did to the rig, from the renderer's ground-truth labels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.sim.head import aim_angles, camera
from server.sim.rig import SimRig
from server.sim.scene import LABEL_STRIPE_A, LABEL_STRIPE_B


@dataclass(frozen=True)
class Stripes:
    length_px: float
    """The stripes' mean image length (a rectangle's long side from its pixels' spread)."""
    spacing_px: float
    """The image distance between the stripes' centroids."""


def measure_stripes(rig: SimRig, side: str = "left") -> Stripes:
    """The gripper's stripes seen by a camera aimed at P, from the label mask."""
    rig.initialize()
    pose = rig.world.gripper_pose()
    axes = rig.stand.axes_mm()
    pan, tilt = aim_angles(rig.world.head, side, pose.position, axes)
    cam = camera(rig.world.head, side, pan, tilt, axes)
    _, labels = rig.renderers[side].render(cam, rig.world.solids(), labels=True)
    assert labels is not None
    centres, lengths = [], []
    for label in (LABEL_STRIPE_A, LABEL_STRIPE_B):
        ys, xs = np.nonzero(labels == label)
        assert len(xs) > 500, "the stripes are in view"
        pts = np.stack([xs, ys], 1).astype(float)
        centres.append(pts.mean(0))
        # A uniform bar of length L has variance L² / 12 along it.
        lengths.append(float(np.sqrt(12 * np.linalg.eigvalsh(np.cov(pts.T))[-1])))
    return Stripes(float(np.mean(lengths)), float(np.linalg.norm(centres[0] - centres[1])))
