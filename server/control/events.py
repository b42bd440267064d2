"""The grasp's events, typed once: what the grasp loop emits, field by field.

The API's telemetry notifications (``server.api.messages``) and the recorder's channels
(``server.recording.messages``) derive from these classes, so the three cannot drift; the
docstring under each field is the documentation of all three. Lengths in mm, robot frame R;
times in Unix seconds. A listener receives ``(event.KIND, event.data())``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar


@dataclass(frozen=True)
class GraspEvent:
    KIND: ClassVar[str]
    """The event's kind, as listeners receive it (``grasp_repetition`` ...)."""

    id: str | None
    """The grasp's id (``GET grasp/{id}``)."""
    time: float
    """Unix time of the event."""

    def data(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class GraspStarted(GraspEvent):
    KIND = "grasp_started"

    method: str | None
    """How the reach is estimated: paper, lsq or adaptive (None: a given estimator)."""


@dataclass(frozen=True)
class GraspProbe(GraspEvent):
    KIND = "grasp_probe"

    repetition: int
    """The repetition it belongs to, from 1."""
    arm_mm: list[float]
    """Where the arm reported the gripper point P."""
    probe_mm: list[float]
    """The exploratory relative move the estimator asked for."""
    reached: bool
    """Always false: a probe is no step toward the reference point."""


@dataclass(frozen=True)
class GraspRepetition(GraspEvent):
    KIND = "grasp_repetition"

    repetition: int
    """Counts the look-and-move steps from 1."""
    arm_mm: list[float]
    """Where the arm reported the gripper point P."""
    estimate_mm: list[float]
    """The estimated displacement Δ from P to the object O."""
    error_mm: list[float]
    """The estimated error to the reference point D_x before O, per axis x, y, z."""
    command_mm: list[float]
    """The relative move commanded for this step (eq 8)."""
    reached: bool
    """Every axis within tolerance: the ballistic grasp follows."""
    compute_ms: float
    """Time the estimate took."""


@dataclass(frozen=True)
class GraspPhase(GraspEvent):
    KIND = "grasp_phase"

    phase: str
    """What the grasp does from now: acquiring (a head scans for the object), searching
    (the arm brings the gripper into both views), approaching, grasping, done."""


@dataclass(frozen=True)
class GraspBallistic(GraspEvent):
    KIND = "grasp_ballistic"

    size_mm: float | None
    """The object's estimated size across the jaws (None: not measured)."""
    opening_mm: float
    """The jaw opening set before closing."""


@dataclass(frozen=True)
class GraspOutcome(GraspEvent):
    KIND = "grasp_outcome"

    outcome: str | None
    """succeeded, failed, lost_target, unreachable, timed_out, cancelled or faulted."""
    reason: str | None
    """Why, in words."""
    repetitions: int
    """Look-and-move steps it took."""
    final_error_mm: list[float] | None
    """The estimated per-axis error to the reference point when the loop stopped."""
    started: float
    """Unix time it started."""
    ended: float | None
    """Unix time it ended."""


KINDS: dict[str, type[GraspEvent]] = {
    cls.KIND: cls
    for cls in (GraspStarted, GraspPhase, GraspProbe, GraspRepetition, GraspBallistic, GraspOutcome)
}
