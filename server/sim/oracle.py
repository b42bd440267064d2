"""The oracle: full-perspective triangulation with the true camera models.

It lives on the simulator's side of the line because it reads truth (the cameras' real
intrinsics, distortion and poses). It marks the floor that no uncalibrated method can beat:
what is left is segmentation, the arm's resolution and the loop itself.
"""

from __future__ import annotations

import numpy as np

from server.pipeline.estimator import Estimate, StereoObservation
from server.sim.camera_model import Camera
from server.sim.rig import SimRig


def undistort(cam: Camera, uv: np.ndarray, iterations: int = 8) -> np.ndarray:
    """Normalised image coordinates of a pixel (inverting the radial model by iteration)."""
    k = cam.intrinsics
    xd = np.array([(uv[0] - k.cx) / k.fx, (uv[1] - k.cy) / k.fy])
    x = xd.copy()
    for _ in range(iterations):
        r2 = float(x @ x)
        x = xd / (1.0 + k.k1 * r2 + k.k2 * r2 * r2)
    return x


def triangulate(cams: list[Camera], pixels: list[np.ndarray]) -> np.ndarray:
    """The point nearest to every camera's ray (least squares)."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    for cam, uv in zip(cams, pixels, strict=True):
        xn = undistort(cam, uv)
        d = cam.pose.rotation @ np.array([xn[0], xn[1], 1.0])
        d /= np.linalg.norm(d)
        proj = np.eye(3) - np.outer(d, d)
        a += proj
        b += proj @ cam.pose.centre
    return np.asarray(np.linalg.solve(a, b))


class OracleEstimator:
    method = "oracle"
    stripe_width_mm = 4.0

    def __init__(self, rig: SimRig) -> None:
        self.rig = rig

    def reset(self) -> None:
        pass

    def cameras_moved(self) -> None:
        pass

    def scene_moved(self) -> None:
        pass

    def estimate(self, obs: StereoObservation, arm_xyz: np.ndarray) -> Estimate:
        if not obs.complete():
            raise ValueError("the gripper and the object must be seen in both images")
        cams = [self.rig.world.camera("left"), self.rig.world.camera("right")]
        views = [obs.view("left"), obs.view("right")]
        p = triangulate(cams, [v.p for v in views])
        o = triangulate(cams, [v.o for v in views])
        return Estimate(o - p, self.method)
