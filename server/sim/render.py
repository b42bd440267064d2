"""Full-perspective renderer of the scene's convex solids into 768 x 576 grey frames.

Painter's algorithm over convex solids (back faces culled within each solid), polygons
filled by OpenCV with anti-aliased sub-pixel edges, then uneven light (a fixed gain map per
camera: vignetting and a lamp gradient), slight blur and sensor noise from a pre-drawn bank.
Lens distortion is applied to every vertex; edges are subdivided so that long edges bend.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from server.sim.camera_model import Camera
from server.sim.scene import TABLE, Solid

SHIFT = 4  # sub-pixel bits for cv2.fillPoly
SCALE = 1 << SHIFT


@dataclass(frozen=True)
class ImagingParams:
    noise_sigma: float = 2.5
    """Sensor noise, grey levels."""
    blur_sigma: float = 0.7
    vignetting: float = 0.25
    """Relative light loss at the image corners."""
    gradient: tuple[float, float] = (0.12, -0.08)
    """Lamp gradient across the image (x, y), relative."""


def _subdivide(poly: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return poly
    nxt = np.roll(poly, -1, axis=0)
    t = np.linspace(0.0, 1.0, n, endpoint=False)[None, :, None]
    return (poly[:, None, :] * (1 - t) + nxt[:, None, :] * t).reshape(-1, 3)


def _cylinder_rings(base: np.ndarray, radius: float, height: float, n: int = 48):
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=1)
    bottom = base + ring
    top = bottom + np.array([0.0, 0.0, height])
    return bottom, top


class Renderer:
    def __init__(self, width: int, height: int, imaging: ImagingParams, seed: int = 0):
        self.width, self.height = width, height
        self.imaging = imaging
        rng = np.random.default_rng(seed)
        ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
        nx, ny = (xs - width / 2) / (width / 2), (ys - height / 2) / (height / 2)
        gx, gy = imaging.gradient
        gain = (1.0 - imaging.vignetting * (nx * nx + ny * ny) / 2 + gx * nx + gy * ny).clip(0, 2)
        # uint8 gain in 1/128 units: cv2.multiply with scale keeps the whole pass in C.
        self._gain = np.clip(gain * 128, 0, 255).astype(np.uint8)
        noise_img = rng.normal(0.0, 2.0, (height, width)).astype(np.float32)
        texture = np.asarray(cv2.GaussianBlur(noise_img, (0, 0), 3.0))

        self._background = np.clip(TABLE + texture * 3, 0, 255).astype(np.uint8)
        pad = 64
        bank = rng.normal(0.0, imaging.noise_sigma, (height + pad, width + pad))
        self._noise_pos = np.clip(bank, 0, 255).astype(np.uint8)
        self._noise_neg = np.clip(-bank, 0, 255).astype(np.uint8)
        self._rng = rng
        self._pad = pad

    # -- projection ------------------------------------------------------------------------

    @staticmethod
    def _to_fixed(uv: np.ndarray) -> np.ndarray:
        # Far outside the frame the distortion polynomial diverges: clamp to what int32
        # fixed point can hold (such polygons are off-screen anyway).
        uv = np.clip(np.nan_to_num(uv, nan=-1e5), -1e5, 1e5)
        return np.round(uv * SCALE).astype(np.int32).reshape(-1, 1, 2)

    def _draw_solid(
        self, img: np.ndarray, lab: np.ndarray | None, cam: Camera, s: Solid, light: float
    ) -> None:
        if s.cylinder is not None:
            base, radius, height = s.cylinder
            bottom, top = _cylinder_rings(base, radius, height)
            pts = cam.project(np.vstack([bottom, top]))
            hull = cv2.convexHull(self._to_fixed(pts))
            side_v, top_v = s.cyl_intensity
            top_uv = self._to_fixed(cam.project(top))
            self._fill(img, lab, [hull], side_v * light, s.cyl_labels[0])
            # The top disc is visible whenever the camera is above it.
            if cam.pose.centre[2] > top[0, 2]:
                self._fill(img, lab, [top_uv], top_v * light, s.cyl_labels[1])
            return
        c = cam.pose.centre
        for face, value, label in zip(s.faces, s.intensity, s.labels, strict=True):
            normal = np.cross(face[1] - face[0], face[2] - face[1])
            if np.dot(normal, c - face[0]) <= 0:
                continue  # back face
            edge = float(np.max(np.linalg.norm(face - np.roll(face, -1, axis=0), axis=1)))
            poly = _subdivide(face, 1 + int(edge // 40))
            self._fill(img, lab, [self._to_fixed(cam.project(poly))], value * light, label)

    @staticmethod
    def _fill(
        img: np.ndarray, lab: np.ndarray | None, polys: list[np.ndarray], value: float, label: int
    ) -> None:
        v = int(np.clip(value, 0, 255))
        cv2.fillPoly(img, polys, (v,), lineType=cv2.LINE_AA, shift=SHIFT)
        if lab is not None:
            cv2.fillPoly(lab, polys, (label,), lineType=cv2.LINE_8, shift=SHIFT)

    # -- frames ----------------------------------------------------------------------------

    def render(
        self,
        cam: Camera,
        solids: list[Solid],
        *,
        light: float = 1.0,
        labels: bool = False,
        noise: bool = True,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """One frame (H x W uint8) and, on request, a label mask (uint16) of the same size."""
        img: np.ndarray = self._background.copy()
        lab = np.zeros((self.height, self.width), np.uint16) if labels else None
        depth = [float(cam.depth(s.centre[None])[0]) for s in solids]
        for i in np.argsort(depth)[::-1]:  # far to near
            if depth[i] > 1.0:
                self._draw_solid(img, lab, cam, solids[i], light)
        img = cv2.multiply(img, self._gain, scale=1.0 / 128)
        if self.imaging.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (5, 5), self.imaging.blur_sigma)
        if noise:
            dy, dx = self._rng.integers(0, self._pad, 2)
            h, w = self.height, self.width
            img = cv2.add(img, self._noise_pos[dy : dy + h, dx : dx + w])
            img = cv2.subtract(img, self._noise_neg[dy : dy + h, dx : dx + w])
        return img, lab
