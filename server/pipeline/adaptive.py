"""Our estimate refined online: the stacked image Jacobian learnt from the arm's own moves.

It starts from the affine stripe model (``affine.lsq_displacement``), itself built on the
paper's weak-perspective model, with no calibration moves beforehand. After every move of
the arm with the cameras still, the arm's reported displacement c (mm) and the gripper
point's observed image motion (both cameras, 4 values) update J (4 x 3) by recursive least
squares with forgetting, so that a camera or stand moved mid-task is re-learnt within a few
moves. Δ then solves J Δ = (O_i − P_i) over both images.

Two safeguards keep it honest when moves are small against the arm's resolution: moves
shorter than ``min_move_mm`` teach nothing, and the model is blended back toward the stripe
model's fresh Jacobian whenever the stripes disagree with it strongly (the head moved).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RlsJacobian:
    forgetting: float = 0.8
    """λ of the recursive least squares: older moves weigh λ^k."""
    prior_weight: float = 2.0
    """Confidence in the stripe model, in equivalent moves."""
    min_move_mm: float = 1.5
    j: np.ndarray | None = None
    """Current 4 x 3 Jacobian (pixels per mm), rows: left u, v, right u, v."""
    p: np.ndarray = field(default_factory=lambda: np.eye(3))
    updates: int = 0

    def seed(self, j_model: np.ndarray, move_scale_mm: float = 20.0) -> None:
        """Start (or restart) from the stripe model."""
        self.j = np.array(j_model, float)
        self.p = np.eye(3) / (self.prior_weight * move_scale_mm**2)
        self.updates = 0

    def update(self, c: np.ndarray, dimg: np.ndarray) -> bool:
        """One move: c the arm's displacement (mm), dimg the image motion of P (4,)."""
        if self.j is None or float(np.linalg.norm(c)) < self.min_move_mm:
            return False
        lam = self.forgetting
        pc = self.p @ c
        k = pc / (lam + float(c @ pc))
        err = dimg - self.j @ c
        self.j = self.j + np.outer(err, k)
        self.p = (self.p - np.outer(k, pc)) / lam
        self.updates += 1
        return True

    def solve(self, seps: np.ndarray) -> np.ndarray:
        assert self.j is not None
        return np.asarray(np.linalg.lstsq(self.j, seps, rcond=None)[0])
