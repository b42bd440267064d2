"""One face for the three estimates: ``method = "paper" | "lsq" | "adaptive"``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from server.pipeline.adaptive import RlsJacobian
from server.pipeline.affine import lsq_displacement
from server.pipeline.features import ImageFeatures
from server.pipeline.paper import CameraView, paper_displacement

METHODS = ("paper", "lsq", "adaptive")
IMAGE_CENTRE = np.array([384.0, 288.0, 384.0, 288.0])
"""Where the optical axes are taken to meet the images (both cameras, u v u v)."""


@dataclass(frozen=True)
class StereoObservation:
    """What the controller knows at one instant (docs/rig.md, "What the controller may know")."""

    left: ImageFeatures
    right: ImageFeatures
    pan_tilt_left: tuple[float, float]
    """φ, ϑ of the left unit, radians."""
    pan_tilt_right: tuple[float, float]
    gripper_yaw: float
    """Heading of the gripper's axis from the arm's own report, radians."""
    jaw_mm: float
    """G_w: the commanded jaw opening."""

    def complete(self) -> bool:
        return all(f.gripper is not None and f.obj is not None for f in (self.left, self.right))

    def view(self, side: str) -> CameraView:
        f = self.left if side == "left" else self.right
        pan, tilt = self.pan_tilt_left if side == "left" else self.pan_tilt_right
        assert f.gripper is not None and f.obj is not None
        g = f.gripper
        return CameraView(pan, tilt, g.p, f.obj.o, g.g_l, g.g_w, g.axis_dir, g.lateral_dir)

    def gripper_scales(self) -> np.ndarray:
        """Each image's scale at the gripper: the root of its stripe parallelogram's area."""
        out = []
        for f in (self.left, self.right):
            g = f.gripper
            assert g is not None
            a, b = g.axis_dir, g.lateral_dir
            sin = abs(float(a[0] * b[1] - a[1] * b[0]))  # the 2-D cross product
            out.append(np.sqrt(g.g_l * g.g_w * sin))
        return np.array(out)

    def gripper_points(self) -> np.ndarray:
        assert self.left.gripper is not None and self.right.gripper is not None
        return np.concatenate([self.left.gripper.p, self.right.gripper.p])

    def separations(self) -> np.ndarray:
        lv, rv = self.view("left"), self.view("right")
        return np.concatenate([lv.o - lv.p, rv.o - rv.p])


@dataclass(frozen=True)
class Estimate:
    displacement: np.ndarray
    """Estimated displacement Δ from the gripper point P to the object point O, robot frame,
    mm."""
    method: str
    jacobian: np.ndarray | None = None
    """The 4 x 3 image Jacobian used (lsq, adaptive)."""
    probe: np.ndarray | None = None
    """A move the method asks for before it can estimate (exploratory moves), mm."""


class Estimator(Protocol):
    """What the grasp loop needs of an estimate: ours, the baselines and the oracle."""

    method: str
    stripe_width_mm: float

    def reset(self) -> None: ...

    def estimate(self, obs: StereoObservation, arm_xyz: np.ndarray) -> Estimate: ...

    def cameras_moved(self) -> None: ...


class DisplacementEstimator:
    """Holds the adaptive state between repetitions; stateless for paper and lsq."""

    def __init__(
        self, method: str = "adaptive", G_l: float = 32.0, stripe_width_mm: float = 4.0
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
        self.method = method
        self.G_l = G_l
        # The stripes sit on the jaws' top edges, so their centres are the jaw opening plus a
        # stripe width apart: a fact of the gripper, like G_l.
        self.stripe_width_mm = stripe_width_mm
        self.rls = RlsJacobian()
        self._last_points: np.ndarray | None = None
        self._last_arm: np.ndarray | None = None
        self._last_scales: np.ndarray | None = None

    def reset(self) -> None:
        self.rls = RlsJacobian()
        self._last_points = self._last_arm = None

    def estimate(self, obs: StereoObservation, arm_xyz: np.ndarray) -> Estimate:
        if not obs.complete():
            raise ValueError("the gripper and the object must be seen in both images")
        left, right = obs.view("left"), obs.view("right")
        g_w = obs.jaw_mm + self.stripe_width_mm
        if self.method == "paper":
            displacement, _ = paper_displacement(left, right, self.G_l, g_w)
            # The paper's gripper pointed along x, so its stripes gave the x and y directions.
            # Ours points radially (no wrist yaw): its eqs then give the displacement in the
            # gripper's axes, which the arm's reported heading turns into the robot's.
            c, s_ = math.cos(obs.gripper_yaw), math.sin(obs.gripper_yaw)
            d = displacement
            displacement = np.array([c * d[0] - s_ * d[1], s_ * d[0] + c * d[1], d[2]])
            return Estimate(displacement, "paper")
        displacement, j_model = lsq_displacement(left, right, self.G_l, g_w, obs.gripper_yaw)
        if self.method == "lsq":
            return Estimate(displacement, "lsq", j_model)
        return self._adaptive(obs, arm_xyz, j_model)

    def _adaptive(self, obs: StereoObservation, arm_xyz: np.ndarray, j_model: np.ndarray):
        pts = obs.gripper_points()
        scales = obs.gripper_scales()
        if (
            self._last_points is not None
            and self._last_arm is not None
            and self._last_scales is not None
        ):
            # A move in depth also shifts an off-centre point radially by the change of
            # scale, which the stripes measure: take that out, so that the correction learns
            # what the weak-perspective model really misses, not perspective it need not
            # model (with the cameras verged on O, the separation has no such term).
            ratio = np.repeat(scales / self._last_scales, 2)
            expansion = (self._last_points - IMAGE_CENTRE) * (ratio - 1.0)
            dimg = pts - self._last_points - expansion
            self.rls.update(j_model, arm_xyz - self._last_arm, dimg)
        self._last_points, self._last_arm = pts, np.array(arm_xyz, float)
        self._last_scales = scales
        j = self.rls.jacobian(j_model)
        displacement = np.asarray(np.linalg.lstsq(j, obs.separations(), rcond=None)[0])
        return Estimate(displacement, "adaptive", j)

    def cameras_moved(self) -> None:
        """The head moved (vergence): image motion since the last frame is not the arm's."""
        self._last_points = None
