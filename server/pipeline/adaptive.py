"""Our estimate refined online: the stacked image Jacobian learnt from the arm's own moves.

It starts from the affine stripe model (``affine.lsq_displacement``), itself built on the
paper's weak-perspective model, with no calibration moves beforehand. After every move of
the arm with the cameras still, the arm's reported displacement (mm) and the gripper
point's observed image motion (both cameras, 4 values) update a correction to the stacked
Jacobian J (4 x 3) by recursive least squares with forgetting, so that a camera or stand
moved mid-task is re-learnt within a few moves. Δ then solves J Δ = (O_i − P_i) over both
images. Moves shorter than ``min_move_mm`` teach nothing: against the arm's resolution
they are mostly quantisation; nor do moves the model already predicts to within ``gate``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RlsJacobian:
    """J = J_model + C: the stripe model, re-measured every look, plus a learnt correction.

    Learning the correction rather than J itself keeps what the stripes measure afresh (the
    scale, the image directions of x and y) and lets the moves teach what they cannot: the
    model's systematic error, mostly in the z column, and a head that moved.
    """

    forgetting: float = 0.7
    """λ of the recursive least squares: older moves weigh λ^k."""
    prior_moves: float = 1.0
    """Confidence in the model (C = 0), in equivalent moves of ``move_scale_mm``."""
    move_scale_mm: float = 20.0
    min_move_mm: float = 8.0
    """Moves shorter than this teach nothing: against the arm's resolution (2-3.5 mm) and
    the pose report's 0.1 mm they are mostly quantisation."""
    gate: float = 0.06
    """Learn only from a move whose image motion the model misses by more than this
    fraction: below it the residual is the weak-perspective model's second-order error along
    the move, which does not carry over to the gripper-to-object separation."""
    c: np.ndarray = field(default_factory=lambda: np.zeros((4, 3)))
    """The learnt correction (pixels per mm)."""
    p: np.ndarray = field(default_factory=lambda: np.eye(3))
    updates: int = 0

    def __post_init__(self) -> None:
        self.p = np.eye(3) / (self.prior_moves * self.move_scale_mm**2)

    def update(self, j_model: np.ndarray, move: np.ndarray, dimg: np.ndarray) -> bool:
        """One move: ``move`` the arm's displacement (mm), ``dimg`` the image motion of P."""
        if float(np.linalg.norm(move)) < self.min_move_mm:
            return False
        predicted = (j_model + self.c) @ move
        residual = dimg - predicted
        if float(np.linalg.norm(residual)) < self.gate * float(np.linalg.norm(predicted)):
            return False
        lam = self.forgetting
        pc = self.p @ move
        k = pc / (lam + float(move @ pc))
        self.c = self.c + np.outer(residual, k)
        self.p = (self.p - np.outer(k, pc)) / lam
        self.updates += 1
        return True

    def jacobian(self, j_model: np.ndarray) -> np.ndarray:
        return np.asarray(j_model + self.c)
