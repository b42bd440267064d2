"""The fake arm: a type of its own that records how the daemon drove it.

The embedded rig's only arm emulator speaks the Movemaster protocol, so the bytes are the
Movemaster driver's; what is the fake's own is what the contract asks of an arm (its jaw
range, its gripper's heading, where to search for it) and the record of every call.
"""

from __future__ import annotations

import math

from fake_arm.config import FakeArmConfig
from server.devices.arm.movemaster.driver import MovemasterArm
from server.devices.base import CommandResult
from server.devices.events import EventBus


class FakeArm(MovemasterArm):
    def __init__(self, name: str, config: FakeArmConfig, bus: EventBus | None = None) -> None:
        super().__init__(name, config, bus)
        self.fake_config = config
        self.calls: list[str] = []

    async def move_to(
        self, x: float, y: float, z: float, pitch_deg: float = 0.0, roll_deg: float = 0.0
    ) -> CommandResult:
        self.calls.append("move_to")
        return await super().move_to(x, y, z, pitch_deg, roll_deg)

    async def move_by(self, dx: float, dy: float, dz: float) -> CommandResult:
        self.calls.append("move_by")
        return await super().move_by(dx, dy, dz)

    async def set_jaw(self, mm: float) -> CommandResult:
        lo, hi = self.jaw_range_mm
        mm = min(max(mm, lo), hi)  # its own range, not the Movemaster's
        self.calls.append(f"set_jaw {mm:g}")
        return await super().set_jaw(mm)

    @property
    def jaw_range_mm(self) -> tuple[float, float]:
        return (0.0, self.fake_config.jaw_max_mm)

    def gripper_yaw_rad(self) -> float | None:
        self.calls.append("gripper_yaw_rad")
        p = self.pose()
        x, y = p["x_mm"], p["y_mm"]
        return None if x is None or y is None else math.atan2(y, x)

    def search_poses(self) -> list[tuple[float, float, float]]:
        self.calls.append("search_poses")
        return super().search_poses()
