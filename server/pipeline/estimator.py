"""One face for the three estimates: ``method = "paper" | "lsq" | "adaptive"``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from server.pipeline.affine import lsq_displacement
from server.pipeline.features import ImageFeatures
from server.pipeline.learner import ModelLearner, heading
from server.pipeline.paper import CameraView, paper_displacement

METHODS = ("paper", "lsq", "adaptive")
IMAGE_CENTRE = np.array([384.0, 288.0, 384.0, 288.0])
"""Where the optical axes are taken to meet the images (both cameras, u v u v)."""
VIEW_MARGIN_PX = 16.0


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
    gripper_pitch: float = 0.0
    """Elevation of the gripper's axis as the grasp commanded it, radians (0 level, negative
    down); an uncalibrated arm's zeros make it only nominal."""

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
    excite: np.ndarray | None = None
    """A direction (unit, robot frame) whose part of the next step the method asks to be
    moved alone: it learns from the moves and this direction's image motion is unsure."""
    excite_room_mm: float = math.inf
    """How far back along ``excite`` the gripper can go and stay well inside both views."""


def view_room_mm(obs: StereoObservation, j: np.ndarray, direction: np.ndarray) -> float:
    """How far P can move along ``direction`` (mm) by J before the stripes' corners come
    within ``VIEW_MARGIN_PX`` of a border in either image: the stripes must stay whole in
    view for the next look to find the gripper."""
    room = math.inf
    size = 2 * IMAGE_CENTRE[:2]
    for k, f in enumerate((obs.left, obs.right)):
        g = f.gripper
        assert g is not None
        v = j[2 * k : 2 * k + 2] @ direction  # px per mm
        for i in range(2):
            # The stripes' parallelogram's corners: P ± g_l/2 along α ± g_w/2 along β.
            reach = (g.g_l * abs(g.axis_dir[i]) + g.g_w * abs(g.lateral_dir[i])) / 2
            reach += VIEW_MARGIN_PX
            lo, hi = reach, size[i] - reach
            if v[i] < -1e-9:
                room = min(room, max(0.0, (g.p[i] - lo) / -v[i]))
            elif v[i] > 1e-9:
                room = min(room, max(0.0, (hi - g.p[i]) / v[i]))
    return room


class Estimator(Protocol):
    """What the grasp loop needs of an estimate: ours, the baselines and the oracle."""

    method: str
    stripe_width_mm: float

    def reset(self) -> None: ...

    def estimate(self, obs: StereoObservation, arm_xyz: np.ndarray) -> Estimate: ...

    def cameras_moved(self) -> None: ...

    def scene_moved(self) -> None: ...


class DisplacementEstimator:
    """Holds the adaptive state between repetitions; stateless for paper and lsq.

    ``learner``: the model's corrections (``adaptive``); the daemon hands in one per session,
    so that what one grasp learnt is the next one's warm start."""

    def __init__(
        self,
        method: str = "adaptive",
        G_l: float = 32.0,
        stripe_width_mm: float = 4.0,
        learner: ModelLearner | None = None,
    ) -> None:
        if method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, not {method!r}")
        self.method = method
        self.G_l = G_l
        # The stripes sit on the jaws' top edges, so their centres are the jaw opening plus a
        # stripe width apart: a fact of the gripper, like G_l.
        self.stripe_width_mm = stripe_width_mm
        self.learner = learner if learner is not None else ModelLearner()
        self._last: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        """At the last look: the arm's reported position, P − O, J_model."""
        self.excite_below = 0.8
        """Below this confidence in the axis' scale, ask for one move along the axis alone."""
        self._asked = 0

    def reset(self) -> None:
        """A new grasp: no pairing with the last grasp's looks; what was learnt stays."""
        self._last = None
        self._asked = 0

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
        displacement, j_model = lsq_displacement(
            left, right, self.G_l, g_w, obs.gripper_yaw, obs.gripper_pitch
        )
        if self.method == "lsq":
            return Estimate(displacement, "lsq", j_model)
        return self._adaptive(obs, np.asarray(arm_xyz, float), j_model)

    def _adaptive(self, obs: StereoObservation, arm: np.ndarray, j_model: np.ndarray) -> Estimate:
        sep = -obs.separations()  # P − O: measured against the object, blind to vergence
        yaw = obs.gripper_yaw
        if self._last is not None:
            arm0, sep0, j0 = self._last
            # The move's image motion through the model half way along it: the gripper's
            # image scale changes along a move in depth, and the secant's is the mean.
            self.learner.observe((j0 + j_model) / 2, yaw, arm - arm0, sep - sep0)
        self._last = (arm, sep, j_model)
        j = self.learner.jacobian(j_model, yaw)
        displacement = np.asarray(np.linalg.lstsq(j, -sep, rcond=None)[0])
        # The one direction whose image the approach's own moves hardly show is the
        # gripper's axis: the moves head for the reference point D_x before O, while Δ ends
        # as D_x along the axis, so the final error is D_x times that column's error. Until
        # the moves have measured it, the loop is asked (six looks at most) to move along
        # the axis alone (control.grasp.excitation_step).
        if self.learner.confidence[0] < self.excite_below and self._asked < 6:
            self._asked += 1
            axis = heading(yaw)[:, 0]
            room = view_room_mm(obs, j, -axis)
            return Estimate(displacement, "adaptive", j, excite=axis, excite_room_mm=room)
        return Estimate(displacement, "adaptive", j)

    def cameras_moved(self) -> None:
        """The heads moved (vergence): P − O is measured against the object, so the pairing
        holds (the heads' small turn changes J_model little, and both looks' J_model are
        averaged)."""

    def scene_moved(self) -> None:
        """O moved in the images over the last move while the heads stood still: the
        cameras or the object moved under it, so the move's image motion is not the arm's
        and teaches nothing (no pairing across it)."""
        self._last = None
