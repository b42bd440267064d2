"""The weak-perspective stripe model with a pitched gripper (``affine.affine_camera``).

Ground truth here is an exact weak-perspective pair of cameras built from the head model
itself (pan and tilt, no roll), so the only thing the model can get wrong is the gripper's
pitch: the stripes then lie along a tilted axis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.pipeline.affine import lsq_displacement, predicted_camera_rows
from server.pipeline.paper import CameraView

G_L, G_W = 32.0, 36.0


def view(pan: float, tilt: float, scale: float, yaw: float, pitch: float, delta: np.ndarray):
    m = scale * predicted_camera_rows(pan, tilt)  # 2 x 3, px per mm
    axis = np.array(
        [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)]
    )
    lateral = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    a, b = m @ axis, m @ lateral
    p = np.array([384.0, 288.0])
    return CameraView(
        pan, tilt, p, p + m @ delta, float(np.linalg.norm(a)) * G_L,
        float(np.linalg.norm(b)) * G_W, a / np.linalg.norm(a), b / np.linalg.norm(b),
    )  # fmt: skip


@pytest.mark.parametrize("pitch_deg", [-20.0, -10.0, 0.0, 8.0])
def test_the_told_pitch_recovers_the_displacement(pitch_deg: float) -> None:
    rng = np.random.default_rng(3)
    pitch = math.radians(pitch_deg)
    for _ in range(20):
        yaw = rng.uniform(-0.4, 0.4)
        # Near the reference point: D_x = 40 mm along the heading, as the approach ends.
        delta = 40.0 * np.array([math.cos(yaw), math.sin(yaw), 0.0]) + rng.uniform(-20, 20, 3)
        left = view(
            rng.uniform(-0.3, 0.3), rng.uniform(0.4, 1.1), rng.uniform(1.5, 3.0), yaw, pitch, delta
        )
        right = view(
            rng.uniform(-0.3, 0.3), rng.uniform(0.4, 1.1), rng.uniform(1.5, 3.0), yaw, pitch, delta
        )
        told, _ = lsq_displacement(left, right, G_L, G_W, yaw, pitch)
        np.testing.assert_allclose(told, delta, atol=1e-6 * np.linalg.norm(delta) + 1e-6)
        if pitch_deg <= -10.0:
            # Taken as level, the stripes' tilt goes into the heading's column: Δ is wrong
            # by millimetres (about D_x times the pitch), which the told pitch removes.
            level, _ = lsq_displacement(left, right, G_L, G_W, yaw, 0.0)
            assert np.linalg.norm(level - delta) > 2.0
