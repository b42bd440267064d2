"""Configuration of an arm driven through a Movemaster EX drive unit."""

from __future__ import annotations

from dataclasses import dataclass, field

from server.devices.arm.kinematics import ArmGeometry, Workspace
from server.devices.serial_line import SerialConfig


@dataclass(frozen=True)
class ArmConfig:
    type: str = "movemaster"
    serial: SerialConfig = field(
        default_factory=lambda: SerialConfig(bytesize=7, parity="E", stopbits=2)
    )
    """The port. A real Movemaster talks 9600 baud 7E2 (``bytesize=7, parity="E",
    stopbits=2``); the emulator's pty must stay 8N1, because a Linux pty cannot hold parity
    (docs/rig.md): after the first open with even parity every reopen fails with EINVAL."""
    speed: int = 5
    """``SP`` level 0-9 sent after homing (each joint runs at (n + 1) / 10 of its top speed)."""
    timeout_s: float = 2.0
    """Reply timeout of a query (``WH``, ``ER``) that waits for no motion."""
    move_timeout_s: float = 30.0
    """Reply timeout of the ``ER`` that waits for a motion (or the homing run) to finish."""
    poll_interval_s: float = 0.5
    """Seconds between ``WH`` polls while ready."""
    geometry: ArmGeometry = field(default_factory=ArmGeometry)
    """The nominal kinematic model, used to check targets before they are sent."""
    workspace: Workspace = field(default_factory=Workspace)
    """Where P may go (table clearance, radius and heading limits)."""
    arrival_tolerance_mm: float = 12.0
    """How far the reported pose may end from the target before the move counts as lost
    (quantisation keeps it within about 3 mm; a swallowed command leaves it far off)."""

    def __post_init__(self) -> None:
        if not 0 <= self.speed <= 9:
            raise ValueError(f"speed must be 0-9, got {self.speed}")
        if self.timeout_s <= 0 or self.move_timeout_s <= 0 or self.poll_interval_s <= 0:
            raise ValueError("timeouts and the poll interval must be > 0")
