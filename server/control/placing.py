"""The put-down and the release, run on the arm: over, down, open, up (``place.place_plan``).

No look is needed: the grasp's ``Grip`` says where the object sits in the jaws, and the
target is in the arm's own frame. Each motion goes through the arm driver (its gate, its
workspace check), so a stop or a cancel cuts it short like any other.
"""

from __future__ import annotations

import logging
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.control.place import Grip, PlaceParams, descent, place_plan
from server.devices.arm.base import ArmBase
from server.devices.errors import DeviceError, LimitError, NotReady

log = logging.getLogger("graspd.control")


@dataclass
class PlaceRecord:
    kind: str = "place"
    """place (set the held object down at a target) or release (open where it is)."""
    target_mm: list[float] | None = None
    """Where the object's base goes (place)."""
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    state: str = "running"
    phase: str = "starting"
    """starting, moving (over the target), lowering, opening, retreating, done."""
    outcome: str | None = None
    """placed, released, cancelled, faulted, unreachable."""
    reason: str | None = None
    drop_mm: float | None = None
    """How far above the target the object's base was when the jaws opened (by the grip)."""
    started: float = field(default_factory=time.time)
    ended: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id, "kind": self.kind, "target_mm": self.target_mm, "state": self.state,
            "phase": self.phase, "outcome": self.outcome, "reason": self.reason,
            "drop_mm": self.drop_mm, "started": self.started, "ended": self.ended,
        }  # fmt: skip


class PlaceError(Exception):
    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome, self.reason = outcome, reason


class PlaceLoop:
    def __init__(
        self, arm: ArmBase, record: PlaceRecord, params: PlaceParams | None = None
    ) -> None:
        self.arm = arm
        self.record = record
        self.params = params or PlaceParams()
        self.opened = False
        """Whether the jaws were told to open (the grip is over from then on, whatever else
        the place did)."""
        self.fault_reason: str | None = None
        """Set before cancelling for a fault or an e-stop: the outcome says faulted."""
        self.cancel_requested = False
        """Set when a cancel begins: a command dropped at its gate is then the cancel's."""

    def _arm_xyz(self) -> np.ndarray:
        pose = self.arm.pose()
        if pose["x_mm"] is None:
            raise PlaceError("faulted", "the arm has reported no pose")
        return np.array([pose["x_mm"], pose["y_mm"], pose["z_mm"]], float)

    async def _move_to(self, xyz: np.ndarray) -> None:
        try:
            await self.arm.move_to(*(float(c) for c in xyz))
        except LimitError as e:
            raise PlaceError("unreachable", str(e)) from e

    async def _open(self, record: PlaceRecord) -> None:
        record.phase = "opening"
        self.opened = True
        await self.arm.open_jaw()

    async def run(self, grip: Grip | None) -> PlaceRecord:
        """Place at ``record.target_mm``, or release where the arm is (no target)."""
        record = self.record
        try:
            if not self.arm.homed:
                raise PlaceError("faulted", "the arm is not homed")
            here = self._arm_xyz()
            if record.target_mm is None:
                await self._open(record)
                record.phase = "retreating"
                up = here + np.array([0.0, 0.0, self.params.retreat_mm])
                if self.arm.reachable(*(float(c) for c in up))[0]:
                    await self._move_to(up)
                record.outcome, record.reason = "released", "the jaws opened where the arm was"
            else:
                plan = place_plan(np.array(record.target_mm), here, grip, self.params)
                record.drop_mm = round(plan.drop_mm, 2)
                record.phase = "moving"
                await self._move_to(plan.over)
                record.phase = "lowering"
                for xyz in descent(plan.over, plan.down, self.params.step_mm):
                    await self._move_to(xyz)
                await self._open(record)
                record.phase = "retreating"
                await self._move_to(plan.retreat)
                await self._move_to(plan.back)
                record.outcome, record.reason = "placed", "set down, the jaws opened, the arm up"
        except PlaceError as e:
            record.outcome, record.reason = e.outcome, e.reason
        except (DeviceError, NotReady) as e:
            if not self.cancel_requested:
                record.outcome, record.reason = "faulted", str(e)
        finally:
            record.state = record.phase = "done"
            record.ended = time.time()
            if record.outcome is None and self.fault_reason is not None:
                record.outcome, record.reason = "faulted", self.fault_reason
            elif record.outcome is None:
                record.outcome, record.reason = "cancelled", "cancelled"
            log.info(
                "%s=%s outcome=%s target_mm=%s drop_mm=%s took_s=%.1f reason=%r",
                record.kind, record.id, record.outcome, record.target_mm, record.drop_mm,
                record.ended - record.started, record.reason,
            )  # fmt: skip
        return record
