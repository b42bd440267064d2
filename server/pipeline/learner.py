"""Learning the weak-perspective model's corrections from the arm's own moves.

The controller commands the arm in millimetres and sees the result in both images: every
move is a metric measurement it makes itself. The stripe model (``affine``) gives the
stacked image Jacobian J (4 x 3, pixels per mm) from what the controller is told (G_l, the
stripes' spacing) and what it measures (the stripes' image lengths and directions, pan and
tilt). If what it is told is wrong (stripes 20 % longer than G_l says) or the model's z
column is off, J is wrong by a correction that belongs to the gripper, not to the view:

    J_true = J_model · R · A · Rᵀ

with R the gripper's heading (axis, lateral, up → robot x, y, z) and A a 3 x 3 matrix in
the gripper's frame: A = I when the model is right; a stripe length error scales A's first
column, a spacing error its second, a z-model error its third. Because A is the gripper's,
it carries over from one pose to the next and from one grasp to the next (a warm start).

Each move m (mm, robot frame) pairs with the image motion of the separation P − O in both
images (4 values): measured against the object, the motion does not care that the heads
re-centred between the looks (vergence), which is what made the old learner throw nearly
every pair away. A is fitted by ridge least squares toward I (the prior: "lean on the model
where data is thin"), over the moves so far, older ones weighed down by ``forgetting``.
A move whose image motion the current fit misses by far more than the others is an
outlier (a mismatched or mis-segmented frame, the object knocked) and teaches nothing;
several in a row mean the rig changed beyond what the daemon did (a head bumped, the stand
moved): the learner then drops what it learnt and starts again from the model.

Relation to Broyden's update: Broyden corrects J itself by a rank-one step per move,
starting from a guess, with no model behind it; this learner corrects the model's
parameters (9 numbers, the same in every pose) and keeps the model's structure, so a few
moves pin it down and a wrong one is recognisable. Relation to the paper: A = I is the
paper's own weak-perspective model with its known G_l and G_w.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def heading(yaw: float) -> np.ndarray:
    """R: the gripper's axis, lateral and up directions as columns, in the robot frame."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class ModelLearner:
    prior_weight: float = 0.1
    """Confidence in what the model may well have wrong: its scales (A's diagonal = 1: the
    told G_l and spacing, the z column's size) and the z column's direction (A[0:2, 2] =
    0: the z column comes from pan and tilt, which a bumped head falsifies). As much
    evidence as this many moves of ``move_scale_mm`` give."""
    prior_weight_skew: float = 4.0
    """Confidence in what the stripes measure directly, the images of the gripper's axis
    and lateral directions (A[0, 1], A[1, 0] = 0), and in the z column not standing in for
    them (A[2, 0:2] = 0): stronger, as noisy moves confound these with the scales."""
    move_scale_mm: float = 10.0
    forgetting: float = 0.95
    """Each earlier move weighs this much less than the next one (a slow drift is followed;
    a sudden change shows as outliers and resets)."""
    min_move_mm: float = 2.0
    """Shorter moves are mostly the arm's quantisation: they teach nothing."""
    outlier_ratio: float = 0.35
    """A move whose image motion the fit (from the first move on: the model, or the warm
    start) misses by more than this fraction of the motion is an outlier: the object moved
    under it, a frame was mis-segmented. A model off by more than this (stripes a third
    longer than told) is never corrected: the estimate stays the model's."""
    reset_after_outliers: int = 3
    """This many outliers in a row: the rig changed; start again from the model."""
    deadband: float = 0.04
    """A column of A that the moves put closer than this (its norm's difference) to the
    prior's is the prior's: the weak-perspective model misses a long move's perspective
    by a percent or two even when it is right, and fitting that in moves the axis scale,
    hence the reference point, by up to D_x times as much. Outside it, what was learnt is
    used in full (a shrunk correction would be biased by the band)."""
    stale_margin: float = 0.05
    """A move that what was learnt misses by this fraction of its motion more than the prior
    does: what was learnt is stale (the stand moved mid-grasp and a move straddling the
    change was taken in); it is dropped, and the prior (the model or the warm start) goes on."""
    a: np.ndarray = field(default_factory=lambda: np.eye(3))
    """The learnt correction, gripper frame."""
    accepted: int = 0
    rejected: int = 0
    resets: int = 0
    _info: np.ndarray = field(default_factory=lambda: np.zeros((9, 9)))
    _rhs: np.ndarray = field(default_factory=lambda: np.zeros(9))
    _outliers_in_a_row: int = 0
    _prior_mean: np.ndarray = field(default_factory=lambda: np.eye(3))
    """What the prior pulls A toward: the model (I), or what earlier grasps learnt."""
    _column_px_per_mm: np.ndarray = field(default_factory=lambda: np.ones(3))
    """How far each of the model's gripper-frame columns moves the images (px per mm, the
    norm over both images): it sizes each entry's prior."""

    # -- the model ----------------------------------------------------------------------

    @property
    def used(self) -> np.ndarray:
        """The correction the estimate uses: A, column by column where the moves have taken
        it out of the ``deadband`` around the prior, else the prior's column."""
        off = np.linalg.norm(self.a - self._prior_mean, axis=0) >= self.deadband
        return np.where(off[None, :], self.a, self._prior_mean)

    def jacobian(self, j_model: np.ndarray, yaw: float) -> np.ndarray:
        """J_model corrected: J_model · R · A · Rᵀ (4 x 3, pixels per mm), with A as used."""
        r = heading(yaw)
        return np.asarray(j_model @ r @ self.used @ r.T)

    def displacement(self, j_model: np.ndarray, yaw: float, separation: np.ndarray) -> np.ndarray:
        """Δ (P → O, robot frame, mm) that best explains both images' separations O − P."""
        j = self.jacobian(j_model, yaw)
        return np.asarray(np.linalg.lstsq(j, separation, rcond=None)[0])

    @property
    def confidence(self) -> np.ndarray:
        """Per axis (axis, lateral, up), for its scale A[k, k]: how much the moves have
        narrowed it beyond the prior, 1 − posterior variance / prior variance, in 0..1 (0:
        only the model speaks; near 1: the moves). The posterior's, not the evidence's
        diagonal: a move mostly down and sideways with a little along the axis does not
        pin the axis' scale, as the z column's direction can explain the same motion."""
        prior = self._prior()
        scales = [4 * k for k in range(3)]  # vec(A)'s diagonal entries A[k, k]
        posterior = np.linalg.inv(self._info + np.diag(prior))
        return np.asarray(np.clip(1.0 - np.diag(posterior)[scales] * prior[scales], 0.0, 1.0))

    # -- learning -----------------------------------------------------------------------

    def observe(
        self, j_model: np.ndarray, yaw: float, move_mm: np.ndarray, dsep_px: np.ndarray
    ) -> bool:
        """One move: ``move_mm`` the arm's displacement (robot frame), ``dsep_px`` the change
        of P − O in both images (4 values) over it. Returns whether it taught anything."""
        move = np.asarray(move_mm, float)
        if not np.all(np.isfinite(move)) or not np.all(np.isfinite(dsep_px)):
            return False
        if float(np.linalg.norm(move)) < self.min_move_mm:
            return False
        self._column_px_per_mm = np.linalg.norm(j_model @ heading(yaw), axis=0) + 1e-6
        rows = self._rows(j_model, yaw, move)  # dsep ≈ rows @ vec(A)
        predicted = rows @ self.a.reshape(-1)
        miss = float(np.linalg.norm(dsep_px - predicted))
        scale = max(float(np.linalg.norm(dsep_px)), float(np.linalg.norm(predicted)), 1e-9)
        if miss > self.outlier_ratio * scale:
            self.rejected += 1
            self._outliers_in_a_row += 1
            if self._outliers_in_a_row >= self.reset_after_outliers:
                self.forget()
                self.resets += 1
            return False
        self._outliers_in_a_row = 0
        # Stale: what was learnt explains this move worse than the prior does (the rig
        # changed, and an earlier move straddling the change taught something false).
        prior_miss = float(np.linalg.norm(dsep_px - rows @ self._prior_mean.reshape(-1)))
        used_miss = float(np.linalg.norm(dsep_px - rows @ self.used.reshape(-1)))
        if self.accepted and used_miss > prior_miss + self.stale_margin * scale:
            self._drop_learnt()
            self.resets += 1
        self._info = self.forgetting * self._info + rows.T @ rows
        self._rhs = self.forgetting * self._rhs + rows.T @ dsep_px
        self._solve()
        self.accepted += 1
        return True

    def forget(self) -> None:
        """Back to the model: nothing learnt."""
        self._prior_mean = np.eye(3)
        self._drop_learnt()

    def _drop_learnt(self) -> None:
        """Back to the prior (the model, or the warm start): this grasp's moves forgotten."""
        self.a = self._prior_mean.copy()
        self._info = np.zeros((9, 9))
        self._rhs = np.zeros(9)
        self.accepted = 0
        self._outliers_in_a_row = 0

    def carry_over(self, keep: float = 0.5) -> None:
        """Between grasps: what was learnt becomes the prior, with ``keep`` of its evidence
        (a warm start that the next grasp's moves can still overrule)."""
        self._prior_mean = self.a.copy()
        self._info *= keep
        self._rhs *= keep
        self._outliers_in_a_row = 0

    def _prior(self) -> np.ndarray:
        """The prior's weight on each entry A[j, k]: what ``prior_weight`` moves of
        ``move_scale_mm`` put on the normal equations' diagonal through column j."""
        per_column = (self._column_px_per_mm * self.move_scale_mm) ** 2
        weights = np.full((3, 3), self.prior_weight_skew)
        np.fill_diagonal(weights, self.prior_weight)
        weights[0:2, 2] = self.prior_weight
        return np.asarray((weights * per_column[:, None]).reshape(-1))

    def _rows(self, j_model: np.ndarray, yaw: float, move: np.ndarray) -> np.ndarray:
        """The 4 x 9 design matrix: dsep[i] = Σ_jk (J_model R)[i, j] A[j, k] (Rᵀ m)[k]."""
        r = heading(yaw)
        jg = j_model @ r
        mg = r.T @ move
        return np.asarray(np.einsum("ij,k->ijk", jg, mg).reshape(4, 9))

    def _solve(self) -> None:
        # Ridge toward A = I: with little data the model speaks, with more the moves do.
        prior = self._prior()
        lhs = self._info + np.diag(prior)
        rhs = self._rhs + prior * self._prior_mean.reshape(-1)
        self.a = np.linalg.solve(lhs, rhs).reshape(3, 3)
