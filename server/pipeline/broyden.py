"""Baseline: uncalibrated image-based servoing with a Broyden-updated image Jacobian.

Jägersand's line of work (Jägersand, Fuentes & Nelson, 1997): no model of the cameras at
all. The image Jacobian J (both images' gripper point, 4 values, per mm of arm motion) is
initialised by small exploratory moves along each robot axis, then updated after every move
with Broyden's rank-one secant rule J += (Δs − J Δq) Δqᵀ / (Δqᵀ Δq). The displacement to the
object solves J Δ = O_i − P_i, as for our estimates, so that the same eq 8 loop drives it.
It does not use the stripes' known length, the pan and tilt angles, or the jaw opening.
"""

from __future__ import annotations

import numpy as np

from server.pipeline.estimator import Estimate, StereoObservation


class BroydenEstimator:
    method = "broyden"

    def __init__(self, probe_mm: float = 10.0, min_move_mm: float = 1.0) -> None:
        self.probe_mm = probe_mm
        self.min_move_mm = min_move_mm
        self.stripe_width_mm = 4.0  # interface parity; this method does not use it
        self.reset()

    def reset(self) -> None:
        self.j: np.ndarray | None = None
        self._columns: list[np.ndarray] = []
        self._last_points: np.ndarray | None = None
        self._last_arm: np.ndarray | None = None

    def cameras_moved(self) -> None:
        self._last_points = None

    def scene_moved(self) -> None:
        """As for the adaptive estimate: no secant update across a move the scene moved in."""
        self._last_points = None

    def estimate(self, obs: StereoObservation, arm_xyz: np.ndarray) -> Estimate:
        if not obs.complete():
            raise ValueError("the gripper and the object must be seen in both images")
        pts = obs.gripper_points()
        arm = np.array(arm_xyz, float)
        moved = None
        if self._last_points is not None and self._last_arm is not None:
            moved = (arm - self._last_arm, pts - self._last_points)
        self._last_points, self._last_arm = pts, arm
        if self.j is None:
            # Exploratory moves, one per axis: J's columns by finite differences.
            if moved is not None and len(self._columns) < 3:
                dq, ds = moved
                k = len(self._columns)
                self._columns.append(ds / dq[k] if abs(dq[k]) > 1e-6 else np.zeros(4))
            if len(self._columns) < 3:
                probe = np.zeros(3)
                probe[len(self._columns)] = self.probe_mm
                return Estimate(np.zeros(3), self.method, None, probe=probe)
            self.j = np.column_stack(self._columns)
        elif moved is not None and float(np.linalg.norm(moved[0])) >= self.min_move_mm:
            dq, ds = moved
            self.j = self.j + np.outer(ds - self.j @ dq, dq) / float(dq @ dq)
        displacement = np.asarray(np.linalg.lstsq(self.j, obs.separations(), rcond=None)[0])
        return Estimate(displacement, self.method, self.j)
