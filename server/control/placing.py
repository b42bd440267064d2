"""The put-down and the release, run on the arm: over, down, open, up (``place.place_plan``).

No look is needed: the grasp's ``Grip`` says where the object sits in the jaws, and the
target is in the arm's own frame. Each motion goes through the arm driver (its gate, its
workspace check), so a stop or a cancel cuts it short like any other.
"""

from __future__ import annotations

import logging
import math
import time
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.control.loops import RigHandles, VergenceLoop, look, standing_tilt_deg
from server.control.place import Grip, PlaceParams, descent, place_plan
from server.devices.errors import DeviceError, LimitError, NotReady
from server.pipeline.estimator import DisplacementEstimator, StereoObservation
from server.pipeline.features import FeatureParams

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
    correction_mm: list[float] | None = None
    """How far from where the grasp left it the cameras saw the object over the target."""
    started: float = field(default_factory=time.time)
    ended: float | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id, "kind": self.kind, "target_mm": self.target_mm, "state": self.state,
            "phase": self.phase, "outcome": self.outcome, "reason": self.reason,
            "drop_mm": self.drop_mm, "correction_mm": self.correction_mm,
            "started": self.started, "ended": self.ended,
        }  # fmt: skip


class PlaceError(Exception):
    def __init__(self, outcome: str, reason: str) -> None:
        super().__init__(reason)
        self.outcome, self.reason = outcome, reason


class PlaceLoop:
    def __init__(
        self,
        rig: RigHandles,
        record: PlaceRecord,
        params: PlaceParams | None = None,
        vergence: VergenceLoop | None = None,
    ) -> None:
        self.rig = rig
        self.arm = rig.arm
        self.vergence = vergence
        self.record = record
        self.params = params or PlaceParams()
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

    async def _where_held(self, grip: Grip) -> Grip | None:
        """The grip as the cameras see it over the target: the object slides along the jaws
        on the way (they hold it by friction only). Δ (P → O) from the stereo estimate
        with the jaws as far apart as the object holds them; None if either image does not
        show the gripper and the object apart (held low, it may merge with a stripe)."""
        if self.vergence is not None:
            self.vergence.hold()  # the heads still while the frames are taken
        try:
            feats = await look(self.rig, time.monotonic(), FeatureParams())
            yaw = self.arm.gripper_yaw_rad()
            if yaw is None:
                return None
            obs = StereoObservation(
                feats["left"], feats["right"], self.rig.ptus["left"].angles(),
                self.rig.ptus["right"].angles(), yaw, grip.size_mm,
                math.radians(standing_tilt_deg(self.arm)),
            )  # fmt: skip
            if not obs.complete():
                return None
            xyz = self._arm_xyz()
            g = self.params.grasp
            delta = DisplacementEstimator("lsq", g.stripe_length_mm).estimate(obs, xyz)
            d = delta.displacement
        finally:
            if self.vergence is not None:
                self.vergence.release()
        if not np.all(np.isfinite(d)) or float(np.hypot(d[0], d[1])) > g.stripe_length_mm:
            return None  # not within the jaws: a wrong match, not the held object
        o = np.array([xyz[0] + d[0], xyz[1] + d[1], xyz[2] - (grip.p_mm[2] - grip.o_mm[2])])
        return Grip(grip.grasp_id, xyz, o, grip.size_mm)

    async def _open(self, record: PlaceRecord) -> None:
        record.phase = "opening"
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
                target = np.array(record.target_mm)
                plan = place_plan(target, here, grip, self.params)
                record.phase = "moving"
                await self._move_to(plan.over)
                seen = await self._where_held(grip) if grip is not None else None
                if seen is not None and grip is not None:  # put where it hangs now on it
                    record.correction_mm = [round(float(v), 2) for v in seen.o_mm - grip.o_mm]
                    plan = place_plan(target, plan.over, seen, self.params)
                    await self._move_to(plan.over)
                record.drop_mm = round(plan.drop_mm, 2)
                record.phase = "lowering"
                for xyz in descent(plan.over, plan.down, self.params.step_mm):
                    await self._move_to(xyz)
                await self._open(record)
                record.phase = "retreating"
                for xyz in (plan.retreat, plan.behind, plan.back):
                    await self._move_to(xyz)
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
