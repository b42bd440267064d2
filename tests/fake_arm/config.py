"""The fake arm's table: ``[devices.arm] type = "fake_arm"`` plus these keys."""

from __future__ import annotations

from dataclasses import dataclass

from server.devices.arm.movemaster.config import ArmConfig


@dataclass(frozen=True)
class FakeArmConfig(ArmConfig):
    type: str = "fake_arm"
    jaw_max_mm: float = 30.0
    """Narrower than the Movemaster's 32 mm: the controller must take the device's own."""
