"""Driver of LeRobot's SO-101 arm: six STS3215 servos on a Feetech bus.

A Cartesian target goes through the nominal model (``kinematics``): inverse kinematics, the
URDF's joint limits, the servos' own angle limits (read at connect) and the workspace are
all checked before the motion gate is taken, so a target out of reach sends nothing. The
joints then move together (one sync write of speeds scaled to arrive at once, one of goals)
and the driver polls until they stop. The reported pose is the nominal forward kinematics
of the counts the servos report: with the real encoder zeros unknown it is not where P
really is, only consistent with the commands, which is all the uncalibrated loop needs.

Homing is no motion: torque on where each servo stands. A halt (an e-stop, a fault, a
cancel) sets every goal to the present position, so the arm holds where it stopped under
torque rather than dropping. A relative move is resolved under the motion lock from the
pose the previous command ended with.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from server.devices.arm.base import ArmBase
from server.devices.arm.so101 import kinematics as kin
from server.devices.arm.so101.config import So101Config
from server.devices.arm.so101.search import search_poses
from server.devices.base import CommandResult, Gate
from server.devices.errors import DeviceError, LimitError, NotReady
from server.devices.events import EventBus
from server.devices.feetech.device import ServoGroupDevice

_POSE_KEYS = ("x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg")
_MIN_SPEED = 50  # steps/s: a joint that hardly moves still gets there


class So101Arm(ServoGroupDevice, ArmBase):
    config: So101Config

    def __init__(self, name: str, config: So101Config, bus: EventBus | None = None) -> None:
        super().__init__(name, bus, config.poll_interval_s)
        self.config = config
        self.encoders = kin.Encoders(config.zero_raw, config.direction)
        self._init_servos(config.ids)
        self._limits: dict[int, tuple[int, int]] = {}
        self._jaw_opening: float | None = None

    # -- Device ------------------------------------------------------------------------------

    def _learn_limits(self, servo: dict[int, tuple[int, int]]) -> None:
        self._limits = servo

    def position(self) -> dict[str, Any]:
        return {**self.pose(), "jaw_mm": self.jaw_mm, "opening_mm": self._opening()}

    def info(self) -> dict[str, Any]:
        g, w = self.config.geometry, self.config.workspace
        return {
            "protocol": "Feetech STS (SO-101)",
            "servo_ids": list(self.config.ids),
            "jaw_range_mm": [0.0, g.jaw_max_mm],
            "fiducial_frame_mm": self.config.fiducial_frame_mm,
            "full_stretch_mm": round(g.full_stretch_mm, 1),
            "workspace": {
                "z_mm": [w.z_min_mm, w.z_max_mm],
                "radius_mm": [w.r_min_mm, w.r_max_mm],
                "yaw_max_deg": w.yaw_max_deg,
            },
        }

    # -- the state, in model terms -------------------------------------------------------------

    def _joints(self) -> np.ndarray | None:
        """Model angles q1..q5 and the URDF gripper angle, from the last reported counts."""
        if self._raw is None:
            return None
        raw = np.array([self._raw[i] for i in self.config.ids], float)
        q_urdf = self.encoders.to_urdf(raw)
        return np.concatenate([kin.from_urdf(q_urdf[:5]), q_urdf[5:]])

    def _opening(self) -> float | None:
        q = self._joints()
        return None if q is None else round(kin.jaw_opening_mm(self.config.geometry, q[5]), 1)

    def pose(self) -> dict[str, float | None]:
        q = self._joints()
        if q is None:
            return dict.fromkeys(_POSE_KEYS)
        x, y, z, pitch, roll = kin.fk(self.config.geometry, q[:5])
        values = (x, y, z, math.degrees(pitch), math.degrees(roll))
        return {k: round(float(v), 2) for k, v in zip(_POSE_KEYS, values, strict=True)}

    @property
    def jaw_mm(self) -> float | None:
        # The stripes frame a fixed width on this gripper (docs/so101.md): that, not the
        # opening, is the G_w the controller measures the stripes against.
        return self.config.fiducial_frame_mm

    @property
    def jaw_range_mm(self) -> tuple[float, float]:
        return (0.0, self.config.geometry.jaw_max_mm)

    def gripper_yaw_rad(self) -> float | None:
        # The gripper's axis lies in the arm's plane: its heading is the pan joint's.
        q = self._joints()
        return None if q is None else float(q[0])

    def search_poses(self) -> list[tuple[float, float, float]]:
        return search_poses(self.config.geometry, self.config.workspace)

    @property
    def floor_mm(self) -> float:
        return self.config.workspace.z_min_mm

    @property
    def fixed_jaw_mm(self) -> float:
        return self.config.fixed_jaw_mm

    def _check_target(self, target: dict[str, float]) -> None:
        # Workspace, the nominal model's reach and joint limits, each servo's own limits.
        self._arm_goals(target)

    # -- ArmBase motion ---------------------------------------------------------------------

    async def move_to(
        self, x: float, y: float, z: float, pitch_deg: float = 0.0, roll_deg: float = 0.0
    ) -> CommandResult:
        requested = dict(zip(_POSE_KEYS, (x, y, z, pitch_deg, roll_deg), strict=True))
        goals = self._arm_goals(requested)
        async with self.motion() as gate:
            interrupted = await self._move(goals, gate)
        return self._result(requested, requested, interrupted)

    async def move_by(self, dx: float, dy: float, dz: float) -> CommandResult:
        requested = {"dx_mm": dx, "dy_mm": dy, "dz_mm": dz}
        if not all(math.isfinite(v) for v in requested.values()):
            raise LimitError(f"{self.name}: offsets must be finite numbers")
        async with self.motion() as gate:
            pose = self.pose()  # resolved here, under the lock, from where the last move ended
            if pose["x_mm"] is None:
                raise NotReady(f"{self.name}: no reported pose yet to move from")
            here = {k: float(v) for k, v in pose.items() if v is not None}
            target = {
                **here,
                "x_mm": here["x_mm"] + dx,
                "y_mm": here["y_mm"] + dy,
                "z_mm": here["z_mm"] + dz,
            }
            interrupted = await self._move(self._arm_goals(target), gate)
        return self._result(requested, requested, interrupted)

    async def set_jaw(self, mm: float) -> CommandResult:
        if not math.isfinite(mm):
            raise LimitError(f"jaw opening {mm} is not a number")
        top = self.config.geometry.jaw_max_mm
        value = round(min(max(float(mm), 0.0), top), 1)
        clipped = ["jaw_mm"] if value != round(float(mm), 1) else []
        goal = self._jaw_goal(value)
        async with self.motion() as gate:
            interrupted = await self._move(goal, gate, jaw=True)
        return self._result({"jaw_mm": mm}, {"jaw_mm": value}, interrupted, clipped)

    async def open_jaw(self) -> CommandResult:
        return await self.set_jaw(self.config.geometry.jaw_max_mm)

    async def close_jaw(self) -> CommandResult:
        return await self.set_jaw(0.0)

    # -- checks before anything is sent -------------------------------------------------------

    def _arm_goals(self, target: dict[str, float]) -> dict[int, int]:
        """Counts of joints 1-5 for a pose; LimitError (nothing sent) when out of bounds."""
        x, y, z = target["x_mm"], target["y_mm"], target["z_mm"]
        pitch, roll = math.radians(target["pitch_deg"]), math.radians(target["roll_deg"])
        if not all(math.isfinite(v) for v in (x, y, z, pitch, roll)):
            raise LimitError(f"{self.name}: target has a non-finite value")
        ok, why = self.config.workspace.check(x, y, z)
        if not ok:
            raise LimitError(f"{self.name}: target outside the workspace: {why}")
        q, why = kin.solve(self.config.geometry, x, y, z, pitch, roll)
        if q is None:
            raise LimitError(f"{self.name}: target outside the workspace: {why}")
        raw = self.encoders.to_raw(kin.to_urdf(q))
        return self._checked(dict(zip(self.config.ids[:5], (int(v) for v in raw), strict=True)))

    def _jaw_goal(self, opening_mm: float) -> dict[int, int]:
        angle = kin.jaw_angle_rad(self.config.geometry, opening_mm)
        raw = self.encoders.to_raw(np.array([0.0] * 5 + [angle]))[5]
        return self._checked({self.config.ids[5]: int(raw)})

    def _checked(self, goals: dict[int, int]) -> dict[int, int]:
        for servo_id, raw in goals.items():
            lo, hi = self._limits.get(servo_id, (0, 4095))
            if lo == hi == 0:
                lo, hi = 0, 4095
            if not lo <= raw <= hi:
                joint = (*kin.JOINT_NAMES, "gripper")[self.config.ids.index(servo_id)]
                raise LimitError(
                    f"{self.name}: servo {servo_id} ({joint}) goal {raw} outside its angle "
                    f"limits {lo}..{hi}"
                )
        return goals

    # -- motion ------------------------------------------------------------------------------

    async def _move(self, goals: dict[int, int], gate: Gate, *, jaw: bool = False) -> bool:
        """Send the goals (gate held), wait for the servos; True if a halt cut it short."""
        bus = self._bus()
        halts = self._halts
        here = self._raw or {}
        dist = {i: abs(g - here.get(i, g)) for i, g in goals.items()}
        top = self.config.gripper_speed_steps_s if jaw else self.config.speed_steps_s
        far = max(dist.values(), default=0) or 1
        speeds = {i: max(_MIN_SPEED, round(top * d / far)) for i, d in dist.items()}
        await self.group.go(bus, goals, speeds, gate.check)
        reached, interrupted = await self.group.wait(
            bus, goals, self.config.move_timeout_s, lambda: self._halts != halts
        )
        self._raw = {**(self._raw or {}), **reached}
        if interrupted or self._halts != halts:
            return True
        if not jaw:  # a jaw stops on what it closes on; a joint must get there
            tol = self.config.arrival_tolerance_steps
            off = {i: reached[i] - g for i, g in goals.items() if abs(reached[i] - g) > tol}
            if off:
                raise DeviceError(
                    f"{self.name}: joints stopped short of their goals (counts off: {off})"
                )
        return False
