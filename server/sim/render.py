"""Full-perspective renderer of the scene's convex solids into 768 x 576 grey frames.

Painter's algorithm over convex solids (back faces culled within each solid), rasterised at
twice the resolution and area-averaged down, so that edges are sub-pixel exact (OpenCV's
polygon fill, with or without its anti-aliasing, grows a shape by half a pixel or more on
every side, which would bias every length the controller measures); then uneven light (a
fixed gain map per camera: vignetting and a lamp gradient), slight blur and sensor noise
from a pre-drawn bank (at an offset drawn from the scene shown, see ``_noise_offset``). Lens
distortion is applied to every vertex; edges are subdivided so that long edges bend.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import cv2
import numpy as np

from server.sim.camera_model import Camera
from server.sim.scene import TABLE, Solid

SHIFT = 4  # sub-pixel bits for cv2.fillPoly
SCALE = 1 << SHIFT
SS = 2  # supersampling factor


# The renderer runs in the daemon's process on the embedded rig, 50 frames a second: its
# Python-level numpy calls hold the GIL the event loop needs. Hence slicing for np.roll and
# the cross product written out (np.roll and np.cross are general and slow on tiny arrays);
# the arithmetic, and so every frame, is unchanged.


def _next(a: np.ndarray) -> np.ndarray:
    """np.roll(a, -1, axis=0)."""
    return np.concatenate((a[1:], a[:1]))


def _prev(a: np.ndarray) -> np.ndarray:
    """np.roll(a, 1, axis=0)."""
    return np.concatenate((a[-1:], a[:-1]))


def shrink(poly: np.ndarray, d: float = 0.5) -> np.ndarray:
    """Offset a convex polygon's edges inward by ``d`` pixels.

    cv2.fillPoly (LINE_8) takes in every pixel the boundary touches, half a pixel too many
    on each side on average; moving the edges in by half a pixel makes the covered area
    the polygon's own.
    """
    if len(poly) < 3:
        return poly
    nxt = _next(poly)
    area2 = float(np.sum(poly[:, 0] * nxt[:, 1] - nxt[:, 0] * poly[:, 1]))
    e = nxt - poly
    n = np.stack([-e[:, 1], e[:, 0]], axis=1) * (1.0 if area2 > 0 else -1.0)
    n /= np.maximum(np.sqrt(np.add.reduce(n * n, axis=1, keepdims=True)), 1e-9)
    n_prev = _prev(n)  # the edge ending at each vertex
    miter = (n + n_prev) / np.maximum(1.0 + np.sum(n * n_prev, axis=1, keepdims=True), 0.2)
    return np.asarray(poly + d * miter)


@dataclass(frozen=True)
class ImagingParams:
    noise_sigma: float = 2.5
    """Sensor noise, grey levels."""
    blur_sigma: float = 0.7
    vignetting: float = 0.25
    """Relative light loss at the image corners."""
    gradient: tuple[float, float] = (0.12, -0.08)
    """Lamp gradient across the image (x, y), relative."""
    light: float = 1.0
    """Overall gain of the lamps (table and objects alike)."""


def _subdivide(poly: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return poly
    nxt = _next(poly)
    t = np.linspace(0.0, 1.0, n, endpoint=False)[None, :, None]
    return (poly[:, None, :] * (1 - t) + nxt[:, None, :] * t).reshape(-1, 3)


def _cylinder_rings(
    base: np.ndarray, radius: float, height: float, axis: np.ndarray | None = None, n: int = 48
):
    a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    if axis is None:
        ring = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(n)], axis=1)
        return base + ring, base + ring + np.array([0.0, 0.0, height])
    w = axis / np.linalg.norm(axis)
    u = np.cross(w, [1.0, 0.0, 0.0] if abs(w[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(w, u)
    ring = radius * np.cos(a)[:, None] * u + radius * np.sin(a)[:, None] * v
    return base + ring, base + ring + height * w


class Renderer:
    def __init__(
        self,
        width: int,
        height: int,
        imaging: ImagingParams,
        seed: int | np.random.SeedSequence = 0,
    ) -> None:
        self.width, self.height = width, height
        self.imaging = imaging
        rng = np.random.default_rng(seed)
        ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
        nx, ny = (xs - width / 2) / (width / 2), (ys - height / 2) / (height / 2)
        gx, gy = imaging.gradient
        gain = 1.0 - imaging.vignetting * (nx * nx + ny * ny) / 2 + gx * nx + gy * ny
        gain = (gain * imaging.light).clip(0, 2)
        # uint8 gain in 1/128 units: cv2.multiply with scale keeps the whole pass in C.
        self._gain = np.clip(gain * 128, 0, 255).astype(np.uint8)
        noise_img = rng.normal(0.0, 2.0, (height, width)).astype(np.float32)
        texture = np.asarray(cv2.GaussianBlur(noise_img, (0, 0), 3.0))

        self._background = np.clip(TABLE + texture * 3, 0, 255).astype(np.uint8)
        self._background_ss = np.asarray(
            cv2.resize(self._background, (width * SS, height * SS), interpolation=cv2.INTER_NEAREST)
        )
        pad = 64
        bank = rng.normal(0.0, imaging.noise_sigma, (height + pad, width + pad))
        self._noise_pos = np.clip(bank, 0, 255).astype(np.uint8)
        self._noise_neg = np.clip(-bank, 0, 255).astype(np.uint8)
        self._pad = pad
        # An int for the noise offsets' generator (a SeedSequence is not an entropy item).
        self._seed = (
            int(seed.generate_state(1)[0]) if isinstance(seed, np.random.SeedSequence) else seed
        )
        self._last_scene: bytes | None = None
        self._repeats = 0

    # -- projection ------------------------------------------------------------------------

    @staticmethod
    def _to_fixed(uv: np.ndarray) -> np.ndarray:
        # Far outside the frame the distortion polynomial diverges: clamp to what int32
        # fixed point can hold (such polygons are off-screen anyway).
        return np.round(Renderer._clean(uv) * SCALE).astype(np.int32).reshape(-1, 1, 2)

    @staticmethod
    def _clean(uv: np.ndarray) -> np.ndarray:
        # NaN to -1e5 (fmax ignores NaN), then clamped: np.nan_to_num and np.clip, faster.
        return np.minimum(np.fmax(uv, -1e5), 1e5)

    def _draw_solid(
        self, img: np.ndarray, lab: np.ndarray | None, cam: Camera, s: Solid, light: float
    ) -> None:
        if s.cylinder is not None:
            base, radius, height = s.cylinder
            bottom, top = _cylinder_rings(base, radius, height, s.cyl_axis)
            pts = self._clean(cam.project(np.vstack([bottom, top])))
            hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
            side_v, top_v = s.cyl_intensity
            self._fill(img, lab, hull, side_v * light, s.cyl_labels[0])
            if s.cyl_axis is None:
                # Upright: the top disc is visible whenever the camera is above it.
                if cam.pose.centre[2] > top[0, 2]:
                    self._fill(
                        img, lab, self._clean(cam.project(top)), top_v * light, s.cyl_labels[1]
                    )
                return
            # Any pose: whichever end disc faces the camera (both ends look alike).
            facing = float(np.dot(cam.pose.centre - (base + s.cyl_axis * height), s.cyl_axis))
            disc = top if facing > 0 else bottom
            if facing > 0 or float(np.dot(cam.pose.centre - base, s.cyl_axis)) < 0:
                self._fill(img, lab, self._clean(cam.project(disc)), top_v * light, s.cyl_labels[1])
            return
        c = cam.pose.centre
        for face, value, label in zip(s.faces, s.intensity, s.labels, strict=True):
            a, b = face[1] - face[0], face[2] - face[1]
            normal = np.array(
                (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])
            )
            if np.dot(normal, c - face[0]) <= 0:
                continue  # back face
            d = face - _next(face)
            edge = float(np.max(np.sqrt(np.add.reduce(d * d, axis=1))))
            poly = _subdivide(face, 1 + int(edge // 40))
            self._fill(img, lab, self._clean(cam.project(poly)), value * light, label)

    def _fill(
        self, img: np.ndarray, lab: np.ndarray | None, uv: np.ndarray, value: float, label: int
    ) -> None:
        """Fill a polygon given in frame pixels into the supersampled image (and labels)."""
        v = int(np.clip(value, 0, 255))
        # A frame pixel i spans [i - 0.5, i + 0.5]: its SS sub-pixels have centres at
        # SS*i + (SS - 1)/2 ± ..., so frame coordinates map by SS*u + (SS - 1)/2.
        ss = shrink(uv * SS + (SS - 1) / 2)
        cv2.fillPoly(img, [self._to_fixed(ss)], (v,), lineType=cv2.LINE_8, shift=SHIFT)
        if lab is not None:
            cv2.fillPoly(lab, [self._to_fixed(shrink(uv))], (label,), cv2.LINE_8, shift=SHIFT)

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
        big: np.ndarray = self._background_ss.copy()
        lab = np.zeros((self.height, self.width), np.uint16) if labels else None
        depth = [float(cam.depth(s.centre[None])[0]) for s in solids]
        for i in np.argsort(depth)[::-1]:  # far to near
            if depth[i] > 1.0:
                self._draw_solid(big, lab, cam, solids[i], light)
        img: np.ndarray = np.asarray(
            cv2.resize(big, (self.width, self.height), interpolation=cv2.INTER_AREA)
        )
        img = cv2.multiply(img, self._gain, scale=1.0 / 128)
        if self.imaging.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (5, 5), self.imaging.blur_sigma)
        if noise:
            dy, dx = self._noise_offset(cam, solids)
            h, w = self.height, self.width
            img = cv2.add(img, self._noise_pos[dy : dy + h, dx : dx + w])
            img = cv2.subtract(img, self._noise_neg[dy : dy + h, dx : dx + w])
        return img, lab

    def _noise_offset(self, cam: Camera, solids: list[Solid]) -> tuple[int, int]:
        """Where in the bank this frame's noise starts: a function of the camera's seed, the
        scene shown and how many frames in a row have shown it.

        Not of how many frames were rendered before: at device time 0 that count depends on
        wall time, and with it the noise of the frame a look takes, so a trial would not be a
        function of its seed. The run count keeps a still scene's frames different (identical
        frames are a frozen camera).
        """
        key = _scene_key(cam, solids)
        self._repeats = self._repeats + 1 if key == self._last_scene else 0
        self._last_scene = key
        rng = np.random.default_rng([self._seed, int.from_bytes(key, "little"), self._repeats])
        dy, dx = rng.integers(0, self._pad, 2)
        return int(dy), int(dx)


def _scene_key(cam: Camera, solids: list[Solid]) -> bytes:
    """A digest of what a frame shows: the camera's pose and every solid's geometry."""
    h = hashlib.blake2b(digest_size=8)
    h.update(np.ascontiguousarray(cam.pose.rotation, np.float64).tobytes())
    h.update(np.ascontiguousarray(cam.pose.centre, np.float64).tobytes())
    for s in solids:
        for face in s.faces:
            h.update(np.ascontiguousarray(face, np.float64).tobytes())
        if s.cylinder is not None:
            base, radius, height = s.cylinder
            h.update(np.ascontiguousarray(base, np.float64).tobytes())
            h.update(np.array([radius, height], np.float64).tobytes())
            if s.cyl_axis is not None:
                h.update(np.ascontiguousarray(s.cyl_axis, np.float64).tobytes())
    return h.digest()
