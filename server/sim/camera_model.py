"""Full-perspective camera with radial distortion: the truth the controller never sees.

Camera frame: x right, y down, z along the optical axis (OpenCV's convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.devices.camera.frame import CCIR_SIZE

WIDTH, HEIGHT = CCIR_SIZE


@dataclass(frozen=True)
class Intrinsics:
    fx: float = 1500.0
    """Focal length along image x, pixels."""
    aspect: float = 1.0
    """Pixel aspect: fy = fx * aspect."""
    cx: float = WIDTH / 2
    cy: float = HEIGHT / 2
    k1: float = -0.12
    """Radial distortion, first order (normalised image coordinates)."""
    k2: float = 0.02
    width: int = WIDTH
    height: int = HEIGHT

    @property
    def fy(self) -> float:
        return self.fx * self.aspect


@dataclass(frozen=True)
class CameraPose:
    rotation: np.ndarray
    """World-from-camera rotation; its columns are the camera axes in the robot frame."""
    centre: np.ndarray
    """Optical centre in the robot frame, mm."""

    @property
    def optical_axis(self) -> np.ndarray:
        return self.rotation[:, 2]

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        return (np.atleast_2d(points) - self.centre) @ self.rotation


@dataclass(frozen=True)
class Camera:
    intrinsics: Intrinsics
    pose: CameraPose

    def project_camera(self, pc: np.ndarray, distort: bool = True) -> np.ndarray:
        """Pixels of points given in the camera frame (N x 3 -> N x 2)."""
        k = self.intrinsics
        z = np.maximum(pc[:, 2], 1e-6)
        xn, yn = pc[:, 0] / z, pc[:, 1] / z
        if distort:
            r2 = xn * xn + yn * yn
            f = 1.0 + k.k1 * r2 + k.k2 * r2 * r2
            xn, yn = xn * f, yn * f
        return np.stack([k.fx * xn + k.cx, k.fy * yn + k.cy], axis=1)

    def project(self, points: np.ndarray, distort: bool = True) -> np.ndarray:
        """Pixels of robot-frame points (N x 3 -> N x 2)."""
        return self.project_camera(self.pose.to_camera(points), distort)

    def depth(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(self.pose.to_camera(points)[:, 2])
